//! Where a message goes: the key expressions of docs/MODEL.md §15.1.

use crate::message::{Body, Sender};

/// Where a message goes (its key expression is [`Key::expr`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Key {
    /// `{team}/tick`: the world's clock (and `Stop`).
    Tick,
    /// `{team}/actuation/{i}`: a quadrotor's control and report to the world.
    Actuation(u32),
    /// `{team}/sense/{i}`: a quadrotor's own measurements.
    Sense(u32),
    /// `{team}/done/{i}`.
    Done(u32),
    /// `{team}/share/{sender}`: the radio.
    Share(Sender),
    /// `{team}/hello/{i}`: a quadrotor is connected and waits for the start, or to rejoin.
    Hello(u32),
    /// `{team}/snapshot/{i}`: the sponsor's window for rejoining quadrotor i.
    Snapshot(u32),
}

impl Key {
    /// The key expression under the team prefix `team`.
    pub fn expr(&self, team: &str) -> String {
        match self {
            Key::Tick => format!("{team}/tick"),
            Key::Actuation(i) => format!("{team}/actuation/{i}"),
            Key::Sense(i) => format!("{team}/sense/{i}"),
            Key::Done(i) => format!("{team}/done/{i}"),
            Key::Share(s) => format!("{team}/share/{}", s.key_segment()),
            Key::Hello(i) => format!("{team}/hello/{i}"),
            Key::Snapshot(i) => format!("{team}/snapshot/{i}"),
        }
    }
}

/// Messages an agent sends in reaction to one message.
pub type Outbox = Vec<(Key, Body)>;
