//! `haulmon road` end to end (layered elastic).

use std::process::Command;

use serde_json::Value;

fn road(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_haulmon"))
        .arg("road")
        .args(args)
        .output()
        .expect("run haulmon")
}

#[test]
fn layered_report_has_every_layer_and_more_load_means_more_strain() {
    let o = road(&["--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["layers"].as_array().unwrap().len(), 4);
    // Rated static 797F tire load (seed eq 5.20) at 820 kPa.
    assert!((r["tire_load_kn"].as_f64().unwrap() - 1024.83).abs() < 0.01);
    let strain = |v: &Value| {
        v["layers"][3]["top_vertical_strain_microstrain"]
            .as_f64()
            .unwrap()
    };
    let o2 = road(&["--json", "--dfc", "1.5"]);
    let r2: Value = serde_json::from_slice(&o2.stdout).unwrap();
    assert!(
        strain(&r2) > strain(&r),
        "{} vs {}",
        strain(&r2),
        strain(&r)
    );
    // Strains fall with depth through the stiff base into the subbase.
    let l = r["layers"].as_array().unwrap();
    assert!(
        l[0]["top_vertical_strain_microstrain"].as_f64()
            > l[2]["top_vertical_strain_microstrain"].as_f64()
    );
    assert!(r["strain_ratio"].as_f64().unwrap() > 0.0);
}

#[test]
fn unbuilt_methods_and_bad_categories_are_clear_errors() {
    let o = road(&["--method", "fe-mc"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("only `layered`"));
    let o = road(&["--category", "IV"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("category"));
}
