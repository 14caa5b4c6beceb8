//! The site file and predictor file loaders on any text: no panic; an accepted predictor file's
//! predictors pass their own check (finite coefficients, known variables).
#![no_main]

use haulmon_core::config::parse_predictor_file;
use haulmon_core::site::Site;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let _ = Site::parse(text, "fuzz");
    if let Ok(predictors) = parse_predictor_file(text, "fuzz") {
        for p in &predictors {
            assert!(p.check().is_ok());
        }
    }
});
