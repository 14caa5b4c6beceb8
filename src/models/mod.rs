//! Models: pure numerics, no I/O. They take numbers and return numbers, so the CLI, the pipeline and the
//! benchmarks call the same code, and each is tested alone against an independent oracle.

pub mod bessel;
pub mod distributions;
pub mod fe;
pub mod layered;
pub mod mbd;
pub mod predictor;
pub mod regression;
pub mod road_profile;
