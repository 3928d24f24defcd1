//! The overlap set of two bodies against an independent computation with `geo`: two bodies
//! overlap exactly when their polygons intersect (geo's `Intersects`) and their altitudes differ
//! by less than the body height, and the distance to the overlap set is the polygons' distance
//! (geo's `Euclidean` distance between the two placed polygons) combined with the vertical gap.

use geo::{Distance, Euclidean, Intersects, LineString, Polygon};
use nalgebra::{Vector2, Vector3};
use occtrack_core::geometry::{ConvexPolygon, SeparationShape};
use proptest::prelude::*;

/// A convex body: a regular polygon with `k` vertices, circumradius `r`, rotated by `phi`,
/// stretched along x by `sx`.
fn body(k: usize, r: f64, phi: f64, sx: f64) -> ConvexPolygon {
    let v = (0..k)
        .map(|i| {
            let a = phi + std::f64::consts::TAU * i as f64 / k as f64;
            Vector2::new(sx * r * a.cos(), r * a.sin())
        })
        .collect();
    ConvexPolygon::new(v).unwrap()
}

fn placed(b: &ConvexPolygon, c: Vector2<f64>) -> Polygon<f64> {
    Polygon::new(LineString::from(b.vertices().iter().map(|v| (v.x + c.x, v.y + c.y)).collect::<Vec<_>>()), vec![])
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 500, ..ProptestConfig::default() })]

    #[test]
    fn overlap_and_distance_match_geo(
        k in 3usize..9, r in 0.05f64..0.5, phi in 0.0f64..6.3, sx in 0.5f64..2.0, h in 0.0f64..0.2,
        dx in -1.5f64..1.5, dy in -1.5f64..1.5, dz in -0.5f64..0.5,
    ) {
        let b = body(k, r, phi, sx);
        let shape = SeparationShape::new(&b, h);
        let delta = Vector3::new(dx, dy, dz);
        let (p, q) = (placed(&b, Vector2::zeros()), placed(&b, Vector2::new(dx, dy)));
        let expected_overlap = dz.abs() < h && p.intersects(&q);
        let gap_xy: f64 = Euclidean.distance(&p, &q);
        // Skip configurations within round-off of touching, where the two computations may
        // legitimately disagree on the boundary.
        prop_assume!(gap_xy > 1e-9 || !p.intersects(&q) || (dz.abs() - h).abs() > 1e-9);
        prop_assert_eq!(shape.overlaps(&delta), expected_overlap);
        let query = shape.query(&delta);
        if !expected_overlap {
            let gap_z = (dz.abs() - h).max(0.0);
            let expected = gap_xy.hypot(gap_z);
            prop_assert!((query.distance - expected).abs() < 1e-9, "{} vs {}", query.distance, expected);
        } else {
            prop_assert!(query.distance <= 0.0);
        }
        // The supporting plane separates O: points of O are on its non-positive side, and the
        // queried point is at `distance` along the normal.
        prop_assert!((query.normal.norm() - 1.0).abs() < 1e-12);
        prop_assert!((query.normal.dot(&(delta - query.point)) - query.distance).abs() < 1e-9);
        for v in shape.footprint().vertices() {
            for z in [-h, h] {
                let corner = Vector3::new(v.x, v.y, z);
                prop_assert!(query.normal.dot(&(corner - query.point)) <= 1e-9);
            }
        }
    }
}

#[test]
fn guard_the_property_test_exercises_both_outcomes() {
    // The generator above must produce overlapping and separate configurations alike: count
    // them on a grid of the same ranges.
    let b = body(4, 0.2, 0.3, 1.0);
    let shape = SeparationShape::new(&b, 0.05);
    let (mut inside, mut outside) = (0, 0);
    for i in -10..=10 {
        for j in -10..=10 {
            for dz in [-0.04, 0.0, 0.3] {
                let d = Vector3::new(i as f64 * 0.05, j as f64 * 0.05, dz);
                if shape.overlaps(&d) { inside += 1 } else { outside += 1 }
            }
        }
    }
    assert!(inside > 100 && outside > 100, "inside {inside}, outside {outside}");
}
