//! The daemon's counters and latency histograms (docs/LIVE.md lists them), kept in prometheus-client's
//! types and served in the OpenMetrics text format, which Prometheus scrapes.
//!
//! The metrics are atomics the ingest thread bumps; the HTTP task only encodes them, so serving metrics
//! never slows ingest down.

use std::sync::Arc;

use prometheus_client::encoding::text::encode;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::{exponential_buckets, Histogram};
use prometheus_client::registry::Registry;

/// A latency histogram in seconds, with buckets 1 µs × 1.25^k (k = 0..81, up to about 57 s): fine enough
/// to read p50 and p99 off within 25 %.
#[derive(Clone)]
pub struct Latency(Histogram);

impl Default for Latency {
    fn default() -> Self {
        Latency(Histogram::new(exponential_buckets(1e-6, 1.25, 81)))
    }
}

impl Latency {
    pub fn observe_ns(&self, ns: u64) {
        self.0.observe(ns as f64 / 1e9);
    }
}

/// The `file` label of `write_errors_total`.
type FileLabel = [(&'static str, &'static str); 1];

/// The `publisher` label: the iceoryx2 publisher id in hex.
type PublisherLabel = [(&'static str, String); 1];

fn publisher(id: u128) -> PublisherLabel {
    [("publisher", format!("{id:032x}"))]
}

#[derive(Default)]
pub struct LiveMetrics {
    pub received_samples: Counter,
    pub accepted_samples: Counter,
    pub rejected_samples: Counter,
    pub dropped_samples: Counter,
    pub dropped_batches: Counter,
    pub received_batches: Counter,
    /// Batches refused whole (their header: see `daemon::judge`).
    pub rejected_batches: Counter,
    /// Batches the journal already held, sent again after a restart: skipped.
    pub duplicate_batches: Counter,
    /// Batches of a publisher's previous run that arrived after its restarted run said hello: dropped
    /// (the new run sends what they held).
    pub stale_batches: Counter,
    /// Batches skipped because batches before them were missing and their publisher keeps those.
    pub awaiting_resend_batches: Counter,
    /// Times a publisher was asked to resend from its first missing batch.
    pub resend_requests: Counter,
    /// Journal appends and syncs that failed (a full disk): each batch refused, to be resent. The
    /// `file="journal"` series of `write_errors`, kept under this name for one release.
    pub journal_write_errors: Counter,
    /// Failed writes per output file (`file`: journal, alerts, rejected, recording, reports, snapshot,
    /// rotation, ingest_gaps, run_json): what could not be written waits or is retried
    /// (docs/LIVE.md, "A full disk").
    pub write_errors: Family<FileLabel, Counter>,
    pub alerts_written: Counter,
    /// Alerts derived again from the journal after a restart and found already written.
    pub alerts_deduplicated: Counter,
    /// Alerts a crash had kept from being written, written after the restart from the journal.
    pub alerts_recovered: Counter,
    pub dead_nodes_cleaned: Counter,
    pub journal_samples: Counter,
    pub journal_replayed_samples: Counter,
    /// Damage found in the journal at start (journal_faults.jsonl).
    pub journal_faults: Counter,
    /// Samples whose analysis came back from a snapshot at start instead of a journal replay.
    pub snapshot_restored_samples: Counter,
    pub snapshots_written: Counter,
    /// Snapshots or journal rotations that failed (a full disk): retried at the next one due.
    pub snapshot_errors: Counter,
    /// Rotations or deletions of old parts of alerts.jsonl, rejected.csv or ingest_gaps.jsonl that
    /// failed: the file goes on growing, and the next housekeeping tries again.
    pub log_rotation_errors: Counter,
    /// Publishers whose state was dropped to make room for a new one (`live.max_known_publishers`).
    pub publishers_forgotten: Counter,
    /// Road matching as of the last report (summary.json `road`): moving samples on a segment, off
    /// every road, without a position; stationary samples.
    pub road_matched_samples: Counter,
    pub road_unmatched_samples: Counter,
    pub road_no_position_samples: Counter,
    pub road_stationary_samples: Counter,
    /// `segments.site = "learn"`: networks learned and taken, learns that gave none (too little traffic,
    /// or refused), road changes they brought, and roads in force (not retired).
    pub road_learns: Counter,
    pub road_learn_failures: Counter,
    pub road_changes: Counter,
    pub road_network_roads: Gauge,
    pub started_unix_s: Gauge,
    /// Publisher send → batch received by the daemon.
    pub transport: Latency,
    /// Batch received → validated, journaled and analysed, alerts written and handed to the feed.
    pub processing: Latency,
    /// Publisher send of the batch that completed an event → the alert published.
    pub publish_to_alert: Latency,
    /// Samples received per publisher.
    pub publisher_samples: Family<PublisherLabel, Counter>,
    /// Samples lost per publisher (sequence gaps: a full buffer the publisher gave up on, or batches sent
    /// while the daemon was down).
    pub publisher_dropped: Family<PublisherLabel, Counter>,
}

/// Raise a counter to `total` (a count kept elsewhere, such as the journal's); it never goes down.
pub fn raise_to(c: &Counter, total: u64) {
    let now = c.get();
    if total > now {
        c.inc_by(total - now);
    }
}

impl LiveMetrics {
    pub fn publisher_samples(&self, id: u128, n: u64) {
        self.publisher_samples
            .get_or_create(&publisher(id))
            .inc_by(n);
    }

    /// A write of `file` failed; the journal's also counts under its old name.
    pub fn write_error(&self, file: &'static str) {
        self.write_errors.get_or_create(&[("file", file)]).inc();
        if file == "journal" {
            self.journal_write_errors.inc();
        }
    }

    pub fn publisher_dropped(&self, id: u128, n: u64) {
        self.publisher_dropped
            .get_or_create(&publisher(id))
            .inc_by(n);
    }

    /// Every metric under the `haulmon_` prefix. The registry holds clones, which share the atomics.
    fn registry(&self) -> Registry {
        let mut r = Registry::with_prefix("haulmon");
        let counters: [(&str, &str, &Counter); 31] = [
            (
                "received_samples",
                "Samples received over iceoryx2.",
                &self.received_samples,
            ),
            (
                "received_batches",
                "Batches received over iceoryx2.",
                &self.received_batches,
            ),
            (
                "accepted_samples",
                "Samples accepted and journaled.",
                &self.accepted_samples,
            ),
            (
                "rejected_batches",
                "Batches refused whole: a sequence number that repeats, goes back or jumps \
                 impossibly, or more samples than live.max_batch_samples.",
                &self.rejected_batches,
            ),
            (
                "duplicate_batches",
                "Batches the journal already held, sent again by their publisher after a restart \
                 (of the daemon or the publisher): skipped, and their receipt repeated.",
                &self.duplicate_batches,
            ),
            (
                "awaiting_resend_batches",
                "Batches skipped because batches before them were missing and their publisher still \
                 keeps those; they come again after the resend.",
                &self.awaiting_resend_batches,
            ),
            (
                "resend_requests",
                "Receipts that asked a publisher to resend from its first missing batch.",
                &self.resend_requests,
            ),
            (
                "journal_write_errors",
                "Journal appends and syncs that failed (a full disk): the batch was not taken and \
                 gets no receipt; its publisher resends it. Deprecated: write_errors{file=\"journal\"}.",
                &self.journal_write_errors,
            ),
            (
                "rejected_samples",
                "Samples rejected (see rejected.csv).",
                &self.rejected_samples,
            ),
            (
                "dropped_samples",
                "Samples that publishers sent but never arrived.",
                &self.dropped_samples,
            ),
            (
                "dropped_batches",
                "Batches that publishers sent but never arrived.",
                &self.dropped_batches,
            ),
            (
                "alerts",
                "Alerts written to alerts.jsonl and published.",
                &self.alerts_written,
            ),
            (
                "alerts_deduplicated",
                "Alerts derived again after a restart and already written.",
                &self.alerts_deduplicated,
            ),
            (
                "alerts_recovered",
                "Alerts a crash kept from being written, written after restart.",
                &self.alerts_recovered,
            ),
            (
                "dead_nodes_cleaned",
                "Crashed iceoryx2 nodes whose resources were removed.",
                &self.dead_nodes_cleaned,
            ),
            (
                "journal_samples",
                "Samples journaled since the daemon's folder began (snapshotted ones included).",
                &self.journal_samples,
            ),
            (
                "journal_faults",
                "Damaged journal blocks skipped, or unreadable journals moved aside, at start.",
                &self.journal_faults,
            ),
            (
                "stale_batches",
                "Batches of a restarted publisher's previous run, dropped.",
                &self.stale_batches,
            ),
            (
                "snapshot_restored_samples",
                "Samples whose analysis was restored from a snapshot at start, not replayed.",
                &self.snapshot_restored_samples,
            ),
            (
                "snapshots_written",
                "Snapshots of the analysis state written.",
                &self.snapshots_written,
            ),
            (
                "snapshot_errors",
                "Snapshots or journal rotations that failed (retried when the next is due).",
                &self.snapshot_errors,
            ),
            (
                "log_rotation_errors",
                "Rotations or deletions of old log parts that failed (tried again at the next look).",
                &self.log_rotation_errors,
            ),
            (
                "publishers_forgotten",
                "Publishers idle past live.publisher_forget_hours forgotten to make room for a new one.",
                &self.publishers_forgotten,
            ),
            (
                "road_matched_samples",
                "Moving samples placed on a road segment, as of the last report.",
                &self.road_matched_samples,
            ),
            (
                "road_unmatched_samples",
                "Moving samples with a position that matched no road segment, as of the last report.",
                &self.road_unmatched_samples,
            ),
            (
                "road_no_position_samples",
                "Moving samples without a position or a route, as of the last report.",
                &self.road_no_position_samples,
            ),
            (
                "road_stationary_samples",
                "Samples slower than 5 km/h (not matched to a road), as of the last report.",
                &self.road_stationary_samples,
            ),
            (
                "journal_replayed_samples",
                "Samples replayed from the journal at start.",
                &self.journal_replayed_samples,
            ),
            (
                "road_learns",
                "Road networks learned from the traces and taken (segments.site = \"learn\").",
                &self.road_learns,
            ),
            (
                "road_learn_failures",
                "Road learns that gave no network (too little traffic) or were refused.",
                &self.road_learn_failures,
            ),
            (
                "road_changes",
                "Roads added, moved, retired or reopened by the learns taken.",
                &self.road_changes,
            ),
        ];
        for (name, help, c) in counters {
            r.register(name, help, c.clone());
        }
        r.register(
            "start_time_seconds",
            "Daemon start, Unix time.",
            self.started_unix_s.clone(),
        );
        r.register(
            "road_network_roads",
            "Roads of the learned network in force, not retired.",
            self.road_network_roads.clone(),
        );
        r.register(
            "publisher_samples",
            "Samples received per publisher.",
            self.publisher_samples.clone(),
        );
        r.register(
            "write_errors",
            "Failed writes per output file (a full disk): nothing is lost, the write waits or is \
             retried.",
            self.write_errors.clone(),
        );
        r.register(
            "publisher_dropped_samples",
            "Samples lost per publisher (buffer overflow or daemon down).",
            self.publisher_dropped.clone(),
        );
        for (name, help, h) in [
            (
                "transport_latency_seconds",
                "Publisher send to daemon receive, per batch.",
                &self.transport,
            ),
            (
                "processing_latency_seconds",
                "Receive to analysed and written, per batch.",
                &self.processing,
            ),
            (
                "publish_to_alert_latency_seconds",
                "Publisher send of the completing batch to alert published.",
                &self.publish_to_alert,
            ),
        ] {
            r.register(name, help, h.0.clone());
        }
        r
    }

    /// The OpenMetrics text of every metric.
    pub fn render(&self) -> String {
        let mut out = String::with_capacity(16 << 10);
        encode(&mut out, &self.registry()).expect("writing to a String cannot fail");
        out
    }
}

/// Serve `/metrics` on `addr` on the feed's runtime, with the feed's server and limits. Returns the
/// running server (its address: port 0 picks one).
pub fn serve(
    rt: &tokio::runtime::Handle,
    addr: &str,
    limits: haulmon_feed::Limits,
    metrics: Arc<LiveMetrics>,
) -> Result<haulmon_feed::Running, super::LiveError> {
    use axum::http::header;
    use axum::response::IntoResponse;
    let bind: std::net::SocketAddr = addr.parse().map_err(|_| {
        super::LiveError::Io(format!("live.metrics_addr `{addr}` is not an address"))
    })?;
    let router = axum::Router::new()
        .route(
            "/metrics",
            axum::routing::get(move || {
                let metrics = metrics.clone();
                async move {
                    (
                        [(
                            header::CONTENT_TYPE,
                            "application/openmetrics-text; version=1.0.0; charset=utf-8",
                        )],
                        metrics.render(),
                    )
                        .into_response()
                }
            }),
        )
        .fallback(|| async { (axum::http::StatusCode::NOT_FOUND, "see /metrics\n") });
    haulmon_feed::start_router(rt, router, bind, limits, tokio::sync::watch::channel(false))
        .map_err(|e| super::LiveError::Io(format!("live.metrics_addr: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The upper bound (s) of the bucket holding quantile `q` of histogram `name` in OpenMetrics text.
    fn quantile_s(text: &str, name: &str, q: f64) -> f64 {
        let buckets: Vec<(f64, u64)> = text
            .lines()
            .filter_map(|l| l.strip_prefix(&format!("{name}_bucket{{le=\"")))
            .map(|rest| {
                let (le, count) = rest.split_once("\"} ").unwrap();
                let le = if le == "+Inf" {
                    f64::INFINITY
                } else {
                    le.parse().unwrap()
                };
                (le, count.trim().parse().unwrap())
            })
            .collect();
        let total = buckets.last().unwrap().1;
        let want = (q * total as f64).ceil().max(1.0) as u64;
        buckets.iter().find(|(_, c)| *c >= want).unwrap().0
    }

    #[test]
    fn quantiles_come_from_the_right_bucket() {
        let m = LiveMetrics::default();
        for _ in 0..98 {
            m.processing.observe_ns(50_000); // 50 µs
        }
        m.processing.observe_ns(10_000_000); // 10 ms
        m.processing.observe_ns(10_000_000);
        let text = m.render();
        let name = "haulmon_processing_latency_seconds";
        let p50 = quantile_s(&text, name, 0.5);
        assert!((50e-6..50e-6 * 1.25).contains(&p50), "{p50}");
        let p99 = quantile_s(&text, name, 0.99);
        assert!((10e-3..10e-3 * 1.25).contains(&p99), "{p99}");
        assert!(text.contains(&format!("{name}_count 100")), "{text}");
        assert!(text.contains(&format!("{name}_bucket{{le=\"+Inf\"}} 100")));
    }

    /// The status of `GET /metrics` sent to `addr` with `Host: host`, over a real socket.
    fn metrics_status(addr: std::net::SocketAddr, host: &str) -> u16 {
        use std::io::{Read, Write};
        let mut s = std::net::TcpStream::connect(addr).unwrap();
        s.set_read_timeout(Some(std::time::Duration::from_secs(10)))
            .unwrap();
        write!(
            s,
            "GET /metrics HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n"
        )
        .unwrap();
        let mut answer = String::new();
        let _ = s.read_to_string(&mut answer);
        answer
            .split_whitespace()
            .nth(1)
            .and_then(|c| c.parse().ok())
            .unwrap_or(0)
    }

    /// `/metrics` answers the names the feed answers (an IP address, localhost, `feed.hosts`) and refuses
    /// any other Host with 403, as the feed does: a page on a rebinding name cannot read the counters.
    /// At 0bddbb9 it answered every Host.
    #[test]
    fn metrics_refuse_a_rebinding_host() {
        let rt = haulmon_feed::runtime().unwrap();
        let config = haulmon_core::config::Feed {
            hosts: vec!["dispatch.mine.example".into()],
            ..haulmon_core::config::Config::default().feed
        };
        let limits = haulmon_feed::Limits::from_config(&config);
        let m = Arc::new(LiveMetrics::default());
        let running = serve(rt.handle(), "127.0.0.1:0", limits, m).unwrap();
        let addr = running.addr;
        for host in [
            addr.to_string(),
            format!("localhost:{}", addr.port()),
            "dispatch.mine.example".into(),
        ] {
            assert_eq!(metrics_status(addr, &host), 200, "{host}");
        }
        for host in [
            "evil.example",
            "evil.example:9187",
            "dispatch.mine.example.evil",
        ] {
            assert_eq!(metrics_status(addr, host), 403, "{host}");
        }
        rt.block_on(running.stop());
    }

    #[test]
    fn counters_and_publishers_keep_their_names() {
        let m = LiveMetrics::default();
        m.accepted_samples.inc_by(7);
        raise_to(&m.journal_samples, 9);
        raise_to(&m.journal_samples, 4);
        m.publisher_samples(0xab, 3);
        let text = m.render();
        for line in [
            "haulmon_accepted_samples_total 7",
            "haulmon_journal_samples_total 9",
            "haulmon_publisher_samples_total{publisher=\"000000000000000000000000000000ab\"} 3",
            "# EOF",
        ] {
            assert!(text.lines().any(|l| l == line), "{line} not in\n{text}");
        }
    }
}
