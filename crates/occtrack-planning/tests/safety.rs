//! The safety layer's guarantees on random configurations: filtered controls are finite and in
//! the box, keep the estimated bodies apart and inside the workspace by the margin, and equal the
//! input when it was already safe.

use nalgebra::{DMatrix, Vector2, Vector3};
use occtrack_core::Scenario;
use occtrack_core::estimation::Belief;
use occtrack_core::geometry::SeparationShape;
use occtrack_planning::safety::SafetyStatus;
use occtrack_planning::{NeighbourKnowledge, SafetyFilter, rate_interval, reachable_interval};
use proptest::prelude::*;

/// A belief with quadrotors at `quads` (each with position std `std`, plus random
/// correlations scaled by `corr`).
fn belief(s: &Scenario, quads: &[Vector3<f64>], std: f64, corr: &[f64]) -> Belief {
    let mut b = Belief::initial(s, quads, Vector2::zeros(), Vector2::zeros());
    let dim = b.cov.nrows();
    for i in 0..3 * quads.len() {
        b.cov[(i, i)] = std * std;
    }
    let l = DMatrix::from_fn(dim, dim, |r, c| corr[(r * dim + c) % corr.len()] * std);
    b.cov += &l * l.transpose();
    b
}

/// The next estimated positions under `u`.
fn next(quads: &[Vector3<f64>], u: &[Vector3<f64>], dt: f64) -> Vec<Vector3<f64>> {
    quads.iter().zip(u).map(|(p, u)| p + u * dt).collect()
}

/// Smallest distance between two bodies' overlap set over all pairs (∞ for one quadrotor).
fn min_distance(shape: &SeparationShape, p: &[Vector3<f64>]) -> f64 {
    let mut d = f64::INFINITY;
    for i in 0..p.len() {
        for j in i + 1..p.len() {
            d = d.min(shape.query(&(p[j] - p[i])).distance);
        }
    }
    d
}

fn quads_strategy() -> impl Strategy<Value = Vec<Vector3<f64>>> {
    prop::collection::vec((-1.0f64..1.0, -1.0f64..1.0, 0.5f64..3.5), 2..6)
        .prop_map(|v| v.into_iter().map(|(x, y, z)| Vector3::new(x, y, z)).collect())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

    #[test]
    fn filtered_controls_are_bounded_and_keep_the_separation(
        quads in quads_strategy(),
        controls in prop::collection::vec((-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0), 5),
        std in 0.001f64..0.05,
        corr in prop::collection::vec(-0.3f64..0.3, 7),
    ) {
        let s = Scenario::default();
        let n = quads.len();
        let b = belief(&s, &quads, std, &corr);
        let mut u: Vec<Vector3<f64>> = controls.iter().take(n).map(|&(x, y, z)| Vector3::new(x, y, z)).collect();
        let nominal = u.clone();
        let mut filter = SafetyFilter::new(&s, n);
        let report = filter.filter(&b, &mut u);
        prop_assert!(u.iter().all(|v| v.iter().all(|c| c.is_finite() && c.abs() <= s.quadrotor.u_max)));
        prop_assert!(report.status != SafetyStatus::SolverFailed);
        if report.status == SafetyStatus::Unchanged {
            prop_assert_eq!(&u, &nominal);
        }
        // Where every constraint can hold (not relaxed), the next estimated configuration is at
        // least as separated as the constraint demands: the clearance to the overlap set never
        // falls below (1 − λ) of its margin-reduced value, so a configuration that starts
        // outside the margin stays outside the clearance.
        // The margin is at most clearance + κ √(2 λ_max(Σ) + 2 σ_q²): the variance of a
        // relative position along a unit direction is at most 2 λ_max(Σ).
        let shape = SeparationShape::from_scenario(&s);
        let before = min_distance(&shape, &quads);
        let lambda_max = b.cov.clone().symmetric_eigen().eigenvalues.max();
        let sq = s.quadrotor.sigma_v * s.world.dt;
        let margin = s.safety.clearance + s.safety.confidence * (2.0 * lambda_max + 2.0 * sq * sq).sqrt();
        if report.status != SafetyStatus::Relaxed && before >= margin {
            let after = min_distance(&shape, &next(&quads, &u, s.world.dt));
            prop_assert!(after >= s.safety.clearance - 1e-9, "clearance {after} after filtering (before {before})");
        }
    }

    #[test]
    fn a_control_that_is_already_safe_is_returned_unchanged(
        quads in quads_strategy(),
        controls in prop::collection::vec((-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0), 5),
        spread in 3.0f64..6.0,
    ) {
        // Spread the team so far apart horizontally that no pair can meet within a step, inside
        // a large workspace: every control in the box is safe.
        let mut s = Scenario::default();
        s.workspace.x = [-100.0, 100.0];
        s.workspace.y = [-100.0, 100.0];
        let quads: Vec<Vector3<f64>> =
            quads.iter().enumerate().map(|(i, q)| Vector3::new(q.x + spread * i as f64, q.y, q.z.clamp(1.0, 3.0))).collect();
        let n = quads.len();
        let b = belief(&s, &quads, 0.01, &[0.0]);
        let mut u: Vec<Vector3<f64>> = controls.iter().take(n).map(|&(x, y, z)| Vector3::new(x, y, z)).collect();
        let nominal = u.clone();
        let report = SafetyFilter::new(&s, n).filter(&b, &mut u);
        prop_assert_eq!(report.status, SafetyStatus::Unchanged);
        prop_assert_eq!(u, nominal);
    }
}

#[test]
fn head_on_controls_are_changed_minimally() {
    // Two quadrotors 0.7 m apart at the same altitude, commanded straight at each other at full
    // speed: the filter slows the approach (it must change the control), keeps the orthogonal
    // components, and the next estimated positions keep the clearance.
    let s = Scenario::default();
    let quads = [Vector3::new(-0.35, 0.0, 2.0), Vector3::new(0.35, 0.0, 2.0)];
    let b = belief(&s, &quads, 0.01, &[0.0]);
    let mut u = vec![Vector3::new(1.0, 0.3, 0.0), Vector3::new(-1.0, 0.3, 0.0)];
    let report = SafetyFilter::new(&s, 2).filter(&b, &mut u);
    assert_eq!(report.status, SafetyStatus::Filtered);
    assert!(report.correction > 0.1, "{report:?}");
    assert!(u[0].x < 1.0 && u[1].x > -1.0, "{u:?}");
    // The y components do not change the separation along x, so least squares keeps them.
    assert!((u[0].y - 0.3).abs() < 1e-6 && (u[1].y - 0.3).abs() < 1e-6, "{u:?}");
    let shape = SeparationShape::from_scenario(&s);
    let after = shape.query(&((quads[1] + u[1] * 0.1) - (quads[0] + u[0] * 0.1))).distance;
    assert!(after >= s.safety.clearance, "{after}");
}

#[test]
fn the_floor_and_ceiling_hold_on_the_estimate() {
    let s = Scenario::default();
    let quads = [Vector3::new(0.0, 0.0, s.workspace.floor + 0.12), Vector3::new(1.0, 0.0, s.ceiling() - 0.12)];
    let b = belief(&s, &quads, 0.01, &[0.0]);
    let mut u = vec![Vector3::new(0.0, 0.0, -1.0), Vector3::new(0.0, 0.0, 1.0)];
    let report = SafetyFilter::new(&s, 2).filter(&b, &mut u);
    assert_eq!(report.status, SafetyStatus::Filtered);
    let z0 = quads[0].z + u[0].z * s.world.dt;
    let z1 = quads[1].z + u[1].z * s.world.dt;
    assert!(z0 > s.workspace.floor + s.safety.clearance && z1 < s.ceiling() - s.safety.clearance, "{z0} {z1}");
    assert!(u[0].z > -1.0 && u[1].z < 1.0);
}

#[test]
fn an_impossible_workspace_is_a_reported_status_not_a_panic() {
    // Five quadrotors in a workspace 0.2 m wide: they cannot all keep 0.6 m apart horizontally
    // at one altitude band; the filter must relax and say so.
    let mut s = Scenario::default();
    s.workspace.x = [-0.1, 0.1];
    s.workspace.y = [-0.1, 0.1];
    s.workspace.floor = 1.0;
    s.workspace.ceiling = Some(1.2);
    let quads: Vec<Vector3<f64>> = (0..5).map(|i| Vector3::new(0.01 * i as f64, 0.0, 1.1)).collect();
    let b = belief(&s, &quads, 0.01, &[0.0]);
    let mut u = vec![Vector3::zeros(); 5];
    let report = SafetyFilter::new(&s, 5).filter(&b, &mut u);
    assert_eq!(report.status, SafetyStatus::Relaxed, "{report:?}");
    assert!(report.violation > 0.0);
    assert!(u.iter().all(|v| v.iter().all(|c| c.is_finite() && c.abs() <= 1.0)));
}

#[test]
fn bad_safety_settings_are_errors_that_name_the_field() {
    let cases = [
        ("[safety]\nconfidence = -1.0\n", "safety.confidence"),
        ("[safety]\nclearance = -0.1\n", "safety.clearance"),
        ("[safety]\nrate = 0.0\n", "safety.rate"),
        ("[workspace]\nfloor = 3.0\nceiling = 3.05\n", "workspace.ceiling"),
        ("[workspace]\nx = [1.0, -1.0]\n", "workspace.x"),
        ("[workspace]\nfloor = 2.5\n", "team (altitude_low, altitude_high, altitude_single, radius)"),
    ];
    for (text, field) in cases {
        let err = Scenario::from_toml_str(text, None).unwrap_err();
        assert!(matches!(&err, occtrack_core::SettingsError::Invalid { field: f, .. } if f == field), "{text}: {err}");
    }
}

#[test]
fn guard_the_separation_property_is_exercised() {
    // The property above is only checked when the start keeps the margin and the filter does
    // not relax: on the same distributions, that branch must be common and the filter must
    // change the control in a good share of those cases (else the property would be vacuous).
    use rand::{RngExt, SeedableRng};
    let s = Scenario::default();
    let shape = SeparationShape::from_scenario(&s);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let (mut checked, mut filtered) = (0, 0);
    for _ in 0..300 {
        let n = rng.random_range(2..6);
        let quads: Vec<Vector3<f64>> = (0..n)
            .map(|_| Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(0.5..3.5)))
            .collect();
        let b = belief(&s, &quads, 0.01, &[0.1, -0.2, 0.05]);
        let mut u: Vec<Vector3<f64>> = (0..n)
            .map(|_| {
                Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0))
            })
            .collect();
        let report = SafetyFilter::new(&s, n).filter(&b, &mut u);
        if report.status != SafetyStatus::Relaxed && min_distance(&shape, &quads) >= 0.2 {
            checked += 1;
            filtered += usize::from(report.status == SafetyStatus::Filtered);
        }
    }
    assert!(checked >= 100 && filtered >= 10, "checked {checked}, filtered {filtered}");
}

#[test]
fn a_quadrotor_that_lost_its_localization_is_flown_back_to_the_camera() {
    // Quadrotor 1 is far from the camera's view and its position std (0.3 m) exceeds
    // max_position_std (0.2 m): whatever the planner says, it flies towards the point under the
    // camera at mid-depth (0, 0, 4 − 1.65), and keeps doing so until its std is below 0.1 m.
    let s = Scenario::default();
    let quads = [Vector3::new(0.0, 0.0, 2.0), Vector3::new(2.0, -1.5, 1.0)];
    let mut b = belief(&s, &quads, 0.01, &[0.0]);
    for a in 3..6 {
        b.cov[(a, a)] = 0.3 * 0.3;
    }
    let mut filter = SafetyFilter::new(&s, 2);
    let mut u = vec![Vector3::new(0.5, 0.0, 0.0), Vector3::new(1.0, -1.0, -0.5)];
    let report = filter.filter(&b, &mut u);
    assert_eq!(report.status, SafetyStatus::Returning);
    assert!(report.changed());
    // Quadrotor 0 keeps its control (up to the QP's interior-point accuracy, the QP having run
    // for quadrotor 1); quadrotor 1 heads for (0, 0, 2.35) at full speed.
    assert!((u[0] - Vector3::new(0.5, 0.0, 0.0)).amax() < 1e-3, "{:?}", u[0]);
    assert!(u[1].x < -0.9 && u[1].y > 0.9 && u[1].z > 0.9, "{:?}", u[1]);
    // Hysteresis: at 0.15 m (between half the bound and the bound) it keeps returning; at
    // 0.05 m it is released.
    for (std, returning) in [(0.15, true), (0.05, false)] {
        for a in 3..6 {
            b.cov[(a, a)] = std * std;
        }
        let mut u = vec![Vector3::zeros(); 2];
        let report = filter.filter(&b, &mut u);
        assert_eq!(report.status == SafetyStatus::Returning, returning, "std {std}: {report:?}");
    }
    // A quadrotor whose std is 0.15 m without having exceeded the bound is not sent back.
    let mut fresh = SafetyFilter::new(&s, 2);
    for a in 3..6 {
        b.cov[(a, a)] = 0.15 * 0.15;
    }
    let mut u = vec![Vector3::zeros(); 2];
    assert_ne!(fresh.filter(&b, &mut u).status, SafetyStatus::Returning);
}

/// One decentralized episode of two quadrotors flying at each other at full speed, each
/// filtering only its own control with `filter_for` on a belief that has heard the other's
/// controls `delays[k][own]` steps late and moved it meanwhile by a predicted control that is
/// false (the other claims to hover). With `rate` (m/s per step) both hold their own control
/// within `rate` of their last one or between that and zero, and know that of each other (the
/// neighbour's intervals grow by `rate` per unknown step from its last known control, with a
/// brake towards zero at any step); without, they know only the box. Returns the closest true
/// clearance along the flight (at 20 points of every step, not only at the ticks), and the
/// largest delay.
fn adversarial_pair(
    s: &Scenario,
    start: [Vector3<f64>; 2],
    delays: &[[usize; 2]],
    filtered: bool,
    rate: Option<f64>,
) -> (f64, usize) {
    let shape = SeparationShape::from_scenario(s);
    let (dt, u_max) = (s.world.dt, s.quadrotor.u_max);
    let boxed = (Vector3::repeat(-u_max), Vector3::repeat(u_max));
    let clamp =
        |u: Vector3<f64>, (lo, hi): (Vector3<f64>, Vector3<f64>)| u.zip_zip_map(&lo, &hi, |v, l, h| v.clamp(l, h));
    // The library's intervals (the safety of this test is what makes them sufficient).
    let after = |u: Vector3<f64>, m: usize| rate.map_or(boxed, |r| rate_interval(&u, m, r, u_max));
    let reachable = |u: Vector3<f64>, m: usize| rate.map_or(boxed, |r| reachable_interval(&u, m, r, u_max));
    let mut filters = [SafetyFilter::new(s, 2), SafetyFilter::new(s, 2)];
    let mut history = vec![start.to_vec()];
    let mut controls: Vec<[Vector3<f64>; 2]> = vec![[Vector3::zeros(); 2]];
    let mut closest = f64::INFINITY;
    let mut largest = 0;
    for delay in delays {
        let p = history.last().expect("start").clone();
        let last = *controls.last().expect("at rest");
        let toward = |own: usize| {
            let d = p[1 - own] - p[own];
            let u = (d / d.norm().max(1e-9) * u_max * 3f64.sqrt()).map(|v| v.clamp(-u_max, u_max));
            clamp(u, after(last[own], 1))
        };
        let mut executed = [toward(0), toward(1)];
        if filtered {
            for own in 0..2 {
                let other = 1 - own;
                let k = delay[own].min(history.len() - 1);
                largest = largest.max(k);
                // The other's last known position, moved by k predicted (zero) controls.
                let mut known = p.clone();
                known[other] = history[history.len() - 1 - k][other];
                let b = belief(s, &known, 0.01, &[0.0]);
                let mut neighbours = [NeighbourKnowledge::boxed(u_max, dt, 0, Vector3::zeros()); 2];
                let mut nk = NeighbourKnowledge::boxed(u_max, dt, k, Vector3::zeros());
                if rate.is_some() {
                    // Its newest known control is that of step t − k − 1 (the step before the
                    // first unknown one); at the start, at rest.
                    let known_u = controls[controls.len().saturating_sub(k + 1)][other];
                    nk.low_sum = Vector3::zeros();
                    nk.high_sum = Vector3::zeros();
                    for m in 1..=k {
                        let (lo, hi) = reachable(known_u, m);
                        nk.low_sum += lo;
                        nk.high_sum += hi;
                    }
                    nk.next = reachable(known_u, k + 1);
                }
                neighbours[other] = nk;
                // It may brake towards zero at once (the others' intervals allow for that).
                let own_bounds = reachable(last[own], 1);
                let mut u = executed.to_vec();
                let report = filters[own].filter_for(&b, &mut u, own, &own_bounds, &neighbours);
                assert!(u[own].iter().all(|v| v.is_finite() && v.abs() <= u_max + 1e-12), "{report:?}");
                assert_eq!(clamp(u[own], own_bounds), u[own], "inside its own bounds: {report:?}");
                executed[own] = u[own];
            }
        }
        let before = p[1] - p[0];
        let p = next(&p, &executed, dt);
        // Between ticks the bodies move in straight lines: the clearance along the way, at 20
        // points of the step (a step can carry one body through the other).
        let after = p[1] - p[0];
        for s in 1..=20 {
            let delta = before + (after - before) * (s as f64 / 20.0);
            closest = closest.min(shape.query(&delta).distance);
        }
        history.push(p);
        controls.push(executed);
    }
    (closest, largest)
}

/// Flies [`adversarial_pair`] from a start 1.2 m apart at `azimuth`, `rise` m higher, with
/// `rate` or the box: the clearance never falls below `safety.clearance`; unfiltered, the pair
/// overlaps, and delays of 3 steps or more happened (guards against a vacuous pass).
fn pair_kept_apart(azimuth: f64, rise: f64, delays: &[(usize, usize)], rate: Option<f64>) -> Result<(), TestCaseError> {
    pair_kept_apart_from(Vector3::new(1.2 * azimuth.cos(), 1.2 * azimuth.sin(), rise), delays, rate)
}

/// [`pair_kept_apart`] from quadrotor 0 at (0, 0, 2) and quadrotor 1 `offset` from it.
fn pair_kept_apart_from(
    offset: Vector3<f64>,
    delays: &[(usize, usize)],
    rate: Option<f64>,
) -> Result<(), TestCaseError> {
    let s = Scenario::default();
    let start = [Vector3::new(0.0, 0.0, 2.0), Vector3::new(0.0, 0.0, 2.0) + offset];
    let delays: Vec<[usize; 2]> = delays.iter().map(|&(a, b)| [a, b]).collect();
    let (closest, largest) = adversarial_pair(&s, start, &delays, true, rate);
    prop_assert!(closest >= s.safety.clearance, "closest {closest}");
    let (unfiltered, _) = adversarial_pair(&s, start, &delays, false, rate);
    prop_assert!(unfiltered <= 0.0, "unfiltered closest {unfiltered}");
    prop_assert!(largest >= 3);
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    #[test]
    fn each_side_alone_keeps_a_pair_apart_under_any_delay(
        azimuth in 0.0..std::f64::consts::TAU,
        rise in -0.6f64..0.6,
        delays in proptest::collection::vec((0usize..6, 0usize..6), 40),
    ) {
        // Decentralized safety (docs/MODEL.md §15.3): neither quadrotor trusts the other's
        // plan or timeliness; each holds the pair's barrier against every control the other
        // can have applied since it was last heard from, and every control it can apply next.
        // The delays differ per direction and step, and the predicted controls are false.
        pair_kept_apart(azimuth, rise, &delays, None)?;
    }

    #[test]
    fn rate_bounded_sides_keep_a_pair_apart_under_any_delay(
        azimuth in 0.0..std::f64::consts::TAU,
        rise in -0.6f64..0.6,
        delays in proptest::collection::vec((0usize..6, 0usize..6), 60),
    ) {
        // The same with the agents' rate bound (communication.max_control_change): each holds
        // its own control within the bound of its last one (or brakes), and holds the pair
        // against every control the other's bound allows since it was last heard from.
        pair_kept_apart(azimuth, rise, &delays, Some(Scenario::default().communication.max_control_change))?;
    }

    #[test]
    fn a_stacked_pair_is_kept_apart_under_any_delay(
        azimuth in 0.0..std::f64::consts::TAU,
        across in 0.0f64..0.5,
        above in 0.5f64..1.5,
        delays in proptest::collection::vec((0usize..6, 0usize..6), 60),
    ) {
        // One quadrotor above the other (bodies apart in altitude): the lower holds the pair by
        // its vertical control and by braking its approach (docs/MODEL.md §15.3), the upper
        // with every axis; both dive at each other at full speed, with the rate bound and false
        // predictions.
        let offset = Vector3::new(across * azimuth.cos(), across * azimuth.sin(), above);
        pair_kept_apart_from(offset, &delays, Some(Scenario::default().communication.max_control_change))?;
    }
}

/// A decentralized quadrotor tracking low under a neighbour whose last controls it has not heard
/// of: the pair's worst-case condition cannot hold (the floor bars a descent). Flying on past
/// the neighbour, its horizontal control stays as planned (it is not pushed sideways off its
/// work); flying towards it, it brakes its approach (docs/MODEL.md §15.3). The same scenes with
/// the altitudes swapped move the upper one sideways: the condition is active in this geometry
/// (a guard against a vacuous pass).
#[test]
fn a_neighbour_above_does_not_push_a_low_quadrotor_sideways() {
    let s = Scenario::default();
    let (dt, u_max) = (s.world.dt, s.quadrotor.u_max);
    let run = |planned: Vector3<f64>, own_z: f64, other_z: f64| {
        let quads = [Vector3::new(0.0, 0.0, own_z), Vector3::new(0.5, 0.3, other_z)];
        let b = belief(&s, &quads, 0.02, &[0.0]);
        let mut neighbours = [NeighbourKnowledge::boxed(u_max, dt, 0, Vector3::zeros()); 2];
        // Five steps of its controls unknown: anywhere in the box.
        neighbours[1] = NeighbourKnowledge::boxed(u_max, dt, 5, Vector3::zeros());
        let own_bounds = (Vector3::repeat(-u_max), Vector3::repeat(u_max));
        let mut u = vec![planned, Vector3::zeros()];
        let report = SafetyFilter::new(&s, 2).filter_for(&b, &mut u, 0, &own_bounds, &neighbours);
        assert!(report.changed(), "{report:?}");
        u[0]
    };
    // The QP's interior-point solution is accurate to about 1e-6.
    let tol = 1e-5;
    let past = Vector3::new(-0.4, 0.3, 0.0);
    let low = run(past, 0.45, 1.25);
    assert!((low.xy() - past.xy()).norm() < tol, "horizontal kept: {low:?}");
    assert!(low.z < 0.0, "it descends as far as the floor lets it: {low:?}");
    let towards = Vector3::new(0.3, 0.2, 0.0);
    let low = run(towards, 0.45, 1.25);
    let along = towards.xy().normalize();
    assert!(low.xy().dot(&along) < towards.xy().norm() - 0.05, "it brakes its approach: {low:?}");
    for planned in [past, towards] {
        let high = run(planned, 1.25, 0.45);
        let along = planned.xy().normalize();
        let off_line = (high.xy() - along * high.xy().dot(&along)).norm();
        assert!(off_line > 0.05 && high.z > 0.0, "the upper one dodges and climbs: {high:?}");
    }
}

/// Robots that lag (MODEL.md §2.1): the first-order response with τ = 0.3 s, a_max = 2 m/s² and
/// one step of latency, the stress set's.
fn lagging_scenario() -> Scenario {
    let mut s = Scenario::default();
    s.quadrotor.dynamics = occtrack_core::settings::QuadrotorDynamics::FirstOrder;
    s.quadrotor.tau_s = 0.3;
    s.quadrotor.a_max = 2.0;
    s.quadrotor.latency_steps = 1;
    s
}

/// Flies `quads` with the lagging actuator of `truth` for `steps` steps from `velocity` (the
/// queue holding `nominal` too), every step sending `nominal` through `filter` (which may
/// believe another actuator model) on an exact estimate; returns the smallest overlap distance
/// and lowest altitude met, and the statuses.
fn fly_lagging(
    truth: &Scenario,
    filter: &mut SafetyFilter,
    quads: &[Vector3<f64>],
    velocity: &[Vector3<f64>],
    nominal: &[Vector3<f64>],
    steps: usize,
) -> (f64, f64, Vec<SafetyStatus>) {
    use occtrack_core::model::Actuation;
    let act = Actuation::from_scenario(truth);
    let shape = SeparationShape::from_scenario(truth);
    let mut state = act.at_rest(quads.len());
    state.velocity = velocity.to_vec();
    for q in state.queue.iter_mut() {
        q.clone_from(&nominal.to_vec());
    }
    let mut p = quads.to_vec();
    let (mut closest, mut lowest) = (min_distance(&shape, &p), p.iter().map(|q| q.z).fold(f64::INFINITY, f64::min));
    let mut statuses = Vec::new();
    for _ in 0..steps {
        let b = belief(truth, &p, 0.002, &[0.0]);
        let mut u = nominal.to_vec();
        let report = filter.filter_actuated(&b, &state, &mut u);
        assert!(u.iter().all(|c| c.iter().all(|v| v.is_finite() && v.abs() <= truth.quadrotor.u_max)));
        statuses.push(report.status);
        let w = act.step(&mut state, &u);
        for (q, w) in p.iter_mut().zip(&w) {
            *q += w * truth.world.dt;
        }
        closest = closest.min(min_distance(&shape, &p));
        lowest = lowest.min(p.iter().map(|q| q.z).fold(f64::INFINITY, f64::min));
    }
    (closest, lowest, statuses)
}

#[test]
fn lagging_robots_flying_head_on_brake_in_time() {
    // Two quadrotors 2 m apart at one altitude, already flying at 0.9 m/s towards each other
    // and commanded on at full speed. The layer that knows the lag brakes in time (its bodies
    // never overlap); the paper's layer, which believes a command is flown at once, lets them
    // meet (the guard: braking distance and latency are what the lagging layer adds).
    let s = lagging_scenario();
    let quads = [Vector3::new(-1.0, 0.0, 2.0), Vector3::new(1.0, 0.0, 2.0)];
    let velocity = [Vector3::new(0.9, 0.0, 0.0), Vector3::new(-0.9, 0.0, 0.0)];
    let nominal = [Vector3::new(1.0, 0.0, 0.0), Vector3::new(-1.0, 0.0, 0.0)];
    let mut aware = SafetyFilter::new(&s, 2);
    let (closest, _, statuses) = fly_lagging(&s, &mut aware, &quads, &velocity, &nominal, 60);
    assert!(closest > s.safety.clearance * 0.5, "the bodies came within {closest} m of overlapping");
    assert!(statuses.contains(&SafetyStatus::Filtered), "the layer acted: {statuses:?}");
    assert!(!statuses.contains(&SafetyStatus::SolverFailed), "{statuses:?}");
    let mut paper = SafetyFilter::new(&Scenario::default(), 2);
    let (closest_paper, _, _) = fly_lagging(&s, &mut paper, &quads, &velocity, &nominal, 60);
    assert!(closest_paper < 0.0, "the paper's layer kept them {closest_paper} m apart: no guard");
}

#[test]
fn a_lagging_robot_diving_at_the_floor_stops_above_it() {
    // One quadrotor 0.7 m above the floor, diving at 1 m/s and commanded on down at full
    // speed: it stops above the floor by the clearance; the paper's layer lets it through.
    let s = lagging_scenario();
    let quads = [Vector3::new(0.0, 0.0, s.workspace.floor + 0.7)];
    let velocity = [Vector3::new(0.0, 0.0, -1.0)];
    let nominal = [Vector3::new(0.0, 0.0, -1.0)];
    let (_, lowest, statuses) = fly_lagging(&s, &mut SafetyFilter::new(&s, 1), &quads, &velocity, &nominal, 40);
    assert!(lowest >= s.workspace.floor + 0.5 * s.safety.clearance, "down to {lowest} m (floor {})", s.workspace.floor);
    assert!(!statuses.contains(&SafetyStatus::Relaxed), "{statuses:?}");
    let (_, lowest_paper, _) =
        fly_lagging(&s, &mut SafetyFilter::new(&Scenario::default(), 1), &quads, &velocity, &nominal, 40);
    assert!(lowest_paper < s.workspace.floor, "the paper's layer stopped at {lowest_paper} m: no guard");
}

#[test]
fn safe_commands_of_lagging_robots_pass_unchanged() {
    // Far from each other and from every bound, gentle commands are returned bit for bit.
    let s = lagging_scenario();
    let quads = [Vector3::new(-1.0, 0.0, 1.5), Vector3::new(1.0, 0.5, 2.5)];
    let b = belief(&s, &quads, 0.01, &[0.0]);
    let act = occtrack_core::model::Actuation::from_scenario(&s);
    let mut state = act.at_rest(2);
    state.velocity = vec![Vector3::new(0.1, 0.0, 0.0), Vector3::new(0.0, -0.1, 0.05)];
    let planned = vec![Vector3::new(0.2, -0.1, 0.0), Vector3::new(-0.1, 0.1, 0.1)];
    let mut u = planned.clone();
    let report = SafetyFilter::new(&s, 2).filter_actuated(&b, &state, &mut u);
    assert_eq!(report.status, SafetyStatus::Unchanged);
    assert_eq!(u, planned);
}
