"""A run's overrides, grouped: the run's own (the start, the step, the horizon, the checks, the
logs, the reference), the arms, the gains, the wall, the energy tank, the device tick and the force
sensor. Each group may be given as one object (a bundle) or by its flat keywords, which build it:

- ``gains=``: a ``ControllerGains``, or the gains by name (``W_v=...``). Its selectors S and jla
  (``SELECTORS``: which axes are force-controlled, the additional task on or off) must be the
  run's, the scenario's unless S= or jla= are given by name beside it: a bundle whose S or jla
  differs is refused with a ValueError naming the field and both values (it is not dropped, nor
  does it silently turn the scenario into another: ``ControllerGains.paper()`` has S = (1, 1), the
  IC scenario's);
- ``wall=``: a ``WallParams``, or its fields (``K_e=...``) on top of the scenario's wall;
- ``tank=``: a ``TankParams``, or its fields (``E_t0=...``; ``tank=`` a number is the on/off flag);
- ``tick=``: a ``TickParams`` (or a mapping of its fields, ``{"f_c": 50}``), or its fields by name
  (``f_c=50``);
- ``sensor=``: a ``SensorParams`` (or a mapping of its fields), or ``F_delay=``, ``F_noise=``.

A ``TickParams`` or ``SensorParams`` field left None is not given (the run's: dt = h, the tick's
defaults ``control.tick.TICK_DEFAULTS``, no delay, no noise); an unknown field is refused naming it.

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
           "TickParams", "SensorParams", "Overrides", "group"]

SELECTORS = ("S", "jla")
"""The gains that say what the run is (which axes are force-controlled, the additional task on or
off): the scenario's unless given by name; a ``gains=`` bundle's must be the run's."""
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


def _tick_params_class() -> type:
    """The frozen dataclass of the device tick's parameters: a field per ``TICK_PARAMS`` entry, None
    (not given) by default."""
    cls = dataclasses.make_dataclass(
        "TickParams", [(k, "float | None", dataclasses.field(default=None)) for k in TICK_PARAMS],
        frozen=True)
    cls.__module__ = __name__
    cls.__doc__ = (
        "The device tick's parameters for a run (``tick=``), each None (not given: dt = h, the "
        "others ``control.tick.TICK_DEFAULTS``) or a number, checked when the run is prepared "
        "(``control.tick.check_tick_params``).\n\nAttributes\n----------\n"
        + "".join(f"{k}\n    the tick's ``{k}`` (see ``hic_sym.control.tick``).\n"
                  for k in TICK_PARAMS))
    return cls


TickParams = _tick_params_class()


@dataclass(frozen=True, eq=False)
class SensorParams:
    """The force sensor of a run (``sensor=``); a field left None is not given.

    Attributes
    ----------
    F_delay
        the sensor's delay (steps of h, 0 to 3; None: 0).
    F_noise
        the noise added to each reading, (T/h, 2) (N; None: none).
    """

    F_delay: float | None = None
    F_noise: object = None


def _bundle(name: str, value, cls) -> dict:
    """A ``tick=`` or ``sensor=`` bundle's given fields: a ``cls`` (its fields not None) or a
    mapping of them (a ValueError names an unknown key, or a bundle of another kind)."""
    fields = tuple(f.name for f in dataclasses.fields(cls))
    if isinstance(value, cls):
        return {k: getattr(value, k) for k in fields if getattr(value, k) is not None}
    if not isinstance(value, Mapping):
        raise ValueError(f"{name} must be a {cls.__name__} or a mapping of {', '.join(fields)}, "
                         f"got {type(value).__name__}")
    for key in value:
        if key not in fields:
            raise ValueError(f"{name}: unknown key {key!r}; expected one of {fields}")
    return dict(value)


@dataclass(frozen=True)
class Overrides:
    """A run's overrides by group: ``run`` and ``arm`` (by name), ``gains`` (the gains given, by
    name), ``selectors`` (a ``gains=`` bundle's S and jla not given by name: ``prepare`` refuses
    them unless they are the run's), ``wall`` (the given ``WallParams`` or None: the scenario's)
    with ``wall_fields`` on top, ``tank``, ``tick`` and ``sensor`` (by name)."""

    run: dict
    arm: dict
    gains: dict
    selectors: dict
    wall: WallParams | None
    wall_fields: dict
    tank: dict
    tick: dict
    sensor: dict


def _flat(overrides: dict, names) -> dict:
    return {k: overrides[k] for k in names if k in overrides}


def group(overrides: dict) -> Overrides:
    """``overrides`` (``simulate``'s keywords) by group, each bundle opened and its flat keywords
    put on top; a ValueError names an unknown override or a bundle of the wrong kind."""
    for key in overrides:
        if key not in OVERRIDES:
            raise ValueError(f"unknown override {key!r}; expected one of {OVERRIDES}")
    gains, selectors = {}, {}
    if "gains" in overrides:
        g = overrides["gains"]
        if not isinstance(g, ControllerGains):
            raise ValueError(f"gains must be a ControllerGains, got {type(g).__name__}")
        gains = {f.name: getattr(g, f.name) for f in dataclasses.fields(g)
                 if f.name not in SELECTORS}
        selectors = {k: getattr(g, k) for k in SELECTORS if k not in overrides}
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
    tick = _bundle("tick", overrides["tick"], TickParams) if "tick" in overrides else {}
    sensor = _bundle("sensor", overrides["sensor"], SensorParams) if "sensor" in overrides else {}
    return Overrides(run=_flat(overrides, RUN_KEYS), arm=_flat(overrides, ARM_KEYS),
                     gains={**gains, **_flat(overrides, GAIN_NAMES)}, selectors=selectors,
                     wall=wall, wall_fields=_flat(overrides, WALL_FIELDS), tank=tank,
                     tick={**tick, **_flat(overrides, TICK_PARAMS)},
                     sensor={**sensor, **_flat(overrides, SENSOR_KEYS)})
