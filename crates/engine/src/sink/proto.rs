//! The protobuf messages of recording.mcap and their schemas. Each MCAP schema is a FileDescriptorSet
//! (the encoding Foxglove and the `mcap-protobuf-support` decoder expect), built here from one field
//! table per message, so no protoc runs at build time; the messages are prost structs with the same tags,
//! and a unit test walks an encoded message of each against its table.
//!
//! Alerts go out twice: as the well-known `foxglove.Log` on `/alerts`, so the Log panel lists them without
//! setup, and as `haulmon.Alert` on `/alerts/record` with every field of the alerts.jsonl record.

use prost::Message as _;
use prost_types::field_descriptor_proto::{Label, Type};
use prost_types::{
    DescriptorProto, EnumDescriptorProto, EnumValueDescriptorProto, FieldDescriptorProto,
    FileDescriptorProto, FileDescriptorSet, OneofDescriptorProto, Timestamp,
};

use super::alerts::AlertRecord;
use crate::analyze::Derived;
use haulmon_core::sample::{PositionKind, StrutSample};

pub use super::recorder::{ALERT_SCHEMA_NAME, STRUT_SCHEMA_NAME};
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

/// A field of a descriptor table: name, number, type, and for an enum or message its full name.
struct Field {
    name: &'static str,
    number: i32,
    ty: Type,
    type_name: Option<&'static str>,
    /// proto3 `optional` (field presence): the absent value is not zero.
    optional: bool,
}

const fn f(name: &'static str, number: i32, ty: Type) -> Field {
    Field {
        name,
        number,
        ty,
        type_name: None,
        optional: false,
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
            label: Some(Label::Optional as i32),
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

/// The FileDescriptorSet of `schema` (one of the three names above): its file and the files it imports.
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
            assert_eq!(wire_type(entry.ty), wt, "field {}", entry.name);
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
        let t = Timestamp {
            seconds: 1,
            nanos: 1,
        };
        agrees(&t.encode_to_vec(), TIMESTAMP_FIELDS);
    }

    #[test]
    fn schemas_decode_as_descriptor_sets() {
        for name in [STRUT_SCHEMA_NAME, ALERT_SCHEMA_NAME, LOG_SCHEMA_NAME] {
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

    #[test]
    fn timestamps_split_milliseconds() {
        assert_eq!(timestamp(1_234).seconds, 1);
        assert_eq!(timestamp(1_234).nanos, 234_000_000);
        assert_eq!(timestamp(-1).seconds, -1);
        assert_eq!(timestamp(-1).nanos, 999_000_000);
    }
}
