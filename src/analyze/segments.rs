//! Haul-road segments: samples mapped to fixed-length segments of the site's routes, per-segment and
//! per-window aggregates, and a roughness estimate from the measured dynamic strut pressures.
//!
//! Roughness: the trucks' suspension response is linear in the road input, so the mean square dynamic
//! strut pressure is proportional to the road's G(n0). The multibody full truck driven over a class D
//! reference road (the response library of `models::mbd::response`) gives that mean square per truck model,
//! load state and speed band; a sample's ratio r = Σ dynamic² / reference is an estimate of G / G_D, and a
//! segment's G(n0) estimate is G_D x mean(r) with a standard error from the spread of r over its passes.

use std::collections::BTreeSet;

use serde::Serialize;

use super::event::{Event, EventKind};
use super::Derived;
use crate::config::Config;
use crate::fleet::Fleet;
use crate::models::mbd::response::{self, ReferenceMeanSquares};
use crate::models::mbd::trucks::{build, Loading, TruckKind};
use crate::models::road_profile::RoadClass;
use crate::sample::{PositionKind, StrutSample};
use crate::synth::site::{Route, Site};

#[derive(Debug, Clone, Serialize)]
pub struct SegmentDef {
    pub segment: usize,
    pub route: String,
    pub index: usize,
    pub start: [f64; 2],
    pub end: [f64; 2],
    pub length_m: f64,
}

/// Segments and a dense grid index over them for fast nearest-segment lookups (one cell list per
/// `cell_m` square over the routes' bounding box).
pub struct SegmentMap {
    pub defs: Vec<SegmentDef>,
    cells: Vec<Vec<usize>>,
    origin: [f64; 2],
    nx: usize,
    ny: usize,
    cell_m: f64,
    gate_m: f64,
}

fn dist_to_segment(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    ((p[0] - a[0] - t * dx).powi(2) + (p[1] - a[1] - t * dy).powi(2)).sqrt()
}

impl SegmentMap {
    pub fn from_site(site: &Site, gate_m: f64) -> SegmentMap {
        let mut defs = Vec::new();
        let mut first = 0;
        for spec in &site.routes {
            let r = Route::new(spec, &site.section, site.segment_length_m, first);
            for k in 0..r.segments {
                let (a, _) = r.at(k as f64 * r.segment_length_m);
                let (b, _) = r.at((k + 1) as f64 * r.segment_length_m);
                defs.push(SegmentDef {
                    segment: first + k,
                    route: r.name.clone(),
                    index: k,
                    start: [a[0], a[1]],
                    end: [b[0], b[1]],
                    length_m: r.segment_length_m,
                });
            }
            first += r.segments;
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
        let nx = (((hi[0] - lo[0]) / cell_m).ceil() as usize).max(1);
        let ny = (((hi[1] - lo[1]) / cell_m).ceil() as usize).max(1);
        let mut cells = vec![Vec::new(); nx * ny];
        for d in &defs {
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
        SegmentMap {
            defs,
            cells,
            origin: lo,
            nx,
            ny,
            cell_m,
            gate_m,
        }
    }

    /// The nearest segment within the distance gate.
    pub fn locate(&self, x: f64, y: f64) -> Option<usize> {
        let (fx, fy) = (
            (x - self.origin[0]) / self.cell_m,
            (y - self.origin[1]) / self.cell_m,
        );
        if !(fx >= 0.0 && fy >= 0.0) || fx as usize >= self.nx || fy as usize >= self.ny {
            return None;
        }
        self.cells[fy as usize * self.nx + fx as usize]
            .iter()
            .map(|&s| {
                (
                    s,
                    dist_to_segment([x, y], self.defs[s].start, self.defs[s].end),
                )
            })
            .filter(|(_, d)| *d <= self.gate_m)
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

pub struct SegmentAnalyzer {
    map: SegmentMap,
    window_ms: i64,
    grading_g: f64,
    /// [segment] -> (window index, aggregates), in window order (samples arrive in time order per truck
    /// and nearly so across trucks; an out-of-order window is found by search).
    windows: Vec<Vec<(i64, Window)>>,
    /// Per truck: (segment, time) of the last mapped sample, to count passes.
    last: Vec<Option<(usize, i64)>>,
    /// Per truck model: the calibration, built on first use.
    calibration: Vec<Option<Option<Calibration>>>,
    config: Config,
}

#[derive(Debug, Clone, Serialize)]
pub struct SegmentWindowReport {
    pub window_start_ms: i64,
    pub passes: u64,
    pub g_n0_est_m3: Option<f64>,
    pub iso_class: Option<String>,
}

#[derive(Debug, Clone, Serialize)]
pub struct SegmentReport {
    #[serde(flatten)]
    pub def: SegmentDef,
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
        let n = map.defs.len();
        SegmentAnalyzer {
            map,
            window_ms: (s.window_h * 3_600_000.0) as i64,
            grading_g: s.grading_g_n0_m3,
            windows: vec![Vec::new(); n],
            last: vec![None; fleet.len()],
            calibration: (0..fleet.models.len()).map(|_| None).collect(),
            config: config.clone(),
        }
    }

    fn calibration(&mut self, fleet: &Fleet, model: usize) -> Option<&Calibration> {
        if self.calibration[model].is_none() {
            let config = &self.config;
            let name = &fleet.model_names[model];
            let built = (|| {
                let d = config.dynamics.get(name)?;
                let section = config.road_sections.keys().next()?;
                // A fixed reference road (seed 1): calibration must not depend on the data.
                let lib = response::library_for(config, name, section, 1).ok()?;
                let truck = &config.truck_models[name];
                let road = &config.road_sections[section];
                let m = build(
                    TruckKind::Full,
                    truck,
                    d,
                    road,
                    &Loading {
                        payload_fraction: 1.0,
                        cg_forward_m: 0.0,
                        cg_left_m: 0.0,
                    },
                );
                let a = &m.strut_areas_m2;
                Some(Calibration {
                    reference: ReferenceMeanSquares::new(&lib, &[a[0], a[1], a[2], a[3]]),
                })
            })();
            self.calibration[model] = Some(built);
        }
        self.calibration[model].as_ref().and_then(|c| c.as_ref())
    }

    pub fn feed(&mut self, batch: &[StrutSample], derived: &[Derived], fleet: &Fleet) {
        for (s, d) in batch.iter().zip(derived) {
            if s.position_kind != PositionKind::Grid as u8 {
                continue;
            }
            let Some(seg) = self.map.locate(s.pos_a, s.pos_b) else {
                continue;
            };
            let t = s.truck as usize;
            let new_pass =
                !matches!(self.last[t], Some((prev, at)) if prev == seg && s.time_ms - at < 60_000);
            self.last[t] = Some((seg, s.time_ms));
            let kmh = s.speed_mps as f64 * 3.6;
            let model = fleet.truck_model[t];
            let ratio = if d.dynamic_kpa[0].is_nan() || kmh < 5.0 {
                None
            } else {
                let rated = fleet.model_of(s.truck).rated_payload_t;
                let p = s.payload_t as f64 / rated;
                let loaded = s.load() == crate::sample::LoadState::Loaded;
                self.calibration(fleet, model).map(|c| {
                    let reference = c.reference.at(kmh, loaded, p);
                    let measured: f64 = d.dynamic_kpa.iter().map(|v| (*v as f64).powi(2)).sum();
                    measured / reference.max(1e-9)
                })
            };
            let w = window_mut(&mut self.windows[seg], s.time_ms.div_euclid(self.window_ms));
            w.samples += 1;
            w.speed_sum += kmh;
            if new_pass {
                w.passes += 1;
                w.trucks.insert(s.truck);
                if s.load() == crate::sample::LoadState::Loaded {
                    w.tonnage_t += s.payload_t as f64;
                }
            }
            if s.load() == crate::sample::LoadState::Loaded {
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
        }
    }

    /// Count an event against the segment where it happened.
    pub fn on_event(&mut self, e: &Event) {
        let crate::sample::Position::Grid { x_m, y_m, .. } = e.position else {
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

    pub fn report(&self) -> Vec<SegmentReport> {
        let g_ref = response::reference_g();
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
                SegmentReport {
                    def: def.clone(),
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
                    windows: windows
                        .iter()
                        .map(|(k, w)| {
                            let (g, _) = w.roughness(g_ref);
                            SegmentWindowReport {
                                window_start_ms: k * self.window_ms,
                                passes: w.passes,
                                g_n0_est_m3: g,
                                iso_class: g.map(|g| RoadClass::classify(g).letter()),
                            }
                        })
                        .collect(),
                }
            })
            .collect()
    }
}

/// The segments as GeoJSON (mine-grid coordinates, not WGS84: a `crs`-less local plane).
pub fn geojson(reports: &[SegmentReport]) -> serde_json::Value {
    let features: Vec<serde_json::Value> = reports
        .iter()
        .map(|r| {
            serde_json::json!({
                "type": "Feature",
                "geometry": {"type": "LineString", "coordinates": [r.def.start, r.def.end]},
                "properties": {
                    "segment": r.def.segment, "route": r.def.route, "index": r.def.index,
                    "passes": r.passes, "g_n0_est_m3": r.g_n0_est_m3, "iso_class": r.iso_class,
                    "rough_road_events": r.rough_road_events, "grading_priority": r.grading_priority,
                }
            })
        })
        .collect();
    serde_json::json!({"type": "FeatureCollection", "features": features})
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
