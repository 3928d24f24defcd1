//! Pair screening (docs/MODEL.md §13.1) changes nothing but the work: on random team
//! configurations, the screened cost and gradient equal the unscreened ones bit for bit for
//! controls anywhere in the box, for the paper's cost and for robust's; and screening does
//! remove pairs (the comparison is not vacuous).

use nalgebra::{Vector2, Vector3};
use occtrack_core::Scenario;
use occtrack_core::estimation::Belief;
use occtrack_core::geometry::OcclusionMode;
use occtrack_planning::SqpPlanner;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A team spread over the workspace (x, y in ±3 m, 0.3–3.8 m high), target near the origin.
fn spread_belief(rng: &mut ChaCha8Rng, scenario: &Scenario, n: usize) -> Belief {
    let quads: Vec<Vector3<f64>> = (0..n)
        .map(|_| Vector3::new(rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0), rng.random_range(0.3..3.8)))
        .collect();
    let mut b = Belief::initial(
        scenario,
        &quads,
        Vector2::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)),
        Vector2::new(rng.random_range(-0.5..0.5), rng.random_range(-0.5..0.5)),
    );
    let dim = b.cov.nrows();
    let l = nalgebra::DMatrix::from_fn(dim, dim, |_, _| rng.random_range(-0.01..0.01));
    b.cov += &l * l.transpose();
    b
}

#[test]
fn screened_cost_and_gradient_equal_the_full_ones() {
    let mut rng = ChaCha8Rng::seed_from_u64(50);
    let (mut kept, mut total) = (0usize, 0usize);
    for case in 0..24 {
        let n = [5, 10, 20, 30][case % 4];
        let mut s = Scenario::default();
        s.team.count = n;
        s.planner.horizon = 1 + case % 3;
        if case % 5 == 0 {
            s.robust.block_steps = 2;
        }
        let belief = spread_belief(&mut rng, &s, n);
        let robust = case % 2 == 1;
        let make = || if robust { SqpPlanner::robust(&s, n) } else { SqpPlanner::new(&s, n, OcclusionMode::Occluding) };
        let (mut screened, mut full) = (make(), make());
        full.cost_mut().set_screening(false);
        screened.cost_mut().prepare(&belief);
        full.cost_mut().prepare(&belief);
        kept += screened.cost_mut().screened_pairs();
        total += full.cost_mut().screened_pairs();
        let dim = screened.cost_mut().dim();
        let u_max = s.quadrotor.u_max;
        for trial in 0..4 {
            // Interior points and corners of the box (the screening bound's worst case).
            let z: Vec<f64> = (0..dim)
                .map(|_| {
                    if trial == 3 {
                        u_max * rng.random_range(-1.0..1.0f64).signum()
                    } else {
                        rng.random_range(-u_max..u_max)
                    }
                })
                .collect();
            let (mut ga, mut gb) = (vec![0.0; dim], vec![0.0; dim]);
            let a = screened.cost_mut().evaluate_with_gradient(&belief, &z, &mut ga).unwrap();
            let b = full.cost_mut().evaluate_with_gradient(&belief, &z, &mut gb).unwrap();
            let (sa, sb) = (screened.cost_mut().stats(), full.cost_mut().stats());
            assert_eq!(sa.updates, sb.updates, "case {case}: screening dropped a pair that gives a measurement");
            assert_eq!(a.to_bits(), b.to_bits(), "case {case} (n {n}, robust {robust}), trial {trial}: {a} vs {b}");
            assert!(ga.iter().zip(&gb).all(|(x, y)| x.to_bits() == y.to_bits()), "case {case}: gradients differ");
        }
    }
    // Spread teams: many pairs cannot see each other within the horizon (a quadrotor near
    // the observer's altitude keeps its depth-only availability at any distance, MODEL.md §4,
    // so about half the pairs stay).
    assert!(kept * 10 < total * 7, "screening kept {kept} of {total} pairs");
}
