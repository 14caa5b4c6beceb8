//! The command line's help, command by command, against golden files (tests/golden/help/*.txt): a change
//! to a flag, a default or a value set shows up here as a diff to review. After an intended change, rerun
//! with HAULMON_BLESS=1 to rewrite the golden files, and review them in the commit.

use std::path::PathBuf;

use crate::common::haulmon;

/// Every command and subcommand, as its argument path.
const COMMANDS: &[&[&str]] = &[
    &[],
    &["replay"],
    &["fit"],
    &["simulate"],
    &["synth"],
    &["road"],
    &["publish"],
    &["run"],
    &["serve"],
    &["orders"],
    &["orders", "list"],
    &["orders", "ack"],
    &["orders", "done"],
    &["orders", "history"],
    &["incidents"],
    &["incidents", "list"],
    &["incidents", "ack"],
    &["incidents", "snooze"],
    &["incidents", "show"],
    &["config"],
    &["config", "print-default"],
    &["config", "check"],
    &["site"],
    &["site", "learn"],
    &["gen-log"],
];

fn golden(path: &[&str]) -> PathBuf {
    let name = if path.is_empty() {
        "haulmon".to_string()
    } else {
        path.join("-")
    };
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("tests/golden/help/{name}.txt"))
}

#[test]
fn help_of_every_command_matches_its_golden_file() {
    let bless = std::env::var_os("HAULMON_BLESS").is_some();
    let mut differ = Vec::new();
    for path in COMMANDS {
        let mut args = path.to_vec();
        args.push("--help");
        let out = haulmon(&args);
        assert!(out.status.success(), "{args:?}");
        let help = String::from_utf8(out.stdout).expect("help is UTF-8");
        let file = golden(path);
        if bless {
            std::fs::create_dir_all(file.parent().unwrap()).unwrap();
            std::fs::write(&file, &help).unwrap();
            continue;
        }
        let want = std::fs::read_to_string(&file)
            .unwrap_or_else(|e| panic!("{}: {e} (HAULMON_BLESS=1 writes it)", file.display()));
        if help != want {
            differ.push(format!(
                "{}:\n--- want\n{want}\n--- got\n{help}",
                file.display()
            ));
        }
    }
    assert!(differ.is_empty(), "help changed:\n{}", differ.join("\n"));
}

/// The closed sets keep today's spellings, and a value outside one is refused by the parser with the
/// accepted values listed (no hand parsing in the commands).
#[test]
fn closed_set_values_keep_their_spellings() {
    for (args, ok) in [
        (
            &["road", "--method", "fe-mc", "--mesh", "coarse", "--help"][..],
            true,
        ),
        (
            &["road", "--ordering", "nested-dissection", "--help"][..],
            true,
        ),
        (
            &["road", "--category", "III", "--sides", "rollers", "--help"][..],
            true,
        ),
        (
            &["road", "--patch", "rectangle", "--solver", "pcg", "--help"][..],
            true,
        ),
        (
            &[
                "simulate",
                "--model",
                "single-tire",
                "--road-class",
                "d",
                "--help",
            ][..],
            true,
        ),
        (&["fit", "--state", "empty", "--help"][..], true),
        (&["road", "--method", "fem"][..], false),
        (&["simulate", "--road-class", "Z"][..], false),
        (&["road", "--category", "IV"][..], false),
    ] {
        let out = haulmon(args);
        assert_eq!(out.status.success(), ok, "{args:?}");
        if !ok {
            let err = String::from_utf8_lossy(&out.stderr);
            assert!(err.contains("possible values"), "{args:?}: {err}");
        }
    }
}
