//! `haulmon road --method triaxial`: a drained triaxial compression test of each layer's Mohr-Coulomb
//! material, the finite-element road's own return mapping at one point against the closed-form failure
//! stress, so that the material model can be checked from the command line (docs/ROAD.md).

use std::fmt::Write as _;

use serde::Serialize;

use haulmon_models::fe::mohr_coulomb::{
    triaxial_compression, triaxial_failure_kpa, MohrCoulomb, Return,
};
use haulmon_models::pavement::RoadSection;

/// Axial strain steps of one test; the step is the total strain over this.
const STEPS: usize = 2000;

/// One layer at one confining stress.
#[derive(Debug, Clone, Serialize)]
pub struct TriaxialRow {
    pub layer: String,
    pub confining_kpa: f64,
    /// The largest axial stress the material reached, kPa (compression positive).
    pub peak_axial_kpa: f64,
    /// σ3 Kp + 2 c √Kp, kPa.
    pub failure_axial_kpa: f64,
    /// peak / closed form − 1.
    pub error: f64,
    /// Axial strain at the first yielding step, % (absent: it stayed elastic).
    pub yield_axial_strain_pct: Option<f64>,
    /// Volumetric strain at the end, % (compression positive; negative: the sample dilates).
    pub final_volumetric_strain_pct: f64,
}

/// The highest confining stress, kPa (100 MPa: far beyond any soil test; the model takes it).
const MAX_CONFINING_KPA: f64 = 1e5;

/// Run the test on every layer of the section at each confining stress, to `axial_strain_pct`.
pub fn run(
    section_name: &str,
    section: &RoadSection,
    confining_kpa: &[f64],
    axial_strain_pct: f64,
) -> anyhow::Result<Vec<TriaxialRow>> {
    anyhow::ensure!(
        axial_strain_pct.is_finite() && axial_strain_pct > 0.0 && axial_strain_pct <= 50.0,
        "--axial-strain-pct must be above 0 and at most 50"
    );
    // Each value is a test per layer of 2,000 steps (2,000 values took 14 s), and a triaxial cell holds
    // at most some megapascals (1e300 ran and printed 300-digit stresses).
    anyhow::ensure!(
        !confining_kpa.is_empty()
            && confining_kpa.len() <= super::super::MAX_SWEEP_VALUES
            && confining_kpa
                .iter()
                .all(|c| (0.0..=MAX_CONFINING_KPA).contains(c)),
        "--confining-kpa: 1 to {} values, each 0 to {MAX_CONFINING_KPA} kPa",
        super::super::MAX_SWEEP_VALUES
    );
    let step = axial_strain_pct / 100.0 / STEPS as f64;
    let mut rows = Vec::new();
    for l in &section.layers {
        anyhow::ensure!(
            l.cohesion_kpa.is_finite() && l.friction_deg.is_finite() && l.dilation_deg.is_finite(),
            "section `{section_name}`, layer `{}`: no Mohr-Coulomb strength (give --layers in the long form \
             thickness:e:poisson:density:cohesion:friction:dilation)",
            l.name
        );
        let m = MohrCoulomb {
            e_kpa: l.e_mpa * 1000.0,
            poisson: l.poisson,
            cohesion_kpa: l.cohesion_kpa,
            friction_deg: l.friction_deg,
            dilation_deg: l.dilation_deg,
        };
        for &c in confining_kpa {
            let path = triaxial_compression(&m, c, step, STEPS)
                .map_err(|e| anyhow::anyhow!("layer `{}`: {e}", l.name))?;
            let peak = path.iter().map(|p| p.axial_kpa).fold(f64::MIN, f64::max);
            let failure = triaxial_failure_kpa(&m, c);
            let last = path.last().expect("STEPS > 0");
            rows.push(TriaxialRow {
                layer: l.name.clone(),
                confining_kpa: c,
                peak_axial_kpa: peak,
                failure_axial_kpa: failure,
                error: peak / failure - 1.0,
                yield_axial_strain_pct: path
                    .iter()
                    .find(|p| p.kind != Return::Elastic)
                    .map(|p| 100.0 * p.axial_strain),
                final_volumetric_strain_pct: 100.0
                    * (last.axial_strain + 2.0 * last.lateral_strain),
            });
        }
    }
    Ok(rows)
}

pub fn table(section_name: &str, rows: &[TriaxialRow]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "drained triaxial compression, section `{section_name}` (compression positive)\n"
    );
    let _ = writeln!(
        s,
        "{:<16} {:>10} {:>12} {:>14} {:>9} {:>11} {:>10}",
        "layer", "σ3 kPa", "peak σ1 kPa", "σ3Kp+2c√Kp", "error", "yield at %", "εv end %"
    );
    for r in rows {
        let _ = writeln!(
            s,
            "{:<16} {:>10.0} {:>12.1} {:>14.1} {:>+8.3}% {:>11} {:>10.3}",
            r.layer,
            r.confining_kpa,
            r.peak_axial_kpa,
            r.failure_axial_kpa,
            100.0 * r.error,
            r.yield_axial_strain_pct
                .map_or("elastic".to_string(), |v| format!("{v:.3}")),
            r.final_volumetric_strain_pct
        );
    }
    s
}
