//! Latency figures of a live run, per part ("face", "body"): the CLI records, for every frame,
//! the seconds from when the frame's audio was available to when the frame went out, and
//! prints one line at the end. Percentiles are nearest-rank (the value at rank ⌈p/100·n⌉ of
//! the sorted samples), so every figure reported is a latency that was actually measured.

use std::fmt;

/// Which stream a latency belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Part {
    Face,
    Body,
}

impl Part {
    pub fn name(self) -> &'static str {
        match self {
            Part::Face => "face",
            Part::Body => "body",
        }
    }
}

/// Count, median, 95th percentile and maximum of one part's latencies, in seconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LatencySummary {
    pub count: usize,
    pub p50: f64,
    pub p95: f64,
    pub max: f64,
}

/// Latency samples of both parts.
#[derive(Debug, Clone, Default)]
pub struct LatencyRecorder {
    face: Vec<f64>,
    body: Vec<f64>,
}

impl LatencyRecorder {
    pub fn new() -> LatencyRecorder {
        LatencyRecorder::default()
    }

    /// Records one latency in seconds; a non-finite one (a clock that went wrong) is ignored.
    pub fn record(&mut self, part: Part, seconds: f64) {
        if seconds.is_finite() {
            self.samples_mut(part).push(seconds);
        }
    }

    /// The part's figures, `None` before its first sample.
    pub fn summary(&self, part: Part) -> Option<LatencySummary> {
        let s = match part {
            Part::Face => &self.face,
            Part::Body => &self.body,
        };
        if s.is_empty() {
            return None;
        }
        let mut sorted = s.clone();
        sorted.sort_by(f64::total_cmp);
        Some(LatencySummary {
            count: sorted.len(),
            p50: nearest_rank(&sorted, 50.0),
            p95: nearest_rank(&sorted, 95.0),
            max: sorted[sorted.len() - 1],
        })
    }

    fn samples_mut(&mut self, part: Part) -> &mut Vec<f64> {
        match part {
            Part::Face => &mut self.face,
            Part::Body => &mut self.body,
        }
    }
}

/// The nearest-rank `p`-th percentile of ascending, non-empty `sorted`.
fn nearest_rank(sorted: &[f64], p: f64) -> f64 {
    let rank = ((p / 100.0) * sorted.len() as f64).ceil() as usize;
    sorted[rank.clamp(1, sorted.len()) - 1]
}

/// `latency face: 30 frames, p50 12.0 ms, p95 20.0 ms, max 25.0 ms; body: no frames`
impl fmt::Display for LatencyRecorder {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "latency")?;
        for (k, part) in [Part::Face, Part::Body].into_iter().enumerate() {
            write!(f, "{} {}: ", if k == 0 { "" } else { ";" }, part.name())?;
            match self.summary(part) {
                None => write!(f, "no frames")?,
                Some(s) => {
                    write!(f, "{} frames, p50 {:.1} ms, p95 {:.1} ms, max {:.1} ms", s.count, s.p50 * 1e3, s.p95 * 1e3, s.max * 1e3)?
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_percentiles() {
        let mut r = LatencyRecorder::new();
        // 1..=100 ms, shuffled: p50 is the 50th value, p95 the 95th.
        for k in 0..100 {
            r.record(Part::Face, ((k * 37) % 100 + 1) as f64 / 1000.0);
        }
        let s = r.summary(Part::Face).unwrap();
        assert_eq!(s.count, 100);
        assert_eq!(s.p50, 0.050);
        assert_eq!(s.p95, 0.095);
        assert_eq!(s.max, 0.100);
        assert!(r.summary(Part::Body).is_none());

        // Small sets: ranks ⌈0.5·n⌉ and ⌈0.95·n⌉.
        let mut r = LatencyRecorder::new();
        for v in [3.0, 1.0, 2.0, 4.0, 5.0] {
            r.record(Part::Body, v);
        }
        let s = r.summary(Part::Body).unwrap();
        assert_eq!((s.p50, s.p95, s.max), (3.0, 5.0, 5.0));
        let mut r = LatencyRecorder::new();
        r.record(Part::Body, 0.25);
        r.record(Part::Body, f64::NAN);
        let s = r.summary(Part::Body).unwrap();
        assert_eq!((s.count, s.p50, s.p95, s.max), (1, 0.25, 0.25, 0.25));
    }

    #[test]
    fn one_line_display() {
        let mut r = LatencyRecorder::new();
        r.record(Part::Face, 0.012);
        r.record(Part::Face, 0.020);
        let line = r.to_string();
        assert_eq!(line, "latency face: 2 frames, p50 12.0 ms, p95 20.0 ms, max 20.0 ms; body: no frames");
        assert!(!line.contains('\n'));
    }
}
