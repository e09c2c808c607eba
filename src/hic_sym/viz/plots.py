"""Figures shared by the CLI and the notebooks (matplotlib only; nothing here computes the model).
``animate`` and ``arm_points`` (the notebooks' ``arm_points(P.lengths, q)``;
``ArmParams.joint_points`` for an arm) are ``hic_sym.viz.animation``'s, re-exported: the animation
sits below the figures, so the imports run one way."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from hic_sym.sim.results import SimResult
from hic_sym.studies.analysis import (
    T_SETTLE,
    TRACKING_METRIC,
    force_metric_name,
    max_tracking_error,
    rms_force_error,
)
from hic_sym.viz.animation import animate, arm_points

__all__ = ["animate", "arm_points", "plot_tracking_error", "plot_joints", "plot_paths",
           "plot_force", "plot_force_error", "figure", "before_after_figure", "gains_caption",
           "stability_figure", "torque_window", "torque_figure"]

_DEG = 180.0 / np.pi


def _force_metric(r: SimResult, t_settle: float = T_SETTLE) -> str:
    """The force metric as a caption, or why there is none (a run shorter than t_settle)."""
    if r.t[-1] <= t_settle:  # analysis.check_t_settle: t_settle in [0, T)
        return f"no force metric: the run ends by t = {t_settle:g} s"
    return f"{force_metric_name(t_settle)} = {rms_force_error(r, t_settle):.3g} N"


def plot_tracking_error(ax, r: SimResult) -> None:
    """x - x_d (and y - y_d where y is position-controlled) over time, titled with the tracking
    metric."""
    ax.set_title(f"{TRACKING_METRIC} = {max_tracking_error(r) * 1e3:.3g} mm", fontsize=9)
    e = r.tracking_error() * 1e3
    ax.plot(r.t, e[:, 0], label="x - x_d")
    if r.scenario.S[1] == 1.0:
        ax.plot(r.t, e[:, 1], label="y - y_d")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("tracking error (mm)")
    ax.legend()
    ax.grid(True, alpha=0.3)


def plot_joints(ax, r: SimResult) -> None:
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i in range(r.q.shape[1]):
        c = colors[i % len(colors)]
        ax.plot(r.t, r.q[:, i] * _DEG, color=c, label=f"q{i + 1}")
        ax.axhline(r.params.q_min[i] * _DEG, color=c, ls="--", lw=0.8)
        ax.axhline(r.params.q_max[i] * _DEG, color=c, ls=":", lw=0.8)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("joint angle (deg); limits dashed (min), dotted (max)")
    ax.legend()
    ax.grid(True, alpha=0.3)


def plot_paths(ax, r: SimResult, t0: float, t1: float, title: str, n_arms: int = 4) -> None:
    m = (r.t >= t0) & (r.t <= t1)
    ax.plot(r.x_d[m, 0], r.x_d[m, 1], "k--", lw=1, label="desired")
    ax.plot(r.x[m, 0], r.x[m, 1], lw=1.5, label="hand")
    idx = np.flatnonzero(m)
    for k in idx[np.linspace(0, len(idx) - 1, n_arms).astype(int)]:
        p = r.params.joint_points(r.q[k])
        ax.plot(p[:, 0], p[:, 1], "o-", color="0.5", lw=1, ms=3)
    if r.scenario.wall.K_e > 0:
        ax.axhline(r.scenario.wall.y_wall, color="brown", lw=1, label="wall")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title)
    ax.legend(fontsize="small")
    ax.grid(True, alpha=0.3)


def plot_force(ax, r: SimResult) -> None:
    ax.plot(r.t, r.F_e[:, 1], label="F_e,y (hand on wall)")
    ax.plot(r.t, r.F_d[:, 1], "k--", label="F_d,y")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("force (N)")
    ax.legend()
    ax.grid(True, alpha=0.3)


def plot_force_error(ax, r: SimResult) -> None:
    """F_e,y - F_d,y over time, titled with the force metric."""
    ax.set_title(_force_metric(r), fontsize=9)
    ax.plot(r.t, r.F_e[:, 1] - r.F_d[:, 1], color="tab:red", label="F_e,y - F_d,y")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("force error (N)")
    ax.legend()
    ax.grid(True, alpha=0.3)


def figure(r: SimResult, title: str | None = None):
    """The paper's four panels (a) error, (b) joints, (c) forward and (d) backward path; for a case
    with a wall, the contact force against F_d and the force error as well."""
    has_wall = r.scenario.wall.K_e > 0
    ncols = 3 if has_wall else 2
    fig, axes = plt.subplots(2, ncols, figsize=(5 * ncols, 8.5), constrained_layout=True)
    axes = axes.T.ravel() if not has_wall else axes.ravel()
    half = 0.5 * r.t[-1]
    if has_wall:
        plot_force(axes[0], r)
        plot_tracking_error(axes[1], r)
        plot_joints(axes[2], r)
        plot_paths(axes[3], r, 0.0, half, "(c) forward path")
        plot_paths(axes[4], r, half, r.t[-1], "(d) backward path")
        plot_force_error(axes[5], r)
    else:
        plot_tracking_error(axes[0], r)
        plot_joints(axes[1], r)
        plot_paths(axes[2], r, 0.0, half, "(c) forward path")
        plot_paths(axes[3], r, half, r.t[-1], "(d) backward path")
    fig.suptitle(title or r.scenario.label)
    return fig


def gains_caption(overrides: dict, digits: int = 3) -> str:
    """A one-line caption of gain overrides, e.g. "W_v = (0.62, 1.5, 6.2), B_d = (160, 20)"."""
    def fmt(v):
        if isinstance(v, (tuple, list, np.ndarray)):
            return "(" + ", ".join(f"{float(u):.{digits}g}" for u in v) + ")"
        return f"{float(v):.{digits}g}"
    return ", ".join(f"{k} = {fmt(v)}" for k, v in overrides.items())


def before_after_figure(before: SimResult, after: SimResult, title: str, t_settle: float = 0.5):
    """Two runs of one scenario side by side: the tracking error on the position-controlled axes,
    the force error (with a wall) and the joints with their limits; the cost window t >= t_settle
    shaded. Each run's legend gives its tracking metric and its force metric."""
    has_wall = before.scenario.wall.K_e > 0
    ncols = 3 if has_wall else 2
    fig, axes = plt.subplots(1, ncols, figsize=(5.2 * ncols, 4.2), constrained_layout=True)
    for r, name, style in ((before, "before", "-"), (after, "after", "-")):
        S = np.asarray(r.scenario.S)
        e = np.linalg.norm((r.x - r.x_d) * S, axis=1) * 1e3
        axes[0].semilogy(r.t, np.maximum(e, 1e-6), style,
                         label=f"{name}: {TRACKING_METRIC} = {max_tracking_error(r) * 1e3:.3g} mm")
        if has_wall:
            axes[1].semilogy(r.t, np.maximum(np.abs(r.F_e[:, 1] - r.F_d[:, 1]), 1e-6), style,
                             label=f"{name}: {_force_metric(r, t_settle)}")
    axes[0].set_ylabel("|S(x - x_d)| (mm, log)")
    if has_wall:
        axes[1].set_ylabel("|F_e,y - F_d,y| (N, log)")
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    ax = axes[-1]
    for i in range(after.q.shape[1]):
        c = colors[i % len(colors)]
        ax.plot(before.t, before.q[:, i] * _DEG, color=c, ls=":", lw=1)
        ax.plot(after.t, after.q[:, i] * _DEG, color=c, label=f"q{i + 1} (dotted: before)")
        ax.axhline(after.params.q_min[i] * _DEG, color=c, ls="--", lw=0.6)
        ax.axhline(after.params.q_max[i] * _DEG, color=c, ls="--", lw=0.6)
    ax.set_ylabel("joint angle (deg); limits dashed")
    for a in axes:
        a.set_xlabel("t (s)")
        a.axvspan(t_settle, after.t[-1], color="0.9", zorder=0)
        a.grid(True, alpha=0.3, which="both")
        a.legend(fontsize="small")
    fig.suptitle(title, fontsize=9)
    return fig


def torque_window(ident, log, seconds: float = 10.0) -> tuple[slice, str]:
    """The rows of ``log`` that ``torque_figure`` shows (the first ``seconds`` past the filter's
    edge) and the window in words, for its title and the report's caption."""
    from hic_sym.studies.identify import filtered

    keep = filtered(log, ident.cutoff)[4]
    rows = slice(keep.start, min(keep.stop, keep.start + int(round(seconds / log.dt))))
    t, span = log.t[rows], f"the log's {log.t[0]:.3g} to {log.t[-1]:.3g} s"
    cut = (f"its first {t[-1] - t[0]:.3g} s past the filter's edge" if rows.stop < keep.stop
           else "less the filter's edges")
    return rows, f"t = {t[0]:.3g} to {t[-1]:.3g} s of {span} ({cut})"


def torque_figure(ident, log, seconds: float = 10.0, name: str | None = None):
    """Measured against predicted torques, a panel per joint, over the first ``seconds`` of ``log``
    past the filter's edge (``torque_window``, said in the title; ``hic-sym identify``'s report); a
    log with the hand's force shows its net torques (``studies.identify.net_torques``)."""
    from hic_sym.studies.identify import filtered, net_torques

    q, dq, ddq, _, _ = filtered(log, ident.cutoff)
    rows, window = torque_window(ident, log, seconds)
    tau = ident.predict(q[rows], dq[rows], ddq[rows])
    measured = net_torques(ident.params, log)
    fig, axes = plt.subplots(log.n, 1, figsize=(8, 1.8 * log.n + 0.9), sharex=True, squeeze=False)
    for j, ax in enumerate(axes[:, 0]):
        ax.plot(log.t[rows], measured[rows, j], lw=0.6, color="0.6",
                label="measured" + (" - J^T F_e" if log.F_e is not None else ""))
        ax.plot(log.t[rows], tau[:, j], lw=1.0, color="C0", label="predicted")
        ax.set_ylabel(f"tau{j + 1} (N m)")
    axes[0, 0].legend(loc="upper right", fontsize=8)
    axes[0, 0].set_title(f"{name + ': ' if name else ''}{window}", fontsize=9)
    axes[-1, 0].set_xlabel("t (s)")
    fig.tight_layout()
    return fig


def stability_figure(smap, title: str | None = None):
    """The stability map (``studies.stability_result.StabilityMap``): one panel per mass scale, the
    wall's stiffness (log) against the sensor's delay, each point coloured by its margin 1 - rho
    (green holds the required margin, red does not), marked by its device simulation (o settled, x
    did not, . not simulated), the stable region's edge (rho = 1) drawn where the grid crosses
    it."""
    pts = smap.points
    scales = sorted({p.mass_scale for p in pts})
    fig, axes = plt.subplots(1, len(scales), figsize=(4.2 * len(scales), 3.8), squeeze=False,
                             sharey=True)
    lim = max([1e-6] + [abs(p.margin) for p in pts if np.isfinite(p.margin)])
    for ax, m in zip(axes[0], scales):
        sel = [p for p in pts if p.mass_scale == m]
        K, d = np.array([p.K_e for p in sel]), np.array([p.delay_ms for p in sel])
        # no rest point: the worst colour
        margin = np.array([p.margin if np.isfinite(p.margin) else -lim for p in sel])
        sc = ax.scatter(K, d, c=margin, cmap="RdYlGn", vmin=-lim, vmax=lim, s=160, edgecolors="k",
                        linewidths=0.5)
        for p in sel:
            mark = {True: "o", False: "x", None: "."}[p.settled]
            ax.plot(p.K_e, p.delay_ms, mark, color="k", ms=5, mfc="none")
        Ks, ds = sorted(set(K)), sorted(set(d))
        if len(Ks) > 1 and len(ds) > 1 and smap.env.wall_damping[0] == smap.env.wall_damping[1]:
            grid = np.array([[next(p.rho for p in sel if p.K_e == k and p.delay_ms == t)
                              for k in Ks] for t in ds])
            if np.all(np.isfinite(grid)) and grid.min() < 1 < grid.max():
                ax.contour(Ks, ds, grid, levels=[1.0], colors="k", linewidths=1.2)
        ax.set_xscale("log" if min(K) > 0 else "linear")
        ax.set_title(f"masses x{m:g}", fontsize=9)
        ax.set_xlabel("wall stiffness K_e (N/m)")
        ax.grid(True, alpha=0.3)
    axes[0][0].set_ylabel("force-sensor delay (ms)")
    fig.colorbar(sc, ax=axes[0].tolist(), label=f"margin 1 - rho (required > {smap.margin:g})")
    band = smap.agreement()["excluded"]
    fig.suptitle((title or f"{smap.label}: {'holds' if smap.holds else 'does NOT hold'} the range "
                           f"(worst rho {smap.worst.rho:.4f})")
                  + f"; o settled, x did not, . not simulated; {band} of "
                    f"{len(pts)} points within 0.02 of rho = 1 (prediction and simulation not "
                    f"compared there)", fontsize=9)
    return fig
