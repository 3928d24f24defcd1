//! rosbag2 folders: a `metadata.yaml` and one MCAP file (profile `ros2`, `ros2msg` schemas,
//! CDR messages, uncompressed), which `ros2 bag`, Foxglove and `rosbags` open without any
//! definitions of ours.
//!
//! [`BagWriter`] streams: each message goes into the MCAP file as it is added (stamps must
//! not decrease; log and publish time are the stamp), so a long episode's bag does not sit in
//! memory; [`BagWriter::finish`] writes the MCAP summary and then `metadata.yaml` (rosbag2's
//! format version 9, that of Jazzy), which needs the counts. `metadata.yaml` is written by
//! hand: its layout is fixed, and no maintained YAML serializer is among the project's
//! dependencies (serde_yaml is archived).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::messages::{RosMessage, encode};

/// A bag that cannot be written.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    /// A file of the folder cannot be created or written.
    #[error("cannot write {path}")]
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
    /// A message stamped before the one added before it.
    #[error(
        "topic {topic}: a message stamped {stamp} ns follows one stamped {last} ns (a bag is written in stamp order)"
    )]
    Order {
        /// The topic.
        topic: String,
        /// Its stamp.
        stamp: u64,
        /// The latest stamp so far.
        last: u64,
    },
}

/// One topic of a bag.
#[derive(Debug, Clone)]
struct Topic {
    name: String,
    ty: &'static str,
    hash: &'static str,
    channel: u16,
    count: u64,
}

/// A rosbag2 folder being written.
pub struct BagWriter {
    dir: PathBuf,
    file: String,
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    topics: Vec<Topic>,
    index: BTreeMap<String, usize>,
    schemas: BTreeMap<&'static str, u16>,
    /// (first, last) stamp so far.
    span: Option<(u64, u64)>,
    messages: u64,
}

impl std::fmt::Debug for BagWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BagWriter").field("path", &self.path).field("messages", &self.messages).finish_non_exhaustive()
    }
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
    /// Starts the bag in the folder `dir` (which must exist): its storage file is
    /// `<name>_0.mcap`, as rosbag2 names the first file of a bag folder called `<name>`.
    ///
    /// # Errors
    /// [`BagError`] when the file cannot be created.
    pub fn create(dir: &Path, name: &str) -> Result<Self, BagError> {
        let file = format!("{name}_0.mcap");
        let path = dir.join(&file);
        let out = File::create(&path).map_err(|source| BagError::Io { path: path.clone(), source })?;
        let options = mcap::WriteOptions::new()
            .compression(None)
            .profile("ros2")
            .library(concat!("occtrack-", env!("CARGO_PKG_VERSION")));
        let mut writer = options
            .create(BufWriter::new(out))
            .map_err(|e| BagError::Mcap { path: path.clone(), reason: e.to_string() })?;
        writer
            .write_metadata(&mcap::records::Metadata {
                name: "rosbag2".to_owned(),
                metadata: BTreeMap::from([("ros_distro".to_owned(), "jazzy".to_owned())]),
            })
            .map_err(|e| BagError::Mcap { path: path.clone(), reason: e.to_string() })?;
        Ok(Self {
            dir: dir.to_path_buf(),
            file,
            path,
            writer,
            topics: Vec::new(),
            index: BTreeMap::new(),
            schemas: BTreeMap::new(),
            span: None,
            messages: 0,
        })
    }

    fn mcap_error(&self, e: mcap::McapError) -> BagError {
        BagError::Mcap { path: self.path.clone(), reason: e.to_string() }
    }

    /// Writes `message` on `topic`, stamped `stamp_ns` (nanoseconds of simulation time; not
    /// before the stamp of the message added before it).
    ///
    /// # Errors
    /// [`BagError::TopicType`] when `topic` already carries another type, [`BagError::Order`]
    /// for a stamp before the last one, [`BagError::Mcap`] when the file cannot be written.
    pub fn add<M: RosMessage>(&mut self, topic: &str, stamp_ns: u64, message: &M) -> Result<(), BagError> {
        if let Some((_, last)) = self.span
            && stamp_ns < last
        {
            return Err(BagError::Order { topic: topic.to_owned(), stamp: stamp_ns, last });
        }
        let k = match self.index.get(topic) {
            Some(&k) if self.topics[k].ty != M::TYPE => {
                return Err(BagError::TopicType { topic: topic.to_owned(), first: self.topics[k].ty, second: M::TYPE });
            }
            Some(&k) => k,
            None => {
                let schema = match self.schemas.get(M::TYPE) {
                    Some(&id) => id,
                    None => {
                        let id = self.writer.add_schema(M::TYPE, "ros2msg", M::SCHEMA.as_bytes());
                        let id = id.map_err(|e| self.mcap_error(e))?;
                        self.schemas.insert(M::TYPE, id);
                        id
                    }
                };
                let metadata = BTreeMap::from([
                    ("offered_qos_profiles".to_owned(), "[]".to_owned()),
                    ("topic_type_hash".to_owned(), M::HASH.to_owned()),
                ]);
                let channel =
                    self.writer.add_channel(schema, topic, "cdr", &metadata).map_err(|e| self.mcap_error(e))?;
                self.topics.push(Topic { name: topic.to_owned(), ty: M::TYPE, hash: M::HASH, channel, count: 0 });
                self.index.insert(topic.to_owned(), self.topics.len() - 1);
                self.topics.len() - 1
            }
        };
        let header = mcap::records::MessageHeader {
            channel_id: self.topics[k].channel,
            sequence: u32::try_from(self.messages).unwrap_or(u32::MAX),
            log_time: stamp_ns,
            publish_time: stamp_ns,
        };
        self.writer.write_to_known_channel(&header, &encode(message)).map_err(|e| self.mcap_error(e))?;
        self.topics[k].count += 1;
        self.messages += 1;
        self.span = Some(self.span.map_or((stamp_ns, stamp_ns), |(first, _)| (first, stamp_ns)));
        Ok(())
    }

    /// Messages written so far.
    pub fn len(&self) -> u64 {
        self.messages
    }

    /// Whether nothing was written.
    pub fn is_empty(&self) -> bool {
        self.messages == 0
    }

    /// Ends the MCAP file and writes `metadata.yaml`.
    ///
    /// # Errors
    /// [`BagError`] when a file cannot be written.
    pub fn finish(mut self) -> Result<BagSummary, BagError> {
        self.writer.finish().map_err(|e| self.mcap_error(e))?;
        let Self { dir, file, path, writer, topics, span, messages, .. } = self;
        let mut inner = writer.into_inner();
        inner.flush().map_err(|source| BagError::Io { path: path.clone(), source })?;
        drop(inner);
        let (start, last) = span.unwrap_or((0, 0));
        let yaml = metadata_yaml(&topics, &file, start, last - start, messages);
        let meta = dir.join("metadata.yaml");
        std::fs::write(&meta, yaml).map_err(|source| BagError::Io { path: meta, source })?;
        Ok(BagSummary { mcap: path, messages, topics: topics.len() })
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
