//! Static bias per truck and load state: the median rack, pitch and roll of each run of moving samples in
//! one load state (a loaded haul or an empty return), and their trend over the runs.
//!
//! Road roughness moves the struts both ways about their static loads, so a run's median is the truck's
//! static state: an off-centre load shows in the loaded runs only, while a strut charge or suspension fault
//! shows in every run, empty ones included (docs/INCIDENTS.md, "truck"). The medians come from a histogram
//! of 50 kPa bins, so a run of any length costs the same memory (and snapshot).

use haulmon_core::sample::{LoadState, StrutSample, TorsionMetric};
use haulmon_core::snapshot::{load_exactly, Reader, Snap, SnapError};
use serde::Serialize;

use super::Derived;

/// Histogram bin width, kPa, and bins each side of zero (±25,000 kPa; beyond counts in the end bins).
const BIN_KPA: f64 = 50.0;
const HALF_BINS: usize = 500;
const BINS: usize = 2 * HALF_BINS + 1;
/// Samples slower than this (m/s) are loading, dumping or queueing: the truck stands on uneven ground.
const MOVING_MPS: f32 = 2.0;

/// One run's static bias.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BiasRun {
    pub truck: u32,
    pub load: LoadState,
    pub start_ms: i64,
    pub end_ms: i64,
    /// The sample that ended the run (its first of the other load state, or after a gap).
    pub known_ms: i64,
    pub samples: u32,
    /// Median rack, pitch and roll, kPa.
    pub median_kpa: [f64; 3],
}

#[derive(Debug, Clone, PartialEq)]
struct Run {
    load: LoadState,
    start_ms: i64,
    last_ms: i64,
    samples: u32,
    /// [metric] -> bins.
    hist: Vec<u32>,
}

/// Least-squares trend of a run median over time: sums over runs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Trend {
    #[serde(skip)]
    n: u64,
    #[serde(skip)]
    t0_ms: i64,
    #[serde(skip)]
    sums: [f64; 5],
    /// Median of the last run, kPa.
    pub last_kpa: Option<f64>,
}

impl Trend {
    fn add(&mut self, at_ms: i64, v: f64) {
        if self.n == 0 {
            self.t0_ms = at_ms;
        }
        let t = (at_ms - self.t0_ms) as f64 / 86_400_000.0;
        self.n += 1;
        let s = &mut self.sums;
        s[0] += t;
        s[1] += v;
        s[2] += t * t;
        s[3] += t * v;
        s[4] += v * v;
        self.last_kpa = Some(v);
    }

    pub fn runs(&self) -> u64 {
        self.n
    }

    /// Mean over the runs, kPa.
    pub fn mean_kpa(&self) -> Option<f64> {
        (self.n > 0).then(|| self.sums[1] / self.n as f64)
    }

    /// Slope, kPa per day (None before two runs a day apart in all).
    pub fn slope_kpa_per_day(&self) -> Option<f64> {
        let n = self.n as f64;
        let s = &self.sums;
        let den = n * s[2] - s[0] * s[0];
        (self.n >= 2 && den > 1e-6).then(|| (n * s[3] - s[0] * s[1]) / den)
    }
}

#[derive(Debug, Clone, Default, PartialEq)]
struct TruckState {
    run: Option<Run>,
    /// [load state: empty, loaded][metric] trends.
    trends: [[Trend; 3]; 2],
}

pub struct StaticBias {
    max_gap_ms: i64,
    min_samples: u32,
    trucks: Vec<TruckState>,
    /// Runs that ended in the last batch, in the order they ended.
    pub runs: Vec<BiasRun>,
}

fn bin(v: f32) -> usize {
    // Offset to positive first, so that truncation rounds to the nearest bin (no libm call per sample);
    // NaN and values beyond the ends land in the end bins.
    // A product, not a division (three a sample were most of the run's cost); the same bins: a
    // value on a bin's edge is a multiple of 25 kPa, where both give the same exact half.
    let b = (v as f64 * (1.0 / BIN_KPA) + HALF_BINS as f64 + 0.5) as i64;
    b.clamp(0, BINS as i64 - 1) as usize
}

/// The median of one metric's bins: the centre of the bin holding the middle sample.
fn median(hist: &[u32], n: u32) -> f64 {
    let half = n.div_ceil(2);
    let mut seen = 0;
    // Blocks of bins summed first (a vector sum), then the bins of the block that holds the middle:
    // a bin at a time, the walk to the middle of 1,001 bins was most of a run's cost.
    for (b, block) in hist.chunks(32).enumerate() {
        let in_block: u32 = block.iter().sum();
        if seen + in_block < half {
            seen += in_block;
            continue;
        }
        for (i, &c) in block.iter().enumerate() {
            seen += c;
            if seen >= half {
                return ((b * 32 + i) as f64 - HALF_BINS as f64) * BIN_KPA;
            }
        }
    }
    0.0
}

impl StaticBias {
    pub fn new(max_cycle_gap_s: f64, min_run_samples: u32, n_trucks: usize) -> StaticBias {
        StaticBias {
            max_gap_ms: (max_cycle_gap_s * 1000.0) as i64,
            min_samples: min_run_samples,
            trucks: vec![TruckState::default(); n_trucks],
            runs: Vec::new(),
        }
    }

    pub fn feed(&mut self, batch: &[StrutSample], derived: &[Derived]) {
        for (s, d) in batch.iter().zip(derived) {
            let t = s.truck as usize;
            let load = s.load();
            let ends = match &self.trucks[t].run {
                Some(r) => r.load != load || s.time_ms - r.last_ms > self.max_gap_ms,
                None => false,
            };
            if ends {
                self.close(s.truck, s.time_ms);
            }
            let r = self.trucks[t].run.get_or_insert_with(|| Run {
                load,
                start_ms: s.time_ms,
                last_ms: s.time_ms,
                samples: 0,
                hist: vec![0; 3 * BINS],
            });
            r.last_ms = s.time_ms;
            if s.speed_mps < MOVING_MPS {
                continue;
            }
            r.samples += 1;
            for (m, metric) in TorsionMetric::ALL.into_iter().enumerate() {
                r.hist[m * BINS + bin(d.torsion.get(metric))] += 1;
            }
        }
    }

    fn close(&mut self, truck: u32, known_ms: i64) {
        let st = &mut self.trucks[truck as usize];
        let Some(r) = st.run.take() else { return };
        if r.samples < self.min_samples {
            return;
        }
        let median_kpa: [f64; 3] =
            std::array::from_fn(|m| median(&r.hist[m * BINS..(m + 1) * BINS], r.samples));
        let li = (r.load == LoadState::Loaded) as usize;
        for (m, v) in median_kpa.iter().enumerate() {
            st.trends[li][m].add(r.start_ms, *v);
        }
        self.runs.push(BiasRun {
            truck,
            load: r.load,
            start_ms: r.start_ms,
            end_ms: r.last_ms,
            known_ms,
            samples: r.samples,
            median_kpa,
        });
    }

    /// End of the input of the trucks `only` picks: their runs are judged.
    pub fn finish(&mut self, only: &dyn Fn(u32) -> bool) {
        for t in 0..self.trucks.len() as u32 {
            if only(t) {
                let at = self.trucks[t as usize].run.as_ref().map(|r| r.last_ms);
                if let Some(at) = at {
                    self.close(t, at);
                }
            }
        }
    }

    /// A truck's trends: [empty, loaded][rack, pitch, roll].
    pub fn trends(&self, truck: u32) -> &[[Trend; 3]; 2] {
        &self.trucks[truck as usize].trends
    }

    pub fn save_state(&self, out: &mut Vec<u8>) {
        Snap::save(&self.trucks, out);
    }

    pub fn load_state(&mut self, r: &mut Reader<'_>) -> Result<(), SnapError> {
        self.trucks = load_exactly(r, self.trucks.len(), "static bias trucks")?;
        Ok(())
    }
}

haulmon_core::snapshot_fields!(Run {
    load,
    start_ms,
    last_ms,
    samples,
    hist,
});
haulmon_core::snapshot_fields!(Trend {
    n,
    t0_ms,
    sums,
    last_kpa,
});
haulmon_core::snapshot_fields!(TruckState { run, trends });

#[cfg(test)]
mod tests {
    use super::*;
    use haulmon_core::config::Config;
    use haulmon_core::sample::LoadState;

    fn run_of(load: LoadState, strut_offset: [f32; 4], t0: i64, n: usize) -> Vec<StrutSample> {
        (0..n)
            .map(|i| {
                let mut s = crate::testutil::sample(0, t0 + i as i64 * 2000);
                s.load_state = load as u8;
                let w = (i as f32 * 1.3).sin() * 3000.0;
                s.strut_kpa = [
                    5000.0 + w + strut_offset[0],
                    5000.0 - w + strut_offset[1],
                    6000.0 + 0.5 * w + strut_offset[2],
                    6000.0 - 0.5 * w + strut_offset[3],
                ];
                s
            })
            .collect()
    }

    fn derived(b: &[StrutSample]) -> Vec<Derived> {
        let c = Config::default();
        let m = &c.truck_models["793C"];
        b.iter().map(|s| Derived::of(s, m)).collect()
    }

    #[test]
    fn a_strut_offset_shows_as_the_runs_median_rack_and_roll_through_the_road_motion() {
        let mut sb = StaticBias::new(600.0, 30, 1);
        // LF over-charged by 3,000 kPa: rack +3,000, pitch +3,000, roll +3,000 (LF+LR - RF-RR).
        let mut all = run_of(LoadState::Empty, [3000.0, 0.0, 0.0, 0.0], 0, 400);
        all.extend(run_of(
            LoadState::Loaded,
            [3000.0, 0.0, 0.0, 0.0],
            800_000,
            400,
        ));
        all.extend(run_of(LoadState::Empty, [0.0; 4], 1_600_000, 5));
        let d = derived(&all);
        sb.feed(&all, &d);
        assert_eq!(sb.runs.len(), 2, "the short last run is still open");
        let r = sb.runs[0];
        assert_eq!((r.load, r.samples), (LoadState::Empty, 400));
        // The static struts (5,000 front, 6,000 rear) plus the offset; the ride term is symmetric.
        let torsion = haulmon_core::sample::Torsion::from_struts(&[8000.0, 5000.0, 6000.0, 6000.0]);
        for (m, metric) in TorsionMetric::ALL.into_iter().enumerate() {
            let want = torsion.get(metric) as f64;
            // The road term is symmetric about zero; the median is within one 50 kPa bin.
            assert!(
                (r.median_kpa[m] - want).abs() <= 50.0,
                "{metric:?}: {} vs {want}",
                r.median_kpa[m]
            );
        }
        assert_eq!(sb.runs[1].load, LoadState::Loaded);
        assert_eq!(sb.runs[1].known_ms, 1_600_000);
        sb.finish(&|_| true);
        assert_eq!(sb.runs.len(), 2, "a run under the minimum gives no bias");
    }

    /// Bins by a product land where the division puts them: every 0.1 kPa (the logs' resolution)
    /// over the range, the bins' edges (odd multiples of 25 kPa) and beyond the ends.
    #[test]
    fn bins_by_product_are_the_bins_by_division() {
        let by_division = |v: f32| {
            ((v as f64 / BIN_KPA + HALF_BINS as f64 + 0.5) as i64).clamp(0, BINS as i64 - 1)
                as usize
        };
        for tenth in -300_000..=300_000 {
            let v = tenth as f32 / 10.0;
            assert_eq!(bin(v), by_division(v), "{v}");
        }
        for v in [-1e9f32, 1e9, f32::MAX, f32::MIN, 24_975.0, -24_975.0] {
            assert_eq!(bin(v), by_division(v), "{v}");
        }
    }

    /// The median of binned values is the centre of the bin of the sorted values' middle one (the
    /// upper middle for an even count rounds down: the ceil(n/2)-th value), whatever bins and counts.
    #[test]
    fn the_histogram_median_is_the_bin_of_the_sorted_middle_value() {
        let mut x = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        for case in 0..300 {
            let n = 1 + (next() % 400) as usize;
            // Some cases all in one bin, some at the ends, most spread around zero.
            let spread = [1, 3, 60, BINS as u64][case % 4];
            let centre = (next() % BINS as u64) as i64;
            let bins: Vec<usize> = (0..n)
                .map(|_| {
                    let off = (next() % spread) as i64 - spread as i64 / 2;
                    (centre + off).clamp(0, BINS as i64 - 1) as usize
                })
                .collect();
            let mut hist = vec![0u32; BINS];
            for &b in &bins {
                hist[b] += 1;
            }
            let mut sorted = bins.clone();
            sorted.sort_unstable();
            let want = (sorted[n.div_ceil(2) - 1] as f64 - HALF_BINS as f64) * BIN_KPA;
            assert_eq!(median(&hist, n as u32), want, "case {case}: n {n}");
        }
    }

    #[test]
    fn the_trend_is_the_least_squares_slope_per_day() {
        let mut t = Trend::default();
        for day in 0..10 {
            t.add(day * 86_400_000, 100.0 + 25.0 * day as f64);
        }
        assert!((t.slope_kpa_per_day().unwrap() - 25.0).abs() < 1e-9);
        assert!((t.mean_kpa().unwrap() - 212.5).abs() < 1e-9);
        assert_eq!(t.last_kpa, Some(325.0));
    }
}
