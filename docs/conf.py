"""Sphinx configuration of the docs site (``make docs``): the guide (docs/*.md through MyST),
the tutorials (docs/tutorials/*.ipynb, executed when the site is built, through MyST-NB)
and the API pages (docs/api, from the numpydoc docstrings)."""

project = "capture_ctrl"
author = "The capture_ctrl developers"
copyright = "2026, The capture_ctrl developers"
extensions = ["myst_nb", "sphinx.ext.autodoc", "numpydoc"]
source_suffix = {".md": "myst-nb", ".ipynb": "myst-nb", ".rst": "restructuredtext"}
exclude_patterns = ["_build", "api/conf.py", "api/index.rst", "**/.ipynb_checkpoints"]
myst_heading_anchors = 3
# links to repository files outside the site; TOML 1.1 examples the lexer does not know
suppress_warnings = ["myst.xref_missing", "myst.header", "misc.highlighting_failure"]
nb_execution_mode = "force"  # every tutorial runs when the site is built
nb_execution_in_temp = True  # in a scratch folder: what a tutorial writes stays out of the sources
nb_execution_timeout = 600
nb_execution_raise_on_error = True
autodoc_typehints = "none"  # numpydoc's Parameters sections carry the types
autodoc_member_order = "bysource"
numpydoc_show_class_members = False
numpydoc_validation_checks: set[str] = set()
html_theme = "alabaster"
html_theme_options = {"sidebar_width": "260px", "page_width": "1100px"}
html_title = "capture_ctrl"
