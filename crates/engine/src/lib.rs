//! The analysis engine: analyzers (pure state machines over samples), the sinks that write their
//! results (alerts, rejected rows, summary, MCAP recording), segment reports, grading work orders, and
//! replay's wiring of ingest → analyzers → sinks (docs/ARCHITECTURE.md).

pub mod analyze;
pub mod calibration_cache;
pub mod engine;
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
}
