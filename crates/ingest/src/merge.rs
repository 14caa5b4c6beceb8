//! Several log files as one stream in time order, with the per-truck order checks.
//!
//! Exports come per truck, per day or per fleet, each file in time order. The merge keeps one pending row
//! per open file and always emits the earliest (ties: the file given first), so memory does not grow with
//! the data. Files are opened lazily, when the merge clock reaches their first timestamp, so a month of
//! per-truck-day files does not hold hundreds of files open. A row that goes back in time for its truck, or
//! repeats an accepted row exactly, is rejected, never reordered or dropped.

use std::cmp::Reverse;
use std::collections::{BinaryHeap, VecDeque};
use std::path::PathBuf;
use std::sync::Arc;

use super::check::TruckOrder;
use super::csv::{LogError, LogReader, RowSchema};
use super::file_order::{JudgedReader, ReadAheadBudget};
use super::reject::RejectReason;
use haulmon_core::sample::StrutSample;

/// A rejected row, with everything needed to find and fix it.
#[derive(Debug, Clone)]
pub struct RejectedRow {
    pub file: Arc<str>,
    pub line: u64,
    /// The sample of a row that parsed and failed an order check (its time went back, jumped); None
    /// when the row itself is bad.
    pub sample: Option<StrutSample>,
    pub reason: RejectReason,
    /// The row's fields as read, re-joined with the delimiter.
    pub raw: String,
}

#[derive(Debug)]
pub enum Item {
    Accepted(StrutSample),
    Rejected(RejectedRow),
}

/// What [`LogMerge::next_into`] did with the next row.
#[derive(Debug)]
pub enum Next {
    /// Its sample was appended to the batch.
    Accepted,
    Rejected(RejectedRow),
}

/// Rows rejected in a row that the merge queues before handing them on: a file of nothing but rejected
/// rows (`yes a`, /dev/urandom, rows of a truck not in the fleet) is read a slice at a time, not whole
/// (#37: the queue took 1.8 GB before an abort).
const MAX_QUEUED_REJECTS: usize = 1024;

/// And at most this many bytes of their text: rows of a 1 MB field queued 1,024 at a time took 2.9 GB
/// (found from outside on #37).
const MAX_QUEUED_BYTES: usize = 4 << 20;

/// A file none of whose rows is accepted (or of a truck outside the fleet) in this many bytes of text is
/// not a log: its reading stops there (#37: `yes a`, /dev/urandom, a gzip of garbage read for good).
pub const NOT_A_LOG_BYTES: u64 = 64 << 20;

struct Pending {
    order: usize,
    path: PathBuf,
    first_ms: i64,
}

pub struct LogMerge {
    schema: Arc<RowSchema>,
    /// Files not opened yet, latest first (so the next one is `pop`ped).
    pending: Vec<Pending>,
    readers: Vec<Option<JudgedReader>>,
    /// Each open file's pending sample, valid where `has_head`.
    heads: Vec<StrutSample>,
    has_head: Vec<bool>,
    /// Whether that sample confirms a jump its own file agreed on (see [`JudgedReader`]).
    head_jump_confirmed: Vec<bool>,
    /// The one-sample batch behind [`LogMerge::next_item`].
    one: Vec<StrutSample>,
    heap: BinaryHeap<Reverse<(i64, usize)>>,
    queue: VecDeque<RejectedRow>,
    /// The read-ahead of all open files ([`crate::file_order::MAX_MERGE_READ_AHEAD_BYTES`]).
    read_ahead: ReadAheadBudget,
    /// Bytes of the queued rows' text (bounded by [`MAX_QUEUED_BYTES`]).
    queued_bytes: usize,
    /// The file whose reading up to its next accepted row was cut short to hand on its rejected rows:
    /// read on before anything else.
    resume: Option<usize>,
    /// Per open file: whether it has had a row of a log (accepted, or only of a truck or site outside
    /// this fleet: a real case, read to its end; or judged by its time), its rejected rows so far and
    /// the first's reason.
    log_like: Vec<bool>,
    rejected_rows: Vec<(u64, &'static str)>,
    order: TruckOrder,
    bytes_done: u64,
    pub total_bytes: u64,
    /// Files whose header was unusable, with the reason (also visible as rejected rows).
    pub unusable_files: Vec<(String, String)>,
}

impl LogMerge {
    pub fn open(paths: &[PathBuf], schema: Arc<RowSchema>) -> Result<LogMerge, LogError> {
        let mut pending = Vec::with_capacity(paths.len());
        let mut total_bytes = 0;
        refuse_a_stream_twice(paths)?;
        for (order, path) in paths.iter().enumerate() {
            // A stream (stdin, a pipe, a FIFO, process substitution) can be read only once: it is not
            // probed and joins the merge from the start. That changes when its rows are read, not the
            // order in which samples are judged, which the heap keeps by time and argument order.
            if is_stream(path) {
                pending.push(Pending {
                    order,
                    path: path.clone(),
                    first_ms: i64::MIN,
                });
                continue;
            }
            // Probe: the first acceptable timestamp decides when the file joins the merge.
            // Judged as the merge will read it: a first row that the file's next rows contradict does
            // not decide where the file goes.
            let reader = LogReader::open(path, schema.clone())?;
            total_bytes += reader.file_len();
            let has_header = reader.header_problem().is_none();
            let mut r = JudgedReader::new(
                reader,
                schema.limits().max_forward_jump_ms,
                ReadAheadBudget::default(),
            );
            let mut first_ms = i64::MIN;
            if has_header {
                let mut s = StrutSample::default();
                while let Some(row) = r.next_row(&mut s)? {
                    if row.outcome.is_ok() {
                        first_ms = s.time_ms;
                        break;
                    }
                    if r.reader().bytes_decoded() >= NOT_A_LOG_BYTES {
                        break;
                    }
                }
            }
            pending.push(Pending {
                order,
                path: path.clone(),
                first_ms,
            });
        }
        // Latest first; equal times keep the command-line order.
        pending.sort_by_key(|p| Reverse((p.first_ms, p.order)));
        let n_trucks = schema.fleet.len();
        let schema_jump_ms = schema.limits().max_forward_jump_ms;
        Ok(LogMerge {
            schema,
            pending,
            readers: (0..paths.len()).map(|_| None).collect(),
            heads: vec![StrutSample::default(); paths.len()],
            has_head: vec![false; paths.len()],
            head_jump_confirmed: vec![false; paths.len()],
            one: Vec::with_capacity(1),
            heap: BinaryHeap::new(),
            queue: VecDeque::new(),
            read_ahead: ReadAheadBudget::default(),
            queued_bytes: 0,
            resume: None,
            log_like: vec![false; paths.len()],
            rejected_rows: vec![(0, ""); paths.len()],
            order: TruckOrder::new(n_trucks, schema_jump_ms),
            bytes_done: 0,
            total_bytes,
            unusable_files: Vec::new(),
        })
    }

    /// Bytes of input consumed so far (for progress).
    pub fn bytes_read(&self) -> u64 {
        self.bytes_done
            + self
                .readers
                .iter()
                .flatten()
                .map(|r| r.reader().bytes_read())
                .sum::<u64>()
    }

    /// The next accepted sample or rejected row; `None` when every file is done.
    pub fn next_item(&mut self) -> Result<Option<Item>, LogError> {
        let mut one = std::mem::take(&mut self.one);
        one.clear();
        let next = self.next_into(&mut one);
        let item = match next {
            Ok(Some(Next::Accepted)) => Ok(one.pop().map(Item::Accepted)),
            Ok(Some(Next::Rejected(r))) => Ok(Some(Item::Rejected(r))),
            Ok(None) => Ok(None),
            Err(e) => Err(e),
        };
        self.one = one;
        item
    }

    /// The next row: an accepted sample is appended to `batch` (copied there from the file's pending slot,
    /// once), a rejected row is returned; `None` when every file is done.
    pub fn next_into(&mut self, batch: &mut Vec<StrutSample>) -> Result<Option<Next>, LogError> {
        loop {
            if let Some(r) = self.queue.pop_front() {
                self.queued_bytes -= r.raw.len();
                return Ok(Some(Next::Rejected(r)));
            }
            // Nothing else moves until that file has its next row (the order of the rows is as if it
            // had been read on at once).
            if let Some(idx) = self.resume.take() {
                self.advance(idx)?;
                continue;
            }
            // Open every file whose first sample is due before the earliest pending head.
            let next_due = self.heap.peek().map(|Reverse((t, _))| *t);
            if let Some(p) = self.pending.last() {
                if next_due.is_none_or(|t| p.first_ms <= t) {
                    let p = self.pending.pop().expect("checked non-empty");
                    let reader = LogReader::open(&p.path, self.schema.clone())?;
                    if let Some(why) = reader.header_problem() {
                        self.unusable_files
                            .push((reader.display_name().to_string(), why.to_string()));
                    }
                    let jump_ms = self.schema.limits().max_forward_jump_ms;
                    self.readers[p.order] =
                        Some(JudgedReader::new(reader, jump_ms, self.read_ahead.clone()));
                    self.advance(p.order)?;
                    continue;
                }
            }
            let Some(&Reverse((_, idx))) = self.heap.peek() else {
                return Ok(None);
            };
            debug_assert!(self.has_head[idx], "heap entries have heads");
            self.has_head[idx] = false;
            let next = match self
                .order
                .check_judged(&self.heads[idx], self.head_jump_confirmed[idx])
            {
                Ok(()) => {
                    batch.push(self.heads[idx]);
                    Next::Accepted
                }
                Err(reason) => {
                    let reader = self.readers[idx].as_ref().expect("open reader");
                    Next::Rejected(RejectedRow {
                        file: reader.reader().display_name().clone(),
                        line: reader.current_line,
                        sample: Some(self.heads[idx]),
                        reason,
                        raw: reader.raw(),
                    })
                }
            };
            self.advance(idx)?;
            return Ok(Some(next));
        }
    }

    /// Read file `idx` up to its next acceptable sample, queueing the rows rejected on the way. When `idx`
    /// is the heap's top (it just gave its sample), its entry is re-keyed in place: one sift instead of a
    /// pop and a push, and none at all while one file stays the earliest.
    fn advance(&mut self, idx: usize) -> Result<(), LogError> {
        let Some(reader) = self.readers[idx].as_mut() else {
            return Ok(());
        };
        let is_top = matches!(self.heap.peek(), Some(Reverse((_, top))) if *top == idx)
            && !self.has_head[idx];
        let head = &mut self.heads[idx];
        while let Some(row) = reader.next_row(head)? {
            match row.outcome {
                Ok(jump_confirmed) => {
                    self.log_like[idx] = true;
                    reader.current_line = row.line;
                    self.head_jump_confirmed[idx] = jump_confirmed;
                    if is_top {
                        if let Some(mut top) = self.heap.peek_mut() {
                            *top = Reverse((head.time_ms, idx));
                        }
                    } else {
                        self.heap.push(Reverse((head.time_ms, idx)));
                    }
                    self.has_head[idx] = true;
                    return Ok(());
                }
                Err(reason) => {
                    self.log_like[idx] |= matches!(
                        reason,
                        RejectReason::UnknownEquipment(_)
                            | RejectReason::SiteMismatch { .. }
                            | RejectReason::TimeJump { .. }
                            | RejectReason::TimeApart { .. }
                    );
                    let seen = &mut self.rejected_rows[idx];
                    if seen.0 == 0 {
                        seen.1 = reason.code();
                    }
                    seen.0 += 1;
                    // A row its own file judged (a jump) parsed: its sample is in the slot.
                    let sample = matches!(
                        reason,
                        RejectReason::TimeJump { .. } | RejectReason::TimeApart { .. }
                    )
                    .then_some(*head);
                    let raw = reader.raw();
                    self.queued_bytes += raw.len();
                    self.queue.push_back(RejectedRow {
                        file: reader.reader().display_name().clone(),
                        line: row.line,
                        sample,
                        reason,
                        raw,
                    });
                    if !self.log_like[idx] && reader.reader().bytes_decoded() >= NOT_A_LOG_BYTES {
                        let (rows, first) = self.rejected_rows[idx];
                        let why = format!(
                            "no row accepted in its first {} MiB ({rows} rows rejected, the first as \
                             `{first}`), not read further",
                            NOT_A_LOG_BYTES >> 20,
                        );
                        let name = reader.reader().display_name().to_string();
                        // A file without a usable header is listed already: one entry, both reasons.
                        match self.unusable_files.iter_mut().find(|(f, _)| *f == name) {
                            Some((_, reason)) => *reason = format!("{reason}; {why}"),
                            None => self.unusable_files.push((name, why)),
                        }
                        break;
                    }
                    if self.queue.len() >= MAX_QUEUED_REJECTS
                        || self.queued_bytes >= MAX_QUEUED_BYTES
                    {
                        // The heap is left as it is: nothing takes from it before this file reads on.
                        self.resume = Some(idx);
                        return Ok(());
                    }
                }
            }
        }
        self.bytes_done += reader.reader().file_len();
        self.readers[idx] = None;
        if is_top {
            self.heap.pop();
        }
        Ok(())
    }
}

/// The log arguments with each folder replaced by the `.csv` files directly in it, sorted by name (an
/// export folder holds one file per truck and day). Files and streams stay as given. A folder without
/// any `.csv` file is an error naming it, not a run over nothing.
pub fn expand_folders(paths: &[PathBuf]) -> Result<Vec<PathBuf>, LogError> {
    let mut out = Vec::with_capacity(paths.len());
    for p in paths {
        if is_stream(p) || !p.is_dir() {
            out.push(p.clone());
            continue;
        }
        let open = |source| LogError::Open {
            path: p.display().to_string(),
            source,
        };
        let mut logs = Vec::new();
        for entry in std::fs::read_dir(p).map_err(open)? {
            let path = entry.map_err(open)?.path();
            if path
                .extension()
                .is_some_and(|e| e.eq_ignore_ascii_case("csv"))
                && path.is_file()
            {
                logs.push(path);
            }
        }
        if logs.is_empty() {
            return Err(open(std::io::Error::new(
                std::io::ErrorKind::NotFound,
                "it is a folder with no .csv log in it",
            )));
        }
        logs.sort();
        out.extend(logs);
    }
    Ok(out)
}

/// `-` (stdin), or a path that is a pipe, a FIFO, a socket or a character device: input that can be
/// read only once. A path that cannot be examined is not one (opening it reports why).
pub fn is_stream(path: &std::path::Path) -> bool {
    use std::os::unix::fs::FileTypeExt;
    path.as_os_str() == "-"
        || std::fs::metadata(path).is_ok_and(|m| {
            let t = m.file_type();
            t.is_fifo() || t.is_socket() || t.is_char_device()
        })
}

/// The same stream named twice (`- -`, one FIFO under two names) is refused: two readers would each
/// take part of its rows (#37: of 5,264 rows, 593 accepted and 4,671 taken for "not a log").
/// A file named twice is refused as well (found from outside on #37: `replay LOG LOG`, or `- /dev/stdin`
/// with a file as standard input, made every row of the second reading a `duplicate_row`).
fn refuse_a_stream_twice(paths: &[PathBuf]) -> Result<(), LogError> {
    use std::os::unix::fs::MetadataExt as _;
    let mut seen: Vec<((u64, u64), &PathBuf)> = Vec::new();
    for p in paths {
        // Standard input by what it is, so that `-` and /dev/stdin (or the FIFO it is) meet too.
        let meta = if p.as_os_str() == "-" {
            std::fs::metadata("/dev/stdin")
        } else {
            std::fs::metadata(p)
        };
        let Ok(m) = meta else { continue };
        let id = (m.dev(), m.ino());
        if let Some((_, first)) = seen.iter().find(|(known, _)| *known == id) {
            let stream = is_stream(p);
            return Err(LogError::StreamTwice {
                path: p.display().to_string(),
                first: first.display().to_string(),
                what: if stream { "stream" } else { "file" },
                why: if stream {
                    "a stream can be read only once"
                } else {
                    "its rows would all be read twice"
                },
            });
        }
        seen.push((id, p));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::{Item, LogMerge, RowSchema, MAX_QUEUED_REJECTS};
    use haulmon_core::config::Config;
    use haulmon_core::fleet::Fleet;
    use std::sync::Arc;

    const HEADER: &str =
        "site_code,local_time,equipment_id,service_hours,payload_status,ground_speed,gear,\
                          payload,lf_strut,rf_strut,lr_strut,rr_strut,x_m,y_m,z_m\n";

    fn row(truck: &str, second: u32) -> String {
        format!(
            "KUC,2019-07-01 06:{:02}:{:02}.000,{truck},1000.0,Loaded,16.4,2,204.7,7456.4,7458.6,7620.3,7838.8,1000.0,500.0,1420.0\n",
            second / 60,
            second % 60
        )
    }

    /// Rows rejected in a run longer than the merge queues at once come out in the order of the file,
    /// all before that file's next accepted row, with the other file's rows where their times put them —
    /// as when the run was read whole.
    #[test]
    fn a_long_run_of_rejected_rows_keeps_its_place() {
        let dir = std::env::temp_dir().join(format!("haulmon-merge-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let bad = 3 * MAX_QUEUED_REJECTS + 7;
        let mut a = format!("{HEADER}{}", row("HT101", 0));
        for _ in 0..bad {
            a.push_str("KUC,not a time,HT101\n");
        }
        a.push_str(&row("HT101", 10));
        let mut b = HEADER.to_string();
        for s in [5, 8, 12] {
            b.push_str(&row("HT201", s));
        }
        let (pa, pb) = (dir.join("a.csv"), dir.join("b.csv"));
        std::fs::write(&pa, a).unwrap();
        std::fs::write(&pb, b).unwrap();
        let config = Config::default();
        let schema = Arc::new(RowSchema::new(
            &config,
            Arc::new(Fleet::from_config(&config)),
        ));
        let mut merge = LogMerge::open(&[pa, pb], schema).unwrap();
        let mut seen = Vec::new();
        while let Some(item) = merge.next_item().unwrap() {
            seen.push(match item {
                Item::Accepted(s) => format!("t{}", (s.time_ms / 1000) % 3600),
                Item::Rejected(r) => format!("{}:{}", &r.file[r.file.len() - 5..], r.line),
            });
        }
        let mut expected = vec!["t0".to_string()];
        expected.extend((0..bad).map(|k| format!("a.csv:{}", k + 3)));
        expected.extend(["t5", "t8", "t10", "t12"].map(String::from));
        std::fs::remove_dir_all(&dir).unwrap();
        let differ = seen.iter().zip(&expected).position(|(a, b)| a != b);
        assert_eq!(
            (seen.len(), differ),
            (expected.len(), None),
            "first difference"
        );
    }
}
