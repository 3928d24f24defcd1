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
pub mod search;
pub mod solver;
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
pub use solver::{HessianScaling, IterationRecord, SolverExit, SolverStatus, SqpSettings, TrustRegionSqp};
pub use sqp::{SqpPlanner, SqpSolution};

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
    /// The planner has no best response, so it cannot fly in a decentralized team.
    #[error(
        "planner '{planner}' cannot fly in a decentralized team: it has no best response (planners that do: {supported})"
    )]
    NoBestResponse {
        /// The planner asked for.
        planner: &'static str,
        /// The planners that have one.
        supported: String,
    },
    /// The planner (or the decentralized team) takes one target and the scenario has several.
    #[error("planner '{planner}' tracks one target and the scenario has {targets} ({why})")]
    OneTarget {
        /// The planner asked for.
        planner: &'static str,
        /// The scenario's number of targets.
        targets: usize,
        /// Why.
        why: &'static str,
    },
    /// The planner does not optimise a horizon cost (`occtrack plan --evaluate`, a warm start).
    #[error("planner '{planner}' has no horizon cost (planners that do: {supported})")]
    NoHorizonCost {
        /// The planner asked for.
        planner: &'static str,
        /// The planners that have one.
        supported: String,
    },
}

/// Builds a planner for `n` quadrotors under a scenario, with a seed.
type BuildFn = fn(&Scenario, usize, u64) -> Result<Box<dyn Planner>, BuildError>;

/// Builds a best response for one agent of a team of `n`.
type BestResponseFn = fn(&Scenario, usize) -> Box<dyn BestResponse>;

/// One registered planner: how it is built, and what it offers beyond [`Planner`]. A new
/// planner is its own file (a type implementing [`Planner`], and [`BestResponse`] if it can
/// fly in a decentralized team), a [`PlannerKind`] variant and one entry in [`PLANNERS`].
#[derive(Debug, Clone, Copy)]
pub struct PlannerEntry {
    /// Its kind (name, command-line value, serde).
    pub kind: PlannerKind,
    /// The planner for `n` quadrotors under a scenario, seeded (stream [`PLANNER_STREAM`]).
    build: BuildFn,
    /// Its best response for a decentralized team of `n` (`None`: it has none).
    best_response: Option<BestResponseFn>,
    /// The SQP planner whose horizon cost it optimises, for `occtrack plan --evaluate` and warm
    /// starts (`None`: it optimises none).
    optimizer: Option<fn(&Scenario, usize) -> SqpPlanner>,
}

fn sampling(kind: SamplingKind, scenario: &Scenario, n: usize, seed: u64) -> Result<Box<dyn Planner>, BuildError> {
    let b = &scenario.baselines;
    let (name, samples) = match kind {
        SamplingKind::Random => ("random", b.random_samples),
        SamplingKind::Lattice => ("lattice", b.lattice_samples),
    };
    if samples == 0 {
        return Err(BuildError::NoSampleCount(name));
    }
    let rng = occtrack_core::rng::rng_for(seed, PLANNER_STREAM);
    Ok(Box::new(SamplingPlanner::new(scenario, n, kind, samples, rng)))
}

fn hausman2016(scenario: &Scenario, n: usize) -> SqpPlanner {
    SqpPlanner::new(scenario, n, OcclusionMode::Occluding)
}

fn no_occlusion(scenario: &Scenario, n: usize) -> SqpPlanner {
    SqpPlanner::new(scenario, n, OcclusionMode::IgnoreOcclusions)
}

/// Agents of a decentralized team plan one control per step (`robust.block_steps` is not
/// used): the best response of 3-step blocks against the neighbours' shared plans tracked
/// worse than single steps (docs/MODEL.md §15.3).
fn robust_single_step(scenario: &Scenario, n: usize) -> SqpPlanner {
    let mut single = scenario.clone();
    single.robust.block_steps = 1;
    SqpPlanner::robust(&single, n)
}

/// Every planner, in [`PlannerKind::ALL`] order.
pub const PLANNERS: [PlannerEntry; 8] = [
    PlannerEntry {
        kind: PlannerKind::Robust,
        build: |s, n, _| Ok(Box::new(SqpPlanner::robust(s, n))),
        best_response: Some(|s, n| Box::new(robust_single_step(s, n))),
        optimizer: Some(SqpPlanner::robust),
    },
    PlannerEntry {
        kind: PlannerKind::Hausman2016,
        build: |s, n, _| Ok(Box::new(hausman2016(s, n))),
        best_response: Some(|s, n| Box::new(hausman2016(s, n))),
        optimizer: Some(hausman2016),
    },
    PlannerEntry {
        kind: PlannerKind::Hold,
        build: |_, n, _| Ok(Box::new(HoldPlanner::new(n))),
        best_response: None,
        optimizer: None,
    },
    PlannerEntry {
        kind: PlannerKind::Random,
        build: |s, n, seed| sampling(SamplingKind::Random, s, n, seed),
        best_response: None,
        optimizer: None,
    },
    PlannerEntry {
        kind: PlannerKind::Lattice,
        build: |s, n, seed| sampling(SamplingKind::Lattice, s, n, seed),
        best_response: None,
        optimizer: None,
    },
    PlannerEntry {
        kind: PlannerKind::NoOcclusion,
        build: |s, n, _| Ok(Box::new(no_occlusion(s, n))),
        best_response: Some(|s, n| Box::new(no_occlusion(s, n))),
        optimizer: Some(no_occlusion),
    },
    PlannerEntry {
        kind: PlannerKind::LevelBased,
        build: |s, n, _| Ok(Box::new(LevelBasedPlanner::new(s, n))),
        best_response: None,
        optimizer: None,
    },
    PlannerEntry {
        kind: PlannerKind::Clairvoyant,
        build: |s, n, _| Ok(Box::new(ClairvoyantPlanner::new(s, n))),
        // Without the truth (a request has none) it plans robust's cost from the belief.
        best_response: None,
        optimizer: Some(SqpPlanner::robust),
    },
];

impl PlannerEntry {
    /// The entry of `kind`.
    pub fn of(kind: PlannerKind) -> &'static PlannerEntry {
        PLANNERS.iter().find(|e| e.kind == kind).expect("every planner kind is registered")
    }

    /// Whether the planner can fly in a decentralized team.
    pub fn has_best_response(&self) -> bool {
        self.best_response.is_some()
    }

    /// `Ok` when the planner can fly in a decentralized team.
    ///
    /// # Errors
    /// [`BuildError::NoBestResponse`], naming the planner and those that have one.
    pub fn check_best_response(&self) -> Result<(), BuildError> {
        if self.has_best_response() {
            Ok(())
        } else {
            Err(BuildError::NoBestResponse {
                planner: self.kind.name(),
                supported: names(PlannerEntry::has_best_response),
            })
        }
    }
}

fn names(has: impl Fn(&PlannerEntry) -> bool) -> String {
    PLANNERS.iter().filter(|e| has(e)).map(|e| e.kind.name()).collect::<Vec<_>>().join(", ")
}

/// A planner of `kind` for `n` quadrotors under `scenario`; `seed` seeds planners that draw
/// random numbers (stream [`PLANNER_STREAM`]). The sampling planners take their sample counts
/// from `scenario.baselines` (which must then be non-zero).
///
/// # Errors
/// [`BuildError::NoSampleCount`].
pub fn build_planner(
    kind: PlannerKind,
    scenario: &Scenario,
    n: usize,
    seed: u64,
) -> Result<Box<dyn Planner>, BuildError> {
    let targets = scenario.target_count();
    if targets > 1 && kind == PlannerKind::Clairvoyant {
        return Err(BuildError::OneTarget {
            planner: kind.name(),
            targets,
            why: "the reference knows one target's true future path",
        });
    }
    (PlannerEntry::of(kind).build)(scenario, n, seed)
}

/// The best response of `kind` for one agent of a decentralized team of `n`.
///
/// # Errors
/// [`BuildError::NoBestResponse`], naming the planner and those that have one.
pub fn build_best_response(
    kind: PlannerKind,
    scenario: &Scenario,
    n: usize,
) -> Result<Box<dyn BestResponse>, BuildError> {
    let entry = PlannerEntry::of(kind);
    entry.check_best_response()?;
    Ok((entry.best_response.expect("checked"))(scenario, n))
}

/// The SQP planner whose horizon cost `kind` optimises (its cost, decision layout and warm
/// start), for `n` quadrotors.
///
/// # Errors
/// [`BuildError::NoHorizonCost`], naming the planner and those that have one.
pub fn build_optimizer(kind: PlannerKind, scenario: &Scenario, n: usize) -> Result<SqpPlanner, BuildError> {
    match PlannerEntry::of(kind).optimizer {
        Some(build) => Ok(build(scenario, n)),
        None => Err(BuildError::NoHorizonCost { planner: kind.name(), supported: names(|e| e.optimizer.is_some()) }),
    }
}

#[cfg(test)]
mod registry_tests {
    use super::*;

    #[test]
    fn the_papers_method_has_its_authors_name_and_its_old_one_still_works() {
        assert_eq!(PlannerKind::Hausman2016.name(), "hausman2016");
        for name in ["hausman2016", "ours"] {
            assert_eq!(name.parse::<PlannerKind>(), Ok(PlannerKind::Hausman2016), "{name}");
            let from_json: PlannerKind = serde_json::from_str(&format!("\"{name}\"")).unwrap();
            assert_eq!(from_json, PlannerKind::Hausman2016);
        }
        assert_eq!(serde_json::to_string(&PlannerKind::Hausman2016).unwrap(), "\"hausman2016\"");
        let e = "magic".parse::<PlannerKind>().unwrap_err().to_string();
        assert!(e.contains("hausman2016") && !e.contains("ours"), "{e}");
    }

    #[test]
    fn every_kind_is_registered_once_in_order() {
        assert_eq!(PLANNERS.map(|e| e.kind), PlannerKind::ALL);
        let s = Scenario::default();
        let err = build_best_response(PlannerKind::Lattice, &s, 3).err().unwrap().to_string();
        assert!(err.contains("'lattice'") && err.contains("robust, hausman2016, no-occlusion"), "{err}");
        let err = build_optimizer(PlannerKind::Hold, &s, 3).err().unwrap().to_string();
        assert!(err.contains("'hold'") && err.contains("clairvoyant"), "{err}");
        // A best response's decision layout: one control per step for every planner that has one.
        for e in PLANNERS.iter().filter(|e| e.has_best_response()) {
            let b = build_best_response(e.kind, &s, 3).unwrap();
            assert_eq!(b.decision().block_steps(), 1, "{}", e.kind);
        }
    }
}
