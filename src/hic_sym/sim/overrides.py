"""A run's overrides, grouped: the run's own (the start, the step, the horizon, the checks, the
logs, the reference), the arms, the gains, the wall, the energy tank, the device tick and the force
sensor. Each group may be given as one object (a bundle) or by its flat keywords, which build it:

- ``gains=``: a ``ControllerGains`` (every gain from it but the selectors S and jla, which stay the
  scenario's unless given by name: a bundle of gains does not change what the run is), or the gains
  by name (``W_v=...``);
- ``wall=``: a ``WallParams``, or its fields (``K_e=...``) on top of the scenario's wall;
- ``tank=``: a ``TankParams``, or its fields (``E_t0=...``; ``tank=`` a number is the on/off flag);
- ``tick=``: the device tick's parameters as a mapping (``{"f_c": 50}``), or by name (``f_c=50``);
- ``sensor=``: the force sensor's ``{"F_delay": ..., "F_noise": ...}``, or by name.

A flat keyword given beside its bundle is applied on top of it. ``group`` reads every override once
and names the first unknown one; ``prepare`` (``sim.runs``) then reads each group once, in order.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass

from hic_sym.control.gain_spec import GAIN_NAMES
from hic_sym.control.gains import ControllerGains
from hic_sym.control.tank import TANK_NAMES, TankParams
from hic_sym.control.tick import TICK_PARAMS
from hic_sym.sim.environment import WallParams

__all__ = ["SELECTORS", "RUN_KEYS", "ARM_KEYS", "WALL_FIELDS", "SENSOR_KEYS", "OVERRIDES",
           "Overrides", "group"]

SELECTORS = ("S", "jla")
"""The gains that say what the run is (which axes are force-controlled, the additional task on or
off): the scenario's unless given by name, also beside a ``gains=`` bundle."""
RUN_KEYS = ("q0", "dq0", "h", "T", "ref", "E_max", "p_max", "sampling", "logs")
"""The run's own overrides."""
ARM_KEYS = ("ctrl", "plant")
"""The controller's model and the plant (``ArmParams``)."""
WALL_FIELDS = tuple(f.name for f in dataclasses.fields(WallParams))
"""The wall's fields (``WallParams``'s)."""
SENSOR_KEYS = ("F_delay", "F_noise")
"""The force sensor's delay (steps) and noise ((T/h, 2), N)."""
OVERRIDES = (*RUN_KEYS, *ARM_KEYS, "gains", "wall", "tick", "sensor", *GAIN_NAMES, *WALL_FIELDS,
             *TANK_NAMES,
             *TICK_PARAMS, *SENSOR_KEYS)
"""Every override a run takes, flat keywords and bundles ("tank" is both: the flag, or a
TankParams)."""


@dataclass(frozen=True)
class Overrides:
    """A run's overrides by group: ``run`` and ``arm`` (by name), ``gains`` (the gains given, by
    name), ``wall`` (the given ``WallParams`` or None: the scenario's) with ``wall_fields`` on top,
    ``tank``, ``tick`` and ``sensor`` (by name)."""

    run: dict
    arm: dict
    gains: dict
    wall: WallParams | None
    wall_fields: dict
    tank: dict
    tick: dict
    sensor: dict


def _mapping(name: str, value, allowed) -> dict:
    """A bundle given as a mapping, its keys among ``allowed`` (a ValueError names the first that is
    not)."""
    if not isinstance(value, Mapping):
        raise ValueError(
            f"{name} must be a mapping of {', '.join(allowed)}, got {type(value).__name__}")
    for key in value:
        if key not in allowed:
            raise ValueError(f"{name}: unknown key {key!r}; expected one of {tuple(allowed)}")
    return dict(value)


def _flat(overrides: dict, names) -> dict:
    return {k: overrides[k] for k in names if k in overrides}


def group(overrides: dict) -> Overrides:
    """``overrides`` (``simulate``'s keywords) by group, each bundle opened and its flat keywords
    put on top; a ValueError names an unknown override or a bundle of the wrong kind."""
    for key in overrides:
        if key not in OVERRIDES:
            raise ValueError(f"unknown override {key!r}; expected one of {OVERRIDES}")
    gains = {}
    if "gains" in overrides:
        g = overrides["gains"]
        if not isinstance(g, ControllerGains):
            raise ValueError(f"gains must be a ControllerGains, got {type(g).__name__}")
        gains = {f.name: getattr(g, f.name) for f in dataclasses.fields(g)
                 if f.name not in SELECTORS}
    wall = overrides.get("wall")
    if wall is not None and not isinstance(wall, WallParams):
        raise ValueError(f"wall must be a WallParams, got {type(wall).__name__}")
    tank = {}
    flag = overrides.get("tank")
    if isinstance(flag, TankParams):
        tank = dict(flag.__dict__)
    elif "tank" in overrides:
        tank = {"tank": flag}
    tank.update(_flat(overrides, (k for k in TANK_NAMES if k != "tank")))
    tick = _mapping("tick", overrides["tick"], TICK_PARAMS) if "tick" in overrides else {}
    sensor = _mapping("sensor", overrides["sensor"], SENSOR_KEYS) if "sensor" in overrides else {}
    return Overrides(run=_flat(overrides, RUN_KEYS), arm=_flat(overrides, ARM_KEYS),
                     gains={**gains, **_flat(overrides, GAIN_NAMES)}, wall=wall,
                     wall_fields=_flat(overrides, WALL_FIELDS), tank=tank,
                     tick={**tick, **_flat(overrides, TICK_PARAMS)},
                     sensor={**sensor, **_flat(overrides, SENSOR_KEYS)})
