//! The segment analysis's fixed model runs, each read from the calibration cache when it holds them
//! (`crate::calibration_cache`): the roughness calibration (multibody rides over a reference road), the
//! unit strains (layered elastic theory) and the finite-element surrogate table of a road section. Each
//! function's cache key is every input it passes to the models; this file and the models' sources are
//! hashed into the key's model version (build.rs), so a change here is a new key too.

use serde::Serialize;

use super::fe_surrogate::{FeSurrogate, SURROGATE_MESH};
use super::fe_table;
use super::structure::{self, UnitStrains};
use crate::calibration_cache::{Cached, CalibrationCache};
use haulmon_core::config::TruckModel;
use haulmon_models::fe::FeError;
use haulmon_models::layered::LayeredError;
use haulmon_models::mbd::response::{ReferenceMeanSquares, Response};
use haulmon_models::mbd::trucks::{build, Loading, TruckDynamics, TruckKind};
use haulmon_models::pavement::RoadSection;

/// Length of the reference road the calibration rides, m, and its profile's seed: fixed, so a
/// calibration never depends on the data.
const REFERENCE_LENGTH_M: f64 = 1500.0;
const REFERENCE_SEED: u64 = 1;

impl Cached for ReferenceMeanSquares {
    const KIND: &'static str = "roughness";
    fn to_values(&self) -> Vec<f64> {
        self.bands()
            .iter()
            .flat_map(|&(ee, el, ll)| [ee, el, ll])
            .collect()
    }
    fn from_values(v: &[f64]) -> Option<ReferenceMeanSquares> {
        if !v.len().is_multiple_of(3) {
            return None;
        }
        ReferenceMeanSquares::from_bands(v.chunks_exact(3).map(|c| (c[0], c[1], c[2])).collect())
    }
}

impl Cached for UnitStrains {
    const KIND: &'static str = "unit-strains";
    fn to_values(&self) -> Vec<f64> {
        vec![self.single_per_kn, self.dual_per_kn]
    }
    fn from_values(v: &[f64]) -> Option<UnitStrains> {
        match *v {
            [single_per_kn, dual_per_kn] => Some(UnitStrains {
                single_per_kn,
                dual_per_kn,
            }),
            _ => None,
        }
    }
}

/// Stored as the loads, then the yielded volumes.
impl Cached for FeSurrogate {
    const KIND: &'static str = "fe-surrogate";
    /// The loads, the volumes, then the first load not carried (NaN: every load was).
    fn to_values(&self) -> Vec<f64> {
        self.loads_kn
            .iter()
            .chain(&self.yielded_m3)
            .copied()
            .chain([self.not_carried_kn.unwrap_or(f64::NAN)])
            .collect()
    }
    fn from_values(v: &[f64]) -> Option<FeSurrogate> {
        let (&last, v) = v.split_last()?;
        if !v.len().is_multiple_of(2) {
            return None;
        }
        let (loads, yielded) = v.split_at(v.len() / 2);
        Some(FeSurrogate {
            loads_kn: loads.to_vec(),
            yielded_m3: yielded.to_vec(),
            not_carried_kn: (!last.is_nan()).then_some(last),
        })
    }
}

/// The roughness calibration of one truck model: reference mean squares of its strut pressures on the
/// reference road (class D, seed 1), from the multibody response library.
pub fn roughness_reference(
    cache: &CalibrationCache,
    truck: &TruckModel,
    dynamics: &TruckDynamics,
    road: &RoadSection,
) -> ReferenceMeanSquares {
    #[derive(Serialize)]
    struct Inputs<'a> {
        truck: &'a TruckModel,
        dynamics: &'a TruckDynamics,
        road: &'a RoadSection,
        length_m: f64,
        seed: u64,
    }
    let inputs = Inputs {
        truck,
        dynamics,
        road,
        length_m: REFERENCE_LENGTH_M,
        seed: REFERENCE_SEED,
    };
    let built = cache.get_or_build(&inputs, || {
        let lib = Response::build(truck, dynamics, road, REFERENCE_LENGTH_M, REFERENCE_SEED);
        let rated = Loading {
            payload_fraction: 1.0,
            cg_forward_m: 0.0,
            cg_left_m: 0.0,
        };
        let a = build(TruckKind::Full, truck, dynamics, road, &rated).strut_areas_m2;
        Ok::<_, std::convert::Infallible>(ReferenceMeanSquares::new(
            &lib,
            &[a[0], a[1], a[2], a[3]],
        ))
    });
    match built {
        Ok(r) => r,
        Err(never) => match never {},
    }
}

/// Subgrade-top strain per kN of tire load (`structure::unit_strains`).
pub fn unit_strains(
    cache: &CalibrationCache,
    section: &RoadSection,
    static_tire_kn: f64,
    inflation_kpa: f64,
    dual_spacing_m: f64,
) -> Result<UnitStrains, LayeredError> {
    let inputs = (section, static_tire_kn, inflation_kpa, dual_spacing_m);
    cache.get_or_build(&inputs, || {
        structure::unit_strains(section, static_tire_kn, inflation_kpa, dual_spacing_m)
    })
}

/// The finite-element surrogate table of a section: the shipped one of a built-in section
/// (`fe_table`), else from the cache or built on the surrogate's mesh (`FeSurrogate::build`).
pub fn fe_surrogate(
    cache: &CalibrationCache,
    section: &RoadSection,
    loads_kn: &[f64],
    pressure_kpa: f64,
) -> Result<FeSurrogate, FeError> {
    if let Some(shipped) = fe_table::lookup(section, loads_kn, pressure_kpa) {
        return Ok(shipped);
    }
    let inputs = (section, loads_kn, pressure_kpa);
    cache.get_or_build(&inputs, || {
        FeSurrogate::build(section, loads_kn, pressure_kpa, SURROGATE_MESH)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use haulmon_core::config::Config;

    /// Each result stored and read back is the same to the bit, and a value list of another shape is
    /// refused (so its entry is rebuilt).
    #[test]
    fn results_round_trip_through_their_values() {
        let r = ReferenceMeanSquares::from_bands(vec![(1.5, -0.0, 3.0); 5]).unwrap();
        let back = ReferenceMeanSquares::from_values(&r.to_values()).unwrap();
        assert_eq!(back.bands(), r.bands());
        assert!(ReferenceMeanSquares::from_values(&[1.0; 12]).is_none());
        assert!(ReferenceMeanSquares::from_values(&[1.0; 14]).is_none());
        let u = UnitStrains {
            single_per_kn: 0.5,
            dual_per_kn: 0.25,
        };
        assert_eq!(UnitStrains::from_values(&u.to_values()), Some(u));
        assert_eq!(UnitStrains::from_values(&[1.0]), None);
        let f = FeSurrogate {
            loads_kn: vec![500.0, 1000.0],
            yielded_m3: vec![0.0, 0.125],
            not_carried_kn: None,
        };
        assert_eq!(FeSurrogate::from_values(&f.to_values()), Some(f));
        let g = FeSurrogate {
            loads_kn: vec![500.0],
            yielded_m3: vec![0.25],
            not_carried_kn: Some(1000.0),
        };
        assert_eq!(FeSurrogate::from_values(&g.to_values()), Some(g));
        assert_eq!(FeSurrogate::from_values(&[1.0, 2.0]), None);
        assert_eq!(FeSurrogate::from_values(&[]), None);
    }

    /// A warm cache gives the unit strains a cold build gives, and another section is another entry.
    #[test]
    fn unit_strains_read_back_equal_their_build() {
        let dir = tempfile::tempdir().unwrap();
        let cache = CalibrationCache::at(dir.path());
        let c = Config::default();
        let seed = &c.road_sections["seed"];
        let cold = unit_strains(&cache, seed, 1024.83, 820.0, 1.6).unwrap();
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        let warm = unit_strains(&cache, seed, 1024.83, 820.0, 1.6).unwrap();
        assert_eq!(cold, warm);
        assert_eq!(
            cold,
            structure::unit_strains(seed, 1024.83, 820.0, 1.6).unwrap()
        );
        let mut weak = seed.clone();
        weak.layers[3].e_mpa = 20.0;
        unit_strains(&cache, &weak, 1024.83, 820.0, 1.6).unwrap();
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2);
    }
}
