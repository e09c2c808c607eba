import math

import pytest

from hic_sym import ArmParams, ControllerGains, WallParams

PAPER = ArmParams.paper().as_dict()


def test_paper_arm_values():
    p = ArmParams.paper()
    assert p.lengths == (0.25, 0.25, 0.1)
    assert p.masses == (3.0, 2.0, 1.0)
    assert p.com == (0.125, 0.125, 0.05)
    assert p.inertias == (0.0625, 0.0417, 0.0033)
    deg = math.pi / 180
    assert p.q_min == pytest.approx((-80 * deg, -120 * deg, -80 * deg), abs=1e-15)
    assert p.q_max == pytest.approx((80 * deg, 0.0, 30 * deg), abs=1e-15)
    assert p.gravity == 0.0 and p.n == 3


@pytest.mark.parametrize(
    "field, value",
    [
        ("lengths", (0.25, 0.0, 0.1)),
        ("lengths", (0.25, -0.1, 0.1)),
        ("masses", (3.0, 0.0, 1.0)),
        ("masses", (3.0, -2.0, 1.0)),
        ("inertias", (0.0625, -0.01, 0.0033)),
        ("q_min", (-1.0, 0.0, -1.0)),  # q_min[1] == q_max[1]
        ("q_max", (1.0, -3.0, 1.0)),  # q_max[1] < q_min[1]
        ("masses", (3.0, 2.0)),  # mismatched length
        ("com", (0.1, 0.1, 0.1, 0.1)),
        ("lengths", (float("nan"), 0.25, 0.1)),
        ("gravity", float("inf")),
    ],
)
def test_invalid_arm_names_field(field, value):
    with pytest.raises(ValueError, match=field):
        ArmParams(**{**PAPER, field: value})


def test_single_link_rejected():
    with pytest.raises(ValueError, match="lengths"):
        ArmParams(lengths=(1.0,), masses=(1.0,), com=(0.5,), inertias=(0.1,), q_min=(-1,),
                  q_max=(1,))


def test_frozen():
    with pytest.raises(AttributeError):
        ArmParams.paper().gravity = 9.81


@pytest.mark.parametrize(
    "field, value", [("S", (1.0, 0.5)), ("M_d", (5.0, 0.0)), ("B_d", (-1.0, 200.0)),
                     ("W_v", (20.0, float("nan"), 20.0)), ("W_c", -1.0), ("K_z", 0.0)],
)
def test_invalid_gains_name_field(field, value):
    with pytest.raises(ValueError, match=field):
        ControllerGains(**{field: value})


@pytest.mark.parametrize("field, value", [("K_e", -1.0), ("B_e", -0.1), ("y_wall", float("nan"))])
def test_invalid_wall_names_field(field, value):
    with pytest.raises(ValueError, match=field):
        WallParams(**{field: value})
