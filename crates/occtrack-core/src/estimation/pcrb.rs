//! The posterior Cramér–Rao bound of an executed trajectory (MODEL.md §11.8).
//!
//! For the joint state x_k with Gaussian prior N(x̂₀, P₀), the linear motion model of MODEL.md
//! §2 and the measurements of §3, the Fisher information J_k of x_k obeys (Tichavský,
//! Muravchik and Nehorai, "Posterior Cramér–Rao bounds for discrete-time nonlinear filtering",
//! IEEE Trans. Signal Process. 46(5), 1998, DOI 10.1109/78.668800, Eq. 21 for additive
//! Gaussian process noise):
//!
//! ```text
//! J_{k+1} = (A J_k⁻¹ Aᵀ + Q)⁻¹ + Σ_m F_m(x_{k+1})
//! F_m(x)  = Hᵀ H / r(d) + (3/2) (r'(d) / r(d))² ∇d ∇dᵀ
//! ```
//!
//! F_m is the Fisher information of one measurement z = h(x) + v, v ~ N(0, r(d) I₃), whose
//! noise depends on the state through the distance d (the second term is
//! ½ tr(R⁻¹ ∂R R⁻¹ ∂R) of a Gaussian with a state-dependent covariance; the EKF does not use
//! that information, so its error cannot reach the bound exactly). Conditioning on the executed
//! trajectory, the sum runs over the measurements that arrived, with d the true distance: the
//! bound of that run (a conditional PCRB, as sensor management evaluates it along a
//! trajectory). The recursion is carried in covariance form, P = J⁻¹: the prediction is the
//! filter's, each measurement a rank-3 update with R = r(d)·I₃ at the true distance followed
//! by a rank-1 update for the distance term, so the cost is the filter's.
//!
//! Every unbiased estimator then has E[(x̂ − x)(x̂ − x)ᵀ] ⪰ P_k, and the target position's mean
//! squared error is at least tr(P_k) over its 2 × 2 block.

use nalgebra::{DMatrix, DVector, Matrix3};

use super::ekf::symmetrize;
use crate::error::EstimationError;
use crate::model::{Entity, JointModel, Observer, Pair};

/// The bound P_k = J_k⁻¹ of one episode, advanced step by step along the true states.
#[derive(Debug, Clone)]
pub struct PosteriorCrb {
    model: JointModel,
    cov: DMatrix<f64>,
    g: DMatrix<f64>,
    k: DMatrix<f64>,
    grad: DVector<f64>,
    pgrad: DVector<f64>,
}

impl PosteriorCrb {
    /// The bound at step 0: the prior covariance P₀.
    pub fn new(model: JointModel, prior: &DMatrix<f64>) -> Self {
        let dim = model.layout.dim();
        assert_eq!(prior.nrows(), dim, "prior of the joint state");
        Self {
            model,
            cov: prior.clone(),
            g: DMatrix::zeros(dim, 3),
            k: DMatrix::zeros(dim, 3),
            grad: DVector::zeros(dim),
            pgrad: DVector::zeros(dim),
        }
    }

    /// P_k.
    pub fn bound(&self) -> &DMatrix<f64> {
        &self.cov
    }

    /// tr of target `j`'s position block of P_k: a lower bound on the mean squared error of
    /// any unbiased estimate of that target's position, m².
    pub fn target_position_bound(&self, j: usize) -> f64 {
        let t = self.model.layout.target(j);
        self.cov[(t, t)] + self.cov[(t + 1, t + 1)]
    }

    /// P ← A P Aᵀ + Q (controls only move the mean, which the bound does not need).
    pub fn predict(&mut self) {
        self.model.dynamics.predict_covariance_in_place(&mut self.cov);
        symmetrize(&mut self.cov);
    }

    /// Adds the Fisher information of a measurement of `pair` taken at the true state `truth`
    /// (the joint state's layout; only the positions are read).
    ///
    /// # Errors
    /// A non-finite state, or an innovation matrix that is not positive definite.
    pub fn update(&mut self, truth: &DVector<f64>, pair: Pair) -> Result<(), EstimationError> {
        if !truth.iter().all(|v| v.is_finite()) {
            return Err(EstimationError::NotFinite { what: format!("the true state of {pair}") });
        }
        let mm = &self.model.measurement;
        let layout = &self.model.layout;
        let rel = layout.entity_point(truth, pair.observed) - mm.observer_position(truth, pair.observer);
        let dim = self.cov.nrows();
        let h = mm.jacobian(pair);
        h.cov_times_transpose(&self.cov, &mut self.g.view_mut((0, 0), (dim, 3)));
        let not_pd = || EstimationError::NotPositiveDefinite { stage: format!("bound update of {pair}") };
        if let Some((info, _)) = mm.sensor.information(&rel, &mm.noise) {
            // A pixel model's information H_posᵀ A H_pos (A of rank 2 without depth):
            // P ← P − G (I + A C)⁻¹ A Gᵀ, C = H_pos G, valid for a singular A.
            let c = h.innovation(&self.g, 0.0);
            let s = (Matrix3::identity() + info * c).try_inverse().ok_or_else(not_pd)? * info;
            self.k.gemm(1.0, &self.g, &s, 0.0);
        } else {
            // The mean's information Hᵀ H / r: P ← P − G (H G + r I)⁻¹ Gᵀ, G = P Hᵀ.
            let r = mm.noise.variance(rel.norm());
            let s_inv = h.innovation(&self.g, r).cholesky().ok_or_else(not_pd)?.inverse();
            self.k.gemm(1.0, &self.g, &s_inv, 0.0);
        }
        for a in 0..3 {
            self.cov.ger(-1.0, &self.k.column(a), &self.g.column(a), 1.0);
        }
        // The noise's information c ∇q ∇qᵀ ((3/2)(r'/r)² ∇d ∇dᵀ for the position model), by
        // Sherman–Morrison.
        if let Some((c, u)) = mm.sensor.noise_information(&rel, &mm.noise) {
            self.grad.fill(0.0);
            match pair.observed {
                Entity::Quadrotor(j) => self.grad.fixed_rows_mut::<3>(layout.quadrotor(j)).copy_from(&u),
                Entity::Target(j) => self.grad.fixed_rows_mut::<2>(layout.target(j)).copy_from(&u.xy()),
            }
            if let Observer::Quadrotor(i) = pair.observer {
                let o = layout.quadrotor(i);
                for a in 0..3 {
                    self.grad[o + a] -= u[a];
                }
            }
            self.pgrad.gemv(1.0, &self.cov, &self.grad, 0.0);
            let q = self.grad.dot(&self.pgrad);
            self.cov.ger(-c / (1.0 + c * q), &self.pgrad, &self.pgrad, 1.0);
        }
        symmetrize(&mut self.cov);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimation::{Belief, JointEkf, Measurement};
    use crate::settings::Scenario;
    use nalgebra::{Vector2, Vector3};

    fn setup() -> (Scenario, JointModel, DVector<f64>, Belief) {
        let s = Scenario::default();
        let quads = [Vector3::new(0.1, 0.0, 1.0), Vector3::new(-0.2, 0.1, 2.0)];
        let b = Belief::initial(&s, &quads, Vector2::new(0.05, -0.02), Vector2::new(0.3, 0.0));
        let model = JointModel::new(&s, 2);
        (s, model, b.mean.clone(), b)
    }

    #[test]
    fn without_the_noise_term_the_bound_is_the_filter_covariance_at_the_truth() {
        // With k = 0 the noise does not depend on the distance: the bound's recursion is the
        // Kalman filter's covariance with R at the true state, which the EKF computes when its
        // estimate is the truth (its R is evaluated at the estimate).
        let (mut s, _, truth, belief) = setup();
        s.sensor.noise_k = 0.0;
        let model = JointModel::new(&s, 2);
        let mut ekf = JointEkf::new(model.clone());
        let mut b = belief.clone();
        let mut crb = PosteriorCrb::new(model, &belief.cov);
        let pairs = [
            Pair { observer: Observer::Camera(0), observed: Entity::Quadrotor(0) },
            Pair { observer: Observer::Quadrotor(0), observed: Entity::Target(0) },
            Pair { observer: Observer::Quadrotor(1), observed: Entity::Quadrotor(0) },
        ];
        for _ in 0..5 {
            crb.predict();
            ekf.predict(&mut b, &[Vector3::zeros(); 2]).unwrap();
            b.mean.copy_from(&truth);
            for &pair in &pairs {
                let z = ekf.model().measurement.predict(&truth, pair);
                ekf.update(&mut b, &Measurement { pair, z }, 1.0).unwrap();
                crb.update(&truth, pair).unwrap();
            }
            let diff = (&b.cov - crb.bound()).amax();
            assert!(diff <= 1e-12 * b.cov.amax(), "difference {diff}");
        }
    }

    #[test]
    fn the_noise_term_adds_information_along_the_line_of_sight() {
        // With the quartic noise the distance itself is informative: the bound is below the
        // filter's covariance (in the Loewner order) and equals the inverse of the information
        // built densely (J₀ + Hᵀ H / r + c ∇d ∇dᵀ).
        let (_, model, truth, belief) = setup();
        let mut crb = PosteriorCrb::new(model.clone(), &belief.cov);
        let pair = Pair { observer: Observer::Quadrotor(0), observed: Entity::Target(0) };
        crb.update(&truth, pair).unwrap();
        let dim = truth.len();
        let mm = &model.measurement;
        let rel = model.layout.entity_point(&truth, pair.observed) - mm.observer_position(&truth, pair.observer);
        let d = rel.norm();
        let r = mm.noise.variance(d);
        let h = mm.jacobian(pair).dense(dim);
        let mut grad = DVector::zeros(dim);
        let t = model.layout.target(0);
        grad[t] = rel.x / d;
        grad[t + 1] = rel.y / d;
        for a in 0..3 {
            grad[model.layout.quadrotor(0) + a] = -rel[a] / d;
        }
        let c = 1.5 * (mm.noise.variance_derivative(d) / r).powi(2);
        let info = belief.cov.clone().try_inverse().unwrap() + h.transpose() * &h / r + &grad * grad.transpose() * c;
        let expected = info.try_inverse().unwrap();
        assert!((&expected - crb.bound()).amax() <= 1e-10 * expected.amax());
        // Without the distance term: the plain Kalman covariance, larger along ∇d.
        let plain = (belief.cov.clone().try_inverse().unwrap() + h.transpose() * &h / r).try_inverse().unwrap();
        let gap = &plain - crb.bound();
        assert!(gap.symmetric_eigenvalues().min() >= -1e-15, "the bound must not exceed the plain covariance");
        assert!(grad.dot(&(&gap * &grad)) > 0.0);
    }

    #[test]
    fn pixel_cameras_add_their_fisher_information() {
        // A pixel-depth camera's Fisher information, built densely and independently: H by
        // central differences of h, R⁻¹ on the model's rows, and the depth noise's own
        // information ½ (r'(d)/r(d))² ∇d ∇dᵀ with r' by central differences (MODEL.md §3.1).
        // Bearing only, the same without the depth row and term.
        for kind in [crate::settings::SensorKind::Pixel, crate::settings::SensorKind::PixelDepth] {
            let (mut s, _, truth, belief) = setup();
            s.sensor.model = kind;
            let s = s.validated().unwrap();
            let model = JointModel::new(&s, 2);
            let mm = &model.measurement;
            let pair = Pair { observer: Observer::Quadrotor(1), observed: Entity::Target(0) };
            let mut crb = PosteriorCrb::new(model.clone(), &belief.cov);
            crb.update(&truth, pair).unwrap();
            let dim = truth.len();
            let rows = mm.sensor.dim();
            let eps = 1e-6;
            let h = DMatrix::from_fn(rows, dim, |r, c| {
                let (mut up, mut dn) = (truth.clone(), truth.clone());
                up[c] += eps;
                dn[c] -= eps;
                (mm.predict(&up, pair)[r] - mm.predict(&dn, pair)[r]) / (2.0 * eps)
            });
            let rel = mm.relative(&truth, pair);
            let noise = mm.sensor.noise(&rel, &mm.noise);
            let r_inv = DMatrix::from_fn(rows, rows, |a, c| if a == c { 1.0 / noise[(a, a)] } else { 0.0 });
            let mut info = belief.cov.clone().try_inverse().unwrap() + h.transpose() * r_inv * &h;
            if rows == 3 {
                let d = -rel.z;
                let dr = (mm.noise.variance(d + eps) - mm.noise.variance(d - eps)) / (2.0 * eps);
                let grad = h.row(2).transpose();
                info += &grad * grad.transpose() * (0.5 * (dr / mm.noise.variance(d)).powi(2));
            }
            let expected = info.try_inverse().unwrap();
            let diff = (&expected - crb.bound()).amax();
            assert!(diff <= 1e-7 * expected.amax(), "{kind:?}: difference {diff}");
            assert!((&belief.cov - crb.bound()).amax() > 1e-4 * belief.cov.amax(), "{kind:?}: the bound must move");
        }
    }
}
