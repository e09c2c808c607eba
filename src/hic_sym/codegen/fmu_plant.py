"""``hic-sym export fmu --plant``: the arm's plant as an FMI 2.0 co-simulation FMU (docs/fmu.md),
the other side of the tick's FMU (``codegen.fmu``) in an FMI master's loop.

The plant is what the package's device loop steps between ticks (``sim.device.run``): the arm's
rigid-body dynamics (``ArmModel.fd``, with the joints' friction when the arm has some) against the
compliant wall (``sim.environment``), one classical RK4 step of h with the torque held and the wall
acting at every stage. Its C is the package's own ``hic_plant_step`` and ``hic_plant_sense``
(``sim.plant.build_plant_step``, as ``codegen.build.unit_functions`` makes them for the arm,
written by ``write_units``; double), wrapped by the tick's wrapper (``firmware/hic_fmu.c``) with
``firmware/hic_fmu_plant.c``, packed by ``codegen.fmu.pack_fmu``.

Its variables: the input tau (one per joint); the parameters y_wall, K_e, B_e (tunable: the wall may
change, or give way, between steps) and h, q0, dq0 (fixed), their starts the scenario's; the outputs
q, dq, F_e (the force the hand exerts on the wall: what the tick's force input reads) and x (the
hand), read at the state under the wall as it is. Each ``doStep`` of m h (m a whole number) is m RK4
steps.
"""

from __future__ import annotations

import hashlib
import math
import tempfile
from pathlib import Path

from hic_sym.arm.params import ArmParams
from hic_sym.codegen.build import BuildConfig, source_hash, unit_functions, write_units
from hic_sym.codegen.fmu import FmuSpec, check_fmu_path, config_header, fmu_guid, pack_fmu
from hic_sym.codegen.fmu_variables import FmuVariable, variables_table
from hic_sym.control.ranges import TICK_RANGES, Range
from hic_sym.progress import note
from hic_sym.sim.scenarios import Scenario
from hic_sym.sim.scenarios import scenario as named_scenario

__all__ = ["PLANT_MODEL", "PLANT_FUNCTIONS", "PLANT_OUTPUTS", "plant_scenario", "plant_variables",
           "export_plant_fmu"]

PLANT_MODEL = "hic_plant"
"""The plant FMU's model identifier (its binary, ``binaries/linux64/hic_plant.so``) and its C
unit."""
PLANT_FUNCTIONS = ("hic_plant_sense", "hic_plant_step")
"""The package's generated plant Functions the FMU runs (the device loop's, ``sim.device.run``)."""
PLANT_OUTPUTS = ("q", "dq", "F_e", "x")
"""The plant FMU's outputs, in value-reference order."""
# the plant's step h is the tick's dt in the device loop: the same valid steps
_H = TICK_RANGES["dt"]
_WALL = (
    ("y_wall", Range(-math.inf, math.inf, "m"),
     "the wall's surface, the floor y = y_wall below the hand"),
         ("K_e", Range(0.0, math.inf, "N/m"), "the wall's stiffness (0: no wall); valid >= 0"),
         ("B_e", Range(0.0, math.inf, "N s/m"), "the wall's damping; valid >= 0"))
_OUT = {"q": ("rad", "the joint's angle"), "dq": ("rad/s", "the joint's rate"),
        "F_e": ("N",
                "the force the hand exerts on the wall (the tick's F_e, as its sensor reads it)"),
        "x": ("m", "the hand's position in the arm's plane")}


def plant_scenario(params: ArmParams, scenario: Scenario | None = None) -> Scenario:
    """The scenario whose wall, step h and start state the plant FMU starts from: ``scenario``, or
    for the paper's arm the paper's HIC study (``sim.scenarios.scenario("hic")``); its q0 (and dq0)
    must have one entry per joint. ValueError otherwise, naming the scenario."""
    if scenario is None:
        if params != ArmParams.paper():
            raise ValueError(
                f"the plant FMU of a {params.n}-joint arm ({', '.join(params.names())}) "
                f"starts from a "
                "scenario's wall, step and start pose: give the arm's scenario "
                "(--scenario-file FILE)")
        scenario = named_scenario("hic")
    if not isinstance(scenario, Scenario):
        raise ValueError(f"scenario must be a Scenario, got {type(scenario).__name__}")
    if len(scenario.q0) != params.n:
        raise ValueError(
            f"scenario {scenario.name}: q0 has {len(scenario.q0)} angles, the "
            f"arm has {params.n} joints ({', '.join(params.names())})")
    return scenario


def _start_rates(params: ArmParams, sc: Scenario) -> list[float]:
    """dq0 as the device loop takes it (``sim.runs.prepare``): the scenario's, or zeros if it has
    another length."""
    return [float(v) for v in sc.dq0] if len(sc.dq0) == params.n else [0.0] * params.n


def plant_variables(params: ArmParams, scenario: Scenario) -> list[FmuVariable]:
    """The plant FMU's scalar variables, in value-reference order: the input tau, the wall's
    parameters, h, q0 and dq0 (their starts ``scenario``'s), then ``PLANT_OUTPUTS``' entries."""
    n, wall = params.n, scenario.wall
    rows = [(f"tau[{j + 1}]", "input", "continuous", 0.0, None,
             f"the torque on {name}, held over each step",
             "N m") for j, name in enumerate(params.names())]
    rows += [(name, "parameter", "tunable", getattr(wall, name), r, text, "") for name, r,
             text in _WALL]
    rows.append(("h", "parameter", "fixed", float(scenario.h), _H,
                 "the plant's RK4 step; a doStep is a whole number of them (the device loop's: the "
                 "tick's dt); valid (0, 1]", ""))
    rows += [(f"q0[{j + 1}]", "parameter", "fixed", float(scenario.q0[j]), None,
              f"{name}'s angle at the start", "rad") for j, name in enumerate(params.names())]
    rows += [(f"dq0[{j + 1}]", "parameter", "fixed", v, None, f"{name}'s rate at the start",
              "rad/s")
             for j, (name, v) in enumerate(zip(params.names(), _start_rates(params, scenario)))]
    for name in PLANT_OUTPUTS:
        unit, text = _OUT[name]
        size = 2 if name in ("F_e", "x") else n
        rows += [(f"{name}[{j + 1}]", "output", "continuous", None, None, text, unit)
                 for j in range(size)]
    return [FmuVariable(name, vr, caus, var, "Real", start, r, text, unit)
            for vr, (name, caus, var, start, r, text, unit) in enumerate(rows)]


def _plant_config(params: ArmParams, variables: list[FmuVariable], fns, guid: str) -> str:
    """The plant's ``hic_fmu_config.h``: in[] is (tau, y_wall, K_e, B_e, h, q0, dq0), out[] (q, dq,
    F_e, x)."""
    n = params.n
    vr = {v.name: v.vr for v in variables}
    macros = [f"#define HIC_FMU_NQ {n}", f"#define HIC_FMU_VR_TAU {vr['tau[1]']}",
              f"#define HIC_FMU_VR_WALL {vr['y_wall']} /* y_wall, K_e, B_e: the "
              f"plant Functions' wall */",
              f"#define HIC_FMU_VR_H {vr['h']}",
              f"#define HIC_FMU_VR_S0 {vr['q0[1]']} /* q0 then dq0: s at the start */",
              f"#define HIC_FMU_H_HI {float(_H.hi)!r} /* control.ranges.TICK_RANGES['dt'] */",
              f"#define HIC_FMU_OUT_F_E {2 * n}", f"#define HIC_FMU_OUT_X {2 * n + 2}"]
    return config_header(guid, PLANT_MODEL, f"{PLANT_MODEL}.h", variables, fns, 2 * n, 2 * n + 4,
                         list(range(2 * n + 4)), 4 * n, macros)


def _readme(variables: list[FmuVariable], text: str, scenario: Scenario) -> str:
    lost = ("" if math.isinf(scenario.wall.t_loss) else
            f" The scenario's wall gives way at {scenario.wall.t_loss:g} s: the FMU has no clock "
            "for it; set K_e and B_e to 0 from the first step at or after that time, "
            "as the device loop does.")
    return "\n".join([
        f"# {PLANT_MODEL}: an FMI 2.0 co-simulation FMU of hic_sym's plant", "", text + ".", "",
        "- Each `fmi2DoStep` of m h (m a whole number, within a relative 1e-6) is m classical RK4 "
        "steps of h with the input `tau` held; any other step is refused (fmi2Error, logged).",
        "- The outputs are read at the state: `q`, `dq`, and `F_e`, `x` under the wall's "
        "parameters as they are (tunable: a master may change the wall between steps)." + lost,
        "- A non-finite input or parameter, a negative K_e or B_e, or h outside (0, 1] s refuses "
        "the step; so does a state that is no longer finite (the plant diverged). The state stays "
        "where the step began.",
        "- Closed with the tick's FMU (`hic-sym export fmu`): each step, the tick's q, dq, F_e "
        "from this FMU's outputs, this FMU's tau from the tick's; the tick's references and F_seq "
        "from the master.", "",
        *variables_table(variables), ""])


def export_plant_fmu(path, params: ArmParams | None = None,
                     scenario: Scenario | None = None) -> dict:
    """Write the FMI 2.0 co-simulation FMU of ``params``' plant (default: the paper's arm) and its
    wall to ``path`` (a ``.fmu`` file), the start values ``plant_scenario(params, scenario)``'s
    wall, step h, q0 and dq0. Returns what it wrote: the path, the GUID, the model identifier, the
    source hash, the variables and their start values."""
    params = ArmParams.paper() if params is None else params
    if not isinstance(params, ArmParams):
        raise ValueError(f"params must be an ArmParams, got {type(params).__name__}")
    path = check_fmu_path(path)
    sc = plant_scenario(params, scenario)
    config = BuildConfig(ctrl=params)
    digest = hashlib.sha256((source_hash(config) + PLANT_MODEL).encode()).hexdigest()
    fns = [f for f in unit_functions(config, ("hic_closed_loop",))["hic_closed_loop"]
           if f.name() in PLANT_FUNCTIONS]
    variables = plant_variables(params, sc)
    start = {v.name: v.start for v in variables if v.start is not None}
    guid = fmu_guid(digest, PLANT_MODEL, start)
    note(f"hic-sym: building the plant FMU {PLANT_MODEL} (double) for arm {digest[:12]}...")
    if not math.isinf(sc.wall.t_loss):
        note(
            f"hic-sym: note: the scenario's wall gives way at {sc.wall.t_loss:g} s; the "
            f"FMU has no clock for it: "
            "set K_e and B_e to 0 from then on (its documentation says so)")
    with tempfile.TemporaryDirectory(prefix="hic_plant.") as tmp:
        write_units({PLANT_MODEL: fns}, Path(tmp), digest,
                    {**config.describe(), "fmu": PLANT_MODEL})
        generated = {name: (Path(tmp) / name).read_bytes()
                     for name in (f"{PLANT_MODEL}.c", f"{PLANT_MODEL}.h")}
    friction = "with its joints' friction" if params.has_friction else "without friction"
    text = (
        f"hic_sym's plant for a {params.n}-joint arm ({', '.join(params.names())}), {friction}, "
        f"against the wall of the scenario {sc.name}, source hash {digest[:12]}: each "
        f"doStep is whole RK4 steps of h")
    pack_fmu(path, FmuSpec(PLANT_MODEL, guid, variables, generated, "hic_fmu_plant.c",
                           _plant_config(params, variables, fns, guid), text,
                           _readme(variables, text, sc), float(sc.h),
                           "a refused call: the step size, an invalid input or parameter, a "
                           "diverged state, a value "
                           "reference, a fixed parameter after initialization"))
    return {"path": str(path), "guid": guid, "model_identifier": PLANT_MODEL, "source_hash": digest,
            "variables": [v.name for v in variables], "start": start}
