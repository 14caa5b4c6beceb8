//! Where replay's time goes, stage by stage, against the bare `csv` crate on the same file.
//!
//! Run: `cargo bench --bench ingest_stages` (env `HAULMON_BENCH_ROWS`, default 2,000,000). Each stage is
//! timed on the whole file, five rounds, best of each (this shared machine's speed drifts), in ns a row:
//!   - csv alone: `csv::Reader::read_byte_record` over every record — the baseline;
//!   - split: `ingest::records::Records` alone (read and split into fields, nothing converted);
//!   - reader: one `LogReader`, rows converted to SI samples and checked (no merge);
//!   - merge: `LogMerge` over the file (reader + per-truck order and duplicate checks);
//!   - analyzers: `Analyzers::feed` over the accepted samples, in batches of 4,096 (segments off);
//!   - replay: `pipeline::replay`, recording and segments off (everything above, plus alerts, rejected
//!     rows and the summary), with its ratio to csv alone.
//!
//! The stages nest, so differences are each stage's own cost.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use haulmon_core::config::Config;
use haulmon_core::fleet::Fleet;
use haulmon_core::sample::StrutSample;
use haulmon_engine::analyze::Analyzers;
use haulmon_ingest::csv::{LogReader, RowSchema};
use haulmon_ingest::records::Records;
use haulmon_ingest::{Item, LogMerge};

mod common;

/// ns per row of `f`, which returns the rows it did; best of `rounds`.
fn best_ns(rounds: usize, mut f: impl FnMut() -> u64) -> f64 {
    (0..rounds)
        .map(|_| {
            let t = Instant::now();
            let n = f();
            t.elapsed().as_secs_f64() * 1e9 / n as f64
        })
        .fold(f64::MAX, f64::min)
}

fn main() {
    let (rows_wanted, dir) = common::rows_and_dir(2_000_000);
    let (path, rows) = common::make_log(dir.path(), rows_wanted);
    let path: &Path = &path;
    println!("input: {rows} rows");

    let mut config = Config::default();
    config.recording.enabled = false;
    config.segments.enabled = false;
    let fleet = Arc::new(Fleet::from_config(&config));
    let schema = Arc::new(RowSchema::new(&config, fleet.clone()));
    const ROUNDS: usize = 5;

    let csv_alone = best_ns(ROUNDS, || {
        let mut r = csv::ReaderBuilder::new()
            .has_headers(true)
            .flexible(true)
            .buffer_capacity(256 * 1024)
            .from_path(path)
            .expect("open");
        let mut rec = csv::ByteRecord::new();
        let mut n = 0;
        while r.read_byte_record(&mut rec).expect("read") {
            n += 1;
        }
        n
    });
    let split = best_ns(ROUNDS, || {
        let mut r = Records::new(std::fs::File::open(path).expect("open"), b',');
        let mut n = 0;
        while r.read().expect("read") {
            n += 1;
        }
        n - 1 // the header
    });
    let reader = best_ns(ROUNDS, || {
        let mut r = LogReader::open(path, schema.clone()).expect("open");
        let mut sample = StrutSample::default();
        let mut n = 0;
        while let Some(row) = r.next_row(&mut sample).expect("read") {
            if row.outcome.is_ok() {
                std::hint::black_box(&sample);
            }
            n += 1;
        }
        n
    });
    let mut samples = Vec::with_capacity(rows as usize);
    let merge = best_ns(ROUNDS, || {
        let mut m = LogMerge::open(&[path.to_path_buf()], schema.clone()).expect("open");
        let keep = samples.is_empty();
        let mut n = 0;
        while let Some(item) = m.next_item().expect("read") {
            if let (Item::Accepted(s), true) = (&item, keep) {
                samples.push(*s);
            }
            std::hint::black_box(&item);
            n += 1;
        }
        n
    });
    let analyzers = best_ns(ROUNDS, || {
        let mut a = Analyzers::new(&config, fleet.clone(), &config.mlr.predictors, None);
        let mut events = Vec::new();
        for batch in samples.chunks(4096) {
            a.feed(batch, &mut events);
            events.clear();
        }
        samples.len() as u64
    });
    let whole = best_ns(ROUNDS, || {
        let out = dir.path().join("out");
        let o = common::replay_file(&config, path, &out);
        std::fs::remove_dir_all(&out).ok();
        o.summary.rows.read
    });
    println!("ns per row, best of {ROUNDS}:");
    println!("  csv alone  {csv_alone:6.1}  baseline");
    println!(
        "  split      {split:6.1}  ({:.2} x csv alone)",
        split / csv_alone
    );
    println!(
        "  reader     {reader:6.1}  (convert and check: {:.1})",
        reader - split
    );
    println!(
        "  merge      {merge:6.1}  (order checks and merge: {:.1})",
        merge - reader
    );
    println!("  analyzers  {analyzers:6.1}  (on the accepted samples)");
    println!(
        "  replay     {whole:6.1}  (pipeline beyond merge + analyzers: {:.1}); {:.0} % of the csv-alone rate",
        whole - merge - analyzers,
        100.0 * csv_alone / whole
    );
}
