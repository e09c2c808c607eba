"""Batches on one core, the lanes against the scalar path, side by side (issue 39): a varied batch
of the HIC study (walls, W_v and the plant's masses drawn, seeded), metrics only, through
``run_metrics_batch`` with the lane library (``codegen.lanes``, the default path) and with the
scalar library (``lanes=False``), in interleaved rounds on one pinned core; each round's results
checked equal (1e-9 relative) before its times count."""

from __future__ import annotations

import dataclasses
import math
import os
import statistics
import time

import numpy as np

from hic_sym.arm.params import ArmParams
from hic_sym.codegen.lanes import lane_target
from hic_sym.sim.batch import run_metrics_batch
from hic_sym.sim.environment import WallParams
from hic_sym.sim.simulate import prepare_batch

__all__ = ["varied_batch", "lane_rates", "lane_rates_table"]


def varied_batch(runs: int, seed: int = 39) -> list[dict]:
    """``runs`` overrides of the HIC study: wall stiffness log-uniform over 1e3 .. 1e5 N/m and its
    damping over 10 .. 100 N s/m, W_v over 0.5 .. 2, the plant's masses within 20 % of the
    paper's (seeded)."""
    rng = np.random.default_rng(seed)
    paper = ArmParams.paper()
    return [{"wall": WallParams(K_e=float(10 ** rng.uniform(3, 5)),
                                B_e=float(rng.uniform(10, 100))),
             "W_v": [float(v) for v in rng.uniform(0.5, 2.0, 3)],
             "plant": dataclasses.replace(paper, masses=tuple(
                 float(m) for m in rng.uniform(0.8, 1.2, 3) * np.asarray(paper.masses)))}
            for _ in range(int(runs))]


def _same(a, b) -> bool:
    """Every metric of two lists of RunMetrics within 1e-9 relative (NaN alike), the divergence
    alike."""
    for x, y in zip(a, b, strict=True):
        if x.diverged != y.diverged:
            return False
        for f in ("tracking", "force_rms", "position_rms", "peak_tau", "effort_rms"):
            u, v = getattr(x, f), getattr(y, f)
            if not (math.isnan(u) and math.isnan(v)) and abs(u - v) > 1e-9 * max(abs(v), 1e-300):
                return False
    return True


def lane_rates(runs: int = 1000, rounds: int = 3) -> dict:
    """runs/s on one core (this process pinned to its first allowed CPU while it measures) of the
    lane and the scalar path over ``varied_batch(runs)``, ``rounds`` interleaved rounds (each path
    once a round, the first call's build not timed); raises if a round's results differ."""
    preps = prepare_batch("hic", True, {}, varied_batch(runs), True, True)
    run_metrics_batch(preps[:2], 0.5, threads=1)  # the libraries built, not timed
    run_metrics_batch(preps[:2], 0.5, threads=1, lanes=False)
    allowed = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    rates = {"lanes": [], "scalar": []}
    try:
        if allowed:
            os.sched_setaffinity(0, {min(allowed)})
        for _ in range(int(rounds)):
            got = {}
            for path in ("lanes", "scalar"):
                t0 = time.perf_counter()
                got[path] = run_metrics_batch(preps, 0.5, threads=1, lanes=path == "lanes",
                                              raise_on_divergence=False)
                rates[path].append(len(preps) / (time.perf_counter() - t0))
            if not _same(got["lanes"], got["scalar"]):
                raise AssertionError("the lane batch differs from the scalar one beyond 1e-9")
    finally:
        if allowed:
            os.sched_setaffinity(0, allowed)
    return {"runs": len(preps), "rounds": int(rounds), "width": lane_target().width,
            "features": lane_target().features,
            **{k: statistics.median(v) for k, v in rates.items()},
            "ratios": [a / b for a, b in zip(rates["lanes"], rates["scalar"])]}


def lane_rates_table(quick: bool = False) -> list[str]:
    """``lane_rates`` (200 runs in 3 rounds with ``quick``, else 1000) as markdown lines."""
    r = lane_rates(200 if quick else 1000)
    isa = next((name for f, name in (("AVX512F", "AVX-512"), ("AVX2", "AVX2"), ("AVX", "AVX"),
                                     ("ARM_NEON", "NEON")) if f in r["features"]), "no SIMD")
    ratios = ", ".join(f"{x:.2f}" for x in r["ratios"])
    return [f"Batches on one core: {r['runs']} varied HIC runs (walls, W_v, plant masses), metrics "
            f"only, median of {r['rounds']} interleaved rounds, results checked equal (1e-9)",
            "", "| path | runs/s (one core) |", "| --- | ---: |",
            f"| lanes, {r['width']} runs a call ({isa}) | {r['lanes']:.0f} |",
            f"| scalar (lanes=False) | {r['scalar']:.0f} |",
            "", f"lanes / scalar: {r['lanes'] / r['scalar']:.2f}x (rounds: {ratios})"]
