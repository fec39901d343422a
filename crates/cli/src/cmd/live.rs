//! `unigesture live`: speech in as it arrives, face and body out while they are generated, to
//! the protocols engines and avatar tools read.
//!
//! - Input: the default microphone (`--features mic`), `--input FILE` played at real-time pace
//!   (`--speed` for faster), or raw s16le PCM on stdin (`--stdin RATE[:CHANNELS]`).
//! - Sinks (`--send`, repeatable): `vmc[=ADDR]` (VMC protocol, 127.0.0.1:39539), `livelink[=ADDR]`
//!   (Live Link Face, 127.0.0.1:11111, subject `--subject`), `ws[=ADDR]` (WebSocket JSON for the
//!   viewer, 127.0.0.1:8765; `--viewer FILE` writes the live viewer page). No `--send`: frames
//!   are generated and measured only.
//! - Generation: `unigesture_generate::live` (look-ahead per part in its docs): the face per
//!   `--face-hop` frames with `--face-lookahead` future frames, the body per chunk of
//!   `--body-chunk` frames, the fusion per body run.
//! - Latency: per frame, from the arrival of its first audio sample to the moment every sink
//!   has been handed it; p50/p95/max per part at the end, every second with `--stats`.
//! - Ctrl-C (or the end of the input) finishes the frames of the audio received; `--out DIR`
//!   then writes everything (`STEM.bvh`, `STEM_face.json`, …, as `generate`), atomically. A
//!   source that fails (a microphone unplugged) stops the run with its message, `--out` still
//!   written. A sink whose receiver is not there only counts send errors.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use serde_json::json;
use unigesture_audio::live::AudioBlocks;
use unigesture_export::OutputOptions;
use unigesture_generate::live::{drive, LiveBody, LiveEnd, LiveFace, LiveOptions};
use unigesture_generate::output::write_result;
use unigesture_live::{BodyFrame, FaceFrame, LatencyRecorder, LiveInfo, Part, Sink};
use unigesture_motion::BodyMotion;

use super::generate::{bundle_meta, load_generator, GenArgs};

#[derive(clap::Args, Clone)]
pub struct Args {
    /// Model bundle folder; default: the embedded demo bundle.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Play this audio file (any format and rate) at real-time pace instead of the microphone.
    #[arg(long, conflicts_with = "stdin")]
    pub input: Option<PathBuf>,
    /// Read raw 16-bit little-endian PCM from stdin at RATE Hz with CHANNELS channels
    /// (default 1), e.g. `16000` or `48000:2`.
    #[arg(long, value_name = "RATE[:CHANNELS]")]
    pub stdin: Option<String>,
    /// Pace of `--input` relative to real time (1 = as heard; higher for benchmarks).
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Send frames to SINK: vmc[=ADDR] (VMC protocol), livelink[=ADDR] (Live Link Face),
    /// ws[=ADDR] (WebSocket JSON for the viewer). ADDR: PORT, HOST or HOST:PORT. Repeatable.
    #[arg(long = "send", value_name = "SINK")]
    pub send: Vec<String>,
    /// Live Link subject name.
    #[arg(long, default_value = "unigesture")]
    pub subject: String,
    /// Write the live viewer page (it connects to the `ws` sink) to this file.
    #[arg(long)]
    pub viewer: Option<PathBuf>,
    /// Print latency figures every second while running.
    #[arg(long)]
    pub stats: bool,
    /// At the end (or Ctrl-C) write what was generated into this folder, as `generate` does.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Future frames of audio features the face generator sees (latency: each is 1/fps).
    #[arg(long, default_value_t = 2)]
    pub face_lookahead: usize,
    /// Face frames made final per face generator call.
    #[arg(long, default_value_t = 1)]
    pub face_hop: usize,
    /// Body chunk length in frames (> the bundle's seed frames); default seed + 6. The first
    /// frame of a chunk waits for the whole chunk's audio.
    #[arg(long)]
    pub body_chunk: Option<usize>,
    #[command(flatten)]
    pub gen: GenArgs,
}

/// The audio source of a run.
struct Input {
    blocks: AudioBlocks,
    /// Names the `--out` files.
    stem: String,
    /// The whole input when it is a file (for the viewer page of `--out`).
    audio: Option<unigesture_audio::Waveform>,
    /// Keeps the microphone recording while alive.
    _device: Option<Box<dyn std::any::Any>>,
}

fn source(args: &Args) -> anyhow::Result<Input> {
    if let Some(path) = &args.input {
        let (wav, _) = unigesture_audio::load_speech(path)?;
        let blocks = unigesture_audio::live::paced_file(&wav, args.speed).with_context(|| format!("playing {}", path.display()))?;
        let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "live".into());
        return Ok(Input { blocks, stem, audio: Some(wav), _device: None });
    }
    if let Some(spec) = &args.stdin {
        let (rate, channels) = match spec.split_once(':') {
            Some((r, c)) => (r.trim().parse::<u32>().ok(), c.trim().parse::<usize>().ok()),
            None => (spec.trim().parse::<u32>().ok(), Some(1)),
        };
        let (Some(rate), Some(channels)) = (rate, channels) else {
            bail!("--stdin {spec:?}: expected RATE[:CHANNELS], e.g. 16000 or 48000:2");
        };
        if rate == 0 || channels == 0 {
            bail!("--stdin {spec:?}: the rate and channel count must be positive");
        }
        let blocks = unigesture_audio::live::pcm_reader(std::io::stdin(), rate, channels, "stdin")?;
        return Ok(Input { blocks, stem: "live".into(), audio: None, _device: None });
    }
    microphone()
}

#[cfg(feature = "mic")]
fn microphone() -> anyhow::Result<Input> {
    let (stream, blocks) = unigesture_audio::live::microphone()?;
    println!("input: the default microphone");
    Ok(Input { blocks, stem: "live".into(), audio: None, _device: Some(Box::new(stream)) })
}

#[cfg(not(feature = "mic"))]
fn microphone() -> anyhow::Result<Input> {
    bail!(
        "no input: give --input FILE or --stdin RATE[:CHANNELS]; the microphone needs a binary built with \
         `--features mic` (cargo build --release -p unigesture-cli --features mic; on Linux it needs libasound2-dev)"
    )
}

/// The body frame a sink reads: root position and local rotations from the features.
fn body_frame(b: &LiveBody, joints: usize, fps: f64) -> Result<BodyFrame, unigesture_motion::MotionError> {
    let m = BodyMotion::from_features(&b.features, 1, joints, fps)?;
    Ok(BodyFrame { index: b.index, time_s: b.index as f64 / fps, root: m.root[0], rotations: m.rotations })
}

fn print_latency(lat: &LatencyRecorder) -> String {
    [Part::Face, Part::Body]
        .iter()
        .map(|&p| match lat.summary(p) {
            Some(s) => {
                format!("{} p50 {:.0} ms p95 {:.0} ms max {:.0} ms ({} frames)", p.name(), s.p50 * 1e3, s.p95 * 1e3, s.max * 1e3, s.count)
            }
            None => format!("{}: no frames yet", p.name()),
        })
        .collect::<Vec<_>>()
        .join("; ")
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let g = load_generator(args.model.as_ref(), &args.gen.device)?;
    println!("model: {}", g.label);
    let opts = LiveOptions {
        generate: args.gen.options(&g, false)?,
        face_lookahead: args.face_lookahead,
        face_hop: args.face_hop,
        body_chunk: args.body_chunk,
        ..LiveOptions::default()
    };
    let mut session = g.live(opts)?;
    let look = session.lookahead();
    println!(
        "look-ahead: face {:.0} ms, body {:.0} ms (chunks of {} frames)",
        look.face_s * 1e3,
        look.body_s * 1e3,
        session.options().body_chunk.unwrap_or(0)
    );

    let fps = g.fps();
    let info = LiveInfo::beat(fps);
    let joints = info.skeleton.num_joints();
    if g.bundle().body_config.pose_dim != unigesture_motion::body_dim(joints) {
        bail!(
            "the bundle's body has {} values per frame; live sinks need the {joints}-joint BEAT skeleton",
            g.bundle().body_config.pose_dim
        );
    }
    let mut sinks: Vec<Box<dyn Sink>> = Vec::new();
    let mut ws_addr = None;
    for spec in &args.send {
        // The WebSocket sink is built here to learn the port it bound (`ws=0`: any free one).
        let mut s: Box<dyn Sink> = match spec.trim().strip_prefix("ws").filter(|r| r.is_empty() || r.starts_with('=')) {
            Some(rest) => {
                let addr = unigesture_live::resolve_addr("ws", rest.strip_prefix('='), unigesture_live::WS_DEFAULT)?;
                let mut ws = unigesture_live::WsSink::new(addr);
                ws.start(&info)?;
                let bound = ws.local_addr().unwrap_or(addr);
                println!("sending: ws://{bound} (WebSocket JSON)");
                if let Some(w) = unigesture_live::exposure_warning("WebSocket", bound) {
                    eprintln!("warning: {w}");
                }
                ws_addr.get_or_insert(bound);
                sinks.push(Box::new(ws));
                continue;
            }
            None => unigesture_live::sink_from_spec(spec, &args.subject)?,
        };
        s.start(&info)?;
        println!("sending: {}", s.name());
        sinks.push(s);
    }
    if let Some(path) = &args.viewer {
        let Some(addr) = ws_addr else { bail!("--viewer needs a ws sink (--send ws[=ADDR]) for the page to connect to") };
        let page = unigesture_export::live_viewer_html(&format!("ws://{addr}"), "unigesture live")?;
        unigesture_io::write_atomic(path, &page)?;
        println!("viewer: {} (open it in a browser; it connects to ws://{addr})", path.display());
    }

    let input = source(&args)?;
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        let _ = ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst));
    }
    let keep = args.out.is_some();
    let (mut faces, mut bodies): (Vec<LiveFace>, Vec<LiveBody>) = (Vec::new(), Vec::new());
    let mut lat = LatencyRecorder::new();
    let mut last_stats = Instant::now();
    let t0 = Instant::now();
    let end = drive(&mut session, &input.blocks, &stop, |frames, clock| {
        for f in &frames.face {
            let frame = FaceFrame { index: f.index, time_s: f.index as f64 / fps, weights: f.weights.clone() };
            for s in sinks.iter_mut() {
                s.face(&frame)?;
            }
            if let Some(at) = clock.frame_audio_at(f.index) {
                lat.record(Part::Face, at.elapsed().as_secs_f64());
            }
        }
        for b in &frames.body {
            let frame = body_frame(b, joints, fps)?;
            for s in sinks.iter_mut() {
                s.body(&frame)?;
            }
            if let Some(at) = clock.frame_audio_at(b.index) {
                lat.record(Part::Body, at.elapsed().as_secs_f64());
            }
        }
        if keep {
            faces.extend(frames.face);
            bodies.extend(frames.body);
        }
        if args.stats && last_stats.elapsed() >= Duration::from_secs(1) {
            last_stats = Instant::now();
            eprintln!("[{:6.1} s] {}", t0.elapsed().as_secs_f64(), print_latency(&lat));
        }
        Ok(())
    })?;
    for s in sinks.iter_mut() {
        s.finish()?;
        println!("{}: {}", s.name(), s.stats());
    }
    let heard = session.received() as f64 / unigesture_generate::SPEECH_RATE as f64;
    println!("{:.2} s of audio in {:.2} s; latency: {}", heard, t0.elapsed().as_secs_f64(), print_latency(&lat));
    match &end {
        LiveEnd::Finished => println!("input ended"),
        LiveEnd::Stopped => println!("stopped (Ctrl-C)"),
        LiveEnd::SourceFailed(m) => eprintln!("input failed: {m}"),
    }
    if let Some(dir) = &args.out {
        if faces.is_empty() || bodies.is_empty() {
            println!("--out: nothing was generated, nothing written");
        } else {
            let gen = session.assemble(&faces, &bodies)?;
            let audio = input.audio.as_ref().map(|w| unigesture_audio::resample(w, unigesture_generate::SPEECH_RATE)).transpose()?;
            let meta = json!({"live": {"options": format!("{:?}", session.options()), "stopped": end != LiveEnd::Finished}, "bundle": bundle_meta(&g)});
            let written = write_result(dir, &input.stem, &gen, audio.as_ref(), meta, &OutputOptions::default(), None)?;
            for p in written {
                println!("wrote {}", p.display());
            }
        }
    }
    if let LiveEnd::SourceFailed(m) = end {
        bail!("input failed: {m}");
    }
    Ok(())
}
