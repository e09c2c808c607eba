"""Studies past one machine: a sweep spec (TOML) of fixed and varied overrides, run in chunks on an
executor (serial in this process, a ``concurrent.futures`` executor, or a Dask ``Client``), written
chunk by chunk into a Parquet dataset that a rerun resumes; and Sobol' sensitivity indices (SALib).

A spec::

    scenario = "hic"          # "ic" or "hic"
    jla = true
    chunk = 100               # runs a task
    seed = 1                  # every random draw and every run's sensor noise derive from it
    runs = 1000               # random draws (per grid point, if there is a grid)
    metrics = ["tracking_mm", "force_err_N", "excursion_deg", "peak_tau_Nm", "faults", "diverged"]

    [fixed]                   # simulate's overrides for every run;
                              # a number for a vector gain fills it
    W_v = 0.1

    [grid]                    # crossed: every combination
    K_d = [1000, 3000]

    [vary.K_e]                # drawn: uniform (low, high), loguniform (low, high > 0),
    dist = "loguniform"       # normal (mean, sd, and optional low, high: truncated)
    low = 1e3
    high = 1e5

A ``[grid]`` may also cross ``T`` and ``h`` (``sweep_spec.GRAPH_INPUTS``, which change the generated
code): a chunk's rows are grouped by them, each group one compiled library. A chunk runs as one
mapped call of the generated metric horizon (``simulate_batch(..., metrics=True)``: the metrics
reduced in the loop, no logs; a shorter chunk or group, one call a run of the same library) and its
results are one Arrow record batch, written once as the chunk's Parquet file.

Besides simulate's overrides, two study inputs: ``mass_scale``, the patient's arm: every link's mass
and inertia about its centre of mass scaled by it in the plant (the controller keeps the nominal
model); and ``noise_sigma`` (N), white noise on the force sensor, seeded per run.

The output ``--out results.parquet`` is a directory (a Parquet dataset, as Dask and Spark write
them): ``_spec.json`` (the spec and its hash) and one ``chunk-NNNNNN.parquet`` per chunk, each
written to a temporary name and renamed, so a crashed or interrupted sweep leaves only whole chunks;
a rerun skips the chunks on disk (and refuses a folder written from another spec or by another
version of the code, whose results would be stale). Read it with
``pyarrow.parquet.read_table(path)``. Each row: ``run``, ``chunk``, the varied inputs, and the
metrics (``tracking_mm``: the tracking metric, ``analysis.max_tracking_error``, mm; ``force_err_N``:
the force metric, ``analysis.rms_force_error`` from t = 0.5 s, N; ``excursion_deg``:
``analysis.worst_excursion``; ``peak_tau_Nm``: max ``|tau_i|``; ``faults``: the OR of the safety
layer's bits); ``diverged`` and ``diverged_reason`` for a run stopped by the simulator's divergence
checks (its metrics are then those of the run up to the horizon).
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hic_sym.studies.spec import (  # noqa: F401 (API)
    load_spec,
    overrides_of_row,
    overrides_of_rows,
)
from hic_sym.studies.sweep_spec import GRAPH_INPUTS, SpecError, SweepSpec  # noqa: F401 (API)

__all__ = ["run_chunk", "code_hash", "sweep", "read_results", "local_cluster", "connect",
           "SensitivityResult", "sensitivity"]


def _metrics(results, names) -> dict:
    """The requested metric columns of a chunk's runs (``sim.batch.RunMetrics``, reduced in the
    generated loop by the package's one definition of each, ``sim.metrics``): ``tracking_mm`` is the
    tracking metric (``analysis.max_tracking_error``, in mm) and ``force_err_N`` the force metric
    (``analysis.rms_force_error`` from t = 0.5 s, in N; NaN without a force-controlled axis)."""
    col = {"tracking_mm": lambda m: m.tracking * 1e3, "force_err_N": lambda m: m.force_rms,
           "excursion_deg": lambda m: m.excursion, "peak_tau_Nm": lambda m: m.peak_tau}
    out = {k: np.array([f(m) for m in results], dtype=float) for k, f in col.items() if k in names}
    if "faults" in names:
        out["faults"] = np.array([m.faults for m in results], dtype=np.int64)
    if "diverged" in names:
        out["diverged"] = np.array([m.diverged is not None for m in results], dtype=bool)
        out["diverged_reason"] = [m.diverged or "" for m in results]
    return out


def _groups(rows: list[dict]) -> list[list[int]]:
    """The rows grouped by the inputs that change the generated code (the horizon:
    ``GRAPH_INPUTS``), so that each group is one compiled batch; in row order within a group."""
    groups: dict = {}
    for i, row in enumerate(rows):
        groups.setdefault(tuple(row.get(k) for k in GRAPH_INPUTS), []).append(i)
    return list(groups.values())


def run_chunk(spec_dict: dict, chunk: int, rows: list[dict]):
    """Run one chunk's rows (on a worker) and return its results as one Arrow record batch: ``run``,
    the varied inputs, ``chunk`` and the metrics. Each group of rows that shares the generated code
    (``_groups``) runs on one library of the metric horizon (``simulate_batch(..., metrics=True)``:
    a whole chunk one mapped call, a shorter group one call a run), the per-run Python being the
    run's overrides alone."""
    from hic_sym.sim.simulate import simulate_batch

    pa, _ = _pyarrow()
    spec = load_spec(spec_dict, check=False)  # checked where the sweep started
    results = [None] * len(rows)
    for group in _groups(rows):
        batch = overrides_of_rows(spec, [rows[i] for i in group])
        done = simulate_batch(spec.run_scenario, batch, jla=spec.jla,
                              uncertain_plant=spec.uncertain_plant,
                              on_divergence="keep", chunk=spec.chunk, threads=1, metrics=True)
        for i, m in zip(group, done):
            results[i] = m
    cols = {k: np.array([row[k] for row in rows]) for k in rows[0]}
    cols["chunk"] = np.full(len(rows), chunk, dtype=np.int64)
    cols.update(_metrics(results, spec.metrics))
    return pa.record_batch({k: pa.array(v) for k, v in cols.items()})


def _chunk_path(out: Path, i: int) -> Path:
    return out / f"chunk-{i:06d}.parquet"


def _pyarrow():
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise ImportError(
            'the sweep\'s Parquet tables need pyarrow: pip install -e ".[dask]"') from None
    return pa, pq


def _write_chunk(out: Path, i: int, batch) -> None:
    """One chunk's record batch as its Parquet file, written once (a temporary name, then
    renamed)."""
    pa, pq = _pyarrow()

    path = _chunk_path(out, i)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    pq.write_table(pa.Table.from_batches([batch]), tmp)
    os.replace(tmp, path)


def code_hash() -> str:
    """What the results depend on besides the spec: the generated code's source hash (the graph
    modules, CasADi's version) and the modules that compute the metrics."""
    from hic_sym.codegen import build as codegen

    here = Path(__file__).parents[1]  # the package's root
    parts = [codegen.source_hash(codegen.BuildConfig())] + [
        hashlib.sha256((here / f"{m}.py").read_bytes()).hexdigest()
        for m in ("studies/sweep", "studies/analysis", "sim/runs", "sim/simulate", "sim/metrics",
                  "sim/batch")]
    return hashlib.sha256("".join(parts).encode()).hexdigest()


def _prepare_out(spec: SweepSpec, out: Path, unit) -> None:
    marker = out / "_spec.json"
    record = {"spec": spec.as_dict(), "hash": spec.digest(), "code": code_hash(),
              "unit": None if unit is None else hashlib.sha256(
        np.ascontiguousarray(unit).tobytes()).hexdigest()}
    if out.exists() and not out.is_dir():
        raise SpecError(f"--out {str(out)!r} exists and is not a Parquet dataset directory")
    if marker.exists():
        old = json.loads(marker.read_text())
        if old.get("hash") != record["hash"] or old.get("unit") != record["unit"]:
            raise SpecError(
                f"{str(out)!r} holds the results of another spec (hash "
                f"{old.get('hash', '?')[:12]}); "
                "use another --out or delete it")
        if old.get("code") != record["code"]:
            raise SpecError(
                f"{str(out)!r} was written by another version of hic_sym's "
                f"code (its results would be "
                "stale); use another --out or delete it")
        return
    if out.exists() and any(out.iterdir()):
        raise SpecError(f"{str(out)!r} is not empty and holds no sweep; use another --out")
    try:
        out.mkdir(parents=True, exist_ok=True)
        tmp = out / f"._spec.json.{os.getpid()}.tmp"
        tmp.write_text(json.dumps(record, indent=1) + "\n")
        os.replace(tmp, marker)
    except OSError as exc:
        raise SpecError(f"cannot write {str(out)!r}: {exc.strerror}") from None


def sweep(spec, out, executor=None, progress: bool = False, unit: np.ndarray | None = None) -> dict:
    """Run a sweep into the Parquet dataset ``out`` (a directory), resuming: chunks already on disk
    are skipped. ``executor``: None (this process), a ``concurrent.futures.Executor`` or a Dask
    ``distributed.Client`` (its futures are retried on another worker if one is lost). Returns
    {"runs", "chunks", "skipped", "written", "out"}. ``unit``: points in [0, 1) for the varied
    inputs instead of random draws (``sensitivity`` passes a Sobol' sample)."""
    spec = load_spec(spec)
    out = Path(out)
    rows = spec.rows(unit)
    chunks = [rows[a:a + spec.chunk] for a in range(0, len(rows), spec.chunk)]
    _prepare_out(spec, out, unit)
    todo = [i for i in range(len(chunks)) if not _chunk_path(out, i).exists()]
    spec_dict = spec.as_dict()
    bar = None
    if progress:
        from hic_sym.progress import progress as bar_of

        bar = bar_of(total=len(rows), desc=f"sweep: {len(rows)} runs", unit="run")
        bar.update(sum(len(chunks[i]) for i in range(len(chunks)) if i not in set(todo)))
    tasks = [(i, spec_dict, chunks[i]) for i in todo]
    done = (((i, run_chunk(d, i, rows)) for i, d, rows in tasks) if executor is None
            else _completed(executor, tasks))
    written = 0
    try:
        for i, cols in done:
            _write_chunk(out, i, cols)
            written += 1
            if bar is not None:
                bar.update(len(chunks[i]))
    finally:
        if bar is not None:
            bar.close()
    return {"runs": len(rows), "chunks": len(chunks), "skipped": len(chunks) - len(todo),
            "written": written,
            "out": out}


def _completed(executor, tasks):
    """(chunk index, columns) as the chunks finish, on a Dask Client or any Executor."""
    try:
        from distributed import Client, as_completed
    except ImportError:
        Client = None
    if Client is not None and isinstance(executor, Client):
        futures = {executor.submit(run_chunk, d, i, rows, pure=False): i for i, d, rows in tasks}
        for f in as_completed(futures):
            yield futures[f], f.result()
        return
    import concurrent.futures as cf

    futures = {executor.submit(run_chunk, d, i, rows): i for i, d, rows in tasks}
    for f in cf.as_completed(futures):
        yield futures[f], f.result()


def read_results(out) -> dict:
    """The sweep's table as numpy columns, sorted by run."""
    pa, pq = _pyarrow()
    files = sorted(Path(out).glob("chunk-*.parquet"))
    if not files:
        raise ValueError(f"no sweep results in {str(out)!r}")

    table = pa.concat_tables([pq.read_table(f) for f in files])
    cols = {k: table.column(k).to_numpy(zero_copy_only=False) for k in table.column_names}
    order = np.argsort(cols["run"], kind="stable")
    return {k: v[order] for k, v in cols.items()}


# --- Dask
# -------------------------------------------------------------------------------------------

def _need_dask():
    try:
        import distributed
    except ImportError:
        raise ImportError('Dask is not installed: pip install -e ".[dask]" '
                          '(or pip install "dask[distributed]")') from None
    return distributed


def local_cluster(n_workers: int):
    """A ``distributed.LocalCluster`` of ``n_workers`` processes, one thread each, and its
    Client."""
    distributed = _need_dask()
    if int(n_workers) != n_workers or n_workers < 1:
        raise ValueError(
            f"--local-cluster must be a positive whole number of workers, got {n_workers!r}")
    cluster = distributed.LocalCluster(n_workers=int(n_workers), threads_per_worker=1,
                                       processes=True,
                                       dashboard_address=":0")
    try:
        return cluster, distributed.Client(cluster)
    except BaseException:
        cluster.close()  # not left running behind the error
        raise


def connect(address: str, timeout: float = 10.0):
    """A Client of the scheduler at ``address``; ValueError (one line) if it cannot be reached."""
    distributed = _need_dask()
    try:
        return distributed.Client(address, timeout=timeout)
    except (OSError, TimeoutError) as exc:
        raise ValueError(
            f"cannot reach the Dask scheduler at {address!r}: {str(exc).splitlines()[0]}") from None


# --- sensitivity
# ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class SensitivityResult:
    """Sobol' indices of each metric over the varied inputs: first order S1 and total order ST with
    their 95 % confidence half-widths; ``replaced``: runs whose metric was not finite (a diverged
    run), set to the largest finite value before the analysis."""

    inputs: tuple[str, ...]
    metrics: tuple[str, ...]
    S1: dict[str, dict[str, float]]  # {metric: {input: index}}
    S1_conf: dict[str, dict[str, float]]
    ST: dict[str, dict[str, float]]
    ST_conf: dict[str, dict[str, float]]
    runs: int
    replaced: dict[str, int]  # {metric: runs replaced}


def sensitivity(spec, out, n: int = 256, executor=None, progress: bool = False,
                log10: bool = False) -> SensitivityResult:
    """Sobol' indices (SALib: Saltelli's sampling, scrambled Sobol' sequence seeded by the spec's
    seed, n (D + 2) runs for D varied inputs, no second order) of each of the spec's metrics, the
    runs made by ``sweep`` into ``out`` (so a rerun resumes). ``log10``: the indices of log10(metric
    + 1e-3) instead, for metrics whose few large values would otherwise dominate the variance."""
    try:
        from SALib.analyze import sobol as sobol_analyze
        from SALib.sample import sobol as sobol_sample
    except ImportError:
        raise ImportError('Sobol\' indices need SALib: pip install -e ".[dask]"') from None

    spec = load_spec(spec)
    if not spec.vary or spec.grid:
        raise SpecError("a sensitivity spec needs [vary] inputs and no [grid]")
    if int(n) != n or n < 2 or (int(n) & (int(n) - 1)):
        raise SpecError(f"n must be a power of two >= 2 (Sobol' sequence), got {n!r}")
    names = tuple(v.name for v in spec.vary)
    problem = {"num_vars": len(names), "names": list(names), "bounds": [[0.0, 1.0]] * len(names)}
    unit = sobol_sample.sample(problem, int(n), calc_second_order=False, seed=spec.seed)
    unit = np.clip(unit, 0.0, np.nextafter(1.0, 0.0))
    sweep(spec, out, executor=executor, progress=progress, unit=unit)
    cols = read_results(out)
    metrics = tuple(m for m in spec.metrics if m in ("tracking_mm", "force_err_N", "excursion_deg",
                                                     "peak_tau_Nm"))
    S1, S1c, ST, STc, replaced = {}, {}, {}, {}, {}
    for m in metrics:
        y = np.asarray(cols[m], dtype=float)
        bad = ~np.isfinite(y)
        replaced[m] = int(bad.sum())
        if bad.all():
            continue
        y = np.where(bad, np.nanmax(np.where(bad, np.nan, y)), y)
        if log10:
            y = np.log10(y + 1e-3)
        res = sobol_analyze.analyze(problem, y, calc_second_order=False, seed=spec.seed)
        S1[m], S1c[m] = dict(zip(names, res["S1"])), dict(zip(names, res["S1_conf"]))
        ST[m], STc[m] = dict(zip(names, res["ST"])), dict(zip(names, res["ST_conf"]))
    return SensitivityResult(names, metrics, S1, S1c, ST, STc, len(unit), replaced)

