//! Replay throughput against the bare `csv` crate on the same file, and peak memory as the input grows.
//!
//! Run: `cargo bench --bench replay_throughput` (env `HAULMON_BENCH_ROWS`, default 10,000,000).
//! Prints, for one generated log:
//!   - csv alone: `csv::Reader::read_byte_record` over every record (no field parsing) — the baseline;
//!   - replay without the MCAP recording and segments (alternating with the baseline, best of three
//!     each, since this shared machine's speed drifts), then without the recording, with the recording
//!     (protobuf, the default) but without segments, with everything (the default config), and with
//!     everything but a JSON recording (one run each), in process (analysis on one thread, the recorder
//!     on a second), as samples/s and as a ratio to the baseline, with the recording's size;
//!   - peak RSS of the `haulmon replay` binary on 1/10 of the rows and on all of them (flat memory check).

use std::path::Path;
use std::time::Instant;

use haulmon_core::config::{Config, RecordingEncoding};

mod common;
use common::make_log;

fn csv_alone(path: &Path) -> (u64, f64) {
    let t = Instant::now();
    let mut r = csv::ReaderBuilder::new()
        .has_headers(true)
        .flexible(true)
        .buffer_capacity(256 * 1024)
        .from_path(path)
        .unwrap();
    let mut rec = csv::ByteRecord::new();
    let mut n = 0u64;
    while r.read_byte_record(&mut rec).unwrap() {
        n += 1;
    }
    (n, t.elapsed().as_secs_f64())
}

fn replay_once(
    path: &Path,
    out: &Path,
    recording: Option<RecordingEncoding>,
    segments: bool,
) -> (u64, f64) {
    let mut config = Config::default();
    config.recording.enabled = recording.is_some();
    if let Some(encoding) = recording {
        config.recording.encoding = encoding;
    }
    config.segments.enabled = segments;
    let t = Instant::now();
    let o = common::replay_file(&config, path, out);
    (o.summary.rows.accepted, t.elapsed().as_secs_f64())
}

fn main() {
    // `cargo bench` passes `--bench`; ignore arguments.
    let (rows_wanted, dir) = common::rows_and_dir(10_000_000);
    let t = Instant::now();
    let (path, rows) = make_log(dir.path(), rows_wanted);
    let bytes = std::fs::metadata(&path).unwrap().len();
    println!(
        "input: {rows} rows, {:.0} MB, generated in {:.1} s",
        bytes as f64 / 1e6,
        t.elapsed().as_secs_f64()
    );
    // Warm the page cache so every reader sees the file from memory.
    let _ = csv_alone(&path);
    // This is a shared 2-core machine whose speed drifts between runs: the baseline and the fast replay
    // alternate, three times each, and the best of each is compared (the ratio is the figure of merit).
    let mut best_csv = f64::MAX;
    let mut best_replay = f64::MAX;
    let mut n_csv = 0;
    let mut n_replay = 0;
    for round in 0..3 {
        let (n, secs) = csv_alone(&path);
        n_csv = n;
        best_csv = best_csv.min(secs);
        let out = dir.path().join(format!("out_fast_{round}"));
        let (n, secs) = replay_once(&path, &out, None, false);
        n_replay = n;
        best_replay = best_replay.min(secs);
        std::fs::remove_dir_all(&out).ok();
    }
    let csv_rate = n_csv as f64 / best_csv;
    println!(
        "csv alone                          {:>10.0} rows/s    ({best_csv:.2} s, best of 3)  baseline",
        csv_rate
    );
    let rate = n_replay as f64 / best_replay;
    println!(
        "replay, recording off, segments off {:>10.0} samples/s ({best_replay:.2} s, best of 3)  {:.0} % of csv alone",
        rate,
        100.0 * rate / csv_rate
    );
    let (protobuf, json) = (
        Some(RecordingEncoding::Protobuf),
        Some(RecordingEncoding::Json),
    );
    for (label, recording, segments) in [
        ("recording off,      segments on ", None, true),
        ("recording protobuf, segments off", protobuf, false),
        ("recording protobuf, segments on ", protobuf, true),
        ("recording json,     segments on ", json, true),
    ] {
        let out = dir.path().join(format!("out_{recording:?}_{segments}"));
        let (n, secs) = replay_once(&path, &out, recording, segments);
        let rate = n as f64 / secs;
        println!(
            "replay, {label} {:>10.0} samples/s ({secs:.2} s, one run)  {:.0} % of csv alone",
            rate,
            100.0 * rate / csv_rate
        );
        if recording.is_some() {
            let mcap = std::fs::metadata(out.join("recording.mcap"))
                .map(|m| m.len())
                .unwrap_or(0);
            println!(
                "  recording.mcap {:.0} MB ({:.0} bytes/sample)",
                mcap as f64 / 1e6,
                mcap as f64 / n as f64
            );
        }
        std::fs::remove_dir_all(&out).ok();
    }
    // Flat memory: peak RSS on a tenth of the file against the whole file.
    let tenth = dir.path().join("tenth.csv");
    {
        use std::io::{BufRead, Write};
        let input = std::io::BufReader::new(std::fs::File::open(&path).unwrap());
        let mut out = std::io::BufWriter::new(std::fs::File::create(&tenth).unwrap());
        for line in input.lines().take((rows / 10) as usize + 1) {
            writeln!(out, "{}", line.unwrap()).unwrap();
        }
    }
    match (
        common::child_peak_rss_kib(std::slice::from_ref(&tenth), None, &dir.path().join("m1")),
        common::child_peak_rss_kib(std::slice::from_ref(&path), None, &dir.path().join("m2")),
    ) {
        (Some(a), Some(b)) => println!(
            "peak RSS of `haulmon replay`: {:.1} MiB on {} rows, {:.1} MiB on {} rows (ratio {:.2})",
            a as f64 / 1024.0,
            rows / 10,
            b as f64 / 1024.0,
            rows,
            b as f64 / a as f64
        ),
        _ => println!("peak RSS: build the release binary first (cargo build --release)"),
    }
}
