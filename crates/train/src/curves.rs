//! Loss curves: `losses.csv` and a `loss.png` line plot.
//!
//! The plot is drawn on the project's canvas ([`unigesture_io::raster`]: lines, dots, the 3×5
//! digit font for the axis labels, PNG). Y is log10 of the loss (losses span decades).

use std::path::Path;

use serde::{Deserialize, Serialize};
use unigesture_io::raster::Canvas;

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

fn fmt_num(v: f64) -> String {
    if v != 0.0 && (v.abs() < 0.01 || v.abs() >= 1e4) {
        format!("{v:.1e}")
    } else {
        format!("{v:.3}")
    }
}

/// The loss plot as PNG bytes: train loss (blue line), validation loss (red dots), log-y.
pub fn plot_png(rows: &[LossRow]) -> Vec<u8> {
    let mut c = Canvas::new(W, H);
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
    c.png()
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
