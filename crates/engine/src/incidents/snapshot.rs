//! The incident layer's state in the daemon's snapshot (`IncidentLayer::save_state`).

use haulmon_core::snapshot::{Reader, Snap, SnapError};

use super::{
    AlertRef, CycleEvidence, Incident, Kind, Level, NewEvidence, PendingEvent, SensorFault,
    Subject, Tally, TruckState,
};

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
});
haulmon_core::snapshot_fields!(Tally {
    opened,
    closed,
    items,
    alerts_by_cause,
    unattributed_alerts,
});
