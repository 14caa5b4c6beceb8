//! The dashboard's time series (`GET /api/series/truck`, `GET /api/series/segment`, docs/FEED.md):
//! the per-minute aggregates of minutes.jsonl (docs/OUTPUTS.md), which replay and the daemon write,
//! held in memory by truck and by segment and merged into as many buckets as a chart is wide.
//!
//! The file is followed from its start, across a daemon's rotated parts, a block at a time; a look
//! reads what was appended since the last. Every field of a record merges exactly (counts, sums,
//! minima and maxima, means with their counts), so a bucket of a month's chart shows the largest
//! rack of its minutes, not a sample of them.

use std::collections::HashMap;
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;
use std::sync::{Mutex, PoisonError};

use crate::fingerprint::Fingerprint;
use haulmon_engine::sink::rotated::RotatedLog;
use serde::Deserialize;

/// Points held in memory at most, trucks' and segments' together (some 60 bytes each): about two
/// months of a 15-truck fleet on a 100-segment network. Past it, the oldest are let go, each series
/// from the same time on.
pub const MAX_POINTS: usize = 8_000_000;
/// Trucks and segments held at most (each a series); lines of others are counted, not held.
pub const MAX_SERIES: usize = 100_000;
/// Buckets a chart may ask for at most, and when it asks for none.
pub const MAX_BUCKETS: usize = 5_000;
pub const DEFAULT_BUCKETS: usize = 600;
/// The longest `span_ms`: twenty years.
pub const MAX_SPAN_MS: i64 = 20 * 366 * 86_400_000;
/// Bytes read from the file per step; a line longer than this is no record of ours.
const BLOCK: usize = 8 << 20;
const MINUTE_MS: i64 = 60_000;
/// The largest magnitude a value of a line may have (kPa, t, km/h, 1e-6 m³): far beyond any truck's,
/// far within f32's range.
const MAX_VALUE: f64 = 1e9;
/// The most samples a line's minute may have.
const MAX_COUNT: u32 = 1_000_000;
/// The last minute of 9999-12-31, ms.
const MAX_MINUTE_MS: i64 = 253_402_300_740_000;

/// One truck's minute, as held.
#[derive(Debug, Clone, Copy)]
struct TruckMinute {
    minute_ms: i64,
    samples: u32,
    /// [rack, pitch, roll], kPa.
    min_kpa: [f32; 3],
    max_kpa: [f32; 3],
    /// [empty, loaded]: moving samples and their mean rack, pitch and roll.
    moving: [u32; 2],
    moving_mean_kpa: [[f32; 3]; 2],
    dfc_max: f32,
    loaded: u32,
    payload_t: f32,
    speed_kmh: f32,
}

/// One segment's minute from one truck, as held.
#[derive(Debug, Clone, Copy)]
struct SegmentMinute {
    minute_ms: i64,
    samples: u32,
    passes: u32,
    rough: u32,
    /// Mean and standard deviation of the rough samples' G(n0), 1e-6 m³.
    g_mean: f32,
    g_sd: f32,
    tonnage_t: f32,
}

/// A line of minutes.jsonl as read (other fields, such as `minute`, are ignored).
#[derive(Deserialize)]
struct Line<'a> {
    #[serde(borrow)]
    truck: std::borrow::Cow<'a, str>,
    minute_ms: i64,
    samples: u32,
    min_kpa: [f64; 3],
    max_kpa: [f64; 3],
    moving_empty: u32,
    moving_empty_mean_kpa: Option<[f64; 3]>,
    moving_loaded: u32,
    moving_loaded_mean_kpa: Option<[f64; 3]>,
    dfc_max: f64,
    loaded: u32,
    payload_t: Option<f64>,
    speed_kmh: f64,
    segments: Vec<SegmentEntry>,
}

/// A segment's entry of a line: `[segment, samples, passes, rough_samples, g_n0_mean, g_n0_sd,
/// tonnage_t]` (docs/OUTPUTS.md).
type SegmentEntry = (u32, u32, u32, u32, Option<f64>, Option<f64>, f64);

/// Where the follower stands in the rotated log: part and byte offset, and what it read of that
/// part (to see it written anew or replaced).
struct Tail {
    log: RotatedLog,
    part: u64,
    offset: u64,
    print: Fingerprint,
}

impl Tail {
    fn at_start(log: RotatedLog) -> Tail {
        let part = log.parts().ok().and_then(|p| p.first().map(|p| p.number));
        Tail {
            log,
            part: part.unwrap_or(1),
            offset: 0,
            print: Fingerprint::default(),
        }
    }
}

#[derive(Default)]
struct Held {
    trucks: HashMap<String, Vec<TruckMinute>>,
    segments: HashMap<u32, Vec<SegmentMinute>>,
    points: usize,
    /// Lines that were no record (damaged, cut, of another program), minutes of series past
    /// [`MAX_SERIES`], and points let go past [`MAX_POINTS`], since the start (the first two logged
    /// by each look that adds to them, the last by each letting go).
    refused: u64,
    unheld: u64,
    let_go: u64,
}

/// Insert `v` keyed by its minute into a list kept in time order: appended when it is the newest (a
/// truck's minutes come in order), else put in its place; a minute already there is replaced (a
/// record written again).
fn insert_by_minute<T: Copy>(list: &mut Vec<T>, v: T, minute: impl Fn(&T) -> i64) -> bool {
    let m = minute(&v);
    match list.last() {
        Some(last) if minute(last) >= m => {
            let i = list.partition_point(|x| minute(x) < m);
            if i < list.len() && minute(&list[i]) == m {
                list[i] = v;
                return false;
            }
            list.insert(i, v);
        }
        _ => list.push(v),
    }
    true
}

impl Held {
    fn take(&mut self, line: &[u8]) {
        let line = line.strip_suffix(b"\r").unwrap_or(line);
        if line.iter().all(u8::is_ascii_whitespace) {
            return;
        }
        let Ok(l) = serde_json::from_slice::<Line<'_>>(line) else {
            self.refused += 1;
            return;
        };
        // A minute of the years 1970 to 9999 (the work orders' calendar): the bucket arithmetic stays
        // far from i64's ends.
        let in_calendar = (0..=MAX_MINUTE_MS).contains(&l.minute_ms);
        if !in_calendar
            || l.minute_ms.rem_euclid(MINUTE_MS) != 0
            || l.truck.is_empty()
            || l.truck.len() > 256
        {
            self.refused += 1;
            return;
        }
        // Values no truck gives (beyond f32's range they would read as infinite, and one such
        // minute would blank its bucket): the line is refused.
        let plausible = |v: f64| v.abs() <= MAX_VALUE;
        let triples = [
            Some(l.min_kpa),
            Some(l.max_kpa),
            l.moving_empty_mean_kpa,
            l.moving_loaded_mean_kpa,
        ];
        let scalars = [l.dfc_max, l.payload_t.unwrap_or(0.0), l.speed_kmh];
        // Counts: a minute of a truck has at most MAX_COUNT samples (a log at 1 kHz has 60,000);
        // one of 4e9 would own its bucket's means.
        let counts = [l.samples, l.moving_empty, l.moving_loaded, l.loaded];
        let counted = counts.iter().all(|&n| n <= MAX_COUNT)
            && l.moving_empty.saturating_add(l.moving_loaded) <= l.samples
            && l.loaded <= l.samples;
        let segments_plausible = l.segments.iter().all(|e| {
            e.1 <= l.samples
                && e.2 <= e.1
                && e.3 <= e.1
                && plausible(e.4.unwrap_or(0.0))
                && plausible(e.5.unwrap_or(0.0))
                && plausible(e.6)
        });
        if !(counted
            && triples.iter().flatten().flatten().all(|&v| plausible(v))
            && scalars.iter().all(|&v| plausible(v))
            && segments_plausible)
        {
            self.refused += 1;
            return;
        }
        let mean = |m: Option<[f64; 3]>| m.map_or([f32::NAN; 3], |v| v.map(|x| x as f32));
        let truck = TruckMinute {
            minute_ms: l.minute_ms,
            samples: l.samples,
            min_kpa: l.min_kpa.map(|v| v as f32),
            max_kpa: l.max_kpa.map(|v| v as f32),
            moving: [l.moving_empty, l.moving_loaded],
            moving_mean_kpa: [
                mean(l.moving_empty_mean_kpa),
                mean(l.moving_loaded_mean_kpa),
            ],
            dfc_max: l.dfc_max as f32,
            loaded: l.loaded,
            payload_t: l.payload_t.map_or(f32::NAN, |v| v as f32),
            speed_kmh: l.speed_kmh as f32,
        };
        let series = self.trucks.len() + self.segments.len();
        match self.trucks.get_mut(l.truck.as_ref()) {
            Some(list) => {
                self.points += insert_by_minute(list, truck, |m| m.minute_ms) as usize;
            }
            None if series < MAX_SERIES => {
                self.trucks.insert(l.truck.into_owned(), vec![truck]);
                self.points += 1;
            }
            None => self.unheld += 1,
        }
        for (segment, samples, passes, rough, g_mean, g_sd, tonnage_t) in l.segments {
            let m = SegmentMinute {
                minute_ms: l.minute_ms,
                samples,
                passes,
                rough,
                g_mean: g_mean.map_or(f32::NAN, |v| v as f32),
                g_sd: g_sd.map_or(f32::NAN, |v| v as f32),
                tonnage_t: tonnage_t as f32,
            };
            let series = self.trucks.len() + self.segments.len();
            match self.segments.get_mut(&segment) {
                // Several trucks add to one segment's minute: each is its own point, never replaced.
                Some(list) => {
                    let i = list.partition_point(|x| x.minute_ms <= m.minute_ms);
                    list.insert(i, m);
                    self.points += 1;
                }
                None if series < MAX_SERIES => {
                    self.segments.insert(segment, vec![m]);
                    self.points += 1;
                }
                None => self.unheld += 1,
            }
        }
        if self.points > MAX_POINTS {
            self.let_go_of_the_oldest();
        }
    }

    /// Past [`MAX_POINTS`]: every series lets go of its minutes before one time, the latest that
    /// leaves at most nine tenths of the bound (so that this runs once in many lines).
    fn let_go_of_the_oldest(&mut self) {
        let mut minutes: Vec<i64> = Vec::with_capacity(self.points);
        minutes.extend(self.trucks.values().flatten().map(|m| m.minute_ms));
        minutes.extend(self.segments.values().flatten().map(|m| m.minute_ms));
        let keep = MAX_POINTS / 10 * 9;
        let cut_at = minutes.len() - keep;
        let (_, &mut cut, _) = minutes.select_nth_unstable(cut_at);
        let before = self.points;
        self.points = 0;
        for list in self.trucks.values_mut() {
            list.retain(|m| m.minute_ms > cut);
            self.points += list.len();
        }
        for list in self.segments.values_mut() {
            list.retain(|m| m.minute_ms > cut);
            self.points += list.len();
        }
        self.let_go += (before - self.points) as u64;
        tracing::warn!(
            before = %haulmon_core::time::format_utc_ms(cut + MINUTE_MS),
            "feed: the series hold {} points at most; the oldest are let go",
            MAX_POINTS
        );
    }
}

/// The series of one output folder's minutes.jsonl.
pub struct Series {
    state: Mutex<(Tail, Held)>,
}

impl Series {
    pub fn new(out_dir: &Path) -> Series {
        let log = RotatedLog::at(&out_dir.join("minutes.jsonl"));
        Series {
            state: Mutex::new((Tail::at_start(log), Held::default())),
        }
    }

    /// Read what was appended since the last look (all of it at the first).
    pub fn catch_up(&self) {
        let mut guard = self.state.lock().unwrap_or_else(PoisonError::into_inner);
        let (tail, held) = &mut *guard;
        let (refused, unheld) = (held.refused, held.unheld);
        read_appended(tail, held);
        if held.unheld > unheld {
            tracing::warn!(
                file = %tail.log.active_path().display(),
                minutes = held.unheld - unheld,
                "feed: minutes of trucks or segments past the {MAX_SERIES} the series hold were left out"
            );
        }
        if held.refused > refused {
            tracing::warn!(
                file = %tail.log.active_path().display(),
                lines = held.refused - refused,
                "feed: lines of minutes.jsonl that are no minute record (damaged, cut short, or \
                 values beyond any truck's) were left out of the charts"
            );
        }
    }

    /// `GET /api/series/truck`'s answer; a truck without minutes has none in any bucket.
    pub fn truck(&self, truck: &str, range: Range) -> String {
        let guard = self.state.lock().unwrap_or_else(PoisonError::into_inner);
        let list = guard.1.trucks.get(truck).map_or(&[][..], Vec::as_slice);
        truck_answer(truck, list, range)
    }

    /// `GET /api/series/segment`'s answer (a segment without minutes has none in any bucket). `gradings`:
    /// when the segment was graded (its work orders' `graded_ms`), in time order; the last one is
    /// compared over `compare_passes` passes either side.
    pub fn segment(
        &self,
        segment: u32,
        range: Range,
        gradings: &[i64],
        compare_passes: u64,
    ) -> String {
        let guard = self.state.lock().unwrap_or_else(PoisonError::into_inner);
        let list = guard
            .1
            .segments
            .get(&segment)
            .map_or(&[][..], Vec::as_slice);
        segment_answer(segment, list, range, gradings, compare_passes)
    }
}

/// Whole lines appended to the log since `tail`, a block at a time, into `held`. A part whose first
/// or last read bytes are no longer where they were is another file (a replay run again into the
/// folder, a file moved over it): everything is read anew, from the log's first part.
fn read_appended(tail: &mut Tail, held: &mut Held) {
    if tail.offset > 0 && !still_the_same(tail) {
        *held = Held::default();
        *tail = Tail::at_start(RotatedLog::at(&tail.log.active_path()));
    }
    let Ok(parts) = tail.log.parts() else { return };
    // The part the tail stood in was deleted (kept too briefly): on from the oldest left.
    if !parts.iter().any(|p| p.number == tail.part) {
        if let Some(first) = parts.iter().find(|p| p.number > tail.part) {
            (tail.part, tail.offset) = (first.number, 0);
        }
    }
    let from = tail.part;
    for part in parts.into_iter().filter(|p| p.number >= from) {
        if part.number > tail.part {
            (tail.part, tail.offset) = (part.number, 0);
        }
        let Ok(Some(mut file)) = tail.log.open_part(part.number, part.active) else {
            continue;
        };
        let len = file.metadata().map_or(0, |m| m.len());
        let mut buf = vec![0u8; BLOCK];
        let start = tail.offset;
        while tail.offset < len {
            if file.seek(SeekFrom::Start(tail.offset)).is_err() {
                break;
            }
            let want = ((len - tail.offset) as usize).min(BLOCK);
            let Ok(n) = read_full(&mut file, &mut buf[..want]) else {
                break;
            };
            if n == 0 {
                break;
            }
            let block = &buf[..n];
            match block.iter().rposition(|&b| b == b'\n') {
                Some(end) => {
                    for line in block[..end].split(|&b| b == b'\n') {
                        held.take(line);
                    }
                    tail.offset += end as u64 + 1;
                }
                // A block without a newline: a line longer than any record (skipped whole), or
                // the end of a line a writer has not finished (read again next time).
                None if n == BLOCK => {
                    held.refused += 1;
                    tail.offset += n as u64;
                }
                None => break,
            }
        }
        if tail.offset != start {
            tail.print = Fingerprint::take(&mut file, tail.offset);
        }
    }
}

/// Whether the part the tail stands in is still the file it read up to its offset.
fn still_the_same(tail: &Tail) -> bool {
    let active = tail.log.active_number().ok() == Some(tail.part);
    match tail.log.open_part(tail.part, active) {
        Ok(Some(mut file)) => tail.print.holds(&mut file, tail.offset),
        // Gone (rotated away and deleted): the parts after it are read on.
        _ => true,
    }
}

fn read_full(f: &mut std::fs::File, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match f.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(n)
}

/// The time range and the buckets a chart asks for; `from_ms`/`to_ms` default to the series' own,
/// and `span_ms` (instead of `from_ms`) is a range of that length ending at `to_ms`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Range {
    pub from_ms: Option<i64>,
    pub to_ms: Option<i64>,
    pub span_ms: Option<i64>,
    pub buckets: usize,
}

/// The bucket width (whole minutes) that fits `[from, to)` into at most `buckets`.
fn bucket_ms(from: i64, to: i64, buckets: usize) -> i64 {
    let span = (to - from).max(MINUTE_MS) as i128;
    let per = (span + buckets as i128 - 1) / buckets as i128;
    let minutes = (per + MINUTE_MS as i128 - 1) / MINUTE_MS as i128;
    (minutes.max(1) * MINUTE_MS as i128).min(i64::MAX as i128 / 2) as i64
}

fn ceil_minute(ms: i64) -> i64 {
    ms.div_euclid(MINUTE_MS) * MINUTE_MS
        + if ms.rem_euclid(MINUTE_MS) > 0 {
            MINUTE_MS
        } else {
            0
        }
}

/// The part of a time-ordered list within the range, the range's bounds and the bucket width.
fn window<T>(list: &[T], r: Range, minute: impl Fn(&T) -> i64) -> (&[T], i64, i64, i64) {
    let first = list.first().map_or(0, &minute);
    let last = list.last().map_or(0, &minute) + MINUTE_MS;
    // On whole minutes: `from` down to its minute (the minute it falls in is in the range), `to` up
    // to the next (a minute that begins before it is in). A range that ends before it begins is empty.
    let to = ceil_minute(r.to_ms.unwrap_or(last));
    let from = match (r.from_ms, r.span_ms) {
        (Some(f), _) => f,
        // Not before 1970: the calendar the times are taken in.
        (None, Some(span)) => to.saturating_sub(span).max(0),
        (None, None) => first,
    };
    let from = from.div_euclid(MINUTE_MS) * MINUTE_MS;
    let a = list.partition_point(|x| minute(x) < from);
    let b = list.partition_point(|x| minute(x) < to);
    (&list[a..b.max(a)], from, to, bucket_ms(from, to, r.buckets))
}

/// A number for the JSON answer: finite ones as they are (to `decimals`), others as null.
fn num(out: &mut String, v: f64, decimals: i32) {
    use std::fmt::Write;
    if v.is_finite() {
        let f = 10f64.powi(decimals);
        let _ = write!(out, "{}", (v * f).round() / f);
    } else {
        out.push_str("null");
    }
}

/// `"name":[v,v,...]` of one column.
fn column(out: &mut String, name: &str, values: &[f64], decimals: i32) {
    out.push('"');
    out.push_str(name);
    out.push_str("\":[");
    for (i, v) in values.iter().enumerate() {
        if i > 0 {
            out.push(',');
        }
        num(out, *v, decimals);
    }
    out.push_str("],");
}

/// Weighted mean accumulators.
#[derive(Default, Clone, Copy)]
struct Mean {
    n: f64,
    sum: f64,
}

impl Mean {
    fn add(&mut self, v: f32, n: u32) {
        if n > 0 && v.is_finite() {
            self.n += n as f64;
            self.sum += v as f64 * n as f64;
        }
    }
    fn get(&self) -> f64 {
        if self.n > 0.0 {
            self.sum / self.n
        } else {
            f64::NAN
        }
    }
}

#[derive(Clone, Copy)]
struct TruckBucket {
    t: i64,
    samples: u64,
    min: [f32; 3],
    max: [f32; 3],
    moving: [[Mean; 3]; 2],
    dfc_max: f32,
    payload: Mean,
    speed: Mean,
}

fn truck_answer(truck: &str, list: &[TruckMinute], r: Range) -> String {
    let (part, from, to, width) = window(list, r, |m| m.minute_ms);
    let mut buckets: Vec<TruckBucket> = Vec::new();
    for m in part {
        let t = from + (m.minute_ms - from).div_euclid(width) * width;
        if buckets.last().is_none_or(|b| b.t != t) {
            buckets.push(TruckBucket {
                t,
                samples: 0,
                min: [f32::INFINITY; 3],
                max: [f32::NEG_INFINITY; 3],
                moving: [[Mean::default(); 3]; 2],
                dfc_max: f32::NEG_INFINITY,
                payload: Mean::default(),
                speed: Mean::default(),
            });
        }
        let b = buckets.last_mut().expect("pushed above");
        b.samples += m.samples as u64;
        for k in 0..3 {
            b.min[k] = b.min[k].min(m.min_kpa[k]);
            b.max[k] = b.max[k].max(m.max_kpa[k]);
            for l in 0..2 {
                b.moving[l][k].add(m.moving_mean_kpa[l][k], m.moving[l]);
            }
        }
        b.dfc_max = b.dfc_max.max(m.dfc_max);
        b.payload.add(m.payload_t, m.loaded);
        b.speed.add(m.speed_kmh, m.samples);
    }
    let col = |f: &dyn Fn(&TruckBucket) -> f64| buckets.iter().map(f).collect::<Vec<f64>>();
    let mut out = String::with_capacity(64 + buckets.len() * 160);
    out.push_str(&format!(
        "{{\"truck\":{},\"from_ms\":{from},\"to_ms\":{to},\"bucket_ms\":{width},\"minutes\":{},",
        serde_json::to_string(truck).expect("a string serialises"),
        part.len()
    ));
    column(&mut out, "t", &col(&|b| b.t as f64), 0);
    column(&mut out, "samples", &col(&|b| b.samples as f64), 0);
    for (k, name) in ["rack", "pitch", "roll"].iter().enumerate() {
        column(
            &mut out,
            &format!("{name}_min_kpa"),
            &col(&|b| b.min[k] as f64),
            1,
        );
        column(
            &mut out,
            &format!("{name}_max_kpa"),
            &col(&|b| b.max[k] as f64),
            1,
        );
    }
    for (l, load) in ["empty", "loaded"].iter().enumerate() {
        for (k, name) in ["rack", "pitch", "roll"].iter().enumerate() {
            let name = format!("moving_{load}_{name}_kpa");
            column(&mut out, &name, &col(&|b| b.moving[l][k].get()), 1);
        }
    }
    column(&mut out, "dfc_max", &col(&|b| b.dfc_max as f64), 3);
    column(&mut out, "payload_t", &col(&|b| b.payload.get()), 1);
    column(&mut out, "speed_kmh", &col(&|b| b.speed.get()), 1);
    out.pop();
    out.push('}');
    out
}

/// Rough samples, their G(n0) sum and sum of squares (1e-6 m³), passes, samples and tonnage: what a
/// bucket, or a stretch of passes before or after a grading, adds up.
#[derive(Default, Clone, Copy)]
struct Rough {
    samples: u64,
    passes: u64,
    n: f64,
    sum: f64,
    sq: f64,
    tonnage_t: f64,
}

impl Rough {
    fn add(&mut self, m: &SegmentMinute) {
        self.samples += m.samples as u64;
        self.passes += m.passes as u64;
        self.tonnage_t += m.tonnage_t as f64;
        if m.rough > 0 && m.g_mean.is_finite() {
            let (n, mean, sd) = (m.rough as f64, m.g_mean as f64, m.g_sd.max(0.0) as f64);
            self.n += n;
            self.sum += n * mean;
            self.sq += n * (sd * sd + mean * mean);
        }
    }
    fn mean(&self) -> f64 {
        if self.n > 0.0 {
            self.sum / self.n
        } else {
            f64::NAN
        }
    }
    /// The standard error of the mean with the passes as the independent units, as segments.json's
    /// `g_n0_se_m3` (docs/SEGMENTS.md).
    fn se(&self) -> f64 {
        if self.n == 0.0 {
            return f64::NAN;
        }
        let mean = self.mean();
        let var = (self.sq / self.n - mean * mean).max(0.0);
        (var / self.passes.max(1) as f64).sqrt()
    }
    fn json(&self) -> String {
        let mut s = String::new();
        s.push_str("{\"g_n0_e6_m3\":");
        num(&mut s, self.mean(), 3);
        s.push_str(",\"g_n0_se_e6_m3\":");
        num(&mut s, self.se(), 3);
        s.push_str(&format!(",\"passes\":{}}}", self.passes));
        s
    }
}

fn segment_answer(
    segment: u32,
    list: &[SegmentMinute],
    r: Range,
    gradings: &[i64],
    compare_passes: u64,
) -> String {
    let (part, from, to, width) = window(list, r, |m| m.minute_ms);
    let mut buckets: Vec<(i64, Rough)> = Vec::new();
    for m in part {
        let t = from + (m.minute_ms - from).div_euclid(width) * width;
        if buckets.last().is_none_or(|b| b.0 != t) {
            buckets.push((t, Rough::default()));
        }
        buckets.last_mut().expect("pushed above").1.add(m);
    }
    let col = |f: &dyn Fn(&(i64, Rough)) -> f64| buckets.iter().map(f).collect::<Vec<f64>>();
    let mut out = String::with_capacity(256 + buckets.len() * 64);
    out.push_str(&format!(
        "{{\"segment\":{segment},\"from_ms\":{from},\"to_ms\":{to},\"bucket_ms\":{width},\"minutes\":{},",
        part.len()
    ));
    column(&mut out, "t", &col(&|b| b.0 as f64), 0);
    column(&mut out, "samples", &col(&|b| b.1.samples as f64), 0);
    column(&mut out, "passes", &col(&|b| b.1.passes as f64), 0);
    column(&mut out, "rough_samples", &col(&|b| b.1.n), 0);
    column(&mut out, "g_n0_e6_m3", &col(&|b| b.1.mean()), 3);
    column(&mut out, "g_n0_se_e6_m3", &col(&|b| b.1.se()), 3);
    column(&mut out, "tonnage_t", &col(&|b| b.1.tonnage_t), 1);
    out.push_str("\"gradings\":[");
    for (i, g) in gradings.iter().enumerate() {
        if i > 0 {
            out.push(',');
        }
        out.push_str(&g.to_string());
    }
    out.push_str("],\"last_grading\":");
    match gradings.last() {
        Some(&at) => {
            let i = list.partition_point(|m| m.minute_ms < at.div_euclid(MINUTE_MS) * MINUTE_MS);
            // Before: the minutes before the grading's, back until `compare_passes` passes; after:
            // those after its minute, on until as many (the grading's own minute is neither).
            let mut before = Rough::default();
            for m in list[..i].iter().rev() {
                if before.passes >= compare_passes {
                    break;
                }
                before.add(m);
            }
            let j = list.partition_point(|m| m.minute_ms <= at.div_euclid(MINUTE_MS) * MINUTE_MS);
            let mut after = Rough::default();
            for m in &list[j..] {
                if after.passes >= compare_passes {
                    break;
                }
                after.add(m);
            }
            out.push_str(&format!(
                "{{\"graded_ms\":{at},\"passes_compared\":{compare_passes},\"before\":{},\"after\":{}}}",
                before.json(),
                after.json()
            ));
        }
        None => out.push_str("null"),
    }
    out.push('}');
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(truck: &str, minute: i64, rack_max: f64, seg: Option<(u32, u32, f64, f64)>) -> String {
        let segments = seg.map_or(String::new(), |(s, passes, g, sd)| {
            format!("[{s},10,{passes},10,{g},{sd},100.0]")
        });
        format!(
            "{{\"truck\":\"{truck}\",\"minute_ms\":{},\"samples\":60,\"min_kpa\":[-1,-2,-3],\
             \"max_kpa\":[{rack_max},2,3],\"moving_empty\":0,\"moving_empty_mean_kpa\":null,\
             \"moving_loaded\":60,\"moving_loaded_mean_kpa\":[10,20,30],\"dfc_max\":1.5,\
             \"loaded\":60,\"payload_t\":200,\"speed_kmh\":30,\"segments\":[{segments}]}}",
            minute * MINUTE_MS
        )
    }

    fn held(lines: &[String]) -> Held {
        let mut h = Held::default();
        for l in lines {
            h.take(l.as_bytes());
        }
        h
    }

    #[test]
    fn a_month_merged_into_buckets_keeps_every_peak() {
        let lines: Vec<String> = (0..43_200)
            .map(|m| {
                line(
                    "HT1",
                    28_000_000 + m,
                    if m == 12_345 { 9000.0 } else { 100.0 },
                    None,
                )
            })
            .collect();
        let h = held(&lines);
        let answer = truck_answer(
            "HT1",
            &h.trucks["HT1"],
            Range {
                from_ms: None,
                to_ms: None,
                span_ms: None,
                buckets: 600,
            },
        );
        let v: serde_json::Value = serde_json::from_str(&answer).unwrap();
        assert_eq!(v["bucket_ms"], 72 * MINUTE_MS);
        assert_eq!(v["t"].as_array().unwrap().len(), 600);
        assert_eq!(v["minutes"], 43_200);
        let max: Vec<f64> = v["rack_max_kpa"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        assert_eq!(max.iter().filter(|&&x| x == 9000.0).count(), 1);
        assert_eq!(max[12_345 / 72], 9000.0);
        assert_eq!(v["samples"][0], 72 * 60);
    }

    #[test]
    fn a_buckets_g_n0_pools_its_minutes_and_a_grading_is_compared_over_passes() {
        // Two minutes of 10 rough samples each: means 100 and 300 (sd 0) pool to mean 200, sd 100,
        // and with 2 passes a standard error of 100 / sqrt(2).
        let lines = vec![
            line("A", 100, 0.0, Some((5, 1, 100.0, 0.0))),
            line("B", 101, 0.0, Some((5, 1, 300.0, 0.0))),
            line("A", 200, 0.0, Some((5, 1, 40.0, 0.0))),
            line("A", 201, 0.0, Some((5, 1, 60.0, 0.0))),
        ];
        let h = held(&lines);
        let r = Range {
            from_ms: Some(100 * MINUTE_MS),
            to_ms: Some(102 * MINUTE_MS),
            span_ms: None,
            buckets: 1,
        };
        let graded = 150 * MINUTE_MS + 5;
        let v: serde_json::Value =
            serde_json::from_str(&segment_answer(5, &h.segments[&5], r, &[graded], 2)).unwrap();
        assert_eq!(v["g_n0_e6_m3"][0], 200.0);
        let se = v["g_n0_se_e6_m3"][0].as_f64().unwrap();
        assert!((se - 100.0 / 2f64.sqrt()).abs() < 1e-3, "{se}");
        let last = &v["last_grading"];
        assert_eq!(last["before"]["g_n0_e6_m3"], 200.0);
        assert_eq!(last["after"]["g_n0_e6_m3"], 50.0);
        assert_eq!(last["after"]["passes"], 2);
    }

    #[test]
    fn damaged_lines_are_counted_and_a_record_written_again_replaces_its_minute() {
        let lines = vec![
            line("A", 1, 5.0, None),
            "{not json".to_string(),
            line("A", 1, 7.0, None),
            line("A", 0, 3.0, None),
            "{\"truck\":\"A\",\"minute_ms\":61}".to_string(),
            line("A", 100_000_000_000_000, 1.0, None),
            line("A", -1, 1.0, None),
        ];
        let h = held(&lines);
        assert_eq!(h.refused, 4);
        let list = &h.trucks["A"];
        assert_eq!(list.len(), 2);
        assert_eq!((list[0].minute_ms, list[1].max_kpa[0]), (0, 7.0));
        assert_eq!(h.points, 2);
    }

    /// Lines cut, spliced and bit-flipped from good ones, and bytes at random: each is taken or counted
    /// as refused, never a panic, and the answers of whatever was taken are JSON.
    #[test]
    fn mangled_lines_are_refused_or_taken_never_a_panic() {
        let good = line("A", 5, 100.0, Some((3, 2, 250.0, 10.0)));
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut next = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            seed
        };
        let mut h = Held::default();
        for k in 0..20_000 {
            let mut b = good.clone().into_bytes();
            match k % 4 {
                0 => b.truncate((next() % b.len() as u64) as usize),
                1 => {
                    let i = (next() % b.len() as u64) as usize;
                    b[i] ^= 1 << (next() % 8);
                }
                2 => {
                    let i = (next() % b.len() as u64) as usize;
                    let j = (next() % b.len() as u64) as usize;
                    let cut: Vec<u8> = b[i.min(j)..i.max(j)].to_vec();
                    b.extend_from_slice(&cut);
                }
                _ => b = (0..(next() % 200)).map(|_| next() as u8).collect(),
            }
            h.take(&b);
        }
        assert!(h.refused > 10_000, "{}", h.refused);
        for (truck, list) in &h.trucks {
            let r = Range {
                from_ms: None,
                to_ms: None,
                span_ms: None,
                buckets: 7,
            };
            serde_json::from_str::<serde_json::Value>(&truck_answer(truck, list, r)).unwrap();
        }
        for (segment, list) in &h.segments {
            let r = Range {
                from_ms: None,
                to_ms: None,
                span_ms: None,
                buckets: 7,
            };
            let text = segment_answer(*segment, list, r, &[0, i64::MAX / 4], 20);
            serde_json::from_str::<serde_json::Value>(&text).unwrap();
        }
    }

    #[test]
    fn past_the_bound_the_oldest_points_are_let_go() {
        let mut h = Held::default();
        let per = MAX_POINTS / 4 + 1;
        for t in 0..4 {
            let list: Vec<TruckMinute> = (0..per as i64)
                .map(|m| TruckMinute {
                    minute_ms: m * MINUTE_MS,
                    samples: 1,
                    min_kpa: [0.0; 3],
                    max_kpa: [0.0; 3],
                    moving: [0; 2],
                    moving_mean_kpa: [[0.0; 3]; 2],
                    dfc_max: 0.0,
                    loaded: 0,
                    payload_t: 0.0,
                    speed_kmh: 0.0,
                })
                .collect();
            h.trucks.insert(format!("T{t}"), list);
        }
        h.points = 4 * per;
        h.let_go_of_the_oldest();
        assert!(h.points <= MAX_POINTS / 10 * 9 + 4, "{}", h.points);
        let first = h.trucks["T0"][0].minute_ms;
        assert!(h.trucks.values().all(|l| l[0].minute_ms == first));
        assert_eq!(h.let_go as usize, 4 * per - h.points);
    }
}
