//! The measurement updates of a forward pass: one rank-3 update per measurement (with the
//! tape the adjoint reads) or all of a step's at once in information form.

use super::*;

impl BeliefPropagator {
    /// Applies the pending measurements of horizon step `k + 1` one rank-3 update at a time;
    /// with `record`, puts each M = Σ'Hᵀ on the tape.
    pub(super) fn sequential_updates(&mut self, k: usize, record: bool) -> Result<(), EstimationError> {
        let dim = self.model.layout.dim();
        let n = self.model.layout.quadrotors();
        let pixel = !self.model.measurement.sensor.is_position();
        for idx in 0..self.queries.pending.len() {
            let Pending { pair, w, record: ri } = self.queries.pending[idx];
            let hj = self.model.measurement.jacobian(pair);
            hj.cov_times_transpose(&self.rollout.cov, &mut self.g.view_mut((0, 0), (dim, 3)));
            if pixel {
                let a = self.information_block(k, pair);
                self.shaped_update(k, pair, a * w, ri, record)?;
                continue;
            }
            // I + w H G and K = w G (I + w H G)⁻¹.
            let mut s = Matrix3::identity();
            for a in 0..3 {
                for (c, sg) in hj.row_entries(a) {
                    for b in 0..3 {
                        s[(a, b)] += w * sg * self.g[(c, b)];
                    }
                }
            }
            let Some(s_inv) = s.try_inverse() else {
                return Err(EstimationError::NotFinite {
                    what: format!("the planner's update {} at horizon step {}", pair, k + 1),
                });
            };
            // p ← K = w G S⁻¹; Σ ← Σ − K Gᵀ.
            self.p.gemm(w, &self.g, &s_inv, 0.0);
            // Three rank-1 updates (measured as fast as one matrixmultiply rank-3 product).
            for a in 0..3 {
                self.rollout.cov.ger(-1.0, &self.p.column(a), &self.g.column(a), 1.0);
            }
            if record {
                // Room at first for ~8 updates per quadrotor and step (most pairs are pruned;
                // reserving every pair would be n² columns), then geometric growth.
                let h = self.rollout.means.len().saturating_sub(1).max(1);
                self.tape.push_m(ri, &self.p, w, 3 * 8 * n.max(1) * h);
            }
        }
        self.tape.step_info.push(None);
        Ok(())
    }

    /// A pixel model's information block A(Δ) of `pair` at the means of horizon step `k + 1`
    /// (MODEL.md §3.1).
    pub(super) fn information_block(&self, k: usize, pair: Pair) -> Matrix3<f64> {
        let mm = &self.model.measurement;
        let rel = mm.relative(&self.rollout.means[k + 1], pair);
        mm.sensor.information(&rel, &mm.noise).map_or_else(Matrix3::zeros, |(a, _)| a)
    }

    /// One update with a general information block W = w·A (a pixel model, MODEL.md §3.1),
    /// `self.g` holding G = Σ H_posᵀ: with C = H_pos G, K = G (I + W C)⁻¹ W (valid for a
    /// singular W), Σ ← Σ − K Gᵀ; the tape keeps M = Σ' H_posᵀ = G − K C (then K = M W).
    fn shaped_update(
        &mut self,
        k: usize,
        pair: Pair,
        info: Matrix3<f64>,
        ri: usize,
        record: bool,
    ) -> Result<(), EstimationError> {
        let (dim, n) = (self.model.layout.dim(), self.model.layout.quadrotors());
        let hj = self.model.measurement.jacobian(pair);
        let c = hj.innovation(&self.g, 0.0);
        let Some(s_inv) = (Matrix3::identity() + info * c).try_inverse() else {
            return Err(EstimationError::NotFinite {
                what: format!("the planner's update {} at horizon step {}", pair, k + 1),
            });
        };
        self.p.gemm(1.0, &self.g, &(s_inv * info), 0.0);
        for a in 0..3 {
            self.rollout.cov.ger(-1.0, &self.p.column(a), &self.g.column(a), 1.0);
        }
        if record {
            // M = G − K C, into `g` (no longer needed).
            self.g.gemm(-1.0, &self.p, &c, 1.0);
            let h = self.rollout.means.len().saturating_sub(1).max(1);
            self.tape.push_m(ri, &self.g, 1.0, 3 * 8 * n.max(1) * h);
        }
        debug_assert_eq!(self.g.nrows(), dim);
        Ok(())
    }

    /// Applies every pending measurement of horizon step `k + 1` at once in information form,
    /// Σ' = (Σ⁻¹ + Σ_m w_m H_mᵀ H_m)⁻¹, keeping Σ⁻¹ and Σ' for the adjoint.
    pub(super) fn information_update(&mut self, k: usize) -> Result<(), EstimationError> {
        let dim = self.model.layout.dim();
        if self.tape.info.len() <= self.tape.info_used {
            self.tape.info.push((DMatrix::zeros(dim, dim), DMatrix::zeros(dim, dim)));
        }
        let slot = self.tape.info_used;
        let (mut prior_inv, mut post) = std::mem::take(&mut self.tape.info[slot]);
        if prior_inv.nrows() != dim {
            prior_inv = DMatrix::zeros(dim, dim);
            post = DMatrix::zeros(dim, dim);
        }
        let not_pd = |what: &str| EstimationError::NotPositiveDefinite {
            stage: format!("the planner's {what} at horizon step {} (information form)", k + 1),
        };
        // The first step's prediction does not depend on the controls (only the means do): every
        // evaluation of one plan inverts the same matrix, so its inverse is kept.
        match &mut self.tape.first_prior {
            Some((cov, inv)) if k == 0 && *cov == self.rollout.cov => prior_inv.copy_from(inv),
            cache => {
                Self::pass_inverse(&mut self.axes, &self.rollout.cov, &mut prior_inv)
                    .ok_or_else(|| not_pd("prediction"))?;
                if k == 0 {
                    *cache = Some((self.rollout.cov.clone(), prior_inv.clone()));
                }
            }
        }
        // The information matrix Σ⁻¹ + Σ_m w_m H_mᵀ H_m, built in `post`.
        post.copy_from(&prior_inv);
        let pixel = !self.model.measurement.sensor.is_position();
        for m in &self.queries.pending {
            let hj = self.model.measurement.jacobian(m.pair);
            if pixel {
                let shape = self.information_block(k, m.pair);
                // H_posᵀ (w A) H_pos.
                for a in 0..3 {
                    for (c1, s1) in hj.row_entries(a) {
                        for b in 0..3 {
                            for (c2, s2) in hj.row_entries(b) {
                                post[(c1, c2)] += m.w * shape[(a, b)] * s1 * s2;
                            }
                        }
                    }
                }
                continue;
            }
            for a in 0..3 {
                for (c1, s1) in hj.row_entries(a) {
                    for (c2, s2) in hj.row_entries(a) {
                        post[(c1, c2)] += m.w * s1 * s2;
                    }
                }
            }
        }
        Self::pass_inverse(&mut self.axes, &post, &mut self.rollout.cov).ok_or_else(|| not_pd("update"))?;
        symmetrize(&mut self.rollout.cov);
        post.copy_from(&self.rollout.cov);
        self.tape.info[slot] = (prior_inv, post);
        self.tape.step_info.push(Some(slot));
        self.tape.info_used += 1;
        Ok(())
    }
}
