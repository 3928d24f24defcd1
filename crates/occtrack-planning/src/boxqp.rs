//! Dense box-constrained QP: minimise ½ xᵀ B x + qᵀ x subject to l ≤ x ≤ u, with B symmetric
//! positive definite.
//!
//! Projected Newton (Bertsekas, "Projected Newton methods for optimization problems with simple
//! constraints", SIAM J. Control Optim. 20(2), 1982, DOI 10.1137/0320018): at each iteration the
//! variables at a bound whose gradient pushes outward are fixed, a Newton step is taken on the
//! others (Cholesky of the free block), and a projected Armijo line search keeps the iterate in
//! the box. For a strictly convex QP it identifies the active set in a few iterations.
//!
//! Written here rather than taken from a crate because the SQP solves one of these tiny
//! (≤ 150 variables) problems per iteration, many per MPC step: an interior-point solver
//! (clarabel, ~0.7 ms for n = 30) costs more than the whole step budget, and the projection
//! onto a box is trivial. B is any [`QpHessian`]: a dense matrix (Cholesky of the free block,
//! nalgebra's or faer's by size) or the SQP's compact BFGS model (a Woodbury solve). It is
//! tested against clarabel.

use nalgebra::DVector;

pub use crate::hessian::QpHessian;

/// Outcome of a box-QP solve.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BoxQpStatus {
    /// The projected gradient vanished (to the tolerance) or no decrease was possible.
    Converged,
    /// The iteration limit was reached; the iterate is feasible and no worse than the start.
    IterationLimit,
    /// The free block of B was not positive definite (B is not PD): the iterate is the best
    /// feasible point found.
    NotPositiveDefinite,
}

/// Reusable workspace of the projected-Newton solver.
#[derive(Debug, Clone)]
pub struct BoxQp {
    free: Vec<usize>,
    grad: DVector<f64>,
    step: DVector<f64>,
    trial: DVector<f64>,
    bx: DVector<f64>,
    /// Maximum number of Newton iterations.
    pub max_iterations: usize,
    /// Tolerance on the infinity norm of the free gradient.
    pub tolerance: f64,
}

impl BoxQp {
    /// Workspace for problems of dimension `n`.
    pub fn new(n: usize) -> Self {
        Self {
            free: Vec::with_capacity(n),
            grad: DVector::zeros(n),
            step: DVector::zeros(n),
            trial: DVector::zeros(n),
            bx: DVector::zeros(n),
            max_iterations: 50,
            tolerance: 1e-12,
        }
    }

    fn value<M: QpHessian + ?Sized>(b: &M, q: &DVector<f64>, x: &DVector<f64>, bx: &mut DVector<f64>) -> f64 {
        b.mul(x, bx);
        0.5 * x.dot(bx) + q.dot(x)
    }

    /// Solves the QP from the start point `x` (projected onto the box first); the solution is
    /// written into `x`. Returns the status and the number of iterations.
    pub fn solve<M: QpHessian + ?Sized>(
        &mut self,
        b: &M,
        q: &DVector<f64>,
        lo: &DVector<f64>,
        hi: &DVector<f64>,
        x: &mut DVector<f64>,
    ) -> (BoxQpStatus, usize) {
        let n = q.len();
        debug_assert!(lo.len() == n && hi.len() == n && x.len() == n);
        if self.grad.len() != n {
            *self = Self { max_iterations: self.max_iterations, tolerance: self.tolerance, ..Self::new(n) };
        }
        for i in 0..n {
            x[i] = x[i].clamp(lo[i], hi[i]);
        }
        let scale = q.amax().max(b.magnitude()).max(1.0);
        let mut f = Self::value(b, q, x, &mut self.bx);
        for it in 0..self.max_iterations {
            // Gradient B x + q (bx holds B x from the last evaluation).
            self.grad.copy_from(&self.bx);
            self.grad += q;
            self.free.clear();
            let mut gmax: f64 = 0.0;
            for i in 0..n {
                let g = self.grad[i];
                let at_lo = x[i] <= lo[i] && g > 0.0;
                let at_hi = x[i] >= hi[i] && g < 0.0;
                if !(at_lo || at_hi) {
                    self.free.push(i);
                    gmax = gmax.max(g.abs());
                }
            }
            if self.free.is_empty() || gmax <= self.tolerance * scale {
                return (BoxQpStatus::Converged, it);
            }
            // Newton step on the free variables: B_ff d_f = −g_f.
            let m = self.free.len();
            let rhs = DVector::from_fn(m, |r, _| -self.grad[self.free[r]]);
            let Some(d) = b.solve_free(&self.free, &rhs) else {
                return (BoxQpStatus::NotPositiveDefinite, it);
            };
            self.step.fill(0.0);
            for (r, &i) in self.free.iter().enumerate() {
                self.step[i] = d[r];
            }
            // Projected Armijo search along the Newton direction.
            let mut alpha = 1.0;
            let mut moved = false;
            for _ in 0..40 {
                for i in 0..n {
                    self.trial[i] = (x[i] + alpha * self.step[i]).clamp(lo[i], hi[i]);
                }
                let model_decrease = self.grad.dot(&self.trial) - self.grad.dot(x);
                let ft = Self::value(b, q, &self.trial, &mut self.bx);
                if ft <= f + 1e-4 * model_decrease {
                    if ft < f {
                        x.copy_from(&self.trial);
                        f = ft;
                        moved = true;
                    }
                    break;
                }
                alpha *= 0.5;
            }
            // Keep B x consistent with the iterate for the next gradient.
            Self::value(b, q, x, &mut self.bx);
            if !moved {
                return (BoxQpStatus::Converged, it + 1);
            }
        }
        (BoxQpStatus::IterationLimit, self.max_iterations)
    }
}
