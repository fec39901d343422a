//! The report's PNG plots: a grouped bar chart (one metric per take, one bar per system) and
//! overlaid histograms (frame speeds of generated motion vs ground truth).
//!
//! Drawn on the project's canvas ([`unigesture_io::raster`]). The plots carry no text: the
//! colours, the value range and the bin edges are written next to each image in `report.md`.

use unigesture_io::raster::Canvas;

/// Series colours, in system order (the report names them with [`COLOUR_NAMES`]).
pub const COLOURS: [[u8; 3]; 8] =
    [[31, 119, 180], [214, 39, 40], [44, 160, 44], [255, 127, 14], [148, 103, 189], [140, 86, 75], [227, 119, 194], [127, 127, 127]];
pub const COLOUR_NAMES: [&str; 8] = ["blue", "red", "green", "orange", "purple", "brown", "pink", "grey"];

/// The colour name of series `i`.
pub fn colour_name(i: usize) -> &'static str {
    COLOUR_NAMES[i % COLOUR_NAMES.len()]
}

const W: usize = 900;
const H: usize = 360;
const M: usize = 20;

/// A white `W × H` canvas with the frame and 4 horizontal grid lines.
fn framed() -> Canvas {
    let mut c = Canvas::new(W, H);
    let (x0, x1, y0, y1) = (M as i64, (W - M) as i64, M as i64, (H - M) as i64);
    for k in 1..4 {
        let y = y0 + (y1 - y0) * k / 4;
        c.rect(x0, y, x1, y, [225, 225, 225]);
    }
    c.rect(x0, y0, x0, y1, [0, 0, 0]);
    c.rect(x0, y1, x1, y1, [0, 0, 0]);
    c
}

/// The value range `(lo, hi)` a bar chart of `series` spans (0 always included).
pub fn bar_range(series: &[Vec<f64>]) -> (f64, f64) {
    let vals = series.iter().flatten().copied().filter(|v| v.is_finite());
    let (lo, hi) = vals.fold((0.0f64, 0.0f64), |(a, b), v| (a.min(v), b.max(v)));
    if hi - lo < 1e-12 {
        (lo, lo + 1.0)
    } else {
        (lo, hi)
    }
}

/// Grouped bars: `series[s][t]` is system `s` on take `t`; the y axis spans [`bar_range`], a black
/// line marks 0. Non-finite values draw nothing.
pub fn bar_chart(series: &[Vec<f64>]) -> Vec<u8> {
    let mut c = framed();
    let (lo, hi) = bar_range(series);
    let takes = series.iter().map(Vec::len).max().unwrap_or(0);
    let (x0, x1, y0, y1) = (M as f64 + 4.0, (W - M) as f64, M as f64, (H - M) as f64);
    let py = |v: f64| (y1 - (v - lo) / (hi - lo) * (y1 - y0)).round() as i64;
    if takes > 0 && !series.is_empty() {
        let group = (x1 - x0) / takes as f64;
        let bar = (group * 0.8 / series.len() as f64).max(1.0);
        for (s, vals) in series.iter().enumerate() {
            for (t, v) in vals.iter().enumerate() {
                if !v.is_finite() {
                    continue;
                }
                let xa = x0 + t as f64 * group + group * 0.1 + s as f64 * bar;
                let xb = (xa + bar - 1.0).max(xa);
                c.rect(xa.round() as i64, py(0.0), xb.round() as i64, py(*v), COLOURS[s % COLOURS.len()]);
            }
        }
    }
    c.rect(M as i64, py(0.0), (W - M) as i64, py(0.0), [0, 0, 0]);
    c.png()
}

/// Shared histogram bins of the pooled samples: `bins` equal bins from 0 (or the minimum, if
/// negative) to the 99th percentile (a few outliers would otherwise squash the plot).
pub fn hist_edges(series: &[Vec<f64>], bins: usize) -> Vec<f64> {
    let mut all: Vec<f64> = series.iter().flatten().copied().filter(|v| v.is_finite()).collect();
    all.sort_by(|a, b| a.total_cmp(b));
    let lo = all.first().copied().unwrap_or(0.0).min(0.0);
    let hi = if all.is_empty() { 1.0 } else { all[((all.len() - 1) as f64 * 0.99) as usize] };
    let hi = if hi - lo < 1e-12 { lo + 1.0 } else { hi };
    (0..=bins).map(|k| lo + (hi - lo) * k as f64 / bins as f64).collect()
}

/// Normalised counts (fractions of each series' samples) in the bins of `edges`; samples above
/// the last edge go to the last bin.
pub fn histogram(samples: &[f64], edges: &[f64]) -> Vec<f64> {
    let bins = edges.len() - 1;
    let mut h = vec![0.0; bins];
    let (lo, hi) = (edges[0], edges[bins]);
    let n = samples.iter().filter(|v| v.is_finite()).count().max(1) as f64;
    for &v in samples.iter().filter(|v| v.is_finite()) {
        let k = (((v - lo) / (hi - lo)) * bins as f64).floor().clamp(0.0, (bins - 1) as f64) as usize;
        h[k] += 1.0 / n;
    }
    h
}

/// Overlaid step outlines (3 px) of the histograms of `series` over `edges` (see [`hist_edges`]).
pub fn hist_chart(series: &[Vec<f64>], edges: &[f64]) -> Vec<u8> {
    let mut c = framed();
    let hs: Vec<Vec<f64>> = series.iter().map(|s| histogram(s, edges)).collect();
    let top = hs.iter().flatten().copied().fold(0.0f64, f64::max).max(1e-12);
    let bins = edges.len() - 1;
    let (x0, x1, y0, y1) = (M as f64 + 2.0, (W - M) as f64, M as f64, (H - M) as f64);
    let px = |k: usize| (x0 + (x1 - x0) * k as f64 / bins as f64).round() as i64;
    let py = |v: f64| (y1 - v / top * (y1 - y0) * 0.95).round() as i64;
    for (s, h) in hs.iter().enumerate() {
        let col = COLOURS[s % COLOURS.len()];
        let mut prev_y = py(0.0);
        for (k, v) in h.iter().enumerate() {
            let y = py(*v);
            c.rect(px(k), prev_y, px(k) + 2, y, col); // riser
            c.rect(px(k), y, px(k + 1), y + 2, col); // tread
            prev_y = y;
        }
        c.rect(px(bins), prev_y, px(bins) + 2, py(0.0), col);
    }
    c.png()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decode(bytes: &[u8]) -> (u32, u32, Vec<u8>) {
        let dec = png::Decoder::new(std::io::Cursor::new(bytes));
        let mut r = dec.read_info().unwrap();
        let mut buf = vec![0; r.output_buffer_size()];
        let info = r.next_frame(&mut buf).unwrap();
        (info.width, info.height, buf)
    }

    fn count(px: &[u8], c: [u8; 3]) -> usize {
        px.chunks(3).filter(|p| *p == c).count()
    }

    #[test]
    fn bars_scale_with_their_values() {
        let png = bar_chart(&[vec![1.0, 2.0], vec![0.5, f64::NAN]]);
        let (w, h, px) = decode(&png);
        assert_eq!((w, h), (W as u32, H as u32));
        let (blue, red) = (count(&px, COLOURS[0]), count(&px, COLOURS[1]));
        // Blue bars total 3 units, red 0.5 units of the same width.
        let ratio = blue as f64 / red as f64;
        assert!((ratio - 6.0).abs() < 0.5, "blue {blue} red {red}");
    }

    #[test]
    fn histogram_fractions_sum_to_one() {
        let s = vec![0.0, 0.1, 0.2, 0.9, 5.0];
        let e = hist_edges(std::slice::from_ref(&s), 4);
        let h = histogram(&s, &e);
        assert!((h.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert_eq!(e[0], 0.0);
        let png = hist_chart(&[s, vec![0.3, 0.4]], &e);
        let (_, _, px) = decode(&png);
        assert!(count(&px, COLOURS[0]) > 0 && count(&px, COLOURS[1]) > 0);
    }
}
