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
from dataclasses import dataclass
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
from hic_sym.studies.linearize import STEP_INPUTS, device_step, fixed_point, path_points, point_args, rest_poses

__all__ = ["PointResult", "StabilityMap", "stability_map", "settles", "monte_carlo",
           "draws_metrics", "check_margin",
           "mode_words", "DEFAULT_MARGIN", "SETTLE_FLOOR", "EXCLUDE_BAND", "SETTLE_VELOCITY_S",
           "SUPERVISOR_OPEN"]


DEFAULT_MARGIN = 0.001
"""The margin 1 - rho a tuned controller must hold at every point of its range: a perturbation of the
slowest mode decays at least as 0.999^k, by e^-1 in 1000 ticks (1 s at 1 kHz). The contact modes of
the gains that hold the default range sit far inside it; what sets it is the redundant arm's slow
self-motion (docs/stability.md, "Measured")."""
NUDGE = 1e-5
"""The simulations' start: each joint 1e-5 rad off its rest angle (alternating in sign), which moves the
hand by ~5 um: 0.5 N on a 1e5 N/m wall, small against the 30 N pressed, so the wall stays in contact
and the run stays in the linearization's regime while it decays; a growing mode rises from it by 1e5
before it is ~1 rad."""
START_RATE = 1e6
"""The simulations' torque-rate limit (N m/s): 1000 N m a tick, so that the first tick's torque is the
law's at the rest point (the device's 1000 N m/s would ramp it up from zero over ~15 ticks, a large
push off the rest point); next to the rest point the device's limit never acts (the torque's change a
tick is ~1e-3 N m), so the loop simulated is the device's there."""
SETTLE_FLOOR = 1e-9
"""A simulated point whose deviation from the rest point stays below this (rad, and rad/s times
``SETTLE_VELOCITY_S``) over the last quarter has settled whatever the earlier quarter did: the rest
point is found to ~1e-13 and the plant's rounding over 4000 RK4 steps is ~1e-14, so 1e-9 is settled
to rounding, far below any oscillation a sensor could see."""
SETTLE_VELOCITY_S = 0.01
"""The joint rates' weight (s) in the deviation ``|q - q*|`` + 0.01 s ``|dq|``: a 1 rad/s rate counts as 10 mrad."""
EXCLUDE_BAND = 0.02
"""Points with ``|rho - 1|`` <= 0.02 are not counted in the prediction's agreement with simulation: so near
the boundary the decay or growth over the simulated seconds is too slow, or too nonlinear, to decide."""


@dataclass(frozen=True)
class PointResult:
    """One point of the map: the environment (``GridPoint``'s fields), rho (the worst over the
    path's operating points), its margin 1 - rho, the path time t_worst (s) where rho is worst and
    that mode's frequency f_mode (Hz), and the device simulation's, run at the worst operating point
    whose rest pose is within the joint limits (t_simulated, its rho rho_simulated; a simulation
    cannot start outside them): settled (True: its deviation from the rest point decayed; False: it
    grew, held a limit cycle or diverged; None: not simulated), why (a few words), and the deviation
    (rad) over the second and the last quarter of the run."""

    K_e: float
    B_e: float
    delay_ms: float
    mass_scale: float
    rho: float  # inf where the loop has no rest point on the wall there (``why`` says why)
    t_worst: float
    f_mode: float = math.nan
    rho_simulated: float = math.nan
    t_simulated: float = math.nan
    settled: bool | None = None
    why: str = ""
    deviation_early: float = math.nan
    deviation_late: float = math.nan

    @property
    def margin(self) -> float:
        return 1.0 - self.rho

    @property
    def agrees(self) -> bool | None:
        """Whether rho < 1 and the simulation agree; None when
        not simulated or within ``EXCLUDE_BAND``."""
        if self.settled is None or abs(self.rho_simulated - 1.0) <= EXCLUDE_BAND:
            return None
        return (self.rho_simulated < 1.0) == self.settled


@dataclass(frozen=True)
class StabilityMap:
    """The certificate of a controller over an environment range: ``points`` (``PointResult``, one
    per grid point), the range, the scenario's label, the required margin (a point holds when its
    margin 1 - rho exceeds it), the seconds the map took, the step h (s) and notes (the step-size
    guard's words on the simulations' stiffest walls)."""

    points: tuple[PointResult, ...]
    env: EnvironmentRange
    label: str
    margin: float
    seconds: float
    h: float = 1e-3
    notes: tuple[str, ...] = ()

    @property
    def worst(self) -> PointResult:
        return max(self.points, key=lambda p: p.rho)

    @property
    def unstable(self) -> tuple[PointResult, ...]:
        """The points whose margin is not above the required one."""
        return tuple(p for p in self.points if not p.margin > self.margin)

    @property
    def unsettled(self) -> tuple[PointResult, ...]:
        return tuple(p for p in self.points if p.settled is False)

    @property
    def holds(self) -> bool:
        """Every point's margin above the required one and no simulated point unsettled."""
        return not self.unstable and not self.unsettled

    def agreement(self) -> dict:
        """The prediction against the simulations: compared, agreed, disagreed, excluded (within
        ``EXCLUDE_BAND`` of rho = 1) and not simulated."""
        a = [p.agrees for p in self.points]
        return {"compared": sum(v is not None for v in a), "agreed": sum(v is True for v in a),
                "disagreed": sum(v is False for v in a),
                "excluded": sum(p.settled is not None and p.agrees is None for p in self.points),
                "not_simulated": sum(p.settled is None for p in self.points)}

    def verdict(self) -> str:
        """One line: whether the gains hold over the range, the worst point, the agreement."""
        w, ag = self.worst, self.agreement()
        where = (
            f"K_e {w.K_e:g} N/m, B_e {w.B_e:g} N s/m, delay {w.delay_ms:g} ms, masses "
            f"x{w.mass_scale:g}, "
                 f"path t = {w.t_worst:g} s")
        head = ("stable" if self.holds else "NOT stable") + f" over {self.env.describe()}"
        bad = f"; {len(self.unstable)} of {len(self.points)} points with margin <= {self.margin:g}" if self.unstable else ""
        uns = f"; {len(self.unsettled)} simulated points did not settle" if self.unsettled else ""
        agree = (f"; prediction and simulation agree on {ag['agreed']} of {ag['compared']} points "
                 f"({ag['disagreed']} disagree, {ag['excluded']} within {EXCLUDE_BAND:g} of rho = "
                 f"1 not counted)"
                 if ag["compared"]
                 else f"; every simulated point within {EXCLUDE_BAND:g} of rho = 1: the "
                      f"simulations "
                 "cannot tell a slow decay from a slow growth there, so none cross-checks the "
                 "prediction"
                 if ag["excluded"] else "")
        return f"{head}: worst rho {w.rho:.5f} (margin {w.margin:.5f}) at {where}{bad}{uns}{agree}"

    def why(self) -> str:
        """Where and how the worst point fails, in words: its mode's frequency against the loop's
        rate and the sensor's delay."""
        w = self.worst
        if not math.isfinite(w.rho):
            return f"at K_e {w.K_e:g} N/m, delay {w.delay_ms:g} ms, masses x{w.mass_scale:g}: {w.why}"
        return mode_words(w.K_e, w.delay_ms, w.mass_scale, w.f_mode, w.rho, self.h)

    def summary(self) -> dict:
        """The certificate as plain data (gains.json's ``certificate``)."""
        w = self.worst
        return {"holds": self.holds, "margin": self.margin, "points": len(self.points),
                "unstable": len(self.unstable), "unsettled": len(self.unsettled),
                "worst_rho": w.rho,
                "worst": {"K_e": w.K_e, "B_e": w.B_e, "delay_ms": w.delay_ms,
                          "mass_scale": w.mass_scale,
                          "t": w.t_worst, "f_mode_Hz": w.f_mode},
                "agreement": self.agreement(), "environment": self.env.as_dict(),
                "verdict": self.verdict()}

    def rows(self) -> list[dict]:
        """The CSV's rows: one per point."""
        return [{"K_e": p.K_e, "B_e": p.B_e, "delay_ms": p.delay_ms, "mass_scale": p.mass_scale,
                 "rho": p.rho,
                 "margin": p.margin, "t_worst": p.t_worst, "f_mode_Hz": p.f_mode,
                 "rho_simulated": p.rho_simulated, "t_simulated": p.t_simulated,
                 "settled": "" if p.settled is None else int(p.settled), "why": p.why,
                 "deviation_early": p.deviation_early, "deviation_late": p.deviation_late,
                 "agrees": "" if p.agrees is None else int(p.agrees)} for p in self.points]


def stability_map(scenario="hic", jla: bool = True, env: EnvironmentRange | None = None,
                  n_walls: int = 5,
                  n_delays: int = 4, n_path: int = 4, margin: float = DEFAULT_MARGIN,
                  simulate: bool = True,
                  threads: int = 2, **overrides) -> StabilityMap:
    """The device loop's stability over ``env`` (default ``EnvironmentRange()``) for a scenario and
    its overrides (gains, arm, tick parameters, as for ``simulate``; ``sampling`` is always "tick").

    Parameters
    ----------
    scenario, jla
        the scenario and its additional (JLA) task on or off, as for ``simulate``.
    n_walls, n_delays
        the grid (``EnvironmentRange.grid``; with the mass scales, 60 points).
    n_path
        frozen operating points along one period of the reference (``path_points``); a
        point's rho is the worst over them.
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
    n = ctrl.n
    fixed = {k: np.asarray(a[k], dtype=float).ravel() for k in (*GAIN_NAMES, *TICK_PARAMS, "tank")}
    y_wall = float(a["wall"][0])
    ops = path_points(a["ref"], run.N * h, n_path)
    grid = env.grid(n_walls, n_delays)
    # the rest points depend on the wall (its depth), not on the delay; the plant's masses move them
    # only
    # through a gravity the controller's model does not cancel: found once per wall, polished per
    # plant
    rest_q = {}
    for K, B in sorted({(g.K_e, g.B_e) for g in grid}):
        poses = rest_poses(ctrl, {**fixed, "wall": np.array([y_wall, K, B])}, a["ref"], ops,
                           run.sc.q0)
        rest_q.update({(K, B, i): q for i, q in enumerate(poses)})
    lo, hi = np.asarray(base.q_min), np.asarray(base.q_max)
    results, lost = [], {}
    for g in grid:
        plant = env.plant(base, g.mass_scale)
        per = []
        for i, op in enumerate(ops):
            args = point_args(fixed, y_wall, g, op, h, plant)
            try:
                eq = fixed_point(step, ctrl, args, rest_q[(g.K_e, g.B_e, i)])
            # no rest point on the wall (the plant lifts the hand off): not stable there
            except ValueError as exc:
                per.append((math.inf, i, None, False, math.nan))
                lost.setdefault(len(results), f"path t = {op.t:g} s: {exc}")
                continue
            rest = [args[k] for k in STEP_INPUTS[1:]]
            lam = np.linalg.eigvals(np.asarray(step(eq.z, *rest)[1]))
            top = lam[np.argmax(np.abs(lam))]
            per.append((float(abs(top)), i, eq, bool(np.all((lo <= eq.z[:n]) & (eq.z[:n] <= hi))),
                        abs(float(np.angle(top))) / (2 * math.pi * h)))
        worst = max(per, key=lambda v: v[0])
        inside = [v for v in per if v[3]]
        if len(results) in lost:  # a point with no rest point somewhere on its path: not simulated
            inside = []
        results.append((g, worst, max(inside, key=lambda v: v[0]) if inside else None))
    to_sim = [(k, g, ops[v[1]], v[2]) for k, (g, _, v) in enumerate(results) if v is not None
              and simulate]
    notes: list[str] = []
    if not any(v[2] is not None and np.any(v[2].F_e != 0) for _, v, _ in results) and not lost:
        notes.append(
            "the rest points are in free space (the hand off the wall at every point): the range's "
            "walls "
                     "are never touched, so the map does not depend on them")
    sims = dict(zip((k for k, *_ in to_sim), settles(scenario, jla, [t[1:] for t in to_sim], base,
                                                     env, h, threads, ov,
                                                     notes)))
    none = (None, "not simulated" if not simulate else "every rest pose outside the joint limits",
            math.nan, math.nan)
    points = tuple(PointResult(g.K_e, g.B_e, g.delay_ms, g.mass_scale, w[0], ops[w[1]].t, w[4],
                               v[0] if v else math.nan, ops[v[1]].t if v else math.nan,
                               *sims.get(k, (None, lost[k], math.nan, math.nan) if k in lost
                                         else none))
                   for k, (g, w, v) in enumerate(results))
    return StabilityMap(points, env, run.sc.label, m, time.perf_counter() - t0, h, tuple(notes))


def mode_words(K_e: float, delay_ms: float, mass_scale: float, f: float, rho: float,
               h: float) -> str:
    """A point's worst mode in words: where (the wall, N/m; the delay, ms; the mass scale), what
    (its frequency f, Hz, against the loop's rate 1/h and, with a delay, the delay as a phase of its
    period) and its rho."""
    rate = 1.0 / h
    where = f"at K_e {K_e:g} N/m, delay {delay_ms:g} ms, masses x{mass_scale:g}"
    if not f > 0:  # a real eigenvalue: no period
        return f"{where}, a real mode (a drift, no oscillation; the loop at {rate:g} Hz) has rho {rho:.5f}"
    frac = f"; the {delay_ms:g} ms delay is {delay_ms * 1e-3 * f * 360:.0f} deg of its period" if delay_ms else ""
    kind = "a slow mode" if f < 2 else "the contact mode" if f > 20 else "a mode"
    return (
        f"{where}, {kind} at {f:.3g} Hz (the loop at {rate:g} Hz, {rate / f:.3g} ticks a "
        f"period{frac}) "
            f"has rho {rho:.5f}")


def check_margin(value, name: str = "margin") -> float:
    """A stability margin 1 - rho as a float in (0, 1);
    a ValueError names ``name`` and the value."""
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
    early, late): the deviation ``|q - q*|`` + ``SETTLE_VELOCITY_S`` ``|dq|`` (max over joints, its
    largest over the run's second and last quarters); settled when it decayed back towards the rest
    point (late < early and late below the start's ``NUDGE``: a decay however slow, so that a short
    T decides as a long one) or stays below ``SETTLE_FLOOR``; not when it grew, ended further off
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
    if batch:
        common = {k: v for k, v in overrides.items()
                  if k not in ("q0", "dq0", "K_e", "B_e", "F_delay", "plant", "ref", "dtau_max")}
        # the check is of the prediction, the law's loop: the tick's supervisor limits (SR-11,
        # SR-13)
        # opened, so that a run that grows is seen growing rather than stopped by a latch
        common.update(SUPERVISOR_OPEN)
        # the step-size guard warns for the range's stiff walls (RK4 at h with ~6 steps a contact
        # period):
        # the map linearized is that same RK4 step, so prediction and simulation model one plant;
        # the
        # map's notes say so once instead of a warning a run
        with held() as found:
            runs = simulate_batch(scenario, batch, jla=jla, uncertain_plant=True,
                                  on_divergence="keep",
                                  threads=threads, sampling="tick", logs=(), dtau_max=START_RATE,
                                  **common)
        coarse = list(dict.fromkeys(f.message() for f in found))
        if coarse:
            notes.append(
                "where h is coarse for the wall (below), the plant's RK4 step itself damps or "
                "amplifies the "
                         "contact mode: rho there is that of the RK4 model, as are the simulations")
        notes.extend(coarse)
    out = []
    for (_, _, eq), r in zip(points, runs):
        if r.diverged is not None:
            out.append((False, f"diverged: {r.diverged}", math.nan, math.nan))
            continue
        dev = np.max(np.abs(r.q - eq.z[:n]), axis=1) + SETTLE_VELOCITY_S * np.max(np.abs(r.dq),
                axis=1)
        N = len(dev)
        early, late = float(np.max(dev[N // 4:N // 2])), float(np.max(dev[3 * N // 4:]))
        if not (math.isfinite(early) and math.isfinite(late)):
            out.append((False, "not finite", early, late))
        elif late < SETTLE_FLOOR or (late < early and late < NUDGE):
            out.append((True, "decayed", early, late))
        elif late > early:
            out.append((False, "grew", early, late))
        elif late >= NUDGE:
            out.append((False, "left the rest point (it ends further off than it started)", early,
                        late))
        else:
            out.append((False, "held: a limit cycle or too slow a decay", early, late))
    return out


SUPERVISOR_OPEN = MappingProxyType({"v_max": GAIN_MAX, "q_tol": GAIN_MAX})
"""The tick's supervisor limits opened (to their ranges' top): the overrides with which a study of the
law on the device loop (the map's check by simulation, the tuner's cost, a notebook's study of the
filter) keeps the speed limit (SR-11) and the joint sensor's plausibility (SR-13) from latching."""


def draws_metrics(scenario, jla: bool, draws: list, threads: int = 2, t_settle: float | None = None,
                  **overrides) -> dict:
    """The scenario's runs over ``draws`` (one dict of overrides each, on top of ``overrides``),
    their metrics reduced in the generated loop (``simulate_batch(..., metrics=True)``, uncertain
    plant): {"runs", "diverged" (how many), "latched" (how many of the others latched: the tick's
    supervisor stopped them), "tracking_mm" and "force_err_N" (each run's tracking metric and force
    metric from t_settle, NaN where it diverged or latched), ``p50_<metric>`` and ``p95_<metric>``
    over the runs that did neither}. The step-size guard's warnings for
    the stiff walls are kept out (``settles``)."""
    with held():
        runs = simulate_batch(scenario, draws, jla=jla, uncertain_plant=True, on_divergence="keep",
                              metrics=True,
                              threads=threads, t_settle=t_settle,
                              **{k: v for k, v in overrides.items() if k != "plant"})
    finished = [r.diverged is None for r in runs]
    # a run whose tick latched (bit 1: its safe torque took over, e.g. the hand above v_max) did not
    # do its task
    latched = [k and int(r.faults) & 1 == 1 for r, k in zip(runs, finished)]
    ok = [k and not lt for k, lt in zip(finished, latched)]
    out = {"runs": len(runs), "diverged": int(len(runs) - sum(finished)),
           "latched": int(sum(latched)),
           "tracking_mm": np.array([r.tracking * 1e3 if k else math.nan for r, k in zip(runs, ok)]),
           "force_err_N": np.array([r.force_rms if k else math.nan for r, k in zip(runs, ok)])}
    for name in ("tracking_mm", "force_err_N"):
        for q in (50, 95):
            out[f"p{q}_{name}"] = float(np.nanpercentile(out[name], q)) if any(ok) else math.nan
    return out


def monte_carlo(scenario="hic", jla: bool = True, env: EnvironmentRange | None = None,
                count: int = 1000,
                seed: int = 12345, threads: int = 2, **overrides) -> dict:
    """The scenario on the device loop (``sampling="tick"``) over ``count`` environments drawn from
    ``env`` (``EnvironmentRange.draws``: walls, wall damping, delays, each link's mass and inertia,
    force noise; seeded): ``draws_metrics``' record (the force metric from 0.5 s) with the "seed"
    and each draw's "K_e" (N/m) and "delay_ms"."""
    env = EnvironmentRange() if env is None else env
    ov = {k: v for k, v in overrides.items() if k != "sampling"}
    run = prepare(scenario, jla, {**ov, "sampling": "tick"})
    h = float(run.args["h"][0])
    draws = env.draws(count, seed, run.plant or run.ctrl, h, run.N)
    out = draws_metrics(scenario, jla, draws, threads, sampling="tick", **ov)
    return {**out, "seed": int(seed), "K_e": np.array([d["K_e"] for d in draws]),
            "delay_ms": np.array([d["F_delay"] * h * 1e3 for d in draws])}
