"""Where the notebooks' executions are cached: ``docs/.jupyter_cache/<hash>``, one folder per
version of the code (the generated code's source hash and the package's modules), so a cache never
serves figures of other code. Read by the docs build (``docs/conf.py``, myst-nb's ``cache`` mode)
and written by the test command too (the root ``conftest.py`` stores nbmake's execution of each
notebook there, so the docs build in ``tests/test_docs.py`` does not execute the notebooks a second
time)."""

import hashlib
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def code_hash() -> str:
    from hic_sym.codegen import build as codegen

    src = ROOT / "src" / "hic_sym"
    h = hashlib.sha256(codegen.source_hash(codegen.BuildConfig()).encode())
    for path in sorted(src.rglob("*.py")):
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def cache_path() -> Path:
    return HERE / ".jupyter_cache" / code_hash()


def store(nb, source: Path, seconds: float) -> None:
    """Store ``nb``, the executed notebook ``source`` (an ``nbformat`` node with its outputs), as
    the execution of ``docs/notebooks/<its name>``. myst-nb matches it by its code cells and their
    metadata, so a notebook edited since is executed again by the docs build; the cells' metadata
    are the source's (the executor adds its timings to them, which would never match)."""
    import copy

    import nbformat
    from jupyter_cache import get_cache
    from jupyter_cache.base import CacheBundleIn

    nb = copy.deepcopy(nb)
    src = nbformat.read(str(source), nbformat.NO_CONVERT)
    if len(src.cells) != len(nb.cells):
        return  # not the notebook on disk: the docs build executes it
    for cell, original in zip(nb.cells, src.cells):
        cell.metadata = copy.deepcopy(original.metadata)
    name = Path(source).name
    cache = get_cache(str(cache_path()))
    cache.cache_notebook_bundle(CacheBundleIn(nb, str(HERE / "notebooks" / name),
                                              data={"execution_seconds": seconds}),
                                check_validity=False, overwrite=True)
