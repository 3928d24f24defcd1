//! occtrack's ROS 2 interfaces: an episode as a rosbag2 bag that `ros2 bag`, Foxglove and
//! `rosbags` open with the standard `common_interfaces` types (docs/MODEL.md §18).
//!
//! - [`messages`]: the message types, their CDR encoding and their schemas and type hashes;
//! - [`bag`]: a rosbag2 folder (MCAP storage) from messages;
//! - [`episode`]: the topics of an episode ([`write_episode_bag`]) and a step's 3D scene;
//! - [`reader`]: a bag's commands, measurements and truth ([`read_bag`]);
//! - [`replay`]: the joint EKF run on them ([`replay()`]).

pub mod bag;
pub mod episode;
#[cfg(feature = "ros2")]
pub mod live;
pub mod messages;
pub mod reader;
pub mod replay;
pub mod rmw;

pub use bag::{BagError, BagSummary, BagWriter};
pub use episode::{EpisodeBagError, Scene, markers, scene_markers, write_episode_bag};
pub use reader::{BagContents, BagReadError, read_bag};
pub use replay::{Replay, ReplayError, ReplayStep, replay};
