//! Every analytic derivative of the model against central finite differences (proptest with a
//! fixed seed): dynamics A, B, V; measurement H; dR/dd; dδ/dsd; and the adjoint of the
//! planner's belief propagation.

use nalgebra::{DMatrix, DVector, Vector2, Vector3};
use occtrack_core::Scenario;
use occtrack_core::estimation::{AdjointForm, Belief, BeliefPropagator, PropagationOptions, UpdateForm};
use occtrack_core::geometry::{OcclusionMode, Visibility, smooth_availability, smooth_availability_derivative};
use occtrack_core::model::{Dynamics, JointModel, MeasurementModel, NoiseModel, TargetMotion, all_pairs};
use occtrack_core::settings::{MotionKind, SensorKind};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};

fn config(cases: u32) -> Config {
    Config { cases, rng_seed: RngSeed::Fixed(20161009), failure_persistence: None, ..Config::default() }
}

/// The target configurations the dynamics tests run on: the paper's one constant-velocity
/// target, one Singer target, and mixed teams of targets.
const TARGET_SETS: usize = 4;

fn dynamics(n: usize, config: usize) -> Dynamics {
    let cv = TargetMotion::ConstantVelocity { sigma_a: 0.8 };
    let singer = TargetMotion::Singer { sigma_a: 1.3, correlation_time: 0.7 };
    let targets: &[TargetMotion] = match config {
        0 => &[cv],
        1 => &[singer],
        2 => &[cv, singer],
        _ => &[singer, cv, cv],
    };
    Dynamics::new(n, 0.1, 0.05, targets)
}

/// Central-difference Jacobian of `f` at `x`.
fn fd_jacobian(f: impl Fn(&DVector<f64>) -> DVector<f64>, x: &DVector<f64>, h: f64) -> DMatrix<f64> {
    let m = f(x).len();
    let mut j = DMatrix::zeros(m, x.len());
    for c in 0..x.len() {
        let mut xp = x.clone();
        let mut xm = x.clone();
        xp[c] += h;
        xm[c] -= h;
        j.set_column(c, &((f(&xp) - f(&xm)) / (2.0 * h)));
    }
    j
}

fn vec_strategy(len: usize, range: f64) -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(-range..range, len)
}

fn controls_of(v: &[f64]) -> Vec<Vector3<f64>> {
    v.chunks(3).map(|c| Vector3::new(c[0], c[1], c[2])).collect()
}

proptest! {
    #![proptest_config(config(64))]

    #[test]
    fn dynamics_jacobians(n in 0usize..5, config in 0usize..TARGET_SETS, seed in vec_strategy(64, 2.0)) {
        let dyn_ = dynamics(n, config);
        let dim = dyn_.layout().dim();
        let x = DVector::from_iterator(dim, seed.iter().copied().cycle().take(dim));
        let u: Vec<f64> = seed.iter().rev().copied().cycle().take(3 * n).collect();
        let w = DVector::from_iterator(dyn_.noise_dim(), seed.iter().skip(5).copied().cycle().take(dyn_.noise_dim()));
        let a = fd_jacobian(|x| dyn_.step(x, &controls_of(&u), Some(&w)), &x, 1e-6);
        prop_assert!((a - dyn_.state_jacobian()).amax() < 1e-8);
        let b = fd_jacobian(
            |uu| dyn_.step(&x, &controls_of(uu.as_slice()), Some(&w)),
            &DVector::from_vec(u.clone()),
            1e-6,
        );
        prop_assert!((b - dyn_.control_jacobian()).amax() < 1e-8);
        let v = fd_jacobian(|ww| dyn_.step(&x, &controls_of(&u), Some(ww)), &w, 1e-6);
        prop_assert!((v - dyn_.noise_jacobian()).amax() < 1e-8);
    }

    #[test]
    fn structured_covariance_products_equal_dense_ones(
        n in 0usize..5,
        config in 0usize..TARGET_SETS,
        seed in vec_strategy(900, 1.0),
    ) {
        let dyn_ = dynamics(n, config);
        let dim = dyn_.layout().dim();
        let l = DMatrix::from_iterator(dim, dim, seed.iter().copied().cycle().take(dim * dim));
        let s = &l * l.transpose();
        let a = dyn_.state_jacobian();
        let mut pred = s.clone();
        dyn_.predict_covariance_in_place(&mut pred);
        prop_assert!((pred - (&a * &s * a.transpose() + dyn_.process_noise())).amax() < 1e-12);
        let mut adj = s.clone();
        dyn_.adjoint_covariance_in_place(&mut adj);
        prop_assert!((adj - a.transpose() * &s * &a).amax() < 1e-12);
        let mut cols = l.columns(0, 3.min(dim)).into_owned();
        dyn_.adjoint_columns_in_place(&mut cols);
        prop_assert!((cols - a.transpose() * l.columns(0, 3.min(dim))).amax() < 1e-12);
    }

    #[test]
    fn measurement_jacobians(n in 1usize..5, config in 0usize..TARGET_SETS, seed in vec_strategy(64, 3.0)) {
        let dyn_ = dynamics(n, config);
        let layout = dyn_.layout().clone();
        let mm = MeasurementModel::new(layout.clone(), vec![Vector3::new(0.0, 0.0, -0.5)], NoiseModel { sigma0: 0.02, k: 5.0 });
        let dim = layout.dim();
        let x = DVector::from_iterator(dim, seed.iter().copied().cycle().take(dim));
        for pair in all_pairs(1, n, layout.targets()) {
            let h = fd_jacobian(|x| DVector::from_column_slice(mm.predict(x, pair).as_slice()), &x, 1e-6);
            prop_assert!((h - mm.jacobian(pair).dense(dim)).amax() < 1e-8, "pair {}", pair);
        }
    }

    #[test]
    fn noise_and_availability_derivatives(d in 0.0f64..4.0, sd in -1.0f64..1.0, slope in 1.0f64..100.0) {
        let noise = NoiseModel { sigma0: 0.02, k: 5.0 };
        let h = 1e-6;
        let fd = (noise.variance(d + h) - noise.variance(d - h)) / (2.0 * h);
        prop_assert!((fd - noise.variance_derivative(d)).abs() <= 1e-6 * fd.abs().max(1e-6));
        let fd = (smooth_availability(sd + h, slope) - smooth_availability(sd - h, slope)) / (2.0 * h);
        let an = smooth_availability_derivative(sd, slope);
        // Round-off of the difference quotient: ε_machine·|δ|/h ≈ 2e-10.
        prop_assert!((fd - an).abs() <= 1e-6 * an.abs() + 1e-9, "fd {} an {}", fd, an);
    }
}

/// A random belief and control sequence around the paper's setup: the team near the axis
/// under the global camera, the target near the origin.
fn random_problem(seed: &[f64], n: usize, h: usize) -> (Scenario, Belief, Vec<Vector3<f64>>) {
    random_problem_with(seed, n, h, MotionKind::ConstantVelocity)
}

/// [`random_problem`] with the target's motion model `motion`.
fn random_problem_with(seed: &[f64], n: usize, h: usize, motion: MotionKind) -> (Scenario, Belief, Vec<Vector3<f64>>) {
    let mut scenario = Scenario::default();
    scenario.target.motion = motion;
    let mut it = seed.iter().copied().cycle();
    let mut next = move || it.next().unwrap();
    let quads: Vec<Vector3<f64>> = (0..n)
        .map(|i| Vector3::new(0.4 * next(), 0.4 * next(), 1.0 + 2.0 * i as f64 / n as f64 + 0.3 * next()))
        .collect();
    let mut belief =
        Belief::initial(&scenario, &quads, Vector2::new(0.2 * next(), 0.2 * next()), Vector2::new(0.3, 0.0));
    // Correlate the prior a little so every block of Λ matters.
    let dim = belief.cov.nrows();
    let l = DMatrix::from_fn(dim, dim, |_, _| 0.003 * next());
    belief.cov += &l * l.transpose();
    let controls = (0..n * h).map(|_| Vector3::new(next(), next(), next())).collect();
    (scenario, belief, controls)
}

/// Σ_k weights[k]·tr(C Σ_k) + quad_weights[k]·Σ_i tr(Σ_{p_i}(k)).
fn cost(prop: &mut BeliefPropagator, b: &Belief, u: &[Vector3<f64>], weights: &[f64], quad_weights: &[f64]) -> f64 {
    let target: f64 = prop.forward(&b.mean, &b.cov, u, false).unwrap().iter().zip(weights).map(|(t, w)| t * w).sum();
    target + prop.quad_traces().iter().zip(quad_weights).map(|(t, w)| t * w).sum::<f64>()
}

#[test]
fn belief_propagation_adjoint() {
    // 60 random problems (seeded), every control coordinate of each. Coordinates within a step
    // of a kink of the signed distance (a change of realising feature) are skipped: there the
    // central difference at ε and at ε/2 disagree. The test requires most to be compared.
    // Every other case also weighs the team's position variances (the `robust` planner's
    // localization term) and gives each pair its own sigmoid slope (its uncertainty-aware
    // availability); every seventh models the target with the Singer model.
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2016);
    let (mut compared, mut skipped, mut fractional, mut polygon) = (0usize, 0usize, 0usize, 0usize);
    for case in 0..60 {
        let seed: Vec<f64> = (0..200).map(|_| rng.random_range(-1.0..1.0)).collect();
        let n = 1 + case % 4;
        let h = 1 + case % 3;
        let mode = if case % 5 == 4 { OcclusionMode::IgnoreOcclusions } else { OcclusionMode::Occluding };
        let motion = if case % 7 == 3 { MotionKind::Singer } else { MotionKind::ConstantVelocity };
        let (scenario, belief, controls) = random_problem_with(&seed, n, h, motion);
        let model = JointModel::new(&scenario, n);
        // Every third case applies each step's measurements in information form; every other
        // case carries the adjoint in low-rank form.
        let update_form = if case % 3 == 2 { UpdateForm::Information } else { UpdateForm::Sequential };
        let adjoint = if case % 2 == 0 { AdjointForm::LowRank } else { AdjointForm::Dense };
        let options = PropagationOptions {
            prune_delta: 0.0,
            update_form,
            adjoint,
            ..PropagationOptions::from_scenario(&scenario, mode)
        };
        let mut prop = BeliefPropagator::new(model, Visibility::from_scenario(&scenario), options);
        let weights: Vec<f64> = (0..=h).map(|k| 1e6 * (1.0 + k as f64)).collect();
        let quad_weights: Vec<f64> =
            if case % 2 == 1 { (0..=h).map(|k| 3e5 * (2.0 + k as f64)).collect() } else { Vec::new() };
        if case % 2 == 1 {
            let slopes: Vec<f64> = (0..prop.pairs().len()).map(|_| rng.random_range(3.0..20.0)).collect();
            prop.set_pair_slopes(Some(&slopes));
        }
        prop.forward(&belief.mean, &belief.cov, &controls, true).unwrap();
        fractional += prop.stats().fractional;
        polygon += prop.stats().polygon_ops;
        let grad_p = prop.backward(&weights, &quad_weights, &[]).to_vec();
        let dt = scenario.world.dt;
        let c0 = cost(&mut prop, &belief, &controls, &weights, &quad_weights);
        let mut j = |u: &[Vector3<f64>]| cost(&mut prop, &belief, u, &weights, &quad_weights);
        let (c, k) = compare_control_gradient(&mut j, &controls, &grad_p, n, dt, c0, &format!("case {case}"));
        compared += c;
        skipped += k;
    }
    eprintln!("compared {compared}, skipped {skipped}, fractional updates {fractional}, polygon ops {polygon}");
    assert!(compared >= 9 * skipped, "compared {compared}, skipped {skipped}");
    // The availability's slope and the shadows must have been exercised.
    assert!(fractional >= 20 && polygon >= 5, "fractional {fractional}, polygon {polygon}");
}

/// The adjoint's control gradient against central differences of `cost`, coordinate by
/// coordinate: ∂J/∂u_i(j) = Δt Σ_{k > j} ∂J/∂p_i(k) from `grad` (entry k·n + i), for the
/// controls (h·n, step-major) of a cost of size `c0`. J is O(1e6): a step of 1e-4 keeps
/// round-off (1e-16·J/ε ≈ 1e-6) and truncation (O(ε²)) well below the tolerance. Coordinates
/// at a kink of the signed distance (the differences at ε and ε/2 disagree) are skipped.
/// Returns (compared, skipped).
fn compare_control_gradient(
    cost: &mut dyn FnMut(&[Vector3<f64>]) -> f64,
    controls: &[Vector3<f64>],
    grad: &[Vector3<f64>],
    n: usize,
    dt: f64,
    c0: f64,
    what: &str,
) -> (usize, usize) {
    let eps = 1e-4;
    let h = controls.len() / n;
    let (mut compared, mut skipped) = (0, 0);
    let mut central = |idx: usize, a: usize, e: f64| {
        let (mut up, mut um) = (controls.to_vec(), controls.to_vec());
        up[idx][a] += e;
        um[idx][a] -= e;
        (cost(&up) - cost(&um)) / (2.0 * e)
    };
    for j in 0..h {
        for i in 0..n {
            for a in 0..3 {
                let an: f64 = grad.iter().skip((j + 1) * n + i).step_by(n).map(|g| g[a]).sum::<f64>() * dt;
                let fd = central(j * n + i, a, eps);
                let fd_half = central(j * n + i, a, eps / 2.0);
                // Round-off of the quotient: the propagation is accurate to ~1e-13 relative,
                // i.e. 1e-13·|J|/ε absolute.
                let noise = 1e-13 * c0.abs() / eps;
                if (fd - fd_half).abs() > 1e-6 * fd.abs() + 4.0 * noise {
                    skipped += 1;
                    continue;
                }
                assert!(
                    (fd - an).abs() <= 1e-5 * fd.abs().max(an.abs()) + noise,
                    "{what}: u_{i}({j})[{a}]: adjoint {an}, finite difference {fd}"
                );
                compared += 1;
            }
        }
    }
    (compared, skipped)
}

/// Forward and backward with every weight of the robust planner's cost (trace, team
/// localization, coverage): traces, team traces, the position gradient and the statistics.
fn propagate_with_every_weight(
    scenario: &Scenario,
    belief: &Belief,
    controls: &[Vector3<f64>],
    options: PropagationOptions,
) -> (Vec<f64>, Vec<f64>, Vec<Vector3<f64>>, occtrack_core::estimation::PropagationStats) {
    let n = (belief.mean.len() - 4) / 3;
    let h = controls.len() / n;
    let mut prop = BeliefPropagator::new(JointModel::new(scenario, n), Visibility::from_scenario(scenario), options);
    let traces = prop.forward(&belief.mean, &belief.cov, controls, true).unwrap().to_vec();
    let weights: Vec<f64> = (0..=h).map(|k| 1e6 * (1.0 + k as f64)).collect();
    let quad: Vec<f64> = (0..=h).map(|_| 3e5).collect();
    let miss: Vec<f64> = (0..=h).map(|k| if k == 0 { 0.0 } else { 50.0 }).collect();
    let grad = prop.backward(&weights, &quad, &miss).to_vec();
    (traces, prop.quad_traces().to_vec(), grad, prop.stats())
}

#[test]
fn information_form_equals_sequential_updates() {
    // The two update forms compute the same Σ' (MODEL.md §13): traces, miss probabilities and
    // every position gradient agree to round-off on random problems of 1 to 8 quadrotors.
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let mut updates = 0;
    for case in 0..40 {
        let seed: Vec<f64> = (0..200).map(|_| rng.random_range(-1.0..1.0)).collect();
        let (n, h) = (1 + case % 8, 1 + case % 3);
        let (scenario, belief, controls) = random_problem(&seed, n, h);
        let run = |form: UpdateForm| {
            let options = PropagationOptions {
                update_form: form,
                ..PropagationOptions::from_scenario(&scenario, OcclusionMode::Occluding)
            };
            propagate_with_every_weight(&scenario, &belief, &controls, options)
        };
        let (ts, qs, gs, st) = run(UpdateForm::Sequential);
        let (ti, qi, gi, _) = run(UpdateForm::Information);
        updates += st.updates;
        let close = |a: f64, b: f64, scale: f64| (a - b).abs() <= 1e-9 * scale;
        let tscale = ts.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for (a, b) in ts.iter().zip(&ti).chain(qs.iter().zip(&qi)) {
            assert!(close(*a, *b, tscale.max(1e-12)), "case {case}: trace {a} vs {b}");
        }
        let gscale = gs.iter().fold(0.0f64, |m, v| m.max(v.amax()));
        for (k, (a, b)) in gs.iter().zip(&gi).enumerate() {
            assert!((a - b).amax() <= 1e-7 * gscale.max(1e-9), "case {case}, entry {k}: gradient {a} vs {b}");
        }
    }
    assert!(updates > 200, "the problems must apply updates ({updates})");
}

#[test]
fn low_rank_adjoint_equals_the_dense_one() {
    // Λ = L diag(s) Lᵀ (MODEL.md §13.6) gives the gradient of the dense adjoint to round-off,
    // for both update forms, with and without the team-localization weight, on random problems
    // of 1 to 12 quadrotors (so both the sequential and the information steps of Auto occur).
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(13);
    let (mut updates, mut info_steps) = (0, 0);
    for case in 0..36 {
        let seed: Vec<f64> = (0..400).map(|_| rng.random_range(-1.0..1.0)).collect();
        let (n, h) = (1 + case % 12, 1 + case % 3);
        let (scenario, belief, controls) = random_problem(&seed, n, h);
        let update_form = [UpdateForm::Sequential, UpdateForm::Information, UpdateForm::Auto][case % 3];
        let every_weight = case % 2 == 0;
        let run = |adjoint: AdjointForm| {
            let options = PropagationOptions {
                update_form,
                adjoint,
                ..PropagationOptions::from_scenario(&scenario, OcclusionMode::Occluding)
            };
            if every_weight {
                propagate_with_every_weight(&scenario, &belief, &controls, options)
            } else {
                let mut prop =
                    BeliefPropagator::new(JointModel::new(&scenario, n), Visibility::from_scenario(&scenario), options);
                let traces = prop.forward(&belief.mean, &belief.cov, &controls, true).unwrap().to_vec();
                let weights: Vec<f64> = (0..=h).map(|k| 1e6 * (1.0 + k as f64)).collect();
                let miss: Vec<f64> = (0..=h).map(|k| if k == 0 { 0.0 } else { 50.0 }).collect();
                let grad = prop.backward(&weights, &[], &miss).to_vec();
                (traces, prop.quad_traces().to_vec(), grad, prop.stats())
            }
        };
        let (_, _, dense, st) = run(AdjointForm::Dense);
        let (_, _, low, _) = run(AdjointForm::LowRank);
        updates += st.updates;
        if update_form != UpdateForm::Sequential && st.updates > 0 {
            info_steps += 1;
        }
        let scale = dense.iter().fold(0.0f64, |m, v| m.max(v.amax()));
        assert!(scale > 0.0 || st.updates == 0, "case {case}: a zero gradient with updates");
        for (k, (a, b)) in dense.iter().zip(&low).enumerate() {
            assert!((a - b).amax() <= 1e-9 * scale.max(1e-12), "case {case}, entry {k}: dense {a} vs low rank {b}");
        }
    }
    assert!(updates > 300 && info_steps >= 10, "the problems must apply updates ({updates}, {info_steps})");
}

#[test]
fn adjoint_of_a_scene_with_shadows_is_exercised() {
    // The proptest above must not pass vacuously: with the team stacked on the axis, shadows
    // enter the horizon, the propagation applies updates, and the gradient is non-zero.
    let seed: Vec<f64> = (0..200).map(|i| ((i * 37 % 101) as f64 / 50.0) - 1.0).collect();
    let (scenario, belief, controls) = random_problem(&seed, 3, 2);
    let model = JointModel::new(&scenario, 3);
    let options = PropagationOptions {
        prune_delta: 0.0,
        ..PropagationOptions::from_scenario(&scenario, OcclusionMode::Occluding)
    };
    let mut prop = BeliefPropagator::new(model, Visibility::from_scenario(&scenario), options);
    prop.forward(&belief.mean, &belief.cov, &controls, true).unwrap();
    assert!(prop.stats().updates > 0);
    let g = prop.backward(&[0.0, 1e6, 1e6], &[], &[]);
    assert!(g.iter().any(|v| v.norm() > 0.0));
}

#[test]
fn threads_do_not_change_the_propagation() {
    // The signed distances of a large team computed on 1, 2 and 3 threads (MODEL.md §13.5):
    // traces, statistics and gradients are identical bit for bit, with the parallel path
    // really taken (more queries than PARALLEL_MIN_QUERIES).
    use occtrack_core::estimation::propagation::PARALLEL_MIN_QUERIES;
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(31);
    for (n, h) in [(16, 2), (24, 3)] {
        let seed: Vec<f64> = (0..400).map(|_| rng.random_range(-1.0..1.0)).collect();
        let (scenario, belief, controls) = random_problem(&seed, n, h);
        let run = |threads: usize| {
            let options = PropagationOptions {
                threads,
                ..PropagationOptions::from_scenario(&scenario, OcclusionMode::Occluding)
            };
            propagate_with_every_weight(&scenario, &belief, &controls, options)
        };
        let one = run(1);
        assert!(one.3.pairs >= PARALLEL_MIN_QUERIES && one.3.updates > 50, "{:?}", one.3);
        for threads in [2, 3] {
            let other = run(threads);
            assert_eq!(one.0, other.0, "n {n}, {threads} threads: traces");
            assert_eq!(one.1, other.1, "n {n}, {threads} threads: team traces");
            assert_eq!(one.2, other.2, "n {n}, {threads} threads: gradient");
            assert_eq!(one.3, other.3, "n {n}, {threads} threads: statistics");
        }
    }
}

/// A random problem with one target block per entry of `motions` (positions near the origin,
/// small velocities, a correlated prior), `n` quadrotors under the global camera and `h` steps of
/// controls.
fn random_multi_target_problem(
    seed: &[f64],
    n: usize,
    h: usize,
    motions: &[TargetMotion],
) -> (Scenario, JointModel, Belief, Vec<Vector3<f64>>) {
    let scenario = Scenario::default();
    let model = JointModel::with_targets(&scenario, n, motions);
    let layout = &model.layout;
    let mut it = seed.iter().copied().cycle();
    let mut next = move || it.next().unwrap();
    let dim = layout.dim();
    let mut mean = DVector::zeros(dim);
    let mut var = DVector::from_element(dim, 1e-4);
    for i in 0..n {
        let p = Vector3::new(0.4 * next(), 0.4 * next(), 1.0 + 2.0 * i as f64 / n as f64 + 0.3 * next());
        mean.fixed_rows_mut::<3>(layout.quadrotor(i)).copy_from(&p);
    }
    for j in 0..layout.targets() {
        let t = layout.target(j);
        mean[t] = 0.3 * next();
        mean[t + 1] = 0.3 * next();
        mean[t + 2] = 0.2 * next();
        mean[t + 3] = 0.2 * next();
        for a in 0..layout.target_dim(j) {
            var[t + a] = [2.5e-3, 1e-2, 0.25][a / 2];
        }
    }
    let l = DMatrix::from_fn(dim, dim, |_, _| 0.003 * next());
    let cov = DMatrix::from_diagonal(&var) + &l * l.transpose();
    let controls = (0..n * h).map(|_| Vector3::new(next(), next(), next())).collect();
    (scenario, model, Belief { mean, cov }, controls)
}

/// The target sets of the several-target propagation tests.
fn target_set(case: usize) -> Vec<TargetMotion> {
    let cv = TargetMotion::ConstantVelocity { sigma_a: 1.0 };
    let singer = TargetMotion::Singer { sigma_a: 0.8, correlation_time: 1.5 };
    match case % 3 {
        0 => vec![cv, cv],
        1 => vec![cv, singer],
        _ => vec![singer, cv, cv],
    }
}

#[test]
fn belief_propagation_adjoint_with_several_targets() {
    // As `belief_propagation_adjoint`, with two or three targets (constant velocity and Singer),
    // a detection probability p_D < 1 in every third case, and every term: a trace weight per step and target, the team's position variances, and a
    // miss-probability weight per step and target.
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2017);
    let (mut compared, mut skipped, mut seen) = (0usize, 0usize, 0usize);
    for case in 0..30 {
        let seed: Vec<f64> = (0..300).map(|_| rng.random_range(-1.0..1.0)).collect();
        let (n, h) = (1 + case % 4, 1 + case % 3);
        let motions = target_set(case);
        let (scenario, model, belief, controls) = random_multi_target_problem(&seed, n, h, &motions);
        let m = motions.len();
        let options = PropagationOptions {
            prune_delta: 0.0,
            update_form: if case % 2 == 0 { UpdateForm::Information } else { UpdateForm::Sequential },
            adjoint: if case % 4 < 2 { AdjointForm::LowRank } else { AdjointForm::Dense },
            // Every third case with a detection probability below 1 (its availability p_D·δ).
            detection_probability: if case % 3 == 1 { 0.7 } else { 1.0 },
            ..PropagationOptions::from_scenario(&scenario, OcclusionMode::Occluding)
        };
        let mut prop = BeliefPropagator::new(model, Visibility::from_scenario(&scenario), options);
        let weights: Vec<f64> = (0..(h + 1) * m).map(|_| 1e6 * rng.random_range(0.5..2.0)).collect();
        let quad: Vec<f64> = (0..=h).map(|_| 3e5).collect();
        let miss: Vec<f64> =
            (0..(h + 1) * m).map(|e| if e < m { 0.0 } else { 5e3 * rng.random_range(0.5..2.0) }).collect();
        prop.forward(&belief.mean, &belief.cov, &controls, true).unwrap();
        // Some target must be seen partly for the miss term to have a gradient.
        seen += prop.miss_probabilities().iter().skip(m).filter(|&&p| p < 0.99).count();
        let grad = prop.backward(&weights, &quad, &miss).to_vec();
        let mut cost = |u: &[Vector3<f64>]| {
            let traces = prop.forward(&belief.mean, &belief.cov, u, false).unwrap().to_vec();
            assert_eq!(traces.len(), (h + 1) * m);
            let t: f64 = traces.iter().zip(&weights).map(|(t, w)| t * w).sum();
            let q: f64 = prop.quad_traces().iter().zip(&quad).map(|(t, w)| t * w).sum();
            let p: f64 = prop.miss_probabilities().iter().zip(&miss).map(|(t, w)| t * w).sum();
            t + q + p
        };
        let c0 = cost(&controls);
        let (c, k) = compare_control_gradient(
            &mut cost,
            &controls,
            &grad,
            n,
            scenario.world.dt,
            c0,
            &format!("case {case} ({m} targets)"),
        );
        compared += c;
        skipped += k;
    }
    eprintln!("compared {compared}, skipped {skipped}, partly seen target-steps {seen}");
    assert!(compared >= 9 * skipped && compared > 200, "compared {compared}, skipped {skipped}");
    assert!(seen >= 20, "the targets must be partly seen ({seen} target-steps)");
}

#[test]
fn detection_probability_scales_the_availability_of_targets_only() {
    // p_D multiplies a target pair's availability: the information weight (p_D δ)²/r, the
    // miss factor 1 − p_D δ. Against p_D = 1: no target's trace or miss probability
    // Π(1 − p_D δ) falls, and both grow for every target some camera may see.
    let seed: Vec<f64> = (0..300).map(|k| ((k * 37 % 101) as f64 / 50.0) - 1.0).collect();
    let motions = target_set(0);
    let (scenario, model, belief, controls) = random_multi_target_problem(&seed, 3, 2, &motions);
    let run = |p_d: f64| {
        let options = PropagationOptions {
            prune_delta: 0.0,
            detection_probability: p_d,
            ..PropagationOptions::from_scenario(&scenario, OcclusionMode::Occluding)
        };
        let mut prop = BeliefPropagator::new(model.clone(), Visibility::from_scenario(&scenario), options);
        let traces = prop.forward(&belief.mean, &belief.cov, &controls, false).unwrap().to_vec();
        (traces, prop.miss_probabilities().to_vec())
    };
    let (t1, miss1) = run(1.0);
    let (t6, miss6) = run(0.6);
    let m = motions.len();
    let mut seen = 0;
    for e in m..t1.len() {
        assert!(t6[e] >= t1[e], "entry {e}: {} < {}", t6[e], t1[e]);
        assert!(miss6[e] >= miss1[e], "entry {e}");
        if miss1[e] < 0.99 {
            seen += 1;
            assert!(t6[e] > t1[e] && miss6[e] > miss1[e], "entry {e}: a seen target must lose information");
        }
    }
    assert!(seen > 0, "some target must be seen");
}

#[test]
fn several_targets_update_forms_adjoint_forms_and_screening_agree() {
    // Information form = sequential, low rank = dense (to round-off), and screening changes no
    // bit, with two or three targets; the screened problems are large enough (8–9 quadrotors)
    // for screening to run, and it must drop pairs.
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(23);
    let (mut kept, mut total) = (0usize, 0usize);
    for case in 0..12 {
        let seed: Vec<f64> = (0..400).map(|_| rng.random_range(-1.0..1.0)).collect();
        let (n, h) = (8 + case % 2, 1 + case % 3);
        let motions = target_set(case);
        let (scenario, model, mut belief, controls) = random_multi_target_problem(&seed, n, h, &motions);
        // Spread the team over the workspace so that screening has pairs to drop.
        for i in 0..n {
            let o = model.layout.quadrotor(i);
            belief.mean[o] = 3.0 * seed[3 * i];
            belief.mean[o + 1] = 3.0 * seed[3 * i + 1];
            belief.mean[o + 2] = 2.0 + 1.7 * seed[3 * i + 2];
        }
        let controls: Vec<Vector3<f64>> = controls.iter().map(|u| u * scenario.quadrotor.u_max).collect();
        let m = motions.len();
        let weights: Vec<f64> = (0..(h + 1) * m).map(|e| 1e6 * (1.0 + e as f64)).collect();
        let quad: Vec<f64> = (0..=h).map(|_| 3e5).collect();
        let miss: Vec<f64> = (0..(h + 1) * m).map(|e| if e < m { 0.0 } else { 50.0 }).collect();
        let run = |update_form: UpdateForm, adjoint: AdjointForm, screen: bool| {
            let options = PropagationOptions {
                update_form,
                adjoint,
                ..PropagationOptions::from_scenario(&scenario, OcclusionMode::Occluding)
            };
            let mut prop = BeliefPropagator::new(model.clone(), Visibility::from_scenario(&scenario), options);
            let pairs = prop.pairs().len();
            let active = if screen { prop.screen(&belief.mean, h, scenario.quadrotor.u_max) } else { pairs };
            let traces = prop.forward(&belief.mean, &belief.cov, &controls, true).unwrap().to_vec();
            let p = prop.miss_probabilities().to_vec();
            let g = prop.backward(&weights, &quad, &miss).to_vec();
            (traces, p, g, active, pairs)
        };
        let (ts, ps, gs, _, _) = run(UpdateForm::Sequential, AdjointForm::Dense, false);
        for (form, adjoint) in
            [(UpdateForm::Information, AdjointForm::Dense), (UpdateForm::Sequential, AdjointForm::LowRank)]
        {
            let (t, p, g, _, _) = run(form, adjoint, false);
            let tscale = ts.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            assert!(t.iter().zip(&ts).all(|(a, b)| (a - b).abs() <= 1e-9 * tscale), "case {case}: traces");
            assert!(p.iter().zip(&ps).all(|(a, b)| (a - b).abs() <= 1e-12), "case {case}: miss");
            let gscale = gs.iter().fold(0.0f64, |a, v| a.max(v.amax()));
            assert!(g.iter().zip(&gs).all(|(a, b)| (a - b).amax() <= 1e-7 * gscale), "case {case}: gradient");
        }
        let (t, p, g, active, pairs) = run(UpdateForm::Sequential, AdjointForm::Dense, true);
        kept += active;
        total += pairs;
        assert!(t.iter().zip(&ts).all(|(a, b)| a.to_bits() == b.to_bits()), "case {case}: screened traces differ");
        assert!(p.iter().zip(&ps).all(|(a, b)| a.to_bits() == b.to_bits()), "case {case}: screened miss differs");
        assert!(g.iter().zip(&gs).all(|(a, b)| a == b), "case {case}: screened gradient differs");
    }
    eprintln!("screening kept {kept} of {total} pairs");
    assert!(kept * 10 < total * 9, "screening kept {kept} of {total} pairs");
}

/// [`random_problem`] with pixel cameras (`sensor.model`), the field of view normalised as a
/// settings file gets it.
fn pixel_problem(seed: &[f64], n: usize, h: usize, kind: SensorKind) -> (Scenario, Belief, Vec<Vector3<f64>>) {
    let (mut scenario, belief, controls) = random_problem(seed, n, h);
    scenario.sensor.focal_px = 400.0;
    scenario.sensor.pixel_sigma = 2.0;
    scenario.sensor.set_model(kind);
    (scenario, belief, controls)
}

#[test]
fn pixel_models_adjoint_matches_finite_differences_in_every_form() {
    // The planner's propagation with a general information block W = δ²·A(Δ) (MODEL.md §3.1,
    // §13): its gradient against central differences, for both pixel models, both update forms
    // and both adjoint forms, with the coverage term and the footprint-aware availability in
    // half of the cases.
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(31);
    let (mut compared, mut skipped, mut updates) = (0usize, 0usize, 0usize);
    for case in 0..32 {
        let seed: Vec<f64> = (0..200).map(|_| rng.random_range(-1.0..1.0)).collect();
        let (n, h) = (1 + case % 4, 1 + case % 3);
        let kind = if case % 2 == 0 { SensorKind::Pixel } else { SensorKind::PixelDepth };
        let (scenario, belief, controls) = pixel_problem(&seed, n, h, kind);
        let options = PropagationOptions {
            prune_delta: 0.0,
            update_form: if case % 4 < 2 { UpdateForm::Sequential } else { UpdateForm::Information },
            adjoint: if case % 8 < 4 { AdjointForm::Dense } else { AdjointForm::LowRank },
            footprint_steps: if case % 3 == 0 { h } else { 0 },
            ..PropagationOptions::from_scenario(&scenario, OcclusionMode::Occluding)
        };
        let mut prop =
            BeliefPropagator::new(JointModel::new(&scenario, n), Visibility::from_scenario(&scenario), options);
        let weights: Vec<f64> = (0..=h).map(|k| 1e6 * (1.0 + k as f64)).collect();
        let quad: Vec<f64> = if case % 2 == 1 { (0..=h).map(|_| 3e5).collect() } else { Vec::new() };
        let miss: Vec<f64> = (0..=h).map(|k| if k == 0 || case % 2 == 0 { 0.0 } else { 5e4 }).collect();
        prop.forward(&belief.mean, &belief.cov, &controls, true).unwrap();
        updates += prop.stats().updates;
        let grad = prop.backward(&weights, &quad, &miss).to_vec();
        let mut j = |u: &[Vector3<f64>]| {
            let c = cost(&mut prop, &belief, u, &weights, &quad);
            c + prop.miss_probabilities().iter().zip(&miss).map(|(p, w)| p * w).sum::<f64>()
        };
        let c0 = j(&controls);
        let (c, k) =
            compare_control_gradient(&mut j, &controls, &grad, n, scenario.world.dt, c0, &format!("case {case}"));
        compared += c;
        skipped += k;
    }
    eprintln!("pixel models: compared {compared}, skipped {skipped}, updates {updates}");
    assert!(updates > 100, "the problems must apply updates ({updates})");
    assert!(compared >= 9 * skipped && compared >= 300, "compared {compared}, skipped {skipped}");
}

#[test]
fn pixel_models_propagate_the_dense_information_update() {
    // One horizon step against an independent dense computation: Σ' = (Σ_pred⁻¹ + Σ_m Hᵀ W_m H)⁻¹
    // with H = J_π(Δ) H_pos and W_m = δ_m² R⁻¹ on the model's rows, J_π and R from the sensor
    // model's own functions (not from its information block). Both update forms.
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let mut checked = 0;
    for case in 0..12 {
        let seed: Vec<f64> = (0..200).map(|_| rng.random_range(-1.0..1.0)).collect();
        let n = 1 + case % 3;
        let kind = if case % 2 == 0 { SensorKind::Pixel } else { SensorKind::PixelDepth };
        let (scenario, belief, controls) = pixel_problem(&seed, n, 1, kind);
        let model = JointModel::new(&scenario, n);
        let dim = belief.cov.nrows();
        for form in [UpdateForm::Sequential, UpdateForm::Information] {
            let options = PropagationOptions {
                prune_delta: 0.0,
                update_form: form,
                ..PropagationOptions::from_scenario(&scenario, OcclusionMode::Occluding)
            };
            let mut prop = BeliefPropagator::new(model.clone(), Visibility::from_scenario(&scenario), options);
            let traces = prop.forward(&belief.mean, &belief.cov, &controls, false).unwrap().to_vec();
            if prop.stats().updates == 0 {
                continue;
            }
            // Every pair's δ at the predicted means, recomputed from the signed distance.
            let mean = &prop.means()[1];
            let mut cov = belief.cov.clone();
            model.dynamics.predict_covariance_in_place(&mut cov);
            let mut info = cov.clone().try_inverse().unwrap();
            let mut vis = Visibility::from_scenario(&scenario);
            let mm = &model.measurement;
            for &pair in prop.pairs() {
                let cam = mm.observer_position(mean, pair.observer);
                let obs = model.layout.entity_point(mean, pair.observed);
                let bodies: Vec<Vector3<f64>> = (0..n).map(|i| model.layout.quad_position(mean, i)).collect();
                let q = occtrack_core::geometry::Query {
                    camera: cam,
                    observed: obs,
                    bodies: &bodies,
                    skip: [
                        pair.observer_quadrotor().unwrap_or(occtrack_core::geometry::NO_OCCLUDER),
                        pair.observed_quadrotor().unwrap_or(occtrack_core::geometry::NO_OCCLUDER),
                    ],
                };
                let sd = vis.signed_distance(&q, OcclusionMode::Occluding, f64::INFINITY);
                let delta = occtrack_core::geometry::smooth_availability(sd.value, scenario.visibility.slope);
                let rel = obs - cam;
                let jpi = mm.sensor.jacobian(&rel);
                let r = mm.sensor.noise(&rel, &mm.noise);
                let hpos = mm.jacobian(pair).dense(dim);
                for a in 0..mm.sensor.dim() {
                    let row = jpi.row(a) * &hpos;
                    info += row.transpose() * &row * (delta * delta / r[(a, a)]);
                }
            }
            let expected = info.try_inverse().unwrap();
            let want = occtrack_core::estimation::target_trace(&expected, &model.layout, 0, options.target_block);
            let got = traces[1];
            assert!((want - got).abs() <= 1e-9 * want, "case {case} {form:?}: trace {got} vs dense {want}");
            checked += 1;
        }
    }
    assert!(checked >= 12, "checked {checked}");
}

/// `cov` with its entries between axes removed (MODEL.md §13.7): x, y and z of every
/// quadrotor, and a target block's local index mod 2, name an entry's axis.
fn decoupled(cov: &DMatrix<f64>, layout: &occtrack_core::model::StateLayout) -> DMatrix<f64> {
    let axis = |r: usize| {
        (0..layout.targets()).rev().find(|&j| layout.target(j) <= r).map_or(r % 3, |j| (r - layout.target(j)) % 2)
    };
    DMatrix::from_fn(cov.nrows(), cov.ncols(), |r, c| if axis(r) == axis(c) { cov[(r, c)] } else { 0.0 })
}

#[test]
fn axis_split_equals_the_joint_pass() {
    // With position fixes and a start covariance without entries between axes, the pass runs
    // split by axis (MODEL.md §13.7): its traces, team traces, miss
    // probabilities and position gradients (with every weight of the robust cost) equal the
    // joint pass's (sequential updates, dense adjoint) to round-off, on 1 to 8 quadrotors with
    // one to three targets (constant velocity and Singer) and per-pair slopes. A coupled start
    // covariance, and pixel cameras, run the joint pass.
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(71);
    let mut updates = 0;
    for case in 0..40 {
        let seed: Vec<f64> = (0..400).map(|_| rng.random_range(-1.0..1.0)).collect();
        let (n, h) = (1 + case % 8, 1 + case % 3);
        let motions =
            if case % 4 == 0 { vec![TargetMotion::ConstantVelocity { sigma_a: 1.0 }] } else { target_set(case) };
        let (scenario, model, mut belief, controls) = random_multi_target_problem(&seed, n, h, &motions);
        belief.cov = decoupled(&belief.cov, &model.layout);
        let m = motions.len();
        let weights: Vec<f64> = (0..(h + 1) * m).map(|e| 1e6 * (1.0 + e as f64)).collect();
        let quad: Vec<f64> = (0..=h).map(|_| 3e5).collect();
        let miss: Vec<f64> = (0..(h + 1) * m).map(|e| if e < m { 0.0 } else { 50.0 }).collect();
        let slopes: Vec<f64> = (0..1000).map(|_| rng.random_range(3.0..20.0)).collect();
        let run = |axis_split: bool, belief: &Belief| {
            let options = PropagationOptions {
                axis_split,
                update_form: if axis_split { UpdateForm::Auto } else { UpdateForm::Sequential },
                adjoint: if axis_split { AdjointForm::Auto } else { AdjointForm::Dense },
                prune_delta: 0.0,
                ..PropagationOptions::from_scenario(&scenario, OcclusionMode::Occluding)
            };
            let mut prop = BeliefPropagator::new(model.clone(), Visibility::from_scenario(&scenario), options);
            let pairs = prop.pairs().len();
            prop.set_pair_slopes(Some(&slopes[..pairs]));
            let traces = prop.forward(&belief.mean, &belief.cov, &controls, true).unwrap().to_vec();
            let q = prop.quad_traces().to_vec();
            let p = prop.miss_probabilities().to_vec();
            let g = prop.backward(&weights, &quad, &miss).to_vec();
            (traces, q, p, g, prop.split_by_axis(), prop.stats().updates)
        };
        let (ts, qs, ps, gs, joint, st) = run(false, &belief);
        let (t, q, p, g, split, _) = run(true, &belief);
        assert!(!joint && split, "case {case}: `axis_split` decides");
        updates += st;
        let tscale = ts.iter().chain(&qs).fold(0.0f64, |a, v| a.max(v.abs()));
        for (a, b) in t.iter().zip(&ts).chain(q.iter().zip(&qs)) {
            assert!((a - b).abs() <= 1e-10 * tscale, "case {case}: trace {a} vs {b}");
        }
        assert!(p.iter().zip(&ps).all(|(a, b)| (a - b).abs() <= 1e-12), "case {case}: miss");
        let gscale = gs.iter().fold(0.0f64, |a, v| a.max(v.amax()));
        assert!(gscale > 0.0 || st == 0, "case {case}: a zero gradient with updates");
        for (k, (a, b)) in g.iter().zip(&gs).enumerate() {
            assert!((a - b).amax() <= 1e-8 * gscale.max(1e-12), "case {case}, entry {k}: split {a} vs joint {b}");
        }
        // One entry between two axes: the joint pass.
        let mut coupled = belief.clone();
        coupled.cov[(0, 1)] = 1e-9;
        coupled.cov[(1, 0)] = 1e-9;
        assert!(!run(true, &coupled).4, "case {case}: a coupled start split");
    }
    assert!(updates > 500, "the problems must apply updates ({updates})");
    // Pixel cameras couple the axes: never split.
    let (scenario, belief, controls) = pixel_problem(&[0.3, -0.2, 0.5, 0.1], 3, 2, SensorKind::Pixel);
    let mut prop = BeliefPropagator::new(
        JointModel::new(&scenario, 3),
        Visibility::from_scenario(&scenario),
        PropagationOptions::from_scenario(&scenario, OcclusionMode::Occluding),
    );
    let cov = decoupled(&belief.cov, &prop.model().layout);
    prop.forward(&belief.mean, &cov, &controls, false).unwrap();
    assert!(!prop.split_by_axis(), "a pixel model split");
}

#[test]
fn information_form_inverses_by_axis_equal_the_joint_ones() {
    // Teams too large for the split pass take the information form's two inverses per step
    // axis by axis when the start covariance has no entry between axes (MODEL.md §13.7): the
    // traces, team traces and position gradients (low-rank and dense adjoints) equal those of
    // the joint inverses to round-off, on 15 to 30 quadrotors with one or two targets (constant
    // velocity and Singer). A coupled start inverts jointly.
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(73);
    let mut updates = 0;
    for case in 0..8 {
        let seed: Vec<f64> = (0..997).map(|_| rng.random_range(-1.0..1.0)).collect();
        let (n, h) = ([15, 18, 22, 30][case % 4], 1 + case % 2);
        let motions =
            if case % 2 == 0 { vec![TargetMotion::ConstantVelocity { sigma_a: 1.0 }] } else { target_set(case) };
        let (scenario, model, mut belief, controls) = random_multi_target_problem(&seed, n, h, &motions);
        belief.cov = decoupled(&belief.cov, &model.layout);
        let m = motions.len();
        let weights: Vec<f64> = (0..(h + 1) * m).map(|e| 1e6 * (1.0 + e as f64)).collect();
        let quad: Vec<f64> = if case % 3 == 0 { Vec::new() } else { (0..=h).map(|_| 3e5).collect() };
        let adjoint = if case % 4 < 2 { AdjointForm::LowRank } else { AdjointForm::Dense };
        let run = |axis_split: bool, belief: &Belief| {
            let options = PropagationOptions {
                axis_split,
                update_form: UpdateForm::Information,
                adjoint,
                prune_delta: 0.0,
                ..PropagationOptions::from_scenario(&scenario, OcclusionMode::Occluding)
            };
            let mut prop = BeliefPropagator::new(model.clone(), Visibility::from_scenario(&scenario), options);
            let traces = prop.forward(&belief.mean, &belief.cov, &controls, true).unwrap().to_vec();
            let q = prop.quad_traces().to_vec();
            let g = prop.backward(&weights, &quad, &[]).to_vec();
            (traces, q, g, prop.split_by_axis(), prop.inverses_by_axis(), prop.stats().updates)
        };
        let (ts, qs, gs, _, joint, st) = run(false, &belief);
        let (t, q, g, split, by_axis, _) = run(true, &belief);
        assert!(!split && by_axis && !joint, "case {case}: a team of {n} inverts by axis, not split");
        updates += st;
        let tscale = ts.iter().chain(&qs).fold(0.0f64, |a, v| a.max(v.abs()));
        for (a, b) in t.iter().zip(&ts).chain(q.iter().zip(&qs)) {
            assert!((a - b).abs() <= 1e-10 * tscale, "case {case}: trace {a} vs {b}");
        }
        let gscale = gs.iter().fold(0.0f64, |a, v| a.max(v.amax()));
        assert!(gscale > 0.0, "case {case}: a zero gradient");
        for (k, (a, b)) in g.iter().zip(&gs).enumerate() {
            assert!((a - b).amax() <= 1e-8 * gscale, "case {case}, entry {k}: by axis {a} vs joint {b}");
        }
        let mut coupled = belief.clone();
        coupled.cov[(0, 1)] = 1e-9;
        coupled.cov[(1, 0)] = 1e-9;
        assert!(!run(true, &coupled).4, "case {case}: a coupled start inverted by axis");
    }
    assert!(updates > 1000, "the problems must apply updates ({updates})");
}

#[test]
fn axis_split_adjoint_matches_finite_differences() {
    // The split pass's own gradient against central differences (as `belief_propagation_adjoint`),
    // on decoupled beliefs of 1 to 4 quadrotors, with the team-localization weight and per-pair
    // slopes in every other case and the Singer model in every fifth.
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(72);
    let (mut compared, mut skipped) = (0usize, 0usize);
    for case in 0..30 {
        let seed: Vec<f64> = (0..200).map(|_| rng.random_range(-1.0..1.0)).collect();
        let (n, h) = (1 + case % 4, 1 + case % 3);
        let motion = if case % 5 == 3 { MotionKind::Singer } else { MotionKind::ConstantVelocity };
        let (scenario, mut belief, controls) = random_problem_with(&seed, n, h, motion);
        let model = JointModel::new(&scenario, n);
        belief.cov = decoupled(&belief.cov, &model.layout);
        let options = PropagationOptions {
            prune_delta: 0.0,
            ..PropagationOptions::from_scenario(&scenario, OcclusionMode::Occluding)
        };
        let mut prop = BeliefPropagator::new(model, Visibility::from_scenario(&scenario), options);
        let weights: Vec<f64> = (0..=h).map(|k| 1e6 * (1.0 + k as f64)).collect();
        let quad_weights: Vec<f64> =
            if case % 2 == 1 { (0..=h).map(|k| 3e5 * (2.0 + k as f64)).collect() } else { Vec::new() };
        if case % 2 == 1 {
            let slopes: Vec<f64> = (0..prop.pairs().len()).map(|_| rng.random_range(3.0..20.0)).collect();
            prop.set_pair_slopes(Some(&slopes));
        }
        prop.forward(&belief.mean, &belief.cov, &controls, true).unwrap();
        assert!(prop.split_by_axis(), "case {case}: the decoupled belief must split");
        let grad_p = prop.backward(&weights, &quad_weights, &[]).to_vec();
        let c0 = cost(&mut prop, &belief, &controls, &weights, &quad_weights);
        let mut j = |u: &[Vector3<f64>]| cost(&mut prop, &belief, u, &weights, &quad_weights);
        let (c, k) =
            compare_control_gradient(&mut j, &controls, &grad_p, n, scenario.world.dt, c0, &format!("case {case}"));
        compared += c;
        skipped += k;
    }
    assert!(compared >= 9 * skipped && compared > 300, "compared {compared}, skipped {skipped}");
}
