//! A quadrotor agent: its own filter over a replay window, its best response to the others'
//! shared plans, its safety layer against their reachable sets (docs/MODEL.md §15.2–15.3).

use std::collections::{HashMap, HashSet, VecDeque};
use std::time::Instant;

use nalgebra::Vector3;
use occtrack_core::Scenario;
use occtrack_core::estimation::{Belief, Measurement};
use occtrack_core::model::{JointModel, StateLayout};
use occtrack_planning::{
    BestResponse, NeighbourKnowledge, PlanRequest, SafetyFilter, rate_interval, reachable_interval,
};

use crate::estimator::{EstimatorStats, ReplayEstimator};
use crate::message::{Body, HeldPlan, Sender, StepShare, WindowSnapshot, WireMeasurement};

use super::faults::fault_uniform;
use super::routing::{Key, Outbox};

/// An agent's planner (a trait object has no `Debug`: its name stands for it).
struct AgentPlanner(Box<dyn BestResponse>);

impl std::fmt::Debug for AgentPlanner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "AgentPlanner({})", self.0.name())
    }
}

impl std::ops::Deref for AgentPlanner {
    type Target = dyn BestResponse;
    fn deref(&self) -> &Self::Target {
        self.0.as_ref()
    }
}

impl std::ops::DerefMut for AgentPlanner {
    fn deref_mut(&mut self) -> &mut Self::Target {
        self.0.as_mut()
    }
}

/// A quadrotor's report of its belief after fusing a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AgentReport {
    /// Estimated target position.
    pub estimate: [f64; 2],
    /// Target position covariance (xx, xy, yy).
    pub cov: [f64; 3],
    /// Trace of the target block (the planner's block setting).
    pub trace: f64,
}

/// What a quadrotor agent counts.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct AgentStats {
    /// Shares dropped by the fault injection.
    pub dropped: usize,
    /// Shares delayed by the fault injection.
    pub delayed: usize,
    /// Shares whose newest step was older than the replay window when they arrived.
    pub too_late: usize,
    /// Planner wall times, summed, seconds.
    pub plan_seconds: f64,
    /// Plans made.
    pub plans: usize,
    /// Times it rejoined the team after a restart.
    pub rejoins: usize,
    /// Rejoins without a usable snapshot (no sponsor, or a snapshot that did not fit): it
    /// restarted from the common prior.
    pub rejoins_from_prior: usize,
    /// The estimator's counters.
    pub estimator: EstimatorStats,
}

/// A tick a quadrotor agent works on (the fields of [`Body::Tick`]).
#[derive(Debug, Clone)]
struct PendingTick {
    step: usize,
    shared: Vec<Sender>,
    joining: Vec<u32>,
    sponsor: Option<u32>,
    hovered: Vec<u32>,
}

/// Where a quadrotor agent is in its life.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Life {
    /// Part of the team.
    Active,
    /// Gone for good (killed without a restart, or the episode stopped).
    Dead,
    /// Gone and coming back: restarted at step `restart` (it says hello at the tick before),
    /// or a restarted process (`None`: its loop says hello) waiting for a tick that lists it.
    Down { restart: Option<usize> },
    /// Listed in the pending tick's `joining`: waiting for the sponsor's snapshot.
    Joining,
}

/// One quadrotor: its own joint EKF over a replay window, its own planner and safety layer.
#[derive(Debug)]
pub struct QuadrotorAgent {
    id: u32,
    scenario: Scenario,
    initial: Belief,
    n: usize,
    steps: usize,
    layout: StateLayout,
    block: occtrack_core::settings::TargetBlock,
    estimator: ReplayEstimator,
    planner: AgentPlanner,
    safety: SafetyFilter,
    window: usize,
    drop: f64,
    delay: usize,
    seed: u64,
    kill_at: Option<usize>,
    restart_at: Option<usize>,
    /// The last plan heard from each quadrotor: (first step, controls from that step).
    plans: Vec<Option<(usize, Vec<Vector3<f64>>)>>,
    /// Own control of the step being sensed.
    control: Option<(usize, Vector3<f64>)>,
    own_plan: Vec<[f64; 3]>,
    history: VecDeque<StepShare>,
    /// The tick being worked on.
    pending: Option<PendingTick>,
    /// The step at which it last rejoined (it has no share of the step before to wait for).
    joined_at: Option<usize>,
    arrived: HashSet<(usize, Sender)>,
    delayed: Vec<(usize, Body)>,
    /// The newest step of each sender whose share it has fused (after drops and delays).
    heard: HashMap<Sender, usize>,
    /// The senders the world's last tick listed as sharing (the live team and the cameras).
    sharing: Vec<Sender>,
    /// Beliefs after fusing each step (kept with `keep_beliefs`; the last one is refreshed by
    /// later replays only inside the window).
    pub beliefs: Vec<Belief>,
    /// The step of each belief in [`Self::beliefs`].
    pub belief_steps: Vec<usize>,
    keep_beliefs: bool,
    stats: AgentStats,
    life: Life,
    /// A snapshot for it that overtook the tick letting it in (links are not ordered with
    /// each other): kept until that tick, then used as if it had come after it.
    early_snapshot: Option<Body>,
    /// Wall time of each plan (with the safety layer), milliseconds.
    pub plan_times_ms: Vec<f64>,
}

impl QuadrotorAgent {
    /// Quadrotor `id` of a team of `n` with `planner` (any planner for n quadrotors that can
    /// give a best response) and the common initial belief; `seed` is the episode's (for the
    /// fault decisions).
    pub fn new(
        scenario: &Scenario,
        n: usize,
        id: usize,
        planner: Box<dyn BestResponse>,
        initial: Belief,
        seed: u64,
    ) -> Self {
        let c = &scenario.communication;
        let mut planner = planner;
        planner.reset();
        let mut safety = SafetyFilter::new(scenario, n);
        safety.reset();
        let kill = c.kill.iter().filter(|k| k.quadrotor == id).min_by_key(|k| k.step);
        Self {
            id: id as u32,
            scenario: scenario.clone(),
            initial: initial.clone(),
            n,
            steps: scenario.simulation.steps,
            layout: JointModel::new(scenario, n).layout,
            block: scenario.planner.target_block,
            estimator: ReplayEstimator::new(scenario, n, initial, c.window),
            planner: AgentPlanner(planner),
            safety,
            window: c.window,
            drop: c.drop,
            delay: c.delay_steps,
            seed,
            kill_at: kill.map(|k| k.step),
            restart_at: kill.and_then(|k| k.restart),
            plans: vec![None; n],
            control: None,
            own_plan: Vec::new(),
            history: VecDeque::new(),
            pending: None,
            joined_at: None,
            arrived: HashSet::new(),
            delayed: Vec::new(),
            heard: HashMap::new(),
            sharing: Vec::new(),
            beliefs: Vec::new(),
            belief_steps: Vec::new(),
            keep_beliefs: false,
            stats: AgentStats::default(),
            life: Life::Active,
            early_snapshot: None,
            plan_times_ms: Vec::new(),
        }
    }

    /// The agent of a restarted process: it has lost its memory and waits for a tick that
    /// lists it as joining (its loop says hello until then).
    pub fn restarted(mut self) -> Self {
        self.life = Life::Down { restart: None };
        self.kill_at = None;
        self.restart_at = None;
        self
    }

    /// Keep the belief after every fused step in [`Self::beliefs`] (tests, replays).
    pub fn keep_beliefs(mut self, on: bool) -> Self {
        self.keep_beliefs = on;
        self
    }

    /// Its quadrotor index.
    pub fn id(&self) -> usize {
        self.id as usize
    }

    /// Whether it is out of the team now (killed and not, or not yet, back).
    pub fn is_dead(&self) -> bool {
        matches!(self.life, Life::Dead | Life::Down { .. })
    }

    /// Whether it will never act again (killed without a restart, or the episode stopped).
    pub fn is_finished(&self) -> bool {
        self.life == Life::Dead
    }

    /// Whether it is a restarted process still waiting for the world to let it in.
    pub fn waits_to_rejoin(&self) -> bool {
        self.life == Life::Down { restart: None }
    }

    /// Whether it is in the team or being let in (it stops saying hello).
    pub fn is_joined(&self) -> bool {
        matches!(self.life, Life::Active | Life::Joining)
    }

    /// Its counters.
    pub fn stats(&self) -> AgentStats {
        AgentStats { estimator: self.estimator.stats(), ..self.stats }
    }

    /// Its current belief.
    pub fn belief(&self) -> &Belief {
        self.estimator.belief()
    }

    /// Whether it receives messages on `key`.
    pub fn wants(&self, key: &Key) -> bool {
        match self.life {
            Life::Dead => false,
            Life::Down { .. } => *key == Key::Tick || *key == Key::Snapshot(self.id),
            Life::Joining => *key == Key::Tick || *key == Key::Snapshot(self.id),
            Life::Active => match key {
                Key::Tick => true,
                Key::Sense(i) => *i == self.id,
                Key::Share(s) => *s != Sender::Quadrotor(self.id),
                Key::Actuation(_) | Key::Done(_) | Key::Hello(_) | Key::Snapshot(_) => false,
            },
        }
    }

    /// Reacts to one message.
    ///
    /// # Errors
    /// The estimator's error (a non-finite or non-SPD covariance), with the step.
    pub fn handle(&mut self, body: Body, out: &mut Outbox) -> Result<(), crate::TeamError> {
        match (self.life, body) {
            (Life::Dead, _) => {}
            (_, Body::Stop) => self.life = Life::Dead,
            (Life::Down { restart }, Body::Tick { step, shared, joining, sponsor, hovered }) => {
                let step = step as usize;
                if joining.contains(&self.id) {
                    self.forget();
                    self.life = Life::Joining;
                    self.joined_at = Some(step);
                    self.pending = Some(PendingTick { step, shared, joining, sponsor, hovered });
                    let early = self.early_snapshot.take();
                    if sponsor.is_none() {
                        // Nobody to rejoin from: the common prior.
                        self.install(None);
                        self.try_advance(out)?;
                    } else if let Some(snapshot) = early {
                        return self.handle(snapshot, out);
                    }
                } else if restart.is_some_and(|r| step + 1 >= r) {
                    out.push((Key::Hello(self.id), Body::Hello { robot: self.id }));
                }
            }
            (Life::Down { .. }, body @ Body::Snapshot { robot, .. }) if robot == self.id => {
                // The sponsor answered the tick that lets it in, and that tick is still on its
                // way; a snapshot of another joining (an older one) is replaced.
                self.early_snapshot = Some(body);
            }
            (Life::Joining, Body::Snapshot { robot, window, plans, from }) if robot == self.id => {
                if self.pending.as_ref().is_some_and(|t| t.sponsor != Some(from)) {
                    return Ok(());
                }
                self.install(Some((&window, &plans)));
                self.try_advance(out)?;
            }
            (Life::Active, Body::Tick { step, shared, joining, sponsor, hovered }) => {
                let step = step as usize;
                if self.kill_at.is_some_and(|k| step >= k) {
                    self.kill_at = None;
                    self.life = match self.restart_at.take() {
                        Some(r) => Life::Down { restart: Some(r) },
                        None => Life::Dead,
                    };
                    if let Life::Down { restart: Some(r) } = self.life
                        && step + 1 >= r
                    {
                        out.push((Key::Hello(self.id), Body::Hello { robot: self.id }));
                    }
                    return Ok(());
                }
                self.pending = Some(PendingTick { step, shared, joining, sponsor, hovered });
                self.try_advance(out)?;
            }
            (Life::Down { .. } | Life::Joining, _) => {}
            (Life::Active, Body::Sense { step, robot, measurements }) if robot == self.id => {
                self.on_sense(step as usize, measurements, out)
            }
            (Life::Active, body @ Body::Share { .. }) => {
                let Body::Share { step, sender, .. } = &body else { unreachable!() };
                let (step, sender) = (*step as usize, *sender);
                self.arrived.insert((step, sender));
                if fault_uniform(self.seed, self.id, sender, step as u64) < self.drop {
                    self.stats.dropped += 1;
                } else if self.delay > 0 {
                    self.stats.delayed += 1;
                    self.delayed.push((step + 1 + self.delay, body));
                } else {
                    self.apply_share(&body);
                }
                self.try_advance(out)?;
            }
            (Life::Active, _) => {}
        }
        Ok(())
    }

    /// A restarted process remembers nothing.
    fn forget(&mut self) {
        self.plans = vec![None; self.n];
        self.control = None;
        self.own_plan.clear();
        self.history.clear();
        self.pending = None;
        self.arrived.clear();
        self.delayed.clear();
        self.heard.clear();
        self.sharing.clear();
        self.planner.reset();
        self.safety.reset();
    }

    /// Takes the sponsor's window and plans, or, without a usable one, the common prior at the
    /// joining step; then it is active.
    fn install(&mut self, snapshot: Option<(&WindowSnapshot, &[HeldPlan])>) {
        let step = self.joined_at.unwrap_or(0);
        let rebuilt = snapshot.and_then(|(w, plans)| {
            let est = ReplayEstimator::from_snapshot(&self.scenario, self.n, w, self.window).ok()?;
            (est.steps() == step && plans.len() == self.n).then_some((est, plans))
        });
        match rebuilt {
            Some((est, plans)) => {
                self.estimator = est;
                for (j, p) in plans.iter().enumerate() {
                    if let Some((from, p)) = p
                        && p.iter().flatten().all(|x| x.is_finite())
                    {
                        self.plans[j] = Some((*from as usize, p.iter().map(|u| Vector3::from(*u)).collect()));
                    }
                }
            }
            None => {
                let prior = WindowSnapshot {
                    base_step: step as u64,
                    mean: self.initial.mean.iter().copied().collect(),
                    cov: self.initial.cov.iter().copied().collect(),
                    steps: Vec::new(),
                };
                self.estimator = ReplayEstimator::from_snapshot(&self.scenario, self.n, &prior, self.window)
                    .expect("the common prior fits the team");
                self.stats.rejoins_from_prior += 1;
            }
        }
        self.stats.rejoins += 1;
        self.life = Life::Active;
    }

    fn apply_share(&mut self, body: &Body) {
        let Body::Share { step, sender, history, plan } = body else { return };
        let first = self.estimator.first_step();
        if (*step as usize) < first {
            // Even its newest entry is older than the window.
            self.stats.too_late += 1;
            return;
        }
        // Entries older than the window were in earlier shares too: skip them.
        for entry in history.iter().filter(|e| e.step as usize >= first) {
            let s = entry.step as usize;
            if let (Sender::Quadrotor(j), Some(u)) = (sender, entry.control)
                && (*j as usize) < self.n
            {
                self.estimator.add_control(s, *j as usize, Vector3::from(u));
            }
            for m in &entry.measurements {
                self.estimator.add_measurement(s, &Measurement::from(m));
            }
        }
        let newest = self.heard.entry(*sender).or_insert(*step as usize);
        *newest = (*newest).max(*step as usize);
        if let Sender::Quadrotor(j) = sender {
            let j = *j as usize;
            let s = *step as usize;
            if j < self.n && self.plans[j].as_ref().is_none_or(|(from, _)| *from < s) {
                self.plans[j] = Some((s, plan.iter().map(|u| Vector3::from(*u)).collect()));
            }
        }
    }

    /// The control quadrotor `j` is predicted to apply at `step`: its last plan's, its last
    /// control held past the plan's end (zero for a quadrotor that hovers or was never heard
    /// from), clamped into what its rate bound allows ([`ReplayEstimator::rate_interval`]).
    fn predicted(&self, j: usize, step: usize) -> Vector3<f64> {
        let u = match &self.plans[j] {
            Some((from, plan)) if step >= *from && !plan.is_empty() => plan[(step - from).min(plan.len() - 1)],
            _ => Vector3::zeros(),
        };
        let (lo, hi) = self.estimator.rate_interval(j, step);
        u.zip_zip_map(&lo, &hi, |v, l, h| v.clamp(l, h))
    }

    /// Its own control of the step before `step` (zero, hovering, after a restart or before
    /// the first step): the centre of the intervals its rate bound leaves it.
    fn previous_control(&self, step: usize) -> Vector3<f64> {
        self.control.filter(|(s, _)| *s + 1 == step).map_or(Vector3::zeros(), |(_, u)| u)
    }

    fn try_advance(&mut self, out: &mut Outbox) -> Result<(), crate::TeamError> {
        if self.life != Life::Active {
            return Ok(());
        }
        let Some(tick) = &self.pending else { return Ok(()) };
        let step = tick.step;
        let rejoining = self.joined_at == Some(step);
        if step > 0
            && !rejoining
            && !tick.shared.iter().all(|s| *s == Sender::Quadrotor(self.id) || self.arrived.contains(&(step - 1, *s)))
        {
            return Ok(());
        }
        let PendingTick { joining, sponsor, hovered, shared, .. } = self.pending.take().expect("checked above");
        self.sharing = shared;
        // A gone agent's body hovered: its control of the last step is known (zero), and it is
        // predicted to go on hovering until it shares again.
        if step > 0 {
            let (n, me) = (self.n, self.id());
            for j in hovered.iter().map(|&j| j as usize).filter(|&j| j < n && j != me) {
                self.estimator.add_control(step - 1, j, Vector3::zeros());
                self.plans[j] = Some((step - 1, Vec::new()));
            }
        }
        let due: Vec<Body> = {
            let (due, keep): (Vec<_>, Vec<_>) =
                std::mem::take(&mut self.delayed).into_iter().partition(|(r, _)| *r <= step);
            self.delayed = keep;
            due.into_iter().map(|(_, b)| b).collect()
        };
        for b in &due {
            self.apply_share(b);
        }
        self.arrived.retain(|(s, _)| *s + 1 >= step);
        self.estimator.refresh().map_err(|source| crate::TeamError::Estimation { robot: self.id(), step, source })?;
        if !joining.is_empty() && sponsor == Some(self.id) {
            let window = self.estimator.snapshot();
            let mut plans: Vec<HeldPlan> = self
                .plans
                .iter()
                .map(|p| p.as_ref().map(|(from, p)| (*from as u64, p.iter().map(|u| [u.x, u.y, u.z]).collect())))
                .collect();
            if step > 0 {
                plans[self.id()] = Some(((step - 1) as u64, self.own_plan.clone()));
            }
            for &j in &joining {
                out.push((
                    Key::Snapshot(j),
                    Body::Snapshot { robot: j, from: self.id, window: window.clone(), plans: plans.clone() },
                ));
            }
        }
        if step > 0 && !rejoining {
            let b = self.estimator.belief();
            if self.keep_beliefs {
                self.beliefs.push(b.clone());
                self.belief_steps.push(step - 1);
            }
            let p = self.layout.target_position(&b.mean, 0);
            let c = b.target_position_cov(&self.layout, 0);
            out.push((
                Key::Actuation(self.id),
                Body::Report {
                    step: (step - 1) as u64,
                    robot: self.id,
                    estimate: [p.x, p.y],
                    cov: [c[(0, 0)], c[(0, 1)], c[(1, 1)]],
                    trace: b.target_trace(&self.layout, 0, self.block),
                    plan_ms: self.plan_times_ms.last().copied().unwrap_or(0.0),
                },
            ));
        }
        if step >= self.steps {
            return Ok(());
        }
        self.plan_step(step, out);
        Ok(())
    }

    /// Plans step `step`.
    fn plan_step(&mut self, step: usize, out: &mut Outbox) {
        let start = Instant::now();
        let n = self.n;
        let me = self.id();
        let d = self.planner.decision();
        let (eps, u_max) = (self.scenario.communication.max_control_change, self.scenario.quadrotor.u_max);
        // The others' controls are fixed at their predictions; its own are bounded by its rate
        // bound (a block starts `first_step(block)` steps after this one).
        let mut bounds = vec![(0.0, 0.0); d.dim()];
        for block in 0..d.blocks() {
            let ahead = d.first_step(block);
            for j in 0..n {
                let (lo, hi) = if j == me {
                    rate_interval(&self.previous_control(step), ahead + 1, eps, u_max)
                } else {
                    let u = self.predicted(j, step + ahead);
                    (u, u)
                };
                for a in 0..3 {
                    bounds[d.index(block, j, a)] = (lo[a], hi[a]);
                }
            }
        }
        self.planner.set_bounds(Some(&bounds));
        // The teammates the last tick listed as sharing fly; a gone one hovers, its camera off.
        let active: Vec<bool> = (0..n)
            .map(|j| j == me || self.sharing.iter().any(|s| matches!(s, Sender::Quadrotor(q) if *q as usize == j)))
            .collect();
        self.planner.set_active(Some(&active));
        let belief = self.estimator.belief().clone();
        let planned = self.planning_belief(&belief, step);
        let plan = self.planner.plan(&PlanRequest::new(planned.as_ref().unwrap_or(&belief), step));
        let mut u: Vec<Vector3<f64>> = plan.first().to_vec();
        // The safety layer holds each pair's condition against anything the others can do
        // (their next control anywhere in its interval, and their past controls that have not
        // arrived anywhere in theirs too); its own control stays inside its rate bound.
        let neighbours: Vec<NeighbourKnowledge> = (0..n).map(|j| self.estimator.unknown_controls(j)).collect();
        // Its own control: its rate interval, or braking towards a hover by any amount.
        let own_bounds = reachable_interval(&self.previous_control(step), 1, eps, u_max);
        self.safety.filter_for(&belief, &mut u, me, &own_bounds, &neighbours);
        let own = u[me];
        let seconds = start.elapsed().as_secs_f64();
        self.stats.plan_seconds += seconds;
        self.stats.plans += 1;
        self.plan_times_ms.push(seconds * 1e3);
        let predicted: Vec<Vector3<f64>> =
            (0..n).map(|j| if j == me { own } else { self.predicted(j, step) }).collect();
        self.estimator.open_step(step, predicted);
        self.estimator.add_control(step, me, own);
        self.control = Some((step, own));
        self.own_plan = std::iter::once([own.x, own.y, own.z])
            .chain(plan.sequence.iter().skip(n + me).step_by(n).map(|v| [v.x, v.y, v.z]))
            .collect();
        out.push((
            Key::Actuation(self.id),
            Body::Actuation { step: step as u64, robot: self.id, control: [own.x, own.y, own.z] },
        ));
    }

    /// The belief its planner starts from at `step` (MODEL.md §15.3). Its own belief lacks
    /// the measurements the teammates and the cameras took in the steps whose shares have not
    /// reached it (delayed or dropped): the team holds them, and they reach it later. Planning
    /// on it, the target and the neighbours look so uncertain that only coverage pays, and the
    /// team climbs for wider footprints and noisier measurements. So it plans with the
    /// covariance of its belief at the newest step of which it has fused every sender's share
    /// (where nothing is missing), the team's covariance in steady state, at the mean of its
    /// own. `None` when nothing is missing (its own belief is planned on): always without
    /// faults.
    fn planning_belief(&self, belief: &Belief, step: usize) -> Option<Belief> {
        let me = Sender::Quadrotor(self.id);
        // Its newest belief is of step − 1; the steps missing are those after the newest step
        // every other sender's share has been fused for. A sender never heard from (the first
        // steps) misses every step so far: the complete belief is the one the team started
        // from, which every agent holds. A step older than the window gives the base.
        let newest = step.checked_sub(1)?;
        let missing = self
            .sharing
            .iter()
            .filter(|s| **s != me)
            .map(|s| self.heard.get(s).map_or(step, |&c| newest.saturating_sub(c)))
            .max()?;
        if missing == 0 {
            return None;
        }
        let mut planned = belief.clone();
        planned.cov.copy_from(&self.estimator.belief_before(missing).cov);
        Some(planned)
    }

    fn on_sense(&mut self, step: usize, measurements: Vec<WireMeasurement>, out: &mut Outbox) {
        for m in &measurements {
            self.estimator.add_measurement(step, &Measurement::from(m));
        }
        let control = self.control.filter(|(s, _)| *s == step).map(|(_, u)| [u.x, u.y, u.z]);
        self.history.push_back(StepShare { step: step as u64, control, measurements });
        while self.history.len() > self.window {
            self.history.pop_front();
        }
        let sender = Sender::Quadrotor(self.id);
        out.push((
            Key::Share(sender),
            Body::Share {
                step: step as u64,
                sender,
                history: self.history.iter().cloned().collect(),
                plan: self.own_plan.clone(),
            },
        ));
        out.push((Key::Done(self.id), Body::Done { step: step as u64, robot: self.id }));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_planner_starts_from_the_newest_belief_that_misses_no_share() {
        // docs/MODEL.md §15.3. Three steps without a measurement widen the belief at every
        // step, so the steps' covariances tell them apart.
        let s = Scenario::default();
        let quads = [Vector3::new(0.0, 0.0, 1.0), Vector3::new(1.0, 0.0, 2.0)];
        let initial = Belief::initial(&s, &quads, nalgebra::Vector2::zeros(), nalgebra::Vector2::zeros());
        let planner = occtrack_planning::build_best_response(occtrack_planning::PlannerKind::Robust, &s, 2).unwrap();
        let mut agent = QuadrotorAgent::new(&s, 2, 0, planner, initial.clone(), 0);
        for step in 0..3 {
            agent.estimator.open_step(step, vec![Vector3::zeros(); 2]);
        }
        agent.estimator.refresh().unwrap();
        let belief = agent.estimator.belief().clone();
        assert!(belief.cov.trace() > initial.cov.trace() * 1.01, "the steps widened the belief");
        agent.sharing = vec![Sender::Quadrotor(0), Sender::Quadrotor(1)];
        // Teammate 1 never heard from: every step so far is missing, and the belief the team
        // started from (the window's base, here the initial one) is complete.
        let start = agent.planning_belief(&belief, 3).expect("steps are missing");
        assert_eq!(start.cov, initial.cov);
        assert_eq!(start.mean, belief.mean, "the agent's own mean");
        // Heard for step 1 of the newest step 2: one step missing.
        agent.heard.insert(Sender::Quadrotor(1), 1);
        assert_eq!(agent.planning_belief(&belief, 3).unwrap().cov, agent.estimator.belief_before(1).cov);
        // Heard for the newest step: nothing missing, its own belief.
        agent.heard.insert(Sender::Quadrotor(1), 2);
        assert!(agent.planning_belief(&belief, 3).is_none());
        // A teammate not sharing (gone) is not waited for.
        agent.heard.clear();
        agent.sharing = vec![Sender::Quadrotor(0)];
        assert!(agent.planning_belief(&belief, 3).is_none());
    }
}
