//! The live viewer page (`live_viewer_html`) in headless Chromium against a WebSocket server in
//! the test that streams the BEAT skeleton with swinging arms and an ARKit face at 30 fps, the
//! way `unigesture live` does: the page is driven over the DevTools protocol ([`common::Browser`])
//! so it runs in real time and is looked at twice in one load.

mod common;

use std::net::TcpListener;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use common::*;
use serde_json::json;
use unigesture_export::live_viewer_html;
use unigesture_face::ARKIT_51;
use unigesture_motion::rotation::{axis_rotation, IDENTITY};
use unigesture_motion::{beat_skeleton, Skeleton};

const FRAME_MS: u64 = 33;

/// The messages of one stream: hello, then (face, body) per frame, then end.
struct Stream {
    hello: String,
    frames: Vec<(String, String)>,
}

fn flat(v: &[[f64; 3]]) -> Vec<f32> {
    v.iter().flatten().map(|&x| x as f32).collect()
}

impl Stream {
    /// `n` frames of the BEAT skeleton: both arms swinging (different rates, so no two frames a
    /// second apart match), the head turning, the jaw opening over the first 3 s.
    fn beat(n: usize) -> Stream {
        let skel = beat_skeleton();
        let j = |name: &str| skel.joint_index(name).unwrap();
        let (ra, rf, la, head) = (j("RightArm"), j("RightForeArm"), j("LeftArm"), j("Head"));
        let root = [0.0, 100.0, 0.0];
        let pose = |local: &[[[f64; 3]; 3]]| {
            let (gpos, grot) = skel.fk_with_rotations(root, local);
            (flat(&gpos), flat(&skel.end_site_positions(&gpos, &grot)))
        };
        let (rest, rest_end) = pose(&[]);
        let hello = json!({
            "type": "hello",
            "fps": 30.0,
            "joints": skel.names,
            "parents": skel.parents.iter().map(|p| p.map_or(-1, |p| p as i64)).collect::<Vec<_>>(),
            "units_per_meter": 100.0,
            "face_names": ARKIT_51.to_vec(),
            "end_parents": end_parents(&skel),
            "rest_positions": rest,
            "rest_end_positions": rest_end,
        });
        let frames = (0..n)
            .map(|f| {
                let t = f as f64 / 30.0;
                let mut local = vec![IDENTITY; skel.num_joints()];
                local[ra] = axis_rotation(2, 1.2 * (2.5 * t).sin());
                local[rf] = axis_rotation(1, 0.9 * (3.0 * t).sin());
                local[la] = axis_rotation(2, -(1.7 * t + 1.0).sin());
                local[head] = axis_rotation(1, 0.4 * (1.5 * t).sin());
                let (pos, end) = pose(&local);
                let weights: Vec<f32> = ARKIT_51
                    .iter()
                    .map(|&name| match name {
                        "jawOpen" => (t as f32 / 3.0).min(1.0),
                        "eyeBlinkLeft" | "eyeBlinkRight" => f32::from(u8::from((t * 1.3).fract() < 0.12)),
                        _ => 0.1,
                    })
                    .collect();
                let face = json!({"type": "face", "frame": f, "t": t, "weights": weights});
                let body = json!({"type": "body", "frame": f, "t": t, "positions": pos, "end_positions": end});
                (face.to_string(), body.to_string())
            })
            .collect();
        Stream { hello: hello.to_string(), frames }
    }
}

fn end_parents(skel: &Skeleton) -> Vec<usize> {
    (0..skel.num_joints()).filter(|&i| skel.end_sites[i].is_some()).collect()
}

/// A WebSocket server on 127.0.0.1 in a thread: every connection gets the whole stream in real
/// time (face frame, then the body frame 10 ms later, every 33 ms). Stopped and joined on drop.
struct Server {
    port: u16,
    connections: Arc<AtomicUsize>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Server {
    fn start(listener: TcpListener, stream: Arc<Stream>) -> Server {
        let port = listener.local_addr().unwrap().port();
        listener.set_nonblocking(true).unwrap();
        let (connections, stop) = (Arc::new(AtomicUsize::new(0)), Arc::new(AtomicBool::new(false)));
        let (c, s) = (connections.clone(), stop.clone());
        let thread = std::thread::spawn(move || {
            let mut clients = Vec::new();
            while !s.load(Ordering::Relaxed) {
                match listener.accept() {
                    Ok((tcp, _)) => {
                        c.fetch_add(1, Ordering::Relaxed);
                        let (stream, s) = (stream.clone(), s.clone());
                        clients.push(std::thread::spawn(move || send_stream(tcp, &stream, &s)));
                    }
                    Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => std::thread::sleep(Duration::from_millis(10)),
                    Err(e) => panic!("accept: {e}"),
                }
            }
            for t in clients {
                let _ = t.join();
            }
        });
        Server { port, connections, stop, thread: Some(thread) }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// One connection: handshake, hello, the frames at 30 fps, end. Returns early when the page goes
/// away (a send fails) or the server stops.
fn send_stream(tcp: std::net::TcpStream, stream: &Stream, stop: &AtomicBool) {
    tcp.set_nonblocking(false).unwrap();
    tcp.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    tcp.set_write_timeout(Some(Duration::from_secs(2))).unwrap();
    let Ok(mut ws) = tungstenite::accept(tcp) else { return };
    let mut send = |m: &str| ws.send(tungstenite::Message::text(m)).is_ok();
    if !send(&stream.hello) {
        return;
    }
    let start = Instant::now();
    for (i, (face, body)) in stream.frames.iter().enumerate() {
        if stop.load(Ordering::Relaxed) || !send(face) {
            return;
        }
        std::thread::sleep(Duration::from_millis(10));
        if !send(body) {
            return;
        }
        let next = start + Duration::from_millis(FRAME_MS * (i as u64 + 1));
        std::thread::sleep(next.saturating_duration_since(Instant::now()));
    }
    send(&json!({"type": "end", "frames": stream.frames.len()}).to_string());
    let _ = ws.close(None);
    // let the close handshake go out before the socket drops
    let _ = ws.flush();
}

/// The live page written once, pointing nowhere useful: every load picks the port by `?ws=`.
fn live_page(dir: &tempfile::TempDir) -> std::path::PathBuf {
    let page = dir.path().join("live.html");
    std::fs::write(&page, live_viewer_html("ws://127.0.0.1:9", "live test").unwrap()).unwrap();
    page
}

fn num(status: &str, key: &str) -> i64 {
    status_field(status, key).unwrap_or_else(|| panic!("no {key}= in status {status:?}")).parse().unwrap()
}

fn not_blank(shot: &(u32, u32, Vec<u8>), rect: (u32, u32, u32, u32)) -> usize {
    let (x0, y0, x1, y1) = rect;
    (y0..y1.min(shot.1))
        .flat_map(|y| (x0..x1.min(shot.0)).map(move |x| (x, y)))
        .filter(|&(x, y)| shot.2[((y * shot.0 + x) * 3) as usize] < 128)
        .count()
}

#[test]
fn live_page_draws_streamed_frames_in_chromium() {
    let Some(bin) = chromium() else { return };
    let started = Instant::now();
    let server = Server::start(TcpListener::bind("127.0.0.1:0").unwrap(), Arc::new(Stream::beat(600)));
    let dir = tmp();
    let url = format!("file://{}?ws=ws://127.0.0.1:{}", live_page(&dir).display(), server.port);
    let mut b = Browser::open(&bin, &url);
    let (fig, face) = (b.rect("fig"), b.rect("face"));
    b.wait_for_status(Duration::from_secs(15), "live with frames", |_, s| num(s, "body") >= 5 && num(s, "face") >= 5);

    let shot1 = b.screenshot();
    let (ok1, s1) = b.status();
    let t1 = Instant::now();
    std::thread::sleep(Duration::from_millis(1000));
    let shot2 = b.screenshot();
    let (ok2, s2) = b.status();
    let between = t1.elapsed().as_secs_f64();
    eprintln!("live viewer: {s1:?} then, {between:.2} s later, {s2:?}");
    if let Ok(keep) = std::env::var("UNIGESTURE_KEEP_SHOTS") {
        for (i, shot) in [&shot1, &shot2].into_iter().enumerate() {
            let f = std::fs::File::create(std::path::Path::new(&keep).join(format!("live_{i}.png"))).unwrap();
            let mut enc = png::Encoder::new(std::io::BufWriter::new(f), shot.0, shot.1);
            enc.set_color(png::ColorType::Rgb);
            enc.write_header().unwrap().write_image_data(&shot.2).unwrap();
        }
    }

    assert!(b.errors.is_empty(), "script errors: {:#?}", b.errors);
    for (ok, s) in [(ok1, &s1), (ok2, &s2)] {
        assert!(ok && s.starts_with("ok live "), "status {s:?}");
        assert_eq!(status_field(s, "state"), Some("live"), "{s}");
        assert!(num(s, "body") > 0 && num(s, "face") > 0, "{s}");
    }
    // frames kept arriving, about 30 a second (loose: two cores shared with a build)
    let advanced = num(&s2, "body_frame") - num(&s1, "body_frame");
    assert!(advanced >= 10 && advanced as f64 <= 30.0 * between + 10.0, "{advanced} body frames arrived in {between:.2} s: {s1} / {s2}");
    // The page's rate is over the last 30 arrivals: no upper bound, since after the page stalls
    // (a loaded machine: a CI run measured 68.6 when the 1 s wait took 2.34 s) the frames queued
    // in the socket arrive together; the send rate is bounded by `advanced` above.
    let rate: f64 = status_field(&s2, "rate").unwrap().parse().unwrap();
    assert!(rate.is_finite() && rate >= 10.0, "arrival rate {rate}: {s2}");
    assert!(num(&s2, "face_frame") >= num(&s2, "body_frame"), "face frames are sent first: {s2}");
    // the figure is drawn (camera from the rest pose keeps it in view) and moved; the face moved
    assert_eq!((shot1.0, shot1.1), (900, 700));
    let ink = not_blank(&shot2, fig);
    assert!(ink > 500, "only {ink} dark pixels in the figure canvas {fig:?}");
    let moved = changed_pixels(&shot1, &shot2, fig);
    assert!(moved > 200, "only {moved} pixels of the figure changed in 1 s of frames");
    let face_moved = changed_pixels(&shot1, &shot2, face);
    assert!(face_moved > 20, "only {face_moved} pixels of the face changed");
    assert_eq!(server.connections.load(Ordering::Relaxed), 1, "one connection, no reconnects");
    drop(b);
    eprintln!("live viewer test: {:.1} s", started.elapsed().as_secs_f64());
}

#[test]
fn live_page_without_a_server_waits_then_connects_and_ends_in_chromium() {
    let Some(bin) = chromium() else { return };
    let started = Instant::now();
    // a port with nothing listening (picked free, then let go)
    let port = TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let dir = tmp();
    let url = format!("file://{}?ws=ws://127.0.0.1:{port}", live_page(&dir).display());
    let mut b = Browser::open(&bin, &url);
    let waiting = |ok: bool, s: &str| ok && matches!(status_field(s, "state"), Some("connecting" | "disconnected"));
    let (_, s) = b.wait_for_status(Duration::from_secs(15), "disconnected", |ok, s| ok && status_field(s, "state") == Some("disconnected"));
    assert_eq!((num(&s, "body"), num(&s, "face")), (0, 0), "{s}");
    // still waiting a retry or two later, without errors
    std::thread::sleep(Duration::from_millis(1500));
    let (ok, s) = b.status();
    assert!(waiting(ok, &s), "status {s:?}");
    assert!(b.errors.is_empty(), "script errors while waiting: {:#?}", b.errors);

    // a server on that port: the page's next retry connects; a 20-frame stream ends
    let server = Server::start(TcpListener::bind(("127.0.0.1", port)).unwrap(), Arc::new(Stream::beat(20)));
    let (_, s) = b.wait_for_status(Duration::from_secs(10), "ended", |ok, s| ok && status_field(s, "state") == Some("ended"));
    assert_eq!((num(&s, "body"), num(&s, "face"), num(&s, "body_frame"), num(&s, "face_frame")), (20, 20, 19, 19), "{s}");
    // an ended stream stays ended: no reconnect
    std::thread::sleep(Duration::from_millis(1500));
    let (ok, s2) = b.status();
    assert!(ok && status_field(&s2, "state") == Some("ended"), "{s2}");
    assert_eq!(server.connections.load(Ordering::Relaxed), 1, "the page reconnected after the end");
    // nothing is played past the last frame received: the picture stands still; zoom still works
    let fig = b.rect("fig");
    let still = b.screenshot();
    std::thread::sleep(Duration::from_millis(300));
    let later = b.screenshot();
    assert_eq!(changed_pixels(&still, &later, (0, 0, 900, 700)), 0, "the ended page kept changing");
    let (cx, cy) = ((fig.0 + fig.2) / 2, (fig.1 + fig.3) / 2);
    b.call("Input.dispatchMouseEvent", json!({"type": "mouseWheel", "x": cx, "y": cy, "deltaX": 0, "deltaY": -400}));
    std::thread::sleep(Duration::from_millis(300));
    let zoomed = b.screenshot();
    let moved = changed_pixels(&still, &zoomed, fig);
    assert!(moved > 200, "zooming changed only {moved} pixels of the figure");
    assert!(b.errors.is_empty(), "script errors: {:#?}", b.errors);
    drop(b);
    eprintln!("live viewer (no server) test: {:.1} s", started.elapsed().as_secs_f64());
}

#[test]
fn live_page_reports_a_message_that_breaks_the_protocol_in_chromium() {
    let Some(bin) = chromium() else { return };
    let good = Stream::beat(1);
    let bad_body = json!({"type": "body", "frame": 0, "t": 0.0, "positions": [0.0, 1.0, 2.0], "end_positions": []}).to_string();
    let stream = Stream { hello: good.hello, frames: vec![(good.frames[0].0.clone(), bad_body)] };
    let server = Server::start(TcpListener::bind("127.0.0.1:0").unwrap(), Arc::new(stream));
    let dir = tmp();
    let url = format!("file://{}?ws=ws://127.0.0.1:{}", live_page(&dir).display(), server.port);
    let mut b = Browser::open(&bin, &url);
    let (ok, s) = b.wait_for_status(Duration::from_secs(15), "failed", |_, s| s.starts_with("error:"));
    assert!(!ok && s.contains("'positions' must be an array of 225 values, got 3"), "{s}");
}

/// The real sink of `unigesture live` (`unigesture_live::WsSink`) as the server: what it sends is
/// what the page draws (the tests above use the test's own encoder of the same protocol).
#[test]
fn live_page_draws_what_the_live_sink_sends_in_chromium() {
    use unigesture_live::{BodyFrame, FaceFrame, LiveInfo, Sink, WsSink};
    let Some(bin) = chromium() else { return };
    let info = LiveInfo::beat(30.0);
    let mut sink = WsSink::new("127.0.0.1:0".parse().unwrap());
    sink.start(&info).unwrap();
    let port = sink.local_addr().unwrap().port();
    let dir = tmp();
    let url = format!("file://{}?ws=ws://127.0.0.1:{port}", live_page(&dir).display());
    let mut b = Browser::open(&bin, &url);
    let fig = b.rect("fig");
    let stop = Arc::new(AtomicBool::new(false));
    let pusher = {
        let (stop, skel) = (stop.clone(), info.skeleton.clone());
        std::thread::spawn(move || {
            let (ra, head) = (skel.joint_index("RightArm").unwrap(), skel.joint_index("Head").unwrap());
            let start = Instant::now();
            let mut f = 0usize;
            while !stop.load(Ordering::Relaxed) && f < 900 {
                let t = f as f64 / 30.0;
                let mut rotations = vec![IDENTITY; skel.num_joints()];
                rotations[ra] = axis_rotation(2, 1.2 * (2.5 * t).sin());
                rotations[head] = axis_rotation(1, 0.4 * (1.5 * t).sin());
                let weights = ARKIT_51.iter().map(|&n| if n == "jawOpen" { (t as f32).fract() } else { 0.1 }).collect();
                sink.face(&FaceFrame { index: f, time_s: t, weights }).unwrap();
                sink.body(&BodyFrame { index: f, time_s: t, root: [0.0, 100.0, 0.0], rotations }).unwrap();
                f += 1;
                std::thread::sleep((start + Duration::from_millis(FRAME_MS * f as u64)).saturating_duration_since(Instant::now()));
            }
            sink.finish().unwrap();
            sink.stats()
        })
    };
    b.wait_for_status(Duration::from_secs(15), "live with frames", |_, s| num(s, "body") >= 5 && num(s, "face") >= 5);
    let shot1 = b.screenshot();
    std::thread::sleep(Duration::from_millis(800));
    let shot2 = b.screenshot();
    let (ok, s) = b.status();
    stop.store(true, Ordering::Relaxed);
    let (_, ended) = b.wait_for_status(Duration::from_secs(10), "ended", |ok, s| ok && status_field(s, "state") == Some("ended"));
    let stats = pusher.join().unwrap();
    assert!(b.errors.is_empty(), "script errors: {:#?}", b.errors);
    assert!(ok && status_field(&s, "state") == Some("live"), "{s}");
    assert!(not_blank(&shot2, fig) > 500, "the figure is not drawn");
    assert!(changed_pixels(&shot1, &shot2, fig) > 200, "the figure did not move");
    assert_eq!(num(&ended, "body_frame") + 1, stats.frames as i64 / 2, "the page saw the last frame sent: {ended} / {stats}");
}
