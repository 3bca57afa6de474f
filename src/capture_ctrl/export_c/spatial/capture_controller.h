/* capture_controller.h: the RFNN + H-infinity task-space controller of capture_ctrl for a
 * spatial robot (Cheng & Chen 2020, eq. 34, 38, 40, 47 on SE(3) x SE(3); docs/controller.md,
 * "In 3D") as a standalone C library.
 *
 * Written by `capture-ctrl export-controller`; see docs/export.md. No Python, no heap:
 * every buffer lives in cc_controller, whose size is fixed at export
 * (capture_controller_config.h). It is large (two networks' bases and cores): allocate it
 * statically or on the heap once, not on a small stack.
 */
#ifndef CAPTURE_CONTROLLER_H
#define CAPTURE_CONTROLLER_H

#include "capture_controller_config.h"

#ifdef __cplusplus
extern "C" {
#endif

/* What the controller needs to know; CC_DEFAULT_CONFIG holds the exported values. */
typedef struct {
    double c[CC_NC];             /* prepare(p) of the controller's (nominal) model */
    double ref[18];              /* the capture attitudes of the base and the target, column-major: the chart's centre */
    double q_capture[CC_NQ];     /* capture posture: the null-space term's target (CC_REDUNDANT) */
    cc_settings settings;        /* the gains */
    double M_X_frozen[CC_NX * CC_NX]; /* pd: the task inertia at the capture pose (settings.frozen = 1) */
    double centres[CC_NMF], widths[CC_NMF]; /* Gaussian memberships a_j, b_j (eq. 19) */
    double recurrence;           /* membership self-feedback r (0: static network) */
    double Lambda;               /* adaptive-law gain (eq. 40) */
    double leakage;              /* sigma of W_dot = eq. 40 - sigma W (0: the paper's law) */
    double max_norm;             /* projection ||W||_F <= max_norm (0: off) */
    double tolerance;            /* certified bound of the low-rank networks, relative */
    int use_rfnn;                /* 0: no network (no-compensation, mu-only) */
    double X0[CC_NX], move[CC_NX]; /* reference X_d(t) = X0 + s((t - t0) / T) move, quintic s */
    double move_t0, move_T;
    double period;               /* control period [s] (the adaptive law's step) */
    double max_condition;        /* largest accepted bound on the condition number of M_X */
    double chart_limit;          /* smallest accepted cos(theta / 2) of a turn from the capture attitude */
} cc_controller_config;

typedef struct {
    cc_controller_config cfg;
    double settings[CC_NS];      /* cfg.settings packed for control_law */
    double mu_prev[CC_NSUB][CC_NY * CC_NMF];
    int have_prev;
    double net[CC_NSUB][CC_NET_SIZE]; /* the networks of the base and of the target (rfnn_lowrank.c) */
    double w[CC_W_SIZE];
    long long iw[CC_IW_SIZE];
    const double *arg[CC_ARG_SIZE];
    double *res[CC_RES_SIZE];
    double X_m[CC_NX], X_dot_m[CC_NX], J_X[CC_NX * CC_NV], dX[CC_NX], cos_half[2]; /* task (the model's) */
    double M_t[CC_NV * CC_NV], h_t[CC_NV], N[CC_NV * CC_NF], a_p[CC_NV];
    double err[2 * CC_NX], X_d_ddot[CC_NX], w_phi[CC_NX], e_null[CC_NV];
    double u_model[CC_NX], u_mu[CC_NX], g[CC_NX], M_X[CC_NX * CC_NX], guard, tau[CC_NV];
    double bound[CC_NX];         /* certified |W^T Phi - exact| of the last step, per output */
} cc_controller;

enum { CC_OK = 0, CC_BAD_CONFIG = 1, CC_ILL_CONDITIONED = 2, CC_MODEL_ERROR = 3 };

extern const cc_controller_config CC_DEFAULT_CONFIG;

/* Copy cfg, size-check the generated functions, clear the networks. Returns CC_OK or CC_BAD_CONFIG. */
int cc_controller_init(cc_controller *c, const cc_controller_config *cfg);

/* Forget what the networks learnt and the memberships' memory (same config). */
int cc_controller_reset(cc_controller *c);

/* One control period at time t: the robot state q (CC_NQ: base position, quaternion x, y,
 * z, w, joint angles) and v (CC_NV: base linear and angular velocity in the base frame,
 * joint rates) give the model of eq. 31; X and X_dot (CC_NX) are the measured output
 * [p_0, a_0, p_l, a_l] and its rate. Writes the input tau (CC_NV: base force and torque in
 * the base frame, joint torques) to hold until the next period, and updates the networks
 * (eq. 40). Returns CC_OK, CC_ILL_CONDITIONED (an attitude beyond the chart, or M_X's
 * condition bound over max_condition; tau is then zero and the networks unchanged) or
 * CC_MODEL_ERROR. */
int cc_controller_step(cc_controller *c, double t, const double *q, const double *v, const double *X,
                       const double *X_dot, double *tau);

#ifdef __cplusplus
}
#endif
#endif
