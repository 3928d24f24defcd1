//! The target's sections: `[target]` (the filter's motion model) and `[trajectory]` (its
//! true path).

use serde::{Deserialize, Serialize};

use super::validate::{nonnegative, positive};
use crate::error::SettingsError;

/// The filter's model of the target's motion (MODEL.md §2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum MotionKind {
    /// Constant velocity driven by white acceleration held over each step (the paper's);
    /// state [x, y, vx, vy].
    ConstantVelocity,
    /// Singer's model: the acceleration is a Gauss–Markov process with correlation time
    /// `target.correlation_time` and stationary standard deviation `target.sigma_a`; state
    /// [x, y, vx, vy, ax, ay].
    Singer,
}

/// `[target]`: the filter's target motion model and the initial target belief.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct TargetSettings {
    /// The filter's motion model of the target: "constant-velocity" (the paper's) or
    /// "singer".
    pub motion: MotionKind,
    /// Acceleration standard deviation σ_a, m/s²: of the white acceleration of the
    /// constant-velocity model, or the stationary one of the Singer model (which also starts
    /// the target's acceleration belief at mean 0 with this standard deviation).
    pub sigma_a: f64,
    /// Correlation time τ of the Singer model's acceleration, seconds (not used by the
    /// constant-velocity model).
    pub correlation_time: f64,
    /// Initial position standard deviation, metres.
    pub position_std: f64,
    /// Initial velocity standard deviation, m/s.
    pub velocity_std: f64,
    /// The target moves on the ground inside the workspace's x and y ranges, and the filter
    /// knows it: a mean estimate that a prediction or an update carries outside is projected
    /// back onto the boundary (MODEL.md §5). Off in the paper's profile.
    pub within_workspace: bool,
    /// Only in an entry of `[[targets]]`: this target's true path, with every field of
    /// `[trajectory]` (absent: the scenario's `[trajectory]`). The one-target form takes
    /// `[trajectory]` instead.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub trajectory: Option<TrajectorySettings>,
}

impl Default for TargetSettings {
    fn default() -> Self {
        Self {
            motion: MotionKind::ConstantVelocity,
            sigma_a: 1.0,
            correlation_time: 2.0,
            position_std: 0.05,
            velocity_std: 0.1,
            within_workspace: true,
            trajectory: None,
        }
    }
}

/// Which true target trajectory is followed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum TrajectoryKind {
    /// Two circles joined by two crossing straights, looped.
    FigureEight,
    /// Archimedean spiral out and back in.
    Spiral,
    /// Fixed-length steps in uniformly random headings.
    RandomWalk,
    /// Read from `trajectory.csv` (columns t, x, y).
    Csv,
}

/// `[trajectory]`: the target's true motion (MODEL.md §8).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct TrajectorySettings {
    /// Which trajectory.
    pub kind: TrajectoryKind,
    /// Speed along the figure eight and the spiral, m/s.
    pub speed: f64,
    /// Radius of the figure eight's circles, metres.
    pub figure_eight_radius: f64,
    /// Number of turns of the spiral.
    pub spiral_turns: f64,
    /// Outer radius of the spiral, metres.
    pub spiral_radius: f64,
    /// Step length of the random walk, metres per time step.
    pub random_walk_step: f64,
    /// Half-width of the square arena (centred at the origin) in which the random walk is
    /// reflected, metres; absent: unbounded. A walk with no bound leaves any camera's reach
    /// in long episodes (its displacement grows as √steps).
    pub random_walk_bound: Option<f64>,
    /// CSV file with columns `t,x,y` or `time_s,x_m,y_m` (for `kind = "csv"`); relative to
    /// the scenario file.
    pub csv: Option<std::path::PathBuf>,
    /// With `kind = "csv"`: hold the file's first point before its first time and its last
    /// point after its last time. Without it (the default), a file that does not cover the
    /// whole episode is an error.
    pub hold_last: bool,
    /// A shift of the whole path on the ground, [x, y] metres (with several targets, where
    /// each one's path is placed).
    pub offset: [f64; 2],
}

impl Default for TrajectorySettings {
    fn default() -> Self {
        Self {
            kind: TrajectoryKind::FigureEight,
            speed: 0.3,
            figure_eight_radius: 0.5,
            spiral_turns: 3.0,
            spiral_radius: 0.8,
            random_walk_step: 0.03,
            random_walk_bound: Some(1.5),
            csv: None,
            hold_last: false,
            offset: [0.0, 0.0],
        }
    }
}

impl TargetSettings {
    /// The filter's motion model of the target, as the joint model takes it.
    pub fn motion_model(&self) -> crate::model::TargetMotion {
        match self.motion {
            MotionKind::ConstantVelocity => crate::model::TargetMotion::ConstantVelocity { sigma_a: self.sigma_a },
            MotionKind::Singer => {
                crate::model::TargetMotion::Singer { sigma_a: self.sigma_a, correlation_time: self.correlation_time }
            }
        }
    }

    /// Checks the filter's target model.
    pub(super) fn validate(&self) -> Result<(), SettingsError> {
        nonnegative("target.sigma_a", self.sigma_a)?;
        positive("target.correlation_time", self.correlation_time)?;
        if self.motion == MotionKind::Singer {
            // The acceleration's initial belief has this standard deviation: it must be > 0.
            positive("target.sigma_a", self.sigma_a)?;
        }
        positive("target.position_std", self.position_std)?;
        positive("target.velocity_std", self.velocity_std)?;
        Ok(())
    }
}

impl TrajectorySettings {
    /// Checks the true path's parameters.
    pub(super) fn validate(&self) -> Result<(), SettingsError> {
        let tr = self;
        positive("trajectory.speed", tr.speed)?;
        positive("trajectory.figure_eight_radius", tr.figure_eight_radius)?;
        positive("trajectory.spiral_turns", tr.spiral_turns)?;
        positive("trajectory.spiral_radius", tr.spiral_radius)?;
        positive("trajectory.random_walk_step", tr.random_walk_step)?;
        if let Some(b) = tr.random_walk_bound {
            positive("trajectory.random_walk_bound", b)?;
        }
        for (a, v) in tr.offset.iter().enumerate() {
            super::validate::check(&format!("trajectory.offset[{a}]"), *v, v.is_finite(), "must be finite")?;
        }
        if tr.kind == TrajectoryKind::Csv && tr.csv.is_none() {
            return Err(SettingsError::invalid(
                "trajectory.csv",
                "none",
                "must name a file when trajectory.kind = \"csv\"",
            ));
        }
        Ok(())
    }
}
