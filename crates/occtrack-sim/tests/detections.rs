//! Unlabelled detections in the loop (MODEL.md §5.1): the detection probability and the clutter
//! follow their settings, an unlabelled scan without misses or clutter is the labelled filter,
//! and the team tracks several targets through clutter.

use nalgebra::{DVector, Vector3};
use occtrack_core::Scenario;
use occtrack_core::model::{Entity, JointModel, Observer};
use occtrack_core::settings::{Association, SensorKind};
use occtrack_planning::PlannerKind;
use occtrack_sim::{Episode, FlightOptions, Sensing, fly};

fn flight(scenario: &Scenario, kind: PlannerKind) -> Episode {
    let options = FlightOptions { timing: false, ..Default::default() };
    fly(scenario, kind, options, |_| {}).unwrap().0
}

#[test]
fn unlabelled_detections_without_misses_or_clutter_are_the_labelled_filter() {
    // Two targets 2 m apart, p_D = 1, no clutter, nearest neighbour with a gate no true
    // detection leaves (P_G = 1 − 1e-9): every scan is assigned correctly and fused in the
    // labelled filter's order, so the episode is the labelled one to the bit; with position
    // fixes and with pixel cameras (their gate, likelihoods and clutter in image space, MODEL.md
    // §3.1).
    for model in [SensorKind::Position, SensorKind::Pixel, SensorKind::PixelDepth] {
        let mut labelled = Scenario::default().with_target_count(2);
        labelled.simulation.steps = 150;
        labelled.sensor.gate_probability = 1.0 - 1e-9;
        labelled.sensor.set_model(model);
        let mut unlabelled = labelled.clone();
        unlabelled.sensor.labelled = false;
        unlabelled.sensor.association = Association::Gnn;
        let a = flight(&labelled, PlannerKind::Robust);
        let b = flight(&unlabelled, PlannerKind::Robust);
        let totals = b.summary.detections.expect("unlabelled runs count their detections");
        assert!(totals.detections > 300, "{model:?}: {totals:?}");
        assert_eq!((totals.clutter, totals.misassociated), (0, 0), "{model:?}");
        assert!(a.summary.detections.is_none());
        for (x, y) in a.records.iter().zip(&b.records) {
            let est = |r: &occtrack_sim::StepRecord| r.targets.iter().map(|t| t.estimate).collect::<Vec<_>>();
            assert_eq!(est(x), est(y), "{model:?} step {}", x.step);
            assert_eq!(x.quadrotor_estimates, y.quadrotor_estimates, "{model:?} step {}", x.step);
            assert_eq!(x.controls, y.controls, "{model:?} step {}", x.step);
            assert_eq!(x.measurements, y.measurements, "{model:?} step {}", x.step);
        }
    }
}

#[test]
fn pixel_cameras_track_several_targets_through_clutter() {
    // Unlabelled pixel detections (bearing only, and with depth) with misses and clutter, JPDA:
    // the clutter is drawn and taken for clutter, and the targets are kept (errors a fraction
    // of the labelled position fixes' on the same scene), without a collision.
    for model in [SensorKind::Pixel, SensorKind::PixelDepth] {
        let mut s = Scenario::default().with_target_count(3);
        s.team.count = 5;
        s.simulation.steps = 300;
        s.sensor.set_model(model);
        s.sensor.labelled = false;
        s.sensor.detection_probability = 0.9;
        s.sensor.clutter_rate = 1.0;
        let e = flight(&s.validated().unwrap(), PlannerKind::Robust);
        let totals = e.summary.detections.expect("unlabelled runs count their detections");
        assert!(totals.clutter > 100, "{model:?}: the clutter must be drawn ({totals:?})");
        assert!(totals.misassociated * 20 < totals.detections, "{model:?}: {totals:?}");
        assert_eq!(e.summary.collisions, 0, "{model:?}");
        let gospa = e.summary.gospa_m.expect("several targets have a GOSPA");
        assert!(gospa < 0.1, "{model:?}: GOSPA {gospa} m");
    }
}

/// The sensing of `scenario` on a fixed scene: three quadrotors at different altitudes over
/// two targets, and what each of `steps` draws reports.
fn sense(
    scenario: &Scenario,
    steps: usize,
) -> Vec<(usize, Vec<occtrack_core::estimation::Measurement>, Vec<occtrack_sim::Detection>)> {
    let n = 3;
    let model = JointModel::new(scenario, n);
    let layout = &model.layout;
    let quads = [Vector3::new(-0.9, 0.1, 1.2), Vector3::new(1.1, 0.0, 2.0), Vector3::new(0.0, 0.0, 2.6)];
    let mut truth = DVector::zeros(layout.dim());
    for (i, q) in quads.iter().enumerate() {
        truth.fixed_rows_mut::<3>(layout.quadrotor(i)).copy_from(q);
    }
    for (j, x) in [(0, -1.0), (1, 1.0)] {
        truth[layout.target(j)] = x;
    }
    let mut sensing = Sensing::new(scenario, n, 11);
    (0..steps)
        .map(|k| {
            let (mut ms, mut ds) = (Vec::new(), Vec::new());
            sensing.sense(&truth, &quads, &mut ms, &mut ds);
            (k, ms, ds)
        })
        .collect()
}

#[test]
fn detection_probability_thins_the_detections_and_keeps_their_noise() {
    let base = Scenario::default().with_target_count(2);
    let mut thinned = base.clone();
    thinned.sensor.detection_probability = 0.7;
    let steps = 2000;
    let (all, some) = (sense(&base, steps), sense(&thinned, steps));
    let (mut visible, mut detected) = (0usize, 0usize);
    for ((_, a, _), (_, b, _)) in all.iter().zip(&some) {
        let targets = |ms: &[occtrack_core::estimation::Measurement]| {
            ms.iter().filter(|m| matches!(m.pair.observed, Entity::Target(_))).cloned().collect::<Vec<_>>()
        };
        let (ta, tb) = (targets(a), targets(b));
        visible += ta.len();
        detected += tb.len();
        // The same noise draws: every detection is one of the p_D = 1 measurements, exactly.
        assert!(tb.iter().all(|m| ta.contains(m)));
        // Measurements of quadrotors are not thinned.
        assert_eq!(a.len() - ta.len(), b.len() - tb.len());
    }
    // A binomial count: 0.7 of the visible pairs within 4 standard deviations.
    let p = detected as f64 / visible as f64;
    let sd = (0.7 * 0.3 / visible as f64).sqrt();
    assert!(visible > 4000, "the scene must show the targets ({visible})");
    assert!((p - 0.7).abs() < 4.0 * sd, "detected {p:.4} of {visible}");
}

#[test]
fn clutter_is_a_poisson_count_uniform_over_each_footprint() {
    let mut s = Scenario::default().with_target_count(2);
    s.sensor.labelled = false;
    s.sensor.clutter_rate = 1.5;
    let steps = 3000;
    let scans = sense(&s, steps);
    let quads = [Vector3::new(-0.9, 0.1, 1.2), Vector3::new(1.1, 0.0, 2.0), Vector3::new(0.0, 0.0, 2.6)];
    let (tx, ty) = ((s.sensor.fov_x_deg.to_radians() / 2.0).tan(), (s.sensor.fov_y_deg.to_radians() / 2.0).tan());
    // The global camera at 4 m is beyond the far plane (3 m): it reports no clutter.
    let mut counts = [0usize; 3];
    let mut moments = [[0.0f64; 3]; 3];
    for (_, ms, ds) in &scans {
        assert!(ms.iter().all(|m| !matches!(m.pair.observed, Entity::Target(_))), "no labelled target measurements");
        for d in ds.iter().filter(|d| d.source.is_none()) {
            let Observer::Quadrotor(i) = d.observer else { panic!("clutter from {}", d.observer) };
            counts[i] += 1;
            // A relative measurement of a ground point in the footprint, with its noise.
            let (hx, hy, z) = (tx * quads[i].z, ty * quads[i].z, quads[i].z);
            let slack = 6.0 * d.noise_variance.sqrt();
            assert!(d.z.x.abs() <= hx + slack && d.z.y.abs() <= hy + slack, "{d:?}");
            assert!((d.z.z + z).abs() <= slack, "{d:?}");
            moments[i][0] += d.z.x / hx;
            moments[i][1] += (d.z.x / hx).powi(2);
            moments[i][2] += d.noise_variance / (hx * hx);
        }
        // Detections are grouped by observer in pair order.
        let order: Vec<Observer> = ds.iter().map(|d| d.observer).collect();
        assert!(order.windows(2).all(|w| w[0] <= w[1]), "{order:?}");
    }
    for i in 0..3 {
        // Poisson mean λ per step within 4 standard deviations; x/hx uniform on [−1, 1] plus
        // the noise: mean 0 and second moment 1/3 + E[r]/hx².
        let n = counts[i] as f64;
        let mean = 1.5 * steps as f64;
        assert!((n - mean).abs() < 4.0 * mean.sqrt(), "quadrotor {i}: {n} false detections");
        assert!((moments[i][0] / n).abs() < 0.05, "quadrotor {i}: mean {}", moments[i][0] / n);
        let expected = 1.0 / 3.0 + moments[i][2] / n;
        let second = moments[i][1] / n;
        assert!((second - expected).abs() < 0.03, "quadrotor {i}: second moment {second}, expected {expected}");
    }
}

#[test]
fn jpda_tracks_three_targets_through_misses_and_clutter() {
    // The setting at a test's size: three targets, five quadrotors, p_D = 0.9, one
    // false detection per camera per step. JPDA keeps every target, its GOSPA within 1.3 times
    // the labelled run's, and nobody collides.
    let mut labelled = Scenario::default().with_target_count(3);
    labelled.team.count = 5;
    labelled.simulation.steps = 200;
    let mut unlabelled = labelled.clone();
    unlabelled.sensor.labelled = false;
    unlabelled.sensor.detection_probability = 0.9;
    unlabelled.sensor.clutter_rate = 1.0;
    let a = flight(&labelled, PlannerKind::Robust);
    let b = flight(&unlabelled, PlannerKind::Robust);
    let (ga, gb) = (a.summary.gospa_m.unwrap(), b.summary.gospa_m.unwrap());
    let totals = b.summary.detections.unwrap();
    eprintln!("GOSPA labelled {ga:.4} m, unlabelled {gb:.4} m; {totals:?}; swaps {:?}", b.summary.identity_swaps);
    assert!(totals.clutter > 500, "{totals:?}");
    assert_eq!(b.summary.collisions, 0);
    assert!(b.summary.targets.iter().all(|t| !t.lost_target), "{:?}", b.summary.targets);
    assert!(gb <= 1.3 * ga, "GOSPA {gb} vs labelled {ga}");
}

#[test]
fn ambiguous_scans_keep_a_random_walk_from_track_seduction() {
    // The random walk of MODEL.md §5.1: one target, three quadrotors, p_D = 0.9, one false
    // detection per camera per step, 600 steps. With every detection of a confident track
    // moving the quadrotors (sensor.localizing_weight = 0) seeds 1 and 3 are seduced: 223 and 196
    // steps lost, 50 and 41 times found lost by the track-quality test, lost at the end
    // (seeds 0, 2, 4, 5 not at all; 2026-12-25). With the default an ambiguous scan informs the
    // target alone, and the same seeds lose 8 and 62 steps. Asserted on seed 1: the guard (the
    // old rule is seduced: many false detections, the track found lost, over 100 steps lost),
    // and with the default under a tenth as many steps lost, tracking at the end, no collision,
    // every quadrotor in the workspace.
    let mut scenario = Scenario::default();
    scenario.trajectory.kind = occtrack_core::settings::TrajectoryKind::RandomWalk;
    scenario.simulation.steps = 600;
    scenario.simulation.seed = 1;
    scenario.sensor.labelled = false;
    scenario.sensor.detection_probability = 0.9;
    scenario.sensor.clutter_rate = 1.0;
    let mut every = scenario.clone();
    every.sensor.localizing_weight = 0.0;
    let (d, e) = std::thread::scope(|sc| {
        let d = sc.spawn(|| flight(&scenario, PlannerKind::Robust));
        let e = sc.spawn(|| flight(&every, PlannerKind::Robust));
        (d.join().unwrap(), e.join().unwrap())
    });
    let totals = e.summary.detections.unwrap();
    eprintln!(
        "every detection: {totals:?}; lost {} steps (longest {} s); default: lost {} steps, mean error {:.4} m",
        e.summary.lost_steps, e.summary.longest_lost_s, d.summary.lost_steps, d.summary.mean_error_m
    );
    assert!(totals.clutter > 1000, "{totals:?}");
    assert!(
        totals.track_resets > 0 && e.summary.lost_steps > 100,
        "the guard: the old rule must be seduced: {totals:?}"
    );
    assert!(d.summary.lost_steps * 10 < e.summary.lost_steps, "{:?}", d.summary);
    assert!(!d.records.last().unwrap().lost, "the flight must end tracking");
    assert_eq!((d.summary.collisions, d.summary.workspace_violations), (0, 0));
}

#[test]
fn ambiguous_scans_keep_the_team_localized_in_dense_clutter() {
    // Five false detections per camera per step, one target, five quadrotors: with every
    // detection of a confident track moving the quadrotors, the low quadrotors fused their own
    // footprints' clutter with the wandering target estimate and drifted from their estimates
    // with small covariances. Seeds 0–5 (2026-12-25): 0 / 0 / 78 / 0 / 0 / 51 quadrotor-steps
    // outside the workspace, the worst quadrotor error 0.38–1.27 m; with the default
    // sensor.localizing_weight an ambiguous scan informs the target alone: the target is still
    // lost (clutter 5 is denser than the detections tell apart), but no quadrotor left the
    // workspace in any of the six, worst errors 0.28–0.71 m. Asserted on seeds 2 and 5 (where
    // the old rule leaves the workspace, the guard): no collision, every quadrotor in the
    // workspace, a smaller worst quadrotor error than the old rule's and under the six seeds'
    // 0.75 m.
    let fly = |seed: u64, localizing: Option<f64>| {
        let mut scenario = Scenario::default();
        scenario.team.count = 5;
        scenario.simulation.seed = seed;
        scenario.sensor.labelled = false;
        scenario.sensor.detection_probability = 0.9;
        scenario.sensor.clutter_rate = 5.0;
        if let Some(w) = localizing {
            scenario.sensor.localizing_weight = w;
        }
        flight(&scenario, PlannerKind::Robust)
    };
    let worst = |e: &occtrack_sim::Episode| {
        e.records
            .iter()
            .flat_map(|r| r.quadrotors.iter().zip(&r.quadrotor_estimates).map(|(t, x)| (t - x).norm()))
            .fold(0.0, f64::max)
    };
    for seed in [2, 5] {
        let (d, e) = std::thread::scope(|sc| {
            let d = sc.spawn(|| fly(seed, None));
            let e = sc.spawn(|| fly(seed, Some(0.0)));
            (d.join().unwrap(), e.join().unwrap())
        });
        eprintln!(
            "seed {seed}: default: {} outside, worst quadrotor error {:.3} m; every detection: {} outside, {:.3} m",
            d.summary.workspace_violations,
            worst(&d),
            e.summary.workspace_violations,
            worst(&e)
        );
        assert_eq!((d.summary.collisions, d.summary.workspace_violations), (0, 0), "seed {seed}: {:?}", d.summary);
        assert!(worst(&d) < worst(&e).min(0.75), "seed {seed}: worst quadrotor error {} vs {}", worst(&d), worst(&e));
        assert!(e.summary.workspace_violations > 0, "seed {seed}: the guard: {:?}", e.summary);
    }
}
