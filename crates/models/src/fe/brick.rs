//! The 8-node brick with the B-bar (mean dilatation) strain operator of Hughes (1980): 2 x 2 x 2 Gauss
//! integration of the deviatoric strain and the element-mean volumetric strain, so the element does not
//! lock when plastic flow is (nearly) volume preserving.
//!
//! The bricks of `mesh::BrickMesh` are axis aligned, so the Jacobian is diagonal and constant and the shape
//! function derivatives are closed-form. Strains and stresses are Voigt vectors [xx, yy, zz, yz, xz, xy]
//! with engineering shear strains; stresses tension positive, kPa.

pub const GAUSS: f64 = 0.577_350_269_189_625_8; // 1/sqrt(3)

/// Isotropic elasticity matrix (Voigt, engineering shear), E in kPa.
pub fn elasticity(e_kpa: f64, nu: f64) -> [[f64; 6]; 6] {
    let lambda = e_kpa * nu / ((1.0 + nu) * (1.0 - 2.0 * nu));
    let g = e_kpa / (2.0 * (1.0 + nu));
    let mut d = [[0.0; 6]; 6];
    for i in 0..3 {
        for j in 0..3 {
            d[i][j] = lambda;
        }
        d[i][i] = lambda + 2.0 * g;
        d[i + 3][i + 3] = g;
    }
    d
}

/// Shape function derivatives (d/dx, d/dy, d/dz) of the 8 nodes at natural coordinates (ξ, η, ζ) of a
/// brick with edge lengths h.
pub fn shape_gradients(h: [f64; 3], xi: [f64; 3]) -> [[f64; 3]; 8] {
    let mut g = [[0.0; 3]; 8];
    for (l, gl) in g.iter_mut().enumerate() {
        let s = [
            if l & 1 == 1 { 1.0 } else { -1.0 },
            if l & 2 == 2 { 1.0 } else { -1.0 },
            if l & 4 == 4 { 1.0 } else { -1.0 },
        ];
        let f = [1.0 + s[0] * xi[0], 1.0 + s[1] * xi[1], 1.0 + s[2] * xi[2]];
        gl[0] = s[0] * f[1] * f[2] / 8.0 * 2.0 / h[0];
        gl[1] = f[0] * s[1] * f[2] / 8.0 * 2.0 / h[1];
        gl[2] = f[0] * f[1] * s[2] / 8.0 * 2.0 / h[2];
    }
    g
}

/// The 8 Gauss points' natural coordinates.
pub fn gauss_points() -> [[f64; 3]; 8] {
    let mut p = [[0.0; 3]; 8];
    for (l, pl) in p.iter_mut().enumerate() {
        for (a, v) in pl.iter_mut().enumerate() {
            *v = if l >> a & 1 == 1 { GAUSS } else { -GAUSS };
        }
    }
    p
}

/// The B-bar operators of a brick at its 8 Gauss points (6 x 24 each, row-major), and the weight
/// (det J x Gauss weight) of each point.
#[derive(Debug, Clone)]
pub struct BrickKinematics {
    pub b: [[[f64; 24]; 6]; 8],
    pub weight: f64,
}

impl BrickKinematics {
    pub fn new(h: [f64; 3]) -> BrickKinematics {
        let gps = gauss_points();
        let grads: Vec<[[f64; 3]; 8]> = gps.iter().map(|&p| shape_gradients(h, p)).collect();
        // Element mean of the gradients (all Gauss weights equal).
        let mut mean = [[0.0; 3]; 8];
        for g in &grads {
            for l in 0..8 {
                for a in 0..3 {
                    mean[l][a] += g[l][a] / 8.0;
                }
            }
        }
        let mut b = [[[0.0; 24]; 6]; 8];
        for (q, g) in grads.iter().enumerate() {
            for l in 0..8 {
                for a in 0..3 {
                    let col = 3 * l + a;
                    // Normal strains: deviatoric part from the point, volumetric part from the mean.
                    let vol_fix = (mean[l][a] - g[l][a]) / 3.0;
                    for i in 0..3 {
                        b[q][i][col] = vol_fix + if i == a { g[l][a] } else { 0.0 };
                    }
                }
                // Shears: yz, xz, xy.
                b[q][3][3 * l + 1] = g[l][2];
                b[q][3][3 * l + 2] = g[l][1];
                b[q][4][3 * l] = g[l][2];
                b[q][4][3 * l + 2] = g[l][0];
                b[q][5][3 * l] = g[l][1];
                b[q][5][3 * l + 1] = g[l][0];
            }
        }
        BrickKinematics {
            b,
            weight: h[0] * h[1] * h[2] / 8.0,
        }
    }

    /// Strain at Gauss point q from the element's nodal displacements.
    pub fn strain(&self, q: usize, u: &[f64; 24]) -> [f64; 6] {
        let mut e = [0.0; 6];
        for (i, ei) in e.iter_mut().enumerate() {
            *ei = self.b[q][i].iter().zip(u).map(|(b, u)| b * u).sum();
        }
        e
    }

    /// Add the internal force contribution Bᵀ σ w of Gauss point q.
    pub fn add_internal_force(&self, q: usize, stress: &[f64; 6], f: &mut [f64; 24]) {
        for (i, s) in stress.iter().enumerate() {
            let sw = s * self.weight;
            for (fc, b) in f.iter_mut().zip(&self.b[q][i]) {
                *fc += b * sw;
            }
        }
    }

    /// Element stiffness Σ B̄ᵀ D B̄ w (24 x 24, row-major).
    pub fn stiffness(&self, d: &[[f64; 6]; 6]) -> Vec<f64> {
        let mut k = vec![0.0; 24 * 24];
        for bq in &self.b {
            // DB = D B̄ (6 x 24).
            let mut db = [[0.0; 24]; 6];
            for i in 0..6 {
                for j in 0..6 {
                    if d[i][j] != 0.0 {
                        for c in 0..24 {
                            db[i][c] += d[i][j] * bq[j][c];
                        }
                    }
                }
            }
            for r in 0..24 {
                for i in 0..6 {
                    let br = bq[i][r] * self.weight;
                    if br != 0.0 {
                        let row = &mut k[r * 24..r * 24 + 24];
                        for (kc, dbc) in row.iter_mut().zip(&db[i]) {
                            *kc += br * dbc;
                        }
                    }
                }
            }
        }
        k
    }
}

/// Compatible (not B-bar) strain at natural coordinates xi, for reporting the displacement field's strain.
pub fn point_strain(h: [f64; 3], xi: [f64; 3], u: &[f64; 24]) -> [f64; 6] {
    let g = shape_gradients(h, xi);
    let mut e = [0.0; 6];
    for l in 0..8 {
        let (ux, uy, uz) = (u[3 * l], u[3 * l + 1], u[3 * l + 2]);
        e[0] += g[l][0] * ux;
        e[1] += g[l][1] * uy;
        e[2] += g[l][2] * uz;
        e[3] += g[l][2] * uy + g[l][1] * uz;
        e[4] += g[l][2] * ux + g[l][0] * uz;
        e[5] += g[l][1] * ux + g[l][0] * uy;
    }
    e
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A linear displacement field u = A x is reproduced exactly (patch test at element level), and the
    /// stiffness has exactly six zero-energy modes (rigid body motions) and is symmetric.
    #[test]
    fn brick_passes_the_patch_test_and_has_six_rigid_modes() {
        let h = [0.7, 1.3, 0.4];
        let kin = BrickKinematics::new(h);
        let a = [
            [1e-3, 2e-4, -3e-4],
            [5e-4, -1e-3, 7e-4],
            [-2e-4, 4e-4, 2e-3],
        ];
        let mut u = [0.0; 24];
        for l in 0..8 {
            let x = [
                h[0] * (l & 1) as f64,
                h[1] * ((l >> 1) & 1) as f64,
                h[2] * ((l >> 2) & 1) as f64,
            ];
            for i in 0..3 {
                u[3 * l + i] = (0..3).map(|j| a[i][j] * x[j]).sum();
            }
        }
        let want = [
            a[0][0],
            a[1][1],
            a[2][2],
            a[1][2] + a[2][1],
            a[0][2] + a[2][0],
            a[0][1] + a[1][0],
        ];
        for q in 0..8 {
            let e = kin.strain(q, &u);
            for i in 0..6 {
                assert!((e[i] - want[i]).abs() < 1e-15, "{q} {i} {e:?}");
            }
        }
        let k = kin.stiffness(&elasticity(1e5, 0.3));
        for r in 0..24 {
            for c in 0..24 {
                assert!((k[r * 24 + c] - k[c * 24 + r]).abs() < 1e-9 * k[0].abs());
            }
        }
        let m = nalgebra::DMatrix::from_row_slice(24, 24, &k);
        let eig = m.symmetric_eigenvalues();
        let max = eig.iter().cloned().fold(0.0, f64::max);
        let zero = eig.iter().filter(|&&v| v.abs() < 1e-9 * max).count();
        assert_eq!(zero, 6, "{eig:?}");
        assert!(eig.iter().all(|&v| v > -1e-9 * max));
    }
}
