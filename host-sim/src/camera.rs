//! Host cameras (OpenCV world->camera, K) and the one conversion from the WHU camera convention.
//!
//! Two representations:
//! - [`WhuCamera`]: the content of a WHU / LuoJia camera text file, as stored: a camera->world
//!   pose whose camera axes are **X right, Y up** (the camera looks along -Z), one focal length
//!   and the principal point in pixels, the predefined depth range and interval, and the location
//!   record. [`parse_whu_camera`] / [`read_whu_camera`] read it, [`format_whu_camera`] writes it.
//! - [`HostCamera`]: what the kernel side uses, in f64: world->camera `x_cam = R x_world + t` in
//!   the **OpenCV** camera frame (x right, y down, z forward) and `K = [[f,0,cx],[0,f,cy],[0,0,1]]`.
//!   A pixel `(u, v)` (column, row; pixel centres at integer coordinates, as the PyTorch loaders
//!   index them) sees camera point `z * K^-1 [u, v, 1]`; depth is the camera z.
//!
//! [`whu_to_host`] is the only place where the two conventions meet (docs/design-notes.md N7):
//! `R_wc <- R_wc * diag(1,-1,-1)`, then `T_cw = inverse(T_wc)`, `K` from `f, x0, y0`.

use crate::error::{Result, SimError};
use std::path::Path;

/// A 3x3 matrix, row-major (`m[row][col]`).
pub type Mat3 = [[f64; 3]; 3];
/// A 3-vector.
pub type Vec3 = [f64; 3];

/// The content of a WHU-format camera text file (docs/design-notes.md N7), in the file's
/// convention.
#[derive(Debug, Clone, PartialEq)]
pub struct WhuCamera {
    /// Camera->world pose `T_wc` (4x4, row-major). Camera axes X right, Y up, looking along -Z.
    pub t_wc: [[f64; 4]; 4],
    /// Focal length in pixels (both axes).
    pub f: f64,
    /// Principal point column in pixels.
    pub x0: f64,
    /// Principal point row in pixels.
    pub y0: f64,
    /// Predefined minimum depth (metres), as SfM reports it: real depths may fall below it.
    pub d_min: f64,
    /// Predefined maximum depth (metres): real depths may exceed it.
    pub d_max: f64,
    /// Depth interval (metres), 0.1 m on WHU.
    pub interval: f64,
    /// The location record, tokens as in the file: `IMAGE_INDEX 0 0 0 0 WIDTH HEIGHT` on WHU.
    /// Carried through unchanged; empty if the file has none.
    pub location: Vec<String>,
}

/// A camera on the kernel side, in f64: OpenCV world->camera pose and pinhole intrinsics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HostCamera {
    /// World->camera rotation (OpenCV camera axes: x right, y down, z forward).
    pub r: Mat3,
    /// World->camera translation: `x_cam = r * x_world + t`.
    pub t: Vec3,
    /// Focal length in pixels (both axes).
    pub f: f64,
    /// Principal point column in pixels.
    pub cx: f64,
    /// Principal point row in pixels.
    pub cy: f64,
}

impl HostCamera {
    /// The intrinsic matrix `K = [[f,0,cx],[0,f,cy],[0,0,1]]`.
    pub fn k(&self) -> Mat3 {
        [
            [self.f, 0.0, self.cx],
            [0.0, self.f, self.cy],
            [0.0, 0.0, 1.0],
        ]
    }

    /// The world point in camera coordinates.
    pub fn to_camera(&self, p: Vec3) -> Vec3 {
        add(mat_vec(&self.r, p), self.t)
    }

    /// Camera coordinates back to world coordinates.
    pub fn to_world(&self, p_cam: Vec3) -> Vec3 {
        mat_t_vec(&self.r, sub(p_cam, self.t))
    }

    /// Projects a world point: `Some((u, v, z))` with pixel column `u`, row `v` and camera depth
    /// `z`, or `None` if the point is not in front of the camera (`z <= 0`).
    pub fn project(&self, p: Vec3) -> Option<(f64, f64, f64)> {
        let c = self.to_camera(p);
        if c[2] <= 0.0 {
            return None;
        }
        Some((
            self.f * c[0] / c[2] + self.cx,
            self.f * c[1] / c[2] + self.cy,
            c[2],
        ))
    }

    /// The world point seen at pixel `(u, v)` at camera depth `depth` (camera z, not range).
    pub fn backproject(&self, u: f64, v: f64, depth: f64) -> Vec3 {
        let ray = self.ray_camera(u, v);
        self.to_world([ray[0] * depth, ray[1] * depth, depth])
    }

    /// The camera-frame ray `K^-1 [u, v, 1]` (its z is 1).
    pub fn ray_camera(&self, u: f64, v: f64) -> Vec3 {
        [(u - self.cx) / self.f, (v - self.cy) / self.f, 1.0]
    }

    /// The camera centre in world coordinates, `-R^T t`.
    pub fn center(&self) -> Vec3 {
        let c = mat_t_vec(&self.r, self.t);
        [-c[0], -c[1], -c[2]]
    }

    /// The same camera for an image resized by `scale` (e.g. 0.5 for half resolution):
    /// `f, cx, cy` are multiplied by `scale`, as the MVS loaders scale K.
    pub fn scaled(&self, scale: f64) -> HostCamera {
        HostCamera {
            f: self.f * scale,
            cx: self.cx * scale,
            cy: self.cy * scale,
            ..*self
        }
    }

    /// The world->camera pose as a 4x4 row-major matrix `[R | t; 0 0 0 1]`.
    pub fn extrinsic(&self) -> [[f64; 4]; 4] {
        let r = &self.r;
        [
            [r[0][0], r[0][1], r[0][2], self.t[0]],
            [r[1][0], r[1][1], r[1][2], self.t[1]],
            [r[2][0], r[2][1], r[2][2], self.t[2]],
            [0.0, 0.0, 0.0, 1.0],
        ]
    }
}

/// Tolerance on `R^T R = I` and `det R = 1` for a camera rotation read from text (files store
/// about 6-9 significant digits).
const ROTATION_TOLERANCE: f64 = 1e-3;

/// Converts a WHU camera (camera->world, X right / Y up) to the kernel-side OpenCV camera.
///
/// This is the project's only conversion between the two conventions (docs/design-notes.md N7):
/// `R_wc <- R_wc * diag(1,-1,-1)`, then `R = R_wc^T`, `t = -R_wc^T t_wc`, and
/// `K = [[f,0,x0],[0,f,y0],[0,0,1]]`. `path` names the source in errors. Fails (naming the
/// file) if an entry is not finite, `f <= 0`, the bottom row is not `0 0 0 1`, or the rotation
/// is not orthonormal with determinant +1.
pub fn whu_to_host(whu: &WhuCamera, path: &Path) -> Result<HostCamera> {
    let finite = whu.t_wc.iter().flatten().all(|v| v.is_finite())
        && [whu.f, whu.x0, whu.y0].iter().all(|v| v.is_finite());
    if !finite {
        return Err(SimError::format(path, "camera has a NaN or infinite entry"));
    }
    if whu.f <= 0.0 {
        return Err(SimError::format(
            path,
            format!("focal length {} is not positive", whu.f),
        ));
    }
    let bottom = whu.t_wc[3];
    if bottom[0].abs() > 1e-9 || bottom[1].abs() > 1e-9 || bottom[2].abs() > 1e-9 {
        return Err(SimError::format(
            path,
            format!("extrinsic bottom row is {bottom:?}, expected 0 0 0 1"),
        ));
    }
    if (bottom[3] - 1.0).abs() > 1e-9 {
        return Err(SimError::format(
            path,
            format!("extrinsic bottom row is {bottom:?}, expected 0 0 0 1"),
        ));
    }
    let mut r_wc = [[0.0; 3]; 3];
    for (row, src) in r_wc.iter_mut().zip(&whu.t_wc) {
        row.copy_from_slice(&src[..3]);
    }
    check_rotation(&r_wc, path)?;
    // Photogrammetric camera axes (X right, Y up, -Z forward) -> OpenCV (x right, y down, z
    // forward): negate the second and third columns of R_wc.
    for row in &mut r_wc {
        row[1] = -row[1];
        row[2] = -row[2];
    }
    let t_wc = [whu.t_wc[0][3], whu.t_wc[1][3], whu.t_wc[2][3]];
    let r = transpose(&r_wc);
    let rt = mat_vec(&r, t_wc);
    Ok(HostCamera {
        r,
        t: [-rt[0], -rt[1], -rt[2]],
        f: whu.f,
        cx: whu.x0,
        cy: whu.y0,
    })
}

/// Checks that `r` is a proper rotation within [`ROTATION_TOLERANCE`].
fn check_rotation(r: &Mat3, path: &Path) -> Result<()> {
    let rtr = mat_mul(&transpose(r), r);
    let mut worst = 0.0f64;
    for (i, row) in rtr.iter().enumerate() {
        for (j, v) in row.iter().enumerate() {
            let want = if i == j { 1.0 } else { 0.0 };
            worst = worst.max((v - want).abs());
        }
    }
    let det = det3(r);
    if worst > ROTATION_TOLERANCE || (det - 1.0).abs() > ROTATION_TOLERANCE {
        return Err(SimError::format(
            path,
            format!(
                "extrinsic rotation is not a rotation (|R^T R - I| = {worst:.3e}, det = {det:.6})"
            ),
        ));
    }
    Ok(())
}

/// Number of numeric words a WHU camera file needs after "extrinsic": 16 pose + 3 intrinsic +
/// 3 depth-range words.
const WHU_NUMERIC_WORDS: usize = 22;

/// Parses the text of a WHU camera file (docs/design-notes.md N7). `path` names the file in
/// errors, which carry the 1-based line of the offending word. The pose is returned as stored
/// (camera->world); convert it with [`whu_to_host`]. Checks: the first word is "extrinsic",
/// at least 22 numeric words follow, every one parses and is finite; `d_min < d_max`,
/// `interval > 0`. Words after the 22nd are the location record.
pub fn parse_whu_camera(text: &str, path: &Path) -> Result<WhuCamera> {
    let words: Vec<(usize, &str)> = text
        .lines()
        .enumerate()
        .flat_map(|(i, line)| line.split_whitespace().map(move |w| (i + 1, w)))
        .collect();
    let Some(&(first_line, first)) = words.first() else {
        return Err(SimError::parse(path, 0, "empty camera file"));
    };
    if first != "extrinsic" {
        return Err(SimError::parse(
            path,
            first_line,
            format!("expected the word \"extrinsic\", found {first:?}"),
        ));
    }
    if words.len() < 1 + WHU_NUMERIC_WORDS {
        let last_line = words.last().map_or(0, |w| w.0);
        return Err(SimError::parse(
            path,
            last_line,
            format!(
                "camera file has {} numeric words, expected at least {WHU_NUMERIC_WORDS} \
                 (16 extrinsic, f x0 y0, d_min d_max interval)",
                words.len() - 1
            ),
        ));
    }
    check_blocks(text, path)?;
    let mut nums = [0.0f64; WHU_NUMERIC_WORDS];
    for (slot, &(line, word)) in nums.iter_mut().zip(&words[1..=WHU_NUMERIC_WORDS]) {
        let v: f64 = word
            .parse()
            .map_err(|_| SimError::parse(path, line, format!("{word:?} is not a number")))?;
        if !v.is_finite() {
            return Err(SimError::parse(
                path,
                line,
                format!("{word:?} is not a finite number"),
            ));
        }
        *slot = v;
    }
    let mut t_wc = [[0.0; 4]; 4];
    for (i, row) in t_wc.iter_mut().enumerate() {
        row.copy_from_slice(&nums[i * 4..i * 4 + 4]);
    }
    let [f, x0, y0, d_min, d_max, interval] =
        [nums[16], nums[17], nums[18], nums[19], nums[20], nums[21]];
    let range_line = words[WHU_NUMERIC_WORDS].0;
    if d_min >= d_max {
        return Err(SimError::parse(
            path,
            range_line,
            format!("depth range [{d_min}, {d_max}] is empty"),
        ));
    }
    if interval <= 0.0 {
        return Err(SimError::parse(
            path,
            range_line,
            format!("depth interval {interval} is not positive"),
        ));
    }
    let location = words[1 + WHU_NUMERIC_WORDS..]
        .iter()
        .map(|&(_, w)| w.to_string())
        .collect();
    Ok(WhuCamera {
        t_wc,
        f,
        x0,
        y0,
        d_min,
        d_max,
        interval,
        location,
    })
}

/// In the WHU layout the matrix, the intrinsics and the depth range are blocks separated by
/// blank lines. When the file has that layout, a block with a word missing or extra is named
/// here: otherwise every later number would shift into the wrong field, and a deleted matrix
/// row would be reported as an empty depth range read from the location record. A file
/// without blank lines is left to the word-by-word reading.
fn check_blocks(text: &str, path: &Path) -> Result<()> {
    // (first line, last line, words) of each run of non-blank lines, 1-based lines.
    let mut blocks: Vec<(usize, usize, usize)> = Vec::new();
    let mut open = false;
    for (i, line) in text.lines().enumerate() {
        let n = line.split_whitespace().count();
        if n == 0 {
            open = false;
            continue;
        }
        match blocks.last_mut() {
            Some(b) if open => {
                b.1 = i + 1;
                b.2 += n;
            }
            _ => blocks.push((i + 1, i + 1, n)),
        }
        open = true;
    }
    if blocks.len() < 2 {
        return Ok(());
    }
    // The first block holds the word "extrinsic" and the 16 matrix entries.
    let expected: [(usize, bool, &str); 3] = [
        (
            17,
            true,
            "\"extrinsic\" and the 4 x 4 matrix (4 rows of 4 numbers)",
        ),
        (3, true, "the intrinsics f x0 y0"),
        (3, false, "the depth range d_min d_max interval"),
    ];
    for (&(first, last, words), (want, exact, what)) in blocks.iter().zip(expected) {
        if words < want || (exact && words != want) {
            let (got, need) = if want == 17 {
                (words.saturating_sub(1), 16)
            } else {
                (words, want)
            };
            return Err(SimError::parse(
                path,
                first,
                format!(
                    "{what}: lines {first}-{last} hold {got} numbers, expected {need}{}",
                    if exact { "" } else { " or more" }
                ),
            ));
        }
    }
    Ok(())
}

/// Reads and parses a WHU camera file ([`parse_whu_camera`]).
pub fn read_whu_camera(path: &Path) -> Result<WhuCamera> {
    let text = crate::dataset::read_text(path, "a camera file")?;
    parse_whu_camera(&text, path)
}

/// Formats a camera in the WHU text layout: "extrinsic", four rows of `T_wc`, a blank line,
/// `f x0 y0`, a blank line, `d_min d_max interval`, a blank line, the location record.
/// Numbers are written with enough digits to round-trip the geometry far below a pixel.
pub fn format_whu_camera(cam: &WhuCamera) -> String {
    let mut s = String::from("extrinsic\n");
    for row in &cam.t_wc {
        s.push_str(&format!(
            "{:.9} {:.9} {:.9} {:.6}\n",
            row[0], row[1], row[2], row[3]
        ));
    }
    s.push_str(&format!("\n{:.6} {:.6} {:.6}\n", cam.f, cam.x0, cam.y0));
    s.push_str(&format!(
        "\n{:.6} {:.6} {:.6}\n",
        cam.d_min, cam.d_max, cam.interval
    ));
    if !cam.location.is_empty() {
        s.push('\n');
        s.push_str(&cam.location.join(" "));
        s.push('\n');
    }
    s
}

/// `m * v`.
pub fn mat_vec(m: &Mat3, v: Vec3) -> Vec3 {
    [
        m[0][0] * v[0] + m[0][1] * v[1] + m[0][2] * v[2],
        m[1][0] * v[0] + m[1][1] * v[1] + m[1][2] * v[2],
        m[2][0] * v[0] + m[2][1] * v[1] + m[2][2] * v[2],
    ]
}

/// `m^T * v`.
pub fn mat_t_vec(m: &Mat3, v: Vec3) -> Vec3 {
    [
        m[0][0] * v[0] + m[1][0] * v[1] + m[2][0] * v[2],
        m[0][1] * v[0] + m[1][1] * v[1] + m[2][1] * v[2],
        m[0][2] * v[0] + m[1][2] * v[1] + m[2][2] * v[2],
    ]
}

/// `a * b`.
pub fn mat_mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut out = [[0.0; 3]; 3];
    for (i, row) in out.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    out
}

/// `m^T`.
pub fn transpose(m: &Mat3) -> Mat3 {
    let mut out = [[0.0; 3]; 3];
    for (i, row) in m.iter().enumerate() {
        for (j, v) in row.iter().enumerate() {
            out[j][i] = *v;
        }
    }
    out
}

/// The determinant of `m`.
pub fn det3(m: &Mat3) -> f64 {
    m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
}

fn add(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

fn sub(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
