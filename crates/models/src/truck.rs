//! A truck model's spec sheet: the numbers every analyzer and model takes from the manufacturer's data.

use serde::{Deserialize, Serialize};

/// Gross machine weight, rated payload, weight split and strut areas of one truck model (config
/// `[truck_models.*]`, docs/CONFIG.md).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TruckModel {
    pub gmw_t: f64,
    pub rated_payload_t: f64,
    pub front_share: f64,
    pub max_static_tire_load_kn: f64,
    pub front_strut_area_m2: f64,
    pub rear_strut_area_m2: f64,
}
