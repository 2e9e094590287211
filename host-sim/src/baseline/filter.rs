//! Small image filters for post-processing depth: median and hole filling.

/// Median over a `(2 radius + 1)^2` window (clipped at the borders) of the finite values;
/// pixels whose window holds no finite value keep their own value.
pub fn median(data: &[f32], width: usize, height: usize, radius: usize) -> Vec<f32> {
    let mut out = data.to_vec();
    if radius == 0 || data.len() != width * height {
        return out;
    }
    let mut window = Vec::with_capacity((2 * radius + 1) * (2 * radius + 1));
    for y in 0..height {
        let (y0, y1) = (y.saturating_sub(radius), (y + radius).min(height - 1));
        for x in 0..width {
            let (x0, x1) = (x.saturating_sub(radius), (x + radius).min(width - 1));
            window.clear();
            for row in data[y0 * width..=y1 * width + x1].chunks(width) {
                window.extend(row[x0..=x1].iter().copied().filter(|v| v.is_finite()));
            }
            if window.is_empty() {
                continue;
            }
            let mid = window.len() / 2;
            let (_, m, _) = window.select_nth_unstable_by(mid, f32::total_cmp);
            out[y * width + x] = *m;
        }
    }
    out
}

/// Fills every pixel with `valid[i] == false` from the nearest valid pixels left and right in
/// its row, taking the larger depth of the two (the background: holes in nadir views are
/// mostly occlusions next to raised objects). Rows with no valid pixel are then filled the
/// same way along columns; if nothing is valid, everything becomes `fallback`.
pub fn fill_holes(
    depth: &[f32],
    valid: &[bool],
    width: usize,
    height: usize,
    fallback: f32,
) -> Vec<f32> {
    let n = width * height;
    if depth.len() != n || valid.len() != n || n == 0 {
        return depth.to_vec();
    }
    let mut out = depth.to_vec();
    let mut done = valid.to_vec();
    let mut row_done = vec![false; height];
    for ((line, line_done), row_ok) in out
        .chunks_exact_mut(width)
        .zip(done.chunks_exact_mut(width))
        .zip(row_done.iter_mut())
    {
        *row_ok = fill_line(line, line_done);
    }
    if row_done.iter().all(|d| !d) {
        return vec![fallback; n];
    }
    // Rows without any valid pixel: fill each column from the nearest filled rows.
    if row_done.iter().any(|d| !d) {
        let mut col = vec![0.0f32; height];
        let mut col_done = vec![false; height];
        for x in 0..width {
            for y in 0..height {
                col[y] = out[y * width + x];
                col_done[y] = row_done[y];
            }
            fill_line(&mut col, &mut col_done);
            for y in 0..height {
                out[y * width + x] = col[y];
            }
        }
    }
    out
}

/// Fills the invalid entries of one line; returns whether the line had a valid entry.
fn fill_line(line: &mut [f32], done: &mut [bool]) -> bool {
    let len = line.len();
    let mut left: Option<f32> = None;
    let mut left_of = vec![None; len];
    for i in 0..len {
        if done[i] {
            left = Some(line[i]);
        }
        left_of[i] = left;
    }
    let mut right: Option<f32> = None;
    let mut any = false;
    for i in (0..len).rev() {
        if done[i] {
            right = Some(line[i]);
            any = true;
            continue;
        }
        let v = match (left_of[i], right) {
            (Some(a), Some(b)) => Some(a.max(b)),
            (a, b) => a.or(b),
        };
        if let Some(v) = v {
            line[i] = v;
            done[i] = true;
        }
    }
    any
}
