"""The closed loop: tracking, force regulation against a closed form, singularity, mismatch."""

import numpy as np
import pytest

import hic_sym
from hic_sym import ArmParams

FAST = 1e-6  # W_v small enough that the DLS is an exact inverse to ~1e-6 relative


@pytest.fixture(scope="module")
def runs():
    return {(sc, jla): hic_sym.simulate(sc, jla=jla) for sc in ("ic", "hic") for jla in (True, False)}


@pytest.mark.parametrize("jla", [True, False])
def test_ic_tracking_with_paper_gains(runs, jla):
    r = runs[("ic", jla)]
    err = np.linalg.norm(r.tracking_error(), axis=1)
    print(f"IC jla={jla}: max |x - x_d| = {err.max() * 1e3:.2f} mm, RMS {np.sqrt(np.mean(err**2)) * 1e3:.2f} mm")
    # Regression guard: the paper's W_v = 20 dominates J^T W_e J (~1), so the hand lags the path by
    # up to 40.2 mm (JLA on) / 38.9 mm (off) here; 45 mm is that with margin. The path's amplitude is
    # 100 mm, so the hand does follow it, loosely.
    assert err.max() < 0.045
    assert np.sqrt(np.mean(err**2)) < 0.03


@pytest.mark.parametrize("jla", [True, False])
def test_ic_tracking_is_exact_when_the_dls_is_undamped(jla):
    """The error above is the DLS damping, not the law: with W_v -> 0 the start on the path and at
    rest is matched by the reference, and the impedance keeps e = 0."""
    r = hic_sym.simulate("ic", jla=jla, W_v=(FAST,) * 3)
    err = np.linalg.norm(r.tracking_error(), axis=1).max()
    print(f"IC jla={jla}, W_v={FAST}: max |x - x_d| = {err:.2e} m")
    assert err < 1e-5  # the damping's residual, ~W_v / (J^T W_e J) times the commanded motion


def _force_steady_error_amplitude(M_d, B_d, K_e, w, amp):
    """In contact and with an exact inner loop, y obeys M_d u'' + B_d u' + K_e u = F_d (u = y - y_wall),
    so F_e = K_e u is F_d through G(s) = K_e / (M_d s^2 + B_d s + K_e); the steady error of the
    sinusoidal part is amp |G(jw) - 1|."""
    G = K_e / (K_e - M_d * w**2 + 1j * B_d * w)
    return amp * abs(G - 1)


def test_hic_force_converges_to_closed_form():
    r = hic_sym.simulate("hic", jla=False, W_v=(FAST,) * 3)
    e = r.F_e[:, 1] - r.F_d[:, 1]
    late = r.t >= 1.0  # the contact transient (time constants 2 M_d / B_d = 50 ms) is long gone
    expected = _force_steady_error_amplitude(5.0, 200.0, 1e4, np.pi / 2, 5.0)
    print(f"HIC, W_v={FAST}: max |F_e - F_d| after 1 s = {np.abs(e[late]).max():.4f} N, closed form {expected:.4f} N")
    # the closed form neglects the DLS damping residual and the x-y coupling through it (~1e-4 N)
    assert np.abs(e[late]).max() == pytest.approx(expected, abs=2e-3)
    assert np.all(r.F_e[:, 1] <= 0)  # the wall only pushes


@pytest.mark.parametrize("jla", [True, False])
def test_hic_force_with_paper_gains(runs, jla):
    r = runs[("hic", jla)]
    e = r.F_e[:, 1] - r.F_d[:, 1]
    late = r.t >= 0.5
    print(f"HIC jla={jla}: max |F_e - F_d| after 0.5 s = {np.abs(e[late]).max():.2f} N, "
          f"RMS {np.sqrt(np.mean(e[late] ** 2)):.2f} N; max |x - x_d| = {np.abs(r.tracking_error()[:, 0]).max() * 1e3:.1f} mm")
    assert np.all(r.F_e[:, 1] <= 0)  # never a pull
    assert np.all(r.F_e[r.t >= 0.05, 1] < 0)  # contact is kept once made
    # Regression guard: with W_v = 20 the force error reaches 14.4 N (JLA on) / 11.0 N (off) after the
    # first transient: the force does not converge to F_d with the paper's weights. 16 N is margin.
    assert np.abs(e[late]).max() < 16.0
    # the mean force is still near the mean desired force (-30 N)
    assert abs(r.F_e[late, 1].mean() - r.F_d[late, 1].mean()) < 3.0


def test_wall_force_is_unilateral():
    import casadi as ca

    from hic_sym.environment import wall_force_expr
    x, dx, wall = ca.SX.sym("x", 2), ca.SX.sym("dx", 2), ca.SX.sym("wall", 3)
    f = ca.Function("f", [x, dx, wall], [wall_force_expr(x, dx, wall)])
    w = [0.1, 1e4, 50.0]
    np.testing.assert_allclose(np.array(f([0.3, 0.11], [0, 0], w)).ravel(), [0, 0])  # above: none
    np.testing.assert_allclose(np.array(f([0.3, 0.099], [0, 0], w)).ravel(), [0, -10.0], atol=1e-9)
    # leaving fast: the damper would pull, the wall gives zero instead
    np.testing.assert_allclose(np.array(f([0.3, 0.099], [0, 1.0], w)).ravel(), [0, 0])
    np.testing.assert_allclose(np.array(f([0.3, 0.099], [0, -0.1], w)).ravel(), [0, -15.0], atol=1e-9)


@pytest.mark.parametrize("backend", ["compiled", "interpreted"])
def test_controller_finite_at_and_near_singularity(backend):
    f = hic_sym.controller(backend)
    rng = np.random.default_rng(5)
    for eps in (0.0, 1e-9, 1e-6, 1e-3):
        for _ in range(10):
            q = np.array([rng.uniform(-1, 1), eps * rng.uniform(-1, 1), eps * rng.uniform(-1, 1)])
            out = f.call({"q": q, "dq": rng.uniform(-1, 1, 3), "x_d": rng.uniform(0.3, 0.6, 2),
                          "F_e": rng.uniform(-30, 0, 2), "F_d": [0, -30], "S": [1, 0]})
            for k, v in out.items():
                assert np.all(np.isfinite(np.array(v))), (k, q)
            # W_v = 20 bounds the DLS gain by |J| / 20, so torques stay of the order of the
            # impedance forces times the lever arm (< 1e3 N m here)
            assert np.abs(np.array(out["tau"])).max() < 1e3


def test_mismatched_plant_runs_and_differs():
    p = ArmParams.paper()
    heavy = ArmParams(**{**p.as_dict(), "masses": tuple(1.2 * m for m in p.masses),
                         "inertias": tuple(1.2 * i for i in p.inertias)})
    nominal = hic_sym.simulate("ic", W_v=(FAST,) * 3, T=1.0)
    off = hic_sym.simulate("ic", W_v=(FAST,) * 3, T=1.0, plant=heavy)
    assert off.backend == "compiled"
    e_nom = np.abs(nominal.tracking_error()).max()
    e_off = np.abs(off.tracking_error()).max()
    print(f"IC 1 s, W_v={FAST}: max error {e_nom:.2e} m nominal, {e_off:.2e} m with a 20 % heavier plant")
    # computed torque cancels the plant exactly only when the models match: the mismatch leaves a
    # 27x larger error here (3.8e-6 m nominal is the DLS damping's residual); 10x is the guard
    assert e_off > 10 * e_nom
    assert e_off < 0.01  # the impedance still holds the hand near the path
