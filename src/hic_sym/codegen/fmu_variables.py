"""The tick FMU's variables: one ``FmuVariable`` per entry of the tick's inputs (value
reference = its position in the tick's flat input) and of its shown outputs, with their start
values, ranges, units and descriptions drawn from the tables of ranges and gains, and docs/fmu.md's
table drawn from them."""

from __future__ import annotations

import math
from dataclasses import dataclass
from xml.sax.saxutils import quoteattr

import numpy as np

from hic_sym.arm.params import ArmParams
from hic_sym.codegen.export import export_defaults
from hic_sym.control.gain_spec import GAIN_RANGES, GAIN_SPECS
from hic_sym.control.law import STATE_NAMES
from hic_sym.control.ranges import INPUT_RANGES, TANK_RANGES, TICK_INPUT_RANGES, TICK_RANGES, Range
from hic_sym.control.tick import TICK_INPUTS, TICK_OUTPUTS, build_tick

__all__ = ["FMU_OUTPUTS", "OUT_UNITS", "OUT_MEANING", "PER_JOINT", "FmuVariable", "xml_number",
           "entry_names", "describe_range", "fmu_variables", "variables_table", "docs_table"]

FMU_OUTPUTS = ("tau", "F_f", "fault", "latched")
"""The tick's outputs the FMU shows, in value-reference order (tau and F_f Real, fault an Integer,
latched a Boolean)."""
OUT_UNITS = {"tau": "N m", "F_f": "N"}
OUT_MEANING = {"tau": "the joint torque to command", "F_f": "the filtered contact force",
                "fault": "the fault bits (docs/safety.md; bit 1: latched on an invalid input)",
                "latched": "the latch: the safe torque is commanded until a reset's rising edge"}


PER_JOINT = ("q", "dq", "tau", *(s.name for s in GAIN_SPECS if s.size == "joint"))
"""The variables with an entry a joint: named ``q[1]`` .. even on a one-joint arm (FMI's
structured names)."""


@dataclass(frozen=True)
class FmuVariable:
    """One scalar variable of the FMU: its name (``q[1]``: entry 1 of q, 1-based as FMI's structured
    names), value reference, causality ("input", "parameter", "output"), variability, FMI type,
    start (None for an output), range (None: no min/max; an infinite bound is not written),
    description and unit (the range's, else ``unit``: "" for none)."""

    name: str
    vr: int
    causality: str
    variability: str
    type: str
    start: float | None
    range: Range | None
    description: str
    unit: str = ""

    @property
    def units(self) -> str:
        """The variable's unit: its range's, else its own ("" for none)."""
        return self.range.unit if self.range is not None and self.range.unit else self.unit

    def xml(self) -> str:
        attrs = {}
        if self.start is not None:
            attrs["start"] = xml_number(self.start)
        r = self.range
        if self.type == "Real":
            if r is not None and math.isfinite(r.lo):
                attrs["min"] = xml_number(r.lo)
            # a whole counter modulo 2^16
            if r is not None and math.isfinite(r.hi) and self.name != "F_seq":
                attrs["max"] = xml_number(r.hi)
            if self.units:
                attrs["unit"] = self.units
        inner = " ".join(f"{k}={quoteattr(v)}" for k, v in attrs.items())
        return (f'    <ScalarVariable name={quoteattr(self.name)} valueReference="{self.vr}" '
                f'causality="{self.causality}" variability="{self.variability}" '
                f'description={quoteattr(self.description)}>\n      <{self.type} {inner}/>\n    '
                f'</ScalarVariable>')


def xml_number(v: float) -> str:
    """A number as the XML has it: the shortest text that reads back as the same double."""
    v = float(v)
    return repr(int(v)) if v.is_integer() and abs(v) < 1e15 else repr(v)


def entry_names(name: str, size: int) -> list[str]:
    """The FMU's names of a variable's entries: ``name`` for a scalar, ``name[1]`` .. for a
    vector."""
    return [name] if size == 1 and name not in PER_JOINT else [
        f"{name}[{j + 1}]" for j in range(size)]


def describe_range(r: Range) -> str:
    """A variable's description: its meaning and its valid values."""
    extra = " (above 0)" if r.lo_open else ""
    if r.integer:
        extra += " (a whole number)"
    return f"{r.meaning}; valid {r.describe()}{extra}"


def fmu_variables(fn, defaults: dict) -> list[FmuVariable]:
    """The FMU's scalar variables for the tick Function ``fn``: every entry of its inputs but ``xs``
    (value reference = its position in the tick's flat input), then ``FMU_OUTPUTS``' entries.
    ``defaults``: the start value of each gain and tick parameter by name."""
    tables = {**INPUT_RANGES, **GAIN_RANGES, **TICK_RANGES, **TANK_RANGES, **TICK_INPUT_RANGES}
    out, vr = [], 0
    for i, name in enumerate(TICK_INPUTS[:-1]):
        r = tables[name]
        if name in STATE_NAMES or name in TICK_INPUT_RANGES:
            causality, variability, start = "input", "continuous", np.zeros(fn.size1_in(i))
        else:
            causality, start = "parameter", np.atleast_1d(np.asarray(defaults[name], dtype=float))
            variability = "fixed" if name == "dt" else "tunable"
        desc = describe_range(r) + (", f_c < 1 / (2 dt)" if name in ("dt", "f_c") else "")
        for j, label in enumerate(entry_names(name, fn.size1_in(i))):
            out.append(FmuVariable(label, vr, causality, variability, "Real", float(start[j]), r,
                                   desc))
            vr += 1
    for name in FMU_OUTPUTS:
        size = fn.size1_out(TICK_OUTPUTS.index(name))
        typ = {"fault": "Integer", "latched": "Boolean"}.get(name, "Real")
        for label in entry_names(name, size):
            out.append(FmuVariable(label, vr, "output", "discrete", typ, None, None,
                                   OUT_MEANING[name],
                                   OUT_UNITS.get(name, "")))
            vr += 1
    return out


def variables_table(variables: list[FmuVariable]) -> list[str]:
    """The FMU's variables as a Markdown table (its documentation's)."""
    rows = [
        f"| `{v.name}` | {v.vr} | {v.causality} | {v.type} | "
        f"{'' if v.start is None else xml_number(v.start)} | {v.description} |" for v in variables]
    return ["| name | value reference | causality | type | start | description |",
            "| --- | --- | --- | --- | --- | --- |", *rows]



def docs_table(params: ArmParams | None = None) -> str:
    """docs/fmu.md's table of the tick FMU's variables for ``params`` (default: the paper's arm),
    one row per input, parameter or output with its entries' value references, drawn from the
    variables the FMU is built with (``fmu_variables`` over ``export_defaults``), so the page cannot
    drift."""
    params = ArmParams.paper() if params is None else params
    variables = fmu_variables(build_tick(params), export_defaults(params).values)
    groups: dict[str, list[FmuVariable]] = {}
    for v in variables:
        groups.setdefault(v.name.split("[")[0], []).append(v)
    rows = [
        "| variable | entries | value refs | causality | type | start "
        "(paper's arm) | valid | unit |",
            "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, vs in groups.items():
        refs = f"{vs[0].vr}" if len(vs) == 1 else f"{vs[0].vr}–{vs[-1].vr}"
        kind = vs[0].causality + (" (fixed)" if vs[0].variability == "fixed" else "")
        starts = [v.start for v in vs if v.start is not None]
        start = "—" if not starts else ", ".join(xml_number(x)
                                                 for x in (
            starts[:1] if kind == "input" else starts))
        r = vs[0].range
        valid = ("whole numbers (taken modulo 2^16)" if name == "F_seq"
                 else "the fault bits ([safety](safety.md))"
                 if name == "fault" else "—" if r is None else r.describe()
                 + (", f_c < 1 / (2 dt)" if name in ("dt", "f_c")
                                                                             else ""))
        rows.append(
            f"| `{name}` | {len(vs)} | {refs} | {kind} | {vs[0].type} | {start} | {valid} | "
            f"{vs[0].units or '—'} |")
    return "\n".join(rows) + "\n"
