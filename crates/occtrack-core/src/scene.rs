//! A team configuration given by a user, and which measurements it gets: the library side of
//! `occtrack visibility`.
//!
//! Input (JSON): `{"quadrotors": [[x, y, z], ...], "target": [x, y]}`. Output: one
//! [`PairReport`] for every ordered (observer, observed) pair, in the order of
//! [`crate::model::all_pairs`].

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::error::SceneError;
use crate::geometry::{NO_OCCLUDER, OcclusionMode, Query, Visibility, smooth_availability};
use crate::model::{Entity, Observer, all_pairs};
use crate::settings::Scenario;

/// Positions of the team and the target.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// Quadrotor centres, metres.
    #[serde(deserialize_with = "crate::settings::exact::arrays")]
    pub quadrotors: Vec<[f64; 3]>,
    /// Target position on the ground, metres.
    #[serde(deserialize_with = "crate::settings::exact::array")]
    pub target: [f64; 2],
}

impl Scene {
    /// Parses and validates a JSON scene.
    pub fn from_json_str(text: &str) -> Result<Self, SceneError> {
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let scene: Scene = crate::settings::from_json_with_path(text).map_err(SceneError::Parse)?;
        if scene.quadrotors.len() > crate::settings::MAX_QUADROTORS {
            return Err(SceneError::Parse(format!(
                "{} quadrotors; at most {} are supported",
                scene.quadrotors.len(),
                crate::settings::MAX_QUADROTORS
            )));
        }
        let fields = scene
            .quadrotors
            .iter()
            .enumerate()
            .flat_map(|(i, q)| q.iter().enumerate().map(move |(a, v)| (format!("quadrotors[{i}][{a}]"), *v)));
        let target = scene.target.iter().enumerate().map(|(a, v)| (format!("target[{a}]"), *v));
        for (field, value) in fields.chain(target) {
            let max = crate::settings::MAX_COORDINATE;
            if !value.is_finite() {
                return Err(SceneError::NotFinite { field, value });
            }
            if value.abs() > max {
                return Err(SceneError::OutOfRange { field, value, max });
            }
        }
        Ok(scene)
    }
}

/// Visibility of one ordered pair.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PairReport {
    /// `camera:<i>` or `quadrotor:<i>`.
    pub observer: String,
    /// `quadrotor:<j>` or `target`.
    pub observed: String,
    /// Exact availability: signed distance < 0.
    pub visible: bool,
    /// Occlusion-aware signed distance (MODEL.md §4), metres.
    pub signed_distance_m: f64,
    /// Smooth availability δ = 1/(1 + exp(s·sd)) with the scenario's slope.
    pub availability: f64,
    /// Signed distance to the frustum alone, metres.
    pub signed_distance_ignoring_occlusion_m: f64,
}

/// The report of `occtrack visibility`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VisibilityReport {
    /// Every ordered pair.
    pub pairs: Vec<PairReport>,
}

/// Evaluates every pair of `scene` with the cameras and sensing settings of `scenario`.
pub fn visibility_report(scenario: &Scenario, scene: &Scene) -> VisibilityReport {
    let mut vis = Visibility::from_scenario(scenario);
    let bodies: Vec<Vector3<f64>> = scene.quadrotors.iter().map(|p| Vector3::from(*p)).collect();
    let target = Vector3::new(scene.target[0], scene.target[1], 0.0);
    let names = crate::model::StateLayout::new(bodies.len());
    let pairs = all_pairs(scenario.cameras.len(), bodies.len(), 1)
        .into_iter()
        .map(|pair| {
            let camera = match pair.observer {
                Observer::Camera(c) => Vector3::from(scenario.cameras[c].position),
                Observer::Quadrotor(i) => bodies[i],
            };
            let observed = match pair.observed {
                Entity::Quadrotor(j) => bodies[j],
                Entity::Target(_) => target,
            };
            let q = Query {
                camera,
                observed,
                bodies: &bodies,
                skip: [
                    pair.observer_quadrotor().unwrap_or(NO_OCCLUDER),
                    pair.observed_quadrotor().unwrap_or(NO_OCCLUDER),
                ],
            };
            let sd = vis.signed_distance(&q, OcclusionMode::Occluding, f64::INFINITY);
            let free = vis.frustum_signed_distance(&q);
            PairReport {
                observer: pair.observer.to_string(),
                observed: names.entity_name(pair.observed),
                visible: sd.visible(),
                signed_distance_m: sd.value,
                availability: smooth_availability(sd.value, scenario.visibility.slope),
                signed_distance_ignoring_occlusion_m: free.value,
            }
        })
        .collect();
    VisibilityReport { pairs }
}
