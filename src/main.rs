//! The `haulmon` command line: parse the arguments, set up the diagnostic log, run one command.
//! Each command is a module of [`haulmon::commands`] with its arguments and its `run`; the work is in
//! the library crates (docs/ARCHITECTURE.md).

use haulmon::commands;

use std::process::ExitCode;

use clap::{CommandFactory, FromArgMatches};
use tracing_subscriber::EnvFilter;

/// The diagnostic log on stderr: level from `HAULMON_LOG` (default warn), lines as text or, with
/// `HAULMON_LOG_FORMAT=json`, one JSON object each (for journald and log shippers).
fn init_log() -> Result<(), String> {
    let filter = EnvFilter::try_from_env("HAULMON_LOG").unwrap_or_else(|_| EnvFilter::new("warn"));
    // Colours only for a person at a terminal: in a file, a pipe or journald they are noise (#37).
    let log = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_writer(std::io::stderr);
    match std::env::var("HAULMON_LOG_FORMAT").as_deref() {
        Ok("json") => log.json().init(),
        Ok("text") | Err(std::env::VarError::NotPresent) => log.init(),
        Ok(other) => return Err(format!("HAULMON_LOG_FORMAT is `{other}`: use text or json")),
        Err(e) => return Err(format!("HAULMON_LOG_FORMAT: {e}")),
    }
    Ok(())
}

fn main() -> ExitCode {
    if let Err(e) = init_log() {
        eprintln!("haulmon: {e}");
        return ExitCode::FAILURE;
    }
    let matches = match commands::Cli::command().try_get_matches() {
        Ok(m) => m,
        // Help and version go through the same checked write as every other output.
        Err(e)
            if matches!(
                e.kind(),
                clap::error::ErrorKind::DisplayHelp | clap::error::ErrorKind::DisplayVersion
            ) =>
        {
            return exit_status(
                commands::write_stdout(format_args!("{}", e.render())).map_err(Into::into),
            );
        }
        Err(e) => return usage_error(&e),
    };
    let cli = match commands::Cli::from_arg_matches(&matches) {
        Ok(cli) => cli,
        Err(e) => return usage_error(&e),
    };
    // Every log line of a run carries the command it belongs to.
    let _span = tracing::info_span!("haulmon", command = matches.subcommand_name()).entered();
    exit_status(cli.command.run())
}

/// 0 for success. When the reader of our stdout went away (`| head`): a quiet 141, the status a shell
/// gives a process that SIGPIPE ended (Rust ignores the signal, so the write fails instead). Any other
/// error: 1, with the error on one line.
fn exit_status(result: anyhow::Result<()>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e)
            if e.chain()
                .filter_map(|c| c.downcast_ref::<commands::StdoutError>())
                .any(commands::StdoutError::is_broken_pipe) =>
        {
            ExitCode::from(141)
        }
        Err(e) => {
            eprintln!("haulmon: {}", one_line(&e));
            ExitCode::FAILURE
        }
    }
}

/// A command line clap refused, on one line as every other error (clap's own text is a paragraph: the
/// error, a tip, the usage, a pointer to --help), with clap's exit status (2).
fn usage_error(e: &clap::Error) -> ExitCode {
    let text = e.render().to_string();
    // The error is the first paragraph (the arguments it names may follow on lines of their own).
    let what: Vec<&str> = text
        .trim_start()
        .lines()
        .take_while(|l| !l.trim().is_empty())
        .map(str::trim)
        .collect();
    let what = what.join(" ");
    let what = what.strip_prefix("error: ").unwrap_or(&what);
    eprintln!(
        "haulmon: {} (see `--help`)",
        commands::escape_controls(what)
    );
    ExitCode::from(e.exit_code().clamp(1, 255) as u8)
}

/// The error and its causes on one line, each cause once: the typed errors name their OS cause in
/// their own message (so a log line of `{e}` alone is complete) and also carry it as their source.
fn one_line(e: &anyhow::Error) -> String {
    let mut line = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if line.contains(&text) {
            continue;
        }
        if !line.is_empty() {
            line.push_str(": ");
        }
        line.push_str(&text);
    }
    commands::escape_controls(&line)
}
