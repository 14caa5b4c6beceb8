//! haulmon: haul truck health and haul road monitoring from VIMS strut-pressure telemetry.
//!
//! The library holds everything; `main.rs` only parses arguments. Data flows
//! ingest ([`ingest`]) → analyzers ([`analyze`]) → sinks ([`sink`]), wired by [`pipeline`].
//! See docs/ARCHITECTURE.md.

pub mod analyze;
pub mod config;
pub mod fit;
pub mod fleet;
pub mod gen_log;
pub mod ingest;
pub mod live;
pub mod models;
pub mod orders;
pub mod pipeline;
pub mod road;
pub mod sample;
pub mod serve;
pub mod simulate;
pub mod sink;
pub mod synth;

#[cfg(test)]
pub(crate) mod testutil {
    use crate::sample::{LoadState, PositionKind, StrutSample};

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
