//! Alerts as JSON Lines (alerts.jsonl). The record layout is a stable interface: docs/OUTPUTS.md.
//!
//! The id is `{site}-{truck}-{kind}-{start_ms}`: unique (one event of a kind per truck can start at a given
//! millisecond), stable across reruns of the same input, and readable by a person on the radio.

use std::path::Path;

use serde::Serialize;

use super::held::HeldFile;
use super::rotated::{RotatedLog, Rotation};
use crate::analyze::{Detail, Event};
use haulmon_core::fleet::Fleet;
use haulmon_core::sample::Position;
use haulmon_core::time::format_utc_ms;

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct AlertRecord {
    pub id: String,
    pub site: String,
    pub kind: &'static str,
    pub severity: &'static str,
    pub truck: String,
    pub model: String,
    pub start: String,
    pub end: String,
    pub duration_s: f64,
    pub samples: u32,
    pub peak: f64,
    pub peak_time: String,
    pub threshold: f64,
    pub unit: &'static str,
    /// Position at the peak (or at the start of a haul cycle); null when the log has none.
    pub position: Option<Position>,
    pub load_state: &'static str,
    pub payload_t: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub strut: Option<&'static str>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rated_payload_t: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub payload_ratio: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mean_roll_kpa: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mean_pitch_kpa: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub heavy_side: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub predictor_rmse_kpa: Option<f64>,
}

/// Count one alert of `kind` (the summary's `alerts_by_kind`); a kind's key is allocated once, not per
/// alert.
pub fn count_kind(by_kind: &mut std::collections::BTreeMap<String, u64>, kind: &str) {
    match by_kind.get_mut(kind) {
        Some(n) => *n += 1,
        None => {
            by_kind.insert(kind.to_string(), 1);
        }
    }
}

/// Round to a fixed number of decimals so outputs do not carry f32 noise digits.
pub fn round(v: f64, decimals: i32) -> f64 {
    let f = 10f64.powi(decimals);
    (v * f).round() / f
}

/// An event's alert id: `{site}-{truck}-{kind}-{start_ms}`.
pub fn alert_id(site: &str, truck: &str, e: &Event) -> String {
    alert_id_of(site, truck, e.kind, e.start_ms)
}

/// The alert id of an event of `kind` by `truck` that started at `start_ms` (as [`alert_id`]).
pub fn alert_id_of(
    site: &str,
    truck: &str,
    kind: crate::analyze::EventKind,
    start_ms: i64,
) -> String {
    format!("{site}-{truck}-{}-{start_ms}", kind.as_str())
}

impl AlertRecord {
    pub fn from_event(e: &Event, fleet: &Fleet, site: &str) -> AlertRecord {
        let truck = fleet.name_of(e.truck).to_string();
        let mut r = AlertRecord {
            id: alert_id(site, &truck, e),
            site: site.to_string(),
            kind: e.kind.as_str(),
            severity: e.severity.as_str(),
            model: fleet.model_name_of(e.truck).to_string(),
            truck,
            start: format_utc_ms(e.start_ms),
            end: format_utc_ms(e.end_ms),
            duration_s: (e.end_ms - e.start_ms) as f64 / 1000.0,
            samples: e.samples,
            peak: round(e.peak, 2),
            peak_time: format_utc_ms(e.peak_ms),
            threshold: round(e.threshold, 2),
            unit: e.unit,
            position: (!e.position.is_none()).then_some(e.position),
            load_state: e.load.as_str(),
            payload_t: round(e.payload_t, 2),
            strut: None,
            rated_payload_t: None,
            payload_ratio: None,
            mean_roll_kpa: None,
            mean_pitch_kpa: None,
            heavy_side: None,
            predictor_rmse_kpa: None,
        };
        match &e.detail {
            Detail::None => {}
            Detail::Strut { strut } => r.strut = Some(strut),
            Detail::Payload { rated_t, ratio, .. } => {
                r.rated_payload_t = Some(*rated_t);
                r.payload_ratio = Some(round(*ratio, 4));
            }
            Detail::Imbalance {
                mean_roll_kpa,
                mean_pitch_kpa,
                heavy_side,
            } => {
                r.mean_roll_kpa = Some(round(*mean_roll_kpa, 2));
                r.mean_pitch_kpa = Some(round(*mean_pitch_kpa, 2));
                r.heavy_side = Some(heavy_side.clone());
            }
            Detail::Residual { rmse_kpa } => r.predictor_rmse_kpa = Some(*rmse_kpa),
        }
        r
    }
}

/// alerts.jsonl (or another JSON Lines file of the alert stream). Lines wait in memory until the file
/// takes them ([`HeldFile`]): a full disk delays them, whole and in order, and loses none.
pub struct AlertWriter {
    out: HeldFile,
    pub written: u64,
}

impl AlertWriter {
    pub fn create(path: &Path) -> std::io::Result<AlertWriter> {
        Ok(AlertWriter {
            out: HeldFile::new(std::fs::File::create(path)?),
            written: 0,
        })
    }

    /// Open for appending (the live daemon keeps one alerts.jsonl across restarts).
    pub fn append(path: &Path) -> std::io::Result<AlertWriter> {
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)?;
        Ok(AlertWriter {
            out: HeldFile::new(file),
            written: 0,
        })
    }

    /// Hand what was written to the OS, so a killed process loses none of it. On an error (a full
    /// disk) the lines the file did not take stay held for the next flush.
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }

    pub fn sync(&mut self) -> std::io::Result<()> {
        self.out.sync()
    }

    /// Bytes of lines written but not yet taken by the file (a full disk).
    pub fn held_bytes(&self) -> usize {
        self.out.held_bytes()
    }

    /// One JSON line: an [`AlertRecord`], or another record of the alert stream (the daemon's
    /// `ingest_gap` records in ingest_gaps.jsonl).
    /// The line is held whole (a record that does not serialise leaves nothing behind); a failure to
    /// hand held lines to the file shows at the next flush.
    pub fn write<T: Serialize>(&mut self, r: &T) -> std::io::Result<()> {
        let buf = self.out.buffer();
        let start = buf.len();
        if let Err(e) = serde_json::to_writer(&mut *buf, r) {
            buf.truncate(start);
            return Err(e.into());
        }
        buf.push(b'\n');
        self.written += 1;
        // Some 0.8 MB of lines: start their write-back, so that a sync waits for little.
        if self.written.is_multiple_of(2048) {
            super::write_back::start_write_back(self.out.file(), 0);
        }
        self.out.record_done();
        Ok(())
    }

    /// One line that `write` puts into the buffer itself (a record written by hand, minutes.jsonl);
    /// the newline is added here.
    pub fn write_line(&mut self, write: impl FnOnce(&mut Vec<u8>)) {
        let buf = self.out.buffer();
        write(buf);
        buf.push(b'\n');
        self.written += 1;
        if self.written.is_multiple_of(2048) {
            super::write_back::start_write_back(self.out.file(), 0);
        }
        self.out.record_done();
    }

    /// Bytes in the file, after handing it what is buffered.
    pub fn bytes(&mut self) -> std::io::Result<u64> {
        self.out.flush()?;
        Ok(self.out.file().metadata()?.len())
    }

    /// Rotate the file at `path` (which this writer appends to) when `when` says so: synced, renamed
    /// to its next part, and a new file opened. Returns the part's number.
    pub fn rotate_if(&mut self, path: &Path, when: Rotation) -> std::io::Result<Option<u64>> {
        if !when.due(self.bytes()?, 0) {
            return Ok(None);
        }
        self.sync()?;
        let part = RotatedLog::at(path).rotate()?;
        *self = AlertWriter::append(path)?;
        Ok(Some(part))
    }

    pub fn finish(mut self) -> std::io::Result<()> {
        self.out.flush()?;
        crate::durable::sync_file(self.out.file(), false)
    }
}
