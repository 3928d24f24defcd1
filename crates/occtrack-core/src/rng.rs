//! The random streams of an episode: one ChaCha8 generator per purpose, all derived from the
//! episode seed, so that the same seed gives the same episode bit for bit and adding draws to
//! one purpose never shifts another's.
//!
//! Every random draw in occtrack comes from a generator made here and passed in explicitly.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Stream numbers (ChaCha8's stream parameter) of the episode's generators.
pub mod streams {
    /// Quadrotor motion noise (the world's truth).
    pub const MOTION: u64 = 0;
    /// Measurement noise (the world's sensing).
    pub const MEASUREMENT: u64 = 1;
    /// The target trajectory (random walk).
    pub const TRAJECTORY: u64 = 2;
    /// The planner (random sampling baselines).
    pub const PLANNER: u64 = 3;
    /// Fault injection of the communication layer (message drops).
    pub const COMMUNICATION: u64 = 4;
    /// Resampling in the analysis of a study (the regime study's bootstrap), not in an episode.
    pub const ANALYSIS: u64 = 5;
    /// Detections: whether a visible target is detected (p_D) and the false detections.
    pub const DETECTION: u64 = 6;
    /// The true path of target j of several (its random walk); target 0 uses [`TRAJECTORY`].
    pub const fn target_trajectory(j: usize) -> u64 {
        if j == 0 { TRAJECTORY } else { 100 + j as u64 }
    }
}

/// The generator of `stream` for `seed`.
pub fn rng_for(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(stream);
    r
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn streams_of_one_seed_differ_and_repeat() {
        let draw = |seed, stream| rng_for(seed, stream).next_u64();
        assert_eq!(draw(7, streams::MOTION), draw(7, streams::MOTION));
        assert_ne!(draw(7, streams::MOTION), draw(7, streams::MEASUREMENT));
        assert_ne!(draw(7, streams::MOTION), draw(8, streams::MOTION));
    }
}
