"""The energy tank (control.tank, issue 22) in the closed loop: off it is bitwise the loop without
it, its bound holds at every step, an ample tank changes nothing, and after a contact loss it stops
the force action. Runs on the interpreted horizon (the same graphs the generated C is made from)."""

import dataclasses
import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hic_sym.arm.params import ArmParams
from hic_sym.control.gains import ControllerGains
from hic_sym.control.tank import TankParams, capped_scaling_expr, smooth_step, tank_scaling_expr
from hic_sym.sim.closed_loop import build_closed_loop
from hic_sym.sim.environment import WallParams
from hic_sym.sim.horizon import build_horizon
from hic_sym.sim.runs import prepare
from hic_sym.sim.scenarios import PAPER_SCENARIOS
from hic_sym.sim.simulate import simulate, simulate_batch
from hic_sym.sim.step_size import StepSizeWarning
from hic_sym.studies.analysis import contact_loss_figures, max_tracking_error, rms_force_error

T_LOSS = 2.0


def _horizon_outputs(fn, args):
    out = fn.call({**args, "noise": args["noise"].T})
    return {k: np.asarray(v) for k, v in out.items()}


@pytest.mark.parametrize("sampling", ["stage", "zoh"])
@pytest.mark.parametrize("sc", PAPER_SCENARIOS, ids=lambda s: s.label)
def test_tank_off_is_bitwise_the_loop_without_it(sc, sampling):
    """With the tank off and no t_loss, every output of the horizon is bitwise that of the loop
    built without the tank's link and the wall's time (``extensions=False``: the graph as it was
    before)."""
    p = prepare(sc, sc.jla, {"sampling": sampling, "T": 1.0})
    new = build_horizon(build_closed_loop(sampling=sampling), p.N)
    old = build_horizon(build_closed_loop(sampling=sampling, extensions=False), p.N)
    a, b = _horizon_outputs(new, p.args), _horizon_outputs(old, p.args)
    assert set(a) == set(b)
    for k in a:
        # bitwise: a product by exactly 1, a comparison with inf
        assert np.array_equal(a[k], b[k]), k
    assert np.all(a["tank_state"][0] == p.args["tank"][1])  # off: E_t stays at E_t0


def _energy_bound_holds(r, tank: TankParams) -> None:
    E_t, W_out, W_in = r.tank.T
    # the bound of issue 22, at every step; 1e-9 J is the issue's tolerance (RK4's rounding on sums
    # of ~1e-2 J is ~1e-17 J)
    assert np.all(W_out <= tank.E_t0 + W_in + 1e-9)
    assert np.all(E_t >= tank.E_t_min - 1e-9) and np.all(E_t <= tank.E_t_max + 1e-9)
    # the bookkeeping: E_t = E_t0 + W_in - W_out (one RK4 on all three; rounding of a few ulps of
    # 1e-2 J)
    np.testing.assert_allclose(E_t, tank.E_t0 + W_in - W_out, rtol=0, atol=1e-12)
    assert np.all(np.diff(W_out) >= 0) and np.all(np.diff(W_in) >= 0)


@pytest.mark.parametrize("overrides", [
    {},
    {"tank_refill": 0.5, "E_t0": 0.01, "E_t_max": 0.05, "E_t_min": 0.002},
    {"sampling": "zoh", "tank_refill": 1.0},
    {"F_delay": 1, "K_e": 1e5, "h": 2e-4, "T": 3.0},
], ids=["defaults", "refill", "zoh", "stiff-delayed"])
def test_delivered_energy_is_bounded_at_every_step(overrides):
    """W_out <= E_t0 + W_in at every step, through a contact loss, with noise on the force sensor
    (seeded)."""
    kw = {"tank": 1, "t_loss": T_LOSS, "T": 4.0, **overrides}
    N = round(kw["T"] / kw.get("h", 1e-3))
    noise = np.random.default_rng(22).normal(0.0, 2.0, (N, 2))
    r = simulate("hic", backend="interpreted", on_divergence="keep", F_noise=noise, **kw)
    tank = TankParams(**{k: v for k, v in kw.items() if k in ("tank", "E_t0", "E_t_max", "E_t_min",
            "tank_refill")})
    _energy_bound_holds(r, tank)
    # the run did draw on the tank: the test can fail
    assert r.tank[-1, 1] > 0.5 * (tank.E_t0 - tank.E_t_min)


@pytest.mark.parametrize("sc", PAPER_SCENARIOS, ids=lambda s: s.label)
def test_ample_tank_leaves_the_paper_scenarios_within_one_percent(sc):
    """A tank that never falls below half full: tracking and force metrics within 1 % of the runs
    without it (in fact equal: gamma is exactly 1 above 30 %)."""
    off = simulate(sc, backend="interpreted")
    on = simulate(sc, backend="interpreted", tank=1, E_t0=10.0, E_t_max=10.0)
    assert np.all(on.tank[:, 0] >= 5.0)  # ample: never below half full
    assert abs(max_tracking_error(on) - max_tracking_error(off)) <= 0.01 * max_tracking_error(off)
    if sc.name == "hic":
        assert abs(rms_force_error(on) - rms_force_error(off)) <= 0.01 * rms_force_error(off)


@pytest.mark.parametrize("sampling", ["stage", "zoh"])
@pytest.mark.parametrize("T", [4.0, 6.0])
def test_contact_loss_the_tank_cuts_the_travel_to_a_fifth(T, sampling):
    """The wall gives way at t = 2 s in the HIC study (paper's gains): with the tank (its defaults)
    the hand's travel after the loss is at most 1/5 of the travel without it (issue 22's bar), over
    the study's 4 s and over 6 s."""
    without = contact_loss_figures(simulate("hic", backend="interpreted", t_loss=T_LOSS, T=T,
                                            sampling=sampling))
    r = simulate("hic", backend="interpreted", t_loss=T_LOSS, T=T, tank=1, sampling=sampling)
    tank = contact_loss_figures(r)
    _energy_bound_holds(r, TankParams(tank=1))
    # measured (docs/passivity.md), stage: T = 4 s: 0.283 m without, 0.035 m with (peak 0.223 and
    # 0.047 m/s); T = 6 s: 0.630 m and 0.079 m (peak 0.248 and 0.077 m/s)
    assert tank["travel"] <= without["travel"] / 5
    # the speed is cut too (measured 0.21 x), not only the path
    assert tank["peak"] < 0.5 * without["peak"]
    # without the tank the hand does run off (the case is a real one)
    assert without["travel"] > 0.25


def test_t_loss_removes_the_wall_from_then_on():
    before = simulate("hic", backend="interpreted", T=3.0)
    r = simulate("hic", backend="interpreted", T=3.0, t_loss=T_LOSS)
    k = round(T_LOSS / 1e-3)
    assert np.array_equal(r.F_e[:k], before.F_e[:k])  # the same run up to the loss, bitwise
    assert np.all(r.F_e[k:] == 0) and np.any(before.F_e[k:] != 0)


def test_smooth_scaling_is_within_bounds_and_zero_before_the_minimum():
    import casadi as ca

    E = ca.SX.sym("E")
    tank = ca.DM(TankParams(tank=1, E_t0=1.0, E_t_max=2.0, E_t_min=1.0).vector())
    f = ca.Function("g", [E], [tank_scaling_expr(E, tank)])
    Es = np.linspace(0.5, 2.5, 2001)
    g = np.array([float(f(e)) for e in Es])
    assert np.all((g >= 0) & (g <= 1))
    # 0 at E_off = 1.1 > E_t_min, 1 from E_on = 1.3
    assert np.all(g[Es <= 1.1] == 0) and np.all(g[Es >= 1.3] == 1)
    assert np.all(np.diff(g) >= 0)
    assert float(smooth_step(1.0)) == 1.0 and float(smooth_step(0.0)) == 0.0
    # off: 1 even where the band is 0/0
    off = ca.Function("g", [E], [tank_scaling_expr(E, ca.DM([0, 0, 0, 0, 0]))])
    assert float(off(0.3)) == 1.0


@pytest.mark.parametrize("kw, field", [
    ({"tank": 2}, "tank"), ({"E_t0": -1.0}, "E_t0"), ({"E_t_max": 0.0}, "E_t_max"),
    ({"tank_refill": 1.5}, "tank_refill"),
    ({"E_t_min": 3.0, "E_t_max": 2.0}, "E_t_min"), ({"E_t0": 3.0, "E_t_max": 2.0}, "E_t0"),
    ({"E_t0": math.nan}, "E_t0"),
])
def test_bad_tank_parameters_name_the_field(kw, field):
    with pytest.raises(ValueError, match=field):
        TankParams(**kw)
    with pytest.raises(ValueError, match=field):
        prepare("hic", True, kw)


def test_bad_t_loss_names_the_field():
    with pytest.raises(ValueError, match="t_loss"):
        WallParams(t_loss=math.nan)
    with pytest.raises(ValueError, match="t_loss"):
        prepare("hic", True, {"t_loss": "soon"})


def test_scenario_file_wall_gives_way_is_t_loss(tmp_path):
    """A scenario file's ``[wall] gives_way_at`` is the wall's t_loss: the run is bitwise that of
    the same file without it given t_loss as an override, and the wall's force is 0 from then on."""
    from hic_sym.sim.scenario_file import load_scenario_file

    text = ('S = [1, 0]\nF_d = [0, -30]\n[reference]\nkind = "line"\nstart = [0.425, 0.1299]\n'
            'end = [0.225, 0.1299]\nperiod = 4.0\n[wall]\nstiffness = 1e4\n')
    (tmp_path / "loss.toml").write_text(text + "gives_way_at = 2.0\n")
    (tmp_path / "wall.toml").write_text(text)
    sc = load_scenario_file(tmp_path / "loss.toml")
    assert sc.wall.t_loss == T_LOSS and math.isinf(load_scenario_file(tmp_path
            / "wall.toml").wall.t_loss)
    r = simulate(sc, T=2.5, tank=1)
    direct = simulate(load_scenario_file(tmp_path / "wall.toml"), T=2.5, tank=1, t_loss=T_LOSS)
    assert np.array_equal(r.x, direct.x) and np.array_equal(r.tank, direct.tank)
    k = round(T_LOSS / 1e-3)
    assert np.all(r.F_e[k:] == 0) and r.F_e[k - 1, 1] < 0


def test_device_tick_contact_loss_the_tank_cuts_the_travel_to_a_fifth():
    """sampling="tick" with a wall's t_loss: no force from the first tick at t_loss on; the tick's
    own tank cuts the travel after the loss to at most a fifth of the travel without it (issue 22's
    bar, on the device controller; measured: 0.325 m without, 0.046 m with)."""
    without = simulate("hic", sampling="tick", t_loss=T_LOSS)
    k = round(T_LOSS / 1e-3)
    # in contact up to the loss, none after
    assert np.all(without.F_e[k:] == 0) and without.F_e[k - 1, 1] < 0
    on = simulate("hic", sampling="tick", t_loss=T_LOSS, tank=1)
    E = on.tank[:, 0]
    assert np.all((E >= 0.0) & (E <= 0.3)) and E.min() < 0.05  # the tank drained, within its bounds
    assert contact_loss_figures(on)["travel"] <= contact_loss_figures(without)["travel"] / 5
    assert contact_loss_figures(without)["travel"] > 0.25  # without the tank the hand does run off


@settings(max_examples=400, deadline=None, derandomize=True)
@given(gamma=st.floats(0.0, 1.0), power=st.floats(allow_nan=True, allow_infinity=True),
       budget=st.one_of(st.floats(0.0, 1e12), st.just(math.inf)), on=st.sampled_from([0.0, 1.0]))
def test_capped_scaling_never_delivers_more_than_the_budget(gamma, power, budget, on):
    """The per-step cap (control.tank.capped_scaling_expr), over every scaling, power (NaN and
    infinities included) and budget: the capped gamma is in [0, gamma], delivers at most the
    budget (to one rounding of the division), and is gamma itself with the tank off or within the
    budget."""
    import casadi as ca

    g = float(ca.evalf(capped_scaling_expr(ca.DM(gamma), ca.DM(power), ca.DM(budget), ca.DM(on))))
    assert 0.0 <= g <= gamma
    if on == 0.0 or not gamma * power > budget:
        assert g == gamma  # bitwise: the cap acts only where the draw exceeds the budget
    elif math.isfinite(power):
        # budget / power * power: one rounding each way, relative; a subnormal quotient rounds by
        # up to half its 4.9e-324 spacing, absolute, which the product scales by the power
        assert g * power <= budget * (1 + 4e-16) + 2.5e-324 * power


def _random_batch(rng, n_runs: int, N: int, sampling: str) -> list[dict]:
    """Runs that try to break the tank's bound: the wall from soft to stiff, the sensor's delay over
    its whole range (0..3 steps, fractions included), noise up to 3 N, the patient's mass +-30 %,
    the impedance gains over three decades, the tank's size, floor and refill drawn too (seeded)."""
    P = ArmParams.paper()
    out = []
    for _ in range(n_runs):
        m = rng.uniform(0.7, 1.3)
        E_max = 10 ** rng.uniform(-2, 0)
        E_min = rng.uniform(0, 0.3) * E_max
        out.append({"K_e": 10 ** rng.uniform(3, 5), "F_delay": rng.uniform(0, 3),
                    "F_noise": rng.normal(0, 1, (N, 2)) * rng.uniform(0, 3),
                    "plant": dataclasses.replace(P, masses=tuple(np.array(P.masses) * m),
                                                 inertias=tuple(np.array(P.inertias) * m)),
                    # log-uniform per axis, from the paper's gains (M_d 5, B_d 200, K_d 3000) to
                    # beyond notebook 08's tuned ones (M_d 0.1, B_d 20..240, K_d up to 1e5)
                    "M_d": tuple(10 ** rng.uniform(-1.3, 1, 2)),
                    "B_d": tuple(10 ** rng.uniform(1, 3, 2)),
                    "K_d": tuple(10 ** rng.uniform(2, 5, 2)),
                    "tank": 1, "E_t_max": E_max, "E_t_min": E_min,
                    "E_t0": rng.uniform(E_min, E_max),
                    "tank_refill": rng.uniform(0, 1), "t_loss": rng.choice(
            [math.inf, rng.uniform(0.5, 3.5)]),
                    "sampling": sampling})
    return out


@pytest.mark.parametrize("sampling", ["stage", "zoh"])
def test_energy_bound_holds_in_every_run_at_every_step_under_random_inputs(sampling):
    """Issue 22's bar, tried to break: 200 seeded runs (``_random_batch``) of the compiled horizon,
    in each at every step W_out <= E_t0 + W_in to 1e-9 J, and E_t never below E_t_min, diverged runs
    included up to their first non-finite step. Before the per-step cap, 54 of notebook 08's 1000
    tuned-gain runs broke it (one step drew more than the tank held)."""
    N = 4000
    batch = _random_batch(np.random.default_rng(2222 + (sampling == "zoh")), 200, N, sampling)
    with warnings.catch_warnings():
        # the stiffest walls: kept, as notebook 05 keeps them
        warnings.simplefilter("ignore", StepSizeWarning)
        rs = simulate_batch("hic", batch, uncertain_plant=True, on_divergence="keep")
    drew = 0
    for b, r in zip(batch, rs):
        fin = np.all(np.isfinite(r.tank), axis=1)
        upto = len(fin) if fin.all() else int(np.argmin(fin))
        E_t, W_out, W_in = r.tank[:upto].T
        # 1e-9 J: the tolerance; the cap leaves one rounding of (E_t - E_t_min) / h * h
        assert np.all(W_out <= b["E_t0"] + W_in + 1e-9), b
        # the refill's cap too
        assert np.all(E_t >= b["E_t_min"] - 1e-9) and np.all(E_t <= b["E_t_max"] + 1e-9), b
        drew += E_t.min() < b["E_t_min"] + 0.35 * (b["E_t_max"] - b["E_t_min"])
    assert drew >= 20  # many runs did take their tank down into gamma's band: the test can fail


# ---- the tank in the device tick (hic_tick)
# -----------------------------------------------------------

TICK_STATE = {"q": [1.0, -1.0, -1.0], "dq": [0.1, -0.2, 0.3], "x_d": [0.42, 0.13],
              "F_e": [0.0, -20.0],
              "F_d": [0.0, -30.0], "S": [1.0, 0.0]}


def _tick_run(fn, rows, **inputs):
    """The tick (a casadi Function) over ``rows`` (dicts of inputs), the state carried: the
    outputs."""
    xs = np.zeros(fn.size1_in("xs"))
    outs = []
    for k, row in enumerate(rows):
        out = {key: np.asarray(v).ravel() for key, v in fn.call(
            {**inputs, "F_seq": float(k + 1), **row, "xs": xs}).items()}
        xs = out["xs_next"]
        outs.append(out)
    return outs


def test_tick_with_the_tank_off_is_bitwise_the_tick_without_it():
    """tank = 0: every output but the state's E_t is bitwise the tick built without the tank's link
    (``build_tick(tank=False)``, the law's graph as before the tank), over the recorded replay
    (first contact, the filter, the rate limit, faults and resets) and with the tank's other
    parameters anywhere in their ranges."""
    from hic_sym.control import tick
    from hic_sym.sim.device import REPLAY_FIELDS, replay_sequence

    rows = []
    for r in replay_sequence():
        pos, row = 0, {}
        for name, size in REPLAY_FIELDS:
            row[name] = r[pos:pos + size]
            pos += size
        rows.append(row)
    fn, ref = tick.build_tick(), tick.build_tick(tank=False)
    for params in ({}, {"E_t0": 0.01, "E_t_max": 0.5, "E_t_min": 0.0, "tank_refill": 1.0}):
        outs, refs = _tick_run(fn, rows, S=[1.0, 0.0], tank=0.0, **params), _tick_run(ref, rows,
                S=[1.0, 0.0], **params)
        for o, r in zip(outs, refs):
            for key in o:
                if key != "xs_next":
                    assert np.array_equal(o[key], r[key]), key
            assert np.array_equal(np.delete(o["xs_next"], tick.state_index(3, "E_t")),
                                  np.delete(r["xs_next"], tick.state_index(3, "E_t")))


def test_tick_tank_starts_at_E_t0_drains_and_stays_in_its_bounds():
    """tank = 1 in contact: E_t starts at E_t0, moves by dt (in - out) a tick (the closed loop's
    flows), stays within [E_t_min, E_t_max]; latched, it is held; the torque differs from the tank
    off only through gamma (E_t0 in the band: gamma < 1)."""
    from hic_sym.control import tick

    fn = tick.build_tick()
    # a joint sensor consistent with its rates: q advances by dq dt a tick (a constant q with these
    # rates would be a frozen sensor, SR-13)
    q0, dq = np.array(TICK_STATE["q"]), np.array(TICK_STATE["dq"])
    rows = [{**TICK_STATE, "q": list(q0 + k * 1e-3 * dq)} for k in range(300)]
    on = _tick_run(fn, rows, tank=1.0, E_t0=0.06)  # gamma(0.06) = 0.5 in [0, 0.3]
    off = _tick_run(fn, rows, tank=0.0, E_t0=0.06)
    i = tick.state_index(3, "E_t")
    E = np.array([o["xs_next"][i] for o in on])
    assert np.all((E >= 0.0) & (E <= 0.3))
    # it moves a tick's flow
    assert E[0] != 0.06 and abs(E[0] - 0.06) < 1e-3 and np.any(np.diff(E) != 0)
    assert np.all([o["xs_next"][i] == 0.06 for o in off])  # off: E_t held at E_t0
    assert not np.array_equal(on[-1]["tau"], off[-1]["tau"])
    bad = _tick_run(fn, [{**TICK_STATE, "F_e": [0.0, math.nan]}], tank=1.0, E_t0=0.06)
    assert bad[0]["latched"][0] == 1 and bad[0]["xs_next"][i] == 0.06  # latched: held, no flow


@pytest.mark.parametrize("build", ["double", "float32"])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, -1e-3, 2e9])
def test_tick_corrupted_E_t_is_the_reset_state_latched(build, bad):
    """SR-7: a NaN (or an infinity, or a value outside [0, 1e9]) in the state's E_t is a corrupted
    state: bit 1, the latch, the reset state (the reset seen as held high), finite outputs, the safe
    torque; the tank restarts at E_t0 under the latch, which only a rising edge of reset clears."""
    from hic_sym.codegen import build as codegen
    from hic_sym.codegen.runtime import CFunction
    from hic_sym.control import tick

    fn = (CFunction(codegen.library("hic_tick"), "hic_tick") if build == "double"
          else CFunction(codegen.library_f32(), "hic_tick", real=np.float32))
    fn.set(**TICK_STATE, tank=1.0, E_t0=0.125, reset=0.0)
    xs = np.zeros(fn.inputs["xs"].size)
    q0, dq = np.array(TICK_STATE["q"]), np.array(TICK_STATE["dq"])
    for k in range(20):  # q advances with dq: a plausible joint sensor (SR-13)
        xs = fn(copy=True, xs=xs, F_seq=float(k + 1), q=q0 + k * 1e-3 * dq)["xs_next"].astype(float)
    i = tick.state_index(3, "E_t")
    assert 0.0 <= xs[i] <= 0.3 and xs[tick.state_index(3, "latch")] == 0
    xs[i] = bad
    out = {k: v.astype(float) for k, v in fn(copy=True, xs=xs, F_seq=21.0,
                                             q=q0 + 20 * 1e-3 * dq).items()}
    assert all(np.all(np.isfinite(v)) for v in out.values())
    assert int(out["fault"][0]) & 1 and out["latched"][0] == 1
    # -D_safe dq, the default D_safe (float32: 6e-8)
    np.testing.assert_allclose(out["tau"], -ControllerGains().D_safe * np.array(TICK_STATE["dq"]),
                               rtol=1e-6)
    nxt = out["xs_next"]
    assert nxt[i] == 0.125  # restarted at E_t0, held under the latch
    np.testing.assert_array_equal(nxt[tick.state_index(3, "latch"):tick.state_index(3, "x_g")],
                                  [1.0, 21.0, 0.0, 1.0, 0.0])


def test_tick_device_run_with_the_tank():
    """simulate(..., sampling="tick", tank=1): the device controller runs the tank; E_t (logged at
    each step's start) stays within its bounds; an ample tank leaves the run as without it."""
    r = simulate("hic", sampling="tick", T=0.5, tank=1)
    E = r.tank[:, 0]
    assert E[0] == 0.3 and np.all((E >= 0.0) & (E <= 0.3)) and np.any(E < 0.3)
    ample = simulate("hic", sampling="tick", T=0.5, tank=1, E_t0=10.0, E_t_max=10.0)
    base = simulate("hic", sampling="tick", T=0.5)
    assert np.array_equal(ample.tau, base.tau)  # gamma = 1 exactly above 30 % of the tank


@settings(max_examples=300, deadline=None, derandomize=True)
@given(E=st.floats(allow_nan=True, allow_infinity=True), hi=st.floats(1e-6, 1e9),
       frac=st.floats(0.0, 0.999),
       on=st.sampled_from([0.0, 1.0]))
def test_tick_scaling_is_within_zero_and_one_for_every_energy(E, hi, frac, on):
    """gamma (the law's scaling in the tick and the closed loop) in [0, 1] for every E_t, NaN and
    infinities included, and every valid band; exactly 1 with the tank off."""
    import casadi as ca

    e = ca.SX.sym("E")
    tank = ca.DM([on, hi, hi, hi * frac, 0.0])
    g = float(ca.Function("g", [e], [tank_scaling_expr(e, tank)])(E))
    assert 0.0 <= g <= 1.0
    if on == 0.0:
        assert g == 1.0


@pytest.mark.parametrize("n", [2, 3, 4])
def test_null_space_power_is_its_torques_power_at_the_joints(n):
    """The tank's P_z (``governed_power_expr`` on b_z) against an independent reference: CasADi's
    derivative of the law's torque with respect to gamma, dq^T dtau/dgamma (the torque is affine in
    gamma), where the force-tracking action is 0 (S = (1, 1), or F_d = 0), so that the null-space
    task is all gamma scales; at seeded random states and gains, for the paper's arm and 2- and
    4-link arms (n = 2: no null space, both 0). Agreement to 1e-9 relative: the same linear algebra
    in another order (an LDL^T solve against AD through it). The force action is metered at the
    model's port, dx^T F_act, by definition (control.tank)."""
    import casadi as ca

    from hic_sym.arm.model import ArmModel
    from hic_sym.control.law import LawInputs, controller_expr, gain_symbols
    from hic_sym.control.tank import TankLink

    P = ArmParams.paper() if n == 3 else ArmParams(lengths=(0.3,) * n, masses=(1.0,) * n,
                                                   com=(0.15,) * n,
                                                    inertias=(0.01,) * n, q_min=(-2.5,) * n,
                                                    q_max=(2.5,) * n)
    model = ArmModel(P)
    g = gain_symbols(n)
    st_ = {k: ca.SX.sym(k, m) for k, m in (("q", n), ("dq", n), ("x_d", 2), ("dx_d", 2),
                                           ("ddx_d", 2), ("F_d", 2),
                                           ("F_e", 2))}
    gamma = ca.SX.sym("gamma")
    link = TankLink(gamma)
    # the law without its safety layer: there the torque limit's factor depends on gamma too, and
    # the tank meters at the factor's value (its share ``applied``), not through its derivative
    ctl = controller_expr(model, LawInputs(**st_, g=g), safety=False, tank=link)
    tau = ctl.outputs[0]
    dtau = ca.jacobian(tau, gamma)
    fn = ca.Function("p", [*st_.values(), gamma, *g.values()],
                     [ctl.law.power * ctl.applied, ca.dot(st_["dq"], dtau)])
    rng = np.random.default_rng(40 + n)
    base = ControllerGains.for_arm(P)
    checked = 0
    for _ in range(40):
        gains = {k: np.atleast_1d(np.asarray(getattr(base, k), dtype=float)) for k in g}
        for k in ("M_d", "B_d", "K_d"):
            gains[k] = gains[k] * 10 ** rng.uniform(-1.5, 1, gains[k].shape)
        position = rng.uniform() < 0.5
        gains["S"] = np.array([1.0, 1.0 if position else 0.0])
        q = rng.uniform(np.array(P.q_min) * 0.8, np.array(P.q_max) * 0.8)
        args = [q, rng.normal(0, 1, n), rng.uniform(0.2, 0.4, 2), rng.normal(0, 0.1, 2),
                rng.normal(0, 1, 2),
                np.array([0.0, -30.0 if position else 0.0]), np.array([0.0, rng.uniform(-60, 0)]),
                rng.uniform(0, 1)]
        metered, reference = (float(v) for v in fn(*args, *(gains[k] for k in g)))
        assert metered == pytest.approx(reference, rel=1e-9, abs=1e-9)
        checked += abs(reference) > 1e-3
    # the null-space task did work in most draws: the check can fail
    assert checked >= (30 if n > 2 else 0)


def test_sensor_reads_the_force_the_delay_ago():
    """``environment.sensor_expr``: F_delay = k steps reads the k-th sample exactly, a fraction the
    linear interpolation of its two neighbours (to rounding); ``check_delay`` refuses what is not a
    number of steps in [0, 3], naming F_delay and the value."""
    import casadi as ca

    from hic_sym.sim.environment import check_delay, sensor_expr

    F = [np.array([1.0, -2.0]), np.array([3.0, 5.0]), np.array([-7.0, 11.0]),
         np.array([13.0, -17.0])]
    past = ca.DM(np.concatenate(F[1:]))
    for k in range(4):
        assert np.array_equal(np.asarray(ca.evalf(sensor_expr(ca.DM(F[0]), past,
                ca.DM(k)))).ravel(), F[k])
    half = np.asarray(ca.evalf(sensor_expr(ca.DM(F[0]), past, ca.DM(1.5)))).ravel()
    # the weights 0.5 and 0.5, rounded
    np.testing.assert_allclose(half, 0.5 * (F[1] + F[2]), rtol=0, atol=1e-15)
    for bad in (-1, 3.5, "x", "1.5", math.nan, math.inf, True, None):
        with pytest.raises(ValueError, match="F_delay"):
            check_delay(bad)
    assert check_delay(2) == 2.0 and check_delay(np.float64(1.5)) == 1.5


def test_contact_loss_figures_on_a_known_trajectory():
    """``analysis.contact_loss_figures`` on a trajectory written by hand: in contact until t_loss =
    2 s, then down at 0.1 m/s for 0.5 s and still: peak 0.1 m/s, travel and depth 0.05 m, at rest
    0.5 s after the loss; still moving at the end: rest None; no loss in the run: a ValueError."""
    # (the default logs: the library the other tests load)
    r = simulate("hic", T=4.0, t_loss=T_LOSS)
    t = r.t
    y = np.full_like(t, 0.12)
    after = (t > T_LOSS) & (t <= T_LOSS + 0.5)
    y[after] -= 0.1 * (t[after] - T_LOSS)
    y[t > T_LOSS + 0.5] = 0.12 - 0.05
    x = np.column_stack([np.full_like(t, 0.3), y])
    f = contact_loss_figures(dataclasses.replace(r, x=x))
    # rounding of t = k h and of the differences: 1e-9
    assert f["peak"] == pytest.approx(0.1, abs=1e-9) and f["travel"] == pytest.approx(0.05,
            abs=1e-9)
    assert f["down"] == pytest.approx(0.05, abs=1e-9) and f["rest"] == pytest.approx(0.5, abs=1e-9)
    moving = np.column_stack([x[:, 0], 0.12 - 0.01 * np.maximum(t - T_LOSS, 0)])
    assert contact_loss_figures(dataclasses.replace(r, x=moving))["rest"] is None
    with pytest.raises(ValueError, match="t_loss"):
        contact_loss_figures(simulate("hic"))


def test_tick_reads_an_out_of_band_E_t_clipped():
    """An E_t in xs within its range but above the tank's band (a corrupted state, or the band
    lowered at run time) is used clipped to E_t_max: the tick's outputs are those of a full tank,
    and the next E_t is within the band. A tiny tank (1e-6 J) makes the per-step cap act at E_t_max,
    so an unclipped E_t (whose budget would be 1e9 W) would give another torque."""
    from hic_sym.control.tick import build_tick, state_index

    fn = build_tick(ArmParams.paper(), name="t")
    i, tank = state_index(3, "E_t"), {"tank": 1.0, "E_t0": 1e-6, "E_t_max": 1e-6}
    first = fn.call({**TICK_STATE, "F_seq": 1.0, **tank, "xs": np.zeros(fn.size1_in("xs"))})
    xs = np.asarray(first["xs_next"]).ravel()
    outs = {}
    for E in (1e-6, 1e6):
        xs_e = xs.copy()
        xs_e[i] = E
        outs[E] = {k: np.asarray(v).ravel() for k, v in fn.call(
            {**TICK_STATE, "F_seq": 2.0, **tank, "xs": xs_e}).items()}
    assert np.array_equal(outs[1e6]["tau"], outs[1e-6]["tau"]) and outs[1e6]["latched"][0] == 0
    assert 0.0 <= outs[1e6]["xs_next"][i] <= 1e-6


def _tick_fn(build: str):
    """The compiled tick of ``build`` ("double" or "float32") as a callable of keyword inputs."""
    from hic_sym.codegen import build as codegen
    from hic_sym.codegen.runtime import CFunction

    return (CFunction(codegen.library("hic_tick"), "hic_tick") if build == "double"
            else CFunction(codegen.library_f32(), "hic_tick", real=np.float32))


@pytest.mark.parametrize("build", ["double", "float32"])
def test_sr18_the_tank_pays_for_the_torque_the_rate_limit_holds(build):
    """SR-18 (issue 38: a tank of 0.28 J delivered 1.49 J at the default dtau_max, 125 J at 10 N
    m/s, because it metered the law's torque and the rate limit held more). One tick, the state's
    tau_prev 5 N m above the law's torque along dq, so the rate limit (1 N m a tick) holds 4 N m
    of it: against the same tick with the limit opened (dtau_max = 1e9 N m/s: the law's torque and
    the tank's draw for the governed actions alone), the tank pays dt max((tau - tau_law) . dq, 0)
    more; a tank that cannot pay it latches (bit 2048) with the safe torque and keeps E_t; the
    tank off, nothing of it."""
    from hic_sym.control import tick

    fn = _tick_fn(build)
    q0, dq = np.array(TICK_STATE["q"]), np.array(TICK_STATE["dq"])

    def call(xs, k, **kw):  # q advances with dq: a plausible joint sensor (SR-13)
        return {key: v.astype(float) for key, v in fn(
            copy=True, **{**TICK_STATE, "tank": 1.0, "E_t_max": 0.3, "reset": 0.0,
                          "dtau_max": 1000.0, **kw, "q": q0 + k * 1e-3 * dq}, xs=xs,
            F_seq=float(k + 1)).items()}  # (every input the test varies given: the C keeps them)

    xs = np.zeros(fn.inputs["xs"].size)
    for k in range(20):
        xs = call(xs, k)["xs_next"]
    iE, iT = tick.state_index(3, "E_t"), tick.state_index(3, "tau_prev")
    tau_law = call(xs, 20, dtau_max=1e9)["tau"]
    xs[iT:iT + 3] = tau_law + 5.0 * dq / np.linalg.norm(dq)
    # double: rounding of a few operations on 0.2 J; float32: a few ulps of 0.2 J (1.5e-8 each)
    tol = 1e-12 if build == "double" else 2e-7
    xs[iE] = 0.2
    law, held = call(xs, 20, dtau_max=1e9), call(xs, 20)
    P_lag = max(0.0, float((held["tau"] - law["tau"]) @ dq))
    assert P_lag > 1.0 and held["latched"][0] == 0  # the limit holds about 4 N m along dq
    assert held["xs_next"][iE] == pytest.approx(law["xs_next"][iE] - 1e-3 * P_lag, abs=tol)
    assert not int(held["fault"][0]) & tick.FAULT_TANK_OVERDRAWN
    xs[iE] = 1e-4  # less than the tick's lag (1e-3 P_lag, about 1.6e-3 J)
    empty = call(xs, 20)
    assert empty["latched"][0] == 1 and int(empty["fault"][0]) & tick.FAULT_TANK_OVERDRAWN
    # -D_safe dq, the default D_safe (float32: 6e-8)
    np.testing.assert_allclose(empty["tau"], -ControllerGains().D_safe * dq, rtol=1e-6)
    E_kept = xs[iE] if build == "double" else float(np.float32(xs[iE]))  # (as the build stores it)
    assert empty["xs_next"][iE] == E_kept  # latched: the tank keeps its energy
    off = call(xs, 20, tank=0.0)
    assert off["latched"][0] == 0 and not int(off["fault"][0]) & tick.FAULT_TANK_OVERDRAWN
    assert off["xs_next"][iE] == E_kept  # off: E_t held


_SR18_STATE: dict = {}


def _sr18_tick(build: str, xs=None, **kw) -> dict:
    """One tick of ``build`` at TICK_STATE (position control on both axes, no additional task: no
    governed action, so the tank's draw is the rate limit's alone), the observer off, the speed
    limit open; from a running state (20 plausible ticks) where ``xs`` is None."""
    fn = _tick_fn(build)
    base = {**TICK_STATE, "S": [1.0, 1.0], "jla": 0.0, "tank": 1.0, "E_t0": 0.3, "E_t_max": 0.3,
            "E_t_min": 0.0, "K_O": 0.0, "v_max": 1e9, "reset": 0.0, "dtau_max": 1000.0}
    if xs is None:
        if build not in _SR18_STATE:
            q0, dq = np.array(TICK_STATE["q"]), np.array(TICK_STATE["dq"])
            x = np.zeros(fn.inputs["xs"].size)
            for k in range(20):
                x = fn(copy=True, **{**base, "q": q0 + k * 1e-3 * dq}, xs=x,
                       F_seq=float(k + 1))["xs_next"].astype(float)
            _SR18_STATE[build] = x
        xs = _SR18_STATE[build]
    q = np.array(TICK_STATE["q"]) + 20 * 1e-3 * np.array(TICK_STATE["dq"])
    return {k: v.astype(float) for k, v in fn(copy=True, **{**base, "q": q, **kw}, xs=xs,
                                              F_seq=21.0).items()}


@settings(max_examples=300, deadline=None, derandomize=True)
@given(build=st.sampled_from(["double", "float32"]),
       offset=st.lists(st.floats(-20.0, 20.0), min_size=3, max_size=3),
       E_exp=st.floats(-6.0, -0.6), dtau_max=st.sampled_from([10.0, 100.0, 1000.0]))
def test_sr18_latches_where_the_tank_cannot_pay_the_lag_and_only_there(build, offset, E_exp,
                                                                       dtau_max):
    """SR-18 over drawn lags, energies and rate limits, both builds: with no governed action the
    tank's draw is the rate limit's lag power alone, P = max(min((tau - tau_law) . dq, tau . dq),
    0), recomputed here from the law's torque (the same tick with the rate limit opened) and
    SR-9's rate-limited step from it; the tick latches with bit 2048 where P dt > E_t and runs the
    rate-limited torque where P dt < E_t, E_t then lower by P dt (within 1e-4 of P dt and the
    builds' rounding)."""
    import spec_model

    from hic_sym.control import tick

    iE, iT = tick.state_index(3, "E_t"), tick.state_index(3, "tau_prev")
    E = 10.0 ** E_exp  # (log-uniform: a tick's lag, up to about 6e-3 J, against 1e-6 .. 0.25 J)
    law0 = _sr18_tick(build, dtau_max=1e9)
    xs = _SR18_STATE[build].copy()
    xs[iT:iT + 3] = law0["tau"] + np.asarray(offset)
    xs[iE] = E
    law, out = _sr18_tick(build, xs, dtau_max=1e9), _sr18_tick(build, xs, dtau_max=dtau_max)
    assert law["latched"][0] == 0
    dq = np.asarray(TICK_STATE["dq"], dtype=float)
    # from SR-9's rate-limited torque (the output is the safe torque where the tick latches)
    P = spec_model.lag_power(xs[iT:iT + 3], law["tau"], dq, dtau_max * 1e-3)
    E_read = float(np.float32(E)) if build == "float32" else E
    # the builds' rounding: of the torques' difference (float32: 1e-6 of 20 N m times |dq|) and of E
    tol = (1e-5 if build == "float32" else 1e-12) * (1 + 20 * float(np.abs(dq).sum())) * 1e-3
    bit = bool(int(out["fault"][0]) & tick.FAULT_TANK_OVERDRAWN)
    if P * 1e-3 > E_read + tol:
        assert bit and out["latched"][0] == 1 and out["xs_next"][iE] == E_read, (P, E_read)
    elif P * 1e-3 < E_read - tol:
        assert not bit and out["latched"][0] == 0, (P, E_read, out["fault"])
        assert out["xs_next"][iE] == pytest.approx(E_read - 1e-3 * P, abs=tol + 1e-4 * P * 1e-3)


def test_sr18_a_braking_torque_the_rate_limit_holds_costs_nothing():
    """The review's case: the first tick of an arm that moves (dq = (0.5, -0.5, 0.5) rad/s), the
    torque ramping from 0 at dtau_max = 100 N m/s towards the law's, which brakes: the rate limit
    withholds braking, but the torque it applies brakes too (tau . dq <= 0), so an all but empty
    tank (1e-4 J) pays nothing and does not latch (the first rule, charging the withheld braking,
    latched it with bit 2048, both builds)."""
    from hic_sym.control import tick

    for build in ("double", "float32"):
        fn = _tick_fn(build)
        dq = np.array([0.5, -0.5, 0.5])
        out = {k: v.astype(float) for k, v in fn(
            copy=True, **{**TICK_STATE, "S": [1.0, 1.0], "jla": 0.0, "tank": 1.0, "E_t0": 1e-4,
                          "E_t_max": 0.3, "E_t_min": 0.0, "K_O": 0.0, "v_max": 1e9, "reset": 0.0,
                          "dtau_max": 100.0, "dq": dq}, xs=np.zeros(fn.inputs["xs"].size),
            F_seq=1.0).items()}
        assert float(out["tau"] @ dq) <= 0 and int(out["fault"][0]) & tick.FAULT_RATE_LIMITED
        assert out["latched"][0] == 0 and not int(out["fault"][0]) & tick.FAULT_TANK_OVERDRAWN


def test_sr18_a_contact_loss_under_a_slow_rate_limit_latches_on_the_tank():
    """The device loop (sampling="tick"), the HIC study's wall lost at t_loss with the tank on
    (0.28 J) and dtau_max = 10 N m/s, the rate limit holding the pressing torque: the tank's latch
    (bit 2048) comes within 10 ms of the loss (measured 8 ms), before the hand's speed limit
    (SR-11, 10 ms without the tank), and the tank keeps its energy from then on."""
    from hic_sym.control import tick

    r = simulate("hic", sampling="tick", t_loss=T_LOSS, tank=1, E_t0=0.28, E_t_max=0.3,
                 dtau_max=10.0)
    fault = r.fault.astype(int)
    first = np.flatnonzero(fault & 1)
    assert first.size and fault[first[0]] & tick.FAULT_TANK_OVERDRAWN, np.unique(fault)
    assert T_LOSS <= r.t[first[0]] <= T_LOSS + 0.010, r.t[first[0]]
    assert np.all(r.tank[first[0] + 1:, 0] == r.tank[first[0] + 1, 0])  # latched: E_t kept
