//! The team's messages and their wire format.
//!
//! Every message is an [`Envelope`]: the magic bytes `OT`, the format version
//! ([`WIRE_VERSION`]) and a [`Body`], encoded with postcard (serde, varint integers, IEEE-754
//! floats little-endian; its 1.0 wire format is stable). A message with the wrong magic, another
//! version or a body that does not decode is a [`DecodeError`]: the receiving agent logs and
//! drops it and never stops for it.
//!
//! **Key expressions** (`{team}` is the team name, `occtrack` by default):
//!
//! | key | from → to | body | faults |
//! |---|---|---|---|
//! | `{team}/tick` | world → quadrotors | [`Body::Tick`], [`Body::Stop`] | never |
//! | `{team}/actuation/{i}` | quadrotor i → world | [`Body::Actuation`], [`Body::Report`] | never |
//! | `{team}/sense/{i}` | world → quadrotor i | [`Body::Sense`] | never |
//! | `{team}/done/{i}` | quadrotor i → world | [`Body::Done`] | never |
//! | `{team}/share/{sender}` | any → every quadrotor | [`Body::Share`] | drop, delay |
//! | `{team}/hello/{i}` | quadrotor i → world | [`Body::Hello`] (start, rejoin) | never |
//! | `{team}/snapshot/{i}` | sponsor → rejoining quadrotor i | [`Body::Snapshot`] | never |
//! | `{team}/alive/{i}` | quadrotor i (liveliness token) | none | never |
//!
//! `tick`, `actuation`, `sense` and `done` stand for physics and the simulation clock (a
//! quadrotor's own camera and motors, and lock-step time), so faults are never injected on them;
//! `share` is the team's radio, where the fault settings act. `{sender}` is `quad{i}` or
//! `camera{c}` (the world publishes for the fixed cameras). A `snapshot` answers a rejoining agent's
//! request once, so it is a reliable request-response (as a Zenoh query would be), not the lossy
//! broadcast the fault settings model.
//!
//! Version history: 1, the first; 2 added [`Body::Tick`]'s `joining` and `hovered` and
//! [`Body::Snapshot`] (restarting a killed agent, and a gone agent's body known to hover).
//! 3 the control-rate bound's fields; 4: an observed target carries its index (`Entity::Target(j)`).

use nalgebra::Vector3;
use occtrack_core::estimation::Measurement;
use occtrack_core::model::Pair;
use serde::{Deserialize, Serialize};

/// The wire format's version; a message of another version is dropped.
pub const WIRE_VERSION: u8 = 4;

/// The first two bytes of every message.
pub const MAGIC: [u8; 2] = *b"OT";

/// Who shares: a quadrotor agent or a fixed camera (published by the world agent).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum Sender {
    /// Quadrotor agent i.
    Quadrotor(u32),
    /// Fixed camera c.
    Camera(u32),
}

impl Sender {
    /// The last segment of its `share` key: `quad{i}` or `camera{c}`.
    pub fn key_segment(self) -> String {
        match self {
            Sender::Quadrotor(i) => format!("quad{i}"),
            Sender::Camera(c) => format!("camera{c}"),
        }
    }
}

/// One measurement on the wire: the pair and z.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WireMeasurement {
    /// Who observed what.
    pub pair: Pair,
    /// The measured vector, metres.
    pub z: [f64; 3],
}

impl From<&Measurement> for WireMeasurement {
    fn from(m: &Measurement) -> Self {
        Self { pair: m.pair, z: [m.z.x, m.z.y, m.z.z] }
    }
}

impl From<&WireMeasurement> for Measurement {
    fn from(m: &WireMeasurement) -> Self {
        Measurement { pair: m.pair, z: Vector3::from(m.z) }
    }
}

/// What a sender knows of one step: its executed control (quadrotors) and its measurements.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepShare {
    /// The step k: the control moved the team from t_k to t_{k+1}, the measurements were taken
    /// at t_{k+1}.
    pub step: u64,
    /// The executed control (after the safety layer), m/s; `None` for a fixed camera.
    pub control: Option<[f64; 3]>,
    /// The sender's measurements of step k.
    pub measurements: Vec<WireMeasurement>,
}

/// The content of a message.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Body {
    /// World → quadrotors: step `step` begins. Every sender in `shared` has published its
    /// share of step `step − 1`: a quadrotor waits until they have all arrived (whether the
    /// fault injection then drops them or not) before fusing that step. A tick with
    /// `step` = the episode's length only asks for the last step's reports.
    Tick {
        /// The step that begins.
        step: u64,
        /// Senders whose share of the previous step was published.
        shared: Vec<Sender>,
        /// Quadrotor agents (re)joining at this step: `sponsor` sends each a
        /// [`Body::Snapshot`] of its estimator before it plans.
        joining: Vec<u32>,
        /// The lowest quadrotor that shared step `step − 1` and is still alive at `step`
        /// (`None`: nobody to rejoin from).
        sponsor: Option<u32>,
        /// Quadrotors whose agent did not actuate step `step − 1` (gone): their bodies hovered
        /// (zero control; the autopilot's failsafe, which the world stands for).
        hovered: Vec<u32>,
    },
    /// Quadrotor → world: the control it executes at `step` (after its safety layer).
    Actuation {
        /// Step.
        step: u64,
        /// Quadrotor.
        robot: u32,
        /// Control, m/s.
        control: [f64; 3],
    },
    /// Quadrotor → world (on its `actuation` key): its belief of the target after fusing
    /// `step`, for the world's metrics.
    Report {
        /// The step fused.
        step: u64,
        /// Quadrotor.
        robot: u32,
        /// Estimated target position, metres.
        estimate: [f64; 2],
        /// Target position covariance (xx, xy, yy), m².
        cov: [f64; 3],
        /// Trace of the target block.
        trace: f64,
        /// Wall time of its plan of that step (best response and safety layer), milliseconds
        /// (kept apart from the records: the only quantity that is not reproducible).
        plan_ms: f64,
    },
    /// World → quadrotor i: what its own camera measured at the end of `step`.
    Sense {
        /// Step.
        step: u64,
        /// Quadrotor.
        robot: u32,
        /// Its measurements, in the canonical pair order.
        measurements: Vec<WireMeasurement>,
    },
    /// Quadrotor → world: its share of `step` is published.
    Done {
        /// Step.
        step: u64,
        /// Quadrotor.
        robot: u32,
    },
    /// Any → quadrotors (the team's radio): the sender's last steps, newest last, and, for a
    /// quadrotor, its plan.
    Share {
        /// The step of the newest entry.
        step: u64,
        /// Who shares.
        sender: Sender,
        /// Its last steps (a replay window, so a lost message is recovered from the next).
        history: Vec<StepShare>,
        /// Its planned controls for steps `step + 1 …` (empty for a camera), m/s.
        plan: Vec<[f64; 3]>,
    },
    /// World → all: the episode is over.
    Stop,
    /// Quadrotor → world: connected, waiting for the start or to rejoin after a restart.
    Hello {
        /// Quadrotor.
        robot: u32,
    },
    /// Sponsor → a rejoining quadrotor: the sponsor's replay window after fusing step
    /// `window.base_step + window.steps.len() − 1`, and the last plan it holds of every quadrotor.
    Snapshot {
        /// The quadrotor it is for.
        robot: u32,
        /// The sponsor.
        from: u32,
        /// The estimator's window.
        window: WindowSnapshot,
        /// The last plan of each quadrotor.
        plans: Vec<HeldPlan>,
    },
}

/// The last plan an agent holds of a quadrotor: (its first step, its controls from that step),
/// m/s; `None` when none has arrived.
pub type HeldPlan = Option<(u64, Vec<[f64; 3]>)>;

/// One step of a replay window on the wire.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SnapshotStep {
    /// Each quadrotor's executed control, if known.
    pub controls: Vec<Option<[f64; 3]>>,
    /// The controls the step was opened with (used where the executed one is unknown).
    pub predicted: Vec<[f64; 3]>,
    /// The position variance per axis, m², added for each quadrotor whose executed control is
    /// unknown (fixed when the step was opened, with the prediction).
    pub spread: Vec<f64>,
    /// Its measurements, in the canonical pair order.
    pub measurements: Vec<WireMeasurement>,
}

/// A replay window on the wire: the belief before its oldest step and every step's data
/// (docs/MODEL.md §15.6). Replaying it gives the sender's beliefs bit for bit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WindowSnapshot {
    /// The oldest step in the window.
    pub base_step: u64,
    /// The belief's mean before `base_step`.
    pub mean: Vec<f64>,
    /// Its covariance, column-major.
    pub cov: Vec<f64>,
    /// The data of steps `base_step …`.
    pub steps: Vec<SnapshotStep>,
}

/// A versioned message.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Envelope {
    magic: [u8; 2],
    version: u8,
    body: Body,
}

/// A message that cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// Not an occtrack message.
    #[error("not an occtrack message (the first bytes are not \"OT\")")]
    Magic,
    /// Another version of the wire format.
    #[error("wire format version {found}, this agent speaks version {WIRE_VERSION}")]
    Version {
        /// The version found.
        found: u8,
    },
    /// The body does not decode.
    #[error("malformed message: {0}")]
    Malformed(String),
}

/// Encodes `body` with the current version.
pub fn encode(body: &Body) -> Vec<u8> {
    postcard::to_allocvec(&Envelope { magic: MAGIC, version: WIRE_VERSION, body: body.clone() })
        .expect("postcard encodes every Body into a Vec")
}

/// Decodes a message, checking magic and version first.
///
/// # Errors
/// [`DecodeError`] for a foreign, wrong-version or malformed message.
pub fn decode(bytes: &[u8]) -> Result<Body, DecodeError> {
    if bytes.len() < 3 || bytes[..2] != MAGIC {
        return Err(DecodeError::Magic);
    }
    if bytes[2] != WIRE_VERSION {
        return Err(DecodeError::Version { found: bytes[2] });
    }
    let env: Envelope = postcard::from_bytes(bytes).map_err(|e| DecodeError::Malformed(e.to_string()))?;
    Ok(env.body)
}

#[cfg(test)]
mod tests {
    use super::*;
    use occtrack_core::model::{Entity, Observer};

    fn share() -> Body {
        Body::Share {
            step: 7,
            sender: Sender::Quadrotor(2),
            history: vec![StepShare {
                step: 7,
                control: Some([0.1, -0.2, 0.0]),
                measurements: vec![WireMeasurement {
                    pair: Pair { observer: Observer::Quadrotor(2), observed: Entity::Target(0) },
                    z: [0.3, -1.0 / 3.0, 1e-300],
                }],
            }],
            plan: vec![[0.5, 0.25, -0.125]],
        }
    }

    #[test]
    fn messages_round_trip_exactly() {
        for body in [
            share(),
            Body::Tick {
                step: 3,
                shared: vec![Sender::Quadrotor(0), Sender::Camera(0)],
                joining: vec![2],
                sponsor: Some(0),
                hovered: vec![1],
            },
            Body::Snapshot {
                robot: 1,
                from: 0,
                window: WindowSnapshot {
                    base_step: 4,
                    mean: vec![1.0, -2.5],
                    cov: vec![1.0, 0.5, 0.5, 2.0],
                    steps: vec![SnapshotStep {
                        controls: vec![None, Some([0.1, 0.2, 0.3])],
                        predicted: vec![[0.0; 3], [0.1, 0.2, 0.3]],
                        spread: vec![3.3e-3, 0.0],
                        measurements: Vec::new(),
                    }],
                },
                plans: vec![None, Some((4, vec![[1.0, 0.0, -1.0]]))],
            },
            Body::Actuation { step: 1, robot: 0, control: [f64::MIN_POSITIVE, -0.0, 1.0] },
            Body::Stop,
        ] {
            assert_eq!(decode(&encode(&body)).unwrap(), body);
        }
    }

    #[test]
    fn foreign_wrong_version_and_malformed_messages_are_errors() {
        let mut bytes = encode(&share());
        assert_eq!(bytes[..3], [b'O', b'T', WIRE_VERSION]);
        assert_eq!(decode(b"{\"json\": 1}"), Err(DecodeError::Magic));
        assert_eq!(decode(&[]), Err(DecodeError::Magic));
        bytes[2] = WIRE_VERSION + 1;
        assert_eq!(decode(&bytes), Err(DecodeError::Version { found: WIRE_VERSION + 1 }));
        bytes[2] = WIRE_VERSION;
        // Truncated at every length: always an error, never a panic.
        for len in 3..bytes.len() {
            assert!(decode(&bytes[..len]).is_err(), "truncated at {len}");
        }
        // An unknown body variant.
        let mut odd = encode(&Body::Stop);
        *odd.last_mut().unwrap() = 200;
        assert!(matches!(decode(&odd), Err(DecodeError::Malformed(_))));
    }
}
