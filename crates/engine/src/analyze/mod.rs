//! Analyzers: pure state machines fed batches of samples, returning events. Time comes from the samples,
//! never the wall clock, so a replay is deterministic and the live daemon runs the very same code.

pub mod calibrate;
pub mod derived;
pub mod dfc;
pub mod event;
pub mod exceedance;
pub mod fe_surrogate;
pub mod fe_table;
pub mod frame_fatigue;
pub mod minutes;
pub mod mlr;
pub mod payload;
pub mod rough_road;
pub mod segments;
pub mod sensor_health;
pub mod static_bias;
pub mod stats;
pub mod structure;
pub mod torsion;

use std::sync::Arc;

use haulmon_core::config::Config;
use haulmon_core::fleet::Fleet;
use haulmon_core::sample::StrutSample;
use haulmon_core::snapshot::{Reader, Snap, SnapError};
use haulmon_models::predictor::Predictor;

pub use derived::Derived;
pub use event::{Detail, Event, EventKind, Severity};

/// All analyzers of a run, fed in a fixed order so that the events of one batch come out deterministically.
pub struct Analyzers {
    pub fleet: Arc<Fleet>,
    pub torsion: torsion::TorsionAnalyzer,
    pub dfc: dfc::DfcAnalyzer,
    pub rough_road: rough_road::RoughRoadAnalyzer,
    pub payload: payload::PayloadAnalyzer,
    pub mlr: mlr::MlrAnalyzer,
    /// Present when segments are enabled (config `[segments]`).
    pub segments: Option<segments::SegmentAnalyzer>,
    /// For the incident layer: sensor findings, static bias runs.
    pub sensor: sensor_health::SensorHealth,
    pub bias: static_bias::StaticBias,
    /// Frame fatigue per truck and segment; None with `frame_fatigue.enabled = false`.
    pub frame_fatigue: Option<frame_fatigue::FrameFatigue>,
    /// Per-minute aggregates per truck (minutes.jsonl).
    pub minutes: minutes::Minutes,
    /// The latest sample time fed (the data clock of the incident layer's timers), ms.
    pub clock_ms: i64,
    derived: Vec<Derived>,
}

impl Analyzers {
    /// `predictors`: the MLR predictors in force (config's, possibly overridden by fitted files).
    pub fn new(
        config: &Config,
        fleet: Arc<Fleet>,
        predictors: &[Predictor],
        site: Option<&haulmon_core::site::Site>,
    ) -> Analyzers {
        Analyzers {
            segments: site.map(|s| segments::SegmentAnalyzer::new(config, s, &fleet)),
            mlr: mlr::MlrAnalyzer::new(config, &fleet, predictors),
            torsion: torsion::TorsionAnalyzer::new(&config.thresholds, fleet.len()),
            dfc: dfc::DfcAnalyzer::new(config, &fleet),
            rough_road: rough_road::RoughRoadAnalyzer::new(&config.thresholds, fleet.len()),
            payload: payload::PayloadAnalyzer::new(
                &config.payload_policy,
                config.thresholds.torsion_kpa,
                fleet.len(),
            ),
            sensor: sensor_health::SensorHealth::new(
                &config.incidents,
                config.thresholds.max_sample_gap_s,
                fleet.len(),
            ),
            bias: static_bias::StaticBias::new(
                config.payload_policy.max_cycle_gap_s,
                config.incidents.truck_min_run_samples,
                fleet.len(),
            ),
            frame_fatigue: frame_fatigue::FrameFatigue::new(config, fleet.len()),
            minutes: minutes::Minutes::new(fleet.len()),
            clock_ms: i64::MIN,
            fleet,
            derived: Vec::new(),
        }
    }

    /// Feed one batch; events that ended go to `events`. Returns the derived metrics of the batch, one per
    /// sample, for the recorder.
    pub fn feed(&mut self, batch: &[StrutSample], events: &mut Vec<Event>) -> &[Derived] {
        let first_new = events.len();
        self.derived.clear();
        self.derived.extend(
            batch
                .iter()
                .map(|s| Derived::of(s, self.fleet.model_of(s.truck))),
        );
        self.rough_road.feed(batch, &mut self.derived, events);
        self.torsion.feed(batch, &self.derived, events);
        self.dfc.feed(batch, &self.derived);
        self.payload.feed(batch, &self.derived, &self.fleet, events);
        self.mlr.feed(batch, &self.fleet, events);
        self.sensor.feed(batch);
        self.bias.feed(batch, &self.derived);
        if let Some(last) = batch.iter().map(|s| s.time_ms).max() {
            self.clock_ms = self.clock_ms.max(last);
        }
        if let Some(seg) = &mut self.segments {
            seg.feed(batch, &self.derived, &self.fleet, &events[first_new..]);
        }
        // After the segments: each sample's segment is known.
        if let Some(ff) = &mut self.frame_fatigue {
            let segs = self
                .segments
                .as_ref()
                .map_or(&[][..], |s| s.batch_segments());
            ff.feed(batch, &self.derived, segs);
        }
        let on = self.segments.as_ref().map_or(&[][..], |s| s.batch_on());
        self.minutes.feed(batch, &self.derived, on);
        &self.derived
    }

    /// The analysis state, for a snapshot: each analyzer's, in feeding order. Between batches only:
    /// nothing is pending then.
    pub fn save_state(&self, out: &mut Vec<u8>) {
        self.rough_road.save_state(out);
        self.torsion.save_state(out);
        self.dfc.save_state(out);
        self.payload.save_state(out);
        self.mlr.save_state(out);
        self.sensor.save_state(out);
        self.bias.save_state(out);
        Snap::save(&self.clock_ms, out);
        Snap::save(&self.segments.is_some(), out);
        if let Some(seg) = &self.segments {
            seg.save_state(out);
        }
        Snap::save(&self.frame_fatigue.is_some(), out);
        if let Some(ff) = &self.frame_fatigue {
            ff.save_state(out);
        }
        self.minutes.save_state(out);
    }

    /// Analyzers built from the same config and fleet take the state [`Analyzers::save_state`] wrote.
    pub fn load_state(&mut self, r: &mut Reader<'_>) -> Result<(), SnapError> {
        self.rough_road.load_state(r)?;
        self.torsion.load_state(r)?;
        self.dfc.load_state(r)?;
        self.payload.load_state(r)?;
        self.mlr.load_state(r)?;
        self.sensor.load_state(r)?;
        self.bias.load_state(r)?;
        self.clock_ms = Snap::load(r)?;
        let had_segments: bool = Snap::load(r)?;
        match (&mut self.segments, had_segments) {
            (Some(seg), true) => seg.load_state(r)?,
            (None, false) => {}
            _ => {
                return Err(SnapError(
                    "the segment analyzer was on in one and off in the other".into(),
                ))
            }
        }
        let had_fatigue: bool = Snap::load(r)?;
        match (&mut self.frame_fatigue, had_fatigue) {
            (Some(ff), true) => ff.load_state(r)?,
            (None, false) => {}
            _ => {
                return Err(SnapError(
                    "frame fatigue was on in one and off in the other".into(),
                ))
            }
        }
        self.minutes.load_state(r)
    }

    /// End of the input of the trucks `only` picks (every truck, at the end of a replay): close their
    /// open events.
    pub fn finish(&mut self, only: &dyn Fn(u32) -> bool, events: &mut Vec<Event>) {
        let first_new = events.len();
        self.rough_road.finish(only, events);
        self.torsion.finish(only, events);
        self.payload.finish(only, &self.fleet, events);
        self.mlr.finish(only, &self.fleet, events);
        self.sensor.finish(only);
        self.bias.finish(only);
        if let Some(seg) = &mut self.segments {
            for e in &events[first_new..] {
                seg.on_event(e, e.closed_ms.unwrap_or(e.end_ms));
            }
            seg.finish(only);
        }
        if let Some(ff) = &mut self.frame_fatigue {
            ff.finish(only);
        }
        self.minutes.finish(only);
    }
}
