//! Latitude and longitude in metres: a local east-north plane around a site's origin, so that logs with
//! geodetic positions get the same road geometry (learning, matching, 50 m segments) as mine-grid ones.
//!
//! The plane is the local tangent plane (east, north, up) of the WGS84 ellipsoid at the origin: a point on
//! the ellipsoid is taken to Earth-centred coordinates and rotated into the origin's frame, and the up
//! component is dropped. Horizontal distances are exact at the origin and shrink by about d³/(6R²) at a
//! distance d (4 mm at 10 km), far below GPS noise over a mine; heights do not enter (the logs' latitude
//! and longitude come without one, and a pit's relief moves the point by its height times the angle off
//! the vertical, under a millimetre for 300 m of relief at 10 km). Checked against PROJ's `topocentric`
//! conversion (pyproj 3.7.2) in the tests.

use serde::{Deserialize, Serialize};

/// WGS84 semi-major axis, m, and first eccentricity squared.
const A_M: f64 = 6_378_137.0;
const E2: f64 = 6.694_379_990_141_33e-3;

/// The point a site's local plane is centred on. Written in the site file as `[geodetic_origin]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GeodeticOrigin {
    pub lat_deg: f64,
    pub lon_deg: f64,
}

/// Earth-centred, Earth-fixed coordinates of a point on the ellipsoid, m.
fn ecef(lat_deg: f64, lon_deg: f64) -> [f64; 3] {
    let (sl, cl) = lat_deg.to_radians().sin_cos();
    let (so, co) = lon_deg.to_radians().sin_cos();
    let n = A_M / (1.0 - E2 * sl * sl).sqrt();
    [n * cl * co, n * cl * so, n * (1.0 - E2) * sl]
}

impl GeodeticOrigin {
    /// An origin near `lat_deg`, `lon_deg`, rounded to a thousandth of a degree (about 100 m), so that
    /// a learned site file shows a readable one and the same logs always give the same.
    pub fn near(lat_deg: f64, lon_deg: f64) -> GeodeticOrigin {
        let round = |v: f64| (v * 1000.0).round() / 1000.0;
        GeodeticOrigin {
            lat_deg: round(lat_deg),
            lon_deg: round(lon_deg),
        }
    }

    /// Whether it is a latitude and longitude at all.
    pub fn is_valid(&self) -> bool {
        self.lat_deg.is_finite()
            && self.lon_deg.is_finite()
            && (-90.0..=90.0).contains(&self.lat_deg)
            && (-180.0..=180.0).contains(&self.lon_deg)
    }

    /// East and north of the origin, m ([`LocalPlane::to_local`]; build the plane once where many
    /// points are taken to it).
    pub fn to_local(&self, lat_deg: f64, lon_deg: f64) -> [f64; 2] {
        LocalPlane::new(*self).to_local(lat_deg, lon_deg)
    }

    /// The latitude and longitude (degrees) of a point `east_m`, `north_m` of the origin: the inverse of
    /// [`GeodeticOrigin::to_local`], by Newton's method on it (three steps reach 1e-6 m within 50 km).
    pub fn to_geodetic(&self, east_m: f64, north_m: f64) -> (f64, f64) {
        // Metres per degree at the origin (meridian and prime-vertical radii), for the first guess and as
        // the inverse of the Jacobian: the plane's scale changes by under 1e-5 over a mine, which the
        // iteration corrects.
        let (s, c) = self.lat_deg.to_radians().sin_cos();
        let w = 1.0 - E2 * s * s;
        let rad = std::f64::consts::PI / 180.0;
        let m_per_deg_lat = A_M * (1.0 - E2) / (w * w.sqrt()) * rad;
        let m_per_deg_lon = A_M / w.sqrt() * c * rad;
        let (mut lat, mut lon) = (
            self.lat_deg + north_m / m_per_deg_lat,
            self.lon_deg + east_m / m_per_deg_lon.max(1e-9),
        );
        let plane = LocalPlane::new(*self);
        for _ in 0..8 {
            let [e, n] = plane.to_local(lat, lon);
            let (de, dn) = (east_m - e, north_m - n);
            lat += dn / m_per_deg_lat;
            lon += de / m_per_deg_lon.max(1e-9);
            if de.abs() < 1e-7 && dn.abs() < 1e-7 {
                break;
            }
        }
        (lat, lon)
    }

    /// A point `east_m`, `north_m` of `other`'s plane in this one's.
    pub fn from_plane_of(&self, other: &GeodeticOrigin, east_m: f64, north_m: f64) -> [f64; 2] {
        let (lat, lon) = other.to_geodetic(east_m, north_m);
        self.to_local(lat, lon)
    }
}

/// The plane of an origin with what every point needs of it computed once: the origin's Earth-centred
/// coordinates and the sines and cosines of its latitude and longitude (half the trigonometry of a
/// point taken to the plane, which the segment analyzer and the traces do for every lat/lon sample).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalPlane {
    pub origin: GeodeticOrigin,
    ecef: [f64; 3],
    sin_lat: f64,
    cos_lat: f64,
    sin_lon: f64,
    cos_lon: f64,
}

impl LocalPlane {
    pub fn new(origin: GeodeticOrigin) -> LocalPlane {
        let (sin_lat, cos_lat) = origin.lat_deg.to_radians().sin_cos();
        let (sin_lon, cos_lon) = origin.lon_deg.to_radians().sin_cos();
        LocalPlane {
            origin,
            ecef: ecef(origin.lat_deg, origin.lon_deg),
            sin_lat,
            cos_lat,
            sin_lon,
            cos_lon,
        }
    }

    /// East and north of the origin, m: the point's Earth-centred offset from the origin rotated into
    /// the origin's east-north-up frame, up dropped.
    pub fn to_local(&self, lat_deg: f64, lon_deg: f64) -> [f64; 2] {
        let p = ecef(lat_deg, lon_deg);
        let o = self.ecef;
        let d = [p[0] - o[0], p[1] - o[1], p[2] - o[2]];
        let (sl, cl, so, co) = (self.sin_lat, self.cos_lat, self.sin_lon, self.cos_lon);
        let east = -so * d[0] + co * d[1];
        let north = -sl * co * d[0] - sl * so * d[1] + cl * d[2];
        [east, north]
    }
}

/// A sample's position in a site's plane, m (x east, y north, z up or NaN): a mine-grid position as it is,
/// a geodetic one taken to `plane`; None without a position, or geodetic without a plane.
#[inline]
pub fn plane_position(
    s: &crate::sample::StrutSample,
    plane: Option<&LocalPlane>,
) -> Option<[f64; 3]> {
    use crate::sample::PositionKind;
    if s.position_kind == PositionKind::Grid as u8 {
        Some([s.pos_a, s.pos_b, s.pos_c])
    } else if s.position_kind == PositionKind::Geodetic as u8 {
        let [x, y] = plane?.to_local(s.pos_a, s.pos_b);
        Some([x, y, f64::NAN])
    } else {
        None
    }
}

/// A mine grid tied to the Earth (a site file's `[projection]`): the geodetic position of one grid
/// point, that point's grid coordinates, the angle from true north to grid north and the grid's scale.
/// A grid point (E, N) is `scale` grid metres per metre on the ground, rotated by `rotation_deg` from the
/// local tangent plane at that point (east, north; [`GeodeticOrigin::to_geodetic`]): over a mine's few
/// kilometres this is a site grid's usual definition (a survey control point, the grid convergence and
/// the combined scale factor), within a centimetre of the same grid through a map projection. For the
/// GeoJSON files only: the analysis stays on the grid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridProjection {
    /// Latitude and longitude (WGS84, degrees) of the grid point below.
    pub lat_deg: f64,
    pub lon_deg: f64,
    /// That point's grid coordinates, m (default 0, 0: the grid's own origin).
    #[serde(default)]
    pub east_m: f64,
    #[serde(default)]
    pub north_m: f64,
    /// Grid north's bearing from true north at that point, degrees clockwise (default 0).
    #[serde(default)]
    pub rotation_deg: f64,
    /// Grid metres per metre on the ground (default 1).
    #[serde(default = "one")]
    pub scale: f64,
    /// The grid's name, written in the grid GeoJSON files beside the WGS84 ones (default "mine grid").
    #[serde(default = "mine_grid")]
    pub name: String,
}

/// How far a projected site's points may lie from its grid point, m: the tangent plane is within a
/// centimetre of the ellipsoid's distances to 30 km, and a mine's roads span a few kilometres.
pub const MAX_PROJECTED_DISTANCE_M: f64 = 100_000.0;

fn one() -> f64 {
    1.0
}

fn mine_grid() -> String {
    "mine grid".into()
}

impl GridProjection {
    /// What is wrong with it, if anything (the site file's check names `[projection]`).
    pub fn problem(&self) -> Option<String> {
        let origin = GeodeticOrigin {
            lat_deg: self.lat_deg,
            lon_deg: self.lon_deg,
        };
        if !origin.is_valid() || self.lat_deg.abs() > 89.0 {
            return Some(format!(
                "`lat_deg` and `lon_deg` must be a latitude in [-89, 89] and a longitude in [-180, 180] \
                 (degrees), got {}, {}",
                self.lat_deg, self.lon_deg
            ));
        }
        if !(self.east_m.is_finite() && self.north_m.is_finite()) {
            return Some("`east_m` and `north_m` must be numbers (m)".into());
        }
        if !(self.rotation_deg.is_finite() && self.rotation_deg.abs() <= 180.0) {
            return Some(format!(
                "`rotation_deg` must be an angle in [-180, 180] degrees, got {}",
                self.rotation_deg
            ));
        }
        // A grid's combined scale factor is within a few parts in a thousand of 1 (UTM's 0.9996 at its
        // central meridian); far from it is a typing error.
        if !(self.scale.is_finite() && (0.9..=1.1).contains(&self.scale)) {
            return Some(format!(
                "`scale` (grid metres per metre on the ground) must be within 0.9 and 1.1, got {}",
                self.scale
            ));
        }
        if self.name.trim().is_empty()
            || self.name.chars().count() > 64
            || self
                .name
                .chars()
                .any(|c| c.is_control() || crate::text::invisible(c))
        {
            return Some("`name` must be one line of 1 to 64 characters".into());
        }
        None
    }

    /// Latitude and longitude (degrees) of grid point `east_m`, `north_m`.
    pub fn to_geodetic(&self, east_m: f64, north_m: f64) -> (f64, f64) {
        let (de, dn) = (
            (east_m - self.east_m) / self.scale,
            (north_m - self.north_m) / self.scale,
        );
        // Grid north points `rotation_deg` east of true north: grid east (1, 0) is (cos, -sin) on the
        // ground, grid north (0, 1) is (sin, cos).
        let (s, c) = self.rotation_deg.to_radians().sin_cos();
        let (e, n) = (de * c + dn * s, -de * s + dn * c);
        GeodeticOrigin {
            lat_deg: self.lat_deg,
            lon_deg: self.lon_deg,
        }
        .to_geodetic(e, n)
    }
}

/// How a site's plane lies on the Earth, for the GeoJSON files: not at all (a mine grid without a
/// projection: the files keep its metres), as the tangent plane of a lat/lon site's origin, or as a mine
/// grid with a `[projection]`.
#[derive(Debug, Clone, Copy)]
pub enum Georef<'a> {
    Grid,
    Tangent(&'a GeodeticOrigin),
    Projected(&'a GridProjection),
}

impl<'a> Georef<'a> {
    /// A site's: its geodetic origin (lat/lon logs) or else its projection.
    pub fn of(origin: Option<&'a GeodeticOrigin>, projection: Option<&'a GridProjection>) -> Self {
        match (origin, projection) {
            (Some(o), _) => Georef::Tangent(o),
            (None, Some(p)) => Georef::Projected(p),
            (None, None) => Georef::Grid,
        }
    }

    /// A point of the plane as GeoJSON coordinates: longitude and latitude (RFC 7946, WGS84; to 1e-8
    /// degrees, about a millimetre), or the grid's own metres.
    pub fn xy(&self, x: f64, y: f64) -> [f64; 2] {
        let round = |v: f64| (v * 1e8).round() / 1e8;
        // A longitude in [-180, 180] (RFC 7946, 3.1.1): a site by the antimeridian has points on both
        // sides (found from outside: 180.51 to 181.98 came out).
        let wrap = |lon: f64| {
            let w = (lon + 180.0).rem_euclid(360.0) - 180.0;
            if w == -180.0 && lon > 0.0 {
                180.0
            } else {
                w
            }
        };
        let (lat, lon) = match self {
            Georef::Grid => return [x, y],
            Georef::Tangent(o) => o.to_geodetic(x, y),
            Georef::Projected(p) => p.to_geodetic(x, y),
        };
        [round(wrap(lon)), round(lat)]
    }

    /// What [`Georef::xy`] gives: `m` (grid metres) or `deg` (longitude and latitude); a GeoJSON file's
    /// `coordinate_units`.
    pub fn units(&self) -> &'static str {
        match self {
            Georef::Grid => "m",
            _ => "deg",
        }
    }

    /// The mine grid of a projected site, for the `*.grid.geojson` file beside the WGS84 one.
    pub fn grid(&self) -> Option<&'a GridProjection> {
        match self {
            Georef::Projected(p) => Some(p),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A projected grid by the antimeridian gives longitudes in [-180, 180] on both sides of it, and a
    /// grid point's own position back.
    #[test]
    fn projected_longitudes_wrap_at_the_antimeridian() {
        let p = GridProjection {
            lat_deg: 0.0,
            lon_deg: 180.0,
            east_m: 0.0,
            north_m: 0.0,
            rotation_deg: 0.0,
            scale: 1.0,
            name: "date line".into(),
        };
        let g = Georef::Projected(&p);
        let [lon, lat] = g.xy(0.0, 0.0);
        assert_eq!((lon.abs(), lat), (180.0, 0.0));
        let east = g.xy(2000.0, 0.0)[0];
        let west = g.xy(-2000.0, 0.0)[0];
        assert!((-180.0..-179.9).contains(&east), "{east}");
        assert!((179.9..=180.0).contains(&west), "{west}");
    }

    /// A point's latitude and longitude (degrees) and its east and north of the origin (m).
    type Case = (f64, f64, f64, f64);

    /// (lat, lon, east, north) from PROJ: `+proj=pipeline +step +proj=cart +ellps=WGS84 +step
    /// +proj=topocentric +ellps=WGS84 +lat_0=.. +lon_0=.. +h_0=0`, points at height 0 (pyproj 3.7.2).
    const PILBARA: (f64, f64, [Case; 4]) = (
        -23.360,
        119.730,
        [
            (-23.3512345, 119.7456789, 1603.2515, 970.6835),
            (-23.41, 119.69, -4088.4108, -5538.0364),
            (-23.30, 119.80, 7160.6180, 6643.1832),
            (-23.36, 119.83, 10224.8587, -3.5380),
        ],
    );
    const ALASKA: (f64, f64, [Case; 2]) = (
        61.5,
        -148.2,
        [
            (61.55, -148.1, 5316.9408, 5575.9669),
            (61.43, -148.31, -5871.1942, -7795.6219),
        ],
    );

    #[test]
    fn local_plane_equals_proj_topocentric_within_a_millimetre() {
        let cases = PILBARA
            .2
            .iter()
            .map(|c| (PILBARA.0, PILBARA.1, *c))
            .chain(ALASKA.2.iter().map(|c| (ALASKA.0, ALASKA.1, *c)));
        for (lat0, lon0, (lat, lon, east, north)) in cases {
            let o = GeodeticOrigin {
                lat_deg: lat0,
                lon_deg: lon0,
            };
            let [e, n] = o.to_local(lat, lon);
            assert!(
                (e - east).abs() < 1e-3 && (n - north).abs() < 1e-3,
                "({lat}, {lon}) from ({lat0}, {lon0}): ({e:.4}, {n:.4}) against PROJ ({east}, {north})"
            );
            assert_eq!(o.to_local(lat0, lon0), [0.0, 0.0]);
        }
    }

    #[test]
    fn the_inverse_returns_the_point_within_a_micrometre() {
        let o = GeodeticOrigin {
            lat_deg: PILBARA.0,
            lon_deg: PILBARA.1,
        };
        for (east, north) in [
            (0.0, 0.0),
            (1603.25, 970.68),
            (-25_000.0, 40_000.0),
            (3.0, -7.5),
        ] {
            let (lat, lon) = o.to_geodetic(east, north);
            let [e, n] = o.to_local(lat, lon);
            assert!(
                (e - east).abs() < 1e-6 && (n - north).abs() < 1e-6,
                "({east}, {north}) -> ({lat}, {lon}) -> ({e}, {n})"
            );
        }
        let (lat, lon) = o.to_geodetic(1603.2515, 970.6835);
        assert!((lat - -23.3512345).abs() < 1e-8 && (lon - 119.7456789).abs() < 1e-8);
    }

    #[test]
    fn an_origin_near_a_point_is_rounded_to_a_thousandth_of_a_degree() {
        let o = GeodeticOrigin::near(-23.35123, 119.74568);
        assert_eq!((o.lat_deg, o.lon_deg), (-23.351, 119.746));
        assert!(o.is_valid());
        assert!(!GeodeticOrigin {
            lat_deg: 95.0,
            lon_deg: 0.0
        }
        .is_valid());
    }
}
