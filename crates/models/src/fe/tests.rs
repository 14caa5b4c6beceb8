//! The finite-element road against independent oracles: layered elastic theory (itself checked against
//! Boussinesq), global equilibrium, the Mohr-Coulomb yield condition, and the direct solver against the
//! iterative one.

use super::*;
use crate::layered::{Bottom, CircularLoad, Solver};
use crate::pavement::layered_system;

fn seed_layers() -> Vec<RoadLayer> {
    // Seed Tables 5.4-5.6 (as config/default.toml's `seed` section).
    let l = |t, e, rho, c, phi: f64| RoadLayer {
        name: "seed".to_string(),
        thickness_m: t,
        e_mpa: e,
        poisson: 0.3,
        density_kg_m3: rho,
        cohesion_kpa: c,
        friction_deg: phi,
        dilation_deg: phi / 2.0,
    };
    vec![
        l(0.5, 150.0, 1800.0, 47.0, 52.0),
        l(1.5, 250.0, 2000.0, 40.0, 48.0),
        l(1.5, 150.0, 2200.0, 40.0, 43.0),
        l(3.5, 41.0, 2500.0, 23.0, 35.0),
    ]
}

fn problem(length: f64, width: f64, fine: f64, plastic: bool) -> FeProblem {
    FeProblem {
        layers: seed_layers(),
        length_m: length,
        width_m: width,
        sides: Support::Fixed,
        bottom: Support::Fixed,
        load: TireLoad {
            force_kn: 1000.0,
            pressure_kpa: 820.0,
            patch: Patch::Circle,
            dual_spacing_m: None,
        },
        mesh: MeshSpec {
            fine_h_m: fine,
            growth: 1.35,
            max_h_m: 4.0,
        },
        plastic,
        solver: SolverKind::Cholesky,
        ordering: Ordering::NestedDissection,
        steps: StepControl::default(),
    }
}

fn layered(p: &FeProblem) -> (Solver, Vec<CircularLoad>) {
    let system = layered_system(&p.layers, Bottom::Rigid);
    let a = p.load.half_extent()[0];
    let solver = Solver::new(system, a, 1.0, 1e-3).unwrap();
    let load = CircularLoad {
        x_m: 0.0,
        y_m: 0.0,
        pressure_kpa: p.load.pressure_kpa,
        radius_m: a,
    };
    (solver, vec![load])
}

/// On a block wide enough that its fixed sides hardly matter, the elastic FE road equals layered elastic
/// theory on a rigid base at the same depth: surface deflection and the vertical strain at the top of
/// the subgrade under the tire within 3 %.
#[test]
fn elastic_fe_matches_layered_theory_on_a_wide_block() {
    let p = problem(60.0, 60.0, 0.25, false);
    let s = solve(&p).unwrap();
    let (ls, loads) = layered(&p);
    let w_fe = s.node_displacement(0, 0, 0)[2];
    let w_le = ls.response(&loads, 0.0, 0.0, 0.0).w_m;
    eprintln!(
        "surface deflection FE {w_fe} layered {w_le}: {:+.2} %",
        100.0 * (w_fe / w_le - 1.0)
    );
    assert!(
        (w_fe / w_le - 1.0).abs() < 0.03,
        "surface deflection FE {w_fe} vs layered {w_le}"
    );
    // The subgrade's first element row under the tire: compare at the element's centroid.
    let k = s
        .mesh
        .zs
        .iter()
        .position(|&z| (z - 3.5).abs() < 1e-9)
        .unwrap();
    let e = s.mesh.element(0, 0, k);
    let [x, y, z] = s.mesh.element_centroid(e);
    let ez_fe = s.strain[e][2];
    let ez_le = ls.response(&loads, x, y, z).ezz;
    eprintln!(
        "subgrade-top strain FE {ez_fe} layered {ez_le} at z {z}: {:+.2} %",
        100.0 * (ez_fe / ez_le - 1.0)
    );
    assert!(
        (ez_fe / ez_le - 1.0).abs() < 0.03,
        "subgrade-top strain FE {ez_fe} vs layered {ez_le} at z {z}"
    );
    // Global equilibrium: the vertical reactions carry the applied tire load.
    assert!(
        (s.reaction_kn / s.applied_kn - 1.0).abs() < 1e-6,
        "{} vs {}",
        s.reaction_kn,
        s.applied_kn
    );
    assert_eq!(s.load_factor, 1.0);
}

/// Mohr-Coulomb under a heavy tire on the seed's section (coarse mesh): the full load converges, the
/// layers yield somewhere (near the surface around the patch, where the overburden is small), every Gauss
/// point ends on or inside its yield surface, and the supports still carry exactly the applied load.
#[test]
fn mohr_coulomb_road_yields_stays_admissible_and_balances() {
    let mut p = problem(20.0, 15.0, 0.4, true);
    p.load.force_kn = 1500.0;
    let s = solve(&p).unwrap();
    assert_eq!(s.load_factor, 1.0, "{:?}", s.increments);
    assert!(s.plastic_points > 0);
    // Yield function values are kPa; round-off of the return is far below 1e-6 of the stresses.
    assert!(
        s.max_yield_value_kpa < 1e-6,
        "F max {}",
        s.max_yield_value_kpa
    );
    assert!(
        (s.reaction_kn / s.applied_kn - 1.0).abs() < 2e-4,
        "{} vs {}",
        s.reaction_kn,
        s.applied_kn
    );
    // Plasticity makes the road softer than the elastic one under the same load.
    let mut e = p.clone();
    e.plastic = false;
    let se = solve(&e).unwrap();
    let w = |s: &FeSolution| s.node_displacement(0, 0, 0)[2];
    assert!(w(&s) > w(&se), "plastic {} vs elastic {}", w(&s), w(&se));
    assert!(s.plastic_strain.iter().any(|&a| a > 0.0));
    assert!(se.plastic_strain.iter().all(|&a| a == 0.0));
}

/// The iterative solver reproduces the direct one, and a dual set is symmetric about its own centre line
/// only where it should be: the deflection under a tire exceeds that between the tires at the surface.
#[test]
fn conjugate_gradients_equal_cholesky_and_dual_sets_work() {
    let mut p = problem(16.0, 16.0, 0.5, false);
    p.load.dual_spacing_m = Some(1.7);
    let direct = solve(&p).unwrap();
    // The elimination order changes the factor, not the answer.
    p.ordering = Ordering::Amd;
    let amd = solve(&p).unwrap();
    assert!(amd.factor_nonzeros.unwrap() > direct.factor_nonzeros.unwrap());
    for (a, b) in direct.displacement.iter().zip(&amd.displacement) {
        assert!((a[2] - b[2]).abs() < 1e-9 * direct.displacement[0][2].abs().max(1e-6));
    }
    p.solver = SolverKind::Pcg;
    let pcg = solve(&p).unwrap();
    assert!(pcg.solver_iterations > 0);
    assert_eq!(pcg.shortfall, None);
    let max_diff = direct
        .displacement
        .iter()
        .zip(&pcg.displacement)
        .map(|(a, b)| (a[2] - b[2]).abs())
        .fold(0.0, f64::max);
    let w_max = direct.displacement.iter().map(|d| d[2]).fold(0.0, f64::max);
    assert!(max_diff < 1e-6 * w_max, "{max_diff} vs {w_max}");
    let m = &direct.mesh;
    let j_tire = m.ys.iter().position(|&y| (y - 0.85).abs() < 0.26).unwrap();
    assert!(direct.node_displacement(0, j_tire, 0)[2] > direct.node_displacement(0, 0, 0)[2]);
    // Half of one tire on the quarter block.
    assert!((direct.applied_kn - 500.0).abs() < 1e-9);
}

/// Bad problems are errors, not panics.
#[test]
fn invalid_problems_are_refused() {
    let mut p = problem(20.0, 15.0, 0.4, true);
    p.load.dual_spacing_m = Some(0.5);
    assert!(solve(&p).unwrap_err().to_string().contains("overlap"));
    let mut p = problem(2.0, 2.0, 0.4, false);
    p.load.force_kn = 1000.0;
    assert!(solve(&p).unwrap_err().to_string().contains("too small"));
    let mut p = problem(20.0, 15.0, 0.4, true);
    p.layers[1].dilation_deg = 60.0;
    assert!(solve(&p).unwrap_err().to_string().contains("dilation"));
}

/// A rectangular patch of the same area and pressure carries the same force and deflects the road
/// almost as the circle does (the far field sees only the resultant).
#[test]
fn rectangular_patch_carries_the_same_load() {
    let p = problem(20.0, 15.0, 0.4, false);
    let mut r = p.clone();
    r.load.patch = Patch::Rectangle { aspect: 1.6 };
    let (c, q) = (solve(&p).unwrap(), solve(&r).unwrap());
    assert!((q.applied_kn - 250.0).abs() < 1e-9);
    let w = |s: &FeSolution| s.node_displacement(0, 0, 0)[2];
    assert!((w(&q) / w(&c) - 1.0).abs() < 0.05, "{} vs {}", w(&q), w(&c));
    // At the bottom of the base (2 m) the two agree more closely than at the surface.
    let k = c
        .mesh
        .zs
        .iter()
        .position(|&z| (z - 2.0).abs() < 1e-9)
        .unwrap();
    let kq = q
        .mesh
        .zs
        .iter()
        .position(|&z| (z - 2.0).abs() < 1e-9)
        .unwrap();
    let wd = |s: &FeSolution, k| s.node_displacement(0, 0, k)[2];
    assert!((wd(&q, kq) / wd(&c, k) - 1.0).abs() <= (w(&q) / w(&c) - 1.0).abs() + 1e-3);
}

/// Roller sides over a fixed bottom, the common verification case: on the wide block the sides hardly
/// matter, and the bottom is the bonded rigid base of layered elastic theory, so the surface deflection
/// under the tire matches it within 3 %, as with everything fixed.
#[test]
fn roller_sides_over_a_fixed_bottom_match_layered_theory_on_a_wide_block() {
    let mut p = problem(60.0, 60.0, 0.25, false);
    p.sides = Support::Rollers;
    p.bottom = Support::Fixed;
    let s = solve(&p).unwrap();
    let (ls, loads) = layered(&p);
    let w_fe = s.node_displacement(0, 0, 0)[2];
    let w_le = ls.response(&loads, 0.0, 0.0, 0.0).w_m;
    assert!(
        (w_fe / w_le - 1.0).abs() < 0.03,
        "surface deflection FE {w_fe} vs layered {w_le}"
    );
    assert!((s.reaction_kn / s.applied_kn - 1.0).abs() < 1e-6);
}

/// Sides and bottom are held independently, and each constraint stiffens the block: under the tire, the
/// deflection with everything fixed is below roller sides over a fixed bottom and fixed sides over a
/// roller bottom, and both are below rollers everywhere.
#[test]
fn sides_and_bottom_supports_are_independent() {
    let w = |sides, bottom| {
        let mut p = problem(12.0, 12.0, 0.6, false);
        p.sides = sides;
        p.bottom = bottom;
        solve(&p).unwrap().node_displacement(0, 0, 0)[2]
    };
    let fixed = w(Support::Fixed, Support::Fixed);
    let roller_sides = w(Support::Rollers, Support::Fixed);
    let roller_bottom = w(Support::Fixed, Support::Rollers);
    let rollers = w(Support::Rollers, Support::Rollers);
    assert!(fixed < roller_sides && fixed < roller_bottom);
    assert!(roller_sides < rollers && roller_bottom < rollers);
    assert!(roller_sides != roller_bottom);
}

/// A section that cannot converge stops at the Newton budget of the whole solve (#37: an ill-conditioned
/// section cut back for 1,800-3,200 iterations, 80-180 s on the fine mesh).
#[test]
fn a_solve_that_cannot_converge_stops_at_its_newton_budget() {
    let mut p = problem(20.0, 10.0, 0.6, true);
    for l in &mut p.layers[..2] {
        l.poisson = 0.4999999;
    }
    p.steps.max_total_iterations = 150;
    let s = solve(&p).unwrap();
    let spent = s.newton_iterations();
    assert!(s.load_factor < 1.0, "load factor {}", s.load_factor);
    assert!(spent <= 150, "{spent} Newton iterations");
    assert!(
        matches!(
            s.shortfall,
            Some(Shortfall::NewtonBudget | Shortfall::Cutback)
        ),
        "{:?}",
        s.shortfall
    );

    // No strength at all: the block stands (shallow), but carries no tire; the default budget ends it.
    let mut p = problem(20.0, 10.0, 0.6, true);
    for l in &mut p.layers {
        l.cohesion_kpa = 0.0;
        l.friction_deg = 0.0;
        l.dilation_deg = 0.0;
        l.e_mpa = 1.0;
    }
    let s = solve(&p).unwrap();
    let spent = s.newton_iterations();
    assert_eq!(s.load_factor, 0.0);
    assert_eq!(spent, StepControl::default().max_total_iterations);
    assert_eq!(s.shortfall, Some(Shortfall::NewtonBudget));

    // The seed section converges well inside the default budget: it changes no converged answer.
    let s = solve(&problem(20.0, 10.0, 0.6, true)).unwrap();
    let spent = s.newton_iterations();
    assert_eq!(s.load_factor, 1.0);
    assert_eq!(s.shortfall, None);
    assert!(
        spent * 4 < StepControl::default().max_total_iterations,
        "{spent}"
    );
}

/// The conjugate-gradient budget of a solve: 20 n where that is cheap (a coarse mesh), 56 ∛n on the
/// uniform mesh's size, where 20 n was six million iterations of one linear solve (#37).
#[test]
fn the_conjugate_gradient_budget_is_twenty_n_only_where_that_is_cheap() {
    use super::sparse::pcg_iteration_budget;
    assert_eq!(pcg_iteration_budget(2_817, 90_896), 20 * 2_817);
    assert_eq!(pcg_iteration_budget(295_992, 11_402_561), 3_733);
    assert!(pcg_iteration_budget(295_992, 11_402_561) < 20 * 295_992 / 1_000);
}
