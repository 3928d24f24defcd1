//! Pair freezing (docs/MODEL.md §13.8) against the exact cost: the first evaluation of a plan
//! is exact and freezes; afterwards the cost J_ε equals J at the freezing point bit for bit,
//! its gradient is its own derivative (central differences along random directions), and it
//! stays close to J away from it. Small teams and ε = 0 are exact.

use nalgebra::{Vector2, Vector3};
use occtrack_core::Scenario;
use occtrack_core::estimation::Belief;
use occtrack_core::geometry::OcclusionMode;
use occtrack_planning::SqpPlanner;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A team of `n` in layers over a target near the origin (x, y in ±1.5 m, 0.4–3.4 m high):
/// crowded enough that its screening keeps more than the freezing's 1,000 pairs.
fn layered_belief(rng: &mut ChaCha8Rng, scenario: &Scenario, n: usize) -> Belief {
    let quads: Vec<Vector3<f64>> = (0..n)
        .map(|i| {
            let z = 0.4 + 3.0 * (i as f64 + rng.random_range(0.0..1.0)) / n as f64;
            Vector3::new(rng.random_range(-1.5..1.5), rng.random_range(-1.5..1.5), z)
        })
        .collect();
    let mut b = Belief::initial(scenario, &quads, Vector2::new(0.1, -0.1), Vector2::new(0.2, 0.1));
    let dim = b.cov.nrows();
    let l = nalgebra::DMatrix::from_fn(dim, dim, |_, _| rng.random_range(-0.01..0.01));
    b.cov += &l * l.transpose();
    b
}

fn planners(s: &Scenario, n: usize, robust: bool, tolerance: f64) -> (SqpPlanner, SqpPlanner) {
    let mut frozen = s.clone();
    frozen.planner.freeze_tolerance = tolerance;
    let make =
        |s: &Scenario| if robust { SqpPlanner::robust(s, n) } else { SqpPlanner::new(s, n, OcclusionMode::Occluding) };
    (make(&frozen), make(s))
}

#[test]
fn frozen_cost_is_exact_at_the_freezing_point_and_consistent_away_from_it() {
    let mut rng = ChaCha8Rng::seed_from_u64(24);
    // The default-like ε, and a coarse one whose frozen pairs carry a real share of the
    // gradient (so that a frozen pair's derivative left in the pass would show in the
    // central differences).
    for (case, (robust, tolerance)) in [(false, 1e-4), (true, 1e-4), (false, 0.3)].into_iter().enumerate() {
        let n = 50;
        let mut s = Scenario::default();
        s.team.count = n;
        let belief = layered_belief(&mut rng, &s, n);
        let (mut frozen, mut exact) = planners(&s, n, robust, tolerance);
        frozen.cost_mut().prepare(&belief);
        exact.cost_mut().prepare(&belief);
        let dim = exact.cost_mut().dim();
        let fine = tolerance < 1e-3;
        let screened = exact.cost_mut().screened_pairs();
        assert!(screened >= occtrack_planning::cost::FREEZE_MIN_PAIRS, "case {case}: {screened} pairs screened");
        let z0: Vec<f64> = (0..dim).map(|_| rng.random_range(-0.3..0.3)).collect();
        let (mut gf, mut ge) = (vec![0.0; dim], vec![0.0; dim]);
        // The first evaluation is exact; it freezes.
        let f0 = frozen.cost_mut().evaluate_with_gradient(&belief, &z0, &mut gf).unwrap();
        let e0 = exact.cost_mut().evaluate_with_gradient(&belief, &z0, &mut ge).unwrap();
        assert_eq!(f0.to_bits(), e0.to_bits(), "case {case}: the freezing evaluation is the exact one");
        assert!(gf.iter().zip(&ge).all(|(a, b)| a.to_bits() == b.to_bits()), "case {case}: its gradient too");
        let live = frozen.cost_mut().live_pairs();
        assert_eq!(exact.cost_mut().live_pairs(), screened, "case {case}: ε = 0 freezes nothing");
        // Not vacuous: most pairs frozen, more than the target pairs (one per observer) live.
        assert!(live * 4 < screened && live > n + 1, "case {case}: {live} of {screened} pairs live");

        // At the freezing point J_ε = J bit for bit (the same weights in the same order).
        let again = frozen.cost_mut().evaluate_with_gradient(&belief, &z0, &mut gf).unwrap();
        assert_eq!(again.to_bits(), e0.to_bits(), "case {case}: J_ε(z₀) = J(z₀)");
        // Its gradient leaves out the frozen pairs' share: small (measured 2026-12-25: 5·10⁻⁸
        // of the gradient's norm in both cases, 247 of 1,153 and 348 of 2,514 pairs live).
        let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
        let diff: Vec<f64> = gf.iter().zip(&ge).map(|(a, b)| a - b).collect();
        assert!(!fine || norm(&diff) <= 1e-5 * norm(&ge), "case {case}: gradient {} off of {}", norm(&diff), norm(&ge));

        // Away from z₀: J_ε's gradient is J_ε's derivative (central differences along random
        // directions), and J_ε stays close to J relative to how much J itself moved (measured:
        // 3·10⁻⁶ and 1.4·10⁻⁶ of it), but is not J (the approximation is real).
        let z1: Vec<f64> = z0.iter().map(|z| (z + rng.random_range(-0.2..0.2)).clamp(-1.0, 1.0)).collect();
        let f1 = frozen.cost_mut().evaluate_with_gradient(&belief, &z1, &mut gf).unwrap();
        let e1 = exact.cost_mut().evaluate_with_gradient(&belief, &z1, &mut ge).unwrap();
        assert_ne!(f1.to_bits(), e1.to_bits(), "case {case}: nothing frozen moved");
        assert!(
            !fine || (f1 - e1).abs() <= 1e-4 * (e1 - e0).abs(),
            "case {case}: J_ε − J = {} against J(z₁) − J(z₀) = {}",
            f1 - e1,
            e1 - e0
        );
        for _ in 0..3 {
            let v: Vec<f64> = (0..dim).map(|_| rng.random_range(-1.0..1.0)).collect();
            let vn = norm(&v);
            let h = 1e-6;
            let at = |t: f64| -> Vec<f64> { z1.iter().zip(&v).map(|(z, d)| z + t * d / vn).collect() };
            let plus = frozen.cost_mut().evaluate(&belief, &at(h)).unwrap();
            let minus = frozen.cost_mut().evaluate(&belief, &at(-h)).unwrap();
            let fd = (plus - minus) / (2.0 * h);
            let analytic: f64 = gf.iter().zip(&v).map(|(g, d)| g * d / vn).sum();
            assert!(
                (fd - analytic).abs() <= 1e-5 * analytic.abs().max(1e-3 * norm(&gf)),
                "case {case}: directional derivative {analytic} against central differences {fd}"
            );
        }
    }
}

#[test]
fn freezing_leaves_small_teams_exact() {
    // Below 1,000 screened pairs nothing is frozen, whatever ε: the same cost to the bit.
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for robust in [false, true] {
        let n = 8;
        let mut s = Scenario::default();
        s.team.count = n;
        let belief = layered_belief(&mut rng, &s, n);
        let (mut frozen, mut exact) = planners(&s, n, robust, 0.5);
        frozen.cost_mut().prepare(&belief);
        exact.cost_mut().prepare(&belief);
        let dim = exact.cost_mut().dim();
        for _ in 0..3 {
            let z: Vec<f64> = (0..dim).map(|_| rng.random_range(-1.0..1.0)).collect();
            let (mut ga, mut gb) = (vec![0.0; dim], vec![0.0; dim]);
            let a = frozen.cost_mut().evaluate_with_gradient(&belief, &z, &mut ga).unwrap();
            let b = exact.cost_mut().evaluate_with_gradient(&belief, &z, &mut gb).unwrap();
            assert_eq!(a.to_bits(), b.to_bits());
            assert!(ga.iter().zip(&gb).all(|(x, y)| x.to_bits() == y.to_bits()));
        }
        assert_eq!(frozen.cost_mut().live_pairs(), frozen.cost_mut().screened_pairs());
    }
}
