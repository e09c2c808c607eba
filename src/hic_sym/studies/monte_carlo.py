"""The device loop's Monte Carlo: a scenario's runs on the device tick (``sampling="tick"``) over
environments drawn from a declared range (``sim.env_range.EnvironmentRange``: walls, wall damping,
sensor delays, each link's mass and inertia, force noise; seeded), their metrics reduced in the
generated loop, and how many diverged or latched. What the stability map (``studies.stability``)
predicts point by point, this measures over the whole range: the tuner's held-out check and the
margin study (``studies.margin``) read it.
"""

from __future__ import annotations

import math

import numpy as np

from hic_sym.sim.env_range import EnvironmentRange
from hic_sym.sim.runs import prepare
from hic_sym.sim.simulate import simulate_batch
from hic_sym.sim.step_size import held

__all__ = ["draws_metrics", "monte_carlo"]


def draws_metrics(scenario, jla: bool, draws: list, threads: int = 2, t_settle: float | None = None,
                  **overrides) -> dict:
    """The scenario's runs over ``draws`` (one dict of overrides each, on top of ``overrides``),
    their metrics reduced in the generated loop (``simulate_batch(..., metrics=True)``, uncertain
    plant): {"runs", "diverged" (how many), "latched" (how many of the others latched: the tick's
    supervisor stopped them), "tracking_mm" and "force_err_N" (each run's tracking metric and force
    metric from t_settle, NaN where it diverged or latched), ``p50_<metric>`` and ``p95_<metric>``
    over the runs that did neither}. The step-size guard's warnings for the stiff walls are kept out
    (``settles``)."""
    with held():
        runs = simulate_batch(scenario, draws, jla=jla, uncertain_plant=True, on_divergence="keep",
                              metrics=True,
                              threads=threads, t_settle=t_settle,
                              **{k: v for k, v in overrides.items() if k != "plant"})
    finished = [r.diverged is None for r in runs]
    # a run whose tick latched (bit 1: its safe torque took over, e.g. the hand above v_max) did not
    # do its task
    latched = [k and int(r.faults) & 1 == 1 for r, k in zip(runs, finished)]
    ok = [k and not lt for k, lt in zip(finished, latched)]
    out = {"runs": len(runs), "diverged": int(len(runs) - sum(finished)),
           "latched": int(sum(latched)),
           "tracking_mm": np.array([r.tracking * 1e3 if k else math.nan for r, k in zip(runs, ok)]),
           "force_err_N": np.array([r.force_rms if k else math.nan for r, k in zip(runs, ok)])}
    for name in ("tracking_mm", "force_err_N"):
        for q in (50, 95):
            out[f"p{q}_{name}"] = float(np.nanpercentile(out[name], q)) if any(ok) else math.nan
    return out


def monte_carlo(scenario="hic", jla: bool = True, env: EnvironmentRange | None = None,
                count: int = 1000,
                seed: int = 12345, threads: int = 2, **overrides) -> dict:
    """The scenario on the device loop (``sampling="tick"``) over ``count`` environments drawn from
    ``env`` (``EnvironmentRange.draws``: walls, wall damping, delays, each link's mass and inertia,
    force noise; seeded): ``draws_metrics``' record (the force metric from 0.5 s) with the "seed"
    and each draw's "K_e" (N/m) and "delay_ms"."""
    env = EnvironmentRange() if env is None else env
    ov = {k: v for k, v in overrides.items() if k != "sampling"}
    run = prepare(scenario, jla, {**ov, "sampling": "tick"})
    h = float(run.args["h"][0])
    draws = env.draws(count, seed, run.plant or run.ctrl, h, run.N)
    out = draws_metrics(scenario, jla, draws, threads, sampling="tick", **ov)
    return {**out, "seed": int(seed), "K_e": np.array([d["K_e"] for d in draws]),
            "delay_ms": np.array([d["F_delay"] * h * 1e3 for d in draws])}
