//! ISO 8608 road roughness: classes, displacement PSD, and two parallel tracks by harmonic superposition
//! (seed 3.5.1, Table 4.1; ERRATA 2).
//!
//! Each track has the PSD G(n) = G(n0) (n / n0)^-w over [n_min, n_max]. The tracks of an isotropic surface
//! (seed eqs 3.69–3.71) have the cross-spectral density Gx(n) = g(n) G(n) with coherence
//! g(n) = ∫ (1+t²)^-(w+1)/2 cos(2π n B t) dt / ∫ (1+t²)^-(w+1)/2 dt   (B = track spacing),
//! which for w = 2 is the closed form g = u K1(u), u = 2π n B. The seed's eq 3.73 would give the right
//! track the PSD 2G − Gx; here the right track is
//!   Zr = Σ A_i [ g_i cos(2π n_i x + φ_i) + sqrt(1 − g_i²) cos(2π n_i x + θ_i) ],   A_i = sqrt(2 G(n_i) Δn),
//! so that both tracks have PSD G and their cross-spectrum is g G (tested on generated tracks).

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
        let w = self.waviness;
        let c = self.g_n0_m3 * self.n0.powf(w);
        if (w - 1.0).abs() < 1e-12 {
            c * (self.n_max / self.n_min).ln()
        } else {
            c * (self.n_max.powf(1.0 - w) - self.n_min.powf(1.0 - w)) / (1.0 - w)
        }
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
    let dn = (spec.n_max - spec.n_min) / spec.harmonics as f64;
    let mut rng = Rng::new(seed);
    let mut left = vec![0.0; n_points];
    let mut right = vec![0.0; n_points];
    let tau = std::f64::consts::TAU;
    for i in 0..spec.harmonics {
        // Mid-point of each band of width Δn.
        let n = spec.n_min + (i as f64 + 0.5) * dn;
        let a = (2.0 * spec.psd(n) * dn).sqrt();
        let g = spec.coherence(n).clamp(-1.0, 1.0);
        let (phi, theta) = (tau * rng.uniform(), tau * rng.uniform());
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
