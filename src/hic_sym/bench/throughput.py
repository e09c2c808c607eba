"""Study throughput against the C floor, measured side by side in one run: the sweep's runs a second
(the 4-s HIC Monte Carlo in this process and on local Dask clusters, each table checked equal to the
serial one: a difference raises; only a missing Dask skips), the 10,000-run Monte Carlo of
``examples/hic_monte_carlo.toml`` on a 2-worker cluster, and the robust tuning's cost and gradient
over N plants as one mapped call on the available threads. The C floor (``floor.floor_program``)
runs between the measurements, so that each is compared with the floor under the same load."""

from __future__ import annotations

import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from hic_sym.bench.floor import floor_program, missing_compiler
from hic_sym.bench.timing import format_seconds, verdict
from hic_sym.studies import sweep

__all__ = ["SWEEP_SPEC", "MONTE_CARLO", "sweep_throughput", "sweep_throughput_table", "monte_carlo",
           "monte_carlo_table", "robust_scaling", "robust_scaling_table"]


#: The sweep timed: the 4-s HIC Monte Carlo over patient mass, wall stiffness, sensor noise and W_v.
SWEEP_SPEC = {"scenario": "hic", "chunk": 100, "seed": 1,
              "vary": {"mass_scale": {"dist": "uniform", "low": 1.0, "high": 1.5},
                       "K_e": {"dist": "loguniform", "low": 1e3, "high": 1e5},
                       "noise_sigma": {"dist": "uniform", "low": 0.0, "high": 1.0},
                       "W_v": {"dist": "loguniform", "low": 0.1, "high": 20.0}}}
#: The example Monte Carlo (10,000 runs in chunks of 250), beside the package in a checkout.
MONTE_CARLO = Path(__file__).resolve().parents[3] / "examples" / "hic_monte_carlo.toml"
_FLOOR_REPEATS = 100


def _load() -> float:
    """The machine's 1-min load average (what else ran on a shared machine), NaN where unknown."""
    try:
        return os.getloadavg()[0]
    except (AttributeError, OSError):
        return float("nan")


class _Floor:
    """The C floor's rate (runs/s a core), sampled between the measurements (None: no compiler)."""

    def __init__(self, stack):
        self.rates: list[float] = []
        self.run = None if missing_compiler() else stack.enter_context(floor_program(_FLOOR_REPEATS))[0]

    def sample(self) -> None:
        if self.run is not None:
            self.rates.append(1.0 / self.run()[0])

    @property
    def rate(self) -> float:
        return statistics.median(self.rates) if self.rates else float("nan")


def _timed_sweep(spec, out: Path, executor=None) -> float:
    t0 = time.perf_counter()
    sweep.sweep(spec, out, executor=executor)
    return time.perf_counter() - t0


def sweep_throughput(runs: int = 2000) -> dict:
    """Runs a second of the 4-s HIC Monte Carlo (patient mass, wall, sensor noise, W_v): in this
    process without Dask, and on local Dask clusters of 1 and 2 worker processes (one thread each),
    each after a warm-up sweep that loads the library on every worker; the tables are checked equal.
    The C floor's rate (``floor``, runs/s a core) is sampled before and after each."""
    import contextlib

    spec = sweep.load_spec({**SWEEP_SPEC, "runs": runs})
    out: dict = {"runs": runs, "load": [_load()]}
    with tempfile.TemporaryDirectory() as tmp, contextlib.ExitStack() as stack:
        tmp = Path(tmp)
        floor = _Floor(stack)
        sweep.sweep(sweep.load_spec({**SWEEP_SPEC, "runs": 200, "seed": 2}), tmp / "warm")  # built, loaded
        floor.sample()
        out["serial"] = runs / _timed_sweep(spec, tmp / "serial")
        floor.sample()
        reference = sweep.read_results(tmp / "serial")
        try:
            import distributed  # noqa: F401
        except ImportError:
            out["skip"] = 'Dask is not installed (pip install -e ".[dask]")'
        else:
            for n in (1, 2):
                cluster, client = sweep.local_cluster(n)
                try:
                    warm = sweep.load_spec({**SWEEP_SPEC, "runs": 200 * n, "seed": 2})
                    sweep.sweep(warm, tmp / f"warm{n}", executor=client)
                    out[n] = runs / _timed_sweep(spec, tmp / f"dask{n}", client)
                    got = sweep.read_results(tmp / f"dask{n}")
                    for k in reference:
                        if not np.array_equal(reference[k], got[k]):
                            raise AssertionError(f"the {n}-worker sweep differs from the serial one in {k}")
                finally:
                    client.close()
                    cluster.close()
                floor.sample()
                shutil.rmtree(tmp / f"dask{n}", ignore_errors=True)
        out["floor"] = floor.rate
    out["load"].append(_load())
    return out


def sweep_throughput_table(quick: bool = False) -> list[str]:
    """``sweep_throughput`` (600 runs with ``quick``, else 2000) as Markdown lines."""
    t = sweep_throughput(600 if quick else 2000)
    floor = t["floor"]

    def share(rate):
        return f"{100 * rate / floor:.1f} %" if np.isfinite(floor) else "no compiler"  # the bar is 85 %: not rounded to it

    lines = [f"Sweep throughput, the 4-s HIC Monte Carlo (bench.SWEEP_SPEC), {t['runs']} runs, chunks of 100 (one "
             "mapped call of the generated metric horizon each), each table checked equal to the serial one; the C "
             f"floor ({_FLOOR_REPEATS} calls of the generated horizon from C) timed between the runs (bars: one "
             f"worker at least 85 % of the floor, two at least 1.8x one); the machine's load average {t['load'][0]:.1f} "
             f"before, {t['load'][1]:.1f} after, on {os.cpu_count()} cores:", "",
             "| executor | runs/s | of the C floor (1 core) | ratio to 1 worker |", "| --- | ---: | ---: | ---: |",
             f"| the C floor, one core | {floor:.0f} | | |",
             f"| this process, no Dask (1 thread) | {t['serial']:.0f} | {share(t['serial'])} | |"]
    if "skip" in t:
        return lines + [f"| Dask | skipped: {t['skip']} | | |"]
    for n in (1, 2):
        lines.append(f"| Dask LocalCluster, {n} worker{'s' if n > 1 else ''} | {t[n]:.0f} | {share(t[n] / n)}"
                     f"{' a worker' if n > 1 else ''} | {t[n] / t[1]:.3f} |")
    if np.isfinite(floor):
        lines += ["", f"Bars, decided on the unrounded values: one worker at least 85 % of the floor: "
                  f"{verdict(t[1] / floor, 0.85, at_most=False)}; two workers at least 1.8x one: "
                  f"{verdict(t[2] / t[1], 1.8, at_most=False)}."]
    per_core_hour = t[1] * 3600
    lines += ["", f"At {t[1]:.0f} runs/s a worker: {per_core_hour:,.0f} runs an hour a core; a 10^6-run study takes "
              f"{1e6 / t[1] / 60:.0f} min on 1 worker, {1e6 / t[1] / 60 / 8:.1f} min on 8, {1e6 / t[1] / 60 / 64:.1f} min "
              f"on 64 (assuming the workers scale linearly; measured on 2: {t[2] / t[1]:.2f}x one)."]
    return lines


def monte_carlo(runs: int | None = None, workers: int = 2) -> dict:
    """The Monte Carlo of ``examples/hic_monte_carlo.toml`` (``runs`` of them, default the file's
    10,000) on a local cluster of ``workers`` processes: the cluster's start, a warm-up (two chunks a
    worker: each loads, or the first builds, the compiled chunk), the timed sweep (s), and the C
    floor's rate sampled before and after. Skipped (``skip``) without Dask or the example."""
    import contextlib

    try:
        import distributed  # noqa: F401
    except ImportError:
        return {"skip": 'Dask is not installed (pip install -e ".[dask]")'}
    if not MONTE_CARLO.is_file():
        return {"skip": f"{MONTE_CARLO} not found (the example lives in a checkout)"}
    base = sweep.load_spec(MONTE_CARLO).as_dict()
    spec = sweep.load_spec({**base, **({} if runs is None else {"runs": int(runs)})})
    out = {"runs": spec.n_runs, "workers": workers, "chunk": spec.chunk, "load": [_load()]}
    with tempfile.TemporaryDirectory() as tmp, contextlib.ExitStack() as stack:
        tmp = Path(tmp)
        floor = _Floor(stack)
        floor.sample()
        t0 = time.perf_counter()
        cluster, client = sweep.local_cluster(workers)
        client.wait_for_workers(workers)
        out["start"] = time.perf_counter() - t0
        try:
            warm = sweep.load_spec({**base, "runs": 2 * workers * spec.chunk, "seed": base["seed"] + 1})
            out["warm"] = _timed_sweep(warm, tmp / "warm", client)
            out["sweep"] = _timed_sweep(spec, tmp / "mc", client)
        finally:
            client.close()
            cluster.close()
        floor.sample()
        out["floor"] = floor.rate
    out["load"].append(_load())
    out["bound"] = 1.25 * out["runs"] / (workers * out["floor"])
    return out


def monte_carlo_table(quick: bool = False) -> list[str]:
    """``monte_carlo`` (2,000 of the example's runs with ``quick``, else its 10,000) as Markdown lines."""
    m = monte_carlo(2000 if quick else None)
    head = "The Monte Carlo of examples/hic_monte_carlo.toml on a 2-worker Dask LocalCluster"
    if "skip" in m:
        return [f"{head}: skipped: {m['skip']}"]
    ideal = m["runs"] / (m["workers"] * m["floor"])
    return [f"{head}, {m['runs']:,} runs in chunks of {m['chunk']} (bar: at most 1.25x runs / (2 x the C floor's "
            f"rate), plus the cluster's start); the machine's load average {m['load'][0]:.1f} before, "
            f"{m['load'][1]:.1f} after, on {os.cpu_count()} cores:", "",
            "| step | time | / (runs / (2 x floor)) |", "| --- | ---: | ---: |",
            f"| the cluster's start (2 processes) | {format_seconds(m['start'])} | |",
            f"| warm-up: 2 chunks a worker (load, or build once, the compiled chunk) | {format_seconds(m['warm'])} | |",
            f"| the sweep, {m['runs']:,} runs | {format_seconds(m['sweep'])} | {m['sweep'] / ideal:.3f} |",
            f"| runs / (2 x floor), the floor at {m['floor']:.0f} runs/s | {format_seconds(ideal)} | 1.00 |",
            f"| the bar, 1.25x that | {format_seconds(m['bound'])} | 1.25 |",
            "", f"Bar, decided on the unrounded value: {verdict(m['sweep'], m['bound'], at_most=True)}."]


def robust_scaling(counts=(1, 2, 4, 8, 16, 32), repeats: int = 3) -> dict:
    """The robust tuning's cost and gradient (``studies.cost.Evaluator.grad``) over N plants of
    ``sample_plants`` (seed 1) as one mapped call on the available threads, for each N in
    ``counts``: the median of ``repeats`` calls (s), against N times one plant's."""
    from hic_sym.arm.model import inertial_vector
    from hic_sym.arm.params import ArmParams
    from hic_sym.sim.runs import prepare
    from hic_sym.studies import cost

    run = prepare("hic", True, {}, uncertain_plant=True)
    plants = np.array([inertial_vector(p) for p in cost.sample_plants(ArmParams.paper(), max(counts), 1)])
    theta = cost.theta_of(run.args)
    out = {"threads": cost.available_threads(), "times": {}, "cpu": {}}
    for N in counts:
        ev = cost.Evaluator(run, 0.5, cost.DEFAULT_WEIGHTS, plants[:N])
        ev.grad(theta)  # loaded, its buffers touched
        times, cpu = [], []
        for _ in range(int(repeats)):
            t0, c0 = time.perf_counter(), time.process_time()
            ev.grad(theta)
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        out["times"][N], out["cpu"][N] = statistics.median(times), statistics.median(cpu)
    return out


def robust_scaling_table(quick: bool = False) -> list[str]:
    """``robust_scaling`` (N = 1, 8, 32 with ``quick``) as Markdown lines."""
    r = robust_scaling((1, 8, 32) if quick else (1, 2, 4, 8, 16, 32))
    one = r["times"][1]
    lines = [f"Robust tuning: the cost and its AD gradient (hic_tune_grad) over N plants as one mapped call on "
             f"{r['threads']} threads (bar: 32 plants at most 0.6x 32 times one plant's); CPU / wall: the "
             "process's CPU time over the wall time (the threads that ran at once, on a shared machine):", "",
             "| plants N | cost + gradient | per plant | / (N x one plant's) | CPU / wall |",
             "| ---: | ---: | ---: | ---: | ---: |"]
    for N, t in r["times"].items():
        lines.append(f"| {N} | {format_seconds(t)} | {format_seconds(t / N)} | {t / (N * one):.3f} | "
                     f"{r['cpu'][N] / t:.2f} |")
    if 32 in r["times"]:
        lines += ["", f"Bar, decided on the unrounded value: {verdict(r['times'][32] / (32 * one), 0.6, at_most=True)}."]
    return lines
