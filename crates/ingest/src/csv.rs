//! Streaming reader for historical VIMS CSV exports (format: replay-data/SCHEMA.md).
//!
//! One [`LogReader`] per file. It reads one record at a time into a reused buffer (constant memory for any
//! file size), maps the configured column names once from the header, converts units to SI at this boundary,
//! and turns every row into either a [`StrutSample`] or a [`RejectReason`]. It never panics on input.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::check::SampleLimits;
use super::records::{Fields, Records};
use super::reject::RejectReason;
use super::source::Source;
use super::timestamp::{trim, TimestampError, TimestampParser};
use haulmon_core::config::Config;
use haulmon_core::fleet::Fleet;
use haulmon_core::sample::{LoadState, PositionKind, StrutSample};

/// Fatal problems with a log file (the run stops): it cannot be opened or read.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    #[error("cannot open log {path}: {source}")]
    Open {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("read error in log {path} after line {line}: {source}")]
    Read {
        path: String,
        line: u64,
        #[source]
        source: std::io::Error,
    },
    /// A stream can be read once: given twice, two readers would split its rows between them. A file
    /// given twice would be read twice.
    #[error("log {path} is the same {what} as {first}: {why}, give it once")]
    StreamTwice {
        path: String,
        first: String,
        what: &'static str,
        why: &'static str,
    },
}

/// Everything a reader needs to turn fields into SI samples, shared by all readers of a run.
pub struct RowSchema {
    pub fleet: Arc<Fleet>,
    site_id: String,
    pressure_to_kpa: f64,
    speed_to_mps: f64,
    payload_to_t: f64,
    loaded_values: Vec<Vec<u8>>,
    empty_values: Vec<Vec<u8>>,
    limits: SampleLimits,
    delimiter: u8,
    max_record_bytes: usize,
    columns: haulmon_core::config::Columns,
    tz: jiff::tz::TimeZone,
}

impl RowSchema {
    pub fn limits(&self) -> &SampleLimits {
        &self.limits
    }

    pub fn new(config: &Config, fleet: Arc<Fleet>) -> RowSchema {
        let lower = |v: &Vec<String>| {
            v.iter()
                .map(|s| s.trim().to_ascii_lowercase().into_bytes())
                .collect()
        };
        RowSchema {
            fleet,
            site_id: config.site_id.clone(),
            pressure_to_kpa: config.log.pressure_unit.to_kpa(),
            speed_to_mps: config.log.speed_unit.to_mps(),
            payload_to_t: config.log.payload_unit.to_tonne(),
            loaded_values: lower(&config.log.loaded_values),
            empty_values: lower(&config.log.empty_values),
            limits: SampleLimits::from_config(config),
            delimiter: config.log.delimiter.as_bytes()[0],
            max_record_bytes: config.log.max_record_bytes,
            columns: config.log.columns.clone(),
            // validate() checked the zone exists.
            tz: jiff::tz::TimeZone::get(&config.time_zone).unwrap_or(jiff::tz::TimeZone::UTC),
        }
    }
}

/// Field indices of the logical columns in one file.
#[derive(Debug, Clone, Copy)]
struct Layout {
    n_fields: usize,
    site: Option<usize>,
    timestamp: usize,
    equipment: usize,
    service_hours: Option<usize>,
    payload_status: usize,
    speed: usize,
    gear: Option<usize>,
    payload: usize,
    struts: [usize; 4],
    position: Option<(PositionKind, usize, usize, Option<usize>)>,
}

/// Why a file is not a usable log: it has no header, or the header lacks a column the config maps.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum HeaderProblem {
    #[error("file is empty")]
    Empty,
    #[error("header has no column `{0}`")]
    MissingColumn(String),
    /// UTF-16 text: every other byte of an ASCII header is NUL. Logs are read as UTF-8 (ASCII and
    /// Latin-1 names read as well).
    #[error("the file is UTF-16 ({0}), not UTF-8: convert it, e.g. `iconv -f UTF-16 -t UTF-8`")]
    Utf16(&'static str),
    /// NUL bytes in the first line that are not UTF-16's pattern: binary data (a gzip inside a gzip, a
    /// file of zeros), not text.
    #[error("the first line holds NUL bytes: binary data, not a text log")]
    Binary,
    /// A column the config maps is named twice: which one holds it cannot be told (#37).
    #[error("header names column `{name}` twice (fields {first} and {second}); the config maps it, so which holds it is unknown")]
    NamedTwice {
        name: String,
        first: usize,
        second: usize,
    },
}

/// Whether a header is UTF-16: its byte-order mark, or NUL bytes between the letters (one without).
fn utf16(header: &[&[u8]]) -> Option<HeaderProblem> {
    let first = header.first().copied().unwrap_or_default();
    if first.starts_with(b"\xFF\xFE") {
        return Some(HeaderProblem::Utf16(
            "little-endian, with a byte-order mark",
        ));
    }
    if first.starts_with(b"\xFE\xFF") {
        return Some(HeaderProblem::Utf16("big-endian, with a byte-order mark"));
    }
    if !header.iter().any(|f| f.contains(&0)) {
        return None;
    }
    // UTF-16 of a text header without a mark: NUL in about every other byte, never two in a row
    // (ASCII names). A lone NUL, zeros, or the bytes of a compressed file are binary (#37: they were
    // all reported as UTF-16).
    let total: usize = header.iter().map(|f| f.len()).sum();
    let nul: usize = header
        .iter()
        .map(|f| f.iter().filter(|&&b| b == 0).count())
        .sum();
    let utf16 = total >= 4
        && (4 * total..=6 * total).contains(&(10 * nul))
        && !header.iter().any(|f| f.windows(2).any(|w| w == [0, 0]));
    Some(if utf16 {
        HeaderProblem::Utf16("NUL bytes between the letters, no byte-order mark")
    } else {
        HeaderProblem::Binary
    })
}

/// An equipment id not in the fleet as it is: a Latin-1 id (an accented name in a Windows export) is
/// looked up as its UTF-8; otherwise it is unknown. Off the hot path: ids repeat row after row.
#[cold]
fn latin1_lookup(fleet: &Fleet, equipment: &[u8]) -> Result<u32, RejectReason> {
    let text = decode(equipment);
    matches!(text, std::borrow::Cow::Owned(_))
        .then(|| fleet.lookup(text.as_bytes()))
        .flatten()
        .ok_or_else(|| RejectReason::UnknownEquipment(text.into_owned()))
}

/// Text that is not UTF-8 read as Latin-1 (ISO 8859-1, each byte one character), the other encoding
/// Windows exports come in; UTF-8 as it is.
fn decode(bytes: &[u8]) -> std::borrow::Cow<'_, str> {
    match std::str::from_utf8(bytes) {
        Ok(s) => std::borrow::Cow::Borrowed(s),
        Err(_) => std::borrow::Cow::Owned(bytes.iter().map(|&b| b as char).collect()),
    }
}

impl Layout {
    fn from_header(
        header: &[&[u8]],
        c: &haulmon_core::config::Columns,
    ) -> Result<Layout, HeaderProblem> {
        let names: Vec<String> = header
            .iter()
            .enumerate()
            .map(|(i, f)| {
                let s = decode(f);
                // A UTF-8 byte-order mark before the first name is common in Windows exports.
                let s = if i == 0 {
                    s.trim_start_matches('\u{feff}').to_string()
                } else {
                    s.to_string()
                };
                s.trim().to_string()
            })
            .collect();
        let find = |name: &str| -> Option<usize> {
            if name.is_empty() {
                None
            } else {
                names.iter().position(|n| n.eq_ignore_ascii_case(name))
            }
        };
        // A mapped column named twice: refused, naming both places (unmapped repeats are allowed).
        for name in c
            .keyed()
            .map(|(_, n)| n)
            .into_iter()
            .filter(|n| !n.is_empty())
        {
            let mut at = names
                .iter()
                .enumerate()
                .filter(|(_, n)| n.eq_ignore_ascii_case(name))
                .map(|(i, _)| i + 1);
            if let (Some(first), Some(second)) = (at.next(), at.next()) {
                return Err(HeaderProblem::NamedTwice {
                    name: name.to_string(),
                    first,
                    second,
                });
            }
        }
        let need = |name: &str| -> Result<usize, HeaderProblem> {
            find(name).ok_or_else(|| HeaderProblem::MissingColumn(name.to_string()))
        };
        let position = match (find(&c.x), find(&c.y), find(&c.lat), find(&c.lon)) {
            (Some(x), Some(y), _, _) => Some((PositionKind::Grid, x, y, find(&c.z))),
            (_, _, Some(lat), Some(lon)) => Some((PositionKind::Geodetic, lat, lon, None)),
            _ => None,
        };
        Ok(Layout {
            n_fields: header.len(),
            site: find(&c.site),
            timestamp: need(&c.timestamp)?,
            equipment: need(&c.equipment)?,
            service_hours: find(&c.service_hours),
            payload_status: need(&c.payload_status)?,
            speed: need(&c.speed)?,
            gear: find(&c.gear),
            payload: need(&c.payload)?,
            struts: [need(&c.lf)?, need(&c.rf)?, need(&c.lr)?, need(&c.rr)?],
            position,
        })
    }
}

/// One row read from a file.
pub struct Row {
    /// 1-based line number in the file.
    pub line: u64,
    /// Accepted (the sample is in the caller's slot) or why not.
    pub outcome: Result<(), RejectReason>,
}

/// What converting a row keeps from the rows before it, apart from the reader (so that a row's
/// conversion borrows the layout instead of copying it).
struct RowMemory {
    timestamps: TimestampParser,
    last_equipment: Option<(Vec<u8>, u32)>,
    /// Per column, the previous row's number and its bytes (see [`number_at`]).
    last_numbers: Vec<LastNumber>,
    /// The previous row's payload status field as its bytes (see [`short_field`]) and what it read as:
    /// a status stays the same for a whole haul, and one word compare then stands for the list lookups.
    last_status: Option<((u64, usize), LoadState)>,
    /// The same for the equipment id and the fleet index it named, and for a site field that matched.
    last_equipment_key: Option<((u64, usize), u32)>,
    last_site_key: Option<(u64, usize)>,
}

pub struct LogReader {
    path: PathBuf,
    display: Arc<str>,
    records: Records<Source>,
    layout: Result<Layout, HeaderProblem>,
    /// A file without a usable header rejects its header line first, then every other line.
    reject_header: bool,
    file_len: u64,
    memory: RowMemory,
    schema: Arc<RowSchema>,
}

impl LogReader {
    pub fn open(path: &Path, schema: Arc<RowSchema>) -> Result<LogReader, LogError> {
        let display: Arc<str> = Arc::from(path.display().to_string());
        let open_err = |source| LogError::Open {
            path: display.to_string(),
            source,
        };
        // `-` is stdin, as for most command-line tools.
        let file = if path.as_os_str() == "-" {
            File::open("/dev/stdin")
        } else {
            File::open(path)
        }
        .map_err(open_err)?;
        let file_len = file.metadata().map_err(open_err)?.len();
        let source = Source::new(file).map_err(open_err)?;
        let mut records =
            Records::new(source, schema.delimiter).max_record(schema.max_record_bytes);
        let got = records.read().map_err(|source| LogError::Read {
            path: display.to_string(),
            line: 0,
            source,
        })?;
        let (layout, reject_header) = if !got {
            (Err(HeaderProblem::Empty), false)
        } else {
            let names: Vec<&[u8]> = (0..records.len()).map(|i| records.field(i)).collect();
            match utf16(&names).map_or_else(|| Layout::from_header(&names, &schema.columns), Err) {
                Ok(l) => (Ok(l), false),
                Err(e) => (Err(e), true),
            }
        };
        // A row of many more fields than the header's is counted, not split (`set_max_fields`).
        records.set_max_fields((2 * records.len()).clamp(64, 4096));
        // One slot per column; rows with another field count are rejected before conversion.
        let last_numbers = vec![LastNumber::NONE; layout.as_ref().map_or(0, |l| l.n_fields)];
        Ok(LogReader {
            path: path.to_path_buf(),
            display,
            records,
            layout,
            reject_header,
            file_len,
            memory: RowMemory {
                timestamps: TimestampParser::new(schema.tz.clone()),
                last_equipment: None,
                last_numbers,
                last_status: None,
                last_equipment_key: None,
                last_site_key: None,
            },
            schema,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn display_name(&self) -> &Arc<str> {
        &self.display
    }

    /// Why the file is not a usable log, if it is not.
    pub fn header_problem(&self) -> Option<&HeaderProblem> {
        self.layout.as_ref().err()
    }

    /// Bytes of the file read so far (of the compressed file, for a gzipped log).
    pub fn bytes_read(&self) -> u64 {
        self.records
            .source()
            .compressed_bytes()
            .unwrap_or_else(|| self.records.byte_position())
    }

    /// Bytes of text read so far (after decompression, unlike [`LogReader::bytes_read`]).
    pub fn bytes_decoded(&self) -> u64 {
        self.records.byte_position()
    }

    pub fn file_len(&self) -> u64 {
        self.file_len
    }

    /// The current row's fields re-joined with the delimiter, for rejected.csv.
    pub fn raw(&self) -> String {
        lossy(&self.records.joined())
    }

    /// Read and convert the next row; `None` at the end of the file. An accepted row's sample is written
    /// into `sample`, the slot where the caller keeps it: building it in place, rather than returning it
    /// and copying it, spares the hot path a copy (and a stalled load) per row.
    pub fn next_row(&mut self, sample: &mut StrutSample) -> Result<Option<Row>, LogError> {
        // A file without a usable header: its header line is itself a rejected row, then every line.
        // (The header is still the current record, so `raw()` gives it.)
        let got = std::mem::take(&mut self.reject_header)
            || self.records.read().map_err(|source| LogError::Read {
                path: self.display.to_string(),
                line: self.records.line(),
                source,
            })?;
        if !got {
            // The file's text ended early (damaged compressed data): said once, as its last row.
            if let Some(why) = self.records.source_mut().take_damage() {
                return Ok(Some(Row {
                    line: self.records.line(),
                    outcome: Err(RejectReason::DamagedCompression(why)),
                }));
            }
            return Ok(None);
        }
        let line = self.records.line();
        if let Some(bytes) = self.records.overlong() {
            return Ok(Some(Row {
                line,
                outcome: Err(RejectReason::RecordTooLong {
                    bytes,
                    limit: self.schema.max_record_bytes,
                }),
            }));
        }
        let layout = match &self.layout {
            Ok(l) => l,
            Err(why) => {
                return Ok(Some(Row {
                    line,
                    outcome: Err(RejectReason::NotALog(why.to_string())),
                }))
            }
        };
        let found = self
            .records
            .too_many_fields()
            .unwrap_or_else(|| self.records.len());
        if found != layout.n_fields {
            let expected = layout.n_fields;
            let reason = if !self.records.terminated() && found < expected {
                RejectReason::TruncatedLastLine { expected, found }
            } else {
                RejectReason::WrongFieldCount { expected, found }
            };
            return Ok(Some(Row {
                line,
                outcome: Err(reason),
            }));
        }
        let outcome = self
            .memory
            .convert(layout, self.records.fields(), &self.schema, sample);
        Ok(Some(Row { line, outcome }))
    }
}

impl RowMemory {
    /// The fleet index an equipment field names.
    fn truck_of(&mut self, s: &RowSchema, field: &[u8]) -> Result<u32, RejectReason> {
        let equipment = trim(field);
        if equipment.is_empty() {
            return Err(RejectReason::EmptyField {
                column: "equipment",
            });
        }
        Ok(match &self.last_equipment {
            Some((id, idx)) if id.as_slice() == equipment => *idx,
            _ => {
                let idx = match s.fleet.lookup(equipment) {
                    Some(idx) => idx,
                    None => latin1_lookup(&s.fleet, equipment)?,
                };
                self.last_equipment = Some((equipment.to_vec(), idx));
                idx
            }
        })
    }

    fn convert(
        &mut self,
        l: &Layout,
        rec: Fields<'_>,
        s: &RowSchema,
        out: &mut StrutSample,
    ) -> Result<(), RejectReason> {
        if let Some(i) = l.site {
            let key = short_field(rec, i);
            if key.is_none() || key != self.last_site_key {
                let site = trim(rec.get(i));
                if !site.is_empty() && site != s.site_id.as_bytes() {
                    return Err(RejectReason::SiteMismatch {
                        found: lossy(site),
                        expected: s.site_id.clone(),
                    });
                }
                self.last_site_key = key;
            }
        }
        let ts_field = rec.get(l.timestamp);
        // An empty row (only delimiters) is empty, not a malformed time.
        if trim(ts_field).is_empty() {
            return Err(RejectReason::EmptyField {
                column: "timestamp",
            });
        }
        let time_ms = self.timestamps.parse_ms(ts_field).map_err(|e| match e {
            TimestampError::Malformed => RejectReason::BadTimestamp(lossy(ts_field)),
            TimestampError::Nonexistent => RejectReason::NonexistentLocalTime(lossy(ts_field)),
        })?;
        s.limits.time(time_ms)?;
        let equipment_key = short_field(rec, l.equipment);
        let truck = match self.last_equipment_key {
            Some((key, idx)) if equipment_key == Some(key) => idx,
            _ => {
                let idx = self.truck_of(s, rec.get(l.equipment))?;
                self.last_equipment_key = equipment_key.map(|key| (key, idx));
                idx
            }
        };
        let status_key = short_field(rec, l.payload_status);
        let load = match self.last_status {
            // The same bytes read the same way.
            Some((key, load)) if status_key == Some(key) => load,
            _ => {
                let load = load_state(s, rec.get(l.payload_status))?;
                self.last_status = status_key.map(|key| (key, load));
                load
            }
        };
        let mut strut_kpa = [0f32; 4];
        for (k, name) in ["lf", "rf", "lr", "rr"].into_iter().enumerate() {
            let kpa = changing_number_at(rec, l.struts[k], name)? * s.pressure_to_kpa;
            s.limits.strut(name, kpa)?;
            strut_kpa[k] = kpa as f32;
        }
        let speed_mps = changing_number_at(rec, l.speed, "speed")? * s.speed_to_mps;
        s.limits.speed(speed_mps)?;
        let last = &mut self.last_numbers[..];
        let payload_t = number_at(rec, last, l.payload, "payload")? * s.payload_to_t;
        s.limits
            .payload(payload_t, s.fleet.model_of(truck).rated_payload_t)?;
        let service_hours_h = match l.service_hours {
            Some(i) => {
                let h = number_at(rec, last, i, "service_hours")?;
                s.limits.service_hours(h)?;
                h
            }
            None => f64::NAN,
        };
        let gear = match l.gear {
            Some(i) => parse_gear(rec.get(i))?,
            None => 0,
        };
        let (position_kind, pos_a, pos_b, pos_c) = match l.position {
            Some((kind, a, b, c)) => {
                let (fa, fb) = (trim(rec.get(a)), trim(rec.get(b)));
                if fa.is_empty() && fb.is_empty() {
                    (PositionKind::None, f64::NAN, f64::NAN, f64::NAN)
                } else {
                    let (na, nb) = match kind {
                        PositionKind::Geodetic => ("lat", "lon"),
                        _ => ("x", "y"),
                    };
                    let va = changing_number_at(rec, a, na)?;
                    let vb = changing_number_at(rec, b, nb)?;
                    if kind == PositionKind::Geodetic {
                        s.limits.geodetic(va, vb)?;
                    }
                    let vc = match c {
                        Some(ci) if !trim(rec.get(ci)).is_empty() => number_at(rec, last, ci, "z")?,
                        _ => f64::NAN,
                    };
                    if kind == PositionKind::Grid {
                        s.limits.grid(va, vb, vc)?;
                    }
                    (kind, va, vb, vc)
                }
            }
            None => (PositionKind::None, f64::NAN, f64::NAN, f64::NAN),
        };
        *out = StrutSample {
            time_ms,
            service_hours_h,
            pos_a,
            pos_b,
            pos_c,
            strut_kpa,
            speed_mps: speed_mps as f32,
            payload_t: payload_t as f32,
            truck,
            gear,
            load_state: load as u8,
            position_kind: position_kind as u8,
            _reserved: 0,
        };
        Ok(())
    }
}

/// A payload status field as the config's `log.loaded_values` and `log.empty_values` read it (any case,
/// surrounding whitespace ignored).
fn load_state(s: &RowSchema, field: &[u8]) -> Result<LoadState, RejectReason> {
    let status = trim(field);
    if s.loaded_values
        .iter()
        .any(|v| v.eq_ignore_ascii_case(status))
    {
        Ok(LoadState::Loaded)
    } else if s
        .empty_values
        .iter()
        .any(|v| v.eq_ignore_ascii_case(status))
    {
        Ok(LoadState::Empty)
    } else if status.is_empty() {
        Err(RejectReason::EmptyField {
            column: "payload_status",
        })
    } else {
        Err(RejectReason::BadPayloadStatus(lossy(status)))
    }
}

fn lossy(s: &[u8]) -> String {
    String::from_utf8_lossy(s).into_owned()
}

/// A column's number in the previous row, keyed by its bytes.
#[derive(Clone, Copy)]
struct LastNumber {
    /// The field's bytes (at most 8), little-endian, zero above its length.
    bytes: u64,
    len: usize,
    value: f64,
}

impl LastNumber {
    const NONE: LastNumber = LastNumber {
        bytes: 0,
        len: usize::MAX,
        value: f64::NAN,
    };
}

/// Field `i` as a finite number. Service hours, payload, gear and elevation change slowly along a haul, so
/// a field of up to eight bytes that equals the same column's field in the previous row (one word compare)
/// reuses its value; everything else is parsed by [`number`]. The value depends on the bytes alone, so the
/// reuse is exact.
#[inline]
fn number_at(
    rec: Fields<'_>,
    last: &mut [LastNumber],
    i: usize,
    column: &'static str,
) -> Result<f64, RejectReason> {
    // The value travels in a register; the reason is only built, out of line, for a bad field.
    match number_value(rec, last, i) {
        Some(v) => Ok(v),
        None => Err(not_a_number(rec.get(i), column)),
    }
}

/// Field `i` as a finite number, for a column that changes nearly every row (strut pressures, speed, the
/// horizontal position): parsed without [`number_at`]'s reuse check, which costs more than it saves there.
#[inline(always)]
fn changing_number_at(
    rec: Fields<'_>,
    i: usize,
    column: &'static str,
) -> Result<f64, RejectReason> {
    let value = match rec.word(i).filter(|&(_, len)| len <= 8) {
        Some((word, len)) => one_decimal(word, len).or_else(|| parse_number(rec.get(i))),
        None => parse_number(rec.get(i)),
    };
    match value {
        Some(v) => Ok(v),
        None => Err(not_a_number(rec.get(i), column)),
    }
}

#[inline(always)]
fn number_value(rec: Fields<'_>, last: &mut [LastNumber], i: usize) -> Option<f64> {
    let Some((word, len)) = rec.word(i).filter(|&(_, len)| len <= 8) else {
        return parse_number(rec.get(i));
    };
    let bytes = low_bytes(word, len);
    let slot = &mut last[i];
    if slot.len == len && slot.bytes == bytes {
        return Some(slot.value);
    }
    let value = one_decimal(word, len).or_else(|| parse_number(rec.get(i)))?;
    *slot = LastNumber { bytes, len, value };
    Some(value)
}

/// The low `len` bytes of `word` (at most 8), the rest zero: a field of up to eight bytes as one number.
#[inline(always)]
fn low_bytes(word: u64, len: usize) -> u64 {
    if len == 8 {
        word
    } else {
        word & ((1u64 << (8 * len)) - 1)
    }
}

/// Field `i` as (its bytes as one word, its length), when it has at most eight bytes and eight are
/// readable from its start: two fields with the same key have the same bytes.
#[inline(always)]
fn short_field(rec: Fields<'_>, i: usize) -> Option<(u64, usize)> {
    let (word, len) = rec.word(i).filter(|&(_, len)| len <= 8)?;
    Some((low_bytes(word, len), len))
}

/// `d.d` to `dddddd.d` (one to six integer digits, one decimal: how VIMS exports pressures, speeds,
/// payloads, service hours and grid positions), from the eight bytes at the field's start (`len` of them are
/// the field). Without a loop whose exit depends on the number of digits, a branch the processor keeps
/// mispredicting when values cross a power of ten, as strut pressures do around 10,000 kPa: the integer
/// digits are moved to the top of a word, padded with '0's, checked and combined eight at a time with
/// three multiplications (the method of Lemire's fast_float). The integer is exact and so is 10, so the
/// one division rounds correctly: the same f64 as `str::parse`. `None` for any other shape.
#[inline(always)]
fn one_decimal(word: u64, len: usize) -> Option<f64> {
    const ASCII_ZEROS: u64 = 0x3030_3030_3030_3030;
    if !(3..=8).contains(&len) {
        return None;
    }
    let point = (word >> (8 * (len - 2))) as u8;
    let frac = ((word >> (8 * (len - 1))) as u8).wrapping_sub(b'0');
    if point != b'.' || frac > 9 {
        return None;
    }
    let n = len - 2;
    let eight = (word << (8 * (8 - n))) | (ASCII_ZEROS >> (8 * n));
    let all_digits = (eight & 0xF0F0_F0F0_F0F0_F0F0)
        | (((eight.wrapping_add(0x0606_0606_0606_0606)) & 0xF0F0_F0F0_F0F0_F0F0) >> 4)
        == 0x3333_3333_3333_3333;
    if !all_digits {
        return None;
    }
    let mut v = eight.wrapping_sub(ASCII_ZEROS);
    v = v.wrapping_mul(10).wrapping_add(v >> 8);
    v = ((v & 0x0000_00FF_0000_00FF)
        .wrapping_mul(0x000F_4240_0000_0064)
        .wrapping_add(((v >> 16) & 0x0000_00FF_0000_00FF).wrapping_mul(0x0000_2710_0000_0001)))
        >> 32;
    Some((v * 10 + frac as u64) as i64 as f64 / 10.0)
}

/// A field's finite value, if it has one. Unpadded plain decimals, nearly every field, are finished
/// inline; the rest goes out of line.
#[inline]
fn parse_number(field: &[u8]) -> Option<f64> {
    match fast_decimal(field) {
        Some(v) => Some(v),
        None => parse_number_general(field),
    }
}

/// Padded fields, exponents and long mantissas.
#[cold]
#[inline(never)]
fn parse_number_general(field: &[u8]) -> Option<f64> {
    let t = trim(field);
    fast_decimal(t)
        .or_else(|| std::str::from_utf8(t).ok()?.parse::<f64>().ok())
        .filter(|v| v.is_finite())
}

/// Why a field has no finite value.
#[cold]
fn not_a_number(field: &[u8], column: &'static str) -> RejectReason {
    let t = trim(field);
    if t.is_empty() {
        RejectReason::EmptyField { column }
    } else {
        RejectReason::NotANumber {
            column,
            value: lossy(t),
        }
    }
}

/// Plain decimals (`-1234.5`) with at most 15 significant digits, the form VIMS exports use, parsed
/// without the general float parser: the digits form an exact integer m < 2^53 and 10^k (k <= 15) is exact,
/// so m / 10^k is one correctly rounded IEEE division, the same value `str::parse` gives (Clinger's fast
/// path). Anything else (exponents, more digits) returns `None` and takes the general parser.
#[inline]
fn fast_decimal(t: &[u8]) -> Option<f64> {
    const POW10: [f64; 16] = [
        1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15,
    ];
    let (neg, t) = match t.first()? {
        b'-' => (true, &t[1..]),
        b'+' => (false, &t[1..]),
        _ => (false, t),
    };
    // Integer digits, then fraction digits: two tight loops, the digit count checked once at the end
    // (a u64 cannot overflow within the 16-byte limit checked first).
    if t.len() > 16 {
        return None;
    }
    let mut mantissa: u64 = 0;
    let mut i = 0;
    while let Some(d) = t.get(i).map(|b| b.wrapping_sub(b'0')).filter(|&d| d <= 9) {
        mantissa = mantissa * 10 + d as u64;
        i += 1;
    }
    let mut n_digits = i;
    let mut frac_digits = 0;
    if t.get(i) == Some(&b'.') {
        let first = i + 1;
        i = first;
        while let Some(d) = t.get(i).map(|b| b.wrapping_sub(b'0')).filter(|&d| d <= 9) {
            mantissa = mantissa * 10 + d as u64;
            i += 1;
        }
        frac_digits = i - first;
        n_digits += frac_digits;
    }
    if i != t.len() || n_digits == 0 || n_digits > 15 {
        return None;
    }
    // (mantissa < 10^15 fits i64, whose conversion is one instruction; u64's is several.)
    let v = mantissa as i64 as f64 / POW10[frac_digits];
    Some(if neg { -v } else { v })
}

/// Gear: `N`, `R` or a number from -3 to 10.
#[inline]
fn parse_gear(field: &[u8]) -> Result<i8, RejectReason> {
    // One digit, nearly every row.
    if let [d @ b'0'..=b'9'] = field {
        return Ok((d - b'0') as i8);
    }
    parse_gear_general(field)
}

#[cold]
fn parse_gear_general(field: &[u8]) -> Result<i8, RejectReason> {
    let t = trim(field);
    match t {
        b"" => Err(RejectReason::EmptyField { column: "gear" }),
        b"N" | b"n" => Ok(0),
        b"R" | b"r" => Ok(-1),
        _ => std::str::from_utf8(t)
            .ok()
            .and_then(|s| s.parse::<i8>().ok())
            .filter(|g| (-3..=10).contains(g))
            .ok_or_else(|| RejectReason::NotANumber {
                column: "gear",
                value: lossy(t),
            }),
    }
}

#[cfg(test)]
mod tests {
    use super::{fast_decimal, one_decimal, LogReader, RowSchema};
    use haulmon_core::config::Config;
    use haulmon_core::fleet::Fleet;
    use haulmon_core::sample::StrutSample;
    use std::sync::Arc;

    /// Every row of `text` as the reader converts it: its outcome and sample, printed.
    fn converted(text: &str, name: &str) -> Vec<String> {
        let config = Config::default();
        let schema = Arc::new(RowSchema::new(
            &config,
            Arc::new(Fleet::from_config(&config)),
        ));
        let path = std::env::temp_dir().join(format!("haulmon-{}-{name}.csv", std::process::id()));
        std::fs::write(&path, text).unwrap();
        let mut reader = LogReader::open(&path, schema).unwrap();
        let mut out = Vec::new();
        let mut sample = StrutSample::default();
        while let Some(row) = reader.next_row(&mut sample).unwrap() {
            out.push(match row.outcome {
                Ok(()) => format!("{sample:?}"),
                Err(why) => format!("{why:?}"),
            });
        }
        std::fs::remove_file(&path).unwrap();
        out
    }

    /// What a row reads as does not depend on the rows before it: the previous row's site, equipment and
    /// payload status are reused only for the same bytes. Each row of a log that mixes values, case and
    /// whitespace converts as it does alone, after a header.
    #[test]
    fn rows_convert_as_they_do_alone() {
        let header =
            "site_code,local_time,equipment_id,service_hours,payload_status,ground_speed,gear,\
                      payload,lf_strut,rf_strut,lr_strut,rr_strut,x_m,y_m,z_m\n";
        let sites = ["KUC", " KUC", "KUC ", "kuc", "XYZ", ""];
        let trucks = [
            "HT101",
            "HT201",
            " HT101",
            "HT101 ",
            "ht101",
            "HT999",
            "",
            "HT1010000",
        ];
        let states = [
            "Loaded", "Empty", "LOADED", " empty", "Loaded ", "bogus", "",
        ];
        let mut text = header.to_string();
        let mut x: u64 = 7;
        for i in 0..400 {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let pick = |n: usize, shift: u32| (x >> shift) as usize % n;
            text += &format!(
                "{},2019-07-01 06:{:02}:{:02}.000,{},169222.0,{},15.7,2,212.9,7263.6,7832.1,7789.0,7797.4,1000.0,500.0,1420.0\n",
                sites[pick(sites.len(), 20)],
                i / 60,
                i % 60,
                trucks[pick(trucks.len(), 30)],
                states[pick(states.len(), 40)],
            );
        }
        let together = converted(&text, "together");
        assert_eq!(together.len(), 400);
        let lines: Vec<&str> = text.lines().skip(1).collect();
        for (k, line) in lines.iter().enumerate() {
            let alone = converted(&format!("{header}{line}\n"), "alone");
            assert_eq!(together[k], alone[0], "row {}: {line}", k + 1);
        }
        // The mix covers accepted rows and each kind of rejection it can give.
        for kind in [
            "SiteMismatch",
            "UnknownEquipment",
            "BadPayloadStatus",
            "EmptyField",
            "StrutSample",
        ] {
            assert!(together.iter().any(|r| r.starts_with(kind)), "no {kind}");
        }
    }

    /// The field's first eight bytes as `one_decimal` gets them, with junk after the field.
    fn word(field: &str) -> (u64, usize) {
        let mut b = *b"\xAA,9.9,\xFF\xFF\xFF\xFF\xFF\xFF\xFF\xFF";
        b[..field.len()].copy_from_slice(field.as_bytes());
        (u64::from_le_bytes(b[..8].try_into().unwrap()), field.len())
    }

    #[test]
    fn one_decimal_agrees_with_the_standard_parser_and_refuses_other_shapes() {
        let mut x: u64 = 99;
        for i in 0..200_000u64 {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let int = (x >> 20) % 10u64.pow(1 + (i % 6) as u32);
            let s = format!("{int}.{}", (x >> 8) % 10);
            let (w, len) = word(&s);
            assert_eq!(one_decimal(w, len), Some(s.parse::<f64>().unwrap()), "{s}");
        }
        for s in ["0.0", "9.9", "999999.9", "000012.5"] {
            let (w, len) = word(s);
            assert_eq!(one_decimal(w, len), Some(s.parse::<f64>().unwrap()), "{s}");
        }
        // Left to the general parser (which `fast_decimal` and `str::parse` then judge).
        for s in [
            "12",
            "1.25",
            "-7.5",
            "+7.5",
            ".5",
            "5.",
            "1e5.0",
            "12a4.5",
            "1.2.3",
            " 12.5",
            "12.5 ",
            "1234567.8",
            "nan",
            "",
            "1.",
        ] {
            let (w, len) = if s.len() <= 8 { word(s) } else { (0, s.len()) };
            assert_eq!(one_decimal(w, len), None, "{s:?}");
        }
    }

    #[test]
    fn fast_decimal_agrees_with_the_standard_parser() {
        let cases = [
            "0",
            "8000.1",
            "-5.0",
            "+12.25",
            "0.1",
            "123456789012345",
            "1.23456789012345",
            "24010.38",
            ".5",
            "5.",
            "0.00000000000001",
            "9999999.9999999",
        ];
        for c in cases {
            let want: f64 = c.parse().unwrap();
            assert_eq!(fast_decimal(c.as_bytes()), Some(want), "{c}");
        }
        // Not plain decimals: left to the general parser.
        for c in [
            "1e5",
            "1234567890123456",
            "NaN",
            "inf",
            "1.2.3",
            "-",
            ".",
            "12a",
        ] {
            assert_eq!(fast_decimal(c.as_bytes()), None, "{c}");
        }
        // A deterministic sweep of 5-decimal values.
        let mut x: u64 = 12345;
        for _ in 0..100_000 {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let s = format!("{}.{:05}", (x >> 40) % 100_000, (x >> 8) % 100_000);
            assert_eq!(
                fast_decimal(s.as_bytes()),
                Some(s.parse::<f64>().unwrap()),
                "{s}"
            );
        }
    }
}
