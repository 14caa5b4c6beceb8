//! `haulmon road` end to end (layered elastic and the finite-element road).

use serde_json::Value;

use crate::common::haulmon;

fn road(args: &[&str]) -> std::process::Output {
    haulmon(&[&["road"], args].concat())
}

#[test]
fn layered_report_has_every_layer_and_more_load_means_more_strain() {
    let o = road(&["--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["layers"].as_array().unwrap().len(), 4);
    // Rated static 797F tire load (seed eq 5.20) at 820 kPa.
    assert!((r["tire_load_kn"].as_f64().unwrap() - 1024.83).abs() < 0.01);
    let strain = |v: &Value| {
        v["layers"][3]["top_vertical_strain_microstrain"]
            .as_f64()
            .unwrap()
    };
    let o2 = road(&["--json", "--dfc", "1.5"]);
    let r2: Value = serde_json::from_slice(&o2.stdout).unwrap();
    assert!(
        strain(&r2) > strain(&r),
        "{} vs {}",
        strain(&r2),
        strain(&r)
    );
    // Strains fall with depth through the stiff base into the subbase.
    let l = r["layers"].as_array().unwrap();
    assert!(
        l[0]["top_vertical_strain_microstrain"].as_f64()
            > l[2]["top_vertical_strain_microstrain"].as_f64()
    );
    assert!(r["strain_ratio"].as_f64().unwrap() > 0.0);
}

#[test]
fn bad_methods_meshes_and_categories_are_clear_errors() {
    let o = road(&["--method", "fe-plastic"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("fe-mc"));
    let o = road(&["--method", "fe-elastic", "--mesh", "huge"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("coarse, medium, fine, uniform"));
    let o = road(&["--vtu", "x.vtu"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("finite-element"));
    let o = road(&["--category", "IV"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("category"));
}

/// The Mohr-Coulomb road end to end on the coarse mesh: a converged, balanced report with plastic strain,
/// and a VTU file whose grid matches the reported mesh (checked by counting its cells and values).
#[test]
fn fe_mc_reports_converge_and_write_a_vtu_field() {
    let dir = tempfile::tempdir().unwrap();
    let vtu = dir.path().join("road.vtu");
    let o = road(&[
        "--method",
        "fe-mc",
        "--mesh",
        "coarse",
        "--dfc",
        "1.6",
        "--json",
        "--vtu",
        vtu.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["method"], "fe-mc");
    let fe = &r["fe"];
    assert_eq!(fe["converged"], true);
    assert!(fe["plastic_gauss_points"].as_u64().unwrap() > 0);
    let applied = fe["applied_quarter_kn"].as_f64().unwrap();
    let reaction = fe["reaction_quarter_kn"].as_f64().unwrap();
    assert!(
        (reaction / applied - 1.0).abs() < 1e-3,
        "{reaction} vs {applied}"
    );
    assert!((applied - r["tire_load_kn"].as_f64().unwrap() / 4.0).abs() < 1e-6);
    assert!(
        r["layers"][0]["max_plastic_strain_microstrain"]
            .as_f64()
            .unwrap()
            > 0.0
    );
    let text = std::fs::read_to_string(&vtu).unwrap();
    let cells = fe["elements"].as_u64().unwrap() as usize;
    assert!(text.contains(&format!("NumberOfCells=\"{cells}\"")));
    // One `12` (VTK_HEXAHEDRON) per cell in the types array.
    let types = text.split("Name=\"types\"").nth(1).unwrap();
    let types = &types[types.find('>').unwrap() + 1..types.find("</DataArray>").unwrap()];
    assert_eq!(
        types.split_whitespace().filter(|t| *t == "12").count(),
        cells
    );
    assert!(text.trim_end().ends_with("</VTKFile>"));
}

/// A modulus sweep (seed Table 5.8): a stiffer subgrade strains less.
#[test]
fn subgrade_modulus_sweep_reduces_subgrade_strain() {
    let o = road(&["--sweep", "subgrade-e=30,100,600", "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows: Value = serde_json::from_slice(&o.stdout).unwrap();
    let s: Vec<f64> = rows
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            r["report"]["layers"][3]["top_vertical_strain_microstrain"]
                .as_f64()
                .unwrap()
        })
        .collect();
    assert!(s[0] > s[1] && s[1] > s[2], "{s:?}");
    let o = road(&["--sweep", "payload=0,100,120"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).lines().count() == 4);
}

/// `--layers` stands in for a named section: the seed section spelled out gives the seed's answer, and a
/// layer without strength parameters is refused by the Mohr-Coulomb method with the reason.
#[test]
fn layers_spec_replaces_a_section() {
    let named = road(&["--json"]);
    let spelled = road(&[
        "--json",
        "--layers",
        "0.5:150:0.3,1.5:250:0.3,1.5:150:0.3,3.5:41:0.3",
    ]);
    assert!(
        spelled.status.success(),
        "{}",
        String::from_utf8_lossy(&spelled.stderr)
    );
    let a: Value = serde_json::from_slice(&named.stdout).unwrap();
    let b: Value = serde_json::from_slice(&spelled.stdout).unwrap();
    assert_eq!(a["surface_deflection_mm"], b["surface_deflection_mm"]);
    assert_eq!(
        a["layers"][3]["top_vertical_strain_microstrain"],
        b["layers"][3]["top_vertical_strain_microstrain"]
    );
    let o = road(&["--method", "fe-mc", "--layers", "0.5:150:0.3,3:41:0.3"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("seven fields"));
    let o = road(&["--layers", "0.5:150"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("layer 1 has 2 fields"));
}

/// `--sides` and `--bottom` set the finite-element block's supports apart (#18): roller sides over a fixed
/// bottom, the usual verification case, is its own problem, stiffer than rollers all round (which `--sides
/// rollers` alone used to mean) and softer than everything fixed; the report says which supports it used.
#[test]
fn fe_sides_and_bottom_are_set_apart() {
    let deflection = |sides: &str, bottom: &str| -> f64 {
        let o = road(&[
            "--method",
            "fe-elastic",
            "--mesh",
            "coarse",
            "--length-m",
            "30",
            "--width-m",
            "15",
            "--sides",
            sides,
            "--bottom",
            bottom,
            "--json",
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let r: Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(r["options"]["fe"]["sides"], sides, "{r}");
        assert_eq!(r["options"]["fe"]["bottom"], bottom, "{r}");
        r["surface_deflection_mm"].as_f64().unwrap()
    };
    let fixed = deflection("fixed", "fixed");
    let roller_sides = deflection("rollers", "fixed");
    let rollers = deflection("rollers", "rollers");
    assert!(
        fixed < roller_sides && roller_sides < rollers,
        "fixed {fixed}, roller sides over a fixed bottom {roller_sides}, rollers {rollers} mm"
    );
}

/// `haulmon road --method triaxial` (#18): each layer of the seed section in drained triaxial compression
/// at each confining stress levels off at the closed-form failure stress σ3 Kp + 2 c √Kp within 0.1 %, and
/// first yields once the axial stress has risen elastically to it, at (σ1f − σ3) / E. A layer without
/// strength is a clear error.
#[test]
fn triaxial_tests_each_layer_against_the_closed_form() {
    let o = road(&[
        "--method",
        "triaxial",
        "--confining-kpa",
        "0,150",
        "--axial-strain-pct",
        "4",
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows: Vec<Value> = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(rows.len(), 8);
    // The seed section's moduli, MPa (config/default.toml).
    let e_kpa = [150e3, 250e3, 150e3, 41e3];
    for (i, r) in rows.iter().enumerate() {
        let failure = r["failure_axial_kpa"].as_f64().unwrap();
        let peak = r["peak_axial_kpa"].as_f64().unwrap();
        assert!((peak / failure - 1.0).abs() < 1e-3, "{r}");
        let confining = r["confining_kpa"].as_f64().unwrap();
        let elastic = 100.0 * (failure - confining) / e_kpa[i / 2];
        let at = r["yield_axial_strain_pct"].as_f64().unwrap();
        // Yield comes on the first step past the elastic strain (steps of 4 % / 2,000).
        assert!(
            at >= elastic && at < elastic + 0.002 + 1e-9,
            "{r}: elastic {elastic}"
        );
    }
    let o = road(&["--method", "triaxial", "--layers", "1:100:0.3,2:50:0.3"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("no Mohr-Coulomb strength"));
}

/// An ill-conditioned section stops at the solve's Newton budget and says so (#37: Poisson's ratio
/// 0.4999999 in two layers cut back for 1,823 iterations and 82 s on the fine mesh).
#[test]
fn an_ill_conditioned_section_stops_at_the_newton_budget_and_says_so() {
    let layers = "0.5:150:0.4999999:1800:47:52:26,1.5:250:0.4999999:2000:40:48:24,\
                  1.5:150:0.3:2200:40:43:21.5,3.5:41:0.3:2500:23:35:17.5";
    let args = [
        "--method",
        "fe-mc",
        "--mesh",
        "coarse",
        "--load-kn",
        "1000",
        "--layers",
        layers,
    ];
    let o = road(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains(
            "NOT converged to the full load: stopped at the budget of 600 Newton iterations"
        ),
        "{text}"
    );
    // A sweep's row of a load not carried says so (#37: rows of zeros said nothing).
    let o = road(&[&args[..], &["--sweep", "wearing-e=150"]].concat());
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("NOT converged: load factor") && text.contains("(newton_budget)"),
        "{text}"
    );
}

/// #37: conjugate gradients on a nearly incompressible section ran one linear solve to 20 × its
/// equations (more than 400 s on the uniform mesh, 110 s here on the medium one). The solve now stops
/// when its CG budget is spent, the report says so (the text and the strain check) and names the solver
/// that does not depend on the conditioning, and that solver carries the same section.
#[test]
fn conjugate_gradients_stop_at_their_budget_on_an_ill_conditioned_section_and_say_so() {
    let layers = "0.5:150:0.4999999,1.5:250:0.4999999,1.5:150:0.3,3.5:41:0.3";
    let args = |solver| {
        [
            "--method",
            "fe-elastic",
            "--mesh",
            "medium",
            "--solver",
            solver,
            "--layers",
            layers,
        ]
    };
    let o = road(&[&args("pcg")[..], &["--json"]].concat());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: Value = serde_json::from_slice(&o.stdout).unwrap();
    let fe = &r["fe"];
    assert_eq!(fe["stopped_by"], "cg_budget", "{fe}");
    assert_eq!(fe["converged"], false, "{fe}");
    // Stopped at the budget, which is far below the 20 n of one linear solve before.
    let cap = fe["cg_iteration_budget"].as_u64().unwrap();
    let equations = fe["equations"].as_u64().unwrap();
    assert!(
        cap < 20 * equations / 4,
        "cap {cap} for {equations} equations"
    );
    // The rest of the budget went to the two stress updates, charged as the CG iterations they cost.
    let cg = fe["cg_iterations"].as_u64().unwrap();
    assert!(cg <= cap && cg * 10 > cap * 9, "{fe}");
    let text = String::from_utf8_lossy(&road(&args("pcg")).stdout).into_owned();
    assert!(
        text.contains(&format!(
            "NOT converged to the full load: conjugate gradients spent the solve's budget of {cap} \
             iterations, the stress updates counted in, after {cg} of their own"
        )) && text.contains("--solver cholesky")
            && text.contains("NO CHECK: the finite elements carried 0.000 of the load"),
        "{text}"
    );
    assert!(!text.contains("EXCEEDS"), "{text}");
    let o = road(&[&args("cholesky")[..], &["--json"]].concat());
    let r: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["fe"]["converged"], true, "{}", r["fe"]);
    assert!(r["fe"].get("stopped_by").is_none(), "{}", r["fe"]);
}
