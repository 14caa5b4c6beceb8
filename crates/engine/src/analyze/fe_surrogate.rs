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
    /// The grid loads the FE road carried, ascending.
    pub loads_kn: Vec<f64>,
    pub yielded_m3: Vec<f64>,
    /// The first grid load the FE road did not carry within the Newton budget (the section collapses
    /// under it, or its solve is too ill-conditioned to say): no yielded volume is given from the last
    /// carried load up. `None` when every grid load was carried.
    pub not_carried_kn: Option<f64>,
}

/// The work one surrogate's whole grid may take, in Newton iterations times mesh elements (an iteration's
/// cost grows with the mesh): 600 iterations of the seed section's fine mesh (8,736 elements). The seed
/// section's grid takes 150-170 (700-820 kPa, 500-3,000 kN), so this leaves room for sections four times
/// as hard; an ill-conditioned or collapsing section stops here instead of cutting back for minutes per
/// load (#37: a replay's set-up took over 120 s), and so does a section of many layers, whose mesh grades
/// toward every interface (eight 3.75 m layers: 32,256 elements, 162 iterations). At 5-10 µs per element
/// and iteration on two cores, a grid costs at most about 30-50 s.
/// `haulmon road` gives one solve the same work.
pub const SURROGATE_WORK: usize = SURROGATE_SEED_ITERATIONS * 8_736;

/// [`SURROGATE_WORK`] in Newton iterations of the seed section's fine mesh (for messages).
pub const SURROGATE_SEED_ITERATIONS: usize = 600;

/// The Newton iterations `work` buys on a mesh of `elements` (at most the FE road's default budget).
pub fn newton_iterations_for(work: usize, elements: usize) -> usize {
    (work / elements.max(1)).min(StepControl::default().max_total_iterations)
}

/// One surrogate computed at a time in a process: each holds its mesh's factor (up to some 1.5 GB for the
/// largest section the limits allow), and the sections of a site start theirs together (#37: two such
/// sections took 2.9 GB at once).
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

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
        let mut spent = 0;
        let mut not_carried_kn = None;
        // A poisoned lock only means another surrogate's thread panicked; its solve is over.
        let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
        for &f in &loads {
            let mut p = FeProblem {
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
            let mesh = fe::build_mesh(&p);
            let elements = mesh.element_count().max(1);
            p.steps.max_total_iterations =
                newton_iterations_for(SURROGATE_WORK.saturating_sub(spent), elements);
            let s = match fe::solve_on(&p, mesh) {
                Ok(s) => s,
                // The geostatic step is the same for every load: after the first load's, it fails
                // only for want of the iterations left.
                Err(FeError::Geostatic) if !yielded.is_empty() => {
                    not_carried_kn = Some(f);
                    break;
                }
                Err(e) => return Err(e),
            };
            spent += elements * s.newton_iterations();
            // A larger load would not be carried either, and the yielded volume at a partial load
            // factor would understate the road's (#37).
            if s.load_factor < 1.0 {
                not_carried_kn = Some(f);
                break;
            }
            let v: f64 = (0..s.mesh.element_count())
                .map(|e| s.yielded_volume_m3(e))
                .sum();
            yielded.push(v);
        }
        loads.truncate(yielded.len());
        Ok(FeSurrogate {
            loads_kn: loads,
            yielded_m3: yielded,
            not_carried_kn,
        })
    }

    /// Yielded volume at a tire load (0 below the grid's first load, held at the last above it); `None`
    /// above the last carried load of a section that did not carry the whole grid.
    pub fn yielded_at(&self, load_kn: f64) -> Option<f64> {
        let (l, v) = (&self.loads_kn, &self.yielded_m3);
        if load_kn <= 0.0 {
            return Some(0.0);
        }
        if let Some(&first) = l.first() {
            if load_kn <= first {
                return Some(v[0] * load_kn / first);
            }
        }
        for i in 1..l.len() {
            if load_kn <= l[i] {
                let t = (load_kn - l[i - 1]) / (l[i] - l[i - 1]);
                return Some(v[i - 1] + t * (v[i] - v[i - 1]));
            }
        }
        if self.not_carried_kn.is_some() {
            return None;
        }
        Some(*v.last().unwrap_or(&0.0))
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
        let mid = s.yielded_at(1500.0).unwrap();
        assert!(
            mid >= s.yielded_m3[1].min(s.yielded_m3[2])
                && mid <= s.yielded_m3[1].max(s.yielded_m3[2])
        );
        assert_eq!(s.yielded_at(5000.0), Some(s.yielded_m3[2]));
        assert_eq!(s.not_carried_kn, None);
    }

    /// A section that does not carry the grid's loads ends the grid there, within the budget, and gives
    /// no volume above its last carried load (#37: Poisson's ratio 0.4999999 set a replay's FE road up for
    /// over 120 s, and the volume at a partial load factor was taken for the load's).
    #[test]
    fn a_section_that_does_not_carry_a_load_ends_the_grid_there() {
        let mut section = Config::default().road_sections["seed"].clone();
        for l in &mut section.layers[..2] {
            l.poisson = 0.4999999;
        }
        let s = FeSurrogate::build(&section, &[500.0, 1000.0, 2000.0], 820.0, "coarse").unwrap();
        let carried = s.loads_kn.len();
        assert!(carried < 3, "{s:?}");
        assert_eq!(s.not_carried_kn, Some([500.0, 1000.0, 2000.0][carried]));
        assert_eq!(s.yielded_m3.len(), carried);
        assert_eq!(s.yielded_at(2000.0), None);
    }
}
