//! Titles and colour bars around a picture, so a PNG says what it shows without the docs: a
//! title strip above (what, which view) and below a colour bar of the picture's colour map
//! with its range, three tick labels with the unit, and the colour of invalid pixels.
//!
//! Text is the public-domain 8 x 8 bitmap font of the `font8x8` crate, drawn at a whole-pixel
//! scale (no anti-aliasing), so pictures stay byte-identical from run to run.

use crate::pictures::{viridis, RgbImage, INVALID};

/// How a legend's values map onto the colour bar.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Scale {
    /// `t = (v - lo) / (hi - lo)`.
    Linear,
    /// `t = ln(v / lo) / ln(hi / lo)` (`0 < lo < hi`): for values spanning decades, such as
    /// the stages' depth ranges.
    Log,
}

impl Scale {
    /// Where `v` falls on `[lo, hi]`, in `[0, 1]` (clamped; NaN stays NaN).
    pub fn position(self, v: f64, lo: f64, hi: f64) -> f64 {
        let t = match self {
            Scale::Linear => (v - lo) / (hi - lo),
            Scale::Log => (v / lo).ln() / (hi / lo).ln(),
        };
        if t.is_nan() {
            t
        } else {
            t.clamp(0.0, 1.0)
        }
    }

    /// The value at position `t` of `[lo, hi]`.
    pub fn value(self, t: f64, lo: f64, hi: f64) -> f64 {
        match self {
            Scale::Linear => lo + t * (hi - lo),
            Scale::Log => lo * (hi / lo).powf(t),
        }
    }
}

/// What a picture's legend says.
#[derive(Debug, Clone, PartialEq)]
pub struct Legend {
    /// The title line (e.g. `depth, network - scene000/1/000000`).
    pub title: String,
    /// The unit after each tick label (`m`, or empty for a probability).
    pub unit: &'static str,
    /// The value at the bar's left end.
    pub lo: f64,
    /// The value at its right end.
    pub hi: f64,
    /// How values map onto it.
    pub scale: Scale,
}

/// Pixels per font pixel.
const TEXT_SCALE: usize = 2;
/// One character cell, pixels.
const CHAR_PX: usize = 8 * TEXT_SCALE;
/// Margin around the text and the bar, pixels.
const MARGIN: usize = 6;
/// Height of the bar itself.
const BAR_PX: usize = 14;
/// Background of the strips.
const PAPER: [u8; 3] = [255, 255, 255];
/// Text and tick colour.
const INK: [u8; 3] = [0, 0, 0];

/// Height of the title strip.
pub const TITLE_PX: usize = CHAR_PX + 2 * MARGIN;
/// Height of the colour-bar strip.
pub const BAR_STRIP_PX: usize = BAR_PX + 4 + CHAR_PX + 2 * MARGIN;

fn put(img: &mut RgbImage, x: usize, y: usize, c: [u8; 3]) {
    if x < img.width && y < img.height {
        let i = 3 * (y * img.width + x);
        if let Some(p) = img.data.get_mut(i..i + 3) {
            p.copy_from_slice(&c);
        }
    }
}

fn fill(img: &mut RgbImage, (x0, y0, w, h): (usize, usize, usize, usize), c: [u8; 3]) {
    for y in y0..y0 + h {
        for x in x0..x0 + w {
            put(img, x, y, c);
        }
    }
}

/// Width of `text` drawn by [`draw_text`].
pub fn text_width(text: &str) -> usize {
    text.chars().count() * CHAR_PX
}

/// Draws `text` with its top-left corner at `(x, y)`; characters outside ASCII are drawn as
/// `?`, and anything past the image's edge is cut.
pub fn draw_text(img: &mut RgbImage, x: usize, y: usize, text: &str, colour: [u8; 3]) {
    for (i, ch) in text.chars().enumerate() {
        let code = if ch.is_ascii() {
            ch as usize
        } else {
            '?' as usize
        };
        let glyph = font8x8::legacy::BASIC_LEGACY
            .get(code)
            .copied()
            .unwrap_or([0; 8]);
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..8 {
                // Bit 0 is the glyph's leftmost pixel.
                if bits & (1 << col) != 0 {
                    let (px, py) = (x + i * CHAR_PX + col * TEXT_SCALE, y + row * TEXT_SCALE);
                    fill(img, (px, py, TEXT_SCALE, TEXT_SCALE), colour);
                }
            }
        }
    }
}

/// A tick label: three significant digits, no exponent for the ranges pictures show.
fn label(v: f64, unit: &str) -> String {
    let a = v.abs();
    let digits = if a >= 100.0 {
        0
    } else if a >= 10.0 {
        1
    } else if a >= 1.0 {
        2
    } else {
        3
    };
    let sep = if unit.is_empty() { "" } else { " " };
    format!("{v:.digits$}{sep}{unit}")
}

/// `picture` with `legend`'s title strip above it and its colour bar below, on white; the
/// picture keeps its pixels. The bar spans the picture's width (at least wide enough for its
/// labels), with ticks at both ends and the middle, and a black swatch labelled `invalid`.
pub fn with_legend(picture: &RgbImage, legend: &Legend) -> RgbImage {
    let labels =
        [0.0, 0.5, 1.0].map(|t| label(legend.scale.value(t, legend.lo, legend.hi), legend.unit));
    let swatch = text_width("invalid") + BAR_PX + 3 * MARGIN;
    let label_room: usize = labels.iter().map(|l| text_width(l) + 2 * MARGIN).sum();
    let width = picture
        .width
        .max(label_room + swatch)
        .max(text_width(&legend.title) + 2 * MARGIN);
    let height = TITLE_PX + picture.height + BAR_STRIP_PX;
    let mut out = RgbImage {
        width,
        height,
        data: PAPER.repeat(width * height),
    };
    draw_text(&mut out, MARGIN, MARGIN, &legend.title, INK);
    for y in 0..picture.height {
        let src = &picture.data[3 * y * picture.width..3 * (y + 1) * picture.width];
        let at = 3 * ((TITLE_PX + y) * width);
        out.data[at..at + src.len()].copy_from_slice(src);
    }
    // The bar: viridis left to right, then the invalid swatch at the right end.
    let y0 = TITLE_PX + picture.height + MARGIN;
    let bar_w = width.saturating_sub(2 * MARGIN + swatch).max(2);
    for x in 0..bar_w {
        let c = viridis(x as f64 / (bar_w - 1) as f64);
        fill(&mut out, (MARGIN + x, y0, 1, BAR_PX), c);
    }
    let sx = MARGIN + bar_w + 2 * MARGIN;
    fill(&mut out, (sx, y0, BAR_PX, BAR_PX), INVALID);
    draw_text(&mut out, sx + BAR_PX + MARGIN, y0, "invalid", INK);
    // Ticks and labels: left-aligned at the start, centred in the middle, right-aligned at
    // the end.
    let ty = y0 + BAR_PX + 4;
    for (k, text) in labels.iter().enumerate() {
        let tick = MARGIN + k * (bar_w - 1) / 2;
        fill(&mut out, (tick, y0 + BAR_PX, 1, 4), INK);
        let w = text_width(text);
        let x = match k {
            0 => MARGIN,
            1 => tick.saturating_sub(w / 2),
            _ => (MARGIN + bar_w).saturating_sub(w),
        };
        draw_text(&mut out, x, ty, text, INK);
    }
    out
}
