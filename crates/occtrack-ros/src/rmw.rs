//! rmw_zenoh's wire conventions (ROS 2 Jazzy, `rmw_zenoh_cpp` 0.2; docs/MODEL.md §18.2): how
//! a ROS 2 topic, its type and its QoS become Zenoh key expressions, the attachment every
//! message carries and the liveliness tokens that make up the ROS graph. Pure functions with no
//! Zenoh in them, so that they are tested without a network; `live` (cargo feature `ros2`)
//! puts them on a Zenoh session.
//!
//! Written here, not taken from a crate: the crates that speak rmw_zenoh were evaluated
//! (`hiroz` 0.2.1: zenoh with its default features, every transport and `ring`, 219 → 385
//! crates in the lock file;
//! `ros2-client`: DDS, and its Zenoh side publishes an all-zero type hash; `roslibrust`'s
//! zenoh backend: a bridge for ROS 1), and the conventions are a few string formats and a
//! 33-byte attachment on the Zenoh 1.10 session occtrack already builds for its decentralized
//! teams (docs/ros2.md has the comparison).
//!
//! | what | format |
//! |---|---|
//! | a topic's data | `<domain>/<topic without its leading '/'>/<pkg>::msg::dds_::<Name>_/<RIHS01 hash>` |
//! | a node | `@ros2_lv/<domain>/<zid>/<node id>/<node id>/NN/<enclave>/<namespace>/<name>` |
//! | a publisher (`MP`) or subscription (`MS`) | the node's token with its own entity id, then `/<topic>/<type>/<hash>/<qos>` |
//! | the attachment | sequence number (i64 LE), source time (i64 LE, ns since the epoch), 16 (the GID's length), the 16-byte GID |
//!
//! In a liveliness token every name is *mangled*: each `/` becomes `%`, an empty name is `%`.
//! The QoS is `reliability:durability:history,depth:deadline s,ns:lifespan s,ns:liveliness,lease s,ns`
//! with a field left empty where it has ROS 2's default (reliable, volatile, keep last, the
//! infinite durations, automatic liveliness). A publisher's GID is the first 16 bytes of the
//! XXH3-128 hash of its liveliness token, the low 64 bits first, each little-endian.

use std::fmt::Write as _;

/// ROS 2's default QoS (reliable, volatile, keep the last 10, no deadline, lifespan or lease)
/// as rmw_zenoh writes it in a token.
pub const DEFAULT_QOS: &str = "::,10:,:,:,,";

/// The prefix of every liveliness token of the ROS graph.
pub const LIVELINESS_PREFIX: &str = "@ros2_lv";

/// rmw_zenoh's name of a message type in key expressions: `geometry_msgs/msg/Twist` →
/// `geometry_msgs::msg::dds_::Twist_` (the DDS-mangled C++ name rmw_zenoh kept).
pub fn dds_type_name(ros_type: &str) -> String {
    let mut parts = ros_type.rsplitn(2, '/');
    let name = parts.next().unwrap_or(ros_type);
    let package = parts.next().unwrap_or("").replace('/', "::");
    format!("{package}::dds_::{name}_")
}

/// A name as it appears in a liveliness token: every `/` replaced by `%`; empty as `%`.
pub fn mangle(name: &str) -> String {
    if name.is_empty() { "%".to_owned() } else { name.replace('/', "%") }
}

/// The key expression of a topic's data: `<domain>/<topic>/<type>/<hash>`, the topic without
/// its leading `/`.
pub fn topic_key(domain: u32, topic: &str, ros_type: &str, hash: &str) -> String {
    format!("{domain}/{}/{}/{hash}", topic.trim_start_matches('/'), dds_type_name(ros_type))
}

/// What a liveliness token declares.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EntityKind {
    /// A node (`NN`).
    Node,
    /// A publisher (`MP`).
    Publisher,
    /// A subscription (`MS`).
    Subscription,
}

impl EntityKind {
    /// Its two letters in a token.
    pub fn code(self) -> &'static str {
        match self {
            Self::Node => "NN",
            Self::Publisher => "MP",
            Self::Subscription => "MS",
        }
    }
}

/// A node's place in the ROS graph: what every one of its tokens starts with.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeName {
    /// The ROS domain (`ROS_DOMAIN_ID`, 0 by default).
    pub domain: u32,
    /// The Zenoh session's id, in the hexadecimal form Zenoh prints.
    pub zid: String,
    /// The node's id within its session.
    pub node_id: u32,
    /// The security enclave (empty: none).
    pub enclave: String,
    /// The namespace (`/` for the root).
    pub namespace: String,
    /// The node's name.
    pub name: String,
}

impl NodeName {
    /// The namespace as tokens write it: the root `/` as `%`, `/occtrack` as `%occtrack`.
    fn namespace_field(&self) -> String {
        if self.namespace == "/" { "%".to_owned() } else { mangle(&self.namespace) }
    }

    /// The node's own liveliness token.
    pub fn node_token(&self) -> String {
        format!(
            "{LIVELINESS_PREFIX}/{}/{}/{}/{}/{}/{}/{}/{}",
            self.domain,
            self.zid,
            self.node_id,
            self.node_id,
            EntityKind::Node.code(),
            mangle(&self.enclave),
            self.namespace_field(),
            self.name
        )
    }

    /// The token of a publisher or subscription with entity id `entity_id` on `topic` (fully
    /// qualified, with its leading `/`) of `ros_type` with `hash`, under `qos` ([`DEFAULT_QOS`]).
    pub fn entity_token(
        &self,
        kind: EntityKind,
        entity_id: u32,
        topic: &str,
        ros_type: &str,
        hash: &str,
        qos: &str,
    ) -> String {
        let mut s = format!(
            "{LIVELINESS_PREFIX}/{}/{}/{}/{entity_id}/{}/{}/{}/{}",
            self.domain,
            self.zid,
            self.node_id,
            kind.code(),
            mangle(&self.enclave),
            self.namespace_field(),
            self.name
        );
        let _ = write!(s, "/{}/{}/{hash}/{qos}", mangle(topic), dds_type_name(ros_type));
        s
    }
}

/// A publisher's global id: XXH3-128 of its liveliness token, low 64 bits then high, each
/// little-endian.
pub fn gid(token: &str) -> [u8; 16] {
    let h = xxhash_rust::xxh3::xxh3_128(token.as_bytes());
    let mut out = [0u8; 16];
    out[..8].copy_from_slice(&(h as u64).to_le_bytes());
    out[8..].copy_from_slice(&((h >> 64) as u64).to_le_bytes());
    out
}

/// The attachment rmw_zenoh puts on every message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Attachment {
    /// The publisher's sequence number (1 for its first message).
    pub sequence: i64,
    /// The source time: nanoseconds since the Unix epoch when it was published.
    pub source_time_ns: i64,
    /// The publisher's GID ([`gid`]).
    pub gid: [u8; 16],
}

/// The attachment's length in bytes.
pub const ATTACHMENT_LEN: usize = 8 + 8 + 1 + 16;

impl Attachment {
    /// Its bytes: the two numbers little-endian, then the GID with its length (16) before it,
    /// as Zenoh's serializer writes a byte array.
    pub fn encode(&self) -> [u8; ATTACHMENT_LEN] {
        let mut out = [0u8; ATTACHMENT_LEN];
        out[..8].copy_from_slice(&self.sequence.to_le_bytes());
        out[8..16].copy_from_slice(&self.source_time_ns.to_le_bytes());
        out[16] = 16;
        out[17..].copy_from_slice(&self.gid);
        out
    }

    /// The attachment of `bytes`; `None` when they are not one.
    pub fn decode(bytes: &[u8]) -> Option<Self> {
        if bytes.len() != ATTACHMENT_LEN || bytes[16] != 16 {
            return None;
        }
        let num = |r: std::ops::Range<usize>| i64::from_le_bytes(bytes[r].try_into().expect("8 bytes"));
        Some(Self { sequence: num(0..8), source_time_ns: num(8..16), gid: bytes[17..].try_into().expect("16 bytes") })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // Captured on ROS domain 87 from `rmw_zenoh_cpp` 0.2.13 (ROS 2 Jazzy's demo talker and
    // listener): the talker's node token, its `/chatter` publisher's token (depth 7), the
    // listener's subscription token (the default depth 10), the data key and the attachment of
    // the talker's third message.
    const ZID_TALKER: &str = "78cf7f7f723020cd89f943acf3eb2710";
    const STRING_HASH: &str = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18";
    const TALKER_NODE: &str = "@ros2_lv/87/78cf7f7f723020cd89f943acf3eb2710/0/0/NN/%/%/talker";
    const TALKER_CHATTER: &str = "@ros2_lv/87/78cf7f7f723020cd89f943acf3eb2710/0/11/MP/%/%/talker/%chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,7:,:,:,,";
    const LISTENER_CHATTER: &str = "@ros2_lv/87/f54a4cdf922715d7d8be8d57bc314b9b/0/11/MS/%/%/listener/%chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,10:,:,:,,";
    const CHATTER_KEY: &str = "87/chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18";
    const CHATTER_ATTACHMENT: &str = "0300000000000000dca5f02d39ace8181031b1bb10e2fda68e3b7018e216540748";

    fn node(zid: &str, name: &str) -> NodeName {
        NodeName {
            domain: 87,
            zid: zid.into(),
            node_id: 0,
            enclave: String::new(),
            namespace: "/".into(),
            name: name.into(),
        }
    }

    fn hex(s: &str) -> Vec<u8> {
        (0..s.len()).step_by(2).map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap()).collect()
    }

    #[test]
    fn tokens_and_keys_match_rmw_zenoh_captures() {
        let talker = node(ZID_TALKER, "talker");
        assert_eq!(talker.node_token(), TALKER_NODE);
        let depth7 = DEFAULT_QOS.replace(",10:", ",7:");
        assert_eq!(
            talker.entity_token(EntityKind::Publisher, 11, "/chatter", "std_msgs/msg/String", STRING_HASH, &depth7),
            TALKER_CHATTER
        );
        let listener = node("f54a4cdf922715d7d8be8d57bc314b9b", "listener");
        assert_eq!(
            listener.entity_token(
                EntityKind::Subscription,
                11,
                "/chatter",
                "std_msgs/msg/String",
                STRING_HASH,
                DEFAULT_QOS
            ),
            LISTENER_CHATTER
        );
        assert_eq!(topic_key(87, "/chatter", "std_msgs/msg/String", STRING_HASH), CHATTER_KEY);
    }

    #[test]
    fn names_are_mangled_and_namespaced() {
        let mut n = node(ZID_TALKER, "tracker");
        n.namespace = "/occtrack".into();
        assert!(n.node_token().ends_with("/NN/%/%occtrack/tracker"), "{}", n.node_token());
        let t = n.entity_token(
            EntityKind::Subscription,
            3,
            "/cf0/cmd_vel",
            "geometry_msgs/msg/Twist",
            "RIHS01_x",
            DEFAULT_QOS,
        );
        assert!(t.contains("/3/MS/%/%occtrack/tracker/%cf0%cmd_vel/geometry_msgs::msg::dds_::Twist_/RIHS01_x/"), "{t}");
        assert_eq!(dds_type_name("rosgraph_msgs/msg/Clock"), "rosgraph_msgs::msg::dds_::Clock_");
        assert_eq!(mangle(""), "%");
        assert_eq!(
            topic_key(7, "/cf2/cmd_vel", "geometry_msgs/msg/Twist", "H"),
            "7/cf2/cmd_vel/geometry_msgs::msg::dds_::Twist_/H"
        );
    }

    /// The captured attachment decodes (sequence 3, a source time in 2023 or later) and encodes
    /// back to its bytes; its GID is [`gid`] of the talker's publisher token.
    #[test]
    fn attachment_and_gid_match_a_capture() {
        let bytes = hex(CHATTER_ATTACHMENT);
        let a = Attachment::decode(&bytes).expect("the capture is an attachment");
        assert_eq!(a.sequence, 3);
        assert!(a.source_time_ns > 1_700_000_000 * 1_000_000_000);
        assert_eq!(a.encode().to_vec(), bytes);
        assert_eq!(a.gid, gid(TALKER_CHATTER));
        assert_ne!(gid(TALKER_CHATTER), gid(LISTENER_CHATTER), "distinct tokens, distinct GIDs");
        assert_eq!(Attachment::decode(&bytes[..32]), None);
        let mut wrong = bytes.clone();
        wrong[16] = 15;
        assert_eq!(Attachment::decode(&wrong), None);
    }
}
