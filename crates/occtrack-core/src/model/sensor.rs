//! What a camera measures (MODEL.md §3.1): the paper's position fixes, or a pinhole camera's
//! image point, with or without a depth reading.
//!
//! Every model is a function of the observed's position relative to the camera,
//! Δ = p_obs − c (c the fixed camera's position or the observing quadrotor's), in the world
//! frame. Every camera looks down (−z) with its image axes along world x and y, so the depth
//! is d = −Δ_z and, with the focal length f in pixels and the principal point at the image
//! centre,
//!
//! ```text
//! pixel:        z = (u, v) = (f Δx / d, f Δy / d) + v_px,        v_px ~ N(0, σ_px² I₂)
//! pixel-depth:  z = (u, v, d) + (v_px, v_d),                      v_d ~ N(0, r(d))
//! J_π = ∂(u, v)/∂Δ = (f / d) [[1, 0, a], [0, 1, b]],   a = Δx / d, b = Δy / d
//! ```
//!
//! (∂d/∂Δ = (0, 0, −1)). The state Jacobian is J_π times the position model's constant ±1
//! Jacobian ([`super::SparseJacobian`]): H = J_π H_pos. The information a measurement carries
//! about Δ is the 3 × 3 block
//!
//! ```text
//! A(Δ) = J_πᵀ J_π / σ_px² = (f / (σ_px d))² N(a, b),   N = [[1, 0, a], [0, 1, b], [a, b, a² + b²]]
//! ```
//!
//! of rank 2 (nothing along the line of sight: bearing only), plus e_z e_zᵀ / r(d) with the
//! depth. The position model's is I₃ / r(‖Δ‖).
//!
//! **Depth floor.** The image point is undefined at d ≤ 0 (level with or above the camera). A
//! real measurement is taken from the near plane on, but an estimate or a planned position may
//! come closer, so every formula uses d̄ = max(d, d_min), d_min = max(near / 2, 0.05 m), with
//! zero derivative with respect to d below it.
//!
//! Measurements are carried in a `Vector3`: a pixel model's third component is unused (zero),
//! its Jacobian's third row zero and its noise's third diagonal entry 1, so the filter's 3 × 3
//! algebra holds as it is (the padding has no gain and no innovation).

use nalgebra::{Matrix3, Vector3};

use super::NoiseModel;
use crate::settings::{SensorKind, SensorSettings};

/// A pinhole camera's intrinsics as the measurement model uses them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pinhole {
    /// Focal length f, pixels.
    pub focal_px: f64,
    /// Standard deviation of an image coordinate σ_px, pixels.
    pub pixel_sigma: f64,
    /// The depth floor d_min, metres (module docs).
    pub min_depth: f64,
}

/// What a camera measures (`sensor.model`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum SensorModel {
    /// The observed's position: z = Δ (relative) or p_obs (a fixed camera), R = r(‖Δ‖)·I₃.
    #[default]
    Position,
    /// The image point (u, v).
    Pixel(Pinhole),
    /// The image point and the depth (u, v, d).
    PixelDepth(Pinhole),
}

impl SensorModel {
    /// The model of `[sensor]` settings.
    pub fn from_settings(s: &SensorSettings) -> Self {
        let pinhole = Pinhole { focal_px: s.focal_px, pixel_sigma: s.pixel_sigma, min_depth: (0.5 * s.near).max(0.05) };
        match s.model {
            SensorKind::Position => Self::Position,
            SensorKind::Pixel => Self::Pixel(pinhole),
            SensorKind::PixelDepth => Self::PixelDepth(pinhole),
        }
    }

    /// The number of components of a measurement (3, 2 or 3).
    pub fn dim(&self) -> usize {
        match self {
            Self::Pixel(_) => 2,
            _ => 3,
        }
    }

    /// The paper's position model (isotropic noise, constant Jacobian: the filter's and the
    /// planner's fast paths).
    pub fn is_position(&self) -> bool {
        matches!(self, Self::Position)
    }

    fn pinhole(&self) -> Option<&Pinhole> {
        match self {
            Self::Position => None,
            Self::Pixel(p) | Self::PixelDepth(p) => Some(p),
        }
    }

    /// The depth d̄ = max(−Δ_z, d_min) the formulas use, and whether the floor is active.
    fn depth(p: &Pinhole, rel: &Vector3<f64>) -> (f64, bool) {
        let d = -rel.z;
        if d > p.min_depth { (d, false) } else { (p.min_depth, true) }
    }

    /// g(Δ) of a pixel model: (u, v, 0) or (u, v, d̄). For the position model Δ itself (the
    /// caller adds the fixed camera's position back: its measurement is absolute).
    pub fn predict(&self, rel: &Vector3<f64>) -> Vector3<f64> {
        match self {
            Self::Position => *rel,
            Self::Pixel(p) | Self::PixelDepth(p) => {
                let (d, _) = Self::depth(p, rel);
                let depth = if matches!(self, Self::PixelDepth(_)) { d } else { 0.0 };
                Vector3::new(p.focal_px * rel.x / d, p.focal_px * rel.y / d, depth)
            }
        }
    }

    /// ∂g/∂Δ (3 × 3; a pixel model's third row zero). I₃ for the position model.
    pub fn jacobian(&self, rel: &Vector3<f64>) -> Matrix3<f64> {
        match self {
            Self::Position => Matrix3::identity(),
            Self::Pixel(p) | Self::PixelDepth(p) => {
                let (d, floor) = Self::depth(p, rel);
                let c = p.focal_px / d;
                // With the floor active, d̄ is a constant: no column along z.
                let (a, b) = if floor { (0.0, 0.0) } else { (rel.x / d, rel.y / d) };
                let last = if matches!(self, Self::PixelDepth(_)) && !floor { -1.0 } else { 0.0 };
                Matrix3::new(c, 0.0, c * a, 0.0, c, c * b, 0.0, 0.0, last)
            }
        }
    }

    /// The noise covariance R (3 × 3, diagonal) at Δ: r(‖Δ‖)·I₃, diag(σ_px², σ_px², 1) (the
    /// third entry pads) or diag(σ_px², σ_px², r(d̄)).
    pub fn noise(&self, rel: &Vector3<f64>, noise: &NoiseModel) -> Matrix3<f64> {
        match self {
            Self::Position => noise.covariance(rel.norm()),
            Self::Pixel(p) => Matrix3::from_diagonal(&Vector3::new(p.pixel_sigma.powi(2), p.pixel_sigma.powi(2), 1.0)),
            Self::PixelDepth(p) => {
                let (d, _) = Self::depth(p, rel);
                Matrix3::from_diagonal(&Vector3::new(p.pixel_sigma.powi(2), p.pixel_sigma.powi(2), noise.variance(d)))
            }
        }
    }

    /// The variance a log records for a measurement at Δ: r(‖Δ‖) (position, m²), σ_px² (pixel,
    /// px²), r(d̄) (pixel-depth: the depth's, m²).
    pub fn logged_variance(&self, rel: &Vector3<f64>, noise: &NoiseModel) -> f64 {
        match self {
            Self::Position => noise.variance(rel.norm()),
            Self::Pixel(p) => p.pixel_sigma.powi(2),
            Self::PixelDepth(p) => noise.variance(Self::depth(p, rel).0),
        }
    }

    /// The information block A(Δ) = Jᵀ R⁻¹ J about Δ (module docs) and its derivatives
    /// ∂A/∂Δ_c, c = x, y, z, for a pixel model (`None` for the position model, whose
    /// information I₃ / r(‖Δ‖) the planner handles as a scalar weight).
    pub fn information(&self, rel: &Vector3<f64>, noise: &NoiseModel) -> Option<(Matrix3<f64>, [Matrix3<f64>; 3])> {
        let p = self.pinhole()?;
        let (d, floor) = Self::depth(p, rel);
        let c = (p.focal_px / (p.pixel_sigma * d)).powi(2);
        if floor {
            // d̄ is a constant: J = (f / d̄)[[1, 0, 0], [0, 1, 0]] (and no depth row), flat in Δ.
            return Some((Matrix3::from_diagonal(&Vector3::new(c, c, 0.0)), [Matrix3::zeros(); 3]));
        }
        let (a, b) = (rel.x / d, rel.y / d);
        let n = Matrix3::new(1.0, 0.0, a, 0.0, 1.0, b, a, b, a * a + b * b);
        let dn_da = Matrix3::new(0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 2.0 * a);
        let dn_db = Matrix3::new(0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 2.0 * b);
        let mut info = n * c;
        // a = Δx / d̄, b = Δy / d̄; with the floor inactive d̄ = −Δz, so ∂a/∂Δz = a / d̄,
        // ∂c/∂Δz = 2c / d̄.
        let mut grad = [dn_da * (c / d), dn_db * (c / d), n * (2.0 * c / d) + (dn_da * a + dn_db * b) * (c / d)];
        if let Self::PixelDepth(_) = self {
            let r = noise.variance(d);
            info[(2, 2)] += 1.0 / r;
            // ∂(1/r(d))/∂Δz = r'(d) / r² (∂d/∂Δz = −1).
            grad[2][(2, 2)] += noise.variance_derivative(d) / (r * r);
        }
        Some((info, grad))
    }

    /// The Fisher information that the noise's own dependence on the state carries, as c·∇q ∇qᵀ
    /// with ∇q the gradient of the argument q of r(q) with respect to Δ: (3/2)(r'/r)² along
    /// Δ / ‖Δ‖ (position: three axes of variance r(‖Δ‖)), ½(r'/r)² along −e_z (pixel-depth: one
    /// axis of variance r(d)); `None` when there is none (pixel, or Δ = 0).
    pub fn noise_information(&self, rel: &Vector3<f64>, noise: &NoiseModel) -> Option<(f64, Vector3<f64>)> {
        match self {
            Self::Position => {
                let d = rel.norm();
                (d > 0.0).then(|| (1.5 * (noise.variance_derivative(d) / noise.variance(d)).powi(2), rel / d))
            }
            Self::Pixel(_) => None,
            Self::PixelDepth(p) => {
                let (d, floor) = Self::depth(p, rel);
                (!floor).then(|| (0.5 * (noise.variance_derivative(d) / noise.variance(d)).powi(2), -Vector3::z()))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn models() -> [SensorModel; 2] {
        let p = Pinhole { focal_px: 500.0, pixel_sigma: 1.5, min_depth: 0.15 };
        [SensorModel::Pixel(p), SensorModel::PixelDepth(p)]
    }

    const NOISE: NoiseModel = NoiseModel { sigma0: 0.02, k: 5.0 };

    #[test]
    fn the_jacobian_matches_central_differences() {
        let rel = Vector3::new(0.3, -0.2, -1.4);
        for m in models() {
            let j = m.jacobian(&rel);
            for c in 0..3 {
                let h = 1e-6;
                let mut e = Vector3::zeros();
                e[c] = h;
                let fd = (m.predict(&(rel + e)) - m.predict(&(rel - e))) / (2.0 * h);
                for r in 0..3 {
                    assert!(
                        (fd[r] - j[(r, c)]).abs() <= 1e-6 * j.amax(),
                        "{m:?} ({r}, {c}): {} vs {}",
                        fd[r],
                        j[(r, c)]
                    );
                }
            }
        }
    }

    #[test]
    fn the_information_is_j_transpose_r_inverse_j_and_its_derivative_matches_differences() {
        let rel = Vector3::new(-0.4, 0.25, -2.1);
        for m in models() {
            let (info, grad) = m.information(&rel, &NOISE).unwrap();
            // Independent: J and R from their own functions, the padded row dropped.
            let j = m.jacobian(&rel);
            let r = m.noise(&rel, &NOISE);
            let rows = m.dim();
            let mut expected = Matrix3::zeros();
            for a in 0..rows {
                expected += j.row(a).transpose() * j.row(a) / r[(a, a)];
            }
            assert!((info - expected).amax() <= 1e-12 * expected.amax(), "{m:?}");
            // Bearing only: the line of sight carries nothing.
            if rows == 2 {
                assert!((info * rel).norm() <= 1e-9 * info.amax() * rel.norm());
            }
            for (c, g) in grad.iter().enumerate() {
                let h = 1e-6;
                let mut e = Vector3::zeros();
                e[c] = h;
                let fd = (m.information(&(rel + e), &NOISE).unwrap().0 - m.information(&(rel - e), &NOISE).unwrap().0)
                    / (2.0 * h);
                assert!(fd.amax() > 0.0, "a vacuous check");
                assert!((fd - g).amax() <= 1e-6 * fd.amax(), "{m:?} ∂A/∂Δ{c}: {fd} vs {g}");
            }
        }
    }

    #[test]
    fn below_the_depth_floor_everything_stays_finite_and_flat_in_depth() {
        for m in models() {
            for z in [-0.1, 0.0, 0.2] {
                let rel = Vector3::new(0.1, 0.1, z);
                let (info, grad) = m.information(&rel, &NOISE).unwrap();
                assert!(info.iter().chain(grad.iter().flat_map(|g| g.iter())).all(|v| v.is_finite()));
                assert!(grad.iter().all(|g| *g == Matrix3::zeros()));
                // The information is still J_πᵀ R⁻¹ J_π of the Jacobian used there.
                let (j, r) = (m.jacobian(&rel), m.noise(&rel, &NOISE));
                let mut expected = Matrix3::zeros();
                for a in 0..3 {
                    expected += j.row(a).transpose() * j.row(a) / r[(a, a)];
                }
                assert!((info - expected).amax() <= 1e-12 * expected.amax());
                assert!(m.predict(&rel).iter().all(|v| v.is_finite()));
                assert_eq!(m.jacobian(&rel).column(2).amax(), 0.0);
            }
        }
    }

    #[test]
    fn the_pinhole_field_of_view_is_the_image_seen_at_the_focal_length() {
        // A point at the image's corner, u = w/2, lies on the edge of the field of view.
        let s = SensorSettings { model: SensorKind::Pixel, ..SensorSettings::default() };
        let [fx, fy] = s.pinhole_fov_deg();
        let m = SensorModel::from_settings(&s);
        let d = 2.0;
        let edge = Vector3::new(d * (fx.to_radians() / 2.0).tan(), d * (fy.to_radians() / 2.0).tan(), -d);
        let z = m.predict(&edge);
        assert!((z.x - s.image_px[0] / 2.0).abs() < 1e-9 && (z.y - s.image_px[1] / 2.0).abs() < 1e-9);
    }
}
