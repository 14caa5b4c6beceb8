//! Multibody truck–road models (seed sections 3 and 4): an assembler that builds M, C, K and the road
//! input terms from a description, a Newmark-beta integrator with one-sided tire contact, and the truck
//! models built with them (`trucks`).
//!
//! A model is a list of degrees of freedom (a mass or a rotary inertia each, vertical z up, rotations
//! positive nose-up / left-side-up) and spring–damper elements. An element's extension is linear in the
//! DOFs and, for tires, in the road height under the tire:
//!   δ = Σ a_i q_i + b u_road,        energy ½ k δ², dissipation ½ c δ̇²,
//! so K = Σ k a aᵀ and C = Σ c a aᵀ are symmetric by construction (ERRATA 3: the printed matrices 3.41–3.43
//! and 3.61–3.62 are incomplete; these are derived from the energies 3.14–3.16). The element force,
//! positive in compression, is −(k δ + c δ̇).

pub mod newmark;
pub mod response;
pub mod trucks;

use nalgebra::{DMatrix, DVector};

/// Standard gravity, m/s^2.
pub const G: f64 = 9.81;

#[derive(Debug, Clone, PartialEq)]
pub struct Dof {
    pub name: String,
    /// kg, or kg m^2 for a rotation.
    pub inertia: f64,
    /// Whether gravity acts on it (translations), with the mass as weight.
    pub weighted: bool,
}

/// What an element stands for, so outputs can be named and tire forces found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// A suspension strut; the index names it in the model's strut list.
    Strut(usize),
    /// A tire; one-sided contact. The index names it in the model's tire list.
    Tire(usize),
    /// Anything else (body mount, road layers).
    Other,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Element {
    pub name: String,
    pub k_n_per_m: f64,
    pub c_ns_per_m: f64,
    /// (dof index, coefficient) of the extension.
    pub terms: Vec<(usize, f64)>,
    /// Road input: (input channel, coefficient). Channel = a tire's road track point.
    pub input: Option<(usize, f64)>,
    pub role: Role,
}

/// Where each road input channel reads the road: track and distance behind the front axle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InputChannel {
    pub track: usize,
    pub offset_m: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    pub name: String,
    pub dofs: Vec<Dof>,
    pub elements: Vec<Element>,
    pub inputs: Vec<InputChannel>,
    pub strut_names: Vec<String>,
    pub tire_names: Vec<String>,
    /// Effective bearing area of each strut, m^2 (strut pressure = force / area).
    pub strut_areas_m2: Vec<f64>,
    /// Extra constant forces (N or N m) on DOFs besides gravity.
    pub extra_loads: Vec<(usize, f64)>,
}

/// The assembled system matrices.
#[derive(Debug, Clone)]
pub struct System {
    pub m: DMatrix<f64>,
    pub c: DMatrix<f64>,
    pub k: DMatrix<f64>,
    /// Constant loads: gravity on every weighted DOF plus `extra_loads`.
    pub f_const: DVector<f64>,
}

impl Model {
    pub fn n(&self) -> usize {
        self.dofs.len()
    }

    pub fn dof(&self, name: &str) -> Option<usize> {
        self.dofs.iter().position(|d| d.name == name)
    }

    /// Assemble M, C, K with the one-sided elements whose bit in `active` is set (all others always).
    pub fn assemble(&self, active: u64) -> System {
        let n = self.n();
        let mut m = DMatrix::zeros(n, n);
        let mut c = DMatrix::zeros(n, n);
        let mut k = DMatrix::zeros(n, n);
        let mut f = DVector::zeros(n);
        for (i, d) in self.dofs.iter().enumerate() {
            m[(i, i)] = d.inertia;
            if d.weighted {
                f[i] -= d.inertia * G;
            }
        }
        for &(i, v) in &self.extra_loads {
            f[i] += v;
        }
        for e in &self.elements {
            if let Role::Tire(t) = e.role {
                if active & (1 << t) == 0 {
                    continue;
                }
            }
            for &(i, ai) in &e.terms {
                for &(j, aj) in &e.terms {
                    k[(i, j)] += e.k_n_per_m * ai * aj;
                    c[(i, j)] += e.c_ns_per_m * ai * aj;
                }
            }
        }
        System {
            m,
            c,
            k,
            f_const: f,
        }
    }

    /// Mask with every tire in contact.
    pub fn all_tires(&self) -> u64 {
        (1u64 << self.tire_names.len()) - 1
    }

    /// Input force per unit road height and per unit road velocity for each channel (n x channels):
    /// an element with input b contributes −k a b (and −c a b).
    pub fn input_matrices(&self, active: u64) -> (DMatrix<f64>, DMatrix<f64>) {
        let n = self.n();
        let mut bk = DMatrix::zeros(n, self.inputs.len());
        let mut bc = DMatrix::zeros(n, self.inputs.len());
        for e in &self.elements {
            let Some((ch, b)) = e.input else { continue };
            if let Role::Tire(t) = e.role {
                if active & (1 << t) == 0 {
                    continue;
                }
            }
            for &(i, ai) in &e.terms {
                bk[(i, ch)] -= e.k_n_per_m * ai * b;
                bc[(i, ch)] -= e.c_ns_per_m * ai * b;
            }
        }
        (bk, bc)
    }

    /// Static equilibrium with every tire on the road at heights `u`: K z = F_const + Bk u.
    pub fn static_state(&self, u: &[f64]) -> Option<DVector<f64>> {
        let sys = self.assemble(self.all_tires());
        let (bk, _) = self.input_matrices(self.all_tires());
        let rhs = &sys.f_const + &bk * DVector::from_column_slice(u);
        sys.k.cholesky().map(|ch| ch.solve(&rhs))
    }

    /// Extension and its rate of element `e`.
    pub fn extension(
        &self,
        e: &Element,
        z: &[f64],
        v: &[f64],
        u: &[f64],
        udot: &[f64],
    ) -> (f64, f64) {
        let mut d = 0.0;
        let mut dd = 0.0;
        for &(i, a) in &e.terms {
            d += a * z[i];
            dd += a * v[i];
        }
        if let Some((ch, b)) = e.input {
            d += b * u[ch];
            dd += b * udot[ch];
        }
        (d, dd)
    }

    /// Element force, positive in compression.
    pub fn element_force(&self, e: &Element, z: &[f64], v: &[f64], u: &[f64], udot: &[f64]) -> f64 {
        let (d, dd) = self.extension(e, z, v, u, udot);
        -(e.k_n_per_m * d + e.c_ns_per_m * dd)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two_mass() -> Model {
        Model {
            name: "test".into(),
            dofs: vec![
                Dof {
                    name: "a".into(),
                    inertia: 10.0,
                    weighted: true,
                },
                Dof {
                    name: "b".into(),
                    inertia: 2.0,
                    weighted: true,
                },
            ],
            elements: vec![
                Element {
                    name: "ab".into(),
                    k_n_per_m: 100.0,
                    c_ns_per_m: 1.0,
                    terms: vec![(0, 1.0), (1, -1.0)],
                    input: None,
                    role: Role::Strut(0),
                },
                Element {
                    name: "tire".into(),
                    k_n_per_m: 1000.0,
                    c_ns_per_m: 2.0,
                    terms: vec![(1, 1.0)],
                    input: Some((0, -1.0)),
                    role: Role::Tire(0),
                },
            ],
            inputs: vec![InputChannel {
                track: 0,
                offset_m: 0.0,
            }],
            strut_names: vec!["s".into()],
            tire_names: vec!["t".into()],
            strut_areas_m2: vec![0.1],
            extra_loads: vec![],
        }
    }

    #[test]
    fn elements_assemble_into_symmetric_matrices_and_static_loads_balance() {
        let m = two_mass();
        let s = m.assemble(m.all_tires());
        assert_eq!(s.k, s.k.transpose());
        assert_eq!(s.k[(0, 0)], 100.0);
        assert_eq!(s.k[(1, 1)], 1100.0);
        assert_eq!(s.k[(0, 1)], -100.0);
        let z = m.static_state(&[0.0]).unwrap();
        let zs: Vec<f64> = z.iter().copied().collect();
        // The tire carries the whole weight, the strut the upper mass.
        let tire = m.element_force(&m.elements[1], &zs, &[0.0; 2], &[0.0], &[0.0]);
        let strut = m.element_force(&m.elements[0], &zs, &[0.0; 2], &[0.0], &[0.0]);
        assert!((tire - 12.0 * G).abs() < 1e-9, "{tire}");
        assert!((strut - 10.0 * G).abs() < 1e-9, "{strut}");
        // Raising the road by 1 cm raises both masses by 1 cm at equilibrium.
        let up = m.static_state(&[0.01]).unwrap();
        assert!((up[0] - z[0] - 0.01).abs() < 1e-12 && (up[1] - z[1] - 0.01).abs() < 1e-12);
    }
}
