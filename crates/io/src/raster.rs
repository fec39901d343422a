//! A small RGB canvas for the project's PNG charts (the training loss plot, the evaluation
//! report's bar charts and histograms): filled rectangles, Bresenham lines, dots, numbers in a
//! 3×5 pixel font, and PNG encoding with the `png` crate.
//!
//! Hand-written because the charts need a handful of primitives and a digit font, and a plotting
//! stack (plotters and its font dependencies) would be the only reason to pull one in.
//! Coordinates are pixels from the top-left; everything outside the canvas is clipped.

/// An RGB image, white when created.
pub struct Canvas {
    w: usize,
    h: usize,
    px: Vec<u8>,
}

impl Canvas {
    pub fn new(w: usize, h: usize) -> Self {
        Self { w, h, px: vec![255; w * h * 3] }
    }

    /// One pixel (ignored outside the canvas).
    pub fn set(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < self.w && (y as usize) < self.h {
            let i = (y as usize * self.w + x as usize) * 3;
            self.px[i..i + 3].copy_from_slice(&c);
        }
    }

    /// The filled rectangle with corners `(x0, y0)` and `(x1, y1)` (inclusive, any order).
    pub fn rect(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, c: [u8; 3]) {
        let (xa, xb) = (x0.min(x1).max(0), x0.max(x1).min(self.w as i64 - 1));
        let (ya, yb) = (y0.min(y1).max(0), y0.max(y1).min(self.h as i64 - 1));
        for y in ya..=yb {
            for x in xa..=xb {
                let i = (y as usize * self.w + x as usize) * 3;
                self.px[i..i + 3].copy_from_slice(&c);
            }
        }
    }

    /// A one-pixel Bresenham line from `(x0, y0)` to `(x1, y1)`.
    pub fn line(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, c: [u8; 3]) {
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

    /// A 5×5 square centred on `(x, y)`.
    pub fn dot(&mut self, x: i64, y: i64, c: [u8; 3]) {
        self.rect(x - 2, y - 2, x + 2, y + 2, c);
    }

    /// Black text in the 3×5 font at scale 2 (8 px per character), top-left at `(x, y)`. The
    /// font has the digits, `.`, `-` and `e` (numbers in any format Rust prints); other
    /// characters are blank.
    pub fn text(&mut self, x: i64, y: i64, s: &str) {
        for (k, ch) in s.chars().enumerate() {
            for (row, bits) in glyph(ch).iter().enumerate() {
                for col in 0..3 {
                    if bits & (4 >> col) != 0 {
                        let (gx, gy) = (x + k as i64 * 8 + col * 2, y + row as i64 * 2);
                        self.rect(gx, gy, gx + 1, gy + 1, [0, 0, 0]);
                    }
                }
            }
        }
    }

    /// The raw pixels, row-major RGB.
    pub fn pixels(&self) -> &[u8] {
        &self.px
    }

    /// The image as PNG bytes (8-bit RGB).
    pub fn png(&self) -> Vec<u8> {
        let mut out = Vec::new();
        let mut enc = png::Encoder::new(&mut out, self.w as u32, self.h as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        // Writing into a Vec cannot fail, and the buffer has exactly w·h·3 bytes.
        let mut w = enc.write_header().expect("in-memory PNG header");
        w.write_image_data(&self.px).expect("in-memory PNG data");
        drop(w);
        out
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

#[cfg(test)]
mod tests {
    use super::*;

    fn decode(bytes: &[u8]) -> (u32, u32, Vec<u8>) {
        let mut r = png::Decoder::new(std::io::Cursor::new(bytes)).read_info().unwrap();
        let mut buf = vec![0; r.output_buffer_size()];
        let info = r.next_frame(&mut buf).unwrap();
        (info.width, info.height, buf)
    }

    fn count(px: &[u8], c: [u8; 3]) -> usize {
        px.chunks(3).filter(|p| *p == c).count()
    }

    #[test]
    fn primitives_draw_what_they_say_and_clip() {
        let mut c = Canvas::new(20, 10);
        c.rect(2, 2, 4, 3, [255, 0, 0]);
        assert_eq!(count(c.pixels(), [255, 0, 0]), 6);
        c.line(0, 9, 19, 9, [0, 0, 255]);
        assert_eq!(count(c.pixels(), [0, 0, 255]), 20);
        c.line(0, 0, 5, 5, [0, 255, 0]);
        assert_eq!(count(c.pixels(), [0, 255, 0]), 6);
        c.rect(-5, -5, 100, -1, [1, 2, 3]); // entirely outside: nothing
        c.dot(19, 0, [9, 9, 9]); // clipped to the 3×3 corner inside
        assert_eq!(count(c.pixels(), [1, 2, 3]), 0);
        assert_eq!(count(c.pixels(), [9, 9, 9]), 9);
        let (w, h, px) = decode(&c.png());
        assert_eq!((w, h), (20, 10));
        assert_eq!(px, c.pixels());
    }

    #[test]
    fn text_draws_digits_in_the_font() {
        let mut c = Canvas::new(40, 12);
        c.text(0, 0, "1");
        // Glyph '1' has 1+2+1+1+3 = 8 set cells, 2×2 px each; 'x' is not in the font.
        assert_eq!(count(c.pixels(), [0, 0, 0]), 32);
        c.text(10, 0, "x");
        assert_eq!(count(c.pixels(), [0, 0, 0]), 32);
    }
}
