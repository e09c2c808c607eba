"""The device controller: ``hic_tick``, one control tick with its state explicit, and ``Device``,
which owns that state and calls the compiled tick.

``hic_tick`` is the law of ``hic_controller`` (same inputs, same safety layer) with what a controller
on a real arm keeps from one tick to the next, in an explicit state vector ``xs`` (in and out, no
hidden globals):

- a first-order low-pass filter on the measured force, F_f += a (F_e - F_f), a = dt / (dt + 1/(2 pi f_c)),
  started at the first reading; the law sees F_f;
- a torque-rate limit: the change of the law's torque vector from the last tick is scaled down
  (direction kept) to at most ``dtau_max`` dt per joint (from 0 at the first tick: the torque ramps
  up), fault bit 64 when it acts; the per-joint torque limit holds after it;
- fault latching (docs/safety.md, SR-3 and SR-4): an invalid input (a state or reference not finite,
  a gain, tick parameter, ``F_seq``, ``reset`` or state entry outside its range in ``hic_sym.ranges``),
  a non-finite law result or a stale force sensor latches, and the torque is the safe torque
  G(q) - D_safe dq **on that very tick** (the rate limit never delays it), scaled into tau_max; the
  latch clears only on a rising edge of ``reset`` (0 on the last tick, 1 now) on a tick whose inputs
  are all valid;
- a stale-sensor watchdog (SR-6): ``F_seq`` is the sensor's counter modulo 2^16 (0..65535); a reading
  whose counter has not changed for ``k_stale`` ticks is a fault (bit 32);
- a corrupted state ``xs`` (an entry outside its range) is replaced by the reset state, latched (SR-7).

Tick parameters are valid in the ranges of ``ranges.TICK_RANGES`` with f_c < 1 / (2 dt) (Nyquist).

Defaults, from notebook 05 and the paper's runs: ``f_c`` = 100 Hz, the lowest cutoff of those tried
(30, 50, 100, 150, 200 Hz) whose noise-free HIC run stays within 3 mm RMS of the unfiltered one
(26.5 mm against 23.6 mm with the paper's gains); a lower cutoff delays the inner loop's
cancellation of the wall's force (tau contains J^T F_f) and destabilises the contact: at 30 Hz the arm
winds round by 340 deg. It cuts white sensor noise at 1 kHz by sqrt(100 / 500) = 0.45 in RMS.
``dtau_max`` = 1000 N m/s (libfranka's limit, 1 N m a tick at 1 kHz), eight times the fastest
torque change of the paper's four scenarios (124 N m/s, at first contact); ``k_stale`` = 10 ticks
(10 ms at 1 kHz); ``dt`` = 1 ms.

State layout (``xs``, 2 + n + 5 entries, ``ranges.STATE_FIELDS``): F_f (2), tau_prev (n), latch,
seq_prev, stale_count, started, reset_prev.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .controller import (
    CONTROLLER_INPUTS,
    CONTROLLER_OUTPUTS,
    FAULT_TORQUE_SATURATED,
    GAIN_NAMES,
    STATE_NAMES,
    finite_expr,
    gain_symbols,
    ranges_ok_expr,
    safety_layer_expr,
    scalar_default,
    scale_to_limit,
    state_symbols,
)
from .model import ArmModel
from .params import ArmParams, ControllerGains
from .ranges import INPUT_RANGES, SEQ_MODULUS, STATE_FIELDS, STATE_RANGES, TICK_INPUT_RANGES, TICK_RANGES, check_range

__all__ = ["build_tick", "TICK_INPUTS", "TICK_OUTPUTS", "TICK_DEFAULTS", "FAULT_STALE_SENSOR", "FAULT_RATE_LIMITED",
           "state_size", "state_layout", "state_index", "reset_state", "torque_output_expr", "Device", "to_float32",
           "check_tick_params"]

FAULT_STALE_SENSOR = 32
FAULT_RATE_LIMITED = 64
TICK_PARAMS = ("dt", "f_c", "dtau_max", "k_stale")
TICK_DEFAULTS = {"dt": 1e-3, "f_c": 100.0, "dtau_max": 1000.0, "k_stale": 10.0}
TICK_INPUTS = CONTROLLER_INPUTS + TICK_PARAMS + ("F_seq", "reset", "xs")
TICK_OUTPUTS = CONTROLLER_OUTPUTS + ("latched", "F_f", "xs_next")


def state_size(n: int) -> int:
    """Entries of the tick's state ``xs`` for an n-joint arm (``ranges.STATE_FIELDS``)."""
    return sum(state_layout(n).values())


def state_layout(n: int) -> dict[str, int]:
    """The entries of each field of ``xs``, in order."""
    return {name: {"F_f": 2, "tau_prev": n}.get(name, 1) for name in STATE_FIELDS}


def state_index(n: int, name: str) -> int:
    """The position of field ``name`` (its first entry) in ``xs``."""
    layout = state_layout(n)
    return sum(layout[k] for k in STATE_FIELDS[:STATE_FIELDS.index(name)])


def reset_state(n: int) -> list[float]:
    """The state a corrupted ``xs`` is replaced by (SR-7): zeros, latched, and the reset seen as held
    high, so that only a new rising edge clears it."""
    return [1.0 if k in ("latch", "reset_prev") else 0.0 for k, size in state_layout(n).items() for _ in range(size)]


def _product(values) -> ca.SX:
    out = 1
    for v in values:
        out = out * v
    return out


def build_tick(params: ArmParams | None = None, gains: ControllerGains | None = None, name: str = "hic_tick") -> ca.Function:
    """``hic_tick(controller inputs..., dt, f_c, dtau_max, k_stale, F_seq, reset, xs) -> controller
    outputs..., latched, F_f, xs_next`` (see the module's docstring and docs/safety.md)."""
    params = ArmParams.paper() if params is None else params
    gains = ControllerGains.paper(params.n) if gains is None else gains
    n = params.n
    model = ArmModel(params)
    st = state_symbols(n)
    g = gain_symbols(n)
    tp = {k: ca.SX.sym(k) for k in TICK_PARAMS}
    F_seq, reset, xs = ca.SX.sym("F_seq"), ca.SX.sym("reset"), ca.SX.sym("xs", state_size(n))
    layout = state_layout(n)
    split = np.cumsum([0] + list(layout.values())).tolist()
    parts = {k: xs[a:b] for k, a, b in zip(STATE_FIELDS, split[:-1], split[1:])}
    # SR-7: every entry of the state in its range, else the reset state (latched)
    state_ok = _product(ranges_ok_expr(STATE_RANGES, parts).values())
    xs_s = ca.if_else(state_ok, xs, ca.DM(reset_state(n)))
    v = {k: xs_s[a:b] for k, a, b in zip(STATE_FIELDS, split[:-1], split[1:])}
    F_f_prev, tau_prev = v["F_f"], v["tau_prev"]
    latch, seq_prev, stale_count, started, reset_prev = (v[k] for k in STATE_FIELDS[2:])
    dt, f_c, dtau_max, k_stale = tp["dt"], tp["f_c"], tp["dtau_max"], tp["k_stale"]

    # SR-5, SR-6: tick parameters, F_seq and reset in their ranges (the one table)
    tick_in = ranges_ok_expr(TICK_RANGES, tp)
    in_k = tick_in["k_stale"]
    tick_ok = _product(tick_in.values()) * (f_c < 0.5 / dt)
    in_ok = ranges_ok_expr(TICK_INPUT_RANGES, {"F_seq": F_seq, "reset": reset})
    seq_ok, reset_ok = in_ok["F_seq"], in_ok["reset"]
    # SR-6: the watchdog; an advance is a new value of the counter (a non-zero difference modulo
    # 2^16: both are whole numbers in 0..65535); an invalid F_seq is no new reading
    advanced = seq_ok * (F_seq != seq_prev)
    stale_next = ca.if_else(started * (1 - advanced), ca.fmin(stale_count + 1, SEQ_MODULUS - 1), 0)
    stale = (stale_next >= k_stale) * in_k  # (an invalid k_stale is a fault of its own, not a stale sensor)
    # low-pass filter; a non-finite reading (or state) leaves the filter where it was
    a = ca.if_else(tick_ok, dt / (dt + 1 / (2 * math.pi * ca.if_else(f_c > 0, f_c, 1))), 1)
    F_ok = _product(ranges_ok_expr({"F_e": INPUT_RANGES["F_e"]}, st).values())
    F_f = ca.if_else(started, F_f_prev + a * (st["F_e"] - F_f_prev), st["F_e"])
    F_f = ca.if_else(F_ok, F_f, F_f_prev)
    # the law, on the filtered force (its safety layer screens the filter output too)
    F_in = ca.if_else(F_ok, F_f, st["F_e"])  # an invalid reading reaches the law, which flags it
    layer = safety_layer_expr(model, st["q"], st["dq"], st["x_d"], st["dx_d"], st["ddx_d"], st["F_d"], F_in, g,
                              fallback=gains)
    # SR-3, SR-4: any invalid input latches at once; the latch clears only on a rising edge of
    # reset (0 -> 1) on a tick whose inputs are all valid; a reset held high clears nothing more
    valid_now = layer.ok * tick_ok * state_ok * seq_ok * reset_ok * (1 - stale)
    rising = reset_ok * (reset == 1) * (reset_prev == 0)
    # rate limit on the law's torque, direction of the change kept (from 0 at the first tick: the
    # torque ramps up); the limit holds after it, direction kept (tau_prev may exceed a lowered tau_max)
    tau_max = layer.tau_max
    dtau = layer.tau_law - tau_prev
    beta = ca.fmin(1, dtau_max * dt / ca.fmax(ca.mmax(ca.fabs(dtau)), 1e-30))
    tau_rl = tau_prev + beta * dtau
    # SR-1: the last guard stands before the clip (fmax drops a NaN): a non-finite torque latches
    held = (1 - valid_now) + latch * (1 - rising) > 0
    tau, latched, clipped = torque_output_expr(tau_rl, layer.tau_safe, tau_max, held)
    # SR-3: latched, the safe torque is commanded on this tick: no rate limit delays it
    saturated = ca.if_else(latched, layer.alpha_safe < 1, (layer.alpha_law < 1) + clipped > 0)
    fault_out = (latched + FAULT_TORQUE_SATURATED * saturated + layer.observed
                 + FAULT_RATE_LIMITED * (beta < 1) * (1 - latched) + FAULT_STALE_SENSOR * stale)
    seq_next = ca.if_else(seq_ok, F_seq, seq_prev)
    reset_next = ca.if_else(reset_ok, reset, 1)  # an invalid reset counts as held high
    xs_next = ca.vertcat(F_f, tau, latched, seq_next, stale_next, 1, reset_next)
    xs_next = ca.if_else(finite_expr(xs_next), xs_next, ca.DM(reset_state(n)))
    ins = [st[k] for k in STATE_NAMES] + [g[k] for k in GAIN_NAMES] + [tp[k] for k in TICK_PARAMS] + [F_seq, reset, xs]
    defaults = ([0.0] * len(STATE_NAMES) + [scalar_default(gains, k) for k in GAIN_NAMES]
                + [TICK_DEFAULTS[k] for k in TICK_PARAMS] + [0.0, 0.0, 0.0])
    outs = [tau, layer.ddq_cmd, layer.x, layer.dx, layer.Phi, layer.z, fault_out, layer.w, latched, F_f, xs_next]
    return ca.Function(name, ins, outs, list(TICK_INPUTS), list(TICK_OUTPUTS), {"default_in": defaults, "cse": True})


def torque_output_expr(tau_candidate, tau_safe, tau_max, held):
    """The tick's last stage (SR-1, SR-2, SR-3): the safe torque when ``held`` or when the candidate is
    not finite (checked first: a clip or a scaling would hide a NaN, fmax and fmin drop it), else the
    candidate scaled into the limit, direction kept: (tau, latched, limited), ``limited`` 1 where the
    scaling acted."""
    latched = (held + (1 - finite_expr(tau_candidate))) > 0
    scaled, alpha = scale_to_limit(tau_candidate, tau_max)
    return ca.if_else(latched, tau_safe, scaled), latched, alpha < 1


def check_tick_params(dt: float, f_c: float, dtau_max: float, k_stale: float) -> dict:
    """The tick parameters as floats, or ValueError naming the first invalid one: the table
    ``ranges.TICK_RANGES`` and f_c < 0.5 / dt, the decision the generated C makes (SR-5)."""
    vals = {k: check_range(k, TICK_RANGES[k], v) for k, v in (("dt", dt), ("f_c", f_c), ("dtau_max", dtau_max),
                                                              ("k_stale", k_stale))}
    if not vals["f_c"] < 0.5 / vals["dt"]:
        raise ValueError(f"f_c must be below 1 / (2 dt) = {0.5 / vals['dt']:g} Hz (Nyquist), got {f_c!r}")
    return vals


@dataclass
class Device:
    """A controller tick as a device runs it: owns the state, calls the compiled ``hic_tick`` through
    ``runtime.CFunction``. ``tick(q=..., dq=..., x_d=..., F_e=..., F_seq=...)`` returns the outputs
    (copies); gains and references not given keep their values (the paper's gains at the start)."""

    dt: float = TICK_DEFAULTS["dt"]
    f_c: float = TICK_DEFAULTS["f_c"]
    dtau_max: float = TICK_DEFAULTS["dtau_max"]
    k_stale: float = TICK_DEFAULTS["k_stale"]

    def __post_init__(self) -> None:
        from .api import c_function

        vals = check_tick_params(self.dt, self.f_c, self.dtau_max, self.k_stale)
        self._fn = c_function("hic_tick")
        self._fn(**vals)
        self.state = np.zeros(self._fn.inputs["xs"].size)

    def set(self, **inputs) -> None:
        """Set inputs (gains, references) for the following ticks; tick parameters are checked."""
        tp = {k: inputs.pop(k) for k in TICK_PARAMS if k in inputs}
        if tp:
            vals = check_tick_params(**{k: tp.get(k, getattr(self, k)) for k in TICK_PARAMS})
            for k, v in vals.items():
                setattr(self, k, v)
            self._fn(**vals)
        self._fn.set(**inputs)

    def tick(self, reset: bool = False, **inputs) -> dict:
        """One tick. ``reset`` is the operator's reset line: the latch clears on its rising edge
        (False on the last tick, True now) on a tick whose inputs are all valid. ``F_seq`` is the
        force reading's counter; a whole number is taken modulo 2^16, as the tick expects."""
        seq = np.asarray(inputs.get("F_seq", np.nan), dtype=float).ravel()
        if seq.size == 1 and np.isfinite(seq[0]) and seq[0] == np.floor(seq[0]):
            inputs["F_seq"] = float(int(seq[0]) % SEQ_MODULUS)
        self.set(**inputs)
        out = self._fn(copy=True, xs=self.state, reset=float(reset))
        self.state = out["xs_next"].copy()
        return out

    @property
    def latched(self) -> bool:
        """The latch, as the state holds it after the last tick."""
        return bool(self.state[state_index(self._fn.inputs["q"].size, "latch")])


def to_float32(src: str) -> str:
    """A generated double source rewritten for ``casadi_real`` = float with no hidden double:
    literals get the ``f`` suffix (those beyond float's range become FLT_MAX or FLT_MIN), and the
    math functions their float versions (sinf, cosf, sqrtf, fabsf, fminf, fmaxf, floorf)."""
    import re

    flt_max, flt_min = 3.4028234663852886e38, 1.1754943508222875e-38

    def lit(m):
        v = float(m.group(0))
        if abs(v) > flt_max:
            return "3.40282347e+38f"
        if 0 < abs(v) < flt_min:
            return "1.17549435e-38f"
        return m.group(0) + "f"

    src = src.replace("#define casadi_real double", "#define casadi_real float")
    src = re.sub(r"(?<![\w.])(\d+\.\d*(?:[eE][+-]?\d+)?|\d+[eE][+-]?\d+)(?![\w.])", lit, src)
    for fn in ("sin", "cos", "sqrt", "fabs", "fmin", "fmax", "floor", "tan", "exp", "log", "pow", "atan2"):
        src = re.sub(rf"(?<![\w]){fn}\(", f"{fn}f(", src)
    return src


def run(scenario="hic", jla: bool = True, dt: float | None = None, f_c: float = TICK_DEFAULTS["f_c"],
        dtau_max: float = TICK_DEFAULTS["dtau_max"], k_stale: float = TICK_DEFAULTS["k_stale"],
        raise_on_divergence: bool = True, **overrides):
    """The closed loop with the device controller: ``hic_tick`` once per step of h (= dt), its torque
    held over the step (zero-order hold) on the plant's RK4 step (``hic_plant_step``), the sensor
    (``hic_plant_sense``)
    reading the wall's force at the step's start plus ``F_noise[k]`` (and a one-step delay with
    ``F_delay``), its counter advancing every tick. Returns a ``SimResult`` (backend "device"),
    raising ``SimulationError`` on divergence as ``simulate`` does; ``simulate(..., sampling="tick",
    f_c=..., dtau_max=...)`` calls this."""
    from . import api
    from .api import c_function
    from .trajectories import reference_expr

    run_ = api.prepare(scenario, jla, overrides)
    h = float(run_.args["h"][0])
    dt = h if dt is None else dt
    if abs(dt - h) > 1e-12 * h:
        raise ValueError(f"dt must equal the step h = {h:g} s (one tick a step), got {dt!r}")
    dev = Device(dt=dt, f_c=f_c, dtau_max=dtau_max, k_stale=k_stale)
    dev.set(**{k: run_.args[k] for k in GAIN_NAMES})
    sense, plant = c_function("hic_plant_sense", run_.config), c_function("hic_plant_step", run_.config)
    wall, ref = run_.args["wall"], run_.args["ref"]
    sense.set(wall=wall)
    plant.set(wall=wall, h=h)
    N, n = run_.N, run_.ctrl.n
    s = np.array(run_.args["s0"], dtype=float)
    noise, delay = run_.args["noise"], float(run_.args["F_delay"][0])
    S = np.zeros((N + 1, 2 * n))
    logs = {k: np.zeros((N + 1, d)) for k, d in (("x", 2), ("x_d", 2), ("F_e", 2), ("F_d", 2), ("tau", n))}
    Phi, z, fault, E = (np.zeros(N + 1) for _ in range(4))
    F_prev = None
    r_sym, t_sym = ca.SX.sym("ref", len(ref)), ca.SX.sym("t")
    ref_fn = ca.Function("ref", [r_sym, t_sym], list(reference_expr(r_sym, t_sym))).map(N + 1)
    refs = [np.asarray(v, dtype=float).T for v in ref_fn(ref, h * np.arange(N + 1)[None, :])]  # (N+1, 2) each
    for k in range(N + 1):
        x_d, dx_d, ddx_d, F_d = (v[k] for v in refs)
        pl = sense(s=s)
        F_e, x, E[k] = pl["F_e"].copy(), pl["x"].copy(), float(pl["E"][0])
        F_prev = F_e if F_prev is None else F_prev
        reading = (1 - delay) * F_e + delay * F_prev + (noise[k] if k < N else 0.0)
        out = dev.tick(q=s[:n], dq=s[n:], x_d=x_d, dx_d=dx_d, ddx_d=ddx_d, F_d=F_d, F_e=reading, F_seq=k + 1)
        S[k] = s
        for key, v in (("x", x), ("x_d", x_d), ("F_e", F_e), ("F_d", F_d), ("tau", out["tau"])):
            logs[key][k] = v
        Phi[k], z[k], fault[k] = out["Phi"][0], out["z"][0], out["fault"][0]
        F_prev = F_e
        if k < N:
            s = plant(s=s, tau=out["tau"])["s_next"].copy()
    out = {"s": S, **logs, "Phi": Phi[:, None], "z": z[:, None], "fault": fault[:, None], "E": E[:, None]}
    return api.finish(run_, out, "device", raise_on_divergence=raise_on_divergence)


REPLAY_FIELDS = (("q", 3), ("dq", 3), ("x_d", 2), ("dx_d", 2), ("ddx_d", 2), ("F_d", 2), ("F_e", 2), ("F_seq", 1),
                 ("reset", 1), ("f_c", 1))
REPLAY_CONTACT_TICKS = 200


def _field(name: str, j: int = 0) -> int:
    """The column of entry j of ``name`` in a replay row."""
    pos = 0
    for key, size in REPLAY_FIELDS:
        if key == name:
            return pos + j
        pos += size
    raise KeyError(name)


def replay_sequence() -> np.ndarray:
    """The recorded tick inputs the firmware replays, one row per tick in ``REPLAY_FIELDS`` order:
    the first 200 ticks of the HIC + JLA scenario run through the device controller (first contact,
    the filter and the rate limit at work), then faults injected into a held state: a NaN or an
    infinity in q, dq, x_d, F_d and F_e (each followed by valid ticks, still latched), a reset, a force
    sensor whose counter stops for 12 ticks (stale at the 10th), a reset, f_c above Nyquist, a reset."""
    r = run("hic", True)
    from .trajectories import reference_expr

    ref = r.scenario.ref.vector()
    rows = []
    for k in range(REPLAY_CONTACT_TICKS):
        x_d, dx_d, ddx_d, F_d = (np.asarray(v, dtype=float).ravel() for v in reference_expr(ref, k * r.scenario.h))
        rows.append(np.concatenate([r.q[k], r.dq[k], x_d, dx_d, ddx_d, F_d, r.F_e[k], [k + 1, 0, TICK_DEFAULTS["f_c"]]]))
    base = rows[-1].copy()
    seq = [REPLAY_CONTACT_TICKS]

    def tick(change=None, reset=0.0, advance=True):
        row = base.copy()
        if advance:
            seq[0] += 1
        row[_field("F_seq")], row[_field("reset")] = seq[0], reset
        for idx, v in (change or {}).items():
            row[idx] = v
        rows.append(row)

    for idx, v in ((_field("q"), math.nan), (_field("dq", 1), math.inf), (_field("x_d"), math.nan),
                   (_field("F_d", 1), math.nan), (_field("F_e", 1), -math.inf)):
        tick({idx: v})
        tick()
        tick()
    tick(reset=1.0)
    tick()
    for _ in range(12):
        tick(advance=False)
    tick(reset=1.0)
    tick()
    tick({_field("f_c"): 600.0})  # f_c above Nyquist at 1 kHz
    tick({_field("f_c"): 0.0})
    tick({_field("f_c"): math.nan})
    tick(reset=1.0)
    for _ in range(5):
        tick()
    return np.array(rows)


def _c_float(v: float) -> str:
    if math.isnan(v):
        return "NAN"
    if math.isinf(v):
        return "INFINITY" if v > 0 else "-INFINITY"
    text = f"{float(np.float32(v)):.9g}"
    return (text if ("." in text or "e" in text) else text + ".0") + "f"


def replay_header(n: int = 3) -> str:
    """``hic_tick_replay.h``: the recorded sequence and where each field goes in hic_tick's inputs."""
    fn = build_tick()
    sizes_in = [fn.nnz_in(i) for i in range(fn.n_in())]
    offs = np.cumsum([0] + sizes_in).tolist()
    names = fn.name_in()
    field_offsets = []
    for name, size in REPLAY_FIELDS:
        field_offsets += [offs[names.index(name)] + j for j in range(size)]
    data = replay_sequence()
    out_names = fn.name_out()
    lines = [
        "/* hic_sym: a recorded sequence of hic_tick inputs (written by python build.py from a simulation;",
        " * see hic_sym.device.replay_sequence). Fields per tick: "
        + ", ".join(f"{k}[{s}]" for k, s in REPLAY_FIELDS) + ". */",
        "#ifndef HIC_TICK_REPLAY_H", "#define HIC_TICK_REPLAY_H", "#include <math.h>",
        f"#define HIC_REPLAY_TICKS {len(data)}", f"#define HIC_REPLAY_FIELDS {data.shape[1]}",
        f"#define HIC_REPLAY_N_IN_TOTAL {offs[-1]}",
        f"#define HIC_REPLAY_N_OUT_TOTAL {sum(fn.nnz_out(i) for i in range(fn.n_out()))}",
        f"#define HIC_REPLAY_NXS {state_size(n)}", f"#define HIC_REPLAY_NTAU {n}",
        f"#define HIC_REPLAY_S_OFFSET {offs[names.index('S')]}", f"#define HIC_REPLAY_XS_INPUT {names.index('xs')}",
        f"#define HIC_REPLAY_XS_OUTPUT {out_names.index('xs_next')}",
        f"#define HIC_REPLAY_FAULT_OUTPUT {out_names.index('fault')}",
        f"#define HIC_REPLAY_LATCHED_OUTPUT {out_names.index('latched')}",
        "static const int hic_replay_offset[HIC_REPLAY_FIELDS] = {" + ", ".join(map(str, field_offsets)) + "};",
        "static const float hic_replay[HIC_REPLAY_TICKS][HIC_REPLAY_FIELDS] = {",
    ]
    lines += ["  {" + ", ".join(_c_float(v) for v in row) + "}," for row in data]
    lines += ["};", "#endif", ""]
    return "\n".join(lines)
