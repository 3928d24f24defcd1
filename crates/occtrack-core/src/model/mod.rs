//! The joint model: state layout, dynamics and measurements (MODEL.md §2–3, paper III-B).

pub mod actuation;
pub mod dynamics;
pub mod measurement;
pub mod motion;
pub mod sensor;
pub mod state;

pub use actuation::{Actuation, ActuatorState};
pub use dynamics::Dynamics;
pub use measurement::{MeasurementModel, NoiseModel, SparseJacobian};
pub use motion::{DiscreteMotion, TargetMotion};
pub use sensor::{Pinhole, SensorModel};
pub use state::{Entity, Observer, Pair, StateLayout, all_pairs, entity_name};

use nalgebra::Vector3;

use crate::settings::Scenario;

/// Dynamics and measurement models of one scenario, built from its settings.
#[derive(Debug, Clone, PartialEq)]
pub struct JointModel {
    /// State layout.
    pub layout: StateLayout,
    /// Motion model.
    pub dynamics: Dynamics,
    /// Measurement model.
    pub measurement: MeasurementModel,
    /// The region the target's position is known to stay in, `[[x_min, x_max], [y_min,
    /// y_max]]` (the workspace with `target.within_workspace`), or `None`.
    pub target_region: Option<[[f64; 2]; 2]>,
}

impl JointModel {
    /// The model of `scenario` with `n` quadrotors (the scenario's team size is not used, so
    /// that a caller can override it) and every target of [`Scenario::target_list`].
    pub fn new(scenario: &Scenario, n: usize) -> Self {
        let motions: Vec<TargetMotion> = scenario.target_list().iter().map(|(t, _)| t.motion_model()).collect();
        Self::with_targets(scenario, n, &motions)
    }

    /// The model of `scenario` with `n` quadrotors and one target block per entry of
    /// `targets` (the scenario's own `[target]` model is not used).
    pub fn with_targets(scenario: &Scenario, n: usize, targets: &[TargetMotion]) -> Self {
        let dynamics = Dynamics::new(n, scenario.world.dt, scenario.quadrotor.sigma_v, targets);
        let layout = dynamics.layout().clone();
        let cameras = scenario.cameras.iter().map(|c| Vector3::from(c.position)).collect();
        Self {
            layout: layout.clone(),
            dynamics,
            measurement: MeasurementModel::new(
                layout,
                cameras,
                NoiseModel { sigma0: scenario.sensor.sigma0, k: scenario.sensor.noise_k },
            )
            .with_sensor(SensorModel::from_settings(&scenario.sensor)),
            // One region for every target: the first target's setting (all of them in practice).
            target_region: scenario.target_list()[0]
                .0
                .within_workspace
                .then_some([scenario.workspace.x, scenario.workspace.y]),
        }
    }
}
