/* capture_controller.c: one control period of capture_ctrl's controller for a spatial robot
 * (see the header). Written by `capture-ctrl export-controller` from
 * src/capture_ctrl/export_c/spatial/; the model functions (model_*.c) and the network
 * (rfnn_lowrank.c) are copied beside it. The steps are those of
 * capture_ctrl.controller3d.SpatialController.step. */
#include <math.h>
#include <string.h>

#include "capture_controller.h"
#include "cc_kernels.h" /* the kernels' one declaration (rfnn_lowrank.c, controller_parts.c) */

typedef long long int casadi_int;
int cc_task(const double **arg, double **res, casadi_int *iw, double *w, int mem);
int cc_task_work(casadi_int *sz_arg, casadi_int *sz_res, casadi_int *sz_iw, casadi_int *sz_w);
int cc_control_law(const double **arg, double **res, casadi_int *iw, double *w, int mem);
int cc_control_law_work(casadi_int *sz_arg, casadi_int *sz_res, casadi_int *sz_iw, casadi_int *sz_w);

#define CC_NSUBOUT (CC_NX / CC_NSUB) /* outputs of one subsystem's network: its pose's 6 */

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
    for (int s = 0; s < CC_NSUB; ++s)
        if (cc_lr_init(c->net[s], CC_NET_SIZE, CC_NY, CC_NMF, CC_NSUBOUT, CC_NET_CAP, opts)) return CC_BAD_CONFIG;
    return CC_OK;
}

int cc_controller_init(cc_controller *c, const cc_controller_config *cfg)
{
    memset(c, 0, sizeof *c);
    c->cfg = *cfg;
    CC_PACK_SETTINGS(&cfg->settings, c->settings);
    if (!fits(cc_task_work) || !fits(cc_control_law_work)) return CC_BAD_CONFIG;
    if (cc_lr_size(CC_NY, CC_NMF, CC_NSUBOUT, CC_NET_CAP) > CC_NET_SIZE) return CC_BAD_CONFIG;
    if (!(cfg->period > 0) || !(cfg->Lambda > 0) || !(cfg->tolerance > 0 && cfg->tolerance < 1)) return CC_BAD_CONFIG;
    for (int j = 0; j < CC_NMF; ++j)
        if (!(cfg->widths[j] > 0)) return CC_BAD_CONFIG;
    return cc_controller_reset(c);
}

int cc_controller_step(cc_controller *c, double t, const double *q, const double *v, const double *X,
                       const double *X_dot, double *tau)
{
    const cc_controller_config *k = &c->cfg;
    double X_d[CC_NX], X_d_dot[CC_NX], mu[CC_NSUB][CC_NY * CC_NMF];
    /* the model of eq. 31 at the measured state: the task's Jacobian and drift, the welded system */
    c->arg[0] = q, c->arg[1] = v, c->arg[2] = k->ref, c->arg[3] = k->c;
    c->res[0] = c->X_m, c->res[1] = c->X_dot_m, c->res[2] = c->J_X, c->res[3] = c->dX, c->res[4] = c->cos_half;
    c->res[5] = c->M_t, c->res[6] = c->h_t, c->res[7] = c->N, c->res[8] = c->a_p;
    if (cc_task(c->arg, c->res, c->iw, c->w, 0)) return CC_MODEL_ERROR;
    if (!(c->cos_half[0] > k->chart_limit && c->cos_half[1] > k->chart_limit)) goto ill; /* NaN also stops */
    cc_quintic(CC_NX, k->X0, k->move, k->move_t0, k->move_T, t, X_d, X_d_dot, c->X_d_ddot); /* X_d(t) */
    for (int i = 0; i < CC_NX; ++i) { /* Y = [e; e_dot] (eq. 36) */
        c->err[i] = X_d[i] - X[i];
        c->err[CC_NX + i] = X_d_dot[i] - X_dot[i];
    }
    memset(c->w_phi, 0, sizeof c->w_phi);
    if (k->use_rfnn) /* per subsystem: inputs [e; e_dot] of its outputs (eq. 19, recurrent reading), W^T Phi (eq. 22) */
        for (int s = 0; s < CC_NSUB; ++s) {
            double in[CC_NY];
            for (int i = 0; i < CC_NY; ++i)
                in[i] = c->err[i < CC_NSUBOUT ? s * CC_NSUBOUT + i : CC_NX + s * CC_NSUBOUT + i - CC_NSUBOUT];
            cc_memberships(in, CC_NY, CC_NMF, k->centres, k->widths, 0, k->recurrence, c->mu_prev[s], c->have_prev,
                           mu[s]);
            memcpy(c->mu_prev[s], mu[s], sizeof mu[s]);
            cc_lr_output(c->net[s], mu[s], c->w_phi + s * CC_NSUBOUT, c->bound + s * CC_NSUBOUT);
        }
    c->have_prev = 1;
    for (int i = 0; i < CC_NV; ++i) c->e_null[i] = 0.0;
    for (int i = 7; i < CC_NQ; ++i) { /* joint angles modulo 2 pi */
        double e = q[i] - k->q_capture[i];
        c->e_null[i - 1] = atan2(sin(e), cos(e));
    }
    /* eq. 31, 34 with eq. 38, distributed by eq. 47 */
    c->arg[0] = c->M_t, c->arg[1] = c->h_t, c->arg[2] = c->N, c->arg[3] = c->a_p, c->arg[4] = c->J_X;
    c->arg[5] = c->dX, c->arg[6] = c->err, c->arg[7] = c->X_d_ddot, c->arg[8] = c->w_phi, c->arg[9] = c->e_null;
    c->arg[10] = v, c->arg[11] = k->M_X_frozen, c->arg[12] = c->settings;
    c->res[0] = c->tau, c->res[1] = c->u_model, c->res[2] = c->u_mu, c->res[3] = c->g, c->res[4] = c->M_X;
    c->res[5] = &c->guard;
    if (cc_control_law(c->arg, c->res, c->iw, c->w, 0)) return CC_MODEL_ERROR;
    if (!(c->guard <= k->max_condition)) goto ill; /* an upper bound on the condition number of M_X */
    if (k->use_rfnn)
        for (int s = 0; s < CC_NSUB; ++s) cc_lr_update(c->net[s], mu[s], c->g + s * CC_NSUBOUT, k->period); /* eq. 40 */
    memcpy(tau, c->tau, sizeof c->tau);
    return CC_OK;
ill:
    for (int i = 0; i < CC_NV; ++i) tau[i] = 0.0;
    return CC_ILL_CONDITIONED;
}
