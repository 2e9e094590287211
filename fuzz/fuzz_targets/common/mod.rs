//! A tiny tiled scene (64 x 32, 2 or 3 views; host-sim's `SceneData`, so `scene()` gives the
//! kernel's `Scene`) whose numbers come from the fuzzer: cameras,
//! depth range, interval, mono range, tile core, halo, overlap and limits. Images and priors
//! are plain values of the right lengths, so the numbers reach the validators and the
//! footprint geometry.

use adr_mvs_host_sim::tiling::SceneData;
use adr_mvs_kernel::geometry::{Camera, DepthRange, Intrinsics};
use adr_mvs_kernel::net::fpn::ImageStats;
use adr_mvs_kernel::net::stages::{MonoKind, MonoRange};
use adr_mvs_kernel::net::tile::{Rect, TileSpec};
use adr_mvs_kernel::net::tiled::TileLimits;

pub const W: usize = 64;
pub const H: usize = 32;

/// Reads the fuzzer's bytes as numbers (zeros once they run out).
pub struct Numbers<'d>(pub &'d [u8]);

impl Numbers<'_> {
    pub fn byte(&mut self) -> u8 {
        let (b, rest) = self.0.split_first().map_or((0, &[][..]), |(b, r)| (*b, r));
        self.0 = rest;
        b
    }

    pub fn f32(&mut self) -> f32 {
        f32::from_le_bytes([self.byte(), self.byte(), self.byte(), self.byte()])
    }
}

/// A rotation from three angles (radians), `Rz Ry Rx`.
fn rotation(a: f64, b: f64, c: f64) -> [[f64; 3]; 3] {
    let (sa, ca) = a.sin_cos();
    let (sb, cb) = b.sin_cos();
    let (sc, cc) = c.sin_cos();
    [
        [ca * cb, ca * sb * sc - sa * cc, ca * sb * cc + sa * sc],
        [sa * cb, sa * sb * sc + ca * cc, sa * sb * cc - ca * sc],
        [-sb, cb * sc, cb * cc],
    ]
}

/// The scene, or `None` where the numbers are refused before a scene exists (cameras and
/// ranges have their own validated constructors).
pub fn scene(n: &mut Numbers<'_>) -> Option<SceneData> {
    let views = 2 + usize::from(n.byte() % 2);
    let plane = W * H;
    let images: Vec<f32> = (0..views * 3 * plane)
        .map(|i| ((i * 37) % 101) as f32 / 100.0)
        .collect();
    let stats = images
        .chunks_exact(3 * plane)
        .map(|im| ImageStats::of(im, H, W).ok())
        .collect::<Option<Vec<_>>>()?;
    let mut cameras = Vec::with_capacity(views);
    for _ in 0..views {
        let k = Intrinsics::new(n.f32(), n.f32(), n.f32(), n.f32()).ok()?;
        let r = rotation(f64::from(n.f32()), f64::from(n.f32()), f64::from(n.f32()));
        let t = [f64::from(n.f32()), f64::from(n.f32()), f64::from(n.f32())];
        cameras.push(Camera::new(k, r, t).ok()?);
    }
    let range = DepthRange::new(n.f32(), n.f32()).ok()?;
    Some(SceneData {
        images,
        views,
        height: H,
        width: W,
        cameras,
        range,
        interval: n.f32(),
        mono_depth: (0..plane).map(|i| (i % 17) as f32).collect(),
        mono_range: MonoRange {
            r_min: n.f32(),
            r_max: n.f32(),
            kind: MonoKind::Inverse,
        },
        mono_normal: (0..3 * plane)
            .map(|i| if i >= 2 * plane { -1.0 } else { 0.0 })
            .collect(),
        normals_normalised: 0,
        stats,
    })
}

/// A tile of the 32 x 16 half-resolution grid and limits for it, from the fuzzer's bytes.
pub fn tile(n: &mut Numbers<'_>) -> Option<(TileSpec, TileLimits)> {
    let (gw, gh) = (W / 2, H / 2);
    let x0 = usize::from(n.byte()) % gw;
    let y0 = usize::from(n.byte()) % gh;
    let w = 1 + usize::from(n.byte()) % (gw - x0);
    let h = 1 + usize::from(n.byte()) % (gh - y0);
    let halo = usize::from(n.byte() % 8);
    let overlap = usize::from(n.byte() % 8);
    let tile = TileSpec::with_overlap(Rect { x0, y0, w, h }, gw, gh, halo, overlap).ok()?;
    let core = usize::from(n.byte() % 32).max(1);
    let extra = usize::from(n.byte()) * 4;
    let limits = TileLimits::square(core, halo, extra, n.f32());
    Some((tile, limits))
}
