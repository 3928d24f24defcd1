//! # occtrack-team
//!
//! Decentralized tracking (docs/MODEL.md §15): every quadrotor is an agent with its own joint
//! EKF and its own planner, the world (truth, sensing, the fixed cameras, the clock) is another,
//! and they share nothing but messages.
//!
//! * [`message`]: the messages, their versioned wire format and the key expressions;
//! * [`estimator`]: each agent's joint EKF over a replay window (late data re-run the filter);
//! * [`agent`]: the quadrotor and world agents as message handlers without I/O;
//! * [`team`]: running a team in one process over an in-process bus, and its metrics;
//! * `zenoh_link` (cargo feature `zenoh`): one Zenoh session per agent, the agents' loops, and a
//!   team of threads in one process, each with its own session.

pub mod agent;
pub mod estimator;
pub mod message;
pub mod team;
#[cfg(feature = "zenoh")]
pub mod zenoh_link;

pub use agent::{AgentReport, AgentStats, Key, QuadrotorAgent, TeamStepRecord, WorldAgent};
pub use estimator::{EstimatorStats, ReplayEstimator};
pub use message::{Body, DecodeError, Sender, WIRE_VERSION, decode, encode};
pub use team::{TeamEpisode, TeamSpec, TeamSummary, check_scenario, finish_world, run_in_process};

use occtrack_core::error::EstimationError;

/// How the transport between the agents failed ([`TeamError::Transport`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TransportFailure {
    /// Zenoh refused an operation. Its errors are boxed trait objects (neither `Clone` nor
    /// comparable), so their text is kept.
    #[error("{operation}: {reason}")]
    Zenoh {
        /// What was attempted (opening the session, a configuration key, publishing on a key).
        operation: String,
        /// What Zenoh said.
        reason: String,
    },
    /// Fewer peers connected than the team has agents.
    #[error(
        "connected to {connected} of the {expected} other agents after {waited_s:.0} s; check the endpoints and that every agent runs"
    )]
    Peers {
        /// Peers connected.
        connected: usize,
        /// Peers expected.
        expected: usize,
        /// How long it waited, seconds.
        waited_s: f64,
    },
    /// Quadrotor agents that never said hello to the world agent.
    #[error("no hello from quadrotor agents {missing:?}")]
    NoHello {
        /// Their indices.
        missing: Vec<usize>,
    },
    /// No message arrived for `idle_s` seconds (at the world's step `step`, when known).
    #[error("no message for {idle_s:.0} s{}", step.map_or(String::new(), |k| format!(" at step {k}")))]
    Silent {
        /// The idle timeout, seconds.
        idle_s: f64,
        /// The world's step, for the world agent.
        step: Option<usize>,
    },
    /// The world did not start the agent (or let a restarted one rejoin) in time.
    #[error("the world did not {} within {waited_s:.0} s", if *rejoin { "let it rejoin" } else { "start" })]
    NotAdmitted {
        /// A restarted agent waiting to rejoin.
        rejoin: bool,
        /// How long it waited, seconds.
        waited_s: f64,
    },
    /// An agent's thread panicked.
    #[error("its thread panicked")]
    Panicked,
}

/// A failure of a decentralized run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TeamError {
    /// A quadrotor agent's filter failed.
    #[error("quadrotor agent {robot}: the filter failed at step {step}")]
    Estimation {
        /// The agent.
        robot: usize,
        /// The step it was fusing or planning.
        step: usize,
        /// The filter's error.
        source: EstimationError,
    },
    /// The setup is not usable.
    #[error("{0}")]
    Setup(String),
    /// The agents' planner cannot be built (e.g. it has no best response).
    #[error(transparent)]
    Planner(occtrack_planning::BuildError),
    /// A bad endpoint (Zenoh transport).
    #[error("bad endpoint {endpoint:?} ({reason})")]
    Endpoint {
        /// The endpoint given.
        endpoint: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The transport failed or an agent did not answer in time.
    #[error("{agent}: {failure}")]
    Transport {
        /// Which agent saw it: "the world agent" or "quadrotor agent i".
        agent: String,
        /// What failed.
        failure: TransportFailure,
    },
    /// The run stopped before the episode ended (no message left to deliver).
    #[error("the team stalled at step {step}: no message left to deliver")]
    Stalled {
        /// The world's step.
        step: usize,
    },
}
