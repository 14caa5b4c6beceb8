//! What the daemon's logs hold after a snapshot's place: the alert ids written since (the journal after
//! the snapshot may bring them again; they are counted, not written twice) and the rejected rows kept
//! since (rows read = accepted + rejected), read across the logs' rotated parts.

use std::collections::{BTreeMap, HashSet};
use std::io::{BufRead, BufReader, Seek, SeekFrom};

use super::io;
use crate::LiveError;
use haulmon_engine::sink::rotated::{LogPosition, Part, RotatedLog};

/// The parts of a rotated log to read from `from` on (the bytes before `from.offset` in its part are
/// skipped): all of them without a position, or when the position is past the log (parts deleted by
/// hand), which then reads everything that is left.
fn parts_after(log: &RotatedLog, from: Option<LogPosition>) -> Result<Vec<(Part, u64)>, LiveError> {
    let dir = log.active_path();
    let parts = log.parts().map_err(io(&dir))?;
    let active = parts.last().map_or(1, |p| p.number);
    let from = match from {
        Some(p) if p.part > active => {
            tracing::warn!(
                log = %dir.display(),
                part = p.part,
                "the snapshot's place in this log is past its end (files removed?); reading all of it"
            );
            LogPosition::default()
        }
        Some(p) => p,
        None => LogPosition::default(),
    };
    Ok(parts
        .into_iter()
        .filter(|p| p.number >= from.part)
        .map(|p| {
            let skip = if p.number == from.part {
                from.offset
            } else {
                0
            };
            (p, skip)
        })
        .collect())
}

/// The ids of the alerts written after `from` (the snapshot's place in alerts.jsonl; all without one),
/// across its rotated parts, cutting off a last line that a crash left half-written in the active file.
/// Only these can come again from the journal after the snapshot; the set stays as small as one
/// snapshot interval's alerts.
pub(super) fn existing_alert_ids(
    log: &RotatedLog,
    from: Option<LogPosition>,
) -> Result<HashSet<String>, LiveError> {
    existing_keys(log, from, "alerts", &|v| {
        v.get("id").and_then(|i| i.as_str()).map(str::to_string)
    })
}

/// The keys (`id#seq`) of the incident records written after `from` (the snapshot's place in
/// incidents.jsonl), as [`existing_alert_ids`] reads alerts: the journal after the snapshot makes them
/// again, and they are not written twice.
pub(super) fn existing_incident_keys(
    log: &RotatedLog,
    from: Option<LogPosition>,
) -> Result<HashSet<String>, LiveError> {
    existing_keys(log, from, "incidents", &|v| {
        let id = v.get("id")?.as_str()?;
        let seq = v.get("seq")?.as_u64()?;
        Some(format!("{id}#{seq}"))
    })
}

/// The keys (`truck@minute_ms#samples`) of the minute records written after `from` (the snapshot's place in
/// minutes.jsonl): the journal after the snapshot closes those minutes again, and they are not
/// written twice.
pub(super) fn existing_minute_keys(
    log: &RotatedLog,
    from: Option<LogPosition>,
) -> Result<HashSet<String>, LiveError> {
    existing_keys(log, from, "minutes", &|v| {
        let truck = v.get("truck")?.as_str()?;
        let minute = v.get("minute_ms")?.as_i64()?;
        let samples = u32::try_from(v.get("samples")?.as_u64()?).ok()?;
        Some(haulmon_engine::analyze::minutes::record_key(
            truck, minute, samples,
        ))
    })
}

/// The keys `key` takes from each record of a JSON Lines log written after `from`, cutting off a last
/// line that a crash left half-written in the active file.
fn existing_keys(
    log: &RotatedLog,
    from: Option<LogPosition>,
    what: &str,
    key: &dyn Fn(&serde_json::Value) -> Option<String>,
) -> Result<HashSet<String>, LiveError> {
    let mut ids = HashSet::new();
    let parts = parts_after(log, from)?;
    let last = parts.len().saturating_sub(1);
    for (i, (part, skip)) in parts.iter().enumerate() {
        let path = part.path.as_path();
        let Some(mut file) = log.open_part(part.number, part.active).map_err(io(path))? else {
            continue;
        };
        let len = file.metadata().map_err(io(path))?.len();
        let skip = (*skip).min(len);
        file.seek(SeekFrom::Start(skip)).map_err(io(path))?;
        let mut good_len = skip;
        let mut reader = BufReader::new(file);
        let mut line = String::new();
        loop {
            line.clear();
            let n = reader.read_line(&mut line).map_err(io(path))?;
            if n == 0 || !line.ends_with('\n') {
                break;
            }
            match serde_json::from_str::<serde_json::Value>(&line) {
                Ok(v) => match key(&v) {
                    Some(id) => {
                        ids.insert(id);
                    }
                    None => {
                        return Err(LiveError::State(format!(
                            "{}: line without an id; not a haulmon {what} file",
                            path.display()
                        )))
                    }
                },
                Err(e) => {
                    return Err(LiveError::State(format!(
                        "{}: a complete line that is not JSON ({e}); not a haulmon {what} file",
                        path.display()
                    )))
                }
            }
            good_len += n as u64;
        }
        if good_len < len && i == last {
            tracing::warn!(
                file = %path.display(),
                bytes = len - good_len,
                "{what} file ends in a half-written line; cutting it off"
            );
            let f = std::fs::OpenOptions::new()
                .write(true)
                .open(path)
                .map_err(io(path))?;
            f.set_len(good_len).map_err(io(path))?;
        }
    }
    Ok(ids)
}

/// Rejected rows kept in rejected.csv after `from` (the snapshot's place in it; all without one),
/// across its rotated parts, in all and by reason code.
pub(super) fn rejected_counts(
    log: &RotatedLog,
    from: Option<LogPosition>,
) -> Result<(u64, BTreeMap<String, u64>), LiveError> {
    let mut by = BTreeMap::new();
    let mut total = 0;
    for (part, skip) in parts_after(log, from)? {
        let path = part.path;
        let Some(mut file) = log.open_part(part.number, part.active).map_err(io(&path))? else {
            continue;
        };
        // Past the snapshot's place the rows follow at once; from the start, a header comes first.
        file.seek(SeekFrom::Start(skip)).map_err(io(&path))?;
        let mut r = csv::ReaderBuilder::new()
            .has_headers(skip == 0)
            .flexible(true)
            .from_reader(BufReader::new(file));
        for rec in r.records() {
            // A half-written last row (a kill during the write) still counts: the row was seen.
            let Ok(rec) = rec else { continue };
            if let Some(code) = rec.get(2) {
                *by.entry(code.to_string()).or_default() += 1;
                total += 1;
            }
        }
    }
    Ok((total, by))
}

#[cfg(test)]
mod tests {
    use super::*;
    use haulmon_engine::sink::alerts::AlertWriter;
    use haulmon_engine::sink::rotated::Rotation;

    /// From a snapshot's place, the restart reads only what follows it, across rotated parts: the alert
    /// ids after it, and the rejected rows after it (their counts before it are in the snapshot).
    /// Without a place, or with one past the log, everything left is read.
    #[test]
    fn a_restart_reads_the_logs_after_the_snapshots_place_across_parts() {
        use haulmon_engine::sink::rejected::RejectedWriter;
        use haulmon_ingest::{RejectReason, RejectedRow};
        use std::io::Write as _;
        let dir = tempfile::tempdir().unwrap();
        let alerts = RotatedLog::at(&dir.path().join("alerts.jsonl"));
        let rejected = RotatedLog::at(&dir.path().join("rejected.csv"));
        let mut a = AlertWriter::append(&alerts.active_path()).unwrap();
        let mut r = RejectedWriter::append(&rejected.active_path()).unwrap();
        let every = Rotation {
            max_bytes: 0,
            new_day: true,
        };
        let row = |line: u64, reason: RejectReason| RejectedRow {
            file: "f.csv".into(),
            line,
            sample: None,
            reason,
            raw: "1,2".into(),
        };
        let mut at = None;
        for i in 0..6u64 {
            if i == 4 {
                // The snapshot's place: mid-part (part 3 holds line 3), after 4 alerts and 4 rows.
                a.flush().unwrap();
                r.flush().unwrap();
                at = Some((
                    LogPosition {
                        part: alerts.active_number().unwrap(),
                        offset: a.bytes().unwrap(),
                    },
                    LogPosition {
                        part: rejected.active_number().unwrap(),
                        offset: r.bytes().unwrap(),
                    },
                ));
            }
            a.write(&serde_json::json!({ "id": format!("a{i}") }))
                .unwrap();
            let reason = if i % 2 == 0 {
                RejectReason::TimeBackwards {
                    previous_ms: 0,
                    previous: "2019-07-01T00:00:00.000Z".into(),
                }
            } else {
                RejectReason::Duplicate
            };
            r.write(&row(i, reason)).unwrap();
            if i % 2 == 0 {
                a.rotate_if(&alerts.active_path(), every).unwrap();
                r.rotate_if(&rejected.active_path(), every).unwrap();
            }
        }
        a.flush().unwrap();
        r.flush().unwrap();
        // A half-written last alert line is cut off.
        std::fs::OpenOptions::new()
            .append(true)
            .open(alerts.active_path())
            .unwrap()
            .write_all(b"{\"id\":\"a6")
            .unwrap();
        let (at_alerts, at_rejected) = at.unwrap();
        let ids = existing_alert_ids(&alerts, Some(at_alerts)).unwrap();
        let want: HashSet<String> = ["a4", "a5"].map(String::from).into();
        assert_eq!(ids, want);
        assert_eq!(at_alerts.part, 3);
        assert!(at_alerts.offset > 0);
        let (n, by) = rejected_counts(&rejected, Some(at_rejected)).unwrap();
        assert_eq!(n, 2);
        assert_eq!(by["time_backwards"], 1);
        assert_eq!(by["duplicate_row"], 1);
        assert_eq!(rejected_counts(&rejected, None).unwrap().0, 6);
        assert_eq!(existing_alert_ids(&alerts, None).unwrap().len(), 6);
        let past = LogPosition {
            part: 99,
            offset: 0,
        };
        assert_eq!(existing_alert_ids(&alerts, Some(past)).unwrap().len(), 6);
        assert!(std::fs::read_to_string(alerts.active_path())
            .unwrap()
            .ends_with('\n'));
    }
}
