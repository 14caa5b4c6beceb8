//! What the benches share: the generated log they read, replay in process, a child's peak RSS.

// Each bench compiles this module and uses a part of it.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use haulmon_core::config::Config;
use haulmon_engine::pipeline::{replay, ReadAhead, ReplayOptions, ReplayOutputs};
use haulmon_synth::gen_log::{generate, GenSpec, Schedule};

/// `haulmon replay` of one log in process, without a progress bar or fitted predictors.
pub fn replay_file(config: &Config, path: &Path, out: &Path) -> ReplayOutputs {
    replay(
        config,
        &[path.to_path_buf()],
        &ReplayOptions {
            out_dir: out.to_path_buf(),
            progress: false,
            predictors: Vec::new(),
            read_ahead: ReadAhead::Auto,
        },
    )
    .expect("replay")
}

/// Rows wanted (env `HAULMON_BENCH_ROWS`, else `default`) and a scratch folder under
/// `HAULMON_BENCH_DIR` (default `target`), removed when dropped.
pub fn rows_and_dir(default: u64) -> (u64, tempfile::TempDir) {
    let rows = std::env::var("HAULMON_BENCH_ROWS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default);
    let dir = tempfile::tempdir_in(
        std::env::var("HAULMON_BENCH_DIR").unwrap_or_else(|_| "target".into()),
    )
    .expect("temp dir");
    (rows, dir)
}

/// A generated log of about `rows_wanted` rows in one file, time-ordered per truck (15 trucks), so that
/// every reader sees exactly the same bytes; returns its path and row count.
pub fn make_log(dir: &Path, rows_wanted: u64) -> (PathBuf, u64) {
    // One truck file per ~800k rows/day: 15 trucks, as many 24 h days as needed, one file per truck.
    let per_truck_day = 54_000.0; // rows per truck per 24 h with the generator's speeds
    let trucks = 15u64;
    let days = ((rows_wanted as f64 / (trucks as f64 * per_truck_day)).ceil() as u32).max(1);
    let config = Config::default();
    let ids: Vec<String> = config.fleet.keys().take(trucks as usize).cloned().collect();
    let imbalanced = vec![ids[2].clone(), ids[7].clone()];
    let schedule = Schedule {
        start: (2019, 7, 1),
        days,
        hours_per_day: 24.0,
    };
    let spec =
        GenSpec::for_fleet(&config, &ids, &imbalanced, schedule, 42, 0.0, false).expect("spec");
    let (files, _) = generate(&spec, &dir.join("parts")).expect("generate");
    // Concatenate into one time-ordered-per-truck file so both readers see exactly the same bytes.
    let path = dir.join(format!("bench_{rows_wanted}.csv"));
    let mut out = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
    let mut rows = 0u64;
    let mut header_done = false;
    for f in &files {
        let text = std::fs::read_to_string(f).unwrap();
        for (i, line) in text.lines().enumerate() {
            if i == 0 {
                if header_done {
                    continue;
                }
                header_done = true;
            } else {
                rows += 1;
                if rows > rows_wanted {
                    break;
                }
            }
            use std::io::Write;
            writeln!(out, "{line}").unwrap();
        }
        if rows > rows_wanted {
            rows = rows_wanted;
            break;
        }
    }
    std::fs::remove_dir_all(dir.join("parts")).ok();
    (path, rows)
}

/// Peak RSS (KiB) of `haulmon replay FILES [--config CONFIG] --out OUT` as a child process (the release
/// binary; None before `cargo build --release`): its VmHWM (the kernel's high-water mark, which only grows)
/// read from /proc until it exits. (wait4's ru_maxrss would also count the pages the child shared with
/// this process before exec.)
pub fn child_peak_rss_kib(files: &[PathBuf], config: Option<&Path>, out: &Path) -> Option<u64> {
    let exe = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/release/haulmon");
    if !exe.exists() {
        return None;
    }
    let mut cmd = std::process::Command::new(exe);
    cmd.arg("replay").args(files);
    if let Some(c) = config {
        cmd.arg("--config").arg(c);
    }
    let mut child = cmd
        .arg("--out")
        .arg(out)
        .stdout(std::process::Stdio::null())
        .spawn()
        .ok()?;
    let status_path = format!("/proc/{}/status", child.id());
    let mut peak = None;
    loop {
        if let Ok(text) = std::fs::read_to_string(&status_path) {
            if let Some(kib) = text
                .lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|v| v.parse::<u64>().ok())
            {
                peak = Some(kib);
            }
        }
        if child.try_wait().ok()?.is_some() {
            return peak;
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
}
