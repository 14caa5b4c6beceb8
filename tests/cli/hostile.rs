//! Hostile input, second pass (#37): what the program is given from outside — site and config files,
//! logs, side files, command-line numbers — is refused with one clear line naming it, or taken within
//! bounded memory and time; never a panic, an abort or memory without bound.

use std::path::Path;

use crate::common::haulmon;

/// A site that would cut into millions of segments is refused before replay reads a sample (found from
/// outside: a route point typed 1e9 m out took replay past 17 GB, and `config check` had passed it).
#[test]
fn a_site_of_millions_of_segments_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let builtin = include_str!("../../config/site.toml");
    for (what, text) in [
        (
            "a point 1e9 m out",
            builtin.replacen("[1000.0, 500.0, 1420.0]", "[1e9, 500.0, 1420.0]", 1),
        ),
        (
            "a millimetre segment",
            builtin.replacen("segment_length_m = 50.0", "segment_length_m = 0.001", 1),
        ),
    ] {
        assert_ne!(text, builtin, "{what}");
        let site = dir.path().join("site.toml");
        std::fs::write(&site, text).unwrap();
        let config = dir.path().join("c.toml");
        std::fs::write(
            &config,
            format!("[segments]\nsite = {:?}\n", site.display().to_string()),
        )
        .unwrap();
        for args in [
            vec!["config", "check", config.to_str().unwrap()],
            vec![
                "replay",
                "--config",
                config.to_str().unwrap(),
                "--out",
                dir.path().join("o").to_str().unwrap(),
                Path::new(env!("CARGO_MANIFEST_DIR"))
                    .join("replay-data/HT101_2019-07-01.csv")
                    .to_str()
                    .unwrap(),
            ],
        ] {
            let o = haulmon(&args);
            let err = String::from_utf8_lossy(&o.stderr);
            assert!(!o.status.success(), "{what}: {args:?}");
            assert!(err.contains("segments of `segment_length_m`") && err.contains("at most 100000"), "{what}: {err}");
            assert!(err.contains("site.toml"), "{what}: {err}");
        }
    }
}

/// `haulmon ARGS` under an address-space cap of 2 GiB, so that input read without a bound aborts the
/// run (as it would run the machine out of memory) instead of taking the test machine down with it.
fn haulmon_capped(args: &[&str]) -> std::process::Output {
    use std::os::unix::process::CommandExt as _;
    let mut c = crate::common::command();
    c.args(args);
    // SAFETY: setrlimit is async-signal-safe; nothing else runs between fork and exec.
    unsafe {
        c.pre_exec(|| {
            let cap = libc::rlimit {
                rlim_cur: 2 << 30,
                rlim_max: 2 << 30,
            };
            if libc::setrlimit(libc::RLIMIT_AS, &cap) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    c.output().expect("run haulmon")
}

/// A side file — config, site, predictor file, previous network — is read to at most 16 MiB and refused
/// beyond it, with one line naming it (on 0bddbb9 `/dev/zero` as any of them was read until memory
/// failed: under the cap here, an abort).
#[test]
fn a_side_file_beyond_16_mib_is_refused_with_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let sample = Path::new(env!("CARGO_MANIFEST_DIR")).join("replay-data/HT101_2019-07-01.csv");
    let sample = sample.to_str().unwrap();
    let out = dir.path().join("o");
    let out = out.to_str().unwrap();
    let site_config = dir.path().join("site-zero.toml");
    std::fs::write(&site_config, "[segments]\nsite = \"/dev/zero\"\n").unwrap();
    let site_config = site_config.to_str().unwrap();
    let learned = dir.path().join("learned.toml");
    let learned = learned.to_str().unwrap();
    let cases: [(&[&str], &str); 7] = [
        (&["config", "check", "/dev/zero"], "config file /dev/zero"),
        (&["replay", "--config", "/dev/zero", "--out", out, sample], "config file /dev/zero"),
        (&["replay", "--predictors", "/dev/zero", "--out", out, sample], "predictor file /dev/zero"),
        (&["config", "check", site_config], "/dev/zero"),
        (&["replay", "--config", site_config, "--out", out, sample], "/dev/zero"),
        (&["site", "learn", "--previous", "/dev/zero", "--out", learned, sample], "previous network /dev/zero"),
        (&["synth", "--site", "/dev/zero", "--out", out], "site file /dev/zero"),
    ];
    for (args, names) in cases {
        let o = haulmon_capped(args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
        assert!(err.contains(names) && err.contains("16 MiB"), "{args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
    }
}
