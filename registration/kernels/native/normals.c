/* Point normals by local PCA on neighbour lists found by our KD-tree (registration/preprocess.py calls it through
 * ctypes; numpy computes the same where this file is not built): the neighbourhood is a point's k nearest, those
 * strictly within the radius (all k when the squared radius is negative), the normal the direction of least
 * variance of its centred covariance, found by cyclic Jacobi rotations; (0, 0, 1) under 3 neighbours. */
#include <math.h>
#include <stdint.h>

/* the unit eigenvector of the smallest eigenvalue of the symmetric 3 x 3 matrix a (row-major, overwritten) */
static void least_eigenvector(double a[9], double out[3]) {
    double v[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    static const int P[3] = {0, 0, 1}, Q[3] = {1, 2, 2};
    for (int sweep = 0; sweep < 50; sweep++) {
        double off = fabs(a[1]) + fabs(a[2]) + fabs(a[5]);
        double diag = fabs(a[0]) + fabs(a[4]) + fabs(a[8]);
        if (off == 0.0 || off <= 1e-300 || off < 1e-18 * diag) break;
        for (int r = 0; r < 3; r++) {
            int p = P[r], q = Q[r];
            double apq = a[3 * p + q];
            if (apq == 0.0) continue;
            double theta = (a[3 * q + q] - a[3 * p + p]) / (2.0 * apq);
            double t = (theta >= 0 ? 1.0 : -1.0) / (fabs(theta) + sqrt(theta * theta + 1.0));
            double c = 1.0 / sqrt(t * t + 1.0), s = t * c;
            for (int k = 0; k < 3; k++) {  /* a <- J^T a J, rows and columns p, q */
                double akp = a[3 * k + p], akq = a[3 * k + q];
                a[3 * k + p] = c * akp - s * akq;
                a[3 * k + q] = s * akp + c * akq;
            }
            for (int k = 0; k < 3; k++) {
                double apk = a[3 * p + k], aqk = a[3 * q + k];
                a[3 * p + k] = c * apk - s * aqk;
                a[3 * q + k] = s * apk + c * aqk;
            }
            for (int k = 0; k < 3; k++) {  /* v <- v J */
                double vkp = v[3 * k + p], vkq = v[3 * k + q];
                v[3 * k + p] = c * vkp - s * vkq;
                v[3 * k + q] = s * vkp + c * vkq;
            }
        }
    }
    int m = 0;
    if (a[4] < a[3 * m + m]) m = 1;
    if (a[8] < a[3 * m + m]) m = 2;
    double x = v[m], y = v[3 + m], z = v[6 + m];
    double len = sqrt(x * x + y * y + z * z);
    out[0] = x / len; out[1] = y / len; out[2] = z / len;
}

int scanqc_normals(int64_t n, int64_t k, const double *P, const int64_t *idx, double r2, double *N) {
#pragma omp parallel for schedule(static)
    for (int64_t i = 0; i < n; i++) {
        const double *pi = P + 3 * i;
        int64_t c = 0;
        double mx = 0, my = 0, mz = 0;
        for (int64_t q = 0; q < k; q++) {
            const double *p = P + 3 * idx[i * k + q];
            double dx = p[0] - pi[0], dy = p[1] - pi[1], dz = p[2] - pi[2];
            if (r2 >= 0 && !(dx * dx + dy * dy + dz * dz < r2)) break;
            mx += p[0]; my += p[1]; mz += p[2];
            c++;
        }
        double *out = N + 3 * i;
        if (c < 3) { out[0] = 0; out[1] = 0; out[2] = 1; continue; }
        mx /= c; my /= c; mz /= c;
        double a[9] = {0};
        for (int64_t q = 0; q < c; q++) {
            const double *p = P + 3 * idx[i * k + q];
            double x = p[0] - mx, y = p[1] - my, z = p[2] - mz;
            a[0] += x * x; a[1] += x * y; a[2] += x * z; a[4] += y * y; a[5] += y * z; a[8] += z * z;
        }
        a[3] = a[1]; a[6] = a[2]; a[7] = a[5];
        least_eigenvector(a, out);
    }
    return 0;
}
