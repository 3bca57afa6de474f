/* Drives the low-rank network kernel (core/kernels/rfnn_lowrank.c) through random
 * samples for small shapes, so that a build with -fsanitize=address,undefined sees every
 * buffer the kernel touches. Usage: lowrank_driver m n s cap steps; exit 0 when it ran. */
#include <stdio.h>
#include <stdlib.h>

long cc_lr_size(long m, long n, long s, long cap);
int cc_lr_init(double *buf, long size, long m, long n, long s, long cap, const double *opts);
void cc_lr_output(double *buf, const double *mu, double *out, double *bound);
void cc_lr_update(double *buf, const double *mu, const double *g, double dt);

int main(int argc, char **argv)
{
    if (argc != 6) return 2;
    long m = atol(argv[1]), n = atol(argv[2]), s = atol(argv[3]), cap = atol(argv[4]), steps = atol(argv[5]);
    long size = cc_lr_size(m, n, s, cap);
    double *buf = malloc(sizeof(double) * (size_t)size), *mu = malloc(sizeof(double) * (size_t)(m * n));
    double *out = malloc(sizeof(double) * (size_t)s), *bound = malloc(sizeof(double) * (size_t)s);
    double *g = malloc(sizeof(double) * (size_t)s), opts[6] = {1e-3, 1e-4, 1e-6, 0.05, 0.0, 0.0};
    if (!buf || !mu || !out || !bound || !g || cc_lr_init(buf, size, m, n, s, cap, opts)) return 3;
    srand(7);
    for (long k = 0; k < steps; ++k) {
        for (long i = 0; i < m * n; ++i) mu[i] = rand() / (double)RAND_MAX;
        for (long j = 0; j < s; ++j) g[j] = 2.0 * rand() / (double)RAND_MAX - 1.0;
        cc_lr_output(buf, mu, out, bound);
        cc_lr_update(buf, mu, g, 1e-3);
    }
    printf("ran %ld steps: out[0] = %g, bound[0] = %g\n", steps, out[0], bound[0]);
    free(buf), free(mu), free(out), free(bound), free(g);
    return 0;
}
