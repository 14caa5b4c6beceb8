//! The learned network matched to the previous one, so that a road keeps its id, name, section and
//! segment count while it is driven, and the site file and GeoJSON view written from the result.
//!
//! Matching, per previous road: the share of its length (points every 5 m) within `match_m` of the
//! learned network is its coverage. Covered by `keep_share` or more, it is kept (a retired one reopens);
//! its centre line is replaced by the learned one only when it moved on average more than `move_m`, so
//! that re-learning on more days does not redraw every road by a metre. Covered less, it is retired: its
//! segments stay in the file (their history), but match no sample. A pinned road is never touched. The
//! learned network's stretches that no kept road explains become new roads from `min_new_road_m` long,
//! with ids after the highest ever given, appended after the previous roads so that every previous
//! segment keeps its global index.

use std::fmt::Write as _;

use haulmon_core::geodesy::{GeodeticOrigin, Georef};
use haulmon_core::site::{
    polyline_length_m, AreaKind, AreaSpec, NodeKind, NodeSpec, RoadKind, RoadSpec, Site,
};

use crate::graph::closest_on_piece;
use crate::{LearnParams, Learned};

/// Spacing of the points a road is compared on, m.
const STEP_M: f64 = 5.0;

/// What changed against the previous network.
#[derive(Debug, Clone, PartialEq)]
pub enum Change {
    New { id: String, length_m: f64 },
    Moved { id: String, mean_shift_m: f64 },
    Retired { id: String, coverage: f64 },
    Reopened { id: String },
}

impl std::fmt::Display for Change {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Change::New { id, length_m } => write!(f, "new road {id} ({length_m:.0} m)"),
            Change::Moved { id, mean_shift_m } => {
                write!(f, "road {id} moved (by {mean_shift_m:.1} m on average)")
            }
            Change::Retired { id, coverage } => write!(
                f,
                "road {id} retired (only {:.0} % of it still driven)",
                coverage * 100.0
            ),
            Change::Reopened { id } => write!(f, "road {id} reopened"),
        }
    }
}

impl Change {
    /// One line of `road_changes.jsonl` (docs/OUTPUTS.md).
    pub fn to_json(&self) -> serde_json::Value {
        match self {
            Change::New { id, length_m } => {
                serde_json::json!({"change": "new", "road": id, "length_m": (length_m * 10.0).round() / 10.0})
            }
            Change::Moved { id, mean_shift_m } => {
                serde_json::json!({"change": "moved", "road": id, "mean_shift_m": (mean_shift_m * 100.0).round() / 100.0})
            }
            Change::Retired { id, coverage } => {
                serde_json::json!({"change": "retired", "road": id, "coverage": (coverage * 1000.0).round() / 1000.0})
            }
            Change::Reopened { id } => serde_json::json!({"change": "reopened", "road": id}),
        }
    }
}

/// The merged network and what changed.
#[derive(Debug, Clone)]
pub struct Merged {
    pub site: Site,
    pub changes: Vec<Change>,
    /// Previous roads kept as they were.
    pub unchanged: usize,
    /// Previous roads the window did not drive and whose ends its traffic never reached: kept as they
    /// were (counted in `unchanged`), for want of evidence that their traffic went elsewhere.
    pub unseen: Vec<String>,
}

/// A polyline with z, for matching.
struct Line<'a> {
    points: &'a [[f64; 3]],
}

impl Line<'_> {
    /// Nearest point (z interpolated) and its distance.
    fn closest(&self, p: [f64; 2]) -> ([f64; 3], f64) {
        let mut best = ([f64::NAN; 3], f64::INFINITY);
        for w in self.points.windows(2) {
            let (a, b) = ([w[0][0], w[0][1]], [w[1][0], w[1][1]]);
            let (q, d) = closest_on_piece(p, a, b);
            if d < best.1 {
                let len = (b[0] - a[0]).hypot(b[1] - a[1]);
                let f = if len > 0.0 {
                    (q[0] - a[0]).hypot(q[1] - a[1]) / len
                } else {
                    0.0
                };
                best = ([q[0], q[1], w[0][2] + f * (w[1][2] - w[0][2])], d);
            }
        }
        best
    }
}

fn closest(lines: &[Line], p: [f64; 2]) -> Option<([f64; 3], f64)> {
    lines
        .iter()
        .map(|l| l.closest(p))
        .min_by(|a, b| a.1.total_cmp(&b.1))
}

/// Douglas-Peucker on x, y, keeping z of the points kept.
fn simplify3(points: &[[f64; 3]], tolerance_m: f64) -> Vec<[f64; 3]> {
    let flat: Vec<[f64; 2]> = points.iter().map(|p| [p[0], p[1]]).collect();
    let kept = crate::graph::simplify(&flat, tolerance_m);
    let mut out = Vec::with_capacity(kept.len());
    let mut i = 0;
    for k in kept {
        while i < points.len() && [points[i][0], points[i][1]] != k {
            i += 1;
        }
        if i < points.len() {
            out.push(points[i]);
        }
    }
    out
}

/// Heights unknown somewhere (no trace had one) take the nearest known along the line, else 0.
fn fill_heights(points: &mut [[f64; 3]]) {
    let known: Vec<usize> = (0..points.len())
        .filter(|&i| points[i][2].is_finite())
        .collect();
    for i in 0..points.len() {
        if !points[i][2].is_finite() {
            points[i][2] = known
                .iter()
                .min_by_key(|&&k| k.abs_diff(i))
                .map_or(0.0, |&k| points[k][2]);
        }
    }
}

fn road_number(id: &str) -> Option<u32> {
    id.strip_prefix('R')?.parse().ok()
}

fn kind_of(points: &[[f64; 3]], params: &LearnParams) -> RoadKind {
    let len = polyline_length_m(points);
    let rise = (points[points.len() - 1][2] - points[0][2]).abs();
    if len > 0.0 && rise / len >= params.ramp_grade {
        RoadKind::Ramp
    } else {
        RoadKind::Haul
    }
}

/// [`merge`] for a network learned from traces in the plane of `learned_origin` (their geodetic origin,
/// None for mine-grid traces): drawn into the previous site's plane where that has another origin (a
/// hand-edited one, say), and the merged site keeps the previous origin, else takes the traces'.
pub fn merge_learned(
    previous: Option<&Site>,
    base: &Site,
    learned: &Learned,
    learned_origin: Option<GeodeticOrigin>,
    params: &LearnParams,
    span: (&str, &str),
) -> Merged {
    let target = previous.and_then(|p| p.geodetic_origin);
    let moved;
    let learned = match (learned_origin, target) {
        (Some(from), Some(to)) if from != to => {
            let to_target = |p: &mut [f64; 3]| [p[0], p[1]] = to.from_plane_of(&from, p[0], p[1]);
            let mut l = learned.clone();
            l.roads
                .iter_mut()
                .flat_map(|r| r.points.iter_mut())
                .for_each(to_target);
            l.areas.iter_mut().for_each(|a| to_target(&mut a.centre));
            moved = l;
            &moved
        }
        _ => learned,
    };
    let mut merged = merge(previous, base, learned, params, span);
    merged.site.geodetic_origin = target.or(learned_origin);
    // A mine grid's projection is the site's, not the logs': the previous network's, else the site
    // file's (lat/lon logs have none).
    if merged.site.geodetic_origin.is_none() {
        merged.site.projection = previous
            .and_then(|p| p.projection.clone())
            .or_else(|| base.projection.clone());
    } else {
        merged.site.projection = None;
    }
    merged
}

/// Merge a learned network into the previous site (or start one from `base`: its segment length and
/// section). `span` is the traces' first and last log time: a new road's `first_seen` is the first, a
/// retired road's `retired_at` the last.
pub fn merge(
    previous: Option<&Site>,
    base: &Site,
    learned: &Learned,
    params: &LearnParams,
    span: (&str, &str),
) -> Merged {
    let template = previous.unwrap_or(base);
    let mut learned_roads: Vec<Vec<[f64; 3]>> =
        learned.roads.iter().map(|r| r.points.clone()).collect();
    for r in &mut learned_roads {
        fill_heights(r);
    }
    let learned_lines: Vec<Line> = learned_roads.iter().map(|p| Line { points: p }).collect();
    let mut changes = Vec::new();
    let mut unchanged = 0;
    let mut unseen = Vec::new();
    let mut roads: Vec<RoadSpec> = Vec::new();
    for old in previous.map_or(&[][..], |s| &s.roads[..]) {
        let mut road = old.clone();
        if old.pinned {
            roads.push(road);
            unchanged += 1;
            continue;
        }
        let probe = crate::graph::resample_xyz(&old.points, STEP_M);
        let matched: Vec<Option<([f64; 3], f64)>> = probe
            .iter()
            .map(|p| closest(&learned_lines, [p[0], p[1]]).filter(|(_, d)| *d <= params.match_m))
            .collect();
        let covered = matched.iter().filter(|m| m.is_some()).count();
        let coverage = covered as f64 / probe.len() as f64;
        if road.segments.is_none() {
            road.segments = Some(segments_for(&old.points, template));
        }
        if coverage >= params.keep_share {
            if old.retired {
                road.retired = false;
                road.retired_at = None;
                changes.push(Change::Reopened { id: old.id.clone() });
            }
            let mean_shift =
                matched.iter().flatten().map(|(_, d)| d).sum::<f64>() / covered.max(1) as f64;
            if mean_shift > params.move_m {
                let snapped: Vec<[f64; 3]> = probe
                    .iter()
                    .zip(&matched)
                    .map(|(p, m)| m.map_or(*p, |(q, _)| q))
                    .collect();
                road.points = simplify3(&snapped, 0.5);
                road.kind = kind_of(&road.points, params);
                changes.push(Change::Moved {
                    id: old.id.clone(),
                    mean_shift_m: mean_shift,
                });
            } else if !old.retired {
                unchanged += 1;
            }
        } else if !old.retired && !reached(&old.points, &learned_lines, params.match_m) {
            // No traffic of the window reached either end: no evidence that it went elsewhere (the
            // trucks of that part of the mine may not have reported), so the road stays.
            unseen.push(old.id.clone());
            unchanged += 1;
        } else if !old.retired {
            road.retired = true;
            road.retired_at = Some(span.1.to_string());
            changes.push(Change::Retired {
                id: old.id.clone(),
                coverage,
            });
        }
        roads.push(road);
    }

    // Learned stretches no active road explains become new roads.
    let mut next = roads
        .iter()
        .filter_map(|r| road_number(&r.id))
        .max()
        .unwrap_or(0)
        + 1;
    let mut new_roads: Vec<Vec<[f64; 3]>> = Vec::new();
    for learned_road in &learned_roads {
        // A previous file's hand-drawn [[routes]] stay as they are and explain the roads they cover.
        let routes = previous.map_or(&[][..], |p| &p.routes[..]);
        let active: Vec<Line> = roads
            .iter()
            .filter(|r| !r.retired)
            .map(|r| Line { points: &r.points })
            .chain(routes.iter().map(|r| Line { points: &r.points }))
            .chain(new_roads.iter().map(|p| Line { points: p }))
            .collect();
        let probe = crate::graph::resample_xyz(learned_road, STEP_M);
        let near: Vec<Option<([f64; 3], f64)>> = probe
            .iter()
            .map(|p| closest(&active, [p[0], p[1]]).filter(|(_, d)| *d <= params.match_m))
            .collect();
        let mut runs: Vec<Vec<[f64; 3]>> = Vec::new();
        let mut i = 0;
        while i < probe.len() {
            if near[i].is_some() {
                i += 1;
                continue;
            }
            let mut start = i;
            while i < probe.len() && near[i].is_none() {
                i += 1;
            }
            // A learned road that meets another at a shallow angle runs within match_m of it for a few
            // tens of metres before the junction the learner placed where their lines meet (26 m for
            // the roads from L1 and L2 beside the road from L3 on the network test mine): that stretch
            // is the new road's own, and it joins at the junction, not where it leaves the other.
            let shallow = SHALLOW_JOIN_STEPS.min(probe.len());
            let last = probe.len() - 1;
            let own_start = (start > 0 && start <= shallow)
                .then(|| nearest_end(probe[0], &active, params.match_m))
                .flatten();
            let own_end = (i < probe.len() && probe.len() - i <= shallow)
                .then(|| nearest_end(probe[last], &active, params.match_m))
                .flatten();
            if own_start.is_some() {
                start = 0;
            }
            if own_end.is_some() {
                i = probe.len();
            }
            // Join the new stretch to the road it leaves and the road it reaches: at that road's end
            // when the join is near one (a junction the learner placed), else where it is nearest.
            let join = |q: [f64; 3]| at_an_end(q, &active, params.match_m);
            let mut run: Vec<[f64; 3]> = Vec::new();
            if start > 0 {
                run.push(join(near[start - 1].unwrap().0));
            }
            run.extend_from_slice(&probe[start..i]);
            if i < probe.len() {
                run.push(join(near[i].unwrap().0));
            }
            if let Some(e) = own_start {
                run[0] = e;
            }
            if let (Some(e), Some(end)) = (own_end, run.last_mut()) {
                *end = e;
            }
            runs.push(run);
        }
        for run in runs {
            if polyline_length_m(&run) >= params.min_new_road_m {
                new_roads.push(simplify3(&run, 0.5));
            }
        }
    }
    for points in new_roads {
        let id = format!("R{next:04}");
        next += 1;
        let length_m = polyline_length_m(&points);
        changes.push(Change::New {
            id: id.clone(),
            length_m,
        });
        roads.push(RoadSpec {
            id,
            name: None,
            section: None,
            kind: kind_of(&points, params),
            pinned: false,
            retired: false,
            segments: Some(segments_for(&points, template)),
            from: None,
            to: None,
            first_seen: Some(span.0.to_string()),
            retired_at: None,
            points,
        });
    }

    let nodes = nodes(&mut roads, params.match_m);
    let unseen_lines: Vec<&[[f64; 3]]> = roads
        .iter()
        .filter(|r| unseen.contains(&r.id))
        .map(|r| &r.points[..])
        .collect();
    let areas = match_areas(previous, learned, params, &unseen_lines);
    let site = Site {
        routes: previous.map_or_else(Vec::new, |p| p.routes.clone()),
        roads,
        nodes,
        areas,
        ..template.clone()
    };
    Merged {
        site,
        changes,
        unchanged,
        unseen,
    }
}

/// Whether the learned network passes within `within_m` of either end of a road: the window's traffic
/// reached it there, so a road it did not drive is one its traffic left for another.
fn reached(points: &[[f64; 3]], learned: &[Line<'_>], within_m: f64) -> bool {
    [points.first(), points.last()]
        .into_iter()
        .flatten()
        .any(|e| closest(learned, [e[0], e[1]]).is_some_and(|(_, d)| d <= within_m))
}

/// The longest stretch, in probe steps, at a learned road's end that still counts as its own when another
/// road explains it (`merge`): 120 m, where branches 7° apart are `match_m` (15 m) apart. It was 60 m,
/// and a fork of 10° left its branch joined 83 m past the split, a second junction (found from outside
/// on #38).
const SHALLOW_JOIN_STEPS: usize = (120.0 / STEP_M) as usize;

/// The end of an active line nearest to `q` within `within_m`, else `q`. A new stretch that leaves a
/// road near its end meets it there: without this, a road learned after the others at a junction was
/// joined to the nearest point of the first one, a few metres down it (6 m at the network test mine's
/// junction at the top of the ramp), and the segments there were cut in other places than the junction.
fn at_an_end(q: [f64; 3], active: &[Line<'_>], within_m: f64) -> [f64; 3] {
    nearest_end(q, active, within_m).unwrap_or(q)
}

/// The end of an active line nearest to `q`, where one is within `within_m`: a junction there.
fn nearest_end(q: [f64; 3], active: &[Line<'_>], within_m: f64) -> Option<[f64; 3]> {
    active
        .iter()
        .flat_map(|l| [l.points.first(), l.points.last()])
        .flatten()
        .map(|e| (*e, (e[0] - q[0]).hypot(e[1] - q[1])))
        .filter(|(_, d)| *d <= within_m)
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(e, _)| e)
}

fn segments_for(points: &[[f64; 3]], site: &Site) -> usize {
    ((polyline_length_m(points) / site.segment_length_m).ceil() as usize).max(1)
}

/// Nodes of the active roads: their ends, clustered within `join_m`; two or more ends, or an end on
/// another road, make a junction. Sets each road's `from` and `to`.
fn nodes(roads: &mut [RoadSpec], join_m: f64) -> Vec<NodeSpec> {
    let mut points: Vec<([f64; 3], usize)> = Vec::new();
    let mut ends: Vec<(usize, usize)> = Vec::new();
    for (r, road) in roads.iter().enumerate() {
        if road.retired {
            continue;
        }
        for p in [road.points[0], road.points[road.points.len() - 1]] {
            let k = match points
                .iter()
                .position(|(q, _)| (q[0] - p[0]).hypot(q[1] - p[1]) <= join_m)
            {
                Some(k) => {
                    points[k].1 += 1;
                    k
                }
                None => {
                    points.push((p, 1));
                    points.len() - 1
                }
            };
            ends.push((r, k));
        }
    }
    let lines: Vec<(usize, Line)> = roads
        .iter()
        .enumerate()
        .filter(|(_, r)| !r.retired)
        .map(|(k, r)| (k, Line { points: &r.points }))
        .collect();
    let nodes: Vec<NodeSpec> = points
        .iter()
        .enumerate()
        .map(|(k, (p, n))| {
            let on_other = lines.iter().any(|(r, l)| {
                !ends.iter().any(|e| e.0 == *r && e.1 == k) && l.closest([p[0], p[1]]).1 <= join_m
            });
            NodeSpec {
                id: format!("N{:03}", k + 1),
                kind: if *n >= 2 || on_other {
                    NodeKind::Junction
                } else {
                    NodeKind::End
                },
                point: p.map(|v| (v * 10.0).round() / 10.0),
            }
        })
        .collect();
    for road in roads.iter_mut() {
        road.from = None;
        road.to = None;
    }
    for pair in ends.chunks(2) {
        let r = pair[0].0;
        roads[r].from = Some(nodes[pair[0].1].id.clone());
        roads[r].to = Some(nodes[pair[1].1].id.clone());
    }
    nodes
}

/// Learned areas, keeping the id of the previous area of the same kind nearest within `area_join_m`.
/// The learned areas with the ids of the previous ones they match; a previous area that no learned one
/// matches stays when a road kept unseen ends in it (`unseen`: such roads' points), for it was no more
/// seen than its road (found from outside on #38: the road stayed and its areas went).
fn match_areas(
    previous: Option<&Site>,
    learned: &Learned,
    params: &LearnParams,
    unseen: &[&[[f64; 3]]],
) -> Vec<AreaSpec> {
    let old = previous.map_or(&[][..], |s| &s.areas[..]);
    let mut taken = vec![false; old.len()];
    let prefix = |k: AreaKind| if k == AreaKind::Loading { 'L' } else { 'D' };
    let next = |k: AreaKind, used: &[AreaSpec]| {
        let p = prefix(k);
        let n = old
            .iter()
            .chain(used)
            .filter_map(|a| a.id.strip_prefix(p)?.parse::<u32>().ok())
            .max()
            .unwrap_or(0);
        format!("{p}{:02}", n + 1)
    };
    let mut out: Vec<AreaSpec> = Vec::new();
    for a in &learned.areas {
        let near = old
            .iter()
            .enumerate()
            .filter(|(k, o)| !taken[*k] && o.kind == a.kind)
            .map(|(k, o)| {
                (
                    k,
                    (o.centre[0] - a.centre[0]).hypot(o.centre[1] - a.centre[1]),
                )
            })
            .filter(|(_, d)| *d <= params.area_join_m)
            .min_by(|x, y| x.1.total_cmp(&y.1));
        let id = match near {
            Some((k, _)) => {
                taken[k] = true;
                old[k].id.clone()
            }
            None => next(a.kind, &out),
        };
        out.push(AreaSpec {
            id,
            kind: a.kind,
            centre: a.centre.map(|v| (v * 10.0).round() / 10.0),
            radius_m: a.radius_m.round(),
            events: a.events,
        });
    }
    for (k, o) in old.iter().enumerate() {
        let ends_in_it = |points: &&[[f64; 3]]| {
            [points.first(), points.last()]
                .into_iter()
                .flatten()
                .any(|e| {
                    (e[0] - o.centre[0]).hypot(e[1] - o.centre[1]) <= o.radius_m + params.match_m
                })
        };
        if !taken[k] && unseen.iter().any(ends_in_it) {
            out.push(o.clone());
        }
    }
    out.sort_by(|a, b| a.id.cmp(&b.id));
    out
}

/// A point as TOML; a height the logs did not give (no z column, or lat/lon) as `nan`, which TOML reads
/// back (Rust's `NaN` it does not).
fn point(p: &[f64; 3]) -> String {
    if p[2].is_nan() {
        format!("[{:.1}, {:.1}, nan]", p[0], p[1])
    } else {
        format!("[{:.1}, {:.1}, {:.1}]", p[0], p[1], p[2])
    }
}

fn quoted(s: &str) -> String {
    serde_json::to_string(s).expect("a string serialises")
}

/// The site file of a network: the segment length and section (and the generator's knobs where they
/// are not the built-in site's), the previous file's routes, then roads, nodes and areas, with `header`
/// as comment lines on top. Parses back with [`Site::parse`] to the same network (points to
/// 0.1 m).
pub fn site_toml(site: &Site, header: &[String]) -> String {
    let mut s = String::new();
    for line in header {
        let _ = writeln!(s, "# {line}");
    }
    let _ = writeln!(
        s,
        "# Edit names, sections and `pinned`; ids, segment counts and the rest are kept when learned again.\n"
    );
    let _ = writeln!(s, "segment_length_m = {:?}", site.segment_length_m);
    let _ = writeln!(s, "section = {}", quoted(&site.section));
    let _ = writeln!(s, "gps_noise_m = {:?}", site.gps_noise_m);
    // The generator's knobs only where a previous file set them otherwise than the built-in site.
    let builtin = Site::builtin();
    if site.hours_per_day != builtin.hours_per_day {
        let _ = writeln!(s, "hours_per_day = {:?}", site.hours_per_day);
    }
    let knobs = [
        (
            "roughness",
            site.roughness != builtin.roughness,
            toml::to_string(&site.roughness),
        ),
        (
            "payload",
            site.payload != builtin.payload,
            toml::to_string(&site.payload),
        ),
        (
            "speed",
            site.speed != builtin.speed,
            toml::to_string(&site.speed),
        ),
        (
            "faults",
            site.faults != builtin.faults,
            toml::to_string(&site.faults),
        ),
    ];
    for (table, differs, text) in knobs {
        if let (true, Ok(text)) = (differs, text) {
            let _ = write!(s, "\n[{table}]\n{text}");
        }
    }
    if let Some(o) = &site.geodetic_origin {
        let _ = writeln!(
            s,
            "\n# The logs give latitude and longitude: points are metres east and north of this one.\n\
             [geodetic_origin]\nlat_deg = {:?}\nlon_deg = {:?}",
            o.lat_deg, o.lon_deg
        );
    }
    if let Some(p) = &site.projection {
        let _ = writeln!(
            s,
            "\n# How the mine grid lies on the Earth (for the GeoJSON files).\n\
             [projection]\nlat_deg = {:?}\nlon_deg = {:?}\neast_m = {:?}\nnorth_m = {:?}\n\
             rotation_deg = {:?}\nscale = {:?}\nname = {}",
            p.lat_deg,
            p.lon_deg,
            p.east_m,
            p.north_m,
            p.rotation_deg,
            p.scale,
            quoted(&p.name)
        );
    }
    for r in &site.routes {
        let _ = writeln!(s, "\n[[routes]]\nname = {}", quoted(&r.name));
        if let Some(n) = &r.section {
            let _ = writeln!(s, "section = {}", quoted(n));
        }
        for (key, day) in [("open_day", r.open_day), ("close_day", r.close_day)] {
            if let Some(d) = day {
                let _ = writeln!(s, "{key} = {d}");
            }
        }
        let points: Vec<String> = r.points.iter().map(point).collect();
        let _ = writeln!(s, "points = [{}]", points.join(", "));
    }
    for r in &site.roads {
        let _ = writeln!(s, "\n[[roads]]");
        let _ = writeln!(s, "id = {}", quoted(&r.id));
        if let Some(n) = &r.name {
            let _ = writeln!(s, "name = {}", quoted(n));
        }
        if let Some(n) = &r.section {
            let _ = writeln!(s, "section = {}", quoted(n));
        }
        let _ = writeln!(s, "kind = {}", quoted(r.kind.as_str()));
        if r.pinned {
            let _ = writeln!(s, "pinned = true");
        }
        if r.retired {
            let _ = writeln!(s, "retired = true");
        }
        if let Some(n) = r.segments {
            let _ = writeln!(s, "segments = {n}");
        }
        for (key, v) in [
            ("from", &r.from),
            ("to", &r.to),
            ("first_seen", &r.first_seen),
            ("retired_at", &r.retired_at),
        ] {
            if let Some(v) = v {
                let _ = writeln!(s, "{key} = {}", quoted(v));
            }
        }
        let _ = writeln!(s, "# {:.0} m", polyline_length_m(&r.points));
        let _ = writeln!(s, "points = [");
        for p in &r.points {
            let _ = writeln!(s, "  {},", point(p));
        }
        let _ = writeln!(s, "]");
    }
    for n in &site.nodes {
        let kind = match n.kind {
            NodeKind::Junction => "junction",
            NodeKind::End => "end",
        };
        let _ = writeln!(
            s,
            "\n[[nodes]]\nid = {}\nkind = \"{kind}\"\npoint = {}",
            quoted(&n.id),
            point(&n.point)
        );
    }
    for a in &site.areas {
        let _ = writeln!(
            s,
            "\n[[areas]]\nid = {}\nkind = \"{}\"\ncentre = {}\nradius_m = {:?}\nevents = {}",
            quoted(&a.id),
            a.kind.as_str(),
            point(&a.centre),
            a.radius_m,
            a.events
        );
    }
    s
}

/// The foreign member a `*.grid.geojson` file names its grid with (RFC 7946 has no `crs`): the grid's
/// name and how it lies on WGS84 (`[projection]`'s keys).
pub fn grid_crs_member(p: &haulmon_core::geodesy::GridProjection) -> serde_json::Value {
    serde_json::json!({
        "name": p.name,
        "definition": "grid (E, N) = (east_m, north_m) + scale * rotated(rotation_deg, clockwise from true north) \
                       (east, north) of the WGS84 local tangent plane at (lat_deg, lon_deg)",
        "lat_deg": p.lat_deg, "lon_deg": p.lon_deg, "east_m": p.east_m, "north_m": p.north_m,
        "rotation_deg": p.rotation_deg, "scale": p.scale,
    })
}

/// The network as GeoJSON: in longitude and latitude (RFC 7946) where the site has a geodetic origin or
/// a `[projection]`, else in its mine-grid metres (the RFC's layout: load it with a local CRS).
pub fn geojson(site: &Site) -> serde_json::Value {
    geojson_in(site, site.georef())
}

/// The network's GeoJSON on its mine grid, naming the grid (`grid_crs`), for a site with a
/// `[projection]` (`site.learned.grid.geojson` beside the WGS84 file); None for another site.
pub fn grid_geojson(site: &Site) -> Option<serde_json::Value> {
    let p = site.georef().grid()?;
    let mut v = geojson_in(site, Georef::Grid);
    v["grid_crs"] = grid_crs_member(p);
    Some(v)
}

fn geojson_in(site: &Site, georef: Georef<'_>) -> serde_json::Value {
    // A height only where the logs gave one (GeoJSON has no "unknown" in a position).
    let at = |p: &[f64; 3]| {
        let [x, y] = georef.xy(p[0], p[1]);
        if p[2].is_finite() {
            vec![x, y, p[2]]
        } else {
            vec![x, y]
        }
    };
    let mut features = Vec::new();
    for r in &site.roads {
        let line: Vec<Vec<f64>> = r.points.iter().map(at).collect();
        features.push(serde_json::json!({
            "type": "Feature",
            "geometry": {"type": "LineString", "coordinates": line},
            "properties": {
                "id": r.id, "name": r.display_name(), "kind": r.kind.as_str(),
                "section": r.section.as_deref().unwrap_or(&site.section),
                "retired": r.retired, "pinned": r.pinned, "segments": r.segments,
                "length_m": (polyline_length_m(&r.points) * 10.0).round() / 10.0,
                "from": r.from, "to": r.to,
            },
        }));
    }
    for n in &site.nodes {
        features.push(serde_json::json!({
            "type": "Feature",
            "geometry": {"type": "Point", "coordinates": at(&n.point)},
            "properties": {"id": n.id, "node": match n.kind { NodeKind::Junction => "junction", NodeKind::End => "end" }},
        }));
    }
    for a in &site.areas {
        features.push(serde_json::json!({
            "type": "Feature",
            "geometry": {"type": "Point", "coordinates": at(&a.centre)},
            "properties": {"id": a.id, "area": a.kind.as_str(), "radius_m": a.radius_m, "events": a.events},
        }));
    }
    serde_json::json!({"type": "FeatureCollection", "coordinate_units": georef.units(), "features": features})
}
