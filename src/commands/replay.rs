//! `haulmon replay`: historical logs through every analyzer into an output folder.

use std::path::PathBuf;

use clap::Args;
use haulmon_engine::analyze::frame_fatigue::frame_table;
use haulmon_engine::analyze::segments::{structural_table, worst_table};
use haulmon_engine::incident_store;
use haulmon_engine::orders;
use haulmon_engine::pipeline::{replay, ReadAhead, ReplayOptions};

use super::{ConfigFile, PredictorFiles};

#[derive(Args)]
pub struct ReplayArgs {
    /// Log files (CSV, replay-data/SCHEMA.md); any number, merged in time order. A folder stands for the
    /// .csv files in it (sorted by name, not its subfolders). `-` is stdin; pipes, FIFOs and process
    /// substitution are read once, as streams.
    #[arg(required = true)]
    logs: Vec<PathBuf>,
    #[command(flatten)]
    config: ConfigFile,
    /// Output folder (default: a new `haulmon-replay-<UTC time>` folder in the current one).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print the summary as JSON on stdout instead of the human table.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    predictors: PredictorFiles,
    /// Work-order database (SQLite): open orders for segments that need grading, verify done ones.
    #[arg(long)]
    orders: Option<PathBuf>,
}

impl ReplayArgs {
    pub fn run(self) -> anyhow::Result<()> {
        let config = self.config.load()?;
        let out_dir = self.out.unwrap_or_else(default_out_dir);
        let logs = haulmon_ingest::merge::expand_folders(&self.logs)?;
        // Refused now, before a file is written (the orders database not only when it is opened, after
        // a month of replay).
        let mut files = haulmon_engine::pipeline::output_files(&out_dir);
        if let Some(db) = &self.orders {
            files.extend(super::database_files(db));
        }
        let outputs: Vec<(String, &std::path::Path)> = files
            .iter()
            .map(|(r, p)| (r.clone(), p.as_path()))
            .collect();
        let inputs = super::Inputs::default()
            .logs(&logs)
            .config(&self.config, &config)
            .predictors(&self.predictors);
        inputs.refuse_outputs(&outputs)?;
        inputs.refuse_in_calibration_cache(&config, None)?;
        let outputs = replay(
            &config,
            &logs,
            &ReplayOptions {
                out_dir: out_dir.clone(),
                progress: true,
                predictors: self.predictors.load()?,
                read_ahead: ReadAhead::Auto,
            },
        )?;
        if self.json {
            say!("{}\n", serde_json::to_string_pretty(&outputs.summary)?)?;
        } else {
            say!("{}", outputs.summary.human())?;
            if !outputs.segments.is_empty() {
                say!(
                    "\nworst segments by grading priority:{}",
                    worst_table(&outputs.segments, 10)
                )?;
                say!(
                    "\nsegments taking structural damage fastest:{}",
                    structural_table(&outputs.segments, 5)
                )?;
            }
            if !outputs.summary.frame_fatigue_segments.is_empty() {
                say!(
                    "\nsegments using up frames fastest (relative frame damage per pass):{}",
                    frame_table(&outputs.summary.frame_fatigue_segments)
                )?;
            }
            say!("outputs in {}\n", out_dir.display())?;
        }
        if let Some(db) = &self.orders {
            let changes = orders::update(db, &outputs.crossings, &outputs.segments, &config)?;
            // On stderr with --json, so stdout stays one JSON document.
            let text = format!(
                "work orders ({}): {} change(s)\n{}",
                db.display(),
                changes.len(),
                orders::describe(&changes)
            );
            if self.json {
                eprint!("{text}");
            } else {
                say!("\n{text}")?;
            }
        }
        if let Some(db) = &self.orders {
            // The incidents for people: the records this replay wrote, folded into the same database
            // (again on a second replay: records it holds already change nothing).
            let folded = incident_store::fold_log(db, &out_dir.join("incidents.jsonl"))?;
            let text = format!(
                "incidents ({}): {} new record(s), {} new incident(s)\n",
                db.display(),
                folded.records,
                folded.incidents
            );
            if self.json {
                eprint!("{text}");
            } else {
                say!("{text}")?;
            }
        }
        for f in &outputs.summary.unusable_files {
            eprintln!(
                "haulmon: warning: {} is not a usable log ({}); its lines are counted in the summary and kept, up to log.max_rejected_rows, in rejected.csv",
                super::escape_controls(&f.file),
                super::escape_controls(&f.reason)
            );
        }
        Ok(())
    }
}

fn default_out_dir() -> PathBuf {
    let now = jiff::Timestamp::now()
        .strftime("%Y%m%dT%H%M%SZ")
        .to_string();
    PathBuf::from(format!("haulmon-replay-{now}"))
}
