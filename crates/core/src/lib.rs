//! haulmon's core types: the sample every component exchanges, the fleet, the typed configuration with
//! its validation, the site geometry (routes that segments are cut from), calendar helpers and the
//! binary encoding of analysis state for snapshots.
//! It depends only on the models, whose parameter structs the configuration embeds.

pub mod config;
pub mod fleet;
pub mod geodesy;
pub mod paths;
pub mod sample;
pub mod side_file;
pub mod site;
pub mod snapshot;
pub mod text;
pub mod time;
