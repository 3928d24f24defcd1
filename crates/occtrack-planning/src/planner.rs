//! The interface every planner implements, and what a planning step reports.

use std::fmt;
use std::str::FromStr;
use std::time::Duration;

use nalgebra::{Vector2, Vector3};
use occtrack_core::estimation::Belief;
use occtrack_core::model::ActuatorState;
use serde::{Deserialize, Serialize};

/// What the planner is given at one MPC step.
#[derive(Debug, Clone, Copy)]
pub struct PlanRequest<'a> {
    /// The filter's current belief over quadrotors and target.
    pub belief: &'a Belief,
    /// Index of the time step (0-based).
    pub step: usize,
    /// What only a simulator knows: the true state now and the target's future. Every planner
    /// but the clairvoyant reference ignores it (MODEL.md §11.8).
    pub truth: Option<TruthPreview<'a>>,
    /// The team's actuators (velocities and commands sent but not yet executed, MODEL.md
    /// §2.1); `None`: at rest. Only the first-order model and a latency read it.
    pub actuator: Option<&'a ActuatorState>,
}

impl<'a> PlanRequest<'a> {
    /// A request with the belief only (no truth, actuators at rest).
    pub fn new(belief: &'a Belief, step: usize) -> Self {
        Self { belief, step, truth: None, actuator: None }
    }
}

/// The true state a simulator can show a planner: the clairvoyant reference plans with it.
#[derive(Debug, Clone, Copy)]
pub struct TruthPreview<'a> {
    /// True quadrotor positions now.
    pub quadrotors: &'a [Vector3<f64>],
    /// The target's true position now (entry 0) and at the following steps, to the end of the
    /// episode's path (at least entry 0).
    pub target_path: &'a [Vector2<f64>],
}

/// How a planning step ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ExitStatus {
    /// The optimizer met its first-order or decrease tolerance.
    Converged,
    /// The optimizer reached its iteration limit.
    IterationLimit,
    /// The optimizer reached its wall-time limit.
    TimeLimit,
    /// The trust region shrank below its minimum without meeting the tolerances.
    Stalled,
    /// A non-iterative planner (sampling, hold) chose its controls.
    Selected,
    /// The planner produced non-finite controls; they were replaced by zero (hold).
    Fallback,
    /// The cost could not be evaluated at the start (a non-finite belief); the controls are
    /// zero (hold).
    EvaluationFailed,
}

impl fmt::Display for ExitStatus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = match self {
            ExitStatus::Converged => "converged",
            ExitStatus::IterationLimit => "iteration-limit",
            ExitStatus::TimeLimit => "time-limit",
            ExitStatus::Stalled => "stalled",
            ExitStatus::Selected => "selected",
            ExitStatus::Fallback => "fallback",
            ExitStatus::EvaluationFailed => "evaluation-failed",
        };
        f.write_str(s)
    }
}

/// What one planning step did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanReport {
    /// Exit status.
    pub status: ExitStatus,
    /// Optimizer iterations (0 for non-iterative planners).
    pub iterations: usize,
    /// Horizon-cost evaluations.
    pub evaluations: usize,
    /// Cost of the plan returned.
    pub cost: f64,
    /// Cost of the starting plan (the warm start), for the optimizer; NaN otherwise.
    pub initial_cost: f64,
    /// Wall time of the step.
    pub wall_time: Duration,
    /// Pairs the plan's evaluations considered after screening (MODEL.md §13.1); 0 for
    /// planners without a horizon cost.
    pub pairs: usize,
    /// Whether the planner was searching for a lost target (`robust`, MODEL.md §11.6) rather
    /// than tracking it.
    pub searching: bool,
    /// Whether the planner drew a quadrotor into a fixed camera's useful range to fix the
    /// team's common translation (`robust`'s anchor, MODEL.md §11.6).
    pub anchoring: bool,
}

/// The result of one planning step.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// Controls over the horizon, step-major: control of quadrotor i at step k is
    /// `sequence[k * n + i]`. Finite and inside the box.
    pub sequence: Vec<Vector3<f64>>,
    /// Number of quadrotors n.
    pub quadrotors: usize,
    /// What the step did.
    pub report: PlanReport,
}

impl Plan {
    /// The controls to execute now (the first step of the sequence), one per quadrotor.
    pub fn first(&self) -> &[Vector3<f64>] {
        &self.sequence[..self.quadrotors]
    }
}

/// A planner: given the belief, choose velocity controls for every quadrotor.
///
/// Every implementation guarantees that the controls it returns are finite and inside
/// [−u_max, u_max]³ (see [`sanitize`]).
pub trait Planner: Send {
    /// The planner's name as used on the command line and in outputs.
    fn name(&self) -> &'static str;
    /// One MPC step.
    fn plan(&mut self, request: &PlanRequest<'_>) -> Plan;
    /// Forget any state kept between steps (warm starts).
    fn reset(&mut self) {}
    /// Start the next plan (only) from the decision vector `z` (control blocks, step-major, 3
    /// components per quadrotor) instead of the planner's own warm start. Returns false, and
    /// changes nothing, for planners that do not optimize from a start point.
    fn set_warm_start(&mut self, _z: &[f64]) -> bool {
        false
    }
    /// Parameters worth recording in outputs (e.g. calibrated sample counts), as key–value pairs.
    fn parameters(&self) -> Vec<(String, f64)> {
        Vec::new()
    }
}

/// A planner that can plan for one robot of a team (docs/MODEL.md §15.3): it says how its
/// decision vector is laid out and takes a bound per decision variable, so a decentralized
/// agent fixes the others' controls at their predictions and bounds its own by its rate
/// bound. A decentralized agent flies any planner that implements it.
pub trait BestResponse: Planner {
    /// The layout of its decision vector (the indices of [`Self::set_bounds`]).
    fn decision(&self) -> crate::DecisionLayout;
    /// Bounds every decision variable to its entry (lo, hi) of `bounds`, intersected with the
    /// control box; `None` leaves the box. Applies to every plan until changed.
    fn set_bounds(&mut self, bounds: Option<&[(f64, f64)]>);
    /// Which quadrotors still fly (a decentralized agent's teammates that share; a gone one's
    /// body hovers and its camera is off), one flag per quadrotor; `None`: all. A planner that
    /// searches for a lost target (`robust`, MODEL.md §11.6) gives search windows to flying
    /// quadrotors only and counts only their footprints. Applies to every plan until changed.
    fn set_active(&mut self, _active: Option<&[bool]>) {}
}

/// Clamps every component into [−u_max, u_max]; if any is not finite, replaces the whole
/// sequence by zeros and returns false.
pub fn sanitize(sequence: &mut [Vector3<f64>], u_max: f64) -> bool {
    if sequence.iter().any(|u| !u.iter().all(|v| v.is_finite())) {
        sequence.iter_mut().for_each(|u| *u = Vector3::zeros());
        return false;
    }
    for u in sequence.iter_mut() {
        for v in u.iter_mut() {
            *v = v.clamp(-u_max, u_max);
        }
    }
    true
}

/// The planners occtrack provides, by command-line name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PlannerKind {
    /// The paper's method (Hausman et al., IROS 2016): SQP with occlusion-aware smooth
    /// availability. Named `hausman2016`; `ours`, its earlier name, is still accepted.
    #[serde(alias = "ours")]
    Hausman2016,
    /// Hold still: u = 0.
    Hold,
    /// Random sampling of control sequences.
    Random,
    /// Lattice sampling of constant directions on the sphere of radius u_max.
    Lattice,
    /// The paper's optimizer without occlusion reasoning.
    NoOcclusion,
    /// Level-based 2D optimization with topology switching.
    LevelBased,
    /// The paper's optimizer with the additions of `[robust]`: the planner to fly.
    Robust,
    /// `robust` planned from the truth (the simulator's true positions and the target's true
    /// future): a reference for how much of an error is the planner's (MODEL.md §11.8).
    Clairvoyant,
}

impl PlannerKind {
    /// Every planner.
    pub const ALL: [PlannerKind; 8] = [
        PlannerKind::Robust,
        PlannerKind::Hausman2016,
        PlannerKind::Hold,
        PlannerKind::Random,
        PlannerKind::Lattice,
        PlannerKind::NoOcclusion,
        PlannerKind::LevelBased,
        PlannerKind::Clairvoyant,
    ];

    /// Command-line name.
    pub fn name(self) -> &'static str {
        match self {
            PlannerKind::Hausman2016 => "hausman2016",
            PlannerKind::Hold => "hold",
            PlannerKind::Random => "random",
            PlannerKind::Lattice => "lattice",
            PlannerKind::NoOcclusion => "no-occlusion",
            PlannerKind::LevelBased => "level-based",
            PlannerKind::Robust => "robust",
            PlannerKind::Clairvoyant => "clairvoyant",
        }
    }
}

impl fmt::Display for PlannerKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// An unknown planner name.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown planner '{given}' (known: {known})")]
pub struct UnknownPlanner {
    /// The name given.
    pub given: String,
    /// The known names, comma-separated.
    pub known: String,
}

impl FromStr for PlannerKind {
    type Err = UnknownPlanner;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        // `ours`: the paper's method's earlier name, kept as an alias.
        let s = if s == "ours" { "hausman2016" } else { s };
        Self::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| UnknownPlanner { given: s.to_owned(), known: Self::ALL.map(|k| k.name()).join(", ") })
    }
}
