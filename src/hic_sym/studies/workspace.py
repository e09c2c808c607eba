"""The arm's workspace within its joint limits: the reachable points, the distance of a desired path
to that set and how far a joint would have to reach beyond its limit to follow it, each through the
model's forward kinematics (``ArmModel.fk``, from the cached ``model.arm_model``) in a small bounded
least-squares problem."""

from __future__ import annotations

import dataclasses
import functools

import casadi as ca
import numpy as np

from hic_sym.arm.model import arm_model
from hic_sym.arm.params import ArmParams

__all__ = ["ProjectionError", "reachable_points", "projector", "path_distance_to_workspace",
           "widened", "joint_needed"]

_DEG = 180.0 / np.pi


class ProjectionError(RuntimeError):
    """IPOPT failed on every start of a projection; the message names the point."""


def _joint_grid(params: ArmParams, per_joint: int) -> tuple[np.ndarray, np.ndarray]:
    """A grid of joint angles within the limits, (per_joint^n, n), and the hand at each, (., 2),
    from the model's forward kinematics mapped over the grid."""
    axes = [np.linspace(lo, hi, per_joint) for lo, hi in zip(params.q_min, params.q_max)]
    Q = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, params.n)
    X = np.asarray(arm_model(params).fk.map(len(Q))(Q.T)).T
    return Q, X


def reachable_points(params: ArmParams, per_joint: int = 40) -> np.ndarray:
    """Hand positions on a grid of joint angles within the limits, (per_joint^n, 2)."""
    return _joint_grid(params, per_joint)[1]


@functools.cache
def projector(params: ArmParams) -> ca.Function:
    """The IPOPT problem ``path_distance_to_workspace`` solves per point (cached per arm):
    min ``|fk(q) - p|^2`` over q, with the hand point p its parameter ``p`` and the joint limits
    given as ``lbx``/``ubx`` by the caller."""
    model = arm_model(params)
    q = ca.MX.sym("q", params.n)
    p = ca.MX.sym("p", 2)
    d = model.fk(q) - p
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.tol": 1e-12, "ipopt.sb": "yes"}
    return ca.nlpsol("project", "ipopt", {"x": q, "p": p, "f": ca.dot(d, d)}, opts)


def path_distance_to_workspace(params: ArmParams, points: np.ndarray,
                               starts: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """For each desired hand point, its distance (m) from the set the hand reaches with every joint
    within its limits, and the closest joint angles. 0 means reachable.

    Each point is projected by a bounded least-squares problem started from the ``starts`` nearest
    grid samples (the problem is not convex); the best local optimum is kept.
    """
    solver = projector(params)
    n = params.n
    Q, X = _joint_grid(params, 25)
    dist = np.empty(len(points))
    best_q = np.empty((len(points), n))
    for k, p in enumerate(np.asarray(points, dtype=float)):
        if not np.all(np.isfinite(p)):
            raise ValueError(f"points[{k}] must be finite, got {p!r}")
        idx = np.argsort(np.sum((X - p) ** 2, axis=1))[:starts]
        best = (np.inf, None)
        statuses = []
        for i in idx:
            sol = solver(x0=Q[i], p=p, lbx=params.q_min, ubx=params.q_max)
            stats = solver.stats()
            statuses.append(stats["return_status"])
            if not stats["success"]:  # a failed start is dropped, not trusted
                continue
            f = float(sol["f"])
            if f < best[0]:
                best = (f, np.array(sol["x"]).ravel())
        if best[1] is None:
            raise ProjectionError(
                f"projecting points[{k}] = {p.tolist()} onto the workspace failed from all "
                f"{len(idx)} starts (IPOPT: {sorted(set(statuses))})")
        dist[k] = np.sqrt(max(best[0], 0.0))
        best_q[k] = best[1]
    return dist, best_q


def widened(params: ArmParams, deg: float) -> ArmParams:
    """The same arm with every joint's limits widened by ``deg`` degrees on both sides."""
    d = float(deg) / _DEG
    return dataclasses.replace(params, q_min=tuple(v - d for v in params.q_min),
                               q_max=tuple(v + d for v in params.q_max))


@functools.cache
def _excess_solver(params: ArmParams, joint: int):
    """min s s.t. fk(q) = p, q_j in [lo_j - s, hi_j + s], the other joints within their limits."""
    model = arm_model(params)
    q = ca.MX.sym("q", params.n)
    s = ca.MX.sym("s")
    p = ca.MX.sym("p", 2)
    g = ca.vertcat(model.fk(q) - p, q[joint] + s, q[joint] - s)
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.tol": 1e-10, "ipopt.sb": "yes"}
    return ca.nlpsol("excess", "ipopt", {"x": ca.vertcat(q, s), "p": p, "f": s, "g": g}, opts)


def joint_needed(params: ArmParams, points: np.ndarray, joint: int, starts: int = 6) -> np.ndarray:
    """For each hand point, the least angle (rad) by which joint ``joint`` (0-based) must pass one
    of its limits for the hand to reach the point with every other joint within its limits (0: the
    point is reachable within all the limits; inf: not even then). IPOPT from ``starts`` grid
    samples (the other joints within their limits, the joint free over +-pi around its range): of
    the 5 ``starts`` samples nearest the point, those with the joint least beyond its limits (the
    problem is not convex: a start on the far side converges to the far side); failed starts are
    dropped."""
    if not 0 <= joint < params.n:
        raise ValueError(f"joint must be in 0..{params.n - 1}, got {joint!r}")
    solver = _excess_solver(params, joint)
    lo, hi = params.q_min[joint], params.q_max[joint]
    free = dataclasses.replace(params, q_min=tuple(lo - np.pi if i == joint else v for i,
                                                   v in enumerate(params.q_min)),
                               q_max=tuple(hi + np.pi if i == joint else v for i,
                                           v in enumerate(params.q_max)))
    Q, X = _joint_grid(free, 25)
    lbx = [*params.q_min, 0.0]
    ubx = [*params.q_max, np.pi]
    lbx[joint], ubx[joint] = -np.inf, np.inf
    out = np.empty(len(points))
    for k, p in enumerate(np.asarray(points, dtype=float)):
        best = np.inf
        near = np.argsort(np.sum((X - p) ** 2, axis=1))[:5 * starts]
        s_near = np.maximum(0.0, np.maximum(lo - Q[near, joint], Q[near, joint] - hi))
        for i, s0 in zip(near[np.argsort(s_near)[:starts]], np.sort(s_near)[:starts]):
            sol = solver(x0=[*Q[i], s0], p=p, lbx=lbx, ubx=ubx, lbg=[0, 0, lo, -np.inf],
                         ubg=[0, 0, np.inf, hi])
            if solver.stats()["success"]:
                best = min(best, float(sol["f"]))
        out[k] = max(best, 0.0)
    return out
