//! The C API called as C calls it (raw pointers, status codes): a small synthetic scene run
//! tile by tile and blended in row bands through `adr_run_tile` / `adr_blend_*` gives the
//! bits of host-sim's tiled run; every status has its text; bad pointers, blobs, cameras,
//! arenas and tiles give their codes.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use adr_mvs::*;
use adr_mvs_host_sim::dataset::Dataset;
use adr_mvs_host_sim::synth::{write_dataset, SynthConfig};
use adr_mvs_host_sim::tiling::{run_scene, Features, ModelBlob, SceneData, TileConfig, Volumes};
use adr_mvs_kernel::blob::ModelConfig;
use adr_mvs_kernel::net::tiled::{tile_plan, tile_plan_on_features, TileLimits};
use std::ffi::CStr;
use std::path::PathBuf;
use std::ptr;

/// The committed edge blob, 16-aligned, and its length.
struct TestBlob {
    words: Vec<u128>,
    len: usize,
}

impl TestBlob {
    fn committed() -> TestBlob {
        let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../models/edge.f32.blob");
        let bytes = std::fs::read(path).unwrap();
        let mut blob = TestBlob {
            words: vec![0u128; bytes.len().div_ceil(16)],
            len: bytes.len(),
        };
        blob.bytes_mut()[..bytes.len()].copy_from_slice(&bytes);
        blob
    }

    fn bytes_mut(&mut self) -> &mut [u8] {
        let len = self.words.len() * 16;
        // SAFETY: the u128s are `len` initialised bytes, exclusively borrowed; u8 has no
        // alignment requirement.
        unsafe { std::slice::from_raw_parts_mut(self.words.as_mut_ptr().cast::<u8>(), len) }
    }

    fn ptr(&self) -> (*const u8, usize) {
        (self.words.as_ptr().cast::<u8>(), self.len)
    }
}

const LIMITS: AdrTileLimits = AdrTileLimits {
    core: 24,
    halo: 8,
    source_extra: 64,
    depth_margin: 0.5,
    volumes: ADR_VOLUMES_F32,
};

struct TestScene {
    data: SceneData,
    cameras: Vec<AdrCamera>,
    stats: Vec<AdrImageStats>,
}

impl TestScene {
    fn new(dir: &std::path::Path) -> TestScene {
        let cfg = SynthConfig {
            scenes: 1,
            width: 96,
            height: 64,
            ..SynthConfig::test_preset()
        };
        write_dataset(&cfg, dir, |_| {}).unwrap();
        let ds = Dataset::open(dir, 3).unwrap();
        let data = SceneData::from_sample(&ds.samples[1]).unwrap();
        let cameras = data
            .cameras
            .iter()
            .map(|c| {
                let k = c.intrinsics();
                let r = c.rotation();
                AdrCamera {
                    fx: k.fx(),
                    fy: k.fy(),
                    cx: k.cx(),
                    cy: k.cy(),
                    rotation: [
                        r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1],
                        r[2][2],
                    ],
                    translation: *c.translation(),
                }
            })
            .collect();
        let plane = data.width * data.height;
        let stats = (0..data.views)
            .map(|v| {
                let mut s = AdrImageStats::default();
                let image = &data.images[v * 3 * plane..(v + 1) * 3 * plane];
                // SAFETY: `image` holds 3 h w floats; `s` is one writable stats value.
                let status = unsafe {
                    adr_image_stats(
                        image.as_ptr(),
                        data.height as u32,
                        data.width as u32,
                        &mut s,
                    )
                };
                assert_eq!(status, AdrStatus::Ok);
                assert_eq!(s.mean, data.stats[v].mean);
                assert_eq!(s.std, data.stats[v].std);
                s
            })
            .collect();
        TestScene {
            data,
            cameras,
            stats,
        }
    }

    fn adr(&self) -> AdrScene {
        AdrScene {
            images: self.data.images.as_ptr(),
            views: self.data.views as u32,
            height: self.data.height as u32,
            width: self.data.width as u32,
            cameras: self.cameras.as_ptr(),
            d_min: self.data.range.d_min(),
            d_max: self.data.range.d_max(),
            interval: self.data.interval,
            mono_depth: self.data.mono_depth.as_ptr(),
            mono_min: self.data.mono_range.r_min,
            mono_max: self.data.mono_range.r_max,
            mono_inverse: 1,
            mono_normal: self.data.mono_normal.as_ptr(),
            stats: self.stats.as_ptr(),
        }
    }
}

/// Owned output buffers for `n` half-resolution pixels.
struct Buffers(Vec<f32>, usize);

impl Buffers {
    fn new(n: usize) -> Buffers {
        Buffers(vec![f32::NAN; 11 * n], n)
    }

    fn adr(&mut self) -> AdrOutputs {
        let n = self.1;
        let p = self.0.as_mut_ptr();
        // SAFETY: pointer arithmetic only; every offset stays inside the 11 n floats.
        unsafe {
            AdrOutputs {
                depth_ref: p,
                confidence: p.add(4 * n),
                depth: [p.add(5 * n), p.add(6 * n), p.add(7 * n)],
                range: [p.add(8 * n), p.add(9 * n), p.add(10 * n)],
            }
        }
    }
}

#[test]
fn a_tile_loop_through_the_c_api_gives_host_sims_bits() {
    tile_loop_gives_host_sims_bits(Features::PerTile, Volumes::F32);
}

#[test]
fn a_tile_loop_on_a_feature_store_through_the_c_api_gives_host_sims_bits() {
    tile_loop_gives_host_sims_bits(Features::Shared, Volumes::F32);
}

#[test]
fn a_tile_loop_with_f16_volumes_through_the_c_api_gives_host_sims_bits() {
    tile_loop_gives_host_sims_bits(Features::PerTile, Volumes::F16);
    tile_loop_gives_host_sims_bits(Features::Shared, Volumes::F16);
}

/// The C API's row-by-row tile loop (per-tile FPN, or a store filled once and tiles on it)
/// blended in a C-API band, against host-sim's run of the same scene with `features` and
/// U-Net `volumes`.
fn tile_loop_gives_host_sims_bits(features: Features, volumes: Volumes) {
    let shared = features == Features::Shared;
    let adr_limits = AdrTileLimits {
        volumes: match volumes {
            Volumes::F32 => ADR_VOLUMES_F32,
            Volumes::F16 => ADR_VOLUMES_F16,
        },
        ..LIMITS
    };
    let config = ModelConfig::EDGE.with_volumes(volumes.format());
    let dir = std::env::temp_dir().join(format!(
        "adr-capi-{}-{shared}-{}",
        std::process::id(),
        adr_limits.volumes
    ));
    let scene = TestScene::new(&dir);
    let blob = TestBlob::committed();
    let (bp, bl) = blob.ptr();
    // SAFETY: every call below gets pointers to live, correctly sized buffers of this test.
    unsafe {
        assert_eq!(adr_blob_validate(bp, bl), AdrStatus::Ok);
        let mut arena_len = 0usize;
        let limits = TileLimits::square(24, 8, 64, 0.5);
        if shared {
            assert_eq!(
                adr_tile_arena_bytes_on_features(bp, bl, &adr_limits, 3, &mut arena_len),
                AdrStatus::Ok
            );
            let want = tile_plan_on_features(&config, &limits, 3).bytes();
            assert_eq!(arena_len, want);
        } else {
            assert_eq!(
                adr_tile_arena_bytes(bp, bl, &adr_limits, 3, &mut arena_len),
                AdrStatus::Ok
            );
            assert_eq!(arena_len, tile_plan(&config, &limits, 3).bytes());
        }
        // Garbage in the arena and the band: the library must not depend on their content.
        let mut arena = vec![0xA5u8; arena_len];
        let (w, h) = (scene.data.width as u32, scene.data.height as u32);
        let adr_scene = scene.adr();
        // The store, filled once in the tile arena (shared features only).
        let mut store_len = 0usize;
        let mut store = Vec::new();
        if shared {
            assert_eq!(
                adr_feature_store_len(bp, bl, 3, h, w, &mut store_len),
                AdrStatus::Ok
            );
            assert_eq!(store_len, 3 * 8 * (w as usize / 2) * (h as usize / 2));
            store = vec![f32::NAN; store_len];
            let s = adr_fill_feature_store(
                bp,
                bl,
                &adr_scene,
                arena.as_mut_ptr(),
                arena_len,
                store.as_mut_ptr(),
                store_len,
            );
            assert_eq!(s, AdrStatus::Ok);
            assert!(store.iter().all(|v| v.is_finite()));
            // A store one float short is refused.
            let s = adr_fill_feature_store(
                bp,
                bl,
                &adr_scene,
                arena.as_mut_ptr(),
                arena_len,
                store.as_mut_ptr(),
                store_len - 1,
            );
            assert_ne!(s, AdrStatus::Ok);
        }
        let mut grid = AdrTileGrid::default();
        assert_eq!(adr_tile_grid(w, h, 24, 8, 4, &mut grid), AdrStatus::Ok);
        let band_len = adr_blend_elems(grid.grid_w, grid.band_rows);
        let mut band = vec![f32::NAN; band_len];
        let mut blend = AdrBlend::default();
        assert_eq!(
            adr_blend_init(band.as_mut_ptr(), band_len, &grid, &mut blend),
            AdrStatus::Ok
        );
        let side = (24 + 2 * 4) as usize;
        let mut tile_out = Buffers::new(side * side);
        let mut rows_out = Buffers::new(grid.band_rows as usize * grid.grid_w as usize);
        let mut depth_ref = vec![f32::NAN; (w * h) as usize];
        for r in 0..grid.rows {
            for c in 0..grid.cols {
                let mut tile = AdrTile::default();
                assert_eq!(
                    adr_tile_at(&grid, r * grid.cols + c, &mut tile),
                    AdrStatus::Ok
                );
                let out = tile_out.adr();
                let s = if shared {
                    adr_run_tile_on_features(
                        bp,
                        bl,
                        &adr_scene,
                        store.as_ptr(),
                        store_len,
                        &grid,
                        &tile,
                        &adr_limits,
                        arena.as_mut_ptr(),
                        arena_len,
                        &out,
                    )
                } else {
                    adr_run_tile(
                        bp,
                        bl,
                        &adr_scene,
                        &grid,
                        &tile,
                        &adr_limits,
                        arena.as_mut_ptr(),
                        arena_len,
                        &out,
                    )
                };
                assert_eq!(s, AdrStatus::Ok, "tile {c} of row {r}");
                assert_eq!(
                    adr_blend_add(band.as_mut_ptr(), band_len, &blend, &grid, &tile, &out),
                    AdrStatus::Ok
                );
            }
            let top = blend.top as usize;
            let until = adr_tile_rows_final_after(&grid, r);
            let out = rows_out.adr();
            assert_eq!(
                adr_blend_take_rows(band.as_mut_ptr(), band_len, &mut blend, until, &out),
                AdrStatus::Ok
            );
            let n = 4 * (until as usize - top) * grid.grid_w as usize;
            let start = 2 * top * w as usize;
            depth_ref[start..start + n].copy_from_slice(&rows_out.0[..n]);
        }
        assert_eq!(blend.top, grid.grid_h);

        // host-sim's tiled run of the same scene, configuration and blob.
        let model = ModelBlob::read(
            &PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../models/edge.f32.blob"),
        )
        .unwrap();
        let config = TileConfig {
            core: 24,
            halo: 8,
            overlap: 4,
            source_extra: 64,
            depth_margin: 0.5,
            features,
            volumes,
            ..TileConfig::default()
        };
        let host = run_scene(
            &model.weights().unwrap(),
            &scene.data.scene(),
            &config,
            2,
            &|_, _| {},
        )
        .unwrap();
        assert_eq!(host.report.tiles_split, 0);
        assert_eq!(depth_ref.len(), host.depth_ref.len());
        let same = depth_ref
            .iter()
            .zip(&host.depth_ref)
            .all(|(a, b)| a.to_bits() == b.to_bits());
        assert!(same, "the C API's blended D_ref differs from host-sim's");
        assert!(depth_ref.iter().all(|v| v.is_finite()));
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn every_status_has_text_and_unknown_codes_say_so() {
    for s in AdrStatus::ALL {
        // SAFETY: adr_status_message returns a static NUL-terminated string.
        let text = unsafe { CStr::from_ptr(adr_status_message(s as i32)) };
        assert!(!text.to_bytes().is_empty(), "{s:?}");
    }
    // SAFETY: as above.
    let unknown = unsafe { CStr::from_ptr(adr_status_message(-7)) };
    assert_eq!(unknown.to_str().unwrap(), "unknown status");
    let codes: std::collections::BTreeSet<i32> = AdrStatus::ALL.iter().map(|s| *s as i32).collect();
    assert_eq!(codes.len(), AdrStatus::ALL.len(), "codes are distinct");
}

#[test]
fn bad_pointers_blobs_cameras_arenas_and_tiles_give_their_codes() {
    let blob = TestBlob::committed();
    let (bp, bl) = blob.ptr();
    // SAFETY: in every call below the pointers are null, deliberately misaligned (refused
    // before any read), or point at live buffers of the sizes given.
    unsafe {
        assert_eq!(adr_blob_validate(ptr::null(), 100), AdrStatus::NullPointer);
        assert_eq!(adr_blob_validate(bp, 0), AdrStatus::BlobTruncated);
        assert_eq!(adr_blob_validate(bp, bl - 1), AdrStatus::BlobTruncated);
        assert_eq!(
            adr_blob_validate(bp.add(1), bl - 1),
            AdrStatus::BlobMisaligned
        );
        let mut corrupt = TestBlob::committed();
        corrupt.bytes_mut()[bl / 2] ^= 0x5A;
        assert_eq!(
            adr_blob_validate(corrupt.ptr().0, bl),
            AdrStatus::BlobChecksum
        );
        let zeros = vec![0u128; 64];
        assert_eq!(
            adr_blob_validate(zeros.as_ptr().cast(), 1024),
            AdrStatus::BlobBadMagic
        );

        let mut n = 0usize;
        assert_eq!(
            adr_tile_arena_bytes(bp, bl, &LIMITS, 1, &mut n),
            AdrStatus::BadArgument
        );
        assert_eq!(
            adr_tile_arena_bytes(bp, bl, ptr::null(), 3, &mut n),
            AdrStatus::NullPointer
        );
        let odd = AdrTileLimits {
            depth_margin: f32::NAN,
            ..LIMITS
        };
        assert_eq!(
            adr_tile_arena_bytes(bp, bl, &odd, 3, &mut n),
            AdrStatus::InvalidParameter
        );
        // Volume formats: f16 plans a smaller arena; an unknown format is refused by both
        // planners (and by `adr_run_tile`, below).
        let (mut n32, mut n16) = (0usize, 0usize);
        let f16 = AdrTileLimits {
            volumes: ADR_VOLUMES_F16,
            ..LIMITS
        };
        assert_eq!(
            adr_tile_arena_bytes(bp, bl, &LIMITS, 3, &mut n32),
            AdrStatus::Ok
        );
        assert_eq!(
            adr_tile_arena_bytes(bp, bl, &f16, 3, &mut n16),
            AdrStatus::Ok
        );
        assert!(n16 < n32, "f16 arena {n16} B, f32 {n32} B");
        let unknown = AdrTileLimits {
            volumes: 2,
            ..LIMITS
        };
        assert_eq!(
            adr_tile_arena_bytes(bp, bl, &unknown, 3, &mut n),
            AdrStatus::BadArgument
        );
        assert_eq!(
            adr_tile_arena_bytes_on_features(bp, bl, &unknown, 3, &mut n),
            AdrStatus::BadArgument
        );
        let misaligned = (&mut n as *mut usize).cast::<u8>().add(1).cast::<usize>();
        assert_eq!(
            adr_tile_arena_bytes(bp, bl, &LIMITS, 3, misaligned),
            AdrStatus::Misaligned
        );

        let mut grid = AdrTileGrid::default();
        assert_eq!(adr_tile_grid(90, 64, 24, 8, 4, &mut grid), AdrStatus::Tile);
        assert_eq!(adr_tile_grid(96, 64, 24, 8, 9, &mut grid), AdrStatus::Tile);
        assert_eq!(adr_tile_grid(96, 64, 24, 8, 4, &mut grid), AdrStatus::Ok);
        let mut tile = AdrTile::default();
        assert_eq!(adr_tile_at(&grid, grid.count, &mut tile), AdrStatus::Tile);
        assert_eq!(adr_tile_rows_final_after(ptr::null(), 0), 0);

        // A scene with a NaN camera, and an arena half the plan (this tile's windows are
        // below the planned maxima, so one byte short of the plan would still fit).
        let dir = std::env::temp_dir().join(format!("adr-capi-bad-{}", std::process::id()));
        let mut scene = TestScene::new(&dir);
        let mut arena_len = 0usize;
        adr_tile_arena_bytes(bp, bl, &LIMITS, 3, &mut arena_len);
        let mut arena = vec![0u8; arena_len];
        assert_eq!(adr_tile_at(&grid, 0, &mut tile), AdrStatus::Ok);
        let mut out = Buffers::new((tile.output.w * tile.output.h) as usize);
        let o = out.adr();
        let run = |scene: &AdrScene, arena: &mut [u8], len: usize| {
            adr_run_tile(
                bp,
                bl,
                scene,
                &grid,
                &tile,
                &LIMITS,
                arena.as_mut_ptr(),
                len,
                &o,
            )
        };
        assert_eq!(run(&scene.adr(), &mut arena, arena_len), AdrStatus::Ok);
        assert_eq!(
            run(&scene.adr(), &mut arena, arena_len / 2),
            AdrStatus::ArenaTooSmall
        );
        let mut wrong_tile = tile;
        wrong_tile.output.w += 1;
        assert_eq!(
            adr_run_tile(
                bp,
                bl,
                &scene.adr(),
                &grid,
                &wrong_tile,
                &LIMITS,
                arena.as_mut_ptr(),
                arena_len,
                &o
            ),
            AdrStatus::BadArgument
        );
        assert_eq!(
            adr_run_tile(
                bp,
                bl,
                &scene.adr(),
                &grid,
                &tile,
                &unknown,
                arena.as_mut_ptr(),
                arena_len,
                &o
            ),
            AdrStatus::BadArgument
        );
        let mut one_view = scene.adr();
        one_view.views = 1;
        assert_eq!(
            run(&one_view, &mut arena, arena_len),
            AdrStatus::BadArgument
        );
        let mut no_images = scene.adr();
        no_images.images = ptr::null();
        assert_eq!(
            run(&no_images, &mut arena, arena_len),
            AdrStatus::NullPointer
        );
        let mut inverted = scene.adr();
        inverted.d_min = inverted.d_max + 1.0;
        assert_eq!(run(&inverted, &mut arena, arena_len), AdrStatus::DepthRange);
        scene.cameras[1].fx = f32::NAN;
        assert_eq!(run(&scene.adr(), &mut arena, arena_len), AdrStatus::Camera);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
