//! Checks on a sample that no longer depend on where it came from: the per-truck time order and duplicates,
//! and the physical limits. The CSV reader applies the limits field by field as it converts; live ingest,
//! whose samples arrive already in SI form, applies [`SampleLimits::check`] to the whole record. Both use
//! the same limit functions, so a row and a live sample are judged alike.

use super::reject::RejectReason;
use haulmon_core::config::Config;
use haulmon_core::fleet::Fleet;
use haulmon_core::sample::{PositionKind, StrutSample};
use haulmon_core::time::format_utc_ms;

/// The configured physical limits (`[validation]`).
#[derive(Debug, Clone, Copy)]
pub struct SampleLimits {
    pub max_speed_mps: f64,
    pub max_payload_factor: f64,
    pub max_strut_kpa: f64,
}

impl SampleLimits {
    pub fn from_config(config: &Config) -> SampleLimits {
        SampleLimits {
            max_speed_mps: config.validation.max_speed_kmh / 3.6,
            max_payload_factor: config.validation.max_payload_factor,
            max_strut_kpa: config.validation.max_strut_kpa,
        }
    }

    // Each check is an inlined comparison that NaN fails; the reason is built out of line (`#[cold]`), so
    // the per-field cost in the CSV reader's hot loop is a compare and a predicted branch.

    #[inline]
    pub fn strut(&self, name: &'static str, kpa: f64) -> Result<(), RejectReason> {
        if (0.0..=self.max_strut_kpa).contains(&kpa) {
            Ok(())
        } else {
            Err(self.strut_error(name, kpa))
        }
    }

    #[cold]
    fn strut_error(&self, name: &'static str, kpa: f64) -> RejectReason {
        if !kpa.is_finite() {
            return not_finite(name, kpa);
        }
        if kpa < 0.0 {
            return out_of_range(name, kpa, "strut pressure cannot be negative".into());
        }
        out_of_range(
            name,
            kpa,
            format!(
                "above validation.max_strut_kpa = {} kPa",
                self.max_strut_kpa
            ),
        )
    }

    #[inline]
    pub fn speed(&self, speed_mps: f64) -> Result<(), RejectReason> {
        if (0.0..=self.max_speed_mps).contains(&speed_mps) {
            Ok(())
        } else {
            Err(self.speed_error(speed_mps))
        }
    }

    #[cold]
    fn speed_error(&self, speed_mps: f64) -> RejectReason {
        if !speed_mps.is_finite() {
            return not_finite("speed", speed_mps);
        }
        out_of_range(
            "speed",
            speed_mps * 3.6,
            format!("km/h, allowed 0 to {:.0}", self.max_speed_mps * 3.6),
        )
    }

    #[inline]
    pub fn payload(&self, payload_t: f64, rated_t: f64) -> Result<(), RejectReason> {
        if (0.0..=self.max_payload_factor * rated_t).contains(&payload_t) {
            Ok(())
        } else {
            Err(self.payload_error(payload_t, rated_t))
        }
    }

    #[cold]
    fn payload_error(&self, payload_t: f64, rated_t: f64) -> RejectReason {
        if !payload_t.is_finite() {
            return not_finite("payload", payload_t);
        }
        out_of_range(
            "payload",
            payload_t,
            format!(
                "tonnes, allowed 0 to {} x rated {} t",
                self.max_payload_factor, rated_t
            ),
        )
    }

    /// Service hours may be absent (NaN), never negative.
    #[inline]
    pub fn service_hours(&self, h: f64) -> Result<(), RejectReason> {
        if h < 0.0 || h.is_infinite() {
            return Err(service_hours_error(h));
        }
        Ok(())
    }

    pub fn geodetic(&self, lat: f64, lon: f64) -> Result<(), RejectReason> {
        if !(-90.0..=90.0).contains(&lat) || !(-180.0..=180.0).contains(&lon) {
            return Err(out_of_range(
                "lat/lon",
                lat,
                "not a position on Earth".into(),
            ));
        }
        Ok(())
    }

    /// Every check a CSV row gets, on a sample that arrived as a binary record (live ingest).
    pub fn check(&self, s: &StrutSample, fleet: &Fleet) -> Result<(), RejectReason> {
        if s.truck as usize >= fleet.len() {
            return Err(RejectReason::UnknownEquipment(format!(
                "fleet index {} (the fleet has {} trucks)",
                s.truck,
                fleet.len()
            )));
        }
        if s.load_state > 1 {
            return Err(RejectReason::BadPayloadStatus(format!(
                "load_state {}",
                s.load_state
            )));
        }
        for (k, name) in ["lf", "rf", "lr", "rr"].into_iter().enumerate() {
            self.strut(name, s.strut_kpa[k] as f64)?;
        }
        self.speed(s.speed_mps as f64)?;
        self.payload(s.payload_t as f64, fleet.model_of(s.truck).rated_payload_t)?;
        self.service_hours(s.service_hours_h)?;
        match s.position_kind {
            k if k == PositionKind::None as u8 => {}
            k if k == PositionKind::Grid as u8 => {
                for (name, v) in [("x", s.pos_a), ("y", s.pos_b)] {
                    if !v.is_finite() {
                        return Err(not_finite(name, v));
                    }
                }
            }
            k if k == PositionKind::Geodetic as u8 => self.geodetic(s.pos_a, s.pos_b)?,
            k => {
                return Err(out_of_range(
                    "position_kind",
                    k as f64,
                    "allowed 0 (none), 1 (grid), 2 (geodetic)".into(),
                ))
            }
        }
        Ok(())
    }
}

#[cold]
fn service_hours_error(h: f64) -> RejectReason {
    out_of_range("service_hours", h, "cannot be negative".into())
}

fn out_of_range(column: &'static str, value: f64, limit: String) -> RejectReason {
    RejectReason::OutOfRange {
        column,
        value,
        limit,
    }
}

fn not_finite(column: &'static str, value: f64) -> RejectReason {
    RejectReason::NotANumber {
        column,
        value: value.to_string(),
    }
}

/// Per-truck time order and exact-duplicate detection.
pub struct TruckOrder {
    last_ms: Vec<i64>,
    /// Accepted samples at `last_ms`, to recognise an exact repeat (exports sometimes repeat rows, and
    /// several samples may share one timestamp second).
    same_time: Vec<Vec<StrutSample>>,
}

impl TruckOrder {
    pub fn new(n: usize) -> TruckOrder {
        TruckOrder {
            last_ms: vec![i64::MIN; n],
            same_time: vec![Vec::new(); n],
        }
    }

    pub fn check(&mut self, s: &StrutSample) -> Result<(), RejectReason> {
        let t = s.truck as usize;
        let last = self.last_ms[t];
        if s.time_ms < last {
            return Err(RejectReason::TimeBackwards {
                previous: format_utc_ms(last),
            });
        }
        if s.time_ms == last {
            if self.same_time[t].iter().any(|prev| bitwise_eq(prev, s)) {
                return Err(RejectReason::Duplicate);
            }
        } else {
            self.same_time[t].clear();
            self.last_ms[t] = s.time_ms;
        }
        // Bounded: only samples sharing one millisecond timestamp are kept.
        if self.same_time[t].len() < 64 {
            self.same_time[t].push(*s);
        }
        Ok(())
    }
}

/// Field-by-field equality that treats NaN (absent position) as equal to itself.
fn bitwise_eq(a: &StrutSample, b: &StrutSample) -> bool {
    a.time_ms == b.time_ms
        && a.service_hours_h.to_bits() == b.service_hours_h.to_bits()
        && a.pos_a.to_bits() == b.pos_a.to_bits()
        && a.pos_b.to_bits() == b.pos_b.to_bits()
        && a.pos_c.to_bits() == b.pos_c.to_bits()
        && a.strut_kpa.map(f32::to_bits) == b.strut_kpa.map(f32::to_bits)
        && a.speed_mps.to_bits() == b.speed_mps.to_bits()
        && a.payload_t.to_bits() == b.payload_t.to_bits()
        && a.truck == b.truck
        && a.gear == b.gear
        && a.load_state == b.load_state
        && a.position_kind == b.position_kind
}
