//! The truncated-pyramid field of view of a down-looking camera (MODEL.md §3–4).

use nalgebra::Vector2;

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
