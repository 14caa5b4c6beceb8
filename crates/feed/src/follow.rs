//! Following a JSON Lines log a daemon appends to and rotates (`haulmon serve`'s alerts.jsonl and
//! incidents.jsonl): from where it stood when the follower began, across rotations, whole lines only,
//! and from the start again when the file was written anew or replaced (crate::fingerprint).

use std::path::{Path, PathBuf};

use haulmon_engine::sink::rotated::RotatedLog;

use crate::fingerprint::Fingerprint;

/// A JSON Lines log a folder watcher follows from where it stood when it began, across a daemon's
/// rotations: what is in it already is history; what arrives after is news.
pub(crate) struct Follow {
    log: RotatedLog,
    /// (part, offset) read so far.
    at: (u64, u64),
    /// Lines before `at.1` in part `at.0`, so that news names its line numbers (counted only where
    /// asked: incidents.jsonl, whose refused lines are logged by number).
    lines: Option<u64>,
    /// What was read of part `at.0`: a file written anew in place or moved over it (a replay run
    /// again into the folder) is read from its start, not from the old offset (found from outside:
    /// the stream carried half a line, and missed the alerts before the old offset).
    print: Fingerprint,
}

/// The whole lines one part of a followed log gained: its file, the number of the first (from 1) when
/// counted, and the lines (blank ones too, so that the numbers hold).
pub(crate) struct News {
    pub(crate) file: PathBuf,
    pub(crate) first_line: u64,
    pub(crate) lines: Vec<Vec<u8>>,
}

impl Follow {
    /// From the end of the log as it is now; `count_lines` to number the lines that follow.
    pub(crate) fn from_end(path: &Path, count_lines: bool) -> Follow {
        let log = RotatedLog::at(path);
        let end = complete_len(path);
        let lines = count_lines.then(|| lines_before(path, end));
        let at = (log.active_number().unwrap_or(1), end);
        let print = haulmon_engine::durable::open_regular(path)
            .map(|mut f| Fingerprint::take(&mut f, end))
            .unwrap_or_default();
        Follow {
            log,
            at,
            lines,
            print,
        }
    }

    /// The whole lines appended since the last look, by part.
    pub(crate) fn news(&mut self) -> Vec<News> {
        let mut news = Vec::new();
        for part in self.log.parts_from(self.at.0).unwrap_or_default() {
            let (mut offset, mut before) = if part.number == self.at.0 {
                (self.at.1, self.lines)
            } else {
                (0, self.lines.map(|_| 0))
            };
            let Ok(Some(mut file)) = self.log.open_part(part.number, part.active) else {
                continue;
            };
            let anew =
                part.number == self.at.0 && offset > 0 && !self.print.holds(&mut file, offset);
            if anew {
                offset = 0;
                before = before.map(|_| 0);
            }
            if let Ok((bytes, fresh)) = read_from(&mut file, &mut offset) {
                if fresh {
                    before = before.map(|_| 0);
                }
                let mut lines: Vec<Vec<u8>> =
                    bytes.split(|&b| b == b'\n').map(<[u8]>::to_vec).collect();
                lines.pop(); // after the last newline
                let first_line = before.unwrap_or(0) + 1;
                before = before.map(|n| n + lines.len() as u64);
                if !lines.is_empty() {
                    news.push(News {
                        file: part.path.clone(),
                        first_line,
                        lines,
                    });
                }
            }
            if (part.number, offset) != self.at {
                self.print = Fingerprint::take(&mut file, offset);
            }
            self.at = (part.number, offset);
            self.lines = before;
        }
        news
    }
}

/// The lines of `path` before byte `end` (its newlines), read a block at a time.
fn lines_before(path: &Path, end: u64) -> u64 {
    use std::io::Read;
    let Ok(f) = haulmon_engine::durable::open_regular(path) else {
        return 0;
    };
    let (mut r, mut buf, mut n) = (f.take(end), vec![0u8; 64 << 10], 0u64);
    loop {
        match r.read(&mut buf) {
            Ok(0) | Err(_) => return n,
            Ok(k) => n += buf[..k].iter().filter(|&&b| b == b'\n').count() as u64,
        }
    }
}

/// The length of `path` up to its last newline: a line a writer has not finished is not history, it is
/// read whole once it is (0 when the file is not there; its length when no newline ends its last 64 KiB).
fn complete_len(path: &Path) -> u64 {
    use std::io::{Read, Seek};
    let Ok(mut f) = haulmon_engine::durable::open_regular(path) else {
        return 0;
    };
    let len = f.metadata().map_or(0, |m| m.len());
    let from = len.saturating_sub(64 << 10);
    let mut tail = Vec::new();
    if f.seek(std::io::SeekFrom::Start(from)).is_err() || f.read_to_end(&mut tail).is_err() {
        return len;
    }
    match tail.iter().rposition(|&b| b == b'\n') {
        Some(i) => from + i as u64 + 1,
        None if from == 0 => 0,
        None => len,
    }
}

/// Whole lines appended to `f` after `offset`, and whether the file is a new one (shorter than
/// `offset`: read from its start); moves `offset` past them.
fn read_from(f: &mut std::fs::File, offset: &mut u64) -> std::io::Result<(Vec<u8>, bool)> {
    use std::io::{Read, Seek};
    let len = f.metadata()?.len();
    let fresh = len < *offset;
    if fresh {
        *offset = 0;
    }
    f.seek(std::io::SeekFrom::Start(*offset))?;
    let mut buf = Vec::new();
    f.take(len - *offset).read_to_end(&mut buf)?;
    let complete = buf.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
    *offset += complete as u64;
    buf.truncate(complete);
    Ok((buf, fresh))
}
