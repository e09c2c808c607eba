"""The peers (optional extra ``bench``): Pinocchio's ABA in a Python RK4 loop, and MuJoCo with
``integrator="RK4"``, each with our compiled controller (through ``runtime.CFunction``) or with the
numpy law (``oracle.NumpyController``), the controller evaluated at every RK4 stage as in our closed
loop. A peer that is not installed is a skipped case, with ``missing``'s reason."""

from __future__ import annotations

import importlib.util

import numpy as np

from hic_sym.arm.params import ArmParams
from hic_sym.bench.loops import tick_torque
from hic_sym.bench.oracle import (
    NumpyController,
    PinocchioArm,
    closed_loop_field,
    law_torque,
    reference_at,
    rk4_loop,
    wall_force,
)
from hic_sym.control.gains import ControllerGains

__all__ = ["PEERS", "missing", "loop_pinocchio", "loop_mujoco"]


def missing(*modules: str) -> str | None:
    """Why a peer cannot run here (its modules not installed), or None if it can."""
    gone = [m for m in modules if importlib.util.find_spec(m) is None]
    return f"{', '.join(gone)} not installed (pip install -e '.[bench]')" if gone else None


def loop_pinocchio(s0, N, h, params, gains: ControllerGains, numpy_controller: bool):
    """Pinocchio's ABA in a Python RK4 loop, the controller evaluated at each stage from Python."""
    p = ArmParams.paper()
    arm = PinocchioArm(p)
    torque = law_torque(arm, NumpyController(p, gains),
                        params["ref"]) if numpy_controller else tick_torque(params)
    field, _ = closed_loop_field(arm, torque, params["wall"])
    return rk4_loop(s0, N, h, field)


def loop_mujoco(s0, N, h, params, gains: ControllerGains, numpy_controller: bool):
    """MuJoCo's RK4, the controller evaluated at every stage from Python (control callback)."""
    import mujoco

    p = ArmParams.paper()
    m = mujoco.MjModel.from_xml_string(p.to_mjcf(h))
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = s0[:3], s0[3:]
    site = m.site("hand").id
    npc = NumpyController(p, gains)
    tick = None if numpy_controller else tick_torque(params)
    jacp = np.zeros((3, 3))
    Mfull = np.zeros((3, 3))

    def control(m, d):
        q, dq = d.qpos.copy(), d.qvel.copy()
        mujoco.mj_jacSite(m, d, jacp, None, site)
        J = jacp[:2]
        x = d.site_xpos[site][:2]
        F_e = wall_force(x, J @ dq, params["wall"])
        if tick is None:
            mujoco.mj_fullM(m, d, Mfull)
            tau, _ = npc(q, dq, *reference_at(d.time, params["ref"]), F_e, Mfull,
                         d.qfrc_bias.copy())
        else:
            tau = tick(q, dq, d.time, F_e)
        d.ctrl[:] = tau - J.T @ F_e

    out = np.empty((N + 1, 6))
    out[0] = s0
    mujoco.set_mjcb_control(control)
    try:
        for k in range(N):
            mujoco.mj_step(m, d)
            out[k + 1, :3], out[k + 1, 3:] = d.qpos, d.qvel
    finally:
        mujoco.set_mjcb_control(None)
    return out


#: (engine, loop, the module it needs), in the order the bench shows them.
PEERS = (("Pinocchio ABA", loop_pinocchio, "pinocchio"), ("MuJoCo RK4", loop_mujoco, "mujoco"))
