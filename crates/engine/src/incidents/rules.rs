//! The four rules, each a small pure type that says when its cause holds (docs/INCIDENTS.md). The layer
//! (`mod.rs`) keeps the incidents; these keep only what their decision needs, bounded.

use std::collections::VecDeque;

use haulmon_core::config::Incidents;
use haulmon_core::snapshot::{Reader, Snap, SnapError};

/// Road: at least `min_trucks` distinct trucks and `min_events` events on one segment within a window.
#[derive(Debug, Clone)]
pub struct RoadRule {
    pub min_trucks: u32,
    pub min_events: u32,
    pub window_ms: i64,
    pub quiet_ms: i64,
}

/// A segment's recent road events: (event time, truck, event kind, event start — with the truck and
/// kind, its alert id), oldest first, none older than the window before the newest.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RoadTrack {
    pub recent: VecDeque<(i64, u32, u8, i64)>,
}

impl RoadRule {
    pub fn new(c: &Incidents) -> RoadRule {
        RoadRule {
            min_trucks: c.road_min_trucks,
            min_events: c.road_min_events,
            window_ms: (c.road_window_h * 3_600_000.0) as i64,
            quiet_ms: (c.road_quiet_h * 3_600_000.0) as i64,
        }
    }

    /// Add an event at `at_ms` by `truck` to the segment's track; true when the segment now holds the
    /// road cause (enough trucks and events within the window).
    pub fn add(
        &self,
        track: &mut RoadTrack,
        at_ms: i64,
        truck: u32,
        kind: u8,
        start_ms: i64,
    ) -> bool {
        // Events come in the order they became known, not quite in time order: keep the newest window.
        let newest = track.recent.back().map_or(at_ms, |b| b.0.max(at_ms));
        track.recent.push_back((at_ms, truck, kind, start_ms));
        while track
            .recent
            .front()
            .is_some_and(|f| f.0 < newest - self.window_ms)
        {
            track.recent.pop_front();
        }
        self.holds(track)
    }

    pub fn holds(&self, track: &RoadTrack) -> bool {
        if (track.recent.len() as u32) < self.min_events {
            return false;
        }
        // Distinct trucks, stopping as soon as there are enough (this runs for every road event).
        let mut seen: Vec<u32> = Vec::with_capacity(self.min_trucks as usize);
        for r in &track.recent {
            if !seen.contains(&r.1) {
                seen.push(r.1);
                if seen.len() as u32 >= self.min_trucks {
                    return true;
                }
            }
        }
        false
    }
}

/// Load: consecutive clean cycles close a truck's load incident.
#[derive(Debug, Clone, Copy)]
pub struct LoadRule {
    pub clean_cycles: u32,
}

impl LoadRule {
    /// After a clean cycle, with `clean` clean cycles in a row before it: (new count, closes).
    pub fn clean(&self, clean: u32) -> (u32, bool) {
        let n = clean + 1;
        (n, n >= self.clean_cycles)
    }
}

/// Truck: the median of the last `runs` empty runs' static rack and roll beyond `bias_kpa` opens, back
/// within `release_kpa` closes.
#[derive(Debug, Clone, Copy)]
pub struct TruckRule {
    pub bias_kpa: f64,
    pub release_kpa: f64,
    pub runs: usize,
}

/// What the truck rule says after a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TruckVerdict {
    /// Not enough runs yet.
    Unknown,
    /// The biases (rack, roll), kPa, and whether they are beyond the opening limit / within release.
    Biased {
        rack_kpa: f64,
        roll_kpa: f64,
    },
    Within {
        rack_kpa: f64,
        roll_kpa: f64,
    },
    Between {
        rack_kpa: f64,
        roll_kpa: f64,
    },
}

impl TruckRule {
    pub fn new(c: &Incidents) -> TruckRule {
        TruckRule {
            bias_kpa: c.truck_bias_kpa,
            release_kpa: c.truck_release_kpa,
            runs: c.truck_runs as usize,
        }
    }

    /// Add an empty run's median (rack, roll) to the truck's last runs and judge them.
    pub fn add(&self, last: &mut VecDeque<[f64; 2]>, rack_roll: [f64; 2]) -> TruckVerdict {
        last.push_back(rack_roll);
        while last.len() > self.runs {
            last.pop_front();
        }
        if last.len() < self.runs {
            return TruckVerdict::Unknown;
        }
        let med = |k: usize| {
            let mut v: Vec<f64> = last.iter().map(|r| r[k]).collect();
            v.sort_by(f64::total_cmp);
            let n = v.len();
            if n % 2 == 1 {
                v[n / 2]
            } else {
                0.5 * (v[n / 2 - 1] + v[n / 2])
            }
        };
        let (rack_kpa, roll_kpa) = (med(0), med(1));
        let worst = rack_kpa.abs().max(roll_kpa.abs());
        if worst > self.bias_kpa {
            TruckVerdict::Biased { rack_kpa, roll_kpa }
        } else if worst <= self.release_kpa {
            TruckVerdict::Within { rack_kpa, roll_kpa }
        } else {
            TruckVerdict::Between { rack_kpa, roll_kpa }
        }
    }
}

/// The strut(s) a static rack and roll point at: one strut off its charge moves rack and roll by the
/// same amount, with signs LF (+,+), RF (−,−), LR (−,+), RR (+,−) when it reads high, the opposite low.
pub fn suspect_struts(rack_kpa: f64, roll_kpa: f64) -> &'static str {
    match (rack_kpa >= 0.0, roll_kpa >= 0.0) {
        (true, true) => "LF high or RF low",
        (false, false) => "RF high or LF low",
        (false, true) => "LR high or RR low",
        (true, false) => "RR high or LR low",
    }
}

/// A track entry as the snapshot nests it.
type TrackEntry = (i64, (u32, (u8, i64)));

impl Snap for RoadTrack {
    fn save(&self, out: &mut Vec<u8>) {
        let v: Vec<TrackEntry> = self
            .recent
            .iter()
            .map(|&(a, b, k, c)| (a, (b, (k, c))))
            .collect();
        v.save(out);
    }
    fn load(r: &mut Reader<'_>) -> Result<Self, SnapError> {
        let v: Vec<TrackEntry> = Snap::load(r)?;
        Ok(RoadTrack {
            recent: v.into_iter().map(|(a, (b, (k, c)))| (a, b, k, c)).collect(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use haulmon_core::config::Config;

    #[test]
    fn road_needs_two_trucks_and_three_events_within_the_window() {
        let mut c = Config::default().incidents;
        (c.road_min_trucks, c.road_min_events) = (2, 3);
        let rule = RoadRule::new(&c);
        let mut t = RoadTrack::default();
        let h = 3_600_000;
        assert!(!rule.add(&mut t, 0, 1, 0, 1));
        assert!(!rule.add(&mut t, h / 2, 1, 0, 2), "one truck");
        assert!(rule.add(&mut t, h, 2, 0, 3), "two trucks, three events");
        // Three hours on, the first two have left the 2 h window.
        let mut t = RoadTrack::default();
        rule.add(&mut t, 0, 1, 0, 1);
        rule.add(&mut t, 0, 2, 0, 2);
        assert!(!rule.add(&mut t, 3 * h, 3, 0, 3));
        assert_eq!(t.recent.len(), 1);
    }

    #[test]
    fn truck_bias_opens_beyond_the_limit_over_the_median_of_runs() {
        let rule = TruckRule::new(&Config::default().incidents);
        let mut last = VecDeque::new();
        assert_eq!(rule.add(&mut last, [3000.0, 2900.0]), TruckVerdict::Unknown);
        assert_eq!(rule.add(&mut last, [100.0, 0.0]), TruckVerdict::Unknown);
        // Median of 3,000 / 100 / 3,100: 3,000 rack; one odd run does not decide.
        assert!(matches!(
            rule.add(&mut last, [3100.0, 3050.0]),
            TruckVerdict::Biased { rack_kpa, .. } if rack_kpa == 3000.0
        ));
        for _ in 0..2 {
            rule.add(&mut last, [200.0, -100.0]);
        }
        assert!(matches!(
            rule.add(&mut last, [0.0, 0.0]),
            TruckVerdict::Within { .. }
        ));
        assert_eq!(suspect_struts(3000.0, 3000.0), "LF high or RF low");
        assert_eq!(suspect_struts(3000.0, -3000.0), "RR high or LR low");
    }

    #[test]
    fn load_closes_after_the_configured_clean_cycles() {
        let rule = LoadRule { clean_cycles: 3 };
        assert_eq!(rule.clean(0), (1, false));
        assert_eq!(rule.clean(1), (2, false));
        assert_eq!(rule.clean(2), (3, true));
    }
}
