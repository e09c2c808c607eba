"""The regressor (tau = Y pi) against the model and Pinocchio, the base parameters, and the
estimator on simulated logs."""

import re
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from reference_pinocchio import PinArm

from conftest import ARMS, random_states
from hic_sym import ArmModel, ArmParams
from hic_sym.arm.regressor import (
    base_parameters,
    friction_parameters,
    inertial_parameters,
    parameter_names,
    regressor,
    stacked,
)
from hic_sym.studies.excite import condition_number, exciting_trajectory, write_trajectory
from hic_sym.studies.fourier import FourierTrajectory, synthetic_log
from hic_sym.studies.identify import Identification, consistent, identify
from hic_sym.studies.logs import Log, read_log

# Y pi and the model's ID (or Pinocchio's regressor) are double-precision evaluations of the same
# rigid-body sums with O(1) magnitudes and a few hundred operations: rounding is ~1e-15, 1e-10
# leaves margin.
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
        np.testing.assert_allclose(tau, np.asarray(model.ID(q, dq, ddq)).ravel() + friction,
                                   atol=TOL, rtol=0)


@pytest.mark.parametrize("name", sorted(CASES))
def test_regressor_is_pinocchios(name):
    """Pinocchio's pi has 10 entries a body (m, m c, the inertia about the body's origin: xx, xy,
    yy, xz, yz, zz); ours are its entries 0, 1, 2 and 9, and the others do not act on a planar
    arm."""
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
    Yp = pin.computeJointTorqueRegressor(ref.model, ref.data, q, dq, ddq)[:,
            [0, 1, 2, 9, 10, 11, 12, 19, 20, 21, 22, 29]]
    assert np.abs(np.asarray(regressor(wrong, friction=False)(q, dq, ddq)) - Yp).max() > 1e-3


def test_the_papers_base_parameters_in_words():
    b = base_parameters(ArmParams.paper())
    # the textbook grouping of a horizontal planar arm: each mass folds into the links before it,
    # link 1 only turns about its joint; the coefficients are the lengths' values (checked to 1e-9)
    assert b.words[:7] == ("Izz1 + l1^2 (m2 + m3)", "mx2 + l2 m3", "my2", "Izz2 + l2^2 m3", "mx3",
                           "my3", "Izz3")
    assert b.words[7:] == tuple(f"f{k}{j}" for k in "vc" for j in (1, 2, 3))
    assert b.unused == ("m1", "mx1", "my1")
    assert ("beta1 = Izz1 + l1^2 (m2 + m3)" in b.describe()
            and "l1 = 0.25, l2 = 0.25, l3 = 0.1 m" in b.describe())
    # under gravity the first link's first moments act too, and every mass beyond folds into them
    g = base_parameters(ARMS["rand4_g"], friction=False)
    assert g.words[:3] == ("mx1 + l1 (m2 + m3 + m4)", "my1",
                           "Izz1 + l1^2 (m2 + m3 + m4)") and g.unused == ("m1",)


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
    # 3 (n - 1) + 1 inertial combinations in a horizontal plane, 2 more (mx1, my1) under gravity, 2
    # n friction
    assert b.count == 5 * p.n - 2 + (2 if p.gravity else 0), b.describe()


# --- the estimator on simulated logs --------------------------------------------------------------

FV, FC = (0.05, 0.04, 0.02), (0.1, 0.08, 0.05)  # N m s/rad, N m: a small device's joints


def rough(p):
    """The arm with the joints' friction FV, FC (their first n): the device the logs come from."""
    return ArmParams(**{**p.as_dict(), "viscous_friction": FV[: p.n],
                        "coulomb_friction": FC[: p.n]})


Q_STEP = 2 * np.pi / 2**16  # a 16-bit encoder
NOISE = 0.05  # N m, the torque sensor's standard deviation


def trajectory(p, seed=0):
    rng = np.random.default_rng(seed)
    mid = 0.5 * (np.asarray(p.q_min) + np.asarray(p.q_max))
    return FourierTrajectory(10.0, tuple(mid), rng.uniform(-0.3, 0.3, (p.n, 5)),
                             rng.uniform(-0.3, 0.3, (p.n, 5)))


def test_noise_free_log_gives_the_truth():
    p = ArmParams.paper()
    log = synthetic_log(rough(p), trajectory(p), 30.0, 1000.0)
    ident = identify(p, log)
    truth = ident.base.of(friction_parameters(rough(p)))
    # what is left is the filter's and the centred differences' error on a 10 Hz band of a
    # trajectory with harmonics up to 0.5 Hz (measured ~1e-4 relative); 1e-3 of the largest
    # parameter bounds it
    np.testing.assert_allclose(ident.beta, truth, atol=1e-3 * np.abs(truth).max(), rtol=0)
    # the torque error on the log itself, raw torques (measured 4e-4 N m on joint 1, at the Coulomb
    # steps the filter smooths): a few times that
    assert ident.validate(log).max() < 2e-3


def test_noisy_log_is_noise_limited_and_within_three_sigma():
    p = ArmParams.paper()
    traj = trajectory(p)
    log = synthetic_log(rough(p), traj, 60.0, 1000.0, q_step=Q_STEP, tau_noise=NOISE, seed=1)
    val = synthetic_log(rough(p), traj, 20.0, 1000.0, q_step=Q_STEP, tau_noise=NOISE, seed=2)
    ident = identify(p, log)
    clean = identify(p, synthetic_log(rough(p), traj, 60.0, 1000.0))
    clean_val = synthetic_log(rough(p), traj, 20.0, 1000.0)
    rms, clean_rms = ident.validate(val), clean.validate(clean_val)
    # the bar: within 1.2 x the noise-free model's error plus the noise, this log's noise
    # (its sample RMS, 0.05 +- 0.4 %: NOISE itself would make the bar a coin toss)
    noise = np.sqrt(np.mean((val.tau - clean_val.tau) ** 2, axis=0))
    assert (rms < 1.2 * clean_rms + noise).all(), (rms, clean_rms, noise)
    z = (ident.beta - ident.base.of(friction_parameters(rough(p)))) / ident.std
    # 13 z-scores, about standard normal if the standard deviations are honest (over 8 seeds the
    # RMS z was 1.11, the largest 3.4): this seed's are all within 3 (measured max 2.6)
    assert np.abs(z).max() < 3.0, np.round(z, 2)
    assert 0.5 < np.sqrt(np.mean(z**2)) < 2.0, np.round(z, 2)  # neither over- nor under-confident
    assert "| beta1 | Izz1 + l1^2 (m2 + m3) |" in ident.table()


def test_a_wrong_model_fails_validation():
    """The check can fail: the paper's CAD values (no friction) predict the log's torques far
    worse."""
    p = ArmParams.paper()
    log = synthetic_log(rough(p), trajectory(p), 20.0, 1000.0)
    ident = identify(p, log)
    cad = Identification(**{**ident.__dict__, "beta": ident.base.of(friction_parameters(p)) * 1.3})
    assert (cad.validate(log) > 10 * ident.validate(log)).all()


def test_a_log_that_does_not_move_a_joint_is_not_exciting():
    p = ArmParams.paper()
    traj = trajectory(p)
    still = FourierTrajectory(traj.period, traj.q0, traj.a * [[1], [1], [0]],
                              traj.b * [[1], [1], [0]])
    # joint 3's friction is lost; link 3's inertials are not: joint 3's torque still measures them
    with pytest.raises(ValueError,
                       match=r"^log: not exciting enough: these parameters cannot "
                             r"be identified: fv3; fc3$"):
        identify(p, synthetic_log(rough(p), still, 20.0, 1000.0))


def test_log_csv_round_trip_and_bad_logs(tmp_path):
    p = ArmParams.paper()
    log = synthetic_log(rough(p), trajectory(p), 2.0, 100.0)
    path = tmp_path / "log.csv"
    log.to_csv(path)
    back = read_log(path, 3)
    np.testing.assert_array_equal(back.q, log.q)  # %.17g round-trips doubles exactly
    text = path.read_text()
    with pytest.raises(ValueError,
                       match=r"^log: the columns must include t,q1,q2,q3,tau1,tau2,tau3 \(a "
                             r"3-joint arm\); missing q3, tau3 in t,q1,q2,tau1,tau2$"):
        read_log("t,q1,q2,tau1,tau2\n0,1,2,3,4\n", 3)
    lines = text.splitlines()
    lines[5] = ",".join(["nan"] + lines[5].split(",")[1:])
    with pytest.raises(ValueError, match=r"^log: row 5 holds a NaN"):
        read_log("\n".join(lines) + "\n", 3)
    lines = text.splitlines()
    del lines[7]
    with pytest.raises(ValueError,
                       match=r"^log: t is not at a fixed rate: row \d+ \(t = [0-9.]+ s\) is "
                             r"[0-9.e-]+ s off the grid of step [0-9.]+ s \(a "
                             r"dropped or repeated sample\?\)$"):
        read_log("\n".join(lines) + "\n", 3)
    # a device's timestamps to microseconds (a 300 Hz log): on the grid to far less than 1 % of a
    # step
    rounded = Log(np.round(np.arange(600) / 300.0, 6), log.q[:1].repeat(600, 0),
                  log.tau[:1].repeat(600, 0))
    assert rounded.dt == pytest.approx(1 / 300.0, rel=1e-6)
    with pytest.raises(ValueError, match=r"^log: t does not increase"):
        read_log("\n".join([lines[0]] + lines[1:][::-1]) + "\n", 3)
    with pytest.raises(ValueError, match=r"^log: no data rows after the header$"):
        read_log(lines[0] + "\n", 3)
    still = Log(log.t, log.q[:1].repeat(len(log.t), 0), log.tau)
    with pytest.raises(ValueError, match=r"^log: not exciting enough: no joint moves"):
        identify(p, still)
    with pytest.raises(ValueError, match=r"^log: 3 joints, the arm has 2"):
        identify(ARMS["rand2"], log)
    with pytest.raises(ValueError, match=r"^cutoff must be in \(0, 50\) Hz"):
        identify(p, log, cutoff=60.0)


# --- the exciting trajectory
# ------------------------------------------------------------------------

def test_exciting_trajectory_is_better_conditioned_and_inside_the_limits(tmp_path):
    p = ArmParams.paper()
    traj = exciting_trajectory(p, max_iter=20, samples=60, seed=0)  # 20 iterations: ~1.5 s
    # IPOPT's result against the hand-made random trajectory of the tests above (cond 31.4): the
    # optimum measured 4.8 (60 iterations, at rest at t = 0), 5.3 after 20; below 10 says the
    # optimiser did its job
    assert condition_number(p, traj, samples=400) < 10.0 < condition_number(p, trajectory(p),
            samples=400)
    q, dq, ddq = traj(np.linspace(0.0, traj.period, 4001))
    assert (q >= np.asarray(p.q_min)).all() and (q <= np.asarray(p.q_max)).all()
    # IPOPT holds the rate limits at its 60 samples (tol 1e-4); between them a few % more is
    # possible
    assert np.abs(dq).max() < 2.0 * 1.05 and np.abs(ddq).max() < 5.0 * 1.05
    write_trajectory(p, traj, tmp_path / "qd.csv", rate=100.0)
    data = np.loadtxt(tmp_path / "qd.csv", delimiter=",", skiprows=1)
    assert data.shape == (1000, 4)
    np.testing.assert_allclose(data[:, 1:], traj(data[:, 0])[0], rtol=0, atol=1e-15)  # %.17g: exact
    # and it identifies: a noisy log of it, 30 s, within 3 sigma of the truth (z-scores, as above)
    ident = identify(p, synthetic_log(rough(p), traj, 30.0, 1000.0, q_step=Q_STEP, tau_noise=NOISE,
                                      seed=3))
    z = (ident.beta - ident.base.of(friction_parameters(rough(p)))) / ident.std
    assert np.abs(z).max() < 3.0, np.round(z, 2)


def test_a_trajectory_outside_the_limits_is_refused(tmp_path):
    p = ArmParams.paper()
    traj = trajectory(p)
    wide = FourierTrajectory(traj.period, traj.q0, 3 * traj.a, 3 * traj.b)
    with pytest.raises(ValueError,
                       match=r"^trajectory leaves the joint limits: q\d = "
                             r"-?[\d.]+ rad at t = [\d.]+ s"):
        write_trajectory(p, wide, tmp_path / "qd.csv")
    assert not (tmp_path / "qd.csv").exists()


# --- physically consistent parameters, the command line
# --------------------------------------------

def cad_arm(p):
    """The paper's arm as a CAD model that is wrong: masses and inertias 25-35 % off."""
    return ArmParams(**{**p.as_dict(), "masses": tuple(np.multiply(p.masses, (1.3, 0.7, 1.25))),
                        "inertias": tuple(np.multiply(p.inertias, (0.75, 1.35, 0.7)))})


def test_consistent_parameters_fit_the_truths_base_parameters():
    truth = ArmParams.paper()
    cad = cad_arm(truth)
    ident = identify(cad, synthetic_log(rough(truth), trajectory(truth), 30.0, 1000.0))
    arm = consistent(ident, cad)
    b_true = ident.base.of(friction_parameters(rough(truth)))
    b_cad = ident.base.of(friction_parameters(cad))
    b_arm = ident.base.of(friction_parameters(arm))
    scale = np.abs(b_true).max()
    assert np.abs(b_cad - b_true).max() > 0.1 * scale  # the check can fail: the CAD's are 10 %+ off
    # the noise-free identification's own error (1e-3 of the largest, test above) bounds this one
    np.testing.assert_allclose(b_arm, b_true, atol=1e-3 * scale, rtol=0)
    assert min(arm.masses) > 0 and min(arm.inertias) >= 0
    assert min(arm.viscous_friction + arm.coulomb_friction) >= 0
    assert arm.lengths == truth.lengths and arm.q_min == truth.q_min


def test_identify_command_writes_urdf_and_report(tmp_path, capsys):
    from hic_sym.cli import main

    truth = ArmParams.paper()
    (tmp_path / "cad.urdf").write_text(cad_arm(truth).to_urdf())
    traj = trajectory(truth)
    synthetic_log(rough(truth), traj, 30.0, 1000.0, q_step=Q_STEP, tau_noise=NOISE,
                  seed=1).to_csv(tmp_path / "a.csv")
    synthetic_log(rough(truth), traj, 10.0, 1000.0, q_step=Q_STEP, tau_noise=NOISE,
                  seed=2).to_csv(tmp_path / "b.csv")
    out = tmp_path / "out"
    argv = ["identify", str(tmp_path / "a.csv"), "--urdf", str(tmp_path / "cad.urdf"), "--validate",
            str(tmp_path / "b.csv"), "--out", str(out), "--quiet"]
    assert main(argv) == 0
    assert "identified 13 base parameters" in capsys.readouterr().out
    assert sorted(f.name for f in out.iterdir()) == ["identified.urdf", "report.md", "torques.png"]
    page = (out / "report.md").read_text()
    assert "| beta1 | Izz1 + l1^2 (m2 + m3) |" in page and "| b.csv (validation) |" in page
    # the figure's caption says what it shows: which log, which window of it
    assert (
        "Measured and predicted torques of b.csv (validation), t = 0.2 to 9.8 s of the log's 0 to "
        "10 s (less the filter's edges).") in page
    text = (out / "identified.urdf").read_text()
    assert text.count("<dynamics damping=") == 3
    back = ArmParams.from_urdf(text, gravity=0.0, friction=True)
    assert back.lengths == truth.lengths and min(back.masses) > 0
    # the friction read back is the identified one: within 3 sigma of the truth's (the report's
    # table)
    assert np.allclose(back.coulomb_friction, FC, rtol=0.05) and np.allclose(back.viscous_friction,
            FV, rtol=0.2)
    assert ArmParams.from_urdf(text, gravity=0.0).has_friction is False  # off unless asked for
    # bad input: one line naming the problem, nothing written
    (tmp_path / "bad.csv").write_text("t,q1,q2,tau1,tau2\n0,0,0,0,0\n")
    assert main(["identify", str(tmp_path / "bad.csv"), "--out", str(tmp_path / "none"),
                 "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(
        f"hic-sym: error: {tmp_path / 'bad.csv'}: log: the columns must include "
        f"t,q1,q2,q3,tau1,tau2,tau3")
    assert err.count("\n") == 1  # one line, naming the file
    assert not (tmp_path / "none").exists()


@pytest.mark.parametrize("name", ["rand2_g", "odd"])
def test_gravity_and_odd_arms_are_identified(name):
    """Under gravity the first link's first moments are identified too; the odd arm adds offsets, a
    reversed axis, centres of mass off the lines and a base (noise-free logs: the truth to 1e-3)."""
    p = CASES[name]
    ident = identify(p, synthetic_log(rough(p), trajectory(p), 30.0, 1000.0))
    truth = ident.base.of(friction_parameters(rough(p)))
    # gravity: mx1 acts, the masses beyond fold into it
    assert ident.base.words[0].startswith("mx1 + l1")
    # the same error budget as the paper's arm's noise-free test above (filter and differences)
    np.testing.assert_allclose(ident.beta, truth, atol=1e-3 * np.abs(truth).max(), rtol=0)


# --- the base parameters' labels, a chain without a hand frame, the figure's window
# ------------------

# l = 1 m: l and l^2 one value
UNIT = ArmParams(**{**ArmParams.paper().as_dict(), "lengths": (1.0, 1.0, 0.1)})


def label_value(words: str, names, pi, lengths) -> float:
    """A label (``Izz1 + l1^2 (m2 + m3)``, ``mx1 - 0.25 m2``) evaluated: each name its pi entry, l_k
    link k's length, a coefficient before a name or a parenthesis multiplying it."""
    env = {**dict(zip(names, pi)), **{f"l{k + 1}": v for k, v in enumerate(lengths)}}
    expr = re.sub(r"(?<![\w.])(l\d+(?:\*\*2)?|\d[\d.]*(?:e[+-]?\d+)?)\s+(?=[(A-Za-z])", r"\1*",
                  words.replace("^", "**"))
    return float(eval(expr, {"__builtins__": {}}, env))


@pytest.mark.parametrize("name", ["paper", "unit", "unit_g", "rand2_g", "rand4", "odd"])
def test_every_base_parameter_label_is_its_combination(name):
    """Each label of the report, read as a formula on random parameters, is the base parameter's
    value E pi: the words say what the regressor combines (a 1 m link once read Izz1 + l1 m2)."""
    p = {**CASES, "unit": UNIT, "unit_g": ArmParams(**{**UNIT.as_dict(), "gravity": 9.81})}[name]
    b = base_parameters(p)
    pi = np.random.default_rng(4).uniform(0.5, 2.0, len(b.names))
    for words, value in zip(b.words, b.of(pi)):
        # a length named in the words is exact; a coefficient printed as a number has 6 figures
        tol = 1e-12 if not re.search(r"\d\.\d|\de", words.split(" ", 1)[-1]) else 1e-5
        assert label_value(words, b.names, pi, b.lengths) == pytest.approx(value, rel=tol,
                abs=tol), words
    assert base_parameters(UNIT).words[0] == "Izz1 + l1^2 (m2 + m3)"


def test_identify_reads_a_chain_without_a_hand_frame(tmp_path, capsys):
    """Drake's 3-link arm has no hand frame: simulate needs --tip-offset, identify does not (the
    torques do not depend on the hand point); a log with the hand's force does need it."""
    from hic_sym.arm.urdf import NO_HAND
    from hic_sym.cli import main

    urdf = Path(__file__).parent / "data" / "three_dof_robot.urdf"
    truth = rough(ArmParams.from_urdf(urdf, tip_offset=(0.0, 0.0, 0.6)))
    with pytest.raises(ValueError, match="there is no hand frame; give tip_offset"):
        ArmParams.from_urdf(urdf)
    placeholder = ArmParams.from_urdf(urdf, hand=False)
    assert any(n.startswith(NO_HAND) for n in placeholder.notes)
    traj = trajectory(truth)
    log = synthetic_log(truth, traj, 30.0, 1000.0)
    val = synthetic_log(truth, traj, 10.0, 1000.0)
    synthetic_log(truth, traj, 30.0, 1000.0, q_step=Q_STEP, tau_noise=NOISE,
                  seed=1).to_csv(tmp_path / "a.csv")
    # the placeholder turns link 3's frame (its x along the placeholder, not the true hand): mx3 and
    # my3 are rotated, the torques the fit predicts are the same, to rounding (1e-12 of ~10 N m)
    rms = identify(placeholder, log).validate(val)
    np.testing.assert_allclose(rms, identify(truth, log).validate(val), rtol=1e-6, atol=1e-12)
    # and small: the noise-free filter's error
    assert (rms < 1e-3 * np.sqrt(np.mean(val.tau**2, axis=0))).all()
    argv = ["identify", str(tmp_path / "a.csv"), "--urdf", str(urdf), "--out",
            str(tmp_path / "out"), "--quiet"]
    assert main(argv) == 0
    # 5 n - 2, and under gravity mx1, my1
    assert "identified 15 base parameters" in capsys.readouterr().out
    assert (f"The arm's reader noted: gravity 9.81 m/s^2 along the plane's -y: the arm's plane is "
            f"vertical; {NO_HAND}" in (tmp_path / "out" / "report.md").read_text())
    Log(log.t, log.q, log.tau, F_e=np.zeros((log.t.size, 2))).to_csv(tmp_path / "f.csv")
    argv[1] = str(tmp_path / "f.csv")
    assert main(argv[:-2] + [str(tmp_path / "none"), "--quiet"]) == 2
    assert ("the log has the hand's force, whose torques need the hand point"
            in capsys.readouterr().err)


def test_the_torque_figure_says_its_window():
    """A 30-s log's figure shows its first 10 s past the filter's edge, and says so."""
    from hic_sym.viz.plots import torque_figure, torque_window

    p = ArmParams.paper()
    log = synthetic_log(rough(p), trajectory(p), 30.0, 1000.0)
    ident = identify(p, log)
    fig = torque_figure(ident, log, name="a.csv")
    title = fig.axes[0].get_title()
    assert title == ("a.csv: t = 0.2 to 10.2 s of the log's 0 to 30 s "
                     "(its first 10 s past the filter's edge)"), title
    x = fig.axes[0].lines[0].get_xdata()
    # what it says is what it shows
    assert x[0] == pytest.approx(0.2) and x[-1] == pytest.approx(10.2, abs=2e-3)
    short = synthetic_log(rough(p), trajectory(p), 4.0, 1000.0)
    assert (torque_window(ident, short)[1]
            == "t = 0.2 to 3.8 s of the log's 0 to 4 s (less the filter's edges)")
