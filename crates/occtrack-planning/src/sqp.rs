//! The paper's planner on the horizon cost ([`SqpPlanner`], III-C, MODEL.md §6), which with the
//! `[robust]` additions is also the `robust` planner; it minimises with the trust-region SQP of
//! [`crate::solver`].
//!
//! **MPC.** The plan is warm-started from the previous solution shifted by one step (its last
//! step repeated; unshifted when a block spans several steps), and the first control is
//! executed. Only steps that lower the cost are accepted, so the returned plan never costs more
//! than its warm start. Optional slope continuation (MODEL.md §4) re-solves with a steeper sigmoid
//! while the plan's smooth availabilities disagree with exact visibility, and keeps whichever
//! plan is cheapest under the original slope.
use std::time::Instant;

use nalgebra::Vector3;
use occtrack_core::Scenario;
use occtrack_core::estimation::Belief;
use occtrack_core::geometry::OcclusionMode;
use occtrack_core::settings::PlannerSettings;

use crate::cost::{Aim, AnchorRegion, CostError, CostOptions, CostWeights, HorizonCost, anchor_cost};
use crate::hessian::LowRank;
use crate::planner::{ExitStatus, Plan, PlanReport, PlanRequest, Planner, sanitize};
use crate::search::{GroundBelief, SearchGrid};
use crate::solver::{HessianScaling, SqpSettings, StructuredObjective, TrustRegionSqp, deadline_after};
/// Result of one planner solve from a given start.
#[derive(Debug, Clone, PartialEq)]
pub struct SqpSolution {
    /// The decision vector (control blocks, step-major, 3 components each).
    pub z: Vec<f64>,
    /// Its cost.
    pub cost: f64,
    /// Cost of the start.
    pub initial_cost: f64,
    /// Exit status of the last solve.
    pub status: ExitStatus,
    /// Iterations over all continuation rounds.
    pub iterations: usize,
}

/// Trust-region SQP planner: the paper's (`hausman2016`), the same without occlusion reasoning
/// (`no-occlusion`), or with the `[robust]` additions (`robust`).
#[derive(Debug, Clone)]
pub struct SqpPlanner {
    name: &'static str,
    cost: HorizonCost,
    settings: PlannerSettings,
    u_max: f64,
    previous: Option<Vec<f64>>,
    /// A start given by [`Planner::set_warm_start`] for the next plan.
    start: Option<Vec<f64>>,
    /// The solver (public for diagnostics: iteration records, iteration limit).
    pub solver: TrustRegionSqp,
    lo: Vec<f64>,
    hi: Vec<f64>,
    /// `robust`'s search for a lost target (MODEL.md §11.6); `None` for the other planners.
    search: Option<SearchGrid>,
    /// The quadrotors that fly ([`crate::BestResponse::set_active`]); empty: all.
    active: Vec<bool>,
    /// `robust`'s anchor (MODEL.md §11.6); `None` for the other planners.
    anchor: Option<Anchor>,
}

/// The quadrotors of a team of `n` that fly by `active` ([`crate::BestResponse::set_active`];
/// all when it is empty).
fn flying(active: &[bool], n: usize) -> Vec<usize> {
    (0..n).filter(|&i| active.get(i).copied().unwrap_or(true)).collect()
}

/// `robust`'s anchor: above `std` of the team's common translation, one quadrotor is drawn into
/// a fixed camera's useful range until the deviation is back below half of it.
#[derive(Debug, Clone)]
struct Anchor {
    std: f64,
    /// One region per fixed camera.
    regions: Vec<AnchorRegion>,
    /// The quadrotor drawn and its region, while on.
    drawn: Option<(usize, AnchorRegion)>,
}

impl SqpPlanner {
    /// The paper's planner (`occlusion = Occluding`, name `hausman2016`) or the baseline without
    /// occlusion reasoning (`IgnoreOcclusions`, name `no-occlusion`), for `n` quadrotors with
    /// the horizon, weights and solver settings of `scenario.planner`.
    pub fn new(scenario: &Scenario, n: usize, occlusion: OcclusionMode) -> Self {
        let name = match occlusion {
            OcclusionMode::Occluding => "hausman2016",
            OcclusionMode::IgnoreOcclusions => "no-occlusion",
        };
        let cost = HorizonCost::with_options(
            scenario,
            n,
            scenario.planner.horizon,
            CostWeights::from_scenario(scenario),
            CostOptions::paper(occlusion),
        );
        Self::with_cost(scenario, name, cost)
    }

    /// The `robust` planner: the paper's SQP with the ingredients of `scenario.robust`.
    pub fn robust(scenario: &Scenario, n: usize) -> Self {
        let r = &scenario.robust;
        let (weights, options) = (CostWeights::robust(scenario), CostOptions::robust(scenario));
        let cost = HorizonCost::with_options(scenario, n, scenario.planner.horizon, weights, options);
        let mut planner = Self::with_cost(scenario, "robust", cost);
        planner.solver.settings.max_iterations = r.max_iterations.max(1);
        planner.solver.settings.progress_tolerance = r.progress_tolerance;
        planner.solver.settings.scaling = HessianScaling::Rayleigh;
        // The search (MODEL.md §11.6 item 7) looks for the one target of the scenario; with
        // several, every quadrotor's reach term aims at the target nearest to it instead.
        if r.search_coverage > 0.0 && r.reach_weight > 0.0 && scenario.target_count() == 1 {
            planner.search = Some(SearchGrid::from_scenario(scenario));
        }
        if r.anchor_std > 0.0 && r.reach_weight > 0.0 && !scenario.cameras.is_empty() {
            let regions = scenario
                .cameras
                .iter()
                .map(|c| AnchorRegion::from_scenario(scenario, Vector3::from(c.position)))
                .collect();
            planner.anchor = Some(Anchor { std: r.anchor_std, regions, drawn: None });
        }
        planner
    }

    fn with_cost(scenario: &Scenario, name: &'static str, cost: HorizonCost) -> Self {
        let dim = cost.dim();
        let u = scenario.quadrotor.u_max;
        // The effort term's exact curvature: 2γ per step the block is held.
        let h0 = 2.0 * cost.weights().gamma * cost.block_steps() as f64;
        Self {
            name,
            solver: TrustRegionSqp::new(SqpSettings::from_planner(&scenario.planner, h0.max(1e-6)), dim),
            cost,
            settings: scenario.planner.clone(),
            u_max: u,
            previous: None,
            start: None,
            lo: vec![-u; dim],
            hi: vec![u; dim],
            search: None,
            active: Vec::new(),
            anchor: None,
        }
    }

    /// Bounds every decision variable to its entry (lo, hi) of `bounds`, intersected with the
    /// control box (a non-finite end is the box's; lo > hi fixes the variable at the clamped
    /// lo); a missing entry, or `None`, leaves the box. A decentralized agent bounds its own
    /// controls by its rate bound and fixes the others' (docs/MODEL.md §15.3).
    pub fn set_bounds(&mut self, bounds: Option<&[(f64, f64)]>) {
        let u = self.u_max;
        for i in 0..self.lo.len() {
            let (lo, hi) = bounds.and_then(|b| b.get(i).copied()).unwrap_or((-u, u));
            let lo = if lo.is_finite() {
                lo.clamp(-u, u)
            } else if lo.is_nan() {
                0.0
            } else {
                -u
            };
            let hi = if hi.is_finite() {
                hi.clamp(-u, u)
            } else if hi.is_nan() {
                0.0
            } else {
                u
            };
            self.lo[i] = lo;
            self.hi[i] = hi.max(lo);
        }
    }

    /// The layout of its decision vector (the indices of [`Self::set_bounds`]).
    pub fn decision(&self) -> crate::DecisionLayout {
        self.cost.decision()
    }

    /// Decides between tracking and searching for `belief` (`robust`'s search, MODEL.md §11.6)
    /// and aims the reach term accordingly; returns whether the team searches.
    fn aim(&mut self, belief: &Belief) -> bool {
        let Some(grid) = self.search.as_mut() else { return false };
        let layout = self.cost.layout();
        let n = layout.quadrotors();
        let flying = flying(&self.active, n);
        let quads: Vec<Vector3<f64>> = flying.iter().map(|&i| layout.quad_position(&belief.mean, i)).collect();
        let target = GroundBelief::of(belief, layout);
        grid.update(&target, &quads);
        if grid.searching() {
            // Quadrotors that do not fly keep the tracking aim (their controls are not this
            // planner's to choose).
            let mut aims = vec![Aim::point(target.mean); n];
            for (&i, aim) in flying.iter().zip(grid.aims(&target, &quads)) {
                aims[i] = aim;
            }
            self.cost.set_aims(Some(&aims));
            self.cost.set_trace_factor(0.0);
            true
        } else {
            self.cost.set_aims(None);
            self.cost.set_trace_factor(1.0);
            false
        }
    }

    /// Decides whether to draw a quadrotor into a fixed camera's useful range for `belief`
    /// (`robust`'s anchor, MODEL.md §11.6) and sets the cost's anchor accordingly; returns the
    /// quadrotor drawn. The common translation c = (1/m) Σ p_i over the m flying quadrotors has
    /// the covariance (1/m²) Σ_ij P_ij; its deviation is the root of that matrix's largest
    /// eigenvalue. Once on, the quadrotor (the flying one nearest to a region, by the anchor
    /// cost) stays the same until the deviation falls below half the threshold.
    fn anchor(&mut self, belief: &Belief) -> Option<usize> {
        let anchor = self.anchor.as_mut()?;
        let layout = self.cost.layout();
        let n = layout.quadrotors();
        let flying = flying(&self.active, n);
        let mut common = nalgebra::Matrix3::<f64>::zeros();
        for &i in &flying {
            for &j in &flying {
                common += belief.cov.fixed_view::<3, 3>(layout.quadrotor(i), layout.quadrotor(j));
            }
        }
        let m = flying.len().max(1) as f64;
        let common = (common + common.transpose()) * (0.5 / (m * m));
        let deviation = common.symmetric_eigenvalues().max().max(0.0).sqrt();
        if deviation < 0.5 * anchor.std || flying.is_empty() {
            anchor.drawn = None;
        } else if deviation > anchor.std && anchor.drawn.is_none() {
            anchor.drawn = flying
                .iter()
                .flat_map(|&i| anchor.regions.iter().map(move |r| (i, *r)))
                .map(|(i, r)| (anchor_cost(&layout.quad_position(&belief.mean, i), &r, None), i, r))
                .min_by(|a, b| a.0.total_cmp(&b.0))
                .map(|(_, i, r)| (i, r));
        }
        self.cost.set_anchor(anchor.drawn);
        anchor.drawn.map(|(i, _)| i)
    }

    /// The horizon cost (for inspection and tests).
    pub fn cost_mut(&mut self) -> &mut HorizonCost {
        &mut self.cost
    }

    /// The warm start for the next step: the previous solution shifted by one step with its
    /// last step repeated (unshifted when a block spans several steps), or zeros.
    pub fn warm_start(&self) -> Vec<f64> {
        match &self.previous {
            Some(p) if self.cost.block_steps() == 1 => shift_one_step(p, 3 * self.cost.quadrotors()),
            Some(p) => p.clone(),
            None => vec![0.0; self.cost.dim()],
        }
    }

    /// Minimises the horizon cost for `belief` from `z0` (projected onto the box). Call
    /// [`HorizonCost::prepare`] with the same belief first (the planner's `plan` does).
    pub fn solve(&mut self, belief: &Belief, z0: &[f64], deadline: Option<Instant>) -> SqpSolution {
        let mut z = z0.to_vec();
        let base_slope = self.cost.slope();
        let first = self.solver.minimize_structured(
            &mut Horizon { cost: &mut self.cost, belief },
            &mut z,
            &self.lo,
            &self.hi,
            deadline,
        );
        let (mut status, mut iterations): (ExitStatus, usize) = (first.exit.into(), first.iterations);
        let mut best = (z.clone(), first.cost);
        let s = &self.settings;
        let (rounds, factor, tol) = (s.continuation_rounds, s.continuation_factor, s.continuation_tolerance);
        let mut slope = base_slope;
        for _ in 0..rounds {
            if matches!(status, ExitStatus::TimeLimit | ExitStatus::EvaluationFailed) {
                break;
            }
            // Agreement of δ with exact visibility is judged at the slope just used.
            self.cost.set_slope(slope);
            if self.cost.evaluate(belief, &z).is_err() || self.cost.max_availability_gap() <= tol {
                break;
            }
            slope *= factor;
            self.cost.set_slope(slope);
            let st = self.solver.minimize_structured(
                &mut Horizon { cost: &mut self.cost, belief },
                &mut z,
                &self.lo,
                &self.hi,
                deadline,
            );
            status = st.exit.into();
            iterations += st.iterations;
            self.cost.set_slope(base_slope);
            if let Ok(f) = self.cost.evaluate(belief, &z)
                && f < best.1
            {
                best = (z.clone(), f);
            }
        }
        self.cost.set_slope(base_slope);
        SqpSolution { z: best.0, cost: best.1, initial_cost: first.initial_cost, status, iterations }
    }
}

/// The horizon cost for one belief as the SQP's objective, with the reach term's Hessian and
/// the smooth collision term's Gauss–Newton part as the known part of the model.
struct Horizon<'c, 'b> {
    cost: &'c mut HorizonCost,
    belief: &'b Belief,
}

impl StructuredObjective for Horizon<'_, '_> {
    fn evaluate(&mut self, z: &[f64], grad: &mut [f64]) -> Result<f64, CostError> {
        self.cost.evaluate_with_gradient(self.belief, z, grad)
    }
    fn known_curvature(&mut self, _: &[f64], known: &mut LowRank) {
        // Called after `evaluate` at the same z: the cost holds that propagation.
        self.cost.known_curvature(known);
    }
}

/// The plan `p` (blocks of `block` values per time step) shifted one step earlier, its last
/// step repeated.
pub fn shift_one_step(p: &[f64], block: usize) -> Vec<f64> {
    let dim = p.len();
    let block = block.min(dim);
    let mut z = Vec::with_capacity(dim);
    z.extend_from_slice(&p[block..]);
    z.extend_from_slice(&p[dim - block..]);
    z
}

impl crate::BestResponse for SqpPlanner {
    fn decision(&self) -> crate::DecisionLayout {
        SqpPlanner::decision(self)
    }
    fn set_bounds(&mut self, bounds: Option<&[(f64, f64)]>) {
        SqpPlanner::set_bounds(self, bounds);
    }
    fn set_active(&mut self, active: Option<&[bool]>) {
        self.active.clear();
        self.active.extend_from_slice(active.unwrap_or(&[]));
    }
}

impl Planner for SqpPlanner {
    fn name(&self) -> &'static str {
        self.name
    }

    fn plan(&mut self, request: &PlanRequest<'_>) -> Plan {
        let start = Instant::now();
        let evals0 = self.cost.evaluations();
        let deadline = deadline_after(start, self.settings.time_limit_ms);
        self.cost.set_actuator(request.actuator);
        self.cost.prepare(request.belief);
        let searching = self.aim(request.belief);
        let anchoring = self.anchor(request.belief).is_some();
        let z0 = self.start.take().unwrap_or_else(|| self.warm_start());
        let sol = self.solve(request.belief, &z0, deadline);
        let n = self.cost.quadrotors();
        let d = self.cost.decision();
        let mut sequence: Vec<Vector3<f64>> = (0..d.lookahead())
            .flat_map(|k| d.block(&sol.z, d.block_of_step(k)).chunks_exact(3).map(|c| Vector3::new(c[0], c[1], c[2])))
            .collect();
        let failed = sol.status == ExitStatus::EvaluationFailed;
        let finite = !failed && sanitize(&mut sequence, self.u_max);
        if !finite {
            sequence.iter_mut().for_each(|u| *u = Vector3::zeros());
        }
        self.previous = finite.then(|| sol.z.clone());
        Plan {
            sequence,
            quadrotors: n,
            report: PlanReport {
                status: if failed {
                    ExitStatus::EvaluationFailed
                } else if finite {
                    sol.status
                } else {
                    ExitStatus::Fallback
                },
                iterations: sol.iterations,
                evaluations: self.cost.evaluations() - evals0,
                cost: sol.cost,
                initial_cost: sol.initial_cost,
                wall_time: start.elapsed(),
                pairs: self.cost.screened_pairs(),
                searching,
                anchoring,
            },
        }
    }

    fn reset(&mut self) {
        self.previous = None;
        self.start = None;
        self.solver.reset();
        if let Some(s) = self.search.as_mut() {
            s.reset();
            self.cost.set_aims(None);
            self.cost.set_trace_factor(1.0);
        }
        if let Some(a) = self.anchor.as_mut() {
            a.drawn = None;
            self.cost.set_anchor(None);
        }
    }

    fn set_warm_start(&mut self, z: &[f64]) -> bool {
        if z.len() != self.cost.dim() {
            return false;
        }
        self.start = Some(z.to_vec());
        true
    }

    fn parameters(&self) -> Vec<(String, f64)> {
        let w = self.cost.weights();
        let mut p = vec![("trace_scale".to_owned(), w.trace_scale)];
        if self.name == "robust" {
            p.push(("block_steps".to_owned(), self.cost.block_steps() as f64));
            p.push(("localization_weight".to_owned(), w.localization));
            p.push(("coverage_weight".to_owned(), w.coverage));
            p.push(("reach_weight".to_owned(), w.reach));
            p.push(("gamma".to_owned(), w.gamma));
        }
        p
    }
}
