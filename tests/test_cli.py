import csv
import subprocess
import sys

import pytest

from hic_sym.cli import main


def test_simulate_writes_csv(tmp_path, capsys):
    out = tmp_path / "r.csv"
    assert main(["simulate", "--scenario", "hic", "--T", "0.5", "--out", str(out), "--plot", str(tmp_path / "r.png")]) == 0
    printed = capsys.readouterr().out
    assert "max |S(x - x_d)|" in printed and "RMS |(I - S)(F_e - F_d)| from t = 0.5 s" in printed
    rows = list(csv.reader(out.open()))
    assert rows[0] == ["t", "q1", "q2", "q3", "dq1", "dq2", "dq3", "x", "y", "xd", "yd", "Fx", "Fy", "Fdx",
                       "Fdy", "tau1", "tau2", "tau3"]
    assert len(rows) == 1 + 501  # header, then t = 0 .. T every h
    assert float(rows[1][0]) == 0.0 and float(rows[-1][0]) == pytest.approx(0.5)
    assert (tmp_path / "r.png").stat().st_size > 10_000


@pytest.mark.parametrize(
    "args, needle",
    [
        (["simulate", "--scenario", "walk", "--out", "x.csv"], "invalid choice"),
        (["simulate", "--scenario", "ic", "--h", "0", "--out", "x.csv"], "h must be positive"),
        (["simulate", "--scenario", "ic", "--h=-1e-3", "--out", "x.csv"], "h must be positive"),
        (["simulate", "--scenario", "ic", "--T", "inf", "--out", "x.csv"], "T must be finite"),
        (["simulate", "--scenario", "ic", "--out", "/nonexistent-dir/x.csv"], "cannot write"),
    ],
)
def test_bad_arguments_one_line_no_traceback(args, needle, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "hic_sym.cli", *args], capture_output=True, text=True,
                          cwd=tmp_path)
    assert proc.returncode != 0
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr


def test_reproduce_writes_four_csv_and_png(tmp_path, capsys):
    import re

    import numpy as np

    assert main(["reproduce", "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    for label in ("ic_jla", "ic_nojla", "hic_jla", "hic_nojla"):
        rows = list(csv.reader((tmp_path / f"{label}.csv").open()))
        assert len(rows) == 1 + 4001
        assert (tmp_path / f"{label}.png").stat().st_size > 10_000
        # the printed tracking error is the package's one metric, named, recomputed here from the
        # CSV: the Euclidean norm of x - x_d on the position-controlled axes (both for IC, X for HIC)
        col = {k: i for i, k in enumerate(rows[0])}
        data = np.array(rows[1:], dtype=float)
        e = data[:, [col["x"], col["y"]]] - data[:, [col["xd"], col["yd"]]]
        axes = [0, 1] if label.startswith("ic") else [0]
        expected = np.linalg.norm(e[:, axes], axis=1).max() * 1e3
        got = float(re.search(rf"^{label}: max \|S\(x - x_d\)\| ([0-9.]+) mm", printed, re.M).group(1))
        assert got == pytest.approx(expected, abs=0.05)  # printed to 0.1 mm; the CSV holds 10 digits
        # the force metric likewise, for the HIC runs: RMS of F_e,y - F_d,y from t = 0.5 s
        force = re.search(rf"^{label}: .*RMS \|\(I - S\)\(F_e - F_d\)\| from t = 0.5 s ([0-9.]+) N", printed, re.M)
        assert (force is None) == label.startswith("ic")
        if force:
            late = data[:, col["t"]] >= 0.5
            f = data[late, col["Fy"]] - data[late, col["Fdy"]]
            assert float(force.group(1)) == pytest.approx(np.sqrt(np.mean(f**2)), abs=0.005)  # printed to 0.01 N


def test_bench_command_writes_table_and_chart(tmp_path, capsys):
    assert main(["bench", "--only", "controller: compiled", "--no-peers", "--quick", "--out", str(tmp_path)]) == 0
    table = (tmp_path / "bench.md").read_text()
    assert "ctypes tick" in table and "compiled full horizon (simulate) |" in table
    assert "| one step |" in table  # the operation counts
    assert (tmp_path / "bench.png").stat().st_size > 5_000


def test_tune_writes_gains_figure_and_csv(tmp_path, capsys):
    import numpy as np

    import hic_sym
    from hic_sym.studies import tuning as tune

    assert main(["tune", "--scenario", "hic", "--free", "W_v", "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert "Solve_Succeeded" in printed and "max |S(x - x_d)|" in printed and "RMS |(I - S)(F_e - F_d)|" in printed
    ov = tune.load_overrides(tmp_path / "gains.json")
    assert set(ov) == {"W_v"} and len(ov["W_v"]) == 3
    assert (tmp_path / "before_after.png").stat().st_size > 20_000
    rows = list(csv.reader((tmp_path / "tuned.csv").open()))
    # the CSV is the tuned run: the gains loaded back from the JSON reproduce it
    r = hic_sym.simulate("hic", **ov)
    np.testing.assert_allclose(np.array(rows[1:], dtype=float)[:, 1:4], r.q, rtol=1e-9, atol=1e-9)  # 10 digits


@pytest.mark.parametrize("argv, match", [
    (["--free", "W_x"], "free: unknown or non-tunable gain 'W_x'"),
    (["--weight", "force=-1"], r"weights\['force'\] must be finite and >= 0"),
    (["--weight", "force"], "--weight must be NAME=VALUE"),
    (["--bound", "W_v=1:0.1"], r"bounds\['W_v'\] must satisfy 0 < lower < upper"),
    (["--robust", "0"], "robust must be a positive whole number"),
])
def test_tune_bad_input_is_one_line(tmp_path, capsys, argv, match):
    import re

    assert main(["tune", "--scenario", "hic", "--out", str(tmp_path), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and re.search(match, err), err
    assert list(tmp_path.iterdir()) == []  # nothing written
