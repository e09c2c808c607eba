"""Runs that return their metrics, not their logs: the horizon with the metric accumulators
(``sim.horizon.build_horizon(..., metrics=True)``, or for ``sampling="tick"`` the device loop's,
``sim.device_horizon.build_device_horizon(..., metrics=True)``) generated and compiled as the
``hic_metrics`` unit (``hic_device_metrics``; on demand, hash-addressed: ``codegen.extra_library``),
one run (``hic_run_metrics``) and a batch of runs as one mapped call (``hic_run_metrics_map``,
``batch`` runs a call) in one library, and ``RunMetrics``, what ``simulate(..., metrics=True)`` and
``simulate_batch(..., metrics=True)`` return.

A batch's inputs are its runs' prepared arguments concatenated input by input (the generated map's
inputs are the runs' side by side), so a chunk of runs costs one call and the per-run Python is the
parameter vector alone. A chunk shorter than the map (a batch's last) runs one call a run of the
same library: a group of runs compiles once, whatever its length.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from hic_sym.codegen import build as codegen
from hic_sym.codegen.lanes import LaneFunction, lane_target, lanes_library
from hic_sym.codegen.runtime import CFunction, on_threads
from hic_sym.sim.closed_loop import build_closed_loop, check_logs
from hic_sym.sim.device_horizon import build_device_horizon
from hic_sym.sim.horizon import build_horizon
from hic_sym.sim.metrics import (
    DIVERGENCE_CHECKS,
    METRIC_LOGS,
    METRIC_NAMES,
    T_SETTLE,
    check_t_settle,
)
from hic_sym.sim.results import SimulationError, divergence_message
from hic_sym.sim.runs import PreparedRun
from hic_sym.sim.scenarios import Scenario

__all__ = ["RunMetrics", "metrics_config", "metric_horizon", "metrics_functions", "metrics_library",
           "metrics_c_function", "metric_inputs", "call_plan", "run_metrics_batch", "metrics_of",
           "metrics_lanes"]


@dataclass(frozen=True)
class RunMetrics:
    """One run's metrics, reduced in the generated loop (``sim.metrics``), without its logs.

    Attributes
    ----------
    tracking
        the tracking metric, max ``|S(x - x_d)|`` over the run (m; NaN without a position-controlled
        axis).
    force_rms
        the force metric, RMS ``|(I - S)(F_e - F_d)|`` from t_settle (N; NaN without a
        force-controlled axis).
    position_rms
        RMS ``|S(x - x_d)|`` from t_settle (m).
    excursion
        the worst angle beyond a joint limit (deg, 0: none).
    peak_tau
        max ``|tau_i|`` (N m).
    effort_rms
        RMS ``|tau|`` from t_settle (N m).
    limits_rms
        RMS from t_settle of the norm of the joints' excess beyond their limits (deg, 0: within
        them).
    faults
        the OR of the fault bits.
    contact_lost_s
        the time out of contact from t_settle (s).
    contact_losses
        how often contact was lost from t_settle.
    t_settle
        where the windowed metrics start (s).
    diverged
        why the run diverged (the step and the time; None: it did not).
    s_end
        the state at t = T (rad, rad/s).
    scenario, backend
        the run's scenario and backend.
    """

    tracking: float
    force_rms: float
    position_rms: float
    excursion: float
    peak_tau: float
    effort_rms: float
    limits_rms: float
    faults: int
    contact_lost_s: float
    contact_losses: int
    t_settle: float
    diverged: str | None
    s_end: np.ndarray
    scenario: Scenario
    backend: str


def metrics_config(config: codegen.BuildConfig) -> codegen.BuildConfig:
    """The build config of a run's metric horizon: the run's, logging what the metrics read."""
    return dataclasses.replace(config, logs=check_logs(METRIC_LOGS))


def metric_horizon(config: codegen.BuildConfig, device: bool = False,
                   name: str = "hic_run_metrics") -> ca.Function:
    """One run's metric horizon for ``config``: ``build_horizon(..., metrics=True)`` of the closed
    loop logging what the metrics read (``metrics_config``) or, with ``device`` (a run with
    ``sampling="tick"``), the device loop's, ``build_device_horizon(..., metrics=True)``."""
    c = metrics_config(config)
    if device:
        return build_device_horizon(c.ctrl, c.plant, c.N, name, c.uncertain_plant, metrics=True)
    return build_horizon(build_closed_loop(c.ctrl, c.plant, c.uncertain_plant, c.sampling, c.logs),
                         c.N, name=name,
                         metrics=True)


def metrics_functions(config: codegen.BuildConfig, batch: int = 1,
                      device: bool = False) -> list[ca.Function]:
    """``hic_run_metrics`` (one run: ``metric_horizon``) and, for ``batch`` > 1,
    ``hic_run_metrics_map`` (``batch`` runs, their inputs side by side, one serial map)."""
    one = metric_horizon(config, device)
    if batch == 1:
        return [one]
    mapped = one.map(int(batch), "serial")
    ins = mapped.mx_in()
    return [one, ca.Function("hic_run_metrics_map", ins, mapped.call(ins), one.name_in(),
                             one.name_out())]


def metrics_library(config: codegen.BuildConfig, batch: int = 1, device: bool = False):
    """The compiled ``hic_metrics`` unit (``device``: ``hic_device_metrics``) of this config and
    batch size (``codegen.extra_library``: generated and compiled on first use, regenerated when
    stale)."""
    if int(batch) != batch or batch < 1:
        raise ValueError(f"batch must be a positive whole number of runs, got {batch!r}")
    c = metrics_config(config)
    modules = ("sim/metrics", "sim/batch") + ("sim/device_horizon", "control/tick") * bool(device)
    return codegen.extra_library("hic_device_metrics" if device else "hic_metrics",
                                 lambda: metrics_functions(c, int(batch), bool(device)),
                                 {"metrics": c.describe(), "batch": int(batch),
                                  "device": bool(device)}, modules)


@functools.cache
def metrics_c_function(config: codegen.BuildConfig, batch: int = 1, device: bool = False,
                       single: bool = False) -> CFunction:
    """The compiled metric horizon of ``metrics_library(config, batch, device)`` through ctypes: its
    map of ``batch`` runs, or (batch 1 or ``single``) its one run; one instance a process and
    arguments: ``copy()`` it for another thread."""
    name = "hic_run_metrics" if batch == 1 or single else "hic_run_metrics_map"
    return CFunction(metrics_library(config, batch, device), name)


@functools.cache
def _interpreted(config: codegen.BuildConfig, device: bool) -> ca.Function:
    return metrics_functions(config, device=device)[0]


def metric_inputs(p: PreparedRun, t_settle: float) -> dict:
    """The metric horizon's inputs of a prepared run: its arguments, t_settle (s) and the divergence
    bounds (E_max, p_max; inf where not checked)."""
    bounds = [math.inf if b is None else b for b in (p.E_max, p.p_max)]
    return {**p.args, "t_settle": float(t_settle), "bounds": np.array(bounds)}


def metrics_of(p: PreparedRun, row: np.ndarray, s_end: np.ndarray, t_settle: float, backend: str,
               raise_on_divergence: bool = True) -> RunMetrics:
    """A ``RunMetrics`` from the metric horizon's ``metrics`` output (``METRIC_NAMES`` order); a
    diverged run raises ``SimulationError`` (the message ``runs.finish``'s) unless kept."""
    m = dict(zip(METRIC_NAMES, (float(v) for v in row)))
    diverged = None
    if m["diverged_step"] >= 0:
        k = int(m["diverged_step"])
        diverged = divergence_message(DIVERGENCE_CHECKS[int(m["diverged_check"])], k,
                                      k * float(p.args["h"][0]),
                                      p.E_max, p.p_max)
        if raise_on_divergence:
            raise SimulationError(diverged)
    return RunMetrics(tracking=m["tracking"], force_rms=m["force_rms"],
                      position_rms=m["position_rms"],
                      excursion=m["excursion"], peak_tau=m["peak_tau"], faults=int(m["faults"]),
                      contact_lost_s=m["contact_lost_s"], contact_losses=int(m["contact_losses"]),
                      t_settle=float(t_settle), diverged=diverged, s_end=s_end, scenario=p.sc,
                      backend=backend,
                      effort_rms=m["effort_rms"], limits_rms=m["limits_rms"])


def call_plan(inputs: list, batch: int, threads: int) -> list[tuple[str, list]]:
    """The calls of a batch's runs, in order: ("map", ``batch`` runs) for each whole map, and
    ("one", runs) for the rest, one call a run, split evenly over the threads; all of them one call
    a run, split so, when there are fewer whole maps than threads (a short chunk: its runs spread
    over the threads, not one thread running a map while the others idle)."""
    if len(inputs) == 1:
        return [("one", list(inputs))]
    whole = len(inputs) // batch if batch > 1 else 0
    if whole < threads and threads > 1:
        whole = 0
    maps = [("map", inputs[i * batch:(i + 1) * batch]) for i in range(whole)]
    rest = inputs[whole * batch:]
    k = max(1, min(threads, len(rest)))
    cuts = np.linspace(0, len(rest), k + 1).round().astype(int)
    return maps + [("one", rest[a:b]) for a, b in zip(cuts[:-1], cuts[1:]) if b > a]


def _stacked(inputs: list[dict], names) -> dict:
    """The runs' inputs side by side (a map's inputs)."""
    return {k: np.concatenate([np.ravel(r[k]) for r in inputs]) for k in names}


@functools.cache
def metrics_lanes(config: codegen.BuildConfig, device: bool = False) -> tuple:
    """The lane library of the metric horizon (``codegen.lanes``: W runs a call, built for this
    machine) and the scalar Function's input and output sizes: (path, sizes_in, sizes_out)."""
    one = metrics_c_function(config, 1, device)
    unit = "hic_device_metrics" if device else "hic_metrics"
    so = lanes_library(Path(one.so_path).parent.parent, unit)
    return (so, {k: int(one.inputs[k].size) for k in one.names_in},
            {k: int(np.asarray(one.outputs[k]).size) for k in one.names_out})


def _lane_rows(config, device: bool, inputs: list[dict], threads: int):
    """The metric horizon's ``metrics`` and ``s_end`` rows of ``inputs`` through the lane library,
    W runs a call (the last call's empty lanes hold copies of its last run, dropped), the calls
    split over ``threads`` threads, each with its own ``LaneFunction``."""
    so, sizes_in, sizes_out = metrics_lanes(config, device)
    W = lane_target().width
    blocks = [inputs[i:i + W] for i in range(0, len(inputs), W)]
    k = max(1, min(int(threads), len(blocks)))
    cuts = np.linspace(0, len(blocks), k + 1).round().astype(int)

    def call(part):
        fn = LaneFunction(so, "hic_run_metrics", sizes_in, sizes_out, W)
        rows, ends = [], []
        for block in part:
            full = block + [block[-1]] * (W - len(block))
            out = fn(**{n: np.stack([np.ravel(r[n]) for r in full]) for n in sizes_in})
            rows.append(out["metrics"][:len(block)])
            ends.append(out["s_end"][:len(block)])
        return np.concatenate(rows), np.concatenate(ends)

    got = on_threads(call, [blocks[a:b] for a, b in zip(cuts[:-1], cuts[1:])], k)
    return np.concatenate([m for m, _ in got]), np.concatenate([e for _, e in got])


def run_metrics_batch(preps: list[PreparedRun], t_settle: float = T_SETTLE,
                      backend: str = "compiled",
                      threads: int = 1, batch: int | None = None, raise_on_divergence: bool = True,
                      lanes: bool = True) -> list[RunMetrics]:
    """The metrics of prepared runs that share one build config and sampling (``sampling="tick"``:
    the device loop's). Compiled, two runs or more: the lane library (``lanes``, the default; W
    runs a call, ``codegen.lanes``; the calls on ``threads`` threads), else (``lanes`` False, one
    run, or no lane library: said with a FallbackWarning) the scalar library: ``batch`` runs a
    mapped call (default: all of them over ``threads``), the calls on ``threads`` threads (the
    library releases the GIL), the runs beyond the last whole map (and all of them when there are
    fewer whole maps than threads) one call each of the same library, spread over the threads
    (``call_plan``). The interpreted backend maps CasADi's Function instead."""
    config, device = preps[0].config, preps[0].sampling == "tick"
    T = preps[0].N * float(preps[0].args["h"][0])
    t_settle = check_t_settle(t_settle, T)
    inputs = [metric_inputs(p, t_settle) for p in preps]
    if backend == "compiled" and lanes and len(preps) > 1:
        try:
            rows, ends = _lane_rows(config, device, inputs, int(threads))
        except (codegen.BuildError, OSError) as exc:  # (OSError: a library that does not load)
            warnings.warn(f"lane library unavailable ({exc}); using the scalar one",
                          codegen.FallbackWarning, stacklevel=2)
        else:
            return [metrics_of(p, r, s, t_settle, "compiled", raise_on_divergence) for p, r,
                    s in zip(preps, rows, ends)]
    if backend == "compiled":
        batch = -(-len(preps) // int(threads)) if batch is None else int(batch)
        try:
            one = metrics_c_function(config, batch, device, single=True)
            many = one if batch == 1 else metrics_c_function(config, batch, device)
        except codegen.BuildError as exc:
            warnings.warn(f"compiled backend unavailable ({exc}); using the interpreted Function",
                          codegen.FallbackWarning, stacklevel=2)
        else:
            parts = call_plan(inputs, batch, int(threads))

            # each thread its own copy of the library it calls (CFunction.thread_copy)
            def call(part):
                if part[0] == "map":  # one call of the map
                    map_fn = many.thread_copy()
                    out = map_fn(copy=True, **_stacked(part[1], map_fn.names_in))
                    return out["metrics"].reshape(batch, -1), out["s_end"].reshape(batch, -1)
                one_fn = one.thread_copy()
                outs = [one_fn(copy=True, **i) for i in part[1]]  # one call a run
                return np.array([o["metrics"] for o in outs]), np.array([o["s_end"] for o in outs])

            got = on_threads(call, parts, int(threads))
            rows = np.concatenate([m for m, _ in got])
            ends = np.concatenate([s for _, s in got])
            return [metrics_of(p, r, s, t_settle, "compiled", raise_on_divergence) for p, r,
                    s in zip(preps, rows, ends)]
    fn = _interpreted(config, device).map(len(preps), "serial")
    args = {k: np.column_stack([np.reshape(i[k], (-1, 1)) if k != "noise" else i[k].T
                                for i in inputs])
            for k in fn.name_in()}
    out = fn.call(args)
    rows, ends = np.asarray(out["metrics"]).T, np.asarray(out["s_end"]).T
    return [metrics_of(p, r, s, t_settle, "interpreted", raise_on_divergence) for p, r,
            s in zip(preps, rows, ends)]
