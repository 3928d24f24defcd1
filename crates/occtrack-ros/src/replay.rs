//! The joint EKF run offline on a bag's commands and measurements (`occtrack replay --bag`;
//! docs/MODEL.md §18.1).
//!
//! The scenario (`--config`) gives the model, the cameras' positions and the initial belief,
//! as `occtrack run` starts it (the team's layout, the target's start and velocity on its
//! trajectory). Step k is quadrotor 0's k-th command: every quadrotor's k-th command (all with
//! that stamp) is the filter's prediction input, and the measurements stamped after it and no
//! later than the next command (for the last step: one Δt after it) are fused in the order the
//! bag holds them, as the labelled filter fuses a step's measurements. A fixed camera's point
//! gets the camera's position added back (§18's frames); pixel points are (u, v[, depth]).
//! Where the bag has truth (`…/truth` at the step's end), the step's errors are computed.

use nalgebra::{Vector2, Vector3};
use occtrack_core::Scenario;
use occtrack_core::error::EstimationError;
use occtrack_core::estimation::{Belief, JointEkf, Measurement};
use occtrack_core::model::{Entity, JointModel, Observer};
use occtrack_core::settings::SensorKind;
use occtrack_planning::{PlanRequest, Planner, SafetyFilter};
use occtrack_sim::TargetPath;

use occtrack_experiments::format::exact;

use crate::reader::{BagContents, Stamped};

/// A bag that cannot be replayed under a scenario.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// A topic the replay needs is not in the bag.
    #[error("the bag has no {0} (the replay needs every quadrotor's commands)")]
    MissingTopic(String),
    /// The bag's team or targets do not match the scenario.
    #[error("{0}")]
    Mismatch(String),
    /// A quadrotor's commands are not on quadrotor 0's stamps.
    #[error("{topic}: command {index} is stamped {stamp} ns, quadrotor 0's {expected} ns")]
    CommandStamp {
        /// The topic.
        topic: String,
        /// The command's index.
        index: usize,
        /// Its stamp.
        stamp: u64,
        /// Quadrotor 0's stamp of that command.
        expected: u64,
    },
    /// Commands not Δt apart.
    #[error(
        "/occtrack/quadrotor0/cmd_vel: command {index} follows the one before it by {gap_ns} ns, and the scenario's \
         world.dt is {dt} s (give the flight's scenario)"
    )]
    TimeStep {
        /// The command's index.
        index: usize,
        /// Its distance from the one before, ns.
        gap_ns: u64,
        /// The scenario's Δt, s.
        dt: f64,
    },
    /// The scenario's trajectory cannot give the initial belief.
    #[error("the scenario's trajectory: {0}")]
    Trajectory(String),
    /// The filter failed.
    #[error("the filter failed at step {step}")]
    Filter {
        /// The step.
        step: usize,
        /// The filter's error.
        source: EstimationError,
    },
}

/// One replayed step (at the end of step k).
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayStep {
    /// Step index k.
    pub step: usize,
    /// The stamp of the step's end, seconds.
    pub time_s: f64,
    /// The commands executed (the prediction's input).
    pub controls: Vec<Vector3<f64>>,
    /// What the replay's planner would have commanded at the step's start (after the safety
    /// layer); empty without a planner.
    pub planned: Vec<Vector3<f64>>,
    /// The quadrotors' estimated positions after the step's update.
    pub quadrotor_estimates: Vec<Vector3<f64>>,
    /// Their true positions, where the bag has them at the step's end.
    pub quadrotor_truth: Vec<Option<Vector3<f64>>>,
    /// The targets' estimated positions.
    pub target_estimates: Vec<Vector2<f64>>,
    /// Their true positions, where the bag has them.
    pub target_truth: Vec<Option<Vector2<f64>>>,
    /// Each target's covariance trace (the planner's block setting).
    pub target_traces: Vec<f64>,
    /// Measurements fused.
    pub measurements: usize,
    /// Measurements of targets fused.
    pub target_measurements: usize,
}

/// A replayed bag.
#[derive(Debug, Clone, PartialEq)]
pub struct Replay {
    /// One per command of quadrotor 0.
    pub steps: Vec<ReplayStep>,
    /// Measurements outside every step (stamped at or before the first command, or after the
    /// last step's end): not fused.
    pub unused_measurements: usize,
}

/// The filter `occtrack run` starts with (MODEL.md §8–9): the belief at the team's layout, each
/// target at its trajectory's start with its initial velocity, and the joint EKF of the
/// scenario's team.
pub(crate) fn initial_filter(scenario: &Scenario) -> Result<(Belief, JointEkf), occtrack_sim::TrajectoryError> {
    let paths = TargetPath::all_for_scenario(scenario)?;
    let initial = scenario.team.initial_positions();
    let starts: Vec<_> = paths.iter().map(|p| (p.positions[0], p.initial_velocity())).collect();
    let belief = Belief::initial_targets(scenario, &initial, &starts);
    Ok((belief, JointEkf::new(JointModel::new(scenario, scenario.team.count))))
}

/// The value of `list` (ordered by stamp) stamped `stamp` to the nanosecond (±1 ns: a tool
/// may round k·Δt the other way): a bag's truth at a step's end.
fn at(list: Option<&Vec<Stamped>>, stamp: u64) -> Option<Vector3<f64>> {
    let list = list?;
    let k = list.partition_point(|(s, _)| *s + 1 < stamp);
    list.get(k).filter(|(s, _)| s.abs_diff(stamp) <= 1).map(|(_, v)| *v)
}

/// Replays `bag` under `scenario`; with a `planner`, also what it (and the safety layer, when
/// `safety.enabled`) would have commanded at each step, planned on the belief of the step's
/// start as in a run ([`ReplayStep::planned`]).
///
/// # Errors
/// [`ReplayError`] for a bag without a quadrotor's commands, a team or camera the scenario does
/// not have, commands off quadrotor 0's stamps, or a filter failure.
pub fn replay(
    scenario: &Scenario,
    bag: &BagContents,
    mut planner: Option<&mut dyn Planner>,
) -> Result<Replay, ReplayError> {
    let n = scenario.team.count;
    let m = scenario.target_count();
    if bag.commands.len() > n {
        return Err(ReplayError::Mismatch(format!(
            "the bag commands {} quadrotors and the scenario has {n} (team.count)",
            bag.commands.len()
        )));
    }
    for i in 0..n {
        if bag.commands.get(i).is_none_or(Vec::is_empty) {
            return Err(ReplayError::MissingTopic(format!("/occtrack/quadrotor{i}/cmd_vel")));
        }
    }
    let reference: Vec<u64> = bag.commands[0].iter().map(|c| c.0).collect();
    for (i, list) in bag.commands.iter().enumerate().skip(1) {
        let topic = format!("/occtrack/quadrotor{i}/cmd_vel");
        if list.len() != reference.len() {
            return Err(ReplayError::Mismatch(format!(
                "{topic} has {} commands, quadrotor 0 has {}",
                list.len(),
                reference.len()
            )));
        }
        for (index, (&(stamp, _), &expected)) in list.iter().zip(&reference).enumerate() {
            if stamp != expected {
                return Err(ReplayError::CommandStamp { topic, index, stamp, expected });
            }
        }
    }
    // Commands Δt apart (±1 ns: k·Δt rounded to the nanosecond), or the prediction would use
    // another time step than the flight's.
    let dt_ns = (scenario.world.dt * 1e9).round() as u64;
    if let Some(k) = reference.windows(2).position(|w| (w[1] - w[0]).abs_diff(dt_ns) > 1) {
        return Err(ReplayError::TimeStep {
            index: k + 1,
            gap_ns: reference[k + 1] - reference[k],
            dt: scenario.world.dt,
        });
    }
    for meas in &bag.measurements {
        let bad = match (meas.pair.observer, meas.pair.observed) {
            (Observer::Camera(c), _) if c >= scenario.cameras.len() => Some(format!("camera{c}")),
            (Observer::Quadrotor(i), _) if i >= n => Some(format!("quadrotor{i}")),
            (_, Entity::Quadrotor(i)) if i >= n => Some(format!("quadrotor{i}")),
            (_, Entity::Target(j)) if j >= m => Some(format!("target{j}")),
            _ => None,
        };
        if let Some(name) = bad {
            return Err(ReplayError::Mismatch(format!(
                "the bag has measurements of or by {name}, which the scenario does not have ({n} quadrotors, {} \
                 cameras, {m} targets)",
                scenario.cameras.len()
            )));
        }
    }

    let (mut belief, mut ekf) = initial_filter(scenario).map_err(|e| ReplayError::Trajectory(e.to_string()))?;
    let layout = ekf.model().layout.clone();
    let image = scenario.sensor.model != SensorKind::Position;

    let mut safety = SafetyFilter::new(scenario, n);
    let actuation = occtrack_core::model::Actuation::from_scenario(scenario);
    let mut actuator = actuation.at_rest(n);
    if let Some(p) = planner.as_deref_mut() {
        p.reset();
    }
    safety.reset();
    let mut steps = Vec::with_capacity(reference.len());
    let mut ms = Vec::new();
    let mut used = 0;
    let mut next = 0;
    // Measurements at or before the first command belong to no step.
    let mut order: Vec<usize> = (0..bag.measurements.len()).collect();
    order.sort_by_key(|&k| bag.measurements[k].stamp); // stable: file order within a stamp
    while next < order.len() && bag.measurements[order[next]].stamp <= reference[0] {
        next += 1;
    }
    for (k, &issued) in reference.iter().enumerate() {
        // The step ends at the next command (the last one Δt after its own), with 1 ns of slack
        // for a writer that rounds k·Δt the other way.
        let end = reference.get(k + 1).copied().unwrap_or(issued + dt_ns) + 1;
        let controls: Vec<Vector3<f64>> = bag.commands.iter().map(|c| c[k].1).collect();
        let planned = match planner.as_deref_mut() {
            Some(p) => {
                let request = PlanRequest { actuator: Some(&actuator), ..PlanRequest::new(&belief, k) };
                let mut u = p.plan(&request).first().to_vec();
                safety.filter_actuated(&belief, &actuator, &mut u);
                u
            }
            None => Vec::new(),
        };
        // The velocities the commands made the quadrotors fly (MODEL.md §2.1).
        let flown = if actuation.is_immediate() { controls.clone() } else { actuation.step(&mut actuator, &controls) };
        ekf.predict(&mut belief, &flown).map_err(|source| ReplayError::Filter { step: k, source })?;
        ms.clear();
        while next < order.len() && bag.measurements[order[next]].stamp <= end {
            let meas = &bag.measurements[order[next]];
            let z = match meas.pair.observer {
                Observer::Camera(c) if !image => meas.point + Vector3::from(scenario.cameras[c].position),
                _ => meas.point,
            };
            ms.push(Measurement { pair: meas.pair, z });
            next += 1;
        }
        used += ms.len();
        ekf.update_all(&mut belief, &ms).map_err(|source| ReplayError::Filter { step: k, source })?;
        let end_stamp = reference.get(k + 1).copied().unwrap_or(issued + dt_ns);
        steps.push(ReplayStep {
            step: k,
            time_s: end_stamp as f64 * 1e-9,
            quadrotor_estimates: (0..n).map(|i| layout.quad_position(&belief.mean, i)).collect(),
            quadrotor_truth: (0..n).map(|i| at(bag.quadrotor_truth.get(i), end_stamp)).collect(),
            target_estimates: (0..m).map(|j| layout.target_position(&belief.mean, j)).collect(),
            target_truth: (0..m).map(|j| at(bag.target_truth.get(j), end_stamp).map(|v| v.xy())).collect(),
            target_traces: (0..m).map(|j| belief.target_trace(&layout, j, scenario.planner.target_block)).collect(),
            measurements: ms.len(),
            target_measurements: ms.iter().filter(|x| matches!(x.pair.observed, Entity::Target(_))).count(),
            controls,
            planned,
        });
    }
    Ok(Replay { steps, unused_measurements: bag.measurements.len() - used })
}

impl Replay {
    /// `steps.csv` of the replay: `occtrack run`'s columns where the replay has them (step,
    /// time, the target's truth and estimate, error, trace, measurement counts, each quadrotor's
    /// truth, estimate and command; with several targets `target{j}_…` as in a run), a cell
    /// left empty where the bag has no truth; with a planner, `q{i}_plan_{x,y,z}_mps` after each
    /// quadrotor's command.
    pub fn steps_csv(&self) -> String {
        let (n, m) = self.steps.first().map_or((0, 0), |s| (s.controls.len(), s.target_estimates.len()));
        let planned = self.steps.first().is_some_and(|s| !s.planned.is_empty());
        let mut head: Vec<String> = vec!["step".into(), "time_s".into()];
        if m == 1 {
            head.extend(
                ["target_x_m", "target_y_m", "estimate_x_m", "estimate_y_m", "error_m", "target_trace"]
                    .map(String::from),
            );
        } else {
            for j in 0..m {
                for c in ["x_m", "y_m", "est_x_m", "est_y_m", "error_m", "trace"] {
                    head.push(format!("target{j}_{c}"));
                }
            }
        }
        head.extend(["measurements", "target_measurements"].map(String::from));
        for i in 0..n {
            for kind in ["true", "est"] {
                for a in ["x", "y", "z"] {
                    head.push(format!("q{i}_{kind}_{a}_m"));
                }
            }
            for a in ["x", "y", "z"] {
                head.push(format!("q{i}_u_{a}_mps"));
            }
            if planned {
                for a in ["x", "y", "z"] {
                    head.push(format!("q{i}_plan_{a}_mps"));
                }
            }
        }
        let mut out = head.join(",") + "\n";
        let num = |v: f64| exact(v);
        let opt = |v: Option<f64>| v.map_or_else(String::new, exact);
        for s in &self.steps {
            let mut row = vec![s.step.to_string(), num(s.time_s)];
            for j in 0..m {
                let (t, e) = (s.target_truth[j], s.target_estimates[j]);
                row.extend([opt(t.map(|t| t.x)), opt(t.map(|t| t.y)), num(e.x), num(e.y)]);
                row.push(opt(t.map(|t| (e - t).norm())));
                row.push(num(s.target_traces[j]));
            }
            row.extend([s.measurements.to_string(), s.target_measurements.to_string()]);
            for i in 0..n {
                let t = s.quadrotor_truth[i];
                row.extend((0..3).map(|a| opt(t.map(|t| t[a]))));
                row.extend((0..3).map(|a| num(s.quadrotor_estimates[i][a])));
                row.extend((0..3).map(|a| num(s.controls[i][a])));
                if planned {
                    row.extend((0..3).map(|a| num(s.planned[i][a])));
                }
            }
            out += &row.join(",");
            out.push('\n');
        }
        out
    }

    /// The errors of the targets' estimates over the steps where the bag has their truth:
    /// (mean, max, root mean square, steps with truth), `None` without any truth.
    pub fn errors(&self) -> Option<(f64, f64, f64, usize)> {
        let errors: Vec<f64> = self
            .steps
            .iter()
            .flat_map(|s| s.target_truth.iter().zip(&s.target_estimates).filter_map(|(t, e)| t.map(|t| (e - t).norm())))
            .collect();
        if errors.is_empty() {
            return None;
        }
        let k = errors.len() as f64;
        let mean = errors.iter().sum::<f64>() / k;
        let max = errors.iter().copied().fold(0.0, f64::max);
        let rms = (errors.iter().map(|e| e * e).sum::<f64>() / k).sqrt();
        Some((mean, max, rms, errors.len()))
    }
}
