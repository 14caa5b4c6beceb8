//! Events the analyzers emit. The alert sink turns them into the documented JSON Lines records.

use haulmon_core::sample::{LoadState, Position};
use haulmon_core::snapshot::{Reader, Snap, SnapError};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum EventKind {
    Rack,
    Pitch,
    Roll,
    RoughRoad,
    Overload,
    PayloadImbalance,
    StrutResidual,
}

impl EventKind {
    pub const ALL: [EventKind; 7] = [
        EventKind::Rack,
        EventKind::Pitch,
        EventKind::Roll,
        EventKind::RoughRoad,
        EventKind::Overload,
        EventKind::PayloadImbalance,
        EventKind::StrutResidual,
    ];
    pub fn as_str(self) -> &'static str {
        match self {
            EventKind::Rack => "rack",
            EventKind::Pitch => "pitch",
            EventKind::Roll => "roll",
            EventKind::RoughRoad => "rough_road",
            EventKind::Overload => "overload",
            EventKind::PayloadImbalance => "payload_imbalance",
            EventKind::StrutResidual => "strut_residual",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Severity {
    Warning,
    Critical,
}

impl Severity {
    pub fn as_str(self) -> &'static str {
        match self {
            Severity::Warning => "warning",
            Severity::Critical => "critical",
        }
    }
    /// `critical` when |peak| reaches `factor` x threshold.
    pub fn grade(peak: f64, threshold: f64, factor: f64) -> Severity {
        if peak.abs() >= factor * threshold {
            Severity::Critical
        } else {
            Severity::Warning
        }
    }
}

/// Kind-specific facts.
#[derive(Debug, Clone, PartialEq)]
pub enum Detail {
    None,
    /// Which strut carried the peak (rough road).
    Strut {
        strut: &'static str,
    },
    /// One loaded haul cycle's payload against the 10/10/20 policy.
    Payload {
        payload_t: f64,
        rated_t: f64,
        ratio: f64,
    },
    /// A loaded cycle's persistent bias (seed 6.3.2).
    Imbalance {
        mean_roll_kpa: f64,
        mean_pitch_kpa: f64,
        /// "left", "right", "front", "rear" or a combination such as "front-right".
        heavy_side: String,
    },
    /// A persistent strut-pressure residual; `peak` is the smoothed residual in kPa.
    Residual {
        rmse_kpa: f64,
    },
}

#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    pub kind: EventKind,
    pub severity: Severity,
    pub truck: u32,
    pub start_ms: i64,
    pub end_ms: i64,
    /// The sample that closed it (the event became known then); None when the end of input closed it.
    /// The segments count rough-road events at this point, so that live batches and replay batches
    /// reach a grading threshold at the same sample.
    pub closed_ms: Option<i64>,
    pub samples: u32,
    /// Signed peak value (kPa for torsion and rough road, tonnes for overload, kPa mean bias for imbalance).
    pub peak: f64,
    pub peak_ms: i64,
    pub threshold: f64,
    pub unit: &'static str,
    pub position: Position,
    pub load: LoadState,
    pub payload_t: f64,
    pub detail: Detail,
}

/// Events of one batch in the order the alert files list them: by start, then truck, then kind. Replay
/// and the live daemon both write in this order.
pub fn sort_chronologically(events: &mut [Event]) {
    events.sort_by_key(|e| (e.start_ms, e.truck, e.kind));
}

/// An event kind in a snapshot (the incident layer keeps events it is still judging).
impl Snap for EventKind {
    fn save(&self, out: &mut Vec<u8>) {
        (*self as u8).save(out);
    }
    fn load(r: &mut Reader<'_>) -> Result<Self, SnapError> {
        let code: u8 = Snap::load(r)?;
        EventKind::ALL
            .get(code as usize)
            .copied()
            .ok_or_else(|| SnapError(format!("event kind {code}")))
    }
}
