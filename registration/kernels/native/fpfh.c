/* FPFH (Rusu, Blodow, Beetz 2009) as Open3D computes it (pipelines/registration/Feature.cpp), step for step,
 * on neighbour lists found by our KD-tree: registration/features.py calls it through ctypes, and computes the
 * same in numpy where this file is not built (scripts/setup.sh builds it). IEEE arithmetic (no -ffast-math),
 * the operations in Open3D's order (but one reciprocal a neighbour's weight), so the histograms agree to rounding; each point's on its own, so any
 * number of OpenMP threads gives the same bits. */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define BINS 11
#define DIM 33

static int clamp_bin(double x) {
    int h = (int)floor(x);
    return h < 0 ? 0 : (h >= BINS ? BINS - 1 : h);
}

/* the three bins of Open3D's pair features (alpha, phi, theta) of the pair (p1, n1) -> (p2, n2) */
static void pair_bins(const double *p1, const double *n1, const double *p2, const double *n2, int out[3]) {
    double d[3] = {p2[0] - p1[0], p2[1] - p1[1], p2[2] - p1[2]};
    double f0 = 0.0, f1 = 0.0, f2 = 0.0;
    double dist = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
    if (dist != 0.0) {
        const double *u = n1, *m = n2;
        double a1 = (n1[0] * d[0] + n1[1] * d[1] + n1[2] * d[2]) / dist;
        double a2 = (n2[0] * d[0] + n2[1] * d[1] + n2[2] * d[2]) / dist;
        if (fabs(a1) < fabs(a2)) {
            u = n2; m = n1;
            d[0] = -d[0]; d[1] = -d[1]; d[2] = -d[2];
            f2 = -a2;
        } else {
            f2 = a1;
        }
        double v[3] = {d[1] * u[2] - d[2] * u[1], d[2] * u[0] - d[0] * u[2], d[0] * u[1] - d[1] * u[0]};
        double vn = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
        if (vn == 0.0) {
            f2 = 0.0;
        } else {
            v[0] /= vn; v[1] /= vn; v[2] /= vn;
            double w[3] = {u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]};
            f1 = v[0] * m[0] + v[1] * m[1] + v[2] * m[2];
            f0 = atan2(w[0] * m[0] + w[1] * m[1] + w[2] * m[2], u[0] * m[0] + u[1] * m[1] + u[2] * m[2]);
        }
    }
    out[0] = clamp_bin(11 * (f0 + M_PI) / (2.0 * M_PI));
    out[1] = clamp_bin(11 * (f1 + 1.0) * 0.5);
    out[2] = clamp_bin(11 * (f2 + 1.0) * 0.5);
}

/* SPFH and FPFH of n points P, N (n x 3, row-major) from their neighbourhoods: the first count[i] of row i of
 * idx and d2 (n x k), the point itself first, the others in any order. */
static void fpfh_core(int64_t n, int64_t k, const double *P, const double *N, const int64_t *idx, const double *d2,
                      const int64_t *count, double *spfh, double *fpfh) {
    memset(spfh, 0, sizeof(double) * n * DIM);
    memset(fpfh, 0, sizeof(double) * n * DIM);
#pragma omp parallel for schedule(dynamic, 64)
    for (int64_t i = 0; i < n; i++) {
        if (count[i] <= 1) continue;
        double incr = 100.0 / (double)(count[i] - 1);
        for (int64_t q = 1; q < count[i]; q++) {
            int64_t j = idx[i * k + q];
            int b[3];
            pair_bins(P + 3 * i, N + 3 * i, P + 3 * j, N + 3 * j, b);
            spfh[i * DIM + b[0]] += incr;
            spfh[i * DIM + BINS + b[1]] += incr;
            spfh[i * DIM + 2 * BINS + b[2]] += incr;
        }
    }
#pragma omp parallel for schedule(dynamic, 64)
    for (int64_t i = 0; i < n; i++) {
        if (count[i] <= 1) continue;
        double sum[3] = {0.0, 0.0, 0.0};
        double *f = fpfh + i * DIM;
        for (int64_t q = 1; q < count[i]; q++) {
            double dist = d2[i * k + q];
            if (dist == 0.0) continue;
            const double *s = spfh + idx[i * k + q] * DIM;
            double w = 1.0 / dist;  /* one division a neighbour, not 33: within an ulp of Open3D's quotients */
            for (int g = 0; g < 3; g++) {
                double acc = sum[g];
                for (int b = g * BINS; b < (g + 1) * BINS; b++) {
                    double val = s[b] * w;
                    acc += val;
                    f[b] += val;
                }
                sum[g] = acc;
            }
        }
        for (int j = 0; j < 3; j++)
            if (sum[j] != 0.0) sum[j] = 100.0 / sum[j];
        for (int j = 0; j < DIM; j++) {
            f[j] *= sum[j / BINS];
            f[j] += spfh[i * DIM + j];
        }
    }
}

/* n points P, N; idx (n x k): each point's k nearest, ascending, itself first; r2: the squared radius (the
 * hybrid neighbourhood: those of the k strictly within it). Writes spfh (n x 33, scratch), fpfh (n x 33), count
 * (n) and d2 (n x k). Returns 0. */
int scanqc_fpfh(int64_t n, int64_t k, const double *P, const double *N, const int64_t *idx, double r2,
                double *spfh, double *fpfh, int64_t *count, double *d2) {
#pragma omp parallel for schedule(static)
    for (int64_t i = 0; i < n; i++) {
        int64_t c = 0;
        for (int64_t q = 0; q < k; q++) {
            const double *p = P + 3 * idx[i * k + q];
            double dx = p[0] - P[3 * i], dy = p[1] - P[3 * i + 1], dz = p[2] - P[3 * i + 2];
            double s = dx * dx + dy * dy + dz * dz;
            d2[i * k + q] = s;
            if (s < r2 && c == q) c++;
        }
        count[i] = c;
    }
    fpfh_core(n, k, P, N, idx, d2, count, spfh, fpfh);
    return 0;
}

typedef struct { int64_t key, index; } Keyed;

static int by_key(const void *a, const void *b) {
    const Keyed *x = a, *y = b;
    return x->key < y->key ? -1 : (x->key > y->key ? 1 : (x->index < y->index ? -1 : x->index > y->index));
}

/* the first position of key in the sorted cell keys, or -1 */
static int64_t find_cell(const int64_t *keys, int64_t m, int64_t key) {
    int64_t lo = 0, hi = m;
    while (lo < hi) {
        int64_t mid = (lo + hi) / 2;
        if (keys[mid] < key) lo = mid + 1; else hi = mid;
    }
    return lo < m && keys[lo] == key ? lo : -1;
}

/* keep the k smallest of d[0..c) (with their indices), in any order: quickselect */
static void keep_smallest(double *d, int64_t *j, int64_t c, int64_t k) {
    int64_t lo = 0, hi = c - 1;
    while (lo < hi) {
        double pivot = d[(lo + hi) / 2];
        int64_t a = lo, b = hi;
        while (a <= b) {
            while (d[a] < pivot) a++;
            while (d[b] > pivot) b--;
            if (a <= b) {
                double td = d[a]; d[a] = d[b]; d[b] = td;
                int64_t tj = j[a]; j[a] = j[b]; j[b] = tj;
                a++; b--;
            }
        }
        if (k - 1 <= b) hi = b; else if (k - 1 >= a) lo = a; else break;
    }
}

/* FPFH over each point's neighbours strictly within r, the max_nn nearest of them when there are more (Open3D's
 * hybrid rule), found here on a grid of cells r wide (the point's cell and the 26 around it) instead of a
 * KD-tree's max_nn nearest. idx, d2 (n x max_nn) and count are written as for scanqc_fpfh (the point itself
 * first, the others in no order). Returns 0, or 1 where the grid would not fit 64-bit cell keys. */
int scanqc_fpfh_ball(int64_t n, const double *P, const double *N, double r, int64_t max_nn, double *spfh,
                     double *fpfh, int64_t *count, int64_t *idx, double *d2) {
    double lo[3] = {P[0], P[1], P[2]}, hi[3] = {P[0], P[1], P[2]};
    for (int64_t i = 1; i < n; i++)
        for (int a = 0; a < 3; a++) {
            if (P[3 * i + a] < lo[a]) lo[a] = P[3 * i + a];
            if (P[3 * i + a] > hi[a]) hi[a] = P[3 * i + a];
        }
    int64_t dims[3];
    double cells = 1.0;
    for (int a = 0; a < 3; a++) {
        double span = floor((hi[a] - lo[a]) / r) + 3.0;
        if (!(span < 1e15)) return 1;
        dims[a] = (int64_t)span;
        cells *= span;
    }
    if (!(cells < 4e18)) return 1;
    Keyed *order = malloc(sizeof(Keyed) * n);
    int64_t *keys = malloc(sizeof(int64_t) * n), *start = malloc(sizeof(int64_t) * (n + 1));
    if (!order || !keys || !start) { free(order); free(keys); free(start); return 1; }
    for (int64_t i = 0; i < n; i++) {
        int64_t c[3];
        for (int a = 0; a < 3; a++) c[a] = (int64_t)floor((P[3 * i + a] - lo[a]) / r) + 1;
        order[i].key = (c[0] * dims[1] + c[1]) * dims[2] + c[2];
        order[i].index = i;
    }
    qsort(order, n, sizeof(Keyed), by_key);
    int64_t m = 0;  /* the occupied cells: keys[m], their points order[start[m]..start[m+1]) */
    for (int64_t i = 0; i < n; i++)
        if (i == 0 || order[i].key != order[i - 1].key) { keys[m] = order[i].key; start[m++] = i; }
    start[m] = n;
    double r2 = r * r;
    int out_of_memory = 0;
#pragma omp parallel
    {
        int64_t cap = 1024;
        double *cd = malloc(sizeof(double) * cap);
        int64_t *cj = malloc(sizeof(int64_t) * cap);
        if (!cd || !cj) {
#pragma omp atomic write
            out_of_memory = 1;
        }
#pragma omp for schedule(dynamic, 16)
        for (int64_t cell = 0; cell < m; cell++) {
            if (!cd || !cj) continue;
            int64_t near[27], nn = 0;
            for (int dx = -1; dx <= 1; dx++)
                for (int dy = -1; dy <= 1; dy++)
                    for (int dz = -1; dz <= 1; dz++) {
                        int64_t at = find_cell(keys, m, keys[cell] + (dx * dims[1] + dy) * dims[2] + dz);
                        if (at >= 0) near[nn++] = at;
                    }
            for (int64_t s = start[cell]; s < start[cell + 1]; s++) {
                int64_t i = order[s].index, c = 0;
                const double *pi = P + 3 * i;
                for (int64_t u = 0; u < nn; u++)
                    for (int64_t t = start[near[u]]; t < start[near[u] + 1]; t++) {
                        int64_t j = order[t].index;
                        const double *p = P + 3 * j;
                        double ex = p[0] - pi[0], ey = p[1] - pi[1], ez = p[2] - pi[2];
                        double e = ex * ex + ey * ey + ez * ez;
                        if (!(e < r2) || j == i) continue;
                        if (c == cap) {
                            double *nd = realloc(cd, sizeof(double) * 2 * cap);
                            if (nd) cd = nd;
                            int64_t *nj = realloc(cj, sizeof(int64_t) * 2 * cap);
                            if (nj) cj = nj;
                            if (!nd || !nj) {
#pragma omp atomic write
                                out_of_memory = 1;
                                break;
                            }
                            cap *= 2;
                        }
                        cd[c] = e; cj[c] = j; c++;
                    }
                if (c > max_nn - 1) { keep_smallest(cd, cj, c, max_nn - 1); c = max_nn - 1; }
                idx[i * max_nn] = i; d2[i * max_nn] = 0.0;  /* itself first */
                for (int64_t q = 0; q < c; q++) { idx[i * max_nn + 1 + q] = cj[q]; d2[i * max_nn + 1 + q] = cd[q]; }
                count[i] = c + 1;
            }
        }
        free(cd); free(cj);
    }
    free(order); free(keys); free(start);
    if (out_of_memory) return 1;  /* the caller's tree search then serves */
    fpfh_core(n, max_nn, P, N, idx, d2, count, spfh, fpfh);
    return 0;
}
