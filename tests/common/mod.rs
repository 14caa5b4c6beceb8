//! Helpers shared by the integration tests that run the binary on the shipped sample.
// Each test crate uses a different subset.
#![allow(dead_code)]

use std::path::Path;
use std::process::{Command, Output};

pub fn haulmon(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_haulmon"))
        .args(args)
        .output()
        .expect("run haulmon")
}

/// Stdout of a run that must succeed (else its stderr is the failure).
pub fn ok(o: &Output) -> String {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// The shipped sample logs whose names end with `suffix` (".csv" for all), sorted.
pub fn sample_logs(suffix: &str) -> Vec<String> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("replay-data");
    let mut v: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.to_string_lossy().ends_with(suffix))
        .map(|p| p.display().to_string())
        .collect();
    v.sort();
    v
}

/// `haulmon replay FILES... EXTRA...`, which must succeed; returns its stdout.
pub fn replay(files: &[String], extra: &[&str]) -> String {
    let mut args: Vec<&str> = vec!["replay"];
    args.extend(files.iter().map(|s| s.as_str()));
    args.extend(extra);
    ok(&haulmon(&args))
}
