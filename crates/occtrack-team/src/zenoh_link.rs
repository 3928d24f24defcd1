//! The agents over Zenoh (cargo feature `zenoh`): one Zenoh session per agent, peer mode,
//! explicit TCP endpoints, multicast scouting and gossip off (docs/MODEL.md §15.4).
//!
//! **Topology.** Every agent listens on its own endpoint and connects to the agents before it,
//! so the team is a full mesh of TCP links (agent 0 is the world, agent i + 1 quadrotor i).
//! [`Endpoints::loopback_mesh`] makes that mesh on `127.0.0.1` from a base port; several
//! machines give each agent its `listen` and `connect` endpoints. Listening on all interfaces
//! (`0.0.0.0`, `[::]`) is refused.
//!
//! **Framing.** A Zenoh payload is the sender's wall clock (u64 nanoseconds since the Unix
//! epoch, little-endian) followed by the message of [`crate::message`]; the receiver takes the
//! difference to its own clock as the message latency (meaningful when the agents share a
//! clock, as on one machine).
//!
//! **Start and liveness.** A quadrotor waits until it is connected to every other agent, then
//! sends `hello` until the first tick; the world starts when every quadrotor has said hello.
//! Each quadrotor declares a liveliness token `{team}/alive/{i}`; when its process dies the
//! token disappears and the world counts it as gone (its body stays, hovering).

use std::sync::{Arc, Mutex, mpsc};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use zenoh::Wait;

use crate::{TeamError, TransportFailure};

/// The world agent's name in errors.
const WORLD: &str = "the world agent";
use crate::agent::{Key, Outbox, QuadrotorAgent, WorldAgent};
use crate::message::{Body, Sender, decode, encode};

/// Where one agent listens and which agents it connects to.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Endpoints {
    /// Endpoints it listens on, e.g. `tcp/127.0.0.1:7447`.
    pub listen: Vec<String>,
    /// Endpoints of the agents it connects to.
    pub connect: Vec<String>,
}

impl Endpoints {
    /// Agent `index` (0: the world, i + 1: quadrotor i) of a full mesh on `127.0.0.1`, ports
    /// `base`, `base + 1`, …: it listens on `base + index` and connects to every lower one.
    pub fn loopback_mesh(base: u16, index: usize) -> Self {
        let ep = |i: usize| format!("tcp/127.0.0.1:{}", base as usize + i);
        Self { listen: vec![ep(index)], connect: (0..index).map(ep).collect() }
    }

    /// Agent `index` of a full mesh of `agents` on `127.0.0.1` that connects to every other
    /// one: a restarted agent, whose peers connected to its earlier process.
    pub fn loopback_mesh_all(base: u16, index: usize, agents: usize) -> Self {
        let ep = |i: usize| format!("tcp/127.0.0.1:{}", base as usize + i);
        Self { listen: vec![ep(index)], connect: (0..agents).filter(|&i| i != index).map(ep).collect() }
    }

    /// Checks every endpoint: `tcp/HOST:PORT` with a port, and no listening on all interfaces.
    ///
    /// # Errors
    /// [`TeamError::Endpoint`] naming the endpoint and what is wrong.
    pub fn check(&self) -> Result<(), TeamError> {
        for (what, list) in [("listen", &self.listen), ("connect", &self.connect)] {
            for e in list {
                let bad =
                    |reason: &str| TeamError::Endpoint { endpoint: e.clone(), reason: format!("{what}: {reason}") };
                let Some(addr) = e.strip_prefix("tcp/") else {
                    return Err(bad("only tcp/HOST:PORT endpoints are supported"));
                };
                let Some((host, port)) = addr.rsplit_once(':') else { return Err(bad("no port")) };
                if host.is_empty() || port.parse::<u16>().is_err() {
                    return Err(bad("expected tcp/HOST:PORT with a port in 1..65535"));
                }
                if what == "listen" && matches!(host, "0.0.0.0" | "[::]" | "::") {
                    return Err(bad("listening on all interfaces is not allowed; give an address"));
                }
            }
        }
        Ok(())
    }
}

/// What a link delivers.
#[derive(Debug)]
enum Event {
    Message(Key, Vec<u8>),
    Gone(u32),
}

/// One agent's Zenoh session.
pub struct ZenohLink {
    session: zenoh::Session,
    team: String,
    /// Whose session this is, for errors ("the world agent", "quadrotor agent i").
    who: String,
    rx: mpsc::Receiver<Event>,
    latencies: Arc<Mutex<Vec<f64>>>,
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    _token: Option<zenoh::liveliness::LivelinessToken>,
}

impl std::fmt::Debug for ZenohLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ZenohLink").field("team", &self.team).finish()
    }
}

fn now_ns() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64)
}

/// Parses a key expression of team `team` back into a [`Key`].
pub fn parse_key(team: &str, expr: &str) -> Option<Key> {
    let rest = expr.strip_prefix(team)?.strip_prefix('/')?;
    let (kind, arg) = rest.split_once('/').map_or((rest, None), |(k, a)| (k, Some(a)));
    let num = |a: Option<&str>| a.and_then(|a| a.parse::<u32>().ok());
    Some(match kind {
        "tick" => Key::Tick,
        "actuation" => Key::Actuation(num(arg)?),
        "sense" => Key::Sense(num(arg)?),
        "done" => Key::Done(num(arg)?),
        "hello" => Key::Hello(num(arg)?),
        "snapshot" => Key::Snapshot(num(arg)?),
        "share" => {
            let a = arg?;
            if let Some(i) = a.strip_prefix("quad") {
                Key::Share(Sender::Quadrotor(i.parse().ok()?))
            } else {
                Key::Share(Sender::Camera(a.strip_prefix("camera")?.parse().ok()?))
            }
        }
        _ => return None,
    })
}

/// The roles' subscriptions.
fn subscriptions(team: &str, quadrotor: Option<u32>) -> Vec<String> {
    match quadrotor {
        None => vec![format!("{team}/actuation/*"), format!("{team}/done/*"), format!("{team}/hello/*")],
        Some(i) => vec![
            format!("{team}/tick"),
            format!("{team}/sense/{i}"),
            format!("{team}/share/*"),
            format!("{team}/snapshot/{i}"),
        ],
    }
}

impl ZenohLink {
    /// Opens the session of the world (`quadrotor = None`) or of quadrotor `i` of team `team`.
    ///
    /// # Errors
    /// [`TeamError::Endpoint`] for a bad endpoint, [`TeamError::Transport`] when Zenoh cannot
    /// open the session or declare its subscriptions.
    pub fn open(team: &str, quadrotor: Option<u32>, endpoints: &Endpoints) -> Result<Self, TeamError> {
        endpoints.check()?;
        let who = quadrotor.map_or(WORLD.to_owned(), |i| format!("quadrotor agent {i}"));
        let transport = |what: &str, e: &dyn std::fmt::Display| TeamError::Transport {
            agent: who.clone(),
            failure: TransportFailure::Zenoh { operation: what.to_owned(), reason: e.to_string() },
        };
        let mut config = zenoh::Config::default();
        let list = |v: &[String]| serde_json_list(v);
        for (k, v) in [
            ("mode", "\"peer\"".to_owned()),
            ("listen/endpoints", list(&endpoints.listen)),
            ("connect/endpoints", list(&endpoints.connect)),
            ("scouting/multicast/enabled", "false".to_owned()),
            ("scouting/gossip/enabled", "false".to_owned()),
        ] {
            config.insert_json5(k, &v).map_err(|e| transport(&format!("configuration {k} = {v}"), &e))?;
        }
        let session = zenoh::open(config).wait().map_err(|e| {
            transport(
                &format!(
                    "cannot open the Zenoh session (listen {:?}, connect {:?})",
                    endpoints.listen, endpoints.connect
                ),
                &e,
            )
        })?;
        let (tx, rx) = mpsc::channel();
        let latencies = Arc::new(Mutex::new(Vec::new()));
        let mut subs = Vec::new();
        for expr in subscriptions(team, quadrotor) {
            let (tx, lat, team_name) = (tx.clone(), latencies.clone(), team.to_owned());
            let sub = session
                .declare_subscriber(expr.as_str())
                .callback(move |sample| {
                    let bytes = sample.payload().to_bytes();
                    let Some(key) = parse_key(&team_name, sample.key_expr().as_str()) else { return };
                    if bytes.len() >= 8 {
                        let sent = u64::from_le_bytes(bytes[..8].try_into().expect("8 bytes"));
                        if let Ok(mut l) = lat.lock() {
                            l.push(now_ns().saturating_sub(sent) as f64 * 1e-6);
                        }
                        let _ = tx.send(Event::Message(key, bytes[8..].to_vec()));
                    } else {
                        let _ = tx.send(Event::Message(key, bytes.to_vec()));
                    }
                })
                .wait()
                .map_err(|e| transport(&format!("cannot subscribe to {expr}"), &e))?;
            subs.push(sub);
        }
        let token = match quadrotor {
            Some(i) => Some(
                session
                    .liveliness()
                    .declare_token(format!("{team}/alive/{i}"))
                    .wait()
                    .map_err(|e| transport("cannot declare its liveliness token", &e))?,
            ),
            None => {
                let (tx, team_name) = (tx.clone(), team.to_owned());
                let sub = session
                    .liveliness()
                    .declare_subscriber(format!("{team}/alive/*"))
                    .callback(move |sample| {
                        if sample.kind() == zenoh::sample::SampleKind::Delete
                            && let Some(i) = sample
                                .key_expr()
                                .as_str()
                                .strip_prefix(&format!("{team_name}/alive/"))
                                .and_then(|i| i.parse().ok())
                        {
                            let _ = tx.send(Event::Gone(i));
                        }
                    })
                    .wait()
                    .map_err(|e| transport("cannot watch the quadrotors' liveliness", &e))?;
                subs.push(sub);
                None
            }
        };
        Ok(Self { session, team: team.to_owned(), who, rx, latencies, _subscribers: subs, _token: token })
    }

    /// Publishes every message of `out`.
    fn publish(&self, out: &mut Outbox) -> Result<(), TeamError> {
        for (key, body) in out.drain(..) {
            let mut payload = now_ns().to_le_bytes().to_vec();
            payload.extend_from_slice(&encode(&body));
            // Block, not zenoh's default Drop for puts: the lock-step protocol needs every tick,
            // actuation, done, hello and snapshot (a dropped one stalls the team; the radio's
            // faults are injected by the agents, not left to congestion).
            self.session
                .put(key.expr(&self.team), payload)
                .congestion_control(zenoh::qos::CongestionControl::Block)
                .wait()
                .map_err(|e| TeamError::Transport {
                    agent: self.who.clone(),
                    failure: TransportFailure::Zenoh {
                        operation: format!("cannot publish on {}", key.expr(&self.team)),
                        reason: e.to_string(),
                    },
                })?;
        }
        Ok(())
    }

    /// The number of Zenoh peers connected.
    fn peers(&self) -> usize {
        self.session.info().peers_zid().wait().count()
    }

    /// Waits until `count` peers are connected.
    fn wait_for_peers(&self, count: usize, timeout: Duration, who: &str) -> Result<(), TeamError> {
        let start = Instant::now();
        while self.peers() < count {
            if start.elapsed() > timeout {
                return Err(TeamError::Transport {
                    agent: who.to_owned(),
                    failure: TransportFailure::Peers {
                        connected: self.peers(),
                        expected: count,
                        waited_s: timeout.as_secs_f64(),
                    },
                });
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        Ok(())
    }

    /// Message latencies measured so far, milliseconds.
    pub fn latencies_ms(&self) -> Vec<f64> {
        self.latencies.lock().map(|l| l.clone()).unwrap_or_default()
    }
}

fn serde_json_list(v: &[String]) -> String {
    let items: Vec<String> = v.iter().map(|s| format!("\"{}\"", s.replace('"', ""))).collect();
    format!("[{}]", items.join(", "))
}

/// Timeouts and pacing of one agent's loop.
#[derive(Debug, Clone, Copy)]
pub struct LoopOptions {
    /// Longest wait for the other agents at the start.
    pub startup: Duration,
    /// Longest wait for any message once running (the world then reports a stall).
    pub idle: Duration,
    /// Real-time mode: the world starts step k no earlier than k·Δt after step 0.
    pub pace: Option<Duration>,
}

impl Default for LoopOptions {
    fn default() -> Self {
        Self { startup: Duration::from_secs(20), idle: Duration::from_secs(30), pace: None }
    }
}

/// Counters of one agent's loop.
#[derive(Debug, Clone, Default)]
pub struct LinkStats {
    /// Messages that did not decode (logged and dropped).
    pub decode_errors: usize,
    /// Message latencies, milliseconds.
    pub latencies_ms: Vec<f64>,
}

/// Runs the world agent of a team of `n` quadrotors over `link` until the episode ends.
///
/// # Errors
/// [`TeamError::Transport`] when the quadrotors do not connect in time or no message arrives
/// for `options.idle`.
pub fn run_world(
    world: &mut WorldAgent,
    link: &ZenohLink,
    n: usize,
    options: LoopOptions,
) -> Result<LinkStats, TeamError> {
    link.wait_for_peers(n, options.startup, "the world agent")?;
    let mut stats = LinkStats::default();
    let mut hello = vec![false; n];
    let start = Instant::now();
    while hello.iter().any(|h| !h) {
        let left = options.startup.saturating_sub(start.elapsed());
        match link.rx.recv_timeout(left) {
            Ok(Event::Message(Key::Hello(i), _)) if (i as usize) < n => hello[i as usize] = true,
            Ok(_) => {}
            Err(_) => {
                let missing: Vec<usize> = (0..n).filter(|&i| !hello[i]).collect();
                return Err(TeamError::Transport {
                    agent: WORLD.to_owned(),
                    failure: TransportFailure::NoHello { missing },
                });
            }
        }
    }
    let mut out = Vec::new();
    world.start(&mut out);
    link.publish(&mut out)?;
    let t0 = Instant::now();
    while !world.finished() {
        let ev = link.rx.recv_timeout(options.idle).map_err(|_| TeamError::Transport {
            agent: WORLD.to_owned(),
            failure: TransportFailure::Silent { idle_s: options.idle.as_secs_f64(), step: Some(world.step()) },
        })?;
        match ev {
            Event::Message(key, bytes) => match decode(&bytes) {
                Ok(body) if world.wants(&key) => world.handle(body, &mut out),
                Ok(_) => {}
                Err(e) => {
                    stats.decode_errors += 1;
                    eprintln!("warning: the world agent dropped a message on {}: {e}", key.expr(&link.team));
                }
            },
            Event::Gone(i) => world.on_gone(i as usize, &mut out),
        }
        if let Some(dt) = options.pace
            && out.iter().any(|(k, b)| *k == Key::Tick && matches!(b, Body::Tick { .. }))
        {
            let due = t0 + dt * world.step() as u32;
            if let Some(wait) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
        }
        link.publish(&mut out)?;
    }
    // Give the stop message time to leave before the session closes.
    std::thread::sleep(Duration::from_millis(100));
    stats.latencies_ms = link.latencies_ms();
    Ok(stats)
}

/// Runs a quadrotor agent of a team of `n` over `link` until the world stops or it is killed.
///
/// # Errors
/// [`TeamError::Transport`] when the other agents do not connect in time or nothing arrives for
/// `options.idle`; the agent's own errors.
pub fn run_quadrotor(
    agent: &mut QuadrotorAgent,
    link: &ZenohLink,
    n: usize,
    options: LoopOptions,
) -> Result<LinkStats, TeamError> {
    let who = format!("quadrotor agent {}", agent.id());
    // A restarted agent's team may have lost other agents too: it needs the world.
    link.wait_for_peers(if agent.waits_to_rejoin() { 1 } else { n }, options.startup, &who)?;
    let mut stats = LinkStats::default();
    let mut out = Vec::new();
    let mut started = false;
    let start = Instant::now();
    let mut last_hello = None::<Instant>;
    let mut last_message = Instant::now();
    while !agent.is_finished() {
        // Before the first tick, and for a restarted process until the world lets it in.
        let greet = if agent.waits_to_rejoin() { !agent.is_joined() } else { !started };
        if greet && last_hello.is_none_or(|t| t.elapsed() > Duration::from_millis(50)) {
            if start.elapsed() > options.startup {
                return Err(TeamError::Transport {
                    agent: who.clone(),
                    failure: TransportFailure::NotAdmitted {
                        rejoin: agent.waits_to_rejoin(),
                        waited_s: options.startup.as_secs_f64(),
                    },
                });
            }
            out.push((Key::Hello(agent.id() as u32), Body::Hello { robot: agent.id() as u32 }));
            link.publish(&mut out)?;
            last_hello = Some(Instant::now());
        }
        match link.rx.recv_timeout(Duration::from_millis(20)) {
            Ok(Event::Message(key, bytes)) => {
                last_message = Instant::now();
                match decode(&bytes) {
                    Ok(body) if agent.wants(&key) => {
                        started |= matches!(body, Body::Tick { .. }) && agent.is_joined();
                        agent.handle(body, &mut out)?;
                    }
                    Ok(_) => {}
                    Err(e) => {
                        stats.decode_errors += 1;
                        eprintln!("warning: {who} dropped a message on {}: {e}", key.expr(&link.team));
                    }
                }
                link.publish(&mut out)?;
            }
            Ok(Event::Gone(_)) => {}
            Err(_) => {
                if started && last_message.elapsed() > options.idle {
                    return Err(TeamError::Transport {
                        agent: who.clone(),
                        failure: TransportFailure::Silent { idle_s: options.idle.as_secs_f64(), step: None },
                    });
                }
            }
        }
    }
    stats.latencies_ms = link.latencies_ms();
    Ok(stats)
}

/// A team run over Zenoh in one process: the world and every quadrotor on its own thread, each
/// with its own Zenoh session, meshed over loopback from `base_port` (ports `base_port` …
/// `base_port + n`). The records equal [`crate::run_in_process`]'s for the same seed: the
/// agents decide on what has arrived, never on arrival order.
///
/// # Errors
/// As [`run_world`] and [`run_quadrotor`]; the first agent's error is returned.
pub fn run_threads(
    spec: &crate::TeamSpec<'_>,
    base_port: u16,
    options: LoopOptions,
) -> Result<(crate::TeamEpisode, LinkStats), TeamError> {
    let (mut world, quads, initial) = crate::team::build_agents(spec)?;
    let n = quads.len();
    let team = "occtrack";
    let handles: Vec<_> = quads
        .into_iter()
        .map(|mut q| {
            let ep = Endpoints::loopback_mesh(base_port, q.id() + 1);
            std::thread::spawn(move || -> Result<(QuadrotorAgent, LinkStats), TeamError> {
                let link = ZenohLink::open(team, Some(q.id() as u32), &ep)?;
                let stats = run_quadrotor(&mut q, &link, n, options)?;
                Ok((q, stats))
            })
        })
        .collect();
    let world_result = ZenohLink::open(team, None, &Endpoints::loopback_mesh(base_port, 0))
        .and_then(|link| run_world(&mut world, &link, n, options));
    let mut quads = Vec::with_capacity(n);
    let mut stats = LinkStats::default();
    let mut first_error = world_result.as_ref().err().cloned();
    if let Ok(s) = &world_result {
        stats.decode_errors += s.decode_errors;
        stats.latencies_ms.extend(&s.latencies_ms);
    }
    for h in handles {
        match h.join() {
            Ok(Ok((q, s))) => {
                stats.decode_errors += s.decode_errors;
                stats.latencies_ms.extend(s.latencies_ms);
                quads.push(q);
            }
            Ok(Err(e)) => {
                first_error.get_or_insert(e);
            }
            Err(_) => {
                first_error.get_or_insert(TeamError::Transport {
                    agent: "a quadrotor agent".into(),
                    failure: TransportFailure::Panicked,
                });
            }
        }
    }
    if let Some(e) = first_error {
        return Err(e);
    }
    let messages = (stats.latencies_ms.len(), 0, stats.decode_errors);
    Ok((crate::team::finish(spec.scenario, world, quads, initial, messages), stats))
}
