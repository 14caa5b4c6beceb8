//! The road network learned from the trucks' position traces: haul roads with stable ids, the junctions
//! between them, and the loading and dump areas at their ends (docs/ROADS.md).
//!
//! Method: kernel density estimation and skeletonisation, the family of map-construction methods of
//! Davies, Beresford & Hopper (2006, "Scalable, distributed, real-time map generation", IEEE Pervasive
//! Computing 5(4)) and Biagioni & Eriksson (2012, "Map inference in the face of noise and disparity",
//! ACM SIGSPATIAL), compared with the other families in Ahmed et al. (2015, GeoInformatica 19(3)). It
//! suits a mine: the traffic is dense and repeated (hundreds of passes a day on the same few kilometres),
//! the roads are wide (two lanes of a 9 m wide truck), and the density averages the GNSS noise away.
//! Samples below walking pace are left out (parked, queueing, loading, dumping), and the payload flips
//! locate the loading and dump areas, whose blobs of turning traffic are cut out of the skeleton.
//!
//! Steps: [`traces`] draws each truck's moving samples into a grid; [`raster`] smooths it, thresholds it
//! at a number of traversals and thins it to a one-cell skeleton; [`graph`] walks the skeleton into
//! nodes and edges, prunes spurs and re-centres each edge on the traces; [`network`] matches the result
//! to the previous network so that ids, names, sections and segment counts stay put, and writes the
//! site file and a GeoJSON view.

pub mod graph;
pub mod network;
pub mod raster;
pub mod traces;

use graph::Graph;
pub use raster::TraceError;
use raster::{Mask, Raster};
pub use traces::{TraceParams, Traces};

use haulmon_core::site::AreaKind;

/// The learner's parameters: config `[roads]` (docs/CONFIG.md), checked by the config's validation.
pub use haulmon_core::config::Roads as LearnParams;

/// An edge of the learned network, before it is matched to the previous one.
#[derive(Debug, Clone, PartialEq)]
pub struct LearnedRoad {
    /// Centre line, mine grid x, y, z (m); z is the traces' mean height there (NaN without one).
    pub points: Vec<[f64; 3]>,
}

/// A cluster of payload flips.
#[derive(Debug, Clone, PartialEq)]
pub struct LearnedArea {
    pub kind: AreaKind,
    pub centre: [f64; 3],
    pub radius_m: f64,
    pub events: u64,
}

/// What the traces show, before matching.
#[derive(Debug, Clone)]
pub struct Learned {
    pub roads: Vec<LearnedRoad>,
    pub areas: Vec<LearnedArea>,
}

/// Whether a window of traces is enough to judge a network by (`roads.min_window_hours` and
/// `min_window_samples`): the last 43 s of a log (107 samples) retired every road of a network that
/// six hours of the same traffic had learned, because they were not in it (found from outside on #38).
/// A window that is not keeps the network before it.
pub fn judge(traces: &Traces, params: &LearnParams) -> Result<(), TraceError> {
    let span_ms = traces.moving_span_ms.map_or(0, |(a, b)| b - a);
    if traces.moving_with_position < params.min_window_samples
        || (span_ms as f64) < params.min_window_hours * 3_600_000.0
    {
        return Err(TraceError::TooThin {
            moving: traces.moving_with_position,
            span_ms,
            min_samples: params.min_window_samples,
            min_hours: params.min_window_hours,
        });
    }
    Ok(())
}

/// A span of log time in words: seconds, minutes or hours.
fn span_words(ms: i64) -> String {
    let s = ms as f64 / 1000.0;
    if s < 120.0 {
        format!("{s:.0} s")
    } else if s < 7200.0 {
        format!("{:.0} min", s / 60.0)
    } else {
        format!("{:.1} h", s / 3600.0)
    }
}

/// Learn the road network from accumulated traces. Roads that end at a loading or dump area end at its
/// centre.
pub fn learn(traces: &Traces, params: &LearnParams) -> Result<Learned, TraceError> {
    learn_network(traces, params).map_err(|e| match (e, traces.sampling_interval_s()) {
        // Fixes sparser than the joining adapts to draw no lines: say which setting joins them.
        (
            TraceError::NoPositions
            | TraceError::TooFewTraversals { .. }
            | TraceError::NoRoad { .. },
            Some(interval_s),
        ) if traces.moving_with_position > 0
            && interval_s > traces::MAX_ADAPTED_INTERVAL_S
            && interval_s > params.max_gap_s =>
        {
            TraceError::TooSparse {
                interval_s: interval_s / 2f64.sqrt(),
                max_gap_s: params.max_gap_s,
            }
        }
        (e, _) => e,
    })
}

fn learn_network(traces: &Traces, params: &LearnParams) -> Result<Learned, TraceError> {
    let cell = params.cell_m;
    let sigma = params.blur_m / cell;
    let margin = (3.0 * sigma).ceil() as usize + 2;
    let road = road_density(params);
    let too_few = |e: TraceError| match e {
        TraceError::TooFewTraversals { .. } => TraceError::TooFewTraversals {
            min_traversals: params.min_traversals as f32,
        },
        e => e,
    };
    // The raster spans the cells more than one pass crossed (one weighs at most the square root of
    // 2, crossing a cell corner to corner), so a stray fix kilometres away cannot blow it up.
    let span = road.max(SINGLE_PASS_MAX_WEIGHT);
    let weights = Raster::from_traces(traces, margin, false, span).map_err(too_few)?;
    let heights = Raster::from_traces(traces, margin, true, span).map_err(too_few)?;
    let density = weights.blurred(sigma);

    let areas = areas(traces, params);
    let mut mask = Mask::threshold(&density, road);
    let width_cells = (2.0 * params.half_width_m / cell).ceil() as usize;
    mask.clean(
        width_cells * width_cells,
        ((params.min_new_road_m / cell).ceil() as usize) * 2,
    );
    // Turning and queueing traffic makes blobs in the loading and dump areas: their skeleton is cut
    // out, and the roads end at their rim. An area that is a stop on a road (the mask in it no wider
    // than the roads that reach it, [`is_blob`]) is a place on the road, not a hole in it: stops 100 m
    // apart on a through road cut 200 m of it out (found from outside on #38).
    let widths = raster::half_widths(&mask);
    mask.thin();
    let blobs: Vec<&LearnedArea> = areas
        .iter()
        .filter(|a| is_blob(&mask, &widths, &weights, a))
        .collect();
    for iy in 0..mask.ny {
        for ix in 0..mask.nx {
            let p = weights.centre(ix, iy);
            if blobs.iter().any(|a| inside(a, p, 0.0)) {
                mask.on[iy * mask.nx + ix] = false;
            }
        }
    }
    let mut g = Graph::from_skeleton(&mask, &weights);
    let keep_end = |p: [f64; 2]| areas.iter().any(|a| inside(a, p, 3.0 * cell));
    // A stretch driven fewer than min_traversals times (less half a pass for the noise of the
    // count) is a detour, not a road.
    let light = |e: &graph::Edge| {
        passes_along(&weights, &e.points, params.half_width_m) < params.min_traversals - 0.5
    };
    g.prune(
        params.spur_m,
        params.min_new_road_m,
        params.half_width_m,
        &keep_end,
        &light,
    );
    let floor = 0.5 * road;
    let mut lines: Vec<Vec<[f64; 2]>> = g
        .edges
        .iter()
        .map(|e| {
            let centred = graph::centre_on_traces(&e.points, &density, params.half_width_m, floor);
            graph::simplify(&centred, 0.5)
        })
        .filter(|line| graph::length(line) >= params.min_new_road_m.min(params.spur_m))
        .collect();
    graph::refine_junctions(&mut lines, params.half_width_m, params.half_width_m);
    for a in &blobs {
        while join_through(&mut lines, a, params.half_width_m, cell) {}
    }
    let mut roads = Vec::with_capacity(lines.len());
    // A line's end that another line ends at, or runs past, is a junction.
    let at_a_junction = |k: usize, end: [f64; 2]| {
        lines.iter().enumerate().any(|(other, l)| {
            other != k
                && l.windows(2)
                    .any(|w| graph::distance_to_piece(end, w[0], w[1]) <= 2.0 * cell)
        })
    };
    for (k, line) in lines.iter().enumerate() {
        let mut points: Vec<[f64; 3]> = line
            .iter()
            .map(|p| [p[0], p[1], height_near(&heights, *p)])
            .collect();
        // A road that ends at a loading or dump area runs on to its centre, where the trucks load or
        // dump, as a surveyed route does: the area's traffic is on the road's last segments. Into a
        // blob every road does (the area is their node); into an area on the road only a dead end
        // does, so a junction by a stop stays where its roads meet (the area pulled it 15 m to its
        // centre and kinked the crossing roads, found from outside on #38).
        for at_start in [true, false] {
            let end = if at_start {
                points[0]
            } else {
                points[points.len() - 1]
            };
            if let Some(a) = areas.iter().find(|a| {
                inside(a, [end[0], end[1]], 3.0 * cell)
                    && (blobs.iter().any(|b| std::ptr::eq(*b, *a))
                        || !at_a_junction(k, [end[0], end[1]]))
            }) {
                if (a.centre[0] - end[0]).hypot(a.centre[1] - end[1]) > cell {
                    if at_start {
                        points.insert(0, a.centre);
                    } else {
                        points.push(a.centre);
                    }
                }
            }
        }
        roads.push(LearnedRoad { points });
    }
    // Trucks that moved and left no road are a finding, not an empty network written with success.
    if roads.is_empty() {
        return Err(TraceError::NoRoad {
            min_new_road_m: params.min_new_road_m,
            min_traversals: params.min_traversals,
        });
    }
    Ok(Learned { roads, areas })
}

/// A road that runs past a blob (a loading bay's turning loop beside it) rather than into it: two lines
/// that end at the blob from opposite sides (their directions 20-60 m back within 25 degrees of
/// opposite) and whose ends, cut back to `half_width_m` beyond the blob's rim, are joined by a chord
/// that passes more than `half_width_m` from its centre. They become one line, straight across; the
/// blob's cut had taken the road's stretch and both halves ran to the bay's centre, 34 m off the road
/// (found from outside on #38). Returns whether it joined two.
fn join_through(
    lines: &mut Vec<Vec<[f64; 2]>>,
    a: &LearnedArea,
    half_width_m: f64,
    cell: f64,
) -> bool {
    // Each line ending at the blob, as points every 2 m running into it.
    let mut into: Vec<(usize, Vec<[f64; 2]>)> = Vec::new();
    for (k, l) in lines.iter().enumerate() {
        for at_start in [true, false] {
            let end = if at_start { l[0] } else { l[l.len() - 1] };
            if inside(a, end, 3.0 * cell) {
                let mut pts = graph::resample(l, 2.0);
                if at_start {
                    pts.reverse();
                }
                into.push((k, pts));
            }
        }
    }
    let back = |pts: &[[f64; 2]], m: f64| pts[pts.len().saturating_sub(1 + (m / 2.0) as usize)];
    let heading = |pts: &[[f64; 2]]| {
        let (p, q) = (back(pts, 60.0), back(pts, 20.0));
        let len = (q[0] - p[0]).hypot(q[1] - p[1]);
        (len > 0.0).then(|| [(q[0] - p[0]) / len, (q[1] - p[1]) / len])
    };
    let reach = a.radius_m + half_width_m;
    let outside = |pts: &[[f64; 2]]| -> Vec<[f64; 2]> {
        let keep = pts
            .iter()
            .rposition(|p| (p[0] - a.centre[0]).hypot(p[1] - a.centre[1]) > reach)
            .map_or(0, |k| k + 1);
        pts[..keep].to_vec()
    };
    for x in 0..into.len() {
        for y in x + 1..into.len() {
            let ((i, pi), (j, pj)) = (&into[x], &into[y]);
            if i == j {
                continue;
            }
            let (Some(hi), Some(hj)) = (heading(pi), heading(pj)) else {
                continue;
            };
            if hi[0] * hj[0] + hi[1] * hj[1] > -(25f64.to_radians().cos()) {
                continue;
            }
            let (ci, cj) = (outside(pi), outside(pj));
            let (Some(&ei), Some(&ej)) = (ci.last(), cj.last()) else {
                continue;
            };
            if graph::distance_to_piece([a.centre[0], a.centre[1]], ei, ej) <= half_width_m {
                continue;
            }
            let mut joined = ci;
            joined.extend(cj.into_iter().rev());
            let joined = graph::simplify(&joined, 0.5);
            let (i, j) = (*i, *j);
            lines[i] = joined;
            lines.remove(j);
            return true;
        }
    }
    false
}

/// The smoothed density the road mask is cut at, for roads driven `min_traversals` times: this share of
/// what that many passes give at their centre line without noise (a pass deposits one traversal per
/// cell along it, spread by the Gaussian of `blur_m`). GNSS noise spreads the passes further: with 3 m
/// of it a pass peaks at 0.8 of the noise-free value (blur_m 4 m), and 5 m 0.62, so 3 passes clear
/// the cut with 3 m of noise and nearly with 5 m. What the mask takes in that is lighter than
/// min_traversals, the pass count along each edge ([`passes_along`]) prunes.
const ROAD_DENSITY_SHARE: f64 = 0.6;

/// More than one pass deposits in a cell (a pass at most the square root of 2, corner to corner).
const SINGLE_PASS_MAX_WEIGHT: f32 = 1.5;

fn road_density(params: &LearnParams) -> f32 {
    let sigma_cells = params.blur_m / params.cell_m;
    let one_pass = if sigma_cells > 0.0 {
        (1.0 / ((2.0 * std::f64::consts::PI).sqrt() * sigma_cells)).min(1.0)
    } else {
        1.0
    };
    (ROAD_DENSITY_SHARE * params.min_traversals * one_pass) as f32
}

/// How many times the stretch `points` was driven: the median, over points every 10 m along it, of the
/// traversal weight within `radius_m` of the point over what one pass through the disc deposits (its
/// diameter in cells). Noise-free: a pass off the centre by the GNSS noise has nearly the same chord.
fn passes_along(weights: &Raster, points: &[[f64; 2]], radius_m: f64) -> f64 {
    let probe = graph::resample(points, 10.0);
    let r_cells = (radius_m / weights.cell_m).ceil() as i64;
    let mut passes: Vec<f64> = probe
        .iter()
        .map(|p| {
            let cx = (p[0] / weights.cell_m).floor() as i64 - weights.origin.0 as i64;
            let cy = (p[1] / weights.cell_m).floor() as i64 - weights.origin.1 as i64;
            let mut sum = 0.0f64;
            for iy in (cy - r_cells).max(0)..=(cy + r_cells).min(weights.ny as i64 - 1) {
                for ix in (cx - r_cells).max(0)..=(cx + r_cells).min(weights.nx as i64 - 1) {
                    let c = weights.centre(ix as usize, iy as usize);
                    if (c[0] - p[0]).hypot(c[1] - p[1]) <= radius_m {
                        sum += weights.data[iy as usize * weights.nx + ix as usize] as f64;
                    }
                }
            }
            sum * weights.cell_m / (2.0 * radius_m)
        })
        .collect();
    passes.sort_by(f64::total_cmp);
    passes.get(passes.len() / 2).copied().unwrap_or(0.0)
}

/// An area is a blob of turning and queueing traffic when the road mask inside it is wider than the
/// roads that reach it: its widest place (the largest disc inside the mask) more than this many times
/// the median half width of the skeleton around it (between one and two radii from its centre), and a
/// cell more. A road through the area, or a junction of roads in it (a cross is 1.41 times as wide at
/// its centre), is not a blob.
const BLOB_WIDTH: f32 = 1.5;

/// Whether an area's skeleton is a blob to cut out (see [`BLOB_WIDTH`]); `half_widths` from
/// [`raster::half_widths`] of the mask before thinning, `skeleton` the thinned mask. An area no skeleton
/// reaches (nothing around it) is cut, as every area was before.
fn is_blob(skeleton: &Mask, half_widths: &[f32], grid: &Raster, a: &LearnedArea) -> bool {
    let (mut widest, mut around) = (0f32, Vec::new());
    let r_cells = (2.0 * a.radius_m / grid.cell_m).ceil() as i64 + 1;
    let cx = (a.centre[0] / grid.cell_m).floor() as i64 - grid.origin.0 as i64;
    let cy = (a.centre[1] / grid.cell_m).floor() as i64 - grid.origin.1 as i64;
    for iy in (cy - r_cells).max(0)..=(cy + r_cells).min(skeleton.ny as i64 - 1) {
        for ix in (cx - r_cells).max(0)..=(cx + r_cells).min(skeleton.nx as i64 - 1) {
            let (ix, iy) = (ix as usize, iy as usize);
            let p = grid.centre(ix, iy);
            let d = (p[0] - a.centre[0]).hypot(p[1] - a.centre[1]);
            let i = iy * skeleton.nx + ix;
            if d <= a.radius_m {
                widest = widest.max(half_widths[i]);
            } else if d <= 2.0 * a.radius_m && skeleton.on[i] {
                around.push(half_widths[i]);
            }
        }
    }
    if around.is_empty() {
        return true;
    }
    around.sort_by(f32::total_cmp);
    widest > BLOB_WIDTH * around[around.len() / 2] + 1.0
}

fn inside(a: &LearnedArea, p: [f64; 2], slack_m: f64) -> bool {
    (p[0] - a.centre[0]).hypot(p[1] - a.centre[1]) <= a.radius_m + slack_m
}

/// Mean of the heights recorded within two cells of `p` (NaN when none was).
fn height_near(heights: &Raster, p: [f64; 2]) -> f64 {
    let fx = (p[0] / heights.cell_m).floor() as i64 - heights.origin.0 as i64;
    let fy = (p[1] / heights.cell_m).floor() as i64 - heights.origin.1 as i64;
    let (mut sum, mut n) = (0.0, 0u32);
    for dy in -2..=2 {
        for dx in -2..=2 {
            let (x, y) = (fx + dx, fy + dy);
            if x < 0 || y < 0 || x as usize >= heights.nx || y as usize >= heights.ny {
                continue;
            }
            let v = heights.data[y as usize * heights.nx + x as usize];
            if v.is_finite() {
                sum += v as f64;
                n += 1;
            }
        }
    }
    if n == 0 {
        f64::NAN
    } else {
        sum / n as f64
    }
}

/// Loading and dump areas: the payload flips of each kind clustered by distance (each flip joins the
/// nearest centre within `area_join_m`, centres are the means; three rounds settle them).
fn areas(traces: &Traces, params: &LearnParams) -> Vec<LearnedArea> {
    let mut out = Vec::new();
    for kind in [AreaKind::Loading, AreaKind::Dump] {
        let flips: Vec<[f64; 3]> = traces
            .flips
            .iter()
            .filter(|f| f.loading == (kind == AreaKind::Loading))
            .map(|f| [f.x_m, f.y_m, f.z_m])
            .collect();
        let mut centres: Vec<[f64; 3]> = Vec::new();
        let mut member = vec![usize::MAX; flips.len()];
        for _round in 0..3 {
            for (i, f) in flips.iter().enumerate() {
                let near = centres
                    .iter()
                    .enumerate()
                    .map(|(k, c)| (k, (f[0] - c[0]).hypot(f[1] - c[1])))
                    .filter(|(_, d)| *d <= params.area_join_m)
                    .min_by(|a, b| a.1.total_cmp(&b.1));
                member[i] = match near {
                    Some((k, _)) => k,
                    None => {
                        centres.push(*f);
                        centres.len() - 1
                    }
                };
            }
            let mut sums = vec![([0.0f64; 3], 0usize); centres.len()];
            for (i, f) in flips.iter().enumerate() {
                let s = &mut sums[member[i]];
                for k in 0..3 {
                    s.0[k] += f[k];
                }
                s.1 += 1;
            }
            centres = sums
                .iter()
                .filter(|s| s.1 > 0)
                .map(|s| s.0.map(|v| v / s.1 as f64))
                .collect();
        }
        // Final membership against the settled centres.
        let mut members: Vec<Vec<f64>> = vec![Vec::new(); centres.len()];
        for f in &flips {
            if let Some((k, d)) = centres
                .iter()
                .enumerate()
                .map(|(k, c)| (k, (f[0] - c[0]).hypot(f[1] - c[1])))
                .min_by(|a, b| a.1.total_cmp(&b.1))
            {
                if d <= params.area_join_m {
                    members[k].push(d);
                }
            }
        }
        for (c, mut d) in centres.into_iter().zip(members) {
            if d.is_empty() || d.len() < params.min_area_events {
                continue;
            }
            d.sort_by(f64::total_cmp);
            let p90 = d[(d.len() * 9 / 10).min(d.len() - 1)];
            out.push(LearnedArea {
                kind,
                centre: c,
                // The flips mark where trucks stop; the area is at least a turning circle wide.
                radius_m: (p90 + params.half_width_m).max(2.0 * params.half_width_m),
                events: d.len() as u64,
            });
        }
    }
    out.sort_by(|a, b| {
        (a.kind as u8, a.centre[0], a.centre[1])
            .partial_cmp(&(b.kind as u8, b.centre[0], b.centre[1]))
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use haulmon_core::sample::{PositionKind, StrutSample};
    use haulmon_core::site::{RoadKind, Site};

    /// A deterministic uniform in [0, 1) (xorshift), and a normal from twelve of them.
    struct Noise(u64);
    impl Noise {
        fn uniform(&mut self) -> f64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
        fn normal(&mut self) -> f64 {
            (0..12).map(|_| self.uniform()).sum::<f64>() - 6.0
        }
    }

    /// A T: a trunk road from the loading area at (0, 0) to the junction at (500, 0), and two roads on
    /// to dumps at (1000, 0) and (500, 600) rising 30 m (a ramp). Trucks drive there and back at
    /// 30 km/h, 1 Hz, with 3 m of GNSS noise, stopping at each end to load or dump.
    fn t_traces(cycles: usize, with_b: bool) -> Traces {
        t_traces_as(cycles, with_b, |s| s)
    }

    /// [`t_traces`] with each sample's position rewritten by `position` (noise added first).
    fn t_traces_as(
        cycles: usize,
        with_b: bool,
        position: impl Fn(StrutSample) -> StrutSample,
    ) -> Traces {
        let a = [[0.0, 0.0, 100.0], [500.0, 0.0, 100.0], [1000.0, 0.0, 100.0]];
        let b = [
            [0.0, 0.0, 100.0],
            [500.0, 0.0, 100.0],
            [500.0, 600.0, 130.0],
        ];
        let paths: &[&[[f64; 3]]] = if with_b { &[&a, &b] } else { &[&a] };
        traces_along(paths, cycles, position)
    }

    /// Trucks driving `paths` there and back in turn (cycle k drives path k modulo their number, truck k
    /// modulo 3) at 30 km/h, 1 Hz, with 3 m of GNSS noise, stopping at each end to load or dump.
    fn traces_along(
        paths: &[&[[f64; 3]]],
        cycles: usize,
        position: impl Fn(StrutSample) -> StrutSample,
    ) -> Traces {
        traces_every(paths, cycles, 1.0, position)
    }

    /// [`traces_along`] with a fix every `every_s` seconds (one stopped at each end at least).
    fn traces_every(
        paths: &[&[[f64; 3]]],
        cycles: usize,
        every_s: f64,
        position: impl Fn(StrutSample) -> StrutSample,
    ) -> Traces {
        let mut t = Traces::new(TraceParams::from(&LearnParams::default()));
        let mut noise = Noise(0x9e37_79b9_7f4a_7c15);
        let mut time_ms = 0i64;
        for cycle in 0..cycles {
            let path = paths[cycle % paths.len()];
            for (leg, loaded) in [(0, true), (1, false)] {
                let mut pts: Vec<[f64; 3]> = path.to_vec();
                if leg == 1 {
                    pts.reverse();
                }
                let mut drive = |x: f64, y: f64, z: f64, kmh: f32, t: &mut Traces| {
                    t.add(&position(StrutSample {
                        time_ms,
                        pos_a: x + 3.0 * noise.normal(),
                        pos_b: y + 3.0 * noise.normal(),
                        pos_c: z,
                        speed_mps: kmh / 3.6,
                        truck: (cycle % 3) as u32,
                        load_state: loaded as u8,
                        position_kind: PositionKind::Grid as u8,
                        ..Default::default()
                    }));
                    time_ms += (every_s * 1000.0) as i64;
                };
                // Stopped at the start, where the payload flips.
                for _ in 0..(5.0 / every_s).ceil() as usize {
                    drive(pts[0][0], pts[0][1], pts[0][2], 0.0, &mut t);
                }
                for w in pts.windows(2) {
                    let len = (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
                    let n = (len / (8.33 * every_s)).ceil() as usize;
                    for k in 0..n {
                        let f = k as f64 / n as f64;
                        let p = [0, 1, 2].map(|i| w[0][i] + f * (w[1][i] - w[0][i]));
                        drive(p[0], p[1], p[2], 30.0, &mut t);
                    }
                }
            }
        }
        t
    }

    /// The site's one junction node (asserted to be the only one).
    fn only_junction(site: &Site) -> &haulmon_core::site::NodeSpec {
        let junctions: Vec<_> = site
            .nodes
            .iter()
            .filter(|n| n.kind == haulmon_core::site::NodeKind::Junction)
            .collect();
        assert_eq!(junctions.len(), 1, "{:?}", site.nodes);
        junctions[0]
    }

    /// How far a road's end nearer to `p` is from it, m.
    fn end_nearest_m(road: &haulmon_core::site::RoadSpec, p: [f64; 3]) -> f64 {
        [road.points[0], road.points[road.points.len() - 1]]
            .iter()
            .map(|e| (e[0] - p[0]).hypot(e[1] - p[1]))
            .fold(f64::INFINITY, f64::min)
    }

    fn deviation(road: &[[f64; 3]], truth: &[[f64; 2]; 2]) -> f64 {
        road.iter()
            .map(|p| graph::distance_to_piece([p[0], p[1]], truth[0], truth[1]))
            .fold(0.0, f64::max)
    }

    /// Each road of the T of [`t_traces`] has a learned road within 8 m of it all along.
    fn assert_the_t(learned: &Learned) {
        for truth in [
            [[0.0, 0.0], [500.0, 0.0]],
            [[500.0, 0.0], [1000.0, 0.0]],
            [[500.0, 0.0], [500.0, 600.0]],
        ] {
            let best = learned
                .roads
                .iter()
                .map(|r| deviation(&r.points, &truth))
                .fold(f64::INFINITY, f64::min);
            assert!(best < 8.0, "{truth:?}: nearest road deviates {best:.1} m");
        }
    }

    #[test]
    fn a_t_junction_is_learned_with_its_areas_and_a_ramp() {
        let params = LearnParams::default();
        let learned = learn(&t_traces(60, true), &params).unwrap();
        assert_eq!(learned.roads.len(), 3, "{:?}", learned.roads);
        assert_the_t(&learned);
        assert_eq!(
            learned
                .areas
                .iter()
                .filter(|a| a.kind == AreaKind::Loading)
                .count(),
            1
        );
        assert_eq!(
            learned
                .areas
                .iter()
                .filter(|a| a.kind == AreaKind::Dump)
                .count(),
            2
        );
        let base = Site::default_site();
        let merged = network::merge(None, &base, &learned, &params, ("day 1", "day 1"));
        assert_eq!(merged.site.roads.len(), 3);
        let ramps = merged
            .site
            .roads
            .iter()
            .filter(|r| r.kind == RoadKind::Ramp)
            .count();
        assert_eq!(ramps, 1);
        // Where the three roads' lines meet, not where the skeleton of their blob put it.
        let j = only_junction(&merged.site);
        let off = (j.point[0] - 500.0).hypot(j.point[1]);
        assert!(off < 2.0, "the junction is {off:.1} m off: {:?}", j.point);
        // The written file parses back to the same network.
        let text = network::site_toml(&merged.site, &["test".into()]);
        let back = Site::parse(&text, "learned").unwrap();
        assert_eq!(back.roads.len(), 3);
        assert_eq!(back.roads[0].id, "R0001");
    }

    /// Three roads from loading areas into one junction, one of them 22 degrees off the line of the road
    /// on from it and the others 35 degrees either side of that one (the network test mine's junction
    /// below its ramp): the traces of the nearly straight pair stay one blob past the junction, and the
    /// skeleton forked where they part, 37 m up the road on (docs/ROADS.md), so its first segment took the
    /// other road's traffic and the roads beside joined that one, not the junction.
    #[test]
    fn a_shallow_meeting_is_learned_where_the_roads_lines_meet() {
        let params = LearnParams::default();
        let (j, on) = ([1300.0, 350.0, 100.0], [1700.0, 600.0, 100.0]);
        let dump = [2100.0, 900.0, 100.0];
        let from_l1 = [[1000.0, 500.0, 100.0], [1150.0, 420.0, 100.0], j, on, dump];
        let from_l2 = [[1100.0, 150.0, 100.0], [1200.0, 250.0, 100.0], j, on, dump];
        let from_l3 = [[700.0, 250.0, 100.0], [1000.0, 300.0, 100.0], j, on, dump];
        let traces = traces_along(&[&from_l1, &from_l2, &from_l3], 60, |s| s);
        let learned = learn(&traces, &params).unwrap();
        let merged = network::merge(None, &Site::default_site(), &learned, &params, ("a", "b"));
        let junction = only_junction(&merged.site);
        let off = (junction.point[0] - j[0]).hypot(junction.point[1] - j[1]);
        assert!(off < 3.0, "the junction is {off:.1} m off: {junction:?}");
        // Four roads, each from the junction: the road on starts there, not on the road from L3.
        assert_eq!(merged.site.roads.len(), 4, "{:?}", merged.site.roads);
        for r in &merged.site.roads {
            let end = end_nearest_m(r, j);
            assert!(end < 3.0, "{} ends {end:.1} m from the junction", r.id);
        }
    }

    /// A road that leaves a junction less than 90 degrees from another joins at the junction, not at the
    /// other road's nearest point a few metres down it (6 m at the network test mine's upper junction).
    #[test]
    fn a_road_learned_after_the_others_at_a_junction_joins_at_the_junction() {
        let params = LearnParams::default();
        let j = [300.0, 0.0, 100.0];
        let road = |points: Vec<[f64; 3]>| LearnedRoad { points };
        let learned = Learned {
            roads: vec![
                road(vec![[0.0, 0.0, 100.0], j]),
                road(vec![j, [500.0, 150.0, 100.0]]),
                road(vec![j, [500.0, -115.0, 100.0]]),
            ],
            areas: Vec::new(),
        };
        let merged = network::merge(None, &Site::default_site(), &learned, &params, ("a", "b"));
        assert_eq!(merged.site.roads.len(), 3);
        for r in &merged.site.roads {
            let near = end_nearest_m(r, j);
            assert!(near < 1e-9, "{} ends {near:.2} m from the junction", r.id);
        }
    }

    /// Logs with x and y but no height, and logs with latitude and longitude (no height either): before,
    /// the learned file held `NaN` heights, which TOML does not read back, so `site learn` wrote a file
    /// no one could load; and geodetic positions were not learned at all.
    #[test]
    fn positions_without_height_and_geodetic_ones_learn_the_same_network() {
        let params = LearnParams::default();
        let grid = learn(
            &t_traces_as(60, true, |s| StrutSample {
                pos_c: f64::NAN,
                ..s
            }),
            &params,
        )
        .unwrap();
        let merged = network::merge(None, &Site::default_site(), &grid, &params, ("a", "b"));
        let back = Site::parse(&network::site_toml(&merged.site, &[]), "written").unwrap();
        assert_eq!(back.roads.len(), 3);
        assert!(back.roads.iter().all(|r| r.kind != RoadKind::Ramp));
        // Roads take height 0 where no trace had one; the areas' centres keep theirs unknown.
        assert!(back.areas.iter().all(|a| a.centre[2].is_nan()));
        let geo = network::geojson(&back);
        for f in geo["features"].as_array().unwrap() {
            if f["properties"]["area"].is_string() {
                let c = &f["geometry"]["coordinates"];
                assert_eq!(c.as_array().unwrap().len(), 2, "no height: {c}");
            }
        }

        // The same traces in latitude and longitude, the T at a Pilbara pit: the first sample sets the
        // plane's origin (0.001 degrees, so here the T's own origin), and the roads are those above.
        let pit = haulmon_core::geodesy::GeodeticOrigin {
            lat_deg: -23.36,
            lon_deg: 119.73,
        };
        let traces = t_traces_as(60, true, |s| {
            let (lat, lon) = pit.to_geodetic(s.pos_a, s.pos_b);
            StrutSample {
                pos_a: lat,
                pos_b: lon,
                pos_c: f64::NAN,
                position_kind: PositionKind::Geodetic as u8,
                ..s
            }
        });
        assert_eq!(traces.origin(), Some(pit));
        let geodetic = learn(&traces, &params).unwrap();
        assert_eq!(geodetic.roads.len(), grid.roads.len());
        for (g, r) in geodetic.roads.iter().zip(&grid.roads) {
            assert_eq!(g.points.len(), r.points.len());
            for (p, q) in g.points.iter().zip(&r.points) {
                assert!(
                    (p[0] - q[0]).hypot(p[1] - q[1]) < 0.01,
                    "{p:?} against {q:?}"
                );
            }
        }
        // Written with its origin, and read back with it; the GeoJSON in longitude and latitude.
        let mut site =
            network::merge(None, &Site::default_site(), &geodetic, &params, ("a", "b")).site;
        site.geodetic_origin = traces.origin();
        let text = network::site_toml(&site, &[]);
        let back = Site::parse(&text, "written").unwrap();
        assert_eq!(back.geodetic_origin, Some(pit), "{text}");
        let geo = network::geojson(&back);
        let first = &geo["features"][0]["geometry"]["coordinates"][0];
        let (lon, lat) = (first[0].as_f64().unwrap(), first[1].as_f64().unwrap());
        let [e, n] = pit.to_local(lat, lon);
        let p = back.roads[0].points[0];
        assert!((e - p[0]).hypot(n - p[1]) < 0.01, "{first} is not {p:?}");

        // Learned again into a network with another origin (edited by hand, 1.1 km north and 1 km
        // east): the roads are drawn in its plane, and keep their ids.
        let mut edited = back.clone();
        let other = haulmon_core::geodesy::GeodeticOrigin {
            lat_deg: -23.35,
            lon_deg: 119.74,
        };
        edited.geodetic_origin = Some(other);
        for r in &mut edited.roads {
            for p in &mut r.points {
                [p[0], p[1]] = other.from_plane_of(&pit, p[0], p[1]);
            }
        }
        let again = network::merge_learned(
            Some(&edited),
            &Site::default_site(),
            &geodetic,
            traces.origin(),
            &params,
            ("c", "d"),
        );
        assert!(again.changes.is_empty(), "{:?}", again.changes);
        assert_eq!(again.site.geodetic_origin, Some(other));
        assert_eq!(again.site.roads, edited.roads);
    }

    #[test]
    fn a_previous_files_routes_and_knobs_are_written_back() {
        let params = LearnParams::default();
        let mut previous = Site::default_site();
        previous.roughness.doubling_passes = 60.0;
        previous.hours_per_day = 10.0;
        let learned = learn(&t_traces(30, false), &params).unwrap();
        let merged = network::merge(Some(&previous), &previous, &learned, &params, ("a", "b"));
        let back = Site::parse(&network::site_toml(&merged.site, &[]), "written").unwrap();
        assert_eq!(back.routes.len(), previous.routes.len());
        assert_eq!(back.routes[0].name, previous.routes[0].name);
        assert_eq!(
            (back.roughness, back.hours_per_day),
            (previous.roughness, 10.0)
        );
        assert_eq!(back.roads.len(), 1);
    }

    #[test]
    fn a_stray_fix_far_away_does_not_blow_the_raster_up() {
        let mut traces = t_traces(20, false);
        for k in 0..3 {
            traces.add(&StrutSample {
                time_ms: 1_000_000_000 + k * 1000,
                pos_a: 9.0e6 + 10.0 * k as f64,
                pos_b: -4.0e6,
                speed_mps: 10.0,
                truck: 7,
                position_kind: PositionKind::Grid as u8,
                ..Default::default()
            });
        }
        let learned = learn(&traces, &LearnParams::default()).unwrap();
        assert_eq!(learned.roads.len(), 1);
    }

    #[test]
    fn learning_again_keeps_ids_retires_a_closed_road_and_numbers_a_new_one_after() {
        let params = LearnParams::default();
        let base = Site::default_site();
        let first = learn(&t_traces(60, false), &params).unwrap();
        let first = network::merge(None, &base, &first, &params, ("day 1", "day 1")).site;
        assert_eq!(first.roads.len(), 1, "{:?}", first.roads);
        // The same traffic again: nothing changes.
        let again = learn(&t_traces(60, false), &params).unwrap();
        let again = network::merge(Some(&first), &base, &again, &params, ("day 2", "day 2"));
        assert!(again.changes.is_empty(), "{:?}", again.changes);
        assert_eq!(again.site.roads, first.roads);
        // The branch opens: the old road keeps its id and segments, the branch gets R0002.
        let both = learn(&t_traces(60, true), &params).unwrap();
        let both = network::merge(Some(&first), &base, &both, &params, ("day 3", "day 3"));
        assert_eq!(both.site.roads[0].id, "R0001");
        assert_eq!(both.site.roads[0].segments, first.roads[0].segments);
        assert!(!both.site.roads[0].retired);
        let new: Vec<&str> = both.site.roads[1..].iter().map(|r| r.id.as_str()).collect();
        assert_eq!(new, ["R0002"], "{:?}", both.changes);
        // The branch closes again: R0002 retires, keeping its place and segments.
        let mut without_b = learn(&t_traces(60, true), &params).unwrap();
        without_b
            .roads
            .retain(|r| r.points.iter().all(|p| p[1] < 100.0));
        assert_eq!(without_b.roads.len(), 2);
        let closed = network::merge(
            Some(&both.site),
            &base,
            &without_b,
            &params,
            ("day 4", "day 4"),
        );
        let retired: Vec<&str> = closed
            .site
            .roads
            .iter()
            .filter(|r| r.retired)
            .map(|r| r.id.as_str())
            .collect();
        assert_eq!(retired, ["R0002"], "{:?}", closed.changes);
        assert_eq!(closed.site.roads.len(), both.site.roads.len());
    }

    /// One straight 1 km road between two areas, driven `cycles` times there and back.
    fn straight(cycles: usize, every_s: f64) -> Traces {
        let road = [[0.0, 0.0, 100.0], [1000.0, 0.0, 100.0]];
        traces_every(&[&road], cycles, every_s, |s| s)
    }

    /// The last 43 s of a log (107 samples) retired every road that the six hours before had learned
    /// (found from outside on #38): a window that thin is not judged.
    #[test]
    fn a_window_too_thin_to_judge_is_refused_and_one_of_a_shift_is_not() {
        let params = LearnParams::default();
        let mut tail = Traces::new(TraceParams::from(&params));
        for k in 0..107 {
            tail.add(&StrutSample {
                time_ms: k * 405,
                pos_a: k as f64 * 3.3,
                speed_mps: 8.0,
                position_kind: PositionKind::Grid as u8,
                ..Default::default()
            });
        }
        let why = judge(&tail, &params).unwrap_err();
        assert!(
            matches!(why, TraceError::TooThin { moving: 107, .. }),
            "{why:?}"
        );
        let text = why.to_string();
        assert!(
            text.contains("43 s") && text.contains("fewer than roads.min_window_samples (1000)"),
            "{text}"
        );
        // Enough samples over 25 minutes of driving, and a parked truck's row two hours later: the
        // moving traces are what is judged (the parked row made the window look long, found from
        // outside on #38).
        let mut short = Traces::new(TraceParams::from(&params));
        for k in 0..1500 {
            short.add(&StrutSample {
                time_ms: k * 1000,
                pos_a: (k % 100) as f64 * 8.0,
                speed_mps: 8.0,
                position_kind: PositionKind::Grid as u8,
                ..Default::default()
            });
        }
        short.add(&StrutSample {
            time_ms: 2 * 3_600_000,
            truck: 1,
            position_kind: PositionKind::Grid as u8,
            ..Default::default()
        });
        let why = judge(&short, &params).unwrap_err().to_string();
        assert!(
            why.contains("25 min") && why.contains("less than roads.min_window_hours (2 h)"),
            "{why}"
        );
        // Six hours of trucks on the road (a pass there and back is about 250 s and two stops).
        let shift = straight(90, 1.0);
        let hours = shift.span_ms.map_or(0, |(a, b)| b - a) as f64 / 3.6e6;
        assert!(hours >= 6.0, "{hours} h");
        judge(&shift, &params).unwrap();
    }

    /// Two separate roads (a mine of two pits, say), then a day of traffic on one of them only: the other
    /// is kept, for no traffic reached its ends; before, it was retired for not being in the window. A
    /// road whose junction the traffic passed is retired (`learning_again_keeps_ids_...` above).
    #[test]
    fn a_road_whose_ends_no_traffic_reached_is_kept_and_one_left_at_its_junction_retires() {
        let params = LearnParams::default();
        let base = Site::default_site();
        let north = [[0.0, 2000.0, 100.0], [1000.0, 2000.0, 100.0]];
        let south = [[0.0, 0.0, 100.0], [1000.0, 0.0, 100.0]];
        let both = learn(&traces_along(&[&north, &south], 120, |s| s), &params).unwrap();
        let first = network::merge(None, &base, &both, &params, ("day 1", "day 1")).site;
        assert_eq!(first.roads.len(), 2, "{:?}", first.roads);
        // A day of traffic: enough to judge by.
        let day = traces_along(&[&south], 340, |s| s);
        judge(&day, &params).unwrap();
        let south_only = learn(&day, &params).unwrap();
        let merged = network::merge(
            Some(&first),
            &base,
            &south_only,
            &params,
            ("day 2", "day 2"),
        );
        assert!(merged.changes.is_empty(), "{:?}", merged.changes);
        assert!(merged.site.roads.iter().all(|r| !r.retired));
        let north_id = first
            .roads
            .iter()
            .find(|r| r.points[0][1] > 1000.0)
            .map(|r| r.id.clone())
            .unwrap();
        assert_eq!(merged.unseen, [north_id]);
        // Its areas stay with it (they went, found from outside on #38).
        assert_eq!(
            merged.site.areas.len(),
            first.areas.len(),
            "{:?}",
            merged.site.areas
        );
        assert_eq!(first.areas.len(), 4);
    }

    /// Fixes every 30 s (250 m apart at 30 km/h) learned no road with the default max_step_m of 60 m
    /// (found from outside on #38): the joining adapts to each truck's sampling interval.
    #[test]
    fn fixes_every_30_s_learn_the_t_with_the_defaults() {
        let params = LearnParams::default();
        let a = [[0.0, 0.0, 100.0], [500.0, 0.0, 100.0], [1000.0, 0.0, 100.0]];
        let b = [
            [0.0, 0.0, 100.0],
            [500.0, 0.0, 100.0],
            [500.0, 600.0, 130.0],
        ];
        let traces = traces_every(&[&a, &b], 60, 30.0, |s| s);
        let interval = traces.sampling_interval_s().unwrap();
        assert!((22.0..=32.0).contains(&interval), "{interval} s");
        let learned = learn(&traces, &params).unwrap();
        assert_eq!(learned.roads.len(), 3, "{:?}", learned.roads);
        assert_the_t(&learned);
        // Sparser than the learner adapts to: one line naming the settings, not an empty network.
        let sparse = traces_every(&[&a, &b], 60, 90.0, |s| s);
        let why = learn(&sparse, &params).unwrap_err();
        assert!(matches!(why, TraceError::TooSparse { .. }), "{why:?}");
        assert!(why.to_string().contains("roads.max_gap_s"), "{why}");
    }

    /// One straight 1 km road, six trucks end to end for six hours at 1 Hz and 30 km/h with 3 m of noise,
    /// each pass stopping two minutes at one of `stops` (x, m) in turn and flipping its payload there.
    fn stops_on_a_through_road(stops: [f64; 3]) -> Traces {
        let mut t = Traces::new(TraceParams::from(&LearnParams::default()));
        let mut noise = Noise(0x2545_f491_4f6c_dd1d);
        for truck in 0..6u32 {
            let (mut time_ms, mut pass, mut loaded) =
                (truck as i64 * 40_000, truck as usize, false);
            while time_ms < 6 * 3_600_000 {
                let forward = pass % 2 == 0;
                let stop = stops[pass % 3];
                let mut stopped = false;
                for k in 0..=120 {
                    let along = k as f64 * 1000.0 / 120.0;
                    let x = if forward { along } else { 1000.0 - along };
                    let at_stop = !stopped && (x - stop).abs() < 1000.0 / 240.0;
                    let dwell = if at_stop { 120 } else { 1 };
                    for d in 0..dwell {
                        if at_stop && d == 60 {
                            loaded = !loaded;
                        }
                        t.add(&StrutSample {
                            time_ms,
                            pos_a: x + 3.0 * noise.normal(),
                            pos_b: 3.0 * noise.normal(),
                            pos_c: 100.0,
                            speed_mps: if at_stop { 0.0 } else { 30.0 / 3.6 },
                            truck,
                            load_state: loaded as u8,
                            position_kind: PositionKind::Grid as u8,
                            ..Default::default()
                        });
                        time_ms += 1000;
                    }
                    stopped |= at_stop;
                }
                pass += 1;
            }
        }
        t
    }

    /// Loading and dump areas close together on a through road cut the road between them out: stops at
    /// 400, 500 and 600 m left 6-400 m and 600-994 m learned and 200 m missing, and at 440, 500 and
    /// 560 m 119 m (found from outside on #38). The road runs through its areas.
    #[test]
    fn stops_close_together_on_a_through_road_keep_the_road_through_them() {
        let params = LearnParams::default();
        for stops in [
            [400.0, 500.0, 600.0],
            [440.0, 500.0, 560.0],
            [350.0, 500.0, 650.0],
        ] {
            let learned = learn(&stops_on_a_through_road(stops), &params).unwrap();
            assert!(learned.areas.len() >= 3, "{stops:?}: {:?}", learned.areas);
            let mut covered = 0;
            for k in 1..100 {
                let x = k as f64 * 10.0;
                let on = learned.roads.iter().any(|r| {
                    r.points.windows(2).any(|w| {
                        graph::distance_to_piece([x, 0.0], [w[0][0], w[0][1]], [w[1][0], w[1][1]])
                            < 8.0
                    })
                });
                covered += on as usize;
            }
            assert!(
                covered >= 97,
                "{stops:?}: {covered} of 99 points of the road learned"
            );
        }
    }

    /// The T of [`t_traces`] with a turning loop of 20 m radius at each end (trucks drive round it
    /// between the stop and the road): blobs of turning traffic, cut out of the skeleton.
    #[test]
    fn turning_loops_at_the_areas_are_cut_out_and_leave_the_t() {
        let params = LearnParams::default();
        let with_loops = |path: &[[f64; 3]]| -> Vec<[f64; 3]> {
            let looped = |end: [f64; 3], next: [f64; 3]| -> Vec<[f64; 3]> {
                let (dx, dy) = (next[0] - end[0], next[1] - end[1]);
                let len = dx.hypot(dy);
                let (ux, uy) = (-dx / len, -dy / len);
                let centre = [end[0] + 20.0 * ux, end[1] + 20.0 * uy];
                (0..=24)
                    .map(|k| {
                        let a = (uy.atan2(ux) + std::f64::consts::PI)
                            + k as f64 * std::f64::consts::TAU / 24.0;
                        [
                            centre[0] + 20.0 * a.cos(),
                            centre[1] + 20.0 * a.sin(),
                            end[2],
                        ]
                    })
                    .collect()
            };
            let n = path.len();
            let mut out = looped(path[0], path[1]);
            out.extend_from_slice(&path[1..n - 1]);
            out.extend(looped(path[n - 1], path[n - 2]).into_iter().rev());
            out
        };
        let a = with_loops(&[[0.0, 0.0, 100.0], [500.0, 0.0, 100.0], [1000.0, 0.0, 100.0]]);
        let b = with_loops(&[
            [0.0, 0.0, 100.0],
            [500.0, 0.0, 100.0],
            [500.0, 600.0, 130.0],
        ]);
        let learned = learn(&traces_along(&[&a, &b], 60, |s| s), &params).unwrap();
        assert_eq!(learned.roads.len(), 3, "{:?}", learned.roads);
        assert_eq!(learned.areas.len(), 3, "{:?}", learned.areas);
        assert_the_t(&learned);
    }

    /// A loading area at a 4-way junction (trucks stop and flip their payload just by the crossing):
    /// the area pulled the junction towards its centre and kinked the crossing roads on real traces
    /// (found from outside on #38). The junction stays where the roads meet, and the roads run straight.
    #[test]
    fn an_area_at_a_crossing_leaves_the_junction_where_the_roads_meet() {
        let params = LearnParams::default();
        let j = [0.0, 0.0, 100.0];
        let arms = [
            [600.0, 0.0, 100.0],
            [0.0, 600.0, 100.0],
            [-600.0, 0.0, 100.0],
            [0.0, -600.0, 100.0],
        ];
        // The trucks stop 15 m east of the crossing, on the east arm.
        let stop = [15.0, 0.0, 100.0];
        let paths: Vec<Vec<[f64; 3]>> = arms
            .iter()
            .map(|&e| {
                if e[0] > 0.0 {
                    vec![stop, e]
                } else {
                    vec![stop, j, e]
                }
            })
            .collect();
        let refs: Vec<&[[f64; 3]]> = paths.iter().map(|p| &p[..]).collect();
        let learned = learn(&traces_along(&refs, 120, |s| s), &params).unwrap();
        assert!(
            learned
                .areas
                .iter()
                .any(|a| (a.centre[0] - stop[0]).hypot(a.centre[1]) < 5.0),
            "{:?}",
            learned.areas
        );
        let merged = network::merge(None, &Site::default_site(), &learned, &params, ("a", "b"));
        let junction = only_junction(&merged.site);
        let off = junction.point[0].hypot(junction.point[1]);
        assert!(off < 3.0, "the junction is {off:.1} m off: {junction:?}");
        for e in arms {
            let truth = [[0.0, 0.0], [e[0], e[1]]];
            let best = merged
                .site
                .roads
                .iter()
                .map(|r| deviation(&r.points, &truth))
                .fold(f64::INFINITY, f64::min);
            assert!(best < 5.0, "{truth:?}: nearest road deviates {best:.1} m");
        }
    }

    /// One pass along `path` by `truck` from `time_ms`, at 30 km/h and 1 Hz with 3 m of noise; returns the
    /// time after it.
    fn one_pass(
        t: &mut Traces,
        noise: &mut Noise,
        path: &[[f64; 3]],
        truck: u32,
        mut time_ms: i64,
    ) -> i64 {
        for w in path.windows(2) {
            let len = (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
            let n = (len / 8.33).ceil() as usize;
            for k in 0..=n {
                let f = k as f64 / n as f64;
                t.add(&StrutSample {
                    time_ms,
                    pos_a: w[0][0] + f * (w[1][0] - w[0][0]) + 3.0 * noise.normal(),
                    pos_b: w[0][1] + f * (w[1][1] - w[0][1]) + 3.0 * noise.normal(),
                    pos_c: 100.0,
                    speed_mps: 30.0 / 3.6,
                    truck,
                    position_kind: PositionKind::Grid as u8,
                    ..Default::default()
                });
                time_ms += 1000;
            }
        }
        time_ms
    }

    /// A haul road that carries a few trucks is a road: a branch driven 5 times was not learned, one
    /// driven 8 times was (found from outside on #38). Driven 3 times in the whole window it is; a
    /// detour driven once or twice is not.
    #[test]
    fn a_road_driven_three_times_is_learned_and_a_detour_driven_twice_is_not() {
        let params = LearnParams::default();
        let trunk = [[0.0, 0.0, 100.0], [1000.0, 0.0, 100.0]];
        let branch = [[500.0, 0.0, 100.0], [500.0, 600.0, 100.0]];
        let detour = [
            [200.0, 0.0, 100.0],
            [250.0, 120.0, 100.0],
            [350.0, 120.0, 100.0],
            [400.0, 0.0, 100.0],
        ];
        let mut t = traces_along(&[&trunk], 60, |s| s);
        let mut noise = Noise(0x5851_f42d_4c95_7f2d);
        let mut time_ms = 1_000_000_000;
        for k in 0..3 {
            time_ms = one_pass(&mut t, &mut noise, &branch, 10 + k, time_ms) + 60_000;
        }
        for k in 0..2 {
            time_ms = one_pass(&mut t, &mut noise, &detour, 20 + k, time_ms) + 60_000;
        }
        let learned = learn(&t, &params).unwrap();
        let near = |truth: [[f64; 2]; 2]| {
            learned
                .roads
                .iter()
                .map(|r| deviation(&r.points, &truth))
                .fold(f64::INFINITY, f64::min)
        };
        let b = near([[500.0, 0.0], [500.0, 600.0]]);
        assert!(
            b < 8.0,
            "the branch driven 3 times: nearest road {b:.1} m off"
        );
        let off_trunk = learned
            .roads
            .iter()
            .filter(|r| r.points.iter().any(|p| p[1] > 60.0 && p[0] < 450.0))
            .count();
        assert_eq!(off_trunk, 0, "the detour was learned: {:?}", learned.roads);
    }

    /// A fork at 15 degrees: the branches' traces stay one blob for about 110 m past the split, and the
    /// skeleton forked there, 104 m off (found from outside on #38: real forks 70-110 m off). The fork
    /// is placed within 20 m of where the roads split, the branches either side of the trunk's line or
    /// one of them straight on; at 10 degrees too, without a second junction where the branches part
    /// (83 m past the split, found from outside on the first form of this).
    #[test]
    fn a_fork_at_10_to_15_degrees_is_placed_where_the_roads_split() {
        let params = LearnParams::default();
        let split = [500.0, 0.0, 100.0];
        let towards = |deg: f64| {
            let a = deg.to_radians();
            [500.0 + 600.0 * a.cos(), 600.0 * a.sin(), 100.0]
        };
        for (left, right) in [(7.5, -7.5), (15.0, 0.0), (5.0, -5.0), (10.0, 0.0)] {
            let one = [[0.0, 0.0, 100.0], split, towards(left)];
            let other = [[0.0, 0.0, 100.0], split, towards(right)];
            let learned = learn(&traces_along(&[&one, &other], 120, |s| s), &params).unwrap();
            let merged = network::merge(None, &Site::default_site(), &learned, &params, ("a", "b"));
            assert_eq!(merged.site.roads.len(), 3, "{:?}", merged.site.roads);
            let junction = only_junction(&merged.site);
            let off = (junction.point[0] - split[0]).hypot(junction.point[1] - split[1]);
            eprintln!("branches at {left} and {right} degrees: the fork {off:.1} m off");
            assert!(
                off < 20.0,
                "branches at {left} and {right} degrees: the fork is {off:.1} m off: {junction:?}"
            );
        }
    }

    /// A loading bay with a turning loop 30 m beside a through road: the bay is a blob, and its cut took
    /// the through road's stretch with it; both halves ran to the bay's centre, 34 m off the road (found
    /// from outside on #38). The through road stays straight.
    #[test]
    fn a_bay_beside_a_through_road_leaves_the_road_straight() {
        let params = LearnParams::default();
        let through = [[0.0, 0.0, 100.0], [1000.0, 0.0, 100.0]];
        // The bay: a loop of 20 m radius about (500, 30), 10 m from the road at its south; trucks stop
        // at its east point (the loading area), drive round it once and a half, and leave by its west
        // point to the road at x = 460 and on west.
        let mut bay = vec![];
        for k in 0..=36 {
            let a = k as f64 * std::f64::consts::TAU / 24.0;
            bay.push([500.0 + 20.0 * a.cos(), 30.0 + 20.0 * a.sin(), 100.0]);
        }
        bay.extend([[460.0, 0.0, 100.0], [0.0, 0.0, 100.0]]);
        let learned = learn(
            &traces_along(&[&through, &through, &bay], 90, |s| s),
            &params,
        )
        .unwrap();
        let mut worst: f64 = 0.0;
        let mut covered = 0;
        for k in 1..100 {
            let x = k as f64 * 10.0;
            let near = learned
                .roads
                .iter()
                .flat_map(|r| r.points.windows(2))
                .map(|w| graph::distance_to_piece([x, 0.0], [w[0][0], w[0][1]], [w[1][0], w[1][1]]))
                .fold(f64::INFINITY, f64::min);
            covered += (near < 8.0) as usize;
            worst = worst.max(near);
        }
        assert!(
            covered >= 97,
            "{covered} of 99 points of the through road learned, worst {worst:.1} m: {:?}",
            learned.roads
        );
    }

    /// A loop ramp's curve of 100 m radius (a half circle between two straights, 1 Hz) is learned as a
    /// curve, within 5 m of it all along (#38's bound; real ramps came out as zig-zag pieces, found from
    /// outside on #38, on sparser and noisier traces than these).
    #[test]
    fn a_curve_of_100_m_radius_is_learned_as_a_curve() {
        let params = LearnParams::default();
        let mut ramp = vec![[0.0, 0.0, 100.0], [400.0, 0.0, 100.0]];
        for k in 1..=36 {
            let a = std::f64::consts::PI * k as f64 / 36.0;
            ramp.push([
                400.0 + 100.0 * a.sin(),
                100.0 - 100.0 * a.cos(),
                100.0 + 0.3 * k as f64,
            ]);
        }
        ramp.push([0.0, 200.0, 110.8]);
        let learned = learn(&traces_along(&[&ramp], 120, |s| s), &params).unwrap();
        assert_eq!(learned.roads.len(), 1, "{:?}", learned.roads);
        let off = |p: [f64; 2], line: &[[f64; 3]]| {
            line.windows(2)
                .map(|w| graph::distance_to_piece(p, [w[0][0], w[0][1]], [w[1][0], w[1][1]]))
                .fold(f64::INFINITY, f64::min)
        };
        let learned_line = &learned.roads[0].points;
        let worst = graph::resample_xyz(learned_line, 2.0)
            .iter()
            .map(|p| off([p[0], p[1]], &ramp))
            .fold(0.0, f64::max);
        assert!(
            worst <= 5.0,
            "the learned curve strays {worst:.1} m from the ramp"
        );
        // ... and the curve is all there: every point of it within 5 m of the learned line.
        let missed = graph::resample_xyz(&ramp, 2.0)
            .iter()
            .map(|p| off([p[0], p[1]], learned_line))
            .fold(0.0, f64::max);
        assert!(
            missed <= 5.0,
            "a point of the ramp lies {missed:.1} m from the learned line"
        );
    }

    /// Trucks that move and leave no road long enough to keep: an error saying so, not an empty network
    /// written with success ("0 roads (-0.0 km)", found from outside on #38).
    #[test]
    fn moving_trucks_that_leave_no_road_are_an_error() {
        let params = LearnParams::default();
        let stub = [[0.0, 0.0, 100.0], [30.0, 0.0, 100.0]];
        let why = learn(&traces_along(&[&stub], 200, |s| s), &params).unwrap_err();
        assert!(matches!(why, TraceError::NoRoad { .. }), "{why:?}");
    }
}
