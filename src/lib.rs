//! The `haulmon` command line as a library: the commands, their arguments and their `run`
//! ([`commands`]). `main.rs` parses the process's arguments with it; the fuzz targets drive the same
//! parser and commands with arguments of their own (docs/FUZZING.md). The work is in the library crates
//! (docs/ARCHITECTURE.md).

pub mod commands;
