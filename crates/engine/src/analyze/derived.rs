//! Per-sample derived metrics: rack/pitch/roll, strut force, DFC, and the dynamic strut pressure.

use haulmon_core::config::TruckModel;
use haulmon_core::sample::{StrutSample, Torsion};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Derived {
    pub torsion: Torsion,
    /// Strut force, kN = pressure (kPa) x effective bearing area (m^2). Seed eq 4.23 prints the division the
    /// wrong way round (ERRATA 1); force is pressure times area.
    pub force_kn: [f32; 4],
    /// Dynamic force coefficient = strut force / maximum static tire load (seed eq 4.24, ERRATA 6).
    pub dfc: [f32; 4],
    /// Strut pressure minus the truck's running baseline in the same load state, kPa; NaN while the
    /// baseline warms up. Filled by the rough-road analyzer.
    pub dynamic_kpa: [f32; 4],
}

impl Derived {
    pub fn of(s: &StrutSample, model: &TruckModel) -> Derived {
        let areas = [
            model.front_strut_area_m2,
            model.front_strut_area_m2,
            model.rear_strut_area_m2,
            model.rear_strut_area_m2,
        ];
        let mut force_kn = [0f32; 4];
        let mut dfc = [0f32; 4];
        for k in 0..4 {
            let f = s.strut_kpa[k] as f64 * areas[k];
            force_kn[k] = f as f32;
            dfc[k] = (f / model.max_static_tire_load_kn) as f32;
        }
        Derived {
            torsion: Torsion::from_struts(&s.strut_kpa),
            force_kn,
            dfc,
            dynamic_kpa: [f32::NAN; 4],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use haulmon_core::config::Config;

    #[test]
    fn strut_force_is_pressure_times_area_and_dfc_divides_by_static_load() {
        let c = Config::default();
        let m = &c.truck_models["793C"];
        let mut s = crate::testutil::sample(0, 0);
        s.strut_kpa = [8000.0, 8000.0, 10000.0, 10000.0];
        let d = Derived::of(&s, m);
        // 8,000 kPa x 0.126 m^2 = 1,008 kN; / 667.8 kN = 1.50943...
        assert!((d.force_kn[0] - 1008.0).abs() < 1e-3);
        assert!((d.force_kn[2] - 1140.0).abs() < 1e-3);
        assert!((d.dfc[0] as f64 - 1008.0 / 667.8).abs() < 1e-6);
        assert!((d.dfc[3] as f64 - 1140.0 / 667.8).abs() < 1e-6);
    }
}
