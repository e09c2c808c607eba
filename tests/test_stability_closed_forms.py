"""The generic linearization tool ``radius_of`` against the closed forms of a 1-DOF sampled
impedance loop (``hic_sym.studies.closed_forms``): the Jury test against numpy's roots, the
hand-derived characteristic polynomial against the AD Jacobian of the RK4 map, stability
classifications over a grid, the ZOH spring's exact anchor, and the Colgate-Schenkel bound as a
sufficient, conservative condition."""

import itertools
import math

import numpy as np
import pytest

from hic_sym.studies.closed_forms import (
    characteristic_polynomial,
    colgate_passive,
    impedance_1dof_map,
    jury_stable,
    zoh_mass_matrices,
)
from hic_sym.studies.linearize import radius_of

T = 1e-3  # s, the device's period


def rho_of(m, b, K, B, k, T=T):
    return radius_of(impedance_1dof_map(m, b, K, B, T, k), np.zeros(k + 3))


def set_distance(a, b) -> float:
    """The largest distance between two multisets of complex numbers under their best matching
    (n <= 6)."""
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape
    return min(float(np.max(np.abs(a - b[list(p)]))) for p in itertools.permutations(range(len(b))))


def random_polynomials(rng, n):
    """n real polynomials of degree 1..6, half with normal coefficients, half from roots of random
    moduli around 1 (the coefficients alone give mostly unstable ones), leading coefficients of
    either sign."""
    out = []
    for i in range(n):
        deg = int(rng.integers(1, 7))
        if i % 2:
            out.append(rng.normal(size=deg + 1))
            continue
        roots = []
        while len(roots) < deg:
            r, phi = rng.uniform(0, 1.25), rng.uniform(0, np.pi)
            roots += ([r * np.exp(1j * phi), r * np.exp(-1j * phi)]
                      if deg - len(roots) >= 2 and rng.random() < 0.6
                      else [r * rng.choice([-1.0, 1.0])])
        out.append(rng.normal() * np.real(np.poly(roots)))
    return out


def test_jury_agrees_with_numpy_roots():
    rng = np.random.default_rng(20240611)
    agree = {True: 0, False: 0}
    skipped = 0
    for c in random_polynomials(rng, 3000):
        r = float(np.max(np.abs(np.roots(c))))
        # np.roots (companion eigenvalues) and the Jury recursion round differently; within 1e-6 of
        # the circle (their error for these well-scaled degree <= 6 polynomials, with margin) they
        # may legitimately differ
        if abs(r - 1) < 1e-6:
            skipped += 1
            continue
        assert jury_stable(c) == (r < 1), (c, r)
        agree[r < 1] += 1
    assert skipped < 10  # measured 0: the roots' moduli are continuous draws
    # both answers exercised (measured 1171 stable, 1829 unstable)
    assert min(agree.values()) > 600, agree
    # the test can fail: a shifted polynomial is seen
    assert jury_stable([1, -0.5]) and not jury_stable([1, -1.5]) and not jury_stable([1, 0, 1])
    # a constant has no roots; a double root at 1
    assert jury_stable([3.0]) and not jury_stable([1, -2, 1])


def test_zoh_matrices_are_the_exponential():
    """Against exp([[A, B], [0, 0]] T) by its Taylor series (||.|| T <= 0.5, 40 terms:
    error < 1e-30)."""
    # y = b T / m: 0, 0.5, 5e-13 (the series), 3e-3 (just off it), 0.05 (where a series would be off
    # by 1e-10)
    for m, b in [(1.0, 0.0), (0.1, 50.0), (2.0, 1e-9), (3.0, 3e-3 * 3.0 / T), (1.0, 50.0)]:
        M = np.array([[0, 1, 0], [0, -b / m, 1 / m], [0, 0, 0]]) * T
        E, term = np.eye(3), np.eye(3)
        for n in range(1, 40):
            term = term @ M / n
            E = E + term
        Phi, Gamma = zoh_mass_matrices(m, b, T)
        # 1e-13 relative: rounding of the series' sum and of expm1; a wrong formula is off by O(b
        # T / m)
        assert np.allclose(Phi, E[:2, :2], rtol=1e-13, atol=0), (m, b)
        assert np.allclose(Gamma, E[:2, 2], rtol=1e-13, atol=0), (m, b)
    # the series and the direct formula meet at y = 1e-3 (relative 1e-12: the direct one's ~eps/y
    # cancellation)
    below, above = (zoh_mass_matrices(1.0, (1e-3 + s) / T, T)[1][0] for s in (-1e-12, 1e-12))
    assert abs(below - above) / above < 1e-12


CASES = [  # (m, b, K, B, k): stable and unstable, negative B, strong damping (RK4 then not exact)
    (1.0, 0.0, 1e4, 5.0, 0), (1.0, 0.5, 2e3, 5.0, 1), (0.3, 2.0, 3e4, -1.0, 2),
    (2.0, 0.0, 1e5, 20.0, 3),
    (0.1, 50.0, 1e5, 10.0, 0), (0.1, 50.0, 2e4, 0.0, 3), (5.0, 1.0, 1e3, 0.0, 1),
    (1.0, 0.0, 0.0, 0.0, 2),
]


@pytest.mark.parametrize("case", CASES, ids=[f"k{c[4]}-K{c[2]:g}-B{c[3]:g}-b{c[1]:g}"
                                             for c in CASES])
def test_polynomial_roots_are_the_map_eigenvalues(case):
    m, b, K, B, k = case
    p = characteristic_polynomial(m, b, K, B, T, k)
    assert len(p) == k + 4 and p[0] == 1.0
    _, eig = rho_of(m, b, K, B, k)
    # 1e-6: the RK4 map differs from the exact ZOH by ~substeps (a h)^5 / 120, <= 2e-8 for a = b/m =
    # 500 /s, h = 50 us; a root pair at most doubles that by its sqrt conditioning near z = 1
    # (measured 3e-9 for those, 1e-14 for the rest)
    assert set_distance(np.roots(p), eig) < 1e-6
    # the check can fail: the wrong sign of the derivative term, or one step less delay (its roots
    # and a zero, to match the degree), moves the roots by > 10x the tolerance (measured >= 1e-4)
    if B:
        assert set_distance(np.roots(characteristic_polynomial(m, b, K, -B, T, k)), eig) > 1e-5
    if k and K:
        wrong = np.append(np.roots(characteristic_polynomial(m, b, K, B, T, k - 1)), 0.0)
        assert set_distance(wrong, eig) > 1e-5


def test_radius_of_agrees_with_jury_over_a_grid():
    counts = {"stable": 0, "unstable": 0, "excluded": 0}
    for b, B, k, K in itertools.product((0.0, 0.5), (0.0, 5.0, 20.0), range(4),
                                        np.logspace(2, 6, 41)):
        rho, _ = rho_of(1.0, b, K, B, k)
        p = characteristic_polynomial(1.0, b, K, B, T, k)
        # rho and the roots' moduli agree to ~1e-13 here (measured; b <= 0.5: RK4's error is ~1e-22
        # per substep); only a point within the root test's 1e-6 of the circle may be classified
        # apart by rounding
        if abs(rho - 1) < 1e-6:
            counts["excluded"] += 1
            continue
        assert abs(rho - max(abs(np.roots(p)))) < 1e-6, (b, B, k, K)
        assert (rho < 1) == jury_stable(p), (b, B, k, K, rho)
        counts["stable" if rho < 1 else "unstable"] += 1
    # measured: 317 stable, 665 unstable, 2 excluded (b = 0.5, B = 0, K = 1e3, k = 0: b = K T / 2
    # exactly, rho = 1 - 2e-8; and k = 2, K = 200, rho = 1 - 6e-7) of 984; with a 1e-3 margin 131
    # would be
    assert counts["excluded"] <= 5, counts
    assert counts["stable"] > 200 and counts["unstable"] > 200, counts


@pytest.mark.parametrize("m, K", [(1.0, 1e2), (1.0, 1e4), (1.0, 1e6), (0.2, 3e5), (10.0, 1.0)])
def test_zoh_spring_on_a_mass_is_unstable_exactly(m, K):
    """k = 0, B = 0, b = 0: the polynomial is z (z^2 + (alpha - 2) z + 1 + alpha), alpha = K T^2 /
    (2 m). The quadratic's roots multiply to 1 + alpha > 1, so one has |z| > 1 for every K > 0; for
    alpha < 8 they are complex conjugates, each of modulus sqrt(1 + alpha): rho is exactly that."""
    alpha = K * T**2 / (2 * m)
    assert alpha < 8
    p = characteristic_polynomial(m, 0.0, K, 0.0, T, 0)
    # 1e-12: rounding only (the closed forms hold exactly; T^2 / 2 and the products are the only
    # operations)
    assert np.allclose(p, [1.0, alpha - 2, 1 + alpha, 0.0], rtol=0, atol=1e-12)
    rho, _ = rho_of(m, 0.0, K, 0.0, 0)
    # 1e-12: for b = 0 RK4 integrates the held-input plant exactly (its solution is quadratic in t)
    assert abs(rho - math.sqrt(1 + alpha)) < 1e-12 and rho > 1
    assert not jury_stable(p)
    # alpha > 8 (real roots): still one root outside
    p_stiff = characteristic_polynomial(m, 0.0, 20 * m / T**2, 0.0, T, 0)
    assert not jury_stable(p_stiff) and max(abs(np.roots(p_stiff))) > 1


def test_colgate_bound_is_sufficient_and_conservative():
    rng = np.random.default_rng(1997)
    passive = stable = missed = 0
    for _ in range(300):
        m, b, K, B = 10 ** rng.uniform(-1, 1), 10 ** rng.uniform(-1, 3), 10 ** rng.uniform(2,
                6), rng.uniform(-50, 50)
        rho, _ = rho_of(m, b, K, B, 0)
        if colgate_passive(b, K, B, T):
            passive += 1
            # strictly: passivity of the wall with the damped mass leaves no growing or undamped
            # mode (K > 0 here; the smallest measured margin 1 - rho is 1.4e-4, far above rounding)
            assert rho < 1, (m, b, K, B, rho)
        stable += rho < 1
        missed += rho < 1 and not colgate_passive(b, K, B, T)
    assert passive > 50, passive  # the sufficiency check is exercised (measured 83 of 300)
    # conservative: many stable loops fail the bound (measured 70 of the 153 stable ones, 46%)
    assert missed >= 1 and 0.1 < missed / stable < 0.9, (missed, stable)


BAD = [
    (zoh_mass_matrices, (0.0, 1.0, T), "m"), (zoh_mass_matrices, (1.0, -1.0, T), "b"),
    (zoh_mass_matrices, (1.0, 1.0, 0.0), "T"), (zoh_mass_matrices, (math.inf, 1.0, T), "m"),
    (characteristic_polynomial, (1.0, 0.0, -1.0, 0.0, T, 0), "K"),
    (characteristic_polynomial, (1.0, 0.0, 1.0, math.nan, T, 0), "B"),
    (characteristic_polynomial, (1.0, 0.0, 1.0, 0.0, T, 4), "k"),
    (characteristic_polynomial, (1.0, 0.0, 1.0, 0.0, T, 1.5), "k"),
    (characteristic_polynomial, (1.0, 0.0, 1.0, 0.0, T, -1), "k"),
    (characteristic_polynomial, (1.0, 0.0, 1.0, 0.0, T, True), "k"),
    (impedance_1dof_map, (-1.0, 0.0, 1.0, 0.0, T, 0), "m"),
    (impedance_1dof_map, (1.0, 0.0, 1.0, 0.0, -T, 0), "T"),
    (colgate_passive, (-0.1, 1.0, 0.0, T), "b"), (colgate_passive, (1.0, 1.0, 0.0, 0.0), "T"),
    (colgate_passive, (1.0, "1", 0.0, T), "K"),
    (jury_stable, ([0.0, 1.0],), "coeffs"), (jury_stable, ([1.0, math.nan],), "coeffs"),
    (jury_stable, ([],), "coeffs"),
]


@pytest.mark.parametrize("fn, args, field", BAD, ids=[f"{f.__name__}-{n}-{i}" for i,
                                                      (f, _, n) in enumerate(BAD)])
def test_bad_inputs_name_the_field(fn, args, field):
    with pytest.raises(ValueError, match=rf"^{field} must"):
        fn(*args)


def test_bad_substeps():
    with pytest.raises(ValueError, match="^substeps must"):
        impedance_1dof_map(1.0, 0.0, 1.0, 0.0, T, 0, substeps=0)



@pytest.mark.parametrize("M_y, B_y, f_c, K_e", [(2.13, 70.0, 100.0, 1e4), (2.13, 40.0, 100.0, 1e4),
                                                (2.13, 120.0, 100.0, 1e4), (2.13, 70.0, 50.0, 1e4),
                                                (2.13, 70.0, 100.0, 3e4), (2.13, 40.0, 100.0, 3e3),
                                                (8.0, 70.0, 50.0, 1e4), (1.0, 56.0, 100.0, 1e4),
                                                (1.0, 60.0, 20.0, 1e4), (2.13, 10.0, 20.0, 1e4)])
def test_force_lag_is_the_nominal_force_metric(M_y, B_y, f_c, K_e):
    # the README's range-tuned gains on the device tick, the force axis' mass and damping, the force
    # filter and the wall varied: the force metric (from 0.5 s, no noise) against the lag's closed
    # form with r averaged along the run. 20 %: the closed form drops the contact mode's inertia,
    # the tick's sample and hold and r's variation along the path (1.4 to 2.3 at M_d,y = 2.13 kg);
    # the tick measured 1.00 to 1.19 times it, the most on the stiffest wall, where the lag is
    # shortest
    from pathlib import Path

    import hic_sym
    from hic_sym.studies.analysis import apparent_mass_ratio, rms_force_error
    from hic_sym.studies.closed_forms import force_lag_rms
    from hic_sym.studies.tuning import load_overrides

    g = load_overrides(Path(__file__).parents[1] / "examples" / "hic_range_tuned_gains.json")
    g["M_d"], g["B_d"] = [g["M_d"][0], M_y], [g["B_d"][0], B_y]
    r = hic_sym.simulate("hic", True, sampling="tick", f_c=f_c, K_e=K_e, **g)
    assert r.diverged is None and not (r.fault.astype(int) & 1).any()
    ratio = apparent_mass_ratio(r, M_y)
    assert rms_force_error(r) == pytest.approx(force_lag_rms(B_y, K_e, f_c, 5.0, math.pi / 2,
            ratio), rel=0.20)


def test_max_force_damping_inverts_the_lag_and_names_bad_input():
    from hic_sym.studies.closed_forms import force_lag_rms, max_force_damping

    B = max_force_damping(0.03, 1e4, 100.0, 5.0, math.pi / 2, 1.8)
    # 0.03 N on the paper's wall at r = 1.8: B_d,y <= 41 N s/m
    assert B == pytest.approx(41.3, abs=0.05)
    assert force_lag_rms(B, 1e4, 100.0, 5.0, math.pi / 2, 1.8) == pytest.approx(0.03, rel=1e-12)
    # a 20 Hz filter's lag alone is 0.035 N
    assert max_force_damping(0.03, 1e4, 20.0, 5.0, math.pi / 2, 1.8) < 0
    assert max_force_damping(0.03, 1e4, 20.0, 5.0, math.pi / 2, 1.0) == pytest.approx(54.0,
            abs=0.05)  # r = 1: none
    with pytest.raises(ValueError, match="K_e"):
        force_lag_rms(70.0, -1e4, 100.0, 5.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="mass_ratio"):
        force_lag_rms(70.0, 1e4, 100.0, 5.0, 1.0, -1.0)
    with pytest.raises(ValueError, match="f_c"):
        max_force_damping(0.03, 1e4, float("nan"), 5.0, 1.0, 1.0)
