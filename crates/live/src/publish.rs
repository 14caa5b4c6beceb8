//! `haulmon publish`: a log (or several) as a live stream of [`StrutSample`] batches over iceoryx2.
//!
//! It reads with the replay's own ingest (same validation, same per-truck time merge), so what it sends is
//! what a replay would analyse. Rows the ingest rejects are counted and reported, not sent. It waits for a
//! subscriber before sending and pauses while there is none, because a log replayed into the void is lost.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::*;

use super::{ipc, BatchHeader, LiveError, ServiceNames};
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
}

#[derive(Debug, Default, Clone, serde::Serialize)]
pub struct PublishReport {
    pub service: String,
    pub rows_read: u64,
    pub samples_sent: u64,
    pub batches_sent: u64,
    pub rows_rejected: u64,
    /// Batches (and their samples) that did not reach every subscriber: a full buffer past
    /// `live.publish_block_timeout_s`, or a subscriber that went away.
    pub batches_dropped_for_a_subscriber: u64,
    pub samples_dropped_for_a_subscriber: u64,
    /// Samples the daemon confirmed it received (its receipt on the progress service).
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
    let fleet = Arc::new(Fleet::from_config(config));
    let schema = Arc::new(RowSchema::new(config, fleet));
    let mut merge = LogMerge::open(logs, schema)?;

    let names = ServiceNames::new(config, opts.prefix.as_deref());
    let node = super::node(config, "haulmon-publish")?;
    let service = super::samples_service(&node, config, &names)?;
    let block_timeout = Duration::from_secs_f64(config.live.publish_block_timeout_s);
    // Set for the closing marker, which waits as long as --wait-s allows.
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
    let notifier = super::event_service(&node, &names.samples_wake)?
        .notifier_builder()
        .create()
        .map_err(ipc("create notifier"))?;

    let receipts = super::progress_service(&node, &names)?
        .subscriber_builder()
        .create()
        .map_err(ipc("create progress subscriber"))?;
    let my_id = publisher.id().value();
    let mut report = PublishReport {
        service: names.samples.clone(),
        ..Default::default()
    };
    let started = Instant::now();
    let mut pacer = Pacer {
        rate: opts.rate,
        start: started,
        first_ms: None,
        sent: 0,
    };
    let mut batch: Vec<StrutSample> = Vec::with_capacity(opts.batch);
    let mut header = BatchHeader::default();
    let mut first_rejects: Vec<String> = Vec::new();
    let mut batch_first_due: Option<Instant> = None;
    // Samples through the last batch that reached the subscriber's buffer: what the receipt must cover.
    let mut delivered_through = 0u64;
    let last_dropped = std::cell::Cell::new(false);

    let mut send = |batch: &mut Vec<StrutSample>,
                    header: &mut BatchHeader,
                    report: &mut PublishReport,
                    closing_marker: bool|
     -> Result<(), LiveError> {
        if batch.is_empty() && !closing_marker {
            return Ok(());
        }
        let subscribers =
            wait_for_subscriber(&node, &service, opts.wait_for_subscriber, &names.samples)?;
        let mut sample = publisher
            .loan_slice_uninit(batch.len())
            .map_err(ipc("loan"))?;
        header.sent_unix_ns = super::unix_ns();
        *sample.user_header_mut() = *header;
        let sample = sample.write_from_slice(batch);
        let delivered = sample.send().map_err(ipc("send"))?;
        let _ = notifier.notify();
        if delivered < subscribers {
            // A subscriber stayed full past the timeout: it may be dead. Clean up so that the next batch
            // waits for a live one instead of timing out again.
            super::clean_dead_nodes(&node);
            report.batches_dropped_for_a_subscriber += 1;
            report.samples_dropped_for_a_subscriber += batch.len() as u64;
            last_dropped.set(true);
        } else {
            delivered_through = header.samples_before + batch.len() as u64;
            last_dropped.set(false);
        }
        // The closing marker carries no samples; it is not one of the log's batches.
        report.batches_sent += u64::from(!closing_marker);
        report.samples_sent += batch.len() as u64;
        header.seq += 1;
        header.samples_before += batch.len() as u64;
        batch.clear();
        Ok(())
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
                            send(&mut batch, &mut header, &mut report, false)?;
                            batch_first_due = None;
                        }
                        if !sleep_until(&node, due) {
                            break;
                        }
                    }
                    batch_first_due.get_or_insert(due);
                }
                batch.push(s);
                if batch.len() == opts.batch {
                    send(&mut batch, &mut header, &mut report, false)?;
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
    send(&mut batch, &mut header, &mut report, false)?;
    if last_dropped.get() {
        // The daemon sees a drop only from the next batch's number; after the last batch there is none, so
        // send an empty one that waits for room, and the daemon counts the gap before it.
        patient.store(true, std::sync::atomic::Ordering::Relaxed);
        send(&mut batch, &mut header, &mut report, true)?;
    }
    for r in &first_rejects {
        tracing::warn!("not sent, rejected by ingest: {r}");
    }
    // Exiting drops the publisher and, with it, batches the daemon has not taken yet: wait for its receipt.
    let deadline = Instant::now() + opts.wait_for_subscriber;
    while report.samples_confirmed < delivered_through {
        while let Ok(Some(r)) = receipts.receive() {
            if r.publisher() == my_id {
                report.samples_confirmed = report.samples_confirmed.max(r.samples_through);
            }
        }
        if report.samples_confirmed >= delivered_through
            || Instant::now() > deadline
            || node.wait(Duration::from_millis(5)).is_err()
        {
            break;
        }
    }
    if report.samples_confirmed < delivered_through {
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
