"""The device range's four figures for a gains file and tick settings: a device-loop Monte Carlo
(``studies.monte_carlo.monte_carlo`` over the scenario's declared range, walls 1e3-1e5 N/m, delays
0-3 ms, noise sigma 0-1 N, masses and inertias +-30 %) and the nominal tick (the scenario's wall, no
delay). Run on one core:

    OMP_NUM_THREADS=1 taskset -c 1 python benchmarks/device_range_figures.py \
        --gains examples/hic_range_tuned_gains.json --tick t_soft=0.3 --tick F_axes_only=1 \
        --tick K_I=7 --seed 2026 --seed 1

(--tick NAME=V overrides the gains file's own tick settings; none: the file's, or the defaults.)
"""

import argparse
import json
import time

import numpy as np

import hic_sym
from hic_sym.studies.analysis import max_tracking_error, rms_force_error
from hic_sym.studies.monte_carlo import monte_carlo
from hic_sym.studies.tuning import load_overrides


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gains", required=True)
    ap.add_argument("--tick", action="append", default=[], metavar="NAME=V")
    ap.add_argument("--seed", action="append", type=int, default=[])
    ap.add_argument("--count", type=int, default=1000)
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args()
    g = {k: v for k, v in load_overrides(a.gains).items() if k != "sampling"}  # the tick's, here
    g.update({k: float(v) for k, v in (kv.split("=", 1) for kv in a.tick)})
    ticks = {k: v for k, v in g.items() if not isinstance(v, (tuple, list))}
    r = hic_sym.simulate("hic", True, sampling="tick", on_divergence="keep", **g)
    nominal = {"tracking_mm": max_tracking_error(r) * 1e3, "force_err_N": rms_force_error(r),
               "latched": bool((r.fault.astype(int) & 1).any()), "diverged": bool(r.diverged)}
    out = {"gains": a.gains, "tick": ticks, "nominal": nominal, "monte_carlo": {}}
    for seed in a.seed or [2026]:
        t0 = time.perf_counter()
        m = monte_carlo("hic", True, count=a.count, seed=seed, threads=a.threads, **g)
        out["monte_carlo"][seed] = {k: m[k] for k in ("runs", "diverged", "latched",
                                                      "p50_tracking_mm", "p95_tracking_mm",
                                                      "p50_force_err_N", "p95_force_err_N")}
        out["monte_carlo"][seed]["seconds"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(out, indent=1, default=lambda v: float(np.asarray(v))))


if __name__ == "__main__":
    main()
