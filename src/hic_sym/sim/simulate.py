"""``simulate`` and ``simulate_batch``: the package's entry points for a run."""

from __future__ import annotations

import functools

import numpy as np

from hic_sym.codegen.runtime import on_threads
from hic_sym.progress import progress
from hic_sym.sim.batch import RunMetrics, run_metrics_batch
from hic_sym.sim.library import check_backend, compiled_c, horizon_function
from hic_sym.sim.metrics import settle_time
from hic_sym.sim.results import SimResult
from hic_sym.sim.runs import VARYING, PreparedRun, finish, prepare, run_horizon, vary
from hic_sym.sim.step_size import prime

__all__ = ["simulate", "simulate_batch", "prepare_batch", "map_size", "check_start_pose"]

def simulate(scenario="hic", jla: bool = True, backend: str = "compiled",
             on_divergence: str = "raise",
             metrics: bool = False, t_settle: float | None = None, python_loop: bool = False,
             **overrides) -> SimResult | RunMetrics:
    """Run a closed-loop scenario over its whole horizon in one Function call.

    Parameters
    ----------
    scenario
        "ic", "hic" or a ``Scenario``.
    jla
        additional (JLA) task on or off (ignored if ``scenario`` is a ``Scenario``).
    backend
        "compiled" or "interpreted".
    overrides
        any of q0, dq0 (rad, rad/s), h, T (s), ctrl and plant (``ArmParams``), ref (``Reference``),
        wall (``WallParams``), a gain, a field of ``ControllerGains`` (its table:
        ``hic_sym.control.gain_spec.GAIN_SPECS``, docs/gains.md; by default
        ``ControllerGains.for_arm(ctrl)``'s W_v and tau_max, the scenario's S and jla) or of
        ``WallParams`` (y_wall, K_e, B_e, and t_loss: the time from which the wall gives way,
        default never); the energy tank's tank (0/1), E_t0, E_t_max, E_t_min (J) and tank_refill
        (see ``hic_sym.control.tank``; the result's ``tank`` holds E_t, W_out and W_in); E_max (J)
        and p_max (m), the divergence bounds on the energy growth and on the penetration (defaults
        100 J and 0.05 m; None: not checked); logs, the logs to compute (names from
        ``sim.closed_loop.LOG_NAMES``, default all; E and x are computed too when E_max and p_max
        need them; the others are None in the result); the force sensor's F_delay (steps, 0 to 3, a
        fraction interpolating between samples) and F_noise, an array (T/h, 2) added to the reading
        at each step (N); sampling, "stage" (the controller at every RK4 stage, the default), "zoh"
        (once per step, its torque held: a controller ticking at 1/h) or "tick" (the device
        controller ``hic_tick`` once per step, with its force filter, torque-rate limit, latch,
        watchdog, the supervisor's limits and its momentum observer; its parameters,
        ``control.tick.TICK_PARAMS`` but dt, as overrides: see ``hic_sym.control.tick``), one
        compiled Function (``sim.device_horizon``). The same overrides come in typed bundles too:
        ``gains=`` (a ``ControllerGains``, its S and jla the run's), ``wall=`` (``WallParams``),
        ``tank=`` (``TankParams``, or the 0/1 flag), ``tick=`` (``sim.overrides.TickParams`` or a
        mapping) and ``sensor=`` (``sim.overrides.SensorParams`` or a mapping); a flat keyword
        given beside its bundle wins.
    python_loop
        with sampling="tick", run the Python loop over the compiled tick that the device horizon
        equals bit for bit, the reference (``sim.device.run``).

    on_divergence
        "raise" (the default) or "keep": return the run with ``diverged`` set to the reason (the
        step and the time) instead of raising.
    metrics
        return the run's metrics (``sim.batch.RunMetrics``: the tracking and force metrics,
        the force ones from ``t_settle`` (s; None: 0.5 s), the worst excursion, the peak torque, the
        fault bits, the contact losses), reduced in the generated loop, instead of its logs
        (``logs`` must then be empty or not given; with ``sampling="tick"`` the device loop's).

    Notes
    -----
    Raises ValueError for bad arguments, SimulationError if the run diverges (naming the step and
    the time), and warns (StepSizeWarning) before running if h is too large for the wall.
    """
    check_backend(backend)
    _check_on_divergence(on_divergence)
    _check_metrics(metrics)
    keep = on_divergence == "keep"
    if metrics:
        overrides = _metric_overrides(overrides)
    p = prepare(scenario, jla, overrides)
    # given: checked with or without metrics
    t_settle = settle_time(t_settle, p.N * float(p.args["h"][0]), metrics)
    check_start_pose(p)  # before any code is generated
    _check_tick_backend(p, backend, python_loop, metrics)
    if metrics:
        return run_metrics_batch([p], t_settle, backend, raise_on_divergence=not keep)[0]
    if p.sampling == "tick":
        from hic_sym.sim.device import run_prepared

        return run_prepared(p, raise_on_divergence=not keep, python_loop=python_loop)
    out, used = run_horizon(p, backend)
    return finish(p, out, used, raise_on_divergence=not keep)


def _metric_overrides(overrides: dict) -> dict:
    """A metrics run's overrides without its (empty) logs: ValueError if logs are asked for."""
    if tuple(overrides.get("logs", ())) != ():
        raise ValueError("metrics=True returns no logs: logs must be () or not given, got "
                         f"{overrides['logs']!r}")
    return {k: v for k, v in overrides.items() if k != "logs"}


def _check_tick_backend(p: PreparedRun, backend: str, python_loop: bool = False,
                        metrics: bool = False) -> None:
    """A "tick" run's logs come from the compiled device loop only; python_loop is a "tick" run's
    and returns logs (ValueErrors say so)."""
    if python_loop and (p.sampling != "tick" or metrics):
        raise ValueError(
            "python_loop=True is the device loop's Python reference: it needs sampling='tick' and "
            f"logs (metrics=False), got sampling={p.sampling!r}, metrics={metrics!r}")
    if p.sampling == "tick" and backend != "compiled" and not metrics:
        raise ValueError(
            f"sampling='tick' runs the compiled hic_tick; backend must be "
            f"'compiled', got {backend!r}")


def check_start_pose(p: PreparedRun) -> None:
    """Refuse, before any code is generated, a start pose outside the arm's joint limits or with the
    hand already deeper in the wall than p_max (the run would diverge at its first step): a
    ValueError naming q0 and the bound."""
    arm = p.plant or p.ctrl
    for i, (q, lo, hi) in enumerate(zip(p.sc.q0, arm.q_min, arm.q_max)):
        if not lo <= q <= hi:
            raise ValueError(
                f"q0[{i}] = {q:.6g} rad is outside {arm.names()[i]}'s limits [{lo:.6g}, {hi:.6g}] "
                f"rad")
    wall = p.sc.wall
    if p.p_max is not None and wall.K_e > 0.0:
        depth = wall.y_wall - _hand_height(arm, tuple(float(v) for v in p.sc.q0))
        if depth > p.p_max:
            raise ValueError(
                f"q0 = {[round(float(v), 6) for v in p.sc.q0]} puts the hand "
                f"{depth:.4g} m into the wall "
                f"(y_wall = {wall.y_wall:g} m), deeper than p_max = {p.p_max:g} m")


@functools.lru_cache(maxsize=1024)  # bounded: a study brings many start poses
def _hand_height(arm, q0: tuple) -> float:
    """The hand's height (m) with the arm at q0."""
    return float(arm.joint_points(q0)[-1, 1])


def _check_metrics(metrics) -> None:
    if not isinstance(metrics, (bool, np.bool_)):
        raise ValueError(f"metrics must be True or False, got {metrics!r}")


def _check_on_divergence(on_divergence) -> None:
    if on_divergence not in ("raise", "keep"):
        raise ValueError(f"on_divergence must be 'raise' or 'keep', got {on_divergence!r}")


def simulate_batch(scenario="hic", batch=(), jla: bool = True, backend: str = "compiled",
                   uncertain_plant: bool = False, on_divergence: str = "raise", chunk: int = 50,
                   progress: bool = False, executor=None, threads: int = 2, metrics: bool = False,
                   t_settle: float | None = None, lanes: bool = True,
                   **common) -> list[SimResult] | list[RunMetrics]:
    """Run many variants of one scenario through the full-horizon Function, ``chunk`` at a time: the
    compiled library called through ctypes on ``threads`` threads (the interpreted Function mapped
    over the chunk, serially).

    Parameters
    ----------
    scenario, jla, backend
        the scenario every run varies and the code that runs it, as for ``simulate``.
    batch
        one dict of overrides per run (as ``simulate``'s), on top of ``common``. All runs share
        the horizon length T/h, the controller's model and, unless ``uncertain_plant``, the plant.
    uncertain_plant
        the plant's masses, centres of mass and inertias are an input, so each run may give its own
        ``plant`` (with the controller's lengths).
    on_divergence
        "raise", or "keep": return the run with ``diverged`` set to the reason.
    progress
        show a tqdm progress bar over the chunks (if tqdm is installed).
    executor
        a ``concurrent.futures.Executor`` (``ProcessPoolExecutor``, a Dask
        ``Client.get_executor()``, ...) that runs the chunks, each on one thread of its worker; the
        results come back in batch order whatever order the chunks finish in. Every run is checked
        here before any chunk is sent. Each worker process builds or loads the compiled library once
        (the hash-addressed cache; concurrent builds are safe).
    threads
        threads calling the compiled library in this process (1 = serial; ignored with an
        executor, whose workers each run one chunk on one thread).
    metrics
        return each run's ``RunMetrics`` (as ``simulate(..., metrics=True)``, t_settle in s)
        instead of its logs: W runs a call of the lane library (``lanes``), or with ``lanes``
        False a chunk's share of each thread one mapped call of the generated metric horizon
        (``sim.batch``; a shorter chunk's runs one call each of the same library).
    t_settle
        with ``metrics``, where the windowed (force) metrics start (s, in [0, T); None: 0.5 s).
    lanes
        with ``metrics``, W runs a call of the lane library (``codegen.lanes``, a SIMD lane a run:
        the scalar path's results to 1e-9 relative); False: the scalar library, bitwise
        ``simulate``'s.

    Notes
    -----
    With ``sampling="tick"`` (in ``common``, for every run) the runs close the loop with the device
    controller (``simulate``'s), its f_c, dtau_max and k_stale overrides like any other: each run
    one call of the compiled ``hic_device_horizon``, or with ``metrics`` the same mapped calls of
    the device loop's metric horizon; with ``uncertain_plant`` the plant's inertia is its input too.
    """
    check_backend(backend)
    _check_on_divergence(on_divergence)
    if int(chunk) != chunk or chunk < 1:
        raise ValueError(f"chunk must be a positive whole number, got {chunk!r}")
    for i, b in enumerate(batch):
        if not isinstance(b, dict):
            raise ValueError(f"batch[{i}] must be a dict of overrides, got {type(b).__name__}")
    if not batch:
        raise ValueError("batch must hold at least one run")
    _check_metrics(metrics)
    preps = prepare_batch(scenario, jla, common, batch, uncertain_plant, metrics)
    config = preps[0].config
    given = t_settle  # None (not given) goes to the workers as such: each resolves it the same way
    # given: always checked
    t_settle = settle_time(t_settle, preps[0].N * float(preps[0].args["h"][0]), metrics)
    _check_tick_backend(preps[0], backend, metrics=metrics)
    if int(threads) != threads or threads < 1:
        raise ValueError(f"threads must be a positive whole number, got {threads!r}")
    if executor is not None:
        return _on_executor(executor, chunk, progress, scenario, list(batch), jla, backend,
                            uncertain_plant,
                            on_divergence, common, metrics, given, bool(lanes))
    raise_ = on_divergence == "raise"
    if metrics:
        return [m for a in _progress(range(0, len(preps), chunk), progress, f"{len(preps)} runs")
                for m in run_metrics_batch(preps[a:a + chunk], t_settle, backend, int(threads),
                                           map_size(chunk, int(threads)), raise_, bool(lanes))]
    tick = preps[0].sampling == "tick"
    fn = None if tick else horizon_function(config.N, backend, config.ctrl, config.plant,
                                            config.uncertain_plant,
                                            config.sampling, config.logs)
    if tick or fn.class_name() == "External":
        return _compiled_logs(preps, tick, chunk, progress, int(threads), raise_)
    return _interpreted_logs(preps, fn, chunk, progress, raise_)


def _interpreted_logs(preps: list, fn, chunk: int, show: bool, raise_: bool) -> list:
    """``simulate_batch``'s runs with their logs through the interpreted horizon ``fn``, mapped over
    each chunk, serially."""
    results = []
    for a in _progress(range(0, len(preps), chunk), show, f"{len(preps)} runs"):
        part = preps[a:a + chunk]
        mapped = fn.map(len(part), "serial")
        args = {k: np.hstack([np.reshape(p.args[k], (-1, 1)) if k != "noise" else p.args[k].T
                              for p in part])
                for k in part[0].args}
        out = {k: np.asarray(v).T.reshape(len(part), -1, v.size1()) for k,
               v in mapped.call(args).items()}
        for j, p in enumerate(part):
            cols = {k: v[j] for k, v in out.items()}
            results.append(finish(p, cols, "interpreted", raise_on_divergence=raise_))
    return results


def _compiled_logs(preps: list, tick: bool, chunk: int, show: bool, threads: int,
                   raise_: bool) -> list:
    """``simulate_batch``'s runs with their logs through the compiled library straight through
    ctypes (``hic_horizon``, or ``hic_device_horizon`` for ``sampling="tick"``), on ``threads``
    threads (``runtime.on_threads``, ``CFunction.thread_copy``: an instance with its own buffers a
    thread), nothing converted."""
    from hic_sym.sim.device import device_result

    base = compiled_c("hic_device_horizon" if tick else "hic_horizon", preps[0].config)

    def one(p):
        fn = base.thread_copy()  # this thread's own buffers
        if tick:
            return device_result(p, fn, raise_on_divergence=raise_)
        return finish(p, fn(copy=True, **p.args), "compiled", raise_on_divergence=raise_)

    return [r for a in _progress(range(0, len(preps), chunk), show, f"{len(preps)} runs")
            for r in on_threads(one, preps[a:a + chunk], threads)]


def _difference(p: PreparedRun, q: PreparedRun) -> str:
    """What makes two prepared runs need other generated code, in words."""
    out = [f"sampling {p.sampling!r} against {q.sampling!r}"] if p.sampling != q.sampling else []
    out += [f"T/h = {p.N} steps against {q.N}"] if p.N != q.N else []
    out += ["another controller arm (ctrl)"] if p.ctrl != q.ctrl else []
    if p.config.plant != q.config.plant:
        out += ["another plant (give uncertain_plant=True to vary its inertia)"]
    out += [f"logs {p.logs} against {q.logs}"] if p.logs != q.logs and p.sampling != "tick" else []
    return "; ".join(out) or "another build configuration"


def map_size(chunk: int, threads: int) -> int:
    """The runs a mapped call takes when chunks of ``chunk`` runs are split over ``threads``
    threads: a chunk's share of the threads, one size (one library) for a whole batch; a shorter
    chunk's runs beyond its whole maps run one call each (``sim.batch.run_metrics_batch``)."""
    return -(-chunk // threads)


def prepare_batch(scenario, jla, common: dict, batch, uncertain_plant: bool,
                  metrics: bool = False) -> list:
    """Each run of a batch prepared: the first one by ``prepare``, the others, when they override
    the same ``runs.VARYING`` fields as the first, by ``runs.vary`` on it (what varies, validated;
    the generated code kept), any other run by ``prepare``, and then a ValueError if it needs other
    generated code than the first (``batch[i]``: what differs, in words). The patients' effective
    masses (the step-size guard's) are evaluated in one call (``step_size.prime``)."""
    fix = _metric_overrides if metrics else dict
    keys = set(batch[0])
    fast = keys <= set(VARYING) and ("plant" not in keys or uncertain_plant)
    out = []
    for i, b in enumerate(batch):
        try:
            if i and fast and set(b) == keys:
                out.append(vary(out[0], b))
                continue
            out.append(prepare(scenario, jla, fix({**common, **b}), uncertain_plant))
        except ValueError as exc:
            raise ValueError(f"batch[{i}]: {exc}") if len(batch) > 1 else exc from None
        if i == 0 and fast and "plant" in keys and len(batch) > 1:
            prime([r.get("plant") for r in batch[1:]], out[0].args["s0"][:out[0].ctrl.n])
        elif i and (out[i].config != out[0].config or out[i].sampling != out[0].sampling):
            raise ValueError(
                f"batch[{i}] needs other generated code than batch[0] "
                f"({_difference(out[i], out[0])}): "
                "runs must share T/h, the controller's model, the plant and the sampling")
    return out


def _on_executor(executor, chunk: int, show: bool, scenario, batch: list, *args) -> list:
    """``simulate_batch``'s chunks on an executor (``_batch_chunk``), the results in batch order."""
    if not callable(getattr(executor, "submit", None)):
        raise ValueError(
            f"executor must be a concurrent.futures.Executor, got {type(executor).__name__}")
    futures = [executor.submit(_batch_chunk, scenario, batch[a:a + chunk], *args, chunk)
               for a in range(0, len(batch), chunk)]
    results = []
    for f in _progress(futures, show, f"{len(batch)} runs"):
        results.extend(f.result())
    return results


def _batch_chunk(scenario, batch, jla, backend, uncertain_plant, on_divergence, common,
                 metrics=False, t_settle=None, lanes=True, chunk=None) -> list:
    """One chunk of ``simulate_batch`` on an executor's worker: serial, one thread; ``chunk``, the
    batch's (a shorter last chunk runs on the same compiled metric map: one library a batch)."""
    return simulate_batch(scenario, batch, jla=jla, backend=backend,
                          uncertain_plant=uncertain_plant,
                          on_divergence=on_divergence, chunk=max(1, len(batch)) if chunk is None
                          else chunk, threads=1,
                          metrics=metrics, t_settle=t_settle, lanes=lanes, **common)


def _progress(items, show: bool, desc: str):
    """``items`` behind ``hic_sym.progress``'s bar if asked for (off when quiet)."""
    return progress(items, desc=desc, unit="chunk") if show else items

