/* replay.c: `make check` — replays the closed-loop run recorded by capture_ctrl beside
 * it (replay.bin: measurements in, the Python loop's torques out) through the exported
 * controller, and exits 0 only if every torque matches to CHECK_RTOL relative to the
 * largest |tau_i| of the run. Prints the time of a step (mean, p99, max). */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "capture_controller.h"

#define CHECK_RTOL 1e-9
#define WINDOW 1000 /* steps: 1 s at 1 kHz */
#ifndef CC_REPLAY_Q /* a planar robot: q (CC_N), the independent rates qfd (CC_NF), tau (CC_N); one network */
#define CC_REPLAY_Q CC_N
#define CC_REPLAY_QD CC_NF
#define CC_REPLAY_TAU CC_N
#define CC_REPLAY_NETS 1
#define CC_REPLAY_NET(s) (ctrl.net)
#endif
#define WIDTH (1 + CC_REPLAY_Q + CC_REPLAY_QD + 2 * CC_NX + CC_REPLAY_TAU) /* t, q, qfd (v), X, X_dot, tau */

static cc_controller ctrl; /* static: the network's buffers are large */

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

static int by_value(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

int main(int argc, char **argv)
{
    const char *path = argc > 1 ? argv[1] : "replay.bin";
    FILE *f = fopen(path, "rb");
    long long head[2];
    if (!f || fread(head, sizeof head, 1, f) != 1 || head[1] != WIDTH || head[0] < 1) {
        fprintf(stderr, "replay: %s is not a replay file of this export (%d numbers a step)\n", path, WIDTH);
        return 2;
    }
    long n = (long)head[0];
    double *rows = malloc(sizeof(double) * WIDTH * n), *dt = malloc(sizeof(double) * n), scale[CC_REPLAY_TAU] = {0};
    if (!rows || !dt || fread(rows, sizeof(double) * WIDTH, n, f) != (size_t)n) {
        fprintf(stderr, "replay: %s is truncated\n", path);
        return 2;
    }
    fclose(f);
    for (long k = 0; k < n; ++k)
        for (int i = 0; i < CC_REPLAY_TAU; ++i) {
            double v = fabs(rows[k * WIDTH + WIDTH - CC_REPLAY_TAU + i]);
            scale[i] = v > scale[i] ? v : scale[i];
        }
    if (cc_controller_init(&ctrl, &CC_DEFAULT_CONFIG) != CC_OK) {
        fprintf(stderr, "replay: cc_controller_init refused the exported configuration\n");
        return 2;
    }
    double worst = 0.0, tau[CC_REPLAY_TAU];
    long worst_step = 0, failed = 0, nonfinite = 0;
    for (long k = 0; k < n; ++k) {
        const double *r = rows + k * WIDTH;
        double t0 = now();
        const double *q = r + 1, *qd = q + CC_REPLAY_Q, *X = qd + CC_REPLAY_QD, *X_dot = X + CC_NX;
        int rc = cc_controller_step(&ctrl, r[0], q, qd, X, X_dot, tau);
        dt[k] = 1e6 * (now() - t0);
        if (rc != CC_OK) ++failed;
        for (int i = 0; i < CC_REPLAY_TAU; ++i) {
            double e = fabs(tau[i] - r[WIDTH - CC_REPLAY_TAU + i]) / (scale[i] > 0 ? scale[i] : 1.0);
            if (!isfinite(e) || !isfinite(tau[i]) || !isfinite(r[WIDTH - CC_REPLAY_TAU + i])) {
                if (!nonfinite++) worst_step = k; /* a NaN or inf is never overwritten by a finite error */
            } else if (e > worst && !nonfinite) {
                worst = e, worst_step = k;
            }
        }
    }
    double mean = 0.0, worst_window = 0.0, *win = malloc(sizeof(double) * WINDOW);
    for (long k = 0; k < n; ++k) mean += dt[k] / n;
    for (long k0 = 0; win && k0 + WINDOW <= n; k0 += WINDOW) { /* p99 of every WINDOW consecutive steps */
        memcpy(win, dt + k0, sizeof(double) * WINDOW);
        qsort(win, WINDOW, sizeof *win, by_value);
        if (win[(long)(0.99 * (WINDOW - 1))] > worst_window) worst_window = win[(long)(0.99 * (WINDOW - 1))];
    }
    free(win);
    qsort(dt, n, sizeof *dt, by_value);
    printf("replayed %ld steps of %s: largest torque error %.3g relative (step %ld; limit %g)\n", n, path, worst,
           worst_step, CHECK_RTOL);
    printf("step time [us]: mean %.1f  p99 %.1f  max %.1f  worst p99 of %d-step windows %.1f\n", mean,
           dt[(long)(0.99 * (n - 1))], dt[n - 1], WINDOW, worst_window);
    for (int s = 0; s < CC_REPLAY_NETS; ++s) {
        const double *net = CC_REPLAY_NET(s);
        printf("network: ranks %.0f + %.0f of %d, certified bound %.3g of max |W^T Phi|\n", net[7], net[8],
               CC_NET_CAP, net[18] > 0 ? net[23] / net[18] : 0.0);
    }
    free(rows), free(dt);
    if (failed) printf("FAIL: %ld steps did not return CC_OK\n", failed);
    if (nonfinite) printf("FAIL: %ld torques or recorded torques are not finite (first at step %ld)\n", nonfinite,
                          worst_step);
    if (!(worst <= CHECK_RTOL)) printf("FAIL: torques differ by more than %g\n", CHECK_RTOL);
    if (failed || nonfinite || !(worst <= CHECK_RTOL)) return 1;
    printf("OK\n");
    return 0;
}
