/* FPFH (Rusu, Blodow, Beetz 2009) as Open3D computes it (pipelines/registration/Feature.cpp), step for step,
 * on neighbour lists found by our KD-tree: registration/features.py calls it through ctypes, and computes the
 * same in numpy where this file is not built (scripts/setup.sh builds it). IEEE arithmetic (no -ffast-math),
 * the operations in Open3D's order, so the histograms agree to rounding; each point's on its own, so any
 * number of OpenMP threads gives the same bits. */
#include <math.h>
#include <stdint.h>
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

/* n points P, N (n x 3, row-major); idx (n x k): each point's k nearest, ascending, itself first; r2: the
 * squared radius. Writes spfh (n x 33, scratch) and fpfh (n x 33). Returns 0. */
int scanqc_fpfh(int64_t n, int64_t k, const double *P, const double *N, const int64_t *idx, double r2,
                double *spfh, double *fpfh, int64_t *count, double *d2) {
    memset(spfh, 0, sizeof(double) * n * DIM);
    memset(fpfh, 0, sizeof(double) * n * DIM);
#pragma omp parallel for schedule(static)
    for (int64_t i = 0; i < n; i++) {  /* the hybrid neighbourhood: those of the k strictly within the radius */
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
            for (int j = 0; j < DIM; j++) {
                double val = s[j] / dist;
                sum[j / BINS] += val;
                f[j] += val;
            }
        }
        for (int j = 0; j < 3; j++)
            if (sum[j] != 0.0) sum[j] = 100.0 / sum[j];
        for (int j = 0; j < DIM; j++) {
            f[j] *= sum[j / BINS];
            f[j] += spfh[i * DIM + j];
        }
    }
    return 0;
}
