//! Reading a rosbag2 folder (MCAP storage) of the topics of docs/MODEL.md §18, written by
//! `occtrack run --bag` or by any other tool.
//!
//! The storage file is the one `metadata.yaml` lists under `relative_file_paths` (or, without
//! a `metadata.yaml`, the folder's one `.mcap` file). Every message of a topic occtrack knows
//! must carry that topic's type and decode as it into finite numbers; stamps (the header's)
//! must not decrease along a topic. Topics occtrack does not know (a `/tf`, a camera image)
//! are skipped and listed; occtrack's own outputs (`…/estimate`, `/occtrack/markers`) are
//! skipped unread. The storage file is read into memory whole.

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use occtrack_core::model::{Entity, Observer, Pair};

use crate::messages::{
    CdrError, PointStamped, PoseStamped, PoseWithCovarianceStamped, RosMessage, TwistStamped, decode,
};

/// A bag that cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum BagReadError {
    /// A file of the folder cannot be read.
    #[error("cannot read {path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The folder has no storage file, or several without a `metadata.yaml` to choose.
    #[error("{0}")]
    Storage(String),
    /// The MCAP file is damaged or truncated.
    #[error("{path} is not a readable MCAP file ({reason}); is it truncated?")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// The reader's message.
        reason: String,
    },
    /// A known topic with another type.
    #[error("topic {topic} has type {found}; occtrack reads it as {expected}")]
    Type {
        /// The topic.
        topic: String,
        /// Its type in the bag.
        found: String,
        /// The type occtrack expects.
        expected: &'static str,
    },
    /// A message that does not decode.
    #[error("topic {topic}, message {index} does not decode")]
    Decode {
        /// The topic.
        topic: String,
        /// The message's index on its topic.
        index: usize,
        /// The decoder's error.
        source: CdrError,
    },
    /// A stamp earlier than the one before it on its topic.
    #[error("topic {topic}: message {index} is stamped {stamp} ns, before the {previous} ns of the one before it")]
    OutOfOrder {
        /// The topic.
        topic: String,
        /// The message's index on its topic.
        index: usize,
        /// Its stamp.
        stamp: u64,
        /// The previous message's stamp.
        previous: u64,
    },
    /// A stamp before time 0, or with 10⁹ nanoseconds or more.
    #[error("topic {topic}: message {index} has no valid stamp (before time 0, or nanosec ≥ 10⁹)")]
    Stamp {
        /// The topic.
        topic: String,
        /// The message's index on its topic.
        index: usize,
    },
    /// A number that is NaN or infinite.
    #[error("topic {topic}: message {index} holds a value that is not a finite number")]
    NonFinite {
        /// The topic.
        topic: String,
        /// The message's index on its topic.
        index: usize,
    },
}

/// One measurement read from `/occtrack/{observer}/sees/{observed}`.
#[derive(Debug, Clone, PartialEq)]
pub struct BagMeasurement {
    /// Its stamp, ns.
    pub stamp: u64,
    /// Who observed what.
    pub pair: Pair,
    /// The point, in the observer's frame (MODEL.md §18).
    pub point: Vector3<f64>,
}

/// A stamped vector.
pub type Stamped = (u64, Vector3<f64>);

/// The contents of a bag that occtrack reads.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BagContents {
    /// Per quadrotor (index i of `quadrotor{i}`), its commands.
    pub commands: Vec<Vec<Stamped>>,
    /// Per quadrotor, its true positions (empty when the bag has none).
    pub quadrotor_truth: Vec<Vec<Stamped>>,
    /// Per target (`target` is target 0), its true positions (z = 0).
    pub target_truth: Vec<Vec<Stamped>>,
    /// Every measurement, in file order.
    pub measurements: Vec<BagMeasurement>,
    /// Messages read, of every topic.
    pub messages: usize,
    /// Topics skipped (not occtrack's).
    pub skipped_topics: Vec<String>,
}

/// A body or observer name of a topic: `quadrotor3` → (`quadrotor`, Some(3)), `target` →
/// (`target`, None).
fn split_name(name: &str) -> Option<(&str, Option<usize>)> {
    let digits = name.len() - name.trim_end_matches(|c: char| c.is_ascii_digit()).len();
    let (kind, index) = name.split_at(name.len() - digits);
    let index = if index.is_empty() { None } else { Some(index.parse().ok()?) };
    matches!(kind, "quadrotor" | "target" | "camera").then_some((kind, index))
}

fn entity(name: &str) -> Option<Entity> {
    match split_name(name)? {
        ("quadrotor", Some(i)) => Some(Entity::Quadrotor(i)),
        ("target", j) => Some(Entity::Target(j.unwrap_or(0))),
        _ => None,
    }
}

fn observer(name: &str) -> Option<Observer> {
    match split_name(name)? {
        ("quadrotor", Some(i)) => Some(Observer::Quadrotor(i)),
        ("camera", Some(c)) => Some(Observer::Camera(c)),
        _ => None,
    }
}

/// What a topic of MODEL.md §18 is.
enum Known {
    Command(usize),
    QuadTruth(usize),
    TargetTruth(usize),
    /// occtrack's own output (estimates, the scene): not read.
    Ignored,
    Sees(Pair),
}

fn classify(topic: &str) -> Option<(Known, &'static str)> {
    let parts: Vec<&str> = topic.strip_prefix("/occtrack/")?.split('/').collect();
    match parts.as_slice() {
        [body, "cmd_vel"] => match entity(body)? {
            Entity::Quadrotor(i) => Some((Known::Command(i), TwistStamped::TYPE)),
            Entity::Target(_) => None,
        },
        [body, "truth"] => match entity(body)? {
            Entity::Quadrotor(i) => Some((Known::QuadTruth(i), PoseStamped::TYPE)),
            Entity::Target(j) => Some((Known::TargetTruth(j), PoseStamped::TYPE)),
        },
        [body, "estimate"] => entity(body).map(|_| (Known::Ignored, PoseWithCovarianceStamped::TYPE)),
        ["markers"] => Some((Known::Ignored, "visualization_msgs/msg/MarkerArray")),
        [obs, "sees", seen] => {
            let pair = Pair { observer: observer(obs)?, observed: entity(seen)? };
            Some((Known::Sees(pair), PointStamped::TYPE))
        }
        _ => None,
    }
}

/// The storage file of a bag folder.
fn storage_file(dir: &Path) -> Result<PathBuf, BagReadError> {
    let meta = dir.join("metadata.yaml");
    if let Ok(text) = std::fs::read_to_string(&meta) {
        // The list under `relative_file_paths:` (rosbag2's layout: `- name` lines below it).
        let mut lines = text.lines().skip_while(|l| l.trim() != "relative_file_paths:").skip(1);
        let files: Vec<&str> = lines
            .by_ref()
            .map_while(|l| l.trim().strip_prefix("- "))
            .map(|f| f.trim().trim_matches(['"', '\'']))
            .collect();
        return match files.as_slice() {
            [one] => Ok(dir.join(one)),
            [] => Err(BagReadError::Storage(format!(
                "{} lists no storage file under relative_file_paths",
                meta.display()
            ))),
            _ => Err(BagReadError::Storage(format!(
                "{} lists {} storage files; occtrack reads bags of one",
                meta.display(),
                files.len()
            ))),
        };
    }
    let entries = std::fs::read_dir(dir).map_err(|source| BagReadError::Io { path: dir.to_path_buf(), source })?;
    let mcaps: Vec<PathBuf> = entries
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    match mcaps.as_slice() {
        [one] => Ok(one.clone()),
        [] => Err(BagReadError::Storage(format!("{} holds no metadata.yaml and no .mcap file", dir.display()))),
        _ => Err(BagReadError::Storage(format!(
            "{} holds {} .mcap files and no metadata.yaml to choose one",
            dir.display(),
            mcaps.len()
        ))),
    }
}

fn decoded<M: RosMessage>(topic: &str, index: usize, data: &[u8]) -> Result<M, BagReadError> {
    decode(data).map_err(|source| BagReadError::Decode { topic: topic.to_owned(), index, source })
}

fn put(list: &mut Vec<Vec<Stamped>>, i: usize, value: Stamped) {
    if list.len() <= i {
        list.resize(i + 1, Vec::new());
    }
    list[i].push(value);
}

/// Reads the bag folder `dir`.
///
/// # Errors
/// [`BagReadError`], naming the topic, for a missing or damaged file, a known topic of another
/// type, a message that does not decode or stamps out of order.
pub fn read_bag(dir: &Path) -> Result<BagContents, BagReadError> {
    let path = storage_file(dir)?;
    let bytes = std::fs::read(&path).map_err(|source| BagReadError::Io { path: path.clone(), source })?;
    let mcap_error = |e: mcap::McapError| BagReadError::Mcap { path: path.clone(), reason: e.to_string() };
    let stream = mcap::MessageStream::new(&bytes).map_err(mcap_error)?;
    let mut out = BagContents::default();
    let mut last: std::collections::HashMap<String, (usize, u64)> = std::collections::HashMap::new();
    for message in stream {
        let message = message.map_err(mcap_error)?;
        out.messages += 1;
        let topic = message.channel.topic.as_str();
        let Some((known, expected)) = classify(topic) else {
            if !out.skipped_topics.iter().any(|t| t == topic) {
                out.skipped_topics.push(topic.to_owned());
            }
            continue;
        };
        if matches!(known, Known::Ignored) {
            continue; // occtrack's own outputs, read by nobody: not type-checked either
        }
        let found = message.channel.schema.as_ref().map_or("", |s| s.name.as_str());
        if found != expected {
            return Err(BagReadError::Type { topic: topic.to_owned(), found: found.to_owned(), expected });
        }
        let entry = last.entry(topic.to_owned()).or_insert((0, 0));
        let index = entry.0;
        let data = &message.data;
        let (stamp, value) = match known {
            Known::Command(_) => {
                let m: TwistStamped = decoded(topic, index, data)?;
                let l = m.twist.linear;
                (m.header.stamp, Vector3::new(l.x, l.y, l.z))
            }
            Known::QuadTruth(_) | Known::TargetTruth(_) => {
                let m: PoseStamped = decoded(topic, index, data)?;
                let p = m.pose.position;
                (m.header.stamp, Vector3::new(p.x, p.y, p.z))
            }
            Known::Ignored => continue,
            Known::Sees(_) => {
                let m: PointStamped = decoded(topic, index, data)?;
                (m.header.stamp, Vector3::new(m.point.x, m.point.y, m.point.z))
            }
        };
        let stamp = stamp.nanoseconds().ok_or_else(|| BagReadError::Stamp { topic: topic.to_owned(), index })?;
        if !value.iter().all(|v| v.is_finite()) {
            return Err(BagReadError::NonFinite { topic: topic.to_owned(), index });
        }
        if index > 0 && stamp < entry.1 {
            return Err(BagReadError::OutOfOrder { topic: topic.to_owned(), index, stamp, previous: entry.1 });
        }
        *entry = (index + 1, stamp);
        match known {
            Known::Command(i) => put(&mut out.commands, i, (stamp, value)),
            Known::QuadTruth(i) => put(&mut out.quadrotor_truth, i, (stamp, value)),
            Known::TargetTruth(j) => put(&mut out.target_truth, j, (stamp, value)),
            Known::Ignored => {}
            Known::Sees(pair) => out.measurements.push(BagMeasurement { stamp, pair, point: value }),
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn topic_names_parse_as_model_md_18_names_them() {
        assert!(matches!(classify("/occtrack/quadrotor12/cmd_vel"), Some((Known::Command(12), _))));
        assert!(matches!(classify("/occtrack/target/truth"), Some((Known::TargetTruth(0), _))));
        assert!(matches!(classify("/occtrack/target2/truth"), Some((Known::TargetTruth(2), _))));
        let Some((Known::Sees(p), ty)) = classify("/occtrack/camera0/sees/quadrotor1") else { panic!() };
        assert_eq!((p.observer, p.observed, ty), (Observer::Camera(0), Entity::Quadrotor(1), PointStamped::TYPE));
        for other in [
            "/tf",
            "/occtrack/target/cmd_vel",
            "/occtrack/camera/sees/target",
            "/occtrack/robot1/truth",
            "/occtrack/quadrotor/truth",
        ] {
            assert!(classify(other).is_none(), "{other}");
        }
    }
}
