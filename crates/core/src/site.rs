//! A mine's haul-road network and the synthetic generator's knobs (config/site.toml).
//!
//! Two kinds of roads define the segments: `[[routes]]`, a truck's cycle from loading point to dump as
//! one polyline (the synthetic generator drives them), and `[[roads]]`, a road network's edges between
//! junctions with stable ids (what `haulmon site learn` writes from the trucks' positions, docs/ROADS.md).
//! The generator's knobs default to the built-in site's, so a learned file holds only its network.

use std::sync::OnceLock;

use serde::{Deserialize, Serialize};

pub const DEFAULT_SITE_TOML: &str = include_str!("../../../config/site.toml");

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Site {
    pub segment_length_m: f64,
    #[serde(default = "defaults::hours_per_day")]
    pub hours_per_day: f64,
    pub section: String,
    /// Standard deviation of the generator's position noise (per axis, m).
    #[serde(default = "defaults::gps_noise_m")]
    pub gps_noise_m: f64,
    #[serde(default = "defaults::roughness")]
    pub roughness: Roughness,
    #[serde(default = "defaults::payload")]
    pub payload: Payload,
    #[serde(default = "defaults::speed")]
    pub speed: Speed,
    #[serde(default = "defaults::faults")]
    pub faults: Faults,
    #[serde(default = "defaults::truck_faults")]
    pub truck_faults: TruckFaults,
    #[serde(default)]
    pub routes: Vec<RouteSpec>,
    #[serde(default)]
    pub roads: Vec<RoadSpec>,
    #[serde(default)]
    pub nodes: Vec<NodeSpec>,
    #[serde(default)]
    pub areas: Vec<AreaSpec>,
    /// Where the logs give latitude and longitude: the point of the local east-north plane their
    /// positions are taken to (metres, as the roads' points are); `haulmon site learn` sets it from the
    /// first geodetic sample. Absent: positions are mine-grid x and y.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub geodetic_origin: Option<crate::geodesy::GeodeticOrigin>,
    /// Where positions are mine-grid x and y: how the grid lies on the Earth, so that the GeoJSON files
    /// are in longitude and latitude (RFC 7946) and a `*.grid.geojson` beside each keeps the grid
    /// (docs/ROADS.md, "Projection"). Absent: the GeoJSON files are on the grid.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub projection: Option<crate::geodesy::GridProjection>,
}

/// Defaults of the keys a site file may leave out: the built-in site's values.
mod defaults {
    use super::*;

    fn builtin() -> &'static Site {
        Site::builtin()
    }
    pub fn hours_per_day() -> f64 {
        builtin().hours_per_day
    }
    /// The generator's default position noise, a typical autonomous GNSS fix on a haul truck (m).
    pub fn gps_noise_m() -> f64 {
        3.0
    }
    pub fn roughness() -> Roughness {
        builtin().roughness.clone()
    }
    pub fn payload() -> Payload {
        builtin().payload.clone()
    }
    pub fn speed() -> Speed {
        builtin().speed.clone()
    }
    pub fn faults() -> Faults {
        builtin().faults.clone()
    }
    pub fn truck_faults() -> TruckFaults {
        builtin().truck_faults.clone()
    }
    pub fn neglected_share() -> f64 {
        builtin().roughness.neglected_share
    }
    pub fn neglected_g_n0_m3() -> f64 {
        builtin().roughness.neglected_g_n0_m3
    }
    pub fn neglected_until_h() -> f64 {
        builtin().roughness.neglected_until_h
    }
    pub fn truck_fault_share() -> f64 {
        builtin().truck_faults.share
    }
    pub fn offset_kpa_min() -> f64 {
        builtin().truck_faults.offset_kpa_min
    }
    pub fn offset_kpa_max() -> f64 {
        builtin().truck_faults.offset_kpa_max
    }
    pub fn onset_day_max() -> u32 {
        builtin().truck_faults.onset_day_max
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Roughness {
    pub graded_g_n0_m3: f64,
    pub doubling_passes: f64,
    pub max_g_n0_m3: f64,
    pub grading_interval_h: f64,
    pub late_share: f64,
    pub late_factor: f64,
    /// Share of segments (at least one when above 0) left rough on purpose: they start the run at
    /// `neglected_g_n0_m3` and miss every grading before `neglected_until_h` hours from the start.
    #[serde(default = "defaults::neglected_share")]
    pub neglected_share: f64,
    #[serde(default = "defaults::neglected_g_n0_m3")]
    pub neglected_g_n0_m3: f64,
    #[serde(default = "defaults::neglected_until_h")]
    pub neglected_until_h: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Payload {
    pub mean_fraction: f64,
    pub sd_fraction: f64,
    pub overloader_share: f64,
    pub overload_mean_fraction: f64,
    pub imbalanced_share: f64,
    pub imbalance_left_m: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Speed {
    pub loaded_kmh: f64,
    pub empty_kmh: f64,
    pub grade_slowdown_kmh: f64,
    pub sd_kmh: f64,
    pub loaded_descent_kmh: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Faults {
    pub stuck_per_truck_day: f64,
    pub dropout_per_truck_day: f64,
    pub clock_jump_per_truck_day: f64,
    pub spike_per_sample: f64,
}

/// Truck faults of the generator: strut charge faults, a static offset on one strut of a `share` of the
/// trucks, from a day in [0, `onset_day_max`] to the end of the run (docs/SYNTH.md).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TruckFaults {
    #[serde(default = "defaults::truck_fault_share")]
    pub share: f64,
    /// Size of the offset, kPa (its sign is drawn: + over-charged, - under-charged).
    #[serde(default = "defaults::offset_kpa_min")]
    pub offset_kpa_min: f64,
    #[serde(default = "defaults::offset_kpa_max")]
    pub offset_kpa_max: f64,
    #[serde(default = "defaults::onset_day_max")]
    pub onset_day_max: u32,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RouteSpec {
    pub name: String,
    #[serde(default)]
    pub section: Option<String>,
    pub points: Vec<[f64; 3]>,
    /// First day (from 0) the generator sends trucks on this route; absent: from the start.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub open_day: Option<u32>,
    /// First day the route is closed (no more trucks); absent: never.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub close_day: Option<u32>,
}

impl RouteSpec {
    /// Whether the generator sends trucks on this route on `day` (from 0).
    pub fn open_on(&self, day: u32) -> bool {
        self.open_day.is_none_or(|d| day >= d) && self.close_day.is_none_or(|d| day < d)
    }
}

/// An edge of the road network: a centre line between two nodes, with an id that stays the same when the
/// network is learned again (docs/ROADS.md).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoadSpec {
    /// Stable id (`R0001`, ...), never reused; work orders and segment history follow it.
    pub id: String,
    /// A name for people (default: the id); kept when the network is learned again.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Road section (a `[road_sections]` name); absent: the site's `section`. Kept when learned again.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub section: Option<String>,
    #[serde(default)]
    pub kind: RoadKind,
    /// A pinned road keeps its centre line, name and section whatever learning finds.
    #[serde(default)]
    pub pinned: bool,
    /// A retired road keeps its segments (their history) but matches no sample.
    #[serde(default)]
    pub retired: bool,
    /// Number of segments, fixed when the road was first learned so that segment ids stay put when its
    /// centre line is refined; absent: length / `segment_length_m`, rounded up.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub segments: Option<usize>,
    /// Node ids of the two ends (informational; learning recomputes them).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub from: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub to: Option<String>,
    /// Log time of the traces that first showed the road, and of its retirement (RFC 3339, informational).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub first_seen: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub retired_at: Option<String>,
    pub points: Vec<[f64; 3]>,
}

impl RoadSpec {
    pub fn display_name(&self) -> &str {
        self.name.as_deref().unwrap_or(&self.id)
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RoadKind {
    /// A haul road on the level (mean grade under 4 %).
    #[default]
    Haul,
    /// A ramp: mean grade of 4 % or more end to end.
    Ramp,
}

impl RoadKind {
    pub fn as_str(self) -> &'static str {
        match self {
            RoadKind::Haul => "haul",
            RoadKind::Ramp => "ramp",
        }
    }
}

/// A node of the road network: where roads meet, or a road's open end.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NodeSpec {
    pub id: String,
    pub kind: NodeKind,
    pub point: [f64; 3],
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NodeKind {
    /// Three or more road ends, or a road end on another road.
    Junction,
    /// One road end (a dead end, or the edge of a loading or dump area).
    End,
}

/// A loading or dump area: where the trucks' payload state flips.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AreaSpec {
    pub id: String,
    pub kind: AreaKind,
    pub centre: [f64; 3],
    pub radius_m: f64,
    /// Payload flips seen there when learned (informational).
    #[serde(default)]
    pub events: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AreaKind {
    Loading,
    Dump,
}

impl AreaKind {
    pub fn as_str(self) -> &'static str {
        match self {
            AreaKind::Loading => "loading",
            AreaKind::Dump => "dump",
        }
    }
}

/// A site file that cannot be used, naming the file (or "built-in default") and the problem.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("site {origin}: {message}")]
pub struct SiteError {
    pub origin: String,
    pub message: String,
}

/// A problem with a site's values (wrapped into a [`SiteError`] with the file's name).
#[derive(Debug)]
struct SiteProblem(String);

impl Site {
    /// How the site's plane lies on the Earth, for its GeoJSON files.
    pub fn georef(&self) -> crate::geodesy::Georef<'_> {
        crate::geodesy::Georef::of(self.geodetic_origin.as_ref(), self.projection.as_ref())
    }

    pub fn parse(text: &str, origin: &str) -> Result<Site, SiteError> {
        let bad = |message: String| SiteError {
            origin: origin.to_string(),
            message,
        };
        let site: Site =
            toml::from_str(text).map_err(|e| bad(e.to_string().trim_end().replace('\n', " ")))?;
        site.check()
            .map_err(|p| bad(crate::text::short_numbers(&p.0)))?;
        Ok(site)
    }

    /// The built-in site, parsed once. The built-in file sets every key, so parsing it never calls the
    /// serde defaults that read from it.
    pub fn builtin() -> &'static Site {
        static SITE: OnceLock<Site> = OnceLock::new();
        SITE.get_or_init(Site::default_site)
    }

    pub fn default_site() -> Site {
        Site::parse(DEFAULT_SITE_TOML, "built-in default")
            .expect("the built-in site is valid (unit test)")
    }

    /// The first problem with the values, as the message of a [`SiteError`].
    fn check(&self) -> Result<(), SiteProblem> {
        let positive = [
            ("segment_length_m", self.segment_length_m),
            ("roughness.graded_g_n0_m3", self.roughness.graded_g_n0_m3),
            ("roughness.doubling_passes", self.roughness.doubling_passes),
            ("roughness.max_g_n0_m3", self.roughness.max_g_n0_m3),
            (
                "roughness.grading_interval_h",
                self.roughness.grading_interval_h,
            ),
            ("roughness.late_factor", self.roughness.late_factor),
            ("payload.mean_fraction", self.payload.mean_fraction),
            ("speed.loaded_kmh", self.speed.loaded_kmh),
            ("speed.empty_kmh", self.speed.empty_kmh),
            ("speed.loaded_descent_kmh", self.speed.loaded_descent_kmh),
        ];
        for (k, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(SiteProblem(format!(
                    "`{k}` must be a positive number, got {v}"
                )));
            }
        }
        if !(self.hours_per_day > 0.0 && self.hours_per_day <= 24.0) {
            return Err(SiteProblem("`hours_per_day` must be in (0, 24]".into()));
        }
        for (k, v) in [
            ("roughness.late_share", self.roughness.late_share),
            ("payload.overloader_share", self.payload.overloader_share),
            ("payload.imbalanced_share", self.payload.imbalanced_share),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(SiteProblem(format!(
                    "`{k}` must be a share between 0 and 1"
                )));
            }
        }
        if !(self.gps_noise_m.is_finite() && self.gps_noise_m >= 0.0) {
            return Err(SiteProblem(
                "`gps_noise_m` must be zero or a positive number".into(),
            ));
        }
        if let Some(o) = self.geodetic_origin.filter(|o| !o.is_valid()) {
            return Err(SiteProblem(format!(
                "`geodetic_origin` must be a latitude in [-90, 90] and a longitude in [-180, 180] \
                 (degrees), got {}, {}",
                o.lat_deg, o.lon_deg
            )));
        }
        if let Some(p) = &self.projection {
            if self.geodetic_origin.is_some() {
                return Err(SiteProblem(
                    "`[projection]` is for mine-grid positions; a site with `geodetic_origin` (latitude \
                     and longitude logs) has its GeoJSON in longitude and latitude already"
                        .into(),
                ));
            }
            if let Some(why) = p.problem() {
                return Err(SiteProblem(format!("[projection]: {why}")));
            }
            // The grid's tie to the Earth holds over a mine (to a centimetre within 30 km), not over a
            // continent: a point far from the grid point is a typing error (UTM coordinates given for
            // the grid point of a local grid, found from outside: latitudes of -401° came out).
            let points = self
                .routes
                .iter()
                .flat_map(|r| {
                    r.points
                        .iter()
                        .map(move |q| (format!("route `{}`", r.name), q))
                })
                .chain(self.roads.iter().flat_map(|r| {
                    r.points
                        .iter()
                        .map(move |q| (format!("road `{}`", r.id), q))
                }))
                .chain(
                    self.nodes
                        .iter()
                        .map(|n| (format!("node `{}`", n.id), &n.point)),
                )
                .chain(
                    self.areas
                        .iter()
                        .map(|a| (format!("area `{}`", a.id), &a.centre)),
                );
            for (what, q) in points {
                let d = (q[0] - p.east_m).hypot(q[1] - p.north_m);
                if !(d <= crate::geodesy::MAX_PROJECTED_DISTANCE_M) {
                    return Err(SiteProblem(format!(
                        "[projection]: {what} has a point {:.0} km from the grid point ({}, {}); a \
                         mine grid's points lie within {:.0} km of it",
                        d / 1000.0,
                        p.east_m,
                        p.north_m,
                        crate::geodesy::MAX_PROJECTED_DISTANCE_M / 1000.0
                    )));
                }
            }
        }
        if self.routes.is_empty() && self.roads.is_empty() {
            return Err(SiteProblem(
                "at least one [[routes]] or [[roads]] entry is needed".into(),
            ));
        }
        let finite = |p: &[f64; 3]| p[0].is_finite() && p[1].is_finite() && p[2].is_finite();
        // A learned network's height is `nan` where the logs gave none (no z column, or lat/lon).
        let placed = |p: &[f64; 3]| p[0].is_finite() && p[1].is_finite() && !p[2].is_infinite();
        for r in &self.routes {
            if r.points.len() < 2 {
                return Err(SiteProblem(format!(
                    "route `{}` needs at least two points",
                    r.name
                )));
            }
            if !r.points.iter().all(finite) {
                return Err(SiteProblem(format!(
                    "route `{}` has a point that is not a finite number",
                    r.name
                )));
            }
        }
        let mut ids = std::collections::BTreeSet::new();
        for r in &self.roads {
            if !ids.insert(r.id.as_str()) {
                return Err(SiteProblem(format!(
                    "road id `{}` is used twice (ids are unique)",
                    r.id
                )));
            }
            if r.points.len() < 2 || !r.points.iter().all(placed) {
                return Err(SiteProblem(format!(
                    "road `{}` needs at least two points of finite numbers (a height may be `nan`)",
                    r.id
                )));
            }
            if r.segments == Some(0) {
                return Err(SiteProblem(format!(
                    "road `{}`: `segments` must be at least 1",
                    r.id
                )));
            }
        }
        for a in &self.areas {
            if !(a.radius_m.is_finite() && a.radius_m > 0.0 && placed(&a.centre)) {
                return Err(SiteProblem(format!(
                    "area `{}` needs a finite centre (its height may be `nan`) and a positive `radius_m`",
                    a.id
                )));
            }
        }
        // Every segment has its analyzer state and report: a site of millions (a point typed 1e9 m
        // out, a segment length of a millimetre) took replay past 17 GB before its first sample (found
        // from outside).
        let cut = |points: &[[f64; 3]]| (polyline_length_m(points) / self.segment_length_m).ceil();
        let segments: f64 = self
            .routes
            .iter()
            .map(|r| cut(&r.points).max(1.0))
            .sum::<f64>()
            + self
                .roads
                .iter()
                .map(|r| {
                    r.segments
                        .map_or_else(|| cut(&r.points).max(1.0), |n| n as f64)
                })
                .sum::<f64>();
        if !(segments <= MAX_SEGMENTS as f64) {
            return Err(SiteProblem(format!(
                "the routes and roads cut into {segments:.0} segments of `segment_length_m` = {} m; \
                 a site has at most {MAX_SEGMENTS} (a point far off the others, or a segment length \
                 in the wrong unit?)",
                self.segment_length_m
            )));
        }
        // The roads of one mine lie within some tens of kilometres: a point typed 1e9 m out (with the
        // segment count given, so that it cuts into few) spread the segment index over the continent
        // and replay aborted asking for 6.7 GB (found from outside on #37).
        let points = self
            .routes
            .iter()
            .flat_map(|r| r.points.iter())
            .chain(self.roads.iter().flat_map(|r| r.points.iter()));
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for p in points {
            for i in 0..2 {
                lo[i] = lo[i].min(p[i]);
                hi[i] = hi[i].max(p[i]);
            }
        }
        if (0..2).any(|i| hi[i] - lo[i] > MAX_EXTENT_M) {
            return Err(SiteProblem(format!(
                "the routes and roads spread over {:.0} m east-west and {:.0} m north-south; a site \
                 spans at most {MAX_EXTENT_M:.0} m each way (a point typed far off the others?)",
                hi[0] - lo[0],
                hi[1] - lo[1]
            )));
        }
        Ok(())
    }
}

/// The widest a site's routes and roads may spread, east-west and north-south, m: the largest mines
/// and their haul roads between pits fit in a tenth of it.
pub const MAX_EXTENT_M: f64 = 200_000.0;

/// The most segments a site may cut into: 5,000 km of road at 50 m, a hundred mines' worth.
pub const MAX_SEGMENTS: usize = 100_000;

/// A route resolved into segments of about `segment_length_m`.
#[derive(Debug, Clone)]
pub struct Route {
    pub name: String,
    pub section: String,
    pub points: Vec<[f64; 3]>,
    /// Cumulative distance along the route at each point, m.
    pub chainage: Vec<f64>,
    /// Global index of this route's first segment.
    pub first_segment: usize,
    pub segments: usize,
    pub segment_length_m: f64,
}

/// The point of the straight piece a–b nearest to `p`, and its distance (mine grid, m).
pub fn closest_on_piece(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> ([f64; 2], f64) {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (ex, ey) = (p[0] - a[0] - t * dx, p[1] - a[1] - t * dy);
    ([p[0] - ex, p[1] - ey], (ex.powi(2) + ey.powi(2)).sqrt())
}

/// Horizontal length of a polyline, m.
pub fn polyline_length_m(points: &[[f64; 3]]) -> f64 {
    points
        .windows(2)
        .map(|w| ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt())
        .sum()
}

impl Route {
    pub fn new(
        spec: &RouteSpec,
        default_section: &str,
        segment_length_m: f64,
        first_segment: usize,
    ) -> Route {
        let section = spec.section.as_deref().unwrap_or(default_section);
        Route::cut(&spec.name, section, &spec.points, first_segment, |length| {
            ((length / segment_length_m).ceil() as usize).max(1)
        })
    }

    /// A road of the network as a route: its fixed segment count, or its length in segments.
    pub fn from_road(
        spec: &RoadSpec,
        default_section: &str,
        segment_length_m: f64,
        first_segment: usize,
    ) -> Route {
        let section = spec.section.as_deref().unwrap_or(default_section);
        Route::cut(
            spec.display_name(),
            section,
            &spec.points,
            first_segment,
            |length| {
                spec.segments
                    .unwrap_or(((length / segment_length_m).ceil() as usize).max(1))
            },
        )
    }

    fn cut(
        name: &str,
        section: &str,
        points: &[[f64; 3]],
        first_segment: usize,
        segments: impl Fn(f64) -> usize,
    ) -> Route {
        let mut chainage = vec![0.0];
        for w in points.windows(2) {
            let d = ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt();
            chainage.push(chainage.last().unwrap() + d);
        }
        let length = *chainage.last().unwrap();
        let segments = segments(length).max(1);
        Route {
            name: name.to_string(),
            section: section.to_string(),
            points: points.to_vec(),
            chainage,
            first_segment,
            segments,
            segment_length_m: length / segments as f64,
        }
    }

    pub fn length_m(&self) -> f64 {
        *self.chainage.last().unwrap()
    }

    /// Position and grade (dz/ds) at distance `s` from the loading point.
    pub fn at(&self, s: f64) -> ([f64; 3], f64) {
        let s = s.clamp(0.0, self.length_m());
        let i = self
            .chainage
            .partition_point(|&c| c <= s)
            .clamp(1, self.points.len() - 1);
        let (a, b) = (self.points[i - 1], self.points[i]);
        let len = self.chainage[i] - self.chainage[i - 1];
        let f = if len > 0.0 {
            (s - self.chainage[i - 1]) / len
        } else {
            0.0
        };
        let p = [
            a[0] + f * (b[0] - a[0]),
            a[1] + f * (b[1] - a[1]),
            a[2] + f * (b[2] - a[2]),
        ];
        (p, if len > 0.0 { (b[2] - a[2]) / len } else { 0.0 })
    }

    /// Global segment index at distance `s`.
    pub fn segment_at(&self, s: f64) -> usize {
        let k = ((s / self.segment_length_m).floor() as usize).min(self.segments - 1);
        self.first_segment + k
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_site_parses_and_routes_split_into_segments() {
        let s = Site::default_site();
        let r = Route::new(&s.routes[0], &s.section, s.segment_length_m, 0);
        assert!(r.segments > 40);
        assert!((r.segment_length_m - 50.0).abs() < 1.0);
        assert_eq!(r.segment_at(0.0), 0);
        assert_eq!(r.segment_at(r.length_m()), r.segments - 1);
        let (p, grade) = r.at(r.chainage[1] + 10.0);
        assert!(grade > 0.05 && p[2] > 1420.0, "ramp grade {grade}");
    }

    #[test]
    fn bad_site_names_the_key() {
        let e = Site::parse(
            &DEFAULT_SITE_TOML.replace("segment_length_m = 50.0", "segment_length_m = -1.0"),
            "t",
        )
        .unwrap_err();
        assert!(e.to_string().contains("segment_length_m"), "{e}");
    }
}
