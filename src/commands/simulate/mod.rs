//! `haulmon simulate`: the multibody truck on a generated ISO 8608 road.

mod scenario;

use std::path::PathBuf;

use anyhow::Context as _;
use clap::{Args, ValueEnum};
use haulmon_models::road_profile::RoadClass;

use super::{ConfigFile, List};
use scenario::{ModelChoice, QuarterCarOverrides, SimulateOptions};

/// An ISO 8608 class on the command line (either case).
#[derive(Clone, Copy, ValueEnum)]
#[value(rename_all = "UPPER")]
enum RoadClassArg {
    A,
    B,
    C,
    D,
    E,
    F,
    G,
    H,
}

impl From<RoadClassArg> for RoadClass {
    fn from(c: RoadClassArg) -> RoadClass {
        match c {
            RoadClassArg::A => RoadClass::A,
            RoadClassArg::B => RoadClass::B,
            RoadClassArg::C => RoadClass::C,
            RoadClassArg::D => RoadClass::D,
            RoadClassArg::E => RoadClass::E,
            RoadClassArg::F => RoadClass::F,
            RoadClassArg::G => RoadClass::G,
            RoadClassArg::H => RoadClass::H,
        }
    }
}

#[derive(Args)]
pub struct SimulateArgs {
    /// The multibody model.
    #[arg(long, value_enum, default_value_t = ModelChoice::Half)]
    model: ModelChoice,
    #[arg(long, default_value = "797F")]
    truck: String,
    #[arg(long, default_value_t = 100.0)]
    payload_pct: f64,
    /// ISO 8608 class, A to H.
    #[arg(long, value_enum, ignore_case = true, default_value_t = RoadClassArg::D)]
    road_class: RoadClassArg,
    #[arg(long, default_value_t = 57.0)]
    speed_kmh: f64,
    #[arg(long, default_value_t = 100.0)]
    length_m: f64,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Dual-tire interaction weights of the outer and inner rear tire (model dual).
    #[arg(long, default_value_t = 1.0)]
    alpha: f64,
    #[arg(long, default_value_t = 1.0)]
    beta: f64,
    /// Payload centre of gravity ahead of / left of the chassis centre, m.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    cg_forward_m: f64,
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    cg_left_m: f64,
    /// Newmark time step, s.
    #[arg(long, default_value_t = 5e-4)]
    dt: f64,
    #[arg(long, default_value = "seed")]
    road_section: String,
    /// Harmonics of the road profile.
    #[arg(long, default_value_t = 2000)]
    harmonics: usize,
    /// Write a time series (CSV, every 10 steps) to this file.
    #[arg(long)]
    series: Option<PathBuf>,
    /// Quarter car (model quarter-car): sprung mass, kg (default: the truck's front corner at this payload).
    #[arg(long)]
    sprung_kg: Option<f64>,
    /// Quarter car: unsprung mass, kg (default: half the front axle and a tire).
    #[arg(long)]
    unsprung_kg: Option<f64>,
    /// Quarter car: suspension stiffness, N/m (default: the front strut's).
    #[arg(long)]
    suspension_k: Option<f64>,
    /// Quarter car: suspension damping, N s/m (default: the front strut's).
    #[arg(long)]
    suspension_c: Option<f64>,
    /// Quarter car: tire stiffness, N/m (default: the truck's tire).
    #[arg(long)]
    tire_k: Option<f64>,
    /// Quarter car: tire damping, N s/m (default: the truck's tire).
    #[arg(long)]
    tire_c: Option<f64>,
    /// Write the generated road to this file (CSV: x_m, left_m, right_m on the 0.05 m grid).
    #[arg(long)]
    profile: Option<PathBuf>,
    /// Comma-separated payload percentages: print the sweep table instead (seed Table 4.8: 0,80,...,120).
    #[arg(long)]
    sweep_payload: Option<List<f64>>,
    #[command(flatten)]
    config: ConfigFile,
    #[arg(long)]
    json: bool,
}

impl SimulateArgs {
    pub fn run(self) -> anyhow::Result<()> {
        let config = self.config.load()?;
        let opts = SimulateOptions {
            model: self.model,
            truck: self.truck,
            payload_pct: self.payload_pct,
            road_class: self.road_class.into(),
            speed_kmh: self.speed_kmh,
            length_m: self.length_m,
            seed: self.seed,
            alpha: self.alpha,
            beta: self.beta,
            cg_forward_m: self.cg_forward_m,
            cg_left_m: self.cg_left_m,
            dt_s: self.dt,
            road_section: self.road_section,
            dx_m: 0.05,
            harmonics: self.harmonics,
            record_every: if self.series.is_some() { 10 } else { 0 },
            quarter_car: QuarterCarOverrides {
                sprung_kg: self.sprung_kg,
                unsprung_kg: self.unsprung_kg,
                suspension_k_n_per_m: self.suspension_k,
                suspension_c_ns_per_m: self.suspension_c,
                tire_k_n_per_m: self.tire_k,
                tire_c_ns_per_m: self.tire_c,
            },
        };
        anyhow::ensure!(
            self.model == ModelChoice::QuarterCar
                || [
                    self.sprung_kg,
                    self.unsprung_kg,
                    self.suspension_k,
                    self.suspension_c,
                    self.tire_k,
                    self.tire_c
                ]
                .iter()
                .all(Option::is_none),
            "--sprung-kg, --unsprung-kg, --suspension-k/-c and --tire-k/-c are the quarter car's (--model quarter-car)"
        );
        // The road is written once the run has checked the options.
        let write_profile = |opts: &SimulateOptions| -> anyhow::Result<()> {
            if let Some(path) = &self.profile {
                std::fs::write(path, scenario::profile_csv(&config, opts)?)
                    .with_context(|| format!("cannot write {}", path.display()))?;
            }
            Ok(())
        };
        if let Some(List(pcts)) = &self.sweep_payload {
            let rows = scenario::sweep(&config, &opts, pcts)?;
            write_profile(&opts)?;
            if self.json {
                say!("{}\n", serde_json::to_string_pretty(&rows)?)?;
            } else {
                say!("{}", scenario::sweep_table(&rows))?;
            }
            return Ok(());
        }
        let report = scenario::simulate(&config, &opts)?;
        write_profile(&opts)?;
        if let Some(path) = &self.series {
            let csv = report
                .series_csv()
                .context("this model records no time series")?;
            std::fs::write(path, csv)
                .with_context(|| format!("cannot write {}", path.display()))?;
        }
        if self.json {
            say!("{}\n", serde_json::to_string_pretty(&report)?)?;
        } else {
            say!("{}", report.human())?;
        }
        Ok(())
    }
}
