//! The world's sections: `[world]` (time step), `[[cameras]]`, `[sensor]`, `[visibility]` and
//! `[workspace]`.

use serde::{Deserialize, Serialize};

use super::MAX_COORDINATE;
use super::validate::{check, nonnegative, positive};
use crate::error::SettingsError;

use super::exact;

/// `[world]`: time discretisation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct WorldSettings {
    /// Length of one time step Δt in seconds (paper IV: 0.1 s).
    pub dt: f64,
}

impl Default for WorldSettings {
    fn default() -> Self {
        Self { dt: 0.1 }
    }
}

/// `[[cameras]]`: one fixed, down-looking camera.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct FixedCameraSettings {
    /// Position of the camera centre in the world frame, metres (default: 4 m above the origin).
    #[serde(deserialize_with = "exact::array")]
    pub position: [f64; 3],
    /// Frames per second (MODEL.md §3.2): the camera captures at t = j / rate_hz, j = 1, 2, …
    /// (default, when absent: at the end of every step, the paper's clock).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rate_hz: Option<f64>,
    /// Seconds from a capture to its measurement reaching the filter (MODEL.md §3.2); a late
    /// measurement is fused at its capture time by replaying the filter.
    pub latency_s: f64,
}

impl FixedCameraSettings {
    /// A camera at `position` on the paper's clock (every step, no latency).
    pub fn at(position: [f64; 3]) -> Self {
        Self { position, ..Self::default() }
    }
}

impl Default for FixedCameraSettings {
    fn default() -> Self {
        Self { position: [0.0, 0.0, 4.0], rate_hz: None, latency_s: 0.0 }
    }
}

/// `[sensor]`: the truncated-pyramid field of view shared by every camera and the noise model
/// R(d) = σ₀² (1 + k² d⁴) I₃.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct SensorSettings {
    /// Full field-of-view angle along world x, degrees (with a pixel `model`, derived from
    /// `focal_px` and `image_px`).
    pub fov_x_deg: f64,
    /// Full field-of-view angle along world y, degrees (likewise).
    pub fov_y_deg: f64,
    /// Near plane: minimum depth (camera altitude minus point altitude) that is seen, metres.
    pub near: f64,
    /// Far plane: maximum depth that is seen, metres ("3-metre high truncated pyramid").
    pub far: f64,
    /// Measurement standard deviation at zero distance σ₀, metres.
    pub sigma0: f64,
    /// Quartic growth factor k of the noise, m⁻².
    pub noise_k: f64,
    /// Each detection of a target says which target it is (the paper's). With `false` a camera
    /// reports unlabelled detections and the filter associates them with the targets
    /// (`sensor.association`, MODEL.md §5.1). Measurements of quadrotors stay labelled.
    pub labelled: bool,
    /// Probability p_D that a camera that sees a target detects it (per camera, target and
    /// step), in (0, 1]. The planner's availability of a target pair is p_D·δ.
    pub detection_probability: f64,
    /// False detections per camera per step (the mean of a Poisson count), uniform over the
    /// camera's footprint on the ground; only with `labelled = false` (a false detection has
    /// no label).
    pub clutter_rate: f64,
    /// How the filter assigns unlabelled detections to targets: "jpda" (joint probabilistic
    /// data association, the default) or "gnn" (global nearest neighbour with gating: the most
    /// probable joint event only, which clutter can lead away from its target, MODEL.md §5.1).
    pub association: Association,
    /// Gate of the association: a detection is a candidate for a target when its innovation's
    /// squared Mahalanobis distance is below the χ² quantile (3 degrees of freedom) of this
    /// probability, in (0, 1).
    pub gate_probability: f64,
    /// With JPDA, the association weight β that one of a camera's detections of a target must
    /// carry in its scan for the scan's detections of that target to move the quadrotors'
    /// estimates too; below it they inform the target alone (a Schmidt update): an ambiguous
    /// scan, whose detections may be clutter, would drag the camera's own position estimate
    /// (MODEL.md §5.1). In [0, 1]; 0: every detection of a confident track moves them.
    pub localizing_weight: f64,
    /// What a camera measures (MODEL.md §3.1): "position" (the paper's: the observed's position,
    /// absolute for a fixed camera and relative for a quadrotor, R = r(d)·I₃), "pixel" (a
    /// pinhole camera's image point (u, v), bearing only) or "pixel-depth" (the image point and
    /// the depth, an RGB-D camera). With a pixel model the field of view follows from
    /// `focal_px` and `image_px`: a settings file or `--set` applies that rule
    /// ([`Scenario::validated`](super::Scenario::validated)); in code, set the model with
    /// [`SensorSettings::set_model`].
    pub model: SensorKind,
    /// Focal length of the pinhole cameras, pixels (pixel models only).
    pub focal_px: f64,
    /// Image width and height, pixels (pixel models only): the field of view is
    /// 2·atan(w / 2f) × 2·atan(h / 2f).
    #[serde(deserialize_with = "exact::array")]
    pub image_px: [f64; 2],
    /// Standard deviation of an image coordinate, pixels (pixel models only).
    pub pixel_sigma: f64,
    /// Frames per second of the quadrotors' on-board cameras, which capture together at
    /// t = j / rate_hz, j = 1, 2, … (MODEL.md §3.2; default, when absent: at the end of every
    /// step, the paper's clock).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rate_hz: Option<f64>,
    /// Seconds from an on-board capture to its measurement reaching the filter (MODEL.md §3.2).
    pub latency_s: f64,
}

/// What a camera measures (`sensor.model`, MODEL.md §3.1).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "kebab-case")]
pub enum SensorKind {
    /// The observed's 3D position (the paper's).
    #[default]
    Position,
    /// A pinhole camera's image point (u, v) of the observed, in pixels: bearing only.
    Pixel,
    /// The image point and the depth z_cam − z_obs (an RGB-D camera), the depth with the
    /// quartic noise r(depth).
    PixelDepth,
}

impl SensorKind {
    /// The word of the settings file.
    pub fn name(self) -> &'static str {
        match self {
            Self::Position => "position",
            Self::Pixel => "pixel",
            Self::PixelDepth => "pixel-depth",
        }
    }
}

impl SensorSettings {
    /// The full field-of-view angles (x, y) in degrees that `focal_px` and `image_px` give a
    /// pinhole camera: 2·atan(w / 2f), 2·atan(h / 2f).
    pub fn pinhole_fov_deg(&self) -> [f64; 2] {
        self.image_px.map(|w| 2.0 * (w / (2.0 * self.focal_px)).atan().to_degrees())
    }
}

impl Default for SensorSettings {
    fn default() -> Self {
        Self {
            fov_x_deg: 50.0,
            fov_y_deg: 40.0,
            near: 0.3,
            far: 3.0,
            sigma0: 0.02,
            noise_k: 5.0,
            labelled: true,
            detection_probability: 1.0,
            clutter_rate: 0.0,
            association: Association::Jpda,
            gate_probability: 0.999,
            localizing_weight: 0.9,
            model: SensorKind::Position,
            focal_px: 686.0,
            image_px: [640.0, 480.0],
            pixel_sigma: 1.0,
            rate_hz: None,
            latency_s: 0.0,
        }
    }
}

/// Data association of unlabelled detections (MODEL.md §5.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum Association {
    /// Global nearest neighbour: per camera and step, the most probable joint event (the
    /// assignment of detections to gated targets that maximises the summed log-likelihood
    /// ratios against clutter, Kuhn–Munkres); each assigned detection is fused as a labelled
    /// one.
    Gnn,
    /// Joint probabilistic data association (the default): per camera and step, every feasible
    /// joint event (each detection to at most one gated target, each target at most one
    /// detection) weighed by its likelihood, p_D, the predicted availability and the clutter
    /// density; each target fused with its detections' combined innovation (the PDA update
    /// with its spread term).
    Jpda,
}

/// `[visibility]`: the smooth availability δ = 1/(1 + exp(s·sd)) used by the planner.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct VisibilitySettings {
    /// Sigmoid slope s, m⁻¹.
    pub slope: f64,
    /// The signed distance of a point level with or above the camera (depth d ≤ 0), where the
    /// footprint is not defined (MODEL.md §4).
    pub above_camera: AboveCamera,
}

impl Default for VisibilitySettings {
    fn default() -> Self {
        Self { slope: 20.0, above_camera: AboveCamera::Apex }
    }
}

/// The signed distance of a point level with or above a down-looking camera (depth d ≤ 0),
/// MODEL.md §4. Either way the point is never visible (sd ≥ near > 0); the choice only changes
/// the planner's smooth availability of such points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum AboveCamera {
    /// sd = max(s_depth, ρ), ρ the horizontal distance from the camera: the limit of the
    /// footprint term as the footprint shrinks to the camera's apex at d → 0⁺, so sd is
    /// continuous across d = 0, and a quadrotor above another one far away is as unavailable as
    /// its distance says. The default.
    Apex,
    /// sd = s_depth = near − d, whatever the horizontal distance (the model as first specified,
    /// kept by [`Scenario::as_published`]): a point just above the camera 10 m away has
    /// δ ≈ σ(−s·near) ≈ 2.5·10⁻³, above the pruning threshold, and sd jumps at d = 0.
    Depth,
}

/// `[workspace]`: the box the quadrotor centres must stay in (enforced by the safety layer,
/// counted on the truth by the simulator).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct WorkspaceSettings {
    /// Lowest allowed altitude, metres (default: the near plane, 0.3 m; lower, a quadrotor
    /// cannot see the ground target).
    pub floor: f64,
    /// Highest allowed altitude, metres (default, when absent: the highest fixed camera's).
    pub ceiling: Option<f64>,
    /// Allowed x range, metres.
    #[serde(deserialize_with = "exact::array")]
    pub x: [f64; 2],
    /// Allowed y range, metres.
    #[serde(deserialize_with = "exact::array")]
    pub y: [f64; 2],
}

impl Default for WorkspaceSettings {
    fn default() -> Self {
        Self { floor: 0.3, ceiling: None, x: [-3.0, 3.0], y: [-3.0, 3.0] }
    }
}

impl SensorSettings {
    /// Checks the section's own values (the field of view, the depth range, the noise).
    pub(super) fn validate(&self) -> Result<(), SettingsError> {
        let s = self;
        check("sensor.fov_x_deg", s.fov_x_deg, s.fov_x_deg > 0.0 && s.fov_x_deg < 180.0, "must lie in (0, 180)")?;
        check("sensor.fov_y_deg", s.fov_y_deg, s.fov_y_deg > 0.0 && s.fov_y_deg < 180.0, "must lie in (0, 180)")?;
        check(
            "sensor.near",
            s.near,
            (0.0..=MAX_COORDINATE).contains(&s.near),
            &format!("must be a finite number in [0, {MAX_COORDINATE:e}] m"),
        )?;
        check(
            "sensor.far",
            s.far,
            s.far > s.near,
            &format!("must be finite and greater than sensor.near = {:?}", s.near),
        )?;
        positive("sensor.sigma0", s.sigma0)?;
        nonnegative("sensor.noise_k", s.noise_k)?;
        check(
            "sensor.detection_probability",
            s.detection_probability,
            s.detection_probability > 0.0 && s.detection_probability <= 1.0,
            "must lie in (0, 1]",
        )?;
        check(
            "sensor.clutter_rate",
            s.clutter_rate,
            (0.0..=super::limits::MAX_CLUTTER_RATE).contains(&s.clutter_rate),
            &format!(
                "must be a finite number in [0, {}] false detections per camera per step",
                super::limits::MAX_CLUTTER_RATE
            ),
        )?;
        if s.clutter_rate > 0.0 && s.labelled {
            return Err(SettingsError::invalid(
                "sensor.clutter_rate",
                format!("{:?}", s.clutter_rate),
                "needs sensor.labelled = false: a false detection carries no label (set sensor.labelled = false, or clutter_rate = 0)",
            ));
        }
        check(
            "sensor.gate_probability",
            s.gate_probability,
            s.gate_probability > 0.0 && s.gate_probability < 1.0,
            "must lie in (0, 1)",
        )?;
        check(
            "sensor.localizing_weight",
            s.localizing_weight,
            (0.0..=1.0).contains(&s.localizing_weight),
            "must lie in [0, 1]",
        )?;
        if s.model != SensorKind::Position {
            positive("sensor.focal_px", s.focal_px)?;
            for (a, w) in s.image_px.iter().enumerate() {
                check(&format!("sensor.image_px[{a}]"), *w, w.is_finite() && *w >= 1.0, "must be at least 1 pixel")?;
            }
            positive("sensor.pixel_sigma", s.pixel_sigma)?;
        }
        Ok(())
    }

    /// Sets `model` and, with a pixel model, the field of view that follows from it
    /// ([`Self::pinhole_fov_deg`]).
    pub fn set_model(&mut self, model: SensorKind) {
        self.model = model;
        self.normalize();
    }

    /// With a pixel model, sets `fov_x_deg` and `fov_y_deg` to the pinhole's
    /// ([`Self::pinhole_fov_deg`]), so that every user of the field of view sees the camera's
    /// (a value given for them is replaced: the image and the focal length decide).
    pub(super) fn normalize(&mut self) {
        if self.model != SensorKind::Position {
            [self.fov_x_deg, self.fov_y_deg] = self.pinhole_fov_deg();
        }
    }
}

impl VisibilitySettings {
    /// Checks the section's own values.
    pub(super) fn validate(&self) -> Result<(), SettingsError> {
        positive("visibility.slope", self.slope)?;
        Ok(())
    }
}
