//! Motion models (MODEL.md §2): quadrotors integrate their velocity command, the target follows a
//! constant-velocity model driven by white-noise acceleration.
//!
//! With x = [p_1, …, p_n, x, y, vx, vy], control u = [u_1, …, u_n] and noise
//! w = [q_1, …, q_n, a_x, a_y]:
//!
//! ```text
//! p_i⁺ = p_i + u_i Δt + q_i                q_i ~ N(0, (σ_v Δt)² I₃)
//! (x, y)⁺ = (x, y) + (vx, vy) Δt + a Δt²/2   a ~ N(0, σ_a² I₂)
//! (vx, vy)⁺ = (vx, vy) + a Δt
//! ```
//!
//! The model is linear, so A = ∂f/∂x, B = ∂f/∂u and V = ∂f/∂w are constant; the structured
//! in-place products below are what the filter and the planner use, the dense matrices are
//! there for tests and for users who want them.

use nalgebra::{DMatrix, DVector, Vector3};

use super::state::{QUAD_DIM, StateLayout};

/// Motion model of the joint state.
#[derive(Debug, Clone, PartialEq)]
pub struct Dynamics {
    layout: StateLayout,
    /// Time step Δt, seconds.
    pub dt: f64,
    /// Quadrotor motion noise σ_v, m/s.
    pub sigma_v: f64,
    /// Target acceleration noise σ_a, m/s².
    pub sigma_a: f64,
}

impl Dynamics {
    /// Model for `layout` with the given time step and noise levels.
    pub fn new(layout: StateLayout, dt: f64, sigma_v: f64, sigma_a: f64) -> Self {
        Self { layout, dt, sigma_v, sigma_a }
    }

    /// The state layout.
    pub fn layout(&self) -> StateLayout {
        self.layout
    }

    /// Dimension of the noise vector w = [q_1, …, q_n, a_x, a_y].
    pub fn noise_dim(&self) -> usize {
        QUAD_DIM * self.layout.quadrotors() + 2
    }

    /// f(x, u, w): the next state. `noise` is w (length [`Self::noise_dim`]) or `None` for w = 0.
    pub fn step(&self, x: &DVector<f64>, controls: &[Vector3<f64>], noise: Option<&DVector<f64>>) -> DVector<f64> {
        let mut next = x.clone();
        self.predict_mean_in_place(&mut next, controls);
        if let Some(w) = noise {
            next += self.noise_jacobian() * w;
        }
        next
    }

    /// x ← f(x, u, 0), without allocating.
    pub fn predict_mean_in_place(&self, x: &mut DVector<f64>, controls: &[Vector3<f64>]) {
        debug_assert_eq!(controls.len(), self.layout.quadrotors());
        for (i, u) in controls.iter().enumerate() {
            let o = self.layout.quadrotor(i);
            for a in 0..3 {
                x[o + a] += u[a] * self.dt;
            }
        }
        let t = self.layout.target();
        x[t] += x[t + 2] * self.dt;
        x[t + 1] += x[t + 3] * self.dt;
    }

    /// A = ∂f/∂x (dense).
    pub fn state_jacobian(&self) -> DMatrix<f64> {
        let n = self.layout.dim();
        let mut a = DMatrix::identity(n, n);
        let t = self.layout.target();
        a[(t, t + 2)] = self.dt;
        a[(t + 1, t + 3)] = self.dt;
        a
    }

    /// B = ∂f/∂u (dense, dim × 3n).
    pub fn control_jacobian(&self) -> DMatrix<f64> {
        let n = self.layout.quadrotors();
        let mut b = DMatrix::zeros(self.layout.dim(), QUAD_DIM * n);
        for r in 0..QUAD_DIM * n {
            b[(r, r)] = self.dt;
        }
        b
    }

    /// V = ∂f/∂w (dense, dim × noise_dim).
    pub fn noise_jacobian(&self) -> DMatrix<f64> {
        let n = self.layout.quadrotors();
        let mut v = DMatrix::zeros(self.layout.dim(), self.noise_dim());
        for r in 0..QUAD_DIM * n {
            v[(r, r)] = 1.0;
        }
        let t = self.layout.target();
        let c = QUAD_DIM * n;
        let dt = self.dt;
        v[(t, c)] = 0.5 * dt * dt;
        v[(t + 1, c + 1)] = 0.5 * dt * dt;
        v[(t + 2, c)] = dt;
        v[(t + 3, c + 1)] = dt;
        v
    }

    /// Covariance of w: diag((σ_v Δt)² I₃ⁿ, σ_a² I₂).
    pub fn noise_covariance(&self) -> DMatrix<f64> {
        let n = self.layout.quadrotors();
        let qv = (self.sigma_v * self.dt).powi(2);
        let qa = self.sigma_a.powi(2);
        let d = DVector::from_fn(self.noise_dim(), |r, _| if r < QUAD_DIM * n { qv } else { qa });
        DMatrix::from_diagonal(&d)
    }

    /// V Q Vᵀ (dense).
    pub fn process_noise(&self) -> DMatrix<f64> {
        let v = self.noise_jacobian();
        &v * self.noise_covariance() * v.transpose()
    }

    /// Σ ← A Σ Aᵀ + V Q Vᵀ in place, using the structure of A (identity except for the two
    /// position–velocity couplings of the target) and of V Q Vᵀ (block diagonal).
    pub fn predict_covariance_in_place(&self, cov: &mut DMatrix<f64>) {
        let t = self.layout.target();
        let dt = self.dt;
        // Σ ← A Σ: row x += dt·row vx, row y += dt·row vy.
        for (r, rv) in [(t, t + 2), (t + 1, t + 3)] {
            for c in 0..cov.ncols() {
                let v = cov[(rv, c)];
                cov[(r, c)] += dt * v;
            }
        }
        // Σ ← Σ Aᵀ: col x += dt·col vx, col y += dt·col vy.
        for (c, cv) in [(t, t + 2), (t + 1, t + 3)] {
            for r in 0..cov.nrows() {
                let v = cov[(r, cv)];
                cov[(r, c)] += dt * v;
            }
        }
        let qv = (self.sigma_v * dt).powi(2);
        for r in 0..t {
            cov[(r, r)] += qv;
        }
        let qa = self.sigma_a.powi(2);
        let (p, pv, v) = (0.25 * dt.powi(4) * qa, 0.5 * dt.powi(3) * qa, dt * dt * qa);
        for a in 0..2 {
            cov[(t + a, t + a)] += p;
            cov[(t + a, t + 2 + a)] += pv;
            cov[(t + 2 + a, t + a)] += pv;
            cov[(t + 2 + a, t + 2 + a)] += v;
        }
    }

    /// L ← Aᵀ L for the columns of `l` (the low-rank adjoint: Λ = L S Lᵀ ↦ Aᵀ Λ A).
    pub fn adjoint_columns_in_place(&self, l: &mut DMatrix<f64>) {
        let t = self.layout.target();
        let dt = self.dt;
        // Row vx += dt·row x, row vy += dt·row y (Aᵀ has dt at (vx, x) and (vy, y)).
        for (rv, r) in [(t + 2, t), (t + 3, t + 1)] {
            for c in 0..l.ncols() {
                let v = l[(r, c)];
                l[(rv, c)] += dt * v;
            }
        }
    }

    /// Λ ← Aᵀ Λ A in place: the adjoint of the covariance prediction (the additive noise term
    /// does not depend on Σ).
    pub fn adjoint_covariance_in_place(&self, lambda: &mut DMatrix<f64>) {
        let t = self.layout.target();
        let dt = self.dt;
        // Λ ← Λ A: col vx += dt·col x, col vy += dt·col y.
        for (cv, c) in [(t + 2, t), (t + 3, t + 1)] {
            for r in 0..lambda.nrows() {
                let v = lambda[(r, c)];
                lambda[(r, cv)] += dt * v;
            }
        }
        // Λ ← Aᵀ Λ.
        self.adjoint_columns_in_place(lambda);
    }
}
