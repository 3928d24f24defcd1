//! The agents of a decentralized team, as message handlers without I/O (docs/MODEL.md §15).
//!
//! An agent reacts to one decoded message at a time and returns the messages it sends; the
//! transport (in-process bus, Zenoh) only moves bytes. Every decision waits for a condition
//! on what has arrived, never on arrival order, so the same seed gives the same run on every
//! transport.
//!
//! **One step k, lock-step** (the world is the clock):
//! 1. World → `Tick(k)`. A quadrotor waits for the shares of step k − 1 of every sender the
//!    tick lists, fuses step k − 1 (replaying late data, [`crate::estimator`]), sends a
//!    `Report` of its belief, then plans its own controls given the others' last plans (a
//!    Jacobi best response: the others' controls are fixed at their plans), applies the safety
//!    layer on its own side, and sends `Actuation(k)`.
//! 2. When every live quadrotor has actuated, the world moves the truth, senses, sends each
//!    quadrotor its own camera's measurements (`Sense`), and shares the fixed cameras'.
//! 3. A quadrotor shares its control and measurements of the last `window` steps and its plan
//!    (`Share`, on the radio: faults act here), then sends `Done(k)`.
//! 4. When every live quadrotor is done, the world sends `Tick(k + 1)`.
//!
//! **Kill and restart** (MODEL.md §15.6). A killed agent is gone: the world stops waiting for
//! it and its body hovers. A restarted agent has lost its memory; it says `Hello`, the world
//! lists it in the next tick's `joining` (a scheduled restart at step R: in tick R, and the
//! world waits for the hello), and the tick's sponsor (the lowest quadrotor that shared the last
//! step and is still alive)
//! sends it a `Snapshot` of its replay window and the plans it holds before planning. The
//! rejoining agent replays the window, so its belief equals the sponsor's, and plans step R.

//!
//! The module's rooms: [`routing`] (where a message goes), [`faults`] (the seeded fault
//! decisions), [`quadrotor`] (a quadrotor agent: its filter, best response and safety layer)
//! and [`world`] (truth, sensing, the fixed cameras and the clock).

pub mod faults;
pub mod quadrotor;
pub mod routing;
pub mod world;

pub use faults::fault_uniform;
pub use quadrotor::{AgentReport, AgentStats, QuadrotorAgent};
pub use routing::{Key, Outbox};
pub use world::{TeamStepRecord, WorldAgent};
