"""The loaded library: the compiled Functions (``casadi.external`` and ctypes), built on demand in
the hash-addressed cache, and their interpreted twins."""

from __future__ import annotations

import functools
import warnings

import casadi as ca

from hic_sym.arm.params import ArmParams
from hic_sym.codegen import build as codegen
from hic_sym.codegen.runtime import CFunction
from hic_sym.control.law import build_controller
from hic_sym.sim.closed_loop import LOG_NAMES, SAMPLING, build_closed_loop
from hic_sym.sim.horizon import build_horizon

__all__ = ["BACKENDS", "compiled", "clear_compiled", "c_function", "controller", "horizon_function"]

BACKENDS = ("compiled", "interpreted")


def check_backend(backend: str) -> None:
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")


@functools.cache
def _compiled(fn_name: str, config: codegen.BuildConfig) -> ca.Function:
    return codegen.load(fn_name, config)


def _compiled_or_none(fn_name: str, config: codegen.BuildConfig) -> ca.Function | None:
    try:
        return _compiled(fn_name, config)
    except codegen.BuildError as exc:
        warnings.warn(
            f"compiled backend unavailable ({exc}); using the interpreted Function",
            codegen.FallbackWarning, stacklevel=3,
        )
        return None


@functools.cache
def compiled_c(fn_name: str, config: codegen.BuildConfig) -> CFunction:
    return CFunction(codegen.library(fn_name, config), fn_name)


def compiled(fn_name: str, config: codegen.BuildConfig | None = None) -> ca.Function:
    """A generated Function (``hic_controller``, ``hic_step``, ``hic_horizon``, ``hic_M``, ...) of
    ``config`` (default: the paper's) as a ``casadi.external``, built first if missing or stale;
    loaded once per process. Raises ``BuildError`` if it cannot be built (no fallback)."""
    return _compiled(fn_name, codegen.BuildConfig() if config is None else config)


def clear_compiled() -> None:
    """Forget the compiled Functions loaded so far (``compiled`` and ``c_function`` load each once
    per process): the next call loads, or builds, again, e.g. after the compiler or ``generated/``
    changed under a running process."""
    _compiled.cache_clear()
    compiled_c.cache_clear()


def c_function(fn_name: str, config: codegen.BuildConfig | None = None) -> CFunction:
    """A new ``runtime.CFunction`` instance (its own buffers, inputs at their defaults) calling the
    generated ``fn_name`` of ``config`` through ctypes; the library is built and checked once per
    process. Raises ``BuildError`` if it cannot be built."""
    return compiled_c(fn_name, codegen.BuildConfig() if config is None else config).copy()


@functools.cache
def _interpreted_controller(params: ArmParams) -> ca.Function:
    return build_controller(params)


@functools.cache
def interpreted_horizon(ctrl: ArmParams, plant: ArmParams | None, N: int,
                        uncertain_plant: bool = False,
                         sampling: str = "stage", logs: tuple = LOG_NAMES) -> ca.Function:
    return build_horizon(build_closed_loop(ctrl, plant, uncertain_plant, sampling, logs), N,
                         name="hic_horizon")


def controller(backend: str = "compiled", params: ArmParams | None = None) -> ca.Function:
    """The ``hic_controller`` Function (see ``hic_sym.control.law`` module), for ``params``
    (default: the paper's arm; a 2-joint arm's is the non-redundant HIC, its ``z`` with 0 entries).
    Its parameter inputs default to the arm's gains, ``ControllerGains.for_arm(params)``.

    Parameters
    ----------
    backend
        "compiled": the generated C, loaded as a ``casadi.external`` (built if missing or stale;
        the interpreted Function, with a ``FallbackWarning``, if it cannot be built); "interpreted":
        the CasADi graph itself.
    params
        the arm (``ArmParams``) the law is built for.
    """
    check_backend(backend)
    params = ArmParams.paper() if params is None else params
    if not isinstance(params, ArmParams):
        raise ValueError(f"params must be an ArmParams, got {type(params).__name__}")
    if backend == "compiled":
        fn = _compiled_or_none("hic_controller", codegen.BuildConfig(ctrl=params))
        if fn is not None:
            return fn
    return _interpreted_controller(params)


def horizon_function(N: int, backend: str = "compiled", ctrl: ArmParams | None = None,
                     plant: ArmParams | None = None, uncertain_plant: bool = False,
                     sampling: str = "stage", logs=LOG_NAMES) -> ca.Function:
    """The full-horizon Function for N steps: (s0, h, gains..., wall, ref, F_delay[, inertial],
    noise) -> s, logs (see ``sim.horizon.build_horizon``). ``Function.map`` batches it (e.g. a Monte
    Carlo).

    Parameters
    ----------
    N
        the horizon's number of steps, T / h (the step h is an input).
    backend
        "compiled" (the generated C, built on demand; the interpreted Function with a
        ``FallbackWarning`` if it cannot be built) or "interpreted" (the CasADi graph).
    ctrl
        the arm the controller models (``ArmParams``; default: the paper's).
    plant
        the arm simulated, if not ``ctrl`` (its lengths the controller's).
    uncertain_plant
        the plant's masses, centres of mass and inertias are the input ``inertial``, so each call
        (or each column of a map) may have its own plant.
    sampling
        the controller at every RK4 stage ("stage") or once per step, its torque held ("zoh").
    logs
        the logs it computes, names from ``sim.closed_loop.LOG_NAMES`` (default all).
    """
    check_backend(backend)
    ctrl = ArmParams.paper() if ctrl is None else ctrl
    for name, v in (("ctrl", ctrl), ("plant", plant)):
        if v is not None and not isinstance(v, ArmParams):
            raise ValueError(f"{name} must be an ArmParams, got {type(v).__name__}")
    if sampling not in SAMPLING:
        raise ValueError(f"sampling must be one of {SAMPLING}, got {sampling!r}")
    config = codegen.BuildConfig(ctrl=ctrl, plant=plant, N=N, uncertain_plant=uncertain_plant,
                                 sampling=sampling,
                                 logs=logs)
    if backend == "compiled":
        fn = _compiled_or_none("hic_horizon", config)
        if fn is not None:
            return fn
    return interpreted_horizon(config.ctrl, config.plant, config.N, config.uncertain_plant,
                               config.sampling,
                                config.logs)

