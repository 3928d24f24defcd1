//! occtrack's two live ROS 2 nodes (docs/MODEL.md §18.2): the tracker ([`run_tracker`],
//! `occtrack ros2`: the joint EKF and a planner) and the simulator ([`run_simulator`],
//! `occtrack ros2 --sim`: truth, sensing and the robots executing `cmd_vel`), which together
//! close the loop of `occtrack run` over ROS 2 topics.
//!
//! | topic | type | from | stamp |
//! |---|---|---|---|
//! | `/clock` | `rosgraph_msgs/msg/Clock` | simulator | t_k, after everything of the step that ends at t_k |
//! | `/{ns}{i}/cmd_vel` | `geometry_msgs/msg/Twist` | tracker | (none: the command for the step the last `/clock` began) |
//! | `/{ns}{i}/velocity` | `geometry_msgs/msg/TwistStamped` | simulator | t_k: the velocity robot i flew from t_k to t_{k+1} |
//! | `/occtrack/{observer}/sees/{observed}` | `geometry_msgs/msg/PointStamped` | simulator | t_{k+1}, capture |
//! | `/occtrack/quadrotor{i}/truth`, `/occtrack/target/truth` | `geometry_msgs/msg/PoseStamped` | simulator | t_{k+1} |
//! | `/occtrack/quadrotor{i}/estimate`, `/occtrack/target/estimate` | `geometry_msgs/msg/PoseWithCovarianceStamped` | tracker | t_{k+1} |
//! | `/occtrack/markers` | `visualization_msgs/msg/MarkerArray` | tracker | t_{k+1}: the scene of a bag's (§18), the bodies at the truth where the simulator publishes it, else at the estimates |
//!
//! `ns` is `cf` by default (Crazyswarm2's robots `/cf0`, `/cf1`, …). A measurement's frame is
//! that of `occtrack run --bag` (§18) but for a fixed camera's position fix, which the
//! simulator sends in `world` (absolute, as a calibrated camera's driver gives it); the tracker
//! takes a camera's fix in `world` or in the camera's own frame.
//!
//! **Lock-step.** Step k: the simulator has published `/clock` = t_k; the tracker plans on its
//! belief and publishes every robot's `cmd_vel`; the simulator, once it has all of them, flies
//! them (through the scenario's actuator, §2.1), publishes each robot's velocity, the
//! measurements of the true state at t_{k+1} in the order it drew them, the truth, and then
//! `/clock` = t_{k+1}; at that clock the tracker predicts with the velocities, fuses the
//! measurements stamped t_{k+1} in the order they came, publishes its estimates and plans step
//! k + 1. The nodes connect to one router and not to each other (gossip scouting off), so every
//! message of the simulator reaches the tracker over one link in the order it was published;
//! with the run's seed, the records are `occtrack run`'s bit for bit (the test
//! `ros2_loop_is_the_run`). The simulator repeats `/clock` = 0 until the tracker's first commands
//! arrive, so the two may start in either order.
//!
//! **Real time** (`--real-time` on the simulator, [`LiveOptions::rate_hz`]): `/clock` = t_k is
//! published at the wall time t₀ + k·Δt; each robot flies the newest command that came before the
//! next tick, and a robot without one keeps flying its previous command (the tick counts as
//! missed, [`SimulatorRun::missed_ticks`]). The tracker's own model of the actuator follows the
//! commands it sent, so after a missed tick of a lagging robot it is off until the queue has
//! drained (the prediction itself uses the velocities the robots report).

use std::collections::HashMap;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use nalgebra::{DVector, Matrix3, Vector3};
use occtrack_core::Scenario;
use occtrack_core::estimation::Measurement;
use occtrack_core::model::{Actuation, Entity, JointModel, Observer, Pair, all_pairs};
use occtrack_core::settings::SensorKind;
use occtrack_planning::{PlanRequest, PlannerKind, SafetyFilter};
use occtrack_sim::{Sensing, TargetPath, Truth};

use super::{Node, Publisher, Ros2Error, Ros2Options};
use crate::episode::{Scene, covariance, entity_name, ground_covariance, header, observer_name, pose, scene_markers};
use crate::messages::{
    Clock, MarkerArray, Point, PointStamped, PoseStamped, PoseWithCovariance, PoseWithCovarianceStamped, Time, Twist,
    TwistStamped, Vector3 as RosVector3,
};
use crate::replay::{Replay, ReplayStep, initial_filter};

/// What both live nodes are told.
#[derive(Debug, Clone)]
pub struct LiveOptions {
    /// The robots' namespace prefix: robot i is `/{namespace}{i}` (default `cf`).
    pub namespace: String,
    /// Steps to fly (the simulator and the tracker must be given the same).
    pub steps: usize,
    /// How long a node waits for the other before it gives up.
    pub timeout: Duration,
    /// The simulator's real-time rate, Hz (`None`: lock-step, as fast as the tracker plans).
    pub rate_hz: Option<f64>,
}

impl Default for LiveOptions {
    fn default() -> Self {
        Self { namespace: "cf".into(), steps: 400, timeout: Duration::from_secs(30), rate_hz: None }
    }
}

/// Robot i's command topic: `/{ns}{i}/cmd_vel`.
pub fn command_topic(namespace: &str, i: usize) -> String {
    format!("/{namespace}{i}/cmd_vel")
}

/// Robot i's executed-velocity topic: `/{ns}{i}/velocity`.
pub fn velocity_topic(namespace: &str, i: usize) -> String {
    format!("/{namespace}{i}/velocity")
}

/// The topic of a pair's measurements: `/occtrack/{observer}/sees/{observed}`.
pub fn measurement_topic(pair: Pair, targets: usize) -> String {
    format!("/occtrack/{}/sees/{}", observer_name(pair.observer), entity_name(pair.observed, targets))
}

fn body_topic(e: Entity, targets: usize, what: &str) -> String {
    format!("/occtrack/{}/{what}", entity_name(e, targets))
}

/// How many Zenoh sessions `node` reaches, for an error message: none means that no router
/// (or peer) is at the endpoints.
fn reach(node: &Node, ros: &Ros2Options) -> String {
    match node.connections() {
        0 if ros.router => format!("no other node has connected to this router at {:?}", ros.listen),
        0 => format!("no Zenoh router reached at {:?}", ros.connect),
        k => format!("connected to {k} Zenoh session{}", if k == 1 { "" } else { "s" }),
    }
}

/// The scenario's stamp of t_k in nanoseconds (k·Δt rounded, as in a bag).
fn stamp(k: usize, dt: f64) -> u64 {
    (k as f64 * dt * 1e9).round() as u64
}

fn vector(v: &RosVector3) -> Vector3<f64> {
    Vector3::new(v.x, v.y, v.z)
}

fn ros_vector(v: &Vector3<f64>) -> RosVector3 {
    RosVector3 { x: v.x, y: v.y, z: v.z }
}

/// The scenarios the live nodes fly: labelled detections only (an unlabelled detection's
/// association is the tracker's, and its clutter the simulator's: not yet on the wire), and a
/// planner that does not read the truth.
///
/// # Errors
/// [`Ros2Error::Unsupported`] naming the setting.
pub fn check_live(scenario: &Scenario, planner: Option<PlannerKind>) -> Result<(), Ros2Error> {
    if !scenario.sensor.labelled {
        return Err(Ros2Error::Unsupported(
            "sensor.labelled = false: the live nodes fuse labelled measurements only (set sensor.labelled = true)"
                .into(),
        ));
    }
    if scenario.asynchronous() {
        return Err(Ros2Error::Unsupported(
            "some camera has its own rate_hz or latency_s (MODEL.md §3.2): the live nodes step the sensors on the \
             tick; leave rate_hz unset and latency_s = 0"
                .into(),
        ));
    }
    if planner == Some(PlannerKind::Clairvoyant) {
        return Err(Ros2Error::Unsupported(
            "the clairvoyant planner reads the true future, which a live tracker does not have; choose another \
             --planner"
                .into(),
        ));
    }
    Ok(())
}

/// What the tracker's subscriptions deliver, in arrival order.
enum TrackerEvent {
    Clock(u64),
    Velocity(usize, u64, Vector3<f64>),
    Measurement(Pair, u64, String, Vector3<f64>),
    Truth(Entity, u64, Vector3<f64>),
    Bad(Ros2Error),
}

/// A finished tracker run.
#[derive(Debug, Clone)]
pub struct TrackerRun {
    /// One step per command set sent: `controls` the commands, the estimates after the step's
    /// update, the truth where the simulator published it ([`Replay::steps_csv`] writes them).
    pub replay: Replay,
    /// The velocities the robots reported flying, per step.
    pub flown: Vec<Vec<Vector3<f64>>>,
    /// Wall time of each step's planning (planner and safety layer), seconds.
    pub plan_times_s: Vec<f64>,
}

/// The tracker (`occtrack ros2`): flies `options.steps` steps of `scenario` with a planner of
/// `kind` against whatever publishes `/clock`, the velocities and the measurements (the
/// simulator, or a real team), and returns its records. `on_step` is called after each step.
///
/// # Errors
/// [`Ros2Error`]: the session, a message that does not decode or does not fit the protocol, a
/// silence longer than `options.timeout`, the filter.
pub fn run_tracker(
    ros: &Ros2Options,
    scenario: &Scenario,
    kind: PlannerKind,
    options: &LiveOptions,
    mut on_step: impl FnMut(&ReplayStep),
) -> Result<TrackerRun, Ros2Error> {
    check_live(scenario, Some(kind))?;
    let sc = scenario;
    let (n, m, dt) = (sc.team.count, sc.target_count(), sc.world.dt);
    let node = Node::open(ros, "/", "occtrack_tracker")?;
    let (tx, rx) = mpsc::channel::<TrackerEvent>();
    let mut subs = Vec::new();
    let send = |tx: &mpsc::Sender<TrackerEvent>, e: Result<TrackerEvent, Ros2Error>| {
        let _ = tx.send(e.unwrap_or_else(TrackerEvent::Bad));
    };
    let t = tx.clone();
    subs.push(node.subscribe::<Clock, _>("/clock", move |c| {
        send(&t, c.map(|c| TrackerEvent::Clock(c.clock.nanoseconds().unwrap_or(0))));
    })?);
    for i in 0..n {
        let t = tx.clone();
        subs.push(node.subscribe::<TwistStamped, _>(&velocity_topic(&options.namespace, i), move |v| {
            send(
                &t,
                v.map(|v| {
                    TrackerEvent::Velocity(i, v.header.stamp.nanoseconds().unwrap_or(0), vector(&v.twist.linear))
                }),
            );
        })?);
    }
    for pair in all_pairs(sc.cameras.len(), n, m) {
        let t = tx.clone();
        subs.push(node.subscribe::<PointStamped, _>(&measurement_topic(pair, m), move |p| {
            send(
                &t,
                p.map(|p| {
                    let stamp = p.header.stamp.nanoseconds().unwrap_or(0);
                    TrackerEvent::Measurement(
                        pair,
                        stamp,
                        p.header.frame_id,
                        Vector3::new(p.point.x, p.point.y, p.point.z),
                    )
                }),
            );
        })?);
    }
    let bodies: Vec<Entity> = (0..n).map(Entity::Quadrotor).chain((0..m).map(Entity::Target)).collect();
    for &e in &bodies {
        let t = tx.clone();
        subs.push(node.subscribe::<PoseStamped, _>(&body_topic(e, m, "truth"), move |p| {
            send(
                &t,
                p.map(|p| {
                    let q = p.pose.position;
                    TrackerEvent::Truth(e, p.header.stamp.nanoseconds().unwrap_or(0), Vector3::new(q.x, q.y, q.z))
                }),
            );
        })?);
    }
    drop(tx);
    let mut commands: Vec<Publisher<Twist>> =
        (0..n).map(|i| node.publisher(&command_topic(&options.namespace, i))).collect::<Result<_, _>>()?;
    let mut estimates: Vec<Publisher<PoseWithCovarianceStamped>> =
        bodies.iter().map(|&e| node.publisher(&body_topic(e, m, "estimate"))).collect::<Result<_, _>>()?;
    let mut scene: Publisher<MarkerArray> = node.publisher("/occtrack/markers")?;

    // The initial belief and the planner as `occtrack run` builds them.
    let (mut belief, mut ekf) = initial_filter(sc).map_err(occtrack_sim::SimError::from)?;
    let layout = ekf.model().layout.clone();
    let mut planner =
        occtrack_planning::build_planner(kind, sc, n, sc.simulation.seed).map_err(occtrack_sim::SimError::from)?;
    let mut safety = SafetyFilter::new(sc, n);
    let actuation = Actuation::from_scenario(sc);
    let mut actuator = actuation.at_rest(n);
    planner.reset();
    safety.reset();
    let image = sc.sensor.model != SensorKind::Position;

    let mut steps: Vec<ReplayStep> = Vec::with_capacity(options.steps);
    let mut flown_log = Vec::with_capacity(options.steps);
    let mut plan_times = Vec::with_capacity(options.steps);
    let mut velocities: Vec<HashMap<u64, Vector3<f64>>> = vec![HashMap::new(); n];
    let mut measurements: Vec<(Pair, u64, String, Vector3<f64>)> = Vec::new();
    let mut truth: HashMap<(Entity, u64), Vector3<f64>> = HashMap::new();
    let mut sent: Vec<Vector3<f64>> = Vec::new();
    let mut planned = 0usize; // command sets sent
    let mut unused = 0usize;
    let mut ms = Vec::new();
    let mut last_clock: Option<u64> = None;
    let mut waiting_since = Instant::now();
    while planned < options.steps || steps.len() < options.steps {
        let event = rx.recv_timeout(options.timeout.saturating_sub(waiting_since.elapsed())).map_err(|_| {
            Ros2Error::Silent {
                step: planned.saturating_sub(1),
                what: format!(
                    "{} ({})",
                    if planned == 0 {
                        "the first /clock (is `occtrack ros2 --sim` or the robots' clock running?)".to_owned()
                    } else {
                        format!("/clock = {:.3} s", stamp(planned, dt) as f64 * 1e-9)
                    },
                    reach(&node, ros)
                ),
                waited_s: waiting_since.elapsed().as_secs_f64(),
            }
        })?;
        let clock = match event {
            TrackerEvent::Bad(e) => return Err(e),
            TrackerEvent::Velocity(i, s, v) => {
                velocities[i].insert(s, v);
                continue;
            }
            TrackerEvent::Measurement(pair, s, frame, p) => {
                measurements.push((pair, s, frame, p));
                continue;
            }
            TrackerEvent::Truth(e, s, p) => {
                truth.insert((e, s), p);
                continue;
            }
            TrackerEvent::Clock(c) => c,
        };
        if last_clock.is_some_and(|l| clock <= l) {
            continue; // a repeated clock (the simulator repeats t = 0 until it hears us)
        }
        let expected = stamp(planned, dt);
        if clock.abs_diff(expected) > 1 {
            return Err(Ros2Error::Protocol {
                step: planned,
                what: format!(
                    "/clock jumped to {:.9} s; the tracker expected {:.9} s (world.dt = {dt} s: give both nodes the same \
                     scenario)",
                    clock as f64 * 1e-9,
                    expected as f64 * 1e-9
                ),
            });
        }
        last_clock = Some(clock);
        waiting_since = Instant::now();
        if planned > 0 {
            // Step k = planned − 1 ends: predict with the velocities flown, fuse its measurements.
            let k = planned - 1;
            let issued = stamp(k, dt);
            let flown: Vec<Vector3<f64>> = (0..n)
                .map(|i| {
                    // The velocity stamped t_k (±1 ns: a stack may round k·Δt the other way).
                    let key = velocities[i].keys().copied().find(|s| s.abs_diff(issued) <= 1);
                    key.and_then(|s| velocities[i].remove(&s)).ok_or_else(|| Ros2Error::Protocol {
                        step: k,
                        what: format!(
                            "no {} stamped {:.9} s before /clock = {:.9} s",
                            velocity_topic(&options.namespace, i),
                            issued as f64 * 1e-9,
                            clock as f64 * 1e-9
                        ),
                    })
                })
                .collect::<Result<_, _>>()?;
            ekf.predict(&mut belief, &flown).map_err(|source| Ros2Error::Filter { step: k, source })?;
            ms.clear();
            for (pair, s, frame, p) in measurements.drain(..) {
                // Captured in (t_k, t_{k+1}], fused at the step's end; within 1 ns of t_k a stamp
                // belongs to the step before (a stack may round k·Δt either way).
                if s <= issued + 1 || s > clock + 1 {
                    unused += 1;
                    continue;
                }
                let z = match pair.observer {
                    Observer::Camera(c) if !image && frame != "world" => {
                        if frame != observer_name(pair.observer) {
                            return Err(Ros2Error::Protocol {
                                step: k,
                                what: format!(
                                    "{}: frame {frame:?}; a camera's fix is in `world` or in the camera's frame",
                                    measurement_topic(pair, m)
                                ),
                            });
                        }
                        p + Vector3::from(sc.cameras[c].position)
                    }
                    _ => p,
                };
                ms.push(Measurement { pair, z });
            }
            ekf.update_all(&mut belief, &ms).map_err(|source| Ros2Error::Filter { step: k, source })?;
            for (slot, &e) in estimates.iter_mut().zip(&bodies) {
                let message = match e {
                    Entity::Quadrotor(i) => {
                        let o = layout.quadrotor(i);
                        PoseWithCovariance {
                            pose: pose(&layout.quad_position(&belief.mean, i)),
                            covariance: covariance(&belief.cov.fixed_view::<3, 3>(o, o).into_owned()),
                        }
                    }
                    Entity::Target(j) => {
                        let p = layout.target_position(&belief.mean, j);
                        PoseWithCovariance {
                            pose: pose(&Vector3::new(p.x, p.y, 0.0)),
                            covariance: ground_covariance(&belief.target_position_cov(&layout, j)),
                        }
                    }
                };
                slot.publish(&PoseWithCovarianceStamped { header: header(clock, "world"), pose: message })?;
            }
            // The scene: the bodies at the truth where the simulator published it (else at the
            // estimates), the estimates' 2σ ellipsoids, the targets.
            let estimated: Vec<Vector3<f64>> = (0..n).map(|i| layout.quad_position(&belief.mean, i)).collect();
            let covariances: Vec<Matrix3<f64>> = (0..n)
                .map(|i| {
                    let o = layout.quadrotor(i);
                    belief.cov.fixed_view::<3, 3>(o, o).into_owned()
                })
                .collect();
            let true_bodies: Option<Vec<Vector3<f64>>> =
                (0..n).map(|i| truth.get(&(Entity::Quadrotor(i), clock)).copied()).collect();
            let targets: Vec<_> = (0..m)
                .map(|j| {
                    (
                        truth.get(&(Entity::Target(j), clock)).map(|v| v.xy()),
                        layout.target_position(&belief.mean, j),
                        belief.target_position_cov(&layout, j),
                    )
                })
                .collect();
            let drawn = Scene {
                bodies: true_bodies.as_deref().unwrap_or(&estimated),
                estimates: &estimated,
                covariances: &covariances,
                targets: &targets,
            };
            scene.publish(&scene_markers(&drawn, sc, clock))?;
            let record = ReplayStep {
                step: k,
                time_s: (k + 1) as f64 * dt, // as `time_s` in a run's steps.csv
                controls: std::mem::take(&mut sent),
                planned: Vec::new(),
                quadrotor_estimates: (0..n).map(|i| layout.quad_position(&belief.mean, i)).collect(),
                quadrotor_truth: (0..n).map(|i| truth.remove(&(Entity::Quadrotor(i), clock))).collect(),
                target_estimates: (0..m).map(|j| layout.target_position(&belief.mean, j)).collect(),
                target_truth: (0..m).map(|j| truth.remove(&(Entity::Target(j), clock)).map(|v| v.xy())).collect(),
                target_traces: (0..m).map(|j| belief.target_trace(&layout, j, sc.planner.target_block)).collect(),
                measurements: ms.len(),
                target_measurements: ms.iter().filter(|x| matches!(x.pair.observed, Entity::Target(_))).count(),
            };
            truth.retain(|&(_, s), _| s > clock);
            on_step(&record);
            steps.push(record);
            flown_log.push(flown);
        }
        if planned < options.steps {
            let started = Instant::now();
            let plan = planner.plan(&PlanRequest { actuator: Some(&actuator), ..PlanRequest::new(&belief, planned) });
            let mut u = plan.first().to_vec();
            safety.filter_actuated(&belief, &actuator, &mut u);
            plan_times.push(started.elapsed().as_secs_f64());
            if !actuation.is_immediate() {
                actuation.step(&mut actuator, &u);
            }
            for (p, v) in commands.iter_mut().zip(&u) {
                p.publish(&Twist { linear: ros_vector(v), angular: RosVector3::default() })?;
            }
            sent = u;
            planned += 1;
        }
    }
    drop((subs, commands, estimates, scene));
    node.close()?;
    Ok(TrackerRun { replay: Replay { steps, unused_measurements: unused }, flown: flown_log, plan_times_s: plan_times })
}

/// One step of the simulator.
#[derive(Debug, Clone, PartialEq)]
pub struct SimulatorStep {
    /// The commands it received (or held, on a missed tick).
    pub commands: Vec<Vector3<f64>>,
    /// The velocities flown.
    pub flown: Vec<Vector3<f64>>,
    /// The true quadrotor positions at the step's end.
    pub quadrotors: Vec<Vector3<f64>>,
    /// The true target positions at the step's end.
    pub targets: Vec<nalgebra::Vector2<f64>>,
    /// Measurements published.
    pub measurements: usize,
    /// The tick was missed: a command had not arrived by it.
    pub missed: bool,
}

/// A finished simulator run.
#[derive(Debug, Clone)]
pub struct SimulatorRun {
    /// One per step.
    pub steps: Vec<SimulatorStep>,
    /// Steps at which some robot's command came late (real time only).
    pub missed_ticks: usize,
}

/// The simulator (`occtrack ros2 --sim`): the truth and the sensing of `occtrack run` for
/// `scenario` (its seed), executing the commands it receives on `/{ns}{i}/cmd_vel`.
///
/// # Errors
/// [`Ros2Error`]: the session, a command that does not decode, no command for
/// `options.timeout` (lock-step), the scenario's trajectory.
pub fn run_simulator(
    ros: &Ros2Options,
    scenario: &Scenario,
    options: &LiveOptions,
    mut on_step: impl FnMut(&SimulatorStep),
) -> Result<SimulatorRun, Ros2Error> {
    check_live(scenario, None)?;
    let sc = scenario;
    let (n, m, dt) = (sc.team.count, sc.target_count(), sc.world.dt);
    let node = Node::open(ros, "/", "occtrack_simulator")?;
    let (tx, rx) = mpsc::channel::<Result<(usize, Vector3<f64>), Ros2Error>>();
    let mut subs = Vec::new();
    for i in 0..n {
        let t = tx.clone();
        subs.push(node.subscribe::<Twist, _>(&command_topic(&options.namespace, i), move |c| {
            let _ = t.send(c.map(|c| (i, vector(&c.linear))));
        })?);
    }
    drop(tx);
    let mut clock: Publisher<Clock> = node.publisher("/clock")?;
    let mut velocity: Vec<Publisher<TwistStamped>> =
        (0..n).map(|i| node.publisher(&velocity_topic(&options.namespace, i))).collect::<Result<_, _>>()?;
    let pairs = all_pairs(sc.cameras.len(), n, m);
    let mut sees: HashMap<Pair, Publisher<PointStamped>> =
        pairs.iter().map(|&p| node.publisher(&measurement_topic(p, m)).map(|x| (p, x))).collect::<Result<_, _>>()?;
    let bodies: Vec<Entity> = (0..n).map(Entity::Quadrotor).chain((0..m).map(Entity::Target)).collect();
    let mut truths: Vec<Publisher<PoseStamped>> =
        bodies.iter().map(|&e| node.publisher(&body_topic(e, m, "truth"))).collect::<Result<_, _>>()?;

    let paths = TargetPath::all_for_scenario(sc).map_err(occtrack_sim::SimError::from)?;
    if let Some(p) = paths.iter().find(|p| p.positions.len() < options.steps + 1) {
        return Err(occtrack_sim::SimError::PathTooShort { have: p.positions.len(), need: options.steps + 1 }.into());
    }
    let initial = sc.team.initial_positions();
    let mut truth = Truth::with_paths(sc, &initial, &paths, sc.simulation.seed);
    let mut sensing = Sensing::new(sc, n, sc.simulation.seed);
    let layout = JointModel::new(sc, n).layout;
    let template = DVector::zeros(layout.dim());
    let actuation = Actuation::from_scenario(sc);
    let mut actuator = actuation.at_rest(n);
    let image = sc.sensor.model != SensorKind::Position;
    let period = options.rate_hz.map(|r| Duration::from_secs_f64(1.0 / r));

    let publish_clock =
        |clock: &mut Publisher<Clock>, k: usize| clock.publish(&Clock { clock: Time::from_nanoseconds(stamp(k, dt)) });
    // Until the tracker's first commands arrive, repeat t = 0 (it may start after us).
    let mut pending: Vec<Option<Vector3<f64>>> = vec![None; n];
    let mut held: Vec<Vector3<f64>> = vec![Vector3::zeros(); n];
    let started = Instant::now();
    publish_clock(&mut clock, 0)?;
    while pending.iter().any(Option::is_none) {
        match rx.recv_timeout(Duration::from_millis(100)) {
            Ok(c) => {
                let (i, v) = c?;
                pending[i] = Some(v);
            }
            Err(_) if started.elapsed() > options.timeout => {
                return Err(Ros2Error::Silent {
                    step: 0,
                    what: format!(
                        "the first commands on {} … (is `occtrack ros2` running? {})",
                        command_topic(&options.namespace, 0),
                        reach(&node, ros)
                    ),
                    waited_s: started.elapsed().as_secs_f64(),
                });
            }
            Err(_) => {
                if pending.iter().all(Option::is_none) {
                    publish_clock(&mut clock, 0)?;
                }
            }
        }
    }
    let t0 = Instant::now();
    let mut steps = Vec::with_capacity(options.steps);
    let mut missed_ticks = 0;
    let mut ms = Vec::new();
    let mut detections = Vec::new();
    for k in 0..options.steps {
        // Gather step k's commands: all of them (lock-step), or in real time the newest of each
        // robot that came by the next tick (a late one is superseded by a fresher one).
        let deadline = period.map(|p| t0 + p.mul_f64((k + 1) as f64));
        let waited = Instant::now();
        if let Some(d) = deadline {
            while let Some(wait) = d.checked_duration_since(Instant::now()) {
                match rx.recv_timeout(wait) {
                    Ok(c) => {
                        let (i, v) = c?;
                        pending[i] = Some(v);
                    }
                    Err(_) => break,
                }
            }
        } else {
            while pending.iter().any(Option::is_none) {
                match rx.recv_timeout(options.timeout.saturating_sub(waited.elapsed())) {
                    Ok(c) => {
                        let (i, v) = c?;
                        if pending[i].is_none() {
                            pending[i] = Some(v);
                        }
                    }
                    Err(_) => {
                        let missing: Vec<usize> = (0..n).filter(|&i| pending[i].is_none()).collect();
                        return Err(Ros2Error::Silent {
                            step: k,
                            what: format!("the commands of robots {missing:?} on /{}{{i}}/cmd_vel", options.namespace),
                            waited_s: waited.elapsed().as_secs_f64(),
                        });
                    }
                }
            }
        }
        let missed = pending.iter().any(Option::is_none);
        missed_ticks += usize::from(missed);
        let commands: Vec<Vector3<f64>> = pending.iter().zip(&held).map(|(p, h)| p.unwrap_or(*h)).collect();
        pending.iter_mut().for_each(|p| *p = None);
        held.clone_from(&commands);
        let flown = if actuation.is_immediate() { commands.clone() } else { actuation.step(&mut actuator, &commands) };
        truth.step(&flown);
        let (issued, end) = (stamp(k, dt), stamp(k + 1, dt));
        for (p, v) in velocity.iter_mut().zip(&flown) {
            p.publish(&TwistStamped {
                header: header(issued, "world"),
                twist: Twist { linear: ros_vector(v), angular: RosVector3::default() },
            })?;
        }
        let true_state = truth.state(&layout, &template);
        sensing.sense(&true_state, &truth.quadrotors, &mut ms, &mut detections);
        for meas in &ms {
            let observer = observer_name(meas.pair.observer);
            let (frame, z) = match (sc.sensor.model, meas.pair.observer) {
                (SensorKind::Position, Observer::Camera(_)) => ("world".to_owned(), meas.z),
                (SensorKind::Position, Observer::Quadrotor(_)) => (observer, meas.z),
                (SensorKind::Pixel, _) => (format!("{observer}/image"), Vector3::new(meas.z.x, meas.z.y, 0.0)),
                (SensorKind::PixelDepth, _) => (format!("{observer}/image"), meas.z),
            };
            debug_assert!(image || !frame.ends_with("/image"));
            let publisher = sees.get_mut(&meas.pair).expect("every pair has a publisher");
            publisher
                .publish(&PointStamped { header: header(end, &frame), point: Point { x: z.x, y: z.y, z: z.z } })?;
        }
        for (p, &e) in truths.iter_mut().zip(&bodies) {
            let at = match e {
                Entity::Quadrotor(i) => truth.quadrotors[i],
                Entity::Target(j) => {
                    let t = truth.target_at(j);
                    Vector3::new(t.x, t.y, 0.0)
                }
            };
            p.publish(&PoseStamped { header: header(end, "world"), pose: pose(&at) })?;
        }
        publish_clock(&mut clock, k + 1)?;
        let record = SimulatorStep {
            commands,
            flown,
            quadrotors: truth.quadrotors.clone(),
            targets: (0..m).map(|j| truth.target_at(j)).collect(),
            measurements: ms.len(),
            missed,
        };
        on_step(&record);
        steps.push(record);
    }
    drop((subs, clock, velocity, sees, truths));
    if ros.router {
        // The other nodes reach each other through this session: stay until every subscriber
        // of /clock (the tracker) has left, so that its last messages get through.
        let pattern = format!("@ros2_lv/{}/*/*/*/MS/*/*/*/%clock/**", ros.domain);
        let since = Instant::now();
        while since.elapsed() < options.timeout && node.graph_has(&pattern)? {
            std::thread::sleep(Duration::from_millis(50));
        }
    }
    node.close()?;
    Ok(SimulatorRun { steps, missed_ticks })
}
