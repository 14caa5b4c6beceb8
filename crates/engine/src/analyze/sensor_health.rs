//! Strut sensor health: stuck channels, single-sample spikes, dropouts and clocks that jumped back. Each
//! is a [`SensorFinding`] for the incident layer (docs/INCIDENTS.md, "sensor"); none is an alert.
//!
//! The checks look at what a failing channel does that a working one never does: a live strut's reading
//! moves with the road by at least a fraction of a kPa every sample, so the same value many samples in a
//! row while another strut moves is a stuck sensor; a road cannot lift one strut by thousands of kPa for
//! one sample and put it back the next while the other struts hold (the suspension's own period is about
//! a second, and a bump moves an axle or a side); a truck that drives on does not stop logging for
//! minutes.

use haulmon_core::config::Incidents;
use haulmon_core::sample::StrutSample;
use haulmon_core::snapshot::{load_exactly, Reader, Snap, SnapError};

/// What is wrong with a channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum SensorFault {
    Stuck,
    Spike,
    Dropout,
    ClockJump,
}

impl SensorFault {
    pub const ALL: [SensorFault; 4] = [
        SensorFault::Stuck,
        SensorFault::Spike,
        SensorFault::Dropout,
        SensorFault::ClockJump,
    ];
    pub fn as_str(self) -> &'static str {
        match self {
            SensorFault::Stuck => "stuck_strut",
            SensorFault::Spike => "spike",
            SensorFault::Dropout => "dropout",
            SensorFault::ClockJump => "clock_jump",
        }
    }
}

/// One finding: a channel of a truck misbehaved from `start_ms` to `end_ms`, known at `known_ms`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorFinding {
    pub truck: u32,
    pub fault: SensorFault,
    /// Strut index (LF RF LR RR) for stuck and spike; None for dropouts and clock jumps (the logger's).
    pub strut: Option<u8>,
    pub start_ms: i64,
    pub end_ms: i64,
    /// The sample time at which it became known (the replay and the daemon see it at the same sample).
    pub known_ms: i64,
    /// Samples stuck, rows rejected for the clock, or 1.
    pub samples: u32,
    /// The spike's height over its neighbours, kPa (0 for the others).
    pub size_kpa: f64,
}

#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Channel {
    /// Readings of the two samples before this one (older first).
    prev: [f32; 2],
    /// Same value as the sample before, in a row.
    run: u32,
    run_start_ms: i64,
    run_last_ms: i64,
}

#[derive(Debug, Clone, Default, PartialEq)]
struct TruckState {
    channels: [Channel; 4],
    /// Times of the last two samples (older first); i64::MIN before any.
    times: [i64; 2],
    seen: u32,
    last_speed_mps: f32,
    /// Where the last sample was, metres on a local plane (NaN without a position).
    last_xy: [f64; 2],
    /// The ride's level: smoothed second-largest strut step per sample, kPa.
    ride_kpa: f32,
    last_service_h: f64,
    /// The clock jump being rejected.
    clock_jump: Option<ClockJump>,
}

/// Rows of a truck rejected because their time went back behind its sample at `last_ms`.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct ClockJump {
    last_ms: i64,
    rows: u32,
    /// The first rejected row's place and service meter reading.
    first_xy: [f64; 2],
    first_service_h: f64,
}

pub struct SensorHealth {
    stuck_samples: u32,
    spike_kpa: f32,
    dropout_min_ms: i64,
    dropout_max_ms: i64,
    dropout_min_m: f64,
    dropout_through_mps: f32,
    max_gap_ms: i64,
    trucks: Vec<TruckState>,
    /// Findings of the last batch (and of rejected rows since), in the order found.
    pub findings: Vec<SensorFinding>,
}

/// Moving at least this fast (m/s) both sides of a gap makes it a dropout, not a stop.
const MOVING_MPS: f32 = 2.0;
/// The first row behind a clock jump follows on from the last accepted sample: its service meter at
/// most this much later (h: the meter runs on shift, through a stop to load), never earlier than one
/// reading's step, and its place within `CLOCK_JUMP_NEAR_M` (m) of it.
const CLOCK_JUMP_METER_H: f64 = 0.25;
const METER_READING_H: f64 = 0.01;
const CLOCK_JUMP_NEAR_M: f64 = 250.0;

impl SensorHealth {
    pub fn new(c: &Incidents, max_sample_gap_s: f64, n_trucks: usize) -> SensorHealth {
        SensorHealth {
            stuck_samples: c.stuck_samples,
            spike_kpa: c.spike_kpa as f32,
            dropout_min_ms: (c.dropout_min_s * 1000.0) as i64,
            dropout_max_ms: (c.dropout_max_s * 1000.0) as i64,
            dropout_min_m: c.dropout_min_distance_m,
            dropout_through_mps: (c.dropout_through_kmh / 3.6) as f32,
            max_gap_ms: (max_sample_gap_s * 1000.0) as i64,
            trucks: vec![
                TruckState {
                    times: [i64::MIN; 2],
                    last_xy: [f64::NAN; 2],
                    ..TruckState::default()
                };
                n_trucks
            ],
            findings: Vec::new(),
        }
    }

    pub fn feed(&mut self, batch: &[StrutSample]) {
        for s in batch {
            self.sample(s);
        }
    }

    fn sample(&mut self, s: &StrutSample) {
        let (stuck_samples, spike, max_gap) = (self.stuck_samples, self.spike_kpa, self.max_gap_ms);
        let truck = s.truck;
        let st = &mut self.trucks[truck as usize];
        let xy = plane_xy(s);
        // The rows of a clock jump were rejected behind the sample at `last_ms`; the first sample after
        // it is the first the truck's clock brought past it again. The first rejected row went on from
        // that sample (the same service meter reading, near the same place): the logger's clock went
        // back, not its data. A sender that resends old samples (a restarted publisher) starts from
        // rows of long before, elsewhere and at an older meter reading.
        if st.clock_jump.is_some_and(|j| s.time_ms > j.last_ms) {
            let j = st.clock_jump.take().expect("checked");
            // The meter never runs back; a stop in between (loading) lets it run on a little.
            let step_h = j.first_service_h - st.last_service_h;
            let same_meter = (-METER_READING_H..=CLOCK_JUMP_METER_H).contains(&step_h);
            let near = j.first_xy[0].is_nan()
                || st.last_xy[0].is_nan()
                || (j.first_xy[0] - st.last_xy[0]).hypot(j.first_xy[1] - st.last_xy[1])
                    <= CLOCK_JUMP_NEAR_M;
            if same_meter && near {
                self.findings.push(SensorFinding {
                    truck,
                    fault: SensorFault::ClockJump,
                    strut: None,
                    start_ms: j.last_ms,
                    end_ms: s.time_ms,
                    known_ms: s.time_ms,
                    samples: j.rows,
                    size_kpa: 0.0,
                });
            }
        }
        let last = st.times[1];
        let gap = if st.seen > 0 { s.time_ms - last } else { 0 };
        // VIMS logs by distance travelled: a truck that stands (loading, dumping, queueing) logs
        // nothing, so a gap is a dropout only where the truck moved meanwhile — its positions either
        // side apart, or, without positions, its speed up on both sides.
        let in_range = st.seen > 0 && (self.dropout_min_ms..=self.dropout_max_ms).contains(&gap);
        let moved_across = || {
            // Too fast at an end to have stood between (a round trip brings it back where it was).
            if st.last_speed_mps.max(s.speed_mps) >= self.dropout_through_mps {
                return true;
            }
            if xy[0].is_nan() || st.last_xy[0].is_nan() {
                st.last_speed_mps >= MOVING_MPS && s.speed_mps >= MOVING_MPS
            } else {
                (xy[0] - st.last_xy[0]).hypot(xy[1] - st.last_xy[1]) >= self.dropout_min_m
            }
        };
        if in_range && moved_across() {
            self.findings.push(SensorFinding {
                truck,
                fault: SensorFault::Dropout,
                strut: None,
                start_ms: last,
                end_ms: s.time_ms,
                known_ms: s.time_ms,
                samples: 1,
                size_kpa: 0.0,
            });
        }
        let continuous = st.seen > 0 && gap <= max_gap;
        // Spike check of the sample before this one (`b`), with the neighbours it has: the one
        // before if it came without a gap, this one if it does.
        // Most samples are nowhere near a spike on any channel: one test for the four (a branch per
        // channel was a tenth of the analyzer's cost), the channels looked at only past it.
        let least = spike * 2.0 / 3.0;
        let near_spike = st.seen >= 1 && {
            let (left, chs) = (st.seen >= 2, &st.channels);
            let step: [f32; 4] = std::array::from_fn(|k| {
                let b = chs[k].prev[1];
                let up = if left {
                    (b - chs[k].prev[0]).abs()
                } else {
                    0.0
                };
                let back = if continuous {
                    (b - s.strut_kpa[k]).abs()
                } else {
                    0.0
                };
                up.max(back)
            });
            // Not `<`: a NaN step (none is accepted, but safely) is looked at as before.
            !step.iter().all(|&v| v < least)
        };
        if near_spike {
            let left = st.seen >= 2;
            for k in 0..4 {
                let ch = &st.channels[k];
                let b = ch.prev[1];
                let up = left.then(|| b - ch.prev[0]);
                let back = continuous.then(|| b - s.strut_kpa[k]);
                if up.is_none_or(|u| u.abs() < least) && back.is_none_or(|v| v.abs() < least) {
                    continue;
                }
                // What the ride did to the other channels at that moment, to and from it (a bump
                // moves an axle or a side, a bad reading one channel). Both steps: on a class F road a
                // genuine sample can throw one strut 15,000 kPa with another following only on the way
                // back (frame fatigue's spike rule, `analyze::frame_fatigue::is_spike`, judges the same).
                let others = (0..4)
                    .filter(|&j| j != k)
                    .map(|j| {
                        let c = &st.channels[j];
                        let up = if left {
                            (c.prev[1] - c.prev[0]).abs()
                        } else {
                            0.0
                        };
                        let back = if continuous {
                            (c.prev[1] - s.strut_kpa[j]).abs()
                        } else {
                            0.0
                        };
                        up.max(back)
                    })
                    .fold(0f32, f32::max);
                if let Some(size) = spike_size(up, back, spike, others, st.ride_kpa) {
                    self.findings.push(SensorFinding {
                        truck,
                        fault: SensorFault::Spike,
                        strut: Some(k as u8),
                        start_ms: st.times[1],
                        end_ms: st.times[1],
                        known_ms: s.time_ms,
                        samples: 1,
                        size_kpa: size as f64,
                    });
                }
            }
        }
        if continuous {
            // The ride's level: the second largest strut step of the sample (one bad channel does not
            // raise it), smoothed over some 20 samples.
            // Without branches (the order of four steps on a rough road is as good as random, and a
            // branch on it mispredicted): the larger of the two pairs' smaller and the pairs' larger.
            // Accepted struts are finite, so no NaN takes part.
            let step: [f32; 4] =
                std::array::from_fn(|k| (s.strut_kpa[k] - st.channels[k].prev[1]).abs());
            let (hi01, lo01) = (step[0].max(step[1]), step[0].min(step[1]));
            let (hi23, lo23) = (step[2].max(step[3]), step[2].min(step[3]));
            let second = hi01.min(hi23).max(lo01.max(lo23));
            // By 1/20 as a product: a division a sample was a tenth of the analyzer's time.
            st.ride_kpa += (second - st.ride_kpa) * (1.0 / 20.0);
        }
        if !continuous {
            // A gap ends every run: nothing spans it.
            for (k, ch) in st.channels.iter_mut().enumerate() {
                close_run(ch, truck, k, stuck_samples, last, &mut self.findings);
            }
            st.seen = 0;
        }
        let moved: [bool; 4] =
            std::array::from_fn(|k| st.seen > 0 && s.strut_kpa[k] != st.channels[k].prev[1]);
        let any_moved = moved.iter().any(|&m| m);
        // The common case, every channel moving and none in a run: nothing to count or close (a run
        // of none closes without a finding, `stuck_samples` being at least 3).
        let quiet = moved.iter().all(|&m| m)
            && st.channels.iter().all(|ch| ch.run == 0)
            && stuck_samples > 1;
        for k in (0..4).filter(|_| !quiet) {
            let ch = &mut st.channels[k];
            let v = s.strut_kpa[k];
            if st.seen > 0 && !moved[k] && any_moved {
                if ch.run == 0 {
                    ch.run_start_ms = st.times[1];
                }
                ch.run += 1;
                ch.run_last_ms = s.time_ms;
            } else if moved[k] {
                close_run(ch, truck, k, stuck_samples, s.time_ms, &mut self.findings);
            }
            ch.prev = [ch.prev[1], v];
        }
        if quiet {
            for (ch, &v) in st.channels.iter_mut().zip(&s.strut_kpa) {
                ch.prev = [ch.prev[1], v];
            }
        }
        st.times = [st.times[1], s.time_ms];
        st.seen = st.seen.saturating_add(1);
        st.last_speed_mps = s.speed_mps;
        st.last_xy = xy;
        st.last_service_h = s.service_hours_h;
    }

    /// A row of `truck` rejected because its time went back (`time_backwards`), behind the truck's last
    /// accepted sample at `previous_ms`: the rows of one jump are one finding, made when the truck's
    /// samples are accepted again.
    pub fn time_went_back(&mut self, row: &StrutSample, previous_ms: i64) {
        let Some(st) = self.trucks.get_mut(row.truck as usize) else {
            return;
        };
        match &mut st.clock_jump {
            Some(j) if j.last_ms == previous_ms => j.rows += 1,
            other => {
                *other = Some(ClockJump {
                    last_ms: previous_ms,
                    rows: 1,
                    first_xy: plane_xy(row),
                    first_service_h: row.service_hours_h,
                })
            }
        }
    }

    /// End of the input of the trucks `only` picks: runs still going are judged.
    pub fn finish(&mut self, only: &dyn Fn(u32) -> bool) {
        for (t, st) in self.trucks.iter_mut().enumerate() {
            if !only(t as u32) {
                continue;
            }
            let last = st.times[1];
            for (k, ch) in st.channels.iter_mut().enumerate() {
                close_run(
                    ch,
                    t as u32,
                    k,
                    self.stuck_samples,
                    last,
                    &mut self.findings,
                );
            }
            // Rows rejected at the very end of the input: no sample came to judge them by.
            st.clock_jump = None;
        }
    }

    /// Truck `truck`'s last sample time (i64::MIN before any).
    pub fn last_sample_ms(&self, truck: u32) -> i64 {
        self.trucks
            .get(truck as usize)
            .map_or(i64::MIN, |st| st.times[1])
    }

    pub fn save_state(&self, out: &mut Vec<u8>) {
        Snap::save(&self.trucks, out);
    }

    pub fn load_state(&mut self, r: &mut Reader<'_>) -> Result<(), SnapError> {
        self.trucks = load_exactly(r, self.trucks.len(), "sensor health trucks")?;
        Ok(())
    }
}

/// A spike's size when a reading `up` above the sample before and `back` above the sample after (either
/// unknown across a gap) is one: same sign both sides, the larger at least `spike`, the smaller at least
/// two thirds of it (with one side, that side at least `spike`); at least three times the other struts'
/// step at that moment and three times the ride's level, so a rough road's swings are not taken for one.
fn spike_size(
    up: Option<f32>,
    back: Option<f32>,
    spike: f32,
    others: f32,
    ride: f32,
) -> Option<f32> {
    let (size, edge) = match (up, back) {
        (Some(u), Some(b)) => {
            let ok = u.signum() == b.signum()
                && u.abs().max(b.abs()) >= spike
                && u.abs().min(b.abs()) >= spike * 2.0 / 3.0;
            (ok.then_some(u.abs().min(b.abs())), u.abs())
        }
        (Some(one), None) | (None, Some(one)) => {
            ((one.abs() >= spike).then_some(one.abs()), one.abs())
        }
        (None, None) => (None, 0.0),
    };
    size.filter(|_| edge >= 3.0 * others && edge >= 3.0 * ride)
}

/// A sample's position in metres on a plane: the mine grid as it is, latitude and longitude on a local
/// equirectangular plane (good to a fraction of a percent over a mine); NaN without one.
fn plane_xy(s: &StrutSample) -> [f64; 2] {
    use haulmon_core::sample::PositionKind;
    match s.position_kind {
        k if k == PositionKind::Grid as u8 => [s.pos_a, s.pos_b],
        k if k == PositionKind::Geodetic as u8 => {
            let lat = s.pos_a.to_radians();
            [s.pos_b * 111_320.0 * lat.cos(), s.pos_a * 110_540.0]
        }
        _ => [f64::NAN; 2],
    }
}

/// The end of a channel's run of repeated readings: long enough, it was stuck.
fn close_run(
    ch: &mut Channel,
    truck: u32,
    strut: usize,
    stuck_samples: u32,
    known_ms: i64,
    findings: &mut Vec<SensorFinding>,
) {
    if ch.run + 1 >= stuck_samples {
        findings.push(SensorFinding {
            truck,
            fault: SensorFault::Stuck,
            strut: Some(strut as u8),
            start_ms: ch.run_start_ms,
            end_ms: ch.run_last_ms,
            known_ms,
            samples: ch.run + 1,
            size_kpa: 0.0,
        });
    }
    ch.run = 0;
}

haulmon_core::snapshot_fields!(Channel {
    prev,
    run,
    run_start_ms,
    run_last_ms,
});
haulmon_core::snapshot_fields!(TruckState {
    channels,
    times,
    seen,
    last_speed_mps,
    last_xy,
    ride_kpa,
    last_service_h,
    clock_jump,
});
haulmon_core::snapshot_fields!(ClockJump {
    last_ms,
    rows,
    first_xy,
    first_service_h,
});

#[cfg(test)]
mod tests {
    use super::*;
    use haulmon_core::config::Config;

    fn health() -> SensorHealth {
        let c = Config::default();
        SensorHealth::new(&c.incidents, c.thresholds.max_sample_gap_s, 1)
    }

    /// A moving truck's samples every 2 s whose struts move a little each sample.
    fn moving(n: usize) -> Vec<StrutSample> {
        (0..n)
            .map(|i| {
                let mut s = crate::testutil::sample(0, 1_000_000 + i as i64 * 2000);
                let w = (i as f32 * 0.7).sin() * 300.0;
                s.strut_kpa = [5000.0 + w, 5100.0 - w, 6000.0 + w * 0.5, 6100.0 - w * 0.5];
                s
            })
            .collect()
    }

    #[test]
    fn a_healthy_moving_truck_gives_no_finding() {
        let mut h = health();
        h.feed(&moving(2000));
        h.finish(&|_| true);
        assert!(h.findings.is_empty(), "{:?}", h.findings);
    }

    #[test]
    fn a_strut_stuck_for_a_minute_is_found_with_its_span() {
        let mut h = health();
        let mut s = moving(300);
        for x in &mut s[100..160] {
            x.strut_kpa[2] = 6123.4;
        }
        h.feed(&s);
        h.finish(&|_| true);
        assert_eq!(h.findings.len(), 1, "{:?}", h.findings);
        let f = h.findings[0];
        assert_eq!((f.fault, f.strut), (SensorFault::Stuck, Some(2)));
        assert_eq!((f.start_ms, f.end_ms), (s[100].time_ms, s[159].time_ms));
        assert_eq!(f.samples, 60);
        // Known at the sample that moved again.
        assert_eq!(f.known_ms, s[160].time_ms);
    }

    #[test]
    fn a_stationary_truck_whose_struts_all_hold_still_is_not_stuck() {
        let mut h = health();
        let s: Vec<StrutSample> = (0..200)
            .map(|i| crate::testutil::sample(0, i * 2000))
            .collect();
        h.feed(&s);
        h.finish(&|_| true);
        assert!(h.findings.is_empty());
    }

    #[test]
    fn one_sample_spike_is_found_and_a_step_is_not() {
        let mut h = health();
        let mut s = moving(50);
        s[20].strut_kpa[1] += 15_000.0;
        // A step that stays: not a spike.
        for x in &mut s[35..] {
            x.strut_kpa[3] += 12_000.0;
        }
        h.feed(&s);
        h.finish(&|_| true);
        assert_eq!(h.findings.len(), 1, "{:?}", h.findings);
        let f = h.findings[0];
        assert_eq!(
            (f.fault, f.strut, f.start_ms),
            (SensorFault::Spike, Some(1), s[20].time_ms)
        );
        assert!(f.size_kpa > 14_000.0);
    }

    /// A class F road can throw one strut 15,000 kPa for a sample while another strut follows only on the
    /// way back: the other struts' steps from the sample count as well as those to it. Before, only the
    /// steps to it counted, and such samples made most of the synthetic month's wrong spike findings
    /// (393 of 777 flagged; sensor precision 0.63, now 0.95).
    #[test]
    fn a_rough_road_jolt_that_another_strut_follows_on_the_way_back_is_no_spike() {
        let mut h = health();
        let mut s = moving(50);
        s[20].strut_kpa[1] += 15_000.0;
        // Strut 3 answers the jolt one sample later, by more than a third of it.
        s[21].strut_kpa[3] += 6_000.0;
        // A genuine bad reading elsewhere is still one.
        s[40].strut_kpa[2] += 15_000.0;
        h.feed(&s);
        h.finish(&|_| true);
        assert_eq!(h.findings.len(), 1, "{:?}", h.findings);
        let f = h.findings[0];
        assert_eq!(
            (f.fault, f.strut, f.start_ms),
            (SensorFault::Spike, Some(2), s[40].time_ms)
        );
    }

    #[test]
    fn a_gap_while_moving_is_a_dropout_and_a_stop_is_not() {
        let mut h = health();
        let mut s = moving(100);
        for x in &mut s[50..] {
            x.time_ms += 300_000;
        }
        h.feed(&s);
        assert_eq!(h.findings.len(), 1);
        assert_eq!(h.findings[0].fault, SensorFault::Dropout);
        assert_eq!(h.findings[0].end_ms - h.findings[0].start_ms, 302_000);
        // Parked (speed 0) on both sides: a stop.
        let mut h = health();
        let mut s = moving(100);
        for (i, x) in s.iter_mut().enumerate() {
            x.speed_mps = 0.0;
            if i >= 50 {
                x.time_ms += 300_000;
            }
        }
        h.feed(&s);
        assert!(h.findings.is_empty());
    }

    /// Samples on the mine grid, 10 m apart every 2 s (18 km/h).
    fn driving(n: usize) -> Vec<StrutSample> {
        let mut s = moving(n);
        for (i, x) in s.iter_mut().enumerate() {
            x.position_kind = haulmon_core::sample::PositionKind::Grid as u8;
            (x.pos_a, x.pos_b) = (1000.0 + 10.0 * i as f64, 500.0);
        }
        s
    }

    /// A 10-minute gap with the truck back within 40 m of where it was: a stop to load or dump at
    /// the speeds a truck stops from and starts to, a dropout over a round trip when it logs again at
    /// 50 km/h (synth's month, HT305 2019-07-20: gone loaded at 21 km/h, back empty at 50).
    #[test]
    fn a_gap_back_at_the_same_place_is_a_dropout_only_at_a_speed_no_truck_stands_from() {
        let gap = |before_kmh: f32, after_kmh: f32| {
            let mut h = health();
            let mut s = driving(100);
            for (i, x) in s.iter_mut().enumerate() {
                if i >= 50 {
                    x.time_ms += 600_000;
                    x.pos_a -= 10.0 + 38.0;
                }
                x.speed_mps = if i < 50 { before_kmh } else { after_kmh } / 3.6;
            }
            h.feed(&s);
            h.findings
        };
        assert_eq!(gap(20.7, 18.0), vec![], "a stop");
        assert_eq!(
            gap(33.0, 25.0),
            vec![],
            "a hard stop, as synth's trucks make them"
        );
        let f = gap(20.7, 50.4);
        assert_eq!(f.len(), 1, "{f:?}");
        assert_eq!(f[0].fault, SensorFault::Dropout);
        assert_eq!(gap(45.0, 18.0).len(), 1, "too fast before it as well");
    }

    #[test]
    fn rows_rejected_for_one_clock_jump_are_one_finding() {
        let mut h = health();
        let mut s = driving(10);
        // Five minutes of driving rejected behind the clock (the rows go on from s[4]); the next
        // accepted sample is 1.5 km on.
        let mut behind = s[4];
        behind.pos_a += 10.0;
        for x in &mut s[5..] {
            x.pos_a += 1500.0;
        }
        h.feed(&s[..5]);
        for _ in 0..150 {
            h.time_went_back(&behind, s[4].time_ms);
        }
        h.feed(&s[5..]);
        assert_eq!(h.findings.len(), 1);
        let f = h.findings[0];
        assert_eq!(
            (f.fault, f.start_ms, f.samples),
            (SensorFault::ClockJump, s[4].time_ms, 150)
        );
        // Rows reported before the batch that holds the samples before them (replay's order): the
        // finding still waits for the first sample after the last accepted one.
        let mut h = health();
        for _ in 0..3 {
            h.time_went_back(&behind, s[4].time_ms);
        }
        h.feed(&s);
        assert_eq!(h.findings.len(), 1);
        assert_eq!(h.findings[0].end_ms, s[5].time_ms);
    }

    #[test]
    fn old_samples_sent_again_are_no_clock_jump() {
        // A restarted publisher resends what the daemon has: rejected as going back, then its new
        // samples follow on from the last accepted one.
        let mut h = health();
        let mut s = driving(10);
        for (i, x) in s.iter_mut().enumerate() {
            x.service_hours_h = 10_000.0 + 0.2 * i as f64;
        }
        h.feed(&s[..5]);
        for old in &s[..4] {
            h.time_went_back(old, s[4].time_ms);
        }
        h.feed(&s[5..]);
        assert!(h.findings.is_empty(), "{:?}", h.findings);
    }
}
