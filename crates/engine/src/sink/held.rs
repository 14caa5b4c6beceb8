//! An appended text file whose records wait in memory until the file takes them: the writer under
//! alerts.jsonl, rejected.csv and the daemon's ingest_gaps.jsonl.
//!
//! A `BufWriter` cannot be retried after a failed write: a record cut by a full disk in the middle of
//! its serialisation leaves its head in the buffer and loses its tail, and the retry then writes half a
//! line. Here a record is put whole into the held bytes first (which cannot fail), and a flush hands the
//! file as much of them as it takes, keeping the rest, in order, for the next flush. So on a full disk
//! nothing is lost or torn, only late; and once space returns, the file holds exactly what it would have
//! held (docs/LIVE.md, "A full disk"). The daemon bounds what is held by taking no batch while anything
//! is (its files are blocked), so the memory stays that of one batch's records.

use std::fs::File;
use std::io::Write;

/// Held bytes past this are handed to the file at the next record (as a `BufWriter`'s buffer would be).
const HAND_OVER_BYTES: usize = 64 * 1024;

pub struct HeldFile {
    file: File,
    held: Vec<u8>,
    /// The error of the last flush that could not hand everything over (cleared by one that does).
    failed: Option<std::io::Error>,
}

impl HeldFile {
    pub fn new(file: File) -> HeldFile {
        HeldFile {
            file,
            held: Vec::with_capacity(HAND_OVER_BYTES),
            failed: None,
        }
    }

    /// Where the next record goes: whole, before [`HeldFile::record_done`].
    pub fn buffer(&mut self) -> &mut Vec<u8> {
        &mut self.held
    }

    /// A record was put in [`HeldFile::buffer`]: hand what is held to the file once it is large. A
    /// failure to do so is kept for the next [`HeldFile::flush`] to report; nothing is lost.
    pub fn record_done(&mut self) {
        if self.held.len() >= HAND_OVER_BYTES && self.failed.is_none() {
            let _ = self.flush();
        }
    }

    /// Hand everything held to the file. On an error (a full disk), what the file took is gone from
    /// memory and the rest stays held for the next try.
    pub fn flush(&mut self) -> std::io::Result<()> {
        let mut taken = 0;
        let result = loop {
            if taken == self.held.len() {
                break Ok(());
            }
            match self.file.write(&self.held[taken..]) {
                Ok(0) => break Err(std::io::ErrorKind::WriteZero.into()),
                Ok(n) => taken += n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => break Err(e),
            }
        };
        self.held.drain(..taken);
        match result {
            Ok(()) => {
                self.failed = None;
                Ok(())
            }
            Err(e) => {
                let report = std::io::Error::new(e.kind(), e.to_string());
                self.failed = Some(e);
                Err(report)
            }
        }
    }

    /// Flush, then make the file durable.
    pub fn sync(&mut self) -> std::io::Result<()> {
        self.flush()?;
        crate::durable::sync_file(&self.file, true)
    }

    /// Bytes still held (not yet in the file).
    pub fn held_bytes(&self) -> usize {
        self.held.len()
    }

    /// The file, for a hint or its length (what is held is not in it).
    pub fn file(&self) -> &File {
        &self.file
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A write that fails part-way keeps the rest in order, and the next flush completes the file exactly:
    /// on a real full filesystem the tests of docs/LIVE.md check the same end to end; here /dev/full
    /// fails every write, and a file reopened on a regular path takes them again.
    #[test]
    fn a_failed_flush_keeps_every_byte_in_order_for_the_next() {
        let Ok(full) = std::fs::OpenOptions::new().write(true).open("/dev/full") else {
            return; // not Linux
        };
        let mut w = HeldFile::new(full);
        for i in 0..5_000 {
            writeln!(w.buffer(), "record {i}").unwrap();
            w.record_done();
        }
        assert!(w.flush().is_err(), "/dev/full takes nothing");
        let held = w.held_bytes();
        let expected: String = (0..5_000).map(|i| format!("record {i}\n")).collect();
        assert_eq!(held, expected.len(), "nothing lost");
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f");
        w.file = File::create(&path).unwrap();
        w.flush().unwrap();
        assert_eq!(w.held_bytes(), 0);
        assert_eq!(std::fs::read_to_string(&path).unwrap(), expected);
    }
}
