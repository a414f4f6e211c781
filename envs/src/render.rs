//! RGB frames: what `Env::render` returns, plus the few drawing and composition helpers that
//! envs and filmstrips share.

use std::path::Path;

/// An 8-bit RGB image, row-major, `height × width × 3`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RgbFrame {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `height * width * 3` bytes, row-major, RGB.
    pub data: Vec<u8>,
}

impl RgbFrame {
    /// A frame filled with `color`.
    pub fn new(width: usize, height: usize, color: [u8; 3]) -> Self {
        let mut data = Vec::with_capacity(width * height * 3);
        for _ in 0..width * height {
            data.extend_from_slice(&color);
        }
        Self {
            width,
            height,
            data,
        }
    }

    /// The colour at `(x, y)`.
    ///
    /// # Panics
    /// Out of bounds.
    pub fn get(&self, x: usize, y: usize) -> [u8; 3] {
        let i = (y * self.width + x) * 3;
        [self.data[i], self.data[i + 1], self.data[i + 2]]
    }

    /// Sets `(x, y)`; out-of-bounds writes are ignored (so shapes may overlap the edge).
    pub fn set(&mut self, x: i64, y: i64, color: [u8; 3]) {
        if x < 0 || y < 0 || x as usize >= self.width || y as usize >= self.height {
            return;
        }
        let i = (y as usize * self.width + x as usize) * 3;
        self.data[i..i + 3].copy_from_slice(&color);
    }

    /// Fills the rectangle with top-left `(x, y)` and size `w × h`, clipped to the frame.
    pub fn fill_rect(&mut self, x: i64, y: i64, w: i64, h: i64, color: [u8; 3]) {
        let x0 = x.max(0) as usize;
        let y0 = y.max(0) as usize;
        let x1 = (x + w).clamp(0, self.width as i64) as usize;
        let y1 = (y + h).clamp(0, self.height as i64) as usize;
        for yy in y0..y1 {
            let row = yy * self.width;
            for xx in x0..x1 {
                let i = (row + xx) * 3;
                self.data[i..i + 3].copy_from_slice(&color);
            }
        }
    }

    /// Draws a line from `(x0, y0)` to `(x1, y1)` (Bresenham), `thickness` pixels wide.
    pub fn line(
        &mut self,
        (x0, y0): (i64, i64),
        (x1, y1): (i64, i64),
        thickness: i64,
        color: [u8; 3],
    ) {
        let (dx, dy) = ((x1 - x0).abs(), -(y1 - y0).abs());
        let (sx, sy) = (if x0 < x1 { 1 } else { -1 }, if y0 < y1 { 1 } else { -1 });
        let (mut x, mut y, mut err) = (x0, y0, dx + dy);
        let r = thickness / 2;
        loop {
            self.fill_rect(x - r, y - r, thickness.max(1), thickness.max(1), color);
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

    /// Each pixel becomes a `k × k` block.
    pub fn upscale(&self, k: usize) -> Self {
        let mut out = Self::new(self.width * k, self.height * k, [0; 3]);
        for y in 0..out.height {
            for x in 0..out.width {
                let c = self.get(x / k, y / k);
                let i = (y * out.width + x) * 3;
                out.data[i..i + 3].copy_from_slice(&c);
            }
        }
        out
    }

    /// Places frames side by side with `gap` pixels of `background` between them (a
    /// filmstrip); frames of different heights are top-aligned.
    pub fn hstack(frames: &[RgbFrame], gap: usize, background: [u8; 3]) -> Self {
        let height = frames.iter().map(|f| f.height).max().unwrap_or(1);
        let width =
            frames.iter().map(|f| f.width).sum::<usize>() + gap * frames.len().saturating_sub(1);
        let mut out = Self::new(width.max(1), height, background);
        let mut x0 = 0;
        for f in frames {
            for y in 0..f.height {
                let src = &f.data[y * f.width * 3..(y + 1) * f.width * 3];
                let dst = (y * out.width + x0) * 3;
                out.data[dst..dst + src.len()].copy_from_slice(src);
            }
            x0 += f.width + gap;
        }
        out
    }

    /// Stacks frames top to bottom with `gap` pixels of `background` between them; frames of
    /// different widths are left-aligned.
    pub fn vstack(frames: &[RgbFrame], gap: usize, background: [u8; 3]) -> Self {
        let width = frames.iter().map(|f| f.width).max().unwrap_or(1);
        let height =
            frames.iter().map(|f| f.height).sum::<usize>() + gap * frames.len().saturating_sub(1);
        let mut out = Self::new(width, height.max(1), background);
        let mut y0 = 0;
        for f in frames {
            for y in 0..f.height {
                let src = &f.data[y * f.width * 3..(y + 1) * f.width * 3];
                let dst = ((y0 + y) * out.width) * 3;
                out.data[dst..dst + src.len()].copy_from_slice(src);
            }
            y0 += f.height + gap;
        }
        out
    }

    /// Writes the frame as a PNG.
    ///
    /// # Errors
    /// I/O or encoding errors, with the path in the message.
    pub fn save_png(&self, path: &Path) -> std::io::Result<()> {
        let named =
            |e: png::EncodingError| std::io::Error::other(format!("{}: {e}", path.display()));
        // Encoded in memory, then written through the one atomic-write helper: a kill or a full
        // disk never leaves a truncated PNG under its final name.
        let mut bytes = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut bytes, self.width as u32, self.height as u32);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut w = enc.write_header().map_err(named)?;
            w.write_image_data(&self.data).map_err(named)?;
            w.finish().map_err(named)?;
        }
        feint_io::write_atomic(path, &bytes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fill_rect_clips_and_hstack_lays_out() {
        let mut a = RgbFrame::new(4, 3, [0; 3]);
        a.fill_rect(-1, -1, 3, 3, [255, 0, 0]);
        assert_eq!(a.get(0, 0), [255, 0, 0]);
        assert_eq!(a.get(1, 1), [255, 0, 0]);
        assert_eq!(a.get(2, 2), [0, 0, 0]);
        let b = RgbFrame::new(2, 5, [0, 255, 0]);
        let s = RgbFrame::hstack(&[a.clone(), b], 1, [9, 9, 9]);
        assert_eq!((s.width, s.height), (7, 5));
        assert_eq!(s.get(4, 0), [9, 9, 9]);
        assert_eq!(s.get(5, 4), [0, 255, 0]);
        assert_eq!(s.get(0, 4), [9, 9, 9]);
        let v = RgbFrame::vstack(&[a.clone(), RgbFrame::new(2, 1, [1, 1, 1])], 2, [7, 7, 7]);
        assert_eq!((v.width, v.height), (4, 6));
        assert_eq!(v.get(0, 3), [7, 7, 7]);
        assert_eq!(v.get(1, 5), [1, 1, 1]);
        assert_eq!(v.get(3, 5), [7, 7, 7]);
        let u = a.upscale(2);
        assert_eq!((u.width, u.height), (8, 6));
        assert_eq!(u.get(3, 3), [255, 0, 0]);
    }

    #[test]
    fn line_hits_both_ends() {
        let mut f = RgbFrame::new(10, 10, [0; 3]);
        f.line((1, 1), (8, 5), 1, [1, 2, 3]);
        assert_eq!(f.get(1, 1), [1, 2, 3]);
        assert_eq!(f.get(8, 5), [1, 2, 3]);
    }
}
