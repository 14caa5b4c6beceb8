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
        let inputs = super::Inputs::default()
            .config(&self.config, &config)
            .predictors(&self.predictors);
        if let Some(db) = &self.orders {
            let files = super::database_files(db);
            let outputs: Vec<(String, &std::path::Path)> = files
                .iter()
                .map(|(r, p)| (r.clone(), p.as_path()))
                .collect();
            inputs.refuse_outputs(&outputs)?;
        }
        let folder = self
            .out
            .clone()
            .unwrap_or_else(|| PathBuf::from(&config.live.out_dir));
        inputs.refuse_in_calibration_cache(&config, Some(&folder))?;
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
