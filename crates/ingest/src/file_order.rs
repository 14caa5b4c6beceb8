//! Each file's rows judged against their own neighbours before the merge orders them.
//!
//! The merge places a file's rows by their times, so one row from a broken clock decides where the rest
//! of its file goes: a row dated 2150 in the middle of a day's file held that file back behind every
//! other file, and the rest of the day came out `time_backwards` (#37: 1 `time_jump` and 5,063
//! `time_backwards` for one bad row). Judged here first, within its own file, such a row is the one
//! rejected: a row further ahead of its truck's previous row *in the same file* than the jump limit is a
//! `time_jump` (the same rule as the merge's, [`crate::check::jump_gate`]), and a truck's *first* row in
//! the file, which has no row before it, is compared with the truck's next rows (or, where the truck has
//! too few, with the file's): when most of them agree on a time beyond the jump limit from it, it is
//! rejected (`time_jump`, [`RejectReason::TimeApart`]) instead of becoming the truck's time.
//!
//! Only a truck's first row in a file reads ahead, a few rows and a bounded number of bytes; every other
//! row is one lookup and one comparison.

use std::collections::{HashMap, VecDeque};

use super::check::jump_gate;
use super::csv::{LogError, LogReader};
use super::reject::RejectReason;
use haulmon_core::sample::StrutSample;
use haulmon_core::time::format_utc_ms;

/// The most accepted rows read ahead of a truck's first row to find its next ones (a fleet file
/// interleaves its trucks; one whose first row has no other within this many rows is judged as it is).
pub const MAX_READ_AHEAD_ROWS: usize = 1024;

/// The most lines of any kind read ahead: rejected lines do not count in [`MAX_READ_AHEAD_ROWS`], so
/// that a run of junk after a misdated first row does not use up the rows that judge it (found from
/// outside on #37: 1,100 junk lines after a row dated 2150 let it stand), but they are held, so they
/// are bounded too (with [`MAX_READ_AHEAD_BYTES`]: some 5 MB at most).
pub const MAX_READ_AHEAD_LINES: usize = 16 * MAX_READ_AHEAD_ROWS;

/// How many of a truck's next rows (or a file's) a first row is judged by ([`JudgedReader::contradicted`]).
pub const WITNESSES: usize = 6;

/// The most bytes of row text held while reading ahead (rows are kept with their text, for
/// rejected.csv): 1024 rows of a log are some 100 KiB, and this keeps a file of very long rows bounded.
pub const MAX_READ_AHEAD_BYTES: usize = 4 << 20;

/// The most bytes of row text all the files of one merge hold read ahead together: a merge keeps
/// every open file's reader, and each may read ahead [`MAX_READ_AHEAD_BYTES`] (found from outside on
/// #37: 350 files of 4 MB of junk after a first row held 1.6 GB). Files beyond it judge their first row
/// by what they have read ahead so far, as at the bounds of one file.
pub const MAX_MERGE_READ_AHEAD_BYTES: usize = 64 << 20;

/// The read-ahead bytes the readers of one merge hold, shared among them.
#[derive(Clone, Default)]
pub struct ReadAheadBudget(std::sync::Arc<std::sync::atomic::AtomicUsize>);

impl ReadAheadBudget {
    fn held(&self) -> usize {
        self.0.load(std::sync::atomic::Ordering::Relaxed)
    }
    fn take(&self, bytes: usize) {
        self.0
            .fetch_add(bytes, std::sync::atomic::Ordering::Relaxed);
    }
    fn give(&self, bytes: usize) {
        self.0
            .fetch_sub(bytes, std::sync::atomic::Ordering::Relaxed);
    }
}

/// One row read from a file and judged against the file's own rows.
#[derive(Debug)]
pub struct JudgedRow {
    /// 1-based line number in the file.
    pub line: u64,
    /// Accepted (the sample is in the caller's slot) or why not. `Ok(true)`: the row confirms a jump
    /// that the rows before it in the file agreed on, which the merge's jump rule is to pass (see
    /// [`crate::check::TruckOrder::check_judged`]).
    pub outcome: Result<bool, RejectReason>,
}

/// A row read ahead, kept until it is given.
struct AheadRow {
    line: u64,
    outcome: Result<StrutSample, RejectReason>,
    raw: String,
}

#[derive(Clone, Copy)]
struct TruckInFile {
    truck: u32,
    /// The latest time of the truck's rows in this file that passed; `i64::MIN` before its first.
    last_ms: i64,
    /// A run of rows beyond the jump limit (see [`jump_gate`]).
    ahead: Option<(i64, u32)>,
}

/// A [`LogReader`] whose rows are judged against their own file's neighbours.
pub struct JudgedReader {
    reader: LogReader,
    max_jump_ms: i64,
    /// The trucks of this file (one for a per-truck file): a map only when a file holds several, and
    /// the last one looked up first.
    trucks: Vec<TruckInFile>,
    index: HashMap<u32, usize>,
    last_slot: usize,
    /// The latest time of the file's rows that passed, any truck (`i64::MIN` before the first).
    file_last_ms: i64,
    read_ahead: VecDeque<AheadRow>,
    read_ahead_bytes: usize,
    /// What all the readers of this one's merge hold read ahead.
    budget: ReadAheadBudget,
    /// Accepted rows in `read_ahead`.
    read_ahead_rows: usize,
    reader_done: bool,
    /// The text of the row given last when the reader has moved past it (it came from `read_ahead`,
    /// or rows were read ahead to judge it).
    given_raw: Option<String>,
    /// Line of the row the merge holds as this file's pending sample.
    pub(crate) current_line: u64,
}

impl JudgedReader {
    /// A reader whose read-ahead counts in `budget` (shared by the readers of one merge).
    pub fn new(reader: LogReader, max_jump_ms: i64, budget: ReadAheadBudget) -> JudgedReader {
        JudgedReader {
            budget,
            reader,
            max_jump_ms,
            trucks: Vec::new(),
            index: HashMap::new(),
            last_slot: 0,
            file_last_ms: i64::MIN,
            read_ahead: VecDeque::new(),
            read_ahead_bytes: 0,
            read_ahead_rows: 0,
            reader_done: false,
            given_raw: None,
            current_line: 0,
        }
    }

    pub fn reader(&self) -> &LogReader {
        &self.reader
    }

    /// The text of the row given last, re-joined with the delimiter, for rejected.csv.
    pub fn raw(&self) -> String {
        match &self.given_raw {
            Some(raw) => raw.clone(),
            None => self.reader.raw(),
        }
    }

    /// Read and judge the next row; `None` at the end of the file. An accepted row's sample is written
    /// into `sample` (see [`LogReader::next_row`]). Inlined into the merge's loop: this is once per row,
    /// and its result is a large enum that inlining does not build.
    #[inline(always)]
    pub fn next_row(&mut self, sample: &mut StrutSample) -> Result<Option<JudgedRow>, LogError> {
        let (line, outcome) = match self.read_ahead.pop_front() {
            Some(row) => {
                self.read_ahead_bytes -= row.raw.len();
                self.budget.give(row.raw.len());
                self.given_raw = Some(row.raw);
                match row.outcome {
                    Ok(s) => {
                        self.read_ahead_rows -= 1;
                        *sample = s;
                        (row.line, Ok(()))
                    }
                    Err(reason) => (row.line, Err(reason)),
                }
            }
            None => {
                self.given_raw = None;
                if self.reader_done {
                    return Ok(None);
                }
                match self.reader.next_row(sample)? {
                    Some(row) => (row.line, row.outcome),
                    None => {
                        self.reader_done = true;
                        return Ok(None);
                    }
                }
            }
        };
        if let Err(reason) = outcome {
            return Ok(Some(JudgedRow {
                line,
                outcome: Err(reason),
            }));
        }
        let slot = self.slot(sample.truck);
        let last_ms = self.trucks[slot].last_ms;
        let outcome = if last_ms == i64::MIN {
            self.judge_first(sample)?
        } else if sample.time_ms < last_ms {
            // Back in time within its file: the merge's order rule judges it (and says against what).
            return Ok(Some(JudgedRow {
                line,
                outcome: Ok(false),
            }));
        } else {
            let state = &mut self.trucks[slot];
            jump_gate(
                state.last_ms,
                &mut state.ahead,
                sample.time_ms,
                self.max_jump_ms,
            )
        };
        if outcome.is_ok() {
            // (Reading ahead adds trucks after this one: its slot is the same.)
            self.trucks[slot].last_ms = sample.time_ms;
            self.file_last_ms = self.file_last_ms.max(sample.time_ms);
        }
        Ok(Some(JudgedRow { line, outcome }))
    }

    /// A truck's first row in this file, which has no row of its truck before it. Its truck's next rows
    /// in the file (up to [`WITNESSES`] within the read-ahead) decide when there are two or more: it is
    /// rejected when most of them agree with each other on a time beyond the jump limit from it
    /// ([`JudgedReader::contradicted`]). When there are fewer (a truck with a row in a fleet file), the
    /// file's other rows decide: it is rejected beyond the jump limit ahead of the file's latest row so
    /// far (a fleet file is in time order as a whole, and one row dated 2150 would otherwise hold all of
    /// it back in the merge), or, as the file's first row, when the file's next rows contradict it as
    /// above from behind it. Else it is taken as it is. (A row behind the file's latest is no fault of its own: files
    /// joined truck after truck go back at each join.)
    #[cold]
    fn judge_first(&mut self, first: &StrutSample) -> Result<Result<bool, RejectReason>, LogError> {
        // Its text, before the reader moves past it.
        if self.given_raw.is_none() {
            self.given_raw = Some(self.reader.raw());
        }
        let next = self.next_times(Some(first.truck))?;
        if next.len() >= 2 {
            return Ok(self.contradicted(
                first.time_ms,
                &next,
                "this truck's next rows in the file",
                false,
            ));
        }
        if self.file_last_ms == i64::MIN {
            let next = self.next_times(None)?;
            if next.len() < 2 {
                return Ok(Ok(false));
            }
            return Ok(self.contradicted(first.time_ms, &next, "the file's next rows", true));
        }
        let ahead_ms = first.time_ms as i128 - self.file_last_ms as i128;
        if ahead_ms > self.max_jump_ms as i128 {
            return Ok(Err(RejectReason::TimeApart {
                against: "the file's rows before it",
                other: format_utc_ms(self.file_last_ms),
                ahead_s: ahead_ms as f64 / 1000.0,
                limit_s: self.max_jump_ms as f64 / 1000.0,
            }));
        }
        Ok(Ok(false))
    }

    /// The times of the next accepted rows after the one given, of `truck` or of any truck: up to
    /// [`WITNESSES`], fewer where the file or the read-ahead ends first.
    fn next_times(&mut self, truck: Option<u32>) -> Result<Vec<i64>, LogError> {
        let mut next = Vec::with_capacity(WITNESSES);
        let mut scanned = 0;
        while next.len() < WITNESSES {
            if scanned == self.read_ahead.len() && !self.read_one_ahead()? {
                break;
            }
            if let Ok(s) = &self.read_ahead[scanned].outcome {
                if truck.is_none_or(|t| s.truck == t) {
                    next.push(s.time_ms);
                }
            }
            scanned += 1;
        }
        Ok(next)
    }

    /// A row at `time_ms` that `next` (at least two later rows) contradict: their median lies beyond
    /// the jump limit from it, and more of them agree with the median (within the jump limit) than with
    /// it, by two or more. So one, two or three misdated rows at a file's start (agreeing or not) are
    /// the ones rejected, later rows that do not agree among themselves (each a month apart) settle
    /// nothing, and a real jump soon after a file's start costs no more than a row or two.
    ///
    /// `ahead_only` (other trucks' rows judging): only a row ahead of them is rejected. One far ahead
    /// would hold its file back in the merge; one behind harms no row (the merge takes it first, and
    /// its truck's later rows are a jump the jump rule judges), and it may well be right: a truck's one
    /// row at a fleet file's start, the rest of the file days later (found from outside on #37).
    fn contradicted(
        &self,
        time_ms: i64,
        next: &[i64],
        against: &'static str,
        ahead_only: bool,
    ) -> Result<bool, RejectReason> {
        let mut sorted = next.to_vec();
        sorted.sort_unstable();
        let median = sorted[(sorted.len() - 1) / 2];
        let limit = self.max_jump_ms as i128;
        let apart = |a: i64, b: i64| (a as i128 - b as i128).abs();
        let with_median = next.iter().filter(|&&t| apart(t, median) <= limit).count();
        let with_it = next.iter().filter(|&&t| apart(t, time_ms) <= limit).count();
        if apart(time_ms, median) > limit
            && with_median >= with_it + 2
            && (!ahead_only || time_ms > median)
        {
            return Err(RejectReason::TimeApart {
                against,
                other: format_utc_ms(median),
                ahead_s: (time_ms as i128 - median as i128) as f64 / 1000.0,
                limit_s: self.max_jump_ms as f64 / 1000.0,
            });
        }
        Ok(false)
    }

    /// Read one more row into `read_ahead`; false at the end of the file or of the read-ahead bounds.
    fn read_one_ahead(&mut self) -> Result<bool, LogError> {
        if self.reader_done
            || self.read_ahead_rows >= MAX_READ_AHEAD_ROWS
            || self.read_ahead.len() >= MAX_READ_AHEAD_LINES
            || self.read_ahead_bytes >= MAX_READ_AHEAD_BYTES
            || self.budget.held() >= MAX_MERGE_READ_AHEAD_BYTES
        {
            return Ok(false);
        }
        let mut s = StrutSample::default();
        let Some(row) = self.reader.next_row(&mut s)? else {
            self.reader_done = true;
            return Ok(false);
        };
        let raw = self.reader.raw();
        self.read_ahead_bytes += raw.len();
        self.budget.take(raw.len());
        self.read_ahead_rows += usize::from(row.outcome.is_ok());
        self.read_ahead.push_back(AheadRow {
            line: row.line,
            outcome: row.outcome.map(|()| s),
            raw,
        });
        Ok(true)
    }

    /// The slot of `truck` in this file, made on its first row. Slots are only added, so one stays
    /// valid while rows are read ahead.
    #[inline]
    fn slot(&mut self, truck: u32) -> usize {
        if self
            .trucks
            .get(self.last_slot)
            .is_some_and(|t| t.truck == truck)
        {
            return self.last_slot;
        }
        let slot = match self.index.get(&truck) {
            Some(&slot) => slot,
            None => {
                self.trucks.push(TruckInFile {
                    truck,
                    last_ms: i64::MIN,
                    ahead: None,
                });
                self.index.insert(truck, self.trucks.len() - 1);
                self.trucks.len() - 1
            }
        };
        self.last_slot = slot;
        slot
    }
}

impl Drop for JudgedReader {
    fn drop(&mut self) {
        // A file given up (not a log) or ended by an error gives back what it held.
        self.budget.give(self.read_ahead_bytes);
    }
}

#[cfg(test)]
mod tests {
    use super::{JudgedReader, LogReader, ReadAheadBudget};
    use crate::csv::RowSchema;
    use haulmon_core::config::Config;
    use haulmon_core::fleet::Fleet;
    use haulmon_core::sample::StrutSample;
    use std::sync::Arc;

    const HEADER: &str =
        "site_code,local_time,equipment_id,service_hours,payload_status,ground_speed,gear,\
                          payload,lf_strut,rf_strut,lr_strut,rr_strut,x_m,y_m,z_m\n";

    fn row(truck: &str, date: &str, second: u32) -> String {
        format!(
            "KUC,{date} 06:{:02}:{:02}.000,{truck},1000.0,Loaded,16.4,2,204.7,7456.4,7458.6,7620.3,7838.8,1000.0,500.0,1420.0\n",
            second / 60,
            second % 60
        )
    }

    /// Each row of `text` as the judged reader gives it: `line:ok`, `line:jump` (a confirmed jump) or
    /// `line:code`, and each row's text as given (the raw column of rejected.csv).
    fn judge(name: &str, text: &str) -> (Vec<String>, Vec<String>) {
        let dir = std::env::temp_dir().join(format!("haulmon-file-order-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        let config = Config::default();
        let schema = Arc::new(RowSchema::new(
            &config,
            Arc::new(Fleet::from_config(&config)),
        ));
        let jump_ms = schema.limits().max_forward_jump_ms;
        let mut r = JudgedReader::new(
            LogReader::open(&path, schema).unwrap(),
            jump_ms,
            ReadAheadBudget::default(),
        );
        let (mut seen, mut raws) = (Vec::new(), Vec::new());
        let mut s = StrutSample::default();
        while let Some(row) = r.next_row(&mut s).unwrap() {
            seen.push(match row.outcome {
                Ok(false) => format!("{}:ok", row.line),
                Ok(true) => format!("{}:jump", row.line),
                Err(reason) => format!("{}:{}", row.line, reason.code()),
            });
            raws.push(r.raw());
        }
        std::fs::remove_file(&path).unwrap();
        (seen, raws)
    }

    /// #37 item 5: a truck's first row dated 2150, before 2019 rows, is the one rejected (on 0bddbb9 it
    /// became the truck's time and the other rows were `time_backwards`); the rows read ahead to judge
    /// it are given in file order with their own text.
    #[test]
    fn a_first_row_its_next_rows_contradict_is_the_one_rejected() {
        let mut text = format!("{HEADER}{}", row("HT101", "2150-01-01", 0));
        for k in 0..5 {
            text.push_str(&row("HT101", "2019-07-01", k));
        }
        let (seen, raws) = judge("first.csv", &text);
        assert_eq!(
            seen,
            ["2:time_jump", "3:ok", "4:ok", "5:ok", "6:ok", "7:ok"]
        );
        let lines: Vec<&str> = text.lines().skip(1).collect();
        assert_eq!(raws, lines, "each row's own text");
    }

    /// Far in the past works the same way; and a first row with only one later row of its truck, or
    /// whose next rows do not agree with each other, is taken as it is (nothing says which is wrong).
    #[test]
    fn a_first_row_is_rejected_only_when_two_later_rows_agree_against_it() {
        let text = format!(
            "{HEADER}{}{}{}",
            row("HT101", "2001-01-01", 0),
            row("HT101", "2019-07-01", 1),
            row("HT101", "2019-07-01", 2)
        );
        assert_eq!(judge("past.csv", &text).0, ["2:time_jump", "3:ok", "4:ok"]);
        let text = format!(
            "{HEADER}{}{}",
            row("HT101", "2150-01-01", 0),
            row("HT101", "2019-07-01", 1)
        );
        assert_eq!(judge("two.csv", &text).0, ["2:ok", "3:ok"]);
        let text = format!(
            "{HEADER}{}{}{}",
            row("HT101", "2019-07-01", 0),
            row("HT101", "2019-08-01", 1),
            row("HT101", "2019-09-01", 2)
        );
        assert_eq!(
            judge("apart.csv", &text).0,
            ["2:ok", "3:time_jump", "4:time_jump"]
        );
    }

    /// #37 item 5: one far-future row inside a truck's day is a `time_jump` within its own file, so it
    /// never decides where the file goes in the merge; three rows in a row that agree make the jump
    /// real, and the third says so (the merge passes it).
    #[test]
    fn a_jump_inside_a_file_is_judged_there_and_confirmed_by_three_rows() {
        // Six rows before the jump: the first row's witnesses do not reach it.
        let mut text = HEADER.to_string();
        for k in 0..6 {
            text.push_str(&row("HT101", "2019-07-01", k));
        }
        text.push_str(&row("HT101", "2150-01-01", 6));
        text.push_str(&row("HT101", "2019-07-01", 7));
        for k in 8..11 {
            text.push_str(&row("HT101", "2019-07-20", k));
        }
        text.push_str(&row("HT101", "2019-07-20", 12));
        let mut expected: Vec<String> = (2..14).map(|l| format!("{l}:ok")).collect();
        for (line, verdict) in [
            (8, "time_jump"),
            (10, "time_jump"),
            (11, "time_jump"),
            (12, "jump"),
        ] {
            expected[line - 2] = format!("{line}:{verdict}");
        }
        assert_eq!(judge("inside.csv", &text).0, expected);

        // A real jump within the first row's witnesses: the rows before it are outvoted instead of
        // the two after it (here three rows either way).
        let mut text = format!(
            "{HEADER}{}{}",
            row("HT101", "2019-07-01", 0),
            row("HT101", "2150-01-01", 1)
        );
        text.push_str(&row("HT101", "2019-07-01", 2));
        for k in 3..7 {
            text.push_str(&row("HT101", "2019-07-20", k));
        }
        assert_eq!(
            judge("near-start.csv", &text).0,
            [
                "2:time_jump",
                "3:time_jump",
                "4:time_jump",
                "5:ok",
                "6:ok",
                "7:ok",
                "8:ok"
            ]
        );
    }

    /// A fleet file interleaves its trucks: each truck's first row is judged by its own truck's next
    /// rows, the other trucks' rows in between keep their order, text and verdicts, and a bad row read
    /// ahead stays in its place.
    #[test]
    fn trucks_interleaved_in_one_file_are_judged_each_by_its_own_rows() {
        let mut text = format!("{HEADER}{}", row("HT101", "2150-01-01", 0));
        text.push_str(&row("HT201", "2019-07-01", 0));
        text.push_str("KUC,not a time,HT201\n");
        for k in 1..4 {
            text.push_str(&row("HT201", "2019-07-01", k));
            text.push_str(&row("HT101", "2019-07-01", k));
        }
        let (seen, raws) = judge("fleet.csv", &text);
        assert_eq!(
            seen,
            [
                "2:time_jump",
                "3:ok",
                "4:wrong_field_count",
                "5:ok",
                "6:ok",
                "7:ok",
                "8:ok",
                "9:ok",
                "10:ok"
            ]
        );
        let lines: Vec<&str> = text.lines().skip(1).collect();
        assert_eq!(raws, lines);
    }

    /// A truck with one or two rows in a fleet file dated 2150: its own next rows cannot settle them,
    /// the file's rows do (each would hold the whole file back in the merge); three rows that agree
    /// make a jump real, of a truck's first rows as of any. A file of trucks joined one after another
    /// goes back or ahead at each join, which is no fault.
    #[test]
    fn a_lone_far_row_in_a_fleet_file_is_judged_by_the_file() {
        let mut text = HEADER.to_string();
        for k in 0..3 {
            text.push_str(&row("HT201", "2019-07-01", k));
        }
        text.push_str(&row("HT101", "2150-01-01", 3));
        for k in 4..6 {
            text.push_str(&row("HT201", "2019-07-01", k));
        }
        for k in 0..2 {
            text.push_str(&row("HT301", "2150-01-01", 10 + k));
        }
        text.push_str(&row("HT201", "2019-07-01", 20));
        for k in 0..3 {
            text.push_str(&row("HT102", "2150-01-01", 30 + k));
        }
        let mut expected: Vec<String> = (2..14).map(|l| format!("{l}:ok")).collect();
        for line in [5, 8, 9] {
            expected[line - 2] = format!("{line}:time_jump");
        }
        assert_eq!(judge("lone.csv", &text).0, expected);

        let mut text = format!("{HEADER}{}", row("HT101", "2150-01-01", 0));
        for k in 1..4 {
            text.push_str(&row("HT201", "2019-07-01", k));
        }
        assert_eq!(
            judge("lone-first.csv", &text).0,
            ["2:time_jump", "3:ok", "4:ok", "5:ok"]
        );

        // Joined truck after truck: back a day, then ahead a month.
        let mut text = HEADER.to_string();
        for (truck, date) in [
            ("HT101", "2019-07-02"),
            ("HT201", "2019-07-01"),
            ("HT301", "2019-08-01"),
        ] {
            for k in 0..3 {
                text.push_str(&row(truck, date, k));
            }
        }
        let all_ok: Vec<String> = (2..11).map(|l| format!("{l}:ok")).collect();
        assert_eq!(judge("joined.csv", &text).0, all_ok);
    }

    /// Found from outside on the third fix: a truck's one row at a fleet file's start, the file's other
    /// trucks ten days on, was rejected as contradicted by them; only a row *ahead* of other trucks'
    /// rows is judged by them (one behind holds nothing back). A row dated 2150 there still is.
    #[test]
    fn other_trucks_rows_reject_a_row_ahead_of_them_not_one_behind() {
        let mut text = format!("{HEADER}{}", row("HT101", "2019-07-01", 0));
        for k in 1..5 {
            text.push_str(&row("HT201", "2019-07-11", k));
        }
        assert_eq!(
            judge("behind.csv", &text).0,
            ["2:ok", "3:ok", "4:ok", "5:ok", "6:ok"]
        );
        let mut text = format!("{HEADER}{}", row("HT101", "2150-01-01", 0));
        for k in 1..5 {
            text.push_str(&row("HT201", "2019-07-11", k));
        }
        assert_eq!(judge("ahead.csv", &text).0[0], "2:time_jump");
    }

    /// Found from outside on the third fix: 1,100 junk lines after a first row dated 2150 used up the
    /// 1,024 rows read ahead, and it stood (its truck's rows then all `time_backwards` in the merge).
    /// Rejected lines no longer count against the rows read ahead, only against the lines.
    #[test]
    fn junk_lines_do_not_use_up_the_rows_that_judge_a_first_row() {
        let mut text = format!("{HEADER}{}", row("HT101", "2150-01-01", 0));
        for _ in 0..1100 {
            text.push_str("junk\n");
        }
        for k in 1..8 {
            text.push_str(&row("HT101", "2019-07-01", k));
        }
        let seen = judge("junk.csv", &text).0;
        assert_eq!(seen[0], "2:time_jump");
        assert!(
            seen[1101..].iter().all(|s| s.ends_with(":ok")),
            "{:?}",
            &seen[1101..]
        );
        // Beyond the lines' bound the first row is judged as it is (memory stays bounded).
        let mut text = format!("{HEADER}{}", row("HT101", "2150-01-01", 0));
        for _ in 0..super::MAX_READ_AHEAD_LINES + 10 {
            text.push_str("junk\n");
        }
        for k in 1..8 {
            text.push_str(&row("HT101", "2019-07-01", k));
        }
        assert_eq!(judge("much-junk.csv", &text).0[0], "2:ok");
    }

    /// Found from outside on the first fix, which judged a first row by the next two alone: two rows
    /// dated 2150 at a file's start (the second agreeing with the first), 2150 then 2150 a week on, and
    /// 2150 followed by a good row and one dated 1990 each made the whole truck `time_backwards`. Each
    /// misdated row is now the one rejected (the 1990 row is left to the merge's order rule).
    #[test]
    fn one_or_two_misdated_rows_at_a_start_are_outvoted() {
        let good = |text: &mut String, from: u32| {
            for k in from..from + 6 {
                text.push_str(&row("HT101", "2019-07-01", k));
            }
        };
        let mut two = format!(
            "{HEADER}{}{}",
            row("HT101", "2150-01-01", 0),
            row("HT101", "2150-01-01", 1)
        );
        good(&mut two, 2);
        let mut week = format!(
            "{HEADER}{}{}",
            row("HT101", "2150-01-01", 0),
            row("HT101", "2150-01-09", 1)
        );
        good(&mut week, 2);
        let mut past = format!(
            "{HEADER}{}{}{}",
            row("HT101", "2150-01-01", 0),
            row("HT101", "2019-07-01", 1),
            row("HT101", "1990-01-01", 2)
        );
        good(&mut past, 3);
        let rejected = |text: &str, name: &str| -> Vec<String> {
            judge(name, text)
                .0
                .into_iter()
                .filter(|v| !v.ends_with(":ok"))
                .collect()
        };
        assert_eq!(rejected(&two, "two.csv"), ["2:time_jump", "3:time_jump"]);
        assert_eq!(rejected(&week, "week.csv"), ["2:time_jump", "3:time_jump"]);
        assert_eq!(rejected(&past, "past.csv"), ["2:time_jump"]);
        // Three misdated rows that do not agree with each other (2150, 2160, 2170), and two pairs
        // (the second outside attack): each is rejected.
        let mut three = HEADER.to_string();
        for (k, date) in ["2150-01-01", "2160-01-01", "2170-01-01"]
            .iter()
            .enumerate()
        {
            three.push_str(&row("HT101", date, k as u32));
        }
        good(&mut three, 3);
        assert_eq!(
            rejected(&three, "three.csv"),
            ["2:time_jump", "3:time_jump", "4:time_jump"]
        );
        let mut pairs = HEADER.to_string();
        for (k, date) in ["2150-01-01", "2150-01-01", "2160-01-01", "2160-01-01"]
            .iter()
            .enumerate()
        {
            pairs.push_str(&row("HT101", date, k as u32));
        }
        good(&mut pairs, 4);
        assert_eq!(
            rejected(&pairs, "pairs.csv"),
            ["2:time_jump", "3:time_jump", "4:time_jump", "5:time_jump"]
        );
    }
}
