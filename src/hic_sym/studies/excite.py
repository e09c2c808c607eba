"""An exciting trajectory for identification: a finite Fourier series per joint (Swevers et al.,
1997) whose coefficients IPOPT chooses to minimise the condition number of the base regressor over
the trajectory, under joint, velocity, acceleration and torque limits.

q, dq and ddq at the sample times are linear in the coefficients (q0, a, b), so the limits on them
are linear constraints; the torque limits are the model's ID at the samples. The condition number
is not a smooth function CasADi can differentiate (it is a ratio of singular values), so IPOPT sees
it through a ``casadi.Callback`` evaluated in numpy with finite-difference gradients and a
limited-memory Hessian: a few thousand evaluations of a K n x r regressor, seconds for a 3-link arm.
The objective is log(cond) (the same minimiser, a better-scaled function).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from hic_sym.arm.model import arm_model
from hic_sym.arm.params import ArmParams, as_vector, finite_number
from hic_sym.arm.regressor import base_parameters, regressor, stacked
from hic_sym.studies.fourier import FourierTrajectory, fourier_basis

__all__ = ["condition_number", "exciting_trajectory", "check_limits", "write_trajectory"]


def condition_number(p: ArmParams, traj: FourierTrajectory, samples: int = 100,
                     friction: bool = True) -> float:
    """The condition number of the base regressor stacked at ``samples`` times over one period."""
    base = base_parameters(p, friction)
    Y = regressor(p, friction)
    q, dq, ddq = traj(np.arange(samples) * traj.period / samples)
    return float(np.linalg.cond(stacked(Y, q, dq, ddq)[:, list(base.independent)]))


class _Objective(ca.Callback):
    """log cond of the base regressor as a function of the stacked coefficients (numpy)."""

    def __init__(self, f, size: int):
        ca.Callback.__init__(self)
        self.f, self.size = f, size
        self.construct("log_cond", {"enable_fd": True, "fd_method": "central"})

    def get_n_in(self):
        return 1

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.size, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(1, 1)

    def eval(self, arg):
        return [self.f(np.asarray(arg[0], dtype=float).ravel())]


def exciting_trajectory(p: ArmParams, period: float = 10.0, harmonics: int = 5, dq_max=None,
                        ddq_max=None,
                        tau_max=None, margin: float = 0.05, samples: int = 100, seed: int = 0,
                        max_iter: int = 100, friction: bool = True) -> FourierTrajectory:
    """A Fourier trajectory (``FourierTrajectory``) that minimises the base regressor's condition
    number over one period (``samples`` times), inside the joint limits less ``margin`` of their
    range at each end, abs(dq) <= dq_max (default the arm's ``dq_max``, else 2 rad/s), abs(ddq) <=
    ddq_max (default 5 rad/s^2) and abs(ID) <= tau_max (default the arm's ``tau_max``, else no
    limit). Seeded: the start is a small random trajectory about the middle of the limits."""
    n = p.n
    period, margin = finite_number("period", period), finite_number("margin", margin)
    if period <= 0.0 or not 0.0 <= margin < 0.5:
        raise ValueError(
            f"period must be positive and margin in [0, 0.5), got {period!r}, {margin!r}")
    if int(harmonics) != harmonics or harmonics < 1:
        raise ValueError(f"harmonics must be a positive integer, got {harmonics!r}")
    dq_max = as_vector("dq_max", dq_max if dq_max is not None else (p.dq_max or (2.0,) * n), n)
    ddq_max = as_vector("ddq_max", ddq_max if ddq_max is not None else (5.0,) * n, n)
    tau_max = tau_max if tau_max is not None else p.tau_max
    lo, hi = np.asarray(p.q_min), np.asarray(p.q_max)
    lo, hi = lo + margin * (hi - lo), hi - margin * (hi - lo)
    t = np.arange(samples) * period / samples
    Pq, Pd, Pdd = fourier_basis(period, harmonics, t)
    L2 = 2 * harmonics
    size = n + n * L2  # q0, then joint by joint (a, b)

    def unpack(x):
        q0 = x[:n]
        c = x[n:].reshape(n, L2)
        return q0, c

    base = base_parameters(p, friction)
    Y = regressor(p, friction)

    def log_cond(x):
        q0, c = unpack(x)
        W = stacked(Y, q0 + Pq @ c.T, Pd @ c.T, Pdd @ c.T)[:, list(base.independent)]
        s = np.linalg.svd(W, compute_uv=False)
        return float(np.log(s[0] / max(s[-1], 1e-300)))

    x = ca.MX.sym("x", size)
    q0s = x[:n]
    C = ca.reshape(x[n:], L2, n)  # column j: joint j's (a, b)
    qs, dqs, ddqs = ca.mtimes(ca.DM(Pq), C) + ca.repmat(q0s.T, samples, 1), ca.mtimes(ca.DM(Pd),
            C), ca.mtimes(ca.DM(Pdd), C)
    g, lbg, ubg = [ca.vec(qs), ca.vec(dqs), ca.vec(ddqs)], [np.repeat(lo, samples),
                                                            np.repeat(-dq_max, samples),
                                                            np.repeat(-ddq_max, samples)], [
        np.repeat(hi, samples), np.repeat(dq_max, samples), np.repeat(ddq_max, samples)]
    # at rest at t = 0 (a device holding q0 starts it without a step): dq(0) = sum_l a_l = 0 and
    # ddq(0) = sum_l l w b_l = 0 per joint, linear in the coefficients
    g += [ca.vec(dqs[0, :]), ca.vec(ddqs[0, :])]
    lbg += [np.zeros(n), np.zeros(n)]
    ubg += [np.zeros(n), np.zeros(n)]
    if tau_max is not None:
        tau_max = as_vector("tau_max", tau_max, n)
        tau = arm_model(p).ID.map(samples)(qs.T, dqs.T, ddqs.T)  # n x samples
        g.append(ca.vec(tau.T))
        lbg.append(np.repeat(-tau_max, samples))
        ubg.append(np.repeat(tau_max, samples))
    objective = _Objective(log_cond, size)
    nlp = {"x": x, "f": objective(x), "g": ca.vertcat(*g)}
    opts = {"ipopt.hessian_approximation": "limited-memory", "ipopt.max_iter": int(max_iter),
            "ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False, "ipopt.tol": 1e-4}
    solver = ca.nlpsol("excite", "ipopt", nlp, opts)
    rng = np.random.default_rng(seed)
    # a start inside the limits: amplitudes small against the range and the rate limits
    scale = 0.2 * np.minimum(dq_max, ddq_max / (2 * np.pi / period * harmonics)) / harmonics
    c0 = rng.uniform(-1, 1, (n, L2)) * scale[:, None]
    x0 = np.concatenate([0.5 * (lo + hi), c0.ravel()])
    sol = solver(x0=x0, lbg=np.concatenate(lbg), ubg=np.concatenate(ubg))
    status = solver.stats()["return_status"]
    if status not in ("Solve_Succeeded", "Solved_To_Acceptable_Level",
                      "Maximum_Iterations_Exceeded"):
        raise ValueError(
            f"exciting trajectory: IPOPT ended with {status!r}: the limits may admit no trajectory "
            "(a tau_max below what gravity needs, or rate limits too tight for the period)")
    xs = np.asarray(sol["x"]).ravel()
    q0, c = unpack(xs)
    traj = FourierTrajectory(period, tuple(q0), c[:, :harmonics], c[:, harmonics:])
    # between the samples too, to 5 % (the optimiser holds the limits at its samples only)
    check_limits(p, traj, dq_max=1.05 * dq_max, ddq_max=1.05 * ddq_max)
    return traj


def check_limits(p: ArmParams, traj: FourierTrajectory, rate: float = 1000.0, dq_max=None,
                 ddq_max=None) -> None:
    """``ValueError`` if the trajectory leaves the arm's joint limits (or abs(dq) <= dq_max,
    abs(ddq) <= ddq_max, when given) anywhere in a period (sampled at ``rate``), naming the joint,
    the value and the time."""
    t = np.arange(int(np.ceil(traj.period * rate))) / rate
    q, dq, ddq = traj(t)
    for j in range(p.n):
        for bound, bad in ((p.q_min[j], q[:, j] < p.q_min[j]), (p.q_max[j], q[:, j] > p.q_max[j])):
            if bad.any():
                k = int(np.argmax(bad))
                raise ValueError(
                    f"trajectory leaves the joint limits: q{j + 1} = {q[k, j]:.6g} rad at "
                    f"t = {t[k]:.6g} s, the limit is {bound:.6g} rad")
        for name, v, lim in (("dq", dq, dq_max), ("ddq", ddq, ddq_max)):
            if lim is not None and (np.abs(v[:, j]) > lim[j]).any():
                k = int(np.argmax(np.abs(v[:, j]) > lim[j]))
                raise ValueError(
                    f"trajectory exceeds a rate limit between its samples: {name}{j + 1} = "
                    f"{v[k, j]:.6g} at t = {t[k]:.6g} s, the limit is {lim[j]:.6g}")


def write_trajectory(p: ArmParams, traj: FourierTrajectory, path, duration: float | None = None,
                     rate: float = 1000.0) -> None:
    """Write q_d(t) as CSV (``t,q1..qn``, rad) at ``rate`` over ``duration`` (default one period),
    for a device to play; nothing is written if the trajectory leaves the joint limits."""
    check_limits(p, traj, rate)
    duration = traj.period if duration is None else finite_number("duration", duration)
    t = np.arange(int(round(duration * rate))) / rate
    header = ",".join(["t"] + [f"q{i + 1}" for i in range(p.n)])
    np.savetxt(path, np.column_stack([t, traj(t)[0]]), delimiter=",", header=header, comments="",
               fmt="%.17g")
