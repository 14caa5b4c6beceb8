//! The commands' numeric arguments (#37: `simulate --length-m 1e308`, `--dt 1e-12`, `road --load-kn
//! 1e300` and others panicked or aborted, `synth --days` took any count). The input picks a command of
//! `simulate`, `road`, `synth`, `gen-log` and `fit`, and values for its options: edge numbers (0, -1,
//! 1e-300, 1e300, NaN, inf, 5e-324, …), any f64 or integer, a list of them, or the input's own text.
//! The options are the command's own, read from its clap definition (a new option is fuzzed without a
//! change here); paths are the target's, in its work folder. The command line is parsed as `main` parses
//! it; one that is accepted is run as `main` runs it, and must end with its result or an error, never a
//! panic or an abort. A run whose work the options make long (more time steps or road harmonics, a
//! bigger finite-element block, more truck-hours than a fuzz input should take) is parsed but not run:
//! the limits that bound those are the command's own (`simulate` refuses more than 1e7 steps before any
//! work, `road` more than 120,000 elements) and are tested in tests/cli/hostile.rs.
#![no_main]

use std::path::PathBuf;
use std::sync::OnceLock;

use clap::{CommandFactory, FromArgMatches};
use haulmon::commands::Cli;
use libfuzzer_sys::fuzz_target;

const COMMANDS: [&str; 5] = ["simulate", "road", "synth", "gen-log", "fit"];

/// Options the target gives itself: where files go and what is read (the values fuzzed are numbers).
const NOT_FUZZED: [&str; 13] = [
    "out",
    "profile",
    "series",
    "vtu",
    "config",
    "site",
    "previous",
    "geojson",
    "predictors",
    "orders",
    "json",
    "help",
    "version",
];

const EDGES: [&str; 24] = [
    "0",
    "-1",
    "1",
    "0.5",
    "1e-300",
    "1e300",
    "-1e300",
    "nan",
    "inf",
    "-inf",
    "5e-324",
    "1e308",
    "1e-12",
    "1e9",
    "1e19",
    "366",
    "367",
    "100000",
    "100001",
    "18446744073709551616",
    "-0",
    "",
    " 3 ",
    "1,2,3",
];

/// The folder runs write in, and a slice of the sample for `fit`.
fn setup() -> &'static (PathBuf, PathBuf) {
    static SETUP: OnceLock<(PathBuf, PathBuf)> = OnceLock::new();
    SETUP.get_or_init(|| {
        let dir = PathBuf::from("artifacts/arguments");
        std::fs::create_dir_all(&dir).expect("fuzz work folder");
        let sample = include_str!("../../replay-data/HT101_2019-07-01.csv");
        let slice: String = sample.lines().take(2001).flat_map(|l| [l, "\n"]).collect();
        let log = dir.join("slice.csv");
        std::fs::write(&log, slice).expect("write the slice");
        (dir, log)
    })
}

/// Takes bytes from the front of the input.
struct Input<'a>(&'a [u8]);

impl Input<'_> {
    fn byte(&mut self) -> Option<u8> {
        let (&b, rest) = self.0.split_first()?;
        self.0 = rest;
        Some(b)
    }

    fn bytes8(&mut self) -> [u8; 8] {
        let mut out = [0; 8];
        for b in &mut out {
            *b = self.byte().unwrap_or(0);
        }
        out
    }

    /// A value for an option with these possible values (empty: any text).
    fn value(&mut self, possible: &[String]) -> String {
        let kind = self.byte().unwrap_or(0);
        match kind % 8 {
            _ if !possible.is_empty() && kind % 2 == 0 => {
                possible[self.byte().unwrap_or(0) as usize % possible.len()].clone()
            }
            0..=2 => EDGES[self.byte().unwrap_or(0) as usize % EDGES.len()].to_string(),
            3 => f64::from_le_bytes(self.bytes8()).to_string(),
            4 => u64::from_le_bytes(self.bytes8()).to_string(),
            5 => {
                // A small number: the ranges' insides, where the models run.
                let b = self.byte().unwrap_or(0);
                format!("{}", f64::from(b) / 8.0)
            }
            6 => {
                let n = 1 + self.byte().unwrap_or(0) as usize % 4;
                (0..n)
                    .map(|_| EDGES[self.byte().unwrap_or(0) as usize % EDGES.len()])
                    .collect::<Vec<_>>()
                    .join(",")
            }
            _ => {
                let n = self.byte().unwrap_or(0) as usize % 24;
                let n = n.min(self.0.len());
                let (text, rest) = self.0.split_at(n);
                self.0 = rest;
                String::from_utf8_lossy(text).into_owned()
            }
        }
    }
}

/// Whether a parsed command line asks for more work than one fuzz input should take. Parsed values are
/// read by their clap ids (defaults included).
fn too_long(command: &str, m: &clap::ArgMatches) -> bool {
    let f = |id: &str| m.try_get_one::<f64>(id).ok().flatten().copied();
    let u = |id: &str| m.try_get_one::<u64>(id).ok().flatten().copied();
    let text = |id: &str| {
        m.try_get_raw(id)
            .ok()
            .flatten()
            .and_then(|mut v| v.next())
            .map(|v| v.to_string_lossy().into_owned())
            .unwrap_or_default()
    };
    // A sweep is a run per value.
    let runs = |id: &str| 1.0 + text(id).matches(',').count() as f64;
    match command {
        "simulate" => {
            let (length, speed, dt) = (
                f("length_m").unwrap_or(100.0),
                f("speed_kmh").unwrap_or(57.0),
                f("dt").unwrap_or(5e-4),
            );
            let steps = length / (speed / 3.6) / dt;
            let harmonics = u("harmonics").unwrap_or(2000) as f64;
            // Beyond 1e7 steps the command refuses before any work: that is run.
            (steps * runs("sweep_payload") > 1e5 && steps <= 1e7) || harmonics * length / 0.05 > 2e7
        }
        "road" => {
            let area = f("length_m").unwrap_or(100.0) * f("width_m").unwrap_or(15.0);
            let mesh = text("mesh");
            let fine = !(mesh.is_empty() || mesh == "coarse" || mesh == "medium");
            text("method").starts_with("fe") && (area > 60.0 || fine || runs("sweep") > 2.0)
        }
        "synth" | "gen-log" => {
            let days = u("days").unwrap_or(2) as f64;
            let trucks = m
                .try_get_one::<usize>("trucks")
                .ok()
                .flatten()
                .copied()
                .unwrap_or(3) as f64;
            let hours = f("hours").unwrap_or(12.0);
            // Truck-hours; a value out of range is refused before any work, and NaN is run for that.
            days * trucks.min(15.0) * hours.clamp(0.0, 24.0) > 6.0
        }
        _ => false,
    }
}

fuzz_target!(|data: &[u8]| {
    let (dir, log) = setup();
    let mut input = Input(data);
    let command = COMMANDS[input.byte().unwrap_or(0) as usize % COMMANDS.len()];
    let definition = Cli::command();
    let sub = definition
        .find_subcommand(command)
        .expect("a command of the CLI");
    let options: Vec<(String, Vec<String>)> = sub
        .get_arguments()
        .filter(|a| a.get_long().is_some() && a.get_action().takes_values())
        .filter(|a| !NOT_FUZZED.contains(&a.get_id().as_str()))
        .map(|a| {
            let possible = a
                .get_possible_values()
                .iter()
                .map(|p| p.get_name().to_string())
                .collect();
            (format!("--{}", a.get_long().expect("long")), possible)
        })
        .collect();
    let mut args: Vec<String> = vec!["haulmon".into(), command.into()];
    let out = dir.join(format!("out-{command}"));
    match command {
        "synth" | "gen-log" => args.extend(["--out".into(), out.display().to_string()]),
        "fit" => args.push(log.display().to_string()),
        _ => args.push("--json".into()),
    }
    let n = input.byte().unwrap_or(0) as usize % 6;
    for _ in 0..n {
        let Some(k) = input.byte() else { break };
        let (name, possible) = &options[k as usize % options.len()];
        let value = input.value(possible);
        args.push(format!("{name}={value}"));
    }
    if command == "fit" {
        // Its required options, unless the input gave them.
        for (name, value) in [("--model", "797F"), ("--state", "loaded")] {
            if !args.iter().any(|a| a.starts_with(name)) {
                args.push(format!("{name}={value}"));
            }
        }
    }
    let matches = match Cli::command().try_get_matches_from(&args) {
        Ok(m) => m,
        Err(e) => {
            // A refusal renders (main prints it on one line).
            let _ = e.render().to_string();
            return;
        }
    };
    let (_, sub_matches) = matches.subcommand().expect("a command");
    if too_long(command, sub_matches) {
        return;
    }
    let cli = match Cli::from_arg_matches(&matches) {
        Ok(cli) => cli,
        Err(e) => {
            let _ = e.render().to_string();
            return;
        }
    };
    // Its result or an error: either is an answer. A panic or an abort is the failure.
    let _ = cli.command.run();
    let _ = std::fs::remove_dir_all(&out);
});
