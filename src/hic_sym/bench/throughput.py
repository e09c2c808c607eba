"""Study throughput against the C floor, measured side by side in one run: the sweep's runs a second
(the 4-s HIC Monte Carlo in this process and on local Dask clusters, each table checked equal to the
serial one: a difference raises; only a missing Dask skips), the 10,000-run Monte Carlo of
``examples/hic_monte_carlo.toml`` on a 2-worker cluster, and the robust tuning's cost and gradient
over N plants as one mapped call on the available threads. The C floor (``floor.floor_program``)
runs between the measurements, so that each is compared with the floor under the same load."""

from __future__ import annotations

import os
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
        self.run = None if missing_compiler() else stack.enter_context(
            floor_program(_FLOOR_REPEATS))[0]

    def sample(self) -> None:
        if self.run is not None:
            self.rates.append(1.0 / self.run()[0])

    @property
    def rate(self) -> float:
        return statistics.median(self.rates) if self.rates else float("nan")


def _samples(rates) -> str:
    """The C floor's samples, as a table cell's note: how many, and their range (runs/s)."""
    rates = [r for r in rates if np.isfinite(r)]
    if len(rates) <= 1:
        return ""
    return f" (the median of {len(rates)} samples, {min(rates):.0f} to {max(rates):.0f})"


def _timed_sweep(spec, out: Path, executor=None) -> float:
    t0 = time.perf_counter()
    sweep.sweep(spec, out, executor=executor)
    return time.perf_counter() - t0


def sweep_throughput(runs: int = 2400, rounds: int = 3) -> dict:
    """Runs a second of the 4-s HIC Monte Carlo (patient mass, wall, sensor noise, W_v): in this
    process without Dask, and on local Dask clusters of 1 and 2 worker processes (one thread each).
    They run side by side in ``rounds`` rounds of ``runs / rounds`` runs (the round's seed): each
    round this process, then a 1-worker cluster and a 2-worker one (the next round the other way
    round), each started and warmed up (the library loaded on every worker; not timed) for its round
    and closed after it, the C floor's rate sampled before the first round and after each; each
    round's tables are checked equal to this process's. Returns the rates over all rounds (runs/s:
    ``serial``, ``1``, ``2``, ``floor`` the median of the samples, ``floor_samples``) and each
    round's (``per_round``: its floor the mean of the samples around it), on which the bars are
    decided: a slower phase of a shared machine then weighs on one round's ratios, not on the whole
    measurement."""
    import contextlib

    per = max(1, int(runs) // int(rounds))
    out: dict = {"runs": per * int(rounds), "rounds": int(rounds), "load": [_load()],
                 "per_round": []}
    with tempfile.TemporaryDirectory() as tmp, contextlib.ExitStack() as stack:
        tmp = Path(tmp)
        floor = _Floor(stack)
        # built, loaded
        sweep.sweep(sweep.load_spec({**SWEEP_SPEC, "runs": 200, "seed": 0}), tmp / "warm")
        try:
            import distributed  # noqa: F401
        except ImportError:
            out["skip"] = 'Dask is not installed (pip install -e ".[dask]")'
        workers = () if "skip" in out else (1, 2)
        total = dict.fromkeys(("serial", *workers), 0.0)
        floor.sample()
        for i in range(int(rounds)):
            spec = sweep.load_spec({**SWEEP_SPEC, "runs": per, "seed": i + 1})
            times = {"serial": _timed_sweep(spec, tmp / f"serial{i}")}
            reference = sweep.read_results(tmp / f"serial{i}")
            # one cluster at a time, started and warmed
            for n in (workers if i % 2 == 0 else workers[::-1]):
                # up (not timed) for its round; 1 then 2 workers, the next round 2 then 1, so that a
                # drift of the machine's speed within rounds does not always favour the same one
                cluster, client = sweep.local_cluster(n)
                try:
                    client.wait_for_workers(n)
                    warm = sweep.load_spec({**SWEEP_SPEC, "runs": 200 * n, "seed": 0})
                    sweep.sweep(warm, tmp / f"warm{n}_{i}", executor=client)
                    times[n] = _timed_sweep(spec, tmp / f"dask{n}_{i}", client)
                finally:
                    client.close()
                    cluster.close()
                got = sweep.read_results(tmp / f"dask{n}_{i}")
                for k in reference:
                    if not np.array_equal(reference[k], got[k]):
                        raise AssertionError(
                            f"the {n}-worker sweep differs from the serial one in {k} (round {i})")
            floor.sample()
            # the samples before and after this round (none without a compiler)
            around = floor.rates[-2:]
            out["per_round"].append({k: per / t for k, t in times.items()}
                                    | {"floor": statistics.mean(around) if around
                                       else float("nan")})
            for k, t in times.items():
                total[k] += t
        out.update({k: out["runs"] / t for k, t in total.items()})
        out["floor"], out["floor_samples"] = floor.rate, floor.rates
    out["load"].append(_load())
    return out


def _round_ratios(t: dict, top, bottom) -> list[float]:
    """Each round's ratio of the rate ``top`` to ``bottom`` (keys of ``sweep_throughput``'s
    rounds)."""
    return [r[top] / r[bottom] for r in t["per_round"]]


def sweep_throughput_table(quick: bool = False) -> list[str]:
    """``sweep_throughput`` (600 runs in 3 rounds with ``quick``, else 2400 in 3: 8 chunks a round)
    as Markdown lines."""
    t = sweep_throughput(600) if quick else sweep_throughput()
    floor = t["floor"]

    def share(rate):
        # the bar is 85 %: not rounded to it
        return f"{100 * rate / floor:.1f} %" if np.isfinite(floor) else "no compiler"

    lines = [
        f"Sweep throughput, the 4-s HIC Monte Carlo (bench.SWEEP_SPEC), {t['runs']} runs in "
        f"{t['rounds']} rounds (each round this process, then 1 and 2 Dask workers, their order "
        "alternating), chunks of 100 (one mapped call of the generated metric horizon each), each "
        f"table checked equal to the serial one; the C floor ({_FLOOR_REPEATS} calls of the "
        "generated horizon from C) timed between the rounds (bars: one worker at least 85 % of the "
        f"floor, two at least 1.8x one); the machine's load average {t['load'][0]:.1f} before, "
        f"{t['load'][1]:.1f} after, on {os.cpu_count()} cores:", "",
        "| executor (over all rounds) | runs/s | of the C floor (1 core) | ratio to 1 worker |",
        "| --- | ---: | ---: | ---: |",
        f"| the C floor, one core{_samples(t['floor_samples'])} | {floor:.0f} | | |",
        f"| this process, no Dask (1 thread) | {t['serial']:.0f} | {share(t['serial'])} | |"]
    if "skip" in t:
        return lines + [f"| Dask | skipped: {t['skip']} | | |"]
    for n in (1, 2):
        lines.append(
            f"| Dask LocalCluster, {n} worker{'s' if n > 1 else ''} | {t[n]:.0f} | "
            f"{share(t[n] / n)}{' a worker' if n > 1 else ''} | {t[n] / t[1]:.3f} |")
    one, two = _round_ratios(t, 1, "floor"), _round_ratios(t, 2, 1)
    if np.isfinite(floor):
        one_met = verdict(statistics.median(one), 0.85, False, floor_samples=t["floor_samples"])
        two_met = verdict(statistics.median(two), 1.8, False, floor_samples=t["floor_samples"])
        lines += ["", "Round by round: one worker / the floor "
                  f"{', '.join(f'{x:.3f}' for x in one)} (median {statistics.median(one):.3f}); "
                      "two workers / one "
                  f"{', '.join(f'{x:.3f}' for x in two)} (median {statistics.median(two):.3f}).",
                  "",
                  "Bars, decided on the unrounded medians of the rounds (the table's columns are "
                  "over all rounds; both flagged on the C floor's samples): one worker "
                  f"{100 * statistics.median(one):.1f} %, at least 85 % of the floor: {one_met}; "
                  f"two workers {statistics.median(two):.3f}x one, at least 1.8x: {two_met}."]
    per_core_hour = t[1] * 3600
    lines += ["",
              f"At {t[1]:.0f} runs/s a worker: {per_core_hour:,.0f} runs an hour a core; a "
              f"10^6-run study takes {1e6 / t[1] / 60:.0f} min on 1 worker, "
              f"{1e6 / t[1] / 60 / 8:.1f} min on 8, {1e6 / t[1] / 60 / 64:.1f} min on 64 "
              f"(assuming the workers scale linearly; measured on 2: {t[2] / t[1]:.2f}x one)."]
    return lines


def monte_carlo(runs: int | None = None, workers: int = 2) -> dict:
    """The Monte Carlo of ``examples/hic_monte_carlo.toml`` (``runs`` of them, default the file's
    10,000) on a local cluster of ``workers`` processes: the cluster's start, a warm-up (two chunks
    a worker: each loads, or the first builds, the compiled chunk), the timed sweep (s), and the C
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
        for _ in range(3):
            floor.sample()
        t0 = time.perf_counter()
        cluster, client = sweep.local_cluster(workers)
        try:
            client.wait_for_workers(workers)
            out["start"] = time.perf_counter() - t0
            warm = sweep.load_spec({**base, "runs": 2 * workers * spec.chunk,
                                    "seed": base["seed"] + 1})
            out["warm"] = _timed_sweep(warm, tmp / "warm", client)
            out["sweep"] = _timed_sweep(spec, tmp / "mc", client)
        finally:
            client.close()
            cluster.close()
        for _ in range(3):
            floor.sample()
        out["floor"], out["floor_samples"] = floor.rate, floor.rates
    out["load"].append(_load())
    out["bound"] = 1.25 * out["runs"] / (workers * out["floor"])
    return out


def monte_carlo_table(quick: bool = False) -> list[str]:
    """``monte_carlo`` (2,000 of the example's runs with ``quick``, else its 10,000) as Markdown
    lines."""
    m = monte_carlo(2000 if quick else None)
    head = "The Monte Carlo of examples/hic_monte_carlo.toml on a 2-worker Dask LocalCluster"
    if "skip" in m:
        return [f"{head}: skipped: {m['skip']}"]
    ideal = m["runs"] / (m["workers"] * m["floor"])
    return [
        f"{head}, {m['runs']:,} runs in chunks of {m['chunk']} (bar: at most 1.25x "
        f"runs / (2 x the C floor's "
        f"rate), plus the cluster's start); the machine's load average {m['load'][0]:.1f} before, "
        f"{m['load'][1]:.1f} after, on {os.cpu_count()} cores:", "",
            "| step | time | / (runs / (2 x floor)) |", "| --- | ---: | ---: |",
            f"| the cluster's start (2 processes) | {format_seconds(m['start'])} | |",
            f"| warm-up: 2 chunks a worker (load, or build once, the compiled chunk) | "
            f"{format_seconds(m['warm'])} | |",
            f"| the sweep, {m['runs']:,} runs | {format_seconds(m['sweep'])} | "
            f"{m['sweep'] / ideal:.3f} |",
            f"| runs / (2 x floor), the floor at {m['floor']:.0f} "
            f"runs/s{_samples(m['floor_samples'])} | {format_seconds(ideal)} | 1.00 |",
            f"| the bar, 1.25x that | {format_seconds(m['bound'])} | 1.25 |",
            "", "Bar, decided on the unrounded value: "
            f"{verdict(m['sweep'], m['bound'], at_most=True, floor_samples=m['floor_samples'])}."]


def robust_scaling(counts=(1, 2, 4, 8, 16, 32), repeats: int = 3, rounds: int = 7) -> dict:
    """The robust tuning's cost and gradient (``studies.cost.Evaluator.grad``) over N plants of
    ``sample_plants`` (seed 1) as one mapped call on the available threads, for each N in
    ``counts``: the median of ``repeats`` calls (s), against N times one plant's. Then ``rounds``
    rounds of one call with one plant and one with the most plants, side by side (``"pairs"``:
    each round's ratio of the most plants' time to that many times one plant's; ``"pair_one"``:
    the one-plant times), so that the bar is decided on ratios whose two times were taken seconds
    apart."""
    from hic_sym.arm.model import inertial_vector
    from hic_sym.arm.params import ArmParams
    from hic_sym.sim.runs import prepare
    from hic_sym.studies import cost

    run = prepare("hic", True, {}, uncertain_plant=True)
    plants = np.array([inertial_vector(p) for p in cost.sample_plants(ArmParams.paper(),
            max(counts), 1)])
    theta = cost.theta_of(run.args)
    out = {"threads": cost.available_threads(), "times": {}, "cpu": {}, "load": [_load()]}
    evaluators = {}
    for N in counts:
        ev = evaluators[N] = cost.Evaluator(run, 0.5, cost.DEFAULT_WEIGHTS, plants[:N])
        ev.grad(theta)  # loaded, its buffers touched
        times, cpu = [], []
        for _ in range(int(repeats)):
            t0, c0 = time.perf_counter(), time.process_time()
            ev.grad(theta)
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        out["times"][N], out["cpu"][N] = statistics.median(times), statistics.median(cpu)
    most = max(counts)
    out["most"], out["pairs"], out["pair_one"] = most, [], []
    if 1 in evaluators and most > 1:
        for _ in range(int(rounds)):
            pair = {}
            for N in (1, most):
                t0 = time.perf_counter()
                evaluators[N].grad(theta)
                pair[N] = time.perf_counter() - t0
            out["pairs"].append(pair[most] / (most * pair[1]))
            out["pair_one"].append(pair[1])
    out["load"].append(_load())
    return out


def robust_scaling_table(quick: bool = False) -> list[str]:
    """``robust_scaling`` (N = 1, 8, 32 with ``quick``) as Markdown lines."""
    r = robust_scaling((1, 8, 32) if quick else (1, 2, 4, 8, 16, 32))
    one = r["times"][1]
    lines = [
        f"Robust tuning: the cost and its AD gradient (hic_tune_grad) over N "
        f"plants as one mapped call on "
        f"{r['threads']} threads (bar: 32 plants at most 0.6x 32 times one "
        f"plant's); CPU / wall: the "
        "process's CPU time over the wall time (the threads that ran at "
        "once, on a shared machine):", "",
             "| plants N | cost + gradient | per plant | / (N x one plant's) | CPU / wall |",
             "| ---: | ---: | ---: | ---: | ---: |"]
    for N, t in r["times"].items():
        lines.append(
            f"| {N} | {format_seconds(t)} | {format_seconds(t / N)} | {t / (N * one):.3f} | "
            f"{r['cpu'][N] / t:.2f} |")
    if r["pairs"]:
        ratios = ", ".join(f"{x:.3f}" for x in r["pairs"])
        lines += ["",
                  f"Side by side, {len(r['pairs'])} rounds of one call with 1 plant then one with "
                  f"{r['most']}, each "
                  f"round's {r['most']}-plant time over {r['most']} times its 1-plant time: "
                  f"{ratios} (median {statistics.median(r['pairs']):.3f}); the 1-plant call took "
                  f"{format_seconds(min(r['pair_one']))} to "
                  f"{format_seconds(max(r['pair_one']))}; the machine's load average "
                  f"{r['load'][0]:.1f} before, "
                  f"{r['load'][1]:.1f} after, on {os.cpu_count()} cores."]
    if r["most"] == 32 and r["pairs"]:
        word = verdict(statistics.median(r["pairs"]), 0.6, at_most=True,
                       floor_samples=[one, *r["pair_one"]],
                       samples_of="one plant's call")
        lines += ["",
                  f"Bar, decided on the unrounded median of the rounds (not the table's column, "
                  f"whose two times "
                  f"were taken seconds apart): {statistics.median(r['pairs']):.3f}, "
                  f"at most 0.6: {word}."]
    return lines
