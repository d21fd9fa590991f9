"""Sphinx configuration of the torch_arelief docs (``make docs`` builds docs/_build/html, warnings are errors).

Sphinx rather than mkdocs: the docstrings are already written for it (Google sections for napoleon,
374 ``:func:``/``:class:`` cross-references, doctests), and autodoc/autosummary turn them into the
API reference as they are; MyST lets the guides stay Markdown that GitHub renders too.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the checkout's package, not an installed copy

from torch_arelief._version import __version__  # noqa: E402 - after the path is set

project = "torch_arelief"
author = "The torch_arelief contributors"
copyright = "2026, the torch_arelief contributors"  # noqa: A001 - Sphinx's name
release = version = __version__

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
]
source_suffix = {".md": "markdown", ".rst": "restructuredtext"}  # .rst: the pages autosummary generates
# without_a_mesh.md moves into guides/renderers.md (#29), which the index's `guides/*` glob picks up
# with the other guides written beside these (styles, studio) and the generated performance page
exclude_patterns = ["_build", "README.md", "Thumbs.db", ".DS_Store", "without_a_mesh.md"]
templates_path = ["_templates"]

# MyST: `$...$` maths, ```{directive}``` fences, heading anchors for links such as page.md#section
myst_enable_extensions = ["dollarmath", "colon_fence", "deflist"]
myst_heading_anchors = 3

# the API reference: one page per public module, generated from the docstrings at build time
autosummary_generate = True
autosummary_imported_members = False
# each object on the page of the module that defines it: the packages' __all__ re-export names
# (torch_arelief.CelShading is torch_arelief.styles.cel.CelShading), which would document them twice
autodoc_default_options = {"members": True, "show-inheritance": True, "ignore-module-all": True}
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_typehints_format = "short"
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_rtype = False
napoleon_use_ivar = True  # "Attributes:" sections as fields, not second descriptions of the attributes
# The docstrings write norms as |K| (RST would read a substitution): render them as written.
rst_prolog = """
.. |K| replace:: \\|K\\|
.. |coordinate| replace:: \\|coordinate\\|
"""
# optional heavy extras are imported lazily by the package; nothing needs mocking here

html_theme = "furo"
html_title = f"torch_arelief {__version__}"
html_static_path: list[str] = []
