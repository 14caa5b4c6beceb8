//! Perfectly plastic Mohr-Coulomb with non-associated flow (dilation angle ψ ≤ friction angle φ): the
//! implicit return mapping in principal stress space of de Souza Neto, Perić and Owen (Computational
//! Methods for Plasticity, 2008, section 8.2): the return to the main plane, to either edge (two planes
//! active) or to the apex.
//!
//! Stresses tension positive, kPa. With principal stresses σ1 ≥ σ2 ≥ σ3 the yield function of the plane
//! (i, j) is F_ij = (σi − σj) + (σi + σj) sin φ − 2 c cos φ, and the plastic potential uses ψ for φ.
//! Because the model is perfectly plastic and linear elastic, each return is the solution of a 1 x 1 or
//! 2 x 2 linear system; the first return whose result keeps the principal order and has non-negative
//! multipliers is the answer (main plane, then the edge the trial state leans to, then the apex).

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MohrCoulomb {
    pub e_kpa: f64,
    pub poisson: f64,
    pub cohesion_kpa: f64,
    pub friction_deg: f64,
    pub dilation_deg: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Return {
    Elastic,
    Plane,
    /// σ1 = σ2: the triaxial-compression meridian (the two lateral stresses equal and the least
    /// compressive).
    EdgeCompression,
    /// σ2 = σ3: the triaxial-extension meridian.
    EdgeExtension,
    Apex,
}

#[derive(Debug, Clone, Copy)]
pub struct ReturnResult {
    /// Principal stresses after the return, descending.
    pub stress: [f64; 3],
    pub kind: Return,
    /// Increment of the equivalent plastic strain sqrt(2/3 Δεp:Δεp).
    pub plastic_strain_increment: f64,
}

impl MohrCoulomb {
    fn lame(&self) -> (f64, f64) {
        let (e, nu) = (self.e_kpa, self.poisson);
        (
            e * nu / ((1.0 + nu) * (1.0 - 2.0 * nu)),
            e / (2.0 * (1.0 + nu)),
        )
    }

    fn angles(&self) -> (f64, f64, f64) {
        let phi = self.friction_deg.to_radians();
        (phi.sin(), phi.cos(), self.dilation_deg.to_radians().sin())
    }

    /// Yield function of the main plane (σ1, σ3) for descending principal stresses; > 0 outside.
    pub fn yield_value(&self, s: [f64; 3]) -> f64 {
        let (sp, cp, _) = self.angles();
        (s[0] - s[2]) + (s[0] + s[2]) * sp - 2.0 * self.cohesion_kpa * cp
    }

    /// Apex of the cone on the hydrostatic axis (tension), kPa.
    pub fn apex_kpa(&self) -> f64 {
        let (sp, cp, _) = self.angles();
        if sp > 1e-12 {
            self.cohesion_kpa * cp / sp
        } else {
            f64::INFINITY
        }
    }

    /// Return trial principal stresses (descending) to the yield surface.
    pub fn return_map(&self, trial: [f64; 3]) -> ReturnResult {
        if self.yield_value(trial) <= 0.0 {
            return ReturnResult {
                stress: trial,
                kind: Return::Elastic,
                plastic_strain_increment: 0.0,
            };
        }
        let (lambda, g) = self.lame();
        let (sp, cp, sq) = self.angles();
        let two_c = 2.0 * self.cohesion_kpa * cp;
        // Plane (i, j) as gradient vectors: yield normal a, flow direction n, so that
        // F(σ) = a·σ − 2c cos φ and Δσ = −Δγ De n.
        let plane = |i: usize, j: usize| {
            let mut a = [0.0; 3];
            let mut n = [0.0; 3];
            a[i] = 1.0 + sp;
            a[j] = -(1.0 - sp);
            n[i] = 1.0 + sq;
            n[j] = -(1.0 - sq);
            (a, n)
        };
        let de = |n: [f64; 3]| {
            let tr = n[0] + n[1] + n[2];
            [
                lambda * tr + 2.0 * g * n[0],
                lambda * tr + 2.0 * g * n[1],
                lambda * tr + 2.0 * g * n[2],
            ]
        };
        let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
        let ordered = |s: [f64; 3]| {
            s[0] >= s[1] - 1e-9 * s[1].abs().max(1.0) && s[1] >= s[2] - 1e-9 * s[2].abs().max(1.0)
        };
        let finish = |s: [f64; 3], kind: Return| {
            // Plastic strain increment from the stress correction: Δεp = De⁻¹ (σ_trial − σ).
            let ds = [trial[0] - s[0], trial[1] - s[1], trial[2] - s[2]];
            let e = self.e_kpa;
            let nu = self.poisson;
            let dep = [
                (ds[0] - nu * (ds[1] + ds[2])) / e,
                (ds[1] - nu * (ds[0] + ds[2])) / e,
                (ds[2] - nu * (ds[0] + ds[1])) / e,
            ];
            ReturnResult {
                stress: s,
                kind,
                plastic_strain_increment: (2.0 / 3.0 * dot(dep, dep)).sqrt(),
            }
        };

        // Main plane (1, 3).
        let (a13, n13) = plane(0, 2);
        let dn13 = de(n13);
        let f_trial = dot(a13, trial) - two_c;
        let dg = f_trial / dot(a13, dn13);
        let s = [
            trial[0] - dg * dn13[0],
            trial[1] - dg * dn13[1],
            trial[2] - dg * dn13[2],
        ];
        if ordered(s) {
            return finish(s, Return::Plane);
        }
        // Edges: the main-plane result broke the order on one side. σ2 > σ1: the edge σ1 = σ2 (planes
        // (1, 3) and (2, 3), the triaxial-compression meridian); σ3 > σ2: the edge σ2 = σ3 (planes (1, 3)
        // and (1, 2), triaxial extension). The other edge is tried second.
        let compression = [
            (plane(1, 2), Return::EdgeCompression),
            (plane(0, 1), Return::EdgeExtension),
        ];
        let extension = [
            (plane(0, 1), Return::EdgeExtension),
            (plane(1, 2), Return::EdgeCompression),
        ];
        let edges = if s[1] > s[0] { compression } else { extension };
        for ((ab, nb), kind) in edges {
            let dnb = de(nb);
            // [a13·De n13  a13·De nb; ab·De n13  ab·De nb] [γa γb] = [F13, Fb] at the trial state.
            let m = [
                [dot(a13, dn13), dot(a13, dnb)],
                [dot(ab, dn13), dot(ab, dnb)],
            ];
            let rhs = [f_trial, dot(ab, trial) - two_c];
            let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
            if det.abs() < 1e-300 {
                continue;
            }
            let ga = (rhs[0] * m[1][1] - m[0][1] * rhs[1]) / det;
            let gb = (m[0][0] * rhs[1] - m[1][0] * rhs[0]) / det;
            if ga < 0.0 || gb < 0.0 {
                continue;
            }
            let s = [
                trial[0] - ga * dn13[0] - gb * dnb[0],
                trial[1] - ga * dn13[1] - gb * dnb[1],
                trial[2] - ga * dn13[2] - gb * dnb[2],
            ];
            if ordered(s) {
                return finish(s, kind);
            }
        }
        // Apex: perfectly plastic, so the stress is the apex itself.
        let p = self.apex_kpa();
        finish([p, p, p], Return::Apex)
    }
}

/// Principal values of a symmetric 3 x 3 tensor given as Voigt [xx, yy, zz, yz, xz, xy], descending
/// (closed form, trigonometric).
pub fn principal_values(s: &[f64; 6]) -> [f64; 3] {
    let p1 = s[3] * s[3] + s[4] * s[4] + s[5] * s[5];
    let q = (s[0] + s[1] + s[2]) / 3.0;
    let p2 = (s[0] - q).powi(2) + (s[1] - q).powi(2) + (s[2] - q).powi(2) + 2.0 * p1;
    let scale = s.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-300);
    if p2 <= (1e-14 * scale).powi(2) {
        return [q, q, q];
    }
    let p = (p2 / 6.0).sqrt();
    let b = [
        (s[0] - q) / p,
        (s[1] - q) / p,
        (s[2] - q) / p,
        s[3] / p,
        s[4] / p,
        s[5] / p,
    ];
    // det(B) / 2 with B symmetric: [b0 b5 b4; b5 b1 b3; b4 b3 b2].
    let det = b[0] * (b[1] * b[2] - b[3] * b[3]) - b[5] * (b[5] * b[2] - b[3] * b[4])
        + b[4] * (b[5] * b[3] - b[1] * b[4]);
    let r = (det / 2.0).clamp(-1.0, 1.0);
    let phi = r.acos() / 3.0;
    let e1 = q + 2.0 * p * phi.cos();
    let e3 = q + 2.0 * p * (phi + 2.0 * std::f64::consts::PI / 3.0).cos();
    [e1, 3.0 * q - e1 - e3, e3]
}

/// Von Mises equivalent of a Voigt stress [xx, yy, zz, yz, xz, xy].
pub fn von_mises(t: &[f64; 6]) -> f64 {
    (0.5 * ((t[0] - t[1]).powi(2) + (t[1] - t[2]).powi(2) + (t[2] - t[0]).powi(2))
        + 3.0 * (t[3] * t[3] + t[4] * t[4] + t[5] * t[5]))
        .sqrt()
}

/// The full Mohr-Coulomb update of a stress tensor (Voigt): trial → returned, with the spectral
/// decomposition done only when the trial state yields.
pub fn update(m: &MohrCoulomb, trial: &[f64; 6]) -> ([f64; 6], ReturnResult) {
    let pv = principal_values(trial);
    if m.yield_value(pv) <= 0.0 {
        return (
            *trial,
            ReturnResult {
                stress: pv,
                kind: Return::Elastic,
                plastic_strain_increment: 0.0,
            },
        );
    }
    let t = nalgebra::Matrix3::new(
        trial[0], trial[5], trial[4], trial[5], trial[1], trial[3], trial[4], trial[3], trial[2],
    );
    let eig = t.symmetric_eigen();
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let sorted = [
        eig.eigenvalues[order[0]],
        eig.eigenvalues[order[1]],
        eig.eigenvalues[order[2]],
    ];
    let r = m.return_map(sorted);
    // σ = Σ σi vi viᵀ with the trial eigenvectors (isotropy: the return keeps the principal axes).
    let mut out = [0.0; 6];
    for (k, &idx) in order.iter().enumerate() {
        let v = eig.eigenvectors.column(idx);
        let s = r.stress[k];
        out[0] += s * v[0] * v[0];
        out[1] += s * v[1] * v[1];
        out[2] += s * v[2] * v[2];
        out[3] += s * v[1] * v[2];
        out[4] += s * v[0] * v[2];
        out[5] += s * v[0] * v[1];
    }
    (out, r)
}

/// One state of a drained triaxial compression test (compression positive).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TriaxialPoint {
    /// Axial strain, shortening positive.
    pub axial_strain: f64,
    /// Lateral strain, shortening positive (negative: the sample bulges).
    pub lateral_strain: f64,
    /// Axial stress σ1, kPa.
    pub axial_kpa: f64,
    pub kind: Return,
}

/// A triaxial test whose mixed control did not converge.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("the lateral stress did not settle at σ3 = {confining_kpa} kPa")]
pub struct TriaxialError {
    pub confining_kpa: f64,
}

/// Drained triaxial compression at confining stress σc (compression positive) of one material point:
/// strain-controlled axial compression in `steps` increments of `axial_step`, the lateral stresses held at
/// σc (mixed control: Newton on the two equal lateral strain increments with the elastic slope), from the
/// isotropic state σc. Err when the mixed control does not converge (it does for any admissible material).
pub fn triaxial_compression(
    m: &MohrCoulomb,
    confining_kpa: f64,
    axial_step: f64,
    steps: usize,
) -> Result<Vec<TriaxialPoint>, TriaxialError> {
    let d = super::brick::elasticity(m.e_kpa, m.poisson);
    // Tension positive inside the update: the isotropic start is −σc.
    let mut stress = [
        -confining_kpa,
        -confining_kpa,
        -confining_kpa,
        0.0,
        0.0,
        0.0,
    ];
    let (mut axial, mut lateral) = (0.0, 0.0);
    let mut path = Vec::with_capacity(steps);
    let tolerance = 1e-8 * (1.0 + confining_kpa.abs());
    for _ in 0..steps {
        let mut dl = 0.0;
        let mut done = None;
        // Secant steps after a first elastic one: on a yielding point the lateral stress answers the
        // lateral strain far more weakly than elastically, where elastic-slope steps crawl.
        let mut previous: Option<(f64, f64)> = None;
        for _ in 0..200 {
            let de = [dl, dl, -axial_step, 0.0, 0.0, 0.0];
            let mut trial = stress;
            for i in 0..6 {
                for j in 0..6 {
                    trial[i] += d[i][j] * de[j];
                }
            }
            let (out, r) = update(m, &trial);
            let residual = out[0] + confining_kpa;
            if residual.abs() < tolerance {
                done = Some((out, r.kind));
                break;
            }
            let elastic = d[0][0] + d[0][1];
            let slope = match previous {
                Some((x, f)) if (residual - f).abs() > 1e-14 * elastic && dl != x => {
                    (residual - f) / (dl - x)
                }
                _ => elastic,
            };
            previous = Some((dl, residual));
            dl -= residual / slope;
        }
        let (out, kind) = done.ok_or(TriaxialError { confining_kpa })?;
        stress = out;
        axial += axial_step;
        lateral -= dl;
        path.push(TriaxialPoint {
            axial_strain: axial,
            lateral_strain: lateral,
            axial_kpa: -stress[2],
            kind,
        });
    }
    Ok(path)
}

/// σ1 at failure in triaxial compression at σ3 (compression positive): σ3 Kp + 2 c √Kp with
/// Kp = (1 + sin φ) / (1 − sin φ), the closed form of the Mohr-Coulomb criterion on the compression
/// meridian.
pub fn triaxial_failure_kpa(m: &MohrCoulomb, confining_kpa: f64) -> f64 {
    let sp = m.friction_deg.to_radians().sin();
    let kp = (1.0 + sp) / (1.0 - sp);
    confining_kpa * kp + 2.0 * m.cohesion_kpa * kp.sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn soil() -> MohrCoulomb {
        MohrCoulomb {
            e_kpa: 41_000.0,
            poisson: 0.3,
            cohesion_kpa: 23.0,
            friction_deg: 35.0,
            dilation_deg: 17.5,
        }
    }

    fn sorted_desc(mut v: [f64; 3]) -> [f64; 3] {
        v.sort_by(|a, b| b.total_cmp(a));
        v
    }

    #[test]
    fn principal_values_match_nalgebra() {
        let s = [120.0, -40.0, -300.0, 35.0, -80.0, 60.0];
        let m = nalgebra::Matrix3::new(s[0], s[5], s[4], s[5], s[1], s[3], s[4], s[3], s[2]);
        let e = m.symmetric_eigenvalues();
        let want = sorted_desc([e[0], e[1], e[2]]);
        let got = principal_values(&s);
        for i in 0..3 {
            assert!((got[i] - want[i]).abs() < 1e-9, "{got:?} {want:?}");
        }
        assert_eq!(
            principal_values(&[5.0, 5.0, 5.0, 0.0, 0.0, 0.0]),
            [5.0, 5.0, 5.0]
        );
    }

    /// Every return lands on (or, for the apex, at) the surface, keeps the order, and each kind of
    /// return is reached by a trial state built for it.
    #[test]
    fn returns_reach_the_plane_both_edges_and_the_apex() {
        let m = soil();
        let cases = [
            ([-100.0, -300.0, -900.0], Return::Plane),
            // σ2 close to σ3: extension edge.
            ([-50.0, -880.0, -900.0], Return::EdgeExtension),
            // σ1 close to σ2: compression edge.
            ([-40.0, -60.0, -900.0], Return::EdgeCompression),
            // Hydrostatic tension beyond the apex.
            ([200.0, 190.0, 180.0], Return::Apex),
        ];
        for (trial, kind) in cases {
            let r = m.return_map(trial);
            assert_eq!(r.kind, kind, "{trial:?} -> {r:?}");
            let s = r.stress;
            assert!(s[0] >= s[1] - 1e-6 && s[1] >= s[2] - 1e-6, "{s:?}");
            assert!(
                m.yield_value(s).abs() < 1e-6,
                "{trial:?}: F = {}",
                m.yield_value(s)
            );
            match kind {
                Return::EdgeCompression => assert!((s[0] - s[1]).abs() < 1e-6),
                Return::EdgeExtension => assert!((s[1] - s[2]).abs() < 1e-6),
                Return::Apex => {
                    let p = m.apex_kpa();
                    assert!(s.iter().all(|&v| (v - p).abs() < 1e-9));
                }
                _ => {}
            }
            assert!(r.plastic_strain_increment > 0.0);
        }
        // Inside: untouched.
        let r = m.return_map([-100.0, -120.0, -150.0]);
        assert_eq!(r.kind, Return::Elastic);
    }

    /// With associated flow (ψ = φ) the plane return is the closest point in the energy norm: the
    /// correction is parallel to De a, so no other point of the plane is closer. Checked against points
    /// of the plane nearby.
    #[test]
    fn associated_plane_return_is_the_energy_closest_point() {
        let mut m = soil();
        m.dilation_deg = m.friction_deg;
        let trial = [-100.0, -300.0, -900.0];
        let r = m.return_map(trial);
        let (e, nu) = (m.e_kpa, m.poisson);
        let energy = |s: [f64; 3]| {
            let d = [trial[0] - s[0], trial[1] - s[1], trial[2] - s[2]];
            (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
                - 2.0 * nu * (d[0] * d[1] + d[1] * d[2] + d[0] * d[2]))
                / e
        };
        let best = energy(r.stress);
        let sp = m.friction_deg.to_radians().sin();
        for (d1, d2) in [(5.0, 0.0), (-5.0, 0.0), (0.0, 5.0), (0.0, -5.0), (3.0, 3.0)] {
            // Move along the plane: change σ1 and σ2, solve σ3 from F = 0.
            let s1 = r.stress[0] + d1;
            let s2 = r.stress[1] + d2;
            let c2 = 2.0 * m.cohesion_kpa * m.friction_deg.to_radians().cos();
            let s3 = (c2 - s1 * (1.0 + sp)) / (sp - 1.0);
            assert!(m.yield_value([s1, s2, s3]).abs() < 1e-9);
            assert!(energy([s1, s2, s3]) > best);
        }
    }

    /// Drained triaxial compression at confining stress σc: strain-controlled axial compression with the
    /// lateral stresses held at σc. The axial stress must level off at the analytic failure
    /// σ1 = σ3 Kp + 2 c √Kp (compression positive), and the sample dilate at the flow rule's rate.
    #[test]
    fn triaxial_compression_fails_at_the_analytic_stress() {
        let m = soil();
        let kp =
            (1.0 + m.friction_deg.to_radians().sin()) / (1.0 - m.friction_deg.to_radians().sin());
        for confining in [0.0, 50.0, 200.0, 600.0] {
            let failure = confining * kp + 2.0 * m.cohesion_kpa * kp.sqrt();
            assert!((triaxial_failure_kpa(&m, confining) / failure - 1.0).abs() < 1e-12);
            let path = triaxial_compression(&m, confining, 5e-5, 2000).unwrap();
            let peak = path.iter().map(|p| p.axial_kpa).fold(0.0, f64::max);
            let last = path.last().unwrap().axial_kpa;
            let kinds: std::collections::HashSet<Return> = path.iter().map(|p| p.kind).collect();
            assert!(
                (peak - failure).abs() < 1e-3 * failure,
                "σc {confining}: peak {peak} vs analytic {failure}"
            );
            assert!((last - failure).abs() < 1e-3 * failure);
            // Triaxial compression returns to the compression edge (σ1 = σ2, the lateral stresses).
            assert!(kinds.contains(&Return::EdgeCompression), "{kinds:?}");
            // At failure the stress stands still, so the strain increments are plastic: flow on both
            // planes of the edge gives Δεv / Δεa = −2 sin ψ / (1 − sin ψ) (compression positive).
            let (a, b) = (path[1800], path[1999]);
            let volumetric = |p: TriaxialPoint| p.axial_strain + 2.0 * p.lateral_strain;
            let ratio = (volumetric(b) - volumetric(a)) / (b.axial_strain - a.axial_strain);
            let sp = m.dilation_deg.to_radians().sin();
            let want = -2.0 * sp / (1.0 - sp);
            assert!(
                (ratio - want).abs() < 1e-6 * want.abs().max(1.0),
                "σc {confining}: dilatancy {ratio} vs {want}"
            );
        }
    }
}
