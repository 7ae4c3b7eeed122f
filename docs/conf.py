"""Sphinx configuration of the admittance documentation."""

from importlib.metadata import version as _version

project = "admittance"
author = "admittance developers"
release = _version("admittance")
version = ".".join(release.split(".")[:2])

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
]
napoleon_google_docstring = False
napoleon_numpy_docstring = True
napoleon_use_rtype = False
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {"members": True, "show-inheritance": False}
nitpicky = False
exclude_patterns = ["_build"]
html_theme = "alabaster"
html_static_path = ["_static"]
html_css_files = ["custom.css"]  # code and tables scroll inside the column
# No intersphinx: the docs are built offline in CI (only the package registries are
# reachable), and intersphinx would fetch the inventories of numpy, scipy,
# python-control and CasADi from their sites at every build.
html_theme_options = {"description": "Block-diagram control toolbox", "fixed_sidebar": True}
