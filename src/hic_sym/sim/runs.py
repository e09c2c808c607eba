"""Runs and their results: ``prepare`` (a validated run: the scenario, its overrides and the
horizon's arguments), ``run_horizon`` (one call of the full-horizon Function, on a backend),
``finish`` (the divergence checks and the ``SimResult``). ``simulate`` (``sim.simulate``) and the
device runtime (``sim.device``) build on them.

``backend="compiled"`` calls the generated C (``sim.library``: built first if missing or stale, with
a message; the interpreted Function with a ``FallbackWarning`` if it cannot be built);
``"interpreted"`` evaluates the same CasADi graphs in CasADi's SX/MX virtual machines.
"""

from __future__ import annotations

import dataclasses
import functools
import warnings
from dataclasses import dataclass

import numpy as np

from hic_sym.arm.params import ArmParams, as_vector, check_finite, finite_number, plain
from hic_sym.codegen import build as codegen
from hic_sym.control.gain_spec import JOINT_GAINS
from hic_sym.control.gains import ControllerGains, filled
from hic_sym.control.law import GAIN_NAMES
from hic_sym.control.tank import TankParams
from hic_sym.control.tick import TICK_DEFAULTS, TICK_PARAMS, check_tick_params
from hic_sym.sim.closed_loop import LOG_NAMES, SAMPLING, check_logs
from hic_sym.sim.environment import check_delay
from hic_sym.sim.library import compiled_c, interpreted_horizon
from hic_sym.sim.overrides import OVERRIDES, WALL_FIELDS, group
from hic_sym.sim.references import Reference
from hic_sym.sim.results import SimResult, SimulationError, check_divergence, column
from hic_sym.sim.scenarios import Scenario, check_jla
from hic_sym.sim.scenarios import scenario as named_scenario
from hic_sym.sim.step_size import warn_step_size

__all__ = ["OVERRIDES", "check_joint_gains", "check_selectors", "PreparedRun", "prepare", "finish",
           "VARYING", "vary"]

SAMPLINGS = (*SAMPLING, "tick")
"""What ``sampling`` may be: the closed loop's (``closed_loop.SAMPLING``) and "tick", the device
loop (``sim.device_horizon``), whose tick parameters (``control.tick.TICK_PARAMS``) are overrides
too."""
_NO_TANK = TankParams()  # the energy tank's defaults (off): one immutable value for every run


def run_horizon(p: PreparedRun, backend: str):
    """Evaluate the full horizon; returns each output as a (N+1, dim) array, and the backend
    used. The compiled path calls the library directly (``runtime.CFunction``), with no per-step
    Python."""
    config, args = p.config, p.args
    if backend == "compiled":
        try:
            fn = compiled_c("hic_horizon", config)
        except codegen.BuildError as exc:
            warnings.warn(f"compiled backend unavailable ({exc}); using the interpreted Function",
                          codegen.FallbackWarning, stacklevel=3)
        else:
            return fn(copy=True, **args), "compiled"
    fn = interpreted_horizon(config.ctrl, config.plant, config.N, config.uncertain_plant,
                             config.sampling,
                              config.logs)
    out = fn.call({**args, "noise": args["noise"].T})
    return {k: np.asarray(v).T for k, v in out.items()}, "interpreted"


def _steps(h: float, T: float) -> int:
    h, T = finite_number("h", h), finite_number("T", T)
    if h <= 0:
        raise ValueError(f"h must be positive, got {h!r}")
    if T <= 0:
        raise ValueError(f"T must be positive, got {T!r}")
    if T / h > 1e7:  # 10^4 s at h = 1 ms; the logs are ~30 floats a step
        raise ValueError(
            f"T/h = {T / h:.3g} steps is more than the 1e7 a run may have "
            f"(T = {T!r} s, h = {h!r} s)")
    N = round(T / h)
    if N < 1 or abs(N * h - T) > 1e-9 * T:
        raise ValueError(
            f"T must be a whole number of steps h: T = {T!r}, h = {h!r}, T/h = {T / h!r}")
    return N


@dataclass(frozen=True)
class PreparedRun:
    """A validated run (``prepare``): the scenario as run, the generated code it needs (``config``),
    the horizon Function's arguments (``args``: s0, h, each gain, wall, ref, F_delay, noise (N, 2),
    inertial with ``uncertain_plant``, dt, f_c, dtau_max and k_stale with ``sampling="tick"``), the
    divergence bounds (None: not checked) and the logs the run computes (those asked for, and E and
    x when the bounds need them)."""

    sc: Scenario
    ctrl: ArmParams
    plant: ArmParams | None
    uncertain_plant: bool
    N: int
    args: dict
    E_max: float | None
    p_max: float | None
    sampling: str
    logs: tuple[str, ...] = LOG_NAMES
    gains: ControllerGains | None = None  # the validated gains behind args' gain entries

    @property
    def config(self) -> codegen.BuildConfig:
        """The generated code the run needs (a "tick" run: the device horizon, which every
        configuration's closed-loop unit holds with all its logs: that of "stage" and every log)."""
        plant = None if self.uncertain_plant else self.plant
        tick = self.sampling == "tick"
        return codegen.BuildConfig(ctrl=self.ctrl, plant=plant, N=self.N,
                                   uncertain_plant=self.uncertain_plant,
                                   sampling="stage" if tick else self.sampling,
                                   logs=LOG_NAMES if tick else self.logs)


def _gains(gain_kw: dict) -> ControllerGains:
    """ControllerGains(**gain_kw), validated once per distinct value (gains are immutable values;
    a run's two dozen checks cost more than the rest of prepare)."""
    try:
        key = tuple(sorted(gain_kw.items()))
        hash(key)
    except TypeError:  # an unhashable value (an array, say): validate it now
        return ControllerGains(**gain_kw)
    return _gains_cached(key)


@functools.lru_cache(maxsize=256)
def _gains_cached(key: tuple) -> ControllerGains:
    return ControllerGains(**dict(key))


@functools.lru_cache(maxsize=64)
def _named(name, jla: bool) -> Scenario:
    """A named scenario (frozen: one instance serves every run)."""
    return named_scenario(name, jla)


@functools.lru_cache(maxsize=64)
def _arm_gains(ctrl: ArmParams) -> ControllerGains:
    """``ControllerGains.for_arm(ctrl)``, once per arm (gains are immutable values)."""
    return ControllerGains.for_arm(ctrl)


@functools.lru_cache(maxsize=256)
def _gain_args(gains: ControllerGains, names=GAIN_NAMES) -> dict:
    """The gains ``names`` as the horizon's inputs: read-only arrays, shared by the runs with these
    gains."""
    out = {}
    for name in names:
        a = np.array(getattr(gains, name), dtype=float, ndmin=1)
        a.flags.writeable = False
        out[name] = a
    return out


def check_joint_gains(gains: dict, n: int) -> None:
    """The per-joint gains (``gain_spec.JOINT_GAINS``: W_v, tau_max) given as vectors have n
    entries: a ValueError says so against the arm, not (as ControllerGains would) against each
    other."""
    for name in JOINT_GAINS:
        v = gains.get(name)
        if isinstance(v, (tuple, list, np.ndarray)) and len(v) != n:
            raise ValueError(f"{name} has {len(v)} entries but the arm has {n} joints: {plain(v)}")


def check_selectors(bundled: dict, used: dict, sc: Scenario) -> None:
    """A ``gains=`` bundle's selectors (``bundled``: its S and jla not given by name) are the run's
    (``used``): a ValueError names the first that differs, its value and the run's."""
    for name, v in bundled.items():
        if not np.array_equal(np.asarray(v, dtype=float), np.asarray(used[name], dtype=float)):
            raise ValueError(
                f"gains: the bundle's {name} = {plain(v)} is not the run's {name} = "
                f"{plain(used[name])} (the {sc.name!r} scenario's, or given by name); a gains= "
                f"bundle does not change what the run is: give {name}= by name to change it, or "
                f"build the bundle with {name}={plain(used[name])}")


@functools.lru_cache(maxsize=8)
def _no_noise(N: int) -> np.ndarray:
    """A read-only (N, 2) of zeros: the noise of every run without any, shared."""
    z = np.zeros((N, 2))
    z.flags.writeable = False
    return z


def _sensor(overrides: dict, N: int) -> tuple[float, np.ndarray]:
    """The sensor's F_delay (steps, 0..3: ``environment.check_delay``) and F_noise ((N, 2), or
    zeros)."""
    F_delay = check_delay(overrides.get("F_delay", 0))
    noise = _no_noise(N)
    if overrides.get("F_noise") is not None:
        try:
            noise = np.array(overrides["F_noise"], dtype=float).reshape(N, 2)
        except ValueError:
            raise ValueError(f"F_noise must have shape (T/h, 2) = ({N}, 2), got "
                             f"{np.shape(overrides['F_noise'])}") from None
        check_finite("F_noise", noise)
    return F_delay, noise


def prepare(scenario, jla: bool, overrides: dict, uncertain_plant: bool = False) -> PreparedRun:
    """Validate a run's overrides (as ``simulate``'s, flat or in bundles: ``sim.overrides``) without
    running it; ValueError names a bad field."""
    ov = group(overrides)
    run = ov.run
    sc = scenario if isinstance(scenario, Scenario) else _named(scenario, check_jla(jla))
    ctrl = ov.arm.get("ctrl") or ArmParams.paper()
    plant = ov.arm.get("plant")
    for name in ("ctrl", "plant"):
        v = ov.arm.get(name)
        if v is not None and not isinstance(v, ArmParams):
            raise ValueError(f"{name} must be an ArmParams, got {type(v).__name__}")
    if uncertain_plant and plant is not None:
        _check_inertia_only(plant, ctrl)
    n = ctrl.n
    q0 = as_vector("q0", run.get("q0", sc.q0), n)
    dq0 = as_vector("dq0", run.get("dq0", sc.dq0 if len(sc.dq0) == n else (0.0,) * n), n)
    h = finite_number("h", run.get("h", sc.h))
    T = finite_number("T", run.get("T", sc.T))
    N = _steps(h, T)

    gain_kw = filled(ov.gains, n)  # one number for a vector gain fills it (the CLI's --gain rule)
    check_joint_gains(gain_kw, n)
    gain_kw.setdefault("S", sc.S)
    gain_kw.setdefault("jla", 1.0 if sc.jla else 0.0)
    check_selectors(ov.selectors, gain_kw, sc)
    arm_gains = _arm_gains(ctrl)  # the paper's gains for n joints, tau_max the arm's effort
    for name in JOINT_GAINS:
        gain_kw.setdefault(name, getattr(arm_gains, name))
    gains = _gains(gain_kw)
    wall = sc.wall if ov.wall is None else ov.wall
    if ov.wall_fields:
        wall = dataclasses.replace(wall, **ov.wall_fields)
    ref = run.get("ref", sc.ref)
    if not isinstance(ref, Reference):
        raise ValueError(f"ref must be a Reference, got {type(ref).__name__}")
    sc = dataclasses.replace(sc, S=gains.S, wall=wall, ref=ref, jla=gains.jla > 0,
                             q0=tuple(q0), dq0=tuple(dq0), h=h, T=T)
    bounds = {}
    for name, default in (("E_max", 100.0), ("p_max", 0.05)):
        v = run.get(name, default)
        if v is not None:
            v = finite_number(name, v)
            if v <= 0:
                raise ValueError(f"{name} must be positive (or None: not checked), got {v!r}")
        bounds[name] = v
    E_max, p_max = bounds["E_max"], bounds["p_max"]
    warn_step_size(h, wall, plant or ctrl, q0, gains.M_d[1])

    F_delay, noise = _sensor(ov.sensor, N)
    tank = _NO_TANK if not ov.tank else TankParams(**ov.tank)
    args = {"s0": np.concatenate([q0, dq0]), "h": np.array([h]), "wall": np.array(wall.vector()),
            "ref": ref.vector(), "F_delay": np.array([float(F_delay)]),
            "tank": np.array(tank.vector()), "noise": noise}
    args.update(_gain_args(gains))
    if uncertain_plant:
        pl = plant or ctrl
        args["inertial"] = np.concatenate([pl.masses, pl.com, pl.inertias])
    sampling = run.get("sampling", "stage")
    if sampling not in SAMPLINGS:
        raise ValueError(f"sampling must be one of {SAMPLINGS}, got {sampling!r}")
    args.update(_tick_args(sampling, h, ov.tick))
    logs = check_logs(run["logs"]) if "logs" in run else LOG_NAMES
    needed = ("E",) * (E_max is not None) + ("x",) * (p_max is not None and wall.K_e > 0.0)
    if not set(needed) <= set(logs):
        logs = check_logs(logs + needed)  # what the divergence checks read is computed too
    return PreparedRun(sc, ctrl, plant, uncertain_plant, N, args, E_max, p_max, sampling, logs,
                       gains)


def _tick_args(sampling: str, h: float, given: dict, base: dict | None = None) -> dict:
    """The device tick's parameters as the device horizon's inputs (``sampling="tick"``: ``given``
    on ``base``'s or the defaults, dt = h, checked by ``tick.check_tick_params``); none for another
    sampling, which may not be given them (a ValueError names the first)."""
    if sampling != "tick":
        if given:
            raise ValueError(
                f"{next(iter(given))} is a parameter of the device tick: it needs sampling='tick', "
                f"got sampling={sampling!r}")
        return {}
    dt = given.get("dt", h)
    if abs(finite_number("dt", dt) - h) > 1e-12 * h:
        raise ValueError(f"dt must equal the step h = {h:g} s (one tick a step), got {dt!r}")
    vals = {k: given.get(k, TICK_DEFAULTS[k] if base is None else float(base[k][0]))
            for k in TICK_PARAMS[1:]}
    return {k: np.array([v]) for k, v in check_tick_params(h, **vals).items()}


VARYING = (*GAIN_NAMES, *WALL_FIELDS, "F_noise", "plant", *TICK_PARAMS[1:])
"""The overrides ``vary`` changes on a prepared run: the gains, the wall's fields, the sensor's
noise, (with ``uncertain_plant``) the plant and (with ``sampling="tick"``) the tick's f_c, dtau_max
and k_stale: inputs of the generated code, not its shape."""


def vary(p: PreparedRun, changes: dict) -> PreparedRun:
    """``p`` with ``changes`` (overrides among ``VARYING``) validated as ``prepare`` does (the
    step-size guard again if the wall, the plant or M_d changed), the rest of p kept; ValueError
    names a bad field."""
    bad = [k for k in changes if k not in VARYING or (k == "plant" and not p.uncertain_plant)]
    if bad:
        raise ValueError(
            f"vary changes only {VARYING} (plant with uncertain_plant), got "
            f"{bad[0]!r}; prepare the run")
    args, sc, plant = dict(p.args), p.sc, p.plant
    gain_kw = filled({k: changes[k] for k in GAIN_NAMES if k in changes}, p.ctrl.n)
    if gain_kw:
        check_joint_gains(gain_kw, p.ctrl.n)
        gains = p.gains.with_changes(**gain_kw)  # what changed checked, the rest as validated
        args.update(_gain_args(gains, tuple(gain_kw)))  # the others are p's
        if "S" in gain_kw or "jla" in gain_kw:
            sc = dataclasses.replace(sc, S=gains.S, jla=gains.jla > 0)
    else:
        gains = p.gains
    wall_kw = {k: changes[k] for k in WALL_FIELDS if k in changes}
    if wall_kw:
        sc = dataclasses.replace(sc, wall=dataclasses.replace(sc.wall, **wall_kw))
        args["wall"] = np.array(sc.wall.vector())
    if "F_noise" in changes:
        args["noise"] = _sensor({"F_noise": changes["F_noise"]}, p.N)[1]
    if "plant" in changes:
        plant = changes["plant"]
        if not isinstance(plant, ArmParams):
            raise ValueError(
                f"plant must be an ArmParams (uncertain_plant), got {type(plant).__name__}")
        _check_inertia_only(plant, p.ctrl)
        args["inertial"] = np.concatenate([plant.masses, plant.com, plant.inertias])
    tick_kw = {k: changes[k] for k in TICK_PARAMS if k in changes}
    if tick_kw:
        args.update(_tick_args(p.sampling, float(p.args["h"][0]), tick_kw, p.args))
    if wall_kw or "plant" in changes or "M_d" in gain_kw:  # what the step-size guard reads changed
        warn_step_size(float(p.args["h"][0]), sc.wall, plant or p.ctrl, p.args["s0"][:p.ctrl.n],
                       gains.M_d[1])
    return dataclasses.replace(p, sc=sc, plant=plant, args=args, gains=gains)


_PLANT_PHYSICS = ("lengths", "gravity", "com_y", "q_offset", "axis_sign", "base",
                  "viscous_friction", "coulomb_friction")


def _check_inertia_only(plant: ArmParams, ctrl: ArmParams) -> None:
    """With ``uncertain_plant`` only the plant's masses, centres of mass and inertias are an input:
    the generated code has the controller's geometry, gravity and friction, so a plant that differs
    in any of them would be run as the controller's (a ValueError names the first such field)."""
    for name in _PLANT_PHYSICS:
        if getattr(plant, name) != getattr(ctrl, name):
            raise ValueError(f"plant.{name} = {getattr(plant, name)!r} must equal the controller's "
                             f"{getattr(ctrl, name)!r} when only the plant's inertia is an input "
                             f"(uncertain_plant)")


def finish(p: PreparedRun, out: dict, used: str, raise_on_divergence: bool = True) -> SimResult:
    """A ``SimResult`` from a prepared run and its outputs ((N+1, dim) arrays: s and each of
    ``LOG_NAMES``), checked for divergence (``SimulationError``, or ``diverged`` set)."""
    n = p.ctrl.n
    s = out["s"]
    t = p.args["h"][0] * np.arange(p.N + 1)
    logs = {name: out[name] if name in p.logs else None for name in LOG_NAMES}
    diverged = None
    try:
        check_divergence(t, s, logs, p.sc.wall, p.E_max, p.p_max)
    except SimulationError as exc:
        if raise_on_divergence:
            raise
        diverged = str(exc)
    z = logs["z"]
    return SimResult(
        t=t, q=s[:, :n], dq=s[:, n:], x=logs["x"], x_d=logs["x_d"], F_e=logs["F_e"],
        F_d=logs["F_d"],
        tau=logs["tau"], Phi=column(logs["Phi"]), z=z[:, 0] if z is not None and z.shape[1] == 1
        else z,
        fault=None if logs["fault"] is None else logs["fault"].ravel().astype(int),
        E=column(logs["E"]), scenario=p.sc, backend=used, params=p.ctrl, diverged=diverged,
        logs=p.logs,
        tank=out.get("tank_state"),
    )
