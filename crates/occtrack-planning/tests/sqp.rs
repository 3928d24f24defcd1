//! The horizon cost's gradient against finite differences, and the SQP planner's guarantees:
//! never costlier than its warm start, controls always finite and in the box.

use nalgebra::{Vector2, Vector3};
use occtrack_core::Scenario;
use occtrack_core::estimation::Belief;
use occtrack_core::geometry::OcclusionMode;
use occtrack_planning::{HorizonCost, PlanRequest, Planner, SqpPlanner};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A random belief around the paper's setup (team within ±0.5 m of the axis, 0.3–3.5 m high;
/// target near the origin), with random correlations.
fn random_belief(rng: &mut ChaCha8Rng, scenario: &Scenario, n: usize) -> Belief {
    let quads: Vec<Vector3<f64>> = (0..n)
        .map(|_| Vector3::new(rng.random_range(-0.5..0.5), rng.random_range(-0.5..0.5), rng.random_range(0.3..3.5)))
        .collect();
    let mut b = Belief::initial(
        scenario,
        &quads,
        Vector2::new(rng.random_range(-0.3..0.3), rng.random_range(-0.3..0.3)),
        Vector2::new(rng.random_range(-0.3..0.3), rng.random_range(-0.3..0.3)),
    );
    let dim = b.cov.nrows();
    let l = nalgebra::DMatrix::from_fn(dim, dim, |_, _| rng.random_range(-0.02..0.02));
    b.cov += &l * l.transpose();
    b
}

/// Compares the analytic gradient of `cost` at `z` with central differences at step `eps`,
/// coordinate by coordinate (relative 1e-5 plus the quotient's round-off ~1e-13·|J|/ε).
/// Coordinates at kinks of the signed distance (the differences at ε and ε/2 disagree) are
/// skipped. Returns (compared, skipped).
fn check_gradient(cost: &mut HorizonCost, belief: &Belief, z: &[f64], eps: f64, what: &str) -> (usize, usize) {
    let mut grad = vec![0.0; cost.dim()];
    let j0 = cost.evaluate_with_gradient(belief, z, &mut grad).unwrap();
    assert!(
        (j0 - cost.evaluate(belief, z).unwrap()).abs() <= 1e-12 * j0.abs(),
        "{what}: value with and without gradient"
    );
    let noise = 1e-13 * j0.abs() / eps;
    let (mut compared, mut skipped) = (0, 0);
    for i in 0..cost.dim() {
        let mut central = |e: f64| {
            let (mut zp, mut zm) = (z.to_vec(), z.to_vec());
            zp[i] += e;
            zm[i] -= e;
            (cost.evaluate(belief, &zp).unwrap() - cost.evaluate(belief, &zm).unwrap()) / (2.0 * e)
        };
        let (fd, fd_half) = (central(eps), central(eps / 2.0));
        if (fd - fd_half).abs() > 1e-6 * fd.abs() + 4.0 * noise {
            skipped += 1;
            continue;
        }
        assert!(
            (fd - grad[i]).abs() <= 1e-5 * fd.abs().max(grad[i].abs()) + noise,
            "{what} coordinate {i}: analytic {}, finite difference {fd}",
            grad[i]
        );
        compared += 1;
    }
    (compared, skipped)
}

#[test]
fn horizon_cost_gradient_matches_finite_differences() {
    // Random beliefs and controls, for several team sizes and horizons, with and without
    // occlusions; most coordinates must be compared.
    let scenario = Scenario::default();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let (mut compared, mut skipped) = (0, 0);
    for case in 0..40 {
        let n = 1 + case % 4;
        let h = 1 + case % 3;
        let mode = if case % 4 == 3 { OcclusionMode::IgnoreOcclusions } else { OcclusionMode::Occluding };
        let belief = random_belief(&mut rng, &scenario, n);
        let mut cost = HorizonCost::new(&scenario, n, h, mode);
        cost.set_prune_delta(0.0);
        let z: Vec<f64> = (0..cost.dim()).map(|_| rng.random_range(-1.0..1.0)).collect();
        let (c, k) = check_gradient(&mut cost, &belief, &z, 1e-4, &format!("case {case} (n {n}, h {h})"));
        compared += c;
        skipped += k;
    }
    assert!(compared >= 9 * skipped, "compared {compared}, skipped {skipped}");
}

#[test]
fn collision_and_effort_terms_have_exact_gradients() {
    // Two quadrotors 0.2 m apart (inside d_max = 0.5 m²) far from any camera: only the
    // collision and effort terms act. J = β Σ_k (d_max − ‖Δp_k‖²) + γ Σ ‖u‖² + const.
    let scenario = Scenario::default();
    let quads = [Vector3::new(10.0, 10.0, 10.0), Vector3::new(10.2, 10.0, 10.0)];
    let belief = Belief::initial(&scenario, &quads, Vector2::zeros(), Vector2::zeros());
    let mut cost = HorizonCost::new(&scenario, 2, 1, OcclusionMode::Occluding);
    let z = [0.1, 0.0, 0.0, -0.1, 0.0, 0.0];
    let mut grad = [0.0; 6];
    cost.evaluate_with_gradient(&belief, &z, &mut grad).unwrap();
    // Step 1 separation: 0.2 − 2·0.1·Δt = 0.18 along x. ∂/∂u_0x = β·2·0.18·Δt + 2γ·0.1.
    let (beta, gamma, dt) = (scenario.planner.beta, scenario.planner.gamma, scenario.world.dt);
    let expected = beta * 2.0 * 0.18 * dt + 2.0 * gamma * 0.1;
    assert!((grad[0] - expected).abs() < 1e-9, "{} vs {expected}", grad[0]);
    assert!((grad[3] + expected).abs() < 1e-9);
}

#[test]
fn planner_never_returns_a_plan_costlier_than_its_warm_start() {
    let scenario = Scenario::default();
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    for case in 0..60 {
        let n = 1 + case % 5;
        let belief = random_belief(&mut rng, &scenario, n);
        let mut planner = SqpPlanner::new(&scenario, n, OcclusionMode::Occluding);
        // Two consecutive steps so that the second is warm-started from the first's plan.
        for step in 0..2 {
            let warm = planner.warm_start();
            let warm_cost = planner.cost_mut().evaluate(&belief, &warm).unwrap();
            let plan = planner.plan(&PlanRequest::new(&belief, step));
            assert!(plan.report.cost <= warm_cost, "case {case}: {} > warm start {warm_cost}", plan.report.cost);
            assert_eq!(plan.report.initial_cost, warm_cost);
            for u in &plan.sequence {
                assert!(u.iter().all(|v| v.is_finite() && v.abs() <= scenario.quadrotor.u_max));
            }
            // The reported cost is the cost of the returned plan.
            let z: Vec<f64> = plan.sequence.iter().flat_map(|u| u.iter().copied()).collect();
            assert!(
                (planner.cost_mut().evaluate(&belief, &z).unwrap() - plan.report.cost).abs()
                    <= 1e-9 * plan.report.cost.abs()
            );
        }
    }
}

#[test]
fn controls_stay_finite_and_bounded_on_degenerate_beliefs() {
    let scenario = Scenario::default();
    let n = 3;
    let quads = [Vector3::new(0.0, 0.0, 1.0), Vector3::new(0.0, 0.0, 1.0), Vector3::new(0.0, 0.0, 1.0)];
    let mut cases = vec![Belief::initial(&scenario, &quads, Vector2::zeros(), Vector2::zeros())];
    // Far away from everything, huge covariance, non-finite mean.
    let mut far = cases[0].clone();
    far.mean.fill(1e6);
    far.cov *= 1e12;
    cases.push(far);
    let mut nan = cases[0].clone();
    nan.mean[0] = f64::NAN;
    cases.push(nan);
    for (k, b) in cases.iter().enumerate() {
        let mut planner = SqpPlanner::new(&scenario, n, OcclusionMode::Occluding);
        let plan = planner.plan(&PlanRequest::new(b, 0));
        for u in &plan.sequence {
            assert!(u.iter().all(|v| v.is_finite() && v.abs() <= scenario.quadrotor.u_max), "case {k}: {u:?}");
        }
    }
}

#[test]
fn slope_continuation_keeps_the_guarantees() {
    let mut scenario = Scenario::default();
    scenario.planner.continuation_rounds = 3;
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    for _ in 0..20 {
        let belief = random_belief(&mut rng, &scenario, 3);
        let mut planner = SqpPlanner::new(&scenario, 3, OcclusionMode::Occluding);
        let warm = planner.warm_start();
        let warm_cost = planner.cost_mut().evaluate(&belief, &warm).unwrap();
        let plan = planner.plan(&PlanRequest::new(&belief, 0));
        assert!(plan.report.cost <= warm_cost);
        assert_eq!(planner.cost_mut().slope(), scenario.visibility.slope, "slope restored");
    }
}

#[test]
fn optimizer_beats_random_sampling_on_its_own_objective() {
    // On the same beliefs, the SQP plan (from a zero warm start) costs no more than the best of
    // 200 uniformly random plans in most cases: the optimizer does its job.
    use occtrack_planning::{SamplingKind, SamplingPlanner};
    let scenario = Scenario::default();
    let mut rng = ChaCha8Rng::seed_from_u64(31);
    let (mut wins, mut total) = (0, 0);
    for _ in 0..40 {
        let belief = random_belief(&mut rng, &scenario, 3);
        let mut sqp = SqpPlanner::new(&scenario, 3, OcclusionMode::Occluding);
        let ours = sqp.plan(&PlanRequest::new(&belief, 0)).report.cost;
        let mut sampler = SamplingPlanner::new(&scenario, 3, SamplingKind::Random, 200, ChaCha8Rng::seed_from_u64(1));
        let sampled = sampler.plan(&PlanRequest::new(&belief, 0)).report.cost;
        total += 1;
        if ours <= sampled {
            wins += 1;
        }
    }
    eprintln!("SQP no worse than 200 random samples in {wins} of {total} beliefs");
    assert!(wins * 10 >= total * 9, "SQP no worse than random sampling in only {wins} of {total} beliefs");
}

#[test]
fn pruning_changes_the_cost_negligibly() {
    // MODEL.md §5: the effect of skipping measurements with δ < prune_delta must be measured. On
    // random beliefs and plans, the cost with the default threshold differs from the unpruned
    // cost by at most ~1e-9 relative (measured here: the assertion bounds it at 1e-7).
    let scenario = Scenario::default();
    let mut rng = ChaCha8Rng::seed_from_u64(41);
    let mut worst: f64 = 0.0;
    let mut pruned_any = false;
    for case in 0..100 {
        let n = 1 + case % 5;
        let belief = random_belief(&mut rng, &scenario, n);
        let mut exact = HorizonCost::new(&scenario, n, 2, OcclusionMode::Occluding);
        exact.set_prune_delta(0.0);
        let mut pruned = HorizonCost::new(&scenario, n, 2, OcclusionMode::Occluding);
        let z: Vec<f64> = (0..exact.dim()).map(|_| rng.random_range(-1.0..1.0)).collect();
        let (a, b) = (exact.evaluate(&belief, &z).unwrap(), pruned.evaluate(&belief, &z).unwrap());
        pruned_any |= pruned.stats().updates < exact.stats().updates;
        worst = worst.max((a - b).abs() / a.abs());
    }
    eprintln!("largest relative cost change from pruning at δ < {}: {worst:e}", scenario.planner.prune_delta);
    assert!(pruned_any, "pruning must have skipped some updates");
    assert!(worst <= 1e-7, "pruning changed the cost by {worst:e} (relative)");
}

#[test]
fn time_limit_is_a_status_with_valid_controls() {
    let mut scenario = Scenario::default();
    scenario.planner.time_limit_ms = 1e-6;
    let mut rng = ChaCha8Rng::seed_from_u64(43);
    let belief = random_belief(&mut rng, &scenario, 5);
    let mut planner = SqpPlanner::new(&scenario, 5, OcclusionMode::Occluding);
    let plan = planner.plan(&PlanRequest::new(&belief, 0));
    assert_eq!(plan.report.status, occtrack_planning::ExitStatus::TimeLimit);
    assert!(plan.sequence.iter().all(|u| u.iter().all(|v| v.is_finite() && v.abs() <= 1.0)));
}

#[test]
fn slope_continuation_stops_once_availability_agrees() {
    // With a huge slope factor, one round makes δ practically binary, so δ agrees with exact
    // visibility at the raised slope and continuation must stop after that round: allowing 4
    // rounds costs the same as allowing 1 (plus the one agreement check). Judging agreement at
    // the base slope instead would run all 4.
    let mut rng = ChaCha8Rng::seed_from_u64(47);
    let base = Scenario::default();
    let evaluations = |belief: &Belief, rounds: usize| {
        let mut s = base.clone();
        s.planner.continuation_rounds = rounds;
        s.planner.continuation_factor = 1e6;
        s.planner.continuation_tolerance = 0.05;
        SqpPlanner::new(&s, 3, OcclusionMode::Occluding).plan(&PlanRequest::new(belief, 0)).report.evaluations
    };
    let mut continued = 0;
    for _ in 0..30 {
        let belief = random_belief(&mut rng, &base, 3);
        let (e0, e1, e4) = (evaluations(&belief, 0), evaluations(&belief, 1), evaluations(&belief, 4));
        if e1 > e0 + 1 {
            continued += 1;
        }
        assert!(e4 <= e1 + 1, "4 rounds allowed: {e4} evaluations, 1 round: {e1}");
    }
    assert!(continued >= 3, "continuation ran in only {continued} of 30 beliefs");
}

#[test]
fn robust_cost_gradient_matches_finite_differences() {
    // The robust cost adds the coverage term Π(1 − δ), per-pair-and-step probit slopes from
    // the belief, the smaller effort weight, in every other case the footprint-aware
    // availability, and (here also) blocks of 2 steps and the localization term; its analytic
    // gradient against central differences, as above.
    let mut scenario = Scenario::default();
    scenario.robust.block_steps = 2;
    scenario.robust.localization_weight = 0.5;
    let mut rng = ChaCha8Rng::seed_from_u64(19);
    let (mut compared, mut skipped, mut covered) = (0, 0, 0);
    for case in 0..60 {
        let n = 1 + case % 3;
        let mut s = scenario.clone();
        s.planner.horizon = 1 + case % 2;
        s.robust.footprint_availability = case % 4 < 2;
        s.robust.coverage_weight = 10.0;
        let belief = random_belief(&mut rng, &s, n);
        let mut planner = SqpPlanner::robust(&s, n);
        let cost = planner.cost_mut();
        cost.set_prune_delta(0.0);
        cost.prepare(&belief);
        // Every third case draws a quadrotor to an anchor (MODEL.md §11.6 item 8).
        if case % 3 == 0 {
            cost.set_anchor(Some((case % n, random_anchor(&mut rng, &s))));
        }
        let z: Vec<f64> = (0..cost.dim()).map(|_| rng.random_range(-1.0..1.0)).collect();
        let (c, k) = check_gradient(cost, &belief, &z, 1e-5, &format!("case {case} (n {n})"));
        compared += c;
        skipped += k;
        covered += usize::from(cost.miss_probabilities()[1..].iter().any(|&p| p < 0.999));
    }
    assert!(compared >= 9 * skipped, "compared {compared}, skipped {skipped}");
    // The coverage term must have been active (some observer sees the target) in many cases.
    assert!(covered >= 20, "coverage active in only {covered} cases");
}

#[test]
fn reach_cost_is_the_squared_distance_outside_the_footprint() {
    // Analytic values (docs/MODEL.md §11.6) with the default 50° × 40° camera, far plane 3 m.
    use occtrack_planning::cost::{Footprint, reach_cost};
    let fp = Footprint::from_scenario(&Scenario::default());
    let (tx, ty) = (25f64.to_radians().tan(), 20f64.to_radians().tan());
    assert!((fp.tan_x - tx).abs() < 1e-15 && (fp.tan_y - ty).abs() < 1e-15 && fp.far == 3.0);
    let target = Vector2::new(0.5, -0.5);
    // Under its footprint (|Δx| = 0.3 < tan 25° · 1 m = 0.466, |Δy| = 0.2 < 0.364): nothing.
    let mut g = vec![Vector3::zeros(); 1];
    assert_eq!(reach_cost(&[Vector3::new(0.8, -0.3, 1.0)], target, fp, Some((&mut g, 1.0))), 0.0);
    assert_eq!(g[0], Vector3::zeros());
    // 2 m off along x, 1 m along y, 1 m high: e_x = 2 − tan 25°, e_y = 1 − tan 20°;
    // ∂R/∂x = 2e_x, ∂R/∂y = −2e_y (the quadrotor is at lower y), ∂R/∂z = −2(tan 25° e_x + tan 20° e_y).
    let q = Vector3::new(2.5, -1.5, 1.0);
    let (ex, ey) = (2.0 - tx, 1.0 - ty);
    let mut g = vec![Vector3::zeros(); 1];
    let r = reach_cost(&[q], target, fp, Some((&mut g, 0.5)));
    assert!((r - (ex * ex + ey * ey)).abs() < 1e-14, "{r}");
    let expected = Vector3::new(ex, -ey, -(tx * ex + ty * ey));
    assert!((g[0] - expected).norm() < 1e-14, "{} vs {expected}", g[0]);
    // Above the far plane the footprint stops growing: the value is the far plane's and
    // climbing higher does not lower it.
    let high = reach_cost(&[Vector3::new(6.0, -0.5, 4.0)], target, fp, Some((&mut g, 1.0)));
    assert!((high - (5.5 - 3.0 * tx).powi(2)).abs() < 1e-13, "{high}");
    // Two quadrotors: the sum, and each gradient into its own slot.
    let mut g = vec![Vector3::zeros(); 2];
    let both = reach_cost(&[q, Vector3::new(0.8, -0.3, 1.0)], target, fp, Some((&mut g, 1.0)));
    assert!((both - r).abs() < 1e-14 && g[1] == Vector3::zeros());
}

#[test]
fn robust_cost_with_quadrotors_far_from_the_target_has_exact_gradients() {
    // Quadrotors 1–3 m from the target, where nothing sees it and the reach term is what
    // moves them: the whole robust cost (default settings, reach weight 1) against central
    // differences, as above.
    let scenario = Scenario::default();
    assert!(scenario.robust.reach_weight > 0.0);
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    let (mut compared, mut skipped, mut active) = (0, 0, 0);
    for case in 0..30 {
        let n = 1 + case % 3;
        let quads: Vec<Vector3<f64>> = (0..n)
            .map(|_| {
                let (r, a) = (rng.random_range(1.0..3.0), rng.random_range(0.0..std::f64::consts::TAU));
                Vector3::new(r * a.cos(), r * a.sin(), rng.random_range(0.4..2.5))
            })
            .collect();
        let belief = Belief::initial(&scenario, &quads, Vector2::zeros(), Vector2::new(0.2, 0.1));
        let mut planner = SqpPlanner::robust(&scenario, n);
        let cost = planner.cost_mut();
        cost.set_prune_delta(0.0);
        cost.prepare(&belief);
        let z: Vec<f64> = (0..cost.dim()).map(|_| rng.random_range(-1.0..1.0)).collect();
        let (c, k) = check_gradient(cost, &belief, &z, 1e-5, &format!("case {case} (n {n})"));
        compared += c;
        skipped += k;
        cost.evaluate(&belief, &z).unwrap();
        active += usize::from(cost.reach_value() > 0.0);
    }
    assert!(compared >= 9 * skipped, "compared {compared}, skipped {skipped}");
    assert!(active >= 25, "the reach term acted in only {active} of 30 cases");
}

#[test]
fn smooth_collision_cost_is_the_squared_hinge() {
    // Analytic values: (d_max − r²)²/d_max per pair inside d_max, d_max at contact, 0 outside.
    use occtrack_planning::cost::{collision_cost, smooth_collision_cost};
    let d_max = 0.5;
    let a = Vector3::new(0.1, -0.2, 1.0);
    for (offset, expected) in [
        (Vector3::new(0.3, 0.4, 0.0), (0.5f64 - 0.25).powi(2) / 0.5),
        (Vector3::zeros(), 0.5),
        (Vector3::new(0.0, 0.0, 0.8), 0.0),
    ] {
        let v = smooth_collision_cost(&[a, a + offset], d_max, None);
        assert!((v - expected).abs() < 1e-15, "{offset:?}: {v} vs {expected}");
        // The paper's hinge agrees at contact and outside only.
        let hinge = collision_cost(&[a, a + offset], d_max, None);
        assert_eq!(hinge == v, offset.norm() == 0.0 || offset.norm_squared() >= d_max, "{offset:?}");
    }
    // Gradient against central differences on random crowded teams (every pair within 0.7 m).
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let mut inside = 0;
    for _ in 0..20 {
        let p: Vec<Vector3<f64>> = (0..4)
            .map(|_| Vector3::new(rng.random_range(-0.2..0.2), rng.random_range(-0.2..0.2), rng.random_range(1.0..1.3)))
            .collect();
        let mut g = vec![Vector3::zeros(); 4];
        smooth_collision_cost(&p, d_max, Some((&mut g, 3.0)));
        for i in 0..4 {
            for a in 0..3 {
                let eps = 1e-6;
                let (mut pp, mut pm) = (p.clone(), p.clone());
                pp[i][a] += eps;
                pm[i][a] -= eps;
                let fd = 3.0 * (smooth_collision_cost(&pp, d_max, None) - smooth_collision_cost(&pm, d_max, None))
                    / (2.0 * eps);
                assert!((fd - g[i][a]).abs() <= 1e-7 * fd.abs().max(1.0), "{fd} vs {}", g[i][a]);
            }
        }
        inside += usize::from(g.iter().any(|v| v.norm() > 1e-3));
    }
    assert_eq!(inside, 20);
}

/// A team of `n` within 0.3 m of the point above the origin at 1–2 m, with the target 0.5–2.5 m
/// away: every pair inside d_max (0.5 m²) and the reach term active for most quadrotors.
fn crowded_far_belief(rng: &mut ChaCha8Rng, scenario: &Scenario, n: usize) -> Belief {
    let quads: Vec<Vector3<f64>> = (0..n)
        .map(|_| Vector3::new(rng.random_range(-0.15..0.15), rng.random_range(-0.15..0.15), rng.random_range(1.0..1.2)))
        .collect();
    let (r, a) = (rng.random_range(0.5..2.5), rng.random_range(0.0..std::f64::consts::TAU));
    Belief::initial(scenario, &quads, Vector2::new(r * a.cos(), r * a.sin()), Vector2::new(0.2, -0.1))
}

#[test]
fn robust_cost_with_a_crowded_team_has_exact_gradients() {
    // The smooth collision term in the whole robust cost, against central differences.
    let scenario = Scenario::default();
    assert!(scenario.robust.smooth_collision);
    let mut rng = ChaCha8Rng::seed_from_u64(31);
    let (mut compared, mut skipped) = (0, 0);
    for case in 0..12 {
        let n = 2 + case % 4;
        let belief = crowded_far_belief(&mut rng, &scenario, n);
        let mut planner = SqpPlanner::robust(&scenario, n);
        let cost = planner.cost_mut();
        cost.set_prune_delta(0.0);
        cost.prepare(&belief);
        let z: Vec<f64> = (0..cost.dim()).map(|_| rng.random_range(-0.3..0.3)).collect();
        let (c, k) = check_gradient(cost, &belief, &z, 1e-5, &format!("case {case} (n {n})"));
        compared += c;
        skipped += k;
    }
    assert!(compared >= 9 * skipped, "compared {compared}, skipped {skipped}");
}

#[test]
fn known_curvature_is_the_reach_hessian_plus_the_collision_gauss_newton_part() {
    // K = V Vᵀ from the cost against two independent computations: the Hessian of the reach
    // term by second central differences of its value (piecewise quadratic in z, so exact away
    // from its kinks), and the Gauss–Newton matrix (2β/d_max) Σ ∇e ∇eᵀ of the collision term,
    // e = d_max − ‖p_j(k) − p_i(k)‖², with ∇e by central differences of e on positions
    // integrated here, p(k) = p(0) + Δt Σ_{l<k} u(l), u(l) the control of l's block.
    let scenario = Scenario::default();
    let (dt, beta, d_max) = (scenario.world.dt, scenario.planner.beta, scenario.planner.d_max);
    let b = scenario.robust.block_steps;
    let h = scenario.planner.horizon * b;
    let mut rng = ChaCha8Rng::seed_from_u64(37);
    let (mut reach_cases, mut collision_cases) = (0, 0);
    for case in 0..8 {
        let n = 2 + case % 3;
        let belief = crowded_far_belief(&mut rng, &scenario, n);
        let mut planner = SqpPlanner::robust(&scenario, n);
        let cost = planner.cost_mut();
        cost.prepare(&belief);
        let dim = cost.dim();
        let z: Vec<f64> = (0..dim).map(|_| rng.random_range(-0.3..0.3)).collect();
        cost.evaluate(&belief, &z).unwrap();
        let k_matrix = known_matrix(cost);
        // The reach term's Hessian.
        let mut reference = reach_hessian(cost, &belief, &z);
        reach_cases += usize::from(reference.amax() > 1e-3);
        // The collision term's Gauss–Newton part.
        let p0: Vec<Vector3<f64>> = (0..n).map(|i| belief.mean.fixed_rows::<3>(3 * i).into_owned()).collect();
        let position = |z: &[f64], i: usize, k: usize| {
            (0..k).fold(p0[i], |p, l| {
                let o = 3 * ((l / b) * n + i);
                p + Vector3::new(z[o], z[o + 1], z[o + 2]) * dt
            })
        };
        for k in 1..=h {
            for i in 0..n {
                for j in i + 1..n {
                    let e = |z: &[f64]| d_max - (position(z, j, k) - position(z, i, k)).norm_squared();
                    if e(&z) <= 0.0 {
                        continue;
                    }
                    collision_cases += 1;
                    let grad = nalgebra::DVector::from_fn(dim, |c, _| {
                        let (mut zp, mut zm) = (z.clone(), z.clone());
                        zp[c] += 1e-6;
                        zm[c] -= 1e-6;
                        (e(&zp) - e(&zm)) / 2e-6
                    });
                    reference += &grad * grad.transpose() * (2.0 * beta / d_max);
                }
            }
        }
        let scale = reference.amax();
        assert!((&k_matrix - &reference).amax() <= 1e-5 * scale, "case {case}: {}", (&k_matrix - &reference).amax());
    }
    // Not vacuous: both parts were present.
    assert!(reach_cases >= 6, "reach active in {reach_cases} of 8 cases");
    assert!(collision_cases >= 8, "{collision_cases} colliding pair-steps");
}

#[test]
fn probit_slope_approximates_the_expected_sigmoid() {
    // E[σ(s·x)] for x ~ N(m, v) by Simpson's rule on ±8 standard deviations, against the
    // sigmoid at the probit slope: MacKay's approximation is accurate to ≈ 0.02.
    use occtrack_core::geometry::smooth_availability;
    use occtrack_planning::cost::probit_slope;
    let s = 20.0;
    let mut worst: f64 = 0.0;
    for &sd in &[0.005, 0.02, 0.05, 0.1, 0.3] {
        for k in -20..=20 {
            let m = k as f64 * 0.02;
            let steps = 4000;
            let h = 16.0 * sd / steps as f64;
            let mut acc = 0.0;
            for i in 0..=steps {
                let x = -8.0 * sd + i as f64 * h;
                let w = if i == 0 || i == steps {
                    1.0
                } else if i % 2 == 1 {
                    4.0
                } else {
                    2.0
                };
                let pdf = (-0.5 * (x / sd).powi(2)).exp() / (sd * (2.0 * std::f64::consts::PI).sqrt());
                acc += w * pdf * smooth_availability(m + x, s);
            }
            let exact = acc * h / 3.0;
            let approx = smooth_availability(m, probit_slope(s, sd * sd));
            worst = worst.max((exact - approx).abs());
        }
    }
    assert!(worst < 0.02, "largest error {worst}");
    // No uncertainty: the slope is unchanged.
    assert_eq!(probit_slope(s, 0.0), s);
}

#[test]
fn the_scale_free_cost_makes_the_plan_independent_of_the_noise_scale() {
    // Scaling every noise and initial standard deviation by c scales every covariance and the
    // reference trace by c²: the scale-free cost, hence the plan, is unchanged; with the raw
    // trace it is not (the guard).
    let base = Scenario::default();
    let c = 7.0;
    let scaled = |mut s: Scenario| {
        s.sensor.sigma0 *= c;
        s.quadrotor.sigma_v *= c;
        s.target.sigma_a *= c;
        s.target.position_std *= c;
        s.target.velocity_std *= c;
        s.team.position_std *= c;
        s
    };
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut raw_differs = false;
    for _ in 0..10 {
        let belief = random_belief(&mut rng, &base, 3);
        let mut big = belief.clone();
        big.cov *= c * c;
        for (s, raw) in [(base.clone(), false), (base.clone().as_published(), true)] {
            let a = SqpPlanner::new(&s, 3, OcclusionMode::Occluding).plan(&PlanRequest::new(&belief, 0));
            let b = SqpPlanner::new(&scaled(s), 3, OcclusionMode::Occluding).plan(&PlanRequest::new(&big, 0));
            let diff = a.sequence.iter().zip(&b.sequence).map(|(x, y)| (x - y).amax()).fold(0.0, f64::max);
            if raw {
                raw_differs |= diff > 1e-3;
            } else {
                assert!(diff < 1e-6, "scale-free plans differ by {diff}");
                assert!((a.report.cost - b.report.cost).abs() < 1e-9 * a.report.cost.abs());
            }
        }
    }
    assert!(raw_differs, "with the raw trace the noise scale must change the plan");
}

#[test]
fn per_variable_bounds_hold_and_fixed_variables_stay_put() {
    // `set_bounds` (a decentralized agent's rate bound on its own controls, the others fixed):
    // every planned control lies in its bounds, on beliefs where the unbounded plan leaves
    // them (a guard against a vacuous pass).
    let s = Scenario::default();
    let n = 3;
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let mut left = 0;
    for _ in 0..6 {
        let belief = random_belief(&mut rng, &s, n);
        let mut free = SqpPlanner::robust(&s, n);
        let unbounded = free.plan(&PlanRequest::new(&belief, 0));
        let mut bounded = SqpPlanner::robust(&s, n);
        let d = bounded.decision();
        let (b, dim) = (d.block_steps(), d.dim());
        let bounds: Vec<(f64, f64)> = (0..dim)
            .map(|i| match (i / 3) % n {
                0 => (-0.1 - 0.1 * (i / (3 * n)) as f64, 0.2),
                1 => (0.35, 0.35),
                _ => (f64::NEG_INFINITY, f64::INFINITY),
            })
            .collect();
        bounded.set_bounds(Some(&bounds));
        let plan = bounded.plan(&PlanRequest::new(&belief, 0));
        for (k, u) in plan.sequence.iter().enumerate() {
            let (block, quad) = (k / n / b, k % n);
            for a in 0..3 {
                let (lo, hi) = bounds[(block * n + quad) * 3 + a];
                let (lo, hi) = (lo.max(-s.quadrotor.u_max), hi.min(s.quadrotor.u_max));
                assert!(u[a] >= lo - 1e-12 && u[a] <= hi + 1e-12, "step {k} quad {quad}: {} not in [{lo}, {hi}]", u[a]);
                let v = unbounded.sequence[k][a];
                left += usize::from(v < lo - 1e-6 || v > hi + 1e-6);
            }
        }
    }
    assert!(left > 10, "the bounds bind: {left}");
}

/// K = V Vᵀ of the cost's known curvature at its last evaluation.
fn known_matrix(cost: &HorizonCost) -> nalgebra::DMatrix<f64> {
    let dim = cost.dim();
    let mut known = occtrack_planning::hessian::LowRank::new(dim);
    cost.known_curvature(&mut known);
    let v = nalgebra::DMatrix::from_fn(dim, known.rank(), |i, j| known.column(j)[i]);
    &v * v.transpose()
}

/// The Hessian of the reach term's value at z by second central differences (piecewise
/// quadratic, so exact away from its kinks).
fn reach_hessian(cost: &mut HorizonCost, belief: &Belief, z: &[f64]) -> nalgebra::DMatrix<f64> {
    let dim = cost.dim();
    let eps = 1e-4;
    let mut reach = |z: &[f64]| {
        cost.evaluate(belief, z).unwrap();
        cost.reach_value()
    };
    let mut reference = nalgebra::DMatrix::zeros(dim, dim);
    for i in 0..dim {
        for j in 0..dim {
            let at = |si: f64, sj: f64| {
                let mut w = z.to_vec();
                w[i] += si * eps;
                w[j] += sj * eps;
                w
            };
            reference[(i, j)] = (reach(&at(1.0, 1.0)) - reach(&at(1.0, -1.0)) - reach(&at(-1.0, 1.0))
                + reach(&at(-1.0, -1.0)))
                / (4.0 * eps * eps);
        }
    }
    reference
}

/// A random anchor region of the default scenario's fixed camera, its depth range random too.
fn random_anchor(rng: &mut ChaCha8Rng, scenario: &Scenario) -> occtrack_planning::cost::AnchorRegion {
    let mut s = scenario.clone();
    s.robust.anchor_depth = rng.random_range(0.5..3.0);
    occtrack_planning::cost::AnchorRegion::from_scenario(&s, Vector3::from(s.cameras[0].position))
}

#[test]
fn the_anchor_cost_has_exact_gradients_and_vanishes_inside_its_region() {
    // MODEL.md §11.6 item 8: A against central differences (piecewise quadratic, so exact to
    // round-off away from the edges), at positions inside, beside, above and below the region.
    use occtrack_planning::cost::anchor_cost;
    let scenario = Scenario::default();
    let mut rng = ChaCha8Rng::seed_from_u64(43);
    let (mut active, mut inside) = (0, 0);
    for case in 0..200 {
        let region = random_anchor(&mut rng, &scenario);
        let p = Vector3::new(rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0), rng.random_range(0.3..4.5));
        let mut g = Vector3::zeros();
        let a = anchor_cost(&p, &region, Some((&mut g, 1.0)));
        let h = 1e-6;
        for axis in 0..3 {
            let (mut up, mut down) = (p, p);
            up[axis] += h;
            down[axis] -= h;
            let fd = (anchor_cost(&up, &region, None) - anchor_cost(&down, &region, None)) / (2.0 * h);
            assert!((g[axis] - fd).abs() <= 1e-6 * (1.0 + fd.abs()), "case {case}, axis {axis}: {} vs {fd}", g[axis]);
        }
        if a > 1e-6 {
            active += 1;
        } else {
            inside += 1;
            assert_eq!(g, Vector3::zeros(), "case {case}: zero inside, with a zero gradient");
        }
    }
    // Not vacuous: both inside and outside cases.
    assert!(active >= 100 && inside >= 3, "{active} outside, {inside} inside");
    // A point inside by construction: under the camera, at the middle of the depth range.
    let region = random_anchor(&mut rng, &scenario);
    let c = region.camera;
    let mid = Vector3::new(c.x, c.y, c.z - 0.5 * (region.depth_lo + region.depth_hi));
    assert_eq!(anchor_cost(&mid, &region, None), 0.0);
    // Straight below the deepest depth by 0.5 m: only the depth term, 0.5².
    let below = Vector3::new(c.x, c.y, c.z - region.depth_hi - 0.5);
    assert!((anchor_cost(&below, &region, None) - 0.25).abs() < 1e-12);
}

/// The initial belief of `n` quadrotors at random places (the target at the origin).
fn random_team(rng: &mut ChaCha8Rng, scenario: &Scenario, n: usize) -> Belief {
    let quads: Vec<Vector3<f64>> = (0..n)
        .map(|_| Vector3::new(rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0), rng.random_range(0.3..2.9)))
        .collect();
    Belief::initial(scenario, &quads, Vector2::zeros(), Vector2::zeros())
}

/// K = V Vᵀ of `cost`'s known curvature at z against second central differences of its reach
/// (and anchor) value; returns the largest entry of the reference.
fn assert_known_curvature_is_the_reach_hessian(cost: &mut HorizonCost, belief: &Belief, z: &[f64], what: &str) -> f64 {
    cost.evaluate(belief, z).unwrap();
    let k_matrix = known_matrix(cost);
    let reference = reach_hessian(cost, belief, z);
    let err = (&k_matrix - &reference).amax();
    assert!(err <= 1e-4 * (1.0 + reference.amax()), "{what}: |K − ∇²| = {err} of {}", reference.amax());
    reference.amax()
}

#[test]
fn the_curvature_of_the_anchor_term_is_its_hessian() {
    // K = V Vᵀ of the reach and anchor terms (the collision term off: β = 0) against second
    // central differences of their value, with one quadrotor drawn to a random region.
    let mut scenario = Scenario::default();
    scenario.planner.beta = 0.0;
    let mut rng = ChaCha8Rng::seed_from_u64(47);
    let mut active = 0;
    for case in 0..6 {
        let n = 1 + case % 3;
        let belief = random_team(&mut rng, &scenario, n);
        let mut planner = SqpPlanner::robust(&scenario, n);
        let cost = planner.cost_mut();
        cost.prepare(&belief);
        let region = random_anchor(&mut rng, &scenario);
        cost.set_anchor(Some((case % n, region)));
        let z: Vec<f64> = (0..cost.dim()).map(|_| rng.random_range(-0.3..0.3)).collect();
        cost.evaluate(&belief, &z).unwrap();
        let with_anchor = cost.reach_value();
        cost.set_anchor(None);
        cost.evaluate(&belief, &z).unwrap();
        // Guard: the anchor adds to the value in this case.
        active += usize::from(with_anchor > cost.reach_value() + 1e-6);
        cost.set_anchor(Some((case % n, region)));
        assert_known_curvature_is_the_reach_hessian(cost, &belief, &z, &format!("case {case}"));
    }
    assert!(active >= 4, "the anchor term was active in only {active} cases");
}

#[test]
fn the_curvature_of_the_aimed_reach_term_is_its_hessian() {
    // `robust`'s search (MODEL.md §11.6 item 7) aims the reach term at rectangles: K = V Vᵀ
    // (the collision term off: β = 0) against second central differences of its value.
    use occtrack_planning::cost::Aim;
    let mut scenario = Scenario::default();
    scenario.planner.beta = 0.0;
    let mut rng = ChaCha8Rng::seed_from_u64(41);
    let mut active = 0;
    for case in 0..6 {
        let n = 1 + case % 3;
        let belief = random_team(&mut rng, &scenario, n);
        let aims: Vec<Aim> = (0..n)
            .map(|_| Aim {
                centre: Vector2::new(rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0)),
                half: Vector2::new(rng.random_range(0.0..1.5), rng.random_range(0.0..1.5)),
            })
            .collect();
        let mut planner = SqpPlanner::robust(&scenario, n);
        let cost = planner.cost_mut();
        cost.prepare(&belief);
        cost.set_aims(Some(&aims));
        assert_eq!(cost.aims(), &aims[..]);
        let z: Vec<f64> = (0..cost.dim()).map(|_| rng.random_range(-0.3..0.3)).collect();
        let largest = assert_known_curvature_is_the_reach_hessian(cost, &belief, &z, &format!("case {case}"));
        active += usize::from(largest > 1e-3);
    }
    assert!(active >= 4, "the reach term was active in only {active} cases");
}

#[test]
fn robust_cost_with_several_targets_has_exact_gradients() {
    // Two or three targets (constant velocity and Singer, spread ±1 m so that the quadrotors
    // aim at different ones): J sums their traces and miss probabilities, the reach term aims
    // each quadrotor at the target nearest to it (or, every third case, price the worst
    // target's traces by a smooth maximum); the analytic gradient against central
    // differences as above.
    use occtrack_core::model::{JointModel, TargetMotion};
    use occtrack_planning::cost::{CostOptions, CostWeights};
    let mut scenario = Scenario::default();
    scenario.robust.coverage_weight = 10.0;
    let mut rng = ChaCha8Rng::seed_from_u64(22);
    let (mut compared, mut skipped, mut covered, mut worst_cases) = (0, 0, 0, 0);
    for case in 0..24 {
        let n = 1 + case % 3;
        let cv = TargetMotion::ConstantVelocity { sigma_a: 1.0 };
        let singer = TargetMotion::Singer { sigma_a: 0.8, correlation_time: 1.5 };
        let motions = if case % 2 == 0 { vec![cv, singer] } else { vec![singer, cv, cv] };
        let model = JointModel::with_targets(&scenario, n, &motions);
        let layout = model.layout.clone();
        let mut mean = nalgebra::DVector::zeros(layout.dim());
        let mut var = nalgebra::DVector::from_element(layout.dim(), 1e-4);
        for i in 0..n {
            let p = Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-0.5..0.5), rng.random_range(0.5..3.0));
            mean.fixed_rows_mut::<3>(layout.quadrotor(i)).copy_from(&p);
        }
        for j in 0..layout.targets() {
            let t = layout.target(j);
            mean[t] = -1.0 + 2.0 * j as f64 / (layout.targets() - 1) as f64 + rng.random_range(-0.2..0.2);
            mean[t + 1] = rng.random_range(-0.3..0.3);
            mean[t + 2] = rng.random_range(-0.3..0.3);
            for a in 0..layout.target_dim(j) {
                var[t + a] = [2.5e-3, 1e-2, 0.25][a / 2];
            }
        }
        let l = nalgebra::DMatrix::from_fn(layout.dim(), layout.dim(), |_, _| rng.random_range(-0.02..0.02));
        let belief = Belief { mean, cov: nalgebra::DMatrix::from_diagonal(&var) + &l * l.transpose() };
        // Every third case prices the worst target (a smooth maximum, sharpened to T = 0.3).
        let mut sc = scenario.clone();
        if case % 3 == 2 {
            sc.planner.target_objective = occtrack_core::settings::TargetObjective::Worst;
            sc.planner.worst_temperature = 0.3;
        }
        let build = |sc: &Scenario| {
            let mut cost = HorizonCost::with_model(
                sc,
                model.clone(),
                1 + case % 2,
                CostWeights::robust(sc),
                CostOptions::robust(sc),
            );
            cost.set_prune_delta(0.0);
            cost.prepare(&belief);
            cost
        };
        let mut cost = build(&sc);
        let z: Vec<f64> = (0..cost.dim()).map(|_| rng.random_range(-1.0..1.0)).collect();
        if case % 3 == 2 {
            // m·mean S ≤ J_tr ≤ m·max S: against the sum (the same J but for the trace term),
            // the worst-target cost is larger and by at most m·max S − Σ S.
            let worst = cost.evaluate(&belief, &z).unwrap();
            let mut sum_cost = build(&scenario);
            let sum = sum_cost.evaluate(&belief, &z).unwrap();
            let (m, w) = (motions.len(), sum_cost.weights().alpha * sum_cost.weights().trace_scale);
            let per_target: Vec<f64> =
                (0..m).map(|j| sum_cost.traces().iter().skip(j).step_by(m).sum::<f64>() * w).collect();
            let top = per_target.iter().copied().fold(0.0, f64::max);
            let spread = m as f64 * top - per_target.iter().sum::<f64>();
            assert!(worst >= sum - 1e-9 * sum.abs(), "case {case}: worst {worst} < sum {sum}");
            assert!(worst <= sum + spread + 1e-9 * sum.abs(), "case {case}: worst {worst}, sum {sum} + {spread}");
            worst_cases += usize::from(worst > sum + 1e-6 * sum.abs());
        }
        let (c, k) =
            check_gradient(&mut cost, &belief, &z, 1e-5, &format!("case {case} (n {n}, {} targets)", motions.len()));
        compared += c;
        skipped += k;
        let m = motions.len();
        assert_eq!(cost.traces().len(), (cost.lookahead() + 1) * m);
        covered += usize::from(cost.miss_probabilities()[m..].iter().any(|&p| p < 0.999));
    }
    assert!(compared >= 9 * skipped, "compared {compared}, skipped {skipped}");
    assert!(covered >= 8, "coverage active in only {covered} cases");
    assert!(worst_cases >= 4, "the smooth maximum must differ from the sum ({worst_cases} cases)");
}

#[test]
fn robust_cost_of_lagging_robots_has_exact_gradients() {
    // The first-order velocity response with a one-step latency (MODEL.md §2.1): the cost sees
    // the velocities the commands make the quadrotors fly, from a random actuator state
    // (velocities and the queued command), and its gradient (the actuator's chain rule after the
    // adjoint) against central differences, as above. Commands up to the box, so that the
    // acceleration bound clips some of the steps.
    use occtrack_core::model::Actuation;
    use occtrack_core::settings::QuadrotorDynamics;
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    let (mut compared, mut skipped, mut clipped) = (0, 0, 0);
    for case in 0..30 {
        let n = 1 + case % 3;
        let mut s = Scenario::default();
        s.quadrotor.dynamics = QuadrotorDynamics::FirstOrder;
        s.quadrotor.latency_steps = case % 2;
        s.planner.horizon = 2;
        let act = Actuation::from_scenario(&s);
        let belief = random_belief(&mut rng, &s, n);
        let mut state = act.at_rest(n);
        let mut r3 = |x: f64| Vector3::new(rng.random_range(-x..x), rng.random_range(-x..x), rng.random_range(-x..x));
        state.velocity = (0..n).map(|_| r3(0.8)).collect();
        for q in state.queue.iter_mut() {
            *q = (0..n).map(|_| r3(1.0)).collect();
        }
        let mut planner = SqpPlanner::robust(&s, n);
        let cost = planner.cost_mut();
        cost.set_prune_delta(0.0);
        cost.set_actuator(Some(&state));
        cost.prepare(&belief);
        let z: Vec<f64> = (0..cost.dim()).map(|_| rng.random_range(-1.0..1.0)).collect();
        let (c, k) = check_gradient(cost, &belief, &z, 1e-5, &format!("case {case} (n {n})"));
        compared += c;
        skipped += k;
        // Some first steps clipped by a_max (the commands are far from the velocities).
        let first: Vec<Vector3<f64>> = (0..n).map(|i| Vector3::new(z[3 * i], z[3 * i + 1], z[3 * i + 2])).collect();
        clipped += (0..n)
            .filter(|&i| state.queue.is_empty() && ((first[i] - state.velocity[i]) * act.alpha).norm() > act.reach)
            .count();
    }
    assert!(compared >= 9 * skipped, "compared {compared}, skipped {skipped}");
    assert!(clipped >= 5, "the acceleration bound clipped only {clipped} first steps");
}

#[test]
fn lagging_robots_cost_ignores_commands_past_the_horizon() {
    // With a latency of one step and horizon 2 (block_steps 1), the plan's second command acts
    // past the horizon: J does not depend on it at all (the effort is the flown velocities').
    // Guard: the same change moves J in the paper's model.
    use occtrack_core::settings::QuadrotorDynamics;
    let mut s = Scenario::default();
    s.robust.block_steps = 1;
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let belief = random_belief(&mut rng, &s, 2);
    let z: Vec<f64> = (0..12).map(|_| rng.random_range(-0.5..0.5)).collect();
    let mut later = z.clone();
    later[6] += 0.3; // quadrotor 0's command of step 1, x
    let mut paper = SqpPlanner::robust(&s, 2);
    let cost = paper.cost_mut();
    cost.prepare(&belief);
    let moved = cost.evaluate(&belief, &later).unwrap() - cost.evaluate(&belief, &z).unwrap();
    assert!(moved.abs() > 1e-6, "the paper's model sees the second command");
    s.quadrotor.dynamics = QuadrotorDynamics::FirstOrder;
    s.quadrotor.latency_steps = 1;
    let mut lagging = SqpPlanner::robust(&s, 2);
    let cost = lagging.cost_mut();
    cost.prepare(&belief);
    assert_eq!(cost.evaluate(&belief, &later).unwrap(), cost.evaluate(&belief, &z).unwrap());
}

#[test]
fn the_curvature_of_lagging_robots_is_the_reach_hessian() {
    // Robots that lag (MODEL.md §2.1), with and without latency: away from the acceleration
    // bound the first-order response is linear in the commands, so the reach and anchor terms'
    // Gauss–Newton columns mapped by the actuator's chain rule are their exact Hessian (second
    // central differences), as in the paper's model. Commands within ±0.3 m/s of a team at rest:
    // α·‖c − v‖ ≤ 0.15 m/s < a_max·Δt = 0.2 m/s, never clipped. Guard: the paper's model's
    // columns are not this Hessian.
    let mut scenario = Scenario::default();
    scenario.planner.beta = 0.0;
    scenario.quadrotor.dynamics = occtrack_core::settings::QuadrotorDynamics::FirstOrder;
    let mut rng = ChaCha8Rng::seed_from_u64(53);
    let mut largest: f64 = 0.0;
    for case in 0..6 {
        let mut s = scenario.clone();
        s.quadrotor.latency_steps = case % 2;
        let n = 1 + case % 3;
        let belief = random_team(&mut rng, &s, n);
        let mut planner = SqpPlanner::robust(&s, n);
        let cost = planner.cost_mut();
        cost.prepare(&belief);
        if case % 3 == 0 {
            cost.set_anchor(Some((case % n, random_anchor(&mut rng, &s))));
        }
        let z: Vec<f64> = (0..cost.dim()).map(|_| rng.random_range(-0.3..0.3)).collect();
        largest = largest.max(assert_known_curvature_is_the_reach_hessian(cost, &belief, &z, &format!("case {case}")));
        // The paper's columns on the same belief and commands differ (by the factor α at least).
        if case == 0 {
            let mut paper = SqpPlanner::robust(&Scenario { quadrotor: Scenario::default().quadrotor, ..s.clone() }, n);
            let pc = paper.cost_mut();
            pc.prepare(&belief);
            pc.evaluate(&belief, &z).unwrap();
            cost.evaluate(&belief, &z).unwrap();
            let (kp, kl) = (known_matrix(pc), known_matrix(cost));
            assert!((&kp - &kl).amax() > 1e-3 * kl.amax().max(1e-9), "the lagging columns are the paper's");
        }
    }
    assert!(largest > 1e-3, "the reach term was never active");
}
