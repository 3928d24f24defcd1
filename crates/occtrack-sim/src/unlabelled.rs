//! One step's fusion of unlabelled detections (MODEL.md §5.1): observer by observer in pair
//! order, its labelled measurements (of quadrotors), then its scan of detections associated
//! and fused by [`Associator::fuse_scan`]; every camera's scan, an empty one too, is evidence
//! for the [`TrackQuality`] of each target, and a track found lost is widened
//! ([`Belief::forget_target`]). A target's position variance is capped at the workspace's
//! uniform spread. The episode calls [`UnlabelledFusion::fuse_step`] in place of the labelled
//! filter's update.

use nalgebra::Vector3;
use occtrack_core::Scenario;
use occtrack_core::error::EstimationError;
use occtrack_core::estimation::{Associator, Belief, DetectionFate, JointEkf, Measurement, TrackQuality};
use occtrack_core::model::{Entity, Observer, Pair, StateLayout};

use crate::metrics::{DetectionLog, MeasurementLog};
use crate::sensing::{Detection, Sensing};

/// What the fusion of unlabelled detections keeps from step to step.
#[derive(Debug, Clone)]
pub struct UnlabelledFusion {
    associator: Associator,
    quality: TrackQuality,
    /// The variances a lost track widens to, per target ([`Belief::lost_target_prior`]).
    lost_prior: Vec<Vec<f64>>,
    cameras: usize,
    /// Per observer (fixed cameras, then quadrotors): whether it had a scan this step.
    scanned: Vec<bool>,
}

impl UnlabelledFusion {
    /// The fusion of `scenario`'s `[sensor]` for the state `layout`.
    pub fn new(scenario: &Scenario, layout: &StateLayout) -> Self {
        let m = layout.targets();
        let cameras = scenario.cameras.len();
        Self {
            associator: Associator::from_scenario(scenario),
            quality: TrackQuality::new(m),
            lost_prior: (0..m).map(|j| Belief::lost_target_prior(scenario, layout, j)).collect(),
            cameras,
            scanned: vec![false; cameras + layout.quadrotors()],
        }
    }

    /// Fuses one step's labelled measurements `ms` and unlabelled `detections` (both in
    /// observer order) into `belief`, appends each detection's fate to `fates` and, with
    /// `log`, every measurement and detection to it (in the order fused; `log` holds the
    /// labelled measurements' entries on entry, in the order of `ms`). Returns the number of
    /// tracks found lost and widened. The caller projects and checks the belief afterwards.
    ///
    /// # Errors
    /// What the filter's updates report.
    #[allow(clippy::too_many_arguments)]
    pub fn fuse_step(
        &mut self,
        ekf: &mut JointEkf,
        belief: &mut Belief,
        sensing: &mut Sensing,
        ms: &[Measurement],
        detections: &[Detection],
        fates: &mut Vec<DetectionFate>,
        mut log: Option<&mut Vec<MeasurementLog>>,
    ) -> Result<usize, EstimationError> {
        let m = ekf.model().layout.targets();
        let labelled_log = log.as_deref_mut().map(std::mem::take).unwrap_or_default();
        let (mut a, mut b) = (0, 0);
        while a < ms.len() || b < detections.len() {
            let observer = match (ms.get(a), detections.get(b)) {
                (Some(x), Some(d)) => x.pair.observer.min(d.observer),
                (Some(x), None) => x.pair.observer,
                (None, Some(d)) => d.observer,
                (None, None) => unreachable!("the loop runs while one is left"),
            };
            while let Some(x) = ms.get(a).filter(|x| x.pair.observer == observer) {
                let r = ekf.update(belief, x, 1.0)?;
                if let (Some(log), Some(mut l)) = (log.as_deref_mut(), labelled_log.get(a).copied()) {
                    l.filter_variance = r;
                    log.push(l);
                }
                a += 1;
            }
            let end = b + detections[b..].iter().take_while(|d| d.observer == observer).count();
            if end > b {
                let zs: Vec<Vector3<f64>> = detections[b..end].iter().map(|d| d.z).collect();
                let availability = self.availability(sensing, ekf, belief, observer, m);
                let first = fates.len();
                // A track being re-acquired must not drag the quadrotors' estimates.
                let doubtful: Vec<bool> = (0..m).map(|j| self.quality.reacquiring(j)).collect();
                let evidence =
                    self.associator.fuse_scan_with(ekf, belief, observer, &zs, &availability, &doubtful, fates)?;
                self.quality.add(&evidence);
                let index = self.index(observer);
                self.scanned[index] = true;
                if let Some(log) = log.as_deref_mut() {
                    for (d, fate) in detections[b..end].iter().zip(&fates[first..]) {
                        // A detection's predicted availability is its source's (0 for clutter).
                        let predicted = d.source.map_or(0.0, |j| availability[j]);
                        let observed = Entity::Target(fate.associated.or(d.source).unwrap_or(0));
                        log.push(MeasurementLog {
                            pair: Pair { observer, observed },
                            z: d.z,
                            noise_variance: d.noise_variance,
                            filter_variance: fate.filter_variance,
                            predicted_availability: predicted,
                            detection: Some(DetectionLog {
                                source: d.source,
                                associated: fate.associated,
                                weight: fate.weight,
                                targets_only: fate.targets_only,
                            }),
                            clock: None,
                        });
                    }
                }
            }
            b = end;
        }
        // A camera that detected nothing is evidence too (at the belief after the step's
        // scans).
        for index in 0..self.scanned.len() {
            if !std::mem::take(&mut self.scanned[index]) {
                let observer = if index < self.cameras {
                    Observer::Camera(index)
                } else {
                    Observer::Quadrotor(index - self.cameras)
                };
                let availability = self.availability(sensing, ekf, belief, observer, m);
                let evidence = self.associator.fuse_scan(ekf, belief, observer, &[], &availability, fates)?;
                self.quality.add(&evidence);
            }
        }
        let layout = &ekf.model().layout;
        let mut resets = 0;
        for (j, prior) in self.lost_prior.iter().enumerate() {
            if self.quality.take_lost(j) {
                belief.forget_target(layout, j, prior);
                resets += 1;
            }
            // The target stays in the workspace: its position is never more uncertain than
            // uniform over it (a lost track's Gaussian would otherwise outgrow every gate).
            belief.cap_target_position_variance(layout, j, [prior[0], prior[1]]);
        }
        Ok(resets)
    }

    /// δ_j of every target for a scan of `observer` ([`Sensing::scan_availability`]; the
    /// footprint probability for a track being re-acquired).
    fn availability(
        &self,
        sensing: &mut Sensing,
        ekf: &JointEkf,
        belief: &Belief,
        observer: Observer,
        m: usize,
    ) -> Vec<f64> {
        (0..m)
            .map(|j| {
                let pair = Pair { observer, observed: Entity::Target(j) };
                sensing.scan_availability(&self.associator, ekf.model(), belief, pair, self.quality.reacquiring(j))
            })
            .collect()
    }

    /// The index of `observer` in [`Self::scanned`].
    fn index(&self, observer: Observer) -> usize {
        match observer {
            Observer::Camera(c) => c,
            Observer::Quadrotor(i) => self.cameras + i,
        }
    }
}
