"""The arm's parameters: frozen dataclasses, SI units, validated on construction, and the
validators of numbers every parameter uses. Nothing here touches CasADi."""

from __future__ import annotations

import functools
import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["as_vector", "check_finite", "finite_number", "floats", "ArmParams"]

def as_vector(name: str, value, n: int | None = None) -> np.ndarray:
    """``value`` as a finite 1-D float array (of length ``n`` if given), or ``ValueError`` naming ``name``."""
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a sequence of numbers, got {value!r}") from None
    if n is not None and arr.size != n:
        raise ValueError(f"{name} must have {n} entries, got {arr.size}: {value!r}")
    check_finite(name, arr)
    return arr


def check_finite(name: str, value) -> None:
    """Raise ``ValueError`` naming ``name`` if ``value`` holds a NaN or an infinity."""
    if not np.isfinite(np.asarray(value, dtype=float)).all():
        raise ValueError(f"{name} must be finite, got {value!r}")


def finite_number(name: str, value) -> float:
    """``value`` as a float, or ``ValueError`` naming ``name`` and the value: a real number (Python's
    or numpy's; not a bool, not a string), finite. The one scalar validator of the package's inputs
    (``simulate``'s overrides, the sweep's spec, the metrics' t_settle)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return v


def floats(name: str, value, n: int | None = None) -> tuple[float, ...]:
    """``value`` as a tuple of finite floats (of length ``n`` if given), or ValueError naming ``name``:
    ``as_vector`` as a tuple; Python numbers and short tuples or lists of them are checked without
    numpy (a run's gains are two dozen of these, validated on every simulate call)."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        vals = (float(value),)
    elif isinstance(value, (tuple, list)) and all(type(v) in (float, int) for v in value):
        vals = tuple(float(v) for v in value)
    else:
        return tuple(float(v) for v in as_vector(name, value, n))
    if n is not None and len(vals) != n:
        raise ValueError(f"{name} must have {n} entries, got {len(vals)}: {value!r}")
    if not all(map(math.isfinite, vals)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return vals


@dataclass(frozen=True)
class ArmParams:
    """An n-link planar revolute arm (n >= 2), joints about z, links along their local x axis.

    Attributes:
        lengths: link lengths l_i (m).
        masses: link masses m_i (kg).
        com: distance of each link's centre of mass from its joint, along the link (m).
        inertias: each link's inertia about its centre of mass, about z (kg m^2).
        q_min: lower joint limits (rad). q is relative: q_i is link i's angle from link i-1.
        q_max: upper joint limits (rad).
        gravity: acceleration along -y of the arm's plane (m/s^2); 0 means a horizontal plane.
    """

    lengths: tuple[float, ...]
    masses: tuple[float, ...]
    com: tuple[float, ...]
    inertias: tuple[float, ...]
    q_min: tuple[float, ...]
    q_max: tuple[float, ...]
    gravity: float = 0.0

    def __post_init__(self) -> None:
        for name in ("lengths", "masses", "com", "inertias", "q_min", "q_max"):
            object.__setattr__(self, name, floats(name, getattr(self, name)))
        n = len(self.lengths)
        if n < 2:
            raise ValueError(f"lengths must describe at least 2 links, got {n}: {self.lengths!r}")
        for name in ("masses", "com", "inertias", "q_min", "q_max"):
            got = len(getattr(self, name))
            if got != n:
                raise ValueError(
                    f"{name} has {got} entries but lengths has {n}: {getattr(self, name)!r}"
                )
        for name in ("lengths", "masses"):
            for i, v in enumerate(getattr(self, name)):
                if v <= 0.0:
                    raise ValueError(f"{name}[{i}] must be positive, got {v!r}")
        for i, v in enumerate(self.inertias):
            if v < 0.0:
                raise ValueError(f"inertias[{i}] must be non-negative, got {v!r}")
        for i, v in enumerate(self.com):
            if v < 0.0:
                raise ValueError(f"com[{i}] must be non-negative, got {v!r}")
        for i, (lo, hi) in enumerate(zip(self.q_min, self.q_max)):
            if not lo < hi:
                raise ValueError(f"q_min[{i}] = {lo!r} must be below q_max[{i}] = {hi!r}")
        try:
            g = float(self.gravity)
        except (TypeError, ValueError):
            raise ValueError(f"gravity must be a number, got {self.gravity!r}") from None
        if not math.isfinite(g):
            raise ValueError(f"gravity must be finite, got {self.gravity!r}")
        object.__setattr__(self, "gravity", g)

    @property
    def n(self) -> int:
        """Number of links (and joints)."""
        return len(self.lengths)

    @classmethod
    def paper(cls) -> ArmParams:
        """The arm of Wang & Li, section VI-A (horizontal plane, so no gravity). Frozen, so one
        instance serves every call."""
        return _paper_arm()

    @classmethod
    def _paper(cls) -> ArmParams:
        deg = math.pi / 180.0
        lengths = (0.25, 0.25, 0.1)
        return cls(
            lengths=lengths,
            masses=(3.0, 2.0, 1.0),
            com=tuple(0.5 * l for l in lengths),
            inertias=(0.0625, 0.0417, 0.0033),
            q_min=(-80 * deg, -120 * deg, -80 * deg),
            q_max=(80 * deg, 0.0, 30 * deg),
            gravity=0.0,
        )

    @classmethod
    def uniform_rods(
        cls, lengths: Sequence[float], masses: Sequence[float], gravity: float = 0.0
    ) -> ArmParams:
        """Slender uniform rods (com at mid-link, I = m l^2 / 12), limits at +-170 deg."""
        lim = 170 * math.pi / 180.0
        n = len(lengths)
        return cls(
            lengths=tuple(lengths),
            masses=tuple(masses),
            com=tuple(0.5 * l for l in lengths),
            inertias=tuple(m * l * l / 12.0 for m, l in zip(masses, lengths)),
            q_min=(-lim,) * n,
            q_max=(lim,) * n,
            gravity=gravity,
        )

    # ArmParams.from_urdf, .to_urdf and .to_mjcf (the README's spelling) are bound by hic_sym.arm.urdf to
    # its read_urdf, write_urdf and write_mjcf: this module is below urdf and never imports it.

    def as_dict(self) -> dict:
        return {
            "lengths": self.lengths,
            "masses": self.masses,
            "com": self.com,
            "inertias": self.inertias,
            "q_min": self.q_min,
            "q_max": self.q_max,
            "gravity": self.gravity,
        }


@functools.cache
def _paper_arm() -> ArmParams:
    return ArmParams._paper()

