"""The safety specification (docs/safety.md), requirement by requirement, on the generated C of both
tick builds (double and float32) and the controller: the seven findings of issue 20 (each fails on
the code before it), the one table of ranges decided alike on both sides of every bound, Hypothesis
properties drawing every input, and a stateful machine checked against ``spec_model`` (a Python
model written from the table, not from the C)."""

import dataclasses
import math

import casadi as ca
import numpy as np
import pytest
import spec_model
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, rule

import hic_sym
from hic_sym.codegen import build as codegen
from hic_sym.codegen.runtime import CFunction
from hic_sym.control import tick
from hic_sym.control.gain_spec import GAIN_RANGES
from hic_sym.control.ranges import (
    INPUT_RANGES,
    STATE_FIELDS,
    STATE_RANGES,
    TANK_RANGES,
    TICK_INPUT_RANGES,
    TICK_RANGES,
)
from hic_sym.control.tank import TankParams
from hic_sym.sim.closed_loop import build_closed_loop
from hic_sym.sim.horizon import build_horizon
from hic_sym.sim.runs import prepare

D_SAFE = hic_sym.ControllerGains().D_safe  # the safe torque's default damping (N m s/rad)
BUILDS = {"double": CFunction(codegen.library("hic_tick"), "hic_tick"),
          "float32": CFunction(codegen.library_f32(), "hic_tick", real=np.float32)}
REAL = {"double": np.float64, "float32": np.float32}
# the Function's default_in
DEFAULTS = {k: v.copy() for k, v in BUILDS["double"].copy().inputs.items()}
N = 3
XS = tick.state_index
# a regular state (w = 0.09, far from the limits of the law's conditioning), HIC in contact at rest:
# a constant q with a rate would be a frozen joint sensor (SR-13); a test that moves passes its dq
STATE = {"q": [1.0, -1.0, -1.0], "dq": [0.0, 0.0, 0.0], "x_d": [0.42, 0.13], "dx_d": [0.0, 0.0],
         "ddx_d": [0.0, 0.0], "F_e": [0.0, -20.0], "F_d": [0.0, -30.0], "S": [1.0, 0.0]}
# float32: inputs rounded to float (6e-8 relative), a tick's few hundred operations: 1e-5 relative
RTOL = {"double": 1e-12, "float32": 1e-5}


def call(build: str, xs=None, **inputs) -> dict:
    """One tick with every input set: the defaults, STATE, then ``inputs`` (the CFunction keeps its
    buffers between calls, so every call sets all of them)."""
    fn = BUILDS[build]
    args = {k: v.copy() for k, v in DEFAULTS.items()}
    # the momentum observer off (SR-17) unless asked for: STATE is held while the law applies a
    # torque, which the observer reads, rightly, as an arm that does not move as it is pushed
    for k, v in {**STATE, "F_seq": 1.0, "K_O": 0.0, **inputs}.items():
        args[k] = np.atleast_1d(np.asarray(v, dtype=float))
    args["xs"] = np.zeros(tick.state_size(N)) if xs is None else np.asarray(xs, dtype=float)
    return {k: v.astype(float) for k, v in fn(copy=True, **args).items()}


def running_state(build: str, ticks: int = 300, **inputs) -> np.ndarray:
    """The state after ``ticks`` valid ticks (filter and rate limit settled), counter at
    ``ticks``."""
    xs = None
    for k in range(ticks):
        xs = call(build, xs, F_seq=float(k + 1), **inputs)["xs_next"]
    return xs


def f32(v: float) -> float:
    return float(np.float32(v))


def neighbours(build: str, b: float) -> list[float]:
    """b and the next representable values on both sides, in the build's type."""
    t = REAL[build]
    b = t(b)
    return [float(np.nextafter(b, t(-np.inf))), float(b), float(np.nextafter(b, t(np.inf)))]


# ---- the seven findings of issue 20
# ------------------------------------------------------------------

@pytest.mark.parametrize("build", ["double", "float32"])
@pytest.mark.parametrize("gain, value", [("M_d", 0.0), ("W_v", -1.0), ("tau_max", math.nan),
                                         ("D_safe", math.nan)])
def test_finding_1_invalid_gain_gives_the_safe_torque_not_zero(build, gain, value):
    """SR-3, SR-8: an invalid gain commands -D_safe dq (D_safe's default where it is the invalid
    one), with bit 1 only (bit 2 was set though nothing saturated); in the tick and in the
    controller."""
    out = call(build, **{gain: value})
    np.testing.assert_allclose(out["tau"], -D_SAFE * np.array(STATE["dq"]), rtol=RTOL[build])
    assert int(out["fault"][0]) & 3 == 1 and out["latched"][0] == 1
    ctrl = {k: np.asarray(v, dtype=float).ravel() for k, v in
            hic_sym.controller("compiled").call({**STATE, gain: value}).items()}
    np.testing.assert_allclose(ctrl["tau"], -D_SAFE * np.array(STATE["dq"]), rtol=1e-12)
    assert int(ctrl["fault"][0]) & 3 == 1


@pytest.mark.parametrize("build", ["double", "float32"])
def test_finding_1_all_gains_zero_as_a_null_pointer_reads_them(build):
    """A NULL input pointer reads zeros: every gain 0 is invalid and gives the build's safe torque
    (D_safe = 3 by default), not zero torque."""
    out = call(build, **{k: np.zeros(v.size) for k, v in DEFAULTS.items() if k in GAIN_RANGES})
    np.testing.assert_allclose(out["tau"], -D_SAFE * np.array(STATE["dq"]), rtol=RTOL[build])
    assert int(out["fault"][0]) & 1


@pytest.mark.parametrize("build", ["double", "float32"])
@pytest.mark.parametrize("dtau_max", [1e-9, 1000.0])
def test_finding_2_latching_is_not_rate_limited(build, dtau_max):
    """SR-3: from 39 N m, a NaN input commands the safe torque on the same tick, for any
    dtau_max."""
    xs = running_state(build, 5, dtau_max=dtau_max)
    xs[XS(N, "tau_prev"):XS(N, "tau_prev") + N] = [39.0, -39.0, 39.0]
    out = call(build, xs, F_seq=6.0, dtau_max=dtau_max, F_e=[0.0, math.nan])
    assert out["latched"][0] == 1
    np.testing.assert_allclose(out["tau"], -D_SAFE * np.array(STATE["dq"]), rtol=RTOL[build])


@pytest.mark.parametrize("build", ["double", "float32"])
def test_finding_3_latch_clears_only_on_a_rising_edge(build):
    """SR-4, SR-7: reset = 0.001 is an invalid input, not a reset; a reset held high does not clear
    a new latch; a latch entry of -1 in xs is a corrupted state: latched, bit 1."""
    xs = running_state(build, 5)
    bad = call(build, xs, F_seq=6.0, F_e=[0.0, math.nan])
    assert bad["latched"][0] == 1
    odd = call(build, bad["xs_next"], F_seq=7.0, reset=0.001)
    assert odd["latched"][0] == 1 and int(odd["fault"][0]) & 1
    # released, then a rising edge on valid inputs clears it
    rel = call(build, odd["xs_next"], F_seq=8.0, reset=0.0)
    clear = call(build, rel["xs_next"], F_seq=9.0, reset=1.0)
    assert rel["latched"][0] == 1 and clear["latched"][0] == 0
    # held high: a NaN tick latches and stays latched on the following valid ticks
    nan = call(build, clear["xs_next"], F_seq=10.0, reset=1.0, q=[math.nan, -1.0, -1.0])
    xs = nan["xs_next"]
    for k in range(5):
        out = call(build, xs, F_seq=11.0 + k, reset=1.0)
        assert out["latched"][0] == 1
        xs = out["xs_next"]
    corrupt = running_state(build, 5)
    corrupt[XS(N, "latch")] = -1.0
    out = call(build, corrupt, F_seq=6.0, q=[math.nan, -1.0, -1.0])
    assert out["latched"][0] == 1 and int(out["fault"][0]) & 1
    # the tick ran from the reset state: latched, this tick's counter, started, the reset released
    np.testing.assert_array_equal(out["xs_next"][XS(N, "latch"):XS(N, "x_g")],
                                  [1.0, 6.0, 0.0, 1.0, 0.0])


@pytest.mark.parametrize("build", ["double", "float32"])
def test_finding_4_watchdog_works_across_the_counter_wrap(build):
    """SR-6: the counter is modulo 2^16, so it never reaches float32's 2^24 (the old float counter
    read a live sensor as stale from 2^27 on); 140000 ticks (two wraps) at 1 kHz: never stale. A
    counter of 2^27 is now an invalid input."""
    fn = BUILDS[build]
    fn(copy=True, **{**{k: v.copy() for k, v in DEFAULTS.items()},
                     **{k: np.asarray(v, float) for k, v in STATE.items()}})
    xs = np.zeros(tick.state_size(N))
    faults = 0
    for k in range(140_000):
        fn.inputs["F_seq"][0] = (k + 1) % 65536
        fn.inputs["xs"][:] = xs
        fn.eval()
        faults |= int(fn.outputs["fault"][0])
        xs = fn.outputs["xs_next"].astype(float).copy()
    assert not faults & (tick.FAULT_STALE_SENSOR | 1)
    out = call(build, xs, F_seq=float(2 ** 27))
    assert int(out["fault"][0]) & 1


@pytest.mark.parametrize("build", ["double", "float32"])
@pytest.mark.parametrize("field, value", [("K_d", -1.0), ("B_d", -1.0), ("W_e", -1.0),
                                          ("W_c", -1.0), ("K_jl", -1e6),
                                          ("S", 0.5), ("S", 2.0), ("jla", 0.5), ("w_0", -1.0),
                                          ("k_stale", 2e9)])
def test_finding_5_the_c_refuses_what_python_refuses(build, field, value):
    """SR-5: each value the review fed the C (it ran with no fault) is refused on both sides."""
    with pytest.raises(ValueError, match=field):
        if field == "k_stale":
            tick.check_tick_params(1e-3, 100.0, 1000.0, value)
        else:
            hic_sym.ControllerGains(**{field: value if field in ("W_c", "K_jl", "jla", "w_0")
                                       else (value, value)})
    out = call(build, **{field: value})
    assert int(out["fault"][0]) & 1 and out["latched"][0] == 1


def test_float32_decides_as_double_on_valid_joint_angles():
    """Issue 38: the float32 build latched on valid inputs where the double build ran the law: q2 =
    -346736.8 rad on the first tick, and on running ticks from about 600 rad (SR-13's sum carrying
    q's rounding). The joint angles' range is now +-Q_MAX = 64 rad: the issue's angle and 600 rad
    are invalid in both builds (bit 1, latched); within it, over 2000 seeded first ticks of valid
    angles, rates and forces (up to 1e9) and over running ticks at +-63.9 rad (each joint, rates
    of 0.02 to 0.5 rad/s, 300 ticks, the observer on), both builds latch alike (each given the same
    float32-representable inputs)."""
    from hic_sym.control.ranges import Q_MAX

    for build in BUILDS:
        for bad in (-346736.8, 600.0):
            out = call(build, q=[1.0, bad, -1.0])
            assert out["latched"][0] == 1 and int(out["fault"][0]) & 1, (build, bad)
    rng = np.random.default_rng(38)
    f32 = np.float32
    for _ in range(2000):
        q = rng.uniform(-1, 1, 3) * 10 ** rng.uniform(-1, math.log10(Q_MAX), 3)
        dq = rng.uniform(-1, 1, 3) * 10 ** rng.uniform(-3, 9, 3) * (rng.random() < 0.7)
        F = rng.uniform(-1, 1, 2) * 10 ** rng.uniform(-3, 9, 2) * (rng.random() < 0.5)
        ins = {k: v.astype(f32).astype(float) for k, v in {"q": q, "dq": dq, "F_e": F}.items()}
        d, f = call("double", **ins), call("float32", **ins)
        assert d["latched"][0] == f["latched"][0], (ins, d["fault"], f["fault"])
    for q0, dq1, j in ((s * 63.9, r, j) for s in (1, -1) for r in (0.02, 0.055, 0.5)
                       for j in range(3)):
        first = {}
        for build in BUILDS:
            xs, first[build] = None, None
            for k in range(300):  # q advances with dq (a plausible sensor), rounded to float
                q, dq = np.array([1.0, -1.0, -1.0]), np.zeros(3)
                q[j], dq[j] = q0 + k * 1e-3 * dq1, dq1
                out = call(build, xs, q=q.astype(f32).astype(float), dq=dq, F_seq=float(k + 1),
                           K_O=50.0)
                xs = out["xs_next"]
                if out["latched"][0] and first[build] is None:
                    first[build] = k
        assert first["double"] == first["float32"], (q0, dq1, j, first)


def test_finding_6_the_last_guard_stands_before_the_clip():
    """SR-1: a NaN torque candidate leaves as the safe torque and latches. The order before (clip,
    then check) turned it into -tau_max: fmax drops a NaN."""
    cand, safe, tmax, held = ca.SX.sym("c", 3), ca.SX.sym("s", 3), ca.SX.sym("m", 3), ca.SX.sym("h")
    tau, latched, _ = tick.torque_output_expr(cand, safe, tmax, held)
    f = ca.Function("stage", [cand, safe, tmax, held], [tau, latched])
    t, lat = f([math.nan, 1.0, 2.0], [0.1, 0.2, 0.3], [40.0, 40.0, 40.0], 0)
    np.testing.assert_array_equal(np.array(t).ravel(), [0.1, 0.2, 0.3])
    assert float(lat) == 1
    old = ca.Function("old", [cand, tmax], [ca.fmin(ca.fmax(cand, -tmax), tmax)])
    # what the old order gave
    assert float(np.array(old([math.nan, 1.0, 2.0], [40.0] * 3))[0, 0]) == -40.0


@pytest.mark.parametrize("jla", [True, False])
@pytest.mark.parametrize("scenario", ["ic", "hic"])
def test_finding_7_paper_scenarios_are_bitwise_the_law_alone(scenario, jla):
    """SR-10: at the defaults the safety layer changes no bit of the paper's runs, against a horizon
    built from the law alone (no limits, no checks, no barrier, no adaptive damping)."""
    p = prepare(scenario, jla, {})
    c = p.config
    law = build_horizon(build_closed_loop(c.ctrl, c.plant, c.uncertain_plant, c.sampling, c.logs,
                                          safety=False), c.N)
    ref = {k: np.asarray(v).T for k, v in law.call({**p.args, "noise": p.args["noise"].T}).items()}
    r = hic_sym.simulate(scenario, jla)
    np.testing.assert_array_equal(r.q, ref["s"][:, :N])
    np.testing.assert_array_equal(r.dq, ref["s"][:, N:])
    np.testing.assert_array_equal(r.tau, ref["tau"])
    assert not np.any(r.fault & 7)  # no limit acted, nothing invalid
    # the margins quoted in ControllerGains' docstring
    assert np.abs(r.tau).max() < 40.0 / 2.1 and np.abs(r.F_e).max() < 80.0 / 1.75


# ---- SR-5: one table, the same decision on both sides of every bound
# ---------------------------------

def _gain_cases():
    for name, r in GAIN_RANGES.items():
        bounds = {r.lo, r.hi} if not (r.integer and r.hi == 1) else {0.0, 0.5, 1.0}
        for b in sorted(bounds):
            yield name, b
        yield name, math.nan
        yield name, -math.inf


def _python_accepts_gain(name: str, value: float) -> bool:
    size = DEFAULTS[name].size
    v = (value,) * size if size > 1 else value
    try:
        hic_sym.ControllerGains(**{name: v})
    except ValueError:
        return False
    return True


@pytest.mark.parametrize("build", ["double", "float32"])
@pytest.mark.parametrize("name, bound", list(_gain_cases()))
def test_gain_table_decides_alike_in_python_and_c(build, name, bound):
    """Values of the build's type at, just below and just above each bound: ControllerGains accepts
    exactly when the C's bit 1 stays clear (jla = 1 keeps the DLS regular as W_v -> 0)."""
    values = [bound] if math.isnan(bound) or math.isinf(bound) else neighbours(build, bound)
    for v in values:
        accepted = _python_accepts_gain(name, v)
        out = call(build, **{name: np.full(DEFAULTS[name].size, v)})
        assert bool(int(out["fault"][0]) & 1) == (not accepted), (build, name, v, accepted)
        assert np.all(np.isfinite(out["tau"]))
        if build == "double":  # the stateless controller decides alike
            ctrl = hic_sym.controller("compiled").call(
                {**STATE, name: np.full(DEFAULTS[name].size, v)})
            assert bool(int(float(ctrl["fault"])) & 1) == (not accepted), ("controller", name, v)


def _tick_cases():
    # each parameter's bounds, with the others where the relation f_c < 0.5 / dt holds
    yield from (("dt", b, {"f_c": 0.1}) for b in (0.0, 1.0))
    yield from (("f_c", b, {"dt": 1e-10}) for b in (0.0, 1e9))
    yield from (("dtau_max", b, {}) for b in (0.0, 1e9))
    yield from (("k_stale", b, {}) for b in (1.0, 1000.0, 10.5))
    yield from (("F_seq", b, {}) for b in (0.0, 65535.0, 7.5))
    yield from (("reset", b, {}) for b in (0.0, 0.5, 1.0))
    # the shaping's (SR-14 to SR-16): t_soft [0, 1000] s, F_axes_only {0, 1}, K_I and F_i_max
    # [0, 1e9]
    yield from (("t_soft", b, {}) for b in (0.0, 1000.0))
    yield from (("F_axes_only", b, {}) for b in (0.0, 0.5, 1.0))
    yield from (("K_I", b, {}) for b in (0.0, 1e9))
    yield from (("F_i_max", b, {}) for b in (0.0, 1e9))


@pytest.mark.parametrize("build", ["double", "float32"])
@pytest.mark.parametrize("name, bound, others", list(_tick_cases()))
def test_tick_table_decides_alike_in_python_and_c(build, name, bound, others):
    for v in neighbours(build, bound) + [math.nan, math.inf]:
        tp = {**tick.TICK_DEFAULTS, **others}
        if name in TICK_RANGES:
            tp[name] = v
            try:
                tick.check_tick_params(**tp)
                accepted = True
            except ValueError:
                accepted = False
        else:
            accepted = spec_model.accepts(TICK_INPUT_RANGES[name], v)
            tp[name] = v
        out = call(build, **tp)
        assert bool(int(out["fault"][0]) & 1) == (not accepted), (build, name, v, accepted)


def _tank_cases():
    # each tank parameter's bounds, with the others where the relations hold; then the relations'
    # own boundaries (at values exact in float32, so that both builds compare the same numbers)
    yield from (("tank", b, {}) for b in (0.0, 0.5, 1.0))
    yield from (("E_t0", b, {"E_t_max": 1e9}) for b in (0.0, 1e9))
    yield from (("E_t_max", b, {"E_t0": 0.0, "E_t_min": 0.0}) for b in (0.0, 1e9))
    yield from (("E_t_min", b, {"E_t0": 0.125}) for b in (0.0, 0.125))  # E_t_min <= E_t0
    yield from (("tank_refill", b, {}) for b in (0.0, 1.0))
    yield ("E_t0", 0.25, {"E_t_max": 0.25})  # E_t0 <= E_t_max
    yield ("E_t_max", 0.25, {"E_t0": 0.125, "E_t_min": 0.25})  # E_t_min < E_t_max


@pytest.mark.parametrize("build", ["double", "float32"])
@pytest.mark.parametrize("name, bound, others", list(_tank_cases()))
def test_tank_table_decides_alike_in_python_and_c(build, name, bound, others):
    """SR-5: the tank's parameters (``TankParams`` in Python) and their relations, on both sides of
    each bound: an invalid one is bit 1 and the latch, in both builds."""
    for v in neighbours(build, bound) + [math.nan, math.inf]:
        tp = {**TankParams().__dict__, **others, name: v}
        try:
            TankParams(**tp)
            accepted = True
        except ValueError:
            accepted = False
        assert accepted == spec_model.tank_params_valid(tp), (name, v)
        for tank in (0.0, 1.0):
            out = call(build, **{**tp, "tank": v if name == "tank" else tank})
            assert bool(int(out["fault"][0]) & 1) == (not accepted), (build, name, v, accepted,
                    tank)


@pytest.mark.parametrize("build", ["double", "float32"])
def test_nyquist_relation_decides_alike_off_the_boundary(build):
    """f_c < 0.5 / dt: both sides divide, so the double build decides exactly as Python; a float32
    quotient may round either way within its 6e-8 of the boundary, so that build is checked 1e-6
    off it."""
    for dt in (1e-3, 3.7e-4, 2.5e-3):
        for rel, accepted in ((1 - 1e-6, True), (1 + 1e-6, False)):
            out = call(build, dt=dt, f_c=0.5 / dt * rel)
            assert bool(int(out["fault"][0]) & 1) == (not accepted), (build, dt, rel)
    if build == "double":
        for dt in (1e-3, 3.7e-4, 2.5e-3):
            for v in neighbours("double", 0.5 / dt):
                accepted = v < 0.5 / dt
                assert bool(int(call(build, dt=dt, f_c=v)["fault"][0]) & 1) == (not accepted)


@pytest.mark.parametrize("build", ["double", "float32"])
@pytest.mark.parametrize("field", [f for f in STATE_FIELDS if f not in ("F_f", "tau_prev")])
def test_state_table_decides_alike_in_python_and_c(build, field):
    """SR-7: each state entry at its bounds and beyond (and not whole): the model's reading of the
    table against the C's; a refused state gives bit 1, the latch and the reset state."""
    r = STATE_RANGES[field]
    base = running_state(build, 5)
    for v in sorted({*neighbours(build, r.lo), *neighbours(build, r.hi), 0.5, math.nan, -math.inf}):
        xs = base.copy()
        xs[XS(N, field)] = v
        accepted = spec_model.state_valid(xs)
        # (q_pred and e_q at their bounds are valid states of a sensor far from plausible: SR-13
        # would latch on them; its tolerance opened, the table alone decides)
        out = call(build, xs, F_seq=6.0, **({"q_tol": 1e9} if field in ("q_pred", "e_q") else {}))
        if not accepted:
            assert out["latched"][0] == 1 and int(out["fault"][0]) & 1, (build, field, v)
            np.testing.assert_array_equal(out["xs_next"][XS(N, "latch"):XS(N, "x_g")],
                                          [1.0, 6.0, 0.0, 1.0, 0.0])
        else:
            # a valid state: only its own latch can hold the tick (latch = 1 with no edge)
            assert out["latched"][0] == (xs[XS(N, "latch")] == 1), (build, field, v)


# ---- Hypothesis: every input drawn, inside and outside the table
# -------------------------------------

def _valid_gain(draw, name, size):
    r = GAIN_RANGES[name]
    if r.integer:
        return [float(draw(st.sampled_from([0.0, 1.0]))) for _ in range(size)]
    lo = max(r.lo, 1e-3)  # where the law stays well conditioned (the model assumes a finite result)
    hi = {"tau_max": 200.0, "F_max": 500.0, "K_d": 1e5, "K_z": 1e5, "K_jl": 1e5,
          "D_safe": 100.0}.get(name, 1e4)
    if r.lo == 0 and not r.lo_open and draw(st.booleans()):
        return [0.0] * size
    return [draw(st.floats(lo, hi)) for _ in range(size)]


def _invalid(draw, r):
    """A value outside the range r: beyond a bound, not whole, NaN or infinite."""
    outside = [math.nan, math.inf, -math.inf, r.hi * 2 + 1, r.lo - 1.0, -1e30]
    if r.integer:
        outside += [r.lo + 0.5]
    if r.lo_open:
        outside += [r.lo]
    return draw(st.sampled_from(outside))


# signed zeros and denormals (double, float32)
TINY = st.sampled_from([0.0, -0.0, 5e-324, 1e-40, -1e-45])


def _entry(draw, lo, hi, big=None):
    """A state entry: mostly moderate, sometimes a zero or denormal, sometimes large (``big``)."""
    kind = draw(st.integers(0, 9))
    if kind == 0:
        return draw(TINY)
    if kind == 1 and big is not None:
        return draw(st.sampled_from([big, -big]))
    return draw(st.floats(lo, hi))


@st.composite
def every_input(draw):
    """Every input of hic_tick. Half the cases are valid throughout (so that the unlatched rules,
    SR-2, SR-8 and SR-9, are exercised); the others make one class of input invalid: a gain, a tick
    parameter, a state entry of xs, F_seq, reset, or a state or reference entry (NaN, an infinity,
    or beyond +-1e9 by far: 1e10, 1e38, 1e300)."""
    P = hic_sym.ArmParams.paper()
    bad = draw(st.sampled_from([None] * 6 + ["gain", "tick", "tank", "xs", "seq", "reset",
                                             "state"]))
    args = {}
    args["q"] = [draw(st.floats(a + 0.2, b - 0.05)) for a, b in zip(P.q_min, P.q_max)]
    args["q"][1] = draw(st.floats(-2.0, -0.3))  # the elbow bent: the law regular
    if draw(st.booleans()):  # SR-19: the shoulder or the wrist past a limit (or just within it)
        j = draw(st.sampled_from([0, 2]))
        args["q"][j] = draw(st.sampled_from([P.q_min[j], P.q_max[j]])) + draw(st.floats(-0.5, 0.5))
    args["dq"] = [_entry(draw, -3, 3, big=1e6) for _ in range(N)]
    for k, (a, b) in {"x_d": (-0.5, 0.5), "dx_d": (-1, 1), "ddx_d": (-5, 5), "F_d": (-100, 100),
                      "F_e": (-100, 100)}.items():
        args[k] = [_entry(draw, a, b, big=1e6 if k == "F_e" else None) for _ in range(2)]
    for name in GAIN_RANGES:
        args[name] = _valid_gain(draw, name, DEFAULTS[name].size)
    if bad == "gain":
        name = draw(st.sampled_from(list(GAIN_RANGES)))
        args[name][draw(st.integers(0, DEFAULTS[name].size - 1))] = _invalid(draw,
                GAIN_RANGES[name])
    dt = draw(st.floats(2e-4, 5e-3))
    args.update(dt=dt, f_c=draw(st.floats(0.02, 0.95)) * 0.5 / dt,
                dtau_max=draw(st.floats(1e-3, 1e4)),
                k_stale=float(draw(st.integers(1, 12))),
                # the hand's speed (up to about 1.5 m/s from these rates) on both sides of v_max, or
                # the limits opened (so that half the draws exercise the unlatched rules, SR-2,
                # SR-8, SR-9)
                v_max=draw(st.one_of(st.just(1e3), st.floats(0.01, 5.0))),
                v_ref_max=draw(st.floats(0.01, 5.0)),
                q_tol=draw(st.sampled_from([1e-6, 1e-3, 0.01, 0.3, 10.0, 1e3, 1e3, 1e3, 1e3])),
                # SR-14 to SR-16: off (the defaults) or on, the ramp anywhere in its course, the
                # integral free or at its bound
                t_soft=draw(st.sampled_from([0.0, 0.0, 1e-3, 0.05, 0.3, 1e3])),
                F_axes_only=draw(st.sampled_from([0.0, 1.0])),
                K_I=draw(st.sampled_from([0.0, 0.0, 1.0, 7.0, 1e3])),
                F_i_max=draw(st.sampled_from([0.0, 0.5, 10.0, 1e9])),
                # SR-17: the observer off, at its defaults, fast; its threshold tight or opened
                K_O=draw(st.sampled_from([0.0, 50.0, 50.0, 1e3])),
                r_max=draw(st.sampled_from([0.1, 3.0, 3.0, 1e9])),
                r_rel=draw(st.sampled_from([0.0, 0.3])))
    if bad == "tick":
        name = draw(st.sampled_from(list(TICK_RANGES)))
        # beyond a bound, or f_c above Nyquist
        args[name] = (_invalid(draw, TICK_RANGES[name]) if draw(st.booleans()) or name != "f_c"
                      else 1.0 / dt)
    args.update(_tank_params(draw, bad == "tank"))
    xs = np.concatenate([[_entry(draw, -100, 100) for _ in range(2)],
                         [_entry(draw, -40, 40) for _ in range(N)],
                         # E_t: within the tank's bounds, beyond them, far beyond
                         [_entry(draw, 0, 20, big=1e8)],
                         [draw(st.sampled_from([0.0, 1.0])), float(draw(st.integers(0, 65535))),
                          float(draw(st.integers(0, 14))), draw(st.sampled_from([0.0, 1.0])),
                          draw(st.sampled_from([0.0, 1.0]))],
                         # x_g: the governor's last point
                         [_entry(draw, -0.7, 0.7) for _ in range(2)],
                         # q_pred: near the joints or far; e_q: small or large
                         [args["q"][i] + draw(st.sampled_from([0.0, 1e-4, -0.02, 0.5]))
                          for i in range(N)],
                         [_entry(draw, -0.05, 0.05) for _ in range(N)],
                         # ticks_on: the start, mid-ramp, at the cap; F_i: small or at a bound
                         [draw(st.sampled_from([0.0, 1.0, 40.0, 1e4, 2.0 ** 24]))],
                         [_entry(draw, -10, 10) for _ in range(2)],
                         # p_hat: the momentum's, near it or far from it (SR-17)
                         [p + draw(st.sampled_from([0.0, 1e-4, -0.01, 0.3, 30.0]))
                          for p in spec_model.momentum(args["q"], args["dq"])]])
    if bad == "xs":
        field = draw(st.sampled_from(STATE_FIELDS))
        xs[XS(N, field)] = _invalid(draw, STATE_RANGES[field])
    args["xs"] = xs
    prev = xs[XS(N, "seq_prev")]
    args["F_seq"] = draw(st.sampled_from([prev, (prev + 1) % 65536,
                                          (prev + 7) % 65536])) if np.isfinite(prev) else 1.0
    if bad == "seq":
        args["F_seq"] = draw(st.sampled_from([65536.0, -1.0, 3.5, 2.0 ** 27, math.nan, math.inf]))
    args["reset"] = draw(st.sampled_from([0.0, 1.0]))
    if bad == "reset":
        args["reset"] = draw(st.sampled_from([0.5, -1.0, 2.0, 1e-3, math.nan]))
    if bad == "state":
        key = draw(st.sampled_from(list(INPUT_RANGES)))
        args[key][draw(st.integers(0, len(args[key]) - 1))] = draw(
            st.sampled_from([math.nan, math.inf, -math.inf, 1e10, -1e38, 1e300]))
    return args


def _tank_params(draw, invalid: bool) -> dict:
    """The energy tank's parameters, valid (tank on or off, the bounds and E_t0 anywhere in the
    table's relations), or one of them outside its range or the relations (E_t0 beyond the bounds,
    E_t_min at E_t_max)."""
    hi = draw(st.floats(1e-3, 10.0))
    lo = draw(st.sampled_from([0.0, hi * draw(st.floats(0.0, 0.9))]))
    tp = {"tank": float(draw(st.sampled_from([0.0, 1.0]))), "E_t_max": hi, "E_t_min": lo,
          "E_t0": min(lo + draw(st.floats(0.0, 1.0)) * (hi - lo), hi),
          "tank_refill": draw(st.floats(0.0, 1.0))}
    if invalid:
        how = draw(st.sampled_from(list(TANK_RANGES) + ["above", "below", "equal"]))
        if how in TANK_RANGES:
            tp[how] = _invalid(draw, TANK_RANGES[how])
        else:
            tp.update({"above": {"E_t0": hi * 2}, "below": {"E_t0": lo / 2 - 1},
                       "equal": {"E_t_min": hi}}[how])
    return tp


def _sr18(build: str, a: dict, xs, out: dict, exp):
    """SR-18 on one tick of the property test: the model cannot tell the law's torque, so the tick
    is called again with the rate limit opened (dtau_max = 1e9 N m/s: its torque is the law's) and
    the rate limit's lag power recomputed from it and SR-9's step, P = max(min((tau - tau_law) . dq,
    tau . dq), 0). Bit 2048 only with the tank on, where P > 0; set wherever the tank could not
    pay P alone (P dt above E_t - E_t_min, beyond the builds' rounding); where set, the model's
    reading of an overdrawn tick (``spec_model.overdrawn``: latched, E_t kept)."""
    bit = bool(int(out["fault"][0]) & tick.FAULT_TANK_OVERDRAWN)
    on = spec_model.tank_params_valid(a) and a["tank"][0] == 1 and not exp.latched
    if not on:
        assert not bit, (build, exp)
        return exp
    law = call(build, xs, **{**a, "dtau_max": 1e9})
    s = spec_model.split_state(xs)
    # SR-9's step from tau_prev (0 at the first tick), before any latch
    prev = np.asarray(s["tau_prev"]) if s["started"] else np.zeros(N)
    dq, tau_law = a["dq"], law["tau"]
    P = spec_model.lag_power(prev, tau_law, dq, a["dtau_max"][0] * a["dt"][0])
    E = spec_model.tank_energy(a, xs)
    # the builds' rounding of the torques' difference (a few ulp of the torques, times dq; the
    # rate-limited torque lies between tau_prev and tau_law)
    err = 1e-5 * float(np.maximum(np.abs(prev), np.abs(tau_law)) @ np.abs(dq)
                       + np.abs(tau_law) @ np.abs(dq))
    if bit:
        assert P + err > 0, (build, P, exp)
        exp = spec_model.overdrawn(a, xs, exp)
        assert out["xs_next"][XS(N, "E_t")] == REAL[build](exp.E_kept), (build, exp)
    elif not law["latched"][0]:
        assert (P - err) * a["dt"][0] <= (E - a["E_t_min"][0]) * 1.001, (build, P, E, exp)
    return exp


def _as_build(build, args):
    """The inputs as the build sees them (float32 rounds them)."""
    # beyond FLT_MAX a float32 input is an infinity, as on the device
    with np.errstate(over="ignore"):
        return {k: np.atleast_1d(np.asarray(v, dtype=float)).astype(REAL[build]).astype(float)
                for k, v in args.items()}


@pytest.mark.parametrize("build", ["double", "float32"])
@settings(max_examples=400, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(args=every_input())
def test_property_every_input(build, args):
    """SR-1 .. SR-9 on one tick with every input drawn, against the specification's model."""
    a = _as_build(build, args)
    xs = a.pop("xs")
    out = call(build, xs, **a)
    exp = spec_model.tick(a, xs)
    # the hand's speed within 1e-4 of v_max: the builds' rounding (a few ulp of a sum of products in
    # float32, 1e-6 relative) and the model's decide the comparison apart (likewise e_q against
    # q_tol, and the governor's distances against its thresholds)
    assume(exp.speed_margin > 1e-4 and exp.plausible_margin > 1e-3 and exp.governor_margin > 1e-4
           and exp.observer_margin > 1)
    exp = _sr18(build, a, xs, out, exp)
    # SR-17: bit 1024 where the residual passes its threshold, the estimate carried (float32: a
    # few operations on momenta and torques of O(1 .. 100): 1e-5 relative, 1e-5 absolute; the
    # model's central differences of T carry eps T / h, 1e-9 of the momentum where dq is 1e6, and
    # the entries share T's scale: 1e-7 of the largest entry)
    assert bool(int(out["fault"][0]) & tick.FAULT_UNEXPLAINED_TORQUE) == exp.collided, (build, exp)
    if exp.p_hat is not None:
        scale = float(np.abs(exp.p_hat).max())
        np.testing.assert_allclose(out["xs_next"][XS(N, "p_hat"):XS(N, "p_hat") + N], exp.p_hat,
                                   rtol=max(RTOL[build], 1e-7),
                                   atol=(1e-5 if build == "float32" else 1e-9) + 1e-7 * scale)
    # SR-12: the governed point carried, and bit 256 where the governor changed a valid reference
    if exp.governed is not None:  # (None: an invalid q where the governor starts from the hand)
        assert bool(int(out["fault"][0]) & tick.FAULT_REFERENCE_GOVERNED) == exp.governed, (build,
                exp)
        # float32: a point of O(0.5 m) after a square root and a division, 6e-8 relative each: 1e-6
        # m
        np.testing.assert_allclose(out["xs_next"][XS(N, "x_g"):XS(N, "x_g") + 2], exp.x_g,
                                   rtol=RTOL[build],
                                   atol=1e-6 if build == "float32" else 1e-12)
    # SR-11
    assert bool(int(out["fault"][0]) & tick.FAULT_OVER_SPEED) == exp.over_speed, (build, exp)
    assert bool(int(out["fault"][0]) & tick.FAULT_JOINT_IMPLAUSIBLE) == exp.implausible, (build,
            exp)  # SR-13
    # float32: e_q sums a few terms of size up to |q|: 1e-6 absolute
    np.testing.assert_allclose(out["xs_next"][XS(N, "e_q"):XS(N, "e_q") + N], exp.e_q,
                               rtol=RTOL[build],
                               atol=1e-6 if build == "float32" else 1e-12)
    for k, v in out.items():
        assert np.all(np.isfinite(v)), (build, k)  # SR-1
    fault = int(out["fault"][0])
    assert bool(out["latched"][0]) == exp.latched, (build, exp)  # SR-3, SR-4, SR-7
    assert bool(fault & 1) == exp.latched
    assert bool(fault & tick.FAULT_STALE_SENSOR) == exp.stale  # SR-6, SR-8
    nxt = out["xs_next"]
    assert (nxt[XS(N, "latch")], nxt[XS(N, "seq_prev")], nxt[XS(N, "stale_count")],
            nxt[XS(N, "reset_prev")], nxt[XS(N, "ticks_on")]) == \
        (exp.latch, exp.seq_prev, exp.stale_count, exp.reset_prev, exp.ticks_on)  # SR-14
    F_i = nxt[XS(N, "F_i"):XS(N, "F_i") + 2]  # SR-16: within its bound, 0 on the position axes
    assert np.all(F_i[a["S"] == 1] == 0) and (exp.latched or np.all(np.abs(F_i)
                                                                    <= a["F_i_max"][0]))
    # float32: a filter step and a product of O(100 N) forces by dt K_I, 6e-8 relative each, on
    # terms up to 1e9 dt K_I: 1e-5 relative and 1e-4 N; double: a few ulp of O(100 N)
    np.testing.assert_allclose(F_i, exp.F_i, rtol=RTOL[build],
                               atol=1e-4 if build == "float32" else 1e-9)
    tmax = spec_model.limit(a)
    rtol = RTOL[build]
    assert np.all(np.abs(out["tau"]) <= tmax), (build, out["tau"], tmax)  # SR-2, strictly
    if spec_model.tank_params_valid(a):  # the tank's energy within its bounds, exactly (a clip)
        assert a["E_t_min"][0] <= nxt[XS(N, "E_t")] <= a["E_t_max"][0], (build, nxt, a["E_t_min"],
                a["E_t_max"])
    q_valid = all(spec_model.accepts(INPUT_RANGES["q"], v) for v in a["q"])
    if not q_valid:
        assert not fault & 8  # SR-8: an invalid joint is not a joint outside its limits
    if exp.latched:  # SR-3: the safe torque on this very tick
        np.testing.assert_allclose(out["tau"], exp.safe_tau, rtol=rtol, atol=1e-30)
        assert not fault & tick.FAULT_RATE_LIMITED  # SR-8
    elif np.all(np.abs(exp.tau_prev) <= tmax):  # SR-9 (from above a lowered limit the clip jumps)
        step = a["dtau_max"][0] * a["dt"][0]
        assert np.all(np.abs(out["tau"] - exp.tau_prev) <= step * (1 + rtol) + 40 * rtol)
        # SR-8: bit 64 only when the change was cut to the step
        if fault & tick.FAULT_RATE_LIMITED:
            assert np.max(np.abs(out["tau"] - exp.tau_prev)) >= step * (1 - rtol) - 40 * rtol or \
                np.any(np.abs(out["tau"]) >= tmax * (1 - rtol))
    if not exp.latched and nxt[XS(N, "started")] == 1 and xs[XS(N, "started")] == 1:
        # the filter's closed form, from the prior state (valid: the tick did not latch)
        dt = a["dt"][0]
        alpha_f = dt / (dt + 1 / (2 * math.pi * a["f_c"][0]))
        np.testing.assert_allclose(out["F_f"], xs[:2] + alpha_f * (a["F_e"] - xs[:2]), rtol=rtol,
                                   atol=1e6 * rtol)
    if exp.latched:  # SR-8: bit 2 exactly when the safe torque had to be scaled down
        # SR-13: no rate damped from an implausible sensor
        rates = np.zeros(N) if exp.implausible else a["dq"]
        unscaled = spec_model.safe_torque(rates, a, scaled=False) * (1 - 2.0 ** -20)
        # (clear of the boundary's rounding)
        if np.all(np.abs(np.abs(unscaled) - tmax) > 1e-4 * tmax):
            assert bool(fault & 2) == bool(np.any(np.abs(unscaled) > tmax)), (build, unscaled, tmax)


@pytest.mark.parametrize("build", ["double", "float32"])
@pytest.mark.parametrize("shaping", [{}, {"t_soft": 0.3, "F_axes_only": 1.0, "K_I": 7.0}],
                         ids=["defaults", "shaped"])
def test_exhaustive_non_finite_entries_of_every_input(build, shaping):
    """SR-1, SR-3: NaN, +Inf and -Inf in each entry of each input (gains, tick parameters, F_seq,
    reset and the state included), after 50 valid ticks, at the defaults and with the shaping on
    (SR-14 to SR-16: the soft start mid-ramp, the integral running): finite outputs, bit 1,
    latched, the safe torque within the limit."""
    xs0 = running_state(build, 50, **shaping)
    count = 0
    for name in tick.TICK_INPUTS:
        size = DEFAULTS[name].size
        for j in range(size):
            for bad in (math.nan, math.inf, -math.inf):
                base = np.asarray({**DEFAULTS, **STATE}.get(name, DEFAULTS[name]),
                                  dtype=float).copy()
                if name == "xs":
                    base = xs0.copy()
                elif name == "F_seq":
                    base = np.array([51.0])
                base[j] = bad
                out = call(build, base if name == "xs" else xs0,
                           **{**shaping, **({} if name == "xs" else {name: base}),
                              **({"F_seq": 51.0} if name != "F_seq" else {})})
                for key, v in out.items():
                    assert np.all(np.isfinite(v)), (build, name, j, bad, key)
                assert int(out["fault"][0]) & 1 and out["latched"][0] == 1, (build, name, j, bad)
                assert np.all(np.abs(out["tau"]) <= 40.0), (build, name, j, bad)
                count += 1
    assert count == 3 * sum(v.size for v in DEFAULTS.values())


# ---- a stateful machine: sequences of ticks against the model
# ---------------------------------------

class TickMachine(RuleBasedStateMachine):
    """Random sequences of ticks: valid ticks, NaN inputs, resets pressed, held and released, a
    sensor stalling and its counter wrapping, parameter changes (dtau_max down to the smallest
    accepted, k_stale, tau_max lowered, the energy tank on and off), a corrupted state (E_t
    included); E_t stays within its bounds. After every tick the C is checked against
    ``spec_model``; the reaction time (ticks from an invalid input to the safe torque) is
    recorded."""

    build = "double"

    @initialize()
    def start(self):
        self.xs = np.zeros(tick.state_size(N))
        self.seq = 0.0
        self.params = {"dtau_max": 1000.0, "k_stale": 10.0, "tau_max": [40.0] * 3}
        self.reset = 0.0
        self.reactions, self.pending = [], None

    def _tick(self, advance=True, **inputs):
        if advance:
            self.seq = (self.seq + 1) % 65536
        gains = {k: v for k, v in DEFAULTS.items() if k != "xs"}
        a = _as_build(self.build, {**gains, **STATE, **tick.TICK_DEFAULTS, **self.params,
                                   "F_seq": self.seq,
                                   "reset": self.reset, **inputs})
        exp = spec_model.tick(a, self.xs)
        out = call(self.build, self.xs, **a)
        if exp.observer_margin <= 1:  # the residual at its threshold within the builds' error:
            self.xs = out["xs_next"]  # either reading is right; the next tick starts from the C's
            return out
        if int(out["fault"][0]) & tick.FAULT_TANK_OVERDRAWN:  # SR-18 (the model checks its needs)
            exp = spec_model.overdrawn(a, self.xs, exp)
            assert out["xs_next"][XS(N, "E_t")] == REAL[self.build](exp.E_kept), exp
        assert bool(out["latched"][0]) == exp.latched, (exp, inputs)
        assert bool(int(out["fault"][0]) & tick.FAULT_UNEXPLAINED_TORQUE) == exp.collided, exp
        assert bool(int(out["fault"][0]) & tick.FAULT_STALE_SENSOR) == exp.stale
        # (clear of rounding)
        if min(exp.speed_margin, exp.plausible_margin, exp.governor_margin) > 1e-4:
            f = int(out["fault"][0])
            assert (bool(f & tick.FAULT_OVER_SPEED), bool(f & tick.FAULT_JOINT_IMPLAUSIBLE),
                    bool(f & tick.FAULT_REFERENCE_GOVERNED)) == (exp.over_speed, exp.implausible,
                    bool(exp.governed)), exp
        for v in out.values():
            assert np.all(np.isfinite(v))
        assert np.all(np.abs(out["tau"]) <= spec_model.limit(a))
        E_t = out["xs_next"][XS(N, "E_t")]  # the tank's energy within its bounds, every tick
        assert a["E_t_min"][0] <= E_t <= a["E_t_max"][0], (E_t, inputs)
        # SR-14, SR-16: the soft start's counter exactly; the integral to the build's rounding (a
        # few operations on numbers below 1e9: RTOL relative, 1e-6 N absolute near 0) and within
        # +-F_i_max
        nxt = out["xs_next"]
        assert nxt[XS(N, "ticks_on")] == exp.ticks_on, (exp.ticks_on, inputs)
        F_i = nxt[XS(N, "F_i"):XS(N, "F_i") + 2]
        # (the step dt K_I (F_d - F_f) carries the filtered force's rounding, 6e-8 of O(100 N) in
        # float32, times dt K_I: 10 at K_I = 1e4)
        step_gain = a["dt"][0] * a["K_I"][0]
        np.testing.assert_allclose(F_i, exp.F_i, rtol=RTOL[self.build],
                                   atol=1e-6 * (1 + 100 * step_gain))
        assert np.all(np.abs(F_i) <= a["F_i_max"][0]), F_i
        if exp.invalid:
            self.pending = 0 if self.pending is None else self.pending
        if exp.latched:
            if self.pending is not None:
                # the reaction time: ticks from an invalid input to the safe torque (SR-3 requires
                # 0)
                if np.allclose(out["tau"], exp.safe_tau, rtol=RTOL[self.build], atol=1e-30):
                    self.reactions.append(self.pending)
                    self.pending = None
                else:
                    self.pending += 1
        else:
            self.pending = None
        self.xs = out["xs_next"]
        return out

    @rule()
    def valid(self):
        self._tick()

    @rule(key=st.sampled_from(["q", "dq", "F_e", "F_d", "x_d", "M_d", "dtau_max", "xs", "E_t"]),
          bad=st.sampled_from([math.nan, math.inf, -math.inf]))
    def non_finite(self, key, bad):
        if key in ("xs", "E_t"):  # a corrupted state entry (the tank's energy included): SR-7
            self.xs = self.xs.copy()
            self.xs[XS(N, "stale_count" if key == "xs" else "E_t")] = bad
            self._tick()
            return
        value = np.asarray({**STATE, **self.params}.get(key, DEFAULTS[key]), dtype=float).copy()
        value.flat[0] = bad
        self._tick(**{key: value})

    @rule(ticks=st.integers(1, 14))
    def stall(self, ticks):
        for _ in range(ticks):
            self._tick(advance=False)

    @rule()
    def wrap(self):
        while self.seq < 65533.0:  # forward to the wrap in steps a live counter may take (< 2^15)
            self.seq = min(self.seq + 30000.0, 65533.0)
            self._tick(advance=False)
        self._tick()
        self._tick()

    @rule(level=st.sampled_from([0.0, 1.0, 0.5]))
    def reset_line(self, level):
        self.reset = level
        self._tick()
        if level == 0.5:
            self.reset = 0.0

    # down to the smallest accepted: the smallest positive float32 (a denormal, 1.4e-45; in the
    # double build too), FLT_MIN, then up to the largest
    @rule(dtau_max=st.sampled_from([1.4e-45, float(np.finfo(np.float32).tiny), 1e-9, 30.0, 1000.0,
                                    1e9]))
    def rate(self, dtau_max):
        self.params["dtau_max"] = dtau_max
        self._tick()

    # the energy tank on or off, from full to below its band (gamma 0 at 0.03 J, 1 from 0.09 J of
    # [0, 0.3])
    @rule(on=st.sampled_from([0.0, 1.0]), E_t0=st.sampled_from([0.0, 0.02, 0.06, 0.3]),
          refill=st.sampled_from([0.0, 0.5, 1.0]))
    def tank(self, on, E_t0, refill):
        self.params.update(tank=on, E_t0=E_t0, tank_refill=refill)
        self._tick()

    # the shaping (SR-14 to SR-16): off, a soft start, the force axes only, an integral tight
    # enough to saturate
    @rule(t_soft=st.sampled_from([0.0, 0.005, 0.3]), axes=st.sampled_from([0.0, 1.0]),
          K_I=st.sampled_from([0.0, 7.0, 1e4]), F_i_max=st.sampled_from([0.0, 0.5, 10.0]))
    def shaping(self, t_soft, axes, K_I, F_i_max):
        self.params.update(t_soft=t_soft, F_axes_only=axes, K_I=K_I, F_i_max=F_i_max)
        self._tick()

    @rule(k=st.sampled_from([1.0, 3.0, 10.0, 1000.0]))
    def watchdog(self, k):
        self.params["k_stale"] = k
        self._tick()

    @rule(tm=st.sampled_from([5.0, 40.0, 1e-3]))
    def limit(self, tm):
        self.params["tau_max"] = [tm] * 3
        self._tick()

    # the supervisor's parameters (SR-11 to SR-13): limits tight enough to act, the defaults, opened
    @rule(v_max=st.sampled_from([1e-3, 0.5, 1e3]), v_ref_max=st.sampled_from([1e-3, 0.25, 1e3]),
          q_tol=st.sampled_from([1e-4, 0.005, 1e3]))
    def supervisor(self, v_max, v_ref_max, q_tol):
        self.params.update(v_max=v_max, v_ref_max=v_ref_max, q_tol=q_tol)
        self._tick()

    # the momentum observer (SR-17): off, at its defaults, fast; tight, at its default, opened
    @rule(K_O=st.sampled_from([0.0, 50.0, 1e3]), r_max=st.sampled_from([0.1, 3.0, 1e9]),
          r_rel=st.sampled_from([0.0, 0.3]))
    def observer(self, K_O, r_max, r_rel):
        self.params.update(K_O=K_O, r_max=r_max, r_rel=r_rel)
        self._tick()

    # a joint sensor frozen while it reports a rate (SR-13; the hand's speed 0.1 m/s, SR-11), then
    # at rest again; and a reference that jumps (SR-12)
    @rule(ticks=st.integers(1, 30))
    def frozen(self, ticks):
        for _ in range(ticks):
            self._tick(dq=[0.5, 0.0, 0.0])

    @rule(dx=st.sampled_from([0.01, 0.3, 2.0]))
    def jump(self, dx):
        self._tick(x_d=[STATE["x_d"][0] - dx, STATE["x_d"][1]])

    @invariant()
    def reaction_is_immediate(self):
        # every reaction measured is 0 ticks, and none is still pending (a latched tick that did not
        # command the safe torque)
        assert all(r == 0 for r in getattr(self, "reactions", [])) and getattr(self, "pending",
                None) is None


class TickMachineFloat32(TickMachine):
    build = "float32"


TestTickMachine = TickMachine.TestCase
TestTickMachine.settings = settings(max_examples=60, stateful_step_count=40, deadline=None,
                                    derandomize=True,
                                    suppress_health_check=[HealthCheck.too_slow])
TestTickMachineFloat32 = TickMachineFloat32.TestCase
TestTickMachineFloat32.settings = TestTickMachine.settings


def test_docs_table_is_the_code_table():
    """docs/safety.md prints each table of ranges as the code draws it (``ranges.ranges_table``:
    every field, its valid values, unit and meaning, in order), and every requirement."""
    from pathlib import Path

    from hic_sym.control.ranges import ranges_table

    text = (Path(__file__).resolve().parents[1] / "docs" / "safety.md").read_text()
    for table in (GAIN_RANGES, INPUT_RANGES, TICK_RANGES, TICK_INPUT_RANGES, STATE_RANGES,
                  TANK_RANGES):
        first = next(iter(table))
        assert ranges_table(table) in text, (
            f"docs/safety.md's table of {first}.. is stale: run python -m hic_sym.docs_tables")
    for k in range(1, 18):
        assert f"| SR-{k} |" in text


def test_with_changes_decides_every_gain_as_the_constructor():
    """SR-5 for the sweep's path: ControllerGains.with_changes (a varied run's gains, only what
    changed checked) accepts exactly what the constructor accepts, with the same message, and makes
    the same gains: every gain at and beside each bound of its range, NaN and -inf, on the paper's
    gains."""
    base = hic_sym.ControllerGains.paper()
    for name, b in _gain_cases():
        for value in (b, b * (1 + 1e-12) + 1e-300, b * (1 - 1e-12) - 1e-300):
            size = DEFAULTS[name].size
            v = (value,) * size if size > 1 else value
            try:
                want = dataclasses.replace(base, **{name: v})
            except ValueError as exc:
                with pytest.raises(ValueError) as got:
                    base.with_changes(**{name: v})
                assert str(got.value) == str(exc), (name, value)
            else:
                assert base.with_changes(**{name: v}) == want, (name, value)
    with pytest.raises(ValueError,
                       match="W_v has 3 entries and tau_max 2: both need one per joint"):
        base.with_changes(tau_max=(40.0, 40.0))
    with pytest.raises(ValueError, match="unknown gain 'M_q'"):
        base.with_changes(M_q=1.0)
