//! Payload: haul cycles against Caterpillar's 10/10/20 policy, and unbalanced loads (seed 5.11.2, 6.3.2).
//!
//! A haul cycle is a run of loaded samples of one truck, ended by an empty sample or a gap longer than
//! `max_cycle_gap_s`. The cycle's payload is the mean of its payload readings (VIMS weighs at loading and
//! repeats the value, so the mean is robust to a stray reading). A cycle above `never_factor` x rated payload
//! is a critical overload alert, above `over_factor` a warning; the policy verdict is in the summary. A cycle
//! whose mean roll or mean pitch stays beyond the imbalance limits is a payload-imbalance alert.

use haulmon_core::snapshot::{load_exactly, Reader, Snap, SnapError};
use serde::Serialize;

use super::event::{Detail, Event, EventKind, Severity};
use super::Derived;
use haulmon_core::config::PayloadPolicy;
use haulmon_core::fleet::Fleet;
use haulmon_core::sample::{LoadState, Position, StrutSample};

#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct PayloadStats {
    /// Loaded cycles judged (at least `min_cycle_samples` samples).
    pub cycles: u64,
    pub mean_payload_t: Option<f64>,
    pub rated_payload_t: f64,
    /// Cycles above over_factor x rated.
    pub over_110: u64,
    pub over_110_share: Option<f64>,
    /// Cycles above never_factor x rated.
    pub over_120: u64,
    pub imbalanced_cycles: u64,
    /// 10/10/20: share above 110 % within the limit, none above 120 %, mean at or below rated.
    pub policy_ok: Option<bool>,
    #[serde(skip)]
    payload_sum_t: f64,
}

#[derive(Debug, Clone, Copy)]
struct Cycle {
    start_ms: i64,
    last_ms: i64,
    samples: u32,
    payload_sum: f64,
    roll_sum: f64,
    pitch_sum: f64,
    position: Position,
}

#[derive(Debug, Clone, Default)]
struct TruckState {
    cycle: Option<Cycle>,
    stats: PayloadStats,
}

/// A judged loaded cycle and its verdict, for the incident layer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClosedCycle {
    pub truck: u32,
    pub start_ms: i64,
    pub end_ms: i64,
    /// The sample that closed it (its end, at the end of input).
    pub known_ms: i64,
    pub payload_ratio: f64,
    pub overloaded: bool,
    pub imbalanced: bool,
    pub mean_roll_kpa: f64,
    pub mean_pitch_kpa: f64,
}

pub struct PayloadAnalyzer {
    policy: PayloadPolicy,
    torsion_kpa: f64,
    trucks: Vec<TruckState>,
    /// The cycles judged since the caller last cleared it, in the order they closed.
    pub closed: Vec<ClosedCycle>,
}

impl PayloadAnalyzer {
    pub fn new(policy: &PayloadPolicy, torsion_kpa: f64, n_trucks: usize) -> Self {
        PayloadAnalyzer {
            policy: policy.clone(),
            torsion_kpa,
            trucks: vec![TruckState::default(); n_trucks],
            closed: Vec::new(),
        }
    }

    pub fn feed(
        &mut self,
        batch: &[StrutSample],
        derived: &[Derived],
        fleet: &Fleet,
        events: &mut Vec<Event>,
    ) {
        let max_gap_ms = (self.policy.max_cycle_gap_s * 1000.0) as i64;
        for (s, d) in batch.iter().zip(derived) {
            let t = s.truck as usize;
            let ends = match &self.trucks[t].cycle {
                Some(c) => s.load() == LoadState::Empty || s.time_ms - c.last_ms > max_gap_ms,
                None => false,
            };
            if ends {
                self.close(s.truck, fleet, events, Some(s.time_ms));
            }
            if s.load() == LoadState::Loaded {
                let c = self.trucks[t].cycle.get_or_insert(Cycle {
                    start_ms: s.time_ms,
                    last_ms: s.time_ms,
                    samples: 0,
                    payload_sum: 0.0,
                    roll_sum: 0.0,
                    pitch_sum: 0.0,
                    position: s.position(),
                });
                c.last_ms = s.time_ms;
                c.samples += 1;
                c.payload_sum += s.payload_t as f64;
                c.roll_sum += d.torsion.roll_kpa as f64;
                c.pitch_sum += d.torsion.pitch_kpa as f64;
            }
        }
    }

    /// Close the open cycles of the trucks `only` picks.
    pub fn finish(&mut self, only: &dyn Fn(u32) -> bool, fleet: &Fleet, events: &mut Vec<Event>) {
        for t in (0..self.trucks.len()).filter(|&t| only(t as u32)) {
            self.close(t as u32, fleet, events, None);
        }
    }

    fn close(
        &mut self,
        truck: u32,
        fleet: &Fleet,
        events: &mut Vec<Event>,
        closed_ms: Option<i64>,
    ) {
        let st = &mut self.trucks[truck as usize];
        let Some(c) = st.cycle.take() else { return };
        if c.samples < self.policy.min_cycle_samples {
            return;
        }
        let p = &self.policy;
        let rated = fleet.model_of(truck).rated_payload_t;
        let n = c.samples as f64;
        let payload = c.payload_sum / n;
        st.stats.cycles += 1;
        st.stats.payload_sum_t += payload;
        let base = |kind, severity, peak: f64, threshold: f64, unit, detail| Event {
            kind,
            severity,
            truck,
            start_ms: c.start_ms,
            end_ms: c.last_ms,
            closed_ms,
            samples: c.samples,
            peak,
            peak_ms: c.start_ms,
            threshold,
            unit,
            position: c.position,
            load: LoadState::Loaded,
            payload_t: payload,
            detail,
        };
        let ratio = payload / rated;
        if ratio > p.over_factor {
            st.stats.over_110 += 1;
            let severity = if ratio > p.never_factor {
                st.stats.over_120 += 1;
                Severity::Critical
            } else {
                Severity::Warning
            };
            events.push(base(
                EventKind::Overload,
                severity,
                payload,
                p.over_factor * rated,
                "t",
                Detail::Payload {
                    payload_t: payload,
                    rated_t: rated,
                    ratio,
                },
            ));
        }
        let roll = c.roll_sum / n;
        let pitch = c.pitch_sum / n;
        let roll_out = roll.abs() > p.imbalance_roll_kpa;
        let pitch_out = pitch.abs() > p.imbalance_pitch_kpa;
        self.closed.push(ClosedCycle {
            truck,
            start_ms: c.start_ms,
            end_ms: c.last_ms,
            known_ms: closed_ms.unwrap_or(c.last_ms),
            payload_ratio: ratio,
            overloaded: ratio > p.over_factor,
            imbalanced: roll_out || pitch_out,
            mean_roll_kpa: roll,
            mean_pitch_kpa: pitch,
        });
        if roll_out || pitch_out {
            st.stats.imbalanced_cycles += 1;
            // Report the bias that is furthest beyond its limit.
            let (peak, threshold) =
                if roll.abs() / p.imbalance_roll_kpa >= pitch.abs() / p.imbalance_pitch_kpa {
                    (roll, p.imbalance_roll_kpa)
                } else {
                    (pitch, p.imbalance_pitch_kpa)
                };
            let mut side = Vec::new();
            if pitch_out {
                side.push(if pitch > 0.0 { "front" } else { "rear" });
            }
            if roll_out {
                side.push(if roll > 0.0 { "left" } else { "right" });
            }
            events.push(base(
                EventKind::PayloadImbalance,
                Severity::grade(peak, self.torsion_kpa, 1.0),
                peak,
                threshold,
                "kPa",
                Detail::Imbalance {
                    mean_roll_kpa: roll,
                    mean_pitch_kpa: pitch,
                    heavy_side: side.join("-"),
                },
            ));
        }
    }

    pub fn stats(&self, truck: u32, fleet: &Fleet) -> PayloadStats {
        let mut s = self.trucks[truck as usize].stats;
        s.rated_payload_t = fleet.model_of(truck).rated_payload_t;
        self.finish_stats(&mut s);
        s
    }

    /// Fleet-wide policy: every truck's cycles pooled, judged against each truck's own rated payload.
    pub fn fleet_stats(&self, fleet: &Fleet) -> FleetPayload {
        let mut cycles = 0;
        let mut over_110 = 0;
        let mut over_120 = 0;
        let mut ratio_sum = 0.0;
        for (t, st) in self.trucks.iter().enumerate() {
            cycles += st.stats.cycles;
            over_110 += st.stats.over_110;
            over_120 += st.stats.over_120;
            ratio_sum += st.stats.payload_sum_t / fleet.model_of(t as u32).rated_payload_t;
        }
        let share = (cycles > 0).then(|| over_110 as f64 / cycles as f64);
        let mean_ratio = (cycles > 0).then(|| ratio_sum / cycles as f64);
        FleetPayload {
            cycles,
            mean_payload_ratio: mean_ratio,
            over_110,
            over_110_share: share,
            over_120,
            policy_ok: share.map(|sh| {
                sh <= self.policy.over_share_limit
                    && over_120 == 0
                    && mean_ratio.unwrap_or(0.0) <= 1.0
            }),
        }
    }

    fn finish_stats(&self, s: &mut PayloadStats) {
        if s.cycles > 0 {
            let mean = s.payload_sum_t / s.cycles as f64;
            let share = s.over_110 as f64 / s.cycles as f64;
            s.mean_payload_t = Some(mean);
            s.over_110_share = Some(share);
            s.policy_ok = Some(
                share <= self.policy.over_share_limit
                    && s.over_120 == 0
                    && mean <= s.rated_payload_t,
            );
        }
    }
}

#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct FleetPayload {
    pub cycles: u64,
    /// Mean of cycle payload / rated payload.
    pub mean_payload_ratio: Option<f64>,
    pub over_110: u64,
    pub over_110_share: Option<f64>,
    pub over_120: u64,
    pub policy_ok: Option<bool>,
}

haulmon_core::snapshot_fields!(PayloadStats {
    cycles,
    mean_payload_t,
    rated_payload_t,
    over_110,
    over_110_share,
    over_120,
    imbalanced_cycles,
    policy_ok,
    payload_sum_t,
});
haulmon_core::snapshot_fields!(Cycle {
    start_ms,
    last_ms,
    samples,
    payload_sum,
    roll_sum,
    pitch_sum,
    position,
});
haulmon_core::snapshot_fields!(TruckState { cycle, stats });

impl PayloadAnalyzer {
    /// The per-truck state (an open cycle included), for a snapshot.
    pub fn save_state(&self, out: &mut Vec<u8>) {
        Snap::save(&self.trucks, out);
    }

    pub fn load_state(&mut self, r: &mut Reader<'_>) -> Result<(), SnapError> {
        self.trucks = load_exactly(r, self.trucks.len(), "payload trucks")?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::sample;
    use haulmon_core::config::Config;

    fn run(cycles: &[(f32, [f32; 4])]) -> (Vec<Event>, PayloadStats) {
        let c = Config::default();
        let fleet = Fleet::from_config(&c);
        let mut a = PayloadAnalyzer::new(&c.payload_policy, 8500.0, fleet.len());
        let mut events = Vec::new();
        let mut t = 0;
        let model = fleet.model_of(0).clone();
        for &(payload, struts) in cycles {
            let mut batch = Vec::new();
            for _ in 0..20 {
                let mut s = sample(0, t);
                s.load_state = LoadState::Loaded as u8;
                s.payload_t = payload;
                s.strut_kpa = struts;
                batch.push(s);
                t += 1000;
            }
            let mut e = sample(0, t);
            e.load_state = LoadState::Empty as u8;
            batch.push(e);
            t += 1000;
            let d: Vec<Derived> = batch.iter().map(|s| Derived::of(s, &model)).collect();
            a.feed(&batch, &d, &fleet, &mut events);
        }
        a.finish(&|_| true, &fleet, &mut events);
        (events, a.stats(0, &fleet))
    }

    #[test]
    fn overloads_are_graded_against_rated_payload() {
        // 793B rated 218 t: 230 t (105 %) fine, 245 t (112 %) warning, 270 t (124 %) critical.
        let even = [8000.0; 4];
        let (events, stats) = run(&[(230.0, even), (245.0, even), (270.0, even)]);
        let over: Vec<_> = events
            .iter()
            .filter(|e| e.kind == EventKind::Overload)
            .collect();
        assert_eq!(over.len(), 2);
        assert_eq!(over[0].severity, Severity::Warning);
        assert_eq!(over[1].severity, Severity::Critical);
        assert_eq!((stats.cycles, stats.over_110, stats.over_120), (3, 2, 1));
        assert_eq!(stats.policy_ok, Some(false));
    }

    #[test]
    fn persistent_right_rear_load_is_an_imbalance() {
        // RR heavy: roll = (LF+LR)-(RF+RR) = -6000, pitch = (LF+RF)-(LR+RR) = -6000.
        let (events, stats) = run(&[(218.0, [8000.0, 8000.0, 8000.0, 14000.0])]);
        let imb: Vec<_> = events
            .iter()
            .filter(|e| e.kind == EventKind::PayloadImbalance)
            .collect();
        assert_eq!(imb.len(), 1);
        match &imb[0].detail {
            Detail::Imbalance {
                mean_roll_kpa,
                heavy_side,
                ..
            } => {
                assert_eq!(*mean_roll_kpa, -6000.0);
                assert_eq!(heavy_side, "rear-right");
            }
            d => panic!("unexpected detail {d:?}"),
        }
        assert_eq!(stats.imbalanced_cycles, 1);
        assert_eq!(stats.policy_ok, Some(true));
    }
}
