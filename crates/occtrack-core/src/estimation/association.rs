//! Data association of unlabelled detections (MODEL.md §5.1).
//!
//! With `sensor.labelled = false` a camera reports detections that do not say which target
//! they are, some of them false (clutter). Each camera's detections of one step form a scan,
//! associated against the targets at the belief the scan finds (after the cameras before it in
//! pair order) and fused before the next camera's.
//!
//! - **Gating.** Detection d is a candidate for target j when the squared Mahalanobis distance
//!   of its innovation, d²_dj = ν_djᵀ S_j⁻¹ ν_dj with ν_dj = z_d − h_j(x̂) and
//!   S_j = H_j Σ H_jᵀ + R(d̂), is below γ, the χ² quantile (3 degrees of freedom) of
//!   `sensor.gate_probability` P_G, and the camera can detect target j at all (P_j > 0 below).
//! - **The joint events.** A joint event θ assigns each detection to at most one candidate
//!   target and each target at most one detection; the rest is clutter. With P_j = p_D·δ_j·P_G
//!   the probability that target j gives a detection inside its gate (p_D =
//!   `sensor.detection_probability`, δ_j the planner model's smooth availability of the pair at
//!   the estimate, MODEL.md §4) and κ(z) the clutter density in measurement space (below),
//!   P(θ) ∝ Π_{(d,j) ∈ θ} P_j N(ν_dj; 0, S_j)/κ(z_d) · Π_{j undetected in θ} (1 − P_j)
//!   ∝ exp Σ_{(d,j) ∈ θ} L_dj, with the log-likelihood ratio
//!   L_dj = ln P_j + ln N(ν_dj; 0, S_j) − ln κ(z_d) − ln(1 − P_j)
//!   (the factor Π_j (1 − P_j) is common to every event).
//! - **Global nearest neighbour** (`association = "gnn"`) fuses the most probable joint event: the
//!   assignment that minimises Σ −L_dj over its pairs (a detection left unassigned costs 0),
//!   solved by Kuhn–Munkres (`pathfinding`) on the costs in integer units of 10⁻⁹. A target the
//!   camera is predicted not to see (δ_j small) does not take the clutter of that camera's
//!   footprint, and a detection is left to clutter when it is likelier clutter than the
//!   target's. The assigned detections are fused as labelled measurements, in target order (a
//!   scan of correctly assigned detections is fused in the labelled filter's order, to the bit).
//! - **JPDA** (the default) weighs every joint event: β_dj is the normalised probability of the events that
//!   pair d with j, and target j is fused with [`JointEkf::update_pda`]. A scan with more than
//!   [`MAX_JOINT_EVENTS`] events falls back to the nearest-neighbour assignment. Where a
//!   detection is ambiguous, JPDA moves the estimate less and widens the covariance by the
//!   spread of the candidates; nearest neighbour fuses its choice with full weight, and a
//!   camera that follows the estimate then keeps feeding it the clutter of its own footprint
//!   (the measurements of MODEL.md §5.1: three targets, clutter 1, GOSPA 0.66–0.73 m with
//!   nearest neighbour against 0.17–0.20 m with JPDA), which is why JPDA is the default.
//!
//! - **Track quality** ([`TrackQuality`]). A camera that follows a track it has lost keeps
//!   reporting the clutter of its own footprint beside the estimate, which JPDA takes for the
//!   target (track seduction, MODEL.md §5.1). Per target, the filter keeps the log-odds o_j
//!   that its track follows the target, against the target being somewhere no camera expects
//!   it: each scan, camera by camera (a camera without detections too), adds the scan's
//!   log-likelihood ratio ln Λ_j = ln(1 − P_j) + ln(1 + Σ_d exp L_dj), the likelihood of the
//!   scan with target j where the track says over its likelihood as clutter alone (the
//!   integrated PDA's existence update, Mušicki, Evans and Stanković, IEEE TAC 39(6), 1994,
//!   with the target certain to exist); o_j is capped at [`TRACK_CONFIDENT_LOG_ODDS`]. A
//!   camera that should see the target and sees nothing near the estimate lowers it by
//!   ln(1 − P_j) (ln 0.1 at p_D = 0.9); a detection where the track predicts raises it. Below
//!   [`TRACK_LOST_LOG_ODDS`] the track is lost: the episode widens target j's covariance to
//!   the workspace (uniform over it) and drops its correlations, so the gate opens to every
//!   detection consistent with the target and the planner's search starts (MODEL.md §11.6),
//!   and o_j restarts at 0.
//!
//! - **Ambiguous scans** (JPDA). A target detection is a relative measurement, so it also moves
//!   the estimate of the quadrotor that made it; a detection that may be clutter then drags
//!   that estimate with a covariance that does not hold the error. A scan's detections of
//!   target j move the quadrotors' estimates only when one of them carries β_dj ≥
//!   `sensor.localizing_weight` (default 0.9); otherwise, and while j's track is being
//!   re-acquired, they are fused by the Schmidt update [`JointEkf::update_pda_targets_only`],
//!   which informs the targets alone (MODEL.md §5.1). Nearest neighbour fuses its assignment
//!   with weight 1 and is not affected.
//!
//! A clutter detection is a point drawn uniformly on the camera's footprint on the ground and
//! measured as a target would be (with R at its distance), so its density in measurement space
//! is κ(z) = λ/A · N(z_w; 0, r): λ = `sensor.clutter_rate`, A the footprint's area at the
//! camera's estimated altitude ĉ_z, z_w the detection's height in the world frame (the ground's,
//! 0, with the measurement's noise: z_z for a fixed camera, z_z + ĉ_z for a quadrotor), r =
//! R(‖z_rel‖) at the distance the detection itself shows (z_rel = z for a quadrotor, z − ĉ for
//! a fixed camera). Without clutter (λ = 0, or a camera whose footprint misses the ground)
//! κ is floored at [`CLUTTER_DENSITY_FLOOR`], so that a detection no target explains still has
//! an event.

use nalgebra::Vector3;
use statrs::distribution::{ChiSquared, ContinuousCDF};
use statrs::function::erf::erf;

use super::ekf::{Belief, JointEkf};
use crate::error::EstimationError;
use crate::geometry::Frustum;
use crate::model::{Entity, JointModel, Observer, Pair};
use crate::settings::{Association, Scenario, SensorKind};

/// A scan with more joint events than this is associated by nearest neighbour instead of JPDA.
pub const MAX_JOINT_EVENTS: usize = 100_000;

/// The smallest clutter density κ, per m³ of measurement space.
pub const CLUTTER_DENSITY_FLOOR: f64 = 1e-9;

/// [`TrackQuality`] caps a track's log-odds here (ψ ≤ 0.999), so that a track that was good
/// for a long time is found lost as soon as one that was just good.
pub const TRACK_CONFIDENT_LOG_ODDS: f64 = 6.906_754_778_648_554; // ln(999)

/// [`TrackQuality`] declares a track lost below these log-odds (ψ < 0.01).
pub const TRACK_LOST_LOG_ODDS: f64 = -4.595_119_850_134_59; // ln(1/99)

/// The quality of each target's track from unlabelled detections (module docs): the log-odds
/// that it follows its target.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackQuality {
    log_odds: Vec<f64>,
    reacquiring: Vec<bool>,
}

impl TrackQuality {
    /// `m` tracks started on their targets (log-odds [`TRACK_CONFIDENT_LOG_ODDS`]).
    pub fn new(m: usize) -> Self {
        Self { log_odds: vec![TRACK_CONFIDENT_LOG_ODDS; m], reacquiring: vec![false; m] }
    }

    /// Adds one scan's evidence ln Λ_j of every target (from [`Associator::fuse_scan`]).
    pub fn add(&mut self, evidence: &[f64]) {
        for (j, (o, e)) in self.log_odds.iter_mut().zip(evidence).enumerate() {
            *o = (*o + e).min(TRACK_CONFIDENT_LOG_ODDS);
            if *o >= TRACK_CONFIDENT_LOG_ODDS {
                self.reacquiring[j] = false;
            }
        }
    }

    /// Whether target `j`'s track was found lost and has not yet reached the cap again (its
    /// scans then take the footprint probability as availability, and its detections inform
    /// the target alone, MODEL.md §5.1).
    pub fn reacquiring(&self, j: usize) -> bool {
        self.reacquiring[j]
    }

    /// The log-odds of target `j`'s track.
    pub fn log_odds(&self, j: usize) -> f64 {
        self.log_odds[j]
    }

    /// Whether target `j`'s track is lost (below [`TRACK_LOST_LOG_ODDS`]); if so, its log-odds
    /// restart at 0 (the caller widens its covariance).
    pub fn take_lost(&mut self, j: usize) -> bool {
        let lost = self.log_odds[j] < TRACK_LOST_LOG_ODDS;
        if lost {
            self.log_odds[j] = 0.0;
            self.reacquiring[j] = true;
        }
        lost
    }
}

/// What the filter did with one detection of a scan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectionFate {
    /// The target the detection was fused into (nearest neighbour), or the target of its
    /// largest association probability if that exceeds the probability that it is clutter
    /// (JPDA); `None`: treated as clutter.
    pub associated: Option<usize>,
    /// The association probability β of `associated` (1 for nearest neighbour).
    pub weight: f64,
    /// The per-axis variance r = R(d̂) the filter used with it (0 when it was not fused).
    pub filter_variance: f64,
    /// Fused by the Schmidt update that leaves the quadrotors' estimates alone (its target's
    /// track in doubt, [`Associator::fuse_scan_with`]).
    pub targets_only: bool,
}

/// The association settings of a scenario's `[sensor]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Associator {
    /// Nearest neighbour or JPDA.
    pub method: Association,
    /// The gate γ on the squared Mahalanobis distance.
    pub gate: f64,
    /// P_G, the probability that a target's detection falls inside its gate.
    pub gate_probability: f64,
    /// p_D.
    pub detection_probability: f64,
    /// λ, false detections per camera per step.
    pub clutter_rate: f64,
    /// The cameras' field of view (the footprint's half-widths per metre of depth, the depth
    /// range).
    pub frustum: Frustum,
    /// β_min: with JPDA, the weight one detection of a scan must carry for the scan's
    /// detections of that target to move the quadrotors' estimates (`sensor.localizing_weight`,
    /// module docs).
    pub localizing_weight: f64,
    /// What the cameras measure: the measurement space the gate, the likelihoods and the
    /// clutter density live in (MODEL.md §3.1).
    pub sensor: SensorKind,
    /// The image's area w·h in px² (pixel models: the clutter density is uniform over it).
    pub image_area: f64,
}

impl Associator {
    /// The associator of `s.sensor`.
    pub fn from_scenario(s: &Scenario) -> Self {
        let dof = if s.sensor.model == SensorKind::Pixel { 2.0 } else { 3.0 };
        let gate = ChiSquared::new(dof).map(|c| c.inverse_cdf(s.sensor.gate_probability)).unwrap_or(f64::INFINITY);
        Self {
            method: s.sensor.association,
            gate,
            gate_probability: s.sensor.gate_probability,
            detection_probability: s.sensor.detection_probability,
            clutter_rate: s.sensor.clutter_rate,
            frustum: Frustum::from_settings(&s.sensor),
            localizing_weight: s.sensor.localizing_weight,
            sensor: s.sensor.model,
            image_area: s.sensor.image_px[0] * s.sensor.image_px[1],
        }
    }

    /// The probability that target `j` lies inside `observer`'s footprint under `belief`: the
    /// Gaussian mass, axis by axis, of its horizontal position relative to the camera (the
    /// target's covariance, for a quadrotor plus its own and minus their cross-covariance,
    /// plus `extra_variance`; the correlation between the two axes left out) on the
    /// footprint's rectangle at the camera's estimated height over the ground (the target is on
    /// it); 0 beyond the depth range.
    pub fn footprint_probability(
        &self,
        model: &JointModel,
        belief: &Belief,
        observer: Observer,
        j: usize,
        extra_variance: f64,
    ) -> f64 {
        let layout = &model.layout;
        let camera = model.measurement.observer_position(&belief.mean, observer);
        let h = camera.z;
        if !(self.frustum.near..=self.frustum.far).contains(&h) {
            return 0.0;
        }
        let half = self.frustum.half_widths(h);
        let t = layout.target(j);
        let mut p = 1.0;
        for a in 0..2 {
            let mu = belief.mean[t + a] - camera[a];
            let mut var = belief.cov[(t + a, t + a)] + extra_variance;
            if let Observer::Quadrotor(i) = observer {
                let q = layout.quadrotor(i) + a;
                var += belief.cov[(q, q)] - 2.0 * belief.cov[(t + a, q)];
            }
            let scale = (2.0 * var.max(0.0)).sqrt();
            p *= if scale > 0.0 {
                0.5 * (erf((half[a] - mu) / scale) - erf((-half[a] - mu) / scale))
            } else {
                f64::from(u8::from(mu.abs() <= half[a]))
            };
        }
        p.clamp(0.0, 1.0)
    }

    /// κ(z) of a detection at world height `height` (its vertical component in the world
    /// frame: z_z for a fixed camera, z_z + ĉ_z for a quadrotor) by a camera at estimated
    /// altitude `altitude`, with per-axis variance `r` (module docs).
    pub fn clutter_density(&self, altitude: f64, height: f64, r: f64) -> f64 {
        let Frustum { tan_half_x, tan_half_y, near, far } = self.frustum;
        if self.clutter_rate <= 0.0 || altitude < near || altitude > far {
            return CLUTTER_DENSITY_FLOOR;
        }
        let area = 4.0 * altitude * altitude * tan_half_x * tan_half_y;
        let vertical = (-0.5 * height * height / r).exp() / (2.0 * std::f64::consts::PI * r).sqrt();
        (self.clutter_rate / area * vertical).max(CLUTTER_DENSITY_FLOOR)
    }

    /// Associates the detections `zs` of `observer` with the targets and fuses them into
    /// `belief`; `availability[j]` is δ_j, the planner model's smooth availability of target j
    /// from `observer` at the estimate (module docs). `fates` receives one entry per detection,
    /// in order. Returns, per target, the scan's log-likelihood ratio ln Λ_j of the track
    /// following its target against its target being out of this camera's sight (the evidence
    /// of [`TrackQuality`]; an empty scan is evidence too: ln(1 − P_j)).
    pub fn fuse_scan(
        &self,
        ekf: &mut JointEkf,
        belief: &mut Belief,
        observer: Observer,
        zs: &[Vector3<f64>],
        availability: &[f64],
        fates: &mut Vec<DetectionFate>,
    ) -> Result<Vec<f64>, EstimationError> {
        self.fuse_scan_with(ekf, belief, observer, zs, availability, &[], fates)
    }

    /// [`Self::fuse_scan`], with the detections of every target j with `doubtful[j]` fused by
    /// the Schmidt update [`JointEkf::update_pda_targets_only`] (a missing entry: not
    /// doubtful); [`DetectionFate::targets_only`] says which were.
    #[allow(clippy::too_many_arguments)]
    pub fn fuse_scan_with(
        &self,
        ekf: &mut JointEkf,
        belief: &mut Belief,
        observer: Observer,
        zs: &[Vector3<f64>],
        availability: &[f64],
        doubtful: &[bool],
        fates: &mut Vec<DetectionFate>,
    ) -> Result<Vec<f64>, EstimationError> {
        let m = ekf.model().layout.targets();
        let start = fates.len();
        fates.extend(std::iter::repeat_n(
            DetectionFate { associated: None, weight: 0.0, filter_variance: 0.0, targets_only: false },
            zs.len(),
        ));
        if availability.len() != m {
            return Err(EstimationError::Dimension {
                what: format!("availabilities from {observer} (one per target)"),
                expected: m,
                got: availability.len(),
            });
        }
        // P_j, the probability that target j gives a detection inside its gate.
        let detect: Vec<f64> = availability
            .iter()
            .map(|a| self.detection_probability * a.clamp(0.0, 1.0) * self.gate_probability)
            .map(|p| if p.is_finite() { p.clamp(0.0, 1.0) } else { 0.0 })
            .collect();
        let mut evidence: Vec<f64> = detect.iter().map(|p| (-p).ln_1p()).collect();
        if zs.is_empty() || m == 0 {
            return Ok(evidence);
        }
        let ln_kappa = self.ln_clutter_densities(ekf, belief, observer, zs);
        // The measurement's dimension (a pixel model's padding adds nothing to d² or ln det S).
        let dim = ekf.model().measurement.sensor.dim() as f64;
        // The candidates of each detection and their log-likelihood ratios L_dj.
        let mut gated: Vec<Vec<(usize, f64)>> = vec![Vec::new(); zs.len()];
        for j in 0..m {
            let p = detect[j];
            if p <= 0.0 || p >= 1.0 {
                continue;
            }
            let ln_odds = p.ln() - (1.0 - p).ln();
            let pair = Pair { observer, observed: Entity::Target(j) };
            // S_j does not depend on the detection: one factorisation per target.
            let (s, _) = ekf.innovation_covariance(belief, pair);
            let Some(chol) = s.cholesky() else {
                return Err(EstimationError::NotPositiveDefinite { stage: format!("innovation of {pair}") });
            };
            let ln_det = 2.0 * chol.l().diagonal().iter().map(|v| v.ln()).sum::<f64>();
            let predicted = ekf.model().measurement.predict(&belief.mean, pair);
            for (d, z) in zs.iter().enumerate() {
                if !z.iter().all(|v| v.is_finite()) {
                    return Err(EstimationError::NotFinite { what: format!("detection of {observer}") });
                }
                let nu = z - predicted;
                let d2 = nu.dot(&chol.solve(&nu));
                if d2 <= self.gate {
                    let ln_density = -0.5 * (d2 + ln_det + dim * (2.0 * std::f64::consts::PI).ln());
                    gated[d].push((j, ln_odds + ln_density - ln_kappa[d]));
                }
            }
        }
        // ln Λ_j = ln(1 − P_j) + ln(1 + Σ_d exp L_dj) (module docs), by log-sum-exp.
        for (j, e) in evidence.iter_mut().enumerate() {
            let ls: Vec<f64> = gated.iter().flatten().filter(|g| g.0 == j).map(|g| g.1).collect();
            let top = ls.iter().copied().fold(0.0, f64::max);
            *e += top + ((-top).exp() + ls.iter().map(|l| (l - top).exp()).sum::<f64>()).ln();
        }
        // Nearest neighbour fuses each assigned detection with weight 1: only a doubtful track
        // informs its target alone.
        let doubt = |j: usize| doubtful.get(j).copied().unwrap_or(false);
        let fates = &mut fates[start..];
        let jpda = match self.method {
            Association::Jpda => jpda_weights(&gated, m),
            Association::Gnn => None,
        };
        match jpda {
            Some(beta) => {
                // A scan whose detections of target j are ambiguous (none with β ≥ β_min)
                // informs the target alone (module docs).
                let ambiguous: Vec<bool> =
                    (0..m).map(|j| beta.iter().map(|b| b[j]).fold(0.0, f64::max) < self.localizing_weight).collect();
                let doubt = |j: usize| doubtful.get(j).copied().unwrap_or(false) || ambiguous[j];
                for j in 0..m {
                    let members: Vec<usize> = (0..zs.len()).filter(|&d| beta[d][j] > 0.0).collect();
                    if members.is_empty() {
                        continue;
                    }
                    let pair = Pair { observer, observed: Entity::Target(j) };
                    let z: Vec<Vector3<f64>> = members.iter().map(|&d| zs[d]).collect();
                    let b: Vec<f64> = members.iter().map(|&d| beta[d][j]).collect();
                    let r = if doubt(j) {
                        ekf.update_pda_targets_only(belief, pair, &z, &b)?
                    } else {
                        ekf.update_pda(belief, pair, &z, &b)?
                    };
                    for &d in &members {
                        fates[d].filter_variance = r;
                        fates[d].targets_only = doubt(j);
                    }
                }
                for (d, fate) in fates.iter_mut().enumerate() {
                    let (j, w) =
                        beta[d].iter().copied().enumerate().fold((0, 0.0), |a, b| if b.1 > a.1 { b } else { a });
                    let clutter = 1.0 - beta[d].iter().sum::<f64>();
                    if w > clutter {
                        fate.associated = Some(j);
                        fate.weight = w;
                    }
                }
            }
            None => {
                let assignment = nearest_neighbour(&gated);
                let mut order: Vec<(usize, usize)> =
                    assignment.iter().enumerate().filter_map(|(d, j)| j.map(|j| (j, d))).collect();
                order.sort_unstable();
                for (j, d) in order {
                    let pair = Pair { observer, observed: Entity::Target(j) };
                    let r = if doubt(j) {
                        ekf.update_pda_targets_only(belief, pair, &zs[d..=d], &[1.0])?
                    } else {
                        ekf.update(belief, &super::Measurement { pair, z: zs[d] }, 1.0)?
                    };
                    fates[d] =
                        DetectionFate { associated: Some(j), weight: 1.0, filter_variance: r, targets_only: doubt(j) };
                }
            }
        }
        Ok(evidence)
    }

    /// ln κ(z_d) of every detection of the scan (module docs).
    fn ln_clutter_densities(
        &self,
        ekf: &JointEkf,
        belief: &Belief,
        observer: Observer,
        zs: &[Vector3<f64>],
    ) -> Vec<f64> {
        let mm = &ekf.model().measurement;
        let camera = mm.observer_position(&belief.mean, observer);
        if self.sensor != SensorKind::Position {
            // A ground point uniform on the footprint is an image point uniform on the image
            // (its depth is the camera's altitude): λ / (w h) per px², with a depth reading
            // times the Gaussian of the reading around the altitude ĉ_z (MODEL.md §3.1).
            let (near, far) = (self.frustum.near, self.frustum.far);
            return zs
                .iter()
                .map(|z| {
                    if self.clutter_rate <= 0.0 || camera.z < near || camera.z > far {
                        return CLUTTER_DENSITY_FLOOR.ln();
                    }
                    let mut kappa = self.clutter_rate / self.image_area;
                    if self.sensor == SensorKind::PixelDepth {
                        let r = mm.noise.variance(z.z.max(0.0));
                        kappa *= (-0.5 * (z.z - camera.z).powi(2) / r).exp() / (2.0 * std::f64::consts::PI * r).sqrt();
                    }
                    kappa.max(CLUTTER_DENSITY_FLOOR).ln()
                })
                .collect();
        }
        zs.iter()
            .map(|z| {
                // A clutter point's noise is that of its own distance, which the detection
                // shows: |z| for a quadrotor's relative measurement, |z − ĉ| for a fixed camera.
                let (rel, height) = match observer {
                    Observer::Camera(_) => (z - camera, z.z),
                    Observer::Quadrotor(_) => (*z, z.z + camera.z),
                };
                self.clutter_density(camera.z, height, mm.noise.variance(rel.norm())).ln()
            })
            .collect()
    }
}

/// β[d][j] of every detection and target by enumerating the joint events (module docs) of the
/// candidates `gated` (target, L_dj), or `None` when there are more than [`MAX_JOINT_EVENTS`].
fn jpda_weights(gated: &[Vec<(usize, f64)>], m: usize) -> Option<Vec<Vec<f64>>> {
    // The events, each as (ln weight, the target of each detection).
    let mut events: Vec<(f64, Vec<Option<usize>>)> = Vec::new();
    let mut current = vec![None; gated.len()];
    let mut used = vec![false; m];
    if !enumerate(gated, 0, &mut current, &mut used, &mut events) {
        return None;
    }
    for e in &mut events {
        e.0 =
            e.1.iter()
                .enumerate()
                .filter_map(|(d, j)| j.and_then(|j| gated[d].iter().find(|g| g.0 == j)))
                .map(|g| g.1)
                .sum();
    }
    // The event "everything is clutter" has weight exp 0 = 1, so the sum is at least 1 after
    // the shift by the largest weight (no overflow, no division by zero).
    let top = events.iter().map(|e| e.0).fold(f64::NEG_INFINITY, f64::max);
    let mut beta = vec![vec![0.0; m]; gated.len()];
    let mut total = 0.0;
    for (w, assign) in &events {
        let p = (w - top).exp();
        total += p;
        for (d, j) in assign.iter().enumerate() {
            if let Some(j) = j {
                beta[d][*j] += p;
            }
        }
    }
    for row in &mut beta {
        for b in row.iter_mut() {
            *b /= total;
        }
    }
    Some(beta)
}

/// Fills `events` with every feasible assignment of detections `d..` (each to clutter or a
/// gated, unused target); false when their number would pass [`MAX_JOINT_EVENTS`].
fn enumerate(
    gated: &[Vec<(usize, f64)>],
    d: usize,
    current: &mut Vec<Option<usize>>,
    used: &mut Vec<bool>,
    events: &mut Vec<(f64, Vec<Option<usize>>)>,
) -> bool {
    if d == gated.len() {
        if events.len() >= MAX_JOINT_EVENTS {
            return false;
        }
        events.push((0.0, current.clone()));
        return true;
    }
    current[d] = None;
    if !enumerate(gated, d + 1, current, used, events) {
        return false;
    }
    for &(j, _) in &gated[d] {
        if !used[j] {
            used[j] = true;
            current[d] = Some(j);
            let ok = enumerate(gated, d + 1, current, used, events);
            used[j] = false;
            current[d] = None;
            if !ok {
                return false;
            }
        }
    }
    true
}

/// The nearest-neighbour assignment (module docs) of the candidates `gated` (for each
/// detection, its candidate targets with their log-likelihood ratios L_dj): the assignment, each
/// target at most once, that maximises Σ L_dj over its pairs (an unassigned detection adds 0).
/// For each detection, its target or `None`.
pub fn nearest_neighbour(gated: &[Vec<(usize, f64)>]) -> Vec<Option<usize>> {
    let n = gated.len();
    let m = gated.iter().flatten().map(|g| g.0 + 1).max().unwrap_or(0);
    if n == 0 || m == 0 {
        return vec![None; n];
    }
    // Rows: detections; columns: the m targets, then one "unassigned" column per detection
    // (weight 0). Kuhn–Munkres maximises the total weight; a non-candidate pair (and another
    // detection's unassigned column) weighs less than every feasible assignment can lose.
    let unit = 1e9;
    let scale = gated.iter().flatten().map(|g| g.1.abs()).fold(0.0, f64::max).min(1e6);
    let forbidden = -(((scale * (n as f64 + 1.0)) + 1.0) * unit).round() as i64;
    let cols = m + n;
    let mut w = vec![forbidden; n * cols];
    for (d, row) in gated.iter().enumerate() {
        for &(j, l) in row {
            w[d * cols + j] = (l.clamp(-1e6, 1e6) * unit).round() as i64;
        }
        w[d * cols + m + d] = 0;
    }
    let Ok(matrix) = pathfinding::matrix::Matrix::from_vec(n, cols, w) else { return vec![None; n] };
    let (_, assignment) = pathfinding::kuhn_munkres::kuhn_munkres(&matrix);
    assignment.into_iter().enumerate().map(|(d, c)| (c < m && gated[d].iter().any(|g| g.0 == c)).then_some(c)).collect()
}
