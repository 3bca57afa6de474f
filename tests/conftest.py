"""Shared fixtures: the compiled model, the reference backends, seeded random states."""

from __future__ import annotations

import math
import pathlib

import numpy as np
import pytest

import capture_ctrl as cc
from capture_ctrl.capture import capture_pose


@pytest.fixture(scope="session")
def paper_config() -> cc.Config:
    return cc.Config.preset("corrected")


@pytest.fixture(scope="session")
def model(paper_config) -> cc.Model:
    return cc.load_model(paper_config.params)


@pytest.fixture(scope="session")
def capture_q(paper_config) -> np.ndarray:
    return capture_pose(paper_config.params, paper_config.capture).q


@pytest.fixture(scope="session")
def corrected_plan_file(tmp_path_factory, worker_id) -> pathlib.Path:
    """The default capture plan of the corrected preset (``cc.plan_capture``, about 20 s),
    solved once per test run: the xdist workers share it through a file lock in the run's
    temporary folder."""
    import fcntl

    from capture_ctrl.plan import plan_capture

    base = tmp_path_factory.getbasetemp()
    root = base if worker_id == "master" else base.parent  # the run's, not an earlier run's
    path = root / "corrected-plan.npz"
    with open(root / "corrected-plan.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not path.exists():
            plan_capture(cc.Config.preset("corrected")).save(path)
    return path


def random_params(rng: np.random.Generator) -> cc.Params:
    """Every physical parameter drawn around the paper's value (angles anywhere)."""
    base = cc.Params.paper().as_dict()
    out = {}
    for k, v in base.items():
        if k.startswith(("psi", "alpha")):
            out[k] = rng.uniform(-math.pi, math.pi)
        else:
            out[k] = v * rng.uniform(0.5, 1.5)
    return cc.Params(**out)


def random_q(rng: np.random.Generator) -> np.ndarray:
    return np.concatenate([rng.uniform(-2, 2, 2), rng.uniform(-math.pi, math.pi, 7)])


def random_qf_near_capture(rng: np.random.Generator, q_cap: np.ndarray) -> np.ndarray:
    """A q_f away from the capture pose, th0 != 0, where the arms still reach."""
    return q_cap[:6] + np.concatenate([rng.uniform(-1, 1, 2), rng.uniform(-0.6, 0.6, 1), rng.uniform(-0.25, 0.25, 3)])


def assert_close(actual, desired, rtol, atol=0.0, what=""):
    actual, desired = np.asarray(actual, float), np.asarray(desired, float)
    err = np.abs(actual - desired)
    tol = atol + rtol * np.abs(desired)
    if not np.all(err <= tol):
        i = np.unravel_index(np.argmax(err - tol), err.shape)
        raise AssertionError(
            f"{what}: largest violation at {i}: {actual[i]!r} vs {desired[i]!r} (|diff| {err[i]:.3e}, "
            f"tol {tol[i]:.3e}); max |diff| {err.max():.3e}"
        )


def rk4_projected(model: cc.Model, x: np.ndarray, force, h: float) -> np.ndarray:
    """One RK4 step of ``[q; qd]`` on the public ``model.accel`` with inputs ``force(q, qd)``,
    then the pose projected (``model.project``) and the rates in the kinetic metric."""
    n = model.n

    def f(y):
        q, v = y[:n], y[n:]
        return np.concatenate([v, model.accel(q, v, force(q, v))])

    k1 = f(x)
    k2 = f(x + h / 2 * k1)
    k3 = f(x + h / 2 * k2)
    k4 = f(x + h * k3)
    y = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    q = model.project(y[:n])
    N, M_N = model.null_basis(q)
    return np.concatenate([q, N @ np.linalg.solve(M_N, N.T @ model.M_t(q) @ y[n:])])
