//! Models: pure numerics, no configuration and no I/O. They take numbers and parameter structs and
//! return numbers, so the command line, the analyzers and the benchmarks call the same code, and each is
//! tested alone against an independent oracle.

pub mod bessel;
pub mod distributions;
pub mod fe;
pub mod layered;
pub mod mbd;
pub mod parallel;
pub mod pavement;
pub mod predictor;
pub mod rainflow;
pub mod regression;
pub mod rng;
pub mod road_profile;
pub mod truck;

#[cfg(test)]
mod testdata;
