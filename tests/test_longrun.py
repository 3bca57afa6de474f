"""200 s of closed loop: closure stays at rounding level, RFNN weights stay bounded (issue 7)."""

from __future__ import annotations

import numpy as np
import pytest

import capture_ctrl as cc


@pytest.mark.slow
def test_200_s_with_leakage_keeps_closure_and_bounded_weights(paper_config):
    c = paper_config.with_changes({"controller": {"leakage": 5.0, "rfnn_algorithm": "dual"},
                                   "simulation": {"t_end": 200.0}})  # fmt: skip
    r = cc.simulate(c)
    assert r.t[-1] == 200.0 and r.complete
    assert r.closure.max() < 1e-9
    late = r.t > 100
    assert np.isfinite(r.w_norm).all()
    assert r.w_norm[late].max() < 1e-3 * r.w_norm.max()  # leakage forgets what the transient taught
    # the pruned dual form stays small: at most ln(1e16) / leakage seconds of terms
    assert r.meta["rfnn"]["terms"] <= int(np.log(1e16) / 5.0 * c.controller.rate) + 1
    e = r.X_d - r.X
    assert np.abs(e[-1]).max() < 1e-8
