//! Strut force and dynamic force coefficient distributions per truck, loaded and empty (seed 4.8.2.4).

use haulmon_core::snapshot::{load_exactly, Reader, Snap, SnapError};
use serde::Serialize;

use super::stats::{Distribution, Histogram};
use super::Derived;
use haulmon_core::config::Config;
use haulmon_core::fleet::Fleet;
use haulmon_core::sample::StrutSample;
use haulmon_models::mbd::trucks::TireLoadEstimate;

/// DFC bins: 0.001 wide up to 10 (a DFC of 10 is far beyond any strut's range), so p95 is exact to 0.001.
const DFC_BIN: f64 = 0.001;
const DFC_BINS: usize = 10_000;

#[derive(Debug, Clone, Copy, Serialize)]
pub struct DfcSummary {
    /// Over all four struts' samples in that load state.
    pub loaded: Distribution,
    pub empty: Distribution,
    /// Largest strut force seen, kN.
    pub max_strut_force_kn: Option<f64>,
    /// Largest tire load seen, kN: the tire-load estimate (strut force over the strut load ratio, shared
    /// by the tires under the strut, plus the unsprung weight per tire; `TireLoadEstimate`) of the
    /// largest front and rear strut forces. Absent for a truck model without `[dynamics.*]` data.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_tire_load_kn: Option<f64>,
}

pub struct DfcAnalyzer {
    /// [truck][load state]
    hist: Vec<[Histogram; 2]>,
    /// Per truck: largest front and rear strut force, kN.
    max_front_kn: Vec<f64>,
    max_rear_kn: Vec<f64>,
    /// Per truck: its model's tire-load estimate, where the model has dynamics data.
    tire: Vec<Option<TireLoadEstimate>>,
}

impl DfcAnalyzer {
    pub fn new(config: &Config, fleet: &Fleet) -> Self {
        let n_trucks = fleet.len();
        DfcAnalyzer {
            tire: (0..n_trucks as u32)
                .map(|t| {
                    let d = config.dynamics.get(fleet.model_name_of(t))?;
                    Some(TireLoadEstimate::of(d))
                })
                .collect(),
            hist: (0..n_trucks)
                .map(|_| {
                    [
                        Histogram::new(DFC_BIN, DFC_BINS),
                        Histogram::new(DFC_BIN, DFC_BINS),
                    ]
                })
                .collect(),
            max_front_kn: vec![f64::NEG_INFINITY; n_trucks],
            max_rear_kn: vec![f64::NEG_INFINITY; n_trucks],
        }
    }

    pub fn feed(&mut self, batch: &[StrutSample], derived: &[Derived]) {
        for (s, d) in batch.iter().zip(derived) {
            let h = &mut self.hist[s.truck as usize][s.load().index()];
            for k in 0..4 {
                h.add(d.dfc[k] as f64);
            }
            let t = s.truck as usize;
            let f = &d.force_kn;
            self.max_front_kn[t] = self.max_front_kn[t].max(f[0].max(f[1]) as f64);
            self.max_rear_kn[t] = self.max_rear_kn[t].max(f[2].max(f[3]) as f64);
        }
    }

    pub fn summary(&self, truck: u32) -> DfcSummary {
        let t = truck as usize;
        let [empty, loaded] = &self.hist[t];
        let (front, rear) = (self.max_front_kn[t], self.max_rear_kn[t]);
        let seen = front.is_finite();
        DfcSummary {
            loaded: loaded.summary(),
            empty: empty.summary(),
            max_strut_force_kn: seen.then_some(front.max(rear)),
            // The estimate rises with strut force, so the largest forces give the largest loads.
            max_tire_load_kn: self.tire[t]
                .filter(|_| seen)
                .map(|e| e.front_tire_kn(front).max(e.rear_tire_kn(rear))),
        }
    }
}

impl DfcAnalyzer {
    /// The histograms and maxima, for a snapshot.
    pub fn save_state(&self, out: &mut Vec<u8>) {
        Snap::save(&self.hist, out);
        Snap::save(&self.max_front_kn, out);
        Snap::save(&self.max_rear_kn, out);
    }

    pub fn load_state(&mut self, r: &mut Reader<'_>) -> Result<(), SnapError> {
        let n = self.hist.len();
        self.hist = load_exactly(r, n, "DFC trucks")?;
        self.max_front_kn = load_exactly(r, n, "DFC trucks")?;
        self.max_rear_kn = load_exactly(r, n, "DFC trucks")?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The summary's tire load is the tire-load estimate of the largest front and rear strut forces: for
    /// the pressures of the multibody full truck at rest, its heaviest static tire load; absent for a
    /// model without dynamics data. The strut force maximum stays the largest of the four struts.
    #[test]
    fn the_largest_tire_load_is_the_static_one_at_rest_and_absent_without_dynamics() {
        let mut config = Config::default();
        let fleet = Fleet::from_config(&config);
        let truck = fleet.lookup(b"HT201").unwrap();
        let (kpa, tires) = crate::testutil::static_full_truck("793C", 1.0);
        let heaviest = tires.iter().copied().fold(f64::MIN, f64::max);
        let mut s = crate::testutil::sample(truck, 0);
        s.strut_kpa = kpa;
        let d = Derived::of(&s, fleet.model_of(truck));
        let mut a = DfcAnalyzer::new(&config, &fleet);
        a.feed(&[s], &[d]);
        let summary = a.summary(truck);
        let load = summary.max_tire_load_kn.unwrap();
        assert!(
            (load - heaviest).abs() < 1e-4 * heaviest,
            "{load} vs {heaviest}"
        );
        let strut = d.force_kn.iter().copied().fold(f32::MIN, f32::max) as f64;
        assert_eq!(summary.max_strut_force_kn, Some(strut));
        config.dynamics.remove("793C");
        let mut without = DfcAnalyzer::new(&config, &fleet);
        without.feed(&[s], &[d]);
        assert_eq!(without.summary(truck).max_tire_load_kn, None);
        assert_eq!(without.summary(truck).max_strut_force_kn, Some(strut));
    }
}
