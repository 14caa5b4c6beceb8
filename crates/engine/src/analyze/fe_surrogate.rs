//! The finite-element surrogate of a road section for the segment analysis: the yielded volume of the
//! road under one tire at a grid of loads, from the Mohr-Coulomb FE road on the fine mesh, interpolated in
//! load. Its own module because the shipped table of the built-in sections (`fe_table`) is keyed by a hash
//! of this file and the FE sources (build.rs), and nothing else should invalidate it.

use serde::Serialize;

use haulmon_models::fe::{
    self, FeError, FeProblem, MeshSpec, Patch, StepControl, Support, TireLoad,
};
use haulmon_models::pavement::RoadSection;

/// The mesh of the segment analysis's surrogate, the finest preset. The coarse mesh was used until #18:
/// on the seed block at 700 kPa its yielded volume was 2.5x the fine mesh's at 500 kN and +57 % at
/// 1,000 kN (+5 % and -3 % at 2,000 and 3,000 kN), the medium mesh's +74 % and +19 %: at the loads where
/// the trucks' passes lie the volume still moves between medium and fine (docs/ROAD.md, "Mesh
/// convergence"). Its cost (17-20 s a section on two cores) is paid once per section and inflation
/// pressure, on the surrogate's worker thread and then from the calibration cache, and not at all for the
/// built-in sections (the shipped table, `fe_table`).
pub const SURROGATE_MESH: &str = "fine";

/// The finite-element surrogate of one section: yielded volume of the road (m³, all layers) under a single
/// tire at each grid load, from fe-mc on a mesh preset (the analysis uses `SURROGATE_MESH`); interpolated
/// linearly in load.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FeSurrogate {
    pub loads_kn: Vec<f64>,
    pub yielded_m3: Vec<f64>,
}

impl FeSurrogate {
    pub fn build(
        section: &RoadSection,
        loads_kn: &[f64],
        pressure_kpa: f64,
        mesh: &str,
    ) -> Result<FeSurrogate, FeError> {
        let mesh = MeshSpec::preset(mesh)
            .ok_or_else(|| FeError::Invalid(format!("no mesh preset named {mesh}")))?;
        let mut loads: Vec<f64> = loads_kn.to_vec();
        loads.sort_by(f64::total_cmp);
        let mut yielded = Vec::with_capacity(loads.len());
        for &f in &loads {
            let p = FeProblem {
                layers: section.layers.clone(),
                // The seed's road block (Table 5.6).
                length_m: 100.0,
                width_m: 15.0,
                sides: Support::Fixed,
                bottom: Support::Fixed,
                load: TireLoad {
                    force_kn: f,
                    pressure_kpa,
                    patch: Patch::Circle,
                    dual_spacing_m: None,
                },
                mesh,
                plastic: true,
                solver: fe::sparse::SolverKind::Cholesky,
                ordering: fe::Ordering::NestedDissection,
                steps: StepControl::default(),
            };
            let s = fe::solve(&p)?;
            let v: f64 = (0..s.mesh.element_count())
                .map(|e| s.yielded_volume_m3(e))
                .sum();
            yielded.push(v);
        }
        Ok(FeSurrogate {
            loads_kn: loads,
            yielded_m3: yielded,
        })
    }

    /// Yielded volume at a tire load (0 below the grid's first load, held at the last above it).
    pub fn yielded_at(&self, load_kn: f64) -> f64 {
        let (l, v) = (&self.loads_kn, &self.yielded_m3);
        if l.is_empty() || load_kn <= 0.0 {
            return 0.0;
        }
        if load_kn <= l[0] {
            return v[0] * load_kn / l[0];
        }
        for i in 1..l.len() {
            if load_kn <= l[i] {
                let t = (load_kn - l[i - 1]) / (l[i] - l[i - 1]);
                return v[i - 1] + t * (v[i] - v[i - 1]);
            }
        }
        *v.last().unwrap_or(&0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use haulmon_core::config::Config;

    #[test]
    fn fe_surrogate_yields_more_under_more_load() {
        let c = Config::default();
        let s = FeSurrogate::build(
            &c.road_sections["seed"],
            &[2000.0, 500.0, 1000.0],
            820.0,
            "coarse",
        )
        .unwrap();
        assert_eq!(s.loads_kn, vec![500.0, 1000.0, 2000.0]);
        assert!(s.yielded_m3[2] > s.yielded_m3[0], "{:?}", s.yielded_m3);
        let mid = s.yielded_at(1500.0);
        assert!(
            mid >= s.yielded_m3[1].min(s.yielded_m3[2])
                && mid <= s.yielded_m3[1].max(s.yielded_m3[2])
        );
        assert_eq!(s.yielded_at(5000.0), s.yielded_m3[2]);
    }
}
