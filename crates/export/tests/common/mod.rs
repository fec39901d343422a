//! Helpers shared by the tests: each output read back by an independent program: the Khronos glTF validator (npm
//! `gltf-validator` in tests/js, `npm ci` there), the `gltf` crate, assimp (`assimp-utils`),
//! NumPy, and headless Chromium. A test whose tool is absent follows the workspace's skip rule
//! (crates/testkit: `SKIP <test>: <why>`, a failure under `CI=true` or `UNIGESTURE_REQUIRE_TOOLS=1`).

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

use unigesture_export::{fixture, Clip};
// Headless Chromium (binary, flags, the DevTools-driven `Browser`, screenshots' pixels).
pub use unigesture_testkit::browser::*;

/// A tool is missing: the workspace's skip rule ([`unigesture_testkit::missing`]).
#[track_caller]
pub fn skip(msg: &str) {
    unigesture_testkit::missing(msg);
}

pub fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

fn js_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/js")
}

fn have(cmd: &str) -> bool {
    Command::new(cmd).arg("--version").output().is_ok()
}

/// Run the Khronos validator on `file`; `None` (with a message) when it is not installed.
pub fn khronos_report(file: &Path) -> Option<serde_json::Value> {
    if !js_dir().join("node_modules/gltf-validator").is_dir() || !have("node") {
        skip("glTF validator not installed (run `npm ci` in crates/export/tests/js; needs node)");
        return None;
    }
    let out = Command::new("node").arg(js_dir().join("validate.js")).arg(file).output().unwrap();
    assert!(out.status.success(), "validator failed: {}", String::from_utf8_lossy(&out.stderr));
    Some(serde_json::from_slice(&out.stdout).unwrap())
}

pub fn assert_valid_gltf(file: &Path) {
    if let Some(r) = khronos_report(file) {
        let issues = &r["issues"];
        let msgs = issues["messages"].as_array().unwrap();
        eprintln!(
            "validator {}: {} errors, {} warnings, {} infos, {} hints",
            file.display(),
            issues["numErrors"],
            issues["numWarnings"],
            issues["numInfos"],
            issues["numHints"]
        );
        for m in msgs {
            eprintln!("validator: {} {} at {}", m["code"], m["message"], m["pointer"]);
        }
        assert_eq!(issues["numErrors"], 0, "validator errors: {msgs:?}");
        assert_eq!(issues["numWarnings"], 0, "validator warnings: {msgs:?}");
    }
}

/// Global joint positions (metres) at keyframe `f` from the parsed glTF alone: the animation
/// channels' output values composed down the node hierarchy.
fn gltf_positions_at(doc: &gltf::Document, blob: &[u8], f: usize) -> Vec<(String, [f32; 3])> {
    let n = doc.nodes().count();
    let mut t: Vec<[f32; 3]> = doc.nodes().map(|nd| nd.transform().decomposed().0).collect();
    let mut r: Vec<[f32; 4]> = doc.nodes().map(|nd| nd.transform().decomposed().1).collect();
    let anim = doc.animations().next().expect("one animation");
    for ch in anim.channels() {
        let reader = ch.reader(|_| Some(blob));
        let node = ch.target().node().index();
        match reader.read_outputs().unwrap() {
            gltf::animation::util::ReadOutputs::Translations(mut it) => t[node] = it.nth(f).unwrap(),
            gltf::animation::util::ReadOutputs::Rotations(it) => r[node] = it.into_f32().nth(f).unwrap(),
            _ => {}
        }
    }
    let mut parent = vec![None; n];
    for nd in doc.nodes() {
        for c in nd.children() {
            parent[c.index()] = Some(nd.index());
        }
    }
    // node indices are parents-first for the joints (as written); resolve recursively anyway
    fn global(i: usize, parent: &[Option<usize>], t: &[[f32; 3]], r: &[[f32; 4]]) -> ([f32; 3], [f32; 4]) {
        match parent[i] {
            None => (t[i], r[i]),
            Some(p) => {
                let (pt, pr) = global(p, parent, t, r);
                let o = fixture::quat::rotate(pr, t[i]);
                ([pt[0] + o[0], pt[1] + o[1], pt[2] + o[2]], fixture::quat::mul(pr, r[i]))
            }
        }
    }
    doc.skins().next().unwrap().joints().map(|j| (j.name().unwrap().to_string(), global(j.index(), &parent, &t, &r).0)).collect()
}

/// The .glb parsed by the `gltf` crate has the clip's joints, and its animation reproduces the
/// clip's global joint positions at several keyframes.
pub fn check_glb_reads_back(clip: &Clip, bytes: &[u8]) {
    let g = gltf::Gltf::from_slice(bytes).expect("gltf crate parses the .glb");
    let blob = g.blob.clone().expect("GLB binary chunk");
    let doc = g.document;
    let skin = doc.skins().next().unwrap();
    assert_eq!(skin.joints().count(), clip.joints());
    let names: Vec<String> = skin.joints().map(|j| j.name().unwrap().to_string()).collect();
    assert_eq!(names, clip.joint_names);
    // the bind pose (node transforms without animation) is what the inverse bind matrices invert
    let ibm: Vec<[[f32; 4]; 4]> = skin.reader(|_| Some(&blob[..])).read_inverse_bind_matrices().unwrap().collect();
    let mut rest = vec![[0.0f32; 3]; doc.nodes().count()];
    let mut stack: Vec<(usize, [f32; 3])> = doc.scenes().next().unwrap().nodes().map(|n| (n.index(), [0.0; 3])).collect();
    while let Some((i, base)) = stack.pop() {
        let nd = doc.nodes().nth(i).unwrap();
        let (t, r, _) = nd.transform().decomposed();
        assert_eq!(r, [0.0, 0.0, 0.0, 1.0], "rest rotations are identity");
        rest[i] = [base[0] + t[0], base[1] + t[1], base[2] + t[2]];
        stack.extend(nd.children().map(|c| (c.index(), rest[i])));
    }
    for (k, j) in skin.joints().enumerate() {
        let m = ibm[k];
        for c in 0..3 {
            assert!((m[3][c] + rest[j.index()][c]).abs() < 1e-5, "inverse bind matrix of {:?} does not undo its rest position", j.name());
        }
    }
    let anim = doc.animations().next().unwrap();
    let face_channels = usize::from(clip.face.is_some());
    assert_eq!(anim.channels().count(), 1 + clip.joints() + face_channels);
    let s = 1.0 / clip.units_per_meter;
    let mut worst = 0.0f32;
    for f in [0, clip.frames() / 2, clip.frames() - 1] {
        let got = gltf_positions_at(&doc, &blob, f);
        for (j, (_, p)) in got.iter().enumerate() {
            let want = clip.frame_positions(f)[j];
            for c in 0..3 {
                worst = worst.max((p[c] - want[c] * s).abs());
            }
        }
    }
    assert!(worst < 1e-4, "glTF joint positions differ from the clip's by up to {worst} m");
    if let Some(face) = &clip.face {
        let mesh = doc.meshes().find(|m| m.name() == Some("Face")).expect("face mesh");
        let prim = mesh.primitives().next().unwrap();
        assert_eq!(prim.morph_targets().count(), face.names.len());
        let extras: serde_json::Value = serde_json::from_str(mesh.extras().as_ref().unwrap().get()).unwrap();
        assert_eq!(extras["targetNames"], serde_json::json!(face.names));
        let ch = anim.channels().find(|c| c.target().property() == gltf::animation::Property::MorphTargetWeights).unwrap();
        let reader = ch.reader(|_| Some(&blob[..]));
        let w: Vec<f32> = match reader.read_outputs().unwrap() {
            gltf::animation::util::ReadOutputs::MorphTargetWeights(it) => it.into_f32().collect(),
            _ => panic!("weights channel"),
        };
        assert_eq!(w, face.weights);
    }
}

/// `assimp info FILE` succeeds; its summary printed (None when assimp is absent).
pub fn assimp_info(file: &Path) -> Option<String> {
    if Command::new("assimp").arg("version").output().is_err() {
        skip("assimp not installed (apt-get install -y assimp-utils)");
        return None;
    }
    let out = Command::new("assimp").arg("info").arg(file).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(out.status.success(), "assimp info {} failed: {}{}", file.display(), text, String::from_utf8_lossy(&out.stderr));
    Some(text)
}

/// The number after `key:` in assimp's summary.
pub fn assimp_count(info: &str, key: &str) -> usize {
    let line = info.lines().find(|l| l.trim_start().starts_with(key)).unwrap_or_else(|| panic!("no '{key}' in assimp output:\n{info}"));
    line.split(':').nth(1).unwrap().trim().parse().unwrap()
}

/// A Python with NumPy: $UNIGESTURE_PYTHON, else python3 on the PATH, else Debian's /usr/bin/python3.
pub fn numpy_python() -> Option<String> {
    let cands = std::env::var("UNIGESTURE_PYTHON").into_iter().chain(["python3".to_string(), "/usr/bin/python3".to_string()]);
    for py in cands {
        if Command::new(&py).args(["-c", "import numpy"]).output().is_ok_and(|o| o.status.success()) {
            return Some(py);
        }
    }
    skip("no python3 with numpy (apt-get install -y python3-numpy, or set UNIGESTURE_PYTHON)");
    None
}

/// Load `file` with numpy (allow_pickle=False) and return {name: {shape, dtype, sum, first}}.
pub fn numpy_summary(file: &Path) -> Option<serde_json::Value> {
    let py = numpy_python()?;
    let script = r#"
import json, sys, numpy as np
z = np.load(sys.argv[1], allow_pickle=False)
out = {}
for k in z.files:
    a = z[k]
    num = a.dtype.kind in "fi"
    out[k] = {"shape": list(a.shape), "dtype": a.dtype.str,
              "sum": float(a.astype(np.float64).sum()) if num else None,
              "first": (a.reshape(-1)[0].item() if a.size else None)}
print(json.dumps(out))
"#;
    let out = Command::new(py).args(["-c", script]).arg(file).output().unwrap();
    assert!(out.status.success(), "numpy failed on {}: {}", file.display(), String::from_utf8_lossy(&out.stderr));
    Some(serde_json::from_slice(&out.stdout).unwrap())
}

pub fn chromium_run(bin: &Path, extra: &[String], url: &str) -> std::process::Output {
    let profile = tmp();
    let mut cmd = Command::new(bin);
    cmd.args(CHROMIUM_FLAGS)
        .args(["--virtual-time-budget=3000", "--enable-logging=stderr", "--v=0"])
        .arg(format!("--user-data-dir={}", profile.path().display()))
        .args(extra)
        .arg(url);
    let out = cmd.output().unwrap();
    assert!(out.status.success(), "chromium failed: {}", String::from_utf8_lossy(&out.stderr));
    out
}

/// Console messages Chromium logged at error level or uncaught exceptions.
fn console_errors(stderr: &str) -> Vec<String> {
    stderr
        .lines()
        .filter(|l| l.contains("CONSOLE") || l.contains("Uncaught"))
        .filter(|l| l.contains("Uncaught") || l.contains("ERROR") || l.contains("error"))
        .map(str::to_string)
        .collect()
}

fn decode_png_rgb(p: &Path) -> (u32, u32, Vec<u8>) {
    decode_png_rgb_bytes(&std::fs::read(p).unwrap())
}

/// Load the page at `t0`, `t1` and `t0` again, screenshot each, and check: the page drew without
/// errors, the figure moved between `t0` and `t1`, and the two loads at `t0` are the same
/// picture (what a seek shows depends on the time asked for, not on load timing).
pub fn check_html_in_chromium(page: &Path, t0: f32, t1: f32, fps: f32) {
    let Some(bin) = chromium() else { return };
    let d = tmp();
    let url = |t: f32| format!("file://{}?t={t}", page.display());
    let mut shots = Vec::new();
    for (i, t) in [t0, t1, t0].into_iter().enumerate() {
        let shot = d.path().join(format!("shot{i}.png"));
        let out = chromium_run(&bin, &[format!("--screenshot={}", shot.display())], &url(t));
        let errs = console_errors(&String::from_utf8_lossy(&out.stderr));
        assert!(errs.is_empty(), "console errors at t={t}: {errs:#?}");
        if let Ok(keep) = std::env::var("UNIGESTURE_KEEP_SHOTS") {
            std::fs::copy(&shot, Path::new(&keep).join(format!("{}_{i}.png", page.file_stem().unwrap().to_string_lossy()))).unwrap();
        }
        shots.push(decode_png_rgb(&shot));
    }
    assert_eq!((shots[0].0, shots[0].1), (900, 700));
    // the figure canvas: 560×520 at (8, ~38) under the header
    let fig = changed_pixels(&shots[0], &shots[1], (8, 40, 568, 555));
    assert!(fig > 200, "only {fig} pixels of the figure changed between t={t0} and t={t1}");
    assert_eq!((shots[2].0, shots[2].1), (900, 700));
    let same = changed_pixels(&shots[0], &shots[2], (0, 0, 900, 700));
    assert_eq!(same, 0, "{same} pixels differ between two loads at t={t0}");
    let (frame, clock) = page_status(&bin, &url(t1));
    assert_eq!(frame, (t1 * fps + 1e-4).floor() as usize, "seek to t={t1} shows frame {frame}");
    assert_eq!(clock, "paused");
}

/// Load `url`, let it run ~3 s of virtual time, and return the frame and clock the page's
/// `#status` reports (panics on a page error).
pub fn page_status(bin: &Path, url: &str) -> (usize, String) {
    let out = chromium_run(bin, &["--dump-dom".to_string()], url);
    let errs = console_errors(&String::from_utf8_lossy(&out.stderr));
    assert!(errs.is_empty(), "console errors at {url}: {errs:#?}");
    let dom = String::from_utf8_lossy(&out.stdout);
    let status = dom.split("id=\"status\"").nth(1).expect("status element in the DOM");
    let status = &status[..status.find("</pre>").unwrap()];
    assert!(status.contains("data-ok=\"1\"") && status.contains("ok frame="), "page status: {status}");
    let field = |k: &str| status.split(k).nth(1).unwrap().split([' ', '<']).next().unwrap().to_string();
    (field("ok frame=").parse().unwrap(), field("clock="))
}
