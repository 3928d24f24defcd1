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
//! control (from j's last plan, clamped into j's rate interval) and widens j's position
//! variance per axis by [`ReplayEstimator::spread`]: Δt² times the variance of a control that
//! changed by m increments spread uniformly over ±`communication.max_control_change` since its
//! newest known control m steps earlier (at most a control spread uniformly over the box), so
//! the belief stays consistent whatever j really did within its bound. The widening is fixed
//! when the step is opened and travels with a snapshot. When the control arrives in the window
//! the replay removes it.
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

use occtrack_planning::{NeighbourKnowledge, rate_interval, reachable_interval};

use crate::message::{SnapshotStep, WindowSnapshot, WireMeasurement};

/// One step's data as known so far.
#[derive(Debug, Clone)]
struct StepData {
    controls: Vec<Option<Vector3<f64>>>,
    predicted: Vec<Vector3<f64>>,
    /// Position variance per axis added where the control is unknown (fixed at opening).
    spread: Vec<f64>,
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
    dt: f64,
    u_max: f64,
    /// `communication.max_control_change`.
    rate_bound: f64,
    /// Each quadrotor's newest known control among the steps that left the window.
    left_window: Vec<Option<(usize, Vector3<f64>)>>,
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
        let pairs = all_pairs(scenario.cameras.len(), n, 1);
        let dt = scenario.world.dt;
        Self {
            ekf: JointEkf::new(JointModel::new(scenario, n)),
            pair_index: pairs.iter().enumerate().map(|(i, p)| (*p, i)).collect(),
            pairs,
            window: window.max(1),
            dt,
            u_max: scenario.quadrotor.u_max,
            rate_bound: scenario.communication.max_control_change,
            left_window: vec![None; n],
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
    /// quadrotors whose executed control is not known yet. Where it stays unknown, the filter
    /// widens that quadrotor's position variance by [`Self::spread`] of this step.
    pub fn open_step(&mut self, step: usize, predicted: Vec<Vector3<f64>>) {
        let spread = (0..predicted.len()).map(|j| self.spread(j, step)).collect();
        self.open_step_with(step, predicted, spread);
    }

    fn open_step_with(&mut self, step: usize, predicted: Vec<Vector3<f64>>, spread: Vec<f64>) {
        assert_eq!(step, self.steps(), "steps are opened in order");
        let n = predicted.len();
        self.data.push_back(StepData {
            controls: vec![None; n],
            predicted,
            spread,
            measurements: BTreeMap::new(),
            fused: false,
        });
        self.after.push_back(self.base.clone());
        self.mark(step);
    }

    /// The variance per axis, m², that an unknown control of `robot` at `step` adds to its
    /// position: dt² times the variance of the control's deviation from its prediction. With
    /// its newest known control m steps earlier, the control has changed by m increments of at
    /// most `communication.max_control_change` (ε) each; spread uniformly, they add m·ε²/3,
    /// never more than a control spread uniformly over the box, u_max²/3.
    pub fn spread(&self, robot: usize, step: usize) -> f64 {
        let box_var = self.u_max * self.u_max / 3.0;
        let (age, _) = self.newest_known(robot, step);
        self.dt * self.dt * (age as f64 * self.rate_bound * self.rate_bound / 3.0).min(box_var)
    }

    /// `robot`'s newest known control of a step before `step`, with its age (`step` minus
    /// that step, at least 1). The team starts at rest: without a control heard of, the
    /// newest known one is the hover before step 0 (zero, `step + 1` steps old), which every
    /// agent's rate bound has counted from (an agent's own first interval is around zero too,
    /// and a restarted or gone agent's body hovers), so the intervals of a teammate never
    /// heard from grow by ε per step from zero instead of starting at the whole box.
    fn newest_known(&self, robot: usize, step: usize) -> (usize, Vector3<f64>) {
        let in_window = self
            .data
            .iter()
            .enumerate()
            .take(step.saturating_sub(self.base_step))
            .rev()
            .find_map(|(i, d)| d.controls.get(robot).copied().flatten().map(|u| (self.base_step + i, u)));
        in_window
            .or(self.left_window.get(robot).copied().flatten())
            .filter(|(s, _)| *s < step)
            .map_or((step + 1, Vector3::zeros()), |(s, u)| (step - s, u))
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
            let oldest = self.data.pop_front().expect("more than the window");
            for (j, c) in oldest.controls.iter().enumerate() {
                if let (Some(u), Some(slot)) = (c, self.left_window.get_mut(j)) {
                    *slot = Some((self.base_step, *u));
                }
            }
            self.base = self.after.pop_front().expect("one belief per step");
            self.base_step += 1;
        }
        Ok(())
    }

    fn fuse(&mut self, i: usize, belief: &mut Belief) -> Result<(), EstimationError> {
        let d = &self.data[i];
        let u: Vec<Vector3<f64>> = d.controls.iter().zip(&d.predicted).map(|(c, p)| c.unwrap_or(*p)).collect();
        self.ekf.predict(belief, &u)?;
        for (j, c) in d.controls.iter().enumerate() {
            if c.is_none() {
                let o = self.ekf.model().layout.quadrotor(j);
                for a in 0..3 {
                    belief.cov[(o + a, o + a)] += d.spread[j];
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

    /// The belief after the step `k` steps before the newest opened one (the base belief
    /// when the window holds fewer; call [`Self::refresh`] first).
    pub fn belief_before(&self, k: usize) -> &Belief {
        match self.after.len().checked_sub(k + 1) {
            Some(i) => &self.after[i],
            None => &self.base,
        }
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
                    spread: d.spread.clone(),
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
            if st.controls.len() != n || st.predicted.len() != n || st.spread.len() != n {
                return Err(bad(format!(
                    "step {step} has {} controls, {} predicted controls and {} spreads, a team of {n} needs {n} of each",
                    st.controls.len(),
                    st.predicted.len(),
                    st.spread.len()
                )));
            }
            let finite = |u: &[f64; 3]| u.iter().all(|x| x.is_finite());
            if !st.predicted.iter().chain(st.controls.iter().flatten()).all(finite)
                || !st.measurements.iter().all(|m| finite(&m.z))
            {
                return Err(bad(format!("a non-finite number at step {step}")));
            }
            if !st.spread.iter().all(|v| v.is_finite() && *v >= 0.0) {
                return Err(bad(format!("step {step} has a spread that is not a finite number ≥ 0")));
            }
            est.open_step_with(step, st.predicted.iter().map(|u| Vector3::from(*u)).collect(), st.spread.clone());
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

    /// Where `robot`'s control at `step` can lie by its rate bound alone: within
    /// m times `communication.max_control_change` of its newest known control, m steps
    /// before `step` (the hover before step 0 when none is known), per axis, and inside the
    /// control box. A prediction of its control is clamped into this interval.
    pub fn rate_interval(&self, robot: usize, step: usize) -> (Vector3<f64>, Vector3<f64>) {
        let (age, u) = self.newest_known(robot, step);
        rate_interval(&u, age, self.rate_bound, self.u_max)
    }

    /// The interval of `robot`'s true control at `step` for the safety layer: its
    /// [`reachable_interval`] from its newest known control.
    fn true_interval(&self, robot: usize, step: usize) -> (Vector3<f64>, Vector3<f64>) {
        let (age, u) = self.newest_known(robot, step);
        reachable_interval(&u, age, self.rate_bound, self.u_max)
    }

    /// What the estimate assumes of `robot`'s motion: the steps of the window whose executed
    /// control has not arrived, the sum of the controls predicted for them (what the estimate
    /// moved it by instead), the sums of the ends of their true controls' intervals, and the
    /// interval of its next control (the step to be opened next).
    pub fn unknown_controls(&self, robot: usize) -> NeighbourKnowledge {
        let mut k = NeighbourKnowledge::boxed(self.u_max, self.dt, 0, Vector3::zeros());
        for (i, d) in self.data.iter().enumerate() {
            if d.controls.get(robot).is_some_and(Option::is_none) {
                let (lo, hi) = self.true_interval(robot, self.base_step + i);
                k.unknown_steps += 1;
                k.predicted_sum += d.predicted[robot];
                k.added_variance += d.spread[robot];
                k.low_sum += lo;
                k.high_sum += hi;
            }
        }
        k.next = self.true_interval(robot, self.steps());
        k
    }

    /// Whether the executed control of `robot` at `step` is known (false outside the window).
    pub fn knows_control(&self, step: usize, robot: usize) -> bool {
        step >= self.base_step
            && self.data.get(step - self.base_step).is_some_and(|d| d.controls.get(robot).is_some_and(Option::is_some))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn estimator(window: usize) -> (Scenario, ReplayEstimator) {
        let s = Scenario::default();
        let quads = [Vector3::new(0.0, 0.0, 1.0), Vector3::new(1.0, 0.0, 2.0)];
        let b = Belief::initial(&s, &quads, nalgebra::Vector2::zeros(), nalgebra::Vector2::zeros());
        (s.clone(), ReplayEstimator::new(&s, 2, b, window))
    }

    #[test]
    fn belief_before_counts_back_from_the_newest_step_and_stops_at_the_base() {
        let (_, mut est) = estimator(3);
        let initial = est.belief().clone();
        assert_eq!(est.belief_before(0), &initial);
        let mut traces = Vec::new();
        for step in 0..5 {
            est.open_step(step, vec![Vector3::zeros(); 2]);
            est.refresh().unwrap();
            traces.push(est.belief().cov.trace());
        }
        // Five steps in a window of three: the newest is step 4, k steps back is step 4 − k,
        // and before step 2 only the base (the belief after step 1) is kept. Every step
        // widens the belief (no measurement), so the traces tell the steps apart.
        assert!(traces.windows(2).all(|w| w[1] > w[0]), "{traces:?}");
        for k in 0..3 {
            assert_eq!(est.belief_before(k).cov.trace(), traces[4 - k], "k = {k}");
        }
        assert_eq!(est.belief_before(0), est.belief());
        for k in 3..6 {
            assert_eq!(est.belief_before(k).cov.trace(), traces[1], "k = {k}: the base");
        }
    }

    #[test]
    fn an_unknown_control_spreads_by_its_age_and_its_interval_grows_by_the_rate_bound() {
        let (s, mut est) = estimator(8);
        let (eps, u_max, dt) = (s.communication.max_control_change, s.quadrotor.u_max, s.world.dt);
        let box_spread = (u_max * dt).powi(2) / 3.0;
        // Nothing heard: the team starts at rest, so step 0's control is within ε of the
        // hover before it (one increment, ε²/3), and step m's within (m + 1)ε, up to the box
        // (the spread of a control uniform over it) once (m + 1)ε²/3 passes u_max²/3.
        assert!((est.spread(1, 0) - dt * dt * eps * eps / 3.0).abs() < 1e-15);
        assert_eq!(est.rate_interval(1, 0), (Vector3::repeat(-eps), Vector3::repeat(eps)));
        let late = (3.0 * (u_max / eps).powi(2)) as usize;
        assert!((est.spread(1, late) - box_spread).abs() < 1e-15 && est.spread(1, 2) < box_spread);
        assert_eq!(est.rate_interval(1, late), (Vector3::repeat(-u_max), Vector3::repeat(u_max)));
        let u = Vector3::new(0.5, -0.95, 0.0);
        est.open_step(0, vec![Vector3::zeros(); 2]);
        est.add_control(0, 1, u);
        for step in 1..4 {
            est.open_step(step, vec![u; 2]);
        }
        est.refresh().unwrap();
        // Three steps after the known control (steps 1, 2, 3 unknown; the next is step 4):
        // m·ε²/3 per step, hand-computed, below the box's.
        for (step, m) in [(1, 1.0), (2, 2.0), (3, 3.0)] {
            let want = dt * dt * m * eps * eps / 3.0;
            assert!((est.spread(1, step) - want).abs() < 1e-15 && want < box_spread, "step {step}");
        }
        let (lo, hi) = est.rate_interval(1, 4);
        assert!((lo - Vector3::new(0.5 - 4.0 * eps, -u_max, -4.0 * eps)).amax() < 1e-12, "{lo}");
        assert!((hi - Vector3::new((0.5 + 4.0 * eps).min(u_max), -0.95 + 4.0 * eps, 4.0 * eps)).amax() < 1e-12);
        // The safety layer's intervals also reach zero by braking at any step: m steps after u,
        // the hull of [u ± mε] and [±(m − 1)ε].
        let k = est.unknown_controls(1);
        assert_eq!(k.unknown_steps, 3);
        let next_lo = Vector3::new((0.5 - 4.0 * eps).min(-3.0 * eps), -u_max, -4.0 * eps);
        assert!((k.next.0 - next_lo).amax() < 1e-12, "{:?}", k.next);
        let low: Vector3<f64> = (1..4)
            .map(|m| {
                let m = m as f64;
                Vector3::new((0.5 - m * eps).min(-(m - 1.0) * eps), (-0.95 - m * eps).max(-u_max), -m * eps)
            })
            .sum();
        assert!((k.low_sum - low).amax() < 1e-12, "{} vs {low}", k.low_sum);
        assert!((k.predicted_sum - 3.0 * u).amax() < 1e-12);
        let spread: f64 = (1..4).map(|step| est.spread(1, step)).sum();
        assert!((k.added_variance - spread).abs() < 1e-15);
        // The filter widened quadrotor 1 by exactly those spreads (against the same steps with
        // the controls known).
        let mut known = estimator(8).1;
        for step in 0..4 {
            known.open_step(step, vec![u; 2]);
            known.add_control(step, 1, u);
        }
        known.refresh().unwrap();
        let o = 3;
        let gap = est.belief().cov[(o, o)] - known.belief().cov[(o, o)];
        assert!((gap - spread).abs() < 1e-12, "{gap} vs {spread}");
    }
}
