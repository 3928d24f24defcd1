//! The world's sensing: exact occlusion-aware visibility on the true state decides which pairs
//! give a measurement, and each is drawn with the noise of its true distance (MODEL.md §3–4).

use nalgebra::{DVector, Vector3};
use occtrack_core::Scenario;
use occtrack_core::estimation::Measurement;
use occtrack_core::geometry::{NO_OCCLUDER, OcclusionMode, Query, Visibility, smooth_availability};
use occtrack_core::model::{JointModel, Pair, all_pairs};
use occtrack_core::rng::{rng_for, streams};
use rand_chacha::ChaCha8Rng;

use crate::truth::normal3;

/// The cameras of a scene and the measurement noise of an episode.
#[derive(Debug, Clone)]
pub struct Sensing {
    model: JointModel,
    pairs: Vec<Pair>,
    vis: Visibility,
    rng: ChaCha8Rng,
    slope: f64,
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
    /// order, into `out` (cleared first).
    pub fn measure(&mut self, truth: &DVector<f64>, quads: &[Vector3<f64>], out: &mut Vec<Measurement>) {
        out.clear();
        for i in 0..self.pairs.len() {
            let pair = self.pairs[i];
            let q = self.query(truth, quads, pair);
            if self.vis.signed_distance(&q, OcclusionMode::Occluding, f64::INFINITY).visible() {
                let sd = self.noise_variance(truth, pair).sqrt();
                out.push(Measurement {
                    pair,
                    z: self.model.measurement.predict(truth, pair) + normal3(&mut self.rng) * sd,
                });
            }
        }
    }

    /// R(d) per axis for `pair` at the state `x`.
    pub fn noise_variance(&self, x: &DVector<f64>, pair: Pair) -> f64 {
        self.model.measurement.noise.variance(self.model.measurement.distance(x, pair))
    }

    /// The planner model's smooth availability of `pair` (MODEL.md §4, occlusions on) at the
    /// estimated state `mean` with the quadrotors at their estimated positions.
    pub fn predicted_availability(&mut self, mean: &DVector<f64>, pair: Pair) -> f64 {
        let layout = &self.model.layout;
        let bodies: Vec<Vector3<f64>> = (0..layout.quadrotors()).map(|i| layout.quad_position(mean, i)).collect();
        let q = self.query(mean, &bodies, pair);
        smooth_availability(self.vis.signed_distance(&q, OcclusionMode::Occluding, f64::INFINITY).value, self.slope)
    }
}
