"""Sphinx configuration of the leadfollow documentation (``make docs``).

Warnings are errors (``-W --keep-going -n``): broken cross-references, public API items without
numpydoc sections (numpydoc validation below), notebook cells that raise. Notebooks are executed
by myst-nb at build time and cached with jupyter-cache (``nb_execution_mode = "cache"``); pass
``-D nb_execution_mode=off`` to render them without executing (tests/test_docs.py does).
"""

from __future__ import annotations

import os

import leadfollow

os.environ.setdefault("MPLBACKEND", "Agg")

project = "leadfollow"
author = "leadfollow developers"
copyright = "leadfollow developers"
version = release = leadfollow.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "numpydoc",
    "myst_nb",
    "sphinx-mathjax-offline",  # MathJax 3 copied into _static: the math renders offline too
]

source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".ipynb": "myst-nb"}
exclude_patterns = ["_build", "CONTRIBUTING.md", "**/.ipynb_checkpoints", "jupyter_execute"]
templates_path = ["_templates"]
html_static_path = ["_static"]
html_theme = "pydata_sphinx_theme"
html_title = "leadfollow"
html_theme_options = {
    "navigation_with_keys": False,
    "show_toc_level": 2,
    "secondary_sidebar_items": ["page-toc"],
    "header_links_before_dropdown": 7,
}
html_sidebars = {"**": []}
html_show_sourcelink = False

myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3

# -- notebooks: executed at build time, cached ----------------------------------------------------
nb_execution_mode = "cache"
nb_execution_timeout = 900
nb_execution_raise_on_error = True
nb_execution_show_tb = True
nb_merge_streams = True

# -- API reference ---------------------------------------------------------------------------------
autosummary_generate = True
autosummary_imported_members = True
autodoc_typehints = "none"  # types are in the numpydoc Parameters/Returns sections
autodoc_member_order = "bysource"
autodoc_default_options = {"members": False}
numpydoc_show_class_members = False
numpydoc_xref_param_type = False
numpydoc_attributes_as_param_list = True
# Every public item (leadfollow.__all__) must document its parameters, returns and an example.
numpydoc_validation_checks = {"GL08", "PR01", "PR02", "PR07", "RT01", "EX01", "SS01"}
# Validated: the items of ``leadfollow.__all__`` (``leadfollow.<name>``); not their members, not
# the sub-packages' own modules.
numpydoc_validation_exclude = {r"^leadfollow\.[^.]+\.", r"^leadfollow\.(planner|consensus|sim)\b"}
# A frozen result dataclass documents its fields as Attributes (they are its constructor's
# parameters too).
numpydoc_validation_overrides = {"PR01": [r"\nAttributes\n-{3,}"]}

nitpicky = True
# Types named in signatures and numpydoc sections that live outside this project (no network at
# build time, so no intersphinx inventories).
nitpick_ignore_regex = [
    (r"py:.*", r"(numpy|np|os|pathlib|collections|typing|matplotlib|scipy|control)\..*"),
    (r"py:.*", r"(Path|NDArray|ArrayLike|ndarray|Any|Figure|Mapping|Sequence)"),
]
