//! The config loader on any text: no panic; a config it accepts prints (`config print-default`'s form)
//! to TOML that loads back to the same config; and, with the `commands` feature (`scripts/fuzz.sh
//! all`), a config it accepts runs: a short replay of a slice of the sample with it neither panics nor
//! aborts (#37: `config check` said `ok` to configs whose replay then panicked in the multibody
//! integrator, indexed past a road profile or allocated past memory). A replay may still refuse a
//! config with an error (a site file that is not there).
#![no_main]

use haulmon_core::config::Config;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(config) = Config::from_toml_str(text, "fuzz") else {
        return;
    };
    let printed = config.to_toml();
    let again = Config::from_toml_str(&printed, "printed").expect("a printed config loads");
    assert!(
        again == config,
        "a printed config loads back to the same config"
    );
    #[cfg(feature = "commands")]
    replay::runs(config);
});

#[cfg(feature = "commands")]
mod replay {
    use std::path::PathBuf;
    use std::sync::OnceLock;

    use haulmon_core::config::Config;
    use haulmon_engine::pipeline::{replay, ReadAhead, ReplayOptions};

    /// Rows of the shipped sample the replay reads: enough for trucks to move, segments to fill and the
    /// analyzers to run, few enough for many runs a second.
    const SLICE_ROWS: usize = 300;

    /// The slice as a file, and the folder the runs write into.
    fn setup() -> &'static (PathBuf, PathBuf) {
        static SETUP: OnceLock<(PathBuf, PathBuf)> = OnceLock::new();
        SETUP.get_or_init(|| {
            let sample = include_str!("../../replay-data/HT101_2019-07-01.csv");
            let slice: String = sample
                .lines()
                .take(SLICE_ROWS + 1)
                .flat_map(|l| [l, "\n"])
                .collect();
            // In the fuzz folder's git-ignored artifacts.
            let dir = PathBuf::from("artifacts/config-replay");
            std::fs::create_dir_all(&dir).expect("fuzz work folder");
            let log = dir.join("slice.csv");
            std::fs::write(&log, slice).expect("write the slice");
            (log, dir)
        })
    }

    /// A short replay with `config` ends with its outputs or an error (either is an answer); a panic or
    /// an abort is the failure.
    pub fn runs(mut config: Config) {
        let (log, dir) = setup();
        // The calibrations are cached (a config that turns the cache off would calibrate on every run) in
        // the user's cache, where replays and the tests keep the default config's, or, when the config
        // names a folder, in the fuzz folder instead of the one it names.
        config.calibration_cache.enabled = true;
        if !config.calibration_cache.dir.is_empty() {
            config.calibration_cache.dir = dir.join("calibrations").display().to_string();
        }
        let options = ReplayOptions {
            out_dir: dir.join("out"),
            progress: false,
            read_ahead: ReadAhead::Inline,
            predictors: Vec::new(),
        };
        let _ = replay(&config, std::slice::from_ref(log), &options);
    }
}
