//! `unigesture inspect FILE`: what a BVH, BEAT face JSON or audio file holds and the
//! problems found. The kind is recognised from the content (a BVH starts with
//! `HIERARCHY`, a face JSON with `{`), everything else is tried as audio.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use unigesture_face::ARKIT_51;
use unigesture_motion::{Bvh, BvhWarningKind};

#[derive(clap::Args)]
pub struct Args {
    /// A .bvh, BEAT face .json or audio file (WAV/FLAC/MP3/OGG, recognised by content).
    pub file: PathBuf,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let bytes = unigesture_io::read(&args.file)?;
    let head: Vec<u8> = bytes.iter().take(64).copied().collect();
    let text = String::from_utf8_lossy(&head);
    let trimmed = text.trim_start_matches('\u{feff}').trim_start();
    let mut o = String::new();
    if trimmed.starts_with("HIERARCHY") {
        inspect_bvh(&args.file, &mut o)?;
    } else if trimmed.starts_with('{') {
        inspect_face(&args.file, &mut o)?;
    } else {
        inspect_audio(&args.file, &mut o)?;
    }
    // A reader that closed the pipe early (`| head`) is not an error.
    let mut out = std::io::stdout().lock();
    match out.write_all(o.as_bytes()).and_then(|_| out.flush()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        r => Ok(r?),
    }
}

fn inspect_bvh(path: &Path, o: &mut String) -> anyhow::Result<()> {
    let (bvh, warnings) = Bvh::read(path)?;
    let declared = warnings
        .iter()
        .find_map(|w| match w.kind {
            BvhWarningKind::FrameCountMismatch { declared, .. } => Some(declared),
            _ => None,
        })
        .unwrap_or(bvh.frames);
    let mut orders: BTreeMap<String, usize> = BTreeMap::new();
    for j in bvh.joints.iter().filter(|j| j.channels.iter().any(|c| c.is_rotation())) {
        *orders.entry(format!("{:?}", j.rotation_order())).or_default() += 1;
    }
    let mut layouts: BTreeMap<usize, usize> = BTreeMap::new();
    for j in &bvh.joints {
        *layouts.entry(j.channels.len()).or_default() += 1;
    }
    let end_sites = bvh.joints.iter().filter(|j| j.end_site.is_some()).count();
    let _ = writeln!(o, "{}: BVH", path.display());
    let _ = writeln!(
        o,
        "  joints:     {} (root {}, {} End Sites)",
        bvh.joints.len(),
        bvh.joints.first().map(|j| j.name.as_str()).unwrap_or("-"),
        end_sites
    );
    let layout: Vec<String> = layouts.iter().map(|(c, n)| format!("{n} with {c}")).collect();
    let _ = writeln!(o, "  channels:   {} per frame ({})", bvh.num_channels(), layout.join(", "));
    let ord: Vec<String> = orders.iter().map(|(o, n)| format!("{o} x{n}")).collect();
    let _ = writeln!(o, "  rotation:   {}", if ord.is_empty() { "none".into() } else { ord.join(", ") });
    let _ = writeln!(o, "  frames:     {} present, {} declared", bvh.frames, declared);
    let _ = writeln!(o, "  frame time: {:.6} s ({} fps)", bvh.frame_time, bvh.fps());
    let _ = writeln!(o, "  duration:   {:.3} s", bvh.duration());
    let beat = unigesture_motion::beat_bvh();
    let same =
        bvh.joints.len() == beat.joints.len() && bvh.joints.iter().zip(&beat.joints).all(|(a, b)| a.name == b.name && a.parent == b.parent);
    let _ = writeln!(o, "  skeleton:   {}", if same { "BEAT (75 joints, same hierarchy)" } else { "not the BEAT hierarchy" });
    problems(o, warnings.iter().map(|w| w.to_string()).collect())
}

fn inspect_face(path: &Path, o: &mut String) -> anyhow::Result<()> {
    let (anim, warnings) = unigesture_face::read_beat_json_checked(path)?;
    let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
    for &v in &anim.weights {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    let missing: Vec<&str> = ARKIT_51.iter().copied().filter(|n| anim.index_of(n).is_none()).collect();
    let extra: Vec<&str> = anim.names.iter().map(String::as_str).filter(|n| !ARKIT_51.iter().any(|a| a.eq_ignore_ascii_case(n))).collect();
    let _ = writeln!(o, "{}: BEAT face JSON", path.display());
    let _ = writeln!(
        o,
        "  names:    {} ({})",
        anim.width(),
        if missing.is_empty() && extra.is_empty() { "the 51 ARKit names" } else { "not BEAT's 51" }
    );
    let _ = writeln!(o, "  frames:   {}", anim.frames);
    let _ = writeln!(o, "  fps:      {}", anim.fps);
    let _ = writeln!(o, "  duration: {:.3} s", anim.duration());
    if anim.weights.is_empty() {
        let _ = writeln!(o, "  range:    - (no frames)");
    } else {
        let _ = writeln!(o, "  range:    [{lo:.4}, {hi:.4}]");
    }
    let mut p: Vec<String> = warnings.iter().map(|w| w.to_string()).collect();
    if !missing.is_empty() {
        p.push(format!("missing ARKit names: {}", missing.join(", ")));
    }
    if !extra.is_empty() {
        p.push(format!("names outside BEAT's 51: {}", extra.join(", ")));
    }
    problems(o, p)
}

fn inspect_audio(path: &Path, o: &mut String) -> anyhow::Result<()> {
    let d = match unigesture_audio::decode_file(path) {
        Ok(d) => d,
        Err(e @ unigesture_audio::AudioError::Unsupported { .. }) => {
            anyhow::bail!("{e}\n(inspect reads BVH files (they start with HIERARCHY), BEAT face JSON (starts with '{{') and audio)")
        }
        Err(e) => return Err(e.into()),
    };
    let _ = writeln!(o, "{}: audio", path.display());
    let _ = writeln!(o, "  container:   {}", d.container);
    let _ = writeln!(o, "  codec:       {}", d.codec);
    let _ = writeln!(o, "  channels:    {}", d.channels);
    let _ = writeln!(o, "  sample rate: {} Hz", d.waveform.sample_rate);
    let _ = writeln!(o, "  bits:        {}", d.bits_per_sample.map(|b| b.to_string()).unwrap_or_else(|| "- (lossy)".into()));
    let _ = writeln!(o, "  duration:    {:.3} s ({} samples)", d.waveform.duration_s(), d.waveform.samples.len());
    let mut p = d.warnings.clone();
    if d.waveform.sample_rate != unigesture_audio::SPEECH_RATE {
        p.push(format!("{} Hz: resampled to 16 kHz when loaded for training", d.waveform.sample_rate));
    }
    if d.channels > 1 {
        p.push(format!("{} channels: mixed to mono when loaded", d.channels));
    }
    problems(o, p)
}

fn problems(o: &mut String, p: Vec<String>) -> anyhow::Result<()> {
    if p.is_empty() {
        let _ = writeln!(o, "  problems:   none");
    } else {
        let _ = writeln!(o, "  problems:");
        for w in p {
            let _ = writeln!(o, "    {w}");
        }
    }
    Ok(())
}
