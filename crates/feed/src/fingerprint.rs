//! What a follower of a growing file read of it, to see that the file was written anew in place or
//! replaced (a replay run again into the folder `haulmon serve` follows, a file moved over it): its
//! first bytes and the bytes just before where the follower stands. A file that still holds both, and
//! is at least as long, is the one the follower was reading; any other is read again from its start.
//! A rewrite that keeps both and changes only bytes between them is not seen (a known limit, said in
//! docs/FEED.md).

use std::fs::File;
use std::io::{Read, Seek, SeekFrom};

/// Bytes compared at the start of the file and before the offset.
const PRINT: usize = 4096;

#[derive(Debug, Clone, Default, PartialEq)]
pub(crate) struct Fingerprint {
    head: Vec<u8>,
    before: Vec<u8>,
}

impl Fingerprint {
    /// What `file` holds at its start and up to `offset`.
    pub(crate) fn take(file: &mut File, offset: u64) -> Fingerprint {
        let from = offset.saturating_sub(PRINT as u64);
        Fingerprint {
            head: bytes_at(file, 0, PRINT.min(offset as usize)),
            before: bytes_at(file, from, (offset - from) as usize),
        }
    }

    /// Whether `file` is still the file this was taken of, read up to `offset`.
    pub(crate) fn holds(&self, file: &mut File, offset: u64) -> bool {
        if file.metadata().map_or(0, |m| m.len()) < offset {
            return false;
        }
        let from = offset.saturating_sub(self.before.len() as u64);
        bytes_at(file, 0, self.head.len()) == self.head
            && bytes_at(file, from, self.before.len()) == self.before
    }
}

/// `n` bytes of `f` from `at` (fewer at its end).
fn bytes_at(f: &mut File, at: u64, n: usize) -> Vec<u8> {
    let mut buf = vec![0u8; n];
    if f.seek(SeekFrom::Start(at)).is_err() {
        return Vec::new();
    }
    let mut got = 0;
    while got < n {
        match f.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(k) => got += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(_) => break,
        }
    }
    buf.truncate(got);
    buf
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    #[test]
    fn a_file_grown_is_the_same_and_one_written_anew_or_replaced_is_not() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f.jsonl");
        let line = |k: usize| format!("{{\"line\":{k},\"pad\":\"{}\"}}\n", "x".repeat(k % 50));
        let text: String = (0..500).map(line).collect();
        std::fs::write(&path, &text).unwrap();
        let offset = text.len() as u64;
        let print = Fingerprint::take(&mut File::open(&path).unwrap(), offset);
        // Grown: the same file.
        std::fs::OpenOptions::new()
            .append(true)
            .open(&path)
            .unwrap()
            .write_all(b"{}\n")
            .unwrap();
        assert!(print.holds(&mut File::open(&path).unwrap(), offset));
        // Written anew with the same start, longer: its end before the offset differs.
        let anew: String = (0..400)
            .map(line)
            .chain((0..300).map(|k| line(k + 7)))
            .collect();
        std::fs::write(&path, &anew).unwrap();
        assert!(!print.holds(&mut File::open(&path).unwrap(), offset));
        // Written anew shorter.
        std::fs::write(&path, "{}\n").unwrap();
        assert!(!print.holds(&mut File::open(&path).unwrap(), offset));
        // Another file of the same size with another start.
        std::fs::write(&path, text.replacen("\"line\":0", "\"line\":9", 1)).unwrap();
        assert!(!print.holds(&mut File::open(&path).unwrap(), offset));
    }
}
