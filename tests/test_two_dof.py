"""2-DOF arms end to end (issue 27): the non-redundant HIC (no additional task, z with 0 entries,
the DLS on J alone) against a numpy re-derivation, a circle-and-wall study on a 2-link arm, the tick
(double and float32 builds), the device runtime, the defaults an arm's effort gives, and a tiny
tuning run.

The arms: uniform rods (0.35, 0.3) m, (2.0, 1.5) kg, shoulder within +-90 deg and the elbow within
5..150 deg (bent one way, away from the stretched-out singularity); and the same arm with the
general fields (angle offsets, a negative axis sign, centres of mass off the links' lines, a base
offset, gravity in the plane, and efforts as tau_max)."""

import dataclasses
import math

import casadi as ca
import numpy as np
import pytest

import hic_sym
from hic_sym import ArmModel, ArmParams
from hic_sym.bench.oracle import NumpyController, PinocchioArm
from hic_sym.codegen import build as codegen
from hic_sym.codegen.runtime import CFunction
from hic_sym.control.gains import ControllerGains
from hic_sym.control.law import (
    CONTROLLER_INPUTS,
    CONTROLLER_OUTPUTS,
    GAIN_NAMES,
    STATE_NAMES,
    LawInputs,
    build_controller,
    controller_expr,
    gain_symbols,
    state_symbols,
)
from hic_sym.sim.environment import WallParams
from hic_sym.sim.library import c_function
from hic_sym.sim.references import Reference
from hic_sym.sim.scenarios import Scenario
from hic_sym.studies import analysis

DEG = math.pi / 180
RODS = dataclasses.replace(ArmParams.uniform_rods((0.35, 0.3), (2.0, 1.5)),
                           q_min=(-90 * DEG, 5 * DEG), q_max=(90 * DEG, 150 * DEG))
# the general path: the elbow's axis turned (-1) and offset so that q = -100 deg bends it as RODS's
# +100 deg
GENERAL = dataclasses.replace(RODS, q_offset=(0.1, -0.2), axis_sign=(1, -1), com_y=(0.01, -0.02),
                              base=(0.05, -0.03),
                              gravity=9.81, q_min=(-90 * DEG, -150 * DEG),
                              q_max=(90 * DEG, -5 * DEG),
                              tau_max=(12.0, 8.0))
ARMS = {"rods": RODS, "general": GENERAL}
Q0 = {"rods": (-10 * DEG, 100 * DEG), "general": (-10 * DEG, -100 * DEG)}


def _numpy_reference(p: ArmParams, gains: ControllerGains, q, dq, x_d, dx_d, ddx_d, F_d, F_e):
    """(tau, ddq_cmd, x, w) of the non-redundant HIC in numpy: the law from the equations
    (``NumpyController``: the kinematics by hand), M and C dq + G from Pinocchio (an independent
    rigid-body library), w = |det J|."""
    law = NumpyController(p, gains)
    M, h = PinocchioArm(p).dynamics(q, dq)
    tau, ddq = law(q, dq, x_d, dx_d, ddx_d, F_d, F_e, M, h)
    x, J, _ = law.kinematics(q, dq)
    return tau, ddq, x, abs(np.linalg.det(J))


def _law_alone(p: ArmParams) -> ca.Function:
    """The law without its safety layer (``controller_expr(..., safety=False)``) as a Function."""
    st, g = state_symbols(p.n), gain_symbols(p.n)
    outs = controller_expr(ArmModel(p), LawInputs(**{k: st[k] for k in STATE_NAMES}, g=g),
                           safety=False).outputs
    return ca.Function("law", [st[k] for k in STATE_NAMES] + [g[k] for k in GAIN_NAMES], list(outs),
                       list(CONTROLLER_INPUTS), list(CONTROLLER_OUTPUTS))


def _random_inputs(p: ArmParams, count: int, seed: int):
    """Seeded states inside the limits, references and forces below F_max (80 N), so the safety
    layer's force limit does not act."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yield dict(q=rng.uniform(p.q_min, p.q_max), dq=rng.uniform(-2, 2, p.n),
                   x_d=rng.uniform(-0.3, 0.5, 2),
                   dx_d=rng.uniform(-0.5, 0.5, 2), ddx_d=rng.uniform(-1, 1, 2),
                   F_d=rng.uniform(-30, 30, 2),
                   F_e=rng.uniform(-30, 30, 2))


@pytest.mark.parametrize("arm", sorted(ARMS))
@pytest.mark.parametrize("safety", [True, False], ids=["safety", "law_alone"])
def test_two_joint_law_is_the_non_redundant_hic(arm, safety):
    """tau, ddq_cmd, x, w and Phi of the n = 2 controller equal the numpy re-derivation at 30 seeded
    states, with S mixed and W_v small (0.5: the DLS then carries J's conditioning). Tolerance 1e-10
    relative to the entry's scale (tau O(10) N m, ddq O(100) rad/s^2): rounding in two independent
    computations (Pinocchio's RNEA against our model's closed form, LDL against numpy's LU on a 2 x
    2 system), amplified by the DLS's condition number (up to ~1e3 near the elbow's 5 deg limit);
    measured 9e-15 (tau) and 2e-15 (ddq_cmd) relative at worst. z has 0 entries; the safety layer
    (tau_max = 1e6, within the limits, |F| < F_max) leaves the law's torque and raises no fault but
    the near-singularity bit where w < w_0."""
    p = ARMS[arm]
    gains = ControllerGains(**{**ControllerGains.for_arm(p).__dict__, "S": (1.0, 0.0),
                               "W_v": (0.5, 0.5),
                               "tau_max": (1e6, 1e6)})
    fn = build_controller(p) if safety else _law_alone(p)  # the gains are passed as inputs below
    lo, hi = np.array(p.q_min), np.array(p.q_max)
    for inputs in _random_inputs(p, 30, seed=7 if arm == "rods" else 8):
        out = {k: np.array(v).ravel() for k, v in fn.call(
            {**inputs, **{k: getattr(gains, k) for k in GAIN_NAMES}}).items()}
        tau, ddq, x, w = _numpy_reference(p, gains, *inputs.values())
        np.testing.assert_allclose(out["tau"], tau, rtol=1e-10, atol=1e-10 * np.abs(tau).max())
        np.testing.assert_allclose(out["ddq_cmd"], ddq, rtol=1e-10, atol=1e-10 * np.abs(ddq).max())
        np.testing.assert_allclose(out["x"], x, rtol=0, atol=1e-15)  # O(0.5) m, a few roundings
        # |det J|: a 2 x 2 determinant, rounding only
        assert out["w"][0] == pytest.approx(w, rel=1e-13)
        Phi = np.mean(((inputs["q"] - 0.5 * (lo + hi)) / (hi - lo)) ** 2)  # eq. (15)
        assert out["Phi"][0] == pytest.approx(Phi, rel=1e-14)
        # z empty; no fault but bit 16 (near a singularity, w < w_0 = 0.01: reported, the torque
        # unchanged)
        assert out["z"].size == 0 and out["fault"][0] == (16 if safety and w < gains.w_0 else 0)


def test_the_unused_gains_change_nothing_for_two_joints():
    """W_c, M_z, B_z, K_z and jla are inputs for n = 2 (validated), but the law does not read
    them: the torque is bitwise the same for other valid values; an invalid one is still a fault
    (bit 1)."""
    fn = hic_sym.controller("interpreted", params=RODS)
    state = next(_random_inputs(RODS, 1, seed=3))
    base = np.array(fn.call(state)["tau"])
    other = np.array(fn.call({**state, "W_c": 3.0, "M_z": 0.2, "B_z": 7.0, "K_z": 11.0,
                              "jla": 0.0})["tau"])
    assert np.array_equal(base, other)
    assert int(fn.call({**state, "M_z": -1.0})["fault"]) & 1


def _circle_and_wall(p: ArmParams, q0) -> Scenario:
    """The paper's HIC study (section VI-C) sized for the arm: position in X on a 6 cm cosine from
    the start, force in Y, F_d = -20 + 5 sin(pi t / 2) N, against a wall (K_e = 1e4 N/m) at the
    start's height; 4 s at h = 1 ms."""
    x0 = np.array(ArmModel(p).fk(q0)).ravel()
    wall = WallParams(y_wall=float(x0[1]), K_e=1.0e4, B_e=0.0)
    ref = Reference(c=(x0[0] - 0.06, x0[1]), a=(0.06, 0.0), c_F=(0.0, -20.0), b_F=(0.0, 5.0))
    return Scenario("hic", (1.0, 0.0), wall, ref, jla=False, q0=tuple(q0), dq0=(0.0, 0.0))


@pytest.mark.parametrize("arm", sorted(ARMS))
def test_circle_and_wall_on_a_two_link_arm(arm):
    """The circle-and-wall study through ``hic_sym.simulate`` (the compiled closed loop, built for
    this arm). With W_v = 0.1 the hand tracks the cosine within 0.5 mm (measured 0.066 mm on the
    rods, 0.085 mm on the general arm) and the force converges to F_d: RMS error from 0.5 s below
    0.5 N (measured 0.084 and 0.074 N) and within 1 N at every sample after 1 s (measured 0.14 and
    0.12 N); no fault, no joint past a limit, the torques within the arm's limits (its efforts for
    the general arm), z with no columns."""
    p = ARMS[arm]
    r = hic_sym.simulate(_circle_and_wall(p, Q0[arm]), ctrl=p, W_v=(0.1, 0.1))
    assert r.backend == "compiled" and r.diverged is None
    assert analysis.max_tracking_error(r) < 0.5e-3
    assert analysis.rms_force_error(r) < 0.5
    assert np.abs(r.F_e - r.F_d)[r.t >= 1.0, 1].max() < 1.0
    assert not r.fault.any() and analysis.worst_excursion(r) == 0.0
    assert (np.abs(r.tau) <= np.array(ControllerGains.for_arm(p).tau_max)).all()
    assert r.z.shape == (len(r.t), 0) and np.isfinite(r.Phi).all()


def test_paper_gains_on_two_links_lag_as_on_the_paper_arm():
    """With the paper's W_v = 20 (``ControllerGains.for_arm``, the default) the DLS damps the
    accelerations heavily (J^T W_e J is O(1) against W_v = 20), as on the paper's 3-link arm (42 mm,
    5.0 N there): measured 6.45 mm and 8.63 N RMS; bounded at 10 mm and 12 N, stable, no fault."""
    r = hic_sym.simulate(_circle_and_wall(RODS, Q0["rods"]), ctrl=RODS, backend="interpreted")
    assert analysis.max_tracking_error(r) < 10e-3
    assert analysis.rms_force_error(r) < 12.0
    assert not r.fault.any()


def test_effort_is_the_default_tau_max():
    """``ControllerGains.for_arm``: the paper's gains for n joints, tau_max the arm's efforts; the
    run's default (``prepare``) and the controller's fallback take it; the compiled default of a
    non-uniform tau_max is its smallest entry (no joint above its own); an effort the law cannot
    take (below 1e-3 N m) is a ValueError naming tau_max."""
    g = ControllerGains.for_arm(GENERAL)
    assert g.tau_max == (12.0, 8.0) and g.W_v == (20.0, 20.0)
    assert ControllerGains.for_arm(RODS) == ControllerGains.paper(2)
    assert ControllerGains.for_arm(ArmParams.paper()) == ControllerGains.paper()
    from hic_sym.sim.runs import prepare

    run = prepare(_circle_and_wall(GENERAL, Q0["general"]), False, {"ctrl": GENERAL})
    assert tuple(run.args["tau_max"]) == (12.0, 8.0)
    fn = hic_sym.controller("interpreted", params=GENERAL)
    assert fn.default_in(CONTROLLER_INPUTS.index("tau_max")) == 8.0
    with pytest.raises(ValueError, match=r"tau_max\[1\]"):
        ControllerGains.for_arm(dataclasses.replace(GENERAL, tau_max=(12.0, 1e-4)))


@pytest.fixture(scope="module")
def ticks():
    """The n = 2 tick, double and float32 builds, from the generated code of the rods' configuration
    (the one the circle-and-wall study builds)."""
    config = codegen.BuildConfig(ctrl=RODS)
    return {"double": c_function("hic_tick", config),
            "float32": CFunction(codegen.library_f32("hic_tick", config), "hic_tick",
                                 real=np.float32)}


@pytest.mark.parametrize("build", ["double", "float32"])
def test_two_joint_tick_agrees_with_the_controller(ticks, build):
    """The first tick (the filter starts at the reading; a rate limit of 1e9 N m/s lets the torque
    through) equals the controller at 20 seeded states: to 1e-12 relative in double (the tick's
    graph is cse'd, the same operations possibly grouped otherwise; measured 0, bitwise) and 1e-5
    relative to the largest entry in float32 (float's 6e-8 amplified by the DLS; measured 4e-7);
    x and Phi alike; z and the tick's state layout: 0 and 4 n + 13 = 21 entries (E_t, the governor's
    x_g, the plausibility's q_pred and e_q, the soft start's ticks_on, the force integral's F_i and
    the momentum observer's p_hat included)."""
    tick = ticks[build]
    ctrl = hic_sym.controller("compiled", params=RODS)
    tol = 1e-12 if build == "double" else 1e-5
    assert tick.outputs["z"].size == 0 and tick.inputs["xs"].size == 21
    for inputs in _random_inputs(RODS, 20, seed=11):
        # (the supervisor opened: the governor would start the reference from the hand, SR-12)
        out = tick(copy=True, **inputs, dtau_max=1e9, v_max=1e9, v_ref_max=1e9, xs=np.zeros(21),
                   F_seq=1.0, reset=0.0)
        ref = {k: np.array(v).ravel() for k, v in ctrl.call(inputs).items()}
        for k in ("tau", "ddq_cmd", "x", "Phi", "w"):
            np.testing.assert_allclose(out[k], ref[k], rtol=tol, atol=tol * np.abs(ref[k]).max())
        # the same bits (2: the torque scaled into the default 40 N m at some states), never latched
        assert out["fault"][0] == ref["fault"][0] and out["latched"][0] == 0


def test_device_runs_the_two_link_study():
    """``simulate(..., sampling="tick")``: the device runtime calls the n = 2 tick (its arm's build)
    each step of 1 ms, the torque held; the study stays within 1 mm and 1 N RMS of the force (the
    filter and the rate limit at their defaults; measured 0.061 mm and 0.11 N; the rate limit acts,
    bit 64)."""
    r = hic_sym.simulate(_circle_and_wall(RODS, Q0["rods"]), ctrl=RODS, W_v=(0.1, 0.1),
                         sampling="tick")
    assert r.backend == "device" and r.z.shape == (len(r.t), 0)
    e, f = analysis.max_tracking_error(r), analysis.rms_force_error(r)
    assert e < 1e-3, f"{e * 1e3:.3f} mm"
    assert f < 1.0, f"{f:.3f} N"


def test_tiny_tune_on_two_links():
    """Three IPOPT iterations on the n = 2 study's W_v (one per joint) and B_d do not crash and
    return finite costs and gains within their bounds (a smoke test: 0.5 s of the study, not a
    tuning result)."""
    from hic_sym.studies.tuning import TuneError, tune

    sc = dataclasses.replace(_circle_and_wall(RODS, Q0["rods"]), T=0.5)
    try:
        res = tune(sc, jla=False, free=("W_v", "B_d"), max_iter=3, t_settle=0.1, ctrl=RODS,
                   W_v=(1.0, 1.0))
        best, cost = res.overrides, res.cost_after
    # three iterations do not converge: IPOPT's status, with its best iterate
    except TuneError as exc:
        assert exc.status == "Maximum_Iterations_Exceeded"
        best, cost = exc.best, exc.best_cost
    assert math.isfinite(cost) and len(best["W_v"]) == 2 and all(v > 0 for v in best["W_v"])
