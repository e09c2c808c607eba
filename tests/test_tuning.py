"""Gain tuning: the compiled cost and its AD gradient against numpy and finite differences of
``simulate``, the bars of the nominal tuning, robust mode, errors and the generated unit's cache."""

import json
import math

import numpy as np
import pytest

import hic_sym
from hic_sym.arm.model import inertial_vector
from hic_sym.codegen import build as codegen
from hic_sym.control.law import GAIN_NAMES, gain_sizes
from hic_sym.sim import runs
from hic_sym.studies import tuning as tune

T_SETTLE = 0.5


@pytest.fixture(scope="module")
def hic_run():
    return runs.prepare("hic", True, {})


@pytest.fixture(scope="module")
def evaluator(hic_run):
    return tune.Evaluator(hic_run, T_SETTLE, tune.DEFAULT_WEIGHTS)


def test_compiled_cost_equals_the_numpy_cost_of_simulate(evaluator, hic_run):
    th = tune.theta_of(hic_run.args)
    J, terms = evaluator.cost(th)
    J_np, terms_np = tune.cost_of(hic_sym.simulate("hic"), T_SETTLE)
    # the same run and the same sums, in another order: rounding of O(1e3) sums over 3500 samples
    for k in tune.COST_TERMS:
        assert terms[k] == pytest.approx(terms_np[k], rel=1e-10, abs=1e-12), k
    assert J == pytest.approx(J_np, rel=1e-10)
    assert terms["force"] > 1 and terms["position"] > 100  # the paper's gains: ~6 N and ~20 mm RMS


@pytest.mark.parametrize("name, i", [("W_v", 0), ("W_v", 2), ("B_d", 0), ("B_d", 1), ("K_d", 0),
                                     ("M_d", 1),
                                     ("W_c", 0), ("K_z", 0)])
def test_gradient_matches_central_differences_of_simulate(evaluator, hic_run, name, i):
    """dJ/dgain from the compiled reverse sweep against (J(g + d) - J(g - d)) / 2d, each J from
    ``simulate`` and the numpy cost. With d = 1e-4 g the truncation error is ~(d/g)^2 = 1e-8 of the
    curvature and the rounding ~1e-15 J / 1e-4 = 1e-11 J: 1e-6 relative covers both."""
    th = tune.theta_of(hic_run.args)
    _, _, grad = evaluator.grad(th)
    k = GAIN_NAMES.index(name)
    offset = sum(gain_sizes(3)[g] for g in GAIN_NAMES[:k]) + i
    d = 1e-4 * th[offset]
    plus, minus = th.copy(), th.copy()
    plus[offset] += d
    minus[offset] -= d
    fd = (tune.cost_of(hic_sym.simulate("hic", **tune.overrides_of(plus, 3)), T_SETTLE)[0]
          - tune.cost_of(hic_sym.simulate("hic", **tune.overrides_of(minus, 3)), T_SETTLE)[0]) / (2
            * d)
    print(f"dJ/d{name}[{i}]: AD {grad[offset]:.9g}, central difference {fd:.9g}")
    assert abs(grad[offset]) > 1e-6  # a gain that matters
    assert grad[offset] == pytest.approx(fd, rel=1e-6)


def test_gradient_is_finite_where_no_joint_is_past_a_limit():
    """With no joint past a limit in the window the limits term is 0 and so its metric's root, whose
    derivative is inf there: the cost's reverse sweep through the metric horizon must not multiply
    the unread metric's zero seed by it (a NaN gradient, which the tuner rejects). HIC's run from
    t_settle = 3.9 s, against a central difference of ``simulate``'s numpy cost (d = 1e-4 g:
    truncation ~1e-8 relative, rounding ~1e-11; 1e-6 covers both)."""
    run = runs.prepare("hic", True, {"jla": True})
    ev = tune.Evaluator(run, 3.9, {**tune.DEFAULT_WEIGHTS, "limits": 1.0})
    th = tune.theta_of(run.args)
    _, terms, grad = ev.grad(th)
    assert terms["limits"] == 0.0 and np.all(np.isfinite(grad))
    i = sum(gain_sizes(3)[g] for g in GAIN_NAMES[:GAIN_NAMES.index("W_v")])  # W_v[0]
    d = 1e-4 * th[i]
    plus, minus = th.copy(), th.copy()
    plus[i] += d
    minus[i] -= d
    w = {**tune.DEFAULT_WEIGHTS, "limits": 1.0}
    fd = (tune.cost_of(hic_sym.simulate("hic", **tune.overrides_of(plus, 3)), 3.9, w)[0]
          - tune.cost_of(hic_sym.simulate("hic", **tune.overrides_of(minus, 3)), 3.9, w)[0]) / (2
            * d)
    assert abs(grad[i]) > 1e-6 and grad[i] == pytest.approx(fd, rel=1e-6)


README_FREE = ("W_v", "B_d", "K_d", "M_d")  # the README's hic_sym.tune("hic", jla=True, free=...)


@pytest.fixture(scope="module")
def readme_tuned():
    """The README's tuning example, run once for the module."""
    return tune.tune("hic", jla=True, free=README_FREE)


@pytest.fixture(scope="module")
def quiet_tuned():
    """A tuning whose run saturates nothing: W_v alone, to 1e-4 (15 iterations, ~3 s)."""
    return tune.tune("hic", True, free=("W_v",), tol=1e-4)


def test_nominal_tuning_meets_the_bars(readme_tuned):
    """HIC + JLA from the paper's gains, the joint-limit penalty off, re-simulated through
    simulate(**overrides): the tracking metric (max over the whole run) <= 0.25 mm and the force
    metric (RMS from t_settle) <= 0.01 N."""
    r = readme_tuned
    assert r.success and r.status == "Solve_Succeeded"
    rerun = hic_sym.simulate("hic", True, **r.overrides)
    m = tune.run_metrics(rerun, T_SETTLE)
    print(
        f"tuned in {r.seconds:.1f} s, {len(r.iteration_history['obj'])} iterations: {r.overrides}; "
        f"{m}")
    # 0.196 mm, reached at t = 0.01 s: the cost starts at t_settle = 0.5 s, so the first steps'
    # transient is not tuned (0.0008 mm after 0.5 s); 0.25 mm is that with margin. The force: 0.0033
    # N.
    assert m["tracking_mm"] <= 0.25 and m["force_err_N"] <= 0.01
    # the paper's: 42.4 mm, 6.44 N
    assert r.metrics_before["tracking_mm"] > 40 and r.metrics_before["force_err_N"] > 6
    # what the result reports is what simulate gives
    assert m == pytest.approx(r.metrics_after, rel=1e-12)
    assert r.cost_after < 1e-3 * r.cost_before
    assert r.cost_after == pytest.approx(tune.cost_of(rerun, T_SETTLE)[0], rel=1e-9)
    # the history: the objective falls from the start to the end
    assert r.iteration_history["obj"][0] == pytest.approx(r.cost_before, rel=1e-12)
    assert r.iteration_history["obj"][-1] == pytest.approx(r.cost_after, rel=1e-9)
    g = r.gains
    assert g.W_v == r.overrides["W_v"] and g.M_d == r.overrides["M_d"] and g.S == (1.0, 0.0)


def test_tuned_gains_round_trip_through_json(tmp_path, quiet_tuned):
    r = quiet_tuned
    path = tmp_path / "gains.json"
    r.to_json(path, "hic", True)
    ov = tune.load_overrides(path)
    assert ov == r.overrides
    assert json.loads(path.read_text())["status"] == r.status
    assert json.loads(path.read_text())["warnings"] == []
    with pytest.raises(ValueError, match="not a tuned-gains file"):
        (tmp_path / "bad.json").write_text("{}")
        tune.load_overrides(tmp_path / "bad.json")


def test_robust_mode_averages_over_plants():
    plants = tune.sample_plants(hic_sym.ArmParams.paper(), 4, seed=0)
    run = runs.prepare("hic", True, {}, uncertain_plant=True)
    ev = tune.Evaluator(run, T_SETTLE, tune.DEFAULT_WEIGHTS,
                        np.array([inertial_vector(p) for p in plants]))
    th = tune.theta_of(run.args)
    per = ev.per_plant(th)
    # each plant's cost, from simulate and the numpy cost
    ref = [tune.cost_of(hic_sym.simulate("hic", plant=p), T_SETTLE)[0] for p in plants]
    np.testing.assert_allclose(per, ref, rtol=1e-9)
    assert ev.cost(th)[0] == pytest.approx(np.mean(ref), rel=1e-9)
    assert len(set(np.round(per, 6))) == 4  # the plants differ
    r = tune.tune("hic", True, free=("W_v",), robust=4, held_out=6, tol=1e-4)
    assert r.robust["plants"] == 4
    # the worst and the mean reported, against each plant's cost at the tuned gains from simulate
    # and the numpy cost (the same 4 plants: seed 0); rtol 1e-9 as above (compiled against numpy
    # sums)
    tuned = [tune.cost_of(hic_sym.simulate("hic", plant=p, **r.overrides), T_SETTLE)[0]
             for p in plants]
    assert r.robust["worst_index"] == int(np.argmax(tuned))
    assert r.robust["worst_cost"] == pytest.approx(max(tuned), rel=1e-9)
    assert r.robust["mean_cost"] == pytest.approx(np.mean(tuned), rel=1e-9)
    assert r.robust["held_out"]["plants"] == 6 and r.robust["held_out"]["diverged"] == 0


@pytest.mark.parametrize("kwargs, match", [
    ({"free": ("W_x",)}, "free: unknown or non-tunable gain 'W_x'"),
    ({"free": ("S",)}, "free: unknown or non-tunable gain 'S'"),
    ({"free": ()}, "free must name at least one gain"),
    ({"free": ""}, "free must name at least one gain"),
    ({"bounds": {"W_v": (1.0, 0.1)}}, r"bounds\['W_v'\] must satisfy 0 < lower < upper"),
    ({"bounds": {"B_d": (1.0, math.inf)}}, r"bounds\['B_d'\] must be finite"),
    ({"bounds": {"K_z": (1.0, 2.0)}}, "bounds: 'K_z' is not a free gain"),
    ({"weights": {"force": -1.0}}, r"weights\['force'\] must be finite and >= 0"),
    ({"weights": {"speed": 1.0}}, "weights: unknown term 'speed'"),
    ({"robust": 0}, "robust must be a positive whole number"),
    ({"t_settle": math.nan}, "t_settle must be finite"),
    ({"t_settle": 10.0},
     r"t_settle must be in \[0, T\) = \[0, 4\) s, the window the metrics average over, got 10.0"),
    # T itself: no sample to average
    ({"t_settle": 4.0}, r"t_settle must be in \[0, T\) = \[0, 4\) s"),
    ({"t_settle": 0.5, "T": 0.5}, r"t_settle must be in \[0, T\) = \[0, 0.5\) s"),
    ({"impedance_hz": 0.0}, "impedance_hz must be a positive number"),
    ({"K_e": -1.0}, "K_e must be non-negative"),
])
def test_bad_input_is_a_value_error_naming_it(kwargs, match):
    with pytest.raises(ValueError, match=match):
        tune.tune("hic", True, **kwargs)


def test_solver_failure_raises_tune_error_with_the_best_iterate(tmp_path):
    with pytest.raises(tune.TuneError) as info:
        tune.tune("hic", True, max_iter=2)
    err = info.value
    assert err.status == "Maximum_Iterations_Exceeded" and err.iterations == 2
    assert set(err.best) == {"W_v", "B_d", "K_d", "M_d"}
    # the best iterate is better than the start, and its cost is what simulate gives for it
    start = tune.cost_of(hic_sym.simulate("hic"), T_SETTLE)[0]
    assert err.best_cost < start
    best_run = hic_sym.simulate("hic", **err.best)
    assert err.best_cost == pytest.approx(tune.cost_of(best_run, T_SETTLE)[0], rel=1e-9)
    # its metrics are its run's (the same simulate call: exact)
    assert err.metrics == tune.run_metrics(best_run, T_SETTLE)
    assert err.metrics["tracking_mm"] < 42  # better than the paper's 42.4 mm
    msg = str(err)
    assert len(msg.splitlines()) == 1 and f"{err.metrics['tracking_mm']:.4g} mm" in msg
    assert (err.advice[0] == "raise max_iter (--max-iter; it was 2; 2 iterations ran)"
            and "raise max_iter" in msg)
    assert "free fewer gains (4 free: W_v, B_d, K_d, M_d)" in err.advice
    err.to_json(tmp_path / "best_iterate.json")
    data = json.loads((tmp_path / "best_iterate.json").read_text())
    assert data["metrics"] == pytest.approx(err.metrics,
                                            rel=1e-15) and data["advice"] == list(err.advice)
    assert tune.load_overrides(tmp_path / "best_iterate.json") == err.best


def test_failure_advice_names_the_bound_to_widen():
    """A gain on its bound at the best iterate: the advice says to widen that bound, in words."""
    with pytest.raises(tune.TuneError) as info:
        tune.tune("hic", True, free=("W_v",), bounds={"W_v": (1.0, 20.0)}, max_iter=3)
    err = info.value
    # W_v = 20 (the paper's) starts on the upper bound, and the descent takes W_v toward its optimum
    # (~0.1, below the bounds): the best iterate has an entry on one of them, and the advice names
    # W_v once
    on = [a for a in err.advice if a.startswith("widen the bound on W_v (W_v[")]
    assert len(on) == 1, err.advice
    assert "free fewer gains" not in str(err)  # one gain free: nothing to free less


def test_a_diverging_run_costs_inf_not_a_crash(hic_run):
    """A trial point whose run goes deeper than p_max into the wall (or grows its energy past E_max)
    is +inf to the line search; the gradient there is not trusted (NaN)."""
    run = runs.prepare("hic", True, {"p_max": 1e-3})
    ev = tune.Evaluator(run, T_SETTLE, tune.DEFAULT_WEIGHTS)
    th = tune.theta_of(run.args)
    assert ev.cost(th)[0] == math.inf
    tuner = tune.LogSpaceTuner(ev, th, np.array([11, 12, 13]))
    assert tuner.f(np.log(th[[11, 12, 13]])) == math.inf
    assert np.all(np.isnan(tuner.g(np.log(th[[11, 12, 13]]))))
    with pytest.raises(hic_sym.SimulationError):
        hic_sym.simulate("hic", p_max=1e-3)  # the same run, as simulate sees it


def test_tune_unit_is_regenerated_when_edited(tmp_path, monkeypatch):
    monkeypatch.setenv("HIC_SYM_GENERATED", str(tmp_path / "generated"))
    cfg = codegen.BuildConfig(N=50)
    so = tune.tune_library(cfg)
    c = so.parent.parent / "hic_tune.c"
    c.write_text(c.read_text() + "\n/* edited */\n")
    with pytest.warns(codegen.StaleBuildWarning, match="differs from the manifest"):
        assert tune.tune_library(cfg) == so
    assert "/* edited */" not in c.read_text()


# --- tuning that tells the truth (issue 28)
# ---------------------------------------------------------------


def test_the_readme_example_warns_of_what_its_success_hides(readme_tuned):
    """The README's tuning converges, but its run saturates the torque, two gains sit on their
    bounds, the worst excursion grows and the x target is stiff position control: each is in
    ``warnings``."""
    r = readme_tuned
    by = {}
    for w in r.warnings:
        by.setdefault(w["kind"], []).append(w)
        assert len(w["message"].splitlines()) == 1
    assert set(by) == {"bound", "saturation", "excursion", "regime"}
    sat = by["saturation"][0]
    # the law scales the torque vector to the limit, met to ~1e-6 relative (float rounding of the
    # scale)
    assert sat["joint"] == 1 and sat["peak_Nm"] == pytest.approx(40.0,
            rel=1e-5) and sat["tau_max_Nm"] == 40.0
    assert 0 < sat["fraction"] < 0.01  # 11 of 4001 steps, all in the landing (0.27 %)
    assert sat["peak_Nm"] == pytest.approx(r.metrics_after["peak_torque_Nm"], rel=1e-12)
    exc = by["excursion"][0]
    # notebook 02's 30.2 deg before, 33.8 after: 0.05 deg covers their rounding
    assert exc["before_deg"] == pytest.approx(30.2,
                                              abs=0.05) and exc["after_deg"] == pytest.approx(33.8,
            abs=0.05)
    assert "30.2 deg before tuning to 33.8 deg" in exc["message"]
    bounds = {(w["gain"], w["side"]) for w in by["bound"]}
    assert bounds == {("K_d[0]", "upper"), ("M_d[1]", "lower")}
    reg = by["regime"]
    assert [w["axis"] for w in reg] == ["x"]  # y is force-controlled: K_d does not act there
    g = r.overrides
    assert reg[0]["natural_hz"] == pytest.approx(math.sqrt(g["K_d"][0] / g["M_d"][0])
                                                 / (2 * math.pi), rel=1e-12)
    assert reg[0]["natural_hz"] > 100  # 144 Hz, against the paper's 3.9 Hz and the 10 Hz bound
    assert "stiff position control, not impedance" in reg[0]["message"]


def test_a_tuning_that_saturates_nothing_warns_of_nothing(quiet_tuned):
    r = quiet_tuned
    assert r.success and r.warnings == ()
    assert r.metrics_after["peak_torque_Nm"] < 20  # 13.6 N m: far from tau_max = 40
    # 25.3 from 30.2 deg
    assert r.metrics_after["excursion_deg"] < r.metrics_before["excursion_deg"]


def test_the_regime_is_a_parameter(quiet_tuned):
    """The paper's M_d = 5, K_d = 3000 (left fixed by the W_v-only tuning): sqrt(600) / 2 pi = 3.90
    Hz, inside the default 10 Hz and outside 3 Hz."""
    before, after = hic_sym.simulate("hic"), hic_sym.simulate("hic", **quiet_tuned.overrides)
    w = tune.tuned_run_warnings(before, after, quiet_tuned.gains, [], impedance_hz=3.0)
    assert [x["kind"] for x in w] == ["regime"]
    assert w[0]["natural_hz"] == pytest.approx(math.sqrt(600) / (2 * math.pi), rel=1e-12)
    assert tune.tuned_run_warnings(before, after, quiet_tuned.gains, []) == []


@pytest.mark.parametrize("value, flagged", [(0.1069, "lower"), (0.108, None), (93.4, "upper"),
                                            (93.0, None)])
def test_on_a_bound_is_one_percent_of_the_log_span(value, flagged):
    """M_d in (0.1, 100): the log span is ln 1000; 1 % of it is a factor 1000^0.01 = 1.0715 from a
    bound."""
    got = tune.near_bounds(["M_d[0]"], [value], [0.1], [100.0])
    assert [d["side"] for d in got] == ([flagged] if flagged else [])


def test_progress_lines_give_the_cost_and_both_metrics(capsys, monkeypatch, tmp_path):
    import json

    from hic_sym import progress

    monkeypatch.setattr(progress, "_state", {"quiet": False})
    r = tune.tune("hic", True, free=("W_v",), tol=1e-4)
    lines = [x for x in capsys.readouterr().err.splitlines() if x.startswith("tune: iteration")]
    # one a line per IPOPT iteration, iteration 0 the start
    assert len(lines) == len(r.iteration_history["obj"])
    # iterations: one type, IPOPT's count (iteration 0 is the start), the same number gains.json
    # records
    assert isinstance(r.iterations, int) and r.iterations == len(lines) - 1 > 0
    r.to_json(tmp_path / "gains.json", "hic", True)
    assert json.loads((tmp_path / "gains.json").read_text())["iterations"] == r.iterations
    m = r.metrics_before
    # iteration 0 is the start: the paper's run, its metrics from the compiled cost printed to 4
    # digits
    assert lines[0] == (
        f"tune: iteration   0  cost {r.cost_before:.6g}; max tracking error {m['tracking_mm']:.4g} "
        f"mm; RMS force error {m['force_err_N']:.4g} N")
    # quiet for this call only (a leaked quiet silenced later tests' notes)
    with progress.quieted(True):
        tune.tune("hic", True, free=("W_v",), tol=1e-4)
    assert "tune:" not in capsys.readouterr().err


def test_cli_tune_readme_example_prints_the_warnings(tmp_path, capsys):
    """docs/tuning.md's nominal ``hic-sym tune --scenario hic --free W_v,B_d,K_d,M_d --nominal --out
    DIR``: exit 0, the warnings on stderr and in gains.json."""
    from hic_sym.cli import main

    assert main(["tune", "--scenario", "hic", "--free", "W_v,B_d,K_d,M_d", "--nominal", "--out",
                 str(tmp_path)]) == 0
    err = capsys.readouterr().err
    assert "hic-sym: warning: the tuned run's torque is saturated" in err
    assert "stiff position control, not impedance" in err
    kinds = {w["kind"] for w in json.loads((tmp_path / "gains.json").read_text())["warnings"]}
    assert kinds == {"bound", "saturation", "excursion", "regime"}


def test_cli_t_settle_past_the_run_is_one_line(tmp_path, capsys):
    from hic_sym.cli import main

    assert main(["tune", "--scenario", "hic", "--t-settle", "10", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == ("hic-sym: error: t_settle must be in [0, T) = [0, 4) s, the window the metrics "
                   "average over, got 10.0")


@pytest.mark.slow
def test_cli_docs_robust_example_converges(tmp_path, capsys):
    """docs/tuning.md's robust command with the joint-limit penalty (about 80 s): it converges, and
    warns that W_v[0] and W_v[1] sit on the 1e-3 bound."""
    from hic_sym.cli import main

    argv = ["tune", "--scenario", "hic", "--free", "W_v", "--nominal", "--robust", "32",
            "--weight", "limits=1",
            "--bound", "W_v=1e-3:10", "--out", str(tmp_path)]
    assert main(argv) == 0
    data = json.loads((tmp_path / "gains.json").read_text())
    assert data["status"] == "Solve_Succeeded"
    assert {(w["gain"], w["side"]) for w in data["warnings"] if w["kind"] == "bound"} == {
        ("W_v[0]", "lower"), ("W_v[1]", "lower")}
    # the documented metrics, to their printed digits (1.73 mm, 20.2 deg)
    assert data["metrics_after"]["tracking_mm"] == pytest.approx(1.73, abs=0.01)
    assert data["metrics_after"]["excursion_deg"] == pytest.approx(20.2, abs=0.1)


def test_a_run_without_divergence_bounds_is_costed(evaluator, hic_run):
    """E_max and p_max None (not checked): the metric horizon's bounds are inf, the cost is that of
    the run with the default bounds, which it does not reach (the same run: exact)."""
    free = runs.prepare("hic", True, {"E_max": None, "p_max": None})
    th = tune.theta_of(hic_run.args)
    assert tune.Evaluator(free, T_SETTLE, tune.DEFAULT_WEIGHTS).cost(th)[0] == evaluator.cost(th)[0]
