//! `GET /api/alerts`: pages of alerts.jsonl, filtered by time, truck and kind, without reading a month
//! of alerts for each request.
//!
//! The log is alerts.jsonl and, in a daemon's folder, its rotated parts (`alerts.00000001.jsonl`, ...,
//! [`RotatedLog`]), read as one. It only grows at its end (the engine appends; a rotation renames the
//! active file without moving a byte), so an index is built once and extended on each query: every
//! [`BLOCK`] lines of a part a checkpoint holds the byte offset and the latest `start` of all lines before
//! it in the whole log. A query from time S starts at the last checkpoint whose latest start is before S
//! (every line before it started earlier), and a query for the latest alerts reads blocks backwards from
//! the end. The index is 1/1024 of the lines (about 300 entries a month).
//!
//! Each block also records what its lines hold: the earliest and latest `start`, and which (truck, kind)
//! pairs occur, as bits over the pairs of the whole log. A query reads only the blocks that can hold a
//! match, so a filter that matches nothing (a truck or kind never seen, a pair that never occurs, a time
//! outside the log) reads no line at all, however long the log.
//!
//! A place in the log, the `next` of a page, is one number: (part - 1) × 2^40 + the byte offset in the
//! part, so a folder with one file has plain byte offsets.

use std::borrow::Cow;
use std::collections::HashMap;
use std::fs::File;
use std::io::{BufRead, BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;

use haulmon_engine::sink::rotated::RotatedLog;

/// Lines per index block.
const BLOCK: u64 = 1024;

/// Bits of a position that hold the offset in its part (a part is at most 1 TiB).
const OFFSET_BITS: u32 = 40;

/// One query. Times compare as the alert's `start` (UTC, `format_utc_ms`): `since` inclusive, `until`
/// exclusive.
#[derive(Debug, Clone, Default)]
pub struct AlertQuery {
    pub since: Option<String>,
    pub until: Option<String>,
    pub truck: Option<String>,
    pub kind: Option<String>,
    pub limit: usize,
    /// Continue from this place in the log (the `next` of the previous page).
    pub from: Option<u64>,
}

/// A page of alerts (each one line of alerts.jsonl, as written) and where the next page starts.
#[derive(Debug, Default)]
pub struct AlertPage {
    pub alerts: Vec<String>,
    /// The place to pass as `from` for the next page; None when this page reached the end.
    pub next: Option<u64>,
}

#[derive(Debug, thiserror::Error)]
pub enum AlertLogError {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("`from` {0} is not the start of a line of the alerts log (or its part was deleted)")]
    BadOffset(u64),
}

/// [`BLOCK`] lines of a part (the last block of the active file: the lines so far).
#[derive(Debug, Clone)]
struct Block {
    /// Offset of its first line in the part.
    start: u64,
    /// The latest start of the lines before it in the whole log.
    latest_before: String,
    /// The earliest and latest start of its own lines.
    first: String,
    last: String,
    /// The (truck, kind) pairs of its lines: bit i is [`Index::pairs`] entry i.
    pairs: Bits,
}

/// A set of small numbers.
#[derive(Debug, Clone, Default)]
struct Bits(Vec<u64>);

impl Bits {
    fn insert(&mut self, i: usize) {
        if self.0.len() <= i / 64 {
            self.0.resize(i / 64 + 1, 0);
        }
        self.0[i / 64] |= 1 << (i % 64);
    }

    fn meets(&self, other: &Bits) -> bool {
        self.0.iter().zip(&other.0).any(|(a, b)| a & b != 0)
    }

    fn is_empty(&self) -> bool {
        self.0.iter().all(|w| *w == 0)
    }
}

/// The index of one part of the log.
#[derive(Debug, Clone)]
struct PartIndex {
    number: u64,
    active: bool,
    /// Indexed to its end after its rotation: it does not change any more.
    sealed: bool,
    blocks: Vec<Block>,
    /// Bytes indexed: the end of the last whole line seen.
    end: u64,
    lines: u64,
}

impl PartIndex {
    /// Where block `i` ends: the next one's start, or the indexed end.
    fn block_end(&self, i: usize) -> u64 {
        self.blocks.get(i + 1).map_or(self.end, |b| b.start)
    }
}

#[derive(Debug, Default)]
struct Index {
    parts: Vec<PartIndex>,
    latest: String,
    /// Every (truck, kind) pair seen in the log, numbered in order of first sight.
    pairs: HashMap<(String, String), usize>,
}

impl Index {
    /// The pairs a query's truck and kind admit; None without either filter (every line can match).
    fn wanted(&self, q: &AlertQuery) -> Option<Bits> {
        if q.truck.is_none() && q.kind.is_none() {
            return None;
        }
        let mut bits = Bits::default();
        for ((truck, kind), &i) in &self.pairs {
            if q.truck.as_ref().is_none_or(|t| t == truck)
                && q.kind.as_ref().is_none_or(|k| k == kind)
            {
                bits.insert(i);
            }
        }
        Some(bits)
    }
}

pub struct AlertLog {
    log: RotatedLog,
    index: Mutex<Index>,
    /// Bytes of alert lines read to answer queries (not to index them).
    scanned: AtomicU64,
}

#[derive(serde::Deserialize)]
struct Head<'a> {
    #[serde(borrow, default)]
    start: Cow<'a, str>,
    #[serde(borrow, default)]
    truck: Cow<'a, str>,
    #[serde(borrow, default)]
    kind: Cow<'a, str>,
}

fn head(line: &str) -> Head<'_> {
    // A line the engine wrote is always an alert; anything else (a hand edit) matches no filter.
    serde_json::from_str(line).unwrap_or(Head {
        start: Cow::Borrowed(""),
        truck: Cow::Borrowed(""),
        kind: Cow::Borrowed(""),
    })
}

fn position(part: u64, offset: u64) -> u64 {
    ((part - 1) << OFFSET_BITS) | offset
}

fn split(position: u64) -> (u64, u64) {
    (
        (position >> OFFSET_BITS) + 1,
        position & ((1 << OFFSET_BITS) - 1),
    )
}

/// Whether block `b` may hold a line `q` matches: a (truck, kind) pair `wanted` admits (None: any), and
/// starts that reach into [since, until).
fn can_match(b: &Block, q: &AlertQuery, wanted: Option<&Bits>) -> bool {
    wanted.is_none_or(|w| b.pairs.meets(w))
        && q.since.as_deref().is_none_or(|s| *b.last >= *s)
        && q.until.as_deref().is_none_or(|u| *b.first < *u)
}

impl AlertQuery {
    fn matches(&self, h: &Head) -> bool {
        self.since.as_deref().is_none_or(|s| *h.start >= *s)
            && self.until.as_deref().is_none_or(|u| *h.start < *u)
            && self.truck.as_deref().is_none_or(|t| h.truck == t)
            && self.kind.as_deref().is_none_or(|k| h.kind == k)
    }
}

impl AlertLog {
    /// The log whose active file is `path` (`out/alerts.jsonl`).
    pub fn new(path: &Path) -> AlertLog {
        AlertLog {
            log: RotatedLog::at(path),
            index: Mutex::new(Index::default()),
            scanned: AtomicU64::new(0),
        }
    }

    /// Bytes of the log read to answer queries so far, besides indexing each line once as it arrives.
    pub fn bytes_scanned(&self) -> u64 {
        self.scanned.load(Ordering::Relaxed)
    }

    fn io<'a>(&self, path: &'a Path) -> impl Fn(std::io::Error) -> AlertLogError + 'a {
        move |source| AlertLogError::Io {
            path: path.to_path_buf(),
            source,
        }
    }

    fn open_part(&self, number: u64, active: bool) -> Result<Option<File>, AlertLogError> {
        self.log
            .open_part(number, active)
            .map_err(self.io(&self.log.part_path(number)))
    }

    /// Index what the engine appended since the last query (whole lines only), and the parts rotated or
    /// deleted since.
    fn extend(&self, index: &mut Index) -> Result<(), AlertLogError> {
        let dir = self.log.active_path();
        let listing = self.log.parts().map_err(self.io(&dir))?;
        let first = listing.first().map_or(1, |p| p.number);
        index.parts.retain(|p| p.number >= first);
        for part in &listing {
            let at = match index.parts.iter().position(|p| p.number == part.number) {
                Some(at) => at,
                None => {
                    index.parts.push(PartIndex {
                        number: part.number,
                        active: part.active,
                        sealed: false,
                        blocks: Vec::new(),
                        end: 0,
                        lines: 0,
                    });
                    index.parts.sort_by_key(|p| p.number);
                    index
                        .parts
                        .iter()
                        .position(|p| p.number == part.number)
                        .unwrap()
                }
            };
            let Index {
                parts,
                latest,
                pairs,
            } = index;
            let p = &mut parts[at];
            p.active = part.active;
            if p.sealed {
                continue;
            }
            let Some(mut file) = self.open_part(part.number, part.active)? else {
                continue;
            };
            let path = if part.active { &dir } else { &part.path };
            let len = file.metadata().map_err(self.io(path))?.len();
            if len < p.end {
                // Replaced by a shorter file (a replay rewrote the folder): start over.
                *index = Index::default();
                return self.extend(index);
            }
            file.seek(SeekFrom::Start(p.end)).map_err(self.io(path))?;
            let mut r = BufReader::new(file.take(len - p.end));
            let mut line = String::new();
            loop {
                line.clear();
                let n = r.read_line(&mut line).map_err(self.io(path))?;
                if n == 0 || !line.ends_with('\n') {
                    break;
                }
                let h = head(&line);
                if p.lines.is_multiple_of(BLOCK) {
                    p.blocks.push(Block {
                        start: p.end,
                        latest_before: latest.clone(),
                        first: h.start.to_string(),
                        last: h.start.to_string(),
                        pairs: Bits::default(),
                    });
                }
                let block = p.blocks.last_mut().expect("a block was just begun");
                if *h.start < *block.first {
                    block.first = h.start.to_string();
                }
                if *h.start > *block.last {
                    block.last = h.start.to_string();
                }
                let next = pairs.len();
                let pair = *pairs
                    .entry((h.truck.into_owned(), h.kind.into_owned()))
                    .or_insert(next);
                block.pairs.insert(pair);
                if *h.start > **latest {
                    *latest = h.start.into_owned();
                }
                p.end += n as u64;
                p.lines += 1;
            }
            p.sealed = !part.active;
        }
        Ok(())
    }

    /// Matching lines from `from` (a position) on, at most `limit` of them, over the parts in `parts`
    /// up to each one's indexed end; returns them and the position after the last line read. Blocks
    /// that cannot hold a match (`can_match`) are passed over unread.
    fn scan(
        &self,
        parts: &[PartIndex],
        from: u64,
        q: &AlertQuery,
        wanted: Option<&Bits>,
        limit: usize,
    ) -> Result<(Vec<String>, u64), AlertLogError> {
        let (from_part, from_offset) = split(from);
        let (mut out, mut at) = (Vec::new(), from);
        for p in parts.iter().filter(|p| p.number >= from_part) {
            let start = if p.number == from_part {
                from_offset
            } else {
                0
            };
            for (i, b) in p.blocks.iter().enumerate() {
                let end = p.block_end(i);
                if end <= start || !can_match(b, q, wanted) {
                    continue;
                }
                let offset = self.read_lines(p, b.start.max(start), end, q, limit, &mut out)?;
                if out.len() >= limit {
                    return Ok((out, position(p.number, offset)));
                }
            }
            at = position(p.number, p.end.max(start));
        }
        Ok((out, at))
    }

    /// Matching lines of part `p` between offsets `from` and `to` (line starts) onto `out` until it
    /// holds `limit`; returns the offset after the last line read.
    fn read_lines(
        &self,
        p: &PartIndex,
        from: u64,
        to: u64,
        q: &AlertQuery,
        limit: usize,
        out: &mut Vec<String>,
    ) -> Result<u64, AlertLogError> {
        let Some(mut file) = self.open_part(p.number, p.active)? else {
            return Ok(to);
        };
        let path = self.log.part_path(p.number);
        file.seek(SeekFrom::Start(from)).map_err(self.io(&path))?;
        let mut r = BufReader::new(file.take(to - from));
        let (mut offset, mut line) = (from, String::new());
        while out.len() < limit {
            line.clear();
            let n = r.read_line(&mut line).map_err(self.io(&path))?;
            if n == 0 {
                break;
            }
            offset += n as u64;
            let text = line.trim_end();
            if !text.is_empty() && q.matches(&head(text)) {
                out.push(text.to_string());
            }
        }
        self.scanned.fetch_add(offset - from, Ordering::Relaxed);
        Ok(offset)
    }

    /// The alerts `q` asks for. With `since` or `from`: the first `limit` matches from there on, in
    /// log order, and `next` to continue. Without either: the latest `limit` matches (the dashboard's
    /// list), oldest first.
    pub fn query(&self, q: &AlertQuery) -> Result<AlertPage, AlertLogError> {
        let mut index = self.index.lock().unwrap_or_else(|p| p.into_inner());
        self.extend(&mut index)?;
        let Some(last) = index.parts.last() else {
            return Ok(AlertPage::default());
        };
        let end = position(last.number, last.end);
        if let Some(from) = q.from {
            let (part, offset) = split(from);
            let known = index.parts.iter().find(|p| p.number == part);
            let line_start = match known {
                Some(p) if offset <= p.end => offset == 0 || self.after_newline(p, offset)?,
                _ => false,
            };
            if !line_start {
                return Err(AlertLogError::BadOffset(from));
            }
        }
        let wanted = index.wanted(q);
        let never = wanted.as_ref().is_some_and(Bits::is_empty)
            || q.since.as_deref().is_some_and(|s| *s > *index.latest)
            || matches!((&q.since, &q.until), (Some(s), Some(u)) if s >= u);
        if never {
            // No line of the log can match (a truck, kind or pair never seen, a time after them all):
            // answered from the index alone.
            return Ok(AlertPage::default());
        }
        let parts = index.parts.clone();
        if q.from.is_some() || q.since.is_some() {
            let start = match (q.from, &q.since) {
                (Some(from), _) => from,
                (None, Some(since)) => parts
                    .iter()
                    .flat_map(|p| {
                        p.blocks
                            .iter()
                            .map(|b| (position(p.number, b.start), &b.latest_before))
                    })
                    .rev()
                    .find(|(_, latest)| *latest < since)
                    .map_or(position(parts[0].number, 0), |(at, _)| at),
                (None, None) => 0,
            };
            drop(index);
            let (alerts, at) = self.scan(&parts, start, q, wanted.as_ref(), q.limit)?;
            let next = (alerts.len() == q.limit && at < end).then_some(at);
            return Ok(AlertPage { alerts, next });
        }
        drop(index);
        // The latest matches: blocks from the end backwards until there are enough.
        let mut found: Vec<String> = Vec::new();
        'parts: for p in parts.iter().rev() {
            for (i, b) in p.blocks.iter().enumerate().rev() {
                if !can_match(b, q, wanted.as_ref()) {
                    continue;
                }
                let mut block = Vec::new();
                self.read_lines(p, b.start, p.block_end(i), q, usize::MAX, &mut block)?;
                block.append(&mut found);
                found = block;
                if found.len() >= q.limit {
                    break 'parts;
                }
            }
        }
        let skip = found.len().saturating_sub(q.limit);
        found.drain(..skip);
        Ok(AlertPage {
            alerts: found,
            next: None,
        })
    }

    fn after_newline(&self, part: &PartIndex, at: u64) -> Result<bool, AlertLogError> {
        let path = self.log.part_path(part.number);
        let Some(mut file) = self.open_part(part.number, part.active)? else {
            return Ok(false);
        };
        let mut b = [0u8; 1];
        file.seek(SeekFrom::Start(at - 1)).map_err(self.io(&path))?;
        file.read_exact(&mut b).map_err(self.io(&path))?;
        Ok(b[0] == b'\n')
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn line(i: u64, truck: &str, kind: &str) -> String {
        // Starts out of order by a little, as the engine's emission (events close after they start).
        let ms = i * 1000 + if i.is_multiple_of(3) { 1500 } else { 0 };
        format!(
            "{{\"id\":\"a{i}\",\"kind\":\"{kind}\",\"truck\":\"{truck}\",\"start\":\"{}\"}}\n",
            haulmon_core_time(ms as i64)
        )
    }

    fn haulmon_core_time(ms: i64) -> String {
        // Same fixed-width form as the engine's format_utc_ms, enough for ordering.
        format!("2019-07-01T00:00:{:013}Z", ms)
    }

    /// Every page and filter against a plain filter over all lines (the oracle), across block edges.
    #[test]
    fn pages_and_filters_agree_with_a_full_scan() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("alerts.jsonl");
        let mut f = File::create(&path).unwrap();
        let all: Vec<String> = (0..3000)
            .map(|i| {
                line(
                    i,
                    ["T1", "T2", "T3"][i as usize % 3],
                    ["rack", "roll"][i as usize % 2],
                )
            })
            .collect();
        for l in &all[..2500] {
            f.write_all(l.as_bytes()).unwrap();
        }
        let log = AlertLog::new(&path);
        let oracle = |q: &AlertQuery, upto: usize| -> Vec<String> {
            all[..upto]
                .iter()
                .map(|l| l.trim_end().to_string())
                .filter(|l| q.matches(&head(l)))
                .collect()
        };
        let q = AlertQuery {
            since: Some(haulmon_core_time(1_100_000)),
            until: Some(haulmon_core_time(2_300_000)),
            truck: Some("T2".into()),
            limit: 100,
            ..Default::default()
        };
        let mut got = Vec::new();
        let mut page = log.query(&q).unwrap();
        loop {
            got.append(&mut page.alerts);
            let Some(next) = page.next else { break };
            page = log
                .query(&AlertQuery {
                    from: Some(next),
                    ..q.clone()
                })
                .unwrap();
        }
        assert_eq!(got, oracle(&q, 2500));
        // The latest matches, then more lines appended (and one half-written, not yet shown).
        let latest = AlertQuery {
            kind: Some("roll".into()),
            limit: 700,
            ..Default::default()
        };
        let want = oracle(&latest, 2500);
        assert_eq!(log.query(&latest).unwrap().alerts, want[want.len() - 700..]);
        for l in &all[2500..] {
            f.write_all(l.as_bytes()).unwrap();
        }
        f.write_all(b"{\"id\":\"half").unwrap();
        let want = oracle(&latest, 3000);
        assert_eq!(log.query(&latest).unwrap().alerts, want[want.len() - 700..]);
        // An offset inside a line is refused.
        assert!(matches!(
            log.query(&AlertQuery {
                from: Some(5),
                limit: 1,
                ..Default::default()
            }),
            Err(AlertLogError::BadOffset(5))
        ));
    }

    /// A filter that matches nothing is answered from the index: no line is read, however often it is
    /// asked (at 0bddbb9 each such request read the whole log, 0.12 s at 105 MB). A filter that matches
    /// a few lines reads only the blocks that hold them, and every answer agrees with a full scan.
    #[test]
    fn filters_that_match_nothing_read_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("alerts.jsonl");
        let mut f = File::create(&path).unwrap();
        // T1..T3 raise rack and roll alerts; T9 raises one `pitch` alert, in line 4000 of 6000.
        let all: Vec<String> = (0..6000)
            .map(|i| match i {
                4000 => line(i, "T9", "pitch"),
                _ => line(
                    i,
                    ["T1", "T2", "T3"][i as usize % 3],
                    ["rack", "roll"][i as usize % 2],
                ),
            })
            .collect();
        all.iter().for_each(|l| f.write_all(l.as_bytes()).unwrap());
        let log = AlertLog::new(&path);
        let oracle = |q: &AlertQuery| -> Vec<String> {
            all.iter()
                .map(|l| l.trim_end().to_string())
                .filter(|l| q.matches(&head(l)))
                .collect()
        };
        let q = |truck: Option<&str>, kind: Option<&str>| AlertQuery {
            truck: truck.map(String::from),
            kind: kind.map(String::from),
            limit: 100,
            ..Default::default()
        };
        let nothing = [
            q(Some("T404"), None),
            q(None, Some("no-such-kind")),
            // Both seen, never together.
            q(Some("T9"), Some("rack")),
            q(Some("T1"), Some("pitch")),
            AlertQuery {
                since: Some(haulmon_core_time(7_000_000)),
                ..q(None, None)
            },
            AlertQuery {
                until: Some(haulmon_core_time(0)),
                ..q(Some("T1"), None)
            },
            AlertQuery {
                from: Some(0),
                ..q(Some("T404"), None)
            },
        ];
        for round in 0..3 {
            for n in &nothing {
                let page = log.query(n).unwrap();
                assert!(page.alerts.is_empty() && page.next.is_none(), "{n:?}");
            }
            assert_eq!(log.bytes_scanned(), 0, "round {round}");
        }
        // T9's one alert: its block only (1/6 of the log), from the latest end and from the start.
        for from in [None, Some(0)] {
            let one = AlertQuery {
                from,
                ..q(Some("T9"), None)
            };
            let before = log.bytes_scanned();
            assert_eq!(log.query(&one).unwrap().alerts, oracle(&one));
            let read = log.bytes_scanned() - before;
            let size = std::fs::metadata(&path).unwrap().len();
            assert!(read > 0 && read < size / 5, "read {read} of {size} bytes");
        }
        // Lines appended later are indexed as they come: a pair new to the log is found, and one
        // still absent reads nothing.
        f.write_all(line(6000, "T404", "rack").as_bytes()).unwrap();
        assert_eq!(log.query(&nothing[0]).unwrap().alerts.len(), 1);
        let before = log.bytes_scanned();
        assert!(log.query(&nothing[2]).unwrap().alerts.is_empty());
        assert_eq!(log.bytes_scanned(), before);
    }

    /// The log across rotated parts reads as one file: pages by `from` and by `since` and the latest
    /// matches agree with a scan of all lines, and a `next` taken before a rotation stays valid after it.
    #[test]
    fn rotated_parts_read_as_one_log() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("alerts.jsonl");
        let rotated = RotatedLog::at(&path);
        let all: Vec<String> = (0..5000)
            .map(|i| {
                line(
                    i,
                    ["T1", "T2"][i as usize % 2],
                    ["rack", "roll"][i as usize % 2],
                )
            })
            .collect();
        // Parts of 1,500 and 1,800 lines (past block edges), then the active file.
        let append = |lines: &[String]| {
            let mut f = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(&path)
                .unwrap();
            lines
                .iter()
                .for_each(|l| f.write_all(l.as_bytes()).unwrap());
        };
        append(&all[..1500]);
        rotated.rotate().unwrap();
        append(&all[1500..3300]);
        let log = AlertLog::new(&path);
        let q = AlertQuery {
            kind: Some("rack".into()),
            limit: 333,
            from: Some(0),
            ..Default::default()
        };
        let first = log.query(&q).unwrap();
        rotated.rotate().unwrap();
        append(&all[3300..]);
        let oracle = |q: &AlertQuery| -> Vec<String> {
            all.iter()
                .map(|l| l.trim_end().to_string())
                .filter(|l| q.matches(&head(l)))
                .collect()
        };
        let mut got = first.alerts;
        let mut next = first.next;
        while let Some(from) = next {
            let page = log
                .query(&AlertQuery {
                    from: Some(from),
                    ..q.clone()
                })
                .unwrap();
            got.extend(page.alerts);
            next = page.next;
        }
        assert_eq!(got, oracle(&q));
        let since = AlertQuery {
            since: Some(haulmon_core_time(2_000_000)),
            limit: 10,
            ..Default::default()
        };
        assert_eq!(log.query(&since).unwrap().alerts, oracle(&since)[..10]);
        let latest = AlertQuery {
            truck: Some("T2".into()),
            limit: 1600,
            ..Default::default()
        };
        let want = oracle(&latest);
        assert_eq!(
            log.query(&latest).unwrap().alerts,
            want[want.len() - 1600..]
        );
        // The oldest part deleted: its places are refused, the rest still reads.
        std::fs::remove_file(rotated.part_path(1)).unwrap();
        assert!(matches!(
            log.query(&AlertQuery {
                from: Some(0),
                limit: 1,
                ..Default::default()
            }),
            Err(AlertLogError::BadOffset(0))
        ));
        let all_left = AlertQuery {
            limit: 5000,
            ..Default::default()
        };
        assert_eq!(log.query(&all_left).unwrap().alerts.len(), 3500);
    }
}
