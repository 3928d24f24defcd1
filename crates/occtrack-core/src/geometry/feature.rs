//! The feature that realises a signed distance, evaluated as a smooth function of the
//! positions involved, so that its value and its gradient come from one formula.
//!
//! Every point of the visible region's boundary is built from the camera position c, the
//! observed point o and at most two occluding bodies p_A, p_B:
//!
//! * a footprint corner: c_xy + (±tan(fov_x/2), ±tan(fov_y/2))·(c_z − o_z);
//! * the apex c_xy (the footprint of a point level with or above the camera, MODEL.md §4);
//! * a shadow vertex: c_xy + (p_xy + b − c_xy)·(c_z − o_z)/(c_z − p_z) for a body vertex b.
//!
//! The signed distance is locally the distance from o to a vertex, to the line of an edge, or
//! to the crossing of two edges (or the depth term). Evaluating that formula with forward-mode
//! dual numbers (`num-dual`) gives the exact gradient with respect to the 12 coordinates
//! [c, o, p_A, p_B].

use nalgebra::{Vector2, Vector3};
use num_dual::{DualNum, DualSVec64};

use super::camera::Frustum;

/// Number of coordinates a feature depends on: camera, observed point, two occluders.
pub const FEATURE_VARS: usize = 12;

/// Marker for an unused occluder slot.
pub const NO_OCCLUDER: usize = usize::MAX;

/// A point of the observed point's plane, described by how it is built.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PointSource {
    /// Footprint corner with signs (sx, sy) ∈ {−1, +1}².
    FootprintCorner {
        /// Sign along x.
        sx: f64,
        /// Sign along y.
        sy: f64,
    },
    /// The camera's horizontal position: the footprint's limit at depth 0, used for points
    /// level with or above the camera.
    Apex,
    /// Central projection of body vertex `offset` (relative to the body centre) of the
    /// occluder in `slot` (0 = A, 1 = B).
    ShadowVertex {
        /// Occluder slot, 0 or 1.
        slot: u8,
        /// Body vertex relative to the body centre.
        offset: Vector2<f64>,
    },
}

/// The geometric element of the signed distance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FeatureKind {
    /// Depth term near − d (`far == false`) or d − far (`far == true`).
    Depth {
        /// Which plane.
        far: bool,
    },
    /// Distance to a point.
    Vertex(PointSource),
    /// Distance to the line through two points.
    Edge(PointSource, PointSource),
    /// Distance to the crossing of the lines (0, 1) and (2, 3).
    Crossing([PointSource; 4]),
    /// Distance to a fixed point (fallback when the boundary feature could not be identified;
    /// its gradient covers the observed point only).
    Fixed(Vector2<f64>),
}

/// A signed-distance feature: kind, sign (−1 inside, +1 outside) and the occluders (indices
/// into the caller's occluder list) in slots A and B.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Feature {
    /// The geometric element.
    pub kind: FeatureKind,
    /// −1 when the point is inside the region (negative signed distance), +1 otherwise. Not
    /// used by [`FeatureKind::Depth`], which is signed by itself.
    pub sign: f64,
    /// Occluder indices of slots A and B ([`NO_OCCLUDER`] when unused).
    pub occluders: [usize; 2],
}

impl Feature {
    /// The depth feature for depth `d`: whichever of near − d and d − far is larger.
    pub fn depth(frustum: &Frustum, d: f64) -> Self {
        let far = d - frustum.far > frustum.near - d;
        Self { kind: FeatureKind::Depth { far }, sign: 1.0, occluders: [NO_OCCLUDER; 2] }
    }

    /// Evaluates the signed distance in any dual-number type.
    pub fn eval<D>(&self, frustum: &Frustum, body: &Body<D>) -> D
    where
        D: DualNum<Primitive = f64> + Copy,
    {
        let o = [body.obs[0], body.obs[1]];
        let dist = match self.kind {
            FeatureKind::Depth { far } => {
                let d = body.cam[2] - body.obs[2];
                return if far { d - frustum.far } else { D::from(frustum.near) - d };
            }
            FeatureKind::Vertex(p) => norm2(sub(o, self.point(frustum, body, p))),
            FeatureKind::Edge(a, b) => {
                let (a, b) = (self.point(frustum, body, a), self.point(frustum, body, b));
                let e = sub(b, a);
                let c = cross2(e, sub(o, a)) / norm2(e);
                if c.re() < 0.0 { -c } else { c }
            }
            FeatureKind::Crossing(s) => {
                let p: [[D; 2]; 4] = s.map(|s| self.point(frustum, body, s));
                let a = sub(p[1], p[0]);
                let b = sub(p[3], p[2]);
                let t = cross2(sub(p[2], p[0]), b) / cross2(a, b);
                let x = [p[0][0] + t * a[0], p[0][1] + t * a[1]];
                norm2(sub(o, x))
            }
            FeatureKind::Fixed(q) => norm2(sub(o, [D::from(q.x), D::from(q.y)])),
        };
        dist * self.sign
    }

    fn point<D>(&self, frustum: &Frustum, v: &Body<D>, s: PointSource) -> [D; 2]
    where
        D: DualNum<Primitive = f64> + Copy,
    {
        let depth = v.cam[2] - v.obs[2];
        match s {
            PointSource::FootprintCorner { sx, sy } => {
                [v.cam[0] + depth * (sx * frustum.tan_half_x), v.cam[1] + depth * (sy * frustum.tan_half_y)]
            }
            PointSource::Apex => [v.cam[0], v.cam[1]],
            PointSource::ShadowVertex { slot, offset } => {
                let p = &v.occ[slot as usize];
                let lambda = depth / (v.cam[2] - p[2]);
                [v.cam[0] + (p[0] + offset.x - v.cam[0]) * lambda, v.cam[1] + (p[1] + offset.y - v.cam[1]) * lambda]
            }
        }
    }

    /// The signed distance in plain floating point.
    pub fn value(&self, frustum: &Frustum, cam: Vector3<f64>, obs: Vector3<f64>, occluders: &[Vector3<f64>]) -> f64 {
        let body = Body::<f64>::new(cam, obs, self.slots(occluders));
        self.eval(frustum, &body)
    }

    /// Value and gradient of the signed distance.
    ///
    /// The dual numbers carry only the coordinates the feature depends on: 6 (camera, observed
    /// point) for a footprint or depth feature, 9 with one occluder, 12 with two. Each
    /// derivative component is computed by the same operations whatever the dimension, so the
    /// result is the same to the bit as with all 12; the gradient's cost falls with the
    /// dimension (it is most of the cost of a feature).
    pub fn gradient(
        &self,
        frustum: &Frustum,
        cam: Vector3<f64>,
        obs: Vector3<f64>,
        occluders: &[Vector3<f64>],
    ) -> (f64, SdGradient) {
        match self.occluders.iter().rposition(|&k| k != NO_OCCLUDER) {
            None => self.gradient_in::<6>(frustum, cam, obs, occluders),
            Some(0) => self.gradient_in::<9>(frustum, cam, obs, occluders),
            Some(_) => self.gradient_in::<FEATURE_VARS>(frustum, cam, obs, occluders),
        }
    }

    /// [`Self::gradient`] with dual numbers of dimension `N` (6, 9 or 12): the occluder slots
    /// past the first N/3 − 2 are constants.
    fn gradient_in<const N: usize>(
        &self,
        frustum: &Frustum,
        cam: Vector3<f64>,
        obs: Vector3<f64>,
        occluders: &[Vector3<f64>],
    ) -> (f64, SdGradient) {
        let slots = self.slots(occluders);
        let seed = |v: Vector3<f64>, base: usize| -> [DualSVec64<N>; 3] {
            [0, 1, 2].map(|a| {
                let x = DualSVec64::<N>::from_re(v[a]);
                if base + a < N { x.derivative(base + a) } else { x }
            })
        };
        let body = Body { cam: seed(cam, 0), obs: seed(obs, 3), occ: [seed(slots[0], 6), seed(slots[1], 9)] };
        let r = self.eval(frustum, &body);
        let g = r.eps.unwrap_generic(nalgebra::Const::<N>, nalgebra::U1);
        // A zero distance to a vertex has no derivative (norm at 0): report zero, not NaN.
        let finite = g.iter().all(|x| x.is_finite());
        let get = |b: usize| {
            if finite && b + 2 < N { Vector3::new(g[b], g[b + 1], g[b + 2]) } else { Vector3::zeros() }
        };
        let mut grad = SdGradient { camera: get(0), observed: get(3), occluders: [(NO_OCCLUDER, Vector3::zeros()); 2] };
        for s in 0..2 {
            if self.occluders[s] != NO_OCCLUDER {
                grad.occluders[s] = (self.occluders[s], get(6 + 3 * s));
            }
        }
        (r.re, grad)
    }

    fn slots(&self, occluders: &[Vector3<f64>]) -> [Vector3<f64>; 2] {
        self.occluders.map(|k| if k == NO_OCCLUDER { Vector3::new(0.0, 0.0, 1.0) } else { occluders[k] })
    }
}

/// The 12 coordinates a feature depends on, in a dual-number type.
#[derive(Debug, Clone, Copy)]
pub struct Body<D> {
    /// Camera position.
    pub cam: [D; 3],
    /// Observed point.
    pub obs: [D; 3],
    /// Occluder centres in slots A and B.
    pub occ: [[D; 3]; 2],
}

impl Body<f64> {
    fn new(cam: Vector3<f64>, obs: Vector3<f64>, occ: [Vector3<f64>; 2]) -> Self {
        Self { cam: cam.into(), obs: obs.into(), occ: occ.map(Into::into) }
    }
}

/// Gradient of a signed distance with respect to the positions it depends on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SdGradient {
    /// ∂sd/∂(camera position).
    pub camera: Vector3<f64>,
    /// ∂sd/∂(observed point).
    pub observed: Vector3<f64>,
    /// (occluder index, ∂sd/∂(occluder centre)) for up to two occluders ([`NO_OCCLUDER`] when
    /// unused).
    pub occluders: [(usize, Vector3<f64>); 2],
}

#[inline]
fn sub<D: DualNum<Primitive = f64> + Copy>(a: [D; 2], b: [D; 2]) -> [D; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

#[inline]
fn cross2<D: DualNum<Primitive = f64> + Copy>(a: [D; 2], b: [D; 2]) -> D {
    a[0] * b[1] - a[1] * b[0]
}

#[inline]
fn norm2<D: DualNum<Primitive = f64> + Copy>(a: [D; 2]) -> D {
    (a[0] * a[0] + a[1] * a[1]).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::settings::SensorSettings;

    /// The reduced dual dimensions give the 12-dimensional gradient to the bit, on every kind of
    /// feature with zero, one and two occluders.
    #[test]
    fn reduced_dimensions_give_the_full_gradient_bit_for_bit() {
        let frustum = Frustum::from_settings(&SensorSettings::default());
        let cam = Vector3::new(0.3, -0.2, 3.1);
        let obs = Vector3::new(0.1, 0.25, 0.0);
        let bodies = [Vector3::new(0.2, 0.1, 2.0), Vector3::new(-0.1, 0.3, 1.4)];
        let corner = |sx, sy| PointSource::FootprintCorner { sx, sy };
        let shadow = |slot, x, y| PointSource::ShadowVertex { slot, offset: Vector2::new(x, y) };
        let none = [NO_OCCLUDER; 2];
        let features = [
            Feature { kind: FeatureKind::Depth { far: true }, sign: 1.0, occluders: none },
            Feature { kind: FeatureKind::Vertex(corner(1.0, -1.0)), sign: 1.0, occluders: none },
            Feature { kind: FeatureKind::Edge(corner(-1.0, 1.0), corner(1.0, 1.0)), sign: -1.0, occluders: none },
            Feature { kind: FeatureKind::Vertex(shadow(0, 0.1, 0.1)), sign: 1.0, occluders: [1, NO_OCCLUDER] },
            Feature {
                kind: FeatureKind::Edge(shadow(0, -0.1, 0.1), shadow(0, 0.1, 0.1)),
                sign: 1.0,
                occluders: [0, NO_OCCLUDER],
            },
            Feature {
                kind: FeatureKind::Crossing([
                    shadow(0, -0.1, 0.1),
                    shadow(0, 0.1, 0.1),
                    shadow(1, 0.1, -0.1),
                    shadow(1, 0.1, 0.1),
                ]),
                sign: 1.0,
                occluders: [0, 1],
            },
            Feature {
                kind: FeatureKind::Crossing([
                    corner(-1.0, 1.0),
                    corner(1.0, 1.0),
                    shadow(0, 0.1, -0.1),
                    shadow(0, 0.1, 0.1),
                ]),
                sign: -1.0,
                occluders: [1, NO_OCCLUDER],
            },
        ];
        let mut dims = std::collections::BTreeSet::new();
        for f in features {
            dims.insert(f.occluders.iter().filter(|&&k| k != NO_OCCLUDER).count());
            let (v, g) = f.gradient(&frustum, cam, obs, &bodies);
            let (v12, g12) = f.gradient_in::<FEATURE_VARS>(&frustum, cam, obs, &bodies);
            assert_eq!(v.to_bits(), v12.to_bits(), "{f:?}");
            assert_eq!(g, g12, "{f:?}");
            assert!(
                g.observed.norm() > 0.0 || matches!(f.kind, FeatureKind::Depth { .. }),
                "a vacuous gradient: {f:?}"
            );
        }
        assert_eq!(dims.len(), 3, "features with 0, 1 and 2 occluders");
    }
}
