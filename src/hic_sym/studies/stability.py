"""The device loop's stability, certified: the one-step map of the sampled loop
(``studies.linearize``) linearized by CasADi's AD at its operating points, its spectral radius rho
and margin 1 - rho, over a declared environment range (``sim.env_range.EnvironmentRange``), each
point's prediction checked by a device-loop simulation (``settles``).

**What rho says.** rho < 1: the loop is locally exponentially stable there (a perturbation decays
as rho^k per tick); rho > 1: it grows until a saturation, the wall's unilaterality or the rate limit
holds it (a limit cycle) or the run diverges. The rate limit, the wall's unilaterality and the force
limit are inactive at the equilibrium, so the linearization sees none of them: rho is the
small-signal answer, which ``settles`` checks by a device-loop simulation of each point. Free-space
points of a force-controlled axis have no rest point (nothing balances F_d) and are not part of the
map; the landing from free space onto the wall is what the simulations (and the tuner's cost) see.
"""

from __future__ import annotations

import math
import time
from types import MappingProxyType

import numpy as np

from hic_sym.arm.params import ArmParams
from hic_sym.control.law import GAIN_NAMES
from hic_sym.control.ranges import GAIN_MAX
from hic_sym.control.tick import TICK_PARAMS
from hic_sym.sim.env_range import EnvironmentRange
from hic_sym.sim.references import Reference
from hic_sym.sim.runs import prepare
from hic_sym.sim.simulate import simulate_batch
from hic_sym.sim.step_size import held
from hic_sym.studies.linearize import (
    STEP_INPUTS,
    device_step,
    fixed_point,
    path_points,
    point_args,
    rest_poses,
)
from hic_sym.studies.stability_result import PointResult, StabilityMap

__all__ = ["stability_map", "settles", "check_margin", "DEFAULT_MARGIN", "SETTLE_FLOOR",
           "SETTLE_VELOCITY_S", "SUPERVISOR_OPEN"]


DEFAULT_MARGIN = 0.001
"""The margin 1 - rho a tuned controller must hold at every point of its range: a perturbation of
the slowest mode decays at least as 0.999^k, by e^-1 in 1000 ticks (1 s at 1 kHz). The contact modes
of the gains that hold the default range sit far inside it; what sets it is the redundant arm's slow
self-motion (docs/stability.md, "Measured")."""
NUDGE = 1e-5
"""The simulations' start: each joint 1e-5 rad off its rest angle (alternating in sign), which moves
the hand by ~5 um: 0.5 N on a 1e5 N/m wall, small against the 30 N pressed, so the wall stays in
contact and the run stays in the linearization's regime while it decays; a growing mode rises from
it by 1e5 before it is ~1 rad."""
START_RATE = 1e6
"""The simulations' torque-rate limit (N m/s): 1000 N m a tick, so that the first tick's torque is
the law's at the rest point (the device's 1000 N m/s would ramp it up from zero over ~15 ticks, a
large push off the rest point); next to the rest point the device's limit never acts (the torque's
change a tick is ~1e-3 N m), so the loop simulated is the device's there."""
SETTLE_FLOOR = 1e-9
"""A simulated point whose deviation from the rest point stays below this (rad, and rad/s times
``SETTLE_VELOCITY_S``) over the last quarter has settled whatever the earlier quarter did: the rest
point is found to ~1e-13 and the plant's rounding over 4000 RK4 steps is ~1e-14, so 1e-9 is settled
to rounding, far below any oscillation a sensor could see."""
SETTLE_VELOCITY_S = 0.01
"""The joint rates' weight (s) in the deviation ``|q - q*|`` + 0.01 s ``|dq|``: a 1 rad/s rate
counts as 10 mrad."""


def stability_map(scenario="hic", jla: bool = True, env: EnvironmentRange | None = None,
                  n_walls: int = 5, n_delays: int = 4, n_path: int = 4,
                  margin: float = DEFAULT_MARGIN, simulate: bool = True, threads: int = 2,
                  **overrides) -> StabilityMap:
    """The device loop's stability over ``env`` (default ``EnvironmentRange()``) for a scenario and
    its overrides (gains, arm, tick parameters, as for ``simulate``; ``sampling`` is always "tick").

    Parameters
    ----------
    scenario, jla
        the scenario and its additional (JLA) task on or off, as for ``simulate``.
    n_walls, n_delays
        the grid (``EnvironmentRange.grid``; with the mass scales, 60 points).
    n_path
        frozen operating points along one period of the reference (``path_points``); a point's rho
        is the worst over them.
    margin
        the margin 1 - rho a point must exceed to hold, in (0, 1).
    simulate
        also run each point's device loop from its worst rest point (``settles``).
    threads
        threads for the simulations.
    """
    t0 = time.perf_counter()
    env = EnvironmentRange() if env is None else env
    m = check_margin(margin)
    ov = {k: v for k, v in overrides.items() if k != "sampling"}
    run = prepare(scenario, jla, {**ov, "sampling": "tick"})
    a = run.args
    h = float(a["h"][0])
    env.check_steps(h)
    ctrl, base = run.ctrl, run.plant or run.ctrl
    step = device_step(ctrl, base)
    fixed = {k: np.asarray(a[k], dtype=float).ravel() for k in (*GAIN_NAMES, *TICK_PARAMS, "tank")}
    y_wall = float(a["wall"][0])
    ops = path_points(a["ref"], run.N * h, n_path)
    grid = env.grid(n_walls, n_delays)
    # the rest points depend on the wall (its depth), not on the delay; the plant's masses move them
    # only through a gravity the controller's model does not cancel: found once per wall, polished
    # per plant
    rest_q = {}
    for K, B in sorted({(g.K_e, g.B_e) for g in grid}):
        poses = rest_poses(ctrl, {**fixed, "wall": np.array([y_wall, K, B])}, a["ref"], ops,
                           run.sc.q0)
        rest_q.update({(K, B, i): q for i, q in enumerate(poses)})
    results, lost = [], {}
    for g in grid:
        plant = env.plant(base, g.mass_scale)  # one scaled plant a grid point, not one a path point
        per, why = _path_radii(step, ctrl, base,
                               [point_args(fixed, y_wall, g, op, h, plant) for op in ops],
                               [rest_q[(g.K_e, g.B_e, i)] for i in range(len(ops))], h)
        if why is not None:
            lost[len(results)] = f"path t = {ops[why[0]].t:g} s: {why[1]}"
        worst = max(per, key=lambda v: v[0])
        inside = [v for v in per if v[3]]
        if len(results) in lost:  # a point with no rest point somewhere on its path: not simulated
            inside = []
        results.append((g, worst, max(inside, key=lambda v: v[0]) if inside else None))
    to_sim = [(k, g, ops[v[1]], v[2]) for k, (g, _, v) in enumerate(results) if v is not None
              and simulate]
    notes: list[str] = []
    if not any(v[2] is not None and np.any(v[2].F_e != 0) for _, v, _ in results) and not lost:
        notes.append("the rest points are in free space (the hand off the wall at every point): "
                     "the range's walls are never touched, so the map does not depend on them")
    sims = dict(zip((k for k, *_ in to_sim), settles(scenario, jla, [t[1:] for t in to_sim], base,
                                                     env, h, threads, ov, notes)))
    none = (None, "not simulated" if not simulate else "every rest pose outside the joint limits",
            math.nan, math.nan, math.nan)
    points = []
    for k, (g, w, v) in enumerate(results):
        sim = sims.get(k, (None, lost[k], *none[2:]) if k in lost else none)
        # the simulated point's top mode: its periods in a compared quarter (span / 2 ticks)
        periods = v[4] * sim[4] / 2 * h if v and v[4] > 0 else math.inf
        points.append(PointResult(g.K_e, g.B_e, g.delay_ms, g.mass_scale, w[0], ops[w[1]].t, w[4],
                                  v[0] if v else math.nan, ops[v[1]].t if v else math.nan, *sim,
                                  window_periods=periods))
    points = tuple(points)
    return StabilityMap(points, env, run.sc.label, m, time.perf_counter() - t0, h, tuple(notes))


def _path_radii(step, ctrl: ArmParams, base: ArmParams, path_args: list, guesses: list, h: float):
    """One grid point's frozen path points: each one's (rho, its index, the rest point, inside the
    joint limits, the top mode's frequency (Hz)), and (index, why) for the first point with no rest
    point on the wall (the plant lifts the hand off: rho inf there, not stable), else None."""
    lo, hi, n = np.asarray(base.q_min), np.asarray(base.q_max), ctrl.n
    per, why = [], None
    for i, (args, guess) in enumerate(zip(path_args, guesses)):
        try:
            eq = fixed_point(step, ctrl, args, guess)
        except ValueError as exc:
            per.append((math.inf, i, None, False, math.nan))
            why = why or (i, exc)
            continue
        lam = np.linalg.eigvals(np.asarray(step(eq.z, *[args[k] for k in STEP_INPUTS[1:]])[1]))
        top = lam[np.argmax(np.abs(lam))]
        per.append((float(abs(top)), i, eq, bool(np.all((lo <= eq.z[:n]) & (eq.z[:n] <= hi))),
                    abs(float(np.angle(top))) / (2 * math.pi * h)))
    return per, why


def check_margin(value, name: str = "margin") -> float:
    """A stability margin 1 - rho as a float in (0, 1); a ValueError names ``name`` and the
    value."""
    ok = hasattr(value, "__float__") and not isinstance(value, (str, bytes, bool))
    v = float(value) if ok else math.nan
    if not 0 < v < 1:  # (a NaN fails too)
        raise ValueError(f"{name} must be a stability margin 1 - rho in (0, 1), got {value!r}")
    return v


def settles(scenario, jla: bool, points: list, base: ArmParams, env: EnvironmentRange, h: float,
            threads: int,
            overrides: dict, notes: list | None = None) -> list[tuple]:
    """Each point's device-loop simulation (``simulate_batch``, ``sampling="tick"``, the scenario's
    T and h) from its rest pose q* moved by ``NUDGE`` on each joint, at rest, under its frozen
    reference, with its wall, delay and plant. The tick starts from its first reading (the filter
    and the sensor's line at the rest point's force) with its rate limit at ``START_RATE`` so that
    its first torque is the law's at once: the run starts next to the rest point, and what it shows
    is that point's small-signal behaviour, the prediction's (the landing from free space and the
    torque's ramp at the device's rate limit are large signals: the tuner's cost and the Monte Carlo
    see them). ``points``: (GridPoint, OperatingPoint, Equilibrium) each. Per point (settled, why,
    early, late, span): the deviation ``|q - q*|`` + ``SETTLE_VELOCITY_S`` ``|dq|`` (max over
    joints, its largest over the run's second and last quarters, whose starts are span ticks
    apart); settled when it decayed back towards the rest
    point (late < early and late below the start's ``NUDGE``: a decay however slow, so that a short
    T decides as a long one; or late at most half of early: a clear decay after a transient growth
    above the nudge) or stays below ``SETTLE_FLOOR``; not when it grew, ended further off
    than it started (a mode that grew, then wound the arm elsewhere), held (a limit cycle) or the
    run diverged."""
    notes = [] if notes is None else notes  # the step-size guard's words, appended
    n = base.n
    nudge = NUDGE * (-1.0) ** np.arange(n)
    batch = [{"q0": tuple(float(v) for v in eq.z[:n] + nudge), "dq0": (0.0,) * n, "K_e": g.K_e,
              "B_e": g.B_e,
              "F_delay": g.delay_steps(h), "plant": env.plant(base, g.mass_scale),
              "ref": Reference(c=op.x_d, c_F=op.F_d, w=0.0)} for g, op, eq in points]
    runs = []
    span = math.nan
    if batch:
        common = {k: v for k, v in overrides.items()
                  if k not in ("q0", "dq0", "K_e", "B_e", "F_delay", "plant", "ref", "dtau_max")}
        # the check is of the prediction, the law's loop: the tick's supervisor limits (SR-11,
        # SR-13) opened, so that a run that grows is seen growing rather than stopped by a latch
        common.update(SUPERVISOR_OPEN)
        # the step-size guard warns for the range's stiff walls (RK4 at h with ~6 steps a contact
        # period): the map linearized is that same RK4 step, so prediction and simulation model one
        # plant; the map's notes say so once instead of a warning a run
        with held() as found:
            runs = simulate_batch(scenario, batch, jla=jla, uncertain_plant=True,
                                  on_divergence="keep",
                                  threads=threads, sampling="tick", logs=(), dtau_max=START_RATE,
                                  **common)
        coarse = list(dict.fromkeys(f.message() for f in found))
        if coarse:
            notes.append(
                "where h is coarse for the wall (below), the plant's RK4 step "
                "itself damps or amplifies the "
                "contact mode: rho there is that of the RK4 model, as are the simulations")
        notes.extend(coarse)
        N = max(len(r.t) for r in runs)  # samples, a tick apart: the quarters' starts N/2 apart
        span = float(3 * N // 4 - N // 4)
    out = []
    for (_, _, eq), r in zip(points, runs):
        if r.diverged is not None:
            out.append((False, f"diverged: {r.diverged}", math.nan, math.nan, span))
            continue
        dev = np.max(np.abs(r.q - eq.z[:n]), axis=1) + SETTLE_VELOCITY_S * np.max(np.abs(r.dq),
                axis=1)
        N = len(dev)
        early, late = float(np.max(dev[N // 4:N // 2])), float(np.max(dev[3 * N // 4:]))
        if not (math.isfinite(early) and math.isfinite(late)):
            out.append((False, "not finite", early, late, span))
        elif late < SETTLE_FLOOR or (late < early and (late < NUDGE or late <= 0.5 * early)):
            out.append((True, "decayed", early, late, span))
        elif late > early:
            out.append((False, "grew", early, late, span))
        elif late >= NUDGE:
            out.append((False, "left the rest point (it ends further off than it started)", early,
                        late, span))
        else:
            out.append((False, "held: a limit cycle or too slow a decay", early, late, span))
    return out


SUPERVISOR_OPEN = MappingProxyType({"v_max": GAIN_MAX, "q_tol": GAIN_MAX, "r_max": GAIN_MAX})
"""The tick's supervisor limits opened (to their ranges' top): the overrides with which a study
of the law on the device loop (the map's check by simulation, the tuner's cost, a notebook's
study of the filter) keeps the speed limit (SR-11), the joint sensor's plausibility (SR-13) and
the momentum observer (SR-17) from latching."""
