//! The `haulmon` command line: parse the arguments, set up the diagnostic log, run one command.
//! Each command is a module of [`commands`] with its arguments and its `run`; the work is in the
//! library crates (docs/ARCHITECTURE.md).

mod commands;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("HAULMON_LOG")
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .init();
    match commands::Cli::parse().command.run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("haulmon: {e:#}");
            ExitCode::FAILURE
        }
    }
}
