"""The stability margin as constraints of the tuning: ``MarginConstraints``, the device loop's
spectral radius at a declared range's corners with its exact gradient, which ``studies.tuning.tune``
hands IPOPT as rho_i(theta) <= 1 - margin when it tunes for a range; ``screen``, the search's start;
``range_samples``, the range's draws as the robust cost's samples; ``range_pick`` and
``held_out_check``, the choice of the result among the points IPOPT saw.

The gradient of a point's rho = ``|lambda|`` (its top eigenvalue) is the first-order eigenvalue
sensitivity, ``d|lambda| = Re(conj(lambda) / |lambda| w^H dA v / (w^H v))`` (w, v its left and right
eigenvectors), with dA/dtheta from CasADi's forward AD through the one-step map
(``studies.linearize.device_step``); where two eigenvalues of equal modulus lead (a complex pair)
both give the same. The rest points are found once, at the starting gains: at a rest point the law's
acceleration is zero and its torque G(q) + J^T F_e when the plant is the controller's model (or has
no gravity: the paper's horizontal arm), so they do not move with the gains; a plant off the model
under gravity moves them with the gains (the model's gravity error, through M_d, is a force at the
hand), which the constraints hold fixed, an approximation the final certificate (``stability_map``
on the tuned gains) does not make. A range with a point where the loop holds no rest point at the
starting gains (a light arm under gravity whose hand the model's error lifts off the wall) is
refused, naming the point.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from hic_sym.arm.model import inertial_vector
from hic_sym.control.law import GAIN_NAMES
from hic_sym.control.tick import TICK_PARAMS
from hic_sym.sim.env_range import EnvironmentRange, GridPoint
from hic_sym.studies import linearize as lin
from hic_sym.studies.monte_carlo import draws_metrics
from hic_sym.studies.stability_result import mode_words

__all__ = ["MarginConstraints", "range_samples", "screen", "SCREEN", "range_pick", "held_out_check",
           "RANGE_CANDIDATES"]

_SIGNATURE = lin.STEP_INPUTS[1 + len(GAIN_NAMES):]  # the map's inputs after z and the gains


class MarginConstraints:
    """The margin's constraints: ``radii(theta)``, the top ``|lambda|`` at each point (theta: every
    gain input stacked in ``GAIN_NAMES`` order, ``cost.theta_of``), and ``jacobian(theta)``, the
    same with d rho_i / d theta (the module's eigenvalue sensitivity).

    The points: the range's corners (``EnvironmentRange.grid(3, 2)``: three walls, both delay
    bounds, the mass scales) and the scenario's own wall without delay (where the range holds it),
    each at ``n_path`` frozen points of the reference (``linearize.path_points``),
    the rest points found at the run's gains."""

    def __init__(self, run, env: EnvironmentRange, margin: float, n_path: int = 4):
        self.margin = float(margin)
        ctrl, base = run.ctrl, run.plant or run.ctrl
        a = run.args
        h = float(a["h"][0])
        step = lin.device_step(ctrl, base)
        z = ca.MX.sym("z", step.sparsity_in(0))
        gains = {k: ca.MX.sym(k, step.sparsity_in(k)) for k in GAIN_NAMES}
        theta = ca.vertcat(*gains.values())
        others = {k: ca.MX.sym(k, step.sparsity_in(k)) for k in _SIGNATURE}
        A = step(z=z, **gains, **others)["A"]
        self._dA = ca.Function("dA", [z, theta, *others.values()],
                               [A, ca.jacobian(ca.vec(A), theta)])
        self._A = ca.Function("A", [z, theta, *others.values()], [A])
        self.n = step.sparsity_in(0).numel()
        fixed = {k: np.asarray(a[k], dtype=float).ravel()
                 for k in (*GAIN_NAMES, *TICK_PARAMS, "tank")}
        y_wall, K_own, B_own = (float(v) for v in a["wall"][:3])
        # the scenario's contact, where the range has it
        own = K_own > 0 and env.walls[0] <= K_own <= env.walls[1]
        points = env.grid(3, 2) + [GridPoint(K_own, B_own, 0.0, 1.0)] * own
        self.points, self.args = [], []
        ops = lin.path_points(a["ref"], run.N * h, n_path)
        poses = {}
        for g in points:
            wall = np.array([y_wall, g.K_e, g.B_e])
            if (g.K_e, g.B_e) not in poses:
                poses[(g.K_e, g.B_e)] = lin.rest_poses(ctrl, {**fixed, "wall": wall}, a["ref"], ops,
                                                   run.sc.q0)
            for op, q in zip(ops, poses[(g.K_e, g.B_e)]):
                args = lin.point_args(fixed, y_wall, g, op, h, env.plant(base, g.mass_scale))
                try:
                    eq = lin.fixed_point(step, ctrl, args, q)
                # the range holds a point where the loop cannot rest: say which
                except ValueError as exc:
                    raise ValueError(
                        f"the range's corner K_e = {g.K_e:g} N/m, delay {g.delay_ms:g} ms, masses "
                        f"x{g.mass_scale:g}, path t = {op.t:g} s: {exc}; the range cannot be held "
                        "at the starting gains (start from others, e.g. a lighter M_d with --gain, "
                        "or narrow the range: --mass-spread, --walls)") from None
                self.points.append((g, op))
                self.args.append([eq.z, *(args[k] for k in _SIGNATURE)])

    def worst_words(self, theta, h: float) -> str:
        """The worst point at theta in words (``stability_result.mode_words``): where, which mode,
        its rho."""
        rho = self.radii(theta)
        i = int(np.argmax(rho))
        A = np.asarray(self._A(self.args[i][0], np.asarray(theta, dtype=float), *self.args[i][1:]))
        lam = np.linalg.eigvals(A)
        top = lam[np.argmax(np.abs(lam))]
        g = self.points[i][0]
        return mode_words(g.K_e, g.delay_ms, g.mass_scale,
                          abs(float(np.angle(top))) / (2 * math.pi * h), rho[i], h)

    def radii(self, theta) -> np.ndarray:
        """The top ``|lambda|`` at each point (no gradient: one mapped call of the map's
        Jacobian)."""
        m = len(self.args)
        cols = [np.column_stack([np.ravel(a[j]) for a in self.args])
                for j in range(len(self.args[0]))]
        # n x (n m)
        A = np.asarray(self._A.map(m)(cols[0], np.asarray(theta, dtype=float), *cols[1:]))
        return np.array([float(np.max(np.abs(np.linalg.eigvals(block))))
                         for block in np.hsplit(A, m)])

    def jacobian(self, theta) -> tuple[np.ndarray, np.ndarray]:
        """(rho, d rho / d theta): each point's top ``|lambda|`` and its gradient, one row a
        point."""
        theta = np.asarray(theta, dtype=float)
        rho, jac = np.zeros(len(self.args)), np.zeros((len(self.args), len(theta)))
        for i, (z, *rest) in enumerate(self.args):
            A, dA = (np.asarray(v) for v in self._dA(z, theta, *rest))
            lam, V = np.linalg.eig(A)
            k = int(np.argmax(np.abs(lam)))
            rho[i] = abs(lam[k])
            T = dA.reshape(self.n, self.n, len(theta), order="F")  # CasADi's vec stacks columns
            # the left eigenvector w^H: the null row of A - lambda I (its smallest singular vector);
            # an inverse of V would fail on the defective zero eigenvalues of an unused delay line
            wH = np.linalg.svd((A - lam[k] * np.eye(self.n)).conj().T)[2][-1]
            v = V[:, k]
            jac[i] = np.real(np.conj(lam[k]) / rho[i] * np.einsum("i,ijt,j->t", wH, T, v)
                             / (wH @ v))
        return rho, jac


def range_samples(env: EnvironmentRange, run, count: int, seed: int) -> dict:
    """The robust cost's samples of ``env`` for the prepared run (an ``Evaluator``'s ``samples``):
    the range's corners (both wall stiffnesses, both delay bounds, the masses and inertias all at
    1 - F and all at 1 + F, the largest wall damping and noise sigma) and ``count`` environments
    drawn from it (``EnvironmentRange.draws``, seeded); each the wall (the run's surface and t_loss,
    its K_e and B_e), the sensor's delay (steps), the noise and the plant's inertia, one row a
    sample. The corners are where a gain set that suits the middle of the range diverges first (a
    stiff wall and a long delay on a light arm): without them the cost can prefer gains that fail a
    few per cent of draws."""
    a = run.args
    h = float(a["h"][0])
    base = run.plant or run.ctrl
    draws = env.draws(count, seed, base, h, run.N)
    # the corners' noise: its own stream, the draws' unchanged
    rng = np.random.default_rng([seed, 1])
    lo_d, hi_d = env.check_steps(h)
    scales = sorted({1.0 - env.mass_spread, 1.0 + env.mass_spread})
    corners = [{"K_e": K, "B_e": env.wall_damping[1], "F_delay": d, "plant": env.plant(base, m),
                "F_noise": rng.normal(0.0, env.noise, (run.N, 2))}
               for K in sorted(set(env.walls)) for d in sorted({lo_d, hi_d}) for m in scales]
    wall = np.asarray(a["wall"], dtype=float).ravel()
    every = corners + draws
    return {"wall": np.array([[wall[0], d["K_e"], d["B_e"], wall[3]] for d in every]),
            "F_delay": np.array([[d["F_delay"]] for d in every]),
            "noise": np.array([d["F_noise"] for d in every]),
            "inertial": np.array([inertial_vector(d["plant"]) for d in every])}


SCREEN = 64
"""Candidates a range tuning screens before IPOPT (``screen``): the stable region of the gains is a
small, curved part of their bounds (the nominal optimum lies outside it), so the search starts from
the best of the starting gains and 63 log-uniform draws (seeded) that hold the margin."""


def screen(ev, margins: MarginConstraints, theta0, idx, lbx, ubx, count: int = SCREEN,
           seed: int = 0) -> dict:
    """The best start for IPOPT among theta0 and ``count`` - 1 draws of the free entries ``idx``
    log-uniform within (lbx, ubx) (log bounds; seeded): the lowest finite cost (``ev.cost``) of
    those whose worst rho holds the constraints' margin. {"x": its log free entries (None when no
    candidate holds), "rho", "J", "held": how many held, "count", "best_rho": the lowest rho seen,
    "best_theta": the candidate that had it}."""
    rng = np.random.default_rng(seed)
    theta0 = np.asarray(theta0, dtype=float)
    xs = [np.clip(np.log(np.maximum(theta0[idx], 1e-300)), lbx, ubx)]
    xs += [rng.uniform(lbx, ubx) for _ in range(int(count) - 1)]
    best = {"x": None, "rho": math.nan, "J": math.inf, "held": 0, "count": len(xs),
            "best_rho": math.inf,
            "best_theta": None}
    for x in xs:
        theta = theta0.copy()
        theta[idx] = np.exp(x)
        rho = float(np.max(margins.radii(theta)))
        if rho < best["best_rho"]:
            best["best_rho"], best["best_theta"] = rho, theta
        if not rho < 1.0 - margins.margin:
            continue
        best["held"] += 1
        J = ev.cost(theta)[0]
        if J < best["J"]:
            best.update(x=x, rho=rho, J=J)
    return best


RANGE_CANDIDATES = 8
"""A range tuning's candidates: the cheapest 8 points IPOPT saw that hold the margin at the
corners, cheapest first, each certified over the whole range and run on the held-out draws; the
first that holds both is the result (the corners and 16 draws are what IPOPT sees: a point can
overfit them)."""


def held_out_check(scenario, jla: bool, tests: list, sim_kw: dict, tuned: dict, t_settle: float,
                   seed: int) -> dict:
    """The tuned gains on held-out runs (``tests``: one dict of overrides each;
    ``monte_carlo.draws_metrics``): {"plants" (how many runs), "seed", "diverged", "latched" (the
    tick's supervisor stopped the run: the hand above v_max, a joint past its margin...),
    "p95_tracking_mm", "p95_force_err_N"}."""
    m = draws_metrics(scenario, jla, tests, t_settle=t_settle, **{**sim_kw, **tuned})
    return {"plants": m["runs"], "seed": seed, "diverged": m["diverged"], "latched": m["latched"],
            "p95_tracking_mm": m["p95_tracking_mm"],
            "p95_force_err_N": m["p95_force_err_N"]}


def range_pick(tuner, margin: float, x0, tuned_of, certify, check):
    """(x, J, certificate summary, held-out check) of the first of the ``RANGE_CANDIDATES`` cheapest
    points the tuner saw (``cost.LogSpaceTuner.metrics``) that hold the margin at the corners (the
    screened start among them) whose gains (``tuned_of(x)``) hold the whole range (``certify``: a
    ``StabilityMap``) and diverge or latch in none of the held-out runs (``check``, or None); where
    none does, the list of what each candidate failed, in words."""
    held = sorted((m["J"], key) for key, m in tuner.metrics.items()
                  if math.isfinite(m.get("J", math.inf)) and m.get("rho", math.inf) < 1.0 - margin)
    held = held or [(tuner.f(x0), x0.tobytes())]
    failed = []
    for J, key in held[:RANGE_CANDIDATES]:
        x = np.frombuffer(key, dtype=float).copy()
        tuned = tuned_of(x)
        cert = certify(tuned)
        if not cert.holds:
            failed.append(f"J = {J:.4g}: {cert.why()}")
            continue
        result = check(tuned) if check is not None else None
        if result and (result["diverged"] or result.get("latched")):
            failed.append(
                f"J = {J:.4g}: of {result['plants']} held-out device runs {result['diverged']} "
                f"diverged and {result.get('latched', 0)} latched")
            continue
        return x, float(J), cert.summary(), result
    return failed
