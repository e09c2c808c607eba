"""Parameters: frozen dataclasses, SI units, validated on construction.

Nothing here touches CasADi; these are the numbers everything else is derived from.
"""

from __future__ import annotations

import functools
import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .ranges import GAIN_RANGES, check_range

__all__ = ["ArmParams", "ControllerGains", "WallParams", "FREE_SPACE", "check_finite", "as_vector"]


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


def _tuple(name: str, value) -> tuple[float, ...]:
    return _floats(name, value)


def _floats(name: str, value, n: int | None = None) -> tuple[float, ...]:
    """``as_vector`` as a tuple; Python numbers and short tuples or lists of them are checked without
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
            object.__setattr__(self, name, _tuple(name, getattr(self, name)))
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

    # ArmParams.from_urdf, .to_urdf and .to_mjcf (the README's spelling) are bound by hic_sym.urdf to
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


_GAIN_LENGTH = {"S": 2, "M_d": 2, "B_d": 2, "K_d": 2, "W_e": 2}  # W_v and tau_max: one per joint
_VECTOR_GAINS = (*_GAIN_LENGTH, "W_v", "tau_max")


@dataclass(frozen=True)
class ControllerGains:
    """Gains and weights of the HIC + DLS + JLA law; these are inputs of the generated controller,
    so changing them never needs new code. Every matrix is diagonal and given by its diagonal.

    Attributes:
        S: selection diagonal of the main task, 1 = position-controlled, 0 = force-controlled.
        M_d: target inertia of the main task (kg).
        B_d: target damping of the main task (N s/m).
        K_d: target stiffness of the main task (N/m).
        W_e: weight of the main task in the DLS (dimensionless).
        W_c: weight of the additional (JLA) task in the DLS (dimensionless).
        W_v: damping (singularity-robustness) weight on the joint accelerations, one per joint.
        M_z, B_z, K_z: target inertia, damping and stiffness of the additional task z (its units
            follow z's, m^2/rad); the paper gives none, so the main task's values are used.
        jla: 1 turns the additional task on, 0 off (it scales W_c).
        tau_max: per-joint torque limit (N m); the torque vector is scaled to respect it. The
            default, 40 N m, is 2.1x the largest torque of the paper's four scenarios (18.8 N m).
        F_max: contact-force limit (N); beyond it the desired force goes to 0. The default, 80 N, is
            1.76x the largest contact force of the paper's scenarios (45.5 N, at first contact).
        D_safe: joint damping of the safe torque G(q) - D_safe dq, commanded on an invalid input
            (N m s/rad).
        w_0: manipulability sqrt(det(J J^T)) under which the arm counts as near-singular (m^2);
            the paper's scenarios stay within 0.059..0.093.
        lambda_max: adaptive damping at the singularity (Nakamura-Hanafusa), added to W_v as
            lambda_max^2 (1 - w/w_0)^2 for w < w_0; 0 (the default) turns it off.
        K_jl, B_jl: joint-limit barrier stiffness (1/s^2) and damping (1/s): beyond a limit the joint's
            commanded acceleration gets -K_jl (q - limit) - B_jl dq; 0 (the default) turns it off.

    Valid values: ``hic_sym.ranges.GAIN_RANGES``, the one table the generated C checks too (fault
    bit 1 there, a ValueError naming the field and the value here).
    """

    S: tuple[float, ...] = (1.0, 1.0)
    M_d: tuple[float, ...] = (5.0, 5.0)
    B_d: tuple[float, ...] = (200.0, 200.0)
    K_d: tuple[float, ...] = (3000.0, 3000.0)
    W_e: tuple[float, ...] = (10.0, 10.0)
    W_c: float = 100.0
    W_v: tuple[float, ...] = (20.0, 20.0, 20.0)
    M_z: float = 5.0
    B_z: float = 200.0
    K_z: float = 3000.0
    jla: float = 1.0
    tau_max: tuple[float, ...] = (40.0, 40.0, 40.0)
    F_max: float = 80.0
    D_safe: float = 1.0
    w_0: float = 0.01
    lambda_max: float = 0.0
    K_jl: float = 0.0
    B_jl: float = 0.0

    def __post_init__(self) -> None:
        # one table decides, here and in the generated C (hic_sym.ranges; docs/safety.md, SR-5)
        for name, r in GAIN_RANGES.items():
            vals = _floats(name, getattr(self, name), _GAIN_LENGTH.get(name))
            for i, v in enumerate(vals):
                check_range(name, r, v, i if len(vals) > 1 or name in _VECTOR_GAINS else None)
            scalar = name not in _VECTOR_GAINS
            if scalar and len(vals) != 1:
                raise ValueError(f"{name} must be one number, got {getattr(self, name)!r}")
            object.__setattr__(self, name, vals[0] if scalar else vals)
        if len(self.tau_max) != len(self.W_v):
            raise ValueError(f"tau_max has {len(self.tau_max)} entries but W_v has {len(self.W_v)}")

    @classmethod
    def paper(cls, n: int = 3) -> ControllerGains:
        """Section VI-A: M_d = 5, B_d = 200, K_d = 3000, w_e = 10, w_c = 100, w_v = 20."""
        return cls(W_v=(20.0,) * n, tau_max=(40.0,) * n)


@dataclass(frozen=True)
class WallParams:
    """A unilateral compliant wall below the hand: its surface is the line y = y_wall.

    It pushes the hand up with K_e * p + B_e * dp/dt for a penetration p = y_wall - y > 0, clipped
    at zero so that it never pulls. By this package's convention F_e is the force the hand exerts on
    the wall, so F_e = (0, -that).

    Attributes:
        y_wall: height of the surface (m).
        K_e: stiffness (N/m), 0 for free space.
        B_e: damping (N s/m).
    """

    y_wall: float = 0.1299
    K_e: float = 1.0e4
    B_e: float = 0.0

    def __post_init__(self) -> None:
        for name in ("y_wall", "K_e", "B_e"):
            v = _floats(name, getattr(self, name), 1)[0]
            if name != "y_wall" and v < 0.0:
                raise ValueError(f"{name} must be non-negative, got {v!r}")
            object.__setattr__(self, name, v)


# A free-space "wall": zero stiffness and damping, so it never produces a force.
FREE_SPACE = WallParams(y_wall=0.0, K_e=0.0, B_e=0.0)
