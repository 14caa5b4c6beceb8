//! Rough road: the dynamic part of each strut pressure against 3,447 kPa (500 psi; seed 4.8.2.2, ERRATA 10).
//!
//! A loaded 793 sits near 8,000 kPa, so the seed's "strut pressure >= 500 psi indicates a rough road" only
//! makes sense for the deviation from the static level. The static level is estimated per truck, load state
//! and strut by an exponentially weighted running mean with time constant `baseline_time_constant_s`,
//! weighted by the time between samples so that it does not depend on speed; it is updated after each
//! sample is judged, and events start only once the baseline has seen `baseline_warmup_samples` samples.

use haulmon_core::snapshot::{load_exactly, Reader, Snap, SnapError};
use serde::Serialize;

use super::event::{Detail, Event, EventKind, Severity};
use super::exceedance::{Exceedance, Excursion, Limits};
use super::Derived;
use haulmon_core::config::Thresholds;
use haulmon_core::sample::{StrutSample, STRUTS};

#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct RoughRoadStats {
    pub events: u64,
    /// Samples judged (baseline warmed up).
    pub judged_samples: u64,
    /// Share of judged samples whose largest |dynamic pressure| is at or below the smooth-road level.
    pub smooth_share: Option<f64>,
    /// Largest |dynamic strut pressure| seen, signed, kPa.
    pub max_dynamic_kpa: f64,
    #[serde(skip)]
    smooth_samples: u64,
}

#[derive(Debug, Clone, Default)]
struct Baseline {
    mean_kpa: [f64; 4],
    samples: u32,
    last_ms: i64,
}

#[derive(Debug, Clone, Default)]
struct TruckState {
    baselines: [Baseline; 2],
    detector: Exceedance,
    stats: RoughRoadStats,
}

pub struct RoughRoadAnalyzer {
    limits: Limits,
    threshold: f64,
    smooth_kpa: f64,
    warmup: u32,
    critical_factor: f64,
    trucks: Vec<TruckState>,
    alphas: AlphaTable,
}

/// The baseline's weight `alpha = 1 - exp(-dt / tau)` per whole-millisecond `dt`, each computed once on
/// first use. Samples come every couple of seconds, so the same few thousand `dt` values recur; a lookup
/// replaces a division and an `exp` per sample, with the very same value.
struct AlphaTable {
    tau_ms: f64,
    /// Index: dt in ms; 0.0 until computed. Zeroed memory is mapped lazily, so only the pages of the `dt`
    /// values that occur are ever touched. (The one weight that is itself 0, at dt = 0, is just recomputed.)
    by_ms: Vec<f64>,
}

impl AlphaTable {
    /// dt up to a minute is tabled (480 KiB of address space); longer gaps are computed.
    const MAX_MS: usize = 60_000;

    fn new(tau_ms: f64) -> AlphaTable {
        AlphaTable {
            tau_ms,
            by_ms: vec![0.0; Self::MAX_MS],
        }
    }

    fn compute(tau_ms: f64, dt_ms: i64) -> f64 {
        1.0 - (-(dt_ms as f64) / tau_ms).exp()
    }

    #[inline]
    fn alpha(&mut self, dt_ms: i64) -> f64 {
        let Some(slot) = usize::try_from(dt_ms)
            .ok()
            .and_then(|i| self.by_ms.get_mut(i))
        else {
            return Self::compute(self.tau_ms, dt_ms);
        };
        if *slot == 0.0 {
            *slot = Self::compute(self.tau_ms, dt_ms);
        }
        *slot
    }
}

impl RoughRoadAnalyzer {
    pub fn new(t: &Thresholds, n_trucks: usize) -> Self {
        RoughRoadAnalyzer {
            limits: Limits {
                on: t.rough_road_dynamic_kpa,
                off: t.rough_road_release_kpa,
                min_duration_ms: (t.min_event_duration_s * 1000.0).round() as i64,
                max_gap_ms: (t.max_sample_gap_s * 1000.0).round() as i64,
            },
            threshold: t.rough_road_dynamic_kpa,
            smooth_kpa: t.smooth_road_dynamic_kpa,
            warmup: t.baseline_warmup_samples,
            critical_factor: t.critical_factor,
            trucks: vec![TruckState::default(); n_trucks],
            alphas: AlphaTable::new(t.baseline_time_constant_s * 1000.0),
        }
    }

    /// Judge each sample, fill `derived[i].dynamic_kpa`, and update the baselines.
    pub fn feed(
        &mut self,
        batch: &[StrutSample],
        derived: &mut [Derived],
        events: &mut Vec<Event>,
    ) {
        for (s, d) in batch.iter().zip(derived.iter_mut()) {
            let st = &mut self.trucks[s.truck as usize];
            let b = &mut st.baselines[s.load().index()];
            if b.samples >= self.warmup && b.samples > 0 {
                let mut peak = 0f32;
                let mut peak_strut = 0u8;
                for k in 0..4 {
                    let dynamic = (s.strut_kpa[k] as f64 - b.mean_kpa[k]) as f32;
                    d.dynamic_kpa[k] = dynamic;
                    // Selects, not branches: which strut swings most is as good as random.
                    let larger = dynamic.abs() > peak.abs();
                    peak = if larger { dynamic } else { peak };
                    peak_strut = if larger { k as u8 } else { peak_strut };
                }
                st.stats.judged_samples += 1;
                st.stats.smooth_samples += ((peak as f64).abs() <= self.smooth_kpa) as u64;
                if (peak as f64).abs() > st.stats.max_dynamic_kpa.abs() {
                    st.stats.max_dynamic_kpa = peak as f64;
                }
                if let Some(x) = st.detector.update(&self.limits, s, peak, peak_strut) {
                    st.stats.events += 1;
                    events.push(event(
                        self.threshold,
                        self.critical_factor,
                        s.truck,
                        &x,
                        Some(s.time_ms),
                    ));
                }
            }
            // Update the baseline with this sample: alpha = 1 - exp(-dt / tau).
            if b.samples == 0 {
                for k in 0..4 {
                    b.mean_kpa[k] = s.strut_kpa[k] as f64;
                }
            } else {
                let alpha = self.alphas.alpha((s.time_ms - b.last_ms).max(0));
                for k in 0..4 {
                    b.mean_kpa[k] += alpha * (s.strut_kpa[k] as f64 - b.mean_kpa[k]);
                }
            }
            b.samples = b.samples.saturating_add(1);
            b.last_ms = s.time_ms;
        }
    }

    /// Close the open events of the trucks `only` picks.
    pub fn finish(&mut self, only: &dyn Fn(u32) -> bool, events: &mut Vec<Event>) {
        for (truck, st) in self.trucks.iter_mut().enumerate() {
            if !only(truck as u32) {
                continue;
            }
            if let Some(x) = st.detector.close(&self.limits) {
                st.stats.events += 1;
                events.push(event(
                    self.threshold,
                    self.critical_factor,
                    truck as u32,
                    &x,
                    None,
                ));
            }
        }
    }

    pub fn stats(&self, truck: u32) -> RoughRoadStats {
        let mut s = self.trucks[truck as usize].stats;
        s.smooth_share =
            (s.judged_samples > 0).then(|| s.smooth_samples as f64 / s.judged_samples as f64);
        s
    }
}

fn event(
    threshold: f64,
    critical_factor: f64,
    truck: u32,
    x: &Excursion,
    closed_ms: Option<i64>,
) -> Event {
    Event {
        kind: EventKind::RoughRoad,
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
        detail: Detail::Strut {
            strut: STRUTS[x.peak_tag as usize],
        },
    }
}

haulmon_core::snapshot_fields!(RoughRoadStats {
    events,
    judged_samples,
    smooth_share,
    max_dynamic_kpa,
    smooth_samples,
});
haulmon_core::snapshot_fields!(Baseline {
    mean_kpa,
    samples,
    last_ms,
});
haulmon_core::snapshot_fields!(TruckState {
    baselines,
    detector,
    stats,
});

impl RoughRoadAnalyzer {
    /// The per-truck state, for a snapshot (the weight table is a cache, rebuilt on use).
    pub fn save_state(&self, out: &mut Vec<u8>) {
        Snap::save(&self.trucks, out);
    }

    pub fn load_state(&mut self, r: &mut Reader<'_>) -> Result<(), SnapError> {
        self.trucks = load_exactly(r, self.trucks.len(), "rough-road trucks")?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::sample;
    use haulmon_core::config::Config;

    #[test]
    fn a_bump_on_a_steady_baseline_is_one_event_on_the_right_strut() {
        let c = Config::default();
        let mut a = RoughRoadAnalyzer::new(&c.thresholds, 1);
        let mut batch = Vec::new();
        for i in 0..200 {
            let mut s = sample(0, i * 500);
            if (100..104).contains(&i) {
                s.strut_kpa[2] += 4000.0; // LR
            }
            batch.push(s);
        }
        let mut derived: Vec<Derived> = batch
            .iter()
            .map(|s| Derived::of(s, &c.truck_models["793C"]))
            .collect();
        let mut events = Vec::new();
        a.feed(&batch, &mut derived, &mut events);
        a.finish(&|_| true, &mut events);
        assert_eq!(events.len(), 1, "{events:?}");
        assert_eq!(events[0].detail, Detail::Strut { strut: "lr" });
        assert_eq!(events[0].start_ms, 100 * 500);
        // The baseline follows slowly (tau 30 s), so the dynamic part stays near 4,000 kPa.
        assert!(
            events[0].peak > 3900.0 && events[0].peak <= 4000.0,
            "{}",
            events[0].peak
        );
        let st = a.stats(0);
        assert_eq!(
            st.judged_samples,
            200 - c.thresholds.baseline_warmup_samples as u64
        );
    }
}
