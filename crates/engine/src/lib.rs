//! The analysis engine: analyzers (pure state machines over samples), the sinks that write their
//! results (alerts, rejected rows, summary, MCAP recording), segment reports, grading work orders, and
//! replay's wiring of ingest → analyzers → sinks (docs/ARCHITECTURE.md).

pub mod analyze;
pub mod calibration_cache;
pub mod durable;
pub mod engine;
pub mod incident_store;
pub mod incidents;
pub mod learn;
pub mod orders;
pub mod pipeline;
pub mod sink;

#[cfg(test)]
pub(crate) mod testutil {
    use haulmon_core::sample::{LoadState, PositionKind, StrutSample};

    /// A plain empty-truck sample at `t_ms` for unit tests.
    pub fn sample(truck: u32, t_ms: i64) -> StrutSample {
        StrutSample {
            time_ms: t_ms,
            service_hours_h: 10_000.0,
            pos_a: f64::NAN,
            pos_b: f64::NAN,
            pos_c: f64::NAN,
            strut_kpa: [2500.0; 4],
            speed_mps: 10.0,
            payload_t: 0.0,
            truck,
            gear: 3,
            load_state: LoadState::Empty as u8,
            position_kind: PositionKind::None as u8,
            _reserved: 0,
        }
    }

    /// The multibody full truck of `model` (default config) at rest at `payload_fraction`: the strut
    /// pressures it reads (kPa, LF RF LR RR) and its tire loads (kN, lf rf, then the rear dual sets), from
    /// the model's own static equilibrium.
    pub fn static_full_truck(model: &str, payload_fraction: f64) -> ([f32; 4], Vec<f64>) {
        use haulmon_models::mbd::trucks::{build, Loading, TruckKind};
        use haulmon_models::mbd::Role;
        let c = haulmon_core::config::Config::default();
        let m = build(
            TruckKind::Full,
            &c.truck_models[model],
            &c.dynamics[model],
            &c.road_sections["seed"],
            &Loading {
                payload_fraction,
                cg_forward_m: 0.0,
                cg_left_m: 0.0,
            },
        );
        let z: Vec<f64> = m
            .static_state(&vec![0.0; m.inputs.len()])
            .expect("the full truck has a static state")
            .iter()
            .copied()
            .collect();
        let (v, u) = (vec![0.0; m.n()], vec![0.0; m.inputs.len()]);
        let force_n = |role: Role| {
            let e = m.elements.iter().find(|e| e.role == role).expect("element");
            m.element_force(e, &z, &v, &u, &u)
        };
        let kpa = std::array::from_fn(|k| {
            (force_n(Role::Strut(k)) / 1000.0 / m.strut_areas_m2[k]) as f32
        });
        let tires = (0..m.tire_names.len())
            .map(|k| force_n(Role::Tire(k)) / 1000.0)
            .collect();
        (kpa, tires)
    }
}
