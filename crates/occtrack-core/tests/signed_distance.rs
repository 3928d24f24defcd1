//! Signed distance (MODEL.md §4): analytic cases, an independent brute-force reference for the
//! boolean-operation path, agreement of the fast paths with the boolean path, continuity, and
//! the gradient against finite differences.

use nalgebra::{Vector2, Vector3};
use occtrack_core::geometry::polygon::convex_signed_distance;
use occtrack_core::geometry::{
    ConvexPolygon, FeatureKind, Frustum, NO_OCCLUDER, OcclusionMode, Query, SdPath, SignedDistance, Visibility,
};
use occtrack_core::settings::{AboveCamera, SensorSettings};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn vis() -> Visibility {
    Visibility::new(Frustum::from_settings(&SensorSettings::default()), ConvexPolygon::square(0.3))
}

fn sd(v: &mut Visibility, cam: [f64; 3], obs: [f64; 3], bodies: &[[f64; 3]], skip: [usize; 2]) -> SignedDistance {
    let bodies: Vec<Vector3<f64>> = bodies.iter().map(|b| Vector3::from(*b)).collect();
    let q = Query { camera: cam.into(), observed: obs.into(), bodies: &bodies, skip };
    v.signed_distance(&q, OcclusionMode::Occluding, f64::INFINITY)
}

const NONE: [usize; 2] = [NO_OCCLUDER, NO_OCCLUDER];
// Default sensor: fov 50° × 40°.
fn tx() -> f64 {
    25f64.to_radians().tan()
}
fn ty() -> f64 {
    20f64.to_radians().tan()
}

fn close(a: f64, b: f64, what: &str) {
    assert!((a - b).abs() < 1e-12, "{what}: got {a}, expected {b}");
}

#[test]
fn point_on_axis_without_bodies() {
    let mut v = vis();
    // d = 2: the nearest footprint edge is the y one at 2·tan 20°; depth term −1.
    close(sd(&mut v, [0.0, 0.0, 4.0], [0.0, 0.0, 2.0], &[], NONE).value, -2.0 * ty(), "d = 2");
    // d = 2.5: the far plane is nearer (−0.5) than the footprint edge (−0.91).
    let r = sd(&mut v, [0.0, 0.0, 4.0], [0.0, 0.0, 1.5], &[], NONE);
    close(r.value, -0.5, "d = 2.5");
    assert!(matches!(r.feature.kind, FeatureKind::Depth { far: true }));
}

#[test]
fn point_on_axis_behind_a_body() {
    let mut v = vis();
    // Body at z = 3 between camera (z = 4) and point (z = 1.5): shadow scale 2.5/1, half-width
    // 0.375 centred on the axis: the point must move 0.375 to be visible.
    close(sd(&mut v, [0.0, 0.0, 4.0], [0.0, 0.0, 1.5], &[[0.0, 0.0, 3.0]], NONE).value, 0.375, "centred");
    // Body shifted by 0.1: shadow x-range [−0.125, 0.625], nearest visible x = −0.125.
    close(sd(&mut v, [0.0, 0.0, 4.0], [0.0, 0.0, 1.5], &[[0.1, 0.0, 3.0]], NONE).value, 0.125, "shifted");
    // The same body does not occlude when it is the observer's or the observed one's.
    let r = sd(&mut v, [0.0, 0.0, 4.0], [0.0, 0.0, 1.5], &[[0.0, 0.0, 3.0]], [0, NO_OCCLUDER]);
    close(r.value, -0.5, "own body skipped");
    // Bodies level with the point or level with / above the camera do not occlude.
    close(sd(&mut v, [0.0, 0.0, 4.0], [0.0, 0.0, 1.5], &[[0.0, 0.0, 1.5]], NONE).value, -0.5, "level with point");
    close(sd(&mut v, [0.0, 0.0, 4.0], [0.0, 0.0, 1.5], &[[0.0, 0.0, 4.0]], NONE).value, -0.5, "level with camera");
    close(sd(&mut v, [0.0, 0.0, 4.0], [0.0, 0.0, 1.5], &[[0.0, 0.0, 1.0]], NONE).value, -0.5, "below point");
}

#[test]
fn visible_point_next_to_a_shadow() {
    let mut v = vis();
    // Shadow x-range [0.125, 0.875] (body at x = 0.2): the visible point at the origin is 0.125
    // from the shadow, nearer than any footprint edge or the far plane.
    close(sd(&mut v, [0.0, 0.0, 4.0], [0.0, 0.0, 1.5], &[[0.2, 0.0, 3.0]], NONE).value, -0.125, "fast path");
}

#[test]
fn point_outside_the_footprint() {
    let mut v = vis();
    // d = 2, footprint half-widths (2 tan 25°, 2 tan 20°).
    close(sd(&mut v, [0.0, 0.0, 4.0], [2.0, 0.0, 2.0], &[], NONE).value, 2.0 - 2.0 * tx(), "edge");
    let (ex, ey) = (2.0 - 2.0 * tx(), 2.0 - 2.0 * ty());
    close(sd(&mut v, [0.0, 0.0, 4.0], [2.0, 2.0, 2.0], &[], NONE).value, ex.hypot(ey), "corner");
}

#[test]
fn beyond_max_range_inside_near_plane_and_above() {
    let mut v = vis();
    // Depth 3.5 > far = 3.
    close(sd(&mut v, [0.0, 0.0, 4.0], [0.0, 0.0, 0.5], &[], NONE).value, 0.5, "beyond far");
    // The paper: the global camera at 4 m cannot see the ground target (depth 4: sd = 1).
    close(sd(&mut v, [0.0, 0.0, 4.0], [0.0, 0.0, 0.0], &[], NONE).value, 1.0, "ground");
    // Depth 0.2 < near = 0.3.
    close(sd(&mut v, [0.0, 0.0, 4.0], [0.0, 0.0, 3.8], &[], NONE).value, 0.1, "inside near");
    // Above the camera: sd = s_depth = near − d.
    let r = sd(&mut v, [0.0, 0.0, 4.0], [0.0, 0.0, 4.5], &[], NONE);
    close(r.value, 0.8, "above");
    assert_eq!(r.path, SdPath::AboveCamera);
}

#[test]
fn above_the_camera_the_apex_rule_adds_the_horizontal_distance() {
    // Analytic: camera at (0, 0, 4), point 2 m to the side. Apex rule: max(near − d, ρ); the
    // depth rule keeps near − d whatever ρ.
    let cam = [0.0, 0.0, 4.0];
    let mut apex = vis();
    let mut depth = vis().with_above_camera(AboveCamera::Depth);
    let r = sd(&mut apex, cam, [2.0, 0.0, 4.5], &[], NONE);
    close(r.value, 2.0, "apex, 0.5 m above");
    assert_eq!(r.path, SdPath::AboveCamera);
    close(sd(&mut depth, cam, [2.0, 0.0, 4.5], &[], NONE).value, 0.8, "depth rule");
    // Close to the axis the depth term still decides under both rules.
    close(sd(&mut apex, cam, [0.3, 0.4, 4.5], &[], NONE).value, 0.8, "apex, near the axis");
    // Level with the camera: ρ = 2 under the apex rule, near = 0.3 under the depth rule.
    close(sd(&mut apex, cam, [1.2, 1.6, 4.0], &[], NONE).value, 2.0, "apex, level");
    close(sd(&mut depth, cam, [1.2, 1.6, 4.0], &[], NONE).value, 0.3, "depth, level");
}

#[test]
fn the_apex_rule_is_continuous_across_the_camera_plane_and_the_depth_rule_is_not() {
    // Just below the camera plane the footprint has half-widths d·tan → 0, so sd → ρ; the
    // apex rule continues that, the depth rule jumps to near.
    let cam = Vector3::new(0.2, -0.1, 3.0);
    let mut rng = ChaCha8Rng::seed_from_u64(41);
    let (mut apex, mut depth) = (vis(), vis().with_above_camera(AboveCamera::Depth));
    let mut jumps = 0;
    for _ in 0..500 {
        let a: f64 = rng.random_range(0.0..std::f64::consts::TAU);
        let rho: f64 = rng.random_range(0.0..4.0);
        let o = Vector3::new(cam.x + rho * a.cos(), cam.y + rho * a.sin(), cam.z);
        let eps = 1e-7;
        let at = |v: &mut Visibility, dz: f64| {
            let q = Query { camera: cam, observed: o + Vector3::new(0.0, 0.0, dz), bodies: &[], skip: NONE };
            v.signed_distance(&q, OcclusionMode::Occluding, f64::INFINITY).value
        };
        let (below, above) = (at(&mut apex, -eps), at(&mut apex, eps));
        assert!((below - above).abs() < 1e-6, "ρ {rho}: {below} below, {above} above");
        if (at(&mut depth, -eps) - at(&mut depth, eps)).abs() > 0.1 {
            jumps += 1;
        }
    }
    // Not vacuous: the depth rule jumps wherever ρ is not close to near.
    assert!(jumps > 350, "{jumps}");
}

#[test]
fn apex_gradient_matches_finite_differences() {
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let mut v = vis();
    let h = 1e-6;
    let mut compared = 0;
    for _ in 0..300 {
        let cam = Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), 2.0);
        let obs =
            cam + Vector3::new(rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0), rng.random_range(0.01..1.0));
        let q = Query { camera: cam, observed: obs, bodies: &[], skip: NONE };
        let r = v.signed_distance(&q, OcclusionMode::Occluding, f64::INFINITY);
        if !matches!(r.feature.kind, FeatureKind::Vertex(_)) {
            continue;
        }
        let g = v.gradient(&r, &q);
        for idx in 0..6 {
            let eval = |delta: f64| {
                let (mut c, mut o) = (cam, obs);
                if idx < 3 {
                    c[idx] += delta
                } else {
                    o[idx - 3] += delta
                }
                vis().signed_distance(&Query { camera: c, observed: o, ..q }, OcclusionMode::Occluding, f64::INFINITY)
            };
            let fd = (eval(h).value - eval(-h).value) / (2.0 * h);
            let an = if idx < 3 { g.camera[idx] } else { g.observed[idx - 3] };
            assert!((fd - an).abs() < 1e-6, "coordinate {idx}: analytic {an}, finite difference {fd}");
            compared += 1;
        }
    }
    assert!(compared > 600, "{compared}");
}

#[test]
fn overlapping_shadows_do_not_cancel() {
    let mut v = vis();
    // Shadows x ∈ [−0.125, 0.625] and [−0.625, 0.125], y ∈ [−0.375, 0.375]; their overlap
    // contains the point. With an even-odd fill the overlap would wrongly be visible. The union
    // is [−0.625, 0.625] × [−0.375, 0.375]: nearest visible point 0.375 away (along y).
    let bodies = [[0.1, 0.0, 3.0], [-0.1, 0.0, 3.0]];
    let r = sd(&mut v, [0.0, 0.0, 4.0], [0.0, 0.0, 1.5], &bodies, NONE);
    close(r.value, 0.375, "overlap");
    assert_eq!(r.path, SdPath::Polygon);
    // Inside only the first shadow, at x = 0.5: the exit at x = 0.625 is 0.125 away.
    close(sd(&mut v, [0.0, 0.0, 4.0], [0.5, 0.0, 1.5], &bodies, NONE).value, 0.125, "one shadow");
    // Shadows at different scales: body at z = 2 (scale 2.5/2 = 1.25, half 0.1875) inside the
    // shadow of body at z = 3 (half 0.375): the union is the larger square.
    let r = sd(&mut v, [0.0, 0.0, 4.0], [0.0, 0.0, 1.5], &[[0.0, 0.0, 3.0], [0.0, 0.0, 2.0]], NONE);
    close(r.value, 0.375, "nested");
}

#[test]
fn nearest_visible_point_at_a_crossing() {
    let mut v = vis();
    // Camera (0,0,4), point (1.5, 0, 2) outside the footprint (half-widths 2·tan25°, 2·tan20°).
    // A body at (0.4, 0, 3) casts the shadow [0.5, 1.1] × [−0.3, 0.3] over the footprint's
    // right edge, so the nearest visible point is where that edge meets the shadow's edge
    // y = ±0.3.
    let r = sd(&mut v, [0.0, 0.0, 4.0], [1.5, 0.0, 2.0], &[[0.4, 0.0, 3.0]], NONE);
    let expected = (1.5 - 2.0 * tx()).hypot(0.3);
    close(r.value, expected, "crossing");
    assert!(matches!(r.feature.kind, FeatureKind::Crossing(_)), "{:?}", r.feature);
}

#[test]
fn shadows_covering_the_footprint() {
    let mut v = vis();
    // A body just below the camera: shadow half-width 0.15·2/0.1 = 3 covers the footprint
    // (half-widths < 1). Documented choice: max(dist(o, F), dist(o, ℝ² ∖ shadows)) = 3.
    let r = sd(&mut v, [0.0, 0.0, 4.0], [0.0, 0.0, 2.0], &[[0.0, 0.0, 3.9]], NONE);
    assert_eq!(r.path, SdPath::FullyShadowed);
    close(r.value, 3.0, "covered, inside");
    // Outside the footprint (1.57 from it) and 0.5 inside the shadow's edge: the larger wins.
    let r = sd(&mut v, [0.0, 0.0, 4.0], [2.5, 0.0, 2.0], &[[0.0, 0.0, 3.9]], NONE);
    close(r.value, 2.5 - 2.0 * tx(), "covered, outside footprint");
    // Near the shadow's edge but inside the footprint's x-range: the shadow term.
    let r = sd(&mut v, [0.0, 0.0, 4.0], [0.0, 0.5, 2.0], &[[0.0, 0.0, 3.9]], NONE);
    close(r.value, 2.5, "covered, shadow term");
    assert!(r.value > 0.0 && r.value.is_finite());
}

#[test]
fn ignoring_occlusions_uses_the_frustum_only() {
    let mut v = vis();
    let bodies: Vec<Vector3<f64>> = vec![Vector3::new(0.0, 0.0, 3.0)];
    let q = Query {
        camera: Vector3::new(0.0, 0.0, 4.0),
        observed: Vector3::new(0.0, 0.0, 1.5),
        bodies: &bodies,
        skip: NONE,
    };
    close(v.signed_distance(&q, OcclusionMode::IgnoreOcclusions, f64::INFINITY).value, -0.5, "no occlusion");
}

// ---------------------------------------------------------------------------------------------
// Random scenes.

struct RandomScene {
    cam: Vector3<f64>,
    obs: Vector3<f64>,
    bodies: Vec<Vector3<f64>>,
}

fn random_scene(rng: &mut ChaCha8Rng) -> RandomScene {
    let cam = Vector3::new(rng.random_range(-0.5..0.5), rng.random_range(-0.5..0.5), rng.random_range(2.5..4.0));
    let obs = Vector3::new(rng.random_range(-1.2..1.2), rng.random_range(-1.2..1.2), rng.random_range(0.0..2.0));
    let n = rng.random_range(0..5);
    let bodies = (0..n)
        .map(|_| {
            // Mostly near the line of sight so that shadows matter.
            let s: f64 = rng.random_range(0.05..0.95);
            let along = cam + (obs - cam) * s;
            let jitter = Vector2::new(rng.random_range(-0.35..0.35), rng.random_range(-0.35..0.35));
            Vector3::new(along.x + jitter.x, along.y + jitter.y, along.z)
        })
        .collect();
    RandomScene { cam, obs, bodies }
}

/// Independent reference for a point outside the visible region: the boundary of V lies on the
/// footprint's and the shadows' edges; split every edge at its crossings with all others, keep
/// the pieces whose midpoint is in the closed footprint and outside every open shadow, and take
/// the nearest piece. No `geo`, no fast path.
fn brute_force_outside_distance(frustum: &Frustum, body: &ConvexPolygon, s: &RandomScene) -> Option<f64> {
    let d = s.cam.z - s.obs.z;
    if d <= 0.0 {
        return None;
    }
    let c = s.cam.xy();
    let h = frustum.half_widths(d);
    let fp = vec![
        c + Vector2::new(-h.x, -h.y),
        c + Vector2::new(h.x, -h.y),
        c + Vector2::new(h.x, h.y),
        c + Vector2::new(-h.x, h.y),
    ];
    let shadows: Vec<Vec<Vector2<f64>>> = s
        .bodies
        .iter()
        .filter(|p| s.obs.z < p.z && p.z < s.cam.z)
        .map(|p| {
            let l = d / (s.cam.z - p.z);
            body.vertices().iter().map(|b| c + (p.xy() + b - c) * l).collect()
        })
        .collect();
    let mut edges = Vec::new();
    for poly in std::iter::once(&fp).chain(shadows.iter()) {
        for i in 0..poly.len() {
            edges.push((poly[i], poly[(i + 1) % poly.len()]));
        }
    }
    let in_v = |p: Vector2<f64>| {
        convex_signed_distance(&fp, p).0 <= 1e-12 && shadows.iter().all(|sh| convex_signed_distance(sh, p).0 >= -1e-12)
    };
    let o = s.obs.xy();
    if in_v(o) {
        return None;
    }
    let cross = |a: Vector2<f64>, b: Vector2<f64>| a.x * b.y - a.y * b.x;
    let mut best = f64::INFINITY;
    for &(a, b) in &edges {
        let e = b - a;
        let mut ts = vec![0.0, 1.0];
        for &(p, q) in &edges {
            let f = q - p;
            let den = cross(e, f);
            if den.abs() < 1e-14 {
                continue;
            }
            let t = cross(p - a, f) / den;
            let u = cross(p - a, e) / den;
            if (0.0..=1.0).contains(&t) && (0.0..=1.0).contains(&u) {
                ts.push(t);
            }
        }
        ts.sort_by(f64::total_cmp);
        for w in ts.windows(2) {
            if w[1] - w[0] < 1e-12 {
                continue;
            }
            let (pa, pb) = (a + e * w[0], a + e * w[1]);
            if in_v((pa + pb) / 2.0) {
                let f = pb - pa;
                let t = ((o - pa).dot(&f) / f.norm_squared()).clamp(0.0, 1.0);
                best = best.min((o - (pa + f * t)).norm());
            }
        }
    }
    best.is_finite().then_some(best)
}

#[test]
fn boolean_path_matches_an_independent_brute_force() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut v = vis();
    v.force_polygon = true;
    let frustum = *v.frustum();
    let body = v.body().clone();
    let mut compared = 0;
    for _ in 0..3000 {
        let s = random_scene(&mut rng);
        let Some(expected) = brute_force_outside_distance(&frustum, &body, &s) else {
            continue;
        };
        let q = Query { camera: s.cam, observed: s.obs, bodies: &s.bodies, skip: NONE };
        let r = v.signed_distance(&q, OcclusionMode::Occluding, f64::INFINITY);
        let depth = frustum.depth_signed_distance(s.cam.z - s.obs.z);
        assert!(
            (r.value - expected.max(depth)).abs() < 1e-9,
            "sd {} vs brute force {} (depth {depth}), path {:?}, scene cam {:?} obs {:?} bodies {:?}",
            r.value,
            expected,
            r.path,
            s.cam,
            s.obs,
            s.bodies
        );
        compared += 1;
    }
    assert!(compared > 1000, "only {compared} scenes had the point outside V");
}

#[test]
fn fast_paths_agree_with_the_boolean_path() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut fast = vis();
    let mut slow = vis();
    slow.force_polygon = true;
    let (mut fast_used, mut occluded_used) = (0, 0);
    for _ in 0..3000 {
        let s = random_scene(&mut rng);
        let q = Query { camera: s.cam, observed: s.obs, bodies: &s.bodies, skip: NONE };
        let a = fast.signed_distance(&q, OcclusionMode::Occluding, f64::INFINITY);
        let b = slow.signed_distance(&q, OcclusionMode::Occluding, f64::INFINITY);
        if a.path == SdPath::FastPath {
            fast_used += 1;
            // The closed form for a point inside shadows (the only fast path that names a
            // shadow's feature with a positive distance) must name the boolean path's feature,
            // so that value and gradient are the same arithmetic.
            if a.value > 0.0 && a.feature.occluders[0] != NO_OCCLUDER {
                occluded_used += 1;
                assert_eq!(a.feature, b.feature, "occluded closed form vs boolean path: {a:?} vs {b:?}");
                assert_eq!(a.value, b.value, "same feature, same arithmetic");
            }
        }
        assert!((a.value - b.value).abs() < 1e-9, "fast {a:?} vs boolean {b:?}");
    }
    assert!(fast_used > 300, "fast path used only {fast_used} times");
    assert!(occluded_used > 100, "the closed form inside shadows used only {occluded_used} times");
}

#[test]
fn signed_distance_is_one_lipschitz_in_the_plane() {
    // Within the observed point's plane sd is a signed distance function (or the constant
    // depth term): a move of length ε changes it by at most ε.
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut v = vis();
    for _ in 0..3000 {
        let s = random_scene(&mut rng);
        let eps: f64 = rng.random_range(1e-6..0.05);
        let a: f64 = rng.random_range(0.0..std::f64::consts::TAU);
        let moved = s.obs + Vector3::new(eps * a.cos(), eps * a.sin(), 0.0);
        let q0 = Query { camera: s.cam, observed: s.obs, bodies: &s.bodies, skip: NONE };
        let q1 = Query { observed: moved, ..q0 };
        let s0 = v.signed_distance(&q0, OcclusionMode::Occluding, f64::INFINITY).value;
        let s1 = v.signed_distance(&q1, OcclusionMode::Occluding, f64::INFINITY).value;
        assert!((s1 - s0).abs() <= eps * (1.0 + 1e-9) + 1e-12, "moved {eps}: {s0} -> {s1}");
    }
}

#[test]
fn signed_distance_is_continuous_in_depth_without_bodies() {
    // Moving the point vertically by ε changes the footprint half-widths by ε·tan(fov/2) and the
    // depth term by ε, so |Δsd| ≤ ε·max(1, tan(fov/2)) when nothing occludes.
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let mut v = vis();
    for _ in 0..2000 {
        let s = random_scene(&mut rng);
        let eps: f64 = rng.random_range(-0.05..0.05);
        let q0 = Query { camera: s.cam, observed: s.obs, bodies: &[], skip: NONE };
        let q1 = Query { observed: s.obs + Vector3::new(0.0, 0.0, eps), ..q0 };
        let s0 = v.signed_distance(&q0, OcclusionMode::Occluding, f64::INFINITY).value;
        let s1 = v.signed_distance(&q1, OcclusionMode::Occluding, f64::INFINITY).value;
        assert!((s1 - s0).abs() <= eps.abs() * (1.0 + 1e-9) + 1e-12);
    }
}

#[test]
fn gradient_matches_finite_differences() {
    // Central differences over every coordinate (camera, point, bodies). Where a perturbation
    // changes the realising feature the function has a kink and the coordinate is skipped; the
    // test requires most coordinates to be compared, on every path.
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut v = vis();
    let h = 1e-6;
    let (mut compared, mut skipped) = (0usize, 0usize);
    let mut kinds = std::collections::BTreeSet::new();
    for _ in 0..1500 {
        let s = random_scene(&mut rng);
        let q = Query { camera: s.cam, observed: s.obs, bodies: &s.bodies, skip: NONE };
        let r = v.signed_distance(&q, OcclusionMode::Occluding, f64::INFINITY);
        if matches!(r.feature.kind, FeatureKind::Fixed(_)) {
            panic!("feature not identified: {r:?}");
        }
        let g = v.gradient(&r, &q);
        let mut analytic = vec![g.camera, g.observed];
        analytic.extend(std::iter::repeat_n(Vector3::zeros(), s.bodies.len()));
        for (k, gk) in g.occluders {
            if k != NO_OCCLUDER {
                analytic[2 + k] += gk;
            }
        }
        let n_coords = 3 * (2 + s.bodies.len());
        for idx in 0..n_coords {
            let eval = |delta: f64| {
                let mut cam = s.cam;
                let mut obs = s.obs;
                let mut bodies = s.bodies.clone();
                match idx / 3 {
                    0 => cam[idx % 3] += delta,
                    1 => obs[idx % 3] += delta,
                    b => bodies[b - 2][idx % 3] += delta,
                }
                let mut w = vis();
                let q = Query { camera: cam, observed: obs, bodies: &bodies, skip: NONE };
                w.signed_distance(&q, OcclusionMode::Occluding, f64::INFINITY)
            };
            let (plus, minus) = (eval(h), eval(-h));
            let same = |x: &SignedDistance| {
                std::mem::discriminant(&x.feature.kind) == std::mem::discriminant(&r.feature.kind)
                    && x.feature.occluders == r.feature.occluders
                    && x.feature.kind == r.feature.kind
            };
            if !same(&plus) || !same(&minus) {
                skipped += 1;
                continue;
            }
            let fd = (plus.value - minus.value) / (2.0 * h);
            let an = analytic[idx / 3][idx % 3];
            assert!(
                (fd - an).abs() <= 1e-5 * an.abs().max(1.0),
                "coordinate {idx}: analytic {an}, finite difference {fd}, feature {:?}, path {:?}",
                r.feature,
                r.path
            );
            compared += 1;
        }
        kinds.insert(format!("{:?}", std::mem::discriminant(&r.feature.kind)));
    }
    assert!(compared > 10 * skipped, "compared {compared}, skipped {skipped}");
    assert!(kinds.len() >= 4, "feature kinds seen: {kinds:?}");
}

#[test]
fn extreme_and_degenerate_inputs_never_panic_or_give_nan() {
    // Users' scenes can hold anything finite (and the planner may see any finite belief):
    // coincident points, bodies exactly at the camera or point altitude, huge and tiny
    // coordinates. The result is a number (possibly +∞), never NaN, never a panic.
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    let mut v = vis();
    let scales = [1e-300, 1e-12, 1e-3, 1.0, 1e3, 1e12, 1e150, 1e300];
    for case in 0..4000 {
        let n_bodies = rng.random_range(0..4);
        let mut coord = || {
            let s = scales[rng.random_range(0..scales.len())];
            let x: f64 = rng.random_range(-1.0..1.0);
            if rng.random_range(0..6) == 0 { 0.0 } else { x * s }
        };
        let cam = Vector3::new(coord(), coord(), coord());
        let obs = if case % 7 == 0 { cam } else { Vector3::new(coord(), coord(), coord()) };
        let bodies: Vec<Vector3<f64>> = (0..n_bodies)
            .map(|k| match k {
                0 if case % 3 == 0 => Vector3::new(obs.x, obs.y, cam.z),
                1 if case % 5 == 0 => Vector3::new(cam.x, cam.y, obs.z),
                _ => Vector3::new(coord(), coord(), coord()),
            })
            .collect();
        let q = Query { camera: cam, observed: obs, bodies: &bodies, skip: NONE };
        for mode in [OcclusionMode::Occluding, OcclusionMode::IgnoreOcclusions] {
            let r = v.signed_distance(&q, mode, f64::INFINITY);
            assert!(!r.value.is_nan(), "NaN for cam {cam:?} obs {obs:?} bodies {bodies:?}");
            let g = v.gradient(&r, &q);
            assert!(g.camera.iter().chain(g.observed.iter()).all(|x| !x.is_nan()));
        }
    }
}

#[test]
fn covered_footprint_uses_the_union_of_all_shadows() {
    // Regression (found by an independent shapely implementation): quadrotor 1's shadow
    // [−1.5, 1.5]² covers quadrotor 0's footprint; quadrotor 2's shadow [−0.225, 0.225] ×
    // [1.125, 1.575] lies outside the footprint but extends the union above the target at
    // (0, 1). The nearest way out of the union is the corner (0.225, 1.5).
    let mut v = vis();
    let r = sd(&mut v, [0.0, 0.0, 3.0], [0.0, 1.0, 0.0], &[[0.0, 0.0, 2.7], [0.0, 0.9, 1.0]], NONE);
    assert_eq!(r.path, SdPath::FullyShadowed);
    close(r.value, 0.225f64.hypot(0.5), "union corner");
}

#[test]
fn huge_shadows_keep_full_precision() {
    // A body 0.1 mm below the camera: its shadow on the ground has half-width
    // 0.15·d/(z_c − z_k) ≈ 3000 m and covers the footprint; the point at its centre is that far
    // from leaving it. The boolean library snaps to a grid ~1e-5 m at that size; the value
    // comes from the identified edge, exactly.
    let mut v = vis();
    let (zc, zk) = (2.0001, 2.0);
    let r = sd(&mut v, [0.0, 0.0, zc], [0.0, 0.0, 0.0], &[[0.0, 0.0, zk]], NONE);
    let expected = 0.15 * (zc / (zc - zk));
    assert!((r.value - expected).abs() < 1e-9 * expected, "{} vs {expected}", r.value);
}
