//! `haulmon site`: the mine's road network (docs/ROADS.md).

use std::path::PathBuf;

use anyhow::Context as _;
use clap::{Args, Subcommand};
use haulmon_core::config::Config;
use haulmon_core::site::Site;
use haulmon_engine::learn;

use super::ConfigFile;

#[derive(Args)]
pub struct SiteArgs {
    #[command(subcommand)]
    action: SiteAction,
}

#[derive(Subcommand)]
enum SiteAction {
    /// Learn the road network (roads with stable ids, junctions, loading and dump areas) from the trucks'
    /// positions in logs, and write it as a site file for segments.site. An existing --out file is the
    /// previous network: its roads keep their ids, names, sections and segments.
    Learn(LearnArgs),
}

#[derive(Args)]
struct LearnArgs {
    /// Log files (CSV, as replay reads them); a folder stands for the .csv files in it.
    #[arg(required = true)]
    logs: Vec<PathBuf>,
    /// The site file to write; if it exists as a file, it is the previous network (unless --previous or --fresh).
    #[arg(long)]
    out: PathBuf,
    /// The previous network, when it is another file than --out.
    #[arg(long, conflicts_with = "fresh")]
    previous: Option<PathBuf>,
    /// Learn without a previous network: ids from R0001.
    #[arg(long)]
    fresh: bool,
    /// Also write the network as GeoJSON (longitude and latitude where the logs give them or the site has a [projection], with the grid in NAME.grid.geojson beside it; else mine-grid metres) to this file.
    #[arg(long)]
    geojson: Option<PathBuf>,
    #[command(flatten)]
    config: ConfigFile,
}

impl SiteArgs {
    pub fn run(self) -> anyhow::Result<()> {
        match self.action {
            SiteAction::Learn(a) => a.run(),
        }
    }
}

impl LearnArgs {
    /// Refuse outputs that are one file (`--out X --geojson X` left only the GeoJSON, which the next
    /// learn could not read as the previous network) or one of the logs, and `--geojson` over the
    /// `--previous` network (#37, found from outside). `--out` over `--previous` is the usual update.
    fn refuse_clashing_paths(&self, logs: &[PathBuf], config: &Config) -> anyhow::Result<()> {
        let grid = self.geojson.as_deref().map(learn::grid_path);
        let mut outputs = vec![("--out".to_string(), self.out.as_path())];
        if let (Some(g), Some(grid)) = (&self.geojson, &grid) {
            outputs.push(("--geojson".to_string(), g.as_path()));
            outputs.push((
                format!("--geojson's grid twin {}", grid.display()),
                grid.as_path(),
            ));
        }
        super::Inputs::default()
            .logs(logs)
            .config(&self.config, config)
            .refuse_outputs(&outputs)?;
        super::Inputs::default()
            .file("--previous", self.previous.as_deref())
            .refuse_outputs(&outputs[1..])
    }

    fn run(self) -> anyhow::Result<()> {
        let config = self.config.load()?;
        let logs = haulmon_ingest::merge::expand_folders(&self.logs)?;
        self.refuse_clashing_paths(&logs, &config)?;
        let previous_path = match (&self.previous, self.fresh) {
            (Some(p), _) => Some(p.clone()),
            // Only a file (or a link to one) is a previous network: a FIFO or a device in --out's
            // place is where the network goes, and reading it first blocked for good (found from
            // outside on #37).
            (None, false) if std::fs::metadata(&self.out).is_ok_and(|m| m.is_file()) => {
                Some(self.out.clone())
            }
            _ => None,
        };
        let previous = previous_path
            .as_ref()
            .map(|p| -> anyhow::Result<Site> {
                let text = haulmon_core::side_file::read_to_string(p)
                    .with_context(|| format!("cannot read the previous network {}", p.display()))?;
                Ok(Site::parse(&text, &p.display().to_string())?)
            })
            .transpose()?;
        let outcome = learn::learn_from_logs(
            &config,
            &logs,
            previous.as_ref(),
            &learn::base_site(&config),
        )?;
        learn::write(&outcome, logs.len(), &self.out, self.geojson.as_deref())?;
        let site = &outcome.merged.site;
        let active = site.roads.iter().filter(|r| !r.retired);
        // Folded from +0: a sum of no f64 is -0, which printed "-0.0 km" (found from outside on #38).
        let length_km: f64 = active
            .clone()
            .map(|r| haulmon_core::site::polyline_length_m(&r.points))
            .fold(0.0, |a, b| a + b)
            / 1000.0;
        say!(
            "{}: {} roads ({:.1} km) in use, {} retired, {} nodes, {} areas; from {} samples ({} moving \
             with a position)\n",
            self.out.display(),
            active.count(),
            length_km,
            site.roads.iter().filter(|r| r.retired).count(),
            site.nodes.len(),
            site.areas.len(),
            outcome.samples,
            outcome.moving_with_position
        )?;
        match &previous_path {
            Some(p) => say!(
                "against {}: {} unchanged{}\n",
                p.display(),
                outcome.merged.unchanged,
                if outcome.merged.changes.is_empty() {
                    String::new()
                } else {
                    format!(", {} changes", outcome.merged.changes.len())
                }
            )?,
            None => say!("a fresh network (no previous one)\n")?,
        }
        for change in &outcome.merged.changes {
            say!("  {change}\n")?;
        }
        for note in outcome.notes() {
            say!("  {note}\n")?;
        }
        Ok(())
    }
}
