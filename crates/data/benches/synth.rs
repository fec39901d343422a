//! `cargo bench -p unigesture-data`: synthetic corpus speed.
//!
//! Prints the seconds of corpus written per wall-clock second (x real time) and, as the
//! in-process baseline, the ratio of the synthesis time to the time it takes merely to
//! write the same number of bytes atomically (what I/O alone costs).

use std::time::Instant;
use unigesture_data::synth::{write_corpus, SynthConfig, SynthRules};

fn main() {
    let dir = tempfile::tempdir().expect("temp dir");
    let cfg = SynthConfig { speakers: 2, takes: 6, seconds: 20.0, seed: 0 };
    let t0 = Instant::now();
    let report = write_corpus(&dir.path().join("synth"), &cfg, &SynthRules::default()).expect("synth");
    let synth_s = t0.elapsed().as_secs_f64();
    let audio_s = cfg.speakers as f64 * cfg.takes as f64 * cfg.seconds;

    let per_file = vec![b'x'; (report.bytes / report.files as u64) as usize];
    let t1 = Instant::now();
    for k in 0..report.files {
        unigesture_io::write_atomic(&dir.path().join(format!("io/{k}.bin")), &per_file).expect("write");
    }
    let io_s = t1.elapsed().as_secs_f64();
    println!(
        "synth: {} takes x {} s = {:.0} s of corpus, {:.1} MB in {:.2} s: {:.0}x real time; {:.1}x the time of writing the same bytes",
        report.takes.len(),
        cfg.seconds,
        audio_s,
        report.bytes as f64 / 1e6,
        synth_s,
        audio_s / synth_s,
        synth_s / io_s
    );
}
