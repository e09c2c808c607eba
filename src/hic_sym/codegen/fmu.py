"""``hic-sym export fmu``: the device tick ``hic_tick`` of one arm as an FMI 2.0 co-simulation FMU
(docs/fmu.md), for Simulink, OpenModelica, Dymola, dSPACE VEOS or fmpy; and the FMU machinery the
plant's FMU (``codegen.fmu_plant``) shares: the variables, the model description, the wrapper's
configuration header, the build and the zip (``pack_fmu``).

An FMU is a zip of ``modelDescription.xml``, ``sources/`` (the model's generated C, the hand-written
wrapper ``firmware/hic_fmu.c`` with ``hic_fmu.h`` and the model's side of it, ``hic_fmu_tick.c`` or
``hic_fmu_plant.c``, the ``hic_fmu_config.h`` written here and the FMI 2.0 headers),
``binaries/linux64/<model>.so`` built here from those sources, and ``documentation/README.md``.

The tick's FMU: the tick as ``codegen.export.export_c`` generates it, double or float32. Every entry
of the tick's inputs but the state ``xs`` is one scalar variable (``q[1]``, ``W_c``, ...): the state
and the references are inputs, the gains and the tick parameters parameters (defaults, the ranges of
``control.ranges`` as min/max, units); tau, fault, latched and F_f are outputs. Each ``doStep``
whose step equals ``dt`` is one tick; any other step is refused (fmi2Error, logged).
"""

from __future__ import annotations

import io
import json
import platform
import shutil
import subprocess
import tempfile
import uuid
import zipfile
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

from hic_sym.arm.params import ArmParams
from hic_sym.codegen.build import BuildError, atomic_write, compiler
from hic_sym.codegen.export import export_c, export_defaults
from hic_sym.codegen.fmu_variables import (
    FMU_OUTPUTS,
    FmuVariable,
    fmu_variables,
    variables_table,
    xml_number,
)
from hic_sym.control.faults import TICK_FAULT_BITS
from hic_sym.control.gain_spec import INTERFACE_VERSION
from hic_sym.control.ranges import (
    SEQ_MODULUS,
    TICK_RANGES,
)
from hic_sym.control.tick import TICK_INPUTS, TICK_OUTPUTS, build_tick
from hic_sym.layout import Layout
from hic_sym.progress import note

__all__ = ["FMU_HEADERS", "fmu_cflags", "check_fmu_path", "fmu_guid", "config_header", "FmuSpec",
           "pack_fmu", "gain_version", "export_fmu"]

FMU_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
"""The FMI 2.0 headers (the Modelica Association's, 2-clause BSD; copied from fmpy 0.3.32's c-code/,
whose fmi2Functions.h always exports the functions and adds no prefix), in ``firmware/``."""
_FIRMWARE = Path(__file__).resolve().parent / "firmware"


def _model_description(variables: list[FmuVariable], guid: str, model: str, sources: list[str],
                       step: float, description: str, refused: str, version: str | None = None
                       ) -> str:
    """The FMI 2.0 co-simulation model description; ``refused``: what a refused call is, for the log
    category; ``version``: the model's ``version`` attribute (None: none)."""
    units = sorted({v.units for v in variables if v.units})
    index = {v.vr: k + 1 for k, v in enumerate(variables)}
    outputs = [v for v in variables if v.causality == "output"]
    unknowns = "\n".join(f'      <Unknown index="{index[v.vr]}"/>' for v in outputs)
    files = "\n".join(f"        <File name={quoteattr(s)}/>" for s in sources)
    version_attr = "" if version is None else f" version={quoteattr(version)}"
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName={quoteattr(model)} guid={quoteattr(guid)}
  description={quoteattr(description)}{version_attr} generationTool="hic_sym (hic_sym.codegen.fmu)"
  variableNamingConvention="structured" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier={quoteattr(model)} canHandleVariableCommunicationStepSize="false"
    canGetAndSetFMUstate="true" canSerializeFMUstate="false"
    canNotUseMemoryManagementFunctions="false" canBeInstantiatedOnlyOncePerProcess="false"
    canInterpolateInputs="false" maxOutputDerivativeOrder="0">
    <SourceFiles>
{files}
    </SourceFiles>
  </CoSimulation>
  <UnitDefinitions>
{chr(10).join(f"    <Unit name={quoteattr(u)}/>" for u in units)}
  </UnitDefinitions>
  <LogCategories>
    <Category name="logStatusError" description={quoteattr(refused)}/>
  </LogCategories>
  <DefaultExperiment startTime="0" stepSize="{xml_number(step)}"/>
  <ModelVariables>
{chr(10).join(v.xml() for v in variables)}
  </ModelVariables>
  <ModelStructure>
    <Outputs>
{unknowns}
    </Outputs>
    <InitialUnknowns>
{unknowns}
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""


def _c_array(ctype: str, name: str, values) -> tuple[str, str]:
    """A table's declaration (every file of the wrapper) and its definition (hic_fmu.c's,
    HIC_FMU_TABLES)."""
    return (f"extern const {ctype} {name}[{len(values)}];",
            f"const {ctype} {name}[{len(values)}] = {{{', '.join(values)}}};")


def config_header(guid: str, model: str, header: str, variables: list[FmuVariable], fns, n_xs: int,
                  n_out: int,
                  out_var: list[int], n_scratch: int, macros: list[str],
                  tables: list[tuple] = ()) -> str:
    """``hic_fmu_config.h``, the wrapper's view of one model (``firmware/hic_fmu.h``): the GUID, the
    sizes of in[] (every input and parameter, vr = position), xs (``n_xs``), out[] (``n_out``) and
    the model's scratch, the work sizes of the generated Functions ``fns`` (the largest), the start
    values, names and fixed flags of in[], where output variable k lives in out[] (``out_var``),
    then the model's own ``macros`` (lines) and ``tables`` ((C type, name, values as text), declared
    and defined as the others)."""
    inputs = [v for v in variables if v.causality != "output"]
    n_real_out = sum(v.causality == "output" and v.type == "Real" for v in variables)
    sz = {k: max(int(getattr(f, f"sz_{k}")()) for f in fns) for k in ("arg", "res", "iw", "w")}
    arrays = [_c_array("double", "hic_fmu_start", [f"{v.start:.17g}" for v in inputs]),
              _c_array("char* const", "hic_fmu_in_name", [json.dumps(v.name) for v in inputs]),
              _c_array("int", "hic_fmu_fixed", [str(int(v.variability == "fixed"))
                                                for v in inputs]),
              _c_array("int", "hic_fmu_out_var", [str(k) for k in out_var]),
              *(_c_array(*t) for t in tables)]
    return "\n".join([
        f"/* hic_sym: the FMU {model}'s variables for the wrapper (written by "
        f"hic_sym.codegen.fmu). */",
        "#ifndef HIC_FMU_CONFIG_H", "#define HIC_FMU_CONFIG_H", f'#include "{header}"',
        "typedef casadi_real hic_real;", f'#define HIC_FMU_GUID "{guid}"',
        f'#define HIC_FMU_MODEL "{model}"',
        f"#define HIC_FMU_N_IN {len(inputs)} /* the inputs and parameters: in[], vr = position */",
        f"#define HIC_FMU_NXS {n_xs}", f"#define HIC_FMU_N_OUT {n_out}",
        f"#define HIC_FMU_N_SCRATCH {n_scratch}",
        f"#define HIC_FMU_VR_OUT {len(inputs)} /* output variable k has vr HIC_FMU_VR_OUT + k */",
        f"#define HIC_FMU_N_REAL_OUT {n_real_out}",
        *(f"#define HIC_FMU_SZ_{k.upper()} {v}" for k, v in sz.items()), *macros,
        *(a[0] for a in arrays), "#ifdef HIC_FMU_TABLES", *(a[1] for a in arrays), "#endif",
        "#endif", ""])


def _tick_config(fn, variables: list[FmuVariable], guid: str, model: str) -> str:
    """The tick's ``hic_fmu_config.h``: where each variable lives in the tick's inputs and
    outputs."""
    n_args = len(TICK_INPUTS) - 1
    in_sizes = [fn.size1_in(i) for i in range(n_args)]
    out_sizes = [fn.size1_out(i) for i in range(fn.n_out())]
    ins = Layout.of(**dict(zip(TICK_INPUTS[:n_args], in_sizes)))
    outs = Layout.of(**dict(zip(TICK_OUTPUTS, out_sizes)))
    out_pos = [j for name in FMU_OUTPUTS for j in range(outs[name].start, outs[name].stop)]
    vr = {v.name: v.vr for v in variables}
    macros = [
        f"#define HIC_FMU_N_IN_ARGS {n_args} /* the tick's inputs before xs; "
        f"their entries are in[] */",
        f"#define HIC_FMU_XS_ARG {n_args}", f"#define HIC_FMU_SEQ_ARG {TICK_INPUTS.index('F_seq')}",
        f"#define HIC_FMU_N_OUT_ARGS {fn.n_out()}",
        f"#define HIC_FMU_XS_RES {TICK_OUTPUTS.index('xs_next')}",
        f"#define HIC_FMU_VR_DT {vr['dt']}", f"#define HIC_FMU_VR_SEQ {vr['F_seq']}",
        f"#define HIC_FMU_SEQ_MODULUS {float(SEQ_MODULUS)!r} /* control.ranges.SEQ_MODULUS */",
        f"#define HIC_FMU_DT_LO {float(TICK_RANGES['dt'].lo)!r} /* "
        f"control.ranges.TICK_RANGES['dt'] */",
        f"#define HIC_FMU_DT_HI {float(TICK_RANGES['dt'].hi)!r}",
        f"#define HIC_FMU_VR_FAULT {vr['fault']}", f"#define HIC_FMU_VR_LATCHED {vr['latched']}"]
    tables = [("int", "hic_fmu_in_offset", [str(ins.index(k)) for k in ins]),
              ("int", "hic_fmu_out_offset", [str(outs.index(k)) for k in outs])]
    return config_header(guid, model, f"{model}.h", variables, [fn], fn.size1_in(n_args),
                         outs.size, out_pos, 1,
                         macros, tables)


def fmu_cflags(float32: bool = False) -> list[str]:
    """The flags the FMU's binary is built with (and its sources are checked with): C99, every
    warning an error (and no hidden double in the float32 build), only the fmi2 functions
    exported."""
    return (["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror"] + ["-Wdouble-promotion"] * float32
            + ["-fPIC", "-shared", "-fvisibility=hidden"])


def _compile(src: Path, sources: list[str], so_path: Path, float32: bool) -> None:
    cc = compiler()
    if shutil.which(cc) is None:
        raise BuildError(f"no C compiler: {cc!r} was not found (set $CC)")
    so_path.parent.mkdir(parents=True, exist_ok=True)
    cmd = [cc, *fmu_cflags(float32), *sources, "-o", str(so_path), "-lm"]
    proc = subprocess.run(cmd, cwd=src, capture_output=True, text=True)
    if proc.returncode != 0:
        raise BuildError(f"compiling the FMU failed ({' '.join(cmd)}):\n{proc.stderr.strip()}")


def _fmu_readme(variables: list[FmuVariable], model: str, text: str) -> str:
    """The tick FMU's own documentation: the step rule, the safety reaction, every variable."""
    return "\n".join([
        f"# {model}: an FMI 2.0 co-simulation FMU of hic_sym's device tick", "", text + ".", "",
        "- Each `fmi2DoStep` whose communication step is the parameter `dt` (default 1 ms) is one "
        "tick; any other step is refused (fmi2Error, logged). With fmpy's `simulate_fmu`, pass "
        "`output_interval=dt`.",
        "- A NaN or out-of-range input or parameter gives, on that tick, the safe "
        "torque G(q) - D_safe dq "
        "(scaled into tau_max), `latched` true and fault bit 1; the latch clears on "
        "a rising edge of `reset` on a tick whose inputs are all valid.",
        "- Fault bits (`fault`, the tick's table `control.faults.TICK_FAULT_BITS`): "
        + "; ".join(f"{bit} {text}" for bit, text in TICK_FAULT_BITS.items()) + ".",
        "- `F_seq`, the force sensor's counter, is taken modulo 2^16 (it may keep counting).", "",
        *variables_table(variables), ""])


def check_fmu_path(path) -> Path:
    """``path`` as a Path if it names a ``.fmu`` file and this machine builds the FMU's linux64
    binary; ValueError otherwise."""
    path = Path(path)
    if path.suffix != ".fmu":
        raise ValueError(f"path must name a .fmu file, got {str(path)!r}")
    if platform.system() != "Linux" or platform.machine() not in ("x86_64", "AMD64"):
        raise ValueError(
            f"the FMU carries a linux64 binary, built here: this is {platform.system()} "
            f"{platform.machine()}, not Linux x86_64")
    return path


def fmu_guid(digest: str, model: str, start) -> str:
    """The FMU's GUID: a UUID 5 of the sources' hash, the model and the start values (the same FMU,
    the same GUID)."""
    return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, json.dumps([digest, model, start],
            sort_keys=True, default=list))) + "}"


@dataclass(frozen=True)
class FmuSpec:
    """What one FMU is made of (``pack_fmu``).

    Attributes
    ----------
    model
        the model identifier (the binary's name).
    guid
        its GUID (``fmu_guid``).
    variables
        its scalar variables, in value-reference order.
    generated
        the model's generated sources, file name -> bytes (its ``.c`` files are compiled).
    model_file
        the wrapper's model side in ``firmware/`` (``hic_fmu_tick.c``, ``hic_fmu_plant.c``).
    config
        the wrapper's ``hic_fmu_config.h`` (``config_header``).
    description
        the model description's one line.
    readme
        ``documentation/README.md``.
    step
        the default experiment's step (s).
    refused
        what a refused call is, in words (the log category's description).
    float32
        the binary built with ``fmu_cflags(True)``.
    version
        the model description's ``version`` attribute (the tick's: ``gain_version``), or None.
    """

    model: str
    guid: str
    variables: list
    generated: dict
    model_file: str
    config: str
    description: str
    readme: str
    step: float
    refused: str
    float32: bool = False
    version: str | None = None


def pack_fmu(path: Path, spec: FmuSpec) -> None:
    """Build and write the FMU ``spec`` to ``path``: ``sources/`` (the generated files, the wrapper
    ``hic_fmu.c`` and ``hic_fmu.h``, the model's side of it, the configuration header and the FMI
    headers), the linux64 binary built from them with ``fmu_cflags(spec.float32)``, the model
    description and the documentation; written atomically."""
    with tempfile.TemporaryDirectory(prefix="hic_fmu.") as tmp:
        tmp = Path(tmp)
        src = tmp / "sources"
        src.mkdir()
        for name, data in spec.generated.items():
            (src / name).write_bytes(data)
        for name in ("hic_fmu.c", "hic_fmu.h", spec.model_file, *FMU_HEADERS):
            shutil.copy(_FIRMWARE / name, src / name)
        (src / "hic_fmu_config.h").write_text(spec.config)
        sources = ["hic_fmu.c", spec.model_file, *sorted(
            n for n in spec.generated if n.endswith(".c"))]
        so = tmp / "binaries" / "linux64" / f"{spec.model}.so"
        _compile(src, sources, so, spec.float32)
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml", _model_description(
                spec.variables, spec.guid, spec.model, sources, spec.step, spec.description,
                spec.refused, spec.version))
            for f in sorted(src.iterdir()):
                z.write(f, f"sources/{f.name}")
            z.write(so, f"binaries/linux64/{spec.model}.so")
            z.writestr("documentation/README.md", spec.readme)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, buf.getvalue())


def gain_version() -> str:
    """The tick FMU's ``version`` attribute: the version of the gains' argument order
    (``control.gain_spec.INTERFACE_VERSION``, also in the generated manifest), as
    ``"gain interface <version>"``; its parameters' value references follow that order."""
    return f"gain interface {INTERFACE_VERSION}"


def export_fmu(path, params: ArmParams | None = None, gains: dict | None = None,
               float32: bool = False,
               scenario=None, origin="given") -> dict:
    """Write the FMI 2.0 co-simulation FMU of ``params``' tick (default: the paper's arm) to
    ``path`` (a ``.fmu`` file), its parameters' start values
    ``codegen.export.export_defaults(params, gains, scenario, origin)``, the ones the sources
    compile in; ``float32``: the tick in single precision (``hic_tick_f32.c``). Returns what it
    wrote: the path, the GUID, the model identifier, the source hash, the variables."""
    params = ArmParams.paper() if params is None else params
    if not isinstance(params, ArmParams):
        raise ValueError(f"params must be an ArmParams, got {type(params).__name__}")
    if float32 not in (True, False):
        raise ValueError(f"float32 must be True or False, got {float32!r}")
    path = check_fmu_path(path)
    # the start values, entry by entry (any vector)
    d = export_defaults(params, gains, scenario, origin)
    model = "hic_tick_f32" if float32 else "hic_tick"
    fn = build_tick(params)  # its sizes and names; the values are the FMU's start values
    variables = fmu_variables(fn, d.values)
    with tempfile.TemporaryDirectory(prefix="hic_fmu.") as tmp:
        manifest = export_c(Path(tmp), params, gains, scenario, origin)  # the one generator
        generated = {name: (Path(tmp) / name).read_bytes() for name in (f"{model}.c", f"{model}.h")}
    digest = manifest["source_hash"]
    guid = fmu_guid(digest, model, d.values)
    note(
        f"hic-sym: building the FMU {model} ({'float32' if float32 else 'double'}) for arm "
        f"{digest[:12]}...")
    text = (
        f"hic_sym's device tick hic_tick ({'float32' if float32 else 'double'}) for a "
        f"{params.n}-joint arm "
        f"({', '.join(params.names())}), source hash {digest[:12]}, "
        f"{gain_version()}: each doStep of dt is one tick")
    pack_fmu(path, FmuSpec(model, guid, variables, generated, "hic_fmu_tick.c",
                           _tick_config(fn, variables, guid, model),
                           text, _fmu_readme(variables, model, text), d.values["dt"][0],
                           "a refused call: the step size, a value "
                           "reference, dt after initialization", float32, gain_version()))
    return {"path": str(path), "guid": guid, "model_identifier": model, "source_hash": digest,
            "float32": float32, "variables": [v.name for v in variables]}
