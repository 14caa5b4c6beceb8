//! The global stiffness of a brick mesh: the sparsity pattern from the mesh's node neighbourhoods (upper
//! triangle, compressed columns), element scatter, and two linear solvers: faer's sparse Cholesky (with
//! its fill-reducing ordering) and, for systems too big to factor, conjugate gradients with a Jacobi
//! preconditioner on the same stored upper triangle.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, LltRef, SymbolicCholesky, SymmetricOrdering,
};
use faer::sparse::{SparseColMat, SymbolicSparseColMat};
use faer::{Conj, Par, Side};

use super::mesh::BrickMesh;
use super::FeError;

/// Equation numbers of the free degrees of freedom (node * 3 + component); `None` where constrained.
#[derive(Debug, Clone)]
pub struct Dofs {
    pub equation: Vec<Option<usize>>,
    pub count: usize,
}

impl Dofs {
    pub fn new(node_count: usize, constrained: impl Fn(usize, usize) -> bool) -> Dofs {
        let mut equation = Vec::with_capacity(node_count * 3);
        let mut count = 0;
        for n in 0..node_count {
            for c in 0..3 {
                if constrained(n, c) {
                    equation.push(None);
                } else {
                    equation.push(Some(count));
                    count += 1;
                }
            }
        }
        Dofs { equation, count }
    }
}

/// The upper triangle of a symmetric matrix on a brick mesh's free dofs, in compressed columns.
#[derive(Debug, Clone)]
pub struct UpperMatrix {
    pub n: usize,
    pub col_ptr: Vec<usize>,
    pub row_idx: Vec<usize>,
    pub values: Vec<f64>,
}

impl UpperMatrix {
    /// The pattern: every pair of free dofs of nodes that share an element (the 27-node stencil).
    pub fn pattern(mesh: &BrickMesh, dofs: &Dofs) -> UpperMatrix {
        let [nx, ny, nz] = mesh.nodes_per_axis();
        let mut col_ptr = vec![0usize];
        let mut row_idx = Vec::new();
        let mut rows = Vec::with_capacity(81);
        // Equations are numbered node by node, so walking nodes in order walks columns in order.
        for n in 0..mesh.node_count() {
            let [i, j, k] = mesh.node_ijk(n);
            for c in 0..3 {
                let Some(col) = dofs.equation[3 * n + c] else {
                    continue;
                };
                rows.clear();
                for kk in k.saturating_sub(1)..=(k + 1).min(nz - 1) {
                    for jj in j.saturating_sub(1)..=(j + 1).min(ny - 1) {
                        for ii in i.saturating_sub(1)..=(i + 1).min(nx - 1) {
                            let m = mesh.node(ii, jj, kk);
                            for cc in 0..3 {
                                if let Some(r) = dofs.equation[3 * m + cc] {
                                    if r <= col {
                                        rows.push(r);
                                    }
                                }
                            }
                        }
                    }
                }
                rows.sort_unstable();
                row_idx.extend_from_slice(&rows);
                col_ptr.push(row_idx.len());
            }
        }
        let nnz = row_idx.len();
        UpperMatrix {
            n: dofs.count,
            col_ptr,
            row_idx,
            values: vec![0.0; nnz],
        }
    }

    /// Add a dense element matrix (24 x 24, row-major) for the element's 24 global dofs.
    pub fn scatter(&mut self, eqs: &[Option<usize>; 24], ke: &[f64]) {
        for (a, ea) in eqs.iter().enumerate() {
            let Some(r) = *ea else { continue };
            for (b, eb) in eqs.iter().enumerate() {
                let Some(c) = *eb else { continue };
                if r > c {
                    continue;
                }
                let (lo, hi) = (self.col_ptr[c], self.col_ptr[c + 1]);
                let pos = lo + self.row_idx[lo..hi].partition_point(|&x| x < r);
                debug_assert_eq!(self.row_idx[pos], r);
                self.values[pos] += ke[a * 24 + b];
            }
        }
    }

    pub fn diagonal(&self) -> Vec<f64> {
        (0..self.n)
            .map(|c| {
                let last = self.col_ptr[c + 1] - 1;
                debug_assert_eq!(self.row_idx[last], c);
                self.values[last]
            })
            .collect()
    }

    pub fn nnz(&self) -> usize {
        self.row_idx.len()
    }
}

/// Which linear solver to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SolverKind {
    Cholesky,
    /// Jacobi-preconditioned conjugate gradients to the given relative residual.
    Pcg,
}

/// Geometric nested dissection of a structured node grid: split the box of nodes by the middle plane
/// of its longest axis, order both halves recursively, the separator plane last. For 3-D meshes this
/// orders for far less fill than minimum degree (George 1973); for the seed's uniform 0.3 m block it
/// roughly halves the factor. Returns the free equations in elimination order (new → old).
pub fn nested_dissection(mesh: &BrickMesh, dofs: &Dofs) -> Vec<usize> {
    let [nx, ny, nz] = mesh.nodes_per_axis();
    let mut order = Vec::with_capacity(dofs.count);
    // Explicit stack: (box, separator-or-region); regions are pushed so that they come out before
    // their separator.
    enum Task {
        Region([usize; 3], [usize; 3]),
        Plane([usize; 3], [usize; 3]),
    }
    let mut stack = vec![Task::Region([0, 0, 0], [nx, ny, nz])];
    let emit = |lo: [usize; 3], hi: [usize; 3], order: &mut Vec<usize>| {
        for k in lo[2]..hi[2] {
            for j in lo[1]..hi[1] {
                for i in lo[0]..hi[0] {
                    let n = mesh.node(i, j, k);
                    for c in 0..3 {
                        if let Some(e) = dofs.equation[3 * n + c] {
                            order.push(e);
                        }
                    }
                }
            }
        }
    };
    while let Some(task) = stack.pop() {
        match task {
            Task::Plane(lo, hi) => emit(lo, hi, &mut order),
            Task::Region(lo, hi) => {
                let size = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
                let axis = (0..3).max_by_key(|&a| size[a]).unwrap();
                if size[0] * size[1] * size[2] <= 64 || size[axis] < 3 {
                    emit(lo, hi, &mut order);
                    continue;
                }
                let mid = lo[axis] + size[axis] / 2;
                let (mut left_hi, mut right_lo, mut plane_lo, mut plane_hi) = (hi, lo, lo, hi);
                left_hi[axis] = mid;
                right_lo[axis] = mid + 1;
                plane_lo[axis] = mid;
                plane_hi[axis] = mid + 1;
                // Popped in reverse: left, right, then the separator.
                stack.push(Task::Plane(plane_lo, plane_hi));
                stack.push(Task::Region(right_lo, hi));
                stack.push(Task::Region(lo, left_hi));
            }
        }
    }
    order
}

/// faer's parallelism for the factor and the solves: every core (rayon), or one thread with
/// HAULMON_THREADS=1.
fn parallelism() -> Par {
    match std::env::var("HAULMON_THREADS")
        .ok()
        .and_then(|v| v.parse::<usize>().ok())
    {
        Some(1) => Par::Seq,
        Some(n) => Par::rayon(n),
        None => Par::rayon(0),
    }
}

/// A sparse Cholesky factor (faer, supernodal where it pays) and its symbolic structure.
pub struct CholeskyFactor {
    symbolic: SymbolicCholesky<usize>,
    values: Vec<f64>,
}

impl CholeskyFactor {
    /// Factor with the given elimination order (new → old), or faer's AMD when `None`.
    pub fn new(a: UpperMatrix, order: Option<&[usize]>) -> Result<CholeskyFactor, FeError> {
        let n = a.n;
        let symbolic_a = SymbolicSparseColMat::new_checked(n, n, a.col_ptr, None, a.row_idx);
        let mat = SparseColMat::new(symbolic_a, a.values);
        let inverse: Vec<usize> = match order {
            Some(o) => {
                let mut inv = vec![0; n];
                for (new, &old) in o.iter().enumerate() {
                    inv[old] = new;
                }
                inv
            }
            None => Vec::new(),
        };
        let ordering = match order {
            Some(o) => SymmetricOrdering::Custom(faer::perm::PermRef::new_checked(o, &inverse, n)),
            None => SymmetricOrdering::Amd,
        };
        let symbolic =
            factorize_symbolic_cholesky(mat.symbolic(), Side::Upper, ordering, Default::default())
                .map_err(|e| FeError::Solver(format!("sparse Cholesky (symbolic): {e:?}")))?;
        let mut values = Vec::new();
        values.try_reserve_exact(symbolic.len_val()).map_err(|_| {
            FeError::Solver(format!(
                "sparse Cholesky: no memory for a factor of {} values",
                symbolic.len_val()
            ))
        })?;
        values.resize(symbolic.len_val(), 0.0);
        let par = parallelism();
        let mut buffer = MemBuffer::try_new(
            symbolic.factorize_numeric_llt_scratch::<f64>(par, Default::default()),
        )
        .map_err(|_| FeError::Solver("sparse Cholesky: no memory for the workspace".to_string()))?;
        symbolic
            .factorize_numeric_llt::<f64>(
                &mut values,
                mat.as_ref(),
                Side::Upper,
                Default::default(),
                par,
                MemStack::new(&mut buffer),
                Default::default(),
            )
            .map_err(|e| {
                FeError::Solver(format!(
                    "sparse Cholesky: the stiffness is not positive definite ({e:?})"
                ))
            })?;
        Ok(CholeskyFactor { symbolic, values })
    }

    /// Stored values of the factor.
    pub fn factor_nonzeros(&self) -> usize {
        self.values.len()
    }

    pub fn solve(&self, b: &mut [f64]) {
        let n = b.len();
        let par = parallelism();
        let mut buffer = MemBuffer::new(self.symbolic.solve_in_place_scratch::<f64>(1, par));
        LltRef::new(&self.symbolic, &self.values).solve_in_place_with_conj(
            Conj::No,
            faer::MatMut::from_column_major_slice_mut(b, n, 1),
            par,
            MemStack::new(&mut buffer),
        );
    }
}

/// Stored-nonzero products the conjugate gradients of one FE solve may always take, whatever the
/// conditioning: about 15 s of iterations on this project's two-core reference machine (0.67e9 per second
/// measured on the uniform mesh). On small meshes this keeps the old cap of 20 n, which a coarse mesh of
/// Poisson's ratio 0.4999999 needs (29,239 iterations, 4 s).
pub const CG_ALWAYS_AFFORDABLE_WORK: f64 = 1e10;

/// Conjugate-gradient iterations all the linear solves of one FE solve may take together, the Newton
/// iterations' stress updates charged in (`STRESS_UPDATE_NONZEROS_PER_ELEMENT`), on `n` equations with
/// `nonzeros` stored (upper-triangle) values: 56 ∛n or what is cheap anyway
/// (`CG_ALWAYS_AFFORDABLE_WORK`), whichever is more, and never more than 20 n (one solve's cap before).
///
/// Jacobi-preconditioned CG on these 3-D brick meshes needs a count per solve that grows with the
/// elements along a side (∛n) and the square root of the section's stiffness contrast. Measured on the
/// uniform mesh (295,992 equations, ∛n = 66.6, 56 ∛n = 3,733) with the inexact Newton corrections: the
/// seed section's fe-mc 2,517 in all and 18 Newton iterations (3,165 with their charge), fe-elastic 397;
/// Poisson's ratio 0.49 in every layer 1,306 and the widest modulus contrast the config allows (1 to 1e6
/// MPa) 2,839, both fe-elastic. Before, a solve's cap was 20 n, six million on that mesh: a section of
/// Poisson's ratio 0.4999999 ran for more than 400 s in one solve; with a cap per solve only, fe-mc with
/// the 1e6 contrast ran past 180 s; with 64 ∛n and the Newton iterations not charged, a 119 m block at
/// 5,000 kN 74 s (#37). When the budget is spent the load path stops at the last converged load.
pub fn pcg_iteration_budget(n: usize, nonzeros: usize) -> usize {
    let conditioning = (56.0 * (n as f64).cbrt()).ceil() as usize;
    let affordable = (CG_ALWAYS_AFFORDABLE_WORK / nonzeros.max(1) as f64) as usize;
    conditioning.max(affordable).min(20 * n.max(100))
}

/// The cost of one Newton iteration's stress update (the Mohr-Coulomb returns and internal forces of every
/// element) in stored-nonzero products of a CG iteration: measured on the uniform mesh, 0.37 s against
/// 11 ms for a CG iteration over its 11.4 M values, so 100,200 elements cost about 35 CG iterations.
pub const STRESS_UPDATE_NONZEROS_PER_ELEMENT: usize = 4_000;

/// Conjugate gradients that spent the solve's `pcg_iteration_budget` (or broke down) before a solve
/// reached its tolerance; `iterations`: all the solve's CG iterations so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CgLimit {
    pub iterations: usize,
}

/// Stored nonzeros from which a product is split over threads: below, spawning them costs more than the
/// product (a coarse mesh's 90,896 take about 0.1 ms).
const CG_PARALLEL_NONZEROS: usize = 1_000_000;

/// The stored upper triangle as conjugate gradients use it: 32-bit row indices, because each iteration
/// streams the whole matrix once and is bound by memory (12 bytes a value instead of 16), and its columns
/// cut into one contiguous range per thread of about equal nonzeros.
pub struct CgMatrix {
    n: usize,
    col_ptr: Vec<usize>,
    row_idx: Vec<u32>,
    values: Vec<f64>,
    /// Column ranges, one per thread (one range: the product runs in the calling thread).
    chunks: Vec<std::ops::Range<usize>>,
}

impl CgMatrix {
    fn new(a: UpperMatrix, threads: usize) -> Result<CgMatrix, FeError> {
        let row_idx = a
            .row_idx
            .iter()
            .map(|&r| u32::try_from(r))
            .collect::<Result<Vec<u32>, _>>()
            .map_err(|_| {
                FeError::Solver(format!(
                    "{} equations are more than conjugate gradients' 32-bit indices hold",
                    a.n
                ))
            })?;
        let threads = if a.nnz() < CG_PARALLEL_NONZEROS {
            1
        } else {
            threads.clamp(1, 64)
        };
        let mut chunks = Vec::with_capacity(threads);
        let mut start = 0;
        for t in 1..=threads {
            let target = a.nnz() * t / threads;
            let end = if t == threads {
                a.n
            } else {
                start + a.col_ptr[start..=a.n].partition_point(|&p| p < target)
            }
            .min(a.n);
            chunks.push(start..end);
            start = end;
        }
        Ok(CgMatrix {
            n: a.n,
            col_ptr: a.col_ptr,
            row_idx,
            values: a.values,
            chunks,
        })
    }

    /// y = A x over the columns `cols`, into `y` (rows 0..cols.end; the caller zeroes it).
    fn mul_columns(&self, cols: std::ops::Range<usize>, x: &[f64], y: &mut [f64]) {
        for c in cols {
            let xc = x[c];
            let mut acc = 0.0;
            let (lo, hi) = (self.col_ptr[c], self.col_ptr[c + 1]);
            for (&r, &v) in self.row_idx[lo..hi].iter().zip(&self.values[lo..hi]) {
                let r = r as usize;
                y[r] += v * xc;
                if r != c {
                    acc += v * x[r];
                }
            }
            y[c] += acc;
        }
    }

    /// y = A x for the symmetric matrix. With several column ranges each thread adds into its own
    /// buffer and the buffers are summed in range order, so the result is the same on every run with
    /// the same thread count.
    fn mul(&self, x: &[f64], y: &mut [f64], buffers: &mut [Vec<f64>]) {
        y.iter_mut().for_each(|v| *v = 0.0);
        if self.chunks.len() == 1 {
            self.mul_columns(0..self.n, x, y);
            return;
        }
        std::thread::scope(|scope| {
            for (cols, buf) in self.chunks.iter().zip(buffers.iter_mut()) {
                let cols = cols.clone();
                scope.spawn(move || {
                    buf.clear();
                    buf.resize(cols.end, 0.0);
                    self.mul_columns(cols, x, buf);
                });
            }
        });
        for buf in buffers.iter() {
            for (yi, bi) in y.iter_mut().zip(buf) {
                *yi += bi;
            }
        }
    }
}

/// A prepared solver for one matrix (factored once; every modified-Newton iteration reuses it).
pub enum LinearSolver {
    Cholesky(CholeskyFactor),
    Pcg {
        matrix: CgMatrix,
        inv_diag: Vec<f64>,
        tolerance: f64,
        /// Iterations all the solves may take together (`pcg_iteration_budget`).
        budget: usize,
        iterations: std::cell::Cell<usize>,
        /// Of the budget, what the Newton iterations' stress updates cost (`charge_stress_update`).
        charged: std::cell::Cell<usize>,
    },
}

impl LinearSolver {
    /// `order`: the elimination order for the direct solver (see `nested_dissection`); None: AMD.
    pub fn new(
        a: UpperMatrix,
        kind: SolverKind,
        order: Option<&[usize]>,
    ) -> Result<LinearSolver, FeError> {
        match kind {
            SolverKind::Cholesky => Ok(LinearSolver::Cholesky(CholeskyFactor::new(a, order)?)),
            SolverKind::Pcg => {
                let inv_diag: Vec<f64> = a.diagonal().iter().map(|d| 1.0 / d).collect();
                Ok(LinearSolver::Pcg {
                    budget: pcg_iteration_budget(inv_diag.len(), a.nnz()),
                    matrix: CgMatrix::new(a, crate::parallel::threads())?,
                    inv_diag,
                    tolerance: 1e-10,
                    iterations: std::cell::Cell::new(0),
                    charged: std::cell::Cell::new(0),
                })
            }
        }
    }

    /// Solve A x = b in place (b becomes x). Conjugate gradients stop at a residual of 1e-10 ‖b‖ or
    /// `enough`, whichever is larger (the caller's absolute need: a Newton iteration's correction needs
    /// no more accuracy than a small part of the out-of-balance force it will accept). Conjugate
    /// gradients that do not get there within what is left of their budget (or break down on a
    /// non-finite residual) leave b unspecified and say so.
    pub fn solve(&self, b: &mut [f64], enough: f64) -> Result<(), CgLimit> {
        match self {
            LinearSolver::Cholesky(f) => {
                f.solve(b);
                Ok(())
            }
            LinearSolver::Pcg {
                matrix,
                inv_diag,
                tolerance,
                budget,
                iterations,
                charged,
            } => {
                let n = b.len();
                let bnorm = b.iter().map(|v| v * v).sum::<f64>().sqrt();
                let mut x = vec![0.0; n];
                if bnorm == 0.0 {
                    b.copy_from_slice(&x);
                    return Ok(());
                }
                let mut r = b.to_vec();
                let mut z: Vec<f64> = r.iter().zip(inv_diag).map(|(r, d)| r * d).collect();
                let mut p = z.clone();
                let mut ap = vec![0.0; n];
                let mut buffers = vec![Vec::new(); matrix.chunks.len()];
                let mut rz: f64 = r.iter().zip(&z).map(|(a, b)| a * b).sum();
                let spent = iterations.get();
                let max_iterations = budget.saturating_sub(spent + charged.get());
                for it in 0..max_iterations {
                    matrix.mul(&p, &mut ap, &mut buffers);
                    let pap: f64 = p.iter().zip(&ap).map(|(a, b)| a * b).sum();
                    let alpha = rz / pap;
                    for i in 0..n {
                        x[i] += alpha * p[i];
                        r[i] -= alpha * ap[i];
                    }
                    let rnorm = r.iter().map(|v| v * v).sum::<f64>().sqrt();
                    if rnorm <= (tolerance * bnorm).max(enough) {
                        iterations.set(spent + it + 1);
                        b.copy_from_slice(&x);
                        return Ok(());
                    }
                    if !rnorm.is_finite() {
                        iterations.set(spent + it + 1);
                        return Err(CgLimit {
                            iterations: spent + it + 1,
                        });
                    }
                    for i in 0..n {
                        z[i] = r[i] * inv_diag[i];
                    }
                    let rz_new: f64 = r.iter().zip(&z).map(|(a, b)| a * b).sum();
                    let beta = rz_new / rz;
                    rz = rz_new;
                    for i in 0..n {
                        p[i] = z[i] + beta * p[i];
                    }
                }
                iterations.set(spent + max_iterations);
                Err(CgLimit {
                    iterations: spent + max_iterations,
                })
            }
        }
    }

    /// Charge a Newton iteration's stress update of `elements` to the CG budget, so that the budget bounds
    /// the solve's time whatever its mix of Newton and CG iterations (nothing for the direct solver,
    /// whose time the Newton budget bounds).
    pub fn charge_stress_update(&self, elements: usize) {
        if let LinearSolver::Pcg {
            matrix, charged, ..
        } = self
        {
            let cost = (STRESS_UPDATE_NONZEROS_PER_ELEMENT * elements)
                .div_ceil(matrix.values.len().max(1));
            charged.set(charged.get() + cost);
        }
    }

    /// Total conjugate-gradient iterations so far (0 for the direct solver).
    pub fn iterations(&self) -> usize {
        match self {
            LinearSolver::Cholesky(_) => 0,
            LinearSolver::Pcg { iterations, .. } => iterations.get(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The product split over threads is the one-thread product up to the order of its sums, and the
    /// same on every run with the same thread count.
    #[test]
    fn the_threaded_product_is_the_serial_one() {
        let axis = |n: usize| (0..=n).map(|i| i as f64 * 0.3).collect::<Vec<_>>();
        let mesh = BrickMesh::new(axis(30), axis(30), axis(14), &[0.0]);
        let dofs = Dofs::new(mesh.node_count(), |n, _| mesh.node_ijk(n)[2] == 14);
        let mut a = UpperMatrix::pattern(&mesh, &dofs);
        for (i, v) in a.values.iter_mut().enumerate() {
            *v = ((i * 7919) % 1009) as f64 / 1009.0 - 0.5;
        }
        assert!(a.nnz() > CG_PARALLEL_NONZEROS, "{}", a.nnz());
        let x: Vec<f64> = (0..a.n).map(|i| ((i * 31) % 97) as f64 - 48.0).collect();
        let product = |threads: usize| {
            let m = CgMatrix::new(a.clone(), threads).unwrap();
            assert_eq!(m.chunks.len(), threads);
            assert_eq!(m.chunks.last().unwrap().end, a.n);
            let mut y = vec![f64::NAN; a.n];
            let mut buffers = vec![Vec::new(); threads];
            m.mul(&x, &mut y, &mut buffers);
            y
        };
        let one = product(1);
        let scale = one.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for threads in [2, 3, 7] {
            let many = product(threads);
            for (a, b) in one.iter().zip(&many) {
                assert!(
                    (a - b).abs() <= 1e-12 * scale,
                    "{a} vs {b} on {threads} threads"
                );
            }
            assert_eq!(many, product(threads));
        }
    }
}
