//! An episode as a rosbag2 bag (`occtrack run --bag DIR`; docs/MODEL.md §18): its topics,
//! their types, frames and stamps.
//!
//! Every stamp is simulation time. Step k runs from t_k = k·Δt to t_{k+1}: its command is
//! issued at t_k and applies until t_{k+1}; the bodies' true positions, the measurements the
//! step ends with and the filter's estimate after fusing them hold at t_{k+1} (`time_s` in
//! `steps.csv`). At one instant a bag holds, in this order, the measurements, the truth, the
//! estimates and then the next command: a measurement and a command with the same stamp mean
//! that the measurement was taken before the command moved anything.
//!
//! | topic | type | frame | what |
//! |---|---|---|---|
//! | `/occtrack/quadrotor{i}/truth` | `geometry_msgs/msg/PoseStamped` | `world` | the true position |
//! | `/occtrack/quadrotor{i}/estimate` | `geometry_msgs/msg/PoseWithCovarianceStamped` | `world` | the filter's position and its 3 × 3 covariance |
//! | `/occtrack/quadrotor{i}/cmd_vel` | `geometry_msgs/msg/TwistStamped` | `world` | the control executed (after the safety layer): the input of the filter's prediction |
//! | `/occtrack/target/truth` (`target{j}` with several) | `geometry_msgs/msg/PoseStamped` | `world` | the true position (z = 0) |
//! | `/occtrack/target/estimate` (`target{j}`) | `geometry_msgs/msg/PoseWithCovarianceStamped` | `world` | the filter's position and its 2 × 2 covariance |
//! | `/occtrack/{observer}/sees/{observed}` | `geometry_msgs/msg/PointStamped` | the observer | every measurement the filter fused |
//!
//! Orientations are the identity and their variances 0: the model's bodies and cameras keep
//! the world's axes (level, no yaw; docs/MODEL.md §1), so a quadrotor's or a camera's frame is
//! the world's translated to it. The target's z is 0 with variance 0 (it moves on the ground).
//! A measurement's point is in its observer's frame: a quadrotor's relative fix p_j − p_i as
//! the model has it (§3), a fixed camera's absolute fix minus the camera's position. With
//! pixel cameras (`sensor.model = pixel | pixel-depth`, §3.1) the point is (u, v, 0) in pixels,
//! or (u px, v px, depth m), in the frame `{observer}/image`. Observers are named `camera{c}`
//! and `quadrotor{i}`, the observed `quadrotor{i}` and `target` (`target{j}` with several).
//! Unlabelled detections appear as the target the filter associated them with; those it took
//! for clutter were not fused and are not in the bag.

use nalgebra::{Matrix2, Matrix3, Vector3};
use occtrack_core::Scenario;
use occtrack_core::model::{Entity, Observer};
use occtrack_core::settings::SensorKind;
use occtrack_sim::Episode;

use crate::bag::{BagError, BagWriter};
use crate::messages::{
    Header, Point, PointStamped, Pose, PoseStamped, PoseWithCovariance, PoseWithCovarianceStamped, Quaternion, Time,
    Twist, TwistStamped, Vector3 as RosVector3,
};

/// An episode that cannot become a bag.
#[derive(Debug, thiserror::Error)]
pub enum EpisodeBagError {
    /// The episode was flown without what the bag needs.
    #[error("step {step}: the episode has no {what}; fly it with {option}")]
    Missing {
        /// The first step without it.
        step: usize,
        /// What is missing.
        what: &'static str,
        /// The `EpisodeSpec` / `FlightOptions` field that keeps it.
        option: &'static str,
    },
    /// The stamps do not fit a ROS time: Δt not positive, or the episode longer than 2³¹ s.
    #[error("world.dt = {0} s: the episode's stamps do not fit a ROS time (positive, below 2^31 s)")]
    TimeStep(f64),
    /// The bag rejected a message.
    #[error(transparent)]
    Bag(#[from] BagError),
}

/// The name of a body in topics and frames.
fn entity_name(e: Entity, targets: usize) -> String {
    match e {
        Entity::Quadrotor(i) => format!("quadrotor{i}"),
        Entity::Target(_) if targets == 1 => "target".to_owned(),
        Entity::Target(j) => format!("target{j}"),
    }
}

/// The name of an observer in topics and frames.
fn observer_name(o: Observer) -> String {
    match o {
        Observer::Camera(c) => format!("camera{c}"),
        Observer::Quadrotor(i) => format!("quadrotor{i}"),
    }
}

fn header(stamp_ns: u64, frame: &str) -> Header {
    Header { stamp: Time::from_nanoseconds(stamp_ns), frame_id: frame.to_owned() }
}

fn pose(p: &Vector3<f64>) -> Pose {
    Pose { position: Point { x: p.x, y: p.y, z: p.z }, orientation: Quaternion::default() }
}

/// A 6 × 6 pose covariance (row-major) with `position` in its upper-left 3 × 3 block.
fn covariance(position: &Matrix3<f64>) -> [f64; 36] {
    let mut c = [0.0; 36];
    for r in 0..3 {
        for k in 0..3 {
            c[6 * r + k] = position[(r, k)];
        }
    }
    c
}

fn ground_covariance(cov: &Matrix2<f64>) -> [f64; 36] {
    let mut m = Matrix3::zeros();
    m.fixed_view_mut::<2, 2>(0, 0).copy_from(cov);
    covariance(&m)
}

/// The bag of `episode`, flown under `scenario` with measurement logging and the quadrotors'
/// covariances kept (`FlightOptions { log_measurements: true, keep_replay: true, .. }`).
///
/// # Errors
/// [`EpisodeBagError::Missing`] for an episode flown without them; [`EpisodeBagError::TimeStep`]
/// for stamps that do not fit a ROS time.
pub fn episode_bag(episode: &Episode, scenario: &Scenario) -> Result<BagWriter, EpisodeBagError> {
    let dt = scenario.world.dt;
    let last = episode.records.last().map_or(0, |r| r.step + 1) as f64;
    // Stamps in whole nanoseconds, each rounded from k·Δt (Δt need not be a whole number of
    // them); `builtin_interfaces/Time` holds whole seconds in an int32.
    if !(dt > 0.0 && last * dt < f64::from(i32::MAX)) {
        return Err(EpisodeBagError::TimeStep(dt));
    }
    let stamp = |k: usize| (k as f64 * dt * 1e9).round() as u64;
    let m = scenario.target_count();
    let sensor = scenario.sensor.model;
    let image = sensor != SensorKind::Position;
    let mut bag = BagWriter::new();
    for r in &episode.records {
        let (issued, held) = (stamp(r.step), stamp(r.step + 1));
        if r.quadrotor_covariances.len() != r.quadrotors.len() {
            return Err(EpisodeBagError::Missing {
                step: r.step,
                what: "quadrotor covariances",
                option: "keep_replay = true",
            });
        }
        if r.measurements > 0 && r.measurement_log.is_empty() {
            return Err(EpisodeBagError::Missing {
                step: r.step,
                what: "measurement log",
                option: "log_measurements = true",
            });
        }
        for (i, u) in r.controls.iter().enumerate() {
            let twist = Twist { linear: RosVector3 { x: u.x, y: u.y, z: u.z }, angular: RosVector3::default() };
            bag.add(
                &format!("/occtrack/quadrotor{i}/cmd_vel"),
                issued,
                &TwistStamped { header: header(issued, "world"), twist },
            )?;
        }
        for l in &r.measurement_log {
            if l.detection.is_some_and(|d| d.associated.is_none()) {
                continue;
            }
            let observer = observer_name(l.pair.observer);
            let observed = entity_name(l.pair.observed, m);
            let z = match (sensor, l.pair.observer) {
                (SensorKind::Position, Observer::Camera(c)) => l.z - Vector3::from(scenario.cameras[c].position),
                (SensorKind::Position, Observer::Quadrotor(_)) => l.z,
                (SensorKind::Pixel, _) => Vector3::new(l.z.x, l.z.y, 0.0),
                (SensorKind::PixelDepth, _) => l.z,
            };
            let frame = if image { format!("{observer}/image") } else { observer.clone() };
            let point = PointStamped { header: header(held, &frame), point: Point { x: z.x, y: z.y, z: z.z } };
            bag.add(&format!("/occtrack/{observer}/sees/{observed}"), held, &point)?;
        }
        for (i, p) in r.quadrotors.iter().enumerate() {
            bag.add(
                &format!("/occtrack/quadrotor{i}/truth"),
                held,
                &PoseStamped { header: header(held, "world"), pose: pose(p) },
            )?;
        }
        for (i, (p, cov)) in r.quadrotor_estimates.iter().zip(&r.quadrotor_covariances).enumerate() {
            let estimate = PoseWithCovarianceStamped {
                header: header(held, "world"),
                pose: PoseWithCovariance { pose: pose(p), covariance: covariance(cov) },
            };
            bag.add(&format!("/occtrack/quadrotor{i}/estimate"), held, &estimate)?;
        }
        let targets: Vec<_> = if r.targets.is_empty() {
            vec![(r.target, r.estimate, r.target_cov)]
        } else {
            r.targets.iter().map(|t| (t.truth, t.estimate, t.cov)).collect()
        };
        for (j, (truth, estimate, cov)) in targets.iter().enumerate() {
            let name = entity_name(Entity::Target(j), m);
            let truth = pose(&Vector3::new(truth.x, truth.y, 0.0));
            bag.add(
                &format!("/occtrack/{name}/truth"),
                held,
                &PoseStamped { header: header(held, "world"), pose: truth },
            )?;
            let estimate = PoseWithCovarianceStamped {
                header: header(held, "world"),
                pose: PoseWithCovariance {
                    pose: pose(&Vector3::new(estimate.x, estimate.y, 0.0)),
                    covariance: ground_covariance(cov),
                },
            };
            bag.add(&format!("/occtrack/{name}/estimate"), held, &estimate)?;
        }
    }
    Ok(bag)
}
