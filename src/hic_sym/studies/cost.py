"""The tuning cost: its terms and weights, the gains' search bounds, the compiled cost and AD
gradient (``hic_tune``, generated on demand), its evaluator and the metrics a tuned run reports.

The compiled cost is the metric horizon's (``sim.horizon.build_horizon(..., metrics=True)``):
its terms are the run metrics' windowed means from t_settle (``sim.metrics.window_means``), its
divergence the metrics' (``sim.metrics.DIVERGENCE_CHECKS``), its progress-line tracking the tracking
metric, so no metric is written here a second time but in ``cost_of``, the numpy cost over a
finished run's logs that checks it."""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from hic_sym.arm.params import ArmParams
from hic_sym.codegen import build as codegen
from hic_sym.control.gain_spec import TUNING_BOUNDS, gain_layout
from hic_sym.control.law import GAIN_NAMES
from hic_sym.control.tick import TICK_PARAMS
from hic_sym.sim.batch import metric_horizon, metric_inputs
from hic_sym.sim.metrics import METRIC_NAMES, WINDOW_TERMS
from hic_sym.sim.results import SimResult
from hic_sym.studies.analysis import check_t_settle

__all__ = ["COST_TERMS", "TERM_UNITS", "DEFAULT_WEIGHTS", "DEFAULT_BOUNDS", "TUNABLE",
           "overrides_of", "RANGE_WEIGHTS", "cost_functions", "tune_library", "available_threads",
           "theta_of", "Evaluator", "LogSpaceTuner", "cost_of", "run_metrics", "sample_plants",
           "SAMPLED"]

COST_TERMS = ("position", "force", "effort", "limits", "peak")
TERM_UNITS = {"position": "mm^2", "force": "N^2", "effort": "(N m)^2", "limits": "deg^2",
              "peak": "mm^2"}
DEFAULT_WEIGHTS = {"position": 1.0, "force": 1.0, "effort": 1e-6, "limits": 0.0, "peak": 0.0}
"""mm^2 and N^2 count alike; the effort's 1e-4 makes 10 N m of RMS torque cost as much as 0.1 mm of
RMS error; the joint-limit penalty is off unless asked for (the paper's paths leave the workspace);
the peak (the tracking metric squared, over the whole run: the landing included) is off in a nominal
tuning and on in a range tuning (``RANGE_WEIGHTS``)."""
RANGE_WEIGHTS = {**DEFAULT_WEIGHTS, "peak": 1.0}
"""A range tuning's weights: the tracking metric's square over the whole run counts like the
windowed means, so a landing that flips the elbow or overshoots before t_settle costs what it
costs the patient (the means from t_settle alone saw none of it)."""

# Physical bounds (the gain's units) applied to every entry of a free gain; log space needs them >
# 0.
DEFAULT_BOUNDS = TUNING_BOUNDS  # the tuner's bounds, from the gains' table (control.gain_spec)
TUNABLE = tuple(DEFAULT_BOUNDS)  # every gain input but the selectors S and jla
_DEG = 180.0 / math.pi
# m^2 -> mm^2, rad^2 -> deg^2
_TERM_SCALE = {"position": 1e6, "force": 1.0, "effort": 1.0, "limits": _DEG**2}


def overrides_of(theta, n: int, names=GAIN_NAMES) -> dict:
    """The gains ``names`` of a stacked theta (``GAIN_NAMES`` order, ``theta_of``'s inverse) as
    ``simulate`` overrides: a tuple per vector gain, a float per scalar one."""
    parts = gain_layout(n).split(np.asarray(theta, dtype=float))
    return {k: tuple(float(u) for u in parts[k]) if parts[k].size > 1 else float(parts[k][0])
            for k in names}


def cost_functions(config: codegen.BuildConfig, device: bool = False) -> list[ca.Function]:
    """``hic_tune_cost(theta, s0, h, wall, ref, F_delay, tank, [inertial,] noise, t_settle, weights,
    bounds) -> J, terms, diverged, track`` and ``hic_tune_grad`` (the same, and ``grad``,
    dJ/dtheta), where theta is every gain input of the controller stacked in ``GAIN_NAMES`` order
    and bounds = (E_max, p_max).

    One run of the metric horizon (``build_horizon(..., metrics=True)`` of the loop logging
    ``sim.metrics.METRIC_LOGS``, ``sim.batch.metrics_config``): the terms are its ``window`` means
    from t_settle (``sim.metrics.window_means``: the squares of the position RMS in mm, of the force
    metric, of the effort RMS and of the joint-limit RMS in deg; a term over an empty axis set is
    0), track is the tracking metric (``TRACKING_METRIC``, m; NaN without a position-controlled
    axis), for the progress lines, and diverged is the metric horizon's divergence
    (``sim.metrics.DIVERGENCE_CHECKS``: a non-finite state, the energy past E_max, the hand deeper
    than p_max), where J is +inf. With ``device`` (a run with ``sampling="tick"``) the run is the
    device loop's metric horizon (``build_device_horizon(..., metrics=True)``) and the tick's dt,
    f_c, dtau_max and k_stale are inputs after tank (and inertial)."""
    # with device, the tick's parameters are inputs too
    horizon = metric_horizon(config, device, "horizon")
    n = config.ctrl.n
    lay = gain_layout(n)
    theta = ca.MX.sym("theta", lay.size)
    gains = lay.split(theta)
    ins = {k: ca.MX.sym(k, horizon.sparsity_in(k)) for k in ("s0", "h", "wall", "ref", "F_delay",
            "tank")}
    if config.uncertain_plant:
        ins["inertial"] = ca.MX.sym("inertial", horizon.sparsity_in("inertial"))
    ins.update({k: ca.MX.sym(k, horizon.sparsity_in(k)) for k in TICK_PARAMS if device})
    ins["noise"] = ca.MX.sym("noise", horizon.sparsity_in("noise"))
    settle, weights, bounds = ca.MX.sym("t_settle"), ca.MX.sym("weights",
            len(COST_TERMS)), ca.MX.sym("bounds", 2)
    out = horizon(**ins, **gains, t_settle=settle, bounds=bounds)
    metrics = dict(zip(METRIC_NAMES, ca.vertsplit(out["metrics"])))
    means = dict(zip(WINDOW_TERMS, ca.vertsplit(out["window"])))
    track = metrics["tracking"]
    # (NaN without a position-controlled axis: none)
    peak = ca.if_else(track == track, 1e6 * track ** 2, 0)
    terms = ca.vertcat(*[_TERM_SCALE[k] * means[m] for k, m in zip(COST_TERMS, WINDOW_TERMS)], peak)
    J = ca.dot(weights, terms)
    diverged = metrics["diverged_step"] >= 0
    J_out = ca.if_else(diverged, np.inf, J)
    in_list = [theta, *ins.values(), settle, weights, bounds]
    in_names = ["theta", *ins.keys(), "t_settle", "weights", "bounds"]
    cost = ca.Function("hic_tune_cost", in_list, [J_out, terms, diverged, track], in_names,
                       ["J", "terms", "diverged", "track"])
    grad = ca.Function("hic_tune_grad", in_list, [J_out, terms, diverged, track,
                                                  ca.gradient(J, theta)], in_names,
                       ["J", "terms", "diverged", "track", "grad"])
    return [cost, grad]


def tune_library(config: codegen.BuildConfig, device: bool = False) -> Path:
    """The shared library of the ``hic_tune`` unit (``hic_tune_cost``, ``hic_tune_grad``;
    ``device``: on the device loop, ``hic_tune_device``) for this build config, generated and
    compiled on first use, regenerated when stale (``codegen.extra_library``)."""
    modules = ("studies/cost", "sim/metrics", "sim/batch") + ("sim/device_horizon",
            "control/tick") * bool(device)
    return codegen.extra_library("hic_tune_device" if device else "hic_tune",
                                 lambda: cost_functions(config, device),
                                 {"tune": config.describe(), "device": bool(device)}, modules)


def available_threads() -> int:
    """The threads this process may run on (its CPU affinity; the core count where that is
    unknown)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


SAMPLED = ("wall", "F_delay", "noise", "inertial")
"""The inputs a robust cost may vary per sample (``Evaluator``'s ``samples``)."""


def theta_of(args: dict) -> np.ndarray:
    """The gain inputs of a prepared run's arguments, stacked in ``GAIN_NAMES`` order."""
    return np.concatenate([np.atleast_1d(args[k]).astype(float) for k in GAIN_NAMES])


class Evaluator:
    """The compiled cost (and gradient) of one prepared run, or of the mean over several plants.

    ``cost(theta)`` -> (J, terms), ``grad(theta)`` -> (J, terms, dJ/dtheta); a non-finite J is +inf.
    After each call ``last_metrics`` holds that point's two metrics, ``tracking_mm`` (the tracking
    metric, from the compiled run) and ``force_err_N`` (the force metric: the square root of the
    force term, the same mean from t_settle; NaN without a force-controlled axis); with plants,
    their means over the plants. With ``plants`` (inertial vectors, one per row) the run must be
    prepared with ``uncertain_plant`` and J, terms and grad are means over the plants; ``samples``
    varies more of each sample's inputs (``SAMPLED``: the wall, the sensor's delay, the noise (N x 2
    a sample), the plant's inertia: one row per sample each), the environments of a declared range
    (``sim.env_range``) (one mapped call on the available threads, ``available_threads``). A run
    prepared with ``sampling="tick"`` is costed on the device loop
    (``cost_functions(..., device=True)``)."""

    def __init__(self, run, t_settle: float, weights: dict, plants: np.ndarray | None = None,
                 samples: dict | None = None):
        t_settle = check_t_settle(t_settle, run.sc.T)  # before the cost's code is generated
        self.run = run
        self.config = run.config
        so = tune_library(self.config, run.sampling == "tick")
        # the metric horizon's inputs (t_settle, the bounds with inf for a check not made) but the
        # gains
        self.fixed = {k: np.asarray(v, dtype=float) for k, v in metric_inputs(run, t_settle).items()
                      if k not in GAIN_NAMES}
        self.fixed["noise"] = self.fixed["noise"].T
        self.fixed["weights"] = np.array([weights[k] for k in COST_TERMS], dtype=float)
        self.plants = plants
        self._cost = ca.external("hic_tune_cost", str(so))
        self._grad = ca.external("hic_tune_grad", str(so))
        per = {} if samples is None else {k: np.asarray(v, dtype=float) for k, v in samples.items()}
        if plants is not None:
            per["inertial"] = np.asarray(plants, dtype=float)
        if per:
            m = len(next(iter(per.values())))
            threads = available_threads()
            self._cost, self._grad = self._cost.map(m, "thread", threads), self._grad.map(m,
                    "thread", threads)
            for k, v in per.items():  # one column (a block of columns for the noise) per sample
                if k not in SAMPLED or len(v) != m:
                    raise ValueError(
                        f"samples[{k!r}]: one row per sample of {', '.join(SAMPLED)}, {m} samples")
                self.fixed[k] = np.hstack([np.reshape(row, (-1, 2)).T
                                           for row in v]) if k == "noise" else v.reshape(m, -1).T
        self.evaluations = 0
        self.last_metrics: dict = {}
        self._force_axis = bool(np.any(np.asarray(run.args["S"]) == 0.0))

    def _call(self, fn, theta):
        self.evaluations += 1
        out = fn.call({**self.fixed, "theta": np.asarray(theta, dtype=float)})
        J = np.asarray(out["J"], dtype=float).ravel()
        J = np.where(np.isfinite(J), J, np.inf)
        terms = np.asarray(out["terms"], dtype=float).reshape(len(COST_TERMS), -1)
        force = float(
            np.mean(np.sqrt(terms[COST_TERMS.index("force")]))) if self._force_axis else math.nan
        self.last_metrics = {"tracking_mm": 1e3 * float(
            np.mean(np.asarray(out["track"], dtype=float))),
                             "force_err_N": force}
        return J, terms, out

    def cost(self, theta) -> tuple[float, dict]:
        J, terms, _ = self._call(self._cost, theta)
        return float(J.mean()), dict(zip(COST_TERMS, terms.mean(axis=1)))

    def per_plant(self, theta) -> np.ndarray:
        """J for each plant (robust mode), or a one-element array."""
        return self._call(self._cost, theta)[0]

    def grad(self, theta) -> tuple[float, dict, np.ndarray]:
        J, terms, out = self._call(self._grad, theta)
        g = np.asarray(out["grad"], dtype=float).reshape(len(theta), -1).mean(axis=1)
        return float(J.mean()), dict(zip(COST_TERMS, terms.mean(axis=1))), g


@dataclass
class LogSpaceTuner:
    """What IPOPT sees of ``ev``, an ``Evaluator``: maps x (the log of the free entries ``idx`` of
    theta, the others fixed at ``theta0``) to theta, gives J at x (``f``) and its gradient in x
    (``g``), a point whose run diverges or whose gradient is not finite costed +inf with a NaN
    gradient (counted in ``rejected``), and records the best point seen (``best_x``, ``best_J``) and
    each point's two metrics and cost (``metrics``, keyed by ``x.tobytes()``, for the progress lines
    and a range tuning's best feasible point)."""

    ev: Evaluator
    theta0: np.ndarray
    idx: np.ndarray
    best_x: np.ndarray | None = None
    best_J: float = math.inf
    rejected: int = 0
    metrics: dict = field(default_factory=dict, repr=False)
    _last: tuple | None = field(default=None, repr=False)

    @property
    def n_free(self) -> int:
        return len(self.idx)

    def theta(self, x) -> np.ndarray:
        """The gains' theta at ``x``: ``theta0`` with the free entries ``idx`` set to exp(x)."""
        th = self.theta0.copy()
        th[self.idx] = np.exp(x)
        return th

    def _record(self, x, J):
        if J < self.best_J:
            self.best_J, self.best_x = J, np.array(x)

    def _eval(self, x):
        if self._last is None or not np.array_equal(self._last[0], x):
            J, _, grad = self.ev.grad(self.theta(x))
            gx = grad[self.idx] * np.exp(x)  # chain rule through theta = exp(x)
            if not (math.isfinite(J) and np.all(np.isfinite(gx))):
                # diverged, or the sensitivities overflowed: the loop is locally unstable there
                # (e.g. RK4 at its stability edge, sensitivities growing ~1.4x a step), so its
                # gradient means nothing; +inf makes IPOPT's line search step back
                J, gx = math.inf, np.full(self.n_free, np.nan)
                self.rejected += 1
            self._last = (np.array(x), J, gx)
            key = np.asarray(x, dtype=float).tobytes()
            self.metrics[key] = {**self.metrics.get(key, {}), **self.ev.last_metrics, "J": J}
            self._record(x, J)
        return self._last

    def f(self, x) -> float:
        """J at ``x`` (the log of the free entries); each point is costed with its gradient (one
        reverse sweep), so that a point whose gradient is not finite is never accepted."""
        return self._eval(x)[1]

    def g(self, x) -> np.ndarray:
        """dJ/dx at ``x``, from the same evaluation as ``f`` (NaN where the point was rejected)."""
        return self._eval(x)[2]


def cost_of(r: SimResult, t_settle: float, weights: dict | None = None) -> tuple[float, dict]:
    """The tuning cost of a finished run, in numpy from its logged arrays (the compiled cost's
    definition, written a second time, so each checks the other): (J, terms)."""
    w = {**DEFAULT_WEIGHTS, **(weights or {})}
    m = r.t >= t_settle
    S = np.asarray(r.scenario.S)
    lo, hi = np.asarray(r.params.q_min), np.asarray(r.params.q_max)
    beyond = r.q - np.clip(r.q, lo, hi)
    terms = {
        "position": float(np.mean(np.sum((1e3 * S * (r.x - r.x_d))[m] ** 2, axis=1))),
        "force": float(np.mean(np.sum(((1 - S) * (r.F_e - r.F_d))[m] ** 2, axis=1))),
        "effort": float(np.mean(np.sum(r.tau[m] ** 2, axis=1))),
        "limits": float(np.mean(np.sum((_DEG * beyond[m]) ** 2, axis=1))),
        "peak": float(np.max(np.linalg.norm(1e3 * S * (r.x - r.x_d), axis=1)) ** 2) if S.any()
        else 0.0,
    }
    J = sum(w[k] * terms[k] for k in COST_TERMS)
    return (math.inf if r.diverged else J), terms


def run_metrics(r: SimResult, t_settle: float) -> dict:
    """The reported metrics of a run (not the cost, which is a sum of time-averaged squares chosen
    to be smooth for the optimiser): ``tracking_mm``, the tracking metric
    (``analysis.max_tracking_error``, over the whole run, mm); ``force_err_N``, the force metric
    (``analysis.rms_force_error`` from t_settle on, N; NaN without a force-controlled axis); the
    worst joint-limit excursion (deg) and the peak torque (N m) over the run. The names are the
    sweep's columns."""
    from hic_sym.studies.analysis import max_tracking_error, rms_force_error, worst_excursion

    return {"tracking_mm": max_tracking_error(r) * 1e3, "force_err_N": rms_force_error(r, t_settle),
            "excursion_deg": worst_excursion(r), "peak_torque_Nm": float(np.abs(r.tau).max())}


def sample_plants(params: ArmParams, count: int, seed: int, spread: float = 0.2) -> list[ArmParams]:
    """``count`` plants with each link's mass and inertia scaled by factors uniform in [1 - spread,
    1 + spread], seeded (a Monte Carlo over plants)."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(1 - spread, 1 + spread, (count, params.n))
    b = rng.uniform(1 - spread, 1 + spread, (count, params.n))
    return [dataclasses.replace(params, masses=tuple(np.array(params.masses) * x),
                                inertias=tuple(np.array(params.inertias) * y))
            for x, y in zip(a, b)]
