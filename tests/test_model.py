"""The compiled model against SymPy lambdify, Pinocchio and physical invariants (issue 2)."""

from __future__ import annotations

import numpy as np
import pytest
import reference as ref
import sympy as sp
from conftest import assert_close, random_params, random_q, random_qf_near_capture

import capture_ctrl as cc
from capture_ctrl.params import PARAM_FIELDS
from capture_ctrl_codegen.derive import derive
from capture_ctrl_codegen.lambdified import LambdifiedModel
from capture_ctrl_core.structure import PAPER

PARAM_NAMES = [f.name for f in PARAM_FIELDS]

N_STATES = 20
PRIMITIVES = ["M", "J", "J_l", "J_lL", "A_w", "q_l", "J_ql", "X", "J_X", "points"]
RATE_PRIMITIVES = ["H"]


def _states(seed=0, n=N_STATES):
    rng = np.random.default_rng(seed)
    return [(random_params(rng), random_q(rng), rng.normal(size=9)) for _ in range(n)]


@pytest.mark.parametrize("name", PRIMITIVES + RATE_PRIMITIVES)
def test_compiled_equals_lambdified(model, name):
    for params, q, qd in _states():
        m = model.with_params(params)
        lam = LambdifiedModel(m.p)
        args = (q, qd) if name in RATE_PRIMITIVES else (q,)
        expected = lam.prim(name, *args)
        got = m.call(name, *args)
        assert_close(got, expected.reshape(np.shape(got)), rtol=1e-10, atol=1e-10 * np.abs(expected).max(), what=name)


def _weld_states(seed=1, n=N_STATES):
    """States on the weld manifold: paper geometry, random masses, random q_f, qf_dot."""
    rng = np.random.default_rng(seed)
    P0 = cc.Params.paper()
    from capture_ctrl.capture import capture_pose

    q_cap = capture_pose(P0, cc.Config().capture).q
    out = []
    for _ in range(n):
        masses = {k: getattr(P0, k) * rng.uniform(0.5, 1.5) for k in PARAM_NAMES if k[0] in "mI"}
        P = P0.replace(**masses)
        sys = ref.build(P)
        while True:  # rejection: keep the q_f for which the right arm reaches, well-conditioned
            try:
                q12 = ref.weld_state(sys, P, random_qf_near_capture(rng, q_cap))
            except cc.UnreachablePoseError:
                continue
            if np.linalg.cond(cc.load_model(P).G_R(q12[:9])) < 1e3:
                break
        out.append((P, sys, q12, rng.normal(scale=0.3, size=6), rng.normal(scale=50, size=9)))
    return out


def test_composites_equal_lambdified(model):
    for P, _, q12, qfd, tau in _weld_states(n=8):
        m = model.with_params(P)
        lam = LambdifiedModel(m.p)
        q = q12[:9]
        c = lam.chain(q, qfd)
        for got, expected, what in [(m.U(q), c.U, "U"), (m.U_dot(q, qfd), c.U_dot, "U_dot"),
                                    (m.M_bar(q), c.M_bar, "M_bar"), (m.H_bar(q, qfd), c.H_bar, "H_bar")]:  # fmt: skip
            assert_close(got, expected, rtol=1e-10, atol=1e-12 * np.abs(expected).max(), what=what)
        assert_close(m.fdyn(q, qfd, tau), lam.fdyn(q, qfd, tau), rtol=1e-10, atol=1e-12, what="fdyn")
        J_0, J_0_dot, MX, HX = lam.task_space(q, qfd)
        for got, exp, what in [(m.J_0_dot(q, qfd), J_0_dot, "J_0_dot"), (m.M_bar_X(q), MX, "M_bar_X"),
                               (m.H_bar_X(q, qfd), HX, "H_bar_X")]:  # fmt: skip
            assert_close(got, exp, rtol=1e-10, atol=1e-12 * np.abs(exp).max(), what=what)
        qd_pre, ql_pre = np.zeros(9), qfd[:3]
        for got, exp in zip(m.impact_full(q, qd_pre, ql_pre), lam.impact_full(q, qd_pre, ql_pre)):
            assert_close(got, exp, rtol=1e-10, atol=1e-13, what="impact_full")
        qd = m.qd_full(q, qfd)[0]
        assert_close(m.accel(q, qd, tau), lam.accel(q, qd, tau), rtol=1e-10, atol=1e-12, what="accel")
        # eq. 11's G_L and G_R are the paper's partition of the weld Jacobian
        A_w = lam.prim("A_w", q)
        assert_close(m.G_L(q), -A_w[:, :3], rtol=1e-12, atol=1e-14, what="G_L")
        assert_close(m.G_R(q), A_w[:, 3:], rtol=1e-12, atol=1e-14, what="G_R")


def test_mass_matrix_symmetric_positive_definite(model):
    for params, q, _ in _states(seed=2):
        M = model.with_params(params).M(q)
        assert_close(M, M.T, rtol=0, atol=1e-12 * np.abs(M).max(), what="M symmetry")
        assert np.linalg.eigvalsh(M).min() > 0


def test_M_dot_minus_2H_is_skew(model):
    prims = derive()
    M_dot = sum((prims.expr["M"].diff(qi) * qdi for qi, qdi in zip(prims.q, prims.qd)), sp.zeros(9, 9))
    f = sp.lambdify([*prims.q, *prims.qd, *prims.p], M_dot, cse=True)
    for params, q, qd in _states(seed=3):
        m = model.with_params(params)
        S = np.asarray(f(*q, *qd, *m.p), float) - 2 * m.H(q, qd)
        assert_close(S + S.T, np.zeros((9, 9)), rtol=0, atol=1e-11 * np.abs(S).max(), what="M_dot - 2H skew")


def test_M_and_Hqd_against_pinocchio(model):
    for params, q, qd in _states(seed=4):
        m = model.with_params(params)
        sys = ref.build(params, with_load=False)
        M_ref = ref.mass_matrix(sys, q)
        assert_close(m.M(q), M_ref, rtol=1e-9, atol=1e-9 * np.abs(M_ref).max(), what="M vs CRBA")
        h_ref = ref.nonlinear(sys, q, qd)
        assert_close(m.H(q, qd) @ qd, h_ref, rtol=1e-9, atol=1e-9 * np.abs(h_ref).max(), what="H qd vs RNEA")


def test_closed_chain_against_projection(model):
    """M_bar, H_bar qfd and the forward dynamics equal the 12-coordinate projection."""
    for P, sys, q12, qfd, tau in _weld_states(seed=5):
        m = model.with_params(P)
        q = q12[:9]
        assert np.abs(ref.weld_residual(sys, P, q12)).max() < 1e-12
        assert_close(m.q_l(q), q12[9:], rtol=0, atol=1e-12, what="left-implied load pose")
        pr = ref.projection(sys, q12, qfd)
        M_bar = m.M_bar(q)
        assert_close(M_bar, M_bar.T, rtol=0, atol=1e-10 * np.abs(M_bar).max(), what="M_bar symmetry")
        assert np.linalg.eigvalsh((M_bar + M_bar.T) / 2).min() > 0
        assert_close(M_bar, pr.M_bar, rtol=1e-9, atol=1e-9 * np.abs(pr.M_bar).max(), what="M_bar vs T^T M T")
        h = m.H_bar(q, qfd) @ qfd
        assert_close(h, pr.h_bar, rtol=1e-8, atol=1e-9 * np.abs(pr.h_bar).max(), what="H_bar qfd vs projection")
        qdd_ref = np.linalg.solve(pr.M_bar, pr.T[:9].T @ tau - pr.h_bar)
        assert_close(m.fdyn(q, qfd, tau), qdd_ref, rtol=1e-8, atol=1e-10, what="fdyn vs projection")
        # J U^T qfd are the hand velocities; they equal the touch-point velocities J_l ql_dot.
        qd, ql_dot = m.qd_full(q, qfd)
        assert_close(qd, pr.v[:9], rtol=1e-10, atol=1e-12, what="U^T qfd vs admissible rates")
        assert_close(ql_dot, pr.v[9:], rtol=1e-10, atol=1e-12, what="load rates vs admissible rates")
        assert_close(m.J(q) @ m.U(q).T @ qfd, m.J_l(q) @ ql_dot, rtol=1e-10, atol=1e-12, what="J U^T vs J_l")


def test_parameter_change_needs_no_rebuild_and_is_exact(model, capture_q):
    """M is linear in m0: M(m0 + d) - M(m0) = d dM/dm0 from the symbolic formula."""
    prims = derive()
    dM_dm0 = sp.lambdify([*prims.q, *prims.p], prims.expr["M"].diff(prims.p[PAPER.param_names().index("base.mass")]))
    P = cc.Params.paper()
    m2 = model.with_params(P.replace(m0=P.m0 + 37.5))
    assert m2.library is model.library and m2.hash == model.hash
    q = capture_q + 0.1
    expected = 37.5 * np.asarray(dM_dm0(*q, *model.with_params(P).p), float)
    assert np.abs(expected).max() > 1
    assert_close(m2.M(q) - model.with_params(P).M(q), expected, rtol=1e-12, atol=1e-10, what="dM/dm0")
    loaded = cc.load_model(P.replace(m0=123.0))
    assert loaded.library is model.library


def test_planar_models_answer_the_spatial_api_names(model):
    """`nq`, `nv`, `bias` and `joint_names` as on a spatial model: bias is Pinocchio's
    nonlinear effects of the robot alone (no load, no gravity)."""
    sys = ref.build(cc.Params.paper(), with_load=False)
    rng = np.random.default_rng(3)
    q, qd = rng.uniform(-2, 2, 9), rng.normal(size=9)
    assert (model.nq, model.nv) == (9, 9) and model.joint_names == [
        f"{a}_{i}" for a in ("left", "right") for i in (1, 2, 3)
    ]
    np.testing.assert_allclose(model.bias(q, qd), ref.nonlinear(sys, q, qd), rtol=1e-10, atol=1e-10)
