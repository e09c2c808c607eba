"""hic_sym: symbolic modelling and C code generation of a redundant rehabilitation arm under hybrid
impedance control, after Wang & Li, "Hybrid impedance control of a 3-DOF robotic arm used for
rehabilitation treatment".

Convention: F_e is the force the hand exerts on the environment; the plant is
M(q) ddq + C(q, dq) dq + G(q) = tau - J(q)^T F_e.
"""

from . import device, paper, tuning, urdf  # urdf binds ArmParams.from_urdf, .to_urdf, .to_mjcf
from .api import SimResult, SimulationError, StepSizeWarning, controller, horizon_function, simulate, simulate_batch
from .codegen import BuildError, FallbackWarning, HicSymWarning, StaleBuildWarning
from .model import ArmModel
from .params import ArmParams, ControllerGains, WallParams
from .scenarios import PAPER_SCENARIOS, Scenario, scenario
from .trajectories import Reference
from .tuning import TuneError, TuneResult, tune

__version__ = "0.1.0"

__all__ = [
    "ArmParams", "ArmModel", "ControllerGains", "WallParams", "Reference", "Scenario", "scenario",
    "PAPER_SCENARIOS", "controller", "simulate", "simulate_batch", "horizon_function", "SimResult", "SimulationError",
    "StepSizeWarning", "paper", "BuildError", "HicSymWarning", "StaleBuildWarning", "FallbackWarning", "__version__",
    "tune", "TuneResult", "TuneError", "tuning", "device", "urdf",
]
