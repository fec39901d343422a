//! BVH parse throughput on a generated ~10 MB BEAT-skeleton file (75 joints, 228 channels,
//! 6-decimal values), with the writer's throughput and a raw "split + parse f64" loop over
//! the same text as in-process baselines. Run: `cargo bench -p unigesture-motion`.

use std::hint::black_box;
use std::time::Instant;

use unigesture_motion::bvh::Bvh;
use unigesture_motion::skeleton::beat_bvh;

fn generated(target_bytes: usize) -> Bvh {
    let b = beat_bvh();
    let nch = b.num_channels();
    let base = b.frame(1).to_vec();
    let row_bytes = 11 * nch;
    let frames = target_bytes / row_bytes + 1;
    let mut motion = Vec::with_capacity(frames * nch);
    for f in 0..frames {
        let t = f as f64 / 120.0;
        for (c, v) in base.iter().enumerate() {
            motion.push(v + 20.0 * (t * (1.0 + c as f64 * 0.01)).sin());
        }
    }
    Bvh { joints: b.joints.clone(), frame_time: 1.0 / 120.0, frames, motion }
}

/// Best of `reps` timings, in seconds.
fn best<F: FnMut()>(reps: usize, mut f: F) -> f64 {
    (0..reps)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

fn main() {
    let bvh = generated(10 << 20);
    let text = bvh.to_bvh_string();
    let mb = text.len() as f64 / 1e6;
    let reps = 5;

    let t_parse = best(reps, || {
        let (b, w) = Bvh::parse(black_box(&text), "bench.bvh").unwrap();
        assert!(w.is_empty());
        black_box(b);
    });
    let t_write = best(reps, || {
        black_box(bvh.to_bvh_string());
    });
    let t_raw = best(reps, || {
        let mut s = 0.0f64;
        for tok in black_box(&text).split_ascii_whitespace() {
            if let Ok(v) = tok.parse::<f64>() {
                s += v;
            }
        }
        black_box(s);
    });

    println!("bvh_parse: {:.1} MB file, {} frames × {} channels", mb, bvh.frames, bvh.num_channels());
    println!("  parse  {:8.1} MB/s  ({:.1} ms)", mb / t_parse, t_parse * 1e3);
    println!("  write  {:8.1} MB/s  ({:.1} ms)", mb / t_write, t_write * 1e3);
    println!("  raw split+parse::<f64> baseline {:8.1} MB/s", mb / t_raw);
    println!("  parse / write speed ratio: {:.2}×; parse / raw baseline: {:.2}×", t_write / t_parse, t_raw / t_parse);
}
