//! `GET /api/alerts`: pages of alerts.jsonl, filtered by time, truck and kind, without reading a month
//! of alerts for each request.
//!
//! The file only grows (the engine appends), so an index is built once and extended on each query: every
//! [`BLOCK`] lines a checkpoint holds the byte offset and the latest `start` of all lines before it. A
//! query from time S starts at the last checkpoint whose latest start is before S (every line before it
//! started earlier), and a query for the latest alerts reads blocks backwards from the end. The index is
//! 1/1024 of the lines (about 300 entries a month).

use std::borrow::Cow;
use std::fs::File;
use std::io::{BufRead, BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// Lines per index block.
const BLOCK: u64 = 1024;

/// One query. Times compare as the alert's `start` (UTC, `format_utc_ms`): `since` inclusive, `until`
/// exclusive.
#[derive(Debug, Clone, Default)]
pub struct AlertQuery {
    pub since: Option<String>,
    pub until: Option<String>,
    pub truck: Option<String>,
    pub kind: Option<String>,
    pub limit: usize,
    /// Continue from this byte offset (the `next` of the previous page).
    pub from: Option<u64>,
}

/// A page of alerts (each one line of alerts.jsonl, as written) and where the next page starts.
#[derive(Debug, Default)]
pub struct AlertPage {
    pub alerts: Vec<String>,
    /// Byte offset to pass as `from` for the next page; None when this page reached the end.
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
    #[error("`from` {0} is not the start of a line of alerts.jsonl")]
    BadOffset(u64),
}

#[derive(Debug, Default)]
struct Index {
    /// (offset of the block's first line, latest start of the lines before it).
    checkpoints: Vec<(u64, String)>,
    /// Bytes indexed: the end of the last whole line seen.
    end: u64,
    lines: u64,
    latest: String,
}

pub struct AlertLog {
    path: PathBuf,
    index: Mutex<Index>,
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

impl AlertQuery {
    fn matches(&self, h: &Head) -> bool {
        self.since.as_deref().is_none_or(|s| *h.start >= *s)
            && self.until.as_deref().is_none_or(|u| *h.start < *u)
            && self.truck.as_deref().is_none_or(|t| h.truck == t)
            && self.kind.as_deref().is_none_or(|k| h.kind == k)
    }
}

impl AlertLog {
    pub fn new(path: &Path) -> AlertLog {
        AlertLog {
            path: path.to_path_buf(),
            index: Mutex::new(Index::default()),
        }
    }

    fn io(&self) -> impl Fn(std::io::Error) -> AlertLogError + '_ {
        move |source| AlertLogError::Io {
            path: self.path.clone(),
            source,
        }
    }

    fn open(&self) -> Result<Option<File>, AlertLogError> {
        match File::open(&self.path) {
            Ok(f) => Ok(Some(f)),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(self.io()(e)),
        }
    }

    /// Index what the engine appended since the last query (whole lines only).
    fn extend(&self, index: &mut Index, file: &mut File) -> Result<(), AlertLogError> {
        let len = file.metadata().map_err(self.io())?.len();
        if len < index.end {
            *index = Index::default(); // replaced by a shorter file: start over
        }
        file.seek(SeekFrom::Start(index.end)).map_err(self.io())?;
        let mut r = BufReader::new(file.take(len - index.end));
        let mut line = String::new();
        loop {
            line.clear();
            let n = r.read_line(&mut line).map_err(self.io())?;
            if n == 0 || !line.ends_with('\n') {
                return Ok(());
            }
            if index.lines.is_multiple_of(BLOCK) {
                index.checkpoints.push((index.end, index.latest.clone()));
            }
            let h = head(&line);
            if *h.start > *index.latest {
                index.latest = h.start.into_owned();
            }
            index.end += n as u64;
            index.lines += 1;
        }
    }

    /// Matching lines in [from, to), at most `limit` of them; returns them and the offset after the last.
    fn scan(
        &self,
        file: &mut File,
        from: u64,
        to: u64,
        q: &AlertQuery,
        limit: usize,
    ) -> Result<(Vec<String>, u64), AlertLogError> {
        file.seek(SeekFrom::Start(from)).map_err(self.io())?;
        let mut r = BufReader::new(file.take(to - from));
        let (mut out, mut at, mut line) = (Vec::new(), from, String::new());
        while out.len() < limit {
            line.clear();
            let n = r.read_line(&mut line).map_err(self.io())?;
            if n == 0 {
                break;
            }
            at += n as u64;
            let text = line.trim_end();
            if !text.is_empty() && q.matches(&head(text)) {
                out.push(text.to_string());
            }
        }
        Ok((out, at))
    }

    /// The alerts `q` asks for. With `since` or `from`: the first `limit` matches from there on, in
    /// file order, and `next` to continue. Without either: the latest `limit` matches (the dashboard's
    /// list), oldest first.
    pub fn query(&self, q: &AlertQuery) -> Result<AlertPage, AlertLogError> {
        let Some(mut file) = self.open()? else {
            return Ok(AlertPage::default());
        };
        let mut index = self.index.lock().unwrap_or_else(|p| p.into_inner());
        self.extend(&mut index, &mut file)?;
        let end = index.end;
        if let Some(from) = q.from {
            if from > end || (from > 0 && !self.after_newline(&mut file, from)?) {
                return Err(AlertLogError::BadOffset(from));
            }
        }
        if q.from.is_some() || q.since.is_some() {
            let start = match (q.from, &q.since) {
                (Some(from), _) => from,
                (None, Some(since)) => index
                    .checkpoints
                    .iter()
                    .rev()
                    .find(|(_, latest)| latest < since)
                    .map_or(0, |(at, _)| *at),
                (None, None) => 0,
            };
            drop(index);
            let (alerts, at) = self.scan(&mut file, start, end, q, q.limit)?;
            let next = (alerts.len() == q.limit && at < end).then_some(at);
            return Ok(AlertPage { alerts, next });
        }
        // The latest matches: blocks from the end backwards until there are enough.
        let starts: Vec<u64> = index.checkpoints.iter().map(|(at, _)| *at).collect();
        drop(index);
        let mut found: Vec<String> = Vec::new();
        let mut block_end = end;
        for &block_start in starts.iter().rev() {
            let (mut block, _) = self.scan(&mut file, block_start, block_end, q, usize::MAX)?;
            block.append(&mut found);
            found = block;
            if found.len() >= q.limit {
                break;
            }
            block_end = block_start;
        }
        let skip = found.len().saturating_sub(q.limit);
        found.drain(..skip);
        Ok(AlertPage {
            alerts: found,
            next: None,
        })
    }

    fn after_newline(&self, file: &mut File, at: u64) -> Result<bool, AlertLogError> {
        let mut b = [0u8; 1];
        file.seek(SeekFrom::Start(at - 1)).map_err(self.io())?;
        file.read_exact(&mut b).map_err(self.io())?;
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
}
