"""The safety layer inside the controller Function, and the simulator's divergence and step
checks."""

import json
import math
import multiprocessing
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import hic_sym
from hic_sym import ArmParams
from hic_sym.codegen import build as codegen
from hic_sym.control.faults import (
    FAULT_BITS,
    FAULT_FORCE_LIMIT,
    FAULT_INVALID_INPUT,
    FAULT_JOINT_LIMIT,
    FAULT_NEAR_SINGULARITY,
    FAULT_TORQUE_SATURATED,
    decode_fault,
)

REPO = Path(__file__).resolve().parents[1]
PAPER = ArmParams.paper()
COMPILED = hic_sym.controller("compiled")
INTERPRETED = hic_sym.controller("interpreted")
TAU_MAX = np.array([40.0, 40.0, 40.0])
F_MAX = 80.0
W_0 = 0.01


def _out(f, args):
    return {k: np.array(v, dtype=float).ravel() for k, v in f.call(args).items()}


def _manipulability(q):
    import casadi as ca

    from hic_sym.control.tasks import null_vector_expr
    return float(ca.norm_2(null_vector_expr(PAPER, ca.DM(q))))


finite = st.floats(-1e3, 1e3, allow_nan=False)
bad_value = st.sampled_from([math.nan, math.inf, -math.inf])


@st.composite
def controller_inputs(draw):
    lo, hi = np.array(PAPER.q_min), np.array(PAPER.q_max)
    # states inside the limits and up to 1 rad beyond them
    q = np.array([draw(st.floats(a - 1.0, b + 1.0)) for a, b in zip(lo, hi)])
    args = {
        "q": q,
        "dq": np.array([draw(st.floats(-5, 5)) for _ in range(3)]),
        "x_d": np.array([draw(st.floats(-0.7, 0.7)) for _ in range(2)]),
        "dx_d": np.array([draw(st.floats(-2, 2)) for _ in range(2)]),
        "ddx_d": np.array([draw(st.floats(-10, 10)) for _ in range(2)]),
        "F_d": np.array([draw(st.floats(-150, 150)) for _ in range(2)]),
        "F_e": np.array([draw(st.floats(-150, 150)) for _ in range(2)]),
        "S": np.array([draw(st.sampled_from([0.0, 1.0])) for _ in range(2)]),
        "jla": draw(st.sampled_from([0.0, 1.0])),
    }
    injected = draw(st.booleans())
    if injected:
        key = draw(st.sampled_from(["q", "dq", "x_d", "dx_d", "ddx_d", "F_d", "F_e"]))
        i = draw(st.integers(0, args[key].size - 1))
        args[key] = args[key].copy()
        args[key][i] = draw(bad_value)
    return args, injected


@settings(max_examples=300, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(controller_inputs())
def test_property_finite_bounded_and_flagged(case):
    args, injected = case
    a, b = _out(COMPILED, args), _out(INTERPRETED, args)
    for k in a:
        assert np.all(np.isfinite(a[k])), k
        # same arithmetic compiled and interpreted: agreement to rounding (outputs reach ~1e3)
        np.testing.assert_allclose(a[k], b[k], rtol=1e-12, atol=1e-12, err_msg=k)
    tau, fault = a["tau"], int(a["fault"][0])
    assert np.all(np.abs(tau) <= TAU_MAX)  # SR-2, strictly: the limit acts at tau_max (1 - 2^-20)
    assert bool(fault & FAULT_INVALID_INPUT) == injected
    assert bool(fault & FAULT_TORQUE_SATURATED) == bool(
        np.isclose(np.max(np.abs(tau) / TAU_MAX), 1 - 2.0 ** -20, rtol=1e-12))
    if np.all(np.isfinite(args["F_e"])):
        assert bool(fault & FAULT_FORCE_LIMIT) == (np.linalg.norm(args["F_e"]) > F_MAX)
    if np.all(np.isfinite(args["q"])):
        q = args["q"]
        outside = np.any(q < PAPER.q_min) or np.any(q > PAPER.q_max)
        assert bool(fault & FAULT_JOINT_LIMIT) == outside
        assert bool(fault & FAULT_NEAR_SINGULARITY) == (_manipulability(q) < W_0)
    if injected:
        dq = args["dq"]
        # -D_safe dq (the default), per entry (SR-3)
        D = hic_sym.ControllerGains().D_safe
        expected = np.where(np.abs(dq) <= 1e9, -D * np.where(np.isfinite(dq), dq, 0.0), 0.0)
        over = max(1.0, np.max(np.abs(expected) / TAU_MAX) / (1 - 2.0 ** -20))  # SR-2's margin
        np.testing.assert_allclose(tau, expected / over, rtol=1e-12, atol=0)


def test_saturation_keeps_direction():
    # far from x: big torque
    args = {"q": [1.0, -1.0, -1.0], "dq": [2.0, -1.0, 3.0], "x_d": [0.2, 0.3]}
    free = _out(COMPILED, {**args, "tau_max": 1e9})
    capped = _out(COMPILED, {**args, "tau_max": [5.0, 5.0, 5.0]})
    assert np.abs(free["tau"]).max() > 5.0
    assert capped["fault"][0] == FAULT_TORQUE_SATURATED
    # SR-2: the limit acts at 5 (1 - 2^-20)
    alpha = 5.0 / np.abs(free["tau"]).max() * (1 - 2.0 ** -20)
    np.testing.assert_allclose(capped["tau"], alpha * free["tau"], rtol=1e-12)  # parallel, scaled
    assert np.abs(capped["tau"]).max() == pytest.approx(5.0 * (1 - 2.0 ** -20), rel=1e-12)
    assert np.abs(capped["tau"]).max() <= 5.0


def test_force_limit_backs_off():
    args = {"q": [1.0, -1.0, -1.0], "dq": [0.0, 0.1, 0.0], "x_d": [0.42, 0.13], "S": [1.0, 0.0],
            "F_d": [0.0, -30.0]}
    over = _out(COMPILED, {**args, "F_e": [0.0, -90.0]})
    assert int(over["fault"][0]) & FAULT_FORCE_LIMIT
    # beyond F_max the law runs as if F_d were 0: the hand is pushed back by F_e alone
    no_fd = _out(COMPILED, {**args, "F_e": [0.0, -90.0], "F_d": [0.0, 0.0], "F_max": 1e9})
    np.testing.assert_allclose(over["tau"], no_fd["tau"], rtol=1e-12)
    # the hand is commanded away from the wall (+y); below the limit, F_d = -30 N against a measured
    # -20 N presses on (-y). J ddq_cmd is the commanded hand acceleration less dJ dq (0 at dq = 0 up
    # to the small dq[1] here), so its sign is the direction.
    J = np.array(hic_sym.ArmModel(PAPER).J(args["q"]))
    assert (J @ over["ddq_cmd"])[1] > 0
    below = _out(COMPILED, {**args, "F_e": [0.0, -20.0]})
    assert not int(below["fault"][0]) & FAULT_FORCE_LIMIT
    assert (J @ below["ddq_cmd"])[1] < 0
    # a desired force beyond F_max is clipped to it
    big = _out(COMPILED, {**args, "F_e": [0.0, -20.0], "F_d": [0.0, -500.0]})
    clip = _out(COMPILED, {**args, "F_e": [0.0, -20.0], "F_d": [0.0, -F_MAX]})
    np.testing.assert_allclose(big["tau"], clip["tau"], rtol=1e-12)


def test_decode_fault():
    both = decode_fault(FAULT_INVALID_INPUT | FAULT_JOINT_LIMIT)
    assert len(both) == 2 and "invalid input" in both[0] and "joint outside" in both[1]
    assert decode_fault(0) == []
    assert len(decode_fault(31)) == 5  # the five documented bits
    # a tick's output as it comes (shape (1,)), and the tick's own table: bit 1 is its latch
    from hic_sym.control.faults import TICK_FAULT_BITS

    latched = decode_fault(np.array([1025.0]), TICK_FAULT_BITS)
    assert len(latched) == 2 and "safe torque held" in latched[0] and "observer" in latched[1]
    tank = decode_fault(2049, TICK_FAULT_BITS)
    assert len(tank) == 2 and "tank cannot pay" in tank[1]
    # a bit the table lacks is said, not dropped: the tick's 2048 against the law's table, 4096
    assert decode_fault(2048 | 1) == [FAULT_BITS[1], "bit 2048: not a bit of this table (the "
                                      "device tick's are control.faults.TICK_FAULT_BITS)"]
    assert decode_fault(4096, TICK_FAULT_BITS)[0].startswith("bit 4096: not a bit")
    for bad in (1.5, -1, math.nan, math.inf, [1, 2], "x"):
        with pytest.raises(ValueError, match="fault must be one whole number"):
            decode_fault(bad)


# x_d from 0.7 to 0.2
_THROUGH_SINGULARITY = dict(ref=hic_sym.Reference(c=(0.45, 0.0), a=(0.25, 0.0), w=math.pi / 2),
                            q0=(0.2, -0.5, -0.3), w_0=0.02)


def _near_singular_steps_are_the_laws_own(r) -> np.ndarray:
    """At every near-singular step (bit 16) of a run, the law's result was valid (no bit 1) and its
    torque within tau_max (no bit 2): the torque there is the law's, not the safety layer's."""
    singular = (r.fault & FAULT_NEAR_SINGULARITY) > 0
    assert singular.any()  # the path does pass the singularity
    assert not np.any(r.fault & FAULT_INVALID_INPUT)
    assert not np.any(r.fault[singular] & FAULT_TORQUE_SATURATED), (
        f"saturated at {np.mean(r.fault[singular] & FAULT_TORQUE_SATURATED > 0) * 100:.0f} % "
        "of the near-singular steps")
    return singular


@pytest.mark.parametrize("lambda_max", [0.0, 5.0])
def test_path_through_the_singularity(lambda_max):
    """The reference leaves the workspace (reach 0.6 m) along the x axis, so the arm must stretch
    out. With W_v = 1 the DLS alone keeps the law bounded there: no fault but the flag, and the
    torque is never scaled down at the near-singular steps (it saturates only in the first 7 ms, on
    the jump from q0 to the path)."""
    r = hic_sym.simulate("ic", W_v=(1.0,) * 3, lambda_max=lambda_max, **_THROUGH_SINGULARITY)
    singular = _near_singular_steps_are_the_laws_own(r)
    print(f"lambda_max={lambda_max}: near-singular for {singular.mean() * 100:.1f} % of the run, "
          f"max |dq| {np.abs(r.dq).max():.2f} rad/s, max |tau| there "
          f"{np.abs(r.tau[singular]).max():.2f} N m")
    assert np.abs(r.dq).max() < 20.0


def test_path_through_the_singularity_check_fails_without_damping():
    """The broken variant: with W_v = 1e-3 the same run saturates at most near-singular steps
    (the undamped DLS asks for unbounded joint accelerations), and the check above says so."""
    r = hic_sym.simulate("ic", W_v=(1e-3,) * 3, **_THROUGH_SINGULARITY)
    with pytest.raises(AssertionError, match="saturated at"):
        _near_singular_steps_are_the_laws_own(r)


def test_adaptive_damping_slows_the_arm_at_the_singularity():
    common = dict(W_v=(1e-3,) * 3, **_THROUGH_SINGULARITY)
    plain = hic_sym.simulate("ic", **common)
    damped = hic_sym.simulate("ic", lambda_max=5.0, **common)
    print(
        f"max |dq|: {np.abs(plain.dq).max():.2f} rad/s undamped DLS, "
        f"{np.abs(damped.dq).max():.2f} adaptive")
    assert np.abs(damped.dq).max() < np.abs(plain.dq).max()


def test_step_size_warning():
    with pytest.warns(hic_sym.StepSizeWarning, match="K_e = 1e\\+06"):
        hic_sym.simulate("hic", K_e=1e6, T=0.2)
    # the paper's 1e4 N/m at 1 ms: no warning (warnings are errors here)
    hic_sym.simulate("hic", T=0.2)


def test_divergence_unstable_step_names_step_and_time():
    """With an exact inner loop (W_v -> 0) and no torque limit, IC is the impedance alone, with
    poles of modulus sqrt(K_d / M_d) = 24.5 rad/s: h = 0.1 s puts h |lambda| = 2.4 outside RK4's
    region on their angle, so the run blows up. (A stiff unilateral wall does not do this: the hand
    bounces off.)"""
    with pytest.raises(hic_sym.SimulationError,
                       match=r"diverged: .* at step \d+ \(t = [0-9.]+ s\)"):
        hic_sym.simulate("ic", W_v=(1e-6,) * 3, h=0.1, T=20.0, tau_max=(1e6,) * 3,
                         backend="interpreted")


def test_divergence_non_finite_state():
    with pytest.raises(hic_sym.SimulationError, match=r"non-finite at step \d+"):
        hic_sym.simulate("ic", W_v=(1e-6,) * 3, h=0.1, T=200.0, tau_max=(1e9,) * 3, E_max=1e308,
                         backend="interpreted")


def test_divergence_energy():
    with pytest.raises(hic_sym.SimulationError,
                       match="energy grew by more than E_max = 0.001 J at step"):
        hic_sym.simulate("ic", E_max=1e-3)


def test_divergence_penetration():
    with pytest.raises(hic_sym.SimulationError,
                       match="deeper than p_max = 0.001 m into the wall at step"):
        hic_sym.simulate("hic", p_max=1e-3)


@pytest.mark.parametrize("field, value", [("tau_max", (40.0, 0.0, 40.0)), ("F_max", -1.0),
                                          ("w_0", 0.0),
                                          ("D_safe", -1.0), ("lambda_max", math.nan),
                                          ("E_max", 0.0),
                                          ("p_max", -1.0)])
def test_safety_parameters_validated(field, value):
    with pytest.raises(ValueError, match=field):
        hic_sym.simulate("ic", **{field: value})


def test_c_program_with_nan_inputs(tmp_path):
    cc = shutil.which(os.environ.get("CC", "cc"))
    assert cc is not None, "no C compiler"
    exe = tmp_path / "nan_inputs"
    gen = REPO / "generated"
    cmd = [cc, "-std=c99", "-Wall", "-Wextra", "-Werror", f"-I{gen}",
           str(REPO / "tests" / "c" / "nan_inputs.c"),
           str(gen / "hic_controller.c"), "-o", str(exe), "-lm"]
    build = subprocess.run(cmd, capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    run = subprocess.run([str(exe)], capture_output=True, text=True)
    print(run.stdout)
    assert run.returncode == 0, run.stdout + run.stderr
    assert run.stdout.strip().endswith("OK")


def _build_into(path: str) -> None:
    os.environ["HIC_SYM_GENERATED"] = path
    codegen.build(force=True)


def test_concurrent_builds_do_not_corrupt(tmp_path):
    dst = tmp_path / "generated"
    shutil.copytree(REPO / "generated", dst, ignore=shutil.ignore_patterns("cache", "lib"))
    ctx = multiprocessing.get_context("spawn")
    procs = [ctx.Process(target=_build_into, args=(str(dst),)) for _ in range(2)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(120)
        assert p.exitcode == 0
    manifest = json.loads((dst / "manifest.json").read_text())
    for unit in codegen.UNITS:
        assert (REPO / "generated" / f"{unit}.c").read_bytes() == (dst / f"{unit}.c").read_bytes()
        assert manifest["units"][unit]["sha256"] == codegen.sha256_hex(
            (dst / f"{unit}.c").read_bytes())
    assert not list(dst.glob(".*.tmp")) and not list((dst / "lib").glob(".*.tmp"))
    os.environ["HIC_SYM_GENERATED"] = str(dst)
    try:
        f = codegen.load("hic_controller")
        assert np.isfinite(float(f(q=[1, -1, -1], dq=[0, 0, 0], x_d=[0.4, 0.13])["tau"][0]))
    finally:
        del os.environ["HIC_SYM_GENERATED"]


def test_joint_limit_barrier_trades_the_path_for_the_limits():
    """The IC path is unreachable within the limits by up to 102.6 mm (notebook 03). With the
    barrier the joints stay near their limits and the hand leaves the path; without it the hand
    tracks and q1 passes its limit by more than 30 deg.

    The bound: a run whose joints never pass their limits by more than d degrees keeps the hand in
    the workspace of the limits widened by d, so at every t its error is at least the distance of
    x_d(t) from that workspace. That is checked pointwise, with d the run's own worst excursion."""
    from hic_sym.studies.analysis import (
        path_distance_to_workspace,
        tracking_stats,
        widened,
        worst_excursion,
    )

    free = hic_sym.simulate("ic", W_v=(0.1,) * 3)
    held = hic_sym.simulate("ic", W_v=(0.1,) * 3, K_jl=2500.0, B_jl=100.0)
    worst = {name: worst_excursion(r) for name, r in (("free", free), ("held", held))}
    err = {name: tracking_stats(r)["e_max"] for name, r in (("free", free), ("held", held))}
    print(f"worst excursion {worst} deg; max tracking error {err} m")
    # a 50 rad/s barrier: overshoot of a few degrees
    assert worst["free"] > 30 and worst["held"] < 5
    assert err["free"] < 1e-3
    k = np.arange(0, len(held.t), 50)
    bound, _ = path_distance_to_workspace(widened(PAPER, worst["held"]), held.x_d[k])
    e = np.linalg.norm(held.tracking_error()[k], axis=1)
    print(
        f"bound from the widened workspace: max {bound.max() * 1e3:.1f} mm "
        f"(within the limits: 102.6 mm)")
    assert bound.max() > 0.05  # 4.5 deg of slack still leaves the path far outside
    # IPOPT's tolerance on the projection, 1e-12 on the squared distance
    assert np.all(e >= bound - 1e-6)
    assert np.abs(held.tau).max() < 40.0  # within tau_max: the barrier is not the saturation


def _advice(message: str) -> tuple[float, float]:
    """(the bound, the step suggested) from a StepSizeWarning's words."""
    import re

    bound = float(re.search(r"Use h <= ([0-9.e-]+) s", message).group(1))
    step = float(re.search(r"e\.g\. h = ([0-9.e-]+) s", message).group(1))
    return bound, step


def test_step_size_advice_followed_silences_the_warning():
    """The warning's bound is its criterion: M_d = 0.02 kg on the 1e4 N/m wall at h = 1 ms (h
    w = 0.707 > 0.628); at the h the message advises, and at the whole-step h it suggests, h
    w <= 0.628 and no warning (the old advice, 0.00089 s rounded to the nearest, was still above the
    criterion: 0.629)."""
    import warnings

    from hic_sym.sim import step_size

    M_d = (0.02, 0.02)
    with pytest.warns(hic_sym.StepSizeWarning) as seen:
        hic_sym.simulate("hic", M_d=M_d, T=0.1)
    bound, step = _advice(str(seen[0].message))
    paper, wall = hic_sym.ArmParams.paper(), hic_sym.scenario("hic").wall
    q0 = hic_sym.scenario("hic").q0
    assert step_size.contact_step_ratio(bound, wall, paper, q0, 0.02) <= step_size.STEP_LIMIT
    assert step_size.step_finding(bound, wall, paper, q0, 0.02) is None
    # w = sqrt(K_e / M_d) = 707.1 rad/s: the exact bound 2 pi / 10 / w = 0.000889 s, to two figures
    # rounded down
    assert bound == 0.00088 and step == 0.0005
    with warnings.catch_warnings():
        warnings.simplefilter("error", hic_sym.StepSizeWarning)
        hic_sym.simulate("hic", M_d=M_d, h=step, T=0.1)  # the suggested step: silent
        step_size.warn_step_size(bound, wall, paper, q0, 0.02)  # the bound itself: silent



def test_step_size_advice_is_a_step_that_divides_the_horizon_as_printed():
    """M_d = 0.05 kg on a 1e5 N/m wall: the bound, 0.00044 s, needs h / 3, which prints as
    0.000333333 s and does not divide T = 0.6 s when typed back; the advice is h / 4 = 0.00025 s,
    exact in decimal, and followed as printed it runs, silent."""
    import warnings

    with pytest.warns(hic_sym.StepSizeWarning) as seen:
        hic_sym.simulate("hic", M_d=(0.05, 0.05), K_e=1e5, T=0.6, on_divergence="keep")
    bound, step = _advice(str(seen[0].message))
    assert 0.001 / 3 < bound < 0.0005 and step == 0.00025, (bound, step)
    with warnings.catch_warnings():
        warnings.simplefilter("error", hic_sym.StepSizeWarning)
        hic_sym.simulate("hic", M_d=(0.05, 0.05), K_e=1e5, T=0.6, h=step, on_divergence="keep")

def test_step_size_warning_once_for_many_runs_its_bound_holds_them_all():
    """Within one_warning (a command, a tuning, a PIL run), the runs' findings give one warning:
    the stiffest's, saying how many; its advice silences every one of the runs (walls 1e4 and 1e5
    N/m)."""
    from hic_sym.sim import step_size

    with pytest.warns(hic_sym.StepSizeWarning) as seen:
        with step_size.one_warning():
            for K_e in (1e4, 1e5, 1e5):
                hic_sym.simulate("hic", M_d=(0.02, 0.02), K_e=K_e, T=0.1)
    assert (len(seen) == 1 and "K_e = 100000 N/m" in str(seen[0].message)
            and "stiffest of 2" in str(seen[0].message))
    bound, step = _advice(str(seen[0].message))
    paper, q0 = hic_sym.ArmParams.paper(), hic_sym.scenario("hic").q0
    for K_e in (1e4, 1e5):
        wall = hic_sym.WallParams(y_wall=0.1299, K_e=K_e)
        for h in (bound, step):
            assert step_size.step_finding(h, wall, paper, q0, 0.02) is None, (K_e, h)
    with step_size.held() as found:  # held: collected, no warning
        hic_sym.simulate("hic", M_d=(0.02, 0.02), T=0.1)
    assert len(found) == 1 and found[0].M_d == 0.02


def test_cli_tune_says_the_step_size_warning_once(tmp_path):
    """One `hic-sym tune` (robust over 4 plants: the nominal run, each plant's, before and after)
    prints one StepSizeWarning on its stderr (it printed one a run)."""
    import sys

    proc = subprocess.run([sys.executable, "-m", "hic_sym", "tune", "--gain", "M_d=0.02", "--free",
                           "W_v", "--max-iter",
                           "1", "--nominal", "--robust", "4", "--out", str(tmp_path / "t")],
                          capture_output=True, text=True, cwd=tmp_path)
    assert proc.stderr.count("StepSizeWarning") == 1, proc.stderr
    assert "Use h <= 0.00088 s" in proc.stderr
