//! The calibration cache: the results of the fixed model runs the segment analysis needs (the roughness
//! calibration's multibody rides, the finite-element surrogate tables, the unit strains), kept on disk so
//! that the next replay or daemon start reads them instead of running the models again.
//!
//! An entry is one file, `{kind}-{key}.bin`. The key is a SHA-256 over the kind, every input the result
//! depends on (as JSON, where each f64 prints exactly) and [`model_version`] (a hash of the model sources
//! and Cargo.lock made at build time), so a changed input or model is another key and an old entry is simply
//! never read again. The file holds a magic line, the number of values, the values as little-endian f64
//! bits (they come back bit for bit, so a warm run writes what a cold one writes) and a SHA-256 over the
//! key and everything before it: a torn, truncated or foreign file fails the check and is rebuilt. Entries
//! are written to a temporary file of their own, fsynced and renamed, so builders running side by side (a
//! replay beside the daemon, parallel tests) never see half an entry. Deleting the folder is always safe.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use serde::Serialize;
use sha2::{Digest, Sha256};

const MAGIC: &[u8; 8] = b"HMCAL01\n";
const DIGEST: usize = 32;

/// The version of the model code in every key: SHA-256 of the sources the cached results are computed by
/// (build.rs lists them).
pub fn model_version() -> &'static str {
    env!("HAULMON_MODEL_SOURCES_SHA256")
}

/// A result that can be cached: a flat list of f64 values and back.
pub trait Cached: Sized {
    /// The file name's prefix, and part of the key.
    const KIND: &'static str;
    fn to_values(&self) -> Vec<f64>;
    /// None when the values cannot be this result (then the entry is rebuilt).
    fn from_values(values: &[f64]) -> Option<Self>;
}

/// Where calibrations are cached; `off` builds every time.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct CalibrationCache {
    dir: Option<PathBuf>,
}

/// Why an entry on disk was not used (anything but "not there" is logged, and the entry rebuilt).
#[derive(Debug, thiserror::Error)]
enum EntryError {
    #[error("{0}")]
    Io(#[from] std::io::Error),
    #[error("not a calibration cache entry (bad magic)")]
    Magic,
    #[error("larger than any calibration cache entry")]
    TooLarge,
    #[error("truncated or of the wrong length")]
    Length,
    #[error("its checksum does not match (torn or altered)")]
    Checksum,
    #[error("its values do not fit a {0} result")]
    Shape(&'static str),
}

impl CalibrationCache {
    /// No cache: every calibration is built.
    pub fn off() -> CalibrationCache {
        CalibrationCache { dir: None }
    }

    /// Entries in `dir` (created when the first is written).
    pub fn at(dir: impl Into<PathBuf>) -> CalibrationCache {
        CalibrationCache {
            dir: Some(dir.into()),
        }
    }

    /// The cache `[calibration_cache]` asks for: its `dir`, or where it is empty `daemon_dir` (the
    /// daemon's folder) joined with `calibrations`, else the user's cache folder; off when disabled or
    /// when there is no folder to use.
    pub fn from_config(
        config: &haulmon_core::config::CalibrationCacheConfig,
        daemon_dir: Option<&Path>,
    ) -> CalibrationCache {
        if !config.enabled {
            return CalibrationCache::off();
        }
        if !config.dir.is_empty() {
            return CalibrationCache::at(&config.dir);
        }
        if let Some(out) = daemon_dir {
            return CalibrationCache::at(out.join("calibrations"));
        }
        let nonempty = |name: &str| std::env::var_os(name).filter(|v| !v.is_empty());
        match nonempty("XDG_CACHE_HOME")
            .map(PathBuf::from)
            .or_else(|| nonempty("HOME").map(|h| PathBuf::from(h).join(".cache")))
        {
            Some(base) => CalibrationCache::at(base.join("haulmon").join("calibrations")),
            None => CalibrationCache::off(),
        }
    }

    pub fn dir(&self) -> Option<&Path> {
        self.dir.as_deref()
    }

    /// The entry's file for these inputs (None when off).
    pub fn entry_path<T: Cached>(&self, inputs: &impl Serialize) -> Option<PathBuf> {
        let dir = self.dir.as_ref()?;
        Some(entry_file::<T>(dir, &key::<T>(inputs)))
    }

    /// The result for `inputs`: read from the cache, or built by `build` and stored. A cache that cannot
    /// be read or written costs only the build (it is logged); an entry that fails its checks is rebuilt
    /// and replaced.
    pub fn get_or_build<T: Cached, E>(
        &self,
        inputs: &impl Serialize,
        build: impl FnOnce() -> Result<T, E>,
    ) -> Result<T, E> {
        let Some(dir) = &self.dir else {
            return build();
        };
        let key = key::<T>(inputs);
        let path = entry_file::<T>(dir, &key);
        match read_entry::<T>(&path, &key) {
            Ok(found) => {
                tracing::debug!(entry = %path.display(), "calibration read from the cache");
                return Ok(found);
            }
            Err(EntryError::Io(e)) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(why) => tracing::warn!(
                entry = %path.display(),
                "calibration cache entry not used, built again: {why}"
            ),
        }
        let built = build()?;
        match write_entry(&path, &key, &built.to_values()) {
            Ok(()) => tracing::debug!(entry = %path.display(), "calibration built and cached"),
            Err(e) => tracing::warn!(
                entry = %path.display(),
                "calibration built but not cached: {e}"
            ),
        }
        Ok(built)
    }
}

/// SHA-256 over the kind, the model version and the inputs' JSON.
fn key<T: Cached>(inputs: &impl Serialize) -> [u8; DIGEST] {
    let mut h = Sha256::new();
    for part in [
        T::KIND.as_bytes(),
        model_version().as_bytes(),
        serde_json::to_string(inputs)
            .expect("calibration inputs serialise")
            .as_bytes(),
    ] {
        h.update(part);
        h.update([0]);
    }
    h.finalize().into()
}

/// `{kind}-{first 16 bytes of the key, hex}.bin` in `dir`.
fn entry_file<T: Cached>(dir: &Path, key: &[u8; DIGEST]) -> PathBuf {
    dir.join(format!("{}-{}.bin", T::KIND, hex(&key[..16])))
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn checksum(key: &[u8; DIGEST], body: &[u8]) -> [u8; DIGEST] {
    let mut h = Sha256::new();
    h.update(key);
    h.update(body);
    h.finalize().into()
}

fn encode(key: &[u8; DIGEST], values: &[f64]) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(MAGIC.len() + 8 + values.len() * 8 + DIGEST);
    bytes.extend_from_slice(MAGIC);
    bytes.extend_from_slice(&(values.len() as u64).to_le_bytes());
    for v in values {
        bytes.extend_from_slice(&v.to_bits().to_le_bytes());
    }
    let sum = checksum(key, &bytes);
    bytes.extend_from_slice(&sum);
    bytes
}

fn decode(key: &[u8; DIGEST], bytes: &[u8]) -> Result<Vec<f64>, EntryError> {
    if bytes.len() < MAGIC.len() + 8 + DIGEST {
        return Err(if bytes.starts_with(MAGIC) || MAGIC.starts_with(bytes) {
            EntryError::Length
        } else {
            EntryError::Magic
        });
    }
    if &bytes[..MAGIC.len()] != MAGIC {
        return Err(EntryError::Magic);
    }
    let (body, sum) = bytes.split_at(bytes.len() - DIGEST);
    let count = u64::from_le_bytes(body[MAGIC.len()..MAGIC.len() + 8].try_into().expect("8"));
    let values = &body[MAGIC.len() + 8..];
    if count.checked_mul(8) != Some(values.len() as u64) {
        return Err(EntryError::Length);
    }
    if checksum(key, body) != sum {
        return Err(EntryError::Checksum);
    }
    Ok(values
        .chunks_exact(8)
        .map(|b| f64::from_bits(u64::from_le_bytes(b.try_into().expect("8"))))
        .collect())
}

/// The most bytes an entry is read to: the largest calibration (an FE table) is some megabytes.
const MAX_ENTRY_BYTES: u64 = 64 << 20;

fn read_entry<T: Cached>(path: &Path, key: &[u8; DIGEST]) -> Result<T, EntryError> {
    use std::io::Read as _;
    let mut bytes = Vec::new();
    crate::durable::open_regular(path)?
        .take(MAX_ENTRY_BYTES + 1)
        .read_to_end(&mut bytes)?;
    if bytes.len() as u64 > MAX_ENTRY_BYTES {
        return Err(EntryError::TooLarge);
    }
    let values = decode(key, &bytes)?;
    T::from_values(&values).ok_or(EntryError::Shape(T::KIND))
}

/// Write through a temporary file of this writer's own (pid and a counter: two processes or threads
/// building the same entry never share one), fsync, rename, fsync of the folder.
fn write_entry(path: &Path, key: &[u8; DIGEST], values: &[f64]) -> std::io::Result<()> {
    use std::io::Write as _;
    static NEXT: AtomicU64 = AtomicU64::new(0);
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(format!(
        ".tmp.{}.{}",
        std::process::id(),
        NEXT.fetch_add(1, Ordering::Relaxed)
    ));
    let tmp = PathBuf::from(tmp);
    let written = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(&encode(key, values))?;
        f.sync_all()?;
        drop(f);
        std::fs::rename(&tmp, path)?;
        crate::durable::sync_dir(path)
    })();
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::cell::Cell;

    #[derive(Debug, PartialEq)]
    struct Pair(f64, f64);

    impl Cached for Pair {
        const KIND: &'static str = "pair";
        fn to_values(&self) -> Vec<f64> {
            vec![self.0, self.1]
        }
        fn from_values(v: &[f64]) -> Option<Pair> {
            match v {
                [a, b] => Some(Pair(*a, *b)),
                _ => None,
            }
        }
    }

    /// Builds `Pair(x, -0.0)` and counts the builds.
    fn get(cache: &CalibrationCache, x: f64, builds: &Cell<u32>) -> Pair {
        cache
            .get_or_build::<Pair, ()>(&("input", x), || {
                builds.set(builds.get() + 1);
                Ok(Pair(x, -0.0))
            })
            .unwrap()
    }

    #[test]
    fn a_second_lookup_reads_the_entry_bit_for_bit_and_other_inputs_build_again() {
        let dir = tempfile::tempdir().unwrap();
        let cache = CalibrationCache::at(dir.path().join("cal"));
        let builds = Cell::new(0);
        let x = 0.1 + 0.2;
        let first = get(&cache, x, &builds);
        let second = get(&cache, x, &builds);
        assert_eq!(builds.get(), 1, "the second lookup reads the entry");
        assert_eq!(first.0.to_bits(), second.0.to_bits());
        assert_eq!(second.1.to_bits(), (-0.0f64).to_bits());
        get(&cache, x + f64::EPSILON, &builds);
        assert_eq!(builds.get(), 2, "one ulp more is another key");
        let entries = std::fs::read_dir(dir.path().join("cal")).unwrap().count();
        assert_eq!(entries, 2, "two entries and no temporary files left");
    }

    #[test]
    fn a_corrupt_truncated_or_foreign_entry_is_rebuilt_and_replaced() {
        let dir = tempfile::tempdir().unwrap();
        let cache = CalibrationCache::at(dir.path());
        let builds = Cell::new(0);
        get(&cache, 2.5, &builds);
        let path = cache.entry_path::<Pair>(&("input", 2.5)).unwrap();
        let good = std::fs::read(&path).unwrap();
        let mut flipped = good.clone();
        flipped[MAGIC.len() + 9] ^= 0x40;
        let other_key = encode(&[7; DIGEST], &[2.5, -0.0]);
        let three = encode(&key::<Pair>(&("input", 2.5)), &[2.5, 0.0, 1.0]);
        for (n, bad) in [
            flipped,
            good[..good.len() - 1].to_vec(),
            good[..5].to_vec(),
            b"not an entry at all, longer than the header and the digest together".to_vec(),
            other_key,
            three,
            Vec::new(),
        ]
        .into_iter()
        .enumerate()
        {
            std::fs::write(&path, bad).unwrap();
            assert_eq!(get(&cache, 2.5, &builds), Pair(2.5, -0.0), "case {n}");
            assert_eq!(builds.get(), 2 + n as u32, "case {n} is rebuilt");
            assert_eq!(std::fs::read(&path).unwrap(), good, "case {n} is replaced");
        }
    }

    #[test]
    fn an_unwritable_cache_only_costs_the_build_and_off_never_touches_disk() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("a-file");
        std::fs::write(&file, b"x").unwrap();
        // The cache folder would be under a plain file: nothing can be written.
        let cache = CalibrationCache::at(file.join("cal"));
        let builds = Cell::new(0);
        assert_eq!(get(&cache, 1.0, &builds), Pair(1.0, -0.0));
        assert_eq!(get(&cache, 1.0, &builds), Pair(1.0, -0.0));
        assert_eq!(builds.get(), 2);
        let off = CalibrationCache::off();
        assert_eq!(off.entry_path::<Pair>(&1.0), None);
        assert_eq!(get(&off, 1.0, &builds), Pair(1.0, -0.0));
        assert_eq!(builds.get(), 3);
    }

    #[test]
    fn a_failed_build_is_not_cached() {
        let dir = tempfile::tempdir().unwrap();
        let cache = CalibrationCache::at(dir.path());
        let r = cache.get_or_build::<Pair, &str>(&1, || Err("no"));
        assert_eq!(r, Err("no"));
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    }

    #[test]
    fn the_config_picks_the_folder() {
        use haulmon_core::config::CalibrationCacheConfig as C;
        let on = |dir: &str| C {
            enabled: true,
            dir: dir.into(),
        };
        let daemon = Path::new("/var/lib/haulmon");
        assert_eq!(
            CalibrationCache::from_config(&on(""), Some(daemon)).dir(),
            Some(Path::new("/var/lib/haulmon/calibrations"))
        );
        assert_eq!(
            CalibrationCache::from_config(&on("/srv/cal"), Some(daemon)).dir(),
            Some(Path::new("/srv/cal"))
        );
        let off = C {
            enabled: false,
            ..on("/srv/cal")
        };
        assert_eq!(
            CalibrationCache::from_config(&off, Some(daemon)).dir(),
            None
        );
        assert_eq!(model_version().len(), 64);
    }
}
