//! [`Scenario::validate`]: every value checked, naming the field of the first bad one.

use super::*;

/// A camera clock's `rate_hz` and `latency_s` under `section` (MODEL.md §3.2).
fn check_clock(section: &str, rate: Option<f64>, latency: f64) -> Result<(), SettingsError> {
    use super::limits::{MAX_CAMERA_LATENCY_S, MAX_CAMERA_RATE_HZ};
    if let Some(r) = rate {
        check(
            &format!("{section}.rate_hz"),
            r,
            r > 0.0 && r <= MAX_CAMERA_RATE_HZ,
            &format!("must be a number of frames per second in (0, {MAX_CAMERA_RATE_HZ}]"),
        )?;
    }
    check(
        &format!("{section}.latency_s"),
        latency,
        (0.0..=MAX_CAMERA_LATENCY_S).contains(&latency),
        &format!("must be a number of seconds in [0, {MAX_CAMERA_LATENCY_S}]"),
    )
}

impl Scenario {
    /// Checks every value; the error names the first offending field.
    pub fn validate(&self) -> Result<(), SettingsError> {
        self.validate_targets()?;
        positive("world.dt", self.world.dt)?;
        self.validate_bounds()?;
        for (i, c) in self.cameras.iter().enumerate() {
            for (a, v) in c.position.iter().enumerate() {
                check(&format!("cameras[{i}].position[{a}]"), *v, true, "must be finite")?;
            }
            check_clock(&format!("cameras[{i}]"), c.rate_hz, c.latency_s)?;
        }
        check_clock("sensor", self.sensor.rate_hz, self.sensor.latency_s)?;
        if self.asynchronous() && !self.sensor.labelled {
            return Err(SettingsError::invalid(
                "sensor.labelled",
                "false",
                "cameras with their own rate_hz or latency_s fuse labelled measurements only (MODEL.md §3.2): set \
                 sensor.labelled = true, or leave rate_hz unset and latency_s = 0",
            ));
        }
        self.sensor.validate()?;
        self.quadrotor.validate()?;
        self.team.validate()?;
        self.target.validate()?;
        self.visibility.validate()?;
        self.planner.validate(self.team.count)?;
        self.baselines.validate(self.sensor.near)?;
        self.robust.validate()?;
        self.safety.validate()?;
        self.validate_workspace()?;
        self.simulation.validate(self.team.count)?;
        self.communication.validate(self.team.count)?;
        self.trajectory.validate()?;
        self.validate_derived()
    }

    /// `[[targets]]`: at most [`MAX_TARGETS`] entries, each valid as the `[target]` and
    /// `[trajectory]` of a one-target scenario (every check of this module, with the entry's
    /// field names: `targets[j].sigma_a`, `targets[j].trajectory.kind`); `[target]` itself has
    /// no `trajectory`.
    fn validate_targets(&self) -> Result<(), SettingsError> {
        if self.target.trajectory.is_some() {
            return Err(SettingsError::invalid(
                "target.trajectory",
                "a table",
                "is only for the entries of [[targets]]; one target's path is the [trajectory] section",
            ));
        }
        if self.targets.len() > MAX_TARGETS {
            return Err(SettingsError::invalid(
                "targets",
                self.targets.len(),
                format!("must have at most {MAX_TARGETS} entries"),
            ));
        }
        for (j, entry) in self.targets.iter().enumerate() {
            let mut one = self.clone();
            one.targets.clear();
            one.target = TargetSettings { trajectory: None, ..entry.clone() };
            if let Some(tr) = &entry.trajectory {
                one.trajectory = tr.clone();
            }
            one.validate().map_err(|e| match e {
                SettingsError::Invalid { field, value, reason } => {
                    let field = if let Some(rest) = field.strip_prefix("target.") {
                        format!("targets[{j}].{rest}")
                    } else if let (Some(rest), true) = (field.strip_prefix("trajectory."), entry.trajectory.is_some()) {
                        format!("targets[{j}].trajectory.{rest}")
                    } else {
                        field
                    };
                    SettingsError::Invalid { field, value, reason }
                }
                other => other,
            })?;
        }
        Ok(())
    }

    /// The workspace: finite bounds with room for a body, and every quadrotor starting inside
    /// it (it depends on the cameras, the team and the safety layer's clearance).
    fn validate_workspace(&self) -> Result<(), SettingsError> {
        let sf = &self.safety;
        let w = &self.workspace;
        check("workspace.floor", w.floor, true, "must be finite")?;
        if let Some(c) = w.ceiling {
            check("workspace.ceiling", c, true, "must be finite")?;
        }
        let ceiling = self.ceiling();
        if w.ceiling.is_none() && ceiling.is_finite() && ceiling - w.floor <= 2.0 * sf.clearance {
            let top = self.cameras.iter().position(|c| c.position[2] == ceiling).unwrap_or(0);
            return Err(SettingsError::invalid(
                format!("cameras[{top}].position[2]"),
                format!("{ceiling:?}"),
                format!(
                    "the workspace ceiling defaults to the highest camera, which must exceed workspace.floor = {:?} by \
                     more than 2 × safety.clearance (or set workspace.ceiling)",
                    w.floor
                ),
            ));
        }
        if !ceiling.is_finite() {
            return Err(SettingsError::invalid(
                "workspace.ceiling",
                "absent",
                "must be given when there is no fixed camera (it defaults to the highest camera)",
            ));
        }
        let room = 2.0 * sf.clearance;
        if ceiling - w.floor <= room {
            return Err(SettingsError::invalid(
                "workspace.ceiling",
                format!("{ceiling:?}"),
                format!("must exceed workspace.floor = {:?} by more than 2 × safety.clearance", w.floor),
            ));
        }
        for (field, range) in [("workspace.x", w.x), ("workspace.y", w.y)] {
            if !(range[0].is_finite() && range[1].is_finite() && range[1] - range[0] > room) {
                return Err(SettingsError::invalid(
                    field,
                    format!("{range:?}"),
                    "must be [min, max], finite, with max − min > 2 × safety.clearance",
                ));
            }
        }
        for (i, q) in self.team.initial_positions().iter().enumerate() {
            let inside = q.z >= w.floor
                && q.z <= ceiling
                && (w.x[0]..=w.x[1]).contains(&q.x)
                && (w.y[0]..=w.y[1]).contains(&q.y);
            if !inside {
                let field = if self.team.positions.is_some() {
                    format!("team.positions[{i}]")
                } else {
                    "team (altitude_low, altitude_high, altitude_single, radius)".to_owned()
                };
                return Err(SettingsError::invalid(
                    field,
                    format!("quadrotor {i} at [{:?}, {:?}, {:?}]", q.x, q.y, q.z),
                    format!(
                        "every quadrotor must start inside the workspace: workspace.x {:?}, workspace.y {:?}, z from \
                         workspace.floor = {:?} to the ceiling {ceiling:?} (workspace.ceiling, by default the highest of \
                         the cameras)",
                        w.x, w.y, w.floor
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Upper bounds of every count and magnitude, so that no value runs for ever, exhausts
    /// memory or overflows; each bound is far beyond any physically meaningful scenario.
    fn validate_bounds(&self) -> Result<(), SettingsError> {
        let counts = [
            ("baselines.random_samples", self.baselines.random_samples, MAX_SAMPLES),
            ("baselines.lattice_samples", self.baselines.lattice_samples, MAX_SAMPLES),
            ("baselines.lattice_directions", self.baselines.lattice_directions, MAX_LATTICE_DIRECTIONS),
            ("baselines.level_switch_steps", self.baselines.level_switch_steps, MAX_STEPS),
            ("planner.max_iterations", self.planner.max_iterations, MAX_ITERATIONS),
            ("robust.max_iterations", self.robust.max_iterations, MAX_ITERATIONS),
            ("planner.continuation_rounds", self.planner.continuation_rounds, MAX_CONTINUATION_ROUNDS),
            ("planner.threads", self.planner.threads, MAX_THREADS),
        ];
        for (field, v, max) in counts {
            if v > max {
                return Err(SettingsError::invalid(field, v, format!("must be at most {max}")));
            }
        }
        let at_most = |field: &str, v: f64, max: f64, what: &str| {
            check(field, v, v.abs() <= max, &format!("must be finite and at most {max:e} {what}"))
        };
        for (i, c) in self.cameras.iter().enumerate() {
            for (a, v) in c.position.iter().enumerate() {
                at_most(&format!("cameras[{i}].position[{a}]"), *v, MAX_COORDINATE, "m in magnitude")?;
            }
        }
        let t = &self.team;
        for (f, v) in [
            ("team.altitude_low", t.altitude_low),
            ("team.altitude_high", t.altitude_high),
            ("team.altitude_single", t.altitude_single),
            ("team.radius", t.radius),
            ("workspace.floor", self.workspace.floor),
            ("workspace.ceiling", self.workspace.ceiling.unwrap_or(0.0)),
            ("workspace.x[0]", self.workspace.x[0]),
            ("workspace.x[1]", self.workspace.x[1]),
            ("workspace.y[0]", self.workspace.y[0]),
            ("workspace.y[1]", self.workspace.y[1]),
            ("sensor.near", self.sensor.near),
            ("sensor.far", self.sensor.far),
            ("quadrotor.body_height", self.quadrotor.body_height),
            ("planner.reference_distance", self.planner.reference_distance),
            ("safety.clearance", self.safety.clearance),
            ("simulation.lost_error", self.simulation.lost_error),
            ("trajectory.figure_eight_radius", self.trajectory.figure_eight_radius),
            ("trajectory.spiral_radius", self.trajectory.spiral_radius),
            ("trajectory.random_walk_step", self.trajectory.random_walk_step),
            ("trajectory.random_walk_bound", self.trajectory.random_walk_bound.unwrap_or(0.0)),
        ] {
            at_most(f, v, MAX_COORDINATE, "m in magnitude")?;
        }
        if let Some(p) = &t.positions {
            for (i, v) in p.iter().enumerate() {
                for (a, x) in v.iter().enumerate() {
                    at_most(&format!("team.positions[{i}][{a}]"), *x, MAX_COORDINATE, "m in magnitude")?;
                }
            }
        }
        for (f, v) in [
            ("quadrotor.u_max", self.quadrotor.u_max),
            ("trajectory.speed", self.trajectory.speed),
            ("quadrotor.sigma_v", self.quadrotor.sigma_v),
            ("target.velocity_std", self.target.velocity_std),
        ] {
            at_most(f, v, MAX_SPEED, "m/s")?;
        }
        at_most("world.dt", self.world.dt, MAX_DT, "s")?;
        at_most("quadrotor.tau_s", self.quadrotor.tau_s, 1e3, "s")?;
        at_most("quadrotor.a_max", self.quadrotor.a_max, 1e4, "m/s²")?;
        at_most("simulation.lost_unseen_s", self.simulation.lost_unseen_s, MAX_DT * MAX_STEPS as f64, "s")?;
        at_most("trajectory.spiral_turns", self.trajectory.spiral_turns, 1e6, "turns")?;
        at_most("visibility.slope", self.visibility.slope, MAX_SLOPE, "per metre")?;
        let top_slope = self.visibility.slope
            * self.planner.continuation_factor.powi(self.planner.continuation_rounds.min(i32::MAX as usize) as i32);
        if !(0.0..=MAX_SLOPE).contains(&top_slope) {
            return Err(SettingsError::invalid(
                "planner.continuation_factor",
                format!("{:?}", self.planner.continuation_factor),
                format!(
                    "visibility.slope × continuation_factor^continuation_rounds = {top_slope:e} must be at most \
                     {MAX_SLOPE:e} per metre"
                ),
            ));
        }
        at_most("planner.time_limit_ms", self.planner.time_limit_ms, MAX_TIME_LIMIT_MS, "ms (a day)")?;
        at_most("safety.confidence", self.safety.confidence, 100.0, "standard deviations")?;
        Ok(())
    }

    /// Checks of what the values imply together, before any step is run: the filter's first
    /// update and the planner's cost must be computable in double precision (docs/MODEL.md
    /// §12). Each error names the settings of the offending quantity.
    fn validate_derived(&self) -> Result<(), SettingsError> {
        let s = &self.sensor;
        let dt = self.world.dt;
        // A command acts `latency_steps` after it is sent: the planner's horizon must reach past
        // it, or nothing the planner chooses moves a quadrotor within the horizon.
        if self.quadrotor.latency_steps >= self.planner.horizon {
            return Err(SettingsError::invalid(
                "quadrotor.latency_steps",
                self.quadrotor.latency_steps,
                format!(
                    "must be less than planner.horizon = {} (a command acts that many steps after it is sent)",
                    self.planner.horizon
                ),
            ));
        }
        // One step of motion must fit inside the workspace, or the discrete-time model cannot
        // keep a quadrotor in it whatever the control.
        let w = &self.workspace;
        let extent = (w.x[1] - w.x[0]).min(w.y[1] - w.y[0]).min(self.ceiling() - w.floor);
        let step = self.quadrotor.u_max * dt;
        if step > extent {
            return Err(SettingsError::invalid(
                "world.dt",
                format!("{dt:?}"),
                format!(
                    "one step at quadrotor.u_max moves {step:.3e} m, more than the workspace's smallest extent \
                     {extent:.3e} m; lower world.dt or quadrotor.u_max"
                ),
            ));
        }
        // Measurement variances: σ₀² at distance 0, σ₀²(1 + k² r⁴) at the longest range r of
        // the field of view (the far plane's corner).
        let half = |deg: f64| (deg.to_radians() / 2.0).tan();
        let range = s.far * (1.0 + half(s.fov_x_deg).powi(2) + half(s.fov_y_deg).powi(2)).sqrt();
        let r_min = s.sigma0 * s.sigma0;
        let r_max = r_min * (1.0 + s.noise_k * s.noise_k * range.powi(4));
        if !r_min.is_finite() {
            return Err(SettingsError::invalid(
                "sensor.sigma0",
                format!("{:?}", s.sigma0),
                "its square, the measurement variance, overflows double precision",
            ));
        }
        if r_min < f64::MIN_POSITIVE {
            return Err(SettingsError::invalid(
                "sensor.sigma0",
                format!("{:?}", s.sigma0),
                "its square, the smallest measurement variance, underflows to 0 in double precision",
            ));
        }
        if !r_max.is_finite() {
            return Err(SettingsError::invalid(
                "sensor.noise_k",
                format!("{:?}", s.noise_k),
                format!(
                    "the measurement variance σ₀²(1 + k² r⁴) at the far corner of the view (r = {range:.3e} m) \
                     overflows; lower sensor.noise_k or sensor.sigma0"
                ),
            ));
        }
        // The filter's update subtracts quantities of the size of the prior variance to get
        // ones of the size of the measurement variance; beyond a ratio of 1e16 double precision
        // keeps no correct digit and the covariance loses positive definiteness at step 0.
        let t = &self.target;
        let priors = [
            ("team.position_std", self.team.position_std, "team.position_std²", self.team.position_std.powi(2)),
            ("target.position_std", t.position_std, "target.position_std²", t.position_std.powi(2)),
            ("target.velocity_std", t.velocity_std, "target.velocity_std²", t.velocity_std.powi(2)),
            (
                "quadrotor.sigma_v",
                self.quadrotor.sigma_v,
                "(quadrotor.sigma_v · world.dt)²",
                (self.quadrotor.sigma_v * dt).powi(2),
            ),
            ("target.sigma_a", t.sigma_a, "(target.sigma_a · world.dt)²", (t.sigma_a * dt).powi(2)),
            ("target.sigma_a", t.sigma_a, "(target.sigma_a · world.dt² / 2)²", (t.sigma_a * dt * dt / 2.0).powi(2)),
        ];
        for (field, value, what, v) in priors {
            let ratio = v / r_min;
            if !(0.0..=MAX_VARIANCE_RATIO).contains(&ratio) {
                return Err(SettingsError::invalid(
                    field,
                    format!("{value:?}"),
                    format!(
                        "{what} = {v:.3e} is {ratio:.1e} times the smallest measurement variance sensor.sigma0² = \
                         {r_min:.3e}; above {MAX_VARIANCE_RATIO:e} the filter's update keeps no correct digit in \
                         double precision"
                    ),
                ));
            }
        }
        // The cost's terms must stay far from overflow: the optimizer's quadratic model
        // squares gradients of their size.
        let reference = crate::estimation::reference::reference_target_trace(self);
        let p = &self.planner;
        let (trace_unit, unit_name) = match p.trace_scaling {
            TraceScaling::Reference => (p.reference_trace, "planner.reference_trace"),
            TraceScaling::Raw => (
                reference.max(2.0 * (t.position_std.powi(2) + t.velocity_std.powi(2))),
                "the raw target trace (from target.position_std, target.velocity_std)",
            ),
        };
        let r = &self.robust;
        let u2 = self.quadrotor.u_max.powi(2);
        for (field, value, v, what) in [
            ("planner.alpha", p.alpha, p.alpha * trace_unit, format!("planner.alpha × {unit_name}")),
            ("planner.beta", p.beta, p.beta * p.d_max.max(1.0).powi(2), "planner.beta × max(1, planner.d_max)²".into()),
            ("planner.gamma", p.gamma, p.gamma * u2, "planner.gamma × quadrotor.u_max²".into()),
            (
                "robust.coverage_weight",
                r.coverage_weight,
                r.coverage_weight * p.alpha * p.reference_trace,
                "robust.coverage_weight × planner.alpha × planner.reference_trace".into(),
            ),
            (
                "robust.reach_weight",
                r.reach_weight,
                r.reach_weight
                    * p.alpha
                    * p.reference_trace
                    * ((self.workspace.x[1] - self.workspace.x[0]).powi(2)
                        + (self.workspace.y[1] - self.workspace.y[0]).powi(2)),
                "robust.reach_weight × planner.alpha × planner.reference_trace × the workspace diagonal²".into(),
            ),
            (
                "robust.localization_weight",
                r.localization_weight,
                r.localization_weight * p.alpha * trace_unit,
                format!("robust.localization_weight × planner.alpha × {unit_name}"),
            ),
            (
                "robust.effort_scale",
                r.effort_scale,
                r.effort_scale * p.gamma * u2,
                "robust.effort_scale × planner.gamma × quadrotor.u_max²".into(),
            ),
        ] {
            if !(0.0..=MAX_COST_TERM).contains(&v) {
                return Err(SettingsError::invalid(
                    field,
                    format!("{value:?}"),
                    format!(
                        "the cost term's scale {what} = {v:.3e} exceeds {MAX_COST_TERM:e}; the optimizer's \
                         quadratic model squares gradients of that size and overflows"
                    ),
                ));
            }
        }
        if !(reference.is_finite() && reference > 0.0) {
            return Err(SettingsError::invalid(
                "planner.reference_distance",
                format!("{:?}", p.reference_distance),
                format!("the reference trace tr_ref it implies is {reference:e}, not a positive finite number"),
            ));
        }
        Ok(())
    }
}

pub(super) fn check(field: &str, v: f64, ok: bool, reason: &str) -> Result<(), SettingsError> {
    // `{:?}` prints 1e200 as "1e200", not as 201 digits.
    if v.is_finite() && ok { Ok(()) } else { Err(SettingsError::invalid(field, format!("{v:?}"), reason)) }
}

/// `v` must be finite and > 0.
pub(super) fn positive(field: &str, v: f64) -> Result<(), SettingsError> {
    check(field, v, v > 0.0, "must be a finite number > 0")
}

/// `v` must be finite and >= 0.
pub(super) fn nonnegative(field: &str, v: f64) -> Result<(), SettingsError> {
    check(field, v, v >= 0.0, "must be a finite number >= 0")
}
