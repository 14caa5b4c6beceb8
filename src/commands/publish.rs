//! `haulmon publish`: logs as a live stream for the daemon.

use std::path::PathBuf;
use std::time::Duration;

use clap::Args;
use haulmon_live::publish::{self, PublishOptions, Rate};

use super::ConfigFile;

#[derive(Args)]
pub struct PublishArgs {
    /// Log files, as for replay (same checks; rejected rows are counted, not sent).
    #[arg(required = true)]
    logs: Vec<PathBuf>,
    /// realtime (the samples' own pace), Nx (N times that), N/s (samples per second) or max.
    #[arg(long, default_value = "realtime")]
    rate: Rate,
    /// Service prefix (default: live.service_prefix); names are PREFIX/SITE/samples, ...
    #[arg(long)]
    service: Option<String>,
    /// Samples per batch (at most live.max_batch_samples).
    #[arg(long, default_value_t = 256)]
    batch: usize,
    /// Seconds to wait for a subscriber before giving up (also after it went away).
    #[arg(long, default_value_t = 60.0)]
    wait_s: f64,
    /// A stable publisher identity (a name, or a number): the daemon knows this publisher by it across
    /// restarts of either side, and the publisher continues its batch numbering where the daemon's
    /// journal ends. Without it the daemon knows it by its iceoryx2 port id, new with every start.
    #[arg(long)]
    publisher_id: Option<String>,
    /// With --publisher-id: skip the log's first samples that the daemon already confirmed, so a
    /// publisher restarted on the same logs sends each sample once.
    #[arg(long, requires = "publisher_id")]
    resume: bool,
    #[command(flatten)]
    config: ConfigFile,
}

impl PublishArgs {
    pub fn run(self) -> anyhow::Result<()> {
        let config = self.config.load()?;
        anyhow::ensure!(
            self.wait_s.is_finite() && self.wait_s >= 0.0,
            "--wait-s must be 0 or more"
        );
        let report = publish::publish(
            &config,
            &haulmon_ingest::merge::expand_folders(&self.logs)?,
            &PublishOptions {
                rate: self.rate,
                batch: self.batch,
                prefix: self.service,
                wait_for_subscriber: Duration::from_secs_f64(self.wait_s),
                publisher_id: self.publisher_id,
                resume: self.resume,
            },
        )?;
        say!("{}\n", serde_json::to_string_pretty(&report)?)?;
        Ok(())
    }
}
