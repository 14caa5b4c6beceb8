//! `haulmon fit`: the seed's MLR strut-pressure model fitted on a mine's own logs.

mod fitting;

use std::path::PathBuf;

use anyhow::Context as _;
use clap::{Args, ValueEnum};
use haulmon_core::sample::LoadState;
use haulmon_models::predictor::PredictorFile;

use super::{ConfigFile, List};
use fitting::{fit_logs, FitOptions};

/// The load state a predictor is fitted for.
#[derive(Clone, Copy, ValueEnum)]
enum State {
    Loaded,
    Empty,
}

/// `--gears`: a comma-separated list of gear numbers, or `all`.
#[derive(Clone)]
enum Gears {
    All,
    Only(Vec<i8>),
}

impl std::str::FromStr for Gears {
    type Err = String;
    fn from_str(s: &str) -> Result<Gears, String> {
        if s == "all" {
            return Ok(Gears::All);
        }
        let List(gears) = s
            .parse::<List<i8>>()
            .map_err(|e| format!("{e}: give gear numbers, e.g. 6 or 5,6, or all"))?;
        Ok(Gears::Only(gears))
    }
}

#[derive(Args)]
pub struct FitArgs {
    /// Log files, as for replay.
    #[arg(required = true)]
    logs: Vec<PathBuf>,
    /// Truck model (a key of [truck_models]).
    #[arg(long)]
    model: String,
    /// Load state.
    #[arg(long, value_enum)]
    state: State,
    /// Gears to use, comma-separated (default: mlr.gears from the config; "all" for every gear).
    #[arg(long)]
    gears: Option<Gears>,
    /// Significance level for backward elimination.
    #[arg(long, default_value_t = 0.05)]
    alpha: f64,
    /// Keep every term of the full model.
    #[arg(long)]
    no_elimination: bool,
    /// Predictor file to write (TOML, loadable with `replay --predictors`).
    #[arg(long)]
    out: Option<PathBuf>,
    #[command(flatten)]
    config: ConfigFile,
    /// Print the report as JSON instead of the table.
    #[arg(long)]
    json: bool,
}

impl FitArgs {
    pub fn run(self) -> anyhow::Result<()> {
        let config = self.config.load()?;
        anyhow::ensure!(
            self.alpha > 0.0 && self.alpha < 1.0,
            "--alpha must be between 0 and 1"
        );
        let state = match self.state {
            State::Loaded => LoadState::Loaded,
            State::Empty => LoadState::Empty,
        };
        let logs = haulmon_ingest::merge::expand_folders(&self.logs)?;
        let out = self.out.unwrap_or_else(|| {
            PathBuf::from(format!("predictor-{}-{}.toml", self.model, state.as_str()))
        });
        // Before the logs are read: `--out` naming one of them (or the config) replaced it after the fit (#37).
        super::Inputs::default()
            .logs(&logs)
            .config(&self.config, &config)
            .refuse_outputs(&[("--out".to_string(), out.as_path())])?;
        let report = fit_logs(
            &config,
            &logs,
            &FitOptions {
                truck_model: self.model.clone(),
                state,
                gears: self.gears.map(|g| match g {
                    Gears::All => Vec::new(),
                    Gears::Only(list) => list,
                }),
                alpha: self.alpha,
                eliminate: !self.no_elimination,
            },
        )?;
        let file = PredictorFile {
            predictors: vec![report.predictor.clone()],
        };
        std::fs::write(&out, toml::to_string_pretty(&file)?)
            .with_context(|| format!("cannot write {}", out.display()))?;
        if self.json {
            say!("{}\n", serde_json::to_string_pretty(&report)?)?;
        } else {
            say!("{}", report.human())?;
            say!("predictor written to {}\n", out.display())?;
        }
        Ok(())
    }
}
