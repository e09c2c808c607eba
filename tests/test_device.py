"""The device controller hic_tick: filter, rate limit, latch, watchdog, bad input in both builds,
float32 against double over the recorded sequence, no hidden double, and the firmware on an
emulated Cortex-M4F."""

import math
import re
import subprocess

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import hic_sym
from hic_sym import codegen, device, target
from hic_sym.runtime import CFunction

TOOLS = target.missing_tools()
needs_tools = pytest.mark.skipif(TOOLS is not None, reason=f"no ARM toolchain or QEMU: {TOOLS}")
STATE = {"q": [1.0, -1.0, -1.0], "dq": [0.1, -0.2, 0.3], "x_d": [0.42, 0.13], "F_e": [0.0, -20.0], "F_d": [0.0, -30.0],
         "S": [1.0, 0.0]}


def builds():
    return {"double": CFunction(codegen.library("hic_tick"), "hic_tick"),
            "float32": CFunction(codegen.library_f32(), "hic_tick", real=np.float32)}


def _ticks(fn, n, xs=None, **inputs):
    """n ticks of a CFunction with the same inputs, the state carried: the outputs of each."""
    xs = np.zeros(fn.inputs["xs"].size) if xs is None else xs
    seq0 = inputs.pop("_seq0", 0)  # the sensor counter runs seq0 + 1, seq0 + 2, ...
    outs = []
    for _ in range(n):
        out = fn(copy=True, xs=xs, F_seq=float(seq0 + len(outs) + 1), **inputs)
        xs = out["xs_next"].copy()
        outs.append(out)
    return outs, xs


def test_filter_is_the_first_order_closed_form():
    """F_f starts at the first reading and then follows F_f,k = F (1 - (1 - a)^k), a = dt / (dt + 1/(2 pi f_c))."""
    fn = builds()["double"]
    xs = np.zeros(fn.inputs["xs"].size)
    out, xs = _ticks(fn, 1, xs, **{**STATE, "F_e": [0.0, 0.0]})
    F = np.array([0.0, -30.0])
    outs, _ = _ticks(fn, 50, xs, **{**STATE, "F_e": F, "_seq0": 1})
    a = 1e-3 / (1e-3 + 1 / (2 * math.pi * 100.0))
    for k, o in enumerate(outs, start=1):
        np.testing.assert_allclose(o["F_f"], F * (1 - (1 - a) ** k), rtol=1e-12, atol=1e-12)  # rounding only


def test_rate_limit_and_convergence_to_the_law():
    """From the zero state the torque ramps at dtau_max dt a tick (bit 64), then equals hic_controller's
    torque for the same (filtered, converged) inputs."""
    fn = builds()["double"]
    outs, _ = _ticks(fn, 400, **STATE)
    tau = np.array([o["tau"] for o in outs])
    step = np.abs(np.diff(np.vstack([np.zeros(3), tau]), axis=0)).max(axis=1)
    assert np.all(step <= 1000.0 * 1e-3 * (1 + 1e-12))
    assert int(outs[0]["fault"][0]) & device.FAULT_RATE_LIMITED
    ref = np.array(hic_sym.controller("interpreted").call(STATE)["tau"]).ravel()
    assert np.abs(ref).max() > 3.0  # a torque that needs several ticks of ramp
    np.testing.assert_allclose(tau[-1], ref, rtol=1e-9, atol=1e-9)  # the filter has converged to 1e-17
    assert not int(outs[-1]["fault"][0]) & device.FAULT_RATE_LIMITED


def test_latch_holds_the_safe_torque_until_reset():
    fn = builds()["double"]
    _, xs = _ticks(fn, 300, **STATE)
    bad, xs = _ticks(fn, 1, xs, **{**STATE, "F_e": [0.0, math.nan], "_seq0": 300})
    assert int(bad[0]["fault"][0]) & 1 and bad[0]["latched"][0] == 1
    held, xs = _ticks(fn, 100, xs, **{**STATE, "_seq0": 301})  # valid again, but latched
    assert all(o["latched"][0] == 1 for o in held)
    np.testing.assert_allclose(held[-1]["tau"], -1.0 * np.array(STATE["dq"]), rtol=1e-12)  # D_safe = 1, ramped to
    still, xs = _ticks(fn, 1, xs, **{**STATE, "q": [math.inf, -1, -1], "reset": 1.0, "_seq0": 401})
    assert still[0]["latched"][0] == 1  # a reset with an invalid input does not clear
    fn.set(reset=0.0)
    cleared, xs = _ticks(fn, 1, xs, **{**STATE, "reset": 1.0, "_seq0": 402})
    assert cleared[0]["latched"][0] == 0
    fn.set(reset=0.0)


def test_stale_sensor_watchdog():
    fn = builds()["double"]
    _, xs = _ticks(fn, 5, **STATE)
    outs = []
    for _ in range(12):  # the counter stops at 5
        out = fn(copy=True, xs=xs, F_seq=5.0, **STATE)
        xs = out["xs_next"].copy()
        outs.append(out)
    stale = [bool(int(o["fault"][0]) & device.FAULT_STALE_SENSOR) for o in outs]
    # the reading of tick 5 repeated: 1 tick not advanced after the first repeat ... 10 at the 10th repeat
    assert stale == [False] * 9 + [True] * 3
    assert outs[9]["latched"][0] == 1


@pytest.mark.parametrize("field, value", [("f_c", 500.0), ("f_c", 0.0), ("dt", 0.0), ("dt", -1e-3), ("dtau_max", 0.0),
                                          ("k_stale", 0.5), ("f_c", math.nan), ("dt", math.inf)])
def test_invalid_tick_parameter_faults_in_c_and_raises_in_python(field, value):
    for name, fn in builds().items():
        out = fn(copy=True, **STATE, F_seq=1.0, **{field: value})
        assert int(out["fault"][0]) & 1 and out["latched"][0] == 1, (name, field, value)
        assert np.all(np.isfinite(out["tau"]))
    with pytest.raises(ValueError, match=field):
        device.Device(**{field: value})


@pytest.mark.parametrize("build", ["double", "float32"])
def test_every_non_finite_entry_of_every_input_faults(build):
    """NaN, +Inf and -Inf in each entry of each input (gains, tick parameters, F_seq, reset and the
    state included), after 50 valid ticks: finite outputs, fault bit 1, latched."""
    fn = builds()[build]
    _, xs0 = _ticks(fn, 50, **STATE)
    fn(copy=True, **STATE)  # the valid inputs in the buffers
    valid = {k: v.copy() for k, v in fn.inputs.items()}
    count = 0
    for name in device.TICK_INPUTS:
        for j in range(valid[name].size):
            for bad in (math.nan, math.inf, -math.inf):
                for k, v in valid.items():
                    fn.inputs[k][:] = v
                fn.inputs["xs"][:] = xs0
                fn.inputs["F_seq"][:] = 51.0
                fn.inputs[name][j] = bad
                fn.eval()
                out = fn.outputs
                for key, v in out.items():
                    assert np.all(np.isfinite(v)), (build, name, j, bad, key)
                assert int(out["fault"][0]) & 1 and out["latched"][0] == 1, (build, name, j, bad)
                assert np.all(np.abs(out["tau"]) <= 40.0), (build, name, j, bad)
                count += 1
    assert count == 3 * sum(v.size for v in valid.values())


def test_float32_matches_double_over_the_recorded_sequence(tmp_path):
    """The replay program on the host, float32 build against double (printed as float). Bound 1e-4 N m:
    float32's 6e-8 relative precision, times the DLS condition (<= 2 with w_v = 20), times ~100 for the
    error's growth through a tick's few hundred operations and the filter and rate state carried over
    240 ticks, times torques of 10 N m. The fault bits and the latch must be identical."""
    tau32, f32, l32, _, _ = target.run_host_replay(tmp_path)
    tau64, f64, l64, _, _ = target.run_host_replay(tmp_path, double=True)
    dev = np.abs(tau32 - tau64).max()
    print(f"float32 against double over {len(tau64)} ticks: max |dtau| {dev:.3g} N m (max |tau| {np.abs(tau64).max():.3g})")
    assert dev <= 1e-4
    np.testing.assert_array_equal(f32, f64)
    np.testing.assert_array_equal(l32, l64)
    assert {1, 5, 64, 97} <= set(f64.astype(int))  # the replay exercises latch, bad input, rate limit, stale sensor


def test_replay_outputs_are_the_python_device_outputs(tmp_path):
    """The C replay (double) against the same sequence through the Python Device (float-rounded inputs)."""
    seq = device.replay_sequence().astype(np.float32).astype(float)
    fn = builds()["double"]
    fn.set(S=[1.0, 0.0])
    xs = np.zeros(fn.inputs["xs"].size)
    tau = []
    pos = 0
    for row in seq:
        kw, pos = {}, 0
        for name, size in device.REPLAY_FIELDS:
            kw[name] = row[pos:pos + size]
            pos += size
        out = fn(copy=True, xs=xs, **kw)
        xs = out["xs_next"].copy()
        tau.append(out["tau"])
    tau64, *_ = target.run_host_replay(tmp_path, double=True)
    # the C prints the double result rounded to float: half an ulp of float at |tau| <= 16 N m
    np.testing.assert_allclose(np.array(tau), tau64, rtol=0, atol=1e-6)


@needs_tools
def test_float32_object_calls_no_double_routine(tmp_path):
    obj = target.cross_compile(tmp_path)
    dis = subprocess.run(["arm-none-eabi-objdump", "-d", str(obj)], capture_output=True, text=True).stdout
    undefined = set(re.findall(r"^\s+U (\w+)$", subprocess.run(["arm-none-eabi-nm", str(obj)], capture_output=True,
                                                                  text=True).stdout, re.M))
    assert "__aeabi_d" not in dis and not re.search(r"\bbl\s+[0-9a-f]*\s*<(sin|cos|sqrt|fmin|fmax|floor|fabs)>", dis)
    assert undefined <= {"sinf", "cosf", "sqrtf", "fminf", "fmaxf", "floorf"}, undefined
    # the check can fail: the double build for the same target calls the double routines
    dbl = tmp_path / "double.o"
    subprocess.run(["arm-none-eabi-gcc", *target.TARGET_FLAGS, "-std=c99", "-O2", "-c",
                    str(codegen.generated_dir() / "hic_tick.c"), "-o", str(dbl)], check=True)
    dis_d = subprocess.run(["arm-none-eabi-objdump", "-d", str(dbl)], capture_output=True, text=True).stdout
    assert "__aeabi_d" in dis_d


@needs_tools
def test_firmware_on_emulated_cortex_m4f(tmp_path):
    """The replay on QEMU's mps2-an386 against the host double build, and the target's figures."""
    run = target.run_firmware(tmp_path)
    tau64, f64, l64, _, _ = target.run_host_replay(tmp_path, double=True)
    dev = np.abs(run.tau - tau64).max()
    print(f"Cortex-M4F (QEMU): max |dtau| against double {dev:.3g} N m; instructions a tick median "
          f"{np.median(run.instructions):.0f}, max {run.instructions.max():.0f}; tick .text {run.tick_text} B, "
          f".data {run.tick_data} B, .bss {run.tick_bss} B, stack {run.tick_stack} B; heap symbols {run.heap_symbols}")
    assert dev <= 1e-4  # the float32 bound of the host comparison (newlib's sinf/cosf differ from glibc's)
    np.testing.assert_array_equal(run.fault, f64)
    np.testing.assert_array_equal(run.latched, l64)
    assert run.instructions.max() <= 5000 and run.tick_text <= 16 * 1024 and run.tick_stack <= 1024
    assert run.tick_data == 0 and run.tick_bss == 0 and run.heap_symbols == ()


# --- property tests: the tick's guarantees, in both builds -------------------------------------------

_BUILDS = builds()
_DEFAULTS = {k: v.copy() for k, v in _BUILDS["double"].copy().inputs.items()}  # the Function's default_in
finite_val = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)


@st.composite
def tick_inputs(draw):
    """Every input of hic_tick: a random state and references, valid or invalid tick parameters, a
    random prior state, and NaN or Inf in one entry of any input (in a quarter of the cases)."""
    P = hic_sym.ArmParams.paper()
    args = {k: v.copy() for k, v in _DEFAULTS.items()}
    lo, hi = np.array(P.q_min), np.array(P.q_max)
    args["q"] = np.array([draw(st.floats(a - 1.0, b + 1.0)) for a, b in zip(lo, hi)])
    args["dq"] = np.array([draw(st.floats(-5, 5)) for _ in range(3)])
    for k, (a, b) in {"x_d": (-0.7, 0.7), "dx_d": (-2, 2), "ddx_d": (-10, 10), "F_d": (-150, 150),
                      "F_e": (-150, 150)}.items():
        args[k] = np.array([draw(st.floats(a, b)) for _ in range(2)])
    args["S"] = np.array([draw(st.sampled_from([0.0, 1.0])) for _ in range(2)])
    args["jla"] = np.array([draw(st.sampled_from([0.0, 1.0]))])
    # tick parameters: valid, away from the boundaries (so that float32 and double agree on validity)
    dt = draw(st.floats(2e-4, 5e-3))
    tp = {"dt": dt, "f_c": draw(st.floats(0.02, 0.95)) * 0.5 / dt, "dtau_max": draw(st.floats(1.0, 5000.0)),
          "k_stale": float(draw(st.sampled_from([1, 3, 10])))}
    invalid_param = draw(st.sampled_from([None] * 6 + list(device.TICK_PARAMS)))
    if invalid_param is not None:
        tp[invalid_param] = draw(st.sampled_from({"dt": [0.0, -1e-3], "f_c": [0.0, -5.0, 0.5 / dt * (1 + 1e-6), 2.0 / dt],
                                                  "dtau_max": [0.0, -1.0], "k_stale": [0.0, 0.5]}[invalid_param]))
    args.update({k: np.array([v]) for k, v in tp.items()})
    # the prior state: F_f (2), tau_prev (3, within the torque limit), latch, seq_prev, stale_count, started
    seq_prev = float(draw(st.integers(0, 1000)))
    xs = np.concatenate([[draw(st.floats(-100, 100)) for _ in range(2)], [draw(st.floats(-40, 40)) for _ in range(3)],
                         [draw(st.sampled_from([0.0, 1.0])), seq_prev, float(draw(st.integers(0, 12))),
                          draw(st.sampled_from([0.0, 1.0]))]])
    args["xs"] = xs
    args["F_seq"] = np.array([seq_prev + draw(st.sampled_from([0.0, 1.0, 1.0, 2.0]))])
    args["reset"] = np.array([draw(st.sampled_from([0.0, 1.0]))])
    injected = None
    if draw(st.integers(0, 3)) == 0:
        key = draw(st.sampled_from(list(device.TICK_INPUTS)))
        j = draw(st.integers(0, args[key].size - 1))
        args[key] = args[key].copy()
        args[key][j] = draw(st.sampled_from([math.nan, math.inf, -math.inf]))
        injected = (key, j)
    return args, injected, invalid_param


@pytest.mark.parametrize("build", ["double", "float32"])
@settings(max_examples=250, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(case=tick_inputs())
def test_property_tick_guarantees(build, case):
    """Each build, input by input: finite outputs; |tau| <= tau_max; fault bit 1 and the latch exactly
    when an entry is not finite, a tick parameter is invalid, the sensor is stale, or the latch was
    held without reset; the torque moves at most dtau_max dt from the last tick's; while latched it
    heads for the safe damping torque; the filter is its closed form."""
    args, injected, invalid_param = case
    fn = _BUILDS[build]
    out = {k: v.astype(float) for k, v in fn(copy=True, **args).items()}
    for k, v in out.items():
        assert np.all(np.isfinite(v)), (build, k, injected)
    # float32: the inputs are rounded to float, 6e-8 relative; the comparisons get 1e-5 relative
    rtol = 1e-5 if build == "float32" else 1e-12
    xs = args["xs"]
    state_ok = bool(np.all(np.isfinite(xs)))
    tick_ok = invalid_param is None and (injected is None or injected[0] not in (*device.TICK_PARAMS, "F_seq", "reset"))
    tau_max = 40.0
    if injected is not None and injected[0] == "tau_max":
        tau_max = 0.0  # a non-finite limit holds the torque at 0
    assert np.all(np.abs(out["tau"]) <= tau_max * (1 + rtol)), (build, out["tau"])
    stale = (state_ok and xs[8] == 1 and np.isfinite(args["F_seq"][0]) and args["F_seq"][0] == xs[6]
             and xs[7] + 1 >= args["k_stale"][0] and tick_ok)
    held = state_ok and xs[5] == 1 and args["reset"][0] == 0
    must_latch = injected is not None or invalid_param is not None or stale or held
    fault = int(out["fault"][0])
    assert bool(out["latched"][0]) == bool(fault & 1), build
    if must_latch:
        assert out["latched"][0] == 1, (build, injected, invalid_param, stale, held)
    # unlatched with finite inputs is the law's (not flagged) or a stale/hold case, which latches
    if out["latched"][0] == 0:
        assert not must_latch
    tau_prev = xs[2:5] if state_ok else np.zeros(3)
    step = args["dtau_max"][0] * args["dt"][0]
    if tick_ok and tau_max > 0:  # (a non-finite torque limit drops the torque to 0 at once)
        assert np.all(np.abs(out["tau"] - tau_prev) <= step * (1 + rtol) + 40 * rtol), (build, out["tau"], tau_prev)
        if fault & device.FAULT_RATE_LIMITED:  # it acted: the full step was taken, or the torque limit cut it
            assert (np.max(np.abs(out["tau"] - tau_prev)) >= step * (1 - rtol) - 40 * rtol
                    or np.any(np.abs(out["tau"]) >= tau_max * (1 - rtol))), (build, out["tau"], tau_prev, step)
    if out["latched"][0] == 1 and injected is None:
        # towards -D_safe dq (D_safe = 1 N m s/rad), rate limited from tau_prev, inside the torque limit
        target_tau = -args["dq"]
        if tick_ok:
            d = target_tau - tau_prev
            beta = min(1.0, step / max(np.max(np.abs(d)), 1e-30))
            target_tau = tau_prev + beta * d
            if abs(beta - 1) > 1e-4:  # (clear of the boundary, where float32 may round either way)
                assert bool(fault & device.FAULT_RATE_LIMITED) == (beta < 1), (build, beta)
        np.testing.assert_allclose(out["tau"], np.clip(target_tau, -40, 40), rtol=rtol, atol=40 * rtol)
    if injected is None and tick_ok and state_ok and xs[8] == 1:
        a = args["dt"][0] / (args["dt"][0] + 1 / (2 * math.pi * args["f_c"][0]))
        np.testing.assert_allclose(out["F_f"], xs[:2] + a * (args["F_e"] - xs[:2]), rtol=rtol, atol=150 * rtol)


@pytest.mark.parametrize("double", [True, False])
def test_host_timing_harness_keeps_every_tick_finite(tmp_path, double):
    """The C harness behind `hic-sym bench`'s worst-case table, short: 10^4 ticks, half random with
    NaN or Inf in one entry in eight; it fails (BuildError) if any torque or state is not finite."""
    t = target.host_tick_timing(tmp_path, double=double, ticks=10_000)
    # one random tick in eight injects a bad entry, 625 in all; each latches, and a reset (one
    # random tick in four) clears it, so the ticks with bit 1 are at least those injected
    assert 625 * 0.7 <= t.invalid <= 10_000, t.invalid
    for stats in (t.recorded, t.random, t.all, t.clock):
        assert 0 <= stats[0] <= stats[1] <= stats[2], stats  # median <= p99.9 <= max
    with pytest.raises(ValueError, match="ticks"):
        target.host_tick_timing(tmp_path, ticks=0)
