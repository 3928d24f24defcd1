//! Typed errors of the core library.
//!
//! Every error names what it is about (a settings field, a robot, a step) so that a user can
//! find the offending value without reading the code.

use thiserror::Error;

/// A scenario or scene that cannot be used as given.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum SettingsError {
    /// The TOML text could not be parsed or has an unknown or mistyped field.
    #[error("cannot parse scenario{}: {message}", source_name.as_ref().map(|s| format!(" '{s}'")).unwrap_or_default())]
    Parse {
        /// Name of the file the text came from, if any.
        source_name: Option<String>,
        /// The parser's message (it names the line and the field).
        message: String,
    },
    /// The scenario file could not be read (missing, unreadable, not UTF-8, or larger than
    /// [`crate::input::MAX_SETTINGS_BYTES`]).
    #[error("cannot read scenario '{path}': {reason}")]
    Read {
        /// The file.
        path: String,
        /// Why (as the operating system or the size check said it).
        reason: String,
    },
    /// A field has a value outside its valid range.
    #[error("invalid setting `{field}` = {value}: {reason}")]
    Invalid {
        /// Dotted path of the field, e.g. `sensor.fov_x_deg`.
        field: String,
        /// The offending value, formatted.
        value: String,
        /// What the value must satisfy.
        reason: String,
    },
}

impl SettingsError {
    /// Convenience constructor for [`SettingsError::Invalid`]; the echoed value is shortened
    /// (see [`shorten`]).
    pub fn invalid(field: impl Into<String>, value: impl std::fmt::Display, reason: impl Into<String>) -> Self {
        Self::Invalid { field: field.into(), value: shorten(&value.to_string(), MAX_ECHO), reason: reason.into() }
    }

    /// A parse error; every line of the parser's message is shortened, since it echoes the
    /// offending line of the file, which may be megabytes long.
    pub fn parse(source_name: Option<&str>, message: &str) -> Self {
        Self::Parse { source_name: source_name.map(str::to_owned), message: shorten_lines(message) }
    }
}

/// Longest echo of a user's value in an error message, characters.
pub const MAX_ECHO: usize = 120;

/// `text` cut to at most `max` characters, saying how long it was.
pub fn shorten(text: &str, max: usize) -> String {
    let len = text.chars().count();
    if len <= max {
        text.to_owned()
    } else {
        format!("{}… ({len} characters)", text.chars().take(max).collect::<String>())
    }
}

/// Every line of `text` shortened to [`MAX_ECHO`] × 2 characters, and at most 40 lines.
pub fn shorten_lines(text: &str) -> String {
    let mut lines: Vec<String> = text.lines().take(40).map(|l| shorten(l, 2 * MAX_ECHO)).collect();
    if text.lines().count() > 40 {
        lines.push("…".to_owned());
    }
    lines.join("\n")
}

/// A JSON scene (team configuration) that cannot be used.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum SceneError {
    /// The JSON text could not be parsed or has an unknown or mistyped field.
    #[error("cannot parse scene: {}", crate::error::shorten_lines(.0))]
    Parse(String),
    /// A coordinate is NaN or infinite.
    #[error("scene field `{field}` is not a finite number ({value})")]
    NotFinite {
        /// Which field, e.g. `quadrotors[1][2]`.
        field: String,
        /// The value as read.
        value: f64,
    },
    /// A coordinate is beyond [`crate::settings::MAX_COORDINATE`] in magnitude.
    #[error("scene field `{field}` = {value:e} m is beyond ±{max:e} m")]
    OutOfRange {
        /// Which field, e.g. `quadrotors[1][2]`.
        field: String,
        /// The value as read.
        value: f64,
        /// The bound.
        max: f64,
    },
}

/// A failure of the joint EKF.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum EstimationError {
    /// The covariance lost symmetric positive definiteness.
    #[error("covariance is not symmetric positive definite after {stage}")]
    NotPositiveDefinite {
        /// What was being done, e.g. `update camera:0 -> quadrotor:1`.
        stage: String,
    },
    /// A measurement, control or state value is NaN or infinite.
    #[error("non-finite value in {what}")]
    NotFinite {
        /// What held the value.
        what: String,
    },
    /// A list has one entry per robot or target and the wrong length (`what` says of what,
    /// e.g. `controls (one per quadrotor)`).
    #[error("{what}: expected {expected}, got {got}")]
    Dimension {
        /// What had the wrong size.
        what: String,
        /// Expected count.
        expected: usize,
        /// Actual count.
        got: usize,
    },
}
