//! Measurement models (MODEL.md §3): absolute (a fixed camera observes a quadrotor or a target)
//! and relative (quadrotor i observes quadrotor j or a target), with the quartic distance
//! noise R(d) = σ₀² (1 + k² d⁴) I₃.
//!
//! ```text
//! absolute: z = p_j + r                    relative: z = p_j − p_i + r
//! ```
//!
//! where target j's point is p_targ,j = (x_j, y_j, 0). Both models are linear in the state, so the
//! Jacobian H is constant and sparse: +E on the observed block and −I₃ on the observing
//! quadrotor's block (E = I₃ for a quadrotor, the 3×2 embedding of (x, y) for the target).

use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

use super::state::{Entity, Observer, Pair, StateLayout};

/// The distance-dependent noise model R(d) = σ₀² (1 + k² d⁴) I₃.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NoiseModel {
    /// Standard deviation at zero distance σ₀, metres.
    pub sigma0: f64,
    /// Quartic growth factor k, m⁻².
    pub k: f64,
}

impl NoiseModel {
    /// Per-axis variance r(d) = σ₀² (1 + k² d⁴).
    pub fn variance(&self, d: f64) -> f64 {
        self.sigma0 * self.sigma0 * (1.0 + self.k * self.k * d.powi(4))
    }
    /// dr/dd = 4 σ₀² k² d³.
    pub fn variance_derivative(&self, d: f64) -> f64 {
        4.0 * self.sigma0 * self.sigma0 * self.k * self.k * d.powi(3)
    }
    /// R(d) as a matrix.
    pub fn covariance(&self, d: f64) -> Matrix3<f64> {
        Matrix3::identity() * self.variance(d)
    }
}

/// The sparse, constant Jacobian H = ∂h/∂x of one pair's measurement.
///
/// Row r of H has +1 at column `observed + r` when r < `observed_dim`, and −1 at column
/// `observer + r` when the observer is a quadrotor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SparseJacobian {
    /// Offset of the observed block (a quadrotor position or the target position).
    pub observed: usize,
    /// 3 for a quadrotor, 2 for the target (its z is the constant 0).
    pub observed_dim: usize,
    /// Offset of the observing quadrotor's position, if the observer is a quadrotor.
    pub observer: Option<usize>,
}

impl SparseJacobian {
    /// Column `c` of Hᵀ as (column index, sign) entries for row `r` of H.
    #[inline]
    pub fn row_entries(&self, r: usize) -> impl Iterator<Item = (usize, f64)> {
        let obs = (r < self.observed_dim).then_some((self.observed + r, 1.0));
        let me = self.observer.map(|o| (o + r, -1.0));
        obs.into_iter().chain(me)
    }

    /// The dense 3 × dim matrix.
    pub fn dense(&self, dim: usize) -> DMatrix<f64> {
        let mut h = DMatrix::zeros(3, dim);
        for r in 0..3 {
            for (c, s) in self.row_entries(r) {
                h[(r, c)] += s;
            }
        }
        h
    }

    /// r I + H G for a dim × 3 matrix G (the first 3 columns of `g`), from the sparse entries:
    /// with G = Σ Hᵀ this is the innovation covariance S = H Σ Hᵀ + r I. (The sum starts from
    /// r I, the order the filter has always used, so its results stay the same to the bit.)
    pub fn innovation(&self, g: &DMatrix<f64>, r: f64) -> Matrix3<f64> {
        let mut out = Matrix3::identity() * r;
        for a in 0..3 {
            for (c, sg) in self.row_entries(a) {
                for b in 0..3 {
                    out[(a, b)] += sg * g[(c, b)];
                }
            }
        }
        out
    }

    /// G = Σ Hᵀ (dim × 3) written into `out` without allocating: column r of G is column
    /// `observed + r` of Σ (if r < `observed_dim`) minus column `observer + r`.
    pub fn cov_times_transpose(&self, cov: &DMatrix<f64>, out: &mut nalgebra::DMatrixViewMut<'_, f64>) {
        self.times_transpose(cov.nrows(), |i, c| cov[(i, c)], out);
    }

    /// A Hᵀ (`rows` × 3) into `out` for the matrix A whose entry (i, c) is `entry(i, c)`, read
    /// only in the columns H selects: column r is A's column `observed + r` (if r <
    /// `observed_dim`, else 0) minus column `observer + r`, in that order (so for A = Σ it is
    /// [`Self::cov_times_transpose`] to the bit; the filter's Joseph update passes the entries
    /// of X = Σ − K Gᵀ without forming X).
    pub fn times_transpose(
        &self,
        rows: usize,
        entry: impl Fn(usize, usize) -> f64,
        out: &mut nalgebra::DMatrixViewMut<'_, f64>,
    ) {
        for r in 0..3 {
            for i in 0..rows {
                let mut v = if r < self.observed_dim { entry(i, self.observed + r) } else { 0.0 };
                if let Some(o) = self.observer {
                    v -= entry(i, o + r);
                }
                out[(i, r)] = v;
            }
        }
    }
}

/// Measurement function h and its Jacobian for every pair of a scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct MeasurementModel {
    layout: StateLayout,
    cameras: Vec<Vector3<f64>>,
    /// The noise model shared by all cameras.
    pub noise: NoiseModel,
    /// What every camera measures (the paper's position fixes by default).
    pub sensor: super::SensorModel,
}

impl MeasurementModel {
    /// Model for `layout` with fixed cameras at `cameras`.
    pub fn new(layout: StateLayout, cameras: Vec<Vector3<f64>>, noise: NoiseModel) -> Self {
        Self { layout, cameras, noise, sensor: super::SensorModel::Position }
    }

    /// The model with cameras that measure as `sensor` does.
    pub fn with_sensor(mut self, sensor: super::SensorModel) -> Self {
        self.sensor = sensor;
        self
    }

    /// Δ = p_obs − c: the observed's position relative to the observing camera in state `x`
    /// (the argument of every sensor model, [`super::SensorModel`]).
    pub fn relative(&self, x: &DVector<f64>, pair: Pair) -> Vector3<f64> {
        self.layout.entity_point(x, pair.observed) - self.observer_position(x, pair.observer)
    }

    /// The state layout.
    pub fn layout(&self) -> &StateLayout {
        &self.layout
    }

    /// Positions of the fixed cameras.
    pub fn cameras(&self) -> &[Vector3<f64>] {
        &self.cameras
    }

    /// Position of the observing camera in the state `x`.
    pub fn observer_position(&self, x: &DVector<f64>, observer: Observer) -> Vector3<f64> {
        match observer {
            Observer::Camera(c) => self.cameras[c],
            Observer::Quadrotor(i) => self.layout.quad_position(x, i),
        }
    }

    /// h(x, 0) for `pair` (a pixel model's in its first two or three components).
    pub fn predict(&self, x: &DVector<f64>, pair: Pair) -> Vector3<f64> {
        if !self.sensor.is_position() {
            return self.sensor.predict(&self.relative(x, pair));
        }
        let o = self.layout.entity_point(x, pair.observed);
        match pair.observer {
            Observer::Camera(_) => o,
            Observer::Quadrotor(i) => o - self.layout.quad_position(x, i),
        }
    }

    /// The true distance observer → observed in state `x` (the argument of R(d)).
    pub fn distance(&self, x: &DVector<f64>, pair: Pair) -> f64 {
        (self.layout.entity_point(x, pair.observed) - self.observer_position(x, pair.observer)).norm()
    }

    /// H_pos = ∂Δ/∂x for `pair` (constant): the position model's Jacobian, and the factor of
    /// every model's, H = (∂g/∂Δ) H_pos.
    pub fn jacobian(&self, pair: Pair) -> SparseJacobian {
        let (observed, observed_dim) = match pair.observed {
            Entity::Quadrotor(j) => (self.layout.quadrotor(j), 3),
            Entity::Target(j) => (self.layout.target(j), 2),
        };
        let observer = pair.observer_quadrotor().map(|i| self.layout.quadrotor(i));
        SparseJacobian { observed, observed_dim, observer }
    }
}
