"""The arm's parameters: frozen dataclasses, SI units, validated on construction, and the
validators of numbers every parameter uses. Nothing here touches CasADi."""

from __future__ import annotations

import functools
import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

__all__ = ["as_vector", "check_finite", "finite_number", "floats", "plain", "ArmParams",
           "FRICTION_EPS", "INERTIA_FLOOR", "small_inertia_notes", "short_number"]

# rad/s: the Coulomb friction's smooth sign, tanh(dq / FRICTION_EPS) (within 1 % of sign(dq) beyond
# 2.65 eps)
FRICTION_EPS = 0.01

def plain(value) -> str:
    """A value as a user wrote it: numbers and sequences of them in plain text (0.1, (nan, -1.0)),
    not numpy's reprs (np.float64(0.1), array([nan, -1.]))."""
    if isinstance(value, (str, bytes)):
        return repr(value)
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return repr(value)
    if arr.ndim == 0:
        return repr(float(arr))
    return "(" + ", ".join(repr(float(v)) for v in arr.reshape(-1)) + ")"


def as_vector(name: str, value, n: int | None = None) -> np.ndarray:
    """``value`` as a finite 1-D float array (of length ``n`` if given), or ``ValueError`` naming
    ``name``."""
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a sequence of numbers, got {plain(value)}") from None
    if n is not None and arr.size != n:
        raise ValueError(f"{name} must have {n} entries, got {arr.size}: {plain(value)}")
    check_finite(name, arr)
    return arr


def check_finite(name: str, value) -> None:
    """Raise ``ValueError`` naming ``name`` if ``value`` holds a NaN or an infinity: the value
    itself when it is short, else the first entry that is not finite and its index (an array of a
    run's noise would make a message of megabytes)."""
    arr = np.asarray(value, dtype=float)
    bad = ~np.isfinite(arr)
    if bad.any():
        if arr.size <= 16:
            raise ValueError(f"{name} must be finite, got {plain(value)}")
        at = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ValueError(
            f"{name} must be finite, got {float(arr[at])!r} at {name}[{', '.join(map(str, at))}] "
            f"({int(bad.sum())} of {arr.size} entries not finite)")


def finite_number(name: str, value) -> float:
    """``value`` as a float, or ``ValueError`` naming ``name`` and the value: a real number
    (Python's or numpy's; not a bool, not a string), finite. The one scalar validator of the
    package's inputs (``simulate``'s overrides, the sweep's spec, the metrics' t_settle)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return v


def floats(name: str, value, n: int | None = None) -> tuple[float, ...]:
    """``value`` as a tuple of finite floats (of length ``n`` if given), or ValueError naming
    ``name``: ``as_vector`` as a tuple; Python numbers and short tuples or lists of them are checked
    without numpy (a run's gains are two dozen of these, validated on every simulate call)."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        vals = (float(value),)
    elif isinstance(value, (tuple, list)) and all(type(v) in (float, int) for v in value):
        vals = tuple(float(v) for v in value)
    else:
        return tuple(float(v) for v in as_vector(name, value, n))
    if n is not None and len(vals) != n:
        raise ValueError(f"{name} must have {n} entries, got {len(vals)}: {plain(value)}")
    if not all(map(math.isfinite, vals)):
        raise ValueError(f"{name} must be finite, got {plain(value)}")
    return vals


# plane=None: the origin, x and y of the arm's frame
_XY_PLANE = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0)


@dataclass(frozen=True)
class ArmParams:
    """An n-link planar revolute arm (n >= 2), joints about the plane's normal.

    Each link has its own planar frame, with its x axis from its joint to the next joint (or to the
    hand, for the last link). The fields after ``gravity`` describe arms read from real URDFs; their
    defaults are the paper's kind of arm (links along x, joints at the origin and on the links'
    ends, centres of mass on the links' lines).

    Attributes
    ----------
    lengths
        link lengths l_i, joint i to joint i + 1 (the hand, for the last) (m).
    masses
        link masses m_i (kg).
    com
        each link's centre of mass from its joint, along the link (m; negative is behind the joint).
    inertias
        each link's inertia about its centre of mass, about the plane's normal (kg m^2).
    q_min
        lower joint limits (rad), of q as the device (the URDF) counts it.
    q_max
        upper joint limits (rad).
    gravity
        acceleration along -y of the arm's plane (m/s^2); 0 means a horizontal plane.
    com_y
        each link's centre of mass off the link's line, to its left (+90 deg) (m); default 0.
    q_offset
        constant angles (rad): link i's angle from link i - 1 is axis_sign_i q_i + q_offset_i (link
        0 is the plane's x axis); default 0.
    axis_sign
        +1 or -1 per joint: the joint turns about the plane's normal (+1) or against it;
        q keeps the device's sign either way; default +1.
    base
        the first joint's position in the plane (m); default (0, 0).
    tau_max
        joint torque limits (N m), the default of the controller's tau_max gain (a URDF's
        ``effort``); None: the package's default (``ControllerGains.paper``).
    dq_max
        joint velocity limits (rad/s, a URDF's ``velocity``), kept for the user; None: unknown.
    joint_names
        the joints' names (a URDF's); None: ``joint1`` .. ``jointn``.
    plane
        the task plane in the frame the arm came from (a URDF's root link): its origin and its
        x and y unit vectors, 9 floats (m, -); None: that frame's x-y plane.
    viscous_friction
        each joint's viscous friction f_v (N m s/rad), >= 0; None (the default, also for all zeros):
        none.
    coulomb_friction
        each joint's Coulomb friction f_c (N m), >= 0, as f_c tanh(dq / FRICTION_EPS); None: none.
        With either, the model's ID and bias (so the plant, and the controller's inner loop as
        compensation) add f_v dq + f_c tanh(dq / FRICTION_EPS) (``ArmModel``).
    notes
        what a reader assumed or dropped, in words (not part of the arm's identity: ignored by
        ``==``, ``hash`` and the code generator's hash).
    """

    lengths: tuple[float, ...]
    masses: tuple[float, ...]
    com: tuple[float, ...]
    inertias: tuple[float, ...]
    q_min: tuple[float, ...]
    q_max: tuple[float, ...]
    gravity: float = 0.0
    com_y: tuple[float, ...] | None = None
    q_offset: tuple[float, ...] | None = None
    axis_sign: tuple[int, ...] | None = None
    base: tuple[float, float] = (0.0, 0.0)
    tau_max: tuple[float, ...] | None = None
    dq_max: tuple[float, ...] | None = None
    joint_names: tuple[str, ...] | None = None
    plane: tuple[float, ...] | None = None
    viscous_friction: tuple[float, ...] | None = None
    coulomb_friction: tuple[float, ...] | None = None
    notes: tuple[str, ...] = field(default=(), compare=False)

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
        for name, default in (("com_y", 0.0), ("q_offset", 0.0), ("axis_sign", 1)):
            v = getattr(self, name)
            object.__setattr__(self, name, (default,) * n if v is None else floats(name, v, n))
        for i, v in enumerate(self.axis_sign):
            if v not in (1.0, -1.0):
                raise ValueError(f"axis_sign[{i}] must be 1 or -1, got {v:g}")
        object.__setattr__(self, "axis_sign", tuple(int(v) for v in self.axis_sign))
        object.__setattr__(self, "base", floats("base", self.base, 2))
        for name in ("tau_max", "dq_max"):
            v = getattr(self, name)
            if v is not None:
                vals = floats(name, v, n)
                for i, x in enumerate(vals):
                    if x <= 0.0:
                        raise ValueError(f"{name}[{i}] must be positive, got {x:g}")
                object.__setattr__(self, name, vals)
        if self.joint_names is not None:
            names = tuple(str(v) for v in self.joint_names)
            if len(names) != n or len(set(names)) != n:
                raise ValueError(
                    f"joint_names must be {n} distinct names, got {self.joint_names!r}")
            # the default names are no names: an arm written to URDF and read back is the same arm
            object.__setattr__(self, "joint_names", None if names
                               == tuple(f"joint{i + 1}" for i in range(n)) else names)
        if self.plane is not None:
            plane = floats("plane", self.plane, 9)
            object.__setattr__(self, "plane", None if plane == _XY_PLANE else plane)
        for name in ("viscous_friction", "coulomb_friction"):
            v = getattr(self, name)
            if v is not None:
                vals = floats(name, v, n)
                for i, x in enumerate(vals):
                    if x < 0.0:
                        raise ValueError(f"{name}[{i}] must be non-negative, got {x:g}")
                # no friction is no friction: the paper's arm, its equality and its graphs stay as
                # they were
                object.__setattr__(self, name, vals if any(vals) else None)
        object.__setattr__(self, "notes", tuple(str(v) for v in self.notes))

    @property
    def n(self) -> int:
        """Number of links (and joints)."""
        return len(self.lengths)

    @property
    def is_standard(self) -> bool:
        """True for the paper's kind of arm: no angle offsets, every axis +1, centres of mass on the
        links' lines and the first joint at the origin (the model's closed forms assume it)."""
        return (not any(self.q_offset) and all(s == 1 for s in self.axis_sign)
                and not any(self.com_y)
                and self.base == (0.0, 0.0))

    def names(self) -> tuple[str, ...]:
        """The joints' names: ``joint_names``, or ``joint1`` .. ``jointn``."""
        return self.joint_names or tuple(f"joint{i + 1}" for i in range(self.n))

    def link_angles(self, q) -> np.ndarray:
        """Each link's absolute angle in the plane (rad) at joint angles ``q`` (rad): the cumulative
        sums of axis_sign q + q_offset."""
        return np.cumsum(np.asarray(self.axis_sign) * np.asarray(q, dtype=float)
                         + np.asarray(self.q_offset))

    def joint_points(self, q) -> np.ndarray:
        """The joints and the hand in the plane at joint angles ``q`` (rad), (n + 1) x 2 (m): the
        first joint at ``base``, the hand last (numpy; the symbolic model's ``fk`` is the hand)."""
        th = self.link_angles(q)
        steps = np.column_stack([np.asarray(self.lengths) * np.cos(th),
                                 np.asarray(self.lengths) * np.sin(th)])
        return np.vstack([np.zeros(2), np.cumsum(steps, axis=0)]) + np.asarray(self.base)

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
        """Slender uniform rods of ``lengths`` (m) and ``masses`` (kg) (com at mid-link, I = m l^2 /
        12), limits at +-170 deg, under ``gravity`` (m/s^2, along -y; 0: a horizontal arm)."""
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

    # ArmParams.from_urdf, .to_urdf and .to_mjcf (the README's spelling) are bound by
    # hic_sym.arm.urdf to its read_urdf, write_urdf and write_mjcf: this module is below urdf and
    # never imports it.

    @property
    def has_friction(self) -> bool:
        """True if a joint has viscous or Coulomb friction."""
        return self.viscous_friction is not None or self.coulomb_friction is not None

    def as_dict(self) -> dict:
        """The fields that make the arm (``notes`` aside, and the friction fields when None, so that
        the dict of an arm without friction is what it was before they existed), by name:
        ``ArmParams(**p.as_dict()) == p``."""
        return {name: getattr(self, name) for name in self.__dataclass_fields__ if name != "notes"
                and not (name in ("viscous_friction", "coulomb_friction")
                         and getattr(self, name) is None)}


@functools.cache
def _paper_arm() -> ArmParams:
    return ArmParams._paper()


# a link's inertia about its joint below this fraction of m l^2 (a uniform rod: 1/3) is implausible:
# its mass nearly all on the joint's axis, the hand's effective mass along the link three orders
# below the link's own
INERTIA_FLOOR = 1e-3


def short_number(v: float) -> str:
    """A number in plain text, six significant digits: 0.1, not np.float64(0.1); 0 below 1e-12."""
    v = float(v)
    return "0" if abs(v) < 1e-12 else f"{v:.6g}"


def small_inertia_notes(links, lengths, masses, com, com_y, inertias) -> list[str]:
    """A note for each link whose inertia about its joint, J = I + m (com^2 + com_y^2) (kg m^2), is
    below ``INERTIA_FLOOR`` m l^2 (a uniform rod: m l^2 / 3), the criterion stated in the note: an
    implausible inertial (a placeholder) that makes the hand nearly massless along the link."""
    return [
        f"link {name!r}: its inertia about its joint, {short_number(J)} kg m^2 (I "
        f"{short_number(i)} + m |c|^2, c = "
        f"{short_number(math.hypot(c, cy))} m), is below {INERTIA_FLOOR:g} m l^2 = "
        f"{short_number(INERTIA_FLOOR * m * l * l)} kg m^2 "
        f"(m {short_number(m)} kg, l {short_number(l)} m; a uniform rod has m l^2 / 3): "
        f"implausibly small, check the URDF's "
        "inertial (the hand is nearly massless along the link)"
            for name, l, m, c, cy, i in zip(links, lengths, masses, com, com_y, inertias)
            if (J := i + m * (c * c + cy * cy)) < INERTIA_FLOOR * m * l * l]
