//! The run summary: summary.json (machine-readable, docs/OUTPUTS.md) and a short human table.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use serde::Serialize;

use crate::analyze::dfc::DfcSummary;
use crate::analyze::mlr::MlrSummary;
use crate::analyze::payload::{FleetPayload, PayloadStats};
use crate::analyze::rough_road::RoughRoadStats;
use crate::analyze::segments::RoadMatch;
use crate::analyze::torsion::MetricStats;
use crate::analyze::Analyzers;
use haulmon_core::fleet::Fleet;

/// Row counts; `read == accepted + rejected` always.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct RowCounts {
    pub read: u64,
    pub accepted: u64,
    pub rejected: u64,
    /// Rejected rows by reason code.
    pub rejected_by_reason: BTreeMap<String, u64>,
    /// Rejected rows counted but not kept in rejected.csv, beyond `log.max_rejected_rows` (replay).
    pub rejected_not_kept: u64,
}

#[derive(Debug, Clone, Serialize)]
pub struct TorsionSummary {
    pub rack: MetricStats,
    pub pitch: MetricStats,
    pub roll: MetricStats,
}

#[derive(Debug, Clone, Serialize)]
pub struct TruckSummary {
    pub truck: String,
    pub model: String,
    pub samples: u64,
    pub loaded_share: Option<f64>,
    pub first_sample: Option<String>,
    pub last_sample: Option<String>,
    pub torsion: TorsionSummary,
    pub dfc: DfcSummary,
    pub rough_road: RoughRoadStats,
    pub payload: PayloadStats,
    /// Strut-pressure residuals against the MLR predictors; null when no sample had a predictor.
    pub mlr: Option<MlrSummary>,
    /// How its samples met the site's roads; null with `segments.enabled = false`.
    pub road: Option<RoadMatching>,
    /// Static rack, pitch and roll of its runs by load state: the suspension's condition
    /// (docs/INCIDENTS.md, "truck").
    pub condition: TruckCondition,
    /// Frame damage from rainflow-counted rack, pitch and roll (docs/OUTPUTS.md "Frame fatigue"); null
    /// with `frame_fatigue.enabled = false`.
    pub frame_fatigue: Option<crate::analyze::frame_fatigue::TruckFrameFatigue>,
}

/// A truck's static bias per load state: each metric's last run median, mean over the runs and trend.
#[derive(Debug, Clone, Serialize)]
pub struct TruckCondition {
    pub empty: BiasSummary,
    pub loaded: BiasSummary,
}

#[derive(Debug, Clone, Serialize)]
pub struct BiasSummary {
    /// Runs judged (at least `incidents.truck_min_run_samples` moving samples).
    pub runs: u64,
    pub rack: MetricTrend,
    pub pitch: MetricTrend,
    pub roll: MetricTrend,
}

#[derive(Debug, Clone, Serialize)]
pub struct MetricTrend {
    /// Median of the last run, kPa.
    pub last_kpa: Option<f64>,
    /// Mean of the runs' medians, kPa.
    pub mean_kpa: Option<f64>,
    /// Least-squares slope of the runs' medians, kPa per day.
    pub trend_kpa_per_day: Option<f64>,
}

impl BiasSummary {
    fn of(trends: &[crate::analyze::static_bias::Trend; 3]) -> BiasSummary {
        let m = |t: &crate::analyze::static_bias::Trend| MetricTrend {
            last_kpa: t.last_kpa,
            mean_kpa: t.mean_kpa().map(|v| super::alerts::round(v, 1)),
            trend_kpa_per_day: t.slope_kpa_per_day().map(|v| super::alerts::round(v, 2)),
        };
        BiasSummary {
            runs: trends[0].runs(),
            rack: m(&trends[0]),
            pitch: m(&trends[1]),
            roll: m(&trends[2]),
        }
    }
}

/// Road matching counts with the unmatched share of the moving samples (docs/OUTPUTS.md).
#[derive(Debug, Clone, Serialize)]
pub struct RoadMatching {
    #[serde(flatten)]
    pub counts: RoadMatch,
    /// (unmatched + no_position) / moving samples; null when none moved.
    pub unmatched_share: Option<f64>,
}

impl From<RoadMatch> for RoadMatching {
    fn from(counts: RoadMatch) -> RoadMatching {
        RoadMatching {
            unmatched_share: counts.unmatched_share().map(|v| (v * 1e4).round() / 1e4),
            counts,
        }
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub haulmon_version: &'static str,
    /// Which models produced the figures: the hash of the model sources that also keys the calibration
    /// cache (`calibration_cache::model_version`).
    pub model_version: &'static str,
    pub site: String,
    pub inputs: Vec<String>,
    pub rows: RowCounts,
    /// Files whose header was unusable, with the reason; their lines are in rejected.csv.
    pub unusable_files: Vec<UnusableFile>,
    pub alerts_total: u64,
    pub alerts_by_kind: BTreeMap<String, u64>,
    pub fleet_payload: FleetPayload,
    /// The whole fleet's road matching; null with `segments.enabled = false`.
    pub road: Option<RoadMatching>,
    /// Incidents by cause (docs/INCIDENTS.md).
    pub incidents: crate::incidents::IncidentSummary,
    /// The fleet's frame damage and the S-N curve (docs/OUTPUTS.md "Frame fatigue"); null with
    /// `frame_fatigue.enabled = false`.
    pub frame_fatigue: Option<crate::analyze::frame_fatigue::FleetFrameFatigue>,
    /// The 10 segments with the most frame damage per pass (at least `frame_fatigue.min_passes`).
    pub frame_fatigue_segments: Vec<crate::analyze::frame_fatigue::SegmentFrameFatigue>,
    /// Trucks with at least one accepted sample, in equipment-id order.
    pub trucks: Vec<TruckSummary>,
}

#[derive(Debug, Clone, Serialize)]
pub struct UnusableFile {
    pub file: String,
    pub reason: String,
}

/// Per-truck sample counters kept by the pipeline.
#[derive(Debug, Clone, Default)]
pub struct TruckCounts {
    pub samples: u64,
    pub loaded: u64,
    pub first_ms: Option<i64>,
    pub last_ms: Option<i64>,
}

haulmon_core::snapshot_fields!(TruckCounts {
    samples,
    loaded,
    first_ms,
    last_ms,
});

impl TruckCounts {
    pub fn count(&mut self, s: &haulmon_core::sample::StrutSample) {
        self.samples += 1;
        if s.load() == haulmon_core::sample::LoadState::Loaded {
            self.loaded += 1;
        }
        self.first_ms.get_or_insert(s.time_ms);
        self.last_ms = Some(s.time_ms);
    }
}

pub struct SummaryInputs<'a> {
    pub site: &'a str,
    pub inputs: Vec<String>,
    pub rows: RowCounts,
    pub unusable_files: Vec<(String, String)>,
    pub alerts_by_kind: BTreeMap<String, u64>,
    pub counts: &'a [TruckCounts],
    pub analyzers: &'a Analyzers,
    pub incidents: &'a crate::incidents::IncidentLayer,
    pub fleet: &'a Fleet,
}

impl Summary {
    pub fn build(i: SummaryInputs<'_>) -> Summary {
        use haulmon_core::time::format_utc_ms;
        let a = i.analyzers;
        let trucks = (0..i.fleet.len() as u32)
            .filter(|&t| i.counts[t as usize].samples > 0)
            .map(|t| {
                let c = &i.counts[t as usize];
                let [rack, pitch, roll] = *a.torsion.stats(t);
                TruckSummary {
                    truck: i.fleet.name_of(t).to_string(),
                    model: i.fleet.model_name_of(t).to_string(),
                    samples: c.samples,
                    loaded_share: Some(c.loaded as f64 / c.samples as f64),
                    first_sample: c.first_ms.map(format_utc_ms),
                    last_sample: c.last_ms.map(format_utc_ms),
                    torsion: TorsionSummary { rack, pitch, roll },
                    dfc: a.dfc.summary(t),
                    rough_road: a.rough_road.stats(t),
                    payload: a.payload.stats(t, i.fleet),
                    mlr: a.mlr.summary(t),
                    road: a.segments.as_ref().map(|seg| seg.road_match(t).into()),
                    condition: {
                        let tr = a.bias.trends(t);
                        TruckCondition {
                            empty: BiasSummary::of(&tr[0]),
                            loaded: BiasSummary::of(&tr[1]),
                        }
                    },
                    frame_fatigue: a.frame_fatigue.as_ref().map(|f| f.truck(t)),
                }
            })
            .collect();
        let first = i.counts.iter().filter_map(|c| c.first_ms).min();
        let last = i.counts.iter().filter_map(|c| c.last_ms).max();
        let span_ms = first.zip(last).map(|(a, b)| b - a);
        let segment_names = a
            .segments
            .as_ref()
            .map_or_else(Vec::new, |seg| seg.segment_names());
        Summary {
            haulmon_version: env!("CARGO_PKG_VERSION"),
            model_version: crate::calibration_cache::model_version(),
            site: i.site.to_string(),
            inputs: i.inputs,
            rows: i.rows,
            unusable_files: i
                .unusable_files
                .into_iter()
                .map(|(file, reason)| UnusableFile { file, reason })
                .collect(),
            alerts_total: i.alerts_by_kind.values().sum(),
            alerts_by_kind: i.alerts_by_kind,
            fleet_payload: a.payload.fleet_stats(i.fleet),
            road: a.segments.as_ref().map(|seg| seg.road_total().into()),
            incidents: i.incidents.summary(i.fleet, span_ms),
            frame_fatigue: a
                .frame_fatigue
                .as_ref()
                .map(|f| f.fleet(&|k| segment_names.get(k).cloned())),
            frame_fatigue_segments: a.frame_fatigue.as_ref().map_or_else(Vec::new, |f| {
                f.worst_segments(10, &|k| segment_names.get(k).cloned())
            }),
            trucks,
        }
    }

    /// A short table for a terminal.
    pub fn human(&self) -> String {
        let mut s = String::new();
        let r = &self.rows;
        let _ = writeln!(
            s,
            "site {}: {} rows read = {} accepted + {} rejected; {} alerts",
            self.site, r.read, r.accepted, r.rejected, self.alerts_total
        );
        if !r.rejected_by_reason.is_empty() {
            let reasons: Vec<String> = r
                .rejected_by_reason
                .iter()
                .map(|(k, v)| format!("{k} {v}"))
                .collect();
            let _ = writeln!(s, "rejected: {}", reasons.join(", "));
        }
        if r.rejected_not_kept > 0 {
            let _ = writeln!(
                s,
                "rejected rows not kept in rejected.csv: {} (beyond log.max_rejected_rows or 1 GiB, {} kept)",
                r.rejected_not_kept,
                r.rejected - r.rejected_not_kept
            );
        }
        for f in &self.unusable_files {
            let _ = writeln!(s, "unusable file {}: {}", f.file, f.reason);
        }
        if let Some(road) = &self.road {
            let c = &road.counts;
            let _ = writeln!(
                s,
                "road matching: {} moving samples on a road segment, {} off every road, {} without a \
                 position; {} stationary",
                c.matched, c.unmatched, c.no_position, c.stationary
            );
        }
        if !self.alerts_by_kind.is_empty() {
            let kinds: Vec<String> = self
                .alerts_by_kind
                .iter()
                .map(|(k, v)| format!("{k} {v}"))
                .collect();
            let _ = writeln!(s, "alerts: {}", kinds.join(", "));
        }
        let _ = writeln!(
            s,
            "\n{:<8} {:<5} {:>8} {:>6} | {:>13} {:>13} {:>13} | {:>16} {:>16} {:>16} | {:>9} {:>8} | {:>6} {:>5} {:>5} {:>4}",
            "truck", "model", "samples", "loaded",
            "rack ev/min", "pitch ev/min", "roll ev/min",
            "max|rack| kPa", "max|pitch| kPa", "max|roll| kPa",
            "DFC p95", "DFC max", "cycles", ">110%", ">120%", "imb"
        );
        for t in &self.trucks {
            let ev = |m: &MetricStats| format!("{}/{:.1}", m.events, m.time_above_s / 60.0);
            let opt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.3}"));
            let p95 = self.p95_both(t);
            let max = t
                .dfc
                .loaded
                .max
                .into_iter()
                .chain(t.dfc.empty.max)
                .reduce(f64::max);
            let _ = writeln!(
                s,
                "{:<8} {:<5} {:>8} {:>5.0}% | {:>13} {:>13} {:>13} | {:>16.0} {:>16.0} {:>16.0} | {:>9} {:>8} | {:>6} {:>5} {:>5} {:>4}",
                t.truck,
                t.model,
                t.samples,
                t.loaded_share.unwrap_or(0.0) * 100.0,
                ev(&t.torsion.rack),
                ev(&t.torsion.pitch),
                ev(&t.torsion.roll),
                t.torsion.rack.max_abs_kpa.abs(),
                t.torsion.pitch.max_abs_kpa.abs(),
                t.torsion.roll.max_abs_kpa.abs(),
                opt(p95),
                opt(max),
                t.payload.cycles,
                t.payload.over_110,
                t.payload.over_120,
                t.payload.imbalanced_cycles,
            );
        }
        let fp = &self.fleet_payload;
        let _ = writeln!(
            s,
            "\nfleet 10/10/20: {} cycles, mean {} of rated, {} above 110 % ({}), {} above 120 % -> {}",
            fp.cycles,
            fp.mean_payload_ratio.map_or("-".into(), |v| format!("{:.1} %", v * 100.0)),
            fp.over_110,
            fp.over_110_share.map_or("-".into(), |v| format!("{:.1} %", v * 100.0)),
            fp.over_120,
            match fp.policy_ok {
                Some(true) => "compliant",
                Some(false) => "NOT compliant",
                None => "no cycles",
            }
        );
        let _ = writeln!(s, "(ev/min: exceedance events / minutes beyond the limit; DFC over all four struts, loaded p95)");
        self.incidents_table(&mut s);
        s
    }

    /// Incidents by cause and the open ones (the first 15).
    fn incidents_table(&self, s: &mut String) {
        let inc = &self.incidents;
        let by = |m: &BTreeMap<&'static str, u64>| {
            m.iter()
                .map(|(k, v)| format!("{k} {v}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let _ = writeln!(
            s,
            "\nincidents opened: {}; open now: {}; {} items for the dispatcher{}",
            by(&inc.opened),
            by(&inc.open),
            inc.items,
            inc.items_per_hour
                .map_or(String::new(), |v| format!(" ({v:.2} an hour)"))
        );
        let _ = writeln!(
            s,
            "alerts by cause: {}; without a cause {}{}",
            by(&inc.alerts_by_cause),
            inc.alerts_without_cause,
            if inc.alerts_waiting > 0 {
                format!("; not judged yet {}", inc.alerts_waiting)
            } else {
                String::new()
            }
        );
        for o in inc.open_incidents.iter().take(15) {
            let _ = writeln!(s, "  {:<8} {:<6} {}", o.severity, o.cause, o.reason);
        }
        if inc.open_incidents.len() > 15 {
            let _ = writeln!(
                s,
                "  ... {} more in summary.json",
                inc.open_incidents.len() - 15
            );
        }
    }

    /// DFC p95 shown in the table: the loaded distribution when there is one (the road-loading case), else empty.
    fn p95_both(&self, t: &TruckSummary) -> Option<f64> {
        t.dfc.loaded.p95.or(t.dfc.empty.p95)
    }
}
