"""The ``hic-sym`` command line: build, simulate, reproduce."""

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

    from . import codegen

    t0 = time.perf_counter()
    out = codegen.build(force=args.force)
    manifest = json.loads((out / "manifest.json").read_text())
    for unit, info in manifest["units"].items():
        print(f"{unit}: {info['lines']} lines, functions {', '.join(info['functions'])}")
    print(f"built {out} in {time.perf_counter() - t0:.1f} s (hash {manifest['source_hash'][:12]})")
    return 0


def _save_figure(r, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .plots import figure

    fig = figure(r)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _cmd_simulate(args) -> int:
    from .api import simulate

    out = _writable(Path(args.out))
    plot = _writable(Path(args.plot)) if args.plot else None
    r = simulate(args.scenario, jla=not args.no_jla,
                 backend="interpreted" if args.interpreted else "compiled", h=args.h, T=args.T)
    r.to_csv(out)
    if plot:
        _save_figure(r, plot)
    print(f"{r.scenario.label} ({r.backend}): {len(r.t)} rows -> {out}")
    return 0


def _cmd_reproduce(args) -> int:
    import numpy as np

    from .analysis import TRACKING_METRIC, force_stats, tracking_stats
    from .api import simulate
    from .scenarios import PAPER_SCENARIOS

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
        e = tracking_stats(r)["e_max"] * 1e3
        qr = " ".join(f"q{i + 1}[{np.degrees(r.q[:, i].min()):.1f},{np.degrees(r.q[:, i].max()):.1f}]"
                      for i in range(r.q.shape[1]))
        force = ""
        if 0.0 in sc.S:
            force = f"; max |F_e,y - F_d,y| after 0.5 s {force_stats(r, 0.5)['F_err_max']:.1f} N"
        print(f"{sc.label}: {TRACKING_METRIC} {e:.1f} mm{force}; joint ranges (deg) {qr}")
    print(f"wrote {len(PAPER_SCENARIOS)} CSV and PNG pairs to {out}")
    return 0


def _cmd_bench(args) -> int:
    from . import bench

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
    be = sub.add_parser("bench", help="time every benchmark case side by side; table, Markdown and bar chart")
    be.add_argument("--out", default="out", help="folder for bench.md and bench.png")
    be.add_argument("--no-peers", action="store_true", help="skip Pinocchio and MuJoCo")
    be.add_argument("--quick", action="store_true", help="fewer repeats")
    be.add_argument("--only", help="only the cases whose name contains this text (and the reference case)")
    be.set_defaults(fn=_cmd_bench)
    return p


def main(argv: list[str] | None = None) -> int:
    from .api import SimulationError
    from .codegen import BuildError, HicSymWarning

    args = _parser().parse_args(argv)
    with warnings.catch_warnings():
        warnings.simplefilter("always", HicSymWarning)
        warnings.formatwarning = lambda msg, cat, *a, **k: f"hic-sym: {cat.__name__}: {msg}\n"
        try:
            return args.fn(args)
        except (ValueError, OSError, BuildError, SimulationError) as exc:
            print(f"hic-sym: error: {exc}".splitlines()[0], file=sys.stderr)
            return 2


if __name__ == "__main__":
    raise SystemExit(main())
