"""Progress for the long steps (code generation for a new arm, tuning, sweeps, the bench, the
animation): tqdm bars and one-line notes on stderr, never on stdout (a command's stdout is its
result). ``set_quiet(True)``, ``quieted(True)`` for a block (the CLI's ``--quiet``, one command
long) or ``HIC_SYM_QUIET=1`` in the environment turns them all off. This module imports nothing of
the package: every layer may use it."""

from __future__ import annotations

import contextlib
import os
import sys

from tqdm.auto import tqdm

__all__ = ["progress", "note", "set_quiet", "quiet", "quieted"]

_state = {"quiet": None}


def set_quiet(flag: bool) -> None:
    """Turn every bar and note off (True) or on (False) for this process."""
    _state["quiet"] = bool(flag)


@contextlib.contextmanager
def quieted(flag: bool):
    """Quiet (True) within the block, then as before: a command's ``--quiet`` lasts for that command
    (``hic_sym.cli.main`` called twice in one process, as the tests do, does not carry it over)."""
    before = _state["quiet"]
    _state["quiet"] = True if flag else before
    try:
        yield
    finally:
        _state["quiet"] = before


def quiet() -> bool:
    """True when progress is off: ``set_quiet(True)``, else ``HIC_SYM_QUIET`` set to a non-empty
    value other than 0."""
    if _state["quiet"] is not None:
        return _state["quiet"]
    return os.environ.get("HIC_SYM_QUIET", "") not in ("", "0")


def progress(iterable=None, *, total: int | None = None, desc: str = "", unit: str = "it"):
    """A tqdm bar on stderr over ``iterable`` (or updated by hand, with ``total``), off when
    quiet."""
    return tqdm(iterable, total=total, desc=desc, unit=unit, file=sys.stderr, disable=quiet(),
                leave=False,
                dynamic_ncols=True)


def note(message: str) -> None:
    """One line on stderr, unless quiet (what a long step is doing: "generating C for ...")."""
    if not quiet():
        print(message, file=sys.stderr, flush=True)
