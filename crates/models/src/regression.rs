//! Ordinary least squares for the seed's strut-pressure models (seed eqs 4.28, 4.29; 6.6–6.13).
//!
//! Terms are main effects and interactions of named variables. As JMP does (the seed's equations show it),
//! main effects enter raw and every interaction is a product of *centred* variables, (x_i - mean_i), with the
//! sample means as centring constants. The fit uses a Householder QR of the design matrix (faer), never the
//! normal equations: the columns here span 1e0 (intercept) to 1e8 (sh x P x gs), and forming X'X would square
//! that condition number. Standard errors come from R^-1 (cov = s^2 R^-1 R^-T).

use faer::prelude::*;
use serde::{Deserialize, Serialize};

use super::distributions::{f_upper_p, t_quantile, t_two_sided_p};

/// A term: the sorted indices of the variables it multiplies (one index = main effect).
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Term(pub Vec<usize>);

impl Term {
    pub fn is_main(&self) -> bool {
        self.0.len() == 1
    }

    /// Does `self` contain every factor of `other` (and more)? Hierarchy: `other` must stay while `self` does.
    pub fn strictly_contains(&self, other: &Term) -> bool {
        self.0.len() > other.0.len() && other.0.iter().all(|v| self.0.contains(v))
    }

    /// JMP-style label: `sh`, or `(sh-4050.3)*(p-257.256)`.
    pub fn label(&self, names: &[String], centres: &[f64]) -> String {
        if self.is_main() {
            return names[self.0[0]].clone();
        }
        self.0
            .iter()
            .map(|&v| format!("({}-{})", names[v], trim_float(centres[v])))
            .collect::<Vec<_>>()
            .join("*")
    }

    /// The term's column value for one observation.
    pub fn value(&self, x: &[f64], centres: &[f64]) -> f64 {
        if self.is_main() {
            x[self.0[0]]
        } else {
            self.0.iter().map(|&v| x[v] - centres[v]).product()
        }
    }
}

fn trim_float(v: f64) -> String {
    let s = format!("{v:.6}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

/// The full factorial in JMP's order: for each variable in turn, the variable, then its products with every
/// term already listed. For (sh, p, gs): sh; p, sh*p; gs, sh*gs, p*gs, sh*p*gs — the order of seed Table 6.4.
pub fn full_factorial(n_vars: usize) -> Vec<Term> {
    let mut terms: Vec<Term> = Vec::new();
    for v in 0..n_vars {
        let before = terms.clone();
        terms.push(Term(vec![v]));
        for t in before {
            let mut f = t.0.clone();
            f.push(v);
            f.sort_unstable();
            terms.push(Term(f));
        }
    }
    terms
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum RegressionError {
    #[error("need more observations ({n}) than coefficients ({k})")]
    TooFewRows { n: usize, k: usize },
    #[error("the design matrix is rank deficient (a term is constant or a combination of others)")]
    RankDeficient,
    #[error("observations contain a non-finite value")]
    NonFinite,
}

/// Observations: one column per variable, and the response.
#[derive(Debug, Clone, Default)]
pub struct Data {
    pub names: Vec<String>,
    pub columns: Vec<Vec<f64>>,
    pub y: Vec<f64>,
}

impl Data {
    pub fn new(names: &[&str]) -> Data {
        Data {
            names: names.iter().map(|s| s.to_string()).collect(),
            columns: vec![Vec::new(); names.len()],
            y: Vec::new(),
        }
    }

    pub fn push(&mut self, x: &[f64], y: f64) {
        for (c, v) in self.columns.iter_mut().zip(x) {
            c.push(*v);
        }
        self.y.push(y);
    }

    pub fn len(&self) -> usize {
        self.y.len()
    }

    pub fn is_empty(&self) -> bool {
        self.y.is_empty()
    }

    fn means(&self) -> Vec<f64> {
        self.columns
            .iter()
            .map(|c| c.iter().sum::<f64>() / c.len().max(1) as f64)
            .collect()
    }
}

/// One estimated coefficient with its inference (two-sided t test, 95 % interval).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Estimate {
    pub term: String,
    pub estimate: f64,
    pub std_error: f64,
    pub t_ratio: f64,
    pub p_value: f64,
    pub lower_95: f64,
    pub upper_95: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct Fit {
    pub names: Vec<String>,
    /// Centring constants (the sample means), one per variable.
    pub centres: Vec<f64>,
    #[serde(skip)]
    pub terms: Vec<Term>,
    /// Intercept first, then the terms in order.
    pub estimates: Vec<Estimate>,
    pub n: usize,
    pub dof: usize,
    pub r_squared: f64,
    pub adj_r_squared: f64,
    /// Root mean square error, sqrt(SSE / dof), in the response's unit.
    pub rmse: f64,
    /// Mean absolute percentage error, 100 x mean(|residual| / |y|), as the seed's "MPE" (7–19 % are only
    /// possible as absolute errors).
    pub mpe_pct: f64,
    pub f_ratio: f64,
    pub model_p_value: f64,
}

impl Fit {
    pub fn coefficients(&self) -> Vec<f64> {
        self.estimates.iter().map(|e| e.estimate).collect()
    }

    pub fn predict(&self, x: &[f64]) -> f64 {
        let c = &self.estimates;
        c[0].estimate
            + self
                .terms
                .iter()
                .zip(&c[1..])
                .map(|(t, e)| e.estimate * t.value(x, &self.centres))
                .sum::<f64>()
    }
}

/// Design matrices smaller than this (rows x columns) are factored on one thread. `cargo bench --bench
/// mlr_fit` on 2 cores, best of five, 8 columns: two threads were slower at every size, 1.22 x at 50,000
/// rows, 1.06 x at 500,000, 1.12 x at 2 M and 1.08 x at 8 M (64 M cells); #18 saw single 500,000-row fits
/// on two threads take up to 4.6 s against 0.11 s (rayon's workers waiting on each other over panels this
/// narrow). The fits here have at most a few dozen columns, so only matrices beyond what was measured get
/// more threads.
pub const FIT_PARALLEL_CELLS: usize = 100_000_000;

/// Threads for a least-squares fit of a `rows` x `cols` design matrix: one below
/// [`FIT_PARALLEL_CELLS`], else `crate::parallel::threads()` (HAULMON_THREADS, or every core).
pub fn fit_threads(rows: usize, cols: usize) -> usize {
    if rows.saturating_mul(cols) < FIT_PARALLEL_CELLS {
        1
    } else {
        crate::parallel::threads()
    }
}

/// Householder QR of `x` (rows >= cols) and the least-squares solution of `x b = y`, with `par`: the upper
/// triangle R (cols x cols) and b.
fn qr_lstsq(x: MatRef<'_, f64>, y: &[f64], par: Par) -> (Mat<f64>, Vec<f64>) {
    use faer::dyn_stack::{MemBuffer, MemStack};
    use faer::linalg::qr::no_pivoting::{factor, solve};
    let (m, n) = x.shape();
    let mut qr = x.to_owned();
    let block = factor::recommended_block_size::<f64>(m, n);
    let mut q_coeff = Mat::<f64>::zeros(block, n.min(m));
    factor::qr_in_place(
        qr.as_mut(),
        q_coeff.as_mut(),
        par,
        MemStack::new(&mut MemBuffer::new(factor::qr_in_place_scratch::<f64>(
            m,
            n,
            block,
            par,
            Default::default(),
        ))),
        Default::default(),
    );
    let r = Mat::<f64>::from_fn(n, n, |i, j| if i <= j { qr[(i, j)] } else { 0.0 });
    let mut rhs = Mat::<f64>::from_fn(m, 1, |i, _| y[i]);
    solve::solve_lstsq_in_place_with_conj(
        qr.as_ref(),
        q_coeff.as_ref(),
        r.as_ref(),
        faer::Conj::No,
        rhs.as_mut(),
        par,
        MemStack::new(&mut MemBuffer::new(solve::solve_lstsq_in_place_scratch::<
            f64,
        >(m, n, block, 1, par))),
    );
    let beta = (0..n).map(|j| rhs[(j, 0)]).collect();
    (r, beta)
}

/// Least-squares fit of `y = b0 + sum b_j term_j(x)`, centring interactions on the sample means.
pub fn fit(data: &Data, terms: &[Term]) -> Result<Fit, RegressionError> {
    fit_on_threads(data, terms, fit_threads(data.len(), terms.len() + 1))
}

/// [`fit`] on a given number of threads (the bench compares them).
pub fn fit_on_threads(data: &Data, terms: &[Term], threads: usize) -> Result<Fit, RegressionError> {
    let par = if threads <= 1 {
        Par::Seq
    } else {
        Par::rayon(threads)
    };
    let n = data.len();
    let k = terms.len() + 1;
    if n <= k {
        return Err(RegressionError::TooFewRows { n, k });
    }
    if data
        .y
        .iter()
        .chain(data.columns.iter().flatten())
        .any(|v| !v.is_finite())
    {
        return Err(RegressionError::NonFinite);
    }
    let centres = data.means();
    let mut row = vec![0.0; data.columns.len()];
    let x = Mat::<f64>::from_fn(n, k, |i, j| {
        if j == 0 {
            1.0
        } else {
            for (r, c) in row.iter_mut().zip(&data.columns) {
                *r = c[i];
            }
            terms[j - 1].value(&row, &centres)
        }
    });
    let (r, beta) = qr_lstsq(x.as_ref(), &data.y, par);
    let max_diag = (0..k).map(|i| r[(i, i)].abs()).fold(0.0, f64::max);
    if (0..k).any(|i| r[(i, i)].abs() <= 1e-12 * max_diag) {
        return Err(RegressionError::RankDeficient);
    }

    let mean_y = data.y.iter().sum::<f64>() / n as f64;
    let (mut sse, mut sst, mut ape, mut ape_n) = (0.0, 0.0, 0.0, 0usize);
    for i in 0..n {
        let fitted: f64 = (0..k).map(|j| x[(i, j)] * beta[j]).sum();
        let res = data.y[i] - fitted;
        sse += res * res;
        sst += (data.y[i] - mean_y).powi(2);
        if data.y[i] != 0.0 {
            ape += (res / data.y[i]).abs();
            ape_n += 1;
        }
    }
    let dof = n - k;
    let s2 = sse / dof as f64;
    // cov(beta) = s^2 (X'X)^-1 = s^2 R^-1 R^-T; R^-1 by back substitution (k is small).
    let mut rinv = vec![vec![0.0; k]; k];
    for col in 0..k {
        for i in (0..=col).rev() {
            let mut v = if i == col { 1.0 } else { 0.0 };
            for j in i + 1..=col {
                v -= r[(i, j)] * rinv[j][col];
            }
            rinv[i][col] = v / r[(i, i)];
        }
    }
    let t_crit = t_quantile(0.975, dof as f64);
    let labels: Vec<String> = std::iter::once("Intercept".to_string())
        .chain(terms.iter().map(|t| t.label(&data.names, &centres)))
        .collect();
    let estimates = (0..k)
        .map(|j| {
            let var: f64 = (j..k).map(|c| rinv[j][c] * rinv[j][c]).sum::<f64>() * s2;
            let se = var.sqrt();
            let t = beta[j] / se;
            Estimate {
                term: labels[j].clone(),
                estimate: beta[j],
                std_error: se,
                t_ratio: t,
                p_value: t_two_sided_p(t, dof as f64),
                lower_95: beta[j] - t_crit * se,
                upper_95: beta[j] + t_crit * se,
            }
        })
        .collect();
    let r2 = if sst > 0.0 { 1.0 - sse / sst } else { 0.0 };
    let f_ratio = ((sst - sse) / (k - 1) as f64) / s2;
    Ok(Fit {
        names: data.names.clone(),
        centres,
        terms: terms.to_vec(),
        estimates,
        n,
        dof,
        r_squared: r2,
        adj_r_squared: 1.0 - (1.0 - r2) * (n - 1) as f64 / dof as f64,
        rmse: s2.sqrt(),
        mpe_pct: 100.0 * ape / ape_n.max(1) as f64,
        f_ratio,
        model_p_value: f_upper_p(f_ratio, (k - 1) as f64, dof as f64),
    })
}

/// Backward elimination that keeps the model hierarchical: repeatedly drop the term with the largest
/// p-value above `alpha` among the terms that no remaining higher-order term contains, and refit.
/// Returns the final fit and the dropped terms' labels in the order they were dropped.
pub fn backward_eliminate(
    data: &Data,
    terms: &[Term],
    alpha: f64,
) -> Result<(Fit, Vec<String>), RegressionError> {
    let mut current = terms.to_vec();
    let mut dropped = Vec::new();
    loop {
        let f = fit(data, &current)?;
        let candidate = current
            .iter()
            .enumerate()
            .filter(|(_, t)| !current.iter().any(|o| o.strictly_contains(t)))
            .map(|(i, _)| (i, f.estimates[i + 1].p_value))
            .filter(|(_, p)| *p > alpha)
            .max_by(|a, b| a.1.total_cmp(&b.1));
        match candidate {
            Some((i, _)) => {
                dropped.push(f.estimates[i + 1].term.clone());
                current.remove(i);
            }
            None => return Ok((f, dropped)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    #[test]
    fn full_factorial_follows_jmp_order() {
        let t = full_factorial(3);
        let names: Vec<Vec<usize>> = t.iter().map(|t| t.0.clone()).collect();
        assert_eq!(
            names,
            vec![
                vec![0],
                vec![1],
                vec![0, 1],
                vec![2],
                vec![0, 2],
                vec![1, 2],
                vec![0, 1, 2]
            ]
        );
    }

    /// y depends on x0, x1 and their interaction; x2 is noise: elimination must drop exactly the
    /// x2 terms (the three-way first, then the two-ways, then x2), and nothing else.
    #[test]
    fn backward_elimination_drops_exactly_the_insignificant_terms() {
        let mut rng = Rng::new(11);
        let mut d = Data::new(&["a", "b", "c"]);
        for _ in 0..3000 {
            let a = 10.0 + 3.0 * rng.normal();
            let b = 50.0 + 10.0 * rng.normal();
            let c = 5.0 + rng.normal();
            let y = 100.0 + 4.0 * a - 2.0 * b + 0.5 * (a - 10.0) * (b - 50.0) + 5.0 * rng.normal();
            d.push(&[a, b, c], y);
        }
        let (f, dropped) = backward_eliminate(&d, &full_factorial(3), 0.05).unwrap();
        let kept: Vec<Vec<usize>> = f.terms.iter().map(|t| t.0.clone()).collect();
        assert_eq!(
            kept,
            vec![vec![0], vec![1], vec![0, 1]],
            "dropped {dropped:?}"
        );
        assert_eq!(dropped.len(), 4);
        assert!(
            dropped[0].contains("(a-") && dropped[0].contains("(b-") && dropped[0].contains("(c-")
        );
        assert_eq!(dropped.last().unwrap(), "c");
    }

    #[test]
    fn known_coefficients_are_recovered_within_their_confidence_intervals() {
        // The seed's loaded CAT 793C form, scaled to realistic inputs (sh h, p short tons, gs mph).
        let truth = [
            1948.41, 0.1473, 19.4255, -0.016, 35.4246, 0.0137, 0.106, 0.0008,
        ];
        let centre = [4050.3, 257.256, 10.1621];
        let terms = full_factorial(3);
        let mut rng = Rng::new(7);
        let mut d = Data::new(&["sh", "p", "gs"]);
        for _ in 0..20_000 {
            let x = [
                centre[0] + 800.0 * rng.normal(),
                centre[1] + 15.0 * rng.normal(),
                centre[2] + 4.0 * rng.normal(),
            ];
            let mut y = truth[0] + 300.0 * rng.normal();
            for (t, b) in terms.iter().zip(&truth[1..]) {
                y += b * t.value(&x, &centre);
            }
            d.push(&x, y);
        }
        let f = fit(&d, &terms).unwrap();
        // The data's own means differ slightly from `centre`, which moves the lower-order coefficients;
        // predictions at the data means are invariant, so compare each coefficient after re-centring the
        // truth on the fitted centres: refit is exact for a model linear in the same span.
        let recentred = recentre(&truth, &centre, &f.centres, &terms);
        let mut outside = 0;
        for (e, t) in f.estimates.iter().zip(&recentred) {
            if !(e.lower_95 <= *t && *t <= e.upper_95) {
                outside += 1;
            }
        }
        // 8 intervals at 95 %: more than 2 misses would be a 1-in-1000 event for a correct fit.
        assert!(
            outside <= 2,
            "{outside} of 8 true values outside their 95 % intervals: {:#?}",
            f.estimates
        );
        assert!((f.rmse - 300.0).abs() < 10.0, "rmse {}", f.rmse);
    }

    /// Express a centred-interaction polynomial in the same terms centred elsewhere (expand and collect).
    fn recentre(b: &[f64], from: &[f64], to: &[f64], terms: &[Term]) -> Vec<f64> {
        // Evaluate the polynomial on a grid and solve for the coefficients in the new centring: exact
        // because both bases span the same polynomial space.
        let mut rng = Rng::new(3);
        let mut d = Data::new(&["sh", "p", "gs"]);
        for _ in 0..64 {
            let x = [
                from[0] + 500.0 * rng.normal(),
                from[1] + 10.0 * rng.normal(),
                from[2] + 3.0 * rng.normal(),
            ];
            let mut y = b[0];
            for (t, c) in terms.iter().zip(&b[1..]) {
                y += c * t.value(&x, from);
            }
            d.push(&x, y);
        }
        // Solve y = X(to) beta exactly with QR.
        let k = terms.len() + 1;
        let xm = Mat::<f64>::from_fn(d.len(), k, |i, j| {
            if j == 0 {
                1.0
            } else {
                let row = [d.columns[0][i], d.columns[1][i], d.columns[2][i]];
                terms[j - 1].value(&row, to)
            }
        });
        let ym = Mat::<f64>::from_fn(d.len(), 1, |i, _| d.y[i]);
        let beta = xm.as_ref().qr().solve_lstsq(&ym);
        (0..k).map(|j| beta[(j, 0)]).collect()
    }

    /// #18 (5): fits below the measured break-even run on one thread, whatever the cores; larger ones
    /// get `parallel::threads()`; one thread or two give the same fit to round-off.
    #[test]
    fn small_fits_run_on_one_thread() {
        assert_eq!(fit_threads(500_000, 8), 1);
        assert_eq!(fit_threads(8_000_000, 8), 1);
        assert_eq!(fit_threads(usize::MAX, 8), crate::parallel::threads());
        assert_eq!(
            fit_threads(FIT_PARALLEL_CELLS / 10, 10),
            crate::parallel::threads()
        );
        let mut d = Data::new(&["a", "b"]);
        let mut rng = crate::rng::Rng::new(4);
        for _ in 0..5_000 {
            let (a, b) = (rng.normal(), 3.0 + rng.normal());
            d.push(
                &[a, b],
                2.0 + a - 0.5 * b + 0.3 * a * (b - 3.0) + 0.1 * rng.normal(),
            );
        }
        let terms = full_factorial(2);
        let one = fit_on_threads(&d, &terms, 1).unwrap();
        let two = fit_on_threads(&d, &terms, 2).unwrap();
        for (a, b) in one.estimates.iter().zip(&two.estimates) {
            assert!((a.estimate - b.estimate).abs() <= 1e-12 * a.estimate.abs().max(1.0));
            assert!((a.std_error - b.std_error).abs() <= 1e-12 * a.std_error);
        }
    }

    #[test]
    fn rank_deficiency_and_short_data_are_errors() {
        let mut d = Data::new(&["a", "b"]);
        for i in 0..20 {
            d.push(&[i as f64, 2.0 * i as f64], i as f64);
        }
        assert_eq!(
            fit(&d, &[Term(vec![0]), Term(vec![1])]).unwrap_err(),
            RegressionError::RankDeficient
        );
        let mut short = Data::new(&["a"]);
        short.push(&[1.0], 1.0);
        assert!(matches!(
            fit(&short, &[Term(vec![0])]),
            Err(RegressionError::TooFewRows { .. })
        ));
    }
}
