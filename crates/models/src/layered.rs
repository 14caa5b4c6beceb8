//! Layered elastic theory (Burmister): an axisymmetric system of bonded elastic layers on an elastic
//! half-space or a rigid base under uniform circular loads; stresses, strains and deflections anywhere, and
//! several wheels by superposition.
//!
//! Love's stress function φ = J0(kr) Φ(z) in the Hankel domain, ∇⁴φ = 0 ⇒ Φ a combination of e^{±kz} and
//! kz e^{±kz}. Displacements and stresses (tension positive) follow Huang (Pavement Analysis and Design,
//! ch. 2): 2G w = 2(1−ν)∇²φ − φ_zz, 2G u_r = −φ_rz, σ_z = ∂z[(2−ν)∇²φ − φ_zz], τ_rz = ∂r[(1−ν)∇²φ − φ_zz],
//! σ_r = ∂z[ν∇²φ − φ_rr], σ_θ = ∂z[ν∇²φ − φ_r / r]. For numerical stability each layer's Φ is written with
//! exponentials that decay away from the layer's own bottom and top (all ≤ 1 inside the layer), never with
//! growing ones. Per wavenumber k the 4n − 2 (half-space) or 4n (rigid base) boundary and interface
//! conditions (surface load, no surface shear, continuity of u_r, w, σ_z, τ_rz) form a small linear system;
//! the physical response is the Hankel integral over k with the load transform q a J1(ka), integrated with
//! Gauss–Legendre on intervals shorter than the Bessel oscillation.

use nalgebra::{DMatrix, DVector};

use crate::bessel::{j0, j1};
use crate::pavement::RoadLayer;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Bottom {
    /// The last layer extends to infinite depth.
    HalfSpace,
    /// A rigid, bonded base under the last layer.
    Rigid,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CircularLoad {
    pub x_m: f64,
    pub y_m: f64,
    pub pressure_kpa: f64,
    pub radius_m: f64,
}

/// Stresses (kPa, tension positive), strains and displacements at a point, in x, y, z (z down).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Response {
    pub sxx: f64,
    pub syy: f64,
    pub szz: f64,
    pub sxy: f64,
    pub sxz: f64,
    pub syz: f64,
    /// Vertical displacement, m, positive down.
    pub w_m: f64,
    /// Vertical strain, positive in extension (compression is negative).
    pub ezz: f64,
}

impl Response {
    pub fn von_mises_kpa(&self) -> f64 {
        let (a, b, c) = (self.sxx, self.syy, self.szz);
        (0.5 * ((a - b).powi(2) + (b - c).powi(2) + (c - a).powi(2))
            + 3.0 * (self.sxy.powi(2) + self.sxz.powi(2) + self.syz.powi(2)))
        .sqrt()
    }

    /// Principal stresses, descending (kPa).
    pub fn principal_kpa(&self) -> [f64; 3] {
        let m = nalgebra::Matrix3::new(
            self.sxx, self.sxy, self.sxz, self.sxy, self.syy, self.syz, self.sxz, self.syz,
            self.szz,
        );
        let mut e: Vec<f64> = m.symmetric_eigenvalues().iter().copied().collect();
        e.sort_by(|a, b| b.total_cmp(a));
        [e[0], e[1], e[2]]
    }
}

/// A layered system the solver cannot take.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LayeredError {
    #[error("at least one layer")]
    NoLayers,
    #[error("layer {layer}: E must be positive and Poisson's ratio in [0, 0.5)")]
    Elasticity { layer: usize },
    #[error("layer {layer}: thickness must be positive")]
    Thickness { layer: usize },
    #[error("singular layered system at k = {k}")]
    Singular { k: f64 },
}

#[derive(Debug, Clone)]
pub struct LayeredSystem {
    pub layers: Vec<RoadLayer>,
    pub bottom: Bottom,
}

/// Dimensionless derivatives d_j = Φ^{(j)} / k^j of the four basis functions at depth z in a layer
/// [top, bottom]; the coefficient c of a basis f stands for Φ = c f / k³.
fn basis(j: usize, k: f64, z: f64, top: f64, bottom: f64) -> [f64; 4] {
    match j {
        0 | 1 => {
            let t = k * (z - bottom); // <= 0 inside the layer
            let e = t.exp();
            if j == 0 {
                [e, e, e, e]
            } else {
                [t * e, (1.0 + t) * e, (2.0 + t) * e, (3.0 + t) * e]
            }
        }
        _ => {
            let t = k * (z - top); // >= 0 inside the layer
            let e = (-t).exp();
            if j == 2 {
                [e, -e, e, -e]
            } else {
                [t * e, (1.0 - t) * e, (t - 2.0) * e, (3.0 - t) * e]
            }
        }
    }
}

/// What the boundary conditions need of one basis function: (U, W, S, T) = (2G u_r k / J1,
/// 2G w k / J0, σ_z / J0, τ_rz / J1) per unit coefficient.
fn uwst(d: [f64; 4], nu: f64) -> [f64; 4] {
    [
        d[1],
        (1.0 - 2.0 * nu) * d[2] - 2.0 * (1.0 - nu) * d[0],
        (1.0 - nu) * d[3] - (2.0 - nu) * d[1],
        nu * d[2] + (1.0 - nu) * d[0],
    ]
}

struct KPoint {
    k: f64,
    /// Quadrature weight x load transform a J1(k a) (the same for every load of this radius).
    weight: f64,
    /// Where this node's solution coefficients start in `Solver::coefficients` (4 per layer, unused ones
    /// zero); nodes past the decoupling wavenumber share the last solved row.
    row: usize,
}

/// A layered system prepared for loads of one radius: the k quadrature and the solution at every node.
pub struct Solver {
    pub system: LayeredSystem,
    tops: Vec<f64>,
    bottoms: Vec<f64>,
    radius_m: f64,
    points: Vec<KPoint>,
    coefficients: Vec<f64>,
    /// Past this wavenumber the surface's responses are not integrated (see `SURFACE_KA`).
    k_surface: f64,
}

/// How far in k·z the Hankel integrals run below the surface: every kernel at depth z decays at least as
/// e^{-k z} times a low power of k z, and e^{-45} ≈ 3e-20 is far below round-off. The integration limit
/// follows from the shallowest depth asked for (45 / z_min), so a point 1 mm down is integrated as
/// accurately as one 1 m down; with a fixed limit in k·a it was not (+4 % vertical strain at 1 mm).
const DECAY_SPAN: f64 = 45.0;

/// At the surface (z = 0) nothing decays: the deflection's integrand falls only as (k a)^{-3/2} while it
/// oscillates, and is cut at k a = 600 (the surface deflection within 0.005 % of the closed form, tested).
const SURFACE_KA: f64 = 600.0;

/// Coupling between two interfaces (or the surface and an interface) a thickness h apart goes as e^{-k h}:
/// past k h = 40 (4e-18) each interface is a bimaterial half-space problem whose coefficients in this
/// basis no longer depend on k, so the last solution is reused instead of solving again.
const DECOUPLED_KH: f64 = 40.0;

/// 8-point Gauss–Legendre nodes and weights on [−1, 1].
const GL8: [(f64, f64); 8] = [
    (-0.960_289_856_497_536_2, 0.101_228_536_290_376_26),
    (-0.796_666_477_413_626_7, 0.222_381_034_453_374_47),
    (-0.525_532_409_916_329_0, 0.313_706_645_877_887_3),
    (-0.183_434_642_495_649_8, 0.362_683_783_378_362_0),
    (0.183_434_642_495_649_8, 0.362_683_783_378_362_0),
    (0.525_532_409_916_329_0, 0.313_706_645_877_887_3),
    (0.796_666_477_413_626_7, 0.222_381_034_453_374_47),
    (0.960_289_856_497_536_2, 0.101_228_536_290_376_26),
];

impl Solver {
    /// `r_max_m`: the largest horizontal distance from a load at which responses are wanted (sets the
    /// quadrature step); `z_min_m`: the shallowest depth wanted below the surface other than 0 (sets how far
    /// in k to integrate, `DECAY_SPAN` / z_min; the surface itself is integrated to `SURFACE_KA` / a).
    pub fn new(
        system: LayeredSystem,
        radius_m: f64,
        r_max_m: f64,
        z_min_m: f64,
    ) -> Result<Solver, LayeredError> {
        let n = system.layers.len();
        if n == 0 {
            return Err(LayeredError::NoLayers);
        }
        for (i, l) in system.layers.iter().enumerate() {
            if !(l.e_mpa > 0.0 && (0.0..0.5).contains(&l.poisson)) {
                return Err(LayeredError::Elasticity { layer: i });
            }
            if (i + 1 < n || system.bottom == Bottom::Rigid) && !(l.thickness_m > 0.0) {
                return Err(LayeredError::Thickness { layer: i });
            }
        }
        let mut tops = Vec::with_capacity(n);
        let mut bottoms = Vec::with_capacity(n);
        let mut z = 0.0;
        for (i, l) in system.layers.iter().enumerate() {
            tops.push(z);
            let last_open = i + 1 == n && system.bottom == Bottom::HalfSpace;
            z += if last_open { 0.0 } else { l.thickness_m };
            bottoms.push(if last_open { f64::INFINITY } else { z });
        }
        let a = radius_m;
        let k_surface = SURFACE_KA / a;
        let k_max = k_surface.max(DECAY_SPAN / z_min_m.max(1e-6));
        let thinnest = system
            .layers
            .iter()
            .enumerate()
            .filter(|&(i, _)| i + 1 < n || system.bottom == Bottom::Rigid)
            .map(|(_, l)| l.thickness_m)
            .fold(f64::INFINITY, f64::min);
        let k_decoupled = DECOUPLED_KH / thinnest;
        let step = std::f64::consts::PI / (a + r_max_m.max(0.0)) / 2.0;
        let intervals = (k_max / step).ceil() as usize;
        let mut solver = Solver {
            system,
            tops,
            bottoms,
            radius_m,
            points: Vec::with_capacity(intervals * 8),
            coefficients: Vec::new(),
            k_surface,
        };
        for iv in 0..intervals {
            let (lo, hi) = (iv as f64 * step, (iv + 1) as f64 * step);
            for &(x, w) in &GL8 {
                let k = 0.5 * (lo + hi) + 0.5 * (hi - lo) * x;
                if solver.coefficients.is_empty() || k <= k_decoupled {
                    let c = solver.solve_k(k)?;
                    solver.coefficients.extend_from_slice(&c);
                }
                solver.points.push(KPoint {
                    k,
                    weight: 0.5 * (hi - lo) * w * a * j1(k * a),
                    row: solver.coefficients.len() - 4 * n,
                });
            }
        }
        Ok(solver)
    }

    fn layer_at(&self, z: f64) -> usize {
        (0..self.system.layers.len())
            .find(|&i| z < self.bottoms[i] || i + 1 == self.system.layers.len())
            .unwrap_or(0)
    }

    /// Coefficients for σ_z(0) = −J0(kr), τ_rz(0) = 0 at wavenumber k.
    fn solve_k(&self, k: f64) -> Result<Vec<f64>, LayeredError> {
        let n = self.system.layers.len();
        let half = self.system.bottom == Bottom::HalfSpace;
        // Unknowns: 4 per layer; on a half-space the last layer's growing terms (0, 1) are absent.
        let unknowns = 4 * n - if half { 2 } else { 0 };
        let col = |layer: usize, j: usize| -> Option<usize> {
            if half && layer + 1 == n {
                if j < 2 {
                    None
                } else {
                    Some(4 * layer + j - 2)
                }
            } else {
                Some(4 * layer + j)
            }
        };
        let g_ref = self.system.layers[0].e_mpa / (2.0 * (1.0 + self.system.layers[0].poisson));
        let mut m = DMatrix::<f64>::zeros(unknowns, unknowns);
        let mut rhs = DVector::<f64>::zeros(unknowns);
        let mut row = 0;
        // Surface: S = −1, T = 0.
        let l0 = &self.system.layers[0];
        for j in 0..4 {
            if let Some(c) = col(0, j) {
                let q = uwst(basis(j, k, 0.0, self.tops[0], self.bottoms[0]), l0.poisson);
                m[(row, c)] = q[2];
                m[(row + 1, c)] = q[3];
            }
        }
        rhs[row] = -1.0;
        row += 2;
        // Interfaces: U/G, W/G, S, T continuous.
        for i in 0..n.saturating_sub(1) {
            let z = self.bottoms[i];
            for (layer, sign) in [(i, 1.0), (i + 1, -1.0)] {
                let l = &self.system.layers[layer];
                let g = l.e_mpa / (2.0 * (1.0 + l.poisson));
                for j in 0..4 {
                    if let Some(c) = col(layer, j) {
                        let q = uwst(
                            basis(j, k, z, self.tops[layer], self.bottoms[layer]),
                            l.poisson,
                        );
                        m[(row, c)] += sign * q[0] * g_ref / g;
                        m[(row + 1, c)] += sign * q[1] * g_ref / g;
                        m[(row + 2, c)] += sign * q[2];
                        m[(row + 3, c)] += sign * q[3];
                    }
                }
            }
            row += 4;
        }
        if !half {
            // Rigid, bonded base: u_r = w = 0.
            let last = n - 1;
            let l = &self.system.layers[last];
            for j in 0..4 {
                let c = col(last, j).expect("rigid base keeps all terms");
                let q = uwst(
                    basis(
                        j,
                        k,
                        self.bottoms[last],
                        self.tops[last],
                        self.bottoms[last],
                    ),
                    l.poisson,
                );
                m[(row, c)] = q[0];
                m[(row + 1, c)] = q[1];
            }
        }
        let x = m.lu().solve(&rhs).ok_or(LayeredError::Singular { k })?;
        let mut c = vec![0.0; 4 * n];
        for layer in 0..n {
            for j in 0..4 {
                if let Some(ci) = col(layer, j) {
                    c[4 * layer + j] = x[ci];
                }
            }
        }
        Ok(c)
    }

    /// Response at (x, y, z) to the given loads (all of this solver's radius).
    pub fn response(&self, loads: &[CircularLoad], x: f64, y: f64, z: f64) -> Response {
        let li = self.layer_at(z);
        let layer = &self.system.layers[li];
        let nu = layer.poisson;
        let g_kpa = layer.e_mpa * 1000.0 / (2.0 * (1.0 + nu));
        let mut out = Response::default();
        for load in loads {
            debug_assert!(
                (load.radius_m - self.radius_m).abs() < 1e-9,
                "the solver is prepared for one load radius"
            );
            let (dx, dy) = (x - load.x_m, y - load.y_m);
            let r = (dx * dx + dy * dy).sqrt();
            let (mut w, mut sz, mut trz, mut sr, mut st) = (0.0, 0.0, 0.0, 0.0, 0.0);
            for p in &self.points {
                let k = p.k;
                // Below the surface every kernel decays at least as e^{-k z}: stop where it is negligible.
                if (z > 0.0 && k * z > DECAY_SPAN) || (z <= 0.0 && k > self.k_surface) {
                    break;
                }
                let coefficients = &self.coefficients[p.row..];
                let (mut sw, mut ss, mut stt, mut sd1, mut sd3) = (0.0, 0.0, 0.0, 0.0, 0.0);
                for j in 0..4 {
                    let c = coefficients[4 * li + j];
                    if c == 0.0 {
                        continue;
                    }
                    let d = basis(j, k, z, self.tops[li], self.bottoms[li]);
                    let q = uwst(d, nu);
                    sw += c * q[1];
                    ss += c * q[2];
                    stt += c * q[3];
                    sd1 += c * d[1];
                    sd3 += c * d[3];
                }
                let load_t = p.weight;
                let (b0, b1) = (j0(k * r), j1(k * r));
                let b1_over = if r * k > 1e-9 { b1 / (k * r) } else { 0.5 };
                w += load_t * b0 * sw / k;
                sz += load_t * b0 * ss;
                trz += load_t * b1 * stt;
                sr += load_t * (b0 * (nu * sd3 + (1.0 - nu) * sd1) - b1_over * sd1);
                st += load_t * (b0 * nu * (sd3 - sd1) + b1_over * sd1);
            }
            let q = load.pressure_kpa;
            // z points down, so w from the Love function is positive downward already.
            let (w, sz, trz, sr, st) = (q * w / (2.0 * g_kpa), q * sz, q * trz, q * sr, q * st);
            let (c, s) = if r > 1e-12 {
                (dx / r, dy / r)
            } else {
                (1.0, 0.0)
            };
            out.sxx += sr * c * c + st * s * s;
            out.syy += sr * s * s + st * c * c;
            out.sxy += (sr - st) * s * c;
            out.szz += sz;
            out.sxz += trz * c;
            out.syz += trz * s;
            out.w_m += w;
        }
        let e = layer.e_mpa * 1000.0;
        out.ezz = (out.szz - nu * (out.sxx + out.syy)) / e;
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn half_space(e: f64, nu: f64) -> LayeredSystem {
        LayeredSystem {
            layers: vec![RoadLayer::elastic("test", 0.0, e, nu)],
            bottom: Bottom::HalfSpace,
        }
    }

    /// Boussinesq, uniform circular load q, radius a, on the axis (Huang eqs 2.1–2.3; Timoshenko & Goodier):
    /// deflection, vertical stress, and the radial (= tangential) stress, tension positive.
    fn boussinesq_axis(q: f64, a: f64, e_kpa: f64, nu: f64, z: f64) -> (f64, f64, f64) {
        let s = (a * a + z * z).sqrt();
        let sz = -q * (1.0 - z.powi(3) / s.powi(3));
        let sr = -q / 2.0 * ((1.0 + 2.0 * nu) - 2.0 * (1.0 + nu) * z / s + (z / s).powi(3));
        let w = (1.0 + nu) * q * a / e_kpa * (a / s + (1.0 - 2.0 * nu) / a * (s - z));
        (w, sz, sr)
    }

    #[test]
    fn homogeneous_half_space_equals_boussinesq_within_half_a_percent() {
        let (q, a, e, nu) = (820.0, 0.62, 150.0, 0.3);
        let load = [CircularLoad {
            x_m: 0.0,
            y_m: 0.0,
            pressure_kpa: q,
            radius_m: a,
        }];
        let solver = Solver::new(half_space(e, nu), a, 0.0, 0.05).unwrap();
        for z in [0.0, 0.05, 0.3, 1.0, 3.0] {
            let r = solver.response(&load, 0.0, 0.0, z);
            let (w, sz, sr) = boussinesq_axis(q, a, e * 1000.0, nu, z);
            assert!((r.w_m / w - 1.0).abs() < 0.005, "z {z}: w {} vs {w}", r.w_m);
            if z > 0.0 {
                assert!(
                    (r.szz / sz - 1.0).abs() < 0.005,
                    "z {z}: sz {} vs {sz}",
                    r.szz
                );
                // Radial = tangential stress on the axis.
                assert!(
                    (r.sxx - sr).abs() < 0.005 * sr.abs().max(0.02 * q),
                    "z {z}: sr {} vs {sr}",
                    r.sxx
                );
                assert!((r.syy - r.sxx).abs() < 1e-6 * q);
            }
        }
        // Surface deflection at the centre: 2 (1 − ν²) q a / E.
        let w0 = solver.response(&load, 0.0, 0.0, 0.0).w_m;
        assert!((w0 / (2.0 * (1.0 - nu * nu) * q * a / (e * 1000.0)) - 1.0).abs() < 0.005);
    }

    /// Vertical strain and stress on the axis of a homogeneous half-space 1 mm, 1 cm and 10 cm down, against
    /// the closed form within 0.1 %: the integration limit follows the evaluation depth (at 1 mm a limit
    /// fixed at k a = 600 gave εz 4.1 % high).
    #[test]
    fn near_surface_strain_equals_the_closed_form_within_a_tenth_of_a_percent() {
        let (q, a, e, nu) = (820.0, 0.62, 150.0, 0.3);
        let load = [CircularLoad {
            x_m: 0.0,
            y_m: 0.0,
            pressure_kpa: q,
            radius_m: a,
        }];
        let solver = Solver::new(half_space(e, nu), a, 1.0, 1e-3).unwrap();
        for z in [1e-3, 1e-2, 0.1] {
            let r = solver.response(&load, 0.0, 0.0, z);
            let (_, sz, sr) = boussinesq_axis(q, a, e * 1000.0, nu, z);
            let ez = (sz - 2.0 * nu * sr) / (e * 1000.0);
            assert!(
                (r.ezz / ez - 1.0).abs() < 1e-3,
                "z {z}: ezz {} vs {ez} ({:+.3} %)",
                r.ezz,
                100.0 * (r.ezz / ez - 1.0)
            );
            assert!(
                (r.szz / sz - 1.0).abs() < 1e-3,
                "z {z}: szz {} vs {sz}",
                r.szz
            );
        }
    }

    /// Past the decoupling wavenumber the solution is reused, not solved again: a layered system of one
    /// material still equals the half-space a millimetre under the surface and under each interface.
    #[test]
    fn reused_coefficients_keep_shallow_points_exact_in_layers() {
        let (q, a) = (700.0, 0.5);
        let l = RoadLayer::elastic("test", 0.1, 200.0, 0.35);
        let layered = LayeredSystem {
            layers: vec![
                l.clone(),
                l.clone(),
                RoadLayer {
                    thickness_m: 0.0,
                    ..l
                },
            ],
            bottom: Bottom::HalfSpace,
        };
        let load = [CircularLoad {
            x_m: 0.0,
            y_m: 0.0,
            pressure_kpa: q,
            radius_m: a,
        }];
        let s1 = Solver::new(layered, a, 1.0, 1e-3).unwrap();
        let s2 = Solver::new(half_space(200.0, 0.35), a, 1.0, 1e-3).unwrap();
        for (x, z) in [(0.0, 1e-3), (0.4, 0.101), (0.0, 0.201), (0.5, 0.05)] {
            let (r1, r2) = (s1.response(&load, x, 0.0, z), s2.response(&load, x, 0.0, z));
            assert!((r1.ezz / r2.ezz - 1.0).abs() < 1e-6, "x {x} z {z}");
            assert!((r1.szz - r2.szz).abs() < 1e-6 * q, "x {x} z {z}");
        }
    }

    /// Four bonded layers of one material are a half-space: the interface conditions must be transparent.
    #[test]
    fn identical_layers_are_transparent() {
        let (q, a) = (700.0, 0.5);
        let l = RoadLayer::elastic("test", 0.5, 200.0, 0.35);
        let layered = LayeredSystem {
            layers: vec![
                l.clone(),
                RoadLayer {
                    thickness_m: 1.5,
                    ..l.clone()
                },
                RoadLayer {
                    thickness_m: 1.5,
                    ..l.clone()
                },
                l,
            ],
            bottom: Bottom::HalfSpace,
        };
        let load = [CircularLoad {
            x_m: 0.0,
            y_m: 0.0,
            pressure_kpa: q,
            radius_m: a,
        }];
        let s1 = Solver::new(layered, a, 1.0, 0.1).unwrap();
        let s2 = Solver::new(half_space(200.0, 0.35), a, 1.0, 0.1).unwrap();
        for (x, z) in [(0.0, 0.4), (0.3, 1.2), (0.8, 2.6), (0.0, 4.0)] {
            let (r1, r2) = (s1.response(&load, x, 0.0, z), s2.response(&load, x, 0.0, z));
            assert!((r1.w_m / r2.w_m - 1.0).abs() < 1e-6, "x {x} z {z}");
            assert!((r1.szz - r2.szz).abs() < 1e-6 * q, "x {x} z {z}");
            assert!((r1.sxx - r2.sxx).abs() < 1e-6 * q, "x {x} z {z}");
        }
    }

    /// A stiff upper layer spreads the load: less vertical stress at the interface than a half-space of the
    /// lower material; a rigid base close under a layer reduces its deflection.
    #[test]
    fn stiff_layers_spread_load_and_rigid_bases_stiffen() {
        let a = 0.6;
        let load = [CircularLoad {
            x_m: 0.0,
            y_m: 0.0,
            pressure_kpa: 800.0,
            radius_m: a,
        }];
        let two = LayeredSystem {
            layers: vec![
                RoadLayer::elastic("test", 0.6, 1000.0, 0.35),
                RoadLayer::elastic("test", 0.0, 50.0, 0.35),
            ],
            bottom: Bottom::HalfSpace,
        };
        let soft = half_space(50.0, 0.35);
        let s2 = Solver::new(two, a, 0.0, 0.1).unwrap();
        let s1 = Solver::new(soft, a, 0.0, 0.1).unwrap();
        assert!(
            s2.response(&load, 0.0, 0.0, 0.6).szz.abs()
                < 0.6 * s1.response(&load, 0.0, 0.0, 0.6).szz.abs()
        );
        let rigid = LayeredSystem {
            layers: vec![RoadLayer::elastic("test", 1.0, 50.0, 0.35)],
            bottom: Bottom::Rigid,
        };
        let sr = Solver::new(rigid, a, 0.0, 0.1).unwrap();
        let (wr, wh) = (
            sr.response(&load, 0.0, 0.0, 0.0).w_m,
            s1.response(&load, 0.0, 0.0, 0.0).w_m,
        );
        assert!(wr < wh && wr > 0.3 * wh, "rigid {wr} half-space {wh}");
    }

    #[test]
    fn two_wheels_superpose() {
        let a = 0.5;
        let s = Solver::new(half_space(100.0, 0.3), a, 3.0, 0.1).unwrap();
        let one = [CircularLoad {
            x_m: 0.0,
            y_m: 0.0,
            pressure_kpa: 800.0,
            radius_m: a,
        }];
        let two = [one[0], CircularLoad { x_m: 1.5, ..one[0] }];
        let p = (0.75, 0.2, 0.8);
        let single = s.response(&one, p.0, p.1, p.2);
        let mirrored = s.response(&one, 1.5 - p.0, p.1, p.2);
        let both = s.response(&two, p.0, p.1, p.2);
        assert!((both.w_m - single.w_m - mirrored.w_m).abs() < 1e-12);
        assert!((both.szz - single.szz - mirrored.szz).abs() < 1e-9);
        // At the mid-plane the x shear of the two cancels.
        assert!(both.sxz.abs() < 1e-6 * single.sxz.abs().max(1.0));
    }
}
