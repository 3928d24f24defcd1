//! The bounds every setting is checked against ([`super::Scenario::validate`]): far beyond any
//! sane scenario, near enough to keep the arithmetic, the memory and the run time finite.

/// Largest body-vertex offset from the quadrotor centre, metres.
pub const MAX_BODY_EXTENT: f64 = 100.0;
/// Largest number of vertices of the body polygon.
pub const MAX_BODY_VERTICES: usize = 1000;
/// Largest `quadrotor.latency_steps` (ten seconds at the default 10 Hz; the queue of pending
/// commands is held per quadrotor).
pub const MAX_LATENCY_STEPS: usize = 100;
/// Largest camera rate, frames per second (`rate_hz`; every capture is a prediction and an
/// update of the filter).
pub const MAX_CAMERA_RATE_HZ: f64 = 1000.0;
/// Largest camera latency, seconds (`latency_s`; the filter keeps that much of its past to
/// replay).
pub const MAX_CAMERA_LATENCY_S: f64 = 10.0;
/// Largest team a scenario may ask for (memory grows with n², time with n³).
pub const MAX_QUADROTORS: usize = 200;
/// Largest number of targets (`[[targets]]`; the state grows by 4–6 entries per target).
pub const MAX_TARGETS: usize = 100;
/// Largest clutter rate (false detections per camera per step; each is gated against every
/// target).
pub const MAX_CLUTTER_RATE: f64 = 1000.0;
/// Largest horizon × team size (the planner's dense Hessian has (3·h·n)² entries).
pub const MAX_PLAN_STEPS: usize = 600;
/// Largest episode length (every step is recorded).
pub const MAX_STEPS: usize = 1_000_000;
/// Largest episode length × team size (a record of 1e7 quadrotor-steps takes about 1 GB of
/// memory and 2 GB of `steps.csv`).
pub const MAX_QUADROTOR_STEPS: usize = 10_000_000;
/// Largest `robust.block_steps` (the look-ahead is horizon × block_steps steps).
pub const MAX_BLOCK_STEPS: usize = 50;
/// Largest sample count of the sampling baselines per step (each sample is one cost
/// evaluation, tens of microseconds for three quadrotors).
pub const MAX_SAMPLES: usize = 100_000;
/// Largest number of lattice directions (the lattice is held in memory).
pub const MAX_LATTICE_DIRECTIONS: usize = 10_000;
/// Largest SQP iteration count per step.
pub const MAX_ITERATIONS: usize = 10_000;
/// Most planner threads (each holds its own scratch space).
pub const MAX_THREADS: usize = 256;
/// Largest number of slope-continuation rounds.
pub const MAX_CONTINUATION_ROUNDS: usize = 20;
/// Largest magnitude of any position or length, metres (10 km: far beyond a camera's range,
/// small enough that the geometry keeps sub-micrometre precision).
pub const MAX_COORDINATE: f64 = 1e4;
/// Largest speed or speed standard deviation, m/s.
pub const MAX_SPEED: f64 = 1e3;
/// Largest time step, seconds.
pub const MAX_DT: f64 = 1e3;
/// Largest sigmoid slope of the availability (after continuation), per metre.
pub const MAX_SLOPE: f64 = 1e6;
/// Largest planner time limit, milliseconds (one day).
pub const MAX_TIME_LIMIT_MS: f64 = 86_400_000.0;
/// Largest ratio of a prior or one-step process variance to the smallest measurement
/// variance (double precision has 16 significant digits).
pub const MAX_VARIANCE_RATIO: f64 = 1e16;
/// Largest scale of one weighted cost term.
pub const MAX_COST_TERM: f64 = 1e100;
