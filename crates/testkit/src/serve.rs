//! A static file server on a loopback port, for tests and benches that load a site the way a
//! browser loads it from a host (module scripts and `WebAssembly.instantiateStreaming` refuse
//! `file://`). Written here rather than taken from a crate: GET of files in one folder with the
//! right content types is forty lines, and the test-only crates stay free of an async runtime.
//! One thread per connection, `Connection: close`; stopped when dropped.

use std::io::{BufRead, BufReader, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::path::{Component, Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

/// Serves the files of one folder on `127.0.0.1:<free port>` until dropped.
pub struct StaticServer {
    /// Where it listens.
    pub addr: SocketAddr,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl StaticServer {
    /// Serve `dir`.
    pub fn start(dir: &Path) -> std::io::Result<StaticServer> {
        let listener = TcpListener::bind("127.0.0.1:0")?;
        let addr = listener.local_addr()?;
        let stop = Arc::new(AtomicBool::new(false));
        let (dir, flag) = (dir.to_path_buf(), stop.clone());
        let thread = std::thread::spawn(move || {
            for conn in listener.incoming() {
                if flag.load(Ordering::SeqCst) {
                    break;
                }
                if let Ok(conn) = conn {
                    let dir = dir.clone();
                    std::thread::spawn(move || {
                        let _ = answer(conn, &dir);
                    });
                }
            }
        });
        Ok(StaticServer { addr, stop, thread: Some(thread) })
    }

    /// `http://127.0.0.1:<port>/<path>`.
    pub fn url(&self, path: &str) -> String {
        format!("http://{}/{}", self.addr, path.trim_start_matches('/'))
    }
}

impl Drop for StaticServer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        let _ = TcpStream::connect(self.addr); // wake the accept loop
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The content type a browser needs for `file` (module scripts and streaming WebAssembly
/// compilation check it).
fn content_type(file: &Path) -> &'static str {
    match file.extension().and_then(|e| e.to_str()).unwrap_or("") {
        "html" => "text/html; charset=utf-8",
        "js" | "mjs" => "text/javascript; charset=utf-8",
        "wasm" => "application/wasm",
        "json" => "application/json",
        "css" => "text/css",
        "png" => "image/png",
        "wav" => "audio/wav",
        _ => "application/octet-stream",
    }
}

fn answer(conn: TcpStream, dir: &Path) -> std::io::Result<()> {
    let mut reader = BufReader::new(conn.try_clone()?);
    let mut request = String::new();
    reader.read_line(&mut request)?;
    loop {
        let mut header = String::new();
        if reader.read_line(&mut header)? == 0 || header.trim().is_empty() {
            break;
        }
    }
    let mut out = conn;
    let mut parts = request.split_whitespace();
    let (method, target) = (parts.next().unwrap_or(""), parts.next().unwrap_or("/"));
    let path = target.split(['?', '#']).next().unwrap_or("/").trim_start_matches('/');
    let path = if path.is_empty() { "index.html" } else { path };
    let rel = PathBuf::from(path);
    let inside = rel.components().all(|c| matches!(c, Component::Normal(_)));
    let file = dir.join(&rel);
    match (method, inside, std::fs::read(&file)) {
        ("GET", true, Ok(body)) => {
            write!(
                out,
                "HTTP/1.1 200 OK\r\nContent-Type: {}\r\nContent-Length: {}\r\nCache-Control: no-store\r\nConnection: close\r\n\r\n",
                content_type(&file),
                body.len()
            )?;
            out.write_all(&body)
        }
        ("GET", _, _) => out.write_all(b"HTTP/1.1 404 Not Found\r\nContent-Length: 0\r\nConnection: close\r\n\r\n"),
        _ => out.write_all(b"HTTP/1.1 405 Method Not Allowed\r\nContent-Length: 0\r\nConnection: close\r\n\r\n"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Read;

    fn get(server: &StaticServer, path: &str) -> String {
        let mut s = TcpStream::connect(server.addr).unwrap();
        write!(s, "GET {path} HTTP/1.1\r\nHost: x\r\n\r\n").unwrap();
        let mut r = String::new();
        s.read_to_string(&mut r).unwrap();
        r
    }

    #[test]
    fn serves_the_folder_with_content_types_and_nothing_outside_it() {
        let d = tempfile::tempdir().unwrap();
        std::fs::write(d.path().join("index.html"), "<p>hi</p>").unwrap();
        std::fs::write(d.path().join("m.wasm"), [0u8, 97, 115, 109]).unwrap();
        let server = StaticServer::start(d.path()).unwrap();
        let root = get(&server, "/?x=1");
        assert!(root.starts_with("HTTP/1.1 200") && root.contains("text/html") && root.ends_with("<p>hi</p>"), "{root}");
        assert!(get(&server, "/m.wasm").contains("Content-Type: application/wasm\r\nContent-Length: 4"));
        assert!(get(&server, "/missing.js").starts_with("HTTP/1.1 404"));
        assert!(get(&server, "/../Cargo.toml").starts_with("HTTP/1.1 404"));
    }
}
