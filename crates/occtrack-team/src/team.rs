//! A decentralized team in one process, over an in-process bus, and its metrics.
//!
//! The bus delivers every message, encoded and decoded with the wire format, to every agent
//! that subscribes to its key, in the order sent (one queue). Agents decide only on what has
//! arrived, so this run is the same as one over Zenoh with the same seed.

use std::collections::VecDeque;

use nalgebra::Vector3;
use occtrack_core::Scenario;
use occtrack_core::estimation::Belief;
use occtrack_planning::{PlannerKind, build_best_response};
use occtrack_sim::{LostTarget, TargetPath, TimeStats};
use serde::{Deserialize, Serialize};

use crate::TeamError;
use crate::agent::{AgentStats, Key, Outbox, QuadrotorAgent, TeamStepRecord, WorldAgent};
use crate::message::{decode, encode};

/// Everything a decentralized episode needs.
#[derive(Debug, Clone)]
pub struct TeamSpec<'a> {
    /// The scenario (`communication` holds the faults; `simulation.steps` the length).
    pub scenario: &'a Scenario,
    /// True initial quadrotor positions.
    pub initial_quadrotors: Vec<Vector3<f64>>,
    /// The target's true path.
    pub path: &'a TargetPath,
    /// The episode seed (truth, sensing and fault decisions).
    pub seed: u64,
    /// The planner of every quadrotor agent (one with a best response,
    /// `occtrack_planning::build_best_response`).
    pub planner: PlannerKind,
    /// Keep every agent's belief after each step, and the world's measurement log (tests).
    pub keep_beliefs: bool,
}

impl<'a> TeamSpec<'a> {
    /// The common initial belief of every agent (MODEL.md §8–9, as the centralized filter's).
    pub fn initial_belief(&self) -> Belief {
        Belief::initial(self.scenario, &self.initial_quadrotors, self.path.positions[0], self.path.initial_velocity())
    }

    /// The decentralized episode a scenario describes, with the robust planner.
    pub fn from_scenario(scenario: &'a Scenario, path: &'a TargetPath) -> Self {
        Self {
            scenario,
            initial_quadrotors: scenario.team.initial_positions(),
            path,
            seed: scenario.simulation.seed,
            planner: PlannerKind::Robust,
            keep_beliefs: false,
        }
    }
}

/// Metrics of a decentralized episode, over every live agent's report at every step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TeamSummary {
    /// Mean target position error over agents and steps, metres.
    pub mean_error_m: f64,
    /// Largest error of any agent, metres.
    pub max_error_m: f64,
    /// Mean target position NEES over agents and steps (2 for a consistent filter).
    pub mean_target_nees: f64,
    /// Mean trace of the target block.
    pub mean_target_trace: f64,
    /// Whether any live agent lost the target at some step (the rule of MODEL.md §11.4 on its
    /// own estimate).
    pub lost_target: bool,
    /// Agent-steps with the target lost.
    pub lost_agent_steps: usize,
    /// Body-overlap count summed over steps.
    pub collisions: usize,
    /// Smallest true clearance between two bodies, metres (null for one quadrotor).
    pub min_clearance_m: Option<f64>,
    /// Quadrotor-steps outside the workspace.
    pub workspace_violations: usize,
    /// Per-agent planner step (best response and safety layer), milliseconds.
    pub plan_time_ms: Option<TimeStats>,
    /// Messages delivered, and their bytes.
    pub messages: usize,
    /// Bytes of all messages.
    pub message_bytes: usize,
    /// Messages that did not decode (logged and dropped).
    pub decode_errors: usize,
    /// Shares dropped by the fault injection (over all receivers).
    pub dropped: usize,
    /// Shares delayed by the fault injection.
    pub delayed: usize,
    /// Steps re-run by the agents' replays.
    pub replayed_steps: usize,
    /// Shares that arrived after the replay window (their newest step was older).
    pub too_late: usize,
}

/// A finished decentralized episode.
#[derive(Debug, Clone)]
pub struct TeamEpisode {
    /// The world's record of every step.
    pub records: Vec<TeamStepRecord>,
    /// Its metrics.
    pub summary: TeamSummary,
    /// Each agent's counters.
    pub agents: Vec<AgentStats>,
    /// Each agent's belief after every step it fused (with `keep_beliefs`).
    pub beliefs: Vec<Vec<Belief>>,
    /// The step of each of those beliefs (an agent that was down skips steps).
    pub belief_steps: Vec<Vec<usize>>,
    /// The common initial belief.
    pub initial_belief: Belief,
}

/// Bus counters.
#[derive(Debug, Clone, Copy, Default)]
struct BusStats {
    messages: usize,
    bytes: usize,
    decode_errors: usize,
}

/// The agents of one process and the queue between them.
struct Bus {
    world: WorldAgent,
    quads: Vec<QuadrotorAgent>,
    queue: VecDeque<(Key, Vec<u8>)>,
    stats: BusStats,
}

impl Bus {
    fn send(&mut self, out: &mut Outbox) {
        for (key, body) in out.drain(..) {
            self.queue.push_back((key, encode(&body)));
        }
    }

    /// Delivers one message to every subscriber; a message that does not decode is counted
    /// and dropped.
    fn deliver(&mut self, key: Key, bytes: &[u8], out: &mut Outbox) -> Result<(), TeamError> {
        self.stats.messages += 1;
        self.stats.bytes += bytes.len();
        let body = match decode(bytes) {
            Ok(b) => b,
            Err(_) => {
                self.stats.decode_errors += 1;
                return Ok(());
            }
        };
        if self.world.wants(&key) {
            self.world.handle(body.clone(), out);
        }
        for q in &mut self.quads {
            if q.wants(&key) {
                q.handle(body.clone(), out)?;
            }
        }
        Ok(())
    }
}

/// Runs a decentralized episode with every agent in this process.
///
/// # Errors
/// [`TeamError`]: an agent's filter failed, or the setup is unusable.
pub fn run_in_process(spec: &TeamSpec<'_>) -> Result<TeamEpisode, TeamError> {
    run_with_injection(spec, &mut |_, _| None)
}

/// [`run_in_process`], with `inject(step, key)` called before each message is delivered: bytes
/// it returns are delivered on the same key first (tests inject malformed messages).
#[doc(hidden)]
pub fn run_with_injection(
    spec: &TeamSpec<'_>,
    inject: &mut dyn FnMut(usize, Key) -> Option<Vec<u8>>,
) -> Result<TeamEpisode, TeamError> {
    let (world, quads, initial) = build_agents(spec)?;
    let mut bus = Bus { world, quads, queue: VecDeque::new(), stats: BusStats::default() };
    let mut out = Vec::new();
    bus.world.start(&mut out);
    bus.send(&mut out);
    while let Some((key, bytes)) = bus.queue.pop_front() {
        if let Some(extra) = inject(bus.world.step(), key) {
            bus.deliver(key, &extra, &mut out)?;
            bus.send(&mut out);
        }
        bus.deliver(key, &bytes, &mut out)?;
        bus.send(&mut out);
    }
    if !bus.world.finished() {
        return Err(TeamError::Stalled { step: bus.world.step() });
    }
    let stats = (bus.stats.messages, bus.stats.bytes, bus.stats.decode_errors);
    Ok(finish(spec.scenario, bus.world, bus.quads, initial, stats))
}

/// [`run_in_process`] with the messages of every link delivered in an order drawn from
/// `order_seed`: each (sender, receiver) pair is its own first-in-first-out queue, as one TCP
/// link of the Zenoh mesh is, and the next message comes from a queue chosen at random. Zenoh
/// keeps order on a link and nothing across links (a sponsor's snapshot can reach a rejoining
/// agent before the world's tick that lets it in), so this is every order a mesh can show; the
/// records equal [`run_in_process`]'s (tests check it).
///
/// # Errors
/// As [`run_in_process`]; [`TeamError::Stalled`] when no message is left and the episode is
/// not over (an agent waits for something it dropped).
#[doc(hidden)]
pub fn run_interleaved(spec: &TeamSpec<'_>, order_seed: u64) -> Result<TeamEpisode, TeamError> {
    use rand::RngExt;
    let (mut world, mut quads, initial) = build_agents(spec)?;
    let agents = quads.len() + 1;
    // links[s * agents + r]: from agent s to agent r (0 the world, i + 1 quadrotor i).
    let mut links: Vec<VecDeque<(Key, Vec<u8>)>> = vec![VecDeque::new(); agents * agents];
    let send = |links: &mut Vec<VecDeque<(Key, Vec<u8>)>>, from: usize, out: &mut Outbox| {
        for (key, body) in out.drain(..) {
            let bytes = encode(&body);
            for to in (0..agents).filter(|&r| r != from) {
                links[from * agents + to].push_back((key, bytes.clone()));
            }
        }
    };
    let mut rng = occtrack_core::rng::rng_for(order_seed, occtrack_core::rng::streams::COMMUNICATION);
    let mut out = Vec::new();
    let mut messages = 0;
    world.start(&mut out);
    send(&mut links, 0, &mut out);
    loop {
        let busy: Vec<usize> = (0..links.len()).filter(|&l| !links[l].is_empty()).collect();
        if busy.is_empty() {
            break;
        }
        let link = busy[rng.random_range(0..busy.len())];
        let (key, bytes) = links[link].pop_front().expect("a busy link");
        let to = link % agents;
        messages += 1;
        let body = decode(&bytes).expect("the agents' own messages decode");
        if to == 0 {
            if world.wants(&key) {
                world.handle(body, &mut out);
            }
        } else if quads[to - 1].wants(&key) {
            quads[to - 1].handle(body, &mut out)?;
        }
        send(&mut links, to, &mut out);
    }
    if !world.finished() {
        return Err(TeamError::Stalled { step: world.step() });
    }
    Ok(finish(spec.scenario, world, quads, initial, (messages, 0, 0)))
}

/// Whether a decentralized team can fly `sc`: one target, labelled measurements, and the
/// paper's quadrotor dynamics without latency (what its agents model); an error names the
/// setting otherwise.
pub fn check_scenario(sc: &Scenario) -> Result<(), TeamError> {
    if sc.target_count() > 1 {
        return Err(TeamError::Setup(format!(
            "a decentralized team tracks one target and the scenario has {} ([[targets]]); run it centralized",
            sc.target_count()
        )));
    }
    if !sc.sensor.labelled {
        return Err(TeamError::Setup(
            "a decentralized team fuses labelled measurements only and the scenario has sensor.labelled = false \
             (unlabelled detections, MODEL.md §5.1); run it centralized"
                .into(),
        ));
    }
    if !occtrack_core::model::Actuation::from_scenario(sc).is_immediate() {
        return Err(TeamError::Setup(format!(
            "a decentralized team flies the velocity model without latency and the scenario has \
             quadrotor.dynamics = \"{}\", quadrotor.latency_steps = {} (MODEL.md §2.1); run it centralized",
            sc.quadrotor.dynamics.name(),
            sc.quadrotor.latency_steps
        )));
    }
    if sc.asynchronous() {
        return Err(TeamError::Setup(
            "a decentralized team's cameras capture on the tick and the scenario gives some camera its own rate_hz \
             or latency_s (MODEL.md §3.2); run it centralized"
                .into(),
        ));
    }
    Ok(())
}

/// The world and the quadrotor agents of `spec`, and their common initial belief.
pub(crate) fn build_agents(spec: &TeamSpec<'_>) -> Result<(WorldAgent, Vec<QuadrotorAgent>, Belief), TeamError> {
    let sc = spec.scenario;
    let n = spec.initial_quadrotors.len();
    let steps = sc.simulation.steps;
    if n == 0 {
        return Err(TeamError::Setup("a team needs at least one quadrotor".into()));
    }
    check_scenario(sc)?;
    if spec.path.positions.len() < steps + 1 {
        return Err(TeamError::Setup(format!(
            "the target path has {} positions, the episode needs {}",
            spec.path.positions.len(),
            steps + 1
        )));
    }
    let initial = spec.initial_belief();
    let quads = (0..n)
        .map(|i| {
            let planner = build_best_response(spec.planner, sc, n).map_err(TeamError::Planner)?;
            Ok(QuadrotorAgent::new(sc, n, i, planner, initial.clone(), spec.seed).keep_beliefs(spec.keep_beliefs))
        })
        .collect::<Result<_, TeamError>>()?;
    let world = WorldAgent::new(sc, &spec.initial_quadrotors, spec.path, spec.seed, spec.keep_beliefs);
    Ok((world, quads, initial))
}

/// The episode the world agent of a multi-process team saw (no agent counters: those stay in
/// the agents' processes); `messages` = (count, bytes, decode errors).
pub fn finish_world(
    sc: &Scenario,
    mut world: WorldAgent,
    initial: Belief,
    messages: (usize, usize, usize),
) -> TeamEpisode {
    let bus = BusStats { messages: messages.0, bytes: messages.1, decode_errors: messages.2 };
    let summary = summarize(sc, &world.records, &[], &world.plan_times_ms, bus);
    TeamEpisode {
        records: std::mem::take(&mut world.records),
        summary,
        agents: Vec::new(),
        beliefs: Vec::new(),
        belief_steps: Vec::new(),
        initial_belief: initial,
    }
}

/// The episode of a finished world and its agents; `messages` = (count, bytes, decode errors).
pub(crate) fn finish(
    sc: &Scenario,
    mut world: WorldAgent,
    mut quads: Vec<QuadrotorAgent>,
    initial: Belief,
    messages: (usize, usize, usize),
) -> TeamEpisode {
    let agents: Vec<AgentStats> = quads.iter().map(QuadrotorAgent::stats).collect();
    let times: Vec<f64> = quads.iter().flat_map(|q| q.plan_times_ms.iter().copied()).collect();
    let bus = BusStats { messages: messages.0, bytes: messages.1, decode_errors: messages.2 };
    let summary = summarize(sc, &world.records, &agents, &times, bus);
    TeamEpisode {
        records: std::mem::take(&mut world.records),
        summary,
        agents,
        beliefs: quads.iter_mut().map(|q| std::mem::take(&mut q.beliefs)).collect(),
        belief_steps: quads.iter_mut().map(|q| std::mem::take(&mut q.belief_steps)).collect(),
        initial_belief: initial,
    }
}

fn summarize(
    sc: &Scenario,
    records: &[TeamStepRecord],
    agents: &[AgentStats],
    times: &[f64],
    bus: BusStats,
) -> TeamSummary {
    let n = records.first().map_or(0, |r| r.reports.len());
    let mut lost = vec![LostTarget::from_scenario(sc); n];
    let (mut sum_e, mut max_e, mut sum_nees, mut sum_tr, mut count, mut lost_steps) = (0.0, 0.0f64, 0.0, 0.0, 0, 0);
    for r in records {
        for (i, rep) in r.reports.iter().enumerate() {
            let Some(rep) = rep else { continue };
            let d = nalgebra::Vector2::new(rep.estimate[0] - r.target[0], rep.estimate[1] - r.target[1]);
            let e = d.norm();
            let cov = nalgebra::Matrix2::new(rep.cov[0], rep.cov[1], rep.cov[1], rep.cov[2]);
            let nees = cov.try_inverse().map_or(f64::NAN, |ci| (d.transpose() * ci * d)[(0, 0)]);
            sum_e += e;
            max_e = max_e.max(e);
            sum_nees += nees;
            sum_tr += rep.trace;
            count += 1;
            if lost[i].step(e, r.target_measurements) {
                lost_steps += 1;
            }
        }
    }
    let k = count.max(1) as f64;
    let min_clear = records.iter().map(|r| r.bodies.min_clearance).fold(f64::INFINITY, f64::min);
    TeamSummary {
        mean_error_m: sum_e / k,
        max_error_m: max_e,
        mean_target_nees: sum_nees / k,
        mean_target_trace: sum_tr / k,
        lost_target: lost_steps > 0,
        lost_agent_steps: lost_steps,
        collisions: records.iter().map(|r| r.bodies.collisions).sum(),
        min_clearance_m: min_clear.is_finite().then_some(min_clear),
        workspace_violations: records.iter().map(|r| r.bodies.outside_workspace).sum(),
        plan_time_ms: (!times.is_empty()).then(|| TimeStats::of(times)),
        messages: bus.messages,
        message_bytes: bus.bytes,
        decode_errors: bus.decode_errors,
        dropped: agents.iter().map(|a| a.dropped).sum(),
        delayed: agents.iter().map(|a| a.delayed).sum(),
        replayed_steps: agents.iter().map(|a| a.estimator.replayed_steps).sum(),
        too_late: agents.iter().map(|a| a.too_late).sum(),
    }
}
