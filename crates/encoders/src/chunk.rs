//! Long audio: overlapping windows with bounded memory.
//!
//! An encoder's output frames sit on a fixed grid (frame `j` ↔ samples from `hop · j`), so a
//! window that starts at a multiple of `hop` samples produces exactly the global frames it
//! covers. [`plan`] splits `n` frames into windows of `window` frames; window `k` keeps the
//! frames `[k·S, (k+1)·S)` shifted by `window − context` for the first one, with
//! `S = window − 2·context` (the first window keeps `[0, window − context)`, the last ends at the
//! file's end and keeps the rest), and every kept frame has at least
//! `context` frames of real audio on both sides inside its window (except at the file's own
//! start and end, which a single pass sees the same way). Each window is run on its own and
//! only its kept frames are copied out, so peak memory is one window's activations (attention
//! is `O(window²)`) plus the `n × dim` output, whatever the file's length.
//!
//! Guarantee: a layer whose receptive field spans at most `context` frames each side gives the
//! same features as one pass over the whole file (up to float rounding). For wav2vec 2.0 /
//! HuBERT / WavLM this holds for the conv feature extractor and hidden state 0 (positional conv
//! of `K` taps: `K/2` frames) when `context ≥ K/2`; the "group" norm of base models normalises
//! over the whole input (every first-conv frame, those of the samples past the last full
//! encoder frame included), so its statistics are first accumulated over the whole file in
//! bounded blocks and then used by every window, and a single window runs on the whole file;
//! deeper layers attend over the whole window, so they see `window` frames of context instead
//! of the whole file (what every long-audio pipeline for these models does; the default window
//! is 30 s, longer than their training crops). Whisper always runs on its own 30-s windows.

use std::ops::Range;

/// Window and context lengths in seconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChunkConfig {
    pub window_s: f64,
    pub context_s: f64,
}

impl Default for ChunkConfig {
    /// 30-s windows, 3 s of context on each side (covers the 128-tap positional conv: 1.28 s).
    fn default() -> Self {
        Self { window_s: 30.0, context_s: 3.0 }
    }
}

impl ChunkConfig {
    /// Whisper: its fixed 30-s window, 5 s of context.
    pub fn whisper_default() -> Self {
        Self { window_s: 30.0, context_s: 5.0 }
    }

    /// `(window, context)` in frames at `fps`; `None` when the window has no room for a kept
    /// part (`window ≤ 2 · context`) or is empty.
    pub fn frames(&self, fps: f64) -> Option<(usize, usize)> {
        let w = (self.window_s * fps).floor();
        let c = (self.context_s * fps).ceil();
        if !(w.is_finite() && c.is_finite()) || w < 1.0 || c < 0.0 || w <= 2.0 * c {
            return None;
        }
        Some((w as usize, c as usize))
    }
}

/// One window: the frames it computes and the frames it keeps (global frame indices).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Span {
    pub window: Range<usize>,
    pub keep: Range<usize>,
}

/// Windows covering `n` frames (see the module docs). Requires `window > 2 · context`.
pub fn plan(n: usize, window: usize, context: usize) -> Vec<Span> {
    assert!(window > 2 * context, "window must exceed twice the context");
    if n <= window {
        return vec![Span { window: 0..n, keep: 0..n }];
    }
    let mut out = Vec::new();
    let mut k0 = 0;
    while k0 < n {
        let s = k0.saturating_sub(context);
        if s + window >= n {
            // the last window ends at the file's end and keeps everything left
            out.push(Span { window: n - window..n, keep: k0..n });
            break;
        }
        let k1 = s + window - context; // = k0 + step, or window − context for the first one
        out.push(Span { window: s..s + window, keep: k0..k1 });
        k0 = k1;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plan_covers_every_frame_once_with_context() {
        for &(n, w, c) in &[(10, 20, 3), (100, 20, 3), (101, 20, 9), (1000, 333, 50), (21, 20, 0)] {
            let spans = plan(n, w, c);
            let mut next = 0;
            for s in &spans {
                assert_eq!(s.keep.start, next);
                next = s.keep.end;
                assert!(s.window.start <= s.keep.start && s.keep.end <= s.window.end && s.window.end <= n);
                assert!(s.window.len() == w.min(n));
                // context on both sides unless at the file's edges
                assert!(s.keep.start == 0 || s.keep.start - s.window.start >= c, "{n} {w} {c} {spans:?}");
                assert!(s.keep.end == n || s.window.end - s.keep.end >= c);
            }
            assert_eq!(next, n);
        }
        assert_eq!(ChunkConfig { window_s: 1.0, context_s: 0.5 }.frames(50.0), None);
        assert_eq!(ChunkConfig::default().frames(50.0), Some((1500, 150)));
    }
}
