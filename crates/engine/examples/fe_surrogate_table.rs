//! Make the shipped fine-mesh surrogate table (`crates/engine/data/fe_surrogates.json`, see
//! `analyze::fe_table`) for the built-in config:
//!
//!     cargo run --release -p haulmon-engine --example fe_surrogate_table -- crates/engine/data/fe_surrogates.json
//!
//! Then build again: the table is compiled in.

use std::process::ExitCode;

fn main() -> ExitCode {
    let Some(out) = std::env::args().nth(1) else {
        eprintln!("usage: fe_surrogate_table OUT.json");
        return ExitCode::FAILURE;
    };
    let config = haulmon_core::config::Config::default();
    let started = std::time::Instant::now();
    let table = match haulmon_engine::analyze::fe_table::build(&config) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("the finite-element surrogate failed: {e}");
            return ExitCode::FAILURE;
        }
    };
    let text = serde_json::to_string_pretty(&table).expect("the table serialises") + "\n";
    if let Err(e) = std::fs::write(&out, text) {
        eprintln!("{out}: {e}");
        return ExitCode::FAILURE;
    }
    eprintln!(
        "{out}: {} entries, FE version {}, {:.1} s",
        table.entries.len(),
        table.fe_version,
        started.elapsed().as_secs_f64()
    );
    ExitCode::SUCCESS
}
