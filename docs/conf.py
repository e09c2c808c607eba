"""Sphinx configuration of hic_sym's documentation site.

Theme: furo (maintained, readable, light and dark, a clean API reference; used by pip, attrs,
urllib3). Notebooks: myst-nb, executed at build time, so every figure is the current code's; the
execution is cached in ``.jupyter_cache/<hash>``, one folder per version of the code
(``nbcache.py``), so a cache never serves figures of other code. The test command fills that cache
with nbmake's own execution of each notebook (the root ``conftest.py``), so its docs build executes
none again. Build: ``sphinx-build -W -b html docs docs/_build`` (warnings are errors: a broken
reference, a docstring that does not parse, or a public name of ``hic_sym.__all__`` without a
docstring fail it).
"""

import importlib.util
import shutil
from pathlib import Path

import hic_sym

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

project = "hic_sym"
author = "the hic_sym developers"
copyright = "2026, the hic_sym developers"
release = version = hic_sym.__version__

extensions = ["myst_nb", "sphinx.ext.autodoc", "sphinx.ext.napoleon", "sphinx.ext.mathjax"]
myst_enable_extensions = ["dollarmath", "colon_fence"]
myst_heading_anchors = 3
html_theme = "furo"
html_title = f"hic_sym {release}"
exclude_patterns = ["_build", ".jupyter_cache", "jupyter_execute", "**/.ipynb_checkpoints",
                    # (myst-nb writes the executed notebooks to jupyter_execute/ beside
                    "verification/report.md"]
# the output folder, here inside docs/; the latest verification report is included by
# verification.md)
suppress_warnings = ["myst.header"]  # the README's sections start at level 2 inside the pages

autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {"members": True, "show-inheritance": True}
napoleon_google_docstring = False
napoleon_numpy_docstring = True


_spec = importlib.util.spec_from_file_location("hic_sym_docs_nbcache", HERE / "nbcache.py")
nbcache = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(nbcache)

# the notebooks, executed at build time (copied in; docs/notebooks is not tracked)
nb_execution_mode = "cache"
nb_execution_cache_path = str(nbcache.cache_path())
nb_execution_timeout = 1200
nb_execution_raise_on_error = True
nb_execution_show_tb = True
_nb_dir = HERE / "notebooks"
_nb_dir.mkdir(exist_ok=True)
for old in _nb_dir.glob("*.ipynb"):
    if not (ROOT / "notebooks" / old.name).exists():
        old.unlink()
for nb in sorted((ROOT / "notebooks").glob("*.ipynb")):
    dst = _nb_dir / nb.name
    if not dst.exists() or dst.read_bytes() != nb.read_bytes():
        shutil.copyfile(nb, dst)


def _check_public_names(app):
    """Every public name of hic_sym has a docstring (a warning, an error under -W)."""
    from sphinx.util import logging

    log = logging.getLogger("hic_sym.docs")
    for name in hic_sym.__all__:
        if name.startswith("__"):
            continue
        obj = getattr(hic_sym, name)
        doc = getattr(obj, "__doc__", None)
        if isinstance(obj, (tuple, list, dict, str, int, float)):
            continue  # data (PAPER_SCENARIOS): documented in its module's docstring
        if not doc or not doc.strip():
            log.warning(f"hic_sym.{name} has no docstring")


def setup(app):
    app.connect("builder-inited", _check_public_names)
