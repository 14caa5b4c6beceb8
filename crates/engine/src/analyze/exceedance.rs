//! The exceedance detector shared by the torsion and rough-road analyzers: an event opens when |value|
//! reaches `on`, stays open while |value| is at least `off` (hysteresis), and closes on a drop below `off`,
//! a gap in the data or a change of load state. Events shorter than the minimum duration are discarded, so
//! one noisy sample does not become an alert.

use haulmon_core::sample::{LoadState, Position, StrutSample};

#[derive(Debug, Clone, Copy)]
pub struct Limits {
    pub on: f64,
    pub off: f64,
    pub min_duration_ms: i64,
    pub max_gap_ms: i64,
}

/// An event in progress (or just closed).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Excursion {
    pub start_ms: i64,
    pub last_ms: i64,
    pub samples: u32,
    pub peak: f32,
    pub peak_ms: i64,
    pub peak_position: Position,
    pub peak_payload_t: f32,
    /// Analyzer-specific tag of the peak sample (the strut index for rough road).
    pub peak_tag: u8,
    pub load: LoadState,
}

#[derive(Debug, Default, Clone)]
pub struct Exceedance {
    open: Option<Excursion>,
}

impl Exceedance {
    /// Feed one sample's value. Returns an excursion that closed and lasted long enough.
    pub fn update(
        &mut self,
        lim: &Limits,
        s: &StrutSample,
        value: f32,
        tag: u8,
    ) -> Option<Excursion> {
        let mut closed = None;
        let magnitude = (value as f64).abs();
        if let Some(open) = &mut self.open {
            let broken = s.time_ms - open.last_ms > lim.max_gap_ms || s.load() != open.load;
            if !broken && magnitude >= lim.off {
                open.last_ms = s.time_ms;
                open.samples += 1;
                if magnitude > (open.peak as f64).abs() {
                    open.peak = value;
                    open.peak_ms = s.time_ms;
                    open.peak_position = s.position();
                    open.peak_payload_t = s.payload_t;
                    open.peak_tag = tag;
                }
                return None;
            }
            closed = self.close(lim);
        }
        if magnitude >= lim.on {
            self.open = Some(Excursion {
                start_ms: s.time_ms,
                last_ms: s.time_ms,
                samples: 1,
                peak: value,
                peak_ms: s.time_ms,
                peak_position: s.position(),
                peak_payload_t: s.payload_t,
                peak_tag: tag,
                load: s.load(),
            });
        }
        closed
    }

    /// End of data: close what is open.
    pub fn close(&mut self, lim: &Limits) -> Option<Excursion> {
        self.open
            .take()
            .filter(|e| e.last_ms - e.start_ms >= lim.min_duration_ms)
    }
}

// Snapshots (haulmon_core::snapshot): an open excursion continues after a restart.
haulmon_core::snapshot_fields!(Excursion {
    start_ms,
    last_ms,
    samples,
    peak,
    peak_ms,
    peak_position,
    peak_payload_t,
    peak_tag,
    load,
});
haulmon_core::snapshot_fields!(Exceedance { open });

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::sample;

    const LIM: Limits = Limits {
        on: 100.0,
        off: 80.0,
        min_duration_ms: 500,
        max_gap_ms: 10_000,
    };

    fn run(values: &[(i64, f32)]) -> Vec<Excursion> {
        let mut d = Exceedance::default();
        let mut out = Vec::new();
        for &(t, v) in values {
            out.extend(d.update(&LIM, &sample(0, t), v, 0));
        }
        out.extend(d.close(&LIM));
        out
    }

    #[test]
    fn single_spike_is_not_an_event() {
        assert!(run(&[(0, 0.0), (500, 150.0), (1000, 0.0)]).is_empty());
    }

    #[test]
    fn hysteresis_keeps_one_event_through_dips_above_release() {
        let ev = run(&[
            (0, 120.0),
            (500, 85.0),
            (1000, -130.0),
            (1500, 90.0),
            (2000, 10.0),
        ]);
        assert_eq!(ev.len(), 1);
        assert_eq!((ev[0].start_ms, ev[0].last_ms, ev[0].samples), (0, 1500, 4));
        assert_eq!(ev[0].peak, -130.0);
        assert_eq!(ev[0].peak_ms, 1000);
    }

    #[test]
    fn a_gap_splits_events() {
        let ev = run(&[(0, 120.0), (600, 120.0), (20_000, 120.0), (20_600, 120.0)]);
        assert_eq!(ev.len(), 2);
        assert_eq!(ev[1].start_ms, 20_000);
    }

    #[test]
    fn event_open_at_end_of_data_is_reported() {
        let ev = run(&[(0, 120.0), (700, 120.0)]);
        assert_eq!(ev.len(), 1);
    }
}
