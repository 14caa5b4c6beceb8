//! The haul road's layered structure: one material type for every road model (the multibody road units,
//! layered elastic theory and the finite-element road), the section that stacks them, and the seed's
//! limiting vertical strain per haul road category.

use serde::{Deserialize, Serialize};

use crate::layered::{Bottom, LayeredSystem};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoadLayer {
    pub name: String,
    /// Ignored for the last layer on a half-space bottom (layered theory).
    pub thickness_m: f64,
    pub e_mpa: f64,
    pub poisson: f64,
    /// Weight of the layer (the multibody road units' mass, the finite-element gravity step); 0 for a
    /// weightless layer.
    pub density_kg_m3: f64,
    /// Mohr-Coulomb strength: cohesion, friction and dilation angles. NaN where not given: only the
    /// Mohr-Coulomb method uses them, and it refuses a layer without them.
    pub cohesion_kpa: f64,
    pub friction_deg: f64,
    pub dilation_deg: f64,
}

impl RoadLayer {
    /// A weightless elastic layer without strength parameters: all that layered elastic theory and the
    /// elastic finite-element road need of a layer.
    pub fn elastic(name: &str, thickness_m: f64, e_mpa: f64, poisson: f64) -> RoadLayer {
        RoadLayer {
            name: name.to_string(),
            thickness_m,
            e_mpa,
            poisson,
            density_kg_m3: 0.0,
            cohesion_kpa: f64::NAN,
            friction_deg: f64::NAN,
            dilation_deg: f64::NAN,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoadSection {
    /// Top down: wearing course, base, subbase, subgrade.
    pub layers: Vec<RoadLayer>,
    pub layer_damping_ns_per_m: f64,
    /// Haul road category for the limiting vertical strain (seed Table 2.1): I, II or III.
    #[serde(default = "category_ii")]
    pub category: String,
}

fn category_ii() -> String {
    "II".to_string()
}

/// The limiting vertical strain of a haul road category, microstrain (seed Table 2.1).
pub fn lvs_microstrain(category: &str) -> Option<f64> {
    match category {
        "I" => Some(900.0),
        "II" => Some(1500.0),
        "III" => Some(2000.0),
        _ => None,
    }
}

/// Road layers, top down, as a layered elastic system on the given bottom.
pub fn layered_system(layers: &[RoadLayer], bottom: Bottom) -> LayeredSystem {
    LayeredSystem {
        layers: layers.to_vec(),
        bottom,
    }
}
