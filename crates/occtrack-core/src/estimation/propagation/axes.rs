//! The pass with the covariance split by axis (MODEL.md §13.7): with position fixes, whose
//! noise is isotropic and whose Jacobian row a touches only axis-a entries, and motion models
//! that move each axis on its own, Σ never couples the x, y and z entries of the state. Ordered
//! by axis it is block diagonal,
//!
//! ```text
//! Σ = diag(Σ_x, Σ_y, Σ_z),   Σ_x over (p_1x … p_nx, x_1, vx_1, [ax_1], …),   Σ_z over (p_1z … p_nz),
//! ```
//!
//! and stays so: a prediction maps each block by its own F_a and Q_a, and a measurement's
//! rank-3 update is one rank-1 update per axis, Σ_a ← Σ_a − k gᵀ with g = Σ_a h_aᵀ,
//! s = 1 + w h_a g, k = w g / s (h_a: the measurement's row for axis a, one or two entries ±1).
//! The adjoint Λ has the same structure (its seeds are diagonal, and every map of the pass
//! keeps it), so each record's ∂J/∂w = −Σ_a m_aᵀ Λ_a m_a with m_a = Σ'_a h_aᵀ = g / s, and
//! Λ_a ← (I − w m_a h_a)ᵀ Λ_a (I − w m_a h_a). The blocks have about n entries each against the
//! joint 3n + 4, so a pass costs about a ninth of the flops and a third of the memory of the
//! joint one, with the same Σ_k, traces and gradients up to round-off (a test compares the two).
//!
//! Whether it applies is checked, never assumed: the model's sensor must give position fixes,
//! every target block's F and Q must have no entry between axes ([`AxisSplit::new`]), and the
//! start covariance must have none either, exactly ([`AxisSplit::load`]; the filter's updates
//! with position fixes keep those entries exact zeros). Otherwise the joint pass runs.

use nalgebra::{DMatrix, DVector};

use super::*;

/// One target block's share of one axis: its rows at `offset` of the axis block, its transition
/// F_a (k × k, k ≤ 3) and noise Q_a.
#[derive(Debug, Clone)]
struct AxisMotion {
    offset: usize,
    k: usize,
    f: [[f64; 3]; 3],
    q: [[f64; 3]; 3],
}

/// The axis-split workspace of a [`BeliefPropagator`].
#[derive(Debug, Clone)]
pub(super) struct AxisSplit {
    /// Per joint index: its axis and its index in that axis's block.
    place: Vec<(usize, usize)>,
    /// Per axis: the joint indices of its block, in order (quadrotors first).
    rows: [Vec<usize>; 3],
    /// Per axis: the target blocks' shares.
    motion: [Vec<AxisMotion>; 3],
    /// (σ_v Δt)², the quadrotors' position noise per axis and step.
    qv: f64,
    /// Quadrotors (the first n entries of every axis block).
    n: usize,
    /// Σ_a, the running covariance of each axis.
    cov: [DMatrix<f64>; 3],
    /// Λ_a, the adjoint of each axis.
    lambda: [DMatrix<f64>; 3],
    /// g = Σ_a h_aᵀ of one update, then P = Λ_a m_a in the adjoint.
    work: [DVector<f64>; 3],
    /// The tape: per record, m_a of the three axes one after the other (an axis a
    /// measurement does not see has no entries and an empty m_a).
    m: Vec<f64>,
    /// Per record, where its m's start in `m` (usize::MAX: not recorded).
    m_at: Vec<usize>,
    /// Whether the last forward pass ran split (the adjoint then reads this tape).
    pub(super) active: bool,
    /// Whether the last forward pass, not split, started from a covariance with no entry
    /// between axes: its information-form inverses then go axis by axis
    /// ([`Self::spd_inverse_by_axis`]).
    pub(super) inverse_by_axis: bool,
}

/// The row of one measurement for axis `a`: up to two (index in the axis block, sign) entries.
type AxisRow = ([(usize, f64); 2], usize);

impl AxisSplit {
    /// The split for `model`, or `None` when its structure does not allow it (a sensor other
    /// than position fixes, or a motion model that couples axes).
    pub(super) fn new(model: &JointModel) -> Option<Self> {
        if !model.measurement.sensor.is_position() {
            return None;
        }
        let layout = &model.layout;
        let (n, dim) = (layout.quadrotors(), layout.dim());
        let mut place = vec![(usize::MAX, usize::MAX); dim];
        let mut rows: [Vec<usize>; 3] = Default::default();
        for i in 0..n {
            for (a, r) in rows.iter_mut().enumerate() {
                place[layout.quadrotor(i) + a] = (a, r.len());
                r.push(layout.quadrotor(i) + a);
            }
        }
        let mut motion: [Vec<AxisMotion>; 3] = Default::default();
        for j in 0..layout.targets() {
            let (t, d) = (layout.target(j), layout.target_dim(j));
            let discrete = model.dynamics.target_discrete(j);
            let (f, q) = (&discrete.transition, &discrete.process_noise);
            // The block is [x, y, vx, vy, (ax, ay)]: local index l lies on axis l mod 2.
            for r in 0..d {
                for c in 0..d {
                    if r % 2 != c % 2 && (f[(r, c)] != 0.0 || q[(r, c)] != 0.0) {
                        return None;
                    }
                }
            }
            for a in 0..2 {
                let local: Vec<usize> = (a..d).step_by(2).collect();
                let k = local.len();
                if k > 3 {
                    return None;
                }
                let mut share = AxisMotion { offset: rows[a].len(), k, f: [[0.0; 3]; 3], q: [[0.0; 3]; 3] };
                for (r, &lr) in local.iter().enumerate() {
                    for (c, &lc) in local.iter().enumerate() {
                        share.f[r][c] = f[(lr, lc)];
                        share.q[r][c] = q[(lr, lc)];
                    }
                    place[t + lr] = (a, rows[a].len());
                    rows[a].push(t + lr);
                }
                motion[a].push(share);
            }
        }
        if place.iter().any(|p| p.0 == usize::MAX) {
            return None;
        }
        let sizes = [rows[0].len(), rows[1].len(), rows[2].len()];
        Some(Self {
            place,
            motion,
            qv: (model.dynamics.sigma_v * model.dynamics.dt).powi(2),
            n,
            cov: sizes.map(|b| DMatrix::zeros(b, b)),
            lambda: sizes.map(|b| DMatrix::zeros(b, b)),
            work: sizes.map(DVector::zeros),
            rows,
            m: Vec::new(),
            m_at: Vec::new(),
            active: false,
            inverse_by_axis: false,
        })
    }

    /// The largest axis block (the x and y blocks: n plus the targets' per-axis entries).
    pub(super) fn block_size(&self) -> usize {
        self.rows.iter().map(Vec::len).max().unwrap_or(0)
    }

    /// Loads the axis blocks from the joint `cov`; false (nothing loaded) when `cov` has a
    /// nonzero entry between two axes.
    pub(super) fn load(&mut self, cov: &DMatrix<f64>) -> bool {
        if !self.block_diagonal(cov) {
            return false;
        }
        for a in 0..3 {
            let (rows, block) = (&self.rows[a], &mut self.cov[a]);
            for (c, &jc) in rows.iter().enumerate() {
                for (r, &jr) in rows.iter().enumerate() {
                    block[(r, c)] = cov[(jr, jc)];
                }
            }
        }
        self.m.clear();
        self.m_at.clear();
        true
    }

    /// Whether the joint `cov` has no nonzero entry between two axes.
    pub(super) fn block_diagonal(&self, cov: &DMatrix<f64>) -> bool {
        let dim = cov.nrows();
        (0..dim).all(|c| {
            let (col, ac) = (cov.column(c), self.place[c].0);
            (0..dim).all(|r| self.place[r].0 == ac || col[r] == 0.0)
        })
    }

    /// The inverse of the joint symmetric positive definite `a`, which has no entry between
    /// two axes, into `out`: one Cholesky inverse per axis block (the inverse of a block
    /// diagonal matrix is the block diagonal of the blocks' inverses), about a ninth of the
    /// flops of the joint one. The information form's two inverses per horizon step use it for
    /// teams too large for the split pass (MODEL.md §13.7). The axis blocks' workspaces (idle
    /// outside a split pass) hold the blocks. `None` if a block is not positive definite.
    pub(super) fn spd_inverse_by_axis(&mut self, a: &DMatrix<f64>, out: &mut DMatrix<f64>) -> Option<()> {
        out.fill(0.0);
        for axis in 0..3 {
            let (rows, block, inverse) = (&self.rows[axis], &mut self.cov[axis], &mut self.lambda[axis]);
            if rows.is_empty() {
                continue;
            }
            for (c, &jc) in rows.iter().enumerate() {
                for (r, &jr) in rows.iter().enumerate() {
                    block[(r, c)] = a[(jr, jc)];
                }
            }
            spd_inverse(block, inverse)?;
            for (c, &jc) in rows.iter().enumerate() {
                for (r, &jr) in rows.iter().enumerate() {
                    out[(jr, jc)] = inverse[(r, c)];
                }
            }
        }
        Some(())
    }

    /// Σ_a ← F_a Σ_a F_aᵀ + Q_a for every axis.
    pub(super) fn predict(&mut self) {
        for a in 0..3 {
            let cov = &mut self.cov[a];
            for mo in &self.motion[a] {
                transform(cov, mo, false);
            }
            for i in 0..self.n {
                cov[(i, i)] += self.qv;
            }
            for mo in &self.motion[a] {
                for r in 0..mo.k {
                    for c in 0..mo.k {
                        cov[(mo.offset + r, mo.offset + c)] += mo.q[r][c];
                    }
                }
            }
        }
    }

    /// The row of `jacobian` for axis `a` in the axis block's indices.
    fn row(&self, jacobian: &crate::model::SparseJacobian, a: usize) -> AxisRow {
        let mut row = ([(0, 0.0); 2], 0);
        for (c, s) in jacobian.row_entries(a) {
            let (axis, i) = self.place[c];
            debug_assert_eq!(axis, a, "a position fix's row touches its own axis");
            row.0[row.1] = (i, s);
            row.1 += 1;
        }
        row
    }

    /// One measurement with information weight `w`: a rank-1 update per axis; with `record`,
    /// puts its m_a = Σ'_a h_aᵀ on the tape as record `ri`. False if an innovation is not
    /// finite.
    pub(super) fn update(&mut self, jacobian: &crate::model::SparseJacobian, w: f64, ri: usize, record: bool) -> bool {
        if record {
            if self.m_at.len() <= ri {
                self.m_at.resize(ri + 1, usize::MAX);
            }
            self.m_at[ri] = self.m.len();
        }
        for a in 0..3 {
            let row = self.row(jacobian, a);
            if row.1 == 0 {
                continue;
            }
            let b = self.cov[a].nrows();
            let (data, g) = (self.cov[a].as_mut_slice(), self.work[a].as_mut_slice());
            // g = Σ_a h_aᵀ (a signed sum of one or two columns), hg = h_a g.
            row_times(data, b, row, g);
            let hg = row_dot(row, g);
            let s = 1.0 + w * hg;
            if !(s.is_finite() && s > 0.0) {
                return false;
            }
            // Σ_a ← Σ_a − (w/s) g gᵀ, column by column.
            let f = -w / s;
            for (col, &gc) in data.chunks_exact_mut(b).zip(g.iter()) {
                let fc = f * gc;
                for (x, &gr) in col.iter_mut().zip(g.iter()) {
                    *x += fc * gr;
                }
            }
            if record {
                self.m.extend(g.iter().map(|v| v / s));
            }
        }
        true
    }

    /// Restores exact symmetry of every axis block.
    pub(super) fn symmetrize(&mut self) {
        for c in &mut self.cov {
            symmetrize(c);
        }
    }

    /// Σ_i tr(Σ_{p_i}): the first n diagonal entries of every axis.
    pub(super) fn quad_trace(&self) -> f64 {
        self.cov.iter().map(|c| (0..self.n).map(|i| c[(i, i)]).sum::<f64>()).sum()
    }

    /// The sum of the diagonal entries of Σ at the joint indices `first..first + count`.
    pub(super) fn diagonal_sum(&self, first: usize, count: usize) -> f64 {
        (first..first + count)
            .map(|r| {
                let (a, i) = self.place[r];
                self.cov[a][(i, i)]
            })
            .sum()
    }

    /// Whether every axis block is finite.
    pub(super) fn finite(&self) -> bool {
        self.cov.iter().all(|c| c.iter().all(|v| v.is_finite()))
    }

    /// Empties Λ for an adjoint pass.
    pub(super) fn clear_adjoint(&mut self) {
        for l in &mut self.lambda {
            l.fill(0.0);
        }
    }

    /// Λ ← Λ + `weight` at the diagonal entry of joint index `r`.
    pub(super) fn seed(&mut self, r: usize, weight: f64) {
        let (a, i) = self.place[r];
        self.lambda[a][(i, i)] += weight;
    }

    /// Λ ← Λ + `weight` on every quadrotor position's diagonal entry.
    pub(super) fn seed_quadrotors(&mut self, weight: f64) {
        for l in &mut self.lambda {
            for i in 0..self.n {
                l[(i, i)] += weight;
            }
        }
    }

    /// The adjoint of record `ri`'s update (weight `w`): returns ∂J/∂w = −Σ_a m_aᵀ Λ_a m_a and
    /// carries Λ back through the update.
    pub(super) fn adjoint_update(&mut self, jacobian: &crate::model::SparseJacobian, w: f64, ri: usize) -> f64 {
        let mut at = self.m_at[ri];
        let mut dj_dw = 0.0;
        for a in 0..3 {
            let row = self.row(jacobian, a);
            if row.1 == 0 {
                continue;
            }
            let b = self.lambda[a].nrows();
            let (l, p) = (self.lambda[a].as_mut_slice(), self.work[a].as_mut_slice());
            let m = &self.m[at..at + b];
            at += b;
            // P = Λ_a m_a (column by column), tm = m_aᵀ P.
            p.fill(0.0);
            for (col, &mc) in l.chunks_exact(b).zip(m) {
                for (pr, &x) in p.iter_mut().zip(col) {
                    *pr += mc * x;
                }
            }
            let tm: f64 = m.iter().zip(p.iter()).map(|(x, y)| x * y).sum();
            dj_dw -= tm;
            // Λ ← Λ − w hᵀPᵀ − w P h + w² tm hᵀh: the rows and columns of h's entries.
            let (entries, len) = row;
            for &(i, s) in &entries[..len] {
                let ws = w * s;
                for (x, &pv) in l[i * b..(i + 1) * b].iter_mut().zip(p.iter()) {
                    *x -= ws * pv;
                }
                for (c, &pv) in p.iter().enumerate() {
                    l[c * b + i] -= ws * pv;
                }
            }
            for &(i, si) in &entries[..len] {
                for &(j, sj) in &entries[..len] {
                    l[j * b + i] += w * w * si * sj * tm;
                }
            }
        }
        dj_dw
    }

    /// Λ_a ← F_aᵀ Λ_a F_a for every axis: the adjoint of a prediction.
    pub(super) fn adjoint_predict(&mut self) {
        for a in 0..3 {
            for mo in &self.motion[a] {
                transform(&mut self.lambda[a], mo, true);
            }
        }
    }
}

/// out ← Σ_e s_e · column i_e of the b × b column-major `data` (the signed columns of `row`).
fn row_times(data: &[f64], b: usize, row: AxisRow, out: &mut [f64]) {
    let ([(i0, s0), (i1, s1)], len) = row;
    let c0 = &data[i0 * b..(i0 + 1) * b];
    if len == 1 {
        for (o, &x) in out.iter_mut().zip(c0) {
            *o = s0 * x;
        }
    } else {
        let c1 = &data[i1 * b..(i1 + 1) * b];
        for ((o, &x), &y) in out.iter_mut().zip(c0).zip(c1) {
            *o = s0 * x + s1 * y;
        }
    }
}

/// Σ_e s_e v[i_e]: the row `row` times `v`.
fn row_dot(row: AxisRow, v: &[f64]) -> f64 {
    let (entries, len) = row;
    entries[..len].iter().map(|&(i, s)| s * v[i]).sum()
}

/// X ← F X Fᵀ (or, `transposed`, Fᵀ X F) on the rows and columns of `mo`'s share.
fn transform(x: &mut DMatrix<f64>, mo: &AxisMotion, transposed: bool) {
    let f = |r: usize, c: usize| if transposed { mo.f[c][r] } else { mo.f[r][c] };
    let (o, k, b) = (mo.offset, mo.k, x.nrows());
    let mut v = [0.0; 3];
    for c in 0..b {
        for (r, vr) in v.iter_mut().enumerate().take(k) {
            *vr = (0..k).map(|l| f(r, l) * x[(o + l, c)]).sum();
        }
        for r in 0..k {
            x[(o + r, c)] = v[r];
        }
    }
    for r in 0..b {
        for (c, vc) in v.iter_mut().enumerate().take(k) {
            *vc = (0..k).map(|l| x[(r, o + l)] * f(c, l)).sum();
        }
        for c in 0..k {
            x[(r, o + c)] = v[c];
        }
    }
}
