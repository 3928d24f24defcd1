//! Target motion models (MODEL.md §2): each target block of the joint state follows its own
//! linear-Gaussian model x⁺ = F x + w, w ~ N(0, Q), with F and Q fixed by the model and Δt.
//!
//! Two models, both with the block's planar position first, then its velocity:
//!
//! - **Constant velocity** (the paper's), block [x, y, vx, vy], driven by an acceleration a that
//!   is white and constant over each step (the *discrete* white-noise acceleration model):
//!   ```text
//!   F = [I  Δt·I]     G = [Δt²/2·I]     Q = G σ_a² Gᵀ
//!       [0    I ]         [  Δt·I ]
//!   ```
//! - **Singer** (R. A. Singer, "Estimating optimal tracking filter performance for manned
//!   maneuvering targets", IEEE T-AES 6(4), 1970), block [x, y, vx, vy, ax, ay]: the
//!   acceleration is a first-order Gauss–Markov process with correlation time τ and stationary
//!   standard deviation σ_a, per axis
//!   ```text
//!   ṗ = v,   v̇ = a,   ȧ = −a/τ + w,   w white with spectral density q_c = 2σ_a²/τ
//!   ```
//!   discretised exactly: with A the continuous system matrix and L = [0 0 I]ᵀ, Van Loan's
//!   construction (C. F. Van Loan, "Computing integrals involving the matrix exponential",
//!   IEEE T-AC 23(3), 1978)
//!   ```text
//!   exp([−A  L q_c Lᵀ] Δt) = [·  E₁₂]      F = E₂₂ᵀ,   Q = F E₁₂
//!       [ 0     Aᵀ  ]      [0  E₂₂]
//!   ```
//!   which stays accurate for every τ (the closed forms, Bar-Shalom, Li and Kirubarajan,
//!   *Estimation with Applications to Tracking and Navigation*, §8.2.3, cancel badly for
//!   Δt ≪ τ; the tests check the two against each other where both are accurate). τ → ∞ gives
//!   a white-noise jerk model, τ → 0 a constant-velocity model with white acceleration.
//!
//! Both transitions are upper triangular (a position moves with its velocity, a velocity with
//! its acceleration), which is what lets [`super::Dynamics`] apply them to the joint covariance
//! in place.

use nalgebra::DMatrix;

use super::state::TARGET_DIM;

/// The motion model of one target block.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TargetMotion {
    /// Constant velocity with white acceleration of standard deviation `sigma_a` (m/s²), held
    /// over each step; block [x, y, vx, vy].
    ConstantVelocity {
        /// σ_a, m/s².
        sigma_a: f64,
    },
    /// Singer's correlated acceleration: stationary standard deviation `sigma_a` (m/s²),
    /// correlation time `correlation_time` τ (s); block [x, y, vx, vy, ax, ay].
    Singer {
        /// σ_a, m/s².
        sigma_a: f64,
        /// τ, seconds.
        correlation_time: f64,
    },
}

/// A motion model discretised at one time step: x⁺ = F x + G w with w ~ N(0, W), so that the
/// process noise is Q = G W Gᵀ.
#[derive(Debug, Clone, PartialEq)]
pub struct DiscreteMotion {
    /// Transition F (d × d, upper triangular).
    pub transition: DMatrix<f64>,
    /// Noise input G (d × r).
    pub noise_input: DMatrix<f64>,
    /// Noise covariance W (r × r).
    pub noise_covariance: DMatrix<f64>,
    /// Process noise Q = G W Gᵀ (d × d), entry by entry as the filter adds it.
    pub process_noise: DMatrix<f64>,
}

impl TargetMotion {
    /// Dimension d of the block (4 or 6).
    pub fn dim(&self) -> usize {
        match self {
            TargetMotion::ConstantVelocity { .. } => TARGET_DIM,
            TargetMotion::Singer { .. } => TARGET_DIM + 2,
        }
    }

    /// Dimension r of the block's noise vector (2 for constant velocity, 6 for Singer, whose
    /// exact discretisation drives every component).
    pub fn noise_dim(&self) -> usize {
        match self {
            TargetMotion::ConstantVelocity { .. } => 2,
            TargetMotion::Singer { .. } => TARGET_DIM + 2,
        }
    }

    /// The stationary (or, for constant velocity, the per-step) acceleration standard
    /// deviation σ_a, m/s².
    pub fn sigma_a(&self) -> f64 {
        match *self {
            TargetMotion::ConstantVelocity { sigma_a } | TargetMotion::Singer { sigma_a, .. } => sigma_a,
        }
    }

    /// F, G, W and Q at time step `dt` (module docs).
    pub fn discretize(&self, dt: f64) -> DiscreteMotion {
        match *self {
            TargetMotion::ConstantVelocity { sigma_a } => {
                let mut f = DMatrix::identity(4, 4);
                f[(0, 2)] = dt;
                f[(1, 3)] = dt;
                let mut g = DMatrix::zeros(4, 2);
                g[(0, 0)] = 0.5 * dt * dt;
                g[(1, 1)] = 0.5 * dt * dt;
                g[(2, 0)] = dt;
                g[(3, 1)] = dt;
                let qa = sigma_a.powi(2);
                // Q written from its closed form (not as G W Gᵀ) so that the filter adds the
                // same numbers it always has.
                let (p, pv, v) = (0.25 * dt.powi(4) * qa, 0.5 * dt.powi(3) * qa, dt * dt * qa);
                let mut q = DMatrix::zeros(4, 4);
                for a in 0..2 {
                    q[(a, a)] = p;
                    q[(a, 2 + a)] = pv;
                    q[(2 + a, a)] = pv;
                    q[(2 + a, 2 + a)] = v;
                }
                DiscreteMotion {
                    transition: f,
                    noise_input: g,
                    noise_covariance: DMatrix::identity(2, 2) * qa,
                    process_noise: q,
                }
            }
            TargetMotion::Singer { sigma_a, correlation_time } => {
                let (f, q) = singer_van_loan(dt, sigma_a, correlation_time);
                DiscreteMotion {
                    transition: f,
                    noise_input: DMatrix::identity(6, 6),
                    noise_covariance: q.clone(),
                    process_noise: q,
                }
            }
        }
    }
}

/// Van Loan's discretisation of the planar Singer model (module docs): (F, Q), 6 × 6 each, in
/// the block order [x, y, vx, vy, ax, ay].
fn singer_van_loan(dt: f64, sigma_a: f64, tau: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    let alpha = 1.0 / tau;
    let qc = 2.0 * sigma_a * sigma_a * alpha;
    let mut a = DMatrix::zeros(6, 6);
    for axis in 0..2 {
        a[(axis, 2 + axis)] = 1.0;
        a[(2 + axis, 4 + axis)] = 1.0;
        a[(4 + axis, 4 + axis)] = -alpha;
    }
    let mut m = DMatrix::zeros(12, 12);
    m.view_mut((0, 0), (6, 6)).copy_from(&(-&a * dt));
    for axis in 0..2 {
        m[(4 + axis, 6 + 4 + axis)] = qc * dt;
    }
    m.view_mut((6, 6), (6, 6)).copy_from(&(a.transpose() * dt));
    let e = m.exp();
    let f = e.view((6, 6), (6, 6)).transpose();
    let mut q = &f * e.view((0, 6), (6, 6));
    // Q is symmetric in exact arithmetic; the exponential leaves it so to rounding.
    q = (&q + q.transpose()) * 0.5;
    // F is upper triangular and the axes independent in exact arithmetic, with ones on the
    // position and velocity diagonal: write the structural values exactly.
    let mut f = f.into_owned();
    for r in 0..6 {
        for c in 0..6 {
            if c < r || r % 2 != c % 2 {
                f[(r, c)] = 0.0;
            }
        }
    }
    for r in 0..4 {
        f[(r, r)] = 1.0;
    }
    for r in 0..6 {
        for c in 0..6 {
            if r % 2 != c % 2 {
                q[(r, c)] = 0.0;
            }
        }
    }
    (f, q)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Bar-Shalom, Li and Kirubarajan §8.2.3: F and Q of one axis of the Singer model,
    /// Q = 2ασ² [q_ij] (the closed forms; accurate where αΔt is not small).
    fn singer_closed_form(dt: f64, sigma: f64, tau: f64) -> (nalgebra::Matrix3<f64>, nalgebra::Matrix3<f64>) {
        let (a, t) = (1.0 / tau, dt);
        let e1 = (-a * t).exp();
        let e2 = (-2.0 * a * t).exp();
        let f = nalgebra::Matrix3::new(1.0, t, (a * t - 1.0 + e1) / (a * a), 0.0, 1.0, (1.0 - e1) / a, 0.0, 0.0, e1);
        let q11 = (1.0 - e2 + 2.0 * a * t + 2.0 * a.powi(3) * t.powi(3) / 3.0 - 2.0 * a * a * t * t - 4.0 * a * t * e1)
            / (2.0 * a.powi(5));
        let q12 = (e2 + 1.0 - 2.0 * e1 + 2.0 * a * t * e1 - 2.0 * a * t + a * a * t * t) / (2.0 * a.powi(4));
        let q13 = (1.0 - e2 - 2.0 * a * t * e1) / (2.0 * a.powi(3));
        let q22 = (4.0 * e1 - 3.0 - e2 + 2.0 * a * t) / (2.0 * a.powi(3));
        let q23 = (e2 + 1.0 - 2.0 * e1) / (2.0 * a * a);
        let q33 = (1.0 - e2) / (2.0 * a);
        let q = nalgebra::Matrix3::new(q11, q12, q13, q12, q22, q23, q13, q23, q33) * (2.0 * a * sigma * sigma);
        (f, q)
    }

    #[test]
    fn singer_matches_the_closed_form_on_each_axis() {
        // αΔt from 0.05 to 2: the closed form is accurate to ~1e-10 relative there.
        for (dt, sigma, tau) in [(0.1, 1.0, 2.0), (0.1, 0.5, 0.5), (0.5, 2.0, 1.0), (1.0, 1.0, 0.5)] {
            let d = TargetMotion::Singer { sigma_a: sigma, correlation_time: tau }.discretize(dt);
            let (f, q) = singer_closed_form(dt, sigma, tau);
            for axis in 0..2 {
                for r in 0..3 {
                    for c in 0..3 {
                        let (gr, gc) = (2 * r + axis, 2 * c + axis);
                        let fe = (d.transition[(gr, gc)] - f[(r, c)]).abs();
                        assert!(fe <= 1e-12 * (1.0 + f[(r, c)].abs()), "F({r},{c}) at Δt {dt} τ {tau}: {fe}");
                        let qe = (d.process_noise[(gr, gc)] - q[(r, c)]).abs();
                        assert!(
                            qe <= 1e-9 * q.amax(),
                            "Q({r},{c}) at Δt {dt} τ {tau}: {} vs {}",
                            d.process_noise[(gr, gc)],
                            q[(r, c)]
                        );
                    }
                }
            }
            // The axes are independent.
            for r in 0..6 {
                for c in 0..6 {
                    if r % 2 != c % 2 {
                        assert_eq!(d.transition[(r, c)], 0.0);
                        assert_eq!(d.process_noise[(r, c)], 0.0);
                    }
                }
            }
        }
    }

    #[test]
    fn singer_acceleration_is_stationary_at_sigma_a() {
        // The stationary covariance P of x⁺ = F x + w solves P = F P Fᵀ + Q; its acceleration
        // entry is σ_a² whatever Δt and τ (the model's defining property). Iterate to it.
        let (sigma, tau, dt) = (0.7, 1.5, 0.1);
        let d = TargetMotion::Singer { sigma_a: sigma, correlation_time: tau }.discretize(dt);
        let (f, q) =
            (d.transition.view((4, 4), (2, 2)).into_owned(), d.process_noise.view((4, 4), (2, 2)).into_owned());
        let mut p = DMatrix::zeros(2, 2);
        for _ in 0..20_000 {
            p = &f * &p * f.transpose() + &q;
        }
        assert!((p[(0, 0)] - sigma * sigma).abs() < 1e-9, "{}", p[(0, 0)]);
        assert!(p[(0, 1)].abs() < 1e-12);
    }

    #[test]
    fn constant_velocity_q_is_g_w_gt() {
        let d = TargetMotion::ConstantVelocity { sigma_a: 0.8 }.discretize(0.1);
        let q = &d.noise_input * &d.noise_covariance * d.noise_input.transpose();
        assert!((q - &d.process_noise).amax() < 1e-18);
        // And Singer's, whose noise is its own process noise.
        let s = TargetMotion::Singer { sigma_a: 0.8, correlation_time: 1.0 }.discretize(0.1);
        assert!((&s.noise_input * &s.noise_covariance * s.noise_input.transpose() - &s.process_noise).amax() == 0.0);
        assert!(s.process_noise.clone().cholesky().is_some(), "Singer's Q is positive definite");
    }

    #[test]
    fn transitions_are_upper_triangular() {
        for m in [
            TargetMotion::ConstantVelocity { sigma_a: 1.0 },
            TargetMotion::Singer { sigma_a: 1.0, correlation_time: 2.0 },
        ] {
            let f = m.discretize(0.1).transition;
            assert_eq!(f.nrows(), m.dim());
            for r in 0..m.dim() {
                for c in 0..r {
                    assert_eq!(f[(r, c)], 0.0, "{m:?} F({r},{c})");
                }
            }
        }
    }
}
