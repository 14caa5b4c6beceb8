//! `haulmon run`: the live daemon.

use std::path::PathBuf;

use clap::Args;
use haulmon_live::daemon::{self, RunOptions};

use super::{ConfigFile, PredictorFiles};

#[derive(Args)]
pub struct RunArgs {
    #[command(flatten)]
    config: ConfigFile,
    /// Output folder (default: live.out_dir).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Service prefix (default: live.service_prefix).
    #[arg(long)]
    service: Option<String>,
    #[command(flatten)]
    predictors: PredictorFiles,
    /// Work-order database (SQLite), updated with every report (live.report_interval_minutes).
    #[arg(long)]
    orders: Option<PathBuf>,
}

impl RunArgs {
    pub fn run(self) -> anyhow::Result<()> {
        let config = self.config.load()?;
        let report = daemon::run(
            &config,
            &RunOptions {
                out_dir: self.out,
                prefix: self.service,
                predictors: self.predictors.load()?,
                orders: self.orders,
            },
        )?;
        say!("{}\n", serde_json::to_string_pretty(&report)?)?;
        Ok(())
    }
}
