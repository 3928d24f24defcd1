//! When two quadrotor bodies overlap, and how far apart they are.
//!
//! A body is the horizontal convex polygon P (`quadrotor.body`) centred on the quadrotor, with
//! thickness h (`quadrotor.body_height`). Two bodies at p_i and p_j overlap exactly when the
//! relative position Δ = p_j − p_i lies in
//!
//! ```text
//! O = (P ⊕ −P) × (−h, h),        P ⊕ −P = { a − b : a, b ∈ P },
//! ```
//!
//! the Minkowski difference of the polygon with itself (for the default 0.3 m square, a 0.6 m
//! square) extruded to the open slab |Δz| < h. O is convex, so a quadrotor may fly directly
//! above another as long as |Δz| ≥ h, and every supporting half-space of O gives a linear
//! separation constraint that is exact on its side (the safety layer uses this).
//!
//! The Minkowski difference is the convex hull of the vertex differences, computed with `geo`.

use geo::{ConvexHull, MultiPoint, Point};
use nalgebra::{Vector2, Vector3};

use super::polygon::{ConvexPolygon, PolyFeature, convex_signed_distance, cross, nearest_boundary_point};
use crate::settings::Scenario;

/// The set O of relative positions at which two bodies overlap.
#[derive(Debug, Clone, PartialEq)]
pub struct SeparationShape {
    footprint: ConvexPolygon,
    half_height: f64,
}

/// The signed distance of a relative position to O, with what realises it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SeparationQuery {
    /// Euclidean distance to O when outside; minus the penetration depth when inside, metres.
    pub distance: f64,
    /// Unit normal of a supporting plane of O at `point`, pointing away from O: every Δ with
    /// nᵀ(Δ − point) > 0 is outside O, and nᵀ(Δ − point) = `distance` for the queried Δ.
    pub normal: Vector3<f64>,
    /// The nearest point of O's boundary (the exit point when inside).
    pub point: Vector3<f64>,
}

impl SeparationShape {
    /// The shape for bodies `body` of thickness `body_height` (≥ 0).
    pub fn new(body: &ConvexPolygon, body_height: f64) -> Self {
        let v = body.vertices();
        let diffs: MultiPoint<f64> =
            v.iter().flat_map(|a| v.iter().map(move |b| Point::new(a.x - b.x, a.y - b.y))).collect();
        let hull = diffs.convex_hull();
        let mut pts: Vec<Vector2<f64>> = hull.exterior().points().map(|p| Vector2::new(p.x(), p.y())).collect();
        pts.pop(); // geo closes the ring
        // Drop vertices on a straight edge (the hull of vertex differences has them, e.g. the
        // edge midpoints of a square's difference): a strictly convex polygon has none.
        let scale = pts.iter().map(|p| p.norm()).fold(0.0, f64::max).max(f64::MIN_POSITIVE);
        let mut k = 0;
        while pts.len() > 3 && k < pts.len() {
            let m = pts.len();
            let (a, b, c) = (pts[(k + m - 1) % m], pts[k], pts[(k + 1) % m]);
            if cross(b - a, c - b).abs() <= 1e-12 * scale * scale {
                pts.remove(k);
            } else {
                k += 1;
            }
        }
        let footprint = ConvexPolygon::new(pts).expect("the difference of a convex polygon with itself is convex");
        Self { footprint, half_height: body_height.max(0.0) }
    }

    /// The shape of a scenario's `[quadrotor]` body.
    pub fn from_scenario(s: &Scenario) -> Self {
        let body = ConvexPolygon::new(s.quadrotor.body.iter().map(|v| Vector2::new(v[0], v[1])).collect())
            .expect("a validated scenario has a convex body");
        Self::new(&body, s.quadrotor.body_height)
    }

    /// P ⊕ −P, counter-clockwise.
    pub fn footprint(&self) -> &ConvexPolygon {
        &self.footprint
    }

    /// h: bodies overlap only if their altitudes differ by less than this.
    pub fn half_height(&self) -> f64 {
        self.half_height
    }

    /// Whether two bodies whose centres differ by `delta` overlap (polygons intersecting,
    /// touching included, and |Δz| < h).
    pub fn overlaps(&self, delta: &Vector3<f64>) -> bool {
        delta.z.abs() < self.half_height && convex_signed_distance(self.footprint.vertices(), delta.xy()).0 <= 0.0
    }

    /// Signed distance of `delta` to O with a supporting plane (see [`SeparationQuery`]).
    pub fn query(&self, delta: &Vector3<f64>) -> SeparationQuery {
        let v = self.footprint.vertices();
        let d_xy = delta.xy();
        let (s_xy, feature) = convex_signed_distance(v, d_xy);
        let sign_z = if delta.z >= 0.0 { 1.0 } else { -1.0 };
        let s_z = delta.z.abs() - self.half_height;
        let up = Vector3::new(0.0, 0.0, sign_z);
        let near_xy = nearest_boundary_point(v, d_xy, feature);
        if s_xy > 0.0 {
            let c_z = delta.z.clamp(-self.half_height, self.half_height);
            let c = Vector3::new(near_xy.x, near_xy.y, c_z);
            let diff = delta - c;
            let distance = diff.norm();
            return SeparationQuery { distance, normal: diff / distance, point: c };
        }
        if s_z >= 0.0 {
            let c = Vector3::new(delta.x, delta.y, sign_z * self.half_height);
            return SeparationQuery { distance: s_z, normal: up, point: c };
        }
        // Inside: leave through the nearer face, the top/bottom or the nearest side.
        if s_z >= s_xy {
            let c = Vector3::new(delta.x, delta.y, sign_z * self.half_height);
            return SeparationQuery { distance: s_z, normal: up, point: c };
        }
        let i = match feature {
            PolyFeature::Edge(i) | PolyFeature::Vertex(i) => i,
        };
        let e = v[(i + 1) % v.len()] - v[i];
        let n_xy = Vector2::new(e.y, -e.x) / e.norm();
        let c_xy = d_xy - n_xy * s_xy;
        SeparationQuery {
            distance: s_xy,
            normal: Vector3::new(n_xy.x, n_xy.y, 0.0),
            point: Vector3::new(c_xy.x, c_xy.y, delta.z),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn square_difference_is_the_doubled_square() {
        let s = SeparationShape::new(&ConvexPolygon::square(0.3), 0.05);
        let v = s.footprint().vertices();
        assert_eq!(v.len(), 4, "{v:?}");
        for p in v {
            assert!((p.x.abs() - 0.3).abs() < 1e-12 && (p.y.abs() - 0.3).abs() < 1e-12, "{p:?}");
        }
    }

    #[test]
    fn distances_of_hand_made_cases() {
        let s = SeparationShape::new(&ConvexPolygon::square(0.3), 0.05);
        // Side by side, 0.5 m apart in x: 0.2 m beyond the 0.3 m half-width, normal +x.
        let q = s.query(&Vector3::new(0.5, 0.0, 0.0));
        assert!((q.distance - 0.2).abs() < 1e-12 && (q.normal - Vector3::x()).norm() < 1e-12);
        // Directly above at 0.25 m: 0.2 m above the slab, normal +z.
        let q = s.query(&Vector3::new(0.0, 0.1, 0.25));
        assert!((q.distance - 0.2).abs() < 1e-12 && (q.normal - Vector3::z()).norm() < 1e-12);
        // Beyond the corner edge (x and z): distance √(0.1² + 0.1²).
        let q = s.query(&Vector3::new(0.4, 0.0, -0.15));
        assert!((q.distance - 0.1f64.hypot(0.1)).abs() < 1e-12);
        // Inside, nearer the top face (0.01 m) than a side (0.2 m): exit upwards.
        let q = s.query(&Vector3::new(0.1, 0.0, 0.04));
        assert!((q.distance + 0.01).abs() < 1e-12 && (q.normal - Vector3::z()).norm() < 1e-12);
        assert!(s.overlaps(&Vector3::new(0.1, 0.0, 0.04)));
        // Inside, nearer a side: exit along −y.
        let q = s.query(&Vector3::new(0.0, -0.29, 0.0));
        assert!((q.distance + 0.01).abs() < 1e-12 && (q.normal + Vector3::y()).norm() < 1e-12);
        // Touching polygons at equal altitude overlap; a body exactly h above does not.
        assert!(s.overlaps(&Vector3::new(0.3, 0.3, 0.0)));
        assert!(!s.overlaps(&Vector3::new(0.0, 0.0, 0.05)));
    }
}
