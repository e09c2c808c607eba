"""Root pytest configuration: headless matplotlib for tests, benchmarks and executed notebooks
(the notebook kernels inherit the environment); and each notebook executed once per test run.

nbmake executes the notebooks (``--nbmake``, ``notebooks`` in ``testpaths``); the docs build of
``tests/test_docs.py`` renders them with their outputs. So that the test command does not execute
them twice, each notebook nbmake has executed without error is stored in the docs' execution cache
(``docs/nbcache.py``, keyed by the version of the code and the notebook's code cells), and the docs
tests run after the notebooks: the docs build then reads the outputs instead of executing. Run alone
(``pytest tests/test_docs.py``), or after a notebook was edited, the docs build executes what is not
in the cache itself."""

import importlib.util
import os
import time
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")

ROOT = Path(__file__).resolve().parent


def pytest_collection_modifyitems(config, items):
    """The docs build after the notebooks (pytest would run ``tests/`` first, per ``testpaths``)."""
    docs = [item for item in items if item.path.name == "test_docs.py"]
    if docs:
        items[:] = [item for item in items if item.path.name != "test_docs.py"] + docs


def _nbcache():
    spec = importlib.util.spec_from_file_location("hic_sym_docs_nbcache",
                                                  ROOT / "docs" / "nbcache.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def pytest_configure(config):
    """With nbmake and the docs extra installed, wrap nbmake's notebook runner to store its
    result."""
    if not getattr(config.option, "nbmake", False):
        return
    try:
        import jupyter_cache  # noqa: F401  (the docs extra)
        from nbmake import pytest_items
    except ImportError:
        return
    base = getattr(pytest_items, "NotebookRun", None)
    if base is None or getattr(base, "_hic_sym_caching", False):
        return  # another nbmake layout: the docs build executes the notebooks itself

    class CachingRun(base):
        _hic_sym_caching = True

        def execute(self):
            start = time.perf_counter()
            result = super().execute()
            if result.error is None:
                _nbcache().store(result.nb, Path(self.filename), time.perf_counter() - start)
            return result

    pytest_items.NotebookRun = CachingRun
