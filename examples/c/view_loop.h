/*
 * One view through the C API, tile by tile, blended in row bands: the loop a firmware runs
 * (docs/integration.md), shared by the host example (tile_loop.c) and the bare-metal one
 * (board/board_main.c). The caller owns every buffer; nothing here allocates or does I/O.
 */
#ifndef VIEW_LOOP_H
#define VIEW_LOOP_H

#include "adr_mvs.h"

#include <stddef.h>
#include <stdint.h>

/* Caller memory for one view. */
typedef struct {
    uint8_t *arena; /* at least adr_tile_arena_bytes(..) bytes, 16-aligned */
    size_t arena_len;
    float *band; /* at least adr_blend_elems(grid_w, band_rows) floats */
    size_t band_len;
    float *tile_out; /* 11 x (core + 2 overlap)^2 floats */
    float *rows_out; /* 11 x band_rows x grid_w floats */
    float *depth_ref; /* width x height floats: the view's D_ref, row-major, top row first */
} ViewBuffers;

/* Where a failure happened: the call that failed and the tile (row, column). */
typedef struct {
    const char *call;
    uint32_t row, col;
} ViewFailure;

/* The per-frame statistics of `scene` (its images, sizes and mono depth set): each image's
 * normalisation statistics into `stats` (`scene->views` entries, then `scene->stats` points
 * there) and the mono map's range. */
AdrStatus view_scene_stats(AdrScene *scene, AdrImageStats *stats);

/* Runs every tile of `grid` over `scene` into buffers->depth_ref. On failure returns the
 * status and fills `failure`. */
AdrStatus view_loop(const uint8_t *blob, size_t blob_len, const AdrScene *scene,
                    const AdrTileGrid *grid, const AdrTileLimits *limits,
                    const ViewBuffers *buffers, ViewFailure *failure);

#endif
