//! The config loader on any text: no panic, and a config it accepts prints (`config print-default`'s
//! form) to TOML that loads back to the same config.
#![no_main]

use haulmon_core::config::Config;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(config) = Config::from_toml_str(text, "fuzz") {
        let printed = config.to_toml();
        let again = Config::from_toml_str(&printed, "printed").expect("a printed config loads");
        assert!(
            again == config,
            "a printed config loads back to the same config"
        );
    }
});
