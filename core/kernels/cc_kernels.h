/* part of capture_ctrl_core (core/kernels/cc_kernels.h): the one declaration of the
 * hand-written kernels, included by each of them (so a definition that drifts from its
 * prototype does not compile), by the model library's units that call them and by the
 * exported controllers (`capture-ctrl export-controller` copies it beside them).
 *
 * The loop's structures are written once, as tables (CC_*_FIELDS): the C structs below
 * are expanded from them, cc_*_fields() and cc_*_offsets() report each field's name and
 * offset, and capture_ctrl/compiled_loop.py builds its ctypes mirror from the same tables
 * (it reads this file) and checks every name, offset and size against the compiled library.
 * F(type, name) is a field, A(type, name, count) an array of count fields.
 */
#ifndef CC_KERNELS_H
#define CC_KERNELS_H

#include <stddef.h>

typedef long long cc_int;
typedef int (*cc_generated)(const double **arg, double **res, cc_int *iw, double *w, int mem);

/* One generated function: its address, pointer arrays of its work sizes, its work buffers.
 * res[k] points at the Python wrapper's k-th output buffer. */
#define CC_FUN_FIELDS(F, A) F(cc_generated, f) F(const double **, arg) F(double **, res) F(cc_int *, iw) F(double *, w)

/* The dual form of a network (rfnn.RFNN): its stored terms (arrays of cap columns, live in
 * [start, len)) and numbers, copied from and back into the Python object per chunk. */
#define CC_DUAL_FIELDS(F, A)                                                                                    \
    F(double *, mu) F(double *, c) F(double *, born) F(long, cap) F(long, start) F(long, len)                    \
    F(long, s) /* s outputs */                                                                                  \
    F(double, scale) F(double, log_decay) F(double, norm2) F(double, gain) F(double, leakage)                    \
    F(double, max_norm) F(double, log_prune)

/* A planar robot's loop (cc_loop_run; capture_ctrl.compiled_loop.CompiledLoop). */
#define CC_LOOP_FIELDS(F, A)                                                                                    \
    /* sizes */                                                                                                 \
    F(long, n) F(long, nf) F(long, nx) F(long, nmf) F(long, n_weld) F(long, n_inv) F(long, n_chain_guards)       \
    F(long, n_ctrl_guards) F(long, n_ctrl_out)                                                                  \
    /* plant (eq. 17, the generated step) */                                                                    \
    F(cc_fun, step) F(cc_fun, outputs) F(cc_fun, chain_guards)                                                  \
    F(const double *, p) F(const double *, d)                                                                   \
    F(double, dt) F(double, h_last)                                                                             \
    F(long, n_steps) F(long, n_sub) F(long, n_samp)                                                             \
    F(double, max_condition) F(double, max_closure) F(double, max_position) F(double, max_rate)                 \
    F(double *, x) F(double *, tau) F(double *, h) /* the state [q; qd], the held input, the step's h (1) */     \
    /* sensor: rows of [noise on X (nx); noise on X_dot (nx)], or NULL for an exact one */                      \
    F(const double *, noise) F(long, noise_rows) F(long, noise_used)                                            \
    /* controller: ctrl 0 none, 1 this kernel runs it, 2 Python runs every control period */                    \
    F(long, ctrl) F(long, check_partition) F(long, redundant) F(long, use_rfnn) F(long, identify_at_t_on)       \
    F(double, t_on) F(double, switch_bound) F(double, period)                                                   \
    F(cc_fun, ctrl_model) F(cc_fun, control_law)                                                                \
    F(const double *, p_ctrl) F(const double *, partition) F(const double *, settings)                          \
    F(const double *, q_capture) F(const double *, pd_M) F(const double *, pd_H) /* pd_M: NULL unless pd */     \
    F(const double *, pd_P)                                                                                     \
    F(double, pd_scale) /* pd of a redundant robot: model_scale of its current N_M */                           \
    F(const long *, independent) F(const double *, X0) F(const double *, move)                                  \
    F(double, move_t0) F(double, move_T)                                                                        \
    F(const double *, centres) F(const double *, widths) /* (nx * 2) x nmf, row-major */                        \
    F(double, recurrence) F(double *, mu_prev) F(long, have_prev) F(double *, net)                              \
    F(long, dual) /* the dual form instead */                                                                   \
    F(cc_dual, dnet)                                                                                            \
    /* the terms of the last control period */                                                                  \
    F(double *, u_model) F(double *, u_rfnn) F(double *, u_mu) F(double *, bound)                               \
    F(double, w_norm) F(long, has_terms) F(long, has_bound)                                                     \
    /* recorder: row-major arrays of rows_cap rows */                                                           \
    F(double *, r_t) F(double *, r_q) F(double *, r_qd) F(double *, r_X) F(double *, r_X_dot)                   \
    F(double *, r_X_d) F(double *, r_tau) F(double *, r_closure) F(double *, r_inv) F(double *, r_u_model)       \
    F(double *, r_u_rfnn) F(double *, r_u_mu) F(double *, r_w_norm) F(double *, r_bound)                        \
    F(long, rows_cap) F(long, rows) F(double, last_t)                                                           \
    /* where a call stopped */                                                                                  \
    F(long, stop) F(double, t)

/* A spatial robot's loop (cc_loop3d_run; capture_ctrl.compiled_loop.SpatialLoop). The
 * recorder stays in Python (at the output rate: a chunk ends at a sample). */
#define CC_LOOP3D_FIELDS(F, A)                                                                                  \
    F(long, nq) F(long, nv) F(long, nx) F(long, nmf) /* nx = 12 */                                              \
    F(long, nsub) /* 2 networks of 2 nx / nsub inputs */                                                        \
    F(cc_fun, step) F(cc_fun, task_plant) F(cc_fun, task) F(cc_fun, control_law)                                \
    F(const double *, c) F(const double *, d) F(const double *, ref) F(const double *, ref_ctrl)                \
    F(double, dt) F(double, max_rate) F(double, max_condition) F(double, chart_limit) F(double, period)         \
    F(double, t_on)                                                                                             \
    F(long, n_sub) F(long, ctrl) /* ctrl: 0 none, 1 this kernel */                                              \
    F(double *, x) F(double *, tau) F(double *, h)                                                              \
    F(const double *, noise) F(long, noise_rows) F(long, noise_used)                                            \
    F(const double *, c_ctrl) F(const double *, settings) F(const double *, q_capture)                          \
    F(const double *, frozen) F(const double *, X0) F(const double *, move)                                     \
    F(double, move_t0) F(double, move_T) F(long, use_rfnn)                                                      \
    F(const double *, centres) F(const double *, widths) /* per network: (2 nx / nsub) x nmf */                 \
    F(double, recurrence)                                                                                       \
    A(double *, net, 2) A(double *, mu_prev, 2) A(long, have_prev, 2) F(long, dual) A(cc_dual, dnet, 2)         \
    F(double *, u_model) F(double *, u_rfnn) F(double *, u_mu) F(double *, bound)                               \
    F(double, w_norm) F(long, has_terms) F(long, has_bound)                                                     \
    F(long, stop) F(double, t)

/* A free phase by the error-controlled pair (cc_free_run; capture_ctrl.compiled_loop.FreeKernel,
 * capture_ctrl.loop.free_phase): the generated free_step and dense, the state, the clock's
 * samples still to give (plant step `next`, every n_samp, before i1) and where they go. */
#define CC_FREE_FIELDS(F, A)                                                                                    \
    F(long, nx) F(long, nq) F(long, n_pos) /* n_pos: leading coordinates bounded by max_position */             \
    F(cc_fun, free_step) F(cc_fun, dense) F(cc_fun, guards) /* guards: the plant's, at each step's end */       \
    F(long, n_guards) F(double, max_condition) /* n_guards 0: none (a spatial plant) */                          \
    F(const double *, p) F(const double *, d) F(const double *, tau) F(const double *, tol)                     \
    F(double *, x) F(double *, h_buf) F(double *, theta_buf) /* the state; the step's h and theta (1 each) */   \
    F(double, dt) F(long, n_samp) F(long, next) F(long, i1) F(double, t) F(double, t1) F(double, h)             \
    F(long, after_reject) F(double, max_position) F(double, max_rate) F(double, min_step) F(double, h_max)      \
    F(double, safety) F(double, min_factor) F(double, max_factor) F(double, exponent)                           \
    /* the samples given: times and states (rows of nx), up to s_cap per call */                                \
    F(double *, s_t) F(double *, s_x) F(long, s_cap) F(long, s_len)                                             \
    F(long, max_steps) F(long, accepted) F(long, rejected) F(double, error)

#define CC_FIELD(type, name) type name;
#define CC_ARRAY(type, name, count) type name[count];
typedef struct { CC_FUN_FIELDS(CC_FIELD, CC_ARRAY) } cc_fun;
typedef struct { CC_DUAL_FIELDS(CC_FIELD, CC_ARRAY) } cc_dual;
typedef struct { CC_LOOP_FIELDS(CC_FIELD, CC_ARRAY) } cc_loop;
typedef struct { CC_LOOP3D_FIELDS(CC_FIELD, CC_ARRAY) } cc_loop3d;
typedef struct { CC_FREE_FIELDS(CC_FIELD, CC_ARRAY) } cc_free;
#undef CC_FIELD
#undef CC_ARRAY

/* loop.c: each struct's size, and its fields' offsets in table order into out (an array
 * element's offset per element; the count is returned). */
long cc_loop_size(void);
long cc_loop3d_size(void);
long cc_free_size(void);
long cc_fun_offsets(long *out);
long cc_dual_offsets(long *out);
long cc_loop_offsets(long *out);
long cc_loop3d_offsets(long *out);
long cc_free_offsets(long *out);
/* ... and their names, each followed by a comma ("n,nf,..."). */
const char *cc_fun_fields(void);
const char *cc_dual_fields(void);
const char *cc_loop_fields(void);
const char *cc_loop3d_fields(void);
const char *cc_free_fields(void);

/* loop.c: the results of a chunk: it ran; it stopped before step L->stop (Python runs it);
 * after it (its state failed the check); in it (a generated function failed). */
enum { CC_LOOP_DONE = 0, CC_LOOP_DECLINE = 1, CC_LOOP_STATE = 2, CC_LOOP_ERROR = 3, CC_LOOP_SMALL_STEP = 4,
       CC_LOOP_GUARD = 5 };
int cc_loop_run(cc_loop *L, long i0, long i1);
long cc_loop_record(cc_loop *L, long n, const double *ts, const double *xs);
int cc_loop3d_run(cc_loop3d *L, long k0, long k1);
/* loop.c: a free phase to S->t1 (capture_ctrl.loop.free_phase); DECLINE: a step's samples to
 * record or max_steps were taken (call again); SMALL_STEP: the step fell below min_step; GUARD:
 * the state at a step's end failed the plant's guard (Python raises its error). */
int cc_free_run(cc_free *S);

/* rfnn_lowrank.c: the network at bounded cost (eq. 19-22, 40) */
const char *cc_lr_describe(void);
long cc_lr_size(long m, long n, long s, long cap);
int cc_lr_init(double *buf, long size, long m, long n, long s, long cap, const double *opts);
void cc_lr_output(double *buf, const double *mu, double *out, double *bound);
void cc_lr_update(double *buf, const double *mu, const double *g, double dt);

/* rfnn.c: the dual form's output */
void cc_rfnn_eval(const double *mu_hist, const double *coef, long n_hist, long stride, long m, long n, long s,
                  const double *mu_t, double *out);

/* controller_parts.c: Python's x ** y, the reference X_d(t), the memberships (eq. 19) */
double cc_py_pow(double x, double y);
void cc_quintic(long nx, const double *X0, const double *move, double t0, double T, double t, double *X_d,
                double *X_d_dot, double *X_d_ddot);
void cc_memberships(const double *x, long ny, long nmf, const double *centres, const double *widths, long stride,
                    double recurrence, const double *prev, int have_prev, double *mu);

#endif
