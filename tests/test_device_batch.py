"""The device loop beyond one run (``sampling="tick"`` in ``simulate(..., metrics=True)``,
``simulate_batch``, ``runs.vary`` and a sweep): the device horizon's metric accumulators against the
log-based metrics of the same device run, batches (logs and metrics, a map and single calls) against
single runs, the plant's inertia as an input against the plant built in, the tick's parameters as a
batch's varied inputs, and the errors.

Tolerances: maxima, counts and the state are the same operations on the same doubles (bitwise); a
sum of ~3500 squares is accumulated one sample at a time in the loop and pairwise by numpy over the
logs, so the RMS metrics agree to the rounding of the sum (relative 1e-12, ~5000 eps)."""

import dataclasses

import numpy as np
import pytest

import hic_sym
from hic_sym.arm.params import ArmParams
from hic_sym.sim.runs import prepare
from hic_sym.sim.simulate import prepare_batch, simulate_batch
from hic_sym.studies import analysis, sweep

SUM_RTOL = 1e-12  # summation order (module docstring)
EXACT = ("tracking", "excursion", "peak_tau", "faults", "contact_losses", "contact_lost_s")


def same_metrics(m, ref: dict) -> None:
    """A ``RunMetrics`` against ``analysis.log_metrics`` of the same run: maxima and counts exactly,
    the RMS metrics to the summation order."""
    for k in EXACT:
        got, want = getattr(m, k), ref[k]
        assert got == want or (np.isnan(got) and np.isnan(want)), (k, got, want)
    for k in ("force_rms", "position_rms"):
        np.testing.assert_allclose(getattr(m, k), ref[k], rtol=SUM_RTOL, err_msg=k)


def scaled(P: ArmParams, s: float) -> ArmParams:
    return dataclasses.replace(P, masses=tuple(s * np.array(P.masses)),
                               inertias=tuple(s * np.array(P.inertias)))


@pytest.mark.parametrize("case", [
    {"scenario": "hic"},  # defaults: the JLA fault bit (a joint past its limit), first contact
    {"scenario": "ic"},  # no force axis: the force metric is NaN
    # the sensor 2.5 ticks late and noisy, the wall giving way, the tank on and low, a slow rate
    # limit
    {"scenario": "hic", "F_delay": 2.5, "F_noise": 2.0, "t_loss": 2.0, "tank": 1, "E_t0": 0.06,
     "dtau_max": 250.0,
     "f_c": 60.0, "t_settle": 1.0},
])
def test_device_metrics_are_the_log_based_metrics_of_the_device_run(case):
    case = dict(case)
    sc, t_settle = case.pop("scenario"), case.pop("t_settle", 0.5)
    if "F_noise" in case:
        case["F_noise"] = case["F_noise"] * np.random.default_rng(11).standard_normal((4000, 2))
    m = hic_sym.simulate(sc, metrics=True, t_settle=t_settle, sampling="tick", **case)
    r = hic_sym.simulate(sc, sampling="tick", **case)
    assert r.backend == "device" and m.backend == "compiled"
    same_metrics(m, analysis.log_metrics(r, t_settle))
    # the fault bits against the logged bits' OR as integers (the tick's 32 and 64 among them)
    assert m.faults == int(np.bitwise_or.reduce(r.fault))
    # the same tick and plant step: bitwise
    np.testing.assert_array_equal(m.s_end, np.r_[r.q[-1], r.dq[-1]])
    assert m.diverged is None
    if "dtau_max" in case:
        assert m.faults & 64  # the slow rate limit cut the torque's change (the tick's own bit)
    if "t_loss" in case:
        # out of contact from the loss to the end
        assert m.contact_lost_s >= 2.0 and m.contact_losses >= 1
    if sc == "ic":
        assert np.isnan(m.force_rms)


def test_the_device_metrics_are_the_device_loops_not_the_zoh_loops():
    """The device tick filters the force at f_c and limits the torque's rate: its metrics differ
    from those of the unfiltered law ticking at the same rate (a test that would pass on the wrong
    horizon cannot pass here), and f_c reaches them."""
    tick = hic_sym.simulate("hic", metrics=True, sampling="tick")
    zoh = hic_sym.simulate("hic", metrics=True, sampling="zoh")
    slow = hic_sym.simulate("hic", metrics=True, sampling="tick", f_c=20.0)
    assert tick.force_rms != zoh.force_rms and slow.force_rms != tick.force_rms


BATCH = [{"f_c": 50.0}, {"f_c": 150.0, "K_e": 2e4}, {"dtau_max": 300.0, "W_v": (2.0, 1.0, 0.5)}]


def test_a_tick_batch_is_its_single_runs():
    got = simulate_batch("hic", BATCH, sampling="tick", threads=2)
    for b, r in zip(BATCH, got):
        one = hic_sym.simulate("hic", sampling="tick", **b)
        assert r.backend == "device"
        # the same compiled device horizon: bitwise
        for k in ("q", "dq", "tau", "F_e", "fault", "tank"):
            np.testing.assert_array_equal(getattr(r, k), getattr(one, k), err_msg=k)
    assert not np.array_equal(got[0].tau, got[1].tau)  # the runs differ


def test_a_tick_batch_of_metrics_is_a_map_and_single_calls_equal_to_single_runs():
    # chunk 2 on 1 thread: a map of 2 runs and, for the third, one call of the same library's one
    # run
    got = simulate_batch("hic", BATCH, sampling="tick", metrics=True, threads=1, chunk=2,
                         lanes=False)
    fast = simulate_batch("hic", BATCH, sampling="tick", metrics=True, threads=1, chunk=2)
    for b, m, f in zip(BATCH, got, fast):
        one = hic_sym.simulate("hic", sampling="tick", metrics=True, **b)
        assert (m.tracking, m.force_rms, m.peak_tau, m.faults) == (one.tracking, one.force_rms,
                one.peak_tau, one.faults)
        np.testing.assert_array_equal(m.s_end, one.s_end)
        # the default, the lanes: to 1e-9 (glibc's vector sin and cos, tests/test_lanes.py)
        assert (f.tracking, f.force_rms, f.peak_tau) == pytest.approx(
            (one.tracking, one.force_rms, one.peak_tau), rel=1e-9) and f.faults == one.faults
    assert len({m.force_rms for m in got}) == 3


def test_the_plants_inertia_as_an_input_is_the_plant_built_in():
    """A Monte Carlo over patients at tick sampling: the device horizon with the plant's masses,
    centres of mass and inertias an input (``uncertain_plant``) against the horizon generated for
    that plant. The same products of the same doubles (the model's constants are not folded into
    other operations here): bitwise, measured; the metrics likewise."""
    P = ArmParams.paper()
    plants = [scaled(P, 1.3), scaled(P, 0.8)]
    logs = simulate_batch("hic", [{"plant": p} for p in plants], uncertain_plant=True,
                          sampling="tick")
    mets = simulate_batch("hic", [{"plant": p} for p in plants], uncertain_plant=True,
                          sampling="tick", metrics=True, lanes=False)  # (bitwise: the scalar path)
    for p, r, m in zip(plants, logs, mets):
        one = hic_sym.simulate("hic", sampling="tick", plant=p)
        np.testing.assert_array_equal(r.q, one.q)
        np.testing.assert_array_equal(r.tau, one.tau)
        same_metrics(m, analysis.log_metrics(one, 0.5))
    assert not np.array_equal(logs[0].q, logs[1].q)


def test_vary_prepares_the_tick_parameters_as_prepare_does():
    batch = [{"f_c": 80.0, "K_e": 3e4}, {"f_c": 120.0, "K_e": 6e4}, {"f_c": 99.0, "K_e": 1e4}]
    fast = prepare_batch("hic", True, {"sampling": "tick", "dtau_max": 400.0}, batch, False)
    for b, p in zip(batch, fast):
        full = prepare("hic", True, {"sampling": "tick", "dtau_max": 400.0, **b})
        assert set(p.args) == set(full.args) and p.sampling == full.sampling == "tick"
        for k in full.args:
            np.testing.assert_array_equal(p.args[k], full.args[k], err_msg=k)
    assert fast[1].args["f_c"][0] == 120.0 and fast[1].args["dtau_max"][0] == 400.0


@pytest.mark.parametrize("call, match", [
    (lambda: hic_sym.simulate("hic", f_c=50.0),
     "f_c is a parameter of the device tick.*sampling='stage'"),
    (lambda: hic_sym.simulate("hic", sampling="zoh", k_stale=5.0),
     "k_stale is a parameter of the device tick"),
    (lambda: hic_sym.simulate("hic", sampling="tick", f_c=600.0),
     "f_c must be below 1 / \\(2 dt\\) = 500 Hz"),
    (lambda: hic_sym.simulate("hic", sampling="tick", f_c=float("nan")),
     "f_c must be in \\(0, 1e\\+09\\] Hz, got nan"),
    (lambda: hic_sym.simulate("hic", sampling="tick", dt=2e-3),
     "dt must equal the step h = 0.001 s"),
    (lambda: hic_sym.simulate("hic", python_loop=True),
     "python_loop=True .* needs sampling='tick'"),
    (lambda: hic_sym.simulate("hic", sampling="tick", python_loop=True, metrics=True),
     "python_loop=True"),
    (lambda: hic_sym.simulate("hic", sampling="tick", backend="interpreted"),
     "backend must be 'compiled'"),
    (lambda: hic_sym.simulate("hic", sampling="device"),
     "sampling must be one of \\('stage', 'zoh', 'tick'\\)"),
    (lambda: simulate_batch("hic", [{}, {"f_c": 50.0}]),
     "batch\\[1\\]: f_c is a parameter of the device tick"),
    (lambda: simulate_batch("hic", [{"sampling": "tick"}, {"sampling": "zoh"}]),
     "batch\\[1\\] needs other generated code than batch\\[0\\] "
     "\\(sampling 'zoh' against 'tick'\\)"),
    (lambda: simulate_batch("hic", [{"f_c": 1e3}], sampling="tick", metrics=True),
     "f_c must be below"),
])
def test_bad_tick_input_is_a_value_error_naming_it(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_interpreted_device_metrics_match_the_compiled_ones():
    a = hic_sym.simulate("hic", metrics=True, sampling="tick", T=1.0)
    b = hic_sym.simulate("hic", metrics=True, sampling="tick", T=1.0, backend="interpreted")
    # the same graph, generated C against CasADi's VM: rounding of the sums only
    np.testing.assert_allclose([a.tracking, a.force_rms, a.peak_tau],
                               [b.tracking, b.force_rms, b.peak_tau],
                               rtol=SUM_RTOL)
    assert b.backend == "interpreted"


def test_a_sweep_of_the_tick_parameters_runs_the_device_loop(tmp_path):
    spec = {"scenario": "hic", "chunk": 3, "fixed": {"sampling": "tick", "T": 1.0},
            "grid": {"f_c": [40.0, 100.0], "dtau_max": [200.0, 1000.0]}}
    assert sweep.sweep(spec, tmp_path / "tick.parquet")["runs"] == 4
    cols = sweep.read_results(tmp_path / "tick.parquet")
    for f_c, dtau_max, tracking, force in zip(cols["f_c"], cols["dtau_max"], cols["tracking_mm"],
                                              cols["force_err_N"]):
        one = hic_sym.simulate("hic", sampling="tick", T=1.0, metrics=True, f_c=f_c,
                               dtau_max=dtau_max)
        # the same run (the sweep's through the lanes, glibc's vector sin and cos: 1e-9) and the
        # same product (m to mm)
        assert tracking == pytest.approx(1e3 * one.tracking, rel=1e-9)
        assert force == pytest.approx(one.force_rms, rel=1e-9)
    assert len(set(cols["force_err_N"])) == 4


@pytest.fixture(scope="module")
def tick_evaluator():
    from hic_sym.studies import tuning as tune

    run = prepare("hic", True, {"sampling": "tick"})
    return run, tune.Evaluator(run, 0.5, tune.DEFAULT_WEIGHTS)


def test_the_tuning_cost_at_tick_sampling_is_the_device_runs(tick_evaluator):
    from hic_sym.studies import tuning as tune

    run, ev = tick_evaluator
    J, terms = ev.cost(tune.theta_of(run.args))
    J_np, terms_np = tune.cost_of(hic_sym.simulate("hic", sampling="tick"), 0.5)
    # the same device run and the same sums in another order: rounding of O(1e3) sums over 3500
    # samples
    for k in tune.COST_TERMS:
        assert terms[k] == pytest.approx(terms_np[k], rel=1e-10, abs=1e-12), k
    assert J == pytest.approx(J_np, rel=1e-10)
    J_stage, _ = tune.cost_of(hic_sym.simulate("hic"), 0.5)
    assert abs(J - J_stage) > 1.0  # the device loop's cost, not the continuous law's


@pytest.mark.parametrize("name, i", [("W_v", 0), ("K_d", 0), ("M_d", 1)])
def test_the_tick_gradient_matches_central_differences_of_the_device_run(tick_evaluator, name, i):
    """dJ/dgain through the device loop (the force filter, the rate limit, the latch: none acts as a
    kink at these gains) against (J(g + d) - J(g - d)) / 2d of ``simulate(sampling="tick")``'s numpy
    cost, d = 1e-4 g: truncation ~(d/g)^2 = 1e-8 of the curvature, rounding ~1e-11 J; 1e-6 covers
    both."""
    from hic_sym.control.law import GAIN_NAMES, gain_sizes
    from hic_sym.studies import tuning as tune

    run, ev = tick_evaluator
    th = tune.theta_of(run.args)
    grad = ev.grad(th)[2]
    offset = sum(gain_sizes(3)[g] for g in GAIN_NAMES[:GAIN_NAMES.index(name)]) + i
    d = 1e-4 * th[offset]
    plus, minus = th.copy(), th.copy()
    plus[offset] += d
    minus[offset] -= d
    fd = (tune.cost_of(hic_sym.simulate("hic", sampling="tick", **tune.overrides_of(plus, 3)),
                       0.5)[0]
          - tune.cost_of(hic_sym.simulate("hic", sampling="tick", **tune.overrides_of(minus, 3)),
                         0.5)[0]) / (2 * d)
    assert abs(grad[offset]) > 1e-3  # a gain that matters
    assert grad[offset] == pytest.approx(fd, rel=1e-6)


def test_tuning_at_tick_sampling_tunes_the_device_loop():
    from hic_sym.studies import tuning as tune

    r = tune.tune("hic", True, free=("W_v",), max_iter=60, sampling="tick")
    # measured: 747 -> 0.0091 in 18 iterations
    assert r.success and r.cost_after < 1e-3 * r.cost_before
    after = hic_sym.simulate("hic", sampling="tick", **r.overrides)
    J_after, _ = tune.cost_of(after, 0.5)
    # the tuned cost is the device run's: the same sums in another order (rounding of ~3500 terms)
    assert J_after == pytest.approx(r.cost_after, rel=1e-10)
    # the same run, the same numpy reduction (analysis.rms_force_error of the same logs): exact
    assert r.metrics_after["force_err_N"] == analysis.rms_force_error(after, 0.5)


def test_robust_tuning_at_tick_sampling_costs_each_plant_on_the_device_loop():
    """The robust mode's mapped cost at tick sampling (``hic_tune_device`` with the plant's inertia
    an input, mapped over the plants on the threads): each plant's J against the numpy cost of its
    own device run (the same sums in another order: 1e-10)."""
    from hic_sym.arm.model import inertial_vector
    from hic_sym.studies import tuning as tune

    P = ArmParams.paper()
    plants = [scaled(P, 1.25), scaled(P, 0.85)]
    run = prepare("hic", True, {"sampling": "tick"}, uncertain_plant=True)
    ev = tune.Evaluator(run, 0.5, tune.DEFAULT_WEIGHTS,
                        np.array([inertial_vector(p) for p in plants]))
    per = ev.per_plant(tune.theta_of(run.args))
    for p, J in zip(plants, per):
        assert J == pytest.approx(tune.cost_of(hic_sym.simulate("hic", sampling="tick", plant=p),
                                               0.5)[0], rel=1e-10)
    assert abs(per[0] - per[1]) > 1.0  # the plants differ


@pytest.mark.parametrize("kw, why", [
    # a wall too stiff for the step (the step: the logs', below); v_max opened, or the speed limit
    # latches first. 1e11 N/m: the state goes non-finite at step 54; at 1e8 and 1e9 the run is
    # chaotic, finite or not by the last bits (the model's addition formulas took 1e8 from
    # non-finite to finite)
    ({"K_e": 1e11, "E_max": None, "p_max": None, "v_max": 1e9}, "non-finite at step "),
    ({"E_max": 0.05}, "energy grew by more than E_max = 0.05 J"),  # the arm's energy passes 0.05 J
])
def test_the_device_metrics_diverge_as_the_device_logs_do(kw, why):
    import warnings

    from hic_sym.sim.step_size import StepSizeWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", StepSizeWarning)  # the first case's point
        r = hic_sym.simulate("hic", sampling="tick", on_divergence="keep", **kw)
        m = hic_sym.simulate("hic", sampling="tick", metrics=True, on_divergence="keep", **kw)
    assert r.diverged is not None and why in r.diverged
    assert m.diverged == r.diverged  # the same check, the same step, the same message


def test_a_plant_with_other_physics_than_inertia_is_refused_where_only_inertia_is_an_input():
    P = ArmParams.paper()
    with pytest.raises(ValueError,
                       match="plant.viscous_friction = \\(0.5, 0.5, 0.5\\) must equal the "
                             "controller's None"):
        prepare("hic", True, {"plant": dataclasses.replace(P, viscous_friction=(0.5,) * 3)},
                uncertain_plant=True)
    with pytest.raises(ValueError, match="plant.lengths = .* must equal the controller's"):
        simulate_batch("hic", [{"plant": scaled(P, 1.1)},
                               {"plant": dataclasses.replace(P, lengths=(0.3, 0.3, 0.2))}],
                       uncertain_plant=True, sampling="tick", metrics=True)


def test_a_sweep_whose_tick_filter_passes_nyquist_at_its_longest_step_is_refused_before_it_runs(
        tmp_path):
    spec = {"scenario": "hic", "fixed": {"sampling": "tick", "T": 1.0},
            # 400 Hz is below 500 Hz, not below 250 Hz
            "grid": {"f_c": [40.0, 400.0], "h": [1e-3, 2e-3]}}
    with pytest.raises(sweep.SpecError, match="f_c must be below 1 / \\(2 dt\\) = 250 Hz"):
        sweep.sweep(spec, tmp_path / "bad.parquet")
    assert not (tmp_path / "bad.parquet").exists()


def test_a_batch_of_patients_primes_the_step_size_guard_with_their_own_masses():
    """step_size.prime evaluates a batch's plants in one mapped call: each run's contact ratio then
    equals the one from the plant's own model (its M(q0) and J(q0), no symbolic inertia, no map),
    h (sqrt(K_e / m) + B_e / m) with m = 1 / (J M^-1 J^T)_yy, for primed plants and for others."""
    import math

    from hic_sym.arm.model import arm_model
    from hic_sym.sim.environment import WallParams
    from hic_sym.sim.step_size import contact_step_ratio, prime

    P = ArmParams.paper()
    rng = np.random.default_rng(7)
    plants = [dataclasses.replace(P, masses=tuple(v * s for v in P.masses),
                                  inertias=tuple(v * s for v in P.inertias),
                                  com=tuple(c * f for c, f in zip(P.com, rng.uniform(0.8, 1.2, 3))))
              for s in rng.uniform(0.7, 1.5, 6)]
    q0, wall = (0.3, -1.2, 0.4), WallParams(K_e=3e4, B_e=10.0)
    prime(plants[:4], q0)
    for pl in plants:  # four primed, two not
        model = arm_model(pl)
        M, J = np.array(model.M(q0)), np.array(model.J(q0))
        m = 1.0 / (J @ np.linalg.solve(M, J.T))[1, 1]
        want = 1e-3 * (math.sqrt(wall.K_e / m) + wall.B_e / m)
        # the same expressions, evaluated by a map or alone: equal to rounding
        assert contact_step_ratio(1e-3, wall, pl, q0, 1e9) == pytest.approx(want, rel=1e-12)
