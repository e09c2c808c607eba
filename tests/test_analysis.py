"""Study metrics: the feasibility analysis against brute-force grids, the claim verdicts, errors."""

import dataclasses
import math

import numpy as np
import pytest

import hic_sym
from hic_sym.studies import analysis, workspace

P = hic_sym.ArmParams.paper()


def _grid_q1_needed(points, per_joint=500):
    """Brute force, independent of IPOPT: the planar hand at (0, q2, q3) on a dense grid of q2, q3
    within their limits; a point at radius r is reached by the grid samples of that radius with
    q1 = angle(point) - angle(sample). Returns the least excess of q1 over its limits per point."""
    model = hic_sym.ArmModel(P)
    q2 = np.linspace(P.q_min[1], P.q_max[1], per_joint)
    q3 = np.linspace(P.q_min[2], P.q_max[2], per_joint)
    G = np.array(np.meshgrid(q2, q3, indexing="ij")).reshape(2, -1)
    X = np.array(model.fk.map(G.shape[1])(np.vstack([np.zeros(G.shape[1]), G]))).T
    r, a = np.linalg.norm(X, axis=1), np.arctan2(X[:, 1], X[:, 0])
    out = []
    for p in points:
        sel = np.abs(r - np.linalg.norm(p)) < 5e-4
        q1 = (math.atan2(p[1], p[0]) - a[sel] + math.pi) % (2 * math.pi) - math.pi
        out.append(np.maximum(0.0, np.maximum(P.q_min[0] - q1, q1 - P.q_max[0])).min())
    return np.array(out)


def test_joint_needed_matches_a_brute_force_grid():
    ref = hic_sym.scenario("ic").ref
    t = np.linspace(0.0, 4.0, 21)
    pts = np.column_stack([ref.c[0] + ref.a[0] * np.cos(ref.w * t),
                           ref.c[1] + ref.a[1] * np.cos(ref.w * t)])
    ipopt = analysis.joint_needed(P, pts, 0)
    grid = _grid_q1_needed(pts)
    # the grid's q2, q3 steps (0.24 deg and 0.22 deg) and its 0.5 mm radius band (0.1 deg of q1 at
    # 0.3 m) move the grid's answer by < 0.5 deg either way
    np.testing.assert_allclose(np.degrees(ipopt), np.degrees(grid), atol=0.5)
    assert np.degrees(ipopt.max()) == pytest.approx(23.8, abs=0.05)  # notebook 04: 103.8 deg needed


def test_joint_needed_is_zero_where_the_path_is_reachable():
    d, _ = analysis.path_distance_to_workspace(P, np.array([[0.4, 0.2], [0.297, 0.194]]))
    ex = analysis.joint_needed(P, np.array([[0.4, 0.2], [0.297, 0.194]]), 0)
    assert d[0] < 1e-6 and ex[0] < 1e-6  # inside the workspace: no excess
    assert d[1] > 1e-3 and ex[1] > 0.05  # outside: both see it


def test_projection_refuses_a_non_finite_point():
    with pytest.raises(ValueError, match=r"points\[1\]"):
        analysis.path_distance_to_workspace(P, np.array([[0.4, 0.2], [math.nan, 0.2]]))


def test_projection_failure_is_an_error(monkeypatch):
    """A solver that fails on every start raises ProjectionError naming the point and IPOPT's
    status, instead of returning its last iterate as a distance."""
    real = analysis.projector(P)

    class Failing:
        def __call__(self, **kw):
            return real(**{**kw, "x0": kw["x0"]})

        def stats(self):
            return {"success": False, "return_status": "Maximum_Iterations_Exceeded"}

    monkeypatch.setattr(workspace, "projector", lambda params: Failing())
    with pytest.raises(analysis.ProjectionError, match=r"points\[0\].*Maximum_Iterations_Exceeded"):
        analysis.path_distance_to_workspace(P, np.array([[0.4, 0.2]]))


def test_claim_verdicts_follow_their_numbers():
    ok = analysis.Claim("no joint beyond its limits", 36.4, "<=", 0.5, "deg")
    assert not ok.holds and ok.verdict == "does not hold" and ok.criterion == "<= 0.5 deg"
    analysis.check_claims([ok], {"no joint beyond its limits": "does not hold"})
    # a wrong verdict in the prose is caught, with the number and the criterion in the message
    with pytest.raises(AssertionError, match=r"measured 36.4 deg <= 0.5 deg gives 'does not hold'"):
        analysis.check_claims([ok], {"no joint beyond its limits": "holds"})
    with pytest.raises(AssertionError, match="differ in"):
        analysis.check_claims([ok], {})
    with pytest.raises(ValueError, match="op"):
        analysis.Claim("x", 1.0, "=<", 0.5, "deg")
    with pytest.raises(ValueError, match="measured"):
        analysis.Claim("x", math.nan, "<=", 0.5, "deg")


def test_the_two_metrics_against_the_arrays_written_out():
    """max_tracking_error and rms_force_error against the logged columns, axis by axis (no masks, no
    S): IC's both axes, HIC's X for position and Y for force from t = 0.5 s."""
    ic, hic = hic_sym.simulate("ic"), hic_sym.simulate("hic")
    dx, dy = ic.x[:, 0] - ic.x_d[:, 0], ic.x[:, 1] - ic.x_d[:, 1]
    # rel 1e-12: the same floating-point sums in another order
    assert analysis.max_tracking_error(ic) == pytest.approx(
        max(math.hypot(a, b) for a, b in zip(dx, dy)), rel=1e-12)
    assert analysis.max_tracking_error(hic) == pytest.approx(
        np.abs(hic.x[:, 0] - hic.x_d[:, 0]).max(), rel=1e-12)
    late = [f - fd for t, f, fd in zip(hic.t, hic.F_e[:, 1], hic.F_d[:, 1]) if t >= 0.5]
    assert analysis.rms_force_error(hic) == pytest.approx(
        math.sqrt(sum(v * v for v in late) / len(late)), rel=1e-12)
    assert math.isnan(analysis.rms_force_error(ic))  # IC has no force-controlled axis
    # the same run read with the other selection matrix gives other numbers: S is what picks the
    # axes
    swapped = dataclasses.replace(hic, scenario=dataclasses.replace(hic.scenario, S=(0.0, 1.0)))
    assert analysis.max_tracking_error(swapped) == pytest.approx(
        np.abs(hic.x[:, 1] - hic.x_d[:, 1]).max(), rel=1e-12)
    assert analysis.max_tracking_error(swapped) != pytest.approx(analysis.max_tracking_error(hic),
            rel=1e-3)
    # the summary row and the tables carry the same two numbers, headed by their metric
    row = analysis.summary_row(hic)
    assert (row["max_tracking_error"], row["rms_force_error"]) == (analysis.max_tracking_error(hic),
                                                                   analysis.rms_force_error(hic))
    assert "max \\|S(x - x_d)\\| (mm)" in analysis.markdown_table([row])
    for bad in (-0.1, 5.0, math.nan, "soon"):
        with pytest.raises(ValueError, match="t_settle"):
            analysis.rms_force_error(hic, bad)
