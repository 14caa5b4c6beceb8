//! recording.mcap: samples with their derived metrics, one topic per truck (`/truck/{id}/strut`), and the
//! alerts (`/alerts`), as JSON messages with jsonschema schemas so Foxglove can plot any field. Chunks are
//! zstd-compressed; CRCs are written for chunks, data and summary sections.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use mcap::records::MessageHeader;
use serde::Serialize;

use super::alerts::AlertRecord;
use crate::analyze::Derived;
use crate::fleet::Fleet;
use crate::sample::{PositionKind, StrutSample};

pub const STRUT_SCHEMA_NAME: &str = "haulmon.StrutSample";
pub const ALERT_SCHEMA_NAME: &str = "haulmon.Alert";

fn num(description: &str) -> serde_json::Value {
    serde_json::json!({ "type": ["number", "null"], "description": description })
}

/// JSON Schema of the per-sample message.
pub fn strut_schema() -> serde_json::Value {
    let mut props = serde_json::Map::new();
    props.insert("truck".into(), serde_json::json!({"type": "string"}));
    props.insert("model".into(), serde_json::json!({"type": "string"}));
    props.insert(
        "time_ms".into(),
        serde_json::json!({"type": "integer", "description": "UTC ms since epoch"}),
    );
    props.insert(
        "load_state".into(),
        serde_json::json!({"type": "string", "enum": ["loaded", "empty"]}),
    );
    props.insert("gear".into(), serde_json::json!({"type": "integer"}));
    for (k, d) in [
        ("payload_t", "payload, tonnes"),
        ("speed_mps", "ground speed, m/s"),
        ("service_hours_h", "service meter, hours"),
        ("rack_kpa", "(LF+RR)-(RF+LR), kPa"),
        ("pitch_kpa", "(LF+RF)-(LR+RR), kPa"),
        ("roll_kpa", "(LF+LR)-(RF+RR), kPa"),
        ("x_m", "mine grid x, m"),
        ("y_m", "mine grid y, m"),
        ("z_m", "mine grid z, m"),
        ("lat_deg", "latitude, degrees"),
        ("lon_deg", "longitude, degrees"),
    ] {
        props.insert(k.into(), num(d));
    }
    for s in crate::sample::STRUTS {
        props.insert(format!("{s}_kpa"), num("strut pressure, kPa"));
        props.insert(
            format!("{s}_force_kn"),
            num("strut force = pressure x area, kN"),
        );
        props.insert(
            format!("{s}_dfc"),
            num("strut force / max static tire load"),
        );
        props.insert(
            format!("{s}_dynamic_kpa"),
            num("pressure minus running baseline, kPa"),
        );
    }
    serde_json::json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": STRUT_SCHEMA_NAME,
        "type": "object",
        "properties": props,
    })
}

/// JSON Schema of the alert message (the alerts.jsonl record).
pub fn alert_schema() -> serde_json::Value {
    serde_json::json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": ALERT_SCHEMA_NAME,
        "type": "object",
        "properties": {
            "id": {"type": "string"}, "site": {"type": "string"}, "kind": {"type": "string"},
            "severity": {"type": "string"}, "truck": {"type": "string"}, "model": {"type": "string"},
            "start": {"type": "string"}, "end": {"type": "string"}, "duration_s": {"type": "number"},
            "samples": {"type": "integer"}, "peak": {"type": "number"}, "peak_time": {"type": "string"},
            "threshold": {"type": "number"}, "unit": {"type": "string"},
            "position": {"type": ["object", "null"]}, "load_state": {"type": "string"},
            "payload_t": {"type": "number"}
        }
    })
}

#[derive(Serialize)]
struct StrutMessage<'a> {
    truck: &'a str,
    model: &'a str,
    time_ms: i64,
    load_state: &'static str,
    gear: i8,
    payload_t: f32,
    speed_mps: f32,
    service_hours_h: f64,
    lf_kpa: f32,
    rf_kpa: f32,
    lr_kpa: f32,
    rr_kpa: f32,
    rack_kpa: f32,
    pitch_kpa: f32,
    roll_kpa: f32,
    lf_force_kn: f32,
    rf_force_kn: f32,
    lr_force_kn: f32,
    rr_force_kn: f32,
    lf_dfc: f32,
    rf_dfc: f32,
    lr_dfc: f32,
    rr_dfc: f32,
    lf_dynamic_kpa: f32,
    rf_dynamic_kpa: f32,
    lr_dynamic_kpa: f32,
    rr_dynamic_kpa: f32,
    #[serde(skip_serializing_if = "Option::is_none")]
    x_m: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    y_m: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    z_m: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    lat_deg: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    lon_deg: Option<f64>,
}

pub struct Recorder {
    writer: mcap::Writer<BufWriter<File>>,
    strut_schema: u16,
    truck_channels: Vec<Option<u16>>,
    alert_channel: u16,
    sequence: u32,
    buf: Vec<u8>,
    site: String,
    pub messages: u64,
}

fn mcap_err(e: mcap::McapError) -> std::io::Error {
    std::io::Error::other(e.to_string())
}

impl Recorder {
    pub fn create(
        path: &Path,
        site: &str,
        n_trucks: usize,
        zstd_level: u32,
    ) -> std::io::Result<Recorder> {
        let file = BufWriter::with_capacity(1 << 20, File::create(path)?);
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(zstd_level)
            .chunk_size(Some(4 << 20))
            .profile("")
            .library(concat!("haulmon ", env!("CARGO_PKG_VERSION")))
            .create(file)
            .map_err(mcap_err)?;
        let strut_schema = writer
            .add_schema(
                STRUT_SCHEMA_NAME,
                "jsonschema",
                strut_schema().to_string().as_bytes(),
            )
            .map_err(mcap_err)?;
        let alert_schema = writer
            .add_schema(
                ALERT_SCHEMA_NAME,
                "jsonschema",
                alert_schema().to_string().as_bytes(),
            )
            .map_err(mcap_err)?;
        let mut meta = BTreeMap::new();
        meta.insert("site".to_string(), site.to_string());
        let alert_channel = writer
            .add_channel(alert_schema, "/alerts", "json", &meta)
            .map_err(mcap_err)?;
        Ok(Recorder {
            writer,
            strut_schema,
            truck_channels: vec![None; n_trucks],
            alert_channel,
            sequence: 0,
            buf: Vec::with_capacity(1024),
            site: site.to_string(),
            messages: 0,
        })
    }

    fn channel(&mut self, truck: u32, fleet: &Fleet) -> std::io::Result<u16> {
        if let Some(id) = self.truck_channels[truck as usize] {
            return Ok(id);
        }
        let mut meta = BTreeMap::new();
        meta.insert("site".to_string(), self.site.clone());
        meta.insert("truck".to_string(), fleet.name_of(truck).to_string());
        meta.insert("model".to_string(), fleet.model_name_of(truck).to_string());
        let topic = format!("/truck/{}/strut", fleet.name_of(truck));
        let id = self
            .writer
            .add_channel(self.strut_schema, &topic, "json", &meta)
            .map_err(mcap_err)?;
        self.truck_channels[truck as usize] = Some(id);
        Ok(id)
    }

    fn put(&mut self, channel_id: u16, time_ms: i64) -> std::io::Result<()> {
        let t = (time_ms.max(0) as u64) * 1_000_000;
        self.sequence = self.sequence.wrapping_add(1);
        self.writer
            .write_to_known_channel(
                &MessageHeader {
                    channel_id,
                    sequence: self.sequence,
                    log_time: t,
                    publish_time: t,
                },
                &self.buf,
            )
            .map_err(mcap_err)?;
        self.messages += 1;
        Ok(())
    }

    pub fn write_samples(
        &mut self,
        batch: &[StrutSample],
        derived: &[Derived],
        fleet: &Fleet,
    ) -> std::io::Result<()> {
        for (s, d) in batch.iter().zip(derived) {
            let ch = self.channel(s.truck, fleet)?;
            let grid = s.position_kind == PositionKind::Grid as u8;
            let geo = s.position_kind == PositionKind::Geodetic as u8;
            let msg = StrutMessage {
                truck: fleet.name_of(s.truck),
                model: fleet.model_name_of(s.truck),
                time_ms: s.time_ms,
                load_state: s.load().as_str(),
                gear: s.gear,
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
                lf_force_kn: d.force_kn[0],
                rf_force_kn: d.force_kn[1],
                lr_force_kn: d.force_kn[2],
                rr_force_kn: d.force_kn[3],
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
                lat_deg: geo.then_some(s.pos_a),
                lon_deg: geo.then_some(s.pos_b),
            };
            self.buf.clear();
            serde_json::to_writer(&mut self.buf, &msg)?;
            self.put(ch, s.time_ms)?;
        }
        Ok(())
    }

    /// Alerts are logged at their start time, so Foxglove shows them where they happened.
    pub fn write_alert(&mut self, alert: &AlertRecord, start_ms: i64) -> std::io::Result<()> {
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, alert)?;
        self.put(self.alert_channel, start_ms)
    }

    /// Write the run summary as MCAP metadata and finish the file (summary section, CRCs).
    pub fn finish(mut self, summary_json: &str) -> std::io::Result<()> {
        let mut m = BTreeMap::new();
        m.insert("summary_json".to_string(), summary_json.to_string());
        self.writer
            .write_metadata(&mcap::records::Metadata {
                name: "haulmon.run_summary".to_string(),
                metadata: m,
            })
            .map_err(mcap_err)?;
        self.writer.finish().map_err(mcap_err)?;
        let inner = self.writer.into_inner();
        inner.into_inner().map_err(|e| e.into_error())?.sync_all()
    }
}
