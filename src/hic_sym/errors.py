"""The package's warnings and errors, one class each, below every wing (all may raise them)."""

from __future__ import annotations

__all__ = ["HicSymWarning", "StaleBuildWarning", "FallbackWarning", "BuildError"]


class HicSymWarning(UserWarning):
    """Base class of the package's warnings."""


class StaleBuildWarning(HicSymWarning):
    """Generated sources or a compiled library did not match their inputs and were rebuilt."""


class FallbackWarning(HicSymWarning):
    """The compiled backend could not be built; the interpreted Function is used instead."""


class BuildError(RuntimeError):
    """Generating or compiling failed (for example, no C compiler)."""
