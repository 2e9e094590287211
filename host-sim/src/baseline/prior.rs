//! The scaled mono prior (docs/architecture.md A5): the relative, inverse-depth-like mono
//! depth `r` (larger = nearer) mapped per image onto the predefined range,
//! `D = d_min + (d_max - d_min) (r_max - r) / (r_max - r_min)`.

/// Scales a relative prior to depth in `[d_min, d_max]`: the largest finite `r` (nearest) maps
/// to `d_min`, the smallest to `d_max`. Non-finite values become 0 (invalid); a constant prior
/// maps to the middle of the range.
pub fn scale_prior(prior: &[f32], d_min: f64, d_max: f64) -> Vec<f32> {
    let (lo, hi) = prior
        .iter()
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(f64::from(v)), hi.max(f64::from(v)))
        });
    let span = hi - lo;
    prior
        .iter()
        .map(|&r| {
            if !r.is_finite() {
                0.0
            } else if span > 0.0 {
                (d_min + (d_max - d_min) * (hi - f64::from(r)) / span) as f32
            } else {
                (0.5 * (d_min + d_max)) as f32
            }
        })
        .collect()
}
