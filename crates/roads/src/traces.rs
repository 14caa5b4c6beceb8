//! The trucks' moving traces, accumulated on a grid: how often trucks crossed each cell, at what
//! height, and where their payload state flipped (loading and dump areas).
//!
//! Consecutive moving samples of one truck are joined by a straight line and the line is drawn into the
//! grid cell by cell (the length inside each), so a cell's weight counts traversals (one per truck pass
//! across it) whatever the sampling rate. Memory grows with the area the trucks drove on, not with the
//! number of samples.

use std::collections::HashMap;

use haulmon_core::geodesy::{plane_position, GeodeticOrigin, LocalPlane};
use haulmon_core::sample::{LoadState, PositionKind, StrutSample};
use haulmon_core::snapshot::{Reader, Snap, SnapError};
use haulmon_core::snapshot_fields;

/// How traces are drawn into the grid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TraceParams {
    /// Grid cell size, m.
    pub cell_m: f64,
    /// Samples slower than this are not traces (parked, loading, queueing, dumping), km/h.
    pub min_speed_kmh: f64,
    /// Two consecutive samples farther apart than this are not joined (a gap, a jump), m.
    pub max_step_m: f64,
    /// ... nor those further apart in time, ms.
    pub max_gap_ms: i64,
}

impl From<&haulmon_core::config::Roads> for TraceParams {
    fn from(r: &haulmon_core::config::Roads) -> Self {
        TraceParams {
            cell_m: r.cell_m,
            min_speed_kmh: r.min_speed_kmh,
            max_step_m: r.max_step_m,
            max_gap_ms: (r.max_gap_s * 1000.0).round() as i64,
        }
    }
}

impl Default for TraceParams {
    fn default() -> Self {
        TraceParams::from(&haulmon_core::config::Roads::default())
    }
}

/// One grid cell's accumulated traces.
#[derive(Debug, Clone, Copy, Default)]
pub struct Cell {
    /// Traversals (drawn length over the cell size).
    pub weight: f32,
    /// Weighted sum of heights, and the weight that had a height.
    pub z_sum: f64,
    pub z_weight: f32,
}

/// Where a truck's payload state flipped: to loaded at a loading area, to empty at a dump.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlipEvent {
    pub loading: bool,
    pub x_m: f64,
    pub y_m: f64,
    pub z_m: f64,
    pub time_ms: i64,
}

#[derive(Debug, Clone, Copy)]
struct LastPoint {
    x: f64,
    y: f64,
    z: f64,
    time_ms: i64,
    moving: bool,
    load: LoadState,
    speed_mps: f32,
}

/// Bins of the intervals between a truck's consecutive samples: upper edges 2^(k/2) s, from 1 s to
/// 128 s, and one above.
const INTERVAL_BINS: usize = 16;

/// The upper edges of the bins but the last, ms: 1000 × 2^(k/2), rounded.
const INTERVAL_EDGES_MS: [i64; INTERVAL_BINS - 1] = [
    1000, 1414, 2000, 2828, 4000, 5657, 8000, 11314, 16000, 22627, 32000, 45255, 64000, 90510,
    128000,
];

/// The bin of an interval of `ms` milliseconds.
fn interval_bin(ms: i64) -> usize {
    INTERVAL_EDGES_MS.partition_point(|&edge| edge < ms)
}

/// The upper edge of bin `k` but the last, s.
fn interval_edge_s(k: usize) -> f64 {
    INTERVAL_EDGES_MS[k] as f64 / 1000.0
}

/// The longest sampling interval the joining adapts to, s: sparser logs keep `roads.max_gap_s` as it is.
pub const MAX_ADAPTED_INTERVAL_S: f64 = 64.0;

/// Consecutive samples are joined across at most this many of their truck's sampling intervals.
const GAP_INTERVALS: f64 = 2.0;

/// ... and over at most this many times the distance their speeds cover in the time between them.
const STEP_SPEED_FACTOR: f64 = 1.5;

/// Traces of a fleet, fed sample by sample (in each truck's time order).
#[derive(Debug, Clone)]
pub struct Traces {
    pub params: TraceParams,
    pub cells: HashMap<(i32, i32), Cell>,
    pub flips: Vec<FlipEvent>,
    last: Vec<Option<LastPoint>>,
    /// Per truck, how many intervals between its consecutive moving samples fell in each bin
    /// ([`interval_bin`]): its sampling interval is their median.
    intervals: Vec<[u32; INTERVAL_BINS]>,
    /// Samples seen, and those with a position (mine-grid, or geodetic in the plane of [`Traces::origin`]) that
    /// were moving.
    pub samples: u64,
    pub moving_with_position: u64,
    /// Log time of the first and last sample with a position, ms.
    pub span_ms: Option<(i64, i64)>,
    /// ... and of the first and last moving one: what a window of traces is judged by (a parked
    /// truck's rows two hours after 25 minutes of driving made that window look long, found from
    /// outside on #38).
    pub moving_span_ms: Option<(i64, i64)>,
    /// The plane geodetic positions are drawn in: given (the network's), or set near the first
    /// geodetic sample ([`Traces::origin`]).
    plane: Option<LocalPlane>,
}

impl Traces {
    pub fn new(params: TraceParams) -> Traces {
        Traces::with_origin(params, None)
    }

    /// The origin of the plane geodetic positions are drawn in, once there is one.
    pub fn origin(&self) -> Option<GeodeticOrigin> {
        self.plane.map(|p| p.origin)
    }

    /// Traces whose geodetic positions are taken to the plane of `origin` (that of the network they
    /// will be merged into); without one, the first geodetic sample sets it.
    pub fn with_origin(params: TraceParams, origin: Option<GeodeticOrigin>) -> Traces {
        Traces {
            plane: origin.map(LocalPlane::new),
            params,
            cells: HashMap::new(),
            flips: Vec::new(),
            last: Vec::new(),
            intervals: Vec::new(),
            samples: 0,
            moving_with_position: 0,
            span_ms: None,
            moving_span_ms: None,
        }
    }

    /// Cell index of a point.
    pub fn cell_of(&self, x: f64, y: f64) -> (i32, i32) {
        let c = self.params.cell_m;
        ((x / c).floor() as i32, (y / c).floor() as i32)
    }

    pub fn add(&mut self, s: &StrutSample) {
        self.samples += 1;
        if self.plane.is_none()
            && s.position_kind == PositionKind::Geodetic as u8
            && s.pos_a.is_finite()
            && s.pos_b.is_finite()
        {
            self.plane = Some(LocalPlane::new(GeodeticOrigin::near(s.pos_a, s.pos_b)));
        }
        let Some([x, y, z]) = plane_position(s, self.plane.as_ref()) else {
            return;
        };
        if !(x.is_finite() && y.is_finite()) {
            return;
        }
        let t = s.truck as usize;
        if self.last.len() <= t {
            self.last.resize(t + 1, None);
            self.intervals.resize(t + 1, [0; INTERVAL_BINS]);
        }
        self.span_ms = Some(self.span_ms.map_or((s.time_ms, s.time_ms), |(a, b)| {
            (a.min(s.time_ms), b.max(s.time_ms))
        }));
        let moving = s.speed_mps as f64 * 3.6 >= self.params.min_speed_kmh;
        let load = s.load();
        let prev = self.last[t];
        if let Some(p) = prev {
            if p.load != load {
                self.flips.push(FlipEvent {
                    loading: load == LoadState::Loaded,
                    x_m: x,
                    y_m: y,
                    z_m: z,
                    time_ms: s.time_ms,
                });
            }
        }
        // The interval between moving fixes: a log may keep a parked truck's rows every second and
        // its moving ones every 30 s (found from outside on #38).
        if let Some(p) = prev.filter(|p| moving && p.moving && s.time_ms > p.time_ms) {
            let bin = &mut self.intervals[t][interval_bin(s.time_ms - p.time_ms)];
            *bin = bin.saturating_add(1);
        }
        if moving {
            self.moving_with_position += 1;
            self.moving_span_ms = Some(
                self.moving_span_ms
                    .map_or((s.time_ms, s.time_ms), |(a, b)| {
                        (a.min(s.time_ms), b.max(s.time_ms))
                    }),
            );
            match prev {
                Some(p) if p.moving && s.time_ms >= p.time_ms => {
                    // Joined when the time between them is within the longer of max_gap_s and two of
                    // the truck's sampling intervals, and the step within the longer of max_step_m and
                    // what its speeds cover, with a margin, in that time (at most two intervals): fixes
                    // every 30 s are 250 m apart at 30 km/h, and learned nothing with the defaults
                    // (found from outside on #38). At 1 Hz both are max_gap_s and max_step_m.
                    let dt_ms = s.time_ms - p.time_ms;
                    let sampling_gap_ms = self
                        .interval_ms(t)
                        .map_or(0.0, |i| GAP_INTERVALS * i as f64);
                    let gap_ms = sampling_gap_ms.max(self.params.max_gap_ms as f64);
                    let step_m = (STEP_SPEED_FACTOR
                        * p.speed_mps.max(s.speed_mps) as f64
                        * (dt_ms as f64).min(sampling_gap_ms)
                        / 1000.0)
                        .max(self.params.max_step_m);
                    if dt_ms as f64 <= gap_ms && (x - p.x).hypot(y - p.y) <= step_m {
                        self.draw([p.x, p.y, p.z], [x, y, z]);
                    }
                }
                // A lone sample (after a gap or a jump) is no line: it draws nothing.
                _ => {}
            }
        }
        self.last[t] = Some(LastPoint {
            x,
            y,
            z,
            time_ms: s.time_ms,
            moving,
            load,
            speed_mps: if s.speed_mps.is_finite() {
                s.speed_mps
            } else {
                0.0
            },
        });
    }

    /// Truck `t`'s sampling interval, ms: the upper edge of the bin that holds the median of the
    /// intervals between its consecutive samples; None before it has one, or when it is sparser than
    /// [`MAX_ADAPTED_INTERVAL_S`].
    fn interval_ms(&self, t: usize) -> Option<i64> {
        median_edge_s(&self.intervals[t])
            .filter(|&s| s <= MAX_ADAPTED_INTERVAL_S)
            .map(|s| (s * 1000.0).round() as i64)
    }

    /// The fleet's sampling interval, s: the median bin's upper edge over every truck's intervals.
    pub fn sampling_interval_s(&self) -> Option<f64> {
        let mut all = [0u32; INTERVAL_BINS];
        for truck in &self.intervals {
            for (a, b) in all.iter_mut().zip(truck) {
                *a = a.saturating_add(*b);
            }
        }
        median_edge_s(&all)
    }

    /// Draw the line a → b: each cell it crosses gets the length inside it, in cells (the line is cut
    /// where it crosses the grid lines, so the weight is exact whatever the sampling rate).
    fn draw(&mut self, a: [f64; 3], b: [f64; 3]) {
        let c = self.params.cell_m;
        let len = (b[0] - a[0]).hypot(b[1] - a[1]);
        if len == 0.0 {
            return;
        }
        let mut cuts = vec![0.0, 1.0];
        for axis in 0..2 {
            let (lo, hi) = (a[axis].min(b[axis]), a[axis].max(b[axis]));
            let mut k = (lo / c).floor() + 1.0;
            while k * c < hi {
                cuts.push((k * c - a[axis]) / (b[axis] - a[axis]));
                k += 1.0;
            }
        }
        cuts.sort_by(f64::total_cmp);
        for w in cuts.windows(2) {
            let (t0, t1) = (w[0], w[1]);
            if t1 <= t0 {
                continue;
            }
            let f = 0.5 * (t0 + t1);
            self.deposit(
                a[0] + f * (b[0] - a[0]),
                a[1] + f * (b[1] - a[1]),
                a[2] + f * (b[2] - a[2]),
                ((t1 - t0) * len / c) as f32,
            );
        }
    }

    fn deposit(&mut self, x: f64, y: f64, z: f64, w: f32) {
        let key = self.cell_of(x, y);
        let c = self.cells.entry(key).or_default();
        c.weight += w;
        if z.is_finite() {
            c.z_sum += z * w as f64;
            c.z_weight += w;
        }
    }
}

/// The upper edge of the bin that holds the median count, s (the last bin's is infinite).
fn median_edge_s(bins: &[u32; INTERVAL_BINS]) -> Option<f64> {
    let total: u64 = bins.iter().map(|&c| c as u64).sum();
    if total == 0 {
        return None;
    }
    let mut seen = 0u64;
    for (k, &c) in bins.iter().enumerate() {
        seen += c as u64;
        if 2 * seen >= total {
            return Some(if k + 1 == INTERVAL_BINS {
                f64::INFINITY
            } else {
                interval_edge_s(k)
            });
        }
    }
    unreachable!("the counts add up to the total")
}

snapshot_fields!(Cell {
    weight,
    z_sum,
    z_weight
});
snapshot_fields!(FlipEvent {
    loading,
    x_m,
    y_m,
    z_m,
    time_ms
});
snapshot_fields!(LastPoint {
    x,
    y,
    z,
    time_ms,
    moving,
    load,
    speed_mps
});

/// Traces go into the live daemon's snapshots (the window it is learning from), so that a restart
/// learns from the same samples as an uninterrupted run. The parameters are the config's and are not
/// saved: a snapshot of another config is not loaded. Cells are saved in key order, so equal traces
/// give equal bytes.
impl Traces {
    pub fn save_state(&self, out: &mut Vec<u8>) {
        let mut cells: Vec<(&(i32, i32), &Cell)> = self.cells.iter().collect();
        cells.sort_unstable_by_key(|(k, _)| **k);
        cells.len().save(out);
        for ((cx, cy), c) in cells {
            (*cx, *cy).save(out);
            c.save(out);
        }
        self.flips.save(out);
        self.last.save(out);
        self.intervals.save(out);
        self.samples.save(out);
        self.moving_with_position.save(out);
        self.span_ms.save(out);
        self.moving_span_ms.save(out);
        self.origin().map(|o| (o.lat_deg, o.lon_deg)).save(out);
    }

    pub fn load_state(params: TraceParams, r: &mut Reader<'_>) -> Result<Traces, SnapError> {
        let n: usize = Snap::load(r)?;
        if n > r.remaining() {
            return Err(SnapError(format!(
                "{n} trace cells with {} bytes left",
                r.remaining()
            )));
        }
        let mut cells = HashMap::with_capacity(n);
        for _ in 0..n {
            let key: (i32, i32) = Snap::load(r)?;
            cells.insert(key, Cell::load(r)?);
        }
        Ok(Traces {
            params,
            cells,
            flips: Snap::load(r)?,
            last: Snap::load(r)?,
            intervals: Snap::load(r)?,
            samples: Snap::load(r)?,
            moving_with_position: Snap::load(r)?,
            span_ms: Snap::load(r)?,
            moving_span_ms: Snap::load(r)?,
            plane: Option::<(f64, f64)>::load(r)?
                .map(|(lat_deg, lon_deg)| LocalPlane::new(GeodeticOrigin { lat_deg, lon_deg })),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn traces_come_back_from_their_snapshot_and_go_on_the_same() {
        let mut a = Traces::new(TraceParams::default());
        for k in 0..200 {
            let x = k as f64 * 7.3;
            a.add(&sample(k % 3, k as i64, x, 0.4 * x, 25.0, k % 50 < 25));
        }
        let mut bytes = Vec::new();
        a.save_state(&mut bytes);
        let mut r = Reader::new(&bytes);
        let mut b = Traces::load_state(TraceParams::default(), &mut r).unwrap();
        assert_eq!(r.remaining(), 0);
        let mut again = Vec::new();
        b.save_state(&mut again);
        assert_eq!(bytes, again);
        // The per-truck last points came back too: the next samples draw the same lines.
        for t in [&mut a, &mut b] {
            t.add(&sample(0, 300, 1500.0, 600.0, 25.0, false));
            t.add(&sample(0, 301, 1510.0, 604.0, 25.0, false));
        }
        let (mut x, mut y) = (Vec::new(), Vec::new());
        a.save_state(&mut x);
        b.save_state(&mut y);
        assert_eq!(x, y);
        // Cut short: an error, not a panic.
        let cut = Traces::load_state(
            TraceParams::default(),
            &mut Reader::new(&bytes[..bytes.len() / 2]),
        );
        assert!(cut.is_err());
    }

    fn sample(truck: u32, t_s: i64, x: f64, y: f64, kmh: f32, loaded: bool) -> StrutSample {
        StrutSample {
            time_ms: t_s * 1000,
            pos_a: x,
            pos_b: y,
            pos_c: 100.0,
            speed_mps: kmh / 3.6,
            truck,
            load_state: loaded as u8,
            position_kind: PositionKind::Grid as u8,
            ..Default::default()
        }
    }

    #[test]
    fn a_straight_pass_weighs_one_traversal_per_cell_whatever_the_sampling() {
        for spacing in [3.0, 9.0, 27.0] {
            let mut t = Traces::new(TraceParams::default());
            let mut x = 0.0;
            let mut k = 0;
            while x <= 400.0 {
                t.add(&sample(0, k, x + 0.01, 2.0, 30.0, false));
                x += spacing;
                k += 1;
            }
            // Cells well inside the line.
            for cx in 10..80 {
                let w = t.cells.get(&(cx, 0)).map_or(0.0, |c| c.weight);
                assert!(
                    (w - 1.0).abs() < 0.2,
                    "spacing {spacing}: cell {cx} weighs {w}"
                );
            }
        }
    }

    /// A log that keeps a parked truck's rows every second and its moving ones every 30 s: the
    /// interval is that of the moving fixes, and they are joined (before, the parked rows made it 1 s
    /// and 30 s fixes 250 m apart were not joined: a fifth of a road learned, found from outside on #38).
    #[test]
    fn the_sampling_interval_is_that_of_the_moving_fixes() {
        let mut t = Traces::new(TraceParams::default());
        let mut time_s = 0;
        for pass in 0..4 {
            for _ in 0..120 {
                t.add(&sample(0, time_s, 0.0, 0.0, 0.0, pass % 2 == 0));
                time_s += 1;
            }
            for k in 0..5 {
                t.add(&sample(
                    0,
                    time_s,
                    k as f64 * 250.0,
                    0.0,
                    30.0,
                    pass % 2 == 0,
                ));
                time_s += 30;
            }
        }
        let interval = t.sampling_interval_s().unwrap();
        assert!((22.0..=32.0).contains(&interval), "{interval} s");
        let drawn: f32 = t.cells.values().map(|c| c.weight).sum();
        assert!(drawn > 3.0 * 1000.0 / 4.0, "{drawn} cells' worth drawn");
    }

    #[test]
    fn slow_samples_and_jumps_draw_nothing_and_flips_are_kept() {
        let mut t = Traces::new(TraceParams::default());
        t.add(&sample(0, 0, 0.0, 0.0, 2.0, false));
        t.add(&sample(0, 10, 0.0, 0.0, 2.0, true));
        assert!(t.cells.is_empty());
        assert_eq!(t.flips.len(), 1);
        assert!(t.flips[0].loading);
        t.add(&sample(0, 11, 10.0, 0.0, 20.0, true));
        t.add(&sample(0, 12, 500.0, 0.0, 20.0, true));
        // Two lone points, no line across the 490 m jump: nothing drawn.
        let total: f32 = t.cells.values().map(|c| c.weight).sum();
        assert_eq!(total, 0.0);
    }
}
