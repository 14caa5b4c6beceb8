//! The row converter and the sample checks on any file, through the merge that replay uses: no panic,
//! and every accepted sample is one the checks allow (finite, in range), so no row reaches the
//! analyzers that the rules say cannot.
#![no_main]

use std::io::Write;
use std::sync::{Arc, OnceLock};

use haulmon_core::config::Config;
use haulmon_core::fleet::Fleet;
use haulmon_ingest::csv::RowSchema;
use haulmon_ingest::{Item, LogMerge};
use libfuzzer_sys::fuzz_target;

/// The default config, its fleet and row schema: built once (parsing the config is most of a run).
fn setup() -> &'static (Config, Arc<Fleet>, Arc<RowSchema>) {
    static SETUP: OnceLock<(Config, Arc<Fleet>, Arc<RowSchema>)> = OnceLock::new();
    SETUP.get_or_init(|| {
        let config = Config::default();
        let fleet = Arc::new(Fleet::from_config(&config));
        let schema = Arc::new(RowSchema::new(&config, fleet.clone()));
        (config, fleet, schema)
    })
}

fuzz_target!(|data: &[u8]| {
    let (config, fleet, schema) = setup();
    let schema = schema.clone();
    let mut file = tempfile::NamedTempFile::new().expect("temp file");
    file.write_all(data).expect("write");
    let path = file.path().to_path_buf();
    let Ok(mut merge) = LogMerge::open(&[path], schema) else {
        return;
    };
    let limits = &config.validation;
    let mut rows = 0u64;
    while let Ok(Some(item)) = merge.next_item() {
        rows += 1;
        assert!(rows <= data.len() as u64 + 1, "more rows than bytes");
        if let Item::Accepted(s) = item {
            assert!((s.truck as usize) < fleet.len());
            for p in s.strut_kpa {
                assert!(
                    p.is_finite() && p >= 0.0 && f64::from(p) <= limits.max_strut_kpa,
                    "{p}"
                );
            }
            assert!(s.speed_mps.is_finite() && s.speed_mps >= 0.0);
            assert!(s.payload_t.is_finite() && s.payload_t >= 0.0);
            assert!(
                s.service_hours_h.is_nan()
                    || (0.0..=limits.max_service_hours).contains(&s.service_hours_h)
            );
        }
    }
});
