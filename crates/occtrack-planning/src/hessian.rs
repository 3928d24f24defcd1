//! The SQP's quasi-Newton model of the Hessian: a dense matrix for small problems, or damped
//! BFGS in compact form for large ones (docs/MODEL.md §13.4).
//!
//! **Why a compact form.** The SQP restarts its model at every MPC step from a scaled identity
//! σI and makes at most `max_iterations` (20) curvature updates, so after k updates
//! B = σI + (a matrix of rank ≤ 2k). Stored densely, every box-QP Newton step factorises the
//! free block of B: O(N³) for N = 3·n·h decision variables, 31 % of a closed-loop step of the
//! robust planner at n = 50 (N = 300, perf). The compact representation of Byrd, Nocedal and
//! Schnabel ("Representations of quasi-Newton matrices and their use in limited memory
//! methods", Math. Program. 63, 1994, DOI 10.1007/BF01582063, Thm. 2.3) keeps the pairs
//! instead:
//!
//! ```text
//! B = σI − U C⁻¹ Uᵀ,   U = [σS  Y],   C = [ σSᵀS   L ]
//!                                         [ Lᵀ    −D ]
//! ```
//!
//! with S, Y the N × k matrices of steps sᵢ and (damped) gradient changes rᵢ, L the strictly
//! lower triangle of SᵀY (Lᵢⱼ = sᵢᵀrⱼ for i > j) and D = diag(sᵢᵀrᵢ). It is the same matrix
//! as k BFGS updates of σI applied in order (a test checks it against the dense updates), at
//! O(N·k) per product. A Newton step on the free variables F solves B_FF x = b by Woodbury,
//!
//! ```text
//! B_FF⁻¹ = σ⁻¹I + σ⁻² U_F E⁻¹ U_Fᵀ,   E = C − σ⁻¹ U_FᵀU_F   (2k × 2k)
//! ```
//!
//! with U_FᵀU_F = UᵀU − U_AᵀU_A from Gram matrices kept up to date as pairs arrive (A, the
//! fixed variables, is usually small): O(N·k + |A|·k² + k³) instead of O(|F|³).
//!
//! Powell's damping (Nocedal & Wright §18.3) is the same in both forms: r = θy + (1 − θ)Bs with
//! θ chosen so that sᵀr ≥ 0.2·sᵀBs, so every stored pair has sᵀr > 0 and B stays positive
//! definite. Past [`COMPACT_MEMORY`] pairs (only with a raised iteration limit) the oldest pair
//! is dropped: the compact model becomes limited-memory BFGS.

use nalgebra::{DMatrix, DVector};

/// A symmetric positive definite matrix as the box QP uses it.
pub trait QpHessian {
    /// `out ← B x`.
    fn mul(&self, x: &DVector<f64>, out: &mut DVector<f64>);
    /// The largest |entry| of B (for a positive definite B, its largest diagonal entry): the
    /// scale of the QP's tolerance.
    fn magnitude(&self) -> f64;
    /// x with B_FF x = b for the rows and columns `free`, or `None` if that block is not
    /// positive definite (or the solve is not finite).
    fn solve_free(&self, free: &[usize], b: &DVector<f64>) -> Option<DVector<f64>>;
}

impl QpHessian for DMatrix<f64> {
    fn mul(&self, x: &DVector<f64>, out: &mut DVector<f64>) {
        out.gemv(1.0, self, x, 0.0);
    }

    fn magnitude(&self) -> f64 {
        self.amax()
    }

    fn solve_free(&self, free: &[usize], b: &DVector<f64>) -> Option<DVector<f64>> {
        let m = free.len();
        let sub = DMatrix::from_fn(m, m, |r, c| self[(free[r], free[c])]);
        solve_spd(sub, b.clone())
    }
}

/// Below this size nalgebra's Cholesky is as fast as faer's and allocates less.
const FAER_FROM: usize = 32;

/// x with A x = b for a symmetric positive definite A, or `None`. Large systems go to faer's
/// blocked Cholesky, 3–5× faster than nalgebra's there (docs/MODEL.md §13).
fn solve_spd(a: DMatrix<f64>, b: DVector<f64>) -> Option<DVector<f64>> {
    let m = a.nrows();
    if m < FAER_FROM {
        return a.cholesky().map(|c| c.solve(&b));
    }
    use faer::linalg::solvers::Solve;
    let llt = faer::MatRef::from_column_major_slice(a.as_slice(), m, m).llt(faer::Side::Lower).ok()?;
    let x = llt.solve(faer::MatRef::from_column_major_slice(b.as_slice(), m, 1));
    let x = DVector::from_column_slice(x.col_as_slice(0));
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// Most curvature pairs the compact form keeps (beyond, the oldest is dropped).
pub const COMPACT_MEMORY: usize = 64;

/// From this many decision variables on, [`HessianForm::Auto`] takes the compact form.
/// Below, the dense model is as fast (N = 96 is a team of 16 at h = 2) and the paper's studies
/// (N ≤ 90) keep the arithmetic they were published with.
pub const COMPACT_FROM: usize = 96;

/// Which representation of the quasi-Newton model the SQP uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum HessianForm {
    /// Dense below [`COMPACT_FROM`] decision variables, compact from there on.
    #[default]
    Auto,
    /// Always the dense N × N matrix.
    Dense,
    /// Always the compact form.
    Compact,
}

/// Damped BFGS in compact form (see the module documentation).
#[derive(Debug, Clone)]
pub struct CompactBfgs {
    sigma: f64,
    /// Steps sᵢ, column i (first `k` columns used).
    s: DMatrix<f64>,
    /// Damped gradient changes rᵢ.
    y: DMatrix<f64>,
    k: usize,
    /// Gram matrices SᵀS, SᵀY, YᵀY (k × k).
    ss: DMatrix<f64>,
    sy: DMatrix<f64>,
    yy: DMatrix<f64>,
    /// LU factors of C (2k × 2k), rebuilt when σ or the pairs change.
    c_lu: Option<nalgebra::LU<f64, nalgebra::Dyn, nalgebra::Dyn>>,
    c: DMatrix<f64>,
}

impl CompactBfgs {
    /// σI for problems of dimension `dim`.
    pub fn new(dim: usize, sigma: f64) -> Self {
        let mut b = Self {
            sigma,
            s: DMatrix::zeros(dim, 0),
            y: DMatrix::zeros(dim, 0),
            k: 0,
            ss: DMatrix::zeros(0, 0),
            sy: DMatrix::zeros(0, 0),
            yy: DMatrix::zeros(0, 0),
            c_lu: None,
            c: DMatrix::zeros(0, 0),
        };
        b.reset(sigma);
        b
    }

    /// Forgets every pair: B = σI.
    pub fn reset(&mut self, sigma: f64) {
        self.sigma = sigma;
        self.k = 0;
        self.rebuild_c();
    }

    /// Number of pairs held.
    pub fn pairs(&self) -> usize {
        self.k
    }

    /// Appends the pair (s, r) (the caller guarantees sᵀr > 0), dropping the oldest one when
    /// [`COMPACT_MEMORY`] are held.
    pub fn push(&mut self, s: &DVector<f64>, r: &DVector<f64>) {
        let dim = s.len();
        if self.k == COMPACT_MEMORY {
            // Drop pair 0: shift the columns and the Gram matrices.
            for j in 1..self.k {
                self.s.swap_columns(j - 1, j);
                self.y.swap_columns(j - 1, j);
            }
            self.k -= 1;
            let shift = |m: &DMatrix<f64>, k: usize| DMatrix::from_fn(k, k, |i, j| m[(i + 1, j + 1)]);
            self.ss = shift(&self.ss, self.k);
            self.sy = shift(&self.sy, self.k);
            self.yy = shift(&self.yy, self.k);
        }
        if self.s.ncols() <= self.k {
            let cols = (self.k + 1).max(2 * self.s.ncols()).min(COMPACT_MEMORY);
            self.s.resize_horizontally_mut(cols, 0.0);
            self.y.resize_horizontally_mut(cols, 0.0);
        }
        debug_assert_eq!(self.s.nrows(), dim);
        let k = self.k;
        self.s.column_mut(k).copy_from(s);
        self.y.column_mut(k).copy_from(r);
        let grow = |m: &mut DMatrix<f64>| {
            let old = std::mem::replace(m, DMatrix::zeros(k + 1, k + 1));
            m.view_mut((0, 0), (k, k)).copy_from(&old.view((0, 0), (k, k)));
        };
        grow(&mut self.ss);
        grow(&mut self.sy);
        grow(&mut self.yy);
        for i in 0..=k {
            let (si, yi) = (self.s.column(i), self.y.column(i));
            self.ss[(i, k)] = si.dot(s);
            self.ss[(k, i)] = self.ss[(i, k)];
            self.yy[(i, k)] = yi.dot(r);
            self.yy[(k, i)] = self.yy[(i, k)];
            self.sy[(i, k)] = si.dot(r);
            self.sy[(k, i)] = s.dot(&yi);
        }
        self.k += 1;
        self.rebuild_c();
    }

    fn rebuild_c(&mut self) {
        let k = self.k;
        let mut c = DMatrix::zeros(2 * k, 2 * k);
        for i in 0..k {
            for j in 0..k {
                c[(i, j)] = self.sigma * self.ss[(i, j)];
                if i > j {
                    // L = strictly lower triangle of SᵀY, in the upper right block; Lᵀ below.
                    c[(i, k + j)] = self.sy[(i, j)];
                    c[(k + j, i)] = self.sy[(i, j)];
                }
            }
            c[(k + i, k + i)] = -self.sy[(i, i)];
        }
        self.c_lu = (k > 0).then(|| c.clone().lu());
        self.c = c;
    }

    /// diag(B) = σ − rowwise(U ∘ (U C⁻¹)ᵀ) (NaN entries if C is singular).
    fn diagonal(&self) -> DVector<f64> {
        let dim = self.s.nrows();
        let Some(lu) = &self.c_lu else { return DVector::from_element(dim, self.sigma) };
        let all: Vec<usize> = (0..dim).collect();
        let u = self.u_rows(&all);
        let Some(cinv_ut) = lu.solve(&u.transpose()) else { return DVector::from_element(dim, f64::NAN) };
        DVector::from_fn(dim, |i, _| self.sigma - u.row(i).dot(&cinv_ut.column(i).transpose()))
    }

    /// The system of [`QpHessian::solve_free`] for B + V Vᵀ: with W = [U_F  V_F] and
    /// M = diag(−C⁻¹, I), B_FF + V_F V_Fᵀ = σI + W M Wᵀ, whose inverse by Woodbury is
    /// σ⁻¹I − σ⁻² W K⁻¹ Wᵀ with K = M⁻¹ + σ⁻¹ WᵀW = [−C + σ⁻¹U_FᵀU_F, σ⁻¹U_FᵀV_F; σ⁻¹V_FᵀU_F,
    /// I + σ⁻¹V_FᵀV_F] (for V empty this is the solve above, with E = −K).
    fn solve_free_plus(&self, known: &LowRank, free: &[usize], b: &DVector<f64>) -> Option<DVector<f64>> {
        let (sigma, k, r) = (self.sigma, self.k, known.rank());
        if sigma.is_nan() || sigma <= 0.0 {
            return None;
        }
        let uf = self.u_rows(free);
        let vf = DMatrix::from_fn(free.len(), r, |row, j| known.column(j)[free[row]]);
        let mut w = DMatrix::zeros(free.len(), 2 * k + r);
        w.view_mut((0, 0), (free.len(), 2 * k)).copy_from(&uf);
        w.view_mut((0, 2 * k), (free.len(), r)).copy_from(&vf);
        let mut kk = w.tr_mul(&w) / sigma;
        for i in 0..2 * k {
            for j in 0..2 * k {
                kk[(i, j)] -= self.c[(i, j)];
            }
        }
        for j in 0..r {
            kk[(2 * k + j, 2 * k + j)] += 1.0;
        }
        let v = kk.lu().solve(&w.tr_mul(b))?;
        let mut x = b / sigma;
        x.gemv(-1.0 / (sigma * sigma), &w, &v, 1.0);
        let finite = x.iter().all(|v| v.is_finite());
        (finite && (x.dot(b) > 0.0 || b.amax() == 0.0)).then_some(x)
    }

    /// Uᵀx = [σSᵀx; Yᵀx].
    fn ut(&self, x: &DVector<f64>) -> DVector<f64> {
        let k = self.k;
        let mut w = DVector::zeros(2 * k);
        for i in 0..k {
            w[i] = self.sigma * self.s.column(i).dot(x);
            w[k + i] = self.y.column(i).dot(x);
        }
        w
    }

    /// The rows `rows` of U (|rows| × 2k).
    fn u_rows(&self, rows: &[usize]) -> DMatrix<f64> {
        let k = self.k;
        DMatrix::from_fn(rows.len(), 2 * k, |r, j| {
            if j < k { self.sigma * self.s[(rows[r], j)] } else { self.y[(rows[r], j - k)] }
        })
    }
}

impl QpHessian for CompactBfgs {
    fn mul(&self, x: &DVector<f64>, out: &mut DVector<f64>) {
        out.copy_from(x);
        *out *= self.sigma;
        let Some(lu) = &self.c_lu else { return };
        let Some(v) = lu.solve(&self.ut(x)) else { return };
        let k = self.k;
        for i in 0..k {
            out.axpy(-self.sigma * v[i], &self.s.column(i), 1.0);
            out.axpy(-v[k + i], &self.y.column(i), 1.0);
        }
    }

    fn magnitude(&self) -> f64 {
        if self.c_lu.is_none() {
            return self.sigma.abs();
        }
        self.diagonal().iter().fold(0.0, |m, &d| if d.is_nan() { f64::NAN } else { m.max(d) })
    }

    fn solve_free(&self, free: &[usize], b: &DVector<f64>) -> Option<DVector<f64>> {
        let (sigma, k) = (self.sigma, self.k);
        if sigma.is_nan() || sigma <= 0.0 {
            return None;
        }
        let mut x = b / sigma;
        if k == 0 {
            return Some(x);
        }
        // U_FᵀU_F = UᵀU − U_AᵀU_A, A the fixed variables.
        let mut utu = DMatrix::zeros(2 * k, 2 * k);
        for i in 0..k {
            for j in 0..k {
                utu[(i, j)] = sigma * sigma * self.ss[(i, j)];
                utu[(i, k + j)] = sigma * self.sy[(i, j)];
                utu[(k + j, i)] = sigma * self.sy[(i, j)];
                utu[(k + i, k + j)] = self.yy[(i, j)];
            }
        }
        let mut is_free = vec![false; self.s.nrows()];
        for &i in free {
            is_free[i] = true;
        }
        let fixed: Vec<usize> = (0..self.s.nrows()).filter(|&i| !is_free[i]).collect();
        if !fixed.is_empty() {
            let ua = self.u_rows(&fixed);
            utu.gemm_tr(-1.0, &ua, &ua, 1.0);
        }
        let e = &self.c - utu / sigma;
        let uf = self.u_rows(free);
        let v = e.lu().solve(&uf.tr_mul(b))?;
        x.gemv(1.0 / (sigma * sigma), &uf, &v, 1.0);
        // B_FF is positive definite exactly when its inverse is: a solution that does not
        // point along b (round-off destroyed definiteness) is refused.
        let finite = x.iter().all(|v| v.is_finite());
        (finite && (x.dot(b) > 0.0 || b.amax() == 0.0)).then_some(x)
    }
}

/// A positive semidefinite matrix V Vᵀ held by the columns of V: the part of the Hessian an
/// objective knows exactly (see [`Structured`]). Its storage is kept between uses.
#[derive(Debug, Clone, Default)]
pub struct LowRank {
    dim: usize,
    rank: usize,
    data: Vec<f64>,
}

impl LowRank {
    /// The zero matrix of dimension `dim`.
    pub fn new(dim: usize) -> Self {
        Self { dim, rank: 0, data: Vec::new() }
    }

    /// Back to the zero matrix (storage kept).
    pub fn clear(&mut self) {
        self.rank = 0;
    }

    /// The number of columns of V.
    pub fn rank(&self) -> usize {
        self.rank
    }

    /// The dimension.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Appends a column of zeros to V and returns it to be filled.
    pub fn push_column(&mut self) -> &mut [f64] {
        let (start, end) = (self.rank * self.dim, (self.rank + 1) * self.dim);
        if self.data.len() < end {
            self.data.resize(end, 0.0);
        }
        self.rank += 1;
        let col = &mut self.data[start..end];
        col.fill(0.0);
        col
    }

    /// Column j of V.
    pub fn column(&self, j: usize) -> &[f64] {
        &self.data[j * self.dim..(j + 1) * self.dim]
    }

    /// `out ← out + V Vᵀ x`.
    pub fn mul_add(&self, x: &[f64], out: &mut [f64]) {
        for j in 0..self.rank {
            let c = self.column(j);
            let d: f64 = c.iter().zip(x).map(|(a, b)| a * b).sum();
            if d != 0.0 {
                out.iter_mut().zip(c).for_each(|(o, a)| *o += d * a);
            }
        }
    }

    /// Entry (i, i) of V Vᵀ.
    fn diagonal(&self, i: usize) -> f64 {
        (0..self.rank).map(|j| self.column(j)[i].powi(2)).sum()
    }
}

/// The SQP's model of a structured Hessian, B = A + K: `learned` (A) is the quasi-Newton model
/// of what the objective does not know, `known` (K = V Vᵀ) the part it computes exactly (for
/// the horizon cost, the reach term's Hessian; MODEL.md §13.4). With K = 0 it is A itself, in
/// the same arithmetic.
#[derive(Debug, Clone, Copy)]
pub struct Structured<'a> {
    /// A, learned from curvature pairs.
    pub learned: &'a QuasiNewton,
    /// K, exact at the current iterate.
    pub known: &'a LowRank,
}

impl QpHessian for Structured<'_> {
    fn mul(&self, x: &DVector<f64>, out: &mut DVector<f64>) {
        self.learned.mul(x, out);
        self.known.mul_add(x.as_slice(), out.as_mut_slice());
    }

    fn magnitude(&self) -> f64 {
        if self.known.rank() == 0 {
            return self.learned.magnitude();
        }
        let diag = match self.learned {
            QuasiNewton::Dense(b) => b.diagonal(),
            QuasiNewton::Compact(c) => c.diagonal(),
        };
        diag.iter().enumerate().fold(0.0, |m, (i, &d)| {
            let v = d + self.known.diagonal(i);
            if v.is_nan() { f64::NAN } else { m.max(v) }
        })
    }

    fn solve_free(&self, free: &[usize], b: &DVector<f64>) -> Option<DVector<f64>> {
        let known = self.known;
        if known.rank() == 0 {
            return self.learned.solve_free(free, b);
        }
        match self.learned {
            QuasiNewton::Dense(a) => {
                let m = free.len();
                let sub = DMatrix::from_fn(m, m, |r, c| {
                    let (i, j) = (free[r], free[c]);
                    a[(i, j)] + (0..known.rank()).map(|l| known.column(l)[i] * known.column(l)[j]).sum::<f64>()
                });
                solve_spd(sub, b.clone())
            }
            QuasiNewton::Compact(c) => c.solve_free_plus(known, free, b),
        }
    }
}

/// The quasi-Newton model of [`crate::solver::TrustRegionSqp`].
// One per solver, built once: the size difference of the variants does not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub enum QuasiNewton {
    /// The N × N matrix.
    Dense(DMatrix<f64>),
    /// The compact form.
    Compact(CompactBfgs),
}

impl QuasiNewton {
    /// σI of dimension `dim` in the representation `form` selects.
    pub fn new(dim: usize, form: HessianForm, sigma: f64) -> Self {
        let compact = match form {
            HessianForm::Auto => dim >= COMPACT_FROM,
            HessianForm::Dense => false,
            HessianForm::Compact => true,
        };
        if compact {
            Self::Compact(CompactBfgs::new(dim, sigma))
        } else {
            Self::Dense(DMatrix::identity(dim, dim) * sigma)
        }
    }

    /// B ← σI.
    pub fn reset(&mut self, sigma: f64) {
        match self {
            Self::Dense(b) => {
                b.fill_with_identity();
                *b *= sigma;
            }
            Self::Compact(c) => c.reset(sigma),
        }
    }

    /// Powell-damped BFGS update with the step `s` and gradient change `y`; `bs` must hold B s.
    /// `r` is scratch. Skipped (B unchanged) when sᵀBs or the damped sᵀr is not positive.
    pub fn damped_update(&mut self, s: &DVector<f64>, y: &DVector<f64>, bs: &DVector<f64>, r: &mut DVector<f64>) {
        let sbs = s.dot(bs);
        if sbs <= 0.0 || !sbs.is_finite() {
            return;
        }
        let sy = s.dot(y);
        let theta = if sy >= 0.2 * sbs { 1.0 } else { 0.8 * sbs / (sbs - sy) };
        // r = θ y + (1 − θ) B s.
        r.copy_from(y);
        r.axpy(1.0 - theta, bs, theta);
        let sr = s.dot(r);
        if sr <= 0.0 || !sr.is_finite() {
            return;
        }
        match self {
            Self::Dense(b) => {
                b.ger(-1.0 / sbs, bs, bs, 1.0);
                b.ger(1.0 / sr, r, r, 1.0);
            }
            Self::Compact(c) => c.push(s, r),
        }
    }

    /// Whether the compact form is in use.
    pub fn is_compact(&self) -> bool {
        matches!(self, Self::Compact(_))
    }
}

impl QpHessian for QuasiNewton {
    fn mul(&self, x: &DVector<f64>, out: &mut DVector<f64>) {
        match self {
            Self::Dense(b) => b.mul(x, out),
            Self::Compact(c) => c.mul(x, out),
        }
    }

    fn magnitude(&self) -> f64 {
        match self {
            Self::Dense(b) => QpHessian::magnitude(b),
            Self::Compact(c) => c.magnitude(),
        }
    }

    fn solve_free(&self, free: &[usize], b: &DVector<f64>) -> Option<DVector<f64>> {
        match self {
            Self::Dense(m) => m.solve_free(free, b),
            Self::Compact(c) => c.solve_free(free, b),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn large_systems_solved_by_faer_agree_with_nalgebra() {
        // A random SPD system of 90 unknowns (faer's path) against nalgebra's Cholesky.
        let m = 90;
        let l = DMatrix::from_fn(m, m, |r, c| ((r * 31 + c * 17) % 13) as f64 / 13.0 - 0.5);
        let a = &l * l.transpose() + DMatrix::identity(m, m);
        let b = DVector::from_fn(m, |r, _| (r as f64).sin());
        let x = solve_spd(a.clone(), b.clone()).unwrap();
        let reference = a.clone().cholesky().unwrap().solve(&b);
        assert!((&x - &reference).amax() <= 1e-10 * reference.amax(), "{}", (&x - &reference).amax());
        assert!(m >= FAER_FROM);
        // Not positive definite: None.
        assert!(solve_spd(-a, b).is_none());
    }

    /// The same sequence of damped updates (some with negative curvature, so damping acts) in
    /// both forms: products, magnitudes and free-block solves agree with the dense matrix.
    #[test]
    fn compact_form_equals_dense_bfgs() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for &(dim, updates) in &[(12, 5), (40, 20), (150, 30)] {
            let sigma = 10f64.powf(rng.random_range(-1.0..2.0));
            let mut dense = QuasiNewton::new(dim, HessianForm::Dense, sigma);
            let mut compact = QuasiNewton::new(dim, HessianForm::Compact, sigma);
            let curvature = DMatrix::from_fn(dim, dim, |_, _| rng.random_range(-1.0..1.0));
            let curvature = &curvature * curvature.transpose() * 0.3 - DMatrix::identity(dim, dim) * 0.5;
            let (mut bs, mut r) = (DVector::zeros(dim), DVector::zeros(dim));
            for _ in 0..updates {
                let s = DVector::from_fn(dim, |_, _| rng.random_range(-1.0..1.0));
                let y = &curvature * &s;
                dense.mul(&s, &mut bs);
                dense.damped_update(&s, &y, &bs.clone(), &mut r);
                compact.mul(&s, &mut bs);
                compact.damped_update(&s, &y, &bs.clone(), &mut r);
            }
            let QuasiNewton::Dense(b) = &dense else { unreachable!() };
            let scale = b.amax();
            let x = DVector::from_fn(dim, |_, _| rng.random_range(-1.0..1.0));
            let (mut bx_d, mut bx_c) = (DVector::zeros(dim), DVector::zeros(dim));
            dense.mul(&x, &mut bx_d);
            compact.mul(&x, &mut bx_c);
            assert!((&bx_d - &bx_c).amax() <= 1e-10 * scale * x.amax(), "dim {dim}: products");
            let (md, mc) = (dense.magnitude(), compact.magnitude());
            assert!((md - mc).abs() <= 1e-10 * md, "dim {dim}: magnitude {md} vs {mc}");
            // Free set: every third variable fixed.
            let free: Vec<usize> = (0..dim).filter(|i| i % 3 != 1).collect();
            let rhs = DVector::from_fn(free.len(), |_, _| rng.random_range(-1.0..1.0));
            let xd = dense.solve_free(&free, &rhs).unwrap();
            let xc = compact.solve_free(&free, &rhs).unwrap();
            assert!((&xd - &xc).amax() <= 1e-8 * xd.amax(), "dim {dim}: {}", (&xd - &xc).amax());
            // Not vacuous: the model is far from its start σI.
            let QuasiNewton::Compact(c) = &compact else { unreachable!() };
            assert!(c.pairs() >= updates / 2, "{} pairs", c.pairs());
            assert!((b - DMatrix::identity(dim, dim) * sigma).amax() > 0.1 * sigma);
        }
    }

    /// B = A + V Vᵀ with A dense or compact (the same updates): products, magnitude and
    /// free-block solves against the dense matrix A + V Vᵀ formed and factorised directly.
    #[test]
    fn structured_model_equals_the_dense_sum() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for &(dim, updates, rank) in &[(12, 4, 3), (60, 15, 20), (130, 25, 9)] {
            let sigma = 10f64.powf(rng.random_range(-1.0..1.0));
            let mut dense = QuasiNewton::new(dim, HessianForm::Dense, sigma);
            let mut compact = QuasiNewton::new(dim, HessianForm::Compact, sigma);
            let (mut bs, mut r) = (DVector::zeros(dim), DVector::zeros(dim));
            for _ in 0..updates {
                let s = DVector::from_fn(dim, |_, _| rng.random_range(-1.0..1.0));
                let y = &s * rng.random_range(0.5..3.0) + DVector::from_fn(dim, |_, _| rng.random_range(-0.2..0.2));
                dense.mul(&s, &mut bs);
                dense.damped_update(&s, &y, &bs.clone(), &mut r);
                compact.mul(&s, &mut bs);
                compact.damped_update(&s, &y, &bs.clone(), &mut r);
            }
            let mut known = LowRank::new(dim);
            for _ in 0..rank {
                // Sparse columns, as the reach and collision terms give.
                let col = known.push_column();
                for v in col.iter_mut() {
                    if rng.random_range(0.0..1.0) < 0.3 {
                        *v = rng.random_range(-2.0..2.0);
                    }
                }
            }
            let QuasiNewton::Dense(a) = &dense else { unreachable!() };
            let v = DMatrix::from_fn(dim, rank, |i, j| known.column(j)[i]);
            let full = a + &v * v.transpose();
            let x = DVector::from_fn(dim, |_, _| rng.random_range(-1.0..1.0));
            let reference = &full * &x;
            let free: Vec<usize> = (0..dim).filter(|i| i % 4 != 2).collect();
            let rhs = DVector::from_fn(free.len(), |_, _| rng.random_range(-1.0..1.0));
            let sub = DMatrix::from_fn(free.len(), free.len(), |r, c| full[(free[r], free[c])]);
            let solved = sub.clone().cholesky().unwrap().solve(&rhs);
            for learned in [&dense, &compact] {
                let model = Structured { learned, known: &known };
                let mut bx = DVector::zeros(dim);
                model.mul(&x, &mut bx);
                assert!((&bx - &reference).amax() <= 1e-9 * reference.amax(), "dim {dim}: product");
                let m = model.magnitude();
                assert!((m - full.diagonal().max()).abs() <= 1e-9 * m, "dim {dim}: magnitude");
                let xs = model.solve_free(&free, &rhs).unwrap();
                assert!((&xs - &solved).amax() <= 1e-7 * solved.amax(), "dim {dim}: {}", (&xs - &solved).amax());
            }
            // Not vacuous: V Vᵀ moves the solution.
            let without = dense.solve_free(&free, &rhs).unwrap();
            assert!((&without - &solved).amax() > 1e-2 * solved.amax());
        }
    }

    #[test]
    fn memory_limit_drops_the_oldest_pair() {
        let dim = 100;
        let mut c = CompactBfgs::new(dim, 1.0);
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        for _ in 0..COMPACT_MEMORY + 5 {
            let s = DVector::from_fn(dim, |_, _| rng.random_range(-1.0..1.0));
            c.push(&s, &(&s * 2.0));
        }
        assert_eq!(c.pairs(), COMPACT_MEMORY);
        // Every pair had curvature 2 along its step: B s = 2 s holds for the newest pair.
        let s = c.s.column(COMPACT_MEMORY - 1).into_owned();
        let mut bs = DVector::zeros(dim);
        c.mul(&s, &mut bs);
        assert!((bs - s * 2.0).amax() < 1e-8);
    }
}
