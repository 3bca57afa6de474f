/* part of capture_ctrl_core (core/kernels/controller_parts.c), compiled into the model
 * library by `make generate` and copied verbatim by `capture-ctrl export-controller`.
 *
 * The arithmetic of a control period that is not generated: the reference X_d(t)
 * (capture_ctrl.trajectory.Reference) and the memberships of the network's inputs
 * (capture_ctrl.rfnn.memberships, eq. 19 with the recurrent reading), written operation by
 * operation as the Python runtime computes them, so that the compiled loop
 * (core/kernels/loop.c), the exported controller and the Python loop agree.
 */
#include <math.h>

#include "cc_kernels.h"

/* Python's x ** y: libm's pow, which the compiler must not fold (pow(x, 2) into x * x). */
double cc_py_pow(double x, double y)
{
    volatile double e = y;
    return pow(x, e);
}

/* X_d = X0 + s move and its two rates, s = 10 u^3 - 15 u^4 + 6 u^5 of u = (t - t0) / T in
 * [0, 1] (X_d_dot may be NULL: X_d only). */
void cc_quintic(long nx, const double *X0, const double *move, double t0, double T, double t, double *X_d,
                double *X_d_dot, double *X_d_ddot)
{
    double u = T > 0 ? (t - t0) / T : 1.0, s, ds = 0.0, dds = 0.0;
    u = fmin(fmax(u, 0.0), 1.0);
    s = cc_py_pow(u, 3) * (10 - 15 * u + 6 * cc_py_pow(u, 2));
    if (0.0 < u && u < 1.0) {
        ds = 30 * cc_py_pow(u, 2) * cc_py_pow(1 - u, 2) / T;
        dds = 60 * u * (1 - u) * (1 - 2 * u) / cc_py_pow(T, 2);
    }
    for (long i = 0; i < nx; ++i) {
        X_d[i] = X0[i] + s * move[i];
        if (X_d_dot) X_d_dot[i] = ds * move[i], X_d_ddot[i] = dds * move[i];
    }
}

/* mu (ny x nmf, row-major) of the inputs x (ny): exp(-(u - a)^2 / b^2), u = x + r mu_prev
 * when there is a previous sample and r != 0. Centre and width j of input i are
 * centres[stride i + j], widths[stride i + j] (stride 0: the same for every input). */
void cc_memberships(const double *x, long ny, long nmf, const double *centres, const double *widths, long stride,
                    double recurrence, const double *prev, int have_prev, double *mu)
{
    for (long i = 0; i < ny; ++i)
        for (long j = 0; j < nmf; ++j) {
            long k = nmf * i + j;
            double u = have_prev && recurrence != 0.0 ? x[i] + recurrence * prev[k] : x[i];
            double d = u - centres[stride * i + j], w = widths[stride * i + j];
            mu[k] = exp(-(d * d) / (w * w));
        }
}
