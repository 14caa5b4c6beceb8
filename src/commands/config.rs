//! `haulmon config`: the built-in configuration and checks of config files.

use std::path::PathBuf;

use clap::{Args, Subcommand};
use haulmon_core::config::{Config, DEFAULT_TOML};

#[derive(Args)]
pub struct ConfigArgs {
    #[command(subcommand)]
    action: ConfigAction,
}

#[derive(Subcommand)]
enum ConfigAction {
    /// Print the built-in default configuration (TOML).
    PrintDefault,
    /// Check a config file as replay and run would use it (the files it names too: `segments.site`,
    /// relative to the working directory); prints `ok` or the first problem with its key.
    Check { file: PathBuf },
}

impl ConfigArgs {
    pub fn run(self) -> anyhow::Result<()> {
        match self.action {
            ConfigAction::PrintDefault => say!("{DEFAULT_TOML}")?,
            ConfigAction::Check { file } => {
                let config = Config::load(Some(&file))?;
                // What replay and run load beyond the file itself (a learned site is made by replay).
                if config.segments.site != haulmon_engine::pipeline::LEARN_SITE {
                    haulmon_engine::pipeline::segment_site(&config)?;
                }
                say!("ok: {}\n", file.display())?;
            }
        }
        Ok(())
    }
}
