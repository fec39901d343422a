//! A WebSocket server of JSON text messages (default 127.0.0.1:8765), what the browser
//! viewer's live mode connects to. Any number of clients; one listener thread accepts them,
//! each client has its own sender thread and a bounded queue ([`QUEUE_LEN`] messages): when
//! a client reads too slowly its oldest queued messages are dropped (counted in
//! [`SinkStats::dropped`]), so `face()`/`body()` never block on a client. A client that
//! disconnects is removed.
//!
//! Messages, one JSON object each (floats rounded to 4 decimals):
//! - to each client on connect: `{"type":"hello","fps":30.0,"joints":[names],"parents":[-1,0,…],
//!   "units_per_meter":100.0,"face_names":[51 names],"end_parents":[joint per end site],
//!   "rest_positions":[J×3 global, BVH units],"rest_end_positions":[E×3]}`;
//! - `{"type":"face","frame":i,"t":seconds,"weights":[51]}`;
//! - `{"type":"body","frame":i,"t":seconds,"positions":[J×3 global, BVH units],"end_positions":[E×3]}`;
//! - on finish: `{"type":"end","frames":N}`, N = the highest frame number seen + 1.
//!
//! Weights are clamped to [0, 1] ([`crate::frame::clamp_weight`]). A client connecting
//! mid-stream gets hello, then the live frames from there on.

use std::collections::VecDeque;
use std::io::ErrorKind;
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serde::Serialize;
use tungstenite::{HandshakeError, Message, Utf8Bytes, WebSocket};

use crate::frame::{clamp_weight, round4, BodyFrame, FaceFrame, LiveError, LiveInfo, Sink, SinkStats};
use crate::humanoid::UNITS_PER_METER;

pub const WS_DEFAULT: &str = "127.0.0.1:8765";

/// Messages queued per client before the oldest is dropped.
pub const QUEUE_LEN: usize = 64;

/// How long `finish()` lets clients read the end of the stream before closing them.
const DRAIN: Duration = Duration::from_secs(1);
/// The sender threads' wait steps: a write that cannot go on for this long is retried later.
const WRITE_STEP: Duration = Duration::from_millis(50);
const IDLE_STEP: Duration = Duration::from_millis(20);
const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(5);

/// Streams frames to WebSocket clients.
pub struct WsSink {
    name: String,
    addr: SocketAddr,
    server: Option<Server>,
    state: Option<State>,
    frames: u64,
    /// Highest frame number seen + 1.
    end_frame: usize,
    /// The server's counters when it stopped.
    last: Option<SinkStats>,
}

struct State {
    info: LiveInfo,
}

struct Server {
    local: SocketAddr,
    shared: Arc<Shared>,
}

/// What the listener, the sender threads and the sink share.
struct Shared {
    hello: Utf8Bytes,
    stop: AtomicBool,
    clients: Mutex<Vec<Arc<Client>>>,
    threads: Mutex<Vec<JoinHandle<()>>>,
    sent: AtomicU64,
    dropped: AtomicU64,
    send_errors: AtomicU64,
    last_error: Mutex<Option<String>>,
}

struct Client {
    queue: Mutex<VecDeque<Utf8Bytes>>,
    ready: Condvar,
    /// The queue is empty and nothing is waiting in the socket's write buffer.
    idle: AtomicBool,
}

#[derive(Serialize)]
struct Hello<'a> {
    #[serde(rename = "type")]
    kind: &'static str,
    fps: f64,
    joints: &'a [String],
    parents: Vec<i64>,
    units_per_meter: f64,
    face_names: &'a [String],
    end_parents: Vec<usize>,
    rest_positions: Vec<f64>,
    rest_end_positions: Vec<f64>,
}

#[derive(Serialize)]
struct FaceMsg {
    #[serde(rename = "type")]
    kind: &'static str,
    frame: usize,
    t: f64,
    weights: Vec<f64>,
}

#[derive(Serialize)]
struct BodyMsg {
    #[serde(rename = "type")]
    kind: &'static str,
    frame: usize,
    t: f64,
    positions: Vec<f64>,
    end_positions: Vec<f64>,
}

#[derive(Serialize)]
struct EndMsg {
    #[serde(rename = "type")]
    kind: &'static str,
    frames: usize,
}

fn flat(points: &[[f64; 3]]) -> Vec<f64> {
    points.iter().flatten().map(|&v| round4(v)).collect()
}

fn to_json(v: &impl Serialize) -> Utf8Bytes {
    serde_json::to_string(v).expect("the message types serialise").into()
}

/// The hello message of `info`.
pub fn hello_json(info: &LiveInfo) -> String {
    let skel = &info.skeleton;
    let (gpos, grot) = skel.fk_with_rotations([0.0; 3], &[]);
    let hello = Hello {
        kind: "hello",
        fps: info.fps,
        joints: &skel.names,
        parents: skel.parents.iter().map(|p| p.map_or(-1, |p| p as i64)).collect(),
        units_per_meter: UNITS_PER_METER,
        face_names: &info.face_names,
        end_parents: (0..skel.num_joints()).filter(|&j| skel.end_sites[j].is_some()).collect(),
        rest_positions: flat(&gpos),
        rest_end_positions: flat(&skel.end_site_positions(&gpos, &grot)),
    };
    to_json(&hello).to_string()
}

impl WsSink {
    /// A server to bind at `addr` on [`Sink::start`] (port 0: any free port, see
    /// [`WsSink::local_addr`]).
    pub fn new(addr: SocketAddr) -> WsSink {
        WsSink { name: format!("ws {addr}"), addr, server: None, state: None, frames: 0, end_frame: 0, last: None }
    }

    /// The address bound, once started.
    pub fn local_addr(&self) -> Option<SocketAddr> {
        self.server.as_ref().map(|s| s.local)
    }

    /// Clients connected now (handshake done, not yet gone).
    pub fn clients(&self) -> usize {
        self.server.as_ref().map_or(0, |s| s.shared.clients.lock().unwrap().len())
    }

    fn started(&self) -> Result<&State, LiveError> {
        self.state.as_ref().ok_or_else(|| LiveError::NotStarted { sink: self.name.clone() })
    }

    fn broadcast(&mut self, text: Utf8Bytes) {
        if let Some(server) = &self.server {
            server.shared.broadcast(text);
        }
    }

    fn stop(&mut self) {
        if let Some(server) = self.server.take() {
            server.shared.stop.store(true, Ordering::SeqCst);
            for c in server.shared.clients.lock().unwrap().iter() {
                c.ready.notify_all();
            }
            let threads: Vec<JoinHandle<()>> = std::mem::take(&mut *server.shared.threads.lock().unwrap());
            for t in threads {
                let _ = t.join();
            }
            self.last = Some(server.shared.stats());
        }
    }
}

impl Shared {
    fn broadcast(&self, text: Utf8Bytes) {
        for c in self.clients.lock().unwrap().iter() {
            let mut q = c.queue.lock().unwrap();
            if q.len() >= QUEUE_LEN {
                q.pop_front();
                self.dropped.fetch_add(1, Ordering::Relaxed);
            }
            q.push_back(text.clone());
            c.idle.store(false, Ordering::SeqCst);
            c.ready.notify_one();
        }
    }

    fn stats(&self) -> SinkStats {
        SinkStats {
            sent: self.sent.load(Ordering::Relaxed),
            frames: 0,
            dropped: self.dropped.load(Ordering::Relaxed),
            send_errors: self.send_errors.load(Ordering::Relaxed),
            last_error: self.last_error.lock().unwrap().clone(),
        }
    }

    fn failed(&self, e: impl std::fmt::Display) {
        self.send_errors.fetch_add(1, Ordering::Relaxed);
        *self.last_error.lock().unwrap() = Some(e.to_string());
    }

    fn spawn(self: &Arc<Self>, f: impl FnOnce() + Send + 'static) {
        match std::thread::Builder::new().name("unigesture-ws".into()).spawn(f) {
            Ok(h) => self.threads.lock().unwrap().push(h),
            Err(e) => self.failed(format!("cannot start a thread: {e}")),
        }
    }
}

fn listen(shared: Arc<Shared>, listener: TcpListener) {
    while !shared.stop.load(Ordering::SeqCst) {
        match listener.accept() {
            Ok((stream, _)) => {
                let s = shared.clone();
                shared.spawn(move || serve(s, stream));
            }
            Err(e) if e.kind() == ErrorKind::WouldBlock => std::thread::sleep(IDLE_STEP),
            Err(e) => {
                shared.failed(format!("accept: {e}"));
                std::thread::sleep(IDLE_STEP);
            }
        }
    }
}

fn would_block(e: &tungstenite::Error) -> bool {
    matches!(e, tungstenite::Error::Io(io) if matches!(io.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut))
}

/// One client's sender thread: handshake, then hello and the queued messages until the
/// client goes or the server stops.
fn serve(shared: Arc<Shared>, stream: TcpStream) {
    let setup = stream
        .set_nonblocking(false)
        .and_then(|_| stream.set_nodelay(true))
        .and_then(|_| stream.set_read_timeout(Some(IDLE_STEP)))
        .and_then(|_| stream.set_write_timeout(Some(WRITE_STEP)));
    if let Err(e) = setup {
        return shared.failed(format!("client socket: {e}"));
    }
    let deadline = Instant::now() + HANDSHAKE_TIMEOUT;
    let mut hs = tungstenite::accept(stream);
    let mut ws: WebSocket<TcpStream> = loop {
        match hs {
            Ok(ws) => break ws,
            Err(HandshakeError::Interrupted(mid)) if !shared.stop.load(Ordering::SeqCst) && Instant::now() < deadline => {
                hs = mid.handshake()
            }
            Err(HandshakeError::Interrupted(_)) => return,
            Err(HandshakeError::Failure(e)) => return shared.failed(format!("WebSocket handshake: {e}")),
        }
    };
    let client =
        Arc::new(Client { queue: Mutex::new(VecDeque::from([shared.hello.clone()])), ready: Condvar::new(), idle: AtomicBool::new(false) });
    shared.clients.lock().unwrap().push(client.clone());

    let mut pending = false;
    while !shared.stop.load(Ordering::SeqCst) {
        if pending {
            match ws.flush() {
                Ok(()) => {
                    pending = false;
                    shared.sent.fetch_add(1, Ordering::Relaxed);
                }
                Err(e) if would_block(&e) => {}
                Err(_) => break,
            }
            continue;
        }
        let next = {
            let mut q = client.queue.lock().unwrap();
            if q.is_empty() {
                client.idle.store(true, Ordering::SeqCst);
                q = client.ready.wait_timeout(q, IDLE_STEP).unwrap().0;
            }
            q.pop_front()
        };
        match next {
            Some(text) => match ws.send(Message::Text(text)) {
                Ok(()) => {
                    shared.sent.fetch_add(1, Ordering::Relaxed);
                }
                Err(e) if would_block(&e) => pending = true,
                Err(_) => break,
            },
            // Nothing to send: notice a close or a dropped connection.
            None => match ws.read() {
                Ok(Message::Close(_)) | Err(tungstenite::Error::ConnectionClosed | tungstenite::Error::AlreadyClosed) => break,
                Ok(_) => {}
                Err(e) if would_block(&e) => {}
                Err(_) => break,
            },
        }
    }
    let _ = ws.close(None);
    let _ = ws.flush();
    client.idle.store(true, Ordering::SeqCst);
    shared.clients.lock().unwrap().retain(|c| !Arc::ptr_eq(c, &client));
}

impl Sink for WsSink {
    fn name(&self) -> &str {
        &self.name
    }

    fn start(&mut self, info: &LiveInfo) -> Result<(), LiveError> {
        info.validate(&self.name)?;
        let bind_err = |source| LiveError::Bind { sink: self.name.clone(), addr: self.addr.to_string(), source };
        let listener = TcpListener::bind(self.addr).map_err(bind_err)?;
        listener.set_nonblocking(true).map_err(bind_err)?;
        let local = listener.local_addr().map_err(bind_err)?;
        let shared = Arc::new(Shared {
            hello: hello_json(info).into(),
            stop: AtomicBool::new(false),
            clients: Mutex::new(Vec::new()),
            threads: Mutex::new(Vec::new()),
            sent: AtomicU64::new(0),
            dropped: AtomicU64::new(0),
            send_errors: AtomicU64::new(0),
            last_error: Mutex::new(None),
        });
        let s = shared.clone();
        shared.spawn(move || listen(s, listener));
        self.server = Some(Server { local, shared });
        self.state = Some(State { info: info.clone() });
        Ok(())
    }

    fn face(&mut self, f: &FaceFrame) -> Result<(), LiveError> {
        let st = self.started()?;
        if f.weights.len() != st.info.face_names.len() {
            let why = format!("{} face weights, expected {}", f.weights.len(), st.info.face_names.len());
            return Err(LiveError::Frame { sink: self.name.clone(), index: f.index, why });
        }
        let m = FaceMsg {
            kind: "face",
            frame: f.index,
            t: round4(f.time_s),
            weights: f.weights.iter().map(|&w| round4(clamp_weight(w) as f64)).collect(),
        };
        self.frames += 1;
        self.end_frame = self.end_frame.max(f.index + 1);
        self.broadcast(to_json(&m));
        Ok(())
    }

    fn body(&mut self, b: &BodyFrame) -> Result<(), LiveError> {
        let st = self.started()?;
        let skel = &st.info.skeleton;
        if b.rotations.len() != skel.num_joints() {
            let why = format!("{} joint rotations, expected {}", b.rotations.len(), skel.num_joints());
            return Err(LiveError::Frame { sink: self.name.clone(), index: b.index, why });
        }
        let (gpos, grot) = skel.fk_with_rotations(b.root, &b.rotations);
        let m = BodyMsg {
            kind: "body",
            frame: b.index,
            t: round4(b.time_s),
            positions: flat(&gpos),
            end_positions: flat(&skel.end_site_positions(&gpos, &grot)),
        };
        self.frames += 1;
        self.end_frame = self.end_frame.max(b.index + 1);
        self.broadcast(to_json(&m));
        Ok(())
    }

    /// Sends `end`, gives the clients up to a second to read what is queued, then closes them.
    fn finish(&mut self) -> Result<(), LiveError> {
        if self.server.is_none() {
            return Ok(());
        }
        self.broadcast(to_json(&EndMsg { kind: "end", frames: self.end_frame }));
        let deadline = Instant::now() + DRAIN;
        while Instant::now() < deadline {
            let clients = self.server.as_ref().map(|s| s.shared.clients.lock().unwrap().clone()).unwrap_or_default();
            if clients.iter().all(|c| c.idle.load(Ordering::SeqCst)) {
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        self.stop();
        Ok(())
    }

    fn stats(&self) -> SinkStats {
        let s = match &self.server {
            Some(server) => server.shared.stats(),
            None => self.last.clone().unwrap_or_default(),
        };
        SinkStats { frames: self.frames, ..s }
    }
}

impl Drop for WsSink {
    fn drop(&mut self) {
        self.stop();
    }
}
