//! The summary's `incidents` section.

use std::collections::BTreeMap;

use haulmon_core::fleet::Fleet;

use super::{record, Cause, IncidentLayer, IncidentRecord, Level};

/// The summary's `incidents` section (docs/INCIDENTS.md, "In the summary").
#[derive(Debug, Clone, serde::Serialize, PartialEq)]
pub struct IncidentSummary {
    /// Incidents opened, closed and still open, by cause.
    pub opened: BTreeMap<&'static str, u64>,
    pub closed: BTreeMap<&'static str, u64>,
    pub open: BTreeMap<&'static str, u64>,
    /// Items a dispatcher sees: incidents opened at warning or above, or raised to it from info.
    pub items: u64,
    /// ... per hour from the first accepted sample to the last (null before an hour of samples).
    pub items_per_hour: Option<f64>,
    /// Alerts each cause took in; alerts no incident took (off every road, a sound truck's residuals,
    /// road events on a segment whose rule did not hold — taken back if it comes to hold within the
    /// window); alerts not judged yet (a daemon's, waiting for the other trucks' time or their
    /// cycle's verdict). The three add up to the alerts the run raised.
    pub alerts_by_cause: BTreeMap<&'static str, u64>,
    pub alerts_without_cause: u64,
    pub alerts_waiting: u64,
    /// The open incidents, most severe first, then oldest.
    pub open_incidents: Vec<OpenIncident>,
}

#[derive(Debug, Clone, serde::Serialize, PartialEq)]
pub struct OpenIncident {
    pub id: String,
    pub cause: &'static str,
    pub kind: &'static str,
    pub severity: &'static str,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub truck: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub segment: Option<u32>,
    pub opened: String,
    pub last: String,
    pub alerts_total: u64,
    pub reason: String,
}

impl IncidentLayer {
    /// The summary's section; `span_ms` is the time from the first accepted sample to the last.
    pub fn summary(&self, fleet: &Fleet, span_ms: Option<i64>) -> IncidentSummary {
        let by_cause = |counts: [u64; 4]| -> BTreeMap<&'static str, u64> {
            Cause::ALL
                .iter()
                .map(|c| (c.as_str(), counts[*c as usize]))
                .collect()
        };
        let mut open = [0u64; 4];
        let mut list: Vec<(Level, i64, OpenIncident)> = Vec::new();
        for i in self.open.values() {
            open[i.subject.kind.cause() as usize] += 1;
            let r = IncidentRecord::of(
                i,
                record::Change::Updated,
                i.last_ms,
                &self.site,
                fleet,
                &self.names,
            );
            list.push((
                i.level,
                i.opened_ms,
                OpenIncident {
                    id: r.id,
                    cause: r.cause,
                    kind: r.kind,
                    severity: r.severity,
                    truck: r.truck,
                    segment: r.segment,
                    opened: r.opened,
                    last: r.last,
                    alerts_total: r.alerts_total,
                    reason: r.reason,
                },
            ));
        }
        list.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.cmp(&b.1)).then(a.2.id.cmp(&b.2.id)));
        let t = &self.tally;
        IncidentSummary {
            opened: by_cause(t.opened),
            closed: by_cause(t.closed),
            open: by_cause(open),
            items: t.items,
            items_per_hour: span_ms.filter(|&ms| ms >= 3_600_000).map(|ms| {
                crate::sink::alerts::round(t.items as f64 / (ms as f64 / 3_600_000.0), 3)
            }),
            alerts_by_cause: by_cause(t.alerts_by_cause),
            alerts_without_cause: t.unattributed_alerts,
            alerts_waiting: self.events_waiting(),
            open_incidents: list.into_iter().map(|x| x.2).collect(),
        }
    }
}
