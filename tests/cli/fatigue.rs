//! Frame fatigue (`[frame_fatigue]`, docs/OUTPUTS.md "Frame fatigue"): rainflow-counted rack, pitch and
//! roll damage per truck, day and segment, against synth's planted rough segments.

use std::collections::BTreeMap;

use serde_json::Value;

use crate::common::{haulmon, ok};

fn csv_rows(path: &std::path::Path) -> Vec<Vec<String>> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect()
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * b.abs().max(1e-300)
}

/// The built-in site plants neglected segments (`[roughness] neglected_share`, at 4096e-6 m³ until
/// 96 h); over a 4-hour shift of three trucks every other segment stays near a fresh grading. Frame
/// damage per pass must be higher on the planted rough segments than on the smooth ones.
#[test]
fn frame_damage_per_pass_is_higher_on_rough_segments_than_on_smooth_ones() {
    let t = tempfile::tempdir().unwrap();
    let (logs, out) = (t.path().join("logs"), t.path().join("out"));
    let o = haulmon(&[
        "synth",
        "--ids",
        "HT101,HT201,HT301",
        "--days",
        "1",
        "--hours",
        "4",
        "--seed",
        "11",
        "--out",
        logs.to_str().unwrap(),
    ]);
    ok(&o);
    let stdout = ok(&haulmon(&[
        "replay",
        logs.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]));
    assert!(
        stdout.contains("segments using up frames fastest"),
        "{stdout}"
    );
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let fleet = &summary["frame_fatigue"];
    assert_eq!(fleet["slope_m"], 3.0);
    assert_eq!(fleet["reference_range_kpa"], 17000.0);

    // Each truck: the metrics add up, the days add up (one day), and the fleet is the trucks.
    let mut trucks_total = 0.0;
    for truck in summary["trucks"].as_array().unwrap() {
        let f = &truck["frame_fatigue"];
        let total = f["damage_to_date"].as_f64().unwrap();
        let metrics: f64 = ["rack", "pitch", "roll"]
            .iter()
            .map(|m| f[m].as_f64().unwrap())
            .sum();
        assert!(total > 0.0 && close(metrics, total), "{f}");
        let days = f["per_day"].as_array().unwrap();
        assert_eq!(days.len(), 1, "{f}");
        assert_eq!(days[0]["day"], "2019-07-01");
        assert!(close(days[0]["damage"].as_f64().unwrap(), total));
        trucks_total += total;
    }
    let fleet_total = fleet["damage_to_date"].as_f64().unwrap();
    assert!(close(trucks_total, fleet_total));
    let parts: f64 = ["on_segments", "off_segments", "sequence_ends"]
        .iter()
        .map(|k| fleet[k].as_f64().unwrap())
        .sum();
    assert!(close(parts, fleet_total), "{fleet}");

    // Passes are segments.json's.
    let segments: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("segments.json")).unwrap()).unwrap();
    let passes: BTreeMap<u64, u64> = segments
        .as_array()
        .unwrap()
        .iter()
        .map(|s| {
            (
                s["segment"].as_u64().unwrap(),
                s["passes"].as_u64().unwrap(),
            )
        })
        .filter(|(_, p)| *p > 0)
        .collect();
    let per_pass: BTreeMap<u64, f64> = fleet["segments"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| {
            let k = s["segment"].as_u64().unwrap();
            assert_eq!(s["passes"].as_u64(), passes.get(&k).copied(), "segment {k}");
            (k, s["damage_per_pass"].as_f64().unwrap())
        })
        .collect();
    assert_eq!(per_pass.len(), passes.len());

    // The planted G(n0) over the run: rough where it never fell below 2048e-6 m³, smooth where it
    // never reached 512e-6.
    let mut g: BTreeMap<u64, (f64, f64)> = BTreeMap::new();
    for r in &csv_rows(&logs.join("truth/roughness.csv"))[1..] {
        let v: f64 = r[2].parse().unwrap();
        let e = g
            .entry(r[1].parse().unwrap())
            .or_insert((f64::INFINITY, 0.0));
        *e = (e.0.min(v), e.1.max(v));
    }
    let pick = |keep: &dyn Fn(f64, f64) -> bool| -> Vec<(u64, f64)> {
        per_pass
            .iter()
            .filter(|(k, _)| g.get(k).is_some_and(|&(lo, hi)| keep(lo, hi)))
            .map(|(&k, &d)| (k, d))
            .collect()
    };
    let rough = pick(&|lo, _| lo >= 2048e-6);
    let smooth = pick(&|_, hi| hi < 512e-6);
    let mean = |v: &[(u64, f64)]| v.iter().map(|x| x.1).sum::<f64>() / v.len() as f64;
    assert!(
        !rough.is_empty() && smooth.len() > 20,
        "{rough:?} {smooth:?}"
    );
    let (mr, ms) = (mean(&rough), mean(&smooth));
    println!(
        "frame damage per pass: rough (planted G(n0) >= 2048e-6, {} segments) {mr:.3e}, smooth (< 512e-6, \
         {} segments) {ms:.3e}, ratio {:.2}; rough segments {rough:?}",
        rough.len(),
        smooth.len(),
        mr / ms
    );
    assert!(mr > 3.0 * ms, "rough {mr:e} vs smooth {ms:e}");
    for (k, d) in &rough {
        assert!(
            *d > ms,
            "rough segment {k}: {d:e} per pass, smooth mean {ms:e}"
        );
    }
    // The segment using up frames fastest is a planted rough one.
    let top = &summary["frame_fatigue_segments"][0];
    let top_k = top["segment"].as_u64().unwrap();
    assert!(
        rough.iter().any(|(k, _)| *k == top_k),
        "top {top}, rough {rough:?}"
    );
}
