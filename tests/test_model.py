"""The derived model against Pinocchio, finite differences and the paper's printed M and C."""

import casadi as ca
import numpy as np
import pytest
from reference_pinocchio import PinArm

from conftest import random_states
from hic_sym import ArmModel, ArmParams
from hic_sym.studies import paper

# Both sides are double-precision evaluations of the same rigid-body quantities with O(1) magnitudes
# and a few hundred operations, so agreement is limited by rounding (~1e-15); 1e-10 leaves margin.
TOL_PIN = 1e-10


def _np(x):
    return np.array(x, dtype=float)


def test_against_pinocchio(arm):
    params, model = arm
    ref = PinArm(params)
    for q, dq in zip(*random_states(params, 20, seed=11)):
        np.testing.assert_allclose(_np(model.M(q)), ref.M(q), atol=TOL_PIN, rtol=0)
        np.testing.assert_allclose(_np(model.C(q, dq)) @ dq, ref.Cdq(q, dq), atol=TOL_PIN, rtol=0)
        np.testing.assert_allclose(_np(model.bias(q, dq)).ravel(), ref.Cdq(q, dq) + ref.G(q),
                                   atol=TOL_PIN, rtol=0)
        np.testing.assert_allclose(_np(model.G(q)).ravel(), ref.G(q), atol=TOL_PIN, rtol=0)
        np.testing.assert_allclose(_np(model.fk(q)).ravel(), ref.fk(q), atol=TOL_PIN, rtol=0)
        np.testing.assert_allclose(_np(model.J(q)), ref.J(q), atol=TOL_PIN, rtol=0)
        np.testing.assert_allclose(_np(model.Jdot(q, dq)) @ dq, ref.Jdot_dq(q, dq), atol=TOL_PIN,
                                   rtol=0)


def test_closed_forms_against_pinocchio_and_ad(arm):
    """ID, Jdot_dq, M and the energy are closed forms of T (model docstring); each is held to
    Pinocchio (rnea, classical acceleration, crba, kinetic + potential energy) and to CasADi's AD of
    the same T (the Hessian, the Christoffel C, jtimes of J) at seeded random states."""
    params, model = arm
    ref = PinArm(params)
    q_s, dq_s = ca.SX.sym("q", params.n), ca.SX.sym("dq", params.n)
    E = model.energy(q_s, dq_s)
    M_ad = ca.Function("M_ad", [q_s], [ca.hessian(E, dq_s)[0]])
    rng = np.random.default_rng(21)
    for q, dq in zip(*random_states(params, 10, seed=22)):
        ddq = rng.uniform(-3, 3, params.n)
        tau = _np(model.ID(q, dq, ddq)).ravel()
        np.testing.assert_allclose(tau, ref.rnea(q, dq, ddq), atol=TOL_PIN, rtol=0)
        tau_ad = _np(model.M(q)) @ ddq + _np(model.C(q, dq)) @ dq + _np(model.G(q)).ravel()
        np.testing.assert_allclose(tau, tau_ad, atol=TOL_PIN, rtol=0)
        np.testing.assert_allclose(_np(model.bias(q, dq)).ravel(),
                                   _np(model.ID(q, dq, 0 * ddq)).ravel(),
                                   atol=TOL_PIN, rtol=0)
        np.testing.assert_allclose(_np(model.M(q)), _np(M_ad(q)), atol=TOL_PIN, rtol=0)
        np.testing.assert_allclose(_np(model.Jdot_dq(q, dq)).ravel(), _np(model.Jdot(q, dq)) @ dq,
                                   atol=TOL_PIN, rtol=0)
        np.testing.assert_allclose(_np(model.Jdot_dq(q, dq)).ravel(), ref.Jdot_dq(q, dq),
                                   atol=TOL_PIN, rtol=0)
        np.testing.assert_allclose(float(model.energy(q, dq)), ref.energy(q, dq), atol=TOL_PIN,
                                   rtol=0)


def test_momentum_and_its_rate_are_the_models(arm):
    """The momentum observer's model terms (``momentum``, ``momentum_rate``, closed forms) against
    Pinocchio: p = M dq (crba), and dp/dt with no torque and no force, C^T dq - G - tau_f = dM/dt dq
    - C dq - G - tau_f (dM/dt along dq by central differences of crba; C dq and G from rnea; the
    friction, which Pinocchio does not model, the model's bias less Pinocchio's)."""
    params, model = arm
    ref = PinArm(params)
    h = 1e-6
    for q, dq in zip(*random_states(params, 10, seed=31)):
        np.testing.assert_allclose(_np(model.momentum(q, dq)).ravel(), ref.M(q) @ dq,
                                   atol=TOL_PIN, rtol=0)
        Mdot = (ref.M(q + h * dq) - ref.M(q - h * dq)) / (2 * h)
        tau_f = _np(model.bias(q, dq)).ravel() - ref.Cdq(q, dq) - ref.G(q)
        expected = Mdot @ dq - ref.Cdq(q, dq) - ref.G(q) - tau_f
        # the differences' truncation (h^2 of M's third derivative, 1e-11) and rounding (eps |M| /
        # h, 1e-10, times |dq| of a few): 1e-7 leaves margin
        np.testing.assert_allclose(_np(model.momentum_rate(q, dq)).ravel(), expected, atol=1e-7,
                                   rtol=0)


def test_forward_dynamics_against_aba(arm):
    params, model = arm
    ref = PinArm(params)
    rng = np.random.default_rng(3)
    for q, dq in zip(*random_states(params, 10, seed=12)):
        tau = rng.uniform(-5, 5, params.n)
        # F_e = 0 here; ddq is M^-1 (...), and M's condition number (< 1e4 for these arms) scales
        # the rounding of the 1e-10 check above, so 1e-8 is the matching bound
        np.testing.assert_allclose(_np(model.fd(q, dq, tau, [0, 0])).ravel(), ref.aba(q, dq, tau),
                                   atol=1e-8, rtol=0)


def test_forward_dynamics_contact_force_sign(arm):
    """M ddq + C dq + G = tau - J^T F_e: F_e is the force the hand exerts on the environment."""
    params, model = arm
    q, dq = random_states(params, 1, seed=13)
    q, dq = q[0], dq[0]
    F = np.array([3.0, -7.0])
    lhs = _np(model.M(q)) @ _np(model.fd(q, dq, np.zeros(params.n), F)).ravel() + _np(model.bias(q,
            dq)).ravel()
    # rounding of M ddq, as above
    np.testing.assert_allclose(lhs, -_np(model.J(q)).T @ F, atol=1e-10)


def test_mass_matrix_spd(arm):
    params, model = arm
    for q in random_states(params, 50, seed=14)[0]:
        M = _np(model.M(q))
        np.testing.assert_allclose(M, M.T, atol=1e-15)  # built as a Hessian: symmetric to rounding
        assert np.linalg.eigvalsh(M).min() > 0


def test_Mdot_minus_2C_skew(arm):
    params, model = arm
    q_s, dq_s = ca.SX.sym("q", params.n), ca.SX.sym("dq", params.n)
    Mdot = ca.Function("Mdot", [q_s, dq_s], [ca.reshape(ca.jtimes(ca.vec(model.M(q_s)), q_s, dq_s),
                                                        params.n, params.n)])
    for q, dq in zip(*random_states(params, 20, seed=15)):
        N = _np(Mdot(q, dq)) - 2 * _np(model.C(q, dq))
        # entries are O(1); skew-symmetry is an identity of the Christoffel form, so rounding only
        np.testing.assert_allclose(N + N.T, 0, atol=1e-12)


def test_jacobians_against_finite_differences(arm):
    params, model = arm
    eps = 1e-6
    for q, dq in zip(*random_states(params, 10, seed=16)):
        # central differences: truncation O(eps^2 |f'''|) ~ 1e-12, rounding O(1e-16 / eps) ~ 1e-10
        J_fd = np.column_stack([
            (_np(model.fk(q + eps * e)) - _np(model.fk(q - eps * e))).ravel() / (2 * eps)
            for e in np.eye(params.n)
        ])
        np.testing.assert_allclose(_np(model.J(q)), J_fd, atol=1e-8)
        Jdot_fd = (_np(model.J(q + eps * dq)) - _np(model.J(q - eps * dq))) / (2 * eps)
        np.testing.assert_allclose(_np(model.Jdot(q, dq)), Jdot_fd, atol=1e-8)


# --- the paper's printed model (section VI-A)
# -------------------------------------------------------

def printed_M(q):
    return np.array(paper.printed_M(q))


def printed_C(q, dq):
    return np.array(paper.printed_C(q, dq))


@pytest.fixture(scope="module")
def paper_model():
    return ArmModel(ArmParams.paper())


def test_printed_transcription_spot_values():
    """The transcription in hic_sym.studies.paper against the printed formulas evaluated by hand at
    q = (0, 0, 0) and dq = (1, 0, 0): M11 = 0.4381 + 0.025 * 12, C21 = -0.0125 * (0 + 0 + 0) = 0."""
    M = printed_M([0.0, 0.0, 0.0])
    assert M[0, 0] == pytest.approx(0.4381 + 0.3, abs=1e-15)
    assert M[0, 1] == pytest.approx(0.1413 + 0.0125 * 13, abs=1e-15)
    assert M[1, 1] == pytest.approx(0.1415 + 0.025, abs=1e-15)
    C = printed_C([0.0, np.pi / 2, 0.0], [1.0, 0.0, 0.0])  # s2 = 1, s3 = 0, s23 = 1
    assert C[0, 1] == pytest.approx(0.0125 * (10 + 1), abs=1e-15)
    assert C[1, 0] == pytest.approx(-0.0125 * (10 + 1), abs=1e-15)
    assert C[2, 0] == pytest.approx(-0.0125 * 1, abs=1e-15)


def test_printed_M_matches_to_its_rounding_except_M22(paper_model):
    """Printed constants have 4 decimals, so they can be off by half a unit: 5e-5 (+ rounding).
    M22's printed constant 0.1415 is the exception: the derivation gives 0.14125."""
    q, _ = random_states(ArmParams.paper(), 30, seed=17)
    half_unit = 5e-5 + 1e-12
    for qi in q:
        diff = _np(paper_model.M(qi)) - printed_M(qi)
        mask = np.ones((3, 3), bool)
        mask[1, 1] = False
        assert np.abs(diff[mask]).max() <= half_unit
        # the exception: a constant offset of 0.1415 - 0.14125 = 2.5e-4, five half-units
        assert diff[1, 1] == pytest.approx(0.14125 - 0.1415, abs=1e-12)
    # the printed constants are the derivation's, rounded; e.g. M11's constant is 0.438125
    np.testing.assert_allclose(_np(paper_model.M([0, np.pi / 2, np.pi / 2]))[0, 0],
                               0.438125 + 0.025 * -1,
                               atol=1e-12)


def test_printed_C_breaks_skew_symmetry(paper_model):
    """The printed C is not a valid Coriolis matrix: Mdot - 2C is not skew, and C dq is wrong.
    It equals the transpose of the derived C except for its (1,3) entry."""
    params = ArmParams.paper()
    q_s, dq_s = ca.SX.sym("q", 3), ca.SX.sym("dq", 3)
    Mdot = ca.Function("Mdot", [q_s, dq_s], [ca.reshape(
        ca.jtimes(ca.vec(paper_model.M(q_s)), q_s, dq_s), 3, 3)])
    worst = 0.0
    for q, dq in zip(*random_states(params, 20, seed=18)):
        N = _np(Mdot(q, dq)) - 2 * printed_C(q, dq)
        worst = max(worst, np.abs(N + N.T).max())
        Cd = _np(paper_model.C(q, dq))
        T = printed_C(q, dq) - Cd.T
        T[0, 2] = 0.0
        # the printed constants are exact multiples of 0.0125 here, so rounding only
        np.testing.assert_allclose(T, 0, atol=1e-14)
    # a skew part of order 1e-2 N m s, where a correct C gives rounding (1e-17)
    assert worst > 1e-2


def test_against_mujoco(arm):
    """A second independent engine: MuJoCo's mass matrix, bias force and site kinematics for the
    MJCF the MuJoCo peer benchmark uses."""
    import mujoco

    params, model = arm
    m = mujoco.MjModel.from_xml_string(params.to_mjcf(1e-3))
    d = mujoco.MjData(m)
    site = m.site("hand").id
    Mfull, jacp = np.zeros((params.n, params.n)), np.zeros((3, params.n))
    for q, dq in zip(*random_states(params, 10, seed=19)):
        d.qpos[:], d.qvel[:] = q, dq
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, Mfull)
        mujoco.mj_jacSite(m, d, jacp, None, site)
        # MuJoCo computes in double precision from the same inertials: rounding only (as Pinocchio)
        np.testing.assert_allclose(_np(model.M(q)), Mfull, atol=TOL_PIN, rtol=0)
        np.testing.assert_allclose(_np(model.bias(q, dq)).ravel(), d.qfrc_bias, atol=TOL_PIN,
                                   rtol=0)
        np.testing.assert_allclose(_np(model.fk(q)).ravel(), d.site_xpos[site][:2], atol=TOL_PIN,
                                   rtol=0)
        np.testing.assert_allclose(_np(model.J(q)), jacp[:2], atol=TOL_PIN, rtol=0)


def test_angle_trig_is_the_cos_and_sin_of_the_sums():
    # the addition formulas chained against numpy's cos and sin of the sum itself, at seeded angles
    # up to 3 turns: 1e-14 absolute leaves a few ulps for each of the chain's up to 4 products
    from hic_sym.arm.model import AngleTrig

    rng = np.random.default_rng(39)
    psi = ca.SX.sym("psi", 5)
    t = AngleTrig(psi)
    pairs = [(i, j) for i in range(5) for j in range(i, 5)]
    f = ca.Function("f", [psi], [ca.vertcat(*[ca.vertcat(*t.of(i, j)) for i, j in pairs])])
    for _ in range(20):
        v = rng.uniform(-6 * np.pi, 6 * np.pi, 5)
        got = np.array(f(v)).ravel()
        want = np.concatenate([[np.cos(v[i:j + 1].sum()), np.sin(v[i:j + 1].sum())] for i,
                               j in pairs])
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-14)
    with pytest.raises(ValueError, match="i <= j"):
        t.of(3, 2)
    with pytest.raises(ValueError, match="i <= j"):
        t.of(0, 5)


def test_the_tick_calls_sin_and_cos_once_per_joint():
    # issue 39: the sines and cosines of the links' absolute angles and of their differences come
    # from the joint angles' by the addition formulas, shared by the model and the tasks (cse): the
    # generated tick, double and float32, calls each n = 3 times a tick (6 of each before)
    import re
    from pathlib import Path

    gen = Path(__file__).parents[1] / "generated"
    body = (gen / "hic_tick.c").read_text()
    assert len(re.findall(r"\bsin\(", body)) == 3 and len(re.findall(r"\bcos\(", body)) == 3
    # float32: each angle's sine and cosine in one call (codegen.float32.share_sincos)
    f32 = (gen / "hic_tick_f32.c").read_text()
    calls = [line for line in f32.splitlines() if re.search(r"hic_(sin|cos|sincos)f\(a", line)]
    assert len(calls) == 3 and all("hic_sincosf(a" in c for c in calls)
