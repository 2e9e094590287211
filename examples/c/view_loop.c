/* The tile loop of view_loop.h. */
#include "view_loop.h"

#include <string.h>

/* The output slices of `n` half-resolution pixels laid out in `mem` (11 n floats). */
static AdrOutputs outputs_in(float *mem, size_t n) {
    AdrOutputs o;
    o.depth_ref = mem;
    o.confidence = mem + 4 * n;
    for (int k = 0; k < 3; k++) {
        o.depth[k] = mem + (5 + k) * n;
        o.range[k] = mem + (8 + k) * n;
    }
    return o;
}

static AdrStatus failed(ViewFailure *f, const char *call, uint32_t row, uint32_t col,
                        AdrStatus s) {
    f->call = call;
    f->row = row;
    f->col = col;
    return s;
}

AdrStatus view_scene_stats(AdrScene *scene, AdrImageStats *stats) {
    size_t plane = (size_t)scene->height * scene->width;
    for (uint32_t v = 0; v < scene->views; v++) {
        AdrStatus s = adr_image_stats(scene->images + (size_t)v * 3 * plane, scene->height,
                                      scene->width, &stats[v]);
        if (s != ADR_STATUS_OK) {
            return s;
        }
    }
    const float *mono = scene->mono_depth;
    float lo = mono[0], hi = mono[0];
    for (size_t i = 1; i < plane; i++) {
        lo = mono[i] < lo ? mono[i] : lo;
        hi = mono[i] > hi ? mono[i] : hi;
    }
    scene->mono_min = lo;
    scene->mono_max = hi;
    scene->stats = stats;
    return ADR_STATUS_OK;
}

AdrStatus view_loop(const uint8_t *blob, size_t blob_len, const AdrScene *scene,
                    const AdrTileGrid *grid, const AdrTileLimits *limits,
                    const ViewBuffers *b, ViewFailure *failure) {
    AdrBlend blend;
    AdrStatus s = adr_blend_init(b->band, b->band_len, grid, &blend);
    if (s != ADR_STATUS_OK) {
        return failed(failure, "adr_blend_init", 0, 0, s);
    }
    size_t side = grid->core + 2 * (size_t)grid->overlap;
    AdrOutputs tile_out = outputs_in(b->tile_out, side * side);
    AdrOutputs rows_out = outputs_in(b->rows_out, (size_t)grid->band_rows * grid->grid_w);
    for (uint32_t r = 0; r < grid->rows; r++) {
        for (uint32_t c = 0; c < grid->cols; c++) {
            AdrTile tile;
            s = adr_tile_at(grid, r * grid->cols + c, &tile);
            if (s != ADR_STATUS_OK) {
                return failed(failure, "adr_tile_at", r, c, s);
            }
            /* The tile's output rectangle is at most side x side: the slices fit. */
            s = adr_run_tile(blob, blob_len, scene, grid, &tile, limits, b->arena, b->arena_len,
                             &tile_out);
            if (s != ADR_STATUS_OK) {
                return failed(failure, "adr_run_tile", r, c, s);
            }
            s = adr_blend_add(b->band, b->band_len, &blend, grid, &tile, &tile_out);
            if (s != ADR_STATUS_OK) {
                return failed(failure, "adr_blend_add", r, c, s);
            }
        }
        uint32_t top = blend.top;
        uint32_t until = adr_tile_rows_final_after(grid, r);
        s = adr_blend_take_rows(b->band, b->band_len, &blend, until, &rows_out);
        if (s != ADR_STATUS_OK) {
            return failed(failure, "adr_blend_take_rows", r, 0, s);
        }
        /* Half-res rows top..until are full-res rows 2 top..2 until of D_ref. */
        memcpy(b->depth_ref + (size_t)2 * top * scene->width, rows_out.depth_ref,
               (size_t)4 * (until - top) * grid->grid_w * sizeof(float));
    }
    return ADR_STATUS_OK;
}
