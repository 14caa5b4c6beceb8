//! The skeleton as a graph: junction and end nodes joined by centre-line polylines, spurs pruned, and
//! each centre line moved onto the middle of its traces (the density's centroid across the road).

use std::collections::{BTreeSet, HashMap};

use crate::raster::{Mask, Raster};

/// A centre line between two nodes (indices into [`Graph::nodes`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Edge {
    pub a: usize,
    pub b: usize,
    pub points: Vec<[f64; 2]>,
}

impl Edge {
    pub fn length_m(&self) -> f64 {
        length(&self.points)
    }
}

pub fn length(points: &[[f64; 2]]) -> f64 {
    points
        .windows(2)
        .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]))
        .sum()
}

#[derive(Debug, Clone, Default)]
pub struct Graph {
    pub nodes: Vec<[f64; 2]>,
    pub edges: Vec<Edge>,
}

impl Graph {
    /// Nodes from the skeleton's cells with other than two neighbours (8-connected clusters of them
    /// make one node), edges by walking the two-neighbour cells between them.
    pub fn from_skeleton(mask: &Mask, raster: &Raster) -> Graph {
        let on: Vec<usize> = (0..mask.on.len()).filter(|&i| mask.on[i]).collect();
        let degree: HashMap<usize, usize> = on
            .iter()
            .map(|&i| (i, mask.neighbours(i).count()))
            .collect();
        let centre = |i: usize| raster.centre(i % mask.nx, i / mask.nx);
        let mut node_of: HashMap<usize, usize> = HashMap::new();
        let mut g = Graph::default();
        for &i in &on {
            if degree[&i] == 2 || node_of.contains_key(&i) {
                continue;
            }
            // One node per 8-connected cluster of non-line cells.
            let id = g.nodes.len();
            let mut cluster = vec![i];
            node_of.insert(i, id);
            let mut k = 0;
            while k < cluster.len() {
                let c = cluster[k];
                k += 1;
                for n in mask.neighbours(c) {
                    if degree[&n] != 2 && !node_of.contains_key(&n) {
                        node_of.insert(n, id);
                        cluster.push(n);
                    }
                }
            }
            let mut p = [0.0; 2];
            for &c in &cluster {
                let q = centre(c);
                p[0] += q[0] / cluster.len() as f64;
                p[1] += q[1] / cluster.len() as f64;
            }
            g.nodes.push(p);
        }
        let mut visited: BTreeSet<usize> = BTreeSet::new();
        let mut direct: BTreeSet<(usize, usize)> = BTreeSet::new();
        let node_cells: Vec<usize> = on
            .iter()
            .copied()
            .filter(|i| node_of.contains_key(i))
            .collect();
        for &i in &node_cells {
            for n in mask.neighbours(i).collect::<Vec<_>>() {
                match node_of.get(&n) {
                    Some(&b) if b == node_of[&i] => {}
                    Some(&b) => {
                        if direct.insert((i.min(n), i.max(n))) {
                            let a = node_of[&i];
                            let points = vec![g.nodes[a], g.nodes[b]];
                            g.edges.push(Edge { a, b, points });
                        }
                    }
                    None => {
                        if visited.insert(n) {
                            g.walk(mask, raster, &node_of, &mut visited, i, n);
                        }
                    }
                }
            }
        }
        // Closed loops without a node: one of their cells becomes the node.
        for &i in &on {
            if degree[&i] == 2 && !visited.contains(&i) {
                let id = g.nodes.len();
                g.nodes.push(centre(i));
                node_of.insert(i, id);
                visited.insert(i);
                if let Some(n) = mask.neighbours(i).find(|n| !visited.contains(n)) {
                    visited.insert(n);
                    g.walk(mask, raster, &node_of, &mut visited, i, n);
                }
            }
        }
        g
    }

    /// Follow the line cells from node cell `from` through `first` to the next node cell: one edge.
    fn walk(
        &mut self,
        mask: &Mask,
        raster: &Raster,
        node_of: &HashMap<usize, usize>,
        visited: &mut BTreeSet<usize>,
        from: usize,
        first: usize,
    ) {
        let centre = |i: usize| raster.centre(i % mask.nx, i / mask.nx);
        let mut path = vec![from, first];
        let (mut prev, mut cur) = (from, first);
        loop {
            if let Some(&b) = node_of.get(&cur) {
                let a = node_of[&from];
                let mut points: Vec<[f64; 2]> = path.iter().map(|&c| centre(c)).collect();
                points[0] = self.nodes[a];
                *points.last_mut().unwrap() = self.nodes[b];
                self.edges.push(Edge { a, b, points });
                return;
            }
            let next = mask
                .neighbours(cur)
                .find(|n| *n != prev && (node_of.contains_key(n) || !visited.contains(n)));
            let Some(next) = next else {
                // Never on a clean skeleton (a line cell has two neighbours).
                return;
            };
            if !node_of.contains_key(&next) {
                visited.insert(next);
            }
            path.push(next);
            prev = cur;
            cur = next;
        }
    }

    fn degrees(&self) -> Vec<usize> {
        let mut d = vec![0; self.nodes.len()];
        for e in &self.edges {
            d[e.a] += 1;
            d[e.b] += 1;
        }
        d
    }

    /// Remove spurs (an edge to a dead end shorter than `spur_m`, unless `keep_end` says the end is a
    /// real one: a loading or dump area), fragments shorter than `min_fragment_m`, edges `light` says
    /// are driven too little, edges shorter than `collapse_m` between two junctions (their nodes
    /// merge), and join edges through nodes that are left with two.
    pub fn prune(
        &mut self,
        spur_m: f64,
        min_fragment_m: f64,
        collapse_m: f64,
        keep_end: &dyn Fn([f64; 2]) -> bool,
        light: &dyn Fn(&Edge) -> bool,
    ) {
        loop {
            let before = (self.edges.len(), self.nodes.len());
            let d = self.degrees();
            let dead_end = |n: usize| d[n] == 1 && !keep_end(self.nodes[n]);
            let mut remove = vec![false; self.edges.len()];
            for (k, e) in self.edges.iter().enumerate() {
                let len = e.length_m();
                let spur = (dead_end(e.a) && d[e.b] >= 3) || (dead_end(e.b) && d[e.a] >= 3);
                let fragment = d[e.a] == 1 && d[e.b] == 1;
                let self_loop = e.a == e.b;
                remove[k] = (spur && len < spur_m)
                    || (fragment && len < min_fragment_m)
                    || (self_loop && len < spur_m.max(collapse_m * 4.0))
                    || light(e);
            }
            let mut k = 0;
            self.edges.retain(|_| {
                k += 1;
                !remove[k - 1]
            });
            // Collapse one short junction-to-junction edge at a time (merging renumbers nothing).
            let d = self.degrees();
            if let Some(k) = self
                .edges
                .iter()
                .position(|e| e.a != e.b && d[e.a] >= 3 && d[e.b] >= 3 && e.length_m() < collapse_m)
            {
                let e = self.edges.remove(k);
                let (a, b) = (e.a, e.b);
                self.nodes[a] = [
                    0.5 * (self.nodes[a][0] + self.nodes[b][0]),
                    0.5 * (self.nodes[a][1] + self.nodes[b][1]),
                ];
                let pa = self.nodes[a];
                for e in &mut self.edges {
                    if e.a == b {
                        e.a = a;
                    }
                    if e.b == b {
                        e.b = a;
                    }
                    if e.a == a {
                        e.points[0] = pa;
                    }
                    if e.b == a {
                        *e.points.last_mut().unwrap() = pa;
                    }
                }
            }
            self.join_through_pass_nodes();
            self.drop_unused_nodes();
            if (self.edges.len(), self.nodes.len()) == before {
                break;
            }
        }
    }

    /// Join the two edges at every node that has exactly two (and is not a loop's only node).
    fn join_through_pass_nodes(&mut self) {
        loop {
            let d = self.degrees();
            let Some(n) = (0..self.nodes.len()).find(|&n| {
                d[n] == 2 && {
                    let at: Vec<&Edge> =
                        self.edges.iter().filter(|e| e.a == n || e.b == n).collect();
                    at.len() == 2
                }
            }) else {
                return;
            };
            let idx: Vec<usize> = (0..self.edges.len())
                .filter(|&k| self.edges[k].a == n || self.edges[k].b == n)
                .collect();
            let (i, j) = (idx[0], idx[1]);
            let mut e1 = self.edges[i].clone();
            let mut e2 = self.edges[j].clone();
            // Orient e1 to end at n and e2 to start at n.
            if e1.a == n {
                e1.points.reverse();
                std::mem::swap(&mut e1.a, &mut e1.b);
            }
            if e2.b == n {
                e2.points.reverse();
                std::mem::swap(&mut e2.a, &mut e2.b);
            }
            let mut points = e1.points;
            points.extend_from_slice(&e2.points[1..]);
            let joined = Edge {
                a: e1.a,
                b: e2.b,
                points,
            };
            self.edges.remove(j.max(i));
            self.edges.remove(j.min(i));
            self.edges.push(joined);
        }
    }

    fn drop_unused_nodes(&mut self) {
        let d = self.degrees();
        let mut new_index = vec![usize::MAX; self.nodes.len()];
        let mut nodes = Vec::new();
        for (n, p) in self.nodes.iter().enumerate() {
            if d[n] > 0 {
                new_index[n] = nodes.len();
                nodes.push(*p);
            }
        }
        for e in &mut self.edges {
            e.a = new_index[e.a];
            e.b = new_index[e.b];
        }
        self.nodes = nodes;
    }
}

/// Points every `step_m` along a polyline, ends included.
pub fn resample(points: &[[f64; 2]], step_m: f64) -> Vec<[f64; 2]> {
    let flat: Vec<[f64; 3]> = points.iter().map(|p| [p[0], p[1], 0.0]).collect();
    resample_xyz(&flat, step_m)
        .iter()
        .map(|p| [p[0], p[1]])
        .collect()
}

/// Points every `step_m` (horizontally) along a 3-D polyline, ends included, z interpolated.
pub fn resample_xyz(points: &[[f64; 3]], step_m: f64) -> Vec<[f64; 3]> {
    let total = haulmon_core::site::polyline_length_m(points);
    let n = ((total / step_m).round() as usize).max(1);
    let step = total / n as f64;
    let len = |i: usize| (points[i + 1][0] - points[i][0]).hypot(points[i + 1][1] - points[i][1]);
    let mut out = Vec::with_capacity(n + 1);
    let mut seg = 0;
    let mut seg_start = 0.0;
    for k in 0..=n {
        let s = k as f64 * step;
        while seg + 2 < points.len() && seg_start + len(seg) < s {
            seg_start += len(seg);
            seg += 1;
        }
        let (a, b) = (points[seg], points[(seg + 1).min(points.len() - 1)]);
        let l = (b[0] - a[0]).hypot(b[1] - a[1]);
        let f = if l > 0.0 {
            ((s - seg_start) / l).clamp(0.0, 1.0)
        } else {
            0.0
        };
        out.push([0, 1, 2].map(|i| a[i] + f * (b[i] - a[i])));
    }
    out
}

/// Move each interior point of a centre line across the road to the centroid of the trace density
/// within `half_width_m` (above `floor`, so that a neighbouring road's tail does not pull), then smooth.
/// The ends (the nodes) stay.
pub fn centre_on_traces(
    points: &[[f64; 2]],
    density: &Raster,
    half_width_m: f64,
    floor: f32,
) -> Vec<[f64; 2]> {
    let mut p = resample(points, 5.0);
    if p.len() < 3 {
        return p;
    }
    for _round in 0..2 {
        let mut moved = p.clone();
        for i in 1..p.len() - 1 {
            let (a, b) = (p[i.saturating_sub(2)], p[(i + 2).min(p.len() - 1)]);
            let (tx, ty) = (b[0] - a[0], b[1] - a[1]);
            let tl = tx.hypot(ty);
            if tl == 0.0 {
                continue;
            }
            let (nx, ny) = (-ty / tl, tx / tl);
            let (mut sw, mut so) = (0.0f64, 0.0f64);
            let steps = half_width_m.round() as i32;
            for k in -steps..=steps {
                let o = k as f64;
                let d = (density.at(p[i][0] + o * nx, p[i][1] + o * ny) - floor).max(0.0) as f64;
                sw += d;
                so += d * o;
            }
            if sw > 0.0 {
                let o = so / sw;
                moved[i] = [p[i][0] + o * nx, p[i][1] + o * ny];
            }
        }
        p = moved;
    }
    // Two passes of a three-point average take out the cell-size wiggle.
    for _ in 0..2 {
        let q = p.clone();
        for i in 1..p.len() - 1 {
            p[i] = [
                (q[i - 1][0] + 2.0 * q[i][0] + q[i + 1][0]) / 4.0,
                (q[i - 1][1] + 2.0 * q[i][1] + q[i + 1][1]) / 4.0,
            ];
        }
    }
    p
}

/// Move each junction (three or more road ends within `join_m`) to the least-squares intersection of
/// its roads' directions, each fitted to the road between `near_m` and `near_m + 50 m` off the junction;
/// each road's last `near_m` then runs straight to it.
///
/// The skeleton of a density blob puts a junction where the blob is thickest, which is pulled towards
/// the side most of its roads come from: 14 m along the ramp on the network test mine's three-way
/// junction below it, so that segments were cut in other places than the surveyed ones and the passes
/// next to the junction fell on the neighbouring road (docs/ROADS.md). The roads' own lines, away from
/// the blob, meet where the traffic turns. A junction whose roads run nearly parallel (no well-defined
/// intersection) stays where it is, unless it is a shallow fork ([`fork_on_a_trunk`]): then it moves to
/// where the branches' lines meet on the trunk.
///
/// Where two of a junction's roads meet nearly straight (the road from a loading area joining the ramp
/// 22° off its line on that mine), their traces stay one blob well past the junction and the skeleton
/// forks where they part, 37 m up the ramp: the ramp's first metres are the other road's. Such a meeting
/// lies further than `near_m` off, on one of the junction's roads (the trunk) within `TRUNK_MAX_M` of
/// it; every road's direction is then fitted beyond the meeting's distance, and the junction moves to
/// the new meeting when every road's line passes within a quarter of `near_m` of it, each road running
/// straight to it from where its direction was fitted. Any other intersection further than `near_m`
/// away leaves the junction alone.
pub fn refine_junctions(lines: &mut [Vec<[f64; 2]>], near_m: f64, join_m: f64) {
    let mut ends: Vec<(usize, bool, [f64; 2])> = Vec::new();
    for (i, l) in lines.iter().enumerate() {
        if l.len() >= 2 {
            ends.push((i, true, l[0]));
            ends.push((i, false, l[l.len() - 1]));
        }
    }
    let mut taken = vec![false; ends.len()];
    // (road, at its start, the junction's new place, how far along the road its old end part goes).
    let mut moves: Vec<(usize, bool, [f64; 2], f64)> = Vec::new();
    for a in 0..ends.len() {
        if taken[a] {
            continue;
        }
        let group: Vec<usize> = (a..ends.len())
            .filter(|&b| {
                !taken[b]
                    && (ends[b].2[0] - ends[a].2[0]).hypot(ends[b].2[1] - ends[a].2[1]) <= join_m
            })
            .collect();
        if group.len() < 3 {
            continue;
        }
        group.iter().for_each(|&b| taken[b] = true);
        // Each road as it runs from the junction.
        let from_junction: Vec<Vec<[f64; 2]>> = group
            .iter()
            .map(|&b| {
                let (i, at_start, _) = ends[b];
                let mut l = lines[i].clone();
                if !at_start {
                    l.reverse();
                }
                l
            })
            .collect();
        let Some(mut fits) = from_junction
            .iter()
            .map(|l| direction_between(l, near_m, near_m + 50.0))
            .collect::<Option<Vec<_>>>()
        else {
            continue;
        };
        let Some(mut x) = least_squares_meet(&fits) else {
            // Nearly parallel: a fork at a shallow angle, whose branches' traces stay one blob until
            // they are a road's width apart (a 15 degree fork 104 m beyond where it splits, found from
            // outside on #38), meets where the branches' lines do, on the trunk behind the junction.
            if let Some((meet, trunk, along)) =
                fork_on_a_trunk(&from_junction, &fits, ends[a].2, near_m)
            {
                for (k, &b) in group.iter().enumerate() {
                    // The branches run straight from the fork to where their lines were fitted.
                    let cut = if k == trunk { along } else { FORK_FIT_M.0 };
                    moves.push((ends[b].0, ends[b].1, meet, cut));
                }
            }
            continue;
        };
        // Each road runs straight to the junction from where its direction was fitted.
        let mut cut_m = near_m;
        if (x[0] - ends[a].2[0]).hypot(x[1] - ends[a].2[1]) > near_m {
            let Some((meet, along)) = meeting_on_a_trunk(&from_junction, &mut fits, x, near_m)
            else {
                continue;
            };
            x = meet;
            cut_m = along + near_m;
        }
        for &b in &group {
            moves.push((ends[b].0, ends[b].1, x, cut_m));
        }
    }
    for (i, at_start, x, cut_m) in moves {
        let l = &mut lines[i];
        if !at_start {
            l.reverse();
        }
        let cut = cut_from_start(l, cut_m);
        let mut moved = vec![x];
        moved.extend(cut);
        *l = moved;
        if !at_start {
            l.reverse();
        }
    }
}

/// How far along its trunk a junction may move (see `refine_junctions`), m.
const TRUNK_MAX_M: f64 = 100.0;

/// A junction's roads' lines meeting at `x`, further than `near_m` from it: when `x` lies within
/// `near_m / 4` of exactly one road (`roads` as they run from the junction), between `near_m` and
/// `TRUNK_MAX_M` along it, every road's direction is fitted again beyond the meeting's distance (the
/// blob reaches that far: the road from L2 on the network test mine bends to the fork for 48 m), twice,
/// and the meeting found again; it is kept when every road's line passes within `near_m / 4` of it and
/// it still lies on the trunk. Returns the meeting and how far along the trunk it lies; `fits` holds the
/// last fits.
fn meeting_on_a_trunk(
    roads: &[Vec<[f64; 2]>],
    fits: &mut [([f64; 2], [f64; 2])],
    mut x: [f64; 2],
    near_m: f64,
) -> Option<([f64; 2], f64)> {
    let tolerance = 0.25 * near_m;
    let on_road = |x: [f64; 2], road: &[[f64; 2]]| -> Option<f64> {
        let (along, off) = nearest_along(road, x)?;
        (off <= tolerance && along >= near_m && along <= TRUNK_MAX_M).then_some(along)
    };
    let mut on: Vec<(usize, f64)> = roads
        .iter()
        .enumerate()
        .filter_map(|(k, r)| on_road(x, r).map(|along| (k, along)))
        .collect();
    if on.len() != 1 {
        return None;
    }
    let (trunk, mut along) = on.pop()?;
    for _ in 0..2 {
        for (fit, road) in fits.iter_mut().zip(roads) {
            *fit = direction_between(road, along + near_m, along + near_m + 50.0)?;
        }
        x = least_squares_meet(fits)?;
        along = on_road(x, &roads[trunk])?;
    }
    let passes_near = fits.iter().all(|(c, u)| {
        let (dx, dy) = (x[0] - c[0], x[1] - c[1]);
        (dx * u[1] - dy * u[0]).abs() <= tolerance
    });
    passes_near.then_some((x, along))
}

/// How far behind the junction the skeleton put a shallow fork may lie, m: its branches' traces part a
/// road's width (twice `half_width_m`, 30 m) 115 m past the fork at 15 degrees, 230 m at 7.5.
const FORK_MAX_M: f64 = 250.0;

/// Where along the branches of a shallow fork, from the junction the skeleton put, their lines are
/// fitted, m.
const FORK_FIT_M: (f64, f64) = (50.0, 150.0);

/// A fork at a shallow angle (see `refine_junctions`): of three roads from the junction at `j` (`roads`
/// as they run from it, `fits` their lines fitted beyond it), two leave it in directions within 30
/// degrees (the branches) and the third the other way (the trunk); the branches' lines meet at `x`,
/// at least 5 degrees apart. Kept when `x` lies within `near_m / 4` of the trunk, between `near_m` and
/// `FORK_MAX_M` along it. Returns the meeting, the trunk's index and how far along it the meeting lies.
fn fork_on_a_trunk(
    roads: &[Vec<[f64; 2]>],
    fits: &[([f64; 2], [f64; 2])],
    j: [f64; 2],
    near_m: f64,
) -> Option<([f64; 2], usize, f64)> {
    if roads.len() != 3 {
        return None;
    }
    // Each fitted line's direction away from the junction.
    let away: Vec<[f64; 2]> = fits
        .iter()
        .map(|(c, u)| {
            let s = (c[0] - j[0]) * u[0] + (c[1] - j[1]) * u[1];
            if s < 0.0 {
                [-u[0], -u[1]]
            } else {
                *u
            }
        })
        .collect();
    let dot = |a: [f64; 2], b: [f64; 2]| a[0] * b[0] + a[1] * b[1];
    let trunk = (0..3).find(|&t| {
        let (b1, b2) = ((t + 1) % 3, (t + 2) % 3);
        dot(away[b1], away[b2]) >= 30f64.to_radians().cos()
            && dot(away[t], away[b1]) < -(30f64.to_radians().cos())
            && dot(away[t], away[b2]) < -(30f64.to_radians().cos())
    })?;
    let (b1, b2) = ((trunk + 1) % 3, (trunk + 2) % 3);
    // The branches' lines fitted further out, where they are well apart: near the junction each is
    // pulled towards the other (their densities overlap across half_width_m).
    let far = |road: &[[f64; 2]]| direction_between(road, FORK_FIT_M.0, FORK_FIT_M.1);
    let ((c1, u1), (c2, u2)) = (far(&roads[b1])?, far(&roads[b2])?);
    let cross = u1[0] * u2[1] - u1[1] * u2[0];
    if cross.abs() < 5f64.to_radians().sin() {
        return None;
    }
    // c1 + s u1 = c2 + t u2.
    let s = ((c2[0] - c1[0]) * u2[1] - (c2[1] - c1[1]) * u2[0]) / cross;
    let x = [c1[0] + s * u1[0], c1[1] + s * u1[1]];
    let (along, off) = nearest_along(&roads[trunk], x)?;
    (off <= 0.25 * near_m && along >= near_m && along <= FORK_MAX_M).then_some((x, trunk, along))
}

/// How far along a polyline its point nearest to `p` lies, and how far that point is from `p`.
fn nearest_along(line: &[[f64; 2]], p: [f64; 2]) -> Option<(f64, f64)> {
    let mut best: Option<(f64, f64)> = None;
    let mut run = 0.0;
    for w in line.windows(2) {
        let (q, off) = closest_on_piece(p, w[0], w[1]);
        if best.is_none_or(|(_, b)| off < b) {
            best = Some((run + (q[0] - w[0][0]).hypot(q[1] - w[0][1]), off));
        }
        run += (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
    }
    best
}

/// The centroid and unit direction (principal axis) of a polyline between `from_m` and `to_m` along it
/// (to at most half its length); None when that stretch is shorter than 10 m.
fn direction_between(line: &[[f64; 2]], from_m: f64, to_m: f64) -> Option<([f64; 2], [f64; 2])> {
    let to_m = to_m.min(0.5 * length(line));
    if to_m - from_m < 10.0 {
        return None;
    }
    let pts: Vec<[f64; 2]> = resample(line, 2.0)
        .into_iter()
        .enumerate()
        .filter(|(k, _)| (*k as f64 * 2.0) >= from_m && (*k as f64 * 2.0) <= to_m)
        .map(|(_, p)| p)
        .collect();
    if pts.len() < 3 {
        return None;
    }
    let n = pts.len() as f64;
    let c = [
        pts.iter().map(|p| p[0]).sum::<f64>() / n,
        pts.iter().map(|p| p[1]).sum::<f64>() / n,
    ];
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in &pts {
        let (dx, dy) = (p[0] - c[0], p[1] - c[1]);
        sxx += dx * dx;
        sxy += dx * dy;
        syy += dy * dy;
    }
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    Some((c, [angle.cos(), angle.sin()]))
}

/// The point nearest, in the least-squares sense, to every line (a point and a unit direction): the
/// solution of Σ (I − d dᵀ) x = Σ (I − d dᵀ) c. None when the lines are too near parallel for it to be
/// well defined (the smaller eigenvalue of the sum under a tenth of the number of lines: all within about
/// 18° of one direction).
fn least_squares_meet(lines: &[([f64; 2], [f64; 2])]) -> Option<[f64; 2]> {
    let (mut a, mut b, mut d, mut r0, mut r1) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (c, u) in lines {
        let (m00, m01, m11) = (1.0 - u[0] * u[0], -u[0] * u[1], 1.0 - u[1] * u[1]);
        a += m00;
        b += m01;
        d += m11;
        r0 += m00 * c[0] + m01 * c[1];
        r1 += m01 * c[0] + m11 * c[1];
    }
    let det = a * d - b * b;
    let smaller = 0.5 * (a + d) - (0.25 * (a - d) * (a - d) + b * b).sqrt();
    if smaller < 0.1 * lines.len() as f64 || det <= 0.0 {
        return None;
    }
    Some([(d * r0 - b * r1) / det, (a * r1 - b * r0) / det])
}

/// The polyline from `from_m` along it to its end (its first point interpolated).
fn cut_from_start(line: &[[f64; 2]], from_m: f64) -> Vec<[f64; 2]> {
    let mut run = 0.0;
    for k in 0..line.len().saturating_sub(1) {
        let (a, b) = (line[k], line[k + 1]);
        let len = (b[0] - a[0]).hypot(b[1] - a[1]);
        if run + len >= from_m && len > 0.0 {
            let f = (from_m - run) / len;
            let mut out = vec![[a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])]];
            out.extend_from_slice(&line[k + 1..]);
            return out;
        }
        run += len;
    }
    line[line.len().saturating_sub(1)..].to_vec()
}

/// Douglas-Peucker simplification to within `tolerance_m`.
pub fn simplify(points: &[[f64; 2]], tolerance_m: f64) -> Vec<[f64; 2]> {
    if points.len() <= 2 {
        return points.to_vec();
    }
    let mut keep = vec![false; points.len()];
    keep[0] = true;
    keep[points.len() - 1] = true;
    let mut stack = vec![(0, points.len() - 1)];
    while let Some((i, j)) = stack.pop() {
        let (mut worst, mut at) = (0.0, i);
        for k in i + 1..j {
            let d = distance_to_piece(points[k], points[i], points[j]);
            if d > worst {
                worst = d;
                at = k;
            }
        }
        if worst > tolerance_m {
            keep[at] = true;
            stack.push((i, at));
            stack.push((at, j));
        }
    }
    points
        .iter()
        .zip(keep)
        .filter_map(|(p, k)| k.then_some(*p))
        .collect()
}

/// Distance from `p` to the straight piece a–b, m.
pub fn distance_to_piece(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    closest_on_piece(p, a, b).1
}

pub use haulmon_core::site::closest_on_piece;

#[cfg(test)]
mod tests {
    use super::*;

    /// The graph of a one-cell skeleton on a 60 x 40 grid of 4 m cells: a line along row 20 from column 2
    /// to 57, and a stem in column 30 over the rows `stem`.
    fn skeleton_with_stem(stem: std::ops::Range<usize>) -> Graph {
        let (nx, ny) = (60, 40);
        let mut on = vec![false; nx * ny];
        for x in 2..58 {
            on[20 * nx + x] = true;
        }
        for y in stem {
            on[y * nx + 30] = true;
        }
        let raster = Raster {
            nx,
            ny,
            origin: (0, 0),
            cell_m: 4.0,
            data: vec![0.0; nx * ny],
        };
        Graph::from_skeleton(&Mask { nx, ny, on }, &raster)
    }

    #[test]
    fn a_t_of_three_lines_gives_one_junction_and_three_edges() {
        let mut g = skeleton_with_stem(2..20);
        g.prune(10.0, 10.0, 6.0, &|_| false, &|_| false);
        assert_eq!(g.edges.len(), 3, "{:?}", g.edges);
        let d = g.degrees();
        assert_eq!(d.iter().filter(|v| **v == 3).count(), 1);
        assert_eq!(d.iter().filter(|v| **v == 1).count(), 3);
        let total: f64 = g.edges.iter().map(|e| e.length_m()).sum();
        assert!((total - (55.0 + 18.0) * 4.0).abs() < 12.0, "{total}");
    }

    #[test]
    fn a_short_spur_goes_and_its_edges_join() {
        let mut g = skeleton_with_stem(21..24);
        g.prune(40.0, 10.0, 6.0, &|_| false, &|_| false);
        assert_eq!(g.edges.len(), 1, "{:?}", g.edges);
        assert!((g.edges[0].length_m() - 55.0 * 4.0).abs() < 1.0);
    }

    #[test]
    fn simplify_keeps_corners_and_drops_collinear_points() {
        let p: Vec<[f64; 2]> = (0..=10)
            .map(|k| [k as f64 * 10.0, 0.0])
            .chain((1..=10).map(|k| [100.0, k as f64 * 10.0]))
            .collect();
        let s = simplify(&p, 0.5);
        assert_eq!(s, vec![[0.0, 0.0], [100.0, 0.0], [100.0, 100.0]]);
        let r = resample(&s, 20.0);
        assert_eq!(r.len(), 11);
        assert_eq!(r[5], [100.0, 0.0]);
    }
}

#[cfg(test)]
mod junction_tests {
    use super::*;

    /// A straight road from `far` to the junction at the origin whose last 12 m bend to `node` instead,
    /// as a skeleton pulled off the junction draws it.
    fn bent(far: [f64; 2], node: [f64; 2]) -> Vec<[f64; 2]> {
        let len = far[0].hypot(far[1]);
        let u = [-far[0] / len, -far[1] / len];
        let off = [far[0] + u[0] * (len - 12.0), far[1] + u[1] * (len - 12.0)];
        vec![far, off, node]
    }

    #[test]
    fn a_junction_moves_to_where_its_roads_lines_meet() {
        // Three roads into the origin from 200 m off (west, north-west, south-west) and one out to the
        // north-east, their ends pulled to a node 9 m west of the junction.
        let node = [-9.0, 1.0];
        let mut lines = vec![
            bent([-200.0, 0.0], node),
            bent([-150.0, 130.0], node),
            bent([-140.0, -150.0], node),
            bent([160.0, 120.0], node),
        ];
        // The outgoing road runs from the junction.
        lines[3].reverse();
        refine_junctions(&mut lines, 15.0, 15.0);
        let ends = [lines[0][2], lines[1][2], lines[2][2], lines[3][0]];
        for e in ends {
            assert!(e[0].hypot(e[1]) < 0.5, "junction end at {e:?}");
        }
        // The far ends stay.
        assert_eq!(lines[0][0], [-200.0, 0.0]);
        assert_eq!(lines[3][lines[3].len() - 1], [160.0, 120.0]);
    }

    /// A point `d` m from the origin at `deg` degrees.
    fn at(deg: f64, d: f64) -> [f64; 2] {
        let a = deg.to_radians();
        [d * a.cos(), d * a.sin()]
    }

    #[test]
    fn a_junction_forked_up_a_road_moves_back_along_it() {
        // The junction at the origin: the road on runs east; the road in from L3 comes 22.5 degrees off
        // its line, those from L1 and L2 35 degrees either side of that one. The skeleton forked 37 m
        // out on L3's line: the road on starts there, and L1's and L2's roads bend to the fork from their
        // own lines 45 and 60 m out.
        let fork = at(157.5, 37.0);
        let mut lines = vec![
            vec![fork, [0.0, 0.0], [400.0, 0.0]],
            vec![fork, at(157.5, 300.0)],
            vec![fork, at(122.5, 45.0), at(122.5, 300.0)],
            vec![fork, at(192.5, 60.0), at(192.5, 300.0)],
        ];
        refine_junctions(&mut lines, 15.0, 15.0);
        for l in &lines {
            assert!(l[0][0].hypot(l[0][1]) < 0.5, "junction end at {:?}", l[0]);
        }
        // The road on runs from the junction east; the others keep their far ends.
        assert!(
            lines[0][1][1].abs() < 1e-9 && lines[0][1][0] > 15.0,
            "{:?}",
            lines[0]
        );
        assert_eq!(lines[1][lines[1].len() - 1], at(157.5, 300.0));
        assert_eq!(lines[3][lines[3].len() - 1], at(192.5, 300.0));
    }

    #[test]
    fn a_far_meeting_off_every_road_leaves_the_junction_alone() {
        // Three roads whose lines meet 40 m north of their common end (at -30, 150 and -150 degrees from
        // there), none of them running through it.
        let meet = [0.0, 40.0];
        let away = |deg: f64| {
            let p = at(deg, 300.0);
            let q = at(deg, 20.0);
            vec![
                [0.0, 0.0],
                [meet[0] + q[0], meet[1] + q[1]],
                [meet[0] + p[0], meet[1] + p[1]],
            ]
        };
        let mut lines = vec![away(-30.0), away(150.0), away(-150.0)];
        let before = lines.clone();
        refine_junctions(&mut lines, 15.0, 15.0);
        assert_eq!(lines, before);
    }

    #[test]
    fn nearly_parallel_roads_or_a_far_meeting_leave_the_junction_alone() {
        assert!(least_squares_meet(&[
            ([0.0, 0.0], [1.0, 0.0]),
            ([0.0, 5.0], [1.0, 0.0]),
            ([0.0, -5.0], [0.999, 0.0447]),
        ])
        .is_none());
        // Two ends only (a road that goes on after a spur was pruned): not a junction.
        let mut two = vec![
            bent([-200.0, 0.0], [-9.0, 1.0]),
            bent([0.0, 200.0], [-9.0, 1.0]),
        ];
        let before = two.clone();
        refine_junctions(&mut two, 15.0, 15.0);
        assert_eq!(two, before);
    }
}
