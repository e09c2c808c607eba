"""Study metrics computed from simulation results: tracking and force errors, joint ranges and
limit crossings, and the feasibility of a desired path within the joint limits.

Nothing here builds the model or the controller: it reads ``SimResult``s, and the feasibility check
asks the model's forward kinematics (``ArmModel.fk``) through a small bounded least-squares problem.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .api import SimResult
from .model import ArmModel
from .params import ArmParams

__all__ = ["tracking_stats", "force_stats", "limit_crossings", "summary_row", "markdown_table",
           "path_distance_to_workspace", "reachable_points"]

_DEG = 180.0 / np.pi


def tracking_stats(r: SimResult) -> dict:
    """Max and RMS of the position error (m) over the run, on the position-controlled axes."""
    e = r.tracking_error()[:, np.asarray(r.scenario.S) == 1.0]
    norm = np.linalg.norm(e, axis=1)
    return {"e_max": float(norm.max()), "e_rms": float(np.sqrt(np.mean(norm**2)))}


def force_stats(r: SimResult, t_start: float) -> dict:
    """Max and RMS of F_e,y - F_d,y (N) from t_start on."""
    m = r.t >= t_start
    e = r.F_e[m, 1] - r.F_d[m, 1]
    return {"F_err_max": float(np.abs(e).max()), "F_err_rms": float(np.sqrt(np.mean(e**2))), "t_start": t_start}


@dataclass(frozen=True)
class Crossing:
    """A joint beyond one of its limits: by how much at worst (deg), from when (s), for how long (s)."""

    joint: int
    limit: str
    excess_deg: float
    first_t: float
    duration: float


def limit_crossings(r: SimResult) -> list[Crossing]:
    out = []
    dt = r.t[1] - r.t[0]
    for i in range(r.q.shape[1]):
        for name, excess in (("min", r.params.q_min[i] - r.q[:, i]), ("max", r.q[:, i] - r.params.q_max[i])):
            beyond = excess > 0
            if beyond.any():
                out.append(Crossing(i + 1, name, float(excess.max() * _DEG), float(r.t[np.argmax(beyond)]),
                                    float(beyond.sum() * dt)))
    return out


def summary_row(r: SimResult, force_from: float | None = None) -> dict:
    row = {"scenario": r.scenario.label, **tracking_stats(r)}
    for i in range(r.q.shape[1]):
        row[f"q{i + 1}_min"] = float(r.q[:, i].min() * _DEG)
        row[f"q{i + 1}_max"] = float(r.q[:, i].max() * _DEG)
    row["crossings"] = limit_crossings(r)
    if force_from is not None:
        row.update(force_stats(r, force_from))
    return row


def markdown_table(rows: list[dict]) -> str:
    """A Markdown table of summary rows (errors in mm and N, angles in deg)."""
    force = "F_err_max" in rows[0]
    n = sum(1 for k in rows[0] if k.endswith("_min"))
    head = ["scenario", "max error (mm)", "RMS error (mm)"] + [f"q{i + 1} range (deg)" for i in range(n)]
    head += (["max force error (N)", "RMS force error (N)"] if force else []) + ["limits crossed"]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for r in rows:
        cross = "; ".join(f"q{c.joint} {c.limit} by {c.excess_deg:.1f} deg from t = {c.first_t:.2f} s "
                          f"for {c.duration:.2f} s" for c in r["crossings"]) or "none"
        cells = [r["scenario"], f"{r['e_max'] * 1e3:.2f}", f"{r['e_rms'] * 1e3:.2f}"]
        cells += [f"[{r[f'q{i + 1}_min']:.1f}, {r[f'q{i + 1}_max']:.1f}]" for i in range(n)]
        if force:
            cells += [f"{r['F_err_max']:.2f}", f"{r['F_err_rms']:.2f}"]
        lines.append("| " + " | ".join(cells + [cross]) + " |")
    return "\n".join(lines)


def _joint_grid(params: ArmParams, per_joint: int) -> tuple[np.ndarray, np.ndarray]:
    """A grid of joint angles within the limits, (per_joint^n, n), and the hand at each, (., 2),
    from the model's forward kinematics mapped over the grid."""
    axes = [np.linspace(lo, hi, per_joint) for lo, hi in zip(params.q_min, params.q_max)]
    Q = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, params.n)
    X = np.asarray(_model(params).fk.map(len(Q))(Q.T)).T
    return Q, X


def reachable_points(params: ArmParams, per_joint: int = 40) -> np.ndarray:
    """Hand positions on a grid of joint angles within the limits, (per_joint^n, 2)."""
    return _joint_grid(params, per_joint)[1]


@functools.cache
def _model(params: ArmParams) -> ArmModel:
    return ArmModel(params)


@functools.cache
def _projector(params: ArmParams):
    """min |fk(q) - p|^2 over q within the limits, as an IPOPT problem with p a parameter."""
    model = _model(params)
    q = ca.MX.sym("q", params.n)
    p = ca.MX.sym("p", 2)
    d = model.fk(q) - p
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.tol": 1e-12, "ipopt.sb": "yes"}
    return ca.nlpsol("project", "ipopt", {"x": q, "p": p, "f": ca.dot(d, d)}, opts)


def path_distance_to_workspace(params: ArmParams, points: np.ndarray, starts: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """For each desired hand point, its distance (m) from the set the hand reaches with every joint
    within its limits, and the closest joint angles. 0 means reachable.

    Each point is projected by a bounded least-squares problem started from the ``starts`` nearest
    grid samples (the problem is not convex); the best local optimum is kept.
    """
    solver = _projector(params)
    n = params.n
    Q, X = _joint_grid(params, 25)
    dist = np.empty(len(points))
    best_q = np.empty((len(points), n))
    for k, p in enumerate(np.asarray(points)):
        idx = np.argsort(np.sum((X - p) ** 2, axis=1))[:starts]
        best = (np.inf, None)
        for i in idx:
            sol = solver(x0=Q[i], p=p, lbx=params.q_min, ubx=params.q_max)
            f = float(sol["f"])
            if f < best[0]:
                best = (f, np.array(sol["x"]).ravel())
        dist[k] = np.sqrt(max(best[0], 0.0))
        best_q[k] = best[1]
    return dist, best_q
