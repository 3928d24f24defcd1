//! # occtrack-planning
//!
//! Planners for occlusion-aware cooperative tracking: the paper's trust-region SQP on the
//! horizon cost of Eq. 6 ([`sqp`]), its cost and analytic gradient ([`cost`]), the box-QP
//! subproblem solver ([`boxqp`]), and reference planners. Every planner implements
//! [`Planner`] and returns finite controls inside the velocity box.

pub mod boxqp;
pub mod cost;
pub mod hold;
pub mod planner;
pub mod sqp;

pub use cost::{CostWeights, HorizonCost};
pub use hold::HoldPlanner;
pub use planner::{ExitStatus, Plan, PlanReport, PlanRequest, Planner, PlannerKind, UnknownPlanner, sanitize};
pub use sqp::{SqpPlanner, SqpSolution};

use occtrack_core::Scenario;
use occtrack_core::geometry::OcclusionMode;

/// A planner of `kind` for `n` quadrotors under `scenario`; `seed` seeds planners that draw
/// random numbers.
///
/// Returns `None` for a planner this build does not provide yet.
pub fn build_planner(kind: PlannerKind, scenario: &Scenario, n: usize, seed: u64) -> Option<Box<dyn Planner>> {
    let _ = seed;
    match kind {
        PlannerKind::Ours => Some(Box::new(SqpPlanner::new(scenario, n, OcclusionMode::Occluding))),
        PlannerKind::NoOcclusion => Some(Box::new(SqpPlanner::new(scenario, n, OcclusionMode::IgnoreOcclusions))),
        PlannerKind::Hold => Some(Box::new(HoldPlanner::new(n))),
        PlannerKind::Random | PlannerKind::Lattice | PlannerKind::LevelBased => None,
    }
}
