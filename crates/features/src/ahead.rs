//! Audio look-ahead (spec suffix `+ahead=S`, e.g. `"mel+ahead=0.4"`): every native frame of a
//! front end followed by the means of the next `K = S / 0.1` blocks of 0.1 s of its features,
//!
//! `y_t = [x_t, m_{t,1}, …, m_{t,K}]`, `m_{t,k} = (1/b) Σ_{i = t+(k−1)b+1}^{t+kb} x_{min(i, n−1)}`,
//!
//! with `b` the native frames of a block (10 at the mel front end's 100 fps) and the last frame
//! repeated past the end of the clip. The width is `(K + 1)` times the inner front end's.
//!
//! Why: the body denoiser sees its audio one frame at a time (a linear layer per frame), and a
//! chunk's attention reaches no audio past the chunk's last frame. Speakers start a gesture
//! before the syllable it lands on (the stroke precedes the stressed syllable, McNeill 1992; the
//! synthetic corpus's `synchronous` timing starts the arm `0.3 s / tempo` before the vowel), so
//! the last few tenths of a second of every chunk cannot be timed from per-frame features of the
//! chunk alone. The paper's WavLM features carry that context (a transformer over the whole
//! clip); a local front end like `mel` does not, and this gives it the seconds ahead that the
//! motion needs. It adds `S` to the front end's look-ahead in streaming (`unigesture live`).
//! Written here: a prefix sum over the frames, nothing a crate provides.
//!
//! # Measured (2026-12-18)
//! The tiny body (10000 steps, seed 0) on `synth --speakers 4 --takes 60 --seconds 30 --seed 0
//! --voices take` (the demo corpus; "synchronous": the same with `--gesture-timing synchronous`),
//! evaluated on the test split of `--takes 12 --seed 1` (new voices, the same timing), DDIM-10,
//! 16 takes × 2 seeds, the diffusion's own output (`eval --ablate-vqvae`, "- VQVAE" row): FGD
//! (mean pose 130.2 reactive, 118.1 synchronous) and PCA-8 velocity CCA (out of sync 0.136 / 0.119);
//! "audio 32": `model.audio_latent_dim` 32 instead of the tiny preset's 8:
//!
//! | body features | reactive FGD / CCA | synchronous FGD / CCA |
//! |---|---|---|
//! | `mel`, audio 8 (the tiny preset) | 7.66 / 0.589 | 34.2 / 0.319 |
//! | `mel`, audio 32 | 18.0 / 0.577 | 7.32 / 0.288 |
//! | `mel+ahead=0.4`, audio 8 | 17.3 / 0.593 | 23.9 / 0.491 |
//! | `mel+ahead=0.4`, audio 32 | **6.86 / 0.660** | 8.52 / **0.505** |
//! | the same, training seed 1: `mel`, audio 8 / `mel+ahead=0.4`, audio 32 | 82.9 / 0.434 vs **5.26 / 0.607** | – |
//! | `mel+ahead=0.2`, audio 32, training seeds 0 / 1 | 10.5 / 0.638, 32.8 / 0.604 | – |
//!
//! On the synchronous corpus the look-ahead is what lets the body follow the speech (velocity
//! CCA 0.29-0.32 without it, 0.49-0.51 with it, either width); on the reactive one (strokes
//! after their vowel) it adds CCA with the wider projection, and makes training steady: the
//! tiny preset's body is good at seed 0 and fails at seed 1 (FGD 82.9), the look-ahead body with
//! the 32-wide projection scores 6.86 and 5.26. Single runs otherwise: FGD moves by 2× between
//! them; the velocity CCA, a paired measure of timing, is the steadier figure. The demo bundle's
//! body was the seed-0 `mel+ahead=0.4`, audio 32 one (sessions 14-17); since session 18 it reads
//! `mel+ahead=0.6` on the synchronous corpus (below; scripts/train_demo.sh).
//! With the audio of another take the CCA falls to 0.03-0.06 (the first and third rows, both
//! corpora). The synchronous ground truth's beat consistency is 0.279 against the out-of-sync
//! take's 0.246; no body here reaches the out-of-sync take's (0.218-0.251).
//!
//! # Measured (2026-12-23): the synchronous corpus as `synth` writes it now
//! (`SynthRules::synchronous_corpus` in crates/data: a 0.4 s hold, slower speech; the arm starts
//! up to `0.35 s / 0.85` = 0.41 s before its vowel), the same protocol: diffusion FGD (mean pose
//! 101.0), velocity CCA (out of sync 0.125) and BC (ground truth 0.385, out of sync 0.281; in
//! brackets the same model given another take's audio):
//!
//! | body features (audio 32) | FGD | CCA | BC |
//! |---|---|---|---|
//! | `mel+ahead=0.4` | 17.4 | 0.507 | 0.239 (0.212) |
//! | `mel+ahead=0.6` | **2.47** | **0.524** | **0.253** (0.233) |
//!
//! A look-ahead shorter than the gesture's lead costs the body its FGD; both follow the audio's
//! timing (BC above their own audio-swapped run) and neither reaches the out-of-sync take's BC.
//! Trained 20000 steps with the audio dropped from 15 % of the windows and sampled with audio
//! guidance (crates/models/src/diffusion/guidance.rs), the `mel+ahead=0.6` body does (the demo
//! bundle's body: assets/demo/README.md).

use unigesture_audio::Waveform;

use crate::{AudioFeatures, FeatureError, FeatureMatrix, ReceptiveField};

/// The spec suffix that selects look-ahead; the seconds follow it (`+ahead=0.4`).
pub const AHEAD_SUFFIX: &str = "+ahead=";

/// Seconds per look-ahead block.
pub const BLOCK_S: f64 = 0.1;

/// At most this many blocks (2 s).
pub const MAX_BLOCKS: usize = 20;

/// `inner`'s features with the means of the next `blocks` blocks of 0.1 s appended (module docs).
pub struct Lookahead {
    inner: Box<dyn AudioFeatures>,
    blocks: usize,
    /// Native frames per block.
    block: usize,
}

impl Lookahead {
    /// Look-ahead of `blocks` × 0.1 s over `inner`. `blocks` must be in `1..=MAX_BLOCKS`, and
    /// the inner front end's native rate must give at least one frame per block.
    pub fn new(inner: Box<dyn AudioFeatures>, blocks: usize) -> Result<Self, FeatureError> {
        let spec = || format!("{}{AHEAD_SUFFIX}{}", inner.name(), seconds(blocks));
        if blocks == 0 || blocks > MAX_BLOCKS {
            return Err(FeatureError::BadSpec { spec: spec(), reason: format!("look-ahead must be 0.1 to {} s", seconds(MAX_BLOCKS)) });
        }
        let block = (BLOCK_S * inner.native_fps()).round();
        if !(block >= 1.0) {
            let reason = format!("a native rate of {} fps has no frame in a block of {BLOCK_S} s", inner.native_fps());
            return Err(FeatureError::BadSpec { spec: spec(), reason });
        }
        Ok(Self { inner, blocks, block: block as usize })
    }

    /// `inner` with the look-ahead a spec's seconds ask for (`"0.4"`: 4 blocks). The seconds
    /// must be a positive multiple of 0.1 s, at most 2 s.
    pub fn parse(inner: Box<dyn AudioFeatures>, secs: &str) -> Result<Self, FeatureError> {
        let bad = |reason: String| FeatureError::BadSpec { spec: format!("{}{AHEAD_SUFFIX}{secs}", inner.name()), reason };
        let s: f64 = secs.trim().parse().map_err(|_| bad(format!("{secs:?} is not a number of seconds")))?;
        let k = (s / BLOCK_S).round();
        if !s.is_finite() || (k * BLOCK_S - s).abs() > 1e-6 || k < 1.0 || k > MAX_BLOCKS as f64 {
            return Err(bad(format!("look-ahead must be a multiple of {BLOCK_S} s from 0.1 to {} s, got {secs}", seconds(MAX_BLOCKS))));
        }
        Lookahead::new(inner, k as usize)
    }
}

fn seconds(blocks: usize) -> String {
    format!("{:.1}", blocks as f64 * BLOCK_S)
}

/// `x` with the means of the next `blocks` blocks of `b` frames appended to every frame (module
/// docs; the last frame repeated past the end).
pub fn append_lookahead(x: &FeatureMatrix, blocks: usize, b: usize) -> FeatureMatrix {
    let (n, d) = (x.frames, x.dim);
    let width = d * (blocks + 1);
    let mut out = FeatureMatrix::zeros(x.fps, n, width);
    if n == 0 {
        return out;
    }
    // prefix[i] = Σ_{j < i} x_j over the frames, extended past the end by the last frame
    let total = n + blocks * b + 1;
    let mut prefix = vec![0.0f64; (total + 1) * d];
    for i in 0..total {
        let src = x.row(i.min(n - 1));
        for c in 0..d {
            prefix[(i + 1) * d + c] = prefix[i * d + c] + src[c] as f64;
        }
    }
    for t in 0..n {
        let row = out.row_mut(t);
        row[..d].copy_from_slice(x.row(t));
        for k in 1..=blocks {
            // frames t+(k−1)b+1 ..= t+kb: prefix[t+kb+1] − prefix[t+(k−1)b+1]
            let (lo, hi) = (t + (k - 1) * b + 1, t + k * b + 1);
            for c in 0..d {
                row[k * d + c] = ((prefix[hi * d + c] - prefix[lo * d + c]) / b as f64) as f32;
            }
        }
    }
    out
}

impl AudioFeatures for Lookahead {
    fn name(&self) -> String {
        format!("{}{AHEAD_SUFFIX}{}", self.inner.name(), seconds(self.blocks))
    }
    fn dim(&self) -> usize {
        self.inner.dim() * (self.blocks + 1)
    }
    fn native_fps(&self) -> f64 {
        self.inner.native_fps()
    }
    fn extract_native(&self, wav: &Waveform) -> Result<FeatureMatrix, FeatureError> {
        let m = self.inner.extract_native(wav)?;
        Ok(append_lookahead(&m, self.blocks, self.block))
    }
    fn receptive_field(&self) -> ReceptiveField {
        let inner = self.inner.receptive_field();
        let rate = unigesture_audio::SPEECH_RATE as f64;
        let hop = rate / self.inner.native_fps();
        let ahead = (self.blocks * self.block) as f64 * hop;
        ReceptiveField { before: inner.before, after: inner.after + ahead.ceil() as usize, exact: inner.exact }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{FeatureStream, MelFeatures};

    #[test]
    fn blocks_are_the_means_of_the_frames_ahead() {
        // one column 0, 1, 2, …, 6; two blocks of 2 frames
        let x = FeatureMatrix::new(20.0, 7, 1, (0..7).map(|i| i as f32).collect());
        let y = append_lookahead(&x, 2, 2);
        assert_eq!((y.frames, y.dim), (7, 3));
        // frame 0: itself, mean(1, 2), mean(3, 4)
        assert_eq!(y.row(0), &[0.0, 1.5, 3.5]);
        assert_eq!(y.row(2), &[2.0, 3.5, 5.5]);
        // past the end the last frame (6) repeats: frame 5 → mean(6, 6), mean(6, 6)
        assert_eq!(y.row(4), &[4.0, 5.5, 6.0]);
        assert_eq!(y.row(5), &[5.0, 6.0, 6.0]);
        assert_eq!(y.row(6), &[6.0, 6.0, 6.0]);
        // several columns stay in their places
        let x2 = FeatureMatrix::new(20.0, 3, 2, vec![0.0, 10.0, 1.0, 11.0, 2.0, 12.0]);
        assert_eq!(append_lookahead(&x2, 1, 1).row(0), &[0.0, 10.0, 1.0, 11.0]);
    }

    #[test]
    fn the_spec_names_its_seconds_and_rejects_others() {
        let f = Lookahead::parse(Box::new(MelFeatures::default()), "0.40").unwrap();
        assert_eq!(f.name(), "mel+ahead=0.4");
        assert_eq!(f.dim(), 5 * MelFeatures::default().dim());
        for bad in ["0", "0.25", "-0.1", "2.1", "x", "NaN", "inf"] {
            let e = Lookahead::parse(Box::new(MelFeatures::default()), bad).err().unwrap_or_else(|| panic!("{bad} accepted"));
            assert!(e.to_string().contains(&format!("mel+ahead={bad}")), "{e}");
            assert!(bad == "x" || e.to_string().contains("from 0.1 to 2.0 s"), "{e}");
        }
    }

    /// A frame's look-ahead columns are the plain features of the frames after it: an onset
    /// 0.3 s into a clip shows in the frames 0.1-0.3 s before it.
    #[test]
    fn a_frame_sees_the_features_of_the_audio_after_it() {
        let rate = 16_000usize;
        let mut s = vec![0.0f32; rate];
        for (i, v) in s.iter_mut().enumerate().skip(rate * 3 / 10) {
            *v = 0.3 * (i as f32 * 0.2).sin();
        }
        let wav = Waveform::new(s, rate as u32);
        let plain = MelFeatures::default();
        let ahead = Lookahead::parse(Box::new(MelFeatures::default()), "0.3").unwrap();
        let (p, a) = (plain.extract_native(&wav).unwrap(), ahead.extract_native(&wav).unwrap());
        let d = plain.dim();
        let energy = crate::mel::columns::ENERGY;
        assert_eq!(p.frames, a.frames);
        for t in 0..a.frames {
            assert_eq!(&a.row(t)[..d], p.row(t), "frame {t}: the first columns are the plain features");
        }
        // 0.25 s: the plain energy is still silence's, the third block (0.2-0.3 s ahead) hears the tone
        let t = 25;
        let (now, third) = (a.row(t)[energy], a.row(t)[3 * d + energy]);
        assert!(third > now + 20.0, "energy now {now}, 0.2-0.3 s ahead {third}");
    }

    /// Streaming gives the offline features exactly (the mel front end's field is exact, and the
    /// look-ahead is added to it), the clip's last frames included.
    #[test]
    fn streaming_matches_offline() {
        let rate = 16_000u32;
        let s: Vec<f32> = (0..rate as usize * 2 + 777).map(|i| 0.2 * ((i as f32 * 0.05).sin() + (i as f32 * 0.0007).sin())).collect();
        let f = Lookahead::parse(Box::new(MelFeatures::default()), "0.2").unwrap();
        assert!(f.receptive_field().exact);
        assert_eq!(f.receptive_field().after, MelFeatures::default().receptive_field().after + 3200);
        let native = f.extract_native(&Waveform::new(s.clone(), rate)).unwrap();
        for piece in [1234usize, 16_000] {
            let mut stream = FeatureStream::new(&f, rate, 30.0).unwrap();
            for p in s.chunks(piece) {
                stream.push(&f, p).unwrap();
                // a frame is final only once the 0.2 s after it have arrived
                let lag_s = stream.received() as f64 / rate as f64 - stream.ready() as f64 / 30.0;
                assert!(stream.received() == 0 || stream.ready() == 0 || lag_s >= 0.2, "piece {piece}: frames only {lag_s} s behind");
            }
            stream.finish(&f).unwrap();
            let got = stream.frames(0..stream.ready());
            let d = f.dim();
            // output frame i reads native position i · 100 / 30 by linear interpolation
            for i in 0..stream.ready() {
                let p = i as f64 * 100.0 / 30.0;
                let j = (p.floor() as usize).min(native.frames - 1);
                let (j1, w) = ((j + 1).min(native.frames - 1), (p - p.floor()) as f32);
                for c in 0..d {
                    let want = native.row(j)[c] * (1.0 - w) + native.row(j1)[c] * w;
                    let have = got[i * d + c];
                    assert!((want - have).abs() <= 1e-4 * want.abs().max(1.0), "piece {piece}, frame {i}, column {c}: {have} vs {want}");
                }
            }
        }
    }
}
