//! One module per command: a `#[derive(Args)]` struct of its arguments and its `run`. Flags that several
//! commands share are `#[derive(Args)]` structs flattened into them.

/// `print!` that returns a write error instead of panicking: stdout may be a closed pipe (`| head`) or a
/// full disk. `main` ends quietly on a broken pipe and names any other error once.
macro_rules! say {
    ($($arg:tt)*) => {
        $crate::commands::write_stdout(format_args!($($arg)*))
    };
}

mod config;
mod fit;
mod gen_log;
mod incidents;
mod orders;
mod publish;
mod replay;
mod road;
mod run;
mod serve;
mod simulate;
mod site;
mod synth;

use std::path::{Path, PathBuf};
use std::str::FromStr;

/// Stdout could not be written.
#[derive(Debug, thiserror::Error)]
#[error("cannot write to standard output: {0}")]
pub struct StdoutError(pub std::io::Error);

impl StdoutError {
    /// The reader went away (`| head`): the conventional quiet end, not a failure to report.
    pub fn is_broken_pipe(&self) -> bool {
        self.0.kind() == std::io::ErrorKind::BrokenPipe
    }
}

/// What [`say!`] calls: write and flush, so the error surfaces here and not in a later implicit flush.
pub fn write_stdout(args: std::fmt::Arguments) -> Result<(), StdoutError> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    out.write_fmt(args)
        .and_then(|()| out.flush())
        .map_err(StdoutError)
}

use clap::{Args, Parser, Subcommand};
use haulmon_core::config::Config;
use haulmon_models::predictor::Predictor;

#[derive(Parser)]
#[command(
    name = "haulmon",
    version,
    about = "Haul truck health and haul road monitoring from VIMS strut pressures"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand)]
pub enum Command {
    /// Replay historical VIMS logs through all analyzers; write alerts, summary, rejected rows and a recording.
    Replay(replay::ReplayArgs),
    /// Fit the seed's MLR strut-pressure model (eqs 4.28 / 4.29) for one truck model and load state.
    Fit(fit::FitArgs),
    /// Run the multibody truck model on a generated ISO 8608 road (docs/MBD.md).
    Simulate(simulate::SimulateArgs),
    /// Physics-based synthetic fleet logs with ground truth (docs/SYNTH.md).
    Synth(synth::SynthArgs),
    /// Road response to a tire load: layered elastic theory (docs/ROAD.md).
    Road(road::RoadArgs),
    /// Send logs as a live stream over iceoryx2 shared memory, for `haulmon run` (docs/LIVE.md).
    Publish(publish::PublishArgs),
    /// The live daemon: receive samples over iceoryx2, analyse them as replay does, write and publish
    /// alerts, serve Prometheus metrics; crash-safe (docs/LIVE.md). Stops cleanly on SIGINT/SIGTERM.
    Run(run::RunArgs),
    /// Serve a replay's segments, alerts and work orders over HTTP: JSON API, Server-Sent Events and a
    /// dashboard (docs/SEGMENTS.md).
    Serve(serve::ServeArgs),
    /// Grading work orders in a SQLite file (docs/SEGMENTS.md).
    Orders(orders::OrdersArgs),
    /// Incidents (road, load, truck, sensor) in the work-order database: list, acknowledge, snooze, show
    /// (docs/FEED.md).
    Incidents(incidents::IncidentsArgs),
    /// The mine's road network: learn it from the trucks' positions (docs/ROADS.md).
    Site(site::SiteArgs),
    /// Configuration.
    Config(config::ConfigArgs),
    /// Write statistical (not physics-based) sample logs of any size, fast (the benchmarks' input).
    GenLog(gen_log::GenLogArgs),
}

impl Command {
    pub fn run(self) -> anyhow::Result<()> {
        match self {
            Command::Replay(a) => a.run(),
            Command::Fit(a) => a.run(),
            Command::Simulate(a) => a.run(),
            Command::Synth(a) => a.run(),
            Command::Road(a) => a.run(),
            Command::Publish(a) => a.run(),
            Command::Run(a) => a.run(),
            Command::Serve(a) => a.run(),
            Command::Orders(a) => a.run(),
            Command::Incidents(a) => a.run(),
            Command::Site(a) => a.run(),
            Command::Config(a) => a.run(),
            Command::GenLog(a) => a.run(),
        }
    }
}

/// `--config FILE`, shared by every command that reads the configuration.
#[derive(Args)]
pub struct ConfigFile {
    /// Config file laid over the built-in defaults.
    #[arg(long)]
    pub config: Option<PathBuf>,
}

impl ConfigFile {
    pub fn load(&self) -> anyhow::Result<Config> {
        Ok(Config::load(self.config.as_deref())?)
    }
}

/// `--predictors FILE...`, shared by replay and the daemon.
#[derive(Args)]
pub struct PredictorFiles {
    /// Predictor files from `haulmon fit`; each replaces the config's predictor for its model and state.
    #[arg(long = "predictors")]
    pub predictors: Vec<PathBuf>,
}

impl PredictorFiles {
    pub fn load(&self) -> anyhow::Result<Vec<Predictor>> {
        let mut fitted = Vec::new();
        for f in &self.predictors {
            fitted.extend(haulmon_core::config::load_predictor_file(f)?);
        }
        Ok(fitted)
    }
}

/// What a command reads, each with its role in words, so that none of its outputs is written over one
/// (#37, found from outside: `fit --out c.toml --config c.toml`, `replay --out o --config o/summary.json`,
/// `fit - --out /dev/stdin < log.csv` each replaced their input and exited 0).
#[derive(Default)]
pub struct Inputs(Vec<(String, PathBuf)>);

impl Inputs {
    /// The logs (`-`: standard input, which may be a file).
    pub fn logs(mut self, logs: &[PathBuf]) -> Inputs {
        for p in logs {
            let path = haulmon_core::paths::input_path(p).to_path_buf();
            self.0.push((format!("the log {}", p.display()), path));
        }
        self
    }

    /// `--config` and the site file it names (`segments.site`), read or not by this command: both are
    /// the user's files.
    pub fn config(mut self, file: &ConfigFile, config: &Config) -> Inputs {
        if let Some(p) = &file.config {
            self.0
                .push((format!("--config {}", p.display()), p.clone()));
        }
        let site = &config.segments.site;
        if !site.is_empty() && site != haulmon_engine::pipeline::LEARN_SITE {
            self.0
                .push((format!("segments.site {site}"), PathBuf::from(site)));
        }
        self
    }

    /// `--predictors`.
    pub fn predictors(mut self, files: &PredictorFiles) -> Inputs {
        for p in &files.predictors {
            self.0
                .push((format!("--predictors {}", p.display()), p.clone()));
        }
        self
    }

    /// Another input file, e.g. `--site` or `--previous`.
    pub fn file(mut self, role: &str, path: Option<&Path>) -> Inputs {
        if let Some(p) = path {
            self.0
                .push((format!("{role} {}", p.display()), p.to_path_buf()));
        }
        self
    }

    fn roles(&self) -> Vec<(String, &Path)> {
        self.0
            .iter()
            .map(|(r, p)| (r.clone(), p.as_path()))
            .collect()
    }

    /// Refuse an output that is one of the inputs (also by the name of the temporary file a whole
    /// file is written through, which the write unlinks: found from outside on #37), and two outputs
    /// that are one file.
    pub fn refuse_outputs(&self, outputs: &[(String, &Path)]) -> anyhow::Result<()> {
        let temporaries: Vec<(String, PathBuf)> = outputs
            .iter()
            .map(|(role, p)| {
                let tmp = haulmon_engine::durable::temporary_path(p);
                (format!("{role}'s temporary file {}", tmp.display()), tmp)
            })
            .collect();
        let mut all = outputs.to_vec();
        all.extend(temporaries.iter().map(|(r, p)| (r.clone(), p.as_path())));
        haulmon_core::paths::refuse_inputs_as_outputs(&self.roles(), &all)?;
        haulmon_core::paths::refuse_equal_outputs(outputs)?;
        Ok(())
    }

    /// Refuse an input in the calibration cache's folder (or reached from it by another name): the
    /// cache replaces an entry it cannot use, and a log named as one was replaced (found from outside on
    /// #37). `daemon_dir`: the daemon's folder, where the cache is by default.
    pub fn refuse_in_calibration_cache(
        &self,
        config: &Config,
        daemon_dir: Option<&Path>,
    ) -> anyhow::Result<()> {
        let cache = haulmon_engine::calibration_cache::CalibrationCache::from_config(
            &config.calibration_cache,
            daemon_dir,
        );
        match cache.dir() {
            Some(dir) => self.refuse_in_folder(dir),
            None => Ok(()),
        }
    }

    /// Refuse an input in the folder a generator fills.
    pub fn refuse_in_folder(&self, folder: &Path) -> anyhow::Result<()> {
        Ok(haulmon_core::paths::refuse_inputs_in_folder(
            &self.roles(),
            folder,
        )?)
    }
}

/// A work-order database and the files SQLite makes beside it (`-journal`, `-wal`, `-shm`), which it
/// creates and then unlinks: a log of such a name was deleted (found from outside on #37).
pub fn database_files(db: &Path) -> Vec<(String, PathBuf)> {
    let mut files = vec![(format!("--orders {}", db.display()), db.to_path_buf())];
    for suffix in ["-journal", "-wal", "-shm"] {
        let mut p = db.as_os_str().to_owned();
        p.push(suffix);
        let p = PathBuf::from(p);
        files.push((format!("the database's {}", p.display()), p));
    }
    files
}

/// (`role`, `path`) for an output option that was given.
pub fn output<'a>(role: &str, path: Option<&'a Path>) -> Option<(String, &'a Path)> {
    path.map(|p| (role.to_string(), p))
}

/// `text` with every control character escaped (`\n`, `\u{1b}`): an error is one line, also when a
/// path or a config value it quotes holds a line break or a terminal escape (#37).
pub fn escape_controls(text: &str) -> String {
    text.chars()
        .map(|c| {
            if c.is_control() {
                c.escape_debug().to_string()
            } else {
                c.to_string()
            }
        })
        .collect()
}

/// The most values of a sweep (`simulate --sweep-payload`, `road --sweep`): each is a whole run.
pub const MAX_SWEEP_VALUES: usize = 50;

/// A number option's parser: finite and from `lo` to `hi`, so that no value a model cannot take reaches
/// it (#37: 1e300, 1e-300 and NaN made `simulate` and `road` panic or abort). Each option states its
/// range in its help and docs/CLI limits in the README.
pub fn within(
    lo: f64,
    hi: f64,
) -> impl Fn(&str) -> Result<f64, String> + Clone + Send + Sync + 'static {
    move |text| {
        let v: f64 = text
            .trim()
            .parse()
            .map_err(|_| format!("`{text}` is not a number"))?;
        if (lo..=hi).contains(&v) {
            Ok(v)
        } else {
            Err(format!("must be {lo} to {hi}, got {text}"))
        }
    }
}

/// [`within`] for counts.
pub fn count_within(
    lo: u64,
    hi: u64,
) -> impl Fn(&str) -> Result<u64, String> + Clone + Send + Sync + 'static {
    move |text| {
        let v: u64 = text
            .trim()
            .parse()
            .map_err(|_| format!("`{text}` is not a whole number"))?;
        if (lo..=hi).contains(&v) {
            Ok(v)
        } else {
            Err(format!("must be {lo} to {hi}, got {text}"))
        }
    }
}

/// The trucks `synth` and `gen-log` write: `--ids` as given, each once, else the first `--trucks` of the
/// configured fleet, which must be 1 to the fleet's size (gen-log took `--trucks 1000000` and wrote 15
/// silently; `--ids HT101,HT101` wrote one truck's file twice over and counted both).
pub fn fleet_ids(
    config: &Config,
    ids: Option<List<String>>,
    trucks: usize,
) -> anyhow::Result<Vec<String>> {
    match ids {
        Some(List(ids)) => {
            anyhow::ensure!(!ids.is_empty(), "--ids names no truck");
            let mut seen = std::collections::BTreeSet::new();
            if let Some(twice) = ids.iter().find(|id| !seen.insert(id.as_str())) {
                anyhow::bail!("--ids names `{}` twice", escape_controls(twice));
            }
            Ok(ids)
        }
        None => {
            anyhow::ensure!(
                (1..=config.fleet.len()).contains(&trucks),
                "--trucks must be 1 to {} (the configured fleet)",
                config.fleet.len()
            );
            Ok(config.fleet.keys().take(trucks).cloned().collect())
        }
    }
}

/// A comma-separated list as one argument (`--ids HT101,HT102`): items trimmed, empty ones dropped.
#[derive(Debug, Clone, Default)]
pub struct List<T>(pub Vec<T>);

impl<T: FromStr> FromStr for List<T> {
    type Err = String;
    fn from_str(s: &str) -> Result<List<T>, String> {
        s.split(',')
            .map(str::trim)
            .filter(|x| !x.is_empty())
            .map(|x| {
                x.parse::<T>()
                    .map_err(|_| format!("`{x}` is not valid here"))
            })
            .collect::<Result<Vec<T>, String>>()
            .map(List)
    }
}

/// A day, `YYYY-MM-DD`, as the generators take it.
pub fn civil_date(d: jiff::civil::Date) -> (i32, u32, u32) {
    (d.year() as i32, d.month() as u32, d.day() as u32)
}
