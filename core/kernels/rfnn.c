/* part of capture_ctrl_core (core/kernels/rfnn.c), compiled into the model library
 * by `make generate`.
 *
 * Output of the fuzzy network kept in its dual form. The adaptive law (paper eq. 40)
 * adds one rank-one term per control step, W += Phi_s c_s^T, and each rule vector is a
 * Kronecker product of m membership vectors of length n (eq. 19-20), so
 *
 *   W^T Phi_t = sum_s c_s <Phi_s, Phi_t> = sum_s c_s prod_i <mu_{s,i}, mu_{t,i}>,
 *
 * which costs m*n per stored step instead of n^m per rule.
 *
 * Layout (structure of arrays, so the loop over stored steps vectorises):
 *   mu_hist[(i*n + j) * stride + s]  membership j of input i at stored step s,
 *   coef[r * stride + s]             output r's coefficient of stored step s.
 */
#include <stddef.h>

#include "cc_kernels.h"

#define BLOCK 256

void cc_rfnn_eval(const double *mu_hist, const double *coef, long n_hist, long stride, long m, long n,
                  long s, const double *mu_t, double *out)
{
    double K[BLOCK];
    long r;
    for (r = 0; r < s; ++r) out[r] = 0.0;
    for (long k0 = 0; k0 < n_hist; k0 += BLOCK) {
        long nb = n_hist - k0 < BLOCK ? n_hist - k0 : BLOCK;
        for (long b = 0; b < nb; ++b) K[b] = 1.0;
        for (long i = 0; i < m; ++i) {
            const double *row = mu_hist + (i * n) * stride + k0;
            const double *mt = mu_t + i * n;
            for (long b = 0; b < nb; ++b) {
                double d = 0.0;
                for (long j = 0; j < n; ++j) d += row[j * stride + b] * mt[j];
                K[b] *= d;
            }
        }
        for (r = 0; r < s; ++r) {
            const double *c = coef + r * stride + k0;
            double acc = 0.0;
            for (long b = 0; b < nb; ++b) acc += K[b] * c[b];
            out[r] += acc;
        }
    }
}
