"""A public arm's URDF, end to end: Drake's 3-link arm (tests/data/three_dof_robot.urdf, a vertical
arm with a base offset and no hand frame) loaded as published, simulated, and tuned."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

import hic_sym
from hic_sym import ArmParams, Reference, Scenario
from hic_sym.sim.environment import FREE_SPACE

pytestmark = pytest.mark.skipif(importlib.util.find_spec("yourdfpy") is None,
                                reason="the urdf extra is not installed")

DATA = Path(__file__).resolve().parent / "data"
ROOT = DATA.parents[1]


def drake_arm():
    return ArmParams.from_urdf(DATA / "three_dof_robot.urdf", tip_offset=(0.0, 0.0, 0.6))


def drake_circle(P):
    """A 10-cm circle from a bent pose, in free space (the arm stands up: gravity acts on every
    link)."""
    q0 = np.radians([-30.0, 40.0, 40.0])
    x0 = np.array(hic_sym.ArmModel(P).fk(q0)).ravel()
    return Scenario("ic", (1.0, 1.0), FREE_SPACE, Reference(c=tuple(x0 - [0.1, 0.0]), a=(0.1, 0.0),
                                                            b=(0.0, 0.1)),
                    q0=tuple(q0), dq0=(0.0,) * P.n)


@pytest.mark.slow
def test_tuning_converges_on_the_public_three_link_arm():
    """From W_v = 0.1, IPOPT converges (Solve_Succeeded) in well under its 100 iterations and lowers
    the cost, with the file's effort (30 N m) as the torque limit, never reached (the arm holds
    itself up with about a third of it)."""
    P = drake_arm()
    assert P.tau_max == (30.0,) * 3
    sc = drake_circle(P)
    t = hic_sym.tune(sc, True, free="W_v,B_d,K_d", ctrl=P, W_v=(0.1,) * P.n)
    assert t.success and t.status == "Solve_Succeeded", t.status
    assert t.iterations < 50  # 13 iterations on this session's machine; deterministic up to BLAS
    assert t.cost_after < 0.2 * t.cost_before  # measured 2.8e-5 from 3.5e-4
    assert t.metrics_after["peak_torque_Nm"] < 30.0  # 11.0 N m measured
    r = hic_sym.simulate(sc, ctrl=P, **t.overrides)
    assert np.abs(r.tau).max() < 30.0 and not r.diverged


def test_two_dof_hic_runs_the_circle_and_wall_study_on_a_public_urdf():
    """The paper-style HIC study (position in X on a 3-cm cosine, force in Y against a wall at the
    start's height, F_d = -10 + 2.5 sin(pi t / 2) N, K_e = 1e4 N/m, 4 s at 1 ms) on
    example-robot-data's double pendulum, a SolidWorks export loaded as published (its 0/0 limits
    given, and the hand 0.2 m up link2, where the file has none). Non-redundant HIC (n = 2), gravity
    from the URDF's world. Measured: 0.31 mm tracking, 0.33 N RMS force error from 0.5 s; bounds 1
    mm and 1 N leave room for another BLAS, not for a loop that stops tracking (the same run with
    W_v = 20 lags by millimetres)."""
    from hic_sym.sim.environment import WallParams
    from hic_sym.studies import analysis

    P = ArmParams.from_urdf(DATA / "double_pendulum.urdf", tip_offset=(0.0, 0.0, 0.2),
                            joint_limits={"joint1": (-3.0, 3.0), "joint2": (-3.0, 3.0)})
    assert P.n == 2 and P.gravity == 9.81
    q0 = (-0.8, 1.6)
    x0 = np.array(hic_sym.ArmModel(P).fk(q0)).ravel()
    wall = WallParams(y_wall=float(x0[1]), K_e=1.0e4, B_e=0.0)
    ref = Reference(c=(x0[0] - 0.03, x0[1]), a=(0.03, 0.0), c_F=(0.0, -10.0), b_F=(0.0, 2.5))
    r = hic_sym.simulate(Scenario("hic", (1.0, 0.0), wall, ref, jla=False, q0=q0, dq0=(0.0, 0.0)),
                         ctrl=P,
                         W_v=(0.1, 0.1))
    assert r.backend == "compiled" and r.diverged is None
    assert analysis.max_tracking_error(r) < 1e-3
    assert analysis.rms_force_error(r) < 1.0
    assert not r.fault.any() and analysis.worst_excursion(r) == 0.0


def test_a_sweep_runs_on_a_two_dof_urdf_arm(tmp_path):
    """The sweep on the double pendulum (n = 2, from its URDF): a spec naming the arm and a scenario
    file (a 3-cm line along a wall at the start's height, F_d = -10 N), a grid over the wall's
    stiffness. Each row's metrics are those of simulate called directly with the same inputs
    (rel 1e-12: the same run, the metric's sums in another order)."""
    pytest.importorskip("pyarrow")
    from hic_sym.studies import sweep

    P = ArmParams.from_urdf(DATA / "double_pendulum.urdf", tip_offset=(0.0, 0.0, 0.2),
                            joint_limits={"joint1": (-3.0, 3.0), "joint2": (-3.0, 3.0)})
    q0 = (-0.8, 1.6)
    x0 = [float(v) for v in np.array(hic_sym.ArmModel(P).fk(q0)).ravel()]
    file = tmp_path / "press.toml"
    file.write_text(f"q0 = [{q0[0]}, {q0[1]}]\nS = [1, 0]\nF_d = [0, -10]\nT = 2.0\njla = false\n"
                    f"[reference]\nkind = \"line\"\nstart = [{x0[0]!r}, {x0[1]!r}]\nend = "
                    f"[{x0[0] - 0.03!r}, {x0[1]!r}]\n"
                    f"period = 2.0\n[wall]\nposition = [0, {x0[1]!r}]\nnormal = [0, 1]\nstiffness "
                    f"= 1e4\ndamping = 0\n")
    spec = sweep.load_spec({"scenario_file": str(file), "jla": False, "arm": P.as_dict(),
                            "fixed": {"W_v": 0.1}, "grid": {"K_e": [5e3, 2e4]}})
    sweep.sweep(spec, tmp_path / "r.parquet")
    table = sweep.read_results(tmp_path / "r.parquet")
    from hic_sym.sim.scenario_file import load_scenario_file
    from hic_sym.studies import analysis

    sc = load_scenario_file(file)
    for i, K_e in enumerate((5e3, 2e4)):
        r = hic_sym.simulate(sc, jla=False, ctrl=P, W_v=(0.1, 0.1), K_e=K_e)
        assert table["tracking_mm"][i] == pytest.approx(analysis.max_tracking_error(r) * 1e3,
                                                        rel=1e-12)
        assert table["force_err_N"][i] == pytest.approx(analysis.rms_force_error(r), rel=1e-12)
        # a sane press on both walls (measured in the run above)
        assert table["force_err_N"][i] < 1.0


@pytest.mark.slow
def test_cli_simulate_with_the_gains_tune_wrote_reproduces_its_metrics(tmp_path, capsys):
    """The bar of issue 28: ``hic-sym tune --urdf ... --scenario-file ...`` on the public 3-link
    arm, with a gain held fixed (--gain B_d=150), then ``hic-sym simulate`` with the same arm, the
    same file and ``--gains gains.json``: the run tune reported. Its metrics, recomputed from the
    CSV, equal those gains.json records (rel 1e-6: the same compiled run; the CSV's digits and a
    sub-mm difference of positions near 2 m lose the rest)."""
    import json

    from hic_sym.cli import main

    P = drake_arm()
    sc = drake_circle(P)
    file = tmp_path / "circle.toml"
    c = [float(v) for v in sc.ref.c]
    file.write_text(
        f"q0 = {[float(v) for v in sc.q0]}\nS = [1, 1]\nT = 4.0\njla = "
        f"true\n[reference]\nkind = \"circle\"\ncentre = {c}\nradius = 0.1\nperiod = 4.0\n")
    urdf = ["--urdf", str(DATA / "three_dof_robot.urdf"), "--tip-offset", "0,0,0.6",
            "--scenario-file", str(file)]
    assert main(["--quiet", "tune", *urdf, "--free", "W_v,K_d", "--nominal", "--gain", "W_v=0.1",
                 "--gain", "B_d=150",
                 "--out", str(tmp_path / "tuned")]) == 0
    saved = json.loads((tmp_path / "tuned" / "gains.json").read_text())
    # the held gain is in the file: it alone replays the run
    assert saved["overrides"]["B_d"] == [150.0, 150.0]
    out = tmp_path / "replay.csv"
    assert main(["--quiet", "simulate", *urdf, "--gains", str(tmp_path / "tuned" / "gains.json"),
                 "--out", str(out)]) == 0
    capsys.readouterr()
    data = np.genfromtxt(out, delimiter=",", names=True)
    err = np.hypot(data["x"] - data["xd"], data["y"] - data["yd"]).max() * 1e3
    assert err == pytest.approx(saved["metrics_after"]["tracking_mm"], rel=1e-6)


def test_cli_sweep_takes_the_urdf_arm_and_outputs_refuse_what_is_in_the_way(tmp_path, capsys):
    """``hic-sym sweep SPEC --urdf`` checks the spec's runs with the URDF's arm (a 2-joint arm; it
    was checked against the paper's 3 joints first), and an output whose name is taken by a folder
    (or a file, for a folder output) is one line before any work, leaving nothing behind."""
    pytest.importorskip("pyarrow")
    from hic_sym.cli import main

    spec = tmp_path / "press.toml"
    spec.write_text(
        f'scenario_file = "{ROOT / "examples" / "double_pendulum_press.toml"}"\njla = false\n'
        "[grid]\nK_e = [5e3, 2e4]\n")
    arm = ["--urdf", str(DATA / "double_pendulum.urdf"), "--tip-offset", "0,0,0.2",
           "--joint-limit", "joint1=-3:3",
           "--joint-limit", "joint2=-3:3", "--gain", "W_v=0.1"]
    assert main(["--quiet", "sweep", str(spec), *arm, "--out", str(tmp_path / "r.parquet")]) == 0
    (tmp_path / "adir").mkdir()
    (tmp_path / "afile").write_text("x")
    before = sorted(p.name for p in tmp_path.iterdir())
    capsys.readouterr()
    assert main(["simulate", *arm, "--scenario-file", str(
        ROOT / "examples" / "double_pendulum_press.toml"),
                 "--out", str(tmp_path / "adir")]) == 2
    assert "it is a folder" in capsys.readouterr().err
    assert main(["export", "c", *arm, "--out", str(tmp_path / "afile")]) == 2
    assert "a file of that name is in the way" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # no partial files
