"""The device tick's graph: ``hic_tick``, one control tick with its state explicit (the device
runtime that owns the state and calls the compiled tick, ``Device``, is ``sim.device``).

``hic_tick`` is the law of ``hic_controller`` (same inputs, same safety layer) with what a
controller on a real arm keeps from one tick to the next, in an explicit state vector ``xs`` (in and
out, no hidden globals):

- a first-order low-pass filter on the measured force, F_f += a (F_e - F_f), a = dt / (dt + 1/(2 pi
  f_c)), started at the first reading; the law sees F_f;
- a torque-rate limit: the change of the law's torque vector from the last tick is scaled down
  (direction kept) to at most ``dtau_max`` dt per joint (from 0 at the first tick: the torque ramps
  up), fault bit 64 when it acts; the per-joint torque limit holds after it;
- fault latching (docs/safety.md, SR-3 and SR-4): an invalid input (a state or reference not finite,
  a gain, tick parameter, ``F_seq``, ``reset`` or state entry outside its range in
  ``control.ranges``), a non-finite law result or a stale force sensor latches, and the torque is
  the safe torque G(q) - D dq **on that very tick** (the rate limit never delays it; D = D_safe,
  at most the arm's inertia floor over dt, ``supervisor.damping_cap_expr``; SR-19's limit brake
  on a joint past its limit, ``supervisor.limit_brake_expr``), scaled
  into tau_max; the latch clears only on a rising edge of ``reset`` (0 on the last tick, 1 now) on a
  tick whose inputs are all valid;
- a stale-sensor watchdog (SR-6): ``F_seq`` is the sensor's counter modulo 2^16 (0..65535); a
  reading whose counter has not stepped forward for ``k_stale`` ticks is a fault (bit 32);
- a corrupted state ``xs`` (an entry outside its range) is
  replaced by the reset state, latched (SR-7);
- a speed limit (SR-11): the hand's speed ``|J(q) dq|`` above ``v_max`` latches (bit 128);
- a reference governor (SR-12, ``reference_governor_expr``): x_d projected into the arm's reach and
  moved at most ``v_ref_max`` dt a tick from the last tick's governed point (``x_g`` in ``xs``; from
  the hand on the first tick and on the first after a latch), bit 256 where it acts; elsewhere the
  law sees x_d, dx_d and ddx_d exactly;
- the joint sensor's plausibility (SR-13, ``plausibility_expr``): q's steps against dq's, a leaky
  sum beyond ``q_tol`` latches (bit 512; a frozen or jumping sensor), and the safe torque then damps
  no rate;
- the momentum observer (SR-17, ``momentum_observer_expr``): the residual r of the generalized
  momentum p = M(q) dq against the model's rate, the applied torque and J^T F_e (state ``p_hat``);
  ``|r_i|`` - ``r_rel`` ``|rho_i|`` above ``r_max`` on a joint latches (bit 1024: a collision on a
  link, a wrong joint sensor while torque acts, a force reading the motion contradicts); ``K_O`` =
  0 turns it off;
- the energy tank (``control.tank``; inputs ``tank``, ``E_t0``, ``E_t_max``, ``E_t_min``,
  ``tank_refill``, valid in ``ranges.TANK_RANGES`` with E_t_min < E_t_max and
  E_t_min <= E_t0 <= E_t_max, else a fault that latches, SR-5): E_t in ``xs``, E_t0 at the first
  tick (as the filter starts at the first reading; the reset state's too: a corrupted E_t, a NaN
  included, is SR-7's reset state, latched, and the tank restarts at E_t0 under the latch an
  operator's reset must clear), held in [E_t_min, E_t_max]; the law's governed actions scaled by
  gamma(E_t); once a tick, explicit Euler over dt of the closed loop's flows, E_t += dt (in - out),
  as ``sim.closed_loop`` integrates them with the torque held over the step (``sampling="zoh"``).
  Under the safe torque (latched) E_t is held. Each tick's draw is capped at what the tank holds
  above E_t_min and its refill at what fits below E_t_max (``tank.tank_budget_expr`` over dt), so
  E_t stays in [E_t_min, E_t_max] but for rounding, which the clip to it takes; an E_t read from
  ``xs`` outside the band (a state in its range but not the tank's: corrupted, or a band changed at
  run time) is clipped into it before use. The tank also pays for the rate limit's lag (SR-18,
  ``tank.rate_limit_draw_expr``): the power the held torque delivers beyond the law's; where it
  cannot, the tick latches (bit 2048). With ``tank`` = 0 the law's graph has products by exactly
  1: the torque is bitwise the tick's without the tank.

Tick parameters are valid in the ranges of ``ranges.TICK_RANGES`` with f_c < 1 / (2 dt) (Nyquist).

Defaults (``TICK_DEFAULTS``): ``f_c`` = 100 Hz, ``dtau_max`` = 1000 N m/s, ``k_stale`` = 10 ticks,
``dt`` = 1 ms, ``v_max`` = 0.5 m/s, ``v_ref_max`` = 0.25 m/s, ``q_tol`` = 0.005 rad, ``t_soft`` = 0
(off), ``F_axes_only`` = 0 (the paper's law), ``K_I`` = 0 (off), ``F_i_max`` = 10 N, ``K_O`` = 50
1/s, ``r_max`` = 3 N m, ``r_rel`` = 0.3; docs/safety.md says what each is chosen against (the
paper's runs, ISO 10218-1's reduced speed, the device loop's margins).

- the law's inputs shaped (``control.shaping``, SR-14 to SR-16; each off at its default, and off
  bitwise the tick without it): a soft start of F_d and K_z over ``t_soft`` (state ``ticks_on``),
  the force feedback on the force axes only (``F_axes_only``), an integral of the force error with
  gain ``K_I`` within +-``F_i_max`` (state ``F_i``).

State layout (``xs``, 4 n + 13 entries, ``ranges.STATE_FIELDS``): F_f (2), tau_prev (n), E_t,
latch, seq_prev, stale_count, started, reset_prev, x_g (2), q_pred (n), e_q (n), ticks_on, F_i (2),
p_hat (n). The additional task keeps no state: for n = 2 (no additional task) the output ``z`` has
0 entries, the state 21 entries.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from hic_sym.arm.model import ArmModel
from hic_sym.arm.params import ArmParams
from hic_sym.control.faults import (
    FAULT_JOINT_IMPLAUSIBLE,
    FAULT_OVER_SPEED,
    FAULT_RATE_LIMITED,
    FAULT_REFERENCE_GOVERNED,
    FAULT_STALE_SENSOR,
    FAULT_TANK_OVERDRAWN,
    FAULT_TORQUE_SATURATED,
    FAULT_UNEXPLAINED_TORQUE,
    TICK_FAULT_BITS,
    all_ok,
    finite_expr,
    ranges_ok_expr,
    scale_to_limit,
)
from hic_sym.control.gains import ControllerGains
from hic_sym.control.law import (
    CONTROLLER_INPUTS,
    CONTROLLER_OUTPUTS,
    GAIN_NAMES,
    STATE_NAMES,
    LawInputs,
    gain_symbols,
    safety_layer_expr,
    scalar_default,
    state_symbols,
)
from hic_sym.control.ranges import (
    INPUT_RANGES,
    STATE_FIELDS,
    STATE_RANGES,
    TICK_INPUT_RANGES,
    TICK_RANGES,
    check_range,
)
from hic_sym.control.shaping import (
    K_Z_FLOOR,
    force_integral_expr,
    soft_start_expr,
    ticks_on_next_expr,
)
from hic_sym.control.supervisor import (
    damping_cap_expr,
    force_filter_expr,
    limit_brake_expr,
    momentum_observer_expr,
    plausibility_expr,
    reference_governor_expr,
    watchdog_expr,
)
from hic_sym.control.tank import (
    TANK_NAMES,
    TankLink,
    TankParams,
    rate_limit_draw_expr,
    tank_budget_expr,
    tank_inputs_expr,
    tank_scaling_expr,
    tank_update_expr,
)
from hic_sym.layout import Layout

__all__ = ["FAULT_STALE_SENSOR", "FAULT_RATE_LIMITED", "FAULT_OVER_SPEED",
           "FAULT_REFERENCE_GOVERNED", "FAULT_JOINT_IMPLAUSIBLE", "FAULT_UNEXPLAINED_TORQUE",
           "FAULT_TANK_OVERDRAWN", "TICK_FAULT_BITS", "TICK_PARAMS",
           "TICK_DEFAULTS", "TICK_INPUTS", "TICK_OUTPUTS", "state_size", "state_layout",
           "state_index", "reset_state", "build_tick", "torque_output_expr", "check_tick_params"]

TICK_PARAMS = ("dt", "f_c", "dtau_max", "k_stale", "v_max", "v_ref_max", "q_tol", "t_soft",
               "F_axes_only", "K_I", "F_i_max", "K_O", "r_max", "r_rel")
TICK_DEFAULTS = {"dt": 1e-3, "f_c": 100.0, "dtau_max": 1000.0, "k_stale": 10.0, "v_max": 0.5,
                 "v_ref_max": 0.25, "q_tol": 0.005, "t_soft": 0.0, "F_axes_only": 0.0, "K_I": 0.0,
                 "F_i_max": 10.0, "K_O": 50.0, "r_max": 3.0, "r_rel": 0.3}
DEFAULT_STEP = TICK_DEFAULTS["v_ref_max"] * TICK_DEFAULTS["dt"]
"""The governor's step (m) where a tick parameter is invalid (the tick latches): the defaults'."""
TICK_INPUTS = CONTROLLER_INPUTS + TICK_PARAMS + TANK_NAMES + ("F_seq", "reset", "xs")
TICK_OUTPUTS = CONTROLLER_OUTPUTS + ("latched", "F_f", "xs_next")


def state_size(n: int) -> int:
    """Entries of the tick's state ``xs`` for an n-joint arm (``ranges.STATE_FIELDS``)."""
    return state_layout(n).size


def state_layout(n: int) -> Layout:
    """The fields of ``xs``, in order (``ranges.STATE_FIELDS``)."""
    sizes = {"F_f": 2, "tau_prev": n, "x_g": 2, "q_pred": n, "e_q": n, "F_i": 2, "p_hat": n}
    return Layout.of(**{name: sizes.get(name, 1) for name in STATE_FIELDS})


def state_index(n: int, name: str) -> int:
    """The position of field ``name`` (its first entry) in ``xs``."""
    return state_layout(n).index(name)


def reset_state(n: int) -> list[float]:
    """The state a corrupted ``xs`` is replaced by (SR-7): zeros, latched, and the reset seen as
    held high, so that only a new rising edge clears it."""
    return [1.0 if k in ("latch", "reset_prev") else 0.0
            for k, size in state_layout(n).fields for _ in range(size)]


def build_tick(params: ArmParams | None = None, gains: ControllerGains | None = None,
               name: str = "hic_tick", tank: bool = True, shaping: bool = True) -> ca.Function:
    """``hic_tick(controller inputs..., TICK_PARAMS..., TANK_NAMES..., F_seq, reset, xs) ->
    controller outputs..., latched, F_f, xs_next`` (the module's docstring, docs/safety.md).
    ``tank=False``: the law without the tank's link (E_t held; the same inputs and state), which
    ``tank`` = 0 is held to bitwise; ``shaping=False`` without SR-14 to SR-16 (F_d, the filtered
    force and K_z as they are; F_i 0), which their defaults are held to bitwise."""
    params = ArmParams.paper() if params is None else params
    gains = ControllerGains.for_arm(params) if gains is None else gains
    n, model = params.n, ArmModel(params)
    st, g = state_symbols(n), gain_symbols(n)
    tp, tk = ({k: ca.SX.sym(k) for k in names} for names in (TICK_PARAMS, TANK_NAMES))
    F_seq, reset, xs = ca.SX.sym("F_seq"), ca.SX.sym("reset"), ca.SX.sym("xs", state_size(n))
    state_ok, v = _read_state(xs, n)
    F_f_prev, tau_prev = v["F_f"], v["tau_prev"]
    latch, seq_prev, stale_count, started, reset_prev = (v[k] for k in STATE_FIELDS[3:8])
    dt, f_c, dtau_max, k_stale = tp["dt"], tp["f_c"], tp["dtau_max"], tp["k_stale"]

    # SR-5, SR-6: tick parameters, F_seq and reset in their ranges (the one table)
    tick_in = ranges_ok_expr(TICK_RANGES, tp)
    tick_ok = all_ok(tick_in) * (f_c < 0.5 / dt)
    tank_ok, tank_p, E_prev = tank_inputs_expr(tk, v["E_t"], started)
    # the tank's draw capped to what it holds above E_t_min over the tick (tank_budget_expr)
    link = TankLink(tank_scaling_expr(E_prev, tank_p), tank_budget_expr(E_prev, tank_p, dt),
                    tank_p[0]) if tank else None
    seq_ok, reset_ok = ranges_ok_expr(TICK_INPUT_RANGES, {"F_seq": F_seq, "reset": reset}).values()
    advanced, stale_next, stale = watchdog_expr(F_seq, seq_prev, stale_count, started, seq_ok,
                                                k_stale, tick_in["k_stale"])
    F_f, F_in, F_raw = force_filter_expr(st["F_e"], F_f_prev, started, tick_ok, dt, f_c)
    # SR-14 to SR-16 (ticks_on, F_i read from xs as it is: invalid, the tick latches; 0 after it)
    raw = state_layout(n).split(xs)
    ticks_on, F_fb, F_law, K_z, F_i = _shaped(tp, g, st["F_d"], F_in, raw, shaping)
    # SR-12: the reference governor (x_d into the reach, at most v_ref_max), from the last x_g
    ref_ok = all_ok(ranges_ok_expr({k: INPUT_RANGES[k] for k in ("x_d", "dx_d", "ddx_d")}, st))
    x_g, dx_g, ddx_g, governed = reference_governor_expr(
        params, st["x_d"], st["dx_d"], st["ddx_d"], v["x_g"], model.fk(st["q"]),
        started * (1 - latch), tp["v_ref_max"], dt, tick_ok, DEFAULT_STEP)
    # SR-13: q against dq (a frozen or jumping sensor); implausible, the safe torque damps no rate
    joints_ok = all_ok(ranges_ok_expr({k: INPUT_RANGES[k] for k in ("q", "dq")}, st))
    q_pred, e_q, implausible = plausibility_expr(
        st["q"], st["dq"], v["q_pred"], v["e_q"], started, joints_ok, dt, tick_in["dt"],
        tp["q_tol"], tick_in["q_tol"], TICK_DEFAULTS["dt"])
    # SR-17: the momentum observer (restarted on the first tick and after a latch)
    p_hat, _, collided = momentum_observer_expr(model, st, tau_prev, F_raw, v["p_hat"],
                                                started * (1 - latch) * joints_ok, tp)
    dt_safe = ca.if_else(tick_in["dt"], dt, TICK_DEFAULTS["dt"])  # SR-3, SR-19: the safe torque's
    layer = safety_layer_expr(
        model, LawInputs(st["q"], st["dq"], x_g, dx_g, ddx_g, st["F_d"], F_fb, g, F_law=F_law,
                         K_z=K_z), fallback=gains, tank=link, F_raw=F_raw,
        dq_safe=ca.if_else(implausible, ca.DM.zeros(n), st["dq"]),
        D_cap=(D_cap := damping_cap_expr(params, dt_safe)), tau_limit=lambda D: limit_brake_expr(
            params, g, st["q"], st["dq"], D, D_cap, 1 - implausible))
    # SR-11: the hand faster than v_max latches (its speed from the valid state, J(q) dq)
    over_speed = tick_in["v_max"] * joints_ok * (ca.sumsqr(layer.shown.dx)
                                                 > tp["v_max"] * tp["v_max"])
    # SR-3, SR-4: any invalid input latches at once; the latch clears only on a rising edge of reset
    # (0 -> 1) on a tick whose inputs are all valid; a reset held high clears nothing more (ref_ok:
    # the raw reference valid; the law sees the governor's, which an invalid one never reaches)
    valid_now = (layer.ok * tick_ok * tank_ok * state_ok * seq_ok * reset_ok * ref_ok * (1 - stale)
                 * (1 - over_speed) * (1 - implausible) * (1 - collided))
    rising = reset_ok * (reset == 1) * (reset_prev == 0)
    # SR-18: the tank pays for the torque the rate limit holds beyond the law's, or the tick latches
    draw = rate_limit_draw_expr(layer, link, E_prev, tank_p, st["dq"]) if tank else None
    tau, latched, fault_out, P_lag = _limited_torque(
        layer, tau_prev, dtau_max * dt, valid_now, latch * (1 - rising),
        Flags(stale, over_speed, governed, ref_ok, implausible, collided), draw)
    seq_next = ca.if_else(advanced + seq_ok * (1 - started) > 0, F_seq, seq_prev)  # or the first
    reset_next = ca.if_else(reset_ok, reset, 1)  # an invalid reset counts as held high
    E_next = (tank_update_expr(layer, link, E_prev, tank_p, dt, latched, tank_ok, P_lag) if tank
              else ca.if_else(tank_ok, E_prev, 0))  # once a tick (latched: nothing delivered)
    x_g_next = ca.if_else(ref_ok, x_g, v["x_g"])  # an invalid reference: the governor's kept
    # every entry finite by construction, for every input (SR-1; the property and exhaustive tests
    # check it): F_f a convex step between valid readings, or kept; tau the limited candidate or the
    # safe torque (torque_output_expr); E_t clipped (fmin and fmax drop a NaN); the counters and
    # flags whole numbers; x_g projected or kept; q_pred from a valid q and dq with a finite step,
    # or kept; e_q clipped; ticks_on counted to its cap; F_i clipped (or 0, and 0 after a reset
    # edge). (A state that is not: SR-7's reset state on the next tick.)
    xs_next = ca.vertcat(F_f, tau, E_next, latched, seq_next, stale_next, 1, reset_next, x_g_next,
                         q_pred, e_q, ticks_on_next_expr(ticks_on, 1 - latched),
                         ca.if_else(latched, ca.DM.zeros(2), F_i) * (1 - rising), p_hat)
    outs = [tau, *layer.shown.outputs(fault_out)[1:], latched, F_f, xs_next]  # the law's but tau
    return _tick_function(name, [st[k] for k in STATE_NAMES] + [g[k] for k in GAIN_NAMES]
                          + [tp[k] for k in TICK_PARAMS] + [tk[k] for k in TANK_NAMES]
                          + [F_seq, reset, xs], outs, gains)


def _shaped(tp: dict, g: dict, F_d, F_in, raw: dict, shaping: bool = True):
    """SR-14 to SR-16 (``control.shaping``): (ticks_on, the force the law feeds back, the desired
    force it pursues, its K_z, the force integral) on this tick, from the state's ticks_on and F_i
    (``raw``: xs's fields as read; 0 in the zero and the reset state). Off (the defaults), the
    law's inputs are F_in, F_d and K_z times exactly 1 and the integral 0 (from the zero state);
    ``shaping`` False: F_in, None (F_d), None (K_z), 0 (``build_tick``)."""
    ticks_on = raw["ticks_on"]
    if not shaping:
        return ticks_on, F_in, None, None, ca.DM.zeros(2)
    soft = soft_start_expr(ticks_on, tp["dt"], tp["t_soft"])
    F_fb = F_in - tp["F_axes_only"] * (g["S"] * F_in)  # (minus exactly 0 where F_axes_only = 0)
    # the force error the law sees, F_fb - F_soft = soft (F_fb - F_d): 0 at the start whatever the
    # hand presses (a restart in contact after a latch does not pull it off the wall), in full
    # from the ramp's end (F_d * 1 + F_fb * 0 = F_d)
    F_soft = F_d * soft + F_fb * (1 - soft)
    F_i = force_integral_expr(raw["F_i"], F_soft, F_in, g["S"], tp["dt"], tp["K_I"], tp["F_i_max"])
    # K_z (1e-3 + 0.999 s): 1e-3 + 0.999 is exactly 1 in double and in float (both round to it)
    return ticks_on, F_fb, F_soft + F_i, g["K_z"] * (K_Z_FLOOR + (1 - K_Z_FLOOR) * soft), F_i


def _tick_function(name: str, ins: list, outs: list, gains: ControllerGains) -> ca.Function:
    """The tick's Function: its named inputs (``TICK_INPUTS``) and outputs, the defaults of its
    inputs (zeros for the state and the references, the arm's gains, the tick's and the tank's
    defaults)."""
    defaults = ([0.0] * len(STATE_NAMES) + [scalar_default(gains, k) for k in GAIN_NAMES]
                + [TICK_DEFAULTS[k] for k in TICK_PARAMS] + TankParams().vector() + [0.0, 0.0, 0.0])
    return ca.Function(name, ins, outs, list(TICK_INPUTS), list(TICK_OUTPUTS),
                       {"default_in": defaults, "cse": True})


@dataclass(frozen=True)
class Flags:
    """The tick's own conditions on this tick, each 0 or 1 (SX): the force reading stale, the hand
    over v_max, the reference governed (reported only where the raw reference is valid, ``ref_ok``),
    the joint sensor implausible, an external torque the observer cannot explain."""

    stale: ca.SX
    over_speed: ca.SX
    governed: ca.SX
    ref_ok: ca.SX
    implausible: ca.SX
    collided: ca.SX


def _limited_torque(layer, tau_prev, step, valid_now, still_latched, flags: Flags, draw=None):
    """(tau, latched, fault bits, P_lag): the law's torque rate-limited by ``step`` (N m a tick),
    the safe torque where the tick is not valid now, stays latched, or the tank cannot pay for
    the rate limit's lag (``draw``: (beta, dtau, tau_prev) -> (P_lag, overdrawn),
    ``tank.rate_limit_draw_expr``; None: no tank, P_lag 0), and the tick's fault bits."""
    stale, over_speed, governed, ref_ok, implausible = (flags.stale, flags.over_speed,
                                                        flags.governed, flags.ref_ok,
                                                        flags.implausible)
    # rate limit on the law's torque, direction of the change kept (from 0 at the first tick: the
    # torque ramps up); the limit holds after it, direction kept (tau_prev may exceed a lowered
    # tau_max)
    tau_max = layer.tau_max
    dtau = layer.tau_law - tau_prev
    beta = ca.fmin(1, step / ca.fmax(ca.mmax(ca.fabs(dtau)), 1e-30))
    tau_rl = tau_prev + beta * dtau
    # SR-1: the last guard stands before the limit (fmin/fmax drop a NaN): a non-finite torque
    # latches
    held = (1 - valid_now) + still_latched > 0
    # SR-18, judged where the law runs
    P_lag, overdrawn = draw(beta, dtau, tau_prev) if draw is not None else (0, 0)
    overdrawn = overdrawn * (1 - held)
    tau, latched, clipped = torque_output_expr(tau_rl, layer.tau_safe, tau_max, held + overdrawn)
    # SR-3: latched, the safe torque is commanded on this tick: no rate limit delays it
    saturated = ca.if_else(latched, layer.over_safe > 1, (layer.over_law > 1) + clipped > 0)
    # SR-8: bit 64 only where the limit changed the torque (beta < 1 alone would report a change
    # below the torque's resolution, or none at all: dtau = 0 against the 1e-30 floor; a NaN
    # compares unequal, but a tick with one latches, where the bit is not reported)
    rate_limited = (beta < 1) * (ca.sum1(tau_rl != layer.tau_law) > 0)
    fault_out = (latched + FAULT_TORQUE_SATURATED * saturated + layer.observed
                 + FAULT_RATE_LIMITED * rate_limited * (1 - latched) + FAULT_STALE_SENSOR * stale
                 + FAULT_OVER_SPEED * over_speed + FAULT_REFERENCE_GOVERNED * governed * ref_ok
                 + FAULT_JOINT_IMPLAUSIBLE * implausible
                 + FAULT_UNEXPLAINED_TORQUE * flags.collided + FAULT_TANK_OVERDRAWN * overdrawn)
    return tau, latched, fault_out, P_lag


def _read_state(xs, n: int):
    """SR-7: (state_ok, the state's fields by name): every entry of ``xs`` in its range, else the
    fields are the reset state's (latched)."""
    layout = state_layout(n)
    state_ok = all_ok(ranges_ok_expr(STATE_RANGES, layout.split(xs)))
    xs_s = ca.if_else(state_ok, xs, ca.DM(reset_state(n)))
    return state_ok, layout.split(xs_s)


def torque_output_expr(tau_candidate, tau_safe, tau_max, held):
    """The tick's last stage (SR-1, SR-2, SR-3): the safe torque when ``held`` or when the candidate
    is not finite (checked first: a clip or a scaling would hide a NaN, fmax and fmin drop it), else
    the candidate scaled into the limit, direction kept: (tau, latched, limited), ``limited`` 1
    where the scaling acted."""
    latched = (held + (1 - finite_expr(tau_candidate))) > 0
    scaled, over = scale_to_limit(tau_candidate, tau_max)
    return ca.if_else(latched, tau_safe, scaled), latched, over > 1


def check_tick_params(dt: float, f_c: float, dtau_max: float, k_stale: float,
                      **others: float) -> dict:
    """The tick parameters as floats, or ValueError naming the first invalid one: the table
    ``ranges.TICK_RANGES`` and f_c < 0.5 / dt, the decision the generated C makes (SR-5).

    Parameters
    ----------
    dt : float
        Tick period (s).
    f_c : float
        Force filter cutoff (Hz), below 1 / (2 dt).
    dtau_max : float
        Torque-rate limit (N m/s).
    k_stale : float
        Watchdog window (ticks, a whole number).
    **others : float
        The others of ``TICK_PARAMS`` by name (``TICK_DEFAULTS`` where not given): v_max (m/s,
        SR-11), v_ref_max (m/s, SR-12), q_tol (rad, SR-13), t_soft (s, SR-14), F_axes_only (0 or
        1, SR-15), K_I (1/s) and F_i_max (N, SR-16), K_O (1/s) and r_max (N m, SR-17); another
        name is a ValueError."""
    unknown = sorted(set(others) - set(TICK_PARAMS))
    if unknown:
        raise ValueError(f"{unknown[0]!r} is not a tick parameter ({', '.join(TICK_PARAMS)})")
    given = {**TICK_DEFAULTS, **others, "dt": dt, "f_c": f_c, "dtau_max": dtau_max,
             "k_stale": k_stale}
    vals = {k: check_range(k, TICK_RANGES[k], given[k]) for k in TICK_PARAMS}
    if not vals["f_c"] < 0.5 / vals["dt"]:
        raise ValueError(
            f"f_c must be below 1 / (2 dt) = {0.5 / vals['dt']:g} Hz (Nyquist), got {f_c!r}")
    return vals
