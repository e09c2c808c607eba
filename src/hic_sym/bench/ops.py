"""Operation counts: SX instructions after common-subexpression elimination of the controller, of
one RK4 step of the closed loop, of the full horizon's body, and of the step's parts."""

from __future__ import annotations

import casadi as ca

from hic_sym.arm.model import ArmModel
from hic_sym.arm.params import ArmParams
from hic_sym.control.law import (
    STATE_NAMES,
    LawInputs,
    build_controller,
    controller_expr,
    gain_symbols,
    law_expr,
)
from hic_sym.control.tasks import additional_task_expr
from hic_sym.sim.closed_loop import build_closed_loop
from hic_sym.sim.horizon import build_horizon
from hic_sym.sim.environment import wall_force_expr

__all__ = ["op_counts", "op_counts_by_part"]


def op_counts() -> dict[str, int]:
    """n_instructions after common-subexpression elimination (inputs, outputs and constants
    included) of the controller, of one RK4 step of the HIC + JLA loop (controller at every stage,
    or held: sampling='zoh') with every log and with none, of the full horizon's body per step (the
    parameter-only parts hoisted out of the loop by ``extract_parametric``, counted on their own
    line, once per horizon), and of the step's parts (``op_counts_by_part``)."""
    def cse(f):
        sx = f.sx_in()
        return ca.Function(f.name(), sx, f.call(sx), {"cse": True}).n_instructions()

    def find(fn, name):
        """The Function called ``name`` somewhere inside fn's call tree (mapaccum nests loops)."""
        if fn.name() == name:
            return fn
        if not fn.is_a("MXFunction"):
            return None
        for k in range(fn.n_instructions()):
            if fn.instruction_id(k) == ca.OP_CALL:
                found = find(fn.instruction_MX(k).which_function(), name)
                if found is not None:
                    return found
        return None

    out = {"controller": cse(build_controller())}
    for sampling, label in (("stage", ""), ("zoh", ", sampling='zoh'")):
        loop = build_closed_loop(sampling=sampling)
        horizon = build_horizon(loop, 10)
        out[f"one step{label}"] = cse(loop.step)
        out[f"one step{label}, no logs"] = cse(build_closed_loop(sampling=sampling, logs=()).step)
        out[f"full-horizon body per step{label}"] = cse(find(horizon, "tick"))
        out[f"full-horizon body per step{label}, no logs"] = cse(
            find(build_horizon(build_closed_loop(sampling=sampling, logs=()), 10), "tick"))
        out[f"parameter-only parts{label}, once per horizon"] = cse(find(horizon, "invariants"))
    return {**out, **op_counts_by_part()}


def op_counts_by_part() -> dict[str, int]:
    """SX instructions after cse of the parts of one step of the HIC + JLA loop, each counted alone
    (shared subexpressions are counted in each part that uses them, so the parts add up to more than
    a stage): the plant model (forward dynamics), the paper's law (tau, no safety layer), its
    additional task (z, J_c, dJ_c dq), the safety layer (the controller's tau less the law's), the
    wall and the sensor, and each log the step computes only when asked (the step with it less the
    step without any)."""
    P = ArmParams.paper()
    m = ArmModel(P)

    def count(ins, outs):
        return ca.Function("part", ins, outs, {"cse": True}).n_instructions()

    st = {k: ca.SX.sym(k, 3 if k in ("q", "dq") else 2) for k in STATE_NAMES}
    g = gain_symbols(3)
    ins = [st[k] for k in STATE_NAMES] + list(g.values())
    q, dq = st["q"], st["dq"]
    tau = ca.SX.sym("tau", 3)
    law = law_expr(m, LawInputs(**st, g=g, beyond=ca.SX.zeros(3)))
    full = controller_expr(m, LawInputs(**st, g=g)).outputs
    wall = ca.SX.sym("wall", 3)
    parts = {
        "part: plant model (forward dynamics)": count([q, dq, tau, st["F_e"]],
                                                      [m.fd(q, dq, tau, st["F_e"])]),
        "part: the paper's law (tau, no safety layer)": count(ins, [law.tau]),
        "part: its additional task (z, J_c, dJ_c dq)": count([q, dq],
            list(additional_task_expr(P, q, dq, m.J(q)))),
        "part: safety layer (controller's tau less the law's)": count(ins, [full[0]])
        - count(ins, [law.tau]),
        "part: wall and sensor": count([q, dq, wall], [
        wall_force_expr(m.fk(q), ca.mtimes(m.J(q), dq), wall)]),
    }
    bare = build_closed_loop(logs=()).step
    sx = bare.sx_in()
    none = count(sx, bare.call(sx))
    for name in ("Phi", "fault", "E"):
        one = build_closed_loop(logs=(name,)).step
        sx = one.sx_in()
        parts[f"part: log {name} (computed only when asked)"] = count(sx, one.call(sx)) - none
    return parts
