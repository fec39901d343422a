//! The VMC protocol (<https://protocol.vmc.info/english>): OSC over UDP, what a "Performer"
//! (Virtual Motion Capture, Waidayo …) sends a "Marionette" (EVMC4U, VMC4UE, VSeeFace's VMC
//! receiver), default port 39539.
//!
//! Per face frame: `/VMC/Ext/Blend/Val (s name, f value)` for every one of the 52 ARKit
//! blendshapes under its "Perfect Sync" name (the VRM BlendShapeClip names of the Perfect
//! Sync convention: the ARKit name with its first letter upper-cased, `jawOpen` →
//! `JawOpen`; `TongueOut`, which BEAT lacks, is sent as 0; values clamped to [0, 1]), then
//! `/VMC/Ext/Blend/Apply`.
//! Per body frame: `/VMC/Ext/Root/Pos ("root", p, q)` (the avatar's root: origin, identity;
//! the motion goes on the hips) and `/VMC/Ext/Bone/Pos (s bone, f p.x p.y p.z, f q.x q.y q.z
//! q.w)` for every mapped humanoid bone ([`crate::humanoid`]: Unity coordinates, local
//! position and rotation; the hips carry the root motion in metres, the other bones their
//! BEAT rest offsets). With every frame `/VMC/Ext/OK (i 1)` and `/VMC/Ext/T (f seconds)`.
//!
//! Each frame goes as one OSC bundle (timetag "immediately") per UDP datagram, split into
//! several bundles when it would exceed [`MAX_DATAGRAM`] bytes (the Apply, OK and T then
//! travel in the last). The socket is unconnected (`send_to`) and non-blocking: nobody
//! listening, or a full buffer, is a counted send error, never a stall.

use std::net::{SocketAddr, UdpSocket};

use rosc::{OscBundle, OscMessage, OscPacket, OscTime, OscType};

use crate::frame::{clamp_weight, BodyFrame, FaceFrame, LiveError, LiveInfo, Sink, SinkStats};
use crate::humanoid::HumanoidMap;

pub const VMC_DEFAULT: &str = "127.0.0.1:39539";

/// Largest datagram sent (bytes). Receivers read into buffers of at least 8 KB (EVMC4U's
/// uOSC: 8192), well under the 64 KB UDP limit.
pub const MAX_DATAGRAM: usize = 8192;

/// The Perfect Sync name of an ARKit blendshape name: its first letter upper-cased.
pub fn perfect_sync_name(arkit: &str) -> String {
    let mut c = arkit.chars();
    match c.next() {
        Some(f) => f.to_uppercase().chain(c).collect(),
        None => String::new(),
    }
}

/// Streams frames to a VMC marionette.
pub struct VmcSink {
    name: String,
    addr: SocketAddr,
    socket: Option<UdpSocket>,
    state: Option<State>,
    stats: SinkStats,
}

struct State {
    info: LiveInfo,
    map: HumanoidMap,
    /// The 52 Perfect Sync names and, for each, the index of its weight in the face frames.
    blend: Vec<(String, Option<usize>)>,
}

impl VmcSink {
    /// A sink sending to `addr` (nothing happens before [`Sink::start`]).
    pub fn new(addr: SocketAddr) -> VmcSink {
        VmcSink { name: format!("vmc {addr}"), addr, socket: None, state: None, stats: SinkStats::default() }
    }

    /// The messages of one face frame, in sending order.
    pub fn face_messages(&self, f: &FaceFrame) -> Result<Vec<OscMessage>, LiveError> {
        let st = self.state()?;
        if f.weights.len() != st.info.face_names.len() {
            return Err(self.frame_error(f.index, format!("{} face weights, expected {}", f.weights.len(), st.info.face_names.len())));
        }
        let mut out: Vec<OscMessage> = st
            .blend
            .iter()
            .map(|(name, k)| {
                msg(
                    "/VMC/Ext/Blend/Val",
                    vec![OscType::String(name.clone()), OscType::Float(k.map_or(0.0, |k| clamp_weight(f.weights[k])))],
                )
            })
            .collect();
        out.push(msg("/VMC/Ext/Blend/Apply", vec![]));
        out.extend(frame_trailer(f.time_s));
        Ok(out)
    }

    /// The messages of one body frame, in sending order.
    pub fn body_messages(&self, b: &BodyFrame) -> Result<Vec<OscMessage>, LiveError> {
        let st = self.state()?;
        let n = st.info.skeleton.num_joints();
        if b.rotations.len() != n {
            return Err(self.frame_error(b.index, format!("{} joint rotations, expected {n}", b.rotations.len())));
        }
        if !b.root.iter().all(|v| v.is_finite()) {
            return Err(self.frame_error(b.index, format!("root position {:?} is not finite", b.root)));
        }
        let (gpos, grot) = st.info.skeleton.fk_with_rotations(b.root, &b.rotations);
        let pose = st.map.pose(&gpos, &grot);
        let f = |v: f64| OscType::Float(v as f32);
        let mut out = Vec::with_capacity(st.map.bones().len() + 3);
        out.push(msg("/VMC/Ext/Root/Pos", vec![OscType::String("root".into()), f(0.0), f(0.0), f(0.0), f(0.0), f(0.0), f(0.0), f(1.0)]));
        for (k, bone) in st.map.bones().iter().enumerate() {
            let p = if k == 0 { pose.hips_position } else { bone.rest_position };
            let q = pose.rotations[k];
            out.push(msg(
                "/VMC/Ext/Bone/Pos",
                vec![OscType::String(bone.name.into()), f(p[0]), f(p[1]), f(p[2]), f(q[1]), f(q[2]), f(q[3]), f(q[0])],
            ));
        }
        out.extend(frame_trailer(b.time_s));
        Ok(out)
    }

    fn state(&self) -> Result<&State, LiveError> {
        self.state.as_ref().ok_or_else(|| LiveError::NotStarted { sink: self.name.clone() })
    }

    fn frame_error(&self, index: usize, why: String) -> LiveError {
        LiveError::Frame { sink: self.name.clone(), index, why }
    }

    fn send(&mut self, msgs: Vec<OscMessage>) -> Result<(), LiveError> {
        let datagrams = bundle_datagrams(msgs, MAX_DATAGRAM).map_err(|source| LiveError::Encode { sink: self.name.clone(), source })?;
        let socket = self.socket.as_ref().ok_or_else(|| LiveError::NotStarted { sink: self.name.clone() })?;
        for d in datagrams {
            match socket.send_to(&d, self.addr) {
                Ok(_) => self.stats.sent += 1,
                Err(e) => self.stats.send_failed(e),
            }
        }
        self.stats.frames += 1;
        Ok(())
    }
}

fn msg(addr: &str, args: Vec<OscType>) -> OscMessage {
    OscMessage { addr: addr.to_string(), args }
}

fn frame_trailer(time_s: f64) -> [OscMessage; 2] {
    [msg("/VMC/Ext/OK", vec![OscType::Int(1)]), msg("/VMC/Ext/T", vec![OscType::Float(time_s as f32)])]
}

/// Encodes `msgs` as OSC bundles ("immediately"), as many messages per bundle as fit in
/// `max` bytes, order kept. A single message larger than `max` still goes, alone.
pub fn bundle_datagrams(msgs: Vec<OscMessage>, max: usize) -> Result<Vec<Vec<u8>>, rosc::OscError> {
    // A bundle is "#bundle\0" + an 8-byte timetag + (i32 size + element) per element.
    const HEADER: usize = 16;
    let encode = |content: Vec<OscPacket>| rosc::encoder::encode(&OscPacket::Bundle(OscBundle { timetag: OscTime::from((0, 1)), content }));
    let mut out = Vec::new();
    let mut group: Vec<OscPacket> = Vec::new();
    let mut size = HEADER;
    for m in msgs {
        let p = OscPacket::Message(m);
        let len = 4 + rosc::encoder::encode(&p)?.len();
        if !group.is_empty() && size + len > max {
            out.push(encode(std::mem::take(&mut group))?);
            size = HEADER;
        }
        size += len;
        group.push(p);
    }
    if !group.is_empty() {
        out.push(encode(group)?);
    }
    Ok(out)
}

/// An unbound UDP socket of `addr`'s family, non-blocking.
pub(crate) fn udp_socket_for(sink: &str, addr: SocketAddr) -> Result<UdpSocket, LiveError> {
    let local = if addr.is_ipv4() { "0.0.0.0:0" } else { "[::]:0" };
    let bind_err = |source| LiveError::Bind { sink: sink.to_string(), addr: local.to_string(), source };
    let s = UdpSocket::bind(local).map_err(bind_err)?;
    s.set_nonblocking(true).map_err(bind_err)?;
    Ok(s)
}

impl Sink for VmcSink {
    fn name(&self) -> &str {
        &self.name
    }

    fn start(&mut self, info: &LiveInfo) -> Result<(), LiveError> {
        info.validate(&self.name)?;
        let map = HumanoidMap::new(&info.skeleton).map_err(|source| LiveError::Humanoid { sink: self.name.clone(), source })?;
        let mut names: Vec<String> = info.face_names.clone();
        if !names.iter().any(|n| n.eq_ignore_ascii_case("tongueOut")) {
            names.push("tongueOut".into());
        }
        let blend = names.iter().map(|n| (perfect_sync_name(n), info.face_names.iter().position(|m| m == n))).collect();
        self.socket = Some(udp_socket_for(&self.name, self.addr)?);
        self.state = Some(State { info: info.clone(), map, blend });
        Ok(())
    }

    fn face(&mut self, f: &FaceFrame) -> Result<(), LiveError> {
        let msgs = self.face_messages(f)?;
        self.send(msgs)
    }

    fn body(&mut self, b: &BodyFrame) -> Result<(), LiveError> {
        let msgs = self.body_messages(b)?;
        self.send(msgs)
    }

    fn finish(&mut self) -> Result<(), LiveError> {
        self.socket = None;
        Ok(())
    }

    fn stats(&self) -> SinkStats {
        self.stats.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use unigesture_motion::rotation::{axis_rotation, IDENTITY};

    fn started() -> VmcSink {
        // Nobody listens on this port: sends are counted, never errors.
        let mut s = VmcSink::new("127.0.0.1:9".parse().unwrap());
        s.start(&LiveInfo::beat(30.0)).unwrap();
        s
    }

    fn decode(d: &[u8]) -> Vec<OscMessage> {
        match rosc::decoder::decode_udp(d).unwrap().1 {
            OscPacket::Bundle(b) => b
                .content
                .into_iter()
                .map(|p| match p {
                    OscPacket::Message(m) => m,
                    OscPacket::Bundle(_) => panic!("nested bundle"),
                })
                .collect(),
            OscPacket::Message(_) => panic!("expected a bundle"),
        }
    }

    #[test]
    fn perfect_sync_names() {
        assert_eq!(perfect_sync_name("jawOpen"), "JawOpen");
        assert_eq!(perfect_sync_name("eyeLookInLeft"), "EyeLookInLeft");
        let s = started();
        let st = s.state.as_ref().unwrap();
        assert_eq!(st.blend.len(), 52);
        assert_eq!(st.blend[51], ("TongueOut".to_string(), None));
        assert_eq!(st.blend[24], ("JawOpen".to_string(), Some(24)));
    }

    #[test]
    fn face_frame_layout() {
        let s = started();
        let weights: Vec<f32> = (0..51).map(|k| k as f32 / 50.0).collect();
        let m = s.face_messages(&FaceFrame { index: 3, time_s: 0.1, weights }).unwrap();
        assert_eq!(m.len(), 52 + 3);
        assert_eq!(m[24].addr, "/VMC/Ext/Blend/Val");
        assert_eq!(m[24].args, vec![OscType::String("JawOpen".into()), OscType::Float(24.0 / 50.0)]);
        assert_eq!(m[51].args, vec![OscType::String("TongueOut".into()), OscType::Float(0.0)]);
        assert_eq!((m[52].addr.as_str(), m[52].args.len()), ("/VMC/Ext/Blend/Apply", 0));
        assert_eq!(m[53].args, vec![OscType::Int(1)]);
        assert_eq!((m[54].addr.as_str(), &m[54].args), ("/VMC/Ext/T", &vec![OscType::Float(0.1)]));
        let d = bundle_datagrams(m.clone(), MAX_DATAGRAM).unwrap();
        assert_eq!(d.len(), 1);
        assert_eq!(decode(&d[0]), m);
        assert!(s.face_messages(&FaceFrame { index: 3, time_s: 0.1, weights: vec![0.0; 50] }).is_err());
    }

    #[test]
    fn body_frame_layout() {
        let s = started();
        let mut rotations = vec![IDENTITY; 75];
        rotations[11] = axis_rotation(1, 0.5); // RightForeArm
        let m = s.body_messages(&BodyFrame { index: 0, time_s: 0.0, root: [10.0, 90.0, 5.0], rotations }).unwrap();
        assert_eq!(m.len(), 1 + 52 + 2);
        assert_eq!(m[0].addr, "/VMC/Ext/Root/Pos");
        assert_eq!(m[1].args[..4], [OscType::String("Hips".into()), OscType::Float(-0.1), OscType::Float(0.9), OscType::Float(0.05)]);
        let fore = m.iter().find(|m| m.args[0] == OscType::String("RightLowerArm".into())).unwrap();
        let (s2, c2) = (0.25f64.sin() as f32, 0.25f64.cos() as f32);
        assert_eq!(fore.args[4..], [OscType::Float(0.0), OscType::Float(-s2), OscType::Float(0.0), OscType::Float(c2)]);
        let d = bundle_datagrams(m.clone(), MAX_DATAGRAM).unwrap();
        assert_eq!(d.len(), 1, "a body frame fits one datagram");
        assert!(d[0].len() <= MAX_DATAGRAM);
    }

    #[test]
    fn large_frames_split_in_order() {
        let msgs: Vec<OscMessage> =
            (0..200).map(|k| msg("/VMC/Ext/Blend/Val", vec![OscType::String(format!("Shape{k}")), OscType::Float(k as f32)])).collect();
        let d = bundle_datagrams(msgs.clone(), 1024).unwrap();
        assert!(d.len() > 1);
        assert!(d.iter().all(|x| x.len() <= 1024));
        let back: Vec<OscMessage> = d.iter().flat_map(|x| decode(x)).collect();
        assert_eq!(back, msgs);
    }

    #[test]
    fn frames_before_start_are_an_error() {
        let mut s = VmcSink::new("127.0.0.1:9".parse().unwrap());
        let e = s.face(&FaceFrame { index: 0, time_s: 0.0, weights: vec![] }).unwrap_err().to_string();
        assert!(e.contains("vmc 127.0.0.1:9"), "{e}");
    }
}
