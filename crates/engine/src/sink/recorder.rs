//! recording.mcap: samples with their derived metrics, one topic per truck (`/truck/{id}/strut`, the truck
//! and model in the channel metadata), the alerts (`/alerts`) and the incident records (`/incidents`), so
//! Foxglove can plot any field.
//! `recording.encoding` picks the messages: protobuf with the schemas embedded (the default, sink/proto.rs:
//! samples as `haulmon.StrutSample` at full precision, alerts as `foxglove.Log` on `/alerts` and as
//! `haulmon.Alert` on `/alerts/record`), or JSON with JSON Schemas (values with fixed decimals, 0.1 kPa,
//! 1e-4 DFC; the alerts.jsonl record on `/alerts`). Every incidents.jsonl record goes to `/incidents` at
//! its `at_ms`: as `haulmon.Incident` (protobuf, with a `foxglove.Log` line on `/incidents/log`) or as the
//! record itself (JSON). Strut force is DFC x the channel's
//! `max_static_tire_load_kn` and is not repeated per message. Chunks are zstd-compressed; CRCs are
//! written for chunks, data and summary sections.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use super::alerts::AlertRecord;
use super::json_fmt::JsonObject;
use super::mcap_writer::McapWriter;
use super::proto;
use crate::analyze::Derived;
use crate::incidents::IncidentRecord;
use haulmon_core::config::RecordingEncoding;
use haulmon_core::fleet::Fleet;
use haulmon_core::sample::{PositionKind, StrutSample};

pub const STRUT_SCHEMA_NAME: &str = "haulmon.StrutSample";
pub const ALERT_SCHEMA_NAME: &str = "haulmon.Alert";
pub const INCIDENT_SCHEMA_NAME: &str = "haulmon.Incident";

fn num(description: &str) -> serde_json::Value {
    serde_json::json!({ "type": ["number", "null"], "description": description })
}

/// JSON Schema of the per-sample message.
pub fn strut_schema() -> serde_json::Value {
    let mut props = serde_json::Map::new();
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
    for s in haulmon_core::sample::STRUTS {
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

/// JSON Schema of the incident message (the incidents.jsonl record, docs/INCIDENTS.md).
pub fn incident_schema() -> serde_json::Value {
    let span = serde_json::json!({"type": "object", "properties": {
        "start": {"type": "string"}, "end": {"type": "string"}
    }});
    let cycle = serde_json::json!({"type": "object", "properties": {
        "start": {"type": "string"}, "end": {"type": "string"},
        "payload_ratio": {"type": "number"}, "mean_roll_kpa": {"type": "number"},
        "mean_pitch_kpa": {"type": "number"}
    }});
    serde_json::json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": INCIDENT_SCHEMA_NAME,
        "type": "object",
        "properties": {
            "id": {"type": "string"}, "seq": {"type": "integer"},
            "change": {"type": "string", "enum": ["opened", "updated", "closed"]},
            "at": {"type": "string"}, "at_ms": {"type": "integer", "description": "UTC ms since epoch"},
            "site": {"type": "string"},
            "cause": {"type": "string", "enum": ["road", "load", "truck", "sensor"]},
            "kind": {"type": "string"},
            "severity": {"type": "string", "enum": ["info", "warning", "critical"]},
            "truck": {"type": "string"}, "model": {"type": "string"},
            "segment": {"type": "integer"}, "route": {"type": "string"}, "index": {"type": "integer"},
            "strut": {"type": "string"}, "opened": {"type": "string"}, "start": {"type": "string"},
            "last": {"type": "string"}, "closed": {"type": "string"},
            "trucks": {"type": "array", "items": {"type": "string"}},
            "segments": {"type": "array", "items": {"type": "integer"}},
            "alerts": {"type": "object", "additionalProperties": {"type": "integer"}},
            "alerts_total": {"type": "integer"}, "cycles": {"type": "integer"},
            "findings": {"type": "integer"}, "peak": {"type": "number"}, "reason": {"type": "string"},
            "evidence": {"type": "object", "properties": {
                "alerts": {"type": "array", "items": {"type": "string"}},
                "cycles": {"type": "array", "items": cycle},
                "spans": {"type": "array", "items": span},
                "more": {"type": "integer"}
            }}
        }
    })
}

pub struct Recorder {
    writer: McapWriter<BufWriter<File>>,
    encoding: RecordingEncoding,
    strut_schema: u16,
    truck_channels: Vec<Option<u16>>,
    /// `/alerts`: the JSON record, or foxglove.Log.
    alert_channel: u16,
    /// `/alerts/record` (protobuf only): haulmon.Alert.
    record_channel: Option<u16>,
    /// `/incidents`: haulmon.Incident (protobuf) or the JSON record.
    incident_channel: u16,
    /// `/incidents/log` (protobuf only): foxglove.Log.
    incident_log_channel: Option<u16>,
    sequence: u32,
    buf: Vec<u8>,
    site: String,
    pub messages: u64,
    /// Where the last write-back hint started, bytes ([`Recorder::start_write_back`]).
    written_back: u64,
}

/// Bytes between write-back hints.
const WRITE_BACK_EVERY: u64 = 8 << 20;

impl Recorder {
    pub fn create(
        path: &Path,
        site: &str,
        n_trucks: usize,
        options: &haulmon_core::config::Recording,
        chunk_bytes: u64,
    ) -> std::io::Result<Recorder> {
        // 1 MiB, or one chunk when chunks are smaller: each chunk then reaches the file as it closes,
        // and a failed write (a full disk) shows at the chunk that met it.
        let capacity = (chunk_bytes as usize).clamp(64 << 10, 1 << 20);
        let file = BufWriter::with_capacity(capacity, File::create(path)?);
        // A chunk is the unit a killed writer loses: the chunks before it stay readable.
        let mut writer = McapWriter::new(
            file,
            concat!("haulmon ", env!("CARGO_PKG_VERSION")),
            options.zstd_level,
            chunk_bytes as usize,
        )?;
        let meta = vec![("site".to_string(), site.to_string())];
        let (strut_schema, alert_channel, record_channel, incident_channel, incident_log_channel) =
            match options.encoding {
                RecordingEncoding::Json => {
                    let strut = writer.add_schema(
                        STRUT_SCHEMA_NAME,
                        "jsonschema",
                        strut_schema().to_string().as_bytes(),
                    )?;
                    let alert = writer.add_schema(
                        ALERT_SCHEMA_NAME,
                        "jsonschema",
                        alert_schema().to_string().as_bytes(),
                    )?;
                    let alerts = writer.add_channel(alert, "/alerts", "json", &meta)?;
                    let incident = writer.add_schema(
                        INCIDENT_SCHEMA_NAME,
                        "jsonschema",
                        incident_schema().to_string().as_bytes(),
                    )?;
                    let incidents = writer.add_channel(incident, "/incidents", "json", &meta)?;
                    (strut, alerts, None, incidents, None)
                }
                RecordingEncoding::Protobuf => {
                    let mut schema =
                        |name: &str| writer.add_schema(name, "protobuf", &proto::schema_data(name));
                    let strut = schema(STRUT_SCHEMA_NAME)?;
                    let log = schema(proto::LOG_SCHEMA_NAME)?;
                    let alert = schema(ALERT_SCHEMA_NAME)?;
                    let alerts = writer.add_channel(log, "/alerts", "protobuf", &meta)?;
                    let records = writer.add_channel(alert, "/alerts/record", "protobuf", &meta)?;
                    let incident = writer.add_schema(
                        INCIDENT_SCHEMA_NAME,
                        "protobuf",
                        &proto::schema_data(INCIDENT_SCHEMA_NAME),
                    )?;
                    let incidents =
                        writer.add_channel(incident, "/incidents", "protobuf", &meta)?;
                    let incident_log =
                        writer.add_channel(log, "/incidents/log", "protobuf", &meta)?;
                    (strut, alerts, Some(records), incidents, Some(incident_log))
                }
            };
        Ok(Recorder {
            writer,
            encoding: options.encoding,
            strut_schema,
            truck_channels: vec![None; n_trucks],
            alert_channel,
            record_channel,
            incident_channel,
            incident_log_channel,
            sequence: 0,
            buf: Vec::with_capacity(1024),
            site: site.to_string(),
            messages: 0,
            written_back: 0,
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
        // Strut force is not repeated in every message: force_kn = dfc x max_static_tire_load_kn.
        let m = fleet.model_of(truck);
        meta.insert(
            "max_static_tire_load_kn".to_string(),
            m.max_static_tire_load_kn.to_string(),
        );
        meta.insert(
            "front_strut_area_m2".to_string(),
            m.front_strut_area_m2.to_string(),
        );
        meta.insert(
            "rear_strut_area_m2".to_string(),
            m.rear_strut_area_m2.to_string(),
        );
        let topic = format!("/truck/{}/strut", fleet.name_of(truck));
        let id = self.writer.add_channel(
            self.strut_schema,
            &topic,
            self.message_encoding(),
            &meta.into_iter().collect::<Vec<_>>(),
        )?;
        self.truck_channels[truck as usize] = Some(id);
        Ok(id)
    }

    fn message_encoding(&self) -> &'static str {
        match self.encoding {
            RecordingEncoding::Json => "json",
            RecordingEncoding::Protobuf => "protobuf",
        }
    }

    fn put(&mut self, channel_id: u16, time_ms: i64) -> std::io::Result<()> {
        let buf = std::mem::take(&mut self.buf);
        let put = self.put_bytes(channel_id, time_ms, &buf);
        self.buf = buf;
        put
    }

    fn put_bytes(&mut self, channel_id: u16, time_ms: i64, data: &[u8]) -> std::io::Result<()> {
        let t = (time_ms.max(0) as u64) * 1_000_000;
        self.sequence = self.sequence.wrapping_add(1);
        self.writer.write(channel_id, self.sequence, t, data)?;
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
            self.buf.clear();
            match self.encoding {
                RecordingEncoding::Json => encode_sample(&mut self.buf, s, d),
                RecordingEncoding::Protobuf => proto::encode_sample(&mut self.buf, s, d),
            }
            self.put(ch, s.time_ms)?;
        }
        self.start_write_back();
        Ok(())
    }

    /// Every few MiB, start the write-back of what the file got since the last time
    /// ([`super::write_back`]).
    fn start_write_back(&mut self) {
        let written = self.writer.bytes_written();
        if written < self.written_back + WRITE_BACK_EVERY + (1 << 20) {
            return;
        }
        super::write_back::start_write_back(self.writer.get_ref().get_ref(), self.written_back);
        // The next hint starts before what the 1 MiB write buffer may still have held.
        self.written_back = written.saturating_sub(1 << 20);
    }

    /// Alerts are logged at their start time, so Foxglove shows them where they happened.
    pub fn write_alert(&mut self, alert: &AlertRecord, start_ms: i64) -> std::io::Result<()> {
        let mut e = Encoded::default();
        e.alert(alert, start_ms, self.encoding)?;
        self.write_encoded(&e, self.alert_channel, self.record_channel)
    }

    /// An incident record (as written to incidents.jsonl), logged at its time (`at_ms`).
    pub fn write_incident(&mut self, record: &IncidentRecord) -> std::io::Result<()> {
        let mut e = Encoded::default();
        e.incident(record, self.encoding)?;
        self.write_encoded(&e, self.incident_channel, self.incident_log_channel)
    }

    /// Encoded messages: each first on `main`, its second (protobuf only) on `second`.
    fn write_encoded(
        &mut self,
        e: &Encoded,
        main: u16,
        second: Option<u16>,
    ) -> std::io::Result<()> {
        for &(at_ms, ref first, ref other) in &e.items {
            self.put_bytes(main, at_ms, &e.bytes[first.clone()])?;
            if let Some(ch) = second.filter(|_| !other.is_empty()) {
                self.put_bytes(ch, at_ms, &e.bytes[other.clone()])?;
            }
        }
        Ok(())
    }

    /// Write the run summary as MCAP metadata and finish the file (summary section, CRCs).
    /// A metadata record `name` in the file now (the daemon's note of a gap before this file).
    pub fn write_note(&mut self, name: &str, pairs: &[(String, String)]) -> std::io::Result<()> {
        self.writer.write_metadata(name, pairs)
    }

    pub fn finish(mut self, summary_json: &str) -> std::io::Result<()> {
        self.writer.write_metadata(
            "haulmon.run_summary",
            &[("summary_json".to_string(), summary_json.to_string())],
        )?;
        let file = self.writer.finish()?;
        let file = file.into_inner().map_err(|e| e.into_error())?;
        crate::durable::sync_file(&file, false)
    }
}

/// One sample and its derived metrics as the JSON message of `/truck/{id}/strut`.
pub fn encode_sample(buf: &mut Vec<u8>, s: &StrutSample, d: &Derived) {
    use haulmon_core::sample::STRUTS;
    const KPA: [&str; 4] = ["lf_kpa", "rf_kpa", "lr_kpa", "rr_kpa"];
    const DFC: [&str; 4] = ["lf_dfc", "rf_dfc", "lr_dfc", "rr_dfc"];
    const DYN: [&str; 4] = [
        "lf_dynamic_kpa",
        "rf_dynamic_kpa",
        "lr_dynamic_kpa",
        "rr_dynamic_kpa",
    ];
    debug_assert_eq!(STRUTS.len(), 4);
    let mut o = JsonObject::begin(buf);
    o.int("time_ms", s.time_ms);
    o.plain_str("load_state", s.load().as_str());
    o.int("gear", s.gear as i64);
    o.fixed("payload_t", s.payload_t as f64, 1);
    o.fixed("speed_mps", s.speed_mps as f64, 2);
    o.fixed("service_hours_h", s.service_hours_h, 2);
    for k in 0..4 {
        o.fixed(KPA[k], s.strut_kpa[k] as f64, 1);
    }
    o.fixed("rack_kpa", d.torsion.rack_kpa as f64, 1);
    o.fixed("pitch_kpa", d.torsion.pitch_kpa as f64, 1);
    o.fixed("roll_kpa", d.torsion.roll_kpa as f64, 1);
    for k in 0..4 {
        o.fixed(DFC[k], d.dfc[k] as f64, 4);
    }
    for k in 0..4 {
        o.fixed(DYN[k], d.dynamic_kpa[k] as f64, 1);
    }
    if s.position_kind == PositionKind::Grid as u8 {
        o.fixed("x_m", s.pos_a, 1);
        o.fixed("y_m", s.pos_b, 1);
        if !s.pos_c.is_nan() {
            o.fixed("z_m", s.pos_c, 1);
        }
    } else if s.position_kind == PositionKind::Geodetic as u8 {
        o.fixed("lat_deg", s.pos_a, 7);
        o.fixed("lon_deg", s.pos_b, 7);
    }
    o.end();
}

/// The recorder on its own thread, fed through a bounded channel (blocking when full: replay never drops).
/// Batches travel in recycled buffers, so the hot path does not allocate.
pub struct RecorderThread {
    encoding: RecordingEncoding,
    tx: Option<std::sync::mpsc::SyncSender<RecorderMsg>>,
    recycled: std::sync::mpsc::Receiver<(Vec<StrutSample>, Vec<Derived>)>,
    handle: Option<std::thread::JoinHandle<std::io::Result<()>>>,
}

/// A batch's alerts or incident records as messages, encoded where the records are (the analysis
/// thread), all in one buffer: a record is a dozen small strings (an incident's, dozens), and a copy of
/// each sent to the recorder thread and dropped there cost more than encoding it (synth week: the
/// copies and their frees, split between the threads, were some 2 % of the replay's CPU time).
#[derive(Default)]
struct Encoded {
    bytes: Vec<u8>,
    /// Per record: its log time, its message (`/alerts`, `/incidents`) and its second one in protobuf
    /// (`/alerts/record`, `/incidents/log`; empty in JSON), as ranges of `bytes`.
    items: Vec<(i64, std::ops::Range<usize>, std::ops::Range<usize>)>,
}

impl Encoded {
    fn alert(
        &mut self,
        alert: &AlertRecord,
        start_ms: i64,
        encoding: RecordingEncoding,
    ) -> std::io::Result<()> {
        let a = self.bytes.len();
        match encoding {
            RecordingEncoding::Json => serde_json::to_writer(&mut self.bytes, alert)?,
            RecordingEncoding::Protobuf => proto::encode_log(&mut self.bytes, alert, start_ms),
        }
        let b = self.bytes.len();
        if encoding == RecordingEncoding::Protobuf {
            proto::encode_alert(&mut self.bytes, alert, start_ms);
        }
        self.items.push((start_ms, a..b, b..self.bytes.len()));
        Ok(())
    }

    fn incident(
        &mut self,
        record: &IncidentRecord,
        encoding: RecordingEncoding,
    ) -> std::io::Result<()> {
        let a = self.bytes.len();
        match encoding {
            RecordingEncoding::Json => serde_json::to_writer(&mut self.bytes, record)?,
            RecordingEncoding::Protobuf => proto::encode_incident(&mut self.bytes, record),
        }
        let b = self.bytes.len();
        if encoding == RecordingEncoding::Protobuf {
            proto::encode_incident_log(&mut self.bytes, record);
        }
        self.items.push((record.at_ms, a..b, b..self.bytes.len()));
        Ok(())
    }
}

enum RecorderMsg {
    Batch(Vec<StrutSample>, Vec<Derived>),
    /// Alerts logged at their start times, in order, encoded.
    Alerts(Encoded),
    /// Incident records as incidents.jsonl got them, in order, encoded.
    Incidents(Encoded),
    Finish(String),
}

impl RecorderThread {
    pub fn spawn(mut recorder: Recorder, fleet: std::sync::Arc<Fleet>) -> RecorderThread {
        // 32 messages (a batch's samples are one, its alerts another; at most 32 x 4,096 samples, ~15 MB)
        // cover a chunk's compression (~20 ms, about five batches of analysis), so the analysis thread
        // does not wait it out: synth week, default config, 5.4-5.6 s with 4 against 4.2 s with 32.
        let (tx, rx) = std::sync::mpsc::sync_channel::<RecorderMsg>(32);
        let (back_tx, recycled) = std::sync::mpsc::channel();
        let encoding = recorder.encoding;
        let handle = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || {
                for msg in rx {
                    match msg {
                        RecorderMsg::Batch(mut b, mut d) => {
                            recorder.write_samples(&b, &d, &fleet)?;
                            b.clear();
                            d.clear();
                            // The pipeline may have finished taking buffers; then they are just dropped.
                            let _ = back_tx.send((b, d));
                        }
                        RecorderMsg::Alerts(e) => {
                            let (main, second) = (recorder.alert_channel, recorder.record_channel);
                            recorder.write_encoded(&e, main, second)?;
                        }
                        RecorderMsg::Incidents(e) => {
                            let (main, second) =
                                (recorder.incident_channel, recorder.incident_log_channel);
                            recorder.write_encoded(&e, main, second)?;
                        }
                        RecorderMsg::Finish(summary) => return recorder.finish(&summary),
                    }
                }
                Err(std::io::Error::other(
                    "recorder input closed before the run finished",
                ))
            })
            .expect("spawn recorder thread");
        RecorderThread {
            encoding,
            tx: Some(tx),
            recycled,
            handle: Some(handle),
        }
    }

    fn send(&mut self, msg: RecorderMsg) -> std::io::Result<()> {
        let sent = self
            .tx
            .as_ref()
            .map(|tx| tx.send(msg).is_ok())
            .unwrap_or(false);
        if sent {
            return Ok(());
        }
        // The thread stopped on an error (disk full, say): report that error, not the closed channel.
        Err(self
            .join()
            .err()
            .unwrap_or_else(|| std::io::Error::other("recorder stopped")))
    }

    /// The error the thread stopped on, if it has stopped (a failed write), without waiting; None while
    /// it runs. The daemon looks between batches, so that a recording that failed while no batch came
    /// is known to have stopped.
    pub fn stopped_on_error(&mut self) -> Option<std::io::Error> {
        if !self.handle.as_ref().is_some_and(|h| h.is_finished()) {
            return None;
        }
        self.join().err()
    }

    fn join(&mut self) -> std::io::Result<()> {
        self.tx = None;
        match self.handle.take() {
            Some(h) => h
                .join()
                .map_err(|_| std::io::Error::other("recorder thread panicked"))?,
            None => Err(std::io::Error::other("recorder already stopped")),
        }
    }

    pub fn write_samples(
        &mut self,
        batch: &[StrutSample],
        derived: &[Derived],
    ) -> std::io::Result<()> {
        let (mut b, mut d) = self.recycled.try_recv().unwrap_or_else(|_| {
            (
                Vec::with_capacity(batch.len()),
                Vec::with_capacity(batch.len()),
            )
        });
        b.extend_from_slice(batch);
        d.extend_from_slice(derived);
        self.send(RecorderMsg::Batch(b, d))
    }

    /// Record alerts (a batch's, in order) after what was sent before.
    /// `alerts[k]` logged at `start_ms[k]`.
    pub fn write_alerts(
        &mut self,
        alerts: &[AlertRecord],
        start_ms: &[i64],
    ) -> std::io::Result<()> {
        let mut e = Encoded::default();
        for (a, &at) in alerts.iter().zip(start_ms) {
            e.alert(a, at, self.encoding)?;
        }
        self.send(RecorderMsg::Alerts(e))
    }

    /// Record incident records (those just written to incidents.jsonl, in order) after what was sent
    /// before.
    pub fn write_incidents(&mut self, records: &[IncidentRecord]) -> std::io::Result<()> {
        let mut e = Encoded::default();
        for r in records {
            e.incident(r, self.encoding)?;
        }
        self.send(RecorderMsg::Incidents(e))
    }

    /// Finish the file and wait for the thread; returns the first error the recorder met.
    pub fn finish(mut self, summary_json: &str) -> std::io::Result<()> {
        self.send(RecorderMsg::Finish(summary_json.to_string()))?;
        self.join()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use prost::Message as _;

    /// The incident records given to the recorder come back from `/incidents`, in order, at their time
    /// (`at_ms`), read by the `mcap` crate: in JSON as the incidents.jsonl line itself, in protobuf as
    /// haulmon.Incident with every field, with a foxglove.Log line each on `/incidents/log`.
    #[test]
    fn incident_records_are_recorded_on_their_topic_in_both_encodings() {
        let records = proto::test_incident_records();
        for encoding in [RecordingEncoding::Protobuf, RecordingEncoding::Json] {
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("recording.mcap");
            let options = haulmon_core::config::Recording {
                enabled: true,
                zstd_level: 1,
                encoding,
            };
            let mut r = Recorder::create(&path, "KUC", 1, &options, 1 << 20).unwrap();
            for rec in &records {
                r.write_incident(rec).unwrap();
            }
            r.finish("{}").unwrap();
            let bytes = std::fs::read(&path).unwrap();
            let mut got = Vec::new();
            let mut logs = 0;
            for m in mcap::MessageStream::new(&bytes).unwrap() {
                let m = m.unwrap();
                match m.channel.topic.as_str() {
                    "/incidents" => {
                        assert_eq!(m.channel.message_encoding, r_encoding(encoding));
                        let schema = m.channel.schema.as_ref().unwrap();
                        assert_eq!(schema.name, INCIDENT_SCHEMA_NAME);
                        got.push((m.log_time, m.data.into_owned()));
                    }
                    "/incidents/log" => {
                        assert_eq!(encoding, RecordingEncoding::Protobuf);
                        let log = proto::LogMsg::decode(&m.data[..]).unwrap();
                        assert!(log.message.contains(&records[logs].id), "{log:?}");
                        assert_eq!(m.log_time, records[logs].at_ms as u64 * 1_000_000);
                        logs += 1;
                    }
                    other => panic!("unexpected topic {other}"),
                }
            }
            assert_eq!(got.len(), records.len());
            for ((t, data), rec) in got.iter().zip(&records) {
                assert_eq!(*t, rec.at_ms as u64 * 1_000_000);
                match encoding {
                    RecordingEncoding::Json => {
                        assert_eq!(data, &serde_json::to_vec(rec).unwrap());
                    }
                    RecordingEncoding::Protobuf => {
                        let m = proto::IncidentMsg::decode(&data[..]).unwrap();
                        assert_eq!(
                            proto::incident_msg_as_json(&m),
                            serde_json::to_value(rec).unwrap()
                        );
                    }
                }
            }
            let expected_logs = match encoding {
                RecordingEncoding::Protobuf => records.len(),
                RecordingEncoding::Json => 0,
            };
            assert_eq!(logs, expected_logs);
        }
    }

    fn r_encoding(e: RecordingEncoding) -> &'static str {
        match e {
            RecordingEncoding::Json => "json",
            RecordingEncoding::Protobuf => "protobuf",
        }
    }
}
