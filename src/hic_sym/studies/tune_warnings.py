"""What a tuned run is warned of (``TuneResult.warnings``, printed by the CLI): gains on their
bounds, a tuned run that saturates the torque or passes a joint limit further than the paper's
gains did, and axes whose tuned impedance is stiff position control rather than an impedance.
"""

from __future__ import annotations

import math

import numpy as np

from hic_sym.sim.results import SimResult

__all__ = ["BOUND_MARGIN", "SATURATED", "EXCURSION_TOL_DEG", "IMPEDANCE_HZ", "near_bounds",
           "tuned_run_warnings"]


BOUND_MARGIN = 0.01
"""A gain entry is on its bound when within 1 % of the bounds' span from it, measured in log space
(where IPOPT searches): (log v - log lo) / (log hi - log lo) < 0.01, or the same from hi. For M_d in
(0.1, 100) that is M_d < 0.107 or > 93.3."""
SATURATED = 1e-4
"""A step is torque-saturated when some joint's ``|tau|`` >= (1 - 1e-4) tau_max: the law scales the
torque vector down to the limit, which it meets to ~1e-6 relative (39.99996 N m for 40)."""
EXCURSION_TOL_DEG = 0.05
"""The tuned run's worst excursion is worse than before when it passes a limit by more than 0.05 deg
more (``analysis.worst_excursion``, the largest angle by which a joint passes a limit)."""
IMPEDANCE_HZ = 10.0
"""The impedance regime's default bound: the target's natural frequency sqrt(K_d / M_d) / 2 pi (Hz)
on each position-controlled axis at most 10 Hz. Above it the target is stiff position control, not
an impedance a person can move against (the paper's gains: 3.9 Hz; the nominal tuning's x axis: 144
Hz)."""


def near_bounds(names, values, lo, hi, margin: float = BOUND_MARGIN) -> list[dict]:
    """The entries within ``margin`` of the bounds' span of a bound, in log space
    (``BOUND_MARGIN``): [{"gain", "value", "bound", "side"}]."""
    out = []
    for name, v, a, b in zip(names, values, lo, hi):
        frac = (math.log(v) - math.log(a)) / (math.log(b) - math.log(a))
        if frac < margin or frac > 1 - margin:
            side = "lower" if frac < margin else "upper"
            out.append({"gain": name, "value": float(v),
                        "bound": float(a if side == "lower" else b), "side": side})
    return out


def _saturation(r: SimResult, tau_max) -> dict | None:
    tm = np.asarray(tau_max, dtype=float)
    sat = np.any(np.abs(r.tau) >= (1 - SATURATED) * tm, axis=1)
    if not sat.any():
        return None
    peak = np.abs(r.tau).max(axis=0)
    j = int(np.argmax(peak / tm))
    frac = float(sat.mean())
    return {"kind": "saturation", "fraction": frac, "seconds": float(sat.sum() * (r.t[1] - r.t[0])),
            "first_t": float(r.t[np.argmax(sat)]), "joint": j + 1, "peak_Nm": float(peak[j]),
            "tau_max_Nm": float(tm[j]),
            "message": f"the tuned run's torque is saturated {100 * frac:.2g} % of the time "
                       f"({sat.sum()} steps from t = "
                       f"{r.t[np.argmax(sat)]:.3f} s): peak |tau_{j + 1}| "
                       f"{peak[j]:.7g} N m against tau_max {tm[j]:g} N m; its "
                       f"tracking relies on the limit"}


def _regime(S, M_d, K_d, impedance_hz: float, at_bound: list[dict]) -> list[dict]:
    out = []
    on = {(d["gain"], d["side"]) for d in at_bound}
    for i, axis in enumerate("xy"):
        if S[i] != 1.0:
            continue  # K_d acts only on the position-controlled axes
        f = math.sqrt(K_d[i] / M_d[i]) / (2 * math.pi)
        if f > impedance_hz:
            extra = (f"; M_d[{i}] is on its lower bound and K_d[{i}] on its upper one"
                     if (f"M_d[{i}]", "lower") in on and (f"K_d[{i}]", "upper") in on else "")
            out.append({"kind": "regime", "axis": axis, "natural_hz": f,
                        "limit_hz": float(impedance_hz),
                        "M_d": float(M_d[i]), "K_d": float(K_d[i]),
                        "message": f"axis {axis}: the target's natural frequency "
                                   f"sqrt(K_d/M_d)/2pi = {f:.3g} Hz "
                                   f"(K_d {K_d[i]:.4g} N/m, M_d {M_d[i]:.3g} kg) exceeds "
                                   f"impedance_hz = {impedance_hz:g} Hz{extra}: stiff "
                                   f"position control, not impedance"})
    return out


def tuned_run_warnings(before: SimResult, after: SimResult, gains, at_bound: list[dict],
                       impedance_hz: float = IMPEDANCE_HZ) -> list[dict]:
    """What a tuned run hides, one dict each ({"kind", "message", and its numbers}): gains on
    their bounds (``at_bound``, from ``near_bounds``), torque saturation in the tuned run
    (``SATURATED``), a worse joint excursion than before (``EXCURSION_TOL_DEG``), an M_d / K_d
    pair outside the impedance regime (``IMPEDANCE_HZ``), and links through the wall
    (``analysis.wall_crossings``)."""
    from hic_sym.studies.analysis import wall_crossings, worst_excursion

    out = [
        {"kind": "bound", **d,
         "message": f"{d['gain']} = {d['value']:.6g} is on its {d['side']} bound "
                    f"{d['bound']:g} (within {100 * BOUND_MARGIN:g} % of the log span): "
                    f"the optimum may lie beyond it"} for d in at_bound]
    sat = _saturation(after, gains.tau_max)
    if sat:
        out.append(sat)
    e0, e1 = worst_excursion(before), worst_excursion(after)
    if e1 > e0 + EXCURSION_TOL_DEG:
        out.append({"kind": "excursion", "before_deg": e0, "after_deg": e1,
                    "message": f"the worst joint excursion beyond a limit grew from "
                               f"{e0:.1f} deg before tuning "
                               f"to {e1:.1f} deg (the cost's limits weight prices it)"})
    out += _regime(gains.S, gains.M_d, gains.K_d, impedance_hz, at_bound)
    for c in wall_crossings(after)[0]:
        out.append({"kind": "wall", "link": c.link, "first_t": c.first_t, "seconds": c.duration,
                    "depth_m": c.depth,
                    "message": f"link {c.link} crosses the wall (the model's wall "
                               f"stops only the hand): from "
                               f"t = {c.first_t:.3f} s for {c.duration:.3f} s, {c.depth:.3g} m "
                               f"below its surface"})
    return out
