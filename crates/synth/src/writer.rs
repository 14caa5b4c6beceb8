//! The logs' rows turned into text and written on a thread of their own, beside the simulation.
//!
//! Formatting the numbers and writing the files was over a quarter of `haulmon synth`'s time, all on the
//! one thread that advances the fleet (the trucks share the segments' wear, so the simulation is one
//! sequence). Here the simulation hands over each row's values, in batches, and a second thread writes
//! them in the order given, with the same text functions: the files are byte for byte those the inline
//! writer wrote (checked against the build before with `diff -r`; the CLI test
//! `same_seed_same_bytes_other_seed_other_month` keeps a seed's files the same from run to run).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::sync::mpsc::{sync_channel, Receiver, SyncSender};

use crate::gen_log::HEADER;
use crate::text::{push_int, push_local_time, push_tenths};
use crate::{io_err, SynthError};

/// One log row's values, as the simulation produced them.
pub(crate) struct Row {
    pub truck: u32,
    /// Local time of the row's timestamp, ms since the run's start day.
    pub stamp_ms: i64,
    pub service_h: f64,
    pub loaded: bool,
    pub kmh: f64,
    pub gear: i32,
    /// Payload (t), strut pressures LF, RF, LR, RR (kPa), position x, y, z (m).
    pub values: [f64; 8],
}

enum Msg {
    /// The truck's rows go to a new file from here on (its previous one, if any, is complete).
    Open {
        truck: u32,
        path: PathBuf,
    },
    Rows(Vec<Row>),
}

/// Rows handed over at once.
const BATCH: usize = 4096;
/// Batches in flight: enough to cover a file's creation, and ~2.5 MB at most.
const DEPTH: usize = 6;

pub(crate) struct LogWriter {
    tx: Option<SyncSender<Msg>>,
    /// Emptied batches coming back, so that the simulation does not allocate.
    recycled: Receiver<Vec<Row>>,
    rows: Vec<Row>,
    handle: Option<std::thread::JoinHandle<Result<(), SynthError>>>,
}

impl LogWriter {
    /// A writer for the trucks `ids` (a row's `truck` indexes them), timestamps from day `start`.
    pub fn spawn(ids: Vec<String>, start: (i32, u32, u32)) -> LogWriter {
        let (tx, rx) = sync_channel::<Msg>(DEPTH);
        let (back, recycled) = sync_channel::<Vec<Row>>(DEPTH + 2);
        let handle = std::thread::Builder::new()
            .name("synth-writer".into())
            .spawn(move || write_all(rx, back, &ids, start))
            .expect("spawn the log writer thread");
        LogWriter {
            tx: Some(tx),
            recycled,
            rows: Vec::with_capacity(BATCH),
            handle: Some(handle),
        }
    }

    /// Truck `truck`'s next rows go to a new file at `path`.
    pub fn open(&mut self, truck: u32, path: PathBuf) -> Result<(), SynthError> {
        self.send_rows()?;
        self.send(Msg::Open { truck, path })
    }

    pub fn push(&mut self, row: Row) -> Result<(), SynthError> {
        self.rows.push(row);
        if self.rows.len() == BATCH {
            self.send_rows()?;
        }
        Ok(())
    }

    /// Write what is left, flush every file and wait for the thread; its first error, if it met one.
    pub fn finish(mut self) -> Result<(), SynthError> {
        self.send_rows()?;
        self.join()
    }

    fn send_rows(&mut self) -> Result<(), SynthError> {
        if self.rows.is_empty() {
            return Ok(());
        }
        let next = self
            .recycled
            .try_recv()
            .unwrap_or_else(|_| Vec::with_capacity(BATCH));
        let rows = std::mem::replace(&mut self.rows, next);
        self.send(Msg::Rows(rows))
    }

    fn send(&mut self, msg: Msg) -> Result<(), SynthError> {
        let sent = self.tx.as_ref().is_some_and(|tx| tx.send(msg).is_ok());
        if sent {
            Ok(())
        } else {
            // The thread stopped on an error (a full disk, say): that error, not the closed channel.
            self.join().and(Err(SynthError::Spec(
                "the log writer thread stopped".into(),
            )))
        }
    }

    fn join(&mut self) -> Result<(), SynthError> {
        self.tx = None;
        match self.handle.take() {
            Some(h) => h
                .join()
                .unwrap_or_else(|panic| std::panic::resume_unwind(panic)),
            None => Ok(()),
        }
    }
}

fn write_all(
    rx: Receiver<Msg>,
    back: SyncSender<Vec<Row>>,
    ids: &[String],
    start: (i32, u32, u32),
) -> Result<(), SynthError> {
    let mut files: Vec<Option<(PathBuf, BufWriter<File>)>> = (0..ids.len()).map(|_| None).collect();
    let close = |file: Option<(PathBuf, BufWriter<File>)>| -> Result<(), SynthError> {
        match file {
            Some((path, mut w)) => w.flush().map_err(io_err(&path)),
            None => Ok(()),
        }
    };
    let mut line: Vec<u8> = Vec::with_capacity(160);
    for msg in rx {
        match msg {
            Msg::Open { truck, path } => {
                close(files[truck as usize].take())?;
                let mut w =
                    BufWriter::with_capacity(1 << 20, File::create(&path).map_err(io_err(&path))?);
                writeln!(w, "{HEADER}").map_err(io_err(&path))?;
                files[truck as usize] = Some((path, w));
            }
            Msg::Rows(mut rows) => {
                for r in &rows {
                    let Some((path, w)) = files[r.truck as usize].as_mut() else {
                        return Err(SynthError::Spec(format!(
                            "a row of truck {} before its file was opened",
                            ids[r.truck as usize]
                        )));
                    };
                    format_row(&mut line, r, &ids[r.truck as usize], start);
                    w.write_all(&line).map_err(io_err(path))?;
                }
                rows.clear();
                // The simulation may be done taking batches back; then this one is just dropped.
                let _ = back.try_send(rows);
            }
        }
    }
    for f in files {
        close(f)?;
    }
    Ok(())
}

/// The row's text (replay-data/SCHEMA.md's columns), newline included.
fn format_row(line: &mut Vec<u8>, r: &Row, id: &str, start: (i32, u32, u32)) {
    line.clear();
    line.extend_from_slice(b"KUC,");
    push_local_time(line, start, r.stamp_ms);
    line.push(b',');
    line.extend_from_slice(id.as_bytes());
    line.push(b',');
    push_tenths(line, r.service_h);
    line.push(b',');
    line.extend_from_slice(if r.loaded { b"Loaded" } else { b"Empty" });
    line.push(b',');
    push_tenths(line, r.kmh);
    line.push(b',');
    push_int(line, r.gear as i64);
    for v in r.values {
        line.push(b',');
        push_tenths(line, v);
    }
    line.push(b'\n');
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(truck: u32, stamp_ms: i64, kpa: f64) -> Row {
        Row {
            truck,
            stamp_ms,
            service_h: 1234.56,
            loaded: truck == 1,
            kmh: 31.25,
            gear: 4,
            values: [
                200.0,
                kpa,
                kpa + 1.0,
                kpa + 2.0,
                kpa + 3.0,
                10.0,
                -20.0,
                5.0,
            ],
        }
    }

    /// More rows than a batch, two trucks interleaved, a truck moving on to its next file mid-batch: each
    /// file holds its header and exactly its truck's rows of that stretch, in the order given.
    #[test]
    fn rows_go_to_their_trucks_open_file_in_order() {
        let dir = tempfile::tempdir().unwrap();
        let ids = vec!["HT101".to_string(), "HT201".to_string()];
        let mut w = LogWriter::spawn(ids.clone(), (2019, 7, 1));
        let path = |name: &str| dir.path().join(name);
        w.open(0, path("a0.csv")).unwrap();
        w.open(1, path("b.csv")).unwrap();
        let mut expected: [Vec<String>; 3] = Default::default();
        let mut line = Vec::new();
        for k in 0..(BATCH as i64 + 500) {
            if k == 3000 {
                w.open(0, path("a1.csv")).unwrap();
            }
            let r = row((k % 2) as u32, k * 1500, 1000.0 + k as f64);
            format_row(&mut line, &r, &ids[r.truck as usize], (2019, 7, 1));
            let file = match (r.truck, k >= 3000) {
                (0, false) => 0,
                (0, true) => 1,
                _ => 2,
            };
            expected[file].push(String::from_utf8(line.clone()).unwrap());
            w.push(r).unwrap();
        }
        w.finish().unwrap();
        for (name, rows) in ["a0.csv", "a1.csv", "b.csv"].iter().zip(&expected) {
            let text = std::fs::read_to_string(path(name)).unwrap();
            assert_eq!(text, format!("{HEADER}\n{}", rows.concat()), "{name}");
        }
        let first = expected[0][0].as_str();
        assert!(
            first.starts_with("KUC,2019-07-01 00:00:00")
                && first.contains(",HT101,1234.6,Empty,31.2,4,200.0,1000.0,"),
            "{first}"
        );
    }

    /// A file that cannot be created stops the writer, and the error names it.
    #[test]
    fn a_file_that_cannot_be_written_is_named_in_the_error() {
        let dir = tempfile::tempdir().unwrap();
        let blocked = dir.path().join("HT101.csv");
        std::fs::create_dir(&blocked).unwrap();
        let mut w = LogWriter::spawn(vec!["HT101".into()], (2019, 7, 1));
        let mut failed = w.open(0, blocked.clone()).err();
        for k in 0..(4 * BATCH as i64) {
            if failed.is_some() {
                break;
            }
            failed = w.push(row(0, k, 900.0)).err();
        }
        let e = failed.or_else(|| w.finish().err()).expect("an error");
        assert!(
            e.to_string().contains(&blocked.display().to_string()),
            "{e}"
        );
    }
}
