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
