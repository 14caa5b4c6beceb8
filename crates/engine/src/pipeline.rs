//! Replay: logs → merge → batches of accepted samples and rejected rows → the [`Engine`] (analyzers,
//! sinks, reports), the same engine the live daemon drives.
//!
//! Three stages behind bounded channels: reading (parse, check, merge) on a reader thread when a core is
//! free for it ([`ReadAhead`]), else on the calling thread; the analyzers and the alert and rejected-row
//! writers on the calling thread; the MCAP recorder on a thread of its own (zstd compresses there,
//! without worker threads of its own). Replay applies
//! back-pressure (a full channel blocks the stage before it) and never drops. The calling thread cuts the
//! samples into the very batches one thread would, so outputs do not depend on the threads.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::calibration_cache::CalibrationCache;
use crate::engine::{out_err, Engine, EngineError, OpenMode, Recording, Sinks};
use crate::sink::recorder::{Recorder, RecorderThread};
use crate::sink::summary::Summary;
use haulmon_core::config::Config;
use haulmon_core::fleet::Fleet;
use haulmon_core::sample::StrutSample;
use haulmon_ingest::csv::{LogError, RowSchema};
use haulmon_ingest::{LogMerge, Next, RejectedRow};
use haulmon_models::predictor::{merge_predictors, Predictor};

/// Samples per batch: large enough to amortise per-batch work, small enough to stay in cache. A batch
/// is touched four times over (its samples and derived metrics, 60 bytes each, and the recorder's
/// copy of both): at 2,048 that is 480 KB, half of a 1 MiB L2, leaving room for the analyzers' tables
/// (the DFC histograms alone touch some 400 KB). At 4,096 the DFC analyzer ran half as slow again once
/// the incident layer's analyzers came (synth week, default config: the replay's CPU time 2 % lower at
/// 2,048; 1,024 gave less).
pub const BATCH: usize = 2048;

#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error(transparent)]
    Log(#[from] LogError),
    /// An output that cannot be written (the folder, a file of the engine's, the recording).
    #[error(transparent)]
    Engine(#[from] EngineError),
    #[error("no log files given")]
    NoInput,
    #[error("cannot read site file {path} (segments.site): {source}")]
    SiteFile {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error(transparent)]
    Site(#[from] haulmon_core::site::SiteError),
    #[error(
        "segments.truck_routes.{truck} = `{route}`: the site has no such route (it has {routes})"
    )]
    NoSuchRoute {
        truck: String,
        route: String,
        routes: String,
    },
    #[error(transparent)]
    Learn(#[from] crate::learn::LearnError),
    #[error(
        "segments.site = \"learn\" reads the logs twice (learn, then analyse), and {path} is a stream \
         that can be read once: give files, or learn a site file first with `haulmon site learn`"
    )]
    LearnFromStream { path: String },
    #[error("the road network learned again cannot be used: {0}")]
    SiteUpdate(#[from] crate::analyze::segments::SiteUpdateError),
    #[error(
        "segments.site = \"learn\" names no site file: replay and `haulmon run` learn the road network \
         from the samples themselves, and `haulmon site learn LOG... --out site.toml` writes one to review \
         (docs/ROADS.md)"
    )]
    LearnOnlyInReplay,
    /// A log that is also one of the files the replay writes (`--out DIR DIR/alerts.jsonl`).
    #[error(transparent)]
    SameFile(#[from] haulmon_core::paths::SameFile),
}

/// Every file a replay may write in its output folder (docs/OUTPUTS.md; a test checks that a replay
/// writes no other). A log among them is refused before anything is written.
pub const REPLAY_OUTPUT_FILES: &[&str] = &[
    "alerts.jsonl",
    "rejected.csv",
    "incidents.jsonl",
    "minutes.jsonl",
    "summary.json",
    "recording.mcap",
    "segments.json",
    "segments.geojson",
    "segments.grid.geojson",
    "site.learned.toml",
    "site.learned.geojson",
    "site.learned.grid.geojson",
    "road_changes.jsonl",
];

/// [`REPLAY_OUTPUT_FILES`] in `out`, each with its role in words.
pub fn output_files(out: &Path) -> Vec<(String, PathBuf)> {
    REPLAY_OUTPUT_FILES
        .iter()
        .map(|n| (format!("the replay's output {n}"), out.join(n)))
        .collect()
}

/// Refuse a log that is one of [`REPLAY_OUTPUT_FILES`] in `out` (creating the outputs truncated it
/// under its reader, and the replay reported an empty log), and two outputs that are one file (links
/// in the folder: `summary.json` a link to `segments.json`, a hard link between alerts.jsonl and
/// rejected.csv, `site.learned.toml` a link to `segments.json` lost the learned network). #37, found
/// from outside. The command line adds its other inputs (the config, the predictor files).
fn refuse_logs_among_outputs(logs: &[PathBuf], out: &Path) -> Result<(), ReplayError> {
    use haulmon_core::paths::{input_path, refuse_equal_outputs, refuse_inputs_as_outputs};
    let inputs: Vec<(String, &Path)> = logs
        .iter()
        .map(|p| (format!("the log {}", p.display()), input_path(p)))
        .collect();
    let files = output_files(out);
    let outputs: Vec<(String, &Path)> = files
        .iter()
        .map(|(r, p)| (r.clone(), p.as_path()))
        .collect();
    refuse_equal_outputs(&outputs)?;
    // And by the temporary files whole outputs are written through (the write unlinks one).
    let temporaries: Vec<(String, PathBuf)> = files
        .iter()
        .map(|(r, p)| {
            (
                format!("{r}'s temporary file"),
                crate::durable::temporary_path(p),
            )
        })
        .collect();
    let mut all = outputs;
    all.extend(temporaries.iter().map(|(r, p)| (r.clone(), p.as_path())));
    Ok(refuse_inputs_as_outputs(&inputs, &all)?)
}

/// The `segments.site` value that learns the road network from the replayed logs.
pub const LEARN_SITE: &str = "learn";

/// The site of the segment analysis when `[segments]` is enabled, with `truck_routes` checked against its
/// routes. Replay and the live daemon both use it.
pub fn segment_site(config: &Config) -> Result<Option<haulmon_core::site::Site>, ReplayError> {
    if !config.segments.enabled {
        return Ok(None);
    }
    if config.segments.site == LEARN_SITE {
        return Err(ReplayError::LearnOnlyInReplay);
    }
    let site = load_site(&config.segments.site)?;
    check_truck_routes(config, &site)?;
    Ok(Some(site))
}

/// Every `segments.truck_routes` value names a route or road of the site.
fn check_truck_routes(config: &Config, site: &haulmon_core::site::Site) -> Result<(), ReplayError> {
    let names: Vec<&str> = site
        .routes
        .iter()
        .map(|r| r.name.as_str())
        .chain(site.roads.iter().map(|r| r.display_name()))
        .collect();
    for (truck, route) in &config.segments.truck_routes {
        if !names.contains(&route.as_str()) {
            return Err(ReplayError::NoSuchRoute {
                truck: truck.clone(),
                route: route.clone(),
                routes: names.join(", "),
            });
        }
    }
    Ok(())
}

/// The road networks of a replay: the one its first samples are analysed on, and with
/// `segments.site = "learn"` the later ones, each from the log time it applies (`roads.relearn_days`).
pub struct ReplaySites {
    pub first: Option<haulmon_core::site::Site>,
    pub later: Vec<(i64, haulmon_core::site::Site)>,
}

/// The sites of a replay: [`segment_site`], or with `segments.site = "learn"` the networks learned from
/// `logs` (a pass over them before the replay's), window by window, merged into the folder's earlier
/// `site.learned.toml` so that ids stay put when the same folder is replayed again; the last network is
/// written there with a GeoJSON view, and every window's changes to `road_changes.jsonl`.
pub fn replay_sites(
    config: &Config,
    logs: &[PathBuf],
    out: &std::path::Path,
) -> Result<ReplaySites, ReplayError> {
    if !(config.segments.enabled && config.segments.site == LEARN_SITE) {
        return Ok(ReplaySites {
            first: segment_site(config)?,
            later: Vec::new(),
        });
    }
    if let Some(p) = logs.iter().find(|p| haulmon_ingest::merge::is_stream(p)) {
        return Err(ReplayError::LearnFromStream {
            path: p.display().to_string(),
        });
    }
    let site_path = out.join("site.learned.toml");
    let previous = match haulmon_core::side_file::read_to_string(&site_path) {
        Ok(text) => Some(haulmon_core::site::Site::parse(
            &text,
            &site_path.display().to_string(),
        )?),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
        Err(source) => {
            return Err(ReplayError::SiteFile {
                path: site_path.display().to_string(),
                source,
            })
        }
    };
    let window_ms = (config.roads.relearn_days > 0.0)
        .then(|| (config.roads.relearn_days * 86_400_000.0).round() as i64);
    let steps = crate::learn::learn_by_window(
        config,
        logs,
        previous.as_ref(),
        &crate::learn::base_site(config),
        window_ms,
    )?;
    let last = steps.last().expect("learning gives a network or an error");
    crate::learn::write(
        &last.outcome,
        logs.len(),
        &site_path,
        Some(&out.join("site.learned.geojson")),
    )?;
    let changes_path = out.join("road_changes.jsonl");
    let mut lines = String::new();
    for step in &steps {
        for change in &step.outcome.merged.changes {
            tracing::info!(%change, from = %haulmon_core::time::format_utc_ms(step.from_ms), "road network");
            let mut line = change.to_json();
            line["from"] = haulmon_core::time::format_utc_ms(step.from_ms).into();
            lines += &format!("{line}\n");
        }
    }
    crate::durable::write_atomically(&changes_path, lines.as_bytes())
        .map_err(out_err(&changes_path))?;
    let mut sites = steps
        .into_iter()
        .map(|s| (s.from_ms, s.outcome.merged.site));
    let first = sites.next().map(|(_, s)| s);
    if let Some(site) = &first {
        check_truck_routes(config, site)?;
    }
    Ok(ReplaySites {
        first,
        later: sites.collect(),
    })
}

/// The site whose routes define the segments: a file, or the built-in one for "".
fn load_site(path: &str) -> Result<haulmon_core::site::Site, ReplayError> {
    if path.is_empty() {
        return Ok(haulmon_core::site::Site::default_site());
    }
    let text =
        haulmon_core::side_file::read_to_string(std::path::Path::new(path)).map_err(|source| {
            ReplayError::SiteFile {
                path: path.to_string(),
                source,
            }
        })?;
    Ok(haulmon_core::site::Site::parse(&text, path)?)
}

/// Where replay reads its logs (parse, check, merge).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ReadAhead {
    /// On a thread of its own when there is a core for it: with the recording off (two busy threads),
    /// or with three cores or more. With the recorder too on two cores, three busy threads were slower
    /// than two (synth week, default config: 4.2-4.8 s against 4.0-4.1 s).
    #[default]
    Auto,
    /// On the analysis thread.
    Inline,
    /// On a thread of its own.
    Thread,
}

pub struct ReplayOptions {
    pub out_dir: PathBuf,
    /// Show a progress bar (only honoured when stderr is a terminal).
    pub progress: bool,
    /// Where the logs are read; outputs are the same either way.
    pub read_ahead: ReadAhead,
    /// Fitted predictors (`haulmon fit` output) that replace the config's for the same model and state.
    pub predictors: Vec<Predictor>,
}

/// Where a replay wrote its outputs.
pub struct ReplayOutputs {
    pub summary: Summary,
    /// Per-segment report (empty when segments are disabled).
    pub segments: Vec<crate::analyze::segments::SegmentReport>,
    /// Segments that reached the work-order priority during the replay, in sample order.
    pub crossings: Vec<crate::analyze::segments::Crossing>,
    pub alerts: PathBuf,
    pub summary_json: PathBuf,
    pub recording: Option<PathBuf>,
    pub rejected: PathBuf,
}

pub fn replay(
    config: &Config,
    logs: &[PathBuf],
    opts: &ReplayOptions,
) -> Result<ReplayOutputs, ReplayError> {
    if logs.is_empty() {
        return Err(ReplayError::NoInput);
    }
    let _span = tracing::info_span!("replay", files = logs.len()).entered();
    refuse_logs_among_outputs(logs, &opts.out_dir)?;
    let fleet = Arc::new(Fleet::from_config(config));
    let schema = Arc::new(RowSchema::new(config, fleet.clone()));
    let merge = LogMerge::open(logs, schema)?;

    let out = &opts.out_dir;
    crate::engine::create_out_dir(out)?;
    let mut sinks = Sinks::in_folder(out, OpenMode::Create)?;
    let (alerts_path, rejected_path) = (sinks.alerts_path.clone(), sinks.rejected_path.clone());
    let summary_path = out.join("summary.json");
    let recording_path = out.join("recording.mcap");
    sinks.recording = if config.recording.enabled {
        let r = Recorder::create(
            &recording_path,
            &config.site_id,
            fleet.len(),
            &config.recording,
            4 << 20,
        )
        .map_err(out_err(&recording_path))?;
        Some(Recording {
            thread: RecorderThread::spawn(r, fleet.clone()),
            path: recording_path.clone(),
        })
    } else {
        None
    };

    let progress = progress_bar(opts.progress, merge.total_bytes);
    let predictors = merge_predictors(&config.mlr.predictors, &opts.predictors);
    let sites = replay_sites(config, logs, out)?;
    let mut engine = Engine::new(
        config,
        fleet.clone(),
        &predictors,
        sites.first.as_ref(),
        sinks,
    );
    engine.set_calibration_cache(CalibrationCache::from_config(
        &config.calibration_cache,
        None,
    ));
    let mut later = sites.later.into_iter().peekable();
    // Read ahead only now: a learning pass (`replay_sites`) has read the logs already.
    let threaded = match opts.read_ahead {
        ReadAhead::Thread => true,
        ReadAhead::Inline => false,
        ReadAhead::Auto => {
            !config.recording.enabled
                || std::thread::available_parallelism().is_ok_and(|n| n.get() >= 3)
        }
    };
    let mut reader = if threaded {
        Reader::Thread(ReaderThread::spawn(merge))
    } else {
        Reader::Inline(Box::new(merge), None)
    };
    let mut batch: Vec<StrutSample> = Vec::with_capacity(BATCH);
    while let Some(chunk) = reader.next_chunk() {
        // Rows rejected while the chunk was read: they go to rejected.csv, whose order is the reader's.
        for r in &chunk.rejected {
            engine.reject(r)?;
        }
        for &s in &chunk.samples {
            // A network learned again applies from its window's first sample on.
            if let Some(&(from_ms, _)) = later.peek() {
                if s.time_ms >= from_ms {
                    engine.accept(&batch)?;
                    batch.clear();
                    let (_, site) = later.next().expect("peeked");
                    engine.update_site(&site)?;
                }
            }
            batch.push(s);
            if batch.len() == BATCH {
                engine.accept(&batch)?;
                batch.clear();
                if let Some(p) = &progress {
                    p.set_position(chunk.bytes_read);
                }
            }
        }
    }
    // The reader's end: the merge (for its unusable files), or the error that stopped it.
    let mut merge = reader.finish()?;
    engine.finish(&batch)?;
    let crossings = engine.take_crossings();
    if let Some(p) = &progress {
        p.finish_and_clear();
    }

    let inputs = logs.iter().map(|p| p.display().to_string()).collect();
    let reports = engine.write_reports(out, inputs, std::mem::take(&mut merge.unusable_files))?;
    engine.close(&reports.summary_text)?;
    let summary = reports.summary;
    tracing::info!(
        read = summary.rows.read,
        accepted = summary.rows.accepted,
        rejected = summary.rows.rejected,
        alerts = summary.alerts_total,
        "replay finished"
    );
    Ok(ReplayOutputs {
        summary,
        segments: reports.segments,
        crossings,
        alerts: alerts_path,
        summary_json: summary_path,
        recording: config.recording.enabled.then_some(recording_path),
        rejected: rejected_path,
    })
}

/// What the reader thread hands the analysis: up to [`BATCH`] accepted samples in merge order, the rows
/// rejected while they were read, and how far into the input it was.
struct Chunk {
    samples: Vec<StrutSample>,
    rejected: Vec<RejectedRow>,
    bytes_read: u64,
}

/// The most bytes of rejected rows' text in one chunk (beside [`BATCH`] rows).
const MAX_CHUNK_REJECTED_BYTES: usize = 4 << 20;

/// Read the next chunk: full, or the last one (then `true`).
fn read_chunk(merge: &mut LogMerge) -> Result<(Chunk, bool), LogError> {
    let mut chunk = Chunk {
        samples: Vec::with_capacity(BATCH),
        rejected: Vec::new(),
        bytes_read: 0,
    };
    let mut rejected_bytes = 0;
    let last = loop {
        match merge.next_into(&mut chunk.samples)? {
            Some(Next::Accepted) if chunk.samples.len() == BATCH => break false,
            Some(Next::Accepted) => {}
            Some(Next::Rejected(r)) => {
                rejected_bytes += r.raw.len();
                chunk.rejected.push(r);
                // A file of rejected rows holds no more of them in memory than of samples, and no
                // more than some megabytes of their text (rows of a 1 MB field, 2,048 to a chunk and a
                // few chunks in flight, took 2.9 GB: found from outside on #37).
                if chunk.rejected.len() == BATCH || rejected_bytes >= MAX_CHUNK_REJECTED_BYTES {
                    break false;
                }
            }
            None => break true,
        }
    };
    chunk.bytes_read = merge.bytes_read();
    Ok((chunk, last))
}

/// The logs' chunks, read on the analysis thread or ahead of it on a thread of their own.
enum Reader {
    /// The merge, and once it is done the outcome of its last read.
    Inline(Box<LogMerge>, Option<Result<(), LogError>>),
    Thread(ReaderThread),
}

impl Reader {
    /// The next chunk; None at the end of the input or at a read error ([`Reader::finish`] says which).
    fn next_chunk(&mut self) -> Option<Chunk> {
        match self {
            Reader::Inline(_, Some(_)) => None,
            Reader::Inline(merge, end) => match read_chunk(merge) {
                Ok((chunk, last)) => {
                    if last {
                        *end = Some(Ok(()));
                    }
                    Some(chunk)
                }
                Err(e) => {
                    *end = Some(Err(e));
                    None
                }
            },
            Reader::Thread(t) => t.chunks.recv().ok(),
        }
    }

    /// The merge (for its unusable files), or the error that stopped the reading.
    fn finish(self) -> Result<LogMerge, LogError> {
        match self {
            Reader::Inline(merge, end) => end.unwrap_or(Ok(())).map(|()| *merge),
            Reader::Thread(t) => t.join(),
        }
    }
}

/// The merge of the logs read on a thread of its own, ahead of the analysis by at most a few chunks.
struct ReaderThread {
    chunks: std::sync::mpsc::Receiver<Chunk>,
    handle: std::thread::JoinHandle<Result<LogMerge, LogError>>,
}

impl ReaderThread {
    /// Chunks in flight at most (each up to 4,096 samples, ~0.4 MB, and as many rejected rows).
    const DEPTH: usize = 4;

    fn spawn(mut merge: LogMerge) -> ReaderThread {
        let (tx, chunks) = std::sync::mpsc::sync_channel::<Chunk>(Self::DEPTH);
        let handle = std::thread::Builder::new()
            .name("reader".into())
            .spawn(move || {
                loop {
                    let (chunk, last) = read_chunk(&mut merge)?;
                    // A closed channel: the analysis stopped on an error of its own.
                    if tx.send(chunk).is_err() || last {
                        return Ok(merge);
                    }
                }
            })
            .expect("spawn the reader thread");
        ReaderThread { chunks, handle }
    }

    /// Wait for the reader: its merge, or the error that ended the reading.
    fn join(self) -> Result<LogMerge, LogError> {
        drop(self.chunks);
        self.handle
            .join()
            .unwrap_or_else(|panic| std::panic::resume_unwind(panic))
    }
}

fn progress_bar(wanted: bool, total: u64) -> Option<indicatif::ProgressBar> {
    if !wanted || !std::io::stderr().is_terminal() {
        return None;
    }
    let p = indicatif::ProgressBar::new(total);
    p.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:40} {bytes}/{total_bytes} {bytes_per_sec} eta {eta}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    Some(p)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    #[test]
    fn a_learned_site_is_made_by_replay_and_refused_where_there_are_no_logs_to_learn_from() {
        let mut config = Config::default();
        config.segments.site = LEARN_SITE.into();
        // A caller that needs a file (not replay, not the daemon, which learn): a clear error.
        let e = segment_site(&config).unwrap_err().to_string();
        assert!(e.contains("haulmon site learn"), "{e}");
        config.segments.enabled = false;
        assert!(segment_site(&config).unwrap().is_none());
    }

    /// The shipped sample's logs, sorted.
    fn sample_logs() -> Vec<PathBuf> {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../replay-data");
        let mut logs: Vec<PathBuf> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|x| x == "csv"))
            .collect();
        logs.sort();
        logs
    }

    /// The logs read ahead on their own thread give, byte for byte, what reading them on the analysis
    /// thread gives: every output file, with rejected rows among the samples (a log with broken rows
    /// between good ones) and with the road network learned again mid-run (a batch cut where the next
    /// window starts).
    #[test]
    fn reading_ahead_on_a_thread_changes_no_output() {
        let dir = tempfile::tempdir().unwrap();
        let mut logs = sample_logs();
        let first = std::fs::read_to_string(&logs[0]).unwrap();
        let mut lines = first.lines();
        let mut broken = format!("{}\n", lines.next().unwrap());
        for (i, line) in lines.take(9_000).enumerate() {
            if i % 7 == 3 {
                broken += &line.replacen(',', ",garbage,", 3);
            } else {
                broken += line;
            }
            broken.push('\n');
        }
        let broken_log = dir.path().join("HT101_broken.csv");
        std::fs::write(&broken_log, broken).unwrap();
        logs.push(broken_log);
        let mut plain = Config::default();
        plain.calibration_cache.dir = dir.path().join("cal").display().to_string();
        let mut learn = plain.clone();
        learn.segments.site = LEARN_SITE.into();
        learn.roads.relearn_days = 1.0;
        for (name, config) in [("default", plain), ("learn", learn)] {
            let run = |mode: ReadAhead| {
                let out = dir.path().join(format!("{name}-{mode:?}"));
                let o = replay(
                    &config,
                    &logs,
                    &ReplayOptions {
                        out_dir: out.clone(),
                        progress: false,
                        predictors: Vec::new(),
                        read_ahead: mode,
                    },
                )
                .unwrap();
                let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(&out)
                    .unwrap()
                    .map(|e| e.unwrap())
                    .map(|e| {
                        let name = e.file_name().to_string_lossy().into_owned();
                        (name, std::fs::read(e.path()).unwrap())
                    })
                    .collect();
                files.sort();
                (o.summary.rows.rejected, files)
            };
            let (rejected, inline) = run(ReadAhead::Inline);
            assert!(rejected > 1_000, "{name}: {rejected} rejected rows");
            assert!(inline.iter().any(|(f, _)| f == "recording.mcap"), "{name}");
            if name == "learn" {
                let scratch = dir.path().join("sites");
                std::fs::create_dir_all(&scratch).unwrap();
                let later = replay_sites(&config, &logs, &scratch).unwrap().later;
                assert_eq!(
                    later.len(),
                    1,
                    "the network learned again for the second day"
                );
            }
            let (_, thread) = run(ReadAhead::Thread);
            assert_eq!(
                thread.iter().map(|f| &f.0).collect::<Vec<_>>(),
                inline.iter().map(|f| &f.0).collect::<Vec<_>>(),
                "{name}"
            );
            for (a, b) in thread.iter().zip(&inline) {
                assert!(a.1 == b.1, "{name}: {} differs", a.0);
            }
        }
    }

    /// The shipped sample's accepted samples, in replay's order.
    fn sample_samples(config: &Config) -> Vec<StrutSample> {
        let logs = sample_logs();
        let fleet = Arc::new(Fleet::from_config(config));
        let mut merge = LogMerge::open(&logs, Arc::new(RowSchema::new(config, fleet))).unwrap();
        let mut all = Vec::new();
        while merge.next_into(&mut all).unwrap().is_some() {}
        all
    }

    /// The default config without a recording, with rough-road events made common (a lower
    /// threshold) and an opening priority that many segments reach (0.2: about 50 on the sample).
    fn common_rough_roads() -> Config {
        let mut config = Config::default();
        config.recording.enabled = false;
        config.segments.work_order_priority = 0.2;
        config.thresholds.rough_road_dynamic_kpa = 600.0;
        config.thresholds.rough_road_release_kpa = 400.0;
        config
    }

    /// Where a work order becomes due must not depend on how the samples were cut into batches
    /// (replay's 4096, the daemon's publisher batches), with rough-road events made common, closing
    /// across batch edges (they no longer weigh in the opening rule; how the trucks' samples may
    /// interleave as well: `analyze::segments` tests).
    #[test]
    fn segments_cross_the_order_priority_at_the_same_sample_whatever_the_batches() {
        let dir = tempfile::tempdir().unwrap();
        let config = common_rough_roads();
        let samples = sample_samples(&config);
        let site = segment_site(&config).unwrap();
        let fleet = Arc::new(Fleet::from_config(&config));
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
            let rough = engine.summary(Vec::new(), Vec::new()).alerts_by_kind;
            (engine.take_crossings(), rough)
        };
        let (whole, kinds) = run(BATCH);
        assert!(
            kinds.get("rough_road").copied().unwrap_or(0) > 50,
            "rough-road events to interleave: {kinds:?}"
        );
        assert!(whole.len() >= 5, "{} crossings", whole.len());
        for batch in [1, 97, 256] {
            assert_eq!(run(batch).0, whole, "batches of {batch}");
        }
    }

    /// The daemon's snapshot must bring the analysis back bit for bit: a run cut at a batch edge, its
    /// state saved and loaded into a fresh engine that goes on with the rest, writes the alerts, summary
    /// and segment report that one uninterrupted run writes, and ends in the same state. The cuts fall
    /// where events, payload cycles and segment passes are open, with rough-road events made common.
    #[test]
    fn a_run_restored_from_its_saved_state_ends_as_an_uninterrupted_one() {
        use haulmon_core::snapshot::Reader;
        let dir = tempfile::tempdir().unwrap();
        let config = common_rough_roads();
        let samples = sample_samples(&config);
        let site = segment_site(&config).unwrap();
        let fleet = Arc::new(Fleet::from_config(&config));
        let engine = |name: &str| {
            let out = dir.path().join(name);
            std::fs::create_dir_all(&out).unwrap();
            let e = Engine::new(
                &config,
                fleet.clone(),
                &config.mlr.predictors,
                site.as_ref(),
                Sinks::in_folder(&out, OpenMode::Create).unwrap(),
            );
            (e, out)
        };
        let state = |e: &Engine| {
            let mut b = Vec::new();
            e.save_state(&mut b);
            b
        };
        // Reports and the final state of one uninterrupted run.
        let finish = |mut e: Engine, out: &std::path::Path| {
            e.finish(&[]).unwrap();
            let end = state(&e);
            let r = e.write_reports(out, Vec::new(), Vec::new()).unwrap();
            let (segments, _) = r.segment_texts.unwrap();
            e.close(&r.summary_text).unwrap();
            (end, r.summary_text, segments)
        };
        let (mut whole, whole_out) = engine("whole");
        for chunk in samples.chunks(256) {
            whole.accept(chunk).unwrap();
        }
        // As a set: where a batch edge falls changes the order of one batch's alerts, nothing else.
        let alerts = |out: &std::path::Path| {
            let text = std::fs::read_to_string(out.join("alerts.jsonl")).unwrap();
            text.lines().map(str::to_string).collect::<Vec<_>>()
        };
        let (whole_end, whole_summary, whole_segments) = finish(whole, &whole_out);
        let mut whole_alerts = alerts(&whole_out);
        whole_alerts.sort();
        for cut in [
            samples.len() / 3 / 256 * 256,
            samples.len() / 2 / 256 * 256 + 97,
        ] {
            let (mut before, before_out) = engine(&format!("before{cut}"));
            for chunk in samples[..cut].chunks(256) {
                before.accept(chunk).unwrap();
            }
            let saved = state(&before);
            before.close("{}").unwrap();
            let (mut after, after_out) = engine(&format!("after{cut}"));
            let mut r = Reader::new(&saved);
            after.load_state(&mut r).unwrap();
            assert_eq!(r.remaining(), 0);
            assert!(state(&after) == saved, "saved again, it must not change");
            for chunk in samples[cut..].chunks(256) {
                after.accept(chunk).unwrap();
            }
            let (end, summary, segments) = finish(after, &after_out);
            let mut got = alerts(&before_out);
            got.extend(alerts(&after_out));
            got.sort();
            let first_difference = got.iter().zip(&whole_alerts).find(|(a, b)| a != b);
            assert_eq!(first_difference, None, "cut at {cut}");
            assert_eq!(got.len(), whole_alerts.len(), "cut at {cut}");
            assert_eq!(summary, whole_summary, "cut at {cut}");
            assert_eq!(segments, whole_segments, "cut at {cut}");
            assert!(end == whole_end, "cut at {cut}: the final states differ");
        }
        assert!(whole_alerts.len() > 50);
    }
}
