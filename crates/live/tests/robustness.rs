//! What must never stop a run (nobody listening, a client that does not read or goes away)
//! and what must (a port already taken), plus the WebSocket messages' shapes seen by a real
//! client. Loopback only; every blocking read has a timeout.

mod common;

use std::net::{SocketAddr, TcpStream};
use std::time::{Duration, Instant};

use serde_json::Value;
use tungstenite::{Message, WebSocket};
use unigesture_live::{LiveInfo, LiveLinkSink, Sink, VmcSink, WsSink};

fn connect(addr: SocketAddr) -> WebSocket<TcpStream> {
    let stream = TcpStream::connect_timeout(&addr, Duration::from_secs(5)).unwrap();
    stream.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    stream.set_write_timeout(Some(Duration::from_secs(5))).unwrap();
    let (ws, _) = tungstenite::client(format!("ws://{addr}/"), stream).unwrap_or_else(|e| panic!("handshake with {addr}: {e}"));
    ws
}

fn next_json(ws: &mut WebSocket<TcpStream>) -> Value {
    loop {
        match ws.read().expect("a message within 5 s") {
            Message::Text(t) => return serde_json::from_str(t.as_str()).unwrap(),
            Message::Ping(_) | Message::Pong(_) => {}
            other => panic!("unexpected message {other:?}"),
        }
    }
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

fn started_ws() -> (WsSink, SocketAddr) {
    let mut sink = WsSink::new("127.0.0.1:0".parse().unwrap());
    sink.start(&LiveInfo::beat(common::FPS)).unwrap();
    let addr = sink.local_addr().unwrap();
    (sink, addr)
}

fn wait_until(what: &str, limit: Duration, mut done: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !done() {
        assert!(t0.elapsed() < limit, "{what}: not within {limit:?}");
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn udp_sinks_run_with_nobody_listening() {
    let info = LiveInfo::beat(common::FPS);
    let addr: SocketAddr = format!("127.0.0.1:{}", common::free_udp_port()).parse().unwrap();
    let mut sinks: Vec<Box<dyn Sink>> = vec![Box::new(VmcSink::new(addr)), Box::new(LiveLinkSink::new(addr, "unigesture"))];
    for s in &mut sinks {
        s.start(&info).unwrap();
        for i in 0..100 {
            s.face(&common::face(i, &info)).unwrap();
            s.body(&common::body(i, &info)).unwrap();
        }
        s.finish().unwrap();
        let st = s.stats();
        assert_eq!(st.frames, 200, "{}: {st}", s.name());
        assert!(st.sent + st.send_errors > 0, "{}: {st}", s.name());
    }
}

#[test]
fn ws_messages_have_the_viewer_shapes() {
    let info = LiveInfo::beat(common::FPS);
    let (mut sink, addr) = started_ws();
    let mut ws = connect(addr);
    let hello = next_json(&mut ws);
    assert_eq!(hello["type"], "hello");
    assert_eq!(hello["fps"].as_f64(), Some(30.0));
    assert_eq!(hello["units_per_meter"].as_f64(), Some(100.0));
    let joints = hello["joints"].as_array().unwrap();
    assert_eq!(joints.len(), 75);
    assert_eq!(joints[0], "Hips");
    let parents = hello["parents"].as_array().unwrap();
    assert_eq!((parents[0].as_i64(), parents[1].as_i64()), (Some(-1), Some(0)));
    assert_eq!(hello["face_names"].as_array().unwrap().len(), 51);
    assert_eq!(hello["face_names"][24], "jawOpen");
    let ends = hello["end_parents"].as_array().unwrap().len();
    assert!(ends > 0);
    assert_eq!(floats(&hello["rest_positions"]).len(), 75 * 3);
    assert_eq!(floats(&hello["rest_end_positions"]).len(), ends * 3);
    let keys: Vec<&str> = hello.as_object().unwrap().keys().map(|k| k.as_str()).collect();
    assert_eq!(keys.len(), 9, "{keys:?}");

    wait_until("client registered", Duration::from_secs(5), || sink.clients() == 1);
    for i in 0..3 {
        sink.face(&common::face(i, &info)).unwrap();
        sink.body(&common::body(i, &info)).unwrap();
    }
    for i in 0..3 {
        let f = next_json(&mut ws);
        assert_eq!((f["type"].as_str(), f["frame"].as_u64()), (Some("face"), Some(i as u64)));
        assert_eq!(f.as_object().unwrap().len(), 4);
        let want = common::face(i, &info);
        let w = floats(&f["weights"]);
        assert_eq!(w.len(), 51);
        for (a, b) in w.iter().zip(&want.weights) {
            assert!((a - *b as f64).abs() <= 0.5e-4 + 1e-9, "rounded to 4 decimals");
        }
        assert!((f["t"].as_f64().unwrap() - i as f64 / 30.0).abs() < 1e-4);

        let b = next_json(&mut ws);
        assert_eq!((b["type"].as_str(), b["frame"].as_u64()), (Some("body"), Some(i as u64)));
        assert_eq!(b.as_object().unwrap().len(), 5);
        let frame = common::body(i, &info);
        let (gpos, grot) = info.skeleton.fk_with_rotations(frame.root, &frame.rotations);
        let p = floats(&b["positions"]);
        assert_eq!(p.len(), 75 * 3);
        for (a, g) in p.iter().zip(gpos.iter().flatten()) {
            assert!((a - g).abs() <= 0.5e-4 + 1e-9, "{a} vs {g}");
        }
        let e = floats(&b["end_positions"]);
        let ge = info.skeleton.end_site_positions(&gpos, &grot);
        assert_eq!(e.len(), ge.len() * 3);
        assert!(e.iter().zip(ge.iter().flatten()).all(|(a, g)| (a - g).abs() <= 0.5e-4 + 1e-9));
    }
    sink.finish().unwrap();
    let end = next_json(&mut ws);
    assert_eq!(end, serde_json::json!({"type": "end", "frames": 3}));
    let st = sink.stats();
    assert_eq!((st.frames, st.dropped), (6, 0), "{st}");
    assert!(st.sent >= 8, "hello, 6 frames, end: {st}");
}

#[test]
fn ws_client_connecting_mid_stream_gets_hello_then_live_frames() {
    let info = LiveInfo::beat(common::FPS);
    let (mut sink, addr) = started_ws();
    for i in 0..10 {
        sink.face(&common::face(i, &info)).unwrap();
    }
    let mut ws = connect(addr);
    assert_eq!(next_json(&mut ws)["type"], "hello");
    wait_until("client registered", Duration::from_secs(5), || sink.clients() == 1);
    sink.face(&common::face(10, &info)).unwrap();
    let f = next_json(&mut ws);
    assert_eq!((f["type"].as_str(), f["frame"].as_u64()), (Some("face"), Some(10)));
    sink.finish().unwrap();
}

#[test]
fn ws_slow_client_drops_oldest_and_never_blocks() {
    let info = LiveInfo::beat(common::FPS);
    let (mut sink, addr) = started_ws();
    // Connects, then never reads.
    let _ws = connect(addr);
    wait_until("client registered", Duration::from_secs(5), || sink.clients() == 1);
    let frame = common::body(0, &info);
    let t0 = Instant::now();
    for i in 0..10_000 {
        sink.body(&unigesture_live::BodyFrame { index: i, ..frame.clone() }).unwrap();
    }
    let pushed = t0.elapsed();
    assert!(pushed < Duration::from_secs(60), "10 000 frames took {pushed:?}");
    let t1 = Instant::now();
    sink.finish().unwrap();
    assert!(t1.elapsed() < Duration::from_secs(5), "finish took {:?}", t1.elapsed());
    let st = sink.stats();
    assert!(st.dropped > 0, "{st}");
    assert_eq!(st.frames, 10_000);
    eprintln!("slow client: 10 000 body frames pushed in {pushed:?}; {st}");
}

#[test]
fn ws_client_that_disconnects_is_removed() {
    let info = LiveInfo::beat(common::FPS);
    let (mut sink, addr) = started_ws();
    let mut ws = connect(addr);
    assert_eq!(next_json(&mut ws)["type"], "hello");
    wait_until("client registered", Duration::from_secs(5), || sink.clients() == 1);
    ws.close(None).unwrap();
    let _ = ws.flush();
    drop(ws);
    let mut i = 0;
    wait_until("client removed", Duration::from_secs(5), || {
        sink.face(&common::face(i, &info)).unwrap();
        i += 1;
        sink.clients() == 0
    });
    // Frames go on without clients.
    sink.body(&common::body(0, &info)).unwrap();
    sink.finish().unwrap();
}

#[test]
fn ws_port_in_use_is_a_clear_error() {
    let (_sink, addr) = started_ws();
    let mut second = WsSink::new(addr);
    let e = second.start(&LiveInfo::beat(common::FPS)).unwrap_err().to_string();
    assert!(e.contains(&addr.to_string()) && e.starts_with("ws "), "{e}");
}
