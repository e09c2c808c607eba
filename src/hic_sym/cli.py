"""The ``hic-sym`` command line: build, simulate, reproduce, tune, animate, sweep, bench."""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

__all__ = ["main"]


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, no usage dump
        self.exit(2, f"{self.prog}: error: {message}\n")


def _writable(path: Path) -> Path:
    """Fail early, with the path in the message, if ``path`` cannot be written."""
    try:
        with path.open("a"):
            pass
    except OSError as exc:
        raise ValueError(f"cannot write {str(path)!r}: {exc.strerror}") from None
    return path


def _cmd_build(args) -> int:
    import json
    import time

    from hic_sym.codegen import build as codegen
    from hic_sym.sim.device import write_replay

    t0 = time.perf_counter()
    out = codegen.build(force=args.force)
    replay = write_replay(out)  # a build step above the simulator: it runs the HIC scenario
    manifest = json.loads((out / "manifest.json").read_text())
    for unit, info in manifest["units"].items():
        print(f"{unit}: {info['lines']} lines, functions {', '.join(info['functions'])}")
    print(f"{replay.name}: the firmware's recorded tick sequence")
    print(f"built {out} in {time.perf_counter() - t0:.1f} s (hash {manifest['source_hash'][:12]})")
    return 0


def _save_figure(r, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hic_sym.viz.plots import figure

    fig = figure(r)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _metrics_line(r) -> str:
    """The run's two metrics, each named: the tracking metric and (with a force-controlled axis) the
    force metric."""
    from hic_sym.studies.analysis import FORCE_METRIC, T_SETTLE, TRACKING_METRIC, max_tracking_error, rms_force_error

    line = f"{TRACKING_METRIC} {max_tracking_error(r) * 1e3:.1f} mm"
    if 0.0 in r.scenario.S:
        line += (f"; {FORCE_METRIC} {rms_force_error(r):.2f} N" if r.t[-1] > T_SETTLE
                 else f"; no force metric (the run ends by t = {T_SETTLE:g} s)")
    return line


def _cmd_simulate(args) -> int:
    from hic_sym.sim.simulate import simulate

    out = _writable(Path(args.out))
    plot = _writable(Path(args.plot)) if args.plot else None
    r = simulate(args.scenario, jla=not args.no_jla,
                 backend="interpreted" if args.interpreted else "compiled", h=args.h, T=args.T)
    r.to_csv(out)
    if plot:
        _save_figure(r, plot)
    print(f"{r.scenario.label} ({r.backend}): {len(r.t)} rows -> {out}; {_metrics_line(r)}")
    return 0


def _cmd_reproduce(args) -> int:
    import numpy as np

    from hic_sym.sim.scenarios import PAPER_SCENARIOS
    from hic_sym.sim.simulate import simulate

    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"cannot create {str(out)!r}: {exc.strerror}") from None
    for sc in PAPER_SCENARIOS:
        r = simulate(sc)
        csv_path = _writable(out / f"{sc.label}.csv")
        r.to_csv(csv_path)
        _save_figure(r, out / f"{sc.label}.png")
        qr = " ".join(f"q{i + 1}[{np.degrees(r.q[:, i].min()):.1f},{np.degrees(r.q[:, i].max()):.1f}]"
                      for i in range(r.q.shape[1]))
        print(f"{sc.label}: {_metrics_line(r)}; joint ranges (deg) {qr}")
    print(f"wrote {len(PAPER_SCENARIOS)} CSV and PNG pairs to {out}")
    return 0


def _key_values(items, what: str) -> dict:
    out = {}
    for item in items or ():
        key, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"{what} must be NAME=VALUE, got {item!r}")
        try:
            out[key] = float(value)
        except ValueError:
            raise ValueError(f"{what} {key}: {value!r} is not a number") from None
    return out


def _bounds(items) -> dict:
    out = {}
    for item in items or ():
        key, sep, value = item.partition("=")
        lo, sep2, hi = value.partition(":")
        if not (sep and sep2):
            raise ValueError(f"--bound must be NAME=LOWER:UPPER, got {item!r}")
        try:
            out[key] = (float(lo), float(hi))
        except ValueError:
            raise ValueError(f"--bound {key}: {value!r} is not LOWER:UPPER") from None
    return out


def _cmd_tune(args) -> int:

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hic_sym.sim.simulate import simulate
    from hic_sym.studies import tuning as tune
    from hic_sym.studies.analysis import TRACKING_METRIC, force_metric_name
    from hic_sym.viz.plots import before_after_figure, gains_caption

    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"cannot create {str(out)!r}: {exc.strerror}") from None
    probe = _writable(out / ".hic-sym-write-test")  # fail before the search, leave nothing behind
    probe.unlink()
    jla = not args.no_jla
    try:
        r = tune.tune(args.scenario, jla, free=args.free, bounds=_bounds(args.bound),
                      weights=_key_values(args.weight, "--weight"), robust=args.robust, t_settle=args.t_settle,
                      max_iter=args.max_iter)
    except tune.TuneError as exc:
        if exc.best:
            exc.to_json(out / "best_iterate.json")  # the gains, their metrics and the advice
        raise ValueError(f"{exc} (written to {out / 'best_iterate.json'})") from None
    r.to_json(out / "gains.json", args.scenario, jla)
    before, after = simulate(args.scenario, jla), simulate(args.scenario, jla, **r.overrides)
    after.to_csv(out / "tuned.csv")
    label = before.scenario.label
    fig = before_after_figure(before, after, f"{label}: paper gains (before) and tuned: {gains_caption(r.overrides)}",
                              r.t_settle)
    fig.savefig(out / "before_after.png", dpi=110)
    plt.close(fig)
    mb, ma = r.metrics_before, r.metrics_after
    print(f"{label}: IPOPT {r.status} in {r.seconds:.1f} s ({len(r.iterations.get('obj', []))} iterations, "
          f"{r.evaluations} evaluations; code built in {r.build_seconds:.1f} s)")
    force = (f"{force_metric_name(r.t_settle)} {mb['force_err_N']:.4g} -> {ma['force_err_N']:.4g} N, "
             if 0.0 in before.scenario.S else "")
    print(f"  cost (a sum of time-averaged squares, from t = {r.t_settle:g} s) {r.cost_before:.4g} -> {r.cost_after:.4g}; "
          f"{TRACKING_METRIC} {mb['tracking_mm']:.4g} -> {ma['tracking_mm']:.4g} mm, {force}"
          f"worst joint excursion {mb['excursion_deg']:.1f} -> {ma['excursion_deg']:.1f} deg")
    if r.robust:
        ho = r.robust.get("held_out", {})
        print(f"  robust over {r.robust['plants']} plants (worst sample {r.robust['worst_index']}, cost "
              f"{r.robust['worst_cost']:.4g}); held-out {ho.get('plants', 0)} plants: 95th percentiles "
              f"{TRACKING_METRIC} {ho.get('p95_tracking_mm', float('nan')):.4g} mm, "
              f"force {ho.get('p95_force_err_N', float('nan')):.4g} N")
    print(f"  {gains_caption(r.overrides)}")
    print(f"wrote {out / 'gains.json'}, {out / 'before_after.png'} and {out / 'tuned.csv'}")
    for w in r.warnings:  # also in gains.json
        print(f"hic-sym: warning: {w['message']}", file=sys.stderr)
    return 0


def gain_overrides(items) -> dict:
    """``NAME=V`` or ``NAME=V1,V2,...`` items as simulate's gain overrides; one value for a vector
    gain is repeated over its entries. ValueError names an unknown gain or a bad value."""
    from hic_sym.control.gains import ControllerGains
    from hic_sym.control.law import GAIN_NAMES

    paper = ControllerGains.paper(3)
    out = {}
    for item in items or ():
        key, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"--gain must be NAME=VALUE, got {item!r}")
        if key not in GAIN_NAMES:
            raise ValueError(f"--gain: unknown gain {key!r} (one of {', '.join(GAIN_NAMES)})")
        try:
            vals = tuple(float(v) for v in value.split(","))
        except ValueError:
            raise ValueError(f"--gain {key}: {value!r} is not a number or a comma-separated list") from None
        default = getattr(paper, key)
        if isinstance(default, tuple):
            out[key] = vals * len(default) if len(vals) == 1 else vals
        elif len(vals) == 1:
            out[key] = vals[0]
        else:
            raise ValueError(f"--gain {key} is a scalar, got {value!r}")
    return out


def _cmd_animate(args) -> int:
    import time

    import matplotlib

    matplotlib.use("Agg")

    from hic_sym.sim.simulate import simulate
    from hic_sym.viz import animation
    from hic_sym.viz.plots import gains_caption

    t0 = time.perf_counter()
    path = animation.check_output(args.out)  # before any work
    gains = gain_overrides(args.gain)
    r = simulate(args.scenario, jla=not args.no_jla, T=args.T, on_divergence="keep", **gains)
    jla = "JLA off" if args.no_jla else "JLA on"
    caption = f"gains: {gains_caption(gains)}" if gains else "the paper's gains"
    study = {"ic": "IC: position in x and y", "hic": "HIC: position in x, force in y"}[args.scenario]
    anim = animation.animate(r, fps=args.fps, speed=args.speed, title=f"{study}, {jla}", caption=caption)
    animation.save(anim, path)
    for c in anim.wall_crossings:
        print(f"hic-sym: warning: link {c.link} crosses the wall (drawn red) from t = {c.first_t:.3f} s for "
              f"{c.duration:.3f} s, {c.depth:.3g} m below its surface", file=sys.stderr)
    print(f"{r.scenario.label}: {len(anim.frame_indices)} frames at {args.fps:g} fps ({args.speed:g}x real time)"
          f"{'; diverged: ' + r.diverged if r.diverged else ''} -> {path} in {time.perf_counter() - t0:.1f} s")
    return 0


def _cmd_sweep(args) -> int:
    import time

    from hic_sym.studies import sweep

    spec = sweep.load_spec(args.spec)  # every field checked before anything starts
    if args.scheduler and args.local_cluster:
        raise ValueError("give --scheduler or --local-cluster, not both")
    cluster = client = None
    try:
        if args.local_cluster:
            cluster, client = sweep.local_cluster(args.local_cluster)
            print(f"local Dask cluster of {args.local_cluster} workers; dashboard: {client.dashboard_link}")
        elif args.scheduler:
            client = sweep.connect(args.scheduler)
            print(f"Dask scheduler {args.scheduler}; dashboard: {client.dashboard_link}")
        t0 = time.perf_counter()
        if args.sobol:
            res = sweep.sensitivity(spec, args.out, n=args.sobol, executor=client, progress=not args.no_progress)
            seconds = time.perf_counter() - t0
            print(f"Sobol' indices over {res.runs} runs ({seconds:.1f} s); S1 and ST with 95 % half-widths:")
            for m in res.metrics:
                print(f"  {m}" + (f" ({res.replaced[m]} non-finite values replaced)" if res.replaced[m] else ""))
                for name in res.inputs:
                    print(f"    {name:12s} S1 {res.S1[m][name]:6.3f} +- {res.S1_conf[m][name]:.3f}   "
                          f"ST {res.ST[m][name]:6.3f} +- {res.ST_conf[m][name]:.3f}")
            return 0
        done = sweep.sweep(spec, args.out, executor=client, progress=not args.no_progress)
        seconds = time.perf_counter() - t0
        rate = done["written"] and (done["runs"] * done["written"] / done["chunks"]) / seconds
        print(f"{done['runs']} runs in {done['chunks']} chunks: {done['written']} written, {done['skipped']} already on "
              f"disk; {seconds:.1f} s ({rate:.0f} runs/s) -> {done['out']}")
        return 0
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()


def _cmd_bench(args) -> int:
    from hic_sym import bench

    bench.run(Path(args.out), peers=not args.no_peers, quick=args.quick, only=args.only)
    print(f"wrote {Path(args.out) / 'bench.md'} and {Path(args.out) / 'bench.png'}")
    return 0


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="hic-sym", description=__doc__)
    sub = p.add_subparsers(dest="cmd", required=True, parser_class=_Parser)
    b = sub.add_parser("build", help="generate and compile the C code into generated/")
    b.add_argument("--force", action="store_true", help="regenerate and recompile even if current")
    b.set_defaults(fn=_cmd_build)
    s = sub.add_parser("simulate", help="run one scenario and write its time series as CSV")
    s.add_argument("--scenario", required=True, choices=("ic", "hic"))
    s.add_argument("--no-jla", action="store_true", help="no additional (JLA) task")
    s.add_argument("--interpreted", action="store_true", help="use the interpreted Functions")
    s.add_argument("--h", type=float, default=1e-3, help="step (s)")
    s.add_argument("--T", type=float, default=4.0, help="horizon (s)")
    s.add_argument("--out", required=True, help="CSV file")
    s.add_argument("--plot", help="PNG file")
    s.set_defaults(fn=_cmd_simulate)
    r = sub.add_parser("reproduce", help="the paper's four scenarios: CSV and PNG each")
    r.add_argument("--out", required=True, help="output folder")
    r.set_defaults(fn=_cmd_reproduce)
    t = sub.add_parser("tune", help="tune gains by IPOPT on the compiled closed loop; JSON, figure and CSV")
    t.add_argument("--scenario", required=True, choices=("ic", "hic"))
    t.add_argument("--no-jla", action="store_true", help="no additional (JLA) task")
    t.add_argument("--free", default="W_v,B_d,K_d,M_d", help="comma-separated gains to tune (default W_v,B_d,K_d,M_d)")
    t.add_argument("--robust", type=int, help="average the cost over N plants with +-20 %% masses and inertias")
    t.add_argument("--weight", action="append", metavar="TERM=W", help="cost weight (position, force, effort, limits)")
    t.add_argument("--bound", action="append", metavar="GAIN=LO:HI", help="bounds of a free gain")
    t.add_argument("--t-settle", type=float, default=0.5, help="the cost starts here (s)")
    t.add_argument("--max-iter", type=int, default=100, help="IPOPT iterations")
    t.add_argument("--out", required=True, help="folder for gains.json, before_after.png, tuned.csv")
    t.set_defaults(fn=_cmd_tune)
    a = sub.add_parser("animate", help="the arm moving: links, wall, paths, contact force; GIF or MP4")
    a.add_argument("--scenario", required=True, choices=("ic", "hic"))
    a.add_argument("--no-jla", action="store_true", help="no additional (JLA) task")
    a.add_argument("--gain", action="append", metavar="NAME=V[,V...]", help="a gain override, e.g. W_v=0.1")
    a.add_argument("--T", type=float, default=4.0, help="horizon (s)")
    a.add_argument("--fps", type=float, default=25.0, help="frames a second")
    a.add_argument("--speed", type=float, default=1.0, help="seconds of the run a second (1 = real time)")
    a.add_argument("--out", required=True, help="arm.gif (Pillow) or arm.mp4 (needs ffmpeg)")
    a.set_defaults(fn=_cmd_animate)
    sw = sub.add_parser("sweep", help="a sweep or Monte Carlo from a TOML spec into a Parquet dataset (resumes)")
    sw.add_argument("spec", help="the spec, a TOML file (see hic_sym.studies.sweep)")
    sw.add_argument("--out", required=True, help="the Parquet dataset (a directory), e.g. results.parquet")
    sw.add_argument("--scheduler", help="a Dask scheduler's address (tcp://host:8786)")
    sw.add_argument("--local-cluster", type=int, metavar="N", help="start a local Dask cluster of N worker processes")
    sw.add_argument("--sobol", type=int, metavar="N", help="Sobol' indices (SALib) from N (D + 2) runs, N a power of 2")
    sw.add_argument("--no-progress", action="store_true", help="no progress bar")
    sw.set_defaults(fn=_cmd_sweep)
    be = sub.add_parser("bench", help="time every benchmark case side by side; table, Markdown and bar chart")
    be.add_argument("--out", default="out", help="folder for bench.md and bench.png")
    be.add_argument("--no-peers", action="store_true", help="skip Pinocchio and MuJoCo")
    be.add_argument("--quick", action="store_true", help="fewer repeats")
    be.add_argument("--only", help="only the cases whose name contains this text (and the reference case)")
    be.set_defaults(fn=_cmd_bench)
    return p


def main(argv: list[str] | None = None) -> int:
    from hic_sym.codegen.build import BuildError, HicSymWarning
    from hic_sym.sim.runs import SimulationError

    args = _parser().parse_args(argv)
    with warnings.catch_warnings():
        warnings.simplefilter("always", HicSymWarning)
        warnings.formatwarning = lambda msg, cat, *a, **k: f"hic-sym: {cat.__name__}: {msg}\n"
        try:
            return args.fn(args)
        except (ValueError, OSError, BuildError, SimulationError, ImportError) as exc:
            print(f"hic-sym: error: {exc}".splitlines()[0], file=sys.stderr)
            return 2


if __name__ == "__main__":
    raise SystemExit(main())
