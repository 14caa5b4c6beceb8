//! The calibration cache's model version (src/calibration_cache.rs): a SHA-256 of every source file the
//! cached results are computed by, and of Cargo.lock (a dependency update may change the round-off), so any
//! change to the models is a new cache key without anyone having to remember to bump a number.

use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};

/// Sources of the cached computations, relative to this crate.
const SOURCES: [&str; 4] = [
    "../models/src",
    "src/analyze/structure.rs",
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

fn main() {
    let mut hash = Sha256::new();
    for source in SOURCES {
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
    let digest = hash.finalize();
    let hex: String = digest.iter().map(|b| format!("{b:02x}")).collect();
    println!("cargo:rustc-env=HAULMON_MODEL_SOURCES_SHA256={hex}");
}
