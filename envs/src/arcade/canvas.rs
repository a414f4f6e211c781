//! The frame buffer every arcade game draws into: a `W × H` grid of palette indices, with
//! rectangle, bitmap-sprite and 3×5-digit drawing. A game's [`Palette`] maps each index to the
//! gray level of the observation and to the colour of `render()`.

use crate::RgbFrame;

/// Native width of every arcade frame, in pixels.
pub const WIDTH: usize = 48;
/// Native height of every arcade frame, in pixels.
pub const HEIGHT: usize = 48;

/// One palette entry: the observation's gray level and the rendered colour.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shade {
    /// Gray level in the observation (`0..=255`, divided by 255).
    pub gray: u8,
    /// Colour in `render()` frames.
    pub rgb: [u8; 3],
}

/// A game's palette; index 0 is the background.
pub type Palette = &'static [Shade];

/// Shorthand for a palette entry.
pub(crate) const fn shade(gray: u8, rgb: [u8; 3]) -> Shade {
    Shade { gray, rgb }
}

/// A `WIDTH × HEIGHT` grid of palette indices.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct Canvas {
    pub px: Vec<u8>,
}

/// 3×5 digits, one row of 3 bits per nibble, top row first (bit 2 = left column).
const DIGITS: [[u8; 5]; 10] = [
    [0b111, 0b101, 0b101, 0b101, 0b111],
    [0b010, 0b110, 0b010, 0b010, 0b111],
    [0b111, 0b001, 0b111, 0b100, 0b111],
    [0b111, 0b001, 0b011, 0b001, 0b111],
    [0b101, 0b101, 0b111, 0b001, 0b001],
    [0b111, 0b100, 0b111, 0b001, 0b111],
    [0b111, 0b100, 0b111, 0b101, 0b111],
    [0b111, 0b001, 0b010, 0b010, 0b010],
    [0b111, 0b101, 0b111, 0b101, 0b111],
    [0b111, 0b101, 0b111, 0b001, 0b111],
];

impl Canvas {
    /// A background-filled canvas.
    pub fn new() -> Self {
        Self {
            px: vec![0; WIDTH * HEIGHT],
        }
    }

    /// Fills the canvas with the background (index 0).
    pub fn clear(&mut self) {
        self.px.fill(0);
    }

    /// The index at `(x, y)`, or 0 outside the canvas.
    #[cfg(test)]
    pub fn get(&self, x: i32, y: i32) -> u8 {
        if x < 0 || y < 0 || x >= WIDTH as i32 || y >= HEIGHT as i32 {
            0
        } else {
            self.px[y as usize * WIDTH + x as usize]
        }
    }

    /// Sets `(x, y)`; writes outside the canvas are ignored.
    pub fn set(&mut self, x: i32, y: i32, c: u8) {
        if x >= 0 && y >= 0 && x < WIDTH as i32 && y < HEIGHT as i32 {
            self.px[y as usize * WIDTH + x as usize] = c;
        }
    }

    /// Fills the `w × h` rectangle at top-left `(x, y)`, clipped to the canvas.
    pub fn rect(&mut self, x: i32, y: i32, w: i32, h: i32, c: u8) {
        let x0 = x.clamp(0, WIDTH as i32) as usize;
        let x1 = (x + w).clamp(0, WIDTH as i32) as usize;
        let y0 = y.clamp(0, HEIGHT as i32) as usize;
        let y1 = (y + h).clamp(0, HEIGHT as i32) as usize;
        if x0 >= x1 {
            return;
        }
        for yy in y0..y1 {
            self.px[yy * WIDTH + x0..yy * WIDTH + x1].fill(c);
        }
    }

    /// Draws a bitmap sprite: one `u8` per row, bit `w-1-i` is column `i`.
    pub fn sprite(&mut self, x: i32, y: i32, w: i32, rows: &[u8], c: u8) {
        for (dy, &bits) in rows.iter().enumerate() {
            for dx in 0..w {
                if bits >> (w - 1 - dx) & 1 == 1 {
                    self.set(x + dx, y + dy as i32, c);
                }
            }
        }
    }

    /// Draws `value` right-aligned in `digits` 3×5 digits (4 px apart) from `(x, y)`,
    /// with leading zeros; larger values show their last `digits` digits.
    pub fn number(&mut self, x: i32, y: i32, value: u64, digits: u32, c: u8) {
        let mut v = value;
        for i in (0..digits as i32).rev() {
            let d = (v % 10) as usize;
            v /= 10;
            self.sprite(x + 4 * i, y, 3, &DIGITS[d], c);
        }
    }

    /// A row of `n` 2×2 pips (lives, torpedoes) from `(x, y)`, 3 px apart, growing right.
    pub fn pips(&mut self, x: i32, y: i32, n: u32, c: u8) {
        for i in 0..n as i32 {
            self.rect(x + 3 * i, y, 2, 2, c);
        }
    }

    /// The RGB frame of this canvas under `palette`, each pixel a `scale × scale` block.
    pub fn to_rgb(&self, palette: Palette, scale: usize) -> RgbFrame {
        let mut f = RgbFrame::new(WIDTH, HEIGHT, palette[0].rgb);
        for (i, &p) in self.px.iter().enumerate() {
            f.data[i * 3..i * 3 + 3].copy_from_slice(&palette[p as usize].rgb);
        }
        if scale > 1 {
            f.upscale(scale)
        } else {
            f
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shapes_clip_and_digits_draw() {
        let mut c = Canvas::new();
        c.rect(-2, -2, 4, 4, 3);
        assert_eq!(c.get(1, 1), 3);
        assert_eq!(c.get(2, 2), 0);
        c.rect(46, 46, 10, 10, 2);
        assert_eq!(c.get(47, 47), 2);
        c.clear();
        c.number(0, 10, 8, 1, 1);
        let lit = c.px.iter().filter(|&&p| p == 1).count();
        assert_eq!(lit, 13, "an 8 lights 13 of 15 cells");
        c.clear();
        c.number(0, 0, 1234, 2, 1);
        // "34": the 3's top row is 3 px wide at x 0..3, the 4's top row is `1 0 1` at x 4..7.
        assert_eq!(
            (c.get(0, 0), c.get(4, 0), c.get(5, 0), c.get(6, 0)),
            (1, 1, 0, 1)
        );
    }
}
