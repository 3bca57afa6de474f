"""A user's script, type-checked by mypy against the package's annotations (py.typed).

tests/test_architecture.py runs mypy on this file; a public signature whose annotations
contradict its use here fails that test.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

import capture_ctrl as cc


def user_script(folder: Path) -> float:
    params: cc.Params = cc.Params.paper().replace(m_l=60.0)
    robot: cc.Robot = cc.Robot.from_params(params)
    model: cc.Model = cc.load_model(robot)
    q = np.zeros(model.nq)
    M: np.ndarray = model.M(q)
    config: cc.Config = cc.Config.preset("corrected").with_changes({"simulation": {"t_end": 3.0}})
    result: cc.SimResult = cc.simulate(config, model)
    path: Path = result.save(folder / "run.nc", force=True)
    again: cc.SimResult = cc.SimResult.load(path)
    status: str = again.status
    text: str = again.summary()
    return float(M[0, 0]) + len(status) + len(text) + float(again.t[-1])
