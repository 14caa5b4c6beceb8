//! `haulmon gen-log`: statistical sample logs of any size (the benchmarks' input).

use std::path::PathBuf;

use anyhow::Context as _;
use clap::Args;
use haulmon_synth::gen_log::{generate, GenSpec, Schedule};

use super::{civil_date, count_within, ConfigFile, List};

#[derive(Args)]
pub struct GenLogArgs {
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Number of trucks, taken in order from the configured fleet (ignored with --ids).
    #[arg(long, default_value_t = 3)]
    trucks: usize,
    /// Comma-separated equipment ids from the configured fleet, instead of --trucks.
    #[arg(long)]
    ids: Option<List<String>>,
    /// Days, 1 to 366.
    #[arg(long, default_value_t = 2, value_parser = count_within(1, 366))]
    days: u64,
    /// Operating hours per day, from 06:00 local.
    #[arg(long, default_value_t = 12.0)]
    hours: f64,
    /// First day, YYYY-MM-DD.
    #[arg(long, default_value = "2019-07-01")]
    start: jiff::civil::Date,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Share of rows corrupted on purpose, to exercise rejection.
    #[arg(long, default_value_t = 0.0)]
    bad_row_rate: f64,
    /// Comma-separated equipment ids that load off-centre (heavy right rear).
    #[arg(long, default_value = "")]
    imbalanced: List<String>,
    /// One file per truck instead of one per truck per day.
    #[arg(long)]
    single_file: bool,
    #[command(flatten)]
    config: ConfigFile,
}

impl GenLogArgs {
    pub fn run(self) -> anyhow::Result<()> {
        let config = self.config.load()?;
        super::Inputs::default()
            .config(&self.config, &config)
            .refuse_in_folder(&self.out)?;
        let ids = super::fleet_ids(&config, self.ids, self.trucks)?;
        // Named as the options they are (the generator's own check says "the bad-row rate").
        anyhow::ensure!(
            self.hours > 0.0 && self.hours <= 24.0,
            "--hours must be in (0, 24]"
        );
        anyhow::ensure!(
            (0.0..1.0).contains(&self.bad_row_rate),
            "--bad-row-rate must be in [0, 1)"
        );
        let spec = GenSpec::for_fleet(
            &config,
            &ids,
            &self.imbalanced.0,
            Schedule {
                start: civil_date(self.start),
                days: self.days as u32,
                hours_per_day: self.hours,
            },
            self.seed,
            self.bad_row_rate,
            !self.single_file,
        )?;
        // The folder named: the io error alone said "No space left on device" or "File exists" without
        // where (found from outside on #37).
        let (files, rows) = generate(&spec, &self.out)
            .with_context(|| format!("cannot write the logs in {}", self.out.display()))?;
        eprintln!(
            "wrote {rows} rows in {} files to {}",
            files.len(),
            self.out.display()
        );
        Ok(())
    }
}
