"""The paper's case studies (section VI) as named scenarios.

- ``ic``: impedance control, S = diag(1, 1), free space, the reference of section VI-B.
- ``hic``: hybrid impedance control, position in X and force in Y, S = diag(1, 0) (ones mark the
  position-controlled directions, by the paper's own rule), the hand pressing down in -Y on a wall
  whose surface is at the paper's printed initial hand height y_wall = 0.1299 m (the exact height is
  0.129904 m, so contact begins a moment after t = 0), K_e = 1e4 N/m; the reference of section VI-C.

Each runs with JLA on or off; "off" means no additional task (W_c = 0), plain weighted DLS.
Defaults: h = 1 ms, T = 4 s, q0 = (pi/3, -pi/3, -pi/3), dq0 = 0.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

from hic_sym.sim.env_range import EnvironmentRange
from hic_sym.sim.environment import FREE_SPACE, WallParams
from hic_sym.sim.references import Reference

__all__ = ["Scenario", "scenario", "check_jla", "PAPER_SCENARIOS", "SCENARIO_NAMES", "Q0"]

Q0 = (math.pi / 3, -math.pi / 3, -math.pi / 3)
SCENARIO_NAMES = ("ic", "hic")


@dataclass(frozen=True)
class Scenario:
    """A closed-loop case.

    Attributes
    ----------
    name
        "ic" or "hic".
    S
        selection diagonal (1 = position, 0 = force).
    wall
        the environment (free space has K_e = 0).
    ref
        the desired position and force.
    jla
        whether the additional (JLA) task is on.
    q0
        initial joint angles (rad).
    dq0
        initial joint rates (rad/s).
    h
        step (s).
    T
        horizon (s), a whole number of steps.
    env
        the environments the scenario's controller must hold in (``sim.env_range``): the range
        the tuner tunes for and the stability certificate checks; the default for the paper's
        scenarios is ``EnvironmentRange()`` (walls 1e3..1e5 N/m, delays 0..3 ms, +-30 % masses,
        force noise sigma up to 1 N).
    """

    name: str
    S: tuple[float, float]
    wall: WallParams
    ref: Reference
    jla: bool = True
    q0: tuple[float, ...] = Q0
    dq0: tuple[float, ...] = (0.0, 0.0, 0.0)
    h: float = 1e-3
    T: float = 4.0
    env: EnvironmentRange = EnvironmentRange()

    @property
    def redundant(self) -> bool:
        """Whether the arm it starts (``q0``: one angle a joint) has joints beyond the 2-D task's,
        the null space the additional (JLA) task acts in: on an arm of two joints, jla changes
        nothing."""
        return len(self.q0) > 2

    @property
    def label(self) -> str:
        """The run's name: ``<name>_jla`` or ``<name>_nojla``; the name alone for an arm of two
        joints (not ``redundant``: no additional task to turn on or off)."""
        if not self.redundant:
            return self.name
        return f"{self.name}_{'jla' if self.jla else 'nojla'}"


@functools.cache
def check_jla(jla) -> bool:
    """``jla`` as a bool: True, False, 1 or 0 (the one table's {0, 1}); anything else, a string such
    as "false" included, is a ValueError naming it (``bool("false")`` would be True)."""
    if isinstance(jla, bool):
        return jla
    if isinstance(jla, (int, float)) and not isinstance(jla, bool) and jla in (0, 1):
        return bool(jla)
    raise ValueError(f"jla must be True or False (or 1 or 0), got {jla!r}")


def scenario(name: str, jla: bool = True) -> Scenario:
    """One of the paper's scenarios by ``name`` ("ic" or "hic"), with the additional (JLA) task on
    or off (``jla``: True, False, 1 or 0); frozen, so one instance serves every call."""
    if name == "ic":
        return Scenario("ic", (1.0, 1.0), FREE_SPACE, Reference.paper_ic(), jla=check_jla(jla))
    if name == "hic":
        wall = WallParams(y_wall=0.1299, K_e=1.0e4, B_e=0.0)
        return Scenario("hic", (1.0, 0.0), wall, Reference.paper_hic(wall.y_wall),
                        jla=check_jla(jla))
    raise ValueError(f"scenario must be one of {SCENARIO_NAMES}, got {name!r}")


#: The paper's four runs: IC and HIC, each with JLA on and off (section VI).
PAPER_SCENARIOS = tuple(scenario(name, jla) for name in SCENARIO_NAMES for jla in (True, False))
