//! Rack, pitch and roll against the +/-8,500 kPa limit (seed 4.11, 6.3): located exceedance events and the
//! per-truck time spent beyond the limit.

use haulmon_core::snapshot::{load_exactly, Reader, Snap, SnapError};
use serde::Serialize;

use super::event::{Detail, Event, EventKind, Severity};
use super::exceedance::{Exceedance, Excursion, Limits};
use super::Derived;
use haulmon_core::config::Thresholds;
use haulmon_core::sample::{StrutSample, TorsionMetric};

#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct MetricStats {
    pub events: u64,
    /// Time with |value| at or above the limit: each exceeding sample counts until the truck's next sample
    /// (gaps longer than `max_sample_gap_s` count nothing).
    pub time_above_s: f64,
    /// Signed value of the largest |value| seen.
    pub max_abs_kpa: f64,
}

#[derive(Debug, Clone, Default)]
struct TruckState {
    detectors: [Exceedance; 3],
    stats: [MetricStats; 3],
    prev_ms: Option<i64>,
    prev_above: [bool; 3],
}

pub struct TorsionAnalyzer {
    limits: Limits,
    threshold: f64,
    critical_factor: f64,
    trucks: Vec<TruckState>,
}

impl TorsionAnalyzer {
    pub fn new(t: &Thresholds, n_trucks: usize) -> Self {
        TorsionAnalyzer {
            limits: Limits {
                on: t.torsion_kpa,
                off: t.torsion_release_kpa,
                min_duration_ms: (t.min_event_duration_s * 1000.0).round() as i64,
                max_gap_ms: (t.max_sample_gap_s * 1000.0).round() as i64,
            },
            threshold: t.torsion_kpa,
            critical_factor: t.critical_factor,
            trucks: vec![TruckState::default(); n_trucks],
        }
    }

    pub fn feed(&mut self, batch: &[StrutSample], derived: &[Derived], events: &mut Vec<Event>) {
        for (s, d) in batch.iter().zip(derived) {
            let st = &mut self.trucks[s.truck as usize];
            let dt_ms = st.prev_ms.map(|p| s.time_ms - p);
            for (m, metric) in TorsionMetric::ALL.into_iter().enumerate() {
                let v = d.torsion.get(metric);
                if let Some(dt) = dt_ms {
                    if st.prev_above[m] && dt <= self.limits.max_gap_ms {
                        st.stats[m].time_above_s += dt as f64 / 1000.0;
                    }
                }
                st.prev_above[m] = (v as f64).abs() >= self.threshold;
                if (v as f64).abs() > st.stats[m].max_abs_kpa.abs() {
                    st.stats[m].max_abs_kpa = v as f64;
                }
                if let Some(x) = st.detectors[m].update(&self.limits, s, v, 0) {
                    st.stats[m].events += 1;
                    events.push(event(
                        self.threshold,
                        self.critical_factor,
                        metric,
                        s.truck,
                        &x,
                        Some(s.time_ms),
                    ));
                }
            }
            st.prev_ms = Some(s.time_ms);
        }
    }

    /// Close the open events of the trucks `only` picks.
    pub fn finish(&mut self, only: &dyn Fn(u32) -> bool, events: &mut Vec<Event>) {
        for truck in (0..self.trucks.len()).filter(|&t| only(t as u32)) {
            for (m, metric) in TorsionMetric::ALL.into_iter().enumerate() {
                if let Some(x) = self.trucks[truck].detectors[m].close(&self.limits) {
                    self.trucks[truck].stats[m].events += 1;
                    events.push(event(
                        self.threshold,
                        self.critical_factor,
                        metric,
                        truck as u32,
                        &x,
                        None,
                    ));
                }
            }
        }
    }

    /// Per-metric statistics of a truck, in rack, pitch, roll order.
    pub fn stats(&self, truck: u32) -> &[MetricStats; 3] {
        &self.trucks[truck as usize].stats
    }
}

fn event(
    threshold: f64,
    critical_factor: f64,
    metric: TorsionMetric,
    truck: u32,
    x: &Excursion,
    closed_ms: Option<i64>,
) -> Event {
    {
        let kind = match metric {
            TorsionMetric::Rack => EventKind::Rack,
            TorsionMetric::Pitch => EventKind::Pitch,
            TorsionMetric::Roll => EventKind::Roll,
        };
        Event {
            kind,
            severity: Severity::grade(x.peak as f64, threshold, critical_factor),
            truck,
            start_ms: x.start_ms,
            end_ms: x.last_ms,
            closed_ms,
            samples: x.samples,
            peak: x.peak as f64,
            peak_ms: x.peak_ms,
            threshold,
            unit: "kPa",
            position: x.peak_position,
            load: x.load,
            payload_t: x.peak_payload_t as f64,
            detail: Detail::None,
        }
    }
}

haulmon_core::snapshot_fields!(MetricStats {
    events,
    time_above_s,
    max_abs_kpa,
});
haulmon_core::snapshot_fields!(TruckState {
    detectors,
    stats,
    prev_ms,
    prev_above,
});

impl TorsionAnalyzer {
    /// The per-truck state, for a snapshot (the limits come from the config).
    pub fn save_state(&self, out: &mut Vec<u8>) {
        Snap::save(&self.trucks, out);
    }

    pub fn load_state(&mut self, r: &mut Reader<'_>) -> Result<(), SnapError> {
        self.trucks = load_exactly(r, self.trucks.len(), "torsion trucks")?;
        Ok(())
    }
}
