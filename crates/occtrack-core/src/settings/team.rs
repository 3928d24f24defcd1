//! The team's sections: `[quadrotor]` (body, control bound, motion noise) and `[team]` (size
//! and initial configuration).

use serde::{Deserialize, Serialize};

use super::validate::{check, nonnegative, positive};
use super::{MAX_BODY_EXTENT, MAX_BODY_VERTICES, MAX_COORDINATE, MAX_LATENCY_STEPS, MAX_QUADROTORS};
use crate::error::SettingsError;

use super::exact;

/// `[quadrotor]`: body, control bound and motion noise of every quadrotor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct QuadrotorSettings {
    /// Vertices of the horizontal, convex body polygon relative to the quadrotor centre, metres.
    /// Any orientation is accepted; it is stored counter-clockwise. Default: a 0.3 m square.
    #[serde(deserialize_with = "exact::arrays")]
    pub body: Vec<[f64; 2]>,
    /// Thickness of the body, metres: two bodies collide when their polygons overlap and their
    /// altitudes differ by less than this (used for the collision count only).
    pub body_height: f64,
    /// Velocity bound u_max: every control component lies in [-u_max, u_max], m/s.
    pub u_max: f64,
    /// Motion noise standard deviation σ_v, m/s (truth and filter: q ~ N(0, (σ_v Δt)² I₃)).
    pub sigma_v: f64,
    /// How the velocity follows the command (MODEL.md §2.1): `velocity` (the paper's: at once)
    /// or `first-order` (with time constant `tau_s` and acceleration bound `a_max`, as a
    /// Crazyflie's velocity controller).
    pub dynamics: QuadrotorDynamics,
    /// Time constant τ of the first-order response, s (`dynamics = "first-order"`).
    pub tau_s: f64,
    /// Bound on the acceleration of the first-order response, m/s² (`dynamics =
    /// "first-order"`).
    pub a_max: f64,
    /// Steps between a command being sent and executed (either dynamics): the command chosen
    /// at step k moves the quadrotor during step k + `latency_steps`.
    pub latency_steps: usize,
}

/// `quadrotor.dynamics`: how a quadrotor's velocity follows its command (MODEL.md §2.1).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "kebab-case")]
pub enum QuadrotorDynamics {
    /// The velocity is the command, at once (the paper's).
    #[default]
    Velocity,
    /// The velocity approaches the command with time constant `tau_s`, its change bounded by
    /// `a_max`.
    FirstOrder,
}

impl QuadrotorDynamics {
    /// The word of the settings file.
    pub fn name(self) -> &'static str {
        match self {
            Self::Velocity => "velocity",
            Self::FirstOrder => "first-order",
        }
    }
}

impl Default for QuadrotorSettings {
    fn default() -> Self {
        let h = 0.15;
        Self {
            body: vec![[-h, -h], [h, -h], [h, h], [-h, h]],
            body_height: 0.05,
            u_max: 1.0,
            sigma_v: 0.1,
            dynamics: QuadrotorDynamics::Velocity,
            tau_s: 0.3,
            a_max: 2.0,
            latency_steps: 0,
        }
    }
}

/// `[team]`: team size and initial configuration (MODEL.md §9).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct TeamSettings {
    /// Number of quadrotors n.
    pub count: usize,
    /// Altitude of quadrotor 0, metres.
    pub altitude_low: f64,
    /// Altitude of quadrotor n−1, metres (the others are spaced evenly in between).
    pub altitude_high: f64,
    /// Altitude of a single quadrotor (n = 1), metres.
    pub altitude_single: f64,
    /// Radius of the circle around the z axis on which the team starts, metres.
    pub radius: f64,
    /// Initial position uncertainty of every quadrotor, standard deviation per axis, metres.
    pub position_std: f64,
    /// Teams of this many quadrotors or more start in layers instead (MODEL.md §9): the
    /// spiral's vertical spacing 2 m/(n − 1) falls below the body height from n ≈ 40 and its
    /// 0.3 m circle overlaps the bodies horizontally from n = 7.
    pub layered_from: usize,
    /// Horizontal distance between neighbours on a layer's ring, metres.
    pub layer_spacing: f64,
    /// Explicit initial positions (overrides the layout above; length must equal `count`).
    #[serde(deserialize_with = "exact::optional_arrays")]
    pub positions: Option<Vec<[f64; 3]>>,
}

impl Default for TeamSettings {
    fn default() -> Self {
        Self {
            count: 3,
            altitude_low: 1.0,
            altitude_high: 3.0,
            altitude_single: 3.0,
            radius: 0.3,
            position_std: 0.01,
            layered_from: 10,
            layer_spacing: 0.7,
            positions: None,
        }
    }
}

impl TeamSettings {
    /// Initial positions of the team: the explicit list if given, else MODEL.md §9's layout
    /// (altitude `low + (high − low)·i/(n−1)`, angle 2πi/n on a circle of `radius`).
    pub fn initial_positions(&self) -> Vec<nalgebra::Vector3<f64>> {
        if let Some(p) = &self.positions {
            return p.iter().map(|v| nalgebra::Vector3::from(*v)).collect();
        }
        let n = self.count;
        if n >= self.layered_from.max(2) {
            return self.layered_positions();
        }
        (0..n)
            .map(|i| {
                let z = if n == 1 {
                    self.altitude_single
                } else {
                    self.altitude_low + (self.altitude_high - self.altitude_low) * i as f64 / (n - 1) as f64
                };
                let a = 2.0 * std::f64::consts::PI * i as f64 / n as f64;
                nalgebra::Vector3::new(self.radius * a.cos(), self.radius * a.sin(), z)
            })
            .collect()
    }

    /// MODEL.md §9's layers: L = ⌈n/10⌉ altitudes evenly from `altitude_low` to
    /// `altitude_high` (the middle for L = 1), ⌈n/L⌉ quadrotors per layer on a ring around
    /// the z axis whose neighbours are `layer_spacing` apart (radius at least `radius`), every
    /// other layer turned by half a spacing.
    pub fn layered_positions(&self) -> Vec<nalgebra::Vector3<f64>> {
        use std::f64::consts::PI;
        let n = self.count;
        let layers = n.div_ceil(10).max(1);
        let per = n.div_ceil(layers);
        (0..n)
            .map(|i| {
                let (layer, k) = (i / per, i % per);
                let on_layer = if layer + 1 == layers { n - layer * per } else { per };
                let z = if layers == 1 {
                    0.5 * (self.altitude_low + self.altitude_high)
                } else {
                    self.altitude_low + (self.altitude_high - self.altitude_low) * layer as f64 / (layers - 1) as f64
                };
                let ring = if on_layer < 2 { 0.0 } else { self.layer_spacing / (2.0 * (PI / on_layer as f64).sin()) };
                let r = ring.max(self.radius);
                let a = 2.0 * PI * (k as f64 + 0.5 * (layer % 2) as f64) / on_layer as f64;
                nalgebra::Vector3::new(r * a.cos(), r * a.sin(), z)
            })
            .collect()
    }
}

impl QuadrotorSettings {
    /// Checks the body (a convex polygon of bounded extent), the control bound and the motion noise.
    pub(super) fn validate(&self) -> Result<(), SettingsError> {
        let q = self;
        if q.body.len() > MAX_BODY_VERTICES {
            return Err(SettingsError::invalid(
                "quadrotor.body",
                format!("{} vertices", q.body.len()),
                format!("must have at most {MAX_BODY_VERTICES} vertices"),
            ));
        }
        for (i, v) in q.body.iter().enumerate() {
            for (a, x) in v.iter().enumerate() {
                check(
                    &format!("quadrotor.body[{i}][{a}]"),
                    *x,
                    x.abs() <= MAX_BODY_EXTENT,
                    &format!("must be finite and within ±{MAX_BODY_EXTENT} m of the centre"),
                )?;
            }
        }
        crate::geometry::ConvexPolygon::new(q.body.iter().map(|v| nalgebra::Vector2::new(v[0], v[1])).collect())
            .map_err(|reason| SettingsError::invalid("quadrotor.body", format!("{:?}", q.body), reason))?;
        nonnegative("quadrotor.body_height", q.body_height)?;
        positive("quadrotor.u_max", q.u_max)?;
        nonnegative("quadrotor.sigma_v", q.sigma_v)?;
        positive("quadrotor.tau_s", q.tau_s)?;
        positive("quadrotor.a_max", q.a_max)?;
        if q.latency_steps > MAX_LATENCY_STEPS {
            return Err(SettingsError::invalid(
                "quadrotor.latency_steps",
                q.latency_steps,
                format!("must be at most {MAX_LATENCY_STEPS}"),
            ));
        }
        Ok(())
    }
}

impl TeamSettings {
    /// Checks the team size and its initial configuration (the workspace is checked by the scenario).
    pub(super) fn validate(&self) -> Result<(), SettingsError> {
        let t = self;
        if t.count == 0 {
            return Err(SettingsError::invalid("team.count", 0, "must be at least 1"));
        }
        if t.count > MAX_QUADROTORS {
            return Err(SettingsError::invalid("team.count", t.count, format!("must be at most {MAX_QUADROTORS}")));
        }
        for (f, v) in [
            ("team.altitude_low", t.altitude_low),
            ("team.altitude_high", t.altitude_high),
            ("team.altitude_single", t.altitude_single),
        ] {
            check(f, v, true, "must be finite")?;
        }
        nonnegative("team.radius", t.radius)?;
        check(
            "team.layer_spacing",
            t.layer_spacing,
            t.layer_spacing > 0.0 && t.layer_spacing <= MAX_COORDINATE,
            "must be a finite number > 0",
        )?;
        positive("team.position_std", t.position_std)?;
        if let Some(p) = &t.positions {
            if p.len() != t.count {
                return Err(SettingsError::invalid(
                    "team.positions",
                    format!("{} entries", p.len()),
                    format!("must have team.count = {} entries", t.count),
                ));
            }
            for (i, v) in p.iter().enumerate() {
                for (a, x) in v.iter().enumerate() {
                    check(&format!("team.positions[{i}][{a}]"), *x, true, "must be finite")?;
                }
            }
        }
        Ok(())
    }
}
