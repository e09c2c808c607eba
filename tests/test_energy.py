"""With tau = 0 and no wall the arm is conservative: RK4 at h = 1 ms must keep its energy."""

import numpy as np
import pytest

from conftest import ARMS
from hic_sym import ArmModel
from hic_sym.sim.closed_loop import build_free_step
from hic_sym.studies import paper


def _drift(params, h, T=4.0, seed=7):
    model = ArmModel(params)
    N = round(T / h)
    run = build_free_step(params).mapaccum("run", N)
    rng = np.random.default_rng(seed)
    s0 = np.concatenate([rng.uniform(-1, 1, params.n), rng.uniform(-1, 1, params.n)])
    s = np.array(run(s0, h))
    n = params.n
    E0 = float(model.energy(s0[:n], s0[n:]))
    E = np.array([float(model.energy(s[:n, k], s[n:, k])) for k in range(0, N, max(1, N // 400))])
    return np.abs(E - E0).max() / abs(E0), np.abs(s[:, -1] - s0).max()


@pytest.mark.parametrize("name, bound", [("paper", 1e-13), ("rand2", 1e-13), ("rand5", 1e-9)])
def test_energy_drift_free_arm(name, bound):
    drift, moved = _drift(ARMS[name], 1e-3)
    print(f"{name}: relative energy drift over 4 s = {drift:.2e}")
    # RK4's local error is O(h^5); over 4000 steps at h = 1 ms the paper's arm and the 2-link arm in
    # the horizontal plane drift by ~1e-14 (2.4e-14 and 7.7e-15 measured), the faster-moving 5-link
    # arm by ~2e-10. The bounds are the README's "below 1e-13" for the paper's arm (and
    # docs/audit.md's), with the 5-link arm's own; a non-conservative bias (see below) gives 5e-2.
    assert drift < bound
    assert moved > 0.1  # the run actually moved: a frozen state would pass trivially


@pytest.mark.parametrize("name", ["paper_gravity", "rand2_g", "rand4_g"])
def test_energy_drift_under_gravity_is_integration_error_only(name):
    """Falling under gravity the arms whip (the 4-link one's end link reaches ~200 rad/s), so at 1
    ms RK4 drifts by 1e-8..3e-5. The model is still conservative: the drift falls at RK4's order as
    h is halved."""
    params = ARMS[name]
    d1, _ = _drift(params, 1e-3)
    d2, _ = _drift(params, 5e-4)
    print(f"{name}: drift {d1:.2e} at 1 ms, {d2:.2e} at 0.5 ms, ratio {d1 / d2:.1f}")
    # RK4's global error gives a ratio near 2^4 = 16 (15.8..34 seen); a model error would not shrink
    # (ratio ~1). Asking for more than 2^3 accepts the 4th order with room for pre-asymptotic noise.
    assert d1 / d2 > 8


def test_energy_drift_detects_a_wrong_coriolis_term():
    """The check above can fail: a plant with the paper's printed C (not skew) drifts."""
    params = ARMS["paper"]
    model = ArmModel(params)
    step = paper.printed_free_step()
    rng = np.random.default_rng(1)
    qv, dqv = rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 3)
    traj = np.array(step.mapaccum("run", 4000)(np.concatenate([qv, dqv]), 1e-3))
    E0 = float(model.energy(qv, dqv))
    drift = max(abs(float(model.energy(traj[:3, k], traj[3:, k])) - E0)
                for k in range(0, 4000, 50)) / E0
    print(f"printed C as the plant: relative energy drift over 4 s = {drift:.2e}")
    assert drift > 1e-3
