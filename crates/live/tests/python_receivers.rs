//! The VMC and Live Link sinks against independent Python receivers (python-osc's OSC
//! server, pylivelinkface's decoder): tests/receivers/*.py. Python is `$UNIGESTURE_PYTHON`,
//! else `python3`; `.ci/run` installs the packages in a venv and sets it. Every wait is
//! bounded: the receivers exit after their frames or a timeout, and the test waits for them
//! with timeouts of its own.

mod common;

use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

use serde_json::Value;
use unigesture_live::humanoid::HUMANOID_BONES;
use unigesture_live::{LiveInfo, LiveLinkSink, Sink, VmcSink};

const FRAMES: usize = 30;

fn python() -> String {
    std::env::var("UNIGESTURE_PYTHON").ok().filter(|s| !s.is_empty()).unwrap_or_else(|| "python3".into())
}

/// A running receiver script and the lines it prints.
struct Receiver {
    child: Child,
    lines: mpsc::Receiver<String>,
    port: u16,
}

impl Drop for Receiver {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Receiver {
    /// Starts `script` once `modules` import, waits for its "ready PORT"; `None` (after
    /// `testkit::missing`) when Python or a module is not there.
    fn start(script: &str, modules: &str, frames: usize) -> Option<Receiver> {
        let py = python();
        let probe = Command::new(&py).args(["-c", &format!("import {modules}")]).output();
        match probe {
            Ok(o) if o.status.success() => {}
            Ok(_) => {
                unigesture_testkit::missing(format!(
                    "{modules} not installed for {py} (.ci/run installs it; UNIGESTURE_PYTHON picks the Python)"
                ));
                return None;
            }
            Err(e) => {
                unigesture_testkit::missing(format!(
                    "cannot run {py}: {e} (.ci/run installs python-osc and pylivelinkface; UNIGESTURE_PYTHON picks the Python)"
                ));
                return None;
            }
        }
        let path = format!("{}/tests/receivers/{script}", env!("CARGO_MANIFEST_DIR"));
        let mut child = Command::new(&py)
            .args([path.as_str(), "0", &frames.to_string(), "20"])
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap_or_else(|e| panic!("{py} {path}: {e}"));
        let stdout = child.stdout.take().unwrap();
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        let mut r = Receiver { child, lines, port: 0 };
        let ready = r.lines.recv_timeout(Duration::from_secs(20)).unwrap_or_else(|e| panic!("{script} never printed ready: {e}"));
        r.port = ready
            .strip_prefix("ready ")
            .and_then(|p| p.trim().parse().ok())
            .unwrap_or_else(|| panic!("{script}: unexpected first line {ready:?}"));
        Some(r)
    }

    fn addr(&self) -> SocketAddr {
        format!("127.0.0.1:{}", self.port).parse().unwrap()
    }

    /// The JSON summary the script prints when done.
    fn summary(self) -> Value {
        let line = self.lines.recv_timeout(Duration::from_secs(30)).expect("the receiver printed no summary");
        serde_json::from_str(&line).unwrap_or_else(|e| panic!("summary is not JSON ({e}): {line}"))
    }
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

fn lower_first(s: &str) -> String {
    let mut c = s.chars();
    c.next().map(|f| f.to_lowercase().chain(c).collect()).unwrap_or_default()
}

#[test]
fn vmc_frames_reach_python_osc() {
    let Some(rx) = Receiver::start("vmc_receiver.py", "pythonosc, pylivelinkface", 2 * FRAMES) else { return };
    let info = LiveInfo::beat(common::FPS);
    let mut sink = VmcSink::new(rx.addr());
    sink.start(&info).unwrap();
    let mut expected_bones = Vec::new();
    for i in 0..FRAMES {
        sink.face(&common::face(i, &info)).unwrap();
        let b = common::body(i, &info);
        expected_bones.push(sink.body_messages(&b).unwrap());
        sink.body(&b).unwrap();
        std::thread::sleep(Duration::from_secs_f64(1.0 / common::FPS));
    }
    sink.finish().unwrap();
    let stats = sink.stats();
    let s = rx.summary();
    assert_eq!(s["timed_out"], false, "receiver timed out; sink stats: {stats}");
    assert_eq!(stats.send_errors, 0, "{stats}");
    assert_eq!(s["datagrams"].as_u64().unwrap(), 2 * FRAMES as u64, "one datagram per frame");

    // The 52 Perfect Sync names are the ARKit names of pylivelinkface's FaceBlendShape.
    let mut arkit: Vec<String> = s["arkit_names"].as_array().unwrap().iter().map(|v| v.as_str().unwrap().to_string()).collect();
    assert_eq!(arkit.len(), 52);
    arkit.sort();
    let bone_names: Vec<&str> = HUMANOID_BONES.iter().map(|b| b.bone).collect();

    let (mut face_i, mut body_i) = (0usize, 0usize);
    let mut vals: Vec<(String, f64)> = Vec::new();
    let mut bones: Vec<Vec<Value>> = Vec::new();
    let mut kind = "";
    let mut face_t = Vec::new();
    let mut body_t = Vec::new();
    for m in s["messages"].as_array().unwrap() {
        let m = m.as_array().unwrap();
        let addr = m[0].as_str().unwrap();
        match addr {
            "/VMC/Ext/Blend/Val" => {
                kind = "face";
                vals.push((m[1].as_str().unwrap().to_string(), f(&m[2])));
            }
            "/VMC/Ext/Blend/Apply" => {
                let mut names: Vec<&str> = vals.iter().map(|(n, _)| n.as_str()).collect();
                names.sort();
                assert_eq!(names, arkit, "face frame {face_i}: every Perfect Sync name, once");
                let want = common::face(face_i, &info);
                for (n, v) in &vals {
                    assert!((0.0..=1.0).contains(v), "{n} = {v}");
                    let k = info.face_names.iter().position(|a| *a == lower_first(n));
                    let w = k.map_or(0.0, |k| want.weights[k]);
                    assert_eq!(*v as f32, w, "frame {face_i} {n}");
                }
                vals.clear();
                face_i += 1;
            }
            "/VMC/Ext/Root/Pos" => {
                kind = "body";
                assert_eq!(m[1], "root");
                assert_eq!(m.len(), 9);
            }
            "/VMC/Ext/Bone/Pos" => {
                assert_eq!(m.len(), 9, "{m:?}");
                bones.push(m[1..].to_vec());
            }
            "/VMC/Ext/OK" => assert_eq!(m[1..], [Value::from(1)]),
            "/VMC/Ext/T" => {
                let t = f(&m[1]);
                if kind == "face" {
                    face_t.push(t);
                } else {
                    let names: Vec<&str> = bones.iter().map(|b| b[0].as_str().unwrap()).collect();
                    assert_eq!(names, bone_names, "body frame {body_i}: every mapped bone");
                    let sent = &expected_bones[body_i];
                    for (b, msg) in bones.iter().zip(&sent[1..]) {
                        let v: Vec<f64> = b[1..].iter().map(f).collect();
                        assert!(v.iter().all(|x| x.is_finite()));
                        assert!(v[..3].iter().all(|x| x.abs() < 5.0), "positions in metres: {b:?}");
                        let n = (v[3] * v[3] + v[4] * v[4] + v[5] * v[5] + v[6] * v[6]).sqrt();
                        assert!((n - 1.0).abs() < 1e-5, "unit quaternion: {b:?}");
                        for (k, a) in msg.args[1..].iter().enumerate() {
                            assert_eq!(rosc::OscType::Float(v[k] as f32), *a, "body frame {body_i} {}", b[0]);
                        }
                    }
                    // The hips carry the root, mirrored in X, in metres.
                    let root = common::body(body_i, &info).root;
                    let hips: Vec<f32> = bones[0][1..4].iter().map(|x| f(x) as f32).collect();
                    assert_eq!(hips, [(-root[0] / 100.0) as f32, (root[1] / 100.0) as f32, (root[2] / 100.0) as f32]);
                    bones.clear();
                    body_t.push(t);
                    body_i += 1;
                }
            }
            other => panic!("unexpected address {other}"),
        }
    }
    assert_eq!((face_i, body_i), (FRAMES, FRAMES), "one Apply per face frame, one bone set per body frame");
    for ts in [&face_t, &body_t] {
        assert_eq!(ts.len(), FRAMES);
        for w in ts.windows(2) {
            assert!((w[1] - w[0] - 1.0 / common::FPS).abs() < 1e-5, "/VMC/Ext/T steps by 1/fps: {w:?}");
        }
    }
}

#[test]
fn livelink_packets_decode_with_pylivelinkface() {
    let Some(rx) = Receiver::start("livelink_receiver.py", "pylivelinkface", FRAMES) else { return };
    let info = LiveInfo::beat(common::FPS);
    let subject = "unigesture-test";
    let mut sink = LiveLinkSink::new(rx.addr(), subject);
    sink.start(&info).unwrap();
    let skel = &info.skeleton;
    let head = skel.joint_index("Head").unwrap();
    let angles = |i: usize| [0.02 * i as f64, -0.01 * i as f64, 0.005 * i as f64];
    for i in 0..FRAMES {
        // Face i carries the head of body i−1 (rest for i = 0).
        sink.face(&common::face(i, &info)).unwrap();
        let mut b = common::body(i, &info);
        b.rotations = vec![unigesture_motion::rotation::IDENTITY; skel.num_joints()];
        let [y, p, r] = angles(i);
        b.rotations[head] =
            unigesture_motion::rotation::euler_to_mat(unigesture_motion::EulerOrder::YXZ, [y.to_degrees(), p.to_degrees(), r.to_degrees()]);
        sink.body(&b).unwrap();
        std::thread::sleep(Duration::from_secs_f64(1.0 / common::FPS));
    }
    sink.finish().unwrap();
    let s = rx.summary();
    assert_eq!(s["errors"].as_array().unwrap().len(), 0, "decode errors: {}", s["errors"]);
    assert_eq!(s["timed_out"], false);
    let names: Vec<String> = s["names"].as_array().unwrap().iter().map(|v| v.as_str().unwrap().to_string()).collect();
    assert_eq!(names.len(), 61);
    let packets = s["packets"].as_array().unwrap();
    assert_eq!(packets.len(), FRAMES);
    for (i, p) in packets.iter().enumerate() {
        assert_eq!(p["ok"], true);
        assert_eq!(p["version"], 6);
        assert_eq!(p["name"], subject);
        assert_eq!(p["uuid"].as_str().unwrap().len(), 37);
        assert!(p["uuid"].as_str().unwrap().starts_with('$'));
        assert_eq!(p["frame"].as_u64().unwrap(), i as u64, "frame numbers count up");
        assert_eq!((p["fps"].as_u64(), p["denominator"].as_u64()), (Some(30), Some(1)));
        let v: Vec<f64> = p["values"].as_array().unwrap().iter().map(f).collect();
        assert_eq!(v.len(), 61);
        let want = common::face(i, &info);
        for (k, n) in names[..52].iter().enumerate() {
            let w = info.face_names.iter().position(|a| *a == lower_first(n)).map_or(0.0, |j| want.weights[j]);
            assert_eq!(v[k] as f32, w, "packet {i} {n}");
            assert!((0.0..=1.0).contains(&v[k]));
        }
        let head_want = if i == 0 { [0.0; 3] } else { angles(i - 1) };
        for k in 0..3 {
            assert!((v[52 + k] - head_want[k]).abs() < 1e-5, "packet {i} {}: {} vs {}", names[52 + k], v[52 + k], head_want[k]);
        }
        let at = |n: &str| want.weights[info.face_names.iter().position(|a| a == n).unwrap()] as f64;
        let e = std::f64::consts::PI / 6.0;
        let left = [(at("eyeLookOutLeft") - at("eyeLookInLeft")) * e, (at("eyeLookDownLeft") - at("eyeLookUpLeft")) * e, 0.0];
        let right = [(at("eyeLookInRight") - at("eyeLookOutRight")) * e, (at("eyeLookDownRight") - at("eyeLookUpRight")) * e, 0.0];
        for k in 0..3 {
            assert!((v[55 + k] - left[k]).abs() < 1e-6 && (v[58 + k] - right[k]).abs() < 1e-6, "packet {i} eyes {:?}", &v[55..]);
        }
    }
}
