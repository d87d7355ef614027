"""The manual of lfa-sim: Sphinx with MyST markdown.

    python -m sphinx -W -b html docs docs/_build

The reference pages are generated from the code at build time (``_ext/lfa_docs.py``): the CLI from
the argparse parsers (sphinx-argparse), the Python API from the docstrings (autodoc), the scene
schema, the device's parameters and commands from their tables, and the benchmark tables from the
JSON each benchmark printed (``benchmarks/*.json``).
"""

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))

import lfa_sim  # noqa: E402

project = "lfa-sim"
author = "the lfa-sim developers"
copyright = "the lfa-sim developers, MIT licence"
release = version = lfa_sim.__version__

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinxarg.ext",
    "lfa_docs",
]
source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
myst_enable_extensions = ["colon_fence", "deflist", "dollarmath"]
myst_heading_anchors = 3
exclude_patterns = ["_build", "_generated", "README.md"]
suppress_warnings = ["myst.header"]  # the protocol texts start at their own heading levels

napoleon_use_ivar = True  # a dataclass's Attributes section as fields, not a second set of entries
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {"members": True, "undoc-members": False, "show-inheritance": False}
# what autodoc imports but the manual does not need to build (the devices' Bluesky base classes
# are real: the docs extra is installed beside the bluesky extra in the test environment)
nitpicky = False

html_theme = "pydata_sphinx_theme"
html_title = f"lfa-sim {release}"
html_theme_options = {"navigation_with_keys": False, "show_toc_level": 2}
html_static_path = []
