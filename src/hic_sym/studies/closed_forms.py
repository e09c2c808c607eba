"""Closed forms of a 1-DOF sampled impedance loop: what ``studies.linearize.radius_of`` is checked
against.

The generic stability tool linearizes a sampled loop's one-step map by CasADi's AD and takes the
spectral radius of the Jacobian; nothing in it knows the loop. This module is the loop it can be
checked on, solved by hand: a mass m (kg) with physical damping b (N s/m), ``m x'' + b x' = u``, u
held over each period T (s) (zero-order hold), under a sampled virtual wall acting on a measurement
k whole steps old::

    u_n = -K x_{n-k} - B (x_{n-k} - x_{n-k-1}) / T        (K in N/m, B in N s/m)

- ``zoh_mass_matrices``: the exact ZOH discretization (Phi, Gamma) of the plant;
- ``characteristic_polynomial``: the closed loop's characteristic
  polynomial in z, from the transfer functions;
- ``jury_stable``: the Jury (Schur-Cohn) test of a polynomial, without computing its roots;
- ``impedance_1dof_map``: the same loop as a CasADi one-step map built the way the device loop is
  (RK4 substeps with the input held, a delay buffer in the state), the input ``radius_of`` takes;
- ``colgate_passive``: the Colgate-Schenkel sufficient condition for the sampled wall's passivity;
- ``force_lag_rms``: the force-controlled axis' lag behind a slow sinusoidal force reference on a
  wall, an approximation of the force metric on a noiseless nominal run.

Two derivations that share nothing but the physics (the polynomial's roots and the map's
eigenvalues, the Jury recursion and the eigenvalues' moduli) must agree;
``tests/test_stability_closed_forms.py`` checks it.
"""

from __future__ import annotations

import functools
import math
import numbers

import casadi as ca
import numpy as np

from hic_sym.arm.params import finite_number

__all__ = ["jury_stable", "zoh_mass_matrices", "characteristic_polynomial", "impedance_1dof_map",
           "colgate_passive", "force_lag_rms", "max_force_damping"]

MAX_DELAY = 3  # whole steps of measurement delay the loop's closed forms are written for


def _bounded(name: str, value, strict: bool) -> float:
    """``value`` as a finite float, > 0 (``strict``) or >= 0, or a ValueError naming ``name`` and
    the value."""
    v = finite_number(name, value)
    if v < 0 or (strict and v == 0):
        raise ValueError(f"{name} must be {'>' if strict else '>='} 0, got {value!r}")
    return v


def _whole(name: str, value, lo: int, hi: int) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value,
            numbers.Real) or not math.isfinite(value) \
            or value != int(value) or not lo <= int(value) <= hi:
        raise ValueError(f"{name} must be a whole number in {lo}..{hi}, got {value!r}")
    return int(value)


def _loop(m, b, K, B, T, k) -> tuple[float, float, float, float, float, int]:
    return (_bounded("m", m, True), _bounded("b", b, False), _bounded("K", K, False),
            finite_number("B", B),
            _bounded("T", T, True), _whole("k", k, 0, MAX_DELAY))


def jury_stable(coeffs) -> bool:
    """Whether every root of a real polynomial lies strictly inside the unit circle
    (Jury / Schur-Cohn).

    Parameters
    ----------
    coeffs : sequence of float
        The coefficients a_0, ..., a_n, highest power first (a_0 != 0). A constant (n = 0) has no
        roots: True.

    Notes
    -----
    The Jury table's rows, as the Schur-Cohn recursion: with p(z) = a_0 z^n + ... + a_n and its
    reverse p*(z) = z^n p(1/z), the product of the roots is ``|a_n / a_0|``, so ``|a_n|`` >=
    ``|a_0|`` means a root on or outside the circle. Otherwise ``|a_n p*|`` < ``|a_0 p|`` on ``|z|``
    = 1, and by Rouche a_0 p - a_n p* has as many roots inside as p; its constant term is zero, so
    (a_0 p - a_n p*) / z, of degree n - 1, is stable iff p is. Each row is rescaled to its largest
    coefficient (the test is scale-free) so that no row under/overflows.
    """
    a = np.asarray(coeffs, dtype=float)
    if a.ndim != 1 or a.size == 0 or not np.all(np.isfinite(a)):
        raise ValueError(
            f"coeffs must be a non-empty 1-D sequence of finite numbers, got {coeffs!r}")
    if a[0] == 0:
        raise ValueError(f"coeffs must have a nonzero leading coefficient, got {coeffs!r}")
    while a.size > 1:
        if abs(a[-1]) >= abs(a[0]):
            return False
        a = (a[0] * a - a[-1] * a[::-1])[:-1]  # the constant term cancels exactly: divide by z
        a = a / np.max(np.abs(a))
    return True


def zoh_mass_matrices(m, b, T) -> tuple[np.ndarray, np.ndarray]:
    """The exact zero-order-hold discretization of ``m x'' + b x' = u``, state s = (x, v) (m, m/s).

    Parameters
    ----------
    m : float
        Mass, kg (> 0).
    b : float
        Physical damping, N s/m (>= 0; 0 is the double integrator).
    T : float
        Sampling period, s (> 0).

    Returns
    -------
    Phi : (2, 2) ndarray
        s_{n+1} = Phi s_n + Gamma u_n: ``[[1, T g], [0, e^{-y}]]`` with y = b T / m,
        g = (1 - e^{-y}) / y.
    Gamma : (2,) ndarray
        ``[T^2 f / (2 m), T g / m]`` (m/N, m/(N s)), f = 2 (y - 1 + e^{-y}) / y^2, the integral of
        e^{A s} [0, 1/m] over the period. f, g -> 1 as b -> 0 (the double integrator [[1, T], [0,
        1]], [T^2/(2m), T/m]); g comes from expm1 (no cancellation), f from its series below
        y = 1e-3, where y + expm1(-y) would lose ~eps/y of its digits (the series' first dropped
        term, y^5/2520, is < 1e-18).
    """
    m, b, T = _bounded("m", m, True), _bounded("b", b, False), _bounded("T", T, True)
    y = b * T / m
    g = -math.expm1(-y) / y if y > 0 else 1.0
    if y >= 1e-3:
        f = 2.0 * (y + math.expm1(-y)) / y**2
    else:
        f = 1 - y / 3 + y**2 / 12 - y**3 / 60 + y**4 / 360
    Phi = np.array([[1.0, T * g], [0.0, math.exp(-y)]])
    Gamma = np.array([T**2 * f / (2 * m), T * g / m])
    return Phi, Gamma


def characteristic_polynomial(m, b, K, B, T, k) -> np.ndarray:
    """The closed loop's characteristic polynomial in z, highest power first (degree k + 3).

    Parameters are those of the loop (module docstring): m (kg), b (N s/m), K (N/m), B (N s/m), T
    (s), k (whole steps, 0..3).

    Notes
    -----
    The plant from u to x, with (Phi, Gamma) = ``zoh_mass_matrices`` and p = Phi[1, 1]:
    zI - Phi = [[z - 1, -Phi01], [0, z - p]] is triangular, so

        P(z) = [1, 0] (zI - Phi)^{-1} Gamma = (Gamma0 z + Phi01 Gamma1 - p
        Gamma0) / ((z - 1)(z - p)).

    The controller, u = -C x, from the delay and the backward difference: C(z) = z^{-k}
    (K + (B / T)(1 - z^{-1})) = (K z + (B / T)(z - 1)) / z^{k+1}. From X = -P C X, the loop's poles
    are the zeros of 1 + P C; times den_P z^{k+1}:

        den_P(z) z^{k+1} + num_P(z) (K z + (B / T)(z - 1)).

    The degree is k + 3, the size of ``impedance_1dof_map``'s state, whose Jacobian's eigenvalues
    are these roots (with B = 0 one is z = 0: the buffer's oldest entry, which nothing then reads).
    """
    m, b, K, B, T, k = _loop(m, b, K, B, T, k)
    Phi, Gamma = zoh_mass_matrices(m, b, T)
    p = Phi[1, 1]
    num_P = np.array([Gamma[0], Phi[0, 1] * Gamma[1] - p * Gamma[0]])
    den_P = np.array([1.0, -(1.0 + p), p])
    wall = np.array([K + B / T, -B / T])  # K z + (B / T)(z - 1)
    return np.polyadd(np.polymul(den_P, np.eye(1, k + 2).ravel()), np.polymul(num_P, wall))


def impedance_1dof_map(m, b, K, B, T, k, substeps: int = 20) -> ca.Function:
    """The loop's one-step map ``step(z) -> z_next`` (casadi.Function, SX), built as the device loop
    is.

    Parameters are those of the loop (module docstring), and ``substeps``: the RK4 steps per period.

    Notes
    -----
    The state, k + 3 entries: z = (x_n, v_n, x_{n-1}, ..., x_{n-k-1}) (m, m/s, then the buffer of
    past positions, m). The controller reads x_{n-k} and x_{n-k-1} from it, its force u_n (N) is
    held while RK4 integrates the plant over T, and the buffer shifts: z_next = (x_{n+1}, v_{n+1},
    x_n, ..., x_{n-k}).
    """
    m, b, K, B, T, k = _loop(m, b, K, B, T, k)
    substeps = _whole("substeps", substeps, 1, 10**4)
    z = ca.SX.sym("z", k + 3)
    return ca.Function("step", [z], [_parametric_map(k, substeps)(z, ca.DM([m, b, K, B, T]))],
                       ["z"], ["z_next"])


@functools.lru_cache(maxsize=16)
def _parametric_map(k: int, substeps: int) -> ca.Function:
    """``step_p(z, p) -> z_next`` with p = (m, b, K, B, T) symbolic: the RK4 graph built once per
    (k, substeps), which ``impedance_1dof_map`` evaluates at its numbers (a grid of loops then costs
    no graph building)."""
    z, p = ca.SX.sym("z", k + 3), ca.SX.sym("p", 5)
    m, b, K, B, T = (p[i] for i in range(5))
    past = [z[0]] + [z[1 + j] for j in range(1, k + 2)]  # past[j] = x_{n-j}
    u = -K * past[k] - B * (past[k] - past[k + 1]) / T

    def ode(s):
        return ca.vertcat(s[1], (u - b * s[1]) / m)

    # RK4's error here is far below the tests' tolerances: with u held the plant is linear, and for
    # b = 0 its solution is a quadratic in t, which RK4 integrates exactly; for b > 0 the
    # per-substep relative error of e^{-a h} (a = b/m, h = T/substeps) is ~(a h)^5/120, e.g. 1e-9
    # with a = 500 /s, T = 1 ms, 20 substeps.
    s, h = z[:2], T / substeps
    for _ in range(substeps):
        k1 = ode(s)
        k2 = ode(s + 0.5 * h * k1)
        k3 = ode(s + 0.5 * h * k2)
        k4 = ode(s + h * k3)
        s = s + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("step_p", [z, p], [ca.vertcat(s, *past[: k + 1])], ["z", "p"], ["z_next"])


def colgate_passive(b, K, B, T) -> bool:
    """The Colgate-Schenkel sufficient condition for the sampled virtual wall to be passive: b > K
    T / 2 + ``|B|``.

    J. E. Colgate and G. Schenkel, "Passivity of a class of sampled-data systems: application to
    haptic interfaces", J. Robotic Systems 14(1), 1997. b: physical damping (N s/m, >= 0); K: the
    wall's stiffness (N/m, >= 0); B: its virtual damping (N s/m, any sign); T: the sampling period
    (s, > 0). It holds for the undelayed wall (k = 0) with the backward-difference velocity and the
    ZOH, whatever the device's mass; sufficient, not necessary: a loop may be stable (even
    passive in other terms) with the bound failing.
    """
    b, K, B, T = _bounded("b", b, False), _bounded("K", K, False), finite_number("B",
            B), _bounded("T", T, True)
    return b > K * T / 2 + abs(B)


def force_lag_rms(B_d, K_e, f_c, amplitude, omega, mass_ratio) -> float:
    """The RMS force error (N) of the force-controlled axis following F_d = F_0 + A sin(omega t) on
    a wall of stiffness K_e, once the landing has settled and without noise: ``|B_d / K_e + (r - 1)
    tau_f|`` omega A / sqrt(2), tau_f = 1 / (2 pi f_c) the tick's force filter's time constant and r
    the ``mass_ratio``.

    Why: on that axis the law commands M_d y'' = F_d - F_f - B_d y' and feeds the filtered force F_f
    forward through J^T, while the wall pushes with F_e; the arm's task acceleration then carries (J
    M^-1 J^T)_yy (F_f - F_e) on top, so M_d y'' = F_d - F_f - B_d y' + r (F_f - F_e) with r = M_d (J
    M^-1 J^T)_yy, the target's mass over the arm's apparent mass along the axis. Slow against the
    contact mode the inertia drops out; in the law's signs the wall's force is F_e,y = K_e
    (y - y_wall) (``sim.environment``), so y' = F_e' / K_e, and the filter's F_f lags F_e by tau_f
    (F_f = F_e - tau_f F_e'), so F_d - F_e = (B_d / K_e + (r - 1) tau_f) F_e': the damping's lag
    B_d / K_e and the filter's (r - 1) tau_f, small against the reference's period, add up to a
    delay of the sinusoid. With r = 1 the feed-forward cancels the filter's lag; below 1 it offsets
    the damping's. An approximation: the device tick measured 1.00 to 1.19 times it at ten masses,
    dampings, filters and walls, r averaged along the run
    (``tests/test_stability_closed_forms.py``).

    Parameters
    ----------
    B_d
        the target damping on the force-controlled axis (N s/m, >= 0).
    K_e
        the wall's stiffness (N/m, > 0).
    f_c
        the force filter's cutoff (Hz, > 0).
    amplitude
        A, the force reference's sinusoidal amplitude (N, >= 0).
    omega
        its angular frequency (rad/s, >= 0).
    mass_ratio
        r = M_d (J M^-1 J^T)_yy along the path (>= 0; the paper's arm at M_d,y = 2.13 kg: 1.72 along
        the HIC path).
    """
    B_d, K_e, f_c = _bounded("B_d", B_d, False), _bounded("K_e", K_e, True), _bounded("f_c", f_c,
            True)
    A, w = _bounded("amplitude", amplitude, False), _bounded("omega", omega, False)
    r = _bounded("mass_ratio", mass_ratio, False)
    return abs(B_d / K_e + (r - 1.0) / (2.0 * math.pi * f_c)) * w * A / math.sqrt(2.0)


def max_force_damping(rms, K_e, f_c, amplitude, omega, mass_ratio) -> float:
    """The largest target damping B_d (N s/m) on the force-controlled axis whose lag
    ``force_lag_rms`` stays within ``rms`` (N) on a wall of stiffness K_e: K_e (rms sqrt(2) / (omega
    A) - (r - 1) tau_f), negative where the filter's lag alone exceeds it (no damping does). With
    r < 1 the dampings that meet it are an interval, from K_e (-rms sqrt(2) / (omega A) - (r - 1)
    tau_f) (or 0) to this upper end, which is what is returned.

    Parameters
    ----------
    rms
        the force metric asked for (N, > 0).
    K_e, f_c, amplitude, omega, mass_ratio
        as for ``force_lag_rms`` (N/m, Hz, N, rad/s, 1; amplitude and omega > 0 here).
    """
    rms, K_e, f_c = _bounded("rms", rms, True), _bounded("K_e", K_e, True), _bounded("f_c", f_c,
            True)
    A, w = _bounded("amplitude", amplitude, True), _bounded("omega", omega, True)
    r = _bounded("mass_ratio", mass_ratio, False)
    return K_e * (rms * math.sqrt(2.0) / (w * A) - (r - 1.0) / (2.0 * math.pi * f_c))
