//! A start of the daemon: the newest snapshot of the analysis state that checks out, then the journal
//! files after it replayed through the analyzers, and the logs after the snapshot's place read for what
//! they already hold (alert ids, rejected rows), so that nothing is written twice (docs/LIVE.md,
//! "Restart" and "Snapshots").

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use super::after_snapshot::{
    existing_alert_ids, existing_incident_keys, existing_minute_keys, rejected_counts,
};
use super::delivery::{Expect, PublisherBook, Runs};
use super::state::State;
use super::write_faults::WriteFaults;
use super::{io, Failpoint};
use crate::journal::{fleet_hash, BlockMeta, Fault, Journal, Recovered};
use crate::metrics::LiveMetrics;
use crate::road_learning::RoadLearning;
use crate::{snapshot, LiveError};
use haulmon_core::config::Config;
use haulmon_core::fleet::Fleet;
use haulmon_core::sample::StrutSample;
use haulmon_core::site::Site;
use haulmon_core::snapshot::{Reader, Snap, SnapError};
use haulmon_engine::calibration_cache::CalibrationCache;
use haulmon_engine::engine::{Engine, LogEnds, OpenMode, Sinks};
use haulmon_engine::sink::alerts::AlertWriter;
use haulmon_engine::sink::rotated::{LogPosition, RotatedLog};
use haulmon_ingest::check::{SampleLimits, TruckOrder};
use haulmon_models::predictor::Predictor;

/// What a start builds its analysis state from, fixed for the run.
#[derive(Clone, Copy)]
pub(super) struct Start<'a> {
    pub config: &'a Config,
    pub out: &'a Path,
    pub fleet: &'a Arc<Fleet>,
    pub predictors: &'a [Predictor],
    /// The configured site (None when learning, `segments.site = "learn"`, or with segments off).
    pub site: Option<&'a Site>,
    pub learning: bool,
    pub metrics: &'a Arc<LiveMetrics>,
    /// The samples service's name, for the logs.
    pub service: &'a str,
    /// The work-order database.
    pub orders: Option<&'a Path>,
}

impl Start<'_> {
    /// A state that has taken nothing yet. `in_force`: learning, the network file a snapshot was taken
    /// on (None: none yet).
    pub fn fresh_state(&self, in_force: Option<u64>) -> Result<State, LiveError> {
        let Start {
            config,
            out,
            fleet,
            predictors,
            site,
            learning,
            metrics,
            service,
            orders,
        } = *self;
        let limits = SampleLimits::from_config(config);
        let gaps_path = out.join("ingest_gaps.jsonl");
        let mut roads = learning
            .then(|| RoadLearning::new(config, out))
            .transpose()?;
        let learned_site = roads
            .as_mut()
            .map(|l| l.restore_in_force(in_force))
            .transpose()?;
        let mut engine = Engine::new(
            config,
            fleet.clone(),
            predictors,
            learned_site.as_ref().or(site),
            // The recording starts after the rebuild: the journal's samples are recorded already.
            Sinks::in_folder(out, OpenMode::Append)?,
        );
        engine.set_calibration_cache(CalibrationCache::from_config(
            &config.calibration_cache,
            Some(out),
        ));
        // A full disk delays what the engine writes; it never stops the daemon.
        engine.hold_what_cannot_be_written();
        Ok(State {
            config: config.clone(),
            limits,
            order: TruckOrder::new(fleet.len(), limits.max_forward_jump_ms),
            engine,
            ingest_gaps: AlertWriter::append(&gaps_path).map_err(io(&gaps_path))?,
            expect: HashMap::new(),
            receipts_due: HashMap::new(),
            resend_asked: HashMap::new(),
            trucks_of: HashMap::new(),
            runs: Runs::default(),
            publishers: PublisherBook::new(config),
            metrics: metrics.clone(),
            service: service.to_string(),
            failpoint: Failpoint::from_env(),
            writes_blocked: false,
            writes: WriteFaults::new(metrics.clone()),
            recording_stopped: None,
            unpublished: Vec::new(),
            unpublished_incidents: Vec::new(),
            journal_base: 0,
            accepted: Vec::new(),
            fleet: fleet.clone(),
            feed: None,
            orders: orders.map(Path::to_path_buf),
            roads,
        })
    }
}

/// What a start rebuilt: the analysis state as the last run left it, and the journal open after its end.
pub(super) struct Restored {
    pub st: State,
    pub journal: Journal,
    /// The last generation in the folder (snapshot or archived journal).
    pub last_generation: u64,
}

/// The state a snapshot holds, loaded into a fresh state on the road network it was taken on (its
/// first field); with the samples journaled up to it and where the logs ended then.
fn load_snapshot(start: &Start, bytes: &[u8]) -> Result<(State, u64, LogEnds), LiveError> {
    let in_force: Option<u64> =
        Snap::load(&mut Reader::new(bytes)).map_err(|e| LiveError::State(e.to_string()))?;
    let mut st = start.fresh_state(in_force)?;
    let (journal_samples, logs) = st
        .load_state(bytes)
        .map_err(|e| LiveError::State(e.to_string()))?;
    Ok((st, journal_samples, logs))
}

/// Rebuild the analysis before anything new arrives: the newest snapshot that checks out (made with
/// `analysis_key`), then the journal files after it.
pub(super) fn restore(start: &Start, analysis_key: u64) -> Result<Restored, LiveError> {
    let Start {
        out,
        fleet,
        metrics,
        ..
    } = *start;
    let mut st = start.fresh_state(None)?;
    let generations = snapshot::list(out).map_err(io(out))?;
    let mut faults: Vec<(PathBuf, crate::journal::Fault)> = Vec::new();
    let load_start = Instant::now();
    let mut restored: Option<(u64, u64)> = None;
    let mut logs_at: Option<LogEnds> = None;
    for &gen in generations.snapshots.iter().rev() {
        let path = snapshot::snapshot_path(out, gen);
        match snapshot::read(out, gen, analysis_key) {
            Ok(state) => match load_snapshot(start, &state) {
                Ok((loaded, journal_samples, logs)) => {
                    st = loaded;
                    restored = Some((gen, journal_samples));
                    logs_at = Some(logs);
                    break;
                }
                Err(e) => {
                    tracing::error!(snapshot = %path.display(), "snapshot not loaded: {e}");
                    faults.push((path, Fault::SnapshotUnusable { why: e.to_string() }));
                }
            },
            Err(snapshot::Unusable::OtherAnalysis) => tracing::warn!(
                snapshot = %path.display(),
                "the snapshot was taken with another config, predictors, site or haulmon version; \
                 rebuilding the analysis from the journal files kept"
            ),
            Err(snapshot::Unusable::Damaged(why)) => {
                tracing::error!(snapshot = %path.display(), "snapshot not loaded: {why}");
                faults.push((path, Fault::SnapshotUnusable { why }));
            }
        }
    }
    let (from_gen, snapshot_samples) = restored.unwrap_or((0, 0));
    if restored.is_some() {
        tracing::info!(
            generation = from_gen,
            samples = snapshot_samples,
            seconds = load_start.elapsed().as_secs_f64(),
            "analysis state loaded from its snapshot"
        );
    }
    crate::metrics::raise_to(&metrics.snapshot_restored_samples, snapshot_samples);
    // What the files hold beyond the snapshot: alerts the journal after it may bring again (counted,
    // not written twice), and rejected rows (rows read = accepted + rejected; a batch's rejected rows
    // are written before its journal block).
    st.engine.skip_written(existing_alert_ids(
        &RotatedLog::at(&out.join("alerts.jsonl")),
        logs_at.map(|l| l.0),
    )?);
    st.engine.skip_written_incidents(existing_incident_keys(
        &RotatedLog::at(&out.join("incidents.jsonl")),
        logs_at.map(|l| l.2),
    )?);
    st.engine.skip_written_minutes(existing_minute_keys(
        &RotatedLog::at(&out.join("minutes.jsonl")),
        logs_at.map(|l| l.3),
    )?);
    let (rejected_total, rejected_by_reason) = rejected_counts(
        &RotatedLog::at(&out.join("rejected.csv")),
        logs_at.map(|l| l.1),
    )?;
    st.engine
        .restore_rejected(rejected_total, rejected_by_reason);
    crate::metrics::raise_to(&metrics.rejected_samples, st.engine.rows().rejected);
    // Warm-up: what the analyzers would otherwise build on first use, so no live batch waits for it.
    let warm = Instant::now();
    st.engine.prepare();
    tracing::info!(seconds = warm.elapsed().as_secs_f64(), "analyzers prepared");
    let rebuild_start = Instant::now();
    let mut rebuild_error = None;
    // Samples journaled before the block being replayed: where the run before took its networks.
    let mut rebuilt_index = snapshot_samples;
    let mut rebuild = |meta: BlockMeta, samples: &[StrutSample]| {
        if rebuild_error.is_some() {
            return;
        }
        st.learn_roads(rebuilt_index, samples, false);
        rebuilt_index += samples.len() as u64;
        let _ = st.track_sequence(meta.publisher, &meta, meta.received as usize, false);
        for s in samples {
            // The journal holds only accepted samples; this restores the order check's state.
            st.order.restore(s);
        }
        st.note_trucks(meta.publisher, samples);
        let mut result = st.analyse(samples, None, None);
        if meta.end_of_stream && result.is_ok() {
            result = st.end_stream(meta.publisher, None);
        }
        st.take_write_faults();
        if let Err(e) = result {
            rebuild_error = Some(e);
        }
    };
    // The archived generations after the snapshot, in order; a missing one is a discontinuity.
    let mut replayed = Recovered::default();
    let mut expected_gen = from_gen + 1;
    for &gen in generations.journals.iter().filter(|&&g| g > from_gen) {
        let path = snapshot::archive_path(out, gen);
        if gen != expected_gen {
            tracing::error!(
                missing_from = expected_gen,
                missing_to = gen - 1,
                "journal files are missing after the snapshot (deleted, or kept too briefly for a \
                 changed config): the analysis goes on without their samples"
            );
            faults.push((
                path.clone(),
                Fault::Discontinuity {
                    missing_generations: format!("{expected_gen}..{}", gen - 1),
                },
            ));
        }
        expected_gen = gen + 1;
        let (_, recovered) = Journal::open(&path, fleet_hash(fleet), &mut rebuild)?;
        replayed.add(recovered, &path, &mut faults);
    }
    let archived_samples = replayed.samples;
    let (journal, recovered) =
        Journal::open(&out.join("journal.bin"), fleet_hash(fleet), &mut rebuild)?;
    replayed.add(recovered, &out.join("journal.bin"), &mut faults);
    if let Some(e) = rebuild_error {
        return Err(e);
    }
    st.journal_base = snapshot_samples + archived_samples;
    if let Some(l) = st.roads.as_mut() {
        // Networks beyond the journal (a power cut took its tail after they were taken) hold now.
        for site in l.remaining_files() {
            if let Err(problem) = site.and_then(|site| Ok(st.engine.update_site(&site)?)) {
                tracing::error!("a road network of the run before not taken again: {problem}");
            }
        }
        l.go_live();
        metrics.road_network_roads.set(l.roads_in_force() as i64);
    }
    // The publishers the snapshot and the journal brought back count against the cap from now on,
    // so that restarts cannot add publishers beyond it.
    let now = Instant::now();
    let known: Vec<u128> = st.expect.keys().copied().collect();
    st.publishers.seed(known, now);
    crate::metrics::raise_to(&metrics.journal_replayed_samples, replayed.samples);
    crate::metrics::raise_to(
        &metrics.journal_samples,
        snapshot_samples + replayed.samples,
    );
    metrics.journal_faults.inc_by(faults.len() as u64);
    record_journal_faults(&out.join("journal_faults.jsonl"), &faults)?;
    if replayed.samples > 0 {
        tracing::info!(
            samples = replayed.samples,
            blocks = replayed.blocks,
            seconds = rebuild_start.elapsed().as_secs_f64(),
            recovered_alerts = metrics.alerts_recovered.get(),
            "state rebuilt from the journal"
        );
    }
    Ok(Restored {
        st,
        journal,
        last_generation: generations.last(),
    })
}

/// Append to `path` (journal_faults.jsonl) the faults not recorded there yet, each with the file it is
/// in: damage stays in the file, and every start finds it again.
fn record_journal_faults(path: &Path, faults: &[(PathBuf, Fault)]) -> Result<(), LiveError> {
    if faults.is_empty() {
        return Ok(());
    }
    let known: HashSet<String> = std::fs::read_to_string(path)
        .unwrap_or_default()
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter_map(|v| v["id"].as_str().map(str::to_string))
        .collect();
    let mut lines = String::new();
    for (file, f) in faults {
        let id = f.id(file);
        if known.contains(&id) {
            continue;
        }
        let mut v = serde_json::to_value(f).expect("fault serialises");
        v["id"] = id.into();
        v["journal"] = file.display().to_string().into();
        v["detected"] =
            haulmon_core::time::format_utc_ms(jiff::Timestamp::now().as_millisecond()).into();
        lines.push_str(&format!("{v}\n"));
    }
    use std::io::Write as _;
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(io(path))?;
    f.write_all(lines.as_bytes()).map_err(io(path))?;
    f.sync_all().map_err(io(path))
}

impl State {
    /// The whole analysis state, for a snapshot: the engine's, the order checks, each publisher's
    /// expected sequence and the trucks its stream carried, and `journal_samples` (all ever journaled).
    /// `logs` is where alerts.jsonl, rejected.csv, incidents.jsonl and minutes.jsonl end ([`Engine::log_positions`]).
    pub(super) fn save_state(&self, journal_samples: u64, logs: LogEnds) -> Vec<u8> {
        let mut out = Vec::new();
        // First, so that a restart can build the engine on the network in force before loading it.
        self.roads
            .as_ref()
            .and_then(RoadLearning::in_force)
            .save(&mut out);
        self.engine.save_state(&mut out);
        self.order.save_state(&mut out);
        let mut expect: Vec<(u128, (u64, u64))> = self
            .expect
            .iter()
            .map(|(&p, e)| (p, (e.seq, e.samples_before)))
            .collect();
        expect.sort_unstable();
        expect.save(&mut out);
        let mut trucks: Vec<(u128, Vec<bool>)> = self
            .trucks_of
            .iter()
            .map(|(&p, t)| (p, t.clone()))
            .collect();
        trucks.sort_unstable();
        trucks.save(&mut out);
        journal_samples.save(&mut out);
        for at in [logs.0, logs.1, logs.2, logs.3] {
            (at.part, at.offset).save(&mut out);
        }
        if let Some(l) = &self.roads {
            l.save_state(&mut out);
        }
        out
    }

    /// Take what [`State::save_state`] wrote, into a state that has taken nothing yet; returns the
    /// samples journaled up to the snapshot and where alerts.jsonl and rejected.csv ended then.
    fn load_state(&mut self, bytes: &[u8]) -> Result<(u64, LogEnds), SnapError> {
        let mut r = Reader::new(bytes);
        let in_force: Option<u64> = Snap::load(&mut r)?;
        if in_force != self.roads.as_ref().and_then(RoadLearning::in_force) {
            return Err(SnapError("the road network in force is another".into()));
        }
        self.engine.load_state(&mut r)?;
        self.order.load_state(&mut r)?;
        let expect: Vec<(u128, (u64, u64))> = Snap::load(&mut r)?;
        self.expect = expect
            .into_iter()
            .map(|(p, (seq, samples_before))| {
                (
                    p,
                    Expect {
                        seq,
                        samples_before,
                    },
                )
            })
            .collect();
        let trucks: Vec<(u128, Vec<bool>)> = Snap::load(&mut r)?;
        if trucks.iter().any(|(_, t)| t.len() != self.fleet.len()) {
            return Err(SnapError("a stream's trucks are of another fleet".into()));
        }
        self.trucks_of = trucks.into_iter().collect();
        let journal_samples = Snap::load(&mut r)?;
        let mut at = || -> Result<LogPosition, SnapError> {
            let (part, offset) = Snap::load(&mut r)?;
            Ok(LogPosition { part, offset })
        };
        let logs = (at()?, at()?, at()?, at()?);
        if let Some(l) = &mut self.roads {
            l.load_state(&mut r)?;
        }
        if r.remaining() != 0 {
            return Err(SnapError(format!("{} bytes after the end", r.remaining())));
        }
        Ok((journal_samples, logs))
    }
}
