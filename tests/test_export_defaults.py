"""Issue 36: ``export c --gains`` compiles the gains into the sources' defaults. A C main built
against an export of a URDF arm with a tuned gains file reads every input's default through
``<name>_default_vec`` (and ``<name>_default_in``) and each equals the file's value, the
scenario's S and step, the flags' tick parameters; in double bit for bit, in float32 to float's
rounding of it."""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import hic_sym
from hic_sym.cli import main
from hic_sym.codegen.export import export_c, export_defaults
from hic_sym.codegen.runtime import CFunction
from hic_sym.sim.scenarios import scenario
from hic_sym.studies.tuning import load_overrides

ROOT = Path(__file__).resolve().parent.parent
TUNED = ROOT / "examples" / "hic_range_tuned_gains.json"

MAIN_C = r"""
#include <stdio.h>
#include "UNIT.h"
/* every input's default, one line each: name, default_in, then the entries of default_vec */
int main(void) {
  casadi_int i, k, n_in = UNIT_n_in();
  casadi_real v[64];
  for (i = 0; i < n_in; ++i) {
    const casadi_int* sp = UNIT_sparsity_in(i);
    if (UNIT_default_vec(i, v) != 0) return 2;
    printf("%s %.17g", UNIT_name_in(i), (double)UNIT_default_in(i));
    for (k = 0; k < sp[0] * sp[1]; ++k) printf(" %.17g", (double)v[k]);
    printf("\n");
  }
  if (UNIT_default_vec(-1, v) != 1 || UNIT_default_vec(n_in, v) != 1) return 3;  /* no such input */
  return 0;
}
"""


def _defaults_from_c(folder: Path, unit: str, tmp: Path) -> dict:
    """{input name: (default_in, default_vec entries)} printed by a C main linked with
    ``unit``.c."""
    main_c = tmp / f"main_{unit}.c"
    base = unit.replace("_f32", "")
    main_c.write_text(MAIN_C.replace("UNIT.h", f"{unit}.h").replace("UNIT_", f"{base}_"))
    exe = tmp / f"main_{unit}"
    cmd = ["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", f"-I{folder}", str(main_c),
           str(folder / f"{unit}.c"),
           "-o", str(exe), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    run = subprocess.run([str(exe)], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    out = {}
    for line in run.stdout.splitlines():
        name, one, *vec = line.split()
        out[name] = (float(one), [float(x) for x in vec])
    return out


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """export c of the paper's arm read from a URDF, with the range-tuned gains file, a --gain and a
    --tick-param on top (the gains file's stability check runs: the same arm, so it holds)."""
    if shutil.which("gcc") is None:
        pytest.skip("no gcc")
    tmp = tmp_path_factory.mktemp("export_defaults")
    urdf = tmp / "arm.urdf"
    urdf.write_text(hic_sym.ArmParams.paper().to_urdf())
    out = tmp / "c"
    argv = ["export", "c", "--urdf", str(urdf), "--gains", str(TUNED), "--gain", "tau_max=30,35,38",
            "--tick-param", "f_c=80", "--out", str(out)]
    assert main(argv) == 0
    return out, tmp


def _expected() -> dict:
    """What the defaults must be: the file's gains, the scenario's S, jla and h, the flags'."""
    paper = hic_sym.ControllerGains.paper(3)
    want = {k: list(np.atleast_1d(np.asarray(getattr(paper, k), dtype=float)))
            for k in ("W_e", "W_c", "F_max", "D_safe")}
    want.update(
        {k: list(np.atleast_1d(v)) for k, v in json.loads(TUNED.read_text())["overrides"].items()})
    sc = scenario("hic")
    want.update(S=list(sc.S), jla=[1.0], tau_max=[30.0, 35.0, 38.0], dt=[sc.h], f_c=[80.0],
                dtau_max=[1000.0],
                k_stale=[10.0], tank=[0.0])
    return want


@pytest.mark.parametrize("unit", ["hic_tick", "hic_tick_f32", "hic_controller"])
def test_a_c_main_reads_every_gain_of_the_file_from_the_defaults(exported, unit):
    out, tmp = exported
    got = _defaults_from_c(out, unit, tmp)
    want = _expected()
    assert set(want) - {"f_c", "dtau_max", "k_stale", "dt", "tank"} <= set(got)
    real = np.float32 if unit.endswith("_f32") else np.float64
    for name, values in want.items():
        if name not in got:
            assert unit == "hic_controller" and name in ("dt", "f_c", "dtau_max", "k_stale",
                                                         "tank"), name
            continue
        one, vec = got[name]
        # double: every digit (the sources carry the shortest repr, read back exactly); float32: the
        # compiler's rounding of the same literal, which numpy's float32 conversion reproduces
        assert vec == [float(real(v)) for v in values], (name, vec, values)
        if len(set(values)) == 1:
            assert one == vec[0], name
        else:  # entries that differ have no one number: NaN, which the law refuses (latches)
            assert math.isnan(one), (name, one)
    for name in ("q", "dq", "F_e", "x_d", "F_d"):  # the state and references: no default, zeros
        assert got[name][1] == [0.0] * len(got[name][1]), name


def test_the_readme_and_manifest_name_each_value_and_its_source(exported):
    out, _ = exported
    readme = (out / "README.md").read_text()
    manifest = json.loads((out / "manifest.json").read_text())
    label = manifest["export"]["origins"]["K_d"]
    assert label.startswith(f"gains file {TUNED}") and "(sha256 " in label
    k_d = load_overrides(TUNED)["K_d"]
    assert f"| `K_d` | 2 | {k_d[0]!r}, {k_d[1]!r} | {label} |" in readme
    assert "| `S` | 2 | 1.0, 0.0 | the scenario hic |" in readme
    assert "| `tau_max` | 3 | 30.0, 35.0, 38.0 | --gain |" in readme
    assert ("| `f_c` | 1 | 80.0 | --tick-param |" in readme
            and "| `dt` | 1 | 0.001 | the scenario hic's step h |" in readme)
    assert manifest["export"]["defaults"]["M_d"] == list(load_overrides(TUNED)["M_d"])


def test_the_runtime_fills_an_exports_inputs_from_default_vec(exported, tmp_path):
    """CFunction on the exported tick starts from the compiled-in defaults, vectors entry by
    entry."""
    out, _ = exported
    so = tmp_path / "hic_tick.so"
    proc = subprocess.run(["gcc", "-std=c99", "-O1", "-fPIC", "-shared", str(out / "hic_tick.c"),
                           "-o", str(so), "-lm"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    f = CFunction(so, "hic_tick")
    want = _expected()
    for name in ("W_v", "M_d", "S", "tau_max", "f_c"):
        assert list(f.inputs[name]) == want[name], name


def test_export_without_gains_keeps_the_papers_defaults(tmp_path):
    """No gains and no scenario: the paper's gains (uniform, so default_in gives each one
    number)."""
    m = export_c(tmp_path / "c")
    paper = hic_sym.ControllerGains.paper(3)
    assert m["export"]["source"] == "the paper's gains"
    assert (m["export"]["defaults"]["K_d"] == list(paper.K_d)
            and m["export"]["defaults"]["S"] == [1.0, 1.0])


def test_the_exported_readme_decodes_every_fault_bit_and_says_whose_defaults(tmp_path):
    """An integrator holding only the export can read the fault word: the README has one row per
    bit of the tick (control.faults.TICK_FAULT_BITS, 2048 included), the controller's text where
    the controller sets it, each cell's | escaped (the table stays a table); and the safety layer's
    defaults are labelled the package's, not the paper's (its law has no safety layer)."""
    from hic_sym.control.faults import FAULT_BITS, TICK_FAULT_BITS

    export_c(tmp_path / "c")
    text = (tmp_path / "c" / "README.md").read_text()
    rows = [line for line in text.splitlines() if re.match(r"\| \d+ \| ", line)
            and "`" not in line]
    assert [int(r.split("|")[1]) for r in rows] == list(TICK_FAULT_BITS)
    for row, (bit, tick_text) in zip(rows, TICK_FAULT_BITS.items()):
        assert len(re.findall(r"(?<!\\)\|", row)) == 4, row  # three cells: no | left unescaped
        assert tick_text.replace("|", "\\|") in row
        assert (FAULT_BITS[bit].replace("|", "\\|") in row if bit in FAULT_BITS
                else "(not set by the controller)" in row), row
    d_safe = next(line for line in text.splitlines() if "`D_safe`" in line)
    assert "the package's (the safety layer)" in d_safe and "the paper's" not in d_safe


@pytest.mark.parametrize("overrides, text", [
    ({"K_x": 1.0}, "defaults: 'K_x' is no gain, tick parameter or tank parameter"),
    ({"K_d": -1.0}, "K_d[0] must be in (0, 1e+09] N/m, got -1.0"),
    ({"f_c": 900.0}, "f_c must be below 1 / (2 dt) = 500 Hz"),
    ({"F_axes_only": 0.5}, "F_axes_only must be in {0, 1}, got 0.5"),  # SR-15
    ({"t_soft": -1.0}, "t_soft must be in [0, 1000] s, got -1.0"),  # SR-14
    ({"K_I": -7.0}, "K_I must be in [0, 1e+09] 1/s, got -7.0"),  # SR-16
])
def test_bad_defaults_name_the_field(overrides, text):
    with pytest.raises(ValueError) as exc:
        export_defaults(hic_sym.ArmParams.paper(), overrides, scenario("hic"))
    assert text in str(exc.value)


def test_export_c_with_a_gain_file_of_another_scenario_names_it(tmp_path, capsys):
    gains = tmp_path / "g.json"
    gains.write_text(json.dumps({"scenario": "press", "jla": True,
                                 "overrides": {"W_v": [1, 1, 1]}}))
    assert main(["export", "c", "--gains", str(gains), "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert "its scenario 'press' is not one of the paper's" in err and "--scenario-file" in err


def _tuned_copy(tmp_path, **changes) -> Path:
    """The range-tuned gains file with ``changes`` to its record (``overrides`` merged)."""
    data = json.loads(TUNED.read_text())
    data["overrides"].update(changes.pop("overrides", {}))
    data.update(changes)
    path = tmp_path / "gains.json"
    path.write_text(json.dumps(data))
    return path


def test_a_gains_files_run_options_are_left_out_of_the_export_and_said(tmp_path, capsys):
    """A tuning with --sampling tick, --sensor-delay or --wall-gives-way records them beside the
    gains: the export leaves them out (they are the run's, not the controller's), says so, and
    exports."""
    gains = _tuned_copy(tmp_path, overrides={"sampling": "tick", "F_delay": 1.0, "t_loss": 2.0,
                                             "k_stale": 12.0})
    assert main(["export", "c", "--gains", str(gains), "--out", str(tmp_path / "c")]) == 0
    err = capsys.readouterr().err
    assert ("the tuning's run options are not compiled into the export: "
            "sampling = tick, F_delay = 1.0, t_loss = 2.0" in err)
    defaults = json.loads((tmp_path / "c" / "manifest.json").read_text())["export"]["defaults"]
    # a tick parameter is carried
    assert defaults["k_stale"] == [12.0] and "sampling" not in defaults


def test_a_gains_file_for_the_papers_scenario_on_another_arm_is_refused_naming_both(tmp_path,
        capsys):
    urdf = ROOT / "examples" / "four_link.urdf"
    assert main(["export", "c", "--urdf", str(urdf), "--gains", str(TUNED), "--out",
                 str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]  # the line before it is the arm's note
    assert (err.startswith("hic-sym: error:") and str(TUNED) in err
            and "its scenario 'hic' is the paper arm's (3 joints)" in err)
    assert f"the arm of {urdf} has 4" in err and not (tmp_path / "c").exists()


def test_a_moved_scenario_file_is_named_with_its_gains_file(tmp_path, capsys):
    gains = _tuned_copy(tmp_path, scenario_file=str(tmp_path / "gone" / "press.toml"))
    for argv in (["export", "c", "--gains", str(gains), "--out", str(tmp_path / "c")],
                 ["simulate", "--gains", str(gains), "--out", str(tmp_path / "r.csv")]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert (f"{gains}: its scenario_file" in err and "is not there (moved?)" in err
                and "--scenario-file" in err)


def test_a_scenario_file_is_labelled_with_its_hash_and_simulate_runs_the_gains_files_scenario(
        tmp_path, capsys):
    """export names the scenario file (path and SHA-256) as S's source; simulate with the gains file
    alone runs the scenario it records, as export does."""
    scen = ROOT / "examples" / "double_pendulum_press.toml"
    urdf = ROOT / "tests" / "data" / "double_pendulum.urdf"
    gains = tmp_path / "g.json"
    gains.write_text(json.dumps({"scenario": "double_pendulum_press", "scenario_file": str(scen),
                                 "jla": True,
                                 "overrides": {"W_v": [1.0, 1.0]}}))
    arm = ["--urdf", str(urdf), "--tip-offset", "0,0,0.2", "--joint-limit", "joint1=-3:3",
           "--joint-limit", "joint2=-3:3"]
    assert main(["export", "c", *arm, "--gains", str(gains), "--allow-unstable", "--out",
                 str(tmp_path / "c")]) == 0
    origin = json.loads((tmp_path / "c" / "manifest.json").read_text())["export"]["origins"]["S"]
    assert origin.startswith(
        "the scenario pendulum_press (file ") and str(scen) in origin and "sha256" in origin
    capsys.readouterr()
    assert main(["simulate", *arm, "--gains", str(gains), "--T", "0.2", "--out",
                 str(tmp_path / "r.csv")]) == 0
    out = capsys.readouterr()
    assert "pendulum_press" in out.out and f"the scenario of {gains}: {scen}" in out.err


def test_the_shaped_gains_files_tick_settings_are_the_exports_defaults():
    """examples/hic_range_tuned_shaped_gains.json (``tune --sampling tick --tick-param t_soft=0.3
    --tick-param F_axes_only=1 --tick-param K_I=7``) records the tick settings it was tuned with:
    the export's defaults carry them (SR-14 to SR-16 on in the C), the others the tick's."""
    path = Path(__file__).resolve().parents[1] / "examples" / "hic_range_tuned_shaped_gains.json"
    g = {k: v for k, v in load_overrides(path).items() if k != "sampling"}
    values = export_defaults(hic_sym.ArmParams.paper(), g, scenario("hic")).values
    assert [float(np.ravel(values[k])[0]) for k in ("t_soft", "F_axes_only", "K_I", "F_i_max")] \
        == [0.3, 1.0, 7.0, 10.0]
