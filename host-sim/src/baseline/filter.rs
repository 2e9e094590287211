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

/// Fills every pixel with `valid[i] == false` by pull-push interpolation: a pyramid of
/// weighted 2x2 averages of the valid pixels (pull), then, from coarse to fine, each pixel
/// blends its own value with the bilinearly upsampled coarser level by its missing weight
/// (push). Holes get a smooth interpolation of the valid pixels around them; valid pixels are
/// kept. If nothing is valid, everything becomes `fallback`.
pub fn fill_pull_push(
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
    if !valid.iter().any(|&v| v) {
        return vec![fallback; n];
    }
    // Level 0: the valid values with weight 1.
    let mut levels: Vec<(usize, usize, Vec<f64>, Vec<f64>)> = Vec::new();
    let values: Vec<f64> = depth
        .iter()
        .zip(valid)
        .map(|(&d, &ok)| if ok { f64::from(d) } else { 0.0 })
        .collect();
    let weights: Vec<f64> = valid.iter().map(|&ok| f64::from(u8::from(ok))).collect();
    levels.push((width, height, values, weights));
    // Pull.
    while let Some((w, h, v, wt)) = levels.last() {
        if *w == 1 && *h == 1 {
            break;
        }
        let (cw, ch) = (w.div_ceil(2), h.div_ceil(2));
        let mut cv = vec![0.0f64; cw * ch];
        let mut cwt = vec![0.0f64; cw * ch];
        for y in 0..*h {
            for x in 0..*w {
                let (i, c) = (y * w + x, (y / 2) * cw + x / 2);
                cv[c] += v[i] * wt[i];
                cwt[c] += wt[i];
            }
        }
        for (value, weight) in cv.iter_mut().zip(cwt.iter_mut()) {
            if *weight > 0.0 {
                *value /= *weight;
            }
            *weight = weight.min(1.0);
        }
        levels.push((cw, ch, cv, cwt));
    }
    // Push: blend each level with the upsampled coarser one.
    for l in (0..levels.len() - 1).rev() {
        let (upper, lower) = levels.split_at_mut(l + 1);
        let (w, h, v, wt) = &mut upper[l];
        let (cw, ch, cv, _) = &lower[0];
        for y in 0..*h {
            let sy = ((y as f64 + 0.5) * 0.5 - 0.5).clamp(0.0, (*ch - 1) as f64);
            let (y0, fy) = (sy as usize, sy - sy.floor());
            let y1 = (y0 + 1).min(ch - 1);
            for x in 0..*w {
                let i = y * *w + x;
                if wt[i] >= 1.0 {
                    continue;
                }
                let sx = ((x as f64 + 0.5) * 0.5 - 0.5).clamp(0.0, (*cw - 1) as f64);
                let (x0, fx) = (sx as usize, sx - sx.floor());
                let x1 = (x0 + 1).min(cw - 1);
                let top = cv[y0 * cw + x0] * (1.0 - fx) + cv[y0 * cw + x1] * fx;
                let bottom = cv[y1 * cw + x0] * (1.0 - fx) + cv[y1 * cw + x1] * fx;
                let coarse = top * (1.0 - fy) + bottom * fy;
                v[i] = wt[i] * v[i] + (1.0 - wt[i]) * coarse;
                wt[i] = 1.0;
            }
        }
    }
    levels[0]
        .2
        .iter()
        .zip(depth.iter().zip(valid))
        .map(|(&f, (&d, &ok))| if ok { d } else { f as f32 })
        .collect()
}
