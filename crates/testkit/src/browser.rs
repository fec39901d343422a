//! Headless Chromium for the tests and benches that run a page: the browser's binary (under the
//! skip rule), the flags every run starts with, and [`Browser`], one page driven over the
//! DevTools protocol (a WebSocket) with a timeout on every read. Shared by the viewer's tests
//! (crates/export) and the browser build's tests and bench (crates/web).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Where Chromium is installed, if it is.
pub fn chromium_path() -> Option<PathBuf> {
    ["/usr/bin/chromium", "/usr/bin/chromium-browser", "/usr/bin/google-chrome"].into_iter().map(PathBuf::from).find(|p| p.exists())
}

/// Headless Chromium for a test, or None under the skip rule (with a message).
pub fn chromium() -> Option<PathBuf> {
    let found = chromium_path();
    if found.is_none() {
        crate::missing("chromium not installed (apt-get install -y chromium)");
    }
    found
}

/// A PNG as (width, height, RGB bytes).
pub fn decode_png_rgb_bytes(png_bytes: &[u8]) -> (u32, u32, Vec<u8>) {
    let dec = png::Decoder::new(std::io::Cursor::new(png_bytes));
    let mut r = dec.read_info().unwrap();
    let mut buf = vec![0; r.output_buffer_size()];
    let info = r.next_frame(&mut buf).unwrap();
    let ch = info.color_type.samples();
    let rgb = buf[..info.buffer_size()].chunks(ch).flat_map(|px| [px[0], px[1], px[2]]).collect();
    (info.width, info.height, rgb)
}

/// Pixels that differ (any channel by more than 16) inside the rectangle.
pub fn changed_pixels(a: &(u32, u32, Vec<u8>), b: &(u32, u32, Vec<u8>), rect: (u32, u32, u32, u32)) -> usize {
    let (x0, y0, x1, y1) = rect;
    let mut n = 0;
    for y in y0..y1.min(a.1) {
        for x in x0..x1.min(a.0) {
            let i = ((y * a.0 + x) * 3) as usize;
            if (0..3).any(|c| a.2[i + c].abs_diff(b.2[i + c]) > 16) {
                n += 1;
            }
        }
    }
    n
}

/// Flags every headless Chromium run here starts with.
pub const CHROMIUM_FLAGS: [&str; 12] = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--hide-scrollbars",
    "--mute-audio",
    "--autoplay-policy=no-user-gesture-required",
    "--window-size=900,700",
];

/// A child process killed (and reaped) when dropped, so a failing test leaves no browser behind.
struct Reaped(Child);

impl Drop for Reaped {
    fn drop(&mut self) {
        let deadline = Instant::now() + Duration::from_secs(2);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.0.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// One page in headless Chromium driven over the DevTools protocol (a WebSocket), for pages
/// that must run in real time: `--virtual-time-budget` races past a WebSocket's messages, and
/// without it `--screenshot`/`--dump-dom` fire at the load event. The page stays open between
/// calls, so one load gives screenshots and `#status` at several moments. Every read has a
/// timeout; the browser is closed (killed after 2 s) on drop.
pub struct Browser {
    ws: tungstenite::WebSocket<std::net::TcpStream>,
    session: String,
    next_id: u64,
    /// The page's load event has fired since the last navigation.
    loaded: bool,
    /// Script errors the page raised (uncaught exceptions, `console.error`), as Chromium reported them.
    pub errors: Vec<String>,
    // dropped after `ws`, in field order; the profile outlives the process
    child: Reaped,
    _profile: tempfile::TempDir,
}

impl Browser {
    /// Start Chromium (`bin`), open a 900×700 page and navigate it to `url`.
    pub fn open(bin: &Path, url: &str) -> Browser {
        Browser::open_with(bin, url, None)
    }

    /// [`Browser::open`], with `script` (when given) run in every document before its own
    /// scripts (to emulate a browser that lacks a feature, say).
    pub fn open_with(bin: &Path, url: &str, script: Option<&str>) -> Browser {
        let profile = tempfile::tempdir().expect("a temporary profile folder");
        let child = Command::new(bin)
            .args(CHROMIUM_FLAGS)
            .arg("--remote-debugging-port=0")
            .arg(format!("--user-data-dir={}", profile.path().display()))
            .arg("about:blank")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let mut child = Reaped(child);
        // Chromium writes the port it picked and the browser's path into the profile
        let deadline = Instant::now() + Duration::from_secs(20);
        let (port, path) = loop {
            if let Ok(s) = std::fs::read_to_string(profile.path().join("DevToolsActivePort")) {
                let mut l = s.lines();
                if let (Some(Ok(port)), Some(path)) = (l.next().map(str::parse::<u16>), l.next()) {
                    break (port, path.to_string());
                }
            }
            if let Some(st) = child.0.try_wait().unwrap() {
                panic!("chromium exited ({st}) before its DevTools port was open");
            }
            assert!(Instant::now() < deadline, "chromium: no DevToolsActivePort after 20 s");
            std::thread::sleep(Duration::from_millis(50));
        };
        let stream = std::net::TcpStream::connect(("127.0.0.1", port)).unwrap();
        stream.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        stream.set_write_timeout(Some(Duration::from_secs(10))).unwrap();
        let (ws, _) = tungstenite::client(format!("ws://127.0.0.1:{port}{path}"), stream).expect("DevTools WebSocket handshake");
        ws.get_ref().set_read_timeout(Some(Duration::from_millis(200))).unwrap();
        let mut b = Browser { ws, session: String::new(), next_id: 0, loaded: false, errors: Vec::new(), child, _profile: profile };
        let target = b.call("Target.createTarget", serde_json::json!({"url": "about:blank"}));
        let attached = b.call("Target.attachToTarget", serde_json::json!({"targetId": target["targetId"], "flatten": true}));
        b.session = attached["sessionId"].as_str().expect("sessionId").to_string();
        b.call("Runtime.enable", serde_json::json!({}));
        b.call("Page.enable", serde_json::json!({}));
        b.call(
            "Emulation.setDeviceMetricsOverride",
            serde_json::json!({"width": 900, "height": 700, "deviceScaleFactor": 1, "mobile": false}),
        );
        if let Some(source) = script {
            b.call("Page.addScriptToEvaluateOnNewDocument", serde_json::json!({"source": source}));
        }
        b.loaded = false;
        let nav = b.call("Page.navigate", serde_json::json!({"url": url}));
        assert!(nav.get("errorText").is_none(), "navigating to {url}: {nav}");
        let deadline = Instant::now() + Duration::from_secs(15);
        while !b.loaded {
            if let Some(v) = b.read_one("loading the page") {
                b.event(&v);
            }
            assert!(Instant::now() < deadline, "{url} did not load within 15 s");
        }
        b
    }

    /// The browser's process id (its renderers and workers are its descendants).
    pub fn pid(&self) -> u32 {
        self.child.0.id()
    }

    /// Send one DevTools command (to the page once attached) and return its result; events read
    /// meanwhile are kept in `errors` when they report a script error.
    pub fn call(&mut self, method: &str, params: serde_json::Value) -> serde_json::Value {
        self.next_id += 1;
        let id = self.next_id;
        let mut msg = serde_json::json!({"id": id, "method": method, "params": params});
        if !self.session.is_empty() {
            msg["sessionId"] = serde_json::json!(self.session);
        }
        self.ws.send(tungstenite::Message::text(msg.to_string())).unwrap_or_else(|e| panic!("DevTools {method}: {e}"));
        let deadline = Instant::now() + Duration::from_secs(15);
        loop {
            if let Some(v) = self.read_one(method) {
                if v["id"] == id {
                    assert!(v.get("error").is_none(), "DevTools {method}: {}", v["error"]);
                    return v["result"].clone();
                }
                self.event(&v);
            }
            assert!(Instant::now() < deadline, "DevTools: no answer to {method} within 15 s");
        }
    }

    /// The next message from the browser, or None after the read timeout (200 ms).
    fn read_one(&mut self, doing: &str) -> Option<serde_json::Value> {
        match self.ws.read() {
            Ok(tungstenite::Message::Text(t)) => Some(serde_json::from_str(&t).unwrap()),
            Ok(_) => None,
            Err(tungstenite::Error::Io(e)) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => None,
            Err(e) => panic!("DevTools ({doing}): {e}"),
        }
    }

    fn event(&mut self, v: &serde_json::Value) {
        let p = &v["params"];
        match v["method"].as_str() {
            Some("Runtime.exceptionThrown") => self.errors.push(format!("uncaught: {}", p["exceptionDetails"])),
            Some("Runtime.consoleAPICalled") if p["type"] == "error" => self.errors.push(format!("console.error: {}", p["args"])),
            Some("Page.loadEventFired") => self.loaded = true,
            _ => {}
        }
    }

    /// The value of a JavaScript expression on the page (JSON-serialisable).
    pub fn eval(&mut self, expr: &str) -> serde_json::Value {
        let r = self.call("Runtime.evaluate", serde_json::json!({"expression": expr, "returnByValue": true}));
        assert!(r.get("exceptionDetails").is_none(), "evaluating {expr}: {}", r["exceptionDetails"]);
        r["result"]["value"].clone()
    }

    /// The settled value of a JavaScript expression that gives a promise (JSON-serialisable).
    pub fn eval_async(&mut self, expr: &str) -> serde_json::Value {
        let r = self.call("Runtime.evaluate", serde_json::json!({"expression": expr, "returnByValue": true, "awaitPromise": true}));
        assert!(r.get("exceptionDetails").is_none(), "evaluating {expr}: {}", r["exceptionDetails"]);
        r["result"]["value"].clone()
    }

    /// Choose `files` in the page's `<input type=file>` matching `selector`, as a user picking
    /// them would (the input's `change` event fires).
    pub fn set_files(&mut self, selector: &str, files: &[&Path]) {
        let doc = self.call("DOM.getDocument", serde_json::json!({}));
        let node = self.call("DOM.querySelector", serde_json::json!({"nodeId": doc["root"]["nodeId"], "selector": selector}));
        assert!(node["nodeId"].as_i64().unwrap_or(0) != 0, "no element matches {selector}");
        let files: Vec<String> = files.iter().map(|f| f.display().to_string()).collect();
        self.call("DOM.setFileInputFiles", serde_json::json!({"files": files, "nodeId": node["nodeId"]}));
    }

    /// Poll the expression `expr` every 100 ms until it is truthy, at most `limit`; returns its
    /// last value.
    pub fn wait_for(&mut self, limit: Duration, what: &str, expr: &str) -> serde_json::Value {
        let deadline = Instant::now() + limit;
        loop {
            let v = self.eval(expr);
            let truthy = !matches!(&v, serde_json::Value::Null | serde_json::Value::Bool(false))
                && v != serde_json::json!(0)
                && v != serde_json::json!("");
            if truthy {
                return v;
            }
            assert!(Instant::now() < deadline, "page not {what} within {limit:?}: {expr} = {v}, errors {:?}", self.errors);
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// The page as it is now: (width, height, RGB).
    pub fn screenshot(&mut self) -> (u32, u32, Vec<u8>) {
        let r = self.call("Page.captureScreenshot", serde_json::json!({"format": "png"}));
        use base64::Engine as _;
        decode_png_rgb_bytes(&base64::engine::general_purpose::STANDARD.decode(r["data"].as_str().expect("screenshot data")).unwrap())
    }

    /// `#status`: whether `data-ok` is "1", and its text.
    pub fn status(&mut self) -> (bool, String) {
        let v = self.eval("(function (s) { return [s.getAttribute('data-ok'), s.textContent]; })(document.getElementById('status'))");
        (v[0] == "1", v[1].as_str().unwrap_or_default().to_string())
    }

    /// The element's box in page pixels: (x0, y0, x1, y1).
    pub fn rect(&mut self, id: &str) -> (u32, u32, u32, u32) {
        let v = self.eval(&format!(
            "(function (r) {{ return [r.left, r.top, r.right, r.bottom]; }})(document.getElementById('{id}').getBoundingClientRect())"
        ));
        let c = |i: usize| v[i].as_f64().unwrap().round() as u32;
        (c(0), c(1), c(2), c(3))
    }

    /// Poll `#status` every 100 ms until `done(ok, text)`, at most `limit`; returns the last status.
    pub fn wait_for_status(&mut self, limit: Duration, what: &str, done: impl Fn(bool, &str) -> bool) -> (bool, String) {
        let deadline = Instant::now() + limit;
        loop {
            let (ok, text) = self.status();
            if done(ok, &text) {
                return (ok, text);
            }
            assert!(Instant::now() < deadline, "page not {what} within {limit:?}: status {text:?}, errors {:?}", self.errors);
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        // ask politely; `Reaped` kills it if it has not gone in 2 s
        let msg = serde_json::json!({"id": 0, "method": "Browser.close"});
        let _ = self.ws.send(tungstenite::Message::text(msg.to_string()));
    }
}

/// `key=VALUE` in a status line (up to the next space).
pub fn status_field<'a>(status: &'a str, key: &str) -> Option<&'a str> {
    status.split(' ').find_map(|w| w.strip_prefix(key).and_then(|r| r.strip_prefix('=')))
}
