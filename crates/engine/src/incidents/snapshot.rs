//! The incident layer's state in the daemon's snapshot (`IncidentLayer::save_state`).

use haulmon_core::snapshot::{Reader, Snap, SnapError};

use super::{
    AlertRef, CycleEvidence, Incident, Input, Kind, Level, NewEvidence, PendingEvent, SensorFault,
    Subject, Tally, TruckState, Waiting,
};
use crate::analyze::payload::ClosedCycle;
use crate::analyze::sensor_health::SensorFinding;
use crate::analyze::static_bias::BiasRun;

impl Snap for Kind {
    fn save(&self, out: &mut Vec<u8>) {
        let code: u8 = match self {
            Kind::RoughSegment => 0,
            Kind::Overload => 1,
            Kind::OffCentreLoad => 2,
            Kind::StrutBias => 3,
            Kind::Sensor(f) => 4 + *f as u8,
        };
        code.save(out);
    }
    fn load(r: &mut Reader<'_>) -> Result<Self, SnapError> {
        let code: u8 = Snap::load(r)?;
        Ok(match code {
            0 => Kind::RoughSegment,
            1 => Kind::Overload,
            2 => Kind::OffCentreLoad,
            3 => Kind::StrutBias,
            c if (4..8).contains(&c) => Kind::Sensor(SensorFault::ALL[(c - 4) as usize]),
            c => return Err(SnapError(format!("incident kind {c}"))),
        })
    }
}

impl Snap for Level {
    fn save(&self, out: &mut Vec<u8>) {
        (*self as u8).save(out);
    }
    fn load(r: &mut Reader<'_>) -> Result<Self, SnapError> {
        let code: u8 = Snap::load(r)?;
        Ok(match code {
            0 => Level::Info,
            1 => Level::Warning,
            2 => Level::Critical,
            c => return Err(SnapError(format!("incident level {c}"))),
        })
    }
}

haulmon_core::snapshot_fields!(Subject { kind, of, strut });
haulmon_core::snapshot_fields!(CycleEvidence {
    start_ms,
    end_ms,
    payload_ratio,
    mean_roll_kpa,
    mean_pitch_kpa,
});
haulmon_core::snapshot_fields!(NewEvidence {
    alerts,
    cycles,
    spans,
    more,
});
haulmon_core::snapshot_fields!(Incident {
    subject,
    opened_ms,
    level,
    start_ms,
    last_ms,
    closed_ms,
    trucks,
    segments,
    alerts,
    cycles,
    findings,
    peak,
    records,
    written_ms,
    new,
    detail,
});
haulmon_core::snapshot_fields!(PendingEvent {
    kind,
    truck,
    start_ms,
    end_ms,
    known_ms,
    load,
    segment,
    critical,
});
haulmon_core::snapshot_fields!(AlertRef {
    truck,
    kind,
    start_ms,
});
haulmon_core::snapshot_fields!(TruckState {
    pending,
    last_cycle,
    clean,
    runs,
    faults,
    ended,
});
haulmon_core::snapshot_fields!(Tally {
    opened,
    closed,
    items,
    alerts_by_cause,
    unattributed_alerts,
});
haulmon_core::snapshot_fields!(Waiting {
    known_ms,
    rank,
    truck,
    start_ms,
    input,
});
haulmon_core::snapshot_fields!(SensorFinding {
    truck,
    fault,
    strut,
    start_ms,
    end_ms,
    known_ms,
    samples,
    size_kpa,
});
haulmon_core::snapshot_fields!(BiasRun {
    truck,
    load,
    start_ms,
    end_ms,
    known_ms,
    samples,
    median_kpa,
});
haulmon_core::snapshot_fields!(ClosedCycle {
    truck,
    start_ms,
    end_ms,
    known_ms,
    payload_ratio,
    overloaded,
    imbalanced,
    mean_roll_kpa,
    mean_pitch_kpa,
});

impl Snap for SensorFault {
    fn save(&self, out: &mut Vec<u8>) {
        (*self as u8).save(out);
    }
    fn load(r: &mut Reader<'_>) -> Result<Self, SnapError> {
        let code: u8 = Snap::load(r)?;
        SensorFault::ALL
            .get(code as usize)
            .copied()
            .ok_or_else(|| SnapError(format!("sensor fault {code}")))
    }
}

impl Snap for Input {
    fn save(&self, out: &mut Vec<u8>) {
        match self {
            Input::Finding(f) => {
                0u8.save(out);
                f.save(out);
            }
            Input::Run(r) => {
                1u8.save(out);
                r.save(out);
            }
            Input::Cycle(c) => {
                2u8.save(out);
                c.save(out);
            }
            Input::Event(e) => {
                3u8.save(out);
                e.save(out);
            }
            Input::End => 4u8.save(out),
        }
    }
    fn load(r: &mut Reader<'_>) -> Result<Self, SnapError> {
        let tag: u8 = Snap::load(r)?;
        Ok(match tag {
            0 => Input::Finding(Snap::load(r)?),
            1 => Input::Run(Snap::load(r)?),
            2 => Input::Cycle(Snap::load(r)?),
            3 => Input::Event(Snap::load(r)?),
            4 => Input::End,
            t => return Err(SnapError(format!("incident input {t}"))),
        })
    }
}
