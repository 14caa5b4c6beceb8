//! The calibration cache's model version (src/calibration_cache.rs): a SHA-256 of every source file the
//! cached results are computed by, and of Cargo.lock (a dependency update may change the round-off), so any
//! change to the models is a new cache key without anyone having to remember to bump a number.

use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};

/// Sources of the cached computations, relative to this crate.
const SOURCES: [&str; 5] = [
    "../models/src",
    "src/analyze/structure.rs",
    "src/analyze/fe_surrogate.rs",
    "src/analyze/calibrate.rs",
    "../../Cargo.lock",
];

fn files(path: &Path, out: &mut Vec<PathBuf>) {
    if path.is_dir() {
        let mut entries: Vec<PathBuf> = std::fs::read_dir(path)
            .map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect())
            .unwrap_or_default();
        entries.sort();
        for e in entries {
            files(&e, out);
        }
    } else if path.is_file() {
        out.push(path.to_path_buf());
    }
}

/// Sources of the finite-element surrogate alone (the shipped fine-mesh table, src/analyze/fe_table.rs):
/// the FE road, the layer data it reads, the surrogate's problem and the dependency versions.
const FE_SOURCES: [&str; 4] = [
    "../models/src/fe",
    "../models/src/pavement.rs",
    "src/analyze/fe_surrogate.rs",
    "../../Cargo.lock",
];

/// SHA-256 over the files under `sources`, as lowercase hex.
fn digest(sources: &[&str]) -> String {
    let mut hash = Sha256::new();
    for source in sources {
        // Cargo scans a folder named here for changes to any file in it.
        println!("cargo:rerun-if-changed={source}");
        let mut list = Vec::new();
        files(Path::new(source), &mut list);
        for file in list {
            hash.update(file.to_string_lossy().as_bytes());
            hash.update([0]);
            hash.update(std::fs::read(&file).unwrap_or_default());
            hash.update([0]);
        }
    }
    hash.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

fn main() {
    println!(
        "cargo:rustc-env=HAULMON_MODEL_SOURCES_SHA256={}",
        digest(&SOURCES)
    );
    println!(
        "cargo:rustc-env=HAULMON_FE_SOURCES_SHA256={}",
        digest(&FE_SOURCES)
    );
}
