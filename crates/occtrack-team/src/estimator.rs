//! Each agent's joint EKF over a replay window (docs/MODEL.md §15.2).
//!
//! Every agent estimates the whole joint state, as the centralized filter does. Step k's data
//! are every quadrotor's executed control u_j(k) and every measurement taken at t_{k+1}; an
//! agent gets its own at once and the others' through the radio, possibly late or never.
//!
//! **Replay.** The estimator keeps the belief before the oldest of its last `window` steps
//! (`base`), each of those steps' data, and the belief after each. Data arriving for a step in
//! the window re-run the filter from that step (out-of-sequence handling by replay: exact,
//! unlike covariance intersection, and cheap at the window lengths a lock-step team needs);
//! data older than the window are too late and counted. With every message delivered the agent
//! applies exactly the centralized filter's operations in the same order (predict with the
//! executed controls, then the measurements in the canonical pair order of [`all_pairs`]), so
//! its belief equals the centralized one.
//!
//! **Unknown controls.** Until u_j(k) arrives the agent predicts quadrotor j with its predicted
//! control (from j's last plan, zero beyond it) and adds (u_max Δt)²/3 per axis to j's position
//! variance: the variance of a control spread uniformly over its bound, so the belief stays
//! consistent whatever j really did. When the control arrives in the window the replay removes
//! the inflation.
//!
//! **Snapshots.** [`ReplayEstimator::snapshot`] writes the window (base belief and every step's
//! data) for the wire, and [`ReplayEstimator::from_snapshot`] rebuilds an estimator from one by
//! replaying it: the same operations in the same order, so a restarted agent's belief equals its
//! sponsor's bit for bit (docs/MODEL.md §15.6).

use std::collections::{BTreeMap, HashMap, VecDeque};

use nalgebra::Vector3;
use occtrack_core::Scenario;
use occtrack_core::error::EstimationError;
use occtrack_core::estimation::{Belief, JointEkf, Measurement};
use occtrack_core::model::{JointModel, Pair, all_pairs};

use occtrack_planning::NeighbourKnowledge;

use crate::message::{SnapshotStep, WindowSnapshot, WireMeasurement};

/// One step's data as known so far.
#[derive(Debug, Clone)]
struct StepData {
    controls: Vec<Option<Vector3<f64>>>,
    predicted: Vec<Vector3<f64>>,
    /// Measurements by canonical pair index.
    measurements: BTreeMap<usize, Vector3<f64>>,
    /// Fused at least once.
    fused: bool,
}

/// Counters of one agent's estimator.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EstimatorStats {
    /// Steps re-run because data arrived after they were fused.
    pub replayed_steps: usize,
    /// Data that arrived for a step older than the window (not used).
    pub too_late: usize,
    /// Quadrotor-steps fused with a predicted control (after the last replay of that step).
    pub unknown_controls: usize,
}

/// A snapshot that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SnapshotError {
    /// It does not fit this team.
    #[error("snapshot: {0}")]
    Shape(String),
    /// Replaying it failed.
    #[error("snapshot: the replay failed")]
    Filter(#[source] EstimationError),
}

/// A joint EKF over a replay window.
#[derive(Debug, Clone)]
pub struct ReplayEstimator {
    ekf: JointEkf,
    pairs: Vec<Pair>,
    pair_index: HashMap<Pair, usize>,
    window: usize,
    inflation: f64,
    base: Belief,
    base_step: usize,
    data: VecDeque<StepData>,
    after: VecDeque<Belief>,
    /// The first step (absolute) whose belief must be recomputed.
    dirty: Option<usize>,
    stats: EstimatorStats,
    ms: Vec<Measurement>,
}

impl ReplayEstimator {
    /// An estimator for `n` quadrotors of `scenario` starting from `initial` (the belief at
    /// t_0), keeping `window` steps (`communication.window`).
    pub fn new(scenario: &Scenario, n: usize, initial: Belief, window: usize) -> Self {
        let pairs = all_pairs(scenario.cameras.len(), n);
        let dt = scenario.world.dt;
        Self {
            ekf: JointEkf::new(JointModel::new(scenario, n)),
            pair_index: pairs.iter().enumerate().map(|(i, p)| (*p, i)).collect(),
            pairs,
            window: window.max(1),
            inflation: (scenario.quadrotor.u_max * dt).powi(2) / 3.0,
            base: initial,
            base_step: 0,
            data: VecDeque::new(),
            after: VecDeque::new(),
            dirty: None,
            stats: EstimatorStats::default(),
            ms: Vec::new(),
        }
    }

    /// The oldest step still in the window (data for older steps are too late).
    pub fn first_step(&self) -> usize {
        self.base_step
    }

    /// The steps opened so far (the next one to open).
    pub fn steps(&self) -> usize {
        self.base_step + self.data.len()
    }

    /// Opens the next step (must be [`Self::steps`]) with `predicted` controls for the
    /// quadrotors whose executed control is not known yet.
    pub fn open_step(&mut self, step: usize, predicted: Vec<Vector3<f64>>) {
        assert_eq!(step, self.steps(), "steps are opened in order");
        let n = predicted.len();
        self.data.push_back(StepData {
            controls: vec![None; n],
            predicted,
            measurements: BTreeMap::new(),
            fused: false,
        });
        self.after.push_back(self.base.clone());
        self.mark(step);
    }

    fn slot(&mut self, step: usize) -> Option<usize> {
        if step < self.base_step {
            self.stats.too_late += 1;
            return None;
        }
        let i = step - self.base_step;
        (i < self.data.len()).then_some(i)
    }

    fn mark(&mut self, step: usize) {
        self.dirty = Some(self.dirty.map_or(step, |d| d.min(step)));
    }

    /// Records quadrotor `robot`'s executed control of `step`. Returns false if the step is not
    /// open yet or is older than the window.
    pub fn add_control(&mut self, step: usize, robot: usize, u: Vector3<f64>) -> bool {
        let Some(i) = self.slot(step) else { return false };
        let slot = &mut self.data[i].controls[robot];
        if *slot != Some(u) {
            *slot = Some(u);
            self.mark(step);
        }
        true
    }

    /// Records a measurement of `step`. Returns false as [`Self::add_control`].
    pub fn add_measurement(&mut self, step: usize, m: &Measurement) -> bool {
        let Some(&pi) = self.pair_index.get(&m.pair) else { return false };
        let Some(i) = self.slot(step) else { return false };
        if self.data[i].measurements.insert(pi, m.z) != Some(m.z) {
            self.mark(step);
        }
        true
    }

    /// Re-runs the filter from the first step with new data, then moves steps older than the
    /// window into the base belief.
    ///
    /// # Errors
    /// The filter's error (a non-finite or non-SPD covariance).
    pub fn refresh(&mut self) -> Result<(), EstimationError> {
        if let Some(d) = self.dirty.take() {
            let start = d - self.base_step;
            let last = self.data.len();
            let mut belief = if start == 0 { self.base.clone() } else { self.after[start - 1].clone() };
            for i in start..last {
                self.stats.replayed_steps += usize::from(self.data[i].fused);
                self.fuse(i, &mut belief)?;
                self.data[i].fused = true;
                self.after[i] = belief.clone();
            }
        }
        while self.data.len() > self.window {
            let unknown = self.data[0].controls.iter().filter(|c| c.is_none()).count();
            self.stats.unknown_controls += unknown;
            self.data.pop_front();
            self.base = self.after.pop_front().expect("one belief per step");
            self.base_step += 1;
        }
        Ok(())
    }

    fn fuse(&mut self, i: usize, belief: &mut Belief) -> Result<(), EstimationError> {
        let d = &self.data[i];
        let u: Vec<Vector3<f64>> = d.controls.iter().zip(&d.predicted).map(|(c, p)| c.unwrap_or(*p)).collect();
        self.ekf.predict(belief, &u)?;
        let layout = self.ekf.model().layout;
        for (j, c) in d.controls.iter().enumerate() {
            if c.is_none() {
                let o = layout.quadrotor(j);
                for a in 0..3 {
                    belief.cov[(o + a, o + a)] += self.inflation;
                }
            }
        }
        self.ms.clear();
        self.ms.extend(d.measurements.iter().map(|(k, z)| Measurement { pair: self.pairs[*k], z: *z }));
        self.ekf.update_all(belief, &self.ms)
    }

    /// The belief after every opened step (call [`Self::refresh`] first).
    pub fn belief(&self) -> &Belief {
        self.after.back().unwrap_or(&self.base)
    }

    /// The counters so far.
    pub fn stats(&self) -> EstimatorStats {
        self.stats
    }

    /// The window for the wire (call [`Self::refresh`] first, so that every step is fused).
    pub fn snapshot(&self) -> WindowSnapshot {
        let v3 = |u: &Vector3<f64>| [u.x, u.y, u.z];
        WindowSnapshot {
            base_step: self.base_step as u64,
            mean: self.base.mean.iter().copied().collect(),
            cov: self.base.cov.iter().copied().collect(),
            steps: self
                .data
                .iter()
                .map(|d| SnapshotStep {
                    controls: d.controls.iter().map(|c| c.as_ref().map(v3)).collect(),
                    predicted: d.predicted.iter().map(v3).collect(),
                    measurements: d
                        .measurements
                        .iter()
                        .map(|(k, z)| WireMeasurement { pair: self.pairs[*k], z: v3(z) })
                        .collect(),
                })
                .collect(),
        }
    }

    /// An estimator for `n` quadrotors of `scenario` rebuilt from `snapshot` (another agent's
    /// window) by replaying it, keeping `window` steps.
    ///
    /// # Errors
    /// [`SnapshotError::Shape`] when the snapshot does not fit a team of `n` (dimensions,
    /// non-finite numbers, an unknown pair); [`SnapshotError::Filter`] when the replay fails.
    pub fn from_snapshot(
        scenario: &Scenario,
        n: usize,
        snapshot: &WindowSnapshot,
        window: usize,
    ) -> Result<Self, SnapshotError> {
        let dim = JointModel::new(scenario, n).layout.dim();
        let bad = SnapshotError::Shape;
        if snapshot.mean.len() != dim || snapshot.cov.len() != dim * dim {
            return Err(bad(format!(
                "a belief of {} entries and a {}-entry covariance, a team of {n} needs {dim} and {}",
                snapshot.mean.len(),
                snapshot.cov.len(),
                dim * dim
            )));
        }
        if snapshot.mean.iter().chain(&snapshot.cov).any(|x| !x.is_finite()) {
            return Err(bad("a non-finite number in the base belief".into()));
        }
        let base = Belief {
            mean: nalgebra::DVector::from_column_slice(&snapshot.mean),
            cov: nalgebra::DMatrix::from_column_slice(dim, dim, &snapshot.cov),
        };
        if (&base.cov - base.cov.transpose()).amax() > 1e-9 * base.cov.amax() || base.cov.clone().cholesky().is_none() {
            return Err(bad("the base covariance is not symmetric positive definite".into()));
        }
        let mut est = Self::new(scenario, n, base, window);
        est.base_step = snapshot.base_step as usize;
        for (i, st) in snapshot.steps.iter().enumerate() {
            let step = est.base_step + i;
            if st.controls.len() != n || st.predicted.len() != n {
                return Err(bad(format!("step {step} has controls for {} quadrotors, not {n}", st.controls.len())));
            }
            let finite = |u: &[f64; 3]| u.iter().all(|x| x.is_finite());
            if !st.predicted.iter().chain(st.controls.iter().flatten()).all(finite)
                || !st.measurements.iter().all(|m| finite(&m.z))
            {
                return Err(bad(format!("a non-finite number at step {step}")));
            }
            est.open_step(step, st.predicted.iter().map(|u| Vector3::from(*u)).collect());
            for (j, c) in st.controls.iter().enumerate() {
                if let Some(u) = c {
                    est.add_control(step, j, Vector3::from(*u));
                }
            }
            for m in &st.measurements {
                if !est.add_measurement(step, &Measurement::from(m)) {
                    return Err(bad(format!("step {step} has a measurement of an unknown pair {:?}", m.pair)));
                }
            }
        }
        est.refresh().map_err(SnapshotError::Filter)?;
        Ok(est)
    }

    /// The steps of the window whose executed control of `robot` has not arrived, and the sum of
    /// the controls predicted for them (what the estimate moved it by instead).
    pub fn unknown_controls(&self, robot: usize) -> NeighbourKnowledge {
        let mut k = NeighbourKnowledge::default();
        for d in self.data.iter().filter(|d| d.controls.get(robot).is_some_and(Option::is_none)) {
            k.unknown_steps += 1;
            k.predicted_sum += d.predicted[robot];
        }
        k
    }

    /// Whether the executed control of `robot` at `step` is known (false outside the window).
    pub fn knows_control(&self, step: usize, robot: usize) -> bool {
        step >= self.base_step
            && self.data.get(step - self.base_step).is_some_and(|d| d.controls.get(robot).is_some_and(Option::is_some))
    }
}
