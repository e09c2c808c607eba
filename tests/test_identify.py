"""The regressor (tau = Y pi) against the model and Pinocchio, the base parameters, and the
estimator on simulated logs."""

import numpy as np
import pinocchio as pin
import pytest
from reference_pinocchio import PinArm

from conftest import ARMS, random_states
from hic_sym import ArmModel, ArmParams
from hic_sym.arm.regressor import base_parameters, inertial_parameters, parameter_names, regressor, stacked

# Y pi and the model's ID (or Pinocchio's regressor) are double-precision evaluations of the same
# rigid-body sums with O(1) magnitudes and a few hundred operations: rounding is ~1e-15, 1e-10 leaves margin.
TOL = 1e-10

# an arm with everything the paper's lacks: gravity, angle offsets, a reversed axis, centres of mass
# off the links' lines and a base off the origin
ODD = ArmParams(**{**ArmParams.paper().as_dict(), "gravity": 9.81, "com_y": (0.01, -0.02, 0.03),
                   "q_offset": (0.1, -0.2, 0.3), "axis_sign": (1, -1, 1), "base": (0.1, 0.2)})
CASES = {**ARMS, "odd": ODD}


def _states(p, count, seed):
    q, dq = random_states(p, count, seed)
    return q, dq, np.random.default_rng(seed + 1).uniform(-3.0, 3.0, q.shape)


@pytest.mark.parametrize("name", sorted(CASES))
def test_regressor_is_the_models_inverse_dynamics(name):
    p = CASES[name]
    Y, model = regressor(p), ArmModel(p)
    fv, fc = np.linspace(0.1, 0.3, p.n), np.linspace(0.2, 0.5, p.n)
    pi = inertial_parameters(p, fv, fc)
    assert len(pi) == len(parameter_names(p.n)) == 6 * p.n
    for q, dq, ddq in zip(*_states(p, 10, seed=3)):
        tau = np.asarray(Y(q, dq, ddq)) @ pi
        friction = fv * dq + fc * np.tanh(dq / 0.01)
        np.testing.assert_allclose(tau, np.asarray(model.ID(q, dq, ddq)).ravel() + friction, atol=TOL, rtol=0)


@pytest.mark.parametrize("name", sorted(CASES))
def test_regressor_is_pinocchios(name):
    """Pinocchio's pi has 10 entries a body (m, m c, the inertia about the body's origin: xx, xy, yy,
    xz, yz, zz); ours are its entries 0, 1, 2 and 9, and the others do not act on a planar arm."""
    p = CASES[name]
    Y, ref = regressor(p, friction=False), PinArm(p)
    ours = np.ravel([[10 * k, 10 * k + 1, 10 * k + 2, 10 * k + 9] for k in range(p.n)])
    others = np.setdiff1d(np.arange(10 * p.n), ours)
    for q, dq, ddq in zip(*_states(p, 10, seed=5)):
        Yp = pin.computeJointTorqueRegressor(ref.model, ref.data, q, dq, ddq)
        np.testing.assert_allclose(np.asarray(Y(q, dq, ddq)), Yp[:, ours], atol=TOL, rtol=0)
        np.testing.assert_allclose(Yp[:, others], 0.0, atol=TOL)


def test_the_pinocchio_check_can_fail():
    """A wrong arm (link 2 longer) gives a regressor Pinocchio disagrees with."""
    p = ArmParams.paper()
    wrong = ArmParams(**{**p.as_dict(), "lengths": (0.25, 0.26, 0.1)})
    ref = PinArm(p)
    q, dq, ddq = (a[0] for a in _states(p, 1, seed=5))
    Yp = pin.computeJointTorqueRegressor(ref.model, ref.data, q, dq, ddq)[:, [0, 1, 2, 9, 10, 11, 12, 19, 20, 21, 22, 29]]
    assert np.abs(np.asarray(regressor(wrong, friction=False)(q, dq, ddq)) - Yp).max() > 1e-3


def test_the_papers_base_parameters_in_words():
    b = base_parameters(ArmParams.paper())
    # the textbook grouping of a horizontal planar arm: each mass folds into the links before it,
    # link 1 only turns about its joint (l1^2 = l2^2 = 0.0625, l2 = 0.25)
    assert b.words[:7] == ("Izz1 + 0.0625 m2 + 0.0625 m3", "mx2 + 0.25 m3", "my2", "Izz2 + 0.0625 m3",
                           "mx3", "my3", "Izz3")
    assert b.words[7:] == tuple(f"f{k}{j}" for k in "vc" for j in (1, 2, 3))
    assert b.unused == ("m1", "mx1", "my1")
    assert "beta1 = Izz1 + 0.0625 m2 + 0.0625 m3" in b.describe()


@pytest.mark.parametrize("name", sorted(CASES))
def test_base_parameter_count_is_the_numerical_rank(name):
    p = CASES[name]
    b = base_parameters(p)
    Y = regressor(p)
    W = stacked(Y, *_states(p, 100, seed=9))  # other states than base_parameters' own
    s = np.linalg.svd(W, compute_uv=False)
    # the singular values of a structurally rank-deficient W fall to rounding (~1e-15 s_max); the
    # smallest true one of these O(1) arms at random states stays above 1e-6 s_max
    assert b.count == int(np.sum(s > 1e-9 * s[0]))
    # and the base parameters reproduce the torques: Y pi = Y_b (E pi), to rounding (TOL's reason)
    pi = inertial_parameters(p, np.full(p.n, 0.2), np.full(p.n, 0.3))
    np.testing.assert_allclose(W[:, list(b.independent)] @ b.of(pi), W @ pi, atol=TOL, rtol=0)
    # 3 (n - 1) + 1 inertial combinations in a horizontal plane, 2 more (mx1, my1) under gravity, 2 n friction
    assert b.count == 5 * p.n - 2 + (2 if p.gravity else 0), b.describe()
