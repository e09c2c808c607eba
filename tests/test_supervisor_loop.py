"""Issue 38's hazards closed on the package's plant (the paper's arm, free space), tick by tick
through ``hic_sym.Device``, both builds (the double library and the float32 one): the hand's speed
limit (SR-11), the reference governor (SR-12), the joint sensor's plausibility (SR-13) and the
momentum observer (SR-17), each against a hazard that the tick before them let through.

The hand's true speed is J(q) dq of the plant's state (not what the sensor says); v_max and the
joint limits are the ones the tick was given.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_safety_spec import BUILDS

import hic_sym
from hic_sym.arm.model import ArmModel
from hic_sym.codegen import build as codegen
from hic_sym.codegen.runtime import CFunction
from hic_sym.control import tick
from hic_sym.sim.device import Device
from hic_sym.sim.library import c_function
from hic_sym.sim.runs import prepare

P = hic_sym.ArmParams.paper()
MODEL = ArmModel(P)
V_MAX = tick.TICK_DEFAULTS["v_max"]
LIMIT_SLACK = 0.05  # rad: the bar for a joint past its limit
FREE = [0.0, 0.0, 0.0]  # a wall of no stiffness and no damping: free space
TICK_FNS = {"double": lambda: None,
            "float32": lambda: CFunction(codegen.library_f32(), "hic_tick", real=np.float32)}


def closed_loop(build: str, T: float, x_d_at, F_offset_at=None, noise: float = 0.0,
                frozen_at: float | None = None, tau_ext_at=None,
                **gains):
    """The device loop on the paper's arm in free space for T s from the paper's start at rest:
    ``x_d_at(t, x0)`` the reference (x0 the hand's start; x_d, or (x_d, dx_d, ddx_d) with its
    feed-forward, else none), ``F_offset_at(t)`` a bias added to the force reading (N), ``noise``
    the force reading's white noise sigma (N, seeded), ``frozen_at`` the time from which the joint
    sensor returns the q and dq it read then (valid, constant), ``tau_ext_at(t)`` a joint torque on
    the plant the force sensor does not see (N m: a collision on a link). Returns the time, the
    plant's states, the true hand speeds, the hand's positions and the fault words."""
    h = tick.TICK_DEFAULTS["dt"]
    s = np.array(prepare("ic", True, {}).args["s0"], dtype=float).ravel()
    n = P.n
    s[n:] = 0.0
    dev = Device(tick_fn=TICK_FNS[build]())
    dev.set(**gains)
    sense, plant = c_function("hic_plant_sense"), c_function("hic_plant_step")
    sense.set(wall=FREE)
    plant.set(wall=FREE, h=h)
    rng = np.random.default_rng(38)
    x0 = np.array(sense(s=s)["x"], dtype=float).ravel()  # a copy: the call reuses its buffer
    N = int(round(T / h))
    S, X, fault, speed = np.zeros((N, 2 * n)), np.zeros((N, 2)), np.zeros(N, dtype=int), np.zeros(N)
    for k in range(N):
        t = k * h
        x = np.array(sense(s=s)["x"], dtype=float).ravel()
        F = rng.normal(0.0, noise, 2) if noise else np.zeros(2)
        if F_offset_at is not None:
            F = F + F_offset_at(t)
        if frozen_at is None or t < frozen_at:
            read = s.copy()
        ref = x_d_at(t, x0)
        x_d, dx_d, ddx_d = ref if isinstance(ref, tuple) else (ref, np.zeros(2), np.zeros(2))
        out = dev.tick(q=read[:n], dq=read[n:], x_d=x_d, dx_d=dx_d, ddx_d=ddx_d, F_e=F, F_seq=k + 1)
        S[k], X[k], fault[k] = s, x, int(out["fault"][0])
        speed[k] = float(np.linalg.norm(np.asarray(MODEL.J(s[:n]), dtype=float) @ s[n:]))
        tau = np.asarray(out["tau"], dtype=float).ravel()
        if tau_ext_at is not None:
            tau = tau + tau_ext_at(t)
        s = np.asarray(plant(s=s, tau=tau)["s_next"], dtype=float).ravel().copy()
    return np.arange(N) * h, S, speed, X, fault


def beyond_limits(S) -> float:
    """The largest excursion of a joint past its limit over the run (rad)."""
    q = S[:, :P.n]
    return float(np.max(np.maximum(q - np.asarray(P.q_max), np.asarray(P.q_min) - q).clip(min=0.0)))


@pytest.mark.parametrize("build", list(BUILDS))
@pytest.mark.parametrize("target", [(2.0, 0.0), (-2.0, 0.0), (0.0, -2.0), (0.0, 2.0)])
def test_an_unreachable_reference_is_projected_and_slowed(build, target):
    """x_d 2 m away from t = 0.2 s (the arm reaches 0.6 m): before SR-12, at (2, 0) m, 40 N m, the
    hand at 4 m/s, a joint 0.66 rad past its limit. Now the law sees a point within the reach that
    moves at v_ref_max: the hand never faster than v_max + 10 %, no joint more than 0.05 rad past
    its limit (the limit barrier on, K_jl = 1000, B_jl = 50, as the issue's trial; measured 0.026
    rad at most, 0.500 m/s, where at (-2, 0) and (0, 2) m the speed limit latches), bit 256 while
    it acts. At (0, 2) m, beyond joint 1's limit of 80 deg, the latched arm is stopped by SR-19's
    brake: 0.037 rad past (0.148 rad with the brake off, damped by D_safe alone). Not with the
    barrier off, the paper's law (docs/safety.md)."""
    t, S, speed, X, fault = closed_loop(build, 2.0, lambda t,
                                        x0: x0 if t < 0.2 else np.array(target),
                                        K_jl=1000.0, B_jl=50.0)
    assert speed.max() <= 1.1 * V_MAX, speed.max()
    assert beyond_limits(S) <= LIMIT_SLACK, beyond_limits(S)
    assert np.all(
        fault[t >= 0.2]
        & tick.FAULT_REFERENCE_GOVERNED), "the governor acts while x_d is out of reach"
    if target == (2.0, 0.0):  # within the joints' reach along x: out to the stretched arm
        # (to within the governor's margin of the reach)
        assert np.linalg.norm(X[-1]) >= 0.9 * sum(P.lengths) and X[-1][0] > 0.5, X[-1]


@pytest.mark.parametrize("build", list(BUILDS))
def test_a_reference_step_is_slowed_to_v_ref_max(build):
    """A 0.1 m step of x_d at t = 0.2 s (reachable), the paper's gains: raw (the governor's speed
    opened to 1e6 m/s) the hand passes v_max and the tick latches (SR-11); governed, the law's
    reference moves at v_ref_max, the hand never passes v_max (measured 0.37 m/s), nothing latches,
    and the hand ends within 5 mm of the target (measured 1.7 mm: the paper's W_v leaves a small
    error)."""
    step = np.array([0.0, -0.1])

    def ref(t, x0):
        return x0 if t < 0.2 else x0 + step

    *_, raw = closed_loop(build, 1.0, ref, v_ref_max=1e6)
    assert np.any(raw & tick.FAULT_OVER_SPEED) and np.any(raw & 1)
    t, S, speed, X, fault = closed_loop(build, 2.0, ref)
    assert not np.any(fault & 1), "a governed reachable step must not latch"
    assert speed.max() <= V_MAX, speed.max()
    assert np.linalg.norm(X[-1] - (X[0] + step)) <= 5e-3, X[-1] - X[0]
    # 0.1 m at v_ref_max = 0.25 m/s takes 0.4 s: governed while it moves, then not
    governed = fault & tick.FAULT_REFERENCE_GOVERNED
    assert np.all(governed[(t > 0.2) & (t < 0.59)]) and not np.any(governed[t > 0.61])


def offset_run(build: str, **tick):
    """S = (1, 0), F_d = 0, no contact, the hand held where it is, a 20 N bias on the force axis
    from t = 0.3 s (before SR-11 and SR-17 the hand reached 1.89 m/s in 113 ms)."""
    return closed_loop(build, 2.0, lambda t, x0: x0,
                       F_offset_at=lambda t: np.array([0.0, 20.0 if t >= 0.3 else 0.0]),
                       S=[1.0, 0.0], F_d=[0.0, 0.0], **tick)


@pytest.mark.parametrize("build", list(BUILDS))
def test_a_force_offset_in_free_space_cannot_run_the_hand_away(build):
    """The momentum observer (SR-17) reads the bias as a force the arm's motion contradicts: it
    latches 9 ms after the onset (bit 1024, measured), before the hand is fast, and the hand stays
    within the issue's 5 cm of where it was (1.0 cm measured; 2.7 cm at D_safe = 1) at the default
    D_safe."""
    t, S, speed, X, fault = offset_run(build)
    assert speed.max() <= 1.1 * V_MAX, speed.max()
    latched = np.flatnonzero(fault & 1)
    assert latched.size and fault[latched[0]] & tick.FAULT_UNEXPLAINED_TORQUE
    assert 0.3 < t[latched[0]] <= 0.3 + 0.05, t[latched[0]]
    assert np.all(fault[latched[0]:] & 1), "latched until an operator's reset"
    assert np.linalg.norm(X - X[int(0.3 / 1e-3)], axis=1).max() <= 0.05


@pytest.mark.parametrize("build", list(BUILDS))
def test_without_the_observer_the_speed_limit_still_catches_the_offset(build):
    """K_O = 0 (the observer off): SR-11 latches when the hand passes v_max (bit 128, 31 ms after
    the onset) and the safe torque brakes it; the 5 cm bar holds with D_safe = 5 N m s/rad
    (capped at 3.49 by SR-3; measured 4.4 cm), at the default 3 only just (4.99 cm), and not at 1
    (the braking arm coasts 13 cm; docs/safety.md)."""
    t, S, speed, X, fault = offset_run(build, K_O=0.0, D_safe=5.0)
    assert speed.max() <= 1.1 * V_MAX, speed.max()
    latched = np.flatnonzero(fault & 1)
    assert latched.size and fault[latched[0]] & tick.FAULT_OVER_SPEED, "the speed limit latched it"
    assert not np.any(fault & tick.FAULT_UNEXPLAINED_TORQUE)  # off is off
    assert np.all(fault[latched[0]:] & 1), "latched until an operator's reset"
    assert speed[-1] < 0.05 * V_MAX, speed[-1]  # braked
    assert np.linalg.norm(X - X[int(0.3 / 1e-3)], axis=1).max() <= 0.05


def push_on_link_2(force: float, t0: float = 0.5, T: float = 0.05):
    """A push of ``force`` N for T s from t0 at the middle of link 2, square to it, which the force
    sensor at the hand does not see: the joint torques (N m) J_c^T f at the paper's start, (F (l_2 /
    2 + l_1 cos q_2), F l_2 / 2, 0)."""
    q2 = -math.pi / 3  # the paper's start (the reach moves it by a few hundredths)
    l1, l2 = P.lengths[0], P.lengths[1]
    tau = np.array([force * (l2 / 2 + l1 * math.cos(q2)), force * l2 / 2, 0.0])
    return lambda t: tau * (t0 <= t < t0 + T)


def reach(t, x0):
    """0.1 m along x and back over 2 s (the noise test's reach)."""
    return x0 + np.array([0.05 * (1 - math.cos(math.pi * t)), 0.0])


@pytest.mark.parametrize("build", list(BUILDS))
def test_a_bump_on_a_link_latches_within_50_ms(build):
    """A 20 N push on link 2 for 50 ms during a reach (5 and 2.5 N m at the shoulder and the elbow),
    unseen by the force sensor: the observer latches 22 ms after the onset (bit 1024, measured),
    within the issue's 50 ms. At the default D_safe = 3 N m s/rad the hand ends within the issue's
    5 cm of where it was at the latch (3.6 cm measured: the push goes on for 28 ms after it) and no
    joint runs on in the null space (every rate below 0.01 rad/s at the end); at D_safe = 1 (the
    default before issue 38) the push carried the hand 8.6 cm (docs/safety.md)."""
    t, S, speed, X, fault = closed_loop(build, 1.5, reach, tau_ext_at=push_on_link_2(20.0))
    assert not np.any(fault[t < 0.5] & 1)
    first = np.flatnonzero(fault & 1)
    assert first.size and fault[first[0]] & tick.FAULT_UNEXPLAINED_TORQUE
    assert 0.5 < t[first[0]] <= 0.55, t[first[0]]
    assert np.linalg.norm(X[first[0]:] - X[first[0]], axis=1).max() <= 0.05
    assert np.abs(S[-1, P.n:]).max() < 0.01, S[-1, P.n:]
    assert speed.max() <= 1.1 * V_MAX


@pytest.mark.parametrize("build", list(BUILDS))
def test_a_push_below_the_threshold_does_not_latch(build):
    """A 10 N push (2.5 and 1.25 N m) stays under r_max = 3 N m: the observer sees it (its residual
    follows the torque) but does not latch, the tick's law rides it out (the threshold's other
    side, so that the test above is not passed by any disturbance)."""
    t, S, speed, X, fault = closed_loop(build, 1.5, reach, tau_ext_at=push_on_link_2(10.0))
    assert not np.any(fault & 1), np.flatnonzero(fault & 1)[:3]


@pytest.mark.parametrize("build", list(BUILDS))
def test_force_noise_of_3_n_in_free_space_never_latches(build):
    """The issue's false-alarm case: sigma = 3 N of white noise on the force reading, position
    control on a 0.1 m reach and back: the speed limit, the governor and the observer (its residual
    0.78 N m at most, measured, against r_max = 3) never latch."""
    t, S, speed, X, fault = closed_loop(build, 2.0, reach, noise=3.0)
    assert not np.any(fault & 1), np.flatnonzero(fault & 1)[:5]
    assert speed.max() < V_MAX


@pytest.mark.parametrize("build", list(BUILDS))
def test_a_frozen_joint_sensor_latches_within_50_ms(build):
    """q and dq frozen (valid, in range, constant) from t = 0.35 s during a 0.1 m reach: before
    SR-13 the torque was held for 1.95 s and the hand ran to 2.4 m/s. Now the plausibility sum (q's
    steps against dq's) latches it within 50 ms (bit 512, measured 15 ms, the hand at 0.24 m/s), and
    the safe torque damps no frozen rate (the paper's arm is horizontal: no torque), so the hand
    coasts: never faster than v_max + 10 %."""
    t, S, speed, X, fault = closed_loop(
        build, 1.5, lambda t, x0: x0 if t < 0.2 else x0 + np.array([0.0, -0.1]), frozen_at=0.35)
    first = np.flatnonzero(fault & 1)
    assert first.size and fault[first[0]] & tick.FAULT_JOINT_IMPLAUSIBLE, (
        "the plausibility check latched it")
    assert 0.35 < t[first[0]] <= 0.35 + 0.05, t[first[0]]
    assert np.all(fault[first[0]:] & 1)
    assert speed.max() <= 1.1 * V_MAX, speed.max()
    assert not np.any(fault[t < 0.35] & 1)  # a live sensor in motion is plausible



@pytest.mark.parametrize("build", list(BUILDS))
def test_the_governor_starts_from_the_hand_at_the_first_tick_and_after_a_latch(build):
    """A reference 0.1 m from the hand at power-on, and again after a latch and an operator's reset:
    the law's reference starts at the hand and moves at v_ref_max (bit 256 at once), so neither the
    first tick nor the reset hands the law a raw 0.1 m step (the hand never reaches v_max)."""
    step = np.array([0.0, -0.1])
    t, S, speed, X, fault = closed_loop(build, 1.0, lambda t, x0: x0 + step)
    assert fault[0] & tick.FAULT_REFERENCE_GOVERNED and not np.any(fault & 1), np.unique(fault)
    assert speed.max() < V_MAX, speed.max()
    # latched for a while (a NaN force), the reference jumping meanwhile; then a reset
    dev = Device(tick_fn=TICK_FNS[build]())
    q, dq = [1.0, -1.0, -1.0], [0.0, 0.0, 0.0]
    x_hand = np.array(MODEL.fk(q), dtype=float).ravel()
    seq = 0

    def tick_(reset=False, **kw):
        nonlocal seq
        seq += 1
        return dev.tick(reset=reset, **{"q": q, "dq": dq, "x_d": x_hand, "F_e": [0.0, 0.0],
                                        "F_seq": seq, **kw})

    for _ in range(5):
        tick_()
    assert tick_(F_e=[0.0, math.nan])["latched"][0] == 1
    for _ in range(50):  # latched; the reference moves 0.1 m away
        tick_(x_d=x_hand + step)
    out = tick_(reset=True, x_d=x_hand + step)
    assert out["latched"][0] == 0 and int(out["fault"][0]) & tick.FAULT_REFERENCE_GOVERNED
    x_g = dev.state[tick.state_index(3, "x_g"):tick.state_index(3, "x_g") + 2]
    v_step = tick.TICK_DEFAULTS["v_ref_max"] * tick.TICK_DEFAULTS["dt"]
    # one step from the hand
    np.testing.assert_allclose(np.linalg.norm(x_g - x_hand), v_step, rtol=1e-5)


@pytest.mark.parametrize("build", list(BUILDS))
def test_a_reference_faster_than_v_ref_max_is_followed_at_v_ref_max(build):
    """A circle (with its feed-forward) whose speed, 0.31 m/s, is above v_ref_max: the governed
    point follows it at v_ref_max with its own velocity as the law's feed-forward, so nothing
    latches and the hand moves at about v_ref_max (measured 0.27 m/s; 0.32 m/s raw). W_v = 0.1: a
    law that tracks (the paper's W_v = 20 lags the circle and then overshoots v_max raw as well)."""
    w, r = 2 * math.pi, 0.05

    def circle(t, x0):  # from the hand, at rest, speeding up to w r = 0.31 m/s over the first 0.5 s
        ramp = min(t / 0.5, 1.0)
        phase = w * (t * t / 1.0 if t < 0.5 else t - 0.25)
        dphase = w * ramp
        c = x0 - np.array([r, 0.0])
        u, du = np.array([math.cos(phase), math.sin(phase)]), np.array(
            [-math.sin(phase), math.cos(phase)])
        ddphase = w / 0.5 if t < 0.5 else 0.0
        return c + r * u, r * du * dphase, r * (ddphase * du - dphase ** 2 * u)

    t, S, speed, X, fault = closed_loop(build, 2.0, circle, W_v=[0.1] * 3)
    assert np.mean(fault & tick.FAULT_REFERENCE_GOVERNED > 0) > 0.5  # governed most of the time
    assert not np.any(fault & 1), np.unique(fault)
    assert speed.max() < 1.2 * tick.TICK_DEFAULTS["v_ref_max"], speed.max()


@pytest.mark.parametrize("build", list(BUILDS))
def test_bit_256_only_where_the_governor_changed_a_valid_reference(build):
    """SR-8: an invalid reference (x_d infinite, dx_d beyond its range) latches with bit 1 alone:
    the governor changed no reference."""
    from test_safety_spec import call

    for bad in ({"x_d": [math.inf, 0.0]}, {"dx_d": [1e10, 0.0]}, {"x_d": [math.nan, 0.0]}):
        out = call(build, **bad)
        f = int(out["fault"][0])
        assert f & 1 and not f & tick.FAULT_REFERENCE_GOVERNED, (bad, f)


@pytest.mark.parametrize("build", list(BUILDS))
@pytest.mark.parametrize("D_safe", [1.0, 10.0, 400.0])
def test_the_latched_safe_torque_brakes_for_every_damping(build, D_safe):
    """A NaN force reading at t = 0.3 s of a reach latches the tick; the safe torque -D dq then
    brakes the arm, its damping capped at the arm's inertia floor over a tick (SR-3: 3.49 N m s/rad
    at 1 kHz). Before the cap D_safe = 10 N m s/rad no longer stopped the paper's arm (D dt above
    twice M's smallest eigenvalue, 0.0037 kg m^2) and 400 chattered; a cap along dq alone let the
    hand speed up to 0.105 m/s. Now the hand is never faster than at the latch (0.020 m/s) and is at
    half of it or less 0.5 s after (measured 0.0078 m/s at D_safe = 1, 0.0012 capped); 10 and 400
    are the same run (both at the cap)."""
    def nan_once(t):
        return np.array([math.nan, 0.0]) if abs(t - 0.3) < 5e-4 else np.zeros(2)

    t, S, speed, X, fault = closed_loop(build, 0.8, reach, F_offset_at=nan_once, D_safe=D_safe)
    k = np.flatnonzero(fault & 1)
    assert k.size and abs(t[k[0]] - 0.3) < 1e-3 and np.all(fault[k[0]:] & 1)
    assert speed[k[0]:].max() <= 1.01 * speed[k[0]] + 1e-9, (speed[k[0]], speed[k[0]:].max())
    assert speed[-1] <= 0.5 * speed[k[0]], (speed[-1], speed[k[0]])
    if D_safe > 3.5:
        capped = closed_loop(build, 0.8, reach, F_offset_at=nan_once, D_safe=3.5)[1]
        np.testing.assert_array_equal(S, capped)  # (3.5 is above the cap too)


def test_no_false_latch_over_the_paper_scenarios_and_the_declared_range_with_noise():
    """The issue's false-alarm bar, every supervisor limit and the observer at their defaults: the
    paper's four scenarios on the device loop latch on no tick, and a 1000-run device Monte Carlo
    over the declared range (walls 1e3 to 1e5 N/m, delays 0 to 3 ms, masses +-30 %) with force
    noise up to sigma = 3 N, with the gains tuned for that noise
    (examples/hic_range_tuned_noise3_gains.json), neither latches nor diverges (measured 0 and 0
    for seeds 2026 and 1)."""
    from pathlib import Path

    from hic_sym.sim.env_range import EnvironmentRange
    from hic_sym.studies.monte_carlo import monte_carlo
    from hic_sym.studies.tuning import load_overrides

    for sc in hic_sym.PAPER_SCENARIOS:
        r = hic_sym.simulate(sc, sampling="tick")
        assert not np.any(r.fault.astype(int) & 1), sc.name
    path = Path(__file__).resolve().parents[1] / "examples" / "hic_range_tuned_noise3_gains.json"
    gains = {k: v for k, v in load_overrides(path).items() if k != "sampling"}
    mc = monte_carlo("hic", True, count=1000, seed=2026, threads=1,
                     env=EnvironmentRange(noise=3.0), **gains)
    assert mc["runs"] == 1000 and mc["latched"] == 0 and mc["diverged"] == 0, mc


def _latched_coast(build: str, B_jl: float, D_safe: float = 3.0, T: float = 1.0):
    """The latched device loop (a NaN force reading every tick, SR-3) from joint 1 at its limit
    moving out at 2 rad/s: joint 1's excursion past its limit, its torque and the true hand speed a
    tick."""
    h = tick.TICK_DEFAULTS["dt"]
    s = np.array([P.q_max[0], -1.0, -0.5, 2.0, 0.0, 0.0])
    dev = Device(tick_fn=TICK_FNS[build]())
    dev.set(B_jl=B_jl, D_safe=D_safe)
    plant = c_function("hic_plant_step")
    plant.set(wall=FREE, h=h)
    excess, tau1, speed = [], [], []
    for k in range(int(round(T / h))):
        out = dev.tick(q=s[:3], dq=s[3:], x_d=[0.3, 0.3], dx_d=[0.0, 0.0], ddx_d=[0.0, 0.0],
                       F_e=[math.nan, 0.0], F_seq=k + 1)
        assert out["latched"][0] == 1
        tau = np.asarray(out["tau"], dtype=float).ravel()
        excess.append(s[0] - P.q_max[0])
        tau1.append(tau[0])
        speed.append(float(np.linalg.norm(np.asarray(MODEL.J(s[:3]), dtype=float) @ s[3:])))
        s = np.asarray(plant(s=s, tau=tau)["s_next"], dtype=float).ravel().copy()
    return np.array(excess), np.array(tau1), np.array(speed)


@pytest.mark.parametrize("build", list(BUILDS))
@pytest.mark.parametrize("D_safe, B_jl, bound", [(3.0, 50.0, 0.1), (3.0, 1e4, 0.1),
                                                 (1.0, 50.0, LIMIT_SLACK)])
def test_the_latched_limit_brake_stops_a_coasting_joint_without_chatter(build, D_safe, B_jl,
                                                                        bound):
    """SR-19: latched, joint 1 crossing its limit outward at 2 rad/s. Damped by D_safe alone (B_jl =
    0) it coasts on (measured 0.39 rad past after 1 s); braked it stops within ``bound`` of the
    limit and stays, the hand never faster than at the start, and the torque never changes sign (a
    damper held over a tick that reversed a mode's rate would make it alternate). At the default
    D_safe (3 N m s/rad of SR-3's 3.49 cap at 1 kHz) the brake has the headroom's 16 1/s, B_jl 50
    or 1e4 alike (measured 0.081 rad); with D_safe = 1 all of B_jl = 50 (measured 0.036 rad)."""
    free, _, _ = _latched_coast(build, 0.0, D_safe)
    excess, tau1, speed = _latched_coast(build, B_jl, D_safe)
    assert free[-1] > 0.3, free[-1]
    # stays: under 2e-3 rad of creep in the last half second (the weakly damped other joints still
    # move: 1.2e-3 rad measured at D_safe = 1)
    assert excess.max() <= bound and excess[-1] - excess[len(excess) // 2] < 2e-3, \
        (excess.max(), excess[-1])
    assert speed.max() <= speed[0] * (1 + 1e-9), (speed.max(), speed[0])
    assert np.all(tau1 <= 0.0), tau1.max()
