//! The daemon's snapshot files and journal generations (docs/LIVE.md, "Snapshots").
//!
//! A snapshot holds the whole analysis state (the engine's analyzers and counters, the order checks, the
//! per-publisher sequences, encoded by [`haulmon_core::snapshot`]) at the end of a journal generation:
//! `snapshot.<n>.bin` covers `journal.<n>.bin` and every generation before it. Taking one archives the
//! active `journal.bin` as `journal.<n>.bin` and starts a new `journal.bin`, then writes the snapshot;
//! a restart loads the newest snapshot that checks out and replays only the journal files after it.
//! A crash between the two steps leaves an archived generation that no snapshot covers yet, which the
//! restart replays from the snapshot before: no order of events loses a sample or counts one twice.
//!
//! File layout (little-endian), 40 bytes of header then the state:
//! magic `HMSNAP\0\x01`, generation (u64), analysis key (u64), state length (u64), CRC-32 of the state
//! (u32), reserved (u32). The analysis key is a hash of everything the state depends on besides the
//! samples (see [`analysis_key`]): a snapshot of another config is not loaded, and the daemon rebuilds
//! from the journal files it still keeps.

use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

use haulmon_core::config::Config;
use haulmon_core::site::Site;
use haulmon_models::predictor::Predictor;

const MAGIC: &[u8; 8] = b"HMSNAP\0\x01";
const HEADER: usize = 40;

/// Bumped with every change to what an analyzer keeps as state or how it is encoded, so that an
/// upgraded daemon rebuilds from the journal instead of misreading an old snapshot.
/// 2: rejected rows by reason, and where alerts.jsonl and rejected.csv ended; 3: road matching counts;
/// 4: the road network in force and the learning's traces (`segments.site = "learn"`); 5: a pass keeps its
/// two largest tire loads (the second is its peak); 6: the largest front and rear strut forces per truck
/// apart (the tire-load estimate needs both); 7: the learning traces' geodetic origin; 8: the incident
/// layer's alert evidence as (truck, kind, start) instead of alert ids; 9: the learning traces' sampling
/// intervals per truck and the last sample's speed.
pub const STATE_VERSION: u64 = 9;

/// The snapshot of generation `gen` in the daemon's folder.
pub fn snapshot_path(out: &Path, gen: u64) -> PathBuf {
    out.join(format!("snapshot.{gen:08}.bin"))
}

/// Journal generation `gen`, archived by the snapshot of the same number.
pub fn archive_path(out: &Path, gen: u64) -> PathBuf {
    out.join(format!("journal.{gen:08}.bin"))
}

/// The snapshot and archived journal generations in a folder, each list in increasing order.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct Generations {
    pub snapshots: Vec<u64>,
    pub journals: Vec<u64>,
}

impl Generations {
    /// The highest generation in use: the next one is this plus one.
    pub fn last(&self) -> u64 {
        let s = self.snapshots.last().copied().unwrap_or(0);
        let j = self.journals.last().copied().unwrap_or(0);
        s.max(j)
    }
}

fn generation(name: &str, prefix: &str) -> Option<u64> {
    let digits = name.strip_prefix(prefix)?.strip_suffix(".bin")?;
    (digits.len() == 8 && digits.bytes().all(|b| b.is_ascii_digit()))
        .then(|| digits.parse().ok())
        .flatten()
}

/// The generations in `out`; leftovers of an interrupted write (`*.tmp`, `journal.bin.next`) are
/// removed on the way.
pub fn list(out: &Path) -> std::io::Result<Generations> {
    let mut g = Generations::default();
    for entry in std::fs::read_dir(out)? {
        let entry = entry?;
        let name = entry.file_name();
        let Some(name) = name.to_str() else { continue };
        if let Some(n) = generation(name, "snapshot.") {
            g.snapshots.push(n);
        } else if let Some(n) = generation(name, "journal.") {
            g.journals.push(n);
        } else if (name.starts_with("snapshot.") && name.ends_with(".bin.tmp"))
            || name == "journal.bin.next"
        {
            std::fs::remove_file(entry.path())?;
        }
    }
    g.snapshots.sort_unstable();
    g.journals.sort_unstable();
    Ok(g)
}

/// FNV-1a, 64 bits.
fn fnv(h: &mut u64, bytes: &[u8]) {
    for &b in bytes {
        *h ^= b as u64;
        *h = h.wrapping_mul(0x0100_0000_01b3);
    }
}

/// A hash of what the analysis state depends on besides the samples: the config without the sections
/// that only say where and how the daemon runs (`[live]`, `[feed]`, `[recording]`, `[log]`,
/// `[calibration_cache]`), the MLR
/// predictors in force (fitted files included), the segment site, haulmon's version, the models' version
/// (`calibration_cache::model_version`: a state summed under other models is not continued) and
/// [`STATE_VERSION`]. A change to any of them makes a snapshot unusable (docs/LIVE.md lists them).
pub fn analysis_key(config: &Config, predictors: &[Predictor], site: Option<&Site>) -> u64 {
    let mut v = serde_json::to_value(config).expect("the config serialises");
    if let Some(m) = v.as_object_mut() {
        for runtime_only in ["live", "feed", "recording", "log", "calibration_cache"] {
            m.remove(runtime_only);
        }
    }
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for part in [
        v.to_string(),
        serde_json::to_string(predictors).expect("predictors serialise"),
        serde_json::to_string(&site).expect("the site serialises"),
        env!("CARGO_PKG_VERSION").to_string(),
        haulmon_engine::calibration_cache::model_version().to_string(),
        STATE_VERSION.to_string(),
    ] {
        fnv(&mut h, part.as_bytes());
        fnv(&mut h, &[0]);
    }
    h
}

/// Write generation `gen`'s snapshot atomically (a temporary file, fsync, rename, folder fsync).
pub fn write(out: &Path, gen: u64, key: u64, state: &[u8]) -> std::io::Result<PathBuf> {
    let mut bytes = Vec::with_capacity(HEADER + state.len());
    bytes.extend_from_slice(MAGIC);
    bytes.extend_from_slice(&gen.to_le_bytes());
    bytes.extend_from_slice(&key.to_le_bytes());
    bytes.extend_from_slice(&(state.len() as u64).to_le_bytes());
    bytes.extend_from_slice(&crc32fast::hash(state).to_le_bytes());
    bytes.extend_from_slice(&[0; 4]);
    bytes.extend_from_slice(state);
    let path = snapshot_path(out, gen);
    haulmon_engine::durable::write_atomically(&path, &bytes)?;
    Ok(path)
}

/// Why a snapshot file was not used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Unusable {
    #[error("it was taken with another config, predictors, site or haulmon version")]
    OtherAnalysis,
    #[error("{0}")]
    Damaged(String),
}

/// The state in generation `gen`'s snapshot, when it checks out and was taken under `key`.
pub fn read(out: &Path, gen: u64, key: u64) -> Result<Vec<u8>, Unusable> {
    let path = snapshot_path(out, gen);
    let bytes = std::fs::read(&path)
        .map_err(|e| Unusable::Damaged(format!("cannot read {}: {e}", path.display())))?;
    let damaged = |what: &str| Unusable::Damaged(format!("{}: {what}", path.display()));
    if bytes.len() < HEADER || &bytes[..8] != MAGIC {
        return Err(damaged("not a haulmon snapshot of this version"));
    }
    let word = |at: usize| u64::from_le_bytes(bytes[at..at + 8].try_into().expect("8 bytes"));
    if word(8) != gen {
        return Err(damaged("its generation is not the one in its name"));
    }
    if word(24) != (bytes.len() - HEADER) as u64 {
        return Err(damaged("cut short or too long"));
    }
    let crc = u32::from_le_bytes(bytes[32..36].try_into().expect("4 bytes"));
    if crc32fast::hash(&bytes[HEADER..]) != crc {
        return Err(damaged("its checksum fails"));
    }
    if word(16) != key {
        return Err(Unusable::OtherAnalysis);
    }
    Ok(bytes[HEADER..].to_vec())
}

/// Whether the file at `path` was last written at least `age` ago (false when that cannot be told).
/// Retention here goes by the last write, as a dispatch office reads "kept N days".
pub fn older_than(path: &Path, age: Duration) -> bool {
    std::fs::metadata(path)
        .and_then(|m| m.modified())
        .ok()
        .and_then(|t| SystemTime::now().duration_since(t).ok())
        .is_some_and(|a| a >= age)
}

/// After generation `newest`'s snapshot: keep it and the one before (a fallback should it be damaged);
/// delete older snapshots, and the archived journal files the kept ones cover once older than `keep`.
/// Returns the files deleted.
pub fn prune(out: &Path, newest: u64, keep: Duration) -> std::io::Result<Vec<PathBuf>> {
    let g = list(out)?;
    let kept: Vec<u64> = g
        .snapshots
        .iter()
        .copied()
        .filter(|&n| n <= newest)
        .rev()
        .take(2)
        .collect();
    let mut deleted = Vec::new();
    for &n in g
        .snapshots
        .iter()
        .filter(|n| !kept.contains(n) && **n < newest)
    {
        let p = snapshot_path(out, n);
        std::fs::remove_file(&p)?;
        deleted.push(p);
    }
    // What the fallback snapshot covers is needed by neither kept snapshot.
    let Some(&fallback) = kept.get(1) else {
        return Ok(deleted);
    };
    for &n in g.journals.iter().filter(|&&n| n <= fallback) {
        let p = archive_path(out, n);
        if older_than(&p, keep) {
            std::fs::remove_file(&p)?;
            deleted.push(p);
        }
    }
    Ok(deleted)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_snapshot_comes_back_only_whole_and_under_its_key() {
        let dir = tempfile::tempdir().unwrap();
        let state = b"the state".to_vec();
        let p = write(dir.path(), 3, 77, &state).unwrap();
        assert_eq!(read(dir.path(), 3, 77).unwrap(), state);
        assert_eq!(read(dir.path(), 3, 78), Err(Unusable::OtherAnalysis));
        let mut bytes = std::fs::read(&p).unwrap();
        let last = bytes.len() - 1;
        bytes[last] ^= 1;
        std::fs::write(&p, &bytes).unwrap();
        assert!(matches!(read(dir.path(), 3, 77), Err(Unusable::Damaged(_))));
        std::fs::write(&p, &bytes[..20]).unwrap();
        assert!(matches!(read(dir.path(), 3, 77), Err(Unusable::Damaged(_))));
    }

    #[test]
    fn pruning_keeps_two_snapshots_and_what_they_need() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path();
        for n in 1..=4 {
            write(out, n, 1, b"s").unwrap();
            std::fs::write(archive_path(out, n), b"j").unwrap();
        }
        std::fs::write(out.join("snapshot.00000005.bin.tmp"), b"half").unwrap();
        // Kept for a day: only the snapshots go.
        prune(out, 4, Duration::from_secs(86_400)).unwrap();
        let g = list(out).unwrap();
        assert_eq!(g.snapshots, vec![3, 4]);
        assert_eq!(g.journals, vec![1, 2, 3, 4]);
        assert!(!out.join("snapshot.00000005.bin.tmp").exists());
        // Kept no time: the journals up to the fallback snapshot's go too.
        prune(out, 4, Duration::ZERO).unwrap();
        let g = list(out).unwrap();
        assert_eq!(g.journals, vec![4]);
        assert_eq!(g.last(), 4);
    }
}
