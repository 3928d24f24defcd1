//! Layout of the joint state x = [p_1, …, p_n, x_targ] (MODEL.md §2) and the names of the things
//! in it.

use std::fmt;

use nalgebra::{DVector, Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// Dimension of one quadrotor's state (its 3D position).
pub const QUAD_DIM: usize = 3;
/// Dimension of the target's state [x, y, vx, vy].
pub const TARGET_DIM: usize = 4;

/// Index helpers for the joint state of `n` quadrotors and one target.
///
/// Offsets are computed here and nowhere else: quadrotor i occupies `3i..3i+3`, the target
/// `3n..3n+4` (position first, then velocity).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StateLayout {
    n: usize,
}

impl StateLayout {
    /// Layout for `n` quadrotors.
    pub fn new(n_quadrotors: usize) -> Self {
        Self { n: n_quadrotors }
    }
    /// Number of quadrotors n.
    pub fn quadrotors(&self) -> usize {
        self.n
    }
    /// Dimension of the joint state, 3n + 4.
    pub fn dim(&self) -> usize {
        QUAD_DIM * self.n + TARGET_DIM
    }
    /// Offset of quadrotor `i`'s position.
    pub fn quadrotor(&self, i: usize) -> usize {
        debug_assert!(i < self.n);
        QUAD_DIM * i
    }
    /// Offset of the target block (its position x, y).
    pub fn target(&self) -> usize {
        QUAD_DIM * self.n
    }
    /// Offset of the target velocity (vx, vy).
    pub fn target_velocity(&self) -> usize {
        self.target() + 2
    }
    /// Position of quadrotor `i` in a joint state vector.
    pub fn quad_position(&self, x: &DVector<f64>, i: usize) -> Vector3<f64> {
        x.fixed_rows::<3>(self.quadrotor(i)).into_owned()
    }
    /// Planar target position in a joint state vector.
    pub fn target_position(&self, x: &DVector<f64>) -> Vector2<f64> {
        x.fixed_rows::<2>(self.target()).into_owned()
    }
    /// The 3D point an entity occupies: a quadrotor's centre or the target on the ground.
    pub fn entity_point(&self, x: &DVector<f64>, e: Entity) -> Vector3<f64> {
        match e {
            Entity::Quadrotor(i) => self.quad_position(x, i),
            Entity::Target => {
                let t = self.target_position(x);
                Vector3::new(t.x, t.y, 0.0)
            }
        }
    }
}

/// Something that can be observed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Entity {
    /// Quadrotor i.
    Quadrotor(usize),
    /// The ground target.
    Target,
}

/// Something that observes: a fixed camera or a quadrotor's on-board camera.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Observer {
    /// Fixed camera c (index into the scenario's camera list).
    Camera(usize),
    /// The camera of quadrotor i.
    Quadrotor(usize),
}

impl fmt::Display for Entity {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Entity::Quadrotor(i) => write!(f, "quadrotor:{i}"),
            Entity::Target => write!(f, "target"),
        }
    }
}

impl fmt::Display for Observer {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Observer::Camera(i) => write!(f, "camera:{i}"),
            Observer::Quadrotor(i) => write!(f, "quadrotor:{i}"),
        }
    }
}

/// An ordered (observer, observed) pair: one potential 3D position measurement.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Pair {
    /// Who observes.
    pub observer: Observer,
    /// What is observed.
    pub observed: Entity,
}

impl fmt::Display for Pair {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} -> {}", self.observer, self.observed)
    }
}

impl Pair {
    /// Quadrotor whose body belongs to the observer, if any (it never occludes this pair).
    pub fn observer_quadrotor(&self) -> Option<usize> {
        match self.observer {
            Observer::Quadrotor(i) => Some(i),
            Observer::Camera(_) => None,
        }
    }
    /// Quadrotor whose body belongs to the observed point, if any.
    pub fn observed_quadrotor(&self) -> Option<usize> {
        match self.observed {
            Entity::Quadrotor(j) => Some(j),
            Entity::Target => None,
        }
    }
}

/// Every ordered pair for `cameras` fixed cameras and `n` quadrotors, in a fixed order:
/// observers `camera:0…`, then `quadrotor:0…`; for each, observed `quadrotor:0…` (skipping
/// itself), then `target`.
pub fn all_pairs(cameras: usize, n: usize) -> Vec<Pair> {
    let observers = (0..cameras).map(Observer::Camera).chain((0..n).map(Observer::Quadrotor));
    observers
        .flat_map(|observer| {
            (0..n)
                .filter(move |&j| observer != Observer::Quadrotor(j))
                .map(Entity::Quadrotor)
                .chain(std::iter::once(Entity::Target))
                .map(move |observed| Pair { observer, observed })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offsets() {
        let l = StateLayout::new(3);
        assert_eq!(l.dim(), 13);
        assert_eq!(l.quadrotor(2), 6);
        assert_eq!(l.target(), 9);
        assert_eq!(l.target_velocity(), 11);
    }

    #[test]
    fn pair_enumeration_counts_and_order() {
        let p = all_pairs(1, 3);
        // camera: 3 quadrotors + target; each quadrotor: 2 others + target.
        assert_eq!(p.len(), 4 + 3 * 3);
        assert_eq!(p[0].to_string(), "camera:0 -> quadrotor:0");
        assert_eq!(p[3].to_string(), "camera:0 -> target");
        assert_eq!(p[4].to_string(), "quadrotor:0 -> quadrotor:1");
        assert!(p.iter().all(|q| q.observer_quadrotor() != q.observed_quadrotor() || q.observer_quadrotor().is_none()));
    }
}
