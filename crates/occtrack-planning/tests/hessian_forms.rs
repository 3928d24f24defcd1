//! The SQP with the compact BFGS model (large problems) against the same SQP with the dense
//! model: the same iterates to round-off, on a smooth nonconvex test problem with active
//! bounds and on the planner's own cost; and the box QP with the compact model against the
//! dense one.

use nalgebra::DVector;
use occtrack_core::Scenario;
use occtrack_core::geometry::OcclusionMode;
use occtrack_planning::boxqp::{BoxQp, QpHessian};
use occtrack_planning::hessian::{HessianForm, QuasiNewton};
use occtrack_planning::{CostError, ExitStatus, SqpSettings, TrustRegionSqp};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A chained Rosenbrock-like function in `dim` variables (coupled neighbours, nonconvex) plus
/// a linear term that pushes some variables against the box.
fn chained(z: &[f64], g: &mut [f64]) -> Result<f64, CostError> {
    let n = z.len();
    g.fill(0.0);
    let mut f = 0.0;
    for i in 0..n - 1 {
        let a = z[i + 1] - z[i] * z[i];
        let b = 1.0 - z[i];
        f += 10.0 * a * a + b * b;
        g[i] += -40.0 * a * z[i] - 2.0 * b;
        g[i + 1] += 20.0 * a;
    }
    for (i, zi) in z.iter().enumerate() {
        let c = if i % 7 == 0 { 3.0 } else { 0.0 };
        f += c * zi;
        g[i] += c;
    }
    Ok(f)
}

fn solve(form: HessianForm, dim: usize, iterations: usize) -> (Vec<f64>, occtrack_planning::SolverStatus, Vec<f64>) {
    let settings = SqpSettings { hessian: form, max_iterations: iterations, ..SqpSettings::default() };
    let mut sqp = TrustRegionSqp::new(settings, dim);
    sqp.record_iterations = true;
    assert_eq!(sqp.compact_hessian(), form == HessianForm::Compact);
    let mut z: Vec<f64> = (0..dim).map(|i| 0.3 * ((i as f64) * 0.7).sin()).collect();
    let (lo, hi) = (vec![-0.8; dim], vec![0.9; dim]);
    let st = sqp.minimize(&mut chained, &mut z, &lo, &hi, None);
    let costs = sqp.iterations_log.iter().map(|r| r.cost).collect();
    (z, st, costs)
}

#[test]
fn compact_and_dense_models_give_the_same_iterates() {
    for dim in [20, 120] {
        let (zd, sd, cd) = solve(HessianForm::Dense, dim, 25);
        let (zc, sc, cc) = solve(HessianForm::Compact, dim, 25);
        assert_eq!(sd.iterations, sc.iterations, "dim {dim}");
        assert_eq!(sd.exit, sc.exit, "dim {dim}");
        assert_eq!(cd.len(), cc.len());
        for (a, b) in cd.iter().zip(&cc) {
            assert!((a - b).abs() <= 1e-8 * a.abs().max(1.0), "dim {dim}: cost {a} vs {b}");
        }
        let diff = zd.iter().zip(&zc).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(diff <= 1e-7, "dim {dim}: iterates differ by {diff}");
        // Not vacuous: the solver moved far, with bounds active, and took many iterations.
        assert!(sd.cost < 0.7 * sd.initial_cost, "{sd:?}");
        assert!(zd.iter().any(|&v| v == -0.8 || v == 0.9), "no active bound");
        assert!(sd.iterations >= 10, "{sd:?}");
    }
}

#[test]
fn compact_model_is_the_default_for_large_problems_only() {
    let small = TrustRegionSqp::new(SqpSettings::default(), occtrack_planning::hessian::COMPACT_FROM - 1);
    let large = TrustRegionSqp::new(SqpSettings::default(), occtrack_planning::hessian::COMPACT_FROM);
    assert!(!small.compact_hessian() && large.compact_hessian());
}

#[test]
fn planner_with_either_model_plans_the_same_step() {
    // Teams of 20 (N = 120, the compact model by default) on the default scenario: the first
    // MPC step from the initial belief, with the dense model forced and with the default.
    use occtrack_planning::{PlanRequest, Planner, SqpPlanner};
    let mut s = Scenario::default();
    s.team.count = 20;
    let path = occtrack_sim_free_belief(&s);
    let mut plans = Vec::new();
    for form in [HessianForm::Dense, HessianForm::Auto] {
        let mut p = SqpPlanner::new(&s, 20, OcclusionMode::Occluding);
        p.solver = TrustRegionSqp::new(SqpSettings { hessian: form, ..*p.solver.settings() }, p.cost_mut().dim());
        assert_eq!(p.solver.compact_hessian(), form == HessianForm::Auto);
        let plan = p.plan(&PlanRequest::new(&path, 0));
        assert!(plan.report.iterations >= 5, "{:?}", plan.report);
        plans.push((plan.report.cost, plan.sequence.clone(), plan.report.status));
    }
    let (a, b) = (&plans[0], &plans[1]);
    assert!((a.0 - b.0).abs() <= 1e-6 * a.0.abs(), "cost {} vs {}", a.0, b.0);
    assert_eq!(a.2, b.2);
    let diff = a.1.iter().zip(&b.1).map(|(u, v)| (u - v).amax()).fold(0.0, f64::max);
    assert!(diff <= 1e-5, "controls differ by {diff}");
    assert_ne!(a.2, ExitStatus::EvaluationFailed);
}

/// The initial belief of the default scenario's layered team (no simulator needed).
fn occtrack_sim_free_belief(s: &Scenario) -> occtrack_core::estimation::Belief {
    let quads = s.team.initial_positions();
    occtrack_core::estimation::Belief::initial(s, &quads, nalgebra::Vector2::zeros(), nalgebra::Vector2::new(0.2, 0.1))
}

#[test]
fn box_qp_with_the_compact_model_matches_the_dense_model() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut active = 0;
    for case in 0..40 {
        let dim = 10 + case * 4;
        let sigma = 10f64.powf(rng.random_range(-1.0..1.0));
        let mut dense = QuasiNewton::new(dim, HessianForm::Dense, sigma);
        let mut compact = QuasiNewton::new(dim, HessianForm::Compact, sigma);
        let (mut bs, mut r) = (DVector::zeros(dim), DVector::zeros(dim));
        for _ in 0..rng.random_range(1..15) {
            let s = DVector::from_fn(dim, |_, _| rng.random_range(-1.0..1.0));
            let y = DVector::from_fn(dim, |i, _| s[i] * rng.random_range(0.1..30.0));
            dense.mul(&s, &mut bs);
            dense.damped_update(&s, &y, &bs.clone(), &mut r);
            compact.mul(&s, &mut bs);
            compact.damped_update(&s, &y, &bs.clone(), &mut r);
        }
        let q = DVector::from_fn(dim, |_, _| rng.random_range(-10.0..10.0));
        let lo = DVector::from_fn(dim, |_, _| rng.random_range(-1.0..0.0));
        let hi = DVector::from_fn(dim, |i, _| lo[i] + rng.random_range(0.01..2.0));
        let (mut xd, mut xc) = (DVector::zeros(dim), DVector::zeros(dim));
        let mut qp = BoxQp::new(dim);
        qp.solve(&dense, &q, &lo, &hi, &mut xd);
        qp.solve(&compact, &q, &lo, &hi, &mut xc);
        assert!((&xd - &xc).amax() <= 1e-7, "case {case}: {}", (&xd - &xc).amax());
        active += (0..dim).filter(|&i| xd[i] == lo[i] || xd[i] == hi[i]).count();
    }
    assert!(active > 200, "{active}");
}

/// The relative-progress test (`SqpSettings::progress_tolerance`, `robust.progress_tolerance`)
/// ends a solve that the other tests would let run on, and what it gives up is small: on the
/// chained problem, against the same solver without it (the reference, run to its own
/// tolerances), it stops in fewer iterations, on a convergence test, with at least 0.99 of the
/// reference's decrease.
#[test]
fn the_progress_test_stops_early_and_keeps_the_decrease() {
    let run = |tolerance: f64| {
        let settings = SqpSettings { max_iterations: 500, progress_tolerance: tolerance, ..SqpSettings::default() };
        let dim = 20;
        let mut sqp = TrustRegionSqp::new(settings, dim);
        let mut z: Vec<f64> = (0..dim).map(|i| 0.3 * ((i as f64) * 0.7).sin()).collect();
        let (lo, hi) = (vec![-0.8; dim], vec![0.9; dim]);
        sqp.minimize(&mut chained, &mut z, &lo, &hi, None)
    };
    let reference = run(0.0);
    assert_eq!(reference.exit, occtrack_planning::SolverExit::Converged, "{reference:?}");
    for tolerance in [3e-4, 1e-3] {
        let early = run(tolerance);
        assert_eq!(early.exit, occtrack_planning::SolverExit::Converged, "{early:?}");
        assert!(
            early.iterations < reference.iterations,
            "{tolerance}: {} vs {} iterations",
            early.iterations,
            reference.iterations
        );
        let kept = (early.initial_cost - early.cost) / (reference.initial_cost - reference.cost);
        assert!(kept >= 0.99, "{tolerance}: {kept:.5} of the reference's decrease");
    }
}
