//! Rainflow cycle counting (ASTM E1049-85, section 5.4.4) and Miner's-rule fatigue damage with a Basquin
//! S-N curve, for the frame of a haul truck fed one sample (stress, strain or load) at a time.
//!
//! [`Rainflow`] turns the samples into turning points and counts a full cycle as soon as one closes, by
//! the four-point rule; per range and mean this gives the same counts as the standard's three-point
//! procedure (McInnes and Meehan, Int. J. Fatigue, 2008; the tests check it against the standard's steps
//! written out). What has not closed stays in a residue, which [`Rainflow::finish`] counts as half cycles
//! (the standard's step 6). Memory is the residue only, at most [`MAX_RESIDUE`] points.
//!
//! [`SnCurve::damage`] is Miner's rule: a cycle of range S uses 1/N(S) of the life, a half cycle half of
//! that. The sum is a relative index unless the curve is calibrated for the frame's detail: the rule
//! ignores the order of the loads, and the sum at failure scatters widely around 1 (the IIW
//! recommendations design to 0.5 under variable amplitude). The curve is the caller's business; m = 3 is the slope of the IIW and Eurocode 3 (EN 1993-1-9) FAT classes for welded
//! steel, whose reference range is the FAT value in MPa at 2e6 cycles. Ranges and means are in the units
//! of the samples.

/// Residue length, in turning points, past which the oldest is counted and dropped (see [`Rainflow`]).
pub const MAX_RESIDUE: usize = 4096;

/// One counted cycle, in the units of the samples.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cycle {
    /// Peak minus valley, >= 0.
    pub range: f64,
    /// (peak + valley) / 2.
    pub mean: f64,
    /// 1.0 for a full cycle, 0.5 for a half cycle.
    pub count: f64,
}

impl Cycle {
    fn new(a: f64, b: f64, count: f64) -> Cycle {
        Cycle {
            range: (a - b).abs(),
            mean: 0.5 * (a + b),
            count,
        }
    }
}

/// `if c { a } else { b }` by a conditional move, never a branch: on a rough road `c` (whether the
/// signal made a new extreme or reversed) is as good as random, and the compiler turned every plain
/// form of this select (`if`, `select_unpredictable`, bit masks) into a branch, mispredicted about every
/// other sample.
#[inline(always)]
fn pick(c: bool, a: f64, b: f64) -> f64 {
    #[cfg(target_arch = "x86_64")]
    {
        let mut r = b.to_bits();
        // SAFETY: a test and a conditional move between registers: no memory, stack or flags the
        // compiler relies on are touched (`nomem`, `nostack`; the flags are declared clobbered by
        // default).
        unsafe {
            std::arch::asm!(
                "test {c:e}, {c:e}",
                "cmovnz {r}, {a}",
                c = in(reg) c as u32,
                a = in(reg) a.to_bits(),
                r = inout(reg) r,
                options(pure, nomem, nostack),
            );
        }
        f64::from_bits(r)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        std::hint::select_unpredictable(c, a, b)
    }
}

/// Where the signal is between turning points.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Trend {
    Empty,
    /// No turning point yet: the samples so far span [lo, hi], no more than the gate.
    Start {
        lo: f64,
        hi: f64,
    },
    /// Heading up (`dir` 1) or down (`dir` -1); `extreme` is the highest (lowest) sample since the last
    /// turning point, not yet confirmed.
    Moving {
        dir: f64,
        extreme: f64,
    },
}

/// Streaming rainflow counter. All state is plain data, so a clone is a snapshot.
///
/// The residue is a run of ranges first growing, then shrinking (any other pattern closes a cycle).
/// A steadily growing or decaying oscillation adds a point per reversal, so past `max_residue` points
/// the oldest is counted as a half cycle and dropped. While the oldest range is smaller than the next
/// one this changes nothing: those two points can never be part of a full cycle, so the range would be
/// a half cycle at the end anyway. Only a residue that is shrinking throughout (more than `max_residue` reversals, each smaller than the last) changes it: a
/// later larger excursion then counts the dropped ranges as half cycles instead of full ones.
#[derive(Debug, Clone, PartialEq)]
pub struct Rainflow {
    min_range: f64,
    max_residue: usize,
    residue: Vec<f64>,
    trend: Trend,
}

impl Rainflow {
    /// A counter with the residue capped at [`MAX_RESIDUE`]. `min_range` (units of the samples) is a
    /// hysteresis gate: a reversal counts only once the signal has come back from its extreme by more than
    /// it, so sensor noise smaller than the gate makes no cycles and every counted range is larger than
    /// the gate. 0 (or negative, or NaN) counts every strict reversal; repeated equal samples never count.
    pub fn new(min_range: f64) -> Rainflow {
        Rainflow::with_max_residue(min_range, MAX_RESIDUE)
    }

    /// As [`Rainflow::new`] with another cap on the residue (at least 2 points).
    pub fn with_max_residue(min_range: f64, max_residue: usize) -> Rainflow {
        let min_range = min_range.max(0.0);
        Rainflow {
            min_range,
            max_residue: max_residue.max(2),
            residue: Vec::new(),
            trend: Trend::Empty,
        }
    }

    /// Feeds one sample; `sink` gets each cycle it closes (full cycles, and half cycles at the cap).
    /// Non-finite samples are skipped: a dropout is not a reversal.
    #[inline]
    pub fn push(&mut self, x: f64, mut sink: impl FnMut(Cycle)) {
        if let (p, true) = self.step(x) {
            self.turn(p, &mut sink);
        }
    }

    /// [`Rainflow::push`] in two halves: the sample's step along the trend, which returns the turning
    /// point it confirms (a reversal past the gate) as `(point, true)`, or `(_, false)`, without
    /// counting it; then [`Rainflow::add_turning_point`] with each point, in order, at once or later.
    /// A caller with many counters can so take the steps of a whole batch without a branch on each
    /// reversal (on a rough road nearly every other sample reverses, at random, and a branch on it was
    /// mispredicted about half the time) and count the points after. Between the two halves the counter
    /// is in no state to snapshot, finish or restart: add the points first.
    #[inline]
    pub fn step(&mut self, x: f64) -> (f64, bool) {
        if !x.is_finite() {
            return (0.0, false);
        }
        let gate = self.min_range;
        // Heading up or down, the common case: one code path for both, the signal's sign flipped while
        // falling, and the new state picked without a branch ([`pick`]).
        if let Trend::Moving { dir, extreme } = self.trend {
            let (y, e) = (dir * x, dir * extreme);
            // A reversal past the gate; a new extreme (y > e) is never one, the gate being >= 0.
            let reversal = e - y > gate;
            let moves = reversal | (y > e);
            self.trend = Trend::Moving {
                dir: f64::from_bits(dir.to_bits() ^ ((reversal as u64) << 63)),
                extreme: pick(moves, x, extreme),
            };
            return (extreme, reversal);
        }
        let (trend, turned) = match self.trend {
            Trend::Empty => (Trend::Start { lo: x, hi: x }, None),
            Trend::Start { lo, hi } if x > hi && x - lo > gate => (
                Trend::Moving {
                    dir: 1.0,
                    extreme: x,
                },
                Some(lo),
            ),
            Trend::Start { lo, hi } if x < lo && hi - x > gate => (
                Trend::Moving {
                    dir: -1.0,
                    extreme: x,
                },
                Some(hi),
            ),
            Trend::Start { lo, hi } => (
                Trend::Start {
                    lo: lo.min(x),
                    hi: hi.max(x),
                },
                None,
            ),
            t @ Trend::Moving { .. } => (t, None),
        };
        self.trend = trend;
        (turned.unwrap_or(0.0), turned.is_some())
    }

    /// The second half of [`Rainflow::push`]: a turning point [`Rainflow::step`] returned, counted;
    /// `sink` gets the cycles it closes.
    #[inline]
    pub fn add_turning_point(&mut self, p: f64, mut sink: impl FnMut(Cycle)) {
        self.turn(p, &mut sink);
    }

    /// Adds a turning point and counts what it closes: the middle range of the last four points is a full
    /// cycle when it is no larger than the ranges on either side of it.
    fn turn(&mut self, p: f64, sink: &mut impl FnMut(Cycle)) {
        let r = &mut self.residue;
        r.push(p);
        let mut n = r.len();
        while n >= 4 {
            let (a, b, c, d) = (r[n - 4], r[n - 3], r[n - 2], r[n - 1]);
            let inner = (c - b).abs();
            if inner > (b - a).abs() || inner > (d - c).abs() {
                break;
            }
            sink(Cycle::new(b, c, 1.0));
            // b and c go, d takes b's place.
            r[n - 3] = d;
            n -= 2;
            r.truncate(n);
        }
        if n > self.max_residue {
            // Rare (a residue shrinking throughout), so the shift of a Vec costs less than a deque's
            // indexing on every turn.
            let oldest = r.remove(0);
            sink(Cycle::new(oldest, r[0], 0.5));
        }
    }

    /// What the count adds if the record ended now: the extreme in progress becomes the last turning
    /// point (it may close cycles), then each range of the residue is a half cycle. The counter is left as
    /// it is, so damage to date can be reported while counting goes on.
    pub fn finish(&self, mut sink: impl FnMut(Cycle)) {
        let mut end = self.clone();
        if let Some(p) = self.pending() {
            end.turn(p, &mut sink);
        }
        for (a, b) in end.residue.iter().zip(end.residue.iter().skip(1)) {
            sink(Cycle::new(*a, *b, 0.5));
        }
    }

    /// [`Rainflow::finish`], then a new count from no sample (the residue's memory kept): the end of one
    /// record and the start of the next.
    pub fn restart(&mut self, mut sink: impl FnMut(Cycle)) {
        if let Some(p) = self.pending() {
            self.turn(p, &mut sink);
        }
        for w in self.residue.windows(2) {
            sink(Cycle::new(w[0], w[1], 0.5));
        }
        self.residue.clear();
        self.trend = Trend::Empty;
    }

    /// Turning points not yet closed into full cycles, oldest first.
    pub fn residue(&self) -> &[f64] {
        &self.residue
    }

    /// The peak or valley the signal is heading to, not yet confirmed by a reversal past the gate.
    pub fn pending(&self) -> Option<f64> {
        match self.trend {
            Trend::Moving { extreme, .. } => Some(extreme),
            Trend::Empty | Trend::Start { .. } => None,
        }
    }

    /// The hysteresis gate, units of the samples.
    pub fn min_range(&self) -> f64 {
        self.min_range
    }

    /// The whole state as plain values, for a snapshot; [`Rainflow::from_state`] brings it back equal.
    pub fn state(&self) -> RainflowState {
        let (trend, values) = match self.trend {
            Trend::Empty => (0, [0.0, 0.0]),
            Trend::Start { lo, hi } => (1, [lo, hi]),
            Trend::Moving { dir, extreme } if dir > 0.0 => (2, [extreme, 0.0]),
            Trend::Moving { extreme, .. } => (3, [extreme, 0.0]),
        };
        RainflowState {
            min_range: self.min_range,
            max_residue: self.max_residue,
            residue: self.residue.clone(),
            trend,
            trend_values: values,
        }
    }

    /// A counter from [`Rainflow::state`]; None for a state no counter can be in (a trend tag above 3, a
    /// negative or NaN gate, a cap under 2, a residue over its cap).
    pub fn from_state(s: RainflowState) -> Option<Rainflow> {
        let [a, b] = s.trend_values;
        let trend = match s.trend {
            0 => Trend::Empty,
            1 => Trend::Start { lo: a, hi: b },
            2 => Trend::Moving {
                dir: 1.0,
                extreme: a,
            },
            3 => Trend::Moving {
                dir: -1.0,
                extreme: a,
            },
            _ => return None,
        };
        let valid = s.min_range >= 0.0 && s.max_residue >= 2 && s.residue.len() <= s.max_residue;
        valid.then_some(Rainflow {
            min_range: s.min_range,
            max_residue: s.max_residue,
            residue: s.residue,
            trend,
        })
    }
}

/// A [`Rainflow`] counter's state as plain values (see [`Rainflow::state`]).
#[derive(Debug, Clone, PartialEq)]
pub struct RainflowState {
    pub min_range: f64,
    pub max_residue: usize,
    /// Turning points not yet closed, oldest first.
    pub residue: Vec<f64>,
    /// 0 no sample yet, 1 no turning point yet (`trend_values` = [lo, hi]), 2 rising to the peak
    /// `trend_values[0]`, 3 falling to the valley `trend_values[0]`.
    pub trend: u8,
    pub trend_values: [f64; 2],
}

/// All cycles of a whole record: streamed, then the residue as half cycles.
pub fn count(samples: impl IntoIterator<Item = f64>, min_range: f64) -> Vec<Cycle> {
    let mut counter = Rainflow::new(min_range);
    let mut cycles = Vec::new();
    for x in samples {
        counter.push(x, |c| cycles.push(c));
    }
    counter.finish(|c| cycles.push(c));
    cycles
}

/// Basquin S-N curve, N(S) = reference_cycles · (reference_range / S)^slope_m, S a range in the units of
/// the cycles (MPa for stresses). Build it with [`SnCurve::new`], or call [`SnCurve::validate`] on a
/// literal: the damage of an invalid curve means nothing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SnCurve {
    /// m, the negative inverse slope of the log-log line (3 for welded steel details).
    pub slope_m: f64,
    /// The range at which the life is `reference_cycles` (for a FAT class, the class in MPa).
    pub reference_range: f64,
    /// Cycles to failure at `reference_range` (2e6 for a FAT class).
    pub reference_cycles: f64,
    /// Ranges below this do no damage (an endurance limit); 0 for none. A hard cutoff is unconservative
    /// under variable amplitude, where the standards bend the line to a shallower slope instead, so leave
    /// it at 0 unless the detail's data say otherwise.
    pub cutoff_range: f64,
}

/// An S-N curve parameter out of its domain.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum SnCurveError {
    #[error("{name} must be a positive finite number, got {value}")]
    NotPositive { name: &'static str, value: f64 },
    #[error("cutoff_range must be a finite number >= 0, got {0}")]
    Cutoff(f64),
}

impl SnCurve {
    /// A validated curve without a cutoff.
    pub fn new(
        slope_m: f64,
        reference_range: f64,
        reference_cycles: f64,
    ) -> Result<SnCurve, SnCurveError> {
        let curve = SnCurve {
            slope_m,
            reference_range,
            reference_cycles,
            cutoff_range: 0.0,
        };
        curve.validate()?;
        Ok(curve)
    }

    pub fn validate(&self) -> Result<(), SnCurveError> {
        let params = [
            ("slope_m", self.slope_m),
            ("reference_range", self.reference_range),
            ("reference_cycles", self.reference_cycles),
        ];
        for (name, value) in params {
            if !(value > 0.0 && value.is_finite()) {
                return Err(SnCurveError::NotPositive { name, value });
            }
        }
        if !(self.cutoff_range >= 0.0 && self.cutoff_range.is_finite()) {
            return Err(SnCurveError::Cutoff(self.cutoff_range));
        }
        Ok(())
    }

    /// N(S), cycles to failure at range S; infinite at S = 0 and below the cutoff.
    pub fn cycles_to_failure(&self, range: f64) -> f64 {
        if range <= 0.0 || range < self.cutoff_range {
            return f64::INFINITY;
        }
        self.reference_cycles * (self.reference_range / range).powf(self.slope_m)
    }

    /// Miner damage of one counted cycle, count / N(range) (dimensionless; 1 is the curve's life).
    pub fn damage(&self, cycle: Cycle) -> f64 {
        if cycle.range < self.cutoff_range {
            return 0.0;
        }
        cycle.count * (cycle.range / self.reference_range).powf(self.slope_m)
            / self.reference_cycles
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    /// ASTM E1049-85 5.4.4 step by step, on peaks and valleys: X the newest range, Y the one before it,
    /// S the starting point (the first point kept).
    fn astm(points: &[f64]) -> Vec<Cycle> {
        let (mut kept, mut out) = (Vec::new(), Vec::new());
        for &p in points {
            kept.push(p);
            while kept.len() >= 3 {
                let n = kept.len();
                let (x, y) = (
                    (kept[n - 1] - kept[n - 2]).abs(),
                    (kept[n - 2] - kept[n - 3]).abs(),
                );
                if x < y {
                    break;
                }
                if n == 3 {
                    // Step 5: Y holds S; half a cycle, S moves on.
                    out.push(Cycle::new(kept[0], kept[1], 0.5));
                    kept.remove(0);
                } else {
                    // Step 4: one cycle, its peak and valley discarded.
                    out.push(Cycle::new(kept[n - 3], kept[n - 2], 1.0));
                    kept.drain(n - 3..n - 1);
                }
            }
        }
        out.extend(kept.windows(2).map(|w| Cycle::new(w[0], w[1], 0.5))); // step 6
        out
    }

    /// Cycles per (range, mean), halves counted as 0.5, sorted.
    fn hist(cycles: &[Cycle]) -> Vec<(f64, f64, f64)> {
        let mut h: Vec<(f64, f64, f64)> = Vec::new();
        let mut sorted = cycles.to_vec();
        sorted.sort_by(|a, b| a.range.total_cmp(&b.range).then(a.mean.total_cmp(&b.mean)));
        for c in sorted {
            match h.last_mut() {
                Some(last) if last.0 == c.range && last.1 == c.mean => last.2 += c.count,
                _ => h.push((c.range, c.mean, c.count)),
            }
        }
        h
    }

    fn ranges(cycles: &[Cycle], count: f64) -> Vec<f64> {
        let mut r: Vec<_> = cycles
            .iter()
            .filter(|c| c.count == count)
            .map(|c| c.range)
            .collect();
        r.sort_by(f64::total_cmp);
        r
    }

    fn full(range: f64, mean: f64) -> Cycle {
        Cycle {
            range,
            mean,
            count: 1.0,
        }
    }

    fn half(range: f64, mean: f64) -> Cycle {
        Cycle {
            range,
            mean,
            count: 0.5,
        }
    }

    #[test]
    fn rainflow_astm_e1049_example() {
        let history = [-2.0, 1.0, -3.0, 5.0, -1.0, 3.0, -4.0, 4.0, -2.0];
        let cycles = count(history, 0.0);
        // One full cycle, -1 to 3; the rest is half cycles.
        assert_eq!(ranges(&cycles, 1.0), [4.0]);
        assert_eq!(ranges(&cycles, 0.5), [3.0, 4.0, 6.0, 8.0, 8.0, 9.0]);
        assert_eq!(cycles.len(), 7);
        let mut table: Vec<(f64, f64)> = Vec::new();
        for (range, _, n) in hist(&cycles) {
            match table.last_mut() {
                Some(last) if last.0 == range => last.1 += n,
                _ => table.push((range, n)),
            }
        }
        assert_eq!(
            table,
            [(3.0, 0.5), (4.0, 1.5), (6.0, 0.5), (8.0, 1.0), (9.0, 0.5)]
        );
        assert_eq!(hist(&astm(&history)), hist(&cycles));
        // Streamed through ten samples a leg, each turning point held three samples: the same cycles.
        let mut dense = Vec::new();
        for w in history.windows(2) {
            dense.extend([w[0]; 3]);
            dense.extend((1..10).map(|k| w[0] + (w[1] - w[0]) * k as f64 / 10.0));
        }
        dense.push(-2.0);
        assert_eq!(count(dense, 0.0), cycles);
    }

    #[test]
    fn rainflow_four_point_matches_the_standard_on_random_histories() {
        let mut rng = Rng::new(7);
        for _ in 0..200 {
            let mut p = vec![0.0];
            for i in 0..60 {
                let step = 1.0 + (rng.next_u64() % 20) as f64;
                p.push(p[i] + if i % 2 == 0 { step } else { -step });
            }
            assert_eq!(hist(&count(p.iter().copied(), 0.0)), hist(&astm(&p)));
        }
    }

    /// The two halves of a push, the turning points of many samples held back and added later, count
    /// exactly what pushing does, with a gate and without, through starts, flat runs and NaN.
    #[test]
    fn rainflow_steps_with_turning_points_added_later_count_as_pushes() {
        let mut rng = Rng::new(23);
        for (case, gate) in [0.0, 0.5, 3.0].into_iter().cycle().take(30).enumerate() {
            let samples: Vec<f64> = (0..2000)
                .map(|k| match rng.next_u64() % 50 {
                    0 => f64::NAN,
                    1 | 2 => (k / 7) as f64,
                    _ => 10.0 * rng.uniform() - 5.0,
                })
                .collect();
            let (mut pushed, mut pushed_cycles) = (Rainflow::new(gate), Vec::new());
            let (mut stepped, mut stepped_cycles) = (Rainflow::new(gate), Vec::new());
            let mut held = Vec::new();
            for (k, &x) in samples.iter().enumerate() {
                pushed.push(x, |c| pushed_cycles.push(c));
                if let (p, true) = stepped.step(x) {
                    held.push(p);
                }
                if k % (1 + case * 37) == 0 {
                    for p in held.drain(..) {
                        stepped.add_turning_point(p, |c| stepped_cycles.push(c));
                    }
                }
            }
            for p in held.drain(..) {
                stepped.add_turning_point(p, |c| stepped_cycles.push(c));
            }
            assert_eq!(stepped_cycles, pushed_cycles, "case {case}");
            assert_eq!(stepped, pushed, "case {case}");
        }
    }

    #[test]
    fn rainflow_sine_gives_full_cycles_of_twice_the_amplitude() {
        let (a, per, k) = (60.0, 1000, 20);
        // Phase taken per period, so every peak is exactly a and every valley exactly -a.
        let x = (0..=k * per)
            .map(|i| a * (std::f64::consts::TAU * (i % per) as f64 / per as f64).sin());
        let mut counter = Rainflow::new(0.0);
        let mut cycles = Vec::new();
        for v in x {
            counter.push(v, |c| cycles.push(c));
        }
        assert_eq!(cycles, vec![full(2.0 * a, 0.0); k - 1]);
        assert_eq!(counter.residue(), &[0.0, a, -a]);
        assert_eq!(counter.pending(), Some(0.0));
        // The residue 0, a, -a, 0: half cycles of a, 2a and a.
        let mut tail = Vec::new();
        counter.finish(|c| tail.push(c));
        assert_eq!(
            tail,
            [half(a, 0.5 * a), half(2.0 * a, 0.0), half(a, -0.5 * a)]
        );
        // FAT 100 (MPa at 2e6 cycles), m = 3: D = (k - 1/2) / N(2a) + 1 / N(a), N(a) = 8 N(2a).
        let sn = SnCurve::new(3.0, 100.0, 2e6).unwrap();
        let d: f64 = cycles.iter().chain(&tail).map(|&c| sn.damage(c)).sum();
        let n_2a = 2e6 * (100.0 / (2.0 * a)).powi(3);
        let expected = (k as f64 - 0.5 + 1.0 / 8.0) / n_2a;
        assert!(
            ((d - expected) / expected).abs() < 1e-12,
            "{d} vs {expected}"
        );
    }

    #[test]
    fn rainflow_nested_cycle_counts_apart_from_the_large_one() {
        let cycles = count([0.0, 10.0, 4.0, 6.0, 0.0], 0.0);
        assert_eq!(cycles, [full(2.0, 5.0), half(10.0, 5.0), half(10.0, 5.0)]);
        // Three times over: three small cycles, three large (two full, two halves at the end).
        let three: Vec<f64> = [0.0, 10.0, 4.0, 6.0]
            .repeat(3)
            .into_iter()
            .chain([0.0])
            .collect();
        assert_eq!(
            hist(&count(three, 0.0)),
            [(2.0, 5.0, 3.0), (10.0, 5.0, 3.0)]
        );
    }

    /// Sorted cycles and the longest residue seen, with the given cap.
    fn run_capped(amplitudes: &[f64], cap: usize) -> (Vec<Cycle>, usize) {
        let mut counter = Rainflow::with_max_residue(0.0, cap);
        let (mut cycles, mut longest) = (Vec::new(), 0);
        for (j, &amp) in amplitudes.iter().enumerate() {
            counter.push(if j % 2 == 0 { amp } else { -amp }, |c| cycles.push(c));
            longest = longest.max(counter.residue().len());
        }
        counter.finish(|c| cycles.push(c));
        cycles.sort_by(|a, b| {
            let key = |c: &Cycle| (c.range, c.mean, c.count);
            key(a).partial_cmp(&key(b)).expect("finite")
        });
        (cycles, longest)
    }

    #[test]
    fn rainflow_residue_cap_bounds_memory() {
        let up = |from: i32, to: i32| (from..=to).map(f64::from).collect::<Vec<_>>();
        let down = |from: i32, to: i32| (to..=from).rev().map(f64::from).collect::<Vec<_>>();
        // Growing, shrinking, growing again (9000 reversals): every point dropped at the cap lies in the
        // growing head, so the count is exactly the uncapped one.
        let hostile = [up(1, 3000), down(2999, 1), up(2, 5000)].concat();
        let (capped, longest) = run_capped(&hostile, MAX_RESIDUE);
        let (exact, longest_exact) = run_capped(&hostile, usize::MAX);
        assert!(
            longest <= MAX_RESIDUE && longest_exact > 5000,
            "{longest} {longest_exact}"
        );
        assert!(capped == exact, "the cap changed the count");
        // Shrinking for 6000 reversals, then growing by 3 a reversal: the 1904 oldest points are dropped
        // as half cycles, which the uncapped count later closes into full cycles with the growing part.
        // Fewer full cycles, the same total count (3999.5), damage within 1e-6 (5.6e-8 here).
        let grow = (1..=2000).map(|i| f64::from(3 * i)).collect();
        let hostile = [down(6000, 1), grow].concat();
        let (capped, longest) = run_capped(&hostile, MAX_RESIDUE);
        let (exact, longest_exact) = run_capped(&hostile, usize::MAX);
        assert!(
            longest <= MAX_RESIDUE && longest_exact >= 6000,
            "{longest} {longest_exact}"
        );
        let full = |c: &[Cycle]| c.iter().filter(|c| c.count == 1.0).count();
        assert_eq!((full(&capped), full(&exact)), (2730, 3999));
        let weight = |c: &[Cycle]| c.iter().map(|c| c.count).sum::<f64>();
        assert_eq!(weight(&capped), weight(&exact));
        let sn = SnCurve::new(3.0, 100.0, 2e6).unwrap();
        let damage = |c: &[Cycle]| c.iter().map(|&c| sn.damage(c)).sum::<f64>();
        let rel = (damage(&capped) - damage(&exact)) / damage(&exact);
        assert!(rel.abs() < 1e-6, "{rel}");
    }

    #[test]
    fn rainflow_gate_ignores_noise() {
        let mut rng = Rng::new(11);
        let mut noise = move || 0.2 * rng.uniform() - 0.1;
        let quiet: Vec<f64> = (0..10_000).map(|_| noise()).collect();
        assert!(count(quiet.iter().copied(), 0.25).is_empty());
        assert!(
            count(quiet, 0.0).len() > 1000,
            "without the gate the noise counts"
        );
        // A sine of amplitude 60 over 20 periods with the same noise: only the sine's reversals count,
        // 19.5 cycles of about 120 and two halves of about 60.
        let (a, per) = (60.0, 1000);
        let x = (0..=20 * per)
            .map(|i| a * (std::f64::consts::TAU * i as f64 / per as f64).sin() + noise());
        let cycles = count(x, 0.25);
        let near = |s: f64| {
            cycles
                .iter()
                .filter(|c| (c.range - s).abs() <= 0.2)
                .map(|c| c.count)
                .sum::<f64>()
        };
        assert_eq!((near(2.0 * a), near(a)), (19.5, 1.0));
        assert_eq!(cycles.iter().map(|c| c.count).sum::<f64>(), 20.5);
    }

    #[test]
    fn rainflow_restart_is_finish_then_a_new_counter() {
        let mut rng = Rng::new(9);
        let (mut a, mut b) = (Rainflow::new(2.0), Rainflow::new(2.0));
        let (mut ca, mut cb) = (Vec::new(), Vec::new());
        for k in 0..5 {
            for _ in 0..(50 + 40 * k) {
                let x = rng.uniform() * 60.0;
                a.push(x, |c| ca.push(c));
                b.push(x, |c| cb.push(c));
            }
            a.restart(|c| ca.push(c));
            b.finish(|c| cb.push(c));
            b = Rainflow::new(2.0);
            assert_eq!(a, b);
        }
        assert_eq!(ca, cb);
    }

    #[test]
    fn rainflow_state_round_trip_continues_the_count() {
        let mut rng = Rng::new(5);
        let x: Vec<f64> = (0..400).map(|_| rng.uniform() * 100.0).collect();
        let (mut whole, mut cut) = (Rainflow::new(3.0), Rainflow::new(3.0));
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for (i, &v) in x.iter().enumerate() {
            whole.push(v, |c| a.push(c));
            cut.push(v, |c| b.push(c));
            if i % 37 == 0 {
                cut = Rainflow::from_state(cut.state()).expect("a valid state");
                assert_eq!(cut, whole);
            }
        }
        assert_eq!(a, b);
        let bad = RainflowState {
            trend: 4,
            ..whole.state()
        };
        assert!(Rainflow::from_state(bad).is_none());
        let over = RainflowState {
            max_residue: 1,
            ..whole.state()
        };
        assert!(Rainflow::from_state(over).is_none());
    }

    #[test]
    fn rainflow_sn_curve_validation_and_cutoff() {
        let sn = SnCurve::new(3.0, 100.0, 2e6).unwrap();
        assert_eq!(sn.cycles_to_failure(100.0), 2e6);
        assert_eq!(sn.cycles_to_failure(200.0), 2.5e5);
        assert_eq!(sn.damage(half(200.0, 0.0)), 0.5 / 2.5e5);
        let bad = [
            (0.0, 100.0, 2e6, "slope_m"),
            (f64::NAN, 100.0, 2e6, "slope_m"),
            (3.0, -1.0, 2e6, "reference_range"),
            (3.0, 100.0, f64::INFINITY, "reference_cycles"),
        ];
        for (m, range, cycles, field) in bad {
            let err = SnCurve::new(m, range, cycles).unwrap_err();
            assert!(
                matches!(err, SnCurveError::NotPositive { name, .. } if name == field),
                "{err}"
            );
        }
        let err = SnCurve::new(0.0, 100.0, 2e6).unwrap_err();
        assert_eq!(
            err.to_string(),
            "slope_m must be a positive finite number, got 0"
        );
        let cut = |cutoff_range| SnCurve { cutoff_range, ..sn };
        assert_eq!(cut(-1.0).validate(), Err(SnCurveError::Cutoff(-1.0)));
        assert_eq!(
            cut(f64::INFINITY).validate(),
            Err(SnCurveError::Cutoff(f64::INFINITY))
        );
        assert_eq!(cut(50.0).validate(), Ok(()));
        // Below the cutoff nothing; at it, 1 / N(50) = 1 / (8 · 2e6).
        assert_eq!(cut(50.0).damage(full(49.0, 0.0)), 0.0);
        assert_eq!(cut(50.0).cycles_to_failure(49.0), f64::INFINITY);
        assert_eq!(cut(50.0).damage(full(50.0, 0.0)), 1.0 / 1.6e7);
    }
}
