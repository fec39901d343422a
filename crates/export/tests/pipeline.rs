//! `write_outputs` on the real BEAT skeleton with a moving body, ARKit face and audio; every
//! file read back by the project's readers and, where installed, an independent program.

mod common;

use std::path::PathBuf;

use common::*;
use unigesture_audio::Waveform;
use unigesture_export::{read_npz, write_outputs, Animation, NpyData, OutputOptions, PreviewKind};
use unigesture_face::{FaceAnim, ARKIT_51};
use unigesture_motion::rotation::{axis_rotation, mat_mul, IDENTITY};
use unigesture_motion::{beat_bvh, BodyMotion, Bvh, Skeleton};

const FRAMES: usize = 60;

fn motion(skel: &Skeleton) -> BodyMotion {
    let nj = skel.num_joints();
    let moving = |name: &str| skel.joint_index(name).unwrap();
    let (ra, rf, head, spine, la) = (moving("RightArm"), moving("RightForeArm"), moving("Head"), moving("Spine"), moving("LeftArm"));
    let mut root = Vec::new();
    let mut rotations = Vec::new();
    for f in 0..FRAMES {
        let t = f as f64 / 30.0;
        root.push([2.0 * t, 100.0, 5.0 * t]);
        for j in 0..nj {
            let m = if j == ra {
                axis_rotation(2, 1.2 * (2.5 * t).sin())
            } else if j == rf {
                axis_rotation(1, 0.9 * (3.0 * t).sin())
            } else if j == la {
                axis_rotation(0, 0.6 * (2.0 * t).cos())
            } else if j == head {
                mat_mul(&axis_rotation(1, 0.4 * (1.5 * t).sin()), &axis_rotation(0, 0.2))
            } else if j == spine {
                axis_rotation(1, 0.15 * t)
            } else {
                IDENTITY
            };
            rotations.push(m);
        }
    }
    BodyMotion { fps: 30.0, root, rotations, joints: nj, origin: [10.0, -20.0] }
}

fn face() -> FaceAnim {
    let mut f = FaceAnim::zeros(&ARKIT_51, FRAMES, 30.0);
    for k in 0..FRAMES {
        let t = k as f32 / 30.0;
        for (i, n) in ARKIT_51.iter().enumerate() {
            let v = match *n {
                "jawOpen" => 0.5 + 0.5 * (6.0 * t).sin(),
                "eyeBlinkLeft" | "eyeBlinkRight" => {
                    if (t * 1.3).fract() < 0.12 {
                        1.0
                    } else {
                        0.0
                    }
                }
                _ => 0.1 * ((i as f32 + t * 3.0).sin() * 0.5 + 0.5),
            };
            f.weights[k * ARKIT_51.len() + i] = v;
        }
    }
    f
}

struct Setup {
    dir: tempfile::TempDir,
    template: Bvh,
    body: BodyMotion,
    face: FaceAnim,
    audio: Waveform,
}

fn setup() -> Setup {
    let template = beat_bvh();
    let skel = Skeleton::from_bvh(&template);
    let audio = Waveform::new((0..32000).map(|i| 0.3 * (i as f32 * 0.07).sin() * ((i / 4000) % 2) as f32).collect(), 16000);
    Setup { dir: tmp(), body: motion(&skel), face: face(), template, audio }
}

fn run(s: &Setup, preview: Option<PreviewKind>) -> Vec<PathBuf> {
    let anim = Animation {
        template: &s.template,
        body: &s.body,
        face: Some(&s.face),
        audio: Some(&s.audio),
        meta: serde_json::json!({"model": "test-model", "seed": 7, "timings_s": {"total": 1.5}}),
    };
    let opts = OutputOptions { preview, ..Default::default() };
    let files = write_outputs(s.dir.path(), "take", &anim, &opts).unwrap();
    if let Ok(keep) = std::env::var("UNIGESTURE_KEEP_SHOTS") {
        for f in &files {
            std::fs::copy(f, std::path::Path::new(&keep).join(f.file_name().unwrap())).unwrap();
        }
    }
    files
}

#[test]
fn writes_every_output_and_each_reads_back() {
    let s = setup();
    let files = run(&s, Some(PreviewKind::Gif));
    let names: Vec<String> = files.iter().map(|p| p.file_name().unwrap().to_string_lossy().into_owned()).collect();
    assert_eq!(
        names,
        ["take.bvh", "take_face.json", "take_arkit.csv", "take.glb", "take.npz", "take.html", "take_preview.gif", "take_meta.json"]
    );
    let leftovers: Vec<_> = std::fs::read_dir(s.dir.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with('.'))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
    let p = |n: &str| s.dir.path().join(n);

    // BVH: our reader, then assimp
    let (bvh, _) = Bvh::read(p("take.bvh")).unwrap();
    assert_eq!((bvh.frames, bvh.joints.len()), (FRAMES, 75));
    let back = BodyMotion::from_bvh(&bvh, 30.0).unwrap();
    let err = back
        .rotations
        .iter()
        .zip(&s.body.rotations)
        .flat_map(|(a, b)| a.iter().flatten().zip(b.iter().flatten()).map(|(x, y)| (x - y).abs()))
        .fold(0.0, f64::max);
    assert!(err < 1e-4, "BVH rotations round trip within {err}");
    if let Some(info) = assimp_info(&p("take.bvh")) {
        assert_eq!(assimp_count(&info, "Animations"), 1, "{info}");
        assert!(assimp_count(&info, "Nodes") >= 75, "{info}");
        assert_eq!(assimp_count(&info, "Animation Channels"), 75, "{info}");
        for joint in ["Hips", "Spine3", "RightForeArm", "LeftHandThumb3", "Head"] {
            assert!(info.contains(joint), "assimp hierarchy lacks {joint}:\n{info}");
        }
    }

    // face JSON and Live Link CSV: the face crate's readers
    let fj = unigesture_face::read_beat_json(p("take_face.json")).unwrap();
    assert_eq!(fj.names, s.face.names);
    assert!(fj.weights.iter().zip(&s.face.weights).all(|(a, b)| (a - b).abs() < 1e-5));
    let (csv, head) = unigesture_face::read_arkit_csv(p("take_arkit.csv"), 30.0).unwrap();
    assert_eq!(csv.frames, FRAMES);
    let jaw = csv.index_of("jawOpen").unwrap();
    assert!((csv.frame(10)[jaw] - s.face.frame(10)[s.face.index_of("jawOpen").unwrap()]).abs() < 1e-5);
    assert_ne!(head[0], head[20], "head yaw follows the Head joint");
    assert!(head[0][1].abs() > 0.1, "head pitch 0.2 rad at frame 0, got {:?}", head[0]);

    // glTF: validator, gltf crate (positions = motion crate's FK), assimp
    let glb = std::fs::read(p("take.glb")).unwrap();
    assert_valid_gltf(&p("take.glb"));
    let anim = Animation { template: &s.template, body: &s.body, face: Some(&s.face), audio: None, meta: serde_json::Value::Null };
    let clip = anim.to_clip(100.0).unwrap();
    check_glb_reads_back(&clip, &glb);
    if let Some(info) = assimp_info(&p("take.glb")) {
        assert_eq!(assimp_count(&info, "Animations"), 1, "{info}");
        assert!(assimp_count(&info, "Bones") > 0, "{info}");
    }

    // npz: our reader and numpy
    let z = read_npz(&p("take.npz")).unwrap();
    assert_eq!(z["positions"].shape, [FRAMES, 75, 3]);
    assert_eq!(z["body_features"].shape, [FRAMES, 453]);
    assert_eq!(z["rotations"].shape, [FRAMES, 75, 3, 3]);
    assert_eq!(z["face_weights"].shape, [FRAMES, 51]);
    let NpyData::F32(feat) = &z["body_features"].data else { panic!("f32 features") };
    assert_eq!(feat, &s.body.to_features());
    let NpyData::Str(names) = &z["joint_names"].data else { panic!("names") };
    assert_eq!(names[0], "Hips");
    if let Some(np) = numpy_summary(&p("take.npz")) {
        assert_eq!(np["positions"]["shape"], serde_json::json!([FRAMES, 75, 3]));
        assert_eq!(np["face_names"]["first"], "browDownLeft");
        assert_eq!(np["parents"]["first"], -1);
        let NpyData::F32(pos) = &z["positions"].data else { panic!() };
        let sum: f64 = pos.iter().map(|&v| v as f64).sum();
        assert!((np["positions"]["sum"].as_f64().unwrap() - sum).abs() < 1e-6 * sum.abs().max(1.0));
    }

    // preview GIF: 2 s at 15 fps, moving
    let gif_bytes = std::fs::read(p("take_preview.gif")).unwrap();
    let mut o = gif::DecodeOptions::new();
    o.set_color_output(gif::ColorOutput::Indexed);
    let mut d = o.read_info(&gif_bytes[..]).unwrap();
    let mut frames = Vec::new();
    while let Some(f) = d.read_next_frame().unwrap() {
        frames.push(f.buffer.to_vec());
    }
    assert_eq!(frames.len(), 30);
    assert_ne!(frames[0], frames[15]);

    // metadata
    let meta: serde_json::Value = serde_json::from_slice(&std::fs::read(p("take_meta.json")).unwrap()).unwrap();
    assert_eq!(meta["model"], "test-model");
    assert_eq!(meta["seed"], 7);
    assert_eq!(meta["export"]["frames"], FRAMES);
    assert_eq!(meta["export"]["files"].as_array().unwrap().len(), 8);
    assert_eq!(meta["export"]["audio"]["sample_rate"], 16000);

    // HTML viewer in Chromium
    check_html_in_chromium(&p("take.html"), 0.3, 1.5, 30.0);
}

#[test]
fn png_preview_and_mismatched_input_is_an_error() {
    let s = setup();
    let files = run(&s, Some(PreviewKind::Png));
    let png_path = files.iter().find(|f| f.extension().is_some_and(|e| e == "png")).unwrap();
    let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(png_path).unwrap()));
    let r = dec.read_info().unwrap();
    assert_eq!((r.info().width, r.info().height), (6 * 160, 2 * 240));

    let mut short = s.body.clone();
    short.rotations.pop();
    let anim = Animation { template: &s.template, body: &short, face: None, audio: None, meta: serde_json::Value::Null };
    let e = write_outputs(s.dir.path(), "bad", &anim, &OutputOptions::default()).unwrap_err().to_string();
    assert!(e.contains("rotations"), "{e}");
    let anim = Animation { template: &s.template, body: &s.body, face: None, audio: None, meta: serde_json::Value::Null };
    let e = write_outputs(s.dir.path(), "../x", &anim, &OutputOptions::default()).unwrap_err().to_string();
    assert!(e.contains("../x"), "{e}");
    assert!(!s.dir.path().join("bad.bvh").exists(), "nothing written for bad input");
}
