//! Scenes look like the paper's data: nadir-ish cameras at ~550 m, ~10 cm GSD, 60-80 % overlap,
//! relief and buildings, a predefined range that real depths can leave.
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::needless_range_loop
)]

use adr_mvs_host_sim::synth::{predefined_range, synthesize_scene, SynthConfig};

fn config() -> SynthConfig {
    SynthConfig {
        scenes: 4,
        width: 192,
        height: 96,
        gsd: 0.4,
        ..SynthConfig::test_preset()
    }
}

#[test]
fn cameras_are_nadir_with_the_planned_gsd_and_overlap() {
    let cfg = config();
    let mut outside_range = 0usize;
    for i in 0..cfg.scenes {
        let s = synthesize_scene(&cfg, i).unwrap();
        assert!((0.6..=0.8).contains(&s.overlap), "overlap {}", s.overlap);
        for v in &s.views {
            let c = &v.camera;
            assert!((c.f - 550.0 / 0.4).abs() < 1e-9);
            // Optical axis within 2 * sqrt(2) degrees of straight down (roll, pitch <= 2 deg).
            let tilt = (-c.r[2][2]).clamp(-1.0, 1.0).acos().to_degrees();
            assert!(tilt < 2.9, "tilt {tilt} deg");
            let centre = c.center();
            assert!((530.0..=570.0).contains(&centre[2]), "height {}", centre[2]);
            // Every pixel hits the scene; GSD at the median depth is the configured one.
            assert!(v.depth.data.iter().all(|&d| d > 0.0));
            let mut d: Vec<f32> = v.depth.data.clone();
            d.sort_by(f32::total_cmp);
            let median = f64::from(d[d.len() / 2]);
            let gsd = median / c.f;
            assert!((gsd - 0.4).abs() < 0.04, "gsd {gsd}");
            // Relief and objects: the view spans several metres of depth.
            assert!(f64::from(d[d.len() - 1] - d[0]) > 5.0);
            let (lo, hi) = predefined_range(&v.depth).unwrap();
            assert_eq!((lo, hi), (v.whu.d_min, v.whu.d_max));
            outside_range += v
                .depth
                .data
                .iter()
                .filter(|&&x| f64::from(x) < lo || f64::from(x) > hi)
                .count();
        }
        // Overlap measured through the cameras: ground points of view k seen by view k+1.
        for k in 0..s.views.len() - 1 {
            let (a, b) = (&s.views[k], &s.views[k + 1]);
            let (w, h) = (cfg.width, cfg.height);
            let (mut seen, mut total) = (0usize, 0usize);
            for v in (0..h).step_by(4) {
                for u in (0..w).step_by(4) {
                    let x = a.camera.backproject(
                        u as f64,
                        v as f64,
                        f64::from(a.depth.data[v * w + u]),
                    );
                    let (pu, pv, _) = b.camera.project(x).unwrap();
                    total += 1;
                    if pu >= -0.5 && pv >= -0.5 && pu <= w as f64 - 0.5 && pv <= h as f64 - 0.5 {
                        seen += 1;
                    }
                }
            }
            let frac = seen as f64 / total as f64;
            assert!(
                (0.5..=0.9).contains(&frac),
                "scene {i} views {k},{}: overlap {frac:.2}",
                k + 1
            );
        }
    }
    // The 1 %/99 % range with a small margin lets some real depths fall outside it.
    assert!(
        outside_range > 0,
        "no depth ever falls outside the predefined range"
    );
}
