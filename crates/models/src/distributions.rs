//! Student t and F distributions for regression inference, from the regularized incomplete beta function.
//!
//! ln Γ by the Lanczos approximation (g = 7, n = 9; relative error below 1e-15 for x > 0.5), the incomplete
//! beta by its continued fraction evaluated with the modified Lentz method (as in Press et al., Numerical
//! Recipes, 3rd ed., §6.1 and §6.4). Tested against closed forms (t with 1 and 2 degrees of freedom) and
//! tabulated quantiles.

/// ln Γ(x) for x > 0.
pub fn ln_gamma(x: f64) -> f64 {
    const G: f64 = 7.0;
    const C: [f64; 9] = [
        0.999_999_999_999_809_93,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_13,
        -176.615_029_162_140_59,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_571_6e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // Reflection: Γ(x) Γ(1 - x) = π / sin(πx).
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = C[0];
    let t = x + G + 0.5;
    for (i, c) in C.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// Regularized incomplete beta I_x(a, b), 0 <= x <= 1, a, b > 0.
pub fn inc_beta(x: f64, a: f64, b: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 1.0;
    }
    let ln_front = ln_gamma(a + b) - ln_gamma(a) - ln_gamma(b) + a * x.ln() + b * (1.0 - x).ln();
    // The continued fraction converges fast for x < (a + 1) / (a + b + 2); use symmetry otherwise.
    if x < (a + 1.0) / (a + b + 2.0) {
        ln_front.exp() * beta_cf(x, a, b) / a
    } else {
        1.0 - ln_front.exp() * beta_cf(1.0 - x, b, a) / b
    }
}

fn beta_cf(x: f64, a: f64, b: f64) -> f64 {
    const TINY: f64 = 1e-300;
    const EPS: f64 = 1e-16;
    let (qab, qap, qam) = (a + b, a + 1.0, a - 1.0);
    let mut c = 1.0;
    let mut d = 1.0 - qab * x / qap;
    if d.abs() < TINY {
        d = TINY;
    }
    d = 1.0 / d;
    let mut h = d;
    // One modified-Lentz update of (c, d) with partial numerator aa; returns the factor for h.
    let mut lentz = |aa: f64| {
        d = 1.0 + aa * d;
        if d.abs() < TINY {
            d = TINY;
        }
        c = 1.0 + aa / c;
        if c.abs() < TINY {
            c = TINY;
        }
        d = 1.0 / d;
        d * c
    };
    for m in 1..10_000 {
        let m = m as f64;
        let m2 = 2.0 * m;
        // Even step, then odd step.
        h *= lentz(m * (b - m) * x / ((qam + m2) * (a + m2)));
        let del = lentz(-(a + m) * (qab + m) * x / ((a + m2) * (qap + m2)));
        h *= del;
        if (del - 1.0).abs() < EPS {
            break;
        }
    }
    h
}

/// Two-sided p-value of a t statistic with `dof` degrees of freedom: P(|T| >= |t|).
pub fn t_two_sided_p(t: f64, dof: f64) -> f64 {
    if !t.is_finite() {
        return 0.0;
    }
    inc_beta(dof / (dof + t * t), dof / 2.0, 0.5)
}

/// The t quantile q with P(T <= q) = p (0 < p < 1), by bisection on the CDF to 1e-12 relative.
pub fn t_quantile(p: f64, dof: f64) -> f64 {
    let cdf = |t: f64| {
        let tail = 0.5 * t_two_sided_p(t, dof);
        if t >= 0.0 {
            1.0 - tail
        } else {
            tail
        }
    };
    let (mut lo, mut hi) = (-1.0, 1.0);
    while cdf(lo) > p {
        lo *= 2.0;
    }
    while cdf(hi) < p {
        hi *= 2.0;
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if cdf(mid) < p {
            lo = mid;
        } else {
            hi = mid;
        }
        if (hi - lo) <= 1e-12 * mid.abs().max(1.0) {
            break;
        }
    }
    0.5 * (lo + hi)
}

/// Upper tail P(F >= f) of the F distribution with (d1, d2) degrees of freedom.
pub fn f_upper_p(f: f64, d1: f64, d2: f64) -> f64 {
    if !(f > 0.0) {
        return 1.0;
    }
    inc_beta(d2 / (d2 + d1 * f), d2 / 2.0, d1 / 2.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ln_gamma_matches_factorials_and_sqrt_pi() {
        // Γ(n) = (n-1)!
        let mut fact = 1.0f64;
        for n in 1..25 {
            if n > 1 {
                fact *= (n - 1) as f64;
            }
            assert!(
                (ln_gamma(n as f64) - fact.ln()).abs() < 1e-12 * fact.ln().abs().max(1.0),
                "{n}"
            );
        }
        // Γ(1/2) = sqrt(π)
        assert!((ln_gamma(0.5) - std::f64::consts::PI.sqrt().ln()).abs() < 1e-14);
    }

    #[test]
    fn t_p_values_match_closed_forms() {
        // dof = 1 (Cauchy): P(|T| >= t) = 1 - 2 atan(t) / π.
        for t in [0.1, 0.5, 1.0, 3.0, 12.0] {
            let exact = 1.0 - 2.0 * f64::atan(t) / std::f64::consts::PI;
            assert!((t_two_sided_p(t, 1.0) - exact).abs() < 1e-13, "{t}");
        }
        // dof = 2: P(|T| >= t) = 1 - t / sqrt(2 + t^2).
        for t in [0.2f64, 1.0, 2.5, 9.0] {
            let exact = 1.0 - t / (2.0 + t * t).sqrt();
            assert!((t_two_sided_p(t, 2.0) - exact).abs() < 1e-13, "{t}");
        }
    }

    #[test]
    fn t_quantiles_match_tables() {
        // Two-sided 95 % critical values (any statistics table).
        for (dof, q) in [
            (1.0, 12.706_204_736),
            (5.0, 2.570_581_836),
            (30.0, 2.042_272_456),
            (1e6, 1.959_966_3),
        ] {
            let ours = t_quantile(0.975, dof);
            assert!((ours - q).abs() < 2e-6 * q, "dof {dof}: {ours} vs {q}");
        }
    }

    #[test]
    fn f_tail_matches_the_t_relation() {
        // F(1, d) = T(d)^2.
        for (t, d) in [(1.3, 7.0), (2.2, 40.0), (4.0, 300.0)] {
            assert!((f_upper_p(t * t, 1.0, d) - t_two_sided_p(t, d)).abs() < 1e-13);
        }
    }
}
