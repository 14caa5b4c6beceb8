//! The run engine: the one code path from accepted and rejected samples to alerts, rejected rows, the
//! recording, the counters and the reports. Replay and the live daemon are two loops over their sources
//! that drive it (docs/ARCHITECTURE.md), so "live gives the same alerts as replay" rests on one piece of
//! code, not two copies kept equal.
//!
//! Per batch: [`Engine::accept`] counts the samples, runs the analyzers, records the samples, and writes
//! the alerts the batch completed, in time order ([`Engine::new_alerts`] lists them for a caller that also
//! publishes them). [`Engine::reject`] counts and keeps a rejected row. [`Engine::finish`] closes the
//! events still open at the end of input; [`Engine::write_reports`] writes summary.json and the
//! segment reports (atomically, so a reader never sees half a file).

use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use haulmon_core::config::Config;
use haulmon_core::fleet::Fleet;
use haulmon_core::sample::StrutSample;
use haulmon_core::site::Site;
use haulmon_core::snapshot::{load_exactly, Reader, Snap, SnapError};
use haulmon_ingest::RejectedRow;
use haulmon_models::predictor::Predictor;

use crate::analyze::segments::{geojson, SegmentReport};
use crate::analyze::{event, Analyzers, Event};
use crate::durable::write_atomically;
use crate::sink::alerts::{count_kind, AlertRecord, AlertWriter};
use crate::sink::recorder::RecorderThread;
use crate::sink::rejected::RejectedWriter;
use crate::sink::rotated::{LogPosition, RotatedLog, Rotation};
use crate::sink::summary::{RowCounts, Summary, SummaryInputs, TruckCounts};

/// The most bytes of rejected rows a replay keeps in rejected.csv (beside `log.max_rejected_rows`); the
/// rest are counted as `rows.rejected_not_kept`. The daemon keeps all, in rotated parts.
pub const MAX_REJECTED_BYTES: u64 = 1 << 30;

/// An output the engine could not write, with the file and the OS cause.
#[derive(Debug, thiserror::Error)]
#[error("cannot write {path}: {source}")]
pub struct EngineError {
    pub path: String,
    #[source]
    pub source: std::io::Error,
}

/// A write of the files an engine writes as it goes that failed while it holds what it cannot write
/// ([`Engine::hold_what_cannot_be_written`], the daemon): nothing was lost, and the caller counts it.
#[derive(Debug)]
pub struct WriteFault {
    /// Which output: `alerts`, `rejected` or `recording` (the `file` label of the daemon's
    /// `haulmon_write_errors_total`).
    pub file: &'static str,
    pub path: PathBuf,
    pub error: std::io::Error,
}

/// A recording the engine stopped after its writer failed (a full disk), for the caller to resume in a
/// new file ([`Engine::take_stopped_recording`]).
#[derive(Debug)]
pub struct StoppedRecording {
    pub path: PathBuf,
    pub error: std::io::Error,
    /// Samples accepted when it stopped: the ones after it are not in it.
    pub accepted_samples: u64,
}

/// Create the output folder `path` (`--out`), with a plain answer when it names an existing file
/// (the OS would say only "File exists").
pub fn create_out_dir(path: &Path) -> Result<(), EngineError> {
    if path.exists() && !path.is_dir() {
        return Err(EngineError {
            path: path.display().to_string(),
            source: std::io::Error::new(
                std::io::ErrorKind::NotADirectory,
                "it is a file, and the output must go to a folder",
            ),
        });
    }
    std::fs::create_dir_all(path).map_err(out_err(path))
}

pub(crate) fn out_err(path: &Path) -> impl Fn(std::io::Error) -> EngineError + '_ {
    move |source| EngineError {
        path: path.display().to_string(),
        source,
    }
}

/// The files an engine writes as it goes: alerts.jsonl, rejected.csv and (optionally) the recording.
pub struct Sinks {
    pub alerts: AlertWriter,
    pub alerts_path: PathBuf,
    pub rejected: RejectedWriter,
    pub rejected_path: PathBuf,
    /// incidents.jsonl (docs/INCIDENTS.md).
    pub incidents: AlertWriter,
    pub incidents_path: PathBuf,
    /// minutes.jsonl: the per-minute aggregates per truck (docs/OUTPUTS.md).
    pub minutes: AlertWriter,
    pub minutes_path: PathBuf,
    /// The recording; `None` with `recording.enabled = false` (or until the daemon has rebuilt its state,
    /// see [`Engine::replace_recording`]).
    pub recording: Option<Recording>,
}

/// Where alerts.jsonl, rejected.csv, incidents.jsonl and minutes.jsonl end, in that order.
pub type LogEnds = (LogPosition, LogPosition, LogPosition, LogPosition);

/// How [`Sinks::in_folder`] opens alerts.jsonl and rejected.csv.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OpenMode {
    /// New files (replay).
    Create,
    /// Appended to, kept across restarts (the daemon).
    Append,
}

impl Sinks {
    /// alerts.jsonl and rejected.csv in the output folder `out`, without a recording yet.
    pub fn in_folder(out: &Path, mode: OpenMode) -> Result<Sinks, EngineError> {
        let alerts_path = out.join("alerts.jsonl");
        let rejected_path = out.join("rejected.csv");
        let incidents_path = out.join("incidents.jsonl");
        let minutes_path = out.join("minutes.jsonl");
        let (alerts, rejected, incidents, minutes) = match mode {
            OpenMode::Create => (
                AlertWriter::create(&alerts_path),
                RejectedWriter::create(&rejected_path),
                AlertWriter::create(&incidents_path),
                AlertWriter::create(&minutes_path),
            ),
            OpenMode::Append => (
                AlertWriter::append(&alerts_path),
                RejectedWriter::append(&rejected_path),
                AlertWriter::append(&incidents_path),
                AlertWriter::append(&minutes_path),
            ),
        };
        Ok(Sinks {
            minutes: minutes.map_err(out_err(&minutes_path))?,
            minutes_path,
            incidents: incidents.map_err(out_err(&incidents_path))?,
            incidents_path,
            alerts: alerts.map_err(out_err(&alerts_path))?,
            rejected: rejected
                .map_err(|e| std::io::Error::other(e.to_string()))
                .map_err(out_err(&rejected_path))?,
            alerts_path,
            rejected_path,
            recording: None,
        })
    }
}

/// An MCAP recording being written on its own thread, and its file.
pub struct Recording {
    pub thread: RecorderThread,
    pub path: PathBuf,
}

pub struct Engine {
    site_id: String,
    fleet: Arc<Fleet>,
    analyzers: Analyzers,
    incidents: crate::incidents::IncidentLayer,
    /// The incident records the last `accept` or `finish` wrote.
    new_incidents: Vec<crate::incidents::IncidentRecord>,
    events: Vec<Event>,
    rows: RowCounts,
    counts: Vec<TruckCounts>,
    alerts_by_kind: BTreeMap<String, u64>,
    sinks: Sinks,
    /// Ids already in alerts.jsonl (a restarted daemon): such alerts are counted, not written again.
    written_ids: Option<HashSet<String>>,
    /// The alerts the last `accept` or `finish` wrote.
    new_alerts: Vec<AlertRecord>,
    /// Alerts not written because alerts.jsonl already held them, since the start.
    deduplicated: u64,
    /// `segments.max_unmatched_share` (None with segments off or at 1: never warn).
    unmatched_limit: Option<f64>,
    /// The daemon's mode: a failed write of alerts.jsonl, rejected.csv or the recording is held and
    /// reported in `faults` instead of returned (replay returns it and stops).
    hold: bool,
    faults: Vec<WriteFault>,
    stopped_recording: Option<StoppedRecording>,
    /// Incident record keys (`id#seq`) already in incidents.jsonl (a restarted daemon).
    written_incidents: Option<HashSet<String>>,
    /// Minute records (`truck@minute_ms#samples`) already in minutes.jsonl (a restarted daemon).
    written_minutes: Option<HashSet<String>>,
    /// Each truck's id as a JSON string, for minutes.jsonl.
    minute_names: Vec<String>,
    /// The trucks whose input is ending, while `finish` / `finish_trucks` emits.
    finishing: Option<HashSet<u32>>,
    /// `log.max_rejected_rows`: rejected rows a replay keeps in rejected.csv (the rest are counted).
    max_rejected_rows: u64,
    /// Bytes of rejected rows kept so far (replay stops keeping them at [`MAX_REJECTED_BYTES`]).
    rejected_bytes_kept: u64,
}

/// The trucks `only` picks, as a set.
fn only_set(only: &dyn Fn(u32) -> bool, n: usize) -> HashSet<u32> {
    (0..n as u32).filter(|&t| only(t)).collect()
}

impl Engine {
    pub fn new(
        config: &Config,
        fleet: Arc<Fleet>,
        predictors: &[Predictor],
        site: Option<&Site>,
        sinks: Sinks,
    ) -> Engine {
        let analyzers = Analyzers::new(config, fleet.clone(), predictors, site);
        let mut incidents =
            crate::incidents::IncidentLayer::new(config, &config.site_id, fleet.len());
        if let Some(seg) = &analyzers.segments {
            incidents.set_segment_names(seg.segment_names());
        }
        // Each truck's id as a JSON string, once, for minutes.jsonl.
        let minute_names = (0..fleet.len() as u32)
            .map(|t| serde_json::to_string(fleet.name_of(t)).expect("a string serialises"))
            .collect();
        Engine {
            site_id: config.site_id.clone(),
            analyzers,
            incidents,
            new_incidents: Vec::new(),
            counts: vec![TruckCounts::default(); fleet.len()],
            fleet,
            events: Vec::new(),
            rows: RowCounts::default(),
            alerts_by_kind: BTreeMap::new(),
            sinks,
            written_ids: None,
            new_alerts: Vec::new(),
            deduplicated: 0,
            unmatched_limit: (config.segments.enabled && config.segments.max_unmatched_share < 1.0)
                .then_some(config.segments.max_unmatched_share),
            hold: false,
            faults: Vec::new(),
            stopped_recording: None,
            written_incidents: None,
            written_minutes: None,
            minute_names,
            finishing: None,
            max_rejected_rows: config.log.max_rejected_rows,
            rejected_bytes_kept: 0,
        }
    }

    /// The daemon's mode, for a service that must outlast a full disk: a write of alerts.jsonl or
    /// rejected.csv that fails keeps what it could not write in memory, in order, for the next flush
    /// ([`Engine::retry_writes`], [`Engine::held_bytes`]); a recording whose writer fails is stopped
    /// (its chunks so far stay readable) for the caller to resume in a new file. Each failure is
    /// reported in [`Engine::take_write_faults`] instead of returned, so the analysis goes on.
    pub fn hold_what_cannot_be_written(&mut self) {
        self.hold = true;
    }

    /// The write failures since the last call (in the daemon's mode).
    pub fn take_write_faults(&mut self) -> Vec<WriteFault> {
        std::mem::take(&mut self.faults)
    }

    /// The recording stopped by a failed write since the last call (in the daemon's mode), also one
    /// whose writer failed while no batch came.
    pub fn take_stopped_recording(&mut self) -> Option<StoppedRecording> {
        if self.hold {
            let failed = self.sinks.recording.as_mut().and_then(|r| {
                let path = r.path.clone();
                r.thread.stopped_on_error().map(|e| out_err(&path)(e))
            });
            if let Some(e) = failed {
                // In the daemon's mode this stops the recording and records it; it cannot fail.
                let _ = self.recording_failed(e);
            }
        }
        self.stopped_recording.take()
    }

    /// Bytes of alerts and rejected rows written but not yet taken by their files (a full disk).
    pub fn held_bytes(&self) -> usize {
        self.sinks.alerts.held_bytes()
            + self.sinks.rejected.held_bytes()
            + self.sinks.incidents.held_bytes()
            + self.sinks.minutes.held_bytes()
    }

    /// Hand alerts.jsonl and rejected.csv what they hold; the first that fails, with the rest still
    /// held.
    pub fn retry_writes(&mut self) -> Result<(), WriteFault> {
        let fault = |file, path: &Path, error| WriteFault {
            file,
            path: path.to_path_buf(),
            error,
        };
        let alerts = self.sinks.alerts.flush();
        let alerts = alerts.map_err(|e| fault("alerts", &self.sinks.alerts_path, e));
        let rejected = self.sinks.rejected.flush();
        let rejected = rejected.map_err(|e| fault("rejected", &self.sinks.rejected_path, e));
        let incidents = self.sinks.incidents.flush();
        let incidents = incidents.map_err(|e| fault("incidents", &self.sinks.incidents_path, e));
        let minutes = self.sinks.minutes.flush();
        let minutes = minutes.map_err(|e| fault("minutes", &self.sinks.minutes_path, e));
        alerts.and(rejected).and(incidents).and(minutes)
    }

    /// In the daemon's mode, a failed write of `file` becomes a fault to report; otherwise the error.
    fn held(
        &mut self,
        file: &'static str,
        result: Result<(), EngineError>,
    ) -> Result<(), EngineError> {
        match result {
            Err(e) if self.hold => {
                self.faults.push(WriteFault {
                    file,
                    path: PathBuf::from(e.path),
                    error: e.source,
                });
                Ok(())
            }
            other => other,
        }
    }

    /// In the daemon's mode, a recording whose writer failed is stopped and reported; otherwise the
    /// error.
    fn recording_failed(&mut self, e: EngineError) -> Result<(), EngineError> {
        if !self.hold {
            return Err(e);
        }
        if let Some(r) = self.sinks.recording.take() {
            // The writer thread has ended on the error; what it wrote before stays readable as a stream.
            let _ = r.thread.finish("");
        }
        self.stopped_recording = Some(StoppedRecording {
            path: PathBuf::from(&e.path),
            error: std::io::Error::new(e.source.kind(), e.source.to_string()),
            accepted_samples: self.rows.accepted,
        });
        self.faults.push(WriteFault {
            file: "recording",
            path: PathBuf::from(e.path),
            error: e.source,
        });
        Ok(())
    }

    /// Alerts with these ids are already written (a restart): they are counted, not written again.
    pub fn skip_written(&mut self, ids: HashSet<String>) {
        self.written_ids = Some(ids);
    }

    /// Rejected rows already kept in rejected.csv by an earlier run of the same output folder, in all and
    /// by reason code: they count as read and rejected.
    pub fn restore_rejected(&mut self, total: u64, by_reason: BTreeMap<String, u64>) {
        self.rows.read += total;
        self.rows.rejected += total;
        for (code, n) in by_reason {
            *self.rows.rejected_by_reason.entry(code).or_default() += n;
        }
    }

    /// The analysis state, for the live daemon's snapshot: accepted rows, per-truck counts, alerts by
    /// kind, rejected rows by reason and every analyzer's state. Between batches only (no event is
    /// pending then).
    pub fn save_state(&self, out: &mut Vec<u8>) {
        debug_assert!(self.events.is_empty(), "between batches");
        Snap::save(&self.rows.accepted, out);
        Snap::save(&self.rows.rejected_by_reason, out);
        Snap::save(&self.counts, out);
        Snap::save(&self.alerts_by_kind, out);
        self.analyzers.save_state(out);
        self.incidents.save_state(out);
    }

    /// Take the state [`Engine::save_state`] wrote, into an engine built from the same config and fleet
    /// that has accepted nothing yet.
    pub fn load_state(&mut self, r: &mut Reader<'_>) -> Result<(), SnapError> {
        debug_assert_eq!(self.rows.accepted, 0, "a fresh engine");
        let accepted: u64 = Snap::load(r)?;
        let rejected: BTreeMap<String, u64> = Snap::load(r)?;
        self.counts = load_exactly(r, self.fleet.len(), "trucks")?;
        self.alerts_by_kind = Snap::load(r)?;
        self.analyzers.load_state(r)?;
        self.incidents.load_state(r)?;
        self.rows.read += accepted;
        self.rows.accepted += accepted;
        self.restore_rejected(rejected.values().sum(), rejected);
        Ok(())
    }

    /// Read and keep the segment analysis's calibrations in `cache` (`[calibration_cache]`); an engine
    /// starts without one.
    pub fn set_calibration_cache(&mut self, cache: crate::calibration_cache::CalibrationCache) {
        if let Some(seg) = self.analyzers.segments.as_mut() {
            seg.set_calibration_cache(cache);
        }
    }

    /// Warm-up: build what the analyzers would otherwise build on first use, so no batch waits for it.
    pub fn prepare(&mut self) {
        if let Some(seg) = self.analyzers.segments.as_mut() {
            seg.prepare(&self.fleet);
        }
    }

    /// Take the road network learned again (see `SegmentAnalyzer::update_site`); without the segment
    /// analysis, nothing to do.
    pub fn update_site(
        &mut self,
        site: &haulmon_core::site::Site,
    ) -> Result<(), crate::analyze::segments::SiteUpdateError> {
        match &mut self.analyzers.segments {
            Some(seg) => seg.update_site(site),
            None => Ok(()),
        }
    }

    /// A batch of accepted samples: counted, analysed, recorded; the alerts it completes are written.
    pub fn accept(&mut self, batch: &[StrutSample]) -> Result<(), EngineError> {
        self.feed(batch)?;
        self.emit()
    }

    fn feed(&mut self, batch: &[StrutSample]) -> Result<(), EngineError> {
        self.rows.read += batch.len() as u64;
        self.rows.accepted += batch.len() as u64;
        for s in batch {
            self.counts[s.truck as usize].count(s);
        }
        let derived = self.analyzers.feed(batch, &mut self.events);
        if let Some(r) = &mut self.sinks.recording {
            if let Err(e) = r
                .thread
                .write_samples(batch, derived)
                .map_err(out_err(&r.path))
            {
                self.recording_failed(e)?;
            }
        }
        Ok(())
    }

    /// A row or sample that failed the checks: counted by reason and kept in rejected.csv.
    pub fn reject(&mut self, row: &RejectedRow) -> Result<(), EngineError> {
        self.rows.read += 1;
        self.rows.rejected += 1;
        *self
            .rows
            .rejected_by_reason
            .entry(row.reason.code().to_string())
            .or_default() += 1;
        tracing::debug!(file = %row.file, line = row.line, reason = %row.reason, "rejected row");
        if let (Some(s), haulmon_ingest::RejectReason::TimeBackwards { previous_ms, .. }) =
            (&row.sample, &row.reason)
        {
            self.analyzers.sensor.time_went_back(s, *previous_ms);
        }
        // A replay keeps the first `max_rejected_rows` (a gzip of one bad row repeated wrote an 8 GB
        // rejected.csv, #37); the daemon keeps every one, in rejected.csv's rotated parts (its restart
        // counts them from the file).
        // and at most MAX_REJECTED_BYTES of them: rows of long fields are up to `log.max_record_bytes`
        // each (a 1.3 MB gzip of 10,000 rows of one 60 kB field wrote 1.2 GB, found from outside).
        if !self.hold
            && (self.rows.rejected > self.max_rejected_rows
                || self.rejected_bytes_kept >= MAX_REJECTED_BYTES)
        {
            self.rows.rejected_not_kept += 1;
            return Ok(());
        }
        let written = self
            .sinks
            .rejected
            .write(row)
            .map(|bytes| self.rejected_bytes_kept += bytes)
            .map_err(out_err(&self.sinks.rejected_path));
        self.held("rejected", written)
    }

    /// Hand the rejected rows written so far to the OS (the daemon does after each batch with rejects).
    pub fn flush_rejected(&mut self) -> Result<(), EngineError> {
        let flushed = self
            .sinks
            .rejected
            .flush()
            .map_err(out_err(&self.sinks.rejected_path));
        self.held("rejected", flushed)
    }

    /// End of input: the last (partial) batch, then every open event closed; the alerts of both are
    /// written together, in time order.
    pub fn finish(&mut self, last: &[StrutSample]) -> Result<(), EngineError> {
        self.feed(last)?;
        self.analyzers.finish(&|_| true, &mut self.events);
        self.emit_finishing(&|_| true)
    }

    /// The input of the trucks `only` picks ended (a live publisher's stream): close their open events
    /// and write the alerts, as [`Engine::finish`] does for all at the end of a replay.
    pub fn finish_trucks(&mut self, only: &dyn Fn(u32) -> bool) -> Result<(), EngineError> {
        self.analyzers.finish(only, &mut self.events);
        self.emit_finishing(only)
    }

    /// [`Engine::emit`] at the end of the input of the trucks `only` picks: the incident layer lets
    /// go of what it held for them.
    fn emit_finishing(&mut self, only: &dyn Fn(u32) -> bool) -> Result<(), EngineError> {
        self.finishing = Some(only_set(only, self.fleet.len()));
        let r = self.emit();
        self.finishing = None;
        r
    }

    /// Write the new alerts among the pending events, in time order (the analyzers run one after another
    /// over a batch). A kill after this returns loses none of them: the lines are with the OS.
    fn emit(&mut self) -> Result<(), EngineError> {
        self.new_alerts.clear();
        self.judge_incidents()?;
        self.write_minutes()?;
        if self.events.is_empty() {
            return Ok(());
        }
        event::sort_chronologically(&mut self.events);
        // The batch's alerts go to the recorder as one message: one each filled its queue with alerts
        // (the synth week has 57 a batch), so the analysis waited out every chunk's compression.
        let mut starts = Vec::new();
        for e in self.events.drain(..) {
            let rec = AlertRecord::from_event(&e, &self.fleet, &self.site_id);
            count_kind(&mut self.alerts_by_kind, rec.kind);
            if let Some(ids) = &mut self.written_ids {
                if !ids.insert(rec.id.clone()) {
                    self.deduplicated += 1;
                    continue;
                }
            }
            self.sinks
                .alerts
                .write(&rec)
                .map_err(out_err(&self.sinks.alerts_path))?;
            starts.push(e.start_ms);
            self.new_alerts.push(rec);
        }
        if let Some(r) = &mut self.sinks.recording {
            if !starts.is_empty() {
                let written = r.thread.write_alerts(&self.new_alerts, &starts);
                if let Err(e) = written.map_err(out_err(&r.path)) {
                    self.recording_failed(e)?;
                }
            }
        }
        let flushed = self
            .sinks
            .alerts
            .flush()
            .map_err(out_err(&self.sinks.alerts_path));
        self.held("alerts", flushed)
    }

    /// Write the minutes the batch closed to minutes.jsonl (a restarted daemon skips those it wrote
    /// before its kill: the journal after the snapshot closes them again, the same).
    fn write_minutes(&mut self) -> Result<(), EngineError> {
        if !self.analyzers.minutes.any_closed() {
            return Ok(());
        }
        let g_ref = self.analyzers.minutes.g_ref;
        for m in self.analyzers.minutes.take_closed() {
            let truck = self.fleet.name_of(m.truck);
            if let Some(keys) = &mut self.written_minutes {
                let key = crate::analyze::minutes::record_key(truck, m.minute_ms(), m.samples());
                if !keys.insert(key) {
                    continue;
                }
            }
            let name = &self.minute_names[m.truck as usize];
            self.sinks
                .minutes
                .write_line(|buf| m.write_json(name, g_ref, buf));
        }
        let flushed = self
            .sinks
            .minutes
            .flush()
            .map_err(out_err(&self.sinks.minutes_path));
        self.held("minutes", flushed)
    }

    /// Give the batch's events, sensor findings, static-bias runs and judged cycles to the incident
    /// layer, and write the incident records it makes (before the alerts: a record names only alerts
    /// of the same batch or earlier, which are written in the same flush).
    fn judge_incidents(&mut self) -> Result<(), EngineError> {
        self.new_incidents.clear();
        let a = &mut self.analyzers;
        let seg = a.segments.as_ref();
        let segment_of = |p: &haulmon_core::sample::Position| seg.and_then(|s| s.segment_at(p));
        self.incidents.update(
            crate::incidents::Inputs {
                events: &self.events,
                findings: &a.sensor.findings,
                runs: &a.bias.runs,
                cycles: &a.payload.closed,
                segment_of: &segment_of,
                clock_ms: a.clock_ms,
                watermark_ms: seg.map_or(i64::MAX, |s| s.watermark_ms()),
            },
            &self.fleet,
        );
        a.sensor.findings.clear();
        a.bias.runs.clear();
        a.payload.closed.clear();
        if let Some(only) = &self.finishing {
            let sensor = &self.analyzers.sensor;
            self.incidents.finish(
                &|t| only.contains(&t),
                &|t| sensor.last_sample_ms(t),
                &self.fleet,
            );
        }
        for rec in self.incidents.take_records() {
            if let Some(keys) = &mut self.written_incidents {
                if !keys.insert(format!("{}#{}", rec.id, rec.seq)) {
                    continue;
                }
            }
            self.sinks
                .incidents
                .write(&rec)
                .map_err(out_err(&self.sinks.incidents_path))?;
            self.new_incidents.push(rec);
        }
        if self.new_incidents.is_empty() {
            return Ok(());
        }
        // The records just written, and only those (a restart skips the ones already written), go to
        // the recording too (`/incidents`).
        if let Some(r) = &mut self.sinks.recording {
            let records = &self.new_incidents;
            if let Err(e) = r.thread.write_incidents(records).map_err(out_err(&r.path)) {
                self.recording_failed(e)?;
            }
        }
        let flushed = self
            .sinks
            .incidents
            .flush()
            .map_err(out_err(&self.sinks.incidents_path));
        self.held("incidents", flushed)
    }

    /// The incident records written by the last [`Engine::accept`] or [`Engine::finish`].
    pub fn new_incidents(&self) -> &[crate::incidents::IncidentRecord] {
        &self.new_incidents
    }

    /// The incident layer (its open incidents and counts).
    pub fn incident_layer(&self) -> &crate::incidents::IncidentLayer {
        &self.incidents
    }

    /// Incident records already in incidents.jsonl (a restart), as `id#seq`: counted, not written again.
    pub fn skip_written_incidents(&mut self, keys: HashSet<String>) {
        self.written_incidents = Some(keys);
    }

    /// Minute records already in minutes.jsonl (a restart), as `truck@minute_ms#samples`: not written
    /// again.
    pub fn skip_written_minutes(&mut self, keys: HashSet<String>) {
        self.written_minutes = Some(keys);
    }

    /// The alerts written by the last [`Engine::accept`] or [`Engine::finish`].
    pub fn new_alerts(&self) -> &[AlertRecord] {
        &self.new_alerts
    }

    /// Segments where a work order became due since the last call (the opening rule of
    /// docs/SEGMENTS.md), in the order their passes were judged (none with segments off): where work
    /// orders open without waiting for a report.
    pub fn take_crossings(&mut self) -> Vec<crate::analyze::segments::Crossing> {
        self.analyzers
            .segments
            .as_mut()
            .map_or_else(Vec::new, |s| s.take_crossings())
    }

    /// Alerts skipped since the start because alerts.jsonl already held them.
    pub fn deduplicated(&self) -> u64 {
        self.deduplicated
    }

    pub fn rows(&self) -> &RowCounts {
        &self.rows
    }

    /// Rotate alerts.jsonl and rejected.csv where `when` says so (the daemon's housekeeping); returns
    /// the parts written, as files.
    pub fn rotate_logs(&mut self, when: Rotation) -> Result<Vec<PathBuf>, EngineError> {
        let mut rotated = Vec::new();
        let s = &mut self.sinks;
        if let Some(n) = s
            .alerts
            .rotate_if(&s.alerts_path, when)
            .map_err(out_err(&s.alerts_path))?
        {
            rotated.push(RotatedLog::at(&s.alerts_path).part_path(n));
        }
        if let Some(n) = s
            .rejected
            .rotate_if(&s.rejected_path, when)
            .map_err(out_err(&s.rejected_path))?
        {
            rotated.push(RotatedLog::at(&s.rejected_path).part_path(n));
        }
        if let Some(n) = s
            .incidents
            .rotate_if(&s.incidents_path, when)
            .map_err(out_err(&s.incidents_path))?
        {
            rotated.push(RotatedLog::at(&s.incidents_path).part_path(n));
        }
        if let Some(n) = s
            .minutes
            .rotate_if(&s.minutes_path, when)
            .map_err(out_err(&s.minutes_path))?
        {
            rotated.push(RotatedLog::at(&s.minutes_path).part_path(n));
        }
        Ok(rotated)
    }

    /// Where alerts.jsonl, rejected.csv and incidents.jsonl end, each synced first: a snapshot keeps
    /// them, so that a restart reads only what was written after it.
    pub fn log_positions(&mut self) -> Result<LogEnds, EngineError> {
        let s = &mut self.sinks;
        let alerts = log_end(
            &s.alerts_path,
            s.alerts.sync().and_then(|()| s.alerts.bytes()),
        )?;
        let rejected = log_end(
            &s.rejected_path,
            s.rejected.sync().and_then(|()| s.rejected.bytes()),
        )?;
        let incidents = log_end(
            &s.incidents_path,
            s.incidents.sync().and_then(|()| s.incidents.bytes()),
        )?;
        let minutes = log_end(
            &s.minutes_path,
            s.minutes.sync().and_then(|()| s.minutes.bytes()),
        )?;
        Ok((alerts, rejected, incidents, minutes))
    }

    /// A warning for each truck whose moving samples mostly match no road of the site
    /// (`segments.max_unmatched_share`): its segments get nothing, and without a word that looks like a
    /// smooth road.
    fn warn_unmatched(&self, summary: &Summary) {
        let Some(limit) = self.unmatched_limit else {
            return;
        };
        for t in &summary.trucks {
            let Some(road) = &t.road else { continue };
            let c = &road.counts;
            let moving = c.matched + c.unmatched + c.no_position;
            match road.unmatched_share {
                Some(share) if moving >= 100 && share > limit => {
                    let cause = if c.no_position >= c.unmatched {
                        "they have no position the site can place (x_m/y_m, or lat/lon on a site with \
                         a geodetic_origin) and the truck has no route in segments.truck_routes"
                    } else {
                        "they are farther than segments.max_distance_m from every road of the site \
                         file (segments.site): is this log from another mine?"
                    };
                    tracing::warn!(
                        truck = %t.truck,
                        moving_samples = moving,
                        matched = c.matched,
                        "{:.1} % of the truck's moving samples match no road segment: {cause}",
                        share * 100.0
                    );
                }
                _ => {}
            }
        }
    }

    /// fsync alerts.jsonl and rejected.csv.
    pub fn sync_logs(&mut self) -> Result<(), EngineError> {
        self.sync_alerts()?;
        self.sinks
            .incidents
            .sync()
            .map_err(out_err(&self.sinks.incidents_path))?;
        self.sinks
            .rejected
            .sync()
            .map_err(out_err(&self.sinks.rejected_path))
    }

    /// fsync alerts.jsonl (the daemon's housekeeping).
    pub fn sync_alerts(&mut self) -> Result<(), EngineError> {
        self.sinks
            .alerts
            .sync()
            .map_err(out_err(&self.sinks.alerts_path))
    }

    /// The file of the recording being written, if any.
    pub fn recording_path(&self) -> Option<&Path> {
        self.sinks.recording.as_ref().map(|r| r.path.as_path())
    }

    /// Swap the recording (the daemon starts one after rebuilding its state, and rotates them); returns
    /// the previous one for the caller to finish.
    pub fn replace_recording(&mut self, next: Option<Recording>) -> Option<Recording> {
        std::mem::replace(&mut self.sinks.recording, next)
    }

    /// The run summary over everything accepted and rejected so far.
    pub fn summary(&self, inputs: Vec<String>, unusable_files: Vec<(String, String)>) -> Summary {
        Summary::build(SummaryInputs {
            site: &self.site_id,
            inputs,
            rows: self.rows.clone(),
            unusable_files,
            alerts_by_kind: self.alerts_by_kind.clone(),
            counts: &self.counts,
            analyzers: &self.analyzers,
            incidents: &self.incidents,
            fleet: &self.fleet,
        })
    }

    /// summary.json, segments.json and segments.geojson into `out`, each written atomically; returns the
    /// summary, its JSON text and the segment report (empty with segments off).
    pub fn write_reports(
        &mut self,
        out: &Path,
        inputs: Vec<String>,
        unusable_files: Vec<(String, String)>,
    ) -> Result<Reports, EngineError> {
        // What the summary counts must be on disk before it: an alerts.jsonl or rejected.csv that cannot
        // be written (a full disk) fails here, before a summary.json could claim what they lack.
        self.sync_logs()?;
        if let Some(seg) = self.analyzers.segments.as_mut() {
            seg.collect_finished_surrogates();
        }
        let summary = self.summary(inputs, unusable_files);
        self.warn_unmatched(&summary);
        let (segments, segment_texts) = match self.analyzers.segments.as_ref() {
            None => (Vec::new(), None),
            Some(seg) => {
                let segments = seg.report();
                let path = out.join("segments.json");
                let text = serde_json::to_string_pretty(&segments).expect("segments serialise");
                write_atomically(&path, format!("{text}\n").as_bytes()).map_err(out_err(&path))?;
                let path = out.join("segments.geojson");
                let georef = seg.georef();
                let geo = serde_json::to_string(&geojson(&segments, georef)).expect("geojson");
                write_atomically(&path, format!("{geo}\n").as_bytes()).map_err(out_err(&path))?;
                // A projected mine grid: the grid's own file beside the WGS84 one.
                if let Some(grid) = georef.grid() {
                    let mut v = geojson(&segments, haulmon_core::geodesy::Georef::Grid);
                    v["grid_crs"] = haulmon_roads::network::grid_crs_member(grid);
                    let path = out.join("segments.grid.geojson");
                    let text = serde_json::to_string(&v).expect("geojson");
                    write_atomically(&path, format!("{text}\n").as_bytes())
                        .map_err(out_err(&path))?;
                }
                (segments, Some((text, geo)))
            }
        };
        let summary_text = serde_json::to_string_pretty(&summary).expect("summary serialises");
        let path = out.join("summary.json");
        write_atomically(&path, format!("{summary_text}\n").as_bytes()).map_err(out_err(&path))?;
        Ok(Reports {
            summary,
            summary_text,
            segments,
            segment_texts,
        })
    }

    /// Close the files: alerts.jsonl, rejected.csv, incidents.jsonl and minutes.jsonl flushed, the recording finished with the summary in
    /// its metadata.
    pub fn close(self, summary_text: &str) -> Result<(), EngineError> {
        let Sinks {
            alerts,
            alerts_path,
            rejected,
            rejected_path,
            incidents,
            incidents_path,
            minutes,
            minutes_path,
            recording,
        } = self.sinks;
        incidents.finish().map_err(out_err(&incidents_path))?;
        minutes.finish().map_err(out_err(&minutes_path))?;
        alerts.finish().map_err(out_err(&alerts_path))?;
        rejected.finish().map_err(out_err(&rejected_path))?;
        if let Some(r) = recording {
            r.finish(summary_text)?;
        }
        Ok(())
    }
}

impl Recording {
    /// Finish the file, with `note` (the run summary, or a rotation note) in its metadata.
    pub fn finish(self, note: &str) -> Result<(), EngineError> {
        self.thread.finish(note).map_err(out_err(&self.path))
    }
}

/// What [`Engine::write_reports`] wrote.
pub struct Reports {
    pub summary: Summary,
    pub summary_text: String,
    pub segments: Vec<SegmentReport>,
    /// segments.json and segments.geojson as written (for the daemon's feed); None with segments off.
    pub segment_texts: Option<(String, String)>,
}

/// Where the rotated log whose active file is `path` ends: its active part and `synced_len`, the length
/// its writer reported after a sync.
fn log_end(path: &Path, synced_len: std::io::Result<u64>) -> Result<LogPosition, EngineError> {
    let at = synced_len.and_then(|offset| {
        Ok(LogPosition {
            part: RotatedLog::at(path).active_number()?,
            offset,
        })
    });
    at.map_err(out_err(path))
}

#[cfg(test)]
mod tests {
    use super::*;
    use haulmon_ingest::RejectReason;

    /// Config without the segment analyzer and the recording (no model warm-up in a unit test).
    fn config() -> Config {
        let mut c = Config::default();
        c.segments.enabled = false;
        c.recording.enabled = false;
        c
    }

    fn engine(dir: &Path, c: &Config) -> Engine {
        let alerts_path = dir.join("alerts.jsonl");
        let rejected_path = dir.join("rejected.csv");
        Engine::new(
            c,
            Arc::new(Fleet::from_config(c)),
            &c.mlr.predictors,
            None,
            Sinks {
                alerts: AlertWriter::create(&alerts_path).unwrap(),
                alerts_path,
                rejected: RejectedWriter::create(&rejected_path).unwrap(),
                rejected_path,
                incidents: AlertWriter::create(&dir.join("incidents.jsonl")).unwrap(),
                incidents_path: dir.join("incidents.jsonl"),
                minutes: AlertWriter::create(&dir.join("minutes.jsonl")).unwrap(),
                minutes_path: dir.join("minutes.jsonl"),
                recording: None,
            },
        )
    }

    /// Three seconds of truck 0 racked at (LF + RR) - (RF + LR) = 15,000 kPa, beyond the 8,500 threshold.
    fn racked() -> Vec<StrutSample> {
        (0..7)
            .map(|i| {
                let mut s = crate::testutil::sample(0, 1_561_960_800_000 + i * 500);
                s.strut_kpa = [10_000.0, 2_500.0, 2_500.0, 10_000.0];
                s
            })
            .collect()
    }

    fn lines(path: &Path) -> usize {
        std::fs::read_to_string(path).unwrap().lines().count()
    }

    #[test]
    fn counts_reconcile_and_alerts_are_written_as_the_batch_completes_them() {
        let dir = tempfile::tempdir().unwrap();
        let c = config();
        let mut e = engine(dir.path(), &c);
        e.accept(&racked()).unwrap();
        e.reject(&RejectedRow {
            file: "log.csv".into(),
            line: 9,
            sample: None,
            reason: RejectReason::WrongFieldCount {
                expected: 20,
                found: 3,
            },
            raw: "a,b,c".into(),
        })
        .unwrap();
        e.restore_rejected(2, BTreeMap::from([("bad_timestamp".to_string(), 2)]));
        // The rack event is still open; the end of input closes it.
        assert!(e.new_alerts().is_empty());
        e.finish(&[]).unwrap();
        assert_eq!(e.new_alerts().len(), 1);
        assert_eq!(e.new_alerts()[0].kind, "rack");
        let rows = e.rows().clone();
        assert_eq!((rows.read, rows.accepted, rows.rejected), (7 + 1 + 2, 7, 3));
        assert_eq!(rows.rejected_by_reason.values().sum::<u64>(), 3);
        let summary = e.summary(vec!["log.csv".into()], Vec::new());
        assert_eq!(summary.alerts_total, 1);
        e.close("{}").unwrap();
        assert_eq!(lines(&dir.path().join("alerts.jsonl")), 1);
        assert_eq!(
            lines(&dir.path().join("rejected.csv")),
            2,
            "header and the row"
        );
    }

    /// A restarted daemon rebuilds from its journal: alerts already in alerts.jsonl are counted, not
    /// written a second time, and the summary still counts them.
    #[test]
    fn alerts_already_written_are_skipped_and_counted() {
        let c = config();
        let first = tempfile::tempdir().unwrap();
        let mut a = engine(first.path(), &c);
        a.finish(&racked()).unwrap();
        let ids: HashSet<String> = a.new_alerts().iter().map(|r| r.id.clone()).collect();
        assert_eq!(ids.len(), 1);
        let second = tempfile::tempdir().unwrap();
        let mut b = engine(second.path(), &c);
        b.skip_written(ids);
        b.finish(&racked()).unwrap();
        assert!(b.new_alerts().is_empty());
        assert_eq!(b.deduplicated(), 1);
        assert_eq!(b.summary(Vec::new(), Vec::new()).alerts_total, 1);
        b.close("{}").unwrap();
        assert_eq!(lines(&second.path().join("alerts.jsonl")), 0);
    }
}
