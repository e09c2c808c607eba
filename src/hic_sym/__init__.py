"""hic_sym: symbolic modelling and C code generation of a redundant rehabilitation arm under hybrid
impedance control, after Wang & Li, "Hybrid impedance control of a 3-DOF robotic arm used for
rehabilitation treatment".

Convention: F_e is the force the hand exerts on the environment; the plant is M(q) ddq + C(q, dq)
dq + G(q) = tau - J(q)^T F_e.

The package is in wings by concept, its imports running one way (``tests/test_imports.py``):

- ``arm``: the arm's parameters, its symbolic model, URDF and MJCF;
- ``control``: the one table of valid ranges, the gains, the
  law with its safety layer, the tick's graph;
- ``sim`` (graphs): the wall, the references, the scenarios, the closed-loop graphs;
- ``codegen``: the generated C, its hash and manifest, the compiler, the loader, the target;
- ``sim`` (runs): the loaded library, runs and their results, ``simulate``, the device runtime;
- ``studies``: the paper's numbers, analysis and the
  metrics, the stability certificate, tuning, sweeps;
- ``viz``: plots, the animation, the explorer;
- ``target``: the controller on its target, verified (processor in the loop, the report);
- ``bench``, then ``cli``.

The names below are the public API at the top.
"""

from hic_sym.arm import urdf
from hic_sym.arm.model import ArmModel
from hic_sym.arm.params import ArmParams
from hic_sym.control.gains import ControllerGains
from hic_sym.errors import BuildError, FallbackWarning, HicSymWarning, StaleBuildWarning
from hic_sym.sim.device import Device
from hic_sym.sim.env_range import EnvironmentRange
from hic_sym.sim.environment import WallParams
from hic_sym.sim.library import controller, horizon_function
from hic_sym.sim.references import Reference
from hic_sym.sim.results import SimResult, SimulationError
from hic_sym.sim.scenario_file import load_scenario_file
from hic_sym.sim.scenarios import PAPER_SCENARIOS, Scenario, scenario
from hic_sym.sim.simulate import simulate, simulate_batch
from hic_sym.sim.step_size import StepSizeWarning
from hic_sym.studies import paper, tuning
from hic_sym.studies.stability import stability_map
from hic_sym.studies.tuning import TuneError, TuneResult, tune

__version__ = "0.1.0"

__all__ = ["ArmParams", "ArmModel", "ControllerGains", "WallParams", "Reference", "Scenario",
           "scenario", "PAPER_SCENARIOS", "load_scenario_file", "controller", "simulate",
           "simulate_batch", "horizon_function", "SimResult", "SimulationError", "StepSizeWarning",
           "paper", "BuildError", "HicSymWarning", "StaleBuildWarning", "FallbackWarning",
           "__version__", "tune", "TuneResult", "TuneError", "tuning", "Device", "urdf",
           "EnvironmentRange", "stability_map"]
