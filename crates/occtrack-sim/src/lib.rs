//! # occtrack-sim
//!
//! The closed-loop simulator: true target trajectories ([`trajectory`]), the world's truth
//! ([`truth`]) and sensing ([`sensing`]), the cameras' clocks ([`clocks`]), what an episode records ([`metrics`]), and episodes
//! in which a planner, the truth, the sensing and the joint EKF run together ([`episode`]).

pub mod clocks;
pub mod episode;
pub mod metrics;
pub mod sensing;
pub mod trajectory;
pub mod truth;
pub mod unlabelled;

pub use episode::{Episode, EpisodeSpec, FlightOptions, SimError, fly, rng_for, run_episode, streams};
pub use metrics::{
    BodyMetrics, DetectionCounts, DetectionLog, DetectionTotals, EpisodeSummary, LostTarget, MeasurementLog,
    StepRecord, TimeStats, mean_control_change, mean_step_change,
};
pub use sensing::{Detection, Sensing};
pub use trajectory::{CsvTrajectory, Spiral, TargetPath, TrajectoryError, TrajectoryName, figure_eight};
pub use truth::Truth;
