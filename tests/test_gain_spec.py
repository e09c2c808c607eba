"""The gains' one table (``control.gain_spec``): its records are consistent, every surface is drawn
from it, and a gain appended to a copy of the package reaches every surface (the law's inputs, the
C, the FMU, the CLI, the tuner, the explorer, the docs) with nothing else edited."""

from __future__ import annotations

import ast
import dataclasses
import json
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from hic_sym.codegen.build import generated_dir
from hic_sym.control.gain_spec import (
    GAIN_NAMES,
    GAIN_RANGES,
    GAIN_SPECS,
    INTERFACE_VERSION,
    JOINT_GAINS,
    TUNING_BOUNDS,
    GainSpec,
    docs_table,
    spec_of,
)
from hic_sym.control.gains import ControllerGains
from hic_sym.control.ranges import POSITIVE, Range, in_range
from hic_sym.studies.cost import DEFAULT_BOUNDS, TUNABLE
from hic_sym.viz.explorer import SLIDERS

ROOT = Path(__file__).resolve().parents[1]


# interface version 1's gains, in order: the C's and the FMU's arguments (a change here is a new
# version)
V1_GAINS = ("S", "M_d", "B_d", "K_d", "W_e", "W_c", "W_v", "M_z", "B_z", "K_z", "jla", "tau_max",
            "F_max", "D_safe",
            "w_0", "lambda_max", "K_jl", "B_jl")


def test_the_interface_is_versioned():
    """Version 1's gains stay first and in order; every gain after them says a later version, and
    the interface version is the latest; the manifest lists each unit's inputs as the Functions have
    them."""
    assert GAIN_NAMES[:len(V1_GAINS)] == V1_GAINS, (
        "a gain of version 1 was inserted, removed or moved")
    assert all(s.since > 1 for s in GAIN_SPECS[len(V1_GAINS):]), "an appended gain needs since > 1"
    assert (INTERFACE_VERSION == max(s.since for s in GAIN_SPECS)
            and (INTERFACE_VERSION == 1) == (len(GAIN_SPECS) == len(V1_GAINS)))
    from hic_sym.control.law import build_controller
    from hic_sym.control.tick import TICK_INPUTS, build_tick

    manifest = json.loads((generated_dir() / "manifest.json").read_text())
    assert (manifest["units"]["hic_controller"]["inputs"]["hic_controller"]
            == build_controller().name_in())
    assert (manifest["units"]["hic_tick"]["inputs"]["hic_tick"]
            == build_tick().name_in() == list(TICK_INPUTS))


def test_every_record_is_consistent():
    assert len(set(GAIN_NAMES)) == len(GAIN_NAMES), GAIN_NAMES
    since = [s.since for s in GAIN_SPECS]
    assert since == sorted(since), (
        "a gain is appended, never inserted: `since` must not decrease down the table")
    for s in GAIN_SPECS:
        assert in_range(s.range, s.default), (s.name, s.default, s.range.describe())
        if s.bound is not None:  # the tuner searches in log space inside the valid values
            assert all(in_range(s.range, b) for b in s.bound), (s.name, s.bound)
        if s.slider is not None:
            assert all(in_range(s.range, b) for b in s.slider[:2]), (s.name, s.slider)
            assert s.slider[0] <= s.default <= s.slider[1], (s.name, s.slider, s.default)
        assert s.doc, f"{s.name}: the record says what the gain is"


def test_every_surface_is_the_table():
    fields = dataclasses.fields(ControllerGains)
    assert tuple(f.name for f in fields) == GAIN_NAMES
    paper = ControllerGains.paper(3)
    for s in GAIN_SPECS:
        v = getattr(paper, s.name)
        assert (v if isinstance(v, tuple) else (v,)) == (s.default,) * s.entries(3), s.name
        assert s.name in ControllerGains.__doc__ and s.doc in ControllerGains.__doc__, s.name
    assert GAIN_RANGES == {s.name: s.range for s in GAIN_SPECS}
    assert DEFAULT_BOUNDS is TUNING_BOUNDS and set(TUNABLE) == {
        s.name for s in GAIN_SPECS if s.bound}
    assert {k for k in SLIDERS if k != "K_e"} == {s.name for s in GAIN_SPECS if s.slider}
    for k, sl in SLIDERS.items():
        if k != "K_e":
            assert (sl.lo, sl.hi, sl.log, sl.default, sl.unit) == (
                *spec_of(k).slider[:2], spec_of(k).slider[2], spec_of(k).default,
                spec_of(k).unit), k
    page = (ROOT / "docs" / "gains.md").read_text()
    assert docs_table() in page, (
        "docs/gains.md's table is stale: run python -m hic_sym.docs_tables")
    manifest = json.loads((generated_dir() / "manifest.json").read_text())
    assert manifest["gain_interface"] == {"version": INTERFACE_VERSION, "gains": list(GAIN_NAMES)}


def test_a_bad_record_is_refused():
    with pytest.raises(ValueError, match="GainSpec K_x: size must be one of"):
        GainSpec("K_x", "row", Range(**POSITIVE), 1.0)
    with pytest.raises(ValueError,
                       match=r"GainSpec K_x: bound must be 0 < lower < upper, got \(2.0, 1.0\)"):
        GainSpec("K_x", "1", Range(**POSITIVE), 1.0, bound=(2.0, 1.0))
    with pytest.raises(ValueError, match="unknown gain 'K_x'"):
        spec_of("K_x")


# a scalar gain appended to a copy of the table; the script checks each surface in the copy
DUMMY = (
    '    GainSpec("K_dummy", "1", Range(lo=0.0, hi=10.0, unit="N", meaning="a dummy gain"), 2.5, '
    '"a dummy gain.",\n             bound=(0.5, 5.0), slider=(0.5, 5.0, True), since=2),\n')
ANCHOR = ")  # end of GAIN_SPECS"
CHECKS = textwrap.dedent("""
    import dataclasses
    from hic_sym.arm.params import ArmParams
    from hic_sym.codegen.export import export_defaults
    from hic_sym.codegen.fmu_variables import docs_table as fmu_table, fmu_variables
    from hic_sym.control.gain_spec import GAIN_NAMES, INTERFACE_VERSION, docs_table
    from hic_sym.control.gains import ControllerGains
    from hic_sym.control.law import build_controller
    from hic_sym.control.tick import build_tick
    from hic_sym.flag_values import gain_overrides
    from hic_sym.studies.cost import DEFAULT_BOUNDS, TUNABLE
    from hic_sym.viz.explorer import SLIDERS

    assert GAIN_NAMES[-1] == "K_dummy" and INTERFACE_VERSION == 2, (GAIN_NAMES, INTERFACE_VERSION)
    g = ControllerGains()
    assert g.K_dummy == 2.5 and "K_dummy" in ControllerGains.__doc__, "the dataclass"
    try:
        ControllerGains(K_dummy=11.0)
        raise AssertionError("the range check")
    except ValueError as exc:
        assert "K_dummy" in str(exc) and "11" in str(exc), exc
    ctrl = build_controller()
    i = ctrl.index_in("K_dummy")
    assert i == ctrl.n_in() - 1 and float(ctrl.default_in(i)) == 2.5, (
        "the controller's last input, its default")
    bad = ctrl(q=[1.0, -1.0, -1.0], x_d=[0.42, 0.13], K_dummy=11.0)
    good = ctrl(q=[1.0, -1.0, -1.0], x_d=[0.42, 0.13])
    assert int(bad["fault"]) & 1 and not int(good["fault"]) & 1, "the C's check"
    tick = build_tick()
    source = tick.generate("dummy_tick.c", {"with_header": False})
    assert "K_dummy" in open(source).read(), "the generated C"
    assert export_defaults(ArmParams.paper()).values["K_dummy"] == [2.5], "the export's defaults"
    fmu = {v.name: v for v in fmu_variables(tick, export_defaults(ArmParams.paper()).values)}
    assert fmu["K_dummy"].start == 2.5 and fmu["K_dummy"].causality == "parameter", (
        "the FMU variable")
    assert "| `K_dummy` |" in fmu_table(), "the FMU's docs table"
    assert gain_overrides(["K_dummy=3"]) == {"K_dummy": 3.0}, "the CLI's --gain"
    assert "K_dummy" in TUNABLE and DEFAULT_BOUNDS["K_dummy"] == (0.5, 5.0), "the tuner's bounds"
    assert SLIDERS["K_dummy"].default == 2.5 and SLIDERS["K_dummy"].unit == "N", "the explorer"
    assert "| `K_dummy` |" in docs_table(), "the gains' docs table"
    from hic_sym.control.gain_spec import GAIN_RANGES
    from hic_sym.control.ranges import ranges_table
    assert "| `K_dummy` | [0, 10] | N | a dummy gain |" in ranges_table(GAIN_RANGES), (
        "the safety spec's table")
    # the pages: one command rewrites every table drawn from the code (no hand's paste)
    from hic_sym.docs_tables import DOCS, stale, write
    assert sorted(write()) == ["fmu.md", "gains.md", "safety.md", "simulate.md"], "the pages"
    assert not stale()
    for page in ("gains.md", "safety.md", "fmu.md"):
        assert "| `K_dummy` |" in (DOCS / page).read_text(), page
    assert " K_dummy " in (DOCS / "simulate.md").read_text(), "the C interfaces"
    print("every surface has K_dummy")
""")


def test_the_per_joint_gains_are_the_table_s():
    """The runs' per-joint gains (sized and defaulted against the arm) are the records of size
    rule "joint", named nowhere else in sim.runs; a short vector of each is refused naming it."""
    from hic_sym.sim.runs import prepare

    assert JOINT_GAINS == tuple(s.name for s in GAIN_SPECS if s.size == "joint")
    source = (ROOT / "src" / "hic_sym" / "sim" / "runs.py").read_text()
    named = [node.value for node in ast.walk(ast.parse(source))
             if isinstance(node, ast.Constant) and node.value in JOINT_GAINS]
    assert not named, f"sim/runs.py names per-joint gains by hand: {named}"
    for name in JOINT_GAINS:
        with pytest.raises(ValueError, match=f"{name} has 2 entries but the arm has 3 joints"):
            prepare("hic", False, {name: (1.0, 1.0)})


def test_an_appended_gain_reaches_every_surface(tmp_path):
    copy = tmp_path / "src"
    shutil.copytree(ROOT / "src" / "hic_sym", copy / "hic_sym",
                    ignore=shutil.ignore_patterns("__pycache__"))
    spec_file = copy / "hic_sym" / "control" / "gain_spec.py"
    text = spec_file.read_text()
    assert text.count(ANCHOR) == 1, "the table's end marker is the seam this test appends at"
    spec_file.write_text(text.replace(ANCHOR, DUMMY + ANCHOR))
    (tmp_path / "docs").mkdir()
    for page in ("gains.md", "safety.md", "fmu.md", "simulate.md"):  # what docs_tables writes
        shutil.copy(ROOT / "docs" / page, tmp_path / "docs" / page)
    env = {"PYTHONPATH": str(copy), "HIC_SYM_GENERATED": str(tmp_path / "generated"),
           "PATH": "/usr/bin:/bin"}
    proc = subprocess.run([sys.executable, "-c", CHECKS], cwd=tmp_path, capture_output=True,
                          text=True, env=env,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "every surface has K_dummy" in proc.stdout
