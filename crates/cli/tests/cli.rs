//! The `unigesture` binary end to end, every subcommand: `--help`, exit codes (0 success, 1 an
//! error printed as `error: …`, 2 a command-line usage error), and what the messages say for a
//! missing file, a corrupt BVH, a file that is not audio, an MP3 named `.wav`, an unknown style,
//! a checkpoint of the wrong shape and an existing run folder without `--resume`. No command
//! may panic. Inputs are small and generated (`unigesture synth`, 3-s takes; tiny configs,
//! one training step; one DDIM step), so the whole file runs in seconds.

use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

const SUBCOMMANDS: [&str; 12] =
    ["demo", "generate", "live", "index", "synth", "inspect", "features", "prepare", "train", "eval", "metrics", "lipsync"];
const TRAIN_SUBCOMMANDS: [&str; 8] = ["face", "body", "vqvae", "fgd", "all", "bundle", "rollouts", "config"];

/// What one run of the binary did.
#[derive(Debug)]
struct Run {
    code: i32,
    stdout: String,
    stderr: String,
}

/// Shared inputs, made once per test process: a corpus of 2 speakers × 6 takes × 3 s (two test
/// takes per speaker: neutral and anger), its training cache, a copy of the demo bundle, one take's speech. They
/// live in `CARGO_TARGET_TMPDIR/cli-<pid>` (a static is never dropped, so each process removes
/// the folders of earlier processes that have exited).
struct Fixture {
    dir: Folder,
    corpus: PathBuf,
    cache: PathBuf,
    bundle: PathBuf,
    speech: PathBuf,
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let dir = Folder::for_this_process();
        let corpus = dir.path().join("corpus");
        let cache = dir.path().join("cache");
        ok(&cli_in(dir.path(), ["synth", "--out", s(&corpus), "--speakers", "2", "--takes", "6", "--seconds", "3"]));
        ok(&cli_in(dir.path(), ["prepare", "--data", s(&corpus), "--out", s(&cache), "--quiet", "--jobs", "2"]));
        let bundle = dir.path().join("demo-bundle");
        copy_dir(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/demo/bundle"), &bundle);
        let speech = corpus.join("2/2_scott_0_1_1.wav");
        assert!(speech.is_file());
        Fixture { dir, corpus, cache, bundle, speech }
    })
}

struct Folder(PathBuf);

impl Folder {
    fn for_this_process() -> Folder {
        let root = Path::new(env!("CARGO_TARGET_TMPDIR"));
        if let Ok(entries) = std::fs::read_dir(root) {
            for e in entries.flatten() {
                let name = e.file_name().to_string_lossy().into_owned();
                let pid = name.strip_prefix("cli-").and_then(|p| p.parse::<u32>().ok());
                if pid.is_some_and(|p| {
                    p != std::process::id() && Path::new("/proc/self").exists() && !Path::new(&format!("/proc/{p}")).exists()
                }) {
                    let _ = std::fs::remove_dir_all(e.path());
                }
            }
        }
        let dir = root.join(format!("cli-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Folder(dir)
    }
    fn path(&self) -> &Path {
        &self.0
    }
}

fn s(p: &Path) -> &str {
    p.to_str().expect("temp paths are UTF-8")
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap_or_else(|e| panic!("{}: {e}", from.display())) {
        let e = e.unwrap();
        let dst = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &dst);
        } else {
            std::fs::copy(e.path(), dst).unwrap();
        }
    }
}

/// Run the binary in `cwd` (the demo bundle's extraction cache under the fixture's folder).
fn cli_in<I, A>(cwd: &Path, args: I) -> Run
where
    I: IntoIterator<Item = A>,
    A: AsRef<OsStr>,
{
    let args: Vec<std::ffi::OsString> = args.into_iter().map(|a| a.as_ref().to_owned()).collect();
    let out = Command::new(env!("CARGO_BIN_EXE_unigesture"))
        .args(&args)
        .current_dir(cwd)
        .env("UNIGESTURE_CACHE", cwd.join(".unigesture-cache"))
        .env_remove("RUST_BACKTRACE")
        .output()
        .unwrap();
    let run = Run {
        code: out.status.code().unwrap_or(-1),
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    };
    assert!(!run.stderr.contains("panicked"), "unigesture {args:?} panicked:\n{}", run.stderr);
    assert!(run.code >= 0, "unigesture {args:?} was killed: {run:?}");
    run
}

/// Run the binary in a fresh folder of its own under the fixture's.
fn cli<I, A>(args: I) -> Run
where
    I: IntoIterator<Item = A>,
    A: AsRef<OsStr>,
{
    cli_in(fixture().dir.path(), args)
}

#[track_caller]
fn ok(r: &Run) -> &Run {
    assert_eq!(r.code, 0, "expected success:\n{}\n{}", r.stdout, r.stderr);
    r
}

/// Exit code 1 and one `error: …` message that contains every needle.
#[track_caller]
fn fails(r: &Run, needles: &[&str]) {
    assert_eq!(r.code, 1, "expected exit code 1:\nstdout: {}\nstderr: {}", r.stdout, r.stderr);
    let at = if r.stderr.starts_with("error: ") { Some(0) } else { r.stderr.find("\nerror: ").map(|i| i + 1) };
    let err = &r.stderr[at.unwrap_or_else(|| panic!("no line starting `error: ` in stderr: {}", r.stderr))..];
    for n in needles {
        assert!(err.contains(n), "the error does not say {n:?}:\n{}", r.stderr);
    }
}

fn tmp() -> tempfile::TempDir {
    tempfile::tempdir_in(fixture().dir.path()).unwrap()
}

fn files_in(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = match std::fs::read_dir(dir) {
        Ok(rd) => rd.map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect(),
        Err(_) => Vec::new(),
    };
    v.sort();
    v
}

#[test]
fn help_of_every_subcommand() {
    let top = cli(["--help"]);
    ok(&top);
    for sub in SUBCOMMANDS {
        assert!(top.stdout.contains(&format!("  {sub} ")), "`unigesture --help` lists {sub}:\n{}", top.stdout);
        let r = cli([sub, "--help"]);
        ok(&r);
        assert!(r.stdout.contains(&format!("Usage: unigesture {sub}")), "{sub} --help:\n{}", r.stdout);
    }
    let train = cli(["train", "--help"]);
    for sub in TRAIN_SUBCOMMANDS {
        assert!(train.stdout.contains(&format!("  {sub} ")), "`train --help` lists {sub}:\n{}", train.stdout);
        let r = cli(["train", sub, "--help"]);
        ok(&r);
        assert!(r.stdout.contains(&format!("Usage: unigesture train {sub}")), "train {sub} --help:\n{}", r.stdout);
    }
    let v = cli(["--version"]);
    assert!(ok(&v).stdout.starts_with("unigesture "), "{}", v.stdout);
    // Usage errors: exit code 2 and clap's usage line.
    for args in [&[][..], &["no-such-command"][..], &["generate"][..], &["generate", "--audio", "a.wav", "--out", "o", "--bogus"][..]] {
        let r = cli(args);
        assert_eq!(r.code, 2, "{args:?}: {r:?}");
        assert!(r.stderr.contains("Usage: unigesture"), "{args:?}: {}", r.stderr);
    }
}

#[test]
fn missing_inputs_are_named() {
    let f = fixture();
    let gone = f.dir.path().join("no-such-dir");
    let g = |name: &str| gone.join(name).to_str().unwrap().to_string();
    let nofile = "No such file";
    let cases: Vec<(Vec<String>, Vec<String>)> = vec![
        (vec!["generate".into(), "--audio".into(), g("talk.wav"), "--out".into(), g("out")], vec![g("talk.wav"), nofile.into()]),
        (vec!["inspect".into(), g("take.bvh")], vec![g("take.bvh"), nofile.into()]),
        (vec!["features".into(), g("talk.wav"), "--out".into(), g("f.safetensors")], vec![g("talk.wav"), nofile.into()]),
        (vec!["index".into(), g("beat")], vec![g("beat"), nofile.into()]),
        (vec!["prepare".into(), "--data".into(), g("beat"), "--out".into(), g("cache")], vec![g("beat"), nofile.into()]),
        (
            vec!["train".into(), "face".into(), "--cache".into(), g("cache"), "--config".into(), "tiny".into(), "--out".into(), g("run")],
            vec![g("cache"), "not a prepared cache".into()],
        ),
        (
            vec![
                "train".into(),
                "body".into(),
                "--cache".into(),
                s(&f.cache).into(),
                "--config".into(),
                g("body.json"),
                "--out".into(),
                g("run"),
            ],
            vec![g("body.json"), "no such file".into(), "`paper` and `tiny`".into()],
        ),
        (
            vec![
                "train".into(),
                "face".into(),
                "--cache".into(),
                s(&f.cache).into(),
                "--config".into(),
                "huge".into(),
                "--out".into(),
                g("run"),
            ],
            vec!["--config huge".into(), "not a preset".into()],
        ),
        (
            vec![
                "train".into(),
                "bundle".into(),
                "--face".into(),
                g("face"),
                "--body".into(),
                g("body"),
                "--vqvae".into(),
                g("vq"),
                "--out".into(),
                g("bundle"),
            ],
            vec![g("face"), "not a training run folder".into()],
        ),
        (
            vec!["eval".into(), "--model".into(), g("bundle"), "--data".into(), s(&f.corpus).into(), "--out".into(), g("report")],
            vec![g("bundle"), "not a model bundle".into()],
        ),
        (
            vec!["eval".into(), "--model".into(), s(&f.bundle).into(), "--data".into(), g("beat"), "--out".into(), g("report")],
            vec![g("beat"), nofile.into()],
        ),
        (
            vec!["generate".into(), "--audio".into(), s(&f.speech).into(), "--model".into(), g("bundle"), "--out".into(), g("out")],
            vec![g("bundle"), "not a model bundle".into()],
        ),
        (
            vec!["metrics".into(), "--gt".into(), g("a.bvh"), "--pred".into(), g("a.bvh")],
            vec![format!("--gt {}: no such file", g("a.bvh"))],
        ),
        (
            vec!["metrics".into(), "--gt".into(), s(&f.corpus.join("1/1_wayne_0_1_1.bvh")).into(), "--pred".into(), g("1_wayne_0_1_1.bvh")],
            vec![format!("--pred {}: no such file", g("1_wayne_0_1_1.bvh"))],
        ),
    ];
    for (args, needles) in &cases {
        let r = cli(args);
        fails(&r, &needles.iter().map(String::as_str).collect::<Vec<_>>());
    }
    assert!(!gone.exists(), "a failed command created {}", gone.display());
}

#[test]
fn a_corrupt_bvh_is_named_with_its_line() {
    let f = fixture();
    let d = tmp();
    let good = std::fs::read_to_string(f.corpus.join("1/1_wayne_0_9_9.bvh")).unwrap();
    // Line 4 of a BEAT BVH is the root's OFFSET.
    let bad_text: String =
        good.lines().enumerate().map(|(i, l)| if i == 3 { "  OFFSET 0.0 zz 0.0\n".to_string() } else { format!("{l}\n") }).collect();
    let bad = d.path().join("1_wayne_0_9_9.bvh");
    std::fs::write(&bad, &bad_text).unwrap();
    fails(&cli(["inspect", s(&bad)]), &[&format!("{}:4", bad.display()), "OFFSET", "'zz'"]);
    fails(&cli(["metrics", "--gt", s(&bad), "--pred", s(&f.corpus.join("1/1_wayne_0_9_9.bvh"))]), &[&format!("{}:4", bad.display())]);
    // Truncated motion (the file cut 200 bytes short): read, with the partial last row reported.
    let cut = d.path().join("cut.bvh");
    std::fs::write(&cut, &good[..good.len() - 200]).unwrap();
    let r = cli(["inspect", s(&cut)]);
    ok(&r);
    assert!(r.stdout.contains("359 present, 360 declared"), "{}", r.stdout);
    let problem = r.stdout.lines().find(|l| l.contains("last frame row has")).unwrap_or_else(|| panic!("{}", r.stdout));
    assert!(
        problem.trim_start().starts_with(&format!("{}:", cut.display()))
            && problem.ends_with("of 228 values (truncated file?); row dropped"),
        "{problem}"
    );
    // prepare skips the take, naming the file and line, and caches the rest.
    let corpus = d.path().join("corpus");
    copy_dir(&f.corpus, &corpus);
    std::fs::write(corpus.join("1/1_wayne_0_9_9.bvh"), &bad_text).unwrap();
    let r = cli(["prepare", "--data", s(&corpus), "--out", s(&d.path().join("cache")), "--quiet"]);
    ok(&r);
    assert!(
        r.stderr.contains(&format!("skipped 1_wayne_0_9_9: {}:4: OFFSET", corpus.join("1/1_wayne_0_9_9.bvh").display())),
        "{}",
        r.stderr
    );
    assert!(r.stdout.contains("11 takes (11 computed, 0 reused, 1 skipped)"), "{}", r.stdout);
}

#[test]
fn files_that_are_not_audio_are_refused() {
    let f = fixture();
    let d = tmp();
    let text = d.path().join("notes.wav");
    std::fs::write(&text, "hello, this is a text file\n").unwrap();
    let bvh = d.path().join("take.wav");
    std::fs::copy(f.corpus.join("1/1_wayne_0_9_9.bvh"), &bvh).unwrap();
    let empty = d.path().join("empty.wav");
    std::fs::write(&empty, b"").unwrap();
    for (p, why) in
        [(&text, "unsupported or unrecognised audio"), (&bvh, "unsupported or unrecognised audio"), (&empty, "empty file (0 bytes)")]
    {
        let out = d.path().join("out");
        let gen = cli(["generate", "--audio", s(p), "--out", s(&out), "--steps", "1"]);
        fails(&gen, &[&format!("{}: {why}", p.display())]);
        assert!(!gen.stderr.contains(&format!("{0}: {0}", p.display())), "the file is named once:\n{}", gen.stderr);
        assert!(files_in(&out).is_empty(), "nothing written for {}: {:?}", p.display(), files_in(&out));
        fails(&cli(["features", s(p), "--out", s(&d.path().join("f.safetensors"))]), &[&format!("{}: {why}", p.display())]);
        assert!(!d.path().join("f.safetensors").exists());
    }
    // inspect tells a BVH from audio by its content, whatever the name: take.wav is a BVH.
    let r = cli(["inspect", s(&bvh)]);
    assert!(ok(&r).stdout.contains(": BVH"), "{}", r.stdout);
    fails(&cli(["inspect", s(&text)]), &["notes.wav: unsupported or unrecognised audio", "inspect reads BVH files"]);
    // Two inputs whose outputs would collide are refused before anything is generated.
    let other = d.path().join("sub");
    std::fs::create_dir(&other).unwrap();
    std::fs::copy(&f.speech, other.join("2_scott_0_1_1.wav")).unwrap();
    let out = d.path().join("out2");
    fails(
        &cli(["generate", "--audio", s(&f.speech), s(&other.join("2_scott_0_1_1.wav")), "--out", s(&out)]),
        &["would both write", "2_scott_0_1_1.*"],
    );
    assert!(files_in(&out).is_empty());
}

#[test]
fn an_mp3_named_wav_is_decoded_with_a_warning() {
    if !unigesture_testkit::tool("lame", &["--version"], "apt-get install lame") {
        return;
    }
    let f = fixture();
    let d = tmp();
    let mp3 = d.path().join("talk.wav");
    let st = Command::new("lame").args(["--quiet", "-b", "64"]).arg(&f.speech).arg(&mp3).status().unwrap();
    assert!(st.success());
    let r = cli(["inspect", s(&mp3)]);
    ok(&r);
    assert!(r.stdout.contains("container:   mp3"), "{}", r.stdout);
    let warning = format!("{}: content is MP3 but the file name says .wav; decoded as MP3", mp3.display());
    assert!(r.stdout.contains(&warning), "{}", r.stdout);
    let out = d.path().join("out");
    let r = cli(["generate", "--audio", s(&mp3), "--out", s(&out), "--steps", "1"]);
    ok(&r);
    assert!(r.stderr.contains(&format!("warning: {warning}")), "{}", r.stderr);
    assert_eq!(r.stderr.matches(&*mp3.display().to_string()).count(), 1, "the file is named once:\n{}", r.stderr);
    assert!(out.join("talk.bvh").is_file() && out.join("talk_face.json").is_file(), "{:?}", files_in(&out));
    let meta: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("talk_meta.json")).unwrap()).unwrap();
    assert_eq!(meta["input"]["container"], "mp3");
}

#[test]
fn unknown_styles_and_emotions_are_refused() {
    let f = fixture();
    let d = tmp();
    let out = d.path().join("out");
    let styles = "0=1_wayne, 1=2_scott, 2=3_solomon, 3=4_lawrence";
    for style in ["nobody", "99", "7"] {
        fails(
            &cli(["generate", "--audio", s(&f.speech), "--out", s(&out), "--style", style, "--steps", "1"]),
            &[&format!("unknown style {style:?}"), styles],
        );
    }
    fails(&cli(["demo", "--out", s(&out), "--seconds", "1", "--steps", "1", "--style", "nobody"]), &["unknown style \"nobody\"", styles]);
    // The demo's face takes BEAT's emotions (README): by name or index; anything else is refused.
    fails(
        &cli(["generate", "--audio", s(&f.speech), "--out", s(&out), "--emotion", "joy", "--steps", "1"]),
        &["unknown emotion \"joy\"", "0=neutral", "1=happiness", "7=disgust"],
    );
    assert!(!files_in(&out).iter().any(|n| n.ends_with(".bvh")), "{:?}", files_in(&out));
    let emotion_of = |extra: &[&str], dir: &str| {
        let out = d.path().join(dir);
        let mut a = vec!["generate", "--audio", s(&f.speech), "--out", s(&out), "--steps", "1"];
        a.extend_from_slice(extra);
        let r = cli(a);
        let meta: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("2_scott_0_1_1_meta.json")).unwrap()).unwrap();
        let face = std::fs::read(out.join("2_scott_0_1_1_face.json")).unwrap();
        (ok(&r).stdout.clone(), meta["emotion"].clone(), face)
    };
    let (stdout, meta, neutral) = emotion_of(&[], "neutral");
    assert!(stdout.contains("emotion: neutral (default; choose with --emotion)"), "{stdout}");
    assert_eq!(meta, serde_json::json!({"index": 0, "name": "neutral"}));
    let (stdout, meta, happy) = emotion_of(&["--emotion", "Happiness"], "happy");
    assert!(stdout.contains("emotion: happiness (--emotion)"), "{stdout}");
    assert_eq!(meta, serde_json::json!({"index": 1, "name": "happiness"}));
    assert_ne!(neutral, happy, "the emotion changes the face");
    assert_eq!(emotion_of(&["--emotion", "1"], "happy1").2, happy, "by index");
    // A known style by name, id or key picks the same row of the table.
    for style in ["scott", "2", "2_scott"] {
        let r = cli(["generate", "--audio", s(&f.speech), "--out", s(&d.path().join(style)), "--style", style, "--steps", "1"]);
        assert!(ok(&r).stdout.contains("style: 1 = 2_scott (--style"), "{}", r.stdout);
    }
}

#[test]
fn demo_and_generate_write_every_output() {
    let f = fixture();
    let d = tmp();
    let out = d.path().join("demo");
    let r = cli(["demo", "--out", s(&out), "--seconds", "1", "--steps", "1"]);
    ok(&r);
    for ext in [".wav", ".bvh", "_face.json", "_arkit.csv", ".glb", ".npz", ".html", "_preview.png", "_meta.json"] {
        let p = out.join(format!("demo_speech{ext}"));
        assert!(p.is_file(), "{} missing; wrote {:?}", p.display(), files_in(&out));
        assert!(r.stdout.contains(&*p.display().to_string()) || ext == ".wav", "{}", r.stdout);
    }
    fails(&cli(["demo", "--out", s(&out), "--seconds", "0.5"]), &["--seconds 0.5 must be between 1 and 600"]);
    let out = d.path().join("gen");
    let r = cli(["generate", "--audio", s(&f.speech), "--out", s(&out), "--steps", "1", "--stream", "--fps", "15"]);
    ok(&r);
    assert!(r.stdout.contains("time to first chunk"), "{}", r.stdout);
    let (take, _) = unigesture_motion::Bvh::read(out.join("2_scott_0_1_1.bvh")).unwrap();
    assert_eq!((take.fps(), take.frames), (15.0, 45), "3 s at --fps 15");
    assert!(out.join("2_scott_0_1_1_stream.ndjson").is_file());
    // The embedded bundle has a distilled student: it is the default; --steps alone is DDIM.
    let sampler_in = |dir: &Path| -> String {
        let meta: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("2_scott_0_1_1_meta.json")).unwrap()).unwrap();
        meta["generation"]["sampler"].as_str().unwrap_or_default().to_string()
    };
    assert_eq!(sampler_in(&out), "ddim-1");
    let dflt = d.path().join("gen_default");
    ok(&cli(["generate", "--audio", s(&f.speech), "--out", s(&dflt)]));
    assert_eq!(sampler_in(&dflt), "distilled");
    // ... at the bundle's audio guidance, which its student was distilled at (it gives that scale
    // alone; DDIM takes any)
    let meta: serde_json::Value = serde_json::from_slice(&std::fs::read(dflt.join("2_scott_0_1_1_meta.json")).unwrap()).unwrap();
    assert_eq!(meta["generation"]["options"]["audio_guidance"], 0.5, "{meta}");
    ok(&cli(["generate", "--audio", s(&f.speech), "--out", s(&out), "--steps", "1", "--audio-guidance", "1"]));
    for (args, msg) in [
        (vec!["--fps", "0"], "--fps 0 must be a positive number"),
        (vec!["--sampler", "ddpm", "--steps", "3"], "--steps is for the DDIM sampler"),
        (vec!["--sampler", "distilled", "--steps", "2"], "--sampler distilled runs the student's own steps"),
        (vec!["--start", "2", "--end", "1"], "--end 1 s must be after --start 2 s"),
        (vec!["--audio-guidance", "1"], "distilled student was trained on audio guidance 0.5"),
    ] {
        let mut a = vec!["generate", "--audio", s(&f.speech), "--out", s(&out)];
        a.extend(args);
        fails(&cli(&a), &[msg]);
    }
    // --shard keeps every n-th input; an empty shard is not an error.
    let r = cli(["generate", "--audio", s(&f.speech), "--out", s(&out), "--shard", "1/2"]);
    assert!(ok(&r).stdout.contains("nothing to do"), "{}", r.stdout);
}

#[test]
fn synth_index_inspect_and_features() {
    let f = fixture();
    let d = tmp();
    fails(&cli(["synth", "--out", s(&d.path().join("c")), "--speakers", "0"]), &["--speakers 0 must be 1..=30"]);
    fails(&cli(["synth", "--out", s(&d.path().join("c")), "--seconds", "1"]), &["--seconds 1 must be in 2..=3600"]);
    // The default gesture timing is the synchronous corpus (the demo bundle's): the fixture's
    // corpus is what `--gesture-timing synchronous` writes, not the reactive one.
    let one = |timing: Option<&str>, dir: &str| {
        let out = d.path().join(dir);
        let mut a = vec!["synth", "--out", s(&out), "--speakers", "2", "--takes", "6", "--seconds", "3"];
        a.extend(timing.map(|t| ["--gesture-timing", t]).into_iter().flatten());
        ok(&cli(&a));
        std::fs::read(out.join("1/1_wayne_0_9_9.bvh")).unwrap()
    };
    let default = std::fs::read(f.corpus.join("1/1_wayne_0_9_9.bvh")).unwrap();
    assert!(default == one(Some("synchronous"), "sync"), "synth's default timing is not the synchronous corpus");
    assert!(default != one(Some("reactive"), "reactive"), "the reactive corpus writes the same motion");
    let r = cli(["index", s(&f.corpus)]);
    assert!(ok(&r).stdout.contains("12 takes (12 complete) from 2 speakers"), "{}", r.stdout);
    assert!(r.stdout.contains("no problems found"), "{}", r.stdout);
    let r = cli(["index", s(&f.corpus), "--json", "--split", "paper"]);
    let j: serde_json::Value = serde_json::from_str(&ok(&r).stdout).unwrap();
    assert_eq!(j["takes"].as_array().unwrap().len(), 12);
    assert_eq!(j["scheme"], "paper");
    for (file, kind) in [("1/1_wayne_0_9_9.bvh", "BVH"), ("1/1_wayne_0_9_9.json", "BEAT face JSON"), ("1/1_wayne_0_9_9.wav", "audio")] {
        let r = cli(["inspect", s(&f.corpus.join(file))]);
        assert!(ok(&r).stdout.contains(&format!(": {kind}\n")), "{file}: {}", r.stdout);
        assert!(r.stdout.contains("problems:   none"), "{file}: {}", r.stdout);
    }
    let out = d.path().join("mel.safetensors");
    let r = cli(["features", s(&f.speech), "--out", s(&out), "--fps", "30"]);
    assert!(ok(&r).stdout.contains("90 frames x 84 dims at 30.000 fps (mel)"), "{}", r.stdout);
    assert!(out.is_file());
    fails(&cli(["features", s(&f.speech), "--out", s(&out), "--fps", "0"]), &["--fps must be a positive number"]);
    fails(&cli(["features", s(&f.speech), "--out", s(&out), "--encoder", "bogus:dir"]), &["unknown encoder \"bogus\""]);
    fails(
        &cli(["features", s(&f.speech), "--out", s(&out), "--encoder", &format!("wav2vec2:{}", d.path().join("none").display())]),
        &[s(&d.path().join("none"))],
    );
}

/// Train a face run into `run` (`config`: tiny, or a file), `steps` steps in all.
fn train_face(run: &Path, config: &str, steps: u32, extra: &[&str]) -> Run {
    let steps = steps.to_string();
    let mut a =
        vec!["train", "face", "--cache", s(&fixture().cache), "--config", config, "--out", s(run), "--max-steps", &steps, "--quiet"];
    a.extend_from_slice(extra);
    cli(&a)
}

fn snapshot(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v = Vec::new();
    for name in files_in(dir) {
        let p = dir.join(&name);
        if p.is_file() {
            v.push((name, std::fs::read(p).unwrap()));
        }
    }
    v
}

#[test]
fn an_existing_run_needs_resume_and_is_left_untouched() {
    let d = tmp();
    let run = d.path().join("face");
    let r = train_face(&run, "tiny", 1, &[]);
    assert!(ok(&r).stdout.contains("face: 1 steps (1 now"), "{}", r.stdout);
    let before = snapshot(&run);
    assert!(before.iter().any(|(n, _)| n == "args.json") && before.iter().any(|(n, _)| n == "train.json"), "{before:?}");
    let r = train_face(&run, "tiny", 2, &["--lr", "0.5"]);
    fails(&r, &[&format!("{}", run.join("checkpoint").display()), "already holds a checkpoint: pass --resume or choose a new run folder"]);
    assert!(snapshot(&run) == before, "the refused run changed files of the existing one");
    let r = train_face(&run, "tiny", 2, &["--resume"]);
    assert!(ok(&r).stdout.contains("face: 2 steps (1 now"), "{}", r.stdout);
    // Resuming with another network is refused.
    let r = train_face(&run, s(&face_config(d.path(), 8)), 3, &["--resume"]);
    fails(&r, &["cannot resume: `model` in train.json differs from the config given now"]);
}

/// The tiny face config with `channels` TCN channels, fitted to the fixture's cache.
fn face_config(dir: &Path, channels: usize) -> PathBuf {
    let r = cli(["train", "config", "face", "--preset", "tiny"]);
    let mut c: serde_json::Value = serde_json::from_str(&ok(&r).stdout).unwrap();
    c["model"]["tcn_channels"] = channels.into();
    c["model"]["audio_dim"] = 84.into();
    c["model"]["n_styles"] = 2.into();
    let p = dir.join(format!("face{channels}.json"));
    std::fs::write(&p, serde_json::to_string(&c).unwrap()).unwrap();
    p
}

#[test]
fn checkpoints_of_the_wrong_shape_are_named() {
    let f = fixture();
    let d = tmp();
    // A training checkpoint of 64 channels (the tiny preset) resumed into a run of 8.
    let (a, b) = (d.path().join("a"), d.path().join("b"));
    ok(&train_face(&a, "tiny", 1, &[]));
    let face8 = face_config(d.path(), 8);
    ok(&train_face(&b, s(&face8), 1, &[]));
    std::fs::remove_dir_all(b.join("checkpoint")).unwrap();
    copy_dir(&a.join("checkpoint"), &b.join("checkpoint"));
    let r = train_face(&b, s(&face8), 2, &["--resume"]);
    fails(&r, &[s(&b.join("checkpoint/step-00000001/model.bpk")), "does not fit the model", "tcn.0.conv1.weight", "[64, 64, 3]"]);
    // A bundle whose face weights are another network's (2 styles where the bundle has 4).
    let bundle = d.path().join("bundle");
    copy_dir(&f.bundle, &bundle);
    std::fs::copy(a.join("model.safetensors"), bundle.join("face/model.safetensors")).unwrap();
    let out = d.path().join("out");
    fails(
        &cli(["generate", "--audio", s(&f.speech), "--model", s(&bundle), "--out", s(&out)]),
        &[s(&bundle.join("face/model.safetensors")), "weights do not fit the config", "input.weight"],
    );
    fails(&cli(["eval", "--model", s(&bundle), "--data", s(&f.corpus), "--out", s(&out)]), &[s(&bundle.join("face/model.safetensors"))]);
    assert!(files_in(&out).is_empty());
    // A bundle without its VQ-VAE weights.
    copy_dir(&f.bundle.join("face"), &bundle.join("face"));
    std::fs::remove_file(bundle.join("vqvae/model.safetensors")).unwrap();
    fails(
        &cli(["generate", "--audio", s(&f.speech), "--model", s(&bundle), "--out", s(&out)]),
        &[s(&bundle.join("vqvae/model.safetensors"))],
    );
}

#[test]
fn train_all_bundle_generate_and_eval() {
    let f = fixture();
    let d = tmp();
    let runs = d.path().join("runs");
    let r = cli(["train", "all", "--cache", s(&f.cache), "--config", "tiny", "--out", s(&runs), "--max-steps", "1", "--quiet"]);
    ok(&r);
    for net in ["face", "body", "vqvae", "fgd"] {
        assert!(r.stdout.contains(&format!("{net}: 1 steps")), "{}", r.stdout);
        assert!(runs.join(net).join("model.safetensors").is_file(), "{net}");
    }
    assert!(r.stdout.contains("2 styles: 1_wayne, 2_scott"), "{}", r.stdout);
    let bundle = runs.join("bundle");
    // Its networks take the speaker only: an emotion is refused, never ignored.
    fails(
        &cli(["generate", "--audio", s(&f.speech), "--model", s(&bundle), "--out", s(&d.path().join("e")), "--emotion", "anger"]),
        &["--emotion \"anger\"", "no emotion-conditioned style table", "--emotion-styles"],
    );
    // A face trained with emotion styles takes the take's emotion beside its speaker.
    let r = cli([
        "train",
        "face",
        "--cache",
        s(&f.cache),
        "--config",
        "tiny",
        "--out",
        s(&runs.join("face-emo")),
        "--max-steps",
        "1",
        "--quiet",
        "--emotion-styles",
    ]);
    ok(&r);
    let cfg: serde_json::Value = serde_json::from_slice(&std::fs::read(runs.join("face-emo/config.json")).unwrap()).unwrap();
    assert_eq!((cfg["n_styles"].as_u64(), cfg["n_emotions"].as_u64()), (Some(2), Some(8)), "{cfg}");
    fails(
        &cli(["train", "vqvae", "--cache", s(&f.cache), "--out", s(&d.path().join("x")), "--emotion-styles"]),
        &["--emotion-styles conditions the face and body networks"],
    );
    // The bundle generates from speech.
    let out = d.path().join("gen");
    let r = cli(["generate", "--audio", s(&f.speech), "--model", s(&bundle), "--out", s(&out), "--steps", "1", "--style", "scott"]);
    ok(&r);
    assert!(out.join("2_scott_0_1_1.bvh").is_file());
    // The bundle's own output for the cache's training takes, then a VQ-VAE trained on it beside
    // the ground truth: twice the training windows.
    let ro = d.path().join("rollouts");
    let r = cli(["train", "rollouts", "--model", s(&bundle), "--cache", s(&f.cache), "--out", s(&ro), "--steps", "1", "--quiet"]);
    let meta: serde_json::Value = serde_json::from_slice(&std::fs::read(f.cache.join("meta.json")).unwrap()).unwrap();
    let train = meta["takes"].as_array().unwrap().iter().filter(|t| t["split"] == "train").count();
    assert!(ok(&r).stdout.contains(&format!("rollouts: {train} training takes")), "{}", r.stdout);
    assert!(ro.join("meta.json").is_file() && ro.join("derived.json").is_file());
    let vq = |out: &str, extra: &[&str]| {
        let mut a = vec!["train", "vqvae", "--cache", s(&f.cache), "--config", "tiny", "--max-steps", "1", "--quiet", "--out"];
        let out = d.path().join(out);
        a.push(s(&out));
        a.extend_from_slice(extra);
        cli(a)
    };
    let windows = |r: &Run| {
        let line = ok(r).stdout.lines().find(|l| l.starts_with("vqvae:")).unwrap_or_default().to_string();
        line.split(" train / ")
            .next()
            .and_then(|h| h.rsplit(' ').next())
            .and_then(|n| n.parse::<usize>().ok())
            .unwrap_or_else(|| panic!("{line}"))
    };
    let (plain, with) = (windows(&vq("vq-plain", &[])), windows(&vq("vq-ro", &["--rollouts", s(&ro)])));
    assert_eq!(with, 2 * plain);
    fails(&vq("vq-gt", &["--rollouts", s(&f.cache)]), &["derived", s(&f.cache)]);
    fails(
        &cli(["train", "body", "--cache", s(&f.cache), "--out", s(&d.path().join("x")), "--rollouts", s(&ro)]),
        &["--rollouts is the VQ-VAE's training data"],
    );
    // Assembling from runs of the wrong kind names the run.
    let rb = |face: &Path| {
        cli([
            "train",
            "bundle",
            "--face",
            s(face),
            "--body",
            s(&runs.join("body")),
            "--vqvae",
            s(&runs.join("vqvae")),
            "--out",
            s(&d.path().join("b2")),
        ])
    };
    ok(&rb(&runs.join("face")));
    let r = cli([
        "train",
        "bundle",
        "--face",
        s(&runs.join("face")),
        "--body",
        s(&runs.join("body")),
        "--vqvae",
        s(&runs.join("vqvae")),
        "--face-from-generator",
        "--out",
        s(&d.path().join("bf")),
    ]);
    assert!(ok(&r).stdout.contains("vqvae (the body; the face is the face generator's)"), "{}", r.stdout);
    // A bundle's own default DDIM steps: what generate runs without --steps (and --steps wins).
    let part_dirs = [runs.join("face"), runs.join("body"), runs.join("vqvae")];
    let parts = [s(&part_dirs[0]), s(&part_dirs[1]), s(&part_dirs[2])];
    let with_steps = |k: &str, out: &Path| {
        let mut a = vec!["train", "bundle", "--face", parts[0], "--body", parts[1], "--vqvae", parts[2], "--ddim-steps", k, "--out"];
        a.push(s(out));
        cli(a)
    };
    let b3 = d.path().join("b3");
    ok(&with_steps("3", &b3));
    let sampler_of = |extra: &[&str], out: &str| {
        let out = d.path().join(out);
        let mut a = vec!["generate", "--audio", s(&f.speech), "--model", s(&b3), "--out", s(&out)];
        a.extend_from_slice(extra);
        ok(&cli(a));
        let meta: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("2_scott_0_1_1_meta.json")).unwrap()).unwrap();
        meta["generation"]["sampler"].as_str().map(str::to_string).unwrap_or_else(|| panic!("{meta}"))
    };
    assert_eq!(sampler_of(&[], "g3"), "ddim-3");
    assert_eq!(sampler_of(&["--steps", "1"], "g1"), "ddim-1");
    fails(&with_steps("0", &d.path().join("b0")), &["bundle.json", "ddim_steps 0 must be 1..=1000"]);
    fails(&rb(&runs.join("body")), &[s(&runs.join("body")), "is a `body` run, expected a `face` run"]);
    fails(
        &cli(["train", "body", "--cache", s(&f.cache), "--out", s(&d.path().join("x")), "--encoder", "wav2vec2:dir"]),
        &["--encoder fine-tunes the face generator's encoder"],
    );
    fails(&cli(["train", "config", "nothing"]), &["networks are face, body, distill, vqvae, fgd"]);
    fails(&cli(["train", "config", "face", "--preset", "huge"]), &["presets are `paper` and `tiny`"]);
    // eval: the demo bundle on the corpus's test split (2 takes per speaker), one DDIM step,
    // with the audio-sensitivity rows.
    let report = d.path().join("report");
    let r = cli([
        "eval",
        "--model",
        s(&f.bundle),
        "--data",
        s(&f.corpus),
        "--out",
        s(&report),
        "--steps",
        "1",
        "--audio-swapped",
        "--ablate-vqvae",
    ]);
    ok(&r);
    assert!(r.stderr.contains("4 takes of the test split (0 skipped)"), "{}", r.stderr);
    let md = std::fs::read_to_string(report.join("report.md")).unwrap();
    assert!(md.contains("UnifiedGesture-F") && md.contains("GT vs GT"), "{md}");
    let j: serde_json::Value = serde_json::from_slice(&std::fs::read(report.join("report.json")).unwrap()).unwrap();
    assert_eq!(j["takes"].as_array().map(Vec::len), Some(4), "{j}");
    let summary = |label: &str| {
        let row = j["systems"].as_array().unwrap().iter().find(|s| s["label"] == label);
        row.unwrap_or_else(|| panic!("no row {label}: {j}"))["summary"].clone()
    };
    let (own, swapped) = (summary("- VQVAE"), summary("- VQVAE (audio of another take)"));
    // each speaker's two takes swap audio: the diffusion's own body (speaker style only) makes
    // the same motions in the other order, so the pooled FGD is the same and the per-take face
    // error is not. (The fused body is not a permutation: the fusion reads F̂, and the demo's face
    // takes each take's own emotion label, neutral or anger here, with the other take's audio.)
    let fgd = |s: &serde_json::Value| s["fgd"].as_f64().unwrap();
    assert!((fgd(&own) - fgd(&swapped)).abs() < 1e-6 * fgd(&own).max(1.0), "{own} / {swapped}");
    assert!(own["face_l2"] != swapped["face_l2"], "the swapped row generated from the take's own audio: {own} / {swapped}");
    let (fused, fused_sw) = (summary("UnifiedGesture-F"), summary("UnifiedGesture-F (audio of another take)"));
    assert!(fused["face_l2"].as_f64() < fused_sw["face_l2"].as_f64(), "{fused} / {fused_sw}");
    fails(
        &cli(["eval", "--model", s(&f.bundle), "--data", s(&f.corpus), "--out", s(&report), "--steps", "0"]),
        &["--steps must be at least 1"],
    );
    // One row per sampler of --sampler's list.
    let rows = d.path().join("rows");
    let samplers = "ddim-1,ddim-2,ddim-2-trailing";
    let r = cli(["eval", "--model", s(&f.bundle), "--data", s(&f.corpus), "--out", s(&rows), "--sampler", samplers, "--limit", "2"]);
    ok(&r);
    let j: serde_json::Value = serde_json::from_slice(&std::fs::read(rows.join("report.json")).unwrap()).unwrap();
    let labels: Vec<&str> = j["systems"].as_array().unwrap().iter().filter_map(|s| s["label"].as_str()).collect();
    for want in ["ddim-1", "ddim-2", "ddim-2-trailing"] {
        assert!(labels.contains(&format!("UnifiedGesture-F · {want}").as_str()), "{want}: {labels:?}");
    }
    // The two spacings of 2 steps visit other timesteps ([999, 0] and [999, 499]): other motion.
    let fgd_of = |label: &str| j["systems"].as_array().unwrap().iter().find(|s| s["label"] == label).unwrap()["summary"]["fgd"].clone();
    assert_ne!(fgd_of("UnifiedGesture-F · ddim-2"), fgd_of("UnifiedGesture-F · ddim-2-trailing"));
    for (sampler, msg) in [
        ("bogus", "expected ddim, ddim-K, ddim-K-trailing, ddpm or distilled"),
        ("ddim-x", "ddim-K or ddim-K-trailing needs a number of steps"),
        ("ddim-x-trailing", "needs a number of steps"),
    ] {
        fails(&cli(["eval", "--model", s(&f.bundle), "--data", s(&f.corpus), "--out", s(&rows), "--sampler", sampler]), &[msg]);
    }
    let r = cli(["eval", "--model", s(&f.bundle), "--data", s(&f.corpus), "--out", s(&report), "--split", "bogus"]);
    assert_eq!(r.code, 2, "{r:?}");
    assert!(r.stderr.contains("bogus"), "{}", r.stderr);
}

#[test]
fn metrics_of_ground_truth_against_itself() {
    let f = fixture();
    let d = tmp();
    let pred = d.path().join("pred");
    std::fs::create_dir(&pred).unwrap();
    let mut gt = Vec::new();
    for take in ["1_wayne_0_1_1", "1_wayne_0_73_73", "2_scott_0_1_1", "2_scott_0_73_73"] {
        let spk = &take[..1];
        for ext in ["bvh", "json"] {
            let src = f.corpus.join(spk).join(format!("{take}.{ext}"));
            std::fs::copy(&src, pred.join(format!("{take}.{ext}"))).unwrap();
            gt.push(src);
        }
    }
    let preds: Vec<PathBuf> = files_in(&pred).into_iter().map(|n| pred.join(n)).collect();
    let json = d.path().join("rows.json");
    let mut a: Vec<&str> = vec!["metrics", "--json", s(&json), "--gt"];
    a.extend(gt.iter().map(|p| s(p)));
    a.push("--pred");
    a.extend(preds.iter().map(|p| s(p)));
    let r = cli(&a);
    ok(&r);
    assert!(r.stderr.contains("FGD skipped (no --fgd encoder given)"), "{}", r.stderr);
    let rows: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let row = rows.as_array().and_then(|r| r.first()).unwrap_or(&rows);
    assert_eq!(row["face_l2"], 0.0, "{row}");
    assert_eq!(row["lvd"], 0.0, "{row}");
    assert!((row["cca_global"].as_f64().unwrap() - 1.0).abs() < 1e-9, "{row}");
    // With the FGD encoder of a bundle.
    a.extend(["--fgd", s(&f.bundle)]);
    let r = cli(&a);
    ok(&r);
    let rows: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let row = rows.as_array().and_then(|r| r.first()).unwrap_or(&rows);
    assert!(row["fgd"].as_f64().unwrap().abs() < 1e-6, "{row}");
    // A prediction without a ground truth of its name.
    let stray = d.path().join("stray.bvh");
    std::fs::copy(&gt[0], &stray).unwrap();
    fails(&cli(["metrics", "--gt", s(&gt[0]), "--pred", s(&stray)]), &[s(&stray), "no ground truth named 'stray'"]);
}

#[test]
fn synth_speech_builds_a_corpus_from_recordings_with_phone_tiers() {
    let f = fixture();
    let d = tmp();
    // the corpus's own recordings and TextGrids as "speech": speaker folders of WAVs with tiers
    let src = d.path().join("src");
    std::fs::create_dir_all(src.join("2")).unwrap();
    std::fs::create_dir_all(src.join("5")).unwrap();
    let wavs: Vec<PathBuf> = std::fs::read_dir(f.corpus.join("2"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "wav"))
        .take(2)
        .collect();
    for (k, w) in wavs.iter().enumerate() {
        let spk = if k == 0 { "2" } else { "5" };
        std::fs::copy(w, src.join(spk).join("a.wav")).unwrap();
        std::fs::copy(w.with_extension("TextGrid"), src.join(spk).join("a.TextGrid")).unwrap();
    }
    // one recording without its tier: reported, skipped
    std::fs::copy(&wavs[0], src.join("2/b.wav")).unwrap();
    let out = d.path().join("beat");
    let r = cli(["synth", "--speech", s(&src), "--fold-speakers", "1", "--out", s(&out)]);
    ok(&r);
    assert!(r.stdout.contains("wrote 2 takes") && r.stdout.contains("1 skipped"), "{}", r.stdout);
    assert!(r.stderr.contains("b.wav"), "{}", r.stderr);
    // both voices on speaker 1, in BEAT's layout: every part, readable by index
    let r = cli(["index", s(&out)]);
    ok(&r);
    for part in ["bvh", "json", "wav", "TextGrid", "csv", "txt"] {
        assert!(
            out.join(format!("1/1_wayne_0_2_2.{part}")).is_file() && out.join(format!("1/1_wayne_0_119_119.{part}")).is_file(),
            "{part}"
        );
    }
    // --fold-speakers without --speech, and a folder that is not a speaker id, are refused
    let r = cli(["synth", "--fold-speakers", "2", "--out", s(&out)]);
    assert!(r.code == 2 && r.stderr.contains("--speech <SRC>"), "a usage error: {}", r.stderr);
    std::fs::create_dir_all(src.join("voices")).unwrap();
    fails(&cli(["synth", "--speech", s(&src), "--out", s(&d.path().join("b2"))]), &["\"voices\"", "speaker"]);
}

#[test]
fn lipsync_scores_faces_against_phone_tiers() {
    let f = fixture();
    let d = tmp();
    let out = d.path().join("lips");
    let spk = f.corpus.join("2");
    // speaker 2's recordings with their TextGrids beside them: the demo bundle (with and without
    // its sampled eyes), the corpus's own faces (60 fps) and the loudness-only face
    let r = cli(["lipsync", "--audio", s(&spk), "--model", s(&f.bundle), "--ablate-eyes", "--faces", s(&spk), "--out", s(&out)]);
    ok(&r);
    assert!(r.stdout.contains("6 recordings, 18.0 s"), "{}", r.stdout);
    let j: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
    let rows = j["rows"].as_array().unwrap();
    let names: Vec<&str> = rows.iter().map(|r| r["system"].as_str().unwrap()).collect();
    assert_eq!(names.len(), 4, "{names:?}");
    assert!(names[1].ends_with("(no eyes)") && names[2].starts_with("faces ") && names[3] == "loudness only", "{names:?}");
    let sc = |k: usize, key: &str| rows[k]["scores"][key].as_f64().unwrap_or_else(|| panic!("{}: no {key}: {}", names[k], rows[k]));
    for (k, row) in rows.iter().enumerate() {
        assert!(sc(k, "bilabials") >= 10.0 && sc(k, "open_vowels") >= 10.0 && sc(k, "close_vowels") >= 10.0, "{row}");
    }
    // the corpus's faces close the lips on p and m (mouthClose 0.7 over a closing jaw) and open
    // its /a/ more than its /i/ and /u/
    assert!(sc(2, "bilabial_closure") > 0.9 && sc(2, "open_close_auc") > 0.9, "{}", rows[2]);
    // the loudness face never blinks and moves one channel; the bundle's face blinks with its eyes
    // and not without them, and moves more channels with them
    assert_eq!((sc(3, "blinks"), sc(3, "active_channels")), (0.0, 1.0), "{}", rows[3]);
    assert!((8.0..=40.0).contains(&sc(0, "blinks_per_min")) && sc(1, "blinks") == 0.0, "{}\n{}", rows[0], rows[1]);
    let active = |k: usize| -> Vec<String> { serde_json::from_value(rows[k]["scores"]["active"].clone()).unwrap() };
    let (with, without) = (active(0), active(1));
    assert!(without.iter().all(|c| with.contains(c)), "{with:?} {without:?}");
    for c in ["eyeBlinkLeft", "eyeBlinkRight"] {
        assert!(with.iter().any(|x| x == c) && !without.iter().any(|x| x == c), "{c}: {with:?} {without:?}");
    }
    assert!(with.iter().any(|x| x.starts_with("eyeLook")), "no gaze channel moves: {with:?}");
    assert!(std::fs::read_to_string(out.join("report.md")).unwrap().contains("| loudness only |"));

    // a recording without its TextGrid, and a TextGrid without a phone tier
    let lone = d.path().join("lone");
    std::fs::create_dir(&lone).unwrap();
    std::fs::copy(&f.speech, lone.join("a.wav")).unwrap();
    fails(&cli(["lipsync", "--audio", s(&lone.join("a.wav"))]), &[s(&lone.join("a.wav")), "no phone alignment", "a.TextGrid"]);
    let grid = std::fs::read_to_string(f.speech.with_extension("TextGrid")).unwrap();
    std::fs::write(lone.join("a.TextGrid"), grid.replace("\"phones\"", "\"syllables\"")).unwrap();
    fails(&cli(["lipsync", "--audio", s(&lone)]), &[s(&lone.join("a.TextGrid")), "no phone tier", "words, syllables"]);
    std::fs::write(lone.join("a.TextGrid"), &grid[..grid.len() / 2]).unwrap();
    fails(&cli(["lipsync", "--audio", s(&lone)]), &[s(&lone.join("a.TextGrid")), "not a Praat TextGrid"]);
}

/// UDP datagrams arriving on a loopback port until `quiet` passes without one (bounded).
fn udp_receiver() -> (u16, std::thread::JoinHandle<Vec<Vec<u8>>>) {
    let sock = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.set_read_timeout(Some(std::time::Duration::from_secs(20))).unwrap();
    let port = sock.local_addr().unwrap().port();
    let h = std::thread::spawn(move || {
        let mut got = Vec::new();
        let mut buf = vec![0u8; 65536];
        while let Ok(n) = sock.recv(&mut buf) {
            got.push(buf[..n].to_vec());
            // Once data flows, a 3-s pause means the sender is done.
            sock.set_read_timeout(Some(std::time::Duration::from_secs(3))).unwrap();
        }
        got
    });
    (port, h)
}

#[test]
fn live_sends_every_frame_to_each_sink_and_writes_what_it_made() {
    let f = fixture();
    let d = tmp();
    let (vmc_port, vmc) = udp_receiver();
    let (ll_port, ll) = udp_receiver();
    let out = d.path().join("live");
    let viewer = d.path().join("live.html");
    let r = cli([
        "live",
        "--input",
        s(&f.speech),
        "--speed",
        "4",
        "--steps",
        "2",
        "--send",
        &format!("vmc={vmc_port}"),
        "--send",
        &format!("livelink=127.0.0.1:{ll_port}"),
        "--subject",
        "tester",
        "--send",
        "ws=0",
        "--viewer",
        s(&viewer),
        "--out",
        s(&out),
    ]);
    ok(&r);
    let (vmc, ll) = (vmc.join().unwrap(), ll.join().unwrap());
    // 3 s at 30 fps: one VMC bundle per face frame and per body frame, one Live Link packet per
    // face frame, every one sent (the sinks' own report: a send() that fails is counted)...
    let reports = [
        format!("vmc 127.0.0.1:{vmc_port}: 180 frames, 180 sent, 0 dropped, 0 send errors"),
        format!("livelink 127.0.0.1:{ll_port}: 180 frames, 90 sent, 0 dropped, 0 send errors"),
    ];
    for line in reports {
        assert!(r.stdout.contains(&line), "no {line:?} in:\n{}", r.stdout);
    }
    // ... and received: UDP on loopback drops a datagram now and then when the receiving thread
    // is descheduled during a burst (the body's last second comes out at once when the input
    // ends; seen once in CI beside a build: 179 of 180), so the receivers allow 2 % of them lost.
    assert!(
        vmc.len() <= 180 && vmc.len() >= 176 && ll.len() <= 90 && ll.len() >= 88,
        "received {} / {}: {}",
        vmc.len(),
        ll.len(),
        r.stdout
    );
    assert!(vmc.iter().all(|p| p.starts_with(b"#bundle\0")), "VMC datagrams are OSC bundles");
    assert!(vmc.iter().any(|p| p.windows(19).any(|w| w == b"/VMC/Ext/Blend/Val\0")));
    assert!(vmc.iter().any(|p| p.windows(18).any(|w| w == b"/VMC/Ext/Bone/Pos\0")));
    assert!(ll.iter().all(|p| p.windows(6).any(|w| w == b"tester")), "the Live Link subject is in every packet");
    assert!(r.stdout.contains("latency: face p50") && r.stdout.contains("body p50"), "{}", r.stdout);
    let page = std::fs::read_to_string(&viewer).unwrap();
    let port = r.stdout.split("ws://127.0.0.1:").nth(1).and_then(|t| t.split(|c: char| !c.is_ascii_digit()).next()).unwrap();
    assert!(port != "0" && page.contains(&format!("ws://127.0.0.1:{port}")), "the page connects to the bound port");
    let (take, _) = unigesture_motion::Bvh::read(out.join("2_scott_0_1_1.bvh")).unwrap();
    assert_eq!(take.frames, 90);
    assert!(out.join("2_scott_0_1_1_face.json").is_file());

    // Raw PCM on stdin (the take's samples at 48 kHz, stereo) gives the same number of frames.
    let wav = unigesture_audio::load_speech(&f.speech).unwrap().0;
    let wav48 = unigesture_audio::resample(&wav, 48_000).unwrap();
    let pcm: Vec<u8> = wav48.samples.iter().flat_map(|&x| ((x * 32767.0) as i16).to_le_bytes().repeat(2)).collect();
    let out2 = d.path().join("stdin");
    let mut child = Command::new(env!("CARGO_BIN_EXE_unigesture"))
        .args(["live", "--stdin", "48000:2", "--steps", "1", "--out", s(&out2)])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    use std::io::Write;
    child.stdin.take().unwrap().write_all(&pcm).unwrap();
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (take, _) = unigesture_motion::Bvh::read(out2.join("live.bvh")).unwrap();
    assert!((take.frames as i64 - 90).abs() <= 1, "{} frames from stdin", take.frames);
}

#[test]
fn live_refuses_bad_inputs_and_sinks() {
    let f = fixture();
    let d = tmp();
    let speech = s(&f.speech);
    fails(&cli(["live", "--input", speech, "--send", "osc=9000"]), &["unknown sink", "osc=9000"]);
    fails(&cli(["live", "--input", speech, "--viewer", "x.html"]), &["--viewer needs a ws sink"]);
    fails(&cli(["live", "--stdin", "fast"]), &["--stdin \"fast\"", "RATE[:CHANNELS]"]);
    fails(&cli(["live", "--input", speech, "--body-chunk", "3"]), &["--body-chunk 3"]);
    fails(&cli(["live", "--input", speech, "--style", "nobody"]), &["unknown style"]);
    let not_audio = d.path().join("notes.wav");
    std::fs::write(&not_audio, "these are notes, not audio").unwrap();
    fails(&cli(["live", "--input", s(&not_audio)]), &["notes.wav"]);
    fails(&cli(["live", "--input", s(&d.path().join("missing.wav"))]), &["missing.wav"]);
    // A port that is taken: the ws sink names it.
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = taken.local_addr().unwrap().port();
    fails(&cli(["live", "--input", speech, "--send", &format!("ws={port}")]), &[&format!("127.0.0.1:{port}")]);
    #[cfg(not(feature = "mic"))]
    fails(&cli(["live"]), &["--input FILE", "--features mic"]);
}

#[test]
fn live_stops_on_ctrl_c_and_writes_what_it_made() {
    let f = fixture();
    let d = tmp();
    let out = d.path().join("stopped");
    let child = Command::new(env!("CARGO_BIN_EXE_unigesture"))
        .args(["live", "--input", s(&f.speech), "--steps", "1", "--out", s(&out)])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // The 3-s take plays in real time: interrupt it half way.
    std::thread::sleep(std::time::Duration::from_millis(1500));
    // The shell's builtin `kill` (no procps needed).
    let killed = Command::new("sh").args(["-c", &format!("kill -INT {}", child.id())]).status().unwrap();
    assert!(killed.success());
    let o = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout.contains("stopped (Ctrl-C)"), "{stdout}");
    let (take, _) = unigesture_motion::Bvh::read(out.join("2_scott_0_1_1.bvh")).unwrap();
    assert!(take.frames > 10 && take.frames < 90, "{} frames written after the interrupt", take.frames);
    assert!(out.join("2_scott_0_1_1_face.json").is_file());
}
