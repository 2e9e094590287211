//! `report.html` (`adr-mvs run --report`, `adr-mvs demo`): its parts on known values, and a
//! whole page from a tiny run, rendered in headless Chromium where it is installed (CI
//! installs Debian's `chromium`; elsewhere that half says it was skipped).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod support;

use adr_mvs_host_sim::cli::run::{run, RunArgs, TileArgs};
use adr_mvs_host_sim::dataset::load_image;
use adr_mvs_host_sim::report::{cdf_svg, cumulative_shares, escape, CDF_STEPS};
use adr_mvs_host_sim::synth::{write_dataset, SynthConfig};
use adr_mvs_host_sim::tiling::{Features, Volumes};
use std::collections::HashSet;
use std::process::Command;
use support::TempDir;

#[test]
fn shares_escape_and_the_plot_on_known_values() {
    // Errors 0.0, 0.5, 1.0, 3.0 m: a quarter at 0, half by 0.5 m, three quarters from 1 m on.
    let s = cumulative_shares(&[1.0, 0.0, 3.0, 0.5]);
    assert_eq!(s.len(), CDF_STEPS + 1);
    assert_eq!(s[0], 0.25);
    assert_eq!(s[CDF_STEPS / 4], 0.5);
    assert_eq!(s[CDF_STEPS / 2 - 1], 0.5);
    assert_eq!(s[CDF_STEPS / 2], 0.75);
    assert_eq!(s[CDF_STEPS], 0.75);
    assert!(s.windows(2).all(|w| w[0] <= w[1]));
    assert!(cumulative_shares(&[]).iter().all(|&v| v == 0.0));

    assert_eq!(escape("a<b & \"c\">"), "a&lt;b &amp; &quot;c&quot;&gt;");
    let svg = cdf_svg(&[("net <1>".into(), s.clone()), ("prior".into(), s.clone())]);
    assert!(
        svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"),
        "{svg}"
    );
    // Per method its line and its legend swatch, in the method's colour; the name escaped.
    for colour in ["#440154", "#21918C"] {
        let drawn = format!("stroke=\"{colour}\" stroke-width=\"3\"");
        assert_eq!(svg.matches(&drawn).count(), 2, "{colour}: {svg}");
    }
    assert!(svg.contains("net &lt;1&gt;"), "{svg}");
    assert!(svg.contains("|depth error| (m)") && svg.contains("pixels at or below (%)"));
    // Drawing is deterministic: the same curves give the same bytes.
    let again = cdf_svg(&[("net <1>".into(), s.clone()), ("prior".into(), s.clone())]);
    assert_eq!(svg, again);
}

/// A headless Chromium on this machine, if there is one.
fn chromium() -> Option<&'static str> {
    ["chromium", "chromium-browser", "google-chrome"]
        .into_iter()
        .find(|b| {
            Command::new(b)
                .arg("--version")
                .output()
                .is_ok_and(|o| o.status.success())
        })
}

#[test]
fn a_run_with_report_writes_a_page_that_renders() {
    let dir = TempDir::new("report");
    let (data, out) = (dir.0.join("data"), dir.0.join("out"));
    let cfg = SynthConfig {
        scenes: 1,
        width: 96,
        height: 64,
        ..SynthConfig::test_preset()
    };
    write_dataset(&cfg, &data, |_| {}).unwrap();
    let args = RunArgs {
        data: data.clone(),
        out: out.clone(),
        weights: None,
        views: 3,
        tiles: TileArgs {
            tile_core: 24,
            halo: 8,
            overlap: None,
            source_extra: 64,
            depth_margin: 0.5,
            features: Features::Shared,
            volumes: Volumes::F32,
        },
        whole_image: false,
        threads: Some(2),
        no_pictures: false,
        fail_fast: false,
        ply: false,
        json: None,
        profile: true,
        report: true,
    };
    run(&args).unwrap();
    let page = out.join("report.html");
    let html = std::fs::read_to_string(&page).unwrap();
    // Settings, the profile, a metrics row per view and the mean, the plot, every panel.
    for want in [
        "<h2>Settings</h2>",
        "core 24, halo 8",
        "Per block",
        "U-Net",
        "<th>mean</th>",
        "<polyline",
    ] {
        assert!(html.contains(want), "no {want:?} in the page");
    }
    for view in 0..3 {
        let name = format!("scene000/{view}/000000");
        assert!(html.contains(&format!("<tr><th>{name}</th>")), "{name}");
        let src = format!("Pictures/{name}_panel.png");
        assert!(html.contains(&format!("src=\"{src}\"")), "{src}");
        assert!(out.join(&src).is_file(), "{src}");
    }
    // No scripts, nothing from the network (the one URL is the SVG namespace's name).
    assert!(!html.contains("<script"));
    assert_eq!(
        html.matches("http").count(),
        html.matches("xmlns=\"http://www.w3.org/2000/svg\"").count()
    );

    let Some(browser) = chromium() else {
        println!(
            "skipped: no headless Chromium here (Debian: apt-get install chromium); the page \
             was checked as text only"
        );
        return;
    };
    let shot = dir.0.join("report.png");
    let status = Command::new(browser)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--hide-scrollbars",
            "--window-size=1200,1600",
        ])
        .arg(format!("--screenshot={}", shot.display()))
        .arg(format!("file://{}", page.display()))
        .output()
        .unwrap();
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    let img = load_image(&shot).unwrap();
    assert_eq!((img.width, img.height), (1200, 1600));
    // Not blank: text, tables, the plot's lines and the panels' colours.
    let colours: HashSet<[u8; 3]> = img
        .data
        .chunks_exact(3)
        .map(|p| [p[0], p[1], p[2]])
        .collect();
    let inked = img
        .data
        .chunks_exact(3)
        .filter(|p| p.iter().any(|&c| c < 200))
        .count();
    assert!(colours.len() > 200, "{} colours", colours.len());
    assert!(inked * 50 > img.width * img.height, "{inked} dark pixels");
}
