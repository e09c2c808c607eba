"""Joint friction as part of the arm: the model (ID, bias, fd), the regressor, the closed loop (the
plant's friction, the inner loop's compensation), and an identified arm in the loop."""

import casadi as ca
import numpy as np
import pytest

from conftest import random_states
from hic_sym import ArmModel, ArmParams, simulate
from hic_sym.arm.params import FRICTION_EPS
from hic_sym.arm.regressor import friction_parameters, regressor
from hic_sym.studies.analysis import max_tracking_error
from hic_sym.studies.fourier import FourierTrajectory, synthetic_log
from hic_sym.studies.identify import consistent, identify

PAPER = ArmParams.paper()
FV, FC = (0.5, 0.4, 0.2), (1.0, 0.8, 0.5)  # N m s/rad, N m: a geared joint's (large, to be seen)
FRICTION = ArmParams(**{**PAPER.as_dict(), "viscous_friction": FV, "coulomb_friction": FC})
# double-precision evaluations of the same sums (O(1) values, ~100 operations): rounding ~1e-15
TOL = 1e-10


def test_friction_fields_are_checked_and_off_by_default():
    assert not PAPER.has_friction and "viscous_friction" not in PAPER.as_dict()
    # zeros are no friction
    assert ArmParams(**PAPER.as_dict(), viscous_friction=(0, 0, 0)) == PAPER
    assert ArmParams(**FRICTION.as_dict()) == FRICTION and FRICTION.has_friction
    with pytest.raises(ValueError, match=r"^coulomb_friction\[1\] must be non-negative, got -0.1$"):
        ArmParams(**PAPER.as_dict(), coulomb_friction=(0.1, -0.1, 0))
    with pytest.raises(ValueError, match=r"^viscous_friction must have 3 entries, got 2"):
        ArmParams(**PAPER.as_dict(), viscous_friction=(0.1, 0.1))


def _count_tanh(f: ca.Function) -> int:
    return sum(f.instruction_id(k) == ca.OP_TANH for k in range(f.n_instructions()))


def test_friction_in_id_bias_and_fd():
    plain, fric = ArmModel(PAPER), ArmModel(FRICTION)
    # no friction, no term: the paper's graphs have no tanh; the friction arm's ID has one a joint
    assert _count_tanh(plain.ID) == _count_tanh(plain.fd) == 0 and _count_tanh(fric.ID) == 3
    Y = regressor(FRICTION)
    q, dq = random_states(PAPER, 10, seed=7)
    for qi, dqi, ddq in zip(q, dq, np.random.default_rng(8).uniform(-3, 3, q.shape)):
        tau_f = np.asarray(FV) * dqi + np.asarray(FC) * np.tanh(dqi / FRICTION_EPS)
        tau = np.asarray(fric.ID(qi, dqi, ddq)).ravel()
        np.testing.assert_allclose(tau, np.asarray(plain.ID(qi, dqi, ddq)).ravel() + tau_f,
                                   atol=TOL, rtol=0)
        np.testing.assert_allclose(np.asarray(fric.bias(qi, dqi)).ravel(),
                                   np.asarray(fric.ID(qi, dqi, 0 * ddq)).ravel(), atol=TOL, rtol=0)
        np.testing.assert_allclose(np.asarray(fric.fd(qi, dqi, tau, np.zeros(2))).ravel(), ddq,
                                   atol=TOL, rtol=0)
        np.testing.assert_allclose(np.asarray(Y(qi, dqi, ddq)) @ friction_parameters(FRICTION),
                                   tau, atol=TOL, rtol=0)


def test_the_inner_loop_compensates_the_plants_friction():
    # the IC scenario, 1 s, interpreted (0.1 s a run)
    free = max_tracking_error(simulate("ic", backend="interpreted", T=1.0))
    uncompensated = max_tracking_error(simulate("ic", backend="interpreted", T=1.0, plant=FRICTION))
    compensated = max_tracking_error(simulate("ic", backend="interpreted", T=1.0, plant=FRICTION,
                                              ctrl=FRICTION))
    assert uncompensated > 2 * free  # measured 0.079 m against 0.031 m: the check can fail
    # the same model on both sides cancels the friction exactly (ddq = ddq_cmd): rounding only
    assert compensated == pytest.approx(free, rel=1e-9)


def test_an_identified_arm_tracks_like_the_truth():
    """The device of notebook 09 in small: a CAD model 25-35 % off and no friction, the true
    plant with friction; identified from a noisy log, the arm in the inner loop tracks as the
    truth does."""
    truth = FRICTION
    cad = ArmParams(**{**PAPER.as_dict(), "masses": tuple(
        np.multiply(PAPER.masses, (1.3, 0.7, 1.25))),
                       "inertias": tuple(np.multiply(PAPER.inertias, (0.75, 1.35, 0.7)))})
    rng = np.random.default_rng(0)
    mid = 0.5 * (np.asarray(PAPER.q_min) + np.asarray(PAPER.q_max))
    traj = FourierTrajectory(10.0, tuple(mid), rng.uniform(-0.3, 0.3, (3, 5)),
                             rng.uniform(-0.3, 0.3, (3, 5)))
    log = synthetic_log(truth, traj, 30.0, 1000.0, q_step=2 * np.pi / 2**16, tau_noise=0.05, seed=1)
    ident = consistent(identify(cad, log), cad)

    def err(ctrl):
        return max_tracking_error(simulate("ic", backend="interpreted", T=1.0, plant=truth,
                                           ctrl=ctrl))

    e_cad, e_ident, e_truth = err(cad), err(ident), err(truth)
    assert e_cad > 1.5 * e_truth  # the CAD model is clearly worse (the check can fail)
    assert e_ident < 1.1 * e_truth  # the bar: within 10 % of the true model's


def test_urdf_friction_is_read_only_when_asked(tmp_path):
    from hic_sym.cli import parser
    from hic_sym.codegen.float32 import to_float32
    from hic_sym.options import arm_from_args

    path = tmp_path / "arm.urdf"
    path.write_text(FRICTION.to_urdf())
    with_f = arm_from_args(parser().parse_args(["simulate", "--urdf", str(path), "--friction",
                                                "--out", "x.csv"]))
    without = arm_from_args(parser().parse_args(["simulate", "--urdf", str(path), "--out",
                                                 "x.csv"]))
    assert with_f == FRICTION and without == PAPER  # the URDF round trip is exact (repr floats)
    with pytest.raises(ValueError, match=r"^--friction needs --urdf"):
        arm_from_args(parser().parse_args(["simulate", "--friction", "--out", "x.csv"]))
    # the device build's Coulomb term
    assert to_float32("y = tanh(x) + tan(x);") == "y = tanhf(x) + tanf(x);"
