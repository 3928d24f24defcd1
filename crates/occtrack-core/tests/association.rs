//! Data association of unlabelled detections (MODEL.md §5.1): the nearest-neighbour assignment
//! against a brute-force search over every assignment, the PDA update against the textbook
//! formulas with a dense H, and JPDA's association probabilities against the closed form of a
//! one-target scan.

use nalgebra::{DMatrix, DVector, Vector3};
use occtrack_core::Scenario;
use occtrack_core::estimation::association::{CLUTTER_DENSITY_FLOOR, nearest_neighbour};
use occtrack_core::estimation::{Associator, Belief, JointEkf, Measurement};
use occtrack_core::model::{Entity, JointModel, Observer, Pair, TargetMotion};
use occtrack_core::settings::Association;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The log-likelihood ratio of an assignment as the module docs define it: Σ L_dj over its
/// pairs; `None` if it assigns a target twice or a pair that is not a candidate.
fn assignment_score(gated: &[Vec<(usize, f64)>], a: &[Option<usize>]) -> Option<f64> {
    let mut used = Vec::new();
    let mut score = 0.0;
    for (d, j) in a.iter().enumerate() {
        if let Some(j) = j {
            if used.contains(j) {
                return None;
            }
            used.push(*j);
            score += gated[d].iter().find(|g| g.0 == *j)?.1;
        }
    }
    Some(score)
}

/// The best score over every assignment (each detection to nothing or any of the m targets).
fn brute_force(gated: &[Vec<(usize, f64)>], m: usize) -> f64 {
    let n = gated.len();
    let mut best = f64::NEG_INFINITY;
    let mut a = vec![None; n];
    for code in 0..(m + 1).pow(n as u32) {
        let mut c = code;
        for slot in a.iter_mut() {
            let v = c % (m + 1);
            c /= m + 1;
            *slot = (v < m).then_some(v);
        }
        if let Some(score) = assignment_score(gated, &a) {
            best = best.max(score);
        }
    }
    best
}

#[test]
fn nearest_neighbour_is_the_most_probable_assignment() {
    let mut rng = ChaCha8Rng::seed_from_u64(22);
    let (mut differs_from_greedy, mut assigned, mut left) = (0, 0, 0);
    for case in 0..400 {
        let n = rng.random_range(1..6);
        let m = rng.random_range(1..5);
        // Log-likelihood ratios of either sign (a negative one: likelier clutter); some pairs
        // are not candidates.
        let gated: Vec<Vec<(usize, f64)>> = (0..n)
            .map(|_| {
                (0..m)
                    .filter_map(|j| {
                        let l = rng.random_range(-5.0..20.0);
                        rng.random_bool(0.7).then_some((j, l))
                    })
                    .collect()
            })
            .collect();
        let a = nearest_neighbour(&gated);
        let score = assignment_score(&gated, &a).unwrap_or_else(|| panic!("case {case}: infeasible {a:?}"));
        let best = brute_force(&gated, m);
        // The solver works in integer units of 1e-9 per entry.
        assert!((score - best).abs() <= 1e-8 * n as f64, "case {case}: score {score}, best {best}, {a:?}");
        assigned += a.iter().flatten().count();
        left += a.iter().zip(&gated).filter(|(a, g)| a.is_none() && !g.is_empty()).count();
        // Greedy: each detection in turn takes its best free candidate with a positive ratio.
        let mut used = vec![false; m];
        let greedy: Vec<Option<usize>> = gated
            .iter()
            .map(|row| {
                let j = row.iter().filter(|g| !used[g.0] && g.1 > 0.0).max_by(|x, y| x.1.total_cmp(&y.1)).map(|g| g.0);
                if let Some(j) = j {
                    used[j] = true;
                }
                j
            })
            .collect();
        if assignment_score(&gated, &greedy).is_some_and(|g| g < best - 1e-6) {
            differs_from_greedy += 1;
        }
    }
    // Guards: the cases must assign detections, leave candidates to clutter, and contain
    // conflicts a greedy choice gets wrong.
    assert!(assigned > 500 && left > 20, "assigned {assigned}, left to clutter {left}");
    assert!(differs_from_greedy > 20, "only {differs_from_greedy} cases where greedy is worse");
}

/// Two targets, two quadrotors under the global camera, a correlated prior; the noise grows
/// less with distance than the default's (k = 1 m⁻⁴) so that the targets' gates are apart.
fn problem() -> (Scenario, JointModel, Belief) {
    let mut scenario = Scenario::default();
    scenario.sensor.noise_k = 1.0;
    let cv = TargetMotion::ConstantVelocity { sigma_a: 1.0 };
    let model = JointModel::with_targets(&scenario, 2, &[cv, cv]);
    let layout = &model.layout;
    let dim = layout.dim();
    let mut mean = DVector::zeros(dim);
    mean.fixed_rows_mut::<3>(layout.quadrotor(0)).copy_from(&Vector3::new(0.2, 0.0, 1.2));
    mean.fixed_rows_mut::<3>(layout.quadrotor(1)).copy_from(&Vector3::new(-0.3, 0.1, 2.0));
    for (j, x) in [(0, 0.3), (1, -1.5)] {
        mean[layout.target(j)] = x;
        mean[layout.target(j) + 1] = 0.1;
    }
    let l = DMatrix::from_fn(dim, dim, |i, k| 0.004 * (((i * 5 + k * 3) % 7) as f64 - 3.0));
    let cov = DMatrix::from_diagonal_element(dim, dim, 4e-3) + &l * l.transpose();
    (scenario, model, Belief { mean, cov })
}

#[test]
fn pda_update_equals_the_textbook_formulas() {
    // Bar-Shalom, Daum and Huang (2009), eq. 30–36, with the dense H:
    // K = ΣHᵀS⁻¹, x' = x + Kν̄, Σ' = β₀Σ + (1 − β₀)(Σ − KSKᵀ) + K(Σβνν ᵀ − ν̄ν̄ᵀ)Kᵀ.
    let (_, model, belief) = problem();
    let dim = belief.cov.nrows();
    let mm = &model.measurement;
    for observer in [Observer::Camera(0), Observer::Quadrotor(1)] {
        let pair = Pair { observer, observed: Entity::Target(0) };
        let zp = mm.predict(&belief.mean, pair);
        let zs = [zp + Vector3::new(0.02, -0.01, 0.005), zp + Vector3::new(-0.03, 0.02, 0.0)];
        for betas in [[0.6, 0.3], [1.0, 0.0], [0.2, 0.1]] {
            let mut ekf = JointEkf::new(model.clone());
            let mut b = belief.clone();
            let r = ekf.update_pda(&mut b, pair, &zs, &betas).unwrap();
            let h = mm.jacobian(pair).dense(dim);
            let r_ref = mm.noise.variance(mm.distance(&belief.mean, pair));
            assert_eq!(r, r_ref);
            let s = &h * &belief.cov * h.transpose() + DMatrix::identity(3, 3) * r_ref;
            let k = &belief.cov * h.transpose() * s.clone().try_inverse().unwrap();
            let nus: Vec<DVector<f64>> = zs.iter().map(|z| DVector::from_column_slice((z - zp).as_slice())).collect();
            let nu_bar = &nus[0] * betas[0] + &nus[1] * betas[1];
            let beta0 = 1.0 - betas[0] - betas[1];
            let mut spread = -&nu_bar * nu_bar.transpose();
            for (nu, beta) in nus.iter().zip(betas) {
                spread += nu * nu.transpose() * beta;
            }
            let mean = &belief.mean + &k * &nu_bar;
            let updated = &belief.cov - &k * &s * k.transpose();
            let cov = &belief.cov * beta0 + updated * (1.0 - beta0) + &k * spread * k.transpose();
            assert!((&b.mean - mean).amax() < 1e-12, "{pair} {betas:?}");
            assert!((&b.cov - cov).amax() < 1e-12, "{pair} {betas:?}");
            b.check("pda").unwrap();
        }
    }
}

#[test]
fn pda_with_one_certain_detection_is_the_kalman_update() {
    let (_, model, belief) = problem();
    let pair = Pair { observer: Observer::Quadrotor(0), observed: Entity::Target(0) };
    let z = model.measurement.predict(&belief.mean, pair) + Vector3::new(0.01, 0.02, -0.01);
    let mut ekf = JointEkf::new(model.clone());
    let (mut a, mut b) = (belief.clone(), belief.clone());
    ekf.update(&mut a, &Measurement { pair, z }, 1.0).unwrap();
    ekf.update_pda(&mut b, pair, &[z], &[1.0]).unwrap();
    assert!((&a.mean - &b.mean).amax() < 1e-14);
    assert!((&a.cov - &b.cov).amax() < 1e-14);
}

#[test]
fn jpda_weights_of_a_one_target_scan_have_the_closed_form() {
    // One target in the scan's gates, two detections: the events are "neither" (weight
    // 1 − P), "d is the target" (P N(ν_d; S)/κ(z_d)), P = p_D δ P_G, so β_d = w_d / Σ w (the
    // PDA weights of Bar-Shalom et al. 2009, eq. 16 with a non-parametric clutter density).
    let (mut scenario, model, belief) = problem();
    scenario.sensor.labelled = false;
    scenario.sensor.detection_probability = 0.9;
    scenario.sensor.clutter_rate = 2.0;
    scenario.sensor.association = Association::Jpda;
    let assoc = Associator::from_scenario(&scenario);
    let observer = Observer::Quadrotor(0);
    let pair = Pair { observer, observed: Entity::Target(0) };
    let mm = &model.measurement;
    let zp = mm.predict(&belief.mean, pair);
    // Target 1 is 1.8 m away from target 0: these detections are outside its gate.
    let zs = [zp + Vector3::new(0.03, -0.02, 0.01), zp + Vector3::new(-0.1, 0.08, 0.02)];
    let mut ekf = JointEkf::new(model.clone());
    let mut fused = belief.clone();
    let mut fates = Vec::new();
    let availability = [0.8, 0.6];
    assoc.fuse_scan(&mut ekf, &mut fused, observer, &zs, &availability, &mut fates).unwrap();
    // The closed form.
    let mut ekf2 = JointEkf::new(model.clone());
    let altitude = mm.observer_position(&belief.mean, observer).z;
    let pd = 0.9 * availability[0] * scenario.sensor.gate_probability;
    let mut w = Vec::new();
    for z in &zs {
        let other = Pair { observer, observed: Entity::Target(1) };
        let (nu1, s1, _) = ekf2.innovation(&belief, other, z).unwrap();
        let d2_other = nu1.dot(&(s1.try_inverse().unwrap() * nu1));
        assert!(d2_other > assoc.gate, "target 1 must be gated out: d² {d2_other}, nu {nu1:?}");
        let (nu, s, _) = ekf2.innovation(&belief, pair, z).unwrap();
        // The clutter density at the distance the (relative) detection shows.
        let r = mm.noise.variance(z.norm());
        let d2 = nu.dot(&(s.try_inverse().unwrap() * nu));
        assert!(d2 < assoc.gate);
        let density = (-0.5 * d2).exp() / ((2.0 * std::f64::consts::PI).powi(3) * s.determinant()).sqrt();
        let kappa = assoc.clutter_density(altitude, z.z + altitude, r);
        assert!(kappa > CLUTTER_DENSITY_FLOOR, "the clutter density must be the model's");
        w.push(pd * density / kappa);
    }
    let total = w[0] + w[1] + (1.0 - pd);
    let betas = [w[0] / total, w[1] / total];
    assert!(betas[0] > 0.05 && betas[1] > 0.05 && 1.0 - betas[0] - betas[1] > 1e-3, "non-trivial weights {betas:?}");
    let mut expected = belief.clone();
    ekf2.update_pda(&mut expected, pair, &zs, &betas).unwrap();
    assert!((&fused.mean - &expected.mean).amax() < 1e-12);
    assert!((&fused.cov - &expected.cov).amax() < 1e-12);
    // The fates: a detection is the target's when β_d beats its clutter probability 1 − β_d.
    assert!(betas.iter().any(|&b| b > 0.5) && betas.iter().any(|&b| b < 0.5), "both fates occur: {betas:?}");
    for (d, f) in fates.iter().enumerate() {
        if betas[d] > 1.0 - betas[d] {
            assert_eq!(f.associated, Some(0));
            assert!((f.weight - betas[d]).abs() < 1e-12);
        } else {
            assert_eq!(f.associated, None);
        }
    }
}

#[test]
fn nearest_neighbour_scan_of_correct_detections_is_the_labelled_update() {
    // Detections of both targets in reverse order: the scan assigns each to its target and
    // fuses them in target order, which is the labelled filter's order, to the bit.
    let (mut scenario, model, belief) = problem();
    scenario.sensor.labelled = false;
    scenario.sensor.association = Association::Gnn;
    let assoc = Associator::from_scenario(&scenario);
    let observer = Observer::Camera(0);
    let pairs = [0, 1].map(|j| Pair { observer, observed: Entity::Target(j) });
    let zs: Vec<Vector3<f64>> = pairs
        .iter()
        .map(|p| model.measurement.predict(&belief.mean, *p) + Vector3::new(0.004, -0.003, 0.002))
        .collect();
    let mut ekf = JointEkf::new(model.clone());
    let mut labelled = belief.clone();
    for (p, z) in pairs.iter().zip(&zs) {
        ekf.update(&mut labelled, &Measurement { pair: *p, z: *z }, 1.0).unwrap();
    }
    let mut scan = belief.clone();
    let mut fates = Vec::new();
    let reversed = [zs[1], zs[0]];
    assoc.fuse_scan(&mut ekf, &mut scan, observer, &reversed, &[1.0, 0.3], &mut fates).unwrap();
    assert_eq!(fates.iter().map(|f| f.associated).collect::<Vec<_>>(), [Some(1), Some(0)]);
    assert_eq!(scan, labelled);
    // A detection far from both targets is clutter and changes nothing.
    let mut untouched = belief.clone();
    fates.clear();
    assoc
        .fuse_scan(&mut ekf, &mut untouched, observer, &[Vector3::new(5.0, 5.0, 0.0)], &[1.0, 1.0], &mut fates)
        .unwrap();
    assert_eq!(fates[0].associated, None);
    assert_eq!(untouched, belief);
    // A target the camera cannot see (δ = 0) takes no detection, even its own.
    let mut unseen = belief.clone();
    fates.clear();
    assoc.fuse_scan(&mut ekf, &mut unseen, observer, &zs[..1], &[0.0, 1.0], &mut fates).unwrap();
    assert_eq!(fates[0].associated, None);
    assert_eq!(unseen, belief);
}
