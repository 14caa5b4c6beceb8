//! Strut-force response library (used by `haulmon synth` and the segment roughness estimate): the multibody full truck driven once over a long reference road per truck
//! model, load state and speed band. The truck is linear while its tires stay on the road, so the dynamic
//! strut force on a road of roughness G(n0) is the reference response scaled by sqrt(G / G_ref), and at a
//! payload between empty and rated it is interpolated between the two. A truck reads the library at its own
//! odometer, so successive samples come from one continuous ride. (Tire lift-off on very rough segments is
//! not captured by the scaling; the reference road is class D, where tires stay in contact.)

use super::trucks::{build, run, Loading, RunSpec, TruckDynamics, TruckKind};
use crate::pavement::RoadSection;
use crate::road_profile::{generate, ProfileSpec, RoadClass};
use crate::truck::TruckModel;

/// Speed bands of the library, km/h.
pub const SPEED_BANDS_KMH: [f64; 5] = [10.0, 20.0, 30.0, 40.0, 50.0];
/// Distance between stored response samples, m.
pub const STRIDE_M: f64 = 0.25;
pub const REFERENCE: RoadClass = RoadClass::D;

/// The speed band nearest to `kmh`.
fn band_of(kmh: f64) -> usize {
    SPEED_BANDS_KMH
        .iter()
        .enumerate()
        .min_by(|a, b| (a.1 - kmh).abs().total_cmp(&(b.1 - kmh).abs()))
        .map_or(0, |(i, _)| i)
}

pub struct Response {
    /// [state: 0 empty, 1 loaded][band] -> 4 struts x samples (dynamic strut force, kN).
    pub dynamic_kn: [Vec<[Vec<f32>; 4]>; 2],
    pub samples: usize,
}

impl Response {
    pub fn build(
        truck: &TruckModel,
        dynamics: &TruckDynamics,
        road: &RoadSection,
        length_m: f64,
        seed: u64,
    ) -> Response {
        let tracks = generate(
            &ProfileSpec::iso(REFERENCE, dynamics.rear_track_m),
            length_m + dynamics.wheelbase_m + 1.0,
            0.05,
            seed,
        );
        let samples = (length_m / STRIDE_M) as usize;
        let models = [0.0, 1.0].map(|fraction| {
            build(
                TruckKind::Full,
                truck,
                dynamics,
                road,
                &Loading {
                    payload_fraction: fraction,
                    cg_forward_m: 0.0,
                    cg_left_m: 0.0,
                },
            )
        });
        // Ten independent rides (load state x speed band), run in parallel: a cold calibration is this.
        let rides: Vec<(usize, f64)> = (0..2)
            .flat_map(|state| SPEED_BANDS_KMH.iter().map(move |&kmh| (state, kmh)))
            .collect();
        let ridden = crate::parallel::map(&rides, |&(state, kmh)| {
            let v = kmh / 3.6;
            let dt = 1e-3;
            let every = ((STRIDE_M / v) / dt).round().max(1.0) as usize;
            let res = run(
                &models[state],
                &tracks,
                &RunSpec {
                    speed_mps: v,
                    dt_s: dt,
                    record_every: every,
                    stats: false,
                },
            );
            let series = res.series.expect("recorded");
            let mut struts: [Vec<f32>; 4] = Default::default();
            for (k, strut) in struts.iter_mut().enumerate() {
                let f = &series.strut_force_kn[k];
                let mean = f.iter().sum::<f64>() / f.len().max(1) as f64;
                // Resample to the distance stride (the record interval rounds to whole steps).
                let step_m = every as f64 * dt * v;
                *strut = (0..samples)
                    .map(|i| {
                        let j = ((i as f64 * STRIDE_M / step_m) as usize)
                            .min(f.len().saturating_sub(1));
                        (f.get(j).copied().unwrap_or(mean) - mean) as f32
                    })
                    .collect();
            }
            struts
        });
        let mut out: [Vec<[Vec<f32>; 4]>; 2] = [Vec::new(), Vec::new()];
        for ((state, _), struts) in rides.iter().zip(ridden) {
            out[*state].push(struts);
        }
        Response {
            dynamic_kn: out,
            samples,
        }
    }

    /// Dynamic strut forces (kN) at odometer `s_m`, speed `kmh`, payload fraction `p` (0 empty .. 1 rated,
    /// extrapolated beyond), roughness scale `scale` = sqrt(G / G_ref).
    pub fn at(&self, s_m: f64, kmh: f64, loaded: bool, p: f64, scale: f64) -> [f64; 4] {
        let band = band_of(kmh);
        let i = ((s_m / STRIDE_M) as usize) % self.samples.max(1);
        let e = &self.dynamic_kn[0][band];
        let l = &self.dynamic_kn[1][band];
        let w = if loaded { p } else { 0.0 };
        let mut out = [0.0; 4];
        for k in 0..4 {
            let (de, dl) = (e[k][i] as f64, l[k][i] as f64);
            out[k] = scale * (de + w * (dl - de));
        }
        out
    }
}

/// Reference G(n0) of the library, m^3.
pub fn reference_g() -> f64 {
    REFERENCE.g_n0_m3()
}

/// Mean squares of the reference ride's dynamic strut pressures, for the roughness calibration: per
/// speed band, summed over the four struts, the empty (e) and rated (l) series' mean squares and their cross
/// term, so that for a payload fraction w (dynamic = e + w (l − e)) the mean square is
/// (1−w)² ee + 2 w (1−w) el + w² ll without touching the series again.
#[derive(Debug, Clone)]
pub struct ReferenceMeanSquares {
    /// [band] -> (ee, el, ll), kPa².
    bands: Vec<(f64, f64, f64)>,
}

impl ReferenceMeanSquares {
    pub fn new(lib: &Response, areas_m2: &[f64; 4]) -> ReferenceMeanSquares {
        let bands = (0..SPEED_BANDS_KMH.len())
            .map(|band| {
                let (e, l) = (&lib.dynamic_kn[0][band], &lib.dynamic_kn[1][band]);
                let (mut ee, mut el, mut ll) = (0.0, 0.0, 0.0);
                for k in 0..4 {
                    let n = e[k].len().max(1) as f64;
                    let a2 = areas_m2[k] * areas_m2[k];
                    for (x, y) in e[k].iter().zip(&l[k]) {
                        let (x, y) = (*x as f64, *y as f64);
                        ee += x * x / a2 / n;
                        el += x * y / a2 / n;
                        ll += y * y / a2 / n;
                    }
                }
                (ee, el, ll)
            })
            .collect();
        ReferenceMeanSquares { bands }
    }

    /// The (ee, el, ll) mean squares per speed band, kPa².
    pub fn bands(&self) -> &[(f64, f64, f64)] {
        &self.bands
    }

    /// Mean squares stored from [`bands`](Self::bands); None unless one triple per speed band.
    pub fn from_bands(bands: Vec<(f64, f64, f64)>) -> Option<ReferenceMeanSquares> {
        (bands.len() == SPEED_BANDS_KMH.len()).then_some(ReferenceMeanSquares { bands })
    }

    /// Reference mean square (kPa², four struts summed) at `kmh`, loaded at payload fraction `p` or empty.
    pub fn at(&self, kmh: f64, loaded: bool, p: f64) -> f64 {
        let band = band_of(kmh);
        let w = if loaded { p } else { 0.0 };
        let (ee, el, ll) = self.bands[band];
        (1.0 - w) * (1.0 - w) * ee + 2.0 * w * (1.0 - w) * el + w * w * ll
    }
}
