//! `haulmon road`: the road response to a tire load. This release has the layered elastic method
//! (`models::layered`); the 3-D finite-element methods of the design are not built yet (docs/ROAD.md).

use std::fmt::Write as _;

use serde::Serialize;

use crate::config::Config;
use crate::models::layered::{Bottom, CircularLoad, Layer, LayeredSystem, Solver};
use crate::models::mbd::trucks::max_static_tire_load_n;

/// Limiting vertical strain of haul road categories (seed Table 2.1; the upper bound of each range).
pub fn lvs_microstrain(category: &str) -> Option<f64> {
    match category {
        "I" => Some(900.0),
        "II" => Some(1500.0),
        "III" => Some(2000.0),
        _ => None,
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct RoadOptions {
    pub section: String,
    /// Tire load, kN; if absent, `dfc` x the truck's maximum static tire load.
    pub load_kn: Option<f64>,
    pub dfc: f64,
    pub truck: String,
    pub inflation_kpa: f64,
    /// Centre distance of a second tire (a dual set), m; none for a single tire.
    pub dual_spacing_m: Option<f64>,
    pub category: String,
    pub rigid_bottom: bool,
}

#[derive(Debug, Clone, Serialize)]
pub struct LayerReport {
    pub layer: String,
    pub top_m: f64,
    /// Vertical strain just below the layer top under the load centre, microstrain, compression positive.
    pub top_vertical_strain_microstrain: f64,
    /// Vertical deflection at the layer top, mm.
    pub top_deflection_mm: f64,
    /// Largest von Mises stress and major principal (most compressive, positive) stress along the load
    /// axis within the layer, kPa.
    pub max_von_mises_kpa: f64,
    pub max_compressive_principal_kpa: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct RoadReport {
    pub options: RoadOptions,
    pub method: &'static str,
    pub tire_load_kn: f64,
    pub contact_radius_m: f64,
    pub surface_deflection_mm: f64,
    pub layers: Vec<LayerReport>,
    /// Subgrade-top vertical strain over the category's limiting vertical strain (seed Table 2.1).
    pub lvs_microstrain: f64,
    pub strain_ratio: f64,
}

/// The layered elastic system of a road section (its layers' moduli, Poisson ratios and thicknesses).
pub fn layered_system(
    section: &crate::models::mbd::trucks::RoadSection,
    bottom: Bottom,
) -> LayeredSystem {
    let layers = section
        .layers
        .iter()
        .map(|l| Layer {
            e_mpa: l.e_mpa,
            poisson: l.poisson,
            thickness_m: l.thickness_m,
        })
        .collect();
    LayeredSystem { layers, bottom }
}

pub fn analyse(config: &Config, o: &RoadOptions) -> Result<RoadReport, String> {
    let section = config
        .road_sections
        .get(&o.section)
        .ok_or_else(|| format!("unknown road section `{}`", o.section))?;
    let lvs = lvs_microstrain(&o.category)
        .ok_or_else(|| format!("road category `{}` is not I, II or III", o.category))?;
    let load_kn = match o.load_kn {
        Some(f) => f,
        None => {
            let t = config
                .truck_models
                .get(&o.truck)
                .ok_or_else(|| format!("unknown truck model `{}`", o.truck))?;
            o.dfc * max_static_tire_load_n(t) / 1000.0
        }
    };
    if !(load_kn > 0.0 && o.inflation_kpa > 0.0) {
        return Err("the tire load and inflation pressure must be positive".into());
    }
    // Contact patch: a circle carrying the load at the inflation pressure.
    let radius = (load_kn / (std::f64::consts::PI * o.inflation_kpa)).sqrt();
    let system = layered_system(
        section,
        if o.rigid_bottom {
            Bottom::Rigid
        } else {
            Bottom::HalfSpace
        },
    );
    let spacing = o.dual_spacing_m.unwrap_or(0.0);
    let solver = Solver::new(system, radius, spacing + 1.0, 1e-3)?;
    let mut loads = vec![CircularLoad {
        x_m: 0.0,
        y_m: 0.0,
        pressure_kpa: o.inflation_kpa,
        radius_m: radius,
    }];
    if let Some(s) = o.dual_spacing_m {
        loads.push(CircularLoad { x_m: s, ..loads[0] });
    }
    // Under a dual set the governing point may be under a tire or between them: take the worse of both.
    let xs: Vec<f64> = if o.dual_spacing_m.is_some() {
        vec![0.0, spacing / 2.0]
    } else {
        vec![0.0]
    };
    let mut reports = Vec::new();
    let mut top = 0.0;
    for l in section.layers.iter() {
        let z_top = top + 1e-3;
        let strain = xs
            .iter()
            .map(|&x| -solver.response(&loads, x, 0.0, z_top).ezz)
            .fold(f64::MIN, f64::max);
        let defl = xs
            .iter()
            .map(|&x| solver.response(&loads, x, 0.0, top).w_m)
            .fold(f64::MIN, f64::max);
        let (mut vm, mut p1) = (0.0f64, 0.0f64);
        for i in 0..=8 {
            let z = z_top + (l.thickness_m - 2e-3) * i as f64 / 8.0;
            for &x in &xs {
                let r = solver.response(&loads, x, 0.0, z);
                vm = vm.max(r.von_mises_kpa());
                p1 = p1.max(-r.principal_kpa()[2]);
            }
        }
        reports.push(LayerReport {
            layer: l.name.clone(),
            top_m: top,
            top_vertical_strain_microstrain: strain * 1e6,
            top_deflection_mm: defl * 1000.0,
            max_von_mises_kpa: vm,
            max_compressive_principal_kpa: p1,
        });
        top += l.thickness_m;
    }
    let subgrade = reports
        .last()
        .map_or(0.0, |r| r.top_vertical_strain_microstrain);
    Ok(RoadReport {
        options: o.clone(),
        method: "layered",
        tire_load_kn: load_kn,
        contact_radius_m: radius,
        surface_deflection_mm: reports[0].top_deflection_mm,
        layers: reports,
        lvs_microstrain: lvs,
        strain_ratio: subgrade / lvs,
    })
}

impl RoadReport {
    pub fn human(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "layered elastic, section `{}`: tire load {:.1} kN at {:.0} kPa (contact radius {:.3} m){}",
            self.options.section,
            self.tire_load_kn,
            self.options.inflation_kpa,
            self.contact_radius_m,
            self.options.dual_spacing_m.map_or(String::new(), |d| format!(", dual set {d} m apart"))
        );
        let _ = writeln!(
            s,
            "\n{:<16} {:>7} {:>16} {:>14} {:>14} {:>16}",
            "layer", "top m", "top strain µε", "deflection mm", "max Mises kPa", "max compr. kPa"
        );
        for l in &self.layers {
            let _ = writeln!(
                s,
                "{:<16} {:>7.2} {:>16.0} {:>14.2} {:>14.0} {:>16.0}",
                l.layer,
                l.top_m,
                l.top_vertical_strain_microstrain,
                l.top_deflection_mm,
                l.max_von_mises_kpa,
                l.max_compressive_principal_kpa
            );
        }
        let _ = writeln!(
            s,
            "\nsubgrade-top strain / limiting vertical strain (category {}, {:.0} µε): {:.2}{}",
            self.options.category,
            self.lvs_microstrain,
            self.strain_ratio,
            if self.strain_ratio > 1.0 {
                "  -> EXCEEDS the limit"
            } else {
                ""
            }
        );
        s
    }
}
