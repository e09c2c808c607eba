import csv
import re
import subprocess
import sys
from pathlib import Path

import pytest

from hic_sym.cli import main
from hic_sym.control.tick import TICK_INPUTS


def test_simulate_writes_csv(tmp_path, capsys):
    out = tmp_path / "r.csv"
    # T = 0.6: the force metric (from t = 0.5 s, where T must be later) has a window
    assert main(["simulate", "--scenario", "hic", "--T", "0.6", "--out", str(out), "--plot",
                 str(tmp_path / "r.png")]) == 0
    printed = capsys.readouterr().out
    assert "max |S(x - x_d)|" in printed and "RMS |(I - S)(F_e - F_d)| from t = 0.5 s" in printed
    rows = list(csv.reader(out.open()))
    assert rows[0] == ["t", "q1", "q2", "q3", "dq1", "dq2", "dq3", "x", "y", "xd", "yd", "Fx",
                       "Fy", "Fdx",
                       "Fdy", "tau1", "tau2", "tau3"]
    assert len(rows) == 1 + 601  # header, then t = 0 .. T every h
    assert float(rows[1][0]) == 0.0 and float(rows[-1][0]) == pytest.approx(0.6)
    assert (tmp_path / "r.png").stat().st_size > 10_000


@pytest.mark.parametrize(
    "args, needle",
    [
        (["simulate", "--scenario", "walk", "--out", "x.csv"], "invalid choice"),
        (["simulate", "--scenario", "ic", "--h", "0", "--out", "x.csv"], "h must be positive"),
        (["simulate", "--scenario", "ic", "--h=-1e-3", "--out", "x.csv"], "h must be positive"),
        (["simulate", "--scenario", "ic", "--T", "inf", "--out", "x.csv"], "T must be finite"),
        (["simulate", "--scenario", "ic", "--out", "/nonexistent-dir/x.csv"], "cannot write"),
    ],
)
def test_bad_arguments_one_line_no_traceback(args, needle, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "hic_sym.cli", *args], capture_output=True,
                          text=True,
                          cwd=tmp_path)
    assert proc.returncode != 0
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr


def test_reproduce_writes_four_csv_and_png(tmp_path, capsys):
    import re

    import numpy as np

    assert main(["reproduce", "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    for label in ("ic_jla", "ic_nojla", "hic_jla", "hic_nojla"):
        rows = list(csv.reader((tmp_path / f"{label}.csv").open()))
        assert len(rows) == 1 + 4001
        assert (tmp_path / f"{label}.png").stat().st_size > 10_000
        # the printed tracking error is the package's one metric, named, recomputed here from the
        # CSV: the Euclidean norm of x - x_d on the position-controlled axes (both for IC, X for
        # HIC)
        col = {k: i for i, k in enumerate(rows[0])}
        data = np.array(rows[1:], dtype=float)
        e = data[:, [col["x"], col["y"]]] - data[:, [col["xd"], col["yd"]]]
        axes = [0, 1] if label.startswith("ic") else [0]
        expected = np.linalg.norm(e[:, axes], axis=1).max() * 1e3
        got = float(re.search(rf"^{label}: max \|S\(x - x_d\)\| ([0-9.]+) mm", printed,
                              re.M).group(1))
        # printed to 0.1 mm; the CSV holds 10 digits
        assert got == pytest.approx(expected, abs=0.05)
        # the force metric likewise, for the HIC runs: RMS of F_e,y - F_d,y from t = 0.5 s
        force = re.search(
            rf"^{label}: .*RMS \|\(I - S\)\(F_e - F_d\)\| from t = 0.5 s ([0-9.]+) N", printed,
            re.M)
        assert (force is None) == label.startswith("ic")
        if force:
            late = data[:, col["t"]] >= 0.5
            f = data[late, col["Fy"]] - data[late, col["Fdy"]]
            # printed to 0.01 N
            assert float(force.group(1)) == pytest.approx(np.sqrt(np.mean(f**2)), abs=0.005)


def test_bench_command_writes_table_and_chart(tmp_path, capsys):
    assert main(["bench", "--only", "controller: compiled", "--no-peers", "--quick", "--out",
                 str(tmp_path)]) == 0
    table = (tmp_path / "bench.md").read_text()
    assert "ctypes tick" in table and "compiled full horizon (simulate) |" in table
    assert "| one step |" in table  # the operation counts
    # its own floor program ran
    assert "| hic_jla 4 s: the metric horizon from C (hic_run_metrics) |" in table
    # every bar of issue 25 gets a verdict line (met or not met: either may happen on a shared
    # machine) five verdicts (the sweep's line holds two), each "met" or "not met", on the lines
    # that say how they were decided
    bars = [line for line in table.splitlines() if line.startswith(
        ("Bar, decided", "Bars, decided"))]
    assert len(bars) == 4 and sum(len(re.findall(r": (?:met|not met)\b", line))
                                  for line in bars) == 5, bars
    assert "Round by round: one worker / the floor" in table and "Side by side, 7 rounds" in table
    assert (tmp_path / "bench.png").stat().st_size > 5_000


def test_tune_writes_gains_figure_and_csv(tmp_path, capsys):
    import numpy as np

    import hic_sym
    from hic_sym.studies import tuning as tune

    assert main(["tune", "--scenario", "hic", "--free", "W_v", "--nominal", "--out",
                 str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert ("Solve_Succeeded" in printed and "max |S(x - x_d)|" in printed
            and "RMS |(I - S)(F_e - F_d)|" in printed)
    ov = tune.load_overrides(tmp_path / "gains.json")
    assert set(ov) == {"W_v"} and len(ov["W_v"]) == 3
    assert (tmp_path / "before_after.png").stat().st_size > 20_000
    rows = list(csv.reader((tmp_path / "tuned.csv").open()))
    # the CSV is the tuned run: the gains loaded back from the JSON reproduce it
    r = hic_sym.simulate("hic", **ov)
    # 10 digits
    np.testing.assert_allclose(np.array(rows[1:], dtype=float)[:, 1:4], r.q, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("argv, match", [
    (["--free", "W_x"], "free: unknown or non-tunable gain 'W_x'"),
    (["--weight", "force=-1"], r"weights\['force'\] must be finite and >= 0"),
    (["--weight", "force"], "--weight must be NAME=VALUE"),
    (["--bound", "W_v=1:0.1"], r"bounds\['W_v'\] must satisfy 0 < lower < upper"),
    (["--robust", "0"], "robust must be a positive whole number"),
])
def test_tune_bad_input_is_one_line(tmp_path, capsys, argv, match):
    import re

    assert main(["tune", "--scenario", "hic", "--out", str(tmp_path), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and re.search(match, err), err
    assert list(tmp_path.iterdir()) == []  # nothing written


# issue 28: the arm from the command line, scenario files, export c, bad input


def test_export_c_compiles_and_agrees_with_the_controller(tmp_path, capsys):
    """The exported sources compile with -Werror (float32 with -Wdouble-promotion), load back with
    casadi.external and agree with hic_sym.controller(params=P) to 1e-12 at seeded random inputs."""
    import json
    import shutil

    import casadi as ca
    import numpy as np

    import hic_sym

    if shutil.which("gcc") is None:
        pytest.skip("no gcc")
    # the public 3-link arm of the URDF tests (Drake's, a vertical arm with no hand frame), as
    # published
    urdf = Path(__file__).resolve().parent / "data" / "three_dof_robot.urdf"
    P = hic_sym.ArmParams.from_urdf(urdf, tip_offset=(0.0, 0.0, 0.6))
    out = tmp_path / "arm_c"
    assert main(["export", "c", "--urdf", str(urdf), "--tip-offset", "0,0,0.6", "--gain", "W_v=5",
                 "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "gravity 9.81 m/s^2" in err  # the one line saying which gravity the arm uses
    names = {p.name for p in out.iterdir()}
    assert {"hic_controller.c", "hic_controller.h", "hic_tick.c", "hic_tick.h", "hic_tick_f32.c",
            "hic_tick_f32.h",
            "manifest.json", "README.md"} <= names
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["export"]["defaults"]["W_v"] == [5.0, 5.0, 5.0]
    readme = (out / "README.md").read_text()
    assert ("| 13 | `W_v` | 3 | 5.0, 5.0, 5.0 | --gain |" in readme
            and "-mfpu=fpv4-sp-d16 -mfloat-abi=hard" in readme)
    libs = {}
    for unit, extra in (("hic_controller", []), ("hic_tick", []),
                        ("hic_tick_f32", ["-Wdouble-promotion"])):
        so = tmp_path / f"{unit}.so"
        cmd = ["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", *extra, "-fPIC", "-shared",
               str(out / f"{unit}.c"),
               "-o", str(so), "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
        libs[unit] = so
    mine = ca.external("hic_controller", str(libs["hic_controller"]))
    ref = hic_sym.controller(params=P)
    tick = ca.external("hic_tick", str(libs["hic_tick"]))
    assert tick.n_in() == len(TICK_INPUTS) and ca.external("hic_tick",
                                             str(libs["hic_tick_f32"])).n_out() == tick.n_out()
    rng = np.random.default_rng(28)
    for _ in range(20):
        args = {mine.name_in(i): ref.default_in(i) * np.ones(mine.size1_in(i))
                for i in range(mine.n_in())}
        args.update(q=rng.uniform(P.q_min, P.q_max), dq=rng.uniform(-2, 2, 3),
                    x_d=rng.uniform(-0.3, 0.5, 2),
                    dx_d=rng.normal(size=2), ddx_d=rng.normal(size=2), F_d=rng.normal(0, 10, 2),
                    F_e=rng.normal(0, 10, 2), W_v=rng.uniform(0.1, 30, 3))
        a, b = mine.call(args), ref.call(args)
        for k in a:
            assert np.allclose(np.array(a[k]), np.array(b[k]), rtol=1e-12, atol=1e-12), k


def test_simulate_urdf_scenario_file_and_gains_file(tmp_path, capsys):
    """simulate --urdf --scenario-file --gains --gain runs what Python runs with the same inputs."""
    import json

    import numpy as np

    import hic_sym
    from hic_sym.sim.scenario_file import load_scenario_file

    urdf = tmp_path / "paper.urdf"
    urdf.write_text(hic_sym.ArmParams.paper().to_urdf())
    sc_path = tmp_path / "press.toml"
    sc_path.write_text('name = "press"\nT = 0.6\nF_d = [0, -20]\n[reference]\nkind = "line"\n'
                       'start = [0.425, 0.1299]\nend = [0.325, 0.1299]\nperiod = '
                       '2\n[wall]\nstiffness = 1e4\n')
    gains = tmp_path / "gains.json"
    gains.write_text(json.dumps({"scenario": "press", "jla": True,
                                 "overrides": {"W_v": [10, 10, 10], "K_d": [2000, 2000]}}))
    out = tmp_path / "r.csv"
    assert main(["simulate", "--urdf", str(urdf), "--scenario-file", str(sc_path), "--gains",
                 str(gains),
                 "--gain", "B_d=150", "--out", str(out)]) == 0
    assert "press_jla" in capsys.readouterr().out
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    r = hic_sym.simulate(load_scenario_file(sc_path), ctrl=hic_sym.ArmParams.from_urdf(str(urdf)),
                         W_v=(10.0,) * 3, K_d=(2000.0, 2000.0), B_d=(150.0, 150.0))
    assert data.shape == (601, 18) and np.allclose(data, r.table(), rtol=1e-8, atol=1e-9)


@pytest.mark.parametrize("text, needle", [
    ('[reference]\nkind = "circle"\ncentre = [0.3, 0.1]\nradius = 0.05\nperiod = 2\ncolour = 1\n',
     "unknown key 'colour'"),
    ('[reference]\nkind = "spiral"\n', "reference.kind must be one of circle, line, got 'spiral'"),
    ('[reference]\nkind = "line"\nstart = [0, 0]\nperiod = 2\n', "needs 'end'"),
    ('h = 0\n[reference]\nkind = "circle"\ncentre = [0.3, 0.1]\nradius = 0.05\nperiod = 2\n',
     "h must be positive, got 0.0"),
    ('q0 = "up"\n[reference]\nkind = "circle"\ncentre = [0.3, 0.1]\nradius = 0.05\nperiod = 2\n',
     "q0 must be a list"),
    (
    'wall = { normal = [1, 0] }\n[reference]\nkind = "circle"\ncentre = [0.3, 0.1]\nradius = '
    '0.05\nperiod = 2\n',
     "wall.normal must be (0, 1)"),
    (
    'S = [1, 0.5]\n[reference]\nkind = "circle"\ncentre = [0.3, 0.1]\nradius = 0.05\nperiod = 2\n',
    "S must hold 0"),
    (
    'wall = { gives_way_at = -1 }\n[reference]\nkind = "circle"\ncentre = [0.3, 0.1]\nradius = '
    '0.05\nperiod = 2\n',
     "wall.gives_way_at: t_loss must be a time (s) >= 0 or inf (never), got -1.0"),
    ('T = 4\n', "needs a [reference] table"),
    ('T = [\n', "not valid TOML"),
])
def test_scenario_file_errors_are_one_line_naming_the_field(tmp_path, text, needle):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    proc = subprocess.run([sys.executable, "-m", "hic_sym", "simulate", "--scenario-file",
                           str(path), "--out", "x.csv"],
                          capture_output=True, text=True, cwd=tmp_path)
    lines = proc.stderr.strip().splitlines()
    assert (proc.returncode == 2 and len(lines) == 1 and needle in lines[0]
            and "bad.toml" in lines[0]), proc.stderr
    assert not (tmp_path / "x.csv").exists()


def test_start_pose_refused_before_any_code_is_generated():
    from hic_sym import ArmParams, simulate
    from hic_sym.codegen import build as codegen

    P = ArmParams.uniform_rods([0.31, 0.27, 0.12], [2.0, 1.0, 0.5])  # a new arm: no cache for it
    assert not codegen.config_dir(codegen.BuildConfig(ctrl=P)).exists()
    with pytest.raises(ValueError, match=r"q0\[1\] = -3 rad is outside joint2's limits"):
        simulate("hic", ctrl=P, q0=(0.5, -3.0, 0.0))
    with pytest.raises(ValueError,
                       match="puts the hand 0.1.* m into the wall .* deeper than p_max = 0.05 m"):
        simulate("hic", ctrl=P, q0=(0.0, 0.0, 0.0), y_wall=0.15)
    assert not codegen.config_dir(codegen.BuildConfig(ctrl=P)).exists()


def test_tune_t_settle_beyond_the_horizon_is_one_line(capsys, tmp_path):
    assert main(["tune", "--scenario", "hic", "--t-settle", "10", "--out",
                 str(tmp_path / "t")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "t_settle must be in [0, T) = [0, 4) s" in err[0]
    assert not (tmp_path / "t").exists()


def test_a_failed_command_leaves_no_output(tmp_path, capsys):
    """The CSV is written, then the plot fails (an unknown image format): neither is left behind."""
    assert main(["simulate", "--scenario", "ic", "--T", "0.2", "--out", str(tmp_path / "a.csv"),
                 "--plot", str(tmp_path / "a.xyz")]) == 2
    assert list(tmp_path.iterdir()) == []
    assert main(["simulate", "--scenario", "ic", "--T", "0.2", "--out", str(tmp_path / "a.csv"),
                 "--plot", "/nonexistent-dir/a.png"]) == 2
    assert list(tmp_path.iterdir()) == []


def test_version_module_bare_command_and_help_everywhere(tmp_path):
    import argparse

    import hic_sym
    from hic_sym.cli import parser

    proc = subprocess.run([sys.executable, "-m", "hic_sym", "--version"], capture_output=True,
                          text=True, cwd=tmp_path)
    assert proc.returncode == 0 and proc.stdout.strip() == f"hic-sym {hic_sym.__version__}"
    bare = subprocess.run([sys.executable, "-m", "hic_sym"], capture_output=True, text=True,
                          cwd=tmp_path)
    assert bare.returncode == 0
    for cmd in ("build", "simulate", "reproduce", "tune", "animate", "sweep", "export", "identify",
                "bench"):
        assert f"    {cmd}" in bare.stdout
    missing = []

    def walk(p, where):
        for action in p._actions:
            if isinstance(action, argparse._SubParsersAction):
                for choice in action._choices_actions:
                    if not choice.help:
                        missing.append(f"{where} {choice.dest}")
                for name, sub in action.choices.items():
                    walk(sub, f"{where} {name}")
            elif not action.help:
                missing.append(f"{where} {action.option_strings or action.dest}")

    walk(parser(), "hic-sym")
    assert not missing, missing


def test_quiet_silences_progress_and_nothing_goes_to_stdout(tmp_path, capsys):
    import hic_sym.progress as progress

    quiet_before = progress.quiet()
    assert main(["--quiet", "export", "c", "--out", str(tmp_path / "c")]) == 0
    captured = capsys.readouterr()
    assert captured.err == "" and captured.out.startswith("exported the controller and the tick")
    assert progress.quiet() == quiet_before  # --quiet lasts for its command only


def test_sweep_spec_names_a_scenario_file(tmp_path):
    from hic_sym.studies import sweep

    (tmp_path / "sc").mkdir()
    (tmp_path / "sc" / "circle.toml").write_text(
        'T = 1.0\nwall = "none"\nS = [1, 1]\n[reference]\nkind = "circle"\ncentre = [0.375, '
        '0.1799]\nradius = 0.05\nperiod = 2\n')
    spec_path = tmp_path / "spec.toml"
    spec_path.write_text(
        'scenario_file = "sc/circle.toml"\nruns = 2\n[vary.W_v]\ndist = "uniform"\nlow = 5\nhigh '
        '= 20\n')
    spec = sweep.load_spec(spec_path)
    sc = spec.run_scenario
    # T above the metrics' t_settle (0.5 s)
    assert sc.name == "circle" and sc.T == 1.0 and sc.wall.K_e == 0.0
    assert sweep.load_spec(spec.as_dict()) == spec  # what a worker reads back
    (tmp_path / "sc" / "circle.toml").write_text('[reference]\nkind = "circle"\n')
    with pytest.raises(sweep.SpecError,
                       match="scenario_file: .*sc/circle.toml: reference \\(circle\\) "
                             "needs 'centre'"):
        sweep.load_spec(spec_path)


def test_line_and_circle_references():
    import math

    import numpy as np

    from hic_sym import Reference

    line = Reference.line((0.4, 0.1), (0.2, 0.1), 2.0)
    def at(r, t):
        return np.array(r.c) + np.array(r.a) * math.cos(r.w * t) + np.array(r.b) * math.sin(r.w * t)

    assert np.allclose(at(line, 0), (0.4, 0.1)) and np.allclose(at(line, 1.0), (0.2, 0.1))
    circle = Reference.circle((0.3, 0.2), 0.05, 4.0)
    assert np.allclose(at(circle, 0), (0.35, 0.2)) and np.allclose(at(circle, 1.0), (0.3, 0.25))
    with pytest.raises(ValueError, match="period must be positive"):
        Reference.line((0, 0), (1, 0), 0.0)


def test_simulate_ending_at_t_settle_says_no_force_metric_and_keeps_its_output(tmp_path, capsys):
    """T = 0.5 s = t_settle: no window for the force metric, said in the line, exit 0 (it wrote the
    CSV, then failed on the metric, before)."""
    out = tmp_path / "r.csv"
    assert main(["simulate", "--scenario", "hic", "--T", "0.5", "--out", str(out)]) == 0
    assert ("no force metric (the run ends by t = 0.5 s)" in capsys.readouterr().out
            and out.is_file())


def test_simulate_sampling_and_tick_options(tmp_path, capsys):
    """--sampling tick and --tick-param are simulate's sampling and the tick's f_c, dtau_max,
    k_stale: the CSV is the device run's (to the CSV's printed digits, and not the default run's); a
    bad value is one line naming it, and writes nothing."""
    import numpy as np

    import hic_sym

    out = tmp_path / "tick.csv"
    assert main(["simulate", "--sampling", "tick", "--tick-param", "f_c=50", "--tick-param",
                 "dtau_max=400",
                 "--out", str(out)]) == 0
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    r = hic_sym.simulate("hic", sampling="tick", f_c=50.0, dtau_max=400.0)
    assert "(device)" in capsys.readouterr().out
    assert np.allclose(data, r.table(), rtol=1e-8, atol=1e-9)
    assert not np.allclose(data, hic_sym.simulate("hic").table(), rtol=1e-3)
    for args, needle in (
        (["--tick-param", "f_c=50"], "--tick-param f_c is a parameter of the device tick: it needs "
                                     "--sampling tick"),
                         (["--sampling", "tick", "--tick-param", "dt=0.002"],
                          "--tick-param must be NAME=V with NAME one of f_c, dtau_max, k_stale, "
                          "v_max, v_ref_max, q_tol, t_soft, F_axes_only, K_I, F_i_max, K_O, "
                          "r_max, r_rel, got 'dt'"),
                         (["--sampling", "tick", "--tick-param", "f_c=900"],
                          "f_c must be below 1 / (2 dt) = 500 Hz"),
                         (["--sampling", "tick", "--tick-param", "k_stale=x"],
                          "--tick-param k_stale: 'x' is not a number")):
        bad = tmp_path / "bad.csv"
        assert main(["simulate", *args, "--out", str(bad)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and needle in err[0], err
        assert not bad.exists()


def test_simulate_contact_loss_sensor_delay_and_tank_options(tmp_path, capsys):
    """--wall-gives-way, --sensor-delay, --tank and --tank-param are simulate's t_loss, F_delay,
    tank and the tank's parameters: the CSV is simulate's run with them (to the CSV's printed
    digits); a bad value is one line naming the option and the value, and writes nothing."""
    import numpy as np

    import hic_sym

    out = tmp_path / "loss.csv"
    assert main(["simulate", "--scenario", "hic", "--wall-gives-way", "2", "--sensor-delay", "1.5",
                 "--tank",
                 "--tank-param", "E_t0=0.2", "--tank-param", "tank_refill=0.25", "--out",
                 str(out)]) == 0
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    r = hic_sym.simulate("hic", t_loss=2.0, F_delay=1.5, tank=1, E_t0=0.2, tank_refill=0.25)
    off = hic_sym.simulate("hic", F_delay=1.5)
    # with --tank, the tank's columns
    assert out.read_text().splitlines()[0].endswith(",tau3,E_t,W_out,W_in")
    assert np.allclose(data, r.table(tank=True), rtol=1e-8, atol=1e-9)
    assert not np.allclose(data[:, :-3], off.table(), rtol=1e-3)
    assert "tank: lowest E_t" in capsys.readouterr().out
    for args, needle in (
        (["--sensor-delay", "4"], "--sensor-delay: F_delay must be a number of steps in [0, 3]"),
                         (["--wall-gives-way", "-1"],
                          "--wall-gives-way: t_loss must be a time (s) >= 0"),
                         (["--tank-param", "E=1"], "--tank-param must be NAME=V"),
                         (["--tank-param", "E_t0=x"], "--tank-param E_t0: 'x' is not a number"),
                         (["--tank-param", "E_t0=5"], "E_t0 = 5.0 must be within")):
        bad = tmp_path / "bad.csv"
        assert main(["simulate", *args, "--out", str(bad)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and needle in err[0], err
        assert not bad.exists()


def test_a_bar_is_decided_on_the_value_not_its_rounding():
    from hic_sym.bench.timing import verdict

    # 84.96 % prints as "85.0 %" and 1.2504 as "1.250": neither meets its bar
    assert verdict(0.8496, 0.85, at_most=False) == "not met" and verdict(0.85, 0.85,
            at_most=False) == "met"
    assert verdict(1.2504, 1.25, at_most=True) == "not met" and verdict(1.25, 1.25,
            at_most=True) == "met"


def test_a_verdict_says_when_the_machine_moved_under_it():
    from hic_sym.bench.timing import STEADY, verdict

    # floor samples within STEADY of each other: the verdict stands alone, met or not
    assert verdict(0.9, 0.85, at_most=False, floor_samples=[180.0, 190.0, 200.0]) == "met"
    assert verdict(1.3, 1.25, at_most=True, floor_samples=[5e-3, 5.5e-3]) == "not met"
    # a floor that moved by more (one seen here: about 90 to 190 runs/s within seconds) flags either
    # verdict, with the spread: 190 / 92 = 2.0652 by hand
    for ok, value in (("met", 0.9), ("not met", 0.8)):
        word = verdict(value, 0.85, at_most=False, floor_samples=[92.0, 190.0])
        assert (word.startswith(f"{ok} (not reliable") and "2 samples of the C floor" in word
                and "2.065x" in word), word
    # just past the threshold is flagged, at it is not
    assert "not reliable" in verdict(1.0, 1.05, True, floor_samples=[1.0, STEADY * 1.001])
    assert verdict(1.0, 1.05, True, floor_samples=[1.0, STEADY]) == "met"
    # a broken reference (a NaN, a zero, an infinity) is said, not dropped; a scalar is one sample
    for bad in (float("nan"), 0.0, float("inf")):
        word = verdict(1.0, 1.05, True, floor_samples=[5e-3, bad])
        assert (word.startswith("met (not reliable: 1 of the 2 samples of the C floor")
                and "not positive finite" in word)
    assert verdict(1.0, 1.05, True, floor_samples=5e-3) == "met"
    # no value, no verdict; at_most must be a bool
    assert verdict(float("nan"), 1.05, True) == "not decided (the value is nan)"
    with pytest.raises(ValueError, match="at_most must be True or False, got 'yes'"):
        verdict(1.0, 1.05, "yes")


_CIRCLE = '[reference]\nkind = "circle"\ncentre = [0.3, 0.1]\nradius = 0.05\nperiod = 2\n'


@pytest.mark.parametrize("text, field", [
    # a 2-joint start pose run on the 3-link arm
    ('q0 = [0.1, 0.2]\n' + _CIRCLE, "q0"),
    ('[reference]\nkind = ["circle"]\n', "reference.kind"),     # a list where a word goes
    ('environment = 5\n' + _CIRCLE, "[environment]"),
    ('[environment]\nwalls = { lo = 1 }\n' + _CIRCLE, "walls"),
    ('dq0 = [0, 0]\n' + _CIRCLE, "dq0"),
    ('T = [\n', "TOML"),
    ('name = 7\n' + _CIRCLE, "name"),
    ('[wall]\nstiffness = "stiff"\n' + _CIRCLE, "wall.stiffness"),
])
def test_every_scenario_file_error_names_the_file_and_the_field(tmp_path, text, field):
    """load_scenario_file's errors (and the CLI's line) name the file by its path, as given, and the
    field; a start pose of another arm's joints is one of them, naming the arm it was run on."""
    from hic_sym import load_scenario_file

    path = tmp_path / "scenarios" / "bad.toml"
    path.parent.mkdir()
    path.write_text(text)
    with pytest.raises(ValueError) as err:
        load_scenario_file(path, 3, "the paper's 3-link arm")
    assert str(path) in str(err.value) and field in str(err.value), err.value
    proc = subprocess.run([sys.executable, "-m", "hic_sym", "simulate", "--scenario-file",
                           str(path), "--out", "x.csv"],
                          capture_output=True, text=True, cwd=tmp_path)
    lines = proc.stderr.strip().splitlines()
    assert (proc.returncode == 2 and len(lines) == 1 and str(path) in lines[0]
            and field in lines[0]), proc.stderr


def test_a_start_pose_for_another_arm_names_the_file_and_the_arm(tmp_path, capsys):
    """A 2-joint scenario file on the paper's 3-link arm (no --urdf): the file, q0 and the arm's
    joints."""
    pendulum = Path(__file__).parents[1] / "examples" / "double_pendulum_press.toml"
    assert main(["simulate", "--scenario-file", str(pendulum), "--out",
                 str(tmp_path / "x.csv")]) == 2
    err = capsys.readouterr().err.strip()
    assert (str(pendulum) in err and "q0 has 2 entries" in err
            and "the paper's 3-link arm" in err and "3 joints" in err)


def test_load_scenario_file_is_public_and_documented():
    import hic_sym
    from hic_sym.sim import scenario_file

    assert (hic_sym.load_scenario_file is scenario_file.load_scenario_file
            and "load_scenario_file" in hic_sym.__all__)
    docs = Path(__file__).parents[1] / "docs"
    assert "hic_sym.sim.scenario_file.load_scenario_file" in (docs / "api.md").read_text()
    assert ".. automodule:: hic_sym.sim.scenario_file" in (docs / "api.md").read_text()
    assert "hic_sym.load_scenario_file(path)" in (docs / "cli.md").read_text()


def test_a_two_joint_run_is_labelled_without_jla():
    """JLA acts in the null space of the 2-D task: on a 2-joint arm there is none, and the label
    says nothing of it; on the 3-link arm the label keeps _jla or _nojla."""
    import dataclasses

    from hic_sym import ArmParams, load_scenario_file, scenario
    from hic_sym.sim.runs import prepare

    sc = load_scenario_file(Path(__file__).parents[1] / "examples" / "double_pendulum_press.toml")
    on = dataclasses.replace(sc, jla=True)
    assert not on.redundant and on.label == "pendulum_press" and sc.label == "pendulum_press"
    two = ArmParams.uniform_rods([0.3, 0.25], [1.0, 0.5])
    assert prepare(on, True, {"ctrl": two}).sc.label == "pendulum_press"
    assert scenario("hic").label == "hic_jla" and scenario("hic", False).label == "hic_nojla"


def test_the_summary_line_gives_three_significant_figures(tmp_path, capsys):
    """A tuned run's metrics (tests/data/stage_tuned_gains.json: 0.2 mm and 0.003 N) printed with
    three significant figures (not 0.2 mm and 0.00 N), equal to the metrics of the same run in
    Python."""
    from hic_sym import simulate
    from hic_sym.studies.analysis import max_tracking_error, rms_force_error
    from hic_sym.studies.tuning import load_overrides

    gains = Path(__file__).parents[1] / "tests" / "data" / "stage_tuned_gains.json"
    assert main(["simulate", "--gains", str(gains), "--out", str(tmp_path / "r.csv")]) == 0
    line = capsys.readouterr().out
    m = re.search(
        r"max \|S\(x - x_d\)\| ([0-9.]+) mm; RMS \|\(I - S\)\(F_e - F_d\)\| "
        r"from t = 0.5 s ([0-9.]+) N", line)
    r = simulate("hic", **load_overrides(gains))
    for text, value in ((m.group(1), max_tracking_error(r) * 1e3),
                        (m.group(2), rms_force_error(r))):
        assert len(text.replace(".", "").lstrip("0")) == 3, text  # three significant figures
        # to its last printed figure
        assert float(text) == pytest.approx(value, rel=5e-3), (text, value)


def test_command_synopses_name_only_the_commands_options():
    """Every --flag in docs/cli.md's synopsis block is an option of its command (its --help), so the
    page cannot show a flag a command no longer takes (pil's --urdf was refused as unrecognized)."""
    from hic_sym.cli import command_parser

    page = (Path(__file__).parents[1] / "docs" / "cli.md").read_text()
    block = re.search(r"```sh\n(.*?)```", page, re.S).group(1)
    for line in block.splitlines():
        words = line.split("#")[0].split()
        if len(words) < 2 or words[0] != "hic-sym":
            continue
        helptext = command_parser(words[1]).format_help()
        for flag in re.findall(r"(--[a-z][a-z0-9-]*)", " ".join(words[2:])):
            assert re.search(rf"(^|[\s\[,]){re.escape(flag)}\b", helptext), (words[1], flag)


def test_export_refuses_a_range_it_has_no_gains_to_check_against(tmp_path, capsys):
    """A range flag without --gains or --scenario-file checks nothing: refused, the flag named (it
    used to be ignored, and the paper's gains exported)."""
    assert main(["export", "c", "--walls", "abc", "--out", str(tmp_path / "e")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--walls abc" in err[0] and "--gains FILE" in err[0]
    assert not (tmp_path / "e").exists()


def test_options_are_not_abbreviated(tmp_path, capsys):
    """export has no --scenario: argparse's prefix matching would read it as --scenario-file."""
    with pytest.raises(SystemExit) as exit_:  # argparse's own exit, as for any unknown option
        main(["export", "c", "--scenario", "hic", "--out", str(tmp_path / "e")])
    assert exit_.value.code == 2
    assert "unrecognized arguments: --scenario hic" in capsys.readouterr().err
