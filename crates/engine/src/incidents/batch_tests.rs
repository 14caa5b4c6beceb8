//! The incidents of a log must not depend on how its samples are cut into batches (replay's 4,096, the
//! daemon's publisher batches): the same records, in the same order, from batches of 1, 97 and 4,096.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::engine::{Engine, OpenMode, Sinks};
use haulmon_core::config::Config;
use haulmon_core::fleet::Fleet;
use haulmon_ingest::csv::RowSchema;
use haulmon_ingest::LogMerge;

#[test]
fn incident_records_are_the_same_whatever_the_batches() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = Config::default();
    config.recording.enabled = false;
    // Rough-road events made common, so that road incidents open on the sample too.
    config.thresholds.rough_road_dynamic_kpa = 600.0;
    config.thresholds.rough_road_release_kpa = 400.0;
    (
        config.incidents.road_min_trucks,
        config.incidents.road_min_events,
    ) = (2, 3);
    let fleet = Arc::new(Fleet::from_config(&config));
    let site = crate::pipeline::segment_site(&config).unwrap();
    let fleet2 = fleet.clone();
    // The sample's accepted samples in replay's order.
    let samples = {
        let mut all = Vec::new();
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../replay-data");
        let mut logs: Vec<PathBuf> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|x| x == "csv"))
            .collect();
        logs.sort();
        let mut merge = LogMerge::open(&logs, Arc::new(RowSchema::new(&config, fleet2))).unwrap();
        while merge.next_into(&mut all).unwrap().is_some() {}
        all
    };
    let run = |batch: usize| {
        let out = dir.path().join(format!("b{batch}"));
        std::fs::create_dir_all(&out).unwrap();
        let mut engine = Engine::new(
            &config,
            fleet.clone(),
            &config.mlr.predictors,
            site.as_ref(),
            Sinks::in_folder(&out, OpenMode::Create).unwrap(),
        );
        for chunk in samples.chunks(batch) {
            engine.accept(chunk).unwrap();
        }
        engine.finish(&[]).unwrap();
        engine.close("{}").unwrap();
        std::fs::read_to_string(out.join("incidents.jsonl")).unwrap()
    };
    let whole = run(crate::pipeline::BATCH);
    let causes: std::collections::BTreeSet<String> = whole
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            v["cause"].as_str().unwrap().to_string()
        })
        .collect();
    assert!(
        causes.contains("road") && causes.contains("load"),
        "road and load incidents to compare: {causes:?}"
    );
    // Each incident's records: `opened` first, then consecutive `seq`, `closed` last if at all.
    let mut seqs: std::collections::BTreeMap<String, Vec<(u64, String)>> = Default::default();
    for l in whole.lines() {
        let v: serde_json::Value = serde_json::from_str(l).unwrap();
        seqs.entry(v["id"].as_str().unwrap().to_string())
            .or_default()
            .push((
                v["seq"].as_u64().unwrap(),
                v["change"].as_str().unwrap().to_string(),
            ));
    }
    // ... and their times never go back.
    let mut last_at: std::collections::BTreeMap<String, i64> = Default::default();
    for l in whole.lines() {
        let v: serde_json::Value = serde_json::from_str(l).unwrap();
        let (id, at) = (v["id"].as_str().unwrap(), v["at_ms"].as_i64().unwrap());
        let before = last_at.insert(id.to_string(), at).unwrap_or(i64::MIN);
        assert!(at >= before, "{id}: a record at {at} after one at {before}");
    }
    for (id, recs) in &seqs {
        assert_eq!(recs[0].1, "opened", "{id}");
        assert!(
            recs.iter().enumerate().all(|(i, r)| r.0 == i as u64),
            "{id}: {recs:?}"
        );
        assert!(
            recs[..recs.len() - 1].iter().all(|r| r.1 != "closed"),
            "{id}"
        );
    }
    for batch in [1, 97] {
        assert!(
            run(batch) == whole,
            "batches of {batch} give other incidents"
        );
    }
}
