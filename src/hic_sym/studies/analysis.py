"""Study metrics computed from simulation results: tracking and force errors, joint ranges and
limit crossings, and the feasibility of a desired path within the joint limits.

Nothing here builds the model or the controller: it reads ``SimResult``s; the feasibility of a path
(the workspace within the joint limits) is ``studies.workspace``'s, named here too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hic_sym.sim.metrics import T_SETTLE, check_t_settle, reduce_logs, sample_terms
from hic_sym.sim.results import SimResult
from hic_sym.studies.workspace import (
    ProjectionError,
    joint_needed,
    path_distance_to_workspace,
    projector,
    reachable_points,
    widened,
)

__all__ = ["max_tracking_error", "rms_force_error", "apparent_mass_ratio", "log_metrics",
           "check_t_settle", "T_SETTLE", "TRACKING_METRIC", "FORCE_METRIC", "force_metric_name",
           "figures", "tracking_stats", "force_stats", "limit_crossings", "worst_excursion",
           "WallCrossing", "wall_crossings", "contact_loss_figures", "summary_row",
           "markdown_table", "path_distance_to_workspace", "reachable_points", "widened",
           "joint_needed", "projector", "ProjectionError", "Claim", "check_claims"]

_DEG = 180.0 / np.pi

TRACKING_METRIC = "max |S(x - x_d)|"
"""The package's one tracking-error metric (``max_tracking_error``): the Euclidean norm of x - x_d
on the position-controlled axes (both for IC, X only for the paper's HIC), its maximum over the
whole run (t = 0..T)."""



def force_metric_name(t_settle: float = T_SETTLE) -> str:
    """The force metric's name for a window starting at t_settle (s), for captions and headers."""
    return f"RMS |(I - S)(F_e - F_d)| from t = {t_settle:g} s"


FORCE_METRIC = force_metric_name()
"""The package's one force-error metric (``rms_force_error``): the Euclidean norm of F_e - F_d on
the force-controlled axes, its root mean square over the samples from t_settle (``T_SETTLE``) on."""


def figures(value: float, n: int = 3) -> str:
    """``value`` to ``n`` significant figures, without an exponent, trailing zeros kept (26.2,
    0.0123, 0.100, 1230): how the summary lines print a metric, so that a small one (a tuned run's)
    keeps its digits."""
    value = float(value)
    if value == 0.0 or not math.isfinite(value):
        return f"{value:g}"
    digits = n - 1 - math.floor(math.log10(abs(value)))
    rounded = round(value, digits)
    # 9.996 -> 10.0
    if rounded and math.floor(math.log10(abs(rounded))) != math.floor(math.log10(abs(value))):
        digits -= 1
        rounded = round(value, digits)
    return f"{rounded:.{max(digits, 0)}f}"


def _axes(r: SimResult, position: bool) -> np.ndarray:
    S = np.asarray(r.scenario.S, dtype=float)
    return S == 1.0 if position else S == 0.0


def log_metrics(r: SimResult, t_settle: float = T_SETTLE) -> dict:
    """The run metrics of a run's logs (``sim.metrics``: the per-sample terms the generated loop
    accumulates, reduced here by numpy): tracking (m), force_rms and position_rms from t_settle (N,
    m), excursion (deg), peak_tau (N m), faults, contact_lost_s (s), contact_losses, effort_rms and
    limits_rms from t_settle (N m, deg). NaN for the tracking (force) metrics of a run with no
    position- (force-) controlled axis."""
    check_t_settle(t_settle, r.t[-1])
    S = np.asarray(r.scenario.S, dtype=float)
    terms = sample_terms(r.x, r.x_d, r.F_e, r.F_d, r.tau, r.q, r.fault[:, None], S, r.params.q_min,
                         r.params.q_max)
    out = reduce_logs(terms, r.t, t_settle)
    for names, axes in ((("tracking", "position_rms"), S == 1.0), (("force_rms",), S == 0.0)):
        if not axes.any():
            out.update({k: float("nan") for k in names})
    return out


def apparent_mass_ratio(r: SimResult, M_y: float, t_settle: float = T_SETTLE,
                        every: int = 10) -> float:
    """r = M_y (J M^-1 J^T)_yy, the force axis' target mass over the arm's apparent mass along y,
    averaged over the run's samples from ``t_settle`` (s), every ``every``-th one: the
    ``mass_ratio`` of ``studies.closed_forms.force_lag_rms``.

    Parameters
    ----------
    r
        the run (``SimResult``; its q and its arm, ``r.params``).
    M_y
        the target mass on the force-controlled axis (kg, > 0).
    t_settle
        where the average starts (s).
    every
        the stride over the samples (a positive whole number).
    """
    from hic_sym.arm.model import arm_model

    if not (isinstance(M_y, (int, float)) and math.isfinite(M_y) and M_y > 0):
        raise ValueError(f"M_y must be a positive number (kg), got {M_y!r}")
    if int(every) != every or every < 1:
        raise ValueError(f"every must be a positive whole number, got {every!r}")
    m = arm_model(r.params)
    qs = r.q[r.t >= t_settle][::int(every)]
    if not len(qs):
        raise ValueError(f"t_settle = {t_settle!r} s leaves no sample of the run")
    inv = [(np.array(m.J(q)) @ np.linalg.solve(np.array(m.M(q)), np.array(m.J(q)).T))[1, 1]
           for q in qs]
    return float(M_y * np.mean(inv))


def max_tracking_error(r: SimResult) -> float:
    """The tracking metric, ``TRACKING_METRIC`` (m): max over the run (t = 0..T) of the Euclidean
    norm of x - x_d on the position-controlled axes (S = 1). NaN for a run with no such axis. The
    per-sample norm is ``sim.metrics``' (the one the generated loop accumulates)."""
    axes = _axes(r, position=True)
    if not axes.any():
        return float("nan")
    r.need("x", "x_d")
    return float(np.sqrt(np.max(_terms(r)["e_sq"])))


def _terms(r: SimResult) -> dict:
    """``sim.metrics.sample_terms`` of a run's logs (those it computed; None for the others)."""
    none = np.zeros((len(r.t), 2))
    return sample_terms(r.x if r.x is not None else none, r.x_d if r.x_d is not None else none,
                        r.F_e if r.F_e is not None else none, r.F_d if r.F_d is not None else none,
                        r.tau if r.tau is not None else r.q * 0.0, r.q,
                        (r.fault if r.fault is not None else np.zeros(len(r.t)))[:, None],
                        np.asarray(r.scenario.S, dtype=float), r.params.q_min, r.params.q_max)


def rms_force_error(r: SimResult, t_settle: float = T_SETTLE) -> float:
    """The force metric, ``FORCE_METRIC`` (N): the RMS over the samples with t >= t_settle of the
    Euclidean norm of F_e - F_d on the force-controlled axes (S = 0); t_settle defaults to
    ``T_SETTLE`` (0.5 s, past the initial contact transient). NaN for a run with no such axis."""
    check_t_settle(t_settle, r.t[-1])
    axes = _axes(r, position=False)
    if not axes.any():
        return float("nan")
    r.need("F_e", "F_d")
    return float(np.sqrt(np.mean(_terms(r)["f_sq"][r.t >= t_settle])))


def tracking_stats(r: SimResult) -> dict:
    """The tracking metric and a second, different statistic: ``e_max`` is ``max_tracking_error``
    (m); ``e_rms`` is the RMS over the whole run of the same norm (m), not the package's metric."""
    r.need("x", "x_d")
    return {"e_max": max_tracking_error(r), "e_rms": float(np.sqrt(np.mean(_terms(r)["e_sq"])))}


def force_stats(r: SimResult, t_start: float = T_SETTLE) -> dict:
    """The force metric and a second, different statistic, on the force-controlled axes from
    t_start on: ``F_err_rms`` is ``rms_force_error`` (N); ``F_err_max`` the peak of the same norm
    (N), not the package's metric."""
    r.need("F_e", "F_d")
    f_sq = _terms(r)["f_sq"][r.t >= t_start]
    F_max = float(np.sqrt(f_sq.max())) if f_sq.size and _axes(r,
            position=False).any() else float("nan")
    return {"F_err_max": F_max, "F_err_rms": rms_force_error(r, t_start), "t_start": t_start}


@dataclass(frozen=True)
class Crossing:
    """A joint beyond one of its limits: by how much at worst (deg), from when (s), for how long
    (s)."""

    joint: int
    limit: str
    excess_deg: float
    first_t: float
    duration: float


def limit_crossings(r: SimResult) -> list[Crossing]:
    out = []
    dt = r.t[1] - r.t[0]
    for i in range(r.q.shape[1]):
        for name, excess in (("min", r.params.q_min[i] - r.q[:, i]),
                             ("max", r.q[:, i] - r.params.q_max[i])):
            beyond = excess > 0
            if beyond.any():
                out.append(Crossing(i + 1, name, float(excess.max() * _DEG),
                                    float(r.t[np.argmax(beyond)]),
                                    float(beyond.sum() * dt)))
    return out


def worst_excursion(r: SimResult) -> float:
    """The largest angle (deg) by which any joint passes any of its limits over the run (0: none):
    ``sim.metrics``' per-sample excess, its max."""
    return float(np.max(_terms(r)["excess"]) * _DEG)


@dataclass(frozen=True)
class WallCrossing:
    """A link through the wall: ``link`` (1-based, the link driven by that joint) had a joint other
    than the base and the hand below the wall's surface from ``first_t`` (s) for ``duration`` (s),
    at worst ``depth`` (m) below it."""

    link: int
    first_t: float
    duration: float
    depth: float


def wall_crossings(r: SimResult) -> tuple[list[WallCrossing], np.ndarray]:
    """The links that cross the wall, and a (N+1, n) mask of them per step.

    The model's wall acts on the hand only, so nothing stops a link. The criterion: a link crosses
    the wall when one of its ends, other than the base and the hand, is below the surface y = y_wall
    of a wall with K_e > 0 (the links on both sides of an elbow below it are flagged). The base is
    left out, fixed where the user put it (the paper's base is 0.13 m below the surface: the first
    link always spans the line), and so is the hand, whose penetration is the contact itself
    (bounded by p_max). Free space (K_e = 0) crosses nothing, nor does anything after the wall gives
    way (from its t_loss on)."""
    n = r.q.shape[1]
    mask = np.zeros((len(r.t), n), dtype=bool)
    wall = r.scenario.wall
    if wall.K_e <= 0 or n < 2:
        return [], mask
    pts = np.stack([r.params.joint_points(q) for q in r.q])  # (N+1, n+1, 2)
    depth = wall.y_wall - pts[:, 1:n, 1]  # the joints between the base and the hand, > 0: below
    below = (depth > 0) & (r.t < wall.t_loss)[:, None]
    mask[:, :-1] |= below  # the link ending at that joint
    mask[:, 1:] |= below  # and the link it drives
    dt = r.t[1] - r.t[0] if len(r.t) > 1 else 0.0
    out = []
    for j in range(n):
        if mask[:, j].any():
            ends = [e for e in (j, j + 1) if 1 <= e <= n - 1]
            out.append(WallCrossing(j + 1, float(r.t[np.argmax(mask[:, j])]),
                                    float(mask[:, j].sum() * dt),
                                    float(max(depth[:, e - 1].max() for e in ends))))
    return out, mask


def contact_loss_figures(r: SimResult, at_rest: float = 1e-3) -> dict:
    """A contact loss's figures (the run's wall's ``t_loss``), along the force axis y from the
    loss on: ``peak`` the hand's peak speed (m/s), ``travel`` its path length (m), ``down`` how
    far it went below where it was at the loss (m, towards F_d), and ``rest`` the time from the
    loss to the last step moving faster than ``at_rest`` (s; None if it is still moving at the
    horizon's end)."""
    t_loss = r.scenario.wall.t_loss
    if not math.isfinite(t_loss) or not 0 <= t_loss < r.t[-1]:
        raise ValueError(
            f"contact_loss_figures needs a run whose wall gives way within it; its t_loss is "
            f"{float(t_loss)!r} s and it ends at {float(r.t[-1])!r} s")
    h = r.t[1] - r.t[0]  # (two samples at least: t_loss < the end)
    y = r.x[round(t_loss / h):, 1]
    vy = np.abs(np.diff(y)) / h
    moving = np.nonzero(vy > at_rest)[0]
    rest = None if len(moving) and moving[-1] == len(vy) - 1 else (
        float((moving[-1] + 1) * h) if len(moving) else 0.0)
    return {"peak": float(vy.max()), "travel": float(np.abs(np.diff(y)).sum()),
            "down": float(y[0] - y.min()),
            "rest": rest}


def summary_row(r: SimResult, t_settle: float = T_SETTLE) -> dict:
    """One run's row: the tracking metric ``max_tracking_error`` (m), the force metric
    ``rms_force_error`` from t_settle on (N; only for a run with a force-controlled axis), each
    joint's range (deg) and its limit crossings."""
    row = {"scenario": r.scenario.label, "max_tracking_error": max_tracking_error(r)}
    if _axes(r, position=False).any():
        row["rms_force_error"] = rms_force_error(r, t_settle)
        row["t_settle"] = float(t_settle)
    for i in range(r.q.shape[1]):
        row[f"q{i + 1}_min"] = float(r.q[:, i].min() * _DEG)
        row[f"q{i + 1}_max"] = float(r.q[:, i].max() * _DEG)
    row["crossings"] = limit_crossings(r)
    return row


def markdown_table(rows: list[dict]) -> str:
    """A Markdown table of summary rows (errors in mm and N, angles in deg), each error column
    headed by its metric (``TRACKING_METRIC``, ``FORCE_METRIC``)."""
    force = "rms_force_error" in rows[0]
    n = sum(1 for k in rows[0] if k.endswith("_min"))
    head = ["scenario", f"{TRACKING_METRIC} (mm)"]
    if force:
        head.append(f"{force_metric_name(rows[0]['t_settle'])} (N)")
    head = [h.replace("|", "\\|") for h in head]  # a bare | would end the cell
    head += [f"q{i + 1} range (deg)" for i in range(n)] + ["limits crossed"]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for r in rows:
        cross = "; ".join(
            f"q{c.joint} {c.limit} by {c.excess_deg:.1f} deg from t = {c.first_t:.2f} s "
            f"for {c.duration:.2f} s" for c in r["crossings"]) or "none"
        cells = [r["scenario"], f"{r['max_tracking_error'] * 1e3:.2f}"]
        if force:
            cells.append(f"{r['rms_force_error']:.2f}")
        cells += [f"[{r[f'q{i + 1}_min']:.1f}, {r[f'q{i + 1}_max']:.1f}]" for i in range(n)]
        lines.append("| " + " | ".join(cells + [cross]) + " |")
    return "\n".join(lines)


_OPS = {"<=": np.less_equal, "<": np.less, ">=": np.greater_equal, ">": np.greater}


@dataclass(frozen=True)
class Claim:
    """A claim of the paper, the number measured for it and the criterion that decides it.

    The claim holds when ``measured <op> threshold`` (e.g. "worst excursion <= 0.5 deg"); the
    criterion is fixed before the number is computed, and ``unit`` is the unit of both. ``reading``
    names the interpretation where a claim's wording admits several.
    """

    text: str
    measured: float
    op: str
    threshold: float
    unit: str
    reading: str = ""

    def __post_init__(self) -> None:
        if self.op not in _OPS:
            raise ValueError(f"op must be one of {tuple(_OPS)}, got {self.op!r}")
        if not np.isfinite(self.measured):
            raise ValueError(f"measured must be finite, got {self.measured!r} for {self.text!r}")

    @property
    def holds(self) -> bool:
        return bool(_OPS[self.op](self.measured, self.threshold))

    @property
    def criterion(self) -> str:
        return f"{self.op} {self.threshold:g} {self.unit}".strip()

    @property
    def verdict(self) -> str:
        return "holds" if self.holds else "does not hold"


def check_claims(claims: list[Claim], stated: dict[str, str]) -> None:
    """Assert that each claim's verdict, recomputed from its number and criterion, is the one the
    prose ``stated`` ("holds" or "does not hold", keyed by the claim's text and reading)."""
    keys = {f"{c.text} [{c.reading}]" if c.reading else c.text: c for c in claims}
    missing = set(keys) ^ set(stated)
    assert not missing, f"claims and stated verdicts differ in: {sorted(missing)}"
    for key, c in keys.items():
        derived = "holds" if _OPS[c.op](c.measured, c.threshold) else "does not hold"
        assert derived == stated[key], (
            f"{key}: measured {c.measured:.4g} {c.unit} {c.criterion} gives "
            f"{derived!r}, the prose says {stated[key]!r}")
