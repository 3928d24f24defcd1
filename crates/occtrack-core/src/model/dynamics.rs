//! Motion models (MODEL.md §2): quadrotors integrate their velocity command, each target
//! block follows its own linear-Gaussian model ([`super::motion`]; the paper's is constant
//! velocity driven by white-noise acceleration).
//!
//! With x = [p_1, …, p_n, x_targ,0, …], control u = [u_1, …, u_n] and noise
//! w = [q_1, …, q_n, w_targ,0, …]:
//!
//! ```text
//! p_i⁺ = p_i + u_i Δt + q_i                q_i ~ N(0, (σ_v Δt)² I₃)
//! x_targ,j⁺ = F_j x_targ,j + G_j w_j       w_j ~ N(0, W_j)
//! ```
//!
//! (for the constant-velocity target, (x, y)⁺ = (x, y) + (vx, vy) Δt + a Δt²/2 and
//! (vx, vy)⁺ = (vx, vy) + a Δt with a ~ N(0, σ_a² I₂)). The model is linear, so A = ∂f/∂x
//! (block diagonal: I on the quadrotors, F_j on the targets), B = ∂f/∂u and V = ∂f/∂w are
//! constant; the structured in-place products below are what the filter and the planner use,
//! the dense matrices are there for tests and for users who want them. The in-place products
//! rely on every F_j being upper triangular ([`super::motion`]): rows and columns are then
//! rewritten in an order in which each reads only entries not yet rewritten, with no scratch.

use nalgebra::{DMatrix, DVector, Vector3};

use super::motion::{DiscreteMotion, TargetMotion};
use super::state::{QUAD_DIM, StateLayout};

/// One row a of an upper-triangular matrix with anything off its unit diagonal: the row index,
/// its diagonal entry and its other nonzero entries (column, value).
#[derive(Debug, Clone, PartialEq)]
struct SparseRow {
    index: usize,
    diagonal: f64,
    off: Vec<(usize, f64)>,
}

/// One target block, discretised: its offset in the joint state and the nonzero structure of
/// its transition and noise.
#[derive(Debug, Clone, PartialEq)]
struct MotionBlock {
    offset: usize,
    model: TargetMotion,
    discrete: DiscreteMotion,
    /// The rows a of F with anything off its unit diagonal, ascending (off: F_ak ≠ 0, k > a).
    rows: Vec<SparseRow>,
    /// The columns a of F with anything off its unit diagonal, descending (off: F_ka ≠ 0,
    /// k < a): the rows of Fᵀ.
    cols: Vec<SparseRow>,
    /// The nonzero entries (r, c, Q_rc) of Q.
    noise: Vec<(usize, usize, f64)>,
}

impl MotionBlock {
    fn new(offset: usize, model: TargetMotion, dt: f64) -> Self {
        let discrete = model.discretize(dt);
        let f = &discrete.transition;
        let d = f.nrows();
        let rows = (0..d)
            .filter_map(|a| {
                let off: Vec<_> = (a + 1..d).filter(|&k| f[(a, k)] != 0.0).map(|k| (k, f[(a, k)])).collect();
                (!off.is_empty() || f[(a, a)] != 1.0).then_some(SparseRow { index: a, diagonal: f[(a, a)], off })
            })
            .collect();
        let cols = (0..d)
            .rev()
            .filter_map(|a| {
                let off: Vec<_> = (0..a).filter(|&k| f[(k, a)] != 0.0).map(|k| (k, f[(k, a)])).collect();
                (!off.is_empty() || f[(a, a)] != 1.0).then_some(SparseRow { index: a, diagonal: f[(a, a)], off })
            })
            .collect();
        let q = &discrete.process_noise;
        let noise = (0..d)
            .flat_map(|r| (0..d).map(move |c| (r, c)))
            .filter(|&(r, c)| q[(r, c)] != 0.0)
            .map(|(r, c)| (r, c, q[(r, c)]))
            .collect();
        Self { offset, model, discrete, rows, cols, noise }
    }

    /// y_a ← F_aa y_a + Σ_k F_ak y_k for the rows a of `entries` in their order, with y_k at
    /// `data[index(k)]`. `self.rows` (ascending) applies F, `self.cols` (descending) Fᵀ: with
    /// F upper triangular, each row reads only entries not yet rewritten.
    #[inline]
    fn apply(entries: &[SparseRow], data: &mut [f64], index: impl Fn(usize) -> usize) {
        for row in entries {
            let ia = index(row.index);
            let mut v = if row.diagonal == 1.0 { data[ia] } else { row.diagonal * data[ia] };
            for &(k, f) in &row.off {
                v += f * data[index(k)];
            }
            data[ia] = v;
        }
    }
}

/// Motion model of the joint state.
#[derive(Debug, Clone, PartialEq)]
pub struct Dynamics {
    layout: StateLayout,
    /// Time step Δt, seconds.
    pub dt: f64,
    /// Quadrotor motion noise σ_v, m/s.
    pub sigma_v: f64,
    blocks: Vec<MotionBlock>,
}

impl Dynamics {
    /// Model of `n_quadrotors` quadrotors and one target block per entry of `targets`, with
    /// the given time step and quadrotor noise.
    pub fn new(n_quadrotors: usize, dt: f64, sigma_v: f64, targets: &[TargetMotion]) -> Self {
        let dims: Vec<usize> = targets.iter().map(TargetMotion::dim).collect();
        let layout = StateLayout::with_targets(n_quadrotors, &dims);
        let blocks = targets.iter().enumerate().map(|(j, m)| MotionBlock::new(layout.target(j), *m, dt)).collect();
        Self { layout, dt, sigma_v, blocks }
    }

    /// The paper's model: `n_quadrotors` quadrotors and one constant-velocity target with
    /// acceleration noise `sigma_a`.
    pub fn constant_velocity(n_quadrotors: usize, dt: f64, sigma_v: f64, sigma_a: f64) -> Self {
        Self::new(n_quadrotors, dt, sigma_v, &[TargetMotion::ConstantVelocity { sigma_a }])
    }

    /// The model over an interval of `tau` seconds instead of Δt (a capture between two ticks,
    /// MODEL.md §3.2): each target block discretised over τ, the quadrotors' velocity applied for
    /// τ, and their position noise a random walk, (σ_v Δt)²·τ/Δt per axis, so that the noise of
    /// intervals that add up to Δt adds up to one step's. `over(Δt)` is this model.
    pub fn over(&self, tau: f64) -> Self {
        if tau == self.dt {
            return self.clone();
        }
        let motions: Vec<TargetMotion> = self.blocks.iter().map(|b| b.model).collect();
        Self::new(self.layout.quadrotors(), tau, self.sigma_v * (self.dt / tau).sqrt(), &motions)
    }

    /// The state layout.
    pub fn layout(&self) -> &StateLayout {
        &self.layout
    }

    /// The motion model of target `j`.
    pub fn target_motion(&self, j: usize) -> TargetMotion {
        self.blocks[j].model
    }

    /// Target `j`'s motion discretised at Δt (F_j, G_j, W_j, Q_j).
    pub fn target_discrete(&self, j: usize) -> &DiscreteMotion {
        &self.blocks[j].discrete
    }

    /// Dimension of the noise vector w = [q_1, …, q_n, w_targ,0, …].
    pub fn noise_dim(&self) -> usize {
        QUAD_DIM * self.layout.quadrotors() + self.blocks.iter().map(|b| b.model.noise_dim()).sum::<usize>()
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
        for b in &self.blocks {
            MotionBlock::apply(&b.rows, x.as_mut_slice(), |k| b.offset + k);
        }
    }

    /// A = ∂f/∂x (dense).
    pub fn state_jacobian(&self) -> DMatrix<f64> {
        let n = self.layout.dim();
        let mut a = DMatrix::identity(n, n);
        for b in &self.blocks {
            let d = b.model.dim();
            a.view_mut((b.offset, b.offset), (d, d)).copy_from(&b.discrete.transition);
        }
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
        let mut c = QUAD_DIM * n;
        for b in &self.blocks {
            let g = &b.discrete.noise_input;
            v.view_mut((b.offset, c), g.shape()).copy_from(g);
            c += g.ncols();
        }
        v
    }

    /// Covariance of w: diag((σ_v Δt)² I₃ⁿ, W_0, W_1, …).
    pub fn noise_covariance(&self) -> DMatrix<f64> {
        let n = self.layout.quadrotors();
        let qv = (self.sigma_v * self.dt).powi(2);
        let mut w = DMatrix::zeros(self.noise_dim(), self.noise_dim());
        for r in 0..QUAD_DIM * n {
            w[(r, r)] = qv;
        }
        let mut c = QUAD_DIM * n;
        for b in &self.blocks {
            let wj = &b.discrete.noise_covariance;
            w.view_mut((c, c), wj.shape()).copy_from(wj);
            c += wj.ncols();
        }
        w
    }

    /// V Q Vᵀ (dense).
    pub fn process_noise(&self) -> DMatrix<f64> {
        let v = self.noise_jacobian();
        &v * self.noise_covariance() * v.transpose()
    }

    /// Σ ← A Σ Aᵀ + V Q Vᵀ in place, using the structure of A (identity except for the target
    /// blocks' transitions) and of V Q Vᵀ (block diagonal).
    pub fn predict_covariance_in_place(&self, cov: &mut DMatrix<f64>) {
        self.transition_covariance_in_place(cov);
        let qv = (self.sigma_v * self.dt).powi(2);
        for r in 0..QUAD_DIM * self.layout.quadrotors() {
            cov[(r, r)] += qv;
        }
        for b in &self.blocks {
            for &(r, c, q) in &b.noise {
                cov[(b.offset + r, b.offset + c)] += q;
            }
        }
    }

    /// Σ ← A Σ Aᵀ in place (the prediction without its noise).
    pub fn transition_covariance_in_place(&self, cov: &mut DMatrix<f64>) {
        let nr = cov.nrows();
        let data = cov.as_mut_slice();
        for b in &self.blocks {
            let t = b.offset;
            // Σ ← A Σ: the block's rows become F times them, column by column.
            for c in 0..nr {
                MotionBlock::apply(&b.rows, data, |k| c * nr + t + k);
            }
            // Σ ← Σ Aᵀ: the block's columns become them times Fᵀ, row by row.
            for r in 0..nr {
                MotionBlock::apply(&b.rows, data, |k| (t + k) * nr + r);
            }
        }
    }

    /// L ← Aᵀ L for the columns of `l` (the low-rank adjoint: Λ = L S Lᵀ ↦ Aᵀ Λ A).
    pub fn adjoint_columns_in_place(&self, l: &mut DMatrix<f64>) {
        let (nr, nc) = l.shape();
        let data = l.as_mut_slice();
        for b in &self.blocks {
            let t = b.offset;
            // The block's rows become Fᵀ times them.
            for c in 0..nc {
                MotionBlock::apply(&b.cols, data, |k| c * nr + t + k);
            }
        }
    }

    /// Λ ← Aᵀ Λ A in place: the adjoint of the covariance prediction (the additive noise term
    /// does not depend on Σ).
    pub fn adjoint_covariance_in_place(&self, lambda: &mut DMatrix<f64>) {
        let nr = lambda.nrows();
        let data = lambda.as_mut_slice();
        for b in &self.blocks {
            let t = b.offset;
            // Λ ← Λ A: the block's columns become them times F (row r of Λ A is Fᵀ applied
            // to row r's block entries).
            for r in 0..nr {
                MotionBlock::apply(&b.cols, data, |k| (t + k) * nr + r);
            }
        }
        // Λ ← Aᵀ Λ.
        self.adjoint_columns_in_place(lambda);
    }
}
