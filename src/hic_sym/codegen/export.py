"""``hic-sym export c``: the controller and the tick of one arm as C sources to take away, made by
the package's one code generator (``codegen.build.unit_functions`` and ``write_units``, as
``generated/`` is): ``hic_controller.c/.h`` (double), ``hic_tick.c/.h`` (double) and
``hic_tick_f32.c/.h`` (float32, the device build), ``manifest.json`` with the sources' hash, and a
``README.md`` listing every input and output in order with its size, the defaults (the paper's gains,
or the ones given) and how to compile for a Cortex-M4F."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from hic_sym.arm.params import ArmParams
from hic_sym.codegen.build import BuildConfig, atomic_write, source_hash, unit_functions, write_units
from hic_sym.control.gains import ControllerGains, filled
from hic_sym.progress import note

__all__ = ["EXPORT_UNITS", "export_gains", "export_c"]

EXPORT_UNITS = ("hic_controller", "hic_tick")
_CORTEX_M4F = "arm-none-eabi-gcc -std=c99 -O2 -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard"


def export_gains(params: ArmParams, overrides: dict | None = None) -> ControllerGains:
    """The gains the export documents as defaults: the paper's (with the arm's own torque limits,
    if it has them), then ``overrides`` (gain names only: ValueError names another key)."""
    fields = {f.name for f in dataclasses.fields(ControllerGains)}
    overrides = dict(overrides or {})
    for key in overrides:
        if key not in fields:
            raise ValueError(f"gains: {key!r} is not a gain of the controller (one of {', '.join(sorted(fields))})")
    return dataclasses.replace(ControllerGains.for_arm(params), **filled(overrides, params.n))  # a number fills a vector


def _fmt(v) -> str:
    arr = np.atleast_1d(np.asarray(v, dtype=float))
    return ", ".join(f"{x:.10g}" for x in arr)


def _io_table(fn, defaults: dict) -> str:
    rows = [f"`{fn.name()}` inputs, in order (each a column of `casadi_real`):", "",
            "| # | name | size | default |", "| --- | --- | --- | --- |"]
    for i in range(fn.n_in()):
        name = fn.name_in(i)
        d = defaults.get(name)
        if d is None:
            dv = fn.default_in(i)
            d = "—" if name in ("q", "dq", "x_d", "dx_d", "ddx_d", "F_d", "F_e", "xs", "F_seq", "reset") else _fmt(dv)
        else:
            d = _fmt(d)
        rows.append(f"| {i} | `{name}` | {fn.size1_in(i)} | {d} |")
    rows += ["", f"`{fn.name()}` outputs, in order:", "", "| # | name | size |", "| --- | --- | --- |"]
    rows += [f"| {i} | `{fn.name_out(i)}` | {fn.size1_out(i)} |" for i in range(fn.n_out())]
    return "\n".join(rows)


def _frames(params: ArmParams) -> str:
    """What q, tau, x_d and F_e are for this arm, in words: the joints in order, their sign, the plane."""
    signs = ", ".join(f"`{name}`" for name in params.names()) + " (each angle and torque as the URDF counts them)"
    plane = ("the arm's x-y plane" if params.plane is None else
             "the plane through origin ({}) with x along ({}) and y along ({}) in the URDF's root frame".format(
                 *(_fmt(params.plane[3 * k:3 * k + 3]) for k in range(3))))
    return (f"\nJoints, in the order of every per-joint vector (q, dq, tau, W_v, tau_max): {signs}. "
            f"The task space (x, x_d, F_d, F_e: the force the hand exerts, N) is {plane}, in m; the wall "
            "is a floor y = y_wall below the hand. The tick's state `xs` (out of one tick, into the next) "
            "starts at zeros: the force filter starts at its first reading, the torque ramps from 0.\n")


def _readme(params: ArmParams, digest: str, fns: dict, gains: ControllerGains, overridden: bool) -> str:
    defaults = {k: v for k, v in gains.__dict__.items()}
    given = ", with the gains given to the export on top" if overridden else ""
    arm = ", ".join(f"{k} {_fmt(getattr(params, k))}" for k in ("lengths", "masses", "q_min", "q_max", "gravity"))
    return f"""# hic_sym export: the controller and the tick for one arm

Source hash `{digest}` (in `manifest.json`, and returned by each unit's `<unit>_source_hash()`).
The arm ({params.n} joints): {arm}.
{_frames(params)}

Files: `hic_controller.c/.h` (the control law, double), `hic_tick.c/.h` (the device tick: force
filter, torque-rate limit, latch and watchdog around the law; double) and `hic_tick_f32.c/.h` (the
same with `casadi_real` = float and no hidden double, for a single-precision FPU). Each exports the
CasADi C API (`<name>`, `<name>_work`, `<name>_incref`, ...; see the headers); call a function with
`arg[i]` pointing at input i and `res[j]` at output j, in the orders below. Inputs have no default in C:
pass every one; the defaults below are the values the package uses (the paper's gains{given}).
Vectors are in SI units (m, rad, N, N m, s).

{_io_table(fns["hic_controller"], defaults)}

{_io_table(fns["hic_tick"], defaults)}

## Compiling

Host (a shared library, as the package checks it):

    gcc -std=c99 -O2 -Wall -Wextra -Werror -fPIC -shared hic_controller.c -o libhic_controller.so -lm
    gcc -std=c99 -O2 -Wall -Wextra -Werror -Wdouble-promotion -fPIC -shared hic_tick_f32.c -o libhic_tick_f32.so -lm

Cortex-M4F (single-precision FPU; use the float32 tick):

    {_CORTEX_M4F} -Wall -Wextra -Werror -Wdouble-promotion -c hic_tick_f32.c -o hic_tick_f32.o

Link with `-lm` (sinf, cosf, sqrtf, ...).
"""


def export_c(out_dir, params: ArmParams | None = None, gains: dict | None = None) -> dict:
    """Write the controller and the tick for ``params`` (default: the paper's arm) into ``out_dir``:
    the C sources and headers (the tick also in float32), ``manifest.json`` and ``README.md``, whose
    defaults are the paper's gains with ``gains`` (overrides by name) on top. Returns the manifest."""
    params = ArmParams.paper() if params is None else params
    if not isinstance(params, ArmParams):
        raise ValueError(f"params must be an ArmParams, got {type(params).__name__}")
    g = export_gains(params, gains)
    config = BuildConfig(ctrl=params)
    digest = source_hash(config)
    note(f"hic-sym: generating the controller and the tick for arm {digest[:12]}...")
    fns = unit_functions(config, EXPORT_UNITS)
    out_dir = Path(out_dir)
    manifest = write_units(fns, out_dir, digest, config.describe())
    manifest["export"] = {"units": list(EXPORT_UNITS), "gains_default": g.__dict__}
    atomic_write(out_dir / "manifest.json", (json.dumps(manifest, indent=2, sort_keys=True, default=list) + "\n").encode())
    atomic_write(out_dir / "README.md", _readme(params, digest, {u: f[0] for u, f in fns.items()}, g, bool(gains)).encode())
    return manifest
