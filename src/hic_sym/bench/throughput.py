"""Sweep throughput: runs a second of the 4-s HIC Monte Carlo in this process and on local Dask
clusters, each table checked equal to the serial one (a difference raises; only a missing Dask skips)."""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from hic_sym.studies import sweep

__all__ = ["SWEEP_SPEC", "sweep_throughput", "sweep_throughput_table"]


#: The sweep timed: the 4-s HIC Monte Carlo over patient mass, wall stiffness, sensor noise and W_v.
SWEEP_SPEC = {"scenario": "hic", "chunk": 100, "seed": 1,
              "vary": {"mass_scale": {"dist": "uniform", "low": 1.0, "high": 1.5},
                       "K_e": {"dist": "loguniform", "low": 1e3, "high": 1e5},
                       "noise_sigma": {"dist": "uniform", "low": 0.0, "high": 1.0},
                       "W_v": {"dist": "loguniform", "low": 0.1, "high": 20.0}}}


def sweep_throughput(runs: int = 2000) -> dict:
    """Runs a second of the 4-s HIC Monte Carlo (patient mass, wall, sensor noise, W_v): in this
    process without Dask, and on local Dask clusters of 1 and 2 worker processes (one thread each),
    each after a warm-up sweep that loads the library on every worker; the tables are checked equal."""
    spec = sweep.load_spec({**SWEEP_SPEC, "runs": runs})
    out: dict = {"runs": runs}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        t0 = time.perf_counter()
        sweep.sweep(spec, tmp / "serial")
        out["serial"] = runs / (time.perf_counter() - t0)
        reference = sweep.read_results(tmp / "serial")
        try:
            import distributed  # noqa: F401
        except ImportError:
            out["skip"] = 'Dask is not installed (pip install -e ".[dask]")'
            return out
        for n in (1, 2):
            cluster, client = sweep.local_cluster(n)
            try:
                warm = sweep.load_spec({**SWEEP_SPEC, "runs": 200 * n, "seed": 2})
                sweep.sweep(warm, tmp / f"warm{n}", executor=client)
                t0 = time.perf_counter()
                sweep.sweep(spec, tmp / f"dask{n}", executor=client)
                out[n] = runs / (time.perf_counter() - t0)
                got = sweep.read_results(tmp / f"dask{n}")
                for k in reference:
                    if not np.array_equal(reference[k], got[k]):
                        raise AssertionError(f"the {n}-worker sweep differs from the serial one in {k}")
            finally:
                client.close()
                cluster.close()
            shutil.rmtree(tmp / f"dask{n}", ignore_errors=True)
    return out


def sweep_throughput_table(quick: bool = False) -> list[str]:
    """``sweep_throughput`` (600 runs with ``quick``, else 2000) as Markdown lines."""
    t = sweep_throughput(600 if quick else 2000)
    lines = [f"Sweep throughput, the 4-s HIC Monte Carlo (bench.SWEEP_SPEC), {t['runs']} runs, chunks of 100, "
             "each table checked equal to the serial one:", "",
             "| executor | runs/s | ratio to 1 worker |", "| --- | ---: | ---: |",
             f"| this process, no Dask (1 thread) | {t['serial']:.0f} | |"]
    if "skip" in t:
        return lines + [f"| Dask | skipped: {t['skip']} | |"]
    for n in (1, 2):
        lines.append(f"| Dask LocalCluster, {n} worker{'s' if n > 1 else ''} | {t[n]:.0f} | {t[n] / t[1]:.2f} |")
    per_core_hour = t[1] * 3600
    lines += ["", f"At {t[1]:.0f} runs/s a worker: {per_core_hour:,.0f} runs an hour a core; a 10^6-run study takes "
              f"{1e6 / t[1] / 60:.0f} min on 1 worker, {1e6 / t[1] / 60 / 8:.1f} min on 8, {1e6 / t[1] / 60 / 64:.1f} min "
              "on 64 (if the scaling measured on 2 holds)."]
    return lines
