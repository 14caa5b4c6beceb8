//! Strut force and dynamic force coefficient distributions per truck, loaded and empty (seed 4.8.2.4).

use haulmon_core::snapshot::{load_exactly, Reader, Snap, SnapError};
use serde::Serialize;

use super::stats::{Distribution, Histogram};
use super::Derived;
use haulmon_core::sample::StrutSample;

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
}

pub struct DfcAnalyzer {
    /// [truck][load state]
    hist: Vec<[Histogram; 2]>,
    max_force_kn: Vec<f64>,
}

impl DfcAnalyzer {
    pub fn new(n_trucks: usize) -> Self {
        DfcAnalyzer {
            hist: (0..n_trucks)
                .map(|_| {
                    [
                        Histogram::new(DFC_BIN, DFC_BINS),
                        Histogram::new(DFC_BIN, DFC_BINS),
                    ]
                })
                .collect(),
            max_force_kn: vec![f64::NEG_INFINITY; n_trucks],
        }
    }

    pub fn feed(&mut self, batch: &[StrutSample], derived: &[Derived]) {
        for (s, d) in batch.iter().zip(derived) {
            let h = &mut self.hist[s.truck as usize][s.load().index()];
            for k in 0..4 {
                h.add(d.dfc[k] as f64);
                let f = d.force_kn[k] as f64;
                if f > self.max_force_kn[s.truck as usize] {
                    self.max_force_kn[s.truck as usize] = f;
                }
            }
        }
    }

    pub fn summary(&self, truck: u32) -> DfcSummary {
        let [empty, loaded] = &self.hist[truck as usize];
        let mf = self.max_force_kn[truck as usize];
        DfcSummary {
            loaded: loaded.summary(),
            empty: empty.summary(),
            max_strut_force_kn: mf.is_finite().then_some(mf),
        }
    }
}

impl DfcAnalyzer {
    /// The histograms and maxima, for a snapshot.
    pub fn save_state(&self, out: &mut Vec<u8>) {
        Snap::save(&self.hist, out);
        Snap::save(&self.max_force_kn, out);
    }

    pub fn load_state(&mut self, r: &mut Reader<'_>) -> Result<(), SnapError> {
        let n = self.hist.len();
        self.hist = load_exactly(r, n, "DFC trucks")?;
        self.max_force_kn = load_exactly(r, n, "DFC trucks")?;
        Ok(())
    }
}
