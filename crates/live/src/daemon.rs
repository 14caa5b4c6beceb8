//! `haulmon run`: the live daemon. Samples arrive over iceoryx2, pass the replay's checks, are journaled,
//! and go through the replay's analyzers; alerts go to alerts.jsonl and out on an iceoryx2 service.
//!
//! Order of work per batch, which is what makes a crash safe: judge the header → check → journal
//! (accepted) → analyse → write and flush alerts → publish alerts; after each drain of the buffer, one
//! journal sync and then the receipts, so a receipt confirms only what is on disk and the publisher
//! keeps the rest (docs/LIVE.md, "Delivery"). A kill at any point leaves the journal as the record of
//! what was accepted; at start the daemon loads its newest snapshot of the analysis state (module
//! [`super::snapshot`]) and replays the journal after it, writes the alerts the crash kept back and skips
//! those already written (alert ids are stable).
//!
//! The grader feed (`[feed]`, docs/FEED.md) runs inside the daemon on a small tokio runtime: each alert
//! the engine writes, each sequence gap and each segment report goes to its event stream the moment it is
//! made, and the API reads the same work-order database the daemon updates.
//!
//! One thread does the work, woken by a WaitSet (the publishers' event, or the housekeeping interval); it
//! never polls. SIGINT and SIGTERM end the wait: the daemon drains, journals and confirms what arrived,
//! and finishes the MCAP file, summary and segment reports. Open events stay open for the restart.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::fs::File;
use std::io::{BufRead, BufReader, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;

use super::journal::{fleet_hash, BlockMeta, Fault, Journal, Recovered};
use super::metrics::LiveMetrics;
use super::road_learning::RoadLearning;
use super::snapshot;
use super::{ipc, BatchHeader, LiveError, ServiceNames};
use haulmon_core::config::Config;
use haulmon_core::fleet::Fleet;
use haulmon_core::sample::StrutSample;
use haulmon_core::snapshot::{Reader, Snap, SnapError};
use haulmon_engine::calibration_cache::CalibrationCache;
use haulmon_engine::engine::{Engine, OpenMode, Recording, Sinks};
use haulmon_engine::sink::alerts::{AlertRecord, AlertWriter};
use haulmon_engine::sink::recorder::{Recorder, RecorderThread};
use haulmon_engine::sink::rotated::{LogPosition, Part, RotatedLog, Rotation};
use haulmon_ingest::check::{SampleLimits, TruckOrder};
use haulmon_ingest::RejectedRow;
use haulmon_models::predictor::{merge_predictors, Predictor};

pub struct RunOptions {
    /// Overrides `live.out_dir`.
    pub out_dir: Option<PathBuf>,
    /// Overrides `live.service_prefix`.
    pub prefix: Option<String>,
    pub predictors: Vec<Predictor>,
    /// Work-order database, updated with every report (as `replay --orders`). With the feed on, the
    /// default is `orders.sqlite` in the daemon's folder.
    pub orders: Option<PathBuf>,
}

/// What a run did, written to summary.json's side as run.json and returned to the CLI.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RunReport {
    pub out_dir: String,
    pub service: String,
    /// Samples whose analysis this start loaded from a snapshot.
    pub snapshot_restored_samples: u64,
    pub journal_replayed_samples: u64,
    pub received_samples: u64,
    pub accepted_samples: u64,
    pub rejected_samples: u64,
    pub dropped_samples: u64,
    pub alerts_written: u64,
    pub alerts_recovered: u64,
    pub alerts_deduplicated: u64,
    pub dead_nodes_cleaned: u64,
}

/// Test hooks from `HAULMON_FAILPOINT`, set only by tests/cli/live.rs.
#[derive(Debug, Default)]
struct Failpoint {
    /// `abort-after-journal:N`: abort the process (as kill -9 would) right after the journal holds N or
    /// more samples and before they are analysed: the one window where accepted data has no alerts yet.
    abort_after_journal: Option<u64>,
    /// `journal-full-while:PATH`: journal appends fail as on a full disk while PATH exists.
    journal_full_while: Option<PathBuf>,
}

impl Failpoint {
    fn from_env() -> Failpoint {
        let Ok(v) = std::env::var("HAULMON_FAILPOINT") else {
            return Failpoint::default();
        };
        Failpoint {
            abort_after_journal: v
                .strip_prefix("abort-after-journal:")
                .and_then(|n| n.parse().ok()),
            journal_full_while: v.strip_prefix("journal-full-while:").map(PathBuf::from),
        }
    }
}

/// Per-publisher sequence tracking: the next batch number and sample count each publisher should send.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
struct Expect {
    seq: u64,
    samples_before: u64,
}

/// A sequence gap larger than this many batches is not a loss but a broken or hostile header (at 100
/// batches a second it would be 1.4 years of batches).
const MAX_GAP_BATCHES: u64 = 1 << 32;

/// What to do with a batch, judged by its header alone before anything of it is taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Verdict {
    /// The next batch, or one after an honest gap: check, journal, analyse.
    Take,
    /// A batch the journal already holds, sent again (after either side restarted): skipped, and the
    /// receipt repeated so the publisher can forget it.
    Duplicate,
    /// Samples are missing before this batch and its publisher says it still keeps them: skipped, and
    /// the publisher asked to resend from the first missing batch.
    AwaitResend,
    /// Broken or hostile: refused whole, no receipt.
    Refuse(&'static str),
}

/// Judge a batch's header against what its publisher should send next (`exp`). Only `Take` changes
/// an expectation: the publisher's real next batch is still judged against the truth.
fn judge(exp: Expect, h: &BatchHeader, samples: usize, max_batch: usize) -> Verdict {
    if samples > max_batch {
        return Verdict::Refuse("more samples than live.max_batch_samples");
    }
    if h.seq < exp.seq {
        // A resend of a batch already taken ends where the journal's stream does, or before.
        let end = h.samples_before.checked_add(samples as u64);
        return match end {
            Some(end) if end <= exp.samples_before => Verdict::Duplicate,
            _ => Verdict::Refuse("sequence number repeats or goes back"),
        };
    }
    let batches = h.seq - exp.seq;
    if batches > MAX_GAP_BATCHES || h.seq == u64::MAX {
        return Verdict::Refuse("sequence number jumps impossibly far");
    }
    let Some(missing) = h.samples_before.checked_sub(exp.samples_before) else {
        return Verdict::Refuse("sample count goes back");
    };
    // The batches that never arrived can have held at most max_batch samples each.
    if missing > batches.saturating_mul(max_batch as u64) {
        return Verdict::Refuse("sample count jumps beyond what the missing batches could hold");
    }
    if missing > 0 && h.oldest_kept_seq <= exp.seq {
        return Verdict::AwaitResend;
    }
    Verdict::Take
}

/// A publisher asked to resend is asked again at most this often (the batches already on their way
/// after the first ask would each ask again).
const RESEND_ASK_EVERY: Duration = Duration::from_millis(250);

/// A publisher that has not filled a gap this long after the first ask is not going to (it claims to keep
/// batches it does not resend): the next batch is taken and the gap counted as lost, so a broken
/// publisher cannot stall its own stream for good.
const RESEND_PATIENCE: Duration = Duration::from_secs(10);

/// An open resend request.
#[derive(Debug, Clone, Copy)]
struct ResendAsk {
    from_seq: u64,
    first: Instant,
    last: Instant,
}

/// During a long drain, receipts go out (after a journal sync) at least every this many batches.
const RECEIPT_EVERY_BATCHES: usize = 64;

/// Each stable publisher's current run (docs/LIVE.md, "Delivery"): a publisher restarted with
/// `--resume` is a new run of the same publisher, under the same key.
#[derive(Debug, Default)]
struct Runs {
    /// The iceoryx2 port of each publisher's current run.
    ports: HashMap<u128, u128>,
    /// Publishers whose new run has said hello and had no samples taken yet.
    restarted: HashSet<u128>,
}

impl Runs {
    /// Whether a stable publisher's batch comes from its current run. A hello (an empty batch 0) from
    /// another iceoryx2 port than the last one is a restart: that port becomes the current run, and
    /// what the previous run's port still had in the buffer is dropped (counted as stale), since the
    /// new run sends everything after the receipt it got.
    fn admit(
        &mut self,
        publisher: u128,
        port: u128,
        header: &BatchHeader,
        samples: &[StrutSample],
    ) -> bool {
        let hello = header.seq == 0 && samples.is_empty() && header.flags == 0;
        match self.ports.get(&publisher) {
            Some(&current) if current == port => true,
            Some(_) if !hello => {
                tracing::debug!(
                    publisher = %format_args!("{publisher:032x}"),
                    seq = header.seq,
                    "batch of a publisher's previous run, after the new run said hello: dropped"
                );
                false
            }
            known => {
                if hello && known.is_some() {
                    tracing::info!(
                        publisher = %format_args!("{publisher:032x}"),
                        "publisher restarted: its new run replaces the previous one"
                    );
                }
                self.ports.insert(publisher, port);
                if hello {
                    self.restarted.insert(publisher);
                }
                true
            }
        }
    }

    /// A restarted run goes on from the receipt answering its hello, which can be older than what its
    /// predecessor's last batches, still in the buffer then, brought. It cuts the rest of the log into
    /// other batches and numbers them on from that receipt: the same samples at the same places
    /// (`samples_before`), in other batches. So its first batch that brings anything new has the head
    /// the journal holds skipped (the count returned), and its numbering is followed from there (the
    /// expectation returned). A run that has had samples taken since its hello gets no such leeway.
    fn rebase(&self, publisher: u128, exp: Expect, h: &BatchHeader, n: usize) -> (usize, Expect) {
        let end = h.samples_before.saturating_add(n as u64);
        if self.restarted.contains(&publisher)
            && h.samples_before <= exp.samples_before
            && end > exp.samples_before
        {
            let skip = (exp.samples_before - h.samples_before) as usize;
            (skip, Expect { seq: h.seq, ..exp })
        } else {
            (0, exp)
        }
    }
}

/// When each publisher last sent, so that the per-publisher state (sequence, receipts, resend requests,
/// trucks, runs) stays bounded: a sender that keeps changing its stable id, or publishers without one
/// (keyed by their iceoryx2 port, new at every start), would otherwise add keys forever.
/// `live.max_known_publishers` are kept; a new one past that takes the place of the one idle longest, if it
/// has been idle for `live.publisher_forget_hours`, and is refused otherwise (nothing known is lost).
struct PublisherBook {
    last_seen: HashMap<u128, Instant>,
    max: usize,
    forget_after: Duration,
}

/// What [`PublisherBook::admit`] decided for a batch.
#[derive(Debug, PartialEq, Eq)]
enum Admission {
    /// Known, or there is room.
    Taken,
    /// Taken in the place of this publisher, idle long enough: forget its state.
    Replaces(u128),
    /// No room: the batch is refused (no receipt; the publisher keeps it).
    Full,
}

impl PublisherBook {
    fn new(config: &Config) -> PublisherBook {
        PublisherBook {
            last_seen: HashMap::new(),
            max: config.live.max_known_publishers,
            forget_after: Duration::from_secs_f64(config.live.publisher_forget_hours * 3_600.0),
        }
    }

    /// Publishers known from before this start (the snapshot and the journal), as seen `now`: they
    /// keep their state, and count against the cap.
    fn seed(&mut self, publishers: impl IntoIterator<Item = u128>, now: Instant) {
        for p in publishers {
            self.last_seen.entry(p).or_insert(now);
        }
    }

    fn admit(&mut self, publisher: u128, now: Instant) -> Admission {
        if let Some(seen) = self.last_seen.get_mut(&publisher) {
            *seen = now;
            return Admission::Taken;
        }
        if self.last_seen.len() < self.max {
            self.last_seen.insert(publisher, now);
            return Admission::Taken;
        }
        let idlest = self
            .last_seen
            .iter()
            .min_by_key(|(_, &t)| t)
            .map(|(&p, &t)| (p, t));
        match idlest {
            Some((p, t)) if now.saturating_duration_since(t) >= self.forget_after => {
                self.last_seen.remove(&p);
                self.last_seen.insert(publisher, now);
                Admission::Replaces(p)
            }
            _ => Admission::Full,
        }
    }
}

/// Everything the per-batch work touches.
struct State {
    config: Config,
    fleet: Arc<Fleet>,
    limits: SampleLimits,
    order: TruckOrder,
    /// The analysis, alerts, rejected rows and recording: the same engine replay drives.
    engine: Engine,
    /// ingest_gaps.jsonl: one line per detected sequence gap.
    ingest_gaps: AlertWriter,
    expect: HashMap<u128, Expect>,
    /// Publishers owed a receipt at the next journal sync, and whether it asks for a resend.
    receipts_due: HashMap<u128, bool>,
    /// Each publisher's open resend request: from which batch, when first and last asked.
    resend_asked: HashMap<u128, ResendAsk>,
    /// The trucks each publisher's stream carried since it began (indexed by truck), for its end.
    trucks_of: HashMap<u128, Vec<bool>>,
    /// Each stable publisher's current run.
    runs: Runs,
    publishers: PublisherBook,
    metrics: Arc<LiveMetrics>,
    service: String,
    failpoint: Failpoint,
    /// The last journal append failed (a full disk): batches are refused until one succeeds.
    journal_blocked: bool,
    /// Samples journaled before the active journal file (the snapshot's and the archived files').
    journal_base: u64,
    accepted: Vec<StrutSample>,
    /// The grader feed's event entry (None with `feed.bind = ""`, and while rebuilding from the journal).
    feed: Option<Arc<haulmon_feed::Feed>>,
    /// The work-order database (`--orders`, or the feed's default).
    orders: Option<PathBuf>,
    /// The road network learned from the samples (`segments.site = "learn"`).
    roads: Option<RoadLearning>,
}

/// A fresh state on the road network a snapshot's state was taken on (its first field).
fn on_network_in_force(
    state: &[u8],
    fresh_state: &dyn Fn(Option<u64>) -> Result<State, LiveError>,
) -> Result<State, String> {
    let in_force: Option<u64> = Snap::load(&mut Reader::new(state)).map_err(|e| e.to_string())?;
    fresh_state(in_force).map_err(|e| e.to_string())
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> LiveError + '_ {
    move |e| LiveError::Io(format!("{}: {e}", path.display()))
}

/// The parts of a rotated log to read from `from` on (the bytes before `from.offset` in its part are
/// skipped): all of them without a position, or when the position is past the log (parts deleted by
/// hand), which then reads everything that is left.
fn parts_after(log: &RotatedLog, from: Option<LogPosition>) -> Result<Vec<(Part, u64)>, LiveError> {
    let dir = log.active_path();
    let parts = log.parts().map_err(io(&dir))?;
    let active = parts.last().map_or(1, |p| p.number);
    let from = match from {
        Some(p) if p.part > active => {
            tracing::warn!(
                log = %dir.display(),
                part = p.part,
                "the snapshot's place in this log is past its end (files removed?); reading all of it"
            );
            LogPosition::default()
        }
        Some(p) => p,
        None => LogPosition::default(),
    };
    Ok(parts
        .into_iter()
        .filter(|p| p.number >= from.part)
        .map(|p| {
            let skip = if p.number == from.part {
                from.offset
            } else {
                0
            };
            (p, skip)
        })
        .collect())
}

/// The ids of the alerts written after `from` (the snapshot's place in alerts.jsonl; all without one),
/// across its rotated parts, cutting off a last line that a crash left half-written in the active file.
/// Only these can come again from the journal after the snapshot; the set stays as small as one
/// snapshot interval's alerts.
fn existing_alert_ids(
    log: &RotatedLog,
    from: Option<LogPosition>,
) -> Result<HashSet<String>, LiveError> {
    let mut ids = HashSet::new();
    let parts = parts_after(log, from)?;
    let last = parts.len().saturating_sub(1);
    for (i, (part, skip)) in parts.iter().enumerate() {
        let path = part.path.as_path();
        let Some(mut file) = log.open_part(part.number, part.active).map_err(io(path))? else {
            continue;
        };
        let len = file.metadata().map_err(io(path))?.len();
        let skip = (*skip).min(len);
        file.seek(SeekFrom::Start(skip)).map_err(io(path))?;
        let mut good_len = skip;
        let mut reader = BufReader::new(file);
        let mut line = String::new();
        loop {
            line.clear();
            let n = reader.read_line(&mut line).map_err(io(path))?;
            if n == 0 || !line.ends_with('\n') {
                break;
            }
            match serde_json::from_str::<serde_json::Value>(&line) {
                Ok(v) => match v.get("id").and_then(|i| i.as_str()) {
                    Some(id) => {
                        ids.insert(id.to_string());
                    }
                    None => {
                        return Err(LiveError::State(format!(
                            "{}: line without an id; not a haulmon alerts file",
                            path.display()
                        )))
                    }
                },
                Err(e) => {
                    return Err(LiveError::State(format!(
                        "{}: a complete line that is not JSON ({e}); not a haulmon alerts file",
                        path.display()
                    )))
                }
            }
            good_len += n as u64;
        }
        if good_len < len && i == last {
            tracing::warn!(
                file = %path.display(),
                bytes = len - good_len,
                "alerts file ends in a half-written line; cutting it off"
            );
            let f = std::fs::OpenOptions::new()
                .write(true)
                .open(path)
                .map_err(io(path))?;
            f.set_len(good_len).map_err(io(path))?;
        }
    }
    Ok(ids)
}

/// Reconcile the work orders in `db` with a segment report (as `replay --orders`).
fn update_orders(
    db: &Path,
    segments: &[haulmon_engine::analyze::segments::SegmentReport],
    config: &Config,
) -> Result<(), haulmon_engine::orders::OrderError> {
    let changes = haulmon_engine::orders::update(db, &[], segments, config)?;
    if !changes.is_empty() {
        tracing::info!(
            "work orders: {} change(s)\n{}",
            changes.len(),
            haulmon_engine::orders::describe(&changes)
        );
    }
    Ok(())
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

/// Rejected rows kept in rejected.csv after `from` (the snapshot's place in it; all without one),
/// across its rotated parts, in all and by reason code.
fn rejected_counts(
    log: &RotatedLog,
    from: Option<LogPosition>,
) -> Result<(u64, BTreeMap<String, u64>), LiveError> {
    let mut by = BTreeMap::new();
    let mut total = 0;
    for (part, skip) in parts_after(log, from)? {
        let path = part.path;
        let Some(mut file) = log.open_part(part.number, part.active).map_err(io(&path))? else {
            continue;
        };
        // Past the snapshot's place the rows follow at once; from the start, a header comes first.
        file.seek(SeekFrom::Start(skip)).map_err(io(&path))?;
        let mut r = csv::ReaderBuilder::new()
            .has_headers(skip == 0)
            .flexible(true)
            .from_reader(BufReader::new(file));
        for rec in r.records() {
            // A half-written last row (a kill during the write) still counts: the row was seen.
            let Ok(rec) = rec else { continue };
            if let Some(code) = rec.get(2) {
                *by.entry(code.to_string()).or_default() += 1;
                total += 1;
            }
        }
    }
    Ok((total, by))
}

impl State {
    /// The whole analysis state, for a snapshot: the engine's, the order checks, each publisher's
    /// expected sequence and the trucks its stream carried, and `journal_samples` (all ever journaled).
    /// `logs` is where alerts.jsonl and rejected.csv end ([`Engine::log_positions`]).
    fn save_state(&self, journal_samples: u64, logs: (LogPosition, LogPosition)) -> Vec<u8> {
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
        for at in [logs.0, logs.1] {
            (at.part, at.offset).save(&mut out);
        }
        if let Some(l) = &self.roads {
            l.save_state(&mut out);
        }
        out
    }

    /// Take what [`State::save_state`] wrote, into a state that has taken nothing yet; returns the
    /// samples journaled up to the snapshot and where alerts.jsonl and rejected.csv ended then.
    fn load_state(&mut self, bytes: &[u8]) -> Result<(u64, (LogPosition, LogPosition)), SnapError> {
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
        let logs = (at()?, at()?);
        if let Some(l) = &mut self.roads {
            l.load_state(&mut r)?;
        }
        if r.remaining() != 0 {
            return Err(SnapError(format!("{} bytes after the end", r.remaining())));
        }
        Ok((journal_samples, logs))
    }

    /// Note a batch's place in its publisher's sequence; a gap means batches that never arrived, and
    /// its record (also in ingest_gaps.jsonl) is returned for the alerts service.
    fn track_sequence(
        &mut self,
        publisher: u128,
        meta: &BlockMeta,
        n: usize,
        live: bool,
    ) -> Option<serde_json::Value> {
        let mut found = None;
        let exp = self.expect.entry(publisher).or_default();
        // A gap of batches without samples (empty batches, which are not journaled) loses nothing.
        let lost = meta.samples_before > exp.samples_before;
        if meta.seq > exp.seq && live && lost {
            let batches = meta.seq - exp.seq;
            let samples = meta.samples_before.saturating_sub(exp.samples_before);
            self.metrics.dropped_batches.inc_by(batches);
            self.metrics.dropped_samples.inc_by(samples);
            self.metrics.publisher_dropped(publisher, samples);
            tracing::warn!(
                publisher = format!("{publisher:032x}"),
                batches,
                samples,
                "samples never arrived (subscriber buffer overflow, or sent while the daemon was down)"
            );
            let gap = serde_json::json!({
                "id": format!("{}-ingest_gap-{publisher:032x}-{}", self.config.site_id, exp.seq),
                "kind": "ingest_gap",
                "severity": "warning",
                "site": self.config.site_id,
                "service": self.service,
                "publisher": format!("{publisher:032x}"),
                "first_missing_batch": exp.seq,
                "batches": batches,
                "samples": samples,
                "detected": haulmon_core::time::format_utc_ms(
                    (super::unix_ns() / 1_000_000) as i64
                ),
            });
            if let Err(e) = self
                .ingest_gaps
                .write(&gap)
                .and_then(|()| self.ingest_gaps.flush())
            {
                tracing::error!("cannot write ingest_gaps.jsonl: {e}");
            }
            if let Some(feed) = &self.feed {
                feed.publish("ingest_gap", gap.to_string());
            }
            found = Some(gap);
        }
        exp.seq = meta.seq + 1;
        exp.samples_before = meta.samples_before + n as u64;
        found
    }

    /// Before a batch is analysed, the road network: live, a learn that has finished is taken from
    /// `index` (the samples journaled before the batch); rebuilding from the journal, the networks the
    /// run before took by then. Then the batch's samples go into the traces.
    fn learn_roads(&mut self, index: u64, samples: &[StrutSample], live: bool) {
        if live {
            self.take_learned(index);
        } else if let Some(l) = self.roads.as_mut() {
            for site in l.due_files(index) {
                let taken = site.and_then(|site| self.engine.update_site(&site));
                if let Err(problem) = taken {
                    tracing::error!("a road network of the run before not taken again: {problem}");
                }
            }
        }
        if let Some(l) = self.roads.as_mut() {
            l.observe(samples);
        }
    }

    /// Live: a learn that has finished goes to the engine from `index` (never waits for one).
    fn take_learned(&mut self, index: u64) {
        let Some(l) = self.roads.as_mut() else {
            return;
        };
        let engine = &mut self.engine;
        let Some(outcome) = l.poll(index, &mut |site| engine.update_site(site)) else {
            return;
        };
        let m = &self.metrics;
        let taken = match outcome {
            Ok(t) => t,
            Err(_) => {
                m.road_learn_failures.inc();
                return;
            }
        };
        m.road_learns.inc();
        m.road_changes.inc_by(taken.changes.len() as u64);
        let in_force = l.roads_in_force();
        m.road_network_roads.set(in_force as i64);
        for change in &taken.changes {
            tracing::info!(%change, "road network");
        }
        tracing::info!(
            roads = in_force,
            changes = taken.changes.len(),
            from_sample = index,
            "road network learned and in force"
        );
        if let Some(feed) = &self.feed {
            let changes: Vec<serde_json::Value> =
                taken.changes.iter().map(|c| c.to_json()).collect();
            feed.set_roads(taken.geojson, in_force, changes);
        }
    }

    /// Analyse accepted samples (the engine writes the alerts that are new), then publish those alerts.
    /// `sent_unix_ns`: when the batch was sent, for the latency histogram; `None` while rebuilding from
    /// the journal at start (nothing is recorded then, and already-written alerts are expected).
    fn analyse(
        &mut self,
        samples: &[StrutSample],
        sent_unix_ns: Option<u64>,
        alerts_out: Option<&AlertPublisher>,
    ) -> Result<(), LiveError> {
        self.engine.accept(samples)?;
        self.publish_new_alerts(sent_unix_ns, alerts_out);
        if alerts_out.is_some() {
            self.open_crossed();
        } else {
            // Rebuilding from the journal: these segments crossed before the restart, and their orders
            // were opened then (or, after a crash between the journal and the database, open with the
            // next report's reconciliation).
            self.engine.take_crossings();
        }
        Ok(())
    }

    /// Drop everything kept about a publisher (its place went to a new one, [`PublisherBook`]).
    fn forget_publisher(&mut self, publisher: u128) {
        self.expect.remove(&publisher);
        self.receipts_due.remove(&publisher);
        self.resend_asked.remove(&publisher);
        self.trucks_of.remove(&publisher);
        self.runs.ports.remove(&publisher);
        self.runs.restarted.remove(&publisher);
    }

    /// Remember which trucks a publisher's stream carries, for the end of that stream.
    fn note_trucks(&mut self, publisher: u128, samples: &[StrutSample]) {
        if samples.is_empty() {
            return;
        }
        let n = self.fleet.len();
        let seen = self
            .trucks_of
            .entry(publisher)
            .or_insert_with(|| vec![false; n]);
        for s in samples {
            // Accepted samples only: their truck index is within the fleet.
            seen[s.truck as usize] = true;
        }
    }

    /// A publisher's stream ended (END_OF_STREAM): close the open events of the trucks it carried, as a
    /// replay does at the end of its input, and publish their alerts (`alerts_out`, None while
    /// rebuilding from the journal).
    fn end_stream(
        &mut self,
        publisher: u128,
        alerts_out: Option<&AlertPublisher>,
    ) -> Result<(), LiveError> {
        let Some(seen) = self.trucks_of.remove(&publisher) else {
            return Ok(());
        };
        self.engine
            .finish_trucks(&|t| seen.get(t as usize).copied().unwrap_or(false))?;
        if alerts_out.is_some() {
            tracing::info!(
                publisher = %format_args!("{publisher:032x}"),
                trucks = seen.iter().filter(|&&s| s).count(),
                "stream ended: the open events of its trucks are closed"
            );
        }
        self.publish_new_alerts(None, alerts_out);
        if alerts_out.is_some() {
            self.open_crossed();
        } else {
            self.engine.take_crossings();
        }
        Ok(())
    }

    /// Work orders for the segments the last batch took over the opening priority, at once: the feed's
    /// stream has them before the next report.
    fn open_crossed(&mut self) {
        let crossings = self.engine.take_crossings();
        let Some(db) = self.orders.as_deref().filter(|_| !crossings.is_empty()) else {
            return;
        };
        match haulmon_engine::orders::open_crossed(db, &crossings) {
            Ok(changes) if !changes.is_empty() => {
                tracing::info!(
                    "work orders: {} opened\n{}",
                    changes.len(),
                    haulmon_engine::orders::describe(&changes)
                );
                if let Some(feed) = &self.feed {
                    feed.orders_changed();
                }
            }
            Ok(_) => {}
            // A side output, as with the reports: logged, and the next report reconciles.
            Err(e) => tracing::error!("work orders not opened ({}): {e}", db.display()),
        }
    }

    /// Count and publish what the engine's last step wrote to alerts.jsonl.
    fn publish_new_alerts(
        &mut self,
        sent_unix_ns: Option<u64>,
        alerts_out: Option<&AlertPublisher>,
    ) {
        let m = &self.metrics;
        let new = self.engine.new_alerts();
        m.alerts_written.inc_by(new.len() as u64);
        // No alerts service yet: the rebuild from the journal at start, whose new alerts a crash held back.
        if alerts_out.is_none() {
            m.alerts_recovered.inc_by(new.len() as u64);
        }
        super::metrics::raise_to(&m.alerts_deduplicated, self.engine.deduplicated());
        let Some(p) = alerts_out else { return };
        for rec in new {
            if let Some(feed) = &self.feed {
                feed.publish_alert(rec);
            }
            p.send(rec);
            if let Some(sent) = sent_unix_ns {
                m.publish_to_alert
                    .observe_ns(super::unix_ns().saturating_sub(sent));
            }
        }
    }

    /// summary.json, segments.json, segments.geojson (written atomically, for `haulmon serve` on this
    /// folder) and, with `--orders`, the work orders, over everything accepted so far. Returns the
    /// summary's text.
    fn write_reports(&mut self, out: &Path) -> Result<String, LiveError> {
        let _span = tracing::info_span!("report", accepted = self.engine.rows().accepted).entered();
        let reports = self.engine.write_reports(
            out,
            vec![format!("iceoryx2:{}", self.service)],
            Vec::new(),
        )?;
        if let (Some(feed), Some((json, geo))) = (&self.feed, reports.segment_texts) {
            feed.set_segments(json, geo, reports.segments.len());
        }
        if let Some(road) = &reports.summary.road {
            let m = &self.metrics;
            super::metrics::raise_to(&m.road_matched_samples, road.counts.matched);
            super::metrics::raise_to(&m.road_unmatched_samples, road.counts.unmatched);
            super::metrics::raise_to(&m.road_no_position_samples, road.counts.no_position);
            super::metrics::raise_to(&m.road_stationary_samples, road.counts.stationary);
        }
        if let Some(db) = self.orders.as_deref() {
            // The work orders are a side output: a database problem is reported and retried with the
            // next report, never a reason to stop ingest.
            if let Err(e) = update_orders(db, &reports.segments, &self.config) {
                tracing::error!("work orders not updated ({}): {e}", db.display());
            }
            if let Some(feed) = &self.feed {
                feed.orders_changed();
            }
        }
        Ok(reports.summary_text)
    }

    /// One batch from a publisher (by its [`super::publisher_key`]): judge its header, then check,
    /// journal, analyse. Owes the publisher a receipt unless the batch was refused.
    fn on_batch(
        &mut self,
        publisher: u128,
        port: u128,
        header: &BatchHeader,
        samples: &[StrutSample],
        journal: &mut Journal,
        alerts_out: &AlertPublisher,
    ) -> Result<(), LiveError> {
        match self.publishers.admit(publisher, Instant::now()) {
            Admission::Taken => {}
            Admission::Replaces(idle) => {
                tracing::warn!(
                    forgotten = %format_args!("{idle:032x}"),
                    publisher = %format_args!("{publisher:032x}"),
                    "live.max_known_publishers reached: the publisher idle longest is forgotten"
                );
                self.forget_publisher(idle);
                self.metrics.publishers_forgotten.inc();
            }
            Admission::Full => {
                tracing::warn!(
                    publisher = %format_args!("{publisher:032x}"),
                    "batch refused: live.max_known_publishers publishers are known and none has been idle \
                     for live.publisher_forget_hours"
                );
                self.metrics.rejected_batches.inc();
                return Ok(());
            }
        }
        if header.publisher_id != 0 && !self.runs.admit(publisher, port, header, samples) {
            self.metrics.stale_batches.inc();
            return Ok(());
        }
        let exp = self.expect.get(&publisher).copied().unwrap_or_default();
        let (skip, exp) = self.runs.rebase(publisher, exp, header, samples.len());
        let rebased = BatchHeader {
            samples_before: header.samples_before + skip as u64,
            ..*header
        };
        let (header, samples) = (&rebased, &samples[skip..]);
        let _span = tracing::debug_span!(
            "batch",
            publisher = %format_args!("{publisher:032x}"),
            seq = header.seq,
            samples = samples.len()
        )
        .entered();
        let received_ns = super::unix_ns();
        let t0 = Instant::now();
        let m = &self.metrics;
        // Judged before anything is counted as received: received = accepted + rejected samples.
        let max_batch = self.config.live.max_batch_samples;
        match judge(exp, header, samples.len(), max_batch) {
            Verdict::Take => {
                if !samples.is_empty() {
                    self.runs.restarted.remove(&publisher);
                }
            }
            Verdict::Duplicate => {
                m.duplicate_batches.inc();
                self.receipts_due.entry(publisher).or_insert(false);
                return Ok(());
            }
            Verdict::AwaitResend => {
                let now = Instant::now();
                let ask = self
                    .resend_asked
                    .get(&publisher)
                    .copied()
                    .filter(|a| a.from_seq == exp.seq);
                // While the journal refuses writes, a resend could not be taken anyway: ask once per
                // housekeeping tick, to find out when it takes them again, and never give up on the
                // publisher for it.
                let ask_every = if self.journal_blocked {
                    RESEND_ASK_EVERY.max(Duration::from_millis(
                        self.config.live.housekeeping_interval_ms,
                    ))
                } else {
                    RESEND_ASK_EVERY
                };
                if !self.journal_blocked
                    && ask.is_some_and(|a| now.duration_since(a.first) >= RESEND_PATIENCE)
                {
                    tracing::warn!(
                        publisher = %format_args!("{publisher:032x}"),
                        from_seq = exp.seq,
                        "the publisher did not resend what it claims to keep: taking the next batch, the gap is lost"
                    );
                    self.resend_asked.remove(&publisher);
                } else {
                    m.awaiting_resend_batches.inc();
                    if ask.is_none_or(|a| now.duration_since(a.last) >= ask_every) {
                        tracing::info!(
                            publisher = %format_args!("{publisher:032x}"),
                            from_seq = exp.seq,
                            seq = header.seq,
                            "batches missing before this one, which the publisher keeps: asking it to resend"
                        );
                        m.resend_requests.inc();
                        self.resend_asked.insert(
                            publisher,
                            ResendAsk {
                                from_seq: exp.seq,
                                first: ask.map_or(now, |a| a.first),
                                last: now,
                            },
                        );
                        self.receipts_due.insert(publisher, true);
                    }
                    return Ok(());
                }
            }
            Verdict::Refuse(problem) => {
                m.rejected_batches.inc();
                tracing::warn!(
                    publisher = %format_args!("{publisher:032x}"),
                    seq = header.seq,
                    samples_before = header.samples_before,
                    samples = samples.len(),
                    expected_seq = exp.seq,
                    "batch refused: {problem}"
                );
                return Ok(());
            }
        }
        let end_of_stream = header.flags & super::END_OF_STREAM != 0;
        let meta = BlockMeta {
            publisher,
            received: samples.len() as u32,
            seq: header.seq,
            samples_before: header.samples_before,
            end_of_stream,
        };

        // Check every sample, keeping what the checks change undoable until the journal holds the batch.
        let checkpoint = self.order.checkpoint(samples);
        let mut accepted = std::mem::take(&mut self.accepted);
        accepted.clear();
        let mut rejected = Vec::new();
        for (i, s) in samples.iter().enumerate() {
            let verdict = self
                .limits
                .check(s, &self.fleet)
                .and_then(|()| self.order.check(s));
            match verdict {
                Ok(()) => accepted.push(*s),
                Err(reason) => rejected.push((i, reason)),
            }
        }
        // An empty batch holds nothing to keep: its place in the sequence is kept in memory only (after a
        // restart, the gap it leaves has no samples and is no loss). The end of a stream is kept: a
        // rebuild must close the same events at the same place. A batch all of whose samples were
        // rejected is kept too: its sequence number is part of the record.
        let keep = !samples.is_empty() || end_of_stream;
        if keep {
            if let Err(e) = self.append(journal, publisher, header, samples.len(), &accepted) {
                // Not taken: no receipt, no count, the checks undone. The publisher keeps the batch and
                // resends it when asked; the daemon asks again at each housekeeping tick until the
                // journal takes writes again.
                self.order.roll_back(checkpoint);
                self.accepted = accepted;
                m.journal_write_errors.inc();
                if !self.journal_blocked {
                    tracing::error!(
                        "the journal refused a write; taking no batch until it accepts one: {e}"
                    );
                    self.journal_blocked = true;
                }
                return Ok(());
            }
            if self.journal_blocked {
                tracing::info!("the journal takes writes again");
                self.journal_blocked = false;
            }
        }

        // Taken: count it, note its place in the sequence, keep the rejected samples.
        self.receipts_due.entry(publisher).or_insert(false);
        m.received_batches.inc_by(1);
        m.received_samples.inc_by(samples.len() as u64);
        m.transport
            .observe_ns(received_ns.saturating_sub(header.sent_unix_ns));
        if let Some(gap) = self.track_sequence(publisher, &meta, samples.len(), true) {
            alerts_out.send_line(&serde_json::to_vec(&gap).expect("gap serialises"));
        }
        self.metrics
            .publisher_samples(publisher, samples.len() as u64);
        for (i, reason) in rejected.drain(..) {
            self.metrics.rejected_samples.inc_by(1);
            let row = RejectedRow {
                file: format!("iceoryx2:{}/{publisher:032x}", self.service).into(),
                line: header.samples_before + i as u64 + 1,
                reason,
                raw: raw_sample(&samples[i]),
            };
            self.engine.reject(&row)?;
        }
        if accepted.len() < samples.len() {
            self.engine.flush_rejected()?;
        }
        if !keep {
            self.accepted = accepted;
            return Ok(());
        }
        let journaled = self.journal_base + journal.samples;
        super::metrics::raise_to(&self.metrics.journal_samples, journaled);
        if let Some(n) = self.failpoint.abort_after_journal {
            if journaled >= n {
                tracing::error!("HAULMON_FAILPOINT reached: aborting after the journal write");
                std::process::abort();
            }
        }
        self.note_trucks(publisher, &accepted);
        self.learn_roads(journaled - accepted.len() as u64, &accepted, true);
        let mut result = self.analyse(&accepted, Some(header.sent_unix_ns), Some(alerts_out));
        if end_of_stream && result.is_ok() {
            result = self.end_stream(publisher, Some(alerts_out));
        }
        self.metrics.accepted_samples.inc_by(accepted.len() as u64);
        self.accepted = accepted;
        self.metrics
            .processing
            .observe_ns(t0.elapsed().as_nanos() as u64);
        result
    }

    /// Append a batch's block to the journal (`HAULMON_FAILPOINT=journal-full-while:PATH` makes the
    /// append fail as a full disk would while PATH exists).
    fn append(
        &self,
        journal: &mut Journal,
        publisher: u128,
        header: &BatchHeader,
        received: usize,
        accepted: &[StrutSample],
    ) -> Result<(), LiveError> {
        if self
            .failpoint
            .journal_full_while
            .as_deref()
            .is_some_and(Path::exists)
        {
            return Err(LiveError::Io(format!(
                "journal: cannot append: {} (HAULMON_FAILPOINT)",
                std::io::Error::from_raw_os_error(28)
            )));
        }
        journal.append(publisher, header, received, accepted)
    }

    /// Sync the journal, then send the receipts owed: a receipt never confirms what a power cut could
    /// still take. One sync covers every batch since the last (group commit).
    fn confirm(
        &mut self,
        journal: &mut Journal,
        alerts_out: &AlertPublisher,
    ) -> Result<(), LiveError> {
        if self.receipts_due.is_empty() {
            return Ok(());
        }
        journal.sync()?;
        for (publisher, resend) in self.receipts_due.drain() {
            let exp = self.expect.get(&publisher).copied().unwrap_or_default();
            alerts_out.receipt(super::Progress {
                publisher_hi: (publisher >> 64) as u64,
                publisher_lo: publisher as u64,
                samples_through: exp.samples_before,
                next_seq: exp.seq,
                resend: resend as u64,
            });
        }
        Ok(())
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

/// The rotation of alerts.jsonl, rejected.csv and ingest_gaps.jsonl (`live.log_rotate_mb`,
/// `live.log_keep_days`): a new file at each new UTC day and past the size, old parts deleted.
struct LogRotation {
    logs: [RotatedLog; 3],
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
    fn new(config: &Config, logs: [RotatedLog; 3]) -> LogRotation {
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
        let mut rotated = match st.engine.rotate_logs(when) {
            Ok(parts) => parts,
            Err(e) => {
                st.metrics.log_rotation_errors.inc();
                tracing::error!("log not rotated: {e}");
                Vec::new()
            }
        };
        match st.ingest_gaps.rotate_if(gaps_path, when) {
            Ok(Some(n)) => rotated.push(RotatedLog::at(gaps_path).part_path(n)),
            Ok(None) => {}
            Err(e) => {
                st.metrics.log_rotation_errors.inc();
                tracing::error!("log not rotated: {}: {e}", gaps_path.display());
            }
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
                tracing::error!(
                    "snapshot not taken (the journal still holds everything; next try in {} s): {e}",
                    SNAPSHOT_RETRY.as_secs()
                );
            }
        }
    }
}

/// The sample's fields, for rejected.csv's `raw` column.
fn raw_sample(s: &StrutSample) -> String {
    format!(
        "time_ms={};truck={};lf={};rf={};lr={};rr={};speed_mps={};payload_t={};load_state={};gear={};position_kind={};pos=({},{},{});service_hours_h={}",
        s.time_ms,
        s.truck,
        s.strut_kpa[0],
        s.strut_kpa[1],
        s.strut_kpa[2],
        s.strut_kpa[3],
        s.speed_mps,
        s.payload_t,
        s.load_state,
        s.gear,
        s.position_kind,
        s.pos_a,
        s.pos_b,
        s.pos_c,
        s.service_hours_h
    )
}

/// A new recording file, named by its UTC start.
fn new_recording(out: &Path, config: &Config, fleet: &Arc<Fleet>) -> Result<Recording, LiveError> {
    let stamp = jiff::Timestamp::now()
        .strftime("%Y%m%dT%H%M%SZ")
        .to_string();
    let mut path = out.join(format!("recording-{stamp}.mcap"));
    let mut n = 1;
    while path.exists() {
        n += 1;
        path = out.join(format!("recording-{stamp}-{n}.mcap"));
    }
    let r = Recorder::create(
        &path,
        &config.site_id,
        fleet.len(),
        &config.recording,
        config.live.recording_chunk_kib * 1024,
    )
    .map_err(io(&path))?;
    Ok(Recording {
        thread: RecorderThread::spawn(r, fleet.clone()),
        path,
    })
}

/// Delete the recordings (`recording-*.mcap`) in `out` last written more than `keep` ago, except
/// `current`; returns how many. A file that cannot be deleted is logged and kept for the next try.
fn delete_old_recordings(out: &Path, keep: Duration, current: Option<&Path>) -> usize {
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
        if snapshot::older_than(&path, keep) {
            match std::fs::remove_file(&path) {
                Ok(()) => {
                    tracing::info!(file = %path.display(), "recording older than live.recording_keep_days deleted");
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

/// The alerts service: one alerts.jsonl line per sample, and a wake-up event.
struct AlertPublisher {
    publisher: iceoryx2::port::publisher::Publisher<ipc::Service, [u8], ()>,
    notifier: iceoryx2::port::notifier::Notifier<ipc::Service>,
    progress: iceoryx2::port::publisher::Publisher<ipc::Service, super::Progress, ()>,
}

impl AlertPublisher {
    fn receipt(&self, p: super::Progress) {
        if let Err(e) = self.progress.send_copy(p) {
            tracing::debug!("progress not published: {e:?}");
        }
    }

    fn send(&self, rec: &AlertRecord) {
        self.send_line(&serde_json::to_vec(rec).expect("alert serialises"));
    }

    /// One JSON line: an alert, or an `ingest_gap` record.
    fn send_line(&self, line: &[u8]) {
        let sent = self
            .publisher
            .loan_slice_uninit(line.len())
            .map_err(|e| format!("{e:?}"))
            .and_then(|s| {
                s.write_from_slice(line)
                    .send()
                    .map_err(|e| format!("{e:?}"))
            });
        match sent {
            Ok(_) => {
                let _ = self.notifier.notify();
            }
            // The file is the record; a subscriber that is gone or full must not stop analysis.
            Err(e) => tracing::warn!("alert not published on iceoryx2: {e}"),
        }
    }
}

pub fn run(config: &Config, opts: &RunOptions) -> Result<RunReport, LiveError> {
    let out = opts
        .out_dir
        .clone()
        .unwrap_or_else(|| PathBuf::from(&config.live.out_dir));
    haulmon_engine::engine::create_out_dir(&out)?;
    // One daemon per folder: the OS drops the lock with the process, also after kill -9.
    let lock_path = out.join("daemon.lock");
    let lock = File::create(&lock_path).map_err(io(&lock_path))?;
    if lock.try_lock().is_err() {
        return Err(LiveError::State(format!(
            "another `haulmon run` is using {}",
            out.display()
        )));
    }

    let fleet = Arc::new(Fleet::from_config(config));
    let names = ServiceNames::new(config, opts.prefix.as_deref());
    // With the feed on, the daemon keeps the work orders the feed shows, in its folder unless told.
    let orders_db = opts
        .orders
        .clone()
        .or_else(|| (!config.feed.bind.is_empty()).then(|| out.join("orders.sqlite")));
    let metrics = Arc::new(LiveMetrics::default());
    metrics
        .started_unix_s
        .set((super::unix_ns() / 1_000_000_000) as i64);
    let predictors = merge_predictors(&config.mlr.predictors, &opts.predictors);
    // `segments.site = "learn"`: the network is learned from the samples as they come (RoadLearning).
    let learning =
        config.segments.enabled && config.segments.site == haulmon_engine::pipeline::LEARN_SITE;
    let site = if learning {
        None
    } else {
        haulmon_engine::pipeline::segment_site(config)
            .map_err(|e| LiveError::State(e.to_string()))?
    };
    let alerts_log = RotatedLog::at(&out.join("alerts.jsonl"));
    let rejected_log = RotatedLog::at(&out.join("rejected.csv"));
    let gaps_path = out.join("ingest_gaps.jsonl");

    // Rebuild the analysis before anything new arrives: the newest snapshot that checks out, then the
    // journal files after it.
    let journal_path = out.join("journal.bin");
    let limits = SampleLimits::from_config(config);
    // `in_force`: learning, the network file a snapshot was taken on (None: none yet).
    let fresh_state = |in_force: Option<u64>| -> Result<State, LiveError> {
        let mut roads = learning
            .then(|| RoadLearning::new(config, &out))
            .transpose()
            .map_err(LiveError::State)?;
        let learned_site = roads
            .as_mut()
            .map(|l| l.restore_in_force(in_force))
            .transpose()
            .map_err(LiveError::State)?;
        let mut engine = Engine::new(
            config,
            fleet.clone(),
            &predictors,
            learned_site.as_ref().or(site.as_ref()),
            // The recording starts after the rebuild: the journal's samples are recorded already.
            Sinks::in_folder(&out, OpenMode::Append)?,
        );
        engine.set_calibration_cache(CalibrationCache::from_config(
            &config.calibration_cache,
            Some(&out),
        ));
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
            service: names.samples.clone(),
            failpoint: Failpoint::from_env(),
            journal_blocked: false,
            journal_base: 0,
            accepted: Vec::new(),
            fleet: fleet.clone(),
            feed: None,
            orders: orders_db.clone(),
            roads,
        })
    };
    let mut st = fresh_state(None)?;
    // Learning, the networks are in the snapshot's state and the network files, not in the key.
    let analysis_key = snapshot::analysis_key(config, &predictors, site.as_ref());
    let generations = snapshot::list(&out).map_err(io(&out))?;
    let mut faults: Vec<(PathBuf, super::journal::Fault)> = Vec::new();
    let load_start = Instant::now();
    let mut restored: Option<(u64, u64)> = None;
    let mut logs_at: Option<(LogPosition, LogPosition)> = None;
    for &gen in generations.snapshots.iter().rev() {
        let path = snapshot::snapshot_path(&out, gen);
        match snapshot::read(&out, gen, analysis_key) {
            Ok(state) => match on_network_in_force(&state, &fresh_state).and_then(|fresh| {
                st = fresh;
                st.load_state(&state).map_err(|e| e.to_string())
            }) {
                Ok((journal_samples, logs)) => {
                    restored = Some((gen, journal_samples));
                    logs_at = Some(logs);
                    break;
                }
                Err(e) => {
                    tracing::error!(snapshot = %path.display(), "snapshot not loaded: {e}");
                    faults.push((path, Fault::SnapshotUnusable { why: e }));
                    st = fresh_state(None)?;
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
    super::metrics::raise_to(&metrics.snapshot_restored_samples, snapshot_samples);
    // What the files hold beyond the snapshot: alerts the journal after it may bring again (counted,
    // not written twice), and rejected rows (rows read = accepted + rejected; a batch's rejected rows
    // are written before its journal block).
    st.engine
        .skip_written(existing_alert_ids(&alerts_log, logs_at.map(|l| l.0))?);
    let (rejected_total, rejected_by_reason) =
        rejected_counts(&rejected_log, logs_at.map(|l| l.1))?;
    st.engine
        .restore_rejected(rejected_total, rejected_by_reason);
    super::metrics::raise_to(&metrics.rejected_samples, st.engine.rows().rejected);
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
        if let Err(e) = result {
            rebuild_error = Some(e);
        }
    };
    // The archived generations after the snapshot, in order; a missing one is a discontinuity.
    let mut replayed = Recovered::default();
    let mut expected_gen = from_gen + 1;
    for &gen in generations.journals.iter().filter(|&&g| g > from_gen) {
        let path = snapshot::archive_path(&out, gen);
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
        let (_, recovered) = Journal::open(&path, fleet_hash(&fleet), &mut rebuild)?;
        replayed.add(recovered, &path, &mut faults);
    }
    let archived_samples = replayed.samples;
    let (journal, recovered) = Journal::open(&journal_path, fleet_hash(&fleet), &mut rebuild)?;
    let mut journal = journal;
    replayed.add(recovered, &journal_path, &mut faults);
    if let Some(e) = rebuild_error {
        return Err(e);
    }
    st.journal_base = snapshot_samples + archived_samples;
    if let Some(l) = st.roads.as_mut() {
        // Networks beyond the journal (a power cut took its tail after they were taken) hold now.
        for site in l.remaining_files() {
            if let Err(problem) = site.and_then(|site| st.engine.update_site(&site)) {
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
    super::metrics::raise_to(&metrics.journal_replayed_samples, replayed.samples);
    super::metrics::raise_to(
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
    let mut snapshots = Snapshots {
        out: out.clone(),
        key: analysis_key,
        fleet_hash: fleet_hash(&fleet),
        generation: generations.last(),
        taken: Instant::now(),
        every_samples: config.live.snapshot_every_samples,
        every: Duration::from_secs_f64(config.live.snapshot_interval_minutes * 60.0),
        keep: Duration::from_secs_f64(config.live.journal_keep_days * 86_400.0),
        retry_at: None,
    };

    if config.recording.enabled {
        st.engine
            .replace_recording(Some(new_recording(&out, config, &fleet)?));
    }
    let recording_keep = Duration::from_secs_f64(config.live.recording_keep_days * 86_400.0);
    let prune_recordings = |st: &State| {
        if !recording_keep.is_zero() {
            delete_old_recordings(&out, recording_keep, st.engine.recording_path());
        }
    };
    prune_recordings(&st);
    let mut recording_started = Instant::now();
    let mut log_rotation = LogRotation::new(
        config,
        [
            alerts_log.clone(),
            rejected_log.clone(),
            RotatedLog::at(&gaps_path),
        ],
    );
    log_rotation.prune(&st);
    let report_every = Duration::from_secs_f64(config.live.report_interval_minutes * 60.0);
    let mut reported = Instant::now();
    let rotate = Duration::from_secs(config.live.recording_rotate_minutes * 60);

    let node = super::node(config, "haulmon-run")?;
    // iceoryx2 installs its SIGINT/SIGTERM handler on its first look for a termination request. Look
    // now, before metrics.addr tells that the daemon is up: a SIGTERM between that and the first wait
    // would otherwise kill the process with the default action, and the stop would not be graceful.
    let stopped_early = node.wait(Duration::ZERO).is_err();
    metrics
        .dead_nodes_cleaned
        .inc_by(super::clean_dead_nodes(&node));
    let service = super::samples_service(&node, config, &names)?;
    let subscriber = service
        .subscriber_builder()
        .buffer_size(config.live.subscriber_buffer_batches)
        .create()
        .map_err(ipc("create subscriber"))?;
    let wake = super::event_service(&node, &names.samples_wake)?;
    let listener = wake
        .listener_builder()
        .create()
        .map_err(ipc("create listener"))?;
    let alerts_service = node
        .service_builder(&ServiceName::new(&names.alerts).map_err(ipc("service name"))?)
        .publish_subscribe::<[u8]>()
        // Room for a burst of alerts per consumer; a consumer that falls further behind loses the oldest
        // (alerts.jsonl is the record).
        .subscriber_max_buffer_size(1024)
        .max_subscribers(16)
        .open_or_create()
        .map_err(ipc(&names.alerts))?;
    let alerts_out = AlertPublisher {
        publisher: alerts_service
            .publisher_builder()
            .initial_max_slice_len(4096)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(ipc("create alerts publisher"))?,
        notifier: super::event_service(&node, &names.alerts_wake)?
            .notifier_builder()
            .create()
            .map_err(ipc("create alerts notifier"))?,
        progress: super::progress_service(&node, &names)?
            .publisher_builder()
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(ipc("create progress publisher"))?,
    };

    // The feed and the metrics: tokio tasks beside this thread, which keeps doing the ingest alone.
    let runtime = haulmon_feed::runtime().map_err(|e| LiveError::State(e.to_string()))?;
    let mut servers = Vec::new();
    if !config.live.metrics_addr.is_empty() {
        let running = super::metrics::serve(
            runtime.handle(),
            &config.live.metrics_addr,
            haulmon_feed::Limits::from_config(&config.feed),
            metrics.clone(),
        )?;
        let bound = running.addr;
        let p = out.join("metrics.addr");
        std::fs::write(&p, format!("{bound}\n")).map_err(io(&p))?;
        tracing::info!(%bound, "metrics at http://{bound}/metrics");
        servers.push(running);
    }
    if let Some(db) = &orders_db {
        if !config.feed.bind.is_empty() {
            let bind = config.feed.bind.parse().map_err(|_| {
                LiveError::State(format!(
                    "feed.bind `{}` is not an address",
                    config.feed.bind
                ))
            })?;
            let feed = haulmon_feed::Feed::new(&out, db, config.feed.event_history)
                .map_err(|e| LiveError::State(e.to_string()))?;
            let running = haulmon_feed::start(
                runtime.handle(),
                feed.clone(),
                bind,
                haulmon_feed::token_from(&config.feed),
                &config.feed,
            )
            .map_err(|e| LiveError::State(format!("feed.bind: {e}")))?;
            let bound = running.addr;
            // The last report, until the first one of this run.
            if let Ok((json, geo, n)) = haulmon_feed::load_segments(&out) {
                feed.set_segments(json, geo, n);
            }
            if let Ok(geo) = std::fs::read_to_string(out.join("site.learned.geojson")) {
                feed.set_roads_quietly(geo);
            }
            let p = out.join("feed.addr");
            std::fs::write(&p, format!("{bound}\n")).map_err(io(&p))?;
            tracing::info!(%bound, "grader feed at http://{bound}/");
            st.feed = Some(feed);
            servers.push(running);
        }
    }

    let waitset = WaitSetBuilder::new()
        .create::<ipc::Service>()
        .map_err(ipc("create waitset"))?;
    let wake_guard = waitset
        .attach_notification(&listener)
        .map_err(ipc("attach listener"))?;
    let housekeeping_every = Duration::from_millis(config.live.housekeeping_interval_ms);
    let mut housekept = Instant::now();
    let tick = waitset
        .attach_interval(housekeeping_every)
        .map_err(ipc("attach interval"))?;
    tracing::info!(service = %names.samples, out = %out.display(), "haulmon run: waiting for samples");

    let mut failure: Option<LiveError> = None;
    // Everything in the buffer, then one journal sync and the receipts it allows.
    let drain = |st: &mut State, journal: &mut Journal| -> Result<(), LiveError> {
        let mut since_confirm = 0;
        while let Some(sample) = subscriber.receive().map_err(ipc("receive"))? {
            let header = *sample.user_header();
            let publisher = super::publisher_key(sample.header().publisher_id().value(), &header);
            let port = sample.header().publisher_id().value();
            st.on_batch(
                publisher,
                port,
                &header,
                sample.payload(),
                journal,
                &alerts_out,
            )?;
            since_confirm += 1;
            if since_confirm == RECEIPT_EVERY_BATCHES {
                st.confirm(journal, &alerts_out)?;
                since_confirm = 0;
            }
        }
        st.confirm(journal, &alerts_out)
    };
    let on_event = |id: WaitSetAttachmentId<ipc::Service>| {
        if id.has_event_from(&wake_guard) {
            // Consume the wake-ups; the samples themselves are in the subscriber's buffer.
            let _ = listener.try_wait(|_| {});
        }
        let mut step = || -> Result<(), LiveError> {
            drain(&mut st, &mut journal)?;
            // By the clock as well as by the interval's event: under a stream that wakes the daemon
            // without pause, the WaitSet may report only the publishers' events, and the housekeeping
            // (snapshots, reports, recording rotation) must not wait for a quiet moment.
            if id.has_event_from(&tick) || housekept.elapsed() >= housekeeping_every {
                housekept = Instant::now();
                metrics
                    .dead_nodes_cleaned
                    .inc_by(super::clean_dead_nodes(&node));
                journal.sync()?;
                st.engine.sync_alerts()?;
                // A learn that finished while no batch came.
                st.take_learned(st.journal_base + journal.len_samples());
                if snapshots.due(&journal) {
                    snapshots.take(&mut st, &mut journal);
                }
                log_rotation.look(&mut st, &gaps_path);
                if !report_every.is_zero() && reported.elapsed() >= report_every {
                    st.write_reports(&out)?;
                    reported = Instant::now();
                }
                if !rotate.is_zero() && recording_started.elapsed() >= rotate {
                    if let Some(r) = st.engine.replace_recording(None) {
                        let note = serde_json::json!({"rotated": true, "accepted_samples": st.engine.rows().accepted});
                        r.finish(&note.to_string())?;
                        st.engine
                            .replace_recording(Some(new_recording(&out, &st.config, &fleet)?));
                    }
                    prune_recordings(&st);
                    recording_started = Instant::now();
                }
            }
            Ok(())
        };
        match step() {
            Ok(()) => CallbackProgression::Continue,
            Err(e) => {
                failure = Some(e);
                CallbackProgression::Stop
            }
        }
    };
    let result = if stopped_early {
        Ok(WaitSetRunResult::TerminationRequest)
    } else {
        waitset.wait_and_process(on_event)
    };
    drop(tick);
    drop(wake_guard);
    if let Some(e) = failure {
        return Err(e);
    }
    match result {
        Ok(WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt) => {
            tracing::info!("termination requested: draining and finishing")
        }
        Ok(other) => tracing::info!(?other, "wait loop ended"),
        Err(e) => return Err(LiveError::Ipc(format!("wait: {e:?}"))),
    }
    drain(&mut st, &mut journal)?;
    // A snapshot now makes the next start quick: it loads instead of replaying this run's journal.
    if journal.len_samples() > 0 && (snapshots.every_samples > 0 || !snapshots.every.is_zero()) {
        snapshots.take(&mut st, &mut journal);
    }

    // Open events stay open: the trucks go on while the daemon restarts, and the journal brings the
    // events back to continue (a stream's end, END_OF_STREAM, is what closes them). The reports cover
    // what closed so far.
    let summary_text = st.write_reports(&out)?;
    journal.sync()?;
    runtime.block_on(async {
        for s in servers {
            s.stop().await;
        }
    });
    runtime.shutdown_timeout(Duration::from_secs(1));
    st.engine.close(&summary_text)?;
    let m = &metrics;
    let report = RunReport {
        out_dir: out.display().to_string(),
        service: names.samples.clone(),
        snapshot_restored_samples: m.snapshot_restored_samples.get(),
        journal_replayed_samples: m.journal_replayed_samples.get(),
        received_samples: m.received_samples.get(),
        accepted_samples: m.accepted_samples.get(),
        rejected_samples: m.rejected_samples.get(),
        dropped_samples: m.dropped_samples.get(),
        alerts_written: m.alerts_written.get(),
        alerts_recovered: m.alerts_recovered.get(),
        alerts_deduplicated: m.alerts_deduplicated.get(),
        dead_nodes_cleaned: m.dead_nodes_cleaned.get(),
    };
    let p = out.join("run.json");
    haulmon_engine::engine::write_atomically(
        &p,
        format!(
            "{}\n",
            serde_json::to_string_pretty(&report).expect("report")
        )
        .as_bytes(),
    )
    .map_err(io(&p))?;
    drop(lock);
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The per-publisher state is bounded: past `max_known_publishers` a new publisher replaces the one idle
    /// longest once that has been idle for the forget time, and is refused before; known ones always
    /// pass.
    #[test]
    fn publishers_past_the_cap_replace_the_idlest_or_are_refused() {
        let mut book = PublisherBook {
            last_seen: HashMap::new(),
            max: 2,
            forget_after: Duration::from_secs(3_600),
        };
        let t0 = Instant::now();
        assert_eq!(book.admit(1, t0), Admission::Taken);
        assert_eq!(
            book.admit(2, t0 + Duration::from_secs(10)),
            Admission::Taken
        );
        assert_eq!(book.admit(3, t0 + Duration::from_secs(20)), Admission::Full);
        assert_eq!(
            book.admit(1, t0 + Duration::from_secs(30)),
            Admission::Taken
        );
        // Publisher 2 is now the idlest; once idle for the hour, 3 takes its place.
        let later = t0 + Duration::from_secs(10 + 3_600);
        assert_eq!(book.admit(3, later), Admission::Replaces(2));
        assert_eq!(book.admit(2, later), Admission::Full);
        assert_eq!(book.last_seen.len(), 2);
        // Publishers restored at a start count against the cap: a new one waits for one to go idle.
        let mut restarted = PublisherBook {
            last_seen: HashMap::new(),
            max: 2,
            forget_after: Duration::from_secs(3_600),
        };
        restarted.seed([1, 3], t0);
        assert_eq!(restarted.admit(4, t0), Admission::Full);
        assert_eq!(
            restarted.admit(3, t0 + Duration::from_secs(10)),
            Admission::Taken
        );
        assert_eq!(
            restarted.admit(4, t0 + Duration::from_secs(3_600)),
            Admission::Replaces(1)
        );
    }

    /// From a snapshot's place, the restart reads only what follows it, across rotated parts: the alert
    /// ids after it, and the rejected rows after it (their counts before it are in the snapshot).
    /// Without a place, or with one past the log, everything left is read.
    #[test]
    fn a_restart_reads_the_logs_after_the_snapshots_place_across_parts() {
        use haulmon_engine::sink::rejected::RejectedWriter;
        use haulmon_ingest::{RejectReason, RejectedRow};
        use std::io::Write as _;
        let dir = tempfile::tempdir().unwrap();
        let alerts = RotatedLog::at(&dir.path().join("alerts.jsonl"));
        let rejected = RotatedLog::at(&dir.path().join("rejected.csv"));
        let mut a = AlertWriter::append(&alerts.active_path()).unwrap();
        let mut r = RejectedWriter::append(&rejected.active_path()).unwrap();
        let every = Rotation {
            max_bytes: 0,
            new_day: true,
        };
        let row = |line: u64, reason: RejectReason| RejectedRow {
            file: "f.csv".into(),
            line,
            reason,
            raw: "1,2".into(),
        };
        let mut at = None;
        for i in 0..6u64 {
            if i == 4 {
                // The snapshot's place: mid-part (part 3 holds line 3), after 4 alerts and 4 rows.
                a.flush().unwrap();
                r.flush().unwrap();
                at = Some((
                    LogPosition {
                        part: alerts.active_number().unwrap(),
                        offset: a.bytes().unwrap(),
                    },
                    LogPosition {
                        part: rejected.active_number().unwrap(),
                        offset: r.bytes().unwrap(),
                    },
                ));
            }
            a.write(&serde_json::json!({ "id": format!("a{i}") }))
                .unwrap();
            let reason = if i % 2 == 0 {
                RejectReason::TimeBackwards {
                    previous: "2019-07-01T00:00:00.000Z".into(),
                }
            } else {
                RejectReason::Duplicate
            };
            r.write(&row(i, reason)).unwrap();
            if i % 2 == 0 {
                a.rotate_if(&alerts.active_path(), every).unwrap();
                r.rotate_if(&rejected.active_path(), every).unwrap();
            }
        }
        a.flush().unwrap();
        r.flush().unwrap();
        // A half-written last alert line is cut off.
        std::fs::OpenOptions::new()
            .append(true)
            .open(alerts.active_path())
            .unwrap()
            .write_all(b"{\"id\":\"a6")
            .unwrap();
        let (at_alerts, at_rejected) = at.unwrap();
        let ids = existing_alert_ids(&alerts, Some(at_alerts)).unwrap();
        let want: HashSet<String> = ["a4", "a5"].map(String::from).into();
        assert_eq!(ids, want);
        assert_eq!(at_alerts.part, 3);
        assert!(at_alerts.offset > 0);
        let (n, by) = rejected_counts(&rejected, Some(at_rejected)).unwrap();
        assert_eq!(n, 2);
        assert_eq!(by["time_backwards"], 1);
        assert_eq!(by["duplicate_row"], 1);
        assert_eq!(rejected_counts(&rejected, None).unwrap().0, 6);
        assert_eq!(existing_alert_ids(&alerts, None).unwrap().len(), 6);
        let past = LogPosition {
            part: 99,
            offset: 0,
        };
        assert_eq!(existing_alert_ids(&alerts, Some(past)).unwrap().len(), 6);
        assert!(std::fs::read_to_string(alerts.active_path())
            .unwrap()
            .ends_with('\n'));
    }

    /// A header from a publisher that keeps no batch before this one.
    fn header(seq: u64, samples_before: u64) -> BatchHeader {
        BatchHeader {
            seq,
            samples_before,
            oldest_kept_seq: seq,
            ..Default::default()
        }
    }

    /// 8111aae took these, and its counters went wrong (a drop of 18446744073709551614 samples, a
    /// counter going backwards, duplicate gap ids) or its memory grew (a 1,000,000-sample batch).
    #[test]
    fn hostile_headers_are_refused_and_honest_gaps_are_not() {
        let exp = Expect {
            seq: 10,
            samples_before: 2_560,
        };
        let verdict = |h: BatchHeader, n: usize| judge(exp, &h, n, 4096);
        // The next batch, and an honest gap of 3 batches (up to 3 × 4096 samples never arrived).
        assert_eq!(verdict(header(10, 2_560), 256), Verdict::Take);
        assert_eq!(verdict(header(13, 2_560 + 768), 256), Verdict::Take);
        assert_eq!(verdict(header(13, 2_560 + 3 * 4096), 0), Verdict::Take);
        for (h, n, why) in [
            // A repeated number whose samples run past what was taken: no resend, a lie.
            (header(9, 2_560), 1, "repeats or goes back"),
            (header(3, 2_500), 256, "repeats or goes back"),
            (header(9, u64::MAX - 5), 256, "repeats or goes back"),
            (header(u64::MAX, 2_816), 256, "jumps impossibly far"),
            (header(u64::MAX - 1, 2_816), 256, "jumps impossibly far"),
            (header(11, 100), 256, "sample count goes back"),
            (
                header(10, u64::MAX - 5),
                256,
                "beyond what the missing batches",
            ),
            (
                header(11, 2_560 + 4097),
                256,
                "beyond what the missing batches",
            ),
            (header(10, 2_560), 1_000_000, "max_batch_samples"),
        ] {
            let got = verdict(h, n);
            assert!(
                matches!(got, Verdict::Refuse(g) if g.contains(why)),
                "{h:?}: {got:?}"
            );
        }
    }

    /// Acknowledged delivery: what the journal holds is skipped when sent again, and a gap whose
    /// batches the publisher still keeps is filled by a resend instead of counted as a loss.
    #[test]
    fn resends_are_skipped_and_kept_gaps_wait_for_them() {
        let exp = Expect {
            seq: 10,
            samples_before: 2_560,
        };
        let verdict = |h: BatchHeader, n: usize| judge(exp, &h, n, 4096);
        // Batches 3 and 9 again, as a publisher resends them after a restart.
        assert_eq!(verdict(header(9, 2_304), 256), Verdict::Duplicate);
        assert_eq!(verdict(header(3, 768), 256), Verdict::Duplicate);
        // The publisher's hello: an empty batch 0.
        assert_eq!(verdict(header(0, 0), 0), Verdict::Duplicate);
        // Batch 12 arrives first; 10 and 11 are missing but still kept from batch 8 on: wait for them.
        let kept_from = |seq, h: BatchHeader| BatchHeader {
            oldest_kept_seq: seq,
            ..h
        };
        assert_eq!(
            verdict(kept_from(8, header(12, 2_560 + 512)), 256),
            Verdict::AwaitResend
        );
        assert_eq!(
            verdict(kept_from(10, header(12, 2_560 + 512)), 256),
            Verdict::AwaitResend
        );
        // Kept only from 11: batch 10 is gone for good, a gap to count.
        assert_eq!(
            verdict(kept_from(11, header(12, 2_560 + 512)), 256),
            Verdict::Take
        );
        // Missing batches that held no samples (empty ones, never kept) are no loss to wait for.
        assert_eq!(verdict(kept_from(0, header(12, 2_560)), 256), Verdict::Take);
    }

    /// The restart of a publisher with `--resume` while its previous run's last batches were still in
    /// the daemon's buffer (found by scripts/restart_soak.sh at 100,000 samples/s): the daemon took
    /// those (to seq 50279), the new run resumed from the older receipt and sent seq 50208 with other
    /// batch edges, each refused as going back, and the publisher stalled until its spool overflowed.
    /// Now the new run's hello makes it the current run, the old run's leftovers are dropped, and its
    /// first batch has the head the journal holds skipped.
    #[test]
    fn a_restarted_run_replaces_the_previous_one_mid_buffer() {
        let (old_port, new_port, key) = (7u128, 8u128, 42u128);
        let mut runs = Runs::default();
        let batch = |seq: u64, before: u64| BatchHeader {
            publisher_id: 42,
            ..header(seq, before)
        };
        let hundred = vec![StrutSample::default(); 100];
        assert!(runs.admit(key, old_port, &batch(50278, 5_660_321), &hundred));
        // What the old run's batches brought: 100 samples past the receipt of 5,660,421.
        let exp = Expect {
            seq: 50279,
            samples_before: 5_660_521,
        };
        let resumed = batch(50208, 5_660_421);
        assert!(
            matches!(judge(exp, &resumed, 256, 4096), Verdict::Refuse(_)),
            "judged as one run"
        );
        assert!(runs.admit(key, new_port, &batch(0, 0), &[]), "the hello");
        assert!(
            !runs.admit(key, old_port, &batch(50279, 5_660_521), &hundred),
            "the old run's leftover"
        );
        assert!(runs.admit(key, new_port, &resumed, &[]));
        let (skip, rebased) = runs.rebase(key, exp, &resumed, 256);
        assert_eq!(skip, 100);
        let tail = BatchHeader {
            samples_before: resumed.samples_before + 100,
            ..resumed
        };
        assert_eq!(judge(rebased, &tail, 156, 4096), Verdict::Take);
        // Once the new run has had samples taken, it is judged strictly again.
        runs.restarted.remove(&key);
        assert_eq!(runs.rebase(key, exp, &resumed, 256), (0, exp));
    }
}
