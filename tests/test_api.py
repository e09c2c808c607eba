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
    np.testing.assert_allclose(r.x[0], [0.4250, 0.1299], atol=5e-5)
    assert r.scenario.S == (1.0, 0.0) and r.scenario.label == "hic_jla"


def test_other_horizon_compiles_on_demand():
    r = hic_sym.simulate("ic", T=0.5)
    assert r.backend == "compiled" and r.t.shape == (501,)
    ref = hic_sym.simulate("ic", T=0.5, backend="interpreted")
    np.testing.assert_allclose(r.q, ref.q, rtol=1e-12, atol=1e-12)  # same arithmetic, see test_codegen
