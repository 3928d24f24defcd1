//! The world's sensing: exact occlusion-aware visibility on the true state decides which pairs
//! give a measurement, and each is drawn with the noise of its true distance (MODEL.md §3–4).
//! A visible target is detected with probability p_D (`sensor.detection_probability`); with
//! `sensor.labelled = false` its detections lose their label and each camera adds a Poisson
//! number of false detections (`sensor.clutter_rate`) uniform over its footprint on the ground
//! (MODEL.md §5.1). The detection draws and the clutter come from their own stream
//! ([`streams::DETECTION`]), so the measurement noise of every pair is the same draw whatever
//! p_D, the labels and the clutter are.

use nalgebra::{DVector, Vector3};
use occtrack_core::Scenario;
use occtrack_core::estimation::{Associator, Belief, Measurement};
use occtrack_core::geometry::{Frustum, NO_OCCLUDER, OcclusionMode, Query, Visibility, smooth_availability};
use occtrack_core::model::{Entity, Observer};
use occtrack_core::model::{JointModel, Pair, all_pairs};
use occtrack_core::rng::{rng_for, streams};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Poisson};

use crate::truth::normal3;

/// One unlabelled detection: the measured vector, in the frame a labelled measurement of a
/// target by the same observer has (MODEL.md §3), and where it came from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection {
    /// The camera that reported it.
    pub observer: Observer,
    /// The measured vector (world frame for a fixed camera, relative for a quadrotor), metres.
    pub z: Vector3<f64>,
    /// The target it is a detection of, or `None` for a false detection (clutter): the
    /// simulator's truth, which the filter does not see.
    pub source: Option<usize>,
    /// The per-axis variance its noise was drawn with, m².
    pub noise_variance: f64,
}

/// The detection model of `[sensor]`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct DetectionModel {
    labelled: bool,
    probability: f64,
    clutter: Option<Poisson<f64>>,
    frustum: Frustum,
}

/// The cameras of a scene and the measurement noise of an episode.
#[derive(Debug, Clone)]
pub struct Sensing {
    model: JointModel,
    pairs: Vec<Pair>,
    vis: Visibility,
    rng: ChaCha8Rng,
    slope: f64,
    detection: DetectionModel,
    detection_rng: ChaCha8Rng,
}

impl Sensing {
    /// The sensing of `scenario` for `n` quadrotors; measurement noise from stream
    /// [`streams::MEASUREMENT`] of `seed`.
    pub fn new(scenario: &Scenario, n: usize, seed: u64) -> Self {
        Self {
            model: JointModel::new(scenario, n),
            pairs: all_pairs(scenario.cameras.len(), n, scenario.target_count()),
            vis: Visibility::from_scenario(scenario),
            rng: rng_for(seed, streams::MEASUREMENT),
            slope: scenario.visibility.slope,
            detection: DetectionModel {
                labelled: scenario.sensor.labelled,
                probability: scenario.sensor.detection_probability,
                clutter: (!scenario.sensor.labelled && scenario.sensor.clutter_rate > 0.0)
                    .then(|| Poisson::new(scenario.sensor.clutter_rate).ok())
                    .flatten(),
                frustum: Frustum::from_settings(&scenario.sensor),
            },
            detection_rng: rng_for(seed, streams::DETECTION),
        }
    }

    /// Every pair's query at the state `x` with bodies at `bodies`.
    fn query<'b>(&self, x: &DVector<f64>, bodies: &'b [Vector3<f64>], pair: Pair) -> Query<'b> {
        Query {
            camera: self.model.measurement.observer_position(x, pair.observer),
            observed: self.model.layout.entity_point(x, pair.observed),
            bodies,
            skip: [pair.observer_quadrotor().unwrap_or(NO_OCCLUDER), pair.observed_quadrotor().unwrap_or(NO_OCCLUDER)],
        }
    }

    /// The measurements of the true state `truth` (quadrotor bodies at `quads`), in pair
    /// order, into `out` (cleared first). With unlabelled detections
    /// (`sensor.labelled = false`) use [`Self::sense`]: this drops them.
    pub fn measure(&mut self, truth: &DVector<f64>, quads: &[Vector3<f64>], out: &mut Vec<Measurement>) {
        let mut unlabelled = Vec::new();
        self.sense(truth, quads, out, &mut unlabelled);
    }

    /// The labelled measurements (in pair order, into `measurements`) and the unlabelled
    /// detections (grouped by observer in pair order, each observer's detections of targets in
    /// target order and then its clutter, into `detections`) of the true state `truth` with the
    /// quadrotor bodies at `quads`. Both are cleared first.
    pub fn sense(
        &mut self,
        truth: &DVector<f64>,
        quads: &[Vector3<f64>],
        measurements: &mut Vec<Measurement>,
        detections: &mut Vec<Detection>,
    ) {
        self.sense_by(truth, quads, &|_| true, measurements, detections);
    }

    /// [`Self::sense`] with only the observers for which `capturing` holds (the cameras that
    /// capture at this instant, MODEL.md §3.2), in the same order.
    pub fn sense_by(
        &mut self,
        truth: &DVector<f64>,
        quads: &[Vector3<f64>],
        capturing: &dyn Fn(Observer) -> bool,
        measurements: &mut Vec<Measurement>,
        detections: &mut Vec<Detection>,
    ) {
        measurements.clear();
        detections.clear();
        for i in 0..self.pairs.len() {
            let pair = self.pairs[i];
            if !capturing(pair.observer) {
                continue;
            }
            let q = self.query(truth, quads, pair);
            if self.vis.signed_distance(&q, OcclusionMode::Occluding, f64::INFINITY).visible() {
                let variance = self.noise_variance(truth, pair);
                let mm = &self.model.measurement;
                let z = if mm.sensor.is_position() {
                    mm.predict(truth, pair) + normal3(&mut self.rng) * variance.sqrt()
                } else {
                    // A pixel model's noise per component (MODEL.md §3.1); the padding stays 0.
                    let r = mm.sensor.noise(&mm.relative(truth, pair), &mm.noise);
                    let v = normal3(&mut self.rng);
                    let used = mm.sensor.dim();
                    mm.predict(truth, pair)
                        + Vector3::from_fn(|a, _| if a < used { v[a] * r[(a, a)].sqrt() } else { 0.0 })
                };
                let Entity::Target(j) = pair.observed else {
                    measurements.push(Measurement { pair, z });
                    continue;
                };
                if self.detection.probability < 1.0 && self.detection_rng.random::<f64>() >= self.detection.probability
                {
                    continue;
                }
                if self.detection.labelled {
                    measurements.push(Measurement { pair, z });
                } else {
                    detections.push(Detection {
                        observer: pair.observer,
                        z,
                        source: Some(j),
                        noise_variance: variance,
                    });
                }
            }
            let last_of_observer = self.pairs.get(i + 1).is_none_or(|p| p.observer != pair.observer);
            if last_of_observer {
                self.clutter(truth, pair.observer, detections);
            }
        }
    }

    /// The false detections of `observer` (module docs): a Poisson count, each a point
    /// uniform over its footprint on the ground, measured with the noise of its distance.
    fn clutter(&mut self, truth: &DVector<f64>, observer: Observer, out: &mut Vec<Detection>) {
        let Some(poisson) = self.detection.clutter else { return };
        let count = poisson.sample(&mut self.detection_rng) as usize;
        let camera = self.model.measurement.observer_position(truth, observer);
        let depth = camera.z;
        let frustum = &self.detection.frustum;
        if depth < frustum.near || depth > frustum.far {
            return;
        }
        let half = frustum.half_widths(depth);
        let (hx, hy) = (half.x, half.y);
        for _ in 0..count {
            let point = Vector3::new(
                camera.x + self.detection_rng.random_range(-hx..=hx),
                camera.y + self.detection_rng.random_range(-hy..=hy),
                0.0,
            );
            let mm = &self.model.measurement;
            if !mm.sensor.is_position() {
                // Its image point (and depth) with the sensor's noise (MODEL.md §3.1).
                let rel = point - camera;
                let r = mm.sensor.noise(&rel, &mm.noise);
                let v = normal3(&mut self.detection_rng);
                let used = mm.sensor.dim();
                let z = mm.sensor.predict(&rel)
                    + Vector3::from_fn(|a, _| if a < used { v[a] * r[(a, a)].sqrt() } else { 0.0 });
                let noise_variance = mm.sensor.logged_variance(&rel, &mm.noise);
                out.push(Detection { observer, z, source: None, noise_variance });
                continue;
            }
            let variance = mm.noise.variance((point - camera).norm());
            let noise = normal3(&mut self.detection_rng) * variance.sqrt();
            let z = match observer {
                Observer::Camera(_) => point,
                Observer::Quadrotor(_) => point - camera,
            } + noise;
            out.push(Detection { observer, z, source: None, noise_variance: variance });
        }
    }

    /// The variance a measurement of `pair` at the state `x` is drawn with, as the log records
    /// it: R(d) per axis (position, m²), σ_px² (pixel, px²) or the depth's r(d) (pixel-depth, m²;
    /// its image coordinates have σ_px², a setting).
    pub fn noise_variance(&self, x: &DVector<f64>, pair: Pair) -> f64 {
        let mm = &self.model.measurement;
        mm.sensor.logged_variance(&mm.relative(x, pair), &mm.noise)
    }

    /// The planner model's smooth availability of `pair` (MODEL.md §4, occlusions on) at the
    /// estimated state `mean` with the quadrotors at their estimated positions.
    pub fn predicted_availability(&mut self, mean: &DVector<f64>, pair: Pair) -> f64 {
        self.availability_at(mean, pair, false).0
    }

    /// δ at `mean` for `pair` (the bodies at the estimated quadrotor positions) and, with
    /// `footprint`, the smooth availability of the frustum alone (no occlusion) of that query.
    fn availability_at(&mut self, mean: &DVector<f64>, pair: Pair, footprint: bool) -> (f64, Option<f64>) {
        let layout = &self.model.layout;
        let bodies: Vec<Vector3<f64>> = (0..layout.quadrotors()).map(|i| layout.quad_position(mean, i)).collect();
        let q = self.query(mean, &bodies, pair);
        let delta = smooth_availability(
            self.vis.signed_distance(&q, OcclusionMode::Occluding, f64::INFINITY).value,
            self.slope,
        );
        (delta, footprint.then(|| smooth_availability(self.vis.frustum_signed_distance(&q).value, self.slope)))
    }

    /// δ of a scan (MODEL.md §5.1): the availability at the estimate,
    /// [`Self::predicted_availability`], or, where the belief is spread wider than the
    /// footprint, the probability that the target is in the footprint under the belief
    /// ([`Associator::footprint_probability`], with the sigmoid's own variance π²/(3s²) added)
    /// times the share of δ that occlusion leaves at the estimate, if that is larger. A lost
    /// track's estimate may lie outside every footprint while its belief covers them.
    pub fn scan_availability(
        &mut self,
        associator: &Associator,
        model: &JointModel,
        belief: &Belief,
        pair: Pair,
        spread: bool,
    ) -> f64 {
        let target = match pair.observed {
            Entity::Target(j) if spread => j,
            _ => return self.predicted_availability(&belief.mean, pair),
        };
        let (delta, footprint) = self.availability_at(&belief.mean, pair, true);
        let footprint = footprint.unwrap_or(0.0);
        // Occlusion's share of δ at the estimate; unknown (1) when the estimate is outside.
        let occlusion = if footprint > 0.01 { (delta / footprint).min(1.0) } else { 1.0 };
        let sigmoid_variance = std::f64::consts::PI.powi(2) / (3.0 * self.slope * self.slope);
        let spread = associator.footprint_probability(model, belief, pair.observer, target, sigmoid_variance);
        delta.max(occlusion * spread)
    }
}
