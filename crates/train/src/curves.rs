//! Loss curves: `losses.csv` and a `loss.png` line plot.
//!
//! The plot is drawn by hand on an RGB buffer and encoded with the `png` crate: a plotting
//! library would pull a font stack for the few numbers we print, so the axis labels use a
//! built-in 3×5 pixel digit font instead. Y is log10 of the loss (losses span decades).

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::Result;

/// One optimisation step of the history.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LossRow {
    pub step: u64,
    pub epoch: u64,
    pub lr: f64,
    pub train_loss: f32,
    pub grad_norm: f32,
    /// Set on the last step of each epoch (validation loss over the val split).
    pub valid_loss: Option<f32>,
}

/// The CSV text of `rows` (header `step,epoch,lr,train_loss,grad_norm,valid_loss`).
pub fn to_csv(rows: &[LossRow]) -> String {
    let mut s = String::from("step,epoch,lr,train_loss,grad_norm,valid_loss\n");
    for r in rows {
        let v = r.valid_loss.map(|v| format!("{v:e}")).unwrap_or_default();
        s.push_str(&format!("{},{},{:e},{:e},{:e},{}\n", r.step, r.epoch, r.lr, r.train_loss, r.grad_norm, v));
    }
    s
}

/// Write `losses.csv` atomically.
pub fn write_csv(path: &Path, rows: &[LossRow]) -> Result<()> {
    unigesture_io::write_atomic(path, to_csv(rows).as_bytes())?;
    Ok(())
}

const W: usize = 800;
const H: usize = 400;
const L: usize = 70; // left margin (labels)
const R: usize = 20;
const T: usize = 20;
const B: usize = 40;

struct Canvas {
    px: Vec<u8>,
}

impl Canvas {
    fn new() -> Self {
        Self { px: vec![255; W * H * 3] }
    }
    fn set(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < W && (y as usize) < H {
            let i = (y as usize * W + x as usize) * 3;
            self.px[i..i + 3].copy_from_slice(&c);
        }
    }
    /// Bresenham line.
    fn line(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, c: [u8; 3]) {
        let (dx, dy) = ((x1 - x0).abs(), -(y1 - y0).abs());
        let (sx, sy) = (if x0 < x1 { 1 } else { -1 }, if y0 < y1 { 1 } else { -1 });
        let (mut x, mut y, mut err) = (x0, y0, dx + dy);
        loop {
            self.set(x, y, c);
            if x == x1 && y == y1 {
                break;
            }
            let e2 = 2 * err;
            if e2 >= dy {
                err += dy;
                x += sx;
            }
            if e2 <= dx {
                err += dx;
                y += sy;
            }
        }
    }
    fn dot(&mut self, x: i64, y: i64, c: [u8; 3]) {
        for dy in -2..=2 {
            for dx in -2..=2 {
                self.set(x + dx, y + dy, c);
            }
        }
    }
    /// Text in the 3×5 font, scale 2, top-left at (x, y).
    fn text(&mut self, x: i64, y: i64, s: &str) {
        for (k, ch) in s.chars().enumerate() {
            let g = glyph(ch);
            for (row, bits) in g.iter().enumerate() {
                for col in 0..3 {
                    if bits & (4 >> col) != 0 {
                        for sy in 0..2 {
                            for sx in 0..2 {
                                self.set(x + k as i64 * 8 + col * 2 + sx, y + row as i64 * 2 + sy, [0, 0, 0]);
                            }
                        }
                    }
                }
            }
        }
    }
}

/// 3×5 glyphs, one row per entry, bit 2 = left column.
fn glyph(c: char) -> [u8; 5] {
    match c {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 1, 1],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        '.' => [0, 0, 0, 0, 2],
        '-' => [0, 0, 7, 0, 0],
        'e' => [7, 5, 7, 4, 7],
        _ => [0; 5],
    }
}

fn fmt_num(v: f64) -> String {
    if v != 0.0 && (v.abs() < 0.01 || v.abs() >= 1e4) {
        format!("{v:.1e}")
    } else {
        format!("{v:.3}")
    }
}

/// The loss plot as PNG bytes: train loss (blue line), validation loss (red dots), log-y.
pub fn plot_png(rows: &[LossRow]) -> Vec<u8> {
    let mut c = Canvas::new();
    let (x0, x1, y0, y1) = (L as i64, (W - R) as i64, T as i64, (H - B) as i64);
    let axis = [0, 0, 0];
    c.line(x0, y1, x1, y1, axis);
    c.line(x0, y0, x0, y1, axis);
    let vals: Vec<f64> = rows
        .iter()
        .flat_map(|r| std::iter::once(r.train_loss).chain(r.valid_loss))
        .filter(|v| v.is_finite() && *v > 0.0)
        .map(|v| (v as f64).log10())
        .collect();
    if !rows.is_empty() && !vals.is_empty() {
        let lo = vals.iter().cloned().fold(f64::MAX, f64::min);
        let hi = vals.iter().cloned().fold(f64::MIN, f64::max);
        let (lo, hi) = if hi - lo < 1e-6 { (lo - 0.5, hi + 0.5) } else { (lo, hi) };
        let s_min = rows.first().unwrap().step as f64;
        let s_max = (rows.last().unwrap().step as f64).max(s_min + 1.0);
        let px = |s: u64| x0 + ((s as f64 - s_min) / (s_max - s_min) * (x1 - x0) as f64).round() as i64;
        let py = |v: f32| y1 - (((v as f64).log10() - lo) / (hi - lo) * (y1 - y0) as f64).round() as i64;
        let mut prev: Option<(i64, i64)> = None;
        for r in rows {
            if !(r.train_loss.is_finite() && r.train_loss > 0.0) {
                prev = None;
                continue;
            }
            let p = (px(r.step), py(r.train_loss));
            if let Some(q) = prev {
                c.line(q.0, q.1, p.0, p.1, [30, 90, 200]);
            } else {
                c.set(p.0, p.1, [30, 90, 200]);
            }
            prev = Some(p);
        }
        for r in rows {
            if let Some(v) = r.valid_loss.filter(|v| v.is_finite() && *v > 0.0) {
                c.dot(px(r.step), py(v), [210, 40, 40]);
            }
        }
        c.text(2, y0, &fmt_num(10f64.powf(hi)));
        c.text(2, y1 - 10, &fmt_num(10f64.powf(lo)));
        c.text(x0, y1 + 10, &format!("{}", s_min as u64));
        let last = format!("{}", s_max as u64);
        c.text(x1 - last.len() as i64 * 8, y1 + 10, &last);
    }
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, W as u32, H as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().expect("in-memory PNG header");
        w.write_image_data(&c.px).expect("in-memory PNG data");
    }
    out
}

/// Write `loss.png` atomically.
pub fn write_png(path: &Path, rows: &[LossRow]) -> Result<()> {
    unigesture_io::write_atomic(path, &plot_png(rows))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rows() -> Vec<LossRow> {
        (0..50)
            .map(|s| LossRow {
                step: s,
                epoch: s / 10,
                lr: 1e-4,
                train_loss: 1.0 / (1.0 + s as f32),
                grad_norm: 0.5,
                valid_loss: (s % 10 == 9).then_some(1.2 / (1.0 + s as f32)),
            })
            .collect()
    }

    #[test]
    fn csv_has_one_line_per_step() {
        let csv = to_csv(&rows());
        assert_eq!(csv.lines().count(), 51);
        assert!(csv.lines().nth(10).unwrap().ends_with(&format!("{:e}", 1.2f32 / 10.0)));
        assert!(csv.lines().nth(1).unwrap().ends_with(','));
    }

    #[test]
    fn png_decodes_and_has_curve_pixels() {
        let bytes = plot_png(&rows());
        let dec = png::Decoder::new(std::io::Cursor::new(bytes));
        let mut r = dec.read_info().unwrap();
        let mut buf = vec![0; r.output_buffer_size()];
        let info = r.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (W as u32, H as u32));
        let blue = buf.chunks(3).filter(|p| p == &[30, 90, 200]).count();
        let red = buf.chunks(3).filter(|p| p == &[210, 40, 40]).count();
        assert!(blue > 700, "train curve drawn ({blue} px)");
        assert!(red >= 5 * 25, "5 validation dots ({red} px)");
    }
}
