//! Load one take as the models see it: body at `fps` (the 453-d source, via
//! [`BodyMotion::from_bvh`] with slerp resampling), face at `fps` (51 ARKit weights in
//! BEAT's order; 60 → 30 averages pairs), audio as 16 kHz mono.
//!
//! The three streams are truncated to their common duration: `T = min(body frames,
//! face frames, ⌊audio seconds · fps⌋)` frames and `round(T / fps · 16000)` samples.
//! A stream that is more than one second longer or shorter than the others is reported
//! in `warnings` (real BEAT takes disagree by a few frames; more means a broken file).

use crate::index::{Part, TakeFiles};
use crate::DataError;
use crate::TakeId;
use unigesture_audio::{Waveform, SPEECH_RATE};
use unigesture_face::{FaceAnim, ARKIT_51};
use unigesture_motion::{BodyMotion, Bvh};

/// A loaded take, all streams `frames` long at `fps`.
#[derive(Debug, Clone)]
pub struct Take {
    pub id: TakeId,
    pub fps: f64,
    pub body: BodyMotion,
    pub face: FaceAnim,
    pub audio: Waveform,
    /// What the readers tolerated and what truncation cut, each naming the file.
    pub warnings: Vec<String>,
}

impl Take {
    pub fn frames(&self) -> usize {
        self.body.frames()
    }
    pub fn duration(&self) -> f64 {
        self.frames() as f64 / self.fps
    }
}

/// Load `files` (needs .bvh, .json and .wav) at `fps` (module doc).
pub fn load_take(files: &TakeFiles, fps: f64) -> Result<Take, DataError> {
    if !(fps > 0.0 && fps.is_finite()) {
        return Err(DataError::Invalid(format!("{}: fps {fps} is not positive", files.id)));
    }
    let need = |p: Part| files.get(p).ok_or_else(|| DataError::MissingPart { take: files.id.to_string(), part: p.ext() });
    let (bvh_path, json_path, wav_path) = (need(Part::Bvh)?, need(Part::Json)?, need(Part::Wav)?);
    let mut warnings = Vec::new();

    let (bvh, bw) = Bvh::read(bvh_path)?;
    warnings.extend(bw.iter().map(|w| w.to_string()));
    let mut body = BodyMotion::from_bvh(&bvh, fps).map_err(|source| DataError::Motion { path: bvh_path.to_path_buf(), source })?;

    let (face_src, fw) = unigesture_face::read_beat_json_checked(json_path)?;
    warnings.extend(fw.iter().map(|w| w.to_string()));
    let missing: Vec<&str> = ARKIT_51.iter().copied().filter(|n| face_src.index_of(n).is_none()).collect();
    if !missing.is_empty() {
        warnings.push(format!("{}: missing ARKit shapes set to 0: {}", json_path.display(), missing.join(", ")));
    }
    let mut face = face_src.with_names(&ARKIT_51).resample(fps);

    let (mut audio, dec) = unigesture_audio::load_speech(wav_path)?;
    warnings.extend(dec.warnings.iter().map(|w| format!("{}: {w}", wav_path.display())));
    debug_assert_eq!(audio.sample_rate, SPEECH_RATE);

    let audio_frames = (audio.duration_s() * fps + 1e-6).floor() as usize;
    let t = body.frames().min(face.frames).min(audio_frames);
    if t == 0 {
        return Err(DataError::Format {
            path: bvh_path.to_path_buf(),
            message: format!(
                "no common duration: body {} frames, face {} frames, audio {:.3} s",
                body.frames(),
                face.frames,
                audio.duration_s()
            ),
        });
    }
    for (what, path, n) in [("body", bvh_path, body.frames()), ("face", json_path, face.frames), ("audio", wav_path, audio_frames)] {
        if n as f64 - t as f64 > fps {
            warnings.push(format!(
                "{}: {what} is {:.2} s longer than the take's common duration {:.2} s; cut",
                path.display(),
                (n - t) as f64 / fps,
                t as f64 / fps
            ));
        }
    }
    body.root.truncate(t);
    body.rotations.truncate(t * body.joints);
    face.weights.truncate(t * face.width());
    face.frames = t;
    audio.samples.truncate((t as f64 / fps * audio.sample_rate as f64).round() as usize);
    Ok(Take { id: files.id.clone(), fps, body, face, audio, warnings })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::{synth_take, write_take, SynthRules};

    fn one_take(dir: &std::path::Path, seconds: f64) -> TakeFiles {
        let rules = SynthRules::default();
        let id = TakeId::new(2, "scott", 0, 9, 9);
        let take = synth_take(&rules, &id, seconds, 5);
        write_take(dir, &take, &rules).unwrap();
        TakeFiles::beat_layout(dir, id)
    }

    #[test]
    fn truncates_to_the_common_duration_and_says_so() {
        let tmp = tempfile::tempdir().unwrap();
        let files = one_take(tmp.path(), 4.0);
        // Replace the audio by its first 1.5 s: body and face are 2.5 s longer.
        let (wav, _) = unigesture_audio::load_speech(files.wav.as_ref().unwrap()).unwrap();
        let short = Waveform::new(wav.samples[..24_000].to_vec(), 16_000);
        unigesture_audio::write_wav(files.wav.as_ref().unwrap(), &short, 16).unwrap();
        let take = load_take(&files, 30.0).unwrap();
        assert_eq!(take.frames(), 45);
        assert_eq!(take.face.frames, 45);
        assert_eq!(take.face.weights.len(), 45 * 51);
        assert_eq!(take.body.rotations.len(), 45 * 75);
        assert_eq!(take.audio.samples.len(), 24_000);
        assert_eq!(take.warnings.len(), 2, "{:?}", take.warnings);
        assert!(take.warnings[0].contains(".bvh") && take.warnings[0].contains("body is 2.50 s longer"), "{:?}", take.warnings);
        assert!(take.warnings[1].contains(".json"), "{:?}", take.warnings);
    }

    #[test]
    fn errors_name_the_file() {
        let tmp = tempfile::tempdir().unwrap();
        let mut files = one_take(tmp.path(), 2.0);
        let bvh = files.bvh.clone().unwrap();
        std::fs::write(&bvh, "HIERARCHY\nROOT Hips\n{\n\tOFFSET 0 zero 0\n").unwrap();
        let e = load_take(&files, 30.0).unwrap_err().to_string();
        assert!(e.contains("2_scott_0_9_9.bvh"), "{e}");
        files.json = None;
        let e = load_take(&files, 30.0).unwrap_err().to_string();
        assert_eq!(e, "2_scott_0_9_9: no .json file");
        let files = one_take(tmp.path(), 2.0);
        std::fs::write(files.wav.as_ref().unwrap(), b"").unwrap();
        let e = load_take(&files, 30.0).unwrap_err().to_string();
        assert!(e.contains("2_scott_0_9_9.wav"), "{e}");
    }
}
