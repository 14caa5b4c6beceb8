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
//! never polls. SIGINT and SIGTERM end the wait (no other signal does, `signals`): the daemon drains,
//! journals and confirms what arrived, and finishes the MCAP file, summary and segment reports. Open
//! events stay open for the restart. A full disk stops nothing: every writer waits or retries
//! (`write_faults`, docs/LIVE.md "A full disk").
//!
//! The parts, by what a reader looks for: this module sets up and runs the wait loop; `delivery` is
//! the protocol's bookkeeping (the header judge, restarted publishers' runs, the publisher book);
//! `batch` is a batch's way in and the receipts; `state` what accepted samples go to; `restart`
//! and `after_snapshot` the rebuild at start; `housekeeping` the snapshots, rotation, retention,
//! reports and the recording's files.

mod after_snapshot;
mod batch;
mod delivery;
mod housekeeping;
mod restart;
mod signals;
mod state;
mod write_faults;

use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;

use super::journal::Journal;
use super::metrics::LiveMetrics;
use super::{ipc, snapshot, LiveError, ServiceNames};
use delivery::RECEIPT_EVERY_BATCHES;
use haulmon_core::config::Config;
use haulmon_core::fleet::Fleet;
use haulmon_models::predictor::{merge_predictors, Predictor};
use housekeeping::Housekeeping;
use restart::{Restored, Start};
use state::{AlertPublisher, State};
use write_faults::WriteFaults;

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

/// The address a server listens on, in `path` (metrics.addr, feed.addr) for the tools that find the
/// daemon by its folder. A full disk at start costs the file, not the daemon: the address is logged too.
fn write_addr(path: &Path, bound: std::net::SocketAddr, writes: &mut WriteFaults) {
    if let Err(e) = std::fs::write(path, format!("{bound}\n")) {
        writes.failed("addr", &io(path)(e), "the address is in the log only");
    }
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> LiveError + '_ {
    move |e| LiveError::Io(format!("{}: {e}", path.display()))
}

pub fn run(config: &Config, opts: &RunOptions) -> Result<RunReport, LiveError> {
    // From the first moment: a signal during the start (the rebuild) must not end the daemon either.
    signals::ignore_all_but_stop()?;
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

    let node = super::node(config, "haulmon-run")?;
    // iceoryx2 installs its SIGINT/SIGTERM handler on its first look for a termination request. Look
    // now, before the rebuild (seconds with a cold calibration cache): a SIGTERM during it is then a
    // graceful stop at the first wait, not the default action's kill, and neither is one between
    // metrics.addr telling that the daemon is up and that wait.
    let stopped_early = node.wait(Duration::ZERO).is_err();
    // With iceoryx2's handler in place (it catches some of them), every signal but SIGINT and SIGTERM
    // is ignored again.
    signals::ignore_all_but_stop()?;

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

    let start = Start {
        config,
        out: &out,
        fleet: &fleet,
        predictors: &predictors,
        site: site.as_ref(),
        learning,
        metrics: &metrics,
        service: &names.samples,
        orders: orders_db.as_deref(),
    };
    // Learning, the networks are in the snapshot's state and the network files, not in the key.
    let analysis_key = snapshot::analysis_key(config, &predictors, site.as_ref());
    let Restored {
        mut st,
        mut journal,
        last_generation,
    } = restart::restore(&start, analysis_key)?;
    // Incidents the store does not hold yet (a crash between incidents.jsonl and the store, a new
    // --orders file): the log folded whole; what the store holds changes nothing.
    if let Some(db) = &orders_db {
        match haulmon_engine::incident_store::fold_log(db, &out.join("incidents.jsonl")) {
            Ok(f) if f.records > 0 || f.bad > 0 => {
                tracing::info!(
                    records = f.records,
                    incidents = f.incidents,
                    damaged_lines = f.bad,
                    "incidents.jsonl folded into {}",
                    db.display()
                );
                // Each refused line with its file, line and problem, as serve logs them.
                f.log_refused();
            }
            Ok(_) => {}
            Err(e) => tracing::error!("incidents not folded into {}: {e}", db.display()),
        }
    }
    let mut housekeeping = Housekeeping::new(config, &out, &fleet, analysis_key, last_generation);
    housekeeping.start(&mut st)?;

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
        write_addr(&out.join("metrics.addr"), bound, &mut st.writes);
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
            feed.set_view(&haulmon_feed::View::of(config));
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
            write_addr(&out.join("feed.addr"), bound, &mut st.writes);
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
    let drain = |st: &mut State,
                 journal: &mut Journal,
                 housekeeping: &mut Housekeeping|
     -> Result<(), LiveError> {
        let mut since_confirm = 0;
        while let Some(sample) = subscriber.receive().map_err(ipc("receive"))? {
            let header = *sample.user_header();
            let publisher = super::publisher_key(sample.header().publisher_id().value(), &header);
            let port = sample.header().publisher_id().value();
            // A recording a full disk stopped goes on before the next batch is recorded, not only at
            // the next tick: the backlog the publishers resend once space returns is recorded too.
            if st.recording_stopped.is_some() {
                housekeeping.resume_recording(st);
            }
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
    let mut on_event = |id: WaitSetAttachmentId<ipc::Service>| {
        if id.has_event_from(&wake_guard) {
            // Consume the wake-ups; the samples themselves are in the subscriber's buffer.
            let _ = listener.try_wait(|_| {});
        }
        let mut step = || -> Result<(), LiveError> {
            drain(&mut st, &mut journal, &mut housekeeping)?;
            // By the clock as well as by the interval's event: under a stream that wakes the daemon
            // without pause, the WaitSet may report only the publishers' events, and the housekeeping
            // (snapshots, reports, recording rotation) must not wait for a quiet moment.
            if id.has_event_from(&tick) || housekept.elapsed() >= housekeeping_every {
                housekept = Instant::now();
                metrics
                    .dead_nodes_cleaned
                    .inc_by(super::clean_dead_nodes(&node));
                housekeeping.tick(&mut st, &mut journal)?;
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
    let result = loop {
        if stopped_early {
            break Ok(WaitSetRunResult::TerminationRequest);
        }
        match waitset.wait_and_process(&mut on_event) {
            // Any signal but SIGINT and SIGTERM, or a stop and continue (SIGSTOP or SIGTSTP, then
            // SIGCONT), can end the wait early: the daemon waits again.
            Ok(WaitSetRunResult::Interrupt) => {
                tracing::debug!(
                    "the wait was interrupted by a signal that is no stop: waiting again"
                )
            }
            other => break other,
        }
    };
    drop(tick);
    drop(wake_guard);
    if let Some(e) = failure {
        return Err(e);
    }
    match result {
        Ok(WaitSetRunResult::TerminationRequest) => {
            tracing::info!("termination requested: draining and finishing")
        }
        Ok(other) => tracing::info!(?other, "wait loop ended"),
        Err(e) => return Err(LiveError::Ipc(format!("wait: {e:?}"))),
    }
    drain(&mut st, &mut journal, &mut housekeeping)?;
    // A recording stopped by a full disk that has room again says what it lacks before the stop.
    if st.recording_stopped.is_some() {
        housekeeping.resume_recording(&mut st);
    }
    housekeeping.finish(&mut st, &mut journal);

    // Open events stay open: the trucks go on while the daemon restarts, and the journal brings the
    // events back to continue (a stream's end, END_OF_STREAM, is what closes them). The reports cover
    // what closed so far.
    // On a full disk the stop writes what it can, logs what it cannot, and still exits 0: the journal
    // holds every confirmed sample, and the next start rebuilds the rest from it.
    let summary_text = match st.write_reports(&out) {
        Ok(text) => text,
        Err(e) => {
            st.writes
                .failed("reports", &e, "the next start writes them from the journal");
            String::new()
        }
    };
    if let Err(e) = journal.sync() {
        st.writes.failed(
            "journal",
            &e,
            "what it did not take was never confirmed; its publishers resend it",
        );
    }
    // The feed and /metrics drain side by side: the stop waits for the slower, not for both in turn.
    runtime.block_on(async {
        let stops: Vec<_> = servers
            .into_iter()
            .map(|s| tokio::spawn(s.stop()))
            .collect();
        for stop in stops {
            let _ = stop.await;
        }
    });
    runtime.shutdown_timeout(Duration::from_secs(1));
    let held = st.engine.held_bytes() + st.ingest_gaps.held_bytes();
    if held > 0 {
        tracing::error!(
            bytes = held,
            "stopping with alerts or rejected rows the disk did not take: the next start writes the \
             alerts again from the journal; rejected rows still held are lost, text and count"
        );
    }
    let mut writes = std::mem::replace(&mut st.writes, WriteFaults::new(metrics.clone()));
    if let Err(e) = st.engine.close(&summary_text) {
        writes.failed("close", &e, "stopping with what could be written");
    }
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
    let text = format!(
        "{}\n",
        serde_json::to_string_pretty(&report).expect("report")
    );
    if let Err(e) = haulmon_engine::durable::write_atomically(&p, text.as_bytes()) {
        writes.failed(
            "run_json",
            &io(&p)(e),
            "the report is on standard output only",
        );
    }
    drop(lock);
    Ok(report)
}
