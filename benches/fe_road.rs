//! Finite-element road cost: equations, solve time and peak memory of `haulmon road` with the elastic and
//! the Mohr-Coulomb finite-element methods at each mesh level, on the seed's section and road block
//! (100 x 15 x 7 m, symmetric quarter) under the rated 797F tire at DFC 1.6. Each run is its own child
//! process so its peak memory is its own. Baselines in the same run: the layered elastic method on the
//! same section (the fast path) and, per mesh level, fe-elastic for fe-mc; plus the iterative solver
//! against the direct one on the medium mesh and faer's AMD ordering against our nested dissection on
//! the fine mesh. The `uniform` level (0.3 m everywhere, the seed's own mesh) takes about a minute and
//! 3 GiB; HAULMON_BENCH_SKIP_UNIFORM=1 leaves it out.

use std::process::Command;

use serde_json::Value;

fn run(args: &[&str]) -> Value {
    let t = std::time::Instant::now();
    let o = Command::new(env!("CARGO_BIN_EXE_haulmon"))
        .arg("road")
        .args(["--dfc", "1.6", "--json"])
        .args(args)
        .output()
        .expect("run haulmon road");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut v: Value = serde_json::from_slice(&o.stdout).expect("json");
    v["wall_seconds"] = t.elapsed().as_secs_f64().into();
    v
}

fn main() {
    let layered = run(&["--method", "layered"]);
    println!(
        "layered elastic (same section and load): {:.3} s wall for the whole command",
        layered["wall_seconds"].as_f64().unwrap()
    );
    println!(
        "\n{:<10} {:<7} {:>9} {:>10} {:>11} {:>8} {:>9} {:>10} {:>10} {:>11} {:>11} {:>12} {:>11}",
        "method",
        "mesh",
        "elements",
        "equations",
        "nonzeros",
        "Newton",
        "solve s",
        "peak MiB",
        "mc/elastic",
        "surface mm",
        "wearing µε",
        "subgrade µε",
        "yielded m³"
    );
    let mut meshes = vec!["coarse", "medium", "fine"];
    if std::env::var_os("HAULMON_BENCH_SKIP_UNIFORM").is_none() {
        meshes.push("uniform");
    }
    for mesh in meshes {
        let mut elastic_s = None;
        for method in ["fe-elastic", "fe-mc"] {
            let r = run(&["--method", method, "--mesh", mesh]);
            let fe = &r["fe"];
            let secs = fe["solve_seconds"].as_f64().unwrap();
            let ratio = match elastic_s {
                None => {
                    elastic_s = Some(secs);
                    "1.00".to_string()
                }
                Some(e) => format!("{:.2}", secs / e),
            };
            println!(
                "{:<10} {:<7} {:>9} {:>10} {:>11} {:>8} {:>9.2} {:>10.0} {:>10} {:>11.2} {:>11.0} {:>12.0} {:>11}",
                method,
                mesh,
                fe["elements"].as_u64().unwrap(),
                fe["equations"].as_u64().unwrap(),
                fe["matrix_nonzeros"].as_u64().unwrap(),
                fe["newton_iterations"].as_u64().unwrap(),
                secs,
                fe["peak_rss_mib"].as_f64().unwrap_or(f64::NAN),
                ratio,
                r["surface_deflection_mm"].as_f64().unwrap(),
                r["layers"][0]["top_vertical_strain_microstrain"].as_f64().unwrap(),
                r["layers"][3]["top_vertical_strain_microstrain"].as_f64().unwrap(),
                r["layers"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|l| l["plastic_volume_m3"].as_f64())
                    .sum::<Option<f64>>()
                    .map_or("-".to_string(), |v| format!("{v:.2}")),
            );
        }
    }
    let direct = run(&[
        "--method",
        "fe-elastic",
        "--mesh",
        "medium",
        "--solver",
        "cholesky",
    ]);
    let pcg = run(&[
        "--method",
        "fe-elastic",
        "--mesh",
        "medium",
        "--solver",
        "pcg",
    ]);
    let d = direct["fe"]["solve_seconds"].as_f64().unwrap();
    let p = pcg["fe"]["solve_seconds"].as_f64().unwrap();
    let nd = run(&["--method", "fe-elastic", "--mesh", "fine"]);
    let amd = run(&[
        "--method",
        "fe-elastic",
        "--mesh",
        "fine",
        "--ordering",
        "amd",
    ]);
    let f = |v: &Value, k: &str| v["fe"][k].as_f64().unwrap();
    println!(
        "\nfine fe-elastic factor: nested dissection {:.0} values in {:.2} s, AMD {:.0} values in {:.2} s ({:.2} x the values, {:.2} x the time)",
        f(&nd, "factor_nonzeros"),
        f(&nd, "factor_seconds"),
        f(&amd, "factor_nonzeros"),
        f(&amd, "factor_seconds"),
        f(&amd, "factor_nonzeros") / f(&nd, "factor_nonzeros"),
        f(&amd, "factor_seconds") / f(&nd, "factor_seconds"),
    );
    println!(
        "medium fe-elastic: sparse Cholesky {d:.2} s, Jacobi PCG {p:.2} s ({:.2} x), peak {:.0} vs {:.0} MiB",
        p / d,
        direct["fe"]["peak_rss_mib"].as_f64().unwrap_or(f64::NAN),
        pcg["fe"]["peak_rss_mib"].as_f64().unwrap_or(f64::NAN),
    );
}
