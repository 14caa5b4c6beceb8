//! rejected.csv: every rejected row with its file, line and reason, so nothing read is lost.
//!
//! Written by hand rather than through the csv crate's writer: its quoting re-scans the rest of a field
//! for every output chunk, which made a multi-megabyte rejected row quadratic (20 MB took 2.1 s, 5 MB
//! 0.19 s). The format is the same: comma-separated, `\n`-terminated, a field quoted (quotes doubled)
//! only when it holds a comma, a quote or a line break.

use std::fs::File;
use std::io::Write;
use std::path::Path;

use haulmon_ingest::RejectedRow;

use super::held::HeldFile;
use super::rotated::{RotatedLog, Rotation};

const HEADER: [&str; 5] = ["file", "line", "reason_code", "reason", "raw"];

/// Bytes of the header line: a file of this length holds no row.
pub fn header_len() -> u64 {
    HEADER.iter().map(|f| f.len() as u64 + 1).sum()
}

/// rejected.csv. Rows wait in memory until the file takes them ([`HeldFile`]): a full disk delays them,
/// whole and in order, and loses none.
pub struct RejectedWriter {
    out: HeldFile,
}

impl RejectedWriter {
    pub fn create(path: &Path) -> std::io::Result<RejectedWriter> {
        let mut w = RejectedWriter {
            out: HeldFile::new(File::create(path)?),
        };
        w.record(&HEADER)?;
        Ok(w)
    }

    /// Open for appending (the live daemon keeps one file across restarts); the header only when new.
    pub fn append(path: &Path) -> std::io::Result<RejectedWriter> {
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)?;
        let fresh = file.metadata()?.len() == 0;
        let mut w = RejectedWriter {
            out: HeldFile::new(file),
        };
        if fresh {
            w.record(&HEADER)?;
        }
        Ok(w)
    }

    pub fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }

    pub fn sync(&mut self) -> std::io::Result<()> {
        self.out.sync()
    }

    /// Bytes of rows written but not yet taken by the file (a full disk).
    pub fn held_bytes(&self) -> usize {
        self.out.held_bytes()
    }

    /// Bytes in the file, after handing it what is buffered.
    pub fn bytes(&mut self) -> std::io::Result<u64> {
        self.out.flush()?;
        Ok(self.out.file().metadata()?.len())
    }

    /// Rotate the file at `path` (which this writer appends to) when `when` says so: synced, renamed
    /// to its next part, and a new file with its header opened. Returns the part's number.
    pub fn rotate_if(&mut self, path: &Path, when: Rotation) -> std::io::Result<Option<u64>> {
        if !when.due(self.bytes()?, header_len()) {
            return Ok(None);
        }
        self.sync()?;
        let part = RotatedLog::at(path).rotate()?;
        *self = RejectedWriter::append(path)?;
        Ok(Some(part))
    }

    /// One rejected row; returns the bytes it took (about: before quoting).
    pub fn write(&mut self, r: &RejectedRow) -> std::io::Result<u64> {
        let reason = r.reason.to_string();
        // The reason quotes the field it is about, which the raw row holds whole already: a row of one
        // 60 kB field was written twice over (found from outside on #37).
        let reason = shortened(&reason, MAX_REASON_BYTES);
        let line = r.line.to_string();
        self.record(&[&r.file, &line, r.reason.code(), reason, &r.raw])?;
        Ok((r.file.len() + line.len() + reason.len() + r.raw.len() + 24) as u64)
    }

    /// The row is held whole; a failure to hand held rows to the file shows at the next flush.
    fn record(&mut self, fields: &[&str]) -> std::io::Result<()> {
        let buf = self.out.buffer();
        for (i, f) in fields.iter().enumerate() {
            if i > 0 {
                buf.push(b',');
            }
            write_field(&mut *buf, f.as_bytes())?;
        }
        buf.push(b'\n');
        self.out.record_done();
        Ok(())
    }

    pub fn finish(mut self) -> std::io::Result<()> {
        self.out.flush()?;
        crate::durable::sync_file(self.out.file(), false)
    }
}

/// The longest reason sentence kept, bytes (a sentence names its value; the raw column has the row).
const MAX_REASON_BYTES: usize = 512;

/// `text` cut to at most `most` bytes, at a character boundary.
fn shortened(text: &str, most: usize) -> &str {
    if text.len() <= most {
        return text;
    }
    let mut end = most;
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    &text[..end]
}

/// One CSV field, quoted when it must be, in one pass over it.
fn write_field(out: &mut impl Write, field: &[u8]) -> std::io::Result<()> {
    if !field
        .iter()
        .any(|b| matches!(b, b',' | b'"' | b'\n' | b'\r'))
    {
        return out.write_all(field);
    }
    out.write_all(b"\"")?;
    for part in field.split_inclusive(|&b| b == b'"') {
        out.write_all(part)?;
        if part.ends_with(b"\"") {
            out.write_all(b"\"")?;
        }
    }
    out.write_all(b"\"")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The csv crate reads back what this writes, field for field, whatever the field holds.
    #[test]
    fn fields_round_trip_through_the_csv_reader() {
        let fields = [
            "plain",
            "",
            "a,b",
            "say \"hi\"",
            "\"",
            "line\nbreak\r\n",
            "  spaced  ",
            "ünïcode,\"",
        ];
        let mut bytes = Vec::new();
        for f in fields {
            write_field(&mut bytes, f.as_bytes()).unwrap();
            bytes.push(b',');
        }
        bytes.pop();
        bytes.push(b'\n');
        let mut r = csv::ReaderBuilder::new()
            .has_headers(false)
            .from_reader(&bytes[..]);
        let rec = r.records().next().unwrap().unwrap();
        assert_eq!(rec.iter().collect::<Vec<_>>(), fields);
        // What the csv crate's writer made of the same fields, byte for byte.
        let mut w = csv::Writer::from_writer(Vec::new());
        w.write_record(fields).unwrap();
        assert_eq!(w.into_inner().unwrap(), bytes);
    }
}
