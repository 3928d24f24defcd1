//! `robust`'s search for a lost target (docs/MODEL.md §11.6 item 7): the reach term aimed at
//! rectangles (values and gradients against the point form and finite differences; its
//! curvature against second differences is in `sqp.rs`), the coverage against a Monte Carlo estimate, the
//! search windows and their assignment against brute force, the mode's hysteresis and the
//! search's fading evidence.

use nalgebra::{Matrix2, Vector2, Vector3};
use occtrack_core::Scenario;
use occtrack_planning::cost::{Aim, Footprint, reach_cost, reach_cost_to};
use occtrack_planning::search::{
    DETECTION_PROBABILITY, FOUND_DROP, GroundBelief, MEMORY_CELLS, SearchGrid, WINDOW_FILL,
};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn random_position(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    Vector3::new(rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0), rng.random_range(0.3..2.9))
}

#[test]
fn a_point_aim_is_the_reach_cost() {
    // With half-widths 0 the rectangle form is the point form, bit for bit (so tracking is
    // unchanged by the search's generalisation).
    let fp = Footprint::from_scenario(&Scenario::default());
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut nonzero = 0;
    for _ in 0..200 {
        let quads: Vec<Vector3<f64>> = (0..3).map(|_| random_position(&mut rng)).collect();
        let target = Vector2::new(rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0));
        let (mut g1, mut g2) = (vec![Vector3::zeros(); 3], vec![Vector3::zeros(); 3]);
        let a = reach_cost(&quads, target, fp, Some((&mut g1, 0.7)));
        let b = reach_cost_to(&quads, &[Aim::point(target); 3], fp, Some((&mut g2, 0.7)));
        assert_eq!(a.to_bits(), b.to_bits());
        assert_eq!(g1, g2);
        nonzero += usize::from(a > 0.0);
    }
    assert!(nonzero >= 100, "only {nonzero} of 200 cases with a footprint short of the target");
}

#[test]
fn the_rectangle_reach_cost_has_exact_gradients() {
    // Central differences against the analytic gradient, for rectangles narrower and wider than
    // the footprint (one edge or both active), away from the kinks.
    let fp = Footprint::from_scenario(&Scenario::default());
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let (mut compared, mut both_edges) = (0, 0);
    for _ in 0..300 {
        let p = random_position(&mut rng);
        let aim = Aim {
            centre: Vector2::new(rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0)),
            half: Vector2::new(rng.random_range(0.0..2.0), rng.random_range(0.0..2.0)),
        };
        // Skip points within 1e-3 of a kink (an edge's excess crossing 0).
        let z = p.z.clamp(0.0, fp.far);
        let near_kink = [(p.x - aim.centre.x, aim.half.x, fp.tan_x), (p.y - aim.centre.y, aim.half.y, fp.tan_y)]
            .iter()
            .any(|&(d, r, t)| (d + r - t * z).abs() < 1e-3 || (-d + r - t * z).abs() < 1e-3);
        if near_kink {
            continue;
        }
        both_edges += usize::from(aim.half.x > fp.tan_x * z + (p.x - aim.centre.x).abs());
        let mut g = vec![Vector3::zeros(); 1];
        let value = reach_cost_to(&[p], &[aim], fp, Some((&mut g, 1.0)));
        for a in 0..3 {
            let h = 1e-6;
            let (mut pp, mut pm) = (p, p);
            pp[a] += h;
            pm[a] -= h;
            let fd = (reach_cost_to(&[pp], &[aim], fp, None) - reach_cost_to(&[pm], &[aim], fp, None)) / (2.0 * h);
            assert!(
                (fd - g[0][a]).abs() <= 1e-6 * (1.0 + g[0][a].abs()),
                "axis {a}: {fd} vs {} (R = {value})",
                g[0][a]
            );
        }
        compared += 1;
    }
    assert!(compared >= 250 && both_edges >= 30, "compared {compared}, both edges {both_edges}");
    // Analytic: a quadrotor at the centre of a rectangle wider than its footprint, 1 m high:
    // both edges exceed by r − a on x and y, R = 2(r_x − a_x)² + 2(r_y − a_y)², no horizontal pull.
    let aim = Aim { centre: Vector2::new(0.5, 0.5), half: Vector2::new(1.0, 1.0) };
    let (ax, ay) = (fp.tan_x, fp.tan_y);
    let mut g = vec![Vector3::zeros(); 1];
    let r = reach_cost_to(&[Vector3::new(0.5, 0.5, 1.0)], &[aim], fp, Some((&mut g, 1.0)));
    let expected = 2.0 * (1.0 - ax).powi(2) + 2.0 * (1.0 - ay).powi(2);
    assert!((r - expected).abs() < 1e-14, "{r} vs {expected}");
    assert!(g[0].x.abs() < 1e-14 && g[0].y.abs() < 1e-14);
    assert!((g[0].z + 4.0 * (ax * (1.0 - ax) + ay * (1.0 - ay))).abs() < 1e-14, "{}", g[0].z);
}

fn grid(scenario: &Scenario) -> SearchGrid {
    SearchGrid::from_scenario(scenario)
}

#[test]
fn coverage_is_the_probability_that_a_footprint_holds_the_target() {
    // Against a Monte Carlo estimate: draws from N(m, P) kept inside the workspace, the
    // fraction inside some footprint (depth in [near, far], |Δ| ≤ tan·depth). The grid's
    // cell-centre rule has an error of the order of a cell's share of the footprints' edges.
    let scenario = Scenario::default();
    let fp = Footprint::from_scenario(&scenario);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut intermediate = 0;
    for case in 0..12 {
        let quads: Vec<Vector3<f64>> = (0..3).map(|_| random_position(&mut rng)).collect();
        let s = rng.random_range(0.2..1.5);
        let rho: f64 = rng.random_range(-0.5..0.5);
        let cov = Matrix2::new(s * s, rho * s * s * 0.8, rho * s * s * 0.8, 0.64 * s * s);
        let mean = Vector2::new(rng.random_range(-1.5..1.5), rng.random_range(-1.5..1.5));
        let b = GroundBelief { mean, cov };
        let c = grid(&scenario).coverage(&b, &quads);
        let l = cov.cholesky().unwrap().l();
        let (mut inside, mut kept) = (0usize, 0usize);
        while kept < 40_000 {
            let u = Vector2::new(normal(&mut rng), normal(&mut rng));
            let p = mean + l * u;
            if p.x.abs() > 3.0 || p.y.abs() > 3.0 {
                continue;
            }
            kept += 1;
            let seen = quads.iter().chain(std::iter::once(&Vector3::new(0.0, 0.0, 4.0))).any(|o| {
                o.z >= scenario.sensor.near
                    && o.z <= fp.far
                    && (o.x - p.x).abs() <= fp.tan_x * o.z
                    && (o.y - p.y).abs() <= fp.tan_y * o.z
            });
            inside += usize::from(seen);
        }
        let mc = inside as f64 / kept as f64;
        assert!((c - mc).abs() < 0.03, "case {case}: grid {c} vs Monte Carlo {mc}");
        intermediate += usize::from(mc > 0.1 && mc < 0.9);
    }
    assert!(intermediate >= 4, "only {intermediate} cases with a coverage strictly between 0.1 and 0.9");
}

/// A standard normal draw (Box–Muller), to keep the test's reference independent of the
/// crate's own sampling.
fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let (u1, u2): (f64, f64) = (rng.random_range(f64::EPSILON..1.0), rng.random_range(0.0..1.0));
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[test]
fn the_mode_switches_with_hysteresis() {
    let scenario = Scenario::default();
    let (enter, leave) = (scenario.robust.search_coverage, scenario.robust.resume_coverage);
    assert!(0.0 < enter && enter < leave && leave <= 1.0);
    let mut g = grid(&scenario);
    // One quadrotor 2.9 m above the origin (footprint ±1.35 × ±1.06 m); a search needs a belief
    // wider than the far plane's smaller half-width: 2σ > 3 tan 20° = 1.09 m.
    let quads = [Vector3::new(0.0, 0.0, 2.9)];
    let half = 3.0 * 20f64.to_radians().tan();
    let belief = |s: f64| GroundBelief { mean: Vector2::new(0.1, 0.1), cov: Matrix2::identity() * (s * s) };
    let tight = belief(0.05);
    let wide = belief(2.0);
    // A belief too narrow to start a search: no coverage computed.
    let c_tight = g.coverage(&tight, &quads);
    assert_eq!(g.update(&tight, &quads), None);
    assert!(c_tight >= leave && !g.searching(), "tight belief: coverage {c_tight}");
    let c_wide = g.update(&wide, &quads).expect("a wide belief's coverage");
    assert!(c_wide < enter && g.searching(), "wide belief: coverage {c_wide}");
    // A narrow belief at a footprint's edge is not searched for, however low its coverage: the
    // trace term tracks it.
    let mut g = grid(&scenario);
    let edge = GroundBelief { mean: Vector2::new(1.45, 0.0), cov: Matrix2::identity() * (0.4f64 * 0.4) };
    assert!(2.0 * 0.4 < half);
    let c_edge = g.coverage(&edge, &quads);
    assert_eq!(g.update(&edge, &quads), None);
    assert!(c_edge < enter && !g.searching(), "edge belief: coverage {c_edge}");
    // A belief between the thresholds keeps the mode it finds (with its trace unchanged).
    let (mut mid, mut c_mid) = (None, 0.0);
    for k in 1..200 {
        let b = belief(half / 2.0 + 0.01 * k as f64);
        let c = grid(&scenario).coverage(&b, &quads);
        if c > enter + 0.02 && c < leave - 0.02 {
            (mid, c_mid) = (Some(b), c);
            break;
        }
    }
    let mid = mid.expect("a belief whose coverage lies between the thresholds");
    let far = [Vector3::new(2.5, 2.5, 1.0)];
    let mut g = grid(&scenario);
    assert!(g.update(&mid, &far).is_some_and(|c| c < enter) && g.searching());
    g.update(&mid, &quads);
    assert!(g.searching(), "searching continues at coverage {c_mid}");
    let mut g = grid(&scenario);
    g.update(&tight, &quads);
    g.update(&mid, &quads);
    assert!(!g.searching(), "tracking continues at coverage {c_mid}");
    // A drop of the trace by more than FOUND_DROP (a fused measurement) ends a search at any
    // coverage; the next step, without a drop, searches again.
    let mut g = grid(&scenario);
    g.update(&wide, &far);
    assert!(g.searching());
    let s = (wide.cov.trace() / 2.0 * (1.0 - FOUND_DROP) * 0.99).sqrt();
    let found = GroundBelief { cov: Matrix2::identity() * (s * s), ..wide };
    assert!(g.update(&found, &far).is_some_and(|c| c < enter) && !g.searching());
    g.update(&found, &far);
    assert!(g.searching());
    // Off: never searches.
    let mut off = scenario.clone();
    off.robust.search_coverage = 0.0;
    let mut g = grid(&off);
    g.update(&wide, &quads);
    assert!(!g.searching());
}

#[test]
fn the_evidence_grows_under_the_footprints_and_fades() {
    // L ← λL + κ·[seen], κ = −ln(1 − p_D), λ = exp(−Δt/τ), only while searching.
    let scenario = Scenario::default();
    let kappa = -(1.0 - DETECTION_PROBABILITY).ln();
    let lambda = (-scenario.world.dt / scenario.robust.search_memory_s).exp();
    let mut g = grid(&scenario);
    let wide = GroundBelief { mean: Vector2::zeros(), cov: Matrix2::identity() * 4.0 };
    let cell = |x: f64, y: f64| {
        // The memory grid spans the workspace [−3, 3]².
        let ix = ((x + 3.0) / 6.0 * MEMORY_CELLS as f64) as usize;
        let iy = ((y + 3.0) / 6.0 * MEMORY_CELLS as f64) as usize;
        ix * MEMORY_CELLS + iy
    };
    // One quadrotor at 2 m over (1, 1) (footprint ±0.93 × ±0.73 m); the fixed camera at 4 m
    // sees no ground (depth 4 m > far 3 m).
    g.update(&wide, &[Vector3::new(1.0, 1.0, 2.0)]);
    assert!(g.searching());
    let e = g.evidence();
    assert!((e[cell(1.0, 1.0)] - kappa).abs() < 1e-12 && e[cell(-1.0, -1.0)] == 0.0);
    // It moves away: the old place fades, the new one is seen.
    g.update(&wide, &[Vector3::new(-1.0, -1.0, 2.0)]);
    let e = g.evidence();
    assert!((e[cell(1.0, 1.0)] - lambda * kappa).abs() < 1e-12);
    assert!((e[cell(-1.0, -1.0)] - kappa).abs() < 1e-12);
    // A reset forgets it.
    g.reset();
    assert!(g.evidence().iter().all(|&v| v == 0.0) && !g.searching());
}

#[test]
fn the_search_windows_are_disjoint_and_their_assignment_is_optimal() {
    // For beliefs wider than the footprints: every quadrotor gets a window of WINDOW_FILL times
    // the far-plane footprint, the windows do not overlap (they are claimed one after another),
    // and no permutation of them flies a shorter total distance.
    let scenario = Scenario::default();
    let fp = Footprint::from_scenario(&scenario);
    let half = Vector2::new(fp.tan_x, fp.tan_y) * (fp.far * WINDOW_FILL);
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    for case in 0..10 {
        let g = grid(&scenario);
        let quads: Vec<Vector3<f64>> = (0..3).map(|_| random_position(&mut rng)).collect();
        let s = rng.random_range(1.0..4.0);
        let b = GroundBelief {
            mean: Vector2::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)),
            cov: Matrix2::identity() * (s * s),
        };
        // No update, so no evidence: the search density is the belief.
        let aims = g.aims(&b, &quads);
        assert_eq!(aims.len(), 3);
        for a in &aims {
            assert!((a.half - half).norm() < 1e-12, "case {case}: a window's half-widths {}", a.half);
        }
        // Disjoint windows of whole cells: centres at least 2·half − one cell apart along some
        // axis.
        let cell = 6.0 / MEMORY_CELLS as f64;
        for i in 0..3 {
            for j in i + 1..3 {
                let d = (aims[i].centre - aims[j].centre).abs();
                assert!(d.x >= 2.0 * half.x - cell || d.y >= 2.0 * half.y - cell, "case {case}: {i} and {j} overlap");
            }
        }
        let dist = |perm: &[usize]| -> f64 { (0..3).map(|i| (quads[i].xy() - aims[perm[i]].centre).norm()).sum() };
        let chosen = dist(&[0, 1, 2]);
        // Kuhn–Munkres optimises distances rounded to whole millimetres: 3 × 0.5 mm at most,
        // 3 mm allowed.
        for perm in [[0, 2, 1], [1, 0, 2], [1, 2, 0], [2, 0, 1], [2, 1, 0]] {
            assert!(chosen <= dist(&perm) + 3e-3, "case {case}: {chosen} > {} for {perm:?}", dist(&perm));
        }
        // The best window is the densest: the first one claimed holds the belief's mean.
        assert!(aims.iter().any(|a| ((a.centre - b.mean).abs() - a.half).max() <= cell), "case {case}");
    }
}
