//! The adjoint pass: the gradient of the cost with respect to every position the forward pass
//! depended on, with Λ dense or in low-rank form, and the coverage term's gradient.

use super::*;

/// The adjoint's workspace: Λ dense or in low-rank form, and the gradient it produces.
#[derive(Debug, Clone)]
pub(super) struct AdjointWork {
    /// Λ = ∂J/∂Σ, dense (dim × dim).
    pub(super) lambda: DMatrix<f64>,
    /// A dim × dim product scratch of the dense form.
    pub(super) scratch: DMatrix<f64>,
    /// The low-rank adjoint Λ = L diag(s) Lᵀ: L (dim × r), its image Σ'L in an information
    /// step, and s.
    pub(super) low_l: DMatrix<f64>,
    pub(super) low_q: DMatrix<f64>,
    pub(super) low_s: Vec<f64>,
    /// Mᵀ L of one rank-3 update (3 × r).
    pub(super) low_t: DMatrix<f64>,
    /// ∂J/∂p_i(k), entry k · n + i.
    pub(super) position_grad: Vec<Vector3<f64>>,
    /// Per pair of [`BeliefPropagator::pairs`], the size of its share of the last backward
    /// pass's gradient, filled only while `ranking` ([`super::freezing`]).
    pub(super) sensitivity: Vec<f64>,
    pub(super) ranking: bool,
}

impl AdjointWork {
    pub(super) fn new(dim: usize) -> Self {
        Self {
            lambda: DMatrix::zeros(dim, dim),
            scratch: DMatrix::zeros(dim, dim),
            low_l: DMatrix::zeros(dim, 0),
            low_q: DMatrix::zeros(dim, 0),
            low_s: Vec::new(),
            low_t: DMatrix::zeros(3, 0),
            position_grad: Vec::new(),
            sensitivity: Vec::new(),
            ranking: false,
        }
    }
}

impl BeliefPropagator {
    /// Gradient of J = Σ_k Σ_j `weights[k·m + j]` · tr(C_j Σ_k) + `quad_weights[k]` ·
    /// Σ_i tr(Σ_{p_i}(k)) + Σ_j `miss_weights[k·m + j]` · P_miss,j(k) (m targets; with one,
    /// entry k is step k) with respect to every quadrotor position of the last recorded forward
    /// pass: entry `k * n + i` is ∂J/∂p_i(k), k = 0…h. `quad_weights` and `miss_weights` may
    /// be empty (no such term).
    pub fn backward(&mut self, weights: &[f64], quad_weights: &[f64], miss_weights: &[f64]) -> &[Vector3<f64>] {
        let (n, dim, m) = (self.model.layout.quadrotors(), self.model.layout.dim(), self.model.layout.targets());
        let h = self.rollout.means.len() - 1;
        assert_eq!(weights.len(), (h + 1) * m, "one weight per step 0…h and target");
        assert!(quad_weights.is_empty() || quad_weights.len() == h + 1, "one quadrotor weight per step 0…h");
        assert!(
            miss_weights.is_empty() || miss_weights.len() == (h + 1) * m,
            "one coverage weight per step 0…h and target"
        );
        self.adjoint.position_grad.clear();
        self.adjoint.position_grad.resize((h + 1) * n, Vector3::zeros());
        self.adjoint.sensitivity.clear();
        if self.adjoint.ranking {
            self.adjoint.sensitivity.resize(self.selection.pairs.len(), 0.0);
        }
        let weighted = |w: &[f64], k: usize| w.get(k).is_some_and(|&v| v != 0.0);
        let rank: usize = (1..=h)
            .map(|k| {
                (0..m).filter(|j| weighted(weights, k * m + j)).map(|j| self.target_rows(j).1).sum::<usize>()
                    + if weighted(quad_weights, k) { 3 * n } else { 0 }
            })
            .sum();
        let low_rank = match self.options.adjoint {
            AdjointForm::Dense => false,
            AdjointForm::LowRank => true,
            AdjointForm::Auto => dim >= LOW_RANK_MIN_DIM && rank * LOW_RANK_DIM_PER_COLUMN <= dim,
        };
        if self.axes.as_ref().is_some_and(|a| a.active) {
            self.backward_axes(weights, quad_weights);
        } else if low_rank {
            self.backward_low_rank(weights, quad_weights, rank);
        } else {
            self.backward_dense(weights, quad_weights);
        }
        if !miss_weights.is_empty() {
            self.coverage_gradient(miss_weights);
        }
        &self.adjoint.position_grad
    }

    /// The offset of target `j`'s block and the number of its entries the trace covers.
    pub(super) fn target_rows(&self, j: usize) -> (usize, usize) {
        let layout = &self.model.layout;
        let block = match self.options.target_block {
            TargetBlock::Full => layout.target_dim(j),
            TargetBlock::Position => 2,
        };
        (layout.target(j), block)
    }

    /// The adjoint pass of a forward pass split by axis (MODEL.md §13.7): Λ dense per axis.
    fn backward_axes(&mut self, weights: &[f64], quad_weights: &[f64]) {
        let (m, h) = (self.model.layout.targets(), self.rollout.means.len() - 1);
        let mut axes = self.axes.take().expect("a split pass has its axis blocks");
        axes.clear_adjoint();
        let mut r = self.tape.records.len();
        for k in (1..=h).rev() {
            for j in 0..m {
                let (t, block) = self.target_rows(j);
                for a in 0..block {
                    axes.seed(t + a, weights[k * m + j]);
                }
            }
            if let Some(&wq) = quad_weights.get(k) {
                axes.seed_quadrotors(wq);
            }
            let records = self.tape.step_records(r, k);
            r = records.start;
            for ri in records.rev() {
                let rec = self.tape.records[ri];
                let hj = self.model.measurement.jacobian(rec.pair);
                let dj_dw = axes.adjoint_update(&hj, rec.w, ri);
                self.accumulate(k, &rec, dj_dw);
            }
            axes.adjoint_predict();
        }
        self.axes = Some(axes);
    }

    /// The adjoint pass with Λ dense ([`AdjointForm::Dense`]).
    fn backward_dense(&mut self, weights: &[f64], quad_weights: &[f64]) {
        let pixel = !self.model.measurement.sensor.is_position();
        let (n, m, h) = (self.model.layout.quadrotors(), self.model.layout.targets(), self.rollout.means.len() - 1);
        self.adjoint.lambda.fill(0.0);
        let dim = self.model.layout.dim();
        let mut r = self.tape.records.len();
        for k in (1..=h).rev() {
            for j in 0..m {
                let (t, block) = self.target_rows(j);
                for a in 0..block {
                    self.adjoint.lambda[(t + a, t + a)] += weights[k * m + j];
                }
            }
            if let Some(&wq) = quad_weights.get(k) {
                for a in 0..3 * n {
                    self.adjoint.lambda[(a, a)] += wq;
                }
            }
            // The records of step k (the tape holds them in step order); an information-form
            // step reads them without tape columns, a sequential one with.
            let records = self.tape.step_records(r, k);
            r = records.start;
            if let Some(slot) = self.tape.step_info[k - 1] {
                // Information-form step: with B = Σ' Λ Σ', ∂J/∂w_m = −tr(H_m B H_mᵀ) and
                // Λ ← Σ⁻¹ B Σ⁻¹ (from dΣ' = Σ'Σ⁻¹ dΣ Σ⁻¹Σ' − Σ' dY Σ', Y = Σ_m w_m H_mᵀH_m).
                matmul(&mut self.adjoint.scratch, &self.adjoint.lambda, &self.tape.info[slot].1);
                matmul(&mut self.adjoint.lambda, &self.tape.info[slot].1, &self.adjoint.scratch);
                for r in records.clone().rev() {
                    let rec = self.tape.records[r];
                    let hj = self.model.measurement.jacobian(rec.pair);
                    if pixel {
                        // ∂J/∂W = −H B Hᵀ (3 × 3).
                        let lambda = &self.adjoint.lambda;
                        let hbh = Matrix3::from_fn(|a, b| {
                            hj.row_entries(a)
                                .map(|(c1, s1)| {
                                    hj.row_entries(b).map(|(c2, s2)| s1 * s2 * lambda[(c1, c2)]).sum::<f64>()
                                })
                                .sum()
                        });
                        self.accumulate_shaped(k, &rec, &(-hbh));
                        continue;
                    }
                    let mut hbh = 0.0;
                    for a in 0..3 {
                        for (c1, s1) in hj.row_entries(a) {
                            for (c2, s2) in hj.row_entries(a) {
                                hbh += s1 * s2 * self.adjoint.lambda[(c1, c2)];
                            }
                        }
                    }
                    self.accumulate(k, &rec, -hbh);
                }
                matmul(&mut self.adjoint.scratch, &self.adjoint.lambda, &self.tape.info[slot].0);
                matmul(&mut self.adjoint.lambda, &self.tape.info[slot].0, &self.adjoint.scratch);
                symmetrize(&mut self.adjoint.lambda);
            } else {
                for r in records.rev() {
                    let rec = self.tape.records[r];
                    let m = self.tape.m(r);
                    // P = Λ M, ∂J/∂w = −tr(Mᵀ Λ M).
                    self.p.gemm(1.0, &self.adjoint.lambda, &m, 0.0);
                    let mut tm = Matrix3::from_fn(|a, b| m.column(a).dot(&self.p.column(b)));
                    let dj_dw = -tm.trace();
                    // Λ ← (I − wMH)ᵀ Λ (I − wMH) = Λ − w HᵀPᵀ − w P H + w² Hᵀ (MᵀP) H.
                    let hj = self.model.measurement.jacobian(rec.pair);
                    let mut w = rec.w;
                    if pixel {
                        // K = M W, W = w A: ∂J/∂W = −MᵀΛM, and the same Λ ← (I − KH)ᵀ Λ (I − KH)
                        // with P W and W (MᵀΛM) W in place of w P and w² MᵀΛM.
                        let a = self.accumulate_shaped(k, &rec, &(-tm));
                        let wa = a * w;
                        let dim = self.p.nrows();
                        for i in 0..dim {
                            let row = self.p.fixed_view::<1, 3>(i, 0) * wa;
                            self.p.fixed_view_mut::<1, 3>(i, 0).copy_from(&row);
                        }
                        tm = wa * tm * wa;
                        w = 1.0;
                    }
                    debug_assert_eq!(self.p.nrows(), dim);
                    for a in 0..3 {
                        for (c, s) in hj.row_entries(a) {
                            let pa = self.p.column(a);
                            let mut col = self.adjoint.lambda.column_mut(c);
                            col.axpy(-w * s, &pa, 1.0);
                            // Row c, strided in the column-major storage (Λ[(c, i)] for every i).
                            let ws = w * s;
                            let row = self.adjoint.lambda.as_mut_slice()[c..].iter_mut().step_by(dim);
                            for (x, &pv) in row.zip(&self.p.as_slice()[a * dim..(a + 1) * dim]) {
                                *x -= ws * pv;
                            }
                        }
                    }
                    for a in 0..3 {
                        for (c1, s1) in hj.row_entries(a) {
                            for b in 0..3 {
                                for (c2, s2) in hj.row_entries(b) {
                                    self.adjoint.lambda[(c1, c2)] += w * w * s1 * s2 * tm[(a, b)];
                                }
                            }
                        }
                    }
                    if !pixel {
                        self.accumulate(k, &rec, dj_dw);
                    }
                }
            }
            self.model.dynamics.adjoint_covariance_in_place(&mut self.adjoint.lambda);
        }
    }

    /// The adjoint pass with Λ = L diag(s) Lᵀ ([`AdjointForm::LowRank`], MODEL.md §13.6).
    ///
    /// Every operation of the pass maps Λ to Mᵀ Λ M for some M (an update, a prediction) or
    /// adds weighted diagonal entries (the cost's weights at a step). So L ← Mᵀ L and s never
    /// changes; a weight at step k fills one more column of L with a unit vector. Columns not
    /// yet filled are zero and stay zero. `rank` is the number of columns all steps need.
    fn backward_low_rank(&mut self, weights: &[f64], quad_weights: &[f64], rank: usize) {
        let pixel = !self.model.measurement.sensor.is_position();
        let layout = &self.model.layout;
        let (n, m, h, dim) = (layout.quadrotors(), layout.targets(), self.rollout.means.len() - 1, layout.dim());
        if self.adjoint.low_l.ncols() != rank || self.adjoint.low_l.nrows() != dim {
            self.adjoint.low_l = DMatrix::zeros(dim, rank);
            self.adjoint.low_q = DMatrix::zeros(dim, rank);
        } else {
            self.adjoint.low_l.fill(0.0);
        }
        if self.adjoint.low_t.ncols() != rank {
            self.adjoint.low_t = DMatrix::zeros(3, rank);
        }
        let mut s = std::mem::take(&mut self.adjoint.low_s);
        s.clear();
        let mut r = self.tape.records.len();
        for k in (1..=h).rev() {
            let mut add = |entry: usize, weight: f64, l: &mut DMatrix<f64>| {
                l[(entry, s.len())] = 1.0;
                s.push(weight);
            };
            for j in 0..m {
                let w = weights[k * m + j];
                if w != 0.0 {
                    let (t, block) = self.target_rows(j);
                    for a in 0..block {
                        add(t + a, w, &mut self.adjoint.low_l);
                    }
                }
            }
            if let Some(&wq) = quad_weights.get(k).filter(|w| **w != 0.0) {
                for a in 0..3 * n {
                    add(a, wq, &mut self.adjoint.low_l);
                }
            }
            // The records of step k (the tape holds them in step order); an information-form
            // step reads them without tape columns, a sequential one with.
            let records = self.tape.step_records(r, k);
            r = records.start;
            if let Some(slot) = self.tape.step_info[k - 1] {
                // Q = Σ' L: B = Σ'ΛΣ' = Q diag(s) Qᵀ, ∂J/∂w_m = −Σ_j s_j ‖H_m q_j‖², L ← Σ⁻¹ Q.
                matmul(&mut self.adjoint.low_q, &self.tape.info[slot].1, &self.adjoint.low_l);
                for r in records.clone().rev() {
                    let rec = self.tape.records[r];
                    let hj = self.model.measurement.jacobian(rec.pair);
                    if pixel {
                        // ∂J/∂W = −H B Hᵀ = −Σ_j s_j (H q_j)(H q_j)ᵀ.
                        let mut hbh = Matrix3::zeros();
                        for (j, &sj) in s.iter().enumerate() {
                            let hq = Vector3::from_fn(|a, _| {
                                hj.row_entries(a).map(|(c, sc)| sc * self.adjoint.low_q[(c, j)]).sum::<f64>()
                            });
                            hbh += hq * hq.transpose() * sj;
                        }
                        self.accumulate_shaped(k, &rec, &(-hbh));
                        continue;
                    }
                    let mut hbh = 0.0;
                    for a in 0..3 {
                        for (j, &sj) in s.iter().enumerate() {
                            let hq: f64 = hj.row_entries(a).map(|(c, sc)| sc * self.adjoint.low_q[(c, j)]).sum();
                            hbh += sj * hq * hq;
                        }
                    }
                    self.accumulate(k, &rec, -hbh);
                }
                matmul(&mut self.adjoint.low_l, &self.tape.info[slot].0, &self.adjoint.low_q);
            } else {
                for r in records.rev() {
                    let rec = self.tape.records[r];
                    let m = self.tape.m(r);
                    // T = Mᵀ L (3 × r): ∂J/∂w = −tr(Mᵀ Λ M) = −Σ_j s_j ‖T_j‖², L ← L − w Hᵀ T.
                    self.adjoint.low_t.gemm_tr(1.0, &m, &self.adjoint.low_l, 0.0);
                    let dj_dw = -s
                        .iter()
                        .enumerate()
                        .map(|(j, sj)| sj * self.adjoint.low_t.column(j).norm_squared())
                        .sum::<f64>();
                    let hj = self.model.measurement.jacobian(rec.pair);
                    let mut w = rec.w;
                    if pixel {
                        // ∂J/∂W = −Σ_j s_j T_j T_jᵀ; L ← L − Hᵀ (W T), W = w A.
                        let mut gamma = Matrix3::zeros();
                        for (j, &sj) in s.iter().enumerate() {
                            let t = self.adjoint.low_t.fixed_view::<3, 1>(0, j);
                            gamma -= t * t.transpose() * sj;
                        }
                        let a = self.accumulate_shaped(k, &rec, &gamma);
                        let wa = a * w;
                        for j in 0..rank {
                            let t = wa * self.adjoint.low_t.fixed_view::<3, 1>(0, j);
                            self.adjoint.low_t.fixed_view_mut::<3, 1>(0, j).copy_from(&t);
                        }
                        w = 1.0;
                    }
                    for a in 0..3 {
                        for (c, sc) in hj.row_entries(a) {
                            for j in 0..rank {
                                self.adjoint.low_l[(c, j)] -= w * sc * self.adjoint.low_t[(a, j)];
                            }
                        }
                    }
                    if !pixel {
                        self.accumulate(k, &rec, dj_dw);
                    }
                }
            }
            self.model.dynamics.adjoint_columns_in_place(&mut self.adjoint.low_l);
        }
        self.adjoint.low_s = s;
    }

    /// Adds ∂(Σ_k Σ_j c_kj P_miss,j(k))/∂positions into the position gradient.
    fn coverage_gradient(&mut self, miss_weights: &[f64]) {
        let m = self.model.layout.targets();
        let mut start = 0;
        while start < self.tape.records.len() {
            let k = self.tape.records[start].step;
            let end = start + self.tape.records[start..].iter().take_while(|r| r.step == k).count();
            for r in start..end {
                let rec = self.tape.records[r];
                let Entity::Target(j) = rec.pair.observed else { continue };
                let c = miss_weights[k * m + j];
                if c == 0.0 {
                    continue;
                }
                let others: f64 = self.tape.records[start..end]
                    .iter()
                    .enumerate()
                    .filter(|(o, x)| start + o != r && x.pair.observed == rec.pair.observed)
                    .map(|(_, x)| 1.0 - x.delta)
                    .product();
                self.accumulate_sd(k, &rec, -c * others * rec.ddelta);
                self.accumulate_rel(k, &rec, rec.ddelta_rel * (-c * others));
            }
            start = end;
        }
    }

    /// Adds `dj_dsd` · ∂sd/∂positions of record `rec` at step `k`.
    fn accumulate_sd(&mut self, k: usize, rec: &Record, dj_dsd: f64) {
        let n = self.model.layout.quadrotors();
        let g = &mut self.adjoint.position_grad[k * n..(k + 1) * n];
        if let Observer::Quadrotor(i) = rec.pair.observer {
            g[i] += rec.sd_grad.camera * dj_dsd;
        }
        if let Entity::Quadrotor(j) = rec.pair.observed {
            g[j] += rec.sd_grad.observed * dj_dsd;
        }
        for (o, grad) in rec.sd_grad.occluders {
            if o != NO_OCCLUDER {
                g[o] += grad * dj_dsd;
            }
        }
    }

    /// Adds `grad` = ∂J/∂(observed − camera) of record `rec` at step `k` (the footprint factor's
    /// path).
    fn accumulate_rel(&mut self, k: usize, rec: &Record, grad: Vector3<f64>) {
        let n = self.model.layout.quadrotors();
        let g = &mut self.adjoint.position_grad[k * n..(k + 1) * n];
        if let Observer::Quadrotor(i) = rec.pair.observer {
            g[i] -= grad;
        }
        if let Entity::Quadrotor(j) = rec.pair.observed {
            g[j] += grad;
        }
    }

    /// Adds the gradient of a record whose information is W = w·A(Δ) (a pixel model), given
    /// `gamma` = ∂J/∂W: ∂J/∂w = ⟨Γ, A⟩ through every path of w (availability, footprint), and
    /// w·⟨Γ, ∂A/∂Δ_c⟩ through Δ = observed − camera. Returns A (what the sequential adjoint
    /// needs next, computed once).
    fn accumulate_shaped(&mut self, k: usize, rec: &Record, gamma: &Matrix3<f64>) -> Matrix3<f64> {
        let mm = &self.model.measurement;
        // A pixel record keeps Δ in `dd_dobs` (queries.rs).
        let (a, da) =
            mm.sensor.information(&rec.dd_dobs, &mm.noise).unwrap_or((Matrix3::zeros(), [Matrix3::zeros(); 3]));
        let dj_dw = gamma.component_mul(&a).sum();
        let grad = Vector3::from_fn(|c, _| gamma.component_mul(&da[c]).sum()) * rec.w;
        self.accumulate_rel(k, rec, grad);
        self.accumulate(k, rec, dj_dw);
        a
    }

    fn accumulate(&mut self, k: usize, rec: &Record, dj_dw: f64) {
        // The size of this measurement's share of the gradient: |∂J/∂w| times the size of w's
        // gradient with respect to the positions it moves with (the freezing's ranking).
        if self.adjoint.ranking {
            self.adjoint.sensitivity[rec.index] += dj_dw.abs()
                * ((rec.dw_dsd.abs()
                    * (rec.sd_grad.camera.norm()
                        + rec.sd_grad.observed.norm()
                        + rec.sd_grad.occluders.iter().map(|o| o.1.norm()).sum::<f64>()))
                    + 2.0 * rec.dw_dd.abs() * rec.dd_dobs.norm()
                    + rec.dw_drel.norm());
        }
        if rec.dw_drel != Vector3::zeros() {
            self.accumulate_rel(k, rec, rec.dw_drel * dj_dw);
        }
        let n = self.model.layout.quadrotors();
        let dj_dd = dj_dw * rec.dw_dd;
        let dj_dsd = dj_dw * rec.dw_dsd;
        let g = &mut self.adjoint.position_grad[k * n..(k + 1) * n];
        if let Observer::Quadrotor(i) = rec.pair.observer {
            g[i] += rec.sd_grad.camera * dj_dsd - rec.dd_dobs * dj_dd;
        }
        if let Entity::Quadrotor(j) = rec.pair.observed {
            g[j] += rec.sd_grad.observed * dj_dsd + rec.dd_dobs * dj_dd;
        }
        for (o, grad) in rec.sd_grad.occluders {
            if o != NO_OCCLUDER {
                g[o] += grad * dj_dsd;
            }
        }
    }
}
