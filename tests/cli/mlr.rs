//! MLR: OLS against an independent reference, `haulmon fit` on logs drawn from known coefficients, and the
//! residual analyzer's alerts in replay.

use std::path::Path;

use haulmon_models::regression::{fit, full_factorial, Data};
use serde_json::Value;

use crate::common::{assert_ok, haulmon};

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-300)
}

/// tests/fixtures/mlr_reference.{csv,json}: NumPy SVD least squares and SciPy t tests on the same 300 rows
/// (tests/fixtures/mlr_reference.py). Agreement to 1e-8 relative on every estimate, standard error, t ratio,
/// p-value and 95 % limit.
#[test]
fn ols_agrees_with_an_independent_svd_reference_to_1e_8() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let want: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("mlr_reference.json")).unwrap())
            .unwrap();
    let mut rdr = csv::Reader::from_path(dir.join("mlr_reference.csv")).unwrap();
    let mut d = Data::new(&["sh", "p", "gs"]);
    for r in rdr.records() {
        let r = r.unwrap();
        let v: Vec<f64> = (0..4).map(|i| r[i].parse().unwrap()).collect();
        d.push(&v[..3], v[3]);
    }
    let f = fit(&d, &full_factorial(3)).unwrap();
    for (i, c) in f.centres.iter().enumerate() {
        assert!(rel(*c, want["centres"][i].as_f64().unwrap()) < 1e-12);
    }
    for (field, get) in [
        (
            "estimate",
            (|e: &haulmon_models::regression::Estimate| e.estimate) as fn(&_) -> f64,
        ),
        ("std_error", |e| e.std_error),
        ("t_ratio", |e| e.t_ratio),
        ("p_value", |e| e.p_value),
        ("lower_95", |e| e.lower_95),
        ("upper_95", |e| e.upper_95),
    ] {
        for (j, e) in f.estimates.iter().enumerate() {
            let w = want[field][j].as_f64().unwrap();
            assert!(
                rel(get(e), w) < 1e-8,
                "{field}[{j}] ({}): {} vs {w}",
                e.term,
                get(e)
            );
        }
    }
    assert!(rel(f.r_squared, want["r_squared"].as_f64().unwrap()) < 1e-8);
    assert!(rel(f.rmse, want["rmse"].as_f64().unwrap()) < 1e-8);
}

/// SplitMix64 + Box–Muller, so the test data do not depend on the library's own generator.
struct Rng(u64);
impl Rng {
    fn u(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn n(&mut self) -> f64 {
        (-2.0 * self.u().max(1e-300).ln()).sqrt() * (std::f64::consts::TAU * self.u()).cos()
    }
}

const HEADER: &str = "site_code,local_time,equipment_id,service_hours,payload_status,ground_speed,gear,payload,lf_strut,rf_strut,lr_strut,rr_strut,x_m,y_m,z_m";

/// The seed's loaded 793C model (appendix A), written as a function of (sh h, p short tons, gs mph).
fn seed_793c_loaded(sh: f64, p: f64, gs: f64) -> f64 {
    let (a, b, c) = (sh - 4050.3, p - 257.256, gs - 10.1621);
    1948.41 + 0.1473 * sh + 19.4255 * p - 0.016 * a * b
        + 35.4246 * gs
        + 0.0137 * a * c
        + 0.106 * b * c
        + 0.0008 * a * b * c
}

/// One loaded 6th-gear run of `n` samples 0.6 s apart; struts = model + noise (+ `drift_kpa` after `drift_from`).
fn write_run(
    path: &Path,
    truck: &str,
    n: usize,
    seed: u64,
    noise: f64,
    drift_from: usize,
    drift_kpa: f64,
) -> Vec<[f64; 4]> {
    let mut rng = Rng(seed);
    let mut s = format!("{HEADER}\n");
    let mut rows = Vec::new();
    for i in 0..n {
        let t_ms = i as i64 * 600;
        let (sec, ms) = (t_ms / 1000, t_ms % 1000);
        let sh = 4050.3 + 700.0 * rng.n();
        let p_st = 257.256 + 15.0 * rng.n();
        let gs = (10.1621 + 3.0 * rng.n()).max(0.5);
        let mut sp = seed_793c_loaded(sh, p_st, gs) + noise * rng.n();
        if i >= drift_from {
            sp += drift_kpa;
        }
        rows.push([sh, p_st, gs, sp]);
        let payload_t = p_st * 0.907_184_74;
        let kmh = gs * 0.447_04 * 3.6;
        s += &format!(
            "KUC,2019-07-01T{:02}:{:02}:{:02}.{ms:03}Z,{truck},{sh:.4},Loaded,{kmh:.5},6,{payload_t:.5},{sp:.3},{sp:.3},{sp:.3},{sp:.3},,,\n",
            sec / 3600 + 6,
            (sec / 60) % 60,
            sec % 60
        );
    }
    std::fs::write(path, s).unwrap();
    rows
}

/// Logs drawn from the seed's 793C loaded coefficients plus noise: `haulmon fit` (no elimination) must
/// bracket the true coefficients — re-expressed at the fit's own centring constants, since JMP-style
/// centring moves lower-order coefficients with the sample means — in its 95 % intervals.
#[test]
fn fit_recovers_known_coefficients_within_their_confidence_intervals() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("HT201.csv");
    let rows = write_run(&log, "HT201", 6000, 42, 400.0, usize::MAX, 0.0);
    let out = dir.path().join("p.toml");
    let o = haulmon(&[
        "fit",
        &log.display().to_string(),
        "--model",
        "793C",
        "--state",
        "loaded",
        "--no-elimination",
        "--json",
        "--out",
        &out.display().to_string(),
    ]);
    assert_ok(&o);
    let report: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(report["rows_used"], 6000);
    // Truth at the fit's centres: fit the noise-free responses of the same inputs (exact polynomial).
    let mut exact = Data::new(&["sh", "p", "gs"]);
    for r in &rows {
        exact.push(&r[..3], seed_793c_loaded(r[0], r[1], r[2]));
    }
    let truth = fit(&exact, &full_factorial(3)).unwrap();
    let est = report["fit"]["estimates"].as_array().unwrap();
    assert_eq!(est.len(), 8);
    let mut misses = 0;
    for (e, t) in est.iter().zip(&truth.estimates) {
        let (lo, hi) = (
            e["lower_95"].as_f64().unwrap(),
            e["upper_95"].as_f64().unwrap(),
        );
        if !(lo <= t.estimate && t.estimate <= hi) {
            misses += 1;
        }
    }
    assert!(
        misses <= 1,
        "{misses} of 8 true coefficients outside their 95 % intervals: {est:#?}"
    );
    let rmse = report["fit"]["rmse"].as_f64().unwrap();
    assert!((rmse - 400.0).abs() < 20.0, "rmse {rmse}");
    // The written predictor file loads into replay and replaces the embedded 793C loaded predictor.
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(text.contains("[[predictors]]") && text.contains("truck_model = \"793C\""));
    let replay_out = dir.path().join("replay");
    let o = haulmon(&[
        "replay",
        &log.display().to_string(),
        "--predictors",
        &out.display().to_string(),
        "--out",
        &replay_out.display().to_string(),
    ]);
    assert_ok(&o);
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(replay_out.join("summary.json")).unwrap())
            .unwrap();
    // Residuals against the data's own fit have mean ~0 and RMS ~ the fit's RMSE.
    let loaded = &summary["trucks"][0]["mlr"]["loaded"];
    assert!(
        loaded["mean_residual_kpa"].as_f64().unwrap().abs() < 1.0,
        "{loaded}"
    );
    assert!(
        (loaded["rms_residual_kpa"].as_f64().unwrap() - rmse).abs() < 5.0,
        "{loaded}"
    );
}

/// Constructed case for elimination through the CLI: the response has no sh x p and no sh x p x gs effect;
/// those two terms (three-way first, as hierarchy demands) and nothing else are dropped.
#[test]
fn fit_eliminates_the_constructed_insignificant_terms() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("HT202.csv");
    let mut rng = Rng(9);
    let mut s = format!("{HEADER}\n");
    for i in 0..5000i64 {
        let sh = 4000.0 + 800.0 * rng.n();
        let p_st = 250.0 + 15.0 * rng.n();
        let gs = (10.0 + 3.0 * rng.n()).max(0.5);
        let sp = 2000.0
            + 0.15 * sh
            + 19.0 * p_st
            + 35.0 * gs
            + 0.02 * (sh - 4000.0) * (gs - 10.0)
            + 0.5 * (p_st - 250.0) * (gs - 10.0)
            + 300.0 * rng.n();
        let t = i * 600;
        s += &format!(
            "KUC,2019-07-01T07:{:02}:{:02}.{:03}Z,HT202,{sh:.4},Loaded,{:.5},6,{:.5},{sp:.3},{sp:.3},{sp:.3},{sp:.3},,,\n",
            (t / 60_000) % 60, (t / 1000) % 60, t % 1000, gs * 1.609344, p_st * 0.907_184_74
        );
    }
    // Hours past 07:59 would wrap; keep the run inside one hour by construction (5000 x 0.6 s = 50 min).
    std::fs::write(&log, s).unwrap();
    let o = haulmon(&[
        "fit",
        &log.display().to_string(),
        "--model",
        "793C",
        "--state",
        "loaded",
        "--json",
        "--out",
        &dir.path().join("p.toml").display().to_string(),
    ]);
    assert_ok(&o);
    let r: Value = serde_json::from_slice(&o.stdout).unwrap();
    let dropped: Vec<&str> = r["dropped"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert_eq!(dropped.len(), 2, "{dropped:?}");
    assert!(
        dropped[0].starts_with("(sh-")
            && dropped[0].contains(")*(p-")
            && dropped[0].contains(")*(gs-")
    );
    assert!(
        dropped[1].starts_with("(sh-")
            && dropped[1].contains(")*(p-")
            && !dropped[1].contains("gs")
    );
}

/// Residual alerts: one truck's struts drift +1,200 kPa (about 2 x the 793C loaded RMSE of 566.7 kPa) after
/// 10 minutes and stay there; the other does not drift. Only the drifting truck gets `strut_residual` alerts.
#[test]
fn residual_alerts_fire_on_drift_and_stay_silent_without() {
    let dir = tempfile::tempdir().unwrap();
    let drifting = dir.path().join("HT203.csv");
    let steady = dir.path().join("HT204.csv");
    write_run(&drifting, "HT203", 4000, 5, 300.0, 1000, 1200.0);
    write_run(&steady, "HT204", 4000, 6, 300.0, usize::MAX, 0.0);
    let out = dir.path().join("out");
    let o = haulmon(&[
        "replay",
        &drifting.display().to_string(),
        &steady.display().to_string(),
        "--out",
        &out.display().to_string(),
    ]);
    assert_ok(&o);
    let alerts: Vec<Value> = std::fs::read_to_string(out.join("alerts.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let residual: Vec<&Value> = alerts
        .iter()
        .filter(|a| a["kind"] == "strut_residual")
        .collect();
    assert!(!residual.is_empty(), "no residual alert");
    assert!(
        residual.iter().all(|a| a["truck"] == "HT203"),
        "{residual:?}"
    );
    let first = residual[0];
    // Drift starts at sample 1000 = 600 s; the smoothed residual needs ~tau to cross 1 RMSE, then 300 s more.
    assert!(
        first["start"].as_str().unwrap() >= "2019-07-01T06:10:00",
        "{first}"
    );
    assert!(first["peak"].as_f64().unwrap() > 566.7, "{first}");
    assert_eq!(first["predictor_rmse_kpa"], 566.7);
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let steady_t = summary["trucks"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["truck"] == "HT204")
        .unwrap();
    let mean = steady_t["mlr"]["loaded"]["mean_residual_kpa"]
        .as_f64()
        .unwrap();
    assert!(mean.abs() < 30.0, "steady truck residual mean {mean}");
    assert_eq!(steady_t["mlr"]["days"][0]["date"], "2019-07-01");
}
