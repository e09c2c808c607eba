"""The law inside hic_controller against its equations, written out independently in numpy."""

import casadi as ca
import numpy as np
import pytest

import hic_sym
from conftest import random_states
from hic_sym import ArmModel, ArmParams
from hic_sym.control.tasks import jla_cost_expr, null_vector_expr

P = ArmParams.paper()
MODEL = ArmModel(P)
CTRL = hic_sym.controller("interpreted")


def _z(q):
    """z = N_e . grad Phi with N_e the cross product of J's rows and grad Phi from eq. (15) by
    hand."""
    J = np.array(MODEL.J(q))
    lo, hi = np.array(P.q_min), np.array(P.q_max)
    grad = 2 * (q - 0.5 * (lo + hi)) / (3 * (hi - lo) ** 2)
    return np.cross(J[0], J[1]) @ grad


def test_jla_cost_values():
    lo, hi = np.array(P.q_min), np.array(P.q_max)
    Phi = ca.Function("Phi", [q := ca.SX.sym("q", 3)], [jla_cost_expr(P, q)])
    assert float(Phi(0.5 * (lo + hi))) == 0.0  # mid-range
    assert float(Phi(hi)) == pytest.approx(0.25, abs=1e-15)  # every joint at a limit: (1/2)^2


@pytest.mark.parametrize("params", [P, ArmParams(lengths=(0.4, 0.3, 0.2), masses=(2.0, 1.5, 0.5),
                                                 com=(0.2, 0.15, 0.1),
                                                inertias=(0.03, 0.02, 0.005),
                                                q_min=(-1.0, -0.5, -2.0),
                                                q_max=(2.0, 2.5, 0.3))], ids=["paper", "other_arm"])
def test_additional_task_closed_form_is_the_ad_one(params):
    """z, J_c and dJ_c/dt dq written out for n = 3 equal CasADi's AD of z = N^T grad Phi (the
    general null basis, and J from the model), and J_c equals central differences of z."""
    from hic_sym.control.tasks import additional_task_expr

    model = ArmModel(params)
    q, dq = ca.SX.sym("q", 3), ca.SX.sym("dq", 3)
    closed = ca.Function("c", [q, dq], list(additional_task_expr(params, q, dq, model.J(q))))
    ad = ca.Function("a", [q, dq], list(additional_task_expr(params, q, dq, model.J(q),
            closed_form=False)))
    for qv, dqv in zip(*random_states(params, 30, seed=32)):
        for a, b in zip(closed(qv, dqv), ad(qv, dqv)):
            # O(0.1) terms, rounding
            np.testing.assert_allclose(np.array(a), np.array(b), atol=1e-14, rtol=0)
        eps = 1e-6
        J_fd = [(float(closed(qv + eps * e, dqv)[0]) - float(closed(qv - eps * e, dqv)[0]))
                / (2 * eps)
                for e in np.eye(3)]
        # central differences: truncation ~eps^2, rounding ~1e-16 / eps
        np.testing.assert_allclose(np.array(closed(qv, dqv)[1]).ravel(), J_fd, atol=1e-9)


def test_null_vector_is_the_cross_product_of_J_rows():
    f = ca.Function("N", [q := ca.SX.sym("q", 3)], [null_vector_expr(P, q)])
    for q in random_states(P, 30, seed=31)[0]:
        J = np.array(MODEL.J(q))
        N = np.array(f(q)).ravel()
        np.testing.assert_allclose(N, np.cross(J[0], J[1]), atol=1e-15)  # rounding of O(0.1) terms
        np.testing.assert_allclose(J @ N, 0, atol=1e-15)


def test_outer_loop_and_dls_solve_both_tasks_when_undamped():
    """With W_v -> 0 the DLS of eq. (11) with three task rows (main + additional) for three joints
    is an exact solve: J ddq = ddx_cmd - dJ dq (eq. 7) and J_c ddq = ddz_cmd - dJ_c dq (eq. 8)."""
    rng = np.random.default_rng(32)
    eps = 1e-6
    for q, dq in zip(*random_states(P, 15, seed=33)):
        x_d, dx_d, ddx_d = rng.uniform(0.2, 0.5, 2), rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 2)
        F_d, F_e, S = rng.uniform(-40, 0, 2), rng.uniform(-40, 0, 2), rng.integers(0, 2,
                2).astype(float)
        out = CTRL.call({"q": q, "dq": dq, "x_d": x_d, "dx_d": dx_d, "ddx_d": ddx_d, "F_d": F_d,
                         "F_e": F_e,
                         "S": S, "W_v": 1e-10, "F_max": 1e6, "tau_max": 1e9})
        ddq = np.array(out["ddq_cmd"]).ravel()
        J = np.array(MODEL.J(q))
        x, dx = np.array(MODEL.fk(q)).ravel(), J @ dq
        Jdq = np.array(MODEL.Jdot(q, dq)) @ dq
        # eq. (7), A&S convention, M_d = 5, B_d = 200, K_d = 3000
        ddx_cmd = S * ddx_d - (200 * (dx - S * dx_d) + 3000 * S * (x - x_d) - (1 - S) * F_d
                               + F_e) / 5
        # W_v = 1e-10 against J^T W_e J ~ 1 perturbs the solve by ~1e-10 relative
        np.testing.assert_allclose(J @ ddq + Jdq, ddx_cmd, rtol=1e-7, atol=1e-7)
        # the additional task: z by hand; J_c and dJ_c dq by central differences (error ~1e-8)
        z = _z(q)
        Jc = np.array([(_z(q + eps * e) - _z(q - eps * e)) / (2 * eps) for e in np.eye(3)])
        dJc_dq = (np.array([(_z(q + eps * dq + eps * e) - _z(q + eps * dq - eps * e)) / (2 * eps)
                            for e in np.eye(3)])
                  - np.array([(_z(q - eps * dq + eps * e) - _z(q - eps * dq - eps * e)) / (2 * eps)
                              for e in np.eye(3)])
                  ) / (2 * eps) @ dq
        assert float(out["z"]) == pytest.approx(z, abs=1e-14)
        ddz_cmd = -(200 * (Jc @ dq) + 3000 * z) / 5
        assert Jc @ ddq + dJc_dq == pytest.approx(ddz_cmd, rel=1e-4, abs=1e-4)
        # eq. (14) in the force-on-environment convention
        tau = np.array(MODEL.M(q)) @ ddq + np.array(MODEL.bias(q, dq)).ravel() + J.T @ F_e
        np.testing.assert_allclose(np.array(out["tau"]).ravel(), tau, rtol=1e-12, atol=1e-12)


def test_jla_off_is_plain_weighted_dls():
    """jla = 0 (W_c = 0): ddq = (J^T W_e J + W_v)^-1 J^T W_e (ddx_cmd - dJ dq)."""
    q, dq = np.array([1.0, -1.1, -0.7]), np.array([0.3, -0.2, 0.5])
    x_d = np.array([0.35, 0.2])
    out = CTRL.call({"q": q, "dq": dq, "x_d": x_d, "jla": 0.0})
    J = np.array(MODEL.J(q))
    x, dx = np.array(MODEL.fk(q)).ravel(), J @ dq
    ddx_cmd = -(200 * dx + 3000 * (x - x_d)) / 5
    rhs = J.T @ (10 * (ddx_cmd - np.array(MODEL.Jdot(q, dq)) @ dq))
    ddq = np.linalg.solve(10 * J.T @ J + 20 * np.eye(3), rhs)
    np.testing.assert_allclose(np.array(out["ddq_cmd"]).ravel(), ddq, rtol=1e-12, atol=1e-12)
