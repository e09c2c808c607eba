"""The FMI 2.0 co-simulation FMU of the tick (issue 26, docs/fmu.md), checked with an independent
importer, fmpy: its validation, the closed loop with the package's plant against
``simulate(sampling="tick")``, the safety reaction to bad values set through FMI, state get/set and
reset, the refused step size, and the build of its own sources."""

import shutil
import subprocess
import zipfile
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from hic_sym.arm.model import ArmModel
from hic_sym.arm.params import ArmParams
from hic_sym.codegen import build as codegen
from hic_sym.codegen.build import compiler
from hic_sym.codegen.fmu import export_fmu, fmu_cflags
from hic_sym.codegen.runtime import CFunction
from hic_sym.control.gains import ControllerGains
from hic_sym.control.law import GAIN_NAMES
from hic_sym.sim.environment import N_WALL_FORCE
from hic_sym.sim.library import c_function
from hic_sym.sim.references import reference_expr
from hic_sym.sim.runs import prepare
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

T = 0.5  # s: first contact with the wall (about 0.1 s) and the force-controlled slide after it


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    out = tmp_path_factory.mktemp("fmu")
    return {f32: export_fmu(out / f"tick_{int(f32)}.fmu", float32=f32)["path"]
            for f32 in (False, True)}


class Slave:
    """An FMU instance through fmpy, its variables by name."""

    def __init__(self, path, name="ctrl", logger=None):
        self.md = read_model_description(path)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=extract(path),
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=name)
        callbacks = None
        # fmpy's default callbacks with the messages kept (the format string is the message)
        if logger is not None:
            callbacks = fmi2CallbackFunctions()
            callbacks.logger = fmi2CallbackLoggerTYPE(lambda env, inst, status, cat,
                                                      msg: logger(msg))
            callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            self._callbacks = callbacks  # kept alive as long as the instance
        self.fmu.instantiate(callbacks=callbacks)
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()
        self.dt = float(self.md.defaultExperiment.stepSize)  # fmpy reads it as text
        self.t = 0.0

    def names(self, base):
        return [k for k in self.vr if k == base or k.startswith(base + "[")]

    def set(self, **values):
        for base, v in values.items():
            names = self.names(base)
            self.fmu.setReal([self.vr[k] for k in names],
                             list(np.broadcast_to(np.asarray(v, float), (len(names),))))

    def step(self, **values):
        self.set(**values)
        self.fmu.doStep(currentCommunicationPoint=self.t, communicationStepSize=self.dt)
        self.t += self.dt
        return self.outputs()

    def outputs(self):
        return {"tau": np.array(self.fmu.getReal([self.vr[k] for k in self.names("tau")])),
                "F_f": np.array(self.fmu.getReal([self.vr[k] for k in self.names("F_f")])),
                "fault": self.fmu.getInteger([self.vr["fault"]])[0],
                "latched": self.fmu.getBoolean([self.vr["latched"]])[0]}

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


def test_fmpy_validates_the_fmu(fmus, tmp_path):
    for path in fmus.values():
        assert validate_fmu(path) == []
    # the check can fail: an input without its start value is an error of the model description
    broken = tmp_path / "broken.fmu"
    with zipfile.ZipFile(fmus[False]) as zin, zipfile.ZipFile(broken, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item)
            if item.filename == "modelDescription.xml":
                data = data.replace(b'causality="input"', b'causality="inputs"', 1)
            zout.writestr(item, data)
    assert validate_fmu(str(broken)) != []


def test_the_variables_and_their_ranges(fmus):
    md = read_model_description(fmus[False])
    v = {x.name: x for x in md.modelVariables}
    assert md.coSimulation.canHandleVariableCommunicationStepSize is False
    assert float(md.defaultExperiment.stepSize) == 1e-3
    for name in ("q[1]", "q[3]", "dq[2]", "x_d[1]", "ddx_d[2]", "F_d[2]", "F_e[1]", "F_seq",
                 "reset"):
        assert v[name].causality == "input", name
    for name in ("tau[1]", "tau[3]", "F_f[2]", "fault", "latched"):
        assert v[name].causality == "output", name
    assert (v["fault"].type, v["latched"].type) == ("Integer", "Boolean")
    assert v["M_d[1]"].causality == "parameter" and float(v["M_d[1]"].start) == 5.0
    assert float(v["M_d[1]"].min) == 0.00099999993108212948 and float(v["M_d[1]"].max) == 1e9
    assert v["M_d[1]"].unit == "kg" and v["tau_max[2]"].unit == "N m" and v["q[1]"].unit == "rad"
    assert (v["dt"].variability, float(v["dt"].start)) == ("fixed", 1e-3)
    assert float(v["k_stale"].start) == 10.0 and float(v["f_c"].start) == 100.0
    assert "xs" not in v and not any(k.startswith("xs[") for k in v)  # the tick's state is internal


def _closed_loop(path, run_):
    """``sim.device.run``'s loop with the FMU as the controller: the same plant (the package's
    compiled ``hic_plant_sense`` and ``hic_plant_step``), references and sensor counter."""
    ctrl = Slave(path)
    ctrl.set(**{k: run_.args[k] for k in GAIN_NAMES})
    sense, plant = c_function("hic_plant_sense", run_.config), c_function("hic_plant_step",
            run_.config)
    h = float(run_.args["h"][0])
    # the plant functions' wall: (y_wall, K_e, B_e), as device.run takes it
    wall = run_.args["wall"][:N_WALL_FORCE]
    sense.set(wall=wall)
    plant.set(wall=wall, h=h)
    n, s = run_.ctrl.n, np.array(run_.args["s0"], dtype=float)
    q, faults = [s[:n].copy()], []
    for k in range(run_.N):
        x_d, dx_d, ddx_d, F_d = (np.asarray(v, dtype=float).ravel()
                                 for v in reference_expr(run_.args["ref"], k * h))
        F_e = sense(s=s)["F_e"].copy()
        out = ctrl.step(q=s[:n], dq=s[n:], x_d=x_d, dx_d=dx_d, ddx_d=ddx_d, F_d=F_d, F_e=F_e,
                        F_seq=k + 1)
        faults.append(out["fault"])
        s = plant(s=s, tau=out["tau"])["s_next"].copy()
        q.append(s[:n].copy())
    ctrl.close()
    return np.array(q), np.array(faults)


@pytest.mark.parametrize("float32, tol", [
    # the same generated tick in double, compiled apart (-O2 here, the package's -O3): the bar of
    # the issue, 1e-9 rad; measured 0 rad (the same operations in the same order)
    (False, 1e-9),
    # the float32 tick: its torque rounded to float each tick moves the arm apart from the double
    # run (measured 2.8e-7 rad over 0.5 s); the bar for float32, 1e-4 rad
    (True, 1e-4),
])
def test_closed_loop_through_fmpy_matches_simulate_tick(fmus, float32, tol):
    ref = simulate("hic", sampling="tick", T=T)
    run_ = prepare("hic", True, {"T": T})
    q, faults = _closed_loop(fmus[float32], run_)
    err = float(np.max(np.abs(q - ref.q)))
    print(f"float32={float32}: max |q_fmu - q_simulate| = {err:.3g} rad over {run_.N} ticks")
    assert err <= tol
    # the arm moved: the loop is no trivial agreement
    assert np.max(np.abs(ref.q[-1] - ref.q[0])) > 0.05
    assert not np.any(faults & 1)  # no latch on the way


def _safe_torque(arm, q, dq, D_safe):
    """G(q) - D_safe dq, the safe torque of docs/safety.md (SR-3), from the model (not the C)."""
    model = ArmModel(arm)
    return np.array(ca.DM(model.G(q))).ravel() - D_safe * np.asarray(dq)


# within the paper arm's joint limits (the law regular); a constant q with these rates is a frozen
# sensor after some 25 ticks (SR-13): the tests run fewer
_POSE = {"q": [0.3, -1.2, 0.3], "dq": [0.1, -0.2, 0.05], "x_d": [0.5, 0.3], "F_e": [0.0, 5.0]}


class Tick:
    """The generated C tick itself through ctypes (``runtime.CFunction``, the state kept here, no
    Python checks on the way: an invalid value reaches the C), the reference of the reaction."""

    def __init__(self, float32):
        self.fn = (CFunction(codegen.library_f32(), "hic_tick", real=np.float32) if float32
                   else CFunction(codegen.library("hic_tick"), "hic_tick"))
        self.xs = np.zeros(self.fn.inputs["xs"].size)

    def step(self, **inputs):
        self.fn.set(**inputs)
        out = self.fn(copy=True, xs=self.xs)
        self.xs = out["xs_next"].copy()
        return out


_VALID = {"M_d": 5.0, "W_v": 20.0, "tau_max": 40.0, "f_c": 100.0, "k_stale": 10.0}


@pytest.mark.parametrize("float32", [False, True])
@pytest.mark.parametrize("bad", [{"q": [np.nan, -1.2, 0.3]}, {"F_e": [0.0, np.inf]},
                                 {"M_d": [0.0, 5.0]},
                                 {"W_v": [20.0, -1.0, 20.0]}, {"tau_max": [40.0, np.nan, 40.0]},
                                 {"f_c": 600.0}, {"k_stale": 0.5}, {"F_seq": 2.5}, {"reset": 0.5}])
def test_bad_value_through_fmi_gives_the_safe_torque_and_the_latch(fmus, float32, bad):
    ctrl, ref = Slave(fmus[float32]), Tick(float32)
    for k in range(3):  # valid ticks first: the torque ramps, nothing latched
        out, want = ctrl.step(**_POSE, F_seq=k + 1, reset=0), ref.step(**_POSE, F_seq=k + 1,
                reset=0)
        assert not out["latched"] and not out["fault"] & 1
        np.testing.assert_array_equal(out["tau"], want["tau"])
    inputs = {**_POSE, "F_seq": 4, "reset": 0, **bad}
    out, want = ctrl.step(**inputs), ref.step(**inputs)
    assert out["latched"] and out["fault"] & 1, (bad, out)
    np.testing.assert_array_equal(out["tau"], want["tau"])  # bit for bit the generated C's reaction
    assert out["fault"] == int(want["fault"][0])
    if np.all(np.isfinite(inputs["q"])) and "tau_max" not in bad:
        # the paper's arm is horizontal (G = 0): the safe torque is -D_safe dq (O(0.2) N m); float32
        # rounds it to ~1e-8 N m, double evaluates the same expression apart (1e-12). The gravity
        # arm below checks G(q) too.
        D_safe = ControllerGains.paper(3).D_safe
        assert np.allclose(out["tau"], _safe_torque(ArmParams.paper(), inputs["q"], inputs["dq"],
                                                    D_safe), rtol=0,
                           atol=1e-6 if float32 else 1e-12)
    # still latched on a valid tick; a rising edge of reset clears it
    ctrl.set(**_VALID)
    assert ctrl.step(**_POSE, F_seq=5, reset=0)["latched"]
    assert not ctrl.step(**_POSE, F_seq=6, reset=1)["latched"]
    ctrl.close()


def test_a_step_other_than_dt_is_refused(fmus):
    logged = []
    ctrl = Slave(fmus[False], logger=logged.append)
    with pytest.raises(FMICallException, match="fmi2DoStep failed with status 3"):
        ctrl.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=2e-3)
    assert logged == [
        b"communicationStepSize 0.002 s is not the tick's dt = 0.001 s: each doStep is one tick"]
    ctrl.step(**_POSE, F_seq=1)  # dt itself is one tick
    ctrl.close()


def test_state_get_set_and_reset(fmus):
    ctrl = Slave(fmus[False])
    first = ctrl.step(**_POSE, F_seq=1)
    state = ctrl.fmu.getFMUstate()
    a = [ctrl.step(**_POSE, F_seq=k)["tau"] for k in (2, 3, 4)]
    ctrl.fmu.setFMUstate(state)
    b = [ctrl.step(**_POSE, F_seq=k)["tau"] for k in (2, 3, 4)]
    np.testing.assert_array_equal(a, b)  # the same ticks from the same state: the same torques
    assert not np.array_equal(a[0], a[2])  # the torque ramps (rate limit): the state matters
    ctrl.fmu.freeFMUstate(state)
    ctrl.fmu.reset()
    ctrl.fmu.setupExperiment(startTime=0.0)
    ctrl.fmu.enterInitializationMode()
    ctrl.fmu.exitInitializationMode()
    ctrl.t = 0.0
    # back at the start
    np.testing.assert_array_equal(ctrl.step(**_POSE, F_seq=1)["tau"], first["tau"])
    ctrl.close()


@pytest.mark.parametrize("float32", [False, True])
def test_the_fmu_builds_from_its_own_sources(fmus, tmp_path, float32):
    with zipfile.ZipFile(fmus[float32]) as z:
        z.extractall(tmp_path)
    src = sorted((tmp_path / "sources").glob("*.c"))
    assert {p.name for p in src} == {"hic_fmu.c", "hic_fmu_tick.c",
                                     "hic_tick_f32.c" if float32 else "hic_tick.c"}
    flags = fmu_cflags(float32)
    assert {"-std=c99", "-Wall", "-Wextra", "-Werror"} <= set(flags) and (
        "-Wdouble-promotion" in flags) == float32
    so = tmp_path / "rebuilt.so"
    proc = subprocess.run([compiler(), *flags, *map(str, src), "-o", str(so), "-lm"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    symbols = subprocess.run(["nm", "-D", "--defined-only", str(so)], capture_output=True,
                             text=True).stdout
    # only the FMI API is exported
    assert "fmi2DoStep" in symbols and "hic_tick_work" not in symbols


def test_export_fmu_refuses_bad_input(tmp_path):
    with pytest.raises(ValueError, match="path must name a .fmu file"):
        export_fmu(tmp_path / "x.zip")
    with pytest.raises(ValueError, match="'nope' is no gain, tick parameter or tank parameter"):
        export_fmu(tmp_path / "x.fmu", gains={"nope": 1.0})
    with pytest.raises(ValueError, match="float32 must be True or False"):
        export_fmu(tmp_path / "x.fmu", float32="yes")
    assert not (tmp_path / "x.fmu").exists()


def test_cli_export_fmu(tmp_path, capsys):
    from hic_sym.cli import main

    out = tmp_path / "arm.fmu"
    assert main(["export", "fmu", "--out", str(out), "--float32", "--gain", "W_v=0.5"]) == 0
    md = read_model_description(str(out))
    assert md.coSimulation.modelIdentifier == "hic_tick_f32"
    assert float({v.name: v for v in md.modelVariables}["W_v[2]"].start) == 0.5
    assert "FMU" in capsys.readouterr().out
    assert main(["export", "c", "--out", str(tmp_path / "c"), "--float32"]) == 2


def test_another_fmus_guid_is_refused(fmus):
    md = read_model_description(fmus[False])
    fmu = FMU2Slave(guid="{00000000-0000-0000-0000-000000000000}",
                    unzipDirectory=extract(fmus[False]),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="wrong")
    with pytest.raises(Exception, match="Failed to instantiate"):
        fmu.instantiate()


def test_a_nan_on_a_gravity_arm_gives_gravity_held_and_damping(tmp_path):
    """On a vertical arm (the paper's with gravity 9.81) the latched torque is G(q) - D_safe dq from
    the model: gravity is held (O(10) N m here). Tolerance 1e-12: the same expression, double."""
    arm = ArmParams(**{**ArmParams.paper().as_dict(), "gravity": 9.81})
    ctrl = Slave(export_fmu(tmp_path / "g.fmu", params=arm)["path"])
    ctrl.step(**_POSE, F_seq=1, reset=0)
    out = ctrl.step(**{**_POSE, "F_e": [np.nan, 0.0]}, F_seq=2, reset=0)
    want = _safe_torque(arm, _POSE["q"], _POSE["dq"], ControllerGains.paper(3).D_safe)
    assert out["latched"] and np.abs(want).max() > 1.0
    np.testing.assert_allclose(out["tau"], want, rtol=0, atol=1e-12)
    ctrl.close()


def test_the_call_sequence_and_a_refused_set_are_enforced(fmus):
    """doStep before initialization or after terminate is refused (logged); a setReal with one bad
    value reference writes none of its values."""
    logged = []
    md = read_model_description(fmus[False])
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(fmus[False]),
                    modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="seq")
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(lambda env, inst, status, cat,
                                              msg: logged.append(msg))
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    fmu.instantiate(callbacks=callbacks)
    with pytest.raises(FMICallException, match="fmi2DoStep failed"):
        fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=1e-3)
    assert logged[-1] == b"fmi2DoStep before fmi2ExitInitializationMode"
    vr = {v.name: v.valueReference for v in md.modelVariables}
    with pytest.raises(FMICallException, match="fmi2SetReal failed"):
        fmu.setReal([vr["q[1]"], 99999], [0.777, 1.0])
    assert fmu.getReal([vr["q[1]"]]) == [0.0]  # untouched: nothing of a refused call is written
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=1e-3)
    fmu.terminate()
    with pytest.raises(FMICallException, match="fmi2DoStep failed"):
        fmu.doStep(currentCommunicationPoint=1e-3, communicationStepSize=1e-3)
    assert logged[-1] == b"fmi2DoStep after fmi2Terminate (fmi2Reset first)"
    fmu.freeInstance()


def test_a_guid_with_percent_signs_is_refused_not_crashed(fmus):
    """The refusal's message quotes the caller's GUID; a % in it is printed, not formatted (a
    '%s%s%s' GUID crashed the importer's logger before)."""
    logged = []
    md = read_model_description(fmus[False])
    fmu = FMU2Slave(guid="%s%s%s%n%x", unzipDirectory=extract(fmus[False]),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="pct")
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(lambda env, inst, status, cat,
                                              msg: logged.append(msg))
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    with pytest.raises(Exception, match="Failed to instantiate"):
        fmu.instantiate(callbacks=callbacks)
    assert logged == [f"GUID %%s%%s%%s%%n%%x is not this FMU's {md.guid}".encode()]


def test_the_sensor_counter_wraps_as_the_device_takes_it(fmus):
    """F_seq counting past 65535 (and from -1) is taken modulo 2^16, as sim.device.Device takes it:
    no stale-sensor fault (bit 32) across the wrap, the same torques as the C tick fed the wrapped
    counter (bit for bit)."""
    ctrl, ref = Slave(fmus[False]), Tick(False)
    for seq in (65533, 65534, 65535, 65536, 65537, 131071, 131072):
        out, want = ctrl.step(**_POSE, F_seq=seq, reset=0), ref.step(**_POSE, F_seq=seq % 65536,
                reset=0)
        assert not out["fault"] & (1 | 32) and not out["latched"]
        np.testing.assert_array_equal(out["tau"], want["tau"])
    ctrl.close()


def test_vector_gains_of_any_entries_are_start_values(tmp_path):
    """S = (1, 0), the HIC study's own selection, and a number for W_v (every joint) become the
    FMU's per-entry start values (the C's compiled defaults play no part: the FMU sets every input),
    and the FMU's own documentation lists them."""
    path = export_fmu(tmp_path / "s.fmu", gains={"S": (1.0, 0.0), "W_v": 0.1})["path"]
    start = {v.name: float(v.start) for v in read_model_description(path).modelVariables
             if v.start is not None}
    assert (start["S[1]"], start["S[2]"]) == (1.0, 0.0) and start["W_v[3]"] == 0.1
    with zipfile.ZipFile(path) as z:
        doc = z.read("documentation/README.md").decode()
    assert "| `S[2]` |" in doc and "output_interval=dt" in doc
    ctrl = Slave(path)
    assert np.all(np.isfinite(ctrl.step(**_POSE, F_seq=1)["tau"]))
    ctrl.close()


def test_docs_fmu_table_is_the_code_table():
    """docs/fmu.md's variable table equals the one drawn from the variables the FMU is built with
    (value references, starts, ranges, units): regenerate it with
    codegen.fmu_variables.docs_table()."""
    from hic_sym.codegen.fmu_variables import docs_table

    page = (Path(__file__).resolve().parents[1] / "docs" / "fmu.md").read_text()
    assert docs_table() in page, (
        "docs/fmu.md's variable table is stale: run python -m hic_sym.docs_tables")


def test_the_model_description_carries_the_gain_interface_version(fmus):
    """The tick FMU's ``version`` attribute and description say the gains' interface version
    (``control.gain_spec.INTERFACE_VERSION``: the order of the gain parameters), as docs/fmu.md
    does."""
    import xml.etree.ElementTree as ET

    from hic_sym.codegen.fmu import gain_version
    from hic_sym.control.gain_spec import INTERFACE_VERSION

    assert gain_version() == f"gain interface {INTERFACE_VERSION}"
    for path in fmus.values():
        with zipfile.ZipFile(path) as z:
            root = ET.fromstring(z.read("modelDescription.xml"))
        assert root.get("version") == gain_version(), path
        assert gain_version() in root.get("description"), path
    page = (Path(__file__).resolve().parents[1] / "docs" / "fmu.md").read_text()
    assert f"`version` attribute is the gains' interface version, `{gain_version()}`" in page


@pytest.mark.parametrize("float32", [False, True])
def test_a_force_offset_in_free_space_latches_through_the_fmu(fmus, float32):
    """Issue 38's force-sensor hazard closed through the FMU (fmpy) on the package's plant, the
    paper's arm in free space: S = (1, 0), F_d = 0, the hand held where it starts, a 20 N bias on
    the force axis from t = 0.3 s. The momentum observer (SR-17) latches within the issue's 50 ms
    (bit 1024; 9 ms through Device, tests/test_supervisor_loop.py), the hand never faster than
    v_max + 10 % and within 5 cm of where it was, as through the package's own Device."""
    ctrl = Slave(fmus[float32])
    sense, plant = c_function("hic_plant_sense"), c_function("hic_plant_step")
    sense.set(wall=[0.0, 0.0, 0.0])
    plant.set(wall=[0.0, 0.0, 0.0], h=ctrl.dt)
    s = np.array(prepare("ic", True, {}).args["s0"], dtype=float).ravel()
    n = s.size // 2
    s[n:] = 0.0
    model, x0 = ArmModel(ArmParams.paper()), np.array(sense(s=s)["x"], dtype=float).ravel()
    X, speed, faults = [], [], []
    for k in range(600):
        t = k * ctrl.dt
        out = ctrl.step(q=s[:n], dq=s[n:], x_d=x0, dx_d=0.0, ddx_d=0.0, F_d=0.0, S=[1.0, 0.0],
                        F_e=[0.0, 20.0 if t >= 0.3 else 0.0], F_seq=k + 1)
        X.append(np.array(sense(s=s)["x"], dtype=float).ravel())
        speed.append(float(np.linalg.norm(np.asarray(model.J(s[:n]), dtype=float) @ s[n:])))
        faults.append(out["fault"])
        s = np.asarray(plant(s=s, tau=out["tau"])["s_next"], dtype=float).ravel().copy()
    ctrl.close()
    faults = np.array(faults)
    first = np.flatnonzero(faults & 1)
    assert first.size and faults[first[0]] & 1024 and 0.3 < first[0] * ctrl.dt <= 0.35, first[:1]
    from hic_sym.control.tick import TICK_DEFAULTS

    assert max(speed) <= 1.1 * TICK_DEFAULTS["v_max"] and np.all(faults[first[0]:] & 1)
    assert np.linalg.norm(np.array(X) - X[300], axis=1).max() <= 0.05
