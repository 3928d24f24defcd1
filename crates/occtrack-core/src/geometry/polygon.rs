//! Convex polygons: the quadrotor body, the footprint and the shadows, and the signed distance
//! of a point to a convex polygon.
//!
//! This is not clipping: boolean operations between polygons are done by `geo` (see
//! [`super::visibility`]). A convex polygon's signed distance is a handful of cross products,
//! needed on the allocation-free fast path.

use nalgebra::Vector2;

/// 2D cross product a × b.
#[inline]
pub fn cross(a: Vector2<f64>, b: Vector2<f64>) -> f64 {
    a.x * b.y - a.y * b.x
}

/// A convex polygon with counter-clockwise vertices.
#[derive(Debug, Clone, PartialEq)]
pub struct ConvexPolygon {
    vertices: Vec<Vector2<f64>>,
}

impl ConvexPolygon {
    /// Validates `vertices` (at least 3, finite, convex, non-zero area; consecutive duplicates
    /// and collinear vertices are rejected) and stores them counter-clockwise.
    pub fn new(mut vertices: Vec<Vector2<f64>>) -> Result<Self, String> {
        if vertices.len() < 3 {
            return Err(format!("a polygon needs at least 3 vertices, got {}", vertices.len()));
        }
        if vertices.iter().any(|v| !v.x.is_finite() || !v.y.is_finite()) {
            return Err("vertices must be finite".into());
        }
        let m = vertices.len();
        let area2: f64 = (0..m).map(|i| cross(vertices[i], vertices[(i + 1) % m])).sum();
        if area2.abs() < 1e-12 {
            return Err("the polygon has zero area".into());
        }
        if area2 < 0.0 {
            vertices.reverse();
        }
        for i in 0..m {
            let (a, b, c) = (vertices[i], vertices[(i + 1) % m], vertices[(i + 2) % m]);
            if cross(b - a, c - b) <= 1e-12 {
                return Err(format!("the polygon is not strictly convex at vertex {}", (i + 1) % m));
            }
        }
        // Strict convexity at every vertex plus a total turn of 2π (a simple polygon): check the
        // winding by summing exterior angles.
        let turn: f64 = (0..m)
            .map(|i| {
                let (a, b, c) = (vertices[i], vertices[(i + 1) % m], vertices[(i + 2) % m]);
                let (u, v) = (b - a, c - b);
                cross(u, v).atan2(u.dot(&v))
            })
            .sum();
        // A NaN turn (overflowing coordinates) is rejected as well.
        if turn.is_nan() || (turn - std::f64::consts::TAU).abs() > 1e-6 {
            return Err("the polygon is self-intersecting".into());
        }
        Ok(Self { vertices })
    }

    /// An axis-aligned square of side `side` centred at the origin.
    pub fn square(side: f64) -> Self {
        let h = side / 2.0;
        Self::new(vec![Vector2::new(-h, -h), Vector2::new(h, -h), Vector2::new(h, h), Vector2::new(-h, h)])
            .expect("a square with side > 0 is convex")
    }

    /// Counter-clockwise vertices.
    pub fn vertices(&self) -> &[Vector2<f64>] {
        &self.vertices
    }
}

/// Which boundary feature of a convex polygon is nearest to a point.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PolyFeature {
    /// The edge from vertex i to vertex i+1 (the nearest point is inside the edge).
    Edge(usize),
    /// Vertex i.
    Vertex(usize),
}

/// Signed distance of `p` to the convex polygon with counter-clockwise `vertices` (negative
/// inside), and the boundary feature that realises it.
pub fn convex_signed_distance(vertices: &[Vector2<f64>], p: Vector2<f64>) -> (f64, PolyFeature) {
    let m = vertices.len();
    let mut max_out = f64::NEG_INFINITY;
    let mut max_edge = 0;
    let mut best = (f64::INFINITY, PolyFeature::Vertex(0));
    for i in 0..m {
        let a = vertices[i];
        let b = vertices[(i + 1) % m];
        let e = b - a;
        let len2 = e.norm_squared();
        let w = p - a;
        // Outward distance to the edge's line (interior is on the left of a CCW edge).
        let out = -cross(e, w) / len2.sqrt();
        if out > max_out {
            max_out = out;
            max_edge = i;
        }
        let t = w.dot(&e) / len2;
        let (d, f) = if t <= 0.0 {
            (w.norm(), PolyFeature::Vertex(i))
        } else if t >= 1.0 {
            ((p - b).norm(), PolyFeature::Vertex((i + 1) % m))
        } else {
            (out.abs(), PolyFeature::Edge(i))
        };
        if d < best.0 {
            best = (d, f);
        }
    }
    if max_out <= 0.0 { (max_out, PolyFeature::Edge(max_edge)) } else { best }
}

/// The point of the polygon's boundary at `feature` nearest to `p`.
pub fn nearest_boundary_point(vertices: &[Vector2<f64>], p: Vector2<f64>, feature: PolyFeature) -> Vector2<f64> {
    match feature {
        PolyFeature::Vertex(i) => vertices[i],
        PolyFeature::Edge(i) => {
            let a = vertices[i];
            let b = vertices[(i + 1) % vertices.len()];
            let e = b - a;
            a + e * ((p - a).dot(&e) / e.norm_squared()).clamp(0.0, 1.0)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unit_square_distances() {
        let sq = ConvexPolygon::new(vec![
            Vector2::new(0.0, 0.0),
            Vector2::new(1.0, 0.0),
            Vector2::new(1.0, 1.0),
            Vector2::new(0.0, 1.0),
        ])
        .unwrap();
        let v = sq.vertices();
        // Inside, nearest edge x = 1 at distance 0.1.
        let (d, f) = convex_signed_distance(v, Vector2::new(0.9, 0.5));
        assert!((d + 0.1).abs() < 1e-15 && f == PolyFeature::Edge(1));
        // Outside beyond the corner (1, 1): distance √2·0.5.
        let (d, f) = convex_signed_distance(v, Vector2::new(1.5, 1.5));
        assert!((d - 0.5f64.hypot(0.5)).abs() < 1e-15 && f == PolyFeature::Vertex(2));
        // Outside next to the bottom edge.
        let (d, f) = convex_signed_distance(v, Vector2::new(0.3, -2.0));
        assert!((d - 2.0).abs() < 1e-15 && f == PolyFeature::Edge(0));
    }

    #[test]
    fn rejects_bad_polygons() {
        assert!(ConvexPolygon::new(vec![Vector2::new(0.0, 0.0), Vector2::new(1.0, 0.0)]).is_err());
        assert!(
            ConvexPolygon::new(vec![Vector2::new(0.0, 0.0), Vector2::new(1.0, 0.0), Vector2::new(2.0, 0.0)]).is_err()
        );
        let star: Vec<_> = (0..5)
            .map(|i| {
                let a = i as f64 * 4.0 * std::f64::consts::PI / 5.0;
                Vector2::new(a.cos(), a.sin())
            })
            .collect();
        assert!(ConvexPolygon::new(star).is_err());
    }
}
