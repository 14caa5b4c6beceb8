//! `haulmon simulate` end to end: the payload sweep and the time series.

use serde_json::Value;

use crate::common::haulmon;

#[test]
fn payload_sweep_raises_dfc_with_payload() {
    let o = haulmon(&[
        "simulate",
        "--sweep-payload",
        "0,80,100,120",
        "--length-m",
        "40",
        "--harmonics",
        "300",
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows: Vec<Value> = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(rows.len(), 4);
    let dfc: Vec<f64> = rows
        .iter()
        .map(|r| r["dfc_max"].as_f64().unwrap())
        .collect();
    assert!(dfc.windows(2).all(|w| w[1] > w[0]), "{dfc:?}");
    assert_eq!(rows[2]["payload_t"], 363.0);
}

#[test]
fn series_file_and_json_report() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("series.csv");
    let o = haulmon(&[
        "simulate",
        "--model",
        "full",
        "--length-m",
        "20",
        "--harmonics",
        "200",
        "--json",
        "--series",
        &csv.display().to_string(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["result"]["dofs"], 8);
    assert_eq!(r["result"]["torsion_kpa"].as_array().unwrap().len(), 3);
    let text = std::fs::read_to_string(&csv).unwrap();
    let header = text.lines().next().unwrap();
    assert!(
        header.starts_with("time_s,tire_lf_kn") && header.contains("strut_rr_kn"),
        "{header}"
    );
    assert!(text.lines().count() > 10);
}

#[test]
fn a_truck_without_dynamics_data_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("c.toml");
    std::fs::write(
        &cfg,
        "[truck_models.785D]\ngmw_t = 250.0\nrated_payload_t = 136.0\nfront_share = 0.33\nmax_static_tire_load_kn = 411.0\nfront_strut_area_m2 = 0.1\nrear_strut_area_m2 = 0.09\n",
    )
    .unwrap();
    let o = haulmon(&[
        "simulate",
        "--truck",
        "785D",
        "--config",
        &cfg.display().to_string(),
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("785D") && err.contains("dynamics"), "{err}");
}

/// `--profile FILE` writes the road the model drove (#18): every 0.05 m grid point of both tracks, the
/// left track's RMS equal to the report's, the same road for the same seed, and another for another seed.
#[test]
fn profile_file_is_the_road_driven() {
    let dir = tempfile::tempdir().unwrap();
    let run = |seed: &str, name: &str| -> (Value, Vec<[f64; 3]>) {
        let path = dir.path().join(name);
        let o = haulmon(&[
            "simulate",
            "--length-m",
            "20",
            "--harmonics",
            "200",
            "--seed",
            seed,
            "--json",
            "--profile",
            &path.display().to_string(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let text = std::fs::read_to_string(&path).unwrap();
        let mut lines = text.lines();
        assert_eq!(lines.next(), Some("x_m,left_m,right_m"));
        let rows = lines
            .map(|l| {
                let f: Vec<f64> = l.split(',').map(|v| v.parse().unwrap()).collect();
                [f[0], f[1], f[2]]
            })
            .collect();
        (serde_json::from_slice(&o.stdout).unwrap(), rows)
    };
    let (report, rows) = run("3", "a.csv");
    // 20 m plus the wheelbase and a metre, so that the rear axle covers the length.
    assert!(rows.len() > 400, "{} rows", rows.len());
    for (k, r) in rows.iter().enumerate() {
        assert!((r[0] - 0.05 * k as f64).abs() < 1e-9, "row {k}: x {}", r[0]);
    }
    let rms = (rows.iter().map(|r| r[1] * r[1]).sum::<f64>() / rows.len() as f64).sqrt();
    let reported = report["road"]["rms_m"].as_f64().unwrap();
    assert!((rms / reported - 1.0).abs() < 1e-12, "{rms} vs {reported}");
    assert!(rows.iter().any(|r| r[1] != r[2]), "two distinct tracks");
    assert_eq!(run("3", "b.csv").1, rows);
    assert_ne!(run("4", "c.csv").1, rows);
}

/// `--model quarter-car` (#18): the parameters given on the command line are the ones that run (the
/// static tire load is the two masses' weight), a stiffer tire raises the dynamic tire force, and the
/// quarter car's flags on another model are refused.
#[test]
fn quarter_car_runs_with_its_parameters_from_the_command_line() {
    let run = |tire_k: &str| -> Value {
        let o = haulmon(&[
            "simulate",
            "--model",
            "quarter-car",
            "--length-m",
            "60",
            "--harmonics",
            "300",
            "--sprung-kg",
            "40000",
            "--unsprung-kg",
            "5000",
            "--suspension-k",
            "1.927e7",
            "--suspension-c",
            "5e5",
            "--tire-k",
            tire_k,
            "--tire-c",
            "2e4",
            "--json",
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_slice(&o.stdout).unwrap()
    };
    let soft = run("8e6");
    assert_eq!(soft["quarter_car"]["sprung_kg"], 40000.0);
    assert_eq!(soft["quarter_car"]["tire_k_n_per_m"], 8e6);
    assert_eq!(soft["result"]["dofs"], 2);
    let static_kn = soft["result"]["static_tire_load_kn"][0].as_f64().unwrap();
    // The models take g = 9.81 m/s².
    assert!(
        (static_kn - 45_000.0 * 9.81 / 1000.0).abs() < 1e-6,
        "{static_kn}"
    );
    let stiff = run("3e7");
    let max = |r: &Value| {
        r["result"]["tire_force_kn"][0]["stats"]["max"]
            .as_f64()
            .unwrap()
    };
    assert!(
        max(&stiff) > max(&soft),
        "{} vs {}",
        max(&stiff),
        max(&soft)
    );
    let o = haulmon(&["simulate", "--model", "full", "--tire-k", "1e6"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--model quarter-car"));
}
