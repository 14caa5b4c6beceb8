//! Frame fatigue: rack, pitch and roll of each truck counted into cycles by rainflow (ASTM E1049-85,
//! `haulmon_models::rainflow`), each cycle's damage by Miner's rule on a Basquin S-N curve (config
//! `[frame_fatigue]`), summed per truck, per site-local day and per haul-road segment.
//!
//! The curve is in kPa of the torsion metrics, not in MPa at a weld: the damage is a RELATIVE index
//! unless the curve is calibrated for the frame's details. The default (m = 3, the slope of the IIW and
//! Eurocode 3 FAT curves for welded steel; 1.0 = 2e6 full swings across the ±8,500 kPa torsion limits)
//! makes trucks, segments and days comparable; 1.0 does not mean a cracked frame.
//!
//! Choices (docs/OUTPUTS.md, "Frame fatigue"):
//! - **Attribution**: a full cycle closes at a sample (the one that confirms the reversal that closes
//!   it); its damage goes to that sample's segment and site-local day. A cycle's two reversals may lie
//!   on different segments; the closing one is where the truck was when the cycle became a cycle,
//!   which for the short ride cycles (a few samples, well inside a 50 m segment) is the segment that
//!   caused it. Damage closed off every segment is counted as such (`off_segments`).
//! - **Sequences**: a truck's samples are one history while they come at most
//!   `thresholds.max_sample_gap_s` apart and in one load state. A longer gap (or time going back) or a
//!   change of load state (loading, dumping) ends the sequence: its residue is counted as half cycles
//!   (the standard's step 6) and a new count starts, so no cycle joins two readings the truck did not
//!   ride between. The static step between empty and loaded is therefore not a cycle of its own; each
//!   sequence's halves hold its own range. The residue is the sequence's haul-scale swings (the largest
//!   peaks and valleys of the whole haul: grades, turns, the static load), which no one segment
//!   caused: its halves go to the truck and the day of the sequence's last sample, and to no segment
//!   (`sequence_ends`). Were they given to the last sample's segment, the segments where hauls end
//!   (loading and dump points) would top the ranking with every haul's largest swings.
//! - **End of input** (`finish`): the residue is counted as half cycles the same way.
//! - **Spikes**: a single sample whose one strut jumps `incidents.spike_kpa` (12,000 kPa) or more from
//!   both neighbours, which agree (the sensor incidents' rule), is left out: one such sample is a
//!   cycle of its height in all three metrics, the damage of hundreds of ride cycles, and a sensor
//!   fault. Hence each sample is counted one sample late, once its next neighbour is known (the last of
//!   a sequence without the check).
//! - **Passes** per segment are counted as the segment analyzer counts them (a truck arriving on the
//!   segment, or back on it after a minute), so damage per pass divides by the passes of segments.json.
//! - **Memory**: per truck three counters (residue capped by the counter) and the last
//!   [`DAYS_KEPT`] days with damage (older days stay in the total only); per segment one entry.

use std::collections::VecDeque;

use haulmon_core::config::Config;
use haulmon_core::sample::{LoadState, StrutSample};
use haulmon_core::snapshot::{load_exactly, Reader, Snap, SnapError};
use haulmon_models::rainflow::{Cycle, Rainflow, RainflowState, SnCurve};
use serde::Serialize;

use super::Derived;

/// Site-local days with damage kept per truck.
pub const DAYS_KEPT: usize = 62;
/// A truck back on the segment it was on after this long makes a new pass (as `analyze::segments`).
const PASS_GAP_MS: i64 = 60_000;
/// No segment (off the network, or segments off).
const OFF: u32 = u32::MAX;
/// A sequence's residue: the truck's and the day's, no segment's.
const SEQUENCE_END: u32 = u32::MAX - 1;

/// A counter in a snapshot.
#[derive(Debug, Clone, PartialEq)]
struct Counter(Rainflow);

impl Snap for Counter {
    fn save(&self, out: &mut Vec<u8>) {
        let s = self.0.state();
        s.min_range.save(out);
        s.max_residue.save(out);
        s.residue.save(out);
        s.trend.save(out);
        s.trend_values.save(out);
    }
    fn load(r: &mut Reader<'_>) -> Result<Self, SnapError> {
        let s = RainflowState {
            min_range: Snap::load(r)?,
            max_residue: Snap::load(r)?,
            residue: Snap::load(r)?,
            trend: Snap::load(r)?,
            trend_values: Snap::load(r)?,
        };
        Rainflow::from_state(s)
            .map(Counter)
            .ok_or_else(|| SnapError("a rainflow counter in no valid state".into()))
    }
}

/// A truck's latest sample, held back one sample for the spike check (its closing cycles are its own).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Held {
    time_ms: i64,
    load: LoadState,
    segment: u32,
    strut_kpa: [f32; 4],
    /// Rack, pitch, roll.
    torsion_kpa: [f32; 3],
}

/// Where a cycle closed.
#[derive(Debug, Clone, Copy)]
struct Place {
    segment: u32,
    day: i64,
}

/// A truck's damage so far.
#[derive(Debug, Clone, Default, PartialEq)]
struct Tally {
    /// Rack, pitch, roll.
    damage: [f64; 3],
    /// Cycles counted (a half cycle 0.5), rack, pitch, roll.
    cycles: [f64; 3],
    /// (site-local day number, damage of the three metrics), oldest first, at most [`DAYS_KEPT`].
    days: VecDeque<(i64, f64)>,
}

#[derive(Debug, Clone, PartialEq)]
struct TruckState {
    counters: [Counter; 3],
    /// Its latest sample, not counted yet.
    held: Option<Held>,
    /// The strut pressures of the counted (or first) sample before it in the sequence.
    before: Option<[f32; 4]>,
    /// The segment of its last sample on one, and when (for passes).
    on_segment: Option<(u32, i64)>,
    tally: Tally,
}

#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct SegmentDamage {
    damage: [f64; 3],
    passes: u64,
}

/// The damage of every truck and segment.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Network {
    /// Full cycles closed off every segment, rack, pitch, roll.
    off_segments: [f64; 3],
    /// Residues of ended sequences (half cycles), rack, pitch, roll.
    sequence_ends: [f64; 3],
    /// Samples left out as single-sample spikes.
    spikes: u64,
}

/// Site-local day numbers (days since 1970-01-01 in the site's zone) of sample times.
struct DayClock {
    tz: jiff::tz::TimeZone,
    /// The UTC hour of the last conversion, [start, end) in ms, and its local day.
    cache: (i64, i64, i64),
}

impl DayClock {
    fn new(tz: jiff::tz::TimeZone) -> DayClock {
        DayClock {
            tz,
            cache: (0, 0, 0),
        }
    }

    #[inline(always)]
    fn day(&mut self, time_ms: i64) -> i64 {
        let (start, end, day) = self.cache;
        if (start..end).contains(&time_ms) {
            return day;
        }
        // Offsets are whole quarter hours, so one lookup per UTC hour (as `analyze::mlr`).
        let hour = time_ms.div_euclid(3_600_000);
        let offset_s = jiff::Timestamp::from_millisecond(hour * 3_600_000)
            .map(|ts| self.tz.to_offset(ts).seconds() as i64)
            .unwrap_or(0);
        let day = (hour * 3600 + offset_s).div_euclid(86_400);
        self.cache = (hour * 3_600_000, (hour + 1) * 3_600_000, day);
        day
    }
}

pub struct FrameFatigue {
    max_gap_ms: i64,
    spike_kpa: f32,
    min_passes: u64,
    trucks: Vec<TruckState>,
    books: Books,
}

/// Miner damage of a cycle on the curve, as [`SnCurve::damage`] (the same value to rounding), with the
/// power taken by multiplication where the slope is a whole number: most cycles close a sample, and
/// `powf` was most of their cost.
#[derive(Debug, Clone, Copy)]
struct Damage {
    sn: SnCurve,
    /// `slope_m` where it is a whole number from 1 to 20.
    whole_m: Option<i32>,
    /// 1 / (reference_range^m x reference_cycles).
    scale: f64,
}

impl Damage {
    fn new(sn: SnCurve) -> Damage {
        let whole = sn.slope_m.fract() == 0.0 && (1.0..=20.0).contains(&sn.slope_m);
        Damage {
            sn,
            whole_m: whole.then_some(sn.slope_m as i32),
            scale: 1.0 / (sn.reference_range.powf(sn.slope_m) * sn.reference_cycles),
        }
    }

    #[inline]
    fn of(&self, c: Cycle) -> f64 {
        match self.whole_m {
            // The default slope, spelt out: `powi` with a slope known only at run time is a call.
            Some(3) => c.count * (c.range * c.range * c.range) * self.scale,
            Some(m) => c.count * c.range.powi(m) * self.scale,
            None => self.sn.damage(c),
        }
    }
}

/// A turning point a counted sample confirmed, waiting to be added to its counter (see
/// [`Books::count`]): where the sample was, so that the cycles it closes are that segment's and day's.
/// 16 bytes: a batch writes thousands, and a larger entry pushed other analyzers' tables out of the
/// cache (the torsion metrics are f32, so a turning point, one of their samples, is exactly one).
#[derive(Debug, Clone, Copy, Default)]
struct Turn {
    point: f32,
    /// Site-local day number.
    day: i32,
    segment: u32,
    /// truck x 3 + metric (rack, pitch, roll).
    counter: u32,
}

/// Where counted cycles go.
struct Books {
    sn: Damage,
    gate_kpa: f64,
    clock: DayClock,
    /// By segment number, as long as the highest segment seen.
    segments: Vec<SegmentDamage>,
    network: Network,
    /// Turning points of the samples counted since the last [`FrameFatigue::add_turns`], in the order
    /// they came: `turns[..n_turns]` (the rest is room, written over without a branch).
    turns: Vec<Turn>,
    n_turns: usize,
}

impl Books {
    /// Counts a held sample of `truck`: the steps of its three counters now, the turning points they
    /// confirm kept for [`FrameFatigue::add_turns`] (cycles they close are the sample's segment's and
    /// day's). Nearly every other sample of a rough road reverses one metric or another, at random: a
    /// branch per counter on it was mispredicted about once a sample, so the points are written
    /// unconditionally and only the ones that are turning points kept.
    #[inline(always)]
    fn count(&mut self, truck: u32, st: &mut TruckState, h: &Held) {
        if self.turns.len() < self.n_turns + 3 {
            self.turns.resize(2 * self.turns.len() + 3, Turn::default());
        }
        let day = self.clock.day(h.time_ms) as i32;
        for m in 0..3 {
            let (point, turned) = st.counters[m].0.step(h.torsion_kpa[m] as f64);
            self.turns[self.n_turns] = Turn {
                point: point as f32,
                day,
                segment: h.segment,
                counter: 3 * truck + m as u32,
            };
            self.n_turns += turned as usize;
        }
    }

    /// Ends a truck's sequence, whose last sample was at `last_ms`: its residue as half cycles (the
    /// truck's and that day's, no segment's), then a fresh count. After [`FrameFatigue::add_turns`]:
    /// the truck's turning points first.
    fn end_sequence(&mut self, st: &mut TruckState, last_ms: i64) {
        debug_assert_eq!(
            self.n_turns, 0,
            "turning points not added before a sequence's end"
        );
        let at = Place {
            segment: SEQUENCE_END,
            day: self.clock.day(last_ms),
        };
        let (sn, segments, network) = (&self.sn, &mut self.segments, &mut self.network);
        for m in 0..3 {
            let tally = &mut st.tally;
            st.counters[m]
                .0
                .restart(|c| credit(sn, c, m, at, tally, segments, network));
        }
        st.before = None;
    }
}

/// Whether `b` is a single-sample spike between `a` and `c`: one strut jumps at least `spike` from both
/// neighbours, the same way, the neighbours agree within half of it (the sensor incidents' rule,
/// `analyze::sensor_health`), and no other strut moved a third as much to or from `b`. Both of the
/// other struts' steps count, not only the one before: on a class F road a genuine sample can throw one
/// strut 15,000 kPa with another following only on the way back (in synth's week, judging the step
/// before only took 62 such samples for spikes, besides the 66 planted ones; both steps, 4).
fn is_spike(a: &[f32; 4], b: &[f32; 4], c: &[f32; 4], spike: f32) -> bool {
    let up: [f32; 4] = std::array::from_fn(|k| b[k] - a[k]);
    if up.iter().all(|u| u.abs() < spike) {
        return false;
    }
    let back: [f32; 4] = std::array::from_fn(|k| b[k] - c[k]);
    (0..4).any(|k| {
        let others = (0..4)
            .filter(|&j| j != k)
            .map(|j| up[j].abs().max(back[j].abs()))
            .fold(0f32, f32::max);
        up[k].abs() >= spike
            && back[k].abs() >= spike
            && up[k].signum() == back[k].signum()
            && (c[k] - a[k]).abs() < spike / 2.0
            && 3.0 * others <= up[k].abs().min(back[k].abs())
    })
}

/// A truck's frame damage (summary.json `trucks[].frame_fatigue`).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct TruckFrameFatigue {
    /// rack + pitch + roll.
    pub damage_to_date: f64,
    pub rack: f64,
    pub pitch: f64,
    pub roll: f64,
    /// Cycles counted over the three metrics (a half cycle 0.5).
    pub cycles: f64,
    /// The last [`DAYS_KEPT`] site-local days with damage, oldest first.
    pub per_day: Vec<DayDamage>,
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct DayDamage {
    /// Site-local date, YYYY-MM-DD.
    pub day: String,
    pub damage: f64,
}

/// A segment's frame damage (summary.json `frame_fatigue_segments[]`).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SegmentFrameFatigue {
    pub segment: usize,
    pub route: String,
    pub index: usize,
    pub passes: u64,
    /// Of the cycles that closed on the segment, rack + pitch + roll.
    pub damage: f64,
    pub damage_per_pass: f64,
    /// Damage per pass over the network's (all segments' damage over all their passes).
    pub vs_network: f64,
}

/// The fleet's frame damage and the curve (summary.json `frame_fatigue`).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct FleetFrameFatigue {
    pub slope_m: f64,
    pub reference_range_kpa: f64,
    pub reference_cycles: f64,
    pub min_range_kpa: f64,
    /// Every truck's, rack + pitch + roll.
    pub damage_to_date: f64,
    /// Of that: full cycles closed on a segment, full cycles closed off every segment, and the half
    /// cycles of the sequences' residues (haul-scale swings, no segment's).
    pub on_segments: f64,
    pub off_segments: f64,
    pub sequence_ends: f64,
    /// Samples left out of the count as single-sample spikes (one strut's pressure jumping
    /// `incidents.spike_kpa` or more from both neighbours: a sensor fault, not a load).
    pub spikes_left_out: u64,
    /// Segments with at least `min_passes` passes (those ranked in `frame_fatigue_segments`).
    pub segments_ranked: usize,
    pub min_passes: u64,
    /// Every segment with a pass, by segment number (`vs_network` as in `frame_fatigue_segments`).
    pub segments: Vec<SegmentFrameFatigue>,
}

/// Credit one cycle of metric `m` closed at `at`.
#[inline(always)]
fn credit(
    sn: &Damage,
    c: Cycle,
    m: usize,
    at: Place,
    tally: &mut Tally,
    segments: &mut Vec<SegmentDamage>,
    network: &mut Network,
) {
    let d = sn.of(c);
    tally.damage[m] += d;
    tally.cycles[m] += c.count;
    add_day(&mut tally.days, at.day, d);
    if at.segment == OFF {
        network.off_segments[m] += d;
    } else if at.segment == SEQUENCE_END {
        network.sequence_ends[m] += d;
    } else {
        let k = at.segment as usize;
        if k >= segments.len() {
            segments.resize(k + 1, SegmentDamage::default());
        }
        segments[k].damage[m] += d;
    }
}

fn add_day(days: &mut VecDeque<(i64, f64)>, day: i64, d: f64) {
    match days.back_mut() {
        Some((last, v)) if *last == day => *v += d,
        Some((last, _)) if *last > day => {
            // Time went back (a new sequence): an earlier day still kept, or one before them all.
            let at = days.partition_point(|e| e.0 < day);
            if days.get(at).is_some_and(|e| e.0 == day) {
                days[at].1 += d;
            } else if at > 0 || days.len() < DAYS_KEPT {
                days.insert(at, (day, d));
                if days.len() > DAYS_KEPT {
                    days.pop_front();
                }
            } // else older than every day kept, with all kept: in the total only
        }
        _ => {
            days.push_back((day, d));
            if days.len() > DAYS_KEPT {
                days.pop_front();
            }
        }
    }
}

/// YYYY-MM-DD of a day number.
fn format_day(days_since_epoch: i64) -> String {
    jiff::civil::Date::new(1970, 1, 1)
        .ok()
        .and_then(|d| d.checked_add(jiff::Span::new().days(days_since_epoch)).ok())
        .map_or_else(|| days_since_epoch.to_string(), |d| d.to_string())
}

impl FrameFatigue {
    /// None with `frame_fatigue.enabled = false`.
    pub fn new(config: &Config, n_trucks: usize) -> Option<FrameFatigue> {
        let c = &config.frame_fatigue;
        if !c.enabled {
            return None;
        }
        let sn = SnCurve::new(c.slope_m, c.reference_range_kpa, c.reference_cycles)
            .expect("frame_fatigue's curve is checked by the config's validation");
        let gate_kpa = c.min_range_kpa;
        Some(FrameFatigue {
            max_gap_ms: (config.thresholds.max_sample_gap_s * 1000.0) as i64,
            spike_kpa: config.incidents.spike_kpa as f32,
            min_passes: c.min_passes,
            trucks: vec![
                TruckState {
                    counters: std::array::from_fn(|_| Counter(Rainflow::new(gate_kpa))),
                    held: None,
                    before: None,
                    on_segment: None,
                    tally: Tally::default(),
                };
                n_trucks
            ],
            books: Books {
                sn: Damage::new(sn),
                gate_kpa,
                clock: DayClock::new(
                    jiff::tz::TimeZone::get(&config.time_zone).unwrap_or(jiff::tz::TimeZone::UTC),
                ),
                segments: Vec::new(),
                network: Network::default(),
                turns: Vec::new(),
                n_turns: 0,
            },
        })
    }

    /// One batch; `segments` holds each sample's segment (`u32::MAX` off the network), or is empty
    /// with segments off.
    pub fn feed(&mut self, batch: &[StrutSample], derived: &[Derived], segments: &[u32]) {
        for (i, (s, d)) in batch.iter().zip(derived).enumerate() {
            let seg = segments.get(i).copied().unwrap_or(OFF);
            self.sample(s, d, seg);
        }
        self.add_turns();
    }

    /// The turning points of the samples counted so far added to their counters, in the order they
    /// came (every truck's), so that each cycle is credited as if counted at its sample.
    fn add_turns(&mut self) {
        let books = &mut self.books;
        let (sn, segments, network) = (&books.sn, &mut books.segments, &mut books.network);
        for t in &books.turns[..books.n_turns] {
            let at = Place {
                segment: t.segment,
                day: t.day as i64,
            };
            let st = &mut self.trucks[t.counter as usize / 3];
            let (m, tally) = (t.counter as usize % 3, &mut st.tally);
            st.counters[m].0.add_turning_point(t.point as f64, |c| {
                credit(sn, c, m, at, tally, segments, network)
            });
        }
        books.n_turns = 0;
    }

    fn sample(&mut self, s: &StrutSample, d: &Derived, seg: u32) {
        let load = s.load();
        let st = &mut self.trucks[s.truck as usize];
        let books = &mut self.books;
        if seg != OFF {
            // Counted without a branch on it: with the fleet's samples interleaved, whether this one
            // starts a pass looked random to the processor.
            let (prev, at) = st.on_segment.unwrap_or((OFF, i64::MIN));
            let same_pass = (prev == seg) & (s.time_ms.saturating_sub(at) < PASS_GAP_MS);
            let k = seg as usize;
            if k >= books.segments.len() {
                books.segments.resize(k + 1, SegmentDamage::default());
            }
            books.segments[k].passes += (!same_pass) as u64;
            st.on_segment = Some((seg, s.time_ms));
        }
        let t = &d.torsion;
        let next = Held {
            time_ms: s.time_ms,
            load,
            segment: seg,
            strut_kpa: s.strut_kpa,
            torsion_kpa: [t.rack_kpa, t.pitch_kpa, t.roll_kpa],
        };
        if let Some(h) = st.held.take() {
            let dt = s.time_ms - h.time_ms;
            if dt < 0 || dt > self.max_gap_ms || load != h.load {
                // The held sample is the sequence's last: no neighbour after it to judge it by.
                books.count(s.truck, st, &h);
                st.held = Some(next);
                self.add_turns();
                let (st, books) = (&mut self.trucks[s.truck as usize], &mut self.books);
                books.end_sequence(st, h.time_ms);
                return;
            } else if st
                .before
                .is_some_and(|a| is_spike(&a, &h.strut_kpa, &next.strut_kpa, self.spike_kpa))
            {
                books.network.spikes += 1;
            } else {
                books.count(s.truck, st, &h);
                st.before = Some(h.strut_kpa);
            }
        }
        st.held = Some(next);
    }

    /// End of the input of the trucks `only` picks: their held sample counts, their residues count as
    /// half cycles, and their counts start again.
    pub fn finish(&mut self, only: &dyn Fn(u32) -> bool) {
        for t in 0..self.trucks.len() {
            if !only(t as u32) {
                continue;
            }
            if let Some(h) = self.trucks[t].held.take() {
                self.books.count(t as u32, &mut self.trucks[t], &h);
                self.add_turns();
                self.books.end_sequence(&mut self.trucks[t], h.time_ms);
            }
        }
    }

    /// A truck's damage so far (the residue of its sequence in progress not yet counted).
    pub fn truck(&self, truck: u32) -> TruckFrameFatigue {
        let t = &self.trucks[truck as usize].tally;
        let [rack, pitch, roll] = t.damage;
        TruckFrameFatigue {
            damage_to_date: rack + pitch + roll,
            rack,
            pitch,
            roll,
            cycles: t.cycles.iter().sum(),
            per_day: t
                .days
                .iter()
                .map(|&(day, damage)| DayDamage {
                    day: format_day(day),
                    damage,
                })
                .collect(),
        }
    }

    /// Segments with at least `min_passes` passes, the most damage per pass first, at most `n`;
    /// `names` gives a segment's route and index (None: not a segment of the map, left out).
    pub fn worst_segments(
        &self,
        n: usize,
        names: &dyn Fn(usize) -> Option<(String, usize)>,
    ) -> Vec<SegmentFrameFatigue> {
        let mut v = self.segment_figures(self.min_passes, names);
        v.sort_by(|a, b| {
            b.damage_per_pass
                .total_cmp(&a.damage_per_pass)
                .then(a.segment.cmp(&b.segment))
        });
        v.truncate(n);
        v
    }

    /// Every segment with at least `min_passes` passes (and a name), by segment number.
    fn segment_figures(
        &self,
        min_passes: u64,
        names: &dyn Fn(usize) -> Option<(String, usize)>,
    ) -> Vec<SegmentFrameFatigue> {
        let network = self.network_per_pass();
        self.books
            .segments
            .iter()
            .enumerate()
            .filter(|(_, s)| s.passes >= min_passes.max(1))
            .filter_map(|(k, s)| {
                let (route, index) = names(k)?;
                let damage: f64 = s.damage.iter().sum();
                let per_pass = damage / s.passes as f64;
                Some(SegmentFrameFatigue {
                    segment: k,
                    route,
                    index,
                    passes: s.passes,
                    damage,
                    damage_per_pass: per_pass,
                    vs_network: if network > 0.0 {
                        per_pass / network
                    } else {
                        0.0
                    },
                })
            })
            .collect()
    }

    /// All segments' damage over all their passes.
    fn network_per_pass(&self) -> f64 {
        let passes: u64 = self.books.segments.iter().map(|s| s.passes).sum();
        let damage: f64 = self.books.segments.iter().flat_map(|s| s.damage).sum();
        if passes > 0 {
            damage / passes as f64
        } else {
            0.0
        }
    }

    /// A segment's (passes, damage rack + pitch + roll); (0, 0) for one never seen.
    pub fn segment(&self, segment: usize) -> (u64, f64) {
        self.books
            .segments
            .get(segment)
            .map_or((0, 0.0), |s| (s.passes, s.damage.iter().sum()))
    }

    /// The fleet's figures; `names` as for [`FrameFatigue::worst_segments`].
    pub fn fleet(&self, names: &dyn Fn(usize) -> Option<(String, usize)>) -> FleetFrameFatigue {
        let on_segments: f64 = self.books.segments.iter().flat_map(|s| s.damage).sum();
        let off_segments: f64 = self.books.network.off_segments.iter().sum();
        let sequence_ends: f64 = self.books.network.sequence_ends.iter().sum();
        FleetFrameFatigue {
            slope_m: self.books.sn.sn.slope_m,
            reference_range_kpa: self.books.sn.sn.reference_range,
            reference_cycles: self.books.sn.sn.reference_cycles,
            min_range_kpa: self.books.gate_kpa,
            damage_to_date: self.trucks.iter().flat_map(|t| t.tally.damage).sum(),
            on_segments,
            off_segments,
            sequence_ends,
            spikes_left_out: self.books.network.spikes,
            segments_ranked: self
                .books
                .segments
                .iter()
                .filter(|s| s.passes >= self.min_passes)
                .count(),
            min_passes: self.min_passes,
            segments: self.segment_figures(1, names),
        }
    }

    pub fn save_state(&self, out: &mut Vec<u8>) {
        debug_assert_eq!(self.books.n_turns, 0, "a snapshot between batches only");
        Snap::save(&self.trucks, out);
        Snap::save(&self.books.segments, out);
        Snap::save(&self.books.network, out);
    }

    pub fn load_state(&mut self, r: &mut Reader<'_>) -> Result<(), SnapError> {
        self.trucks = load_exactly(r, self.trucks.len(), "frame fatigue trucks")?;
        self.books.segments = Snap::load(r)?;
        self.books.network = Snap::load(r)?;
        Ok(())
    }
}

/// The segments using up frames fastest, as a short table.
pub fn frame_table(rows: &[SegmentFrameFatigue]) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "\n{:<8} {:<8} {:>5} {:>7} {:>12} {:>14} {:>11}",
        "segment", "route", "index", "passes", "damage", "damage/pass", "vs network"
    );
    for r in rows {
        let _ = writeln!(
            s,
            "{:<8} {:<8} {:>5} {:>7} {:>12.3e} {:>14.3e} {:>11.2}",
            r.segment, r.route, r.index, r.passes, r.damage, r.damage_per_pass, r.vs_network
        );
    }
    s
}

haulmon_core::snapshot_fields!(Held {
    time_ms,
    load,
    segment,
    strut_kpa,
    torsion_kpa,
});
haulmon_core::snapshot_fields!(Tally {
    damage,
    cycles,
    days,
});
haulmon_core::snapshot_fields!(TruckState {
    counters,
    held,
    before,
    on_segment,
    tally,
});
haulmon_core::snapshot_fields!(SegmentDamage { damage, passes });
haulmon_core::snapshot_fields!(Network {
    off_segments,
    sequence_ends,
    spikes,
});

#[cfg(test)]
mod tests {
    use super::*;
    use haulmon_models::rainflow::count;
    use haulmon_models::rng::Rng;

    /// 2019-07-01 06:00 UTC (00:00 in America/Denver, the default zone, UTC-6 in July), ms.
    const T0: i64 = 1_561_960_800_000;

    /// The default config with the gate these cases were drawn for (1,000 kPa), whatever the default.
    fn config() -> Config {
        let mut c = Config::default();
        c.frame_fatigue.min_range_kpa = 1000.0;
        c
    }

    fn analyzer(n_trucks: usize) -> FrameFatigue {
        FrameFatigue::new(&config(), n_trucks).expect("on by default")
    }

    /// A sample of `truck` at `t_ms` whose rack is `rack_kpa` (pitch and roll 0).
    fn rack_sample(truck: u32, t_ms: i64, rack_kpa: f64, load: LoadState) -> StrutSample {
        let mut s = crate::testutil::sample(truck, t_ms);
        let q = (rack_kpa / 4.0) as f32;
        // rack = (lf + rr) - (rf + lr); pitch and roll cancel.
        s.strut_kpa = [5000.0 + q, 5000.0 - q, 5000.0 - q, 5000.0 + q];
        s.load_state = load as u8;
        s
    }

    fn derived(batch: &[StrutSample]) -> Vec<Derived> {
        let c = config();
        batch
            .iter()
            .map(|s| Derived::of(s, &c.truck_models["793C"]))
            .collect()
    }

    /// Feed `samples` in batches of `batch` with their segments.
    fn feed(ff: &mut FrameFatigue, samples: &[StrutSample], segs: &[u32], batch: usize) {
        for (b, s) in samples.chunks(batch).zip(segs.chunks(batch)) {
            ff.feed(b, &derived(b), s);
        }
    }

    /// Miner damage of cycles on the default curve, by `SnCurve` itself.
    fn damage(cycles: &[Cycle]) -> f64 {
        let c = config().frame_fatigue;
        let sn = SnCurve::new(c.slope_m, c.reference_range_kpa, c.reference_cycles).unwrap();
        cycles.iter().map(|&c| sn.damage(c)).sum()
    }

    fn cycle(range: f64, count: f64) -> Cycle {
        Cycle {
            range,
            mean: 0.0,
            count,
        }
    }

    fn close(a: f64, b: f64) -> bool {
        ((a - b) / b).abs() < 1e-12
    }

    #[test]
    fn frame_fatigue_triangle_rack_gives_the_closed_form_damage() {
        // k periods of a triangle between ±A, 5 samples a leg, one second apart, all on segment 4;
        // batches of 7 cut the periods anywhere.
        let (a, k) = (3000.0, 40);
        let samples: Vec<StrutSample> = (0..=20 * k)
            .map(|i| {
                let p = (i % 20) as f64 / 5.0; // 0..4 legs
                let tri = if p <= 1.0 {
                    p
                } else if p <= 3.0 {
                    2.0 - p
                } else {
                    p - 4.0
                };
                rack_sample(0, T0 + i as i64 * 1000, a * tri, LoadState::Empty)
            })
            .collect();
        let segs = vec![4; samples.len()];
        let mut ff = analyzer(1);
        feed(&mut ff, &samples, &segs, 7);
        ff.finish(&|_| true);
        // Closed form: k - 1 full cycles of 2A while streaming; at the end the residue 0, A, -A and the
        // last sample 0 are half cycles of A, 2A and A. N(S) = 2e6 (17,000 / S)^3.
        let n = |s: f64| 2e6 * (17_000.0 / s).powi(3);
        let expected = (k as f64 - 1.0 + 0.5) / n(2.0 * a) + 2.0 * 0.5 / n(a);
        let t = ff.truck(0);
        assert!(close(t.damage_to_date, expected), "{t:?} vs {expected}");
        assert!(close(t.rack, expected));
        assert_eq!((t.pitch, t.roll), (0.0, 0.0));
        assert_eq!(t.cycles, k as f64 - 1.0 + 1.5);
        // The full cycles on the segment, the halves of the residue on none.
        let (passes, on_seg) = ff.segment(4);
        assert_eq!(passes, 1);
        assert!(close(on_seg, (k as f64 - 1.0) / n(2.0 * a)));
        let f = ff.fleet(&|k| Some(("ore".into(), k)));
        assert!(close(f.sequence_ends, 0.5 / n(2.0 * a) + 1.0 / n(a)));
        assert_eq!(f.off_segments, 0.0);
        assert_eq!(t.per_day.len(), 1);
        assert_eq!(t.per_day[0].day, "2019-07-01");
        assert!(close(t.per_day[0].damage, expected));
    }

    #[test]
    fn frame_fatigue_cycles_go_to_the_segment_of_the_sample_that_closes_them() {
        // ASTM-style nested cycle: 4 -> 6 reverses on segment 1 and closes when the signal climbs back
        // from 0 past the gate, at sample 5 on segment 3.
        let rack = [0.0, 10.0, 4.0, 6.0, 0.0, 10.0, 9.5].map(|v| v * 1000.0);
        let run = |segs: [u32; 7]| {
            let samples: Vec<StrutSample> = rack
                .iter()
                .enumerate()
                .map(|(i, &r)| rack_sample(0, T0 + i as i64 * 1000, r, LoadState::Loaded))
                .collect();
            let mut ff = analyzer(1);
            feed(&mut ff, &samples, &segs, 3);
            ff.finish(&|_| true);
            ff
        };
        let ff = run([0, 0, 1, 1, 2, 3, 4]);
        let small = damage(&[cycle(2000.0, 1.0)]);
        assert!(close(ff.segment(3).1, small));
        for k in [0, 1, 2, 4] {
            assert_eq!(ff.segment(k), (1, 0.0), "segment {k}");
        }
        // The end of input closes 0 -> 10 -> 0 -> 10 as one full cycle and a half: the residue's, no
        // segment's.
        let f = ff.fleet(&|k| Some(("ore".into(), k)));
        let big = damage(&[cycle(10_000.0, 1.0), cycle(10_000.0, 0.5)]);
        assert!(close(f.sequence_ends, big));
        assert!(close(ff.truck(0).damage_to_date, small + big));
        // Sample 5 off every segment: the small cycle is off the network.
        let ff = run([0, 0, 1, 1, 2, OFF, 4]);
        assert_eq!(ff.segment(3), (0, 0.0));
        let f = ff.fleet(&|k| Some(("ore".into(), k)));
        assert!(close(f.off_segments, small));
        assert_eq!(f.on_segments, 0.0);
    }

    #[test]
    fn frame_fatigue_a_gap_or_a_load_change_starts_a_new_sequence() {
        let first = [0.0, 4000.0, -4000.0, 4000.0];
        let second = [-4000.0, 4000.0, -4000.0, 0.0];
        let separate = damage(&count(first, 1000.0)) + damage(&count(second, 1000.0));
        let joint = damage(&count(first.into_iter().chain(second), 1000.0));
        assert!(
            joint > separate * 1.1,
            "the joined history has other cycles"
        );
        // Local 23:59:50 on July 1 and on: the first sequence ends on July 1, the second (after the gap)
        // is July 2's.
        let t1 = T0 + 86_400_000 - 10_000;
        let cases = [
            ("gap", 11_000, LoadState::Empty, 2),
            ("load change", 1000, LoadState::Loaded, 1),
        ];
        for (what, step_ms, second_load, days) in cases {
            let mut samples: Vec<StrutSample> = first
                .iter()
                .enumerate()
                .map(|(i, &r)| rack_sample(0, t1 + i as i64 * 1000, r, LoadState::Empty))
                .collect();
            let t2 = t1 + 3000 + step_ms;
            samples.extend(
                second
                    .iter()
                    .enumerate()
                    .map(|(i, &r)| rack_sample(0, t2 + i as i64 * 1000, r, second_load)),
            );
            let mut ff = analyzer(1);
            feed(&mut ff, &samples, &[7; 8], 8);
            ff.finish(&|_| true);
            let t = ff.truck(0);
            assert!(close(t.damage_to_date, separate), "{what}: {t:?}");
            assert_eq!(t.per_day.len(), days, "{what}");
            assert_eq!(t.per_day[0].day, "2019-07-01");
            if days == 2 {
                assert!(close(t.per_day[0].damage, damage(&count(first, 1000.0))));
                assert_eq!(t.per_day[1].day, "2019-07-02");
            }
        }
    }

    #[test]
    fn frame_fatigue_keeps_the_last_62_days_and_the_whole_total() {
        let mut ff = analyzer(1);
        for day in 0..70 {
            let t = T0 + day * 86_400_000 + 12 * 3_600_000;
            let samples: Vec<StrutSample> = [0.0, 3000.0, -3000.0, 3000.0, 0.0]
                .iter()
                .enumerate()
                .map(|(i, &r)| rack_sample(0, t + i as i64 * 1000, r, LoadState::Empty))
                .collect();
            feed(&mut ff, &samples, &[0; 5], 5);
        }
        ff.finish(&|_| true);
        let t = ff.truck(0);
        assert_eq!(t.per_day.len(), DAYS_KEPT);
        assert_eq!(t.per_day[0].day, "2019-07-09");
        assert_eq!(t.per_day.last().unwrap().day, "2019-09-08");
        let kept: f64 = t.per_day.iter().map(|d| d.damage).sum();
        assert!(kept > 0.0 && kept < t.damage_to_date);
        assert!(close(kept, t.damage_to_date * 62.0 / 70.0));
    }

    #[test]
    fn frame_fatigue_counts_passes_as_the_segment_analyzer() {
        let mut ff = analyzer(2);
        let at = |truck, s: i64, seg| {
            (
                rack_sample(truck, T0 + s * 1000, 0.0, LoadState::Empty),
                seg,
            )
        };
        let v = [
            at(0, 0, 5),
            at(0, 1, 5),
            at(1, 2, 5), // another truck: its own pass
            at(0, 3, OFF),
            at(0, 30, 5), // back within a minute: the same pass
            at(0, 95, 5), // over a minute later: a new one
            at(0, 96, 6),
        ];
        let (samples, segs): (Vec<_>, Vec<_>) = v.into_iter().unzip();
        feed(&mut ff, &samples, &segs, 2);
        assert_eq!(ff.segment(5).0, 3);
        assert_eq!(ff.segment(6).0, 1);
        assert_eq!(ff.segment(9), (0, 0.0));
    }

    #[test]
    fn frame_fatigue_leaves_single_sample_spikes_out() {
        let rack: Vec<f64> = (0..40).map(|i| 3000.0 * (i as f64 * 0.7).sin()).collect();
        let samples = |spike: Option<(usize, [f32; 4])>| -> Vec<StrutSample> {
            rack.iter()
                .enumerate()
                .map(|(i, &r)| {
                    let mut s = rack_sample(0, T0 + i as i64 * 1000, r, LoadState::Loaded);
                    if let Some((_, add)) = spike.filter(|(at, _)| *at == i) {
                        for k in 0..4 {
                            s.strut_kpa[k] += add[k];
                        }
                    }
                    s
                })
                .collect()
        };
        let run = |v: Vec<StrutSample>| {
            let mut ff = analyzer(1);
            feed(&mut ff, &v, &[1; 40], 9);
            ff.finish(&|_| true);
            (ff.truck(0).damage_to_date, ff.books.network.spikes)
        };
        let (clean, none) = run(samples(None));
        assert_eq!(none, 0);
        // +15,000 kPa on LR at one sample: left out, the count as without it.
        let (spiked, one) = run(samples(Some((17, [0.0, 0.0, 15_000.0, 0.0]))));
        assert_eq!((spiked, one), (clean, 1));
        // The same jump with another strut following it (a genuine hit): counted.
        let (hit, zero) = run(samples(Some((17, [0.0, 8000.0, 15_000.0, 0.0]))));
        assert_eq!(zero, 0);
        assert!(hit > 2.0 * clean, "{hit} vs {clean}");
    }

    #[test]
    fn frame_fatigue_snapshot_round_trip_continues_identically() {
        let mut rng = Rng::new(3);
        let mut samples = Vec::new();
        let mut segs = Vec::new();
        let mut t = T0;
        for i in 0..3000 {
            let truck = (i % 3) as u32;
            // Gaps now and then, load changes every 400 samples.
            t += if i % 250 == 0 { 30_000 } else { 400 };
            let load = if (i / 400) % 2 == 0 {
                LoadState::Empty
            } else {
                LoadState::Loaded
            };
            let mut s = rack_sample(truck, t, 0.0, load);
            for k in 0..4 {
                s.strut_kpa[k] = 6000.0 + 2500.0 * rng.normal() as f32;
            }
            samples.push(s);
            segs.push(if i % 97 < 5 {
                OFF
            } else {
                (i / 40 % 30) as u32
            });
        }
        let mut whole = analyzer(3);
        feed(&mut whole, &samples, &segs, 64);
        let mut first = analyzer(3);
        feed(&mut first, &samples[..1700], &segs[..1700], 64);
        let mut bytes = Vec::new();
        first.save_state(&mut bytes);
        let mut resumed = analyzer(3);
        let mut r = Reader::new(&bytes);
        resumed.load_state(&mut r).unwrap();
        assert_eq!(r.remaining(), 0);
        let mut again = Vec::new();
        resumed.save_state(&mut again);
        assert_eq!(again, bytes, "load and save give the same bytes");
        feed(&mut resumed, &samples[1700..], &segs[1700..], 64);
        let (mut a, mut b) = (Vec::new(), Vec::new());
        whole.save_state(&mut a);
        resumed.save_state(&mut b);
        assert_eq!(a, b, "the resumed state is the uninterrupted one");
        assert_eq!(whole.trucks, resumed.trucks);
        whole.finish(&|_| true);
        resumed.finish(&|_| true);
        let names = |k: usize| Some(("ore".to_string(), k));
        assert_eq!(whole.fleet(&names), resumed.fleet(&names));
        assert!(whole.fleet(&names).damage_to_date > 0.0);
        // A snapshot cut short does not load.
        let mut short = analyzer(3);
        assert!(short
            .load_state(&mut Reader::new(&bytes[..bytes.len() / 2]))
            .is_err());
    }
}
