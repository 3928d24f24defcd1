//! # occtrack-core
//!
//! The joint model, the occlusion-aware visibility geometry and the joint EKF of occtrack, a
//! reproduction of *Occlusion-Aware Multi-Robot 3D Tracking* (Hausman, Kahn, Patil, Müller,
//! Goldberg, Abbeel, Sukhatme; IROS 2016, DOI 10.1109/IROS.2016.7759421).
//!
//! A team of n quadrotors with down-looking cameras and one or more fixed cameras track a
//! ground target. One EKF estimates the joint state x = [p_1, …, p_n, x, y, vx, vy]; a
//! measurement is available only if the observed point is inside the observer's truncated
//! view pyramid and not in the shadow of another quadrotor's body:
//!
//! * [`settings`]: every parameter, with the defaults of `docs/MODEL.md`, from TOML;
//! * [`model`]: state layout, dynamics, measurements and their Jacobians;
//! * [`geometry`]: frusta, shadows, the signed distance sd and its gradient;
//! * [`estimation`]: the joint EKF and the planner's belief propagation;
//! * [`input`]: input files read with a bound on their size;
//! * [`scene`]: the `occtrack visibility` report for a given team configuration;
//! * [`rng`]: the seeded random streams every random draw comes from.

pub mod error;
pub mod estimation;
pub mod geometry;
pub mod input;
pub mod model;
pub mod rng;
pub mod scene;
pub mod settings;

pub use error::{EstimationError, SceneError, SettingsError};
pub use settings::Scenario;
