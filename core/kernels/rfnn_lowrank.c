/* part of capture_ctrl_core (core/kernels/rfnn_lowrank.c), compiled into the model
 * library by `make generate` and copied verbatim by `capture-ctrl export-controller`.
 *
 * The fuzzy network's weights (paper eq. 21-22, adaptive law eq. 40) at a cost per control
 * period that does not grow with the run, with a certified bound on the distance of its
 * output from the exact network fed the same samples.
 *
 * Structure. The rule vector is a Kronecker product of m membership vectors of length n
 * (eq. 20). Split the inputs into the first m1 = m / 2 and the rest: Phi = P (x) Q with
 * P of length d1 = n^m1 and Q of length d2 = n^(m - m1). Output j of the network is then
 * P^T M_j Q with M_j the d1 x d2 matrix of output j's weights, and eq. 40 adds
 * c_j P Q^T to every M_j at every sample. The M_j are kept as a Tucker product
 *
 *     M_j = scale * U S_j V^T,     U (d1 x r1), V (d2 x r2) orthonormal, S_j (r1 x r2),
 *
 * so a period costs O(d1 r1 + d2 r2 + s r1 r2) and memory is fixed by the capacity
 * r1, r2 <= cap <= min(d1, d2) set at init: no allocation here, ever.
 *
 * One sample. P and Q are projected on U and V. A residual larger than tau times the
 * vector's norm extends its basis (Gram-Schmidt, repeated until a pass cancels little),
 * so the sample is stored exactly; a smaller one is dropped, and the dropped part of the
 * rank-one term, c_j (P Q^T - P^ Q^^T) = c_j (r_P Q^T + P^ r_Q^T), is charged to the
 * bound: for any later rule vector Phi_q, |c_j Phi_q^T (..)| <= |c_j| (|r_P| |Q| + |P| |r_Q|)
 * |Phi_q| (Cauchy-Schwarz on each factor of the Kronecker product).
 *
 * Recompression. When the ranks have grown by half since the last time (and REST samples
 * have passed), the core is truncated along both modes (a column-pivoted Householder QR
 * of each unfolding orders its directions), and the Frobenius norm of what was removed,
 * computed explicitly, is charged to the bound.
 *
 * The bound. beta_j bounds the 2-norm of column j's error (dropped residuals), eps_F the
 * Frobenius norm of the whole error (truncations); |out_j - exact_j| <= (beta_j + eps_F)
 * |Phi| at every sample. Leakage scales both with the weights; the norm projection onto
 * |W|_F <= R is non-expansive, so it keeps the Frobenius bound. Dropping and truncating
 * are allowed only while the bound stays below half (dropping) and a quarter
 * (truncating) of tol * max|out| / max|Phi| over the samples so far, so the certified
 * bound never exceeds tol times the largest output of the run, unless a basis is full or
 * a residual that must be stored is at the rounding level (those samples are counted in
 * H_SATURATED).
 *
 * Buffer: doubles, a header of H_SIZE numbers (enum below) then the arrays of layout().
 */
#include <math.h>
#include <stddef.h>
#include <stdio.h>
#include <string.h>

#include "cc_kernels.h"

#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__)
#define CC_HOT __attribute__((target_clones("avx2", "default")))
#else
#define CC_HOT
#endif

#define CC_LR_MAX_OUT 64

/* The header's slots, in order: (enum name, the name cc_lr_describe reports). */
#define CC_LR_HEADER(X)                                                                                   \
    X(M, "m") X(N, "n") X(S, "s") X(M1, "m1") X(D1, "d1") X(D2, "d2") X(CAP, "cap") X(R1, "r1")           \
    X(R2, "r2") X(RLAST, "r_last") X(TOL, "tolerance") X(TAU, "tau") X(DELTA, "delta") X(GAIN, "gain")    \
    X(LEAK, "leakage") X(MAXNORM, "max_norm") X(SCALE, "scale") X(EPSF, "eps_F") X(REF, "ref")            \
    X(PHIMAX, "phi_max") X(NORM2, "norm2") X(NRECOMP, "recompressions") X(NSAMP, "samples")               \
    X(BOUNDMAX, "bound_max") X(SATURATED, "saturated") X(CACHED, "cached") X(NP, "np") X(NQ, "nq")        \
    X(NEXTEND, "extensions") X(TRUNCATED, "truncated") X(R1MAX, "r1_max") X(R2MAX, "r2_max")              \
    X(RESP, "res_p") X(RESQ, "res_q") X(LASTREC, "last_recompression")
#define CC_LR_SLOT(id, name) H_##id,
enum { CC_LR_HEADER(CC_LR_SLOT) H_USED, H_SIZE = 40 }; /* H_SIZE: reserved; beta (s) follows */
#undef CC_LR_SLOT

typedef struct {
    double *h, *beta, *mu, *P, *Q, *p, *q, *rp, *rq, *out, *U, *V, *S;
    double *W1, *X1, *X2, *R, *sig, *tmp;
    long m, n, s, m1, d1, d2, cap;
} view;

/* b^e, or -1 when it passes 2^40 (no network of that size fits in memory anyway). */
static long ipow(long b, long e)
{
    long r = 1;
    while (e-- > 0) {
        if (r > (1L << 40) / (b > 1 ? b : 1)) return -1;
        r *= b;
    }
    return r;
}

/* Offsets of the arrays after the header; returns the total number of doubles. */
static long layout(long m, long n, long s, long cap, view *v, double *buf)
{
    long m1 = m / 2, d1 = ipow(n, m1), d2 = ipow(n, m - m1), dm = d1 > d2 ? d1 : d2;
    if (d1 < 0 || d2 < 0) return -1;
    dm = dm > s ? dm : s; /* tmp holds a rotated basis (d x cap) or the s cap column norms of an unfolding */
    long sizes[] = {s, m * n, d1, d2, cap, cap, d1, d2, s, d1 * cap, d2 * cap, s * cap * cap,
                    (s + 2) * cap * cap, cap * cap, cap * cap, cap * cap, 2 * cap, dm * cap};
    double **slots[] = {&v->beta, &v->mu, &v->P, &v->Q, &v->p, &v->q, &v->rp, &v->rq, &v->out,
                        &v->U, &v->V, &v->S, &v->W1, &v->X1, &v->X2, &v->R, &v->sig, &v->tmp};
    long off = H_SIZE;
    for (size_t k = 0; k < sizeof sizes / sizeof *sizes; ++k) {
        if (buf) *slots[k] = buf + off;
        off += sizes[k];
    }
    if (buf) {
        v->h = buf;
        v->m = m, v->n = n, v->s = s, v->m1 = m1, v->d1 = d1, v->d2 = d2, v->cap = cap;
    }
    return off;
}

static view open_buf(double *buf)
{
    view v;
    layout((long)buf[H_M], (long)buf[H_N], (long)buf[H_S], (long)buf[H_CAP], &v, buf);
    return v;
}

/* Dot product with eight independent partial sums (vectorises without reassociation). */
CC_HOT static double dot(const double *a, const double *b, long n)
{
    double acc[8] = {0, 0, 0, 0, 0, 0, 0, 0}, r = 0.0;
    long i = 0;
    for (; i + 8 <= n; i += 8)
        for (int l = 0; l < 8; ++l) acc[l] += a[i + l] * b[i + l];
    for (; i < n; ++i) r += a[i] * b[i];
    return r + ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]));
}

CC_HOT static void axpy(double *y, double a, const double *x, long n)
{
    for (long i = 0; i < n; ++i) y[i] += a * x[i];
}

/* Kronecker product of k membership rows of length n (the ordering of numpy.kron). */
static void kron(double *out, const double *mu, long k, long n)
{
    long len = 1;
    out[0] = 1.0;
    for (long i = 0; i < k; ++i, len *= n)
        for (long a = len - 1; a >= 0; --a)
            for (long j = n - 1; j >= 0; --j) out[a * n + j] = out[a] * mu[i * n + j];
}

/* The buffer's layout as JSON: {"header": {name: slot}, "header_size": H_SIZE,
 * "max_out": CC_LR_MAX_OUT}; beta (s,) starts at header_size. The Python face reads its
 * slots from here instead of restating them. */
const char *cc_lr_describe(void)
{
    static char text[2048];
    if (!text[0]) {
        static const char *names[] = {
#define CC_LR_NAME(id, name) name,
            CC_LR_HEADER(CC_LR_NAME)
#undef CC_LR_NAME
        };
        size_t len = 0;
        len += (size_t)snprintf(text + len, sizeof text - len, "{\"header\": {");
        for (int i = 0; i < H_USED; ++i)
            len += (size_t)snprintf(text + len, sizeof text - len, "%s\"%s\": %d", i ? ", " : "", names[i], i);
        snprintf(text + len, sizeof text - len, "}, \"header_size\": %d, \"max_out\": %d}", H_SIZE, CC_LR_MAX_OUT);
    }
    return text;
}

long cc_lr_size(long m, long n, long s, long cap)
{
    view unused;
    return layout(m, n, s, cap, &unused, NULL);
}

/* opts: tol, tau, delta, gain (Lambda), leakage (sigma), max_norm (R, 0 = off). */
int cc_lr_init(double *buf, long size, long m, long n, long s, long cap, const double *opts)
{
    view v;
    if (m < 2 || m > 64 || n < 1 || s < 1 || s > CC_LR_MAX_OUT || cap < 1) return 1;
    long m1 = m / 2, d = ipow(n, m1) < ipow(n, m - m1) ? ipow(n, m1) : ipow(n, m - m1), need = cc_lr_size(m, n, s, cap);
    if (ipow(n, m1) < 0 || ipow(n, m - m1) < 0 || cap > d || need < 0 || size < need) return 1;
    layout(m, n, s, cap, &v, buf);
    /* the header and the small arrays; the bases and cores are cleared as they grow, so
     * the pages of an unused capacity are never touched */
    memset(buf, 0, sizeof(double) * (size_t)(v.U - buf));
    double *h = buf;
    h[H_M] = m, h[H_N] = n, h[H_S] = s, h[H_M1] = m1, h[H_D1] = v.d1, h[H_D2] = v.d2, h[H_CAP] = cap;
    h[H_TOL] = opts[0], h[H_TAU] = opts[1], h[H_DELTA] = opts[2], h[H_GAIN] = opts[3];
    h[H_LEAK] = opts[4], h[H_MAXNORM] = opts[5], h[H_SCALE] = 1.0;
    return 0;
}

/* c = B^T x and the residual r = x - B c with its norm, in one pass over B (each column
 * is still in cache for its axpy: classical Gram-Schmidt order, c against x itself). */
CC_HOT static double coordinates(double *r, double *c, const double *x, const double *B, long n, long k)
{
    memcpy(r, x, sizeof(double) * (size_t)n);
    for (long i = 0; i < k; ++i) {
        c[i] = dot(B + i * n, x, n);
        axpy(r, -c[i], B + i * n, n);
    }
    return sqrt(dot(r, r, n));
}

/* P, Q, |P|, |Q|, the coordinates p = U^T P, q = V^T Q of the sample mu (m x n) and the
 * residuals P - U p, Q - V q. */
CC_HOT static int project(view *v, const double *mu)
{
    double *h = v->h;
    long r1 = (long)h[H_R1], r2 = (long)h[H_R2];
    if (h[H_CACHED] != 0.0 && memcmp(mu, v->mu, sizeof(double) * (size_t)(v->m * v->n)) == 0) return 0;
    memcpy(v->mu, mu, sizeof(double) * (size_t)(v->m * v->n));
    kron(v->P, mu, v->m1, v->n);
    kron(v->Q, mu + v->m1 * v->n, v->m - v->m1, v->n);
    h[H_NP] = sqrt(dot(v->P, v->P, v->d1));
    h[H_NQ] = sqrt(dot(v->Q, v->Q, v->d2));
    h[H_RESP] = coordinates(v->rp, v->p, v->P, v->U, v->d1, r1);
    h[H_RESQ] = coordinates(v->rq, v->q, v->Q, v->V, v->d2, r2);
    h[H_CACHED] = 1.0;
    return 1;
}

/* out_j = scale p^T S_j q, kept in v->out for the norm update. */
CC_HOT static void core_out(view *v)
{
    long r1 = (long)v->h[H_R1], r2 = (long)v->h[H_R2], cap = v->cap;
    for (long j = 0; j < v->s; ++j) {
        const double *Sj = v->S + j * cap * cap;
        double acc = 0.0;
        for (long b = 0; b < r2; ++b) acc += v->q[b] * dot(Sj + b * cap, v->p, r1);
        v->out[j] = v->h[H_SCALE] * acc;
    }
}

/* out = W^T Phi (s,) and bound (s,) with |out_j - exact_j| <= bound_j. */
CC_HOT void cc_lr_output(double *buf, const double *mu, double *out, double *bound)
{
    view v = open_buf(buf);
    double *h = buf, big = 0.0;
    project(&v, mu);
    core_out(&v);
    double phi = h[H_NP] * h[H_NQ];
    if (phi > h[H_PHIMAX]) h[H_PHIMAX] = phi;
    for (long j = 0; j < v.s; ++j) {
        out[j] = v.out[j];
        bound[j] = (v.beta[j] + h[H_EPSF]) * phi;
        if (fabs(out[j]) > h[H_REF]) h[H_REF] = fabs(out[j]);
        if (bound[j] > big) big = bound[j];
    }
    if (big > h[H_BOUNDMAX]) h[H_BOUNDMAX] = big;
}

/* One more Gram-Schmidt pass on the residual r = x - B c (B: n x k orthonormal columns),
 * its coefficients added to c so that x = B c + r still holds; returns |r|. */
CC_HOT static double refine(double *r, const double *B, double *c, long n, long k)
{
    for (long i = 0; i < k; ++i) {
        double e = dot(B + i * n, r, n);
        c[i] += e;
        axpy(r, -e, B + i * n, n);
    }
    return sqrt(dot(r, r, n));
}

/* Zero the cores' new row (slot H_R1) or column (H_R2) k before a basis grows into it. */
static void clear_core_slice(view *v, int slot, long k)
{
    long r1 = (long)v->h[H_R1], r2 = (long)v->h[H_R2], cap = v->cap;
    for (long j = 0; j < v->s; ++j) {
        double *Sj = v->S + j * cap * cap;
        if (slot == H_R1)
            for (long b = 0; b < r2; ++b) Sj[b * cap + k] = 0.0;
        else
            memset(Sj + k * cap, 0, sizeof(double) * (size_t)r1);
    }
}

/* Store x exactly: Gram-Schmidt passes until one cancels little ("twice is enough",
 * Kahan-Parlett), then the new basis vector; or keep the basis if x is in its span to
 * FLOOR. A residual that small would pass the basis's own loss of orthogonality on to
 * the new vector, amplified by |x| / |r|. Returns the residual norm left to charge. */
#define FLOOR 1e-11
/* Samples between two recompressions (unless a basis is full): at most 0.5 % of the
 * periods pay for one, so they stay out of the p99 of every window of 1000 periods. */
#define REST 200
static double extend(view *v, double *r, double *B, double *c, long n, int slot, double a1, double nx)
{
    long k = (long)v->h[slot];
    double a2 = a1;
    for (int pass = 0; pass < 3; ++pass) {
        double before = a2;
        a2 = refine(r, B, c, n, k);
        if (a2 <= FLOOR * nx) return a2;
        if (a2 >= 0.5 * before) {
            for (long i = 0; i < n; ++i) B[k * n + i] = r[i] / a2;
            c[k] = a2;
            clear_core_slice(v, slot, k);
            v->h[slot] = k + 1, v->h[H_NEXTEND] += 1;
            return 0.0;
        }
    }
    return a2;
}

/* ---- recompression ---------------------------------------------------------------- */

/* Rank to keep: drop trailing directions of norm below floor_ while their total stays <= room. */
static long keep_rank(const double *norms, long r, double floor_, double room)
{
    long k = r;
    double tail2 = 0.0;
    while (k > 1 && norms[k - 1] <= floor_ && tail2 + norms[k - 1] * norms[k - 1] <= room * room) {
        tail2 += norms[k - 1] * norms[k - 1];
        --k;
    }
    return k;
}

/* An orthonormal basis X (r x r, ld r) of the column space of the unfolding A (r x c,
 * column-major) = [S_1 .. S_s] (mode 1, r = r1) or [S_1^T .. S_s^T] (mode 2, r = r2),
 * ordered by a column-pivoted Householder QR, A P = X R: the part of A along X[:, k:]
 * has norm |R[k:, :]|, so norms[i] = |R[i, :]| says what dropping direction i removes
 * (rank revealing in practice; what is dropped is measured exactly afterwards anyway).
 * One QR, no iteration: a recompression costs O(s r^3). */
static void mode_basis(view *v, long r1, long r2, int mode, double *X, double *norms)
{
    long cap = v->cap, r = mode == 1 ? r1 : r2, c = v->s * (mode == 1 ? r2 : r1), kmax = r < c ? r : c;
    double *A = v->W1, *cn = v->tmp, *beta = v->R;
    for (long j = 0; j < v->s; ++j)
        for (long a = 0; a < r1; ++a)
            for (long b = 0; b < r2; ++b) {
                double x = v->S[j * cap * cap + b * cap + a];
                if (mode == 1) A[(j * r2 + b) * r + a] = x;
                else A[(j * r1 + a) * r + b] = x;
            }
    for (long j = 0; j < c; ++j) cn[j] = dot(A + j * r, A + j * r, r);
    for (long k = 0; k < kmax; ++k) {
        long piv = k;
        for (long j = k + 1; j < c; ++j)
            if (cn[j] > cn[piv]) piv = j;
        if (piv != k) {
            for (long i = 0; i < r; ++i) {
                double t = A[k * r + i]; A[k * r + i] = A[piv * r + i]; A[piv * r + i] = t;
            }
            double t = cn[k]; cn[k] = cn[piv]; cn[piv] = t;
        }
        double *x = A + k * r + k, nx = sqrt(dot(x, x, r - k));
        double alpha = x[0] > 0 ? -nx : nx;
        x[0] -= alpha; /* v = x - alpha e1 stored in place; H = I - beta v v^T */
        double vv = dot(x, x, r - k);
        beta[k] = vv > 0 ? 2.0 / vv : 0.0;
        for (long j = k + 1; j < c; ++j) {
            double *y = A + j * r + k;
            axpy(y, -beta[k] * dot(x, y, r - k), x, r - k);
            cn[j] = dot(y + 1, y + 1, r - k - 1); /* the rest of column j, exactly */
        }
        norms[k] = alpha * alpha; /* |R[k, :]|^2 = R_kk^2 + the rest of row k */
        for (long j = k + 1; j < c; ++j) norms[k] += A[j * r + k] * A[j * r + k];
    }
    for (long k = 0; k < r; ++k) norms[k] = k < kmax ? sqrt(norms[k]) : 0.0;
    for (long j = 0; j < r; ++j) /* X = H_0 .. H_{kmax-1} I */
        for (long i = 0; i < r; ++i) X[j * r + i] = i == j;
    for (long k = kmax - 1; k >= 0; --k) {
        const double *x = A + k * r + k;
        for (long j = 0; j < r; ++j) {
            double *y = X + j * r + k;
            axpy(y, -beta[k] * dot(x, y, r - k), x, r - k);
        }
    }
}

/* B (n x r) <- B X[:, :k] (X r x r, ld r), through tmp. */
static void rotate_basis(double *B, long n, long r, const double *X, long k, double *tmp)
{
    memset(tmp, 0, sizeof(double) * (size_t)(n * k));
    for (long c = 0; c < k; ++c)
        for (long i = 0; i < r; ++i) axpy(tmp + c * n, X[c * r + i], B + i * n, n);
    memcpy(B, tmp, sizeof(double) * (size_t)(n * k));
    memset(B + n * k, 0, sizeof(double) * (size_t)(n * (r - k)));
}

/* The largest per-output weight error bound now; with the norm projection on, the bound
 * it may turn into (the Frobenius one), so that the budget also holds after it. */
static double error_now(const view *v)
{
    double worst = 0.0, f2 = 0.0;
    for (long j = 0; j < v->s; ++j) {
        worst = v->beta[j] > worst ? v->beta[j] : worst;
        f2 += v->beta[j] * v->beta[j];
    }
    return (v->h[H_MAXNORM] > 0.0 ? sqrt(f2) : worst) + v->h[H_EPSF];
}

static void recompress(view *v)
{
    double *h = v->h;
    long r1 = (long)h[H_R1], r2 = (long)h[H_R2], cap = v->cap, s = v->s;
    double nS2 = 0.0;
    for (long j = 0; j < s; ++j)
        for (long b = 0; b < r2; ++b) nS2 += dot(v->S + j * cap * cap + b * cap, v->S + j * cap * cap + b * cap, r1);
    double budget = h[H_PHIMAX] > 0 ? h[H_TOL] * h[H_REF] / h[H_PHIMAX] : 0.0;
    double room = (0.25 * budget - error_now(v)) / h[H_SCALE]; /* in units of S */
    h[H_RLAST] = r1 + r2;
    if (room <= 0.0) return;
    double *sig1 = v->sig, *sig2 = v->sig + cap, floor_ = h[H_DELTA] * sqrt(nS2);
    mode_basis(v, r1, r2, 1, v->X1, sig1);
    mode_basis(v, r1, r2, 2, v->X2, sig2);
    long k1 = keep_rank(sig1, r1, floor_, 0.5 * room), k2 = keep_rank(sig2, r2, floor_, 0.5 * room);
    if (k1 == r1 && k2 == r2) return;
    /* S'_j = X1^T S_j X2 (k1 x k2); the removed part S_j - X1 S'_j X2^T, explicitly. */
    double e2 = 0.0, *T = v->W1, *G = v->W1 + cap * cap, *Sn = v->W1 + 2 * cap * cap;
    for (long j = 0; j < s; ++j) {
        double *Sj = v->S + j * cap * cap, *Snj = Sn + j * cap * cap;
        for (long c = 0; c < k2; ++c) { /* T = S_j X2 (r1 x k2, ld cap) */
            memset(T + c * cap, 0, sizeof(double) * (size_t)r1);
            for (long b = 0; b < r2; ++b) axpy(T + c * cap, v->X2[c * r2 + b], Sj + b * cap, r1);
        }
        for (long c = 0; c < k2; ++c)
            for (long a = 0; a < k1; ++a) Snj[c * cap + a] = dot(v->X1 + a * r1, T + c * cap, r1);
        for (long c = 0; c < k2; ++c) { /* G = X1 S'_j (r1 x k2) */
            memset(G + c * cap, 0, sizeof(double) * (size_t)r1);
            for (long a = 0; a < k1; ++a) axpy(G + c * cap, Snj[c * cap + a], v->X1 + a * r1, r1);
        }
        for (long b = 0; b < r2; ++b) /* E = S_j - G X2^T */
            for (long a = 0; a < r1; ++a) {
                double g = 0.0;
                for (long c = 0; c < k2; ++c) g += G[c * cap + a] * v->X2[c * r2 + b];
                double e = Sj[b * cap + a] - g;
                e2 += e * e;
            }
    }
    for (long j = 0; j < s; ++j) {
        double *Sj = v->S + j * cap * cap;
        for (long b = 0; b < r2; ++b) memset(Sj + b * cap, 0, sizeof(double) * (size_t)r1);
        for (long c = 0; c < k2; ++c) memcpy(Sj + c * cap, Sn + j * cap * cap + c * cap, sizeof(double) * (size_t)k1);
    }
    rotate_basis(v->U, v->d1, r1, v->X1, k1, v->tmp);
    rotate_basis(v->V, v->d2, r2, v->X2, k2, v->tmp);
    double n2 = 0.0;
    for (long j = 0; j < s; ++j)
        for (long c = 0; c < k2; ++c) n2 += dot(v->S + j * cap * cap + c * cap, v->S + j * cap * cap + c * cap, k1);
    h[H_NORM2] = h[H_SCALE] * h[H_SCALE] * n2;
    h[H_EPSF] += h[H_SCALE] * sqrt(e2);
    h[H_TRUNCATED] += h[H_SCALE] * sqrt(e2);
    h[H_R1] = k1, h[H_R2] = k2, h[H_RLAST] = k1 + k2, h[H_NRECOMP] += 1, h[H_CACHED] = 0.0;
}

/* ---- the adaptive law ------------------------------------------------------------- */

/* Eq. 40 over one sample: W <- (1 - dt sigma) W + dt / Lambda Phi g^T, then the norm
 * projection. Uses the projections of the last cc_lr_output if mu is that sample. */
CC_HOT void cc_lr_update(double *buf, const double *mu, const double *g, double dt)
{
    view v = open_buf(buf);
    double *h = buf;
    long s = v.s, cap = v.cap, r1, r2;
    if (project(&v, mu)) core_out(&v); /* not the sample of the last output */
    r1 = (long)h[H_R1], r2 = (long)h[H_R2];
    double nP = h[H_NP], nQ = h[H_NQ], c[CC_LR_MAX_OUT], cmax = 0.0, cc = 0.0, cw = 0.0;
    double f = h[H_LEAK] > 0 ? 1.0 - dt * h[H_LEAK] : 1.0, fa = fabs(f); /* the error scales with |f| */
    for (long j = 0; j < s; ++j) {
        c[j] = dt / h[H_GAIN] * g[j];
        cmax = fabs(c[j]) > cmax ? fabs(c[j]) : cmax;
        cc += c[j] * c[j], cw += c[j] * v.out[j];
    }
    double a = h[H_RESP], b = h[H_RESQ];
    int ext_p = a > h[H_TAU] * nP && r1 < cap, ext_q = b > h[H_TAU] * nQ && r2 < cap;
    double budget = h[H_PHIMAX] > 0 ? h[H_TOL] * h[H_REF] / h[H_PHIMAX] : 0.0;
    double e = (ext_p ? 0.0 : a) * nQ + nP * (ext_q ? 0.0 : b);
    double grow = h[H_MAXNORM] > 0.0 ? sqrt(cc) * e : cmax * e; /* what this sample adds to error_now */
    int forced = 0;
    if (fa * error_now(&v) + grow > 0.5 * budget && cmax > 0.0) { /* keep the budget: store exactly */
        ext_p = ext_p || (a > FLOOR * nP && r1 < cap);
        ext_q = ext_q || (b > FLOOR * nQ && r2 < cap);
        forced = 1;
    }
    if (ext_p) a = extend(&v, v.rp, v.U, v.p, v.d1, H_R1, a, nP); /* v.rp = P - U p, from project */
    if (ext_q) b = extend(&v, v.rq, v.V, v.q, v.d2, H_R2, b, nQ);
    r1 = (long)h[H_R1], r2 = (long)h[H_R2];
    if (r1 > h[H_R1MAX]) h[H_R1MAX] = r1;
    if (r2 > h[H_R2MAX]) h[H_R2MAX] = r2;
    e = a * nQ + nP * b;
    if (forced && e > 0.0) h[H_SATURATED] += 1; /* a basis is full, or the residual is at rounding level */
    double pp = dot(v.p, v.p, r1), qq = dot(v.q, v.q, r2);
    /* |f W + Phi^ c^T|^2 = f^2 |W|^2 + 2 f c^T W^T Phi^ + |Phi^|^2 |c|^2 */
    h[H_NORM2] = f * f * h[H_NORM2] + 2.0 * f * cw + pp * qq * cc;
    if (h[H_NORM2] < 0.0) h[H_NORM2] = 0.0;
    h[H_SCALE] *= f, h[H_EPSF] *= fa;
    for (long j = 0; j < s; ++j) {
        double *Sj = v.S + j * cap * cap, cj = c[j] / h[H_SCALE];
        v.beta[j] = fa * v.beta[j] + fabs(c[j]) * e;
        for (long k = 0; k < r2; ++k) axpy(Sj + k * cap, cj * v.q[k], v.p, r1);
    }
    if (fabs(h[H_SCALE]) < 1e-150) { /* fold the common factor in before it underflows */
        for (long j = 0; j < s; ++j)
            for (long k = 0; k < r2; ++k)
                for (long i = 0; i < r1; ++i) v.S[j * cap * cap + k * cap + i] *= h[H_SCALE];
        h[H_SCALE] = 1.0;
    }
    double R = h[H_MAXNORM];
    if (R > 0.0) {
        double bF = 0.0;
        for (long j = 0; j < s; ++j) bF += v.beta[j] * v.beta[j];
        bF = sqrt(bF) + h[H_EPSF];
        if (sqrt(h[H_NORM2]) + bF > R) { /* the exact W may be projected: keep the Frobenius bound only */
            memset(v.beta, 0, sizeof(double) * (size_t)s);
            h[H_EPSF] = bF;
        }
        if (h[H_NORM2] > R * R) {
            h[H_SCALE] *= R / sqrt(h[H_NORM2]);
            h[H_NORM2] = R * R;
        }
    }
    h[H_NSAMP] += 1, h[H_CACHED] = 0.0;
    double last = h[H_RLAST], more = last / 2 > 16 ? last / 2 : 16;
    int full = (r1 == cap || r2 == cap) && r1 + r2 > last;
    if (full || (r1 + r2 >= last + more && h[H_NSAMP] - h[H_LASTREC] >= REST)) {
        recompress(&v);
        h[H_LASTREC] = h[H_NSAMP];
    }
}

/* The dense weights W (n^m x s, column-major) = scale * (U S_j V^T) flattened as
 * Phi = P (x) Q orders them: for checks on small networks. */
void cc_lr_dense(double *buf, double *W)
{
    view v = open_buf(buf);
    double *h = buf;
    long r1 = (long)h[H_R1], r2 = (long)h[H_R2], cap = v.cap, n = v.d1 * v.d2;
    for (long j = 0; j < v.s; ++j)
        for (long i1 = 0; i1 < v.d1; ++i1)
            for (long i2 = 0; i2 < v.d2; ++i2) {
                double acc = 0.0;
                for (long a = 0; a < r1; ++a)
                    for (long b = 0; b < r2; ++b)
                        acc += v.U[a * v.d1 + i1] * v.S[j * cap * cap + b * cap + a] * v.V[b * v.d2 + i2];
                W[j * n + i1 * v.d2 + i2] = h[H_SCALE] * acc;
            }
}
