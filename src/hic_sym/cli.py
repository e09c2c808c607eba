"""The ``hic-sym`` command line: build, simulate, reproduce, tune, animate, sweep, stability,
export, identify, bench, pil, verify-target.

Each command is a function of ``hic_sym.commands_run`` or ``hic_sym.commands_device``; this module
is the parser (the table of commands and their options) and ``main``. The options they share (the
arm, its gains, the run) are in ``hic_sym.options``, the staging of outputs (written to temporary
names, renamed when the command succeeds) in ``hic_sym.staging``."""

from __future__ import annotations

import argparse
import sys
import warnings

from hic_sym.commands_device import (
    cmd_bench,
    cmd_export,
    cmd_identify,
    cmd_pil,
    cmd_stability,
    cmd_verify_target,
)
from hic_sym.commands_run import (
    cmd_animate,
    cmd_build,
    cmd_reproduce,
    cmd_simulate,
    cmd_sweep,
    cmd_tune,
)
from hic_sym.options import arm_options, range_options, run_options, scenario_options

__all__ = ["main", "parser", "command_parser", "options_table"]


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs):
        # no abbreviations: export has no --scenario, which argparse would read as --scenario-file
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)

    def error(self, message: str):  # one line, no usage dump
        # e.g. --walls -1:1e3: argparse reads -1:1e3 as an option
        if "expected one argument" in message:
            message += " (a value that starts with '-' is given with '=', e.g. --walls=-1:1e3)"
        self.exit(2, f"{self.prog}: error: {message}\n")


def _export_command(sub, parents) -> None:
    """The ``export`` subcommand's parser (``export c`` or ``export fmu``)."""
    ex = sub.add_parser("export", parents=parents,
                        help="the controller and the tick for an arm as C sources, or the tick (or "
                             "the arm's plant) as an FMU")
    ex.add_argument("what", choices=("c", "fmu"),
                    help="what to export: c (sources, headers, manifest, README.md) or fmu (an "
                         "FMI 2.0 co-simulation FMU of the tick, or with --plant of the arm's "
                         "plant; docs/fmu.md)")
    ex.add_argument("--out", required=True,
                    help="the folder to write into (c) or the .fmu file (fmu)")
    ex.add_argument("--float32", action="store_true",
                    help="fmu: the tick in single precision (hic_tick_f32)")
    ex.add_argument("--plant", action="store_true",
                    help="fmu: the arm's plant (its dynamics, friction and the scenario's wall; "
                         "inputs tau, outputs q, dq, F_e, x) instead of the tick, to close the "
                         "loop with the tick's FMU (docs/fmu.md)")
    ex.add_argument("--scenario-file", metavar="FILE",
                    help="the scenario whose S, jla and step h the defaults carry, and the gains "
                         "are checked on (default: the gains file's); with --plant, its wall, "
                         "step h and start state")
    ex.add_argument("--tick-param", action="append", metavar="NAME=V",
                    help="a tick parameter's default (f_c, dtau_max, k_stale, v_max, v_ref_max, "
                         "q_tol, t_soft, F_axes_only, K_I, F_i_max, K_O, r_max, r_rel; dt is the "
                         "scenario's step h); repeatable")
    ex.add_argument("--allow-unstable", action="store_true",
                    help="with --gains: export gains that are not stable "
                         "over their range (says so)")
    ex.set_defaults(fn=cmd_export)


def _stability_command(sub, parents) -> None:
    st = sub.add_parser("stability", parents=parents,
                        help="the device loop's stability over an environment range: CSV, map, "
                             "verdict (exit 1: not stable)")
    st.add_argument("--n-walls", type=int, default=5,
                    help="wall stiffnesses on the grid (log-spaced, the range's "
                         "ends included, so at least 2; default 5)")
    st.add_argument("--n-delays", type=int, default=4,
                    help="delays on the grid (evenly spaced, the ends included, so at least 2; "
                         "default 4)")
    st.add_argument("--n-path", type=int, default=4,
                    help="frozen operating points along the reference (default 4)")
    st.add_argument("--out", required=True, help="folder for stability.csv and stability.png")
    st.set_defaults(fn=cmd_stability)


def _target_commands(sub, arm, quiet) -> None:
    """The commands of the controller on its target (``hic_sym.target``): pil, verify-target."""
    pl = sub.add_parser("pil", parents=[run_options(device=True), arm, quiet],
                        help="processor in the loop: the tick on the emulated Cortex-M4F, the "
                             "plant on the host; CSV, figure")
    pl.add_argument("--T", type=float, help="horizon (s; default 4, or the scenario file's)")
    pl.add_argument("--double", action="store_true",
                    help="the double build on the target (software floating point)")
    pl.add_argument("--no-faults", action="store_true",
                    help="no injected faults (default: a NaN sample, a stalled counter and resets, "
                         "placed in the run)")
    pl.add_argument("--out", required=True,
                    help="folder for pil.csv and pil.png, or run.mcap: the target's run as a ROS 2 "
                         "bag (joint states, wrench, reference, hand, fault bits)")
    pl.set_defaults(fn=cmd_pil)
    vt = sub.add_parser("verify-target", parents=[scenario_options(), arm, quiet],
                        help="the target's verification report: PIL, instructions, sizes, symbols, "
                             "warnings, coverage")
    vt.add_argument("--T", type=float, help="horizon (s; default 4, or the scenario file's)")
    vt.add_argument("--out", required=True,
                    help="folder for report.md, pil.png and the PIL runs' CSVs")
    vt.set_defaults(fn=cmd_verify_target)


def _run_commands(sub, run, arm, ranges, quiet) -> None:
    """The commands that run the model: build, simulate, reproduce, tune, animate."""
    b = sub.add_parser("build", parents=[quiet],
                       help="generate and compile the C code into generated/")
    b.add_argument("--force", action="store_true", help="regenerate and recompile even if current")
    b.set_defaults(fn=cmd_build)
    s = sub.add_parser("simulate", parents=[run, arm, quiet],
                       help="run one scenario and write its time series as CSV")
    s.add_argument("--interpreted", action="store_true", help="use the interpreted Functions")
    s.add_argument("--h", type=float, help="step (s; default 1e-3, or the scenario file's)")
    s.add_argument("--T", type=float, help="horizon (s; default 4, or the scenario file's)")
    s.add_argument("--out", required=True,
                   help="CSV file, or a ROS 2 bag if it ends in .mcap (sensor_msgs/JointState "
                        "on /joint_states: q, dq, tau as effort; the hand's force on /wrench)")
    s.add_argument("--plot", help="PNG file")
    s.set_defaults(fn=cmd_simulate)
    r = sub.add_parser("reproduce", parents=[quiet],
                       help="the paper's four scenarios: CSV and PNG each")
    r.add_argument("--out", required=True, help="output folder")
    r.set_defaults(fn=cmd_reproduce)
    _tune_command(sub, [run, arm, ranges, quiet])
    a = sub.add_parser("animate", parents=[run, arm, quiet],
                       help="the arm moving: links, wall, paths, contact force; GIF or MP4")
    a.add_argument("--T", type=float, help="horizon (s; default 4, or the scenario file's)")
    a.add_argument("--fps", type=float, default=25.0, help="frames a second")
    a.add_argument("--speed", type=float, default=1.0,
                   help="seconds of the run a second (1 = real time)")
    a.add_argument("--out", required=True, help="arm.gif (Pillow) or arm.mp4 (needs ffmpeg)")
    a.set_defaults(fn=cmd_animate)


def _tune_command(sub, parents) -> None:
    t = sub.add_parser("tune", parents=parents,
                       help="tune gains by IPOPT on the compiled closed loop; JSON, figure and CSV")
    t.add_argument("--free", default="W_v,B_d,K_d,M_d",
                   help="comma-separated gains to tune (default W_v,B_d,K_d,M_d)")
    t.add_argument("--robust", type=int, metavar="N",
                   help="average the cost over N plants with +-20 %% masses and inertias")
    t.add_argument("--weight", action="append", metavar="TERM=W",
                   help="cost weight (position, force, effort, limits)")
    t.add_argument("--bound", action="append", metavar="GAIN=LO:HI", help="bounds of a free gain")
    t.add_argument("--t-settle", type=float, default=0.5,
                   help="the cost starts here (s; below the horizon T)")
    t.add_argument("--max-iter", type=int, default=100, help="IPOPT iterations")
    t.add_argument("--nominal", action="store_true",
                   help="tune on the nominal model alone (no range, no "
                        "certificate: not gains for a device)")
    t.add_argument("--out", required=True,
                   help="folder for gains.json, before_after.png, tuned.csv")
    t.set_defaults(fn=cmd_tune)


def _sweep_command(sub, parents) -> None:
    sw = sub.add_parser("sweep", parents=parents,
                        help="a sweep or Monte Carlo from a TOML spec into a "
                             "Parquet dataset (resumes)")
    sw.add_argument("spec",
                    help="the spec, a TOML file (docs/sweeps.md; scenario_file = "
                         "... names a scenario file)")
    sw.add_argument("--out", required=True,
                    help="the Parquet dataset (a directory), e.g. results.parquet")
    sw.add_argument("--scheduler", help="a Dask scheduler's address (tcp://host:8786)")
    sw.add_argument("--local-cluster", type=int, metavar="N",
                    help="start a local Dask cluster of N worker processes")
    sw.add_argument("--sobol", type=int, metavar="N",
                    help="Sobol' indices (SALib) from N (D + 2) runs, N a power of 2")
    sw.add_argument("--no-progress", action="store_true", help="no progress bar")
    sw.set_defaults(fn=cmd_sweep)


def _identify_command(sub, parents) -> None:
    idf = sub.add_parser("identify", parents=parents,
                         help="the arm's base inertial parameters and friction "
                              "from a log; URDF and report")
    idf.add_argument("log",
                     help="the log at a fixed rate: a CSV with columns t,q1..qn,tau1..taun (rad, N "
                          "m; dq1..dqn and Fx,Fy read too: simulate's CSV is one), or a ROS 2 bag "
                          "(a folder with metadata.yaml, a .mcap or .db3 file) of "
                          "sensor_msgs/JointState, joints matched by the URDF's names")
    idf.add_argument("--validate", action="append", metavar="LOG",
                     help="another log to check the torques on; repeatable")
    idf.add_argument("--joint-states", "--topic", dest="topic", metavar="TOPIC",
                     help="a bag's JointState topic (default: its only one)")
    idf.add_argument("--wrench", metavar="TOPIC",
                     help="a bag's WrenchStamped topic of the hand's force in the arm's plane "
                          "(default: its only one, if any; none: not read)")
    idf.add_argument("--cutoff", type=float, default=10.0,
                     help="the low-pass filter's cutoff (Hz; default 10)")
    idf.add_argument("--no-friction", action="store_true", help="no joint friction in the model")
    idf.add_argument("--out", required=True,
                     help="folder for identified.urdf, report.md, torques.png")
    idf.set_defaults(fn=cmd_identify)


def _bench_command(sub, parents) -> None:
    be = sub.add_parser("bench", parents=parents,
                        help="time every benchmark case side by side; "
                             "table, Markdown and bar chart")
    be.add_argument("--out", default="out", help="folder for bench.md and bench.png")
    be.add_argument("--no-peers", action="store_true", help="skip Pinocchio and MuJoCo")
    be.add_argument("--quick", action="store_true", help="fewer repeats")
    be.add_argument("--only",
                    help="only the cases whose name contains this text (and the reference case)")
    be.add_argument("--no-tables", action="store_true",
                    help="the cases' table only (no C floor, tick timing, sweep, "
                         "Monte Carlo or robust tables)")
    be.set_defaults(fn=cmd_bench)


def parser() -> argparse.ArgumentParser:
    """The command line's argparse parser (every command, every option with its help)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        __version__ = version("hic_sym")
    except PackageNotFoundError:  # a source tree on PYTHONPATH, not installed
        __version__ = "unknown (not installed)"
    p = _Parser(prog="hic-sym", description=__doc__.split("\n\n")[0].replace("``", ""))
    p.add_argument("--version", action="version", version=f"hic-sym {__version__}",
                   help="print the version and exit")
    p.add_argument("--quiet", action="store_true",
                   help="no progress bars or notes on stderr (also HIC_SYM_QUIET=1)")
    sub = p.add_subparsers(dest="cmd", parser_class=_Parser, metavar="COMMAND")
    arm, run, ranges = arm_options(), run_options(), range_options()
    quiet = argparse.ArgumentParser(add_help=False)  # --quiet after the command too
    quiet.add_argument("--quiet", action="store_true", default=argparse.SUPPRESS,
                       help="no progress bars or notes on stderr")
    _run_commands(sub, run, arm, ranges, quiet)
    _sweep_command(sub, [arm, quiet])
    _stability_command(sub, [run, arm, ranges, quiet])
    _export_command(sub, [arm, ranges, quiet])
    _identify_command(sub, [arm_options(gains=False), quiet])
    _bench_command(sub, [quiet])
    _target_commands(sub, arm, quiet)
    return p


def command_parser(name: str) -> argparse.ArgumentParser:
    """The parser of one command, ``hic-sym NAME`` (its options and their help, as ``--help`` shows
    them); ValueError for no such command."""
    sub = next(a for a in parser()._actions if isinstance(getattr(a, "choices", None), dict))
    if name not in sub.choices:
        raise ValueError(f"no command {name!r} (one of {', '.join(sub.choices)})")
    return sub.choices[name]


def options_table(name: str) -> str:
    """Every option of ``hic-sym NAME`` but ``--help`` as a Markdown table (option, its help), in
    ``--help``'s order: docs/cli.md carries the target commands' tables as this writes them (a test
    compares them, so the page and the help cannot drift apart)."""
    rows = ["| option | meaning |", "| --- | --- |"]
    for a in command_parser(name)._actions:
        if not a.option_strings or "-h" in a.option_strings:
            continue
        takes = a.nargs != 0
        shown = a.metavar or ("{" + ",".join(a.choices) + "}" if a.choices else a.dest.upper())
        flag = ", ".join(f"{o} {shown}" if takes else o for o in a.option_strings)
        text = (a.help or "") % {"default": a.default, "prog": f"hic-sym {name}"}
        # no raw HTML in MyST
        rows.append(f"| `{flag}` | {text.replace('|', chr(92) + '|').replace('<', '&lt;')} |")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    from hic_sym.errors import BuildError, HicSymWarning
    from hic_sym.progress import quieted
    from hic_sym.sim.results import SimulationError
    from hic_sym.sim.step_size import one_warning

    p = parser()
    args = p.parse_args(argv)
    if args.cmd is None:  # a bare hic-sym: the commands
        p.print_help()
        return 0
    with quieted(args.quiet), warnings.catch_warnings():
        warnings.simplefilter("always", HicSymWarning)
        warnings.formatwarning = lambda msg, cat, *a, **k: f"hic-sym: {cat.__name__}: {msg}\n"
        try:
            # the step-size guard: one warning a command, for the stiffest of its runs
            with one_warning():
                return args.fn(args)
        except (ValueError, OSError, BuildError, SimulationError, ImportError) as exc:
            print(f"hic-sym: error: {exc}".splitlines()[0], file=sys.stderr)
            return 2
        except KeyboardInterrupt:  # the staged outputs are already removed; no traceback
            print("hic-sym: interrupted", file=sys.stderr)
            return 130


if __name__ == "__main__":
    raise SystemExit(main())
