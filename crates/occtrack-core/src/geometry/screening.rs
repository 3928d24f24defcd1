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
//! horizontal part to the footprint rectangle of half-widths d·(tan ½fov_x, tan ½fov_y) (for
//! d > 0; for d ≤ 0 the apex rule's ρ = ‖Δ_xy‖, or nothing under the depth rule). s_depth is
//! 1-Lipschitz in Δ; for d > 0, s_f is L-Lipschitz with L = √(1 + tan² ½fov_x + tan² ½fov_y)
//! (a horizontal move of ε changes it by ≤ ε, a change of depth ε by ≤ ε·√(tan² + tan²), and
//! Cauchy–Schwarz). Over the horizon every quadrotor moves at most ρ_k = k·Δt·u_max·√3 from
//! where zero controls leave it (the target's predicted mean does not depend on the controls),
//! so over the ball of radius r_k (ρ_k, or 2ρ_k when both ends of the pair move):
//!
//! ```text
//! min sd ≥ max(s_depth(d⁰) − r_k,  s_f(Δ⁰) − L·r_k)                   if d⁰ − r_k > 0
//! min sd ≥ max(s_depth(d⁰) − r_k,  ‖Δ⁰_xy‖ − r_k − max(d⁰ + r_k, 0)·T)  otherwise (apex rule)
//! ```
//!
//! with T = √(tan² ½fov_x + tan² ½fov_y): a point of the ball at depth d' ≤ 0 has sd ≥ its
//! ρ' ≥ ‖Δ⁰_xy‖ − r_k, and one at 0 < d' ≤ d⁰ + r_k has s_f ≥ ρ' − d'·T (the footprint's
//! half-diagonal is d'·T).
//!
//! A pair whose bound exceeds sd_p at every step is skipped: the propagation would have
//! skipped it at every evaluation, so the screened cost and gradient equal the full ones
//! exactly (a test compares them bit for bit).
//!
//! **Spatial index.** Quadrotor-to-quadrotor pairs are the n² part. A quadrotor at horizontal
//! distance ρ from the observer's axis has s_f ≥ ρ − half-diagonal of the footprint, so only
//! quadrotors within R = (far + S)·T + S, S = the largest sd_p + L·r_H, of the observer can
//! pass; an R-tree (`rstar`, as geo uses) finds them in O(log n + found). Under the depth rule
//! a point that may be at or above the observer (d ≤ r) has only the depth term near − d,
//! whatever its horizontal distance, so the quadrotors in the altitude band
//! [z − r, z + sd_p + r − near] are candidates too (binary search on the sorted altitudes);
//! under the apex rule (the default) the radius alone decides. Screening costs
//! O(n log n + candidates · H) instead of O(n² · H).

use nalgebra::{Vector2, Vector3};
use rstar::RTree;
use rstar::primitives::GeomWithData;

use super::camera::Frustum;
use super::polygon::convex_signed_distance;
use crate::settings::AboveCamera;

/// A lower bound of the signed distance of relative position `rel` (observed − observer)
/// over the ball of radius `r` around it, under the rule `above` for points level with or
/// above the camera (see the module documentation).
pub fn signed_distance_lower_bound(frustum: &Frustum, above: AboveCamera, rel: Vector3<f64>, r: f64) -> f64 {
    let d = -rel.z;
    let depth = frustum.depth_signed_distance(d) - r;
    if d - r <= 0.0 {
        return match above {
            AboveCamera::Depth => depth,
            AboveCamera::Apex => depth.max(rel.xy().norm() - r - (d + r).max(0.0) * half_diagonal_slope(frustum)),
        };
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

/// T = √(tan² ½fov_x + tan² ½fov_y): the footprint's half-diagonal per metre of depth.
pub fn half_diagonal_slope(frustum: &Frustum) -> f64 {
    frustum.tan_half_x.hypot(frustum.tan_half_y)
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
/// screening bound `sd ≤ prune_sd` within reach `r` (see the module documentation): the
/// larger of the footprint case's (far + S)·T + S, S = sd_p + L·r (a pass needs
/// d ≤ far + sd_p + r and ‖Δ_xy‖ ≤ S + d·T), and the apex case's sd_p + r + 2r·T.
pub fn candidate_radius(frustum: &Frustum, prune_sd: f64, r: f64) -> f64 {
    let sd_p = prune_sd.max(0.0);
    let s = sd_p + lipschitz(frustum) * r;
    let t = half_diagonal_slope(frustum);
    ((frustum.far + s) * t + s).max(sd_p + r + 2.0 * r * t)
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
        for rule in [AboveCamera::Apex, AboveCamera::Depth] {
            lower_bound_holds_over_the_ball_with(rule);
        }
    }

    fn lower_bound_holds_over_the_ball_with(rule: AboveCamera) {
        use rand::{RngExt, SeedableRng};
        let s = Scenario::default();
        let frustum = Frustum::from_settings(&s.sensor);
        let mut vis = Visibility::from_scenario(&s).with_above_camera(rule);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(13);
        let (mut tight, mut tight_above) = (0, 0);
        for _ in 0..20_000 {
            let rel =
                Vector3::new(rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0), rng.random_range(-4.0..1.0));
            let r = rng.random_range(0.0..0.8);
            let bound = signed_distance_lower_bound(&frustum, rule, rel, r);
            let dir =
                Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
            let moved = rel + dir.normalize() * r * rng.random_range(0.0..1.0f64).cbrt();
            let cam = Vector3::new(0.0, 0.0, 4.0);
            let q = Query { camera: cam, observed: cam + moved, bodies: &[], skip: [usize::MAX; 2] };
            let sd = vis.signed_distance(&q, OcclusionMode::IgnoreOcclusions, f64::INFINITY).value;
            assert!(sd >= bound - 1e-12, "{rule:?}, rel {rel:?}, r {r}: sd {sd} below the bound {bound}");
            if sd - bound < 0.2 {
                tight += 1;
                if -rel.z - r <= 0.0 && rel.xy().norm() > 1.0 {
                    tight_above += 1;
                }
            }
        }
        // Not vacuous: the bound is often within 0.2 m of the value it bounds, also for balls
        // reaching above the camera away from its axis (where the two rules differ).
        assert!(tight > 2_000, "{rule:?}: {tight}");
        assert!(tight_above > 100, "{rule:?}: {tight_above}");
    }

    /// Every relative position whose bound passes lies within the candidate radius.
    #[test]
    fn candidate_radius_contains_every_passing_position() {
        let frustum = Frustum::from_settings(&Scenario::default().sensor);
        let (sd_p, r) = (0.46, 0.7);
        for rule in [AboveCamera::Apex, AboveCamera::Depth] {
            let radius = candidate_radius(&frustum, sd_p, r);
            let (mut passing, mut outside) = (0, 0);
            for ix in -60..=60 {
                for iz in -30..=10 {
                    let rel = Vector3::new(ix as f64 * 0.1, 0.3, iz as f64 * 0.15);
                    if signed_distance_lower_bound(&frustum, rule, rel, r) <= sd_p {
                        passing += 1;
                        if rel.xy().norm() > radius {
                            assert_eq!(rule, AboveCamera::Depth, "{rel:?} passes outside {radius}");
                            outside += 1;
                        }
                    }
                }
            }
            assert!(passing > 100, "{passing}");
            // Under the depth rule points above the camera pass at any distance: the reason
            // for its altitude band.
            assert_eq!(outside > 0, rule == AboveCamera::Depth, "{rule:?}: {outside}");
        }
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
