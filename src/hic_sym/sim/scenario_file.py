"""Scenario files: a closed-loop case in TOML, read into a ``Scenario`` and checked whole before any
code is generated (``hic-sym simulate --scenario-file``, a sweep spec's ``scenario_file``).

A file (every field optional but ``reference``; q0, S, h, T and jla default to the paper's HIC
case's, F_d to (0, 0) and the wall to none: a contact study gives both)::

    name = "press"             # the run's label (default: the file's stem) q0 = [1.0472, -1.0472,
    -1.0472]   # start pose (rad), one per joint dq0 = [0, 0, 0]            # start rates (rad/s)
    S = [1, 0]                 # selection: 1 = position-controlled axis, 0 = force-controlled
    F_d = [0, -30]             # desired force the hand exerts (N), constant h = 1e-3 # step (s)
    T = 4.0                    # horizon (s) jla = true                 # the additional
    (joint-limit) task

    [reference]                # kind = "circle": centre, radius, period kind = "line" # or "line":
    start, end, period (there and back) start = [0.425, 0.1299]    # the paper's start pose puts the
    hand here end = [0.225, 0.1299] period = 4.0

    [wall]                     # or wall = "none" (free space) position = [0, 0.1299]     # a point
    of the surface (m) normal = [0, 1]            # its outward normal: the package's wall is a
    floor, normal (0, 1) stiffness = 1e4            # N/m damping = 0                # N s/m
    gives_way_at = 2.0         # the time (s) from which the wall gives way (contact lost);
                               # default never

    [environment]              # the range the controller must hold in (tuning, hic-sym stability);
    walls = [1e3, 1e5]         # each key optional, the default the paper's range (sim.env_range;
                               # its delays at most the sensor line's 3 steps of the file's h):
    wall_damping = [0, 0]      # N s/m delays = [0, 3]            # the force sensor's delay (ms)
    mass_spread = 0.3          # link masses and inertias within 1 -+ 0.3 noise = 1.0 # the largest
    force-noise sigma (N)

Every error is one line, a ValueError naming the field and its value; unknown keys are errors.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

from hic_sym.arm.params import as_vector, finite_number
from hic_sym.sim.env_range import EnvironmentRange
from hic_sym.sim.environment import F_DELAY_MAX, FREE_SPACE, WallParams
from hic_sym.sim.references import Reference
from hic_sym.sim.scenarios import Q0, Scenario, check_jla

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["load_scenario_file", "scenario_from_dict", "SCENARIO_KEYS", "REFERENCE_KEYS",
           "WALL_KEYS"]

SCENARIO_KEYS = ("name", "q0", "dq0", "S", "F_d", "h", "T", "jla", "reference", "wall",
                 "environment")
REFERENCE_KEYS = {"circle": ("kind", "centre", "radius", "period"),
                  "line": ("kind", "start", "end", "period")}
WALL_KEYS = ("position", "normal", "stiffness", "damping", "gives_way_at")


def _unknown(table: dict, allowed, where: str) -> None:
    for key in table:
        if key not in allowed:
            raise ValueError(f"{where}: unknown key {key!r} (expected one of {', '.join(allowed)})")


def _field(where: str, name: str, value, n: int | None = None):
    """A vector field (n entries) or, with n None, a number: ValueError names ``where.name``."""
    label = f"{where}{name}"
    if n is None:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{label} must be a number, got {value!r}")
        return finite_number(label, value)
    if not isinstance(value, (list, tuple)):
        raise ValueError(f"{label} must be a list of {n} numbers, got {value!r}")
    return tuple(float(v) for v in as_vector(label, value, n))


def _reference(table, F_d, where: str) -> Reference:
    if not isinstance(table, dict):
        raise ValueError(
            f"{where}reference must be a table (kind = \"circle\" or \"line\"), got {table!r}")
    kind = table.get("kind")
    if not isinstance(kind, str) or kind not in REFERENCE_KEYS:
        raise ValueError(
            f"{where}reference.kind must be one of {', '.join(REFERENCE_KEYS)}, got {kind!r}")
    keys = REFERENCE_KEYS[kind]
    _unknown(table, keys, f"{where}reference ({kind})")
    for key in keys:
        if key not in table:
            raise ValueError(f"{where}reference ({kind}) needs {key!r}")
    w = f"{where}reference."
    period = _field(w, "period", table["period"])
    if period <= 0:
        raise ValueError(f"{w}period must be positive, got {period!r}")
    if kind == "circle":
        radius = _field(w, "radius", table["radius"])
        if radius <= 0:
            raise ValueError(f"{w}radius must be positive, got {radius!r}")
        return Reference.circle(_field(w, "centre", table["centre"], 2), radius, period, F_d)
    return Reference.line(_field(w, "start", table["start"], 2), _field(w, "end", table["end"], 2),
                          period, F_d)


def _wall(table, where: str) -> WallParams:
    if table == "none":
        return FREE_SPACE
    if not isinstance(table, dict):
        raise ValueError(f"{where}wall must be a table or \"none\", got {table!r}")
    _unknown(table, WALL_KEYS, f"{where}wall")
    w = f"{where}wall."
    position = _field(w, "position", table.get("position", (0.0, 0.1299)), 2)
    normal = _field(w, "normal", table.get("normal", (0.0, 1.0)), 2)
    length = math.hypot(*normal)
    if length == 0 or abs(normal[0] / length) > 1e-12 or normal[1] < 0:
        raise ValueError(
            f"{w}normal must be (0, 1), a floor below the hand (the only wall the generated code "
            f"models), got {list(normal)}")
    values = {}
    for key, default in (("stiffness", 1.0e4), ("damping", 0.0)):
        v = _field(w, key, table.get(key, default))
        if v < 0:
            raise ValueError(f"{w}{key} must be non-negative, got {v!r}")
        values[key] = v
    t_loss = table.get("gives_way_at", math.inf)
    if not (isinstance(t_loss, float) and t_loss == math.inf):  # inf (TOML's inf): never
        t_loss = _field(w, "gives_way_at", t_loss)
    try:  # the one check of t_loss (WallParams'), under the file's name for it
        return WallParams(y_wall=position[1], K_e=values["stiffness"], B_e=values["damping"],
                          t_loss=t_loss)
    except ValueError as exc:
        raise ValueError(f"{w}gives_way_at: {exc}") from None


def scenario_from_dict(data: dict, name: str = "scenario", where: str = "", n: int | None = None,
                       arm: str = "the arm") -> Scenario:
    """A ``Scenario`` from a scenario file's table (see the module's docstring); ``where`` prefixes
    the field names in errors (e.g. "scenario.toml: "); ``n``: the joints of the arm it is for (q0
    must have n entries; ``arm`` names that arm in the error), None: any."""
    if not isinstance(data, dict):
        raise ValueError(f"{where}a scenario must be a table, got {data!r}")
    _unknown(data, SCENARIO_KEYS, f"{where}scenario")
    if "reference" not in data:
        raise ValueError(
            f"{where}scenario needs a [reference] table (kind = \"circle\" or \"line\")")
    label = data.get("name", name)
    if not isinstance(label, str) or not label or any(c in label for c in "/\\ \n"):
        raise ValueError(f"{where}name must be a non-empty word (a file name), got {label!r}")
    q0 = data.get("q0", Q0)
    if not isinstance(q0, (list, tuple)) or len(q0) < 2:
        raise ValueError(f"{where}q0 must be a list of at least 2 joint angles (rad), got {q0!r}")
    q0 = _field(where, "q0", q0, len(q0))
    if n is not None and len(q0) != n:
        raise ValueError(
            f"{where}q0 has {len(q0)} entries (a {len(q0)}-joint arm's start pose), but {arm} has "
            f"{n} joints: {list(q0)}")
    dq0 = _field(where, "dq0", data.get("dq0", (0.0,) * len(q0)), len(q0))
    S = _field(where, "S", data.get("S", (1.0, 0.0)), 2)
    if any(v not in (0.0, 1.0) for v in S):
        raise ValueError(f"{where}S must hold 0 (force) or 1 (position) per axis, got {list(S)}")
    F_d = _field(where, "F_d", data.get("F_d", (0.0, 0.0)), 2)
    h, T = _field(where, "h", data.get("h", 1e-3)), _field(where, "T", data.get("T", 4.0))
    for key, v in (("h", h), ("T", T)):
        if v <= 0:
            raise ValueError(f"{where}{key} must be positive, got {v!r}")
    N = round(T / h)
    if N < 1 or abs(N * h - T) > 1e-9 * T:
        raise ValueError(f"{where}T must be a whole number of steps h: T = {T!r}, h = {h!r}")
    jla = data.get("jla", True)
    if not isinstance(jla, bool):
        raise ValueError(f"{where}jla must be true or false, got {jla!r}")
    wall = _wall(data.get("wall", "none"), where)
    ref = _reference(data["reference"], F_d, where)
    table = data.get("environment")
    env = EnvironmentRange.from_dict({} if table is None else table, f"{where}[environment]")
    # the default's delays, within the sensor's line at this h
    if table is None or "delays" not in table:
        env = dataclasses.replace(env, delays=(env.delays[0],
                                               min(env.delays[1], F_DELAY_MAX * h * 1e3)))
    try:
        env.check_steps(h)  # the delays within the sensor's line at this h
    except ValueError as exc:
        raise ValueError(f"{where}[environment]: {exc}") from None
    return Scenario(label, S, wall, ref, jla=check_jla(jla), q0=q0, dq0=dq0, h=h, T=T, env=env)


def load_scenario_file(path, n: int | None = None, arm: str = "the arm") -> Scenario:
    """The ``Scenario`` the TOML scenario file at ``path`` describes (the module's docstring),
    checked whole: any error is one ValueError line naming the file (its path, as given), the field
    and its value. ``n``: the joints of the arm the file is run on (its q0 must have n entries;
    ``arm`` names that arm in the error, e.g. "the paper's 3-link arm"), None: any arm."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise ValueError(f"cannot read scenario file {str(path)!r}: {exc.strerror}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not valid TOML: {exc}") from None
    return scenario_from_dict(data, path.stem, f"{path}: ", n, arm)
