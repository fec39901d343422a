//! Features of audio that arrives in pieces (`unigesture live`): frames at a motion frame rate,
//! each computed as soon as the audio it depends on has arrived.
//!
//! Frame `i` at `fps` reads the front end's native frames at position `p_i = i · native_fps / fps`
//! (linear interpolation between `floor(p_i)` and `floor(p_i) + 1`): a fixed time grid, frame `i`
//! at `i / fps` seconds. Offline [`AudioFeatures::extract`] instead stretches the native frames
//! over the clip with align-corners semantics (SPEC §4), whose grid depends on the clip's length:
//! the two agree at the start and drift apart linearly to one output frame (33 ms at 30 fps) at
//! the end of a clip (tested). A stream cannot know where the clip ends, so it uses the fixed grid.
//!
//! Native frame `t` is centred on sample `t · hop` (`hop = rate / native_fps`) and final once
//! [`ReceptiveField::after`] samples past its centre have arrived (or the stream is finished:
//! the end is zero-padded as offline). Each [`FeatureStream::push`] runs the front end on the
//! kept audio from [`ReceptiveField::before`] samples before the first native frame still
//! needed, so for an exact field (`mel`) every native frame equals the offline one bit for bit
//! (tested); the audio before that is dropped, so memory stays bounded however long it runs.
//! A frame is ready at most `after + hop` samples plus one output frame after its centre: 32 ms +
//! 10 ms + a frame for `mel`.

use std::ops::Range;

use unigesture_audio::Waveform;

use crate::{AudioFeatures, FeatureError, ReceptiveField};

/// Incremental features at `fps` (module docs).
#[derive(Debug, Clone)]
pub struct FeatureStream {
    fps: f64,
    rate: u32,
    native_fps: f64,
    hop: usize,
    field: ReceptiveField,
    dim: usize,
    /// Audio kept, starting at global sample `audio_start`.
    audio: Vec<f32>,
    audio_start: usize,
    /// Output frames computed, starting at global frame `frames_start`.
    frames: Vec<f32>,
    frames_start: usize,
    finished: bool,
}

impl FeatureStream {
    /// A stream through `front` (its sample rate is `rate`), frames at `fps`.
    pub fn new(front: &dyn AudioFeatures, rate: u32, fps: f64) -> Result<Self, FeatureError> {
        let native_fps = front.native_fps();
        let bad = |reason: String| FeatureError::BadSpec { spec: front.name(), reason };
        if !(fps > 0.0 && fps.is_finite() && native_fps > 0.0) {
            return Err(bad(format!("cannot stream at {fps} fps from a front end at {native_fps} fps")));
        }
        let hop = (rate as f64 / native_fps).round() as usize;
        if hop == 0 || (hop as f64 * native_fps - rate as f64).abs() > 1e-6 {
            return Err(bad(format!("streaming needs a whole number of samples per native frame ({rate} Hz / {native_fps} fps)")));
        }
        Ok(Self {
            fps,
            rate,
            native_fps,
            hop,
            field: front.receptive_field(),
            dim: front.dim(),
            audio: Vec::new(),
            audio_start: 0,
            frames: Vec::new(),
            frames_start: 0,
            finished: false,
        })
    }

    /// Values per frame.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The front end's receptive field (whether the stream is exact, and its look-ahead).
    pub fn receptive_field(&self) -> ReceptiveField {
        self.field
    }

    /// Samples received so far.
    pub fn received(&self) -> usize {
        self.audio_start + self.audio.len()
    }

    /// Frames final so far (`0..ready()`; the oldest may have been forgotten).
    pub fn ready(&self) -> usize {
        self.frames_start + self.frames.len() / self.dim
    }

    /// Whether [`Self::finish`] has run.
    pub fn is_finished(&self) -> bool {
        self.finished
    }

    /// The features of frames `range` (row-major, `dim` per frame). Panics when the range is not
    /// ready or was forgotten (a programming error of the caller).
    pub fn frames(&self, range: Range<usize>) -> &[f32] {
        assert!(range.start >= self.frames_start && range.end <= self.ready(), "frames {range:?} not held");
        let off = |f: usize| (f - self.frames_start) * self.dim;
        &self.frames[off(range.start)..off(range.end)]
    }

    /// Drop the frames before `frame` (the caller will not read them again).
    pub fn forget_before(&mut self, frame: usize) {
        let frame = frame.min(self.ready());
        if frame > self.frames_start {
            self.frames.drain(..(frame - self.frames_start) * self.dim);
            self.frames_start = frame;
        }
    }

    /// Append `samples` (at the stream's rate) and compute every frame that became final.
    pub fn push(&mut self, front: &dyn AudioFeatures, samples: &[f32]) -> Result<(), FeatureError> {
        if self.finished {
            return Err(FeatureError::BadFrameCount { n_frames: self.ready(), reason: "audio pushed after the stream finished".into() });
        }
        if let Some(i) = samples.iter().position(|s| !s.is_finite()) {
            return Err(FeatureError::NonFinite { extractor: front.name(), index: self.received() + i });
        }
        self.audio.extend_from_slice(samples);
        self.compute(front)
    }

    /// The audio has ended: compute the remaining frames (`frames_for(duration, fps)` in all, the
    /// end zero-padded as offline).
    pub fn finish(&mut self, front: &dyn AudioFeatures) -> Result<(), FeatureError> {
        if !self.finished {
            self.finished = true;
            self.compute(front)?;
        }
        Ok(())
    }

    /// Native position of output frame `i`.
    fn position(&self, i: usize) -> f64 {
        i as f64 * self.native_fps / self.fps
    }

    fn compute(&mut self, front: &dyn AudioFeatures) -> Result<(), FeatureError> {
        let received = self.received();
        let total = if self.finished { crate::frames_for(received as f64 / self.rate as f64, self.fps) } else { usize::MAX };
        let next = self.ready();
        if next >= total || received == 0 {
            return Ok(());
        }
        // Native frames final now (global count), from what has arrived.
        let final_native = if self.finished {
            usize::MAX
        } else if received >= self.field.after {
            (received - self.field.after) / self.hop + 1
        } else {
            0
        };
        let first_native = self.position(next).floor() as usize;
        if !self.finished && first_native + 1 >= final_native {
            return Ok(());
        }
        // Run the front end from `before` samples ahead of the first native frame needed, on a
        // multiple of the hop so window frame k is global native frame w0/hop + k.
        let w0 = first_native.saturating_sub(self.field.before.div_ceil(self.hop)) * self.hop;
        let w0 = w0.max(self.audio_start.div_ceil(self.hop) * self.hop);
        let window = &self.audio[w0 - self.audio_start..];
        let native = front.extract_native(&Waveform::new(window.to_vec(), self.rate))?;
        if native.dim != self.dim {
            return Err(FeatureError::BadWidth { extractor: front.name(), got: native.dim, expected: self.dim });
        }
        let g0 = w0 / self.hop;
        let have = (g0 + native.frames).min(final_native);
        let mut i = next;
        while i < total {
            let p = self.position(i);
            let i0 = p.floor() as usize;
            let w = (p - i0 as f64) as f32;
            if !self.finished && i0 + 1 >= have {
                break;
            }
            let last = have.saturating_sub(1).max(g0);
            let (a, b) = (i0.min(last) - g0, (i0 + 1).min(last) - g0);
            let (ra, rb) = (native.row(a), native.row(b));
            self.frames.extend(ra.iter().zip(rb).map(|(x, y)| (1.0 - w) * x + w * y));
            i += 1;
        }
        // Keep the audio the next frame's native frames can still read.
        let keep_from = (self.position(i).floor() as usize).saturating_sub(self.field.before.div_ceil(self.hop) + 1) * self.hop;
        if keep_from > self.audio_start {
            self.audio.drain(..(keep_from - self.audio_start).min(self.audio.len()));
            self.audio_start = keep_from.min(received);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::MelFeatures;

    /// A voiced, gliding test signal with pauses (so f0, voicing and onsets all vary).
    fn speechy(n: usize) -> Vec<f32> {
        (0..n)
            .map(|i| {
                let t = i as f32 / 16_000.0;
                let env = ((t * 3.0).sin() * 0.5 + 0.5).powi(2);
                let f = 120.0 + 40.0 * (t * 1.3).sin();
                env * (0.4 * (std::f32::consts::TAU * f * t).sin() + 0.1 * (std::f32::consts::TAU * 3.1 * f * t).sin())
            })
            .collect()
    }

    /// The offline native features read on the stream's fixed grid.
    fn fixed_grid(front: &MelFeatures, wav: &[f32], fps: f64) -> Vec<f32> {
        let native = front.extract_native(&Waveform::new(wav.to_vec(), 16_000)).unwrap();
        let n = crate::frames_for(wav.len() as f64 / 16_000.0, fps);
        let mut out = Vec::new();
        for i in 0..n {
            let p = i as f64 * native.fps / fps;
            let i0 = (p.floor() as usize).min(native.frames - 1);
            let i1 = (i0 + 1).min(native.frames - 1);
            let w = (p - p.floor()) as f32;
            out.extend(native.row(i0).iter().zip(native.row(i1)).map(|(a, b)| (1.0 - w) * a + w * b));
        }
        out
    }

    #[test]
    fn mel_stream_equals_offline_native_features_in_any_pieces() {
        let front = MelFeatures::new(Default::default()).unwrap();
        let wav = speechy(16_000 * 3 + 1234);
        let want = fixed_grid(&front, &wav, 30.0);
        for piece in [160usize, 333, 1600, 7000] {
            let mut s = FeatureStream::new(&front, 16_000, 30.0).unwrap();
            let mut seen = 0;
            for c in wav.chunks(piece) {
                s.push(&front, c).unwrap();
                assert!(s.ready() >= seen, "frames never retract");
                seen = s.ready();
                // Final frames lag the audio by at most the look-ahead + a native hop + a frame.
                let lag_s = s.received() as f64 / 16_000.0 - s.ready() as f64 / 30.0;
                assert!(lag_s < (512.0 + 160.0) / 16_000.0 + 2.0 / 30.0, "piece {piece}: {lag_s} s behind");
            }
            s.finish(&front).unwrap();
            assert_eq!(s.ready() * s.dim(), want.len(), "piece {piece}");
            let got = s.frames(0..s.ready());
            let worst = got.iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
            assert!(worst <= 1e-4, "piece {piece}: max |Δ| {worst}");
            // The stream dropped old audio as it went.
            assert!(s.audio.len() < 16_000, "kept {} samples", s.audio.len());
        }
    }

    #[test]
    fn offline_extract_agrees_at_the_start_and_drifts_by_at_most_an_output_frame() {
        let front = MelFeatures::new(Default::default()).unwrap();
        let wav = speechy(16_000 * 4);
        let mut s = FeatureStream::new(&front, 16_000, 30.0).unwrap();
        s.push(&front, &wav).unwrap();
        s.finish(&front).unwrap();
        let offline = front.extract(&Waveform::new(wav.clone(), 16_000), s.ready()).unwrap();
        let d = s.dim();
        assert_eq!(s.frames(0..1), &offline.data[..d]);
        // Align-corners stretches the grid by (n_native − 1)/(n_out − 1) · fps/native_fps.
        let n_native = front.extract_native(&Waveform::new(wav, 16_000)).unwrap().frames;
        let stretch = (n_native - 1) as f64 / (s.ready() - 1) as f64 * 30.0 / 100.0 - 1.0;
        let drift_native = stretch * (s.ready() - 1) as f64 * 100.0 / 30.0;
        assert!(drift_native.abs() <= 100.0 / 30.0 + 1e-9, "{drift_native} native frames");
    }

    #[test]
    fn pushing_after_finish_and_non_finite_audio_are_errors() {
        let front = MelFeatures::new(Default::default()).unwrap();
        let mut s = FeatureStream::new(&front, 16_000, 30.0).unwrap();
        let e = s.push(&front, &[0.0, f32::NAN]).unwrap_err();
        assert!(matches!(e, FeatureError::NonFinite { index: 1, .. }), "{e}");
        s.finish(&front).unwrap();
        assert!(s.push(&front, &[0.0]).is_err());
    }

    #[test]
    fn forgotten_frames_are_not_held() {
        let front = MelFeatures::new(Default::default()).unwrap();
        let mut s = FeatureStream::new(&front, 16_000, 30.0).unwrap();
        s.push(&front, &speechy(16_000)).unwrap();
        let r = s.ready();
        let last = s.frames(r - 1..r).to_vec();
        s.forget_before(r - 1);
        assert_eq!(s.frames(r - 1..r), &last[..]);
        assert_eq!(s.frames.len(), s.dim());
    }
}
