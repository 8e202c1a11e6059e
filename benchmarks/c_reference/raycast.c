/*
 * Single-threaded C reference of gridmap's scan insertion, for benchmarks/bench_kernel.py.
 *
 * The same algorithm as gridmap_cli/core/raycast.py, operation for operation:
 * classify beams (NaN / -inf / <= 0 / < range_min dropped; >= range_max no return, cleared
 * to min(clear, range_max) when clear > 0), hits first (one per cell per scan, uint16 scan-id
 * marks), then an exact Amanatides-Woo walk per beam comparing |bx - x0|*|dy| with
 * |by - y0|*|dx| (corner ties: same signs diagonal, mixed signs positive axis first),
 * clipped to the grid plus a two-cell margin, misses on unmarked cells, float32 log-odds
 * (NaN = unknown) clamped after each update. The walk steps its storage index and its
 * boundary distances incrementally, as the numba kernel does.
 *
 * Built by the benchmark at run time: cc -O2 -shared -fPIC raycast.c -lm (no build step
 * for users; gridmap itself never uses this file).
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

enum { DROPPED = 0, HIT = 1, CLEAR = 2, NO_RETURN = 3 };
#define MARGIN 2.0
#define MARK_MAX 65535

typedef struct {
    float *lo;
    uint16_t *mark;
    int64_t h, w, kx, ky;
    int64_t sid;
    double inc, cmin, cmax;
} grid_t;

static inline int64_t update(grid_t *g, int64_t r, int64_t c, double inc) {
    int64_t i = r * g->w + c;
    if (g->mark[i] == g->sid) return 0;
    g->mark[i] = (uint16_t)g->sid;
    double v = (double)g->lo[i];
    if (v != v) v = 0.0;
    v += inc;
    if (v < g->cmin) v = g->cmin;
    else if (v > g->cmax) v = g->cmax;
    g->lo[i] = (float)v;
    return 1;
}

static int clip(double x0, double y0, double x1, double y1, double xlo, double ylo,
                double xhi, double yhi, int64_t *ix, int64_t *iy, int64_t *ex, int64_t *ey,
                int *end_inside) {
    int in0 = xlo <= x0 && x0 <= xhi && ylo <= y0 && y0 <= yhi;
    int in1 = xlo <= x1 && x1 <= xhi && ylo <= y1 && y1 <= yhi;
    if (in0 && in1) {
        *ix = (int64_t)floor(x0); *iy = (int64_t)floor(y0);
        *ex = (int64_t)floor(x1); *ey = (int64_t)floor(y1);
        *end_inside = 1;
        return 1;
    }
    double dx = x1 - x0, dy = y1 - y0, t0 = 0.0, t1 = 1.0;
    double ps[4] = {-dx, dx, -dy, dy};
    double qs[4] = {x0 - xlo, xhi - x0, y0 - ylo, yhi - y0};
    for (int k = 0; k < 4; k++) {
        double p = ps[k], q = qs[k];
        if (p == 0.0) {
            if (q < 0.0) return 0;
        } else {
            double r = q / p;
            if (p < 0.0) { if (r > t0) t0 = r; }
            else { if (r < t1) t1 = r; }
        }
    }
    if (!(t0 <= t1)) return 0;
    if (in0) { *ix = (int64_t)floor(x0); *iy = (int64_t)floor(y0); }
    else {
        *ix = (int64_t)floor(fmin(fmax(x0 + t0 * dx, xlo), xhi));
        *iy = (int64_t)floor(fmin(fmax(y0 + t0 * dy, ylo), yhi));
    }
    if (in1) { *ex = (int64_t)floor(x1); *ey = (int64_t)floor(y1); }
    else {
        *ex = (int64_t)floor(fmin(fmax(x0 + t1 * dx, xlo), xhi));
        *ey = (int64_t)floor(fmin(fmax(y0 + t1 * dy, ylo), yhi));
    }
    *end_inside = in1;
    return 1;
}

static int64_t trace(grid_t *g, double x0, double y0, double x1, double y1, int include_end) {
    int64_t ix, iy, ex, ey;
    int end_inside;
    if (!clip(x0, y0, x1, y1, -g->kx - MARGIN, -g->ky - MARGIN, g->w - g->kx + MARGIN,
              g->h - g->ky + MARGIN, &ix, &iy, &ex, &ey, &end_inside))
        return 0;
    if (!end_inside) include_end = 1;
    double adx = fabs(x1 - x0), ady = fabs(y1 - y0);
    if (fmax(adx, ady) > 1e100) { adx *= 0x1p-400; ady *= 0x1p-400; }
    int64_t sx = ex >= ix ? 1 : -1, sy = ey >= iy ? 1 : -1;
    if (!(include_end || ix != ex || iy != ey)) return 0;
    int64_t n = 0;
    const int64_t w = g->w, h = g->h;
    const double inc = g->inc;
    /* storage column/row and flat index stepped with the cell; exact boundary floats */
    int64_t c = ix + g->kx, r = iy + g->ky, i = r * w + c, di = sy * w;
    double nbx = sx > 0 ? ix + 1.0 : ix + 0.0, nby = sy > 0 ? iy + 1.0 : iy + 0.0;
    double fsx = sx > 0 ? 1.0 : -1.0, fsy = sy > 0 ? 1.0 : -1.0;
    for (;;) {
        if (0 <= c && c < w && 0 <= r && r < h && g->mark[i] != g->sid) {
            g->mark[i] = (uint16_t)g->sid;
            double v = (double)g->lo[i];
            if (v != v) v = 0.0;
            v += inc;
            if (v < g->cmin) v = g->cmin;
            else if (v > g->cmax) v = g->cmax;
            g->lo[i] = (float)v;
            n++;
        }
        int step_x = ix != ex, step_y = iy != ey;
        if (step_x && step_y) {
            double cx = fsx * (nbx - x0) * ady, cy = fsy * (nby - y0) * adx;
            if (cx < cy) step_y = 0;
            else if (cy < cx) step_x = 0;
            else if (sx != sy) { if (sx > 0) step_y = 0; else step_x = 0; }
        } else if (!(step_x || step_y)) break;
        if (step_x) { ix += sx; c += sx; i += sx; nbx += fsx; }
        if (step_y) { iy += sy; r += sy; i += di; nby += fsy; }
        if (!include_end && ix == ex && iy == ey) break;
    }
    return n;
}

/* counts: [dropped, hit, clear, no_return, hit_updates, miss_updates]; returns last scan id */
int64_t insert_scans(float *lo, uint16_t *mark, int64_t h, int64_t w, int64_t sid,
                     const double *poses, int64_t n, const int64_t *offsets,
                     const double *angles, const double *ranges, const double *rmin,
                     const double *rmax, double clear, double ax, double ay, double res,
                     int64_t kx, int64_t ky, double hit, double miss, double cmin, double cmax,
                     int64_t *counts) {
    grid_t g = {lo, mark, h, w, kx, ky, sid, 0.0, cmin, cmax};
    int64_t maxb = 0;
    for (int64_t s = 0; s < n; s++)
        if (offsets[s + 1] - offsets[s] > maxb) maxb = offsets[s + 1] - offsets[s];
    double *ex = malloc(sizeof(double) * (maxb + 1));
    double *ey = malloc(sizeof(double) * (maxb + 1));
    uint8_t *kind = malloc(maxb + 1);
    for (int64_t s = 0; s < n; s++) {
        g.sid += 1;
        if (g.sid > MARK_MAX) { memset(mark, 0, sizeof(uint16_t) * h * w); g.sid = 1; }
        double px = poses[3 * s], py = poses[3 * s + 1], yaw = poses[3 * s + 2];
        int pose_ok = isfinite(px) && isfinite(py) && isfinite(yaw);
        int64_t b0 = offsets[s], nb = offsets[s + 1] - b0;
        for (int64_t j = 0; j < nb; j++) {
            double r = ranges[b0 + j], a = angles[b0 + j] + yaw, len = 0.0;
            int k;
            if (!pose_ok || !isfinite(a) || r != r || r <= 0.0 || r < rmin[s]) k = DROPPED;
            else if (r >= rmax[s]) {
                if (clear > 0.0) { len = fmin(clear, rmax[s]); k = CLEAR; }
                else k = NO_RETURN;
            } else { len = r; k = HIT; }
            if (k == HIT || k == CLEAR) {
                double x = px + len * cos(a), y = py + len * sin(a);
                if (isfinite(x) && isfinite(y)) { ex[j] = x; ey[j] = y; }
                else k = DROPPED;
            }
            kind[j] = (uint8_t)k;
            counts[k] += 1;
        }
        double x0 = (px - ax) / res, y0 = (py - ay) / res;
        for (int64_t j = 0; j < nb; j++) {
            if (kind[j] != HIT) continue;
            double fx = floor((ex[j] - ax) / res) + kx, fy = floor((ey[j] - ay) / res) + ky;
            if (0.0 <= fx && fx < w && 0.0 <= fy && fy < h)
                counts[4] += update(&g, (int64_t)fy, (int64_t)fx, hit);
        }
        g.inc = miss;
        for (int64_t j = 0; j < nb; j++) {
            if (kind[j] != HIT && kind[j] != CLEAR) continue;
            counts[5] += trace(&g, x0, y0, (ex[j] - ax) / res, (ey[j] - ay) / res,
                               kind[j] == CLEAR);
        }
    }
    free(ex); free(ey); free(kind);
    return g.sid;
}
