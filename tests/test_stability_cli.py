"""``hic-sym stability``, the range tuning of the README and the export's check, as a user runs
them: the README's tuning command word for word (a range tuning, about 7 minutes), its gains
certified and checked on held-out device runs; the stage-tuned gains refused by ``stability`` (exit
1) and by ``export`` (exit 1, naming the worst point) unless ``--allow-unstable``; every bad flag
one line."""

import csv
import json
import shlex
from pathlib import Path

import pytest

from hic_sym.cli import main
from hic_sym.studies.tuning import load_overrides

DATA = Path(__file__).parent / "data"
STAGE = DATA / "stage_tuned_gains.json"
README_TUNE = ("tune --scenario hic --free W_v,B_d,K_d,M_d --walls 1e3:1e5 --delays 0:3 "
               "--mass-spread 0.3 --sampling tick --tick-param t_soft=0.3 "
               "--tick-param F_axes_only=1 --tick-param K_I=7 --out DIR")


@pytest.fixture(scope="module")
def range_tuned(tmp_path_factory):
    out = tmp_path_factory.mktemp("range_tuned")
    argv = [a if a != "DIR" else str(out) for a in shlex.split(README_TUNE)]
    code = main(["--quiet", *argv])
    return code, out


def test_the_readme_range_tuning_holds_its_range(range_tuned):
    """The README's device tuning (the tick's shaping on, SR-14 to SR-16) against issue 35's bars
    on its own held-out draws and the nominal tick; notebook 10 checks them again over 1000 device
    runs at a seed the tuner never saw (2026)."""
    code, out = range_tuned
    assert code == 0
    data = json.loads((out / "gains.json").read_text())
    assert data["environment"] == {"walls": [1e3, 1e5], "wall_damping": [0.0, 0.0],
                                   "delays": [0.0, 3.0],
                                   "mass_spread": 0.3, "noise": 1.0}
    assert data["margin"] == 1e-3
    cert = data["certificate"]
    assert cert["holds"] and cert["points"] == 60 and cert["worst_rho"] < 1 - 1e-3
    # prediction against simulation: every point compared (none in the band), none disagreeing
    assert cert["agreement"]["compared"] == 60 and cert["agreement"]["disagreed"] == 0
    held = data["robust"]["held_out"]
    # held-out device runs over the range, another seed: the bars (0 diverged, p95 0.15 mm, 0.35 N)
    assert held["plants"] == 1000 and held["diverged"] == 0 and held["latched"] == 0
    assert held["p95_tracking_mm"] <= 0.15 and held["p95_force_err_N"] <= 0.35
    # nominal on the tick: the bars 0.1 mm and 0.03 N
    assert (data["metrics_after"]["tracking_mm"] <= 0.1
            and data["metrics_after"]["force_err_N"] <= 0.03)
    assert {k: data["overrides"][k] for k in ("t_soft", "F_axes_only", "K_I")} == {
        "t_soft": 0.3, "F_axes_only": 1.0, "K_I": 7.0}
    # the gains notebook 10 and the docs report (examples/hic_range_tuned_shaped_gains.json) are
    # this command's: the search is seeded and deterministic; 1e-6 leaves room for another libm's
    # last bits over 100 iterations
    committed = json.loads((Path(__file__).parents[1] / "examples"
                            / "hic_range_tuned_shaped_gains.json").read_text())
    for k, v in committed["overrides"].items():  # ("sampling": "tick", a word)
        assert data["overrides"][k] == (v if isinstance(v, str) else pytest.approx(v, rel=1e-6)), k


def test_stability_passes_the_range_tuned_gains_and_refuses_the_stage_tuned(range_tuned, tmp_path,
        capsys):
    _, out = range_tuned
    assert main(["stability", "--gains", str(out / "gains.json"), "--out",
                 str(tmp_path / "ok")]) == 0
    printed = capsys.readouterr().out
    assert "stable over walls 1000..100000 N/m" in printed and "the gains file's range" in printed
    rows = list(csv.DictReader((tmp_path / "ok" / "stability.csv").open()))
    agree = [r["agrees"] for r in rows if r["agrees"] != ""]
    # every point settles; those the simulations decide (>= 12 measured) agree, the bar 97 %
    assert {r["settled"] for r in rows} == {"1"} and len(agree) >= 10
    assert agree.count("1") >= 0.97 * len(agree)
    assert main(["stability", "--gains", str(STAGE), "--out", str(tmp_path / "bad")]) == 1
    printed = capsys.readouterr().out
    assert "NOT stable" in printed and "why: at K_e" in printed
    rows = list(csv.DictReader((tmp_path / "bad" / "stability.csv").open()))
    assert len(rows) == 60 and {r["settled"] for r in rows} <= {"0", "1", ""}
    agree = [r["agrees"] for r in rows if r["agrees"] != ""]
    # the bar: prediction and simulation agree on >= 97 % (of >= 25 points they decide: 27 measured)
    assert len(agree) >= 25 and agree.count("1") >= 0.97 * len(agree)
    assert (tmp_path / "bad" / "stability.png").stat().st_size > 20_000


def test_export_refuses_gains_that_are_not_stable_over_their_range(tmp_path, capsys):
    assert main(["export", "c", "--gains", str(STAGE), "--out", str(tmp_path / "c")]) == 1
    err = capsys.readouterr().err
    assert "records no environment range: checked against the hic scenario's default range" in err
    assert "refusing to export" in err and "worst rho" in err and "K_e 100000 N/m" in err
    assert not (tmp_path / "c").exists()  # nothing written
    assert main(["export", "c", "--gains", str(STAGE), "--allow-unstable", "--out",
                 str(tmp_path / "c")]) == 0
    assert "exported although" in capsys.readouterr().err and (
        tmp_path / "c" / "hic_tick.c").is_file()
    # the export says so itself: its manifest and README record the failed check
    said = json.loads((tmp_path / "c" / "manifest.json").read_text())["export"]["stability"]
    assert said.startswith("NOT stable over the range, exported with --allow-unstable") and \
        "worst rho" in said, said
    assert "NOT stable over the range" in (tmp_path / "c" / "README.md").read_text()


def test_export_accepts_the_range_tuned_gains(range_tuned, tmp_path, capsys):
    _, out = range_tuned
    assert main(["export", "c", "--gains", str(out / "gains.json"), "--out",
                 str(tmp_path / "c")]) == 0
    assert "checked: stable over walls 1000..100000 N/m" in capsys.readouterr().out
    said = json.loads((tmp_path / "c" / "manifest.json").read_text())["export"]["stability"]
    assert said.startswith("checked: stable over walls 1000..100000 N/m"), said
    assert load_overrides(out / "gains.json")["K_d"]  # the tuned gains, read back


@pytest.mark.parametrize("flags, text", [
    (["--walls", "1e5:1e3"], "walls (--walls): LO must not exceed HI, got 100000:1000"),
    (["--walls=-1:1e3"], "walls (--walls) must not be negative"),
    (["--delays", "0:5"], "delays (--delays): 5 ms is 5 steps of h = 0.001 s"),
    (["--margin", "1.5"], "--margin must be a stability margin 1 - rho in (0, 1), got 1.5"),
    (["--margin", "x"], "--margin must be a number in (0, 1), got 'x'"),
    (["--mass-spread", "2"], "mass_spread (--mass-spread) must be in [0, 0.9]"),
])
def test_bad_range_flags_are_one_line(flags, text, tmp_path, capsys):
    for cmd in (["stability", "--gains", str(STAGE)], ["tune", "--free", "W_v"]):
        assert main([*cmd, *flags, "--out", str(tmp_path / "x")]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and text in err, err
        assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("flags, text", [
    (["--sensor-delay", "2"], "--sensor-delay 2 is not an option of stability: the map's delays"),
    (["--wall-gives-way", "1.5"], "--wall-gives-way 1.5 is not an option of stability"),
    (["--sampling", "stage"], "--sampling stage: stability maps the device tick"),
])
def test_stability_refuses_the_run_options_it_cannot_honour(flags, text, tmp_path, capsys):
    """A run option the map would ignore (its delays are the range's, its rest points press the
    wall, it is always the device tick) is one line naming it, exit 2, nothing written."""
    assert main(["stability", "--gains", str(STAGE), *flags, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and text in err, err
    assert not (tmp_path / "x").exists()


def test_export_names_the_flag_a_bad_tick_setting_came_from(tmp_path, capsys):
    """A --tick-param out of its range is blamed on the flag, not on the gains file beside it."""
    shaped = Path(__file__).parents[1] / "examples" / "hic_range_tuned_shaped_gains.json"
    assert main(["export", "c", "--gains", str(shaped), "--tick-param", "K_I=-1", "--out",
                 str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("hic-sym: error: --tick-param: K_I must be in [0, 1e+09]"), err
    assert not (tmp_path / "c").exists()

