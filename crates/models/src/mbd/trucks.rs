//! Truck models built with the assembler, and the simulation driver.
//!
//! - `half`: the seed's 18-DOF half truck on a four-layer road (eqs 3.14–3.38): body, chassis bounce and
//!   pitch, one front and two rear (outer, inner) wheel stations, each on its own column of four road
//!   units (wearing course, base, subbase, subgrade).
//! - `dual`: the dual-tire interaction variant (eqs 3.46–3.58) in linear form: both rear tires on one
//!   shared road column, the outer tire seeing α and the inner β of its displacement.
//! - `full`: body bounce on a chassis with bounce, pitch and roll, four struts, single front tires and
//!   dual rear sets on the left and right tracks, payload centre-of-gravity offsets; rigid road.
//! - `single-tire` (seed 4.3): the most loaded tire follows the road, F = m (g + z̈); a baseline.
//!
//! Road units (`road_units`): the seed gives layer properties (Tables 5.4–5.6) but no rule for the unit
//! masses and stiffnesses. We take the column of soil under the tire contact patch (area A = static tire
//! load / inflation pressure, a square of side B) spreading at 2:1 (side B + z at depth z, the usual
//! geotechnical load-spread rule). A frustum layer from depth z1 to z2 with modulus E then has the 1-D
//! stiffness k = E (B + z1)(B + z2) / (z2 − z1) (exact for ∫ dz / A(z)) and mass ρ ∫ (B + z)² dz; the
//! damping of every layer is the seed's road damping (Table 4.7).

use serde::{Deserialize, Serialize};

use super::newmark::{Integrator, NewmarkParams};
use super::{Dof, Element, InputChannel, Model, Role, G};
use crate::pavement::RoadSection;
use crate::road_profile::TwoTracks;
use crate::truck::TruckModel;

/// Mass, geometry and suspension data of one truck model (seed Tables 4.3–4.5, 4.7 for the 797F).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TruckDynamics {
    pub body_kg: f64,
    pub chassis_kg: f64,
    pub front_axle_kg: f64,
    pub rear_axle_kg: f64,
    pub tire_kg: f64,
    pub wheelbase_m: f64,
    /// Centre-line distance between the front tires, m.
    pub front_track_m: f64,
    /// Centre-line distance between the rear dual sets, m.
    pub rear_track_m: f64,
    pub chassis_pitch_inertia_kgm2: f64,
    pub chassis_roll_inertia_kgm2: f64,
    pub body_mount_k_n_per_m: f64,
    pub body_mount_c_ns_per_m: f64,
    pub front_strut_k_n_per_m: f64,
    pub front_strut_c_ns_per_m: f64,
    /// Per rear suspension element; `rear_elements_per_side` act in parallel at each rear corner.
    pub rear_strut_k_n_per_m: f64,
    pub rear_strut_c_ns_per_m: f64,
    pub rear_elements_per_side: u32,
    pub tire_k_n_per_m: f64,
    pub tire_c_ns_per_m: f64,
    /// Tire width, m (footprint length = contact area / width).
    pub tire_width_m: f64,
    /// Sets the contact patch that loads the road units (area = static tire load / pressure).
    pub tire_inflation_kpa: f64,
    /// Strut force per unit of suspension force at the wheel (linkage geometry; 1 = the seed's assumption
    /// that strut force equals the wheel's suspension force). Strut pressure = ratio x force / area.
    #[serde(default = "one")]
    pub front_strut_load_ratio: f64,
    #[serde(default = "one")]
    pub rear_strut_load_ratio: f64,
    /// Front share of the static tire loads when empty; absent: as loaded (payload over the chassis CG).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub empty_front_share: Option<f64>,
}

fn one() -> f64 {
    1.0
}

/// One road unit of the multibody model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoadUnit {
    pub mass_kg: f64,
    pub k_n_per_m: f64,
    pub c_ns_per_m: f64,
}

/// Road units under a contact patch of `area_m2` (see the module notes for the derivation).
pub fn road_units(section: &RoadSection, area_m2: f64) -> Vec<RoadUnit> {
    let b = area_m2.sqrt();
    let mut z = 0.0;
    section
        .layers
        .iter()
        .map(|l| {
            let (z1, z2) = (z, z + l.thickness_m);
            z = z2;
            RoadUnit {
                mass_kg: l.density_kg_m3 * ((b + z2).powi(3) - (b + z1).powi(3)) / 3.0,
                k_n_per_m: l.e_mpa * 1e6 * (b + z1) * (b + z2) / (z2 - z1),
                c_ns_per_m: section.layer_damping_ns_per_m,
            }
        })
        .collect()
}

/// Which model to build.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TruckKind {
    Half,
    Dual { alpha: f64, beta: f64 },
    Full,
}

/// Loading of the truck for one run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Loading {
    /// Payload as a share of rated (1.0 = 100 %).
    pub payload_fraction: f64,
    /// Payload centre of gravity ahead of the chassis centre of gravity, m.
    pub cg_forward_m: f64,
    /// Payload centre of gravity left of the centre line, m (full truck only).
    pub cg_left_m: f64,
}

struct Masses {
    body: f64,
    chassis: f64,
    front_corner: f64,
    rear_corner_per_tire: f64,
}

fn masses(truck: &TruckModel, d: &TruckDynamics, load: &Loading) -> Masses {
    let (front_corner, rear_corner_per_tire) = d.unsprung_kg_per_tire();
    Masses {
        body: d.body_kg + load.payload_fraction * truck.rated_payload_t * 1000.0,
        chassis: d.chassis_kg,
        front_corner,
        rear_corner_per_tire,
    }
}

impl TruckDynamics {
    /// Mass below the struts per tire, kg: (front, rear) = a tire and its share of the axle (the front
    /// axle shared by two tires, the rear axle and final drives by four).
    pub fn unsprung_kg_per_tire(&self) -> (f64, f64) {
        (
            self.tire_kg + self.front_axle_kg / 2.0,
            self.tire_kg + self.rear_axle_kg / 4.0,
        )
    }
}

/// The tire load under each strut from the strut force a truck measures (pressure x bearing area): the
/// strut force over the strut load ratio is the suspension force at the wheel, shared by the tires under
/// that strut (one at the front, the dual set of two at the rear), plus the weight of the unsprung mass
/// per tire, which rests on the tires but not on the struts. The unsprung mass's own inertia (m z̈ of the
/// axle) is left out: no sensor on the truck measures the axle's acceleration. At rest it is exact, the
/// multibody model's static tire loads (the test below); in motion it misses the axle's inertial force.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TireLoadEstimate {
    pub front_strut_load_ratio: f64,
    pub rear_strut_load_ratio: f64,
    /// Weight of the unsprung mass per front tire and per rear tire, kN.
    pub front_unsprung_kn: f64,
    pub rear_unsprung_kn: f64,
}

impl TireLoadEstimate {
    pub fn of(d: &TruckDynamics) -> TireLoadEstimate {
        let (front, rear) = d.unsprung_kg_per_tire();
        TireLoadEstimate {
            front_strut_load_ratio: d.front_strut_load_ratio,
            rear_strut_load_ratio: d.rear_strut_load_ratio,
            front_unsprung_kn: front * G / 1000.0,
            rear_unsprung_kn: rear * G / 1000.0,
        }
    }

    /// Tire load of the front tire under a front strut of force `strut_kn`, kN.
    pub fn front_tire_kn(&self, strut_kn: f64) -> f64 {
        strut_kn / self.front_strut_load_ratio + self.front_unsprung_kn
    }

    /// Load of each tire of the dual set under a rear strut of force `strut_kn`, kN.
    pub fn rear_tire_kn(&self, strut_kn: f64) -> f64 {
        strut_kn / self.rear_strut_load_ratio / 2.0 + self.rear_unsprung_kn
    }

    /// Per strut in LF, RF, LR, RR order: the load of a tire under it, kN.
    pub fn tire_kn(&self, strut_kn: [f64; 4]) -> [f64; 4] {
        [
            self.front_tire_kn(strut_kn[0]),
            self.front_tire_kn(strut_kn[1]),
            self.rear_tire_kn(strut_kn[2]),
            self.rear_tire_kn(strut_kn[3]),
        ]
    }
}

/// Geometry along the truck: the front axle `e` ahead of and the rear axle `d` behind the chassis centre of
/// gravity, and the body mount (the body and payload centre of gravity) `mount` ahead of it.
///
/// Placed so that the static tire loads split `front_share` / (1 − front_share) at rated payload (seed:
/// 33/67) and, when `empty_front_share` is given, that share when empty. With x measured forward from the
/// rear axle (X_c chassis CG, X_p body + payload CG, wheelbase L, masses m), the front tires carry
/// (m_c X_c + m_b X_p) / L plus the front unsprung mass; the two load cases give two linear equations in
/// X_c and X_p. Without an empty share the payload sits over the chassis CG.
struct Geometry {
    e: f64,
    d: f64,
    mount: f64,
}

fn geometry(truck: &TruckModel, d: &TruckDynamics) -> Geometry {
    let rated = masses(
        truck,
        d,
        &Loading {
            payload_fraction: 1.0,
            cg_forward_m: 0.0,
            cg_left_m: 0.0,
        },
    );
    let payload = truck.rated_payload_t * 1000.0;
    let unsprung = 2.0 * rated.front_corner + 4.0 * rated.rear_corner_per_tire;
    let l = d.wheelbase_m;
    let total_loaded = rated.body + rated.chassis + unsprung;
    let (x_c, x_p) = match d.empty_front_share {
        Some(share_e) => {
            let total_empty = total_loaded - payload;
            let x_p = l * (truck.front_share * total_loaded - share_e * total_empty) / payload;
            let x_c = (l * (share_e * total_empty - 2.0 * rated.front_corner) - d.body_kg * x_p)
                / rated.chassis;
            (x_c, x_p)
        }
        None => {
            let sprung = rated.body + rated.chassis;
            let x = l * (truck.front_share * total_loaded - 2.0 * rated.front_corner) / sprung;
            (x, x)
        }
    };
    Geometry {
        e: l - x_c,
        d: x_c,
        mount: x_p - x_c,
    }
}

fn el(
    name: &str,
    k: f64,
    c: f64,
    terms: Vec<(usize, f64)>,
    input: Option<(usize, f64)>,
    role: Role,
) -> Element {
    Element {
        name: name.to_string(),
        k_n_per_m: k,
        c_ns_per_m: c,
        terms,
        input,
        role,
    }
}

fn dof(name: &str, inertia: f64, weighted: bool) -> Dof {
    Dof {
        name: name.to_string(),
        inertia,
        weighted,
    }
}

/// A quarter car: a sprung mass on a suspension spring-damper over an unsprung mass on a tire spring-damper
/// (one-sided) that follows the left track. The classic check of a vehicle model against the frequency
/// domain; `haulmon simulate --model quarter-car` runs it with its parameters on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct QuarterCar {
    pub sprung_kg: f64,
    pub unsprung_kg: f64,
    pub suspension_k_n_per_m: f64,
    pub suspension_c_ns_per_m: f64,
    pub tire_k_n_per_m: f64,
    pub tire_c_ns_per_m: f64,
    /// Strut bearing area (strut pressure = suspension force / area), m^2.
    pub strut_area_m2: f64,
}

impl QuarterCar {
    /// One front corner of the truck at a payload: the front tire's share of the machine's mass above the
    /// strut (its static load / g less the unsprung mass), the unsprung mass of half the front axle and a
    /// tire, the front strut and the tire spring-dampers.
    pub fn front_corner(
        truck: &TruckModel,
        d: &TruckDynamics,
        payload_fraction: f64,
    ) -> QuarterCar {
        let machine_kg = (truck.gmw_t - truck.rated_payload_t * (1.0 - payload_fraction)) * 1000.0;
        let unsprung_kg = d.front_axle_kg / 2.0 + d.tire_kg;
        QuarterCar {
            sprung_kg: (truck.front_share / 2.0 * machine_kg - unsprung_kg).max(1.0),
            unsprung_kg,
            suspension_k_n_per_m: d.front_strut_k_n_per_m,
            suspension_c_ns_per_m: d.front_strut_c_ns_per_m,
            tire_k_n_per_m: d.tire_k_n_per_m,
            tire_c_ns_per_m: d.tire_c_ns_per_m,
            strut_area_m2: truck.front_strut_area_m2 / d.front_strut_load_ratio,
        }
    }

    /// The two-DOF model (DOF 0 sprung, 1 unsprung; z down as in every model here).
    pub fn model(&self) -> Model {
        Model {
            name: "quarter-car".into(),
            dofs: vec![
                dof("sprung", self.sprung_kg, true),
                dof("unsprung", self.unsprung_kg, true),
            ],
            elements: vec![
                el(
                    "suspension",
                    self.suspension_k_n_per_m,
                    self.suspension_c_ns_per_m,
                    vec![(0, 1.0), (1, -1.0)],
                    None,
                    Role::Strut(0),
                ),
                el(
                    "tire",
                    self.tire_k_n_per_m,
                    self.tire_c_ns_per_m,
                    vec![(1, 1.0)],
                    Some((0, -1.0)),
                    Role::Tire(0),
                ),
            ],
            inputs: vec![InputChannel {
                track: 0,
                offset_m: 0.0,
            }],
            strut_names: vec!["suspension".into()],
            tire_names: vec!["tire".into()],
            strut_areas_m2: vec![self.strut_area_m2],
            extra_loads: vec![],
        }
    }
}

/// Static load of the most loaded tire at rated payload, N (seed eq 5.20).
pub fn max_static_tire_load_n(truck: &TruckModel) -> f64 {
    let gmw = truck.gmw_t * 1000.0 * G;
    (truck.front_share * gmw / 2.0).max((1.0 - truck.front_share) * gmw / 4.0)
}

pub fn build(
    kind: TruckKind,
    truck: &TruckModel,
    d: &TruckDynamics,
    road: &RoadSection,
    load: &Loading,
) -> Model {
    match kind {
        TruckKind::Half => half_truck(truck, d, road, load, None),
        TruckKind::Dual { alpha, beta } => half_truck(truck, d, road, load, Some((alpha, beta))),
        TruckKind::Full => full_truck(truck, d, load),
    }
}

/// The seed's half truck: half of every mass and inertia, one front and two rear stations.
fn half_truck(
    truck: &TruckModel,
    d: &TruckDynamics,
    road: &RoadSection,
    load: &Loading,
    dual: Option<(f64, f64)>,
) -> Model {
    let m = masses(truck, d, load);
    let geo = geometry(truck, d);
    let (e, behind) = (geo.e, geo.d);
    let units = road_units(
        road,
        max_static_tire_load_n(truck) / (d.tire_inflation_kpa * 1000.0),
    );
    let mut dofs = vec![
        dof("z1_body", m.body / 2.0, true),
        dof("z2_chassis", m.chassis / 2.0, true),
        dof("theta_chassis", d.chassis_pitch_inertia_kgm2 / 2.0, false),
    ];
    let a = geo.mount + load.cg_forward_m;
    let mut elements = vec![el(
        "body_mount",
        d.body_mount_k_n_per_m / 2.0,
        d.body_mount_c_ns_per_m / 2.0,
        vec![(0, 1.0), (1, -1.0), (2, -a)],
        None,
        Role::Other,
    )];
    let stations = [
        (
            "f",
            e,
            m.front_corner,
            d.front_strut_k_n_per_m,
            d.front_strut_c_ns_per_m,
            0usize,
            0.0,
        ),
        (
            "ro",
            -behind,
            m.rear_corner_per_tire,
            d.rear_strut_k_n_per_m,
            d.rear_strut_c_ns_per_m,
            0,
            d.wheelbase_m,
        ),
        (
            "ri",
            -behind,
            m.rear_corner_per_tire,
            d.rear_strut_k_n_per_m,
            d.rear_strut_c_ns_per_m,
            1,
            d.wheelbase_m,
        ),
    ];
    let layer_names = ["z4_wearing", "z5_base", "z6_subbase", "z7_subgrade"];
    let mut inputs = Vec::new();
    let mut columns: Vec<Vec<usize>> = Vec::new();
    for (si, (name, x, mass, k, c, track, offset)) in stations.iter().enumerate() {
        let tire = dofs.len();
        dofs.push(dof(&format!("z3{name}_tire"), *mass, true));
        elements.push(el(
            &format!("strut_{name}"),
            *k,
            *c,
            // Extension = chassis point − axle, so a positive force is compression.
            vec![(1, 1.0), (2, *x), (tire, -1.0)],
            None,
            Role::Strut(si),
        ));
        inputs.push(InputChannel {
            track: *track,
            offset_m: *offset,
        });
        // Road column: own for the front and, without dual interaction, for each rear tire.
        let shared = dual.is_some() && si == 2;
        let column = if shared {
            columns[1].clone()
        } else {
            let col: Vec<usize> = (0..units.len())
                .map(|j| {
                    let id = dofs.len();
                    let label = if dual.is_some() && si == 1 {
                        "r".to_string()
                    } else {
                        name.to_string()
                    };
                    dofs.push(dof(
                        &format!("{}{label}", layer_names.get(j).unwrap_or(&"z_layer")),
                        units[j].mass_kg,
                        true,
                    ));
                    id
                })
                .collect();
            for j in 0..col.len() {
                let terms = if j + 1 < col.len() {
                    vec![(col[j], 1.0), (col[j + 1], -1.0)]
                } else {
                    vec![(col[j], 1.0)]
                };
                elements.push(el(
                    &format!("layer{}_{name}", j + 4),
                    units[j].k_n_per_m,
                    units[j].c_ns_per_m,
                    terms,
                    None,
                    Role::Other,
                ));
            }
            col
        };
        columns.push(column.clone());
        // Tire: extension = z_tire − (w z_surface + road), w = α or β under the dual set, else 1.
        let w = match (dual, si) {
            (Some((alpha, _)), 1) => alpha,
            (Some((_, beta)), 2) => beta,
            _ => 1.0,
        };
        elements.push(el(
            &format!("tire_{name}"),
            d.tire_k_n_per_m,
            d.tire_c_ns_per_m,
            vec![(tire, 1.0), (column[0], -w)],
            Some((si, -1.0)),
            Role::Tire(si),
        ));
    }
    Model {
        name: if dual.is_some() {
            "dual".into()
        } else {
            "half".into()
        },
        dofs,
        elements,
        inputs,
        strut_names: vec!["front".into(), "rear_outer".into(), "rear_inner".into()],
        tire_names: vec!["front".into(), "rear_outer".into(), "rear_inner".into()],
        strut_areas_m2: vec![
            truck.front_strut_area_m2 / d.front_strut_load_ratio,
            truck.rear_strut_area_m2 / d.rear_strut_load_ratio,
            truck.rear_strut_area_m2 / d.rear_strut_load_ratio,
        ],
        extra_loads: vec![],
    }
}

/// Full truck: body bounce on the chassis (bounce, pitch, roll), four corners, six tires, rigid road.
fn full_truck(truck: &TruckModel, d: &TruckDynamics, load: &Loading) -> Model {
    let m = masses(truck, d, load);
    let geo = geometry(truck, d);
    let (e, behind) = (geo.e, geo.d);
    let mut dofs = vec![
        dof("z_body", m.body, true),
        dof("z_chassis", m.chassis, true),
        dof("pitch_chassis", d.chassis_pitch_inertia_kgm2, false),
        dof("roll_chassis", d.chassis_roll_inertia_kgm2, false),
    ];
    // The body mount sits under the payload's centre of gravity, so an offset load moves it there.
    let mut elements = vec![el(
        "body_mount",
        d.body_mount_k_n_per_m,
        d.body_mount_c_ns_per_m,
        vec![
            (0, 1.0),
            (1, -1.0),
            (2, -(geo.mount + load.cg_forward_m)),
            (3, -load.cg_left_m),
        ],
        None,
        Role::Other,
    )];
    let rear_k = d.rear_strut_k_n_per_m * d.rear_elements_per_side as f64;
    let rear_c = d.rear_strut_c_ns_per_m * d.rear_elements_per_side as f64;
    // Corners in strut order LF, RF, LR, RR: (name, x ahead, y left, mass, k, c, tires (name, track)).
    let corners = [
        (
            "lf",
            e,
            d.front_track_m / 2.0,
            m.front_corner,
            d.front_strut_k_n_per_m,
            d.front_strut_c_ns_per_m,
            vec!["lf"],
            0usize,
            0.0,
        ),
        (
            "rf",
            e,
            -d.front_track_m / 2.0,
            m.front_corner,
            d.front_strut_k_n_per_m,
            d.front_strut_c_ns_per_m,
            vec!["rf"],
            1,
            0.0,
        ),
        (
            "lr",
            -behind,
            d.rear_track_m / 2.0,
            2.0 * m.rear_corner_per_tire,
            rear_k,
            rear_c,
            vec!["lr_outer", "lr_inner"],
            0,
            d.wheelbase_m,
        ),
        (
            "rr",
            -behind,
            -d.rear_track_m / 2.0,
            2.0 * m.rear_corner_per_tire,
            rear_k,
            rear_c,
            vec!["rr_outer", "rr_inner"],
            1,
            d.wheelbase_m,
        ),
    ];
    let mut inputs = Vec::new();
    let mut tire_names = Vec::new();
    for (si, (name, x, y, mass, k, c, tires, track, offset)) in corners.iter().enumerate() {
        let corner = dofs.len();
        dofs.push(dof(&format!("z_{name}"), *mass, true));
        elements.push(el(
            &format!("strut_{name}"),
            *k,
            *c,
            // Extension = chassis point − corner, so a positive force is compression.
            vec![(1, 1.0), (2, *x), (3, *y), (corner, -1.0)],
            None,
            Role::Strut(si),
        ));
        for t in tires {
            let ch = inputs.len();
            inputs.push(InputChannel {
                track: *track,
                offset_m: *offset,
            });
            let ti = tire_names.len();
            tire_names.push(t.to_string());
            elements.push(el(
                &format!("tire_{t}"),
                d.tire_k_n_per_m,
                d.tire_c_ns_per_m,
                vec![(corner, 1.0)],
                Some((ch, -1.0)),
                Role::Tire(ti),
            ));
        }
    }
    Model {
        name: "full".into(),
        dofs,
        elements,
        inputs,
        strut_names: vec!["lf".into(), "rf".into(), "lr".into(), "rr".into()],
        tire_names,
        strut_areas_m2: vec![
            truck.front_strut_area_m2 / d.front_strut_load_ratio,
            truck.front_strut_area_m2 / d.front_strut_load_ratio,
            truck.rear_strut_area_m2 / d.rear_strut_load_ratio,
            truck.rear_strut_area_m2 / d.rear_strut_load_ratio,
        ],
        extra_loads: vec![],
    }
}

/// Summary statistics of one output signal.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Stats {
    pub max: f64,
    pub min: f64,
    pub mean: f64,
    pub rms: f64,
    pub p95: f64,
}

impl Stats {
    pub fn of(v: &mut [f64]) -> Stats {
        if v.is_empty() {
            return Stats::default();
        }
        let n = v.len() as f64;
        let mean = v.iter().sum::<f64>() / n;
        let rms = (v.iter().map(|x| x * x).sum::<f64>() / n).sqrt();
        let (max, min) = v
            .iter()
            .fold((f64::MIN, f64::MAX), |(a, b), &x| (a.max(x), b.min(x)));
        let k = ((0.95 * n).ceil() as usize).clamp(1, v.len()) - 1;
        let p95 = *v.select_nth_unstable_by(k, |a, b| a.total_cmp(b)).1;
        Stats {
            max,
            min,
            mean,
            rms,
            p95,
        }
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct NamedStats {
    pub name: String,
    pub stats: Stats,
}

/// Recorded time series (every `every` steps).
#[derive(Debug, Clone, Default, Serialize)]
pub struct Series {
    pub time_s: Vec<f64>,
    pub tire_force_kn: Vec<Vec<f64>>,
    pub strut_force_kn: Vec<Vec<f64>>,
}

#[derive(Debug, Clone, Serialize)]
pub struct SimResult {
    pub model: String,
    pub dofs: usize,
    pub steps: u64,
    pub duration_s: f64,
    /// Static tire loads from the model's own equilibrium, kN (the DFC denominators).
    pub static_tire_load_kn: Vec<f64>,
    pub tire_force_kn: Vec<NamedStats>,
    /// DFC = tire force / its static load (seed eq 3.80).
    pub dfc: Vec<NamedStats>,
    pub strut_force_kn: Vec<NamedStats>,
    pub strut_pressure_kpa: Vec<NamedStats>,
    /// Rack, pitch and roll from the four strut pressures (full truck).
    pub torsion_kpa: Vec<NamedStats>,
    /// Share of steps each tire spent off the road.
    pub airborne_share: Vec<f64>,
    pub contact_changes: u64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub series: Option<Series>,
}

pub struct RunSpec {
    pub speed_mps: f64,
    pub dt_s: f64,
    /// Record a series every this many steps (0: none).
    pub record_every: usize,
    /// Keep every step's forces for the summary statistics (false: statistics are empty, memory flat —
    /// for callers that only want the series).
    pub stats: bool,
}

/// Drive the model over `tracks` at constant speed from static equilibrium until the front reaches the end.
pub fn run(model: &Model, tracks: &TwoTracks, spec: &RunSpec) -> SimResult {
    let mut integ = Integrator::new(model, NewmarkParams::average_acceleration(spec.dt_s));
    let n_in = model.inputs.len();
    let back = model.inputs.iter().map(|c| c.offset_m).fold(0.0, f64::max);
    let road = |t: f64, u: &mut [f64], ud: &mut [f64]| {
        for (k, ch) in model.inputs.iter().enumerate() {
            let (h, slope) = tracks.sample(ch.track, back + spec.speed_mps * t - ch.offset_m);
            u[k] = h;
            ud[k] = slope * spec.speed_mps;
        }
    };
    let (mut u, mut ud) = (vec![0.0; n_in], vec![0.0; n_in]);
    // DFC denominators: static loads on a flat road.
    let flat = integ.static_state(&vec![0.0; n_in]);
    let tire_elems: Vec<usize> = model
        .elements
        .iter()
        .enumerate()
        .filter(|(_, e)| matches!(e.role, Role::Tire(_)))
        .map(|(i, _)| i)
        .collect();
    let strut_elems: Vec<usize> = model
        .elements
        .iter()
        .enumerate()
        .filter(|(_, e)| matches!(e.role, Role::Strut(_)))
        .map(|(i, _)| i)
        .collect();
    let zeros = vec![0.0; n_in];
    let static_tire: Vec<f64> = tire_elems
        .iter()
        .map(|&i| model.element_force(&model.elements[i], &flat.z, &flat.v, &zeros, &zeros))
        .collect();
    road(0.0, &mut u, &mut ud);
    let mut s = integ.static_state(&u);
    let mut next = s.clone();
    let distance = (tracks.length_m() - back).max(0.0);
    let steps = (distance / spec.speed_mps / spec.dt_s).floor() as u64;
    let keep = if spec.stats { steps as usize } else { 0 };
    let mut tire_f: Vec<Vec<f64>> = vec![Vec::with_capacity(keep); tire_elems.len()];
    let mut strut_f: Vec<Vec<f64>> = vec![Vec::with_capacity(keep); strut_elems.len()];
    let mut last_tire = vec![0.0; tire_elems.len()];
    let mut last_strut = vec![0.0; strut_elems.len()];
    let mut airborne = vec![0u64; tire_elems.len()];
    let mut series = (spec.record_every > 0).then(Series::default);
    if let Some(se) = &mut series {
        se.tire_force_kn = vec![Vec::new(); tire_elems.len()];
        se.strut_force_kn = vec![Vec::new(); strut_elems.len()];
    }
    for step in 1..=steps {
        let t = step as f64 * spec.dt_s;
        road(t, &mut u, &mut ud);
        integ.step(&s, &u, &ud, &mut next);
        std::mem::swap(&mut s, &mut next);
        for (k, &ei) in tire_elems.iter().enumerate() {
            let f = if s.contact & (1 << k) != 0 {
                model.element_force(&model.elements[ei], &s.z, &s.v, &u, &ud)
            } else {
                airborne[k] += 1;
                0.0
            };
            last_tire[k] = f / 1000.0;
        }
        for (k, &ei) in strut_elems.iter().enumerate() {
            last_strut[k] = model.element_force(&model.elements[ei], &s.z, &s.v, &u, &ud) / 1000.0;
        }
        if spec.stats {
            for (k, f) in last_tire.iter().enumerate() {
                tire_f[k].push(*f);
            }
            for (k, f) in last_strut.iter().enumerate() {
                strut_f[k].push(*f);
            }
        }
        if let Some(se) = &mut series {
            if (step as usize).is_multiple_of(spec.record_every) {
                se.time_s.push(t);
                for (k, f) in last_tire.iter().enumerate() {
                    se.tire_force_kn[k].push(*f);
                }
                for (k, f) in last_strut.iter().enumerate() {
                    se.strut_force_kn[k].push(*f);
                }
            }
        }
    }
    finish(
        model,
        steps,
        spec,
        static_tire,
        tire_f,
        strut_f,
        airborne,
        integ.contact_changes,
        series,
    )
}

#[allow(clippy::too_many_arguments)]
fn finish(
    model: &Model,
    steps: u64,
    spec: &RunSpec,
    static_tire_n: Vec<f64>,
    mut tire_f: Vec<Vec<f64>>,
    mut strut_f: Vec<Vec<f64>>,
    airborne: Vec<u64>,
    contact_changes: u64,
    series: Option<Series>,
) -> SimResult {
    let named = |names: &[String], i: usize, stats: Stats| NamedStats {
        name: names[i].clone(),
        stats,
    };
    let mut dfc: Vec<NamedStats> = Vec::new();
    for (i, f) in tire_f.iter().enumerate() {
        let mut d: Vec<f64> = f.iter().map(|x| x * 1000.0 / static_tire_n[i]).collect();
        dfc.push(named(&model.tire_names, i, Stats::of(&mut d)));
    }
    let mut pressures: Vec<Vec<f64>> = strut_f
        .iter()
        .enumerate()
        .map(|(i, f)| f.iter().map(|x| x / model.strut_areas_m2[i]).collect())
        .collect();
    let mut torsion = Vec::new();
    if pressures.len() == 4 {
        let n = pressures[0].len();
        let (mut rack, mut pitch, mut roll) = (
            Vec::with_capacity(n),
            Vec::with_capacity(n),
            Vec::with_capacity(n),
        );
        for k in 0..n {
            let (lf, rf, lr, rr) = (
                pressures[0][k],
                pressures[1][k],
                pressures[2][k],
                pressures[3][k],
            );
            rack.push((lf + rr) - (rf + lr));
            pitch.push((lf + rf) - (lr + rr));
            roll.push((lf + lr) - (rf + rr));
        }
        for (name, mut v) in [("rack", rack), ("pitch", pitch), ("roll", roll)] {
            torsion.push(NamedStats {
                name: name.into(),
                stats: Stats::of(&mut v),
            });
        }
    }
    SimResult {
        model: model.name.clone(),
        dofs: model.n(),
        steps,
        duration_s: steps as f64 * spec.dt_s,
        static_tire_load_kn: static_tire_n.iter().map(|f| f / 1000.0).collect(),
        tire_force_kn: tire_f
            .iter_mut()
            .enumerate()
            .map(|(i, f)| named(&model.tire_names, i, Stats::of(f)))
            .collect(),
        dfc,
        strut_force_kn: strut_f
            .iter_mut()
            .enumerate()
            .map(|(i, f)| named(&model.strut_names, i, Stats::of(f)))
            .collect(),
        strut_pressure_kpa: pressures
            .iter_mut()
            .enumerate()
            .map(|(i, p)| named(&model.strut_names, i, Stats::of(p)))
            .collect(),
        torsion_kpa: torsion,
        airborne_share: airborne
            .iter()
            .map(|&a| {
                if steps == 0 {
                    0.0
                } else {
                    a as f64 / steps as f64
                }
            })
            .collect(),
        contact_changes,
        series,
    }
}

/// The seed's simplified model (section 4.3): the most loaded tire's share of the truck follows the road,
/// F = m (g + z̈), no suspension, no tire spring. A rigid tire cannot follow texture shorter than its
/// footprint, and a point following the full ISO band would see unbounded accelerations (the seed's own
/// tire accelerations stay within ±6 m/s², Fig. 6.3). The road under the tire is therefore the profile
/// averaged over the footprint length twice (a triangular kernel of base 2 L, the simplest envelope whose
/// response falls as 1/n², which keeps the acceleration variance finite); L = contact area / tire width,
/// contact area = static load / inflation pressure. Only points where both averages have their whole
/// window are used: shortened windows at the road's ends had made the maximum an end artefact (3.05 /
/// 6.33 / 4.79 / 3.15 / 3.05 on 0.3 / 0.5 / 1 / 1.5 / 2 km of one road at 57 km/h).
/// Returns the static load (kN) and the DFC statistics (force / static load at this payload).
pub fn single_tire(
    truck: &TruckModel,
    d: &TruckDynamics,
    tracks: &TwoTracks,
    payload_fraction: f64,
    speed_mps: f64,
) -> (f64, Stats) {
    let empty_t = truck.gmw_t - truck.rated_payload_t;
    let gmw_now = (empty_t + payload_fraction * truck.rated_payload_t) * 1000.0;
    // The most loaded tire's share of the machine (seed eq 5.20 form).
    let mass = (truck.front_share / 2.0).max((1.0 - truck.front_share) / 4.0) * gmw_now;
    let static_n = mass * G;
    let footprint_m = static_n / (d.tire_inflation_kpa * 1000.0) / d.tire_width_m;
    let w = ((footprint_m / tracks.dx_m).round() as usize).max(1);
    let q = moving_average(&moving_average(&tracks.left_m, w), w);
    // q[j] is centred on the road's sample j + w - 1.
    // z̈ = v² q''(x), central differences on the road grid (one sample per grid point, Δt = Δx / v);
    // differencing the interpolated profile at a finer time step would only see its kinks.
    let scale = speed_mps * speed_mps / (tracks.dx_m * tracks.dx_m);
    let mut dfc: Vec<f64> = (1..q.len().saturating_sub(1))
        .map(|i| (G + scale * (q[i + 1] - 2.0 * q[i] + q[i - 1])).max(0.0) / G)
        .collect();
    (static_n / 1000.0, Stats::of(&mut dfc))
}

/// Moving average over whole windows of `w` samples: element j is the mean of x[j..j + w], so the result
/// is w − 1 shorter than `x` (empty when `x` is shorter than the window).
fn moving_average(x: &[f64], w: usize) -> Vec<f64> {
    let mut prefix = vec![0.0; x.len() + 1];
    for (i, v) in x.iter().enumerate() {
        prefix[i + 1] = prefix[i] + v;
    }
    (0..(x.len() + 1).saturating_sub(w))
        .map(|j| (prefix[j + w] - prefix[j]) / w as f64)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mbd::newmark::State;
    use crate::road_profile::{generate, ProfileSpec, RoadClass};
    use crate::testdata;
    use nalgebra::{DMatrix, DVector};

    fn setup() -> (TruckModel, TruckDynamics, RoadSection) {
        (
            testdata::truck_model("797F"),
            testdata::dynamics("797F"),
            testdata::road_section("seed"),
        )
    }

    const RATED: Loading = Loading {
        payload_fraction: 1.0,
        cg_forward_m: 0.0,
        cg_left_m: 0.0,
    };

    #[test]
    fn matrices_are_symmetric_and_k_positive_definite_for_every_model() {
        let (t, d, r) = setup();
        for kind in [
            TruckKind::Half,
            TruckKind::Dual {
                alpha: 0.8,
                beta: 0.6,
            },
            TruckKind::Full,
        ] {
            let m = build(kind, &t, &d, &r, &RATED);
            let s = m.assemble(m.all_tires());
            assert_eq!(s.m, s.m.transpose());
            assert!((&s.k - s.k.transpose()).abs().max() == 0.0, "{kind:?} K");
            assert!((&s.c - s.c.transpose()).abs().max() == 0.0, "{kind:?} C");
            assert!(
                s.k.clone().cholesky().is_some(),
                "{kind:?}: K not positive definite"
            );
        }
        assert_eq!(build(TruckKind::Half, &t, &d, &r, &RATED).n(), 18);
        assert_eq!(
            build(
                TruckKind::Dual {
                    alpha: 1.0,
                    beta: 1.0
                },
                &t,
                &d,
                &r,
                &RATED
            )
            .n(),
            14
        );
    }

    /// The static state from the Cholesky solve equals K^-1 F by an independent LU inverse, and the
    /// 797F defaults carry 33 % of the weight on the front tires and 67 % on the rear (seed eqs 3.74–3.75).
    #[test]
    fn static_equilibrium_and_33_67_split() {
        let (t, d, r) = setup();
        for kind in [TruckKind::Half, TruckKind::Full] {
            let m = build(kind, &t, &d, &r, &RATED);
            let z = m.static_state(&vec![0.0; m.inputs.len()]).unwrap();
            let s = m.assemble(m.all_tires());
            let kinv = s.k.clone().lu().try_inverse().unwrap();
            let z_lu = &kinv * &s.f_const;
            assert!((&z - &z_lu).abs().max() < 1e-9 * z.abs().max(), "{kind:?}");
            let zs: Vec<f64> = z.iter().copied().collect();
            let zero = vec![0.0; m.inputs.len()];
            let forces: Vec<f64> = m
                .elements
                .iter()
                .filter(|e| matches!(e.role, Role::Tire(_)))
                .map(|e| m.element_force(e, &zs, &vec![0.0; m.n()], &zero, &zero))
                .collect();
            let (front, total): (f64, f64) = match kind {
                TruckKind::Full => (forces[0] + forces[1], forces.iter().sum()),
                _ => (forces[0], forces.iter().sum()),
            };
            // The tires carry the truck (not the road units' own weight).
            let truck_weight =
                (t.gmw_t * 1000.0) * G / if kind == TruckKind::Full { 1.0 } else { 2.0 };
            assert!(
                (total - truck_weight).abs() < 1e-6 * truck_weight,
                "{kind:?}: {total} vs {truck_weight}"
            );
            assert!(
                (front / total - 0.33).abs() < 1e-9,
                "{kind:?}: front share {}",
                front / total
            );
        }
    }

    /// The tire-load estimate from measured strut forces equals the full truck's static tire loads from
    /// its own equilibrium, for the 797F (strut load ratios 1) and the 793C (1.674 / 0.803), empty, at
    /// rated payload and with the payload off centre. (Strut force over the ratio alone, the road models'
    /// tire load before, is low by the unsprung weight: on the 793C 7.4 % of a front and 9.6 % of a rear
    /// tire's load at rated payload, 17-22 % empty; on the 797F 4.5-5.3 % at rated payload.)
    #[test]
    fn tire_loads_from_strut_forces_are_the_full_trucks_static_tire_loads() {
        for name in ["797F", "793C"] {
            let (t, d, r) = (
                testdata::truck_model(name),
                testdata::dynamics(name),
                testdata::road_section("seed"),
            );
            let estimate = TireLoadEstimate::of(&d);
            for load in [
                Loading {
                    payload_fraction: 0.0,
                    ..RATED
                },
                RATED,
                Loading {
                    payload_fraction: 1.1,
                    cg_forward_m: 0.4,
                    cg_left_m: -0.3,
                },
            ] {
                let m = build(TruckKind::Full, &t, &d, &r, &load);
                let z: Vec<f64> = m
                    .static_state(&vec![0.0; m.inputs.len()])
                    .unwrap()
                    .iter()
                    .copied()
                    .collect();
                let (v, u) = (vec![0.0; m.n()], vec![0.0; m.inputs.len()]);
                let force_kn = |role: Role| {
                    let e = m.elements.iter().find(|e| e.role == role).unwrap();
                    m.element_force(e, &z, &v, &u, &u) / 1000.0
                };
                // What the truck measures: strut pressure (element force over the model's bearing
                // area, which carries the load ratio) times the strut's own area.
                let areas = [
                    t.front_strut_area_m2,
                    t.front_strut_area_m2,
                    t.rear_strut_area_m2,
                    t.rear_strut_area_m2,
                ];
                let measured: [f64; 4] = std::array::from_fn(|k| {
                    force_kn(Role::Strut(k)) / m.strut_areas_m2[k] * areas[k]
                });
                let tires = estimate.tire_kn(measured);
                // Tires in model order: lf, rf, lr outer and inner, rr outer and inner.
                for (k, tire) in [(0, 0), (1, 1), (2, 2), (2, 3), (3, 4), (3, 5)] {
                    let truth = force_kn(Role::Tire(tire));
                    assert!(
                        (tires[k] - truth).abs() < 1e-9 * truth,
                        "{name} {load:?} tire {tire}: {} vs {truth}",
                        tires[k]
                    );
                }
            }
        }
    }

    /// ½ vᵀMv + ½ zᵀKz − Fᵀz, written about the static state z_s (K z_s = F) so that the large static
    /// terms do not swamp the vibration energy in round-off: ½ vᵀMv + ½ (z − z_s)ᵀK(z − z_s) + const.
    fn energy(s: &super::super::System, st: &State, z_static: &[f64]) -> f64 {
        let dz = DVector::from_iterator(st.z.len(), st.z.iter().zip(z_static).map(|(a, b)| a - b));
        let v = DVector::from_column_slice(&st.v);
        0.5 * v.dot(&(&s.m * &v)) + 0.5 * dz.dot(&(&s.k * &dz))
    }

    /// Undamped free vibration in one eigenmode: energy stays constant (the average-acceleration rule
    /// conserves it exactly for linear systems), and the motion has the eigenfrequency of (K, M), up to the
    /// rule's known period elongation: per step the phase advances 2 atan(ω Δt / 2).
    #[test]
    fn undamped_free_vibration_conserves_energy_at_the_eigenfrequencies() {
        let (t, mut d, mut r) = setup();
        d.body_mount_c_ns_per_m = 0.0;
        d.front_strut_c_ns_per_m = 0.0;
        d.rear_strut_c_ns_per_m = 0.0;
        d.tire_c_ns_per_m = 0.0;
        r.layer_damping_ns_per_m = 0.0;
        let model = build(TruckKind::Half, &t, &d, &r, &RATED);
        let sys = model.assemble(model.all_tires());
        let n = model.n();
        // Eigenproblem K φ = ω² M φ through M^-1/2 K M^-1/2 (M diagonal).
        let mh: Vec<f64> = (0..n).map(|i| 1.0 / sys.m[(i, i)].sqrt()).collect();
        let a = DMatrix::from_fn(n, n, |i, j| mh[i] * sys.k[(i, j)] * mh[j]);
        let eig = a.symmetric_eigen();
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&i, &j| eig.eigenvalues[i].total_cmp(&eig.eigenvalues[j]));
        let dt = 2e-4;
        for &mode in &order[..3] {
            let omega = eig.eigenvalues[mode].sqrt();
            let phi: Vec<f64> = (0..n)
                .map(|i| eig.eigenvectors[(i, mode)] * mh[i])
                .collect();
            let scale = 1e-3 / phi.iter().fold(0.0f64, |m, x| m.max(x.abs()));
            let mut integ = Integrator::new(&model, NewmarkParams::average_acceleration(dt));
            let zero = vec![0.0; model.inputs.len()];
            let mut s = integ.static_state(&zero);
            let z_static = s.z.clone();
            for i in 0..n {
                s.z[i] += scale * phi[i];
            }
            // Consistent initial acceleration: M a = F − K z.
            let z = DVector::from_column_slice(&s.z);
            let acc = &sys.f_const - &sys.k * &z;
            for i in 0..n {
                s.a[i] = acc[i] / sys.m[(i, i)];
            }
            let e0 = energy(&sys, &s, &z_static);
            let mut next = s.clone();
            // Modal coordinate: projection on M φ.
            let modal = |st: &State| {
                (0..n)
                    .map(|i| (st.z[i] - z_static[i]) * sys.m[(i, i)] * phi[i])
                    .sum::<f64>()
            };
            let periods = 6.0;
            let steps = (periods * std::f64::consts::TAU / omega / dt) as usize;
            let mut crossings = Vec::new();
            let mut prev = modal(&s);
            let mut max_de = 0.0f64;
            for k in 1..=steps {
                integ.step(&s, &zero, &zero, &mut next);
                std::mem::swap(&mut s, &mut next);
                let q = modal(&s);
                if prev > 0.0 && q <= 0.0 || prev < 0.0 && q >= 0.0 {
                    crossings.push((k - 1) as f64 + prev / (prev - q));
                }
                prev = q;
                max_de = max_de.max((energy(&sys, &s, &z_static) - e0).abs());
            }
            assert!(integ.contact_changes == 0 && s.contact == model.all_tires());
            let swing = 0.5
                * omega
                * omega
                * (scale * scale)
                * phi
                    .iter()
                    .enumerate()
                    .map(|(i, p)| sys.m[(i, i)] * p * p)
                    .sum::<f64>();
            // Exact in exact arithmetic; what remains is round-off of the absolute positions (static
            // deflections ~0.3 m against 1 mm of vibration, a0 = 1e8 s^-2): 1e-5 is far below the
            // percent-level loss any dissipative or wrongly weighted rule would show over these periods.
            assert!(
                max_de < 1e-5 * swing,
                "mode {mode}: energy drift {max_de} of {swing}"
            );
            assert!(
                crossings.len() >= 10,
                "mode {mode}: {} crossings",
                crossings.len()
            );
            let half_period_steps =
                (crossings.last().unwrap() - crossings[0]) / (crossings.len() - 1) as f64;
            let expected = std::f64::consts::PI / (2.0 * (omega * dt / 2.0).atan());
            assert!(
                (half_period_steps / expected - 1.0).abs() < 1e-3,
                "mode {mode}: {half_period_steps} vs {expected} steps"
            );
        }
    }

    /// A quarter car (sprung mass, unsprung mass, suspension, tire) on a sum of road harmonics: the RMS
    /// dynamic tire force from Newmark equals the frequency-domain sum |H(ω_i)|² A_i² / 2 within 1 %.
    #[test]
    fn quarter_car_rms_tire_force_matches_the_frequency_domain() {
        let model = QuarterCar {
            sprung_kg: 40_000.0,
            unsprung_kg: 5_000.0,
            suspension_k_n_per_m: 1.927e7,
            suspension_c_ns_per_m: 5.0e5,
            tire_k_n_per_m: 8.0e6,
            tire_c_ns_per_m: 2.0e4,
            strut_area_m2: 0.1,
        }
        .model();
        // Harmonics with whole numbers of periods in the 20 s window: f_i = i / 20 Hz x 4.
        let window = 20.0;
        let harmonics: Vec<(f64, f64, f64)> = (1..=24)
            .map(|i| {
                let f = 4.0 * i as f64 / window; // 0.2 .. 4.8 Hz
                let amp = 0.004 / (1.0 + 0.3 * i as f64);
                (std::f64::consts::TAU * f, amp, 0.7 * i as f64)
            })
            .collect();
        // Frequency domain: Z = (K + iωC − ω²M)^-1 (Bk + iω Bc), tire force −(k + iωc)(Z_u − 1).
        let sys = model.assemble(1);
        let mut expected_ms = 0.0;
        for &(w, a, _) in &harmonics {
            let re = &sys.k - &sys.m * (w * w);
            let im = &sys.c * w;
            // Real 4x4 form of the complex 2x2 system.
            let big = DMatrix::from_fn(4, 4, |i, j| match (i < 2, j < 2) {
                (true, true) => re[(i, j)],
                (true, false) => -im[(i, j - 2)],
                (false, true) => im[(i - 2, j)],
                (false, false) => re[(i - 2, j - 2)],
            });
            let rhs = DVector::from_vec(vec![0.0, 8.0e6, 0.0, 2.0e4 * w]);
            let x = big.lu().solve(&rhs).unwrap();
            let (zr, zi) = (x[1] - 1.0, x[3]);
            let (fr, fi) = (
                -(8.0e6 * zr - 2.0e4 * w * zi),
                -(8.0e6 * zi + 2.0e4 * w * zr),
            );
            expected_ms += (fr * fr + fi * fi) * a * a / 2.0;
        }
        let dt = 2e-4;
        let mut integ = Integrator::new(&model, NewmarkParams::average_acceleration(dt));
        let road = |t: f64| -> (f64, f64) {
            harmonics.iter().fold((0.0, 0.0), |(u, ud), &(w, a, p)| {
                (u + a * (w * t + p).cos(), ud - a * w * (w * t + p).sin())
            })
        };
        let (u0, _) = road(0.0);
        let mut s = integ.static_state(&[u0]);
        let mut next = s.clone();
        let static_force = model.element_force(
            &model.elements[1],
            &integ.static_state(&[0.0]).z,
            &[0.0; 2],
            &[0.0],
            &[0.0],
        );
        let settle = 10.0;
        let total = ((settle + window) / dt).round() as usize;
        let (mut sum_sq, mut count) = (0.0, 0usize);
        for k in 1..=total {
            let t = k as f64 * dt;
            let (u, ud) = road(t);
            integ.step(&s, &[u], &[ud], &mut next);
            std::mem::swap(&mut s, &mut next);
            if t > settle {
                let f =
                    model.element_force(&model.elements[1], &s.z, &s.v, &[u], &[ud]) - static_force;
                sum_sq += f * f;
                count += 1;
            }
        }
        assert_eq!(
            integ.contact_changes, 0,
            "the tire must stay on the road in this test"
        );
        let rms = (sum_sq / count as f64).sqrt();
        let want = expected_ms.sqrt();
        assert!(
            (rms / want - 1.0).abs() < 0.01,
            "Newmark RMS {rms:.1} N vs frequency domain {want:.1} N"
        );
    }

    /// On a very rough road at speed the tires leave the road; their force is never tensile, and they land.
    #[test]
    fn one_sided_contact_never_pulls() {
        let (t, d, r) = setup();
        let mut spec = ProfileSpec::iso(RoadClass::H, d.rear_track_m);
        spec.harmonics = 400;
        let tracks = generate(&spec, 60.0, 0.05, 3);
        for kind in [TruckKind::Half, TruckKind::Full] {
            let empty = Loading {
                payload_fraction: 0.0,
                ..RATED
            };
            let m = build(kind, &t, &d, &r, &empty);
            let res = run(
                &m,
                &tracks,
                &RunSpec {
                    speed_mps: 15.0,
                    dt_s: 5e-4,
                    record_every: 0,
                    stats: true,
                },
            );
            assert!(
                res.airborne_share.iter().any(|&a| a > 0.0),
                "{kind:?}: no tire left the road on class H"
            );
            for f in &res.tire_force_kn {
                assert!(
                    f.stats.min >= 0.0,
                    "{kind:?}: tensile tire force {}",
                    f.stats.min
                );
            }
            assert!(res.contact_changes > 0);
        }
    }

    /// Tires land and leave by one criterion, the force they would carry, so the contact settles and no
    /// tensile force stands: on class H roads of seeds 1–39, empty, 15 m/s, half and full trucks. Landing
    /// whenever a released tire reached into the road chattered where its damper pulled, and 10 of these
    /// 78 runs ended with a tensile tire force (down to −10.1 kN).
    #[test]
    fn contact_settles_without_tensile_forces_on_rough_roads() {
        let (t, d, r) = setup();
        let mut spec = ProfileSpec::iso(RoadClass::H, d.rear_track_m);
        spec.harmonics = 400;
        let empty = Loading {
            payload_fraction: 0.0,
            ..RATED
        };
        for seed in 1..40 {
            let tracks = generate(&spec, 60.0, 0.05, seed);
            for kind in [TruckKind::Half, TruckKind::Full] {
                let res = run(
                    &build(kind, &t, &d, &r, &empty),
                    &tracks,
                    &RunSpec {
                        speed_mps: 15.0,
                        dt_s: 5e-4,
                        record_every: 0,
                        stats: true,
                    },
                );
                let min = res
                    .tire_force_kn
                    .iter()
                    .map(|f| f.stats.min)
                    .fold(f64::MAX, f64::min);
                assert!(
                    min >= 0.0,
                    "seed {seed} {kind:?}: tensile tire force {min} kN"
                );
            }
        }
    }

    /// An off-centre payload (to the right) loads the right struts: roll = (LF+LR)−(RF+RR) goes negative,
    /// and strut forces are compressive (positive) at rest.
    #[test]
    fn off_centre_payload_shows_in_strut_pressures() {
        let (t, d, r) = setup();
        let flat = generate(
            &ProfileSpec::iso(RoadClass::A, d.rear_track_m),
            30.0,
            0.05,
            1,
        );
        let run_with = |left: f64| {
            let m = build(
                TruckKind::Full,
                &t,
                &d,
                &r,
                &Loading {
                    cg_left_m: left,
                    ..RATED
                },
            );
            run(
                &m,
                &flat,
                &RunSpec {
                    speed_mps: 5.0,
                    dt_s: 1e-3,
                    record_every: 0,
                    stats: true,
                },
            )
        };
        let centred = run_with(0.0);
        let right = run_with(-1.0);
        let roll = |res: &SimResult| {
            res.torsion_kpa
                .iter()
                .find(|s| s.name == "roll")
                .unwrap()
                .stats
                .mean
        };
        assert!(
            roll(&centred).abs() < 200.0,
            "centred roll {}",
            roll(&centred)
        );
        assert!(roll(&right) < -2000.0, "right-heavy roll {}", roll(&right));
        assert!(centred.strut_force_kn.iter().all(|s| s.stats.min > 0.0));
        // Moment balance: moving the payload 1 m right shifts payload x 1 m / track of load to the right side.
        let lr =
            |res: &SimResult| res.strut_force_kn[2].stats.mean + res.strut_force_kn[0].stats.mean;
        let shift_kn = lr(&centred) - lr(&right);
        let payload_kn = t.rated_payload_t * 1000.0 * G / 1000.0 + d.body_kg * G / 1000.0;
        // The whole body load moves by 1 m; front and rear tracks differ slightly, so bound it between them.
        let (lo, hi) = (
            payload_kn * 1.0 / d.front_track_m,
            payload_kn * 1.0 / d.rear_track_m,
        );
        assert!(
            shift_kn > 0.9 * lo && shift_kn < 1.1 * hi,
            "left-side load shift {shift_kn} kN, expected {lo}..{hi}"
        );
    }

    #[test]
    fn road_units_follow_the_frustum_formulas() {
        let (_, _, r) = setup();
        let u = road_units(&r, 1.0);
        // Wearing course: B = 1, z 0..0.5: k = 150e6 x 1 x 1.5 / 0.5, m = 1800 (1.5^3 - 1) / 3.
        assert!((u[0].k_n_per_m - 4.5e8).abs() < 1.0);
        assert!((u[0].mass_kg - 1800.0 * (3.375 - 1.0) / 3.0).abs() < 1e-9);
        assert_eq!(u.len(), 4);
    }

    /// The single-tire maximum DFC is a property of the road, not of where it ends: on longer stretches of
    /// one road (the shorter a prefix of the longer) the maximum can only grow or stay. The shortened end
    /// windows had given 3.05 / 6.33 / 4.79 / 3.15 / 3.05 for 0.3 / 0.5 / 1 / 1.5 / 2 km.
    #[test]
    fn single_tire_maximum_does_not_come_from_the_road_ends() {
        let (t, d, _) = setup();
        let spec = ProfileSpec::iso(RoadClass::D, d.rear_track_m);
        let road = generate(&spec, 2000.0, 0.05, 1);
        let mut last = 0.0;
        for km in [0.3, 0.5, 1.0, 1.5, 2.0] {
            let points = (km * 1000.0 / road.dx_m).round() as usize + 1;
            let tracks = TwoTracks {
                dx_m: road.dx_m,
                left_m: road.left_m[..points].to_vec(),
                right_m: road.right_m[..points].to_vec(),
            };
            let (_, dfc) = single_tire(&t, &d, &tracks, 1.0, 57.0 / 3.6);
            assert!(
                dfc.max >= last,
                "{km} km: maximum DFC {} below the {last} of a shorter stretch",
                dfc.max
            );
            last = dfc.max;
        }
    }

    #[test]
    fn dfc_rises_with_payload() {
        let (t, d, r) = setup();
        let mut spec = ProfileSpec::iso(RoadClass::D, d.rear_track_m);
        spec.harmonics = 400;
        let tracks = generate(&spec, 60.0, 0.05, 11);
        let mut last = 0.0;
        for pct in [0.0, 0.8, 0.9, 1.0, 1.1, 1.2] {
            let m = build(
                TruckKind::Half,
                &t,
                &d,
                &r,
                &Loading {
                    payload_fraction: pct,
                    ..RATED
                },
            );
            let res = run(
                &m,
                &tracks,
                &RunSpec {
                    speed_mps: 57.0 / 3.6,
                    dt_s: 5e-4,
                    record_every: 0,
                    stats: true,
                },
            );
            // DFC against the rated static load (the seed's eq 3.80 denominators are at rated payload).
            let max_force = res
                .tire_force_kn
                .iter()
                .map(|s| s.stats.max)
                .fold(0.0, f64::max);
            let dfc = max_force * 1000.0 / max_static_tire_load_n(&t);
            assert!(dfc > last, "payload {pct}: DFC {dfc} not above {last}");
            last = dfc;
        }
    }
}
