//! Live Link Face: the UDP packet Epic's iPhone app sends Unreal's Live Link (default port
//! 11111), one packet per face frame, so a MetaHuman or any ARKit-driven face in Unreal can
//! be driven live.
//!
//! Layout (as PyPI's `pylivelinkface` 0.1 encodes and decodes it, the reference the tests
//! decode with), all big-endian except the first field:
//!
//! | bytes | field |
//! |---|---|
//! | 4 | `u32` LE version = 6 |
//! | 37 | device id: `$` + a 36-character UUID, no length prefix |
//! | 4 | `i32` subject name length, then the name's UTF-8 bytes |
//! | 4 + 4 | `u32` frame number, `f32` sub-frame (0) |
//! | 4 + 4 | `u32` frame rate numerator, `u32` denominator |
//! | 1 | `u8` 61 |
//! | 61 × 4 | `f32`: the 52 ARKit blendshapes in [`LIVE_LINK_61`] order, then head yaw, pitch, roll and each eye's yaw, pitch, roll |
//!
//! The first 41 bytes read the same as Unreal's own framing (an `u8` version, then the device
//! id as a string with a big-endian `i32` length): `06 00 00 00 24` is version 6 followed by
//! the length 0x24 = 36, the `$` being the length's last byte. So the id must be exactly 36
//! characters.
//!
//! Rotations, radians, in the ARKit face-anchor frame (+X the face's left, +Y up, +Z out of
//! the face), which is the BEAT frame (the character faces +Z, its left is +X):
//! - head: the body's humanoid `Head` rotation relative to rest ([`crate::humanoid`]), as
//!   Euler angles yaw (about Y) · pitch (about X) · roll (about Z): positive yaw turns to the
//!   face's left, positive pitch nods down, positive roll tilts towards the face's right.
//!   Zero until the first body frame; afterwards the latest body frame's (face frames run
//!   ahead of the body).
//! - eyes: from the eyeLook* blendshapes, linear up to [`EYE_MAX_RAD`] at weight 1: yaw =
//!   (look towards the face's left − towards its right) (left eye: Out − In; right eye: In −
//!   Out), pitch = (Down − Up), roll 0; the same signs as the head.

use std::net::{SocketAddr, UdpSocket};

use unigesture_motion::rotation::mat_to_euler;
use unigesture_motion::EulerOrder;

use crate::frame::{clamp_weight, BodyFrame, FaceFrame, LiveError, LiveInfo, Sink, SinkStats};
use crate::humanoid::HumanoidMap;
use crate::vmc::{perfect_sync_name, udp_socket_for};

pub const LIVELINK_DEFAULT: &str = "127.0.0.1:11111";

/// The packet's 61 values, in order (pylivelinkface's `FaceBlendShape`, Apple's and Unreal's
/// ARKit blendshape enumeration; not the order of the app's CSV columns, which swaps the
/// Left/Right pairs of Jaw and Mouth).
pub const LIVE_LINK_61: [&str; 61] = [
    "EyeBlinkLeft",
    "EyeLookDownLeft",
    "EyeLookInLeft",
    "EyeLookOutLeft",
    "EyeLookUpLeft",
    "EyeSquintLeft",
    "EyeWideLeft",
    "EyeBlinkRight",
    "EyeLookDownRight",
    "EyeLookInRight",
    "EyeLookOutRight",
    "EyeLookUpRight",
    "EyeSquintRight",
    "EyeWideRight",
    "JawForward",
    "JawLeft",
    "JawRight",
    "JawOpen",
    "MouthClose",
    "MouthFunnel",
    "MouthPucker",
    "MouthLeft",
    "MouthRight",
    "MouthSmileLeft",
    "MouthSmileRight",
    "MouthFrownLeft",
    "MouthFrownRight",
    "MouthDimpleLeft",
    "MouthDimpleRight",
    "MouthStretchLeft",
    "MouthStretchRight",
    "MouthRollLower",
    "MouthRollUpper",
    "MouthShrugLower",
    "MouthShrugUpper",
    "MouthPressLeft",
    "MouthPressRight",
    "MouthLowerDownLeft",
    "MouthLowerDownRight",
    "MouthUpperUpLeft",
    "MouthUpperUpRight",
    "BrowDownLeft",
    "BrowDownRight",
    "BrowInnerUp",
    "BrowOuterUpLeft",
    "BrowOuterUpRight",
    "CheekPuff",
    "CheekSquintLeft",
    "CheekSquintRight",
    "NoseSneerLeft",
    "NoseSneerRight",
    "TongueOut",
    "HeadYaw",
    "HeadPitch",
    "HeadRoll",
    "LeftEyeYaw",
    "LeftEyePitch",
    "LeftEyeRoll",
    "RightEyeYaw",
    "RightEyePitch",
    "RightEyeRoll",
];

/// Index of the first rotation (`HeadYaw`) in [`LIVE_LINK_61`].
pub const ROTATIONS_AT: usize = 52;

pub use unigesture_face::eyes::EYE_MAX_RAD;

/// Streams face frames to Unreal's Live Link as the Live Link Face app does.
pub struct LiveLinkSink {
    name: String,
    addr: SocketAddr,
    subject: String,
    device_id: String,
    socket: Option<UdpSocket>,
    state: Option<State>,
    /// Head yaw, pitch, roll of the latest body frame.
    head: [f32; 3],
    stats: SinkStats,
}

struct State {
    info: LiveInfo,
    map: HumanoidMap,
    head_bone: usize,
    /// For each of the 52 blendshape slots, the index of its weight in the face frames.
    slots: Vec<Option<usize>>,
    eyes: EyeLook,
    rate: (u32, u32),
}

/// Indices (in the face frames) of the eight eyeLook* weights.
struct EyeLook {
    in_l: Option<usize>,
    out_l: Option<usize>,
    up_l: Option<usize>,
    down_l: Option<usize>,
    in_r: Option<usize>,
    out_r: Option<usize>,
    up_r: Option<usize>,
    down_r: Option<usize>,
}

impl LiveLinkSink {
    /// A sink sending to `addr` under the Live Link subject `subject` (e.g. "unigesture").
    pub fn new(addr: SocketAddr, subject: &str) -> LiveLinkSink {
        LiveLinkSink {
            name: format!("livelink {addr}"),
            addr,
            subject: subject.to_string(),
            device_id: device_id(subject),
            socket: None,
            state: None,
            head: [0.0; 3],
            stats: SinkStats::default(),
        }
    }

    /// The 61 values of a face frame (blendshapes, then the latest head and the eyes).
    pub fn values(&self, f: &FaceFrame) -> Result<[f32; 61], LiveError> {
        let st = self.state.as_ref().ok_or_else(|| LiveError::NotStarted { sink: self.name.clone() })?;
        if f.weights.len() != st.info.face_names.len() {
            let why = format!("{} face weights, expected {}", f.weights.len(), st.info.face_names.len());
            return Err(LiveError::Frame { sink: self.name.clone(), index: f.index, why });
        }
        let mut v = [0f32; 61];
        for (slot, k) in st.slots.iter().enumerate() {
            v[slot] = k.map_or(0.0, |k| clamp_weight(f.weights[k]));
        }
        v[ROTATIONS_AT..ROTATIONS_AT + 3].copy_from_slice(&self.head);
        let w = |k: Option<usize>| k.map_or(0.0, |k| clamp_weight(f.weights[k]) as f64);
        let e = &st.eyes;
        let eye = |yaw: f64, pitch: f64| [(yaw * EYE_MAX_RAD) as f32, (pitch * EYE_MAX_RAD) as f32, 0.0];
        v[ROTATIONS_AT + 3..ROTATIONS_AT + 6].copy_from_slice(&eye(w(e.out_l) - w(e.in_l), w(e.down_l) - w(e.up_l)));
        v[ROTATIONS_AT + 6..ROTATIONS_AT + 9].copy_from_slice(&eye(w(e.in_r) - w(e.out_r), w(e.down_r) - w(e.up_r)));
        Ok(v)
    }

    /// The packet for frame `index` with `values`.
    pub fn packet(&self, index: usize, values: &[f32; 61]) -> Vec<u8> {
        let rate = self.state.as_ref().map_or((30, 1), |s| s.rate);
        let mut p = Vec::with_capacity(4 + 37 + 4 + self.subject.len() + 17 + 61 * 4);
        p.extend_from_slice(&6u32.to_le_bytes());
        p.push(b'$');
        p.extend_from_slice(self.device_id.as_bytes());
        p.extend_from_slice(&(self.subject.len() as i32).to_be_bytes());
        p.extend_from_slice(self.subject.as_bytes());
        p.extend_from_slice(&(index as u32).to_be_bytes());
        p.extend_from_slice(&0f32.to_be_bytes());
        p.extend_from_slice(&rate.0.to_be_bytes());
        p.extend_from_slice(&rate.1.to_be_bytes());
        p.push(61);
        for x in values {
            p.extend_from_slice(&x.to_be_bytes());
        }
        p
    }
}

/// A UUID-formatted id (36 characters) that stays the same for a subject name, so Unreal
/// sees one device across runs (FNV-1a, 128 bits from two seeds).
fn device_id(subject: &str) -> String {
    let fnv = |seed: u64| subject.bytes().fold(seed, |h, b| (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3));
    let (a, b) = (fnv(0xcbf2_9ce4_8422_2325), fnv(0x84222325_cbf29ce4));
    format!("{:08x}-{:04x}-{:04x}-{:04x}-{:012x}", a >> 32, (a >> 16) & 0xffff, a & 0xffff, b >> 48, b & 0xffff_ffff_ffff)
}

/// Live Link's frame rate as a fraction: integers as `n/1`, others to a thousandth.
fn frame_rate(fps: f64) -> (u32, u32) {
    if (fps - fps.round()).abs() < 1e-6 {
        (fps.round() as u32, 1)
    } else {
        ((fps * 1000.0).round() as u32, 1000)
    }
}

impl Sink for LiveLinkSink {
    fn name(&self) -> &str {
        &self.name
    }

    fn start(&mut self, info: &LiveInfo) -> Result<(), LiveError> {
        info.validate(&self.name)?;
        let info_err = |why: String| LiveError::Info { sink: self.name.clone(), why };
        if self.subject.is_empty() || self.subject.len() > 255 {
            return Err(info_err(format!("subject name must be 1 to 255 bytes, got {}", self.subject.len())));
        }
        let map = HumanoidMap::new(&info.skeleton).map_err(|source| LiveError::Humanoid { sink: self.name.clone(), source })?;
        let head_bone = map.bone_index("Head").expect("the humanoid table has a Head");
        let find = |ll: &str| info.face_names.iter().position(|n| perfect_sync_name(n) == ll);
        let slots = LIVE_LINK_61[..ROTATIONS_AT].iter().map(|n| find(n)).collect();
        let eyes = EyeLook {
            in_l: find("EyeLookInLeft"),
            out_l: find("EyeLookOutLeft"),
            up_l: find("EyeLookUpLeft"),
            down_l: find("EyeLookDownLeft"),
            in_r: find("EyeLookInRight"),
            out_r: find("EyeLookOutRight"),
            up_r: find("EyeLookUpRight"),
            down_r: find("EyeLookDownRight"),
        };
        self.socket = Some(udp_socket_for(&self.name, self.addr)?);
        self.state = Some(State { info: info.clone(), map, head_bone, slots, eyes, rate: frame_rate(info.fps) });
        self.head = [0.0; 3];
        Ok(())
    }

    fn face(&mut self, f: &FaceFrame) -> Result<(), LiveError> {
        let values = self.values(f)?;
        let packet = self.packet(f.index, &values);
        let socket = self.socket.as_ref().ok_or_else(|| LiveError::NotStarted { sink: self.name.clone() })?;
        match socket.send_to(&packet, self.addr) {
            Ok(_) => self.stats.sent += 1,
            Err(e) => self.stats.send_failed(e),
        }
        self.stats.frames += 1;
        Ok(())
    }

    /// Keeps the head rotation for the next face frames; sends nothing.
    fn body(&mut self, b: &BodyFrame) -> Result<(), LiveError> {
        let st = self.state.as_ref().ok_or_else(|| LiveError::NotStarted { sink: self.name.clone() })?;
        let n = st.info.skeleton.num_joints();
        if b.rotations.len() != n {
            let why = format!("{} joint rotations, expected {n}", b.rotations.len());
            return Err(LiveError::Frame { sink: self.name.clone(), index: b.index, why });
        }
        let (_, grot) = st.info.skeleton.fk_with_rotations(b.root, &b.rotations);
        let head = st.map.global_bvh(st.head_bone, &grot);
        // EulerOrder::YXZ: R = R_Y(yaw) · R_X(pitch) · R_Z(roll), angles in that order.
        let [yaw, pitch, roll] = mat_to_euler(EulerOrder::YXZ, &head);
        self.head = [yaw.to_radians() as f32, pitch.to_radians() as f32, roll.to_radians() as f32];
        self.stats.frames += 1;
        Ok(())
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
    use unigesture_motion::rotation::{axis_rotation, mat_mul, IDENTITY};

    fn started(subject: &str) -> LiveLinkSink {
        let mut s = LiveLinkSink::new("127.0.0.1:9".parse().unwrap(), subject);
        s.start(&LiveInfo::beat(30.0)).unwrap();
        s
    }

    fn be_f32(p: &[u8], at: usize) -> f32 {
        f32::from_be_bytes(p[at..at + 4].try_into().unwrap())
    }

    #[test]
    fn packet_layout_byte_by_byte() {
        let s = started("abc");
        let mut values = [0f32; 61];
        values[17] = 0.5; // JawOpen
        values[60] = -0.25;
        let p = s.packet(7, &values);
        assert_eq!(&p[0..4], &[6, 0, 0, 0]);
        assert_eq!(p[4], b'$');
        let id = std::str::from_utf8(&p[5..41]).unwrap();
        assert_eq!(id.len(), 36);
        assert_eq!(id.matches('-').count(), 4);
        assert_eq!(&p[41..45], &[0, 0, 0, 3]);
        assert_eq!(&p[45..48], b"abc");
        assert_eq!(&p[48..52], &[0, 0, 0, 7], "frame number");
        assert_eq!(&p[52..56], &[0, 0, 0, 0], "sub-frame");
        assert_eq!(&p[56..60], &[0, 0, 0, 30], "fps");
        assert_eq!(&p[60..64], &[0, 0, 0, 1], "denominator");
        assert_eq!(p[64], 61);
        assert_eq!(p.len(), 65 + 61 * 4);
        assert_eq!(be_f32(&p, 65 + 17 * 4), 0.5);
        assert_eq!(be_f32(&p, 65 + 60 * 4), -0.25);
        assert_eq!(device_id("abc"), id, "the id is stable");
        assert_ne!(device_id("abd"), id);
    }

    #[test]
    fn blendshapes_land_in_live_link_order() {
        let s = started("unigesture");
        let names = unigesture_face::ARKIT_51;
        let weights: Vec<f32> = (0..51).map(|k| (k + 1) as f32 / 100.0).collect();
        let v = s.values(&FaceFrame { index: 0, time_s: 0.0, weights: weights.clone() }).unwrap();
        for (slot, ll) in LIVE_LINK_61[..52].iter().enumerate() {
            let want = names.iter().position(|n| perfect_sync_name(n) == *ll).map_or(0.0, |k| weights[k]);
            assert_eq!(v[slot], want, "{ll}");
        }
        assert_eq!(v[51], 0.0, "TongueOut");
        assert_eq!(v[15], weights[names.iter().position(|n| *n == "jawLeft").unwrap()]);
        assert_eq!(v[52..55], [0.0; 3], "no body frame yet: head at rest");
    }

    #[test]
    fn eyes_follow_eye_look_weights() {
        let s = started("unigesture");
        let at = |n: &str| unigesture_face::ARKIT_51.iter().position(|m| *m == n).unwrap();
        let mut w = vec![0f32; 51];
        w[at("eyeLookOutLeft")] = 1.0; // left eye to the face's left
        w[at("eyeLookInRight")] = 1.0; // right eye to the face's left too
        w[at("eyeLookUpLeft")] = 0.5;
        w[at("eyeLookDownRight")] = 0.5;
        let v = s.values(&FaceFrame { index: 0, time_s: 0.0, weights: w }).unwrap();
        let e = EYE_MAX_RAD as f32;
        assert_eq!(v[55..58], [e, -0.5 * e, 0.0]);
        assert_eq!(v[58..61], [e, 0.5 * e, 0.0]);
    }

    #[test]
    fn head_rotation_from_the_body() {
        let mut s = started("unigesture");
        let skel = unigesture_motion::beat_skeleton();
        let mut rotations = vec![IDENTITY; skel.num_joints()];
        // Head turned 0.3 rad to the character's left (about +Y) then nodded 0.2 down (+X),
        // spread over Neck and Head (the head's rotation relative to rest is global).
        rotations[skel.joint_index("Neck").unwrap()] = axis_rotation(1, 0.3);
        rotations[skel.joint_index("Head").unwrap()] = mat_mul(&axis_rotation(0, 0.2), &axis_rotation(2, 0.1));
        s.body(&BodyFrame { index: 0, time_s: 0.0, root: [0.0, 90.0, 0.0], rotations }).unwrap();
        let v = s.values(&FaceFrame { index: 1, time_s: 0.0, weights: vec![0.0; 51] }).unwrap();
        for (k, want) in [0.3f32, 0.2, 0.1].into_iter().enumerate() {
            assert!((v[52 + k] - want).abs() < 1e-6, "{:?}", &v[52..55]);
        }
    }

    /// The same names as the face crate's Live Link CSV columns, in the packet's own order.
    #[test]
    fn names_agree_with_the_csv_tables() {
        assert_eq!(LIVE_LINK_61[ROTATIONS_AT..], unigesture_face::LIVE_LINK_ROTATIONS);
        let mut a = LIVE_LINK_61[..ROTATIONS_AT].to_vec();
        let mut b = unigesture_face::LIVE_LINK_52.to_vec();
        a.sort();
        b.sort();
        assert_eq!(a, b);
        for n in unigesture_face::ARKIT_51 {
            assert!(LIVE_LINK_61.contains(&perfect_sync_name(n).as_str()), "{n}");
        }
    }

    #[test]
    fn frame_rates() {
        assert_eq!(frame_rate(30.0), (30, 1));
        assert_eq!(frame_rate(60.0), (60, 1));
        assert_eq!(frame_rate(29.97), (29970, 1000));
    }
}
