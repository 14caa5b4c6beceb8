//! The global stiffness of a brick mesh: the sparsity pattern from the mesh's node neighbourhoods (upper
//! triangle, compressed columns), element scatter, and two linear solvers: faer's sparse Cholesky (with
//! its fill-reducing ordering) and, for systems too big to factor, conjugate gradients with a Jacobi
//! preconditioner on the same stored upper triangle.

use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use faer::sparse::{SparseColMat, SymbolicSparseColMat};
use faer::Side;

use super::mesh::BrickMesh;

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

    /// y = A x for the symmetric matrix whose upper triangle this is.
    pub fn mul(&self, x: &[f64], y: &mut [f64]) {
        y.iter_mut().for_each(|v| *v = 0.0);
        for c in 0..self.n {
            let xc = x[c];
            let mut acc = 0.0;
            for p in self.col_ptr[c]..self.col_ptr[c + 1] {
                let r = self.row_idx[p];
                let v = self.values[p];
                y[r] += v * xc;
                if r != c {
                    acc += v * x[r];
                }
            }
            y[c] += acc;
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

/// A prepared solver for one matrix (factored once; every modified-Newton iteration reuses it).
pub enum LinearSolver {
    Cholesky(Llt<usize, f64>),
    Pcg {
        matrix: UpperMatrix,
        inv_diag: Vec<f64>,
        tolerance: f64,
        iterations: std::cell::Cell<usize>,
    },
}

impl LinearSolver {
    pub fn new(a: UpperMatrix, kind: SolverKind) -> Result<LinearSolver, String> {
        match kind {
            SolverKind::Cholesky => {
                let symbolic = SymbolicSparseColMat::new_checked(
                    a.n,
                    a.n,
                    a.col_ptr.clone(),
                    None,
                    a.row_idx.clone(),
                );
                let mat = SparseColMat::new(symbolic, a.values);
                let sym = SymbolicLlt::try_new(mat.symbolic(), Side::Upper)
                    .map_err(|e| format!("sparse Cholesky (symbolic): {e:?}"))?;
                let llt = Llt::try_new_with_symbolic(sym, mat.as_ref(), Side::Upper)
                    .map_err(|e| format!("sparse Cholesky: the stiffness is not positive definite ({e:?})"))?;
                Ok(LinearSolver::Cholesky(llt))
            }
            SolverKind::Pcg => {
                let inv_diag = a.diagonal().iter().map(|d| 1.0 / d).collect();
                Ok(LinearSolver::Pcg {
                    matrix: a,
                    inv_diag,
                    tolerance: 1e-10,
                    iterations: std::cell::Cell::new(0),
                })
            }
        }
    }

    /// Solve A x = b in place (b becomes x).
    pub fn solve(&self, b: &mut [f64]) -> Result<(), String> {
        match self {
            LinearSolver::Cholesky(llt) => {
                let col = faer::MatMut::from_column_major_slice_mut(b, b.len(), 1);
                llt.solve_in_place(col);
                Ok(())
            }
            LinearSolver::Pcg {
                matrix,
                inv_diag,
                tolerance,
                iterations,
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
                let mut rz: f64 = r.iter().zip(&z).map(|(a, b)| a * b).sum();
                let max_iter = 20 * n.max(100);
                for it in 0..max_iter {
                    matrix.mul(&p, &mut ap);
                    let pap: f64 = p.iter().zip(&ap).map(|(a, b)| a * b).sum();
                    let alpha = rz / pap;
                    for i in 0..n {
                        x[i] += alpha * p[i];
                        r[i] -= alpha * ap[i];
                    }
                    let rnorm = r.iter().map(|v| v * v).sum::<f64>().sqrt();
                    if rnorm <= tolerance * bnorm {
                        iterations.set(iterations.get() + it + 1);
                        b.copy_from_slice(&x);
                        return Ok(());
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
                Err(format!("conjugate gradients did not converge in {max_iter} iterations"))
            }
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
