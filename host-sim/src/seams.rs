//! Tile seams a user can measure: the tile grid a run used, written beside its depth maps, and
//! how much larger the depth steps across the grid's borders are than the steps elsewhere.
//!
//! Grid file (`adr-mvs run` writes `<out>/Tiles/<set>/<view>/<name>.txt`): a comment line,
//! then `size <width> <height>` (the depth map's full resolution), then one tile core per line
//! as `<x0> <y0> <w> <h>` in full-resolution pixels. A whole-image run writes one core.
//!
//! Seam measure of a depth map and its grid: over every pair of horizontally or vertically
//! adjacent pixels with both depths finite, the mean `|d_a - d_b|` of the pairs that straddle
//! a core border (the *border step*) and of all other pairs (the *interior step*); the ratio
//! border / interior is about 1 when the tiles cannot be seen and grows with the seams. Scene
//! edges raise both alike, so the ratio compares like with like on large images.

use crate::error::{Result, SimError};
use std::fmt::Write as _;
use std::path::Path;

/// The tile cores of one run of one view.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CoreGrid {
    /// Depth map width (full resolution).
    pub width: usize,
    /// Depth map height (full resolution).
    pub height: usize,
    /// Cores as `[x0, y0, w, h]`, full-resolution pixels.
    pub cores: Vec<[usize; 4]>,
}

/// The first line of a grid file.
const HEADER: &str = "# adr-mvs tile grid: size <width> <height>, then one core per line: \
                      <x0> <y0> <w> <h> (full-resolution pixels)";

impl CoreGrid {
    /// The grid file's text ([module docs](self)).
    pub fn to_text(&self) -> String {
        let mut s = format!("{HEADER}\nsize {} {}\n", self.width, self.height);
        for [x0, y0, w, h] in &self.cores {
            let _ = writeln!(s, "{x0} {y0} {w} {h}");
        }
        s
    }

    /// Parses a grid file's text; `path` names the file in errors.
    ///
    /// # Errors
    /// `Format` for a missing `size` line, a malformed line, or a core that is empty or
    /// reaches outside the size.
    pub fn parse(text: &str, path: &Path) -> Result<CoreGrid> {
        let bad =
            |line: usize, what: String| SimError::format(path, format!("line {line}: {what}"));
        let mut lines = text
            .lines()
            .enumerate()
            .map(|(i, l)| (i + 1, l.trim()))
            .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
        let numbers = |line: usize, fields: &[&str], n: usize| -> Result<Vec<usize>> {
            if fields.len() != n {
                return Err(bad(
                    line,
                    format!("expected {n} numbers, got {}", fields.len()),
                ));
            }
            fields
                .iter()
                .map(|f| {
                    f.parse::<usize>()
                        .map_err(|_| bad(line, format!("`{f}` is not a pixel count")))
                })
                .collect()
        };
        let Some((line, first)) = lines.next() else {
            return Err(SimError::format(path, "no `size <width> <height>` line"));
        };
        let fields: Vec<&str> = first.split_whitespace().collect();
        if fields.first() != Some(&"size") {
            return Err(bad(line, "expected `size <width> <height>`".to_string()));
        }
        let size = numbers(line, &fields[1..], 2)?;
        let (width, height) = (size[0], size[1]);
        let mut cores = Vec::new();
        for (line, text) in lines {
            let fields: Vec<&str> = text.split_whitespace().collect();
            let v = numbers(line, &fields, 4)?;
            let [x0, y0, w, h] = [v[0], v[1], v[2], v[3]];
            let inside = w > 0
                && h > 0
                && x0.checked_add(w).is_some_and(|e| e <= width)
                && y0.checked_add(h).is_some_and(|e| e <= height);
            if !inside {
                return Err(bad(
                    line,
                    format!("core {x0} {y0} {w} {h} is empty or outside {width}x{height}"),
                ));
            }
            cores.push([x0, y0, w, h]);
        }
        Ok(CoreGrid {
            width,
            height,
            cores,
        })
    }

    /// Reads a grid file.
    ///
    /// # Errors
    /// `Io` if it cannot be read, `Format` if it is larger than the text limit
    /// ([`crate::dataset::read_text`]); as [`CoreGrid::parse`].
    pub fn read(path: &Path) -> Result<CoreGrid> {
        let text = crate::dataset::read_text(path, "a tile grid")?;
        CoreGrid::parse(&text, path)
    }
}

/// Depth steps across a grid's borders and elsewhere (summed, so images can be pooled).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SeamStats {
    /// Sum of `|step|` over border pairs, metres.
    pub border_sum_m: f64,
    /// Border pairs counted.
    pub border_pairs: u64,
    /// Sum of `|step|` over all other pairs, metres.
    pub interior_sum_m: f64,
    /// Other pairs counted.
    pub interior_pairs: u64,
}

impl SeamStats {
    /// Mean step across borders, metres (NaN without border pairs).
    pub fn border_step_m(&self) -> f64 {
        mean(self.border_sum_m, self.border_pairs)
    }

    /// Mean step between other neighbours, metres (NaN without such pairs).
    pub fn interior_step_m(&self) -> f64 {
        mean(self.interior_sum_m, self.interior_pairs)
    }

    /// Border step / interior step (NaN if either is undefined or the interior is flat).
    pub fn ratio(&self) -> f64 {
        let (b, i) = (self.border_step_m(), self.interior_step_m());
        if b.is_finite() && i.is_finite() && i > 0.0 {
            b / i
        } else {
            f64::NAN
        }
    }

    /// Both images' pairs together.
    pub fn pooled(self, other: SeamStats) -> SeamStats {
        SeamStats {
            border_sum_m: self.border_sum_m + other.border_sum_m,
            border_pairs: self.border_pairs + other.border_pairs,
            interior_sum_m: self.interior_sum_m + other.interior_sum_m,
            interior_pairs: self.interior_pairs + other.interior_pairs,
        }
    }
}

fn mean(sum: f64, n: u64) -> f64 {
    if n == 0 {
        f64::NAN
    } else {
        sum / n as f64
    }
}

/// The seam measure of `depth` (`width x height`, row-major) under `grid`.
///
/// # Errors
/// `Format` (naming `path`) if the grid's size is not the map's or `depth` has the wrong
/// length.
pub fn seam_stats(
    depth: &[f32],
    width: usize,
    height: usize,
    grid: &CoreGrid,
    path: &Path,
) -> Result<SeamStats> {
    if (grid.width, grid.height) != (width, height) || depth.len() != width * height {
        return Err(SimError::format(
            path,
            format!(
                "tile grid is for {}x{}, the depth map is {width}x{height}",
                grid.width, grid.height
            ),
        ));
    }
    // Border between (x, y) and (x + 1, y) / (x, y + 1), from each core's left and top edges.
    let mut right_border = vec![false; width * height];
    let mut below_border = vec![false; width * height];
    for &[x0, y0, w, h] in &grid.cores {
        if x0 > 0 {
            for y in y0..y0 + h {
                right_border[y * width + x0 - 1] = true;
            }
        }
        if y0 > 0 {
            for x in x0..x0 + w {
                below_border[(y0 - 1) * width + x] = true;
            }
        }
    }
    let mut stats = SeamStats::default();
    let mut add = |a: f32, b: f32, border: bool| {
        if a.is_finite() && b.is_finite() {
            let step = f64::from((a - b).abs());
            if border {
                stats.border_sum_m += step;
                stats.border_pairs += 1;
            } else {
                stats.interior_sum_m += step;
                stats.interior_pairs += 1;
            }
        }
    };
    for y in 0..height {
        for x in 0..width {
            let i = y * width + x;
            if x + 1 < width {
                add(depth[i], depth[i + 1], right_border[i]);
            }
            if y + 1 < height {
                add(depth[i], depth[i + width], below_border[i]);
            }
        }
    }
    Ok(stats)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn grid_2x2(w: usize, h: usize) -> CoreGrid {
        let (hw, hh) = (w / 2, h / 2);
        CoreGrid {
            width: w,
            height: h,
            cores: vec![
                [0, 0, hw, hh],
                [hw, 0, w - hw, hh],
                [0, hh, hw, h - hh],
                [hw, hh, w - hw, h - hh],
            ],
        }
    }

    #[test]
    fn a_smooth_ramp_has_ratio_one_and_a_step_at_the_border_shows() {
        let (w, h) = (16, 12);
        let p = PathBuf::from("t");
        let ramp: Vec<f32> = (0..w * h).map(|i| (i % w) as f32 * 0.5).collect();
        let g = grid_2x2(w, h);
        let s = seam_stats(&ramp, w, h, &g, &p).unwrap();
        // Horizontal steps are 0.5 everywhere, vertical ones 0: border pairs are 12 horizontal
        // (step 0.5) and 16 vertical (step 0); the interior has the rest.
        assert_eq!(s.border_pairs, 12 + 16);
        assert!((s.border_step_m() - 6.0 / 28.0).abs() < 1e-12);
        // The same map offset by 3 m in the right half: only border pairs change.
        let stepped: Vec<f32> = ramp
            .iter()
            .enumerate()
            .map(|(i, &d)| if i % w >= w / 2 { d + 3.0 } else { d })
            .collect();
        let t = seam_stats(&stepped, w, h, &g, &p).unwrap();
        assert_eq!(t.interior_sum_m, s.interior_sum_m);
        assert!(
            t.ratio() > 5.0 * s.ratio(),
            "{} vs {}",
            t.ratio(),
            s.ratio()
        );
        // One core: no border at all.
        let whole = CoreGrid {
            width: w,
            height: h,
            cores: vec![[0, 0, w, h]],
        };
        let u = seam_stats(&stepped, w, h, &whole, &p).unwrap();
        assert_eq!(u.border_pairs, 0);
        assert!(u.ratio().is_nan());
    }

    #[test]
    fn nan_pixels_are_left_out_and_sizes_must_match() {
        let (w, h) = (8, 8);
        let p = PathBuf::from("t");
        let mut d = vec![1.0f32; w * h];
        d[3] = f32::NAN;
        let s = seam_stats(&d, w, h, &grid_2x2(w, h), &p).unwrap();
        // 2 w (h - 1) pairs in all, minus the three pairs touching pixel 3.
        assert_eq!(
            s.border_pairs + s.interior_pairs,
            (2 * w * (h - 1) - 3) as u64
        );
        assert!(seam_stats(&d, w, h, &grid_2x2(w, 2 * h), &p).is_err());
        assert!(seam_stats(&d[1..], w, h, &grid_2x2(w, h), &p).is_err());
    }

    #[test]
    fn grid_files_round_trip_and_bad_ones_are_typed_errors() {
        let p = PathBuf::from("grid.txt");
        let g = grid_2x2(10, 6);
        assert_eq!(CoreGrid::parse(&g.to_text(), &p).unwrap(), g);
        for bad in [
            "",
            "# only a comment\n",
            "size 10\n",
            "size 10 6\n0 0 5\n",
            "size 10 6\n0 0 0 3\n",
            "size 10 6\n6 0 5 3\n",
            "size 10 6\n0 0 x 3\n",
            "core 0 0 1 1\n",
        ] {
            let err = CoreGrid::parse(bad, &p).unwrap_err();
            assert!(err.to_string().contains("grid.txt"), "{bad:?}: {err}");
        }
    }
}
