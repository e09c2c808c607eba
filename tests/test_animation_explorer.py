"""The arm animated (plots.animate, hic-sym animate), the README's picture, and the live explorer's
callback driven without a browser."""

import math

import matplotlib

matplotlib.use("Agg")

from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from PIL import Image  # noqa: E402

import hic_sym  # noqa: E402
from hic_sym.cli import main
from hic_sym.studies import analysis
from hic_sym.viz import animation, plots
from hic_sym.viz.explorer import SLIDERS, Explorer

REPO = Path(__file__).resolve().parents[1]

README_GIF = REPO / "media" / "hic_jla.gif"
# the README picture's command, less --out
README_CMD = ["animate", "--scenario", "hic", "--fps", "15"]


@pytest.fixture(scope="module")
def hic_run():
    return hic_sym.simulate("hic", jla=True)


# animations built to inspect their frames, never saved: matplotlib warns on deleting them
pytestmark = pytest.mark.filterwarnings("ignore:Animation was deleted without rendering")


@pytest.fixture(autouse=True)
def _collect_unsaved_animations():
    """Delete this module's unsaved animations here, under the filter above, and not whenever the
    garbage collector next runs (in another module's test, where the warning would show)."""
    yield
    import gc
    import warnings

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "Animation was deleted without rendering")
        gc.collect()


def test_frames_cover_the_whole_run_in_real_time(hic_run):
    anim = plots.animate(hic_run, fps=25)
    idx = anim.frame_indices
    assert idx[0] == 0 and idx[-1] == len(hic_run.t) - 1  # the whole 4 s
    # real time: one frame every 1/25 s of the run (40 steps of 1 ms), 101 frames for 4 s
    assert len(idx) == 101
    np.testing.assert_allclose(np.diff(hic_run.t[idx]), 0.04, atol=1e-9)
    half = plots.animate(hic_run, fps=25, speed=2.0).frame_indices
    assert len(half) == 51  # twice real time: half the frames


def test_frame_draws_the_arm_the_force_and_the_limits(hic_run):
    anim = plots.animate(hic_run, fps=10, force_scale=0.002)
    k = int(np.argmax(hic_run.q[anim.frame_indices, 0]))  # the frame where q1 is highest
    i = anim.frame_indices[k]
    artists = anim.draw_frame(k)
    links, joints, arrow = artists[:3], artists[3], artists[5]
    # the hand's end of the last link is the forward kinematics of the run at that step
    np.testing.assert_allclose([links[2].get_xdata()[1], links[2].get_ydata()[1]], hic_run.x[i],
                               atol=1e-12)
    # the arrow is the force on the wall, 0.002 m per N
    np.testing.assert_allclose([arrow.U[0], arrow.V[0]], hic_run.F_e[i] * 0.002, rtol=1e-12)
    # q1 is beyond its 80 deg limit there (notebook 02: by 30.2 deg): the shoulder's link is red
    assert hic_run.q[i, 0] > hic_run.params.q_max[0]
    assert matplotlib.colors.same_color(links[0].get_color(), "tab:red")
    assert matplotlib.colors.same_color(joints.get_facecolors()[0], "tab:red")
    inside = [j for j in range(3) if hic_run.params.q_min[j] <= hic_run.q[i, j]
              <= hic_run.params.q_max[j]]
    for j in inside:
        assert matplotlib.colors.same_color(links[j].get_color(), "tab:blue")


def _elbow_dive(r, t0=1.0, t1=1.5, q1_deg=-40.0):
    """The run with q1 set to q1_deg from t0 to t1 s: the elbow 0.25 sin(40 deg) = 0.161 m below
    y = 0, 0.29 m below the wall's surface y = 0.1299 (the hand's columns left as run: only the
    drawing reads q)."""
    import dataclasses

    q = r.q.copy()
    window = (r.t >= t0) & (r.t < t1)
    q[window, 0] = math.radians(q1_deg)
    return dataclasses.replace(r, q=q), window


def test_a_link_through_the_wall_is_listed_and_drawn_red(hic_run):
    # the paper's elbow and wrist stay above y_wall (min 0.157 m)
    assert analysis.wall_crossings(hic_run)[0] == []
    assert plots.animate(hic_run, fps=5).wall_crossings == []
    dive, window = _elbow_dive(hic_run)
    crossings, mask = analysis.wall_crossings(dive)
    # the elbow (joint 2) and the wrist (joint 3) below the surface: every link touches one of them
    assert [c.link for c in crossings] == [1, 2, 3]
    elbow = 0.1299 - 0.25 * math.sin(math.radians(-40.0))  # 0.2906 m
    for c in crossings:
        # 500 steps of 1 ms, from t = 1 s
        assert c.first_t == pytest.approx(1.0, abs=1e-9) and c.duration == pytest.approx(0.5,
                abs=1e-9)
    # link 1 ends at the elbow: the same sine
    assert crossings[0].depth == pytest.approx(elbow, rel=1e-12)
    # link 2 spans the elbow and the wrist: the deeper of both
    assert crossings[1].depth >= crossings[0].depth
    assert all(np.array_equal(mask[:, j], window) for j in range(3))
    anim = plots.animate(dive, fps=10)
    assert [c.link for c in anim.wall_crossings] == [1, 2, 3]
    k = int(np.flatnonzero(window[anim.frame_indices])[0])
    links = anim.draw_frame(k)[:3]
    assert all(matplotlib.colors.same_color(x.get_color(), "tab:red") for x in links)
    # q1 inside its limits, above the wall
    k_before = int(np.flatnonzero(hic_run.t[anim.frame_indices] < 0.2)[-1])
    assert not any(matplotlib.colors.same_color(x.get_color(), "tab:red")
                   for x in anim.draw_frame(k_before)[:3])


def test_the_force_arrow_scales_with_the_arm(hic_run):
    import dataclasses

    # 0.002 m/N, as before
    assert plots.animate(hic_run, fps=5).force_scale == pytest.approx(0.6 / 300, rel=1e-12)
    # a 3-m arm (the drawing reads lengths)
    big = dataclasses.replace(hic_run.params, lengths=(1.25, 1.25, 0.5))
    r = dataclasses.replace(hic_run, params=big)
    anim = plots.animate(r, fps=5)
    assert anim.force_scale == pytest.approx(3.0 / 300, rel=1e-12)  # 10 N = 10 cm
    k = len(anim.frame_indices) - 1
    arrow = anim.draw_frame(k)[5]
    np.testing.assert_allclose([arrow.U[0], arrow.V[0]], r.F_e[anim.frame_indices[k]] * 0.01,
                               rtol=1e-12)
    labels = [t.get_text() for t in anim._fig.legends[0].get_texts()]
    assert "contact force (10 N = 10 cm)" in labels


def test_arm_points_is_the_arms_joint_points(hic_run):
    q = hic_run.q[100]
    np.testing.assert_array_equal(plots.arm_points(hic_run.params.lengths, q),
                                  hic_run.params.joint_points(q))
    np.testing.assert_array_equal(plots.arm_points(hic_run.params, q),
                                  hic_run.params.joint_points(q))


@pytest.mark.parametrize("name, value", [("fps", 0), ("speed", -1.0), ("force_scale", math.nan)])
def test_bad_animation_arguments(hic_run, name, value):
    with pytest.raises(ValueError, match=name):
        plots.animate(hic_run, **{name: value})


def test_cli_animate_regenerates_the_readme_picture(tmp_path, capsys):
    """The README's GIF, made again by its command: at least 50 frames over the whole 4 s, the same
    number of frames and pixel size as the committed one."""
    out = tmp_path / "arm.gif"
    assert main([*README_CMD, "--out", str(out)]) == 0
    made, committed = Image.open(out), Image.open(README_GIF)
    # 4 s at 15 fps, both ends
    assert made.n_frames >= 50 and made.n_frames == committed.n_frames == 61
    assert made.size == committed.size
    assert 20_000 < out.stat().st_size < 3_000_000  # an animation, not an empty or a runaway file
    assert "61 frames" in capsys.readouterr().out


@pytest.mark.parametrize("out, message", [("arm.avi", "unknown animation format '.avi'"),
                                          ("no/such/dir/arm.gif", "cannot write")])
def test_cli_animate_bad_output_is_one_line(tmp_path, capsys, out, message):
    assert main(["animate", "--scenario", "hic", "--out", str(tmp_path / out)]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_cli_animate_mp4_without_ffmpeg_says_so(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(animation.shutil, "which", lambda name: None)
    assert main(["animate", "--scenario", "ic", "--out", str(tmp_path / "arm.mp4")]) == 2
    assert "ffmpeg" in capsys.readouterr().err
    assert not (tmp_path / "arm.mp4").exists()


def test_cli_animate_gain_overrides(tmp_path, capsys):
    assert main(["animate", "--scenario", "ic", "--gain", "W_v=0.1", "--fps", "5", "--T", "1",
                 "--out", str(tmp_path / "a.gif")]) == 0
    assert main(["animate", "--scenario", "ic", "--gain", "W_q=1", "--out",
                 str(tmp_path / "b.gif")]) == 2
    assert "unknown gain 'W_q'" in capsys.readouterr().err


# --- the explorer
# ------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def explorer():
    return Explorer("hic")


def _gains_by_hand(values: dict) -> dict:
    """simulate's overrides for the explorer's slider values, written out here rather than with
    ``Explorer.overrides`` (the code under test): W_v on the 3 joints, B_d, K_d, M_d on the 2 axes,
    the wall's K_e, and the barrier's K_jl with B_jl = 2 sqrt(K_jl) (critical damping) when on."""
    ov = {"W_v": (values["W_v"],) * 3, **{k: (values[k],) * 2 for k in ("B_d", "K_d", "M_d")},
          "K_e": values["K_e"], "K_jl": values["K_jl"]}
    if values["K_jl"] > 0:
        ov["B_jl"] = 2.0 * math.sqrt(values["K_jl"])
    return ov


@pytest.mark.parametrize("name", list(SLIDERS))
def test_explorer_sliders_at_their_extremes(explorer, name):
    """Each slider at each end (the others at the paper's values): draws, and prints finite metrics
    equal to those of simulate called directly with the same gains, written out by hand."""
    for value in (SLIDERS[name].lo, SLIDERS[name].hi):
        values = {k: s.default for k, s in SLIDERS.items()} | {name: value, "jla": True}
        stats = explorer.update(**values)
        assert stats["problem"] is None and stats["diverged"] is None, (name, value, stats)
        assert math.isfinite(stats["e_max_mm"]) and math.isfinite(stats["force_err_N"]), (name,
                value)
        direct = hic_sym.simulate("hic", jla=True, **_gains_by_hand(values))
        # rel 1e-12: the same compiled run, called twice
        assert stats["e_max_mm"] == pytest.approx(analysis.max_tracking_error(direct) * 1e3,
                                                  rel=1e-12)
        assert stats["force_err_N"] == pytest.approx(analysis.rms_force_error(direct), rel=1e-12)
        assert f"{name} = {value:.3g}" in explorer.caption(stats)
        png = explorer.png()
        assert png[:8] == b"\x89PNG\r\n\x1a\n"


def test_explorer_shows_a_diverged_run_not_a_traceback(explorer):
    # a soft wall with a soft, barely damped impedance: the hand sinks 5 cm into it at t = 0.525 s
    stats = explorer.update(K_e=1e3, K_d=100.0, B_d=10.0, W_v=20.0, M_d=5.0, K_jl=0.0, jla=True)
    assert stats["diverged"] is not None and "p_max" in stats["diverged"]
    assert "DIVERGED" in explorer.title and "0.525 s" in explorer.title
    assert math.isnan(stats["e_max_mm"])
    refused = explorer.update(K_d=-1.0)
    assert refused["problem"] is not None and "K_d" in refused["problem"]
    assert "REFUSED" in explorer.title
    explorer.update(**{k: s.default for k, s in SLIDERS.items()})


def test_explorer_jla_switch(explorer):
    on = explorer.update(**{k: s.default for k, s in SLIDERS.items()}, jla=True)["e_max_mm"]
    off = explorer.update(jla=False)["e_max_mm"]
    assert off == pytest.approx(analysis.max_tracking_error(hic_sym.simulate("hic", jla=False))
                                * 1e3, rel=1e-12)
    assert on != off
    with pytest.raises(ValueError, match="W_q"):
        explorer.update(W_q=1.0)
    explorer.update(jla=True)


def test_simulate_keeps_a_diverged_run_when_asked():
    r = hic_sym.simulate("hic", K_e=1e3, K_d=(100.0, 100.0), B_d=(10.0, 10.0), on_divergence="keep")
    assert "t = 0.525 s" in r.diverged
    with pytest.raises(hic_sym.SimulationError, match="t = 0.525 s"):
        hic_sym.simulate("hic", K_e=1e3, K_d=(100.0, 100.0), B_d=(10.0, 10.0))
    with pytest.raises(ValueError, match="on_divergence"):
        hic_sym.simulate("hic", on_divergence="ignore")


def test_the_wall_fades_once_it_gives_way():
    """A run whose wall gives way (t_loss): the legend says when; from then on the wall is drawn
    faded and dotted and the clock says so; before, as any wall."""
    from hic_sym.sim.simulate import simulate

    r = simulate("hic", T=3.0, t_loss=2.0, logs=("x", "x_d", "F_e"))
    anim = animation.animate(r, fps=5)
    times = r.t[anim.frame_indices]
    before, after = int(np.nonzero(times < 2.0)[0][-1]), int(np.nonzero(times >= 2.0)[0][0])
    *_, clock, span, line = anim.draw_frame(before)
    assert (line.get_alpha() == 1.0 and line.get_linestyle() == "-"
            and "wall gone" not in clock.get_text())
    assert "gives way at t = 2 s" in line.get_label()
    *_, clock, span, line = anim.draw_frame(after)
    assert (line.get_alpha() == 0.25 and line.get_linestyle() == ":"
            and "wall gone" in clock.get_text())
    assert span.get_alpha() < 0.15
