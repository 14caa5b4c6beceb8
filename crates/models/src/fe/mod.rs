//! A 3-D finite-element haul road: a quarter block of the road (symmetry planes x = 0 and y = 0) meshed
//! with B-bar bricks, layers elastic or Mohr-Coulomb elastoplastic, a gravity (geostatic) step and then a
//! tire load on a contact patch, solved by load stepping with modified Newton iterations on the factored
//! elastic stiffness and automatic cut-back. No I/O; `road.rs` builds problems and reports results.
//!
//! Units: m, kN, kPa. z is depth (positive down). Reported strains, stresses and deflections are what the
//! tire adds to the geostatic state (total minus the state after gravity), like layered elastic theory;
//! equivalent plastic strains are totals.

pub mod brick;
pub mod mesh;
pub mod mohr_coulomb;
pub mod sparse;

use std::collections::{BTreeMap, HashMap};

use crate::pavement::RoadLayer;
use brick::{elasticity, point_strain, BrickKinematics};
use mesh::{graded_axis, layered_depth_axis, BrickMesh};
use mohr_coulomb::MohrCoulomb;
use sparse::{CgLimit, Dofs, LinearSolver, SolverKind, UpperMatrix};

const GRAVITY: f64 = 9.806_65;

/// Why a finite-element road problem could not be solved.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FeError {
    /// The problem as given cannot be meshed or loaded (the message says which input).
    #[error("{0}")]
    Invalid(String),
    #[error("the road does not carry its own weight (the geostatic step failed to converge)")]
    Geostatic,
    /// The linear solver failed (the message says how).
    #[error("{0}")]
    Solver(String),
}

/// How a face of the road block is held: the far sides (x = length/2, y = width/2) and the bottom are set
/// apart, so that e.g. roller sides over a fixed bottom, a common verification case, can be modelled.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Support {
    /// All displacements fixed (seed section 5.7: sides and bottom).
    Fixed,
    /// Only the normal displacement fixed.
    Rollers,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Patch {
    Circle,
    /// A rectangle of the patch area with length (along the road, x) / width (across, y) = aspect.
    Rectangle {
        aspect: f64,
    },
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TireLoad {
    /// Force of one tire, kN.
    pub force_kn: f64,
    /// Contact pressure (the inflation pressure), kPa; the patch area is force / pressure.
    pub pressure_kpa: f64,
    pub patch: Patch,
    /// A dual set: two tires side by side across the road, centres this far apart (m).
    pub dual_spacing_m: Option<f64>,
}

impl TireLoad {
    pub fn area_m2(&self) -> f64 {
        self.force_kn / self.pressure_kpa
    }

    /// Half extents (x, y) of the patch's bounding box.
    pub fn half_extent(&self) -> [f64; 2] {
        match self.patch {
            Patch::Circle => {
                let a = (self.area_m2() / std::f64::consts::PI).sqrt();
                [a, a]
            }
            Patch::Rectangle { aspect } => {
                let l = (self.area_m2() * aspect).sqrt();
                [l / 2.0, self.area_m2() / l / 2.0]
            }
        }
    }

    /// Centre of the tire in the quarter block (the other tires are its mirror images).
    pub fn centre_y(&self) -> f64 {
        self.dual_spacing_m.map_or(0.0, |s| s / 2.0)
    }

    fn covers(&self, x: f64, y: f64) -> bool {
        let dy = y - self.centre_y();
        let [hx, hy] = self.half_extent();
        match self.patch {
            Patch::Circle => x * x + dy * dy <= hx * hx,
            Patch::Rectangle { .. } => x.abs() <= hx && dy.abs() <= hy,
        }
    }

    /// The share of the total tire force that the quarter block carries.
    fn quarter_force_kn(&self) -> f64 {
        match self.dual_spacing_m {
            // One tire centred on both symmetry planes: a quarter of it.
            None => self.force_kn / 4.0,
            // Two tires mirrored across y = 0, each centred on x = 0: half of one.
            Some(_) => self.force_kn / 2.0,
        }
    }
}

/// Mesh grading: element size under the tire, growth ratio away from it, largest element.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeshSpec {
    pub fine_h_m: f64,
    pub growth: f64,
    pub max_h_m: f64,
}

impl MeshSpec {
    /// `coarse` (0.6 m under the tire), `medium` (0.3 m, the seed's resolution, Table 5.7), `fine`
    /// (0.15 m), all graded away from the tire; `uniform` is 0.3 m everywhere, like the seed's own mesh
    /// (its quarter has about a quarter of the seed's 407,592 elements).
    pub fn preset(name: &str) -> Option<MeshSpec> {
        if name == "uniform" {
            return Some(MeshSpec {
                fine_h_m: 0.3,
                growth: 1.0,
                max_h_m: 0.3,
            });
        }
        let fine_h_m = match name {
            "coarse" => 0.6,
            "medium" => 0.3,
            "fine" => 0.15,
            _ => return None,
        };
        Some(MeshSpec {
            fine_h_m,
            growth: 1.3,
            max_h_m: 5.0,
        })
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepControl {
    /// First load increment as a fraction of the tire load.
    pub first_increment: f64,
    /// Smallest increment before giving up.
    pub min_increment: f64,
    /// Convergence: out-of-balance force norm / applied force norm.
    pub tolerance: f64,
    pub max_iterations: usize,
    /// Newton iterations of the whole solve (the geostatic step and every increment together); the load
    /// path stops where it is when they are spent. A road that converges takes far fewer (the seed section
    /// at 3,000 kN on the fine mesh: 78), so this changes no converged answer; without it an
    /// ill-conditioned or collapsing section (Poisson's ratio 0.4999999, a 1 MPa subgrade under a 1,000 kN
    /// tire) cut back for 1,800-3,200 iterations and 80-180 s on the fine mesh before it gave up (#37).
    pub max_total_iterations: usize,
}

impl Default for StepControl {
    fn default() -> Self {
        StepControl {
            first_increment: 0.25,
            min_increment: 1.0 / 256.0,
            tolerance: 1e-4,
            max_iterations: 200,
            max_total_iterations: 600,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct FeProblem {
    /// Top down; the bottom of the last layer is the bottom of the block.
    pub layers: Vec<RoadLayer>,
    /// Full road block length (x) and width (y), m (seed Table 5.6: 100 x 15); the model is the quarter.
    pub length_m: f64,
    pub width_m: f64,
    /// The far sides' support.
    pub sides: Support,
    /// The bottom's support.
    pub bottom: Support,
    pub load: TireLoad,
    pub mesh: MeshSpec,
    /// Mohr-Coulomb layers (else linear elastic).
    pub plastic: bool,
    pub solver: SolverKind,
    /// Elimination order for the direct solver.
    pub ordering: Ordering,
    pub steps: StepControl,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ordering {
    /// Geometric nested dissection of the structured mesh (the default; far less fill in 3-D).
    NestedDissection,
    /// faer's approximate minimum degree.
    Amd,
}

/// Why the load path stopped short of the full load.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Shortfall {
    /// An increment failed to converge and the next, half as large, would be below `min_increment`.
    Cutback,
    /// The Newton budget (`StepControl.max_total_iterations`) was spent.
    NewtonBudget,
    /// Conjugate gradients spent the solve's budget (`sparse::pcg_iteration_budget`) before a linear
    /// solve converged.
    LinearSolver { iterations: usize },
}

#[derive(Debug, Clone, PartialEq)]
pub struct Increment {
    /// Tire load factor reached (0 for the gravity step).
    pub load_factor: f64,
    pub iterations: usize,
    /// Final out-of-balance norm / applied force norm.
    pub residual: f64,
    pub converged: bool,
}

#[derive(Debug, Clone)]
pub struct FeSolution {
    pub mesh: BrickMesh,
    pub dofs: usize,
    pub nonzeros: usize,
    /// Node displacements from the tire (total − geostatic), m, 3 per node.
    pub displacement: Vec<[f64; 3]>,
    /// Element-mean strain from the tire (compatible strain at the centroid), Voigt.
    pub strain: Vec<[f64; 6]>,
    /// Element-mean stress from the tire (total − geostatic), kPa, Voigt.
    pub stress: Vec<[f64; 6]>,
    /// Element-mean total stress (geostatic + tire), kPa, Voigt.
    pub total_stress: Vec<[f64; 6]>,
    /// Largest equivalent plastic strain of the element's Gauss points.
    pub plastic_strain: Vec<f64>,
    /// Share of the element's Gauss points that have yielded (0 to 1).
    pub plastic_share: Vec<f64>,
    /// Gauss points whose last return was plastic.
    pub plastic_points: usize,
    /// Largest yield function value over all Gauss points after the last return (≤ 0 up to round-off).
    pub max_yield_value_kpa: f64,
    pub increments: Vec<Increment>,
    /// The tire load factor reached (1 when the full load was carried).
    pub load_factor: f64,
    /// Why the load factor stopped below 1 (None when the full load was carried).
    pub shortfall: Option<Shortfall>,
    /// Vertical load of the tire(s) on the quarter block, and the vertical reactions it causes, kN.
    pub applied_kn: f64,
    pub reaction_kn: f64,
    pub solver_iterations: usize,
    /// Stored values of the Cholesky factor (None for conjugate gradients).
    pub factor_nonzeros: Option<usize>,
    /// Time to factor (or prepare) the stiffness, s.
    pub factor_seconds: f64,
}

impl FeSolution {
    /// Newton iterations of the whole solve (the geostatic step and every increment).
    pub fn newton_iterations(&self) -> usize {
        self.increments.iter().map(|i| i.iterations).sum()
    }

    pub fn node_displacement(&self, i: usize, j: usize, k: usize) -> [f64; 3] {
        self.displacement[self.mesh.node(i, j, k)]
    }

    /// Yielded volume of element e over the whole road (the quarter block mirrored four times), m³.
    pub fn yielded_volume_m3(&self, e: usize) -> f64 {
        let h = self.mesh.element_size(e);
        4.0 * self.plastic_share[e] * h[0] * h[1] * h[2]
    }
}

/// Build the mesh for a problem: fine under the patch (to 1.5 patch half-widths from its centre), graded
/// out to the quarter block's sides and through each layer.
pub fn build_mesh(p: &FeProblem) -> BrickMesh {
    let [hx, hy] = p.load.half_extent();
    let m = p.mesh;
    let xs = graded_axis(p.length_m / 2.0, m.fine_h_m, 1.5 * hx, m.growth, m.max_h_m);
    let ys = graded_axis(
        p.width_m / 2.0,
        m.fine_h_m,
        p.load.centre_y() + 1.5 * hy,
        m.growth,
        m.max_h_m,
    );
    let thicknesses: Vec<f64> = p.layers.iter().map(|l| l.thickness_m).collect();
    let zs = layered_depth_axis(&thicknesses, m.fine_h_m, m.growth, m.max_h_m);
    let mut tops = vec![0.0];
    for t in &thicknesses[..thicknesses.len() - 1] {
        tops.push(tops.last().unwrap() + t);
    }
    BrickMesh::new(xs, ys, zs, &tops)
}

fn validate(p: &FeProblem) -> Result<(), FeError> {
    if p.layers.is_empty() {
        return Err(FeError::Invalid("the road section has no layers".into()));
    }
    for (i, l) in p.layers.iter().enumerate() {
        if !(l.thickness_m > 0.0 && l.e_mpa > 0.0 && l.poisson > 0.0 && l.poisson < 0.5) {
            return Err(FeError::Invalid(format!(
                "layer {}: thickness and modulus must be positive and Poisson's ratio in (0, 0.5)",
                i + 1
            )));
        }
        if p.plastic
            && !(l.friction_deg >= 0.0
                && l.dilation_deg >= 0.0
                && l.dilation_deg <= l.friction_deg
                && l.cohesion_kpa >= 0.0
                && l.friction_deg < 90.0)
        {
            return Err(FeError::Invalid(format!(
                "layer {}: Mohr-Coulomb needs cohesion >= 0 and 0 <= dilation <= friction < 90 degrees (with --layers, give all seven fields)",
                i + 1
            )));
        }
    }
    let l = &p.load;
    if !(l.force_kn > 0.0 && l.pressure_kpa > 0.0) {
        return Err(FeError::Invalid(
            "the tire force and contact pressure must be positive".into(),
        ));
    }
    let [hx, hy] = l.half_extent();
    if let Some(s) = l.dual_spacing_m {
        if s / 2.0 <= hy {
            return Err(FeError::Invalid(format!(
                "dual spacing {s} m: the two contact patches ({:.2} m wide) would overlap",
                2.0 * hy
            )));
        }
    }
    if 3.0 * hx > p.length_m / 2.0 || l.centre_y() + 3.0 * hy > p.width_m / 2.0 {
        return Err(FeError::Invalid(
            "the road block is too small for the contact patch".into(),
        ));
    }
    if !(p.mesh.fine_h_m > 0.0 && p.mesh.growth >= 1.0 && p.mesh.max_h_m >= p.mesh.fine_h_m) {
        return Err(FeError::Invalid(
            "mesh: fine size > 0, growth >= 1 and max size >= fine size".into(),
        ));
    }
    Ok(())
}

/// Consistent nodal forces (z, down) of the contact pressure on the surface, scaled so their sum is
/// exactly the quarter block's share of the tire force (the patch outline is resolved by sampling each
/// surface face on a 10 x 10 grid).
fn tire_forces(mesh: &BrickMesh, load: &TireLoad) -> Result<Vec<(usize, f64)>, FeError> {
    // Ordered by node, so the total below is summed in the same order on every run (a HashMap's order
    // changes from process to process, and with it the last bits of every result: #39).
    let mut f: BTreeMap<usize, f64> = BTreeMap::new();
    let [ex, ey, _] = mesh.elements_per_axis();
    const S: usize = 10;
    for j in 0..ey {
        for i in 0..ex {
            let (x0, x1, y0, y1) = (mesh.xs[i], mesh.xs[i + 1], mesh.ys[j], mesh.ys[j + 1]);
            let da = (x1 - x0) * (y1 - y0) / (S * S) as f64;
            let mut corner = [0.0; 4];
            for a in 0..S {
                for b in 0..S {
                    let u = (a as f64 + 0.5) / S as f64;
                    let v = (b as f64 + 0.5) / S as f64;
                    if load.covers(x0 + u * (x1 - x0), y0 + v * (y1 - y0)) {
                        let w = load.pressure_kpa * da;
                        corner[0] += w * (1.0 - u) * (1.0 - v);
                        corner[1] += w * u * (1.0 - v);
                        corner[2] += w * (1.0 - u) * v;
                        corner[3] += w * u * v;
                    }
                }
            }
            for (c, v) in corner.iter().enumerate() {
                if *v != 0.0 {
                    *f.entry(mesh.node(i + (c & 1), j + (c >> 1), 0))
                        .or_default() += v;
                }
            }
        }
    }
    let total: f64 = f.values().sum();
    if !(total > 0.0) {
        return Err(FeError::Invalid(format!(
            "the contact patch ({:.3} m) is too small for the mesh to resolve; use a finer mesh",
            2.0 * load.half_extent()[0]
        )));
    }
    let scale = load.quarter_force_kn() / total;
    Ok(f.into_iter().map(|(n, v)| (n, v * scale)).collect())
}

/// Solve a problem. Errors: invalid input, a singular stiffness, a linear solver failure.
pub fn solve(p: &FeProblem) -> Result<FeSolution, FeError> {
    // Validated before the mesh is built from it (and again in `solve_on`, microseconds).
    validate(p)?;
    solve_on(p, build_mesh(p))
}

/// `solve` on a mesh already built by `build_mesh(p)` (callers that size a budget by the mesh build it once).
pub fn solve_on(p: &FeProblem, mesh: BrickMesh) -> Result<FeSolution, FeError> {
    validate(p)?;
    let [nx, ny, nz] = mesh.nodes_per_axis();
    let (sides, bottom) = (p.sides, p.bottom);
    let dofs = Dofs::new(mesh.node_count(), |n, c| {
        let [i, j, k] = mesh.node_ijk(n);
        let sym = (i == 0 && c == 0) || (j == 0 && c == 1);
        let side = match sides {
            Support::Fixed => i == nx - 1 || j == ny - 1,
            Support::Rollers => (i == nx - 1 && c == 0) || (j == ny - 1 && c == 1),
        };
        let base = match bottom {
            Support::Fixed => k == nz - 1,
            Support::Rollers => k == nz - 1 && c == 2,
        };
        sym || side || base
    });

    // Materials and per-element kinematics (shared by elements of one size and layer).
    let elastic: Vec<[[f64; 6]; 6]> = p
        .layers
        .iter()
        .map(|l| elasticity(l.e_mpa * 1000.0, l.poisson))
        .collect();
    let plastic: Vec<MohrCoulomb> = p
        .layers
        .iter()
        .map(|l| MohrCoulomb {
            e_kpa: l.e_mpa * 1000.0,
            poisson: l.poisson,
            cohesion_kpa: l.cohesion_kpa,
            friction_deg: l.friction_deg,
            dilation_deg: l.dilation_deg,
        })
        .collect();
    let ne = mesh.element_count();
    let mut kinematics: Vec<BrickKinematics> = Vec::new();
    let mut kin_of: Vec<u32> = Vec::with_capacity(ne);
    let mut stiffness: Vec<Vec<f64>> = Vec::new();
    let mut kin_key: HashMap<([u64; 3], usize), u32> = HashMap::new();
    let mut k_upper = UpperMatrix::pattern(&mesh, &dofs);
    for e in 0..ne {
        let h = mesh.element_size(e);
        let layer = mesh.element_layer(e);
        let key = ([h[0].to_bits(), h[1].to_bits(), h[2].to_bits()], layer);
        let id = *kin_key.entry(key).or_insert_with(|| {
            let kin = BrickKinematics::new(h);
            stiffness.push(kin.stiffness(&elastic[layer]));
            kinematics.push(kin);
            (kinematics.len() - 1) as u32
        });
        kin_of.push(id);
        k_upper.scatter(&element_equations(&mesh, &dofs, e), &stiffness[id as usize]);
    }
    let nonzeros = k_upper.nnz();
    let order = match p.ordering {
        Ordering::NestedDissection => Some(sparse::nested_dissection(&mesh, &dofs)),
        Ordering::Amd => None,
    };
    let t = std::time::Instant::now();
    let solver = LinearSolver::new(k_upper, p.solver, order.as_deref())?;
    let factor_seconds = t.elapsed().as_secs_f64();
    let factor_nonzeros = match &solver {
        LinearSolver::Cholesky(f) => Some(f.factor_nonzeros()),
        LinearSolver::Pcg { .. } => None,
    };

    // External loads on all node dofs: gravity and the tire.
    let nn = mesh.node_count();
    let mut gravity = vec![0.0; 3 * nn];
    for e in 0..ne {
        let h = mesh.element_size(e);
        let w =
            p.layers[mesh.element_layer(e)].density_kg_m3 * GRAVITY / 1000.0 * h[0] * h[1] * h[2]
                / 8.0;
        for n in mesh.element_nodes(e) {
            gravity[3 * n + 2] += w;
        }
    }
    let mut tire = vec![0.0; 3 * nn];
    for (n, f) in tire_forces(&mesh, &p.load)? {
        tire[3 * n + 2] += f;
    }

    let mut state = State {
        mesh: &mesh,
        dofs: &dofs,
        kin: &kinematics,
        kin_of: &kin_of,
        elastic: &elastic,
        plastic: if p.plastic { Some(&plastic) } else { None },
        u: vec![0.0; 3 * nn],
        stress: vec![[0.0; 6]; ne * 8],
        alpha: vec![0.0; ne * 8],
        plastic_points: 0,
        max_yield: f64::NEG_INFINITY,
    };
    let mut increments = Vec::new();
    // A linear problem needs one increment per load.
    let steps = if p.plastic {
        p.steps
    } else {
        StepControl {
            first_increment: 1.0,
            ..p.steps
        }
    };

    // Geostatic step: the at-rest (K0) stress of a laterally confined elastic layer stack,
    // σz = −Σ ρ g dz and σx = σy = ν / (1 − ν) σz, in equilibrium with gravity, then equilibrium
    // iterations at full gravity (ABAQUS's *GEOSTATIC practice). Ramping gravity onto a block with fixed
    // sides instead would hang the soil from the walls and yield it there, a boundary artefact.
    for e in 0..ne {
        let layer = mesh.element_layer(e);
        let k0 = p.layers[layer].poisson / (1.0 - p.layers[layer].poisson);
        let [_, _, zc] = mesh.element_centroid(e);
        let hz = mesh.element_size(e)[2];
        for q in 0..8 {
            let z = zc + brick::gauss_points()[q][2] * hz / 2.0;
            let sz = -overburden_kpa(&p.layers, z);
            state.stress[8 * e + q] = [k0 * sz, k0 * sz, sz, 0.0, 0.0, 0.0];
        }
    }
    let zero = vec![0.0; 3 * nn];
    let (reached, shortfall) = state.load_path(&solver, &gravity, &zero, steps, &mut increments);
    if reached < 1.0 {
        return Err(match shortfall {
            Some(Shortfall::LinearSolver { iterations }) => FeError::Solver(format!(
                "conjugate gradients spent the solve's budget in the gravity step, after {iterations} \
                 iterations (an ill-conditioned section; a direct solver does not depend on its \
                 conditioning)"
            )),
            _ => FeError::Geostatic,
        });
    }
    for inc in increments.iter_mut() {
        inc.load_factor = 0.0;
    }
    let u_geo = state.u.clone();
    let stress_geo = state.stress.clone();
    let f_int_geo = state.internal_force_all();

    // The tire, in increments on top of gravity.
    let (load_factor, shortfall) =
        state.load_path(&solver, &gravity, &tire, steps, &mut increments);
    let f_int = state.internal_force_all();

    // Outputs.
    let displacement: Vec<[f64; 3]> = (0..nn)
        .map(|n| {
            [
                state.u[3 * n] - u_geo[3 * n],
                state.u[3 * n + 1] - u_geo[3 * n + 1],
                state.u[3 * n + 2] - u_geo[3 * n + 2],
            ]
        })
        .collect();
    let mut strain = Vec::with_capacity(ne);
    let mut stress = Vec::with_capacity(ne);
    let mut total_stress = Vec::with_capacity(ne);
    let mut plastic_strain = Vec::with_capacity(ne);
    let mut plastic_share = Vec::with_capacity(ne);
    for e in 0..ne {
        let nodes = mesh.element_nodes(e);
        let mut ue = [0.0; 24];
        for (l, &n) in nodes.iter().enumerate() {
            ue[3 * l..3 * l + 3].copy_from_slice(&displacement[n]);
        }
        strain.push(point_strain(mesh.element_size(e), [0.0; 3], &ue));
        let mut s = [0.0; 6];
        let mut t = [0.0; 6];
        for q in 0..8 {
            for c in 0..6 {
                t[c] += state.stress[8 * e + q][c] / 8.0;
                s[c] += (state.stress[8 * e + q][c] - stress_geo[8 * e + q][c]) / 8.0;
            }
        }
        stress.push(s);
        total_stress.push(t);
        let alpha = &state.alpha[8 * e..8 * e + 8];
        plastic_strain.push(alpha.iter().cloned().fold(0.0, f64::max));
        plastic_share.push(alpha.iter().filter(|&&a| a > 0.0).count() as f64 / 8.0);
    }
    // Vertical reactions from the tire: internal forces at constrained z dofs, tire state minus geostatic.
    // Internal forces sum to zero over all nodes, so the supports push up with minus their sum over the
    // constrained dofs.
    let reaction_kn: f64 = -(0..nn)
        .filter(|&n| dofs.equation[3 * n + 2].is_none())
        .map(|n| f_int[3 * n + 2] - f_int_geo[3 * n + 2])
        .sum::<f64>();
    let applied_kn = load_factor * tire.iter().skip(2).step_by(3).sum::<f64>();
    Ok(FeSolution {
        dofs: dofs.count,
        nonzeros,
        displacement,
        strain,
        stress,
        total_stress,
        plastic_strain,
        plastic_share,
        plastic_points: state.plastic_points,
        max_yield_value_kpa: state.max_yield,
        increments,
        load_factor,
        shortfall,
        applied_kn,
        reaction_kn,
        solver_iterations: solver.iterations(),
        factor_nonzeros,
        factor_seconds,
        mesh,
    })
}

/// Vertical stress of the overburden at depth z, kPa.
fn overburden_kpa(layers: &[RoadLayer], z: f64) -> f64 {
    let mut top = 0.0;
    let mut s = 0.0;
    for l in layers {
        let dz = (z - top).clamp(0.0, l.thickness_m);
        s += l.density_kg_m3 * GRAVITY / 1000.0 * dz;
        top += l.thickness_m;
    }
    s
}

fn element_equations(mesh: &BrickMesh, dofs: &Dofs, e: usize) -> [Option<usize>; 24] {
    let mut eqs = [None; 24];
    for (l, n) in mesh.element_nodes(e).iter().enumerate() {
        for c in 0..3 {
            eqs[3 * l + c] = dofs.equation[3 * n + c];
        }
    }
    eqs
}

/// The converged state and what a Newton iteration needs.
struct State<'a> {
    mesh: &'a BrickMesh,
    dofs: &'a Dofs,
    kin: &'a [BrickKinematics],
    kin_of: &'a [u32],
    elastic: &'a [[[f64; 6]; 6]],
    plastic: Option<&'a [MohrCoulomb]>,
    /// Displacements of every node dof (constrained ones stay 0).
    u: Vec<f64>,
    /// Converged stress and equivalent plastic strain per Gauss point (8 per element).
    stress: Vec<[f64; 6]>,
    alpha: Vec<f64>,
    plastic_points: usize,
    max_yield: f64,
}

impl State<'_> {
    /// Stresses for displacements `u` from the converged state, and the internal forces on all node dofs.
    /// Returns (stress, alpha, internal force, plastic points, max yield value).
    fn trial(&self, u: &[f64]) -> (Vec<[f64; 6]>, Vec<f64>, Vec<f64>, usize, f64) {
        let ne = self.mesh.element_count();
        let mut stress = self.stress.clone();
        let mut alpha = self.alpha.clone();
        let mut f = vec![0.0; u.len()];
        let mut plastic_points = 0;
        let mut max_yield = f64::NEG_INFINITY;
        for e in 0..ne {
            let kin = &self.kin[self.kin_of[e] as usize];
            let layer = self.mesh.element_layer(e);
            let d = &self.elastic[layer];
            let nodes = self.mesh.element_nodes(e);
            let mut du = [0.0; 24];
            for (l, &n) in nodes.iter().enumerate() {
                for c in 0..3 {
                    du[3 * l + c] = u[3 * n + c] - self.u[3 * n + c];
                }
            }
            let mut fe = [0.0; 24];
            for q in 0..8 {
                let de = kin.strain(q, &du);
                let mut s = self.stress[8 * e + q];
                for i in 0..6 {
                    let row = &d[i];
                    s[i] += row[0] * de[0]
                        + row[1] * de[1]
                        + row[2] * de[2]
                        + row[3] * de[3]
                        + row[4] * de[4]
                        + row[5] * de[5];
                }
                if let Some(mats) = self.plastic {
                    let (ret, r) = mohr_coulomb::update(&mats[layer], &s);
                    if r.plastic_strain_increment > 0.0 {
                        plastic_points += 1;
                        alpha[8 * e + q] += r.plastic_strain_increment;
                    }
                    max_yield = max_yield.max(mats[layer].yield_value(r.stress));
                    s = ret;
                }
                stress[8 * e + q] = s;
                kin.add_internal_force(q, &s, &mut fe);
            }
            for (l, &n) in nodes.iter().enumerate() {
                for c in 0..3 {
                    f[3 * n + c] += fe[3 * l + c];
                }
            }
        }
        (stress, alpha, f, plastic_points, max_yield)
    }

    fn internal_force_all(&self) -> Vec<f64> {
        // At the converged state the trial from zero increment reproduces the stresses exactly.
        self.trial(&self.u).2
    }

    /// Apply `base + λ extra` with the load factor λ of `extra` ramped from 0 to 1 (the converged state
    /// carries `base`), in increments with cut-back. Returns the load factor reached (1 on success) and,
    /// below 1, why it stopped there.
    fn load_path(
        &mut self,
        solver: &LinearSolver,
        base: &[f64],
        extra: &[f64],
        steps: StepControl,
        log: &mut Vec<Increment>,
    ) -> (f64, Option<Shortfall>) {
        let free: Vec<(usize, usize)> = self
            .dofs
            .equation
            .iter()
            .enumerate()
            .filter_map(|(d, e)| e.map(|e| (d, e)))
            .collect();
        // Convergence is measured against the load being applied (the tire), or against the base
        // load where nothing is added (the geostatic step).
        let norm = |v: &[f64]| free.iter().map(|&(d, _)| v[d] * v[d]).sum::<f64>().sqrt();
        let norm_ref = if norm(extra) > 0.0 {
            norm(extra)
        } else {
            norm(base).max(1e-30)
        };
        let mut lambda = 0.0;
        // Nothing added (the geostatic equilibrium check): one increment.
        let mut dl = if norm(extra) > 0.0 {
            steps.first_increment.min(1.0)
        } else {
            1.0
        };
        while lambda < 1.0 - 1e-12 {
            let spent: usize = log.iter().map(|i| i.iterations).sum();
            let budget = steps.max_total_iterations.saturating_sub(spent);
            if budget == 0 {
                return (lambda, Some(Shortfall::NewtonBudget));
            }
            let target = (lambda + dl).min(1.0);
            let mut u = self.u.clone();
            let mut converged = false;
            let mut residual = f64::INFINITY;
            let mut iterations = 0;
            let mut result = None;
            let mut cg_limit = None;
            // Aitken relaxation of the modified-Newton fixed point u ← u + ω K0⁻¹ r(u) (Irons & Tuck
            // 1969; Küttler & Wall 2008): ω from the last two corrections, kept in [0.5, 4]. It only
            // scales the step; convergence is still judged on the true out-of-balance force.
            let mut omega = 1.0;
            let mut previous: Option<Vec<f64>> = None;
            for it in 0..steps.max_iterations.min(budget) {
                solver.charge_stress_update(self.mesh.element_count());
                let (stress, alpha, f_int, pp, my) = self.trial(&u);
                let mut r = vec![0.0; self.dofs.count];
                for &(d, e) in &free {
                    r[e] = base[d] + target * extra[d] - f_int[d];
                }
                residual = r.iter().map(|v| v * v).sum::<f64>().sqrt() / norm_ref;
                iterations = it + 1;
                if residual <= steps.tolerance {
                    converged = true;
                    result = Some((stress, alpha, pp, my));
                    break;
                }
                if !residual.is_finite() {
                    break;
                }
                // Inexact Newton: a correction solved to a thousandth of the out-of-balance force the
                // iterations accept adds nothing the convergence test would see (for conjugate
                // gradients: 6,713 iterations to 1e-10 on the uniform mesh's seed section before).
                let enough = 1e-3 * steps.tolerance * norm_ref;
                if let Err(CgLimit { iterations }) = solver.solve(&mut r, enough) {
                    cg_limit = Some(Shortfall::LinearSolver { iterations });
                    break;
                }
                if let Some(prev) = &previous {
                    let (mut num, mut den) = (0.0, 0.0);
                    for (a, b) in prev.iter().zip(&r) {
                        let diff = b - a;
                        num += a * diff;
                        den += diff * diff;
                    }
                    if den > 0.0 {
                        omega = (-omega * num / den).clamp(0.5, 4.0);
                    }
                }
                for &(d, e) in &free {
                    u[d] += omega * r[e];
                }
                previous = Some(r);
            }
            log.push(Increment {
                load_factor: target,
                iterations,
                residual,
                converged,
            });
            if cg_limit.is_some() {
                // Nothing is left for a smaller step.
                return (lambda, cg_limit);
            }
            if let Some((stress, alpha, pp, my)) = result {
                self.u = u;
                self.stress = stress;
                self.alpha = alpha;
                self.plastic_points = pp;
                self.max_yield = my;
                lambda = target;
                // Quick convergence: take bigger steps.
                if iterations <= steps.max_iterations / 8 {
                    dl = (dl * 1.5).min(1.0);
                }
            } else {
                dl /= 2.0;
                // With nothing added a smaller step is the same problem again from the same start (it
                // was run up to nine times, 181 s on a 30 m deep section that cannot stand, #37).
                if dl < steps.min_increment || norm(extra) == 0.0 {
                    return (lambda, Some(Shortfall::Cutback));
                }
            }
        }
        (1.0, None)
    }
}

#[cfg(test)]
mod tests;
