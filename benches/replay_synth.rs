//! The path users run, on the logs: `haulmon synth --trucks 15 --seed 11 --single-file --days N`
//! replayed with the default config, beside the bare `csv` crate reading the same 15 files, in one run.
//!
//! Run: `cargo build --release && cargo bench --bench replay_synth` (env `HAULMON_BENCH_DAYS`, a
//! comma-separated list of day counts, default `7`; `7,31` is the week and the month of #19; scratch
//! space under `HAULMON_BENCH_DIR`, default `target`: the month is 2 GB of logs and 2.4 GB of recording).
//! For each day count it prints:
//!   - the synth rate (rows/s);
//!   - csv alone: `csv::Reader::read_byte_record` over every record of the 15 files, one after the other,
//!     on one thread (no field parsing): the baseline, best of three reads before the replays and one
//!     after them, page cache warm;
//!   - replay in process (the analysis on the calling thread, the recorder on a second one, the
//!     finite-element surrogate on a third while it runs) with everything off, the recording off, the
//!     segments off, and the default config with a cold and then a warm calibration cache (its own
//!     folder, emptied first), each as samples/s and as a share of csv alone, with the CPU time the
//!     run took on all its threads (user + system): on two cores, the wall time cannot go below half of it;
//!   - the recording's size per sample, protobuf (the default) and JSON;
//!   - peak RSS of the `haulmon replay` binary with the default config (flat memory: compare the days).

use std::path::{Path, PathBuf};
use std::time::Instant;

use haulmon_core::config::{Config, RecordingEncoding};
use haulmon_core::site::Site;
use haulmon_engine::pipeline::{replay, ReadAhead, ReplayOptions};
use haulmon_synth::SynthSpec;

mod common;

fn csv_alone(files: &[PathBuf]) -> (u64, f64) {
    let t = Instant::now();
    let mut n = 0u64;
    let mut rec = csv::ByteRecord::new();
    for f in files {
        let mut r = csv::ReaderBuilder::new()
            .has_headers(true)
            .flexible(true)
            .buffer_capacity(256 * 1024)
            .from_path(f)
            .unwrap();
        while r.read_byte_record(&mut rec).unwrap() {
            n += 1;
        }
    }
    (n, t.elapsed().as_secs_f64())
}

/// CPU time of this process so far (user + system, all threads), s.
fn cpu_secs() -> f64 {
    // SAFETY: getrusage writes the struct it is given, which is zeroed plain data.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) };
    let s = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    s(u.ru_utime) + s(u.ru_stime)
}

/// Samples accepted, wall time (s), CPU time (s) and the recording's size (bytes).
fn replay_timed(config: &Config, files: &[PathBuf], out: &Path) -> (u64, f64, f64, u64) {
    let cpu = cpu_secs();
    let t = Instant::now();
    let o = replay(
        config,
        files,
        &ReplayOptions {
            out_dir: out.to_path_buf(),
            progress: false,
            predictors: Vec::new(),
            read_ahead: ReadAhead::Auto,
        },
    )
    .expect("replay");
    let secs = t.elapsed().as_secs_f64();
    let cpu = cpu_secs() - cpu;
    let mcap = std::fs::metadata(out.join("recording.mcap")).map_or(0, |m| m.len());
    std::fs::remove_dir_all(out).ok();
    (o.summary.rows.accepted, secs, cpu, mcap)
}

fn main() {
    let days: Vec<u32> = std::env::var("HAULMON_BENCH_DAYS")
        .unwrap_or_else(|_| "7".into())
        .split(',')
        .filter_map(|d| d.trim().parse().ok())
        .collect();
    let scratch = tempfile::tempdir_in(
        std::env::var("HAULMON_BENCH_DIR").unwrap_or_else(|_| "target".into()),
    )
    .expect("scratch folder");
    let base = Config::default();
    println!(
        "threads: csv alone 1; haulmon replay 2 (analysis + recorder; + a finite-element worker while \
         it runs), on {} cores",
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );
    for d in days {
        let logs = scratch.path().join(format!("synth-{d}d"));
        std::fs::create_dir_all(&logs).unwrap();
        let t = Instant::now();
        let report = haulmon_synth::generate(
            &base,
            &Site::default_site(),
            &SynthSpec {
                trucks: base.fleet.keys().take(15).cloned().collect(),
                days: d,
                start: (2019, 7, 1),
                seed: 11,
                file_per_day: false,
            },
            &logs,
        )
        .expect("synth");
        let synth_secs = t.elapsed().as_secs_f64();
        let files: Vec<PathBuf> = report.files.iter().map(PathBuf::from).collect();
        // The logs just written are still going to disk: without waiting for that here, the write-back
        // of the week's 458 MB ran through its first replays and slowed them by up to half (not the
        // month's, whose longer csv-alone reads outlast it).
        for f in &files {
            std::fs::File::open(f)
                .and_then(|f| f.sync_all())
                .expect("sync the logs");
        }
        let bytes: u64 = files
            .iter()
            .map(|f| std::fs::metadata(f).unwrap().len())
            .sum();
        println!(
            "\n== {d} days: {} rows, {:.0} MB; haulmon synth {:.2} M rows/s ({synth_secs:.1} s)",
            report.rows,
            bytes as f64 / 1e6,
            report.rows as f64 / synth_secs / 1e6
        );
        // The baseline is the best of three reads before the replays (after one that fills the page
        // cache) and one after them: a slow moment of this shared machine during the baseline would
        // flatter every ratio; the best of four cannot.
        let _ = csv_alone(&files);
        let (n_csv, mut csv_secs) = csv_alone(&files);
        for _ in 0..2 {
            csv_secs = csv_secs.min(csv_alone(&files).1);
        }
        let cache = scratch.path().join(format!("calibrations-{d}d"));
        let mut runs: Vec<(&str, Config)> = Vec::new();
        let mut off = base.clone();
        off.recording.enabled = false;
        off.segments.enabled = false;
        runs.push(("replay, everything off", off.clone()));
        let mut no_rec = base.clone();
        no_rec.recording.enabled = false;
        runs.push(("replay, recording off", no_rec));
        let mut no_seg = base.clone();
        no_seg.segments.enabled = false;
        runs.push(("replay, segments off", no_seg));
        let mut default = base.clone();
        default.calibration_cache.dir = cache.display().to_string();
        runs.push(("replay, default config, cold cache", default.clone()));
        runs.push(("replay, default config, warm cache", default.clone()));
        let mut json = default.clone();
        json.recording.encoding = RecordingEncoding::Json;
        runs.push(("replay, default config but a JSON recording", json));
        let timed: Vec<_> = runs
            .into_iter()
            .map(|(label, config)| {
                if label.contains("cold") {
                    std::fs::remove_dir_all(&cache).ok();
                }
                (
                    label,
                    replay_timed(&config, &files, &scratch.path().join("out")),
                )
            })
            .collect();
        csv_secs = csv_secs.min(csv_alone(&files).1);
        let csv_rate = n_csv as f64 / csv_secs;
        println!(
            "{:<44} {:>6.2} s {:>6.2} M rows/s  baseline",
            "csv alone (best of 3 before, 1 after)",
            csv_secs,
            csv_rate / 1e6
        );
        for (label, (n, secs, cpu, mcap)) in timed {
            let rate = n as f64 / secs;
            let size = if mcap > 0 {
                format!("  recording {:.0} bytes/sample", mcap as f64 / n as f64)
            } else {
                String::new()
            };
            println!(
                "{label:<44} {secs:>6.2} s {:>6.2} M samples/s {:>4.1} % of csv alone  CPU {cpu:.2} s{size}",
                rate / 1e6,
                100.0 * rate / csv_rate
            );
        }
        let config_file = scratch.path().join("default.toml");
        std::fs::write(
            &config_file,
            format!(
                "[calibration_cache]\ndir = {:?}\n",
                cache.display().to_string()
            ),
        )
        .unwrap();
        let rss_out = scratch.path().join("rss");
        let peak = common::child_peak_rss_kib(&files, Some(&config_file), &rss_out);
        std::fs::remove_dir_all(&rss_out).ok();
        match peak {
            Some(kib) => println!(
                "peak RSS of `haulmon replay`, default config: {:.1} MiB",
                kib as f64 / 1024.0
            ),
            None => println!("peak RSS: build the release binary first (cargo build --release)"),
        }
        std::fs::remove_dir_all(&logs).ok();
    }
}
