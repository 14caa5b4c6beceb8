//! `haulmon simulate`: the multibody truck on a generated ISO 8608 road.

mod scenario;

use std::path::PathBuf;

use anyhow::Context as _;
use clap::{Args, ValueEnum};
use haulmon_models::road_profile::RoadClass;

use super::{count_within, within, ConfigFile, List};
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

/// The most time steps a simulation may take (some seconds of the full truck).
const MAX_STEPS: f64 = 1e7;

/// The most harmonic terms summed for a run's road profile (harmonics × samples on its 0.05 m grid):
/// 100,000 harmonics over 10 km, 2e10, took 65 s (found from outside on #37); 2e9 takes some 6 s.
const MAX_PROFILE_TERMS: f64 = 2e9;

/// The most time steps, and profile terms twice over, of a whole `--sweep-payload` (each value is a
/// run): 21 values of 1e7 steps of the full truck took 112 s (found from outside on #37); 5e7 steps take
/// some 27 s.
const MAX_SWEEP_STEPS: f64 = 5e7;

#[derive(Args)]
pub struct SimulateArgs {
    /// The multibody model.
    #[arg(long, value_enum, default_value_t = ModelChoice::Half)]
    model: ModelChoice,
    #[arg(long, default_value = "797F")]
    truck: String,
    #[arg(long, default_value_t = 100.0, value_parser = within(0.0, 200.0))]
    payload_pct: f64,
    /// ISO 8608 class, A to H.
    #[arg(long, value_enum, ignore_case = true, default_value_t = RoadClassArg::D)]
    road_class: RoadClassArg,
    /// km/h, 1 to 100.
    #[arg(long, default_value_t = 57.0, value_parser = within(1.0, 100.0))]
    speed_kmh: f64,
    /// m, 1 to 10,000 (and at most 10 million time steps: length / speed / dt).
    #[arg(long, default_value_t = 100.0, value_parser = within(1.0, 10_000.0))]
    length_m: f64,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Dual-tire interaction weights of the outer and inner rear tire (model dual).
    #[arg(long, default_value_t = 1.0, value_parser = within(0.0, 10.0))]
    alpha: f64,
    #[arg(long, default_value_t = 1.0, value_parser = within(0.0, 10.0))]
    beta: f64,
    /// Payload centre of gravity ahead of / left of the chassis centre, m.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true, value_parser = within(-10.0, 10.0))]
    cg_forward_m: f64,
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true, value_parser = within(-10.0, 10.0))]
    cg_left_m: f64,
    /// Newmark time step, s (1e-5 to 0.01).
    #[arg(long, default_value_t = 5e-4, value_parser = within(1e-5, 0.01))]
    dt: f64,
    #[arg(long, default_value = "seed")]
    road_section: String,
    /// Harmonics of the road profile (1 to 100,000, and at most 2e9 terms: harmonics x length / 0.05 m).
    #[arg(long, default_value_t = 2000, value_parser = count_within(1, 100_000))]
    harmonics: u64,
    /// Write a time series (CSV, every 10 steps) to this file.
    #[arg(long)]
    series: Option<PathBuf>,
    /// Quarter car (model quarter-car): sprung mass, kg (default: the truck's front corner at this payload).
    #[arg(long, value_parser = within(1.0, 1e7))]
    sprung_kg: Option<f64>,
    /// Quarter car: unsprung mass, kg (default: half the front axle and a tire).
    #[arg(long, value_parser = within(1.0, 1e6))]
    unsprung_kg: Option<f64>,
    /// Quarter car: suspension stiffness, N/m (default: the front strut's).
    #[arg(long, value_parser = within(1e3, 1e10))]
    suspension_k: Option<f64>,
    /// Quarter car: suspension damping, N s/m (default: the front strut's).
    #[arg(long, value_parser = within(0.0, 1e9))]
    suspension_c: Option<f64>,
    /// Quarter car: tire stiffness, N/m (default: the truck's tire).
    #[arg(long, value_parser = within(1e3, 1e10))]
    tire_k: Option<f64>,
    /// Quarter car: tire damping, N s/m (default: the truck's tire).
    #[arg(long, value_parser = within(0.0, 1e9))]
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
            harmonics: self.harmonics as usize,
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
        // The integration's length in steps (and its road profile's in samples) is the product of three
        // options: each in range is not enough (10 km at 1 km/h at 1e-5 s is 3.6e9 steps).
        let steps = self.length_m / (self.speed_kmh / 3.6) / self.dt;
        anyhow::ensure!(
            steps <= MAX_STEPS,
            "--length-m / (--speed-kmh / 3.6) / --dt is {steps:.3e} time steps; at most {MAX_STEPS:e}"
        );
        let terms = self.harmonics as f64 * (self.length_m / 0.05);
        anyhow::ensure!(
            terms <= MAX_PROFILE_TERMS,
            "--harmonics × --length-m / 0.05 m is {terms:.3e} terms of the road profile; at most {MAX_PROFILE_TERMS:e}"
        );
        if let Some(List(p)) = &self.sweep_payload {
            anyhow::ensure!(
                p.iter().all(|v| (0.0..=200.0).contains(v)) && p.len() <= super::MAX_SWEEP_VALUES,
                "--sweep-payload: at most {} percentages, each 0 to 200",
                super::MAX_SWEEP_VALUES
            );
            let runs = p.len() as f64;
            anyhow::ensure!(
                steps * runs <= MAX_SWEEP_STEPS && terms * runs <= 2.0 * MAX_PROFILE_TERMS,
                "--sweep-payload of {} values is {:.3e} time steps and {:.3e} profile terms in all; at most {MAX_SWEEP_STEPS:e} and {:e} (fewer values, a shorter --length-m or fewer --harmonics)",
                p.len(),
                steps * runs,
                terms * runs,
                2.0 * MAX_PROFILE_TERMS
            );
        }
        // The series was written over the road, or over the config (#37).
        let outputs: Vec<(String, &std::path::Path)> = [
            super::output("--profile", self.profile.as_deref()),
            super::output("--series", self.series.as_deref()),
        ]
        .into_iter()
        .flatten()
        .collect();
        super::Inputs::default()
            .config(&self.config, &config)
            .refuse_outputs(&outputs)?;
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
