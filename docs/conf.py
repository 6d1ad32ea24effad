"""Sphinx configuration of the fdsim documentation.

Build with ``sphinx-build -W -b html docs docs/_build/html`` after
``pip install -e '.[docs]'``.  The API, command-line and scenario-file
references are generated from the code at build time (``_ext/fdsim_docs.py``),
and the tutorials are executed, so the site cannot drift from the package.
"""
import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))
sys.path.insert(0, str(HERE.parent))
os.environ.setdefault("MPLBACKEND", "Agg")

import fdsim  # noqa: E402

project = "fdsim"
author = "the fdsim authors"
copyright = "the fdsim authors"
release = version = fdsim.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "myst_nb",
    "fdsim_docs",
]

# The repository's own markdown pages (docs/*.md) are included as they are;
# these are not pages of the site.
exclude_patterns = ["_build", "jupyter_execute", ".jupyter_cache", "**.ipynb_checkpoints", "README.md"]
source_suffix = {".rst": "restructuredtext", ".md": "myst-nb"}
root_doc = "index"

# numpy-style docstrings
napoleon_numpy_docstring = True
napoleon_google_docstring = False
napoleon_use_ivar = True
napoleon_use_rtype = False
autodoc_default_options = {"members": True, "undoc-members": False, "show-inheritance": False}
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autosummary_generate = True
autosummary_imported_members = True
autoclass_content = "class"

# markdown and notebooks
myst_enable_extensions = ["dollarmath", "colon_fence", "deflist"]
myst_heading_anchors = 3
nb_execution_mode = "cache"
nb_execution_cache_path = str(HERE / "_build" / ".jupyter_cache")
nb_execution_timeout = 300
nb_execution_raise_on_error = True
nb_execution_show_tb = True
nb_merge_streams = True

html_theme = "furo"
html_title = f"fdsim {release}"
html_static_path = ["_static"]
html_css_files = ["fdsim.css"]
templates_path = ["_templates"]

# No intersphinx: the build must not need the network.
# Docstring references that a page does not cite are not an error.
suppress_warnings = ["myst.header", "ref.citation"]
