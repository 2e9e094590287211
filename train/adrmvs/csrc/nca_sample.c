/* The NCA gather's trilinear sample, forward and backward, for the twin's CPU training.
 *
 * PyTorch's CPU grid_sample in 3-D takes most of a training step (adrmvs/csample.py says
 * why and by how much). An NCA layer's samples have structure that the general sampler
 * cannot use: the spatial position of a sample (neighbour k of an output pixel) is the same
 * for every channel and every depth candidate, only the depth coordinate changes. So the
 * bilinear cell of each spatial position is computed once (nca_cells) and every channel and
 * candidate reuses it.
 *
 * The depth cell of each (candidate, sample) is computed once as well (nca_depth_cells) and
 * shared by every channel.
 *
 * Semantics, those of grid_sample(mode="bilinear", padding_mode="zeros",
 * align_corners=True) in voxel coordinates: the volume is (C, D, H, W) row-major; sample j
 * has spatial position (px[j], py[j]) and, at candidate l, depth coordinate tau[l * m + j];
 * corners outside the volume contribute zero; a non-finite coordinate gives a zero sample
 * and zero gradients. Derivatives are those of the piecewise-trilinear function on the cell
 * floor() picks, as grid_sample's are.
 *
 * Work is split by the caller: forward over flattened (channel, candidate) planes
 * [u0, u1); backward over channels [c0, c1) and candidates [l0, l1). Backward only adds into
 * its outputs, so the caller zeroes them and gives each concurrent call its own gradient
 * buffers wherever two calls could touch the same element. */
#include <math.h>
#include <stdint.h>

/* One spatial position's bilinear cell: the flat indices (y * W + x) of its four corners,
 * -1 for a corner outside the plane, and their weights (0 outside); `inside` when all four
 * corners are in the plane, so the loops below can skip the per-corner tests. */
typedef struct {
    int32_t idx[4];
    float w[4];
    float fx, fy;
    int32_t inside;
} Cell;

/* One depth coordinate's cell: the lower tap t0 and the fraction ft. A coordinate that is
 * not finite gets t0 = -2, ft = 0: both taps outside, so it samples zero and adds zero
 * gradients. Taps far outside are clamped to -2 or d + 1 (both outside) so the cast is
 * defined. Computed once per (candidate, sample) and shared by every channel. */
typedef struct {
    int32_t t0;
    float ft;
} DepthCell;

/* sizeof(Cell) and sizeof(DepthCell) for the caller, which allocates both tables. */
int64_t nca_cell_bytes(void) { return (int64_t)sizeof(Cell); }
int64_t nca_depth_cell_bytes(void) { return (int64_t)sizeof(DepthCell); }

void nca_cells(const float *restrict px, const float *restrict py, Cell *restrict cells,
               int64_t h, int64_t w, int64_t m) {
    for (int64_t j = 0; j < m; j++) {
        Cell *c = &cells[j];
        if (!isfinite(px[j]) || !isfinite(py[j])) {
            for (int k = 0; k < 4; k++) {
                c->idx[k] = -1;
                c->w[k] = 0.0f;
            }
            c->fx = c->fy = 0.0f;
            c->inside = 0;
            continue;
        }
        float x0f = floorf(px[j]), y0f = floorf(py[j]);
        float fx = px[j] - x0f, fy = py[j] - y0f;
        /* Far outside: every corner is out; clamping first keeps the casts defined. */
        int64_t x0 = (int64_t)fmaxf(fminf(x0f, (float)w + 1.0f), -2.0f);
        int64_t y0 = (int64_t)fmaxf(fminf(y0f, (float)h + 1.0f), -2.0f);
        int64_t xs[4] = {x0, x0 + 1, x0, x0 + 1}, ys[4] = {y0, y0, y0 + 1, y0 + 1};
        float ws[4] = {(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy};
        c->fx = fx;
        c->fy = fy;
        c->inside = 1;
        for (int k = 0; k < 4; k++) {
            int inside = xs[k] >= 0 && xs[k] < w && ys[k] >= 0 && ys[k] < h;
            c->idx[k] = inside ? (int32_t)(ys[k] * w + xs[k]) : -1;
            c->w[k] = inside ? ws[k] : 0.0f;
            c->inside &= inside;
        }
    }
}

/* Depth cells of candidates [l0, l1) of tau (D, M) into dcells (D, M). */
void nca_depth_cells(const float *restrict tau, DepthCell *restrict dcells, int64_t l0,
                     int64_t l1, int64_t d, int64_t m) {
    for (int64_t i = l0 * m; i < l1 * m; i++) {
        float t = tau[i];
        if (!isfinite(t)) {
            dcells[i].t0 = -2;
            dcells[i].ft = 0.0f;
            continue;
        }
        float t0f = floorf(t);
        dcells[i].ft = t - t0f;
        dcells[i].t0 = (int32_t)fmaxf(fminf(t0f, (float)d + 1.0f), -2.0f);
    }
}

static inline float at(const float *plane, int32_t i) { return i >= 0 ? plane[i] : 0.0f; }

static inline float bilerp(const float *plane, const Cell *c) {
    if (c->inside)
        return c->w[0] * plane[c->idx[0]] + c->w[1] * plane[c->idx[1]] +
               c->w[2] * plane[c->idx[2]] + c->w[3] * plane[c->idx[3]];
    return c->w[0] * at(plane, c->idx[0]) + c->w[1] * at(plane, c->idx[1]) +
           c->w[2] * at(plane, c->idx[2]) + c->w[3] * at(plane, c->idx[3]);
}

/* out (C, D, M): planes u in [u0, u1) of the flattened (channel, candidate) index. */
void nca_sample_forward(const float *restrict vol, const Cell *restrict cells,
                        const DepthCell *restrict dcells, float *restrict out, int64_t u0,
                        int64_t u1, int64_t d, int64_t hw, int64_t m) {
    for (int64_t u = u0; u < u1; u++) {
        int64_t c = u / d, l = u % d;
        const float *vc = vol + c * d * hw;
        const DepthCell *dl = dcells + l * m;
        float *o = out + u * m;
        for (int64_t j = 0; j < m; j++) {
            int64_t t0 = dl[j].t0;
            float ft = dl[j].ft, s = 0.0f;
            if (t0 >= 0 && t0 < d) s += (1 - ft) * bilerp(vc + t0 * hw, &cells[j]);
            if (t0 + 1 >= 0 && t0 + 1 < d) s += ft * bilerp(vc + (t0 + 1) * hw, &cells[j]);
            o[j] = s;
        }
    }
}

/* One corner set of one depth tap: the four values into v and their gradient share a * w
 * added into the gradient plane q. */
static inline void tap_backward(const float *restrict p, float *restrict q, const Cell *ce,
                                float a, float v[4]) {
    if (ce->inside) {
        for (int k = 0; k < 4; k++) {
            v[k] = p[ce->idx[k]];
            q[ce->idx[k]] += a * ce->w[k];
        }
        return;
    }
    for (int k = 0; k < 4; k++)
        if (ce->idx[k] >= 0) {
            v[k] = p[ce->idx[k]];
            q[ce->idx[k]] += a * ce->w[k];
        }
}

/* Adds the gradients of channels [c0, c1) and candidates [l0, l1) into gvol (C, D, H, W),
 * gpx, gpy (M) and gtau (D, M). */
void nca_sample_backward(const float *restrict vol, const Cell *restrict cells,
                         const DepthCell *restrict dcells, const float *restrict gout,
                         float *restrict gvol, float *restrict gpx, float *restrict gpy,
                         float *restrict gtau, int64_t c0, int64_t c1, int64_t l0, int64_t l1,
                         int64_t d, int64_t hw, int64_t m) {
    for (int64_t c = c0; c < c1; c++) {
        const float *vc = vol + c * d * hw;
        float *gc = gvol + c * d * hw;
        for (int64_t l = l0; l < l1; l++) {
            const DepthCell *dl = dcells + l * m;
            const float *g = gout + (c * d + l) * m;
            float *gt = gtau + l * m;
            for (int64_t j = 0; j < m; j++) {
                float gj = g[j];
                int64_t t0 = dl[j].t0;
                if (gj == 0.0f || t0 < -1 || t0 >= d) continue;
                float ft = dl[j].ft;
                const Cell *ce = &cells[j];
                float v0[4] = {0, 0, 0, 0}, v1[4] = {0, 0, 0, 0};
                if (t0 >= 0) tap_backward(vc + t0 * hw, gc + t0 * hw, ce, gj * (1 - ft), v0);
                if (t0 + 1 < d)
                    tap_backward(vc + (t0 + 1) * hw, gc + (t0 + 1) * hw, ce, gj * ft, v1);
                float lo = 0.0f, hi = 0.0f, v[4];
                for (int k = 0; k < 4; k++) {
                    lo += ce->w[k] * v0[k];
                    hi += ce->w[k] * v1[k];
                    v[k] = (1 - ft) * v0[k] + ft * v1[k];
                }
                gt[j] += gj * (hi - lo);
                gpx[j] += gj * ((1 - ce->fy) * (v[1] - v[0]) + ce->fy * (v[3] - v[2]));
                gpy[j] += gj * ((1 - ce->fx) * (v[2] - v[0]) + ce->fx * (v[3] - v[1]));
            }
        }
    }
}
