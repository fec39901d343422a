//! unigesture-face: facial animation as ARKit blendshape weights.
//!
//! - BEAT face JSON: `{"names": [51 ARKit names], "frames": [{"time": t, "weights": [51],
//!   "rotation": [...]}]}` at 60 fps ([`read_beat_json`], [`write_beat_json`]). The frame
//!   rate is inferred from `time` (median step, snapped to an integer rate within 0.05 fps).
//! - Frame-rate conversion ([`FaceAnim::resample`]): an exact 2:1 ratio (60 → 30, SPEC §3)
//!   averages pairs, `out[k] = (w[2k] + w[2k+1]) / 2` (an odd last frame is kept as is, so
//!   `n_out = ⌈n/2⌉`, the same count as the body's 120 → 30); any other ratio interpolates
//!   linearly at `t_k = k / target` with `n_out = ⌊(n−1)·target/src⌋ + 1`.
//! - The Live Link Face CSV layout ([`write_arkit_csv`], read back by [`read_arkit_csv`]):
//!   `Timecode,BlendShapeCount,` the 52 shapes in [`LIVE_LINK_52`] order (capitalised, incl.
//!   TongueOut), then `HeadYaw,HeadPitch,HeadRoll,LeftEyeYaw,LeftEyePitch,LeftEyeRoll,
//!   RightEyeYaw,RightEyePitch,RightEyeRoll`; `BlendShapeCount` is 61 (52 + 9 rotations);
//!   timecode `HH:MM:SS:FF.mmm` with `FF.mmm` the (fractional) frame within the second at
//!   the animation's rate rounded to an integer. Shapes missing from the animation
//!   (TongueOut for BEAT) are written as 0; eye rotations are written as 0 (BEAT has none).
//!
//! - [`eyes`]: blinks and gaze sampled from a seed, which generation adds to a face (no audio
//!   decides them, so a regression network averages them away).
//!
//! Bad input is an error naming the file and the problem (wrong name count, a frame with
//! the wrong number of weights, NaN); weights outside [0, 1] are accepted with a warning
//! (solvers overshoot slightly), see [`read_beat_json_checked`].

#![forbid(unsafe_code)]

pub mod eyes;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// BEAT's 51 ARKit names, in the order of BEAT's JSON (alphabetical, no tongueOut).
pub const ARKIT_51: [&str; 51] = [
    "browDownLeft",
    "browDownRight",
    "browInnerUp",
    "browOuterUpLeft",
    "browOuterUpRight",
    "cheekPuff",
    "cheekSquintLeft",
    "cheekSquintRight",
    "eyeBlinkLeft",
    "eyeBlinkRight",
    "eyeLookDownLeft",
    "eyeLookDownRight",
    "eyeLookInLeft",
    "eyeLookInRight",
    "eyeLookOutLeft",
    "eyeLookOutRight",
    "eyeLookUpLeft",
    "eyeLookUpRight",
    "eyeSquintLeft",
    "eyeSquintRight",
    "eyeWideLeft",
    "eyeWideRight",
    "jawForward",
    "jawLeft",
    "jawOpen",
    "jawRight",
    "mouthClose",
    "mouthDimpleLeft",
    "mouthDimpleRight",
    "mouthFrownLeft",
    "mouthFrownRight",
    "mouthFunnel",
    "mouthLeft",
    "mouthLowerDownLeft",
    "mouthLowerDownRight",
    "mouthPressLeft",
    "mouthPressRight",
    "mouthPucker",
    "mouthRight",
    "mouthRollLower",
    "mouthRollUpper",
    "mouthShrugLower",
    "mouthShrugUpper",
    "mouthSmileLeft",
    "mouthSmileRight",
    "mouthStretchLeft",
    "mouthStretchRight",
    "mouthUpperUpLeft",
    "mouthUpperUpRight",
    "noseSneerLeft",
    "noseSneerRight",
];

/// The 52 blendshape columns of a Live Link Face CSV, in its order.
pub const LIVE_LINK_52: [&str; 52] = [
    "EyeBlinkLeft",
    "EyeLookDownLeft",
    "EyeLookInLeft",
    "EyeLookOutLeft",
    "EyeLookUpLeft",
    "EyeSquintLeft",
    "EyeWideLeft",
    "EyeBlinkRight",
    "EyeLookDownRight",
    "EyeLookInRight",
    "EyeLookOutRight",
    "EyeLookUpRight",
    "EyeSquintRight",
    "EyeWideRight",
    "JawForward",
    "JawRight",
    "JawLeft",
    "JawOpen",
    "MouthClose",
    "MouthFunnel",
    "MouthPucker",
    "MouthRight",
    "MouthLeft",
    "MouthSmileLeft",
    "MouthSmileRight",
    "MouthFrownLeft",
    "MouthFrownRight",
    "MouthDimpleLeft",
    "MouthDimpleRight",
    "MouthStretchLeft",
    "MouthStretchRight",
    "MouthRollLower",
    "MouthRollUpper",
    "MouthShrugLower",
    "MouthShrugUpper",
    "MouthPressLeft",
    "MouthPressRight",
    "MouthLowerDownLeft",
    "MouthLowerDownRight",
    "MouthUpperUpLeft",
    "MouthUpperUpRight",
    "BrowDownLeft",
    "BrowDownRight",
    "BrowInnerUp",
    "BrowOuterUpLeft",
    "BrowOuterUpRight",
    "CheekPuff",
    "CheekSquintLeft",
    "CheekSquintRight",
    "NoseSneerLeft",
    "NoseSneerRight",
    "TongueOut",
];

/// The 9 rotation columns after the blendshapes in a Live Link Face CSV.
pub const LIVE_LINK_ROTATIONS: [&str; 9] =
    ["HeadYaw", "HeadPitch", "HeadRoll", "LeftEyeYaw", "LeftEyePitch", "LeftEyeRoll", "RightEyeYaw", "RightEyePitch", "RightEyeRoll"];

/// Indices of the mouth and jaw shapes of [`ARKIT_51`] (for lip-sync metrics).
pub fn mouth_indices() -> Vec<usize> {
    ARKIT_51.iter().enumerate().filter(|(_, n)| n.starts_with("mouth") || n.starts_with("jaw")).map(|(i, _)| i).collect()
}

/// A blendshape animation: `frames × names.len()` weights, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct FaceAnim {
    pub fps: f64,
    pub names: Vec<String>,
    pub weights: Vec<f32>,
    pub frames: usize,
}

#[derive(Debug, thiserror::Error)]
pub enum FaceError {
    #[error(transparent)]
    Io(#[from] unigesture_io::IoError),
    #[error("{}: {message}", path.display())]
    Format { path: PathBuf, message: String },
    /// A face JSON file that does not parse as JSON.
    #[error("{}: not valid JSON at line {}, column {}: {source}", path.display(), source.line(), source.column())]
    Json { path: PathBuf, source: serde_json::Error },
    /// An animation that is inconsistent ([`FaceAnim::validate`]).
    #[error("{0}")]
    Invalid(String),
}

fn fmt_err(path: &Path, message: impl Into<String>) -> FaceError {
    FaceError::Format { path: path.to_path_buf(), message: message.into() }
}

/// `e` about the file at `path`: an invalid animation becomes a format error naming it.
fn at(path: &Path, e: FaceError) -> FaceError {
    match e {
        FaceError::Invalid(m) => fmt_err(path, m),
        other => other,
    }
}

/// A tolerated problem in a face file.
#[derive(Debug, Clone, PartialEq)]
pub struct FaceWarning {
    pub path: PathBuf,
    pub message: String,
}

impl std::fmt::Display for FaceWarning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.path.display(), self.message)
    }
}

impl FaceAnim {
    /// An animation of `frames` frames with all weights zero.
    pub fn zeros(names: &[&str], frames: usize, fps: f64) -> FaceAnim {
        FaceAnim { fps, names: names.iter().map(|s| s.to_string()).collect(), weights: vec![0.0; frames * names.len()], frames }
    }

    pub fn width(&self) -> usize {
        self.names.len()
    }

    /// Weights of frame `i`.
    pub fn frame(&self, i: usize) -> &[f32] {
        let w = self.width();
        &self.weights[i * w..(i + 1) * w]
    }

    pub fn duration(&self) -> f64 {
        self.frames as f64 / self.fps
    }

    /// Index of a shape by name (case-insensitive, so `JawOpen` finds `jawOpen`).
    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n.eq_ignore_ascii_case(name))
    }

    /// Check sizes and values: [`FaceError::Invalid`] for a size mismatch or a non-finite
    /// weight, otherwise the list of weights outside [0, 1] summarised as warnings.
    pub fn validate(&self) -> Result<Vec<String>, FaceError> {
        self.check().map_err(FaceError::Invalid)
    }

    fn check(&self) -> Result<Vec<String>, String> {
        let w = self.width();
        if w == 0 {
            return Err("no blendshape names".into());
        }
        if self.weights.len() != self.frames * w {
            return Err(format!("{} weights for {} frames × {} names", self.weights.len(), self.frames, w));
        }
        if !(self.fps > 0.0 && self.fps.is_finite()) {
            return Err(format!("fps {} is not positive", self.fps));
        }
        if let Some(i) = self.weights.iter().position(|v| !v.is_finite()) {
            return Err(format!("weight of '{}' in frame {} is not a number", self.names[i % w], i / w));
        }
        let out: Vec<usize> = (0..self.weights.len()).filter(|&i| !(0.0..=1.0).contains(&self.weights[i])).collect();
        if out.is_empty() {
            return Ok(Vec::new());
        }
        let (lo, hi) = out.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &i| (a.min(self.weights[i]), b.max(self.weights[i])));
        let first = out[0];
        Ok(vec![format!(
            "{} weights outside [0, 1] (range {lo:.4}..{hi:.4}; first: '{}' in frame {})",
            out.len(),
            self.names[first % w],
            first / w
        )])
    }

    /// Convert to `target_fps`: exact 2:1 averages pairs, other ratios interpolate linearly.
    pub fn resample(&self, target_fps: f64) -> FaceAnim {
        let w = self.width();
        let ratio = self.fps / target_fps;
        if self.frames == 0 || w == 0 || !(target_fps > 0.0) {
            return FaceAnim { fps: target_fps, names: self.names.clone(), weights: Vec::new(), frames: 0 };
        }
        if (ratio - 1.0).abs() < 1e-9 {
            return FaceAnim { fps: target_fps, ..self.clone() };
        }
        let mut weights;
        let frames;
        if (ratio - 2.0).abs() < 1e-9 {
            frames = self.frames.div_ceil(2);
            weights = Vec::with_capacity(frames * w);
            for k in 0..frames {
                let a = self.frame(2 * k);
                if 2 * k + 1 < self.frames {
                    let b = self.frame(2 * k + 1);
                    weights.extend(a.iter().zip(b).map(|(x, y)| 0.5 * (x + y)));
                } else {
                    weights.extend_from_slice(a);
                }
            }
        } else {
            frames = ((self.frames - 1) as f64 / ratio + 1e-9).floor() as usize + 1;
            weights = Vec::with_capacity(frames * w);
            for k in 0..frames {
                let u = k as f64 * ratio;
                let i = (u.floor() as usize).min(self.frames - 1);
                let f = (u - i as f64) as f32;
                let a = self.frame(i);
                if f < 1e-6 || i + 1 >= self.frames {
                    weights.extend_from_slice(a);
                } else {
                    let b = self.frame(i + 1);
                    weights.extend(a.iter().zip(b).map(|(x, y)| x + f * (y - x)));
                }
            }
        }
        FaceAnim { fps: target_fps, names: self.names.clone(), weights, frames }
    }

    /// The same animation with columns reordered/filled to `names` (case-insensitive
    /// match; missing shapes are zero).
    pub fn with_names(&self, names: &[&str]) -> FaceAnim {
        let idx: Vec<Option<usize>> = names.iter().map(|n| self.index_of(n)).collect();
        let mut weights = Vec::with_capacity(self.frames * names.len());
        for f in 0..self.frames {
            let row = self.frame(f);
            weights.extend(idx.iter().map(|i| i.map(|i| row[i]).unwrap_or(0.0)));
        }
        FaceAnim { fps: self.fps, names: names.iter().map(|s| s.to_string()).collect(), weights, frames: self.frames }
    }
}

/// Snap an inferred rate to an integer when within 0.05 fps.
fn snap(fps: f64) -> f64 {
    let r = fps.round();
    if (fps - r).abs() < 0.05 && r > 0.0 {
        r
    } else {
        fps
    }
}

/// Read a BEAT face JSON (warnings dropped; see [`read_beat_json_checked`]).
pub fn read_beat_json(path: impl AsRef<Path>) -> Result<FaceAnim, FaceError> {
    read_beat_json_checked(path).map(|(a, _)| a)
}

/// Read a BEAT face JSON and return the tolerated problems too.
pub fn read_beat_json_checked(path: impl AsRef<Path>) -> Result<(FaceAnim, Vec<FaceWarning>), FaceError> {
    let path = path.as_ref();
    let bytes = unigesture_io::read(path)?;
    parse_beat_json(&bytes, path)
}

/// Parse BEAT face JSON bytes; `path` names the source in errors.
pub fn parse_beat_json(bytes: &[u8], path: &Path) -> Result<(FaceAnim, Vec<FaceWarning>), FaceError> {
    use serde_json::Value;
    let v: Value = serde_json::from_slice(bytes).map_err(|source| FaceError::Json { path: path.to_path_buf(), source })?;
    let obj = v.as_object().ok_or_else(|| fmt_err(path, "expected a JSON object with \"names\" and \"frames\""))?;
    let names = obj.get("names").and_then(Value::as_array).ok_or_else(|| fmt_err(path, "missing \"names\" array"))?;
    let names: Vec<String> = names
        .iter()
        .enumerate()
        .map(|(i, n)| n.as_str().map(str::to_string).ok_or_else(|| fmt_err(path, format!("names[{i}] is not a string"))))
        .collect::<Result<_, _>>()?;
    if names.is_empty() {
        return Err(fmt_err(path, "\"names\" is empty"));
    }
    let frames = obj.get("frames").and_then(Value::as_array).ok_or_else(|| fmt_err(path, "missing \"frames\" array"))?;
    let w = names.len();
    let mut weights = Vec::with_capacity(frames.len() * w);
    let mut times = Vec::with_capacity(frames.len());
    for (i, fr) in frames.iter().enumerate() {
        let ws =
            fr.get("weights").and_then(Value::as_array).ok_or_else(|| fmt_err(path, format!("frames[{i}] has no \"weights\" array")))?;
        if ws.len() != w {
            return Err(fmt_err(path, format!("frames[{i}] has {} weights but \"names\" lists {w}", ws.len())));
        }
        for (k, x) in ws.iter().enumerate() {
            let x = x
                .as_f64()
                .filter(|x| x.is_finite())
                .ok_or_else(|| fmt_err(path, format!("frames[{i}].weights[{k}] ('{}') is not a finite number: {x}", names[k])))?;
            weights.push(x as f32);
        }
        if let Some(t) = fr.get("time") {
            let t = t.as_f64().filter(|t| t.is_finite()).ok_or_else(|| fmt_err(path, format!("frames[{i}].time is not a number")))?;
            times.push(t);
        }
    }
    let mut warnings = Vec::new();
    let fps = if times.len() == frames.len() && times.len() >= 2 {
        let mut dt: Vec<f64> = times.windows(2).map(|p| p[1] - p[0]).collect();
        dt.sort_by(|a, b| a.total_cmp(b));
        let med = dt[dt.len() / 2];
        if !(med > 0.0) {
            return Err(fmt_err(path, "frame times do not increase"));
        }
        snap(1.0 / med)
    } else {
        if frames.len() >= 2 {
            warnings.push(FaceWarning { path: path.to_path_buf(), message: "frames lack \"time\"; assuming 60 fps".into() });
        }
        60.0
    };
    let anim = FaceAnim { fps, names, weights, frames: frames.len() };
    if anim.names.len() != ARKIT_51.len() {
        warnings.push(FaceWarning { path: path.to_path_buf(), message: format!("{} blendshape names (BEAT has 51)", anim.names.len()) });
    }
    match anim.validate() {
        Ok(w) => warnings.extend(w.into_iter().map(|m| FaceWarning { path: path.to_path_buf(), message: m })),
        Err(e) => return Err(at(path, e)),
    }
    Ok((anim, warnings))
}

/// Serialise in BEAT's JSON layout (`time = k / fps`, empty `rotation`).
pub fn beat_json_string(anim: &FaceAnim) -> Result<String, FaceError> {
    anim.validate()?;
    let mut s = String::with_capacity(anim.weights.len() * 12 + 1024);
    s.push_str("{\"names\": [");
    for (i, n) in anim.names.iter().enumerate() {
        if i > 0 {
            s.push_str(", ");
        }
        s.push_str(&serde_json::to_string(n).unwrap_or_else(|_| "\"\"".into()));
    }
    s.push_str("], \"frames\": [");
    for f in 0..anim.frames {
        if f > 0 {
            s.push_str(", ");
        }
        let _ = write!(s, "{{\"time\": {}, \"weights\": [", f as f64 / anim.fps);
        for (k, v) in anim.frame(f).iter().enumerate() {
            if k > 0 {
                s.push_str(", ");
            }
            // Shortest representation that reads back to the same f32.
            let _ = write!(s, "{v}");
        }
        s.push_str("], \"rotation\": []}");
    }
    s.push_str("]}\n");
    Ok(s)
}

/// Write a BEAT face JSON atomically.
pub fn write_beat_json(path: impl AsRef<Path>, anim: &FaceAnim) -> Result<(), FaceError> {
    let path = path.as_ref();
    let s = beat_json_string(anim).map_err(|e| at(path, e))?;
    unigesture_io::write_atomic(path, s.as_bytes())?;
    Ok(())
}

/// `HH:MM:SS:FF.mmm` for frame `k` at `fps` (FF counted at the integer-rounded rate).
pub fn timecode(k: usize, fps: f64) -> String {
    let t = k as f64 / fps;
    let rate = fps.round().max(1.0);
    let mut secs = t.floor();
    let mut ff = (t - secs) * rate;
    // Guard rounding: 29.9995 frames -> next second.
    if (ff * 1000.0).round() / 1000.0 >= rate {
        secs += 1.0;
        ff = 0.0;
    }
    let s = secs as u64;
    format!("{:02}:{:02}:{:02}:{:06.3}", s / 3600, (s / 60) % 60, s % 60, ff)
}

/// Head rotation per frame for the CSV: yaw, pitch, roll (the app's units, radians in
/// current Live Link Face versions).
pub type HeadRotation = [f32; 3];

/// CSV text in the Live Link Face layout.
pub fn arkit_csv_string(anim: &FaceAnim, head: Option<&[HeadRotation]>) -> Result<String, FaceError> {
    anim.validate()?;
    if let Some(h) = head {
        if h.len() != anim.frames {
            return Err(FaceError::Invalid(format!("{} head rotations for {} frames", h.len(), anim.frames)));
        }
        if h.iter().flatten().any(|v| !v.is_finite()) {
            return Err(FaceError::Invalid("head rotation is not a number".into()));
        }
    }
    let idx: Vec<Option<usize>> = LIVE_LINK_52.iter().map(|n| anim.index_of(n)).collect();
    let mut s = String::with_capacity(anim.frames * 62 * 9 + 1024);
    s.push_str("Timecode,BlendShapeCount");
    for n in LIVE_LINK_52.iter().chain(LIVE_LINK_ROTATIONS.iter()) {
        s.push(',');
        s.push_str(n);
    }
    s.push('\n');
    for f in 0..anim.frames {
        let row = anim.frame(f);
        let _ = write!(s, "{},{}", timecode(f, anim.fps), LIVE_LINK_52.len() + LIVE_LINK_ROTATIONS.len());
        for i in &idx {
            let v = i.map(|i| row[i]).unwrap_or(0.0);
            let _ = write!(s, ",{v}");
        }
        let h = head.map(|h| h[f]).unwrap_or([0.0; 3]);
        let _ = write!(s, ",{},{},{}", h[0], h[1], h[2]);
        s.push_str(",0,0,0,0,0,0\n");
    }
    Ok(s)
}

/// Write the Live Link Face CSV atomically; `head` gives yaw, pitch, roll per frame.
pub fn write_arkit_csv(path: impl AsRef<Path>, anim: &FaceAnim, head: Option<&[HeadRotation]>) -> Result<(), FaceError> {
    let path = path.as_ref();
    let s = arkit_csv_string(anim, head).map_err(|e| at(path, e))?;
    unigesture_io::write_atomic(path, s.as_bytes())?;
    Ok(())
}

/// Read a Live Link Face CSV (ours or the app's): the 52 shapes under their ARKit
/// (camelCase) names in [`LIVE_LINK_52`] order, head rotations, and the rate from the
/// timecodes (`fps_hint` when they cannot tell, e.g. a single row).
pub fn read_arkit_csv(path: impl AsRef<Path>, fps_hint: f64) -> Result<(FaceAnim, Vec<HeadRotation>), FaceError> {
    let path = path.as_ref();
    let text = unigesture_io::read_to_string(path)?;
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    let (_, header) = lines.next().ok_or_else(|| fmt_err(path, "empty CSV"))?;
    let cols: Vec<&str> = header.split(',').map(str::trim).collect();
    if cols.first().map(|c| !c.eq_ignore_ascii_case("Timecode")).unwrap_or(true) {
        return Err(fmt_err(path, "line 1: first column is not 'Timecode' (not a Live Link Face CSV)"));
    }
    let find = |n: &str| cols.iter().position(|c| c.eq_ignore_ascii_case(n));
    let shape_cols: Vec<Option<usize>> = LIVE_LINK_52.iter().map(|n| find(n)).collect();
    if shape_cols.iter().all(Option::is_none) {
        return Err(fmt_err(path, "line 1: no ARKit blendshape columns"));
    }
    let head_cols: Vec<Option<usize>> = LIVE_LINK_ROTATIONS[..3].iter().map(|n| find(n)).collect();
    let mut weights = Vec::new();
    let mut head = Vec::new();
    let mut tcs = Vec::new();
    let mut frames = 0;
    for (no, l) in lines {
        let vals: Vec<&str> = l.split(',').map(str::trim).collect();
        if vals.len() != cols.len() {
            return Err(fmt_err(path, format!("line {}: {} fields, header has {}", no + 1, vals.len(), cols.len())));
        }
        let num = |c: usize| -> Result<f32, FaceError> {
            vals[c]
                .parse::<f32>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| fmt_err(path, format!("line {}: column '{}' is not a number: '{}'", no + 1, cols[c], vals[c])))
        };
        for c in &shape_cols {
            weights.push(match c {
                Some(c) => num(*c)?,
                None => 0.0,
            });
        }
        let mut h = [0.0f32; 3];
        for (k, c) in head_cols.iter().enumerate() {
            if let Some(c) = c {
                h[k] = num(*c)?;
            }
        }
        head.push(h);
        tcs.push(parse_timecode(vals[0]));
        frames += 1;
    }
    // Rate: frames per second from timecodes that advance by whole seconds.
    let mut fps = fps_hint;
    if let (Some(Some(first)), Some(Some(last))) = (tcs.first(), tcs.last()) {
        let (s0, f0) = *first;
        let (s1, f1) = *last;
        if s1 > s0 && frames > 1 {
            // Rate r solves (s1 - s0) + (f1 - f0) / r = (frames - 1) / r.
            let r = ((frames - 1) as f64 - (f1 - f0)) / (s1 - s0) as f64;
            if r > 0.0 {
                fps = snap(r);
            }
        }
    }
    let names: Vec<String> = LIVE_LINK_52.iter().map(|n| lower_first(n)).collect();
    Ok((FaceAnim { fps, names, weights, frames }, head))
}

fn lower_first(s: &str) -> String {
    let mut c = s.chars();
    match c.next() {
        Some(f) => f.to_lowercase().collect::<String>() + c.as_str(),
        None => String::new(),
    }
}

/// `HH:MM:SS:FF.mmm` → (whole seconds, fractional frame).
fn parse_timecode(s: &str) -> Option<(u64, f64)> {
    let p: Vec<&str> = s.split(':').collect();
    if p.len() != 4 {
        return None;
    }
    let h: u64 = p[0].parse().ok()?;
    let m: u64 = p[1].parse().ok()?;
    let sec: u64 = p[2].parse().ok()?;
    let ff: f64 = p[3].parse().ok()?;
    Some((h * 3600 + m * 60 + sec, ff))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn anim(frames: usize, fps: f64) -> FaceAnim {
        let mut a = FaceAnim::zeros(&ARKIT_51, frames, fps);
        for f in 0..frames {
            for k in 0..51 {
                a.weights[f * 51 + k] = ((f * 7 + k * 3) % 100) as f32 / 100.0;
            }
        }
        a
    }

    #[test]
    fn name_tables() {
        assert_eq!(ARKIT_51.len(), 51);
        let mut sorted = ARKIT_51.to_vec();
        sorted.sort();
        assert_eq!(sorted, ARKIT_51.to_vec(), "BEAT's order is alphabetical");
        assert!(!ARKIT_51.iter().any(|n| n.eq_ignore_ascii_case("tongueOut")));
        // Every BEAT name appears in the Live Link list (case-insensitively), plus TongueOut.
        for n in ARKIT_51 {
            assert_eq!(LIVE_LINK_52.iter().filter(|m| m.eq_ignore_ascii_case(n)).count(), 1, "{n}");
        }
        assert_eq!(LIVE_LINK_52[51], "TongueOut");
        assert_eq!(mouth_indices().len(), 27);
    }

    #[test]
    fn json_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("1_wayne_0_1_1.json");
        let a = anim(37, 60.0);
        write_beat_json(&p, &a).unwrap();
        let (b, w) = read_beat_json_checked(&p).unwrap();
        assert!(w.is_empty(), "{w:?}");
        assert_eq!(b, a);
    }

    #[test]
    fn json_errors_name_file_and_problem() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("bad.json");
        let names = serde_json::to_string(&ARKIT_51.to_vec()).unwrap();
        let w51 = vec!["0.1"; 51].join(",");
        let w50 = vec!["0.1"; 50].join(",");
        let cases = [
            ("[1,2]".to_string(), "expected a JSON object"),
            ("{\"names\": [], \"frames\": []}".to_string(), "empty"),
            (format!("{{\"names\": {names}, \"frames\": [{{\"time\":0,\"weights\":[{w50}]}}]}}"), "has 50 weights but \"names\" lists 51"),
            (format!("{{\"names\": {names}, \"frames\": [{{\"time\":0,\"weights\":[{w51},]}}]}}"), "not valid JSON"),
            (format!("{{\"names\": {names}, \"frames\": [{{\"time\":0,\"weights\":[\"x\",{w50}]}}]}}"), "browDownLeft"),
            (format!("{{\"names\": {names}}}"), "missing \"frames\""),
        ];
        for (text, needle) in cases {
            std::fs::write(&p, text).unwrap();
            let e = read_beat_json(&p).unwrap_err().to_string();
            assert!(e.contains("bad.json") && e.contains(needle), "{e} lacks {needle}");
        }
        // Out-of-range weights are a warning, not an error; fps inferred from time.
        let w = format!("1.2,{}", vec!["0.5"; 50].join(","));
        std::fs::write(&p, format!("{{\"names\": {names}, \"frames\": [{{\"time\":0.0,\"weights\":[{w}]}},{{\"time\":0.0166667,\"weights\":[{w}]}},{{\"time\":0.0333333,\"weights\":[{w}]}}]}}")).unwrap();
        let (a, warn) = read_beat_json_checked(&p).unwrap();
        assert_eq!(a.fps, 60.0);
        assert_eq!(warn.len(), 1);
        assert!(warn[0].to_string().contains("outside [0, 1]"), "{}", warn[0]);
        // Writing NaN is refused.
        let mut bad = anim(2, 60.0);
        bad.weights[3] = f32::NAN;
        let e = write_beat_json(dir.path().join("out.json"), &bad).unwrap_err().to_string();
        assert!(e.contains("out.json") && e.contains("browOuterUpLeft"), "{e}");
    }

    #[test]
    fn resample_60_to_30_averages_pairs() {
        let a = anim(5, 60.0);
        let b = a.resample(30.0);
        assert_eq!(b.frames, 3);
        assert_eq!(b.fps, 30.0);
        for k in 0..51 {
            assert!((b.frame(0)[k] - 0.5 * (a.frame(0)[k] + a.frame(1)[k])).abs() < 1e-7);
            assert!((b.frame(1)[k] - 0.5 * (a.frame(2)[k] + a.frame(3)[k])).abs() < 1e-7);
            assert_eq!(b.frame(2)[k], a.frame(4)[k]);
        }
        // Other ratio: linear; a ramp stays a ramp.
        let mut r = FaceAnim::zeros(&["jawOpen"], 61, 60.0);
        for f in 0..61 {
            r.weights[f] = f as f32 / 60.0;
        }
        let c = r.resample(25.0);
        assert_eq!(c.frames, 26);
        for k in 0..26 {
            assert!((c.weights[k] - k as f32 / 25.0).abs() < 1e-6);
        }
    }

    #[test]
    fn timecodes() {
        assert_eq!(timecode(0, 30.0), "00:00:00:00.000");
        assert_eq!(timecode(29, 30.0), "00:00:00:29.000");
        assert_eq!(timecode(30, 30.0), "00:00:01:00.000");
        assert_eq!(timecode(30 * 3661 + 7, 30.0), "01:01:01:07.000");
        assert_eq!(timecode(1, 60.0), "00:00:00:01.000");
    }

    #[test]
    fn arkit_csv_layout_and_read_back() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("face.csv");
        let a = anim(45, 30.0);
        let head: Vec<HeadRotation> = (0..45).map(|f| [f as f32 * 0.01, -0.02, 0.03]).collect();
        write_arkit_csv(&p, &a, Some(&head)).unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        let mut lines = text.lines();
        let header = lines.next().unwrap();
        assert!(header.starts_with("Timecode,BlendShapeCount,EyeBlinkLeft,EyeLookDownLeft,"));
        assert!(header
            .ends_with(",TongueOut,HeadYaw,HeadPitch,HeadRoll,LeftEyeYaw,LeftEyePitch,LeftEyeRoll,RightEyeYaw,RightEyePitch,RightEyeRoll"));
        assert_eq!(header.split(',').count(), 2 + 52 + 9);
        let first: Vec<&str> = lines.next().unwrap().split(',').collect();
        assert_eq!(first[0], "00:00:00:00.000");
        assert_eq!(first[1], "61");
        let jaw = LIVE_LINK_52.iter().position(|n| *n == "JawOpen").unwrap();
        assert_eq!(first[2 + jaw].parse::<f32>().unwrap(), a.frame(0)[a.index_of("jawOpen").unwrap()]);
        assert_eq!(first[2 + 51], "0", "TongueOut absent in BEAT: 0");
        let (b, h) = read_arkit_csv(&p, 60.0).unwrap();
        assert_eq!(b.fps, 30.0);
        assert_eq!(h, head);
        let b51 = b.with_names(&ARKIT_51);
        assert_eq!(b51.weights, a.weights);
        // Wrong head length is refused with the file name.
        let e = write_arkit_csv(&p, &a, Some(&head[..3])).unwrap_err().to_string();
        assert!(e.contains("face.csv") && e.contains("3 head rotations"), "{e}");
    }

    #[test]
    fn mutated_face_json_and_csv_never_panic_and_errors_name_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let mut anim = FaceAnim::zeros(&ARKIT_51, 12, 60.0);
        for (k, w) in anim.weights.iter_mut().enumerate() {
            *w = (k % 7) as f32 * 0.1;
        }
        let n = unigesture_testkit::fuzz::cases(200);
        let json_path = dir.path().join("mutated.json");
        let valid = beat_json_string(&anim).unwrap();
        let (ok, bad) = unigesture_testkit::fuzz::never_panics(valid.as_bytes(), 2, n, |bytes| match parse_beat_json(bytes, &json_path) {
            Ok((a, _)) => {
                assert!(a.weights.iter().all(|w| w.is_finite()), "a non-finite weight was accepted");
                true
            }
            Err(e) => {
                assert!(e.to_string().contains("mutated.json"), "{e}");
                false
            }
        });
        eprintln!("face JSON: {n} mutated files, {ok} read, {bad} refused");
        assert!(ok > 0 && bad > 0);
        let csv_path = dir.path().join("mutated.csv");
        let valid_csv = dir.path().join("valid.csv");
        write_arkit_csv(&valid_csv, &anim, None).unwrap();
        let valid = std::fs::read(&valid_csv).unwrap();
        let (ok, bad) = unigesture_testkit::fuzz::never_panics(&valid, 3, n, |bytes| {
            std::fs::write(&csv_path, bytes).unwrap();
            match read_arkit_csv(&csv_path, 60.0) {
                Ok((a, _)) => {
                    assert!(a.weights.iter().all(|w| w.is_finite()) && a.fps.is_finite() && a.fps > 0.0, "non-finite values accepted");
                    true
                }
                Err(e) => {
                    assert!(e.to_string().contains("mutated.csv"), "{e}");
                    false
                }
            }
        });
        eprintln!("ARKit CSV: {n} mutated files, {ok} read, {bad} refused");
        assert!(ok > 0 && bad > 0);
    }
}
