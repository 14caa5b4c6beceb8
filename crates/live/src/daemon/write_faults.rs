//! Failed writes (a full disk, a quota, an I/O error), per output file: counted in
//! `haulmon_write_errors_total{file}` and logged once per episode, from the first failure to the first
//! success after it. The daemon goes on through them (docs/LIVE.md, "A full disk"): hours of a full
//! disk are the normal state of a small industrial PC left alone for months, and a log line per
//! housekeeping tick would bury everything else.

use std::collections::BTreeMap;
use std::fmt::Display;
use std::sync::Arc;

use crate::metrics::LiveMetrics;

pub(super) struct WriteFaults {
    /// The files failing now, with their failures in this episode.
    failing: BTreeMap<&'static str, u64>,
    metrics: Arc<LiveMetrics>,
}

impl WriteFaults {
    pub(super) fn new(metrics: Arc<LiveMetrics>) -> WriteFaults {
        WriteFaults {
            failing: BTreeMap::new(),
            metrics,
        }
    }

    /// A write of `file` failed with `error`; `then` says what the daemon does about it.
    pub(super) fn failed(&mut self, file: &'static str, error: &dyn Display, then: &str) {
        self.metrics.write_error(file);
        let n = self.failing.entry(file).or_insert(0);
        *n += 1;
        if *n == 1 {
            tracing::error!(file, "a write failed: {error}; {then}");
        }
    }

    /// A write of `file` succeeded: an episode of failures ends, and the log says so.
    pub(super) fn succeeded(&mut self, file: &'static str) {
        if let Some(n) = self.failing.remove(file) {
            tracing::info!(file, failures = n, "writes succeed again");
        }
    }
}
