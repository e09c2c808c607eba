"""Every ``examples/*.py`` runs as a newcomer would run it (its own process, from another folder)
and prints what it says it does; each is 15-50 lines and says its one idea in its docstring."""

from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "examples").glob("*.py"))
# what each example's output must show: its claim, checked on the printed figures
EXPECT = {
    "simulate_paper.py": ["ic_nojla", "ic_jla", "hic_nojla", "hic_jla", "tracking"],
    "urdf_against_a_wall.py": ["four_link_circle", "four_link_press", "4 joints", "diverged: no"],
    "certify_gains.py": ["the paper's gains: does NOT hold", "range-tuned gains: holds"],
    "export_and_call_from_c.py": ["C tick torque"],
    "sweep_walls.py": ["K_e    1e+05 N/m", "stiffer impedance"],
    "tune_for_the_device.py": ["cost J 747 ->", "paper's gains: certificate does NOT hold",
                               "tuned gains: certificate holds",
                               "0 of 200 diverged, 0 latched"],
    "identify_from_a_log.py": ["joint_log.csv: 30000 samples over 30.0 s: 13 base parameters",
                               "every error within 3 std"],
}


def test_every_example_is_listed():
    assert {p.name for p in EXAMPLES} == set(EXPECT), "a new example needs its line in EXPECT"


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.name)
def test_example_runs_and_says_its_one_idea(path, tmp_path):
    if path.name == "export_and_call_from_c.py" and shutil.which("gcc") is None:
        pytest.skip("no gcc")
    lines = path.read_text().splitlines()
    assert 15 <= len(lines) <= 50, (
        f"{path.name}: {len(lines)} lines (15-50: one idea, read in a minute)")
    doc = ast.get_docstring(ast.parse(path.read_text()))
    assert doc and "One idea" in doc and f"python examples/{path.name}" in doc, path.name
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, str(path)], cwd=tmp_path, capture_output=True,
                          text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    for text in EXPECT[path.name]:
        assert text in proc.stdout, (path.name, text, proc.stdout)
    # a figure an example prints is never a silent NaN
    assert "nan" not in proc.stdout.lower(), proc.stdout
