"""The device controller hic_tick: filter, rate limit, latch, watchdog, bad input in both builds,
float32 against double over the recorded sequence, no hidden double, and the firmware on an
emulated Cortex-M4F."""

import math
import os
import re
import subprocess

import numpy as np
import pytest

import hic_sym
from hic_sym.codegen import build as codegen
from hic_sym.codegen import target
from hic_sym.codegen.runtime import CFunction
from hic_sym.control import tick
from hic_sym.sim.device import REPLAY_FIELDS, Device, replay_sequence

D_SAFE = hic_sym.ControllerGains().D_safe  # the safe torque's default damping (N m s/rad)

TOOLS = target.missing_tools()
# Without the toolchain the target tests skip, saying why; .ci/run sets HIC_SYM_REQUIRE_TARGET=1
# when it installed it, so that there a missing tool is a failure, not a skip.
REQUIRE_TARGET = os.environ.get("HIC_SYM_REQUIRE_TARGET") == "1"
needs_tools = pytest.mark.skipif(TOOLS is not None and not REQUIRE_TARGET,
                                 reason=f"no ARM toolchain or QEMU: {TOOLS}")


def test_target_toolchain_present_when_required():
    """In CI (HIC_SYM_REQUIRE_TARGET=1) the ARM toolchain and QEMU must be there: the target tests
    run."""
    if not REQUIRE_TARGET:
        pytest.skip("HIC_SYM_REQUIRE_TARGET is not set")
    assert TOOLS is None, TOOLS
# at rest: held over ticks, a constant q with a rate is a frozen joint sensor (SR-13)
STATE = {"q": [1.0, -1.0, -1.0], "dq": [0.0, 0.0, 0.0], "x_d": [0.42, 0.13], "F_e": [0.0, -20.0],
         "F_d": [0.0, -30.0],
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
    """F_f starts at the first reading and then follows F_f,k = F (1 - (1 - a)^k),
    a = dt / (dt + 1/(2 pi f_c))."""
    fn = builds()["double"]
    xs = np.zeros(fn.inputs["xs"].size)
    out, xs = _ticks(fn, 1, xs, **{**STATE, "F_e": [0.0, 0.0]})
    F = np.array([0.0, -30.0])
    outs, _ = _ticks(fn, 50, xs, **{**STATE, "F_e": F, "_seq0": 1})
    a = 1e-3 / (1e-3 + 1 / (2 * math.pi * 100.0))
    for k, o in enumerate(outs, start=1):
        # rounding only
        np.testing.assert_allclose(o["F_f"], F * (1 - (1 - a) ** k), rtol=1e-12, atol=1e-12)


def test_rate_limit_and_convergence_to_the_law():
    """From the zero state the torque ramps at dtau_max dt a tick (bit 64), then equals
    hic_controller's torque for the same (filtered, converged) inputs."""
    fn = builds()["double"]
    outs, _ = _ticks(fn, 400, **STATE)
    tau = np.array([o["tau"] for o in outs])
    step = np.abs(np.diff(np.vstack([np.zeros(3), tau]), axis=0)).max(axis=1)
    assert np.all(step <= 1000.0 * 1e-3 * (1 + 1e-12))
    assert int(outs[0]["fault"][0]) & tick.FAULT_RATE_LIMITED
    ref = np.array(hic_sym.controller("interpreted").call(STATE)["tau"]).ravel()
    assert np.abs(ref).max() > 3.0  # a torque that needs several ticks of ramp
    # the filter has converged to 1e-17
    np.testing.assert_allclose(tau[-1], ref, rtol=1e-9, atol=1e-9)
    assert not int(outs[-1]["fault"][0]) & tick.FAULT_RATE_LIMITED


def test_latch_holds_the_safe_torque_until_reset():
    """SR-3, SR-4: latched at once on the safe torque (no ramp), held on valid ticks, not cleared by
    a reset on an invalid tick nor by a reset held high, cleared by the next rising edge."""
    fn = builds()["double"]
    _, xs = _ticks(fn, 300, **STATE)
    bad, xs = _ticks(fn, 1, xs, **{**STATE, "F_e": [0.0, math.nan], "_seq0": 300})
    assert int(bad[0]["fault"][0]) & 1 and bad[0]["latched"][0] == 1
    # -D_safe dq (the default D_safe), at once
    np.testing.assert_allclose(bad[0]["tau"], -D_SAFE * np.array(STATE["dq"]), rtol=1e-12)
    held, xs = _ticks(fn, 100, xs, **{**STATE, "_seq0": 301})  # valid again, but latched
    assert all(o["latched"][0] == 1 for o in held)
    np.testing.assert_allclose(held[-1]["tau"], -D_SAFE * np.array(STATE["dq"]), rtol=1e-12)
    still, xs = _ticks(fn, 1, xs, **{**STATE, "q": [math.inf, -1, -1], "reset": 1.0, "_seq0": 401})
    assert still[0]["latched"][0] == 1  # a reset with an invalid input does not clear
    high, xs = _ticks(fn, 1, xs, **{**STATE, "reset": 1.0, "_seq0": 402})
    assert high[0]["latched"][0] == 1  # held high since the invalid tick: no rising edge
    _, xs = _ticks(fn, 1, xs, **{**STATE, "reset": 0.0, "_seq0": 403})
    cleared, xs = _ticks(fn, 1, xs, **{**STATE, "reset": 1.0, "_seq0": 404})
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
    stale = [bool(int(o["fault"][0]) & tick.FAULT_STALE_SENSOR) for o in outs]
    # the reading of tick 5 repeated: 1 tick not advanced after the first repeat ... 10 at the 10th
    # repeat
    assert stale == [False] * 9 + [True] * 3
    assert outs[9]["latched"][0] == 1


@pytest.mark.parametrize("field, value", [("f_c", 500.0), ("f_c", 0.0), ("dt", 0.0), ("dt", -1e-3),
                                          ("dtau_max", 0.0),
                                          ("k_stale", 0.5), ("f_c", math.nan), ("dt", math.inf)])
def test_invalid_tick_parameter_faults_in_c_and_raises_in_python(field, value):
    for name, fn in builds().items():
        out = fn(copy=True, **STATE, F_seq=1.0, **{field: value})
        assert int(out["fault"][0]) & 1 and out["latched"][0] == 1, (name, field, value)
        assert np.all(np.isfinite(out["tau"]))
    with pytest.raises(ValueError, match=field):
        Device(**{field: value})


def test_a_tick_parameter_assigned_to_the_device_is_checked_and_reaches_the_tick():
    """A new user's finding: ``dev.dt = 0`` was accepted and ignored (the tick kept 1 ms). An
    assignment goes through ``set``: refused, naming the field and value, or sent to the tick (a
    200 Hz f_c above Nyquist at 2.5 ms: refused; dt = 2 ms: the tick's own input)."""
    dev = Device()
    with pytest.raises(ValueError, match=r"dt must be in \(0, 1\] s, got 0"):
        dev.dt = 0.0
    assert dev.dt == 1e-3
    dev.dt = 2e-3
    assert dev.dt == 2e-3
    # the tick's filter step a = dt / (dt + 1 / (2 pi f_c)) with the new dt: F_f = a F_e after a
    # first reading of 0 (rounding: a few ulp)
    dev.tick(**{**STATE, "F_e": [0.0, 0.0]}, F_seq=1.0)
    out = dev.tick(**{**STATE, "F_e": [10.0, 0.0]}, F_seq=2.0)
    fc = tick.TICK_DEFAULTS["f_c"]
    assert out["F_f"][0] == pytest.approx(10.0 * 2e-3 / (2e-3 + 1 / (2 * math.pi * fc)), rel=1e-12)
    with pytest.raises(ValueError, match="f_c"):
        dev.f_c = 250.0  # Nyquist at 2 ms: 250 Hz
    assert dev.f_c == tick.TICK_DEFAULTS["f_c"]


@pytest.mark.parametrize("field, value, label", [("K_jl", -1.0, "K_jl"),
                                                 ("D_safe", math.nan, "D_safe"),
                                                 ("S", [1.0, 0.5], "S[1]"),
                                                 ("tau_max", [5.0, 5.0, -1.0], "tau_max[2]"),
                                                 ("tank", 0.5, "tank"), ("E_t0", -5.0, "E_t0"),
                                                 ("jla", "on", "jla")])
def test_device_set_refuses_a_gain_or_tank_parameter_outside_its_range(field, value, label):
    """Device.set checks gains and the tank's parameters against the one range table, as
    ControllerGains and TankParams do (the C would only latch, with bit 1: the value the tick
    refuses, named in Python); the state it keeps is untouched, and a valid set is taken."""
    dev = Device()
    with pytest.raises(ValueError, match=rf"{re.escape(label)} must be"):
        dev.set(**{field: value})
    assert not np.any(dev.state)
    dev.set(K_jl=10.0, S=[1.0, 0.0], tau_max=[5.0, 5.0, 5.0], tank=1.0, E_t0=0.2)
    out = dev.tick(**STATE, F_seq=1.0)
    assert out["latched"][0] == 0 and not int(out["fault"][0]) & 1


@pytest.mark.parametrize("tank", [False, True])
def test_float32_matches_double_over_the_recorded_sequence(tmp_path, tank):
    """The replay program on the host, float32 build against double (printed as float), with the
    energy tank off and on (E_t0 = 0.06 J of 0.3: its scaling acts, from 0.5). Bound 1e-4 N m (issue
    22's bar for the tank too): float32's 6e-8 relative precision, times the DLS condition (<= 2
    with w_v = 20), times ~100 for the error's growth through a tick's few hundred operations and
    the filter, rate and tank state carried over 240 ticks, times torques of 10 N m. The fault bits
    and the latch must be identical."""
    tau32, f32, l32, _, _ = target.run_host_replay(tmp_path, tank=tank)
    tau64, f64, l64, _, _ = target.run_host_replay(tmp_path, double=True, tank=tank)
    dev = np.abs(tau32 - tau64).max()
    print(f"float32 against double over {len(tau64)} ticks (tank {tank}): max |dtau| {dev:.3g} N m "
          f"(max |tau| {np.abs(tau64).max():.3g})")
    assert dev <= 1e-4
    np.testing.assert_array_equal(f32, f64)
    np.testing.assert_array_equal(l32, l64)
    # the replay exercises the latch, the stale sensor, the rate limit and the joint sensor's
    # plausibility
    bits = f64.astype(int)
    for bit in (1, tick.FAULT_STALE_SENSOR, tick.FAULT_RATE_LIMITED, tick.FAULT_REFERENCE_GOVERNED,
                tick.FAULT_JOINT_IMPLAUSIBLE):
        assert np.any(bits & bit), bit


def test_replay_outputs_are_the_python_device_outputs(tmp_path):
    """The C replay (double) against the same sequence through the Python Device (float-rounded
    inputs)."""
    seq = replay_sequence().astype(np.float32).astype(float)
    fn = builds()["double"]
    fn.set(S=[1.0, 0.0])
    xs = np.zeros(fn.inputs["xs"].size)
    tau = []
    pos = 0
    for row in seq:
        kw, pos = {}, 0
        for name, size in REPLAY_FIELDS:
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
    dis = subprocess.run(["arm-none-eabi-objdump", "-d", str(obj)], capture_output=True,
                         text=True).stdout
    undefined = set(re.findall(r"^\s+U (\w+)$", subprocess.run(["arm-none-eabi-nm", str(obj)],
            capture_output=True,
                                                                  text=True).stdout, re.M))
    assert "__aeabi_d" not in dis and not re.search(
        r"\bbl\s+[0-9a-f]*\s*<(sin|cos|sqrt|fmin|fmax|floor|fabs)>", dis)
    assert undefined <= {"sinf", "cosf", "sqrtf", "fminf", "fmaxf", "floorf"}, undefined
    # the check can fail: the double build for the same target calls the double routines
    dbl = tmp_path / "double.o"
    subprocess.run(["arm-none-eabi-gcc", *target.TARGET_FLAGS, "-std=c99", "-O2", "-c",
                    str(codegen.generated_dir() / "hic_tick.c"), "-o", str(dbl)], check=True)
    dis_d = subprocess.run(["arm-none-eabi-objdump", "-d", str(dbl)], capture_output=True,
                           text=True).stdout
    assert "__aeabi_d" in dis_d


@pytest.fixture(scope="module")
def tick_without_tank(tmp_path_factory):
    """The replay on the target of the tick generated without the tank's graph
    (``build_tick(tank=False)``): the reference of issue 22's instruction bar, built by the same
    toolchain in the same run."""
    tmp = tmp_path_factory.mktemp("no_tank")
    return target.run_firmware(tmp, source=target.tick_source_without_tank(tmp / "src"))


@needs_tools
@pytest.mark.parametrize("tank", [False, True])
def test_firmware_on_emulated_cortex_m4f(tmp_path, tank, tick_without_tank):
    """The replay on QEMU's mps2-an386 against the host double build, and the target's figures, with
    the energy tank off and on (``target.build_firmware``'s ``tank``), against the tick without the
    tank's graph."""
    run = target.run_firmware(tmp_path, tank=tank)
    tau64, f64, l64, _, _ = target.run_host_replay(tmp_path, double=True, tank=tank)
    dev = np.abs(run.tau - tau64).max()
    base = tick_without_tank.instructions.max()
    print(
        f"Cortex-M4F (QEMU, tank {tank}): max |dtau| against double {dev:.3g} N m; "
        f"instructions a tick median "
        f"{np.median(run.instructions):.0f}, max {run.instructions.max():.0f} (without the "
        f"tank's graph: median "
        f"{np.median(tick_without_tank.instructions):.0f}, max {base:.0f}); tick .text "
        f"{run.tick_text} B, "
        f".data {run.tick_data} B, .bss {run.tick_bss} B, stack {run.tick_stack} B; heap symbols "
        f"{run.heap_symbols}")
    # the float32 bound of the host comparison (newlib's sinf/cosf differ from glibc's)
    assert dev <= 1e-4
    np.testing.assert_array_equal(run.fault, f64)
    np.testing.assert_array_equal(run.latched, l64)
    # without the tank's graph the tick computes the same torque where the tank is off
    if not tank:
        np.testing.assert_array_equal(tick_without_tank.tau, run.tau)
    # issue 22's bar: with the tank, at most 15 % more instructions than the tick without its graph,
    # measured side by side (this build: see docs/passivity.md). Regression bounds about 10 % above
    # this build's measured 19299 B of .text (fminf/fmaxf inline; the supervisor's SR-11 to SR-13
    # added 3.7 kB, the observer and its rewrites 0.5 kB) and 648 B of stack (584 before the
    # observer, SR-17: its state and the shared sine-cosine pairs; the 1 KiB bar is
    # tests/test_pil.py's)
    assert run.instructions.max() <= 1.15 * base
    assert run.tick_text <= 21200 and run.tick_stack <= 712
    assert run.tick_data == 0 and run.tick_bss == 0 and run.heap_symbols == ()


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


def test_a_stale_replay_header_is_refused(tmp_path):
    """The replay header records the hic_tick.c it was made for; another source is refused by
    name."""
    gen = codegen.generated_dir()
    assert target.check_replay(gen).name == "hic_tick_replay.h"
    (tmp_path / "hic_tick.c").write_bytes((gen / "hic_tick.c").read_bytes() + b"/* edited */\n")
    (tmp_path / "hic_tick_replay.h").write_bytes((gen / "hic_tick_replay.h").read_bytes())
    with pytest.raises(codegen.BuildError, match="stale"):
        target.check_replay(tmp_path)


FMINMAX_HARNESS = r"""
#include <fenv.h>
#include <math.h>
#include <stdio.h>
#include <string.h>
#define casadi_real float
%s
static unsigned bits(float v) { unsigned u; memcpy(&u, &v, sizeof u); return u; }
int main(void) {
  float x, y, mx, mn;
  while (scanf("%%a %%a", &x, &y) == 2) {
    feclearexcept(FE_ALL_EXCEPT);
    mx = casadi_fmax(x, y);
    mn = casadi_fmin(x, y);
    int invalid = fetestexcept(FE_INVALID) != 0;
    printf("%%08x %%08x %%08x %%08x %%d\n", bits(mx), bits(fmaxf(x, y)), bits(mn),
           bits(fminf(x, y)), invalid);
  }
  return 0;
}
"""


def test_the_float32_ticks_inline_fmin_fmax_are_c99s(tmp_path):
    """The float32 tick's fminf and fmaxf written inline (``codegen.float32``: one comparison where
    x wins) against the C library's, over special values (+-0, +-inf, NaN, the smallest and largest
    floats, subnormals) and seeded random pairs, every ordered pair: the same value (two NaN give a
    NaN; C99 leaves the sign of a tie of +0 and -0 open, where the inline ones give y's bits), and
    no invalid-operation flag raised, a quiet NaN included (quiet comparisons, as the library's)."""
    src = (codegen.generated_dir() / "hic_tick_f32.c").read_text()
    funcs = "".join(re.search(rf"casadi_real casadi_{f}\(casadi_real x.*?\n}}\n", src, re.S)
                    .group(0) for f in ("fmax", "fmin"))
    assert "y != y" in funcs and "isgreater" in funcs  # the inline form, not the library's call
    (tmp_path / "h.c").write_text(FMINMAX_HARNESS % funcs)
    subprocess.run([os.environ.get("CC", "cc"), "-std=c99", "-O2", "-fno-math-errno", "-Wall",
                    "-Wextra", "-Werror", str(tmp_path / "h.c"), "-o", str(tmp_path / "h"),
                    "-lm"], check=True)
    special = np.array([0.0, -0.0, np.inf, -np.inf, np.nan, 1.0, -1.0, 1.4e-45, -1.4e-45,
                        1.17549435e-38, 3.4028235e38, -3.4028235e38, 0.5, 2.0], np.float32)
    rand = np.random.default_rng(2026).standard_normal(200).astype(np.float32)
    vals = np.concatenate([special, rand[:40]])
    pairs = [(a, b) for a in vals for b in vals] + list(zip(rand[40:120], rand[120:]))
    text = "".join(f"{float(a).hex()} {float(b).hex()}\n" for a, b in pairs)
    out = subprocess.run([str(tmp_path / "h")], input=text, capture_output=True, text=True,
                         check=True).stdout.split()
    words = np.array(out).reshape(-1, 5)
    assert len(words) == len(pairs) and np.all(words[:, 4] == "0")  # FE_INVALID never raised
    got = np.array([int(w, 16) for w in words[:, :4].ravel()], np.uint32).view(
        np.float32).reshape(-1, 4)
    for (x, y), (mx, mx_lib, mn, mn_lib) in zip(pairs, got):
        for ours, lib in ((mx, mx_lib), (mn, mn_lib)):
            assert (np.isnan(ours) and np.isnan(lib)) or ours == lib, (x, y, ours, lib)
        if x == y:  # a tie (+0 and -0 included): y, bit for bit
            assert mx.tobytes() == mn.tobytes() == np.float32(y).tobytes(), (x, y)
