"""The low-rank network (issue 15): bounded cost, certified bound against the exact forms.

The references are :class:`DenseRFNN` (the weights themselves) on reduced networks and
the exact dual form :class:`RFNN` on the full one, fed the same samples; the kernel's
bound must contain the difference at every sample.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import assert_close

import capture_ctrl as cc
from capture_ctrl.rfnn import RFNN, DenseRFNN, LowRankRFNN, bind_kernel

CENTRES, WIDTHS = [-0.5, 0.0, 0.5], [0.5] * 3


def _inputs(rng, m: int, steps: int, noise: float = 0.0, decay: float = 2.0) -> np.ndarray:
    """A decaying oscillation in m dimensions (a transient), plus optional noise."""
    t = np.arange(steps)[:, None] * 1e-3
    freq, phase, amp = rng.uniform(0.5, 3, m), rng.uniform(0, 6, m), rng.uniform(0.1, 0.6, m)
    x = amp * np.exp(-t / decay) * np.sin(2 * np.pi * freq * t + phase)
    return x + noise * rng.normal(size=x.shape)


def _drive(nets, xs, rng, s: int, dt: float = 1e-3):
    """Feed every net the same samples; yield (outputs per net, low-rank bound)."""
    G = rng.normal(size=(s, 2 * xs.shape[1]))
    for x in xs:
        outs, mus = [], []
        for net in nets:
            mu = net.memberships(x)
            mus.append(mu)
            outs.append(net.output(mu))
        bound = nets[0].bound.copy()
        g = G @ np.concatenate([x, x]) * 1e2  # like B^T P y: linear in the error
        for net, mu, out in zip(nets, mus, outs):
            net.update(mu, g, dt, out=out)
        yield outs, bound


@pytest.mark.parametrize(
    "m,recurrence,leakage,max_norm,tol,cap",
    [(6, 0.0, 0.0, 0.0, 1e-9, 27), (6, 0.3, 0.5, 0.0, 1e-9, 27), (7, -0.2, 0.0, 0.0, 1e-6, 27),
     (6, 0.0, 0.0, 0.05, 1e-9, 27), (6, 0.0, 0.0, 0.0, 1e-3, 27), (6, 0.0, 0.0, 0.0, 1e-9, 4)],
)  # fmt: skip
def test_low_rank_stays_within_its_bound_of_the_dense_network(model, m, recurrence, leakage, max_norm, tol, cap):
    args = (m, CENTRES, WIDTHS, 6, 0.01)
    lr = LowRankRFNN(*args, model.library, recurrence, leakage, max_norm, tolerance=tol, max_rank=cap)
    dense = DenseRFNN(*args, recurrence=recurrence, leakage=leakage, max_norm=max_norm)
    rng = np.random.default_rng(m)
    worst_ratio, biggest = 0.0, 0.0
    for (out_l, out_d), bound in _drive([lr, dense], _inputs(rng, m, 1500, noise=0.02), rng, 6):
        err = np.abs(out_l - out_d)
        assert np.all(err <= bound + 1e-12 * max(1.0, np.abs(out_d).max())), (err, bound)
        biggest = max(biggest, np.abs(out_d).max())
        worst_ratio = max(worst_ratio, (err / np.maximum(bound, 1e-300)).max())
    st = lr.stats
    assert st["r1"] <= lr.cap and st["r2"] <= lr.cap
    if st["saturated"] == 0:  # the budget holds unless a basis is full
        assert st["bound_max"] <= tol * st["ref"] * (1 + 1e-12)
    if tol == 1e-3:  # a loose tolerance: the budget is spent, and the bound is approached
        assert st["bound_rel"] > tol / 20 and st["recompressions"] > 0
    if cap == 4:  # a full basis: the bound may exceed the tolerance, and says so
        assert st["saturated"] > 0
    # the held weights themselves, against the dense ones: within the Frobenius bound
    W_err = np.linalg.norm(lr.dense_weights() - dense.W)
    assert W_err <= np.linalg.norm(lr.beta) + st["eps_F"] + 1e-12 * np.linalg.norm(dense.W)
    if max_norm:
        assert lr.weight_norm() <= max_norm * (1 + 1e-12)


def test_low_rank_matches_the_exact_dual_form_on_the_full_network(model):
    args = (12, CENTRES, WIDTHS, 6, 1e-5)
    lr = LowRankRFNN(*args, model.library)
    dual = RFNN(*args, bind_kernel(model.library))
    rng = np.random.default_rng(15)
    for (out_l, out_d), bound in _drive([lr, dual], _inputs(rng, 12, 3000), rng, 6):
        assert np.all(np.abs(out_l - out_d) <= bound + 1e-12 * max(1.0, np.abs(out_d).max()))
    st = lr.stats
    assert 0 < st["bound_max"] <= 1e-9 * st["ref"]
    assert st["saturated"] == 0 and dual.n_terms == 3000


def test_the_bound_is_tight_where_a_sample_is_dropped_whole(model):
    """Two samples differing only in their residual: the bound must cover the exact miss."""
    args = (2, CENTRES, WIDTHS, 1, 1.0)
    lr = LowRankRFNN(*args, model.library, tolerance=0.5, max_rank=1)
    dense = DenseRFNN(*args)
    for x, g in (([0.0, 0.0], 1.0), ([0.1, -0.2], 1.0), ([0.4, 0.3], -2.0)):
        mu = lr.memberships(x)
        dense.memberships(x)
        out_l, out_d = lr.output(mu), dense.output(mu)
        assert abs(out_l[0] - out_d[0]) <= lr.bound[0] + 1e-15
        lr.update(mu, [g], 1.0)
        dense.update(mu, [g], 1.0)
    mu = lr.memberships([0.4, 0.3])
    miss = abs(lr.output(mu)[0] - dense.output(mu)[0])
    assert 0 < miss <= lr.bound[0] and miss > 0.05 * lr.bound[0]  # Cauchy-Schwarz, not far off here


def test_cost_is_bounded_in_a_long_stationary_run(model):
    """After the transient the bases stop growing: the work of a period is fixed."""
    args = (12, CENTRES, WIDTHS, 6, 1e-5)
    lr = LowRankRFNN(*args, model.library)
    rng = np.random.default_rng(3)
    xs = _inputs(rng, 12, 12000, decay=0.5)
    ranks = []
    for k, _ in enumerate(_drive([lr], xs, rng, 6)):
        if k % 3000 == 2999:
            ranks.append(lr.n_terms)
    assert ranks[-1] == ranks[1] < 2 * 729 and lr.stats["bound_rel"] <= 1e-9


def test_default_run_records_its_bound_and_matches_the_dual_form(paper_config):
    short = paper_config.with_changes({"simulation": {"t_end": 4.0}})
    lr = cc.simulate(short)
    dual = cc.simulate(short.with_changes({"controller": {"rfnn_algorithm": "dual"}}))
    info = lr.meta["rfnn"]
    assert info["algorithm"] == "low-rank" and dual.meta["rfnn"]["algorithm"] == "dual"
    assert 0 < info["err_bound_rel"] <= 1e-9 and info["err_bound_max"] >= lr.rfnn_err_bound.max()
    assert lr.rfnn_err_bound.shape == lr.u_rfnn.shape and np.all(dual.rfnn_err_bound == 0)
    # closed loop: the network differs by at most its bound at each period, the loop is stable
    assert np.abs(lr.u_rfnn - dual.u_rfnn).max() <= 10 * info["err_bound_max"]
    assert np.abs(lr.tau - dual.tau).max() <= 1e-6 * np.abs(dual.tau).max()


def test_auto_takes_the_dual_form_under_noise_for_short_runs(paper_config):
    """Issue 25, item 3: noise makes the low-rank form keep hundreds of directions, so
    `auto` (the default) runs a noisy scenario of up to 40 s of control in the exact dual
    form; without noise, or longer, the low-rank form."""
    from capture_ctrl.config import AUTO_DUAL_SECONDS

    noisy = paper_config.with_scenario("noisy")
    assert paper_config.controller.rfnn_algorithm == "auto" and paper_config.network_form == "low-rank"
    assert noisy.network_form == "dual"
    t_long = noisy.controller.t_on + AUTO_DUAL_SECONDS + 1.0
    assert noisy.with_changes({"simulation": {"t_end": t_long}}).network_form == "low-rank"
    assert noisy.with_changes({"controller": {"rfnn_algorithm": "low-rank"}}).network_form == "low-rank"
    short = noisy.with_changes({"simulation": {"t_end": 2.5}})
    auto, dual = cc.simulate(short), cc.simulate(short.with_changes({"controller": {"rfnn_algorithm": "dual"}}))
    assert auto.meta["rfnn"]["algorithm"] == "dual" and np.array_equal(auto.tau, dual.tau)
    assert auto.meta["config"]["controller"]["rfnn_algorithm"] == "auto"  # as given


def test_bad_tolerance_is_a_config_error(paper_config):
    for bad in (0.0, 1.0, -1e-9, float("nan")):
        with pytest.raises(cc.ConfigError, match="rfnn_tolerance"):
            paper_config.with_changes({"controller": {"rfnn_tolerance": bad}})
    with pytest.raises(cc.ConfigError, match="rfnn_algorithm"):
        paper_config.with_changes({"controller": {"rfnn_algorithm": "svd"}})


def test_result_files_from_before_the_bound_still_load(paper_config, tmp_path):
    import json

    r = cc.simulate(paper_config.with_changes({"simulation": {"t_end": 2.5}}))
    r.save(tmp_path / "new.npz")
    z = dict(np.load(tmp_path / "new.npz"))
    z.pop("rfnn_err_bound")
    meta = json.loads(str(z["meta"]))
    meta["columns"].pop("rfnn_err_bound")
    z["meta"] = json.dumps(meta)
    np.savez(tmp_path / "old.npz", **z)
    old = cc.SimResult.load(tmp_path / "old.npz")
    assert np.all(old.rfnn_err_bound == 0) and np.array_equal(old.u_rfnn, r.u_rfnn)
    old.save(tmp_path / "old.csv")
    assert np.array_equal(cc.SimResult.load(tmp_path / "old.csv").tau, r.tau)


@pytest.mark.parametrize("form", ["dense", "dual"])
def test_one_adaptive_step_is_dt_over_lambda_phi_g(model, form):
    """Issue 23, mutant: eq. 40's coefficient of the Python forms, against literal numbers:
    from W = 0 one step gives W = (dt / Lambda) Phi g^T, so at the same sample the output is
    (dt / Lambda) |Phi|^2 g = (0.01 / 0.5) |Phi|^2 g."""
    args = (2, CENTRES, WIDTHS, 3, 0.5)
    net = DenseRFNN(*args) if form == "dense" else RFNN(*args, bind_kernel(model.library))
    mu = net.memberships(np.array([0.1, -0.3]))
    phi2 = np.prod(np.sum(mu**2, axis=1))
    g = np.array([1.0, -2.0, 0.5])
    assert np.array_equal(net.output(mu), np.zeros(3))
    net.update(mu, g, 0.01)
    assert_close(net.output(mu), 0.02 * phi2 * g, rtol=1e-13, atol=0, what=f"{form}: one step of eq. 40")


def test_truncation_is_charged_to_the_bound(model):
    """Issue 23, mutant: a loose tolerance lets recompression truncate the core. At every step
    the change of the held W, less the exact step of eq. 40 (a dense network started from
    the same W), must be covered by what the step adds to the bound: the drop bounds
    ``beta`` and the Frobenius part ``eps_F`` that truncation is charged to."""
    args = (6, CENTRES, WIDTHS, 2, 0.05)
    lr = LowRankRFNN(*args, model.library, tolerance=0.3, max_rank=27)
    exact = DenseRFNN(*args)
    rng = np.random.default_rng(5)
    xs = _inputs(rng, 6, 1500, noise=0.3, decay=50.0)
    G = rng.normal(size=(2, 12))
    truncating_steps = 0
    for x in xs:
        W0, beta0, eps0, rec0 = lr.dense_weights(), lr.beta.copy(), lr.stats["eps_F"], lr.stats["recompressions"]
        exact.W = W0.copy()
        mu = lr.memberships(x)
        exact.memberships(x)
        g = G @ np.concatenate([x, x]) * 1e2
        lr.update(mu, g, 1e-3, out=lr.output(mu))
        exact.update(mu, g, 1e-3)
        miss = np.linalg.norm(lr.dense_weights() - exact.W)
        charged = np.linalg.norm(lr.beta - beta0) + lr.stats["eps_F"] - eps0
        assert miss <= charged + 1e-12 * max(1.0, np.linalg.norm(exact.W)), (miss, charged)
        if lr.stats["recompressions"] > rec0 and miss > 1e-9 and np.array_equal(lr.beta, beta0):
            truncating_steps += 1  # only truncation explains this step's miss
    assert truncating_steps > 0


SHAPES = [(2, 3, 6, 3), (4, 3, 12, 9), (6, 3, 6, 27), (2, 3, 64, 3), (3, 2, 5, 2)]  # m, n, s, cap


def test_the_kernel_is_memory_safe_under_address_sanitizer(tmp_path):
    """Issue 22: the kernel built with -fsanitize=address,undefined over shapes that once
    wrote past its workspace (more outputs than rules per half) and a few others."""
    import shutil
    import subprocess
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    cc_ = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if cc_ is None:
        pytest.skip("no C compiler")
    exe = tmp_path / "driver"
    build = subprocess.run([cc_, "-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-g", "-O1", "-std=c99",
                            str(root / "core/kernels/rfnn_lowrank.c"), str(root / "tests/c/lowrank_driver.c"),
                            "-lm", "-o", str(exe)], capture_output=True, text=True)  # fmt: skip
    if build.returncode != 0:
        pytest.skip(f"the compiler does not build with sanitizers here: {build.stderr.strip()[:200]}")
    for shape in SHAPES:
        r = subprocess.run([str(exe), *map(str, shape), "400"], capture_output=True, text=True, timeout=120)
        assert r.returncode == 0 and "ran 400 steps" in r.stdout, (shape, r.stderr[-2000:])


def test_a_network_too_large_to_index_is_refused(model):
    with pytest.raises(ValueError, match="too large to index|cannot hold"):
        LowRankRFNN(60, CENTRES, WIDTHS, 6, 1.0, model.library, max_rank=3)
