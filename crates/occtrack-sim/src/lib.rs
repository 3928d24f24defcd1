//! # occtrack-sim
//!
//! The closed-loop simulator: true target trajectories ([`trajectory`]) and episodes in which
//! a planner, the true quadrotor motion, exact occlusion-aware sensing and the joint EKF run
//! together ([`episode`]).

pub mod episode;
pub mod trajectory;

pub use episode::{
    Episode, EpisodeSpec, EpisodeSummary, LostTarget, MeasurementLog, SimError, StepRecord, TimeStats, rng_for,
    run_episode, streams,
};
pub use trajectory::{CsvTrajectory, Spiral, TargetPath, TrajectoryError, TrajectoryName, figure_eight};
