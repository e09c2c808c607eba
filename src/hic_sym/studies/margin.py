"""The stability margin as a term of the tuning cost: ``MarginPenalty``, the exterior penalty on the
device loop's eigenvalues at a declared range's corners, with its exact gradient, and
``PenalizedEvaluator``, the tuning cost with it added (what ``studies.tuning.tune`` hands IPOPT
when it tunes for a range).

P(theta) = sum over the points and over each point's eigenvalues of max(0, |lambda| - (1 - margin))^2
/ margin^2: zero where every point holds the margin, continuously differentiable in each eigenvalue's
modulus, whose gradient is the first-order eigenvalue sensitivity d|lambda| = Re(conj(lambda) / |lambda|
w^H dA v / (w^H v)) (w, v its left and right eigenvectors), with dA/dtheta from CasADi's forward AD
through the one-step map (``studies.stability.device_step``). The rest points are found once, at the
starting gains: at a rest point the law's acceleration is zero and its torque G(q) + J^T F_e, so they
do not move with the gains where the plant's gravity is the controller's (the paper's horizontal arm);
elsewhere the gradient holds them fixed, an approximation the final certificate
(``stability_map`` on the tuned gains) does not make.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from hic_sym.arm.model import inertial_vector
from hic_sym.control.law import GAIN_NAMES
from hic_sym.control.tick import TICK_PARAMS
from hic_sym.sim.env_range import EnvironmentRange, GridPoint
from hic_sym.studies.linearize import STEP_INPUTS, device_step, fixed_point, path_points, rest_poses

__all__ = ["MarginPenalty", "PenalizedEvaluator", "PENALTY_WEIGHT", "range_samples", "screen", "SCREEN"]

PENALTY_WEIGHT = 1e3
"""The penalty's first weight: a point short of the margin by the margin costs as much as 1e3 mm^2 of
tracking error; raised tenfold, from the result, while the tuned gains miss the margin."""
_SIGNATURE = STEP_INPUTS[1 + len(GAIN_NAMES):]  # the map's inputs after z and the gains


class MarginPenalty:
    """``penalty(theta) -> (P, dP/dtheta, rho)``: the module's P at theta (every gain input stacked in
    ``GAIN_NAMES`` order, ``cost.theta_of``), its gradient and the worst rho over the points.

    The points: the range's corners (``EnvironmentRange.grid(3, 2)``: three walls, both delay bounds,
    the mass scales) and the scenario's own wall without delay, each at ``n_path`` frozen points of the
    reference (``stability.path_points``), the rest points found at the run's gains."""

    def __init__(self, run, env: EnvironmentRange, margin: float, n_path: int = 4):
        self.margin = float(margin)
        ctrl, base = run.ctrl, run.plant or run.ctrl
        a = run.args
        h = float(a["h"][0])
        step = device_step(ctrl, base)
        z = ca.MX.sym("z", step.sparsity_in(0))
        gains = {k: ca.MX.sym(k, step.sparsity_in(k)) for k in GAIN_NAMES}
        theta = ca.vertcat(*gains.values())
        others = {k: ca.MX.sym(k, step.sparsity_in(k)) for k in _SIGNATURE}
        A = step(z=z, **gains, **others)["A"]
        self._dA = ca.Function("dA", [z, theta, *others.values()], [A, ca.jacobian(ca.vec(A), theta)])
        self._A = ca.Function("A", [z, theta, *others.values()], [A])
        self.n = step.sparsity_in(0).numel()
        fixed = {k: np.asarray(a[k], dtype=float).ravel() for k in (*GAIN_NAMES, *TICK_PARAMS, "tank")}
        y_wall, K_own, B_own = (float(v) for v in a["wall"][:3])
        points = env.grid(3, 2) + [GridPoint(K_own, B_own, 0.0, 1.0)] * (K_own > 0)
        self.points, self.args = [], []
        ops = path_points(a["ref"], run.N * h, n_path)
        poses = {}
        for g in points:
            wall = np.array([y_wall, g.K_e, g.B_e])
            if (g.K_e, g.B_e) not in poses:
                poses[(g.K_e, g.B_e)] = rest_poses(ctrl, {**fixed, "wall": wall}, a["ref"], ops, run.sc.q0)
            for op, q in zip(ops, poses[(g.K_e, g.B_e)]):
                args = {**fixed, "wall": wall, "x_d": np.array(op.x_d), "F_d": np.array(op.F_d),
                        "F_delay": g.delay_steps(h), "inertial": inertial_vector(env.plant(base, g.mass_scale))}
                eq = fixed_point(step, ctrl, args, q)
                self.points.append((g, op))
                self.args.append([eq.z, *(args[k] for k in _SIGNATURE)])

    def radius(self, theta) -> float:
        """The worst rho over the points at theta (no gradient: one map call a point)."""
        m, n = len(self.args), self.n
        cols = [np.column_stack([np.ravel(a[j]) for a in self.args]) for j in range(len(self.args[0]))]
        A = np.asarray(self._A.map(m)(cols[0], np.asarray(theta, dtype=float), *cols[1:]))  # n x (n m)
        return max(float(np.max(np.abs(np.linalg.eigvals(A[:, i * n:(i + 1) * n])))) for i in range(m))

    def __call__(self, theta) -> tuple[float, np.ndarray, float]:
        theta = np.asarray(theta, dtype=float)
        rho_max, P, grad = 1.0 - self.margin, 0.0, np.zeros(len(theta))
        worst = 0.0
        for z, *rest in self.args:
            A, dA = (np.asarray(v) for v in self._dA(z, theta, *rest))
            lam, V = np.linalg.eig(A)
            mod = np.abs(lam)
            worst = max(worst, float(mod.max()))
            over = np.flatnonzero(mod > rho_max)
            if not len(over):
                continue
            T = dA.reshape(self.n, self.n, len(theta), order="F")  # CasADi's vec stacks columns
            for k in over:
                # the left eigenvector w^H: the null row of A - lambda I (its smallest singular vector);
                # an inverse of V would fail on the defective zero eigenvalues of an unused delay line
                wH = np.linalg.svd((A - lam[k] * np.eye(self.n)).conj().T)[2][-1]
                v = V[:, k]
                d = np.real(np.conj(lam[k]) / mod[k] * np.einsum("i,ijt,j->t", wH, T, v) / (wH @ v))
                e = (mod[k] - rho_max) / self.margin
                P += e * e
                grad += 2 * e * d / self.margin
        return P, grad, worst


class PenalizedEvaluator:
    """An ``Evaluator``'s interface (``cost``, ``grad``, ``per_plant``, ``evaluations``, ``last_metrics``)
    over J + weight P(theta) (``MarginPenalty``); ``last_metrics`` adds the worst rho (``rho``)."""

    def __init__(self, ev, penalty: MarginPenalty, weight: float = PENALTY_WEIGHT):
        if not (math.isfinite(weight) and weight > 0):
            raise ValueError(f"weight must be a positive number, got {weight!r}")
        self.ev, self.penalty, self.weight = ev, penalty, float(weight)
        self.last_metrics: dict = {}

    @property
    def evaluations(self) -> int:
        return self.ev.evaluations

    def _add(self, J: float, theta) -> tuple[float, np.ndarray]:
        P, g, rho = self.penalty(theta)
        self.last_metrics = {**self.ev.last_metrics, "rho": rho}
        return J + self.weight * P, self.weight * g

    def cost(self, theta):
        J, terms = self.ev.cost(theta)
        return self._add(J, theta)[0], terms

    def grad(self, theta):
        J, terms, g = self.ev.grad(theta)
        Jp, gp = self._add(J, theta)
        return Jp, terms, g + gp

    def per_plant(self, theta) -> np.ndarray:
        return self.ev.per_plant(theta)


def range_samples(env: EnvironmentRange, run, count: int, seed: int) -> dict:
    """``count`` environments of ``env`` (``EnvironmentRange.draws``, seeded) as an ``Evaluator``'s
    ``samples`` for the prepared run: the wall (the run's surface and t_loss, the draw's K_e and B_e),
    the sensor's delay (steps), the noise and the plant's inertia, one row per draw."""
    a = run.args
    h = float(a["h"][0])
    draws = env.draws(count, seed, run.plant or run.ctrl, h, run.N)
    wall = np.asarray(a["wall"], dtype=float).ravel()
    return {"wall": np.array([[wall[0], d["K_e"], d["B_e"], wall[3]] for d in draws]),
            "F_delay": np.array([[d["F_delay"]] for d in draws]),
            "noise": np.array([d["F_noise"] for d in draws]),
            "inertial": np.array([inertial_vector(d["plant"]) for d in draws])}


SCREEN = 64
"""Candidates a range tuning screens before IPOPT (``screen``): the stable region of the gains is a
small, curved part of their bounds (the nominal optimum lies outside it), so the search starts from
the best of the starting gains and 63 log-uniform draws (seeded) that hold the margin."""


def screen(ev, penalty: MarginPenalty, theta0, idx, lbx, ubx, count: int = SCREEN, seed: int = 0) -> dict:
    """The best start for IPOPT among theta0 and ``count`` - 1 draws of the free entries ``idx``
    log-uniform within (lbx, ubx) (log bounds; seeded): the lowest finite cost (``ev.cost``) of those
    whose worst rho holds the penalty's margin. {"x": its log free entries (None when no candidate
    holds), "rho", "J", "held": how many held, "count", "best_rho": the lowest rho seen}."""
    rng = np.random.default_rng(seed)
    theta0 = np.asarray(theta0, dtype=float)
    xs = [np.clip(np.log(np.maximum(theta0[idx], 1e-300)), lbx, ubx)]
    xs += [rng.uniform(lbx, ubx) for _ in range(int(count) - 1)]
    best = {"x": None, "rho": math.nan, "J": math.inf, "held": 0, "count": len(xs), "best_rho": math.inf}
    for x in xs:
        theta = theta0.copy()
        theta[idx] = np.exp(x)
        rho = penalty.radius(theta)
        best["best_rho"] = min(best["best_rho"], rho)
        if not rho <= 1.0 - penalty.margin:
            continue
        best["held"] += 1
        J = ev.cost(theta)[0]
        if J < best["J"]:
            best.update(x=x, rho=rho, J=J)
    return best
