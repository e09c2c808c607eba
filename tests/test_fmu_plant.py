"""The plant FMU (``hic-sym export fmu --plant``): closed with the tick's FMU in fmpy against
``simulate(sampling="tick")`` (the paper's arm in the HIC study, the contact lost midway, and a
URDF arm with friction pressing on its wall), its step rule, its refusals and the command line."""

import math
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest

from hic_sym.arm.params import ArmParams
from hic_sym.codegen.build import compiler
from hic_sym.codegen.fmu import export_fmu, fmu_cflags
from hic_sym.codegen.fmu_plant import export_plant_fmu
from hic_sym.control.law import GAIN_NAMES
from hic_sym.sim.references import reference_expr
from hic_sym.sim.runs import prepare
from hic_sym.sim.scenario_file import load_scenario_file
from hic_sym.sim.scenarios import scenario as named_scenario
from hic_sym.sim.simulate import simulate

fmpy = pytest.importorskip("fmpy",
                           reason="fmpy is not installed (pip install fmpy, in the dev extra)")
from fmpy import calloc, extract, free, read_model_description  # noqa: E402
from fmpy.fmi1 import FMICallException  # noqa: E402
from fmpy.fmi2 import (  # noqa: E402
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.validation import validate_fmu  # noqa: E402

pytestmark = pytest.mark.skipif(shutil.which(compiler()) is None,
                                reason=f"no C compiler ({compiler()!r}) to build the FMU")

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
# s: the HIC study's first contact (about 0.1 s) and the slide after it; the pendulum presses from
# t = 0
T = 0.5
PENDULUM = dict(tip_offset=(0.0, 0.0, 0.2), joint_limits={"joint1": (-3.0, 3.0),
                                                          "joint2": (-3.0, 3.0)}, friction=True)


def _pendulum() -> ArmParams:
    """example-robot-data's double pendulum with its joints' damping as viscous friction (0.05 N m
    s/rad)."""
    return ArmParams.from_urdf(DATA / "double_pendulum.urdf", **PENDULUM)


class Slave:
    """An FMU instance through fmpy, its variables by name, initialized (``init`` set before it)."""

    def __init__(self, path, name, logger=None, **init):
        self.md = read_model_description(path)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=extract(path),
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=name)
        callbacks = None
        if logger is not None:  # fmpy's default callbacks with the messages kept
            callbacks = fmi2CallbackFunctions()
            callbacks.logger = fmi2CallbackLoggerTYPE(lambda env, inst, status, cat,
                                                      msg: logger(msg))
            callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            self._callbacks = callbacks  # kept alive as long as the instance
        self.fmu.instantiate(callbacks=callbacks)
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.set(**init)
        self.fmu.exitInitializationMode()
        self.dt = float(self.md.defaultExperiment.stepSize)
        self.t = 0.0

    def names(self, base):
        return [k for k in self.vr if k == base or k.startswith(base + "[")]

    def set(self, **values):
        for base, v in values.items():
            names = self.names(base)
            self.fmu.setReal([self.vr[k] for k in names],
                             list(np.broadcast_to(np.asarray(v, float), (len(names),))))

    def get(self, base):
        return np.array(self.fmu.getReal([self.vr[k] for k in self.names(base)]))

    def step(self, steps=1, **values):
        self.set(**values)
        self.fmu.doStep(currentCommunicationPoint=self.t, communicationStepSize=steps * self.dt)
        self.t += steps * self.dt

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


def _closed_loop(tick_path, plant_path, run_):
    """The device loop (``sim.device.run``) as a plain FMI master: each tick k, the plant's q, dq
    and F_e (the sensor without delay or noise, as the run has) into the tick with the references at
    k h and the counter k + 1, the tick's tau into the plant, one step of h each; from the first
    tick at or after the wall's t_loss, the plant's K_e and B_e at 0 (the device loop's wall that
    gave way)."""
    tick, plant = Slave(tick_path, "tick"), Slave(plant_path, "plant")
    h, N, t_loss = float(run_.args["h"][0]), run_.N, run_.sc.wall.t_loss
    assert tick.dt == plant.dt == h
    logs = {k: [] for k in ("q", "F_e", "x", "tau")}
    for k in range(N + 1):
        if k * h >= t_loss:
            plant.set(K_e=0.0, B_e=0.0)
        q, dq, F_e = plant.get("q"), plant.get("dq"), plant.get("F_e")
        for key, v in (("q", q), ("F_e", F_e), ("x", plant.get("x"))):
            logs[key].append(v)
        if k == N:
            break
        x_d, dx_d, ddx_d, F_d = (np.asarray(v, dtype=float).ravel()
                                 for v in reference_expr(run_.args["ref"], k * h))
        tick.step(q=q, dq=dq, x_d=x_d, dx_d=dx_d, ddx_d=ddx_d, F_d=F_d, F_e=F_e, F_seq=k + 1)
        tau = tick.get("tau")
        logs["tau"].append(tau)
        plant.step(tau=tau)
    tick.close()
    plant.close()
    return {k: np.array(v) for k, v in logs.items()}


CASES = {
    # the paper's arm in the HIC study: free motion, the wall met at about 0.1 s, force control
    # along y
    "paper-hic": lambda: (named_scenario("hic"), None, {}),
    # the same with the wall giving way at 0.25 s (the master takes K_e, B_e away, as the device
    # loop does)
    "paper-hic-wall-lost": lambda: (named_scenario("hic"), None, {"t_loss": 0.25}),
    # a URDF arm with friction and gravity pressing 10 N on its wall
    # (examples/double_pendulum_press.toml)
    "pendulum-press": lambda: (load_scenario_file(ROOT / "examples"
                                                  / "double_pendulum_press.toml"), _pendulum(),
                               {"W_v": (0.1, 0.1)}),
}


@pytest.mark.parametrize("case", list(CASES))
def test_the_tick_and_plant_fmus_closed_in_fmpy_match_simulate_tick(case, tmp_path):
    sc, arm, extra = CASES[case]()
    assert arm is None or arm.has_friction  # the URDF arm's joints' damping acts in the plant
    ctrl = {} if arm is None else {"ctrl": arm}
    gains = {k: v for k, v in extra.items() if k in GAIN_NAMES}
    wall = {k: v for k, v in extra.items() if k not in GAIN_NAMES}
    ref = simulate(sc, sc.jla, sampling="tick", T=T, **ctrl, **extra)
    run_ = prepare(sc, sc.jla, {"T": T, "sampling": "tick", **ctrl, **extra})
    tick = export_fmu(tmp_path / "tick.fmu", arm, gains, scenario=sc)["path"]
    plant = export_plant_fmu(tmp_path / "plant.fmu", arm, sc)["path"]
    start = {v.name: float(v.start) for v in read_model_description(tick).modelVariables
             if v.start is not None}
    # the tick's starts are the device loop's gains (the scenario's S and jla among them)
    for k in GAIN_NAMES:
        want = np.atleast_1d(run_.args[k]).ravel()
        got = [start[name] for name in ([k] if len(want) == 1 and k in start
                                        else [f"{k}[{j + 1}]" for j in range(len(want))])]
        np.testing.assert_array_equal(got, want, err_msg=k)
    out = _closed_loop(tick, plant, run_)
    err = {k: float(np.max(np.abs(out[k] - getattr(ref, k)))) for k in ("q", "F_e", "x")}
    err["tau"] = float(np.max(np.abs(out["tau"] - ref.tau[:-1])))
    print(f"{case}: max |FMUs - simulate(sampling='tick')| over {run_.N} ticks: "
          + ", ".join(f"{k} {v:.3g}" for k, v in err.items()))
    # the same generated C (the tick, hic_plant_sense, hic_plant_step), compiled apart (-O2 here,
    # the package's -O3, no fast-math) on the same inputs in the same order: the bar of the issue is
    # 1e-9 rad (measured 0 rad); F_e and x, of the same state, within 1e-9 N and m
    assert err["q"] <= 1e-9 and err["F_e"] <= 1e-9 and err["x"] <= 1e-9
    assert np.max(np.abs(ref.q[-1] - ref.q[0])) > 0.01  # the arm moved: no trivial agreement
    # in contact with the wall: the wall's force in the loop
    assert np.max(np.abs(ref.F_e[:, 1])) > 1.0
    if wall:
        # gone from the first tick at t_loss
        assert np.all(out["F_e"][round(wall["t_loss"] / sc.h):] == 0.0)


def test_the_plant_fmu_validates_and_starts_at_the_scenario(tmp_path):
    """fmpy validates it; its variables' starts are the scenario's wall, step and pose; before the
    first step its outputs are the start state's (q0, and the hand at the forward kinematics)."""
    sc = load_scenario_file(ROOT / "examples" / "double_pendulum_press.toml")
    path = export_plant_fmu(tmp_path / "p.fmu", _pendulum(), sc)["path"]
    assert validate_fmu(path) == []
    md = read_model_description(path)
    v = {x.name: x for x in md.modelVariables}
    assert md.coSimulation.modelIdentifier == "hic_plant" and float(
        md.defaultExperiment.stepSize) == sc.h
    assert [v[k].causality for k in ("tau[1]", "tau[2]", "K_e", "h", "q0[2]", "q[1]", "dq[2]",
                                     "F_e[2]", "x[1]")] == \
        ["input"] * 2 + ["parameter"] * 3 + ["output"] * 4
    assert (float(v["y_wall"].start), float(v["K_e"].start),
            float(v["B_e"].start)) == (sc.wall.y_wall, 1e4, 0.0)
    assert (v["h"].variability, v["K_e"].variability, float(v["q0[2]"].start)) == (
        "fixed", "tunable", 1.6)
    assert (v["K_e"].unit == "N/m" and v["tau[1]"].unit == "N m" and v["x[2]"].unit == "m"
            and float(v["K_e"].min) == 0)
    plant = Slave(path, "plant")
    np.testing.assert_array_equal(plant.get("q"), [-0.8, 1.6])
    # the hand at q0 is on the wall (the file's wall is at the hand's height): 1e-7 m, the file's 8
    # digits
    assert abs(plant.get("x")[1] - sc.wall.y_wall) < 1e-7 and np.all(plant.get("F_e") == 0.0)
    plant.close()


@pytest.fixture(scope="module")
def paper_plant(tmp_path_factory):
    return export_plant_fmu(tmp_path_factory.mktemp("plant") / "plant.fmu")["path"]


def test_a_step_of_m_h_is_m_steps_of_h_and_another_step_is_refused(paper_plant):
    """One doStep of 5 h is five RK4 steps of h, bit for bit; 1.5 h is refused, logged."""
    a, b = Slave(paper_plant, "a"), Slave(paper_plant, "b")
    tau = [3.0, -2.0, 1.0]
    a.step(5, tau=tau)
    for _ in range(5):
        b.step(tau=tau)
    np.testing.assert_array_equal(a.get("q"), b.get("q"))
    np.testing.assert_array_equal(a.get("dq"), b.get("dq"))
    assert np.max(np.abs(a.get("dq"))) > 1e-3  # the torque moved it
    logged = []
    c = Slave(paper_plant, "c", logger=logged.append)
    with pytest.raises(FMICallException, match="fmi2DoStep failed with status 3"):
        c.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=1.5e-3)
    assert logged == [
        b"communicationStepSize 0.0015 s is not a whole number of the plant's steps h = 0.001 s"]
    for s in (a, b, c):
        s.close()


@pytest.mark.parametrize("bad, message", [
    ({"tau": [0.0, math.nan, 0.0]}, "fmi2DoStep refused: tau[2] = nan must be a finite number"),
    ({"K_e": -1.0}, "fmi2DoStep refused: K_e = -1 must be a number >= 0"),
    ({"B_e": math.inf}, "fmi2DoStep refused: B_e = inf must be a finite number"),
    # a finite torque whose step overflows: the state would not be finite
    ({"tau": [1e308, 1e308, 1e308]},
     "the plant diverged: its state is not finite at t = 0.002 s (h too coarse for the "
     "wall, or the torque too large)"),
])
def test_a_bad_input_or_parameter_refuses_the_step_and_keeps_the_state(paper_plant, bad, message):
    logged = []
    plant = Slave(paper_plant, "bad", logger=logged.append)
    plant.step(tau=[1.0, 1.0, 1.0])
    q = plant.get("q")
    plant.set(**bad)
    with pytest.raises(FMICallException, match="fmi2DoStep failed with status 3"):
        plant.fmu.doStep(currentCommunicationPoint=plant.t, communicationStepSize=plant.dt)
    assert logged[-1] == message.encode()
    np.testing.assert_array_equal(plant.get("q"), q)
    plant.close()


def test_the_start_state_is_set_before_initialization_and_fixed_after(paper_plant):
    logged = []
    plant = Slave(paper_plant, "q0", logger=logged.append, q0=[0.5, 0.6, 0.7], dq0=[0.1, 0.0, 0.0])
    np.testing.assert_array_equal(plant.get("q"), [0.5, 0.6, 0.7])
    np.testing.assert_array_equal(plant.get("dq"), [0.1, 0.0, 0.0])
    with pytest.raises(FMICallException, match="fmi2SetReal failed"):
        plant.set(q0=[0.0, 0.0, 0.0])
    assert logged[-1] == b"q0[1] is a fixed parameter: set it before initialization"
    plant.fmu.reset()  # back at the start values (the scenario's q0)
    np.testing.assert_array_equal(plant.get("q"), named_scenario("hic").q0)
    plant.fmu.freeInstance()


def test_the_plant_fmu_builds_from_its_own_sources(paper_plant, tmp_path):
    with zipfile.ZipFile(paper_plant) as z:
        z.extractall(tmp_path)
    src = sorted((tmp_path / "sources").glob("*.c"))
    assert {p.name for p in src} == {"hic_fmu.c", "hic_fmu_plant.c", "hic_plant.c"}
    so = tmp_path / "rebuilt.so"
    proc = subprocess.run([compiler(), *fmu_cflags(), *map(str, src), "-o", str(so), "-lm"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    symbols = subprocess.run(["nm", "-D", "--defined-only", str(so)], capture_output=True,
                             text=True).stdout
    # only the FMI API is exported
    assert "fmi2DoStep" in symbols and "hic_plant_step" not in symbols


def test_export_plant_fmu_refuses_bad_input(tmp_path):
    with pytest.raises(ValueError, match="path must name a .fmu file"):
        export_plant_fmu(tmp_path / "x.zip")
    with pytest.raises(ValueError, match="give the arm's scenario"):
        export_plant_fmu(tmp_path / "x.fmu", _pendulum())
    with pytest.raises(ValueError,
                       match=r"scenario hic: q0 has 3 angles, the arm has 2 "
                             r"joints \(joint1, joint2\)"):
        export_plant_fmu(tmp_path / "x.fmu", _pendulum(), named_scenario("hic"))
    assert not (tmp_path / "x.fmu").exists()


def test_cli_export_plant_fmu(tmp_path, capsys):
    from hic_sym.cli import main

    out = tmp_path / "plant.fmu"
    arm = ["--urdf", str(DATA / "double_pendulum.urdf"), "--tip-offset", "0,0,0.2",
           "--joint-limit", "joint1=-3:3",
           "--joint-limit", "joint2=-3:3", "--friction"]
    press = ["--scenario-file", str(ROOT / "examples" / "double_pendulum_press.toml")]
    assert main(["export", "fmu", "--plant", *arm, *press, "--out", str(out)]) == 0
    assert "plant" in capsys.readouterr().out
    assert float(
        {v.name: v for v in read_model_description(str(out)).modelVariables}["q0[1]"].start) == -0.8
    out.unlink()
    for extra, flag in ((["--float32"], "--float32"), (["--gain", "W_v=0.1"], "--gain"),
                        (["--walls", "1e3:1e4"], "--walls")):
        assert main(["export", "fmu", "--plant", *extra, "--out", str(out)]) == 2
        assert capsys.readouterr().err.strip() == (
            f"hic-sym: error: {flag} is for the tick's FMU: the plant FMU takes "
            "the arm and --scenario-file only")
    assert main(["export", "c", "--plant", "--out", str(tmp_path / "c")]) == 2
    assert "--plant is for 'export fmu'" in capsys.readouterr().err
    # a 2-joint arm needs its scenario
    assert main(["export", "fmu", "--plant", *arm, "--out", str(out)]) == 2
    assert "--scenario-file FILE" in capsys.readouterr().err
    # an arm the URDF reader refuses: the reader's own line
    with pytest.raises(ValueError) as exc:
        ArmParams.from_urdf(DATA / "ur5_robot.urdf")
    assert main(["export", "fmu", "--plant", "--urdf", str(DATA / "ur5_robot.urdf"), "--out",
                 str(out)]) == 2
    err = capsys.readouterr().err
    assert err == f"hic-sym: error: {exc.value}".splitlines()[0] + "\n"
    assert not out.exists()
