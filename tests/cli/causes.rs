//! Incidents by cause (docs/INCIDENTS.md) on the shipped sample and on a synthetic fleet, scored against
//! the ground truth `haulmon synth` writes, with `scripts/score_incidents.py`.

use std::path::Path;

use crate::common::{haulmon, ok, replay, sample_logs};

fn records(out: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(out.join("incidents.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// The last record of each incident, by id.
fn last_records(out: &Path) -> std::collections::BTreeMap<String, serde_json::Value> {
    records(out)
        .into_iter()
        .map(|r| (r["id"].as_str().unwrap().to_string(), r))
        .collect()
}

/// The sample's off-centre loader (HT301 in truth/trucks.csv) shows as load incidents — at most one per
/// loaded cycle of the truck in truth/cycles.csv, not hundreds — which hold its roll alerts. On main
/// 0bddbb9 the sample gave 434 roll alerts and 18 imbalance alerts and no incident at all.
#[test]
fn the_samples_off_centre_loader_is_a_load_incident_not_hundreds_of_alerts() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    replay(&sample_logs(".csv"), &["--out", out.to_str().unwrap()]);
    let truth = Path::new(env!("CARGO_MANIFEST_DIR")).join("replay-data/truth");
    let trucks = std::fs::read_to_string(truth.join("trucks.csv")).unwrap();
    let off_centre: Vec<&str> = trucks
        .lines()
        .skip(1)
        .filter(|l| l.split(',').nth(4) == Some("true"))
        .map(|l| l.split(',').next().unwrap())
        .collect();
    assert_eq!(
        off_centre,
        ["HT301"],
        "the sample plants one off-centre loader"
    );
    let cycles = std::fs::read_to_string(truth.join("cycles.csv"))
        .unwrap()
        .lines()
        .filter(|l| l.starts_with("HT301,"))
        .count();
    let incidents: Vec<serde_json::Value> = last_records(&out)
        .into_values()
        .filter(|r| r["truck"] == "HT301" && r["cause"] == "load")
        .collect();
    assert!(
        !incidents.is_empty() && incidents.len() <= cycles,
        "{} load incidents for {cycles} cycles",
        incidents.len()
    );
    assert!(incidents.iter().all(|r| r["kind"] == "off_centre_load"));
    let alerts = std::fs::read_to_string(out.join("alerts.jsonl")).unwrap();
    let roll_alerts = alerts
        .lines()
        .filter(|l| l.contains("\"truck\":\"HT301\"") && l.contains("\"kind\":\"roll\""))
        .count();
    let folded: u64 = incidents
        .iter()
        .map(|r| r["alerts"]["roll"].as_u64().unwrap_or(0))
        .sum();
    assert!(
        roll_alerts > 100,
        "the sample's roll alerts are there: {roll_alerts}"
    );
    assert_eq!(
        folded as usize, roll_alerts,
        "every roll alert of HT301 has its cause"
    );
    // Every member alert id of the incidents is an alert of alerts.jsonl.
    for r in records(&out) {
        for id in r["evidence"]["alerts"].as_array().unwrap() {
            assert!(alerts.contains(&format!("\"id\":{id}")), "{id}");
        }
    }
    // The summary counts what the file holds.
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let opened: u64 = summary["incidents"]["opened"]
        .as_object()
        .unwrap()
        .values()
        .map(|v| v.as_u64().unwrap())
        .sum();
    let opened_records = records(&out)
        .iter()
        .filter(|r| r["change"] == "opened")
        .count();
    assert_eq!(opened as usize, opened_records);
    alerts_add_up(&out);
}

/// The summary's alerts by cause, without a cause and not judged yet add up to the alerts raised, and a
/// replay leaves none unjudged (before, a road event on a segment whose rule never held was in none of
/// them: #35's attack found the sum short of the total).
fn alerts_add_up(out: &Path) {
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let inc = &summary["incidents"];
    let by_cause: u64 = inc["alerts_by_cause"]
        .as_object()
        .unwrap()
        .values()
        .map(|v| v.as_u64().unwrap())
        .sum();
    let without = inc["alerts_without_cause"].as_u64().unwrap();
    assert_eq!(inc["alerts_waiting"], 0, "{inc}");
    assert_eq!(
        by_cause + without,
        summary["alerts_total"].as_u64().unwrap(),
        "{inc}"
    );
}

/// A synthetic fleet with every cause planted (off-centre loaders, overloaders, a rough segment, truck
/// warps from the first day, sensor faults), scored with scripts/score_incidents.py against its truth:
/// each planted truck fault found by a truck incident and no truck incident on a sound truck, load cycles
/// found and right at 0.9 or better, and the dispatcher's items within six an hour.
#[test]
fn a_synthetic_fleet_scores_its_planted_causes() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let site_text =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("config/site.toml"))
            .unwrap();
    let site_text = site_text
        .lines()
        .map(|l| {
            if l.starts_with("onset_day_max") {
                "onset_day_max = 0".to_string()
            } else if l.starts_with("hours_per_day") {
                "hours_per_day = 8.0".to_string()
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    let site = dir.path().join("site.toml");
    std::fs::write(&site, site_text).unwrap();
    ok(&haulmon(&[
        "synth",
        "--out",
        data.to_str().unwrap(),
        "--trucks",
        "10",
        "--days",
        "2",
        "--seed",
        "5",
        "--site",
        site.to_str().unwrap(),
        "--single-file",
    ]));
    let trucks = std::fs::read_to_string(data.join("truth/trucks.csv")).unwrap();
    let faulted = trucks
        .lines()
        .skip(1)
        .filter(|l| l.split(',').nth(6).is_some_and(|f| !f.is_empty()))
        .count();
    assert_eq!(
        faulted, 2,
        "a fifth of ten trucks carries a warp:\n{trucks}"
    );
    let out = dir.path().join("out");
    let mut logs: Vec<String> = std::fs::read_dir(&data)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "csv"))
        .map(|p| p.display().to_string())
        .collect();
    logs.sort();
    replay(&logs, &["--out", out.to_str().unwrap()]);
    let score = std::process::Command::new("python3")
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/score_incidents.py"))
        .args([data.to_str().unwrap(), out.to_str().unwrap(), "--json"])
        .output()
        .expect("python3 runs the scoring script");
    let text = ok(&score);
    let s: serde_json::Value = serde_json::from_str(&text).unwrap();
    eprintln!("{text}");
    assert_eq!(s["truck"]["planted"], 2);
    assert_eq!(s["truck"]["recall"], 1.0, "{}", s["truck"]);
    assert_eq!(s["truck"]["precision"], 1.0, "{}", s["truck"]);
    for k in ["precision", "recall"] {
        assert!(s["load"][k].as_f64().unwrap() >= 0.9, "{}", s["load"]);
    }
    assert!(
        s["items"]["per_hour"].as_f64().unwrap() <= 6.0,
        "{}",
        s["items"]
    );
    // Every stuck strut and clock jump planted that left a trace is found.
    let by_kind = &s["sensor"]["by_kind"];
    if let Some(stuck) = by_kind.get("stuck_strut") {
        assert_eq!(stuck["found"], stuck["planted"], "{stuck}");
        assert_eq!(stuck["right"], stuck["flagged"], "{stuck}");
    }
    alerts_add_up(&out);
}
