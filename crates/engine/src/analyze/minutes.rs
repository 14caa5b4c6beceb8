//! Per-minute aggregates per truck, with the segments the truck drove in that minute: what the
//! dashboard's charts are drawn from (docs/OUTPUTS.md "minutes.jsonl", docs/FEED.md "Series").
//!
//! One record per truck and UTC minute with samples, closed by the truck's first sample of a later
//! minute (or the end of its input). A truck's accepted samples come in time order, so a record is
//! the same whatever the batches or the interleaving of the trucks were: replay and the daemon write
//! the same lines, and a restarted daemon, which replays its journal from the snapshot, makes the
//! same ones again (it skips those already written, by truck and minute).
//!
//! Every field merges exactly into a coarser bucket (counts and sums, minima and maxima, means with
//! their counts), so the feed can downsample a month to a chart's width without losing a peak.

use super::Derived;
use crate::sink::json_fmt::write_fixed;
use haulmon_core::sample::{LoadState, StrutSample};
use haulmon_core::snapshot::{load_exactly, Reader, Snap, SnapError};
use haulmon_core::time::format_utc_ms;

/// A minute, ms.
pub const MINUTE_MS: i64 = 60_000;
/// Samples at least this fast (m/s) count as moving, as the static bias counts them: a truck standing
/// to load or dump stands on uneven ground.
const MOVING_MPS: f32 = 2.0;
/// The most segments one record lists (a truck at 60 km/h crosses some 10 segments of 100 m a minute);
/// the rest of a minute's segment samples are counted in `unlisted_segment_samples`.
pub const MAX_SEGMENTS_PER_MINUTE: usize = 32;

/// What one segment got from one truck in one minute.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct SegmentMinute {
    segment: u32,
    samples: u32,
    /// Passes the truck began on the segment within the minute.
    passes: u32,
    /// Samples with a roughness ratio, and their sum and sum of squares (× the reference G(n0) gives
    /// m³).
    ratio_n: u32,
    ratio_sum: f64,
    ratio_sq_sum: f64,
    /// Payload at the start of each loaded pass, t.
    tonnage_t: f64,
}

haulmon_core::snapshot_fields!(SegmentMinute {
    segment,
    samples,
    passes,
    ratio_n,
    ratio_sum,
    ratio_sq_sum,
    tonnage_t,
});

/// One truck's minute while it lasts.
#[derive(Debug, Clone, PartialEq)]
struct Open {
    minute_ms: i64,
    samples: u32,
    /// [rack, pitch, roll]: minimum and maximum, kPa.
    min_kpa: [f32; 3],
    max_kpa: [f32; 3],
    /// Moving samples by load state ([empty, loaded]) and the sums of their rack, pitch and roll.
    moving: [u32; 2],
    moving_sum_kpa: [[f64; 3]; 2],
    /// The largest DFC of any strut.
    dfc_max: f32,
    /// Loaded samples and the sum of their payloads, t.
    loaded: u32,
    payload_sum_t: f64,
    speed_sum_mps: f64,
    segments: Vec<SegmentMinute>,
    unlisted_segment_samples: u32,
}

haulmon_core::snapshot_fields!(Open {
    minute_ms,
    samples,
    min_kpa,
    max_kpa,
    moving,
    moving_sum_kpa,
    dfc_max,
    loaded,
    payload_sum_t,
    speed_sum_mps,
    segments,
    unlisted_segment_samples,
});

impl Open {
    fn new(minute_ms: i64) -> Open {
        Open {
            minute_ms,
            samples: 0,
            min_kpa: [f32::INFINITY; 3],
            max_kpa: [f32::NEG_INFINITY; 3],
            moving: [0; 2],
            moving_sum_kpa: [[0.0; 3]; 2],
            dfc_max: 0.0,
            loaded: 0,
            payload_sum_t: 0.0,
            speed_sum_mps: 0.0,
            segments: Vec::new(),
            unlisted_segment_samples: 0,
        }
    }

    fn add(&mut self, s: &StrutSample, d: &Derived, on: Option<OnSegment>) {
        self.samples += 1;
        let v = [d.torsion.rack_kpa, d.torsion.pitch_kpa, d.torsion.roll_kpa];
        // Plain comparisons: a pressure is never NaN (ingest refuses one), and f32::min's NaN rule
        // costs on every sample.
        for k in 0..3 {
            if v[k] < self.min_kpa[k] {
                self.min_kpa[k] = v[k];
            }
            if v[k] > self.max_kpa[k] {
                self.max_kpa[k] = v[k];
            }
        }
        let loaded = s.load() == LoadState::Loaded;
        if s.speed_mps >= MOVING_MPS {
            let l = loaded as usize;
            self.moving[l] += 1;
            for k in 0..3 {
                self.moving_sum_kpa[l][k] += v[k] as f64;
            }
        }
        for &x in &d.dfc {
            if x > self.dfc_max {
                self.dfc_max = x;
            }
        }
        if loaded {
            self.loaded += 1;
            self.payload_sum_t += s.payload_t as f64;
        }
        self.speed_sum_mps += s.speed_mps as f64;
        let Some(on) = on else { return };
        // Most samples are on the segment of the sample before.
        let last = self.segments.len().wrapping_sub(1);
        let found = match self.segments.last() {
            Some(m) if m.segment == on.segment => Some(last),
            _ => self.segments.iter().position(|m| m.segment == on.segment),
        };
        let at = match found {
            Some(i) => i,
            None if self.segments.len() < MAX_SEGMENTS_PER_MINUTE => {
                self.segments.push(SegmentMinute {
                    segment: on.segment,
                    ..SegmentMinute::default()
                });
                self.segments.len() - 1
            }
            None => {
                self.unlisted_segment_samples += 1;
                return;
            }
        };
        let m = &mut self.segments[at];
        m.samples += 1;
        if on.new_pass {
            m.passes += 1;
            if loaded {
                m.tonnage_t += s.payload_t as f64;
            }
        }
        if on.ratio.is_finite() {
            let r = on.ratio as f64;
            m.ratio_n += 1;
            m.ratio_sum += r;
            m.ratio_sq_sum += r * r;
        }
    }
}

/// A sample's place on the road network, from the segment analysis.
#[derive(Debug, Clone, Copy)]
pub struct OnSegment {
    pub segment: u32,
    /// Its roughness ratio (measured over reference mean square); NaN when it has none.
    pub ratio: f32,
    /// The sample began a pass over the segment.
    pub new_pass: bool,
}

/// `2019-07-01T12:05:00.000Z` for a minute's start: the form of `format_utc_ms`, without its
/// formatter's cost on every line.
fn write_minute_utc(buf: &mut Vec<u8>, minute_ms: i64) {
    let secs = minute_ms.div_euclid(1000);
    let (days, in_day) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    let (y, m, d) = haulmon_core::time::civil_from_days(days);
    if !(0..=9999).contains(&y) {
        buf.extend_from_slice(format_utc_ms(minute_ms).as_bytes());
        return;
    }
    let two = |buf: &mut Vec<u8>, v: i64| {
        buf.extend_from_slice(&[b'0' + (v / 10) as u8, b'0' + (v % 10) as u8])
    };
    two(buf, y / 100);
    two(buf, y % 100);
    buf.push(b'-');
    two(buf, m);
    buf.push(b'-');
    two(buf, d);
    buf.push(b'T');
    two(buf, in_day / 3600);
    buf.push(b':');
    two(buf, in_day / 60 % 60);
    buf.push(b':');
    two(buf, in_day % 60);
    buf.extend_from_slice(b".000Z");
}

/// `v` with one decimal (`decimals` 1) or three (3), as `write_fixed` writes it, in one integer
/// conversion: the lines' numbers are most of their cost.
fn fixed(buf: &mut Vec<u8>, v: f64, decimals: u32) {
    let scale = if decimals == 3 { 1000.0 } else { 10.0 };
    let n = (v * scale).round();
    if !n.is_finite() || n.abs() >= 9.0e15 {
        write_fixed(buf, v, decimals);
        return;
    }
    let n = n as i64;
    if n < 0 {
        buf.push(b'-');
    }
    let m = n.unsigned_abs();
    if decimals == 3 {
        buf.extend_from_slice(itoa::Buffer::new().format(m / 1000).as_bytes());
        let f = m % 1000;
        buf.extend_from_slice(&[
            b'.',
            b'0' + (f / 100) as u8,
            b'0' + (f / 10 % 10) as u8,
            b'0' + (f % 10) as u8,
        ]);
    } else {
        buf.extend_from_slice(itoa::Buffer::new().format(m / 10).as_bytes());
        buf.extend_from_slice(&[b'.', b'0' + (m % 10) as u8]);
    }
}

/// A minute closed, for the engine to write (one line of minutes.jsonl, docs/OUTPUTS.md).
#[derive(Debug, Clone, PartialEq)]
pub struct ClosedMinute {
    pub truck: u32,
    agg: Open,
}

impl ClosedMinute {
    pub fn minute_ms(&self) -> i64 {
        self.agg.minute_ms
    }

    pub fn samples(&self) -> u32 {
        self.agg.samples
    }

    /// The line, without its newline, with `truck_json` the truck's id as a JSON string. Written by
    /// hand with fixed decimals (kPa to 0.1, DFC to 0.001, G(n0) to 0.001e-6 m³): serde's writer
    /// took 8,000 instructions a line, 5 % of the synth week's replay.
    pub fn write_json(&self, truck_json: &str, g_ref: f64, buf: &mut Vec<u8>) {
        let o = &self.agg;
        buf.reserve(512 + 48 * o.segments.len());
        let int = |buf: &mut Vec<u8>, v: i64| {
            buf.extend_from_slice(itoa::Buffer::new().format(v).as_bytes())
        };
        let triple = |buf: &mut Vec<u8>, v: [f64; 3]| {
            buf.push(b'[');
            for (k, x) in v.iter().enumerate() {
                if k > 0 {
                    buf.push(b',');
                }
                fixed(buf, *x, 1);
            }
            buf.push(b']');
        };
        let mean = |buf: &mut Vec<u8>, n: u32, sums: &[f64; 3]| {
            if n == 0 {
                buf.extend_from_slice(b"null");
            } else {
                triple(buf, sums.map(|v| v / n as f64));
            }
        };
        buf.extend_from_slice(b"{\"truck\":");
        buf.extend_from_slice(truck_json.as_bytes());
        buf.extend_from_slice(b",\"minute\":\"");
        write_minute_utc(buf, o.minute_ms);
        buf.extend_from_slice(b"\",\"minute_ms\":");
        int(buf, o.minute_ms);
        buf.extend_from_slice(b",\"samples\":");
        int(buf, o.samples as i64);
        buf.extend_from_slice(b",\"min_kpa\":");
        triple(buf, o.min_kpa.map(f64::from));
        buf.extend_from_slice(b",\"max_kpa\":");
        triple(buf, o.max_kpa.map(f64::from));
        buf.extend_from_slice(b",\"moving_empty\":");
        int(buf, o.moving[0] as i64);
        buf.extend_from_slice(b",\"moving_empty_mean_kpa\":");
        mean(buf, o.moving[0], &o.moving_sum_kpa[0]);
        buf.extend_from_slice(b",\"moving_loaded\":");
        int(buf, o.moving[1] as i64);
        buf.extend_from_slice(b",\"moving_loaded_mean_kpa\":");
        mean(buf, o.moving[1], &o.moving_sum_kpa[1]);
        buf.extend_from_slice(b",\"dfc_max\":");
        fixed(buf, o.dfc_max as f64, 3);
        buf.extend_from_slice(b",\"loaded\":");
        int(buf, o.loaded as i64);
        buf.extend_from_slice(b",\"payload_t\":");
        if o.loaded == 0 {
            buf.extend_from_slice(b"null");
        } else {
            fixed(buf, o.payload_sum_t / o.loaded as f64, 1);
        }
        buf.extend_from_slice(b",\"speed_kmh\":");
        fixed(buf, o.speed_sum_mps * 3.6 / o.samples.max(1) as f64, 1);
        buf.extend_from_slice(b",\"segments\":[");
        for (i, m) in o.segments.iter().enumerate() {
            if i > 0 {
                buf.push(b',');
            }
            buf.push(b'[');
            for v in [m.segment, m.samples, m.passes, m.ratio_n] {
                int(buf, v as i64);
                buf.push(b',');
            }
            if m.ratio_n == 0 {
                buf.extend_from_slice(b"null,null,");
            } else {
                let n = m.ratio_n as f64;
                let mean = m.ratio_sum / n;
                let sd = (m.ratio_sq_sum / n - mean * mean).max(0.0).sqrt();
                fixed(buf, g_ref * mean * 1e6, 3);
                buf.push(b',');
                fixed(buf, g_ref * sd * 1e6, 3);
                buf.push(b',');
            }
            fixed(buf, m.tonnage_t, 1);
            buf.push(b']');
        }
        buf.push(b']');
        if o.unlisted_segment_samples > 0 {
            buf.extend_from_slice(b",\"unlisted_segment_samples\":");
            int(buf, o.unlisted_segment_samples as i64);
        }
        buf.push(b'}');
    }
}

/// The per-minute aggregates of every truck.
pub struct Minutes {
    open: Vec<Option<Open>>,
    /// Per truck: the minute its input's end closed (a live stream that ended), kept in case the
    /// truck goes on within that minute (a publisher restarted): the minute is then taken up again,
    /// and written again whole when it closes. The later line supersedes the earlier.
    ended: Vec<Option<Open>>,
    /// The reference G(n0) the segment analysis's ratios are over, m³.
    pub g_ref: f64,
    /// Records closed since the engine last took them, in the order they closed.
    closed: Vec<(u32, Open)>,
}

impl Minutes {
    pub fn new(n_trucks: usize) -> Minutes {
        Minutes {
            open: vec![None; n_trucks],
            ended: vec![None; n_trucks],
            g_ref: haulmon_models::mbd::response::reference_g(),
            closed: Vec::new(),
        }
    }

    /// A batch with its derived metrics and, with the segment analysis on, each sample's segment.
    pub fn feed(&mut self, batch: &[StrutSample], derived: &[Derived], on: &[Option<OnSegment>]) {
        for (i, (s, d)) in batch.iter().zip(derived).enumerate() {
            // Most samples fall in their truck's open minute: no division for them.
            if let Some(o) = &mut self.open[s.truck as usize] {
                if s.time_ms >= o.minute_ms && s.time_ms < o.minute_ms + MINUTE_MS {
                    o.add(s, d, on.get(i).copied().flatten());
                    continue;
                }
            }
            let minute = s.time_ms.div_euclid(MINUTE_MS) * MINUTE_MS;
            let t = s.truck as usize;
            let slot = &mut self.open[t];
            if slot.is_none() {
                if let Some(ended) = self.ended[t].take() {
                    if minute <= ended.minute_ms {
                        *slot = Some(ended);
                    }
                }
            }
            // A truck's samples come in time order; one that did not (never, but safely) joins the
            // minute in progress rather than opening an older one again.
            if slot.as_ref().is_none_or(|o| minute > o.minute_ms) {
                if let Some(done) = slot.replace(Open::new(minute)) {
                    self.closed.push((s.truck, done));
                }
            }
            let o = slot.as_mut().expect("opened above");
            o.add(s, d, on.get(i).copied().flatten());
        }
    }

    /// The input of the trucks `only` picks ended: their minutes in progress close.
    pub fn finish(&mut self, only: &dyn Fn(u32) -> bool) {
        for (t, slot) in self.open.iter_mut().enumerate() {
            if only(t as u32) {
                if let Some(done) = slot.take() {
                    self.ended[t] = Some(done.clone());
                    self.closed.push((t as u32, done));
                }
            }
        }
    }

    /// Whether minutes closed since the last [`Minutes::take_records`].
    pub fn any_closed(&self) -> bool {
        !self.closed.is_empty()
    }

    /// The minutes closed since the last call, in the order they closed.
    pub fn take_closed(&mut self) -> Vec<ClosedMinute> {
        self.closed
            .drain(..)
            .map(|(truck, agg)| ClosedMinute { truck, agg })
            .collect()
    }

    /// The minutes in progress, for a snapshot (between batches: none is closed and not taken).
    pub fn save_state(&self, out: &mut Vec<u8>) {
        debug_assert!(self.closed.is_empty(), "a snapshot between batches only");
        Snap::save(&self.open, out);
        Snap::save(&self.ended, out);
    }

    pub fn load_state(&mut self, r: &mut Reader<'_>) -> Result<(), SnapError> {
        self.open = load_exactly(r, self.open.len(), "minute trucks")?;
        self.ended = load_exactly(r, self.ended.len(), "minute trucks")?;
        Ok(())
    }
}

/// The key a restarted daemon knows a written record by: truck, minute and samples (a minute taken up
/// again after its truck's stream ended is written again with more samples: another record).
pub fn record_key(truck: &str, minute_ms: i64, samples: u32) -> String {
    format!("{truck}@{minute_ms}#{samples}")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::sample;
    use haulmon_core::config::Config;

    fn derived(batch: &[StrutSample]) -> Vec<Derived> {
        let c = Config::default();
        let m = &c.truck_models["793C"];
        batch.iter().map(|s| Derived::of(s, m)).collect()
    }

    #[test]
    fn a_minute_closes_at_the_trucks_first_sample_of_a_later_minute_whatever_the_batches() {
        // Two trucks, 1 Hz for three minutes and a bit, interleaved; fed whole and one sample a batch.
        let mut all = Vec::new();
        for k in 0..200i64 {
            for t in 0..2u32 {
                let mut s = sample(t, 1_000_000_040_000 + k * 1000);
                s.strut_kpa = [3000.0 + k as f32, 2500.0, 2500.0, 2500.0 + t as f32 * 100.0];
                s.speed_mps = if k % 2 == 0 { 1.0 } else { 10.0 };
                all.push(s);
            }
        }
        let on: Vec<Option<OnSegment>> = all
            .iter()
            .enumerate()
            .map(|(i, _)| {
                (i % 3 != 0).then_some(OnSegment {
                    segment: (i % 5) as u32,
                    ratio: if i % 7 == 0 {
                        f32::NAN
                    } else {
                        1.0 + (i % 4) as f32
                    },
                    new_pass: i % 11 == 0,
                })
            })
            .collect();
        let d = derived(&all);
        let mut whole = Minutes::new(2);
        whole.feed(&all, &d, &on);
        // Not yet closed: the last minute of each truck.
        let before_finish = whole.closed.len();
        whole.finish(&|_| true);
        let mut one_by_one = Minutes::new(2);
        for i in 0..all.len() {
            one_by_one.feed(&all[i..i + 1], &d[i..i + 1], &on[i..i + 1]);
        }
        one_by_one.finish(&|_| true);
        let key = |v: &Vec<(u32, Open)>| {
            let mut k: Vec<(u32, i64, u32)> = v
                .iter()
                .map(|(t, o)| (*t, o.minute_ms, o.samples))
                .collect();
            k.sort_unstable();
            k
        };
        assert_eq!(key(&whole.closed), key(&one_by_one.closed));
        assert_eq!(whole.closed, one_by_one.closed);
        // 200 s from second 20 of a minute: minutes with 40, 60, 60, 40 samples, per truck.
        assert_eq!(before_finish, 6);
        let counts: Vec<u32> = whole
            .closed
            .iter()
            .filter(|(t, _)| *t == 0)
            .map(|(_, o)| o.samples)
            .collect();
        assert_eq!(counts, vec![40, 60, 60, 40]);
        let first = &whole.closed.iter().find(|(t, _)| *t == 0).unwrap().1;
        // Rack = (lf + rr) - (rf + lr) = 500 + k over k in 0..40; moving on odd k only.
        assert_eq!(first.min_kpa[0], 500.0);
        assert_eq!(first.max_kpa[0], 539.0);
        assert_eq!(first.moving[0], 20);
        let odd_mean = (0..40)
            .filter(|k| k % 2 == 1)
            .map(|k| 500.0 + k as f64)
            .sum::<f64>()
            / 20.0;
        assert!((first.moving_sum_kpa[0][0] / 20.0 - odd_mean).abs() < 1e-9);
    }

    #[test]
    fn a_record_states_the_segments_mean_and_spread_of_g_n0() {
        let mut m = Minutes::new(1);
        let batch: Vec<StrutSample> = (0..4)
            .map(|k| sample(0, 60_000 * 1000 + k * 1000))
            .collect();
        let ratios = [1.0f32, 3.0, f32::NAN, 2.0];
        let on: Vec<Option<OnSegment>> = ratios
            .iter()
            .enumerate()
            .map(|(k, &ratio)| {
                Some(OnSegment {
                    segment: 7,
                    ratio,
                    new_pass: k == 0,
                })
            })
            .collect();
        m.feed(&batch, &derived(&batch), &on);
        m.finish(&|_| true);
        let closed = m.take_closed();
        assert_eq!(closed.len(), 1);
        let mut line = Vec::new();
        closed[0].write_json("\"HT1\"", m.g_ref, &mut line);
        let v: serde_json::Value = serde_json::from_slice(&line).unwrap();
        assert_eq!(v["truck"], "HT1");
        assert_eq!(v["minute"], "1970-01-01T16:40:00.000Z");
        assert_eq!(v["samples"], 4);
        assert_eq!(v["moving_empty"], 4);
        assert_eq!(v["moving_loaded_mean_kpa"], serde_json::Value::Null);
        assert_eq!(v["payload_t"], serde_json::Value::Null);
        let seg = &v["segments"][0];
        assert_eq!(seg.as_array().unwrap().len(), 7);
        assert_eq!(
            (&seg[0], &seg[1], &seg[2], &seg[3]),
            (&7.into(), &4.into(), &1.into(), &3.into())
        );
        let g = haulmon_models::mbd::response::reference_g() * 1e6;
        // Ratios 1, 3, 2: mean 2, population sd sqrt(2/3); in 1e-6 m³ to 0.001.
        assert!((seg[4].as_f64().unwrap() - 2.0 * g).abs() <= 5e-4);
        assert!((seg[5].as_f64().unwrap() - (2.0f64 / 3.0).sqrt() * g).abs() <= 5e-4);
    }

    #[test]
    fn a_minute_ended_by_its_stream_is_taken_up_again_when_the_truck_goes_on_within_it() {
        let mut m = Minutes::new(1);
        let batch: Vec<StrutSample> = (0..30).map(|k| sample(0, 600_000 + k * 1000)).collect();
        let d = derived(&batch);
        let on = vec![None; batch.len()];
        m.feed(&batch[..10], &d[..10], &on[..10]);
        m.finish(&|_| true);
        m.feed(&batch[10..], &d[10..], &on[10..]);
        m.finish(&|_| true);
        let samples: Vec<(i64, u32)> = m
            .closed
            .iter()
            .map(|(_, o)| (o.minute_ms, o.samples))
            .collect();
        // Written at the stream's end with 10 samples, then again whole with 30: the later supersedes.
        assert_eq!(samples, vec![(600_000, 10), (600_000, 30)]);
    }

    #[test]
    fn a_number_is_written_as_write_fixed_writes_it() {
        let mut x = 0x9e37_79b9_7f4a_7c15u64;
        let mut values = vec![
            0.0,
            -0.0,
            0.04,
            -0.04,
            0.05,
            -0.05,
            0.0005,
            1e15,
            -1e15,
            1e300,
            f64::NAN,
        ];
        for _ in 0..100_000 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let scale = 10f64.powi((x % 12) as i32 - 3);
            values.push(((x >> 12) as f64 / (1u64 << 52) as f64 - 0.5) * scale);
        }
        for v in values {
            for d in [1, 3] {
                let (mut a, mut b) = (Vec::new(), Vec::new());
                fixed(&mut a, v, d);
                write_fixed(&mut b, v, d);
                assert_eq!(a, b, "{v} to {d}");
            }
        }
    }

    #[test]
    fn a_minutes_time_is_written_as_format_utc_ms_writes_it() {
        // Every 1,000,003rd minute from 1970 to 9999, and leap days and century years.
        let mut minutes: Vec<i64> = (0..5_256_000_000i64 / 1_000_003)
            .map(|k| k * 1_000_003)
            .collect();
        minutes.extend([26_297_280, 15_854_400, 68_353_920, 5_258_964_000]);
        for m in minutes {
            let ms = m * MINUTE_MS;
            let mut buf = Vec::new();
            write_minute_utc(&mut buf, ms);
            assert_eq!(String::from_utf8(buf).unwrap(), format_utc_ms(ms), "{ms}");
        }
    }

    #[test]
    fn the_state_survives_a_snapshot() {
        let mut m = Minutes::new(2);
        let batch: Vec<StrutSample> = (0..90).map(|k| sample((k % 2) as u32, k * 1000)).collect();
        let on = vec![None; batch.len()];
        m.feed(&batch, &derived(&batch), &on);
        let _ = m.closed.drain(..).count();
        let mut bytes = Vec::new();
        m.save_state(&mut bytes);
        let mut back = Minutes::new(2);
        back.load_state(&mut Reader::new(&bytes)).unwrap();
        assert_eq!(back.open, m.open);
        assert_eq!(back.ended, m.ended);
    }
}
