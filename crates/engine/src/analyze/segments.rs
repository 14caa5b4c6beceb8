//! Haul-road segments: samples mapped to fixed-length segments of the site's routes, per-segment and
//! per-window aggregates, and a roughness estimate from the measured dynamic strut pressures.
//!
//! Roughness: the trucks' suspension response is linear in the road input, so the mean square dynamic
//! strut pressure is proportional to the road's G(n0). The multibody full truck driven over a class D
//! reference road (the response library of `models::mbd::response`) gives that mean square per truck model,
//! load state and speed band; a sample's ratio r = Σ dynamic² / reference is an estimate of G / G_D, and a
//! segment's G(n0) estimate is G_D x mean(r) with a standard error from the spread of r over its passes.
//!
//! Structure: each pass's peak tire loads (front single tire, each tire of the rear dual set: the strut
//! force through the suspension's strut load ratio plus the unsprung weight per tire,
//! `TireLoadEstimate`) give the subgrade-top vertical strain by layered elastic theory
//! (`structure::unit_strains`), the damage per pass by the transfer function, and, from a worker thread per
//! road section, the yielded volume from the finite-element Mohr-Coulomb surrogate of that section.

mod order_rule;

use std::collections::{BTreeMap, BTreeSet};

use haulmon_core::snapshot::{load_exactly, Reader, Snap, SnapError};
use serde::Serialize;

use super::calibrate;
use super::event::{Event, EventKind};
use super::fe_surrogate::FeSurrogate;
use super::minutes::OnSegment;
use super::structure::{TransferFunction, UnitStrains};
use super::Derived;
use crate::calibration_cache::CalibrationCache;
use haulmon_core::config::Config;
use haulmon_core::fleet::Fleet;
use haulmon_core::geodesy::{plane_position, GeodeticOrigin, Georef, GridProjection, LocalPlane};
use haulmon_core::sample::StrutSample;
use haulmon_core::site::{Route, Site};
use haulmon_models::fe::FeError;
use haulmon_models::mbd::response::{self, ReferenceMeanSquares};
use haulmon_models::mbd::trucks::TireLoadEstimate;
use haulmon_models::road_profile::RoadClass;

#[derive(Debug, Clone, Serialize)]
pub struct SegmentDef {
    pub segment: usize,
    pub route: String,
    /// The route's road section (a `[road_sections]` name).
    pub section: String,
    pub index: usize,
    pub start: [f64; 2],
    pub end: [f64; 2],
    pub length_m: f64,
    /// The road's id when the segment is on a `[[roads]]` road of the network (its `route` is the
    /// road's name); absent on a `[[routes]]` route.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub road: Option<String>,
    /// A retired road's segment: kept for its history, matched by no sample.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub retired: bool,
}

/// Segments and a dense grid index over them for fast nearest-segment lookups (one cell list per
/// `cell_m` square over the routes' bounding box).
pub struct SegmentMap {
    pub defs: Vec<SegmentDef>,
    /// Per route: name, first segment, segment count, segment length (m).
    pub routes: Vec<(String, usize, usize, f64)>,
    cells: Vec<Vec<usize>>,
    origin: [f64; 2],
    nx: usize,
    ny: usize,
    cell_m: f64,
    gate_m: f64,
    /// Per segment, what locating a point needs, packed: the candidates of a cell are tested for every
    /// positioned sample, and reaching into the full definitions (and comparing route names) for each
    /// was most of the segment analyzer's per-sample cost.
    pieces: Vec<Piece>,
    /// The plane geodetic positions are taken to (the site's `geodetic_origin`).
    pub plane: Option<LocalPlane>,
    /// How the mine grid lies on the Earth (the site's `[projection]`), for the GeoJSON.
    pub projection: Option<GridProjection>,
}

/// A segment as a straight piece: start, start to end, and a number per route name.
#[derive(Debug, Clone, Copy)]
struct Piece {
    a: [f64; 2],
    d: [f64; 2],
    route: u32,
}

impl Piece {
    /// Distance from `p` where it is within `gate_m`, as [`haulmon_core::site::closest_on_piece`]
    /// computes it (the same bits), else None. Cheaper than it: where the projection falls beyond an end
    /// the division is not needed (it would be clamped to 0 or 1 exactly), and a point well outside the
    /// gate needs no square root.
    #[inline]
    fn distance_within(&self, p: [f64; 2], gate_m: f64) -> Option<f64> {
        let [dx, dy] = self.d;
        let (px, py) = (p[0] - self.a[0], p[1] - self.a[1]);
        let len2 = dx * dx + dy * dy;
        let along = px * dx + py * dy;
        let t = if !(len2 > 0.0) || along <= 0.0 {
            0.0
        } else if along >= len2 {
            1.0
        } else {
            along / len2
        };
        let (ex, ey) = (px - t * dx, py - t * dy);
        let e2 = ex.powi(2) + ey.powi(2);
        // Beyond the gate by more than rounding: no root needed to know.
        if e2 > gate_m * gate_m * (1.0 + 1e-9) {
            return None;
        }
        let d = e2.sqrt();
        (d <= gate_m).then_some(d)
    }
}

impl SegmentMap {
    /// The index in `routes` of each name (None where absent or not named).
    fn resolve(&self, names: &[Option<String>]) -> Vec<Option<usize>> {
        names
            .iter()
            .map(|name| {
                let name = name.as_ref()?;
                self.routes.iter().position(|r| &r.0 == name)
            })
            .collect()
    }

    pub fn from_site(site: &Site, gate_m: f64) -> SegmentMap {
        // Roads after routes, in file order: a learned file appends new roads, so every segment keeps
        // its global index when the network is learned again (docs/ROADS.md).
        let mut cut: Vec<(Route, Option<&haulmon_core::site::RoadSpec>)> = Vec::new();
        let mut first = 0;
        for spec in &site.routes {
            let r = Route::new(spec, &site.section, site.segment_length_m, first);
            first += r.segments;
            cut.push((r, None));
        }
        for spec in &site.roads {
            let r = Route::from_road(spec, &site.section, site.segment_length_m, first);
            first += r.segments;
            cut.push((r, Some(spec)));
        }
        let mut defs = Vec::new();
        let mut routes = Vec::new();
        for (r, road) in cut {
            let first = r.first_segment;
            routes.push((r.name.clone(), first, r.segments, r.segment_length_m));
            for k in 0..r.segments {
                let (a, _) = r.at(k as f64 * r.segment_length_m);
                let (b, _) = r.at((k + 1) as f64 * r.segment_length_m);
                defs.push(SegmentDef {
                    segment: first + k,
                    route: r.name.clone(),
                    section: r.section.clone(),
                    index: k,
                    start: [a[0], a[1]],
                    end: [b[0], b[1]],
                    length_m: r.segment_length_m,
                    road: road.map(|s| s.id.clone()),
                    retired: road.is_some_and(|s| s.retired),
                });
            }
        }
        let cell_m = site.segment_length_m.max(gate_m);
        let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
        for d in &defs {
            for p in [d.start, d.end] {
                for i in 0..2 {
                    lo[i] = lo[i].min(p[i] - gate_m);
                    hi[i] = hi[i].max(p[i] + gate_m);
                }
            }
        }
        // At most MAX_INDEX_CELLS cells (a wide site's cells grow instead): the index stays some
        // megabytes whatever the site's extent.
        let cell_m = cell_m.max(((hi[0] - lo[0]) * (hi[1] - lo[1]) / MAX_INDEX_CELLS).sqrt());
        let nx = (((hi[0] - lo[0]) / cell_m).ceil() as usize).max(1);
        let ny = (((hi[1] - lo[1]) / cell_m).ceil() as usize).max(1);
        let mut cells = vec![Vec::new(); nx * ny];
        for d in defs.iter().filter(|d| !d.retired) {
            let (x0, x1) = (
                d.start[0].min(d.end[0]) - gate_m,
                d.start[0].max(d.end[0]) + gate_m,
            );
            let (y0, y1) = (
                d.start[1].min(d.end[1]) - gate_m,
                d.start[1].max(d.end[1]) + gate_m,
            );
            let cx = |x: f64| (((x - lo[0]) / cell_m).floor().max(0.0) as usize).min(nx - 1);
            let cy = |y: f64| (((y - lo[1]) / cell_m).floor().max(0.0) as usize).min(ny - 1);
            for ix in cx(x0)..=cx(x1) {
                for iy in cy(y0)..=cy(y1) {
                    cells[iy * nx + ix].push(d.segment);
                }
            }
        }
        let mut route_numbers: BTreeMap<&str, u32> = BTreeMap::new();
        let pieces = defs
            .iter()
            .map(|d| {
                let next = route_numbers.len() as u32;
                Piece {
                    a: d.start,
                    d: [d.end[0] - d.start[0], d.end[1] - d.start[1]],
                    route: *route_numbers.entry(d.route.as_str()).or_insert(next),
                }
            })
            .collect();
        SegmentMap {
            pieces,
            plane: site.geodetic_origin.map(LocalPlane::new),
            projection: site.projection.clone(),
            defs,
            routes,
            cells,
            origin: lo,
            nx,
            ny,
            cell_m,
            gate_m,
        }
    }

    /// The segment at a distance along a route (clamped to the route).
    pub fn at_chainage(&self, route: usize, chainage_m: f64) -> usize {
        let (_, first, n, len) = self.routes[route];
        first + ((chainage_m / len).max(0.0) as usize).min(n - 1)
    }

    /// The segment a truck on `current` (its segment a moment ago) is on now: the nearest within the
    /// distance gate, unless that is on another road (or route) and `current` is within the gate and at
    /// most `margin_m` farther. Noise near a junction, where the roads' end segments meet, then does not
    /// hop the truck onto another road for a sample, each hop a pass there and another on its way back.
    pub fn locate_from(
        &self,
        x: f64,
        y: f64,
        current: Option<usize>,
        margin_m: f64,
    ) -> Option<usize> {
        let mut best: Option<(usize, f64)> = None;
        let mut on_current: Option<f64> = None;
        for (s, d) in self.candidates(x, y) {
            if Some(s) == current {
                on_current = Some(d);
            }
            if best.is_none_or(|(_, bd)| d < bd) {
                best = Some((s, d));
            }
        }
        let (b, bd) = best?;
        let (Some(c), Some(dc)) = (current, on_current) else {
            return Some(b);
        };
        let (route_b, route_c) = (self.pieces[b].route, self.pieces[c].route);
        if route_b == route_c {
            return Some(b);
        }
        // Leaving its road for another, the truck waits (on its road, while it is within the gate)
        // until one other road is the clear choice: just past a junction the roads on diverge only a
        // few metres a sample, and the nearest of two at a sample is noise (2,200 passes, 17 %, on the
        // end segment of the network test mine's road from L3 were trucks bound elsewhere).
        // Looked for only where the margin alone does not keep it.
        let rival = || {
            self.candidates(x, y)
                .filter(|&(s, _)| {
                    let r = self.pieces[s].route;
                    r != route_b && r != route_c
                })
                .any(|(_, d)| d <= bd + margin_m)
        };
        if dc <= bd + margin_m || rival() {
            Some(c)
        } else {
            Some(b)
        }
    }

    /// The segments within the distance gate of a point, with their distances.
    fn candidates(&self, x: f64, y: f64) -> impl Iterator<Item = (usize, f64)> + '_ {
        let (fx, fy) = (
            (x - self.origin[0]) / self.cell_m,
            (y - self.origin[1]) / self.cell_m,
        );
        let cell: &[usize] =
            if !(fx >= 0.0 && fy >= 0.0) || fx as usize >= self.nx || fy as usize >= self.ny {
                &[]
            } else {
                &self.cells[fy as usize * self.nx + fx as usize]
            };
        cell.iter()
            .filter_map(move |&s| Some((s, self.pieces[s].distance_within([x, y], self.gate_m)?)))
    }

    /// The nearest segment within the distance gate.
    pub fn locate(&self, x: f64, y: f64) -> Option<usize> {
        self.candidates(x, y)
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(s, _)| s)
    }
}

#[derive(Debug, Clone, Default)]
struct Window {
    samples: u64,
    passes: u64,
    trucks: BTreeSet<u32>,
    tonnage_t: f64,
    speed_sum: f64,
    dfc_loaded_sum: f64,
    dfc_loaded_n: u64,
    dfc_loaded_max: f64,
    ratio_sum: f64,
    ratio_sq_sum: f64,
    ratio_n: u64,
    rough_events: u64,
    torsion_events: u64,
    /// First and last sample time, ms.
    span: Option<(i64, i64)>,
    /// Passes with a structural evaluation, and their peak tire loads, strains and damage.
    struct_passes: u64,
    peak_load_sum_kn: f64,
    peak_load_max_kn: f64,
    strain_max: f64,
    damage: f64,
    /// Subgrade strain under the seed's maximum design force (eq 6.1) of the models that passed.
    design_strain_max: f64,
}

impl Window {
    fn merge(&mut self, o: &Window) {
        self.samples += o.samples;
        self.passes += o.passes;
        self.trucks.extend(o.trucks.iter().copied());
        self.tonnage_t += o.tonnage_t;
        self.speed_sum += o.speed_sum;
        self.dfc_loaded_sum += o.dfc_loaded_sum;
        self.dfc_loaded_n += o.dfc_loaded_n;
        self.dfc_loaded_max = self.dfc_loaded_max.max(o.dfc_loaded_max);
        self.ratio_sum += o.ratio_sum;
        self.ratio_sq_sum += o.ratio_sq_sum;
        self.ratio_n += o.ratio_n;
        self.rough_events += o.rough_events;
        self.torsion_events += o.torsion_events;
        self.span = match (self.span, o.span) {
            (Some(a), Some(b)) => Some((a.0.min(b.0), a.1.max(b.1))),
            (a, b) => a.or(b),
        };
        self.struct_passes += o.struct_passes;
        self.peak_load_sum_kn += o.peak_load_sum_kn;
        self.peak_load_max_kn = self.peak_load_max_kn.max(o.peak_load_max_kn);
        self.strain_max = self.strain_max.max(o.strain_max);
        self.damage += o.damage;
        self.design_strain_max = self.design_strain_max.max(o.design_strain_max);
    }

    /// G(n0) estimate and its standard error (passes as the independent units), m^3.
    fn roughness(&self, g_ref: f64) -> (Option<f64>, Option<f64>) {
        if self.ratio_n == 0 {
            return (None, None);
        }
        let n = self.ratio_n as f64;
        let mean = self.ratio_sum / n;
        let var = (self.ratio_sq_sum / n - mean * mean).max(0.0);
        let units = self.passes.max(1) as f64;
        (Some(g_ref * mean), Some(g_ref * (var / units).sqrt()))
    }
}

struct Calibration {
    reference: ReferenceMeanSquares,
}

/// Where a truck without positions is on its route, by distance travelled.
#[derive(Debug, Clone, Copy)]
struct Chainage {
    /// Known since the last load or dump (and no long gap since).
    known: bool,
    chainage_m: f64,
    last_ms: i64,
    last_speed_mps: f64,
    loaded: bool,
}

/// A gap in a truck's log longer than this loses its place on the route, ms.
const CHAINAGE_GAP_MS: i64 = 120_000;

/// A truck's pass over a segment while it lasts: its two largest tire loads so far, front and rear.
#[derive(Debug, Clone, Copy)]
struct OpenPass {
    segment: usize,
    window: i64,
    model: usize,
    front_tire_kn: TopTwo,
    rear_tire_kn: TopTwo,
}

/// The largest and second-largest of a pass's samples. A pass's peak load is its second-largest sample
/// (its only one on a one-sample pass): damage goes with strain to a high power (7 for the default
/// transfer function), so a single spiking pressure sample would otherwise own its segment's damage (one
/// +15,000 kPa spike is a tire load several times the truck's). A real impact lasts longer than the ~9 m
/// between VIMS samples at speed, so it still shows on two of them; the choice against a short-window
/// mean is that it leaves unspiked passes with their own largest values.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct TopTwo {
    first: f64,
    second: f64,
    samples: u32,
}

impl TopTwo {
    fn push(&mut self, v: f64) {
        if self.samples == 0 || v > self.first {
            self.second = self.first;
            self.first = v;
        } else if self.samples == 1 || v > self.second {
            self.second = v;
        }
        self.samples = self.samples.saturating_add(1);
    }

    /// The pass's peak: the second-largest sample, or the only one.
    fn peak(&self) -> f64 {
        match self.samples {
            0 => 0.0,
            1 => self.first,
            _ => self.second,
        }
    }
}

/// What the structural evaluation needs of a truck model: strut force → tire load and the dual set.
#[derive(Debug, Clone, Copy)]
struct ModelLoading {
    tire: TireLoadEstimate,
    dual_spacing_m: f64,
    inflation_kpa: f64,
    static_tire_kn: f64,
}

/// Structural state of a segment over the run (absent when no pass could be evaluated).
#[derive(Debug, Clone, Serialize)]
pub struct SegmentStructure {
    pub section: String,
    pub category: String,
    /// Limiting vertical strain of the category (seed Table 2.1), µε.
    pub lvs_microstrain: f64,
    /// Passes evaluated, and their peak tire loads (the heavier of the front tire and a rear dual tire).
    pub passes: u64,
    pub max_tire_load_kn: f64,
    pub mean_peak_tire_load_kn: f64,
    /// Largest subgrade-top vertical strain of a pass, µε, and over the limiting strain.
    pub max_subgrade_strain_microstrain: f64,
    pub strain_ratio: f64,
    /// Design check (seed eqs 6.1, 6.5): the strain under the seed's maximum design force 2.86 x static
    /// (rear dual set) and over the limiting strain.
    pub seed_design_strain_microstrain: f64,
    pub seed_design_strain_ratio: f64,
    /// Miner's sum of the passes' damage over the run, its rate per day (over the segment's time span,
    /// at least an hour), and the days left at that rate (damage before the run is not known: from the
    /// road as it was at the start of the log).
    pub damage: f64,
    pub damage_per_day: f64,
    pub remaining_life_days: Option<f64>,
    /// Finite-element surrogate (`segments.fe_surrogate_loads_kn`): yielded volume of the road under one
    /// tire at the segment's largest and mean peak pass load, m³.
    pub yielded_volume_m3_at_max: Option<f64>,
    pub yielded_volume_m3_at_mean: Option<f64>,
}

/// Below this speed a sample is stationary (parked, loading, queueing): it is counted apart in the
/// road matching and gives no roughness ratio.
const STATIONARY_KMH: f64 = 5.0;

/// How one truck's samples met the road network: whether the site file's roads are this log's roads
/// (summary.json `trucks[].road`, docs/SEGMENTS.md "Matching").
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct RoadMatch {
    /// Moving samples placed on a segment.
    pub matched: u64,
    /// Moving samples with a position (or a route) that no segment matched: farther than
    /// `segments.max_distance_m` from every road, or on a route before the truck's place is known.
    pub unmatched: u64,
    /// Samples slower than 5 km/h, not judged.
    pub stationary: u64,
    /// Moving samples without a position, of a truck without a route in `segments.truck_routes`.
    pub no_position: u64,
}

haulmon_core::snapshot_fields!(RoadMatch {
    matched,
    unmatched,
    stationary,
    no_position,
});

impl RoadMatch {
    fn add(&mut self, o: &RoadMatch) {
        self.matched += o.matched;
        self.unmatched += o.unmatched;
        self.stationary += o.stationary;
        self.no_position += o.no_position;
    }

    /// The share of the moving samples that matched no road (those without a position included); None
    /// when none moved.
    pub fn unmatched_share(&self) -> Option<f64> {
        let moving = self.matched + self.unmatched + self.no_position;
        (moving > 0).then(|| (self.unmatched + self.no_position) as f64 / moving as f64)
    }
}

/// The most cells of the segment index (a grid over the site: each cell lists the segments near it).
const MAX_INDEX_CELLS: f64 = (1 << 20) as f64;

/// A road network that [`SegmentAnalyzer::update_site`] refuses: it would renumber present segments.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("the new road network renumbers present segments (it is not this network learned again)")]
pub struct SiteUpdateError;

pub struct SegmentAnalyzer {
    map: SegmentMap,
    /// Per truck: how its samples met the road network.
    road: Vec<RoadMatch>,
    window_ms: i64,
    grading_g: f64,
    /// [segment] -> (window index, aggregates), in window order (samples arrive in time order per truck
    /// and nearly so across trucks; an out-of-order window is found by search).
    windows: Vec<Vec<(i64, Window)>>,
    /// Per truck: (segment, time) of the last mapped sample, to count passes.
    last: Vec<Option<(usize, i64)>>,
    /// Per truck model: the calibration, built on first use.
    calibration: Vec<Option<Option<Calibration>>>,
    /// Per truck: the pass in progress.
    open: Vec<Option<OpenPass>>,
    /// Per truck without positions: its route (`segments.truck_routes`) and place on it.
    truck_route: Vec<Option<usize>>,
    /// Per truck: the route or road name `segments.truck_routes` gives it, resolved again when the
    /// network changes (a road may appear in a later window).
    truck_route_names: Vec<Option<String>>,
    chainage: Vec<Option<Chainage>>,
    /// Per truck model: strut force to tire load (None without multibody data).
    loading: Vec<Option<ModelLoading>>,
    /// Per (road section, truck model): subgrade-top strain per kN, built on first use.
    units: BTreeMap<(String, usize), Option<UnitStrains>>,
    transfer: TransferFunction,
    /// Finite-element surrogate runs, one worker thread per road section, started with its first
    /// evaluated pass so that ingest never waits for them; joined by `finish`.
    fe_jobs: BTreeMap<String, std::thread::JoinHandle<Result<FeSurrogate, FeError>>>,
    fe_done: BTreeMap<String, FeSurrogate>,
    /// The tire pressure each started surrogate runs at (its first evaluated pass's model), so that a
    /// restart from a snapshot starts the same runs.
    fe_pressure_kpa: BTreeMap<String, f64>,
    config: Config,
    /// Where the calibrations, unit strains and surrogate tables are read from and kept (off unless the
    /// caller sets one: `set_calibration_cache`).
    cache: CalibrationCache,
    /// When work orders open: each segment's last passes, judged in the order they ended
    /// (`order_rule`).
    rule: order_rule::OrderRule,
    /// Orders the rule found due in this batch, for `crossings` (moved there at the batch's end).
    due: Vec<order_rule::Due>,
    g_ref: f64,
    /// Segments where a work order became due, in judging order, until the engine takes them.
    crossings: Vec<Crossing>,
    /// The segment of each sample of the last batch (`u32::MAX`: none), for the analyses that
    /// attribute per-sample quantities to segments (frame fatigue).
    batch_segments: Vec<u32>,
    /// Each sample of the last batch on its segment, with its roughness ratio and whether it began a
    /// pass (None: on none), for the per-minute aggregates.
    batch_on: Vec<Option<OnSegment>>,
}

/// A segment where a work order became due (docs/SEGMENTS.md "Work orders"): the lower confidence bound
/// of the G(n0) estimate over its last passes reached `segments.work_order_priority` x
/// `grading_g_n0_m3`. Found at the pass that made it so, with passes judged in the order they ended, so
/// that replay's batches, the daemon's and any interleaving of the trucks' samples find the same ones.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Crossing {
    pub segment: usize,
    pub route: String,
    pub index: usize,
    /// The end of that pass (its last sample's time), ms.
    pub at_ms: i64,
    /// The estimate over the segment's last passes, over `grading_g_n0_m3`.
    pub priority: f64,
    pub g_n0_m3: Option<f64>,
    /// Its one-sided lower confidence bound (`work_order_confidence`), m³.
    pub g_n0_lower_m3: f64,
    /// The passes the estimate rests on.
    pub passes: u64,
}

/// The work-order rule's estimate of a segment (docs/SEGMENTS.md "Work orders"): over its last
/// `work_order_window_passes` passes, each pass one value, as far as they are judged (a pass waits until
/// no truck still sending can finish one that ends earlier).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WorkOrderEstimate {
    pub passes: u64,
    pub g_n0_m3: f64,
    /// One-sided confidence bounds (`work_order_confidence`); null below `work_order_min_passes`.
    pub g_n0_lower_m3: Option<f64>,
    pub g_n0_upper_m3: Option<f64>,
    /// Where the rule held (the end of that pass, Unix ms) and the segment has not been re-armed since:
    /// an order is due; null otherwise.
    pub due_ms: Option<i64>,
}

#[derive(Debug, Clone, Serialize)]
pub struct SegmentWindowReport {
    pub window_start_ms: i64,
    pub passes: u64,
    pub g_n0_est_m3: Option<f64>,
    pub iso_class: Option<String>,
    /// Structural damage of the window's passes (Miner's sum).
    pub damage: Option<f64>,
}

#[derive(Debug, Clone, Serialize)]
pub struct SegmentReport {
    #[serde(flatten)]
    pub def: SegmentDef,
    /// First and last sample time on the segment, Unix ms.
    pub first_ms: Option<i64>,
    pub last_ms: Option<i64>,
    pub samples: u64,
    pub passes: u64,
    pub trucks: usize,
    pub tonnage_t: f64,
    pub mean_speed_kmh: Option<f64>,
    pub dfc_loaded_mean: Option<f64>,
    pub dfc_loaded_max: Option<f64>,
    pub rough_road_events: u64,
    pub torsion_events: u64,
    pub g_n0_est_m3: Option<f64>,
    pub g_n0_se_m3: Option<f64>,
    pub iso_class: Option<String>,
    /// G(n0) estimate over the grading threshold, plus rough-road events per pass.
    pub grading_priority: f64,
    /// What the work-order rule judges (absent before the segment's first judged pass).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub work_order: Option<WorkOrderEstimate>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub structure: Option<SegmentStructure>,
    pub windows: Vec<SegmentWindowReport>,
}

fn window_mut(list: &mut Vec<(i64, Window)>, key: i64) -> &mut Window {
    let pos = match list.last() {
        Some((k, _)) if *k == key => list.len() - 1,
        _ => match list.binary_search_by_key(&key, |(k, _)| *k) {
            Ok(i) => i,
            Err(i) => {
                list.insert(i, (key, Window::default()));
                i
            }
        },
    };
    &mut list[pos].1
}

impl SegmentAnalyzer {
    pub fn new(config: &Config, site: &Site, fleet: &Fleet) -> SegmentAnalyzer {
        let s = &config.segments;
        let map = SegmentMap::from_site(site, s.max_distance_m);
        let truck_route_names: Vec<Option<String>> = fleet
            .trucks
            .iter()
            .map(|id| s.truck_routes.get(id).cloned())
            .collect();
        let truck_route = map.resolve(&truck_route_names);
        let n = map.defs.len();
        SegmentAnalyzer {
            map,
            road: vec![RoadMatch::default(); fleet.len()],
            window_ms: (s.window_h * 3_600_000.0) as i64,
            grading_g: s.grading_g_n0_m3,
            windows: vec![Vec::new(); n],
            last: vec![None; fleet.len()],
            calibration: (0..fleet.models.len()).map(|_| None).collect(),
            open: vec![None; fleet.len()],
            truck_route,
            truck_route_names,
            chainage: vec![None; fleet.len()],
            loading: fleet
                .model_names
                .iter()
                .map(|name| {
                    let d = config.dynamics.get(name)?;
                    let t = config.truck_models.get(name)?;
                    Some(ModelLoading {
                        tire: TireLoadEstimate::of(d),
                        dual_spacing_m: s.dual_spacing_tire_widths * d.tire_width_m,
                        inflation_kpa: d.tire_inflation_kpa,
                        static_tire_kn: t.max_static_tire_load_kn,
                    })
                })
                .collect(),
            units: BTreeMap::new(),
            transfer: TransferFunction {
                k_microstrain: s.transfer_k_microstrain,
                exponent: s.transfer_exponent,
            },
            fe_jobs: BTreeMap::new(),
            fe_done: BTreeMap::new(),
            fe_pressure_kpa: BTreeMap::new(),
            config: config.clone(),
            cache: CalibrationCache::off(),
            rule: order_rule::OrderRule::new(
                order_rule::Params::new(s, response::reference_g()),
                fleet.len(),
                n,
            ),
            due: Vec::new(),
            g_ref: response::reference_g(),
            crossings: Vec::new(),
            batch_segments: Vec::new(),
            batch_on: Vec::new(),
        }
    }

    /// The segment at an event's position (mine grid), as [`SegmentAnalyzer::on_event`] counts it:
    /// where the incident layer files road incidents.
    pub fn segment_at(&self, position: &haulmon_core::sample::Position) -> Option<usize> {
        let haulmon_core::sample::Position::Grid { x_m, y_m, .. } = *position else {
            return None;
        };
        self.map.locate(x_m, y_m)
    }

    /// Each segment's route and index on it, by segment number (the incident records name them).
    pub fn segment_names(&self) -> Vec<(String, usize)> {
        self.map
            .defs
            .iter()
            .map(|d| (d.route.clone(), d.index))
            .collect()
    }

    /// A segment's definition (route, index on it, section).
    pub fn segment_def(&self, segment: usize) -> &SegmentDef {
        &self.map.defs[segment]
    }

    /// Each sample of the last batch on its segment (see `batch_on`).
    pub fn batch_on(&self) -> &[Option<OnSegment>] {
        &self.batch_on
    }

    /// The segment of each sample of the last batch fed (`u32::MAX` where none), in batch order.
    pub fn batch_segments(&self) -> &[u32] {
        &self.batch_segments
    }

    /// The plane of the site's geodetic positions, where it has one.
    pub fn geodetic_origin(&self) -> Option<&GeodeticOrigin> {
        self.map.plane.as_ref().map(|p| &p.origin)
    }

    /// How the site's plane lies on the Earth, for the GeoJSON ([`geojson`]).
    pub fn georef(&self) -> Georef<'_> {
        Georef::of(self.geodetic_origin(), self.map.projection.as_ref())
    }

    /// Read and keep the calibrations in `cache` (replay and the daemon set the one their config names).
    pub fn set_calibration_cache(&mut self, cache: CalibrationCache) {
        self.cache = cache;
    }

    /// Take a newer road network of the same site (learned again, docs/ROADS.md): every present segment
    /// keeps its global index, route and index (a moved road's segments move, a retired road's stop
    /// matching), new roads' segments are appended with empty history. A network that would renumber
    /// present segments is refused.
    pub fn update_site(&mut self, site: &Site) -> Result<(), SiteUpdateError> {
        let map = SegmentMap::from_site(site, self.config.segments.max_distance_m);
        let same = map.defs.len() >= self.map.defs.len()
            && self
                .map
                .defs
                .iter()
                .zip(&map.defs)
                .all(|(a, b)| a.route == b.route && a.index == b.index && a.road == b.road);
        if !same {
            return Err(SiteUpdateError);
        }
        let n = map.defs.len();
        self.windows.resize_with(n, Vec::new);
        self.rule.resize(n);
        self.truck_route = map.resolve(&self.truck_route_names);
        self.map = map;
        Ok(())
    }

    /// The orders the rule found due, as crossings.
    fn take_due(&mut self) {
        for d in self.due.drain(..) {
            let def = &self.map.defs[d.segment];
            let g = self.g_ref * d.estimate.mean;
            self.crossings.push(Crossing {
                segment: d.segment,
                route: def.route.clone(),
                index: def.index,
                at_ms: d.at_ms,
                priority: g / self.grading_g,
                g_n0_m3: Some(g),
                g_n0_lower_m3: self.g_ref * d.estimate.bounds.map_or(f64::NAN, |b| b.0),
                passes: d.estimate.passes as u64,
            });
        }
    }

    /// Passes the work-order rule judged after later ones (a truck whose data came later than
    /// `work_order_silent_samples` allows): where arrival order could change an order.
    pub fn late_passes(&self) -> u64 {
        self.rule.late_passes()
    }

    /// The work-order rule's watermark: every sending truck's samples before it are in.
    pub fn watermark_ms(&self) -> i64 {
        self.rule.watermark_ms()
    }

    /// The crossings found since the last call.
    pub fn take_crossings(&mut self) -> Vec<Crossing> {
        std::mem::take(&mut self.crossings)
    }

    fn unit_strains(&mut self, section: &str, model: usize) -> Option<UnitStrains> {
        let key = (section.to_string(), model);
        if !self.units.contains_key(&key) {
            let built = (|| {
                let l = self.loading[model]?;
                let road = self.config.road_sections.get(section)?;
                calibrate::unit_strains(
                    &self.cache,
                    road,
                    l.static_tire_kn,
                    l.inflation_kpa,
                    l.dual_spacing_m,
                )
                .ok()
            })();
            self.units.insert(key.clone(), built);
        }
        self.units[&key]
    }

    /// Close a pass: its peak loads become a strain and a damage increment in its window.
    fn commit(&mut self, p: OpenPass) {
        let section = self.map.defs[p.segment].section.clone();
        let (Some(u), Some(l)) = (self.unit_strains(&section, p.model), self.loading[p.model])
        else {
            return;
        };
        let (front, rear) = (p.front_tire_kn.peak(), p.rear_tire_kn.peak());
        let strain = (front * u.single_per_kn).max(rear * u.dual_per_kn);
        let damage = self.transfer.damage(strain);
        let design = 2.86 * l.static_tire_kn * u.dual_per_kn;
        let w = window_mut(&mut self.windows[p.segment], p.window);
        w.struct_passes += 1;
        let peak = front.max(rear);
        w.peak_load_sum_kn += peak;
        w.peak_load_max_kn = w.peak_load_max_kn.max(peak);
        w.strain_max = w.strain_max.max(strain);
        w.damage += damage;
        w.design_strain_max = w.design_strain_max.max(design);
        self.start_surrogate(&section, l.inflation_kpa);
    }

    /// Start the section's finite-element surrogate on a worker thread, once.
    fn start_surrogate(&mut self, section: &str, pressure_kpa: f64) {
        let loads = self.config.segments.fe_surrogate_loads_kn.clone();
        if loads.is_empty()
            || self.fe_jobs.contains_key(section)
            || self.fe_done.contains_key(section)
        {
            return;
        }
        let Some(road) = self.config.road_sections.get(section).cloned() else {
            return;
        };
        let cache = self.cache.clone();
        let job = std::thread::Builder::new()
            .name(format!("fe-surrogate-{section}"))
            .spawn(move || calibrate::fe_surrogate(&cache, &road, &loads, pressure_kpa));
        match job {
            Ok(handle) => {
                self.fe_jobs.insert(section.to_string(), handle);
                self.fe_pressure_kpa
                    .insert(section.to_string(), pressure_kpa);
            }
            Err(e) => tracing::warn!(section, "cannot start the finite-element surrogate: {e}"),
        }
    }

    /// Collect the surrogate runs that have finished, without waiting for the others (live reports).
    pub fn collect_finished_surrogates(&mut self) {
        let ready: Vec<String> = self
            .fe_jobs
            .iter()
            .filter(|(_, j)| j.is_finished())
            .map(|(s, _)| s.clone())
            .collect();
        for section in ready {
            if let Some(job) = self.fe_jobs.remove(&section) {
                self.store_surrogate(section, job);
            }
        }
    }

    fn store_surrogate(
        &mut self,
        section: String,
        job: std::thread::JoinHandle<Result<FeSurrogate, FeError>>,
    ) {
        match job.join() {
            Ok(Ok(s)) => {
                if let Some(kn) = s.not_carried_kn {
                    let given = match s.loads_kn.last() {
                        Some(last) => format!("gives no yielded volume above {last} kN on it"),
                        None => "gives no yielded volume on it".to_string(),
                    };
                    tracing::warn!(
                        section = %section,
                        "the finite-element road does not carry a {kn} kN tire (it collapses, or does not \
                         converge within the surrogate's budget of {} Newton iterations of the seed \
                         section's mesh): segments.json {given}",
                        super::fe_surrogate::SURROGATE_SEED_ITERATIONS
                    );
                }
                self.fe_done.insert(section, s);
            }
            Ok(Err(e)) => tracing::warn!(section = %section, "finite-element surrogate: {e}"),
            Err(_) => {
                tracing::warn!(section = %section, "finite-element surrogate thread panicked")
            }
        }
    }

    /// Close the passes still open of the trucks `only` picks (at the end of their input) and collect
    /// the surrogate runs.
    pub fn finish(&mut self, only: &dyn Fn(u32) -> bool) {
        for t in (0..self.open.len()).filter(|&t| only(t as u32)) {
            if let Some(p) = self.open[t].take() {
                self.commit(p);
            }
        }
        self.rule.finish(only, &mut self.due);
        self.take_due();
        for (section, job) in std::mem::take(&mut self.fe_jobs) {
            self.store_surrogate(section, job);
        }
    }

    fn calibration(&mut self, fleet: &Fleet, model: usize) -> Option<&Calibration> {
        if self.calibration[model].is_none() {
            self.calibration[model] = Some(build_calibration(
                &self.config,
                &self.cache,
                &fleet.model_names[model],
            ));
        }
        self.calibration[model].as_ref().and_then(|c| c.as_ref())
    }

    /// Build (or read from the cache) every truck model's calibration now instead of on first use. A cold
    /// first use costs the multibody rides (about 1.5 s of CPU per model, spread over the cores), which a
    /// live daemon must not spend while batches wait; replay builds them lazily, only for the models in
    /// its data.
    pub fn prepare(&mut self, fleet: &Fleet) {
        for model in 0..fleet.model_names.len() {
            self.calibration(fleet, model);
        }
    }

    /// The segment of a sample without a grid position, from its truck's distance along its route.
    fn by_chainage(&mut self, s: &StrutSample) -> Option<usize> {
        let t = s.truck as usize;
        let route = self.truck_route[t]?;
        let (_, _, n, len) = self.map.routes[route];
        let length = n as f64 * len;
        let loaded = s.load() == haulmon_core::sample::LoadState::Loaded;
        let speed = s.speed_mps as f64;
        let c = self.chainage[t].get_or_insert(Chainage {
            known: false,
            chainage_m: 0.0,
            last_ms: s.time_ms,
            last_speed_mps: speed,
            loaded,
        });
        let dt_ms = s.time_ms - c.last_ms;
        if c.loaded != loaded {
            // Loading ends at the route's start (the loading point), dumping at its end.
            c.known = true;
            c.chainage_m = if loaded { 0.0 } else { length };
        } else if dt_ms > CHAINAGE_GAP_MS {
            c.known = false;
        } else if c.known {
            // Trapezoidal distance between the two samples: forward loaded, back empty.
            let d = 0.5 * (c.last_speed_mps + speed) * dt_ms as f64 / 1000.0;
            c.chainage_m = (c.chainage_m + if loaded { d } else { -d }).clamp(0.0, length);
        }
        c.last_ms = s.time_ms;
        c.last_speed_mps = speed;
        c.loaded = loaded;
        let (known, ch) = (c.known, c.chainage_m);
        known.then(|| self.map.at_chainage(route, ch))
    }

    /// One batch, and the events the batch closed: each event is counted right after the sample that
    /// closed it, whatever the batch boundaries.
    pub fn feed(
        &mut self,
        batch: &[StrutSample],
        derived: &[Derived],
        fleet: &Fleet,
        events: &[Event],
    ) {
        let mut closing: Vec<(u32, i64, usize)> = events
            .iter()
            .enumerate()
            .filter_map(|(i, e)| e.closed_ms.map(|at| (e.truck, at, i)))
            .collect();
        closing.sort_unstable();
        let mut counted = vec![false; events.len()];
        self.batch_segments.clear();
        self.batch_on.clear();
        for (s, d) in batch.iter().zip(derived) {
            let on = self.sample(s, d, fleet);
            self.batch_segments.push(on.map_or(u32::MAX, |o| o.segment));
            self.batch_on.push(on);
            let first = closing.partition_point(|c| (c.0, c.1) < (s.truck, s.time_ms));
            for &(_, _, i) in closing[first..]
                .iter()
                .take_while(|c| (c.0, c.1) == (s.truck, s.time_ms))
            {
                self.on_event(&events[i], s.time_ms);
                counted[i] = true;
            }
        }
        // Closed by the end of input, or (never, but safely) by a sample not in this batch.
        for (e, done) in events.iter().zip(counted) {
            if !done {
                self.on_event(e, e.closed_ms.unwrap_or(e.end_ms));
            }
        }
        // Once per batch, not per sample: the orders due stay in judging order either way.
        self.take_due();
    }

    /// One sample; returns its segment, its roughness ratio and whether it began a pass there.
    fn sample(&mut self, s: &StrutSample, d: &Derived, fleet: &Fleet) -> Option<OnSegment> {
        let t = s.truck as usize;
        // Mine-grid positions as they are, geodetic ones in the site's plane.
        let position = plane_position(s, self.map.plane.as_ref());
        let grid = position.is_some();
        let seg = if let Some([x, y, _]) = position {
            // The segment it was on a moment ago (as for a pass, under a minute).
            let current = self.last[t]
                .filter(|&(_, at)| s.time_ms - at < 60_000)
                .map(|(seg, _)| seg);
            self.map
                .locate_from(x, y, current, self.config.segments.switch_margin_m)
        } else {
            self.by_chainage(s)
        };
        let road = &mut self.road[t];
        if (s.speed_mps as f64) * 3.6 < STATIONARY_KMH {
            road.stationary += 1;
        } else if seg.is_some() {
            road.matched += 1;
        } else if grid || self.truck_route[t].is_some() {
            road.unmatched += 1;
        } else {
            road.no_position += 1;
        }
        let Some(seg) = seg else {
            self.rule.sample(t, s.time_ms, None, None, &mut self.due);
            return None;
        };
        let new_pass =
            !matches!(self.last[t], Some((prev, at)) if prev == seg && s.time_ms - at < 60_000);
        self.last[t] = Some((seg, s.time_ms));
        let model = fleet.truck_model[t];
        if new_pass {
            if let Some(p) = self.open[t].take() {
                self.commit(p);
            }
            self.open[t] = Some(OpenPass {
                segment: seg,
                window: s.time_ms.div_euclid(self.window_ms),
                model,
                front_tire_kn: TopTwo::default(),
                rear_tire_kn: TopTwo::default(),
            });
        }
        if let (Some(p), Some(l)) = (self.open[t].as_mut(), self.loading[model]) {
            // A front strut carries one tire, a rear strut the dual set of two.
            let f = &d.force_kn;
            p.front_tire_kn
                .push(l.tire.front_tire_kn(f[0].max(f[1]) as f64));
            p.rear_tire_kn
                .push(l.tire.rear_tire_kn(f[2].max(f[3]) as f64));
        }
        let kmh = s.speed_mps as f64 * 3.6;
        let ratio = if d.dynamic_kpa[0].is_nan() || kmh < STATIONARY_KMH {
            None
        } else {
            let rated = fleet.model_of(s.truck).rated_payload_t;
            let p = s.payload_t as f64 / rated;
            let loaded = s.load() == haulmon_core::sample::LoadState::Loaded;
            self.calibration(fleet, model).map(|c| {
                let reference = c.reference.at(kmh, loaded, p);
                let measured: f64 = d.dynamic_kpa.iter().map(|v| (*v as f64).powi(2)).sum();
                measured / reference.max(1e-9)
            })
        };
        let w = window_mut(&mut self.windows[seg], s.time_ms.div_euclid(self.window_ms));
        w.samples += 1;
        w.speed_sum += kmh;
        w.span = Some(w.span.map_or((s.time_ms, s.time_ms), |(a, b)| {
            (a.min(s.time_ms), b.max(s.time_ms))
        }));
        if new_pass {
            w.passes += 1;
            w.trucks.insert(s.truck);
            if s.load() == haulmon_core::sample::LoadState::Loaded {
                w.tonnage_t += s.payload_t as f64;
            }
        }
        if s.load() == haulmon_core::sample::LoadState::Loaded {
            let m = d.dfc.iter().fold(0f32, |a, b| a.max(*b)) as f64;
            w.dfc_loaded_sum += m;
            w.dfc_loaded_n += 1;
            w.dfc_loaded_max = w.dfc_loaded_max.max(m);
        }
        if let Some(r) = ratio {
            w.ratio_sum += r;
            w.ratio_sq_sum += r * r;
            w.ratio_n += 1;
        }
        self.rule
            .sample(t, s.time_ms, Some(seg), ratio, &mut self.due);
        Some(OnSegment {
            segment: seg as u32,
            ratio: ratio.map_or(f32::NAN, |r| r as f32),
            new_pass,
        })
    }

    /// Count an event against the segment where it happened; `_at_ms` is when it became known (the
    /// counts go by the event's peak; events take no part in when a work order opens).
    pub fn on_event(&mut self, e: &Event, _at_ms: i64) {
        let haulmon_core::sample::Position::Grid { x_m, y_m, .. } = e.position else {
            return;
        };
        let Some(seg) = self.map.locate(x_m, y_m) else {
            return;
        };
        let w = window_mut(&mut self.windows[seg], e.peak_ms.div_euclid(self.window_ms));
        match e.kind {
            EventKind::RoughRoad => w.rough_events += 1,
            EventKind::Rack | EventKind::Pitch | EventKind::Roll => w.torsion_events += 1,
            _ => {}
        }
    }

    fn structure(
        &self,
        def: &SegmentDef,
        all: &Window,
        fe: &BTreeMap<String, FeSurrogate>,
    ) -> Option<SegmentStructure> {
        if all.struct_passes == 0 {
            return None;
        }
        let road = self.config.road_sections.get(&def.section)?;
        let lvs = haulmon_models::pavement::lvs_microstrain(&road.category)?;
        let (t0, t1) = all.span?;
        let days = ((t1 - t0) as f64 / 86_400_000.0).max(1.0 / 24.0);
        let rate = all.damage / days;
        let mean_load = all.peak_load_sum_kn / all.struct_passes as f64;
        let surrogate = fe.get(&def.section);
        Some(SegmentStructure {
            section: def.section.clone(),
            category: road.category.clone(),
            lvs_microstrain: lvs,
            passes: all.struct_passes,
            max_tire_load_kn: all.peak_load_max_kn,
            mean_peak_tire_load_kn: mean_load,
            max_subgrade_strain_microstrain: all.strain_max,
            strain_ratio: all.strain_max / lvs,
            seed_design_strain_microstrain: all.design_strain_max,
            seed_design_strain_ratio: all.design_strain_max / lvs,
            damage: all.damage,
            damage_per_day: rate,
            remaining_life_days: (rate > 0.0).then(|| ((1.0 - all.damage) / rate).max(0.0)),
            yielded_volume_m3_at_max: surrogate.and_then(|s| s.yielded_at(all.peak_load_max_kn)),
            yielded_volume_m3_at_mean: surrogate.and_then(|s| s.yielded_at(mean_load)),
        })
    }

    /// The per-segment report (call `finish` first so that passes still open are counted and the
    /// surrogate runs are in).
    pub fn report(&self) -> Vec<SegmentReport> {
        let g_ref = response::reference_g();
        let fe = &self.fe_done;
        self.map
            .defs
            .iter()
            .zip(&self.windows)
            .filter(|(_, w)| !w.is_empty())
            .map(|(def, windows)| {
                let mut all = Window::default();
                for (_, w) in windows {
                    all.merge(w);
                }
                let (g, se) = all.roughness(g_ref);
                let priority = g.map_or(0.0, |g| g / self.grading_g)
                    + all.rough_events as f64 / all.passes.max(1) as f64;
                let work_order = self.rule.estimate(def.segment).map(|e| WorkOrderEstimate {
                    passes: e.passes as u64,
                    g_n0_m3: g_ref * e.mean,
                    g_n0_lower_m3: e.bounds.map(|b| g_ref * b.0),
                    g_n0_upper_m3: e.bounds.map(|b| g_ref * b.1),
                    due_ms: e.due_ms,
                });
                SegmentReport {
                    def: def.clone(),
                    first_ms: all.span.map(|s| s.0),
                    last_ms: all.span.map(|s| s.1),
                    samples: all.samples,
                    passes: all.passes,
                    trucks: all.trucks.len(),
                    tonnage_t: all.tonnage_t,
                    mean_speed_kmh: (all.samples > 0).then(|| all.speed_sum / all.samples as f64),
                    dfc_loaded_mean: (all.dfc_loaded_n > 0)
                        .then(|| all.dfc_loaded_sum / all.dfc_loaded_n as f64),
                    dfc_loaded_max: (all.dfc_loaded_n > 0).then_some(all.dfc_loaded_max),
                    rough_road_events: all.rough_events,
                    torsion_events: all.torsion_events,
                    g_n0_est_m3: g,
                    g_n0_se_m3: se,
                    iso_class: g.map(|g| RoadClass::classify(g).letter()),
                    grading_priority: priority,
                    work_order,
                    structure: self.structure(def, &all, fe),
                    windows: windows
                        .iter()
                        .map(|(k, w)| {
                            let (g, _) = w.roughness(g_ref);
                            SegmentWindowReport {
                                window_start_ms: k * self.window_ms,
                                passes: w.passes,
                                g_n0_est_m3: g,
                                iso_class: g.map(|g| RoadClass::classify(g).letter()),
                                damage: (w.struct_passes > 0).then_some(w.damage),
                            }
                        })
                        .collect(),
                }
            })
            .collect()
    }
}

/// The segments as GeoJSON: in longitude and latitude (RFC 7946) on a site with a geodetic origin or a
/// `[projection]`, else in mine-grid metres (a `crs`-less local plane); `coordinate_units` says which
/// (`deg` or `m`). A projected site's grid file (`segments.grid.geojson`) is `geojson(reports,
/// Georef::Grid)` with the grid named ([`haulmon_roads::network::grid_crs_member`]).
pub fn geojson(reports: &[SegmentReport], georef: Georef<'_>) -> serde_json::Value {
    let features: Vec<serde_json::Value> = reports
        .iter()
        .map(|r| {
            let line = [r.def.start, r.def.end].map(|p| georef.xy(p[0], p[1]));
            serde_json::json!({
                "type": "Feature",
                "geometry": {"type": "LineString", "coordinates": line},
                "properties": {
                    "segment": r.def.segment, "route": r.def.route, "index": r.def.index,
                    "passes": r.passes, "g_n0_est_m3": r.g_n0_est_m3, "iso_class": r.iso_class,
                    "rough_road_events": r.rough_road_events, "grading_priority": r.grading_priority,
                    "section": r.def.section,
                    "strain_ratio": r.structure.as_ref().map(|x| x.strain_ratio),
                    "damage_per_day": r.structure.as_ref().map(|x| x.damage_per_day),
                    "remaining_life_days": r.structure.as_ref().and_then(|x| x.remaining_life_days),
                }
            })
        })
        .collect();
    // A foreign member (RFC 7946, 6.1): what the coordinates are in, for a reader that draws them to
    // scale (the dashboard's scale bar and distances).
    serde_json::json!({"type": "FeatureCollection", "coordinate_units": georef.units(), "features": features})
}

/// The worst segments by grading priority, as a short table.
pub fn worst_table(reports: &[SegmentReport], n: usize) -> String {
    use std::fmt::Write as _;
    let mut v: Vec<&SegmentReport> = reports.iter().collect();
    v.sort_by(|a, b| b.grading_priority.total_cmp(&a.grading_priority));
    let mut s = String::new();
    let _ = writeln!(
        s,
        "\n{:<8} {:<8} {:>5} {:>7} {:>12} {:>6} {:>7} {:>9}",
        "segment", "route", "index", "passes", "G(n0) 1e-6", "class", "rough", "priority"
    );
    for r in v.into_iter().take(n) {
        let _ = writeln!(
            s,
            "{:<8} {:<8} {:>5} {:>7} {:>12} {:>6} {:>7} {:>9.2}",
            r.def.segment,
            r.def.route,
            r.def.index,
            r.passes,
            r.g_n0_est_m3.map_or("-".into(), |g| format!(
                "{:.0}±{:.0}",
                g * 1e6,
                r.g_n0_se_m3.unwrap_or(0.0) * 1e6
            )),
            r.iso_class.clone().unwrap_or_else(|| "-".into()),
            r.rough_road_events,
            r.grading_priority
        );
    }
    s
}

/// The segments taking structural damage fastest, as a short table.
pub fn structural_table(reports: &[SegmentReport], n: usize) -> String {
    use std::fmt::Write as _;
    let mut v: Vec<(&SegmentReport, &SegmentStructure)> = reports
        .iter()
        .filter_map(|r| r.structure.as_ref().map(|x| (r, x)))
        .collect();
    v.sort_by(|a, b| b.1.damage_per_day.total_cmp(&a.1.damage_per_day));
    let mut s = String::new();
    let _ = writeln!(
        s,
        "\n{:<8} {:<8} {:>5} {:<10} {:>7} {:>10} {:>11} {:>7} {:>12} {:>11} {:>10}",
        "segment",
        "route",
        "index",
        "section",
        "passes",
        "max kN",
        "strain µε",
        "ratio",
        "damage/day",
        "life days",
        "yield m³"
    );
    for (r, x) in v.into_iter().take(n) {
        let _ = writeln!(
            s,
            "{:<8} {:<8} {:>5} {:<10} {:>7} {:>10.0} {:>11.0} {:>7.2} {:>12.3e} {:>11} {:>10}",
            r.def.segment,
            r.def.route,
            r.def.index,
            x.section,
            x.passes,
            x.max_tire_load_kn,
            x.max_subgrade_strain_microstrain,
            x.strain_ratio,
            x.damage_per_day,
            x.remaining_life_days
                .map_or("-".into(), |d| format!("{d:.0}")),
            x.yielded_volume_m3_at_max
                .map_or("-".into(), |v| format!("{v:.2}"))
        );
    }
    s
}

/// The roughness calibration of one truck model (`calibrate::roughness_reference`) on the config's first
/// road section; None without multibody data for the model.
fn build_calibration(config: &Config, cache: &CalibrationCache, name: &str) -> Option<Calibration> {
    let dynamics = config.dynamics.get(name)?;
    let road = config.road_sections.values().next()?;
    let truck = config.truck_models.get(name)?;
    Some(Calibration {
        reference: calibrate::roughness_reference(cache, truck, dynamics, road),
    })
}

haulmon_core::snapshot_fields!(Window {
    samples,
    passes,
    trucks,
    tonnage_t,
    speed_sum,
    dfc_loaded_sum,
    dfc_loaded_n,
    dfc_loaded_max,
    ratio_sum,
    ratio_sq_sum,
    ratio_n,
    rough_events,
    torsion_events,
    span,
    struct_passes,
    peak_load_sum_kn,
    peak_load_max_kn,
    strain_max,
    damage,
    design_strain_max,
});
haulmon_core::snapshot_fields!(Chainage {
    known,
    chainage_m,
    last_ms,
    last_speed_mps,
    loaded,
});
haulmon_core::snapshot_fields!(TopTwo {
    first,
    second,
    samples,
});
haulmon_core::snapshot_fields!(OpenPass {
    segment,
    window,
    model,
    front_tire_kn,
    rear_tire_kn,
});
haulmon_core::snapshot_fields!(Crossing {
    segment,
    route,
    index,
    at_ms,
    priority,
    g_n0_m3,
    g_n0_lower_m3,
    passes,
});

impl SegmentAnalyzer {
    /// The segments' windows and totals and the trucks' passes in progress, for a snapshot. The
    /// calibrations, unit strains and surrogate tables are functions of the config, rebuilt on use;
    /// only which surrogates were started (and at what pressure) is state.
    pub fn save_state(&self, out: &mut Vec<u8>) {
        Snap::save(&self.windows, out);
        Snap::save(&self.last, out);
        Snap::save(&self.open, out);
        Snap::save(&self.chainage, out);
        self.rule.save_state(out);
        Snap::save(&self.fe_pressure_kpa, out);
        // Empty in the daemon, which takes them after each batch; replay takes them at the end.
        Snap::save(&self.crossings, out);
        Snap::save(&self.road, out);
    }

    /// How truck `t`'s samples met the road network.
    pub fn road_match(&self, t: u32) -> RoadMatch {
        self.road[t as usize]
    }

    /// The fleet's road matching, all trucks together.
    pub fn road_total(&self) -> RoadMatch {
        let mut total = RoadMatch::default();
        self.road.iter().for_each(|r| total.add(r));
        total
    }

    pub fn load_state(&mut self, r: &mut Reader<'_>) -> Result<(), SnapError> {
        let (segments, trucks) = (self.map.defs.len(), self.last.len());
        self.windows = load_exactly(r, segments, "segments")?;
        self.last = load_exactly(r, trucks, "segment trucks")?;
        self.open = load_exactly(r, trucks, "segment trucks")?;
        self.chainage = load_exactly(r, trucks, "segment trucks")?;
        self.rule.load_state(r)?;
        let started: BTreeMap<String, f64> = Snap::load(r)?;
        for (section, pressure_kpa) in started {
            self.start_surrogate(&section, pressure_kpa);
        }
        self.crossings = Snap::load(r)?;
        self.road = load_exactly(r, trucks, "segment trucks")?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The packed piece gives the distance of `closest_on_piece` to the bit, inside the gate, and None
    /// outside it: points along, beside and beyond both ends, on the gate's edge, and a piece of zero
    /// length (the segment analysis's outputs must not move with the faster locate).
    #[test]
    fn a_packed_piece_measures_as_closest_on_piece() {
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut uniform = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let gate = 25.0;
        for k in 0..20_000 {
            let a = [1000.0 * uniform(), 1000.0 * uniform()];
            let b = if k % 100 == 0 {
                a
            } else {
                [
                    a[0] + 100.0 * uniform() - 50.0,
                    a[1] + 100.0 * uniform() - 50.0,
                ]
            };
            let piece = Piece {
                a,
                d: [b[0] - a[0], b[1] - a[1]],
                route: 0,
            };
            let mut p = [
                a[0] + 200.0 * uniform() - 75.0,
                a[1] + 200.0 * uniform() - 75.0,
            ];
            if k % 7 == 0 {
                // On the gate's edge, off the start.
                p = [a[0] - gate, a[1]];
            }
            let d = haulmon_core::site::closest_on_piece(p, a, b).1;
            let got = piece.distance_within(p, gate);
            if d <= gate {
                assert_eq!(
                    got.map(f64::to_bits),
                    Some(d.to_bits()),
                    "{p:?} on {a:?}-{b:?}"
                );
            } else {
                assert_eq!(got, None, "{p:?} on {a:?}-{b:?}: {d}");
            }
        }
    }

    /// A pass's peak is its second-largest sample whatever the order (a spike first, last or in the
    /// middle), its only sample on a one-sample pass, and ties count twice.
    #[test]
    fn a_pass_peak_is_its_second_largest_sample() {
        let peak = |v: &[f64]| {
            let mut t = TopTwo::default();
            v.iter().for_each(|&x| t.push(x));
            t.peak()
        };
        assert_eq!(peak(&[]), 0.0);
        assert_eq!(peak(&[700.0]), 700.0);
        assert_eq!(peak(&[9000.0, 700.0, 720.0, 690.0]), 720.0);
        assert_eq!(peak(&[700.0, 720.0, 690.0, 9000.0]), 720.0);
        assert_eq!(peak(&[700.0, 9000.0, 720.0]), 720.0);
        assert_eq!(peak(&[650.0, 700.0]), 650.0);
        assert_eq!(peak(&[800.0, 800.0, 600.0]), 800.0);
    }

    /// A loaded 793C driving a road at rest-like constant strut pressures (those of the multibody full
    /// truck at rated payload) loads the road with the full truck's static tire load: the heavier of a
    /// front tire and a rear dual tire, unsprung weight included. Strut force over the load ratio alone
    /// fell short by that weight (576 kN against 631 kN, -8.7 %).
    #[test]
    fn a_pass_loads_the_road_with_the_multibody_static_tire_load() {
        let mut config = Config::default();
        config.segments.fe_surrogate_loads_kn.clear();
        let fleet = Fleet::from_config(&config);
        let truck = fleet.lookup(b"HT201").unwrap();
        assert_eq!(fleet.model_name_of(truck), "793C");
        let site = network(&[("R0001", [500.0, 0.0])]);
        let mut a = SegmentAnalyzer::new(&config, &site, &fleet);
        let (kpa, tires) = crate::testutil::static_full_truck("793C", 1.0);
        let heaviest = tires.iter().copied().fold(f64::MIN, f64::max);
        let batch: Vec<StrutSample> = (0..40)
            .map(|i| {
                let mut s = crate::testutil::sample(truck, i * 1000);
                s.strut_kpa = kpa;
                s.load_state = haulmon_core::sample::LoadState::Loaded as u8;
                s.payload_t = 218.0;
                s.position_kind = haulmon_core::sample::PositionKind::Grid as u8;
                (s.pos_a, s.pos_b, s.pos_c) = (5.0 + 10.0 * i as f64, 0.0, 0.0);
                s
            })
            .collect();
        let derived: Vec<Derived> = batch
            .iter()
            .map(|s| Derived::of(s, fleet.model_of(truck)))
            .collect();
        a.feed(&batch, &derived, &fleet, &[]);
        a.finish(&|_| true);
        let report = a.report();
        assert!(!report.is_empty());
        for r in &report {
            let st = r.structure.as_ref().expect("a structural evaluation");
            for load in [st.max_tire_load_kn, st.mean_peak_tire_load_kn] {
                assert!(
                    (load - heaviest).abs() < 1e-4 * heaviest,
                    "segment {}: {load} kN against the static {heaviest} kN",
                    r.def.segment
                );
            }
        }
    }

    fn network(roads: &[(&str, [f64; 2])]) -> Site {
        let mut text = String::from("segment_length_m = 50.0\nsection = \"seed\"\n");
        for (id, end) in roads {
            text += &format!(
                "[[roads]]\nid = \"{id}\"\npoints = [[0.0, 0.0, 0.0], [{}, {}, 0.0]]\n",
                end[0], end[1]
            );
        }
        Site::parse(&text, "test").unwrap()
    }

    /// At a junction the roads' end segments meet, and GNSS noise puts a passing truck's sample nearer
    /// another road's end segment now and then: each such hop was a pass there (20-105 % more passes
    /// than traffic on the network test mine's junction segments). The road it is on keeps it within
    /// `switch_margin_m`; along its own road it moves on as before.
    #[test]
    fn noise_at_a_junction_does_not_hop_a_truck_onto_another_road() {
        let site = network(&[("R0001", [500.0, 0.0]), ("R0002", [400.0, 300.0])]);
        let map = SegmentMap::from_site(&site, 25.0);
        let on_a = map.locate(30.0, 0.0).unwrap();
        // 0.2 m from R0002, 2.5 m from R0001.
        let (x, y) = (3.0, 2.5);
        let b = map.locate(x, y).unwrap();
        assert_ne!(map.defs[b].route, map.defs[on_a].route);
        assert_eq!(map.locate_from(x, y, Some(on_a), 8.0), Some(on_a));
        assert_eq!(map.locate_from(x, y, Some(on_a), 0.0), Some(b));
        assert_eq!(map.locate_from(x, y, None, 8.0), Some(b));
        // 50 m along R0002, 30 m from R0001: it has turned.
        assert_eq!(
            map.locate_from(40.0, 30.0, Some(on_a), 8.0),
            map.locate(40.0, 30.0)
        );
        // On along its own road: the next segment, no margin.
        let next = map.locate_from(60.0, 0.0, Some(on_a), 8.0).unwrap();
        assert_eq!(
            (map.defs[next].route.as_str(), map.defs[next].index),
            ("R0001", 1)
        );
    }

    /// Past a junction two roads on diverge 35 degrees apart, a few metres a sample: the nearest of the
    /// two at the first sample past it was noise, and a truck bound for one hopped onto the other for a
    /// sample (17 % more passes than traffic on the network test mine's road from L3). It waits on the
    /// road it leaves until one is the clear choice.
    #[test]
    fn leaving_a_road_at_a_junction_a_truck_waits_for_a_clear_choice() {
        let half = 17.75f64.to_radians();
        let site = network(&[
            ("R0001", [-500.0, 0.0]),
            ("R0002", [500.0 * half.cos(), -500.0 * half.sin()]),
            ("R0003", [500.0 * half.cos(), 500.0 * half.sin()]),
        ]);
        let map = SegmentMap::from_site(&site, 25.0);
        let from_west = map.locate(-30.0, 0.0).unwrap();
        let route = |s: Option<usize>| map.defs[s.unwrap()].route.clone();
        // 10 m past the junction, 1.2 m from R0002 and 5 m from R0003: on R0001 still.
        assert_eq!(route(map.locate(10.0, -2.0)), "R0002");
        assert_eq!(
            map.locate_from(10.0, -2.0, Some(from_west), 8.0),
            Some(from_west)
        );
        // 20 m past it, 0.4 m from R0002 and 12 m from R0003: on R0002.
        assert_eq!(
            route(map.locate_from(20.0, -6.0, Some(from_west), 8.0)),
            "R0002"
        );
        // With no margin, the nearest as before.
        assert_eq!(
            route(map.locate_from(10.0, -2.0, Some(from_west), 0.0)),
            "R0002"
        );
    }

    /// The shipped sample's accepted samples, one stream per truck, each in the truck's own order.
    fn sample_streams(config: &Config) -> Vec<Vec<StrutSample>> {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../replay-data");
        let mut logs: Vec<std::path::PathBuf> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|x| x == "csv"))
            .collect();
        logs.sort();
        let fleet = std::sync::Arc::new(Fleet::from_config(config));
        let schema =
            std::sync::Arc::new(haulmon_ingest::csv::RowSchema::new(config, fleet.clone()));
        let mut merge = haulmon_ingest::LogMerge::open(&logs, schema).unwrap();
        let mut all = Vec::new();
        while merge.next_into(&mut all).unwrap().is_some() {}
        let mut streams = vec![Vec::new(); fleet.len()];
        for s in all {
            streams[s.truck as usize].push(s);
        }
        streams.retain(|s| !s.is_empty());
        streams
    }

    /// The crossings (every field, estimates as bits) and each segment's final work-order estimate of
    /// the analyzers fed `batches` in turn, then finished.
    fn crossings_of(
        config: &Config,
        cache: &CalibrationCache,
        batches: &mut dyn Iterator<Item = Vec<StrutSample>>,
    ) -> (Vec<String>, Vec<String>) {
        let fleet = std::sync::Arc::new(Fleet::from_config(config));
        let site = Site::default_site();
        let mut a =
            crate::analyze::Analyzers::new(config, fleet, &config.mlr.predictors, Some(&site));
        a.segments
            .as_mut()
            .unwrap()
            .set_calibration_cache(cache.clone());
        let mut events = Vec::new();
        let mut crossings = Vec::new();
        let mut seen = |seg: &mut SegmentAnalyzer| {
            for c in seg.take_crossings() {
                crossings.push(format!(
                    "{} {} {} {:x} {:x} {:x} {}",
                    c.segment,
                    c.index,
                    c.at_ms,
                    c.priority.to_bits(),
                    c.g_n0_m3.unwrap().to_bits(),
                    c.g_n0_lower_m3.to_bits(),
                    c.passes
                ));
            }
        };
        for batch in batches {
            a.feed(&batch, &mut events);
            events.clear();
            seen(a.segments.as_mut().unwrap());
        }
        a.finish(&|_| true, &mut events);
        let seg = a.segments.as_mut().unwrap();
        seen(seg);
        assert_eq!(seg.late_passes(), 0, "no truck was late");
        let estimates = seg
            .report()
            .iter()
            .filter_map(|r| {
                let w = r.work_order.as_ref()?;
                Some(format!(
                    "{} {} {:x} {:?} {:?} {:?}",
                    r.def.segment,
                    w.passes,
                    w.g_n0_m3.to_bits(),
                    w.g_n0_lower_m3.map(f64::to_bits),
                    w.g_n0_upper_m3.map(f64::to_bits),
                    w.due_ms
                ))
            })
            .collect();
        (crossings, estimates)
    }

    /// The same trucks' samples give the same work orders however they are cut into batches (replay's
    /// 4,096, the daemon's publishers' batches, one at a time) and however the trucks' samples
    /// interleave (twenty seeded shuffles that keep each truck's own order, cut into batches of random
    /// size): the same segments become due at the same pass ends with the same estimates to the bit,
    /// and every segment ends with the same estimate. With a low opening level and a short window, so
    /// that many segments become due, and some are re-armed and become due again. Before the rule
    /// judged whole passes in the order they ended, each crossing fell on whichever sample tipped a
    /// running mean over the level, and the order of the trucks' samples moved it.
    #[test]
    fn work_orders_do_not_depend_on_batches_or_how_the_trucks_interleave() {
        let mut config = Config::default();
        config.segments.fe_surrogate_loads_kn.clear();
        config.segments.work_order_priority = 0.2;
        config.segments.work_order_min_passes = 10;
        config.segments.work_order_window_passes = 15;
        config.segments.work_order_rearm_fraction = 0.95;
        let dir = tempfile::tempdir().unwrap();
        let cache = CalibrationCache::at(dir.path());
        let streams = sample_streams(&config);
        assert_eq!(streams.len(), 3);
        // Replay's order: by time across the trucks.
        let mut merged: Vec<StrutSample> = streams.iter().flatten().copied().collect();
        merged.sort_by_key(|s| s.time_ms);
        let batched = |n: usize| merged.chunks(n).map(|c| c.to_vec()).collect::<Vec<_>>();
        let (whole, estimates) = crossings_of(&config, &cache, &mut batched(4096).into_iter());
        let segments: BTreeSet<&str> = whole.iter().map(|c| c.split(' ').next().unwrap()).collect();
        assert!(
            whole.len() >= 20 && whole.len() > segments.len(),
            "{} crossings on {} segments: due often, and again after a re-arm",
            whole.len(),
            segments.len()
        );
        assert!(estimates.len() > 90, "{}", estimates.len());
        for n in [1, 97] {
            let got = crossings_of(&config, &cache, &mut batched(n).into_iter());
            assert_eq!(got.0, whole, "batches of {n}");
            assert_eq!(got.1, estimates, "batches of {n}");
        }
        for seed in 1..=20u64 {
            let mut state = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
            let mut next = move |n: usize| {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                (state % n as u64) as usize
            };
            let mut at = vec![0; streams.len()];
            let mut shuffled = Vec::with_capacity(merged.len());
            while shuffled.len() < merged.len() {
                let left: Vec<usize> = (0..streams.len())
                    .filter(|&t| at[t] < streams[t].len())
                    .collect();
                let t = left[next(left.len())];
                shuffled.push(streams[t][at[t]]);
                at[t] += 1;
            }
            let mut batches = Vec::new();
            let mut rest = &shuffled[..];
            while !rest.is_empty() {
                let n = (1 + next(600)).min(rest.len());
                batches.push(rest[..n].to_vec());
                rest = &rest[n..];
            }
            let got = crossings_of(&config, &cache, &mut batches.into_iter());
            assert_eq!(got.0, whole, "interleaving {seed}");
            assert_eq!(got.1, estimates, "interleaving {seed}");
        }
    }

    #[test]
    fn a_network_learned_again_appends_segments_and_refuses_a_renumbering() {
        let config = Config::default();
        let fleet = Fleet::from_config(&config);
        let first = network(&[("R0001", [500.0, 0.0])]);
        let mut a = SegmentAnalyzer::new(&config, &first, &fleet);
        assert_eq!(a.map.defs.len(), 10);
        // A new road: its segments come after, the first road's keep their indices.
        let more = network(&[("R0001", [500.0, 0.0]), ("R0002", [0.0, 300.0])]);
        a.update_site(&more).unwrap();
        let defs = &a.map.defs;
        assert_eq!(
            (defs.len(), a.rule.segments(), a.windows.len()),
            (16, 16, 16)
        );
        assert_eq!(defs[9].road.as_deref(), Some("R0001"));
        assert_eq!(defs[10].road.as_deref(), Some("R0002"));
        assert_eq!(a.map.locate(1.0, 270.0), Some(15));
        // A file in another order would move history to other segments: refused.
        let reordered = network(&[("R0002", [0.0, 300.0]), ("R0001", [500.0, 0.0])]);
        assert!(a.update_site(&reordered).is_err());
        // Retired, a road keeps its segments and matches no sample.
        let mut retired = more.clone();
        retired.roads[1].retired = true;
        a.update_site(&retired).unwrap();
        assert!(a.map.defs[10].retired && a.map.defs.len() == 16);
        assert_eq!(a.map.locate(1.0, 270.0), None);
    }
}
