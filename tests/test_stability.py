"""The device loop's stability certificate (``studies.linearize``, ``studies.stability``,
``studies.margin``) and the environment range (``sim.env_range``): the one-step map against the
device loop it linearizes, its Jacobian and the margin's gradient against central differences, the
rest points against their conditions, the prediction against device-loop simulations, and every bad
input named."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

import hic_sym
from hic_sym.arm.model import inertial_vector
from hic_sym.sim.env_range import EnvironmentRange, parse_range
from hic_sym.sim.references import Reference
from hic_sym.sim.runs import prepare
from hic_sym.sim.scenario_file import scenario_from_dict
from hic_sym.studies import linearize as lin
from hic_sym.studies.cost import theta_of
from hic_sym.studies.margin import MarginConstraints
from hic_sym.studies.stability import check_margin, stability_map
from hic_sym.studies.stability_result import EXCLUDE_BAND
from hic_sym.studies.tuning import load_overrides

DATA = Path(__file__).parent / "data"
# precise on the nominal model, unstable on the device
STAGE = load_overrides(DATA / "stage_tuned_gains.json")


def test_the_default_range_covers_the_issue_range():
    env = EnvironmentRange()
    assert env.walls[0] <= 1e3 and env.walls[1] >= 1e5
    assert env.delays[0] <= 0 and env.delays[1] >= 3
    assert env.mass_spread >= 0.3 and env.noise >= 1.0
    assert hic_sym.scenario("hic").env == env
    assert len(env.grid()) == 60  # 5 walls x 4 delays x 3 mass scales: the bar's grid


@pytest.mark.parametrize("kw, text", [
    ({"walls": (1e5, 1e3)}, "walls (--walls): LO must not exceed HI, got 100000:1000"),
    ({"walls": (-1.0, 1e3)}, "walls (--walls) must not be negative, got -1:1000"),
    ({"delays": (0.0, "x")}, "delays (--delays) must be a number, got 'x'"),
    ({"mass_spread": 1.5}, "mass_spread (--mass-spread) must be in [0, 0.9]"),
    ({"noise": -0.5}, "noise (--noise) must be a force-noise sigma >= 0 (N), got -0.5"),
    ({"noise": math.nan}, "noise (--noise) must be finite, got nan"),
])
def test_a_bad_range_names_the_field_and_the_value(kw, text):
    with pytest.raises(ValueError) as e:
        EnvironmentRange(**kw)
    assert text in str(e.value)


def test_a_delay_beyond_the_sensor_line_is_refused():
    with pytest.raises(ValueError,
                       match=r"delays \(--delays\): 5 ms is 5 steps of h = "
                             r"0.001 s; .* at most 3 steps"):
        EnvironmentRange(delays=(0, 5)).check_steps(1e-3)
    assert EnvironmentRange(delays=(0, 3)).check_steps(1e-3) == (0.0, 3.0)
    # 1 ms is 2 steps at 2 kHz
    assert EnvironmentRange(delays=(0, 1)).check_steps(0.5e-3) == (0.0, 2.0)


@pytest.mark.parametrize("text, flag, msg", [("1e5:1e3", "--walls", "LO must not exceed HI"),
                                             ("a:b", "--walls", "--walls must be LO:HI"),
                                             ("1:2:3", "--delays", "LO:HI")])
def test_parse_range_names_the_flag(text, flag, msg):
    with pytest.raises(ValueError, match=msg) as e:
        parse_range(text, flag)
    assert flag in str(e.value)
    assert parse_range("1e3:1e5", "--walls") == (1e3, 1e5) and parse_range("2",
            "--delays") == (2.0, 2.0)


@pytest.mark.parametrize("bad", [0.0, 1.0, -0.1, math.nan, "0.1", True])
def test_a_margin_outside_the_open_interval_is_refused(bad):
    with pytest.raises(ValueError,
                       match=r"--margin must be a stability margin 1 - rho in \(0, 1\)"):
        check_margin(bad, "--margin")


def test_the_environment_table_of_a_scenario_file():
    ref = {"kind": "line", "start": [0.425, 0.1299], "end": [0.225, 0.1299], "period": 4.0}
    sc = scenario_from_dict({"reference": ref, "environment": {"walls": [2e3, 5e4],
            "delays": [0, 2]}})
    assert sc.env == EnvironmentRange(walls=(2e3, 5e4), delays=(0.0, 2.0))
    assert EnvironmentRange.from_dict(sc.env.as_dict()) == sc.env  # gains.json's record reads back
    with pytest.raises(ValueError, match=r"x.toml: \[environment\]: unknown key 'wals'"):
        scenario_from_dict({"reference": ref, "environment": {"wals": [1, 2]}}, where="x.toml: ")
    with pytest.raises(ValueError,
                       match=r"x.toml: \[environment\]: delays \(--delays\): 4 ms is 4 steps"):
        scenario_from_dict({"reference": ref, "environment": {"delays": [0, 4]}}, where="x.toml: ")


def test_draws_are_seeded_and_inside_the_range():
    env, arm = EnvironmentRange(), hic_sym.ArmParams.paper()
    a, b = env.draws(50, 7, arm, 1e-3, 10), env.draws(50, 7, arm, 1e-3, 10)
    assert all(x["K_e"] == y["K_e"] and np.array_equal(x["F_noise"], y["F_noise"]) for x,
               y in zip(a, b))
    K = np.array([d["K_e"] for d in a])
    # log-uniform spreads over decades
    assert K.min() >= 1e3 and K.max() <= 1e5 and K.min() < 3e3 and K.max() > 3e4
    for d in a:
        assert 0 <= d["F_delay"] <= 3
        ratio = np.array(d["plant"].masses) / np.array(arm.masses)
        assert np.all((ratio >= 0.7) & (ratio <= 1.3))
        assert d["F_noise"].shape == (10, 2)


@pytest.fixture(scope="module")
def paper_step():
    run = prepare("hic", True, {"sampling": "tick"})
    return run, lin.device_step(run.ctrl)


def _args(run, K_e=1e4, delay=0.0, t=0.0, scale=1.0, gains=None):
    a = {k: np.asarray(v, dtype=float).ravel() for k, v in run.args.items()}
    a.update({k: np.atleast_1d(np.asarray(v, dtype=float)) for k, v in (gains or {}).items()})
    op = lin.reference_at(run.args["ref"], t)
    plant = EnvironmentRange().plant(run.ctrl, scale)
    return {**{k: a[k] for k in lin.STEP_INPUTS if k in a},
            "wall": np.array([a["wall"][0], K_e, 0.0]),
            "x_d": np.array(op.x_d), "F_d": np.array(op.F_d), "F_delay": float(delay),
            "inertial": inertial_vector(plant)}


def test_the_rest_point_holds_its_conditions(paper_step):
    run, step = paper_step
    for K_e in (1e3, 1e5):
        args = _args(run, K_e)
        eq = lin.contact_equilibrium(step, run.ctrl, args, run.sc.q0)
        assert eq.residual < 1e-12  # a fixed point of the map: Newton's residual at rounding
        assert eq.x[0] == pytest.approx(args["x_d"][0], abs=1e-12)  # the position axis at x_d
        # the wall presses F_d (N, to rounding)
        assert eq.F_e[1] == pytest.approx(args["F_d"][1], abs=1e-9)
        # the depth F_d / K_e
        assert eq.x[1] == pytest.approx(run.args["wall"][0] + args["F_d"][1] / K_e, abs=1e-12)


def test_no_rest_point_on_a_force_axis_without_a_wall(paper_step):
    run, step = paper_step
    with pytest.raises(ValueError, match="the force-controlled axis y meets no wall"):
        lin.contact_equilibrium(step, run.ctrl, _args(run, K_e=0.0), run.sc.q0)


def test_the_map_is_the_device_loop(paper_step):
    """50 steps of the map from the device loop's own start (the sensor's line and the filter at the
    first reading, no torque yet) against ``simulate(sampling="tick", python_loop=True)``, the
    Python loop over the compiled tick, with the reference frozen: the same operations in another
    graph."""
    z, r, _, _ = _map_and_loop(paper_step, _args(paper_step[0], 1e4), {})
    # the same tick and RK4 step, evaluated by CasADi's VM here and by the compiled C there:
    # rounding
    assert np.max(np.abs(z[:3] - r.q[50])) < 1e-12 and np.max(np.abs(z[3:6] - r.dq[50])) < 1e-9


def _map_and_loop(paper_step, args: dict, shaping: dict):
    """The map stepped 50 times from its contact rest point moved by (2, -1, 3) mm-rad, and the
    device loop (a Python loop over the compiled tick, ``shaping`` its tick settings) from the
    same start: (the map's state after 50 steps, the loop's run, the rest point, the map's other
    inputs)."""
    run, step = paper_step
    eq = lin.contact_equilibrium(step, run.ctrl, args, run.sc.q0)
    q0 = tuple(eq.z[:3] + np.array([0.002, -0.001, 0.003]))
    # (the governor opened: the map's tick runs on, its reference at x_d, where the loop's first
    # tick would start the reference from the hand, 1 mm off here)
    r = hic_sym.simulate("hic", sampling="tick", python_loop=True, T=0.05, q0=q0, v_ref_max=1e9,
                         ref=Reference(c=tuple(args["x_d"]), c_F=tuple(args["F_d"]), w=0.0),
                         **shaping)
    F0 = r.F_e[0]
    z = np.concatenate([q0, np.zeros(3), np.tile(F0, 3), F0, np.zeros(3), np.zeros(2)])
    rest = [args[k] for k in lin.STEP_INPUTS[1:]]
    for _ in range(50):
        z = np.asarray(step(z, *rest)[0]).ravel()
    return z, r, eq, rest


@pytest.mark.parametrize("shaping", [{"K_I": 7.0, "F_axes_only": 1.0},
                                     {"K_I": 50.0, "F_i_max": 0.5}])
def test_the_map_with_the_force_integral_is_the_device_loop(paper_step, shaping):
    """SR-15, SR-16 in the certificate: with the force integral on (and the force feedback on the
    force axes only) the map, its state carrying F_i, is still the device loop over 50 steps (as
    ``test_the_map_is_the_device_loop``; the soft start off: the map's is complete), F_i included,
    and its Jacobian's columns for F_i are the map's central differences."""
    run, step = paper_step
    args = {**_args(run, 1e4), **{k: np.array([v]) for k, v in shaping.items()}}
    z, r, eq, rest = _map_and_loop(paper_step, args, shaping)
    # the same tick and RK4 step, evaluated by CasADi's VM here and by the compiled C there:
    # rounding (as test_the_map_is_the_device_loop)
    assert np.max(np.abs(z[:3] - r.q[50])) < 1e-12 and np.max(np.abs(z[3:6] - r.dq[50])) < 1e-9
    assert z[-1] != 0 and z[-2] == 0  # the integral ran on the force axis y, none on x
    A = np.asarray(step(eq.z, *rest)[1])
    for j in (len(eq.z) - 1,):  # F_i on y
        e = np.zeros(len(eq.z))
        e[j] = 1e-3  # N: the integral's scale
        fd = (np.asarray(step(eq.z + e, *rest)[0]) - np.asarray(step(eq.z - e, *rest)[0])).ravel()
        # central differences of a map smooth in F_i (no clip active at the rest point): rounding
        # ~1e-16 |z| / 1e-3 amplified by the wall's stiffness in the rates, 1e-7 of the largest
        assert np.allclose(A[:, j] * 2e-3, fd, rtol=0, atol=1e-7 * np.max(np.abs(fd)))


def test_the_jacobian_is_the_derivative_of_the_map(paper_step):
    run, step = paper_step
    args = _args(run, 3e4, delay=1.5)
    rest = [args[k] for k in lin.STEP_INPUTS[1:]]
    eq = lin.contact_equilibrium(step, run.ctrl, args, run.sc.q0)
    A = np.asarray(step(eq.z, *rest)[1])
    rng = np.random.default_rng(3)
    for _ in range(3):
        v = rng.normal(size=len(eq.z)) * np.r_[np.full(6, 1e-3), np.full(8, 1.0), np.full(3, 0.1),
                                                  np.full(2, 1.0)]
        d = 1e-3  # v is already small (1e-3 rad, 1 N, 0.1 N m): a step of 1e-6 rad in q
        fd = (np.asarray(step(eq.z + d * v, *rest)[0]) - np.asarray(
            step(eq.z - d * v, *rest)[0])).ravel() / (2 * d)
        # central differences: truncation ~d^2 times the third derivative (1e-9 of |fd| measured
        # here) and rounding ~1e-16 |z| / d (the wall's 3e4 N/m amplifies it in the rates): 1e-7 of
        # the largest entry
        assert np.allclose(A @ v, fd, rtol=0, atol=1e-7 * np.max(np.abs(fd)))
    assert lin.radius_of(step, eq.z, *rest)[0] == pytest.approx(
        np.max(np.abs(np.linalg.eigvals(A))), rel=1e-12)


def test_the_margins_gradient_matches_central_differences():
    run = prepare("hic", True, {"sampling": "tick", "W_v": (0.1,) * 3}, uncertain_plant=True)
    cons = MarginConstraints(run, EnvironmentRange(walls=(1e3, 1e5), delays=(0, 3),
                                                   mass_spread=0.0), 1e-3, n_path=1)
    th = theta_of(run.args)
    rho, jac = cons.jacobian(th)
    # the two paths to the same eigenvalues
    assert np.allclose(rho, cons.radii(th), rtol=0, atol=1e-14)
    names = ["W_v"] * 3 + ["B_d"] * 2 + ["K_d"] * 2 + ["M_d"] * 2
    from hic_sym.control.law import GAIN_NAMES, gain_sizes
    sizes = gain_sizes(3)
    off = dict(zip(GAIN_NAMES, np.cumsum([0] + [sizes[k] for k in GAIN_NAMES])))
    seen, moved = {}, []
    for name in names:
        j = off[name] + seen.get(name, 0)
        seen[name] = seen.get(name, 0) + 1
        d = 1e-5 * th[j]
        tp, tm = th.copy(), th.copy()
        tp[j] += d
        tm[j] -= d
        fd = (cons.radii(tp) - cons.radii(tm)) / (2 * d)
        # the first-order eigenvalue sensitivity against central differences of the moduli:
        # truncation (d/g)^2 times the modulus' curvature, measured at ~2e-5 of the largest entry
        # here; rounding of the eigenvalues (~1e-14 for these 19 x 19 Jacobians) over 2 d (~1e-4):
        # 1e-9 absolute
        assert np.allclose(jac[:, j], fd, rtol=0, atol=1e-4 * np.abs(fd).max() + 1e-9), (name, fd,
                jac[:, j])
        moved.append(th[j] * np.abs(fd).max())
    # the radius moves with the gains (per unit of their log): the check is not of zeros
    assert max(moved) > 1e-3


@pytest.fixture(scope="module")
def stage_map():
    return stability_map("hic", True, **STAGE)


def test_stage_tuned_gains_are_not_stable_over_the_range(stage_map):
    m = stage_map
    assert not m.holds and len(m.points) == 60
    worst = m.worst
    # the stiff wall: the contact mode at ~1.2-1.27 per tick
    assert worst.rho > 1.1 and worst.K_e == 1e5
    assert "NOT stable" in m.verdict() and "K_e 100000 N/m" in m.verdict()
    # the nominal wall without delay (issue 35: 'diverge even with stage' from 1 ms on 1e4 N/m)
    nominal = next(p for p in m.points if p.K_e == 1e4 and p.delay_ms == 0 and p.mass_scale == 1.0)
    delayed = next(p for p in m.points if p.K_e == 1e4 and p.delay_ms == 3 and p.mass_scale == 1.0)
    assert delayed.rho > 1.02 and delayed.rho > nominal.rho


def test_the_prediction_agrees_with_simulation(stage_map):
    """rho < 1 iff the device simulation settles, outside +-EXCLUDE_BAND of 1 over the simulated
    span (the bar: >= 97 %); every point is simulated (the worst rest pose inside the joint limits
    exists at every point)."""
    ag = stage_map.agreement()
    assert ag["not_simulated"] == 0
    assert ag["compared"] >= 25  # the stiff walls' points are far outside the band
    assert ag["agreed"] >= 0.97 * ag["compared"], (ag, [
        p for p in stage_map.points if p.agrees is False])
    for p in stage_map.points:
        if p.agrees is None:
            assert (p.settled is None or abs(p.rho_simulated ** p.span_ticks - 1) <= EXCLUDE_BAND
                    or p.window_periods < 1)


def test_the_csv_rows_carry_every_point(stage_map):
    rows = stage_map.rows()
    assert len(rows) == 60 and {"K_e", "delay_ms", "mass_scale", "rho", "margin", "settled",
                                "agrees"} <= set(rows[0])
    assert all(r["margin"] == pytest.approx(1 - r["rho"], abs=1e-15) for r in rows)
    summary = stage_map.summary()
    assert json.loads(json.dumps(summary, default=float))["holds"] is False


def test_a_sweep_spec_takes_the_range():
    """A sweep's ``[environment]`` table is the same range, drawn: the bounds the range declares,
    the delay in steps of the spec's h; an input the range draws may not be set elsewhere in the
    spec."""
    from hic_sym.studies.spec import load_spec
    from hic_sym.studies.sweep_spec import SpecError

    spec = load_spec('scenario = "hic"\nruns = 8\n[fixed]\nh = 5e-4\nsampling = "tick"\n'
                     '[environment]\nwalls = [2e3, 5e4]\ndelays = [0, '
                     '1]\nmass_spread = 0.2\nnoise = 0.5\n')
    got = {v.name: (v.dist, v.low, v.high) for v in spec.vary}
    assert got == {"K_e": ("loguniform", 2e3, 5e4), "B_e": ("uniform", 0.0, 0.0),
                   "F_delay": ("uniform", 0.0, 2.0),
                   # 1 ms at 2 kHz: 2 steps
                   "mass_scale": ("uniform", 0.8, 1.2), "noise_sigma": ("uniform", 0.0, 0.5)}
    with pytest.raises(SpecError, match=r"\[environment\] draws K_e, which is also in \[vary\]"):
        load_spec(
            'scenario = "hic"\n[vary.K_e]\ndist = "uniform"\nlow = 1\nhigh = '
            '2\n[environment]\nnoise = 0.1\n')
    with pytest.raises(SpecError, match=r"\[environment\]: unknown key 'delay'"):
        load_spec('scenario = "hic"\n[environment]\ndelay = [0, 1]\n')


def test_a_finer_step_keeps_the_default_range_within_the_sensor_line():
    """A scenario file at h = 0.5 ms without an [environment] table loads: the default's delays
    end at the line's 3 steps (1.5 ms); one that asks for 3 ms at that h is refused, naming the
    table."""
    ref = {"kind": "line", "start": [0.425, 0.1299], "end": [0.225, 0.1299], "period": 4.0}
    assert scenario_from_dict({"reference": ref, "h": 5e-4}).env.delays == (0.0, 1.5)
    with pytest.raises(ValueError, match=r"\[environment\]: delays \(--delays\): 3 ms is 6 steps"):
        scenario_from_dict({"reference": ref, "h": 5e-4, "environment": {"delays": [0, 3]}})


def test_free_space_rest_points_say_the_walls_are_never_touched():
    """The IC study (position on both axes, free space): its rest points do not touch a wall, which
    the map says; every wall then gives the same rho (the walls are not in the loop)."""
    m = stability_map("ic", True, env=EnvironmentRange(delays=(0, 0), mass_spread=0.0), n_walls=3,
                      W_v=(0.1,) * 3)
    assert any("never touched" in note for note in m.notes)
    assert len({round(p.rho, 12) for p in m.points}) == 1


LIGHT_ARM = ["--urdf", str(DATA / "double_pendulum.urdf"), "--tip-offset", "0,0,0.2",
             "--joint-limit", "joint1=-3:3",
             "--joint-limit", "joint2=-3:3"]


def test_a_light_two_link_arm_from_a_urdf():
    """The double pendulum (0.27 and 0.33 kg links, gravity in its plane) pressing 10 N: with the
    package's default M_d = 5 kg a 30 % lighter plant's gravity error, through M_d, lifts the hand
    off the wall (no rest point: rho inf, said); with M_d = 0.5 kg every point has a rest point, and
    prediction and simulation agree wherever they are compared."""
    import argparse

    from hic_sym.options import arm_from_args
    from hic_sym.sim.scenario_file import load_scenario_file

    ns = argparse.Namespace(urdf=LIGHT_ARM[1], base_link=None, tip_link=None, tip_offset="0,0,0.2",
                            joint_limit=["joint1=-3:3", "joint2=-3:3"], gravity=None, friction=None)
    arm = arm_from_args(ns)
    sc = load_scenario_file(Path(__file__).parents[1] / "examples" / "double_pendulum_press.toml")
    heavy = stability_map(sc, False, ctrl=arm, W_v=(0.1, 0.1))
    assert not heavy.holds and heavy.worst.rho == math.inf and heavy.worst.mass_scale == 0.7
    assert "no rest point of the device loop on the wall" in heavy.why()
    # the gains a range tuning of this arm found from M_d = 0.5 kg (hic-sym tune ... --gain M_d=0.5,
    # 20 iterations): inputs here, rounded
    light = stability_map(sc, False, ctrl=arm, W_v=(0.0661, 0.0424), M_d=(0.420, 0.113),
                          B_d=(191.5, 195.3),
                          K_d=(3671.0, 3000.0))
    assert light.holds and all(
        math.isfinite(p.rho) for p in light.points) and len(light.points) == 60
    ag = light.agreement()
    assert ag["disagreed"] == 0 and ag["compared"] >= 10 and ag["not_simulated"] == 0
    # and a stiffer x target on it: unstable somewhere, said, and still no disagreement
    stiff = stability_map(sc, False, ctrl=arm, W_v=(0.1, 0.1), M_d=(0.5, 0.5), K_d=(3e4, 3000.0))
    assert stiff.agreement()["disagreed"] == 0


def test_a_real_mode_is_worded_without_a_period():
    from hic_sym.studies.stability_result import mode_words

    assert "a real mode (a drift, no oscillation" in mode_words(1e3, 0.0, 1.0, 0.0, 1.0001, 1e-3)
    assert "the contact mode at 85.6 Hz" in mode_words(1e5, 2.0, 0.7, 85.6, 1.27, 1e-3)


def test_what_the_simulations_cannot_decide_is_not_counted():
    """A point is compared when its predicted change over the compared span, rho ** span_ticks,
    is outside EXCLUDE_BAND of 1 and its top mode has at least one period in a compared quarter;
    the band a tick would exclude every stable point of a 1 kHz loop (rho 0.999 a tick)."""
    from hic_sym.studies.stability_result import PointResult

    def point(rho, settled, periods=math.inf, span=2000.0):
        return PointResult(1e4, 0.0, 0.0, 1.0, rho, 0.0, rho_simulated=rho, settled=settled,
                           span_ticks=span, window_periods=periods)

    assert abs(0.999 - 1) <= EXCLUDE_BAND  # inside a tick's band, yet 0.999 ** 2000 = 0.135
    assert point(0.999, True).agrees is True and point(0.999, False).agrees is False
    assert point(1.001, False).agrees is True and point(1.001, True).agrees is False
    assert point(0.99999, True).agrees is None  # 0.98 over the span: in the band
    assert point(0.999, True, span=10.0).agrees is None  # a short run: 0.99 over it
    assert point(0.999, True, periods=0.5).agrees is None  # half a period in a quarter
    assert point(0.999, None).agrees is None  # not simulated


def test_a_run_long_enough_for_the_paper_s_slow_mode_decides_every_point():
    """The same map of the paper's gains with T = 60 s: a quarter is 15 s, 1.5 to 2.1 periods of
    the ~0.1-Hz self-motion, and rho ** 30000 is far outside the band: every point is counted, none
    settles (rho > 1 a tick at each), and prediction and simulation agree on all."""
    m = hic_sym.stability_map("hic", n_walls=2, n_delays=2, T=60.0)
    ag = m.agreement()
    assert ag["compared"] == ag["agreed"] == len(m.points) > 0, ag
    assert all(p.rho > 1 and p.settled is False and p.window_periods >= 1 for p in m.points)


def test_a_map_whose_simulations_all_go_uncounted_says_none_cross_checks():
    """The paper's gains: every point's rho a tick within 0.02 of 1 (slow growth: rho ** 2000 above
    1.1), but its top mode is the self-motion at about 0.1 Hz, less than one period in a 1-s
    quarter of the 4-s run: none is counted, and the verdict says so instead of "agree on 0 of 0
    points"."""
    m = hic_sym.stability_map("hic", n_walls=2, n_delays=2)
    ag = m.agreement()
    assert ag["compared"] == 0 and ag["excluded"] == len(m.points) > 0, ag
    assert all(p.rho_over_span > 1 + EXCLUDE_BAND and p.window_periods < 1 for p in m.points)
    assert ("agree on 0 of 0" not in m.verdict()
            and "none cross-checks the prediction" in m.verdict())
