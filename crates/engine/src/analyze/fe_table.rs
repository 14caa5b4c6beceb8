//! The shipped fine-mesh surrogate tables (`crates/engine/data/fe_surrogates.json`): the finite-element
//! surrogate of every built-in road section at every built-in truck model's inflation pressure and the
//! default grid of loads, computed on the fine mesh ahead of time, so that a replay or a daemon start on
//! the built-in config never runs the 17-20 s of fine-mesh solves (the default-path speed of #19 stays).
//!
//! The file names the FE version it was computed with (a SHA-256 of the FE sources, build.rs); a table of
//! another version is never used, so an FE change cannot give stale numbers: until the file is made again
//! the surrogate is computed (and cached) as for any other section, and the test below fails. Make it
//! again with
//!
//! ```text
//! cargo run --release -p haulmon-engine --example fe_surrogate_table -- crates/engine/data/fe_surrogates.json
//! ```

use std::sync::OnceLock;

use serde::{Deserialize, Serialize};

use super::fe_surrogate::{FeSurrogate, SURROGATE_MESH};
use haulmon_core::config::Config;
use haulmon_models::fe::FeError;
use haulmon_models::pavement::{RoadLayer, RoadSection};

/// The FE version of this build.
pub const FE_VERSION: &str = env!("HAULMON_FE_SOURCES_SHA256");

const SHIPPED: &str = include_str!("../../data/fe_surrogates.json");

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FeTable {
    pub fe_version: String,
    pub mesh: String,
    pub entries: Vec<FeTableEntry>,
}

/// One section's surrogate: the layers (all the FE road reads of a section), the inflation pressure and
/// the surrogate at its loads.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FeTableEntry {
    pub layers: Vec<RoadLayer>,
    pub pressure_kpa: f64,
    pub loads_kn: Vec<f64>,
    pub yielded_m3: Vec<f64>,
}

/// The shipped table, when it is of this build's FE version and mesh.
fn shipped() -> Option<&'static FeTable> {
    static TABLE: OnceLock<Option<FeTable>> = OnceLock::new();
    TABLE
        .get_or_init(|| {
            let table: FeTable = match serde_json::from_str(SHIPPED) {
                Ok(t) => t,
                Err(e) => {
                    tracing::warn!("the shipped finite-element surrogate table is unreadable: {e}");
                    return None;
                }
            };
            let current = table.fe_version == FE_VERSION && table.mesh == SURROGATE_MESH;
            if !current {
                tracing::debug!(
                    "the shipped finite-element surrogate table is of another FE version"
                );
            }
            current.then_some(table)
        })
        .as_ref()
}

/// The shipped surrogate of `section` at `pressure_kpa` over exactly `loads_kn` (in any order), if any.
pub fn lookup(section: &RoadSection, loads_kn: &[f64], pressure_kpa: f64) -> Option<FeSurrogate> {
    let mut loads = loads_kn.to_vec();
    loads.sort_by(f64::total_cmp);
    shipped()?
        .entries
        .iter()
        .find(|e| {
            e.layers == section.layers && e.pressure_kpa == pressure_kpa && e.loads_kn == loads
        })
        .map(|e| FeSurrogate {
            loads_kn: e.loads_kn.clone(),
            yielded_m3: e.yielded_m3.clone(),
            not_carried_kn: None,
        })
}

/// The table for `config`: every road section at every distinct inflation pressure of its `[dynamics.*]`,
/// over `segments.fe_surrogate_loads_kn`, on the surrogate's mesh.
pub fn build(config: &Config) -> Result<FeTable, FeError> {
    let mut pressures: Vec<f64> = config
        .dynamics
        .values()
        .map(|d| d.tire_inflation_kpa)
        .collect();
    pressures.sort_by(f64::total_cmp);
    pressures.dedup();
    let mut entries = Vec::new();
    for section in config.road_sections.values() {
        for &pressure_kpa in &pressures {
            let s = FeSurrogate::build(
                section,
                &config.segments.fe_surrogate_loads_kn,
                pressure_kpa,
                SURROGATE_MESH,
            )?;
            // The table holds whole grids only (`lookup` matches the grid asked for).
            if let Some(kn) = s.not_carried_kn {
                return Err(FeError::Invalid(format!(
                    "a built-in road section does not carry {kn} kN at {pressure_kpa} kPa on the {SURROGATE_MESH} mesh"
                )));
            }
            entries.push(FeTableEntry {
                layers: section.layers.clone(),
                pressure_kpa,
                loads_kn: s.loads_kn,
                yielded_m3: s.yielded_m3,
            });
        }
    }
    Ok(FeTable {
        fe_version: FE_VERSION.to_string(),
        mesh: SURROGATE_MESH.to_string(),
        entries,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use haulmon_models::fe::{self, FeProblem, MeshSpec, Patch, StepControl, Support, TireLoad};

    /// The shipped table is of this build's FE version and covers every built-in section and pressure, so
    /// the built-in config never solves a fine mesh at run time; and its numbers are the FE road's: the
    /// lowest load of the seed section at 700 kPa solved here on the fine mesh, independently of the
    /// surrogate builder, gives the shipped yielded volume. (The coarse mesh the surrogate ran on until #18
    /// gave 0.912 m³ there against the fine mesh's 0.371.)
    #[test]
    fn the_shipped_table_is_current_complete_and_the_fine_meshs_answer() {
        let c = Config::default();
        let table = shipped().expect(
            "crates/engine/data/fe_surrogates.json is of another FE version: make it again (fe_table.rs)",
        );
        let expected = build_keys(&c);
        assert_eq!(table.entries.len(), expected.len());
        for (section, pressure) in &expected {
            assert!(
                lookup(section, &c.segments.fe_surrogate_loads_kn, *pressure).is_some(),
                "no shipped surrogate at {pressure} kPa"
            );
        }
        let seed = &c.road_sections["seed"];
        let shipped = lookup(seed, &c.segments.fe_surrogate_loads_kn, 700.0).unwrap();
        // What the segment analysis takes, with no cache: the shipped table.
        let analysed = super::super::calibrate::fe_surrogate(
            &crate::calibration_cache::CalibrationCache::off(),
            seed,
            &c.segments.fe_surrogate_loads_kn,
            700.0,
        )
        .unwrap();
        assert_eq!(analysed, shipped);
        let problem = FeProblem {
            layers: seed.layers.clone(),
            length_m: 100.0,
            width_m: 15.0,
            sides: Support::Fixed,
            bottom: Support::Fixed,
            load: TireLoad {
                force_kn: shipped.loads_kn[0],
                pressure_kpa: 700.0,
                patch: Patch::Circle,
                dual_spacing_m: None,
            },
            mesh: MeshSpec::preset("fine").unwrap(),
            plastic: true,
            solver: fe::sparse::SolverKind::Cholesky,
            ordering: fe::Ordering::NestedDissection,
            steps: StepControl::default(),
        };
        let s = fe::solve(&problem).unwrap();
        let fine: f64 = (0..s.mesh.element_count())
            .map(|e| s.yielded_volume_m3(e))
            .sum();
        assert!(
            (shipped.yielded_m3[0] - fine).abs() <= 1e-9 * fine,
            "shipped {} m³, fine mesh {fine} m³",
            shipped.yielded_m3[0]
        );
    }

    fn build_keys(c: &Config) -> Vec<(RoadSection, f64)> {
        let mut pressures: Vec<f64> = c.dynamics.values().map(|d| d.tire_inflation_kpa).collect();
        pressures.sort_by(f64::total_cmp);
        pressures.dedup();
        c.road_sections
            .values()
            .flat_map(|s| pressures.iter().map(move |p| (s.clone(), *p)))
            .collect()
    }

    /// Another section, pressure or grid of loads is not in the table.
    #[test]
    fn only_the_exact_inputs_are_looked_up() {
        let c = Config::default();
        let seed = &c.road_sections["seed"];
        let loads = &c.segments.fe_surrogate_loads_kn;
        let mut reversed = loads.clone();
        reversed.reverse();
        assert!(lookup(seed, loads, 820.0).is_some());
        assert_eq!(lookup(seed, &reversed, 820.0), lookup(seed, loads, 820.0));
        assert!(lookup(seed, loads, 821.0).is_none());
        assert!(lookup(seed, &loads[1..], 820.0).is_none());
        let mut weak = seed.clone();
        weak.layers[3].e_mpa = 15.0;
        assert!(lookup(&weak, loads, 820.0).is_none());
    }
}
