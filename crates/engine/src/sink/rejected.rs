//! rejected.csv: every rejected row with its file, line and reason, so nothing read is lost.

use std::fs::File;
use std::path::Path;

use haulmon_ingest::RejectedRow;

pub struct RejectedWriter {
    out: csv::Writer<File>,
}

impl RejectedWriter {
    pub fn create(path: &Path) -> csv::Result<RejectedWriter> {
        let mut out = csv::Writer::from_path(path)?;
        out.write_record(["file", "line", "reason_code", "reason", "raw"])?;
        Ok(RejectedWriter { out })
    }

    /// Open for appending (the live daemon keeps one file across restarts); the header only when new.
    pub fn append(path: &Path) -> csv::Result<RejectedWriter> {
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)?;
        let fresh = file.metadata()?.len() == 0;
        let mut out = csv::Writer::from_writer(file);
        if fresh {
            out.write_record(["file", "line", "reason_code", "reason", "raw"])?;
        }
        Ok(RejectedWriter { out })
    }

    pub fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }

    pub fn write(&mut self, r: &RejectedRow) -> csv::Result<()> {
        self.out.write_record([
            &*r.file,
            &r.line.to_string(),
            r.reason.code(),
            &r.reason.to_string(),
            &r.raw,
        ])
    }

    pub fn finish(mut self) -> std::io::Result<()> {
        self.out.flush()?;
        self.out.get_ref().sync_all()
    }
}
