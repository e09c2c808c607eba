"""Your own arm from a URDF, pressing a compliant wall.

One idea: ``ArmParams.from_urdf`` reads the kinematics and inertias of a published URDF; a scenario
file (TOML) gives the start pose, the reference and the wall; ``simulate`` runs the paper's
controller on that arm. Here the four-link arm of examples/, its circle scenario moved onto a wall.
Run: ``python examples/urdf_against_a_wall.py``.
"""

import dataclasses
from pathlib import Path

import hic_sym
from hic_sym.sim.scenario_file import load_scenario_file

here = Path(__file__).resolve().parent
arm = hic_sym.ArmParams.from_urdf(here / "four_link.urdf")
free = load_scenario_file(here / "four_link_circle.toml")

# the same circle, force-controlled in y against a floor 1 mm below the hand's start: it presses
# 10 N from the first instant (a floor further off is a landing, a hard impact)
y_wall = float(hic_sym.ArmModel(arm).fk(free.q0)[1]) - 1e-3
wall = hic_sym.WallParams(y_wall=y_wall, K_e=1e4)
press = dataclasses.replace(free, name="four_link_press", S=(1.0, 0.0), wall=wall,
                            ref=dataclasses.replace(free.ref, c_F=(0.0, -10.0)), T=2.0)
for sc in (free, press):
    m = hic_sym.simulate(sc, ctrl=arm, metrics=True)
    force = "none (no force axis)" if sc.S == (1.0, 1.0) else f"{m.force_rms:.3g} N"
    print(f"{sc.name:16s} {arm.n} joints: tracking {1e3 * m.tracking:.3g} mm, force error {force}, "
          f"diverged: {m.diverged or 'no'}")
