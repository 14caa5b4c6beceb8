//! `haulmon synth`: physics-based synthetic fleet logs with ground truth.

use std::path::PathBuf;

use anyhow::Context as _;
use clap::Args;
use haulmon_core::site::Site;
use haulmon_synth::SynthSpec;

use super::{civil_date, count_within, ConfigFile, List};

#[derive(Args)]
pub struct SynthArgs {
    /// Number of trucks, taken in order from the configured fleet (ignored with --ids).
    #[arg(long, default_value_t = 15)]
    trucks: usize,
    /// Comma-separated equipment ids from the configured fleet, instead of --trucks.
    #[arg(long)]
    ids: Option<List<String>>,
    /// Days, 1 to 366.
    #[arg(long, default_value_t = 31, value_parser = count_within(1, 366))]
    days: u64,
    /// Site description (routes, roughness, payload, faults); default: config/site.toml, built in.
    #[arg(long)]
    site: Option<PathBuf>,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// First day, YYYY-MM-DD.
    #[arg(long, default_value = "2019-07-01")]
    start: jiff::civil::Date,
    /// One file per truck instead of one per truck per day.
    #[arg(long)]
    single_file: bool,
    /// Operating hours a day, overriding the site's hours_per_day.
    #[arg(long)]
    hours: Option<f64>,
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    config: ConfigFile,
}

impl SynthArgs {
    pub fn run(self) -> anyhow::Result<()> {
        let config = self.config.load()?;
        super::Inputs::default()
            .config(&self.config, &config)
            .file("--site", self.site.as_deref())
            .refuse_in_folder(&self.out)?;
        let mut site = match &self.site {
            None => Site::default_site(),
            Some(p) => {
                let text = haulmon_core::side_file::read_to_string(p)
                    .with_context(|| format!("cannot read site file {}", p.display()))?;
                Site::parse(&text, &p.display().to_string())?
            }
        };
        if let Some(h) = self.hours {
            anyhow::ensure!(h > 0.0 && h <= 24.0, "--hours must be in (0, 24]");
            site.hours_per_day = h;
        }
        let trucks = super::fleet_ids(&config, self.ids, self.trucks)?;
        std::fs::create_dir_all(&self.out)
            .with_context(|| format!("cannot create {}", self.out.display()))?;
        let t0 = std::time::Instant::now();
        let report = haulmon_synth::generate(
            &config,
            &site,
            &SynthSpec {
                trucks,
                days: self.days as u32,
                start: civil_date(self.start),
                seed: self.seed,
                file_per_day: !self.single_file,
            },
            &self.out,
        )?;
        eprintln!(
            "wrote {} rows ({} hidden by dropouts) in {} files, {} haul cycles, {} gradings, ground truth in {} ({:.1} s)",
            report.rows,
            report.dropped_rows,
            report.files.len(),
            report.cycles,
            report.gradings,
            report.truth_dir,
            t0.elapsed().as_secs_f64()
        );
        Ok(())
    }
}
