"""simulate() and controller(): arguments are checked and named in the errors."""

import math

import numpy as np
import pytest

import hic_sym


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"q0": (math.nan, 0.0, 0.0)}, "q0"),
        ({"q0": (0.0, math.inf, 0.0)}, "q0"),
        ({"q0": (0.0, 0.0)}, "q0"),
        ({"dq0": (0.0, math.nan, 0.0)}, "dq0"),
        ({"h": 0.0}, "h"),
        ({"h": -1e-3}, "h"),
        ({"h": math.nan}, "h"),
        ({"T": math.inf}, "T"),
        ({"T": -4.0}, "T"),
        ({"T": 4.0, "h": 3e-3}, "whole number"),
        ({"K_e": -1.0}, "K_e"),
        ({"W_v": (20.0, 0.0, 20.0)}, "W_v"),
        ({"colour": 1}, "colour"),
    ],
)
def test_simulate_rejects_bad_input(kwargs, field):
    with pytest.raises(ValueError, match=field):
        hic_sym.simulate("ic", **kwargs)


def test_unknown_scenario_and_backend():
    with pytest.raises(ValueError, match="scenario"):
        hic_sym.simulate("walk")
    with pytest.raises(ValueError, match="backend"):
        hic_sym.simulate("ic", backend="gpu")
    with pytest.raises(ValueError, match="backend"):
        hic_sym.controller("gpu")


def test_result_shape_and_start():
    r = hic_sym.simulate("hic", T=0.1, h=1e-3, backend="interpreted")
    assert r.t.shape == (101,) and r.q.shape == (101, 3) and r.tau.shape == (101, 3)
    assert r.t[-1] == pytest.approx(0.1, abs=1e-15)
    np.testing.assert_array_equal(r.q[0], [math.pi / 3, -math.pi / 3, -math.pi / 3])
    # the paper's printed initial hand position, to its 4 decimals
    np.testing.assert_allclose(r.x[0], hic_sym.studies.paper.PRINTED_INITIAL_HAND, atol=5e-5)
    assert r.scenario.S == (1.0, 0.0) and r.scenario.label == "hic_jla"


def test_other_horizon_compiles_on_demand():
    r = hic_sym.simulate("ic", T=0.5)
    assert r.backend == "compiled" and r.t.shape == (501,)
    ref = hic_sym.simulate("ic", T=0.5, backend="interpreted")
    # same arithmetic, see test_codegen
    np.testing.assert_allclose(r.q, ref.q, rtol=1e-12, atol=1e-12)


def test_batch_equals_single_runs():
    """simulate_batch maps the same compiled horizon: each run equals its own simulate() bitwise."""
    batch = [{"W_v": (w,) * 3} for w in (20.0, 1.0, 0.01)] + [{"K_e": 3e3},
            {"q0": (1.0, -1.0, -1.1)}]
    runs = hic_sym.simulate_batch("hic", batch, chunk=2)
    for b, r in zip(batch, runs):
        single = hic_sym.simulate("hic", **b)
        np.testing.assert_array_equal(r.q, single.q)
        np.testing.assert_array_equal(r.F_e, single.F_e)
        assert r.diverged is None


def test_batch_rejects_mixed_horizons_and_keeps_divergence():
    with pytest.raises(ValueError, match="batch\\[1\\]"):
        hic_sym.simulate_batch("ic", [{"T": 4.0}, {"T": 2.0}])
    with pytest.raises(ValueError, match="on_divergence"):
        hic_sym.simulate_batch("ic", [{}], on_divergence="ignore")
    runs = hic_sym.simulate_batch("hic", [{}, {"p_max": 1e-3}], on_divergence="keep")
    assert runs[0].diverged is None and "p_max" in runs[1].diverged
    with pytest.raises(hic_sym.SimulationError):
        hic_sym.simulate_batch("hic", [{"p_max": 1e-3}])


def test_uncertain_plant_batch_matches_specialised_plant():
    import dataclasses
    p = hic_sym.ArmParams.paper()
    heavy = dataclasses.replace(p, masses=tuple(1.2 * m for m in p.masses),
                                inertias=tuple(0.9 * i for i in p.inertias))
    a, b = hic_sym.simulate_batch("hic", [{"plant": heavy}, {"plant": p}], uncertain_plant=True,
                                  T=1.0)
    # the plant's inertia as an input or as constants: the same arithmetic up to constant folding
    np.testing.assert_allclose(a.q, hic_sym.simulate("hic", plant=heavy, T=1.0).q, rtol=0,
                               atol=1e-12)
    np.testing.assert_allclose(b.q, hic_sym.simulate("hic", T=1.0).q, rtol=0, atol=1e-12)
    assert np.abs(a.q - b.q).max() > 1e-4  # and the plant change is visible


def test_zoh_sampling_converges_to_stage_sampling():
    """Holding the torque over a step is first-order in h: halving h halves the gap to the
    controller-at-every-stage run."""
    gaps = []
    for h in (2e-3, 1e-3, 5e-4):
        a = hic_sym.simulate("ic", h=h, T=1.0, backend="interpreted")
        b = hic_sym.simulate("ic", h=h, T=1.0, sampling="zoh", backend="interpreted")
        gaps.append(np.abs(a.q[-1] - b.q[-1]).max())
    print("ZOH gap at t = 1 s:", gaps)
    # first order: ratios near 2 (1.8..2.2 allows the O(h^2) remainder)
    assert all(1.8 < gaps[i] / gaps[i + 1] < 2.2 for i in range(2))
    c = hic_sym.simulate("ic", T=1.0, sampling="zoh")
    np.testing.assert_allclose(c.q, hic_sym.simulate("ic", T=1.0, sampling="zoh",
                                                     backend="interpreted").q,
                               rtol=1e-12, atol=1e-12)  # compiled = interpreted, as everywhere
    with pytest.raises(ValueError, match="sampling"):
        hic_sym.simulate("ic", sampling="foh")


def test_entry_points_name_bad_arguments():
    with pytest.raises(ValueError, match="params"):
        hic_sym.controller(params="paper")
    with pytest.raises(ValueError, match="N must be"):
        hic_sym.horizon_function(0)
    with pytest.raises(ValueError, match="plant"):
        hic_sym.horizon_function(10, plant="heavy")
    with pytest.raises(ValueError, match=r"batch\[0\]"):
        hic_sym.simulate_batch("ic", [1])
    # a 2-joint arm is valid (the non-redundant HIC, tests/test_two_dof.py); gains sized for another
    # arm are not
    from hic_sym.control.law import build_controller

    with pytest.raises(ValueError, match="W_v has 3 entries but the arm has 2 joints"):
        build_controller(hic_sym.ArmParams.uniform_rods([1.0, 1.0], [1.0, 1.0]),
                         hic_sym.ControllerGains.paper(3))


def test_logs_on_demand():
    """A run computes the logs asked for (and E, x when its divergence checks read them): the others
    are None, the horizon Function has no output for them, and the trajectory is the same bit for
    bit (the logs do not feed back)."""
    full = hic_sym.simulate("hic", T=0.5)
    some = hic_sym.simulate("hic", T=0.5, logs=("tau", "F_e"), E_max=None)
    assert some.logs == ("x", "F_e", "tau")  # x: the penetration check reads it
    assert some.E is None and some.Phi is None and some.fault is None and some.x_d is None
    np.testing.assert_array_equal(some.q, full.q)
    np.testing.assert_array_equal(some.tau, full.tau)
    np.testing.assert_array_equal(some.x, full.x)
    none = hic_sym.simulate("hic", T=0.5, logs=(), E_max=None, p_max=None, backend="interpreted")
    assert none.logs == () and none.x is None
    # compiled against interpreted: rounding
    np.testing.assert_allclose(none.q, full.q, rtol=0, atol=1e-12)
    fn = hic_sym.horizon_function(500, logs=("z", "x"))
    assert fn.name_out() == ["s", "x", "z", "tank_state"]  # the energy tank's state is always there
    with pytest.raises(ValueError, match="F_d"):
        some.table()
    with pytest.raises(ValueError, match="'energy'"):
        hic_sym.simulate("hic", T=0.5, logs=("x", "energy"))
    for bad in ("x", 3, ("x", 3)):
        with pytest.raises(ValueError, match="logs"):
            hic_sym.simulate("hic", T=0.5, logs=bad)


def test_divergence_bounds_can_be_switched_off():
    """E_max=None skips the energy check (so E is computed only if logs ask for it); a bound of 0 is
    still refused."""
    kw = {"T": 0.5, "h": 1e-3, "dq0": (0.0, 0.0, 0.0), "E_max": 1e-9}
    with pytest.raises(hic_sym.SimulationError, match="energy"):
        hic_sym.simulate("ic", **kw)
    with pytest.raises(hic_sym.SimulationError, match="energy"):
        # the check computes E though the logs leave it out
        hic_sym.simulate("ic", **kw, logs=("x",))
    r = hic_sym.simulate("ic", **{**kw, "E_max": None})
    assert r.diverged is None and r.E is not None  # every log by default
    r = hic_sym.simulate("ic", **{**kw, "E_max": None}, logs=("x",))
    assert r.E is None and "E" not in r.logs
    with pytest.raises(ValueError, match="E_max"):
        hic_sym.simulate("ic", T=0.5, E_max=0.0)
