//! One joint EKF step (predict + every measurement of the scene), one visibility evaluation
//! (every ordered pair of a 3-quadrotor scene), and the planner's adjoint pass in its two
//! forms (MODEL.md §13.6), on MODEL.md §9's initial team.

use nalgebra::{Vector2, Vector3};
use occtrack_core::Scenario;
use occtrack_core::estimation::{AdjointForm, Belief, BeliefPropagator, JointEkf, Measurement, PropagationOptions};
use occtrack_core::geometry::{NO_OCCLUDER, OcclusionMode, Query, Visibility};
use occtrack_core::model::{JointModel, all_pairs};

fn main() {
    divan::main();
}

fn team(n: usize) -> (Scenario, Vec<Vector3<f64>>) {
    let mut s = Scenario::default();
    s.team.count = n;
    let q = s.team.initial_positions();
    (s, q)
}

#[divan::bench(args = [3, 10, 20])]
fn ekf_step(bencher: divan::Bencher, n: usize) {
    ekf_step_with(bencher, n, all_pairs(1, n, 1));
}

/// One predict and the updates of `pairs` (each measured 1 cm off its prediction) from the
/// initial belief of a team of `n`.
fn ekf_step_with(bencher: divan::Bencher, n: usize, pairs: Vec<occtrack_core::model::Pair>) {
    let (s, quads) = team(n);
    let model = JointModel::new(&s, n);
    let belief = Belief::initial(&s, &quads, Vector2::new(0.05, 0.0), Vector2::new(0.3, 0.0));
    let ms: Vec<Measurement> = pairs
        .iter()
        .map(|&pair| Measurement {
            pair,
            z: model.measurement.predict(&belief.mean, pair) + Vector3::new(0.01, 0.0, -0.01),
        })
        .collect();
    let u = vec![Vector3::new(0.1, 0.0, 0.0); n];
    let mut ekf = JointEkf::new(model);
    bencher.with_inputs(|| belief.clone()).bench_local_refs(|b| {
        ekf.predict(b, &u).unwrap();
        ekf.update_all(b, &ms).unwrap();
    });
}

/// One EKF step of a large team with about as many measurements as a closed-loop step of the
/// layered team has (~3n: the fixed camera sees every quadrotor and the target, every quadrotor
/// the target, every quadrotor the next one; a run at n = 100 fuses ~320), where the joint
/// covariance's N × N updates dominate (MODEL.md §13.9).
#[divan::bench(args = [50, 100], sample_count = 20)]
fn ekf_step_large(bencher: divan::Bencher, n: usize) {
    use occtrack_core::model::{Entity, Observer, Pair};
    let mut pairs: Vec<Pair> =
        (0..n).map(|i| Pair { observer: Observer::Camera(0), observed: Entity::Quadrotor(i) }).collect();
    pairs.push(Pair { observer: Observer::Camera(0), observed: Entity::Target(0) });
    pairs.extend((0..n).map(|i| Pair { observer: Observer::Quadrotor(i), observed: Entity::Target(0) }));
    pairs.extend((1..n).map(|i| Pair { observer: Observer::Quadrotor(i), observed: Entity::Quadrotor(i - 1) }));
    ekf_step_with(bencher, n, pairs);
}

#[divan::bench]
fn visibility_all_pairs_n3(bencher: divan::Bencher) {
    let (s, quads) = team(3);
    let model = JointModel::new(&s, 3);
    let mut x = nalgebra::DVector::zeros(model.layout.dim());
    for (i, q) in quads.iter().enumerate() {
        x.fixed_rows_mut::<3>(3 * i).copy_from(q);
    }
    let pairs = all_pairs(1, 3, 1);
    let mut vis = Visibility::from_scenario(&s);
    bencher.bench_local(|| {
        let mut acc = 0.0;
        for &pair in &pairs {
            let q = Query {
                camera: model.measurement.observer_position(&x, pair.observer),
                observed: model.layout.entity_point(&x, pair.observed),
                bodies: &quads,
                skip: [
                    pair.observer_quadrotor().unwrap_or(NO_OCCLUDER),
                    pair.observed_quadrotor().unwrap_or(NO_OCCLUDER),
                ],
            };
            acc += vis.signed_distance(&q, OcclusionMode::Occluding, f64::INFINITY).value;
        }
        divan::black_box(acc)
    });
}

/// One backward (adjoint) pass of the planner's propagation over h = 2, after one recorded
/// forward pass of the initial team with small controls, with the paper's weights (target
/// trace only).
fn backward(bencher: divan::Bencher, n: usize, adjoint: AdjointForm) {
    let (s, quads) = team(n);
    let belief = Belief::initial(&s, &quads, Vector2::new(0.05, 0.0), Vector2::new(0.3, 0.0));
    // The joint pass: the two adjoint forms are what this compares (MODEL.md §13.6).
    let options = PropagationOptions {
        adjoint,
        axis_split: false,
        ..PropagationOptions::from_scenario(&s, OcclusionMode::Occluding)
    };
    let mut prop = BeliefPropagator::new(JointModel::new(&s, n), Visibility::from_scenario(&s), options);
    let u: Vec<Vector3<f64>> = (0..2 * n).map(|i| Vector3::new(0.1, 0.05 * (i % 3) as f64, 0.0)).collect();
    prop.forward(&belief.mean, &belief.cov, &u, true).unwrap();
    assert!(prop.stats().updates > 0);
    bencher.bench_local(|| divan::black_box(prop.backward(&[0.0, 1.0, 1.0], &[], &[])[0]));
}

#[divan::bench(args = [20, 50, 100], sample_count = 40)]
fn backward_dense(bencher: divan::Bencher, n: usize) {
    backward(bencher, n, AdjointForm::Dense);
}

#[divan::bench(args = [20, 50, 100], sample_count = 40)]
fn backward_low_rank(bencher: divan::Bencher, n: usize) {
    backward(bencher, n, AdjointForm::LowRank);
}
