//! # occtrack-planning
//!
//! Planners for occlusion-aware cooperative tracking: the paper's trust-region SQP on the
//! horizon cost of Eq. 6 ([`sqp`]), its cost and analytic gradient ([`cost`]), the box-QP
//! subproblem solver ([`boxqp`]), and reference planners. Every planner implements
//! [`Planner`] and returns finite controls inside the velocity box.

pub mod boxqp;
pub mod clairvoyant;
pub mod cost;
pub mod decision;
pub mod hessian;
pub mod hold;
pub mod level_based;
pub mod oneshot;
pub mod planner;
pub mod safety;
pub mod sampling;
pub mod sqp;

pub use clairvoyant::ClairvoyantPlanner;
pub use cost::{CostError, CostOptions, CostWeights, HorizonCost};
pub use decision::DecisionLayout;
pub use hold::HoldPlanner;
pub use level_based::{LevelBasedPlanner, Topology};
pub use planner::{
    BestResponse, ExitStatus, Plan, PlanReport, PlanRequest, Planner, PlannerKind, TruthPreview, UnknownPlanner,
    sanitize,
};
pub use safety::{NeighbourKnowledge, SafetyFilter, SafetyReport, rate_interval, reachable_interval};
pub use sampling::{SamplingKind, SamplingPlanner, fibonacci_sphere};
pub use sqp::{HessianScaling, IterationRecord, SolverStatus, SqpPlanner, SqpSettings, SqpSolution, TrustRegionSqp};

use occtrack_core::Scenario;
use occtrack_core::geometry::OcclusionMode;

/// The random-number stream of planners that sample ([`occtrack_core::rng::streams::PLANNER`]).
pub const PLANNER_STREAM: u64 = occtrack_core::rng::streams::PLANNER;

/// A planner could not be built.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum BuildError {
    /// A sampling planner needs its number of samples (calibrate it, or set it in `[baselines]`).
    #[error("planner '{0}' needs a sample count: set baselines.{0}_samples or let occtrack calibrate it")]
    NoSampleCount(&'static str),
}

/// A planner of `kind` for `n` quadrotors under `scenario`; `seed` seeds planners that draw
/// random numbers (stream [`PLANNER_STREAM`]). The sampling planners take their sample counts
/// from `scenario.baselines` (which must then be non-zero).
pub fn build_planner(
    kind: PlannerKind,
    scenario: &Scenario,
    n: usize,
    seed: u64,
) -> Result<Box<dyn Planner>, BuildError> {
    let rng = || occtrack_core::rng::rng_for(seed, PLANNER_STREAM);
    let b = &scenario.baselines;
    Ok(match kind {
        PlannerKind::Ours => Box::new(SqpPlanner::new(scenario, n, OcclusionMode::Occluding)),
        PlannerKind::Robust => Box::new(SqpPlanner::robust(scenario, n)),
        PlannerKind::NoOcclusion => Box::new(SqpPlanner::new(scenario, n, OcclusionMode::IgnoreOcclusions)),
        PlannerKind::Hold => Box::new(HoldPlanner::new(n)),
        PlannerKind::Random => {
            if b.random_samples == 0 {
                return Err(BuildError::NoSampleCount("random"));
            }
            Box::new(SamplingPlanner::new(scenario, n, SamplingKind::Random, b.random_samples, rng()))
        }
        PlannerKind::Lattice => {
            if b.lattice_samples == 0 {
                return Err(BuildError::NoSampleCount("lattice"));
            }
            Box::new(SamplingPlanner::new(scenario, n, SamplingKind::Lattice, b.lattice_samples, rng()))
        }
        PlannerKind::LevelBased => Box::new(LevelBasedPlanner::new(scenario, n)),
        PlannerKind::Clairvoyant => Box::new(ClairvoyantPlanner::new(scenario, n)),
    })
}
