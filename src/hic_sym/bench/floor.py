"""What the generated C costs without Python: the C floor of ``simulate`` (the generated horizon
linked into a C program) and the worst case of one ``hic_tick`` on the host.

A wrong result fails: the floor's final state is checked against simulate's (ValueError), a tick
whose torque or state is not finite is a ``BuildError``, and so is a program that does not compile
or run. Only a missing C compiler makes a table say "skipped", with the reason.
"""

from __future__ import annotations

import contextlib
import shutil
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from hic_sym.bench.timing import format_seconds, verdict
from hic_sym.codegen import build as codegen
from hic_sym.codegen import target
from hic_sym.sim.library import c_function
from hic_sym.sim.runs import prepare
from hic_sym.sim.simulate import simulate

__all__ = ["missing_compiler", "floor_program", "c_floor", "c_floor_table", "tick_timing_table"]


def missing_compiler() -> str | None:
    """Why no C program can be built here (the compiler ``$CC``, default cc, not found), or None."""
    cc = codegen.compiler()
    return None if shutil.which(cc) else f"no C compiler: {cc!r} was not found (set $CC)"


@contextlib.contextmanager
def floor_program(repeats: int, flags: list[str] | None = None, metrics: bool = False):
    """The C floor program (``firmware/horizon_floor.c`` linked with the generated ``hic_horizon``,
    the inputs simulate passes in a file; with ``metrics`` the metric horizon ``hic_run_metrics`` of
    ``simulate(..., metrics=True)`` instead), built once: yields ``run() -> (median, min, check)``
    of ``repeats`` calls (s, s, the final state's sum) and the flags. A program that does not build
    or run is a ``BuildError``."""
    from hic_sym.sim.batch import metric_inputs, metrics_c_function, metrics_library
    from hic_sym.sim.metrics import T_SETTLE

    if metrics:
        p = prepare("hic", True, {"logs": ()})
        cf, args = metrics_c_function(p.config, 1, False, single=True).copy(), metric_inputs(p,
                T_SETTLE)
        gen = Path(metrics_library(p.config, 1, False)).parent.parent
        source, fn = gen / "hic_metrics.c", ["-DHIC_FLOOR_FN=hic_run_metrics",
                                             '-DHIC_FLOOR_HEADER="hic_metrics.h"']
    else:
        p = prepare("hic", True, {})
        cf, args, gen = c_function("hic_horizon", p.config), p.args, codegen.config_dir(p.config)
        source, fn = gen / "hic_closed_loop.c", []
    cf.set(**args)
    flags = [*codegen.user_cflags(), "-std=c99",
             "-ffp-contract=off"] if flags is None else list(flags)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        with open(tmp / "inputs.bin", "wb") as f:
            for name in cf.names_in:
                f.write(np.ascontiguousarray(cf.inputs[name], dtype=np.float64).tobytes())
        exe = tmp / "floor"

        def run() -> tuple[float, float, float]:
            if not exe.exists():
                cmd = [codegen.compiler(), *flags, f"-DHIC_FLOOR_REPEATS={int(repeats)}", *fn,
                       f"-I{gen}",
                       str(target.FIRMWARE / "horizon_floor.c"), str(source), "-o", str(exe), "-lm"]
                build = subprocess.run(cmd, capture_output=True, text=True)
                if build.returncode != 0:
                    raise codegen.BuildError(f"{' '.join(cmd)} failed:\n{build.stderr.strip()}")
            out = subprocess.run([str(exe), str(tmp / "inputs.bin")], capture_output=True,
                                 text=True, timeout=600)
            if out.returncode != 0 or not out.stdout.strip().endswith("OK"):
                raise codegen.BuildError(f"the C floor program failed: {out.stdout}{out.stderr}")
            got = {line.split()[0]: line.split()[1] for line in out.stdout.splitlines()
                   if " " in line}
            return int(got["median"]) * 1e-9, int(got["min"]) * 1e-9, float(got["check"])

        yield run, flags


def c_floor(repeats: int = 50, flags: list[str] | None = None, rounds: int = 1) -> dict:
    """The C floor of ``simulate("hic", jla=True)``: ``firmware/horizon_floor.c`` calls the
    generated ``hic_horizon`` linked into the program (no shared library, no Python) on the inputs
    simulate passes, ``repeats`` times a round; in each round too the metric horizon of
    ``simulate(..., metrics=True)`` called from C the same way (``floor_program(metrics=True)``:
    what Python adds to it is the rest of that run's time), then ``simulate("hic", jla=True)`` and
    ``simulate("hic", jla=True, metrics=True)`` (the metrics reduced in the generated loop, no
    logs), each ``repeats`` times, so that all see the same state of a shared machine. Returns the
    medians over all rounds (s; the floor's min too), each round's ratio of the metrics run to the
    floor, the flags, and the final states' sums checked against simulate's (ValueError if they
    differ beyond rounding)."""
    ref = simulate("hic", jla=True)
    simulate("hic", jla=True, metrics=True)  # built (once) before it is timed
    times: dict[str, list] = {"floor": [], "metric_floor": [], "simulate": [], "metrics": [],
                              "ratio": []}
    checks = []
    with floor_program(repeats, flags) as (run, flags), floor_program(repeats, flags,
            metrics=True) as (run_m, _):
        for _ in range(int(rounds)):
            round_ = {}
            for key, program in (("floor", run), ("metric_floor", run_m)):
                median, low, check = program()
                times[key].append(median)
                times.setdefault(f"{key}_min", []).append(low)
                checks.append(check)
                round_[key] = median
            # each its own repeated calls
            for key, kw in (("simulate", {}), ("metrics", {"metrics": True})):
                own = []
                for _ in range(int(repeats)):
                    t0 = time.perf_counter()
                    simulate("hic", jla=True, **kw)
                    own.append(time.perf_counter() - t0)
                times[key].extend(own)
                round_[key] = statistics.median(own)
            times["ratio"].append(round_["metrics"] / round_["floor"])
    expected = float(ref.q[-1].sum() + ref.dq[-1].sum())
    # the same generated step on the same inputs, compiled twice: equal but for rounding of an O(1)
    # sum
    worst = max(abs(c - expected) for c in checks)
    if worst > 1e-9 * max(1.0, abs(expected)):
        raise ValueError(
            f"a C floor program's final state (the sum of q and dq) is not simulate's "
            f"({expected!r}): they differ by up to {worst:.3g} ({checks!r})")
    out = {k: statistics.median(v) for k, v in times.items() if not k.endswith("_min")}
    return {**out, "min": min(times["floor_min"]), "metric_floor_min": min(
        times["metric_floor_min"]),
            "ratios": times["ratio"], "floor_rounds": times["floor"], "flags": flags,
            "deviation": worst, "rounds": int(rounds)}


def c_floor_table(quick: bool = False) -> list[str]:
    """simulate's time, with its logs and with its metrics alone, against the C floor (``c_floor``),
    interleaved in rounds in the same run; Markdown lines. Skipped (with the reason) only if there
    is no C compiler."""
    why = missing_compiler()
    if why:
        return [f"C floor: skipped: {why}"]
    f = c_floor(30 if quick else 50, rounds=3 if quick else 10)
    floor = f["floor"]
    ratios = ", ".join(f"{r:.3f}" for r in f["ratios"])
    return [
        "The C floor: the generated hic_horizon linked into a C program (no "
        "shared library, no Python), "
        f"the same inputs as simulate, {' '.join(f['flags'])}; its final state "
        f"checked against simulate's "
        f"(deviation {f['deviation']:.1e}); {f['rounds']} rounds, each the floor program, the "
        f"metric horizon "
        "of `simulate(..., metrics=True)` called from C the same way, then as many "
        "`simulate(\"hic\", jla=True)` and `simulate(\"hic\", jla=True, "
        "metrics=True)` calls (the metrics "
        "reduced in the generated loop, no logs; bar: at most 1.05x the floor); "
        "medians over all rounds:", "",
            "| case | median | min | / floor | / metric horizon from C |",
            "| --- | ---: | ---: | ---: | ---: |",
            f"| hic_jla 4 s: C floor (hic_horizon from C) | {format_seconds(floor)} | "
            f"{format_seconds(f['min'])} | | |",
            f"| hic_jla 4 s: the metric horizon from C (hic_run_metrics) | "
            f"{format_seconds(f['metric_floor'])} | "
            f"{format_seconds(f['metric_floor_min'])} | {f['metric_floor'] / floor:.3f} | |",
            f"| hic_jla 4 s: simulate(\"hic\", jla=True), between the floor's rounds | "
            f"{format_seconds(f['simulate'])} | | {f['simulate'] / floor:.3f} | |",
            f"| hic_jla 4 s: simulate(\"hic\", jla=True, metrics=True), the same rounds | "
            f"{format_seconds(f['metrics'])} | | {f['metrics'] / floor:.3f} | "
            f"{f['metrics'] / f['metric_floor']:.3f} |",
            "",
            f"simulate(metrics=True) / floor, round by round: {ratios} (median "
            f"{statistics.median(f['ratios']):.3f}); "
            f"the floor's rounds' medians {format_seconds(min(f['floor_rounds']))} to "
            f"{format_seconds(max(f['floor_rounds']))}.",
            "", "Bar, decided on the unrounded medians: "
            + verdict(f["metrics"] / floor, 1.05, at_most=True, floor_samples=f["floor_rounds"])
            + "."]


def tick_timing_table(quick: bool = False) -> list[str]:
    """The host's worst case for one hic_tick, both builds (``target.host_tick_timing``): 10^6 ticks
    (10^5 with ``quick``), half recorded, half random with NaN and Inf; Markdown lines. Skipped
    (with the reason) only if there is no C compiler; a non-finite torque raises ``BuildError``."""
    ticks = 100_000 if quick else 1_000_000
    lines = [
        f"hic_tick on the host, {ticks} ticks each timed alone (clock_gettime, "
        f"its own cost included), "
        "half replaying the recorded run, half random with NaN or Inf in one input entry in eight; "
        "built without -fPIC. The max includes the OS preempting the process (a shared VM, "
        "not a real-time kernel):", "",
             "| build | inputs | median | p99.9 | max | flags |",
             "| --- | --- | ---: | ---: | ---: | --- |"]
    why = missing_compiler()
    if why:
        return lines + [f"| {build} | skipped: {why} | | | | |" for build in ("double", "float32")]
    with tempfile.TemporaryDirectory() as tmp:
        for double in (True, False):
            t = target.host_tick_timing(Path(tmp), double=double, ticks=ticks)
            for what in ("recorded", "random", "all"):
                med, p999, mx = getattr(t, what)
                lines.append(
                    f"| {t.build} | {what} | {med} ns | {p999} ns | {mx} ns | "
                    f"{' '.join(t.flags[:1])} |")
            lines.append(
                f"| {t.build} | clock alone | {t.clock[0]} ns | {t.clock[1]} "
                f"ns | {t.clock[2]} ns | |")
    return lines
