//! An episode as a rosbag2 bag (`occtrack run --bag DIR`; docs/MODEL.md §18): its topics,
//! their types, frames and stamps.
//!
//! Every stamp is simulation time. Step k runs from t_k = k·Δt to t_{k+1}: its command is
//! issued at t_k and applies until t_{k+1}; the bodies' true positions, the measurements the
//! step ends with and the filter's estimate after fusing them hold at t_{k+1} (`time_s` in
//! `steps.csv`). At one instant a bag holds, in this order, the measurements, the truth, the
//! estimates, the scene and then the next command: a measurement and a command with the same stamp mean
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
//! | `/occtrack/markers` | `visualization_msgs/msg/MarkerArray` | `world` | a 3D scene of the step ([`markers`]) |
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

use nalgebra::{Matrix2, Matrix3, Rotation3, UnitQuaternion, Vector3};
use occtrack_core::Scenario;
use occtrack_core::geometry::Frustum;
use occtrack_core::model::{Entity, Observer};
use occtrack_core::settings::SensorKind;
use occtrack_sim::Episode;

use crate::bag::{BagError, BagSummary, BagWriter};
use crate::messages::{
    ColorRgba, Header, Marker, MarkerArray, Point, PointStamped, Pose, PoseStamped, PoseWithCovariance,
    PoseWithCovarianceStamped, Quaternion, Time, Twist, TwistStamped, Vector3 as RosVector3,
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
    #[error(
        "world.dt = {dt} s over {steps} steps: the episode's stamps do not fit a ROS time (positive, below 2^31 s)"
    )]
    TimeStep {
        /// The scenario's Δt, s.
        dt: f64,
        /// The episode's steps.
        steps: usize,
    },
    /// The bag rejected a message.
    #[error(transparent)]
    Bag(#[from] BagError),
}

/// The name of a body in topics and frames.
pub(crate) fn entity_name(e: Entity, targets: usize) -> String {
    match e {
        Entity::Quadrotor(i) => format!("quadrotor{i}"),
        Entity::Target(_) if targets == 1 => "target".to_owned(),
        Entity::Target(j) => format!("target{j}"),
    }
}

/// The name of an observer in topics and frames.
pub(crate) fn observer_name(o: Observer) -> String {
    match o {
        Observer::Camera(c) => format!("camera{c}"),
        Observer::Quadrotor(i) => format!("quadrotor{i}"),
    }
}

pub(crate) fn header(stamp_ns: u64, frame: &str) -> Header {
    Header { stamp: Time::from_nanoseconds(stamp_ns), frame_id: frame.to_owned() }
}

pub(crate) fn pose(p: &Vector3<f64>) -> Pose {
    Pose { position: Point { x: p.x, y: p.y, z: p.z }, orientation: Quaternion::default() }
}

/// A 6 × 6 pose covariance (row-major) with `position` in its upper-left 3 × 3 block.
pub(crate) fn covariance(position: &Matrix3<f64>) -> [f64; 36] {
    let mut c = [0.0; 36];
    for r in 0..3 {
        for k in 0..3 {
            c[6 * r + k] = position[(r, k)];
        }
    }
    c
}

pub(crate) fn ground_covariance(cov: &Matrix2<f64>) -> [f64; 36] {
    let mut m = Matrix3::zeros();
    m.fixed_view_mut::<2, 2>(0, 0).copy_from(cov);
    covariance(&m)
}

/// Writes the bag of `episode`, flown under `scenario` with measurement logging and the
/// quadrotors' covariances kept (`FlightOptions { log_measurements: true, keep_replay: true, .. }`),
/// into the folder `dir` (which must exist) as the bag `name` ([`BagWriter::create`]).
///
/// # Errors
/// [`EpisodeBagError::Missing`] for an episode flown without them (checked before anything is
/// written); [`EpisodeBagError::TimeStep`] for stamps that do not fit a ROS time;
/// [`EpisodeBagError::Bag`] when the bag cannot be written.
pub fn write_episode_bag(
    episode: &Episode,
    scenario: &Scenario,
    dir: &std::path::Path,
    name: &str,
) -> Result<BagSummary, EpisodeBagError> {
    let dt = scenario.world.dt;
    let last = episode.records.last().map_or(0, |r| r.step + 1) as f64;
    // Stamps in whole nanoseconds, each rounded from k·Δt (Δt need not be a whole number of
    // them); `builtin_interfaces/Time` holds whole seconds in an int32.
    if !(dt > 0.0 && last * dt < f64::from(i32::MAX)) {
        return Err(EpisodeBagError::TimeStep { dt, steps: episode.records.len() });
    }
    let stamp = |k: usize| (k as f64 * dt * 1e9).round() as u64;
    let m = scenario.target_count();
    let sensor = scenario.sensor.model;
    let image = sensor != SensorKind::Position;
    for r in &episode.records {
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
    }
    let mut bag = BagWriter::create(dir, name)?;
    for r in &episode.records {
        let (issued, held) = (stamp(r.step), stamp(r.step + 1));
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
        for (j, (truth, estimate, cov)) in targets_of(r).iter().enumerate() {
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
        bag.add("/occtrack/markers", held, &markers(r, scenario, held))?;
    }
    Ok(bag.finish()?)
}

/// Each target's (truth, estimate, position covariance) at a record: the record's own fields
/// with one target, its `targets` with several.
fn targets_of(r: &occtrack_sim::StepRecord) -> Vec<(nalgebra::Vector2<f64>, nalgebra::Vector2<f64>, Matrix2<f64>)> {
    if r.targets.is_empty() {
        vec![(r.target, r.estimate, r.target_cov)]
    } else {
        r.targets.iter().map(|t| (t.truth, t.estimate, t.cov)).collect()
    }
}

const GREY: ColorRgba = ColorRgba { r: 0.45, g: 0.45, b: 0.5, a: 1.0 };
const BLUE: ColorRgba = ColorRgba { r: 0.15, g: 0.35, b: 0.9, a: 0.35 };
const RED: ColorRgba = ColorRgba { r: 0.85, g: 0.1, b: 0.1, a: 1.0 };
const ORANGE: ColorRgba = ColorRgba { r: 1.0, g: 0.55, b: 0.0, a: 0.45 };
const CAMERA: ColorRgba = ColorRgba { r: 0.1, g: 0.6, b: 0.3, a: 0.8 };

/// The eigen-axes of a covariance as an orientation and the 2σ ellipsoid's diameters (4σ along
/// each axis; a non-positive variance gives a flat axis).
fn ellipsoid(cov: &Matrix3<f64>) -> (Quaternion, RosVector3) {
    let sym = (cov + cov.transpose()) * 0.5;
    let eig = sym.symmetric_eigen();
    let mut axes = eig.eigenvectors;
    if axes.determinant() < 0.0 {
        axes.column_mut(2).neg_mut();
    }
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(axes));
    let d = |k: usize| 4.0 * eig.eigenvalues[k].max(0.0).sqrt();
    (Quaternion { x: q.i, y: q.j, z: q.k, w: q.w }, RosVector3 { x: d(0), y: d(1), z: d(2) })
}

/// A ground covariance's 2σ ellipse as a flat cylinder: rotated about z to its eigen-axes, its
/// diameters 4σ along each, 0.01 m thick.
fn ellipse(cov: &Matrix2<f64>) -> (Quaternion, RosVector3) {
    let eig = ((cov + cov.transpose()) * 0.5).symmetric_eigen();
    let v = eig.eigenvectors.column(0);
    let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), v.y.atan2(v.x));
    let d = |k: usize| 4.0 * eig.eigenvalues[k].max(0.0).sqrt();
    (Quaternion { x: q.i, y: q.j, z: q.k, w: q.w }, RosVector3 { x: d(0), y: d(1), z: 0.01 })
}

/// A camera's truncated pyramid at `p` as line segments: both depth planes' rectangles and the
/// four lateral edges, the far plane raised to the ground where it lies below it (nothing
/// below the ground can be seen).
fn frustum_lines(frustum: &Frustum, p: &Vector3<f64>) -> Vec<Point> {
    let corners = |d: f64| {
        let h = frustum.half_widths(d);
        [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)].map(|(sx, sy)| Point {
            x: p.x + sx * h.x,
            y: p.y + sy * h.y,
            z: p.z - d,
        })
    };
    let (near, far) = (corners(frustum.near), corners(frustum.far.min(p.z).max(frustum.near)));
    let mut lines = Vec::with_capacity(24);
    for k in 0..4 {
        lines.extend([near[k], near[(k + 1) % 4], far[k], far[(k + 1) % 4], near[k], far[k]]);
    }
    lines
}

/// The 3D scene of one record at `stamp` (frame `world`), one marker per thing, replaced at
/// every step by its namespace and id: `bodies` (each quadrotor's true body, a box of its
/// polygon's extent and `quadrotor.body_height`), `estimates` (its estimate's 2σ ellipsoid),
/// `cameras` and `quadrotor_cameras` (each frustum as lines, at the fixed camera and at the
/// true quadrotor), `targets` (the true target, a 0.08 m sphere) and `target_estimates` (the
/// estimate's 2σ ellipse, a flat cylinder); a frustum's far plane is cut at the ground. Needs the quadrotors' covariances (an episode
/// flown with `keep_replay`).
pub fn markers(r: &occtrack_sim::StepRecord, scenario: &Scenario, stamp: u64) -> MarkerArray {
    let targets: Vec<_> = targets_of(r).into_iter().map(|(t, e, c)| (Some(t), e, c)).collect();
    scene_markers(
        &Scene {
            bodies: &r.quadrotors,
            estimates: &r.quadrotor_estimates,
            covariances: &r.quadrotor_covariances,
            targets: &targets,
        },
        scenario,
        stamp,
    )
}

/// A target in a [`Scene`]: its true position (when known), its estimate and the estimate's
/// position covariance.
pub type SceneTarget = (Option<nalgebra::Vector2<f64>>, nalgebra::Vector2<f64>, Matrix2<f64>);

/// What one step's 3D scene shows ([`scene_markers`]).
#[derive(Debug, Clone, Copy)]
pub struct Scene<'a> {
    /// Where each quadrotor's body and camera are drawn (the truth in a bag; the live tracker
    /// draws them at the truth when the simulator publishes it, else at its estimates).
    pub bodies: &'a [Vector3<f64>],
    /// Each quadrotor's estimated position.
    pub estimates: &'a [Vector3<f64>],
    /// Each quadrotor's position covariance.
    pub covariances: &'a [Matrix3<f64>],
    /// Each target's true position (when known), estimate and position covariance.
    pub targets: &'a [SceneTarget],
}

/// The markers of [`markers`] for any [`Scene`]: a target without its truth has no `targets`
/// sphere.
pub fn scene_markers(scene: &Scene<'_>, scenario: &Scenario, stamp: u64) -> MarkerArray {
    let base = |ns: &str, id: usize, kind: i32, color: ColorRgba| Marker {
        header: header(stamp, "world"),
        ns: ns.to_owned(),
        id: i32::try_from(id).unwrap_or(i32::MAX),
        kind,
        action: Marker::ADD,
        color,
        ..Marker::default()
    };
    let body = &scenario.quadrotor.body;
    let extent = |a: usize| {
        let (lo, hi) = body.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v[a]), hi.max(v[a])));
        (hi - lo).max(0.0)
    };
    let size = RosVector3 { x: extent(0), y: extent(1), z: scenario.quadrotor.body_height };
    let frustum = Frustum::from_settings(&scenario.sensor);
    let frustum_marker = |ns: &str, id: usize, at: &Vector3<f64>| Marker {
        points: frustum_lines(&frustum, at),
        scale: RosVector3 { x: 0.01, ..RosVector3::default() },
        ..base(ns, id, Marker::LINE_LIST, CAMERA)
    };
    let mut markers = Vec::new();
    for (i, p) in scene.bodies.iter().enumerate() {
        markers.push(Marker { pose: pose(p), scale: size, ..base("bodies", i, Marker::CUBE, GREY) });
        markers.push(frustum_marker("quadrotor_cameras", i, p));
    }
    for (i, (p, cov)) in scene.estimates.iter().zip(scene.covariances).enumerate() {
        let (orientation, scale) = ellipsoid(cov);
        let pose = Pose { position: Point { x: p.x, y: p.y, z: p.z }, orientation };
        markers.push(Marker { pose, scale, ..base("estimates", i, Marker::SPHERE, BLUE) });
    }
    for (c, camera) in scenario.cameras.iter().enumerate() {
        markers.push(frustum_marker("cameras", c, &Vector3::from(camera.position)));
    }
    for (j, (truth, estimate, cov)) in scene.targets.iter().enumerate() {
        if let Some(truth) = truth {
            let ball = RosVector3 { x: 0.08, y: 0.08, z: 0.08 };
            markers.push(Marker {
                pose: pose(&Vector3::new(truth.x, truth.y, 0.0)),
                scale: ball,
                ..base("targets", j, Marker::SPHERE, RED)
            });
        }
        let (orientation, scale) = ellipse(cov);
        let pose = Pose { position: Point { x: estimate.x, y: estimate.y, z: 0.0 }, orientation };
        markers.push(Marker { pose, scale, ..base("target_estimates", j, Marker::CYLINDER, ORANGE) });
    }
    MarkerArray { markers }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix2, Matrix3};

    /// R · diag((d/4)²) · Rᵀ of a marker's orientation and diameters: the covariance it draws.
    fn drawn(q: &Quaternion, d: [f64; 3]) -> Matrix3<f64> {
        let r = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z)).to_rotation_matrix();
        let s = Matrix3::from_diagonal(&Vector3::new(d[0], d[1], d[2]).map(|v| (v / 4.0).powi(2)));
        r.matrix() * s * r.matrix().transpose()
    }

    #[test]
    fn an_ellipsoid_marker_draws_its_covariance() {
        // Covariances with correlated axes (A·Aᵀ of a fixed A) and a diagonal one: the
        // marker's pose and diameters give back the matrix.
        let a = Matrix3::new(0.3, 0.05, -0.02, 0.1, 0.2, 0.04, -0.06, 0.03, 0.15);
        for cov in [a * a.transpose(), Matrix3::from_diagonal(&Vector3::new(0.01, 0.04, 0.0009))] {
            let (q, s) = ellipsoid(&cov);
            let back = drawn(&q, [s.x, s.y, s.z]);
            assert!((back - cov).amax() < 1e-12, "{back} vs {cov}");
        }
        let c2 = Matrix2::new(0.04, 0.015, 0.015, 0.01);
        let (q, s) = ellipse(&c2);
        let back = drawn(&q, [s.x, s.y, 0.0]);
        assert!((back.fixed_view::<2, 2>(0, 0) - c2).amax() < 1e-12, "{back}");
        assert_eq!(s.z, 0.01);
    }

    /// A scene without the targets' truth (the live tracker's, against real robots) has every
    /// marker but the target spheres; its bodies are where the scene says.
    #[test]
    fn a_scene_without_the_truth_draws_the_estimates() {
        let sc = Scenario::default();
        let estimates = sc.team.initial_positions();
        let covariances = vec![Matrix3::identity() * 0.01; estimates.len()];
        let targets = [(None, nalgebra::Vector2::new(0.2, -0.1), Matrix2::identity() * 0.02)];
        let scene = Scene { bodies: &estimates, estimates: &estimates, covariances: &covariances, targets: &targets };
        let drawn = scene_markers(&scene, &sc, 7);
        let count = |ns: &str| drawn.markers.iter().filter(|m| m.ns == ns).count();
        assert_eq!(count("targets"), 0);
        assert_eq!((count("bodies"), count("estimates"), count("target_estimates")), (3, 3, 1));
        let body = drawn.markers.iter().find(|m| m.ns == "bodies" && m.id == 2).unwrap();
        let at = body.pose.position;
        assert_eq!(Vector3::new(at.x, at.y, at.z), estimates[2]);
        let with_truth = [(Some(nalgebra::Vector2::new(0.25, -0.1)), targets[0].1, targets[0].2)];
        let drawn = scene_markers(&Scene { targets: &with_truth, ..scene }, &sc, 7);
        assert_eq!(drawn.markers.iter().filter(|m| m.ns == "targets").count(), 1);
    }

    #[test]
    fn a_frustum_is_twelve_edges_between_its_depth_planes() {
        let f = Frustum { tan_half_x: 0.5, tan_half_y: 0.25, near: 0.5, far: 2.0 };
        let lines = frustum_lines(&f, &Vector3::new(1.0, 2.0, 4.0));
        assert_eq!(lines.len(), 24);
        // 1 m up, the far plane (2 m deep) is cut at the ground.
        assert!(frustum_lines(&f, &Vector3::new(0.0, 0.0, 1.0)).iter().all(|p| p.z == 0.5 || p.z == 0.0));
        let (xs, zs): (Vec<f64>, Vec<f64>) = lines.iter().map(|p| (p.x, p.z)).unzip();
        assert_eq!(xs.iter().copied().fold(f64::NEG_INFINITY, f64::max), 1.0 + 2.0 * 0.5);
        assert!(zs.iter().all(|&z| z == 3.5 || z == 2.0));
        assert!(lines.iter().all(|p| (p.y - 2.0).abs() <= 0.25 * (4.0 - p.z) + 1e-12));
    }
}
