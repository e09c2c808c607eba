"""How far two runs of the PIL loop agree (``target.pil_run``): ``equivalence``, one closed loop
against another over every tick; ``same_inputs``, the target's outputs against the host's build fed
the very inputs the target received; ``libm_probe``, the target's C library against the host's on
the run's angles.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hic_sym.codegen.pil import TickLink
from hic_sym.sim.results import SimResult

__all__ = ["Equivalence", "SameInputs", "LibmProbe", "equivalence", "same_inputs", "libm_probe"]


@dataclass(frozen=True)
class Equivalence:
    """The largest differences of one run against another over every tick: joint angles (rad), hand
    position (m), force the hand exerts (N), torque (N m); the ticks whose fault bits or latch
    differ; ``bitwise``: the torques, fault bits and latches identical to the last bit."""

    q: float
    x: float
    F_e: float
    tau: float
    fault_ticks: int
    latch_ticks: int
    bitwise: bool


def equivalence(a: SimResult, la: np.ndarray, b: SimResult, lb: np.ndarray) -> Equivalence:
    """``Equivalence`` of run ``a`` (latches ``la``) against ``b`` (``lb``)."""
    def worst(u, v):
        return float(np.max(np.abs(u - v)))

    fa, fb = a.fault.ravel(), b.fault.ravel()
    return Equivalence(worst(a.q, b.q), worst(a.x, b.x), worst(a.F_e, b.F_e), worst(a.tau, b.tau),
                       int(np.sum(fa != fb)), int(np.sum(la != lb)),
                       bool(np.array_equal(a.tau, b.tau) and np.array_equal(fa, fb)
                            and np.array_equal(la, lb)))


@dataclass(frozen=True)
class SameInputs:
    """The host's build of the same source fed the very inputs the target received, tick by tick
    (its own state carried): the outputs' largest difference from the target's (each output by name,
    in its unit), the torque's in units of the last place of the run's largest torque (the ulp of
    the precision there), the ticks whose outputs differ at all, the first of them (-1: none) and
    the outputs that differ on it."""

    outputs: dict
    tau_ulps: float
    ticks_differing: int
    first_tick: int
    first_outputs: tuple[str, ...] = ()

    @property
    def bitwise(self) -> bool:
        return self.ticks_differing == 0


def same_inputs(layout, target_out: np.ndarray, host_out: np.ndarray) -> SameInputs:
    """``SameInputs`` from the target's and the host's outputs ((ticks, entries) each) of ``layout``
    (a CFunction of the build: the outputs' names and sizes, its precision)."""
    d = np.abs(target_out - host_out)
    d[np.isnan(target_out) & np.isnan(host_out)] = 0.0
    differ = np.nonzero(d.max(axis=1) > 0)[0]
    worst, first, at = {}, [], 0
    for name in layout.names_out:
        size = layout.outputs[name].size
        worst[name] = float(d[:, at:at + size].max()) if size else 0.0
        if differ.size and size and d[differ[0], at:at + size].max() > 0:
            first.append(name)
        if name == "tau":
            ulp = float(np.spacing(layout.real.type(np.abs(target_out[:, at:at + size]).max())))
            ulps = worst[name] / ulp
        at += size
    return SameInputs(worst, ulps, int(differ.size), int(differ[0]) if differ.size else -1,
                      tuple(first))


@dataclass(frozen=True)
class LibmProbe:
    """The target's C library against the host's on the angles the tick takes the sine and cosine
    of (each joint angle and the partial sums q1 + q2, ..., q1 + ... + qn of each tick, the links'
    angles of a planar chain, summed in the build's precision): how many of the sines and cosines
    were evaluated, how many differ, and the largest difference in ulps (of the value)."""

    evaluations: int
    differing: int
    ulps: float


def libm_probe(target: TickLink, host: TickLink, q: np.ndarray, real) -> LibmProbe:
    """``LibmProbe`` of the joint angles ``q`` (ticks, n; rad) through the two servers."""
    real = np.dtype(real).type
    q = np.asarray(q, dtype=real)
    sums = [q[:, 0]]
    for i in range(1, q.shape[1]):
        sums.append(sums[-1] + q[:, i])  # in the build's precision, as the tick sums them
    angles = np.concatenate([*q.T, *sums[1:]])
    a, b = target.sin_cos(angles), host.sin_cos(angles)
    same = (a == b) | (np.isnan(a) & np.isnan(b))
    ulps = np.where(same, 0.0, np.abs(a - b) / np.spacing(
        np.maximum(np.abs(a), np.abs(b)).astype(real)))
    return LibmProbe(int(a.size), int(np.sum(~same)), float(np.nanmax(ulps)) if ulps.size else 0.0)
