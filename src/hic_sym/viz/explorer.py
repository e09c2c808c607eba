"""A live gain explorer: ``Explorer(scenario).update(W_v=..., B_d=..., ...)`` reruns the compiled
closed loop and redraws the hand's path, the contact force and the joint angles in place;
``Explorer.widgets()`` binds it to ipywidgets sliders.

The callback is plain Python, so tests and benchmarks drive it without a browser. A run that
diverges is drawn up to where it stopped, with the reason in the figure's title; a value the
simulator refuses (``ValueError``) or a warning it raises (a step too large for the wall) is shown
the same way, never as a traceback.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass

import numpy as np

from hic_sym.control.gain_spec import GAIN_SPECS

__all__ = ["Slider", "SLIDERS", "sliders_of", "Explorer"]

_DEG = 180.0 / np.pi


@dataclass(frozen=True)
class Slider:
    """One explorer control: the range [lo, hi], the paper's value, log-scaled or not, and the
    unit."""

    lo: float
    hi: float
    default: float
    log: bool
    unit: str
    vector: bool  # a per-axis or per-joint gain, set to the same value on every entry


def sliders_of(specs) -> dict[str, Slider]:
    """The explorer's controls: a slider per gain of ``specs`` (``control.gain_spec.GAIN_SPECS``)
    that has one, at the gain's default and in its unit, then the wall's stiffness K_e."""
    out = {s.name: Slider(s.slider[0], s.slider[1], s.default, s.slider[2], s.unit, s.size != "1")
           for s in specs if s.slider is not None}
    return out | {"K_e": Slider(1e3, 1e5, 1e4, True, "N/m (the wall)", False)}


SLIDERS = sliders_of(GAIN_SPECS)


class Explorer:
    """The figure and its callback. ``update(**values)`` returns what it printed: ``e_max_mm``, the
    tracking metric (``analysis.max_tracking_error``, mm), ``force_err_N``, the force metric
    (``analysis.rms_force_error`` from t = 0.5 s, N, with a wall), the worst joint excursion beyond
    a limit (deg), ``diverged`` (the reason or None) and the seconds the run and the redraw took."""

    def __init__(self, scenario: str = "hic", figsize=(12.0, 3.8)):
        import matplotlib.pyplot as plt

        from hic_sym.sim.simulate import simulate

        if scenario not in ("ic", "hic"):
            raise ValueError(f"scenario must be 'ic' or 'hic', got {scenario!r}")
        self.scenario = scenario
        base = simulate(scenario, jla=True)  # compiles once; fixes the axes and the desired path
        self.fig, (self.ax_path, self.ax_force, self.ax_q) = plt.subplots(1, 3, figsize=figsize,
                                                                          constrained_layout=True)
        ax = self.ax_path
        ax.plot(base.x_d[:, 0], base.x_d[:, 1], "k--", lw=1, label="desired")
        self._paper_path, = ax.plot(base.x[:, 0], base.x[:, 1], color="0.7", lw=1,
                                    label="paper's gains")
        self._path, = ax.plot([], [], color="tab:blue", lw=1.5, label="this run")
        if base.scenario.wall.K_e > 0:
            ax.axhline(base.scenario.wall.y_wall, color="saddlebrown", lw=1, label="wall")
        lo, hi = base.x_d.min(axis=0), base.x_d.max(axis=0)
        pad = np.maximum(0.4 * (hi - lo), 0.03)  # a flat path (the HIC study) still gets +-3 cm
        ax.set_xlim(lo[0] - pad[0], hi[0] + pad[0])
        ax.set_ylim(lo[1] - pad[1], hi[1] + pad[1])
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.legend(fontsize=7, loc="upper right")
        ax.grid(alpha=0.3)
        ax = self.ax_force
        self.has_wall = base.scenario.wall.K_e > 0
        ax.plot(base.t, base.F_d[:, 1], "k--", lw=1, label="F_d,y")
        self._force, = ax.plot([], [], color="tab:blue", lw=1.2, label="F_e,y")
        _time_axes(ax, base.t, (-80, 20), "force on the wall, y (N)")
        ax = self.ax_q
        colors = ["tab:blue", "tab:orange", "tab:green"]
        self._q = []
        for i in range(base.q.shape[1]):
            c = colors[i % 3]
            self._q.append(ax.plot([], [], color=c, label=f"q{i + 1}")[0])
            ax.axhline(base.params.q_min[i] * _DEG, color=c, ls="--", lw=0.7)
            ax.axhline(base.params.q_max[i] * _DEG, color=c, ls=":", lw=0.7)
        _time_axes(ax, base.t, (-180, 180), "joint angle (deg); limits dashed/dotted")
        self.values = {k: s.default for k, s in SLIDERS.items()} | {"jla": True}
        self.last: dict = {}
        # Draw the static parts once (the layout computed with a two-line title), then only the
        # lines and the title on each update, over a saved background (blitting): the redraw costs a
        # few ms instead of a full render of three axes.
        self._title = self.fig.suptitle("\n", fontsize=9)
        self.fig.canvas.draw()
        self.fig.set_layout_engine("none")
        self._dynamic = [self._path, self._force, *self._q, self._title]
        for a in self._dynamic:
            a.set_animated(True)
        self.fig.canvas.draw()
        self._background = self.fig.canvas.copy_from_bbox(self.fig.bbox)

    def overrides(self, values: dict) -> dict:
        """simulate's overrides for slider values (vector gains repeated over their entries)."""
        from hic_sym.control.gains import ControllerGains

        paper = ControllerGains.paper(3)
        out = {}
        for k, v in values.items():
            if k == "jla":
                continue
            if k not in SLIDERS:
                raise ValueError(
                    f"unknown explorer control {k!r} (one of {', '.join([*SLIDERS, 'jla'])})")
            out[k] = (float(v),) * len(getattr(paper, k)) if SLIDERS[k].vector else float(v)
        if out.get("K_jl", 0.0) > 0:
            out["B_jl"] = 2.0 * np.sqrt(out["K_jl"])  # critically damped barrier
        return out

    def update(self, **values) -> dict:
        """Rerun with these slider values (the others keep theirs) and redraw; returns the
        figures."""
        from hic_sym.sim.results import SimulationError
        from hic_sym.sim.simulate import simulate
        from hic_sym.studies.analysis import max_tracking_error, rms_force_error, worst_excursion

        t0 = time.perf_counter()
        unknown = sorted(set(values) - set(SLIDERS) - {"jla"})
        # a caller's mistake, not a slider value: raised, and the state is left as it was
        if unknown:
            raise ValueError(
                f"unknown explorer control {unknown[0]!r} (one of {', '.join([*SLIDERS, 'jla'])})")
        self.values = {**self.values, **values}
        jla = bool(self.values["jla"])
        problem, r = None, None
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                r = simulate(self.scenario, jla=jla, on_divergence="keep",
                             **self.overrides(self.values))
            except (ValueError, SimulationError) as exc:
                problem = str(exc).splitlines()[0]
        warned = [str(w.message).splitlines()[0] for w in caught]
        t_run = time.perf_counter() - t0
        stats = {"e_max_mm": float("nan"), "force_err_N": float("nan"),
                 "excursion_deg": float("nan"),
                 "diverged": None, "problem": problem, "warnings": warned}
        if r is not None:
            stop = len(r.t)
            if r.diverged is not None:
                stats["diverged"] = r.diverged
                finite = np.all(np.isfinite(r.x), axis=1)
                stop = int(np.argmin(finite)) if not finite.all() else stop
            self._path.set_data(r.x[:stop, 0], r.x[:stop, 1])
            self._force.set_data(r.t[:stop], r.F_e[:stop, 1])
            for i, line in enumerate(self._q):
                line.set_data(r.t[:stop], r.q[:stop, i] * _DEG)
            if r.diverged is None:
                stats["e_max_mm"] = max_tracking_error(r) * 1e3
                stats["excursion_deg"] = float(worst_excursion(r))
                if self.has_wall:
                    stats["force_err_N"] = rms_force_error(r)
        else:
            for line in (self._path, self._force, *self._q):
                line.set_data([], [])
        self._title.set_text(self.caption(stats))
        self._title.set_color("tab:red" if (problem or stats["diverged"]) else "k")
        canvas = self.fig.canvas
        canvas.restore_region(self._background)
        for a in self._dynamic:
            self.fig.draw_artist(a)
        canvas.blit(self.fig.bbox)
        stats["seconds_run"] = t_run
        stats["seconds"] = time.perf_counter() - t0
        self.last = stats
        return stats

    @property
    def title(self) -> str:
        """The figure's title as the last update drew it: the gains, then the metrics, or DIVERGED /
        REFUSED with the reason."""
        return self._title.get_text()

    def png(self) -> bytes:
        """The figure as drawn by the last update, PNG-encoded (fast compression) for a widget."""
        import io

        from PIL import Image

        buf = io.BytesIO()
        Image.fromarray(np.asarray(self.fig.canvas.buffer_rgba())).save(buf, format="png",
                compress_level=1)
        return buf.getvalue()

    def caption(self, stats: dict) -> str:
        from hic_sym.studies.analysis import FORCE_METRIC, TRACKING_METRIC

        v = self.values
        gains = ", ".join(
            f"{k} = {v[k]:.3g}" for k in SLIDERS) + f", JLA {'on' if v['jla'] else 'off'}"
        head = f"{self.scenario.upper()}: {gains}"
        if stats["problem"]:
            return f"{head}\nREFUSED: {stats['problem']}"
        if stats["diverged"]:
            return f"{head}\nDIVERGED: {stats['diverged']}"
        line = f"{TRACKING_METRIC} = {stats['e_max_mm']:.3g} mm"
        if self.has_wall:
            line += f", {FORCE_METRIC} = {stats['force_err_N']:.3g} N"
        line += f", worst joint excursion {stats['excursion_deg']:.1f} deg"
        if stats["warnings"]:
            line += f"  (warning: {stats['warnings'][0]})"
        return f"{head}\n{line}"

    def widgets(self):
        """ipywidgets sliders bound to ``update``, and the figure below them (needs ipywidgets)."""
        try:
            import ipywidgets as w
        except ImportError:
            raise ImportError(
                "the explorer's sliders need ipywidgets: pip install ipywidgets") from None
        controls = {}
        for k, s in SLIDERS.items():
            if s.log:
                controls[k] = w.FloatLogSlider(value=s.default, base=10, min=np.log10(s.lo),
                                               max=np.log10(s.hi),
                                               step=0.05, description=k, continuous_update=False)
            else:
                controls[k] = w.FloatSlider(value=s.default, min=s.lo, max=s.hi,
                                            step=(s.hi - s.lo) / 100,
                                            description=k, continuous_update=False)
            controls[k].tooltip = s.unit
        controls["jla"] = w.Checkbox(value=True, description="JLA")
        image = w.Image(format="png")
        text = w.HTML()

        def redraw(change=None):
            stats = self.update(**{k: c.value for k, c in controls.items()})
            image.value = self.png()
            text.value = (f"<pre>{self.caption(stats)}\n"
                          f"(run + redraw {stats['seconds'] * 1e3:.0f} ms)</pre>")

        for c in controls.values():
            c.observe(redraw, names="value")
        redraw()
        return w.VBox([w.HBox(list(controls.values())[:4]), w.HBox(list(controls.values())[4:]),
                       text, image])


def _time_axes(ax, t, ylim, ylabel: str) -> None:
    """A panel against time over the run: limits, labels, legend and grid."""
    ax.set_xlim(t[0], t[-1])
    ax.set_ylim(*ylim)
    ax.set_xlabel("t (s)")
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=7, loc="upper right")
    ax.grid(alpha=0.3)
