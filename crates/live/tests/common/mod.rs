//! Synthetic frames shared by the integration tests.

#![allow(dead_code)]

use unigesture_live::{BodyFrame, FaceFrame, LiveInfo};
use unigesture_motion::rotation::{axis_rotation, mat_mul};

pub const FPS: f64 = 30.0;

/// Face weights in [0, 1], different per shape and frame.
pub fn face(i: usize, info: &LiveInfo) -> FaceFrame {
    let weights = (0..info.face_names.len()).map(|k| (0.5 + 0.5 * ((i as f64) * 0.3 + k as f64).sin()) as f32).collect();
    FaceFrame { index: i, time_s: i as f64 / FPS, weights }
}

/// Every joint rotated a little about all three axes, the root walking along X.
pub fn body(i: usize, info: &LiveInfo) -> BodyFrame {
    let t = i as f64;
    let rotations = (0..info.skeleton.num_joints())
        .map(|j| {
            let a = 0.2 * (t * 0.2 + j as f64).sin();
            let b = 0.15 * (t * 0.1 + 2.0 * j as f64).cos();
            let c = 0.1 * (t * 0.3 - j as f64).sin();
            mat_mul(&mat_mul(&axis_rotation(0, a), &axis_rotation(1, b)), &axis_rotation(2, c))
        })
        .collect();
    BodyFrame { index: i, time_s: i as f64 / FPS, root: [t * 0.5, 95.0 + (t * 0.2).sin(), -3.0], rotations }
}

/// A UDP port nobody listens on (bound, read, released).
pub fn free_udp_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}
