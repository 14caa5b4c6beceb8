//! Helpers shared by the integration tests that run the binary on the shipped sample.

use std::path::Path;
use std::process::{Command, Output};

/// The binary, with its calibration cache in one folder the tests share (under cargo's target folder, so
/// a test run never writes the user's cache): the first test to need a calibration builds it.
pub fn command() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_haulmon"));
    c.env("XDG_CACHE_HOME", cache_home());
    c
}

/// The XDG_CACHE_HOME of every haulmon the tests run.
pub fn cache_home() -> std::path::PathBuf {
    Path::new(env!("CARGO_TARGET_TMPDIR")).join("calibration-cache-home")
}

pub fn haulmon(args: &[&str]) -> Output {
    command().args(args).output().expect("run haulmon")
}

/// A run that must succeed (else its stderr and stdout are the failure).
pub fn assert_ok(o: &Output) {
    assert!(
        o.status.success(),
        "haulmon failed: {}\n{}",
        String::from_utf8_lossy(&o.stderr),
        String::from_utf8_lossy(&o.stdout)
    );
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

/// `haulmon replay FILES --config CONFIG --out OUT [--orders DB]`, which must succeed; returns its stdout.
pub fn replay_to(files: &[String], config: &Path, out: &Path, orders: Option<&Path>) -> String {
    let mut extra = vec![
        "--config",
        config.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    if let Some(db) = orders {
        extra.extend(["--orders", db.to_str().unwrap()]);
    }
    replay(files, &extra)
}

/// Every file in the replay output folder `out` is one that replay refuses a log to be
/// (`haulmon_engine::pipeline::REPLAY_OUTPUT_FILES`): a new output must join that list.
pub fn assert_only_replay_outputs(out: &Path) {
    for entry in std::fs::read_dir(out).unwrap() {
        let name = entry.unwrap().file_name().into_string().unwrap();
        assert!(
            haulmon_engine::pipeline::REPLAY_OUTPUT_FILES.contains(&name.as_str()),
            "replay wrote {name}, which REPLAY_OUTPUT_FILES does not list"
        );
    }
}

/// Whether `python3 -c "import MODULE"` works. When it does not and the environment variable `require`
/// is set (as `.ci/run` sets it after installing the package), the test fails instead of skipping.
pub fn python_module(module: &str, require: &str, install: &str) -> bool {
    let have = Command::new("python3")
        .args(["-c", &format!("import {module}")])
        .status()
        .is_ok_and(|s| s.success());
    if !have {
        assert!(
            std::env::var_os(require).is_none(),
            "{require} is set but python3 cannot import {module} ({install})"
        );
        eprintln!("skipped: python3 has no {module} ({install})");
    }
    have
}
