//! Stick-figure previews rendered in Rust: a PNG contact sheet and an animated GIF.
//!
//! Projection: the global joint positions are turned by `yaw` about the vertical (Y) axis and
//! projected orthographically onto the XY plane (Y up), with one scale and centre for the whole
//! clip (the bounding box of all frames, plus a margin), so that root motion shows as motion.
//! Bones are drawn parent → child with a square brush along the Bresenham line; the character's
//! left side (names containing "Left") in orange, the right in blue, the rest in dark grey.
//! Both images use a 4-colour palette (background, centre, left, right).

use std::io::Cursor;

use crate::clip::Clip;
use crate::ExportError;

/// Size and layout of the previews.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct PreviewOptions {
    /// One figure's image size in pixels (a contact-sheet tile, or a GIF frame).
    pub width: u32,
    pub height: u32,
    /// Contact sheet layout: `columns × rows` frames evenly spaced over the clip.
    pub columns: u32,
    pub rows: u32,
    /// GIF frame rate (frames are taken from the clip at this rate; at most the clip's fps).
    pub gif_fps: f32,
    /// Camera turn about the vertical axis, degrees (0 = looking along -Z at the figure's front).
    pub yaw_deg: f32,
    /// Brush width of a bone in pixels.
    pub line_px: u32,
}

impl Default for PreviewOptions {
    fn default() -> Self {
        Self { width: 160, height: 240, columns: 6, rows: 2, gif_fps: 15.0, yaw_deg: 25.0, line_px: 3 }
    }
}

const PALETTE: [[u8; 3]; 4] = [[250, 250, 247], [60, 60, 70], [230, 120, 30], [40, 110, 220]];

/// An indexed-colour image (palette [`PALETTE`]).
struct Canvas {
    w: usize,
    h: usize,
    px: Vec<u8>,
}

impl Canvas {
    fn new(w: usize, h: usize) -> Self {
        Self { w, h, px: vec![0; w * h] }
    }

    fn brush(&mut self, x: i64, y: i64, r: i64, c: u8) {
        for yy in y - r..=y + r {
            for xx in x - r..=x + r {
                if xx >= 0 && yy >= 0 && (xx as usize) < self.w && (yy as usize) < self.h {
                    self.px[yy as usize * self.w + xx as usize] = c;
                }
            }
        }
    }

    /// Bresenham line from (x0, y0) to (x1, y1) with a square brush of half-size `r`.
    fn line(&mut self, (mut x0, mut y0): (i64, i64), (x1, y1): (i64, i64), r: i64, c: u8) {
        let dx = (x1 - x0).abs();
        let dy = -(y1 - y0).abs();
        let sx = if x0 < x1 { 1 } else { -1 };
        let sy = if y0 < y1 { 1 } else { -1 };
        let mut err = dx + dy;
        loop {
            self.brush(x0, y0, r, c);
            if x0 == x1 && y0 == y1 {
                break;
            }
            let e2 = 2 * err;
            if e2 >= dy {
                err += dy;
                x0 += sx;
            }
            if e2 <= dx {
                err += dx;
                y0 += sy;
            }
        }
    }
}

/// The clip-wide projection: rotate by yaw, drop depth, fit the bounding box into the image.
struct Projection {
    cos: f32,
    sin: f32,
    cx: f32,
    cy: f32,
    scale: f32,
    w: f32,
    h: f32,
}

impl Projection {
    fn fit(clip: &Clip, o: &PreviewOptions) -> Self {
        let (sin, cos) = o.yaw_deg.to_radians().sin_cos();
        let (mut x0, mut x1, mut y0, mut y1) = (f32::INFINITY, f32::NEG_INFINITY, f32::INFINITY, f32::NEG_INFINITY);
        for p in clip.positions.iter().chain(&clip.end_site_positions) {
            let x = cos * p[0] + sin * p[2];
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(p[1]);
            y1 = y1.max(p[1]);
        }
        let (w, h) = (o.width as f32, o.height as f32);
        let margin = 0.08;
        let span = ((x1 - x0) / (w * (1.0 - 2.0 * margin))).max((y1 - y0) / (h * (1.0 - 2.0 * margin))).max(1e-6);
        Self { cos, sin, cx: 0.5 * (x0 + x1), cy: 0.5 * (y0 + y1), scale: 1.0 / span, w, h }
    }

    fn px(&self, p: [f32; 3]) -> (i64, i64) {
        let x = self.cos * p[0] + self.sin * p[2];
        (((x - self.cx) * self.scale + 0.5 * self.w).round() as i64, ((self.cy - p[1]) * self.scale + 0.5 * self.h).round() as i64)
    }
}

fn side_colour(name: &str) -> u8 {
    if name.contains("Left") || name.starts_with('L') && name.chars().nth(1).is_some_and(|c| c.is_uppercase()) {
        2
    } else if name.contains("Right") || name.starts_with('R') && name.chars().nth(1).is_some_and(|c| c.is_uppercase()) {
        3
    } else {
        1
    }
}

fn draw_frame(clip: &Clip, proj: &Projection, f: usize, o: &PreviewOptions) -> Canvas {
    let mut c = Canvas::new(o.width as usize, o.height as usize);
    let pos = clip.frame_positions(f);
    let r = (o.line_px as i64 - 1) / 2;
    for j in 1..clip.joints() {
        let p = clip.parents[j].expect("validated clip");
        c.line(proj.px(pos[p]), proj.px(pos[j]), r, side_colour(&clip.joint_names[j]));
    }
    for (&j, e) in clip.end_site_parents.iter().zip(clip.frame_end_sites(f)) {
        c.line(proj.px(pos[j]), proj.px(*e), r, side_colour(&clip.joint_names[j]));
    }
    c
}

fn check(o: &PreviewOptions) -> Result<(), ExportError> {
    if o.width < 8 || o.height < 8 || o.width > 4096 || o.height > 4096 || o.columns == 0 || o.rows == 0 {
        return Err(ExportError::invalid(
            "preview options",
            format!("{}x{} tiles in {}x{} must be 8..4096 px and at least 1x1", o.width, o.height, o.columns, o.rows),
        ));
    }
    if !(o.gif_fps.is_finite() && o.gif_fps > 0.0) {
        return Err(ExportError::invalid("preview options", format!("gif_fps must be positive, got {}", o.gif_fps)));
    }
    Ok(())
}

/// Frames shown on the contact sheet: `n` evenly spaced, first and last included.
pub fn sheet_frames(frames: usize, n: usize) -> Vec<usize> {
    if n <= 1 || frames <= 1 {
        return vec![0; n.min(1)];
    }
    (0..n).map(|i| (i * (frames - 1) + (n - 1) / 2) / (n - 1)).collect()
}

/// A PNG contact sheet: `columns × rows` tiles, each a frame (evenly spaced over the clip).
pub fn contact_sheet_png(clip: &Clip, o: &PreviewOptions) -> Result<Vec<u8>, ExportError> {
    clip.validate()?;
    check(o)?;
    let proj = Projection::fit(clip, o);
    let (tw, th) = (o.width as usize, o.height as usize);
    let (sw, sh) = (tw * o.columns as usize, th * o.rows as usize);
    let mut sheet = vec![0u8; sw * sh];
    for (i, f) in sheet_frames(clip.frames(), (o.columns * o.rows) as usize).into_iter().enumerate() {
        let tile = draw_frame(clip, &proj, f, o);
        let (ox, oy) = ((i % o.columns as usize) * tw, (i / o.columns as usize) * th);
        for y in 0..th {
            sheet[(oy + y) * sw + ox..(oy + y) * sw + ox + tw].copy_from_slice(&tile.px[y * tw..(y + 1) * tw]);
        }
        // a one-pixel tile border
        for x in 0..tw {
            sheet[oy * sw + ox + x] = 1;
        }
        for y in 0..th {
            sheet[(oy + y) * sw + ox] = 1;
        }
    }
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(Cursor::new(&mut out), sw as u32, sh as u32);
        enc.set_color(png::ColorType::Indexed);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_palette(PALETTE.concat());
        let perr = |e: png::EncodingError| ExportError::encode("png preview", e);
        let mut w = enc.write_header().map_err(perr)?;
        w.write_image_data(&sheet).map_err(perr)?;
        w.finish().map_err(perr)?;
    }
    Ok(out)
}

/// Clip frames shown in the GIF at `gif_fps` (nearest frame at each GIF tick).
pub fn gif_frames(clip: &Clip, gif_fps: f32) -> Vec<usize> {
    let step = (clip.fps / gif_fps).max(1.0);
    let n = ((clip.frames() as f32 / step).ceil() as usize).max(1);
    (0..n).map(|i| ((i as f32 * step).round() as usize).min(clip.frames() - 1)).collect()
}

/// An animated, looping GIF of the stick figure at `gif_fps`.
pub fn animated_gif(clip: &Clip, o: &PreviewOptions) -> Result<Vec<u8>, ExportError> {
    clip.validate()?;
    check(o)?;
    let proj = Projection::fit(clip, o);
    let frames = gif_frames(clip, o.gif_fps);
    let step = (clip.fps / o.gif_fps).max(1.0);
    let gerr = |e: gif::EncodingError| ExportError::encode("gif preview", e);
    let mut out = Vec::new();
    {
        let mut enc = gif::Encoder::new(&mut out, o.width as u16, o.height as u16, &PALETTE.concat()).map_err(gerr)?;
        enc.set_repeat(gif::Repeat::Infinite).map_err(gerr)?;
        // GIF delays are whole centiseconds: carry the rounding error so the total time stays right
        let mut t_cs = 0.0f32;
        let mut shown_cs = 0u32;
        for f in frames {
            let c = draw_frame(clip, &proj, f, o);
            t_cs += 100.0 * step / clip.fps;
            let delay = (t_cs.round() as u32 - shown_cs).max(1) as u16;
            shown_cs += delay as u32;
            let mut fr = gif::Frame::from_indexed_pixels(o.width as u16, o.height as u16, c.px, None);
            fr.delay = delay;
            enc.write_frame(&fr).map_err(gerr)?;
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixture::waving;

    fn decode_gif(b: &[u8]) -> (u16, u16, Vec<(u16, Vec<u8>)>) {
        let mut opts = gif::DecodeOptions::new();
        opts.set_color_output(gif::ColorOutput::Indexed);
        let mut d = opts.read_info(b).unwrap();
        let (w, h) = (d.width(), d.height());
        let mut frames = Vec::new();
        while let Some(f) = d.read_next_frame().unwrap() {
            frames.push((f.delay, f.buffer.to_vec()));
        }
        (w, h, frames)
    }

    #[test]
    fn png_sheet_decodes_with_expected_size_and_tiles_differ() {
        let o = PreviewOptions { columns: 4, rows: 2, width: 100, height: 150, ..Default::default() };
        let png_bytes = contact_sheet_png(&waving(90, false), &o).unwrap();
        let dec = png::Decoder::new(Cursor::new(&png_bytes));
        let mut r = dec.read_info().unwrap();
        let mut buf = vec![0; r.output_buffer_size()];
        let info = r.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (400, 300));
        let tile = |i: usize| -> Vec<u8> {
            let (ox, oy) = ((i % 4) * 100, (i / 4) * 150);
            (0..150).flat_map(|y| buf[(oy + y) * 400 + ox..(oy + y) * 400 + ox + 100].to_vec()).collect()
        };
        assert!(tile(0).contains(&3), "right side drawn in blue");
        assert_ne!(tile(0), tile(3), "the arm moved between tiles");
        let still = contact_sheet_png(&waving(90, true), &o).unwrap();
        let mut r = png::Decoder::new(Cursor::new(&still)).read_info().unwrap();
        let mut b2 = vec![0; r.output_buffer_size()];
        r.next_frame(&mut b2).unwrap();
        let t0: Vec<u8> = (0..150).flat_map(|y| b2[y * 400..y * 400 + 100].to_vec()).collect();
        let t3: Vec<u8> = (0..150).flat_map(|y| b2[y * 400 + 300..y * 400 + 400].to_vec()).collect();
        assert_eq!(t0, t3, "a still clip gives identical tiles");
    }

    #[test]
    fn gif_has_expected_frames_timing_and_motion() {
        let clip = waving(60, false); // 2 s at 30 fps
        let o = PreviewOptions { width: 80, height: 120, gif_fps: 15.0, ..Default::default() };
        let (w, h, frames) = decode_gif(&animated_gif(&clip, &o).unwrap());
        assert_eq!((w, h), (80, 120));
        assert_eq!(frames.len(), 30);
        let total: u32 = frames.iter().map(|f| f.0 as u32).sum();
        assert_eq!(total, 200, "2 s of centiseconds");
        assert_ne!(frames[0].1, frames[10].1);
        assert!(frames[0].1.iter().any(|&p| p != 0), "something is drawn");
        let (_, _, still) = decode_gif(&animated_gif(&waving(60, true), &o).unwrap());
        assert!(still.windows(2).all(|w| w[0].1 == w[1].1));
    }

    #[test]
    fn sheet_frames_span_the_clip() {
        assert_eq!(sheet_frames(100, 4), vec![0, 33, 66, 99]);
        assert_eq!(sheet_frames(1, 3), vec![0]);
        assert_eq!(sheet_frames(5, 1), vec![0]);
    }

    #[test]
    fn bad_options_are_errors() {
        let o = PreviewOptions { width: 0, ..Default::default() };
        assert!(contact_sheet_png(&waving(3, false), &o).is_err());
    }
}
