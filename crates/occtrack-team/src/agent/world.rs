//! The world agent: truth, sensing, the fixed cameras and the clock of a decentralized team.

use std::collections::{BTreeSet, VecDeque};

use nalgebra::Vector3;
use occtrack_core::Scenario;
use occtrack_core::estimation::Measurement;
use occtrack_core::geometry::SeparationShape;
use occtrack_core::model::{JointModel, Observer, StateLayout};
use occtrack_sim::{BodyMetrics, Sensing, TargetPath, Truth};

use crate::message::{Body, Sender, StepShare, WireMeasurement};

use super::quadrotor::AgentReport;
use super::routing::{Key, Outbox};

/// What the world recorded at one step (at t_{k+1}).
#[derive(Debug, Clone, PartialEq)]
pub struct TeamStepRecord {
    /// Step k.
    pub step: usize,
    /// True target position.
    pub target: [f64; 2],
    /// Each quadrotor agent's report after fusing this step (`None`: dead or not reported).
    pub reports: Vec<Option<AgentReport>>,
    /// Metrics of the true bodies.
    pub bodies: BodyMetrics,
    /// Measurements taken.
    pub measurements: usize,
    /// Measurements of the target taken.
    pub target_measurements: usize,
    /// Quadrotor agents alive during the step.
    pub alive: usize,
    /// Executed controls (zero for a dead agent).
    pub controls: Vec<Vector3<f64>>,
    /// Every measurement taken, in the canonical pair order (kept with `keep_log`).
    pub log: Vec<Measurement>,
    /// True quadrotor positions.
    pub quadrotors: Vec<Vector3<f64>>,
}

/// The world: truth, sensing, the fixed cameras and the clock.
#[derive(Debug)]
pub struct WorldAgent {
    scenario: Scenario,
    n: usize,
    steps: usize,
    truth: Truth,
    sensing: Sensing,
    shape: SeparationShape,
    layout: StateLayout,
    cameras: usize,
    window: usize,
    step: usize,
    alive: Vec<bool>,
    /// Gone quadrotors that said hello: they join at the next tick (at their scheduled restart,
    /// if they have one).
    requests: BTreeSet<usize>,
    /// Each quadrotor's scheduled restart step (`communication.kill[].restart`).
    restarts: Vec<Option<usize>>,
    actuations: Vec<Option<Vector3<f64>>>,
    /// Quadrotors with no actuation at the step just moved (their bodies hovered).
    hovered: Vec<u32>,
    done: Vec<bool>,
    camera_history: Vec<VecDeque<StepShare>>,
    /// One record per step.
    pub records: Vec<TeamStepRecord>,
    /// The quadrotors' reported plan times, milliseconds.
    pub plan_times_ms: Vec<f64>,
    keep_log: bool,
    finished: bool,
    /// The truth has moved for the current step (waiting for `done`).
    advanced: bool,
    ms: Vec<Measurement>,
}

impl WorldAgent {
    /// The world of `scenario` with the team starting at `initial`, the target on `path`.
    pub fn new(scenario: &Scenario, initial: &[Vector3<f64>], path: &TargetPath, seed: u64, keep_log: bool) -> Self {
        let n = initial.len();
        Self {
            scenario: scenario.clone(),
            n,
            steps: scenario.simulation.steps,
            truth: Truth::new(scenario, initial, path, seed),
            sensing: Sensing::new(scenario, n, seed),
            shape: SeparationShape::from_scenario(scenario),
            layout: JointModel::new(scenario, n).layout,
            cameras: scenario.cameras.len(),
            window: scenario.communication.window,
            step: 0,
            alive: vec![true; n],
            requests: BTreeSet::new(),
            restarts: (0..n)
                .map(|i| {
                    let c = &scenario.communication;
                    c.kill.iter().filter(|k| k.quadrotor == i).min_by_key(|k| k.step).and_then(|k| k.restart)
                })
                .collect(),
            actuations: vec![None; n],
            hovered: Vec::new(),
            done: vec![false; n],
            camera_history: vec![VecDeque::new(); scenario.cameras.len()],
            records: Vec::new(),
            plan_times_ms: Vec::new(),
            keep_log,
            finished: false,
            advanced: false,
            ms: Vec::new(),
        }
    }

    /// The step the world is at.
    pub fn step(&self) -> usize {
        self.step
    }

    /// Whether the episode is over.
    pub fn finished(&self) -> bool {
        self.finished
    }

    /// Whether it receives messages on `key`.
    pub fn wants(&self, key: &Key) -> bool {
        matches!(key, Key::Actuation(_) | Key::Done(_) | Key::Hello(_))
    }

    fn apply_kills(&mut self, step: usize) {
        for k in &self.scenario.communication.kill {
            if step == k.step && k.quadrotor < self.n {
                self.alive[k.quadrotor] = false;
            }
        }
    }

    /// The first message of the episode.
    pub fn start(&mut self, out: &mut Outbox) {
        self.apply_kills(0);
        out.push((
            Key::Tick,
            Body::Tick { step: 0, shared: Vec::new(), joining: Vec::new(), sponsor: None, hovered: Vec::new() },
        ));
    }

    /// Reacts to one message.
    pub fn handle(&mut self, body: Body, out: &mut Outbox) {
        match body {
            Body::Actuation { step, robot, control } if step as usize == self.step && (robot as usize) < self.n => {
                self.actuations[robot as usize] = Some(Vector3::from(control));
            }
            Body::Report { step, robot, estimate, cov, trace, plan_ms } => {
                if (step as usize) < self.steps {
                    self.plan_times_ms.push(plan_ms);
                }
                if let Some(r) = self.records.get_mut(step as usize)
                    && let Some(slot) = r.reports.get_mut(robot as usize)
                {
                    *slot = Some(AgentReport { estimate, cov, trace });
                }
            }
            Body::Done { step, robot } if step as usize == self.step && (robot as usize) < self.n => {
                self.done[robot as usize] = true;
            }
            Body::Hello { robot } if (robot as usize) < self.n && !self.alive[robot as usize] && !self.finished => {
                self.requests.insert(robot as usize);
            }
            _ => return,
        }
        self.check(out);
    }

    /// Quadrotor agent `robot` is gone (its process died): its body stays, hovering, and the
    /// world no longer waits for it.
    pub fn on_gone(&mut self, robot: usize, out: &mut Outbox) {
        if robot < self.n && self.alive[robot] {
            self.alive[robot] = false;
            self.check(out);
        }
    }

    /// Moves on for as long as every live quadrotor has done its part.
    fn check(&mut self, out: &mut Outbox) {
        loop {
            if self.step >= self.steps {
                self.maybe_stop(out);
                return;
            }
            let all = |v: &[bool]| (0..self.n).all(|i| !self.alive[i] || v[i]);
            let actuated: Vec<bool> = self.actuations.iter().map(Option::is_some).collect();
            if !self.advanced && all(&actuated) {
                self.advance(out);
                self.advanced = true;
            } else if self.advanced && all(&self.done) {
                let next = self.step + 1;
                // A scheduled restart joins at its step: wait for its hello.
                if next < self.steps
                    && (0..self.n)
                        .any(|i| !self.alive[i] && self.restarts[i] == Some(next) && !self.requests.contains(&i))
                {
                    return;
                }
                let shared: Vec<Sender> = (0..self.n)
                    .filter(|&i| self.alive[i])
                    .map(|i| Sender::Quadrotor(i as u32))
                    .chain((0..self.cameras).map(|c| Sender::Camera(c as u32)))
                    .collect();
                self.step = next;
                self.advanced = false;
                self.apply_kills(self.step);
                let joining: Vec<u32> = if next < self.steps {
                    let ready: Vec<usize> = self
                        .requests
                        .iter()
                        .copied()
                        .filter(|&i| !self.alive[i] && self.restarts[i].is_none_or(|r| r <= next))
                        .collect();
                    for &i in &ready {
                        self.requests.remove(&i);
                        self.alive[i] = true;
                    }
                    ready.into_iter().map(|i| i as u32).collect()
                } else {
                    Vec::new()
                };
                self.actuations.iter_mut().for_each(|a| *a = None);
                self.done.iter_mut().for_each(|d| *d = false);
                let hovered = std::mem::take(&mut self.hovered);
                // Killed at this very step, a quadrotor that shared the last one cannot answer.
                let sponsor = shared.iter().find_map(|s| match s {
                    Sender::Quadrotor(i) if self.alive[*i as usize] && !joining.contains(i) => Some(*i),
                    _ => None,
                });
                out.push((Key::Tick, Body::Tick { step: self.step as u64, shared, joining, sponsor, hovered }));
            } else {
                return;
            }
        }
    }

    /// After the last tick, stops once every live quadrotor has reported the last step.
    fn maybe_stop(&mut self, out: &mut Outbox) {
        if self.finished || self.step < self.steps {
            return;
        }
        let last = self.steps - 1;
        if (0..self.n).all(|i| !self.alive[i] || self.records[last].reports[i].is_some()) {
            self.finished = true;
            out.push((Key::Tick, Body::Stop));
        }
    }

    fn advance(&mut self, out: &mut Outbox) {
        let u: Vec<Vector3<f64>> = self.actuations.iter().map(|a| a.unwrap_or_else(Vector3::zeros)).collect();
        self.hovered = (0..self.n).filter(|&i| self.actuations[i].is_none()).map(|i| i as u32).collect();
        self.truth.step(&u);
        let zeros = nalgebra::DVector::zeros(self.layout.dim());
        let state = self.truth.state(&self.layout, &zeros);
        self.sensing.measure(&state, &self.truth.quadrotors, &mut self.ms);
        let k = self.step as u64;
        for i in 0..self.n {
            if self.alive[i] {
                let own: Vec<WireMeasurement> = self
                    .ms
                    .iter()
                    .filter(|m| m.pair.observer == Observer::Quadrotor(i))
                    .map(WireMeasurement::from)
                    .collect();
                out.push((Key::Sense(i as u32), Body::Sense { step: k, robot: i as u32, measurements: own }));
            }
        }
        for c in 0..self.cameras {
            let measurements: Vec<WireMeasurement> =
                self.ms.iter().filter(|m| m.pair.observer == Observer::Camera(c)).map(WireMeasurement::from).collect();
            let h = &mut self.camera_history[c];
            h.push_back(StepShare { step: k, control: None, measurements });
            while h.len() > self.window {
                h.pop_front();
            }
            let sender = Sender::Camera(c as u32);
            out.push((
                Key::Share(sender),
                Body::Share { step: k, sender, history: h.iter().cloned().collect(), plan: Vec::new() },
            ));
        }
        let target = self.truth.target();
        let target_measurements =
            self.ms.iter().filter(|m| m.pair.observed == occtrack_core::model::Entity::Target(0)).count();
        self.records.push(TeamStepRecord {
            step: self.step,
            target: [target.x, target.y],
            reports: vec![None; self.n],
            bodies: BodyMetrics::of(&self.truth.quadrotors, &self.shape, &self.scenario),
            measurements: self.ms.len(),
            target_measurements,
            alive: self.alive.iter().filter(|a| **a).count(),
            controls: u,
            log: if self.keep_log { self.ms.clone() } else { Vec::new() },
            quadrotors: self.truth.quadrotors.clone(),
        });
    }
}
