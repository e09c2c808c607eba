"""What the generated code is specialised to: ``BuildConfig``, the one record of a build's facts
(the arms, the horizon, the sampling, the logs) that ``codegen.build`` hashes and generates from."""

from __future__ import annotations

import numbers
from dataclasses import dataclass, field

import numpy as np

from hic_sym.arm.params import ArmParams
from hic_sym.control.gains import ControllerGains
from hic_sym.sim.closed_loop import LOG_NAMES, SAMPLING, check_logs

__all__ = ["BuildConfig"]


@dataclass(frozen=True)
class BuildConfig:
    """What the generated code is specialised to.

    Attributes
    ----------
    ctrl
        the controller's arm model.
    plant
        the simulated plant's arm (None: the controller's).
    N
        number of steps of the full-horizon Function (T = N h; h is a run-time input).
    uncertain_plant
        the plant's masses, centres of mass and inertias are an input.
    sampling
        "stage" (the controller at every RK4 stage) or "zoh" (once per step, held).
    logs
        the logs the closed loop computes (``sim.closed_loop.LOG_NAMES`` order; default all).
    """

    ctrl: ArmParams = field(default_factory=ArmParams.paper)
    plant: ArmParams | None = None
    N: int = 4000
    uncertain_plant: bool = False
    sampling: str = "stage"
    logs: tuple[str, ...] = LOG_NAMES

    def __post_init__(self) -> None:
        if not isinstance(self.ctrl, ArmParams):
            raise ValueError(f"ctrl must be an ArmParams, got {self.ctrl!r}")
        if self.plant is not None and not isinstance(self.plant, ArmParams):
            raise ValueError(f"plant must be an ArmParams or None, got {self.plant!r}")
        if isinstance(self.N, (bool, np.bool_)) or not isinstance(self.N,
                numbers.Integral) or self.N < 1:
            raise ValueError(f"N must be a positive whole number of steps, got {self.N!r}")
        object.__setattr__(self, "N", int(self.N))
        if not isinstance(self.uncertain_plant, (bool, int,
                                                 np.bool_)) or self.uncertain_plant not in (True,
                False):
            raise ValueError(f"uncertain_plant must be True or False, got {self.uncertain_plant!r}")
        object.__setattr__(self, "uncertain_plant", bool(self.uncertain_plant))
        if self.sampling not in SAMPLING:
            raise ValueError(f"sampling must be one of {SAMPLING}, got {self.sampling!r}")
        object.__setattr__(self, "logs", check_logs(self.logs))
        if self.plant == self.ctrl:
            object.__setattr__(self, "plant", None)

    @property
    def is_default(self) -> bool:
        return self == BuildConfig()

    def describe(self) -> dict:
        return {
            "ctrl": self.ctrl.as_dict(),
            "plant": None if self.plant is None else self.plant.as_dict(),
            "N": self.N,
            "uncertain_plant": self.uncertain_plant,
            "sampling": self.sampling,
            **({} if self.logs == LOG_NAMES else {"logs": list(self.logs)}),
            "gains_default": ControllerGains.for_arm(self.ctrl).__dict__,
        }
