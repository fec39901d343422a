//! The browser build's speed and memory, in headless Chromium, beside the native library on the
//! same audio, seed and steps in this process:
//!
//! ```sh
//! scripts/build_web.sh target/web-site
//! UNIGESTURE_WEB_SITE=target/web-site cargo bench -p unigesture-web --bench browser
//! ```
//!
//! Prints: time until the page's model is ready; for one take (UG_BENCH_SECONDS, default 20 s of
//! the synthetic corpus' speech; UG_BENCH_STEPS DDIM steps, default 0 as the page: the bundle's
//! own sampler, the demo's distilled student): the
//! worker's compute time and seconds of animation per second of compute, the time from choosing
//! the file to the first progress and to the viewer showing the result (the page shows the whole
//! clip once it is made: that is its time to first frame), the module's linear memory and the
//! browser's memory (PSS over its processes); the native generator's time on the same take with all threads and
//! with one (the browser's worker runs on one), and the ratios. Figures on a noisy machine: read
//! the ratios.

use std::time::{Duration, Instant};

use unigesture_data::synth::{synth_take, SynthRules};
use unigesture_data::TakeId;
use unigesture_generate::{embedded, GenerateOptions};
use unigesture_testkit::browser::Browser;
use unigesture_testkit::serve::StaticServer;

fn env_or<T: std::str::FromStr>(var: &str, default: T) -> T {
    std::env::var(var).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

/// Proportional set size (bytes: resident memory, shared pages divided among their users, so
/// the sum over processes does not count them twice) of process `root` and all its
/// descendants (Linux /proc), or None.
fn tree_pss(root: u32) -> Option<u64> {
    let mut parent = std::collections::HashMap::new();
    for e in std::fs::read_dir("/proc").ok()?.flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else { continue };
        let Ok(stat) = std::fs::read_to_string(e.path().join("stat")) else { continue };
        // after the command's closing parenthesis: state, ppid, …
        let Some(rest) = stat.rsplit_once(')').map(|(_, r)| r) else { continue };
        if let Some(ppid) = rest.split_whitespace().nth(1).and_then(|p| p.parse::<u32>().ok()) {
            parent.insert(pid, ppid);
        }
    }
    let descends = |mut p: u32| {
        while p > 1 {
            if p == root {
                return true;
            }
            p = *parent.get(&p).unwrap_or(&0);
        }
        false
    };
    let pss = |pid: u32| -> u64 {
        let s = std::fs::read_to_string(format!("/proc/{pid}/smaps_rollup")).unwrap_or_default();
        let kb = s.lines().find_map(|l| l.strip_prefix("Pss:")).and_then(|v| v.split_whitespace().next()?.parse::<u64>().ok());
        kb.unwrap_or(0) * 1024
    };
    Some(parent.keys().filter(|p| descends(**p)).map(|p| pss(*p)).sum())
}

fn main() {
    let site = std::path::PathBuf::from(std::env::var("UNIGESTURE_WEB_SITE").unwrap_or_else(|_| "target/web-site".into()));
    let site = if site.is_relative() { std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").join(site) } else { site };
    if !site.join("unigesture_web_bg.wasm").is_file() {
        eprintln!("no built site at {} (scripts/build_web.sh DIR, then UNIGESTURE_WEB_SITE=DIR)", site.display());
        std::process::exit(2);
    }
    let Some(bin) = unigesture_testkit::browser::chromium_path() else {
        eprintln!("chromium not installed (apt-get install -y chromium)");
        std::process::exit(2);
    };
    let seconds: f64 = env_or("UG_BENCH_SECONDS", 20.0);
    let steps: usize = env_or("UG_BENCH_STEPS", 0);
    let wasm_bytes = std::fs::metadata(site.join("unigesture_web_bg.wasm")).unwrap().len();
    let g = embedded::demo_generator().unwrap();
    let sampler = unigesture_web::sampler_for_steps(&g, steps);
    let name = unigesture_generate::sampler_name(&sampler);
    println!("site {} (module {:.1} MB), {seconds} s take, {name}, seed 0, style 0", site.display(), wasm_bytes as f64 / 1e6);

    let d = tempfile::tempdir().unwrap();
    let take = synth_take(&SynthRules::default(), &TakeId::new(2, "scott", 0, 1, 1), seconds, 0);
    let wav_path = d.path().join("speech.wav");
    unigesture_audio::write_wav(&wav_path, &take.audio, 16).unwrap();

    // the browser: load, model ready, one file, the result shown
    let server = StaticServer::start(&site).unwrap();
    let t_open = Instant::now();
    let mut b = Browser::open(&bin, &server.url("index.html"));
    let state = b.wait_for(
        Duration::from_secs(120),
        "ready",
        "(s => s.dataset.state === 'ready' || s.dataset.state === 'error' ? s.dataset.state : null)(document.getElementById('status'))",
    );
    let ready_s = t_open.elapsed().as_secs_f64();
    assert_eq!(state, "ready");
    b.eval(&format!("document.getElementById('steps').value = {steps}; document.getElementById('seed').value = 0; 1"));
    b.set_files("#file", &[&wav_path]);
    let t = b.wait_for(
        Duration::from_secs(600),
        "done",
        "(t => t.viewer !== undefined ? t : (document.getElementById('status').dataset.state === 'error' ? document.getElementById('status').textContent : null))(window.unigestureTimings)",
    );
    assert!(t.is_object(), "the page failed: {t}");
    let ms = |k: &str| t[k].as_f64().unwrap_or(f64::NAN);
    let (compute_s, memory) = (t["compute_s"].as_f64().unwrap(), t["memory_bytes"].as_f64().unwrap());
    let first_progress_s = (ms("progress") - ms("start")) / 1e3;
    let shown_s = (ms("viewer") - ms("start")) / 1e3;
    let heap = b.eval("performance.memory ? performance.memory.usedJSHeapSize : null").as_f64();
    let pss = tree_pss(b.pid());
    drop(b);

    // native, this process: the same take, options and files
    let (wav, _) = unigesture_audio::load_speech(&wav_path).unwrap();
    let opts = GenerateOptions { seed: 0, sampler, ..g.default_options() };
    let run = || {
        let t0 = Instant::now();
        let gen = g.generate(&wav, &opts).unwrap();
        let _ = unigesture_web::files(&gen, &wav, "native").unwrap();
        t0.elapsed().as_secs_f64()
    };
    run(); // warm-up (the browser's run above is its first)
    let native_s = run();
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let native1_s = one.install(run);

    let dur = wav.duration_s();
    println!("page load to model ready      {ready_s:>8.2} s");
    println!("browser compute (worker)      {compute_s:>8.3} s   {:>6.1}x real time", dur / compute_s);
    println!("  file chosen -> 1st progress {first_progress_s:>8.3} s");
    println!("  file chosen -> viewer shows {shown_s:>8.3} s   (time to first frame: the page shows the clip once made)");
    println!(
        "native, {} threads             {native_s:>8.3} s   {:>6.1}x real time   browser/native {:.2}",
        rayon::current_num_threads(),
        dur / native_s,
        compute_s / native_s
    );
    println!(
        "native, 1 thread              {native1_s:>8.3} s   {:>6.1}x real time   browser/native {:.2}",
        dur / native1_s,
        compute_s / native1_s
    );
    println!("module linear memory          {:>8.1} MB", memory / 1e6);
    if let Some(h) = heap {
        println!("page JS heap                  {:>8.1} MB", h / 1e6);
    }
    if let Some(p) = pss {
        println!("Chromium, all processes (PSS) {:>8.1} MB", p as f64 / 1e6);
    }
}
