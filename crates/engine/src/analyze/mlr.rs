//! Strut-pressure residuals against the MLR predictors (seed 4.11.4, 6.3.3).
//!
//! For every sample whose truck model and load state have a predictor (and whose gear is one the
//! predictors apply to), the residual is the measured mean strut pressure minus the predicted one.
//! Residual statistics are kept per truck and per site-local day. A persistent shift — a strut losing its
//! gas charge, a failing road section on the truck's route — moves the residual's exponentially weighted
//! mean (time constant `smoothing_s`); when it stays at or beyond `alert_k` x the predictor's RMSE for
//! `min_alert_duration_s`, that is a `strut_residual` alert. A single rough patch does not move a two-minute
//! mean by an RMSE; a drift does.

use haulmon_core::snapshot::{load_exactly, Reader, Snap, SnapError};
use serde::Serialize;

use super::event::{Detail, Event, EventKind, Severity};
use super::exceedance::{Exceedance, Excursion, Limits};
use haulmon_core::config::{Config, MPS_PER_MPH, TONNE_PER_SHORT_TON};
use haulmon_core::fleet::Fleet;
use haulmon_core::sample::StrutSample;
use haulmon_models::predictor::{Inputs, Predictor};

#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct ResidualStats {
    pub samples: u64,
    pub mean_residual_kpa: Option<f64>,
    pub rms_residual_kpa: Option<f64>,
    #[serde(skip)]
    sum: f64,
    #[serde(skip)]
    sum_sq: f64,
}

impl ResidualStats {
    fn add(&mut self, r: f64) {
        self.samples += 1;
        self.sum += r;
        self.sum_sq += r * r;
    }
    fn finished(mut self) -> Self {
        if self.samples > 0 {
            let n = self.samples as f64;
            self.mean_residual_kpa = Some(self.sum / n);
            self.rms_residual_kpa = Some((self.sum_sq / n).sqrt());
        }
        self
    }
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct DayResiduals {
    /// Site-local date, YYYY-MM-DD.
    pub date: String,
    #[serde(flatten)]
    pub stats: ResidualStats,
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct MlrSummary {
    pub loaded: ResidualStats,
    pub empty: ResidualStats,
    pub days: Vec<DayResiduals>,
    pub alerts: u64,
}

#[derive(Debug, Clone, Copy, Default)]
struct Smoother {
    mean: f64,
    warm_ms: i64,
    last_ms: Option<i64>,
}

#[derive(Debug, Clone, Default)]
struct TruckState {
    stats: [ResidualStats; 2],
    days: Vec<(i64, ResidualStats)>,
    smoothers: [Smoother; 2],
    detector: Exceedance,
    alerts: u64,
}

pub struct MlrAnalyzer {
    predictors: Vec<Predictor>,
    /// [model index][load state] -> predictor index.
    by_model: Vec<[Option<usize>; 2]>,
    gears: Vec<i8>,
    tau_ms: f64,
    limits: Limits,
    alert_k: f64,
    tz: jiff::tz::TimeZone,
    /// (UTC hour, local day number) of the last conversion: days change at most once an hour.
    day_cache: Option<(i64, i64)>,
    trucks: Vec<TruckState>,
    enabled: bool,
}

impl MlrAnalyzer {
    pub fn new(config: &Config, fleet: &Fleet, predictors: &[Predictor]) -> Self {
        let m = &config.mlr;
        let by_model = fleet
            .model_names
            .iter()
            .map(|name| {
                let find = |state: &str| {
                    predictors
                        .iter()
                        .position(|p| &p.truck_model == name && p.load_state == state)
                };
                [find("empty"), find("loaded")]
            })
            .collect();
        MlrAnalyzer {
            predictors: predictors.to_vec(),
            by_model,
            gears: m.gears.clone(),
            tau_ms: m.smoothing_s * 1000.0,
            // Limits are in units of the predictor's RMSE: the detector sees residual / RMSE.
            limits: Limits {
                on: m.alert_k,
                off: m.release_k,
                min_duration_ms: (m.min_alert_duration_s * 1000.0) as i64,
                max_gap_ms: (m.max_gap_s * 1000.0) as i64,
            },
            alert_k: m.alert_k,
            tz: jiff::tz::TimeZone::get(&config.time_zone).unwrap_or(jiff::tz::TimeZone::UTC),
            day_cache: None,
            trucks: vec![TruckState::default(); fleet.len()],
            enabled: m.enabled,
        }
    }

    fn local_day(&mut self, time_ms: i64) -> i64 {
        let hour = time_ms.div_euclid(3_600_000);
        if let Some((h, d)) = self.day_cache {
            if h == hour {
                return d;
            }
        }
        // Offsets are whole quarter hours everywhere, so one lookup per UTC hour is exact except in the
        // hour of a transition, where we take the offset at the hour's start.
        let offset_s = jiff::Timestamp::from_millisecond(hour * 3_600_000)
            .map(|ts| self.tz.to_offset(ts).seconds() as i64)
            .unwrap_or(0);
        let day = (hour * 3600 + offset_s).div_euclid(86_400);
        self.day_cache = Some((hour, day));
        day
    }

    /// The predictor for a sample, if it applies.
    fn predictor_for(&self, s: &StrutSample, fleet: &Fleet) -> Option<&Predictor> {
        if !self.gears.is_empty() && !self.gears.contains(&s.gear) {
            return None;
        }
        if s.service_hours_h.is_nan() {
            return None;
        }
        let model = fleet.truck_model[s.truck as usize];
        self.by_model[model][s.load().index()].map(|i| &self.predictors[i])
    }

    pub fn feed(&mut self, batch: &[StrutSample], fleet: &Fleet, events: &mut Vec<Event>) {
        if !self.enabled {
            return;
        }
        for s in batch {
            let Some(p) = self.predictor_for(s, fleet) else {
                continue;
            };
            let x = Inputs {
                sh_h: s.service_hours_h,
                p_short_tons: s.payload_t as f64 / TONNE_PER_SHORT_TON,
                gs_mph: s.speed_mps as f64 / MPS_PER_MPH,
            };
            let measured = s.strut_kpa.iter().map(|&v| v as f64).sum::<f64>() / 4.0;
            let residual = measured - p.predict(&x);
            let rmse = p.rmse_kpa;
            let day = self.local_day(s.time_ms);
            let tau = self.tau_ms;
            let st = &mut self.trucks[s.truck as usize];
            st.stats[s.load().index()].add(residual);
            match st.days.last_mut() {
                Some((d, stats)) if *d == day => stats.add(residual),
                _ => {
                    let mut stats = ResidualStats::default();
                    stats.add(residual);
                    st.days.push((day, stats));
                }
            }
            let sm = &mut st.smoothers[s.load().index()];
            match sm.last_ms {
                None => sm.mean = residual,
                Some(last) => {
                    let dt = (s.time_ms - last).max(0) as f64;
                    // A long gap forgets the old mean: the state after it is a new observation.
                    if dt > self.limits.max_gap_ms as f64 {
                        sm.mean = residual;
                        sm.warm_ms = 0;
                    } else {
                        sm.mean += (1.0 - (-dt / tau).exp()) * (residual - sm.mean);
                        sm.warm_ms += dt as i64;
                    }
                }
            }
            sm.last_ms = Some(s.time_ms);
            if sm.warm_ms as f64 >= tau {
                let normalised = (sm.mean / rmse) as f32;
                if let Some(x) = st.detector.update(&self.limits, s, normalised, 0) {
                    st.alerts += 1;
                    events.push(self.event(s.truck, rmse, &x, Some(s.time_ms)));
                }
            }
        }
    }

    /// Close the open excursions of the trucks `only` picks.
    pub fn finish(&mut self, only: &dyn Fn(u32) -> bool, fleet: &Fleet, events: &mut Vec<Event>) {
        for t in (0..self.trucks.len()).filter(|&t| only(t as u32)) {
            if let Some(x) = self.trucks[t].detector.close(&self.limits) {
                self.trucks[t].alerts += 1;
                let model = fleet.truck_model[t];
                let rmse = self.by_model[model][x.load.index()]
                    .map_or(1.0, |i| self.predictors[i].rmse_kpa);
                events.push(self.event(t as u32, rmse, &x, None));
            }
        }
    }

    fn event(&self, truck: u32, rmse: f64, x: &Excursion, closed_ms: Option<i64>) -> Event {
        let peak_kpa = x.peak as f64 * rmse;
        Event {
            kind: EventKind::StrutResidual,
            severity: Severity::grade(x.peak as f64, self.alert_k, 2.0),
            truck,
            start_ms: x.start_ms,
            end_ms: x.last_ms,
            closed_ms,
            samples: x.samples,
            peak: peak_kpa,
            peak_ms: x.peak_ms,
            threshold: self.alert_k * rmse,
            unit: "kPa",
            position: x.peak_position,
            load: x.load,
            payload_t: x.peak_payload_t as f64,
            detail: Detail::Residual { rmse_kpa: rmse },
        }
    }

    pub fn summary(&self, truck: u32) -> Option<MlrSummary> {
        let st = &self.trucks[truck as usize];
        if st.stats.iter().all(|s| s.samples == 0) {
            return None;
        }
        Some(MlrSummary {
            empty: st.stats[0].finished(),
            loaded: st.stats[1].finished(),
            days: st
                .days
                .iter()
                .map(|(d, s)| DayResiduals {
                    date: format_day(*d),
                    stats: s.finished(),
                })
                .collect(),
            alerts: st.alerts,
        })
    }
}

fn format_day(days_since_epoch: i64) -> String {
    jiff::civil::Date::new(1970, 1, 1)
        .ok()
        .and_then(|d| d.checked_add(jiff::Span::new().days(days_since_epoch)).ok())
        .map_or_else(|| days_since_epoch.to_string(), |d| d.to_string())
}

haulmon_core::snapshot_fields!(ResidualStats {
    samples,
    mean_residual_kpa,
    rms_residual_kpa,
    sum,
    sum_sq,
});
haulmon_core::snapshot_fields!(Smoother {
    mean,
    warm_ms,
    last_ms,
});
haulmon_core::snapshot_fields!(TruckState {
    stats,
    days,
    smoothers,
    detector,
    alerts,
});

impl MlrAnalyzer {
    /// The per-truck state, for a snapshot (the predictors and the day cache are rebuilt).
    pub fn save_state(&self, out: &mut Vec<u8>) {
        Snap::save(&self.trucks, out);
    }

    pub fn load_state(&mut self, r: &mut Reader<'_>) -> Result<(), SnapError> {
        self.trucks = load_exactly(r, self.trucks.len(), "MLR trucks")?;
        Ok(())
    }
}
