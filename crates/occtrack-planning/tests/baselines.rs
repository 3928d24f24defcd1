//! The baselines: controls in the box, lattice controls on the sphere of radius u_max, and
//! level-based topologies valid across switches.

use nalgebra::{Vector2, Vector3};
use occtrack_core::Scenario;
use occtrack_core::estimation::Belief;
use occtrack_planning::{PlanRequest, PlannerKind, Topology, build_planner, fibonacci_sphere};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn random_belief(rng: &mut ChaCha8Rng, scenario: &Scenario, n: usize) -> Belief {
    let quads: Vec<Vector3<f64>> = (0..n)
        .map(|_| Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(0.3..3.5)))
        .collect();
    Belief::initial(scenario, &quads, Vector2::new(rng.random_range(-0.5..0.5), 0.0), Vector2::new(0.3, 0.0))
}

#[test]
fn every_baseline_returns_controls_in_the_box() {
    let mut scenario = Scenario::default();
    scenario.baselines.random_samples = 30;
    scenario.baselines.lattice_samples = 30;
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for kind in [
        PlannerKind::Random,
        PlannerKind::Lattice,
        PlannerKind::NoOcclusion,
        PlannerKind::LevelBased,
        PlannerKind::Hold,
    ] {
        for n in [1, 3, 5] {
            let mut planner = build_planner(kind, &scenario, n, 7).unwrap();
            for step in 0..5 {
                let b = random_belief(&mut rng, &scenario, n);
                let plan = planner.plan(&PlanRequest::new(&b, step));
                assert_eq!(plan.first().len(), n);
                assert_eq!(plan.sequence.len() % n, 0);
                for u in &plan.sequence {
                    assert!(u.iter().all(|v| v.is_finite() && v.abs() <= scenario.quadrotor.u_max), "{kind}: {u:?}");
                }
            }
        }
    }
}

#[test]
fn lattice_controls_have_norm_u_max_and_are_constant_over_the_horizon() {
    let mut scenario = Scenario::default();
    scenario.baselines.lattice_samples = 20;
    scenario.planner.horizon = 4;
    scenario.quadrotor.u_max = 0.8;
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let n = 3;
    let mut planner = build_planner(PlannerKind::Lattice, &scenario, n, 1).unwrap();
    for step in 0..10 {
        let b = random_belief(&mut rng, &scenario, n);
        let plan = planner.plan(&PlanRequest::new(&b, step));
        for (k, u) in plan.sequence.iter().enumerate() {
            assert!((u.norm() - 0.8).abs() < 1e-12, "{u:?}");
            assert_eq!(*u, plan.sequence[k % n], "constant over the horizon");
        }
    }
    // The lattice itself: K points on the sphere, spread out (no two closer than a fraction of
    // the spacing an even spread would give).
    let d = fibonacci_sphere(26, 1.0);
    assert_eq!(d.len(), 26);
    let min_gap = (0..26)
        .flat_map(|i| (i + 1..26).map(move |j| (i, j)))
        .map(|(i, j)| (d[i] - d[j]).norm())
        .fold(f64::MAX, f64::min);
    assert!(min_gap > 0.5, "min gap {min_gap}");
}

#[test]
fn sampling_planners_need_a_sample_count() {
    let scenario = Scenario::default();
    assert!(build_planner(PlannerKind::Random, &scenario, 3, 0).is_err());
    assert!(build_planner(PlannerKind::Lattice, &scenario, 3, 0).is_err());
}

#[test]
fn random_sampling_is_seeded() {
    let mut scenario = Scenario::default();
    scenario.baselines.random_samples = 10;
    let b = random_belief(&mut ChaCha8Rng::seed_from_u64(1), &scenario, 3);
    let plan =
        |seed| build_planner(PlannerKind::Random, &scenario, 3, seed).unwrap().plan(&PlanRequest::new(&b, 0)).sequence;
    assert_eq!(plan(4), plan(4));
    assert_ne!(plan(4), plan(5));
}

proptest! {
    #![proptest_config(Config { cases: 200, rng_seed: RngSeed::Fixed(14), failure_persistence: None, ..Config::default() })]

    #[test]
    fn topologies_stay_valid_across_switches(
        n in 1usize..7,
        max_levels in 1usize..5,
        start in prop::collection::vec(0.0f64..3.5, 7),
        moves in prop::collection::vec(any::<prop::sample::Index>(), 1..40),
    ) {
        let mut t = Topology::from_altitudes(&start[..n], 3.0, 1.0, max_levels);
        prop_assert!(t.is_valid());
        for m in moves {
            let nb = t.neighbours();
            for x in &nb {
                prop_assert!(x.is_valid(), "{:?} -> {:?}", t, x);
                // Every quadrotor is on exactly one level and the levels are contiguous 0…L−1.
                let levels = x.levels();
                prop_assert_eq!(levels.len(), n);
                let l = x.num_levels();
                prop_assert!(l >= 1 && l <= max_levels);
                prop_assert!((0..l).all(|k| levels.contains(&k)));
                prop_assert!(levels.iter().all(|&k| k < l));
                // Exactly one quadrotor moved, by one slot (one fixed altitude step).
                let moved: Vec<usize> = (0..n).filter(|&i| x.slots()[i] != t.slots()[i]).collect();
                prop_assert_eq!(moved.len(), 1);
                prop_assert_eq!(x.slots()[moved[0]].abs_diff(t.slots()[moved[0]]), 1);
                // A new top or bottom level only if the mover's level kept a member.
                let opened = l > t.num_levels();
                if opened {
                    let from = t.slots()[moved[0]];
                    prop_assert!(t.slots().iter().filter(|&&s| s == from).count() > 1);
                }
            }
            if nb.is_empty() {
                break;
            }
            t = nb[m.index(nb.len())].clone();
        }
    }
}
