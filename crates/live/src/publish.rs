//! `haulmon publish`: a log (or several) as a live stream of [`StrutSample`] batches over iceoryx2.
//!
//! It reads with the replay's own ingest (same validation, same per-truck time merge), so what it sends is
//! what a replay would analyse. Rows the ingest rejects are counted and reported, not sent. It waits for a
//! subscriber before sending and pauses while there is none, because a log replayed into the void is lost.

use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::*;

use super::{ipc, BatchHeader, LiveError, Progress, ServiceNames};
use haulmon_core::config::Config;
use haulmon_core::fleet::Fleet;
use haulmon_core::sample::StrutSample;
use haulmon_ingest::csv::RowSchema;
use haulmon_ingest::{Item, LogMerge};

/// How fast to send.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Rate {
    /// At the pace of the samples' own timestamps.
    Realtime,
    /// N times the samples' own pace.
    Speedup(f64),
    /// A fixed number of samples per second, whatever their timestamps.
    PerSecond(f64),
    /// As fast as the subscriber takes them.
    Max,
}

/// A `--rate` that is none of the accepted forms.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("`{0}`: expected realtime, max, Nx (e.g. 60x) or N/s (e.g. 10000/s)")]
pub struct RateError(pub String);

impl std::str::FromStr for Rate {
    type Err = RateError;
    fn from_str(s: &str) -> Result<Rate, RateError> {
        let bad = || RateError(s.to_string());
        let positive = |v: &str| {
            v.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite() && *v > 0.0)
                .ok_or_else(bad)
        };
        match s {
            "realtime" => Ok(Rate::Realtime),
            "max" => Ok(Rate::Max),
            _ if s.ends_with("/s") => positive(&s[..s.len() - 2]).map(Rate::PerSecond),
            _ if s.ends_with('x') => positive(&s[..s.len() - 1]).map(Rate::Speedup),
            _ => Err(bad()),
        }
    }
}

pub struct PublishOptions {
    pub rate: Rate,
    /// Samples per batch (at most `live.max_batch_samples`).
    pub batch: usize,
    /// Overrides `live.service_prefix`.
    pub prefix: Option<String>,
    /// Give up if no subscriber appears within this long (also after one went away).
    pub wait_for_subscriber: Duration,
    /// A stable identity (`--publisher-id`): the daemon then knows this publisher across restarts of
    /// either side, and this publisher continues its sequence where the daemon's journal ends. None:
    /// the iceoryx2 port id, new with every start.
    pub publisher_id: Option<String>,
    /// With a stable id: skip the log's first samples that the daemon already confirmed, so that a
    /// restarted publisher of the same logs sends each sample once.
    pub resume: bool,
}

#[derive(Debug, Default, Clone, serde::Serialize)]
pub struct PublishReport {
    pub service: String,
    /// The key the daemon knows this publisher by, in hex (its stable id, or its iceoryx2 port id).
    pub publisher: String,
    pub rows_read: u64,
    /// With `--resume`: samples of the log skipped because the daemon already had them.
    pub samples_skipped_as_confirmed: u64,
    pub samples_sent: u64,
    pub batches_sent: u64,
    pub rows_rejected: u64,
    /// Batches (and their samples) that did not reach every subscriber: a full buffer past
    /// `live.publish_block_timeout_s`, or a subscriber that went away. With a spool they are sent again.
    pub batches_dropped_for_a_subscriber: u64,
    pub samples_dropped_for_a_subscriber: u64,
    /// The daemon's resend requests this publisher followed, and what it sent again.
    pub resends: u64,
    pub batches_resent: u64,
    pub samples_resent: u64,
    /// Unconfirmed batches forgotten because the spool (`live.publisher_spool_samples`) was full.
    pub spool_dropped_batches: u64,
    pub spool_dropped_samples: u64,
    /// Most samples the spool held at once.
    pub spool_peak_samples: u64,
    /// Samples of this publisher's stream the daemon confirmed journaled and synced (its receipts'
    /// `samples_through`, less the samples this publisher forgot for a full spool before that point:
    /// those the daemon counted lost, and they are in no journal).
    pub samples_confirmed: u64,
    pub elapsed_s: f64,
}

/// When sample `i` (time `t_ms`) is due, relative to the start.
struct Pacer {
    rate: Rate,
    start: Instant,
    first_ms: Option<i64>,
    sent: u64,
}

impl Pacer {
    fn due(&mut self, t_ms: i64) -> Option<Instant> {
        let first = *self.first_ms.get_or_insert(t_ms);
        let since = |s: f64| self.start + Duration::from_secs_f64(s.max(0.0));
        let due = match self.rate {
            Rate::Max => None,
            Rate::Realtime => Some(since((t_ms - first) as f64 / 1000.0)),
            Rate::Speedup(k) => Some(since((t_ms - first) as f64 / 1000.0 / k)),
            Rate::PerSecond(r) => Some(since(self.sent as f64 / r)),
        };
        self.sent += 1;
        due
    }
}

/// A batch kept until the daemon confirms it.
struct Kept {
    header: BatchHeader,
    samples: Vec<StrutSample>,
}

/// The batches sent but not yet confirmed, oldest first, at most `limit` samples in all (in memory: a
/// restarted publisher has lost them, which `--resume` makes up for by reading the log again).
#[derive(Default)]
struct Spool {
    kept: VecDeque<Kept>,
    samples: usize,
    limit: usize,
    peak: usize,
}

impl Spool {
    fn new(limit: usize) -> Spool {
        Spool {
            limit,
            ..Default::default()
        }
    }

    fn enabled(&self) -> bool {
        self.limit > 0
    }

    fn oldest_seq(&self) -> Option<u64> {
        self.kept.front().map(|k| k.header.seq)
    }

    /// Forget the batches the daemon confirmed: those before `next_seq`.
    fn confirm(&mut self, next_seq: u64) {
        while self.kept.front().is_some_and(|k| k.header.seq < next_seq) {
            self.pop_oldest();
        }
    }

    /// Whether `n` more samples would pass the limit (a batch larger than the whole spool is kept
    /// alone).
    fn full_for(&self, n: usize) -> bool {
        !self.kept.is_empty() && self.samples + n > self.limit
    }

    fn push(&mut self, header: BatchHeader, samples: &[StrutSample]) {
        self.samples += samples.len();
        self.peak = self.peak.max(self.samples);
        self.kept.push_back(Kept {
            header,
            samples: samples.to_vec(),
        });
    }

    fn pop_oldest(&mut self) -> Option<Kept> {
        let k = self.kept.pop_front()?;
        self.samples -= k.samples.len();
        Some(k)
    }

    /// The kept batches from `seq` on, in order.
    fn from(&self, seq: u64) -> impl Iterator<Item = &Kept> {
        self.kept.iter().skip_while(move |k| k.header.seq < seq)
    }
}

type SamplesPublisher =
    iceoryx2::port::publisher::Publisher<ipc::Service, [StrutSample], BatchHeader>;
type ReceiptSubscriber = iceoryx2::port::subscriber::Subscriber<ipc::Service, Progress, ()>;

/// This publisher's end of the protocol (docs/LIVE.md, "Delivery"): send, keep, follow the receipts.
struct Link<'a> {
    node: &'a Node<ipc::Service>,
    service: &'a super::IpcSamplesService,
    name: &'a str,
    publisher: SamplesPublisher,
    notifier: iceoryx2::port::notifier::Notifier<ipc::Service>,
    receipts: ReceiptSubscriber,
    /// How long to wait for a subscriber, and for room in the spool.
    wait: Duration,
    block_timeout: Duration,
    /// The stable id sent in every header (0 = none) and the key receipts carry.
    stable_id: u64,
    key: u128,
    spool: Spool,
    /// Makes the backpressure handler wait up to `wait` instead of `block_timeout`.
    patient: Arc<std::sync::atomic::AtomicBool>,
    /// The receipts' highest `samples_through`: where the daemon's journal has this stream, the
    /// samples this publisher forgot before that point (a full spool) included.
    confirmed_samples: u64,
    /// Forgotten: the stream ranges (`samples_before` to its end) of the batches the spool forgot that
    /// no receipt has passed yet, adjacent ranges merged; one entry per overflow, as a rule.
    forgotten: std::collections::VecDeque<(u64, u64)>,
    /// Samples forgotten before `confirmed_samples`: receipts pass them, the journal never got them.
    forgotten_passed: u64,
    /// The receipts' highest `next_seq`: every batch before it is confirmed.
    confirmed_seq: u64,
    /// The last resend followed: from which batch, and when.
    last_resend: Option<(u64, Instant)>,
}

impl Link<'_> {
    /// Send one batch as it is numbered; true when every subscriber got it.
    fn transmit(&self, header: &BatchHeader, samples: &[StrutSample]) -> Result<bool, LiveError> {
        let subscribers = wait_for_subscriber(self.node, self.service, self.wait, self.name)?;
        let mut sample = self
            .publisher
            .loan_slice_uninit(samples.len())
            .map_err(ipc("loan"))?;
        let mut h = *header;
        h.sent_unix_ns = super::unix_ns();
        h.publisher_id = self.stable_id;
        h.oldest_kept_seq = self.spool.oldest_seq().map_or(h.seq, |o| o.min(h.seq));
        *sample.user_header_mut() = h;
        let delivered = sample
            .write_from_slice(samples)
            .send()
            .map_err(ipc("send"))?;
        let _ = self.notifier.notify();
        if delivered < subscribers {
            // A subscriber stayed full past the timeout: it may be dead. Clean up so that the next batch
            // waits for a live one instead of timing out again.
            super::clean_dead_nodes(self.node);
            return Ok(false);
        }
        Ok(true)
    }

    /// Read the receipts that arrived: forget what they confirm, follow a resend request.
    fn poll(&mut self, report: &mut PublishReport) -> Result<(), LiveError> {
        let mut resend_from = None;
        while let Some(r) = self.receipts.receive().map_err(ipc("receive receipt"))? {
            let r = *r.payload();
            if r.publisher() != self.key {
                continue;
            }
            self.confirmed_samples = self.confirmed_samples.max(r.samples_through);
            self.confirmed_seq = self.confirmed_seq.max(r.next_seq);
            self.spool.confirm(r.next_seq);
            if r.resend != 0 {
                resend_from = Some(r.next_seq);
            }
        }
        report.samples_confirmed = self.samples_in_journal();
        match resend_from {
            Some(from) => self.resend(from, report),
            None => Ok(()),
        }
    }

    /// The samples of this stream the daemon confirmed holding: the receipts' `samples_through`, less
    /// what this publisher forgot before it (a gap the daemon counted lost, never journaled).
    fn samples_in_journal(&mut self) -> u64 {
        while let Some(&(start, end)) = self.forgotten.front() {
            if end > self.confirmed_samples {
                break;
            }
            self.forgotten_passed += end - start;
            self.forgotten.pop_front();
        }
        self.confirmed_samples - self.forgotten_passed.min(self.confirmed_samples)
    }

    /// Note a batch the spool forgot, for [`Link::samples_in_journal`].
    fn forget(&mut self, k: &Kept, report: &mut PublishReport) {
        report.spool_dropped_batches += 1;
        report.spool_dropped_samples += k.samples.len() as u64;
        let (start, end) = (
            k.header.samples_before,
            k.header.samples_before + k.samples.len() as u64,
        );
        if start == end {
            return;
        }
        match self.forgotten.back_mut() {
            Some(last) if last.1 == start => last.1 = end,
            _ => self.forgotten.push_back((start, end)),
        }
    }

    /// Send again, in order, every kept batch from `from` on. The batches already on their way when
    /// the daemon asked will ask again; one resend per place a second is enough.
    fn resend(&mut self, from: u64, report: &mut PublishReport) -> Result<(), LiveError> {
        if self
            .last_resend
            .is_some_and(|(seq, at)| seq == from && at.elapsed() < Duration::from_secs(1))
        {
            return Ok(());
        }
        self.last_resend = Some((from, Instant::now()));
        report.resends += 1;
        tracing::info!(
            from_batch = from,
            kept_from = ?self.spool.oldest_seq(),
            "the daemon asked for a resend (it restarted, or a batch was dropped)"
        );
        // The daemon asked for these, so it is there and draining: wait for room rather than drop
        // (a drop would only cost another ask). Stop at a batch that still did not get through; the
        // daemon asks again from there.
        self.patient
            .store(true, std::sync::atomic::Ordering::Relaxed);
        let mut result = Ok(());
        for k in self.spool.from(from) {
            report.batches_resent += 1;
            report.samples_resent += k.samples.len() as u64;
            match self.transmit(&k.header, &k.samples) {
                Ok(true) => {}
                Ok(false) => break,
                Err(e) => {
                    result = Err(e);
                    break;
                }
            }
        }
        self.patient
            .store(false, std::sync::atomic::Ordering::Relaxed);
        result
    }

    /// Make room in the spool for `n` samples: wait for receipts up to `live.publish_block_timeout_s`,
    /// then forget the oldest batches (a loss the daemon will count as a gap), counted and logged.
    fn make_room(&mut self, n: usize, report: &mut PublishReport) -> Result<(), LiveError> {
        let start = Instant::now();
        while self.spool.full_for(n) {
            self.poll(report)?;
            if !self.spool.full_for(n) {
                break;
            }
            if start.elapsed() >= self.block_timeout {
                let k = self.spool.pop_oldest().expect("a full spool holds a batch");
                if report.spool_dropped_batches.is_multiple_of(1000) {
                    tracing::warn!(
                        seq = k.header.seq,
                        samples = k.samples.len(),
                        dropped_so_far = report.spool_dropped_batches,
                        "spool full (live.publisher_spool_samples) and no receipt: forgetting the oldest unconfirmed batch"
                    );
                }
                self.forget(&k, report);
                continue;
            }
            if self.node.wait(Duration::from_millis(1)).is_err() {
                return Err(LiveError::State("interrupted".into()));
            }
        }
        Ok(())
    }

    /// With a stable id: an empty batch 0 that the daemon answers with a receipt saying how far its
    /// journal holds this publisher's stream (nothing, for a publisher it does not know). Sent again
    /// every half second until the receipt comes or the wait runs out.
    fn hello(&mut self) -> Result<Progress, LiveError> {
        let deadline = Instant::now() + self.wait;
        loop {
            self.transmit(&BatchHeader::default(), &[])?;
            let again = Instant::now() + Duration::from_millis(500);
            while Instant::now() < again {
                while let Some(r) = self.receipts.receive().map_err(ipc("receive receipt"))? {
                    if r.payload().publisher() == self.key {
                        return Ok(*r.payload());
                    }
                }
                if self.node.wait(Duration::from_millis(5)).is_err() {
                    return Err(LiveError::State("interrupted".into()));
                }
            }
            if Instant::now() > deadline {
                return Err(LiveError::State(format!(
                    "no receipt from the daemon on {} for publisher {:032x} after {:.0} s",
                    self.name,
                    self.key,
                    self.wait.as_secs_f64()
                )));
            }
        }
    }
}

pub fn publish(
    config: &Config,
    logs: &[PathBuf],
    opts: &PublishOptions,
) -> Result<PublishReport, LiveError> {
    if logs.is_empty() {
        return Err(LiveError::State("no log files given".into()));
    }
    if opts.batch == 0 || opts.batch > config.live.max_batch_samples {
        return Err(LiveError::State(format!(
            "--batch {} must be 1 to live.max_batch_samples = {}",
            opts.batch, config.live.max_batch_samples
        )));
    }
    if opts.resume && opts.publisher_id.is_none() {
        return Err(LiveError::State(
            "--resume needs --publisher-id: the daemon knows how far a publisher got only by a stable id"
                .into(),
        ));
    }
    let fleet = Arc::new(Fleet::from_config(config));
    let schema = Arc::new(RowSchema::new(config, fleet));
    let mut merge = LogMerge::open(logs, schema)?;

    let names = ServiceNames::new(config, opts.prefix.as_deref());
    let node = super::node(config, "haulmon-publish")?;
    let service = super::samples_service(&node, config, &names)?;
    let block_timeout = Duration::from_secs_f64(config.live.publish_block_timeout_s);
    // Set for the end-of-stream batch and resends, which wait as long as --wait-s allows.
    let patient = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let patient_in_handler = patient.clone();
    let patient_timeout = opts.wait_for_subscriber;
    let publisher = service
        .publisher_builder()
        .initial_max_slice_len(opts.batch)
        .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
        .set_backpressure_handler(move |info: &BackpressureInfo| {
            // Wait for a slow subscriber, but not forever: a hung or dead one must not stop the others.
            let limit = if patient_in_handler.load(std::sync::atomic::Ordering::Relaxed) {
                patient_timeout
            } else {
                block_timeout
            };
            if info.elapsed_time > limit {
                BackpressureAction::DiscardData
            } else {
                if info.retries > 100 {
                    std::thread::sleep(Duration::from_micros(200));
                }
                BackpressureAction::Retry
            }
        })
        .create()
        .map_err(ipc("create publisher"))?;
    let stable_id = opts
        .publisher_id
        .as_deref()
        .map_or(0, super::stable_publisher_id);
    let key = super::publisher_key(
        publisher.id().value(),
        &BatchHeader {
            publisher_id: stable_id,
            ..Default::default()
        },
    );
    let mut link = Link {
        node: &node,
        service: &service,
        name: &names.samples,
        notifier: super::event_service(&node, &names.samples_wake)?
            .notifier_builder()
            .create()
            .map_err(ipc("create notifier"))?,
        receipts: super::progress_service(&node, &names)?
            .subscriber_builder()
            .create()
            .map_err(ipc("create progress subscriber"))?,
        publisher,
        wait: opts.wait_for_subscriber,
        block_timeout,
        stable_id,
        key,
        spool: Spool::new(config.live.publisher_spool_samples),
        patient: patient.clone(),
        confirmed_samples: 0,
        forgotten: std::collections::VecDeque::new(),
        forgotten_passed: 0,
        confirmed_seq: 0,
        last_resend: None,
    };
    let mut report = PublishReport {
        service: names.samples.clone(),
        publisher: format!("{key:032x}"),
        ..Default::default()
    };
    let started = Instant::now();
    let mut header = BatchHeader::default();
    if stable_id != 0 {
        // Continue the sequence where the daemon's journal has it, so that nothing new passes for a
        // resend of what it holds.
        let known = link.hello()?;
        header.seq = known.next_seq.max(1);
        header.samples_before = known.samples_through;
        link.confirmed_samples = known.samples_through;
        tracing::info!(
            publisher = %report.publisher,
            next_batch = header.seq,
            samples_confirmed = known.samples_through,
            "the daemon's journal holds this publisher's stream this far"
        );
        if opts.resume {
            while report.samples_skipped_as_confirmed < known.samples_through {
                match merge.next_item()? {
                    Some(Item::Accepted(_)) => report.samples_skipped_as_confirmed += 1,
                    Some(Item::Rejected(_)) => {}
                    None => break,
                }
            }
        }
    }
    let mut pacer = Pacer {
        rate: opts.rate,
        start: started,
        first_ms: None,
        sent: 0,
    };
    let mut batch: Vec<StrutSample> = Vec::with_capacity(opts.batch);
    let mut first_rejects: Vec<String> = Vec::new();
    let mut batch_first_due: Option<Instant> = None;
    // Samples through the last batch that reached the subscriber's buffer: what the receipt must cover.
    // A cell: the send closure sets it, the ending reads it.
    let delivered_through = std::cell::Cell::new(0u64);

    let send = |link: &mut Link,
                batch: &mut Vec<StrutSample>,
                header: &mut BatchHeader,
                report: &mut PublishReport|
     -> Result<(), LiveError> {
        if batch.is_empty() {
            return Ok(());
        }
        if link.spool.enabled() {
            link.make_room(batch.len(), report)?;
            link.spool.push(*header, batch);
        }
        if link.transmit(header, batch)? {
            delivered_through.set(header.samples_before + batch.len() as u64);
        } else {
            report.batches_dropped_for_a_subscriber += 1;
            report.samples_dropped_for_a_subscriber += batch.len() as u64;
        }
        report.batches_sent += 1;
        report.samples_sent += batch.len() as u64;
        header.seq += 1;
        header.samples_before += batch.len() as u64;
        batch.clear();
        link.poll(report)
    };

    loop {
        match merge.next_item()? {
            Some(Item::Accepted(s)) => {
                report.rows_read += 1;
                if let Some(due) = pacer.due(s.time_ms) {
                    let now = Instant::now();
                    if due > now {
                        // Send what is ready, unless the next sample is due so soon after the batch's first
                        // that waiting for it costs less than another batch (at most COALESCE of latency).
                        if batch_first_due.is_some_and(|f| due.duration_since(f) >= COALESCE) {
                            send(&mut link, &mut batch, &mut header, &mut report)?;
                            batch_first_due = None;
                        }
                        if !sleep_until(&node, due) {
                            break;
                        }
                        // Receipts (and resend requests) while the stream is quiet, too.
                        link.poll(&mut report)?;
                    }
                    batch_first_due.get_or_insert(due);
                }
                batch.push(s);
                if batch.len() == opts.batch {
                    send(&mut link, &mut batch, &mut header, &mut report)?;
                    batch_first_due = None;
                }
            }
            Some(Item::Rejected(r)) => {
                report.rows_read += 1;
                report.rows_rejected += 1;
                if first_rejects.len() < 5 {
                    first_rejects.push(format!("{}:{}: {}", r.file, r.line, r.reason));
                }
            }
            None => break,
        }
    }
    send(&mut link, &mut batch, &mut header, &mut report)?;
    for r in &first_rejects {
        tracing::warn!("not sent, rejected by ingest: {r}");
    }
    // The end of the logs: an empty batch flagged END_OF_STREAM, after which the daemon closes the open
    // events of this stream's trucks, as a replay does at the end of its input. Kept like any batch, and
    // sent again every half second until the daemon confirms it: a repeat it already has only brings
    // the receipt back, and one it cannot take yet (batches before it missing) brings a resend request.
    // Exiting earlier would take the batches the daemon has not taken yet with it.
    let end = BatchHeader {
        flags: super::END_OF_STREAM,
        ..header
    };
    if link.spool.enabled() {
        link.spool.push(end, &[]);
    }
    patient.store(true, std::sync::atomic::Ordering::Relaxed);
    link.transmit(&end, &[])?;
    patient.store(false, std::sync::atomic::Ordering::Relaxed);
    let deadline = Instant::now() + opts.wait_for_subscriber;
    let mut last_try = Instant::now();
    while link.confirmed_seq <= end.seq && Instant::now() <= deadline {
        link.poll(&mut report)?;
        if link.confirmed_seq > end.seq {
            break;
        }
        if last_try.elapsed() >= Duration::from_millis(500) {
            link.transmit(&end, &[])?;
            last_try = Instant::now();
        }
        if node.wait(Duration::from_millis(5)).is_err() {
            break;
        }
    }
    // Without a spool, samples dropped for a full buffer are lost (and counted by the daemon); with
    // one, every sample sent must be confirmed.
    if link.spool.enabled() {
        delivered_through.set(header.samples_before);
    }
    report.samples_confirmed = link.samples_in_journal();
    report.spool_peak_samples = link.spool.peak as u64;
    if link.confirmed_samples < delivered_through.get() {
        tracing::warn!(
            sent = report.samples_sent,
            confirmed = report.samples_confirmed,
            "the daemon did not confirm every sample before the wait ran out"
        );
    }
    report.elapsed_s = started.elapsed().as_secs_f64();
    Ok(report)
}

/// Longest a paced sample waits for company in its batch.
const COALESCE: Duration = Duration::from_millis(1);

/// Sleep until `due`; false when SIGINT or SIGTERM asks the publisher to stop. Short waits use the
/// thread sleep (fine-grained); long ones the node's wait, which returns on a termination signal.
fn sleep_until(node: &Node<ipc::Service>, due: Instant) -> bool {
    loop {
        let now = Instant::now();
        if now >= due {
            return true;
        }
        let left = due - now;
        if left < Duration::from_millis(50) {
            std::thread::sleep(left);
            return true;
        }
        if node.wait(left - Duration::from_millis(20)).is_err() {
            return false;
        }
    }
}

/// Block until the service has a subscriber (cleaning up dead ones on the way), or time out; returns
/// how many there are.
fn wait_for_subscriber(
    node: &Node<ipc::Service>,
    service: &super::IpcSamplesService,
    limit: Duration,
    name: &str,
) -> Result<usize, LiveError> {
    let now = service.dynamic_config().number_of_subscribers();
    if now > 0 {
        return Ok(now);
    }
    tracing::info!(
        service = name,
        "waiting for a subscriber (is `haulmon run` up?)"
    );
    let start = Instant::now();
    let mut last_clean = Instant::now() - Duration::from_secs(1);
    loop {
        let now = service.dynamic_config().number_of_subscribers();
        if now > 0 {
            tracing::info!(service = name, "subscriber present, sending");
            return Ok(now);
        }
        if last_clean.elapsed() >= Duration::from_millis(500) {
            super::clean_dead_nodes(node);
            last_clean = Instant::now();
        }
        if start.elapsed() > limit {
            return Err(LiveError::State(format!(
                "no subscriber on {name} after {:.0} s",
                limit.as_secs_f64()
            )));
        }
        if node.wait(Duration::from_millis(20)).is_err() {
            return Err(LiveError::State("interrupted".into()));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rates_parse() {
        assert_eq!("realtime".parse::<Rate>(), Ok(Rate::Realtime));
        assert_eq!("max".parse::<Rate>(), Ok(Rate::Max));
        assert_eq!("60x".parse::<Rate>(), Ok(Rate::Speedup(60.0)));
        assert_eq!("10000/s".parse::<Rate>(), Ok(Rate::PerSecond(10000.0)));
        assert!("0x".parse::<Rate>().is_err());
        assert!("fast".parse::<Rate>().is_err());
    }

    #[test]
    fn the_spool_keeps_what_is_unconfirmed_in_order_and_within_its_limit() {
        let h = |seq| BatchHeader {
            seq,
            samples_before: seq * 2,
            ..Default::default()
        };
        let two = [StrutSample::default(); 2];
        let mut spool = Spool::new(5);
        assert!(spool.enabled() && !Spool::new(0).enabled());
        assert!(!spool.full_for(100), "an empty spool takes any one batch");
        for seq in 0..2 {
            spool.push(h(seq), &two);
        }
        assert!(spool.full_for(2) && !spool.full_for(1));
        assert_eq!(spool.oldest_seq(), Some(0));
        spool.confirm(1);
        assert_eq!((spool.oldest_seq(), spool.samples), (Some(1), 2));
        spool.push(h(2), &two);
        spool.push(h(3), &[]);
        let from: Vec<u64> = spool.from(2).map(|k| k.header.seq).collect();
        assert_eq!(from, [2, 3]);
        assert_eq!(spool.pop_oldest().map(|k| k.header.seq), Some(1));
        spool.confirm(9);
        assert_eq!(
            (spool.oldest_seq(), spool.samples, spool.peak),
            (None, 0, 4)
        );
    }

    #[test]
    fn pacing_follows_sample_time_or_count() {
        let start = Instant::now();
        let mut p = Pacer {
            rate: Rate::Speedup(10.0),
            start,
            first_ms: None,
            sent: 0,
        };
        assert_eq!(p.due(5_000), Some(start));
        assert_eq!(p.due(15_000), Some(start + Duration::from_secs(1)));
        let mut p = Pacer {
            rate: Rate::PerSecond(4.0),
            start,
            first_ms: None,
            sent: 0,
        };
        p.due(0);
        p.due(0);
        assert_eq!(p.due(0), Some(start + Duration::from_millis(500)));
    }
}
