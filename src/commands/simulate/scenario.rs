//! `haulmon simulate`: the multibody truck on a generated ISO 8608 road (docs/MBD.md).

use std::fmt::Write as _;

use serde::Serialize;

use haulmon_core::config::Config;
use haulmon_models::mbd::trucks::{
    self, Loading, QuarterCar, RunSpec, SimResult, Stats, TruckKind,
};
use haulmon_models::road_profile::{generate, ProfileSpec, RoadClass, TwoTracks};

#[derive(Debug, thiserror::Error)]
pub enum SimulateError {
    #[error("truck model `{0}` has no [dynamics.{0}] data (configured: {1})")]
    NoDynamics(String, String),
    #[error("unknown truck model `{0}`")]
    UnknownTruck(String),
    #[error("unknown road section `{0}`")]
    UnknownRoad(String),
    #[error("{0}")]
    Invalid(String),
}

/// Which multibody model runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum ModelChoice {
    /// The seed's 18-DOF half truck.
    Half,
    /// The dual-tire interaction variant.
    Dual,
    /// Bounce, pitch and roll, four struts.
    Full,
    /// The most loaded tire alone (seed 4.3).
    SingleTire,
    /// A front corner as a quarter car (sprung and unsprung mass, suspension, tire), its parameters
    /// from the truck's data unless given.
    QuarterCar,
}

/// Quarter-car parameters given on the command line (absent: the truck's front corner).
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct QuarterCarOverrides {
    pub sprung_kg: Option<f64>,
    pub unsprung_kg: Option<f64>,
    pub suspension_k_n_per_m: Option<f64>,
    pub suspension_c_ns_per_m: Option<f64>,
    pub tire_k_n_per_m: Option<f64>,
    pub tire_c_ns_per_m: Option<f64>,
}

#[derive(Debug, Clone, Serialize)]
pub struct SimulateOptions {
    pub model: ModelChoice,
    pub truck: String,
    pub payload_pct: f64,
    pub road_class: RoadClass,
    pub speed_kmh: f64,
    pub length_m: f64,
    pub seed: u64,
    pub alpha: f64,
    pub beta: f64,
    pub cg_forward_m: f64,
    pub cg_left_m: f64,
    pub dt_s: f64,
    pub road_section: String,
    /// Road grid spacing, m (n_max = 10 cycles/m needs 0.05 m or finer).
    pub dx_m: f64,
    pub harmonics: usize,
    /// Record a time series every this many steps (0: none).
    pub record_every: usize,
    /// The quarter car's parameters (model quarter-car).
    pub quarter_car: QuarterCarOverrides,
}

#[derive(Debug, Clone, Serialize)]
pub struct RoadSummary {
    pub class: String,
    pub g_n0_m3: f64,
    pub track_spacing_m: f64,
    /// RMS height of the left track as generated, m.
    pub rms_m: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct SimReport {
    pub options: SimulateOptions,
    pub road: RoadSummary,
    /// Maximum static tire load at rated payload (seed eq 5.20), kN.
    pub rated_static_tire_load_kn: f64,
    /// Largest tire force over the largest rated static tire load (the seed's DFC convention, eq 3.80).
    pub dfc_vs_rated: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub result: Option<SimResult>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub single_tire_dfc: Option<Stats>,
    /// The quarter car that ran (model quarter-car).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub quarter_car: Option<QuarterCar>,
}

pub fn simulate(config: &Config, o: &SimulateOptions) -> Result<SimReport, SimulateError> {
    let truck = config
        .truck_models
        .get(&o.truck)
        .ok_or_else(|| SimulateError::UnknownTruck(o.truck.clone()))?;
    let dynamics = config.dynamics.get(&o.truck).ok_or_else(|| {
        SimulateError::NoDynamics(
            o.truck.clone(),
            config
                .dynamics
                .keys()
                .cloned()
                .collect::<Vec<_>>()
                .join(", "),
        )
    })?;
    let road = config
        .road_sections
        .get(&o.road_section)
        .ok_or_else(|| SimulateError::UnknownRoad(o.road_section.clone()))?;
    let class = o.road_class;
    for (what, v) in [
        ("speed", o.speed_kmh),
        ("length", o.length_m),
        ("time step", o.dt_s),
        ("road grid", o.dx_m),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(SimulateError::Invalid(format!("{what} must be positive")));
        }
    }
    if !(0.0..=200.0).contains(&o.payload_pct) {
        return Err(SimulateError::Invalid(
            "payload must be 0 to 200 % of rated".into(),
        ));
    }
    let (spec, tracks) = road_of(o, dynamics);
    let rms =
        (tracks.left_m.iter().map(|v| v * v).sum::<f64>() / tracks.left_m.len() as f64).sqrt();
    let speed = o.speed_kmh / 3.6;
    let rated_static_n = trucks::max_static_tire_load_n(truck);
    let road_summary = RoadSummary {
        class: class.letter(),
        g_n0_m3: spec.g_n0_m3,
        track_spacing_m: spec.track_spacing_m,
        rms_m: rms,
    };
    if o.model == ModelChoice::SingleTire {
        let (_, dfc) = trucks::single_tire(truck, dynamics, &tracks, o.payload_pct / 100.0, speed);
        let static_now = rated_static_n
            * (truck.gmw_t - truck.rated_payload_t * (1.0 - o.payload_pct / 100.0))
            / truck.gmw_t;
        return Ok(SimReport {
            options: o.clone(),
            road: road_summary,
            rated_static_tire_load_kn: rated_static_n / 1000.0,
            dfc_vs_rated: dfc.max * static_now / rated_static_n,
            result: None,
            single_tire_dfc: Some(dfc),
            quarter_car: None,
        });
    }
    let quarter_car = (o.model == ModelChoice::QuarterCar).then(|| {
        let mut q = QuarterCar::front_corner(truck, dynamics, o.payload_pct / 100.0);
        let g = &o.quarter_car;
        for (value, given) in [
            (&mut q.sprung_kg, g.sprung_kg),
            (&mut q.unsprung_kg, g.unsprung_kg),
            (&mut q.suspension_k_n_per_m, g.suspension_k_n_per_m),
            (&mut q.suspension_c_ns_per_m, g.suspension_c_ns_per_m),
            (&mut q.tire_k_n_per_m, g.tire_k_n_per_m),
            (&mut q.tire_c_ns_per_m, g.tire_c_ns_per_m),
        ] {
            if let Some(v) = given {
                *value = v;
            }
        }
        q
    });
    if let Some(q) = &quarter_car {
        let masses_and_springs = [
            q.sprung_kg,
            q.unsprung_kg,
            q.suspension_k_n_per_m,
            q.tire_k_n_per_m,
        ];
        let valid = masses_and_springs.iter().all(|v| v.is_finite() && *v > 0.0)
            && q.suspension_c_ns_per_m >= 0.0
            && q.tire_c_ns_per_m >= 0.0;
        if !valid {
            return Err(SimulateError::Invalid(
                "quarter car: masses and stiffnesses must be positive, dampings zero or more"
                    .into(),
            ));
        }
    }
    let kind = match o.model {
        ModelChoice::Half => TruckKind::Half,
        ModelChoice::Dual => TruckKind::Dual {
            alpha: o.alpha,
            beta: o.beta,
        },
        _ => TruckKind::Full,
    };
    let loading = Loading {
        payload_fraction: o.payload_pct / 100.0,
        cg_forward_m: o.cg_forward_m,
        cg_left_m: o.cg_left_m,
    };
    let model = match &quarter_car {
        Some(q) => q.model(),
        None => trucks::build(kind, truck, dynamics, road, &loading),
    };
    let result = trucks::run(
        &model,
        &tracks,
        &RunSpec {
            speed_mps: speed,
            dt_s: o.dt_s,
            record_every: o.record_every,
            stats: true,
        },
    );
    // The half models carry half the truck on one side: their tires are full tires.
    let max_force = result
        .tire_force_kn
        .iter()
        .map(|s| s.stats.max)
        .fold(0.0, f64::max);
    Ok(SimReport {
        options: o.clone(),
        road: road_summary,
        rated_static_tire_load_kn: rated_static_n / 1000.0,
        dfc_vs_rated: max_force * 1000.0 / rated_static_n,
        result: Some(result),
        single_tire_dfc: None,
        quarter_car,
    })
}

/// The road a run drives: the ISO 8608 tracks of the options' class and seed, long enough for the rear axle
/// to cover `length_m`, with the truck's rear track as their spacing.
fn road_of(o: &SimulateOptions, dynamics: &trucks::TruckDynamics) -> (ProfileSpec, TwoTracks) {
    let mut spec = ProfileSpec::iso(o.road_class, dynamics.rear_track_m);
    spec.harmonics = o.harmonics.max(1);
    let tracks = generate(
        &spec,
        o.length_m + dynamics.wheelbase_m + 1.0,
        o.dx_m,
        o.seed,
    );
    (spec, tracks)
}

/// The road of these options as CSV: `x_m,left_m,right_m` (distance along the road, the two tracks'
/// heights), every grid point, heights in the shortest form that reads back exactly.
pub fn profile_csv(config: &Config, o: &SimulateOptions) -> Result<String, SimulateError> {
    let dynamics = config
        .dynamics
        .get(&o.truck)
        .ok_or_else(|| SimulateError::UnknownTruck(o.truck.clone()))?;
    let (_, t) = road_of(o, dynamics);
    let mut s = String::with_capacity(40 * t.left_m.len() + 20);
    s.push_str("x_m,left_m,right_m\n");
    for (k, (l, r)) in t.left_m.iter().zip(&t.right_m).enumerate() {
        let _ = writeln!(s, "{:.3},{l},{r}", k as f64 * t.dx_m);
    }
    Ok(s)
}

/// One row of the payload sweep (seed Table 4.8 design).
#[derive(Debug, Clone, Serialize)]
pub struct SweepRow {
    pub payload_pct: f64,
    pub payload_t: f64,
    /// Largest tire force / rated static tire load.
    pub dfc_max: f64,
    /// 95th percentile of the most loaded tire's force / rated static tire load.
    pub dfc_p95: f64,
    pub max_tire_force_kn: f64,
    pub airborne_pct: f64,
}

pub fn sweep(
    config: &Config,
    base: &SimulateOptions,
    payloads_pct: &[f64],
) -> Result<Vec<SweepRow>, SimulateError> {
    let rated_t = config
        .truck_models
        .get(&base.truck)
        .ok_or_else(|| SimulateError::UnknownTruck(base.truck.clone()))?
        .rated_payload_t;
    payloads_pct
        .iter()
        .map(|&pct| {
            let mut o = base.clone();
            o.payload_pct = pct;
            o.record_every = 0;
            let r = simulate(config, &o)?;
            let rated = r.rated_static_tire_load_kn;
            let (dfc_p95, max_force, airborne) = match &r.result {
                Some(res) => {
                    let most = res
                        .tire_force_kn
                        .iter()
                        .max_by(|a, b| a.stats.mean.total_cmp(&b.stats.mean))
                        .map_or(0.0, |s| s.stats.p95);
                    let max_force = res
                        .tire_force_kn
                        .iter()
                        .map(|s| s.stats.max)
                        .fold(0.0, f64::max);
                    let air = res.airborne_share.iter().copied().fold(0.0, f64::max);
                    (most / rated, max_force, air * 100.0)
                }
                None => {
                    let s = r.single_tire_dfc.unwrap_or_default();
                    (
                        s.p95 * r.dfc_vs_rated / s.max.max(1e-12),
                        r.dfc_vs_rated * rated,
                        0.0,
                    )
                }
            };
            Ok(SweepRow {
                payload_pct: pct,
                payload_t: pct / 100.0 * rated_t,
                dfc_max: r.dfc_vs_rated,
                dfc_p95,
                max_tire_force_kn: max_force,
                airborne_pct: airborne,
            })
        })
        .collect()
}

pub fn sweep_table(rows: &[SweepRow]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:>8} {:>10} {:>9} {:>9} {:>14} {:>10}",
        "payload", "payload t", "DFC max", "DFC p95", "max force kN", "airborne"
    );
    for r in rows {
        let _ = writeln!(
            s,
            "{:>7.0}% {:>10.0} {:>9.3} {:>9.3} {:>14.1} {:>9.2}%",
            r.payload_pct, r.payload_t, r.dfc_max, r.dfc_p95, r.max_tire_force_kn, r.airborne_pct
        );
    }
    s.push_str("(DFC = tire force / rated maximum static tire load, seed eqs 3.80 and 5.20)\n");
    s
}

impl SimReport {
    pub fn human(&self) -> String {
        let o = &self.options;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "{:?} model, CAT {} at {:.0} % payload, class {} road (G(n0) = {:.0}e-6 m^3, RMS {:.1} mm), {:.1} km/h over {:.0} m, seed {}",
            o.model, o.truck, o.payload_pct, self.road.class, self.road.g_n0_m3 * 1e6, self.road.rms_m * 1000.0,
            o.speed_kmh, o.length_m, o.seed
        );
        let _ = writeln!(
            s,
            "rated max static tire load {:.2} kN; DFC (max force / rated static) {:.3}",
            self.rated_static_tire_load_kn, self.dfc_vs_rated
        );
        if let Some(d) = &self.single_tire_dfc {
            let _ = writeln!(
                s,
                "single tire DFC: max {:.3}  mean {:.3}  RMS {:.3}  p95 {:.3}",
                d.max, d.mean, d.rms, d.p95
            );
            return s;
        }
        let Some(r) = &self.result else { return s };
        let _ = writeln!(
            s,
            "{} DOFs, {} steps of {} s, {} contact changes",
            r.dofs, r.steps, o.dt_s, r.contact_changes
        );
        let _ = writeln!(
            s,
            "\n{:<10} {:>10} {:>10} {:>10} {:>10} {:>10} {:>8} {:>8} {:>9}",
            "tire",
            "static kN",
            "max kN",
            "mean kN",
            "RMS kN",
            "p95 kN",
            "DFC max",
            "DFC p95",
            "airborne"
        );
        for (i, t) in r.tire_force_kn.iter().enumerate() {
            let _ = writeln!(
                s,
                "{:<10} {:>10.1} {:>10.1} {:>10.1} {:>10.1} {:>10.1} {:>8.3} {:>8.3} {:>8.2}%",
                t.name,
                r.static_tire_load_kn[i],
                t.stats.max,
                t.stats.mean,
                t.stats.rms,
                t.stats.p95,
                r.dfc[i].stats.max,
                r.dfc[i].stats.p95,
                r.airborne_share[i] * 100.0
            );
        }
        let _ = writeln!(
            s,
            "\n{:<10} {:>10} {:>10} {:>12} {:>12}",
            "strut", "max kN", "mean kN", "max kPa", "mean kPa"
        );
        for (f, p) in r.strut_force_kn.iter().zip(&r.strut_pressure_kpa) {
            let _ = writeln!(
                s,
                "{:<10} {:>10.1} {:>10.1} {:>12.0} {:>12.0}",
                f.name, f.stats.max, f.stats.mean, p.stats.max, p.stats.mean
            );
        }
        for t in &r.torsion_kpa {
            let _ = writeln!(
                s,
                "{:<6} max {:>8.0}  min {:>8.0}  mean {:>8.0} kPa",
                t.name, t.stats.max, t.stats.min, t.stats.mean
            );
        }
        s
    }

    /// The recorded series as CSV: time, tire forces, strut forces (kN).
    pub fn series_csv(&self) -> Option<String> {
        let r = self.result.as_ref()?;
        let se = r.series.as_ref()?;
        let mut out = String::from("time_s");
        for t in &r.tire_force_kn {
            out += &format!(",tire_{}_kn", t.name);
        }
        for t in &r.strut_force_kn {
            out += &format!(",strut_{}_kn", t.name);
        }
        out.push('\n');
        for (k, t) in se.time_s.iter().enumerate() {
            out += &format!("{t:.5}");
            for col in se.tire_force_kn.iter().chain(&se.strut_force_kn) {
                out += &format!(",{:.3}", col[k]);
            }
            out.push('\n');
        }
        Some(out)
    }
}
