//! An incident's records in incidents.jsonl: one per change (opened, updated, closed), each with the
//! incident as it stands and the evidence gained since its previous record. The layout is a stable
//! interface (docs/INCIDENTS.md).

use serde::Serialize;

use haulmon_core::fleet::Fleet;
use haulmon_core::sample::STRUTS;
use haulmon_core::time::format_utc_ms;

use super::{Cause, Incident, Kind};
use crate::analyze::sensor_health::SensorFault;
use crate::analyze::EventKind;
use crate::sink::alerts::round;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Change {
    Opened,
    Updated,
    Closed,
}

/// Segment names for the records: [segment] -> (route, index on it).
#[derive(Debug, Clone, Default)]
pub struct Names {
    pub segments: Vec<(String, usize)>,
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct CycleRecord {
    pub start: String,
    pub end: String,
    pub payload_ratio: f64,
    pub mean_roll_kpa: f64,
    pub mean_pitch_kpa: f64,
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SpanRecord {
    pub start: String,
    pub end: String,
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Evidence {
    /// Alert ids (alerts.jsonl) that joined the incident since its previous record.
    pub alerts: Vec<String>,
    /// Loaded cycles that joined (load incidents).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub cycles: Vec<CycleRecord>,
    /// Sensor findings' or empty runs' spans that joined (sensor and truck incidents).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub spans: Vec<SpanRecord>,
    /// Evidence beyond the lists' limit, counted only.
    pub more: u64,
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct IncidentRecord {
    /// `{site}-{cause}-{kind}-{subject}-{opened_ms}`: stable across reruns and restarts.
    pub id: String,
    /// The record's number within its incident (0 = opened): `id` and `seq` name one record.
    pub seq: u32,
    pub change: Change,
    /// Sample time of the change.
    pub at: String,
    pub at_ms: i64,
    pub site: String,
    pub cause: &'static str,
    pub kind: &'static str,
    pub severity: &'static str,
    /// The truck it is about (load, truck, sensor).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub truck: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub model: Option<String>,
    /// The segment it is about (road), with its route and index: its work order is the segment's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub segment: Option<u32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub route: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub index: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub strut: Option<&'static str>,
    pub opened: String,
    /// First and last evidence.
    pub start: String,
    pub last: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub closed: Option<String>,
    pub trucks: Vec<String>,
    /// Segments where its alerts happened.
    pub segments: Vec<u32>,
    /// Member alerts by kind, and in all.
    pub alerts: std::collections::BTreeMap<&'static str, u64>,
    pub alerts_total: u64,
    pub cycles: u64,
    /// Sensor findings, or empty runs judged (truck).
    pub findings: u64,
    /// The kind's measure: worst payload ratio (overload), worst mean roll or pitch, kPa (off-centre),
    /// static bias, kPa (strut bias), events in the road window (rough segment), spike height, kPa,
    /// or samples (stuck strut, clock jump).
    pub peak: f64,
    /// What it is, in a sentence.
    pub reason: String,
    pub evidence: Evidence,
}

impl IncidentRecord {
    pub fn of(
        i: &Incident,
        change: Change,
        at_ms: i64,
        site: &str,
        fleet: &Fleet,
        names: &Names,
    ) -> IncidentRecord {
        let s = i.subject;
        let cause = s.kind.cause();
        let (truck, segment) = match cause {
            Cause::Road => (None, Some(s.of)),
            _ => (Some(s.of), None),
        };
        let seg_name = segment.and_then(|g| names.segments.get(g as usize));
        let subject = match (truck, segment) {
            (Some(t), _) => fleet.name_of(t).to_string(),
            (_, Some(g)) => format!("seg{g}"),
            _ => unreachable!("a subject is a truck or a segment"),
        };
        let strut = (s.strut != 255).then(|| STRUTS[s.strut as usize]);
        let strut_upper = strut.map(|x| x.to_uppercase());
        let id = format!(
            "{site}-{}-{}-{subject}{}-{}",
            cause.as_str(),
            s.kind.as_str(),
            strut_upper
                .as_deref()
                .map_or(String::new(), |x| format!("-{x}")),
            i.opened_ms
        );
        let alerts: std::collections::BTreeMap<&'static str, u64> = i
            .alerts
            .iter()
            .map(|(k, n)| (EventKind::ALL[*k as usize].as_str(), *n))
            .collect();
        let n = &i.new;
        IncidentRecord {
            id,
            seq: i.records,
            change,
            at: format_utc_ms(at_ms),
            at_ms,
            site: site.to_string(),
            cause: cause.as_str(),
            kind: s.kind.as_str(),
            severity: i.level.as_str(),
            truck: truck.map(|t| fleet.name_of(t).to_string()),
            model: truck.map(|t| fleet.model_name_of(t).to_string()),
            segment,
            route: seg_name.map(|n| n.0.clone()),
            index: seg_name.map(|n| n.1),
            strut: strut.map(|x| match x {
                "lf" => "LF",
                "rf" => "RF",
                "lr" => "LR",
                _ => "RR",
            }),
            opened: format_utc_ms(i.opened_ms),
            start: format_utc_ms(i.start_ms),
            last: format_utc_ms(i.last_ms),
            closed: i.closed_ms.map(format_utc_ms),
            trucks: i
                .trucks
                .iter()
                .map(|t| fleet.name_of(*t).to_string())
                .collect(),
            segments: i.segments.iter().copied().collect(),
            alerts_total: i.alerts_total(),
            alerts,
            cycles: i.cycles,
            findings: i.findings,
            peak: round(i.peak, 4),
            reason: reason(i, &subject, seg_name, strut_upper.as_deref()),
            evidence: Evidence {
                alerts: n.alerts.iter().map(|a| a.id(site, fleet)).collect(),
                cycles: n
                    .cycles
                    .iter()
                    .map(|c| CycleRecord {
                        start: format_utc_ms(c.start_ms),
                        end: format_utc_ms(c.end_ms),
                        payload_ratio: round(c.payload_ratio, 4),
                        mean_roll_kpa: round(c.mean_roll_kpa, 1),
                        mean_pitch_kpa: round(c.mean_pitch_kpa, 1),
                    })
                    .collect(),
                spans: n
                    .spans
                    .iter()
                    .map(|(a, b)| SpanRecord {
                        start: format_utc_ms(*a),
                        end: format_utc_ms(*b),
                    })
                    .collect(),
                more: n.more,
            },
        }
    }
}

/// The plain-language reason: who, what, how much, over what time.
fn reason(
    i: &Incident,
    subject: &str,
    segment: Option<&(String, usize)>,
    strut: Option<&str>,
) -> String {
    let span_h = (i.last_ms - i.start_ms) as f64 / 3_600_000.0;
    let span = if span_h < 1.0 {
        format!("{:.0} min", span_h * 60.0)
    } else {
        format!("{span_h:.1} h")
    };
    let alerts = i.alerts_total();
    match i.subject.kind {
        Kind::RoughSegment => {
            let place = segment.map_or(subject.to_string(), |(route, index)| {
                format!("{route} segment {index} ({subject})")
            });
            let kinds: Vec<String> = i
                .alerts
                .iter()
                .map(|(k, n)| format!("{n} {}", EventKind::ALL[*k as usize].as_str()))
                .collect();
            format!(
                "{} trucks, {} at {place} in {span}: a rough road, for the grader",
                i.trucks.len(),
                kinds.join(", ")
            )
        }
        Kind::Overload => format!(
            "{subject}: {} cycles above the overload limit (worst {:.0} % of rated) in {span}, \
             {alerts} alerts folded in",
            i.cycles,
            i.peak * 100.0
        ),
        Kind::OffCentreLoad => format!(
            "{subject}: {} cycles loaded off-centre (mean bias up to {:.0} kPa) in {span}; \
             {alerts} rack/pitch/roll alerts of those cycles folded in",
            i.cycles, i.peak
        ),
        Kind::StrutBias => format!(
            "{subject}: static rack {:+.0} kPa and roll {:+.0} kPa on its empty runs ({}), \
             beyond the limit whatever the load or road: a strut charge or suspension fault; \
             {alerts} alerts folded in",
            i.detail[0],
            i.detail[1],
            super::rules::suspect_struts(i.detail[0], i.detail[1])
        ),
        Kind::Sensor(f) => {
            let on = strut.map_or(String::new(), |s| format!(" {s} strut"));
            match f {
                SensorFault::Stuck => format!(
                    "{subject}{on} sensor stuck ({} times, longest {:.0} samples) in {span}",
                    i.findings, i.peak
                ),
                SensorFault::Spike => format!(
                    "{subject}{on} sensor: {} single-sample spikes (up to {:.0} kPa) in {span}",
                    i.findings, i.peak
                ),
                SensorFault::Dropout => format!(
                    "{subject}: {} dropouts of the log while moving in {span}",
                    i.findings
                ),
                SensorFault::ClockJump => format!(
                    "{subject}: the logger's clock went back ({} times, {:.0} rows rejected)",
                    i.findings, i.peak
                ),
            }
        }
    }
}
