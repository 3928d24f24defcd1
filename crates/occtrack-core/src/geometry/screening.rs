//! Pair screening: which (observer, observed) pairs can give a measurement anywhere in the
//! horizon (docs/MODEL.md §13.1).
//!
//! The planner's availability is δ = σ(−s·sd), and the propagation skips a pair whose sd
//! exceeds the pruning distance sd_p = logit(1 − δ_p)/s (δ < δ_p). Screening decides once per
//! plan which pairs can come below sd_p at some step k of the horizon for *any* controls in
//! the box |u|∞ ≤ u_max, so that the evaluations the optimizer makes consider only those.
//!
//! **Lower bound.** sd (MODEL.md §4) is max(depth term, footprint term), and occlusion only
//! raises the footprint term, so sd ≥ g(Δ) = max(s_depth(d), s_f(Δ)) with Δ = observed −
//! observer, d its depth, s_depth = max(near − d, d − far) and s_f the signed distance of Δ's
//! horizontal part to the footprint rectangle of half-widths d·(tan ½fov_x, tan ½fov_y) (s_f
//! only for d > 0). s_depth is 1-Lipschitz in Δ; for d > 0, s_f is L-Lipschitz with
//! L = √(1 + tan² ½fov_x + tan² ½fov_y) (a horizontal move of ε changes it by ≤ ε, a change of
//! depth ε by ≤ ε·√(tan² + tan²), and Cauchy–Schwarz). Over the horizon every quadrotor moves
//! at most ρ_k = k·Δt·u_max·√3 from where zero controls leave it (the target's predicted mean
//! does not depend on the controls), so over the ball of radius r_k (ρ_k, or 2ρ_k when both
//! ends of the pair move):
//!
//! ```text
//! min sd ≥ max(s_depth(d⁰) − r_k,  s_f(Δ⁰) − L·r_k  if d⁰ − r_k > 0)
//! ```
//!
//! A pair whose bound exceeds sd_p at every step is skipped: the propagation would have
//! skipped it at every evaluation, so the screened cost and gradient equal the full ones
//! exactly (a test compares them bit for bit).
//!
//! **Spatial index.** Quadrotor-to-quadrotor pairs are the n² part. A quadrotor at horizontal
//! distance ρ from the observer's axis has s_f ≥ ρ − half-diagonal of the footprint, so only
//! quadrotors within R = (far + S)·T + S, S = the largest sd_p + L·r_H, of the observer can
//! pass; an R-tree (`rstar`, as geo uses) finds them in O(log n + found). A point that may be
//! at or above the observer (d ≤ r) has only the depth term near − d, whatever its horizontal
//! distance (MODEL.md §4's definition), so the quadrotors in the altitude band
//! [z − r, z + sd_p + r − near] are candidates too (binary search on the sorted altitudes).
//! Screening costs O(n log n + candidates · H) instead of O(n² · H).

use nalgebra::{Vector2, Vector3};
use rstar::RTree;
use rstar::primitives::GeomWithData;

use super::camera::Frustum;
use super::polygon::convex_signed_distance;

/// A lower bound of the signed distance of relative position `rel` (observed − observer)
/// over the ball of radius `r` around it (see the module documentation).
pub fn signed_distance_lower_bound(frustum: &Frustum, rel: Vector3<f64>, r: f64) -> f64 {
    let d = -rel.z;
    let depth = frustum.depth_signed_distance(d) - r;
    if d - r <= 0.0 {
        return depth;
    }
    let h = frustum.half_widths(d);
    let rect = [Vector2::new(-h.x, -h.y), Vector2::new(h.x, -h.y), Vector2::new(h.x, h.y), Vector2::new(-h.x, h.y)];
    let (s_f, _) = convex_signed_distance(&rect, rel.xy());
    depth.max(s_f - lipschitz(frustum) * r)
}

/// L = √(1 + tan² ½fov_x + tan² ½fov_y), the Lipschitz constant of the footprint term.
pub fn lipschitz(frustum: &Frustum) -> f64 {
    (1.0 + frustum.tan_half_x.powi(2) + frustum.tan_half_y.powi(2)).sqrt()
}

/// Quadrotor positions indexed for horizontal radius queries.
#[derive(Debug)]
pub struct QuadrotorIndex {
    tree: RTree<GeomWithData<[f64; 2], usize>>,
}

impl QuadrotorIndex {
    /// Indexes `positions` (quadrotor i at `positions[i]`) by their horizontal coordinates.
    pub fn new(positions: &[Vector3<f64>]) -> Self {
        let points = positions.iter().enumerate().map(|(i, p)| GeomWithData::new([p.x, p.y], i)).collect();
        Self { tree: RTree::bulk_load(points) }
    }

    /// Every quadrotor whose horizontal distance from `centre` is at most `radius`, in
    /// increasing index order.
    pub fn within(&self, centre: Vector3<f64>, radius: f64, out: &mut Vec<usize>) {
        out.clear();
        out.extend(self.tree.locate_within_distance([centre.x, centre.y], radius * radius).map(|g| g.data));
        out.sort_unstable();
    }
}

/// The horizontal radius R around an observer beyond which no quadrotor can pass the
/// screening bound `sd ≤ prune_sd` within reach `r` (see the module documentation).
pub fn candidate_radius(frustum: &Frustum, prune_sd: f64, r: f64) -> f64 {
    let s = prune_sd.max(0.0) + lipschitz(frustum) * r;
    let t = frustum.tan_half_x.hypot(frustum.tan_half_y);
    (frustum.far + s) * t + s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Scenario;
    use crate::geometry::{OcclusionMode, Query, Visibility};

    /// The bound holds against the exact occlusion-free signed distance at random points of
    /// the ball (the occlusion-aware one is larger still).
    #[test]
    fn lower_bound_holds_over_the_ball() {
        use rand::{RngExt, SeedableRng};
        let s = Scenario::default();
        let frustum = Frustum::from_settings(&s.sensor);
        let mut vis = Visibility::from_scenario(&s);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(13);
        let mut tight = 0;
        for _ in 0..20_000 {
            let rel =
                Vector3::new(rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0), rng.random_range(-4.0..1.0));
            let r = rng.random_range(0.0..0.8);
            let bound = signed_distance_lower_bound(&frustum, rel, r);
            let dir =
                Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
            let moved = rel + dir.normalize() * r * rng.random_range(0.0..1.0f64).cbrt();
            let cam = Vector3::new(0.0, 0.0, 4.0);
            let q = Query { camera: cam, observed: cam + moved, bodies: &[], skip: [usize::MAX; 2] };
            let sd = vis.signed_distance(&q, OcclusionMode::IgnoreOcclusions, f64::INFINITY).value;
            assert!(sd >= bound - 1e-12, "rel {rel:?}, r {r}: sd {sd} below the bound {bound}");
            if sd - bound < 0.2 {
                tight += 1;
            }
        }
        // Not vacuous: the bound is often within 0.2 m of the value it bounds.
        assert!(tight > 2_000, "{tight}");
    }

    #[test]
    fn index_finds_exactly_the_quadrotors_within_the_radius() {
        let p: Vec<Vector3<f64>> =
            (0..50).map(|i| Vector3::new((i % 7) as f64 * 0.4, (i / 7) as f64 * 0.3, 1.0)).collect();
        let idx = QuadrotorIndex::new(&p);
        let mut out = Vec::new();
        for c in [Vector3::new(0.0, 0.0, 3.0), Vector3::new(1.3, 0.9, 2.0)] {
            idx.within(c, 0.75, &mut out);
            let brute: Vec<usize> = (0..p.len()).filter(|&i| (p[i].xy() - c.xy()).norm() <= 0.75).collect();
            assert_eq!(out, brute);
            assert!(!brute.is_empty() && brute.len() < p.len());
        }
    }
}
