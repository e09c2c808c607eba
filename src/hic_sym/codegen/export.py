"""``hic-sym export c``: the controller and the tick of one arm as C sources to take away, made by
the package's one code generator (``codegen.build.unit_functions`` and ``write_units``, as
``generated/`` is): ``hic_controller.c/.h`` (double), ``hic_tick.c/.h`` (double) and
``hic_tick_f32.c/.h`` (float32, the device build), ``manifest.json`` with the sources' hash, and a
``README.md`` listing every input and output in order with its size, the defaults and where each
came from, and how to compile for a Cortex-M4F.

The defaults are compiled into the sources (``ExportDefaults``): every parameter input's value,
entry by entry, behind ``<name>_default_vec(i, v)``, and CasADi's ``<name>_default_in(i)`` returns
the one number of an input whose entries agree (NaN for one whose entries differ, which the law
refuses and latches on, so that a caller filling from ``default_in`` alone never runs other gains
silently). They are the paper's gains for the arm, then the scenario's (S, jla, dt = its step h),
then the gains given (a tuned gains file, ``--gain``), then the tick's parameters given."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import re
from pathlib import Path

import numpy as np

from hic_sym.arm.params import ArmParams
from hic_sym.codegen.build import (
    BuildConfig,
    atomic_write,
    source_hash,
    unit_functions,
    write_units,
)
from hic_sym.control.faults import FAULT_BITS, TICK_FAULT_BITS
from hic_sym.control.gain_spec import SAFETY_GAINS
from hic_sym.control.gains import ControllerGains, filled
from hic_sym.control.law import GAIN_NAMES
from hic_sym.control.tank import TankParams
from hic_sym.control.tick import TICK_DEFAULTS, TICK_PARAMS, check_tick_params
from hic_sym.progress import note

__all__ = ["c_interface", "EXPORT_UNITS", "DEFAULT_KEYS", "ExportDefaults", "export_defaults",
           "export_gains", "export_c", "defaults_c", "file_label"]

EXPORT_UNITS = ("hic_controller", "hic_tick")
# what an export's defaults may set
DEFAULT_KEYS = (*GAIN_NAMES, *TICK_PARAMS, *TankParams().__dict__)
_CORTEX_M4F = ("arm-none-eabi-gcc -std=c99 -O3 -fno-schedule-insns2 -fno-math-errno "
               "-mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard")
_HOST_CC = "gcc -std=c99 -O2 -Wall -Wextra -Werror"


def export_gains(params: ArmParams, overrides: dict | None = None) -> ControllerGains:
    """The gains the export documents as defaults: the paper's (with the arm's own torque limits,
    if it has them), then ``overrides`` (gain names only: ValueError names another key)."""
    fields = {f.name for f in dataclasses.fields(ControllerGains)}
    overrides = dict(overrides or {})
    for key in overrides:
        if key not in fields:
            raise ValueError(
                f"gains: {key!r} is not a gain of the controller (one of "
                f"{', '.join(sorted(fields))})")
    # a number fills a vector
    return dataclasses.replace(ControllerGains.for_arm(params), **filled(overrides, params.n))



@dataclasses.dataclass(frozen=True)
class ExportDefaults:
    """Every parameter input's default in the exported sources and where it came from.

    Attributes
    ----------
    values
        input name -> its entries (the gains, the tick's parameters, the tank's), in SI units.
    origins
        input name -> where its value came from, in words ("the paper's", "the scenario hic", "gains
        file g.json (sha256 ...)", "--gain", "--tick-param", ...).
    source
        one line for the whole: what the defaults are.
    """

    values: dict
    origins: dict
    source: str

    def digest(self) -> str:
        """SHA-256 of the values (what the sources compile in)."""
        return hashlib.sha256(json.dumps(self.values, sort_keys=True).encode()).hexdigest()


def file_label(path) -> str:
    """``path (sha256 <first 12 hex digits>)``: a file (a gains file, a scenario file) named with
    the hash of its bytes."""
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise ValueError(f"cannot read {str(path)!r}: {exc.strerror}") from None
    return f"{path} (sha256 {hashlib.sha256(data).hexdigest()[:12]})"


def _selection(S) -> str:
    """S as the exported README states it: its entries and what they make of each axis."""
    axes = ["position" if v == 1 else "force" for v in S]
    return (f"({', '.join(f'{v:g}' for v in S)}): {axes[0]} control along x, {axes[1]} along y"
            + (" (the paper's IC scenario; a --scenario-file or a gains file with S sets another)"
               if all(v == 1 for v in S) else ""))


def export_defaults(params: ArmParams, overrides: dict | None = None, scenario=None,
                    origin="given") -> ExportDefaults:
    """The exported sources' defaults for ``params``: the paper's gains (tau_max the arm's own
    efforts when it has them), the tick's defaults and the tank off; then ``scenario``'s S and jla
    and dt = its step h (a ``sim.scenarios.Scenario``; None: none); then ``overrides`` (gains, tick
    parameters and tank parameters by name), each labelled ``origin`` (one string, or a dict name ->
    string whose "scenario" entry says where the scenario came from). A key that is none of those,
    or a value out of its range: ValueError naming it."""
    overrides = dict(overrides or {})
    labels = {k: origin.get(k, "given") if isinstance(origin, dict) else origin for k in overrides}
    # the scenario's file, if it has one
    where = origin.get("scenario") if isinstance(origin, dict) else None
    tank = TankParams().__dict__
    unknown = [k for k in overrides if k not in DEFAULT_KEYS]
    if unknown:
        raise ValueError(
            f"defaults: {unknown[0]!r} is no gain, tick parameter or tank parameter (gains: "
            f"{', '.join(GAIN_NAMES)}; tick: {', '.join(TICK_PARAMS)}; tank: {', '.join(tank)})")
    origins = {k: "the package's (the safety layer)" if k in SAFETY_GAINS else "the paper's"
               for k in GAIN_NAMES}
    if params.tau_max is not None:
        origins["tau_max"] = "the arm's efforts"
    origins.update({k: "the tick's default" for k in TICK_PARAMS})
    origins.update({k: "the tank's default (off)" for k in tank})
    base = dict(TICK_DEFAULTS)
    scen = {}
    if scenario is not None:
        scen = {"S": tuple(float(v) for v in scenario.S), "jla": float(bool(scenario.jla))}
        label = f"the scenario {scenario.name}" + (f" ({where})" if where else "")
        origins.update({k: label for k in scen})
        base["dt"], origins["dt"] = float(scenario.h), f"{label}'s step h"
    g = export_gains(params, {**scen, **{k: v for k, v in overrides.items() if k in GAIN_NAMES}})
    tp = check_tick_params(**{**base, **{k: v for k, v in overrides.items() if k in TICK_PARAMS}})
    tk = TankParams(**{**tank, **{k: v for k, v in overrides.items() if k in tank}}).__dict__
    origins.update(labels)
    values = {k: [float(v) for v in np.atleast_1d(getattr(g, k))] for k in GAIN_NAMES}
    values.update({k: [float(v)] for k, v in {**tp, **tk}.items()})
    given = [o for o in dict.fromkeys(origins.values())
             if o not in ("the paper's", "the tick's default", "the package's (the safety layer)",
                                                                       "the tank's default (off)")]
    return ExportDefaults(values, origins, "the paper's gains" + "".join(f", {o}" for o in given))


def defaults_c(fn, defaults: ExportDefaults) -> str:
    """C for ``fn``'s defaults (``<name>_default_in`` and ``<name>_default_vec``), from
    ``defaults``; an input it does not name (the state, the references) defaults to zeros."""
    name, vals, start, scalars = fn.name(), [], [0], []
    for i in range(fn.n_in()):
        size = fn.size1_in(i) * fn.size2_in(i)
        v = defaults.values.get(fn.name_in(i), [0.0] * size)
        v = v * size if len(v) == 1 else v
        if len(v) != size:
            raise ValueError(f"{fn.name_in(i)}: {len(v)} default entries for an input of {size}")
        if not all(math.isfinite(x) for x in v):
            raise ValueError(f"{fn.name_in(i)}: a default is not finite: {v}")
        vals += v
        start.append(len(vals))
        scalars.append(repr(float(v[0])) if all(x == v[0] for x in v) else "(casadi_real)NAN")
    n = fn.n_in()
    lines = ", ".join(repr(float(x)) for x in vals)
    return f"""
/* hic_sym: every input's default, entry by entry: {defaults.source}.
   Input i's entries are
   {name}_defaults[{name}_default_start[i] .. {name}_default_start[i + 1] - 1]. */
static const casadi_real {name}_defaults[{len(vals)}] = {{{lines}}};
static const casadi_int {name}_default_start[{n + 1}] = {{{", ".join(str(k) for k in start)}}};
static const casadi_real {name}_default_one[{n}] = {{{", ".join(scalars)}}};

/* One number per input (CasADi's API): an input whose entries differ (a per-joint W_v, a per-axis
   M_d) has none and gives NaN, which the law refuses (it latches): fill it with
   {name}_default_vec. */
CASADI_SYMBOL_EXPORT casadi_real {name}_default_in(casadi_int i) {{
  if (i < 0 || i >= {n}) return 0;
  return {name}_default_one[i];
}}

/* Input i's whole default into v ({name}_sparsity_in(i)'s entries); 0, or 1 for no such input. */
CASADI_SYMBOL_EXPORT int {name}_default_vec(casadi_int i, casadi_real* v) {{
  casadi_int k;
  if (i < 0 || i >= {n} || !v) return 1;
  for (k = {name}_default_start[i]; k < {name}_default_start[i + 1]; ++k)
    v[k - {name}_default_start[i]] = {name}_defaults[k];
  return 0;
}}
"""


def with_defaults(src: str, fn, defaults: ExportDefaults) -> str:
    """``src`` (a unit's generated C) with CasADi's ``<name>_default_in`` replaced by
    ``defaults_c``."""
    pattern = re.compile(
        rf"\nCASADI_SYMBOL_EXPORT casadi_real {fn.name()}_default_in\(casadi_int i\) {{.*?\n}}\n",
        re.DOTALL)
    out, count = pattern.subn(lambda _m: defaults_c(fn, defaults), src, count=1)
    if count != 1:
        raise RuntimeError(f"{fn.name()}_default_in not found in the generated source")
    return out

def _fmt(v) -> str:
    arr = np.atleast_1d(np.asarray(v, dtype=float))
    return ", ".join(repr(float(x)) for x in arr)  # every digit: the value the sources compile in


def _io_table(fn, defaults: ExportDefaults) -> str:
    rows = [f"`{fn.name()}` inputs, in order (each a column of `casadi_real`):", "",
            "| # | name | size | default | from |", "| --- | --- | --- | --- | --- |"]
    for i in range(fn.n_in()):
        name = fn.name_in(i)
        if name in defaults.values:
            d, origin = _fmt(defaults.values[name]), defaults.origins[name]
        else:
            d, origin = (("—", "the caller's (no default)") if name != "xs"
                         else ("zeros", "the tick's start"))
        rows.append(f"| {i} | `{name}` | {fn.size1_in(i)} | {d} | {origin} |")
    rows += ["", f"`{fn.name()}` outputs, in order:", "", "| # | name | size |",
             "| --- | --- | --- |"]
    rows += [f"| {i} | `{fn.name_out(i)}` | {fn.size1_out(i)} |" for i in range(fn.n_out())]
    return "\n".join(rows)


def _frames(params: ArmParams) -> str:
    """What q, tau, x_d and F_e are for this arm, in words: the joints in order, their sign, the
    plane."""
    signs = ", ".join(
        f"`{name}`" for name in params.names()) + " (each angle and torque as the URDF counts them)"
    plane = ("the arm's x-y plane" if params.plane is None else
             "the plane through origin ({}) with x along ({}) and y along ({}) "
             "in the URDF's root frame".format(
                 *(_fmt(params.plane[3 * k:3 * k + 3]) for k in range(3))))
    return (
        f"\nJoints, in the order of every per-joint vector (q, dq, tau, W_v, tau_max): {signs}. "
        f"The task space (x, x_d, F_d, F_e: the force the hand exerts, N) is {plane}, in m; the "
        "wall is a floor y = y_wall below the hand. The tick's state `xs` (out of one tick, into "
        "the next) starts at zeros: the force filter starts at its first reading, the torque "
        "ramps from 0.\n")


def _fault_table() -> str:
    """The ``fault`` output's bits, the controller's and the tick's (``control.faults``)."""
    def cell(text: str) -> str:  # (a | in a cell ends it)
        return text.replace("|", "\\|")

    rows = "\n".join(f"| {bit} | {cell(FAULT_BITS.get(bit, '(not set by the controller)'))} | "
                     f"{cell(text)} |" for bit, text in TICK_FAULT_BITS.items())
    return ("## The fault word\n\n`fault` is a sum of bits (docs/safety.md has the rules): bit 1 "
            "is the latch in the tick, an invalid input in the controller.\n\n"
            "| bit | hic_controller | hic_tick |\n| --- | --- | --- |\n" + rows)


def _readme(params: ArmParams, digest: str, fns: dict, defaults: ExportDefaults,
            stability: str) -> str:
    arm = ", ".join(f"{k} {_fmt(getattr(params, k))}"
                    for k in ("lengths", "masses", "q_min", "q_max", "gravity"))
    return f"""# hic_sym export: the controller and the tick for one arm

Source hash `{digest}` (in `manifest.json`, and returned by each unit's `<unit>_source_hash()`).
The arm ({params.n} joints): {arm}.
Stability of the compiled-in gains on the device loop: {stability}.
{_frames(params)}

Files: `hic_controller.c/.h` (the control law, double), `hic_tick.c/.h` (the device tick: force
filter, torque-rate limit, latch, watchdog, the supervisor's limits and the momentum observer around
the law; double) and `hic_tick_f32.c/.h` (the
same with `casadi_real` = float and no hidden double, for a single-precision FPU). Each exports the
CasADi C API (`<name>`, `<name>_work`, `<name>_incref`, ...; see the headers); call a function with
`arg[i]` pointing at input i and `res[j]` at output j, in the orders below; pass every one.

The defaults below are compiled into the sources: {defaults.source}. Their selection matrix is
S = {_selection(defaults.values["S"])}. Fill input i with
`<name>_default_vec(i, buf)` (every entry; 0, or 1 for no such input). `<name>_default_in(i)`,
CasADi's one number per input, is NaN for an input whose entries differ (a per-joint W_v, a
per-axis M_d): the law refuses NaN and latches, so a caller filling from it alone never runs other
gains silently. Vectors are in SI units (m, rad, N, N m, s).

{_io_table(fns["hic_controller"], defaults)}

{_io_table(fns["hic_tick"], defaults)}

{_fault_table()}

## Compiling

Host (a shared library, as the package checks it):

    {_HOST_CC} -fPIC -shared hic_controller.c -o libhic_controller.so -lm
    {_HOST_CC} -fPIC -shared hic_tick.c -o libhic_tick.so -lm
    {_HOST_CC} -Wdouble-promotion -fPIC -shared hic_tick_f32.c -o libhic_tick_f32.so -lm

Cortex-M4F (single-precision FPU; use the float32 tick):

    {_CORTEX_M4F} -Wall -Wextra -Werror -Wdouble-promotion -c hic_tick_f32.c -o hic_tick_f32.o

Link with `-lm` (sinf, cosf, sqrtf, ...).
"""


def export_c(out_dir, params: ArmParams | None = None, gains: dict | None = None, scenario=None,
             origin="given", stability: str = "not checked") -> dict:
    """Write the controller and the tick for ``params`` (default: the paper's arm) into ``out_dir``:
    the C sources and headers (the tick also in float32), ``manifest.json`` and ``README.md``, with
    ``export_defaults(params, gains, scenario, origin)`` compiled in as the defaults (the law's
    safety fallback, tau_max, D_safe, F_max and w_0, among them). ``stability``: what the caller's
    stability check of those gains found (``hic-sym export c``'s verdict, a failed one exported
    with --allow-unstable included), written into the manifest and the README. Returns the
    manifest."""
    params = ArmParams.paper() if params is None else params
    if not isinstance(params, ArmParams):
        raise ValueError(f"params must be an ArmParams, got {type(params).__name__}")
    d = export_defaults(params, gains, scenario, origin)
    g = export_gains(params, {k: d.values[k] for k in ("tau_max", "D_safe", "F_max", "w_0")})
    config = BuildConfig(ctrl=params)
    digest = hashlib.sha256((source_hash(config) + d.digest()).encode()).hexdigest()
    note(f"hic-sym: generating the controller and the tick for arm {digest[:12]}...")
    fns = unit_functions(config, EXPORT_UNITS, gains=g)
    by_unit = {u: f[0] for u, f in fns.items()}

    def edit(unit, src, hdr):
        name = by_unit[unit].name()
        decl = f"int {name}_default_vec(casadi_int i, casadi_real* v);\n"
        old = f"casadi_real {name}_default_in(casadi_int i);\n"
        if old not in hdr:
            raise RuntimeError(f"{name}_default_in is not declared in the generated header")
        return with_defaults(src, by_unit[unit], d), hdr.replace(old, old + decl, 1)

    out_dir = Path(out_dir)
    manifest = write_units(fns, out_dir, digest, {**config.describe(), "gains_default": d.values},
                           edit=edit)
    manifest["export"] = {"units": list(EXPORT_UNITS), "defaults": d.values, "origins": d.origins,
                          "source": d.source, "stability": stability}
    atomic_write(out_dir / "manifest.json", (json.dumps(manifest, indent=2, sort_keys=True,
                                                        default=list) + "\n").encode())
    atomic_write(out_dir / "README.md", _readme(params, digest, by_unit, d, stability).encode())
    return manifest


def c_interface(fn) -> tuple[str, str]:
    """A generated Function's C interface as the docs print it: its inputs and its outputs in order,
    each as ``name[entries]`` (a scalar bare), e.g. ``q[3] dq[3] ... W_c W_v[3] ...``."""
    def side(names, sizes):
        return " ".join(f"{k}[{s}]" if s != 1 else k for k, s in zip(names, sizes))

    return (side(fn.name_in(), [fn.numel_in(i) for i in range(fn.n_in())]),
            side(fn.name_out(), [fn.numel_out(i) for i in range(fn.n_out())]))
