/* capture_controller.h: the RFNN + H-infinity task-space controller of capture_ctrl
 * (Cheng & Chen 2020, eq. 34, 38, 40, 25, 47) as a standalone C library.
 *
 * Written by `capture-ctrl export-controller`; see docs/export.md. No Python, no heap:
 * every buffer lives in cc_controller, whose size is fixed at export
 * (capture_controller_config.h). Allocate it statically or on the heap once; it is
 * large (the network's bases and cores), so not on a small stack.
 */
#ifndef CAPTURE_CONTROLLER_H
#define CAPTURE_CONTROLLER_H

#include "capture_controller_config.h"

#ifdef __cplusplus
extern "C" {
#endif

/* cc_settings, the gains of the control law (eq. 34, 38, 40, 47), is defined in
 * capture_controller_config.h: a named field per entry of the generated control_law's
 * settings (K_p, K_v: diagonals of eq. 34's gains; scale: nominal model factor; use_mu:
 * 1 turns on eq. 38's mu; mu_gain = Gamma^-1 B^T P and BtP = B^T P, column-major; E:
 * eq. 47's weights; K_null: null-space stiffness and damping of a redundant robot), each
 * with its meaning. CC_PACK_SETTINGS packs it for control_law. */

/* What the controller needs to know; CC_DEFAULT_CONFIG holds the exported values. */
typedef struct {
    double p[CC_NP];             /* parameters of the controller's (nominal) model, manifest order */
    double partition[CC_NJ * CC_NJ]; /* permutation of the joints, column-major: independent first (eq. 12) */
    int independent[CC_NF];      /* the coordinates of q whose rates are qfd, in that partition */
    double q_capture[CC_N];      /* capture posture: the null-space term's target (CC_REDUNDANT) */
    cc_settings settings;        /* the gains */
    double centres[CC_NMF], widths[CC_NMF]; /* Gaussian memberships a_j, b_j (eq. 19) */
    double recurrence;           /* membership self-feedback r (0: static network) */
    double Lambda;               /* adaptive-law gain (eq. 40) */
    double leakage;              /* sigma of W_dot = eq. 40 - sigma W (0: the paper's law) */
    double max_norm;             /* projection ||W||_F <= max_norm (0: off) */
    double tolerance;            /* certified bound of the low-rank network, relative */
    int use_rfnn;                /* 0: no network (no-compensation, mu-only) */
    double X0[CC_NX], move[CC_NX]; /* reference X_d(t) = X0 + s((t - t0) / T) move, quintic s */
    double move_t0, move_T;
    double period;               /* control period [s] (the adaptive law's step) */
    double max_condition;        /* largest accepted condition-number bound of the model */
} cc_controller_config;

typedef struct {
    cc_controller_config cfg;
    double settings[CC_NS];      /* cfg.settings packed for control_law */
    double mu_prev[CC_NY * CC_NMF];
    int have_prev;
    double net[CC_NET_SIZE];     /* network state (rfnn_lowrank.c) */
    double w[CC_W_SIZE];
    long long iw[CC_IW_SIZE];
    const double *arg[CC_ARG_SIZE];
    double *res[CC_RES_SIZE];
    double X[CC_NX], X_dot[CC_NX], M_X[CC_NF * CC_NX], H_X[CC_NF * CC_NX], Omega[(CC_NF - 3) * CC_NJ], guards[CC_NG];
    double M_X_pinv[CC_NX * CC_NF], N_M[CC_NF * CC_NF], e_null[CC_NF]; /* CC_REDUNDANT: H_X holds h_X (CC_NF) */
    double err[CC_NY], X_d_ddot[CC_NX], w_phi[CC_NF], u_model[CC_NF], u_mu[CC_NF], g[CC_NF], tau[CC_N];
    double bound[CC_NF];         /* certified |W^T Phi - exact| of the last step, per output */
    double guard_max;            /* the largest condition-number bound of the last step */
} cc_controller;

enum { CC_OK = 0, CC_BAD_CONFIG = 1, CC_ILL_CONDITIONED = 2, CC_MODEL_ERROR = 3 };

extern const cc_controller_config CC_DEFAULT_CONFIG;

/* Copy cfg, size-check the generated functions, clear the network. Returns CC_OK or CC_BAD_CONFIG. */
int cc_controller_init(cc_controller *c, const cc_controller_config *cfg);

/* Forget what the network learnt and the memberships' memory (same config). */
int cc_controller_reset(cc_controller *c); /* CC_OK, or CC_BAD_CONFIG if the network does not fit */

/* One control period at time t: the robot state q (CC_N) and independent rates qfd
 * (CC_NF) give the model of eq. 34, X and X_dot (CC_NX) the measured output. Writes the
 * input tau (CC_N: base force x, y, base torque, joint torques) to hold until the next
 * period, and updates the network (eq. 40). Returns CC_OK, CC_ILL_CONDITIONED (tau is
 * then zero and the network unchanged) or CC_MODEL_ERROR. */
int cc_controller_step(cc_controller *c, double t, const double *q, const double *qfd, const double *X,
                       const double *X_dot, double *tau);

#ifdef __cplusplus
}
#endif
#endif
