"""The tuning cost: its terms and weights, the gains' search bounds, the compiled cost and AD gradient
(``hic_tune``, generated on demand), its evaluator and the metrics a tuned run reports."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import casadi as ca
import numpy as np

from hic_sym.arm.params import ArmParams
from hic_sym.codegen import build as codegen
from hic_sym.control.law import GAIN_NAMES, gain_sizes
from hic_sym.sim.closed_loop import build_closed_loop, build_horizon
from hic_sym.sim.runs import SimResult

__all__ = ["COST_TERMS", "TERM_UNITS", "DEFAULT_WEIGHTS", "DEFAULT_BOUNDS", "TUNABLE", "overrides_of",
           "cost_functions", "tune_library", "theta_of", "Evaluator", "cost_of", "run_metrics", "sample_plants"]

COST_TERMS = ("position", "force", "effort", "limits")
TERM_UNITS = {"position": "mm^2", "force": "N^2", "effort": "(N m)^2", "limits": "deg^2"}
DEFAULT_WEIGHTS = {"position": 1.0, "force": 1.0, "effort": 1e-6, "limits": 0.0}
"""mm^2 and N^2 count alike; the effort's 1e-4 makes 10 N m of RMS torque cost as much as 0.1 mm of
RMS error; the joint-limit penalty is off unless asked for (the paper's paths leave the workspace)."""

# Physical bounds (the gain's units) applied to every entry of a free gain; log space needs them > 0.
DEFAULT_BOUNDS = {
    "M_d": (0.1, 100.0), "B_d": (1.0, 1e4), "K_d": (10.0, 1e5), "W_e": (1e-2, 1e3), "W_c": (1e-3, 1e4),
    "W_v": (1e-4, 1e2), "M_z": (0.1, 100.0), "B_z": (1.0, 1e4), "K_z": (10.0, 1e5),
    "tau_max": (1.0, 1e3), "F_max": (1.0, 1e3), "D_safe": (1e-3, 100.0), "w_0": (1e-4, 0.1),
    "lambda_max": (1e-3, 100.0), "K_jl": (1.0, 1e5), "B_jl": (0.1, 1e3),
}
TUNABLE = tuple(DEFAULT_BOUNDS)  # every gain input but the selectors S and jla
_DEG = 180.0 / math.pi


def overrides_of(theta, n: int, names=GAIN_NAMES) -> dict:
    """The gains ``names`` of a stacked theta (``GAIN_NAMES`` order, ``theta_of``'s inverse) as
    ``simulate`` overrides: a tuple per vector gain, a float per scalar one."""
    sizes = gain_sizes(n)
    offsets = dict(zip(GAIN_NAMES, np.cumsum([0] + [sizes[k] for k in GAIN_NAMES]).tolist()))
    out = {}
    for k in names:
        v = np.asarray(theta, dtype=float)[offsets[k]:offsets[k] + sizes[k]]
        out[k] = tuple(float(u) for u in v) if sizes[k] > 1 else float(v[0])
    return out


def cost_functions(config: codegen.BuildConfig) -> list[ca.Function]:
    """``hic_tune_cost(theta, s0, h, wall, ref, F_delay, [inertial,] noise, t_settle, weights, bounds)
    -> J, terms, diverged`` and ``hic_tune_grad`` (the same, and ``grad``, dJ/dtheta), where theta is
    every gain input of the controller stacked in ``GAIN_NAMES`` order and bounds = (E_max, p_max)."""
    loop = build_closed_loop(config.ctrl, config.plant, config.uncertain_plant, config.sampling, config.logs)
    horizon = build_horizon(loop, config.N, name="horizon")
    n, N = config.ctrl.n, config.N
    sizes = gain_sizes(n)
    theta = ca.MX.sym("theta", sum(sizes.values()))
    split = np.cumsum([0] + [sizes[k] for k in GAIN_NAMES]).tolist()
    gains = {k: theta[a:b] for k, a, b in zip(GAIN_NAMES, split[:-1], split[1:])}
    ins = {"s0": ca.MX.sym("s0", 2 * n), "h": ca.MX.sym("h"), "wall": ca.MX.sym("wall", 3),
           "ref": ca.MX.sym("ref", horizon.size1_in("ref")), "F_delay": ca.MX.sym("F_delay")}
    if config.uncertain_plant:
        ins["inertial"] = ca.MX.sym("inertial", 3 * n)
    ins["noise"] = ca.MX.sym("noise", 2, N)
    settle, weights, bounds = ca.MX.sym("t_settle"), ca.MX.sym("weights", len(COST_TERMS)), ca.MX.sym("bounds", 2)
    out = horizon(**ins, **gains)

    t = ins["h"] * ca.DM(np.arange(N + 1)).T
    mask = t >= settle
    count = ca.fmax(ca.sum2(mask), 1)
    S = ca.repmat(gains["S"], 1, N + 1)
    e_pos = S * (out["x"] - out["x_d"])
    e_F = (1 - S) * (out["F_e"] - out["F_d"])
    q = out["s"][:n, :]
    lo, hi = ca.repmat(ca.DM(config.ctrl.q_min), 1, N + 1), ca.repmat(ca.DM(config.ctrl.q_max), 1, N + 1)
    beyond = q - ca.fmin(ca.fmax(q, lo), hi)

    def mean(sq):
        return ca.sum2(mask * ca.sum1(sq)) / count

    terms = ca.vertcat(mean(1e6 * e_pos**2), mean(e_F**2), mean(out["tau"] ** 2), mean((_DEG * beyond) ** 2))
    J = ca.dot(weights, terms)
    E = out["E"]
    diverged = (ca.mmax(E - E[0]) > bounds[0]) + (ins["wall"][1] > 0) * (ca.mmax(ins["wall"][0] - out["x"][1, :]) > bounds[1])
    diverged = diverged > 0
    J_out = ca.if_else(diverged, np.inf, J)
    in_list = [theta, *ins.values(), settle, weights, bounds]
    in_names = ["theta", *ins.keys(), "t_settle", "weights", "bounds"]
    cost = ca.Function("hic_tune_cost", in_list, [J_out, terms, diverged], in_names, ["J", "terms", "diverged"])
    grad = ca.Function("hic_tune_grad", in_list, [J_out, terms, diverged, ca.gradient(J, theta)], in_names,
                       ["J", "terms", "diverged", "grad"])
    return [cost, grad]


def tune_library(config: codegen.BuildConfig) -> Path:
    """The shared library of the ``hic_tune`` unit (``hic_tune_cost``, ``hic_tune_grad``) for this
    build config, generated and compiled on first use, regenerated when stale
    (``codegen.extra_library``)."""
    return codegen.extra_library("hic_tune", lambda: cost_functions(config), {"tune": config.describe()}, ("studies/tuning",))


def theta_of(args: dict) -> np.ndarray:
    """The gain inputs of a prepared run's arguments, stacked in ``GAIN_NAMES`` order."""
    return np.concatenate([np.atleast_1d(args[k]).astype(float) for k in GAIN_NAMES])


class Evaluator:
    """The compiled cost (and gradient) of one prepared run, or of the mean over several plants.

    ``cost(theta)`` -> (J, terms), ``grad(theta)`` -> (J, terms, dJ/dtheta); a non-finite J is +inf.
    With ``plants`` (inertial vectors, one per row) the run must be prepared with ``uncertain_plant``
    and J, terms and grad are means over the plants (the map runs on two threads)."""

    def __init__(self, run, t_settle: float, weights: dict, plants: np.ndarray | None = None):
        if not 0.0 <= float(t_settle) < run.sc.T:  # before the cost's code is generated
            raise ValueError(f"t_settle must be in [0, T) = [0, {run.sc.T:g}) s (the cost starts there), got {t_settle!r}")
        self.run = run
        self.config = run.config
        so = tune_library(self.config)
        self.fixed = {k: np.asarray(v, dtype=float) for k, v in run.args.items() if k not in GAIN_NAMES}
        self.fixed["noise"] = self.fixed["noise"].T
        self.fixed["t_settle"] = float(t_settle)
        self.fixed["weights"] = np.array([weights[k] for k in COST_TERMS], dtype=float)
        self.fixed["bounds"] = np.array([run.E_max, run.p_max])
        self.plants = plants
        self._cost = ca.external("hic_tune_cost", str(so))
        self._grad = ca.external("hic_tune_grad", str(so))
        if plants is not None:
            m = len(plants)
            self._cost, self._grad = self._cost.map(m, "thread", 2), self._grad.map(m, "thread", 2)
            self.fixed["inertial"] = np.asarray(plants, dtype=float).T
        self.evaluations = 0

    def _call(self, fn, theta):
        self.evaluations += 1
        out = fn.call({**self.fixed, "theta": np.asarray(theta, dtype=float)})
        J = np.asarray(out["J"], dtype=float).ravel()
        J = np.where(np.isfinite(J), J, np.inf)
        terms = np.asarray(out["terms"], dtype=float).reshape(len(COST_TERMS), -1)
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
    }
    J = sum(w[k] * terms[k] for k in COST_TERMS)
    return (math.inf if r.diverged else J), terms


def run_metrics(r: SimResult, t_settle: float) -> dict:
    """The reported metrics of a run (not the cost, which is a sum of time-averaged squares chosen
    to be smooth for the optimiser): ``tracking_mm``, the tracking metric
    (``analysis.max_tracking_error``, over the whole run, mm); ``force_err_N``, the force metric
    (``analysis.rms_force_error`` from t_settle on, N; NaN without a force-controlled axis); the worst
    joint-limit excursion (deg) and the peak torque (N m) over the run. The names are the sweep's
    columns."""
    from hic_sym.studies.analysis import max_tracking_error, rms_force_error, worst_excursion

    return {"tracking_mm": max_tracking_error(r) * 1e3, "force_err_N": rms_force_error(r, t_settle),
            "excursion_deg": worst_excursion(r), "peak_torque_Nm": float(np.abs(r.tau).max())}


def sample_plants(params: ArmParams, count: int, seed: int, spread: float = 0.2) -> list[ArmParams]:
    """``count`` plants with each link's mass and inertia scaled by factors uniform in [1 - spread,
    1 + spread], seeded (the Monte Carlo of notebook 05)."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(1 - spread, 1 + spread, (count, params.n))
    b = rng.uniform(1 - spread, 1 + spread, (count, params.n))
    return [dataclasses.replace(params, masses=tuple(np.array(params.masses) * x), inertias=tuple(np.array(params.inertias) * y))
            for x, y in zip(a, b)]

