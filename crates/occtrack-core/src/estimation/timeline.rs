//! Measurements fused at their capture times, a late one by replaying the filter from its
//! time (MODEL.md §3.2, cameras with their own rates and latencies).
//!
//! Step k runs from t_k = k·Δt to t_{k+1} with the velocities flown held. The measurements
//! captured in (t_k, t_{k+1}] are fused in time order: the filter predicts to the first capture
//! time, fuses every measurement captured then (in the order they were given), predicts to the
//! next, and so on, and predicts the rest of the step ([`JointEkf::predict_over`]). Captures
//! within 1 ns of each other are one instant; a capture within 1 ns of a tick belongs to the
//! step it ends.
//!
//! **Out of sequence.** A measurement that arrives after the step it was captured in has been
//! fused (a camera's latency) is inserted into that step, after those captured no later than
//! it, and the filter is re-run from that step's starting belief through the current step with
//! the velocities and measurements it had: the belief is then exactly the one a filter that had
//! every measurement on time would have (out-of-sequence handling by replay, as the
//! decentralized agents do, MODEL.md §15.2). The timeline keeps the `window` steps before the
//! current one; an older measurement is counted as too late and not fused.
//!
//! With every capture on a tick and no latency the timeline does what the episode's filter
//! does: predict over Δt, then fuse the step's measurements in order, bit for bit.

use std::collections::VecDeque;

use nalgebra::Vector3;

use super::{Belief, JointEkf, Measurement};
use crate::error::EstimationError;

/// Two instants closer than this are one (s).
pub const SAME_INSTANT_S: f64 = 1e-9;

/// A measurement with the time it was captured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timed {
    /// Capture time, seconds from the episode's start.
    pub time: f64,
    /// The measurement.
    pub measurement: Measurement,
}

#[derive(Debug, Clone)]
struct Step {
    /// The belief at t_k.
    start: Belief,
    flown: Vec<Vector3<f64>>,
    /// Captured in (t_k, t_{k+1}], in time order; the flag marks those given in the current call.
    captures: Vec<(Timed, Option<usize>)>,
}

/// Counters of a timeline.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TimelineStats {
    /// Measurements fused after the step they were captured in (by replay).
    pub late: usize,
    /// Steps re-run for them.
    pub replayed_steps: usize,
    /// Measurements older than the window, not fused.
    pub too_late: usize,
}

/// The filter's recent past: each of the last `window` steps' starting belief, velocities and
/// measurements.
#[derive(Debug, Clone)]
pub struct Timeline {
    dt: f64,
    window: usize,
    /// The absolute index of `steps[0]`.
    first: usize,
    steps: VecDeque<Step>,
    stats: TimelineStats,
    ms: Vec<Measurement>,
    variances: Vec<f64>,
}

impl Timeline {
    /// A timeline of steps of `dt` seconds keeping the `window` steps (at least 1) before the
    /// current one.
    pub fn new(dt: f64, window: usize) -> Self {
        Self {
            dt,
            window: window.max(1),
            first: 0,
            steps: VecDeque::new(),
            stats: TimelineStats::default(),
            ms: Vec::new(),
            variances: Vec::new(),
        }
    }

    /// The counters so far.
    pub fn stats(&self) -> TimelineStats {
        self.stats
    }

    /// The step whose interval (t_j, t_{j+1}] holds time `t` (a time within
    /// [`SAME_INSTANT_S`] of a tick belongs to the step it ends).
    pub fn step_of(&self, t: f64) -> isize {
        ((t - SAME_INSTANT_S) / self.dt).ceil() as isize - 1
    }

    /// Runs step `k` (the next one: steps are run in order from 0) with the velocities `flown`:
    /// `belief` holds for t_k on entry and for t_{k+1} on return, with every measurement of
    /// `arrived` fused at its capture time (captured no later than t_{k+1}). Returns, for each
    /// of `arrived`, the variance r of its update ([`JointEkf::update_all_logged`]; 0 for one too
    /// late to fuse).
    ///
    /// # Errors
    /// [`EstimationError`] from the filter; [`EstimationError::Dimension`] for a measurement
    /// captured after t_{k+1} or a step out of order.
    pub fn step(
        &mut self,
        ekf: &mut JointEkf,
        belief: &mut Belief,
        k: usize,
        flown: &[Vector3<f64>],
        arrived: &[Timed],
    ) -> Result<Vec<f64>, EstimationError> {
        if k != self.first + self.steps.len() {
            return Err(EstimationError::Dimension {
                what: "timeline step (steps run in order)".into(),
                expected: self.first + self.steps.len(),
                got: k,
            });
        }
        // Checked before anything changes, so that a refused call leaves the timeline as it was.
        if let Some(m) = arrived.iter().find(|m| self.step_of(m.time) > k as isize) {
            return Err(EstimationError::Dimension {
                what: format!("step of a measurement captured at {} s (after the step's end)", m.time),
                expected: k,
                got: self.step_of(m.time).max(0) as usize,
            });
        }
        self.steps.push_back(Step { start: belief.clone(), flown: flown.to_vec(), captures: Vec::new() });
        let mut earliest = k;
        let mut variances = vec![0.0; arrived.len()];
        for (index, m) in arrived.iter().enumerate() {
            let j = self.step_of(m.time);
            if j < self.first as isize {
                self.stats.too_late += 1;
                continue;
            }
            let j = j as usize;
            if j < k {
                self.stats.late += 1;
            }
            earliest = earliest.min(j);
            let captures = &mut self.steps[j - self.first].captures;
            let at = captures.partition_point(|(c, _)| c.time <= m.time + SAME_INSTANT_S);
            captures.insert(at, (*m, Some(index)));
        }
        self.stats.replayed_steps += k - earliest;
        *belief = self.steps[earliest - self.first].start.clone();
        for s in earliest..=k {
            if s > earliest {
                self.steps[s - self.first].start = belief.clone();
            }
            self.run(ekf, belief, s, &mut variances)?;
        }
        for step in self.steps.iter_mut() {
            for (_, fresh) in step.captures.iter_mut() {
                *fresh = None;
            }
        }
        while self.steps.len() > self.window {
            self.steps.pop_front();
            self.first += 1;
        }
        Ok(variances)
    }

    /// Runs step `s` from its starting belief in `belief`, writing the variances of the
    /// measurements given in this call into `out`.
    fn run(
        &mut self,
        ekf: &mut JointEkf,
        belief: &mut Belief,
        s: usize,
        out: &mut [f64],
    ) -> Result<(), EstimationError> {
        let step = &self.steps[s - self.first];
        let (start, end) = (s as f64 * self.dt, (s + 1) as f64 * self.dt);
        let mut t = start;
        let mut i = 0;
        while i < step.captures.len() {
            let tc = step.captures[i].0.time;
            let mut j = i;
            while j < step.captures.len() && step.captures[j].0.time - tc <= SAME_INSTANT_S {
                j += 1;
            }
            // A capture at the step's end is at t_{k+1} (a whole step: `predict_over` takes an
            // interval within 1 ns of Δt as one).
            let at = if (end - tc).abs() <= SAME_INSTANT_S { end } else { tc };
            if at - t > SAME_INSTANT_S {
                ekf.predict_over(belief, &step.flown, at - t)?;
                t = at;
            }
            self.ms.clear();
            self.ms.extend(step.captures[i..j].iter().map(|(c, _)| c.measurement));
            ekf.update_all_logged(belief, &self.ms, &mut self.variances)?;
            for ((_, fresh), r) in step.captures[i..j].iter().zip(&self.variances) {
                if let Some(index) = fresh {
                    out[*index] = *r;
                }
            }
            i = j;
        }
        if end - t > SAME_INSTANT_S {
            ekf.predict_over(belief, &step.flown, end - t)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Scenario;
    use crate::model::{Entity, JointModel, Observer, Pair};

    fn setup() -> (Scenario, JointEkf, Belief) {
        let sc = Scenario::default();
        let n = sc.team.count;
        let ekf = JointEkf::new(JointModel::new(&sc, n));
        let starts = [(nalgebra::Vector2::new(0.3, -0.2), nalgebra::Vector2::new(0.2, 0.1))];
        let belief = Belief::initial_targets(&sc, &sc.team.initial_positions(), &starts);
        (sc, ekf, belief)
    }

    fn fix(observer: Observer, observed: Entity, z: [f64; 3]) -> Measurement {
        Measurement { pair: Pair { observer, observed }, z: Vector3::from(z) }
    }

    fn close(a: &Belief, b: &Belief) -> f64 {
        (&a.mean - &b.mean).amax().max((&a.cov - &b.cov).amax())
    }

    /// Every capture on the tick it ends, nothing late: the timeline is predict(Δt) then
    /// update_all, bit for bit.
    #[test]
    fn on_the_ticks_it_is_the_step_filter() {
        let (_, mut ekf, b0) = setup();
        let mut timeline = Timeline::new(0.1, 4);
        let (mut a, mut b) = (b0.clone(), b0);
        let u = vec![Vector3::new(0.2, -0.1, 0.05); 3];
        for k in 0..5 {
            let end = (k + 1) as f64 * 0.1;
            let ms = [
                fix(Observer::Camera(0), Entity::Target(0), [0.3 + 0.01 * k as f64, -0.2, 0.0]),
                fix(Observer::Quadrotor(1), Entity::Quadrotor(0), [0.5, -0.9, 0.1]),
            ];
            let timed: Vec<Timed> = ms.iter().map(|m| Timed { time: end, measurement: *m }).collect();
            timeline.step(&mut ekf, &mut a, k, &u, &timed).unwrap();
            ekf.predict(&mut b, &u).unwrap();
            ekf.update_all(&mut b, &ms).unwrap();
            assert_eq!(a, b, "step {k}");
        }
        assert_eq!(timeline.stats(), TimelineStats::default());
    }

    /// A measurement that arrives two steps late, fused by replay, gives the belief of a
    /// timeline that had it on time (the reference: the same measurements, all given in the
    /// step they were captured in), to rounding; and a different one from leaving it out.
    #[test]
    fn a_late_measurement_replays_to_the_on_time_belief() {
        let (_, mut ekf, b0) = setup();
        let u = vec![Vector3::new(0.2, -0.1, 0.05), Vector3::new(-0.1, 0.0, 0.0), Vector3::zeros()];
        let target = |t: f64| fix(Observer::Camera(0), Entity::Target(0), [0.3 + 0.2 * t, -0.2 + 0.1 * t, 0.0]);
        let quad = |t: f64| fix(Observer::Quadrotor(2), Entity::Target(0), [0.3 + 0.2 * t - 1.0, -0.2, -1.0]);
        // Camera 0 at 7 Hz with 0.25 s of latency, the on-board cameras on the ticks.
        let captures: Vec<Timed> =
            (1..8).map(|j| j as f64 / 7.0).map(|t| Timed { time: t, measurement: target(t) }).collect();
        let (mut late, mut on_time, mut without) = (b0.clone(), b0.clone(), b0);
        let (mut tl, mut to, mut tw) = (Timeline::new(0.1, 5), Timeline::new(0.1, 5), Timeline::new(0.1, 5));
        for k in 0..10 {
            let end = (k + 1) as f64 * 0.1;
            let onboard = Timed { time: end, measurement: quad(end) };
            let mut arrived: Vec<Timed> =
                captures.iter().filter(|c| tl.step_of(c.time + 0.25) == k as isize).copied().collect();
            arrived.push(onboard);
            let mut in_step: Vec<Timed> =
                captures.iter().filter(|c| to.step_of(c.time) == k as isize).copied().collect();
            in_step.push(onboard);
            tl.step(&mut ekf, &mut late, k, &u, &arrived).unwrap();
            to.step(&mut ekf, &mut on_time, k, &u, &in_step).unwrap();
            tw.step(&mut ekf, &mut without, k, &u, &[onboard]).unwrap();
        }
        // Captures at 1/7, …, 7/7 s arrive 0.25 s later: those arriving by 1.0 s (the first five)
        // fused, the last two not yet.
        let s = tl.stats();
        assert_eq!(s.late, 5, "{s:?}");
        assert!(s.replayed_steps >= 10, "{s:?}");
        assert_eq!(s.too_late, 0);
        // The on-time timeline with only the five that arrived is the reference.
        let mut reference = setup().2;
        let mut tr = Timeline::new(0.1, 5);
        for k in 0..10 {
            let end = (k + 1) as f64 * 0.1;
            let mut in_step: Vec<Timed> = captures
                .iter()
                .filter(|c| c.time + 0.25 <= 1.0 + SAME_INSTANT_S && tr.step_of(c.time) == k as isize)
                .copied()
                .collect();
            in_step.push(Timed { time: end, measurement: quad(end) });
            tr.step(&mut ekf, &mut reference, k, &u, &in_step).unwrap();
        }
        assert!(close(&late, &reference) < 1e-12, "{}", close(&late, &reference));
        assert!(close(&late, &without) > 1e-4, "the late fixes changed nothing: a vacuous pass");
        assert!(close(&on_time, &reference) > 1e-6, "the last two fixes changed nothing");
        let t = &on_time;
        assert!(t.cov.iter().all(|v| v.is_finite()));
    }

    /// A measurement older than the window is counted and not fused.
    #[test]
    fn older_than_the_window_is_too_late() {
        let (_, mut ekf, mut b) = setup();
        let mut tl = Timeline::new(0.1, 2);
        let u = vec![Vector3::zeros(); 3];
        for k in 0..4 {
            tl.step(&mut ekf, &mut b, k, &u, &[]).unwrap();
        }
        let before = b.clone();
        let m = Timed { time: 0.05, measurement: fix(Observer::Camera(0), Entity::Target(0), [0.3, -0.2, 0.0]) };
        let r = tl.step(&mut ekf, &mut b, 4, &u, &[m]).unwrap();
        assert_eq!(r, vec![0.0]);
        assert_eq!(tl.stats().too_late, 1);
        let mut expected = before;
        ekf.predict(&mut expected, &u).unwrap();
        assert_eq!(b, expected);
        assert!(tl.step(&mut ekf, &mut b, 7, &u, &[]).is_err(), "steps out of order are refused");
    }

    /// Predictions over intervals that add up to Δt add up the quadrotors' noise exactly
    /// (random walk) and move the mean by the same amount; the target's constant-velocity
    /// mean too (its noise over two halves differs: the model is discretised per interval).
    #[test]
    fn sub_steps_compose() {
        let (_, ekf, b0) = setup();
        let u = vec![Vector3::new(0.3, 0.1, -0.2); 3];
        let (mut whole, mut parts) = (b0.clone(), b0);
        ekf.predict(&mut whole, &u).unwrap();
        ekf.predict_over(&mut parts, &u, 0.03).unwrap();
        ekf.predict_over(&mut parts, &u, 0.07).unwrap();
        assert!((&whole.mean - &parts.mean).amax() < 1e-14);
        let q = 9; // the quadrotors' block
        let d = (whole.cov.view((0, 0), (q, q)) - parts.cov.view((0, 0), (q, q))).amax();
        assert!(d < 1e-15, "{d}");
        assert!(ekf.predict_over(&mut parts, &u, -0.1).is_err());
    }
}
