/* part of capture_ctrl_codegen (codegen/kernels/rfnn.c), compiled into the model library
 * by `make generate`.
 *
 * Output of the fuzzy network kept in its dual form. The adaptive law (paper eq. 40)
 * adds one rank-one term per control step, W += Phi_s c_s^T, and each rule vector is a
 * Kronecker product of m membership vectors of length n (eq. 19-20), so
 *
 *   W^T Phi_t = sum_s c_s <Phi_s, Phi_t> = sum_s c_s prod_i <mu_{s,i}, mu_{t,i}>,
 *
 * which costs m*n per stored step instead of n^m per rule.
 */
#include <stddef.h>

void cc_rfnn_eval(const double *mu_hist, const double *coef, long n_hist, long m, long n,
                  long s, const double *mu_t, double *out)
{
    long k, i, j, r;
    for (r = 0; r < s; ++r) out[r] = 0.0;
    for (k = 0; k < n_hist; ++k) {
        const double *a = mu_hist + k * m * n;
        const double *c = coef + k * s;
        double K = 1.0;
        for (i = 0; i < m; ++i) {
            double d = 0.0;
            for (j = 0; j < n; ++j) d += a[i * n + j] * mu_t[i * n + j];
            K *= d;
        }
        for (r = 0; r < s; ++r) out[r] += K * c[r];
    }
}
