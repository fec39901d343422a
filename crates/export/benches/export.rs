//! Time of each writer on a 60 s BEAT-skeleton clip (30 fps, 75 joints, 51 face channels,
//! 16 kHz audio), printed as a ratio to the baseline measured in the same process: the motion
//! crate's BVH text for the same clip. Run: `cargo bench -p unigesture-export`.

use std::hint::black_box;
use std::time::Instant;

use unigesture_audio::Waveform;
use unigesture_export::{animated_gif, contact_sheet_png, glb_bytes, html_bytes, npz_bytes, Animation, PreviewOptions};
use unigesture_face::{FaceAnim, ARKIT_51};
use unigesture_motion::rotation::axis_rotation;
use unigesture_motion::{beat_bvh, BodyMotion, Skeleton};

fn best_of<T>(n: usize, mut f: impl FnMut() -> T) -> f64 {
    (0..n)
        .map(|_| {
            let t = Instant::now();
            black_box(f());
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

fn main() {
    let frames = 1800;
    let template = beat_bvh();
    let skel = Skeleton::from_bvh(&template);
    let nj = skel.num_joints();
    let mut rotations = Vec::with_capacity(frames * nj);
    for f in 0..frames {
        for j in 0..nj {
            rotations.push(axis_rotation(j % 3, 0.3 * ((f as f64) * 0.05 + j as f64).sin()));
        }
    }
    let body = BodyMotion {
        fps: 30.0,
        root: (0..frames).map(|f| [0.0, 100.0, f as f64 * 0.01]).collect(),
        rotations,
        joints: nj,
        origin: [0.0; 2],
    };
    let mut face = FaceAnim::zeros(&ARKIT_51, frames, 30.0);
    face.weights.iter_mut().enumerate().for_each(|(i, w)| *w = ((i as f32) * 0.01).sin().abs());
    let audio = Waveform::new((0..60 * 16000).map(|i| (i as f32 * 0.01).sin() * 0.2).collect(), 16000);
    let anim = Animation { template: &template, body: &body, face: Some(&face), audio: Some(&audio), meta: serde_json::Value::Null };

    let base = best_of(3, || body.to_bvh(&template).unwrap().to_bvh_string());
    println!("baseline: BVH text of 60 s = {:.1} ms (1.00)", base * 1e3);
    let clip_t = best_of(3, || anim.to_clip(100.0).unwrap());
    let clip = anim.to_clip(100.0).unwrap();
    let o = PreviewOptions::default();
    let rows: Vec<(&str, f64)> = vec![
        ("to_clip (FK + quaternions)", clip_t),
        ("glb", best_of(3, || glb_bytes(&clip).unwrap())),
        ("npz", best_of(3, || npz_bytes(&anim.npz_arrays(&clip)).unwrap())),
        ("html (with audio)", best_of(3, || html_bytes(&clip, Some(&audio), "bench").unwrap())),
        ("png contact sheet", best_of(3, || contact_sheet_png(&clip, &o).unwrap())),
        ("gif (15 fps)", best_of(1, || animated_gif(&clip, &o).unwrap())),
    ];
    for (name, t) in rows {
        println!("{name:<28} {:>8.1} ms  {:>6.2}x baseline  {:>8.0}x real time", t * 1e3, t / base, 60.0 / t);
    }
}
