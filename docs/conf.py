"""Sphinx configuration: the user guide from the Markdown pages of docs/ (MyST), the API reference from
the package's docstrings (autodoc, reST field lists). Build with warnings as errors:

    sphinx-build -W --keep-going -b html docs docs/_build/html
"""

from __future__ import annotations

import sb3_cpesfa

project = "sb3-cpesfa"
author = "sb3-cpesfa contributors"
copyright = "sb3-cpesfa contributors, MIT License"
release = sb3_cpesfa.__version__
version = release

extensions = ["myst_parser", "sphinx.ext.autodoc", "sphinx.ext.napoleon"]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build"]

# Markdown: headings get GitHub's anchors, so that links such as tasks.md#adding-an-env work on GitHub
# and here alike.
myst_heading_anchors = 4

# Docstrings: reST field lists (``:param x:``), as SB3 writes them; napoleon for the few Google-style ones.
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_class_signature = "separated"
napoleon_google_docstring = True
napoleon_numpy_docstring = False

html_theme = "sphinx_rtd_theme"
html_title = f"sb3-cpesfa {release}"
html_static_path: list[str] = []
