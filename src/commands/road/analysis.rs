//! `haulmon road`: the road response to a tire load, by layered elastic theory (`models::layered`) or the
//! 3-D finite-element road (`models::fe`, elastic or Mohr-Coulomb), reported per layer (docs/ROAD.md).

use std::fmt::Write as _;

use serde::Serialize;

use haulmon_core::config::Config;
use haulmon_engine::analyze::fe_surrogate::{newton_iterations_for, SURROGATE_WORK};
use haulmon_models::fe::sparse::SolverKind;
use haulmon_models::fe::{
    self, FeError, FeProblem, FeSolution, MeshSpec, Ordering, Patch, Shortfall, StepControl,
    Support, TireLoad,
};
use haulmon_models::layered::{Bottom, CircularLoad, LayeredError, Solver};
use haulmon_models::mbd::trucks::max_static_tire_load_n;
use haulmon_models::pavement::{layered_system, lvs_microstrain, RoadLayer, RoadSection};

/// The most elements of a road block `road` solves: the seed's uniform mesh (100,200) and the finer
/// graded levels of a convergence study fit, with room. It was 400,000 (for 2 GB: 384,000 took 1.44 GB),
/// but a uniform block of 396,000 took 54 s elastic and more than 120 s with Mohr-Coulomb (found from
/// outside on #37); at 120,000 fe-elastic takes some 11 s and 430 MB, fe-mc about 110 s (the uniform
/// mesh's 92 s, which #39 is to speed up).
pub const MAX_FE_ELEMENTS: usize = 120_000;

/// Why a road analysis could not run.
#[derive(Debug, thiserror::Error)]
pub enum RoadError {
    #[error("unknown road section `{0}`")]
    UnknownSection(String),
    #[error("unknown truck model `{0}`")]
    UnknownTruck(String),
    #[error("the tire load and inflation pressure must be positive")]
    NonPositiveLoad,
    #[error("section `{section}` has {layers} layers; cannot vary layer {layer}")]
    NoSuchLayer {
        section: String,
        layers: usize,
        layer: usize,
    },
    #[error("--layers: {0}")]
    Layers(String),
    #[error("the road block meshes into {elements} elements; at most {MAX_FE_ELEMENTS} (a smaller --length-m / --width-m or a coarser --mesh)")]
    MeshTooLarge { elements: usize },
    #[error("the triaxial test loads no road: it runs alone (haulmon road --method triaxial), not in a --sweep")]
    TriaxialIsNoRoadLoad,
    #[error(transparent)]
    Layered(#[from] LayeredError),
    #[error(transparent)]
    Fe(#[from] FeError),
}

/// How the road is modelled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Layered elastic theory (Burmister).
    Layered,
    /// 3-D finite elements, elastic.
    FeElastic,
    /// 3-D finite elements, Mohr-Coulomb layers.
    FeMc,
    /// A drained triaxial compression test of each layer's Mohr-Coulomb material (no tire).
    Triaxial,
}

/// Finite-element mesh density under the tire.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum MeshLevel {
    Coarse,
    Medium,
    Fine,
    Uniform,
}

impl MeshLevel {
    fn spec(self) -> MeshSpec {
        let name = match self {
            MeshLevel::Coarse => "coarse",
            MeshLevel::Medium => "medium",
            MeshLevel::Fine => "fine",
            MeshLevel::Uniform => "uniform",
        };
        MeshSpec::preset(name).expect("every MeshLevel is a mesh preset")
    }
}

/// Support of a face of the finite-element block (the far sides, the bottom).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum SideSupport {
    Fixed,
    Rollers,
}

/// Shape of the tire contact patch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum PatchShape {
    Circle,
    Rectangle,
}

/// The finite-element linear solver.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum SolverChoice {
    /// Cholesky up to 150,000 node unknowns (3 per node, the fixed ones counted), conjugate gradients above.
    Auto,
    Cholesky,
    Pcg,
}

/// The direct solver's elimination order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum OrderingChoice {
    NestedDissection,
    Amd,
}

/// Haul road category for the limiting vertical strain (seed Table 2.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
// Roman numerals, as the seed names the categories.
#[allow(clippy::upper_case_acronyms)]
pub enum Category {
    #[value(name = "I")]
    I,
    #[value(name = "II")]
    II,
    #[value(name = "III")]
    III,
}

impl Category {
    pub fn as_str(self) -> &'static str {
        match self {
            Category::I => "I",
            Category::II => "II",
            Category::III => "III",
        }
    }
}

/// The value enums print as they are spelled on the command line.
macro_rules! display_as_value {
    ($($t:ty),*) => {$(
        impl std::fmt::Display for $t {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                let v = clap::ValueEnum::to_possible_value(self).expect("no variant is skipped");
                f.write_str(v.get_name())
            }
        }
    )*};
}

display_as_value!(Category, MeshLevel, OrderingChoice);

/// Finite-element settings (ignored by the layered method).
#[derive(Debug, Clone, Serialize)]
pub struct FeOptions {
    /// coarse | medium | fine (0.6 / 0.3 / 0.15 m elements under the tire, graded away from it) |
    /// uniform (0.3 m everywhere, the seed's mesh).
    pub mesh: MeshLevel,
    /// Full road block modelled, m (seed Table 5.6: 100 x 15; depth = the layers).
    pub length_m: f64,
    pub width_m: f64,
    /// fixed | rollers on the far sides.
    pub sides: SideSupport,
    /// fixed | rollers on the bottom.
    pub bottom: SideSupport,
    /// circle | rectangle (length / width 1.6 along the road).
    pub patch: PatchShape,
    pub solver: SolverChoice,
    pub ordering: OrderingChoice,
}

/// Above this many equations `auto` takes conjugate gradients instead of the sparse Cholesky factor,
/// whose fill in 3-D grows as about n^(4/3): measured 338 M factor values (2.7 GB, 3.0 GB peak) at
/// 296 k equations on the uniform mesh, so about 137 M values (1.1 GB) at 150 k, which keeps every
/// block the options allow under 2 GB (#37; it was 900 k, about 12 GB). The uniform mesh is thus
/// solved iteratively by default: fe-elastic 5.7 s and 315 MiB, fe-mc 36 s and 321 MiB (Cholesky 21 s
/// and 31 s at 3 GB, `--solver cholesky`). Counted as 3 unknowns per node before the supports fix
/// some (the choice is made before the equations are numbered), so a block of 146,808 equations already
/// takes conjugate gradients; measured below the line with the factor, 118,392 equations 1.11 GB and
/// 149,221 equations 1.72 GB (the fill depends on the block's shape, not only its size).
pub const AUTO_PCG_ABOVE_EQUATIONS: usize = 150_000;

#[derive(Debug, Clone, Serialize)]
pub struct RoadOptions {
    pub section: String,
    /// Tire load, kN; if absent, `dfc` x the truck's maximum static tire load.
    pub load_kn: Option<f64>,
    pub dfc: f64,
    pub truck: String,
    pub inflation_kpa: f64,
    /// Centre distance of a second tire (a dual set), m; none for a single tire.
    pub dual_spacing_m: Option<f64>,
    pub category: Category,
    pub rigid_bottom: bool,
    pub method: Method,
    pub fe: FeOptions,
}

#[derive(Debug, Clone, Serialize)]
pub struct LayerReport {
    pub layer: String,
    pub top_m: f64,
    /// Vertical strain just below the layer top under the load centre, microstrain, compression positive.
    pub top_vertical_strain_microstrain: f64,
    /// Vertical deflection at the layer top, mm.
    pub top_deflection_mm: f64,
    /// Largest von Mises stress and major principal (most compressive, positive) stress along the load
    /// axis within the layer, kPa.
    pub max_von_mises_kpa: f64,
    pub max_compressive_principal_kpa: f64,
    /// Largest equivalent plastic strain in the layer (fe-mc only), microstrain. A local value at the
    /// patch edge: it moves by tens of percent with where the edge falls on the mesh.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_plastic_strain_microstrain: Option<f64>,
    /// Volume of the layer that has yielded, over the whole road (all four quarters), m³ (fe-mc only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub plastic_volume_m3: Option<f64>,
}

/// Why a finite-element solve stopped short of the full load (`fe::Shortfall` as the report names it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StoppedBy {
    Cutback,
    NewtonBudget,
    CgBudget,
}

impl StoppedBy {
    fn of(s: Shortfall) -> StoppedBy {
        match s {
            Shortfall::Cutback => StoppedBy::Cutback,
            Shortfall::NewtonBudget => StoppedBy::NewtonBudget,
            Shortfall::LinearSolver { .. } => StoppedBy::CgBudget,
        }
    }

    /// The name in the JSON report, for the text.
    fn name(self) -> &'static str {
        match self {
            StoppedBy::Cutback => "cutback",
            StoppedBy::NewtonBudget => "newton_budget",
            StoppedBy::CgBudget => "cg_budget",
        }
    }
}

/// How a finite-element solve went.
#[derive(Debug, Clone, Serialize)]
pub struct FeRunReport {
    pub nodes: usize,
    pub elements: usize,
    pub equations: usize,
    pub matrix_nonzeros: usize,
    pub solver: &'static str,
    /// Stored values of the Cholesky factor (absent for conjugate gradients).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub factor_nonzeros: Option<usize>,
    pub factor_seconds: f64,
    /// Load increments (including the gravity step) and the modified-Newton iterations they took.
    pub increments: usize,
    pub newton_iterations: usize,
    /// Newton iterations the solve may take in all: 600 on meshes up to the seed section's fine mesh
    /// (8,736 elements), fewer in proportion on a larger one.
    pub newton_budget: usize,
    /// Conjugate-gradient iterations of all the linear solves, and the most they and the Newton
    /// iterations' stress updates (each charged as the CG iterations it costs) may take together (56 ∛n
    /// for n equations, or up to 20 n where that is cheap: see ROAD.md); both absent for the direct
    /// solver.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cg_iterations: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cg_iteration_budget: Option<usize>,
    /// Why the load factor stopped below 1: `cutback` (an increment failed and a smaller one would be
    /// below 1/256 of the load), `newton_budget` or `cg_budget` (conjugate gradients spent their budget:
    /// an ill-conditioned section or a long load path, which `--solver cholesky` does not depend on).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stopped_by: Option<StoppedBy>,
    pub cutbacks: usize,
    /// Tire load factor carried (1 = the full load converged).
    pub load_factor: f64,
    pub converged: bool,
    pub plastic_gauss_points: usize,
    /// Largest Mohr-Coulomb yield function value after the returns, kPa (≤ 0 up to round-off).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_yield_value_kpa: Option<f64>,
    /// Vertical tire load on the quarter block and the support reactions it causes, kN.
    pub applied_quarter_kn: f64,
    pub reaction_quarter_kn: f64,
    pub solve_seconds: f64,
    /// Peak resident memory of this process so far (Linux VmHWM), MiB.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub peak_rss_mib: Option<f64>,
}

#[derive(Debug, Clone, Serialize)]
pub struct RoadReport {
    pub options: RoadOptions,
    pub method: &'static str,
    pub tire_load_kn: f64,
    pub contact_radius_m: f64,
    pub surface_deflection_mm: f64,
    pub layers: Vec<LayerReport>,
    /// Subgrade-top vertical strain over the category's limiting vertical strain (seed Table 2.1).
    pub lvs_microstrain: f64,
    pub strain_ratio: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fe: Option<FeRunReport>,
}

/// A road analysis: the report, and for the finite-element methods the whole field (for a VTU file).
pub struct RoadAnalysis {
    pub report: RoadReport,
    pub field: Option<FeSolution>,
}

pub fn analyse(config: &Config, o: &RoadOptions) -> Result<RoadAnalysis, RoadError> {
    let section = config
        .road_sections
        .get(&o.section)
        .ok_or_else(|| RoadError::UnknownSection(o.section.clone()))?;
    let lvs = lvs_microstrain(o.category.as_str()).expect("every Category has a limiting strain");
    let load_kn = match o.load_kn {
        Some(f) => f,
        None => {
            let t = config
                .truck_models
                .get(&o.truck)
                .ok_or_else(|| RoadError::UnknownTruck(o.truck.clone()))?;
            o.dfc * max_static_tire_load_n(t) / 1000.0
        }
    };
    if !(load_kn > 0.0 && o.inflation_kpa > 0.0) {
        return Err(RoadError::NonPositiveLoad);
    }
    // Contact patch: a circle carrying the load at the inflation pressure.
    let radius = (load_kn / (std::f64::consts::PI * o.inflation_kpa)).sqrt();
    let (layers, fe_run, field) = match o.method {
        Method::Layered => (layered_layers(section, o, radius)?, None, None),
        Method::FeElastic | Method::FeMc => {
            let (layers, run, field) = fe_layers(section, o, load_kn)?;
            (layers, Some(run), Some(field))
        }
        Method::Triaxial => return Err(RoadError::TriaxialIsNoRoadLoad),
    };
    let subgrade = layers
        .last()
        .map_or(0.0, |r| r.top_vertical_strain_microstrain);
    let report = RoadReport {
        options: o.clone(),
        method: match o.method {
            Method::Layered => "layered",
            Method::FeElastic => "fe-elastic",
            Method::FeMc => "fe-mc",
            Method::Triaxial => "triaxial",
        },
        tire_load_kn: load_kn,
        contact_radius_m: radius,
        surface_deflection_mm: layers[0].top_deflection_mm,
        layers,
        lvs_microstrain: lvs,
        strain_ratio: subgrade / lvs,
        fe: fe_run,
    };
    Ok(RoadAnalysis { report, field })
}

fn layered_layers(
    section: &RoadSection,
    o: &RoadOptions,
    radius: f64,
) -> Result<Vec<LayerReport>, RoadError> {
    let system = layered_system(
        &section.layers,
        if o.rigid_bottom {
            Bottom::Rigid
        } else {
            Bottom::HalfSpace
        },
    );
    let spacing = o.dual_spacing_m.unwrap_or(0.0);
    let solver = Solver::new(system, radius, spacing + 1.0, 1e-3)?;
    let mut loads = vec![CircularLoad {
        x_m: 0.0,
        y_m: 0.0,
        pressure_kpa: o.inflation_kpa,
        radius_m: radius,
    }];
    if let Some(s) = o.dual_spacing_m {
        loads.push(CircularLoad { x_m: s, ..loads[0] });
    }
    // Under a dual set the governing point may be under a tire or between them: take the worse of both.
    let xs: Vec<f64> = if o.dual_spacing_m.is_some() {
        vec![0.0, spacing / 2.0]
    } else {
        vec![0.0]
    };
    let mut reports = Vec::new();
    let mut top = 0.0;
    for l in section.layers.iter() {
        let z_top = top + 1e-3;
        let strain = xs
            .iter()
            .map(|&x| -solver.response(&loads, x, 0.0, z_top).ezz)
            .fold(f64::MIN, f64::max);
        let defl = xs
            .iter()
            .map(|&x| solver.response(&loads, x, 0.0, top).w_m)
            .fold(f64::MIN, f64::max);
        let (mut vm, mut p1) = (0.0f64, 0.0f64);
        for i in 0..=8 {
            let z = z_top + (l.thickness_m - 2e-3) * i as f64 / 8.0;
            for &x in &xs {
                let r = solver.response(&loads, x, 0.0, z);
                vm = vm.max(r.von_mises_kpa());
                p1 = p1.max(-r.principal_kpa()[2]);
            }
        }
        reports.push(LayerReport {
            layer: l.name.clone(),
            top_m: top,
            top_vertical_strain_microstrain: strain * 1e6,
            top_deflection_mm: defl * 1000.0,
            max_von_mises_kpa: vm,
            max_compressive_principal_kpa: p1,
            max_plastic_strain_microstrain: None,
            plastic_volume_m3: None,
        });
        top += l.thickness_m;
    }
    Ok(reports)
}

/// The kernel's high-water mark of this process's resident memory (Linux; None elsewhere).
fn peak_rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let kib: f64 = status
        .lines()
        .find(|l| l.starts_with("VmHWM:"))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()?;
    Some(kib / 1024.0)
}

/// The finite-element problem of a road section under one tire (or a dual set) of the options.
pub fn fe_problem(section: &RoadSection, o: &RoadOptions, load_kn: f64) -> FeProblem {
    let f = &o.fe;
    let support = |s: SideSupport| match s {
        SideSupport::Fixed => Support::Fixed,
        SideSupport::Rollers => Support::Rollers,
    };
    let patch = match f.patch {
        PatchShape::Circle => Patch::Circle,
        // A haul truck tire's footprint is longer than wide; 1.6 is a typical ratio for radial earthmover
        // tires under rated load (stated as a default, not from the seed).
        PatchShape::Rectangle => Patch::Rectangle { aspect: 1.6 },
    };
    FeProblem {
        layers: section.layers.clone(),
        length_m: f.length_m,
        width_m: f.width_m,
        sides: support(f.sides),
        bottom: support(f.bottom),
        load: TireLoad {
            force_kn: load_kn,
            pressure_kpa: o.inflation_kpa,
            patch,
            dual_spacing_m: o.dual_spacing_m,
        },
        mesh: f.mesh.spec(),
        plastic: o.method == Method::FeMc,
        solver: SolverKind::Cholesky,
        ordering: match f.ordering {
            OrderingChoice::NestedDissection => Ordering::NestedDissection,
            OrderingChoice::Amd => Ordering::Amd,
        },
        steps: StepControl::default(),
    }
}

/// The linear solver for a mesh of `nodes`: the one asked for, or with `auto` the factor while it stays small
/// ([`AUTO_PCG_ABOVE_EQUATIONS`]).
fn linear_solver(choice: SolverChoice, nodes: usize) -> SolverKind {
    let equations_estimate = 3 * nodes;
    match choice {
        SolverChoice::Cholesky => SolverKind::Cholesky,
        SolverChoice::Pcg => SolverKind::Pcg,
        SolverChoice::Auto if equations_estimate > AUTO_PCG_ABOVE_EQUATIONS => SolverKind::Pcg,
        SolverChoice::Auto => SolverKind::Cholesky,
    }
}

fn fe_layers(
    section: &RoadSection,
    o: &RoadOptions,
    load_kn: f64,
) -> Result<(Vec<LayerReport>, FeRunReport, FeSolution), RoadError> {
    let mut p = fe_problem(section, o, load_kn);
    let mesh = fe::build_mesh(&p);
    // The block's options are each bounded; their product is the mesh (#37: a 1e6 m block allocated
    // without end). Checked here, not in the models' solver, whose sources key the shipped FE table.
    if mesh.element_count() > MAX_FE_ELEMENTS {
        return Err(RoadError::MeshTooLarge {
            elements: mesh.element_count(),
        });
    }
    p.solver = linear_solver(o.fe.solver, mesh.node_count());
    // The segment surrogate's work for one solve: 600 iterations on the seed section's fine mesh, fewer
    // in proportion on a larger one (#37: a section that does not converge spent 600 iterations of some
    // 5 s each on the uniform mesh, which converges the seed section in 18).
    p.steps.max_total_iterations = newton_iterations_for(SURROGATE_WORK, mesh.element_count());
    let t = std::time::Instant::now();
    let s = fe::solve_on(&p, mesh)?;
    let solve_seconds = t.elapsed().as_secs_f64();
    let m = &s.mesh;
    let nz = m.zs.len();
    let mut reports = Vec::new();
    let mut top = 0.0;
    for (li, l) in section.layers.iter().enumerate() {
        let k_top =
            m.zs.iter()
                .position(|&z| (z - top).abs() < 1e-9)
                .unwrap_or(0)
                .min(nz - 2);
        let [ex, ey, ez] = m.elements_per_axis();
        // Vertical strain of the element row just under the layer top (compression positive).
        let mut strain = f64::MIN;
        for j in 0..ey {
            for i in 0..ex {
                strain = strain.max(-s.strain[m.element(i, j, k_top)][2]);
            }
        }
        let defl = (0..m.ys.len())
            .flat_map(|j| (0..m.xs.len()).map(move |i| (i, j)))
            .map(|(i, j)| s.node_displacement(i, j, k_top)[2])
            .fold(f64::MIN, f64::max);
        let (mut vm, mut p1, mut ep, mut pv) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        for k in 0..ez {
            if m.layer_of_row[k] != li {
                continue;
            }
            for j in 0..ey {
                for i in 0..ex {
                    let e = m.element(i, j, k);
                    let st = s.stress[e];
                    vm = vm.max(fe::mohr_coulomb::von_mises(&st));
                    p1 = p1.max(-fe::mohr_coulomb::principal_values(&st)[2]);
                    ep = ep.max(s.plastic_strain[e]);
                    pv += s.yielded_volume_m3(e);
                }
            }
        }
        reports.push(LayerReport {
            layer: l.name.clone(),
            top_m: top,
            top_vertical_strain_microstrain: strain * 1e6,
            top_deflection_mm: defl * 1000.0,
            max_von_mises_kpa: vm,
            max_compressive_principal_kpa: p1,
            max_plastic_strain_microstrain: p.plastic.then_some(ep * 1e6),
            plastic_volume_m3: p.plastic.then_some(pv),
        });
        top += l.thickness_m;
    }
    let run = FeRunReport {
        nodes: m.node_count(),
        elements: m.element_count(),
        equations: s.dofs,
        matrix_nonzeros: s.nonzeros,
        solver: match p.solver {
            SolverKind::Cholesky => "sparse Cholesky (faer)",
            SolverKind::Pcg => "Jacobi-preconditioned conjugate gradients",
        },
        factor_nonzeros: s.factor_nonzeros,
        factor_seconds: s.factor_seconds,
        increments: s.increments.len(),
        newton_iterations: s.newton_iterations(),
        newton_budget: p.steps.max_total_iterations,
        cg_iterations: (p.solver == SolverKind::Pcg).then_some(s.solver_iterations),
        cg_iteration_budget: (p.solver == SolverKind::Pcg)
            .then(|| fe::sparse::pcg_iteration_budget(s.dofs, s.nonzeros)),
        stopped_by: s.shortfall.map(StoppedBy::of),
        // The increment the CG budget ended is not a cut-back.
        cutbacks: s
            .increments
            .iter()
            .filter(|i| !i.converged)
            .count()
            .saturating_sub(usize::from(matches!(
                s.shortfall,
                Some(Shortfall::LinearSolver { .. })
            ))),
        load_factor: s.load_factor,
        converged: s.load_factor >= 1.0,
        plastic_gauss_points: s.plastic_points,
        max_yield_value_kpa: p.plastic.then_some(s.max_yield_value_kpa),
        applied_quarter_kn: s.applied_kn,
        reaction_quarter_kn: s.reaction_kn,
        solve_seconds,
        peak_rss_mib: peak_rss_mib(),
    };
    Ok((reports, run, s))
}

impl RoadReport {
    pub fn human(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "{}, section `{}`: tire load {:.1} kN at {:.0} kPa (contact radius {:.3} m){}",
            match self.options.method {
                Method::Layered => "layered elastic",
                Method::FeElastic => "3-D finite elements, elastic",
                Method::FeMc => "3-D finite elements, Mohr-Coulomb",
                Method::Triaxial => "triaxial",
            },
            self.options.section,
            self.tire_load_kn,
            self.options.inflation_kpa,
            self.contact_radius_m,
            self.options
                .dual_spacing_m
                .map_or(String::new(), |d| format!(", dual set {d} m apart"))
        );
        let _ = writeln!(
            s,
            "\n{:<16} {:>7} {:>16} {:>14} {:>14} {:>16}{}",
            "layer",
            "top m",
            "top strain µε",
            "deflection mm",
            "max Mises kPa",
            "max compr. kPa",
            if self.options.method == Method::FeMc {
                "   max plastic µε  yielded m³"
            } else {
                ""
            }
        );
        for l in &self.layers {
            let _ = writeln!(
                s,
                "{:<16} {:>7.2} {:>16.0} {:>14.2} {:>14.0} {:>16.0}{}",
                l.layer,
                l.top_m,
                l.top_vertical_strain_microstrain,
                l.top_deflection_mm,
                l.max_von_mises_kpa,
                l.max_compressive_principal_kpa,
                l.max_plastic_strain_microstrain
                    .map_or(String::new(), |p| format!(
                        " {p:>17.0} {:>11.3}",
                        l.plastic_volume_m3.unwrap_or(0.0)
                    ))
            );
        }
        if let Some(f) = &self.fe {
            let _ = writeln!(
                s,
                "\nmesh {} (quarter block {} x {} m): {} elements, {} equations, {} nonzeros; {}{}",
                self.options.fe.mesh,
                self.options.fe.length_m / 2.0,
                self.options.fe.width_m / 2.0,
                f.elements,
                f.equations,
                f.matrix_nonzeros,
                f.solver,
                f.factor_nonzeros.map_or(String::new(), |n| format!(
                    " ({} ordering, factor {n} values in {:.2} s)",
                    self.options.fe.ordering, f.factor_seconds
                ))
            );
            let _ = writeln!(
                s,
                "{} increments ({} cut back), {} Newton iterations, load factor {:.3}{}; {} plastic Gauss points; \
                 reactions {:.1} kN for {:.1} kN applied (quarter); {:.2} s",
                f.increments,
                f.cutbacks,
                f.newton_iterations,
                f.load_factor,
                match f.stopped_by {
                    None => String::new(),
                    Some(StoppedBy::NewtonBudget) => format!(
                        " (NOT converged to the full load: stopped at the budget of {} Newton iterations)",
                        f.newton_budget
                    ),
                    Some(StoppedBy::CgBudget) => format!(
                        " (NOT converged to the full load: conjugate gradients spent the solve's budget \
                         of {} iterations, the stress updates counted in, after {} of their own: an \
                         ill-conditioned section or a long load path; --solver cholesky does not depend \
                         on the conditioning)",
                        f.cg_iteration_budget.unwrap_or_default(),
                        f.cg_iterations.unwrap_or_default()
                    ),
                    Some(StoppedBy::Cutback) => " (NOT converged to the full load)".to_string(),
                },
                f.plastic_gauss_points,
                f.reaction_quarter_kn,
                f.applied_quarter_kn,
                f.solve_seconds
            );
        }
        let _ = writeln!(
            s,
            "\nsubgrade-top strain / limiting vertical strain (category {}, {:.0} µε): {:.2}{}",
            self.options.category,
            self.lvs_microstrain,
            self.strain_ratio,
            match &self.fe {
                // A load the road did not carry is no check of it (#37: a table of zeros and a ratio
                // of -0.00 read as a pass).
                Some(f) if !f.converged => format!(
                    "  -> NO CHECK: the finite elements carried {:.3} of the load, not all of it",
                    f.load_factor
                ),
                _ if self.strain_ratio > 1.0 => "  -> EXCEEDS the limit".to_string(),
                _ => String::new(),
            }
        );
        s
    }
}

/// What a sweep varies (seed 5.11: the layer moduli of Table 5.8 and the payload).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum SweepParameter {
    /// Elastic modulus of one layer (index from the top), MPa.
    LayerModulus(usize),
    /// Payload, % of rated: the tire load is the static tire load at that payload (the front/rear split
    /// kept) times `--dfc`.
    PayloadPercent,
}

/// A sweep's name on the command line: `--sweep NAME=V1,V2,...`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SweepName {
    /// Modulus of the wearing course (first layer), MPa.
    WearingE,
    BaseE,
    SubbaseE,
    /// Modulus of the subgrade (fourth layer), MPa.
    SubgradeE,
    /// Payload, % of rated.
    Payload,
}

impl From<SweepName> for SweepParameter {
    fn from(n: SweepName) -> SweepParameter {
        match n {
            SweepName::WearingE => SweepParameter::LayerModulus(0),
            SweepName::BaseE => SweepParameter::LayerModulus(1),
            SweepName::SubbaseE => SweepParameter::LayerModulus(2),
            SweepName::SubgradeE => SweepParameter::LayerModulus(3),
            SweepName::Payload => SweepParameter::PayloadPercent,
        }
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct SweepRow {
    pub value: f64,
    pub report: RoadReport,
}

/// Run the analysis once per value of the parameter.
pub fn sweep(
    config: &Config,
    o: &RoadOptions,
    parameter: SweepParameter,
    values: &[f64],
) -> Result<Vec<SweepRow>, RoadError> {
    let mut rows = Vec::new();
    for &v in values {
        let mut c = config.clone();
        let mut opts = o.clone();
        match parameter {
            SweepParameter::LayerModulus(i) => {
                let section = c
                    .road_sections
                    .get_mut(&o.section)
                    .ok_or_else(|| RoadError::UnknownSection(o.section.clone()))?;
                let layers = section.layers.len();
                let layer = section
                    .layers
                    .get_mut(i)
                    .ok_or_else(|| RoadError::NoSuchLayer {
                        section: o.section.clone(),
                        layers,
                        layer: i + 1,
                    })?;
                layer.e_mpa = v;
            }
            SweepParameter::PayloadPercent => {
                let t = config
                    .truck_models
                    .get(&o.truck)
                    .ok_or_else(|| RoadError::UnknownTruck(o.truck.clone()))?;
                let mut at = t.clone();
                at.gmw_t = t.gmw_t - t.rated_payload_t * (1.0 - v / 100.0);
                opts.load_kn = Some(o.dfc * max_static_tire_load_n(&at) / 1000.0);
            }
        }
        rows.push(SweepRow {
            value: v,
            report: analyse(&c, &opts)?.report,
        });
    }
    Ok(rows)
}

/// The sweep as a table: the swept value, tire load, deflection at the surface and at the top of the
/// bottom layer (the subgrade), top-of-layer strains, the subgrade strain ratio and (fe-mc) the largest
/// plastic strain and the yielded volume.
pub fn sweep_table(name: &str, rows: &[SweepRow]) -> String {
    let mut s = String::new();
    let Some(first) = rows.first() else {
        return s;
    };
    let _ = write!(
        s,
        "{:>10} {:>9} {:>10} {:>14}",
        name, "load kN", "defl. mm", "bottom-layer mm"
    );
    for l in &first.report.layers {
        let _ = write!(s, " {:>16}", format!("{} µε", l.layer));
    }
    let _ = writeln!(
        s,
        " {:>8} {:>12} {:>14}",
        "ratio", "max εp µε", "yielded m³"
    );
    for r in rows {
        let _ = write!(
            s,
            "{:>10} {:>9.1} {:>10.2} {:>14.2}",
            r.value,
            r.report.tire_load_kn,
            r.report.surface_deflection_mm,
            r.report.layers.last().map_or(0.0, |l| l.top_deflection_mm)
        );
        for l in &r.report.layers {
            let _ = write!(s, " {:>16.0}", l.top_vertical_strain_microstrain);
        }
        let plastic = r
            .report
            .layers
            .iter()
            .filter_map(|l| l.max_plastic_strain_microstrain)
            .fold(None, |m: Option<f64>, v| Some(m.map_or(v, |m| m.max(v))));
        let volume: Option<f64> = r.report.layers.iter().map(|l| l.plastic_volume_m3).sum();
        let _ = write!(
            s,
            " {:>8.2} {:>12} {:>14}",
            r.report.strain_ratio,
            plastic.map_or("-".to_string(), |p| format!("{p:.0}")),
            volume.map_or("-".to_string(), |v| format!("{v:.2}"))
        );
        // The row of a solve that did not carry the load says so and why (#37: the sweep's rows of
        // zeros said nothing).
        if let Some(f) = r.report.fe.as_ref().filter(|f| !f.converged) {
            let _ = write!(
                s,
                "  NOT converged: load factor {:.3} ({})",
                f.load_factor,
                f.stopped_by.map_or("stopped", StoppedBy::name)
            );
        }
        s.push('\n');
    }
    s
}

/// A road section from a command-line spec: layers top down separated by commas, each
/// `thickness_m:e_mpa:poisson` or `thickness_m:e_mpa:poisson:density_kg_m3:cohesion_kpa:friction_deg:dilation_deg`
/// (the Mohr-Coulomb method needs the long form; with the short one the layer has no weight and no
/// strength parameters, which the elastic methods' tire response does not use).
pub fn parse_layers(spec: &str) -> Result<RoadSection, RoadError> {
    let mut layers = Vec::new();
    if spec.split(',').count() > haulmon_core::config::MAX_ROAD_LAYERS {
        return Err(RoadError::Layers(format!(
            "at most {} layers",
            haulmon_core::config::MAX_ROAD_LAYERS
        )));
    }
    for (i, part) in spec.split(',').enumerate() {
        let v: Vec<f64> = part
            .split(':')
            .map(|x| {
                x.trim().parse::<f64>().map_err(|_| {
                    RoadError::Layers(format!("layer {}: `{}` is not a number", i + 1, x.trim()))
                })
            })
            .collect::<Result<_, _>>()?;
        if v.len() != 3 && v.len() != 7 {
            return Err(RoadError::Layers(format!(
                "layer {} has {} fields; give thickness_m:e_mpa:poisson, optionally followed by \
                 :density_kg_m3:cohesion_kpa:friction_deg:dilation_deg",
                i + 1,
                v.len()
            )));
        }
        // The same ranges as a config's road section (docs/CONFIG.md): a layer of 1e300 m meshed
        // without end (#37).
        if !((0.01..=30.0).contains(&v[0])
            && (1.0..=1e6).contains(&v[1])
            && v[2] > 0.0
            && v[2] < 0.5)
        {
            return Err(RoadError::Layers(format!(
                "layer {}: thickness must be 0.01 to 30 m, modulus 1 to 1e6 MPa and Poisson's ratio in (0, 0.5)",
                i + 1
            )));
        }
        if let [_, _, _, density, cohesion, friction, dilation] = v[..] {
            if !((0.0..=1e4).contains(&density)
                && (0.0..=1e5).contains(&cohesion)
                && (0.0..=89.0).contains(&friction)
                && (0.0..=89.0).contains(&dilation))
            {
                return Err(RoadError::Layers(format!(
                    "layer {}: density must be 0 to 1e4 kg/m³, cohesion 0 to 1e5 kPa, friction and dilation 0 to 89°",
                    i + 1
                )));
            }
        }
        let mut layer = RoadLayer::elastic(&format!("layer {}", i + 1), v[0], v[1], v[2]);
        if let [_, _, _, density, cohesion, friction, dilation] = v[..] {
            layer.density_kg_m3 = density;
            layer.cohesion_kpa = cohesion;
            layer.friction_deg = friction;
            layer.dilation_deg = dilation;
        }
        layers.push(layer);
    }
    Ok(RoadSection {
        layers,
        // Only the multibody model's road units use damping; the road response does not.
        layer_damping_ns_per_m: 0.0,
        // `--category` applies.
        category: "II".to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn options(mesh: MeshLevel, length_m: f64, width_m: f64) -> RoadOptions {
        RoadOptions {
            section: "seed".into(),
            load_kn: Some(1024.83),
            dfc: 1.0,
            truck: "797F".into(),
            inflation_kpa: 820.0,
            dual_spacing_m: None,
            category: Category::II,
            rigid_bottom: false,
            method: Method::FeElastic,
            fe: FeOptions {
                mesh,
                length_m,
                width_m,
                sides: SideSupport::Fixed,
                bottom: SideSupport::Fixed,
                patch: PatchShape::Circle,
                solver: SolverChoice::Auto,
                ordering: OrderingChoice::NestedDissection,
            },
        }
    }

    /// `auto` factors the meshes whose factor stays near a gigabyte and solves the rest by conjugate
    /// gradients (found from outside on #37: `road --mesh uniform` took 3.08 GB with the factor, and
    /// blocks the options allowed up to 0.9 M equations would have been factored, about 12 GB).
    #[test]
    fn auto_factors_only_meshes_whose_factor_stays_small() {
        let config = Config::default();
        let section = &config.road_sections["seed"];
        for (mesh, length_m, width_m, factored) in [
            (MeshLevel::Fine, 100.0, 15.0, true),
            (MeshLevel::Uniform, 100.0, 15.0, false),
            (MeshLevel::Fine, 500.0, 500.0, false),
            (MeshLevel::Medium, 500.0, 100.0, true),
        ] {
            let o = options(mesh, length_m, width_m);
            let m = fe::build_mesh(&fe_problem(section, &o, 1024.83));
            let solver = linear_solver(SolverChoice::Auto, m.node_count());
            assert_eq!(
                matches!(solver, SolverKind::Cholesky),
                factored,
                "{mesh:?} {length_m} x {width_m} m: {} nodes",
                m.node_count()
            );
            // Asked for, the factor is given whatever the size.
            assert!(matches!(
                linear_solver(SolverChoice::Cholesky, m.node_count()),
                SolverKind::Cholesky
            ));
        }
    }
}
