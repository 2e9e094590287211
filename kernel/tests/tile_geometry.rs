//! Tiles: grid coverage, padded windows, typed errors, and source windows against a dense f64
//! brute-force projection oracle on aerial-like cameras.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use adr_mvs_kernel::error::{Error, TileError};
use adr_mvs_kernel::geometry::{Camera, DepthRange, Intrinsics};
use adr_mvs_kernel::net::tile::{
    source_window, Rect, TileGrid, TileSpec, WindowBudget, SOURCE_MARGIN_PX, WINDOW_ALIGN,
};
use common::Rng;

type M3 = [[f64; 3]; 3];

fn mul(a: &M3, b: &M3) -> M3 {
    let mut c = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            c[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    c
}

fn rot_x(a: f64) -> M3 {
    let (s, c) = a.sin_cos();
    [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]
}

fn rot_y(a: f64) -> M3 {
    let (s, c) = a.sin_cos();
    [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
}

/// Raw pinhole for the oracle: K, R (world->camera), centre C.
#[derive(Clone, Copy)]
struct Raw {
    f: f64,
    cx: f64,
    cy: f64,
    r: M3,
    c: [f64; 3],
}

impl Raw {
    fn camera(&self) -> Camera {
        let t = [0, 1, 2].map(|i| -(0..3).map(|k| self.r[i][k] * self.c[k]).sum::<f64>());
        let k =
            Intrinsics::new(self.f as f32, self.f as f32, self.cx as f32, self.cy as f32).unwrap();
        Camera::new(k, self.r, t).unwrap()
    }
    /// World point at camera depth z through pixel (u, v): C + R^T (z K^-1 [u v 1]).
    fn back(&self, u: f64, v: f64, z: f64) -> [f64; 3] {
        let ray = [(u - self.cx) / self.f * z, (v - self.cy) / self.f * z, z];
        [0, 1, 2].map(|i| self.c[i] + (0..3).map(|k| self.r[k][i] * ray[k]).sum::<f64>())
    }
    fn project(&self, w: [f64; 3]) -> Option<[f64; 2]> {
        let d = [w[0] - self.c[0], w[1] - self.c[1], w[2] - self.c[2]];
        let p = [0, 1, 2].map(|i| (0..3).map(|k| self.r[i][k] * d[k]).sum::<f64>());
        (p[2] > 1e-6).then(|| {
            [
                self.f * p[0] / p[2] + self.cx,
                self.f * p[1] / p[2] + self.cy,
            ]
        })
    }
}

/// Looking straight down (camera z = world -z), tilted by small angles, at `(x, y, alt)`.
fn aerial(w: usize, h: usize, pos: [f64; 3], tilt: [f64; 2]) -> Raw {
    let down = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]];
    Raw {
        f: 2750.0,
        cx: w as f64 / 2.0 - 0.5,
        cy: h as f64 / 2.0 + 3.25,
        r: mul(&mul(&rot_x(tilt[0]), &rot_y(tilt[1])), &down),
        c: pos,
    }
}

/// Dense brute force: bounding box of every full-res window pixel (all border pixels, an
/// interior lattice) at 41 depths, grown by the margin and clamped, as [x0, x1) x [y0, y1).
fn oracle(
    tile: &TileSpec,
    r: &Raw,
    s: &Raw,
    sw: usize,
    sh: usize,
    z: (f64, f64),
) -> Option<[i64; 4]> {
    let win = tile.full_res_window();
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    let (u1, v1) = (win.x0 + win.w - 1, win.y0 + win.h - 1);
    for v in win.y0..=v1 {
        for u in win.x0..=u1 {
            let border = u == win.x0 || u == u1 || v == win.y0 || v == v1;
            if !border && (u % 7 != 0 || v % 7 != 0) {
                continue;
            }
            for k in 0..=40 {
                let zz = z.0 + (z.1 - z.0) * k as f64 / 40.0;
                let p = s.project(r.back(u as f64, v as f64, zz)).expect("in front");
                for a in 0..2 {
                    lo[a] = lo[a].min(p[a]);
                    hi[a] = hi[a].max(p[a]);
                }
            }
        }
    }
    let m = SOURCE_MARGIN_PX;
    let x0 = (lo[0].floor() as i64 - m).clamp(0, sw as i64);
    let x1 = (hi[0].ceil() as i64 + m + 1).clamp(0, sw as i64);
    let y0 = (lo[1].floor() as i64 - m).clamp(0, sh as i64);
    let y1 = (hi[1].ceil() as i64 + m + 1).clamp(0, sh as i64);
    (x1 > x0 && y1 > y0).then_some([x0, x1, y0, y1])
}

const BIG: WindowBudget = WindowBudget {
    max_w: usize::MAX,
    max_h: usize::MAX,
};

#[test]
fn source_windows_contain_and_are_tight_on_aerial_cameras() {
    let (w, h) = (1024usize, 768usize);
    let grid = TileGrid::new(w, h, 96, 72, 8).unwrap();
    let mut rng = Rng::new(0x7113);
    let mut worst_slack = 0i64;
    let mut checked = 0;
    let mut unclamped = 0;
    for _ in 0..12 {
        let alt = 550.0;
        let r = aerial(
            w,
            h,
            [0.0, 0.0, alt],
            [rng.range(-0.08, 0.08) as f64, rng.range(-0.08, 0.08) as f64],
        );
        let base = rng.range(100.0, 200.0) as f64;
        let ang = rng.range(0.0, std::f32::consts::TAU) as f64;
        let s = aerial(
            w,
            h,
            [
                base * ang.cos(),
                base * ang.sin(),
                alt + rng.range(-20.0, 20.0) as f64,
            ],
            [rng.range(-0.08, 0.08) as f64, rng.range(-0.08, 0.08) as f64],
        );
        let z = (450.0f32, 650.0f32);
        // pad 0: the real source image (windows clamp at its edges); pad 4000: the same
        // camera on a canvas large enough that nothing clamps, so tightness is measured raw.
        for pad in [0usize, 4000] {
            let mut s = s;
            s.cx += pad as f64;
            s.cy += pad as f64;
            let (sw, sh) = (w + 2 * pad, h + 2 * pad);
            let (rc, sc) = (r.camera(), s.camera());
            for idx in [0, 5, grid.len() / 2, grid.len() - 1] {
                let tile = grid.tile(idx).unwrap();
                let got = source_window(
                    &tile,
                    &rc,
                    &sc,
                    sw,
                    sh,
                    DepthRange::new(z.0, z.1).unwrap(),
                    BIG,
                )
                .unwrap();
                let want = oracle(&tile, &r, &s, sw, sh, (f64::from(z.0), f64::from(z.1)));
                match (got, want) {
                    (None, None) => {}
                    (Some(g), Some([x0, x1, y0, y1])) => {
                        let g = [
                            g.x0 as i64,
                            (g.x0 + g.w) as i64,
                            g.y0 as i64,
                            (g.y0 + g.h) as i64,
                        ];
                        // Contains: the computed window is no smaller on any side.
                        assert!(
                            g[0] <= x0 && g[1] >= x1 && g[2] <= y0 && g[3] >= y1,
                            "{g:?} vs {:?}",
                            [x0, x1, y0, y1]
                        );
                        let slack = (x0 - g[0]).max(g[1] - x1).max(y0 - g[2]).max(g[3] - y1);
                        assert!(slack <= 2, "slack {slack}: {g:?} vs {:?}", [x0, x1, y0, y1]);
                        worst_slack = worst_slack.max(slack);
                        checked += 1;
                        if pad > 0 {
                            assert!(x0 > 0 && y0 > 0 && x1 < sw as i64 && y1 < sh as i64);
                            unclamped += 1;
                        }
                    }
                    (g, o) => panic!("tile {idx}: kernel {g:?}, oracle {o:?}"),
                }
            }
        }
    }
    assert!(checked > 10, "only {checked} windows hit the source image");
    assert_eq!(
        unclamped, 48,
        "every padded-canvas window must be unclamped"
    );
    println!("checked {checked} windows ({unclamped} unclamped), worst slack {worst_slack} px");
}

#[test]
fn grid_covers_every_pixel_exactly_once() {
    for &(w, h) in &[(16usize, 16usize), (48, 80), (1008, 560), (176, 32)] {
        for &(cw, ch) in &[(7usize, 5usize), (3, 13), (8, 8), (1, 1), (w / 2, h / 2)] {
            if cw > w / 2 || ch > h / 2 {
                continue;
            }
            for &halo in &[0usize, 3, 5, 40] {
                let grid = TileGrid::new(w, h, cw, ch, halo).unwrap();
                let (gw, gh) = grid.grid_size();
                let mut seen = vec![0u8; gw * gh];
                let mut n = 0;
                for t in grid.iter() {
                    n += 1;
                    let (c, win) = (t.core, t.window);
                    assert!(win.w % WINDOW_ALIGN == 0 && win.h % WINDOW_ALIGN == 0);
                    assert!(win.x0 + win.w <= gw && win.y0 + win.h <= gh);
                    // The window holds the core plus the (clamped) halo.
                    let hx0 = c.x0.saturating_sub(halo);
                    let hy0 = c.y0.saturating_sub(halo);
                    let hx1 = (c.x0 + c.w + halo).min(gw);
                    let hy1 = (c.y0 + c.h + halo).min(gh);
                    assert!(win.x0 <= hx0 && win.y0 <= hy0);
                    assert!(win.x0 + win.w >= hx1 && win.y0 + win.h >= hy1);
                    // No more than WINDOW_ALIGN - 1 extra pixels per axis.
                    assert!(win.w - (hx1 - hx0) < WINDOW_ALIGN);
                    assert!(win.h - (hy1 - hy0) < WINDOW_ALIGN);
                    assert_eq!(t.crop.x0 + win.x0, c.x0);
                    assert_eq!(t.crop.y0 + win.y0, c.y0);
                    assert_eq!((t.crop.w, t.crop.h), (c.w, c.h));
                    for y in c.y0..c.y0 + c.h {
                        for x in c.x0..c.x0 + c.w {
                            assert!(win.contains(x, y));
                            seen[y * gw + x] += 1;
                        }
                    }
                }
                assert_eq!(n, grid.len());
                assert!(
                    seen.iter().all(|&k| k == 1),
                    "{w}x{h} core {cw}x{ch} halo {halo}"
                );
            }
        }
    }
}

#[test]
fn window_intrinsics_keep_rays() {
    let grid = TileGrid::new(1024, 768, 100, 60, 6).unwrap();
    let k = Intrinsics::new(2750.0, 2751.0, 511.5, 387.0).unwrap();
    let t = grid.tile(13).unwrap();
    let kw = t.window_intrinsics(&k).unwrap();
    let fw = t.full_res_window();
    for (u, v) in [
        (0.0f32, 0.0f32),
        (17.0, 33.0),
        (fw.w as f32 - 1.0, fw.h as f32 - 1.0),
    ] {
        let a = kw.ray(u, v);
        let b = k.ray(u + fw.x0 as f32, v + fw.y0 as f32);
        for i in 0..3 {
            assert!((a[i] - b[i]).abs() < 1e-5);
        }
    }
}

#[test]
fn typed_errors() {
    let tile_err = |e: Error| match e {
        Error::Tile(t) => t,
        other => panic!("not a tile error: {other:?}"),
    };
    assert!(matches!(
        tile_err(TileGrid::new(0, 16, 1, 1, 0).unwrap_err()),
        TileError::ZeroSize { .. }
    ));
    assert!(matches!(
        tile_err(TileGrid::new(32, 32, 0, 4, 0).unwrap_err()),
        TileError::ZeroSize { .. }
    ));
    assert!(matches!(
        tile_err(TileGrid::new(40, 32, 4, 4, 0).unwrap_err()),
        TileError::ImageNotAligned {
            width: 40,
            height: 32,
            multiple: 16
        }
    ));
    assert!(matches!(
        tile_err(TileGrid::new(32, 32, 17, 4, 0).unwrap_err()),
        TileError::CoreExceedsImage {
            need_w: 17,
            have_w: 16,
            ..
        }
    ));
    let grid = TileGrid::new(32, 32, 5, 5, 2).unwrap();
    assert!(matches!(
        tile_err(grid.tile(grid.len()).unwrap_err()),
        TileError::IndexOutOfRange { count: 16, .. }
    ));
    let core = Rect {
        x0: 10,
        y0: 0,
        w: 7,
        h: 1,
    };
    assert!(matches!(
        tile_err(TileSpec::new(core, 16, 16, 0).unwrap_err()),
        TileError::CoreExceedsImage { .. }
    ));
    let core = Rect {
        x0: usize::MAX,
        y0: 0,
        w: 7,
        h: 1,
    };
    assert!(matches!(
        tile_err(TileSpec::new(core, 16, 16, 0).unwrap_err()),
        TileError::CoreExceedsImage { .. }
    ));

    let (w, h) = (1024usize, 768usize);
    let grid = TileGrid::new(w, h, 96, 72, 8).unwrap();
    let tile = grid.tile(grid.len() / 2).unwrap();
    let r = aerial(w, h, [0.0, 0.0, 550.0], [0.01, -0.02]);
    let depths = DepthRange::new(450.0, 650.0).unwrap();
    // A source camera on the ground looking up: candidates straddle its image plane.
    let mut up = aerial(w, h, [30.0, 0.0, 0.0], [0.0, 0.0]);
    up.r = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    assert_eq!(
        source_window(&tile, &r.camera(), &up.camera(), w, h, depths, BIG).unwrap_err(),
        Error::Tile(TileError::BehindSource)
    );
    let s = aerial(w, h, [60.0, 20.0, 550.0], [0.0, 0.01]);
    let ok = source_window(&tile, &r.camera(), &s.camera(), w, h, depths, BIG)
        .unwrap()
        .unwrap();
    let small = WindowBudget {
        max_w: ok.w - 1,
        max_h: ok.h,
    };
    assert_eq!(
        source_window(&tile, &r.camera(), &s.camera(), w, h, depths, small).unwrap_err(),
        Error::Tile(TileError::FootprintTooLarge {
            need_w: ok.w,
            need_h: ok.h,
            max_w: ok.w - 1,
            max_h: ok.h
        })
    );
    let exact = WindowBudget {
        max_w: ok.w,
        max_h: ok.h,
    };
    assert_eq!(
        source_window(&tile, &r.camera(), &s.camera(), w, h, depths, exact).unwrap(),
        Some(ok)
    );
    assert!(matches!(
        tile_err(source_window(&tile, &r.camera(), &s.camera(), 0, h, depths, BIG).unwrap_err()),
        TileError::ZeroSize { .. }
    ));
    // A source far away sees nothing of the tile: no window, not an error.
    let far = aerial(w, h, [5000.0, 0.0, 550.0], [0.0, 0.0]);
    assert_eq!(
        source_window(&tile, &r.camera(), &far.camera(), w, h, depths, BIG).unwrap(),
        None
    );
}
