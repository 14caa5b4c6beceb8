//! Constant-memory distribution summaries for month-long runs.

use serde::Serialize;

/// A fixed-bin histogram over [0, `bins` x `width`) with an overflow count, plus exact count, sum, max.
/// Quantiles are interpolated inside a bin, so they are exact to within one bin width.
#[derive(Debug, Clone)]
pub struct Histogram {
    width: f64,
    bins: Vec<u64>,
    overflow: u64,
    count: u64,
    sum: f64,
    max: f64,
}

/// What summaries print of a distribution.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct Distribution {
    pub count: u64,
    pub mean: Option<f64>,
    pub p95: Option<f64>,
    pub max: Option<f64>,
}

impl Histogram {
    pub fn new(width: f64, n_bins: usize) -> Histogram {
        Histogram {
            width,
            bins: vec![0; n_bins],
            overflow: 0,
            count: 0,
            sum: 0.0,
            max: f64::NEG_INFINITY,
        }
    }

    /// Add a value; negative values count in the first bin (the quantities here are non-negative).
    pub fn add(&mut self, v: f64) {
        let i = (v.max(0.0) / self.width) as usize;
        match self.bins.get_mut(i) {
            Some(b) => *b += 1,
            None => self.overflow += 1,
        }
        self.count += 1;
        self.sum += v;
        if v > self.max {
            self.max = v;
        }
    }

    pub fn count(&self) -> u64 {
        self.count
    }

    /// The q-quantile (0..=1), linear within the bin; values in the overflow answer with the maximum.
    pub fn quantile(&self, q: f64) -> Option<f64> {
        if self.count == 0 {
            return None;
        }
        let target = q.clamp(0.0, 1.0) * self.count as f64;
        let mut cum = 0u64;
        for (i, &n) in self.bins.iter().enumerate() {
            if n > 0 && (cum + n) as f64 >= target {
                let frac = ((target - cum as f64) / n as f64).clamp(0.0, 1.0);
                return Some(((i as f64 + frac) * self.width).min(self.max));
            }
            cum += n;
        }
        Some(self.max)
    }

    pub fn summary(&self) -> Distribution {
        Distribution {
            count: self.count,
            mean: (self.count > 0).then(|| self.sum / self.count as f64),
            p95: self.quantile(0.95),
            max: (self.count > 0).then_some(self.max),
        }
    }
}

haulmon_core::snapshot_fields!(Histogram {
    width,
    bins,
    overflow,
    count,
    sum,
    max,
});

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantile_is_within_one_bin_of_the_exact_order_statistic() {
        let width = 0.01;
        let mut h = Histogram::new(width, 1000);
        // A deterministic skewed sample.
        let mut values: Vec<f64> = (0..10_000)
            .map(|i| {
                let u = ((i as f64) * 0.618_033_988_75).fract();
                -(1.0 - u).ln() * 0.8 + 0.2
            })
            .collect();
        for &v in &values {
            h.add(v);
        }
        values.sort_by(|a, b| a.partial_cmp(b).unwrap());
        let exact = values[(0.95 * values.len() as f64) as usize - 1];
        let ours = h.quantile(0.95).unwrap();
        assert!((ours - exact).abs() <= width, "p95 {ours} vs exact {exact}");
        let s = h.summary();
        let mean = values.iter().sum::<f64>() / values.len() as f64;
        assert!((s.mean.unwrap() - mean).abs() < 1e-9);
        assert_eq!(s.max.unwrap(), *values.last().unwrap());
    }

    #[test]
    fn empty_histogram_has_no_statistics() {
        let h = Histogram::new(1.0, 10);
        assert_eq!(h.summary().mean, None);
        assert_eq!(h.quantile(0.5), None);
    }
}
