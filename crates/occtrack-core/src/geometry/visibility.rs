//! Measurement availability: occlusion-aware signed distance of a point to a camera's visible
//! region (MODEL.md §4, paper III-D).
//!
//! For a camera at c and an observed point o at depth d = c_z − o_z:
//!
//! 1. the footprint F is the frustum's cross-section in the plane z = o_z;
//! 2. every body k strictly between (o_z < z_k < c_z), other than the observer's and the
//!    observed one's, casts a shadow S_k: its vertices projected centrally from c onto the
//!    plane;
//! 3. the visible region is V = F ∖ ⋃ S_k (computed with `geo`'s boolean operations, non-zero
//!    fill rule so that overlapping shadows do not cancel);
//! 4. s_plane = −dist(o, ∂V) if o ∈ V, else dist(o, V); s_depth = max(near − d, d − far);
//!    **sd = max(s_plane, s_depth)**, negative exactly when o is visible.
//! 5. If d ≤ 0 the point is level with or above the camera and there is no footprint. By
//!    default ([`AboveCamera::Apex`]) sd = max(s_depth, ρ) with ρ = ‖o_xy − c_xy‖: as d → 0⁺
//!    the footprint shrinks to the camera's apex and s_plane → ρ, so sd is continuous across
//!    d = 0. [`AboveCamera::Depth`] (the model as first specified) takes sd = s_depth alone.
//!
//! **Shadows covering the whole footprint.** Then V = ∅ and dist(o, V) is undefined. We use
//! s_plane = max(dist(o, F), dist(o, ℝ² ∖ ⋃ S_k)): how far o is from the footprint, or how far
//! it would have to move to leave the shadows. It is finite, and positive except on the
//! measure-zero set where o lies on both boundaries (it is then 0, still "not visible").
//!
//! **Fast paths.** The boolean operation is exact but allocates; three cases have closed forms
//! that give the same value (tested against the boolean path on random scenes):
//! * o ∈ F and in no shadow: dist(o, ∂V) = min(dist(o, ∂F), minₖ dist(o, S_k)), since the
//!   complement of V is (ℝ² ∖ F) ∪ ⋃ S_k;
//! * o ∉ F and the point q of F nearest to o is in no shadow: q ∈ V, so dist(o, V) = dist(o, F);
//! * o ∈ F inside shadows, when the point p of the deepest shadow's boundary nearest to o lies
//!   inside F and in no other shadow: dist(o, V) = |o − p| (see `occluded_path`; the common case
//!   of a quadrotor looking at the target past a teammate below it).
//!
//! Every result carries the [`Feature`] (vertex, edge, crossing of two edges, depth plane) that
//! realises it; the value is recomputed exactly from the feature, and its gradient with respect
//! to the camera, the observed point and the occluders comes from the same formula.
//!
//! **Range.** Coordinates must be finite and within ±[`MAX_COORDINATE`] m (the polygon library's
//! fixed-point range is ±2⁵⁰⁰); a camera or point outside gets sd = +∞ ([`SdPath::OutOfRange`]),
//! a body outside is ignored, and a shadow reaching beyond that range (a body a hair below the
//! camera) is shrunk about the camera to it — far beyond any footprint of a sane scene.

use geo::{BooleanOps, Contains, Coord, LineString, MultiPolygon, Point, Polygon, bool_ops::FillRule, unary_union};
use nalgebra::{Vector2, Vector3};

use super::camera::Frustum;
use super::feature::{Feature, FeatureKind, NO_OCCLUDER, PointSource, SdGradient};
use super::polygon::{ConvexPolygon, PolyFeature, convex_signed_distance, nearest_boundary_point};
use crate::settings::{AboveCamera, Scenario};

/// Whether bodies occlude (the planner's "no occlusion reasoning" baseline skips them).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OcclusionMode {
    /// Bodies between the camera and the point cast shadows (MODEL.md §4).
    Occluding,
    /// Step 2 is skipped: only the frustum matters.
    IgnoreOcclusions,
}

/// How a signed distance was obtained (for statistics and tests).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SdPath {
    /// The point is level with or above the camera (step 5 of the module docs).
    AboveCamera,
    /// No shadow reaches the footprint: the footprint alone decides.
    Footprint,
    /// Closed form with shadows present (see the module docs).
    FastPath,
    /// Boolean difference of the footprint and the shadows.
    Polygon,
    /// The shadows cover the whole footprint (see the module docs).
    FullyShadowed,
    /// A lower bound exceeded the caller's pruning threshold; `value` is that lower bound.
    Pruned,
    /// The camera or the point is not finite or beyond ±[`MAX_COORDINATE`]: sd = +∞.
    OutOfRange,
}

/// Largest coordinate magnitude handled, metres (see the module docs).
pub const MAX_COORDINATE: f64 = 1e100;

fn in_range(v: &Vector3<f64>) -> bool {
    v.iter().all(|x| x.is_finite() && x.abs() <= MAX_COORDINATE)
}

/// The signed distance of one (camera, point) query.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SignedDistance {
    /// sd in metres: negative exactly when the point is visible (for [`SdPath::Pruned`], a
    /// lower bound above the pruning threshold).
    pub value: f64,
    /// The feature that realises `value`.
    pub feature: Feature,
    /// How it was computed.
    pub path: SdPath,
}

impl SignedDistance {
    /// Exact availability: visible ⇔ sd < 0.
    pub fn visible(&self) -> bool {
        self.value < 0.0
    }
}

/// One visibility query: which camera looks at which point, past which bodies.
#[derive(Debug, Clone, Copy)]
pub struct Query<'a> {
    /// Camera centre.
    pub camera: Vector3<f64>,
    /// Observed point.
    pub observed: Vector3<f64>,
    /// Centres of all quadrotor bodies (indices are quadrotor indices).
    pub bodies: &'a [Vector3<f64>],
    /// Bodies that never occlude this query: the observer's and the observed one's
    /// ([`NO_OCCLUDER`] for none).
    pub skip: [usize; 2],
}

/// Smooth availability δ = 1 / (1 + exp(s·sd)) (MODEL.md §4; → 1 when visible).
pub fn smooth_availability(sd: f64, slope: f64) -> f64 {
    let x = slope * sd;
    if x > 0.0 {
        let e = (-x).exp();
        e / (1.0 + e)
    } else {
        1.0 / (1.0 + x.exp())
    }
}

/// dδ/dsd = −s δ (1 − δ).
pub fn smooth_availability_derivative(sd: f64, slope: f64) -> f64 {
    let d = smooth_availability(sd, slope);
    -slope * d * (1.0 - d)
}

/// The signed distance at which δ equals `delta` (for pruning: δ < `delta` ⇔ sd > this).
pub fn signed_distance_for_availability(delta: f64, slope: f64) -> f64 {
    if delta <= 0.0 { f64::INFINITY } else { ((1.0 - delta) / delta).ln() / slope }
}

/// A body whose shadow misses the footprint's bounding box: its vertices are only computed
/// if the footprint turns out to be fully shadowed.
#[derive(Debug, Clone, Copy)]
struct FarBody {
    occluder: usize,
    lambda: f64,
}

#[derive(Debug, Clone, Copy)]
struct Shadow {
    occluder: usize,
    start: usize,
}

/// Reusable evaluator of signed distances. Holds the shared frustum and body shape and scratch
/// space, so that the fast paths do not allocate.
#[derive(Debug, Clone)]
pub struct Visibility {
    frustum: Frustum,
    body: ConvexPolygon,
    shadow_vertices: Vec<Vector2<f64>>,
    /// Shadows whose bounding box meets the footprint's (the only ones that shape V).
    shadows: Vec<Shadow>,
    /// The other shadows (they matter only when V is empty, see the module docs), computed
    /// from `far_bodies` only then.
    far_shadows: Vec<Shadow>,
    far_bodies: Vec<FarBody>,
    /// Component-wise extremes of the body's vertex offsets (the shadow's bounding box).
    body_lo: Vector2<f64>,
    body_hi: Vector2<f64>,
    /// Skip the closed forms and always use the boolean operation (for tests).
    pub force_polygon: bool,
    /// The rule for points level with or above the camera.
    above_camera: AboveCamera,
}

const CORNERS: [(f64, f64); 4] = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)];

impl Visibility {
    /// Evaluator for cameras with `frustum` and bodies of shape `body`, with the default rule
    /// above the camera ([`AboveCamera::Apex`]).
    pub fn new(frustum: Frustum, body: ConvexPolygon) -> Self {
        let body_lo = body.vertices().iter().fold(Vector2::repeat(f64::INFINITY), |a, b| a.inf(b));
        let body_hi = body.vertices().iter().fold(Vector2::repeat(f64::NEG_INFINITY), |a, b| a.sup(b));
        Self {
            frustum,
            body,
            shadow_vertices: Vec::new(),
            shadows: Vec::new(),
            far_shadows: Vec::new(),
            far_bodies: Vec::new(),
            body_lo,
            body_hi,
            force_polygon: false,
            above_camera: AboveCamera::Apex,
        }
    }

    /// This evaluator with the rule `rule` for points level with or above the camera.
    pub fn with_above_camera(mut self, rule: AboveCamera) -> Self {
        self.above_camera = rule;
        self
    }

    /// Evaluator for a (validated) scenario.
    pub fn from_scenario(s: &Scenario) -> Self {
        let body = ConvexPolygon::new(s.quadrotor.body.iter().map(|v| Vector2::new(v[0], v[1])).collect())
            .expect("scenario body polygons are validated");
        Self::new(Frustum::from_settings(&s.sensor), body).with_above_camera(s.visibility.above_camera)
    }

    /// The rule for points level with or above the camera.
    pub fn above_camera(&self) -> AboveCamera {
        self.above_camera
    }

    /// The camera frustum.
    pub fn frustum(&self) -> &Frustum {
        &self.frustum
    }

    /// The body polygon.
    pub fn body(&self) -> &ConvexPolygon {
        &self.body
    }

    /// Signed distance of `q.observed` to the visible region of the camera at `q.camera`.
    ///
    /// `prune_above`: if a cheap lower bound of sd already exceeds it, stop and return the bound
    /// with [`SdPath::Pruned`] (pass `f64::INFINITY` for the exact value always).
    pub fn signed_distance(&mut self, q: &Query<'_>, mode: OcclusionMode, prune_above: f64) -> SignedDistance {
        if !in_range(&q.camera) || !in_range(&q.observed) {
            let feature = Feature::depth(&self.frustum, 0.0);
            return SignedDistance { value: f64::INFINITY, feature, path: SdPath::OutOfRange };
        }
        let d = q.camera.z - q.observed.z;
        let s_depth = self.frustum.depth_signed_distance(d);
        let depth =
            SignedDistance { value: s_depth, feature: Feature::depth(&self.frustum, d), path: SdPath::AboveCamera };
        if d <= 0.0 {
            let rho = (q.observed.xy() - q.camera.xy()).norm();
            return match self.above_camera {
                AboveCamera::Apex if rho > s_depth => {
                    let kind = FeatureKind::Vertex(PointSource::Apex);
                    let feature = Feature { kind, sign: 1.0, occluders: [NO_OCCLUDER; 2] };
                    SignedDistance { value: rho, feature, path: SdPath::AboveCamera }
                }
                _ => depth,
            };
        }
        if s_depth > prune_above {
            return SignedDistance { path: SdPath::Pruned, ..depth };
        }
        let c = q.camera.xy();
        let o = q.observed.xy();
        let h = self.frustum.half_widths(d);
        let fp = CORNERS.map(|(sx, sy)| c + Vector2::new(sx * h.x, sy * h.y));
        let (s_f, f_feat) = convex_signed_distance(&fp, o);
        let sign = if s_f < 0.0 { -1.0 } else { 1.0 };
        let footprint = Feature { kind: footprint_feature(f_feat), sign, occluders: [NO_OCCLUDER; 2] };
        let mut plane = SignedDistance { value: s_f, feature: footprint, path: SdPath::Footprint };
        if mode == OcclusionMode::Occluding && s_f <= prune_above {
            self.collect_shadows(q, d, &fp);
            if !self.shadows.is_empty() {
                let fast = if self.force_polygon { None } else { self.fast_path(&fp, o, s_f, f_feat) };
                plane = match fast {
                    Some(p) => p,
                    None => {
                        // One pass over the shadows gives the pruning bound and the closed form's
                        // deepest shadow.
                        let deepest = self.deepest_shadow(o);
                        let lb = deepest.map_or(f64::NEG_INFINITY, |d| d.0).max(s_f).max(s_depth);
                        if lb > prune_above {
                            return SignedDistance { value: lb, feature: depth.feature, path: SdPath::Pruned };
                        }
                        let occluded = match deepest {
                            Some(d) if !self.force_polygon => self.occluded_path(q, &fp, o, s_f, d),
                            _ => None,
                        };
                        occluded.unwrap_or_else(|| self.polygon_path(q, &fp, o, s_f, footprint))
                    }
                };
            }
        }
        if s_depth > plane.value { SignedDistance { path: plane.path, ..depth } } else { plane }
    }

    /// Gradient of `sd` (a result of [`Self::signed_distance`] for the same query).
    pub fn gradient(&self, sd: &SignedDistance, q: &Query<'_>) -> SdGradient {
        sd.feature.gradient(&self.frustum, q.camera, q.observed, q.bodies).1
    }

    /// Signed distance ignoring occlusions (the frustum only).
    pub fn frustum_signed_distance(&mut self, q: &Query<'_>) -> SignedDistance {
        self.signed_distance(q, OcclusionMode::IgnoreOcclusions, f64::INFINITY)
    }

    fn collect_shadows(&mut self, q: &Query<'_>, d: f64, fp: &[Vector2<f64>; 4]) {
        self.shadows.clear();
        self.far_shadows.clear();
        self.far_bodies.clear();
        self.shadow_vertices.clear();
        let (fmin, fmax) = (fp[0], fp[2]);
        let c = q.camera.xy();
        for (k, p) in q.bodies.iter().enumerate() {
            if q.skip.contains(&k) || !(q.observed.z < p.z && p.z < q.camera.z) || !in_range(p) {
                continue;
            }
            let mut lambda = d / (q.camera.z - p.z);
            if lambda > 1e6 {
                // Keep the shadow inside the polygon library's range (see the module docs).
                let reach = self.body.vertices().iter().map(|b| (p.xy() + b - c).norm()).fold(0.0, f64::max);
                lambda = lambda.min(MAX_COORDINATE / reach.max(f64::MIN_POSITIVE));
            }
            // The shadow's bounding box, from the vertices that realise it: the same
            // arithmetic as the vertices' own, so the test below is exactly the one on them.
            let lo = c + (p.xy() + self.body_lo - c) * lambda;
            let hi = c + (p.xy() + self.body_hi - c) * lambda;
            if hi.x < fmin.x || lo.x > fmax.x || hi.y < fmin.y || lo.y > fmax.y {
                self.far_bodies.push(FarBody { occluder: k, lambda });
            } else {
                let start = self.push_shadow_vertices(c, p, lambda);
                self.shadows.push(Shadow { occluder: k, start });
            }
        }
    }

    fn push_shadow_vertices(&mut self, c: Vector2<f64>, p: &Vector3<f64>, lambda: f64) -> usize {
        let start = self.shadow_vertices.len();
        for b in self.body.vertices() {
            self.shadow_vertices.push(c + (p.xy() + b - c) * lambda);
        }
        start
    }

    /// Computes the shadows of the bodies that missed the footprint's bounding box.
    fn materialize_far_shadows(&mut self, q: &Query<'_>) {
        if !self.far_shadows.is_empty() {
            return;
        }
        let c = q.camera.xy();
        for i in 0..self.far_bodies.len() {
            let FarBody { occluder, lambda } = self.far_bodies[i];
            let start = self.push_shadow_vertices(c, &q.bodies[occluder], lambda);
            self.far_shadows.push(Shadow { occluder, start });
        }
    }

    fn shadow(&self, s: &Shadow) -> &[Vector2<f64>] {
        &self.shadow_vertices[s.start..s.start + self.body.vertices().len()]
    }

    fn shadow_feature(&self, s: &Shadow, f: PolyFeature, sign: f64) -> Feature {
        let m = self.body.vertices().len();
        let src = |i: usize| PointSource::ShadowVertex { slot: 0, offset: self.body.vertices()[i % m] };
        let kind = match f {
            PolyFeature::Vertex(i) => FeatureKind::Vertex(src(i)),
            PolyFeature::Edge(i) => FeatureKind::Edge(src(i), src(i + 1)),
        };
        Feature { kind, sign, occluders: [s.occluder, NO_OCCLUDER] }
    }

    fn fast_path(
        &self,
        fp: &[Vector2<f64>; 4],
        o: Vector2<f64>,
        s_f: f64,
        f_feat: PolyFeature,
    ) -> Option<SignedDistance> {
        if s_f < 0.0 {
            let mut best: Option<(f64, Shadow, PolyFeature)> = None;
            for s in &self.shadows {
                let (sk, fk) = convex_signed_distance(self.shadow(s), o);
                if sk <= 0.0 {
                    return None;
                }
                if best.is_none_or(|b| sk < b.0) {
                    best = Some((sk, *s, fk));
                }
            }
            let (sk, s, fk) = best?;
            if -s_f <= sk {
                Some(SignedDistance {
                    value: s_f,
                    feature: Feature { kind: footprint_feature(f_feat), sign: -1.0, occluders: [NO_OCCLUDER; 2] },
                    path: SdPath::FastPath,
                })
            } else {
                Some(SignedDistance { value: -sk, feature: self.shadow_feature(&s, fk, -1.0), path: SdPath::FastPath })
            }
        } else {
            let near = nearest_boundary_point(fp, o, f_feat);
            if self.shadows.iter().any(|s| convex_signed_distance(self.shadow(s), near).0 <= 0.0) {
                return None;
            }
            Some(SignedDistance {
                value: s_f,
                feature: Feature { kind: footprint_feature(f_feat), sign: 1.0, occluders: [NO_OCCLUDER; 2] },
                path: SdPath::FastPath,
            })
        }
    }

    /// The third closed form: o ∈ F inside one or more shadows. Every shadow S_k holding o
    /// bounds dist(o, V) ≥ dist(o, ℝ² ∖ S_k) (V ∩ S_k = ∅); let S_k* give the largest bound
    /// and p be the point of ∂S_k* nearest to o. When p lies inside F and outside every other
    /// shadow, points of V come arbitrarily close to p, so dist(o, V) ≤ |o − p| and the bound
    /// is attained: sd = |o − p|, realised by p's edge of S_k*. Margins of twice the snapping
    /// tolerance keep o off the edge and p away from the crossings and corners where the
    /// boolean path would name another feature; `None` leaves those scenes to it.
    fn occluded_path(
        &self,
        q: &Query<'_>,
        fp: &[Vector2<f64>; 4],
        o: Vector2<f64>,
        s_f: f64,
        (dist, s, fk): (f64, Shadow, PolyFeature),
    ) -> Option<SignedDistance> {
        // o must lie in F and in the deepest shadow (its depth in it is ≥ 0).
        if s_f >= 0.0 || dist < 0.0 {
            return None;
        }
        let PolyFeature::Edge(i) = fk else { return None };
        let vertices = self.shadow(&s);
        let p = nearest_boundary_point(vertices, o, fk);
        // Twice the boolean path's identification tolerance: its output is snapped, so within
        // one tolerance it may see another feature, or o on the other side of the edge.
        let tol = 2.0 * snapping_tolerance(fp.iter().chain(self.shadows.iter().flat_map(|s| self.shadow(s))));
        let m = vertices.len();
        if dist <= tol || (p - vertices[i]).norm() <= tol || (p - vertices[(i + 1) % m]).norm() <= tol {
            return None;
        }
        if convex_signed_distance(fp, p).0 >= -tol {
            return None;
        }
        if self.shadows.iter().any(|t| t.start != s.start && convex_signed_distance(self.shadow(t), p).0 <= tol) {
            return None;
        }
        let feature = self.shadow_feature(&s, fk, 1.0);
        Some(SignedDistance {
            value: feature_value_or(&feature, &self.frustum, q, dist),
            feature,
            path: SdPath::FastPath,
        })
    }

    /// The shadow o lies deepest in: the largest −sd(o, S_k), with its shadow and the feature
    /// of S_k nearest to o (`None` without shadows). For every shadow containing o,
    /// dist(o, V) ≥ dist(o, ℝ² ∖ S_k) (V ∩ S_k = ∅), so a non-negative depth is a lower bound
    /// of sd; a negative one means o is in no shadow.
    fn deepest_shadow(&self, o: Vector2<f64>) -> Option<(f64, Shadow, PolyFeature)> {
        let mut best: Option<(f64, Shadow, PolyFeature)> = None;
        for s in &self.shadows {
            let (sk, fk) = convex_signed_distance(self.shadow(s), o);
            if best.is_none_or(|b| -sk > b.0) {
                best = Some((-sk, *s, fk));
            }
        }
        best
    }

    fn polygon_path(
        &mut self,
        q: &Query<'_>,
        fp: &[Vector2<f64>; 4],
        o: Vector2<f64>,
        s_f: f64,
        footprint: Feature,
    ) -> SignedDistance {
        let f_poly = ring_polygon(fp.iter().copied());
        let shadows = MultiPolygon(self.shadows.iter().map(|s| ring_polygon(self.shadow(s).iter().copied())).collect());
        let visible = f_poly.difference_with_fill_rule(&shadows, FillRule::NonZero);
        if visible.0.is_empty() {
            return self.fully_shadowed(q, o, s_f, footprint);
        }
        let candidates = self.candidate_edges(Some(fp), &self.shadows);
        let tol = snapping_tolerance(fp.iter().chain(self.shadows.iter().flat_map(|s| self.shadow(s))));
        let inside = visible.contains(&Point::new(o.x, o.y));
        let sign = if inside { -1.0 } else { 1.0 };
        let (feature, dist) = self.nearest_feature(&visible, o, sign, &candidates, tol);
        SignedDistance {
            value: feature_value_or(&feature, &self.frustum, q, sign * dist),
            feature,
            path: SdPath::Polygon,
        }
    }

    /// V is empty: s_plane = max(dist(o, F), dist(o, ℝ² ∖ ⋃ S_k)) over *all* shadows (those
    /// outside the footprint can extend the union around o).
    fn fully_shadowed(&mut self, q: &Query<'_>, o: Vector2<f64>, s_f: f64, footprint: Feature) -> SignedDistance {
        self.materialize_far_shadows(q);
        let all: Vec<Shadow> = self.shadows.iter().chain(&self.far_shadows).copied().collect();
        let polygons: Vec<Polygon<f64>> = all.iter().map(|s| ring_polygon(self.shadow(s).iter().copied())).collect();
        let union = unary_union(polygons.iter());
        let mut best = SignedDistance {
            value: s_f.max(0.0),
            feature: Feature { sign: 1.0, ..footprint },
            path: SdPath::FullyShadowed,
        };
        if union.contains(&Point::new(o.x, o.y)) {
            let candidates = self.candidate_edges(None, &all);
            let tol = snapping_tolerance(all.iter().flat_map(|s| self.shadow(s)));
            let (feature, dist) = self.nearest_feature(&union, o, 1.0, &candidates, tol);
            let value = feature_value_or(&feature, &self.frustum, q, dist);
            if value > best.value {
                best = SignedDistance { value, feature, path: SdPath::FullyShadowed };
            }
        }
        best
    }

    /// Every edge the boundary of a region can lie on: the footprint's (if given) and those of
    /// `shadows`, with how their end points are built.
    fn candidate_edges(&self, fp: Option<&[Vector2<f64>; 4]>, shadows: &[Shadow]) -> Vec<CandidateEdge> {
        let mut out = Vec::new();
        if let Some(fp) = fp {
            for i in 0..4 {
                let j = (i + 1) % 4;
                let corner = |k: usize| Source::Corner(CORNERS[k].0, CORNERS[k].1);
                out.push(CandidateEdge { a: fp[i], b: fp[j], sa: corner(i), sb: corner(j) });
            }
        }
        let body = self.body.vertices();
        let m = body.len();
        for s in shadows {
            let v = self.shadow(s);
            for i in 0..m {
                let j = (i + 1) % m;
                out.push(CandidateEdge {
                    a: v[i],
                    b: v[j],
                    sa: Source::Shadow(s.occluder, body[i]),
                    sb: Source::Shadow(s.occluder, body[j]),
                });
            }
        }
        out
    }

    /// The boundary point of `region` nearest to `o`, identified as a feature built from the
    /// candidate edges (`tol` absorbs the boolean library's coordinate snapping).
    fn nearest_feature(
        &self,
        region: &MultiPolygon<f64>,
        o: Vector2<f64>,
        sign: f64,
        cand: &[CandidateEdge],
        tol: f64,
    ) -> (Feature, f64) {
        let mut best = (f64::INFINITY, Vector2::zeros(), Vector2::zeros(), 0.0);
        for poly in &region.0 {
            for ring in std::iter::once(poly.exterior()).chain(poly.interiors()) {
                for seg in ring.lines() {
                    let a = Vector2::new(seg.start.x, seg.start.y);
                    let b = Vector2::new(seg.end.x, seg.end.y);
                    let e = b - a;
                    let l2 = e.norm_squared();
                    if l2 == 0.0 {
                        continue;
                    }
                    let t = ((o - a).dot(&e) / l2).clamp(0.0, 1.0);
                    let dist = (o - (a + e * t)).norm();
                    if dist < best.0 {
                        best = (dist, a, b, t);
                    }
                }
            }
        }
        let (dist, a, b, t) = best;
        let qpt = a + (b - a) * t;
        let fixed = Feature { kind: FeatureKind::Fixed(qpt), sign, occluders: [NO_OCCLUDER; 2] };
        if !dist.is_finite() {
            return (fixed, dist);
        }
        let on_edge = |c: &CandidateEdge, p: Vector2<f64>| point_segment_distance(p, c.a, c.b) <= tol;
        let interior = (qpt - a).norm() > tol && (qpt - b).norm() > tol;
        if interior {
            // The segment lies on an original edge: distance to that edge's line.
            if let Some(c) = cand.iter().filter(|c| on_edge(c, a) && on_edge(c, b)).min_by(|x, y| {
                let dx = point_segment_distance(a, x.a, x.b) + point_segment_distance(b, x.a, x.b);
                let dy = point_segment_distance(a, y.a, y.b) + point_segment_distance(b, y.a, y.b);
                dx.total_cmp(&dy)
            }) {
                let (srcs, occ) = assign_slots(&[c.sa, c.sb]);
                return (Feature { kind: FeatureKind::Edge(srcs[0], srcs[1]), sign, occluders: occ }, dist);
            }
            return (fixed, dist);
        }
        // A vertex of the region: an original vertex, or the crossing of two original edges.
        let v = if t < 0.5 { a } else { b };
        let mut best_vertex: Option<(f64, Source)> = None;
        for c in cand {
            for (p, s) in [(c.a, c.sa), (c.b, c.sb)] {
                let dv = (p - v).norm();
                if dv <= tol && best_vertex.is_none_or(|b| dv < b.0) {
                    best_vertex = Some((dv, s));
                }
            }
        }
        if let Some((_, s)) = best_vertex {
            let (srcs, occ) = assign_slots(&[s]);
            return (Feature { kind: FeatureKind::Vertex(srcs[0]), sign, occluders: occ }, dist);
        }
        let through: Vec<&CandidateEdge> = cand.iter().filter(|c| on_edge(c, v)).collect();
        let mut best_cross: Option<(f64, &CandidateEdge, &CandidateEdge)> = None;
        for (i, e1) in through.iter().enumerate() {
            for e2 in &through[i + 1..] {
                let (d1, d2) = (e1.b - e1.a, e2.b - e2.a);
                let sin = super::polygon::cross(d1, d2).abs() / (d1.norm() * d2.norm());
                if sin < 1e-9 {
                    continue;
                }
                let t1 = super::polygon::cross(e2.a - e1.a, d2) / super::polygon::cross(d1, d2);
                let err = (e1.a + d1 * t1 - v).norm();
                if err <= tol * 10.0 && best_cross.is_none_or(|b| err < b.0) {
                    best_cross = Some((err, e1, e2));
                }
            }
        }
        if let Some((_, e1, e2)) = best_cross {
            let (srcs, occ) = assign_slots(&[e1.sa, e1.sb, e2.sa, e2.sb]);
            return (
                Feature { kind: FeatureKind::Crossing([srcs[0], srcs[1], srcs[2], srcs[3]]), sign, occluders: occ },
                dist,
            );
        }
        (fixed, dist)
    }
}

/// The feature's exact value, or `raw` (the boolean library's) if they disagree, which would
/// mean the feature was misidentified.
fn feature_value_or(feature: &Feature, frustum: &Frustum, q: &Query<'_>, raw: f64) -> f64 {
    let v = feature.value(frustum, q.camera, q.observed, q.bodies);
    if v.is_finite() && (v - raw).abs() <= 1e-5 * raw.abs().max(1.0) { v } else { raw }
}

fn footprint_feature(f: PolyFeature) -> FeatureKind {
    let corner = |i: usize| PointSource::FootprintCorner { sx: CORNERS[i % 4].0, sy: CORNERS[i % 4].1 };
    match f {
        PolyFeature::Vertex(i) => FeatureKind::Vertex(corner(i)),
        PolyFeature::Edge(i) => FeatureKind::Edge(corner(i), corner(i + 1)),
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Source {
    Corner(f64, f64),
    Shadow(usize, Vector2<f64>),
}

#[derive(Debug, Clone, Copy)]
struct CandidateEdge {
    a: Vector2<f64>,
    b: Vector2<f64>,
    sa: Source,
    sb: Source,
}

/// Maps sources to point sources, putting each distinct occluder into its own slot.
fn assign_slots(sources: &[Source]) -> (Vec<PointSource>, [usize; 2]) {
    let mut occ = [NO_OCCLUDER; 2];
    let pts = sources
        .iter()
        .map(|s| match *s {
            Source::Corner(sx, sy) => PointSource::FootprintCorner { sx, sy },
            Source::Shadow(k, offset) => {
                let slot = if occ[0] == k || occ[0] == NO_OCCLUDER {
                    occ[0] = k;
                    0
                } else {
                    occ[1] = k;
                    1
                };
                PointSource::ShadowVertex { slot, offset }
            }
        })
        .collect();
    (pts, occ)
}

/// Identification tolerance for the boolean library's output: its fixed-point grid is
/// ~2⁻²⁸ of the largest coordinate (i32 with safety bits); allow ~30 grid steps.
fn snapping_tolerance<'a>(points: impl Iterator<Item = &'a Vector2<f64>>) -> f64 {
    let scale = points.fold(1.0f64, |m, p| m.max(p.x.abs()).max(p.y.abs()));
    1e-7 * scale
}

fn point_segment_distance(p: Vector2<f64>, a: Vector2<f64>, b: Vector2<f64>) -> f64 {
    let e = b - a;
    let l2 = e.norm_squared();
    let t = if l2 > 0.0 { ((p - a).dot(&e) / l2).clamp(0.0, 1.0) } else { 0.0 };
    (p - (a + e * t)).norm()
}

fn ring_polygon(points: impl Iterator<Item = Vector2<f64>>) -> Polygon<f64> {
    let ring: Vec<Coord<f64>> = points.map(|p| Coord { x: p.x, y: p.y }).collect();
    Polygon::new(LineString::new(ring), vec![])
}
