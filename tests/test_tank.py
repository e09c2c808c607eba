"""The energy tank (control.tank, issue 22) in the closed loop: off it is bitwise the loop without it,
its bound holds at every step, an ample tank changes nothing, and after a contact loss it stops the
force action. Runs on the interpreted horizon (the same graphs the generated C is made from)."""

import math

import numpy as np
import pytest

from hic_sym.control.tank import TankParams, smooth_step, tank_scaling_expr
from hic_sym.sim.closed_loop import build_closed_loop, build_horizon
from hic_sym.sim.environment import WallParams
from hic_sym.sim.runs import prepare
from hic_sym.sim.scenarios import PAPER_SCENARIOS
from hic_sym.sim.simulate import simulate
from hic_sym.studies.analysis import max_tracking_error, rms_force_error

T_LOSS = 2.0


def _horizon_outputs(fn, args):
    out = fn.call({**args, "noise": args["noise"].T})
    return {k: np.asarray(v) for k, v in out.items()}


@pytest.mark.parametrize("sampling", ["stage", "zoh"])
@pytest.mark.parametrize("sc", PAPER_SCENARIOS, ids=lambda s: s.label)
def test_tank_off_is_bitwise_the_loop_without_it(sc, sampling):
    """With the tank off and no t_loss, every output of the horizon is bitwise that of the loop built
    without the tank's link and the wall's time (``extensions=False``: the graph as it was before)."""
    p = prepare(sc, sc.jla, {"sampling": sampling, "T": 1.0})
    new = build_horizon(build_closed_loop(sampling=sampling), p.N)
    old = build_horizon(build_closed_loop(sampling=sampling, extensions=False), p.N)
    a, b = _horizon_outputs(new, p.args), _horizon_outputs(old, p.args)
    assert set(a) == set(b)
    for k in a:
        assert np.array_equal(a[k], b[k]), k  # bitwise: a product by exactly 1, a comparison with inf
    assert np.all(a["tank_state"][0] == p.args["tank"][1])  # off: E_t stays at E_t0


def _energy_bound_holds(r, tank: TankParams) -> None:
    E_t, W_out, W_in = r.tank.T
    # the bound of issue 22, at every step; 1e-9 J is the issue's tolerance (RK4's rounding on
    # sums of ~1e-2 J is ~1e-17 J)
    assert np.all(W_out <= tank.E_t0 + W_in + 1e-9)
    assert np.all(E_t >= tank.E_t_min - 1e-9) and np.all(E_t <= tank.E_t_max + 1e-9)
    # the bookkeeping: E_t = E_t0 + W_in - W_out (one RK4 on all three; rounding of a few ulps of 1e-2 J)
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
    tank = TankParams(**{k: v for k, v in kw.items() if k in ("tank", "E_t0", "E_t_max", "E_t_min", "tank_refill")})
    _energy_bound_holds(r, tank)
    assert r.tank[-1, 1] > 0.5 * (tank.E_t0 - tank.E_t_min)  # the run did draw on the tank: the test can fail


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


def contact_loss_figures(r, t_loss: float = T_LOSS, at_rest: float = 1e-3) -> dict:
    """After the loss, along the force axis y: the peak speed (m/s), the travel (path length, m), how
    far the hand went towards F_d (m), and the time from the loss to the last step moving faster
    than ``at_rest`` (s; the horizon's end if it never comes to rest)."""
    h = r.t[1] - r.t[0]
    y = r.x[round(t_loss / h):, 1]
    vy = np.abs(np.diff(y)) / h
    moving = np.nonzero(vy > at_rest)[0]
    return {"peak": float(vy.max()), "travel": float(np.abs(np.diff(y)).sum()), "down": float(y[0] - y.min()),
            "rest": float((moving[-1] + 1) * h) if len(moving) else 0.0}


@pytest.mark.parametrize("sampling", ["stage", "zoh"])
@pytest.mark.parametrize("T", [4.0, 6.0])
def test_contact_loss_the_tank_cuts_the_travel_to_a_fifth(T, sampling):
    """The wall gives way at t = 2 s in the HIC study (paper's gains): with the tank (its defaults) the
    hand's travel after the loss is at most 1/5 of the travel without it (issue 22's bar), over the
    study's 4 s and over 6 s."""
    without = contact_loss_figures(simulate("hic", backend="interpreted", t_loss=T_LOSS, T=T, sampling=sampling))
    r = simulate("hic", backend="interpreted", t_loss=T_LOSS, T=T, tank=1, sampling=sampling)
    tank = contact_loss_figures(r)
    _energy_bound_holds(r, TankParams(tank=1))
    # measured (docs/passivity.md), stage: T = 4 s: 0.283 m without, 0.035 m with (peak 0.223 and
    # 0.047 m/s); T = 6 s: 0.630 m and 0.079 m (peak 0.248 and 0.077 m/s)
    assert tank["travel"] <= without["travel"] / 5
    assert tank["peak"] < 0.5 * without["peak"]
    assert without["travel"] > 0.25  # without the tank the hand does run off (the case is a real one)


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
    assert np.all(g[Es <= 1.1] == 0) and np.all(g[Es >= 1.3] == 1)  # 0 at E_off = 1.1 > E_t_min, 1 from E_on = 1.3
    assert np.all(np.diff(g) >= 0)
    assert float(smooth_step(1.0)) == 1.0 and float(smooth_step(0.0)) == 0.0
    off = ca.Function("g", [E], [tank_scaling_expr(E, ca.DM([0, 0, 0, 0, 0]))])  # off: 1 even where the band is 0/0
    assert float(off(0.3)) == 1.0


@pytest.mark.parametrize("kw, field", [
    ({"tank": 2}, "tank"), ({"E_t0": -1.0}, "E_t0"), ({"E_t_max": 0.0}, "E_t_max"), ({"tank_refill": 1.5}, "tank_refill"),
    ({"E_t_min": 3.0, "E_t_max": 2.0}, "E_t_min"), ({"E_t0": 3.0, "E_t_max": 2.0}, "E_t0"), ({"E_t0": math.nan}, "E_t0"),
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


def test_the_device_tick_refuses_what_it_does_not_have():
    with pytest.raises(ValueError, match="t_loss"):
        simulate("hic", sampling="tick", t_loss=2.0)
    with pytest.raises(ValueError, match="tank"):
        simulate("hic", sampling="tick", tank=1)
