//! The daemon's housekeeping, between batches: snapshots of the analysis state (a new journal file
//! each), the rotation and retention of its logs and recordings, and the periodic reports.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use super::io;
use super::state::State;
use crate::journal::{fleet_hash, Journal};
use crate::{snapshot, LiveError};
use haulmon_core::config::Config;
use haulmon_core::fleet::Fleet;
use haulmon_engine::engine::Recording;
use haulmon_engine::sink::recorder::{Recorder, RecorderThread};
use haulmon_engine::sink::rotated::{RotatedLog, Rotation};

/// Everything the housekeeping tick keeps between ticks.
pub(super) struct Housekeeping {
    out: PathBuf,
    fleet: Arc<Fleet>,
    snapshots: Snapshots,
    log_rotation: LogRotation,
    gaps_path: PathBuf,
    report_every: Duration,
    reported: Instant,
    recording_rotate: Duration,
    recording_started: Instant,
    recording_keep: Duration,
}

impl Housekeeping {
    /// `analysis_key` marks the snapshots; `last_generation` is the folder's newest (snapshot or
    /// archived journal), after which the next snapshot is numbered.
    pub fn new(
        config: &Config,
        out: &Path,
        fleet: &Arc<Fleet>,
        analysis_key: u64,
        last_generation: u64,
    ) -> Housekeeping {
        let gaps_path = out.join("ingest_gaps.jsonl");
        Housekeeping {
            out: out.to_path_buf(),
            fleet: fleet.clone(),
            snapshots: Snapshots {
                out: out.to_path_buf(),
                key: analysis_key,
                fleet_hash: fleet_hash(fleet),
                generation: last_generation,
                taken: Instant::now(),
                every_samples: config.live.snapshot_every_samples,
                every: Duration::from_secs_f64(config.live.snapshot_interval_minutes * 60.0),
                keep: Duration::from_secs_f64(config.live.journal_keep_days * 86_400.0),
                retry_at: None,
            },
            log_rotation: LogRotation::new(
                config,
                [
                    RotatedLog::at(&out.join("alerts.jsonl")),
                    RotatedLog::at(&out.join("rejected.csv")),
                    RotatedLog::at(&out.join("incidents.jsonl")),
                    RotatedLog::at(&out.join("minutes.jsonl")),
                    RotatedLog::at(&gaps_path),
                ],
            ),
            gaps_path,
            report_every: Duration::from_secs_f64(config.live.report_interval_minutes * 60.0),
            reported: Instant::now(),
            recording_rotate: Duration::from_secs(config.live.recording_rotate_minutes * 60),
            recording_started: Instant::now(),
            recording_keep: Duration::from_secs_f64(config.live.recording_keep_days * 86_400.0),
        }
    }

    /// At start, after the rebuild: the first recording file, and what is past its keep time deleted.
    pub fn start(&mut self, st: &mut State) -> Result<(), LiveError> {
        if st.config.recording.enabled {
            // On a full disk the daemon starts without one, and resumes it when space returns.
            self.start_recording(st, None);
        }
        self.prune_recordings(st);
        self.recording_started = Instant::now();
        self.log_rotation.prune(st);
        Ok(())
    }

    fn prune_recordings(&self, st: &State) {
        let keep = (!self.recording_keep.is_zero()).then_some(self.recording_keep);
        delete_old_recordings(&self.out, keep, st.engine.recording_path());
    }

    /// One tick (`live.housekeeping_interval_ms`): the journal and alerts synced, a finished road learn
    /// taken, then whatever is due: a snapshot, log rotation, the reports, a new recording file. A
    /// write that fails (a full disk) is counted and tried again at a later tick; it never stops the
    /// daemon (docs/LIVE.md, "A full disk").
    pub fn tick(&mut self, st: &mut State, journal: &mut Journal) -> Result<(), LiveError> {
        if let Err(e) = journal.sync() {
            st.writes
                .failed("journal", &e, "no receipt until a journal sync succeeds");
        }
        self.sync_outputs(st);
        // A learn that finished while no batch came.
        st.take_learned(st.journal_base + journal.len_samples());
        if self.snapshots.due(journal) {
            self.snapshots.take(st, journal);
        }
        // Nothing to rotate while the disk has not taken what the logs hold.
        if st.engine.held_bytes() == 0 && st.ingest_gaps.held_bytes() == 0 {
            self.log_rotation.look(st, &self.gaps_path);
        }
        if !self.report_every.is_zero() && self.reported.elapsed() >= self.report_every {
            // Tried again at every tick until it succeeds.
            match st.write_reports(&self.out) {
                Ok(_) => {
                    st.writes.succeeded("reports");
                    self.reported = Instant::now();
                }
                Err(e) => st.writes.failed(
                    "reports",
                    &e,
                    "the reports are tried again at each housekeeping tick",
                ),
            }
        }
        if !self.recording_rotate.is_zero()
            && self.recording_started.elapsed() >= self.recording_rotate
        {
            if let Some(r) = st.engine.replace_recording(None) {
                let note = serde_json::json!({"rotated": true, "accepted_samples": st.engine.rows().accepted});
                if let Err(e) = r.finish(&note.to_string()) {
                    st.writes.failed(
                        "recording",
                        &e,
                        "its chunks so far stay readable; a new file begins",
                    );
                }
                self.start_recording(st, None);
            }
            self.prune_recordings(st);
            self.recording_started = Instant::now();
        }
        st.take_write_faults();
        self.resume_recording(st);
        Ok(())
    }

    /// Hand alerts.jsonl, rejected.csv, incidents.jsonl, minutes.jsonl and ingest_gaps.jsonl what they hold, and fsync
    /// alerts.jsonl.
    fn sync_outputs(&mut self, st: &mut State) {
        match st.engine.retry_writes() {
            Ok(()) => {
                st.writes.succeeded("alerts");
                st.writes.succeeded("rejected");
                st.writes.succeeded("incidents");
                st.writes.succeeded("minutes");
            }
            Err(f) => {
                let problem = format!("{}: {}", f.path.display(), f.error);
                st.writes
                    .failed(f.file, &problem, "held in memory for the next try");
            }
        }
        if let Err(e) = st.engine.sync_alerts() {
            st.writes
                .failed("alerts", &e, "held in memory for the next try");
        }
        if st.ingest_gaps.held_bytes() > 0 {
            match st.ingest_gaps.flush() {
                Ok(()) => st.writes.succeeded("ingest_gaps"),
                Err(e) => st.writes.failed(
                    "ingest_gaps",
                    &format!("{}: {e}", self.gaps_path.display()),
                    "held in memory for the next try",
                ),
            }
        }
    }

    /// A recording stopped by a failed write goes on in a new file once the folder has room for a few
    /// chunks again; the new file's metadata (`haulmon.recording_gap`) and the log say what it lacks.
    pub(super) fn resume_recording(&mut self, st: &mut State) {
        let Some(stopped) = st.recording_stopped.as_ref() else {
            return;
        };
        let room = 4 * st.config.live.recording_chunk_kib * 1024 + (1 << 20);
        if free_bytes(&self.out).is_some_and(|free| free < room) {
            return;
        }
        let gap = vec![
            ("previous_file".to_string(), stopped.path.display().to_string()),
            ("stopped_because".to_string(), stopped.error.to_string()),
            (
                "first_sample_not_recorded".to_string(),
                stopped.accepted_samples.to_string(),
            ),
            (
                "first_sample_recorded_again".to_string(),
                st.engine.rows().accepted.to_string(),
            ),
            (
                "note".to_string(),
                "samples between the two counts (accepted samples since the daemon's folder began) \
                 are in the journal, not in a recording"
                    .to_string(),
            ),
        ];
        if self.start_recording(st, Some(&gap)) {
            let stopped = st.recording_stopped.take().expect("checked above");
            tracing::info!(
                recording = %st.engine.recording_path().map_or(String::new(), |p| p.display().to_string()),
                not_recorded = st.engine.rows().accepted - stopped.accepted_samples,
                "recording resumed in a new file; the samples in between are in the journal only"
            );
            self.recording_started = Instant::now();
        }
    }

    /// A new recording file in the engine (with the note of a gap before it); false, counted and
    /// logged, when it cannot be made.
    fn start_recording(&mut self, st: &mut State, gap: Option<&[(String, String)]>) -> bool {
        match new_recording(&self.out, &st.config, &self.fleet, gap) {
            Ok(r) => {
                st.engine.replace_recording(Some(r));
                st.writes.succeeded("recording");
                true
            }
            Err(e) => {
                st.writes.failed(
                    "recording",
                    &e,
                    "the recording resumes in a new file when space returns",
                );
                if st.recording_stopped.is_none() {
                    st.recording_stopped = Some(haulmon_engine::engine::StoppedRecording {
                        path: self.out.join("recording-*.mcap"),
                        error: std::io::Error::other(e.to_string()),
                        accepted_samples: st.engine.rows().accepted,
                    });
                }
                false
            }
        }
    }

    /// At a stop: a snapshot now makes the next start quick (it loads instead of replaying this run's
    /// journal), when snapshots are on and the journal holds anything.
    pub fn finish(&mut self, st: &mut State, journal: &mut Journal) {
        let s = &self.snapshots;
        if journal.len_samples() > 0 && (s.every_samples > 0 || !s.every.is_zero()) {
            self.snapshots.take(st, journal);
        }
    }
}

/// When and where the daemon snapshots its analysis state (docs/LIVE.md, "Snapshots").
struct Snapshots {
    out: PathBuf,
    key: u64,
    fleet_hash: u64,
    /// The last generation in the folder (snapshot or archived journal); the next is one more.
    generation: u64,
    /// The last snapshot (or the start).
    taken: Instant,
    every_samples: u64,
    every: Duration,
    keep: Duration,
    /// After a failed snapshot, the next try waits until then (a full disk is not retried every tick).
    retry_at: Option<Instant>,
}

/// The rotation of alerts.jsonl, rejected.csv, incidents.jsonl, minutes.jsonl and ingest_gaps.jsonl (`live.log_rotate_mb`,
/// `live.log_keep_days`): a new file at each new UTC day and past the size, old parts deleted.
struct LogRotation {
    logs: [RotatedLog; 5],
    max_bytes: u64,
    keep: Duration,
    /// The UTC day (days since the epoch) the active files began in, as far as known.
    day: i64,
}

fn utc_day(t: std::time::SystemTime) -> i64 {
    t.duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| (d.as_secs() / 86_400) as i64)
}

impl LogRotation {
    fn new(config: &Config, logs: [RotatedLog; 5]) -> LogRotation {
        // A file last written on an earlier day than today is rotated at the first look.
        let day = logs
            .iter()
            .filter_map(|l| {
                std::fs::metadata(l.active_path())
                    .and_then(|m| m.modified())
                    .ok()
            })
            .map(utc_day)
            .min()
            .unwrap_or_else(|| utc_day(std::time::SystemTime::now()));
        LogRotation {
            logs,
            max_bytes: (config.live.log_rotate_mb * 1_048_576.0) as u64,
            keep: Duration::from_secs_f64(config.live.log_keep_days * 86_400.0),
            day,
        }
    }

    /// Rotate what is due and delete old parts (housekeeping). A failure is logged and counted, and the
    /// files go on as they are.
    fn look(&mut self, st: &mut State, gaps_path: &Path) {
        let today = utc_day(std::time::SystemTime::now());
        let when = Rotation {
            max_bytes: self.max_bytes,
            new_day: today != self.day,
        };
        self.day = today;
        let mut failed = false;
        let mut rotated = match st.engine.rotate_logs(when) {
            Ok(parts) => parts,
            Err(e) => {
                failed = true;
                st.metrics.log_rotation_errors.inc();
                st.writes.failed(
                    "rotation",
                    &format!("log not rotated: {e}"),
                    "the file goes on as it is; the next tick tries again",
                );
                Vec::new()
            }
        };
        match st.ingest_gaps.rotate_if(gaps_path, when) {
            Ok(Some(n)) => rotated.push(RotatedLog::at(gaps_path).part_path(n)),
            Ok(None) => {}
            Err(e) => {
                failed = true;
                st.metrics.log_rotation_errors.inc();
                st.writes.failed(
                    "rotation",
                    &format!("log not rotated: {}: {e}", gaps_path.display()),
                    "the file goes on as it is; the next tick tries again",
                );
            }
        }
        if !failed {
            st.writes.succeeded("rotation");
        }
        for part in &rotated {
            tracing::info!(part = %part.display(), "log rotated");
        }
        if !rotated.is_empty() {
            self.prune(st);
        }
    }

    /// Delete the rotated parts older than `live.log_keep_days` (at start and after a rotation).
    fn prune(&self, st: &State) {
        if self.keep.is_zero() {
            return;
        }
        for log in &self.logs {
            match log.prune(self.keep) {
                Ok(deleted) => deleted.iter().for_each(
                    |p| tracing::info!(file = %p.display(), "deleted: older than log_keep_days"),
                ),
                Err(e) => {
                    st.metrics.log_rotation_errors.inc();
                    st.metrics.write_error("rotation");
                    tracing::error!(log = %log.active_path().display(), "old parts not deleted: {e}");
                }
            }
        }
    }
}

/// How long a failed snapshot waits before the next try.
const SNAPSHOT_RETRY: Duration = Duration::from_secs(60);

impl Snapshots {
    /// A snapshot is due: the journal holds `live.snapshot_every_samples`, or it holds something and
    /// `live.snapshot_interval_minutes` have passed.
    fn due(&self, journal: &Journal) -> bool {
        let held = journal.len_samples();
        if self.retry_at.is_some_and(|t| Instant::now() < t) {
            return false;
        }
        (self.every_samples > 0 && held >= self.every_samples)
            || (!self.every.is_zero() && held > 0 && self.taken.elapsed() >= self.every)
    }

    /// Archive the journal as the next generation, start a new one, write the snapshot of `st` for
    /// that generation and prune what is no longer needed. Between batches only. A failure (a full
    /// disk) is logged and counted, and the daemon goes on: the journal still holds everything, and the
    /// next snapshot is tried when due.
    fn take(&mut self, st: &mut State, journal: &mut Journal) {
        self.taken = Instant::now();
        let start = Instant::now();
        let journaled = st.journal_base + journal.len_samples();
        let logs = match st.engine.log_positions() {
            Ok(logs) => logs,
            Err(e) => {
                st.metrics.snapshot_errors.inc();
                st.metrics.write_error("snapshot");
                self.retry_at = Some(Instant::now() + SNAPSHOT_RETRY);
                tracing::error!("snapshot not taken: {e}");
                return;
            }
        };
        let state = st.save_state(journaled, logs);
        let gen = self.generation + 1;
        let archive = snapshot::archive_path(&self.out, gen);
        let rotated = journal.rotate(&archive, self.fleet_hash);
        // Once archived, generation `gen` is used, and the new journal file holds only what follows,
        // even when the rotation reports an error after its renames.
        if archive.exists() {
            self.generation = gen;
            st.journal_base = journaled;
        }
        let written = rotated.and_then(|()| {
            snapshot::write(&self.out, gen, self.key, &state).map_err(io(&self.out))
        });
        self.retry_at = written.is_err().then(|| Instant::now() + SNAPSHOT_RETRY);
        match written {
            Ok(path) => {
                st.metrics.snapshots_written.inc();
                tracing::info!(
                    snapshot = %path.display(),
                    samples = journaled,
                    bytes = state.len(),
                    seconds = start.elapsed().as_secs_f64(),
                    "analysis state snapshotted; a new journal file begun"
                );
                match snapshot::prune(&self.out, gen, self.keep) {
                    Ok(deleted) => {
                        for p in deleted {
                            tracing::info!(file = %p.display(), "deleted: no snapshot kept needs it");
                        }
                    }
                    Err(e) => tracing::warn!("cannot delete old snapshots and journal files: {e}"),
                }
            }
            Err(e) => {
                st.metrics.snapshot_errors.inc();
                st.metrics.write_error("snapshot");
                tracing::error!(
                    "snapshot not taken (the journal still holds everything; next try in {} s): {e}",
                    SNAPSHOT_RETRY.as_secs()
                );
            }
        }
    }
}

/// A new recording file, named by its UTC start.
/// Bytes free to this process in the folder `dir` (None when the OS does not say).
fn free_bytes(dir: &Path) -> Option<u64> {
    use std::os::unix::ffi::OsStrExt as _;
    let path = std::ffi::CString::new(dir.as_os_str().as_bytes()).ok()?;
    // SAFETY: statvfs writes only into the struct passed, which is zeroed plain data of its type, and
    // reads the NUL-terminated path, which lives across the call.
    let stat = unsafe {
        let mut stat: libc::statvfs = std::mem::zeroed();
        (libc::statvfs(path.as_ptr(), &mut stat) == 0).then_some(stat)
    }?;
    Some((stat.f_bavail as u64).saturating_mul(stat.f_frsize as u64))
}

/// A new recording file, named by its UTC start; `gap`, the note of what the file before it lacks.
fn new_recording(
    out: &Path,
    config: &Config,
    fleet: &Arc<Fleet>,
    gap: Option<&[(String, String)]>,
) -> Result<Recording, LiveError> {
    let stamp = jiff::Timestamp::now()
        .strftime("%Y%m%dT%H%M%SZ")
        .to_string();
    let mut path = out.join(format!("recording-{stamp}.mcap"));
    let mut n = 1;
    while path.exists() {
        n += 1;
        path = out.join(format!("recording-{stamp}-{n}.mcap"));
    }
    let mut r = Recorder::create(
        &path,
        &config.site_id,
        fleet.len(),
        &config.recording,
        config.live.recording_chunk_kib * 1024,
    )
    .map_err(io(&path))?;
    if let Some(gap) = gap {
        r.write_note("haulmon.recording_gap", gap)
            .map_err(io(&path))?;
    }
    Ok(Recording {
        thread: RecorderThread::spawn(r, fleet.clone()),
        path,
    })
}

/// Delete the recordings (`recording-*.mcap`) in `out` last written more than `keep` ago (None: kept
/// for good), and the empty ones, except `current`; returns how many. An empty recording is what a
/// daemon killed before its first chunk leaves (the header waits in the write buffer until then): no
/// tool can open it, and a Foxglove user would only be puzzled by it. A file that cannot be deleted is
/// logged and kept for the next try.
fn delete_old_recordings(out: &Path, keep: Option<Duration>, current: Option<&Path>) -> usize {
    let Ok(entries) = std::fs::read_dir(out) else {
        return 0;
    };
    let mut deleted = 0;
    for path in entries.filter_map(|e| e.ok()).map(|e| e.path()) {
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if !(name.starts_with("recording-") && name.ends_with(".mcap"))
            || current.is_some_and(|c| c == path)
        {
            continue;
        }
        let empty = std::fs::metadata(&path).is_ok_and(|m| m.is_file() && m.len() == 0);
        if empty || keep.is_some_and(|keep| snapshot::older_than(&path, keep)) {
            match std::fs::remove_file(&path) {
                Ok(()) => {
                    if empty {
                        tracing::info!(file = %path.display(), "empty recording (its daemon was killed before the first chunk) deleted");
                    } else {
                        tracing::info!(file = %path.display(), "recording older than live.recording_keep_days deleted");
                    }
                    deleted += 1;
                }
                Err(e) => {
                    tracing::warn!(file = %path.display(), "cannot delete an old recording: {e}")
                }
            }
        }
    }
    deleted
}
