//! rosbag2 folders: a `metadata.yaml` and one MCAP file (profile `ros2`, `ros2msg` schemas,
//! CDR messages, uncompressed), which `ros2 bag`, Foxglove and `rosbags` open without any
//! definitions of ours.
//!
//! [`BagWriter`] collects messages in memory and writes the folder in [`BagWriter::finish`]:
//! the MCAP file with its messages ordered by stamp (log and publish time are the stamp;
//! equal stamps keep the order they were added in), then `metadata.yaml` (rosbag2's format
//! version 9, that of Jazzy). `metadata.yaml` is written by hand: its layout is fixed, and no
//! maintained YAML serializer is among the project's dependencies (serde_yaml is archived).

use std::collections::BTreeMap;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::messages::{RosMessage, encode};

/// A bag that cannot be written.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    /// A file of the folder cannot be created or written.
    #[error("cannot write {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The MCAP writer failed.
    #[error("cannot write the MCAP file {path}: {reason}")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// The writer's message.
        reason: String,
    },
    /// One topic given two types.
    #[error("topic {topic} has type {first}; a message of type {second} cannot join it")]
    TopicType {
        /// The topic.
        topic: String,
        /// Its type.
        first: &'static str,
        /// The other type.
        second: &'static str,
    },
}

/// One topic of a bag.
#[derive(Debug, Clone)]
struct Topic {
    name: String,
    ty: &'static str,
    schema: &'static str,
    hash: &'static str,
    count: u64,
}

/// A rosbag2 folder being assembled.
#[derive(Debug, Default)]
pub struct BagWriter {
    topics: Vec<Topic>,
    index: BTreeMap<String, usize>,
    /// (stamp in ns, topic index, CDR payload), in the order added.
    messages: Vec<(u64, usize, Vec<u8>)>,
}

/// What [`BagWriter::finish`] wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BagSummary {
    /// The MCAP file.
    pub mcap: PathBuf,
    /// Messages written.
    pub messages: u64,
    /// Topics written.
    pub topics: usize,
}

impl BagWriter {
    /// An empty bag.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds `message` on `topic`, stamped `stamp_ns` (nanoseconds of simulation time).
    ///
    /// # Errors
    /// [`BagError::TopicType`] when `topic` already carries another type.
    pub fn add<M: RosMessage>(&mut self, topic: &str, stamp_ns: u64, message: &M) -> Result<(), BagError> {
        let k = match self.index.get(topic) {
            Some(&k) => {
                if self.topics[k].ty != M::TYPE {
                    return Err(BagError::TopicType {
                        topic: topic.to_owned(),
                        first: self.topics[k].ty,
                        second: M::TYPE,
                    });
                }
                k
            }
            None => {
                self.topics.push(Topic {
                    name: topic.to_owned(),
                    ty: M::TYPE,
                    schema: M::SCHEMA,
                    hash: M::HASH,
                    count: 0,
                });
                self.index.insert(topic.to_owned(), self.topics.len() - 1);
                self.topics.len() - 1
            }
        };
        self.topics[k].count += 1;
        self.messages.push((stamp_ns, k, encode(message)));
        Ok(())
    }

    /// Messages added so far.
    pub fn len(&self) -> usize {
        self.messages.len()
    }

    /// Whether nothing was added.
    pub fn is_empty(&self) -> bool {
        self.messages.is_empty()
    }

    /// Writes the bag into the folder `dir` (which must exist): `metadata.yaml` and
    /// `<name>_0.mcap`, as rosbag2 names the storage file of a bag folder called `<name>`.
    ///
    /// # Errors
    /// [`BagError`] when a file cannot be written.
    pub fn finish(mut self, dir: &Path, name: &str) -> Result<BagSummary, BagError> {
        let file = format!("{name}_0.mcap");
        let path = dir.join(&file);
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| BagError::Io { path, source }
        };
        let mcap_err = |reason: mcap::McapError| BagError::Mcap { path: path.clone(), reason: reason.to_string() };
        // A stable sort: equal stamps keep the order they were added in (a measurement before
        // the command of the same instant, as they happened).
        self.messages.sort_by_key(|m| m.0);
        let out = std::fs::File::create(&path).map_err(io(&path))?;
        let options = mcap::WriteOptions::new()
            .compression(None)
            .profile("ros2")
            .library(concat!("occtrack-", env!("CARGO_PKG_VERSION")));
        let mut writer = options.create(BufWriter::new(out)).map_err(mcap_err)?;
        let mut channels = Vec::with_capacity(self.topics.len());
        let mut schemas: BTreeMap<&str, u16> = BTreeMap::new();
        for t in &self.topics {
            let schema = match schemas.get(t.ty) {
                Some(&id) => id,
                None => {
                    let id = writer.add_schema(t.ty, "ros2msg", t.schema.as_bytes()).map_err(mcap_err)?;
                    schemas.insert(t.ty, id);
                    id
                }
            };
            let metadata = BTreeMap::from([
                ("offered_qos_profiles".to_owned(), "[]".to_owned()),
                ("topic_type_hash".to_owned(), t.hash.to_owned()),
            ]);
            channels.push(writer.add_channel(schema, &t.name, "cdr", &metadata).map_err(mcap_err)?);
        }
        writer
            .write_metadata(&mcap::records::Metadata {
                name: "rosbag2".to_owned(),
                metadata: BTreeMap::from([("ros_distro".to_owned(), "jazzy".to_owned())]),
            })
            .map_err(mcap_err)?;
        for (sequence, (stamp, k, payload)) in self.messages.iter().enumerate() {
            let header = mcap::records::MessageHeader {
                channel_id: channels[*k],
                sequence: u32::try_from(sequence).unwrap_or(u32::MAX),
                log_time: *stamp,
                publish_time: *stamp,
            };
            writer.write_to_known_channel(&header, payload).map_err(mcap_err)?;
        }
        writer.finish().map_err(mcap_err)?;
        let mut inner = writer.into_inner();
        inner.flush().map_err(io(&path))?;
        drop(inner);

        let start = self.messages.first().map_or(0, |m| m.0);
        let duration = self.messages.last().map_or(0, |m| m.0) - start;
        let total = self.messages.len() as u64;
        let yaml = metadata_yaml(&self.topics, &file, start, duration, total);
        let meta = dir.join("metadata.yaml");
        std::fs::write(&meta, yaml).map_err(io(&meta))?;
        Ok(BagSummary { mcap: path, messages: total, topics: self.topics.len() })
    }
}

/// rosbag2's `metadata.yaml`, format version 9.
fn metadata_yaml(topics: &[Topic], file: &str, start: u64, duration: u64, total: u64) -> String {
    let mut y = String::from("rosbag2_bagfile_information:\n");
    y += "  version: 9\n";
    y += "  storage_identifier: mcap\n";
    y += &format!("  duration:\n    nanoseconds: {duration}\n");
    y += &format!("  starting_time:\n    nanoseconds_since_epoch: {start}\n");
    y += &format!("  message_count: {total}\n");
    y += "  topics_with_message_count:\n";
    for t in topics {
        y += "    - topic_metadata:\n";
        y += &format!("        name: {}\n", t.name);
        y += &format!("        type: {}\n", t.ty);
        y += "        serialization_format: cdr\n";
        y += "        offered_qos_profiles: []\n";
        y += &format!("        type_description_hash: {}\n", t.hash);
        y += &format!("      message_count: {}\n", t.count);
    }
    y += "  compression_format: \"\"\n";
    y += "  compression_mode: \"\"\n";
    y += &format!("  relative_file_paths:\n    - {file}\n");
    y += "  files:\n";
    y += &format!("    - path: {file}\n");
    y += &format!("      starting_time:\n        nanoseconds_since_epoch: {start}\n");
    y += &format!("      duration:\n        nanoseconds: {duration}\n");
    y += &format!("      message_count: {total}\n");
    y += "  custom_data: ~\n";
    y += "  ros_distro: jazzy\n";
    y
}
