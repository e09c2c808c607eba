"""The tuner's steps (``studies.tuning.tune``, start to report): its arguments checked and the
cost's run prepared, the search space in log space, the start (screened over a range's corners),
IPOPT's search. Each step is a function of what the steps before it made."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from hic_sym.arm.model import inertial_vector
from hic_sym.arm.params import ArmParams
from hic_sym.control.gain_spec import gain_layout
from hic_sym.control.law import gain_sizes
from hic_sym.progress import note
from hic_sym.sim.env_range import EnvironmentRange
from hic_sym.sim.runs import PreparedRun, prepare
from hic_sym.sim.simulate import check_start_pose
from hic_sym.studies.analysis import check_t_settle
from hic_sym.studies.callbacks import Iterations, Margins, Objective
from hic_sym.studies.cost import (
    COST_TERMS,
    DEFAULT_BOUNDS,
    DEFAULT_WEIGHTS,
    RANGE_WEIGHTS,
    TUNABLE,
    Evaluator,
    sample_plants,
    theta_of,
)
from hic_sym.studies.margin import MarginConstraints, range_samples, screen
from hic_sym.studies.stability import SUPERVISOR_OPEN, check_margin
from hic_sym.studies.tune_result import RANGE_FAILURES, TuneError

__all__ = ["TuningSetup", "check_tune_args", "setup_tuning", "SearchSpace", "search_space",
           "start_point", "run_ipopt"]


@dataclass(frozen=True)
class TuningSetup:
    """A tuning's checked arguments and its cost's run (``setup_tuning``).

    Attributes
    ----------
    overrides
        the run's overrides (with ``env``: ``sampling="tick"`` unless given).
    robust, held_out, margin
        the plants (or environments) costed, the held-out runs, the margin (with ``env``).
    free, bounds, weights
        the free gains, their bounds (gain units), the cost's weights.
    t_settle
        the windowed means' start (s).
    impedance_hz
        the impedance regime asked for (Hz).
    base
        the arm the plants are drawn about (the plant's, the controller's or the paper's).
    plants
        the robust mode's plants (``ArmParams``; None without ``robust`` or with ``env``).
    run
        the cost's prepared run (the supervisor's limits opened on the device loop).
    """

    overrides: dict
    robust: int | None
    held_out: int
    margin: float
    free: tuple
    bounds: dict
    weights: dict
    t_settle: float
    impedance_hz: float
    base: ArmParams
    plants: list | None
    run: PreparedRun


def setup_tuning(scenario, jla, free, bounds, weights, robust, t_settle, held_out, seed,
                 impedance_hz, env, margin, overrides: dict) -> TuningSetup:
    """``tune``'s arguments checked and defaulted, and its cost's run prepared (before any code is
    generated); a ValueError names a bad one."""
    if env is not None:
        if not isinstance(env, EnvironmentRange):
            raise ValueError(f"env must be an EnvironmentRange, got {type(env).__name__}")
        margin = check_margin(margin, "margin")
        overrides = {"sampling": "tick", **overrides}  # the device loop, unless asked otherwise
        robust = 16 if robust is None else robust
        held_out = 1000 if held_out is None else held_out
    t_settle = 0.5 if t_settle is None else t_settle
    held_out = 200 if held_out is None else held_out
    free, b, w, t_settle = check_tune_args(free, bounds, weights, robust, t_settle, held_out,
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
    return TuningSetup(overrides, robust, held_out, margin, free, b, w, t_settle, impedance_hz,
                       base, plants, run)


def check_tune_args(free, bounds, weights, robust, t_settle, held_out, defaults):
    """``tune``'s free gains (a tuple), bounds and weights (``defaults`` under the given), checked
    with robust and held_out: a ValueError names the first bad one."""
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


@dataclass(frozen=True)
class SearchSpace:
    """The free entries in log space (``search_space``).

    Attributes
    ----------
    theta0
        the start's gains, stacked (``gain_spec.gain_layout``).
    idx
        the free entries' positions in theta.
    x_names
        their names, ``W_v[0]``, ...
    lbx, ubx
        their bounds' logarithms.
    x0
        the start's logarithms, clipped to the bounds.
    """

    theta0: np.ndarray
    idx: np.ndarray
    x_names: tuple
    lbx: np.ndarray
    ubx: np.ndarray
    x0: np.ndarray


def search_space(run: PreparedRun, free: tuple, b: dict) -> SearchSpace:
    """The free gains' entries of ``run`` in log space, within the bounds ``b`` (gain units)."""
    theta0 = theta_of(run.args)
    sizes = gain_sizes(run.ctrl.n)
    lay = gain_layout(run.ctrl.n)
    idx = np.concatenate([np.arange(lay.size)[lay[k]] for k in free])
    x_names = tuple(f"{k}[{i}]" for k in free for i in range(sizes[k]))
    lbx = np.concatenate([[math.log(b[k][0])] * sizes[k] for k in free])
    ubx = np.concatenate([[math.log(b[k][1])] * sizes[k] for k in free])
    x0 = np.clip(np.log(np.maximum(theta0[idx], 1e-300)), lbx, ubx)
    return SearchSpace(theta0, idx, x_names, lbx, ubx, x0)


def start_point(setup: TuningSetup, space: SearchSpace, env, seed: int):
    """The cost's ``Evaluator`` (its code built), the range's ``MarginConstraints`` (None without
    ``env``), the start x0 (with ``env``: the best screened candidate that holds the margin at the
    range's corners; a TuneError if none does) and the seconds they took."""
    run, margin = setup.run, setup.margin
    t_build = time.perf_counter()
    ev = Evaluator(run, setup.t_settle, setup.weights, None if setup.plants is None
                   else np.array([inertial_vector(p) for p in setup.plants]),
                   samples=range_samples(env, run, int(setup.robust), seed)
                   if env is not None else None)
    margins, x0 = None, space.x0
    if env is not None:  # start from the best screened candidate that holds the margin
        margins = MarginConstraints(run, env, margin)
        found = screen(ev, margins, space.theta0, space.idx, space.lbx, space.ubx, seed=seed)
        note(
            f"tune: {found['held']} of {found['count']} screened gain sets hold margin {margin:g} "
            f"over the range's corners (lowest rho {found['best_rho']:.5f})")
        if found["x"] is None:
            why = margins.worst_words(found["best_theta"], float(run.args["h"][0]))
            raise TuneError(
                f"no gains within the bounds hold margin {margin:g} over {env.describe()}: of "
                f"{found['count']} screened gain sets none did; the most stable one fails {why} "
                "(widen the bounds, free more gains, or narrow the range)",
                RANGE_FAILURES[0], {}, math.inf)
        x0 = found["x"]
    return ev, margins, x0, time.perf_counter() - t_build


def run_ipopt(tuner, setup: TuningSetup, space: SearchSpace, margins, x0, max_iter: int,
              tol: float):
    """IPOPT's search from x0 (limited-memory Hessian, no scaling; with ``margins``, rho <= 1 -
    1.1 margin at each corner): its solution, its stats and its seconds."""
    run, margin, free, idx = setup.run, setup.margin, setup.free, space.idx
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
    sol = solver(x0=x0, lbx=space.lbx, ubx=space.ubx, **bounds_g)
    seconds = time.perf_counter() - t0
    return sol, solver.stats(), seconds
