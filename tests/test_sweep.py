"""Sweeps and Monte Carlo past one process: simulate_batch on an executor, the sweep spec, the
chunked and resumable Parquet dataset, a real Dask LocalCluster (bit-for-bit equal to the serial
sweep, a worker killed mid-sweep), and Sobol' indices."""

import concurrent.futures as cf
import dataclasses
import os
import signal
import threading
import time

import numpy as np
import pytest

import hic_sym
from hic_sym.cli import main
from hic_sym.studies import sweep


def _extra(module: str):
    """A module of the dask extra (distributed, pyarrow, SALib), or a skip of the one test that
    needs it: the tests of simulate_batch's executors and of the spec run without the extra."""
    return pytest.importorskip(module, reason="the dask extra is not installed")

SPEC = {"scenario": "hic", "chunk": 7, "seed": 11, "runs": 10,
        "fixed": {"W_v": 0.5},
        "grid": {"K_d": [1000.0, 3000.0]},
        "vary": {"K_e": {"dist": "loguniform", "low": 1e3, "high": 1e5},
                 "mass_scale": {"dist": "uniform", "low": 1.0, "high": 1.5}}}


def _table(path):
    return sweep.read_results(path)


def _equal_tables(a, b):
    assert set(a) == set(b)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


class ReversedExecutor(cf.Executor):
    """Runs the submitted tasks when asked for a result, the last submitted first: the chunks finish
    in the reverse of batch order."""

    def __init__(self):
        self.pending = []

    def submit(self, fn, *args, **kwargs):
        f = cf.Future()
        self.pending.append((f, fn, args, kwargs))
        return f

    def run_all(self):
        for f, fn, args, kwargs in reversed(self.pending):
            f.set_result(fn(*args, **kwargs))
        self.pending.clear()


def test_simulate_batch_on_an_executor_keeps_batch_order(monkeypatch):
    batch = [{"K_e": k} for k in (2e3, 5e3, 1e4, 2e4, 5e4)]
    serial = hic_sym.simulate_batch("hic", batch, chunk=2)
    ex = ReversedExecutor()
    # f.result() of the first chunk runs every task, the last submitted first
    orig = cf.Future.result

    def result(self, timeout=None):
        if not self.done():
            ex.run_all()
        return orig(self, timeout)

    monkeypatch.setattr(cf.Future, "result", result)
    out = hic_sym.simulate_batch("hic", batch, chunk=2, executor=ex)
    monkeypatch.undo()
    assert [r.scenario.wall.K_e for r in out] == [b["K_e"] for b in batch]
    for a, b in zip(serial, out):
        np.testing.assert_array_equal(a.q, b.q)
    with cf.ProcessPoolExecutor(2) as pool:
        out = hic_sym.simulate_batch("hic", batch, chunk=2, executor=pool)
    for a, b in zip(serial, out):
        np.testing.assert_array_equal(a.q, b.q)  # same compiled code, same inputs: bit for bit
    # each run equals simulate called alone
    np.testing.assert_array_equal(hic_sym.simulate("hic", K_e=2e4).q, out[3].q)


def test_simulate_batch_threads_equal_serial():
    batch = [{"W_v": (w,) * 3} for w in (0.1, 1.0, 20.0)]
    one, two = (hic_sym.simulate_batch("hic", batch, threads=t) for t in (1, 2))
    for a, b in zip(one, two):
        np.testing.assert_array_equal(a.q, b.q)
    with pytest.raises(ValueError, match="threads"):
        hic_sym.simulate_batch("hic", batch, threads=0)
    with pytest.raises(ValueError, match="executor"):
        hic_sym.simulate_batch("hic", batch, executor=object())


def test_rows_are_seeded_and_independent():
    spec = sweep.load_spec(SPEC)
    rows = spec.rows()
    assert len(rows) == spec.n_runs == 20 and [r["run"] for r in rows] == list(range(20))
    assert rows == sweep.load_spec(SPEC).rows()  # seeded
    # loguniform in [1e3, 1e5], uniform in [1, 1.5], the grid crossed with the draws
    K_e = np.array([r["K_e"] for r in rows])
    assert np.all((1e3 <= K_e) & (K_e <= 1e5))
    assert [r["K_d"] for r in rows] == [1000.0] * 10 + [3000.0] * 10
    other = sweep.load_spec({**SPEC, "seed": 12}).rows()
    assert other[0]["K_e"] != rows[0]["K_e"]


def test_sweep_rows_are_the_runs_of_simulate(tmp_path):
    """Two rows of the table against simulate called directly with the same overrides (the plant's
    masses and inertias scaled by hand here)."""
    _extra("pyarrow")
    spec = sweep.load_spec(SPEC)
    sweep.sweep(spec, tmp_path / "r.parquet")
    t = _table(tmp_path / "r.parquet")
    P = hic_sym.ArmParams.paper()
    for i in (0, 13):
        row = spec.rows()[i]
        s = row["mass_scale"]
        plant = dataclasses.replace(P, masses=tuple(m * s for m in P.masses),
                                    inertias=tuple(v * s for v in P.inertias))
        r = hic_sym.simulate("hic", W_v=(0.5,) * 3, K_d=(row["K_d"],) * 2, K_e=row["K_e"],
                             plant=plant)
        # the metrics written out from the logged columns, not with the functions that compute them:
        # HIC's position axis is X, its force axis Y, the force metric from t = 0.5 s; rel 1e-12:
        # the same sums in another order
        late = r.t >= 0.5
        assert t["tracking_mm"][i] == pytest.approx(np.abs(r.x[:, 0] - r.x_d[:, 0]).max() * 1e3,
                                                    rel=1e-12)
        assert t["force_err_N"][i] == pytest.approx(np.sqrt(
            np.mean((r.F_e[late, 1] - r.F_d[late, 1]) ** 2)), rel=1e-12)
        beyond = np.maximum(np.asarray(P.q_min) - r.q, r.q - np.asarray(P.q_max)).max()
        assert t["excursion_deg"][i] == pytest.approx(max(np.degrees(beyond), 0.0), rel=1e-12)
        assert t["peak_tau_Nm"][i] == pytest.approx(np.abs(r.tau).max(), rel=1e-12)
        assert t["faults"][i] == np.bitwise_or.reduce(r.fault)
        assert not t["diverged"][i]


def test_resume_skips_the_chunks_on_disk(tmp_path):
    _extra("pyarrow")
    out = tmp_path / "r.parquet"
    first = sweep.sweep(SPEC, out)
    assert first == {**first, "runs": 20, "chunks": 3, "skipped": 0, "written": 3}
    full = _table(out)
    (out / "chunk-000001.parquet").unlink()
    again = sweep.sweep(SPEC, out)
    assert again["skipped"] == 2 and again["written"] == 1
    _equal_tables(full, _table(out))
    with pytest.raises(sweep.SpecError, match="another spec"):
        sweep.sweep({**SPEC, "seed": 3}, out)


def test_results_of_other_code_are_not_resumed(tmp_path, monkeypatch):
    _extra("pyarrow")
    out = tmp_path / "r.parquet"
    sweep.sweep({**SPEC, "runs": 2}, out)
    # as if the generated code had changed
    monkeypatch.setattr(sweep, "code_hash", lambda: "0" * 64)
    with pytest.raises(sweep.SpecError, match="another version of hic_sym's code"):
        sweep.sweep({**SPEC, "runs": 2}, out)


def test_noise_and_divergence_columns(tmp_path):
    _extra("pyarrow")
    spec = {"scenario": "hic", "chunk": 4, "runs": 4, "seed": 2,
            "fixed": {"K_d": 100.0, "B_d": 10.0},
            "vary": {"K_e": {"dist": "uniform", "low": 1000.0, "high": 1000.0},
                     "noise_sigma": {"dist": "normal", "mean": 0.5, "sd": 0.2, "low": 0.0,
                                     "high": 1.0}}}
    sweep.sweep(spec, tmp_path / "d.parquet")
    t = _table(tmp_path / "d.parquet")
    # the soft wall with the soft impedance sinks the hand 5 cm in (notebook 00's example)
    assert t["diverged"].all() and all("p_max" in why for why in t["diverged_reason"])


@pytest.mark.parametrize("patch, message", [
    ({"fixed": {"W_q": 1.0}}, "unknown override 'W_q'"),
    ({"vary": {"K_e": {"dist": "gamma", "low": 1.0, "high": 2.0}}}, "unknown distribution 'gamma'"),
    ({"vary": {"K_e": {"dist": "uniform", "low": 5.0, "high": 2.0}}}, "low = 5 > high = 2"),
    ({"vary": {"K_e": {"dist": "loguniform", "low": 0.0, "high": 2.0}}}, "low > 0"),
    ({"vary": {"K_e": {"dist": "normal", "mean": 1.0, "sd": -1.0}}}, "sd must be positive"),
    ({"chunk": 0}, "chunk must be a whole number >= 1"),
    ({"vary": {"K_e": {"dist": "normal", "mean": 1e4, "sd": 1.0, "low": 5.0, "high": 5.0}}},
     "low < high"),
    ({"metrics": ["speed"]}, "unknown metric 'speed'"),
    ({"colour": "red"}, "unknown spec field 'colour'"),
    # simulate refuses K_e < 0
    ({"vary": {"K_e": {"dist": "uniform", "low": -5.0, "high": 2.0}}}, "K_e"),
    # named, not "None"
    ({"vary": {"K_e": {"dsit": "uniform", "low": 1.0, "high": 2.0}}}, "unknown field 'dsit'"),
    ({"vary": {"K_e": {"dist": "uniform", "low": 1.0, "high": 2.0, "sd": 3.0}}},
     "takes low and high, not sd"),
    ({"vary": {"T": {"dist": "uniform", "low": 1.0, "high": 2.0}}},
     "vary.T: T changes the generated code"),
    ({"fixed": {"logs": 1.0}}, "unknown override 'logs'"),
    ({"fixed": {"T": 2.0}, "grid": {"T": [1.0, 2.0]}}, "grid.T is also in fixed"),
    # 10 identical runs a point
    ({"vary": {}, "grid": {"K_e": [1e3, 1e4]}}, "runs = 10 repeats the [vary] draws"),
    # a run ending by the metrics' t_settle (0.5 s) has no window to average: refused before
    # _spec.json is written
    ({"fixed": {"T": 0.4}}, "T must be more than the metrics' t_settle = 0.5 s"),
    ({"grid": {"T": [0.3, 1.0]}}, "got T = 0.3 s"),  # a grid that crosses it: its short end
])
def test_bad_spec_is_refused_before_any_run(tmp_path, capsys, patch, message):
    with pytest.raises(sweep.SpecError, match=message.replace("(", r"\(").replace("[", r"\[")):
        sweep.load_spec({**SPEC, **patch})
    path = tmp_path / "bad.toml"
    import json

    spec = {**SPEC, **patch}
    lines = []
    for k, v in spec.items():
        if not isinstance(v, dict):
            lines.append(f"{k} = {json.dumps(v)}")
    for k, v in spec.items():
        if isinstance(v, dict) and k != "vary":
            lines += [f"[{k}]"] + [f"{a} = {json.dumps(b)}" for a, b in v.items()]
    for name, p in spec.get("vary", {}).items():
        lines += [f"[vary.{name}]"] + [f"{a} = {json.dumps(b)}" for a, b in p.items()]
    path.write_text("\n".join(lines) + "\n")
    out = tmp_path / "out.parquet"
    assert main(["sweep", str(path), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not out.exists()  # nothing half-written


def test_unreachable_scheduler_is_one_line(tmp_path, capsys):
    _extra("distributed")
    path = tmp_path / "s.toml"
    path.write_text(
        'scenario = "hic"\nruns = 2\n[vary.K_e]\ndist = "uniform"\nlow = 1e3\nhigh = 2e3\n')
    assert main(["sweep", str(path), "--out", str(tmp_path / "o.parquet"), "--scheduler",
                 "tcp://127.0.0.1:9", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert ("cannot reach the Dask scheduler at 'tcp://127.0.0.1:9'" in err
            and len(err.splitlines()) == 1)
    assert not (tmp_path / "o.parquet").exists()


# --- a real cluster
# ---------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def cluster():
    distributed = _extra("distributed")
    _extra("pyarrow")
    c = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                 dashboard_address=":0")
    client = distributed.Client(c)
    yield c, client
    client.close()
    c.close()


def test_cluster_sweep_equals_the_serial_one_bit_for_bit(tmp_path, cluster):
    _, client = cluster
    sweep.sweep(SPEC, tmp_path / "serial.parquet")
    sweep.sweep(SPEC, tmp_path / "cluster.parquet", executor=client)
    _equal_tables(_table(tmp_path / "serial.parquet"), _table(tmp_path / "cluster.parquet"))
    out = hic_sym.simulate_batch("hic", [{"K_e": 2e3}, {"K_e": 4e4}], chunk=1,
                                 executor=client.get_executor())
    np.testing.assert_array_equal(out[1].q, hic_sym.simulate("hic", K_e=4e4).q)


def test_a_worker_killed_mid_sweep_loses_and_duplicates_no_run(tmp_path, cluster):
    c, client = cluster
    spec = {**SPEC, "chunk": 10, "runs": 150}  # 300 runs, 30 chunks
    out = tmp_path / "killed.parquet"
    result = {}
    t = threading.Thread(target=lambda: result.update(sweep.sweep(spec, out, executor=client)))
    t.start()
    deadline = time.monotonic() + 120
    while len(list(out.glob("chunk-*.parquet"))) < 3 and time.monotonic() < deadline:
        time.sleep(0.05)
    pids = client.run(os.getpid)  # {worker address: pid}
    held = {a: keys for a, keys in client.processing().items() if keys and a in pids}
    on_disk_at_kill = len(list(out.glob("chunk-*.parquet")))
    victim = sorted(held)[0] if held else None
    assert victim is not None, (
        "no worker held a chunk when the kill was due: the test would kill an idle one")
    # the worker process dies mid-task; its nanny starts another
    os.kill(pids[victim], signal.SIGKILL)
    t.join(timeout=300)
    assert not t.is_alive() and result["written"] + result["skipped"] == 30
    assert on_disk_at_kill < 30  # killed mid-sweep
    assert len(list(out.glob("chunk-*.parquet"))) == 30 and not list(out.glob(".*.tmp"))
    killed = _table(out)
    np.testing.assert_array_equal(killed["run"], np.arange(300))  # every run once, none twice
    sweep.sweep(spec, tmp_path / "serial.parquet")
    _equal_tables(killed, _table(tmp_path / "serial.parquet"))


# --- sensitivity
# -----------------------------------------------------------------------------------

def test_sobol_indices_find_the_input_that_matters_and_the_one_that_does_not(tmp_path):
    """IC, no wall: the force limit F_max never acts (no contact), so its indices are exactly 0;
    W_v drives the tracking error, so it carries most of the variance."""
    _extra("SALib"), _extra("pyarrow")
    spec = {"scenario": "ic", "chunk": 64, "seed": 5, "metrics": ["tracking_mm"],
            "vary": {"W_v": {"dist": "loguniform", "low": 0.1, "high": 20.0},
                     "F_max": {"dist": "uniform", "low": 80.0, "high": 200.0}}}
    res = sweep.sensitivity(spec, tmp_path / "s.parquet", n=64)
    assert res.runs == 64 * (2 + 2)
    assert res.ST["tracking_mm"]["F_max"] == 0.0 and res.S1["tracking_mm"]["F_max"] == 0.0
    assert res.ST["tracking_mm"]["W_v"] > 0.9 and res.S1["tracking_mm"]["W_v"] > 0.8
    assert all(v >= 0 for v in res.ST_conf["tracking_mm"].values())
    with pytest.raises(sweep.SpecError, match="power of two"):
        sweep.sensitivity(spec, tmp_path / "t.parquet", n=100)


def test_the_shipped_example_spec_loads():
    from pathlib import Path

    spec = sweep.load_spec(Path(__file__).resolve().parents[1] / "examples"
                           / "hic_monte_carlo.toml")
    assert spec.n_runs == 10_000 and spec.uncertain_plant and spec.chunk == 250


def test_a_spec_sweeps_the_contact_loss_the_sensor_delay_and_the_tank(tmp_path):
    """A spec fixing the wall's t_loss and the tank and drawing the sensor's delay over 0..3
    steps: each row is simulate's run with the same overrides (rel 1e-12: the same sums in
    another order)."""
    from hic_sym.studies.analysis import max_tracking_error, rms_force_error

    _extra("pyarrow")
    path = tmp_path / "loss.toml"
    path.write_text(
        'scenario = "hic"\njla = true\nchunk = 2\nseed = 3\nruns = 5\nmetrics = ["tracking_mm", '
        '"force_err_N"]\n[fixed]\nt_loss = 2.0\ntank = 1\nE_t0 = 0.2\n[vary.F_delay]\ndist = '
        '"uniform"\nlow = 0.0\nhigh = 3.0\n')
    spec = sweep.load_spec(path)
    sweep.sweep(spec, tmp_path / "r.parquet")
    t = _table(tmp_path / "r.parquet")
    rows = spec.rows()
    # delays beyond one step drawn
    assert len(rows) == 5 and max(row["F_delay"] for row in rows) > 1.0
    for i, row in enumerate(rows):
        r = hic_sym.simulate("hic", t_loss=2.0, tank=1, E_t0=0.2, F_delay=row["F_delay"])
        assert t["tracking_mm"][i] == pytest.approx(max_tracking_error(r) * 1e3, rel=1e-12)
        assert t["force_err_N"][i] == pytest.approx(rms_force_error(r), rel=1e-12)


def test_runs_without_draws_repeat_the_sensor_noise():
    """With noise_sigma fixed and no [vary], runs = 3 is three noise realisations (each run's noise
    seeded by its index), not one run: three rows, and their force errors differ."""
    _extra("pyarrow")
    spec = sweep.load_spec({"scenario": "hic", "chunk": 3, "seed": 5, "runs": 3,
                            "fixed": {"noise_sigma": 2.0}})
    assert spec.n_runs == 3 and [r["run"] for r in spec.rows()] == [0, 1, 2]
    res = sweep.run_chunk(spec.as_dict(), 0, spec.rows()).to_pydict()
    assert len(set(res["force_err_N"])) == 3  # three different noise draws
