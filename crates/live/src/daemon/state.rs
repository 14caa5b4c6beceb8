//! The daemon's state between batches, and what it does with accepted samples: analysis, alerts out
//! (alerts.jsonl, iceoryx2, the feed), road learning, work orders and reports.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::delivery::{Expect, PublisherBook, ResendAsk, Runs};
use super::write_faults::WriteFaults;
use super::Failpoint;
use crate::metrics::LiveMetrics;
use crate::road_learning::RoadLearning;
use crate::{ipc, LiveError};
use haulmon_core::config::Config;
use haulmon_core::fleet::Fleet;
use haulmon_core::sample::StrutSample;
use haulmon_engine::engine::{Engine, StoppedRecording};
use haulmon_engine::incident_store::IncidentStore;
use haulmon_engine::incidents::IncidentRecord;
use haulmon_engine::sink::alerts::{AlertRecord, AlertWriter};
use haulmon_ingest::check::{SampleLimits, TruckOrder};

/// Everything the per-batch work touches.
pub(super) struct State {
    pub(super) config: Config,
    pub(super) fleet: Arc<Fleet>,
    pub(super) limits: SampleLimits,
    pub(super) order: TruckOrder,
    /// The analysis, alerts, rejected rows and recording: the same engine replay drives.
    pub(super) engine: Engine,
    /// ingest_gaps.jsonl: one line per detected sequence gap.
    pub(super) ingest_gaps: AlertWriter,
    pub(super) expect: HashMap<u128, Expect>,
    /// Publishers owed a receipt at the next journal sync, and whether it asks for a resend.
    pub(super) receipts_due: HashMap<u128, bool>,
    /// Each publisher's open resend request: from which batch, when first and last asked.
    pub(super) resend_asked: HashMap<u128, ResendAsk>,
    /// The trucks each publisher's stream carried since it began (indexed by truck), for its end.
    pub(super) trucks_of: HashMap<u128, Vec<bool>>,
    /// Each stable publisher's current run.
    pub(super) runs: Runs,
    pub(super) publishers: PublisherBook,
    pub(super) metrics: Arc<LiveMetrics>,
    pub(super) service: String,
    pub(super) failpoint: Failpoint,
    /// The last journal append failed (a full disk): batches are refused until one succeeds.
    pub(super) writes_blocked: bool,
    /// Failed writes, per file, counted and logged once per episode.
    pub(super) writes: WriteFaults,
    /// The recording a failed write stopped, until a new file takes over (housekeeping).
    pub(super) recording_stopped: Option<StoppedRecording>,
    /// Alerts made while alerts.jsonl could not take them, to publish once it has (a batch's worth:
    /// no batch is taken meanwhile).
    pub(super) unpublished: Vec<AlertRecord>,
    /// Incident records made while incidents.jsonl could not take them, to fold into the store and
    /// publish once it has (as `unpublished`).
    pub(super) unpublished_incidents: Vec<IncidentRecord>,
    /// Samples journaled before the active journal file (the snapshot's and the archived files').
    pub(super) journal_base: u64,
    pub(super) accepted: Vec<StrutSample>,
    /// The grader feed's event entry (None with `feed.bind = ""`, and while rebuilding from the journal).
    pub(super) feed: Option<Arc<haulmon_feed::Feed>>,
    /// The work-order database (`--orders`, or the feed's default).
    pub(super) orders: Option<PathBuf>,
    /// The road network learned from the samples (`segments.site = "learn"`).
    pub(super) roads: Option<RoadLearning>,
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

impl State {
    /// Before a batch is analysed, the road network: live, a learn that has finished is taken from
    /// `index` (the samples journaled before the batch); rebuilding from the journal, the networks the
    /// run before took by then. Then the batch's samples go into the traces.
    pub(super) fn learn_roads(&mut self, index: u64, samples: &[StrutSample], live: bool) {
        if live {
            self.take_learned(index);
        } else if let Some(l) = self.roads.as_mut() {
            for site in l.due_files(index) {
                let taken = site.and_then(|site| Ok(self.engine.update_site(&site)?));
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
    pub(super) fn take_learned(&mut self, index: u64) {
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

    /// Count and log what the engine could not write since the last look (it holds alerts and rejected
    /// rows for the next try), and take over a recording it stopped, for the housekeeping to resume.
    pub(super) fn take_write_faults(&mut self) {
        // First: it also notices a recording whose writer failed while no batch came.
        let stopped = self.engine.take_stopped_recording();
        for f in self.engine.take_write_faults() {
            let then = match f.file {
                "recording" => "the recording pauses and resumes in a new file when space returns",
                _ => {
                    "held in memory and written when the file takes it; no batch is taken meanwhile"
                }
            };
            let problem = format!("{}: {}", f.path.display(), f.error);
            self.writes.failed(f.file, &problem, then);
            if f.file != "recording" {
                self.writes_blocked = true;
            }
        }
        if let Some(stopped) = stopped {
            tracing::warn!(
                recording = %stopped.path.display(),
                accepted_samples = stopped.accepted_samples,
                "recording paused after a failed write; its chunks so far stay readable"
            );
            self.recording_stopped.get_or_insert(stopped);
        }
    }

    /// Analyse accepted samples (the engine writes the alerts that are new), then publish those alerts.
    /// `sent_unix_ns`: when the batch was sent, for the latency histogram; `None` while rebuilding from
    /// the journal at start (nothing is recorded then, and already-written alerts are expected).
    pub(super) fn analyse(
        &mut self,
        samples: &[StrutSample],
        sent_unix_ns: Option<u64>,
        alerts_out: Option<&AlertPublisher>,
    ) -> Result<(), LiveError> {
        self.engine.accept(samples)?;
        self.publish_new_alerts(sent_unix_ns, alerts_out);
        self.publish_new_incidents();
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
    pub(super) fn forget_publisher(&mut self, publisher: u128) {
        self.expect.remove(&publisher);
        self.receipts_due.remove(&publisher);
        self.resend_asked.remove(&publisher);
        self.trucks_of.remove(&publisher);
        self.runs.ports.remove(&publisher);
        self.runs.restarted.remove(&publisher);
    }

    /// Remember which trucks a publisher's stream carries, for the end of that stream.
    pub(super) fn note_trucks(&mut self, publisher: u128, samples: &[StrutSample]) {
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
    pub(super) fn end_stream(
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
        self.publish_new_incidents();
        if alerts_out.is_some() {
            self.open_crossed();
        } else {
            self.engine.take_crossings();
        }
        Ok(())
    }

    /// Work orders for the segments the last batch took over the opening priority, at once: the feed's
    /// stream has them before the next report.
    pub(super) fn open_crossed(&mut self) {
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
    pub(super) fn publish_new_alerts(
        &mut self,
        sent_unix_ns: Option<u64>,
        alerts_out: Option<&AlertPublisher>,
    ) {
        let m = &self.metrics;
        let new = self.engine.new_alerts();
        crate::metrics::raise_to(&m.alerts_deduplicated, self.engine.deduplicated());
        let Some(p) = alerts_out else {
            // No alerts service yet: the rebuild from the journal at start, whose new alerts a crash
            // held back.
            m.alerts_written.inc_by(new.len() as u64);
            m.alerts_recovered.inc_by(new.len() as u64);
            return;
        };
        if self.engine.held_bytes() > 0 || !self.unpublished.is_empty() {
            // alerts.jsonl has not taken them yet (a full disk): they go out, in order, once it has
            // ([`State::publish_unpublished`]), so that nothing is published that is not on disk.
            self.unpublished.extend(new.iter().cloned());
            return;
        }
        m.alerts_written.inc_by(new.len() as u64);
        for rec in new {
            if let Some(feed) = &self.feed {
                feed.publish_alert(rec);
            }
            p.send(rec);
            if let Some(sent) = sent_unix_ns {
                m.publish_to_alert
                    .observe_ns(crate::unix_ns().saturating_sub(sent));
            }
        }
    }

    /// Fold the incident records the engine's last step wrote into the store (`--orders`) and send each
    /// on the feed as an `incident` event; while incidents.jsonl has not taken them (a full disk), they
    /// wait, in order, for [`State::publish_unpublished`]. Rebuilding from the journal, the records a
    /// crash held back are folded too (there is no feed yet).
    pub(super) fn publish_new_incidents(&mut self) {
        self.unpublished_incidents
            .extend(self.engine.new_incidents().iter().cloned());
        self.publish_unpublished_incidents();
    }

    /// The incident records kept back (all made so far, none while the engine holds unwritten lines).
    fn publish_unpublished_incidents(&mut self) {
        if self.unpublished_incidents.is_empty() || self.engine.held_bytes() > 0 {
            return;
        }
        let records = std::mem::take(&mut self.unpublished_incidents);
        let lines: Vec<String> = records
            .iter()
            .map(|r| serde_json::to_string(r).expect("incident record serialises"))
            .collect();
        if let Some(db) = self.orders.as_deref() {
            // A side output, as the work orders: logged; the next start folds incidents.jsonl whole.
            if let Err(e) = IncidentStore::open(db).and_then(|mut s| s.fold(&lines)) {
                tracing::error!("incidents not folded into {}: {e}", db.display());
            }
        }
        if let Some(feed) = &self.feed {
            for line in lines {
                feed.publish_incident(line);
            }
        }
    }

    /// Publish the alerts kept back while alerts.jsonl could not take them, once it has (each drain).
    pub(super) fn publish_unpublished(&mut self, alerts_out: &AlertPublisher) {
        self.publish_unpublished_incidents();
        if self.unpublished.is_empty() || self.engine.held_bytes() > 0 {
            return;
        }
        self.metrics
            .alerts_written
            .inc_by(self.unpublished.len() as u64);
        for rec in self.unpublished.drain(..) {
            if let Some(feed) = &self.feed {
                feed.publish_alert(&rec);
            }
            alerts_out.send(&rec);
        }
    }

    /// summary.json, segments.json, segments.geojson (written atomically, for `haulmon serve` on this
    /// folder) and, with `--orders`, the work orders, over everything accepted so far. Returns the
    /// summary's text.
    pub(super) fn write_reports(&mut self, out: &Path) -> Result<String, LiveError> {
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
            crate::metrics::raise_to(&m.road_matched_samples, road.counts.matched);
            crate::metrics::raise_to(&m.road_unmatched_samples, road.counts.unmatched);
            crate::metrics::raise_to(&m.road_no_position_samples, road.counts.no_position);
            crate::metrics::raise_to(&m.road_stationary_samples, road.counts.stationary);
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
}

/// The alerts service: one alerts.jsonl line per sample, and a wake-up event.
pub(super) struct AlertPublisher {
    pub(super) publisher: iceoryx2::port::publisher::Publisher<ipc::Service, [u8], ()>,
    pub(super) notifier: iceoryx2::port::notifier::Notifier<ipc::Service>,
    pub(super) progress: iceoryx2::port::publisher::Publisher<ipc::Service, crate::Progress, ()>,
}

impl AlertPublisher {
    pub(super) fn receipt(&self, p: crate::Progress) {
        if let Err(e) = self.progress.send_copy(p) {
            tracing::debug!("progress not published: {e:?}");
        }
    }

    pub(super) fn send(&self, rec: &AlertRecord) {
        self.send_line(&serde_json::to_vec(rec).expect("alert serialises"));
    }

    /// One JSON line: an alert, or an `ingest_gap` record.
    pub(super) fn send_line(&self, line: &[u8]) {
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
