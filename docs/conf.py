"""Sphinx configuration of the underact documentation site.

Build (warnings are errors, no network)::

    python -m sphinx -W --keep-going -b html docs docs/_build/html

The API reference (docs/api/, one page per module and docs/api/generated/, one page per
public object) and the command-line reference (docs/cli/) are written at build time by
the extensions in docs/_ext/ from the package itself; the gallery (docs/auto_examples/) is
sphinx-gallery's, from examples/. All of them are generated: none is under version control.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import underact

DOCS = Path(__file__).resolve().parent
sys.path.insert(0, str(DOCS / "_ext"))

# the gallery runs the long examples in their quick mode (hardware_sweep.py: 4 of its 15
# candidates on 6 plants; rk4_stiffness.py: a probe every 10 ms); the examples read this
# variable themselves, and without it (or with UNDERACT_EXAMPLE_QUICK=0) they run in full
os.environ.setdefault("UNDERACT_EXAMPLE_QUICK", "1")
os.environ.setdefault("MPLBACKEND", "agg")

# -- project ------------------------------------------------------------------------------
project = "underact"
author = "the underact authors"
copyright = "the underact authors"
release = underact.__version__
version = ".".join(release.split(".")[:2])

# -- extensions ---------------------------------------------------------------------------
extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "numpydoc",
    "sphinx_gallery.gen_gallery",
    "api_pages",  # docs/_ext: the API reference's module pages, from pkgutil and __all__
    "cli_pages",  # docs/_ext: one page per command, from underact.cli.build_parser()
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
templates_path = ["_templates"]
# `name` in a docstring (the examples' and the package's) is code, as in the Markdown pages
default_role = "literal"
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store", "auto_examples/*.ipynb",
                    "auto_examples/*.py", "auto_examples/*.zip", "auto_examples/*.json",
                    "auto_examples/*.md5", "auto_examples/*.pickle"]

# every cross-reference must resolve; what lives outside the package cannot, since the build
# uses no network (no intersphinx), so those targets are named here, by package
nitpicky = True
nitpick_ignore_regex = [
    # the standard library and the third-party packages underact builds on
    (r"py:.*", r"(numpy|np|numpy\.typing|npt|scipy|pandas|pd|pyarrow|pa|matplotlib|mpl|plt"
               r"|numba|nb|control|sympy|sp|gymnasium|gym|mujoco|dask|distributed|tqdm"
               r"|argparse|ast|collections|collections\.abc|concurrent\.futures|dataclasses|enum"
               r"|fractions"
               r"|io|os|pathlib|subprocess|types|typing|typing_extensions|warnings)\..*"),
    # builtins and the typing names annotations use without a module
    (r"py:.*", r"(None|True|False|int|float|complex|bool|str|bytes|object|type|list|tuple"
               r"|dict|set|frozenset|slice|range|callable|Callable|Iterable|Iterator"
               r"|Sequence|Mapping|Any|Path|Exception|ValueError|TypeError|RuntimeError"
               r"|KeyError|RuntimeWarning|UserWarning|Warning|NamedTuple|Enum|IntEnum"
               r"|ndarray|DataFrame|Series|Figure|Axes|ArgumentParser|Namespace"
               r"|ArrayLike|NDArray)"),
    # the package's private names (a part starting with "_"): only __all__ is documented
    (r"py:.*", r"(underact\..*\.)?_[A-Za-z]\w*(\..*)?|(\w+\.)*_[A-Za-z]\w*"),
]
# names of the package that its docstrings refer to but that no __all__ lists (so no page
# documents them), or that name no single object; each is where the docstring is:
nitpick_ignore = [
    ("py:data", "ORDER"),  # src/underact/cli/__init__.py:39, build_parser
    ("py:data", "RECENT_S"),  # src/underact/simulation/cache.py:233, evict
    ("py:func", "build_lane_kernel"),  # src/underact/simulation/kernel.py:11, the module
    ("py:class", "underact.simulation.kernel.Kernel"),  # kernel.py:463, build_kernel's return
    ("py:attr", "LaneModule.fallbacks"),  # src/underact/simulation/vectorize/__init__.py:22
    ("py:attr", "state_names"),  # src/underact/plants/base.py:143, a ClassVar without a doc
    ("py:meth", "to_dict"),  # src/underact/loops.py:353: IdealLoop's, RigLoop's, RigRange's
]

# -- MyST: the Markdown pages -------------------------------------------------------------
myst_heading_anchors = 4  # hardware.md#studies-on-the-rig---loop-rig and the like
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]

# -- autodoc, autosummary, numpydoc ------------------------------------------------------
autosummary_generate = True
autosummary_imported_members = True  # a package's __all__ names what it re-exports
autodoc_member_order = "bysource"
autodoc_typehints = "signature"
autodoc_preserve_defaults = True  # show `lanes=None`, not the value of a computed default
add_module_names = False
python_use_unqualified_type_names = True
numpydoc_show_class_members = False  # the class template lists the members itself
numpydoc_class_members_toctree = False
numpydoc_validation_checks: set[str] = set()  # the docstrings are prose first: no style audit
numpydoc_xref_param_type = False  # parameter types are descriptions ("array (n,) or (B, n)")

# -- sphinx-gallery: examples/ -----------------------------------------------------------
sphinx_gallery_conf = {
    "examples_dirs": str(DOCS.parent / "examples"),
    "gallery_dirs": str(DOCS / "auto_examples"),
    # every example runs during the build, but the plugin: it only registers a plant for
    # `underact --load`, so it is shown and offered for download, not run
    "filename_pattern": r"/(?!my_system_plugin\.py)[^/]+\.py$",
    "ignore_pattern": r"__init__\.py",
    "within_subsection_order": "FileNameSortKey",
    "plot_gallery": "True",
    "abort_on_example_error": True,
    "download_all_examples": False,
    "remove_config_comments": True,
    "show_memory": False,
    "show_signature": False,
    "min_reported_time": 0,
    "backreferences_dir": None,
    "doc_module": (),
    "reference_url": {},
    "matplotlib_animations": False,
    "capture_repr": (),
    "image_scrapers": ("matplotlib",),
}

# -- HTML ---------------------------------------------------------------------------------
html_theme = "pydata_sphinx_theme"
html_title = f"underact {release}"
html_static_path = ["_static"]
html_css_files = ["custom.css"]
html_show_sourcelink = False
html_theme_options = {
    # the sections are in the left sidebar on every page (docs/_templates/site-nav.html);
    # the top bar holds the search and the light/dark switch
    "navbar_center": [],
    "navbar_persistent": ["search-button"],
    "navbar_end": ["theme-switcher"],
    "show_toc_level": 2,
    "navigation_with_keys": False,
    "secondary_sidebar_items": ["page-toc"],
    "footer_start": ["copyright"],
    "footer_end": ["sphinx-version"],
}
html_sidebars = {"**": ["site-nav"]}
