//! Sinks: where analysis results go. Each writes one documented output (docs/OUTPUTS.md).

pub mod alerts;
pub mod held;
pub mod json_fmt;
pub mod mcap_writer;
pub mod proto;
pub mod recorder;
pub mod rejected;
pub mod rotated;
pub mod summary;
pub mod write_back;
