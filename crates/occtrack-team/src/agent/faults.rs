//! The fault decisions of the radio (drops and delays, docs/MODEL.md §15.4), drawn so that
//! they do not depend on the order in which messages arrive.

use crate::message::Sender;

/// A uniform number in [0, 1) for one (receiver, sender, step) of `seed`: the fault decisions
/// do not depend on the order in which messages arrive (splitmix64 of the four numbers; the
/// communication stream of [`occtrack_core::rng`] seeds it).
pub fn fault_uniform(seed: u64, receiver: u32, sender: Sender, step: u64) -> f64 {
    fn mix(mut z: u64) -> u64 {
        z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    let s = match sender {
        Sender::Quadrotor(i) => u64::from(i) << 1,
        Sender::Camera(c) => (u64::from(c) << 1) | 1,
    };
    let h = mix(mix(mix(mix(seed ^ occtrack_core::rng::streams::COMMUNICATION) ^ u64::from(receiver)) ^ s) ^ step);
    (h >> 11) as f64 / (1u64 << 53) as f64
}
