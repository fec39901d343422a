//! unigesture-live: the live sinks of `unigesture live`, the protocol layer that sends
//! generated frames to engines and avatar tools while they are generated. It knows nothing
//! of the models (no burn): the streaming generator produces [`FaceFrame`]s and
//! [`BodyFrame`]s, and every [`Sink`] turns them into its protocol.
//!
//! - [`frame`]: the stream's description ([`LiveInfo`]), the frames, the [`Sink`] trait,
//!   the counters ([`SinkStats`]) and the errors ([`LiveError`]).
//! - [`humanoid`]: BEAT joints → Unity humanoid bones, rest pose and handedness (VMC).
//! - [`vmc`]: the VMC protocol (OSC over UDP) for VSeeFace, EVMC4U, VMC4UE and friends.
//! - [`livelink`]: the Live Link Face UDP packet the iPhone app sends Unreal.
//! - [`ws`]: a WebSocket server of JSON messages, for the browser viewer.
//! - [`latency`]: per-part latency percentiles of a run.

#![forbid(unsafe_code)]

pub mod frame;
pub mod humanoid;
pub mod latency;
pub mod livelink;
pub mod vmc;
pub mod ws;

pub use frame::{clamp_weight, exposure_warning, resolve_addr, BodyFrame, FaceFrame, LiveError, LiveInfo, Sink, SinkStats};
pub use latency::{LatencyRecorder, LatencySummary, Part};
pub use livelink::{LiveLinkSink, LIVELINK_DEFAULT};
pub use vmc::{VmcSink, VMC_DEFAULT};
pub use ws::{WsSink, WS_DEFAULT};

/// The sink a CLI `--send` value names: `vmc[=ADDR]`, `livelink[=ADDR]` or `ws[=ADDR]`
/// (ADDR as in [`resolve_addr`]); `subject` is the Live Link subject name.
pub fn sink_from_spec(spec: &str, subject: &str) -> Result<Box<dyn Sink>, LiveError> {
    let (kind, addr) = match spec.split_once('=') {
        Some((k, a)) => (k.trim(), Some(a)),
        None => (spec.trim(), None),
    };
    Ok(match kind {
        "vmc" => Box::new(VmcSink::new(resolve_addr("vmc", addr, VMC_DEFAULT)?)),
        "livelink" => Box::new(LiveLinkSink::new(resolve_addr("livelink", addr, LIVELINK_DEFAULT)?, subject)),
        "ws" => Box::new(WsSink::new(resolve_addr("ws", addr, WS_DEFAULT)?)),
        _ => return Err(LiveError::UnknownSink(spec.to_string())),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_name_sinks_and_addresses() {
        assert_eq!(sink_from_spec("vmc", "s").unwrap().name(), "vmc 127.0.0.1:39539");
        assert_eq!(sink_from_spec("livelink=11112", "s").unwrap().name(), "livelink 127.0.0.1:11112");
        assert_eq!(sink_from_spec("ws=0.0.0.0:9000", "s").unwrap().name(), "ws 0.0.0.0:9000");
        let e = sink_from_spec("osc=1", "s").err().unwrap().to_string();
        assert!(e.contains("osc=1"), "{e}");
    }
}
