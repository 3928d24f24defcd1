//! The covariance tape: what a recorded forward pass leaves for the adjoint. Per measurement
//! its [`Record`] (the weight and the derivatives of the weight with respect to the points);
//! per sequential step the M = Σ'Hᵀ of each update (three columns each); per information-form
//! step (Σ_pred⁻¹, Σ'); and the first step's predicted covariance with its inverse, which no
//! plan changes.

use nalgebra::DMatrix;

use super::queries::Record;

/// The tape of the last recorded forward pass.
#[derive(Debug, Clone)]
pub(super) struct Tape {
    /// Every measurement applied, in the order of the pass (ascending step).
    pub(super) records: Vec<Record>,
    /// The M = Σ'Hᵀ of the sequential updates, three columns each (grown, never shrunk).
    pub(super) columns: DMatrix<f64>,
    /// Per record, its first column on `columns` (sequential steps only).
    pub(super) record_cols: Vec<usize>,
    /// Columns of `columns` in use.
    pub(super) used: usize,
    /// Per step k = 1…h: `None` (sequential, the records' M are on `columns`) or the index
    /// into `info` of (Σ_pred⁻¹, Σ') of an information-form step.
    pub(super) step_info: Vec<Option<usize>>,
    /// (Σ_pred⁻¹, Σ') of the information-form steps (grown, never shrunk).
    pub(super) info: Vec<(DMatrix<f64>, DMatrix<f64>)>,
    /// Entries of `info` in use.
    pub(super) info_used: usize,
    /// The first step's predicted covariance and its inverse, from the last information-form
    /// update of that step.
    pub(super) first_prior: Option<(DMatrix<f64>, DMatrix<f64>)>,
}

impl Tape {
    pub(super) fn new(dim: usize) -> Self {
        Self {
            records: Vec::new(),
            columns: DMatrix::zeros(dim, 0),
            record_cols: Vec::new(),
            used: 0,
            step_info: Vec::new(),
            info: Vec::new(),
            info_used: 0,
            first_prior: None,
        }
    }

    /// Empties the tape for a new pass (keeping its storage and the first prior).
    pub(super) fn clear(&mut self) {
        self.records.clear();
        self.record_cols.clear();
        self.used = 0;
        self.step_info.clear();
        self.info_used = 0;
    }

    /// Appends the record of a measurement (its columns, if any, come with [`Self::push_m`]).
    pub(super) fn push_record(&mut self, rec: Record) {
        self.records.push(rec);
        self.record_cols.push(usize::MAX);
    }

    /// Puts M = `k` / `w` (K = w Σ'Hᵀ, dim × 3) on the tape for record `record`; `room` is the
    /// first size to reserve, in columns.
    pub(super) fn push_m(&mut self, record: usize, k: &DMatrix<f64>, w: f64, room: usize) {
        let (dim, col) = (k.nrows(), self.used);
        if self.columns.ncols() < col + 3 {
            let cols = (col + 3).max(2 * self.columns.ncols()).max(room);
            self.columns.resize_mut(dim, cols, 0.0);
        }
        self.columns.view_mut((0, col), (dim, 3)).copy_from(k);
        self.columns.view_mut((0, col), (dim, 3)).scale_mut(1.0 / w);
        self.record_cols[record] = col;
        self.used += 3;
    }

    /// The records of step `k` that end at record `end` (exclusive): those of the run of
    /// records of step `k` just before `end`.
    pub(super) fn step_records(&self, end: usize, k: usize) -> std::ops::Range<usize> {
        let count = self.records[..end].iter().rev().take_while(|r| r.step == k).count();
        end - count..end
    }

    /// M of record `r` (dim × 3), from a sequential step.
    pub(super) fn m(&self, r: usize) -> nalgebra::DMatrixView<'_, f64> {
        self.columns.view((0, self.record_cols[r]), (self.columns.nrows(), 3))
    }
}
