"""Shared fixtures: the paper's arm and seeded random 2-, 4- and 5-link arms, with and without
gravity."""

import math

import numpy as np
import pytest

from hic_sym import ArmModel, ArmParams


def random_arm(n: int, gravity: float, seed: int) -> ArmParams:
    rng = np.random.default_rng(seed)
    lengths = rng.uniform(0.1, 0.5, n)
    masses = rng.uniform(0.5, 3.0, n)
    return ArmParams(
        lengths=lengths,
        masses=masses,
        com=lengths * rng.uniform(0.2, 0.8, n),
        inertias=masses * lengths**2 * rng.uniform(0.02, 0.2, n),
        q_min=(-math.pi,) * n,
        q_max=(math.pi,) * n,
        gravity=gravity,
    )


ARMS = {
    "paper": ArmParams.paper(),
    "paper_gravity": ArmParams(**{**ArmParams.paper().as_dict(), "gravity": 9.81}),
    "rand2": random_arm(2, 0.0, 2),
    "rand2_g": random_arm(2, 9.81, 20),
    "rand4": random_arm(4, 0.0, 4),
    "rand4_g": random_arm(4, 9.81, 40),
    "rand5": random_arm(5, 0.0, 5),
    "rand5_g": random_arm(5, 9.81, 50),
}

_MODELS: dict = {}


@pytest.fixture(params=sorted(ARMS), ids=sorted(ARMS))
def arm(request) -> tuple[ArmParams, ArmModel]:
    name = request.param
    if name not in _MODELS:
        _MODELS[name] = ArmModel(ARMS[name])
    return ARMS[name], _MODELS[name]


def random_states(params: ArmParams, count: int, seed: int):
    """Seeded joint angles inside the limits and rates in [-2, 2] rad/s."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(params.q_min, params.q_max, (count, params.n))
    dq = rng.uniform(-2.0, 2.0, (count, params.n))
    return q, dq
