"""The controller's gains, validated against the one table of ranges (``control.ranges``)."""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass

import casadi as ca

from hic_sym.arm.params import floats
from hic_sym.control.ranges import GAIN_RANGES, check_range, in_range

__all__ = ["ControllerGains", "gain_sizes", "filled", "scalar_default", "valid_or_default", "most_restrictive_limit"]

_PER_JOINT = "n"


def gain_sizes(n: int) -> dict[str, int]:
    """The number of entries of each gain input, in ``GAIN_RANGES`` order (the generated Function's
    order), for an n-joint arm: the main task's gains one per task axis, W_v and tau_max one per joint."""
    sizes = {"S": 2, "M_d": 2, "B_d": 2, "K_d": 2, "W_e": 2, "W_v": _PER_JOINT, "tau_max": _PER_JOINT}
    return {name: n if sizes.get(name) == _PER_JOINT else sizes.get(name, 1) for name in GAIN_RANGES}


_VECTOR_GAINS = tuple(k for k, v in gain_sizes(0).items() if v != 1)
_GAIN_LENGTH = {k: v for k, v in gain_sizes(0).items() if v == 2}  # W_v and tau_max: one per joint


def filled(overrides: dict, n: int) -> dict:
    """``overrides`` with a number given for a vector gain (``gain_sizes(n)``) repeated over its
    entries, every other value unchanged: the one rule of the CLI's ``--gain``, the sweep's rows and
    the export's gains."""
    sizes = gain_sizes(n)
    return {k: (float(v),) * sizes[k] if k in _VECTOR_GAINS and isinstance(v, (int, float)) and not isinstance(v, bool)
            else v for k, v in overrides.items()}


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
        jla: 1 turns the additional task on, 0 off (it scales W_c). A 2-joint arm has no additional
            task: W_c, M_z, B_z, K_z and jla are then still inputs, range-checked, but unused.
        tau_max: per-joint torque limit (N m); the torque vector is scaled to respect it. The
            default (``for_arm``: the arm's own effort when it has one), 40 N m, is 2.1x the largest
            torque of the paper's four scenarios (18.8 N m).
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

    Valid values: ``hic_sym.control.ranges.GAIN_RANGES``, the one table the generated C checks too (fault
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
        for name in GAIN_RANGES:
            object.__setattr__(self, name, _checked(name, getattr(self, name)))
        self._check_joints()

    def _check_joints(self) -> None:
        if len(self.tau_max) != len(self.W_v):
            raise ValueError(f"W_v has {len(self.W_v)} entries and tau_max {len(self.tau_max)}: both need one per joint "
                             f"(W_v = {self.W_v}, tau_max = {self.tau_max})")

    def with_changes(self, **changes) -> ControllerGains:
        """These gains with ``changes`` (gains by name), each checked as the constructor checks it (a
        ValueError naming the field and the value); the others, checked when these were made, are
        not checked again: ``dataclasses.replace`` at the cost of what changed (a sweep's runs)."""
        new = copy.copy(self)
        for name, value in changes.items():
            if name not in GAIN_RANGES:
                raise ValueError(f"unknown gain {name!r}; expected one of {tuple(GAIN_RANGES)}")
            object.__setattr__(new, name, _checked(name, value))
        new._check_joints()
        return new

    @classmethod
    def paper(cls, n: int = 3) -> ControllerGains:
        """Section VI-A: M_d = 5, B_d = 200, K_d = 3000, w_e = 10, w_c = 100, w_v = 20."""
        return cls(W_v=(20.0,) * n, tau_max=(40.0,) * n)

    @classmethod
    def for_arm(cls, params) -> ControllerGains:
        """The default gains of an arm (an ``ArmParams``): the paper's, sized for ``params.n`` (W_v and
        tau_max per joint), with tau_max the arm's own limits (``params.tau_max``, a URDF's effort)
        when it has them; ValueError naming tau_max if one is outside the range the law accepts."""
        gains = cls.paper(params.n)
        return gains if params.tau_max is None else dataclasses.replace(gains, tau_max=tuple(params.tau_max))


def _checked(name: str, value):
    """A gain's value checked against its range and normalised (a float, or a tuple of them for a
    vector gain), or a ValueError naming it: one table decides, here and in the generated C
    (``hic_sym.control.ranges``; docs/safety.md, SR-5)."""
    vals = floats(name, value, _GAIN_LENGTH.get(name))
    r = GAIN_RANGES[name]
    for i, v in enumerate(vals):
        check_range(name, r, v, i if len(vals) > 1 or name in _VECTOR_GAINS else None)
    scalar = name not in _VECTOR_GAINS
    if scalar and len(vals) != 1:
        raise ValueError(f"{name} must be one number, got {value!r}")
    return vals[0] if scalar else vals


def scalar_default(gains: ControllerGains, name: str) -> float:
    """default_in holds one number per input: a non-uniform default is refused, but tau_max's (an
    arm's efforts) is its smallest entry, which holds every joint within its own."""
    v = getattr(gains, name)
    vals = v if isinstance(v, tuple) else (v,)
    if name == "tau_max":
        return float(min(vals))
    if any(x != vals[0] for x in vals):
        raise ValueError(f"{name} = {v!r}: a compiled default must be uniform; pass it as an input instead")
    return float(vals[0])


# the law's fallbacks for invalid gains (the safety layer, control.law)

def valid_or_default(g: dict, ok: dict, fallback: ControllerGains, name: str):
    """The gain where every entry is in its range, else the build's default (SR-3)."""
    v = getattr(fallback, name)
    return ca.if_else(ok[name], g[name], ca.DM(list(v) if isinstance(v, tuple) else [v]))


def most_restrictive_limit(g: dict, fallback: ControllerGains, name: str = "tau_max"):
    """A per-joint limit with each invalid entry replaced by the smallest of the valid entries and the
    build's default for that joint (SR-2): one bad entry never raises a joint's limit above what was
    configured (with every entry invalid, the build's defaults)."""
    r, v = GAIN_RANGES[name], g[name]
    default = getattr(fallback, name)
    valid = [in_range(r, v[i], ca.floor) for i in range(v.numel())]
    smallest = ca.mmin(ca.vertcat(*[ca.if_else(k, v[i], ca.inf) for i, k in enumerate(valid)]))
    return ca.vertcat(*[ca.if_else(k, v[i], ca.fmin(smallest, default[i])) for i, k in enumerate(valid)])
