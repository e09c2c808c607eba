"""Metrics computed in the generated loop (``sim.metrics``, ``build_horizon(..., metrics=True)``,
``simulate(..., metrics=True)``): the accumulators against the log-based computation of the same
per-sample terms (``analysis``), the divergence checks, batches as mapped calls, ``runs.vary``, and
the sweep's chunk as one Arrow record batch, grouped by the generated code it needs.

Tolerances: a max is the same comparison of the same doubles in another order, so it is exact; a sum
of ~3500 squares (the RMS metrics) is accumulated one sample at a time in the loop and pairwise by
numpy: the two orders differ by rounding, a few ulp of the sum (relative 1e-12 is ~5000 eps)."""

import concurrent.futures
import dataclasses

import casadi as ca
import numpy as np
import pytest

import hic_sym
from hic_sym.arm.params import ArmParams
from hic_sym.sim import metrics as sim_metrics
from hic_sym.sim.batch import call_plan
from hic_sym.sim.results import SimulationError
from hic_sym.sim.runs import prepare, vary
from hic_sym.sim.simulate import map_size, prepare_batch, simulate_batch
from hic_sym.studies import analysis, sweep

SUM_RTOL = 1e-12  # summation order (module docstring)


def _log_based(r, t_settle=sim_metrics.T_SETTLE) -> dict:
    """The package's metrics of a run with its logs (``analysis.log_metrics``: the same per-sample
    terms reduced by numpy), the fault bits' OR and the excursion also the older way (by integers,
    by the limit crossings) as a check of the terms themselves."""
    out = analysis.log_metrics(r, t_settle)
    assert out["faults"] == int(np.bitwise_or.reduce(r.fault))
    assert out["excursion"] == max((c.excess_deg for c in analysis.limit_crossings(r)), default=0.0)
    assert (out["tracking"] == analysis.max_tracking_error(r)
            and out["peak_tau"] == float(np.abs(r.tau).max()))
    return out


def _same(m, ref: dict) -> None:
    for k in ("tracking", "excursion", "peak_tau", "faults", "contact_losses", "contact_lost_s"):
        got, want = getattr(m, k), ref[k]
        # maxima and counts: exact
        assert got == want or (np.isnan(got) and np.isnan(want)), (k, got, want)
    for k in ("force_rms", "position_rms", "effort_rms", "limits_rms"):
        np.testing.assert_allclose(getattr(m, k), ref[k], rtol=SUM_RTOL, err_msg=k)


@pytest.mark.parametrize("case", [
    {"scenario": "hic"},  # force axis, a joint past its limit, the joint-limit fault bit
    {"scenario": "ic"},  # no force axis: the force metric is NaN
    # contact lost, a noisy sensor
    {"scenario": "hic", "t_loss": 2.0, "F_noise": 2.0, "t_settle": 1.0},
])
def test_accumulated_metrics_are_the_log_based_ones(case):
    case = dict(case)
    sc, t_settle = case.pop("scenario"), case.pop("t_settle", sim_metrics.T_SETTLE)
    if "F_noise" in case:
        case["F_noise"] = case["F_noise"] * np.random.default_rng(5).standard_normal((4000, 2))
    m = hic_sym.simulate(sc, metrics=True, t_settle=t_settle, **case)
    r = hic_sym.simulate(sc, **case)
    ref = _log_based(r, t_settle)
    _same(m, ref)
    np.testing.assert_array_equal(m.s_end, np.r_[r.q[-1], r.dq[-1]])  # the same step: bitwise
    assert m.diverged is None and m.excursion >= 0.0
    if sc == "ic":
        assert np.isnan(m.force_rms)
    # the force metric against its direct formula on the logs (HIC's force axis is y)
    if sc == "hic":
        late = r.t >= t_settle
        np.testing.assert_allclose(m.force_rms, np.sqrt(
            np.mean((r.F_e[late, 1] - r.F_d[late, 1]) ** 2)), rtol=SUM_RTOL)
    if "t_loss" in case:
        # the contact from the logs directly (the wall's force is 0 out of contact): the samples out
        # of contact from t_settle times h, and the falls from contact to none among them; all out
        # from the loss on, so at least the 2 s to the end
        out, late = r.F_e[:, 1] == 0, r.t >= t_settle
        falls = late[1:] & ~out[:-1] & out[1:]
        assert out[r.t >= 2.0].all() and m.contact_losses == int(falls.sum()) >= 1
        assert m.contact_lost_s == pytest.approx(1e-3 * np.sum(late & out),
                                                 rel=1e-12) and m.contact_lost_s >= 2.0
    else:
        assert m.contact_losses == 0 or sc == "ic"
    assert m.faults & 8 if sc == "hic" else True  # the paper's HIC passes a joint limit (30 deg)


def test_effort_and_limit_rms_are_the_log_based_ones():
    """The RMS |tau| and RMS joint-limit excess from t_settle (the tuning cost's effort and limits
    terms): accumulated in the loop against ``reduce_logs`` over the logs and against the direct
    numpy formulas (``cost_of``'s), on a run past a joint limit in the window (HIC without JLA)."""
    m = hic_sym.simulate("hic", jla=False, metrics=True)
    r = hic_sym.simulate("hic", jla=False)
    ref = _log_based(r)
    late = r.t >= sim_metrics.T_SETTLE
    beyond = r.q - np.clip(r.q, r.params.q_min, r.params.q_max)
    direct = {"effort_rms": np.sqrt(np.mean(np.sum(r.tau[late] ** 2, axis=1))),
              "limits_rms": np.degrees(np.sqrt(np.mean(np.sum(beyond[late] ** 2, axis=1))))}
    for k in ("effort_rms", "limits_rms"):
        # summation order only (module docstring)
        np.testing.assert_allclose(getattr(m, k), ref[k], rtol=SUM_RTOL, err_msg=k)
        np.testing.assert_allclose(getattr(m, k), direct[k], rtol=SUM_RTOL, err_msg=k)
    assert m.limits_rms > 1.0 and m.effort_rms > 1.0  # a joint past its limit (deg), a torque (N m)
    # JLA's run is within its limits by then
    within = hic_sym.simulate("hic", metrics=True, t_settle=3.9)
    assert within.limits_rms == 0.0 and within.effort_rms > 0.0


def test_interpreted_metrics_match_the_compiled_ones():
    a = hic_sym.simulate("hic", metrics=True)
    b = hic_sym.simulate("hic", metrics=True, backend="interpreted")
    # the same graph, generated C against CasADi's VM: rounding of the sums only
    np.testing.assert_allclose([a.tracking, a.force_rms, a.peak_tau],
                               [b.tracking, b.force_rms, b.peak_tau],
                               rtol=SUM_RTOL)


# the closed loop's horizon and the device loop's
@pytest.mark.parametrize("sampling", ["stage", "tick"])
def test_a_diverging_run_says_why_as_the_log_based_check_does(sampling):
    kw = {"p_max": 1e-3, "sampling": sampling}  # the hand sinks ~2 mm into the wall at the landing
    with pytest.raises(SimulationError) as logs:
        hic_sym.simulate("hic", **kw)
    with pytest.raises(SimulationError) as met:
        hic_sym.simulate("hic", metrics=True, **kw)
    assert str(met.value) == str(logs.value) and "deeper than p_max" in str(met.value)
    kept = hic_sym.simulate("hic", metrics=True, on_divergence="keep", **kw)
    assert kept.diverged == str(logs.value)


def test_nan_samples_reach_the_maxima():
    """A NaN sample makes its max NaN, as numpy's max of the logs would (C's fmax drops it): one
    sample accumulated, then finalised, with a NaN in x, then in q."""
    acc = ca.SX.sym("acc", len(sim_metrics.ACCUMULATORS))
    x, x_d, F, S = ca.SX.sym("x", 2), ca.SX.sym("x_d", 2), ca.SX.sym("F", 2), ca.SX.sym("S", 2)
    q, tau, s, wall = ca.SX.sym("q", 3), ca.SX.sym("tau", 3), ca.SX.sym("s", 6), ca.SX.sym("wall",
            4)
    k, E, fault, bounds = ca.SX.sym("k"), ca.SX.sym("E"), ca.SX.sym("fault"), ca.SX.sym("bounds", 2)
    P = ArmParams.paper()
    terms = sim_metrics.sample_terms(x, x_d, F, F, tau, q, fault, S, P.q_min, P.q_max)
    nxt = sim_metrics.update(acc, k, 1e-3, terms, s, E, wall, 0.5, bounds)
    u = ca.Function("u", [acc, x, q, tau, s, x_d, F, S, wall, k, E, fault, bounds],
                    [sim_metrics.finalize(nxt, 1e-3, S)])

    def metrics(x, q, s):
        out = u(sim_metrics.initial(), x, q, [1, -2, 3], s, [0, 0], [0, 0], [1, 0],
                [0.1, 1e4, 0, np.inf], 0, 0, 13,
                [np.inf, np.inf])
        return dict(zip(sim_metrics.METRIC_NAMES, np.asarray(out).ravel()))

    m = metrics([np.nan, 0], [0, 0, 0], np.zeros(6))
    assert np.isnan(m["tracking"]) and m["peak_tau"] == 3.0 and m["excursion"] == 0.0
    assert m["faults"] == 13 and m["diverged_step"] == -1  # 13 = 8 + 4 + 1, bit by bit
    m = metrics([0, 0], [np.nan, 0, 0], [np.nan] + [0] * 5)
    assert np.isnan(m["excursion"]) and m["tracking"] == 0.0 and m["diverged_step"] == 0
    assert m["diverged_check"] == sim_metrics.DIVERGENCE_CHECKS.index("nonfinite")


def test_a_batch_is_mapped_calls_equal_to_single_runs():
    P = ArmParams.paper()
    batch = [{"K_e": k, "plant": scaled_plant(P, s)} for k,
             s in ((2e3, 1.0), (1e4, 1.3), (5e4, 1.1))]
    # chunk 2 on 1 thread: a map of 2 runs and, for the third, one call of the same library's one
    # run
    got = simulate_batch("hic", batch, uncertain_plant=True, metrics=True, threads=1, chunk=2,
                         lanes=False)
    fast = simulate_batch("hic", batch, uncertain_plant=True, metrics=True, threads=1, chunk=2)
    for b, m, f in zip(batch, got, fast):
        one = hic_sym.simulate("hic", metrics=True, **b)
        # the same generated step and accumulators, run by the map or alone: bitwise
        assert (m.tracking, m.force_rms, m.peak_tau) == (one.tracking, one.force_rms, one.peak_tau)
        np.testing.assert_array_equal(m.s_end, one.s_end)
        # the default, the lanes: to 1e-9 (glibc's vector sin and cos, tests/test_lanes.py)
        assert (f.tracking, f.force_rms, f.peak_tau) == pytest.approx(
            (one.tracking, one.force_rms, one.peak_tau), rel=1e-9)
    assert [map_size(c, 2) for c in (1, 4, 50)] == [1, 2, 25]  # a chunk's share of the threads


def test_the_call_plan_runs_whole_maps_and_spreads_the_rest_over_the_threads():
    def plan(runs, batch, threads):
        return [(kind, len(part)) for kind, part in call_plan(list(range(runs)), batch, threads)]

    assert plan(50, 25, 2) == [("map", 25), ("map", 25)]  # a full chunk: a map a thread
    assert plan(52, 25, 2) == [("map", 25), ("map", 25), ("one", 1), ("one", 1)]
    assert plan(30, 25, 2) == [("one", 15), ("one", 15)]  # one map for two threads: spread instead
    assert plan(3, 2, 1) == [("map", 2), ("one", 1)]
    assert plan(1, 1, 2) == [("one", 1)]
    runs = [r for _, part in call_plan(list(range(77)), 10, 3) for r in part]
    assert runs == list(range(77))  # every run once, in order


def scaled_plant(P, scale):
    return dataclasses.replace(P, masses=tuple(scale * np.array(P.masses)),
                               inertias=tuple(scale * np.array(P.inertias)))


def test_vary_prepares_what_varies_as_prepare_does():
    P = ArmParams.paper()
    common = {"W_v": (0.5,) * 3}
    batch = [{"K_e": 3e3, "W_v": (1.0, 2.0, 3.0), "plant": scaled_plant(P, 1.2),
              "F_noise": np.ones((4000, 2))}, {"K_e": 7e4, "W_v": (4.0,) * 3,
                                               "plant": scaled_plant(P, 1.4),
                                               "F_noise": np.zeros((4000, 2))}]
    fast = prepare_batch("hic", True, common, batch, True)
    for b, p in zip(batch, fast):
        full = prepare("hic", True, {**common, **b}, True)
        assert set(p.args) == set(full.args) and p.sc == full.sc and p.gains == full.gains
        for k in full.args:
            np.testing.assert_array_equal(p.args[k], full.args[k], err_msg=k)
    with pytest.raises(ValueError, match="K_e must be non-negative"):
        vary(fast[0], {"K_e": -1.0})
    with pytest.raises(ValueError, match="vary changes only"):
        vary(fast[0], {"q0": (0, 0, 0)})
    with pytest.raises(ValueError, match="W_v"):
        vary(fast[0], {"W_v": (1.0, 2.0)})


def test_metrics_refuse_logs_and_a_bad_t_settle():
    with pytest.raises(ValueError, match="metrics=True returns no logs"):
        hic_sym.simulate("hic", metrics=True, logs=("x",))
    with pytest.raises(ValueError, match="t_settle must be in"):
        hic_sym.simulate("hic", metrics=True, t_settle=5.0)
    for metrics in (False, True):  # checked whether or not the metrics read it, before any run
        with pytest.raises(ValueError,
                           match=r"t_settle must be in \[0, T\) = \[0, 4\) s.*got -1.0"):
            hic_sym.simulate("hic", metrics=metrics, t_settle=-1.0)
        with pytest.raises(ValueError,
                           match=r"t_settle must be in \[0, T\) = \[0, 0.2\) s.*got 0.3"):
            simulate_batch("hic", [{"K_e": 1e4}], metrics=metrics, t_settle=0.3, T=0.2)
    # t_settle not given: a run shorter than its default 0.5 s runs without metrics (nothing reads
    # it), here, on an executor's workers too, and is refused with them, naming the default; a given
    # t_settle inside the run serves the metrics
    short = hic_sym.simulate("hic", T=0.2)
    # the horizon ran to its end (to the float sum of the steps)
    assert short.t[-1] == pytest.approx(0.2)
    with pytest.raises(ValueError,
                       match=r"t_settle \(not given: the default 0.5 s\) must be "
                             r"in \[0, T\) = \[0, 0.2\) s"):
        hic_sym.simulate("hic", metrics=True, T=0.2)
    alone = hic_sym.simulate("hic", T=0.2, K_e=1e4)
    with concurrent.futures.ThreadPoolExecutor(1) as pool:
        for executor in (None, pool):
            (r,) = simulate_batch("hic", [{"K_e": 1e4}], T=0.2, executor=executor)
            np.testing.assert_array_equal(r.q, alone.q)  # the same run: bitwise
    m = hic_sym.simulate("hic", metrics=True, T=0.2, t_settle=0.1)
    assert m.t_settle == 0.1
    _same(m, _log_based(short, 0.1))  # the short run's own logs, from the given t_settle
    for bad in ("yes", 1, None):
        with pytest.raises(ValueError, match=f"metrics must be True or False, got {bad!r}"):
            hic_sym.simulate("hic", metrics=bad)
        with pytest.raises(ValueError, match=f"metrics must be True or False, got {bad!r}"):
            simulate_batch("hic", [{"K_e": 1e4}], metrics=bad)
    with pytest.raises(ValueError, match="metrics need the loop to log"):
        from hic_sym.sim.closed_loop import build_closed_loop
        from hic_sym.sim.horizon import build_horizon

        build_horizon(build_closed_loop(logs=("x",)), 10, metrics=True)


def test_a_sweep_chunk_is_one_record_batch_grouped_by_horizon(tmp_path):
    pytest.importorskip("pyarrow", reason="the dask extra is not installed")
    spec = sweep.load_spec({"scenario": "hic", "chunk": 2, "seed": 3, "runs": 1,
                            "fixed": {"W_v": 0.5},
                            "grid": {"T": [0.6, 4.0]},
                            "vary": {"K_e": {"dist": "loguniform", "low": 1e3, "high": 1e5}}})
    rows = spec.rows()
    # two horizons: two groups, each its compiled code
    batch = sweep.run_chunk(spec.as_dict(), 0, rows)
    assert batch.num_rows == 2 and batch.column_names[:4] == ["run", "T", "K_e", "chunk"]
    cols = batch.to_pydict()
    for i, row in enumerate(rows):
        r = hic_sym.simulate("hic", backend="interpreted", **sweep.overrides_of_row(spec, row))
        # generated C against CasADi's VM, the same graph: rounding, grown over the steps
        np.testing.assert_allclose(cols["tracking_mm"][i], analysis.max_tracking_error(r) * 1e3,
                                   rtol=1e-9)
        np.testing.assert_allclose(cols["force_err_N"][i], analysis.rms_force_error(r), rtol=1e-9)
    out = sweep.sweep(spec, tmp_path / "out")
    assert out["written"] == 1 and sweep.read_results(tmp_path / "out")["T"].tolist() == [0.6, 4.0]


def test_a_two_link_arm_accumulates_its_own_joints():
    """Another arm (two joints, no additional task): the same accumulators, sized by the arm, in
    CasADi's VM (no code to compile), against the log-based metrics of the same VM run."""
    deg = np.pi / 180
    rods = dataclasses.replace(ArmParams.uniform_rods((0.35, 0.3), (2.0, 1.5)),
                               q_min=(-90 * deg, 5 * deg),
                               q_max=(90 * deg, 30 * deg))  # the elbow passes 30 deg: an excursion
    kw = {"ctrl": rods, "q0": (-10 * deg, 25 * deg), "W_v": (0.1, 0.1), "T": 1.0, "p_max": None,
          "E_max": None}
    m = hic_sym.simulate("hic", metrics=True, backend="interpreted", **kw)
    r = hic_sym.simulate("hic", backend="interpreted", **kw)
    _same(m, _log_based(r))
    # past the elbow's limit, and the joint-limit bit says so
    assert m.excursion > 0.0 and m.faults & 8


def test_last_state_is_mapaccums_last_column_bitwise():
    """horizon.last_state (the metric horizons' loop: only the final state kept at every level
    of the tower) against CasADi's own mapaccum, whose last column it must be bit for bit, for step
    counts that are and are not multiples of the tower's base, with a step that uses every input."""
    from hic_sym.sim.horizon import last_state

    x, p, e, nk = ca.SX.sym("x", 3), ca.SX.sym("p", 2), ca.SX.sym("e"), ca.SX.sym("noise", 2)
    f = ca.Function("f", [x, p, e, nk], [ca.vertcat(x[0] * p[0] + nk[0], x[1] + e * ca.cos(x[0]),
                                                    ca.sin(x[2]) + p[1] * nk[1])])
    rng = np.random.default_rng(11)
    for N in (1, 7, 10, 13, 100, 999, 4000, 4003):
        noise = rng.standard_normal((2, N))
        args = ([1.0, 2.0, 0.3], [0.999, 0.5], 0.01, noise)
        want = np.asarray(f.mapaccum(N)(*args))[:, -1]
        np.testing.assert_array_equal(np.asarray(last_state(f, N, "t")(*args)).ravel(), want,
                                      err_msg=str(N))
    with pytest.raises(ValueError, match="N must be a positive whole number of steps, got 0"):
        last_state(f, 0, "t")
    with pytest.raises(ValueError, match="base must be a whole number >= 2 .*, got 1"):
        last_state(f, 30, "t", base=1)
