/*
 * The C caller on the board: examples/c/view_loop.c on QEMU mps2-an500 (Cortex-M7), linked
 * with the bare-metal libadr_mvs.a. The blob and the view's inputs are in flash (inputs.S),
 * the arena is the PSRAM, the band and outputs are statics in SRAM. D_ref goes back to the
 * host through semihosting (OUT_PATH), where scripts/c-example.sh compares it with
 * `adr-mvs run` on the same view.
 */
#include "adr_mvs.h"
#include "board.h"
#include "view_loop.h"
#include "scene.h"

#include <stdint.h>

/* A small tile configuration: its plan (about 3 MB) fits the 16 MiB PSRAM. */
#define CORE 16
#define HALO 8
#define OVERLAP 4
#define SOURCE_EXTRA 64
#define GRID_W (SCENE_WIDTH / 2)
#define BAND_ROWS (CORE + 2 * OVERLAP)
#define PLANE (SCENE_HEIGHT * SCENE_WIDTH)

extern const uint8_t board_blob[], board_blob_end[];
extern const float board_images[], board_mono_depth[], board_mono_normal[];
extern uint8_t __psram_start[], __psram_end[];

static float band[12 * GRID_W * BAND_ROWS];
static float tile_out[11 * (CORE + 2 * OVERLAP) * (CORE + 2 * OVERLAP)];
static float rows_out[11 * BAND_ROWS * GRID_W];
static float depth_ref[PLANE];

static int fail(const char *what, AdrStatus s) {
    board_print("board: ");
    board_print(what);
    board_print(": ");
    board_print(adr_status_message((int32_t)s));
    board_print("\n");
    return 1;
}

int main(void) {
    size_t blob_len = (size_t)(board_blob_end - board_blob);
    AdrStatus s = adr_blob_validate(board_blob, blob_len);
    if (s != ADR_STATUS_OK) {
        return fail("blob", s);
    }
    AdrTileLimits limits = {.core = CORE,
                            .halo = HALO,
                            .source_extra = SOURCE_EXTRA,
                            .depth_margin = 0.5f,
                            .volumes = ADR_VOLUMES_F32};
    size_t arena_len = 0;
    s = adr_tile_arena_bytes(board_blob, blob_len, &limits, SCENE_VIEWS, &arena_len);
    if (s != ADR_STATUS_OK) {
        return fail("arena size", s);
    }
    size_t psram = (size_t)(__psram_end - __psram_start);
    if (arena_len > psram) {
        board_print("board: the arena does not fit the PSRAM\n");
        return 1;
    }
    AdrScene scene = {
        .images = board_images,
        .views = SCENE_VIEWS,
        .height = SCENE_HEIGHT,
        .width = SCENE_WIDTH,
        .cameras = SCENE_CAMERAS,
        .d_min = SCENE_D_MIN,
        .d_max = SCENE_D_MAX,
        .interval = SCENE_INTERVAL,
        .mono_depth = board_mono_depth,
        .mono_inverse = 1,
        .mono_normal = board_mono_normal,
    };
    AdrImageStats stats[SCENE_VIEWS];
    s = view_scene_stats(&scene, stats);
    if (s != ADR_STATUS_OK) {
        return fail("image statistics", s);
    }
    AdrTileGrid grid;
    s = adr_tile_grid(SCENE_WIDTH, SCENE_HEIGHT, CORE, HALO, OVERLAP, &grid);
    if (s != ADR_STATUS_OK) {
        return fail("tile grid", s);
    }
    if (grid.band_rows > BAND_ROWS ||
        adr_blend_elems(grid.grid_w, grid.band_rows) > sizeof band / sizeof band[0]) {
        board_print("board: the static band is too small for the grid\n");
        return 1;
    }
    ViewBuffers buffers = {
        .arena = __psram_start,
        .arena_len = psram,
        .band = band,
        .band_len = sizeof band / sizeof band[0],
        .tile_out = tile_out,
        .rows_out = rows_out,
        .depth_ref = depth_ref,
    };
    ViewFailure where;
    s = view_loop(board_blob, blob_len, &scene, &grid, &limits, &buffers, &where);
    if (s != ADR_STATUS_OK) {
        return fail(where.call, s);
    }
    if (!board_write_file(OUT_PATH, depth_ref, sizeof depth_ref)) {
        board_print("board: cannot write " OUT_PATH " through semihosting\n");
        return 1;
    }
    board_print("board: ");
    board_print_u32(grid.count);
    board_print(" tiles, arena plan ");
    board_print_u32((uint32_t)arena_len);
    board_print(" bytes in PSRAM; D_ref written to " OUT_PATH "\n");
    return 0;
}
