"""The Examples sections of the public docstrings run as written (issue 37, item 6)."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = ["capture_ctrl.config", "capture_ctrl.model", "capture_ctrl.simulate", "capture_ctrl.results",
           "capture_ctrl.params", "capture_ctrl.interface", "capture_ctrl.robot", "capture_ctrl.identify",
           "capture_ctrl.limits", "capture_ctrl.view"]  # fmt: skip


@pytest.mark.parametrize("name", MODULES)
def test_the_examples_of_the_docstrings_run(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, verbose=False)
    assert result.attempted > 0, f"{name} has no Examples"
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples of {name} failed"


def test_every_function_and_class_of_the_top_level_api_has_examples():
    """What ``import capture_ctrl as cc`` offers (its exceptions aside) shows itself in use."""
    import inspect

    import capture_ctrl as cc

    missing = []
    for name in cc.__all__:
        obj = getattr(cc, name)
        if inspect.ismodule(obj) or not callable(obj) or (isinstance(obj, type) and issubclass(obj, BaseException)):
            continue
        tests = doctest.DocTestFinder(recurse=False).find(obj, name)
        if not any(t.examples for t in tests):
            missing.append(name)
    assert not missing, missing
