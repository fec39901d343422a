//! The site that `scripts/build_web.sh` writes, in headless Chromium from a loopback server, as
//! a user meets it: the page loads the model, a WAV is chosen in the file input, the worker
//! animates it while the page shows progress, the viewer plays the result (the figure moves,
//! clocked by the audio), the download links hold the files, and the BVH behind its link equals
//! native generation on the same audio, seed and sampler (the page's default: the bundle's own, the
//! demo's distilled student). A file that is not audio gets a message.
//!
//! Needs the built site (`UNIGESTURE_WEB_SITE=DIR` after `scripts/build_web.sh DIR`; .ci/run
//! builds it) and Chromium: without them the test follows the skip rule (crates/testkit).

use std::time::Duration;

use unigesture_data::synth::{synth_take, SynthRules};
use unigesture_data::TakeId;
use unigesture_generate::{embedded, GenerateOptions};
use unigesture_testkit::browser::{changed_pixels, chromium, Browser};
use unigesture_testkit::serve::StaticServer;

const SITE_HOW: &str = "scripts/build_web.sh DIR, then UNIGESTURE_WEB_SITE=DIR (.ci/run does both)";

/// `#status`'s state and text once the state is one of `states` (at most `limit`).
fn wait_state(b: &mut Browser, limit: Duration, states: &[&str]) -> (String, String) {
    let list = serde_json::to_string(states).unwrap();
    let v = b.wait_for(
        limit,
        &format!("in state {states:?}"),
        &format!("(s => {list}.includes(s.dataset.state) ? [s.dataset.state, s.textContent] : null)(document.getElementById('status'))"),
    );
    (v[0].as_str().unwrap().to_string(), v[1].as_str().unwrap().to_string())
}

/// The viewer's `#status` text inside the page's iframe.
fn viewer_status(b: &mut Browser) -> String {
    let v = b.eval("(d => d && d.getElementById('status') ? d.getElementById('status').textContent : '')(document.getElementById('viewer').contentDocument)");
    v.as_str().unwrap_or_default().to_string()
}

/// Largest |Δ| over the motion channels of two BVH texts of the same skeleton and length.
fn bvh_max_diff(a: &str, b: &str) -> f64 {
    let (a, _) = unigesture_motion::Bvh::parse(a, "page.bvh").expect("the page's BVH parses");
    let (b, _) = unigesture_motion::Bvh::parse(b, "native.bvh").unwrap();
    assert_eq!((a.frames, a.motion.len()), (b.frames, b.motion.len()), "page and native BVH differ in size");
    a.motion.iter().zip(&b.motion).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

#[test]
fn the_page_animates_a_chosen_wav_as_native_generate_does() {
    let Some(site) = unigesture_testkit::env_file("UNIGESTURE_WEB_SITE", SITE_HOW) else { return };
    let Some(bin) = chromium() else { return };
    assert!(site.join("index.html").is_file() && site.join("unigesture_web_bg.wasm").is_file(), "{} is not a built site", site.display());
    let server = StaticServer::start(&site).unwrap();
    let d = tempfile::tempdir().unwrap();
    // 4 s of the synthetic corpus' speech (speaker 2, as `unigesture demo`), a WAV as a user has one
    let take = synth_take(&SynthRules::default(), &TakeId::new(2, "scott", 0, 1, 1), 4.0, 11);
    let wav_path = d.path().join("speech.wav");
    unigesture_audio::write_wav(&wav_path, &take.audio, 16).unwrap();
    let seed = 7u64;

    let mut b = Browser::open(&bin, &server.url("index.html"));
    let (state, text) = wait_state(&mut b, Duration::from_secs(60), &["ready", "error"]);
    assert_eq!(state, "ready", "the model did not load: {text}");
    assert!(text.contains("styles="), "{text}");
    // the page's own sampler (steps 0): the bundle's default, its distilled student
    let note = b.eval("document.getElementById('stepsnote').textContent");
    assert_eq!(note.as_str(), Some("(0: the model's own sampler, distilled)"), "{note}");
    b.eval(&format!("document.getElementById('seed').value = {seed}; 1"));
    b.set_files("#file", &[&wav_path]);
    // progress while it works: the bar's maximum becomes the clip's frame count
    let (state, text) = wait_state(&mut b, Duration::from_secs(120), &["done", "error"]);
    assert_eq!(state, "done", "{text}");
    assert!(text.starts_with("done frames=120 fps=30"), "{text}");
    let bar = b.eval("[document.getElementById('progress').value, document.getElementById('progress').max]");
    assert_eq!(bar, serde_json::json!([120, 120]), "progress bar at the end");

    // the download links, named after the file, hold the files
    let names = b.eval("[...document.querySelectorAll('#out a')].map(a => a.download)");
    assert_eq!(names, serde_json::json!(["speech.bvh", "speech_face.json", "speech_arkit.csv", "speech.glb", "speech.html"]));
    let fetch = |b: &mut Browser, name: &str, how: &str| {
        b.eval_async(&format!("fetch(document.querySelector('#out a[download=\"{name}\"]').href).then(r => r.{how}())"))
    };
    let bvh = fetch(&mut b, "speech.bvh", "text").as_str().unwrap().to_string();
    let face: serde_json::Value = serde_json::from_str(fetch(&mut b, "speech_face.json", "text").as_str().unwrap()).unwrap();
    assert!(face.is_object(), "face JSON");
    let glb_magic = b.eval_async(
        "fetch(document.querySelector('#out a[download=\"speech.glb\"]').href).then(r => r.arrayBuffer()).then(a => Array.from(new Uint8Array(a, 0, 4)))",
    );
    assert_eq!(glb_magic, serde_json::json!([103, 108, 84, 70]), "glb magic 'glTF'");

    // native generation on the same file and seed with its default sampler (style 0, the page's default)
    let (wav, _) = unigesture_audio::load_speech(&wav_path).unwrap();
    let g = embedded::demo_generator().unwrap();
    let opts = GenerateOptions { seed, ..g.default_options() };
    let gen = g.generate(&wav, &opts).unwrap();
    let [native_bvh, ..] = unigesture_web::files(&gen, &wav, "native").unwrap();
    let diff = bvh_max_diff(&bvh, std::str::from_utf8(&native_bvh).unwrap());
    // measured: max |Δ| 7e-6 (this 4 s take, DDIM-4) and 9e-6 (20 s, DDIM-10) over the BVH's channels: the 6 decimals
    // the BVH is written with plus float differences between wasm (no FMA, one thread) and
    // the native kernels
    eprintln!("page BVH vs native: max abs difference {diff:e}");
    assert!(diff < 1e-4, "page BVH differs from native generate by {diff}");

    // the viewer plays the result: the figure moves between two screenshots, clocked by the audio
    b.wait_for(Duration::from_secs(20), "showing the viewer", "(d => d && d.getElementById('status') && d.getElementById('status').dataset.ok === '1')(document.getElementById('viewer').contentDocument)");
    let frame = b.eval("(r => [r.left, r.top])(document.getElementById('viewer').getBoundingClientRect())");
    let (fx, fy) = (frame[0].as_f64().unwrap() as u32, frame[1].as_f64().unwrap() as u32);
    let fig = b.eval("(r => [r.left, r.top, r.right, r.bottom])(document.getElementById('viewer').contentDocument.getElementById('fig').getBoundingClientRect())");
    let c = |i: usize| fig[i].as_f64().unwrap().round() as u32;
    let rect = (fx + c(0), fy + c(1), fx + c(2), fy + c(3));
    let before = b.screenshot();
    assert!(viewer_status(&mut b).contains("clock=paused"));
    b.eval("document.getElementById('viewer').contentDocument.getElementById('play').click(); 1");
    b.wait_for(
        Duration::from_secs(20),
        "playing past 1 s",
        "(d => Number(d.getElementById('status').dataset.frame) >= 30)(document.getElementById('viewer').contentDocument)",
    );
    let after = b.screenshot();
    let status = viewer_status(&mut b);
    assert!(status.contains("clock=audio"), "the viewer should follow the audio: {status}");
    let moved = changed_pixels(&before, &after, rect);
    assert!(moved > 200, "only {moved} pixels of the figure changed after 1 s of playing");

    // a file that is not audio: a message, the page stays usable
    let txt = d.path().join("notes.txt");
    std::fs::write(&txt, "these are notes, not speech\n".repeat(40)).unwrap();
    b.set_files("#file", &[&txt]);
    let (state, text) = wait_state(&mut b, Duration::from_secs(30), &["error"]);
    assert_eq!(state, "error");
    assert!(text.contains("notes.txt is not audio this browser can decode"), "{text}");
    assert!(b.errors.is_empty(), "script errors on the page: {:#?}", b.errors);
}

#[test]
fn a_browser_without_wasm_simd_gets_a_message_not_a_frozen_page() {
    let Some(site) = unigesture_testkit::env_file("UNIGESTURE_WEB_SITE", SITE_HOW) else { return };
    let Some(bin) = chromium() else { return };
    let server = StaticServer::start(&site).unwrap();
    // a browser whose WebAssembly validator rejects SIMD instructions
    let no_simd = "WebAssembly.validate = () => false;";
    let mut b = Browser::open_with(&bin, &server.url("index.html"), Some(no_simd));
    let (state, text) = wait_state(&mut b, Duration::from_secs(20), &["ready", "error"]);
    assert_eq!(state, "error");
    assert!(text.contains("lacks WebAssembly SIMD"), "{text}");
    assert!(b.errors.is_empty(), "script errors on the page: {:#?}", b.errors);
}
