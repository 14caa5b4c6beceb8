//! [`StrutSample`]: the one record every stage passes, in batches.
//!
//! Fixed size and `#[repr(C)]` so that it can travel through shared memory unchanged (live ingest) and be
//! mirrored by other languages; units are in the field names and are SI (pressures in kPa as the domain uses).
//! Equipment is an index into the configured fleet, resolved to a name only at the sinks.

/// Load state reported by VIMS for a sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum LoadState {
    Empty = 0,
    Loaded = 1,
}

impl LoadState {
    pub fn as_str(self) -> &'static str {
        match self {
            LoadState::Empty => "empty",
            LoadState::Loaded => "loaded",
        }
    }
    pub fn index(self) -> usize {
        self as usize
    }
}

/// Which kind of position a sample carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum PositionKind {
    /// No position in the log row.
    None = 0,
    /// Mine grid: `pos_a` = x (m), `pos_b` = y (m), `pos_c` = z (m, NaN if absent).
    Grid = 1,
    /// Geodetic: `pos_a` = latitude (deg), `pos_b` = longitude (deg), `pos_c` = NaN.
    Geodetic = 2,
}

/// Order of the strut pressure fields and of every per-strut array in haulmon.
pub const STRUTS: [&str; 4] = ["lf", "rf", "lr", "rr"];

/// One VIMS sample (about every 30 ft of travel) in SI units.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[repr(C)]
pub struct StrutSample {
    /// UTC time, milliseconds since the Unix epoch.
    pub time_ms: i64,
    /// Truck service meter, hours.
    pub service_hours_h: f64,
    /// Position, see [`PositionKind`].
    pub pos_a: f64,
    pub pos_b: f64,
    pub pos_c: f64,
    /// Strut pressures, kPa, in [`STRUTS`] order: left front, right front, left rear, right rear.
    pub strut_kpa: [f32; 4],
    /// Ground speed, m/s.
    pub speed_mps: f32,
    /// Payload, tonnes.
    pub payload_t: f32,
    /// Index of the truck in the configured fleet (sorted equipment ids).
    pub truck: u32,
    /// Transmission gear (0 neutral, negative reverse).
    pub gear: i8,
    /// [`LoadState`] as u8.
    pub load_state: u8,
    /// [`PositionKind`] as u8.
    pub position_kind: u8,
    pub _reserved: u8,
}

const _: () = assert!(std::mem::size_of::<StrutSample>() == 72);

// SAFETY: `#[repr(C)]`, only plain numbers (no pointers, handles or padding that carries meaning), the
// layout pinned by the size assert above; the type name is the cross-language identifier documented in
// docs/LIVE.md. Here and not in haulmon-live because a trait impl must sit with its type or its trait.
#[cfg(feature = "iceoryx2")]
unsafe impl iceoryx2::prelude::ZeroCopySend for StrutSample {
    unsafe fn type_name() -> &'static str {
        "haulmon::StrutSample"
    }
}

impl StrutSample {
    pub fn load(&self) -> LoadState {
        if self.load_state == LoadState::Loaded as u8 {
            LoadState::Loaded
        } else {
            LoadState::Empty
        }
    }
    pub fn position(&self) -> Position {
        match self.position_kind {
            1 => Position::Grid {
                x_m: self.pos_a,
                y_m: self.pos_b,
                z_m: if self.pos_c.is_nan() {
                    None
                } else {
                    Some(self.pos_c)
                },
            },
            2 => Position::Geodetic {
                lat_deg: self.pos_a,
                lon_deg: self.pos_b,
            },
            _ => Position::None,
        }
    }
}

/// A sample's position in a form the sinks serialise.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
#[serde(untagged)]
pub enum Position {
    Grid {
        x_m: f64,
        y_m: f64,
        #[serde(skip_serializing_if = "Option::is_none")]
        z_m: Option<f64>,
    },
    Geodetic {
        lat_deg: f64,
        lon_deg: f64,
    },
    None,
}

impl Position {
    pub fn is_none(&self) -> bool {
        matches!(self, Position::None)
    }
}

/// Rack, pitch and roll (bias) from the four strut pressures, kPa (seed eqs 4.25–4.27; ERRATA 9).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Torsion {
    pub rack_kpa: f32,
    pub pitch_kpa: f32,
    pub roll_kpa: f32,
}

impl Torsion {
    pub fn from_struts(p: &[f32; 4]) -> Torsion {
        let [lf, rf, lr, rr] = *p;
        Torsion {
            rack_kpa: (lf + rr) - (rf + lr),
            pitch_kpa: (lf + rf) - (lr + rr),
            roll_kpa: (lf + lr) - (rf + rr),
        }
    }
    pub fn get(&self, metric: TorsionMetric) -> f32 {
        match metric {
            TorsionMetric::Rack => self.rack_kpa,
            TorsionMetric::Pitch => self.pitch_kpa,
            TorsionMetric::Roll => self.roll_kpa,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TorsionMetric {
    Rack,
    Pitch,
    Roll,
}

impl TorsionMetric {
    pub const ALL: [TorsionMetric; 3] = [
        TorsionMetric::Rack,
        TorsionMetric::Pitch,
        TorsionMetric::Roll,
    ];
    pub fn as_str(self) -> &'static str {
        match self {
            TorsionMetric::Rack => "rack",
            TorsionMetric::Pitch => "pitch",
            TorsionMetric::Roll => "roll",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn torsion_follows_cat_definitions() {
        // LF, RF, LR, RR
        let t = Torsion::from_struts(&[10.0, 20.0, 40.0, 80.0]);
        assert_eq!(t.rack_kpa, (10.0 + 80.0) - (20.0 + 40.0));
        assert_eq!(t.pitch_kpa, (10.0 + 20.0) - (40.0 + 80.0));
        assert_eq!(t.roll_kpa, (10.0 + 40.0) - (20.0 + 80.0));
    }
}
