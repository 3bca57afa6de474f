"""Sphinx configuration of the API documentation (``make docs``)."""

project = "capture_ctrl"
author = "capture_ctrl developers"
extensions = ["sphinx.ext.autodoc", "numpydoc"]
autodoc_typehints = "none"  # numpydoc's Parameters sections carry the types
autodoc_member_order = "bysource"
numpydoc_show_class_members = False
numpydoc_validation_checks: set[str] = set()
html_theme = "alabaster"
exclude_patterns = ["_build"]
