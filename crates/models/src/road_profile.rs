//! ISO 8608 road roughness: classes, displacement PSD, and two parallel tracks by harmonic superposition
//! (seed 3.5.1, Table 4.1; ERRATA 2).
//!
//! Each track has the PSD G(n) = G(n0) (n / n0)^-w over [n_min, n_max]. The tracks of an isotropic surface
//! (seed eqs 3.69–3.71) have the cross-spectral density Gx(n) = g(n) G(n) with coherence
//! g(n) = ∫ (1+t²)^-(w+1)/2 cos(2π n B t) dt / ∫ (1+t²)^-(w+1)/2 dt   (B = track spacing),
//! which for w = 2 is the closed form g = u K1(u), u = 2π n B. The seed's eq 3.73 would give the right
//! track the PSD 2G − Gx; here the right track is
//!   Zr = Σ A_i [ g_i cos(2π n_i x + φ_i) + sqrt(1 − g_i²) cos(2π n_i x + θ_i) ],
//! so that both tracks have PSD G and their cross-spectrum is g G (tested on generated tracks).
//!
//! Frequencies and amplitudes: band i is [n_min + i Δn, n_min + (i + 1) Δn]; its harmonic has a frequency
//! drawn uniformly within the band and the amplitude A_i = sqrt(2 ∫band G dn), so the ensemble variance
//! Σ A_i² / 2 is the analytic band integral exactly. The seed (eq 3.66) puts each harmonic at its band's
//! mid-point with A_i = sqrt(2 G(n_i) Δn): the frequencies are then odd multiples of Δn / 2 (n_min = 2 Δn
//! with the ISO defaults), the profile repeats every 2 / Δn (400 m for 2,000 harmonics over 0.01–10
//! cycles/m, and is its own negative at 200 m), and the mid-point rule leaves the variance 1.9 % low on the
//! steep n^-2 spectrum. Random frequencies within the bands are the remedy of Shinozuka & Jan (1972),
//! "Digital simulation of random processes and its applications", J. Sound Vib. 25(1), 111–128.

use crate::rng::Rng;

/// An ISO 8608 roughness class (serialised as its letter).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum RoadClass {
    A,
    B,
    C,
    D,
    E,
    F,
    G,
    H,
}

impl RoadClass {
    pub const ALL: [RoadClass; 8] = [
        RoadClass::A,
        RoadClass::B,
        RoadClass::C,
        RoadClass::D,
        RoadClass::E,
        RoadClass::F,
        RoadClass::G,
        RoadClass::H,
    ];

    pub fn parse(s: &str) -> Option<RoadClass> {
        let c = s.trim().to_ascii_uppercase();
        RoadClass::ALL.into_iter().find(|k| k.letter() == c)
    }

    pub fn letter(self) -> String {
        format!("{self:?}")
    }

    /// Geometric mean G(n0) in m^3 (n0 = 0.1 cycles/m): 16e-6 for A, x4 per class (seed Table 4.1).
    pub fn g_n0_m3(self) -> f64 {
        16e-6 * 4f64.powi(self as i32)
    }

    /// Class limits (lower, upper) of G(n0), m^3: half and twice the geometric mean (A has no lower limit).
    pub fn limits_m3(self) -> (f64, f64) {
        let g = self.g_n0_m3();
        (if self == RoadClass::A { 0.0 } else { g / 2.0 }, 2.0 * g)
    }

    /// The class whose limits contain `g_n0` (values above H's upper limit are H).
    pub fn classify(g_n0_m3: f64) -> RoadClass {
        RoadClass::ALL
            .into_iter()
            .find(|c| g_n0_m3 < c.limits_m3().1)
            .unwrap_or(RoadClass::H)
    }
}

/// Spectrum and generation parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProfileSpec {
    /// G(n0), m^3.
    pub g_n0_m3: f64,
    /// Reference spatial frequency, cycles/m (ISO 8608: 0.1).
    pub n0: f64,
    /// Waviness w (ISO 8608: 2).
    pub waviness: f64,
    pub n_min: f64,
    pub n_max: f64,
    /// Number of harmonics N (Δn = (n_max − n_min) / N, seed eq 3.66).
    pub harmonics: usize,
    /// Distance between the two tracks, m.
    pub track_spacing_m: f64,
}

impl ProfileSpec {
    pub fn iso(class: RoadClass, track_spacing_m: f64) -> ProfileSpec {
        ProfileSpec {
            g_n0_m3: class.g_n0_m3(),
            n0: 0.1,
            waviness: 2.0,
            n_min: 0.01,
            n_max: 10.0,
            harmonics: 2000,
            track_spacing_m,
        }
    }

    /// G(n), m^3.
    pub fn psd(&self, n: f64) -> f64 {
        self.g_n0_m3 * (n / self.n0).powf(-self.waviness)
    }

    /// Variance of a track: ∫ G(n) dn over the band, m^2 (closed form).
    pub fn variance_m2(&self) -> f64 {
        self.band_variance_m2(self.n_min, self.n_max)
    }

    /// ∫ G(n) dn from `lo` to `hi`, m^2 (closed form).
    pub fn band_variance_m2(&self, lo: f64, hi: f64) -> f64 {
        let w = self.waviness;
        let c = self.g_n0_m3 * self.n0.powf(w);
        if (w - 1.0).abs() < 1e-12 {
            c * (hi / lo).ln()
        } else {
            c * (hi.powf(1.0 - w) - lo.powf(1.0 - w)) / (1.0 - w)
        }
    }

    /// The harmonics of the road of `seed`, one per band of width Δn (see the module notes).
    pub fn harmonics(&self, seed: u64) -> Vec<Harmonic> {
        let dn = (self.n_max - self.n_min) / self.harmonics as f64;
        let tau = std::f64::consts::TAU;
        let mut rng = Rng::new(seed);
        (0..self.harmonics)
            .map(|i| {
                let lo = self.n_min + i as f64 * dn;
                let n = lo + rng.uniform() * dn;
                Harmonic {
                    n,
                    amplitude_m: (2.0 * self.band_variance_m2(lo, lo + dn)).sqrt(),
                    coherence: self.coherence(n).clamp(-1.0, 1.0),
                    phase_left: tau * rng.uniform(),
                    phase_other: tau * rng.uniform(),
                }
            })
            .collect()
    }

    /// Coherence g(n) between the tracks (isotropic surface).
    pub fn coherence(&self, n: f64) -> f64 {
        let u = 2.0 * std::f64::consts::PI * n * self.track_spacing_m;
        if (self.waviness - 2.0).abs() < 1e-12 {
            coherence_w2(u)
        } else {
            coherence_numeric(u, self.waviness)
        }
    }
}

/// u K1(u): coherence of isotropic w = 2 tracks (→ 1 as u → 0).
pub fn coherence_w2(u: f64) -> f64 {
    if u < 1e-12 {
        1.0
    } else {
        u * bessel_k1(u)
    }
}

/// g(u) = ∫0^∞ cosh(s)^-w cos(u sinh s) ds / ∫0^∞ cosh(s)^-w ds, the substitution t = sinh s of the
/// defining integral (composite Simpson; the integrand decays like e^-ws).
pub fn coherence_numeric(u: f64, w: f64) -> f64 {
    let s_max = 40.0 / w;
    let steps = 40_000;
    let h = s_max / steps as f64;
    let (mut num, mut den) = (0.0, 0.0);
    for i in 0..=steps {
        let s = i as f64 * h;
        let weight = if i == 0 || i == steps {
            1.0
        } else if i % 2 == 1 {
            4.0
        } else {
            2.0
        };
        let f = s.cosh().powf(-w);
        num += weight * f * (u * s.sinh()).cos();
        den += weight * f;
    }
    num / den
}

/// Modified Bessel function of the second kind, order 1 (Abramowitz & Stegun 9.8.3–9.8.4, 9.8.7–9.8.8;
/// |error| < 8e-9 relative to K1 for the polynomial forms).
pub fn bessel_k1(x: f64) -> f64 {
    assert!(x > 0.0, "K1 needs x > 0");
    if x <= 2.0 {
        // I1 from 9.8.3 with t = x / 3.75.
        let t = x / 3.75;
        let t2 = t * t;
        let i1 = x
            * (0.5
                + t2 * (0.878_905_94
                    + t2 * (0.514_988_69
                        + t2 * (0.150_849_34
                            + t2 * (0.026_587_33 + t2 * (0.003_015_32 + t2 * 0.000_324_11))))));
        let y = x * x / 4.0;
        (x / 2.0).ln() * i1
            + (1.0 / x)
                * (1.0
                    + y * (0.154_431_44
                        + y * (-0.672_785_79
                            + y * (-0.181_568_97
                                + y * (-0.019_194_02
                                    + y * (-0.001_104_04 + y * (-0.000_046_86)))))))
    } else {
        let y = 2.0 / x;
        (-x).exp() / x.sqrt()
            * (1.253_314_14
                + y * (0.234_986_19
                    + y * (-0.036_556_20
                        + y * (0.015_042_68
                            + y * (-0.007_803_53 + y * (0.003_256_14 + y * (-0.000_682_45)))))))
    }
}

/// One harmonic of a generated road: cycles/m, amplitude, the tracks' coherence at its frequency, the
/// left track's phase and the phase of the right track's part not coherent with the left.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Harmonic {
    pub n: f64,
    pub amplitude_m: f64,
    pub coherence: f64,
    pub phase_left: f64,
    pub phase_other: f64,
}

/// Two tracks sampled on a uniform grid.
#[derive(Debug, Clone)]
pub struct TwoTracks {
    pub dx_m: f64,
    pub left_m: Vec<f64>,
    pub right_m: Vec<f64>,
}

/// Generate two tracks of `length_m` sampled every `dx_m` from `seed` (same seed, same road).
pub fn generate(spec: &ProfileSpec, length_m: f64, dx_m: f64, seed: u64) -> TwoTracks {
    let n_points = (length_m / dx_m).round() as usize + 1;
    let mut left = vec![0.0; n_points];
    let mut right = vec![0.0; n_points];
    let tau = std::f64::consts::TAU;
    for h in spec.harmonics(seed) {
        let (n, a, g) = (h.n, h.amplitude_m, h.coherence);
        let (phi, theta) = (h.phase_left, h.phase_other);
        let (al, ar1, ar2) = (a, a * g, a * (1.0 - g * g).sqrt());
        // cos(kx + p) on the grid by rotating a phasor: two multiplications per point instead of a cos.
        let (step_c, step_s) = ((tau * n * dx_m).cos(), (tau * n * dx_m).sin());
        let (mut c1, mut s1) = (phi.cos(), phi.sin());
        let (mut c2, mut s2) = (theta.cos(), theta.sin());
        for k in 0..n_points {
            left[k] += al * c1;
            right[k] += ar1 * c1 + ar2 * c2;
            let nc1 = c1 * step_c - s1 * step_s;
            s1 = s1 * step_c + c1 * step_s;
            c1 = nc1;
            let nc2 = c2 * step_c - s2 * step_s;
            s2 = s2 * step_c + c2 * step_s;
            c2 = nc2;
        }
        // Renormalise the phasors' drift every harmonic (they start exact each harmonic anyway).
    }
    TwoTracks {
        dx_m,
        left_m: left,
        right_m: right,
    }
}

impl TwoTracks {
    /// Height and slope at `x` (linear interpolation; constant beyond the ends).
    pub fn sample(&self, track: usize, x: f64) -> (f64, f64) {
        let p = if track == 0 {
            &self.left_m
        } else {
            &self.right_m
        };
        let f = x / self.dx_m;
        if f <= 0.0 {
            return (p[0], 0.0);
        }
        let i = f.floor() as usize;
        if i + 1 >= p.len() {
            return (*p.last().unwrap_or(&0.0), 0.0);
        }
        let t = f - i as f64;
        let slope = (p[i + 1] - p[i]) / self.dx_m;
        (p[i] + t * (p[i + 1] - p[i]), slope)
    }

    pub fn length_m(&self) -> f64 {
        (self.left_m.len().saturating_sub(1)) as f64 * self.dx_m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn k1_matches_tabulated_values() {
        // Abramowitz & Stegun Table 9.8 / standard tables: K1(0.5), K1(1), K1(2), K1(5).
        for (x, k) in [
            (0.5, 1.656_441_120),
            (1.0, 0.601_907_230),
            (2.0, 0.139_865_882),
            (5.0, 0.004_044_613),
        ] {
            assert!(
                (bessel_k1(x) - k).abs() < 2e-7 * k.max(1e-3) + 1e-9,
                "K1({x}) = {} vs {k}",
                bessel_k1(x)
            );
        }
    }

    #[test]
    fn closed_form_coherence_matches_the_defining_integral() {
        for u in [0.05, 0.3, 1.0, 2.5, 6.0] {
            let a = coherence_w2(u);
            let b = coherence_numeric(u, 2.0);
            assert!((a - b).abs() < 1e-6, "u {u}: {a} vs {b}");
        }
        assert!(coherence_numeric(0.0, 2.5) > 0.999_999);
    }

    #[test]
    fn classes_follow_table_4_1() {
        assert_eq!(RoadClass::D.g_n0_m3(), 1024e-6);
        assert_eq!(RoadClass::A.g_n0_m3(), 16e-6);
        assert_eq!(RoadClass::classify(1000e-6), RoadClass::D);
        assert_eq!(RoadClass::classify(600e-6), RoadClass::D);
        assert_eq!(RoadClass::classify(500e-6), RoadClass::C);
        assert_eq!(RoadClass::D.limits_m3(), (512e-6, 2048e-6));
    }

    /// Averaged periodogram of generated tracks against G(n) and the cross-spectrum against g G.
    /// Segments of 2^11 points, 24 segments from independent seeds; in each octave band the averaged
    /// estimate has about 24 x (bins in band) >= 48 x 2 degrees of freedom, so 15 % is a 5-sigma tolerance
    /// and more in the upper bands.
    #[test]
    fn generated_tracks_have_the_psd_and_cross_spectrum_of_the_model() {
        let dx = 0.05;
        let m = 2048usize;
        let length = dx * (m - 1) as f64;
        let mut spec = ProfileSpec::iso(RoadClass::D, 2.0);
        spec.harmonics = 2000;
        let df = 1.0 / (m as f64 * dx);
        let bins = m / 2;
        let (mut pl, mut pr, mut cross) = (vec![0.0; bins], vec![0.0; bins], vec![0.0; bins]);
        let mut var = 0.0;
        let segments = 24;
        let twiddle: Vec<(f64, f64)> = (0..m)
            .map(|j| {
                let a = std::f64::consts::TAU * j as f64 / m as f64;
                (a.cos(), a.sin())
            })
            .collect();
        let hann: Vec<f64> = (0..m)
            .map(|j| 0.5 - 0.5 * (std::f64::consts::TAU * j as f64 / m as f64).cos())
            .collect();
        let hann_power: f64 = hann.iter().map(|w| w * w).sum();
        for seg in 0..segments {
            let t = generate(&spec, length, dx, 1000 + seg);
            var += t.left_m.iter().map(|v| v * v).sum::<f64>() / m as f64;
            // Plain DFT on the needed bins with a twiddle table (test-only; O(m^2/2) at this size).
            for k in 1..bins {
                let (mut lr, mut li, mut rr, mut ri) = (0.0, 0.0, 0.0, 0.0);
                for j in 0..m {
                    let (c, s) = twiddle[(k * j) % m];
                    let (l, r) = (hann[j] * t.left_m[j], hann[j] * t.right_m[j]);
                    lr += l * c;
                    li -= l * s;
                    rr += r * c;
                    ri -= r * s;
                }
                // One-sided PSD estimate: 2 |X|^2 dx / sum(w^2) (the Hann window keeps the steep
                // n^-2 spectrum from leaking into the higher bins).
                let scale = 2.0 * dx / hann_power;
                pl[k] += scale * (lr * lr + li * li);
                pr[k] += scale * (rr * rr + ri * ri);
                cross[k] += scale * (lr * rr + li * ri);
            }
        }
        var /= segments as f64;
        // Variance against the analytic integral of G over the band the grid resolves.
        let mut resolved = spec;
        resolved.n_max = 10.0;
        assert!(
            (var - resolved.variance_m2()).abs() / resolved.variance_m2() < 0.15,
            "variance {var}"
        );
        // Octave bands from 0.1 to 6.4 cycles/m (below 0.1 the 102 m segments hold too few bins).
        let mut lo = 0.1;
        while lo < 6.4 {
            let hi = 2.0 * lo;
            let ks: Vec<usize> = (1..bins)
                .filter(|&k| (k as f64 * df) >= lo && (k as f64 * df) < hi)
                .collect();
            let model: f64 = ks.iter().map(|&k| spec.psd(k as f64 * df)).sum();
            let model_x: f64 = ks
                .iter()
                .map(|&k| spec.psd(k as f64 * df) * spec.coherence(k as f64 * df))
                .sum();
            let l: f64 = ks.iter().map(|&k| pl[k] / segments as f64).sum();
            let r: f64 = ks.iter().map(|&k| pr[k] / segments as f64).sum();
            let x: f64 = ks.iter().map(|&k| cross[k] / segments as f64).sum();
            assert!(
                (l / model - 1.0).abs() < 0.15,
                "left PSD band {lo}: {}",
                l / model
            );
            assert!(
                (r / model - 1.0).abs() < 0.15,
                "right PSD band {lo}: {}",
                r / model
            );
            // Cross-spectrum: absolute error relative to the PSD (coherence is small at high n).
            assert!(
                (x - model_x).abs() / model < 0.15,
                "cross band {lo}: {} vs {}",
                x / model,
                model_x / model
            );
            lo = hi;
        }
    }

    /// The ensemble variance Σ A² / 2 is the analytic integral of G over the band (the seed's mid-point
    /// amplitudes left it 1.9 % low with 2,000 harmonics, 0.13 % with 8,000).
    #[test]
    fn harmonic_variance_is_the_band_integral() {
        for (harmonics, seed) in [(2000, 1), (8000, 2), (400, 3)] {
            let mut spec = ProfileSpec::iso(RoadClass::D, 2.0);
            spec.harmonics = harmonics;
            let h = spec.harmonics(seed);
            assert_eq!(h.len(), harmonics);
            let ensemble: f64 = h.iter().map(|h| h.amplitude_m.powi(2) / 2.0).sum();
            let exact = spec.variance_m2();
            assert!(
                (ensemble / exact - 1.0).abs() < 1e-9,
                "{harmonics}: {ensemble} vs {exact}"
            );
            // Each frequency lies within its own band.
            let dn = (spec.n_max - spec.n_min) / harmonics as f64;
            for (i, h) in h.iter().enumerate() {
                let lo = spec.n_min + i as f64 * dn;
                assert!(h.n >= lo && h.n <= lo + dn);
            }
        }
    }

    /// No period within the road: on a 2 km class D road, seeds 1-5, the sample autocorrelation of the
    /// slope (the first difference on a 0.25 m grid, the response library's stride) stays below 0.2 at
    /// every lag from 150 m to 1,200 m. Estimator: r(L) = Σ_k d_k d_(k+L) / Σ_k d_k² over the mean-removed
    /// differences (the biased estimator, |r| <= 1). The seed's mid-point frequencies gave −0.745 at
    /// 200.25 m and +0.48 at 400.5 m (this grid misses the 400.4 m period by 0.1 m, which dephases the
    /// short waves); random frequencies stay within ±0.095 (seed 1: 0.003 at 200.25 m, −0.015 at 400.5 m).
    #[test]
    fn a_generated_road_does_not_repeat() {
        let dx = 0.25;
        let spec = ProfileSpec::iso(RoadClass::D, 2.0);
        for seed in 1..=5 {
            let t = generate(&spec, 2000.0, dx, seed);
            let mut d: Vec<f64> = t.left_m.windows(2).map(|w| w[1] - w[0]).collect();
            let mean = d.iter().sum::<f64>() / d.len() as f64;
            d.iter_mut().for_each(|v| *v -= mean);
            let zero: f64 = d.iter().map(|v| v * v).sum();
            let (first, last) = ((150.0 / dx) as usize, (1200.0 / dx) as usize);
            let (worst_lag, worst) = (first..=last)
                .map(|lag| {
                    let r: f64 = d.iter().zip(&d[lag..]).map(|(a, b)| a * b).sum();
                    (lag, r / zero)
                })
                .fold(
                    (0, 0.0f64),
                    |a, b| if b.1.abs() > a.1.abs() { b } else { a },
                );
            assert!(
                worst.abs() < 0.2,
                "seed {seed}: r = {worst:.3} at {} m",
                worst_lag as f64 * dx
            );
        }
    }

    #[test]
    fn same_seed_same_road_other_seed_other_road() {
        let spec = ProfileSpec::iso(RoadClass::D, 2.0);
        let a = generate(&spec, 20.0, 0.05, 1);
        let b = generate(&spec, 20.0, 0.05, 1);
        let c = generate(&spec, 20.0, 0.05, 2);
        assert_eq!(a.left_m, b.left_m);
        assert_ne!(a.left_m, c.left_m);
    }
}
