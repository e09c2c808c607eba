"""``hic-sym bench``: check and time every case side by side in one run; one Markdown table
(``bench.md``) with the operation counts, the C floor, the tick's worst case, the sweep
throughput, the example Monte Carlo and the robust tuning's scaling after it, and a bar chart
(``bench.png``)."""

from __future__ import annotations

import os
import platform
from pathlib import Path

from hic_sym.bench.floor import c_floor_table, tick_timing_table
from hic_sym.bench.lanes import lane_rates_table
from hic_sym.bench.ops import op_counts
from hic_sym.bench.suite import Case, cases
from hic_sym.bench.throughput import monte_carlo_table, robust_scaling_table, sweep_throughput_table
from hic_sym.bench.timing import format_seconds, measure
from hic_sym.progress import progress

__all__ = ["BASE_CASE", "USER_BASELINE", "run", "time_cases", "machine", "case_table",
           "write_chart"]

#: The case every ratio is a ratio to.
BASE_CASE = "hic_jla 4 s: compiled full horizon (simulate)"
#: The loop a user would write after reading the README: a speed-up of simulate is judged against
#: it.
USER_BASELINE = "hic_jla 4 s: naive Python RK4, compiled controller + model per stage, ctypes"


def time_cases(all_cases: list[Case], quick: bool = False) -> list[dict]:
    """Check every runnable case (its check raises if the result is wrong), then time each; one row
    a case, the skipped ones with their reason, each timed row with its ratio to ``BASE_CASE``."""
    runnable = [c for c in all_cases if c.skip is None]
    deviation = {case.name: case.check(case.fn())
                 for case in progress(runnable, desc="bench: checking", unit="case")}
    rows = []
    for case in progress(all_cases, desc="bench: timing", unit="case"):
        if case.skip is not None:
            rows.append({"case": case.name, "group": case.group, "skip": case.skip})
            continue
        slow = case.group in ("peer",) or "Python" in case.name or "tuning run" in case.name
        med, lo, hi, n = measure(case.fn, min_time=0.0 if (slow or quick) else 0.5,
                                 min_repeats=3 if slow else 20)
        rows.append({"case": case.name, "group": case.group, "median": med, "min": lo, "max": hi,
                     "n": n,
                     "deviation": deviation[case.name], "reference": case.reference, "skip": None})
    base = next(r["median"] for r in rows if r["case"] == BASE_CASE)
    for r in rows:
        if r["skip"] is None:
            r["ratio"] = r["median"] / base
    return rows


def machine() -> str:
    """The CPU (its model name where /proc/cpuinfo gives it), core count, OS and Python version."""
    tail = f"{platform.system()}, Python {platform.python_version()}"
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        return f"{platform.processor() or platform.machine()}, {tail}"
    return f"{cpu} ({os.cpu_count()} cores), {tail}"


def case_table(rows: list[dict], where: str) -> list[str]:
    """The timed cases as Markdown lines: the machine, what the columns mean, one line a case, and
    simulate's speed-up on the loop a user would write (``USER_BASELINE``) if it was timed."""
    lines = [f"Machine: {where}. Median, min and max of n runs, measured side by side in one run; "
             "ratio = median / median of the compiled full HIC+JLA horizon; "
             "deviation = largest difference "
             "(tau in N m, or the state trajectory) from the reference named, "
             "computed by another path and checked before timing.", "",
             "| case | median | min | max | n | ratio | deviation | against |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | --- |"]
    for r in rows:
        if r["skip"] is not None:
            lines.append(f"| {r['case']} | skipped: {r['skip']} | | | | | | |")
            continue
        lines.append(
            f"| {r['case']} | {format_seconds(r['median'])} | {format_seconds(r['min'])} | "
            f"{format_seconds(r['max'])} | {r['n']} | {r['ratio']:.3g} | {r['deviation']:.1e} | "
            f"{r['reference']} |")
    user = next((r for r in rows if r["case"] == USER_BASELINE and r["skip"] is None), None)
    if user is not None:
        lines += ["",
                  f"Against the loop a user would write (the naive Python RK4 through the ctypes "
                  f"`runtime.CFunction` path), `simulate` is {user['ratio']:.0f}x faster; a "
                  f"speed-up target is "
                  "judged against that loop, not against the slower `casadi.external` ones."]
    return lines


def write_chart(rows: list[dict], where: str, path: Path) -> None:
    """The timed cases' medians as a horizontal bar chart (log scale), saved to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    timed = [r for r in rows if r["skip"] is None]
    fig, ax = plt.subplots(figsize=(10, 0.4 * len(timed) + 1.5), constrained_layout=True)
    ax.barh([r["case"] for r in timed][::-1], [r["median"] for r in timed][::-1], color="tab:blue")
    ax.set_xscale("log")
    ax.set_xlabel("median time per call (s, log scale)")
    ax.set_title(f"hic_sym benchmarks — {where}", fontsize=9)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(out_dir: Path | None = None, peers: bool = True, quick: bool = False,
        only: str | None = None,
        tables: bool = True) -> list[dict]:
    """Check and time every case (or those whose name contains ``only``, and the compiled full
    horizon the ratios refer to), side by side; print one table; write bench.md and bench.png.
    ``tables``: the tables after it too (the C floor, the tick's worst case, the sweep's throughput,
    the Monte Carlo, the robust tuning; a minute with ``quick``). A case whose result is wrong
    raises; only a missing peer or C compiler is shown as skipped."""
    all_cases = cases("hic", True, peers=peers) + [c for c in cases("ic", True, peers=False,
            python_loops=False,
                                                                    tuning=False) if c.group
                                                                    == "horizon"]
    if only is not None:
        all_cases = [c for c in all_cases if only in c.name or c.name == BASE_CASE]
    rows = time_cases(all_cases, quick)
    where = machine()
    lines = case_table(rows, where)
    lines += ["", "| SX instructions after cse | count |", "| --- | ---: |"]
    lines += [f"| {k} | {v} |" for k, v in op_counts().items()]
    if tables:
        lines += ["", *c_floor_table(quick), "", *tick_timing_table(quick), "",
                  *sweep_throughput_table(quick), "", *lane_rates_table(quick), "",
                  *monte_carlo_table(quick), "", *robust_scaling_table(quick)]
    text = "\n".join(lines)
    print(text)
    if out_dir is not None:
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "bench.md").write_text(text + "\n")
        write_chart(rows, where, out_dir / "bench.png")
    return rows
