"""Identify the arm's dynamic parameters from a joint log: how far off the CAD's masses are.

One idea: ``identify`` fits the arm's base parameters (the combinations of masses, centres of mass,
inertias and joint friction the torques see) to a log of q and tau by weighted least squares, from
any CSV with the columns t, q1..qn, tau1..taun (``read_log``). Here the log is simulated: a hidden
arm (the paper's, its masses and inertias 25-35 % off the CAD's, centres of mass 1 cm off the links'
lines, friction in its joints) plays an exciting trajectory designed on the CAD
(``exciting_trajectory``), through a 16-bit encoder and a torque sensor with 0.05 N m of seeded
noise, and a logger writes it to joint_log.csv in the current folder, 6 decimals.
Run: ``python examples/identify_from_a_log.py``.
"""

import numpy as np

import hic_sym
from hic_sym.arm.regressor import friction_parameters
from hic_sym.studies.excite import condition_number, exciting_trajectory
from hic_sym.studies.fourier import synthetic_log
from hic_sym.studies.identify import identify
from hic_sym.studies.logs import read_log

cad = hic_sym.ArmParams.paper()  # the lab's belief: the paper's masses and inertias, no friction
hidden = hic_sym.ArmParams(**{
    **cad.as_dict(), "masses": tuple(np.multiply(cad.masses, (1.3, 0.7, 1.25))),
    "inertias": tuple(np.multiply(cad.inertias, (0.75, 1.35, 0.7))),
    "com_y": (0.0, 0.01, 0.01),  # m: the centres of mass off the links' lines
    "viscous_friction": (0.05, 0.04, 0.02), "coulomb_friction": (0.1, 0.08, 0.05)})
# inside the joint limits, |dq| <= 2 rad/s
traj = exciting_trajectory(cad, period=10.0, max_iter=20, seed=0)
print(f"exciting trajectory: condition number {condition_number(cad, traj):.3g} (base regressor)")

# the device plays it for 30 s at 1 kHz; the logger writes t, q, tau as text, 6 decimals
played = synthetic_log(hidden, traj, 30.0, 1000.0, q_step=2 * np.pi / 2**16, tau_noise=0.05, seed=1)
np.savetxt("joint_log.csv", np.column_stack([played.t, played.q, played.tau]), delimiter=",",
           header="t,q1,q2,q3,tau1,tau2,tau3", comments="", fmt="%.6f")
log = read_log("joint_log.csv", n=3)
ident = identify(cad, log, cutoff=10.0)  # the CAD's kinematics; its inertials are not used
truth, before = ident.base.of(friction_parameters(hidden)), ident.base.of(friction_parameters(cad))
print(f"joint_log.csv: {log.t.size} samples over {log.t[-1]:.1f} s: {ident.base.count} "
      "base parameters")
print(f"{'base parameter':24s} {'true':>9s} {'CAD':>9s} {'identified':>10s} {'3 std':>8s} "
      f"{'error':>8s} {'error/std':>9s}")
rel, z = np.abs(ident.beta - truth) / np.abs(truth), np.abs(ident.beta - truth) / ident.std
rows = zip(ident.base.words, truth, before, ident.beta, ident.std, rel, z)
for words, b, c, est, s, r, zi in rows:
    print(f"{words:24s} {b:9.5f} {c:9.5f} {est:10.5f} {3 * s:8.5f} {100 * r:6.2f} % {zi:9.2f}")
worst = ident.base.words[int(np.argmax(rel))]
print(f"identified vs true: relative error {100 * np.median(rel):.2g} % median, "
      f"{100 * rel.max():.2g} % at most ({worst}); "
      f"{'every' if (z < 3).all() else 'NOT every'} error within 3 std (largest {z.max():.2g} std)")
