//! The synthetic mine: routes, their segments, and the generator's knobs (config/site.toml).

use serde::{Deserialize, Serialize};

pub const DEFAULT_SITE_TOML: &str = include_str!("../../../config/site.toml");

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Site {
    pub segment_length_m: f64,
    pub hours_per_day: f64,
    pub section: String,
    pub roughness: Roughness,
    pub payload: Payload,
    pub speed: Speed,
    pub faults: Faults,
    pub routes: Vec<RouteSpec>,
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

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RouteSpec {
    pub name: String,
    #[serde(default)]
    pub section: Option<String>,
    pub points: Vec<[f64; 3]>,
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
    pub fn parse(text: &str, origin: &str) -> Result<Site, SiteError> {
        let bad = |message: String| SiteError {
            origin: origin.to_string(),
            message,
        };
        let site: Site =
            toml::from_str(text).map_err(|e| bad(e.to_string().trim_end().replace('\n', " ")))?;
        site.check().map_err(|p| bad(p.0))?;
        Ok(site)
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
        if self.routes.is_empty() {
            return Err(SiteProblem(
                "at least one [[routes]] entry is needed".into(),
            ));
        }
        for r in &self.routes {
            if r.points.len() < 2 {
                return Err(SiteProblem(format!(
                    "route `{}` needs at least two points",
                    r.name
                )));
            }
        }
        Ok(())
    }
}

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

impl Route {
    pub fn new(
        spec: &RouteSpec,
        default_section: &str,
        segment_length_m: f64,
        first_segment: usize,
    ) -> Route {
        let mut chainage = vec![0.0];
        for w in spec.points.windows(2) {
            let d = ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt();
            chainage.push(chainage.last().unwrap() + d);
        }
        let length = *chainage.last().unwrap();
        let segments = ((length / segment_length_m).ceil() as usize).max(1);
        Route {
            name: spec.name.clone(),
            section: spec
                .section
                .clone()
                .unwrap_or_else(|| default_section.to_string()),
            points: spec.points.clone(),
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
