"""Gain tuning through the compiled closed loop: ``tune`` and ``TuneResult``.

The whole horizon is one CasADi graph, so a cost on the run and its exact gradient with respect to
every gain come from CasADi's reverse-mode AD through all N RK4 steps. Both are generated to C as
the unit ``hic_tune`` (``hic_tune_cost``: the cost and its terms; ``hic_tune_grad``: the same and
the gradient, one forward and one backward sweep), built on first use into
``generated/cache/<hash>/`` with the staleness rules of the other units (``codegen.extra_library``).
IPOPT (``casadi.nlpsol``) searches the free gains in log space, within bounds, with a limited-memory
(L-BFGS) Hessian.

**The cost**, on the run from ``t_settle`` (default 0.5 s) to T, each term a time average. It is a
cost, smooth for the optimiser, not the package's metrics: what ``tune`` reports (``run_metrics``)
are the tracking metric ``analysis.max_tracking_error`` and the force metric
``analysis.rms_force_error``.

- ``position``: ``|S (x - x_d)|^2``, the squared error on the position-controlled axes (mm^2);
- ``force``: ``|(I - S)(F_e - F_d)|^2``, the squared force error on the force-controlled axes (N^2);
- ``effort``: ``|tau|^2`` ((N m)^2);
- ``limits``: the squared angle by which each joint is beyond its limits, summed (deg^2): zero
  within the limits and continuously differentiable, so the trade-off with a path that leaves the
  workspace is a weight the user sets, not a hidden constraint.

J = sum_i weights[i] * term_i. A run that diverges (the state non-finite, the energy grown by more
than E_max, the hand deeper than p_max in the wall) costs +inf, which IPOPT's line search rejects;
so does a run whose gradient is not finite: its closed loop is locally unstable (bounded only by a
saturation, its sensitivities growing exponentially over the steps), so its gradient means nothing.

**Why limited-memory.** The gradient costs one reverse sweep whatever the number of free gains; an
exact Hessian would cost one forward-over-reverse sweep per free gain (and second-order code for the
whole horizon). IPOPT with L-BFGS converges on the problems here in tens of iterations, each one
gradient, so it is the faster choice (docs/tuning.md; ``hic-sym bench`` times a gradient and a whole
tuning).

**Robust mode** (``robust=N``): the cost is averaged over N plants whose link masses and inertias
are drawn uniformly within +-20 % (seeded), through the horizon with the plant's inertia as an
input, the cost and gradient over the plants one mapped call on the available threads; the worst
sample is reported, and the tuned gains are checked on ``held_out`` plants (their metrics reduced in
the generated loop, ``simulate_batch(..., metrics=True)``) drawn with another seed.
"""

from __future__ import annotations

import math
import time

import casadi as ca
import numpy as np

from hic_sym.arm.model import inertial_vector
from hic_sym.arm.params import ArmParams
from hic_sym.control.gain_spec import gain_layout
from hic_sym.control.gains import ControllerGains
from hic_sym.control.law import gain_sizes
from hic_sym.progress import note
from hic_sym.sim.env_range import EnvironmentRange
from hic_sym.sim.runs import prepare
from hic_sym.sim.simulate import check_start_pose, simulate
from hic_sym.sim.step_size import one_warning
from hic_sym.studies.analysis import check_t_settle
from hic_sym.studies.callbacks import Iterations, Margins, Objective
from hic_sym.studies.cost import (  # noqa: F401 (part of tuning's API)
    COST_TERMS,
    DEFAULT_BOUNDS,
    DEFAULT_WEIGHTS,
    RANGE_WEIGHTS,
    TERM_UNITS,
    TUNABLE,
    Evaluator,
    LogSpaceTuner,
    cost_of,
    overrides_of,
    run_metrics,
    sample_plants,
    theta_of,
    tune_library,
)
from hic_sym.studies.margin import (
    MarginConstraints,
    held_out_check,
    range_pick,
    range_samples,
    screen,
)
from hic_sym.studies.stability import DEFAULT_MARGIN, SUPERVISOR_OPEN, check_margin, stability_map
from hic_sym.studies.tune_result import (
    RANGE_FAILURES,
    TuneError,
    TuneResult,
    load_overrides,
    search_failure,
)
from hic_sym.studies.tune_warnings import (  # noqa: F401 (part of tuning's API)
    IMPEDANCE_HZ,
    near_bounds,
    tuned_run_warnings,
)

__all__ = ["TuneError", "TuneResult", "load_overrides", "tune", "RANGE_FAILURES",
           "RANGE_SEARCH_ENDS"]

RANGE_SEARCH_ENDS = ("Maximum_Iterations_Exceeded", "Error_In_Step_Computation",
                     "Restoration_Failed")
"""IPOPT's ends of a range tuning's search after which the cheapest point it saw that holds the
range is still the result: the result is accepted on the certificate over the whole range and on
held-out device runs (``studies.margin.range_pick``), not on IPOPT's convergence, which a cost
with diverging trial points (a device loop near its stability boundary) seldom reaches. Its status
is recorded in gains.json."""

def _check_args(free, bounds, weights, robust, t_settle, held_out, defaults):
    if isinstance(free, str):
        free = tuple(f for f in free.split(",") if f)
    free = tuple(free)
    if not free:
        raise ValueError("free must name at least one gain, got none")
    for name in free:
        if name not in TUNABLE:
            raise ValueError(
                f"free: unknown or non-tunable gain {name!r}; tunable gains are "
                f"{', '.join(TUNABLE)}")
    if len(set(free)) != len(free):
        raise ValueError(f"free names a gain twice: {', '.join(free)}")
    b = {k: DEFAULT_BOUNDS[k] for k in free}
    for k, v in (bounds or {}).items():
        if k not in free:
            raise ValueError(f"bounds: {k!r} is not a free gain (free: {free})")
        try:
            lo, hi = (float(x) for x in v)
        except (TypeError, ValueError):
            raise ValueError(f"bounds[{k!r}] must be (lower, upper), got {v!r}") from None
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise ValueError(f"bounds[{k!r}] must be finite, got {v!r}")
        if not 0 < lo < hi:
            raise ValueError(f"bounds[{k!r}] must satisfy 0 < lower < upper (log space), got {v!r}")
        b[k] = (lo, hi)
    w = dict(defaults)
    for k, v in (weights or {}).items():
        if k not in COST_TERMS:
            raise ValueError(f"weights: unknown term {k!r}; terms are {COST_TERMS}")
        try:
            v = float(v)
        except (TypeError, ValueError):
            raise ValueError(f"weights[{k!r}] must be a number, got {v!r}") from None
        if not math.isfinite(v) or v < 0:
            raise ValueError(f"weights[{k!r}] must be finite and >= 0, got {v!r}")
        w[k] = v
    if robust is not None and (int(robust) != robust or robust < 1):
        raise ValueError(f"robust must be a positive whole number of plants, got {robust!r}")
    if int(held_out) != held_out or held_out < 0:
        raise ValueError(f"held_out must be a whole number >= 0, got {held_out!r}")
    return free, b, w, t_settle  # t_settle: checked against the run's T by check_t_settle


@one_warning()  # one StepSizeWarning a tuning, for the stiffest of its runs
def tune(scenario="hic", jla: bool = True, free=("W_v", "B_d", "K_d", "M_d"),
         bounds: dict | None = None,
         weights: dict | None = None, robust: int | None = None, t_settle: float | None = None,
         max_iter: int = 100,
         tol: float = 1e-6, held_out: int | None = None, seed: int = 0,
         impedance_hz: float = IMPEDANCE_HZ,
         env: EnvironmentRange | None = None, margin: float = DEFAULT_MARGIN,
         **overrides) -> TuneResult:
    """Tune the free gains of a scenario by IPOPT on the compiled closed loop's cost and gradient.

    Parameters
    ----------
    scenario, jla, overrides
        the run, as for ``simulate``; the overrides' gains are the start.
    free
        gain names (``TUNABLE``), or a comma-separated string; every entry of each is free
        (W_v has one per joint).
    bounds
        {gain: (lower, upper)} in the gain's units, replacing ``DEFAULT_BOUNDS``; 0 < lower < upper.
    weights
        {term: weight >= 0} over ``COST_TERMS``, replacing ``DEFAULT_WEIGHTS``'s (with ``env``,
        ``RANGE_WEIGHTS``': the tracking metric's square over the whole run, the landing included).
    robust
        N plants (+-20 % masses and inertias, seeded by ``seed``) to average the cost over;
        the result is then checked on ``held_out`` plants drawn with seed + 1 (None: 200; with
        ``env``, 1000 environments of the range, and gains that diverge in any are not a result).
    t_settle
        the windowed means start here (s), in [0, T); None: 0.5 s.
    max_iter, tol
        IPOPT's ``max_iter`` and ``tol``: its iterations' limit and its convergence tolerance.
    impedance_hz
        the impedance regime asked for: a tuned target whose natural frequency sqrt(K_d / M_d) / 2
        pi exceeds it on a position-controlled axis is flagged in ``warnings`` (default
        ``IMPEDANCE_HZ``, 10 Hz).
    env
        tune for a declared range of environments (``sim.env_range.EnvironmentRange``): the run
        on the device loop (``sampling="tick"`` unless given), the cost averaged over ``robust``
        (default 16) environments drawn from the range (walls, delays, plants, noise; seeded),
        plus the penalty on the stability margin at the range's corners (``studies.margin``);
        the tuned gains are then certified over the whole range (``studies.stability``), and a
        TuneError says where they fail when they do; ``held_out`` environments drawn with seed
        + 1 check them.
    margin
        the margin 1 - rho the gains must hold over ``env``, in (0, 1) (``DEFAULT_MARGIN``).

    Notes
    -----
    Progress: one line per IPOPT iteration on stderr (``hic_sym.progress``; off when quiet): the
    cost and the two metrics (with ``robust``, their means over the plants).

    Raises ValueError for bad arguments (naming them), TuneError when IPOPT fails (with its status,
    the best iterate, its metrics and what to try).
    """
    if env is not None:
        if not isinstance(env, EnvironmentRange):
            raise ValueError(f"env must be an EnvironmentRange, got {type(env).__name__}")
        margin = check_margin(margin, "margin")
        overrides = {"sampling": "tick", **overrides}  # the device loop, unless asked otherwise
        robust = 16 if robust is None else robust
        held_out = 1000 if held_out is None else held_out
    t_settle = 0.5 if t_settle is None else t_settle
    held_out = 200 if held_out is None else held_out
    free, b, w, t_settle = _check_args(free, bounds, weights, robust, t_settle, held_out,
                                       DEFAULT_WEIGHTS if env is None else RANGE_WEIGHTS)
    impedance_hz = float(impedance_hz)
    if not (math.isfinite(impedance_hz) and impedance_hz > 0):
        raise ValueError(f"impedance_hz must be a positive number (Hz), got {impedance_hz!r}")
    base = next((overrides[k] for k in ("plant", "ctrl") if overrides.get(k) is not None),
                ArmParams.paper())
    plants = sample_plants(base, int(robust), seed) if robust and env is None else None
    # the cost's runs: the device loop with its supervisor's limits opened (SUPERVISOR_OPEN, unless
    # given), so that IPOPT sees the law's cost rather than a latch's step; the held-out check, the
    # certificate and the metrics reported run the device as it is, the supervisor on
    costed = {**(SUPERVISOR_OPEN if overrides.get("sampling") == "tick" else {}), **overrides}
    run = prepare(scenario, jla, {k: v for k, v in costed.items() if not (robust and k == "plant")},
                  uncertain_plant=bool(robust))
    t_settle = check_t_settle(t_settle, run.N * float(np.ravel(run.args["h"])[0]))
    check_start_pose(run)  # before the cost's code is generated
    theta0 = theta_of(run.args)
    sizes = gain_sizes(run.ctrl.n)
    lay = gain_layout(run.ctrl.n)
    idx = np.concatenate([np.arange(lay.size)[lay[k]] for k in free])
    x_names = tuple(f"{k}[{i}]" for k in free for i in range(sizes[k]))
    lbx = np.concatenate([[math.log(b[k][0])] * sizes[k] for k in free])
    ubx = np.concatenate([[math.log(b[k][1])] * sizes[k] for k in free])
    x0 = np.clip(np.log(np.maximum(theta0[idx], 1e-300)), lbx, ubx)

    t_build = time.perf_counter()
    ev = Evaluator(run, t_settle, w, None if plants is None
                   else np.array([inertial_vector(p) for p in plants]),
                   samples=range_samples(env, run, int(robust), seed) if env is not None else None)
    margins = None
    if env is not None:  # start from the best screened candidate that holds the margin
        margins = MarginConstraints(run, env, margin)
        found = screen(ev, margins, theta0, idx, lbx, ubx, seed=seed)
        note(
            f"tune: {found['held']} of {found['count']} screened gain sets hold margin {margin:g} "
            f"over the range's corners (lowest rho {found['best_rho']:.5f})")
        if found["x"] is None:
            why = margins.worst_words(found["best_theta"], float(run.args["h"][0]))
            raise TuneError(
                f"no gains within the bounds hold margin {margin:g} over {env.describe()}: of "
                f"{found['count']} screened gain sets none did; the most stable one fails {why} "
                "(widen the bounds, free more gains, or narrow the range)",
                            RANGE_FAILURES[0], {},
                            math.inf)
        x0 = found["x"]
    build_seconds = time.perf_counter() - t_build
    tuner = LogSpaceTuner(ev, theta0, idx)
    J0, terms0 = ev.cost(tuner.theta(x0))
    if not math.isfinite(J0):
        raise ValueError("the starting gains diverge: give finite-cost starting gains as overrides")

    t0 = time.perf_counter()
    obj = Objective(tuner)
    x = ca.MX.sym("x", len(idx))
    opts = {"ipopt.hessian_approximation": "limited-memory", "ipopt.max_iter": int(max_iter),
            "ipopt.tol": float(tol),
            "ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False,
            "show_eval_warnings": False,
            # the cost is scaled so that J is O(1..1e3); IPOPT's gradient-based scaling would undo
            # that
            "ipopt.nlp_scaling_method": "none",
            "iteration_callback": Iterations(tuner, bool(np.any(np.asarray(run.args["S"]) == 0.0)))}
    note(
        f"tune: IPOPT on {len(idx)} free entries ({', '.join(free)}), at most {int(max_iter)} "
        f"iterations")
    nlp, bounds_g = {"x": x, "f": obj(x)}, {}
    # rho_i <= 1 - margin at each point, 10 % inside it: the certificate's grid is finer
    if margins is not None:
        cons = Margins(tuner, margins)
        nlp["g"] = cons(x)
        bounds_g = {"lbg": -np.inf, "ubg": 1.0 - 1.1 * margin}
        opts["ipopt.constr_viol_tol"] = 1e-6 * margin
        # the barrier's first weight against the cost's scale (J ~ 0.01..10): IPOPT's 0.1 over the
        # points' slacks of ~1e-3 (-0.1 log 1e-3 each, ~50 in all) would push the gains inward,
        # whatever they cost
        opts["ipopt.mu_init"] = 1e-5
    solver = ca.nlpsol("hic_tune", "ipopt", nlp, opts)
    sol = solver(x0=x0, lbx=lbx, ubx=ubx, **bounds_g)
    seconds = time.perf_counter() - t0
    stats = solver.stats()
    status = stats["return_status"]
    success = bool(stats["success"])
    x_opt = np.asarray(sol["x"]).ravel()
    J_opt = tuner.f(x_opt)
    if margins is None and (not math.isfinite(J_opt) or tuner.best_J < J_opt):
        x_opt, J_opt = tuner.best_x, tuner.best_J
    theta = tuner.theta(x_opt)

    n = run.ctrl.n
    tuned = overrides_of(theta, n, free)
    sim_kw = dict(overrides)
    lo, hi = np.exp(lbx), np.exp(ubx)
    # for a range, the points IPOPT saw are a result when one holds the range (certified and run
    # on held-out draws below), however its search ended (RANGE_SEARCH_ENDS)
    if not success and not (env is not None and status in RANGE_SEARCH_ENDS):
        best_x = tuner.best_x
        raise search_failure(status, int(stats.get("iter_count", 0)), max_iter, tuner, free,
                       near_bounds(x_names, np.exp(best_x), lo, hi) if best_x is not None else [],
                       overrides_of(tuner.theta(best_x), n, free) if best_x is not None else {},
                       lambda best: run_metrics(simulate(scenario, jla, **{**sim_kw, **best}),
                                                t_settle))
    certificate = checked = None
    # the cheapest point seen that holds the whole range, certified and on held-out runs
    if env is not None:
        h = float(run.args["h"][0])
        tests = env.draws(int(held_out), seed + 1, base, h, run.N) if held_out else []
        picked = range_pick(
            tuner, margin, x0, lambda x: overrides_of(tuner.theta(x), n, free),
            lambda tuned: stability_map(scenario, jla, env=env, margin=margin,
                                        **{**sim_kw, **tuned}),
            (lambda tuned: held_out_check(scenario, jla, tests, sim_kw, tuned, t_settle, seed + 1))
            if tests else None)
        if isinstance(picked, list):  # what each candidate failed: no gains are handed over
            raise TuneError(
                f"no tuned gains hold the range, so none are given: of the "
                f"{len(picked)} cheapest points "
                f"that hold margin {margin:g} at its corners, {'; '.join(picked)}",
                            RANGE_FAILURES[1],
                            {}, math.inf,
                            advice=("narrow the range (--walls, --delays, --mass-spread)",
                                                  "free more gains", "widen the bounds"),
                            iterations=int(stats.get("iter_count", 0)))
        x_opt, J_opt, certificate, checked = picked
        theta = tuner.theta(x_opt)
        tuned = overrides_of(theta, n, free)
    _, terms1 = ev.cost(theta)
    before = simulate(scenario, jla, **sim_kw)
    after = simulate(scenario, jla, **{**sim_kw, **tuned})
    robust_info = None
    if plants is not None or env is not None:
        per = ev.per_plant(theta)
        robust_info = {"plants": len(per), "worst_cost": float(per.max()),
                       "worst_index": int(per.argmax()),
                       "mean_cost": float(per.mean())}
        if checked is not None:
            robust_info["held_out"] = checked
        elif held_out:
            tests = [{"plant": p} for p in sample_plants(base, int(held_out), seed + 1)]
            robust_info["held_out"] = held_out_check(scenario, jla, tests, sim_kw, tuned, t_settle,
                                                     seed + 1)
    gains = ControllerGains(**overrides_of(theta, n))
    found = tuned_run_warnings(before, after, gains, near_bounds(x_names, theta[idx], lo, hi),
                               impedance_hz)
    return TuneResult(
        gains=gains, overrides=tuned, free=free, x_names=x_names, cost_before=J0,
        cost_after=float(J_opt),
        terms_before={k: float(v) for k, v in terms0.items()},
        terms_after={k: float(v) for k, v in terms1.items()},
        weights=w, t_settle=t_settle, metrics_before=run_metrics(before, t_settle),
        metrics_after=run_metrics(after, t_settle), status=status, success=success,
        iterations=int(stats.get("iter_count", 0)),
        iteration_history={k: list(map(float, v)) for k, v in stats.get("iterations", {}).items()
                           if k in ("obj", "inf_pr", "inf_du", "alpha_pr")},
        evaluations=ev.evaluations, rejected=tuner.rejected, seconds=seconds,
        build_seconds=build_seconds, robust=robust_info,
        warnings=tuple(found), environment=None if env is None else env.as_dict(),
        margin=None if env is None else margin, certificate=certificate,
    )

