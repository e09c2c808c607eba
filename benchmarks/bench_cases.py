"""pytest-benchmark wrappers of hic_sym.bench's cases: each times its case, then checks its result
against the reference. Under the project's default options (--benchmark-disable) each runs once."""

import pytest

from hic_sym import bench

# the peers come with the 'dev' and 'bench' extras; without them their cases are skipped, with the
# reason
CASES = bench.cases("hic", True, peers=True) + [
    c for c in bench.cases("ic", True, peers=False, python_loops=False, tuning=False) if c.group
    == "horizon"]


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_bench(benchmark, case):
    if case.skip:
        pytest.skip(case.skip)
    benchmark.group = case.group
    result = benchmark(case.fn)
    case.check(result)


def test_numpy_controller_matches_ours():
    """The numpy port the peers use is the same law (checked at states of a real run)."""
    import numpy as np

    import hic_sym
    from hic_sym.bench.oracle import NumpyController
    from hic_sym.control.gains import ControllerGains

    p = hic_sym.ArmParams.paper()
    model = hic_sym.ArmModel(p)
    r = hic_sym.simulate("hic")
    for jla in (0.0, 1.0):
        gains = ControllerGains(S=(1.0, 0.0), jla=jla)
        npc = NumpyController(p, gains)
        ours = hic_sym.controller("interpreted")
        for k in range(0, 4001, 400):
            q, dq = r.q[k], r.dq[k]
            x_d, F_d, F_e = r.x_d[k], r.F_d[k], r.F_e[k]
            args = dict(q=q, dq=dq, x_d=x_d, dx_d=[0.1, 0.0], ddx_d=[0.0, 0.2], F_d=F_d, F_e=F_e)
            tau, _ = npc(q, dq, np.asarray(x_d), np.array([0.1, 0.0]), np.array([0.0, 0.2]),
                         np.asarray(F_d),
                         np.asarray(F_e), np.array(model.M(q)), np.array(model.bias(q, dq)).ravel())
            ref = np.array(ours.call({**args, "S": [1, 0], "jla": jla})["tau"]).ravel()
            # same law, different operation order: rounding only (torques up to ~20 N m)
            np.testing.assert_allclose(tau, ref, rtol=1e-10, atol=1e-10)


def test_op_counts(benchmark):
    """Operation counts (n_instructions after cse): the packed horizon body is the one-step
    Function less the parameter-only parts (hoisted, computed once) plus its bookkeeping; no logs
    is fewer."""
    ops = benchmark(bench.op_counts)
    print(ops)
    assert 0 < ops["controller"] < ops["one step"]
    for label in ("", ", sampling='zoh'"):
        step, body = ops[f"one step{label}"], ops[f"full-horizon body per step{label}"]
        hoisted = ops[f"parameter-only parts{label}, once per horizon"]
        assert ops[f"one step{label}, no logs"] < step
        # hoisting removes work from the body (it reads the hoisted values as inputs instead)
        assert body < step < body + hoisted
    # the held controller runs once a step instead of four times
    assert ops["one step, sampling='zoh'"] < 0.6 * ops["one step"]
    for name in ("Phi", "fault", "E"):
        assert ops[f"part: log {name} (computed only when asked)"] > 0


@pytest.mark.parametrize("case", [c for c in CASES if c.skip is None and (
    c.group in ("controller", "step") or c.group == "horizon" and "Python" not in c.name)],
    ids=lambda c: c.name)
def test_bench_check_fails_on_a_perturbed_result(case):
    """The deviation column means something: each check rejects its own result moved by more than
    its tolerance (1e-7 relative, well above the 1e-9 to 1e-12 tolerances and below any real
    error)."""
    import numpy as np

    result = np.asarray(case.fn(), dtype=float)
    case.check(result)
    with pytest.raises(AssertionError):
        case.check(result * (1 + 1e-7) + 1e-7)


def test_missing_peer_is_a_skipped_case_with_its_reason(monkeypatch, tmp_path):
    from hic_sym.bench import peers

    monkeypatch.setattr(peers, "missing",
                        lambda m: f"{m} not installed (pip install -e '.[bench]')" if m == "mujoco"
                        else None)
    # (the tables: test_cli's)
    rows = bench.run(tmp_path, peers=True, quick=True, only="MuJoCo", tables=False)
    skipped = [r for r in rows if r["skip"]]
    assert [r["case"] for r in skipped] == [
        "hic_jla 4 s: MuJoCo RK4, our compiled controller (ctypes)",
        "hic_jla 4 s: MuJoCo RK4, numpy controller"]
    assert ("| hic_jla 4 s: MuJoCo RK4, numpy controller | skipped: mujoco not installed"
            in (tmp_path / "bench.md").read_text())


def test_a_missing_compiler_skips_the_c_tables_with_its_reason(monkeypatch):
    monkeypatch.setenv("CC", "no-such-cc-for-hic-sym")
    assert bench.c_floor_table(quick=True) == [
        "C floor: skipped: no C compiler: 'no-such-cc-for-hic-sym' was not found (set $CC)"]
    rows = bench.tick_timing_table(quick=True)[-2:]
    assert rows == [
        f"| {b} | skipped: no C compiler: 'no-such-cc-for-hic-sym' was not "
        f"found (set $CC) | | | | |"
                    for b in ("double", "float32")]


def test_a_wrong_c_floor_fails_the_table_instead_of_skipping(monkeypatch):
    """The C floor program run from another initial state (s0 moved by 1e-3 rad) ends elsewhere than
    simulate: the table raises the check's ValueError, it does not show the floor as skipped."""
    import dataclasses

    from hic_sym.bench import floor

    real = floor.prepare

    def moved(*args, **kw):
        p = real(*args, **kw)
        return dataclasses.replace(p, args={**p.args, "s0": p.args["s0"] + 1e-3})

    monkeypatch.setattr(floor, "prepare", moved)
    with pytest.raises(ValueError,
                       match=r"a C floor program's final state \(the sum of q and dq\) "
                             r"is not simulate's"):
        bench.c_floor_table(quick=True)


def test_a_non_finite_tick_fails_the_table_instead_of_skipping(monkeypatch):
    """host_tick_timing's BuildError for a non-finite torque reaches the caller of the table."""
    from hic_sym.codegen import build as codegen
    from hic_sym.codegen import target

    def non_finite(*args, **kw):
        raise codegen.BuildError(
            "host_timing64 failed (a non-finite torque or state?): tau[0] = nan")

    monkeypatch.setattr(target, "host_tick_timing", non_finite)
    with pytest.raises(codegen.BuildError, match="non-finite torque"):
        bench.tick_timing_table(quick=True)


def test_c_floor_runs_the_same_horizon():
    """The C floor programs (the logs' horizon and the metric horizon) compute simulate's run (their
    final states checked inside c_floor, which raises otherwise) and are timed in the same rounds as
    simulate; here only that they ran, not how fast."""
    f = bench.c_floor(repeats=3, rounds=2)
    assert f["deviation"] <= 1e-9 and f["rounds"] == 2 and len(f["ratios"]) == 2
    assert f["floor"] > 0 and f["metric_floor"] > 0 and f["simulate"] > 0 and f["metrics"] > 0
    assert f["min"] <= f["floor"] and f["metric_floor_min"] <= f["metric_floor"]


def test_each_reference_says_whether_it_is_independent():
    """No horizon is checked against another run of our own graph; the explorer, which is checked
    against simulate (the same code), says so in its "against" column."""
    horizons = {c.name: c.reference for c in CASES if c.group == "horizon"}
    zoh = "hic_jla 4 s: compiled full horizon, controller held over each step (sampling='zoh')"
    assert horizons[zoh].endswith("numpy law, torque held over each step")
    assert not any("compiled run" in r or "interpreted" in r.split("+")[0]
                   for r in horizons.values()), horizons
    for c in CASES:
        if c.group == "explorer":
            assert "same code, not independent" in c.reference, c.reference
