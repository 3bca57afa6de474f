/* part of capture_ctrl_core (core/kernels/loop.c), compiled into the model library by
 * `make generate`.
 *
 * The sample-and-hold loop of a closed-loop run, for a chunk of plant steps. cc_loop_run
 * (a planar robot): the plant's chain guards and generated RK4 step, the sensor's noise
 * (drawn by the Python sensor beforehand, so the stream is the one the Python loop reads),
 * the task-space controller (the generated ctrl_model and control_law, the network kernel
 * rfnn_lowrank.c or the dual form's rfnn.c) and the recorder, which writes the samples into
 * the Python recorder's arrays. cc_loop3d_run (a spatial robot): the same between two
 * output samples, which Python records.
 *
 * capture_ctrl/compiled_loop.py (CompiledLoop, SpatialLoop) owns every buffer, and the
 * state of the controller lives in buffers that the Python controller reads too (the
 * network, its memberships' memory, the held input), so the two loops can hand over at
 * any plant step. The C loop never raises: it stops *before* a step whose handling needs
 * Python (a condition bound over its limit, where Python computes the exact value; a
 * sample whose closure or position guard fails; a partition change; a full store of the
 * dual form; a controller it cannot run), and Python runs that step with the reference
 * code, which raises the run's error with its message. A state that fails its check after
 * a step stops the chunk too.
 *
 * The arithmetic is the Python loop's, operation by operation (the reference and the
 * memberships are controller_parts.c's, which the exported controller calls too), so the
 * two loops give the same trajectory.
 */
#include <math.h>
#include <string.h>

#include "cc_kernels.h"

long cc_loop_size(void) { return (long)sizeof(cc_loop); }

/* The offsets of a table's fields (capture_ctrl.compiled_loop checks its mirror by them). */
#define CC_OFFSET(type, name) out[k++] = (long)offsetof(CC_STRUCT, name);
#define CC_OFFSETS(type, name, count) \
    for (long i = 0; i < (count); ++i) out[k++] = (long)(offsetof(CC_STRUCT, name) + i * sizeof(type));
#define CC_STRUCT cc_fun
long cc_fun_offsets(long *out) { long k = 0; CC_FUN_FIELDS(CC_OFFSET, CC_OFFSETS) return k; }
#undef CC_STRUCT
#define CC_STRUCT cc_dual
long cc_dual_offsets(long *out) { long k = 0; CC_DUAL_FIELDS(CC_OFFSET, CC_OFFSETS) return k; }
#undef CC_STRUCT
#define CC_STRUCT cc_loop
long cc_loop_offsets(long *out) { long k = 0; CC_LOOP_FIELDS(CC_OFFSET, CC_OFFSETS) return k; }
#undef CC_STRUCT
#define CC_STRUCT cc_loop3d
long cc_loop3d_offsets(long *out) { long k = 0; CC_LOOP3D_FIELDS(CC_OFFSET, CC_OFFSETS) return k; }
#undef CC_STRUCT
#define CC_STRUCT cc_free
long cc_free_offsets(long *out) { long k = 0; CC_FREE_FIELDS(CC_OFFSET, CC_OFFSETS) return k; }
#undef CC_STRUCT
#undef CC_OFFSET
#undef CC_OFFSETS

/* The names of a table's fields, each followed by a comma. */
#define CC_NAME(type, name) #name ","
#define CC_NAMES(type, name, count) #name ","
const char *cc_fun_fields(void) { return CC_FUN_FIELDS(CC_NAME, CC_NAMES); }
const char *cc_dual_fields(void) { return CC_DUAL_FIELDS(CC_NAME, CC_NAMES); }
const char *cc_loop_fields(void) { return CC_LOOP_FIELDS(CC_NAME, CC_NAMES); }
const char *cc_loop3d_fields(void) { return CC_LOOP3D_FIELDS(CC_NAME, CC_NAMES); }
const char *cc_free_fields(void) { return CC_FREE_FIELDS(CC_NAME, CC_NAMES); }
#undef CC_NAME
#undef CC_NAMES

static int call(const cc_fun *F) { return F->f(F->arg, F->res, F->iw, F->w, 0); }

/* every entry <= bound (NaN fails, as numpy's max does) */
static int within(const double *g, long n, double bound)
{
    for (long i = 0; i < n; ++i)
        if (!(g[i] <= bound)) return 0;
    return 1;
}

static void reference(const cc_loop *L, double t, double *X_d, double *X_d_dot, double *X_d_ddot)
{
    cc_quintic(L->nx, L->X0, L->move, L->move_t0, L->move_T, t, X_d, X_d_dot, X_d_ddot);
}

/* C = A B, column-major: A (m x k), B (k x n) */
static void matmul(long m, long k, long n, const double *A, const double *B, double *C)
{
    for (long j = 0; j < n; ++j)
        for (long i = 0; i < m; ++i) {
            double acc = 0.0;
            for (long l = 0; l < k; ++l) acc += A[i + m * l] * B[l + k * j];
            C[i + m * j] = acc;
        }
}

/* W^T Phi of the dual form for the memberships mu (ny x nmf): rfnn.RFNN.output. */
static void dual_output(const cc_dual *D, const double *mu, long ny, long nmf, double *out)
{
    cc_rfnn_eval(D->mu + D->start, D->c + D->start, D->len - D->start, D->cap, ny, nmf, D->s, mu, out);
    for (long j = 0; j < D->s; ++j) out[j] *= D->scale;
}

/* rfnn.RFNN.update: eq. 40 on the dual form, one stored term (c = dt / Lambda g); w_phi is
 * this sample's output. The caller has checked that there is room (len < cap). */
static void dual_update(cc_dual *D, const double *mu, long ny, long nmf, const double *g, const double *w_phi,
                        double dt)
{
    const long s = D->s, cap = D->cap;
    double c[s], cw = 0.0, cc = 0.0, phi2 = 1.0;
    for (long j = 0; j < s; ++j) c[j] = dt / D->gain * g[j];
    for (long j = 0; j < s; ++j) cw += c[j] * w_phi[j], cc += c[j] * c[j];
    for (long i = 0; i < ny; ++i) { /* |Phi|^2 of a Kronecker product */
        double r = 0.0;
        for (long j = 0; j < nmf; ++j) r += mu[nmf * i + j] * mu[nmf * i + j];
        phi2 *= r;
    }
    double f = D->leakage != 0.0 ? 1.0 - dt * D->leakage : 1.0;
    double n2 = f * f * D->norm2 + 2 * f * cw + phi2 * cc;
    D->norm2 = n2 < 0.0 ? 0.0 : n2; /* max(n2, 0.0) */
    if (D->leakage != 0.0) {
        D->scale *= f;
        D->log_decay += log(f);
        while (D->start < D->len && D->log_decay - D->born[D->start] < D->log_prune) D->start++;
    }
    if (D->scale < 1e-150) { /* fold the common factor in before it underflows */
        for (long j = 0; j < s; ++j)
            for (long k = D->start; k < D->len; ++k) D->c[j * cap + k] *= D->scale;
        D->scale = 1.0;
    }
    for (long r = 0; r < ny * nmf; ++r) D->mu[r * cap + D->len] = mu[r];
    for (long j = 0; j < s; ++j) D->c[j * cap + D->len] = c[j] / D->scale;
    D->born[D->len] = D->log_decay;
    D->len++;
    if (D->max_norm != 0.0 && D->norm2 > cc_py_pow(D->max_norm, 2)) {
        D->scale *= D->max_norm / sqrt(D->norm2);
        D->norm2 = cc_py_pow(D->max_norm, 2);
    }
}

/* One period of controller.Controller.step in the robot's own partition. X, X_dot: the
 * plant's output at x. Returns 0; 1 (nothing changed) when Python must run it; 2 when a
 * generated function failed. */
static int control(cc_loop *L, double t, const double *x, const double *X, const double *X_dot)
{
    const long n = L->n, nf = L->nf, nx = L->nx, ny = 2 * L->nx, nmf = L->nmf;
    double qfd[nf], X_d[nx], X_d_dot[nx], X_d_ddot[nx], Xm[nx], Xm_dot[nx], err[ny], mu[ny * nmf], w_phi[nf],
        e_null[nf];
    const cc_fun *M = &L->ctrl_model, *U = &L->control_law;
    for (long i = 0; i < nf; ++i) qfd[i] = x[n + L->independent[i]];
    M->arg[0] = x, M->arg[1] = qfd, M->arg[2] = L->partition, M->arg[3] = L->p_ctrl;
    if (call(M)) return 2;
    const double *Omega = M->res[L->n_ctrl_out - 2], *guards = M->res[L->n_ctrl_out - 1];
    if (L->check_partition && !(guards[0] <= L->switch_bound)) return 1; /* Python picks other dependent joints */
    if (!within(guards, L->n_ctrl_guards, L->max_condition)) return 1;   /* Python computes the exact value */
    if (L->noise && L->noise_used >= L->noise_rows) return 1;
    if (L->use_rfnn && L->dual && L->dnet.len == L->dnet.cap) return 1; /* Python makes room */
    const double *noise = L->noise ? L->noise + ny * L->noise_used : NULL; /* Sensor.measure's row */
    reference(L, t, X_d, X_d_dot, X_d_ddot);
    for (long i = 0; i < nx; ++i) {
        Xm[i] = X[i], Xm_dot[i] = X_dot[i];
        if (noise) Xm[i] += noise[i], Xm_dot[i] += noise[nx + i];
        err[i] = X_d[i] - Xm[i]; /* Y = [e; e_dot] (eq. 36) */
        err[nx + i] = X_d_dot[i] - Xm_dot[i];
    }
    if (L->use_rfnn) { /* memberships, W^T Phi (eq. 22) */
        cc_memberships(err, ny, nmf, L->centres, L->widths, nmf, L->recurrence, L->mu_prev, (int)L->have_prev, mu);
        if (L->dual)
            dual_output(&L->dnet, mu, ny, nmf, w_phi);
        else
            cc_lr_output(L->net, mu, w_phi, L->bound);
    } else {
        memset(w_phi, 0, sizeof w_phi);
    }
    const double *mats[4] = {M->res[2], M->res[3], M->res[4], M->res[5]}; /* M_X, H_X (or h_X, M_X^#, N_M) */
    double task[nf * nf], pd_M[nf * nx], N_M[nf * nf];
    if (L->pd_M && L->redundant) { /* the frozen gains projected on this state's task and null spaces */
        matmul(nf, nx, nf, M->res[2], M->res[4], task); /* M_X M_X^# */
        matmul(nf, nf, nx, task, L->pd_M, pd_M);
        for (long i = 0; i < nf * nf; ++i) N_M[i] = L->pd_scale * M->res[5][i];
        mats[0] = pd_M, mats[1] = L->pd_H, mats[2] = L->pd_P, mats[3] = N_M;
        memset(X_d_ddot, 0, sizeof X_d_ddot);
    } else if (L->pd_M) { /* pd: the matrices frozen at the capture pose, no feed-forward */
        mats[0] = L->pd_M, mats[1] = L->pd_H;
        memset(X_d_ddot, 0, sizeof X_d_ddot);
    }
    int a = 0;
    for (int k = 0; k < (L->redundant ? 4 : 2); ++k) U->arg[a++] = mats[k];
    U->arg[a++] = Omega;
    if (L->redundant) {
        for (long i = 0; i < nf; ++i) {
            long j = L->independent[i];
            double e = x[j] - L->q_capture[j];
            e_null[i] = i >= 3 ? atan2(sin(e), cos(e)) : e; /* joint angles modulo 2 pi */
        }
        U->arg[a++] = err, U->arg[a++] = X_d_ddot, U->arg[a++] = w_phi, U->arg[a++] = e_null, U->arg[a++] = qfd;
    } else {
        U->arg[a++] = Xm_dot, U->arg[a++] = err, U->arg[a++] = X_d_ddot, U->arg[a++] = w_phi;
    }
    U->arg[a++] = L->settings;
    if (call(U)) return 2;
    if (noise) L->noise_used++;
    if (L->use_rfnn) { /* eq. 40 */
        if (L->dual)
            dual_update(&L->dnet, mu, ny, nmf, U->res[3], w_phi, L->period);
        else
            cc_lr_update(L->net, mu, U->res[3], L->period);
        memcpy(L->mu_prev, mu, sizeof mu);
        L->have_prev = 1;
    }
    memcpy(L->tau, U->res[0], sizeof(double) * n);
    memcpy(L->u_model, U->res[1], sizeof(double) * nf);
    memcpy(L->u_mu, U->res[2], sizeof(double) * nf);
    memcpy(L->u_rfnn, w_phi, sizeof w_phi);
    L->w_norm = !L->use_rfnn ? 0.0 : L->dual ? sqrt(L->dnet.norm2) : sqrt(L->net[20]); /* the kernel's H_NORM2 */
    L->has_terms = 1, L->has_bound = L->use_rfnn && !L->dual;
    return 0;
}

/* The sample at t (simulate._Recorder.add, after its guards passed). */
static void record(cc_loop *L, double t, const double *x, const double *X, const double *X_dot, double closure,
                   const double *inv)
{
    const long n = L->n, nf = L->nf, nx = L->nx, k = L->rows;
    L->r_t[k] = t;
    memcpy(L->r_q + n * k, x, sizeof(double) * n);
    memcpy(L->r_qd + n * k, x + n, sizeof(double) * n);
    memcpy(L->r_X + nx * k, X, sizeof(double) * nx);
    memcpy(L->r_X_dot + nx * k, X_dot, sizeof(double) * nx);
    memcpy(L->r_tau + n * k, L->tau, sizeof(double) * n);
    reference(L, t, L->r_X_d + nx * k, NULL, NULL);
    L->r_closure[k] = closure;
    memcpy(L->r_inv + L->n_inv * k, inv, sizeof(double) * L->n_inv);
    if (L->has_terms) {
        memcpy(L->r_u_model + nf * k, L->u_model, sizeof(double) * nf);
        memcpy(L->r_u_rfnn + nf * k, L->u_rfnn, sizeof(double) * nf);
        memcpy(L->r_u_mu + nf * k, L->u_mu, sizeof(double) * nf);
        L->r_w_norm[k] = L->w_norm;
        if (L->has_bound) memcpy(L->r_bound + nf * k, L->bound, sizeof(double) * nf);
    }
    L->rows = k + 1, L->last_t = t;
}

/* Samples of a free phase (ts, xs: n rows of 2n) into the recorder, as cc_loop_run records
 * them: the outputs and their guards first. Returns how many were
 * recorded: fewer than n when a sample fails a guard (Python records it, raising) or the
 * recorder is full, -1 when a generated function failed. */
long cc_loop_record(cc_loop *L, long n, const double *ts, const double *xs)
{
    const cc_fun *O = &L->outputs;
    for (long k = 0; k < n; ++k) {
        const double *x = xs + 2 * L->n * k;
        if (L->rows >= L->rows_cap) return k;
        O->arg[0] = x, O->arg[1] = x + L->n, O->arg[2] = L->p;
        if (call(O)) return -1;
        double closure = 0.0;
        for (long j = 0; j < L->n_weld; ++j) closure += O->res[2][j] * O->res[2][j];
        closure = sqrt(closure);
        const double *X = O->res[0];
        if (!(closure <= L->max_closure) || !(fmax(fabs(X[3]), fabs(X[4])) <= L->max_position)) return k;
        record(L, ts[k], x, X, O->res[1], closure, O->res[3]);
    }
    return n;
}

/* simulate._check_state: 1 when the state is not finite or leaves its bounds */
static int bad_state(const cc_loop *L, const double *x)
{
    const long n = L->n;
    for (long i = 0; i < 2 * n; ++i)
        if (!isfinite(x[i])) return 1;
    if (fmax(fabs(x[0]), fabs(x[1])) > L->max_position) return 1;
    for (long i = 0; i < n; ++i)
        if (fabs(x[n + i]) > L->max_rate) return 1;
    return 0;
}

/* Plant steps i0 .. i1 - 1 (simulate._loop's iterations). Returns CC_LOOP_DONE, or stops
 * with L->stop = the step: CC_LOOP_DECLINE before it (Python runs it), CC_LOOP_STATE after
 * it (its state failed the check), CC_LOOP_ERROR in it (a generated function failed).
 * L->t is the time of the state in L->x. */
int cc_loop_run(cc_loop *L, long i0, long i1)
{
    const long n = L->n;
    const cc_fun *S = &L->step, *O = &L->outputs, *G = &L->chain_guards;
    for (long i = i0; i < i1; ++i) {
        const double t = i * L->dt;
        const int period = i % L->n_sub == 0, sample = i % L->n_samp == 0;
        const int active = period && (L->ctrl || L->identify_at_t_on) && t >= L->t_on - 1e-12;
        L->stop = i;
        if (period) {
            G->arg[0] = L->x, G->arg[1] = L->p;
            if (call(G) || !within(G->res[0], L->n_chain_guards, L->max_condition)) return CC_LOOP_DECLINE;
            if (active && (L->ctrl == 2 || L->identify_at_t_on)) return CC_LOOP_DECLINE;
        }
        if (sample && L->rows >= L->rows_cap) return CC_LOOP_DECLINE;
        double X[L->nx], X_dot[L->nx], closure = 0.0;
        const double *inv = NULL;
        if (active || sample) {
            O->arg[0] = L->x, O->arg[1] = L->x + n, O->arg[2] = L->p;
            if (call(O)) return CC_LOOP_ERROR;
            memcpy(X, O->res[0], sizeof X), memcpy(X_dot, O->res[1], sizeof X_dot);
            inv = O->res[3];
        }
        if (sample) { /* _Recorder.add's guards, read before anything of this step is done */
            const double *weld = O->res[2];
            for (long k = 0; k < L->n_weld; ++k) closure += weld[k] * weld[k];
            closure = sqrt(closure);
            if (!(closure <= L->max_closure) || !(fmax(fabs(X[3]), fabs(X[4])) <= L->max_position))
                return CC_LOOP_DECLINE;
        }
        const int c = active ? control(L, t, L->x, X, X_dot) : 0;
        if (c) return c == 1 ? CC_LOOP_DECLINE : CC_LOOP_ERROR;
        if (sample) record(L, t, L->x, X, X_dot, closure, inv);
        const double h = i == L->n_steps ? L->h_last : L->dt;
        L->h[0] = h;
        S->arg[0] = L->x, S->arg[1] = L->tau, S->arg[2] = L->p, S->arg[3] = L->h, S->arg[4] = L->d;
        if (call(S)) return CC_LOOP_ERROR;
        memcpy(L->x, S->res[0], sizeof(double) * 2 * n);
        L->t = i == L->n_steps ? t + h : (i + 1) * L->dt; /* capture_ctrl.loop.reference_step's clock */
        if (bad_state(L, L->x)) return CC_LOOP_STATE;
    }
    return CC_LOOP_DONE;
}

/* ---- a spatial robot (simulate3d.simulate_spatial, controller3d.SpatialController) ---- */

long cc_loop3d_size(void) { return (long)sizeof(cc_loop3d); }

/* One period of SpatialController.step; 0, 1 (Python runs it), 2 (a generated function failed). */
static int control3d(cc_loop3d *L, double t)
{
    const long nq = L->nq, nv = L->nv, nx = L->nx, nmf = L->nmf, half = nx / L->nsub, nin = 2 * half;
    double X_d[nx], X_d_dot[nx], X_d_ddot[nx], err[2 * nx], w_phi[nx], e_null[nv], xin[nin], mu[2][nin * nmf];
    const cc_fun *P = &L->task_plant, *T = &L->task, *U = &L->control_law;
    if (L->noise && L->noise_used >= L->noise_rows) return 1;
    for (long s = 0; L->use_rfnn && L->dual && s < L->nsub; ++s)
        if (L->dnet[s].len == L->dnet[s].cap) return 1; /* Python makes room */
    P->arg[0] = L->x, P->arg[1] = L->x + nq, P->arg[2] = L->ref, P->arg[3] = L->c; /* the measured output */
    if (call(P)) return 2;
    double Xm[nx], Xm_dot[nx];
    const double *noise = L->noise ? L->noise + 2 * nx * L->noise_used : NULL;
    for (long i = 0; i < nx; ++i) {
        Xm[i] = P->res[0][i], Xm_dot[i] = P->res[1][i];
        if (noise) Xm[i] += noise[i], Xm_dot[i] += noise[nx + i];
    }
    T->arg[0] = L->x, T->arg[1] = L->x + nq, T->arg[2] = L->ref_ctrl, T->arg[3] = L->c_ctrl; /* the controller's model */
    if (call(T)) return 2;
    const double *cos_half = T->res[4];
    if (!(fmin(cos_half[0], cos_half[1]) > L->chart_limit)) return 1; /* Python names the body and angle */
    cc_quintic(nx, L->X0, L->move, L->move_t0, L->move_T, t, X_d, X_d_dot, X_d_ddot);
    for (long i = 0; i < nx; ++i) err[i] = X_d[i] - Xm[i], err[nx + i] = X_d_dot[i] - Xm_dot[i];
    if (L->use_rfnn)
        for (long s = 0; s < L->nsub; ++s) { /* [e; e_dot] of the subsystem's outputs */
            for (long i = 0; i < half; ++i) xin[i] = err[s * half + i], xin[half + i] = err[nx + s * half + i];
            cc_memberships(xin, nin, nmf, L->centres, L->widths, nmf, L->recurrence, L->mu_prev[s], (int)L->have_prev[s],
                           mu[s]);
            if (L->dual)
                dual_output(&L->dnet[s], mu[s], nin, nmf, w_phi + s * half);
            else
                cc_lr_output(L->net[s], mu[s], w_phi + s * half, L->bound + s * half);
        }
    else
        memset(w_phi, 0, sizeof w_phi);
    memset(e_null, 0, sizeof e_null);
    for (long i = 6; i < nv; ++i) {
        double e = L->x[i + 1] - L->q_capture[i + 1]; /* joint angles follow the base's 7 coordinates */
        e_null[i] = atan2(sin(e), cos(e));
    }
    const double *in[13] = {T->res[5], T->res[6], T->res[7], T->res[8], T->res[2], T->res[3], err, X_d_ddot, w_phi,
                            e_null, L->x + nq, L->frozen, L->settings};
    for (int a = 0; a < 13; ++a) U->arg[a] = in[a];
    if (call(U)) return 2;
    if (!(U->res[5][0] <= L->max_condition)) return 1; /* an upper bound: Python computes the exact value */
    if (noise) L->noise_used++;
    double w2 = 0.0;
    for (long s = 0; L->use_rfnn && s < L->nsub; ++s) {
        if (L->dual) /* eq. 40 */
            dual_update(&L->dnet[s], mu[s], nin, nmf, U->res[3] + s * half, w_phi + s * half, L->period);
        else
            cc_lr_update(L->net[s], mu[s], U->res[3] + s * half, L->period);
        memcpy(L->mu_prev[s], mu[s], sizeof mu[s]);
        L->have_prev[s] = 1;
        w2 += cc_py_pow(sqrt(L->dual ? L->dnet[s].norm2 : L->net[s][20]), 2); /* sum(net.weight_norm() ** 2) */
    }
    memcpy(L->tau, U->res[0], sizeof(double) * nv);
    memcpy(L->u_model, U->res[1], sizeof(double) * nx);
    memcpy(L->u_mu, U->res[2], sizeof(double) * nx);
    memcpy(L->u_rfnn, w_phi, sizeof w_phi);
    L->w_norm = L->use_rfnn ? sqrt(w2) : 0.0;
    L->has_terms = 1, L->has_bound = L->use_rfnn && !L->dual;
    return 0;
}

/* Plant steps k0 .. k1 - 1 of simulate_spatial's loop; results as cc_loop_run's. */
int cc_loop3d_run(cc_loop3d *L, long k0, long k1)
{
    const long nq = L->nq, nv = L->nv;
    const cc_fun *S = &L->step;
    for (long k = k0; k < k1; ++k) {
        const double t = k * L->dt;
        L->stop = k;
        if (L->ctrl && k % L->n_sub == 0 && t >= L->t_on - 1e-12) {
            int c = control3d(L, t);
            if (c) return c == 1 ? CC_LOOP_DECLINE : CC_LOOP_ERROR;
        }
        L->h[0] = L->dt;
        S->arg[0] = L->x, S->arg[1] = L->tau, S->arg[2] = L->c, S->arg[3] = L->h, S->arg[4] = L->d;
        if (call(S)) return CC_LOOP_ERROR;
        memcpy(L->x, S->res[0], sizeof(double) * (nq + nv));
        L->t = (k + 1) * L->dt;
        for (long i = 0; i < nq + nv; ++i)
            if (!isfinite(L->x[i])) return CC_LOOP_STATE;
        for (long i = 0; i < nv; ++i)
            if (fabs(L->x[nq + i]) > L->max_rate) return CC_LOOP_STATE;
    }
    return CC_LOOP_DONE;
}

/* ---- a free phase by the error-controlled pair (either dimension) ---- */

long cc_free_size(void) { return (long)sizeof(cc_free); }

/* capture_ctrl.loop.next_step_size, operation by operation */
static double next_step(const cc_free *S, double h, double error, int accepted)
{
    if (accepted) {
        double f = error == 0.0 ? S->max_factor : fmin(S->max_factor, S->safety * cc_py_pow(error, S->exponent));
        return h * (S->after_reject ? fmin(1.0, f) : f);
    }
    double f = S->safety * cc_py_pow(error, S->exponent);
    return h * (f > S->min_factor ? f : S->min_factor);
}

/* Plant._check_state / _SpatialPlant.check: 1 when x is not finite or leaves its bounds */
static int free_bad_state(const cc_free *S, const double *x)
{
    for (long i = 0; i < S->nx; ++i)
        if (!isfinite(x[i])) return 1;
    for (long i = 0; i < S->n_pos; ++i)
        if (fabs(x[i]) > S->max_position) return 1;
    for (long i = S->nq; i < S->nx; ++i)
        if (fabs(x[i]) > S->max_rate) return 1;
    return 0;
}

/* capture_ctrl.loop.free_phase from S->t, to the end of the first accepted step that has
 * samples (in s_t, s_x: the caller records them, then calls again) or of the phase. */
int cc_free_run(cc_free *S)
{
    const cc_fun *P = &S->free_step, *Q = &S->dense;
    const long nx = S->nx;
    S->s_len = 0;
    for (long k = 0; k < S->max_steps && S->t < S->t1; ++k) {
        double h = fmin(S->h, S->h_max);
        const int last = h >= S->t1 - S->t;
        if (last) h = S->t1 - S->t;
        S->h_buf[0] = h;
        P->arg[0] = S->x, P->arg[1] = S->tau, P->arg[2] = S->p, P->arg[3] = S->h_buf, P->arg[4] = S->d,
        P->arg[5] = S->tol;
        if (call(P)) return CC_LOOP_ERROR;
        const double error = P->res[1][0];
        S->error = error;
        if (!(error <= 1.0)) {
            S->rejected++;
            S->h = next_step(S, h, error, 0), S->after_reject = 1;
            if (S->h < S->min_step) return CC_LOOP_SMALL_STEP;
            continue;
        }
        const double t_new = last ? S->t1 : S->t + h;
        long pending = 0; /* samples in this step (a call hands over one accepted step's) */
        for (long i = S->next; i < S->i1 && i * S->dt < t_new; i += S->n_samp) pending++;
        if (pending > S->s_cap) return CC_LOOP_ERROR; /* h_max keeps a step's samples below s_cap */
        for (; S->next < S->i1 && S->next * S->dt < t_new; S->next += S->n_samp) {
            const double ts = S->next * S->dt;
            S->theta_buf[0] = (ts - S->t) / h;
            Q->arg[0] = S->x, Q->arg[1] = P->res[2], Q->arg[2] = S->theta_buf;
            if (call(Q)) return CC_LOOP_ERROR;
            S->s_t[S->s_len] = ts;
            memcpy(S->s_x + nx * S->s_len, Q->res[0], sizeof(double) * nx);
            S->s_len++;
        }
        S->accepted++;
        S->t = t_new;
        memcpy(S->x, P->res[0], sizeof(double) * nx);
        if (free_bad_state(S, S->x)) return CC_LOOP_STATE;
        if (S->n_guards) {
            const cc_fun *G = &S->guards;
            G->arg[0] = S->x, G->arg[1] = S->p;
            if (call(G)) return CC_LOOP_ERROR;
            if (!within(G->res[0], S->n_guards, S->max_condition)) return CC_LOOP_GUARD;
        }
        S->h = next_step(S, h, error, 1), S->after_reject = 0;
        if (S->s_len) return S->t < S->t1 ? CC_LOOP_DECLINE : CC_LOOP_DONE; /* the caller records them first */
    }
    return S->t < S->t1 ? CC_LOOP_DECLINE : CC_LOOP_DONE;
}
