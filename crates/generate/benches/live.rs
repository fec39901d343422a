//! Live latency with file input: the demo bundle on synthetic speech played at real-time pace
//! (`unigesture_audio::live::paced_file`, 10 ms blocks), driven exactly as `unigesture live`
//! drives it (`live::drive`), no sinks. Per part: p50 / p95 / max of the time from a frame's
//! first audio sample arriving to the frame being handed out, and the compute the session
//! spent per second of audio beside offline `generate` on the same audio in this process
//! (the ratio is the cost of generating in pieces).
//!
//! Rows: the defaults (face look-ahead 2, hop 1; body chunks of seed + 6 = 10 frames; DDIM-50;
//! fusion on), then variations. `BENCH_SECONDS` (default 20) sets the input length; the run
//! takes about that long per row, since the input plays in real time.

use std::sync::atomic::AtomicBool;
use std::time::Instant;

use unigesture_audio::Waveform;
use unigesture_data::synth::{synth_take, SynthRules};
use unigesture_data::TakeId;
use unigesture_generate::live::{drive, LiveOptions};
use unigesture_generate::{embedded, GenerateOptions, Sampler};

struct Latency {
    face: Vec<f64>,
    body: Vec<f64>,
}

fn pct(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    let rank = ((p / 100.0) * v.len() as f64).ceil().max(1.0) as usize;
    v[rank - 1]
}

fn main() {
    let seconds: f64 = std::env::var("BENCH_SECONDS").ok().and_then(|s| s.parse().ok()).unwrap_or(20.0);
    let g = embedded::demo_generator().expect("demo bundle");
    let wav: Waveform = synth_take(&SynthRules::default(), &TakeId::new(2, "scott", 0, 1, 1), seconds, 11).audio;
    let t = Instant::now();
    g.generate(&wav, &GenerateOptions::default()).expect("offline");
    let offline_s = t.elapsed().as_secs_f64();
    println!("live latency, demo bundle, {seconds:.0} s of synthetic speech at real-time pace (10 ms blocks)");
    println!("offline generate (DDIM-50, fusion): {offline_s:.2} s = {:.1}x real time", seconds / offline_s);
    println!("| configuration | face p50 / p95 / max ms | body p50 / p95 / max ms | live compute / offline |");
    println!("|---|---|---|---|");
    let base = LiveOptions::default();
    let rows: Vec<(&str, LiveOptions)> = vec![
        ("defaults (face look-ahead 2, body chunk 10, DDIM-50)", base.clone()),
        ("face look-ahead 6 (the tiny TCN's reach)", LiveOptions { face_lookahead: 6, ..base.clone() }),
        ("body chunk 12", LiveOptions { body_chunk: Some(12), ..base.clone() }),
        ("body chunk 24 (the bundle's offline length)", LiveOptions { body_chunk: Some(24), ..base.clone() }),
        ("DDIM-10", LiveOptions { generate: GenerateOptions { sampler: Sampler::ddim(10, 0.0), ..Default::default() }, ..base.clone() }),
    ];
    for (name, o) in rows {
        let blocks = unigesture_audio::live::paced_file(&wav, 1.0).expect("paced file");
        let mut s = g.live(o).expect("session");
        let mut lat = Latency { face: Vec::new(), body: Vec::new() };
        let stop = AtomicBool::new(false);
        drive(&mut s, &blocks, &stop, |f, clock| {
            let now = Instant::now();
            for x in &f.face {
                lat.face.push(now.duration_since(clock.frame_audio_at(x.index).unwrap()).as_secs_f64());
            }
            for x in &f.body {
                lat.body.push(now.duration_since(clock.frame_audio_at(x.index).unwrap()).as_secs_f64());
            }
            Ok(())
        })
        .expect("drive");
        // Compute alone: the same session fed as fast as it can go.
        let t = Instant::now();
        let mut s2 = g.live(s.options()).expect("session");
        for c in wav.samples.chunks(160) {
            s2.push(c).expect("push");
        }
        s2.finish().expect("finish");
        let busy = t.elapsed().as_secs_f64();
        let ms = |v: &mut Vec<f64>| format!("{:.0} / {:.0} / {:.0}", pct(v, 50.0) * 1e3, pct(v, 95.0) * 1e3, pct(v, 100.0) * 1e3);
        println!("| {name} | {} | {} | {:.2}x |", ms(&mut lat.face), ms(&mut lat.body), busy / offline_s);
    }
}
