/* capture_controller.c: one control period of capture_ctrl's controller (see the header).
 * Written by `capture-ctrl export-controller` from src/capture_ctrl/export_c/; the model
 * functions (model_*.c) and the network (rfnn_lowrank.c) are copied beside it. */
#include <math.h>
#include <string.h>

#include "capture_controller.h"
#include "cc_kernels.h" /* the kernels' one declaration (rfnn_lowrank.c, controller_parts.c) */

typedef long long int casadi_int;
int cc_ctrl_model(const double **arg, double **res, casadi_int *iw, double *w, int mem);
int cc_ctrl_model_work(casadi_int *sz_arg, casadi_int *sz_res, casadi_int *sz_iw, casadi_int *sz_w);
int cc_control_law(const double **arg, double **res, casadi_int *iw, double *w, int mem);
int cc_control_law_work(casadi_int *sz_arg, casadi_int *sz_res, casadi_int *sz_iw, casadi_int *sz_w);

static int fits(int (*work)(casadi_int *, casadi_int *, casadi_int *, casadi_int *))
{
    casadi_int a, r, iw, w;
    return work(&a, &r, &iw, &w) == 0 && a <= CC_ARG_SIZE && r <= CC_RES_SIZE && iw <= CC_IW_SIZE && w <= CC_W_SIZE;
}

int cc_controller_reset(cc_controller *c)
{
    const cc_controller_config *k = &c->cfg;
    double opts[6] = {k->tolerance, k->tolerance / 10, k->tolerance / 1000, k->Lambda, k->leakage, k->max_norm};
    c->have_prev = 0;
    return cc_lr_init(c->net, CC_NET_SIZE, CC_NY, CC_NMF, CC_NF, CC_NET_CAP, opts) ? CC_BAD_CONFIG : CC_OK;
}

int cc_controller_init(cc_controller *c, const cc_controller_config *cfg)
{
    memset(c, 0, sizeof *c);
    c->cfg = *cfg;
    CC_PACK_SETTINGS(&cfg->settings, c->settings);
    for (int i = 0; i < CC_NF; ++i)
        if (cfg->independent[i] < 0 || cfg->independent[i] >= CC_N) return CC_BAD_CONFIG;
    if (!fits(cc_ctrl_model_work) || !fits(cc_control_law_work)) return CC_BAD_CONFIG;
    if (cc_lr_size(CC_NY, CC_NMF, CC_NF, CC_NET_CAP) > CC_NET_SIZE) return CC_BAD_CONFIG;
    if (!(cfg->period > 0) || !(cfg->Lambda > 0) || !(cfg->tolerance > 0 && cfg->tolerance < 1)) return CC_BAD_CONFIG;
    for (int j = 0; j < CC_NMF; ++j)
        if (!(cfg->widths[j] > 0)) return CC_BAD_CONFIG;
    return cc_controller_reset(c);
}

int cc_controller_step(cc_controller *c, double t, const double *q, const double *qfd, const double *X,
                       const double *X_dot, double *tau)
{
    const cc_controller_config *k = &c->cfg;
    double X_d[CC_NX], X_d_dot[CC_NX], mu[CC_NY * CC_NMF];
    /* the model of eq. 34 at the measured state: M_X, H_X (eq. 31), Omega (eq. 25), guards */
    c->arg[0] = q, c->arg[1] = qfd, c->arg[2] = k->partition, c->arg[3] = k->p;
    c->res[0] = c->X, c->res[1] = c->X_dot, c->res[2] = c->M_X, c->res[3] = c->H_X;
#if CC_REDUNDANT /* M_X (CC_NF x CC_NX), h_X, M_X_pinv, N_M: eq. 31 through the dynamically consistent inverse */
    c->res[4] = c->M_X_pinv, c->res[5] = c->N_M, c->res[6] = c->Omega, c->res[7] = c->guards;
#else
    c->res[4] = c->Omega, c->res[5] = c->guards;
#endif
    if (cc_ctrl_model(c->arg, c->res, c->iw, c->w, 0)) return CC_MODEL_ERROR;
    c->guard_max = 0.0;
    for (int i = 0; i < CC_NG; ++i) c->guard_max = c->guards[i] > c->guard_max ? c->guards[i] : c->guard_max;
    if (!(c->guard_max <= k->max_condition)) { /* a bound: NaN also stops */
        for (int i = 0; i < CC_N; ++i) tau[i] = 0.0;
        return CC_ILL_CONDITIONED;
    }
    cc_quintic(CC_NX, k->X0, k->move, k->move_t0, k->move_T, t, X_d, X_d_dot, c->X_d_ddot); /* X_d(t) */
    for (int i = 0; i < CC_NX; ++i) { /* Y = [e; e_dot] (eq. 36) */
        c->err[i] = X_d[i] - X[i];
        c->err[CC_NX + i] = X_d_dot[i] - X_dot[i];
    }
    if (k->use_rfnn) { /* memberships (eq. 19, recurrent reading) and W^T Phi (eq. 22) */
        cc_memberships(c->err, CC_NY, CC_NMF, k->centres, k->widths, 0, k->recurrence, c->mu_prev, c->have_prev, mu);
        memcpy(c->mu_prev, mu, sizeof mu);
        c->have_prev = 1;
        cc_lr_output(c->net, mu, c->w_phi, c->bound);
    } else {
        memset(c->w_phi, 0, sizeof c->w_phi);
    }
    /* eq. 34 with eq. 38, distributed by eq. 25 and 47 */
#if CC_REDUNDANT /* the null-space term pulls the independent coordinates toward the capture posture */
    for (int i = 0; i < CC_NF; ++i) {
        int j = k->independent[i];
        double e = q[j] - k->q_capture[j];
        c->e_null[i] = j >= 3 ? atan2(sin(e), cos(e)) : e; /* joint angles modulo 2 pi */
    }
    c->arg[0] = c->M_X, c->arg[1] = c->H_X, c->arg[2] = c->M_X_pinv, c->arg[3] = c->N_M, c->arg[4] = c->Omega;
    c->arg[5] = c->err, c->arg[6] = c->X_d_ddot, c->arg[7] = c->w_phi, c->arg[8] = c->e_null, c->arg[9] = qfd;
    c->arg[10] = c->settings;
#else
    c->arg[0] = c->M_X, c->arg[1] = c->H_X, c->arg[2] = c->Omega, c->arg[3] = X_dot, c->arg[4] = c->err;
    c->arg[5] = c->X_d_ddot, c->arg[6] = c->w_phi, c->arg[7] = c->settings;
#endif
    c->res[0] = c->tau, c->res[1] = c->u_model, c->res[2] = c->u_mu, c->res[3] = c->g;
    if (cc_control_law(c->arg, c->res, c->iw, c->w, 0)) return CC_MODEL_ERROR;
    if (k->use_rfnn) cc_lr_update(c->net, mu, c->g, k->period); /* eq. 40 */
    memcpy(tau, c->tau, sizeof c->tau);
    return CC_OK;
}
