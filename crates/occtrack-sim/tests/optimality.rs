//! The `robust` planner's plans against an independent optimizer on the same cost (MODEL.md
//! §11.5): on beliefs from closed-loop episodes, PANOC (optimization_engine, a proximal
//! quasi-Newton method for box-constrained nonconvex problems, written by others) minimises the
//! same J from the same warm start with a tight tolerance; the plan must reach at least 0.95 of
//! its cost decrease on every belief and 0.99 at the median, and `robust` must end on a
//! convergence test in at least 90 % of the steps.

use std::cell::RefCell;

use occtrack_core::Scenario;
use occtrack_core::estimation::Belief;
use occtrack_core::settings::TrajectoryKind;
use occtrack_planning::{ExitStatus, Plan, PlanRequest, Planner, SqpPlanner};
use occtrack_sim::{EpisodeSpec, TargetPath, run_episode};
use optimization_engine::constraints::Rectangle;
use optimization_engine::panoc::{PANOCCache, PANOCOptimizer};
use optimization_engine::{Problem, SolverError};

/// One planning step as the closed loop saw it.
struct Step {
    belief: Belief,
    start: Vec<f64>,
    initial_cost: f64,
    cost: f64,
}

/// The robust planner, keeping every `every`-th step's belief, warm start and costs.
struct Capture {
    inner: SqpPlanner,
    every: usize,
    steps: Vec<Step>,
    converged: usize,
    planned: usize,
}

impl Planner for Capture {
    fn name(&self) -> &'static str {
        "capture"
    }
    fn plan(&mut self, r: &PlanRequest<'_>) -> Plan {
        let start = self.inner.warm_start();
        let p = self.inner.plan(r);
        self.planned += 1;
        self.converged += usize::from(p.report.status == ExitStatus::Converged);
        if r.step.is_multiple_of(self.every) {
            self.steps.push(Step {
                belief: r.belief.clone(),
                start,
                initial_cost: p.report.initial_cost,
                cost: p.report.cost,
            });
        }
        p
    }
}

/// The cost PANOC reaches from `start` for `belief`.
fn panoc_cost(scenario: &Scenario, n: usize, belief: &Belief, start: &[f64]) -> f64 {
    let mut planner = SqpPlanner::robust(scenario, n);
    planner.cost_mut().prepare(belief);
    let cost = RefCell::new(planner.cost_mut().clone());
    let u = scenario.quadrotor.u_max;
    let (lo, hi) = (vec![-u; start.len()], vec![u; start.len()]);
    let bounds = Rectangle::new(Some(&lo), Some(&hi));
    let f = |z: &[f64], c: &mut f64| -> Result<(), SolverError> {
        *c = cost.borrow_mut().evaluate(belief, z).map_err(|_| SolverError::Cost("horizon cost"))?;
        Ok(())
    };
    let df = |z: &[f64], g: &mut [f64]| -> Result<(), SolverError> {
        cost.borrow_mut().evaluate_with_gradient(belief, z, g).map_err(|_| SolverError::Cost("horizon cost"))?;
        Ok(())
    };
    let problem = Problem::new(&bounds, df, f);
    let mut cache = PANOCCache::new(start.len(), 1e-9, 20);
    let mut z = start.to_vec();
    let status = PANOCOptimizer::new(problem, &mut cache).with_max_iter(5000).solve(&mut z).expect("PANOC");
    status.cost_value()
}

#[test]
fn robust_plans_reach_what_an_independent_optimizer_reaches() {
    let mut fractions = Vec::new();
    let (mut converged, mut planned, mut matched) = (0, 0, 0);
    for (kind, seed) in [(TrajectoryKind::FigureEight, 1), (TrajectoryKind::RandomWalk, 4), (TrajectoryKind::Spiral, 7)]
    {
        let mut s = Scenario::default();
        s.trajectory.kind = kind;
        s.simulation.steps = 120;
        s.simulation.seed = seed;
        let path = TargetPath::for_scenario(&s).unwrap();
        let spec = EpisodeSpec { timing: false, ..EpisodeSpec::from_scenario(&s, &path) };
        let n = s.team.count;
        let mut capture =
            Capture { inner: SqpPlanner::robust(&s, n), every: 6, steps: Vec::new(), converged: 0, planned: 0 };
        run_episode(&spec, &mut capture, |_| {}).unwrap();
        converged += capture.converged;
        planned += capture.planned;
        for step in &capture.steps {
            let reference = panoc_cost(&s, n, &step.belief, &step.start);
            let (ours, best) = (step.initial_cost - step.cost, step.initial_cost - reference.min(step.cost));
            // A start that is already optimal to round-off decides nothing.
            if best > 1e-9 * step.initial_cost.abs() {
                fractions.push(ours / best);
                // The reference must do real work: within 0.1 % of the plan's decrease or better.
                matched += usize::from(step.initial_cost - reference >= 0.999 * ours);
            }
        }
    }
    fractions.sort_by(f64::total_cmp);
    assert!(fractions.len() >= 40, "only {} beliefs with a decrease to compare", fractions.len());
    let median = fractions[fractions.len() / 2];
    eprintln!(
        "{} beliefs: fraction of PANOC's decrease min {:.4}, median {median:.4}; PANOC matched {matched}; converged \
         {converged} of {planned}",
        fractions.len(),
        fractions[0]
    );
    assert!(matched * 4 >= fractions.len() * 3, "PANOC matched the plan on only {matched} beliefs");
    assert!(fractions[0] >= 0.95, "worst belief: {:.4} of the independent optimizer's decrease", fractions[0]);
    assert!(median >= 0.99, "median {median:.4}");
    assert!(converged * 10 >= planned * 9, "converged in {converged} of {planned} steps");
}

#[test]
fn a_crowded_team_of_ten_converges_to_what_an_independent_optimizer_reaches() {
    // Ten quadrotors over one target: many pairs inside the collision threshold at every step.
    // With the paper's collision hinge (concave inside d_max, kinked at its edge) the SQP ended
    // on its iteration limit in 54 % of these steps (one control per step, MODEL.md §11.5); with
    // the squared hinge and its Gauss–Newton curvature in the model, ≥ 90 % must converge, and
    // the plans must reach 0.95 of PANOC's decrease. One control per step, as decentralized
    // agents plan (3-step blocks converge in ≈ 85 % here: a longer look-ahead, the same limit).
    let mut s = Scenario::default();
    s.team.count = 10;
    s.robust.block_steps = 1;
    s.simulation.steps = 100;
    s.simulation.seed = 1;
    assert!(s.robust.smooth_collision);
    let path = TargetPath::for_scenario(&s).unwrap();
    let spec = EpisodeSpec { timing: false, ..EpisodeSpec::from_scenario(&s, &path) };
    let n = s.team.count;
    let mut capture =
        Capture { inner: SqpPlanner::robust(&s, n), every: 20, steps: Vec::new(), converged: 0, planned: 0 };
    run_episode(&spec, &mut capture, |_| {}).unwrap();
    let mut fractions = Vec::new();
    for step in &capture.steps {
        let reference = panoc_cost(&s, n, &step.belief, &step.start);
        let (ours, best) = (step.initial_cost - step.cost, step.initial_cost - reference.min(step.cost));
        if best > 1e-9 * step.initial_cost.abs() {
            fractions.push(ours / best);
        }
    }
    fractions.sort_by(f64::total_cmp);
    eprintln!("fractions {fractions:?}; converged {} of {}", capture.converged, capture.planned);
    assert!(fractions.len() >= 4, "only {} beliefs with a decrease", fractions.len());
    assert!(fractions[0] >= 0.95, "worst belief: {:.4}", fractions[0]);
    assert!(capture.converged * 10 >= capture.planned * 9, "converged in {} of {}", capture.converged, capture.planned);
}
