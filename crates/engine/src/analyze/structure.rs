//! Structural response of a haul-road section to the measured tire loads: subgrade-top vertical strain per
//! pass from layered elastic theory, damage by a strain-based transfer function (Miner's sum), and a
//! finite-element Mohr-Coulomb surrogate for the elastoplastic part (yielded volume against tire load,
//! `fe_surrogate`).
//!
//! Linear elasticity makes the strain proportional to the load for a fixed contact patch, so each (section,
//! truck model) needs two layered solutions, not one per pass: the subgrade-top strain per kN of a single
//! front tire and per kN of each tire of the rear dual set, with the patch sized at the model's maximum
//! static tire load and inflation pressure. (At the subgrade top, 3.5 m down in the seed's section, the
//! patch size changes the strain by well under 1 % over the load range; the resultant is what counts.)

use serde::Serialize;

use haulmon_models::layered::{Bottom, CircularLoad, LayeredError, Solver};
use haulmon_models::pavement::RoadSection;

/// Damage per load repetition: 1 / N with N = (k / ε)^b, ε the subgrade-top vertical strain in
/// microstrain. Default k = 9300, b = 7: the Austroads subgrade strain criterion (Austroads 2004, Pavement
/// Design — A Guide to the Structural Design of Road Pavements), the usual mechanistic check for granular
/// roads. Haul roads are far heavier than the roads it was fitted to, so treat the absolute life as an index
/// and the ranking of segments as the result.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TransferFunction {
    pub k_microstrain: f64,
    pub exponent: f64,
}

impl TransferFunction {
    pub fn damage(&self, strain_microstrain: f64) -> f64 {
        if strain_microstrain <= 0.0 {
            0.0
        } else {
            (strain_microstrain / self.k_microstrain).powf(self.exponent)
        }
    }
}

/// Subgrade-top strain per kN of tire load for one truck model on one section.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct UnitStrains {
    /// µε per kN of a single tire (front).
    pub single_per_kn: f64,
    /// µε per kN of each tire of the rear dual set (both tires equally loaded).
    pub dual_per_kn: f64,
}

/// Depth of the top of the last layer (the subgrade), m.
pub fn subgrade_top_m(section: &RoadSection) -> f64 {
    section.layers[..section.layers.len().saturating_sub(1)]
        .iter()
        .map(|l| l.thickness_m)
        .sum()
}

/// Unit strains under the load centre (single) and under a tire and mid-way (dual; the larger), 1 mm into
/// the subgrade, on an elastic half-space below the last layer.
pub fn unit_strains(
    section: &RoadSection,
    static_tire_kn: f64,
    inflation_kpa: f64,
    dual_spacing_m: f64,
) -> Result<UnitStrains, LayeredError> {
    let system = haulmon_models::pavement::layered_system(&section.layers, Bottom::HalfSpace);
    let radius = (static_tire_kn / (std::f64::consts::PI * inflation_kpa)).sqrt();
    let z = subgrade_top_m(section) + 1e-3;
    let solver = Solver::new(system, radius, dual_spacing_m + 1.0, z)?;
    let one = CircularLoad {
        x_m: 0.0,
        y_m: 0.0,
        pressure_kpa: inflation_kpa,
        radius_m: radius,
    };
    let single = -solver.response(&[one], 0.0, 0.0, z).ezz * 1e6 / static_tire_kn;
    let pair = [
        one,
        CircularLoad {
            x_m: dual_spacing_m,
            ..one
        },
    ];
    let dual = [0.0, dual_spacing_m / 2.0]
        .iter()
        .map(|&x| -solver.response(&pair, x, 0.0, z).ezz)
        .fold(f64::MIN, f64::max)
        * 1e6
        / static_tire_kn;
    Ok(UnitStrains {
        single_per_kn: single,
        dual_per_kn: dual,
    })
}

/// The seed's empirical design forces (eqs 6.1–6.4): maximum 2.86 and average 1.75 x the static tire
/// force, scaled by the payload ratio (100 ± P) / 100; eq 6.5 turns a force into tonnes.
pub fn seed_design_forces_kn(static_tire_kn: f64, payload_ratio: f64) -> (f64, f64) {
    (
        2.86 * payload_ratio * static_tire_kn,
        1.75 * payload_ratio * static_tire_kn,
    )
}

/// Eq 6.5: a tire force in kN as tonnes (t = F / (1000 g) with F in N).
pub fn force_kn_as_tonnes(force_kn: f64) -> f64 {
    force_kn * 1000.0 / (1000.0 * haulmon_models::mbd::G)
}

#[cfg(test)]
mod tests {
    use super::*;
    use haulmon_core::config::Config;

    #[test]
    fn transfer_function_is_the_austroads_form() {
        let t = TransferFunction {
            k_microstrain: 9300.0,
            exponent: 7.0,
        };
        // N = (9300 / 930)^7 = 1e7 repetitions.
        assert!((1.0 / t.damage(930.0) - 1e7).abs() < 1e-3);
        assert_eq!(t.damage(0.0), 0.0);
    }

    /// Unit strains reproduce `haulmon road`'s layered answer (the same solver at the rated load), a dual
    /// set strains the subgrade more per tire... but less than two single tires, and a weaker subgrade
    /// strains more.
    #[test]
    fn unit_strains_scale_with_load_and_weak_subgrades_strain_more() {
        let c = Config::default();
        let seed = &c.road_sections["seed"];
        let u = unit_strains(seed, 1024.83, 820.0, 1.6).unwrap();
        // docs/ROAD.md: 560 µε at the seed's subgrade top under the rated 797F tire.
        assert!(
            (u.single_per_kn * 1024.83 - 560.0).abs() < 2.0,
            "{}",
            u.single_per_kn * 1024.83
        );
        assert!(u.dual_per_kn > u.single_per_kn && u.dual_per_kn < 2.0 * u.single_per_kn);
        let mut weak = seed.clone();
        weak.layers[3].e_mpa = 20.0;
        let w = unit_strains(&weak, 1024.83, 820.0, 1.6).unwrap();
        assert!(
            w.single_per_kn > 1.3 * u.single_per_kn,
            "{} vs {}",
            w.single_per_kn,
            u.single_per_kn
        );
    }

    #[test]
    fn seed_design_forces_follow_eqs_6_1_to_6_5() {
        let (max, ave) = seed_design_forces_kn(1000.0, 1.1);
        assert!((max - 3146.0).abs() < 1e-9 && (ave - 1925.0).abs() < 1e-9);
        // 1000 kN over g (9.81) is 101.9 t.
        assert!((force_kn_as_tonnes(1000.0) - 1000.0 / 9.81).abs() < 1e-9);
    }
}
