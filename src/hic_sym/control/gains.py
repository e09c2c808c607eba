"""The controller's gains: ``ControllerGains``, derived from the gains' one table
(``control.gain_spec.GAIN_SPECS``): its fields, defaults, docstring and checks."""

from __future__ import annotations

import copy
import dataclasses

import casadi as ca

from hic_sym.arm.params import floats
from hic_sym.control.gain_spec import GAIN_NAMES, GAIN_RANGES, GAIN_SPECS, SIZE_RULES, gain_sizes
from hic_sym.control.ranges import check_range, in_range

__all__ = ["ControllerGains", "gain_sizes", "filled", "scalar_default", "valid_or_default",
           "most_restrictive_limit"]

_SPEC = {s.name: s for s in GAIN_SPECS}
_VECTOR_GAINS = tuple(s.name for s in GAIN_SPECS if s.size != "1")
# an axis gain's length, 2 (a per-joint gain's is the arm's n, known where it is filled)
_GAIN_LENGTH = {s.name: 2 for s in GAIN_SPECS if s.size == "axis"}


def filled(overrides: dict, n: int) -> dict:
    """``overrides`` with a number given for a vector gain (``gain_sizes(n)``) repeated over its
    entries, every other value unchanged: the one rule of ``simulate``'s gains, the CLI's
    ``--gain``, the sweep's rows and the export's gains."""
    sizes = gain_sizes(n)
    return {k: (float(v),) * sizes[k] if k in _VECTOR_GAINS and isinstance(v, (int, float))
            and not isinstance(v, bool)
            else v for k, v in overrides.items()}


class _GainMethods:
    """The behaviour of ``ControllerGains``; its fields come from the table (``_gains_class``)."""

    def __post_init__(self) -> None:
        for name in GAIN_NAMES:
            object.__setattr__(self, name, _checked(name, getattr(self, name)))
        self._check_joints()

    def _check_joints(self) -> None:
        joint = [s.name for s in GAIN_SPECS if s.size == "joint"]
        lengths = {k: len(getattr(self, k)) for k in joint}
        if len(set(lengths.values())) > 1:
            said = " and ".join(f"{k} has {v} entries" if i == 0 else f"{k} {v}" for i,
                                (k, v) in enumerate(lengths.items()))
            raise ValueError(f"{said}: {'both' if len(joint) == 2 else 'all'} need one per joint "
                             f"({', '.join(f'{k} = {getattr(self, k)}' for k in joint)})")

    def with_changes(self, **changes) -> ControllerGains:
        """These gains with ``changes`` (gains by name), each checked as the constructor checks it
        (a ValueError naming the field and the value); the others, checked when these were made, are
        not checked again: ``dataclasses.replace`` at the cost of what changed (a sweep's runs)."""
        new = copy.copy(self)
        for name, value in changes.items():
            if name not in GAIN_RANGES:
                raise ValueError(f"unknown gain {name!r}; expected one of {GAIN_NAMES}")
            object.__setattr__(new, name, _checked(name, value))
        new._check_joints()
        return new

    @classmethod
    def paper(cls, n: int = 3) -> ControllerGains:
        """Section VI-A: M_d = 5, B_d = 200, K_d = 3000, w_e = 10, w_c = 100, w_v = 20 (the table's
        defaults), the per-joint gains sized for ``n`` joints."""
        return cls(**{s.name: (s.default,) * n for s in GAIN_SPECS if s.size == "joint"})

    @classmethod
    def for_arm(cls, params) -> ControllerGains:
        """The default gains of an arm ``params`` (an ``ArmParams``): the paper's, sized for
        ``params.n`` (W_v and tau_max per joint), with tau_max the arm's own limits
        (``params.tau_max``, a URDF's effort) when it has them; ValueError naming tau_max if one is
        outside the range the law accepts."""
        gains = cls.paper(params.n)
        if params.tau_max is None:
            return gains
        return dataclasses.replace(gains, tau_max=tuple(params.tau_max))


def _docstring() -> str:
    lines = [
        "Gains and weights of the HIC + DLS + JLA law; these are inputs of the generated "
        "controller,",
        "so changing them never needs new code. Every matrix is diagonal and given by its "
        "diagonal.",
        "The fields, their defaults and their valid values are the gains' table,",
        "``hic_sym.control.gain_spec.GAIN_SPECS`` (the generated C checks the same ranges: "
        "fault bit 1",
        "there, a ValueError naming the field and the value here).", "", "Attributes:"]
    for s in GAIN_SPECS:
        unit = f" ({s.unit})" if s.unit else ""
        lines.append(f"    {s.name}: {SIZE_RULES[s.size]}{unit}, default {s.default:g}; {s.doc}")
    return "\n".join(lines)


def _gains_class() -> type:
    """The frozen dataclass of the table's gains: a tuple field per vector gain (3 joints by
    default)."""
    fields = []
    for s in GAIN_SPECS:
        if s.size == "1":
            fields.append((s.name, float, dataclasses.field(default=s.default)))
        else:
            fields.append((s.name, tuple, dataclasses.field(default=(s.default,) * s.entries(3))))
    cls = dataclasses.make_dataclass("ControllerGains", fields, bases=(_GainMethods,), frozen=True)
    cls.__module__ = __name__
    cls.__doc__ = _docstring()
    return cls


ControllerGains = _gains_class()


def _checked(name: str, value):
    """A gain's value checked against its range and normalised (a float, or a tuple of them for a
    vector gain), or a ValueError naming it: one table decides, here and in the generated C
    (``hic_sym.control.ranges``; docs/safety.md, SR-5)."""
    vals = floats(name, value, _GAIN_LENGTH.get(name))
    r = _SPEC[name].range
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
        raise ValueError(
            f"{name} = {v!r}: a compiled default must be uniform; pass it as an input instead")
    return float(vals[0])


# the law's fallbacks for invalid gains (the safety layer, control.law)

def valid_or_default(g: dict, ok: dict, fallback: ControllerGains, name: str):
    """The gain where every entry is in its range, else the build's default (SR-3)."""
    v = getattr(fallback, name)
    return ca.if_else(ok[name], g[name], ca.DM(list(v) if isinstance(v, tuple) else [v]))


def most_restrictive_limit(g: dict, fallback: ControllerGains, name: str = "tau_max"):
    """A per-joint limit with each invalid entry replaced by the smallest of the valid entries and
    the build's default for that joint (SR-2): one bad entry never raises a joint's limit above what
    was configured (with every entry invalid, the build's defaults)."""
    r, v = GAIN_RANGES[name], g[name]
    default = getattr(fallback, name)
    valid = [in_range(r, v[i], ca.floor) for i in range(v.numel())]
    smallest = ca.mmin(ca.vertcat(*[ca.if_else(k, v[i], ca.inf) for i, k in enumerate(valid)]))
    return ca.vertcat(*[ca.if_else(k, v[i], ca.fmin(smallest, default[i])) for i,
                        k in enumerate(valid)])
