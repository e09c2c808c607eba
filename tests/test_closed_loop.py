"""The closed loop: tracking, force regulation against a closed form, singularity, mismatch."""

import numpy as np
import pytest

import hic_sym
from hic_sym import ArmParams
from hic_sym.studies.analysis import TRACKING_METRIC, tracking_stats

FAST = 1e-6  # W_v small enough that the DLS is an exact inverse to ~1e-6 relative


@pytest.fixture(scope="module")
def runs():
    return {(sc, jla): hic_sym.simulate(sc, jla=jla) for sc in ("ic", "hic")
            for jla in (True, False)}


@pytest.mark.parametrize("jla", [True, False])
def test_ic_tracking_with_paper_gains(runs, jla):
    r = runs[("ic", jla)]
    st = tracking_stats(r)
    print(
        f"IC jla={jla}: {TRACKING_METRIC} = {st['e_max'] * 1e3:.2f} mm, RMS "
        f"{st['e_rms'] * 1e3:.2f} mm")
    # Regression guard: the paper's W_v = 20 dominates J^T W_e J (~1), so the hand lags the path by
    # up to 41.9 mm (JLA on) / 40.8 mm (off) here (RMS 20.3 / 19.6 mm); 45 mm is that with margin.
    # The path's amplitude is 100 mm, so the hand does follow it, loosely.
    assert st["e_max"] < 0.045
    assert st["e_rms"] < 0.03


@pytest.mark.parametrize("jla", [True, False])
def test_ic_tracking_is_exact_when_the_dls_is_undamped(jla):
    """The error above is the DLS damping, not the law: with W_v -> 0 the start on the path and at
    rest is matched by the reference, and the impedance keeps e = 0."""
    r = hic_sym.simulate("ic", jla=jla, W_v=(FAST,) * 3)
    err = tracking_stats(r)["e_max"]
    print(f"IC jla={jla}, W_v={FAST}: {TRACKING_METRIC} = {err:.2e} m")
    # the damping's residual (3.8e-6 m), ~W_v / (J^T W_e J) times the commanded motion
    assert err < 1e-5


def _force_steady_error_amplitude(M_d, B_d, K_e, w, amp):
    """In contact and with an exact inner loop, y obeys M_d u'' + B_d u' + K_e u = F_d (u = y -
    y_wall), so F_e = K_e u is F_d through G(s) = K_e / (M_d s^2 + B_d s + K_e); the steady error of
    the sinusoidal part is amp |G(jw) - 1|."""
    G = K_e / (K_e - M_d * w**2 + 1j * B_d * w)
    return amp * abs(G - 1)


def test_hic_force_converges_to_closed_form():
    r = hic_sym.simulate("hic", jla=False, W_v=(FAST,) * 3)
    e = r.F_e[:, 1] - r.F_d[:, 1]
    late = r.t >= 1.0  # the contact transient (time constants 2 M_d / B_d = 50 ms) is long gone
    expected = _force_steady_error_amplitude(5.0, 200.0, 1e4, np.pi / 2, 5.0)
    print(
        f"HIC, W_v={FAST}: max |F_e - F_d| after 1 s = {np.abs(e[late]).max():.4f} N, closed form "
        f"{expected:.4f} N")
    # the closed form neglects the DLS damping residual and the x-y coupling through it (~1e-4 N)
    assert np.abs(e[late]).max() == pytest.approx(expected, abs=2e-3)
    assert np.all(r.F_e[:, 1] <= 0)  # the wall only pushes


@pytest.mark.parametrize("jla", [True, False])
def test_hic_force_with_paper_gains(runs, jla):
    r = runs[("hic", jla)]
    e = r.F_e[:, 1] - r.F_d[:, 1]
    late = r.t >= 0.5
    print(f"HIC jla={jla}: max |F_e - F_d| after 0.5 s = {np.abs(e[late]).max():.2f} N, "
          f"RMS {np.sqrt(np.mean(e[late] ** 2)):.2f} N; {TRACKING_METRIC} = "
          f"{tracking_stats(r)['e_max'] * 1e3:.1f} mm")
    assert np.all(r.F_e[:, 1] <= 0)  # never a pull
    assert np.all(r.F_e[r.t >= 0.05, 1] < 0)  # contact is kept once made
    # Regression guard: with W_v = 20 the force error reaches 14.4 N (JLA on) / 11.0 N (off) after
    # the first transient: the force does not converge to F_d with the paper's weights. 16 N is
    # margin.
    assert np.abs(e[late]).max() < 16.0
    # the mean force is still near the mean desired force (-30 N)
    assert abs(r.F_e[late, 1].mean() - r.F_d[late, 1].mean()) < 3.0


def test_wall_force_is_unilateral():
    import casadi as ca

    from hic_sym.sim.environment import wall_force_expr
    x, dx, wall = ca.SX.sym("x", 2), ca.SX.sym("dx", 2), ca.SX.sym("wall", 3)
    f = ca.Function("f", [x, dx, wall], [wall_force_expr(x, dx, wall)])
    w = [0.1, 1e4, 50.0]
    np.testing.assert_allclose(np.array(f([0.3, 0.11], [0, 0], w)).ravel(), [0, 0])  # above: none
    np.testing.assert_allclose(np.array(f([0.3, 0.099], [0, 0], w)).ravel(), [0, -10.0], atol=1e-9)
    # leaving fast: the damper would pull, the wall gives zero instead
    np.testing.assert_allclose(np.array(f([0.3, 0.099], [0, 1.0], w)).ravel(), [0, 0])
    np.testing.assert_allclose(np.array(f([0.3, 0.099], [0, -0.1], w)).ravel(), [0, -15.0],
                               atol=1e-9)


def _check_law_at_singularity(f, W_v: float, compare: bool = True) -> None:
    """The law itself, not the safety layer, at and near the stretched-out arm (q2 = q3 = 0, where J
    has rank 1): no invalid-result fault (bit 1), no torque saturation (bit 2, so tau_max is not
    what bounds the torque), and ddq_cmd and tau equal to the numpy law
    (bench.oracle.NumpyController, with its own kinematics and closed-form task derivatives)."""
    from hic_sym.bench.oracle import NumpyController
    from hic_sym.control.faults import FAULT_INVALID_INPUT, FAULT_TORQUE_SATURATED
    from hic_sym.control.gains import ControllerGains

    p = ArmParams.paper()
    model = hic_sym.ArmModel(p)
    npc = NumpyController(p, ControllerGains(S=(1.0, 0.0), W_v=(W_v,) * 3))
    rng = np.random.default_rng(5)
    for eps in (0.0, 1e-9, 1e-6, 1e-3):
        for _ in range(10):
            q = np.array([rng.uniform(-1, 1), eps * rng.uniform(-1, 1), eps * rng.uniform(-1, 1)])
            # the desired hand within 2 cm of the hand: impedance forces of tens of N, as on the
            # paper's paths
            x_d = np.array(model.fk(q)).ravel() + rng.uniform(-0.02, 0.02, 2)
            args = {"q": q, "dq": rng.uniform(-0.3, 0.3, 3), "x_d": x_d, "dx_d": [0.0, 0.0],
                    "ddx_d": [0.0, 0.0], "F_e": rng.uniform(-30, 0, 2), "F_d": [0.0, -30.0]}
            out = {k: np.array(v).ravel() for k, v in f.call(
                {**args, "S": [1, 0], "W_v": W_v}).items()}
            fault = int(out["fault"][0])
            assert not fault & FAULT_INVALID_INPUT, (q, fault)
            assert not fault & FAULT_TORQUE_SATURATED, f"saturated at q = {q}: tau = {out['tau']}"
            if not compare:  # (the negative control checks the saturation alone)
                continue
            tau, ddq = npc(q, args["dq"], *(np.asarray(args[k], dtype=float) for k in
                                            ("x_d", "dx_d", "ddx_d", "F_d", "F_e")),
                           np.array(model.M(q)), np.array(model.bias(q, args["dq"])).ravel())
            # same law, two implementations: rounding, amplified by cond(A) <= (|J|^2 w_e + W_v) /
            # W_v, at most ~2 for the damped law here
            np.testing.assert_allclose(out["ddq_cmd"], ddq, rtol=1e-9, atol=1e-9)
            np.testing.assert_allclose(out["tau"], tau, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("backend", ["compiled", "interpreted"])
@pytest.mark.parametrize("W_v", [20.0, 1.0])
def test_law_is_finite_and_unsaturated_at_the_singularity(backend, W_v):
    _check_law_at_singularity(hic_sym.controller(backend), W_v)


def test_without_dls_damping_the_law_fails_at_the_singularity():
    """The damping is what keeps the law bounded: with W_v -> 0 the same check fails (the DLS gain
    grows like 1 / W_v near rank loss, the torque reaches 1e5 N m and saturates)."""
    with pytest.raises(AssertionError, match="saturated at q"):
        _check_law_at_singularity(hic_sym.controller("compiled"), 1e-12, compare=False)


def test_mismatched_plant_runs_and_differs():
    p = ArmParams.paper()
    heavy = ArmParams(**{**p.as_dict(), "masses": tuple(1.2 * m for m in p.masses),
                         "inertias": tuple(1.2 * i for i in p.inertias)})
    nominal = hic_sym.simulate("ic", W_v=(FAST,) * 3, T=1.0)
    off = hic_sym.simulate("ic", W_v=(FAST,) * 3, T=1.0, plant=heavy)
    assert off.backend == "compiled"
    e_nom = tracking_stats(nominal)["e_max"]
    e_off = tracking_stats(off)["e_max"]
    print(
        f"IC 1 s, W_v={FAST}: {TRACKING_METRIC} {e_nom:.2e} m nominal, {e_off:.2e} m "
        f"with a 20 % heavier plant")
    # computed torque cancels the plant exactly only when the models match: the mismatch leaves a
    # 30x larger error here (3.8e-6 m nominal is the DLS damping's residual); 10x is the guard
    assert e_off > 10 * e_nom
    assert e_off < 0.01  # the impedance still holds the hand near the path
