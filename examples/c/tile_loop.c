/*
 * The ADR-MVS kernel from C: one view, tile by tile, blended in row bands, as a firmware
 * loop would run it (docs/integration.md). Host example: the inputs come from files that
 * `cargo run -p adr-mvs-capi --example export_scene` writes; the library itself allocates
 * nothing (this program owns every buffer).
 *
 * The loop itself is view_loop.c, shared with the bare-metal caller (board/).
 *
 * Usage: tile_loop BLOB SCENE_DIR OUT_PFM [f32|f16]
 * The last argument is how the U-Net stores its volumes (default f32, the blob's own; f16
 * plans a smaller arena for the same tiles). Writes D_ref (full resolution, metres) as a PFM; exits 0 on success, 1 on any error,
 * printing the library's status text.
 */
#include "adr_mvs.h"
#include "view_loop.h"

#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* Tiles as `adr-mvs run --tile-core 48 --halo 24 --overlap 12 --source-extra 384 --features
 * per-tile` places them (the host's default core is 96, with features shared per image). */
#define CORE 48
#define HALO 24
#define OVERLAP 12
#define SOURCE_EXTRA 384
#define DEPTH_MARGIN 0.5f
#define VIEWS 3

static int fail(const char *what, AdrStatus status) {
    fprintf(stderr, "tile_loop: %s: %s (status %d)\n", what, adr_status_message((int32_t)status),
            (int)status);
    return 1;
}

/* Reads a whole file into 16-byte aligned memory; returns NULL on failure. */
static void *read_file(const char *path, size_t *len) {
    FILE *f = fopen(path, "rb");
    if (!f) {
        perror(path);
        return NULL;
    }
    if (fseek(f, 0, SEEK_END) != 0) {
        fclose(f);
        return NULL;
    }
    long n = ftell(f);
    rewind(f);
    if (n <= 0) {
        fprintf(stderr, "tile_loop: %s is empty\n", path);
        fclose(f);
        return NULL;
    }
    size_t rounded = ((size_t)n + 15) / 16 * 16;
    void *buf = aligned_alloc(16, rounded);
    if (buf && fread(buf, 1, (size_t)n, f) != (size_t)n) {
        free(buf);
        buf = NULL;
    }
    fclose(f);
    *len = (size_t)n;
    return buf;
}

static float *read_floats(const char *dir, const char *name, size_t want) {
    char path[4096];
    snprintf(path, sizeof path, "%s/%s", dir, name);
    size_t len = 0;
    float *v = read_file(path, &len);
    if (v && len != want * sizeof(float)) {
        fprintf(stderr, "tile_loop: %s has %zu bytes, want %zu\n", path, len, want * sizeof(float));
        free(v);
        return NULL;
    }
    return v;
}

static int write_pfm(const char *path, const float *map, uint32_t w, uint32_t h) {
    FILE *f = fopen(path, "wb");
    if (!f) {
        perror(path);
        return 0;
    }
    fprintf(f, "Pf\n%u %u\n-1\n", w, h);
    for (uint32_t y = h; y-- > 0;) { /* PFM: bottom row first, little-endian (scale < 0) */
        fwrite(map + (size_t)y * w, sizeof(float), w, f);
    }
    return fclose(f) == 0;
}

int main(int argc, char **argv) {
    uint32_t volumes = ADR_VOLUMES_F32;
    if (argc == 5 && strcmp(argv[4], "f16") == 0) {
        volumes = ADR_VOLUMES_F16;
    } else if (argc != 4 && !(argc == 5 && strcmp(argv[4], "f32") == 0)) {
        fprintf(stderr, "usage: tile_loop BLOB SCENE_DIR OUT_PFM [f32|f16]\n");
        return 2;
    }
    const char *dir = argv[2];

    /* Once per boot: the blob, checked (header, CRC-32, every tensor, bound to the network). */
    size_t blob_len = 0;
    uint8_t *blob = read_file(argv[1], &blob_len);
    if (!blob) {
        return 1;
    }
    AdrStatus s = adr_blob_validate(blob, blob_len);
    if (s != ADR_STATUS_OK) {
        return fail("blob", s);
    }
    AdrTileLimits limits = {.core = CORE,
                            .halo = HALO,
                            .source_extra = SOURCE_EXTRA,
                            .depth_margin = DEPTH_MARGIN,
                            .volumes = volumes};
    size_t arena_len = 0;
    s = adr_tile_arena_bytes(blob, blob_len, &limits, VIEWS, &arena_len);
    if (s != ADR_STATUS_OK) {
        return fail("arena size", s);
    }
    printf("tile_loop: %s volumes, arena %zu bytes\n", volumes == ADR_VOLUMES_F16 ? "f16" : "f32",
           arena_len);
    uint8_t *arena = aligned_alloc(16, (arena_len + 15) / 16 * 16);
    if (!arena) {
        return 1;
    }

    /* Once per frame: cameras, range, images and priors. */
    char path[4096];
    snprintf(path, sizeof path, "%s/scene.txt", dir);
    FILE *f = fopen(path, "r");
    if (!f) {
        perror(path);
        return 1;
    }
    unsigned views = 0, height = 0, width = 0;
    AdrScene scene;
    memset(&scene, 0, sizeof scene);
    AdrCamera cams[ADR_MAX_VIEWS];
    int ok = fscanf(f, "%u %u %u", &views, &height, &width) == 3 && views == VIEWS &&
             fscanf(f, "%f %f %f", &scene.d_min, &scene.d_max, &scene.interval) == 3;
    for (unsigned v = 0; ok && v < views; v++) {
        AdrCamera *c = &cams[v];
        ok = fscanf(f, "%f %f %f %f", &c->fx, &c->fy, &c->cx, &c->cy) == 4;
        for (int i = 0; ok && i < 9; i++) {
            ok = fscanf(f, "%lf", &c->rotation[i]) == 1;
        }
        for (int i = 0; ok && i < 3; i++) {
            ok = fscanf(f, "%lf", &c->translation[i]) == 1;
        }
    }
    fclose(f);
    if (!ok) {
        fprintf(stderr, "tile_loop: %s: cannot read sizes, range and %d cameras\n", path, VIEWS);
        return 1;
    }
    size_t plane = (size_t)height * width;
    float *images = read_floats(dir, "images.f32", views * 3 * plane);
    float *mono_depth = read_floats(dir, "mono_depth.f32", plane);
    float *mono_normal = read_floats(dir, "mono_normal.f32", 3 * plane);
    if (!images || !mono_depth || !mono_normal) {
        return 1;
    }
    scene.images = images;
    scene.views = views;
    scene.height = height;
    scene.width = width;
    scene.cameras = cams;
    scene.mono_depth = mono_depth;
    scene.mono_inverse = 1;
    scene.mono_normal = mono_normal;
    AdrImageStats stats[ADR_MAX_VIEWS];
    s = view_scene_stats(&scene, stats);
    if (s != ADR_STATUS_OK) {
        return fail("image statistics", s);
    }

    /* The grid and the loop's buffers, then every tile. */
    AdrTileGrid grid;
    s = adr_tile_grid(width, height, CORE, HALO, OVERLAP, &grid);
    if (s != ADR_STATUS_OK) {
        return fail("tile grid", s);
    }
    size_t side = CORE + 2 * OVERLAP;
    ViewBuffers buffers = {
        .arena = arena,
        .arena_len = arena_len,
        .band_len = adr_blend_elems(grid.grid_w, grid.band_rows),
    };
    buffers.band = malloc(buffers.band_len * sizeof(float));
    buffers.tile_out = malloc(11 * side * side * sizeof(float));
    buffers.rows_out = malloc((size_t)11 * grid.band_rows * grid.grid_w * sizeof(float));
    buffers.depth_ref = malloc(plane * sizeof(float));
    if (!buffers.band || !buffers.tile_out || !buffers.rows_out || !buffers.depth_ref) {
        return 1;
    }
    ViewFailure where;
    s = view_loop(blob, blob_len, &scene, &grid, &limits, &buffers, &where);
    if (s != ADR_STATUS_OK) {
        fprintf(stderr, "tile_loop: tile row %u, column %u\n", where.row, where.col);
        return fail(where.call, s);
    }
    float *depth_ref = buffers.depth_ref;
    if (!write_pfm(argv[3], depth_ref, width, height)) {
        return 1;
    }
    printf("tile_loop: %u tiles (%u x %u), arena %zu bytes, band %zu floats -> %s\n", grid.count,
           grid.cols, grid.rows, arena_len, buffers.band_len, argv[3]);
    return 0;
}
