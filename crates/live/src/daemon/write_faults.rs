//! Failed writes (a full disk, a quota, an I/O error), per output file: counted in
//! `haulmon_write_errors_total{file}` and logged once per episode, from the first failure to the first
//! success after it. The daemon goes on through them (docs/LIVE.md, "A full disk"): hours of a full
//! disk are the normal state of a small industrial PC left alone for months, and a log line per
//! housekeeping tick would bury everything else.

use std::collections::BTreeMap;
use std::fmt::Display;
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::metrics::LiveMetrics;

/// A disk that hovers at full starts and ends episodes every second or two: an episode that begins this
/// soon after the last one of its file was logged is counted, not logged again.
const QUIET_AFTER_A_LOGGED_EPISODE: Duration = Duration::from_secs(60);

pub(super) struct WriteFaults {
    /// The files failing now, with their failures in this episode and whether it was logged.
    failing: BTreeMap<&'static str, (u64, bool)>,
    /// When each file's last logged episode began.
    logged: BTreeMap<&'static str, Instant>,
    metrics: Arc<LiveMetrics>,
}

impl WriteFaults {
    pub(super) fn new(metrics: Arc<LiveMetrics>) -> WriteFaults {
        // Every file's series exists from the start, so that a rate or increase alert sees the first.
        for file in [
            "journal",
            "alerts",
            "rejected",
            "incidents",
            "minutes",
            "ingest_gaps",
            "recording",
            "reports",
            "snapshot",
            "rotation",
        ] {
            metrics
                .write_errors
                .get_or_create(&[("file", file)])
                .inc_by(0);
        }
        WriteFaults {
            failing: BTreeMap::new(),
            logged: BTreeMap::new(),
            metrics,
        }
    }

    /// A write of `file` failed with `error`; `then` says what the daemon does about it.
    pub(super) fn failed(&mut self, file: &'static str, error: &dyn Display, then: &str) {
        self.metrics.write_error(file);
        let now = Instant::now();
        let quiet = self
            .logged
            .get(file)
            .is_some_and(|t| now.duration_since(*t) < QUIET_AFTER_A_LOGGED_EPISODE);
        let (n, logged) = self.failing.entry(file).or_insert((0, false));
        *n += 1;
        if *n == 1 && !quiet {
            tracing::error!(file, "a write failed: {error}; {then}");
            *logged = true;
            self.logged.insert(file, now);
        }
    }

    /// A write of `file` succeeded: an episode of failures ends, and the log says so when it said that
    /// the episode began.
    pub(super) fn succeeded(&mut self, file: &'static str) {
        if let Some((n, logged)) = self.failing.remove(file) {
            if logged {
                tracing::info!(file, failures = n, "writes succeed again");
            }
        }
    }
}
