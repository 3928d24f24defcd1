//! The run's sections: `[simulation]` (length, seed, when a target counts as lost) and
//! `[communication]` (the decentralized team's radio).

use serde::{Deserialize, Serialize};

use super::validate::{check, positive};
use super::{MAX_QUADROTOR_STEPS, MAX_STEPS};
use crate::error::SettingsError;

/// `[simulation]`: episode length and seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct SimulationSettings {
    /// Number of time steps of an episode.
    pub steps: usize,
    /// Seed of every random draw of the episode.
    pub seed: u64,
    /// The target counts as lost at a step whose position error exceeds this, metres.
    pub lost_error: f64,
    /// The target also counts as lost once no quadrotor has measured it for this long, seconds.
    pub lost_unseen_s: f64,
}

impl Default for SimulationSettings {
    fn default() -> Self {
        Self { steps: 400, seed: 0, lost_error: 0.5, lost_unseen_s: 1.0 }
    }
}

/// `[communication]`: the radio between the agents of a decentralized team (docs/MODEL.md §15).
/// Faults act on the `share` messages only (the team's radio), never on a quadrotor's own
/// camera and motors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct CommunicationSettings {
    /// Probability that a receiver loses a shared message, in [0, 1).
    pub drop: f64,
    /// Steps by which every shared message is delayed at its receiver.
    pub delay_steps: usize,
    /// Steps each agent keeps for replay (and each share repeats): data for a step older than
    /// this is too late. At least `delay_steps + 1`.
    pub window: usize,
    /// The largest change of a decentralized agent's own control from one step to the next,
    /// per axis, m/s per step (an acceleration bound of `max_control_change / dt`). Every agent
    /// holds its own control to it and assumes it of its neighbours, so a neighbour heard from
    /// k steps ago is within k·max_control_change of its last known control (or hovering, if
    /// its agent died): docs/MODEL.md §15.3. At least 2·quadrotor.u_max leaves controls
    /// unbounded in rate.
    pub max_control_change: f64,
    /// Quadrotor agents killed during the run: from that step on the agent is gone; its body
    /// stays in the world, hovering (its control is zero, its motion noise goes on).
    pub kill: Vec<KillSettings>,
}

impl Default for CommunicationSettings {
    fn default() -> Self {
        Self { drop: 0.0, delay_steps: 0, window: 8, max_control_change: 0.2, kill: Vec::new() }
    }
}

/// One killed quadrotor agent (`[[communication.kill]]`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct KillSettings {
    /// The quadrotor (0-based).
    pub quadrotor: usize,
    /// The first step at which its agent is gone.
    pub step: usize,
    /// The step at which a restarted agent, with no memory, rejoins from the others' messages
    /// (after `step`; none: gone for good).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub restart: Option<usize>,
}

/// Largest `communication.window` (each agent keeps this many beliefs).
pub const MAX_WINDOW: usize = 1000;

impl SimulationSettings {
    /// Checks the episode's length (every step of each of `team_count` quadrotors is recorded) and the loss criteria.
    pub(super) fn validate(&self, team_count: usize) -> Result<(), SettingsError> {
        let sim = self;
        positive("simulation.lost_error", sim.lost_error)?;
        positive("simulation.lost_unseen_s", sim.lost_unseen_s)?;
        if sim.steps == 0 || sim.steps > MAX_STEPS {
            return Err(SettingsError::invalid("simulation.steps", sim.steps, format!("must lie in 1..={MAX_STEPS}")));
        }
        if sim.steps.saturating_mul(team_count) > MAX_QUADROTOR_STEPS {
            return Err(SettingsError::invalid(
                "simulation.steps",
                sim.steps,
                format!(
                    "simulation.steps × team.count must be at most {MAX_QUADROTOR_STEPS:e} (every step of every \
                     quadrotor is recorded and written to steps.csv)"
                ),
            ));
        }
        Ok(())
    }
}

impl CommunicationSettings {
    /// Checks the radio's faults and the replay window against a team of `team_count`.
    pub(super) fn validate(&self, team_count: usize) -> Result<(), SettingsError> {
        let c = self;
        check("communication.drop", c.drop, (0.0..1.0).contains(&c.drop), "must lie in [0, 1)")?;
        positive("communication.max_control_change", c.max_control_change)?;
        if c.window <= c.delay_steps || c.window > MAX_WINDOW {
            return Err(SettingsError::invalid(
                "communication.window",
                c.window,
                format!("must be greater than communication.delay_steps = {} and at most {MAX_WINDOW}", c.delay_steps),
            ));
        }
        for (i, k) in c.kill.iter().enumerate() {
            if k.quadrotor >= team_count {
                return Err(SettingsError::invalid(
                    format!("communication.kill[{i}].quadrotor"),
                    k.quadrotor,
                    format!("must be below team.count = {}", team_count),
                ));
            }
            if c.kill[..i].iter().any(|o| o.quadrotor == k.quadrotor) {
                return Err(SettingsError::invalid(
                    format!("communication.kill[{i}].quadrotor"),
                    k.quadrotor,
                    "is killed by an earlier entry already (one kill, with an optional restart, per quadrotor)",
                ));
            }
            if let Some(r) = k.restart
                && r <= k.step
            {
                return Err(SettingsError::invalid(
                    format!("communication.kill[{i}].restart"),
                    r,
                    format!("must come after the kill, communication.kill[{i}].step = {}", k.step),
                ));
            }
        }
        Ok(())
    }
}
