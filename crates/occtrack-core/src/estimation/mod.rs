//! State estimation (MODEL.md §5, paper Eq. 5): the joint EKF used in the loop, and the
//! maximum-likelihood belief propagation (with its adjoint) used by the planner.

pub mod association;
pub mod ekf;
pub mod pcrb;
pub mod propagation;
pub mod reference;
pub mod timeline;

pub use association::{Associator, DetectionFate, TrackQuality};
pub use ekf::{Belief, JointEkf, Measurement, target_trace};
pub use pcrb::PosteriorCrb;
pub use propagation::{
    AdjointForm, BeliefPropagator, INFORMATION_FORM_UPDATES_PER_DIM, PropagationOptions, PropagationStats, UpdateForm,
};
pub use reference::reference_target_trace;
pub use timeline::{Timed, Timeline, TimelineStats};
