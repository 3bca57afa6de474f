"""The Examples sections of the public docstrings run as written (issue 37, item 6)."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = ["capture_ctrl.config", "capture_ctrl.model", "capture_ctrl.simulate", "capture_ctrl.results",
           "capture_ctrl.robot", "capture_ctrl.identify", "capture_ctrl.limits", "capture_ctrl.view"]  # fmt: skip


@pytest.mark.parametrize("name", MODULES)
def test_the_examples_of_the_docstrings_run(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, verbose=False)
    assert result.attempted > 0, f"{name} has no Examples"
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples of {name} failed"
