//! MLR fit time: the 8-term loaded model (seed eq 4.28) on 500,000 rows (env `HAULMON_BENCH_FIT_ROWS`).
//!
//! Baseline in the same run: one pass accumulating the normal equations X'X, X'y (the least work any
//! least-squares fit must do over the data); haulmon's fit is a Householder QR of the 500,000 x 8 design
//! matrix plus inference, and backward elimination refits once per dropped term.
//!
//! Then the fit on one thread against two (faer's rayon), best of five each, from 50,000 to 8,000,000 rows:
//! where `regression::FIT_PARALLEL_CELLS` comes from.

use std::time::Instant;

use haulmon_models::regression::{backward_eliminate, fit, fit_on_threads, full_factorial, Data};
use haulmon_models::rng::Rng;

/// The loaded model's data (seed eq 4.28 with noise), `n` rows.
fn make_data(n: usize) -> Data {
    let mut rng = Rng::new(1);
    let mut d = Data::new(&["sh", "p", "gs"]);
    for _ in 0..n {
        let sh = 4050.3 + 900.0 * rng.normal();
        let p = 257.256 + 14.0 * rng.normal();
        let gs = 10.1621 + 4.0 * rng.normal();
        let y = 1948.41
            + 0.1473 * sh
            + 19.4255 * p
            + 35.4246 * gs
            + 0.106 * (p - 257.256) * (gs - 10.1621)
            + 550.0 * rng.normal();
        d.push(&[sh, p, gs], y);
    }
    d
}

fn best_of(runs: usize, mut f: impl FnMut()) -> f64 {
    (0..runs)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .fold(f64::MAX, f64::min)
}

fn main() {
    let n: usize = std::env::var("HAULMON_BENCH_FIT_ROWS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(500_000);
    let d = make_data(n);
    let terms = full_factorial(3);

    let t = Instant::now();
    let mut xtx = [[0.0f64; 8]; 8];
    let mut xty = [0.0f64; 8];
    let means: Vec<f64> = d
        .columns
        .iter()
        .map(|c| c.iter().sum::<f64>() / n as f64)
        .collect();
    let mut row = [0.0f64; 8];
    for i in 0..n {
        let x = [d.columns[0][i], d.columns[1][i], d.columns[2][i]];
        row[0] = 1.0;
        for (j, term) in terms.iter().enumerate() {
            row[j + 1] = term.value(&x, &means);
        }
        for a in 0..8 {
            xty[a] += row[a] * d.y[i];
            for b in 0..8 {
                xtx[a][b] += row[a] * row[b];
            }
        }
    }
    let t_normal = t.elapsed().as_secs_f64();
    std::hint::black_box((&xtx, &xty));

    let t = Instant::now();
    let f = fit(&d, &terms).expect("fit");
    let t_fit = t.elapsed().as_secs_f64();

    let t = Instant::now();
    let (ef, dropped) = backward_eliminate(&d, &terms, 0.05).expect("eliminate");
    let t_elim = t.elapsed().as_secs_f64();

    println!("rows {n}, 8 coefficients (intercept + 7 terms)");
    println!(
        "normal-equations pass (baseline)   {:>8.1} ms",
        t_normal * 1e3
    );
    println!(
        "fit (QR + inference)               {:>8.1} ms  ({:.1} x baseline)",
        t_fit * 1e3,
        t_fit / t_normal
    );
    println!(
        "backward elimination ({} dropped)    {:>8.1} ms  ({:.1} x baseline), final R^2 {:.3}",
        dropped.len(),
        t_elim * 1e3,
        t_elim / t_normal,
        ef.r_squared
    );
    println!("full-model RMSE {:.1} kPa (simulated noise 550)", f.rmse);

    println!("fit on one thread against two (best of 5; 8 columns):");
    for rows in [50_000, 500_000, 2_000_000, 8_000_000] {
        let d = make_data(rows);
        let one = best_of(5, || {
            std::hint::black_box(fit_on_threads(&d, &terms, 1).expect("fit"));
        });
        let two = best_of(5, || {
            std::hint::black_box(fit_on_threads(&d, &terms, 2).expect("fit"));
        });
        println!(
            "  {rows:>9} rows ({:>4.0} M cells): one thread {:>7.1} ms, two {:>7.1} ms ({:.2} x)",
            rows as f64 * 8.0 / 1e6,
            one * 1e3,
            two * 1e3,
            two / one
        );
    }
}
