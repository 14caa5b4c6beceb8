//! Realistic parameters for the models' own tests, read from the built-in default config file
//! (config/default.toml): the models take parameter structs, not the config, so their tests take the
//! same tables the config crate embeds without depending on it.

use serde::de::DeserializeOwned;

use crate::mbd::trucks::TruckDynamics;
use crate::pavement::RoadSection;
use crate::truck::TruckModel;

const DEFAULT_TOML: &str = include_str!("../../../config/default.toml");

fn table<T: DeserializeOwned>(section: &str, key: &str) -> T {
    let doc: toml::Table = DEFAULT_TOML.parse().expect("config/default.toml is TOML");
    doc[section][key]
        .clone()
        .try_into()
        .unwrap_or_else(|e| panic!("[{section}.{key}] in config/default.toml: {e}"))
}

pub fn truck_model(name: &str) -> TruckModel {
    table("truck_models", name)
}

pub fn dynamics(name: &str) -> TruckDynamics {
    table("dynamics", name)
}

pub fn road_section(name: &str) -> RoadSection {
    table("road_sections", name)
}
