//! The daemon's counters and latency histograms, served as Prometheus text (docs/LIVE.md lists them).
//!
//! Counters are atomics the ingest thread bumps; the HTTP thread only reads them, so serving metrics never
//! slows ingest down.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
use std::sync::{Arc, Mutex};

/// One per-publisher series of /metrics: name, help text and the value it reads.
type PublisherSeries = (&'static str, &'static str, fn(&PublisherStats) -> u64);

/// Latency histogram with buckets 1 µs × 1.25^k (k = 0..=80, up to about 57 s): fine enough to read p50
/// and p99 off within 25 %.
pub struct Histogram {
    counts: Vec<AtomicU64>,
    sum_ns: AtomicU64,
    total: AtomicU64,
}

const RATIO: f64 = 1.25;
const BUCKETS: usize = 81;

fn bound_ns(k: usize) -> f64 {
    1_000.0 * RATIO.powi(k as i32)
}

impl Default for Histogram {
    fn default() -> Self {
        Histogram {
            counts: (0..=BUCKETS).map(|_| AtomicU64::new(0)).collect(),
            sum_ns: AtomicU64::new(0),
            total: AtomicU64::new(0),
        }
    }
}

impl Histogram {
    pub fn observe_ns(&self, ns: u64) {
        let k = if ns <= 1_000 {
            0
        } else {
            (((ns as f64 / 1_000.0).ln() / RATIO.ln()).ceil() as usize).min(BUCKETS)
        };
        self.counts[k].fetch_add(1, Relaxed);
        self.sum_ns.fetch_add(ns, Relaxed);
        self.total.fetch_add(1, Relaxed);
    }

    pub fn count(&self) -> u64 {
        self.total.load(Relaxed)
    }

    /// The upper bound (s) of the bucket holding quantile `q`; None when empty.
    pub fn quantile_s(&self, q: f64) -> Option<f64> {
        let total = self.count();
        if total == 0 {
            return None;
        }
        let want = (q * total as f64).ceil().max(1.0) as u64;
        let mut seen = 0;
        for (k, c) in self.counts.iter().enumerate() {
            seen += c.load(Relaxed);
            if seen >= want {
                return Some(bound_ns(k) / 1e9);
            }
        }
        Some(f64::INFINITY)
    }

    fn render(&self, out: &mut String, name: &str, help: &str) {
        let _ = writeln!(out, "# HELP {name} {help}\n# TYPE {name} histogram");
        let mut cum = 0;
        for k in 0..BUCKETS {
            cum += self.counts[k].load(Relaxed);
            let _ = writeln!(out, "{name}_bucket{{le=\"{:e}\"}} {cum}", bound_ns(k) / 1e9);
        }
        cum += self.counts[BUCKETS].load(Relaxed);
        let _ = writeln!(out, "{name}_bucket{{le=\"+Inf\"}} {cum}");
        let _ = writeln!(out, "{name}_sum {}", self.sum_ns.load(Relaxed) as f64 / 1e9);
        let _ = writeln!(out, "{name}_count {}", self.count());
    }
}

/// What the daemon knows about one publisher (by its iceoryx2 publisher id).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct PublisherStats {
    pub samples: u64,
    /// Samples that never arrived (sequence gaps: a full buffer the publisher gave up on, or batches sent
    /// while the daemon was down).
    pub dropped_samples: u64,
}

#[derive(Default)]
pub struct LiveMetrics {
    pub received_samples: AtomicU64,
    pub accepted_samples: AtomicU64,
    pub rejected_samples: AtomicU64,
    pub dropped_samples: AtomicU64,
    pub dropped_batches: AtomicU64,
    pub received_batches: AtomicU64,
    pub alerts_written: AtomicU64,
    /// Alerts derived again from the journal after a restart and found already written.
    pub alerts_deduplicated: AtomicU64,
    /// Alerts a crash had kept from being written, written after the restart from the journal.
    pub alerts_recovered: AtomicU64,
    pub dead_nodes_cleaned: AtomicU64,
    pub journal_samples: AtomicU64,
    pub journal_replayed_samples: AtomicU64,
    pub started_unix_s: AtomicU64,
    /// Publisher send → batch received by the daemon.
    pub transport: Histogram,
    /// Batch received → validated, journaled and analysed, alerts written.
    pub processing: Histogram,
    /// Publisher send of the batch that completed an event → the alert published.
    pub publish_to_alert: Histogram,
    pub publishers: Mutex<BTreeMap<u128, PublisherStats>>,
}

impl LiveMetrics {
    pub fn render(&self) -> String {
        let mut out = String::with_capacity(16 << 10);
        let counters: [(&str, &str, &AtomicU64); 12] = [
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
                "Samples in the journal.",
                &self.journal_samples,
            ),
            (
                "journal_replayed_samples",
                "Samples replayed from the journal at start.",
                &self.journal_replayed_samples,
            ),
        ];
        for (name, help, v) in counters {
            let _ = writeln!(
                out,
                "# HELP haulmon_{name}_total {help}\n# TYPE haulmon_{name}_total counter\nhaulmon_{name}_total {}",
                v.load(Relaxed)
            );
        }
        let _ = writeln!(
            out,
            "# HELP haulmon_start_time_seconds Daemon start, Unix time.\n# TYPE haulmon_start_time_seconds gauge\nhaulmon_start_time_seconds {}",
            self.started_unix_s.load(Relaxed)
        );
        if let Ok(pubs) = self.publishers.lock() {
            let series: [PublisherSeries; 2] = [
                ("samples", "Samples received per publisher.", |p| p.samples),
                (
                    "dropped_samples",
                    "Samples lost per publisher (buffer overflow or daemon down).",
                    |p| p.dropped_samples,
                ),
            ];
            for (name, help, value) in series {
                let _ = writeln!(
                    out,
                    "# HELP haulmon_publisher_{name}_total {help}\n# TYPE haulmon_publisher_{name}_total counter"
                );
                for (id, p) in pubs.iter() {
                    let _ = writeln!(
                        out,
                        "haulmon_publisher_{name}_total{{publisher=\"{id:032x}\"}} {}",
                        value(p)
                    );
                }
            }
        }
        self.transport.render(
            &mut out,
            "haulmon_transport_latency_seconds",
            "Publisher send to daemon receive, per batch.",
        );
        self.processing.render(
            &mut out,
            "haulmon_processing_latency_seconds",
            "Receive to analysed and written, per batch.",
        );
        self.publish_to_alert.render(
            &mut out,
            "haulmon_publish_to_alert_latency_seconds",
            "Publisher send of the completing batch to alert published.",
        );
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
                        [(header::CONTENT_TYPE, "text/plain; version=0.0.4")],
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

    #[test]
    fn quantiles_come_from_the_right_bucket() {
        let h = Histogram::default();
        for _ in 0..98 {
            h.observe_ns(50_000); // 50 µs
        }
        h.observe_ns(10_000_000); // 10 ms
        h.observe_ns(10_000_000);
        let p50 = h.quantile_s(0.5).unwrap();
        assert!((50e-6..50e-6 * 1.25).contains(&p50), "{p50}");
        let p99 = h.quantile_s(0.99).unwrap();
        assert!((10e-3..10e-3 * 1.25).contains(&p99), "{p99}");
        let text = {
            let mut s = String::new();
            h.render(&mut s, "x", "y");
            s
        };
        assert!(text.contains("x_count 100"), "{text}");
        assert!(text.contains("x_bucket{le=\"+Inf\"} 100"));
    }
}
