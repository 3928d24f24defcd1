//! The truncated-pyramid field of view of a down-looking camera (MODEL.md §3–4).

use nalgebra::{Vector2, Vector3};

use crate::settings::SensorSettings;

/// Field of view shared by every camera: a truncated pyramid along −z.
///
/// A point at depth d = z_cam − z_point is inside the pyramid when d ∈ [near, far] and its
/// horizontal offset from the camera lies in the footprint rectangle with half-widths
/// d·tan(fov_x/2) × d·tan(fov_y/2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frustum {
    /// tan(fov_x / 2).
    pub tan_half_x: f64,
    /// tan(fov_y / 2).
    pub tan_half_y: f64,
    /// Minimum depth, metres.
    pub near: f64,
    /// Maximum depth, metres.
    pub far: f64,
}

impl Frustum {
    /// The frustum of `[sensor]` settings.
    pub fn from_settings(s: &SensorSettings) -> Self {
        Self {
            tan_half_x: (s.fov_x_deg.to_radians() / 2.0).tan(),
            tan_half_y: (s.fov_y_deg.to_radians() / 2.0).tan(),
            near: s.near,
            far: s.far,
        }
    }

    /// Footprint half-widths at depth `d` (the cross-section of the pyramid).
    pub fn half_widths(&self, d: f64) -> Vector2<f64> {
        Vector2::new(d * self.tan_half_x, d * self.tan_half_y)
    }

    /// Depth signed distance max(near − d, d − far): negative inside the depth range.
    pub fn depth_signed_distance(&self, d: f64) -> f64 {
        (self.near - d).max(d - self.far)
    }
}

/// ln σ(x) = −ln(1 + e^(−x)), without overflow.
fn ln_sigmoid(x: f64) -> f64 {
    if x >= 0.0 { -(-x).exp().ln_1p() } else { x - x.exp().ln_1p() }
}

/// σ(x) = 1 / (1 + e^(−x)), without overflow.
fn sigmoid(x: f64) -> f64 {
    if x >= 0.0 {
        1.0 / (1.0 + (-x).exp())
    } else {
        let e = x.exp();
        e / (1.0 + e)
    }
}

/// ln(σ(x₁) − σ(x₂)) for x₁ ≥ x₂, and its derivatives with respect to x₁ and x₂, without the
/// cancellation of σ(x₁) + σ(−x₂) − 1 far outside the interval (both sigmoids near 0 or 1).
fn ln_sigmoid_difference(x1: f64, x2: f64) -> (f64, f64, f64) {
    if x1 <= x2 {
        return (f64::NEG_INFINITY, 0.0, 0.0);
    }
    // σ(x₁) − σ(x₂) = σ(−x₂) − σ(−x₁): take the form whose arguments lean negative.
    let flipped = x1 + x2 > 0.0;
    let (u, v) = if flipped { (-x2, -x1) } else { (x1, x2) };
    // σ(u) − σ(v) = eᵘ (1 − e^(v − u)) / ((1 + eᵘ)(1 + eᵛ)).
    let (ln_su, ln_sv) = (ln_sigmoid(-u), ln_sigmoid(-v));
    let ln_f = u + (-(v - u).exp_m1()).ln() + ln_su + ln_sv;
    // ln σ(x) and ln σ(−x) for x = x₁, x₂: one of each pair is ln σ(−u) or ln σ(−v) above.
    let (ls1, lm1, ls2, lm2) = if flipped {
        (ln_sv, ln_sigmoid(-x1), ln_su, ln_sigmoid(-x2))
    } else {
        (ln_sigmoid(x1), ln_su, ln_sigmoid(x2), ln_sv)
    };
    // d/dx σ(x) = σ(x) σ(−x); divided by the difference in logarithms (no underflow).
    (ln_f, (ls1 + lm1 - ln_f).exp(), -(ls2 + lm2 - ln_f).exp())
}

/// The footprint part of the smooth availability, replaced by a smooth box membership.
///
/// With the observed point at `rel` = observed − camera, depth d = −rel_z, horizontal offset
/// e = rel_xy and footprint half-widths a = d·tan(fov/2), the frustum's own signed distance is
/// the box distance sd_F = max(sd_box(e; a), near − d, d − far) (what [`crate::geometry::Visibility`]
/// returns when nothing occludes the point), and its smooth availability σ(−s·sd_F) sees only the
/// nearest face: its gradient flips across the footprint's medial axis, which is where a planner
/// that centres a target in a footprint ends up. The soft box membership
///
/// ```text
/// m = Π_{x, y} [σ(s(a − e)) + σ(s(a + e)) − 1] · [σ(s_d(d − near)) + σ(s_d(far − d)) − 1]
/// ```
///
/// (s the pair's slope, flattened for its horizontal uncertainty; s_d = `depth_slope`, the
/// sharp one: the depth of a pair is known far better than its horizontal offset)
/// is smooth everywhere, tends to the same indicator as s → ∞, and with the probit slope of an
/// uncertain point (MODEL.md §11.6) approximates the probability that the point lies in the
/// footprint (within 0.06 in a test against Monte Carlo): every face counts, so a footprint
/// smaller than the uncertainty gets a small m, where the nearest face alone says ½ or more at
/// its centre.
///
/// Returns (ln ρ, ∂ ln ρ/∂rel) for the ratio ρ = m / σ(−s·sd_F): multiplying the
/// occlusion-aware δ = σ(−s·sd) by ρ gives exactly m where nothing occludes the point (the two
/// nearest-face terms cancel), and keeps the shadows' effect σ(−s·sd)/σ(−s·sd_F) ≤ 1 where
/// something does (occlusion only raises sd), so δ·ρ ≤ m ≤ 1. `None` for a point level with or
/// above the camera (no footprint; δ is kept).
pub fn footprint_log_ratio(
    frustum: &Frustum,
    rel: Vector3<f64>,
    slope: f64,
    depth_slope: f64,
) -> Option<(f64, Vector3<f64>)> {
    let d = -rel.z;
    if d <= 0.0 {
        return None;
    }
    let t = [frustum.tan_half_x, frustum.tan_half_y];
    let e = [rel.x, rel.y];
    // Soft membership: ln m and ∂ ln m/∂(e_x, e_y, d), one factor σ(x₁) − σ(x₂) per axis.
    let mut ln_m = 0.0;
    let mut dm = [0.0; 3];
    for axis in 0..2 {
        let a = d * t[axis];
        let (x1, x2) = (slope * (a - e[axis]), slope * (-a - e[axis]));
        let (ln_f, d1, d2) = ln_sigmoid_difference(x1, x2);
        ln_m += ln_f;
        // x₁ = s(a − e), x₂ = s(−a − e), a = d·t.
        dm[axis] += -slope * (d1 + d2);
        dm[2] += slope * t[axis] * (d1 - d2);
    }
    let (ln_f, d1, d2) = ln_sigmoid_difference(depth_slope * (d - frustum.near), depth_slope * (d - frustum.far));
    ln_m += ln_f;
    dm[2] += depth_slope * (d1 + d2);
    // The frustum's signed distance (box distance in the plane, then the depth planes) and its
    // gradient with respect to (e_x, e_y, d).
    let u = [e[0].abs() - d * t[0], e[1].abs() - d * t[1]];
    let sgn = [if e[0] < 0.0 { -1.0 } else { 1.0 }, if e[1] < 0.0 { -1.0 } else { 1.0 }];
    let (mut sd, mut dsd) = if u[0] <= 0.0 && u[1] <= 0.0 {
        let a = if u[0] >= u[1] { 0 } else { 1 };
        let mut g = [0.0; 3];
        g[a] = sgn[a];
        g[2] = -t[a];
        (u[a], g)
    } else {
        let (v0, v1) = (u[0].max(0.0), u[1].max(0.0));
        let norm = (v0 * v0 + v1 * v1).sqrt();
        let (g0, g1) = (v0 / norm, v1 / norm);
        (norm, [g0 * sgn[0], g1 * sgn[1], -(g0 * t[0] + g1 * t[1])])
    };
    let s_depth = frustum.depth_signed_distance(d);
    if s_depth > sd {
        sd = s_depth;
        dsd = [0.0, 0.0, if frustum.near - d >= d - frustum.far { -1.0 } else { 1.0 }];
    }
    // ln σ(−s·sd_F) and its derivative −s (1 − σ(−s·sd_F)).
    let ln_f = ln_sigmoid(-slope * sd);
    let df = -slope * (1.0 - sigmoid(-slope * sd));
    let ln_ratio = ln_m - ln_f;
    let g = |k: usize| dm[k] - df * dsd[k];
    // (e_x, e_y, d) = (rel_x, rel_y, −rel_z).
    Some((ln_ratio, Vector3::new(g(0), g(1), -g(2))))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{OcclusionMode, Query, Visibility, smooth_availability};
    use crate::settings::Scenario;
    use rand::{RngExt, SeedableRng};

    fn frustum() -> Frustum {
        Frustum::from_settings(&Scenario::default().sensor)
    }

    /// The soft box membership of the docs, computed directly (not through logarithms).
    fn membership(f: &Frustum, rel: Vector3<f64>, s: f64, s_d: f64) -> f64 {
        let d = -rel.z;
        let soft = |lo: f64, x: f64, hi: f64, s: f64| sigmoid(s * (hi - x)) + sigmoid(s * (x - lo)) - 1.0;
        let (ax, ay) = (d * f.tan_half_x, d * f.tan_half_y);
        soft(-ax, rel.x, ax, s) * soft(-ay, rel.y, ay, s) * soft(f.near, d, f.far, s_d)
    }

    fn random_rel(rng: &mut rand_chacha::ChaCha8Rng) -> Vector3<f64> {
        Vector3::new(rng.random_range(-1.5..1.5), rng.random_range(-1.5..1.5), -rng.random_range(0.05..3.4))
    }

    #[test]
    fn unoccluded_availability_becomes_the_soft_membership() {
        // Nothing occludes a lone camera's view, so Visibility's sd is the frustum's own and
        // σ(−s·sd)·ρ must equal the soft membership m, computed independently.
        let f = frustum();
        let mut vis = Visibility::from_scenario(&Scenario::default());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut inside = 0;
        for _ in 0..2000 {
            let rel = random_rel(&mut rng);
            let s = rng.random_range(3.0..30.0);
            let cam = Vector3::new(0.2, -0.1, 3.5);
            let q = Query { camera: cam, observed: cam + rel, bodies: &[], skip: [usize::MAX; 2] };
            let sd = vis.signed_distance(&q, OcclusionMode::Occluding, f64::INFINITY);
            let s_d = rng.random_range(3.0..30.0);
            let (ln_ratio, _) = footprint_log_ratio(&f, rel, s, s_d).unwrap();
            let delta = smooth_availability(sd.value, s) * ln_ratio.exp();
            let m = membership(&f, rel, s, s_d);
            assert!((delta - m).abs() <= 1e-12 + 1e-9 * m, "rel {rel:?}, s {s}: {delta} vs {m}");
            assert!(delta <= 1.0 + 1e-12, "δ = {delta} > 1");
            inside += usize::from(sd.value < 0.0);
        }
        assert!(inside > 200, "only {inside} points inside a footprint");
        assert!(footprint_log_ratio(&f, Vector3::new(0.1, 0.0, 0.2), 20.0, 20.0).is_none(), "above the camera");
    }

    #[test]
    fn footprint_ratio_gradient_matches_finite_differences() {
        let f = frustum();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
        let (mut compared, mut skipped) = (0, 0);
        for _ in 0..500 {
            let rel = random_rel(&mut rng);
            let s = rng.random_range(3.0..30.0);
            let s_d = rng.random_range(3.0..30.0);
            let (v, g) = footprint_log_ratio(&f, rel, s, s_d).unwrap();
            if !v.is_finite() {
                continue;
            }
            for a in 0..3 {
                let fd = |e: f64| {
                    let (mut p, mut m) = (rel, rel);
                    p[a] += e;
                    m[a] -= e;
                    (footprint_log_ratio(&f, p, s, s_d).unwrap().0 - footprint_log_ratio(&f, m, s, s_d).unwrap().0)
                        / (2.0 * e)
                };
                let (d1, d2) = (fd(1e-6), fd(5e-7));
                // A kink of sd_F (the medial axis, a face of the depth range) lies within ε.
                if (d1 - d2).abs() > 1e-5 * d1.abs().max(1.0) {
                    skipped += 1;
                    continue;
                }
                assert!((d1 - g[a]).abs() <= 1e-5 * d1.abs().max(1.0), "rel {rel:?} s {s} axis {a}: {} vs {d1}", g[a]);
                compared += 1;
            }
        }
        assert!(compared > 20 * skipped.max(1), "compared {compared}, skipped {skipped}");
    }

    #[test]
    fn soft_membership_at_the_probit_slope_approximates_the_footprint_probability() {
        // A point at rel with horizontal std σ: the probability that it lies in the footprint
        // (Monte Carlo, 20,000 draws) against m at the probit slope of σ (with the sharp
        // sigmoid's s = 200 m⁻¹, so the sigmoid itself is nearly an indicator). This is what
        // the nearest-face term cannot do: at the centre of a footprint much smaller than σ
        // it says about ½.
        use rand_distr::{Distribution, Normal};
        let f = frustum();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(21);
        let s = 200.0;
        let mut worst: f64 = 0.0;
        for (depth, offset, sigma) in
            [(0.5, 0.0, 0.2), (0.5, 0.1, 0.05), (1.0, 0.3, 0.1), (2.0, 0.0, 0.5), (0.4, 0.05, 0.3)]
        {
            let rel = Vector3::new(offset, 0.0, -depth);
            let normal = Normal::new(0.0, sigma).unwrap();
            let draws = 20_000;
            let h = f.half_widths(depth);
            let hits = (0..draws)
                .filter(|_| {
                    let (x, y) = (offset + normal.sample(&mut rng), normal.sample(&mut rng));
                    x.abs() <= h.x && y.abs() <= h.y
                })
                .count();
            let p = hits as f64 / draws as f64;
            let s_eff = s / (1.0 + std::f64::consts::PI * s * s * sigma * sigma / 8.0).sqrt();
            let m = membership(&f, rel, s_eff, s);
            worst = worst.max((m - p).abs());
            if sigma > 1.5 * h.x {
                // The nearest face alone: σ(s_eff · distance to it), at least ½ inside.
                let nearest = smooth_availability(-(h.y - rel.y.abs()).min(h.x - rel.x.abs()), s_eff);
                assert!(nearest > 0.5 && p < 0.3, "nearest-face {nearest}, probability {p}");
            }
        }
        // The logistic's tails are heavier than the Gaussian's, so m errs low, by up to 0.06
        // here (0.74 against 0.80 for a 2 m deep footprint under σ = 0.5 m); the Monte Carlo
        // error is 0.004.
        assert!(worst < 0.06, "largest error {worst}");
    }
}
