//! Data association of unlabelled detections (MODEL.md §5.1): the nearest-neighbour assignment
//! against a brute-force search over every assignment, the PDA update against the textbook
//! formulas with a dense H, and JPDA's association probabilities against the closed form of a
//! one-target scan.

use nalgebra::{DMatrix, DVector, Vector3};
use occtrack_core::Scenario;
use occtrack_core::estimation::association::{
    CLUTTER_DENSITY_FLOOR, TRACK_CONFIDENT_LOG_ODDS, TRACK_LOST_LOG_ODDS, nearest_neighbour,
};
use occtrack_core::estimation::{Associator, Belief, JointEkf, Measurement, TrackQuality};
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
            let nus: Vec<DVector<f64>> = zs.iter().map(|z| DVector::from_column_slice((z - zp).as_slice())).collect();
            let (mean, cov) = textbook_pda(&belief, &h, &s, &nus, &betas);
            assert!((&b.mean - mean).amax() < 1e-12, "{pair} {betas:?}");
            assert!((&b.cov - cov).amax() < 1e-12, "{pair} {betas:?}");
            b.check("pda").unwrap();
        }
    }
}

/// The PDA update of Bar-Shalom, Daum and Huang (2009), eq. 30–36, with a dense H and S:
/// K = ΣHᵀS⁻¹, x' = x + Kν̄, Σ' = β₀Σ + (1 − β₀)(Σ − KSKᵀ) + K(Σ β ν νᵀ − ν̄ν̄ᵀ)Kᵀ.
fn textbook_pda(
    belief: &Belief,
    h: &DMatrix<f64>,
    s: &DMatrix<f64>,
    nus: &[DVector<f64>],
    betas: &[f64],
) -> (DVector<f64>, DMatrix<f64>) {
    let k = &belief.cov * h.transpose() * s.clone().try_inverse().unwrap();
    let nu_bar = nus.iter().zip(betas).fold(DVector::zeros(s.nrows()), |acc, (nu, b)| acc + nu * *b);
    let beta0 = 1.0 - betas.iter().sum::<f64>();
    let mut spread = -&nu_bar * nu_bar.transpose();
    for (nu, beta) in nus.iter().zip(betas) {
        spread += nu * nu.transpose() * *beta;
    }
    let mean = &belief.mean + &k * &nu_bar;
    let updated = &belief.cov - &k * s * k.transpose();
    (mean, &belief.cov * beta0 + updated * (1.0 - beta0) + &k * spread * k.transpose())
}

#[test]
fn targets_only_pda_is_the_schmidt_update_in_joseph_form() {
    // With the gain's quadrotor rows zero (K_s), the PDA update in Joseph form:
    // x' = x + K_s ν̄, Σ' = β₀Σ + (1 − β₀)((I − K_s H)Σ(I − K_s H)ᵀ + K_s R K_sᵀ) + K_s P̃ K_sᵀ.
    // The quadrotors' means and covariance block do not move; the targets' do; Σ stays SPD.
    // Against the full update: the targets-only one leaves more variance (a suboptimal gain).
    let (_, model, mut belief) = problem();
    let dim = belief.cov.nrows();
    // Correlate the quadrotors with the target, as a filter does.
    let l = DMatrix::from_fn(dim, dim, |i, j| 0.01 * (((i * 5 + j * 7) % 9) as f64 - 4.0) / 4.0);
    belief.cov += &l * l.transpose();
    let mm = &model.measurement;
    let layout = &model.layout;
    let quads = 3 * layout.quadrotors();
    for observer in [Observer::Camera(0), Observer::Quadrotor(1)] {
        let pair = Pair { observer, observed: Entity::Target(0) };
        let zp = mm.predict(&belief.mean, pair);
        let zs = [zp + Vector3::new(0.02, -0.01, 0.005), zp + Vector3::new(-0.03, 0.02, 0.0)];
        for betas in [[0.6, 0.3], [1.0, 0.0]] {
            let mut ekf = JointEkf::new(model.clone());
            let mut b = belief.clone();
            let r = ekf.update_pda_targets_only(&mut b, pair, &zs, &betas).unwrap();
            let h = mm.jacobian(pair).dense(dim);
            let rm = DMatrix::identity(3, 3) * r;
            let s = &h * &belief.cov * h.transpose() + &rm;
            let mut k = &belief.cov * h.transpose() * s.try_inverse().unwrap();
            k.rows_mut(0, quads).fill(0.0);
            let nus: Vec<DVector<f64>> = zs.iter().map(|z| DVector::from_column_slice((z - zp).as_slice())).collect();
            let nu_bar = &nus[0] * betas[0] + &nus[1] * betas[1];
            let beta0 = 1.0 - betas[0] - betas[1];
            let mut spread = -&nu_bar * nu_bar.transpose();
            for (nu, beta) in nus.iter().zip(betas) {
                spread += nu * nu.transpose() * beta;
            }
            let a = DMatrix::identity(dim, dim) - &k * &h;
            let joseph = &a * &belief.cov * a.transpose() + &k * &rm * k.transpose();
            let cov = &belief.cov * beta0 + joseph * (1.0 - beta0) + &k * spread * k.transpose();
            let mean = &belief.mean + &k * &nu_bar;
            assert!((&b.mean - &mean).amax() < 1e-12, "{pair} {betas:?}");
            assert!((&b.cov - &cov).amax() < 1e-12, "{pair} {betas:?}");
            b.check("targets-only pda").unwrap();
            assert_eq!(b.mean.rows(0, quads), belief.mean.rows(0, quads), "{pair}: the quadrotors stay");
            assert_eq!(b.cov.view((0, 0), (quads, quads)), belief.cov.view((0, 0), (quads, quads)));
            let t = layout.target(0);
            assert!((b.mean[t] - belief.mean[t]).abs() > 1e-4, "{pair}: the target moves");
            let mut full = belief.clone();
            JointEkf::new(model.clone()).update_pda(&mut full, pair, &zs, &betas).unwrap();
            assert!(b.cov.trace() > full.cov.trace(), "{pair}: a suboptimal gain leaves more variance");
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
    // Every detection informs the quadrotors here (the rule of an ambiguous scan is the test
    // below).
    scenario.sensor.localizing_weight = 0.0;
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
    let evidence = assoc.fuse_scan(&mut ekf, &mut fused, observer, &zs, &availability, &mut fates).unwrap();
    // The closed form: target 1 gated out of both detections, target 0 in, the clutter density
    // the model's (not its floor).
    let mut ekf2 = JointEkf::new(model.clone());
    let altitude = mm.observer_position(&belief.mean, observer).z;
    for z in &zs {
        let other = Pair { observer, observed: Entity::Target(1) };
        let (nu1, s1, _) = ekf2.innovation(&belief, other, z).unwrap();
        let d2_other = nu1.dot(&(s1.try_inverse().unwrap() * nu1));
        assert!(d2_other > assoc.gate, "target 1 must be gated out: d² {d2_other}, nu {nu1:?}");
        let (nu, s, _) = ekf2.innovation(&belief, pair, z).unwrap();
        assert!(nu.dot(&(s.try_inverse().unwrap() * nu)) < assoc.gate);
        let kappa = assoc.clutter_density(altitude, z.z + altitude, mm.noise.variance(z.norm()));
        assert!(kappa > CLUTTER_DENSITY_FLOOR, "the clutter density must be the model's");
    }
    let (betas, total) = pda_weights(&scenario, &model, &belief, observer, &zs, &availability);
    let betas = [betas[0], betas[1]];
    // The scan's evidence of the track quality: Λ_0 = (1 − P) + Σ_d P N_d/κ_d, the events'
    // total; target 1, gated out of both detections, has only its missed detection, 1 − P_1.
    assert!((evidence[0] - total.ln()).abs() < 1e-12, "ln Λ_0 {} against {}", evidence[0], total.ln());
    let p1 = 0.9 * availability[1] * scenario.sensor.gate_probability;
    assert!((evidence[1] - (1.0 - p1).ln()).abs() < 1e-12);
    assert!(evidence[0] > 0.0, "detections where the track predicts raise its quality");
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
fn an_ambiguous_scan_informs_the_target_alone() {
    // With JPDA, a scan's detections of a target move the quadrotors' estimates only when one
    // of them carries β ≥ sensor.localizing_weight; below, the Schmidt update. Two detections
    // with β from the closed form (below), the threshold just above and just below the larger.
    let (mut scenario, model, belief) = problem();
    scenario.sensor.labelled = false;
    scenario.sensor.detection_probability = 0.9;
    scenario.sensor.clutter_rate = 2.0;
    let observer = Observer::Quadrotor(0);
    let pair = Pair { observer, observed: Entity::Target(0) };
    let zp = model.measurement.predict(&belief.mean, pair);
    let zs = [zp + Vector3::new(0.03, -0.02, 0.01), zp + Vector3::new(-0.1, 0.08, 0.02)];
    let availability = [0.8, 0.6];
    let (betas, _) = pda_weights(&scenario, &model, &belief, observer, &zs, &availability);
    let top = betas.iter().copied().fold(0.0, f64::max);
    assert!(top > 0.05 && top < 0.95, "an ambiguous scan: β {betas:?}");
    let fuse = |min: f64| {
        let mut sc = scenario.clone();
        sc.sensor.localizing_weight = min;
        let assoc = Associator::from_scenario(&sc);
        let mut b = belief.clone();
        let mut fates = Vec::new();
        assoc.fuse_scan(&mut JointEkf::new(model.clone()), &mut b, observer, &zs, &availability, &mut fates).unwrap();
        (b, fates)
    };
    let (joint, joint_fates) = fuse(top * 0.99);
    let (alone, alone_fates) = fuse(top * 1.01);
    assert!(joint_fates.iter().all(|f| !f.targets_only) && alone_fates.iter().all(|f| f.targets_only));
    // Schmidt: the quadrotors' means and their block untouched, the target moved.
    let nq = 3 * model.layout.quadrotors();
    assert_eq!(alone.mean.rows(0, nq), belief.mean.rows(0, nq));
    assert_eq!(alone.cov.view((0, 0), (nq, nq)), belief.cov.view((0, 0), (nq, nq)));
    let t = model.layout.target(0);
    assert!((alone.mean[t] - belief.mean[t]).abs() > 1e-4, "the target moves");
    // The full update moves the observing quadrotor (not vacuous: the two rules differ).
    let q = model.layout.quadrotor(0);
    assert!((joint.mean.fixed_rows::<3>(q) - belief.mean.fixed_rows::<3>(q)).norm() > 1e-4);
    // Each equals its update with the closed-form β: the PDA, and its Schmidt form.
    let mut e = JointEkf::new(model.clone());
    let mut reference = belief.clone();
    e.update_pda_targets_only(&mut reference, pair, &zs, &betas).unwrap();
    assert!((&alone.mean - &reference.mean).amax() < 1e-12 && (&alone.cov - &reference.cov).amax() < 1e-12);
    let mut reference = belief.clone();
    e.update_pda(&mut reference, pair, &zs, &betas).unwrap();
    assert!((&joint.mean - &reference.mean).amax() < 1e-12 && (&joint.cov - &reference.cov).amax() < 1e-12);
}

/// β_d of a one-target scan in closed form (see the JPDA test): w_d = P N(ν_d; S)/κ(z_d),
/// β_d = w_d / (Σ w + 1 − P), P = p_D δ P_G, target 1 gated out; and the events' total
/// Σ w + 1 − P.
fn pda_weights(
    scenario: &Scenario,
    model: &JointModel,
    belief: &Belief,
    observer: Observer,
    zs: &[Vector3<f64>],
    availability: &[f64],
) -> (Vec<f64>, f64) {
    let assoc = Associator::from_scenario(scenario);
    let mm = &model.measurement;
    let pair = Pair { observer, observed: Entity::Target(0) };
    let mut ekf = JointEkf::new(model.clone());
    let altitude = mm.observer_position(&belief.mean, observer).z;
    let pd = scenario.sensor.detection_probability * availability[0] * scenario.sensor.gate_probability;
    let w: Vec<f64> = zs
        .iter()
        .map(|z| {
            let (nu, s, _) = ekf.innovation(belief, pair, z).unwrap();
            let d2 = nu.dot(&(s.try_inverse().unwrap() * nu));
            let density = (-0.5 * d2).exp() / ((2.0 * std::f64::consts::PI).powi(3) * s.determinant()).sqrt();
            pd * density / assoc.clutter_density(altitude, z.z + altitude, mm.noise.variance(z.norm()))
        })
        .collect();
    let total = w.iter().sum::<f64>() + 1.0 - pd;
    (w.iter().map(|x| x / total).collect(), total)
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

#[test]
fn track_quality_finds_a_track_lost_after_repeated_misses_and_keeps_a_good_one() {
    // A camera that should see the target (δ = 1, p_D = 0.9) and sees nothing near the estimate
    // lowers the log-odds by ln(1 − 0.9 P_G) ≈ ln 0.1 per scan: from the cap ln 999 to below
    // ln(1/99) takes ⌈(ln 999 + ln 99)/(−ln(1 − 0.9 P_G))⌉ = ⌈11.50/2.29⌉ = 6 scans (P_G =
    // 0.999). Two detections where the track predicts for every miss keep the track.
    let (mut scenario, model, belief) = problem();
    scenario.sensor.labelled = false;
    scenario.sensor.detection_probability = 0.9;
    scenario.sensor.clutter_rate = 1.0;
    let assoc = Associator::from_scenario(&scenario);
    let observer = Observer::Quadrotor(0);
    let mut ekf = JointEkf::new(model.clone());
    let mut fates = Vec::new();
    let miss = assoc.fuse_scan(&mut ekf, &mut belief.clone(), observer, &[], &[1.0, 0.0], &mut fates).unwrap();
    let p = 0.9 * scenario.sensor.gate_probability;
    assert!((miss[0] - (1.0 - p).ln()).abs() < 1e-12 && miss[1] == 0.0, "{miss:?}");
    let scans = ((TRACK_CONFIDENT_LOG_ODDS - TRACK_LOST_LOG_ODDS) / -miss[0]).ceil() as usize;
    assert_eq!(scans, 6);
    let mut quality = TrackQuality::new(2);
    for k in 1..=scans {
        quality.add(&miss);
        let lost = quality.take_lost(0);
        assert_eq!(lost, k == scans, "scan {k}: log-odds {}", quality.log_odds(0));
        assert!(!quality.take_lost(1), "an unseen target keeps its track");
    }
    assert_eq!(quality.log_odds(0), 0.0, "a lost track restarts at even odds");
    assert!(quality.reacquiring(0) && !quality.reacquiring(1), "target 0 is being re-acquired");
    // Misses with a detection at the prediction in between: the track holds.
    let pair = Pair { observer, observed: Entity::Target(0) };
    let z = model.measurement.predict(&belief.mean, pair);
    let hit = assoc.fuse_scan(&mut ekf, &mut belief.clone(), observer, &[z], &[1.0, 0.0], &mut fates).unwrap();
    assert!(hit[0] > 0.0 && 2.0 * hit[0] > -miss[0], "two detections at the prediction outweigh a miss: {hit:?}");
    // Re-acquired once confident again: detections bring the lost track back to the cap.
    let mut lost = quality.clone();
    while lost.reacquiring(0) {
        assert!(lost.log_odds(0) < TRACK_CONFIDENT_LOG_ODDS);
        lost.add(&hit);
    }
    assert_eq!(lost.log_odds(0), TRACK_CONFIDENT_LOG_ODDS);
    let mut quality = TrackQuality::new(2);
    for _ in 0..100 {
        quality.add(&miss);
        quality.add(&hit);
        quality.add(&hit);
        assert!(!quality.take_lost(0));
    }
    assert_eq!(quality.log_odds(0), TRACK_CONFIDENT_LOG_ODDS, "capped");
}

#[test]
fn forgetting_a_target_drops_its_correlations_and_widens_it_to_the_prior() {
    let (scenario, model, mut belief) = problem();
    let layout = &model.layout;
    // Correlate everything first, as a filter does.
    let dim = layout.dim();
    let l = nalgebra::DMatrix::from_fn(dim, dim, |i, j| 0.01 * (((i * 7 + j * 3) % 11) as f64 - 5.0) / 5.0);
    belief.cov += &l * l.transpose();
    let before = belief.clone();
    let prior = Belief::lost_target_prior(&scenario, layout, 0);
    // The position uniform over the workspace, the velocity the initial prior's.
    let w = &scenario.workspace;
    assert_eq!(prior[0], (w.x[1] - w.x[0]).powi(2) / 12.0);
    assert_eq!(prior[2], scenario.target.velocity_std.powi(2));
    let mut prior = prior;
    prior[3] = 1e-12; // below the block's own: kept
    belief.forget_target(layout, 0, &prior);
    belief.check("forgotten").expect("still symmetric positive definite");
    assert_eq!(belief.mean, before.mean);
    let (t, td) = (layout.target(0), layout.target_dim(0));
    for a in 0..dim {
        for b in 0..dim {
            let inside = (t..t + td).contains(&a) || (t..t + td).contains(&b);
            if !inside {
                assert_eq!(belief.cov[(a, b)], before.cov[(a, b)], "({a}, {b}) is not the target's");
            } else if a == b {
                assert_eq!(belief.cov[(a, a)], before.cov[(a, a)].max(prior[a - t]));
            } else {
                assert_eq!(belief.cov[(a, b)], 0.0, "({a}, {b})");
            }
        }
    }
    assert_eq!(belief.cov[(t + 3, t + 3)], before.cov[(t + 3, t + 3)]);
}

#[test]
fn capping_a_target_position_variance_keeps_its_correlations() {
    let (_, model, mut belief) = problem();
    let layout = &model.layout;
    let dim = layout.dim();
    let l = DMatrix::from_fn(dim, dim, |i, j| 0.3 * (((i * 5 + j * 3) % 7) as f64 - 3.0) / 3.0);
    belief.cov += &l * l.transpose();
    let t = layout.target(0);
    let (vx, vy) = (belief.cov[(t, t)], belief.cov[(t + 1, t + 1)]);
    let cap = [0.5 * vx, 2.0 * vy];
    let before = belief.clone();
    belief.cap_target_position_variance(layout, 0, cap);
    belief.check("capped").expect("still symmetric positive definite");
    assert_eq!(belief.cov[(t, t)], cap[0], "the axis above its cap is capped");
    assert_eq!(belief.cov[(t + 1, t + 1)], vy, "the axis below its cap is left alone");
    let corr = |c: &DMatrix<f64>, a: usize, b: usize| c[(a, b)] / (c[(a, a)] * c[(b, b)]).sqrt();
    for b in 0..dim {
        if b != t {
            assert!((corr(&belief.cov, t, b) - corr(&before.cov, t, b)).abs() < 1e-12, "correlation ({t}, {b})");
        }
    }
}

#[test]
fn footprint_probability_is_the_gaussian_mass_in_the_footprint() {
    // Against a Monte Carlo count of the relative position's samples inside the footprint's
    // rectangle (the two axes drawn independently, as the function takes them).
    let (scenario, model, mut belief) = problem();
    let assoc = Associator::from_scenario(&scenario);
    let layout = &model.layout;
    let t = layout.target(0);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let normal = rand_distr::StandardNormal;
    // The higher quadrotor's footprint is wider: a wider belief overlaps it in part. The fixed
    // camera (4 m up, depth range up to 3 m) does not reach the ground.
    assert_eq!(assoc.footprint_probability(&model, &belief, Observer::Camera(0), 0, 0.01), 0.0);
    for (observer, vx, vy) in [(Observer::Quadrotor(1), 1.0, 0.6), (Observer::Quadrotor(0), 0.09, 0.04)] {
        belief.cov[(t, t)] = vx;
        belief.cov[(t + 1, t + 1)] = vy;
        let p = assoc.footprint_probability(&model, &belief, observer, 0, 0.01);
        let camera = model.measurement.observer_position(&belief.mean, observer);
        let half = assoc.frustum.half_widths(camera.z);
        let mut sd = [0.0; 2];
        for (a, s) in sd.iter_mut().enumerate() {
            let mut v = belief.cov[(t + a, t + a)] + 0.01;
            if let Observer::Quadrotor(i) = observer {
                let q = layout.quadrotor(i) + a;
                v += belief.cov[(q, q)] - 2.0 * belief.cov[(t + a, q)];
            }
            *s = v.sqrt();
        }
        let samples = 200_000;
        let inside = (0..samples)
            .filter(|_| {
                (0..2).all(|a| {
                    let x: f64 = rng.sample(normal);
                    (belief.mean[t + a] - camera[a] + sd[a] * x).abs() <= half[a]
                })
            })
            .count() as f64
            / samples as f64;
        let tolerance = 4.0 * (p * (1.0 - p) / samples as f64).sqrt();
        assert!(p > 0.05 && p < 0.95, "{observer}: a partial overlap ({p})");
        assert!((p - inside).abs() < tolerance, "{observer}: {p} against {inside} ± {tolerance}");
    }
}

#[test]
fn pixel_scans_are_associated_in_image_space() {
    // Pinhole cameras (MODEL.md §3.1): a one-target scan's β against the closed form computed
    // independently in image space (H by central differences of h, S = HΣHᵀ + R on the model's
    // rows, the density with 2 or 3 degrees of freedom, the gate the χ² quantile of as many,
    // κ = λ/(w h) per px², times the depth reading's Gaussian around the camera's altitude), and
    // the PDA update against the textbook formulas with that dense H.
    use occtrack_core::settings::SensorKind;
    use statrs::distribution::{ChiSquared, ContinuousCDF};
    for kind in [SensorKind::Pixel, SensorKind::PixelDepth] {
        let (mut scenario, _, belief) = problem();
        scenario.sensor.labelled = false;
        scenario.sensor.detection_probability = 0.9;
        scenario.sensor.clutter_rate = 2.0;
        scenario.sensor.association = Association::Jpda;
        scenario.sensor.localizing_weight = 0.0;
        scenario.sensor.pixel_sigma = 3.0;
        scenario.sensor.set_model(kind);
        let scenario = scenario.validated().unwrap();
        let cv = TargetMotion::ConstantVelocity { sigma_a: 1.0 };
        let model = JointModel::with_targets(&scenario, 2, &[cv, cv]);
        let mm = &model.measurement;
        let rows = mm.sensor.dim();
        let assoc = Associator::from_scenario(&scenario);
        let gate = ChiSquared::new(rows as f64).unwrap().inverse_cdf(scenario.sensor.gate_probability);
        assert!((assoc.gate - gate).abs() < 1e-12, "{kind:?}: the gate has {rows} degrees of freedom");
        let observer = Observer::Quadrotor(0);
        let pair = Pair { observer, observed: Entity::Target(0) };
        let zp = mm.predict(&belief.mean, pair);
        let depth = if rows == 3 { 1.0 } else { 0.0 };
        let zs = [zp + Vector3::new(6.0, -4.0, 0.01 * depth), zp + Vector3::new(-14.0, 11.0, -0.02 * depth)];
        let availability = [0.8, 0.6];
        let mut ekf = JointEkf::new(model.clone());
        let mut fused = belief.clone();
        let mut fates = Vec::new();
        let evidence = assoc.fuse_scan(&mut ekf, &mut fused, observer, &zs, &availability, &mut fates).unwrap();
        // The closed form.
        let dim = belief.cov.nrows();
        let eps = 1e-6;
        let dense_h = |pair: Pair| {
            DMatrix::from_fn(rows, dim, |r, c| {
                let (mut up, mut dn) = (belief.mean.clone(), belief.mean.clone());
                up[c] += eps;
                dn[c] -= eps;
                (mm.predict(&up, pair)[r] - mm.predict(&dn, pair)[r]) / (2.0 * eps)
            })
        };
        let noise = |pair: Pair| {
            let r = mm.sensor.noise(&mm.relative(&belief.mean, pair), &mm.noise);
            DMatrix::from_fn(rows, rows, |a, b| r[(a, b)])
        };
        let innovation = |pair: Pair, z: &Vector3<f64>| {
            let h = dense_h(pair);
            let s = &h * &belief.cov * h.transpose() + noise(pair);
            let nu = DVector::from_iterator(rows, (z - mm.predict(&belief.mean, pair)).iter().take(rows).copied());
            let d2 = nu.dot(&(s.clone().try_inverse().unwrap() * &nu));
            (h, s, nu, d2)
        };
        let altitude = mm.observer_position(&belief.mean, observer).z;
        let pd = 0.9 * availability[0] * scenario.sensor.gate_probability;
        let mut w = Vec::new();
        for z in &zs {
            let other = Pair { observer, observed: Entity::Target(1) };
            assert!(innovation(other, z).3 > gate, "{kind:?}: target 1 must be gated out");
            let (_, s, _, d2) = innovation(pair, z);
            assert!(d2 < gate, "{kind:?}: d² {d2}");
            let density = (-0.5 * d2).exp() / ((2.0 * std::f64::consts::PI).powi(rows as i32) * s.determinant()).sqrt();
            let mut kappa = 2.0 / (scenario.sensor.image_px[0] * scenario.sensor.image_px[1]);
            if rows == 3 {
                let r = mm.noise.variance(z.z);
                kappa *= (-0.5 * (z.z - altitude).powi(2) / r).exp() / (2.0 * std::f64::consts::PI * r).sqrt();
            }
            w.push(pd * density / kappa);
        }
        let total = w[0] + w[1] + (1.0 - pd);
        let betas = [w[0] / total, w[1] / total];
        assert!(betas[0] > 0.05 && betas[1] > 0.05 && 1.0 - betas[0] - betas[1] > 1e-3, "{kind:?}: β {betas:?}");
        assert!((evidence[0] - total.ln()).abs() < 1e-6, "{kind:?}: ln Λ_0 {} against {}", evidence[0], total.ln());
        let mut expected = belief.clone();
        ekf.update_pda(&mut expected, pair, &zs, &betas).unwrap();
        assert!((&fused.mean - &expected.mean).amax() < 1e-9, "{kind:?}");
        assert!((&fused.cov - &expected.cov).amax() < 1e-9, "{kind:?}");
        // The PDA update with the dense H (Bar-Shalom, Daum and Huang 2009, eq. 30–36).
        let (h, s, _, _) = innovation(pair, &zs[0]);
        let nus: Vec<DVector<f64>> = zs.iter().map(|z| innovation(pair, z).2).collect();
        let (mean, cov) = textbook_pda(&belief, &h, &s, &nus, &betas);
        assert!((&expected.mean - mean).amax() < 1e-7, "{kind:?}: PDA mean");
        assert!((&expected.cov - cov).amax() < 1e-7 * belief.cov.amax(), "{kind:?}: PDA covariance");
        expected.check("pda").unwrap();
    }
}
