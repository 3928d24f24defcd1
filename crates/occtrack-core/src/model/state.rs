//! Layout of the joint state x = [p_1, …, p_n, x_targ,0, …, x_targ,m−1] (MODEL.md §2) and the
//! names of the things in it.

use std::fmt;

use nalgebra::{DVector, Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// Dimension of one quadrotor's state (its 3D position).
pub const QUAD_DIM: usize = 3;
/// Dimension of a constant-velocity target's state [x, y, vx, vy] (the paper's target).
pub const TARGET_DIM: usize = 4;

/// Index helpers for the joint state of `n` quadrotors and `m` targets.
///
/// Offsets are computed here and nowhere else: quadrotor i occupies `3i..3i+3`; the target
/// blocks follow in order, block j of dimension d_j (4 for the constant-velocity model, 6 for
/// the Singer model) starting at 3n + d_0 + … + d_{j−1}. Every target block starts with the
/// target's planar position (x, y), then its velocity (vx, vy), then whatever else its motion
/// model carries.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StateLayout {
    n: usize,
    /// Offsets of the target blocks relative to 3n, with the end of the last as a final entry
    /// (m + 1 entries, the first 0).
    target_ends: Vec<usize>,
}

impl StateLayout {
    /// Layout for `n` quadrotors and one constant-velocity target (the paper's).
    pub fn new(n_quadrotors: usize) -> Self {
        Self::with_targets(n_quadrotors, &[TARGET_DIM])
    }
    /// Layout for `n` quadrotors and one target block per entry of `target_dims` (each ≥ 4:
    /// position and velocity come first in every block).
    pub fn with_targets(n_quadrotors: usize, target_dims: &[usize]) -> Self {
        debug_assert!(target_dims.iter().all(|&d| d >= TARGET_DIM));
        let mut target_ends = Vec::with_capacity(target_dims.len() + 1);
        target_ends.push(0);
        for d in target_dims {
            target_ends.push(target_ends.last().copied().unwrap_or(0) + d);
        }
        Self { n: n_quadrotors, target_ends }
    }
    /// Number of quadrotors n.
    pub fn quadrotors(&self) -> usize {
        self.n
    }
    /// Number of targets m.
    pub fn targets(&self) -> usize {
        self.target_ends.len() - 1
    }
    /// Dimension of the joint state, 3n + Σ d_j.
    pub fn dim(&self) -> usize {
        QUAD_DIM * self.n + self.target_ends[self.targets()]
    }
    /// Offset of quadrotor `i`'s position.
    pub fn quadrotor(&self, i: usize) -> usize {
        debug_assert!(i < self.n);
        QUAD_DIM * i
    }
    /// Offset of target `j`'s block (its position x, y).
    pub fn target(&self, j: usize) -> usize {
        QUAD_DIM * self.n + self.target_ends[j]
    }
    /// Dimension d_j of target `j`'s block.
    pub fn target_dim(&self, j: usize) -> usize {
        self.target_ends[j + 1] - self.target_ends[j]
    }
    /// Offset of target `j`'s velocity (vx, vy).
    pub fn target_velocity(&self, j: usize) -> usize {
        self.target(j) + 2
    }
    /// Position of quadrotor `i` in a joint state vector.
    pub fn quad_position(&self, x: &DVector<f64>, i: usize) -> Vector3<f64> {
        x.fixed_rows::<3>(self.quadrotor(i)).into_owned()
    }
    /// Planar position of target `j` in a joint state vector.
    pub fn target_position(&self, x: &DVector<f64>, j: usize) -> Vector2<f64> {
        x.fixed_rows::<2>(self.target(j)).into_owned()
    }
    /// The 3D point an entity occupies: a quadrotor's centre or a target on the ground.
    pub fn entity_point(&self, x: &DVector<f64>, e: Entity) -> Vector3<f64> {
        match e {
            Entity::Quadrotor(i) => self.quad_position(x, i),
            Entity::Target(j) => {
                let t = self.target_position(x, j);
                Vector3::new(t.x, t.y, 0.0)
            }
        }
    }
    /// The name of an entity in this layout's outputs ([`entity_name`]).
    pub fn entity_name(&self, e: Entity) -> String {
        entity_name(e, self.targets())
    }
}

/// The name of an entity in the outputs of a state with `targets` targets: `quadrotor:i`, and
/// `target:j`, except that the one target of a one-target state is just `target` (the name
/// every output of the paper's setting has always used).
pub fn entity_name(e: Entity, targets: usize) -> String {
    match e {
        Entity::Target(0) if targets == 1 => "target".to_owned(),
        e => e.to_string(),
    }
}

/// Something that can be observed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Entity {
    /// Quadrotor i.
    Quadrotor(usize),
    /// Ground target j.
    Target(usize),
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
            Entity::Target(j) => write!(f, "target:{j}"),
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
            Entity::Target(_) => None,
        }
    }
}

/// Every ordered pair for `cameras` fixed cameras, `n` quadrotors and `m` targets, in a fixed
/// order: observers `camera:0…`, then `quadrotor:0…`; for each, observed `quadrotor:0…`
/// (skipping itself), then `target:0…`.
pub fn all_pairs(cameras: usize, n: usize, m: usize) -> Vec<Pair> {
    let observers = (0..cameras).map(Observer::Camera).chain((0..n).map(Observer::Quadrotor));
    observers
        .flat_map(|observer| {
            (0..n)
                .filter(move |&j| observer != Observer::Quadrotor(j))
                .map(Entity::Quadrotor)
                .chain((0..m).map(Entity::Target))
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
        assert_eq!(l.target(0), 9);
        assert_eq!(l.target_velocity(0), 11);
        assert_eq!(l.targets(), 1);
        let two = StateLayout::with_targets(2, &[4, 6]);
        assert_eq!((two.dim(), two.targets()), (16, 2));
        assert_eq!((two.target(0), two.target(1), two.target_dim(1)), (6, 10, 6));
        assert_eq!(two.target_velocity(1), 12);
    }

    #[test]
    fn names() {
        assert_eq!(StateLayout::new(2).entity_name(Entity::Target(0)), "target");
        let two = StateLayout::with_targets(2, &[4, 4]);
        assert_eq!(two.entity_name(Entity::Target(1)), "target:1");
        assert_eq!(two.entity_name(Entity::Quadrotor(1)), "quadrotor:1");
    }

    #[test]
    fn pair_enumeration_counts_and_order() {
        let p = all_pairs(1, 3, 1);
        // camera: 3 quadrotors + target; each quadrotor: 2 others + target.
        assert_eq!(p.len(), 4 + 3 * 3);
        assert_eq!(p[0].to_string(), "camera:0 -> quadrotor:0");
        assert_eq!(p[3].to_string(), "camera:0 -> target:0");
        assert_eq!(p[4].to_string(), "quadrotor:0 -> quadrotor:1");
        assert!(p.iter().all(|q| q.observer_quadrotor() != q.observed_quadrotor() || q.observer_quadrotor().is_none()));
        // Two targets: each observer sees both, after the quadrotors.
        let p = all_pairs(1, 2, 2);
        assert_eq!(p.len(), 4 + 2 * 3);
        assert_eq!(p[2].to_string(), "camera:0 -> target:0");
        assert_eq!(p[3].to_string(), "camera:0 -> target:1");
        assert_eq!(p[6].to_string(), "quadrotor:0 -> target:1");
        assert_eq!(p[7].to_string(), "quadrotor:1 -> quadrotor:0");
    }
}
