//! When a grading work order opens (docs/SEGMENTS.md "The opening rule"): on a segment whose
//! roughness is established, judged on whole passes in the order they ended, so that the same log
//! opens the same orders however its samples are cut into batches or its trucks' samples interleave.
//!
//! - Each pass of a truck over a segment gives one value, the mean roughness ratio of its samples (in the
//!   truck's own sample order), in fixed point: sums of them are exact integers, the same whatever order
//!   they are added in.
//! - A segment's estimate is the mean of its last `work_order_window_passes` passes, with a standard
//!   error from their spread (passes as the independent units). Once it holds `work_order_min_passes`, an
//!   order is due when the one-sided lower confidence bound (Student t, `work_order_confidence`) reaches
//!   the opening level, `work_order_priority` x `grading_g_n0_m3`. The segment is judged again only after
//!   its upper bound fell below `work_order_rearm_fraction` of the level (hysteresis).
//! - A finished pass is held until no truck still sending can finish one that ends earlier (the
//!   watermark: the least, over those trucks, of the end of the pass each is on, or of its last sample),
//!   and passes are judged in (end, truck, the truck's pass number) order. A truck counts as no longer
//!   sending when its stream ended (`finish`), or when it sent nothing while the other trucks sent
//!   `work_order_silent_samples` samples each (counted in arrivals, not in log time, so that trucks
//!   whose samples come interleaved anyhow keep their place; trucks never seen, from the start, until
//!   that many samples per other truck of the fleet, sending or not); its next sample brings it back.
//!   When no truck is sending, every pass seen so far is judged. A truck that comes back with passes
//!   that end before the watermark (data held back longer than that) has them judged as they come
//!   (counted as late): the one case where arrival order can change an order.

use std::cmp::Reverse;
use std::collections::{BinaryHeap, VecDeque};

use haulmon_core::snapshot::{load_exactly, Reader, Snap, SnapError};

/// Fixed point of the per-pass mean ratio: 2^20 is a ratio of 1 (the reference road).
const ONE: f64 = (1u64 << 20) as f64;
/// Ratios are capped at 2^20 (a G(n0) a million times the reference road's), so that the sums of
/// squares of up to 10,000 passes stay exact in u128.
const MAX_FIXED: f64 = (1u64 << 40) as f64;

/// A gap in a truck's samples over this ends its pass (as the segment analyzer counts passes), ms.
const PASS_GAP_MS: i64 = 60_000;

fn fixed(ratio: f64) -> u64 {
    // NaN saturates to 0.
    (ratio * ONE).round().clamp(0.0, MAX_FIXED) as u64
}

/// The rule's settings, from `[segments]`.
#[derive(Debug, Clone)]
pub(super) struct Params {
    pub min_passes: usize,
    pub window_passes: usize,
    /// Opening level as a ratio to the reference road (G / G_ref).
    pub open_ratio: f64,
    pub rearm_fraction: f64,
    pub silent_samples: u64,
    /// [n] -> the one-sided Student t quantile of `work_order_confidence` with n - 1 degrees of freedom,
    /// for n from `min_passes` to `window_passes` (0 below).
    t: Vec<f64>,
}

impl Params {
    pub fn new(s: &haulmon_core::config::Segments, g_ref: f64) -> Params {
        let min_passes = s.work_order_min_passes.max(2) as usize;
        let window_passes = (s.work_order_window_passes as usize).max(min_passes);
        let t = (0..=window_passes)
            .map(|n| {
                if n < min_passes || s.work_order_confidence <= 0.5 {
                    0.0
                } else {
                    haulmon_models::distributions::t_quantile(
                        s.work_order_confidence,
                        (n - 1) as f64,
                    )
                }
            })
            .collect();
        Params {
            min_passes,
            window_passes,
            open_ratio: s.grading_g_n0_m3 * s.work_order_priority / g_ref,
            rearm_fraction: s.work_order_rearm_fraction,
            silent_samples: s.work_order_silent_samples,
            t,
        }
    }
}

/// A segment's last passes, as the rule sees them.
#[derive(Debug, Clone, Default, PartialEq)]
pub(super) struct Recent {
    /// The passes' mean ratios in fixed point, a ring of at most `window_passes` (`next` is the oldest
    /// once it is full).
    values: Vec<u64>,
    next: usize,
    /// Exact: at most 10,000 values under 2^40.
    sum: u64,
    sum_sq: u128,
    /// The end of the pass at which an order became due, until the segment is re-armed.
    due_ms: Option<i64>,
}

/// The estimate over a segment's last passes, as ratios to the reference road.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Estimate {
    pub passes: usize,
    pub mean: f64,
    /// One-sided confidence bounds; None below `min_passes`.
    pub bounds: Option<(f64, f64)>,
    pub due_ms: Option<i64>,
}

impl Recent {
    fn push(&mut self, q: u64, window: usize) {
        if self.values.len() < window {
            self.values.push(q);
        } else {
            let old = std::mem::replace(&mut self.values[self.next], q);
            self.sum -= old;
            self.sum_sq -= (old as u128) * (old as u128);
            self.next = (self.next + 1) % self.values.len();
        }
        self.sum += q;
        self.sum_sq += (q as u128) * (q as u128);
    }

    /// Mean and bounds, from the exact sums (the same bits whatever order the passes came in).
    pub fn estimate(&self, p: &Params) -> Option<Estimate> {
        let n = self.values.len();
        if n == 0 {
            return None;
        }
        let mean = self.sum as f64 / n as f64 / ONE;
        let bounds = (n >= p.min_passes).then(|| {
            // n * Σq² - (Σq)² >= 0 exactly (Cauchy-Schwarz on integers).
            let sum = self.sum as u128;
            let spread = (n as u128 * self.sum_sq - sum * sum) as f64;
            let var = spread / (n as f64 * (n - 1) as f64) / (ONE * ONE);
            let half = p.t[n.min(p.t.len() - 1)] * (var / n as f64).sqrt();
            (mean - half, mean + half)
        });
        Some(Estimate {
            passes: n,
            mean,
            bounds,
            due_ms: self.due_ms,
        })
    }
}

/// A segment whose rule held: an order is due, from the end of the pass that made it so.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Due {
    pub segment: usize,
    pub at_ms: i64,
    pub estimate: Estimate,
}

/// A truck's pass in progress: segment, its last sample's time, and the roughness ratios of its samples.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Open {
    segment: usize,
    end_ms: i64,
    ratio_sum: f64,
    ratio_n: u32,
}

/// A finished pass waiting for the watermark: its end, the truck's pass number, segment and value.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Finished {
    end_ms: i64,
    seq: u64,
    segment: usize,
    q: u64,
}

/// The rule's state: passes in progress and waiting, the watermark, and each segment's last passes.
pub(super) struct OrderRule {
    p: Params,
    /// Per truck: its pass in progress, and how many passes it finished.
    open: Vec<Option<Open>>,
    seq: Vec<u64>,
    /// Per truck: whether it has sent a sample, whether it is out of the watermark (its stream ended,
    /// or silent), and the earliest end a pass it finishes from now on can have.
    seen: Vec<bool>,
    out: Vec<bool>,
    bound: Vec<i64>,
    /// Trucks sending (seen and not out), and trucks never seen that are not out.
    senders: usize,
    unseen: usize,
    /// Whether the trucks never seen still hold the watermark back.
    unseen_hold: bool,
    /// Samples so far, and per truck the count at its last sample.
    arrivals: u64,
    last_arrival: Vec<u64>,
    /// The sending truck with the least bound (ties: the lower index).
    holder: Option<u32>,
    /// The latest sample time seen: where the watermark goes when no truck is sending.
    latest_ms: i64,
    /// Passes that end before this are judged; it never goes back.
    settled_to: i64,
    /// Per truck: its finished passes waiting, in the order they ended (a truck's passes end in order);
    /// and the trucks that have some, by their first one's (end, truck, pass number), the next to judge
    /// on top (rebuilt from the queues, not saved).
    waiting: Vec<VecDeque<Finished>>,
    heads: BinaryHeap<Reverse<(i64, u32, u64)>>,
    /// Passes judged after later ones already were (a truck back after holding its data too long).
    late: u64,
    recent: Vec<Recent>,
}

impl OrderRule {
    pub fn new(p: Params, trucks: usize, segments: usize) -> OrderRule {
        OrderRule {
            p,
            open: vec![None; trucks],
            seq: vec![0; trucks],
            seen: vec![false; trucks],
            out: vec![false; trucks],
            bound: vec![i64::MIN; trucks],
            senders: 0,
            unseen: trucks,
            unseen_hold: true,
            arrivals: 0,
            last_arrival: vec![0; trucks],
            holder: None,
            latest_ms: i64::MIN,
            settled_to: i64::MIN,
            waiting: vec![VecDeque::new(); trucks],
            heads: BinaryHeap::new(),
            late: 0,
            recent: vec![Recent::default(); segments],
        }
    }

    /// More segments (a road network learned again appends them).
    pub fn resize(&mut self, segments: usize) {
        self.recent.resize(segments, Recent::default());
    }

    #[cfg(test)]
    pub fn segments(&self) -> usize {
        self.recent.len()
    }

    pub fn estimate(&self, segment: usize) -> Option<Estimate> {
        self.recent[segment].estimate(&self.p)
    }

    /// Passes judged out of order so far (diagnostics).
    pub fn late_passes(&self) -> u64 {
        self.late
    }

    /// Every sending truck's samples before this are in (the trucks never seen or silent left out):
    /// what later input cannot go back past.
    pub fn watermark_ms(&self) -> i64 {
        self.settled_to
    }

    /// Close truck `t`'s pass in progress: it waits for the watermark (a pass without a roughness ratio
    /// gives the estimate nothing).
    fn finish_pass(&mut self, t: usize) {
        let Some(o) = self.open[t].take() else {
            return;
        };
        if o.ratio_n == 0 {
            return;
        }
        self.seq[t] += 1;
        if o.end_ms < self.settled_to {
            self.late += 1;
            tracing::debug!(
                truck = t,
                end_ms = o.end_ms,
                settled_to = self.settled_to,
                "a pass came after later ones were judged: judged late"
            );
        }
        let f = Finished {
            end_ms: o.end_ms,
            seq: self.seq[t],
            segment: o.segment,
            q: fixed(o.ratio_sum / o.ratio_n as f64),
        };
        if self.waiting[t].is_empty() {
            self.heads.push(Reverse((f.end_ms, t as u32, f.seq)));
        }
        self.waiting[t].push_back(f);
    }

    /// One sample of truck `t` at `time_ms`, on `segment` (None: on none), with its roughness ratio.
    /// Orders that became due go to `due`, in judging order.
    pub fn sample(
        &mut self,
        t: usize,
        time_ms: i64,
        segment: Option<usize>,
        ratio: Option<f64>,
        due: &mut Vec<Due>,
    ) {
        // The pass in progress ends with another segment, or a gap (a later sample on the same segment
        // would start a new pass as well).
        if let Some(o) = self.open[t] {
            if segment.is_some_and(|s| s != o.segment) || time_ms - o.end_ms >= PASS_GAP_MS {
                self.finish_pass(t);
            }
        }
        if let Some(seg) = segment {
            let o = self.open[t].get_or_insert(Open {
                segment: seg,
                end_ms: time_ms,
                ratio_sum: 0.0,
                ratio_n: 0,
            });
            o.end_ms = time_ms;
            if let Some(r) = ratio {
                o.ratio_sum += r;
                o.ratio_n += 1;
            }
        }
        let bound = self.open[t].map_or(time_ms, |o| o.end_ms);
        self.latest_ms = self.latest_ms.max(time_ms);
        self.arrive(t, bound);
        self.settle(due);
    }

    /// Truck `t` sent a sample; its bound is now `bound`.
    fn arrive(&mut self, t: usize, bound: i64) {
        let back = !self.seen[t] || self.out[t];
        if !self.seen[t] && !self.out[t] {
            self.unseen -= 1;
        }
        if back {
            self.senders += 1;
        }
        self.seen[t] = true;
        self.out[t] = false;
        self.bound[t] = bound;
        self.arrivals += 1;
        self.last_arrival[t] = self.arrivals;
        if self.unseen_hold {
            // Trucks never seen: silent since the start. A stream may start late (a publisher starting
            // after the others), so they are waited for longer: as many samples for every other truck
            // of the fleet, not only for those sending.
            let limit = self.p.silent_samples * (self.seen.len() as u64).saturating_sub(1).max(1);
            if self.unseen == 0 || self.arrivals > limit {
                self.unseen_hold = false;
            }
        }
        match self.holder {
            Some(a) if a as usize == t => self.find_holder(),
            Some(a) => {
                let a = a as usize;
                if back && (bound, t) < (self.bound[a], a) {
                    self.holder = Some(t as u32);
                }
            }
            None => self.holder = Some(t as u32),
        }
        // A holder silent for long no longer holds the others back (nor the next, if it is too).
        while let Some(a) = self.holder.map(|a| a as usize) {
            let others = (self.senders - 1).max(1) as u64;
            if self.arrivals - self.last_arrival[a] <= self.p.silent_samples * others {
                break;
            }
            self.finish_pass(a);
            self.out[a] = true;
            self.senders -= 1;
            self.find_holder();
        }
    }

    fn find_holder(&mut self) {
        // Called on most samples (the holder is usually the truck that sends next): one plain pass over
        // the trucks, the first of equal bounds kept, rather than an iterator chain of bounds checks.
        let (seen, out, bound) = (&self.seen, &self.out, &self.bound[..self.seen.len()]);
        let mut best: Option<(i64, usize)> = None;
        for (t, (&b, (&s, &o))) in bound.iter().zip(seen.iter().zip(out)).enumerate() {
            if s && !o && best.is_none_or(|(least, _)| b < least) {
                best = Some((b, t));
            }
        }
        self.holder = best.map(|(_, t)| t as u32);
    }

    /// Judge the waiting passes that end before the watermark, in order.
    #[inline]
    fn settle(&mut self, due: &mut Vec<Due>) {
        let watermark = if self.unseen_hold && self.unseen > 0 {
            i64::MIN
        } else {
            // No truck sending: everything seen so far.
            self.holder
                .map_or(self.latest_ms.saturating_add(1), |a| self.bound[a as usize])
        };
        self.settled_to = self.settled_to.max(watermark);
        // At most samples no pass is due: the check inline, the judging out of line.
        if self
            .heads
            .peek()
            .is_some_and(|&Reverse((end_ms, _, _))| end_ms < self.settled_to)
        {
            self.judge_settled(due);
        }
    }

    #[inline(never)]
    fn judge_settled(&mut self, due: &mut Vec<Due>) {
        while let Some(&Reverse((end_ms, t, _))) = self.heads.peek() {
            if end_ms >= self.settled_to {
                break;
            }
            self.heads.pop();
            let queue = &mut self.waiting[t as usize];
            let f = queue.pop_front().expect("a head has a pass");
            if let Some(next) = queue.front() {
                self.heads.push(Reverse((next.end_ms, t, next.seq)));
            }
            self.judge(f, due);
        }
    }

    fn judge(&mut self, f: Finished, due: &mut Vec<Due>) {
        let p = &self.p;
        let r = &mut self.recent[f.segment];
        r.push(f.q, p.window_passes);
        let Some(e) = r.estimate(p) else {
            return;
        };
        let Some((lower, upper)) = e.bounds else {
            return;
        };
        if r.due_ms.is_none() {
            if lower >= p.open_ratio {
                r.due_ms = Some(f.end_ms);
                due.push(Due {
                    segment: f.segment,
                    at_ms: f.end_ms,
                    estimate: Estimate {
                        due_ms: r.due_ms,
                        ..e
                    },
                });
            }
        } else if upper < p.rearm_fraction * p.open_ratio {
            r.due_ms = None;
        }
    }

    /// The input of the trucks `only` picks ended: their passes in progress close and they stop
    /// holding the watermark; when no truck is sending any more, nor do the trucks never seen, and
    /// every waiting pass is judged.
    pub fn finish(&mut self, only: &dyn Fn(u32) -> bool, due: &mut Vec<Due>) {
        for t in (0..self.open.len()).filter(|&t| only(t as u32)) {
            self.finish_pass(t);
            if self.out[t] {
                continue;
            }
            if self.seen[t] {
                self.senders -= 1;
            } else {
                self.unseen -= 1;
            }
            self.out[t] = true;
        }
        if self.senders == 0 {
            self.unseen_hold = false;
        }
        self.find_holder();
        self.settle(due);
    }

    pub fn save_state(&self, out: &mut Vec<u8>) {
        Snap::save(&self.open, out);
        Snap::save(&self.seq, out);
        Snap::save(&self.seen, out);
        Snap::save(&self.out, out);
        Snap::save(&self.bound, out);
        Snap::save(&self.senders, out);
        Snap::save(&self.unseen, out);
        Snap::save(&self.unseen_hold, out);
        Snap::save(&self.arrivals, out);
        Snap::save(&self.last_arrival, out);
        Snap::save(&self.holder, out);
        Snap::save(&self.latest_ms, out);
        Snap::save(&self.settled_to, out);
        Snap::save(&self.waiting, out);
        Snap::save(&self.late, out);
        Snap::save(&self.recent, out);
    }

    pub fn load_state(&mut self, r: &mut Reader<'_>) -> Result<(), SnapError> {
        let (trucks, segments) = (self.open.len(), self.recent.len());
        self.open = load_exactly(r, trucks, "order rule trucks")?;
        self.seq = load_exactly(r, trucks, "order rule trucks")?;
        self.seen = load_exactly(r, trucks, "order rule trucks")?;
        self.out = load_exactly(r, trucks, "order rule trucks")?;
        self.bound = load_exactly(r, trucks, "order rule trucks")?;
        self.senders = Snap::load(r)?;
        self.unseen = Snap::load(r)?;
        self.unseen_hold = Snap::load(r)?;
        self.arrivals = Snap::load(r)?;
        self.last_arrival = load_exactly(r, trucks, "order rule trucks")?;
        self.holder = Snap::load(r)?;
        self.latest_ms = Snap::load(r)?;
        self.settled_to = Snap::load(r)?;
        self.waiting = load_exactly(r, trucks, "order rule trucks")?;
        if self.waiting.iter().flatten().any(|f| f.segment >= segments) {
            return Err(SnapError("a waiting pass of no segment".into()));
        }
        self.heads = (0..trucks)
            .filter_map(|t| {
                let f = self.waiting[t].front()?;
                Some(Reverse((f.end_ms, t as u32, f.seq)))
            })
            .collect();
        self.late = Snap::load(r)?;
        self.recent = load_exactly(r, segments, "segments")?;
        let window = self.p.window_passes;
        if self
            .recent
            .iter()
            .any(|s| s.values.len() > window || (s.next > 0 && s.next >= s.values.len()))
        {
            return Err(SnapError(
                "a segment holds more passes than work_order_window_passes".into(),
            ));
        }
        Ok(())
    }
}

haulmon_core::snapshot_fields!(Open {
    segment,
    end_ms,
    ratio_sum,
    ratio_n,
});
haulmon_core::snapshot_fields!(Finished {
    end_ms,
    seq,
    segment,
    q,
});
haulmon_core::snapshot_fields!(Recent {
    values,
    next,
    sum,
    sum_sq,
    due_ms,
});

#[cfg(test)]
mod tests {
    use super::*;

    fn params(min_passes: usize, window_passes: usize, open_ratio: f64, silent: u64) -> Params {
        let mut s = haulmon_core::config::Config::default().segments;
        s.work_order_min_passes = min_passes as u64;
        s.work_order_window_passes = window_passes as u64;
        s.work_order_silent_samples = silent;
        let mut p = Params::new(&s, 1.0);
        p.open_ratio = open_ratio;
        p
    }

    /// One sample of `t` at `ms` alone on its own segment `seg` with ratio `r`: the pass it ends is the
    /// truck's previous one.
    fn pass(rule: &mut OrderRule, t: usize, ms: i64, seg: usize, r: f64) -> Vec<Due> {
        let mut due = Vec::new();
        rule.sample(t, ms, Some(seg), Some(r), &mut due);
        due
    }

    /// The estimate from the exact sums is the mean and the Student-t bounds of the passes' means, and
    /// the rule opens where the lower bound first reaches the level, waits (hysteresis) while the road
    /// stays near it, re-arms once the upper bound is below `rearm_fraction` of it, and opens again when
    /// the road is rough again. The level is judged over the last `window_passes` passes only.
    #[test]
    fn the_lower_bound_opens_and_the_upper_bound_rearms() {
        let p = params(5, 8, 2.0, 100);
        let mut r = Recent::default();
        let values = [2.6, 2.2, 2.9, 2.4, 2.7];
        for v in values {
            r.push(fixed(v), p.window_passes);
        }
        let e = r.estimate(&p).unwrap();
        let mean = values.iter().sum::<f64>() / 5.0;
        let sd = (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / 4.0).sqrt();
        let t = haulmon_models::distributions::t_quantile(0.95, 4.0);
        assert!((t - 2.1318).abs() < 1e-3, "{t}");
        let (lo, hi) = e.bounds.unwrap();
        assert!((e.mean - mean).abs() < 1e-6 && (lo - (mean - t * sd / 5f64.sqrt())).abs() < 1e-6);
        assert!((hi - (mean + t * sd / 5f64.sqrt())).abs() < 1e-6);
        // The same passes in another order: the same bits.
        let mut again = Recent::default();
        for v in values.iter().rev() {
            again.push(fixed(*v), p.window_passes);
        }
        assert_eq!(again.estimate(&p), Some(e));

        let mut rule = OrderRule::new(p, 1, 1);
        rule.unseen_hold = false;
        let mut opened = Vec::new();
        let mut ms = 0;
        let mut feed = |rule: &mut OrderRule, v: f64, opened: &mut Vec<i64>| {
            ms += 120_000;
            for d in pass(rule, 0, ms, 0, v) {
                opened.push(d.at_ms);
            }
        };
        // Four rough passes: too few; the fifth is judged once the sixth ends it.
        for v in [2.6, 2.2, 2.9, 2.4, 2.7, 2.5] {
            feed(&mut rule, v, &mut opened);
        }
        assert_eq!(opened, [600_000]);
        // Near the level: not judged again.
        for v in [1.9, 2.1, 1.8, 2.0, 2.2, 1.9, 2.0, 2.1] {
            feed(&mut rule, v, &mut opened);
        }
        assert_eq!(opened.len(), 1);
        assert!(rule.recent[0].due_ms.is_some());
        // Graded: once the last eight passes' upper bound is under 0.8 x 2, re-armed; rough again: due.
        for v in [0.5; 8] {
            feed(&mut rule, v, &mut opened);
        }
        assert!(rule.recent[0].due_ms.is_none(), "re-armed");
        for v in [3.0, 3.2, 2.9, 3.1, 3.0, 3.3, 2.8, 3.0, 3.1] {
            feed(&mut rule, v, &mut opened);
        }
        assert_eq!(opened.len(), 2, "{opened:?}");
    }

    /// Passes are judged in the order they ended, held until no truck still sending can end one
    /// before them; trucks never seen hold them until the others sent `silent_samples` each; a truck
    /// that stops sending holds them until the others sent that many each again; a truck back with
    /// older passes has them judged late (counted); the end of input judges every waiting pass.
    #[test]
    fn passes_wait_for_the_trucks_still_sending_and_not_for_silent_ones() {
        let mut rule = OrderRule::new(params(2, 100, 1e9, 10), 3, 2);
        let judged = |rule: &OrderRule| rule.recent.iter().map(|r| r.values.len()).sum::<usize>();
        let mut ms = 0;
        // Trucks 0 and 1 alternate, each sample a new pass (segments 0 and 1 in turn); truck 2 never
        // sends: 10 samples per sending truck, 20, before it is let go.
        let mut k = 0;
        while rule.unseen_hold {
            ms += 1000;
            pass(&mut rule, k % 2, ms + (k % 2) as i64, (k / 2) % 2, 1.0);
            k += 1;
            assert!(k <= 21, "the truck never seen holds too long");
            if rule.unseen_hold {
                assert_eq!(judged(&rule), 0);
            }
        }
        assert_eq!(k, 21);
        assert!(judged(&rule) > 0);
        // Truck 1 stops (truck 0's last sample above was the first since its own); truck 0 goes on:
        // its passes wait while truck 1 is silent for 10 of its samples, and the 11th lets truck 1 go.
        let before = judged(&rule);
        for i in 0..10 {
            ms += 1000;
            pass(&mut rule, 0, ms, (i + 1) % 2, 1.0);
            let waits = i < 9;
            assert_eq!(judged(&rule) == before, waits, "sample {i}");
            let waiting: usize = rule.waiting.iter().map(VecDeque::len).sum();
            assert_eq!(waiting == i + 1, waits, "sample {i}");
        }
        assert!(rule.out[1] && rule.late == 0);
        // Truck 1 comes back with a pass that ended before passes already judged: judged late.
        pass(&mut rule, 1, ms - 5000, 0, 1.0);
        pass(&mut rule, 1, ms - 4000, 1, 1.0);
        ms += 1000;
        pass(&mut rule, 0, ms, 0, 1.0);
        assert_eq!(rule.late, 1);
        // The end of input: nothing waits.
        let mut due = Vec::new();
        rule.finish(&|_| true, &mut due);
        assert!(rule.waiting.iter().all(VecDeque::is_empty) && rule.heads.is_empty());
        assert!(rule.open.iter().all(Option::is_none));
    }
}
