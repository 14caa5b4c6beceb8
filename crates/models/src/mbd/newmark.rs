//! Newmark-beta time integration with constant step (seed 4.1, eqs 4.6–4.13; β = 1/4, γ = 1/2: the
//! average-acceleration rule, unconditionally stable and energy-conserving for linear undamped systems).
//!
//! The effective stiffness K̄ = K + a0 M + a1 C is factored once per tire-contact state, and the whole
//! step is folded into one linear map (z' = A_z z + A_v v + A_a a + g + P u' + Q u̇'), so a step is three
//! small dense matrix–vector products. Tire contact is one-sided: after a step, a tire pulling on the road
//! is released and a released tire whose spring would be compressed is put back, and the step is redone
//! with the new contact state (an active-set iteration, exact for this piecewise-linear system). Operators
//! are cached per contact state, so the all-in-contact path keeps its speed.
//!
//! Coefficients (Bathe's form; seed eq 4.10 prints a5 = Δt/2 (γ/β − 1), the standard value is
//! Δt/2 (γ/β − 2), which is 0 for the average-acceleration rule):
//! a0 = 1/(βΔt²), a1 = γ/(βΔt), a2 = 1/(βΔt), a3 = 1/(2β) − 1, a4 = γ/β − 1, a5 = Δt/2 (γ/β − 2).

use std::collections::HashMap;

use nalgebra::DMatrix;

use super::{Model, Role};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NewmarkParams {
    pub dt_s: f64,
    pub beta: f64,
    pub gamma: f64,
}

impl NewmarkParams {
    pub fn average_acceleration(dt_s: f64) -> NewmarkParams {
        NewmarkParams {
            dt_s,
            beta: 0.25,
            gamma: 0.5,
        }
    }
}

/// The folded step for one contact state (row-major dense blocks).
struct StepOperator {
    az: Vec<f64>,
    av: Vec<f64>,
    aa: Vec<f64>,
    g: Vec<f64>,
    p: Vec<f64>,
    q: Vec<f64>,
}

/// Dynamic state: displacement, velocity, acceleration, and which tires touch the road.
#[derive(Debug, Clone, PartialEq)]
pub struct State {
    pub z: Vec<f64>,
    pub v: Vec<f64>,
    pub a: Vec<f64>,
    pub contact: u64,
}

pub struct Integrator<'m> {
    pub model: &'m Model,
    pub params: NewmarkParams,
    c: [f64; 6],
    ops: HashMap<u64, StepOperator>,
    /// (element index, tire index) of the one-sided elements.
    tires: Vec<(usize, usize)>,
    n: usize,
    n_in: usize,
    /// Steps that needed a change of contact state, and active-set iterations that did not settle.
    pub contact_changes: u64,
    pub unsettled: u64,
}

fn to_rows(m: &DMatrix<f64>) -> Vec<f64> {
    let mut out = Vec::with_capacity(m.nrows() * m.ncols());
    for i in 0..m.nrows() {
        for j in 0..m.ncols() {
            out.push(m[(i, j)]);
        }
    }
    out
}

#[inline]
fn matvec_add(out: &mut [f64], a: &[f64], x: &[f64]) {
    let cols = x.len();
    for (i, o) in out.iter_mut().enumerate() {
        let row = &a[i * cols..(i + 1) * cols];
        let mut s = 0.0;
        for (r, xv) in row.iter().zip(x) {
            s += r * xv;
        }
        *o += s;
    }
}

impl<'m> Integrator<'m> {
    pub fn new(model: &'m Model, params: NewmarkParams) -> Integrator<'m> {
        let (dt, b, g) = (params.dt_s, params.beta, params.gamma);
        let c = [
            1.0 / (b * dt * dt),
            g / (b * dt),
            1.0 / (b * dt),
            1.0 / (2.0 * b) - 1.0,
            g / b - 1.0,
            dt / 2.0 * (g / b - 2.0),
        ];
        let tires = model
            .elements
            .iter()
            .enumerate()
            .filter_map(|(i, e)| match e.role {
                Role::Tire(t) => Some((i, t)),
                _ => None,
            })
            .collect();
        Integrator {
            model,
            params,
            c,
            ops: HashMap::new(),
            tires,
            n: model.n(),
            n_in: model.inputs.len(),
            contact_changes: 0,
            unsettled: 0,
        }
    }

    fn build(&self, mask: u64) -> StepOperator {
        let sys = self.model.assemble(mask);
        let (bk, bc) = self.model.input_matrices(mask);
        let [a0, a1, a2, a3, a4, a5] = self.c;
        let keff = &sys.k + &sys.m * a0 + &sys.c * a1;
        // K̄ is symmetric positive definite whenever M is (a0 M dominates), even with every tire airborne.
        let chol = keff
            .cholesky()
            .expect("effective stiffness is SPD for positive masses");
        let solve = |rhs: DMatrix<f64>| chol.solve(&rhs);
        let az = solve(&sys.m * a0 + &sys.c * a1);
        let av = solve(&sys.m * a2 + &sys.c * a4);
        let aa = solve(&sys.m * a3 + &sys.c * a5);
        let g = solve(DMatrix::from_column_slice(
            self.n,
            1,
            sys.f_const.as_slice(),
        ));
        let p = solve(bk);
        let q = solve(bc);
        StepOperator {
            az: to_rows(&az),
            av: to_rows(&av),
            aa: to_rows(&aa),
            g: g.iter().copied().collect(),
            p: to_rows(&p),
            q: to_rows(&q),
        }
    }

    /// A state at static equilibrium on road heights `u` (every tire in contact).
    pub fn static_state(&self, u: &[f64]) -> State {
        let z = self
            .model
            .static_state(u)
            .expect("stiffness with tires on the road is positive definite")
            .iter()
            .copied()
            .collect();
        State {
            z,
            v: vec![0.0; self.n],
            a: vec![0.0; self.n],
            contact: self.model.all_tires(),
        }
    }

    fn advance(&mut self, s: &State, mask: u64, u: &[f64], udot: &[f64], out: &mut State) {
        if !self.ops.contains_key(&mask) {
            let op = self.build(mask);
            self.ops.insert(mask, op);
        }
        let op = &self.ops[&mask];
        let z1 = &mut out.z;
        z1.copy_from_slice(&op.g);
        matvec_add(z1, &op.az, &s.z);
        matvec_add(z1, &op.av, &s.v);
        matvec_add(z1, &op.aa, &s.a);
        if self.n_in > 0 {
            matvec_add(z1, &op.p, u);
            matvec_add(z1, &op.q, udot);
        }
        let [a0, _, a2, a3, _, _] = self.c;
        let (dt, gamma) = (self.params.dt_s, self.params.gamma);
        for i in 0..self.n {
            let acc = a0 * (z1[i] - s.z[i]) - a2 * s.v[i] - a3 * s.a[i];
            out.a[i] = acc;
            out.v[i] = s.v[i] + dt * ((1.0 - gamma) * s.a[i] + gamma * acc);
        }
        out.contact = mask;
    }

    /// One step to road heights `u` and rates `udot` at the new time; `next` receives the new state.
    pub fn step(&mut self, s: &State, u: &[f64], udot: &[f64], next: &mut State) {
        let mut mask = s.contact;
        for iteration in 0..16 {
            self.advance(s, mask, u, udot, next);
            let mut wanted = mask;
            for &(ei, t) in &self.tires {
                let e = &self.model.elements[ei];
                let (d, dd) = self.model.extension(e, &next.z, &next.v, u, udot);
                let bit = 1u64 << t;
                // One criterion both ways, the force the tire would carry: in contact it stays while that
                // force is compressive; off the road it lands when it reaches into the road and the force
                // would be compressive. Landing on reach alone chattered where the spring was still
                // compressed but the damper pulled (a released tire landed, pulled, was released, ...) until
                // the iterations ran out and a tensile force stood.
                let compressive = -(e.k_n_per_m * d + e.c_ns_per_m * dd) >= 0.0;
                if mask & bit != 0 {
                    if !compressive {
                        wanted &= !bit;
                    }
                } else if d < 0.0 && compressive {
                    wanted |= bit;
                }
            }
            if wanted == mask {
                if iteration > 0 {
                    self.contact_changes += 1;
                }
                return;
            }
            mask = wanted;
        }
        self.unsettled += 1;
    }
}
