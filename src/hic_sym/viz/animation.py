"""The arm animated: ``animate(result)`` gives a ``matplotlib.animation.FuncAnimation`` of a run,
``save(anim, path)`` writes it as GIF (Pillow) or MP4 (ffmpeg, when on the PATH).

Each frame draws the links and joints (a joint and the link it drives in red while the joint is
beyond its limits; a link in red while it crosses the wall, ``analysis.wall_crossings``, listed on
the animation as ``wall_crossings``), the wall, the desired path, the hand's trace so far, the
contact force as an arrow from the hand (the force the hand exerts on the wall; by default 300 N
draws the arm's reach, so the arrow scales with the arm: the legend gives the scale), and the time.
Frames are subsampled from the run's steps to ``fps`` frames a second of animation, real time by
default (``speed`` = 1); ``save`` shows a progress bar over them (``hic_sym.progress``).
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hic_sym.arm.params import ArmParams
from hic_sym.progress import progress
from hic_sym.sim.results import SimResult
from hic_sym.studies.analysis import wall_crossings

__all__ = ["animate", "arm_points", "save", "FORMATS", "check_output", "FORCE_REACH_N"]

FORMATS = (".gif", ".mp4")
_OK, _BAD = "tab:blue", "tab:red"
FORCE_REACH_N = 300.0
"""The default force scale: an arrow of 300 N is as long as the arm's reach (the sum of its links),
so 30 N draws a tenth of the arm whatever its size (0.002 m/N, 10 N = 2 cm, on the paper's 0.6-m
arm; 10 N = 10 cm on a 3-m arm)."""


def arm_points(arm, q) -> np.ndarray:
    """Joint and hand positions, (n+1, 2), the base first: ``ArmParams.joint_points(q)`` for an arm
    (its base and angle offsets included), or for a bare sequence of link lengths the standard arm
    with those links, its base at the origin (the notebooks' ``arm_points(P.lengths, q)``)."""
    if not isinstance(arm, ArmParams):
        lengths = tuple(float(v) for v in arm)
        arm = ArmParams.uniform_rods(lengths, (1.0,) * len(lengths))
    return arm.joint_points(q)


def _frames(t: np.ndarray, fps: float, speed: float) -> np.ndarray:
    """Indices of the steps shown: one every 1/fps s of animation, speed x real time, last
    included."""
    shown = np.arange(t[0], t[-1] + 1e-12, speed / fps)
    idx = np.unique(np.clip(np.searchsorted(t, shown - 1e-12), 0, len(t) - 1))
    if idx[-1] != len(t) - 1:
        idx = np.append(idx, len(t) - 1)
    return idx


def _wall_artists(ax, wall) -> list:
    """The wall's span and surface (none for free space), its t_loss in the legend."""
    if wall.K_e <= 0:
        return []
    gives = f", gives way at t = {wall.t_loss:g} s" if np.isfinite(wall.t_loss) else ""
    return [ax.axhspan(ax.get_ylim()[0], wall.y_wall, color="peru", alpha=0.15, lw=0),
            ax.axhline(wall.y_wall, color="saddlebrown", lw=1.2,
                       label=f"wall, K_e = {wall.K_e:g} N/m{gives}")]


def _show_wall(arts: list, gone: bool) -> None:
    """The wall as it is at a frame: faded and dotted from its t_loss on (a contact loss)."""
    for art, alpha in zip(arts, (0.15, 1.0)):
        art.set_alpha(0.25 * alpha if gone else alpha)
        art.set_linestyle(":" if gone else "-")


def _title(r: SimResult, title: str | None, caption: str | None) -> str:
    """The figure's title: ``title`` (default the scenario's label), then ``caption`` and a diverged
    run's reason on a second line."""
    head = title if title is not None else r.scenario.label
    sub = caption if caption is not None else ""
    if r.diverged:
        sub = (sub + "; " if sub else "") + f"DIVERGED: {r.diverged}"
    return head + ("\n" + sub if sub else "")


def _view(r: SimResult, idx, reach: float):
    """The axes' lower and upper corners (m): every frame's joints and the desired path, 8 % of the
    reach around them (non-finite points dropped)."""
    every = np.vstack([r.params.joint_points(r.q[i]) for i in idx] + [r.x_d])
    every = every[np.all(np.isfinite(every), axis=1)]
    return every.min(axis=0) - 0.08 * reach, every.max(axis=0) + 0.08 * reach


@dataclass(frozen=True)
class _Artists:
    """What a frame redraws: the wall's artists, the hand's trace, the links, the joints, the force
    arrow and the clock's text."""

    wall: list
    trace: object
    links: list
    joints: object
    arrow: object
    clock: object


def _artists(fig, ax, r: SimResult, force_scale: float, crossings) -> _Artists:
    """The run's static parts drawn on ``ax`` (the wall, the desired path, the base, the legend
    under ``fig``) and the artists each frame redraws, empty."""
    p = r.params
    wall_art = _wall_artists(ax, r.scenario.wall)
    ax.plot(r.x_d[:, 0], r.x_d[:, 1], "k--", lw=0.8, label="desired path")
    trace, = ax.plot([], [], color="tab:green", lw=1.2, label="hand")
    n = len(p.lengths)
    links = [ax.plot([], [], "-", lw=4, color=_OK, solid_capstyle="round")[0] for _ in range(n)]
    joints = ax.scatter(np.zeros(n), np.zeros(n), s=40, c=[_OK] * n, zorder=3, edgecolors="k")
    ax.plot([p.base[0]], [p.base[1]], "ks", ms=11, zorder=2.5)  # the base, under the shoulder joint
    arrow = ax.quiver([0.0], [0.0], [0.0], [0.0], angles="xy", scale_units="xy", scale=1.0,
                      color="tab:purple", width=0.008, zorder=4)
    ax.plot([], [], color="tab:purple", lw=2,
            label=f"contact force (10 N = {10 * force_scale * 100:.3g} cm)")
    ax.plot([], [], "o", color=_BAD, label="joint beyond its limit")
    if crossings:
        ax.plot([], [], "-", lw=4, color=_BAD, label="link through the wall")
    fig.legend(loc="outside lower center", ncol=3, fontsize=7)
    clock = ax.text(0.98, 0.97, "", transform=ax.transAxes, ha="right", va="top", fontsize=9,
                    family="monospace")
    return _Artists(wall_art, trace, links, joints, arrow, clock)


def _drawer(r: SimResult, idx, through, force_scale: float, a: _Artists):
    """The function that draws frame k (the run's step ``idx[k]``) and returns its artists (links,
    joints, trace, arrow, text, the wall's); ``through``: (steps, links), the links through the
    wall."""
    p, wall = r.params, r.scenario.wall
    q_lo, q_hi = np.asarray(p.q_min), np.asarray(p.q_max)

    def draw(k):
        i = idx[k]
        pts = p.joint_points(r.q[i])
        beyond = (r.q[i] < q_lo) | (r.q[i] > q_hi)
        for j, line in enumerate(a.links):
            line.set_data(pts[j:j + 2, 0], pts[j:j + 2, 1])
            line.set_color(_BAD if beyond[j] or through[i, j] else _OK)
        a.joints.set_offsets(pts[:-1])
        a.joints.set_facecolors([_BAD if b else _OK for b in beyond])
        a.trace.set_data(r.x[:i + 1, 0], r.x[:i + 1, 1])
        a.arrow.set_offsets([pts[-1]])
        a.arrow.set_UVC([r.F_e[i, 0] * force_scale], [r.F_e[i, 1] * force_scale])
        f = float(np.hypot(*r.F_e[i]))
        q_deg = " ".join(f"{v:6.1f}" for v in np.degrees(r.q[i]))
        gone = r.t[i] >= wall.t_loss
        _show_wall(a.wall, gone)
        a.clock.set_text(f"t = {r.t[i]:5.2f} s   |F_e| = {f:5.1f} N"
                         + ("   wall gone" if gone and a.wall else "")
                         + f"\nq = ({q_deg}) deg")
        return [*a.links, a.joints, a.trace, a.arrow, a.clock, *a.wall]

    return draw


def animate(r: SimResult, fps: float = 25.0, speed: float = 1.0, force_scale: float | None = None,
            title: str | None = None, caption: str | None = None, dpi: float = 80.0,
            figsize=(6.4, 4.6)):
    """A ``FuncAnimation`` of the run ``r``.

    Parameters
    ----------
    r
        the run (``SimResult``).
    fps
        frames a second of animation (> 0).
    speed
        seconds of the run a second of animation (1 = real time).
    force_scale
        arrow length per newton (m/N); None: the reach / ``FORCE_REACH_N`` (0.002 m/N on the
        paper's arm).
    title
        the figure's title (default: the scenario's label).
    caption
        a second line (for example the gains, ``plots.gains_caption``); a diverged run's reason is
        appended.
    dpi, figsize
        the figure's resolution (dots per inch, > 0) and size (inches), as matplotlib's.
    """
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation

    reach = float(np.asarray(r.params.lengths).sum())
    if force_scale is None:
        force_scale = reach / FORCE_REACH_N
    for name, v in (("fps", fps), ("speed", speed), ("force_scale", force_scale), ("dpi", dpi)):
        if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a positive number, got {v!r}")
    idx = _frames(r.t, fps, speed)
    crossings, through = wall_crossings(r)
    lo, hi = _view(r, idx, reach)
    fig, ax = plt.subplots(figsize=figsize, dpi=dpi, constrained_layout=True)
    ax.set(xlim=(lo[0], hi[0]), ylim=(lo[1], hi[1]), aspect="equal", xlabel="x (m)", ylabel="y (m)")
    ax.grid(alpha=0.3)
    ax.set_title(_title(r, title, caption), fontsize=8)
    draw = _drawer(r, idx, through, force_scale, _artists(fig, ax, r, force_scale, crossings))
    anim = FuncAnimation(fig, draw, frames=len(idx), interval=1000.0 / fps, blit=False)
    anim.frame_indices = idx  # the run's steps shown, for tests and captions
    # draws frame k, returns its artists (links, joints, trace, arrow, text, the wall's)
    anim.draw_frame = draw
    anim.fps = fps
    anim.force_scale = force_scale  # m/N, as the legend states it
    anim.wall_crossings = crossings  # the links through the wall (analysis.WallCrossing), drawn red
    return anim


def check_output(path) -> Path:
    """The output path, or ValueError (one line) for an unknown format, a missing ffmpeg or a path
    that cannot be written; checked before any frame is drawn."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise ValueError(
            f"unknown animation format {path.suffix or '(none)'!r} for {str(path)!r}: "
            "use .gif or .mp4")
    if suffix == ".mp4" and shutil.which("ffmpeg") is None:
        raise ValueError(
            f"cannot write {str(path)!r}: MP4 needs ffmpeg on the PATH (not "
            "found); write a .gif instead")
    existed = path.exists()
    try:
        with path.open("ab"):
            pass
    except OSError as exc:
        raise ValueError(f"cannot write {str(path)!r}: {exc.strerror}") from None
    if not existed:
        path.unlink()
    return path


def save(anim, path) -> Path:
    """Write the animation: GIF through Pillow, MP4 through ffmpeg."""
    import matplotlib.pyplot as plt
    from matplotlib.animation import FFMpegWriter, PillowWriter

    path = check_output(path)
    writer = (PillowWriter(fps=anim.fps) if path.suffix.lower() == ".gif"
              else FFMpegWriter(fps=anim.fps))
    with progress(total=len(anim.frame_indices), desc=f"animating {path.name}",
                  unit="frame") as bar:
        anim.save(str(path), writer=writer, progress_callback=lambda i, n: bar.update(1))
    plt.close(anim._fig)
    return path
