//! `report.html`: one page a person can read at a glance after `adr-mvs run --report` or
//! `adr-mvs demo`: the run's settings and timings, the metrics of the network with any
//! baselines beside it, the cumulative error distribution of each method, and every view's
//! panel picture.
//!
//! Self-contained: plain HTML with inline CSS, the plot as inline SVG, the panels as PNG files
//! beside it (`Pictures/...`, relative links); no scripts, no network access. Everything but
//! the timing rows is a function of the outputs, so a rerun differs only there.

use crate::camera::read_whu_camera;
use crate::cli::eval::{
    find_prediction, gt_views, load_prediction, prediction_at_gt_size, EvalReport,
};
use crate::dataset::{load_depth_png, write_bytes, WhuLayout};
use crate::error::Result;
use crate::metrics::{in_mask, ScoreRange};
use plotters::prelude::*;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// One method's results: its prediction folder (`<root>/Depths/...`) and its scores.
#[derive(Debug, Clone)]
pub struct Method {
    /// Its name in the tables and the plot (`network`, `scaled mono prior`, ...).
    pub name: String,
    /// The folder holding its `Depths/`.
    pub root: PathBuf,
    /// `adr-mvs eval`'s report of it.
    pub eval: EvalReport,
}

/// What the report says about the run.
#[derive(Debug, Clone, Default)]
pub struct RunSummary {
    /// The page's title.
    pub title: String,
    /// Settings as (name, value) rows: weights, dtypes, tiles, arena, threads, ...
    pub settings: Vec<(String, String)>,
    /// Timing rows (the only part that changes between reruns).
    pub timings: Vec<(String, String)>,
    /// The per-block profile table, preformatted, where the run had one.
    pub profile: Option<String>,
    /// Panels to show: (view label, path relative to the report).
    pub panels: Vec<(String, PathBuf)>,
}

/// Thresholds of the cumulative error plot, metres: 0 to this in [`CDF_STEPS`] steps.
pub const CDF_MAX_M: f64 = 2.0;
/// Steps of the plot.
pub const CDF_STEPS: usize = 100;

/// Every masked pixel's |prediction - GT| of `method` over the GT views of `gt_root` it has
/// a prediction for, metres (unsorted; non-finite errors are left out).
///
/// # Errors
/// A GT or prediction file that fails to load.
pub fn pixel_errors(method_root: &Path, gt_root: &Path) -> Result<Vec<f32>> {
    let layout = WhuLayout::new(gt_root);
    let mut errors = Vec::new();
    for v in gt_views(gt_root)? {
        let Some(pred_path) = find_prediction(method_root, &v.set, v.view, &v.name) else {
            continue;
        };
        let cam = read_whu_camera(&layout.cam(&v.set, v.view, &v.name))?;
        let gt = load_depth_png(&layout.depth(&v.set, v.view, &v.name))?;
        let pred = load_prediction(&pred_path)?;
        let pred = prediction_at_gt_size(&pred, gt.width, gt.height, &pred_path)?;
        let range = ScoreRange {
            d_min: cam.d_min,
            d_max: cam.d_max,
            interval: cam.interval,
        };
        for (&p, &g) in pred.iter().zip(&gt.data) {
            let e = (p - g).abs();
            if in_mask(g, &range) && e.is_finite() {
                errors.push(e);
            }
        }
    }
    Ok(errors)
}

/// The share of `errors` at or below each of [`CDF_STEPS`] + 1 thresholds from 0 to
/// [`CDF_MAX_M`] (all 0 for no errors).
pub fn cumulative_shares(errors: &[f32]) -> Vec<f64> {
    let mut sorted: Vec<f32> = errors.to_vec();
    sorted.sort_by(f32::total_cmp);
    (0..=CDF_STEPS)
        .map(|i| {
            let t = CDF_MAX_M * i as f64 / CDF_STEPS as f64;
            let below = sorted.partition_point(|&e| f64::from(e) <= t);
            if sorted.is_empty() {
                0.0
            } else {
                below as f64 / sorted.len() as f64
            }
        })
        .collect()
}

/// `s` with `&`, `<`, `>` and `"` escaped for HTML text and attributes.
pub fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            _ => out.push(c),
        }
    }
    out
}

/// Line colours of the plot, one per method (viridis samples, readable in grey).
const LINE_COLOURS: [RGBColor; 4] = [
    RGBColor(0x44, 0x01, 0x54),
    RGBColor(0x21, 0x91, 0x8c),
    RGBColor(0xe0, 0xc0, 0x10),
    RGBColor(0x3b, 0x52, 0x8b),
];

/// The cumulative error plot as an SVG element, drawn with plotters: x the error (0 to
/// [`CDF_MAX_M`] m), y the share of pixels at or below it (%), one line per method, a legend.
/// An empty string if plotters reports an error (the page then has no plot, and says so).
pub fn cdf_svg(curves: &[(String, Vec<f64>)]) -> String {
    let mut svg = String::new();
    if draw_cdf(&mut svg, curves).is_err() {
        return String::new();
    }
    svg
}

fn draw_cdf(
    svg: &mut String,
    curves: &[(String, Vec<f64>)],
) -> std::result::Result<(), Box<dyn std::error::Error>> {
    let root = SVGBackend::with_string(svg, (640, 360)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .margin(14)
        .x_label_area_size(40)
        .y_label_area_size(56)
        .build_cartesian_2d(0.0..CDF_MAX_M, 0.0..100.0)?;
    chart
        .configure_mesh()
        .x_desc("|depth error| (m)")
        .y_desc("pixels at or below (%)")
        .x_labels(9)
        .y_labels(6)
        .max_light_lines(1)
        .y_label_formatter(&|v| format!("{v:.0}"))
        .x_label_formatter(&|v| format!("{v:.2}"))
        .label_style(("sans-serif", 13))
        .draw()?;
    for (i, (name, shares)) in curves.iter().enumerate() {
        let colour = LINE_COLOURS[i % LINE_COLOURS.len()];
        let steps = shares.len().max(2) - 1;
        let points = shares
            .iter()
            .enumerate()
            .map(|(k, &s)| (CDF_MAX_M * k as f64 / steps as f64, 100.0 * s));
        chart
            .draw_series(LineSeries::new(points, colour.stroke_width(3)))?
            .label(name.as_str())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], colour.stroke_width(3))
            });
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .draw()?;
    root.present()?;
    Ok(())
}

fn pct(v: f64) -> String {
    if v.is_finite() {
        format!("{:.2}", 100.0 * v)
    } else {
        "-".into()
    }
}

fn metres(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.4}")
    } else {
        "-".into()
    }
}

fn table(rows: &[(String, String)]) -> String {
    let mut t = String::from("<table class=\"kv\">");
    for (k, v) in rows {
        let _ = write!(t, "<tr><th>{}</th><td>{}</td></tr>", escape(k), escape(v));
    }
    t.push_str("</table>");
    t
}

/// The page for `summary` and `methods` (the network first); `gt_root` is the dataset the
/// methods were scored on.
///
/// # Errors
/// A GT or prediction file that fails to load for the plot.
pub fn report_html(summary: &RunSummary, methods: &[Method], gt_root: &Path) -> Result<String> {
    let mut html = String::new();
    let title = escape(&summary.title);
    let _ = write!(
        html,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{title}</title>\
         <style>body{{font-family:sans-serif;margin:24px;color:#222;max-width:1600px}}\
         table{{border-collapse:collapse;margin:8px 0 20px}}\
         th,td{{border:1px solid #ccc;padding:4px 10px;text-align:right}}\
         th{{background:#f3f3f3;text-align:left}}.kv td{{text-align:left}}img{{max-width:100%;border:1px solid #ccc}}\
         pre{{background:#f6f6f6;padding:10px;overflow-x:auto}}</style></head><body>\
         <h1>{title}</h1>"
    );
    html.push_str("<h2>Settings</h2>");
    html.push_str(&table(&summary.settings));
    if !summary.timings.is_empty() {
        html.push_str("<h2>Time</h2>");
        html.push_str(&table(&summary.timings));
    }
    if let Some(p) = &summary.profile {
        let _ = write!(html, "<h3>Per block</h3><pre>{}</pre>", escape(p));
    }
    html.push_str("<h2>Metrics against ground truth</h2><table><tr><th>view</th>");
    for m in methods {
        let _ = write!(
            html,
            "<th>{0}: MAE (m)</th><th>{0}: &lt; 0.6 m (%)</th><th>{0}: &lt; 3 intervals (%)</th>",
            escape(&m.name)
        );
    }
    html.push_str("</tr>");
    if let Some(first) = methods.first() {
        for row in &first.eval.rows {
            let _ = write!(html, "<tr><th>{}</th>", escape(&row.name));
            for m in methods {
                match m.eval.rows.iter().find(|r| r.name == row.name) {
                    Some(r) => {
                        let _ = write!(
                            html,
                            "<td>{}</td><td>{}</td><td>{}</td>",
                            metres(r.metrics.mae_m),
                            pct(r.metrics.within_0_6m),
                            pct(r.metrics.within_3_interval)
                        );
                    }
                    None => html.push_str("<td>-</td><td>-</td><td>-</td>"),
                }
            }
            html.push_str("</tr>");
        }
        html.push_str("<tr><th>mean</th>");
        for m in methods {
            let _ = write!(
                html,
                "<td>{}</td><td>{}</td><td>{}</td>",
                metres(m.eval.mean.mae_m),
                pct(m.eval.mean.within_0_6m),
                pct(m.eval.mean.within_3_interval)
            );
        }
        html.push_str("</tr>");
    }
    html.push_str("</table>");
    let mut curves = Vec::with_capacity(methods.len());
    for m in methods {
        curves.push((
            m.name.clone(),
            cumulative_shares(&pixel_errors(&m.root, gt_root)?),
        ));
    }
    html.push_str(
        "<h2>Error distribution</h2><p>Share of the scored pixels (inside the depth range) whose \
         |depth error| is at or below each value.</p>",
    );
    match cdf_svg(&curves) {
        svg if svg.is_empty() => html.push_str("<p>(The plot could not be drawn.)</p>"),
        svg => html.push_str(&svg),
    }
    if !summary.panels.is_empty() {
        html.push_str(
            "<h2>Views</h2><p>Per view: image | ground truth | scaled mono prior | network, then \
             error | confidence | mono normals; colour bar in metres below.</p>",
        );
        for (label, path) in &summary.panels {
            let src = path.to_string_lossy().replace('\\', "/");
            let _ = write!(
                html,
                "<h3>{}</h3><img src=\"{}\" alt=\"panel of {}\">",
                escape(label),
                escape(&src),
                escape(label)
            );
        }
    }
    html.push_str("</body></html>\n");
    // One line per section for a reader of the source (user text is escaped, so these tags
    // occur only where this function wrote them).
    Ok(html
        .replace("<h2>", "\n<h2>")
        .replace("<h3>", "\n<h3>")
        .replace("</table>", "</table>\n"))
}

/// Writes [`report_html`] to `<out>/report.html` and returns its path.
///
/// # Errors
/// As [`report_html`]; the write.
pub fn write_report(
    out: &Path,
    summary: &RunSummary,
    methods: &[Method],
    gt_root: &Path,
) -> Result<PathBuf> {
    let path = out.join("report.html");
    write_bytes(&path, report_html(summary, methods, gt_root)?.as_bytes())?;
    Ok(path)
}
