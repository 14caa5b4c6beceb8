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
