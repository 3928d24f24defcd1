//! The joint EKF: Σ stays symmetric positive definite, the Joseph update equals the textbook
//! update, and the filter is consistent (NEES inside the χ² band) on simulated data.

use nalgebra::{DMatrix, DVector, Vector2, Vector3};
use occtrack_core::Scenario;
use occtrack_core::estimation::{Belief, JointEkf, Measurement};
use occtrack_core::geometry::{NO_OCCLUDER, OcclusionMode, Query, Visibility};
use occtrack_core::model::{JointModel, all_pairs};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use statrs::distribution::{ChiSquared, ContinuousCDF};

fn normal(rng: &mut ChaCha8Rng) -> f64 {
    StandardNormal.sample(rng)
}

#[test]
fn covariance_stays_spd_through_10000_random_steps() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let scenario = Scenario::default();
    let mut steps = 0;
    while steps < 10_000 {
        let n = rng.random_range(1..6);
        let model = JointModel::new(&scenario, n);
        let pairs = all_pairs(1, n, 1);
        let quads: Vec<Vector3<f64>> = (0..n)
            .map(|_| Vector3::new(rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0), rng.random_range(0.5..3.5)))
            .collect();
        let mut belief = Belief::initial(&scenario, &quads, Vector2::new(0.1, -0.2), Vector2::new(0.3, 0.0));
        let mut ekf = JointEkf::new(model.clone());
        for _ in 0..200 {
            let u: Vec<Vector3<f64>> =
                (0..n).map(|_| Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), 0.0)).collect();
            ekf.predict(&mut belief, &u).unwrap();
            for _ in 0..rng.random_range(0..2 * pairs.len()) {
                let pair = pairs[rng.random_range(0..pairs.len())];
                // Measurements far from the prediction, tiny and huge noise (distances up to
                // ~6 m give r up to 1e5·σ₀²), fractional availabilities.
                let z = model.measurement.predict(&belief.mean, pair)
                    + Vector3::new(normal(&mut rng), normal(&mut rng), normal(&mut rng)) * rng.random_range(0.0..0.5);
                let delta = [1.0, rng.random_range(0.0..1.0), 1e-6][rng.random_range(0..3)];
                ekf.update(&mut belief, &Measurement { pair, z }, delta).unwrap();
            }
            belief.check(&format!("random step {steps}")).unwrap();
            steps += 1;
        }
    }
}

#[test]
fn joseph_update_equals_the_textbook_update() {
    let scenario = Scenario::default();
    let model = JointModel::new(&scenario, 3);
    let quads = [Vector3::new(0.3, 0.0, 1.0), Vector3::new(-0.1, 0.2, 2.0), Vector3::new(0.0, -0.2, 3.0)];
    let mut belief = Belief::initial(&scenario, &quads, Vector2::new(0.05, 0.0), Vector2::zeros());
    let dim = belief.cov.nrows();
    let l = DMatrix::from_fn(dim, dim, |i, j| 0.002 * ((i * 7 + j * 3) % 11) as f64);
    belief.cov += &l * l.transpose();
    for pair in all_pairs(1, 3, 1) {
        let z = model.measurement.predict(&belief.mean, pair) + Vector3::new(0.01, -0.02, 0.005);
        for delta in [1.0, 0.3] {
            let mut ekf = JointEkf::new(model.clone());
            let mut b = belief.clone();
            ekf.update(&mut b, &Measurement { pair, z }, delta).unwrap();
            // Textbook: K = ΣHᵀ(HΣHᵀ + R/δ²)⁻¹, x += K(z − h), Σ = (I − KH)Σ.
            let h = model.measurement.jacobian(pair).dense(dim);
            let r =
                model.measurement.noise.covariance(model.measurement.distance(&belief.mean, pair)) / (delta * delta);
            let s = &h * &belief.cov * h.transpose() + DMatrix::from_column_slice(3, 3, r.as_slice());
            let k = &belief.cov * h.transpose() * s.try_inverse().unwrap();
            let innov = DVector::from_column_slice((z - model.measurement.predict(&belief.mean, pair)).as_slice());
            let mean = &belief.mean + &k * innov;
            let cov = (DMatrix::identity(dim, dim) - &k * &h) * &belief.cov;
            assert!((b.mean - mean).amax() < 1e-12, "{pair}");
            assert!((b.cov - cov).amax() < 1e-12, "{pair}");
        }
    }
}

#[test]
fn zero_availability_leaves_the_belief_unchanged() {
    let scenario = Scenario::default();
    let model = JointModel::new(&scenario, 2);
    let quads = [Vector3::new(0.3, 0.0, 1.0), Vector3::new(-0.1, 0.2, 2.0)];
    let belief = Belief::initial(&scenario, &quads, Vector2::zeros(), Vector2::zeros());
    let mut b = belief.clone();
    let pair = all_pairs(1, 2, 1)[0];
    JointEkf::new(model).update(&mut b, &Measurement { pair, z: Vector3::new(5.0, 5.0, 5.0) }, 0.0).unwrap();
    assert_eq!(b, belief);
}

#[test]
fn bad_inputs_are_errors_not_panics() {
    let scenario = Scenario::default();
    let model = JointModel::new(&scenario, 2);
    let quads = [Vector3::new(0.3, 0.0, 1.0), Vector3::new(-0.1, 0.2, 2.0)];
    let mut b = Belief::initial(&scenario, &quads, Vector2::zeros(), Vector2::zeros());
    let mut ekf = JointEkf::new(model);
    assert!(ekf.predict(&mut b, &[Vector3::zeros()]).is_err());
    assert!(ekf.predict(&mut b, &[Vector3::zeros(), Vector3::new(f64::NAN, 0.0, 0.0)]).is_err());
    let pair = all_pairs(1, 2, 1)[0];
    assert!(ekf.update(&mut b, &Measurement { pair, z: Vector3::new(f64::INFINITY, 0.0, 0.0) }, 1.0).is_err());
    b.cov[(0, 0)] = -1.0;
    assert!(b.check("test").is_err());
}

/// Monte Carlo consistency on a simple scene. The target's truth follows the filter's own
/// constant-velocity model (so the filter is the right model); two hovering quadrotors under
/// the global camera see each other and the target when exact visibility on the true
/// positions allows; measurements are drawn with R(d) at the true distance.
#[test]
fn target_nees_lies_in_the_chi_square_band() {
    let mut scenario = Scenario::default();
    scenario.target.sigma_a = 0.1;
    check_target_nees(&scenario);
}

/// The same consistency with pinhole cameras, bearing only and with depth (MODEL.md §3.1): the
/// filter is an extended Kalman filter now, linearised at its estimate, and must stay
/// consistent; the measurements are drawn with the sensor model's noise at the truth.
#[test]
fn target_nees_lies_in_the_chi_square_band_with_pixel_cameras() {
    for kind in [occtrack_core::settings::SensorKind::Pixel, occtrack_core::settings::SensorKind::PixelDepth] {
        let mut scenario = Scenario::default();
        scenario.target.sigma_a = 0.1;
        scenario.sensor.model = kind;
        // A noisier detector than the default 1 px, so that the filter's linearisation is used
        // over errors of centimetres, not millimetres.
        scenario.sensor.pixel_sigma = 8.0;
        check_target_nees(&scenario.validated().unwrap());
    }
}

fn check_target_nees(scenario: &Scenario) {
    let n = 2;
    let model = JointModel::new(scenario, n);
    let dyn_ = &model.dynamics;
    let mm = &model.measurement;
    let layout = model.layout.clone();
    let pairs = all_pairs(1, n, 1);
    let mut vis = Visibility::from_scenario(scenario);
    let runs = 200;
    let steps = 100;
    let mut nees = vec![0.0; steps];
    let mut received = 0usize;
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let start = [Vector3::new(0.0, 0.0, 2.5), Vector3::new(0.3, 0.0, 1.2)];
    for _ in 0..runs {
        let target0 = Vector2::new(0.2, 0.0);
        let mut belief = Belief::initial(scenario, &start, target0, Vector2::zeros());
        // Truth drawn from the prior.
        let chol = belief.cov.clone().cholesky().unwrap();
        let mut truth = &belief.mean + chol.l() * DVector::from_fn(layout.dim(), |_, _| normal(&mut rng));
        let mut ekf = JointEkf::new(model.clone());
        let u = vec![Vector3::zeros(); n];
        for slot in nees.iter_mut() {
            let w = DVector::from_fn(dyn_.noise_dim(), |r, _| {
                let sd =
                    if r < 3 * n { scenario.quadrotor.sigma_v * scenario.world.dt } else { scenario.target.sigma_a };
                sd * normal(&mut rng)
            });
            truth = dyn_.step(&truth, &u, Some(&w));
            ekf.predict(&mut belief, &u).unwrap();
            let bodies: Vec<Vector3<f64>> = (0..n).map(|i| layout.quad_position(&truth, i)).collect();
            let mut ms = Vec::new();
            for &pair in &pairs {
                let q = Query {
                    camera: mm.observer_position(&truth, pair.observer),
                    observed: layout.entity_point(&truth, pair.observed),
                    bodies: &bodies,
                    skip: [
                        pair.observer_quadrotor().unwrap_or(NO_OCCLUDER),
                        pair.observed_quadrotor().unwrap_or(NO_OCCLUDER),
                    ],
                };
                if vis.signed_distance(&q, OcclusionMode::Occluding, f64::INFINITY).visible() {
                    let v = Vector3::new(normal(&mut rng), normal(&mut rng), normal(&mut rng));
                    let r = if mm.sensor.is_position() {
                        v * mm.noise.variance(mm.distance(&truth, pair)).sqrt()
                    } else {
                        let cov = mm.sensor.noise(&mm.relative(&truth, pair), &mm.noise);
                        Vector3::from_fn(|a, _| if a < mm.sensor.dim() { v[a] * cov[(a, a)].sqrt() } else { 0.0 })
                    };
                    ms.push(Measurement { pair, z: mm.predict(&truth, pair) + r });
                }
            }
            received += ms.len();
            ekf.update_all(&mut belief, &ms).unwrap();
            *slot += belief.target_nees(&layout, 0, layout.target_position(&truth, 0)) / runs as f64;
        }
    }
    // The target must actually be observed for the test to mean something.
    assert!(received > runs * steps * 3, "only {received} measurements");
    // Average NEES over `runs` runs of a 2-dof quantity: runs·ANEES ~ χ²(2·runs).
    let chi = ChiSquared::new(2.0 * runs as f64).unwrap();
    let (lo, hi) = (chi.inverse_cdf(0.025) / runs as f64, chi.inverse_cdf(0.975) / runs as f64);
    let last = nees[steps - 1];
    eprintln!("{:?}: final ANEES {last:.3} in [{lo:.3}, {hi:.3}]?", scenario.sensor.model);
    assert!(lo <= last && last <= hi, "final ANEES {last} outside [{lo}, {hi}]");
    // Over the run, about 95% of the steps should be inside the band; require 85%.
    let inside = nees.iter().filter(|&&v| lo <= v && v <= hi).count();
    assert!(inside * 100 >= 85 * steps, "{inside} of {steps} steps inside [{lo}, {hi}]: {nees:?}");
}

#[test]
fn pixel_update_equals_the_textbook_extended_kalman_update() {
    // The EKF update of a pixel camera (MODEL.md §3.1) against the textbook one built
    // independently: H by central differences of h (not the sensor's analytic Jacobian), R from
    // the sensor's noise, K = ΣHᵀ(HΣHᵀ + R/δ²)⁻¹, x += K(z − h(x̂)), Σ = (I − KH)Σ.
    for kind in [occtrack_core::settings::SensorKind::Pixel, occtrack_core::settings::SensorKind::PixelDepth] {
        let mut scenario = Scenario::default();
        scenario.sensor.model = kind;
        let scenario = scenario.validated().unwrap();
        let model = JointModel::new(&scenario, 3);
        let mm = &model.measurement;
        let rows = mm.sensor.dim();
        let quads = [Vector3::new(0.3, 0.0, 1.0), Vector3::new(-0.1, 0.2, 2.0), Vector3::new(0.0, -0.2, 3.0)];
        let mut belief = Belief::initial(&scenario, &quads, Vector2::new(0.05, 0.0), Vector2::zeros());
        let dim = belief.cov.nrows();
        let l = DMatrix::from_fn(dim, dim, |i, j| 0.002 * ((i * 7 + j * 3) % 11) as f64);
        belief.cov += &l * l.transpose();
        let mut checked = 0;
        for pair in all_pairs(1, 3, 1) {
            // Only pairs whose observed lies below its camera have an image point.
            if mm.relative(&belief.mean, pair).z > -0.3 {
                continue;
            }
            let offset = Vector3::new(1.5, -2.0, if rows == 3 { 0.01 } else { 0.0 });
            let z = mm.predict(&belief.mean, pair) + offset;
            for delta in [1.0, 0.3] {
                let mut ekf = JointEkf::new(model.clone());
                let mut b = belief.clone();
                ekf.update(&mut b, &Measurement { pair, z }, delta).unwrap();
                let eps = 1e-6;
                let h = DMatrix::from_fn(rows, dim, |r, c| {
                    let (mut up, mut dn) = (belief.mean.clone(), belief.mean.clone());
                    up[c] += eps;
                    dn[c] -= eps;
                    (mm.predict(&up, pair)[r] - mm.predict(&dn, pair)[r]) / (2.0 * eps)
                });
                let r_full = mm.sensor.noise(&mm.relative(&belief.mean, pair), &mm.noise) / (delta * delta);
                let r = DMatrix::from_fn(rows, rows, |a, c| r_full[(a, c)]);
                let s = &h * &belief.cov * h.transpose() + r;
                let k = &belief.cov * h.transpose() * s.try_inverse().unwrap();
                let innov =
                    DVector::from_iterator(rows, (z - mm.predict(&belief.mean, pair)).iter().take(rows).copied());
                let mean = &belief.mean + &k * innov;
                let cov = (DMatrix::identity(dim, dim) - &k * &h) * &belief.cov;
                assert!((&b.mean - mean).amax() < 1e-7, "{kind:?} {pair}: mean");
                assert!((&b.cov - cov).amax() < 1e-7 * belief.cov.amax(), "{kind:?} {pair}: covariance");
                assert!((&b.mean - &belief.mean).amax() > 1e-4, "{kind:?} {pair}: the update must move the mean");
                checked += 1;
            }
        }
        assert!(checked >= 8, "{kind:?}: {checked} updates checked");
    }
}

/// A random SPD covariance of dimension `dim` with strong correlations (A Aᵀ + 0.1 I).
fn random_spd(rng: &mut ChaCha8Rng, dim: usize) -> DMatrix<f64> {
    let a = DMatrix::from_fn(dim, dim, |_, _| normal(rng));
    &a * a.transpose() + DMatrix::identity(dim, dim) * 0.1
}

#[test]
fn a_target_mean_outside_the_workspace_is_projected_to_its_conditional_mean() {
    // Independent reference: the Mahalanobis distance to the prior mean minimised over a fine
    // grid of the box's boundary (2·10⁵ points), then the Gaussian conditional mean
    // x̂ + Σ_{·,p} P⁻¹ (p − p̂) computed with a general solve.
    let scenario = Scenario::default();
    let [xr, yr] = [scenario.workspace.x, scenario.workspace.y];
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (mut edges, mut corners) = (0, 0);
    for case in 0..40 {
        let n = 2;
        let ekf = JointEkf::new(JointModel::new(&scenario, n));
        let t = ekf.model().layout.target(0);
        let dim = ekf.model().layout.dim();
        let mut belief =
            Belief { mean: DVector::from_fn(dim, |_, _| normal(&mut rng)), cov: random_spd(&mut rng, dim) };
        // The target 0.2–3 m outside on x, y or both.
        let out = |rng: &mut ChaCha8Rng, r: [f64; 2]| {
            if rng.random_range(0.0..1.0) < 0.5 {
                r[1] + rng.random_range(0.2..3.0)
            } else {
                r[0] - rng.random_range(0.2..3.0)
            }
        };
        match case % 3 {
            0 => belief.mean[t] = out(&mut rng, xr),
            1 => belief.mean[t + 1] = out(&mut rng, yr),
            _ => {
                belief.mean[t] = out(&mut rng, xr);
                belief.mean[t + 1] = out(&mut rng, yr);
            }
        }
        let prior = belief.clone();
        assert!(ekf.constrain(&mut belief));
        assert_eq!(belief.cov, prior.cov, "the covariance is left unchanged");

        let p0 = Vector2::new(prior.mean[t], prior.mean[t + 1]);
        let pinv = prior.cov.fixed_view::<2, 2>(t, t).into_owned().try_inverse().unwrap();
        let d = |p: Vector2<f64>| (p - p0).dot(&(pinv * (p - p0)));
        let m = 50_000;
        let mut best = (f64::INFINITY, Vector2::zeros());
        for k in 0..=m {
            let f = k as f64 / m as f64;
            let (x, y) = (xr[0] + f * (xr[1] - xr[0]), yr[0] + f * (yr[1] - yr[0]));
            for p in [Vector2::new(x, yr[0]), Vector2::new(x, yr[1]), Vector2::new(xr[0], y), Vector2::new(xr[1], y)] {
                let v = d(p);
                if v < best.0 {
                    best = (v, p);
                }
            }
        }
        let p = Vector2::new(belief.mean[t], belief.mean[t + 1]);
        assert!(p.x >= xr[0] && p.x <= xr[1] && p.y >= yr[0] && p.y <= yr[1], "case {case}: {p} is outside");
        // The grid's spacing is 1.2·10⁻⁴ m; its minimum can only be above the exact one.
        assert!(d(p) <= best.0 + 1e-9, "case {case}: {} against the grid's {}", d(p), best.0);
        assert!((p - best.1).norm() < 1e-3, "case {case}: {p} against the grid's {}", best.1);
        let expected = &prior.mean + prior.cov.columns(t, 2) * (pinv * (p - p0));
        assert!((&belief.mean - &expected).amax() < 1e-9, "case {case}");
        let on_corner = [xr, yr].iter().enumerate().all(|(a, r)| r.contains(&p[a]));
        if on_corner { corners += 1 } else { edges += 1 }
    }
    // Both kinds of solution were exercised.
    assert!(edges >= 10 && corners >= 3, "{edges} edge and {corners} corner solutions");
}

#[test]
fn a_target_never_seen_stays_in_the_workspace_and_only_its_mean_changes() {
    let scenario = Scenario::default();
    let quads = [Vector3::new(0.0, 0.0, 2.0)];
    let with = JointEkf::new(JointModel::new(&scenario, 1));
    let mut free = scenario.clone();
    free.target.within_workspace = false;
    let without = JointEkf::new(JointModel::new(&free, 1));
    let t = with.model().layout.target(0);
    // The target estimate runs at 0.6 m/s (as after a bad batch of measurements) and nobody
    // sees it for 100 s.
    let mut a = Belief::initial(&scenario, &quads, Vector2::new(0.5, 0.5), Vector2::new(-0.3, -0.5));
    let mut b = a.clone();
    for step in 0..1000 {
        with.predict(&mut a, &[Vector3::zeros()]).unwrap();
        without.predict(&mut b, &[Vector3::zeros()]).unwrap();
        assert_eq!(a.cov, b.cov, "step {step}");
        let p = Vector2::new(a.mean[t], a.mean[t + 1]);
        let [xr, yr] = [scenario.workspace.x, scenario.workspace.y];
        assert!(
            (xr[0]..=xr[1]).contains(&p.x) && (yr[0]..=yr[1]).contains(&p.y),
            "step {step}: the estimate left the workspace: {p}"
        );
        if step < 5 {
            // Inside the workspace the two filters are the same, bit for bit.
            assert_eq!(a.mean, b.mean, "step {step}");
        }
    }
    // Without the region the estimate runs on, 50 m past the workspace.
    assert!(b.mean[t + 1] < -40.0, "{}", b.mean[t + 1]);
    // With it the target is held at the boundary, not followed.
    assert!(a.mean[t + 1] == scenario.workspace.y[0], "{}", a.mean[t + 1]);
}

/// Average NEES of each target block over `runs` runs of a camera fixing `targets` (no
/// quadrotor) for `steps` steps, the truth drawn from `truth_motion` exactly (x⁺ = F x + w,
/// w ~ N(0, Q)) and filtered with `filter_motion`. Returns per target the final full-block
/// ANEES (of the filter's block, truth and filter sharing it) or, when the two models differ in
/// dimension, of the position alone, with its degrees of freedom.
fn target_block_anees(
    truth_motion: &[occtrack_core::model::TargetMotion],
    filter_motion: &[occtrack_core::model::TargetMotion],
    runs: usize,
    steps: usize,
) -> Vec<(f64, usize)> {
    use occtrack_core::model::{Dynamics, Entity, MeasurementModel, NoiseModel, Observer, Pair};
    let dt = 0.1;
    let truth_dyn = Dynamics::new(0, dt, 0.0, truth_motion);
    let filter_dyn = Dynamics::new(0, dt, 0.0, filter_motion);
    let (tl, fl) = (truth_dyn.layout().clone(), filter_dyn.layout().clone());
    // Constant noise (k = 0): the problem is linear-Gaussian, so the filter is exact.
    let noise = NoiseModel { sigma0: 0.05, k: 0.0 };
    let camera = vec![Vector3::new(0.0, 0.0, 3.0)];
    let model = JointModel {
        layout: fl.clone(),
        dynamics: filter_dyn,
        measurement: MeasurementModel::new(fl.clone(), camera, noise),
        target_region: None,
    };
    let mut ekf = JointEkf::new(model.clone());
    let m = tl.targets();
    let prior_sd = |layout: &occtrack_core::model::StateLayout, motion: &[occtrack_core::model::TargetMotion]| {
        let mut sd = DVector::zeros(layout.dim());
        for (j, mo) in motion.iter().enumerate() {
            let t = layout.target(j);
            for a in 0..layout.target_dim(j) {
                sd[t + a] = [0.05, 0.1, mo.sigma_a()][a / 2];
            }
        }
        sd
    };
    let (truth_sd, filter_sd) = (prior_sd(&tl, truth_motion), prior_sd(&fl, filter_motion));
    // w ~ N(0, W) through V: W is positive definite (Q itself need not be: the constant-velocity
    // block's has rank 2).
    let w_truth = truth_dyn.noise_covariance().cholesky().expect("W is positive definite");
    let mut rng = ChaCha8Rng::seed_from_u64(31);
    let mut anees = vec![0.0; m];
    for _ in 0..runs {
        let mut truth = DVector::from_fn(tl.dim(), |r, _| truth_sd[r] * normal(&mut rng));
        let mut belief =
            Belief { mean: DVector::zeros(fl.dim()), cov: DMatrix::from_diagonal(&filter_sd.map(|s| s * s)) };
        for j in 0..m {
            // The filter starts at the truth's prior mean (zero) on the components it shares.
            belief.mean.fixed_rows_mut::<4>(fl.target(j)).fill(0.0);
        }
        for _ in 0..steps {
            let w = w_truth.l() * DVector::from_fn(truth_dyn.noise_dim(), |_, _| normal(&mut rng));
            truth = truth_dyn.step(&truth, &[], Some(&w));
            ekf.predict(&mut belief, &[]).unwrap();
            let ms: Vec<Measurement> = (0..m)
                .map(|j| {
                    let pair = Pair { observer: Observer::Camera(0), observed: Entity::Target(j) };
                    let p = tl.entity_point(&truth, Entity::Target(j));
                    let r = Vector3::new(normal(&mut rng), normal(&mut rng), normal(&mut rng)) * noise.sigma0;
                    Measurement { pair, z: p + r }
                })
                .collect();
            ekf.update_all(&mut belief, &ms).unwrap();
        }
        for j in 0..m {
            let same = tl.target_dim(j) == fl.target_dim(j);
            let d = if same { fl.target_dim(j) } else { 2 };
            let e = truth.rows(tl.target(j), d) - belief.mean.rows(fl.target(j), d);
            let p = belief.cov.view((fl.target(j), fl.target(j)), (d, d)).into_owned();
            anees[j] += e.dot(&p.cholesky().unwrap().solve(&e)) / runs as f64;
        }
    }
    (0..m).map(|j| (anees[j], if tl.target_dim(j) == fl.target_dim(j) { fl.target_dim(j) } else { 2 })).collect()
}

#[test]
fn several_targets_and_the_singer_model_are_filtered_consistently() {
    use occtrack_core::model::TargetMotion;
    let singer = TargetMotion::Singer { sigma_a: 1.3, correlation_time: 3.0 };
    let cv = TargetMotion::ConstantVelocity { sigma_a: 0.8 };
    let runs = 300;
    let band = |dof: usize| {
        let chi = ChiSquared::new((dof * runs) as f64).unwrap();
        (chi.inverse_cdf(0.0025) / runs as f64, chi.inverse_cdf(0.9975) / runs as f64)
    };
    // Each target block (a Singer target, a constant-velocity one) filtered with its own model:
    // the final ANEES of the whole block within the two-sided 99.5 % band of χ²(d·runs)/runs.
    for (j, (a, dof)) in target_block_anees(&[singer, cv], &[singer, cv], runs, 60).into_iter().enumerate() {
        let (lo, hi) = band(dof);
        eprintln!("target {j} ({dof} states): ANEES {a:.3} in [{lo:.3}, {hi:.3}]?");
        assert!(lo <= a && a <= hi, "target {j} ({dof} states): ANEES {a} outside [{lo}, {hi}]");
    }
    // The check can fail: the same Singer target filtered as constant velocity with its σ_a
    // (white acceleration held per step, far too little velocity change) is overconfident.
    let (a, dof) = target_block_anees(&[singer], &[cv_like(singer)], runs, 60)[0];
    let hi = band(dof).1;
    assert!(a > 1.3 * hi, "a mismatched model's position ANEES {a} should be well above the band's top {hi}");
}

/// The constant-velocity model with the Singer model's σ_a.
fn cv_like(m: occtrack_core::model::TargetMotion) -> occtrack_core::model::TargetMotion {
    occtrack_core::model::TargetMotion::ConstantVelocity { sigma_a: m.sigma_a() }
}
