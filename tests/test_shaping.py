"""The tick's shaping of the law's inputs (control.shaping; docs/safety.md SR-14 to SR-16): off at
the defaults and then bitwise the tick without it, and each rule tried on the generated C of both
builds (double and float32): the soft start of F_d and K_z, the force feedback on the force axes
only, the force integral with its anti-windup, each restarted by a latch.

Tolerances: where a rule says the law sees a changed input, the tick with the rule is compared with
the tick without it given that input by hand: the same operations but for the rule's product, which
rounds once (double 1e-12 relative; float32 1e-5 relative: a tick's few hundred float operations,
6e-8 each). Bitwise where the rule is off or complete (a product by exactly 1)."""

import math

import numpy as np
import pytest

from hic_sym.codegen import build as codegen
from hic_sym.codegen.runtime import CFunction
from hic_sym.control import tick
from hic_sym.control.shaping import K_Z_FLOOR, TICKS_ON_MAX
from hic_sym.sim.device import REPLAY_FIELDS, replay_sequence

BUILDS = {"double": CFunction(codegen.library("hic_tick"), "hic_tick"),
          "float32": CFunction(codegen.library_f32(), "hic_tick", real=np.float32)}
DEFAULTS = {k: v.copy() for k, v in BUILDS["double"].copy().inputs.items()}
N = 3
XS = tick.state_index
# HIC in contact at rest (a constant q with a rate would be a frozen joint sensor, SR-13)
STATE = {"q": [1.0, -1.0, -1.0], "dq": [0.0, 0.0, 0.0], "x_d": [0.42, 0.13], "F_e": [0.0, -20.0],
         "F_d": [0.0, -30.0], "S": [1.0, 0.0]}
RTOL = {"double": 1e-12, "float32": 1e-5}  # the module's docstring


def call(build: str, xs=None, **inputs) -> dict:
    """One tick of the build with every input set: the defaults, STATE, then ``inputs``."""
    args = {k: v.copy() for k, v in DEFAULTS.items()}
    for k, v in {**STATE, "F_seq": 1.0, **inputs}.items():
        args[k] = np.atleast_1d(np.asarray(v, dtype=float))
    args["xs"] = np.zeros(tick.state_size(N)) if xs is None else np.asarray(xs, dtype=float)
    return {k: v.astype(float) for k, v in BUILDS[build](copy=True, **args).items()}


def running(build: str, ticks: int = 50, **inputs) -> np.ndarray:
    """The state after ``ticks`` valid ticks at rest in contact."""
    xs = None
    for k in range(ticks):
        xs = call(build, xs, F_seq=float(k + 1), **inputs)["xs_next"]
    return xs


def _replay_rows() -> list[dict]:
    rows = []
    for r in replay_sequence():
        pos, row = 0, {}
        for name, size in REPLAY_FIELDS:
            row[name] = r[pos:pos + size]
            pos += size
        rows.append(row)
    return rows


def _run(fn, rows, **inputs) -> list[dict]:
    xs, outs = np.zeros(fn.size1_in("xs")), []
    for row in rows:
        out = {k: np.asarray(v).ravel() for k, v in fn.call({**inputs, **row, "xs": xs}).items()}
        xs = out["xs_next"]
        outs.append(out)
    return outs


@pytest.mark.parametrize("params", [{}, {"F_i_max": 0.0}, {"F_i_max": 1e9, "t_soft": 0.0,
                                                             "F_axes_only": 0.0, "K_I": 0.0}])
def test_shaping_off_is_bitwise_the_tick_without_it(params):
    """SR-14 to SR-16 off (t_soft = 0, F_axes_only = 0, K_I = 0; F_i_max anywhere): every output,
    the state included, is bitwise the tick built without them (``build_tick(shaping=False)``, the
    law's inputs as before them) over the recorded replay (first contact, the filter, the rate
    limit, faults, latches and resets)."""
    rows = _replay_rows()
    outs = _run(tick.build_tick(), rows, S=[1.0, 0.0], **params)
    refs = _run(tick.build_tick(shaping=False), rows, S=[1.0, 0.0], **params)
    for o, r in zip(outs, refs):
        for key in o:
            assert np.array_equal(o[key], r[key]), key
    assert max(int(o["latched"][0]) for o in outs) == 1  # the replay latches: the test can fail


def _smooth(u: float) -> float:
    u = min(u, 1.0)
    return u * u * (3 - 2 * u)


@pytest.mark.parametrize("build", ["double", "float32"])
@pytest.mark.parametrize("k", [0.0, 1.0, 37.0, 150.0, 299.0])
def test_soft_start_scales_F_d_and_K_z_by_the_smoothstep(build, k):
    """SR-14: k ticks into the soft start (t_soft = 0.3 s at 1 ms) the law pursues s F_d + (1 - s)
    F_f, s = s((k + 1) dt / (t_soft + dt)), and sees K_z (s + 1e-3 (1 - s)): the torque is the
    tick's without the soft start given those by hand, the counter steps to k + 1."""
    xs = running(build)
    xs[XS(N, "ticks_on")] = k
    s = _smooth((k + 1) * 1e-3 / (0.3 + 1e-3))
    K_z = float(DEFAULTS["K_z"][0])
    out = call(build, xs, F_seq=51.0, t_soft=0.3)
    F_d = s * np.array([0.0, -30.0]) + (1 - s) * out["F_f"]
    ref = call(build, xs, F_seq=51.0, F_d=F_d, K_z=K_z * (K_Z_FLOOR + (1 - K_Z_FLOOR) * s))
    np.testing.assert_allclose(out["tau"], ref["tau"], rtol=RTOL[build], atol=1e-12)
    assert out["xs_next"][XS(N, "ticks_on")] == k + 1 and out["latched"][0] == 0
    if k == 0:  # the first tick of the ramp: a desired force of 3e-5 of F_d
        assert s < 4e-5


@pytest.mark.parametrize("build", ["double", "float32"])
def test_soft_start_complete_or_capped_is_bitwise_off(build):
    """SR-14: past t_soft, and at the counter's cap 2^24 (where it stays) whatever t_soft, the
    factor is exactly 1: the torque is bitwise the tick's with t_soft = 0."""
    xs = running(build)
    off = call(build, xs, F_seq=51.0)
    for t_soft, k in ((0.01, 50.0), (1000.0, TICKS_ON_MAX)):
        xs[XS(N, "ticks_on")] = k
        out = call(build, xs, F_seq=51.0, t_soft=t_soft)
        np.testing.assert_array_equal(out["tau"], off["tau"])
        assert out["xs_next"][XS(N, "ticks_on")] == min(k + 1, TICKS_ON_MAX)


@pytest.mark.parametrize("build", ["double", "float32"])
def test_a_latch_restarts_the_soft_start_and_empties_the_integral(build):
    """SR-14, SR-16: a latched tick sets ticks_on and F_i to 0; after the reset's rising edge the
    ramp counts from 0 again (the first tick after it pursues s F_d + (1 - s) F_f, s = s(dt /
    (t_soft + dt)): nearly the force the hand presses, not 0, so that it stays on the wall) and the
    integral starts from 0."""
    p = {"t_soft": 0.2, "K_I": 50.0}
    xs = running(build, 300, **p)
    assert xs[XS(N, "ticks_on")] == 300 and xs[XS(N, "F_i") + 1] != 0
    xs = call(build, xs, F_seq=301.0, F_e=[0.0, math.nan], **p)["xs_next"]
    assert xs[XS(N, "latch")] == 1 and xs[XS(N, "ticks_on")] == 0
    assert np.all(xs[XS(N, "F_i"):XS(N, "F_i") + 2] == 0)
    xs = call(build, xs, F_seq=302.0, reset=0.0, **p)["xs_next"]  # still latched
    out = call(build, xs, F_seq=303.0, reset=1.0, **p)  # the rising edge clears it
    assert out["latched"][0] == 0 and out["xs_next"][XS(N, "ticks_on")] == 1
    f = _smooth(1e-3 / (0.2 + 1e-3))
    F_d = f * np.array([0.0, -30.0]) + (1 - f) * out["F_f"]
    ref = call(build, xs, F_seq=303.0, reset=1.0, F_d=F_d, K_I=p["K_I"],
               K_z=DEFAULTS["K_z"] * (K_Z_FLOOR + (1 - K_Z_FLOOR) * f))
    np.testing.assert_allclose(out["tau"], ref["tau"], rtol=RTOL[build], atol=1e-12)
    # the force pursued is within 3e-4 of the 10 N error of the 20 N pressed (s = 7e-5 here)
    assert abs(F_d[1] - out["F_f"][1]) < 3e-4 * 10 and out["F_f"][1] < -19.0


@pytest.mark.parametrize("build", ["double", "float32"])
def test_a_reset_edge_empties_the_integral_and_K_I_0_ignores_the_state(build):
    """SR-16: a rising edge of reset on a running (unlatched) tick stores F_i = 0; with K_I = 0 an
    F_i in the state (within +-F_i_max, as a corrupted state may hold) does not act: the torque is
    bitwise the one from F_i = 0, and the state written holds 0."""
    xs = running(build, 100, K_I=50.0)
    assert xs[XS(N, "F_i") + 1] != 0
    out = call(build, xs, F_seq=101.0, reset=1.0, K_I=50.0)
    assert out["latched"][0] == 0 and np.all(out["xs_next"][XS(N, "F_i"):XS(N, "F_i") + 2] == 0)
    xs = running(build)
    clean = call(build, xs, F_seq=51.0)
    xs[XS(N, "F_i"):XS(N, "F_i") + 2] = [0.0, 9.5]  # F_i_max is 10 N
    out = call(build, xs, F_seq=51.0)
    np.testing.assert_array_equal(out["tau"], clean["tau"])
    assert out["latched"][0] == 0 and np.all(out["xs_next"][XS(N, "F_i"):XS(N, "F_i") + 2] == 0)
    if build == "float32":  # a valid K_I whose step dt K_I underflows to 0 in float32 is off too
        out = call(build, xs, F_seq=51.0, K_I=1e-44)
        np.testing.assert_array_equal(out["tau"], clean["tau"])
        assert np.all(out["xs_next"][XS(N, "F_i"):XS(N, "F_i") + 2] == 0)


@pytest.mark.parametrize("build", ["double", "float32"])
def test_force_feedback_on_the_force_axes_only(build):
    """SR-15: with F_axes_only = 1 the law sees (1 - S) F_f: a reading on the position axis x moves
    nothing (the torque is the tick's given a reading without it), the filter still carries it, and
    the force limit still judges the raw reading (bit 4 for 90 N on x, above F_max = 80 N)."""
    xs = running(build)
    F = [7.0, -20.0]
    out = call(build, xs, F_seq=51.0, F_e=F, F_axes_only=1.0)
    assert out["latched"][0] == 0
    # the filter, started at -20 N on y and 0 on x, steps towards the reading on both axes
    assert out["F_f"][0] > 0 and out["xs_next"][XS(N, "F_f")] > 0
    ref = call(build, xs, F_seq=51.0, F_e=[0.0, -20.0])
    np.testing.assert_allclose(out["tau"], ref["tau"], rtol=RTOL[build], atol=1e-12)
    assert not np.allclose(call(build, xs, F_seq=51.0, F_e=F)["tau"], ref["tau"])  # 0: it moves
    over = call(build, xs, F_seq=51.0, F_e=[90.0, -20.0], F_axes_only=1.0)
    assert int(over["fault"][0]) & 4


@pytest.mark.parametrize("build", ["double", "float32"])
def test_force_integral_accumulates_and_is_bounded(build):
    """SR-16: each tick F_i += dt K_I (F_d - F_f) on the force axis (0 on the position axis) and the
    law sees F_d + F_i (the tick's torque without the integral given F_d + F_i by hand); a constant
    error winds it to exactly F_i_max and no further (anti-windup); K_I = 0 drops it (0 in the
    state written)."""
    xs = running(build)
    xs[XS(N, "F_i") + 1] = 1.5
    out = call(build, xs, F_seq=51.0, K_I=20.0)
    F_f = out["F_f"][1]
    F_i = 1.5 + 1e-3 * 20.0 * (-30.0 - F_f)
    np.testing.assert_allclose(out["xs_next"][XS(N, "F_i"):XS(N, "F_i") + 2], [0.0, F_i],
                               rtol=RTOL[build])
    xs_0 = xs.copy()
    xs_0[XS(N, "F_i") + 1] = 0.0  # (K_I = 0 ignores the state's F_i: none in the reference)
    ref = call(build, xs_0, F_seq=51.0, F_d=[0.0, -30.0 + F_i])
    np.testing.assert_allclose(out["tau"], ref["tau"], rtol=RTOL[build], atol=1e-12)
    # a constant 10 N error at K_I = 100: 1 N a tick, bound 3.5 N
    xs = running(build, F_e=[0.0, -20.0])
    for k in range(8):
        xs = call(build, xs, F_seq=51.0 + k, K_I=100.0, F_i_max=3.5)["xs_next"]
    np.testing.assert_array_equal(xs[XS(N, "F_i"):XS(N, "F_i") + 2], [0.0, -3.5])
    off = call(build, xs, F_seq=60.0)["xs_next"]  # K_I = 0: dropped
    np.testing.assert_array_equal(off[XS(N, "F_i"):XS(N, "F_i") + 2], [0.0, 0.0])
    np.testing.assert_array_equal(running(build)[XS(N, "F_i"):XS(N, "F_i") + 2], [0.0, 0.0])


@pytest.mark.parametrize("build", ["double", "float32"])
@pytest.mark.parametrize("name, value", [("t_soft", -1e-3), ("t_soft", math.nan),
                                         ("F_axes_only", 0.5), ("F_axes_only", 2.0),
                                         ("K_I", -1.0), ("K_I", math.inf), ("F_i_max", -1.0),
                                         ("F_i_max", math.nan)])
def test_a_bad_shaping_parameter_latches(build, name, value):
    """SR-5: a shaping parameter outside its range is an invalid input: bit 1, latched, the safe
    torque; Python refuses it naming the parameter."""
    out = call(build, running(build), F_seq=51.0, **{name: value})
    assert out["latched"][0] == 1 and int(out["fault"][0]) & 1
    assert np.all(np.isfinite(out["xs_next"]))
    with pytest.raises(ValueError, match=name):
        tick.check_tick_params(1e-3, 100.0, 1000.0, 10.0, **{name: value})
