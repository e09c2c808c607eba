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

import numpy as np

from hic_sym.control.gains import ControllerGains
from hic_sym.sim.env_range import EnvironmentRange
from hic_sym.sim.simulate import simulate
from hic_sym.sim.step_size import one_warning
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
from hic_sym.studies.margin import held_out_check, range_pick
from hic_sym.studies.stability import DEFAULT_MARGIN, stability_map
from hic_sym.studies.tune_result import (
    RANGE_FAILURES,
    TuneError,
    TuneResult,
    load_overrides,
    search_failure,
)
from hic_sym.studies.tune_search import run_ipopt, search_space, setup_tuning, start_point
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
    st = setup_tuning(scenario, jla, free, bounds, weights, robust, t_settle, held_out, seed,
                      impedance_hz, env, margin, overrides)
    space = search_space(st.run, st.free, st.bounds)
    ev, margins, x0, build_seconds = start_point(st, space, env, seed)
    tuner = LogSpaceTuner(ev, space.theta0, space.idx)
    J0, terms0 = ev.cost(tuner.theta(x0))
    if not math.isfinite(J0):
        raise ValueError("the starting gains diverge: give finite-cost starting gains as overrides")
    sol, stats, seconds = run_ipopt(tuner, st, space, margins, x0, max_iter, tol)
    x_opt, J_opt, certificate, checked = _outcome(scenario, jla, env, st, space, tuner, margins,
                                                  np.asarray(sol["x"]).ravel(), stats, x0,
                                                  max_iter, seed)
    return _report(scenario, jla, env, st, space, ev, tuner, (x_opt, J_opt, certificate, checked),
                   (J0, terms0), stats, (seconds, build_seconds), seed)


def _outcome(scenario, jla, env, st, space, tuner, margins, x_opt, stats, x0, max_iter: int,
             seed: int):
    """IPOPT's point x_opt, or the cheapest seen if it is cheaper (or IPOPT's is not finite), or,
    for a range, the cheapest seen that holds it: (x, J, certificate, held-out check); a
    ``search_failure`` if IPOPT failed (for a range, unless it ended in ``RANGE_SEARCH_ENDS``)."""
    status, success = stats["return_status"], bool(stats["success"])
    J_opt = tuner.f(x_opt)
    if margins is None and (not math.isfinite(J_opt) or tuner.best_J < J_opt):
        x_opt, J_opt = tuner.best_x, tuner.best_J
    n, sim_kw = st.run.ctrl.n, dict(st.overrides)
    # for a range, the points IPOPT saw are a result when one holds the range (certified and run
    # on held-out draws below), however its search ended (RANGE_SEARCH_ENDS)
    if not success and not (env is not None and status in RANGE_SEARCH_ENDS):
        best_x = tuner.best_x
        lo, hi = np.exp(space.lbx), np.exp(space.ubx)
        raise search_failure(
            status, int(stats.get("iter_count", 0)), max_iter, tuner, st.free,
            near_bounds(space.x_names, np.exp(best_x), lo, hi) if best_x is not None else [],
            overrides_of(tuner.theta(best_x), n, st.free) if best_x is not None else {},
            lambda best: run_metrics(simulate(scenario, jla, **{**sim_kw, **best}), st.t_settle))
    if env is None:
        return x_opt, J_opt, None, None
    # the cheapest point seen that holds the whole range
    return _range_result(scenario, jla, env, st, tuner, x0, seed, int(stats.get("iter_count", 0)))


def _report(scenario, jla, env, st, space, ev, tuner, picked, start, stats, timing,
            seed: int) -> TuneResult:
    """The ``TuneResult`` of the gains at ``picked`` = (x, J, certificate, held-out check): their
    cost's terms, the runs before and after them (from ``start`` = (J0, terms0)), the robust
    report, the warnings, IPOPT's ``stats`` and the ``timing`` (search, build) in seconds."""
    x_opt, J_opt, certificate, checked = picked
    J0, terms0 = start
    n, sim_kw = st.run.ctrl.n, dict(st.overrides)
    lo, hi = np.exp(space.lbx), np.exp(space.ubx)
    theta = tuner.theta(x_opt)
    tuned = overrides_of(theta, n, st.free)
    _, terms1 = ev.cost(theta)
    before = simulate(scenario, jla, **sim_kw)
    after = simulate(scenario, jla, **{**sim_kw, **tuned})
    robust_info = _robust_info(scenario, jla, st, ev, theta, tuned, checked, env, seed)
    gains = ControllerGains(**overrides_of(theta, n))
    found = tuned_run_warnings(before, after, gains,
                               near_bounds(space.x_names, theta[space.idx], lo, hi),
                               st.impedance_hz)
    return TuneResult(
        gains=gains, overrides=tuned, free=st.free, x_names=space.x_names, cost_before=J0,
        cost_after=float(J_opt),
        terms_before={k: float(v) for k, v in terms0.items()},
        terms_after={k: float(v) for k, v in terms1.items()},
        weights=st.weights, t_settle=st.t_settle, metrics_before=run_metrics(before, st.t_settle),
        metrics_after=run_metrics(after, st.t_settle), status=stats["return_status"],
        success=bool(stats["success"]), iterations=int(stats.get("iter_count", 0)),
        iteration_history={k: list(map(float, v)) for k, v in stats.get("iterations", {}).items()
                           if k in ("obj", "inf_pr", "inf_du", "alpha_pr")},
        evaluations=ev.evaluations, rejected=tuner.rejected, seconds=timing[0],
        build_seconds=timing[1], robust=robust_info,
        warnings=tuple(found), environment=None if env is None else env.as_dict(),
        margin=None if env is None else st.margin, certificate=certificate,
    )


def _range_result(scenario, jla, env, st, tuner, x0, seed: int, iterations: int):
    """The cheapest point IPOPT saw that holds the range ``env``, certified over it and run on the
    held-out draws: (x, J, certificate, held-out check); a TuneError says what each candidate
    failed when none holds it."""
    n, sim_kw, margin = st.run.ctrl.n, dict(st.overrides), st.margin
    h = float(st.run.args["h"][0])
    tests = env.draws(int(st.held_out), seed + 1, st.base, h, st.run.N) if st.held_out else []
    picked = range_pick(
        tuner, margin, x0, lambda x: overrides_of(tuner.theta(x), n, st.free),
        lambda tuned: stability_map(scenario, jla, env=env, margin=margin, **{**sim_kw, **tuned}),
        (lambda tuned: held_out_check(scenario, jla, tests, sim_kw, tuned, st.t_settle, seed + 1))
        if tests else None)
    if isinstance(picked, list):  # what each candidate failed: no gains are handed over
        raise TuneError(
            f"no tuned gains hold the range, so none are given: of the {len(picked)} cheapest "
            f"points that hold margin {margin:g} at its corners, {'; '.join(picked)}",
            RANGE_FAILURES[1], {}, math.inf,
            advice=("narrow the range (--walls, --delays, --mass-spread)", "free more gains",
                    "widen the bounds"),
            iterations=iterations)
    return picked


def _robust_info(scenario, jla, st, ev, theta, tuned, checked, env, seed: int) -> dict | None:
    """The robust mode's (or the range's) report: the per-plant costs' worst and mean and the
    held-out check (the range's ``checked``, or ``held_out`` plants drawn with seed + 1)."""
    if st.plants is None and env is None:
        return None
    per = ev.per_plant(theta)
    info = {"plants": len(per), "worst_cost": float(per.max()), "worst_index": int(per.argmax()),
            "mean_cost": float(per.mean())}
    if checked is not None:
        info["held_out"] = checked
    elif st.held_out:
        tests = [{"plant": p} for p in sample_plants(st.base, int(st.held_out), seed + 1)]
        info["held_out"] = held_out_check(scenario, jla, tests, dict(st.overrides), tuned,
                                          st.t_settle, seed + 1)
    return info
