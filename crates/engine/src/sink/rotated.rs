//! A log the live daemon rotates: alerts.jsonl, rejected.csv and ingest_gaps.jsonl.
//!
//! The active file keeps its plain name (`alerts.jsonl`), so a replay folder and a daemon folder look the
//! same to a reader that knows nothing of rotation. A rotation renames it to the next numbered part
//! (`alerts.00000003.jsonl`); the parts in number order, then the active file, are the whole log. The
//! active file already counts as the part it will become (one past the last rotated), so a position
//! (part, byte offset) stays valid across its rotation: the rename moves no byte. Parts are deleted only
//! as a whole and only from the old end, by age ([`RotatedLog::prune`]).

use std::fs::File;
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

/// A place in a rotated log: the part and the byte offset in it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord)]
pub struct LogPosition {
    pub part: u64,
    pub offset: u64,
}

/// When the daemon rotates a log: the active file is past `max_bytes`, or a new UTC day began since it
/// was opened. A file with nothing in it (or only a header) is left as it is.
#[derive(Debug, Clone, Copy)]
pub struct Rotation {
    pub max_bytes: u64,
    pub new_day: bool,
}

impl Rotation {
    /// Whether an active file of `len` bytes, of which `empty_len` are a header, is due.
    pub fn due(&self, len: u64, empty_len: u64) -> bool {
        len > empty_len && (self.new_day || len >= self.max_bytes)
    }
}

/// One file of the log, in order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Part {
    pub number: u64,
    pub path: PathBuf,
    /// The active file (the one written to), always the last.
    pub active: bool,
}

/// The files of one rotated log in a folder: `stem.ext` and its parts `stem.NNNNNNNN.ext`.
#[derive(Debug, Clone)]
pub struct RotatedLog {
    dir: PathBuf,
    stem: String,
    ext: String,
}

impl RotatedLog {
    /// The log whose active file is `path` (`out/alerts.jsonl`).
    pub fn at(path: &Path) -> RotatedLog {
        let dir = match path.parent() {
            Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let name = path
            .file_name()
            .map_or(String::new(), |n| n.to_string_lossy().into_owned());
        let (stem, ext) = name.split_once('.').unwrap_or((&name, ""));
        RotatedLog {
            dir,
            stem: stem.to_string(),
            ext: ext.to_string(),
        }
    }

    pub fn active_path(&self) -> PathBuf {
        self.dir.join(format!("{}.{}", self.stem, self.ext))
    }

    pub fn part_path(&self, number: u64) -> PathBuf {
        self.dir
            .join(format!("{}.{number:08}.{}", self.stem, self.ext))
    }

    /// The number of a rotated part's file name, if `name` is one of this log's.
    fn number_of(&self, name: &str) -> Option<u64> {
        let digits = name
            .strip_prefix(&self.stem)?
            .strip_prefix('.')?
            .strip_suffix(&self.ext)?
            .strip_suffix('.')?;
        (digits.len() == 8 && digits.bytes().all(|b| b.is_ascii_digit()))
            .then(|| digits.parse().ok())
            .flatten()
    }

    /// The rotated parts' numbers, ascending.
    fn rotated_numbers(&self) -> std::io::Result<Vec<u64>> {
        let mut numbers = Vec::new();
        let entries = match std::fs::read_dir(&self.dir) {
            Ok(e) => e,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(numbers),
            Err(e) => return Err(e),
        };
        for entry in entries {
            let name = entry?.file_name();
            if let Some(n) = self.number_of(&name.to_string_lossy()) {
                numbers.push(n);
            }
        }
        numbers.sort_unstable();
        Ok(numbers)
    }

    /// The number the active file has: one past the last rotated part (1 when none is).
    pub fn active_number(&self) -> std::io::Result<u64> {
        Ok(self.rotated_numbers()?.last().map_or(1, |n| n + 1))
    }

    /// Every file of the log in order, the active one last (listed even when it does not exist yet).
    pub fn parts(&self) -> std::io::Result<Vec<Part>> {
        let numbers = self.rotated_numbers()?;
        let active = numbers.last().map_or(1, |n| n + 1);
        let mut parts: Vec<Part> = numbers
            .into_iter()
            .map(|number| Part {
                number,
                path: self.part_path(number),
                active: false,
            })
            .collect();
        parts.push(Part {
            number: active,
            path: self.active_path(),
            active: true,
        });
        Ok(parts)
    }

    /// The parts from `from` on (all when `from` is before the first kept part), the active one last.
    pub fn parts_from(&self, from: u64) -> std::io::Result<Vec<Part>> {
        let mut parts = self.parts()?;
        parts.retain(|p| p.number >= from);
        Ok(parts)
    }

    /// Open part `number` to read it; `active` when a listing had it as the active file. A rotation
    /// between the listing and the open renames the active file to the part's own name, which is then
    /// what is opened. None when it does not exist (deleted, or nothing written yet).
    pub fn open_part(&self, number: u64, active: bool) -> std::io::Result<Option<File>> {
        let open = |path: &Path| match crate::durable::open_regular(path) {
            Ok(f) => Ok(Some(f)),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(e),
        };
        let rotated = self.part_path(number);
        if let Some(f) = open(&rotated)? {
            return Ok(Some(f));
        }
        if !active {
            return Ok(None);
        }
        let file = open(&self.active_path())?;
        // Rotated since the listing: the handle may be the new file; the part is under its own name.
        Ok(match open(&rotated)? {
            Some(f) => Some(f),
            None => file,
        })
    }

    /// Rename the active file to the next part and sync the folder; returns that part's number. The
    /// writer must have flushed and closed (or reopen right after): the caller opens a new active file.
    pub fn rotate(&self) -> std::io::Result<u64> {
        let number = self.active_number()?;
        let to = self.part_path(number);
        std::fs::rename(self.active_path(), &to)?;
        crate::durable::sync_dir(&to)?;
        Ok(number)
    }

    /// Delete the rotated parts last written more than `keep` ago, oldest first, stopping at the first
    /// younger one (the log never gets a hole). The active file and the newest rotated part are never
    /// deleted: the newest part's number is what numbers the next ones.
    pub fn prune(&self, keep: Duration) -> std::io::Result<Vec<PathBuf>> {
        let mut deleted = Vec::new();
        let now = SystemTime::now();
        let mut numbers = self.rotated_numbers()?;
        numbers.pop();
        for n in numbers {
            let path = self.part_path(n);
            let modified = std::fs::metadata(&path)?.modified()?;
            if now.duration_since(modified).unwrap_or_default() <= keep {
                break;
            }
            std::fs::remove_file(&path)?;
            deleted.push(path);
        }
        Ok(deleted)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parts_are_numbered_in_order_and_the_active_file_is_the_next() {
        let dir = tempfile::tempdir().unwrap();
        let log = RotatedLog::at(&dir.path().join("alerts.jsonl"));
        assert_eq!(log.active_number().unwrap(), 1);
        std::fs::write(log.active_path(), "a\n").unwrap();
        assert_eq!(log.rotate().unwrap(), 1);
        std::fs::write(log.active_path(), "b\n").unwrap();
        assert_eq!(log.rotate().unwrap(), 2);
        std::fs::write(log.active_path(), "c\n").unwrap();
        // Names that only look alike are not parts.
        for other in [
            "alerts.1.jsonl",
            "alerts.00000009.csv",
            "alerts.0000000x.jsonl",
        ] {
            std::fs::write(dir.path().join(other), "").unwrap();
        }
        let parts = log.parts().unwrap();
        let text: Vec<String> = parts
            .iter()
            .map(|p| std::fs::read_to_string(&p.path).unwrap())
            .collect();
        assert_eq!(text, ["a\n", "b\n", "c\n"]);
        assert_eq!(
            parts
                .iter()
                .map(|p| (p.number, p.active))
                .collect::<Vec<_>>(),
            [(1, false), (2, false), (3, true)]
        );
        assert_eq!(log.parts_from(2).unwrap().len(), 2);
        assert_eq!(
            log.part_path(2).file_name().unwrap(),
            "alerts.00000002.jsonl"
        );
    }

    #[test]
    fn pruning_deletes_old_parts_from_the_old_end_only() {
        let dir = tempfile::tempdir().unwrap();
        let log = RotatedLog::at(&dir.path().join("rejected.csv"));
        for _ in 0..4 {
            std::fs::write(log.active_path(), "x\n").unwrap();
            log.rotate().unwrap();
        }
        std::fs::write(log.active_path(), "x\n").unwrap();
        let old = SystemTime::now() - Duration::from_secs(10 * 86_400);
        for n in [1, 3, 4] {
            let f = std::fs::File::options()
                .write(true)
                .open(log.part_path(n))
                .unwrap();
            f.set_modified(old).unwrap();
        }
        let deleted = log.prune(Duration::from_secs(86_400)).unwrap();
        // Part 3 is old too, but part 2 before it is young: no hole in the log. Part 4, the newest,
        // numbers the next ones.
        assert_eq!(deleted, [log.part_path(1)]);
        assert_eq!(log.parts().unwrap().len(), 4);
        assert_eq!(log.active_number().unwrap(), 5);
        std::fs::File::options()
            .write(true)
            .open(log.part_path(2))
            .unwrap()
            .set_modified(old)
            .unwrap();
        let deleted = log.prune(Duration::from_secs(86_400)).unwrap();
        assert_eq!(deleted, [log.part_path(2), log.part_path(3)]);
        assert_eq!(log.active_number().unwrap(), 5);
    }
}
