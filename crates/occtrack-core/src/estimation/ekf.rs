//! The joint EKF over quadrotors and targets (MODEL.md §5, paper Eq. 5).
//!
//! Predict: Σ⁻ = A Σ Aᵀ + V Q Vᵀ, mean through f with the executed controls. Update: the
//! measurements that arrived are fused one at a time (Markov assumption) in Joseph form,
//! Σ = (I − KH) Σ⁻ (I − KH)ᵀ + K R Kᵀ, with R = R(d̂)/δ² evaluated at the estimated distance
//! d̂ (δ = 1 for a received measurement; a fractional δ gives the planner's weighted update).
//! Σ is symmetrised after every update and checked for positive definiteness (Cholesky) after
//! every batch.
//!
//! With a target region (`target.within_workspace`, MODEL.md §5), a mean that a prediction or
//! a batch of updates leaves with the target's position outside the region is projected back:
//! the active bounds D x = b are imposed as the conditional mean of the Gaussian,
//! x ← x − Σ Dᵀ (D Σ Dᵀ)⁻¹ (D x − b) (estimate projection; Simon and Chia, "Kalman filtering
//! with state equality constraints", IEEE T-AES 38(1), 2002), so the correlated components (the
//! target's velocity above all) move with it. Σ is left unchanged: the constraint is an
//! inequality, and conditioning Σ on the boundary would claim the target is known to be on it.

use nalgebra::{DMatrix, DVector, Matrix2, Matrix3, Vector2, Vector3};

use crate::error::EstimationError;
use crate::model::{JointModel, Pair, StateLayout};
use crate::settings::{Scenario, TargetBlock};

/// A Gaussian belief over the joint state.
#[derive(Debug, Clone, PartialEq)]
pub struct Belief {
    /// Mean.
    pub mean: DVector<f64>,
    /// Covariance (symmetric positive definite).
    pub cov: DMatrix<f64>,
}

impl Belief {
    /// The initial belief of MODEL.md §8–9: quadrotors at `quadrotors` with std
    /// `team.position_std`, the scenario's (first) target at `target_position` /
    /// `target_velocity` with std `target.position_std` / `target.velocity_std` (and, for the
    /// Singer model, its acceleration at 0 with std `target.sigma_a`, the stationary one); all
    /// independent. With several targets, [`Self::initial_targets`].
    pub fn initial(
        scenario: &Scenario,
        quadrotors: &[Vector3<f64>],
        target_position: Vector2<f64>,
        target_velocity: Vector2<f64>,
    ) -> Self {
        Self::initial_targets(scenario, quadrotors, &[(target_position, target_velocity)])
    }

    /// [`Self::initial`] for every target of [`Scenario::target_list`]: target j at
    /// `targets[j]` = (position, velocity) with its own `position_std` and `velocity_std` (and
    /// `sigma_a` for a Singer acceleration). `targets` has one entry per target of the
    /// scenario (extra entries are ignored, missing ones start at the origin at rest).
    pub fn initial_targets(
        scenario: &Scenario,
        quadrotors: &[Vector3<f64>],
        targets: &[(Vector2<f64>, Vector2<f64>)],
    ) -> Self {
        let list = scenario.target_list();
        let motions: Vec<_> = list.iter().map(|(t, _)| t.motion_model()).collect();
        let dims: Vec<usize> = motions.iter().map(|m| m.dim()).collect();
        let layout = StateLayout::with_targets(quadrotors.len(), &dims);
        let mut mean = DVector::zeros(layout.dim());
        let mut var = DVector::zeros(layout.dim());
        for (i, p) in quadrotors.iter().enumerate() {
            mean.fixed_rows_mut::<3>(layout.quadrotor(i)).copy_from(p);
            var.fixed_rows_mut::<3>(layout.quadrotor(i)).fill(scenario.team.position_std.powi(2));
        }
        for (j, ((t, _), motion)) in list.iter().zip(&motions).enumerate() {
            let (position, velocity) = targets.get(j).copied().unwrap_or_default();
            let o = layout.target(j);
            mean.fixed_rows_mut::<2>(o).copy_from(&position);
            mean.fixed_rows_mut::<2>(o + 2).copy_from(&velocity);
            var.fixed_rows_mut::<2>(o).fill(t.position_std.powi(2));
            var.fixed_rows_mut::<2>(o + 2).fill(t.velocity_std.powi(2));
            // Components past the velocity (the Singer acceleration): zero mean, stationary
            // spread.
            var.rows_mut(o + 4, layout.target_dim(j) - 4).fill(motion.sigma_a().powi(2));
        }
        Self { mean, cov: DMatrix::from_diagonal(&var) }
    }

    /// The variances a lost target's track widens to ([`Self::forget_target`], MODEL.md §5.1),
    /// one per component of target `j`'s block in `layout`: its position uniform over the
    /// workspace (w²/12 per axis), its velocity the initial prior's (`target.velocity_std`),
    /// further components (the Singer acceleration) their stationary spread.
    pub fn lost_target_prior(scenario: &Scenario, layout: &StateLayout, j: usize) -> Vec<f64> {
        let list = scenario.target_list();
        let (t, _) = list.get(j).or(list.first()).expect("a scenario has at least one target");
        let w = &scenario.workspace;
        let mut prior = vec![t.motion_model().sigma_a().powi(2); layout.target_dim(j)];
        prior[0] = (w.x[1] - w.x[0]).powi(2) / 12.0;
        prior[1] = (w.y[1] - w.y[0]).powi(2) / 12.0;
        prior[2] = t.velocity_std.powi(2);
        prior[3] = t.velocity_std.powi(2);
        prior
    }

    /// Forgets what the belief knows of target `j` but its mean (a lost track, MODEL.md §5.1):
    /// the target's correlations with the rest of the state and among its own components are
    /// dropped, and each component's variance becomes the larger of its own and `prior`'s
    /// entry (one per component of the block). The covariance stays positive definite: a
    /// positive diagonal block beside a principal block of an SPD matrix.
    ///
    /// # Panics
    /// If `prior` does not have one entry per component of target `j`'s block.
    pub fn forget_target(&mut self, layout: &StateLayout, j: usize, prior: &[f64]) {
        let (t, dim) = (layout.target(j), layout.target_dim(j));
        assert_eq!(prior.len(), dim, "one prior variance per component of target {j}");
        let var: Vec<f64> = (0..dim).map(|a| self.cov[(t + a, t + a)].max(prior[a])).collect();
        self.cov.rows_mut(t, dim).fill(0.0);
        self.cov.columns_mut(t, dim).fill(0.0);
        for (a, v) in var.into_iter().enumerate() {
            self.cov[(t + a, t + a)] = v;
        }
    }

    /// Caps the variance of each axis of target `j`'s position at `cap` (m²): an axis with a
    /// larger variance v has its row and column of Σ scaled by √(cap/v), a congruence with a
    /// positive diagonal matrix, so Σ stays positive definite and its correlations stay as
    /// they are. For a target known to stay in a region whose uniform spread is `cap`.
    pub fn cap_target_position_variance(&mut self, layout: &StateLayout, j: usize, cap: [f64; 2]) {
        let t = layout.target(j);
        for (a, cap) in cap.into_iter().enumerate() {
            let v = self.cov[(t + a, t + a)];
            if v > cap {
                let scale = (cap / v).sqrt();
                self.cov.row_mut(t + a).scale_mut(scale);
                self.cov.column_mut(t + a).scale_mut(scale);
                self.cov[(t + a, t + a)] = cap;
            }
        }
    }

    /// The 2×2 covariance of target `j`'s position.
    pub fn target_position_cov(&self, layout: &StateLayout, j: usize) -> Matrix2<f64> {
        self.cov.fixed_view::<2, 2>(layout.target(j), layout.target(j)).into_owned()
    }

    /// Trace of target `j`'s covariance block (`Full`: the whole block, `Position`: 2×2).
    pub fn target_trace(&self, layout: &StateLayout, j: usize, block: TargetBlock) -> f64 {
        target_trace(&self.cov, layout, j, block)
    }

    /// Normalised estimation error squared of target `j`'s position, eᵀ Σ_pos⁻¹ e.
    pub fn target_nees(&self, layout: &StateLayout, j: usize, true_position: Vector2<f64>) -> f64 {
        let e = true_position - layout.target_position(&self.mean, j);
        match self.target_position_cov(layout, j).cholesky() {
            Some(c) => e.dot(&c.solve(&e)),
            None => f64::INFINITY,
        }
    }

    /// Fails unless Σ is symmetric (to 1e-9 relative) and positive definite.
    pub fn check(&self, stage: &str) -> Result<(), EstimationError> {
        if !self.mean.iter().chain(self.cov.iter()).all(|v| v.is_finite()) {
            return Err(EstimationError::NotFinite { what: format!("belief after {stage}") });
        }
        let scale = self.cov.amax().max(f64::MIN_POSITIVE);
        let asym = (&self.cov - self.cov.transpose()).amax();
        if asym > 1e-9 * scale || self.cov.clone().cholesky().is_none() {
            return Err(EstimationError::NotPositiveDefinite { stage: stage.to_owned() });
        }
        Ok(())
    }
}

/// Trace of target `j`'s block of a joint covariance.
pub fn target_trace(cov: &DMatrix<f64>, layout: &StateLayout, j: usize, block: TargetBlock) -> f64 {
    let t = layout.target(j);
    let k = match block {
        TargetBlock::Full => layout.target_dim(j),
        TargetBlock::Position => 2,
    };
    (0..k).map(|a| cov[(t + a, t + a)]).sum()
}

/// One received measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// Who observed what.
    pub pair: Pair,
    /// The measured 3D position (absolute) or relative position.
    pub z: Vector3<f64>,
}

/// The joint EKF. It holds the model and scratch space; the belief is passed in.
#[derive(Debug, Clone)]
pub struct JointEkf {
    model: JointModel,
    g: DMatrix<f64>,
    k: DMatrix<f64>,
    xh: DMatrix<f64>,
}

impl JointEkf {
    /// A filter for `model`.
    pub fn new(model: JointModel) -> Self {
        let dim = model.layout.dim();
        Self { model, g: DMatrix::zeros(dim, 3), k: DMatrix::zeros(dim, 3), xh: DMatrix::zeros(dim, 3) }
    }

    /// The model.
    pub fn model(&self) -> &JointModel {
        &self.model
    }

    /// Prediction with the executed controls (one per quadrotor).
    pub fn predict(&self, belief: &mut Belief, controls: &[Vector3<f64>]) -> Result<(), EstimationError> {
        self.predict_with(&self.model.dynamics, belief, controls)
    }

    /// Prediction over `tau` seconds with the controls held (MODEL.md §3.2,
    /// [`crate::model::Dynamics::over`]); within 1 ns of Δt it is [`Self::predict`].
    ///
    /// # Errors
    /// [`EstimationError::NotFinite`] for a τ that is not a positive finite number, and the
    /// errors of [`Self::predict`].
    pub fn predict_over(
        &self,
        belief: &mut Belief,
        controls: &[Vector3<f64>],
        tau: f64,
    ) -> Result<(), EstimationError> {
        if (tau - self.model.dynamics.dt).abs() <= 1e-9 {
            return self.predict(belief, controls);
        }
        if !(tau.is_finite() && tau > 0.0) {
            return Err(EstimationError::NotFinite { what: format!("prediction interval {tau} s") });
        }
        self.predict_with(&self.model.dynamics.over(tau), belief, controls)
    }

    fn predict_with(
        &self,
        dynamics: &crate::model::Dynamics,
        belief: &mut Belief,
        controls: &[Vector3<f64>],
    ) -> Result<(), EstimationError> {
        let n = self.model.layout.quadrotors();
        if controls.len() != n {
            return Err(EstimationError::Dimension {
                what: "controls (one per quadrotor)".into(),
                expected: n,
                got: controls.len(),
            });
        }
        if let Some(i) = controls.iter().position(|u| !u.iter().all(|v| v.is_finite())) {
            return Err(EstimationError::NotFinite { what: format!("control of quadrotor {i}") });
        }
        dynamics.predict_mean_in_place(&mut belief.mean, controls);
        dynamics.predict_covariance_in_place(&mut belief.cov);
        symmetrize(&mut belief.cov);
        self.constrain(belief);
        Ok(())
    }

    /// Projects each target's mean onto the target region (module docs); a mean inside it, or
    /// a model without one, is left exactly as it is. Returns whether a mean moved.
    pub fn constrain(&self, belief: &mut Belief) -> bool {
        let Some(region) = self.model.target_region else { return false };
        let layout = &self.model.layout;
        let mut moved = false;
        for j in 0..layout.targets() {
            moved |= project_target_mean(belief, layout.target(j), region);
        }
        moved
    }

    /// Fuses one measurement with availability `delta` ∈ [0, 1] (R/δ²; δ = 0 skips it), in
    /// Joseph form. R is evaluated at the distance in the current estimate. Returns the
    /// per-axis variance r of the R = r·I₃ it used (0 when skipped).
    pub fn update(&mut self, belief: &mut Belief, m: &Measurement, delta: f64) -> Result<f64, EstimationError> {
        if !m.z.iter().all(|v| v.is_finite()) {
            return Err(EstimationError::NotFinite { what: format!("measurement {}", m.pair) });
        }
        if delta <= 0.0 {
            return Ok(0.0);
        }
        if !self.model.measurement.sensor.is_position() {
            return self.update_camera(belief, m, delta);
        }
        let mm = &self.model.measurement;
        let r = mm.noise.variance(mm.distance(&belief.mean, m.pair)) / (delta * delta);
        self.gain(belief, m.pair, r)?;
        let innovation = m.z - self.model.measurement.predict(&belief.mean, m.pair);
        belief.mean.gemv(1.0, &self.k, &innovation, 1.0);
        self.joseph(belief, m.pair, r);
        Ok(r)
    }

    /// [`Self::update`] for a pixel model (MODEL.md §3.1), linearised at the estimate:
    /// H = J_π(Δ̂) H_pos, R = R(Δ̂)/δ², the same Joseph form with the general H and R. Returns
    /// the variance of [`crate::model::SensorModel::logged_variance`] over δ².
    fn update_camera(&mut self, belief: &mut Belief, m: &Measurement, delta: f64) -> Result<f64, EstimationError> {
        let (jpi, noise, logged) = self.linearize(belief, m.pair);
        let noise = noise / (delta * delta);
        let innovation = m.z - self.model.measurement.predict(&belief.mean, m.pair);
        self.camera_gain(belief, m.pair, &jpi, &noise)?;
        belief.mean.gemv(1.0, &self.k, &innovation, 1.0);
        self.camera_joseph(belief, m.pair, &jpi, &noise);
        Ok(logged / (delta * delta))
    }

    /// A pixel model's J_π(Δ̂), R(Δ̂) and logged variance for `pair` at the estimate.
    fn linearize(&self, belief: &Belief, pair: Pair) -> (Matrix3<f64>, Matrix3<f64>, f64) {
        let mm = &self.model.measurement;
        let rel = mm.relative(&belief.mean, pair);
        (mm.sensor.jacobian(&rel), mm.sensor.noise(&rel, &mm.noise), mm.sensor.logged_variance(&rel, &mm.noise))
    }

    /// [`Self::gain`] for H = J_π H_pos and a general R: G_pos = Σ H_posᵀ, G = Σ Hᵀ = G_pos J_πᵀ
    /// into `self.g`, K = G S⁻¹ into `self.k`; returns S = J_π (H_pos G_pos) J_πᵀ + R.
    fn camera_gain(
        &mut self,
        belief: &Belief,
        pair: Pair,
        jpi: &Matrix3<f64>,
        noise: &Matrix3<f64>,
    ) -> Result<Matrix3<f64>, EstimationError> {
        let h = self.model.measurement.jacobian(pair);
        let dim = belief.cov.nrows();
        h.cov_times_transpose(&belief.cov, &mut self.xh.view_mut((0, 0), (dim, 3)));
        let c_pos = h.innovation(&self.xh, 0.0);
        self.g.gemm(1.0, &self.xh, &jpi.transpose(), 0.0);
        let s = jpi * c_pos * jpi.transpose() + noise;
        let chol = s
            .cholesky()
            .ok_or_else(|| EstimationError::NotPositiveDefinite { stage: format!("innovation of {pair}") })?;
        self.k.gemm(1.0, &self.g, &chol.inverse(), 0.0);
        Ok(s)
    }

    /// G = Σ Hᵀ into `self.g` and K = G S⁻¹ into `self.k` for `pair` with R = r·I₃; returns
    /// S = H Σ Hᵀ + R.
    fn gain(&mut self, belief: &Belief, pair: Pair, r: f64) -> Result<Matrix3<f64>, EstimationError> {
        let h = self.model.measurement.jacobian(pair);
        let dim = belief.cov.nrows();
        h.cov_times_transpose(&belief.cov, &mut self.g.view_mut((0, 0), (dim, 3)));
        // S = H Σ Hᵀ + R.
        let s = h.innovation(&self.g, r);
        let chol = s
            .cholesky()
            .ok_or_else(|| EstimationError::NotPositiveDefinite { stage: format!("innovation of {pair}") })?;
        let s_inv = chol.inverse();
        self.k.gemm(1.0, &self.g, &s_inv, 0.0);
        Ok(s)
    }

    /// The Joseph-form covariance update with the gain of [`Self::gain`]: with the sparse H,
    /// X = (I − KH)Σ = Σ − K Gᵀ (HΣ = Gᵀ), then Σ' = X (I − KH)ᵀ + K R Kᵀ = X − (X Hᵀ) Kᵀ +
    /// r K Kᵀ.
    fn joseph(&mut self, belief: &mut Belief, pair: Pair, r: f64) {
        self.joseph_with(belief, pair, None, [r; 3]);
    }

    /// [`Self::joseph`] for H = J_π H_pos and a general (diagonal) R, with the gain of
    /// [`Self::camera_gain`]: X Hᵀ = (X H_posᵀ) J_πᵀ.
    fn camera_joseph(&mut self, belief: &mut Belief, pair: Pair, jpi: &Matrix3<f64>, noise: &Matrix3<f64>) {
        self.joseph_with(belief, pair, Some(jpi), [noise[(0, 0)], noise[(1, 1)], noise[(2, 2)]]);
    }

    /// Σ' = X − (X Hᵀ) Kᵀ + K R Kᵀ, X = Σ − K Gᵀ, H = J_π H_pos (J_π = I when `None`),
    /// R = diag(`noise`), then symmetrised.
    ///
    /// In one pass over Σ: X Hᵀ needs only the (at most six) columns of X that H selects,
    /// which are formed first; then each entry of Σ' follows from the same entry of Σ and rows
    /// of K, G and X Hᵀ. The operations and their order per entry are those of the rank-one
    /// updates X ← Σ, X −= k_a g_aᵀ (a = 0, 1, 2), Σ' ← X, Σ' −= (XHᵀ)_a k_aᵀ, Σ' += r_a k_a k_aᵀ
    /// in nalgebra's `ger` ((α·y_j)·x_i added to the entry), so Σ' is the same to the bit (a
    /// test checks it against those updates); the eleven passes over an N × N matrix become
    /// one, which is what a joint state of a hundred quadrotors (N ≈ 300, ~300 updates a step)
    /// spends its filter time on (MODEL.md §13.9).
    fn joseph_with(&mut self, belief: &mut Belief, pair: Pair, jpi: Option<&Matrix3<f64>>, noise: [f64; 3]) {
        let h = self.model.measurement.jacobian(pair);
        let dim = belief.cov.nrows();
        let (k, g, cov) = (&self.k, &self.g, &belief.cov);
        // Entry (i, c) of X = Σ − K Gᵀ.
        let x = |i: usize, c: usize| {
            let mut v = cov[(i, c)];
            for a in 0..3 {
                v += -g[(c, a)] * k[(i, a)];
            }
            v
        };
        h.times_transpose(dim, x, &mut self.xh.view_mut((0, 0), (dim, 3)));
        if let Some(j) = jpi {
            let projected = &self.xh * j.transpose();
            self.xh.copy_from(&projected);
        }
        let (k, g, xh) = (&self.k, &self.g, &self.xh);
        let (k0, k1, k2) = (&k.as_slice()[..dim], &k.as_slice()[dim..2 * dim], &k.as_slice()[2 * dim..3 * dim]);
        let (x0, x1, x2) = (&xh.as_slice()[..dim], &xh.as_slice()[dim..2 * dim], &xh.as_slice()[2 * dim..3 * dim]);
        let cov = belief.cov.as_mut_slice();
        for j in 0..dim {
            let ng = [-g[(j, 0)], -g[(j, 1)], -g[(j, 2)]];
            let nk = [-k0[j], -k1[j], -k2[j]];
            let rk = [noise[0] * k0[j], noise[1] * k1[j], noise[2] * k2[j]];
            let column = &mut cov[j * dim..(j + 1) * dim];
            // Entry by entry in the order of the rank-one updates (no reassociation, so the
            // loop vectorises across i and keeps the bits).
            for (i, e) in column.iter_mut().enumerate() {
                let (a0, a1, a2) = (k0[i], k1[i], k2[i]);
                let mut v = *e;
                v += ng[0] * a0;
                v += ng[1] * a1;
                v += ng[2] * a2;
                v += nk[0] * x0[i];
                v += rk[0] * a0;
                v += nk[1] * x1[i];
                v += rk[1] * a1;
                v += nk[2] * x2[i];
                v += rk[2] * a2;
                *e = v;
            }
        }
        symmetrize(&mut belief.cov);
    }

    /// The innovation ν = z − h(x̂) of a measurement `z` of `pair` at the current estimate, its
    /// covariance S = H Σ Hᵀ + r I₃ and the per-axis variance r = R(d̂) (what the association
    /// of unlabelled detections gates and weighs with, MODEL.md §5.1).
    pub fn innovation(
        &mut self,
        belief: &Belief,
        pair: Pair,
        z: &Vector3<f64>,
    ) -> Result<(Vector3<f64>, Matrix3<f64>, f64), EstimationError> {
        if !z.iter().all(|v| v.is_finite()) {
            return Err(EstimationError::NotFinite { what: format!("detection of {}", pair.observer) });
        }
        let nu = z - self.model.measurement.predict(&belief.mean, pair);
        let (s, r) = self.innovation_covariance(belief, pair);
        Ok((nu, s, r))
    }

    /// S = H Σ Hᵀ + r I₃ of `pair` at the current estimate and r = R(d̂): what every
    /// detection's innovation of the pair shares ([`Self::innovation`]).
    pub fn innovation_covariance(&mut self, belief: &Belief, pair: Pair) -> (Matrix3<f64>, f64) {
        if !self.model.measurement.sensor.is_position() {
            // J_π H Σ Hᵀ J_πᵀ + R (a pixel model's padding row: 1 on the diagonal, §3.1).
            let (jpi, noise, logged) = self.linearize(belief, pair);
            let h = self.model.measurement.jacobian(pair);
            let dim = belief.cov.nrows();
            h.cov_times_transpose(&belief.cov, &mut self.g.view_mut((0, 0), (dim, 3)));
            return (jpi * h.innovation(&self.g, 0.0) * jpi.transpose() + noise, logged);
        }
        let mm = &self.model.measurement;
        let r = mm.noise.variance(mm.distance(&belief.mean, pair));
        let h = mm.jacobian(pair);
        let dim = belief.cov.nrows();
        h.cov_times_transpose(&belief.cov, &mut self.g.view_mut((0, 0), (dim, 3)));
        (h.innovation(&self.g, r), r)
    }

    /// The probabilistic data association update of `pair`'s target with the detections `zs`
    /// of weights `betas` (β_d, the probability that detection d is the target's; 1 − Σ β_d
    /// that none is): with the gain K of the combined innovation ν̄ = Σ β_d ν_d,
    ///
    /// x ← x + K ν̄,  Σ ← β₀ Σ + (1 − β₀) Σ_c + K (Σ_d β_d ν_d ν_dᵀ − ν̄ ν̄ᵀ) Kᵀ,
    ///
    /// Σ_c the Joseph-form update of one detection (Bar-Shalom, Daum and Huang, "The
    /// probabilistic data association filter", IEEE Control Systems 29(6), 2009, eq. 30–36).
    /// Returns the per-axis variance r used (0 when every β is 0 and nothing is fused).
    pub fn update_pda(
        &mut self,
        belief: &mut Belief,
        pair: Pair,
        zs: &[Vector3<f64>],
        betas: &[f64],
    ) -> Result<f64, EstimationError> {
        self.pda(belief, pair, zs, betas, false)
    }

    /// [`Self::update_pda`] as a Schmidt ("consider") update: the gain's rows of every
    /// quadrotor state are zero, so the detections move the targets' estimates and leave the
    /// quadrotors' as they are (their covariance block too; the Joseph form gives the error
    /// covariance of any gain, so Σ stays that of the estimate). For detections whose target's
    /// track is in doubt, which must not drag the estimate of the quadrotor that made them
    /// (MODEL.md §5.1).
    pub fn update_pda_targets_only(
        &mut self,
        belief: &mut Belief,
        pair: Pair,
        zs: &[Vector3<f64>],
        betas: &[f64],
    ) -> Result<f64, EstimationError> {
        self.pda(belief, pair, zs, betas, true)
    }

    fn pda(
        &mut self,
        belief: &mut Belief,
        pair: Pair,
        zs: &[Vector3<f64>],
        betas: &[f64],
        targets_only: bool,
    ) -> Result<f64, EstimationError> {
        let fused: f64 = betas.iter().sum();
        if fused <= 0.0 {
            return Ok(0.0);
        }
        let camera = (!self.model.measurement.sensor.is_position()).then(|| self.linearize(belief, pair));
        let mm = &self.model.measurement;
        let r = match camera {
            Some((_, _, logged)) => logged,
            None => mm.noise.variance(mm.distance(&belief.mean, pair)),
        };
        let predicted = mm.predict(&belief.mean, pair);
        let nus: Vec<Vector3<f64>> = zs.iter().map(|z| z - predicted).collect();
        let nu_bar: Vector3<f64> = nus.iter().zip(betas).map(|(nu, b)| nu * *b).sum();
        let mut spread = -nu_bar * nu_bar.transpose();
        for (nu, b) in nus.iter().zip(betas) {
            spread += nu * nu.transpose() * *b;
        }
        match &camera {
            Some((jpi, noise, _)) => self.camera_gain(belief, pair, jpi, noise)?,
            None => self.gain(belief, pair, r)?,
        };
        if targets_only {
            for i in 0..self.model.layout.quadrotors() {
                self.k.rows_mut(self.model.layout.quadrotor(i), 3).fill(0.0);
            }
        }
        let prior = belief.cov.clone();
        belief.mean.gemv(1.0, &self.k, &nu_bar, 1.0);
        match &camera {
            Some((jpi, noise, _)) => self.camera_joseph(belief, pair, jpi, noise),
            None => self.joseph(belief, pair, r),
        }
        // Σ = β₀ Σ⁻ + (1 − β₀) Σ_c + K P̃ Kᵀ.
        let beta0 = (1.0 - fused).max(0.0);
        belief.cov *= 1.0 - beta0;
        belief.cov += prior * beta0;
        let kp = &self.k * spread;
        belief.cov += &kp * self.k.transpose();
        symmetrize(&mut belief.cov);
        Ok(r)
    }

    /// Fuses every received measurement (δ = 1) in order, then checks Σ.
    pub fn update_all(&mut self, belief: &mut Belief, measurements: &[Measurement]) -> Result<(), EstimationError> {
        for m in measurements {
            self.update(belief, m, 1.0)?;
        }
        self.constrain(belief);
        belief.check("update")
    }

    /// [`Self::update_all`], also writing into `variances` the variance r each update used
    /// (one per measurement, in order): what an independent filter needs to check its own.
    pub fn update_all_logged(
        &mut self,
        belief: &mut Belief,
        measurements: &[Measurement],
        variances: &mut Vec<f64>,
    ) -> Result<(), EstimationError> {
        variances.clear();
        for m in measurements {
            variances.push(self.update(belief, m, 1.0)?);
        }
        self.constrain(belief);
        belief.check("update")
    }
}

/// The estimate projection of [`JointEkf::constrain`] for the target position at offset `t`
/// (x at `t`, y at `t + 1`) and `region = [[x_min, x_max], [y_min, y_max]]`.
///
/// The conditional mean given the active bounds is the minimiser of the Mahalanobis distance
/// (p − p̂)ᵀ P⁻¹ (p − p̂) over the box (P the 2×2 position covariance), carried to the whole
/// state by x ← x̂ + Σ_{·,p} P⁻¹ (p − p̂). In two dimensions the minimiser is one of few
/// candidates, taken exactly: on an edge (one bound active, the other coordinate following the
/// regression p_b = p̂_b + P_ba/P_aa·(bound − p̂_a), kept if inside its range) or at a corner.
fn project_target_mean(belief: &mut Belief, t: usize, region: [[f64; 2]; 2]) -> bool {
    let p0 = Vector2::new(belief.mean[t], belief.mean[t + 1]);
    let inside = |p: &Vector2<f64>, a: usize| p[a] >= region[a][0] && p[a] <= region[a][1];
    if inside(&p0, 0) && inside(&p0, 1) {
        return false;
    }
    let pcov = belief.cov.fixed_view::<2, 2>(t, t).into_owned();
    // P is a principal block of the SPD Σ (`Belief::check`), so it is invertible; a Σ that has
    // lost definiteness is left for that check to report.
    let Some(pinv) = pcov.try_inverse() else { return false };
    let distance = |p: &Vector2<f64>| (p - p0).dot(&(pinv * (p - p0)));
    let mut candidates: Vec<Vector2<f64>> = Vec::with_capacity(8);
    for a in 0..2 {
        let b = 1 - a;
        for bound in region[a] {
            let mut p = Vector2::zeros();
            p[a] = bound;
            p[b] = p0[b] + pcov[(b, a)] / pcov[(a, a)] * (bound - p0[a]);
            if inside(&p, b) {
                candidates.push(p);
            }
        }
    }
    for x in region[0] {
        for y in region[1] {
            candidates.push(Vector2::new(x, y));
        }
    }
    let best = candidates
        .into_iter()
        .min_by(|p, q| distance(p).total_cmp(&distance(q)))
        .expect("the four corners are always candidates");
    let w = pinv * (best - p0);
    let shift = belief.cov.columns(t, 2) * w;
    belief.mean += shift;
    // The bounds that are active hold exactly (not one rounding away).
    for a in 0..2 {
        for bound in region[a] {
            if best[a] == bound {
                belief.mean[t + a] = bound;
            }
        }
    }
    true
}

/// Σ ← (Σ + Σᵀ)/2.
pub fn symmetrize(m: &mut DMatrix<f64>) {
    let n = m.nrows();
    for i in 0..n {
        for j in 0..i {
            let v = 0.5 * (m[(i, j)] + m[(j, i)]);
            m[(i, j)] = v;
            m[(j, i)] = v;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::all_pairs;

    /// The Joseph update as the rank-one updates that [`JointEkf::joseph_with`] fuses, on a
    /// full N × N matrix X (the filter's arithmetic before 2026-12-25).
    fn joseph_by_rank_one_updates(
        ekf: &JointEkf,
        belief: &mut Belief,
        pair: Pair,
        jpi: Option<&Matrix3<f64>>,
        noise: [f64; 3],
    ) {
        let h = ekf.model.measurement.jacobian(pair);
        let dim = belief.cov.nrows();
        let mut x = belief.cov.clone();
        for a in 0..3 {
            x.ger(-1.0, &ekf.k.column(a), &ekf.g.column(a), 1.0);
        }
        let mut xh = DMatrix::zeros(dim, 3);
        h.cov_times_transpose(&x, &mut xh.view_mut((0, 0), (dim, 3)));
        if let Some(j) = jpi {
            let projected = &xh * j.transpose();
            xh.copy_from(&projected);
        }
        belief.cov.copy_from(&x);
        for (a, r) in noise.into_iter().enumerate() {
            belief.cov.ger(-1.0, &xh.column(a), &ekf.k.column(a), 1.0);
            belief.cov.ger(r, &ekf.k.column(a), &ekf.k.column(a), 1.0);
        }
        symmetrize(&mut belief.cov);
    }

    fn bits(m: &DMatrix<f64>) -> Vec<u64> {
        m.iter().map(|v| v.to_bits()).collect()
    }

    /// The fused update gives the same bits as the rank-one updates, for every pair (camera and
    /// quadrotor observers; quadrotor and target observed) of position and pixel-depth
    /// cameras, on a dense covariance.
    #[test]
    fn fused_joseph_update_equals_the_rank_one_updates_to_the_bit() {
        let mut checked = 0;
        for text in ["", "[sensor]\nmodel = \"pixel-depth\"\n"] {
            let scenario = Scenario::from_toml_str(text, None).unwrap();
            let n = 4;
            let model = JointModel::new(&scenario, n);
            let pixel = !model.measurement.sensor.is_position();
            let quads: Vec<Vector3<f64>> =
                (0..n).map(|i| Vector3::new(0.3 * i as f64 - 0.4, 0.1 * i as f64, 0.8 + 0.6 * i as f64)).collect();
            let mut belief = Belief::initial(&scenario, &quads, Vector2::new(0.05, -0.1), Vector2::new(0.2, 0.0));
            let dim = belief.cov.nrows();
            let l = DMatrix::from_fn(dim, dim, |i, j| 0.003 * ((i * 7 + j * 3) % 11) as f64 - 0.01);
            belief.cov += &l * l.transpose();
            let mut ekf = JointEkf::new(model.clone());
            for pair in all_pairs(1, n, 1) {
                let (jpi, noise) = if pixel {
                    let (jpi, noise, _) = ekf.linearize(&belief, pair);
                    ekf.camera_gain(&belief, pair, &jpi, &noise).unwrap();
                    (Some(jpi), [noise[(0, 0)], noise[(1, 1)], noise[(2, 2)]])
                } else {
                    let r = model.measurement.noise.variance(model.measurement.distance(&belief.mean, pair));
                    ekf.gain(&belief, pair, r).unwrap();
                    (None, [r; 3])
                };
                let mut reference = belief.clone();
                joseph_by_rank_one_updates(&ekf, &mut reference, pair, jpi.as_ref(), noise);
                let before = belief.cov.clone();
                ekf.joseph_with(&mut belief, pair, jpi.as_ref(), noise);
                assert_eq!(bits(&belief.cov), bits(&reference.cov), "{pair}, pixel {pixel}");
                // Not vacuous: the update changed the covariance.
                assert!((&belief.cov - &before).amax() > 1e-9, "{pair}: no change");
                checked += 1;
            }
        }
        assert!(checked >= 2 * 20, "{checked} updates checked");
    }
}
