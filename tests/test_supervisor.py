"""Issue 38's findings against the tick, both builds (double and float32, the generated C through
``CFunction``) and the controller: each test fails on the code before its fix.

- SR-2: an invalid entry of the per-joint limit tau_max is replaced by the most restrictive value
  (the smallest valid entry or the build's default, whichever is smaller), never the build's default
  for every joint (tau_max = (0.5, NaN, 0.5) with dq1 = 10 gave tau1 = -10 N m, 20 times its limit).
- SR-8: bit 64 only where the rate limit changed the
  torque (dtau_max = 1e-30 set it with no change).
- SR-6: a counter toggling between two values (a stuck double buffer: 7, 8, 7, 8) is stale.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_safety_spec import BUILDS, DEFAULTS, STATE, call, running_state

import hic_sym
from hic_sym.control.gain_spec import GAIN_RANGES
from hic_sym.control.supervisor import REACH_MARGIN

TAU_MAX = GAIN_RANGES["tau_max"]
DEFAULT_LIMIT = 40.0  # the paper arm's build default per joint (ControllerGains.paper)
# the scaling keeps the torque at tau_max (1 - 2^-20) (SR-2); float32 rounds the limit itself by
# 6e-8 relative: 1e-6 relative covers both
SLACK = 1e-6
INVALID = [math.nan, math.inf, -math.inf, 0.0, -1.0, float(np.nextafter(TAU_MAX.hi, math.inf)) * 2]


def _limits_hold(tau, tau_max) -> bool:
    """Each joint within what the caller configured: a valid entry its own limit, an invalid one the
    smallest valid entry (or the default, if smaller)."""
    valid = [TAU_MAX.lo <= v <= TAU_MAX.hi for v in tau_max]
    smallest = min([v for v, k in zip(tau_max, valid) if k] + [DEFAULT_LIMIT])
    bound = [v if k else smallest for v, k in zip(tau_max, valid)]
    return all(abs(t) <= b * (1 + SLACK) for t, b in zip(tau, bound))


@pytest.mark.parametrize("build", list(BUILDS))
@pytest.mark.parametrize("joint", [0, 1, 2])
@pytest.mark.parametrize("bad", INVALID)
def test_sr2_an_invalid_limit_entry_takes_the_most_restrictive_value(build, joint, bad):
    tau_max = [0.5, 0.5, 0.5]
    tau_max[joint] = bad
    dq = [10.0, -10.0, 10.0]  # the safe torque -D_safe dq = 30 N m a joint, 60 times the limits
    out = call(build, tau_max=tau_max, dq=dq)
    assert out["latched"][0] == 1  # an invalid gain latches (SR-3)
    assert np.all(np.abs(out["tau"]) <= 0.5 * (1 + SLACK)), out["tau"]
    assert np.abs(out["tau"]).max() >= 0.5 * (1 - 1e-5)  # scaled to the limit, not to zero


@pytest.mark.parametrize("build", list(BUILDS))
def test_sr2_seeded_limits_over_every_joint_and_kind_of_invalid_entry(build):
    """Random valid limits (log-uniform 1e-3..1e3 N m), one or two entries invalid, any joint rates:
    every joint holds its configured limit, the invalid ones the smallest valid limit."""
    rng = np.random.default_rng(38)
    for _ in range(300):
        tau_max = list(np.exp(rng.uniform(np.log(1e-3), np.log(1e3), 3)))
        for j in rng.choice(3, size=rng.integers(1, 3), replace=False):
            tau_max[j] = float(rng.choice(INVALID))
        dq = list(rng.uniform(-50, 50, 3))
        out = call(build, tau_max=tau_max, dq=dq)
        assert _limits_hold(out["tau"], tau_max), (tau_max, dq, out["tau"])


def test_sr2_the_controller_takes_the_most_restrictive_value_too():
    ctrl = hic_sym.controller("compiled")
    out = ctrl.call({**STATE, "tau_max": [0.5, math.nan, 0.5], "dq": [10.0, -10.0, 10.0]})
    tau = np.asarray(out["tau"], dtype=float).ravel()
    assert int(np.asarray(out["fault"]).ravel()[0]) & 1 and np.all(
        np.abs(tau) <= 0.5 * (1 + SLACK)), tau


@pytest.mark.parametrize("build", list(BUILDS))
def test_sr8_bit_64_only_when_the_rate_limit_changed_the_torque(build):
    """Settled (the law's torque equal to the last), the smallest dtau_max sets no bit 64: the limit
    changed nothing; a real step in the demand with the same dtau_max sets it."""
    tiny = 1.4e-45 if build == "float32" else 1e-30
    xs = running_state(build, 400)
    first = call(build, xs, F_seq=401.0)
    settled = call(build, first["xs_next"], F_seq=402.0, dtau_max=tiny)
    np.testing.assert_array_equal(settled["tau"], first["tau"])  # nothing to limit
    assert int(settled["fault"][0]) & 64 == 0, int(settled["fault"][0])
    # a 2-cm step in x_d
    step = call(build, first["xs_next"], F_seq=402.0, dtau_max=tiny, x_d=[0.40, 0.13])
    # held: limited
    assert int(step["fault"][0]) & 64 == 64 and np.array_equal(step["tau"], first["tau"])


def test_defaults_are_the_builds():
    assert list(DEFAULTS["tau_max"]) == [DEFAULT_LIMIT] * 3  # the constant above is the build's


@pytest.mark.parametrize("build", list(BUILDS))
@pytest.mark.parametrize("pattern", [(21.0, 22.0), (65535.0, 0.0), (20.0, 19.0, 18.0)])
def test_sr6_a_toggling_or_backward_counter_is_stale(build, pattern):
    """After a live start, a counter that toggles (a stuck double buffer) or runs back never steps
    forward: stale after k_stale = 10 ticks (bit 32, latched), as a frozen one."""
    xs = running_state(build, 20)  # counter 1..20, live
    faults = []
    for k in range(30):
        out = call(build, xs, F_seq=pattern[k % len(pattern)] if k else 21.0)
        xs = out["xs_next"]
        faults.append(int(out["fault"][0]))
    first = next(k for k, f in enumerate(faults) if f & 32)
    # k_stale = 10 ticks after the last advance (21 or 22)
    assert faults[first] & 1 and first <= 12, faults


@pytest.mark.parametrize("build", list(BUILDS))
@pytest.mark.parametrize("stride", [1, 3, 32767])
def test_sr6_a_live_counter_that_skips_forward_is_never_stale(build, stride):
    """A sensor faster than the tick skips values: any forward step (up to 2^15 - 1) is an advance,
    across the wrap."""
    xs = running_state(build, 3)
    seq = 3
    for _ in range(200):
        seq = (seq + stride) % 65536
        out = call(build, xs, F_seq=float(seq))
        xs = out["xs_next"]
        assert int(out["fault"][0]) & 33 == 0, (seq, int(out["fault"][0]))


@pytest.mark.parametrize("build", list(BUILDS))
def test_bit_4_judges_the_raw_reading_on_the_step_tick(build):
    """The fault table's bit 4 is |F_e| > F_max: a 10 -> 100 N step against F_max = 80 sets it
    (and backs the desired force off) on the tick of the step, not after the filter's lag (the
    4th tick)."""
    xs = running_state(build, 300, F_e=[0.0, -10.0])
    out = call(build, xs, F_seq=301.0, F_e=[0.0, -100.0])
    assert int(out["fault"][0]) & 4 == 4, int(out["fault"][0])
    assert abs(out["F_f"][1]) < 80.0  # the filter alone would not have seen it yet
    calm = call(build, xs, F_seq=301.0, F_e=[0.0, -79.0])
    assert int(calm["fault"][0]) & 4 == 0


@pytest.mark.parametrize("float32", [False, True])
def test_the_fmus_counter_is_taken_modulo_2_16_before_the_builds_rounding(float32, tmp_path):
    """A live counter past 2^24 through fmi2SetReal: the float32 FMU rounded it to float first, so
    2^24 + 1 read as 2^24 and, with k_stale = 1, as frozen; taken modulo 2^16 in double first, it
    never is."""
    from test_fmu import _POSE, Slave

    from hic_sym.codegen.fmu import export_fmu

    fmu = Slave(export_fmu(tmp_path / "t.fmu", float32=float32)["path"])
    fmu.set(k_stale=1.0)
    for k in range(2 ** 24 - 3, 2 ** 24 + 12):
        out = fmu.step(**_POSE, F_seq=float(k), reset=0.0)
        assert out["fault"] & 33 == 0, (k, out["fault"])  # neither stale (32) nor latched (1)
    fmu.close()


def test_the_governed_path_keeps_out_of_the_hole_around_the_base():
    """SR-12 on an arm whose first link is longer than the others together (0.5, 0.2, 0.1 m: it
    cannot reach within 0.2 m of its base; the governor's rim 0.216 m): x_d jumps to the point
    opposite the hand; the governed point moves towards it at most v_ref_max dt a tick and stops on
    the rim, never entering the hole (the governor does not plan round it: a path through the hole
    ends at its rim). The tick as a CasADi Function: the graph the C is generated from."""
    from hic_sym.arm.model import ArmModel
    from hic_sym.control import tick

    arm = hic_sym.ArmParams.uniform_rods((0.5, 0.2, 0.1), (1.0, 1.0, 1.0))
    fn = tick.build_tick(arm)
    q = [0.3, 0.5, 0.5]
    x_hand = np.array(ArmModel(arm).fk(q), dtype=float).ravel()
    target = -x_hand * (0.3 / np.linalg.norm(x_hand))  # opposite, outside the hole
    args = {k: fn.default_in(i) for i, k in enumerate(tick.TICK_INPUTS)}
    i_g = tick.state_index(3, "x_g")
    xs, points = np.zeros(tick.state_size(3)), []
    for k in range(4000):
        args.update(q=q, dq=[0.0] * 3, x_d=x_hand if k < 5 else target, F_seq=float(k + 1), xs=xs)
        out = fn.call(args)
        xs = np.array(out["xs_next"], dtype=float).ravel()
        points.append(xs[i_g:i_g + 2].copy())
    points = np.array(points)
    rim = 2 * 0.5 - 0.8 + REACH_MARGIN * 0.8
    # (1e-9 relative: the double graph's rounding of a projection, a few ulp)
    assert np.min(np.linalg.norm(points, axis=1)) >= rim * (1 - 1e-9), np.min(
        np.linalg.norm(points, axis=1))
    steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
    assert steps.max() <= tick.TICK_DEFAULTS["v_ref_max"] * 1e-3 * (1 + 1e-9)
    # it went straight towards the target, then stopped on the rim, on the line to the base
    np.testing.assert_allclose(np.linalg.norm(points[-1]), rim, rtol=1e-9)
    p, h = points[-1], x_hand
    assert p[0] * h[1] - p[1] * h[0] == pytest.approx(0.0, abs=1e-9) and p @ h > 0


def test_the_inertia_floor_bounds_every_eigenvalue_of_the_mass_matrix():
    """SR-3's damping cap rests on ``inertia_floor``: below M's smallest eigenvalue everywhere (the
    paper's arm's M, Pinocchio's crba, on a 181 x 181 grid of q2, q3 over a whole turn: M does not
    depend on q1) and within 10 % of it (FLOOR_MARGIN's 5 % and the samples' miss)."""
    from reference_pinocchio import PinArm

    from hic_sym.control.supervisor import inertia_floor

    P = hic_sym.ArmParams.paper()
    ref = PinArm(P)
    grid = np.linspace(-math.pi, math.pi, 181)
    smallest = min(float(np.linalg.eigvalsh(ref.M(np.array([0.0, a, b]))).min())
                   for a in grid for b in grid)
    floor = inertia_floor(P)
    assert 0.9 * smallest <= floor <= smallest, (floor, smallest)


def test_the_inertia_ceiling_is_each_joints_largest_inertia_and_bounds_the_brakes_modes():
    """SR-19's brake and its cap rest on ``inertia_ceiling``: each joint's M_ii,max within 0.1 %
    of the largest M_ii on a 121 x 121 grid of q2, q3 over a whole turn (Pinocchio's crba: M does
    not depend on q1; the samples miss the maximum by little, M_ii being smooth and flat there),
    and rho at least the grid's largest eigenvalue of M^-1 diag(M_ii,max) (FLOOR_MARGIN's 5 %
    covering the samples' miss) and within 10 % of it."""
    from reference_pinocchio import PinArm

    from hic_sym.control.supervisor import inertia_ceiling

    P = hic_sym.ArmParams.paper()
    ref = PinArm(P)
    grid = np.linspace(-math.pi, math.pi, 121)
    Ms = [ref.M(np.array([0.0, a, b])) for a in grid for b in grid]
    top = np.max([np.diag(M) for M in Ms], axis=0)
    ceiling, rho = inertia_ceiling(P)
    np.testing.assert_allclose(ceiling, top, rtol=1e-3)
    worst = max(float(np.linalg.eigvals(np.linalg.solve(M, np.diag(ceiling))).real.max())
                for M in Ms)
    assert worst <= rho <= 1.1 * worst, (rho, worst)


@pytest.mark.parametrize("build", list(BUILDS))
def test_sr3_the_latched_safe_torque_cannot_chatter(build):
    """The issue's finding: D_safe = 400 (valid) and dq alternating +-0.1 rad/s, one encoder count a
    tick, gave 80 N m steps every latched tick. The safe damping is capped at the inertia floor over
    dt (SR-3): 3.49 N m s/rad at 1 kHz, so the steps are at most 2 x 0.1 x 3.49 = 0.7 N m, and a
    D_safe below the cap (1; the default is 3) is untouched."""
    from hic_sym.control.supervisor import inertia_floor

    cap = inertia_floor(hic_sym.ArmParams.paper()) / 1e-3
    xs = running_state(build, 5)
    xs[tick_index("latch")] = 1.0  # latched: the safe torque
    taus = []
    for k in range(6):
        dq = [0.1 * (-1) ** k, 0.0, 0.0]
        out = call(build, xs, F_seq=float(6 + k), dq=dq, D_safe=400.0)
        assert out["latched"][0] == 1
        taus.append(out["tau"][0])
        xs = out["xs_next"]
        # -D dq with D the cap (float32: 6e-8 relative on each factor)
        assert abs(out["tau"][0] + cap * dq[0]) <= 1e-5 * cap * 0.1, (out["tau"][0], cap)
    assert np.max(np.abs(np.diff(taus))) <= 2 * 0.1 * cap * (1 + 1e-5)
    low = call(build, xs, F_seq=12.0, dq=[0.1, 0.0, 0.0], D_safe=1.0)
    assert abs(low["tau"][0] + 0.1) <= 1e-6, low["tau"]  # below the cap: -D_safe dq


def tick_index(name: str) -> int:
    from hic_sym.control.tick import state_index

    return state_index(3, name)


def test_the_spec_models_fallbacks_are_the_builds_defaults():
    """The specification's model (tests/spec_model.py) writes the build's defaults out, SR-2's and
    SR-3's fallbacks: they are the gain table's (D_safe 3 N m s/rad since issue 38)."""
    import spec_model

    g = hic_sym.ControllerGains.for_arm(hic_sym.ArmParams.paper())
    assert spec_model.DEFAULT_D_SAFE == g.D_safe == 3.0
    assert np.array_equal(spec_model.DEFAULT_TAU_MAX, np.asarray(g.tau_max, dtype=float))


def _sr19_inputs(q, dq, B_jl: float, dt: float) -> dict:
    """The spec model's inputs for SR-19 (its brake and SR-3's damping): the defaults, STATE,
    then these."""
    return {**{k: v.copy() for k, v in DEFAULTS.items()}, **{k: np.asarray(v, dtype=float)
                                                            for k, v in STATE.items()},
            "q": np.asarray(q, dtype=float), "dq": np.asarray(dq, dtype=float),
            "B_jl": np.array([B_jl]), "dt": np.array([dt])}


def _latched_at(build, q, dt):
    """A latched state whose joint sensor has read q at rest (SR-13: a next reading at q with a
    small rate is plausible)."""
    xs = running_state(build, 5, q=list(q), dt=dt)
    xs[tick_index("latch")] = 1.0
    return xs


@settings(max_examples=200, deadline=None, derandomize=True)
@given(build=st.sampled_from(list(BUILDS)), joint=st.sampled_from([0, 2]),
       upper=st.booleans(), excess=st.floats(1e-3, 0.5), rate=st.floats(-2.0, 2.0),
       B_exp=st.floats(-1.0, 4.0), D_exp=st.floats(-3.0, 1.0), dt=st.floats(2e-4, 4.9e-3))
def test_sr19_the_latched_safe_torque_brakes_a_joint_past_its_limit(build, joint, upper, excess,
                                                                    rate, B_exp, D_exp, dt):
    """SR-19 (issue 38: x_d at (0, 2) m, the barrier on, SR-11 latched and the arm, damped by
    D_safe alone, coasted 0.129 rad past joint 1's limit): latched, a joint past its limit by
    ``excess`` moving at ``rate``, the safe torque adds the barrier's damping -M_ii,max B dq on that
    joint, B = min(B_jl, (cap - D) / (rho floor)): the headroom SR-3's damping D leaves under its
    cap (B_jl log-uniform over 0.1 .. 1e4 1/s, D_safe over 1e-3 .. 10 N m s/rad, and the tick,
    so that both bind), scaled into tau_max (spec_model.safe_torque): it opposes the joint's rate,
    never pushes it, and with D stays within SR-3's cap on every mode of the arm."""
    import spec_model

    P = hic_sym.ArmParams.paper()
    q = np.array(STATE["q"], dtype=float)
    q[joint] = (P.q_max[joint] + excess) if upper else (P.q_min[joint] - excess)
    dq = np.zeros(3)
    dq[joint] = float(np.float32(rate)) if build == "float32" else rate  # (as the build reads it)
    B, D_safe = 10.0 ** B_exp, 10.0 ** D_exp
    inputs = {**_sr19_inputs(q, dq, B, dt), "D_safe": np.array([D_safe])}
    out = call(build, _latched_at(build, q, dt), F_seq=6.0, q=q, dq=dq, B_jl=B, dt=dt,
               D_safe=D_safe)
    assert out["latched"][0] == 1 and not int(out["fault"][0]) & 512  # plausible
    want = spec_model.safe_torque(dq, inputs)
    # double: a few roundings; float32: 6e-8 relative a factor, a dozen factors (and the
    # headroom cap - D, a difference of two O(1) numbers: 1e-6 N m s/rad times the rate)
    f32 = build == "float32"
    np.testing.assert_allclose(out["tau"], want, rtol=1e-5 if f32 else 1e-12,
                               atol=1e-6 * abs(rate) + 1e-30 if f32 else 1e-12)
    assert out["tau"][joint] * rate <= 0.0  # a damper: never along the rate
    D, cap = spec_model.safe_damping(inputs)
    # on every mode within SR-3's cap: D + rho M_ii,max B <= cap (in the floor's units)
    B_eff = min(B, (cap - D) / (spec_model.RHO * spec_model.INERTIA_FLOOR))
    assert D + spec_model.RHO * spec_model.INERTIA_FLOOR * B_eff <= cap * (1 + 1e-12)
    brake = spec_model.INERTIA_CEILING[joint] * B_eff * abs(rate)
    if brake > 1e-3 and abs(want[joint]) < 40.0 * (1 - 1e-6):  # (not scaled)
        assert abs(out["tau"][joint]) - D * abs(rate) >= 0.5 * brake, (out["tau"], B, dt)


@pytest.mark.parametrize("build", list(BUILDS))
@pytest.mark.parametrize("case", ["q NaN", "q 100 rad", "dq NaN", "B_jl 0", "B_jl invalid",
                                  "D_safe at the cap", "implausible"])
def test_sr19_no_brake_where_its_inputs_do_not_allow_one(build, case):
    """SR-19's brake only from a valid joint sensor (an invalid q or dq's other entries are no
    guide: q NaN or past SR-3's 64 rad, dq NaN, on another joint), a valid B_jl (-5: invalid, the
    build's 0), and within the headroom SR-3's damping leaves under its cap (none with D_safe at
    the cap, 3.49 N m s/rad at 1 kHz): latched with joint 1 0.2 rad past its limit moving out at 1
    rad/s, its torque is SR-3's damping alone, -D dq; the same tick with B_jl = 50 at the default
    D_safe brakes harder, with the headroom's B (16 1/s: -3 - 0.738 x 16)."""
    import spec_model

    P = hic_sym.ArmParams.paper()
    q, dq = [P.q_max[0] + 0.2, -1.0, -1.0], [1.0, 0.0, 0.0]
    B = {"B_jl 0": 0.0, "B_jl invalid": -5.0}.get(case, 50.0)
    D_safe = 1e3 if case == "D_safe at the cap" else 3.0
    bad_q, bad_dq = list(q), list(dq)
    if case == "q NaN":
        bad_q[2] = math.nan
    elif case == "q 100 rad":
        bad_q[2] = 100.0
    elif case == "dq NaN":
        bad_dq[2] = math.nan
    elif case == "implausible":  # q jumps 0.3 rad on joint 3 with no rate: SR-13, bit 512
        bad_q[2] += 0.3
    xs = _latched_at(build, q, 1e-3)
    out = call(build, xs, F_seq=6.0, q=bad_q, dq=bad_dq, B_jl=B, D_safe=D_safe)
    assert out["latched"][0] == 1
    D = min(D_safe, spec_model.INERTIA_FLOOR / 1e-3)
    if case == "implausible":  # SR-13: no rate damped, and no brake (a review measured 12.6 m/s
        # of the hand with the brake on a frozen sensor's rate)
        assert int(out["fault"][0]) & 512 and np.all(out["tau"] == 0.0), (out["fault"], out["tau"])
        return
    assert out["tau"][0] == pytest.approx(-D, rel=1e-6), out["tau"]  # float32: 6e-8 a factor
    ok = call(build, xs, F_seq=6.0, q=q, dq=dq, B_jl=50.0)
    assert ok["tau"][0] < -10.0, ok["tau"]
