//! Replay wiring: logs → merge → batches → analyzers → sinks.
//!
//! Reading, the analyzers and the alert and rejected-row writers run on the calling thread; the MCAP
//! recorder has a thread of its own behind a bounded channel (zstd compresses on that thread, without
//! worker threads of its own). Replay applies back-pressure (the reader pulls the next row only when the
//! previous batch is done, and a full recorder channel blocks) and never drops.

use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::analyze::{Analyzers, Event};
use crate::sink::alerts::{AlertRecord, AlertWriter};
use crate::sink::recorder::{Recorder, RecorderThread};
use crate::sink::rejected::RejectedWriter;
use crate::sink::summary::{RowCounts, Summary, SummaryInputs, TruckCounts};
use haulmon_core::config::Config;
use haulmon_core::fleet::Fleet;
use haulmon_core::sample::StrutSample;
use haulmon_ingest::csv::{LogError, RowSchema};
use haulmon_ingest::{LogMerge, Next};
use haulmon_models::predictor::{merge_predictors, Predictor};

/// Samples per batch: large enough to amortise per-batch work, small enough to stay in cache.
pub const BATCH: usize = 4096;

#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error(transparent)]
    Log(#[from] LogError),
    #[error("cannot write {path}: {source}")]
    Output {
        path: String,
        #[source]
        source: std::io::Error,
    },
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
}

/// The site of the segment analysis when `[segments]` is enabled, with `truck_routes` checked against its
/// routes. Replay and the live daemon both use it.
pub fn segment_site(config: &Config) -> Result<Option<haulmon_core::site::Site>, ReplayError> {
    if !config.segments.enabled {
        return Ok(None);
    }
    let site = load_site(&config.segments.site)?;
    for (truck, route) in &config.segments.truck_routes {
        if !site.routes.iter().any(|r| &r.name == route) {
            let names: Vec<&str> = site.routes.iter().map(|r| r.name.as_str()).collect();
            return Err(ReplayError::NoSuchRoute {
                truck: truck.clone(),
                route: route.clone(),
                routes: names.join(", "),
            });
        }
    }
    Ok(Some(site))
}

/// Write segments.json and segments.geojson into `out` (when segments are on); returns the report.
pub fn write_segment_reports(
    out: &Path,
    analyzers: &Analyzers,
) -> Result<Vec<crate::analyze::segments::SegmentReport>, ReplayError> {
    let Some(seg) = analyzers.segments.as_ref() else {
        return Ok(Vec::new());
    };
    let segments = seg.report();
    let seg_path = out.join("segments.json");
    let text = serde_json::to_string_pretty(&segments).expect("segments serialise");
    write_atomically(&seg_path, format!("{text}\n").as_bytes()).map_err(out_err(&seg_path))?;
    let geo_path = out.join("segments.geojson");
    let geo =
        serde_json::to_string(&crate::analyze::segments::geojson(&segments)).expect("geojson");
    write_atomically(&geo_path, format!("{geo}\n").as_bytes()).map_err(out_err(&geo_path))?;
    Ok(segments)
}

/// Write through a temporary file and a rename, so a reader (`haulmon serve` on the live daemon's folder)
/// never sees half a report.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    std::fs::write(&tmp, bytes)?;
    std::fs::rename(&tmp, path)
}

/// The site whose routes define the segments: a file, or the built-in one for "".
fn load_site(path: &str) -> Result<haulmon_core::site::Site, ReplayError> {
    if path.is_empty() {
        return Ok(haulmon_core::site::Site::default_site());
    }
    let text = std::fs::read_to_string(path).map_err(|source| ReplayError::SiteFile {
        path: path.to_string(),
        source,
    })?;
    Ok(haulmon_core::site::Site::parse(&text, path)?)
}

pub struct ReplayOptions {
    pub out_dir: PathBuf,
    /// Show a progress bar (only honoured when stderr is a terminal).
    pub progress: bool,
    /// Fitted predictors (`haulmon fit` output) that replace the config's for the same model and state.
    pub predictors: Vec<Predictor>,
}

/// Where a replay wrote its outputs.
pub struct ReplayOutputs {
    pub summary: Summary,
    /// Per-segment report (empty when segments are disabled).
    pub segments: Vec<crate::analyze::segments::SegmentReport>,
    pub alerts: PathBuf,
    pub summary_json: PathBuf,
    pub recording: Option<PathBuf>,
    pub rejected: PathBuf,
}

fn out_err(path: &Path) -> impl Fn(std::io::Error) -> ReplayError + '_ {
    move |source| ReplayError::Output {
        path: path.display().to_string(),
        source,
    }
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
    let fleet = Arc::new(Fleet::from_config(config));
    let schema = Arc::new(RowSchema::new(config, fleet.clone()));
    let mut merge = LogMerge::open(logs, schema)?;

    let out = &opts.out_dir;
    std::fs::create_dir_all(out).map_err(out_err(out))?;
    let alerts_path = out.join("alerts.jsonl");
    let rejected_path = out.join("rejected.csv");
    let summary_path = out.join("summary.json");
    let recording_path = out.join("recording.mcap");
    let mut alerts = AlertWriter::create(&alerts_path).map_err(out_err(&alerts_path))?;
    let mut rejected = RejectedWriter::create(&rejected_path)
        .map_err(|e| std::io::Error::other(e.to_string()))
        .map_err(out_err(&rejected_path))?;
    let mut recorder = if config.recording.enabled {
        let r = Recorder::create(
            &recording_path,
            &config.site_id,
            fleet.len(),
            config.recording.zstd_level,
            4 << 20,
        )
        .map_err(out_err(&recording_path))?;
        Some(RecorderThread::spawn(r, fleet.clone()))
    } else {
        None
    };

    let progress = progress_bar(opts.progress, merge.total_bytes);
    let predictors = merge_predictors(&config.mlr.predictors, &opts.predictors);
    let site = segment_site(config)?;
    let mut analyzers = Analyzers::new(config, fleet.clone(), &predictors, site.as_ref());
    let mut rows = RowCounts::default();
    let mut counts = vec![TruckCounts::default(); fleet.len()];
    let mut alerts_by_kind: BTreeMap<String, u64> = BTreeMap::new();
    let mut batch: Vec<StrutSample> = Vec::with_capacity(BATCH);
    let mut events: Vec<Event> = Vec::new();

    let mut emit = |events: &mut Vec<Event>,
                    alerts: &mut AlertWriter,
                    recorder: &mut Option<RecorderThread>|
     -> Result<(), ReplayError> {
        // Analyzers run one after another over a batch; order what they found by time so the file reads
        // chronologically within each batch.
        crate::analyze::event::sort_chronologically(events);
        for e in events.drain(..) {
            let rec = AlertRecord::from_event(&e, &fleet, &config.site_id);
            crate::sink::alerts::count_kind(&mut alerts_by_kind, rec.kind);
            alerts.write(&rec).map_err(out_err(&alerts_path))?;
            if let Some(r) = recorder {
                r.write_alert(&rec, e.start_ms)
                    .map_err(out_err(&recording_path))?;
            }
        }
        Ok(())
    };

    let flush = |batch: &mut Vec<StrutSample>,
                 analyzers: &mut Analyzers,
                 events: &mut Vec<Event>,
                 recorder: &mut Option<RecorderThread>|
     -> Result<(), ReplayError> {
        let derived = analyzers.feed(batch, events);
        if let Some(r) = recorder {
            r.write_samples(batch, derived)
                .map_err(out_err(&recording_path))?;
        }
        batch.clear();
        Ok(())
    };

    loop {
        // Accepted samples go straight into the batch.
        match merge.next_into(&mut batch)? {
            Some(Next::Accepted) => {
                rows.read += 1;
                rows.accepted += 1;
                if let Some(s) = batch.last() {
                    counts[s.truck as usize].count(s);
                }
                if batch.len() == BATCH {
                    flush(&mut batch, &mut analyzers, &mut events, &mut recorder)?;
                    emit(&mut events, &mut alerts, &mut recorder)?;
                    if let Some(p) = &progress {
                        p.set_position(merge.bytes_read());
                    }
                }
            }
            Some(Next::Rejected(r)) => {
                rows.read += 1;
                rows.rejected += 1;
                *rows
                    .rejected_by_reason
                    .entry(r.reason.code().to_string())
                    .or_default() += 1;
                tracing::debug!(file = %r.file, line = r.line, reason = %r.reason, "rejected row");
                rejected
                    .write(&r)
                    .map_err(|e| std::io::Error::other(e.to_string()))
                    .map_err(out_err(&rejected_path))?;
            }
            None => break,
        }
    }
    flush(&mut batch, &mut analyzers, &mut events, &mut recorder)?;
    analyzers.finish(&mut events);
    emit(&mut events, &mut alerts, &mut recorder)?;
    if let Some(p) = &progress {
        p.finish_and_clear();
    }

    let summary = Summary::build(SummaryInputs {
        site: &config.site_id,
        inputs: logs.iter().map(|p| p.display().to_string()).collect(),
        rows,
        unusable_files: std::mem::take(&mut merge.unusable_files),
        alerts_by_kind,
        counts: &counts,
        analyzers: &analyzers,
        fleet: &fleet,
    });
    let segments = write_segment_reports(out, &analyzers)?;
    let summary_text = serde_json::to_string_pretty(&summary).expect("summary serialises");
    std::fs::write(&summary_path, format!("{summary_text}\n")).map_err(out_err(&summary_path))?;
    alerts.finish().map_err(out_err(&alerts_path))?;
    rejected.finish().map_err(out_err(&rejected_path))?;
    let recording = match recorder {
        Some(r) => {
            r.finish(&summary_text).map_err(out_err(&recording_path))?;
            Some(recording_path)
        }
        None => None,
    };
    tracing::info!(
        read = summary.rows.read,
        accepted = summary.rows.accepted,
        rejected = summary.rows.rejected,
        alerts = summary.alerts_total,
        "replay finished"
    );
    Ok(ReplayOutputs {
        summary,
        segments,
        alerts: alerts_path,
        summary_json: summary_path,
        recording,
        rejected: rejected_path,
    })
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
