//! What the streaming generator hands every sink: the stream's description once
//! ([`LiveInfo`]), then face and body frames as they are generated, separately (the face has a
//! much lower latency than the body, so the two never wait for each other), and the
//! [`Sink`] trait every protocol implements.
//!
//! Error policy, the same for every sink: a sink that cannot start (an address that does not
//! parse, a port already taken) or is given a malformed frame returns a [`LiveError`] and the
//! run stops with it; a send that fails at run time (nobody listening, a full socket buffer)
//! is counted in [`SinkStats`] and never returned, so a receiver that is not there never
//! stops a run.

use std::net::{SocketAddr, ToSocketAddrs};

use unigesture_motion::{Mat3, Skeleton};

/// What every sink is told once, before frames.
#[derive(Debug, Clone)]
pub struct LiveInfo {
    pub fps: f64,
    /// The BEAT skeleton (75 joints), BVH units (centimetres).
    pub skeleton: Skeleton,
    /// The face weights' names: the 51 ARKit names in [`unigesture_face::ARKIT_51`] order.
    pub face_names: Vec<String>,
}

impl LiveInfo {
    /// The stream unigesture generates: the BEAT skeleton and BEAT's 51 ARKit names at `fps`.
    pub fn beat(fps: f64) -> LiveInfo {
        LiveInfo {
            fps,
            skeleton: unigesture_motion::beat_skeleton(),
            face_names: unigesture_face::ARKIT_51.iter().map(|s| s.to_string()).collect(),
        }
    }

    /// Checks what every sink relies on: a positive finite frame rate, at least one joint
    /// with a root, and no empty face names.
    pub fn validate(&self, sink: &str) -> Result<(), LiveError> {
        let bad = |why: String| Err(LiveError::Info { sink: sink.to_string(), why });
        if !(self.fps > 0.0) || !self.fps.is_finite() {
            return bad(format!("frame rate must be positive and finite, got {}", self.fps));
        }
        if self.skeleton.num_joints() == 0 || self.skeleton.parents[0].is_some() {
            return bad("the skeleton has no root joint".into());
        }
        if self.face_names.iter().any(|n| n.is_empty()) {
            return bad("a face weight has an empty name".into());
        }
        Ok(())
    }
}

/// One frame of face weights.
#[derive(Debug, Clone, PartialEq)]
pub struct FaceFrame {
    /// Frame number at [`LiveInfo::fps`].
    pub index: usize,
    pub time_s: f64,
    /// One per [`LiveInfo::face_names`], in [0, 1].
    pub weights: Vec<f32>,
}

/// One frame of body motion.
#[derive(Debug, Clone, PartialEq)]
pub struct BodyFrame {
    /// Frame number at [`LiveInfo::fps`].
    pub index: usize,
    pub time_s: f64,
    /// Root joint position, BVH units, absolute.
    pub root: [f64; 3],
    /// Local rotation of every skeleton joint.
    pub rotations: Vec<Mat3>,
}

/// Counts a sink keeps over a run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SinkStats {
    /// Datagrams (UDP sinks) or messages (WebSocket, summed over clients) handed to the OS.
    pub sent: u64,
    /// Face and body frames accepted by the sink.
    pub frames: u64,
    /// Messages dropped because a receiver was too slow (WebSocket queues).
    pub dropped: u64,
    /// Sends the OS refused (nobody listening, a full buffer); the run goes on.
    pub send_errors: u64,
    pub last_error: Option<String>,
}

impl SinkStats {
    /// Counts one failed send and keeps its text.
    pub fn send_failed(&mut self, err: impl std::fmt::Display) {
        self.send_errors += 1;
        self.last_error = Some(err.to_string());
    }
}

impl std::fmt::Display for SinkStats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} frames, {} sent, {} dropped, {} send errors", self.frames, self.sent, self.dropped, self.send_errors)?;
        if let Some(e) = &self.last_error {
            write!(f, " (last: {e})")?;
        }
        Ok(())
    }
}

/// What the CLI and the sinks can fail with. Every variant names the sink (its
/// [`Sink::name`], e.g. `vmc 127.0.0.1:39539`) or the address.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    #[error("{sink}: cannot use address '{addr}': {why}")]
    Address { sink: String, addr: String, why: String },
    /// The address does not resolve.
    #[error("{sink}: cannot use address '{addr}': {source}")]
    Resolve { sink: String, addr: String, source: std::io::Error },
    #[error("{sink}: cannot bind {addr}: {source}")]
    Bind { sink: String, addr: String, source: std::io::Error },
    #[error("{sink}: {why}")]
    Info { sink: String, why: String },
    /// The take's skeleton does not map onto the humanoid rig.
    #[error("{sink}: {source}")]
    Humanoid { sink: String, source: crate::humanoid::HumanoidError },
    #[error("{sink}: frame {index}: {why}")]
    Frame { sink: String, index: usize, why: String },
    #[error("{sink}: a frame was sent before start()")]
    NotStarted { sink: String },
    #[error("{sink}: OSC encoding: {source}")]
    Encode { sink: String, source: rosc::OscError },
    #[error("unknown sink '{0}' (expected vmc[=ADDR], livelink[=ADDR] or ws[=ADDR])")]
    UnknownSink(String),
}

/// One protocol that live frames are sent over.
pub trait Sink: Send {
    /// The protocol and address, e.g. `vmc 127.0.0.1:39539`.
    fn name(&self) -> &str;
    /// Called once before frames; fails on what the run cannot go on without (a bind error).
    fn start(&mut self, info: &LiveInfo) -> Result<(), LiveError>;
    /// Transient send errors are counted in [`Sink::stats`], not returned.
    fn face(&mut self, f: &FaceFrame) -> Result<(), LiveError>;
    /// Transient send errors are counted in [`Sink::stats`], not returned.
    fn body(&mut self, b: &BodyFrame) -> Result<(), LiveError>;
    fn finish(&mut self) -> Result<(), LiveError>;
    fn stats(&self) -> SinkStats;
}

/// The address `spec` names, for a sink whose default is `default` (`"127.0.0.1:39539"`):
/// no spec gives the default; `"PORT"` is that port on the default host; `"HOST"` the default
/// port on that host; `"HOST:PORT"` (names resolved, IPv6 as `[::1]:PORT`) as given.
pub fn resolve_addr(sink: &str, spec: Option<&str>, default: &str) -> Result<SocketAddr, LiveError> {
    let err = |addr: &str, why: String| LiveError::Address { sink: sink.to_string(), addr: addr.to_string(), why };
    let (dhost, dport) = default.rsplit_once(':').ok_or_else(|| err(default, "the default has no port".into()))?;
    let spec = spec.map(str::trim).filter(|s| !s.is_empty());
    let full = match spec {
        None => default.to_string(),
        Some(s) if s.parse::<u16>().is_ok() => format!("{dhost}:{s}"),
        Some(s) if s.parse::<SocketAddr>().is_ok() => s.to_string(),
        Some(s) if s.parse::<std::net::Ipv6Addr>().is_ok() => format!("[{s}]:{dport}"),
        Some(s) if !s.contains(':') => format!("{s}:{dport}"),
        Some(s) => s.to_string(),
    };
    let mut addrs = full.to_socket_addrs().map_err(|source| LiveError::Resolve { sink: sink.to_string(), addr: full.clone(), source })?;
    addrs.next().ok_or_else(|| err(&full, "the name resolves to no address".into()))
}

/// For a server bound at `addr`: the warning to print at start when other machines can reach it
/// (any address but loopback), `None` on loopback.
pub fn exposure_warning(sink: &str, addr: SocketAddr) -> Option<String> {
    (!addr.ip().is_loopback())
        .then(|| format!("{sink} server on {addr} is not on loopback: other machines on the network can connect and receive the stream"))
}

/// A face weight as sent: clamped to [0, 1] (solvers and generators overshoot slightly),
/// NaN as 0, so no receiver sees a weight it does not accept.
pub fn clamp_weight(w: f32) -> f32 {
    if w.is_nan() {
        0.0
    } else {
        w.clamp(0.0, 1.0)
    }
}

/// Rounds to 4 decimals (the WebSocket messages' precision).
pub(crate) fn round4(x: f64) -> f64 {
    (x * 1e4).round() / 1e4
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn servers_off_loopback_are_named_at_start() {
        for a in ["127.0.0.1:39540", "[::1]:39540", "127.3.2.1:1"] {
            assert_eq!(exposure_warning("ws", a.parse().unwrap()), None, "{a}");
        }
        for a in ["0.0.0.0:39540", "192.168.1.5:80", "[::]:39540"] {
            let w = exposure_warning("ws", a.parse().unwrap()).unwrap();
            assert!(w.contains(a) && w.contains("not on loopback"), "{w}");
        }
    }

    #[test]
    fn addresses_resolve_with_defaults() {
        let d = "127.0.0.1:39539";
        assert_eq!(resolve_addr("vmc", None, d).unwrap(), "127.0.0.1:39539".parse().unwrap());
        assert_eq!(resolve_addr("vmc", Some("40000"), d).unwrap(), "127.0.0.1:40000".parse().unwrap());
        assert_eq!(resolve_addr("vmc", Some("10.0.0.2"), d).unwrap(), "10.0.0.2:39539".parse().unwrap());
        assert_eq!(resolve_addr("vmc", Some("10.0.0.2:1"), d).unwrap(), "10.0.0.2:1".parse().unwrap());
        assert_eq!(resolve_addr("vmc", Some("::1"), d).unwrap(), "[::1]:39539".parse().unwrap());
        assert_eq!(resolve_addr("vmc", Some("localhost:5"), d).unwrap().port(), 5);
        let e = resolve_addr("vmc", Some("1.2.3.4:notaport"), d).unwrap_err().to_string();
        assert!(e.contains("vmc") && e.contains("1.2.3.4:notaport"), "{e}");
    }

    #[test]
    fn beat_info_is_valid() {
        let info = LiveInfo::beat(30.0);
        info.validate("t").unwrap();
        assert_eq!(info.skeleton.num_joints(), 75);
        assert_eq!(info.face_names.len(), 51);
        assert!(LiveInfo { fps: 0.0, ..info.clone() }.validate("t").is_err());
        assert!(LiveInfo { fps: f64::NAN, ..info }.validate("t").is_err());
    }

    #[test]
    fn weights_are_clamped() {
        assert_eq!([clamp_weight(-0.01), clamp_weight(0.5), clamp_weight(1.02), clamp_weight(f32::NAN)], [0.0, 0.5, 1.0, 0.0]);
    }

    #[test]
    fn stats_line_names_the_last_error() {
        let mut s = SinkStats::default();
        s.send_failed("connection refused");
        assert_eq!(s.send_errors, 1);
        assert!(s.to_string().contains("1 send errors (last: connection refused)"), "{s}");
    }
}
