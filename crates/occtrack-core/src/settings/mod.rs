//! Every setting of a scenario, with the defaults of `docs/MODEL.md`, loadable from TOML.
//!
//! A scenario file is a TOML document whose sections mirror the structs below. Every field is
//! optional (a missing field takes its default), unknown fields are rejected, and
//! [`Scenario::validate`] checks every value, naming the field of the first bad one:
//!
//! ```toml
//! [world]
//! dt = 0.1
//!
//! [[cameras]]
//! position = [0.0, 0.0, 4.0]
//!
//! [sensor]
//! fov_x_deg = 50.0
//! near = 0.3
//!
//! [team]
//! count = 5
//! ```
//!
//! `occtrack defaults` prints the complete file with every default.

use serde::{Deserialize, Serialize};

use crate::error::SettingsError;

mod commented;
mod limits;
mod planner;
mod simulation;
mod target;
mod team;
mod validate;
mod world;

pub use limits::*;
pub use planner::{
    BaselineSettings, PlannerSettings, RobustSettings, SafetySettings, TargetBlock, TargetObjective, TraceScaling,
};
pub use simulation::{CommunicationSettings, KillSettings, MAX_WINDOW, SimulationSettings};
pub use target::{MotionKind, TargetSettings, TrajectoryKind, TrajectorySettings};
pub use team::{QuadrotorDynamics, QuadrotorSettings, TeamSettings};
pub use world::{
    AboveCamera, Association, FixedCameraSettings, SensorKind, SensorSettings, VisibilitySettings, WorkspaceSettings,
    WorldSettings,
};

/// The complete description of a scenario: world, sensors, team, target, planner, simulation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct Scenario {
    /// Time discretisation.
    pub world: WorldSettings,
    /// Fixed (global) cameras; the paper has one, 4 m above the origin.
    pub cameras: Vec<FixedCameraSettings>,
    /// Properties shared by every camera (fixed and on board) and the measurement noise.
    pub sensor: SensorSettings,
    /// Quadrotor body, control bound and motion noise.
    pub quadrotor: QuadrotorSettings,
    /// Team size and initial configuration.
    pub team: TeamSettings,
    /// Target motion model used by the filter and the initial target uncertainty.
    pub target: TargetSettings,
    /// The smooth availability used by the planner.
    pub visibility: VisibilitySettings,
    /// The paper's planner (MODEL.md §6).
    pub planner: PlannerSettings,
    /// The sampling and level-based baselines (MODEL.md §7).
    pub baselines: BaselineSettings,
    /// The planner that goes beyond the paper (`robust`).
    pub robust: RobustSettings,
    /// The safety layer applied to every planner's control.
    pub safety: SafetySettings,
    /// Where the quadrotors may fly.
    pub workspace: WorkspaceSettings,
    /// The target's true trajectory (MODEL.md §8).
    pub trajectory: TrajectorySettings,
    /// Episode length and seed.
    pub simulation: SimulationSettings,
    /// The team's radio for decentralized tracking (`occtrack run --decentralized`): faults
    /// injected and the replay window.
    pub communication: CommunicationSettings,
    /// Several targets: one entry per target, each with every field of `[target]` and its own
    /// `trajectory` (every field of `[trajectory]`, its `offset` placing it). Absent (the
    /// default): one target, described by `[target]` and `[trajectory]`.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub targets: Vec<TargetSettings>,
}

impl Default for Scenario {
    fn default() -> Self {
        Self {
            world: WorldSettings::default(),
            cameras: vec![FixedCameraSettings::default()],
            sensor: SensorSettings::default(),
            quadrotor: QuadrotorSettings::default(),
            team: TeamSettings::default(),
            target: TargetSettings::default(),
            visibility: VisibilitySettings::default(),
            planner: PlannerSettings::default(),
            baselines: BaselineSettings::default(),
            robust: RobustSettings::default(),
            safety: SafetySettings::default(),
            workspace: WorkspaceSettings::default(),
            trajectory: TrajectorySettings::default(),
            simulation: SimulationSettings::default(),
            communication: CommunicationSettings::default(),
            targets: Vec::new(),
        }
    }
}

/// Distance of the targets' offsets from the scenario's own path offset when
/// [`Scenario::with_target_count`] places several targets, metres.
pub const TARGET_RING_RADIUS: f64 = 1.0;

impl Scenario {
    /// Every target: its filter model and initial uncertainty (a `[target]` without
    /// `trajectory`) and its true path. The entries of `[[targets]]`, each with its own
    /// trajectory or the scenario's `[trajectory]`; without `[[targets]]`, the one target of
    /// `[target]` and `[trajectory]`.
    pub fn target_list(&self) -> Vec<(TargetSettings, TrajectorySettings)> {
        if self.targets.is_empty() {
            return vec![(TargetSettings { trajectory: None, ..self.target.clone() }, self.trajectory.clone())];
        }
        self.targets
            .iter()
            .map(|t| {
                let path = t.trajectory.clone().unwrap_or_else(|| self.trajectory.clone());
                (TargetSettings { trajectory: None, ..t.clone() }, path)
            })
            .collect()
    }

    /// The number of targets.
    pub fn target_count(&self) -> usize {
        self.targets.len().max(1)
    }

    /// This scenario with `count` targets placed by the rule of `occtrack run --targets`
    /// (MODEL.md §8): `count` = 1 leaves it as it is; otherwise every target has the model of
    /// `[target]` and the path of `[trajectory]` shifted by `TARGET_RING_RADIUS` (1 m) in the
    /// direction 2πj/`count` from the path's own offset (j = 0, 1, …: two targets at ±1 m in
    /// x), replacing any `[[targets]]`.
    pub fn with_target_count(mut self, count: usize) -> Self {
        if count <= 1 {
            return self;
        }
        self.targets = (0..count)
            .map(|j| {
                let a = 2.0 * std::f64::consts::PI * j as f64 / count as f64;
                let mut path = self.trajectory.clone();
                path.offset =
                    [path.offset[0] + TARGET_RING_RADIUS * a.cos(), path.offset[1] + TARGET_RING_RADIUS * a.sin()];
                TargetSettings { trajectory: Some(path), ..self.target.clone() }
            })
            .collect();
        self
    }
}

impl Scenario {
    /// The paper's setup exactly as published: the defaults with every addition beyond the
    /// paper switched off (no safety layer, the raw trace in the cost).
    pub fn paper() -> Self {
        Self::default().as_published()
    }

    /// This scenario with the additions beyond the paper switched off: the safety layer, the
    /// scale-free trace (the cost becomes the paper's α·tr) and the apex rule above the camera
    /// ([`AboveCamera::Depth`], as first specified). Everything else is kept.
    pub fn as_published(mut self) -> Self {
        self.safety.enabled = false;
        self.planner.trace_scaling = TraceScaling::Raw;
        self.visibility.above_camera = AboveCamera::Depth;
        self.target.within_workspace = false;
        self
    }

    /// Whether some camera keeps a clock of its own (MODEL.md §3.2): a `rate_hz` set or a
    /// `latency_s` above 0, on a fixed camera or on `[sensor]` (the on-board ones).
    pub fn asynchronous(&self) -> bool {
        let own = |rate: Option<f64>, latency: f64| rate.is_some() || latency > 0.0;
        own(self.sensor.rate_hz, self.sensor.latency_s) || self.cameras.iter().any(|c| own(c.rate_hz, c.latency_s))
    }

    /// The ceiling of the workspace: `workspace.ceiling`, or the highest fixed camera.
    pub fn ceiling(&self) -> f64 {
        self.workspace
            .ceiling
            .unwrap_or_else(|| self.cameras.iter().map(|c| c.position[2]).fold(f64::NEG_INFINITY, f64::max))
    }

    /// Parses a TOML scenario and validates it. `source_name` (a file name) is used in errors.
    pub fn from_toml_str(text: &str, source_name: Option<&str>) -> Result<Self, SettingsError> {
        // A byte-order mark (some Windows editors write one) is not part of the TOML.
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let scenario: Scenario = toml::from_str(text).map_err(|e| {
            let mut message = plain_types(&e.to_string());
            if let Some(hint) = toml_hint(text) {
                message = format!("{}\nhint: {hint}", message.trim_end());
            }
            SettingsError::parse(source_name, &message)
        })?;
        scenario.validated()
    }

    /// The dotted key of every scalar setting (what `--set` takes), in the order of
    /// `occtrack defaults`, with the optional ones that are unset by default.
    pub fn setting_keys() -> Vec<String> {
        let doc: toml::Table =
            toml::from_str(&Self::default().to_toml_string()).expect("a scenario's TOML parses back");
        let mut keys = Vec::new();
        for (section, value) in &doc {
            if let toml::Value::Table(t) = value {
                for (k, v) in t {
                    if !matches!(v, toml::Value::Table(_) | toml::Value::Array(_)) {
                        keys.push(format!("{section}.{k}"));
                    }
                }
            }
        }
        keys.extend(["workspace.ceiling", "sensor.rate_hz", "trajectory.csv"].map(str::to_owned));
        keys
    }

    /// The settings whose keys are closest to `key` (a mistyped `--set` key): at most three,
    /// the closest first.
    pub fn nearest_settings(key: &str) -> Vec<String> {
        let mut scored: Vec<(f64, String)> = Self::setting_keys()
            .into_iter()
            .map(|k| {
                let (ks, kf) = k.split_once('.').unwrap_or(("", &k));
                let (qs, qf) = key.split_once('.').unwrap_or(("", key));
                // Within the section typed, the field's name decides (a key that starts with
                // what was typed, `sensor.fov_x_deg` for `sensor.fov`, is as close as a near
                // miss); across sections, the whole key.
                let score = if ks == qs {
                    let prefix = if !qf.is_empty() && kf.starts_with(qf) { 0.95 } else { 0.0 };
                    strsim::jaro_winkler(qf, kf).max(prefix)
                } else {
                    strsim::jaro_winkler(key, &k) - 0.05
                };
                (score, k)
            })
            .filter(|(score, _)| *score >= 0.85)
            .collect();
        scored.sort_by(|a, b| b.0.total_cmp(&a.0).then_with(|| a.1.cmp(&b.1)));
        scored.into_iter().take(3).map(|(_, k)| k).collect()
    }

    /// Reads, parses and validates a TOML scenario file. A relative `trajectory.csv` path is
    /// taken relative to the scenario file's folder.
    pub fn from_file(path: &std::path::Path) -> Result<Self, SettingsError> {
        let text = crate::input::read_file(path, crate::input::MAX_SETTINGS_BYTES)
            .map_err(|e| SettingsError::Read { path: path.display().to_string(), reason: e.to_string() })?;
        let mut s = Self::from_toml_str(&text, Some(&path.display().to_string()))?;
        if let Some(dir) = path.parent() {
            let paths =
                std::iter::once(&mut s.trajectory).chain(s.targets.iter_mut().filter_map(|t| t.trajectory.as_mut()));
            for tr in paths {
                if let Some(csv) = &tr.csv
                    && csv.is_relative()
                {
                    tr.csv = Some(dir.join(csv));
                }
            }
        }
        Ok(s)
    }

    /// The scenario as a TOML document (every value, defaults included).
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("a scenario always serialises to TOML")
    }

    /// This scenario with one scalar setting changed, by its dotted key (e.g.
    /// `sensor.fov_x_deg`), then validated: the value is read as the setting's type (an
    /// integer, a number, a boolean or a string; a setting that is unset, such as
    /// `workspace.ceiling`, takes a number, a boolean or else a string).
    ///
    /// # Errors
    /// [`SettingsError`] naming the key: no such setting, not a scalar, a value of the wrong
    /// type, or a value the validation refuses.
    pub fn with_setting(&self, key: &str, value: &str) -> Result<Self, SettingsError> {
        let bad = |reason: &str| SettingsError::invalid(key, value, reason);
        let unknown = || {
            let near = Self::nearest_settings(key);
            if near.is_empty() {
                bad("no such setting (occtrack defaults lists them all)")
            } else {
                bad(&format!("no such setting; did you mean {}?", near.join(", ")))
            }
        };
        let mut doc: toml::Table = toml::from_str(&self.to_toml_string()).expect("a scenario's TOML parses back");
        let parts: Vec<&str> = key.split('.').collect();
        if parts.iter().any(|p| p.is_empty()) {
            return Err(bad("expected a dotted key such as sensor.fov_x_deg"));
        }
        let (last, path) = parts.split_last().expect("split gives at least one part");
        let mut table = &mut doc;
        for p in path {
            table = match table.get_mut(*p) {
                Some(toml::Value::Table(t)) => t,
                Some(_) => return Err(bad(&format!("{p} is not a section"))),
                None => return Err(unknown()),
            };
        }
        let v = value.trim();
        let new = match table.get(*last) {
            Some(toml::Value::Integer(_)) => {
                toml::Value::Integer(v.parse().map_err(|_| bad("this setting takes an integer"))?)
            }
            Some(toml::Value::Float(_)) => {
                toml::Value::Float(v.parse().map_err(|_| bad("this setting takes a number"))?)
            }
            Some(toml::Value::Boolean(_)) => {
                toml::Value::Boolean(v.parse().map_err(|_| bad("this setting takes true or false"))?)
            }
            Some(toml::Value::String(_)) => toml::Value::String(v.to_owned()),
            Some(_) => return Err(bad("only scalar settings can be set this way")),
            None => {
                // An unset optional setting: its section's other keys are known, this one is not
                // serialised; serde refuses it below if it does not exist.
                if let Ok(x) = v.parse::<f64>() {
                    toml::Value::Float(x)
                } else if let Ok(b) = v.parse::<bool>() {
                    toml::Value::Boolean(b)
                } else {
                    toml::Value::String(v.to_owned())
                }
            }
        };
        table.insert((*last).to_owned(), new);
        let text = toml::to_string(&doc).expect("a TOML table serialises");
        let s: Scenario = toml::from_str(&text).map_err(|e| {
            // The document is ours, not the user's: only serde's last line (what is wrong with
            // the value) concerns the user, not a line number of the generated TOML.
            let msg = e.to_string();
            let what = msg.trim().lines().last().unwrap_or_default();
            if msg.contains("unknown field") { unknown() } else { bad(&plain_types(what)) }
        })?;
        s.validated()
    }

    /// Validates and normalises (body polygon stored counter-clockwise).
    pub fn validated(mut self) -> Result<Self, SettingsError> {
        self.validate()?;
        self.sensor.normalize();
        self.quadrotor.body = crate::geometry::ConvexPolygon::new(
            self.quadrotor.body.iter().map(|v| nalgebra::Vector2::new(v[0], v[1])).collect(),
        )
        .map_err(|reason| SettingsError::invalid("quadrotor.body", format!("{:?}", self.quadrotor.body), reason))?
        .vertices()
        .iter()
        .map(|v| [v.x, v.y])
        .collect();
        Ok(self)
    }
}

/// Fixed-length arrays that reject a wrong length. serde's own `[f64; N]` stops reading after
/// N elements, so the TOML deserializer silently dropped the rest (`position = [0, 0, 4, 1]`
/// was taken as `[0, 0, 4]`, 3-D body vertices as 2-D).
pub(crate) mod exact {
    use serde::de::{Deserialize, Deserializer, Error};

    fn fixed<E: Error, const N: usize>(v: Vec<f64>) -> Result<[f64; N], E> {
        let len = v.len();
        v.try_into().map_err(|_| E::invalid_length(len, &format!("an array of exactly {N} numbers").as_str()))
    }

    /// `[f64; N]` from an array of exactly N numbers.
    pub fn array<'de, D: Deserializer<'de>, const N: usize>(d: D) -> Result<[f64; N], D::Error> {
        fixed(Vec::<f64>::deserialize(d)?)
    }

    /// A list of `[f64; N]`, each of exactly N numbers.
    pub fn arrays<'de, D: Deserializer<'de>, const N: usize>(d: D) -> Result<Vec<[f64; N]>, D::Error> {
        Vec::<Vec<f64>>::deserialize(d)?.into_iter().map(fixed).collect()
    }

    /// An optional list of `[f64; N]`.
    pub fn optional_arrays<'de, D: Deserializer<'de>, const N: usize>(d: D) -> Result<Option<Vec<[f64; N]>>, D::Error> {
        arrays(d).map(Some)
    }
}

/// Parses JSON into `T`; an error names the field it is about (`quadrotors[0][2]`,
/// `belief.covariance[3]`: serde_path_to_error) and says what is wrong in the settings' words.
pub fn from_json_with_path<T: serde::de::DeserializeOwned>(text: &str) -> Result<T, String> {
    let de = &mut serde_json::Deserializer::from_str(text);
    serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        let inner = plain_types(&e.into_inner().to_string());
        if path == "." || path.is_empty() { inner } else { format!("{path}: {inner}") }
    })
}

/// serde's names of Rust types (`expected usize`, `expected f64`) in the words of the
/// settings' documentation.
pub(crate) fn plain_types(message: &str) -> String {
    const WHOLE: &str = "expected a whole number such as 3 (it cannot be negative)";
    [
        ("expected usize", WHOLE),
        ("expected u64", WHOLE),
        ("expected u32", WHOLE),
        ("expected f64", "expected a number such as 0.5"),
        ("expected a boolean", "expected true or false"),
        ("expected a sequence", "expected a list"),
    ]
    .iter()
    .fold(message.to_owned(), |m, (rust, words)| m.replace(rust, words))
}

/// A hint for the TOML slips the parser's own message does not explain: a list of tables
/// (`[[cameras]]`, `[[communication.kill]]`) written as one table (`[cameras]`).
fn toml_hint(text: &str) -> Option<String> {
    for list in ["cameras", "communication.kill"] {
        let single = format!("[{list}]");
        if text.lines().any(|l| l.split('#').next().is_some_and(|l| l.trim() == single)) {
            return Some(format!(
                "{single} declares one table, but {list} is a list: write [[{list}]] (double brackets) above each entry"
            ));
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_value_of_the_wrong_type_is_named_in_the_settings_words() {
        // In a file: the parser's position, then the type in words, never a Rust type name.
        for (text, words) in [
            ("[team]\ncount = 2.5\n", "expected a whole number such as 3"),
            ("[simulation]\nsteps = -4\n", "expected a whole number such as 3 (it cannot be negative)"),
            ("[sensor]\nfar = \"x\"\n", "expected a number such as 0.5"),
            ("[safety]\nenabled = 3\n", "expected true or false"),
        ] {
            let e = Scenario::from_toml_str(text, Some("s.toml")).unwrap_err().to_string();
            assert!(e.contains(words) && e.contains("line 2"), "{text}: {e}");
            for rust in ["usize", "u64", "f64", "a boolean"] {
                assert!(!e.contains(rust), "{text}: {e}");
            }
        }
        // With --set: the key, the value and what is wrong, without a line of the TOML
        // document the setting was written into.
        let e = Scenario::default().with_setting("simulation.steps", "-4").unwrap_err().to_string();
        assert!(e.contains("simulation.steps") && e.contains("cannot be negative"), "{e}");
        assert!(!e.contains("line") && !e.contains("usize"), "{e}");
    }

    #[test]
    fn pixel_cameras_take_their_field_of_view_from_the_image() {
        // sensor.model = "pixel": the field of view follows focal_px and image_px, whatever
        // was given for it and in whichever order the settings arrive.
        let s = Scenario::from_toml_str(
            "[sensor]\nmodel = \"pixel\"\nfov_x_deg = 30\nfocal_px = 320\nimage_px = [640, 480]\n",
            None,
        )
        .unwrap();
        let expected = [2.0 * 1.0f64.atan().to_degrees(), 2.0 * 0.75f64.atan().to_degrees()];
        assert!((s.sensor.fov_x_deg - expected[0]).abs() < 1e-12 && (s.sensor.fov_y_deg - expected[1]).abs() < 1e-12);
        let chained = Scenario::default()
            .with_setting("sensor.model", "pixel-depth")
            .and_then(|s| s.with_setting("sensor.focal_px", "320"))
            .unwrap();
        assert!((chained.sensor.fov_x_deg - expected[0]).abs() < 1e-12);
        // The position model keeps the angles given.
        let s = Scenario::from_toml_str("[sensor]\nfov_x_deg = 30\nfocal_px = 320\n", None).unwrap();
        assert_eq!(s.sensor.fov_x_deg, 30.0);
        // Bad intrinsics are refused, naming the field.
        for (text, field) in [
            ("[sensor]\nmodel = \"pixel\"\nfocal_px = 0\n", "sensor.focal_px"),
            ("[sensor]\nmodel = \"pixel\"\nimage_px = [0.5, 480]\n", "sensor.image_px[0]"),
            ("[sensor]\nmodel = \"pixel-depth\"\npixel_sigma = -1\n", "sensor.pixel_sigma"),
        ] {
            let e = Scenario::from_toml_str(text, None).unwrap_err().to_string();
            assert!(e.contains(field), "{text}: {e}");
        }
        let e = Scenario::from_toml_str("[sensor]\nmodel = \"fisheye\"\n", None).unwrap_err().to_string();
        assert!(e.contains("pixel-depth"), "{e}");
    }

    #[test]
    fn a_mistyped_key_gets_the_nearest_settings() {
        let keys = Scenario::setting_keys();
        assert!(keys.len() > 60 && keys.contains(&"sensor.fov_x_deg".to_owned()), "{keys:?}");
        // Every listed key can be set (with its own default value): the list is not a guess.
        let defaults: toml::Table = toml::from_str(&Scenario::default().to_toml_string()).unwrap();
        for k in
            keys.iter().filter(|k| !matches!(k.as_str(), "workspace.ceiling" | "sensor.rate_hz" | "trajectory.csv"))
        {
            let (sec, field) = k.split_once('.').unwrap();
            let v = defaults[sec][field].to_string();
            Scenario::default().with_setting(k, v.trim_matches('"')).unwrap_or_else(|e| panic!("{k}: {e}"));
        }
        assert_eq!(Scenario::nearest_settings("sensor.fov"), ["sensor.fov_x_deg", "sensor.fov_y_deg"]);
        assert_eq!(Scenario::nearest_settings("planner.horizn")[0], "planner.horizon");
        assert_eq!(Scenario::nearest_settings("robust.coverage_wieght")[0], "robust.coverage_weight");
        assert!(Scenario::nearest_settings("zzz.qqq").is_empty());
        let e = Scenario::default().with_setting("sensor.fov", "30").unwrap_err().to_string();
        assert!(e.contains("did you mean sensor.fov_x_deg, sensor.fov_y_deg?"), "{e}");
        let e = Scenario::default().with_setting("nope.fov", "30").unwrap_err().to_string();
        assert!(e.contains("occtrack defaults lists them all"), "{e}");
    }

    #[test]
    fn a_list_written_as_one_table_gets_a_hint() {
        let e = Scenario::from_toml_str("[cameras]\nposition = [0, 0, 4]\n", None).unwrap_err().to_string();
        assert!(e.contains("hint: [cameras] declares one table") && e.contains("[[cameras]]"), "{e}");
        let e = Scenario::from_toml_str("[communication.kill] # one\nquadrotor = 1\nstep = 3\n", None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("[[communication.kill]]"), "{e}");
        // The right form parses; an unrelated error gets no hint.
        assert!(Scenario::from_toml_str("[[cameras]]\nposition = [0, 0, 4]\n", None).is_ok());
        let e = Scenario::from_toml_str("[sensor]\nfov = 3\n", None).unwrap_err().to_string();
        assert!(!e.contains("hint"), "{e}");
    }

    #[test]
    fn one_setting_is_changed_by_its_dotted_key() {
        let s = Scenario::default();
        let t = s.with_setting("sensor.fov_x_deg", "30").unwrap();
        assert_eq!(t.sensor.fov_x_deg, 30.0);
        // Everything else is unchanged.
        assert_eq!(Scenario { sensor: s.sensor.clone(), ..t.clone() }, s);
        assert_eq!(s.with_setting("team.count", "5").unwrap().team.count, 5);
        assert!(!s.with_setting("safety.enabled", "false").unwrap().safety.enabled);
        // An unset optional setting takes a value.
        assert_eq!(s.with_setting("workspace.ceiling", "3.5").unwrap().workspace.ceiling, Some(3.5));
        for (key, value, needle) in [
            ("sensor.nope", "1", "no such setting"),
            ("nope.fov", "1", "no such setting"),
            ("team.count", "2.5", "integer"),
            ("sensor.fov_x_deg", "wide", "number"),
            ("team.count", "0", "team.count"),
            ("quadrotor.body", "1", "scalar"),
            ("sensor..x", "1", "dotted"),
        ] {
            let e = s.with_setting(key, value).unwrap_err().to_string();
            assert!(e.contains(needle), "{key}={value}: {e}");
        }
    }

    #[test]
    fn defaults_are_valid_and_round_trip_through_toml() {
        let s = Scenario::default();
        s.validate().unwrap();
        let text = s.to_toml_string();
        let back = Scenario::from_toml_str(&text, None).unwrap();
        assert_eq!(s, back);
    }

    #[test]
    fn spec_defaults() {
        let s = Scenario::default();
        assert_eq!(s.world.dt, 0.1);
        assert_eq!(s.cameras[0].position, [0.0, 0.0, 4.0]);
        assert_eq!((s.sensor.near, s.sensor.far), (0.3, 3.0));
        assert_eq!((s.planner.alpha, s.planner.beta, s.planner.gamma), (1e6, 1e2, 1.0));
        assert_eq!(s.visibility.slope, 20.0);
    }

    #[test]
    fn partial_file_keeps_other_defaults() {
        let s = Scenario::from_toml_str("[team]\ncount = 5\n[sensor]\nfar = 2.5\n", None).unwrap();
        assert_eq!(s.team.count, 5);
        assert_eq!(s.sensor.far, 2.5);
        assert_eq!(s.sensor.near, 0.3);
    }

    #[test]
    fn bad_values_name_the_field() {
        let cases = [
            ("[sensor]\nfov_x_deg = -3.0\n", "sensor.fov_x_deg"),
            ("[sensor]\nfar = 0.1\n", "sensor.far"),
            ("[world]\ndt = nan\n", "world.dt"),
            ("[team]\ncount = 0\n", "team.count"),
            ("[quadrotor]\nbody = [[0.0, 0.0], [1.0, 0.0]]\n", "quadrotor.body"),
            ("[quadrotor]\nbody = [[0,0],[2,0],[1,0.1],[2,2],[0,2]]\n", "quadrotor.body"),
            (
                "[quadrotor]\nbody = [[-1e200,-1e200],[1e200,-1e200],[1e200,1e200],[-1e200,1e200]]\n",
                "quadrotor.body[0][0]",
            ),
            ("[team]\ncount = 2\npositions = [[0.0, 0.0, 1.0]]\n", "team.positions"),
            ("[planner]\nhorizon = 0\n", "planner.horizon"),
            ("[planner]\nhorizon = 300\n", "planner.horizon"),
            ("[team]\ncount = 100000\n", "team.count"),
            ("[simulation]\nsteps = 100000000\n", "simulation.steps"),
        ];
        for (text, field) in cases {
            let err = Scenario::from_toml_str(text, None).unwrap_err();
            assert!(matches!(&err, SettingsError::Invalid { field: f, .. } if f == field), "{text}: {err}");
        }
    }

    /// The cases of the bad-input issue (found by trying ~950 inputs through the CLI), each
    /// rejected up front naming the setting that causes it.
    #[test]
    fn extreme_values_are_rejected_naming_the_setting() {
        let cases = [
            ("[planner]\ntime_limit_ms = 1e23\n", "planner.time_limit_ms"),
            ("[baselines]\nlattice_directions = 18446744073709551615\n", "baselines.lattice_directions"),
            ("[baselines]\nlattice_directions = 1000000000\n", "baselines.lattice_directions"),
            ("[baselines]\nrandom_samples = 1000000000\n", "baselines.random_samples"),
            ("[baselines]\nlattice_samples = 1000000000\n", "baselines.lattice_samples"),
            ("[planner]\nmax_iterations = 1000000000\n", "planner.max_iterations"),
            ("[planner]\nhorizon = 18446744073709551615\n", "planner.horizon"),
            ("[planner]\ncontinuation_rounds = 20\ncontinuation_factor = 1e300\n", "planner.continuation_factor"),
            ("[world]\ndt = 1e12\n", "world.dt"),
            // One step at u_max crosses the 6 m workspace.
            ("[world]\ndt = 100.0\n", "world.dt"),
            ("[sensor]\nsigma0 = 1e308\n", "sensor.sigma0"),
            ("[sensor]\nsigma0 = 1e-300\n", "sensor.sigma0"),
            ("[sensor]\nnoise_k = 1e200\n", "sensor.noise_k"),
            ("[target]\nsigma_a = 1e12\n", "target.sigma_a"),
            ("[target]\nvelocity_std = 1e8\n", "target.velocity_std"),
            ("[team]\nposition_std = 1e7\n", "team.position_std"),
            ("[sensor]\nnear = 1e308\n", "sensor.near"),
            ("[planner]\nalpha = 1e308\n", "planner.alpha"),
            ("[robust]\ncoverage_weight = 1e308\n", "robust.coverage_weight"),
            ("[team]\nradius = 1e308\n", "team.radius"),
            (
                "[[cameras]]\nposition = [1e308, 0, 4]\n[[cameras]]\nposition = [-1e308, 0, 4]\n",
                "cameras[0].position[0]",
            ),
            ("[trajectory]\nrandom_walk_step = 1e300\n", "trajectory.random_walk_step"),
            ("[trajectory]\nspeed = 1e308\n", "trajectory.speed"),
            ("[visibility]\nslope = 1e300\n", "visibility.slope"),
        ];
        for (text, field) in cases {
            let err = Scenario::from_toml_str(text, None).unwrap_err();
            assert!(matches!(&err, SettingsError::Invalid { field: f, .. } if f == field), "{text}: {err}");
        }
        // Each bound leaves room: values far beyond the defaults, yet below the bounds, pass.
        for text in [
            "[target]\nvelocity_std = 1e3\nposition_std = 1e5\n",
            "[sensor]\nsigma0 = 1e-6\n",
            "[planner]\nalpha = 1e50\n",
            "[baselines]\nrandom_samples = 100000\n",
            "[world]\ndt = 1.0\n",
        ] {
            Scenario::from_toml_str(text, None).unwrap_or_else(|e| panic!("{text}: {e}"));
        }
    }

    #[test]
    fn arrays_of_the_wrong_length_are_errors() {
        for text in [
            "[[cameras]]\nposition = [0, 0, 4, 1]\n",
            "[[cameras]]\nposition = [0, 4]\n",
            "[quadrotor]\nbody = [[0,0,0],[1,0,0],[0,1,0]]\n",
            "[workspace]\nx = [-3, 0, 3]\n",
            "[team]\ncount = 1\npositions = [[0, 0]]\n",
        ] {
            let err = Scenario::from_toml_str(text, None).unwrap_err();
            assert!(err.to_string().contains("expected an array of exactly"), "{text}: {err}");
        }
    }

    #[test]
    fn echoed_values_are_short() {
        let body: Vec<String> = (0..5000).map(|k| format!("[{}, 0.0]", k as f64 * 1e-3)).collect();
        let text = format!("[quadrotor]\nbody = [{}]\n", body.join(", "));
        let err = Scenario::from_toml_str(&text, None).unwrap_err().to_string();
        assert!(err.contains("quadrotor.body") && err.len() < 400, "{} characters: {err:.300}", err.len());
        // A parse error echoes the offending line: shortened too.
        let line = format!("[sensor]\nfov_x_deg = [{}]\n", vec!["1.0"; 100_000].join(","));
        let err = Scenario::from_toml_str(&line, None).unwrap_err().to_string();
        assert!(err.contains("fov_x_deg") && err.len() < 2000, "{} characters", err.len());
        // A byte-order mark is skipped.
        Scenario::from_toml_str("\u{feff}[team]\ncount = 2\n", None).unwrap();
    }

    #[test]
    fn unknown_and_mistyped_fields_are_parse_errors() {
        for text in ["[sensor]\nfov = 3.0\n", "[bogus]\n", "[team]\ncount = \"three\"\n", "not toml ["] {
            let err = Scenario::from_toml_str(text, Some("x.toml")).unwrap_err();
            assert!(matches!(err, SettingsError::Parse { .. }), "{text}: {err}");
            assert!(err.to_string().contains("x.toml"));
        }
    }

    #[test]
    fn several_targets_parse_validate_and_round_trip() {
        let text = "[[targets]]\ntrajectory = { kind = \"figure-eight\", offset = [-1.0, 0.0] }\n\
                    [[targets]]\nsigma_a = 0.5\nmotion = \"singer\"\n\
                    trajectory = { kind = \"spiral\", offset = [1.0, 0.0] }\n\
                    [[targets]]\nposition_std = 0.2\n";
        let s = Scenario::from_toml_str(text, None).unwrap();
        assert_eq!(s.target_count(), 3);
        let list = s.target_list();
        assert_eq!(list[0].1.offset, [-1.0, 0.0]);
        assert_eq!(
            (list[1].0.sigma_a, list[1].0.motion, list[1].1.kind),
            (0.5, MotionKind::Singer, TrajectoryKind::Spiral)
        );
        // An entry without its own trajectory takes [trajectory]; every entry's other fields
        // default as [target]'s do.
        assert_eq!(list[2].1, s.trajectory);
        assert_eq!(list[2].0.position_std, 0.2);
        assert_eq!(list[2].0.velocity_std, TargetSettings::default().velocity_std);
        assert!(list.iter().all(|(t, _)| t.trajectory.is_none()));
        // The TOML it writes reads back to the same scenario.
        assert_eq!(Scenario::from_toml_str(&s.to_toml_string(), None).unwrap(), s);
        // Without [[targets]]: the one target of [target] and [trajectory], and nothing new in
        // the TOML written.
        let one = Scenario::default();
        assert_eq!(one.target_count(), 1);
        assert_eq!(one.target_list(), vec![(one.target.clone(), one.trajectory.clone())]);
        assert!(!one.to_toml_string().contains("targets"));
    }

    #[test]
    fn a_bad_target_entry_is_named_by_its_index() {
        let cases = [
            ("[[targets]]\n[[targets]]\nsigma_a = -1.0\n", "targets[1].sigma_a"),
            ("[[targets]]\ntrajectory = { speed = 0.0 }\n", "targets[0].trajectory.speed"),
            ("[[targets]]\ntrajectory = { offset = [1.0, inf] }\n", "targets[0].trajectory.offset[1]"),
            ("[[targets]]\nmotion = \"singer\"\ncorrelation_time = 0.0\n", "targets[0].correlation_time"),
            ("[target]\ntrajectory = { kind = \"spiral\" }\n", "target.trajectory"),
        ];
        for (text, field) in cases {
            match Scenario::from_toml_str(text, None) {
                Err(SettingsError::Invalid { field: f, .. }) => assert_eq!(f, field, "{text}"),
                other => panic!("{text}: {other:?}"),
            }
        }
        // An unknown field in an entry or in its trajectory is a parse error naming it.
        for (text, name) in
            [("[[targets]]\nsigma = 1.0\n", "sigma"), ("[[targets]]\ntrajectory = { kinds = 1 }\n", "kinds")]
        {
            let err = Scenario::from_toml_str(text, None).unwrap_err();
            assert!(matches!(err, SettingsError::Parse { .. }) && err.to_string().contains(name), "{text}: {err}");
        }
        let many = "[[targets]]\n".repeat(MAX_TARGETS + 1);
        assert!(
            matches!(Scenario::from_toml_str(&many, None), Err(SettingsError::Invalid { field, .. }) if field == "targets")
        );
    }

    #[test]
    fn targets_are_placed_on_a_ring_around_the_paths_offset() {
        let mut s = Scenario::default();
        s.trajectory.offset = [0.5, 0.0];
        assert_eq!(s.clone().with_target_count(1), s, "one target: unchanged");
        let two = s.clone().with_target_count(2);
        let offsets: Vec<[f64; 2]> = two.target_list().iter().map(|(_, t)| t.offset).collect();
        assert_eq!(offsets[0], [1.5, 0.0]);
        assert!((offsets[1][0] + 0.5).abs() < 1e-15 && offsets[1][1].abs() < 1e-15, "{offsets:?}");
        let three = s.with_target_count(3);
        for (j, (_, t)) in three.target_list().iter().enumerate() {
            let d = ((t.offset[0] - 0.5).powi(2) + t.offset[1].powi(2)).sqrt();
            assert!((d - TARGET_RING_RADIUS).abs() < 1e-12, "target {j}: {d}");
        }
        three.validate().unwrap();
    }

    #[test]
    fn clockwise_body_is_stored_counter_clockwise() {
        let s = Scenario::from_toml_str("[quadrotor]\nbody = [[0,0],[0,1],[1,1],[1,0]]\n", None).unwrap();
        let b = &s.quadrotor.body;
        let area2: f64 = (0..b.len())
            .map(|i| {
                let (p, q) = (b[i], b[(i + 1) % b.len()]);
                p[0] * q[1] - q[0] * p[1]
            })
            .sum();
        assert!(area2 > 0.0);
    }

    #[test]
    fn relative_trajectory_csv_is_resolved_against_the_scenario_file() {
        let dir = std::env::temp_dir().join(format!("occtrack-settings-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("s.toml");
        std::fs::write(&f, "[trajectory]\nkind = \"csv\"\ncsv = \"path.csv\"\n").unwrap();
        let s = Scenario::from_file(&f).unwrap();
        assert_eq!(s.trajectory.csv.unwrap(), dir.join("path.csv"));
        let e = Scenario::from_file(&dir.join("missing.toml")).unwrap_err();
        assert!(e.to_string().contains("missing.toml"));
    }

    #[test]
    fn large_teams_start_in_layers_apart_and_inside() {
        // Up to the largest team: every pair is at least the layer spacing apart horizontally
        // or a layer apart vertically, and every quadrotor is inside the workspace.
        for n in [10, 11, 20, 37, 50, 100, 200] {
            let mut s = Scenario::default();
            s.team.count = n;
            let s = s.validated().unwrap_or_else(|e| panic!("n = {n}: {e}"));
            let p = s.team.initial_positions();
            assert_eq!(p.len(), n);
            let layers = n.div_ceil(10);
            let dz = if layers > 1 { 2.0 / (layers - 1) as f64 } else { f64::INFINITY };
            for i in 0..n {
                for j in i + 1..n {
                    let (h, v) = ((p[i].xy() - p[j].xy()).norm(), (p[i].z - p[j].z).abs());
                    assert!(h >= 0.7 - 1e-9 || v >= dz - 1e-9, "n = {n}: {i} and {j} at {h} m, {v} m");
                    assert!(v >= s.quadrotor.body_height || h >= 0.7 - 1e-9);
                }
            }
        }
        // Below `layered_from`, the paper's spiral.
        assert_eq!(Scenario::default().team.initial_positions()[0], nalgebra::Vector3::new(0.3, 0.0, 1.0));
    }

    #[test]
    fn spec9_initial_layout() {
        let t = TeamSettings::default();
        let p = t.initial_positions();
        assert_eq!(p.len(), 3);
        assert!((p[0][2] - 1.0).abs() < 1e-12 && (p[1][2] - 2.0).abs() < 1e-12 && (p[2][2] - 3.0).abs() < 1e-12);
        assert!((p[0][0] - 0.3).abs() < 1e-12 && p[0][1].abs() < 1e-12);
        let one = TeamSettings { count: 1, ..TeamSettings::default() }.initial_positions();
        assert_eq!(one[0][2], 3.0);
    }

    #[test]
    fn an_unreadable_file_is_a_read_error_not_a_parse_error() {
        let path = std::env::temp_dir().join(format!("occtrack-no-such-scenario-{}.toml", std::process::id()));
        let err = Scenario::from_file(&path).unwrap_err();
        assert!(matches!(&err, SettingsError::Read { path: p, .. } if *p == path.display().to_string()), "{err:?}");
        assert!(err.to_string().starts_with("cannot read scenario"), "{err}");
    }

    #[test]
    fn bad_actuator_settings_are_errors_that_name_the_field() {
        for (text, field) in [
            ("[quadrotor]\ntau_s = 0.0\n", "quadrotor.tau_s"),
            ("[quadrotor]\na_max = -1.0\n", "quadrotor.a_max"),
            ("[quadrotor]\na_max = 1e9\n", "quadrotor.a_max"),
            ("[quadrotor]\nlatency_steps = 101\n", "quadrotor.latency_steps"),
            // Not less than the planner's horizon (2): no command would act within it.
            ("[quadrotor]\nlatency_steps = 2\n", "quadrotor.latency_steps"),
        ] {
            let err = Scenario::from_toml_str(text, None).unwrap_err();
            assert!(matches!(&err, SettingsError::Invalid { field: f, .. } if f == field), "{text}: {err}");
        }
        let e = Scenario::from_toml_str("[quadrotor]\ndynamics = \"second-order\"\n", None).unwrap_err().to_string();
        assert!(e.contains("first-order") && e.contains("velocity"), "{e}");
        let ok = Scenario::from_toml_str(
            "[quadrotor]\ndynamics = \"first-order\"\ntau_s = 0.3\na_max = 2.0\nlatency_steps = 1\n",
            None,
        )
        .unwrap();
        assert_eq!(ok.quadrotor.dynamics, QuadrotorDynamics::FirstOrder);
    }
}
