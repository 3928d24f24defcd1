//! A ROS 2 node on rmw_zenoh's wire conventions ([`crate::rmw`]) over a Zenoh 1.10 session
//! (cargo feature `ros2`; docs/MODEL.md §18.2), and occtrack's two live nodes ([`nodes`]): the
//! tracker (`occtrack ros2`) and the simulator (`occtrack ros2 --sim`).
//!
//! A [`Node`] declares its liveliness token; each [`Publisher`] and [`Subscription`] declares
//! its own, so `ros2 node list` and `ros2 topic list` on an rmw_zenoh system show them. Data
//! goes on the topic's key expression as plain CDR with rmw_zenoh's attachment (sequence
//! number, source time, the publisher's GID). Zenoh's reliable transport with blocking congestion
//! control (ROS 2's default reliable QoS): a lock-stepped loop must lose nothing.
//!
//! rmw_zenoh's nodes are Zenoh peers that find each other through a router (`zenohd`, or
//! `ros2 run rmw_zenoh_cpp rmw_zenohd`) at `tcp/localhost:7447`; [`Ros2Options::router`] makes
//! an occtrack node that router itself, so two occtrack nodes need nothing else.

pub mod nodes;

use std::marker::PhantomData;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{SystemTime, UNIX_EPOCH};

use zenoh::Wait;

use crate::messages::{CdrError, RosMessage, decode, encode};
use crate::rmw::{Attachment, DEFAULT_QOS, EntityKind, NodeName, gid, topic_key};

/// Where a node's Zenoh session connects and listens.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Ros2Options {
    /// The ROS domain (`ROS_DOMAIN_ID`).
    pub domain: u32,
    /// Endpoints to connect to (rmw_zenoh's router: `tcp/localhost:7447`).
    pub connect: Vec<String>,
    /// Endpoints to listen on (a router's: `tcp/0.0.0.0:7447`).
    pub listen: Vec<String>,
    /// Open the session as a Zenoh router (the graph's hub) rather than as a peer.
    pub router: bool,
}

impl Default for Ros2Options {
    /// rmw_zenoh's defaults: domain 0, a peer that connects to the router on this machine.
    fn default() -> Self {
        Self { domain: 0, connect: vec!["tcp/localhost:7447".into()], listen: Vec::new(), router: false }
    }
}

/// A live ROS 2 node that failed.
#[derive(Debug, thiserror::Error)]
pub enum Ros2Error {
    /// Zenoh refused an operation (its errors are boxed trait objects: the text is kept).
    #[error("{operation}: {reason}")]
    Zenoh {
        /// What was attempted.
        operation: String,
        /// What Zenoh said.
        reason: String,
    },
    /// A message on a topic is not its type's CDR.
    #[error("{topic}: {source}")]
    Decode {
        /// The topic.
        topic: String,
        /// Why it does not decode.
        source: CdrError,
    },
    /// Nothing the loop needs arrived in time.
    #[error(
        "step {step}: waited {waited_s:.1} s for {what}; check that the other node runs with the same scenario, \
         --steps and --domain, and that both reach the router"
    )]
    Silent {
        /// The step the node was at.
        step: usize,
        /// What it waited for.
        what: String,
        /// How long, seconds.
        waited_s: f64,
    },
    /// A message the loop cannot use (a stamp out of order, a velocity missing).
    #[error("step {step}: {what}")]
    Protocol {
        /// The step.
        step: usize,
        /// What is wrong.
        what: String,
    },
    /// The scenario cannot be flown live.
    #[error("{0}")]
    Unsupported(String),
    /// The scenario's trajectory or planner cannot be built.
    #[error(transparent)]
    Sim(#[from] occtrack_sim::SimError),
    /// The filter failed.
    #[error("the filter failed at step {step}")]
    Filter {
        /// The step.
        step: usize,
        /// The filter's error.
        source: occtrack_core::error::EstimationError,
    },
}

fn zenoh_error(operation: impl Into<String>, e: &dyn std::fmt::Display) -> Ros2Error {
    Ros2Error::Zenoh { operation: operation.into(), reason: e.to_string() }
}

fn now_ns() -> i64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos() as i64)
}

/// A ROS 2 node: a Zenoh session and the node's liveliness token.
pub struct Node {
    session: zenoh::Session,
    name: NodeName,
    next_entity: AtomicU32,
    _token: zenoh::liveliness::LivelinessToken,
}

impl std::fmt::Debug for Node {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Node").field("name", &self.name).finish()
    }
}

/// A JSON list of strings for a Zenoh configuration value.
fn json_list(v: &[String]) -> String {
    let items: Vec<String> =
        v.iter().map(|s| format!("\"{}\"", s.replace('\\', "\\\\").replace('"', "\\\""))).collect();
    format!("[{}]", items.join(","))
}

impl Node {
    /// Opens a session (peer or router, multicast scouting off: the endpoints say where the
    /// graph is) and declares the node `name` in `namespace` (`/` for the root).
    ///
    /// # Errors
    /// [`Ros2Error::Zenoh`] when the session cannot be opened or the token declared.
    pub fn open(options: &Ros2Options, namespace: &str, name: &str) -> Result<Self, Ros2Error> {
        let mut config = zenoh::Config::default();
        let mode = if options.router { "\"router\"" } else { "\"peer\"" };
        for (k, v) in [
            ("mode", mode.to_owned()),
            ("listen/endpoints", json_list(&options.listen)),
            ("connect/endpoints", json_list(&options.connect)),
            ("scouting/multicast/enabled", "false".to_owned()),
            // Through the router only, never peer to peer: one link from each node, so the
            // messages of one node reach another in the order they were published.
            ("scouting/gossip/enabled", "false".to_owned()),
        ] {
            config.insert_json5(k, &v).map_err(|e| zenoh_error(format!("Zenoh configuration {k} = {v}"), &e))?;
        }
        let session = zenoh::open(config).wait().map_err(|e| {
            zenoh_error(
                format!(
                    "cannot open the Zenoh session (listen {:?}, connect {:?}); is a router running there?",
                    options.listen, options.connect
                ),
                &e,
            )
        })?;
        let name = NodeName {
            domain: options.domain,
            zid: session.zid().to_string(),
            node_id: 0,
            enclave: String::new(),
            namespace: namespace.to_owned(),
            name: name.to_owned(),
        };
        let token = session
            .liveliness()
            .declare_token(name.node_token())
            .wait()
            .map_err(|e| zenoh_error(format!("cannot declare the node token {}", name.node_token()), &e))?;
        Ok(Self { session, name, next_entity: AtomicU32::new(1), _token: token })
    }

    /// Closes the session after what it published has left: its transport's queues are
    /// flushed, so the last messages reach a subscriber that stays (dropping the node may lose
    /// them).
    ///
    /// # Errors
    /// [`Ros2Error::Zenoh`] when the session does not close cleanly.
    pub fn close(self) -> Result<(), Ros2Error> {
        self.session.close().wait().map_err(|e| zenoh_error("cannot close the Zenoh session", &e))
    }

    /// Whether any liveliness token of the graph matches `pattern` (a key expression with
    /// wildcards), as the graph shows it now.
    ///
    /// # Errors
    /// [`Ros2Error::Zenoh`] when the query fails.
    pub fn graph_has(&self, pattern: &str) -> Result<bool, Ros2Error> {
        let replies = self
            .session
            .liveliness()
            .get(pattern)
            .timeout(std::time::Duration::from_millis(500))
            .wait()
            .map_err(|e| zenoh_error(format!("cannot query the graph for {pattern}"), &e))?;
        Ok(replies.recv().is_ok_and(|r| r.result().is_ok()))
    }

    /// The node's place in the graph.
    pub fn name(&self) -> &NodeName {
        &self.name
    }

    /// The number of Zenoh sessions this one is connected to (routers and peers).
    pub fn connections(&self) -> usize {
        let info = self.session.info();
        info.routers_zid().wait().count() + info.peers_zid().wait().count()
    }

    fn entity_token(&self, kind: EntityKind, topic: &str, ros_type: &str, hash: &str) -> String {
        let id = self.next_entity.fetch_add(1, Ordering::Relaxed);
        self.name.entity_token(kind, id, topic, ros_type, hash, DEFAULT_QOS)
    }

    fn declare_token(&self, token: &str) -> Result<zenoh::liveliness::LivelinessToken, Ros2Error> {
        self.session
            .liveliness()
            .declare_token(token.to_owned())
            .wait()
            .map_err(|e| zenoh_error(format!("cannot declare the token {token}"), &e))
    }

    /// A publisher of `M` on `topic` (fully qualified, e.g. `/cf0/cmd_vel`).
    ///
    /// # Errors
    /// [`Ros2Error::Zenoh`] when Zenoh refuses the declaration.
    pub fn publisher<M: RosMessage>(&self, topic: &str) -> Result<Publisher<M>, Ros2Error> {
        let token = self.entity_token(EntityKind::Publisher, topic, M::TYPE, M::HASH);
        let key = topic_key(self.name.domain, topic, M::TYPE, M::HASH);
        let inner = self
            .session
            .declare_publisher(key.clone())
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .wait()
            .map_err(|e| zenoh_error(format!("cannot publish on {topic} ({key})"), &e))?;
        let live = self.declare_token(&token)?;
        Ok(Publisher {
            inner,
            gid: gid(&token),
            sequence: 0,
            topic: topic.to_owned(),
            _token: live,
            _message: PhantomData,
        })
    }

    /// A subscription to `M` on `topic`: `handler` gets each message, or the error of one that
    /// does not decode, on Zenoh's thread, in the order they arrive.
    ///
    /// # Errors
    /// [`Ros2Error::Zenoh`] when Zenoh refuses the declaration.
    pub fn subscribe<M, F>(&self, topic: &str, handler: F) -> Result<Subscription, Ros2Error>
    where
        M: RosMessage + 'static,
        F: Fn(Result<M, Ros2Error>) + Send + Sync + 'static,
    {
        let token = self.entity_token(EntityKind::Subscription, topic, M::TYPE, M::HASH);
        let key = topic_key(self.name.domain, topic, M::TYPE, M::HASH);
        let name = topic.to_owned();
        let inner = self
            .session
            .declare_subscriber(key.clone())
            .callback(move |sample| {
                let bytes = sample.payload().to_bytes();
                handler(decode::<M>(&bytes).map_err(|source| Ros2Error::Decode { topic: name.clone(), source }));
            })
            .wait()
            .map_err(|e| zenoh_error(format!("cannot subscribe to {topic} ({key})"), &e))?;
        let live = self.declare_token(&token)?;
        Ok(Subscription { _inner: inner, _token: live })
    }
}

/// A publisher of one message type on one topic.
pub struct Publisher<M> {
    inner: zenoh::pubsub::Publisher<'static>,
    gid: [u8; 16],
    sequence: i64,
    topic: String,
    _token: zenoh::liveliness::LivelinessToken,
    _message: PhantomData<fn(&M)>,
}

impl<M> std::fmt::Debug for Publisher<M> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Publisher").field("topic", &self.topic).field("sequence", &self.sequence).finish()
    }
}

impl<M: RosMessage> Publisher<M> {
    /// Publishes `message` (CDR) with the next sequence number and the time now.
    ///
    /// # Errors
    /// [`Ros2Error::Zenoh`] when Zenoh cannot send it.
    pub fn publish(&mut self, message: &M) -> Result<(), Ros2Error> {
        self.sequence += 1;
        let attachment = Attachment { sequence: self.sequence, source_time_ns: now_ns(), gid: self.gid };
        self.inner
            .put(encode(message))
            .attachment(attachment.encode().to_vec())
            .wait()
            .map_err(|e| zenoh_error(format!("cannot publish on {}", self.topic), &e))
    }

    /// The topic.
    pub fn topic(&self) -> &str {
        &self.topic
    }
}

/// A subscription; dropping it ends it (and its token).
pub struct Subscription {
    _inner: zenoh::pubsub::Subscriber<()>,
    _token: zenoh::liveliness::LivelinessToken,
}

impl std::fmt::Debug for Subscription {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Subscription")
    }
}
