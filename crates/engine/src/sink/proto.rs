//! The protobuf messages of recording.mcap and their schemas. Each MCAP schema is a FileDescriptorSet
//! (the encoding Foxglove and the `mcap-protobuf-support` decoder expect), built here from one field
//! table per message, so no protoc runs at build time; the messages are prost structs with the same tags,
//! and a unit test walks an encoded message of each against its table.
//!
//! Alerts go out twice: as the well-known `foxglove.Log` on `/alerts`, so the Log panel lists them without
//! setup, and as `haulmon.Alert` on `/alerts/record` with every field of the alerts.jsonl record.
//! Incident records go out the same two ways: as `haulmon.Incident` on `/incidents`, the incidents.jsonl
//! record field for field, and as `foxglove.Log` on `/incidents/log`.

use prost::Message as _;
use prost_types::field_descriptor_proto::{Label, Type};
use prost_types::{
    DescriptorProto, EnumDescriptorProto, EnumValueDescriptorProto, FieldDescriptorProto,
    FileDescriptorProto, FileDescriptorSet, OneofDescriptorProto, Timestamp,
};

use super::alerts::AlertRecord;
use crate::analyze::Derived;
use crate::incidents::IncidentRecord;
use haulmon_core::sample::{PositionKind, StrutSample};

pub use super::recorder::{ALERT_SCHEMA_NAME, INCIDENT_SCHEMA_NAME, STRUT_SCHEMA_NAME};
pub const LOG_SCHEMA_NAME: &str = "foxglove.Log";

/// One sample of `/truck/{id}/strut` with its derived metrics, at full precision (f32 as read).
#[derive(Clone, PartialEq, prost::Message)]
pub struct StrutSampleMsg {
    #[prost(message, optional, tag = "1")]
    pub timestamp: Option<Timestamp>,
    #[prost(enumeration = "LoadState", tag = "2")]
    pub load_state: i32,
    /// Zigzag-encoded: reverse is negative.
    #[prost(sint32, tag = "3")]
    pub gear: i32,
    #[prost(float, tag = "4")]
    pub payload_t: f32,
    #[prost(float, tag = "5")]
    pub speed_mps: f32,
    #[prost(double, tag = "6")]
    pub service_hours_h: f64,
    #[prost(float, tag = "7")]
    pub lf_kpa: f32,
    #[prost(float, tag = "8")]
    pub rf_kpa: f32,
    #[prost(float, tag = "9")]
    pub lr_kpa: f32,
    #[prost(float, tag = "10")]
    pub rr_kpa: f32,
    #[prost(float, tag = "11")]
    pub rack_kpa: f32,
    #[prost(float, tag = "12")]
    pub pitch_kpa: f32,
    #[prost(float, tag = "13")]
    pub roll_kpa: f32,
    #[prost(float, tag = "14")]
    pub lf_dfc: f32,
    #[prost(float, tag = "15")]
    pub rf_dfc: f32,
    #[prost(float, tag = "16")]
    pub lr_dfc: f32,
    #[prost(float, tag = "17")]
    pub rr_dfc: f32,
    #[prost(float, tag = "18")]
    pub lf_dynamic_kpa: f32,
    #[prost(float, tag = "19")]
    pub rf_dynamic_kpa: f32,
    #[prost(float, tag = "20")]
    pub lr_dynamic_kpa: f32,
    #[prost(float, tag = "21")]
    pub rr_dynamic_kpa: f32,
    #[prost(double, optional, tag = "22")]
    pub x_m: Option<f64>,
    #[prost(double, optional, tag = "23")]
    pub y_m: Option<f64>,
    #[prost(double, optional, tag = "24")]
    pub z_m: Option<f64>,
    #[prost(double, optional, tag = "25")]
    pub lat_deg: Option<f64>,
    #[prost(double, optional, tag = "26")]
    pub lon_deg: Option<f64>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, prost::Enumeration)]
#[repr(i32)]
pub enum LoadState {
    Empty = 0,
    Loaded = 1,
}

/// The alerts.jsonl record of `/alerts/record`, field for field.
#[derive(Clone, PartialEq, prost::Message)]
pub struct AlertMsg {
    #[prost(message, optional, tag = "1")]
    pub timestamp: Option<Timestamp>,
    #[prost(string, tag = "2")]
    pub id: String,
    #[prost(string, tag = "3")]
    pub site: String,
    #[prost(string, tag = "4")]
    pub kind: String,
    #[prost(string, tag = "5")]
    pub severity: String,
    #[prost(string, tag = "6")]
    pub truck: String,
    #[prost(string, tag = "7")]
    pub model: String,
    #[prost(string, tag = "8")]
    pub start: String,
    #[prost(string, tag = "9")]
    pub end: String,
    #[prost(double, tag = "10")]
    pub duration_s: f64,
    #[prost(uint32, tag = "11")]
    pub samples: u32,
    #[prost(double, tag = "12")]
    pub peak: f64,
    #[prost(string, tag = "13")]
    pub peak_time: String,
    #[prost(double, tag = "14")]
    pub threshold: f64,
    #[prost(string, tag = "15")]
    pub unit: String,
    #[prost(double, optional, tag = "16")]
    pub x_m: Option<f64>,
    #[prost(double, optional, tag = "17")]
    pub y_m: Option<f64>,
    #[prost(double, optional, tag = "18")]
    pub z_m: Option<f64>,
    #[prost(double, optional, tag = "19")]
    pub lat_deg: Option<f64>,
    #[prost(double, optional, tag = "20")]
    pub lon_deg: Option<f64>,
    #[prost(string, tag = "21")]
    pub load_state: String,
    #[prost(double, tag = "22")]
    pub payload_t: f64,
    #[prost(string, optional, tag = "23")]
    pub strut: Option<String>,
    #[prost(double, optional, tag = "24")]
    pub rated_payload_t: Option<f64>,
    #[prost(double, optional, tag = "25")]
    pub payload_ratio: Option<f64>,
    #[prost(double, optional, tag = "26")]
    pub mean_roll_kpa: Option<f64>,
    #[prost(double, optional, tag = "27")]
    pub mean_pitch_kpa: Option<f64>,
    #[prost(string, optional, tag = "28")]
    pub heavy_side: Option<String>,
    #[prost(double, optional, tag = "29")]
    pub predictor_rmse_kpa: Option<f64>,
}

/// The incidents.jsonl record of `/incidents`, field for field (docs/INCIDENTS.md); logged at `at_ms`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct IncidentMsg {
    #[prost(message, optional, tag = "1")]
    pub timestamp: Option<Timestamp>,
    #[prost(string, tag = "2")]
    pub id: String,
    #[prost(uint32, tag = "3")]
    pub seq: u32,
    #[prost(string, tag = "4")]
    pub change: String,
    #[prost(string, tag = "5")]
    pub at: String,
    #[prost(int64, tag = "6")]
    pub at_ms: i64,
    #[prost(string, tag = "7")]
    pub site: String,
    #[prost(string, tag = "8")]
    pub cause: String,
    #[prost(string, tag = "9")]
    pub kind: String,
    #[prost(string, tag = "10")]
    pub severity: String,
    #[prost(string, optional, tag = "11")]
    pub truck: Option<String>,
    #[prost(string, optional, tag = "12")]
    pub model: Option<String>,
    #[prost(uint32, optional, tag = "13")]
    pub segment: Option<u32>,
    #[prost(string, optional, tag = "14")]
    pub route: Option<String>,
    #[prost(uint64, optional, tag = "15")]
    pub index: Option<u64>,
    #[prost(string, optional, tag = "16")]
    pub strut: Option<String>,
    #[prost(string, tag = "17")]
    pub opened: String,
    #[prost(string, tag = "18")]
    pub start: String,
    #[prost(string, tag = "19")]
    pub last: String,
    #[prost(string, optional, tag = "20")]
    pub closed: Option<String>,
    #[prost(string, repeated, tag = "21")]
    pub trucks: Vec<String>,
    #[prost(uint32, repeated, tag = "22")]
    pub segments: Vec<u32>,
    #[prost(btree_map = "string, uint64", tag = "23")]
    pub alerts: std::collections::BTreeMap<String, u64>,
    #[prost(uint64, tag = "24")]
    pub alerts_total: u64,
    #[prost(uint64, tag = "25")]
    pub cycles: u64,
    #[prost(uint64, tag = "26")]
    pub findings: u64,
    #[prost(double, tag = "27")]
    pub peak: f64,
    #[prost(string, tag = "28")]
    pub reason: String,
    #[prost(message, optional, tag = "29")]
    pub evidence: Option<EvidenceMsg>,
}

/// haulmon.Incident.Evidence: what joined the incident since its previous record.
#[derive(Clone, PartialEq, prost::Message)]
pub struct EvidenceMsg {
    #[prost(string, repeated, tag = "1")]
    pub alerts: Vec<String>,
    #[prost(message, repeated, tag = "2")]
    pub cycles: Vec<CycleMsg>,
    #[prost(message, repeated, tag = "3")]
    pub spans: Vec<SpanMsg>,
    #[prost(uint64, tag = "4")]
    pub more: u64,
}

/// haulmon.Incident.Cycle: a loaded cycle of a load incident's evidence.
#[derive(Clone, PartialEq, prost::Message)]
pub struct CycleMsg {
    #[prost(string, tag = "1")]
    pub start: String,
    #[prost(string, tag = "2")]
    pub end: String,
    #[prost(double, tag = "3")]
    pub payload_ratio: f64,
    #[prost(double, tag = "4")]
    pub mean_roll_kpa: f64,
    #[prost(double, tag = "5")]
    pub mean_pitch_kpa: f64,
}

/// haulmon.Incident.Span: a sensor finding's or an empty run's span.
#[derive(Clone, PartialEq, prost::Message)]
pub struct SpanMsg {
    #[prost(string, tag = "1")]
    pub start: String,
    #[prost(string, tag = "2")]
    pub end: String,
}

/// foxglove.Log (foxglove/Log.proto of the Foxglove SDK's schemas).
#[derive(Clone, PartialEq, prost::Message)]
pub struct LogMsg {
    #[prost(message, optional, tag = "1")]
    pub timestamp: Option<Timestamp>,
    #[prost(enumeration = "LogLevel", tag = "2")]
    pub level: i32,
    #[prost(string, tag = "3")]
    pub message: String,
    #[prost(string, tag = "4")]
    pub name: String,
    #[prost(string, tag = "5")]
    pub file: String,
    #[prost(fixed32, tag = "6")]
    pub line: u32,
}

/// foxglove.Log.Level.
#[derive(Clone, Copy, Debug, PartialEq, Eq, prost::Enumeration)]
#[repr(i32)]
pub enum LogLevel {
    Unknown = 0,
    Debug = 1,
    Info = 2,
    Warning = 3,
    Error = 4,
    Fatal = 5,
}

fn timestamp(time_ms: i64) -> Timestamp {
    Timestamp {
        seconds: time_ms.div_euclid(1000),
        nanos: (time_ms.rem_euclid(1000) * 1_000_000) as i32,
    }
}

fn load_state(s: &StrutSample) -> LoadState {
    match s.load() {
        haulmon_core::sample::LoadState::Loaded => LoadState::Loaded,
        haulmon_core::sample::LoadState::Empty => LoadState::Empty,
    }
}

/// A message being written into a stack buffer: the per-sample path, ~4x faster than prost's generic
/// encoder (which sizes the message first and writes every key through a varint loop). Every field is
/// written, zeros included, which the wire format allows for proto3 fields without presence; keys are
/// constants. A message is written in three parts, each from offset 0 of its own buffer: the fixed block
/// (fields 4 to 21) then has every offset a constant, and the compiler drops the bounds checks and the
/// running length that a single buffer after the variable-length timestamp costs (recorder, synth
/// week, perf: 104 -> 38 ns a sample, the output unchanged).
struct Wire<const N: usize> {
    bytes: [u8; N],
    len: usize,
}

impl<const N: usize> Wire<N> {
    #[inline(always)]
    fn new() -> Self {
        Wire {
            bytes: [0; N],
            len: 0,
        }
    }
    #[inline(always)]
    fn written(&self) -> &[u8] {
        &self.bytes[..self.len]
    }
    #[inline(always)]
    fn key(&mut self, tag: u32, wire_type: u32) {
        self.varint(u64::from(tag << 3 | wire_type));
    }
    #[inline(always)]
    fn varint(&mut self, mut v: u64) {
        while v >= 0x80 {
            self.bytes[self.len] = (v as u8) | 0x80;
            self.len += 1;
            v >>= 7;
        }
        self.bytes[self.len] = v as u8;
        self.len += 1;
    }
    #[inline(always)]
    fn float(&mut self, tag: u32, v: f32) {
        self.key(tag, 5);
        self.bytes[self.len..self.len + 4].copy_from_slice(&v.to_le_bytes());
        self.len += 4;
    }
    #[inline(always)]
    fn double(&mut self, tag: u32, v: f64) {
        self.key(tag, 1);
        self.bytes[self.len..self.len + 8].copy_from_slice(&v.to_le_bytes());
        self.len += 8;
    }
}

/// Append one sample and its derived metrics, encoded as [`StrutSampleMsg`], to `buf`.
pub fn encode_sample(buf: &mut Vec<u8>, s: &StrutSample, d: &Derived) {
    // Fields 1 to 3: the timestamp, a nested message of two varints (its length known once they are
    // written), the load state and the gear.
    let mut head = Wire::<32>::new();
    let t = timestamp(s.time_ms);
    head.key(1, 2);
    let len_at = head.len;
    head.len += 1;
    head.key(1, 0);
    head.varint(t.seconds as u64);
    head.key(2, 0);
    head.varint(t.nanos as u64);
    head.bytes[len_at] = (head.len - len_at - 1) as u8;
    head.key(2, 0);
    head.varint(load_state(s) as u64);
    head.key(3, 0);
    let g = i32::from(s.gear);
    head.varint(u64::from(((g << 1) ^ (g >> 31)) as u32));
    // Fields 4 to 21: fixed size.
    let mut block = Wire::<104>::new();
    block.float(4, s.payload_t);
    block.float(5, s.speed_mps);
    block.double(6, s.service_hours_h);
    for k in 0..4 {
        block.float(7 + k as u32, s.strut_kpa[k]);
    }
    block.float(11, d.torsion.rack_kpa);
    block.float(12, d.torsion.pitch_kpa);
    block.float(13, d.torsion.roll_kpa);
    for k in 0..4 {
        block.float(14 + k as u32, d.dfc[k]);
    }
    for k in 0..4 {
        block.float(18 + k as u32, d.dynamic_kpa[k]);
    }
    // Fields 22 to 26: the position, where there is one.
    let mut position = Wire::<32>::new();
    if s.position_kind == PositionKind::Grid as u8 {
        position.double(22, s.pos_a);
        position.double(23, s.pos_b);
        if !s.pos_c.is_nan() {
            position.double(24, s.pos_c);
        }
    } else if s.position_kind == PositionKind::Geodetic as u8 {
        position.double(25, s.pos_a);
        position.double(26, s.pos_b);
    }
    for part in [head.written(), block.written(), position.written()] {
        buf.extend_from_slice(part);
    }
}

/// The alert as haulmon.Alert, logged at `start_ms`.
pub fn encode_alert(buf: &mut Vec<u8>, a: &AlertRecord, start_ms: i64) {
    use haulmon_core::sample::Position;
    let (mut x_m, mut y_m, mut z_m, mut lat_deg, mut lon_deg) = (None, None, None, None, None);
    match a.position {
        Some(Position::Grid {
            x_m: x,
            y_m: y,
            z_m: z,
        }) => (x_m, y_m, z_m) = (Some(x), Some(y), z),
        Some(Position::Geodetic {
            lat_deg: la,
            lon_deg: lo,
        }) => (lat_deg, lon_deg) = (Some(la), Some(lo)),
        Some(Position::None) | None => {}
    }
    AlertMsg {
        timestamp: Some(timestamp(start_ms)),
        id: a.id.clone(),
        site: a.site.clone(),
        kind: a.kind.into(),
        severity: a.severity.into(),
        truck: a.truck.clone(),
        model: a.model.clone(),
        start: a.start.clone(),
        end: a.end.clone(),
        duration_s: a.duration_s,
        samples: a.samples,
        peak: a.peak,
        peak_time: a.peak_time.clone(),
        threshold: a.threshold,
        unit: a.unit.into(),
        x_m,
        y_m,
        z_m,
        lat_deg,
        lon_deg,
        load_state: a.load_state.into(),
        payload_t: a.payload_t,
        strut: a.strut.map(Into::into),
        rated_payload_t: a.rated_payload_t,
        payload_ratio: a.payload_ratio,
        mean_roll_kpa: a.mean_roll_kpa,
        mean_pitch_kpa: a.mean_pitch_kpa,
        heavy_side: a.heavy_side.clone(),
        predictor_rmse_kpa: a.predictor_rmse_kpa,
    }
    .encode_raw(buf);
}

/// The alert as a foxglove.Log line for the Log panel: warning or error by severity, the truck as the
/// name, what happened as the message.
pub fn encode_log(buf: &mut Vec<u8>, a: &AlertRecord, start_ms: i64) {
    let level = match a.severity {
        "critical" => LogLevel::Error,
        "warning" => LogLevel::Warning,
        _ => LogLevel::Info,
    };
    let strut = a.strut.map(|s| format!(" {s}")).unwrap_or_default();
    LogMsg {
        timestamp: Some(timestamp(start_ms)),
        level: level as i32,
        message: format!(
            "{} {}{strut}: peak {} {} at {} (threshold {}), {} s, {} ({} t) [{}]",
            a.kind,
            a.severity,
            a.peak,
            a.unit,
            a.peak_time,
            a.threshold,
            a.duration_s,
            a.load_state,
            a.payload_t,
            a.id
        ),
        name: a.truck.clone(),
        file: String::new(),
        line: 0,
    }
    .encode_raw(buf);
}

/// The incident record as haulmon.Incident, logged at its `at_ms`.
pub fn encode_incident(buf: &mut Vec<u8>, r: &IncidentRecord) {
    let e = &r.evidence;
    IncidentMsg {
        timestamp: Some(timestamp(r.at_ms)),
        id: r.id.clone(),
        seq: r.seq,
        change: change_str(r).into(),
        at: r.at.clone(),
        at_ms: r.at_ms,
        site: r.site.clone(),
        cause: r.cause.into(),
        kind: r.kind.into(),
        severity: r.severity.into(),
        truck: r.truck.clone(),
        model: r.model.clone(),
        segment: r.segment,
        route: r.route.clone(),
        index: r.index.map(|i| i as u64),
        strut: r.strut.map(Into::into),
        opened: r.opened.clone(),
        start: r.start.clone(),
        last: r.last.clone(),
        closed: r.closed.clone(),
        trucks: r.trucks.clone(),
        segments: r.segments.clone(),
        alerts: r.alerts.iter().map(|(k, n)| ((*k).into(), *n)).collect(),
        alerts_total: r.alerts_total,
        cycles: r.cycles,
        findings: r.findings,
        peak: r.peak,
        reason: r.reason.clone(),
        evidence: Some(EvidenceMsg {
            alerts: e.alerts.clone(),
            cycles: e
                .cycles
                .iter()
                .map(|c| CycleMsg {
                    start: c.start.clone(),
                    end: c.end.clone(),
                    payload_ratio: c.payload_ratio,
                    mean_roll_kpa: c.mean_roll_kpa,
                    mean_pitch_kpa: c.mean_pitch_kpa,
                })
                .collect(),
            spans: e
                .spans
                .iter()
                .map(|s| SpanMsg {
                    start: s.start.clone(),
                    end: s.end.clone(),
                })
                .collect(),
            more: e.more,
        }),
    }
    .encode_raw(buf);
}

/// `opened`, `updated` or `closed`, as incidents.jsonl writes the record's change.
fn change_str(r: &IncidentRecord) -> &'static str {
    use crate::incidents::record::Change;
    match r.change {
        Change::Opened => "opened",
        Change::Updated => "updated",
        Change::Closed => "closed",
    }
}

/// The incident record as a foxglove.Log line for the Log panel: info, warning or error (critical) by
/// severity, the truck or the segment as the name, the change and the reason as the message.
pub fn encode_incident_log(buf: &mut Vec<u8>, r: &IncidentRecord) {
    let level = match r.severity {
        "critical" => LogLevel::Error,
        "warning" => LogLevel::Warning,
        _ => LogLevel::Info,
    };
    let name = match (&r.truck, &r.route, r.index, r.segment) {
        (Some(t), ..) => t.clone(),
        (None, Some(route), Some(index), _) => format!("{route} segment {index}"),
        (None, _, _, Some(g)) => format!("segment {g}"),
        _ => String::new(),
    };
    LogMsg {
        timestamp: Some(timestamp(r.at_ms)),
        level: level as i32,
        message: format!(
            "{} incident {} {} ({}): {} [{} #{}]",
            r.cause,
            r.kind,
            change_str(r),
            r.severity,
            r.reason,
            r.id,
            r.seq
        ),
        name,
        file: String::new(),
        line: 0,
    }
    .encode_raw(buf);
}

/// Incident records for the tests: every field set (a load incident with cycles, spans and more), and
/// one with every optional field absent and no evidence (a road incident's first record).
#[cfg(test)]
pub(crate) fn test_incident_records() -> Vec<IncidentRecord> {
    use crate::incidents::record::{Change, CycleRecord, Evidence, SpanRecord};
    let full = IncidentRecord {
        id: "KUC-load-overload-HT301-1561983428184".into(),
        seq: 3,
        change: Change::Closed,
        at: "2019-07-01T12:17:08.184Z".into(),
        at_ms: 1_561_983_428_184,
        site: "KUC".into(),
        cause: "load",
        kind: "overload",
        severity: "critical",
        truck: Some("HT301".into()),
        model: Some("793D".into()),
        segment: Some(17),
        route: Some("haul-north".into()),
        index: Some(4),
        strut: Some("LR"),
        opened: "2019-07-01T10:00:00.000Z".into(),
        start: "2019-07-01T10:00:00.000Z".into(),
        last: "2019-07-01T12:00:00.500Z".into(),
        closed: Some("2019-07-01T12:17:08.184Z".into()),
        trucks: vec!["HT301".into(), "HT302".into()],
        segments: vec![3, 17],
        alerts: [("overload", 4), ("roll", 12)].into(),
        alerts_total: 16,
        cycles: 4,
        findings: 2,
        peak: 1.2345,
        reason: "HT301: 4 cycles above the overload limit (worst 123 % of rated) in 2.0 h".into(),
        evidence: Evidence {
            alerts: vec!["KUC-HT301-overload-1561975200000".into()],
            cycles: vec![CycleRecord {
                start: "2019-07-01T10:00:00.000Z".into(),
                end: "2019-07-01T10:20:00.000Z".into(),
                payload_ratio: 1.2345,
                mean_roll_kpa: -1_234.5,
                mean_pitch_kpa: 0.1,
            }],
            spans: vec![SpanRecord {
                start: "2019-07-01T11:00:00.000Z".into(),
                end: "2019-07-01T11:00:03.000Z".into(),
            }],
            more: 7,
        },
    };
    let bare = IncidentRecord {
        id: "KUC-road-rough_segment-seg0-0".into(),
        seq: 0,
        change: Change::Opened,
        at: "1970-01-01T00:00:00.000Z".into(),
        at_ms: 0,
        cause: "road",
        kind: "rough_segment",
        severity: "warning",
        truck: None,
        model: None,
        segment: None,
        route: None,
        index: None,
        strut: None,
        closed: None,
        trucks: Vec::new(),
        segments: Vec::new(),
        alerts: Default::default(),
        alerts_total: 0,
        cycles: 0,
        findings: 0,
        peak: 0.0,
        reason: String::new(),
        evidence: Evidence {
            alerts: Vec::new(),
            cycles: Vec::new(),
            spans: Vec::new(),
            more: 0,
        },
        ..full.clone()
    };
    vec![full, bare]
}

/// A decoded haulmon.Incident as the incidents.jsonl record it came from (as JSON): absent optional
/// fields and empty evidence lists left out, as the record's serialisation leaves them out.
#[cfg(test)]
pub(crate) fn incident_msg_as_json(m: &IncidentMsg) -> serde_json::Value {
    use serde_json::{json, Map, Value};
    let mut o = Map::new();
    let mut put = |k: &str, v: Value| {
        o.insert(k.to_string(), v);
    };
    put("id", json!(m.id));
    put("seq", json!(m.seq));
    put("change", json!(m.change));
    put("at", json!(m.at));
    put("at_ms", json!(m.at_ms));
    put("site", json!(m.site));
    put("cause", json!(m.cause));
    put("kind", json!(m.kind));
    put("severity", json!(m.severity));
    for (k, v) in [
        ("truck", &m.truck),
        ("model", &m.model),
        ("route", &m.route),
        ("strut", &m.strut),
    ] {
        if let Some(v) = v {
            put(k, json!(v));
        }
    }
    if let Some(v) = m.segment {
        put("segment", json!(v));
    }
    if let Some(v) = m.index {
        put("index", json!(v));
    }
    put("opened", json!(m.opened));
    put("start", json!(m.start));
    put("last", json!(m.last));
    if let Some(v) = &m.closed {
        put("closed", json!(v));
    }
    put("trucks", json!(m.trucks));
    put("segments", json!(m.segments));
    put("alerts", json!(m.alerts));
    put("alerts_total", json!(m.alerts_total));
    put("cycles", json!(m.cycles));
    put("findings", json!(m.findings));
    put("peak", json!(m.peak));
    put("reason", json!(m.reason));
    let e = m.evidence.clone().unwrap_or_default();
    let mut ev = Map::new();
    ev.insert("alerts".into(), json!(e.alerts));
    if !e.cycles.is_empty() {
        let cycles: Vec<Value> = e
            .cycles
            .iter()
            .map(|c| {
                json!({"start": c.start, "end": c.end, "payload_ratio": c.payload_ratio,
                       "mean_roll_kpa": c.mean_roll_kpa, "mean_pitch_kpa": c.mean_pitch_kpa})
            })
            .collect();
        ev.insert("cycles".into(), Value::Array(cycles));
    }
    if !e.spans.is_empty() {
        let spans: Vec<Value> = e
            .spans
            .iter()
            .map(|s| json!({"start": s.start, "end": s.end}))
            .collect();
        ev.insert("spans".into(), Value::Array(spans));
    }
    ev.insert("more".into(), json!(e.more));
    put("evidence", Value::Object(ev));
    Value::Object(o)
}

/// A field of a descriptor table: name, number, type, and for an enum or message its full name.
struct Field {
    name: &'static str,
    number: i32,
    ty: Type,
    type_name: Option<&'static str>,
    /// proto3 `optional` (field presence): the absent value is not zero.
    optional: bool,
    /// `repeated` (a list, or a map's entries).
    repeated: bool,
}

const fn f(name: &'static str, number: i32, ty: Type) -> Field {
    Field {
        name,
        number,
        ty,
        type_name: None,
        optional: false,
        repeated: false,
    }
}

const fn opt(name: &'static str, number: i32, ty: Type) -> Field {
    Field {
        optional: true,
        ..f(name, number, ty)
    }
}

const fn typed(name: &'static str, number: i32, ty: Type, type_name: &'static str) -> Field {
    Field {
        type_name: Some(type_name),
        ..f(name, number, ty)
    }
}

const fn rep(name: &'static str, number: i32, ty: Type) -> Field {
    Field {
        repeated: true,
        ..f(name, number, ty)
    }
}

const fn rep_typed(name: &'static str, number: i32, ty: Type, type_name: &'static str) -> Field {
    Field {
        repeated: true,
        ..typed(name, number, ty, type_name)
    }
}

const STRUT_FIELDS: &[Field] = &[
    typed("timestamp", 1, Type::Message, ".google.protobuf.Timestamp"),
    typed(
        "load_state",
        2,
        Type::Enum,
        ".haulmon.StrutSample.LoadState",
    ),
    f("gear", 3, Type::Sint32),
    f("payload_t", 4, Type::Float),
    f("speed_mps", 5, Type::Float),
    f("service_hours_h", 6, Type::Double),
    f("lf_kpa", 7, Type::Float),
    f("rf_kpa", 8, Type::Float),
    f("lr_kpa", 9, Type::Float),
    f("rr_kpa", 10, Type::Float),
    f("rack_kpa", 11, Type::Float),
    f("pitch_kpa", 12, Type::Float),
    f("roll_kpa", 13, Type::Float),
    f("lf_dfc", 14, Type::Float),
    f("rf_dfc", 15, Type::Float),
    f("lr_dfc", 16, Type::Float),
    f("rr_dfc", 17, Type::Float),
    f("lf_dynamic_kpa", 18, Type::Float),
    f("rf_dynamic_kpa", 19, Type::Float),
    f("lr_dynamic_kpa", 20, Type::Float),
    f("rr_dynamic_kpa", 21, Type::Float),
    opt("x_m", 22, Type::Double),
    opt("y_m", 23, Type::Double),
    opt("z_m", 24, Type::Double),
    opt("lat_deg", 25, Type::Double),
    opt("lon_deg", 26, Type::Double),
];

const ALERT_FIELDS: &[Field] = &[
    typed("timestamp", 1, Type::Message, ".google.protobuf.Timestamp"),
    f("id", 2, Type::String),
    f("site", 3, Type::String),
    f("kind", 4, Type::String),
    f("severity", 5, Type::String),
    f("truck", 6, Type::String),
    f("model", 7, Type::String),
    f("start", 8, Type::String),
    f("end", 9, Type::String),
    f("duration_s", 10, Type::Double),
    f("samples", 11, Type::Uint32),
    f("peak", 12, Type::Double),
    f("peak_time", 13, Type::String),
    f("threshold", 14, Type::Double),
    f("unit", 15, Type::String),
    opt("x_m", 16, Type::Double),
    opt("y_m", 17, Type::Double),
    opt("z_m", 18, Type::Double),
    opt("lat_deg", 19, Type::Double),
    opt("lon_deg", 20, Type::Double),
    f("load_state", 21, Type::String),
    f("payload_t", 22, Type::Double),
    opt("strut", 23, Type::String),
    opt("rated_payload_t", 24, Type::Double),
    opt("payload_ratio", 25, Type::Double),
    opt("mean_roll_kpa", 26, Type::Double),
    opt("mean_pitch_kpa", 27, Type::Double),
    opt("heavy_side", 28, Type::String),
    opt("predictor_rmse_kpa", 29, Type::Double),
];

const INCIDENT_FIELDS: &[Field] = &[
    typed("timestamp", 1, Type::Message, ".google.protobuf.Timestamp"),
    f("id", 2, Type::String),
    f("seq", 3, Type::Uint32),
    f("change", 4, Type::String),
    f("at", 5, Type::String),
    f("at_ms", 6, Type::Int64),
    f("site", 7, Type::String),
    f("cause", 8, Type::String),
    f("kind", 9, Type::String),
    f("severity", 10, Type::String),
    opt("truck", 11, Type::String),
    opt("model", 12, Type::String),
    opt("segment", 13, Type::Uint32),
    opt("route", 14, Type::String),
    opt("index", 15, Type::Uint64),
    opt("strut", 16, Type::String),
    f("opened", 17, Type::String),
    f("start", 18, Type::String),
    f("last", 19, Type::String),
    opt("closed", 20, Type::String),
    rep("trucks", 21, Type::String),
    rep("segments", 22, Type::Uint32),
    rep_typed("alerts", 23, Type::Message, ".haulmon.Incident.AlertsEntry"),
    f("alerts_total", 24, Type::Uint64),
    f("cycles", 25, Type::Uint64),
    f("findings", 26, Type::Uint64),
    f("peak", 27, Type::Double),
    f("reason", 28, Type::String),
    typed("evidence", 29, Type::Message, ".haulmon.Incident.Evidence"),
];

/// The map entry of `alerts` (map<string, uint64>).
const ALERTS_ENTRY_FIELDS: &[Field] = &[f("key", 1, Type::String), f("value", 2, Type::Uint64)];

const EVIDENCE_FIELDS: &[Field] = &[
    rep("alerts", 1, Type::String),
    rep_typed("cycles", 2, Type::Message, ".haulmon.Incident.Cycle"),
    rep_typed("spans", 3, Type::Message, ".haulmon.Incident.Span"),
    f("more", 4, Type::Uint64),
];

const CYCLE_FIELDS: &[Field] = &[
    f("start", 1, Type::String),
    f("end", 2, Type::String),
    f("payload_ratio", 3, Type::Double),
    f("mean_roll_kpa", 4, Type::Double),
    f("mean_pitch_kpa", 5, Type::Double),
];

const SPAN_FIELDS: &[Field] = &[f("start", 1, Type::String), f("end", 2, Type::String)];

const LOG_FIELDS: &[Field] = &[
    typed("timestamp", 1, Type::Message, ".google.protobuf.Timestamp"),
    typed("level", 2, Type::Enum, ".foxglove.Log.Level"),
    f("message", 3, Type::String),
    f("name", 4, Type::String),
    f("file", 5, Type::String),
    f("line", 6, Type::Fixed32),
];

const TIMESTAMP_FIELDS: &[Field] = &[f("seconds", 1, Type::Int64), f("nanos", 2, Type::Int32)];

fn message(name: &str, fields: &[Field], enums: Vec<EnumDescriptorProto>) -> DescriptorProto {
    // A proto3 `optional` field lives in a synthetic one-field oneof named after it.
    let mut oneofs = Vec::new();
    let field = fields
        .iter()
        .map(|x| FieldDescriptorProto {
            name: Some(x.name.into()),
            number: Some(x.number),
            label: Some(if x.repeated {
                Label::Repeated
            } else {
                Label::Optional
            } as i32),
            r#type: Some(x.ty as i32),
            type_name: x.type_name.map(Into::into),
            oneof_index: x.optional.then(|| {
                oneofs.push(OneofDescriptorProto {
                    name: Some(format!("_{}", x.name)),
                    options: None,
                });
                oneofs.len() as i32 - 1
            }),
            proto3_optional: x.optional.then_some(true),
            ..Default::default()
        })
        .collect();
    DescriptorProto {
        name: Some(name.into()),
        field,
        enum_type: enums,
        oneof_decl: oneofs,
        ..Default::default()
    }
}

fn enumeration(name: &str, values: &[(&str, i32)]) -> EnumDescriptorProto {
    EnumDescriptorProto {
        name: Some(name.into()),
        value: values
            .iter()
            .map(|(n, v)| EnumValueDescriptorProto {
                name: Some((*n).into()),
                number: Some(*v),
                options: None,
            })
            .collect(),
        ..Default::default()
    }
}

fn file(
    name: &str,
    package: &str,
    deps: &[&str],
    messages: Vec<DescriptorProto>,
) -> FileDescriptorProto {
    FileDescriptorProto {
        name: Some(name.into()),
        package: Some(package.into()),
        dependency: deps.iter().map(|d| (*d).into()).collect(),
        message_type: messages,
        syntax: Some("proto3".into()),
        ..Default::default()
    }
}

fn timestamp_file() -> FileDescriptorProto {
    file(
        "google/protobuf/timestamp.proto",
        "google.protobuf",
        &[],
        vec![message("Timestamp", TIMESTAMP_FIELDS, Vec::new())],
    )
}

/// The FileDescriptorSet of `schema` (one of the four names above): its file and the files it imports.
pub fn schema_data(schema: &str) -> Vec<u8> {
    const TS: &str = "google/protobuf/timestamp.proto";
    let own = match schema {
        STRUT_SCHEMA_NAME => file(
            "haulmon/StrutSample.proto",
            "haulmon",
            &[TS],
            vec![message(
                "StrutSample",
                STRUT_FIELDS,
                vec![enumeration("LoadState", &[("EMPTY", 0), ("LOADED", 1)])],
            )],
        ),
        ALERT_SCHEMA_NAME => file(
            "haulmon/Alert.proto",
            "haulmon",
            &[TS],
            vec![message("Alert", ALERT_FIELDS, Vec::new())],
        ),
        INCIDENT_SCHEMA_NAME => {
            let mut incident = message("Incident", INCIDENT_FIELDS, Vec::new());
            let mut entry = message("AlertsEntry", ALERTS_ENTRY_FIELDS, Vec::new());
            entry.options = Some(prost_types::MessageOptions {
                map_entry: Some(true),
                ..Default::default()
            });
            incident.nested_type = vec![
                entry,
                message("Evidence", EVIDENCE_FIELDS, Vec::new()),
                message("Cycle", CYCLE_FIELDS, Vec::new()),
                message("Span", SPAN_FIELDS, Vec::new()),
            ];
            file("haulmon/Incident.proto", "haulmon", &[TS], vec![incident])
        }
        LOG_SCHEMA_NAME => file(
            "foxglove/Log.proto",
            "foxglove",
            &[TS],
            vec![message(
                "Log",
                LOG_FIELDS,
                vec![enumeration(
                    "Level",
                    &[
                        ("UNKNOWN", 0),
                        ("DEBUG", 1),
                        ("INFO", 2),
                        ("WARNING", 3),
                        ("ERROR", 4),
                        ("FATAL", 5),
                    ],
                )],
            )],
        ),
        other => panic!("no protobuf schema {other}"),
    };
    FileDescriptorSet {
        file: vec![timestamp_file(), own],
    }
    .encode_to_vec()
}

#[cfg(test)]
mod tests {
    use super::*;
    use prost::encoding::{decode_key, skip_field, DecodeContext, WireType};

    fn wire_type(ty: Type) -> WireType {
        match ty {
            Type::Double | Type::Fixed64 | Type::Sfixed64 => WireType::SixtyFourBit,
            Type::Float | Type::Fixed32 | Type::Sfixed32 => WireType::ThirtyTwoBit,
            Type::String | Type::Bytes | Type::Message => WireType::LengthDelimited,
            _ => WireType::Varint,
        }
    }

    /// Every field the prost struct writes has the number and wire type of its table entry, and every
    /// table entry is written (the message has each field set to a non-default value).
    fn agrees(bytes: &[u8], table: &[Field]) {
        let mut buf = bytes;
        let mut seen = Vec::new();
        while !buf.is_empty() {
            let (tag, wt) = decode_key(&mut buf).unwrap();
            let entry = table
                .iter()
                .find(|x| x.number == tag as i32)
                .unwrap_or_else(|| panic!("tag {tag} not in the schema"));
            // A repeated number is packed (proto3's default): one length-delimited field.
            let want = match wire_type(entry.ty) {
                WireType::LengthDelimited => WireType::LengthDelimited,
                _ if entry.repeated => WireType::LengthDelimited,
                w => w,
            };
            assert_eq!(want, wt, "field {}", entry.name);
            seen.push(tag as i32);
            skip_field(wt, tag, &mut buf, DecodeContext::default()).unwrap();
        }
        for x in table {
            assert!(seen.contains(&x.number), "field {} never written", x.name);
        }
    }

    #[test]
    fn the_messages_match_their_schemas() {
        let ts = Some(timestamp(1_700_000_000_123));
        let sample = StrutSampleMsg {
            timestamp: ts,
            load_state: 1,
            gear: 2,
            payload_t: 3.0,
            speed_mps: 4.0,
            service_hours_h: 5.0,
            lf_kpa: 6.0,
            rf_kpa: 7.0,
            lr_kpa: 8.0,
            rr_kpa: 9.0,
            rack_kpa: 10.0,
            pitch_kpa: 11.0,
            roll_kpa: 12.0,
            lf_dfc: 13.0,
            rf_dfc: 14.0,
            lr_dfc: 15.0,
            rr_dfc: 16.0,
            lf_dynamic_kpa: 17.0,
            rf_dynamic_kpa: 18.0,
            lr_dynamic_kpa: 19.0,
            rr_dynamic_kpa: 20.0,
            x_m: Some(0.0),
            y_m: Some(0.0),
            z_m: Some(0.0),
            lat_deg: Some(0.0),
            lon_deg: Some(0.0),
        };
        agrees(&sample.encode_to_vec(), STRUT_FIELDS);
        let s = || "x".to_string();
        let alert = AlertMsg {
            timestamp: ts,
            id: s(),
            site: s(),
            kind: s(),
            severity: s(),
            truck: s(),
            model: s(),
            start: s(),
            end: s(),
            duration_s: 1.0,
            samples: 1,
            peak: 1.0,
            peak_time: s(),
            threshold: 1.0,
            unit: s(),
            x_m: Some(0.0),
            y_m: Some(0.0),
            z_m: Some(0.0),
            lat_deg: Some(0.0),
            lon_deg: Some(0.0),
            load_state: s(),
            payload_t: 1.0,
            strut: Some(String::new()),
            rated_payload_t: Some(0.0),
            payload_ratio: Some(0.0),
            mean_roll_kpa: Some(0.0),
            mean_pitch_kpa: Some(0.0),
            heavy_side: Some(String::new()),
            predictor_rmse_kpa: Some(0.0),
        };
        agrees(&alert.encode_to_vec(), ALERT_FIELDS);
        let log = LogMsg {
            timestamp: ts,
            level: 3,
            message: s(),
            name: s(),
            file: s(),
            line: 1,
        };
        agrees(&log.encode_to_vec(), LOG_FIELDS);
        let cycle = CycleMsg {
            start: s(),
            end: s(),
            payload_ratio: 1.0,
            mean_roll_kpa: 1.0,
            mean_pitch_kpa: 1.0,
        };
        agrees(&cycle.encode_to_vec(), CYCLE_FIELDS);
        let span = SpanMsg {
            start: s(),
            end: s(),
        };
        agrees(&span.encode_to_vec(), SPAN_FIELDS);
        let evidence = EvidenceMsg {
            alerts: vec![s()],
            cycles: vec![cycle],
            spans: vec![span],
            more: 1,
        };
        agrees(&evidence.encode_to_vec(), EVIDENCE_FIELDS);
        let incident = IncidentMsg {
            timestamp: ts,
            id: s(),
            seq: 1,
            change: s(),
            at: s(),
            at_ms: 1,
            site: s(),
            cause: s(),
            kind: s(),
            severity: s(),
            truck: Some(String::new()),
            model: Some(String::new()),
            segment: Some(0),
            route: Some(String::new()),
            index: Some(0),
            strut: Some(String::new()),
            opened: s(),
            start: s(),
            last: s(),
            closed: Some(String::new()),
            trucks: vec![s()],
            segments: vec![1],
            alerts: [(s(), 1)].into(),
            alerts_total: 1,
            cycles: 1,
            findings: 1,
            peak: 1.0,
            reason: s(),
            evidence: Some(evidence),
        };
        agrees(&incident.encode_to_vec(), INCIDENT_FIELDS);
        let mut entry = Vec::new();
        prost::encoding::btree_map::encode(
            prost::encoding::string::encode,
            prost::encoding::string::encoded_len,
            prost::encoding::uint64::encode,
            prost::encoding::uint64::encoded_len,
            1,
            &std::collections::BTreeMap::from([(s(), 1u64)]),
            &mut entry,
        );
        // The entry without its own key and length.
        agrees(&entry[2..], ALERTS_ENTRY_FIELDS);
        let t = Timestamp {
            seconds: 1,
            nanos: 1,
        };
        agrees(&t.encode_to_vec(), TIMESTAMP_FIELDS);
    }

    #[test]
    fn schemas_decode_as_descriptor_sets() {
        for name in [
            STRUT_SCHEMA_NAME,
            ALERT_SCHEMA_NAME,
            LOG_SCHEMA_NAME,
            INCIDENT_SCHEMA_NAME,
        ] {
            let set = FileDescriptorSet::decode(&schema_data(name)[..]).unwrap();
            let own = set.file.last().unwrap();
            let full = format!("{}.{}", own.package(), own.message_type[0].name());
            assert_eq!(full, name);
            assert_eq!(set.file[0].name(), "google/protobuf/timestamp.proto");
        }
    }

    /// The sample as the [`StrutSampleMsg`] that [`encode_sample`] writes, built field by field.
    fn sample_message(s: &StrutSample, d: &Derived) -> StrutSampleMsg {
        let grid = s.position_kind == PositionKind::Grid as u8;
        let geodetic = s.position_kind == PositionKind::Geodetic as u8;
        StrutSampleMsg {
            timestamp: Some(timestamp(s.time_ms)),
            load_state: load_state(s) as i32,
            gear: s.gear as i32,
            payload_t: s.payload_t,
            speed_mps: s.speed_mps,
            service_hours_h: s.service_hours_h,
            lf_kpa: s.strut_kpa[0],
            rf_kpa: s.strut_kpa[1],
            lr_kpa: s.strut_kpa[2],
            rr_kpa: s.strut_kpa[3],
            rack_kpa: d.torsion.rack_kpa,
            pitch_kpa: d.torsion.pitch_kpa,
            roll_kpa: d.torsion.roll_kpa,
            lf_dfc: d.dfc[0],
            rf_dfc: d.dfc[1],
            lr_dfc: d.dfc[2],
            rr_dfc: d.dfc[3],
            lf_dynamic_kpa: d.dynamic_kpa[0],
            rf_dynamic_kpa: d.dynamic_kpa[1],
            lr_dynamic_kpa: d.dynamic_kpa[2],
            rr_dynamic_kpa: d.dynamic_kpa[3],
            x_m: grid.then_some(s.pos_a),
            y_m: grid.then_some(s.pos_b),
            z_m: (grid && !s.pos_c.is_nan()).then_some(s.pos_c),
            lat_deg: geodetic.then_some(s.pos_a),
            lon_deg: geodetic.then_some(s.pos_b),
        }
    }

    /// The hand-written encoder against prost's decoder of the derived message (the oracle), on samples
    /// with a grid position, a geodetic one, none, reverse gear, NaN and zero values.
    #[test]
    fn the_sample_encoder_decodes_with_prost() {
        use haulmon_core::sample::Torsion;
        let mut s = StrutSample {
            time_ms: 1_561_939_200_007,
            service_hours_h: 12_345.67,
            pos_a: 1_234.5,
            pos_b: -987.25,
            pos_c: 1_420.0,
            strut_kpa: [8_123.4, 0.0, 12_001.5, 9_999.9],
            speed_mps: 11.5,
            payload_t: 221.0,
            truck: 3,
            gear: -1,
            load_state: 1,
            position_kind: PositionKind::Grid as u8,
            _reserved: 0,
        };
        let d = Derived {
            torsion: Torsion {
                rack_kpa: -300.5,
                pitch_kpa: 0.0,
                roll_kpa: 1_500.25,
            },
            force_kn: [1.0; 4],
            dfc: [1.25, 0.0, 2.5, 0.75],
            dynamic_kpa: [f32::NAN, 1.0, -2.0, 0.0],
        };
        let same = |a: &StrutSampleMsg, b: &StrutSampleMsg| {
            // NaN != NaN: compare the encodings of prost's own encoder instead of the values.
            a.encode_to_vec() == b.encode_to_vec()
        };
        for (kind, z, gear, t) in [
            (PositionKind::Grid, 1_420.0, -1, 1_561_939_200_007),
            (PositionKind::Grid, f64::NAN, 3, 1_561_939_200_000),
            (PositionKind::Geodetic, 0.0, 0, 0),
            (PositionKind::None, 0.0, 7, -5),
        ] {
            s.position_kind = kind as u8;
            s.pos_c = z;
            s.gear = gear;
            s.time_ms = t;
            let mut buf = Vec::new();
            encode_sample(&mut buf, &s, &d);
            let decoded = StrutSampleMsg::decode(&buf[..]).unwrap();
            assert!(
                same(&decoded, &sample_message(&s, &d)),
                "{kind:?} {decoded:?}"
            );
        }
    }

    /// Every field of an incident record reaches haulmon.Incident and comes back as the record's JSON
    /// (exact: the doubles are the record's), the timestamp is the record's time, and every field of the
    /// record's JSON is a field of the schema's tables (a field added to the record without one fails).
    #[test]
    fn an_incident_record_round_trips_through_its_message() {
        for r in test_incident_records() {
            let mut buf = Vec::new();
            encode_incident(&mut buf, &r);
            let m = IncidentMsg::decode(&buf[..]).unwrap();
            assert_eq!(m.timestamp, Some(timestamp(r.at_ms)));
            let record = serde_json::to_value(&r).unwrap();
            assert_eq!(incident_msg_as_json(&m), record);
            let names = |t: &[Field]| t.iter().map(|x| x.name).collect::<Vec<_>>();
            let obj = record.as_object().unwrap();
            for k in obj.keys() {
                assert!(names(INCIDENT_FIELDS).contains(&k.as_str()), "{k}");
            }
            for (k, v) in obj["evidence"].as_object().unwrap() {
                assert!(names(EVIDENCE_FIELDS).contains(&k.as_str()), "evidence.{k}");
                let table = match k.as_str() {
                    "cycles" => CYCLE_FIELDS,
                    "spans" => SPAN_FIELDS,
                    _ => continue,
                };
                for item in v.as_array().unwrap() {
                    for k in item.as_object().unwrap().keys() {
                        assert!(names(table).contains(&k.as_str()), "evidence item {k}");
                    }
                }
            }
        }
    }

    /// The Log line of an incident: level by severity, the truck or the segment as the name, the id,
    /// seq and reason in the message.
    #[test]
    fn an_incident_log_line_names_the_record() {
        let records = test_incident_records();
        let mut buf = Vec::new();
        encode_incident_log(&mut buf, &records[0]);
        let log = LogMsg::decode(&buf[..]).unwrap();
        assert_eq!(log.level, LogLevel::Error as i32);
        assert_eq!(log.name, "HT301");
        assert!(log
            .message
            .starts_with("load incident overload closed (critical): HT301: 4 cycles"));
        assert!(log
            .message
            .ends_with("[KUC-load-overload-HT301-1561983428184 #3]"));
        let mut road = records[1].clone();
        road.segment = Some(12);
        road.route = Some("main".into());
        road.index = Some(3);
        buf.clear();
        encode_incident_log(&mut buf, &road);
        let log = LogMsg::decode(&buf[..]).unwrap();
        assert_eq!(
            (log.level, log.name.as_str()),
            (LogLevel::Warning as i32, "main segment 3")
        );
    }

    #[test]
    fn timestamps_split_milliseconds() {
        assert_eq!(timestamp(1_234).seconds, 1);
        assert_eq!(timestamp(1_234).nanos, 234_000_000);
        assert_eq!(timestamp(-1).seconds, -1);
        assert_eq!(timestamp(-1).nanos, 999_000_000);
    }
}
