"""The device runtime: ``Device`` owns the tick's state and calls the compiled ``hic_tick``; ``run``
closes the loop with it (``simulate(..., sampling="tick")``: one compiled Function,
``sim.device_horizon``, or tick by tick in Python, the reference); the recorded replay the firmware
plays (``hic_tick_replay.h``, written by ``python build.py``, above the simulator)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from hic_sym.codegen.build import BuildConfig, atomic_write, generated_dir, sha256_hex
from hic_sym.control.gain_spec import GAIN_RANGES
from hic_sym.control.law import GAIN_NAMES
from hic_sym.control.ranges import SEQ_MODULUS, TANK_RANGES, check_range
from hic_sym.control.tank import TANK_NAMES
from hic_sym.control.tick import (
    TICK_DEFAULTS,
    TICK_PARAMS,
    build_tick,
    check_tick_params,
    state_index,
    state_size,
)
from hic_sym.layout import Layout
from hic_sym.sim.closed_loop import LOG_NAMES
from hic_sym.sim.environment import N_DELAY, N_WALL_FORCE, delay_weights
from hic_sym.sim.runs import finish, prepare

__all__ = ["Device", "run", "run_prepared", "device_result", "REPLAY_FIELDS",
           "REPLAY_CONTACT_TICKS", "replay_sequence", "replay_header", "write_replay"]


@dataclass
class Device:
    """A controller tick as a device runs it: owns the state, calls the compiled ``hic_tick``.
    ``tick(q=..., dq=..., x_d=..., F_e=..., F_seq=...)`` returns the outputs (copies); gains and
    references not given keep their values (the arm's default gains, the tank off: ``set(tank=1,
    E_t0=...)``, its energy in ``state``). ``config``: the generated code it calls (None: the
    paper's). ``tick_fn``: a tick with ``runtime.CFunction``'s interface to call instead: the
    float32 build's, ``CFunction(codegen.build.library_f32(), "hic_tick", real=numpy.float32)``, or
    the target's, ``codegen.pil.RemoteTick``.

    Attributes
    ----------
    dt
        the tick's period (s), the step the filter, the rate limit and the governor integrate over.
    f_c
        the force filter's cutoff (Hz), below 1 / (2 dt).
    dtau_max
        the torque-rate limit (N m/s).
    k_stale
        the watchdog's window (ticks, a whole number): a force sensor whose counter has not stepped
        forward for this many ticks is a fault (bit 32, latched).
    v_max
        the hand's speed limit (m/s, SR-11).
    v_ref_max
        the reference governor's speed (m/s, SR-12).
    q_tol
        the joint sensor's plausibility tolerance (rad, SR-13).
    t_soft
        the soft start's duration (s, SR-14; 0 off).
    F_axes_only
        1: the law's force feedback on the force-controlled axes only (SR-15; 0 the paper's).
    K_I
        the force integral's gain (1/s, SR-16; 0 off).
    F_i_max
        the force integral's bound on each axis (N, SR-16).
    K_O
        the momentum observer's gain (1/s, SR-17; 0 off).
    r_max
        the observer's residual threshold (N m, SR-17).
    r_rel
        the threshold's growth with the torque the model explains (SR-17).

    Notes
    -----
    The tick parameters (dt to r_rel) are checked as ``control.tick.check_tick_params`` checks
    them.
    """

    dt: float = TICK_DEFAULTS["dt"]
    f_c: float = TICK_DEFAULTS["f_c"]
    dtau_max: float = TICK_DEFAULTS["dtau_max"]
    k_stale: float = TICK_DEFAULTS["k_stale"]
    v_max: float = TICK_DEFAULTS["v_max"]
    v_ref_max: float = TICK_DEFAULTS["v_ref_max"]
    q_tol: float = TICK_DEFAULTS["q_tol"]
    t_soft: float = TICK_DEFAULTS["t_soft"]
    F_axes_only: float = TICK_DEFAULTS["F_axes_only"]
    K_I: float = TICK_DEFAULTS["K_I"]
    F_i_max: float = TICK_DEFAULTS["F_i_max"]
    K_O: float = TICK_DEFAULTS["K_O"]
    r_max: float = TICK_DEFAULTS["r_max"]
    r_rel: float = TICK_DEFAULTS["r_rel"]
    config: BuildConfig | None = None
    tick_fn: object = None

    def __post_init__(self) -> None:
        from hic_sym.sim.library import c_function

        vals = check_tick_params(**{k: getattr(self, k) for k in TICK_PARAMS})
        for k, v in vals.items():  # kept as the floats the tick gets (a "0.3" given is 0.3)
            setattr(self, k, v)
        if self.config is not None and not isinstance(self.config, BuildConfig):
            raise ValueError(
                f"config must be a BuildConfig or None, got {type(self.config).__name__}")
        self._fn = c_function("hic_tick", self.config) if self.tick_fn is None else self.tick_fn
        self._fn.set(**vals)
        self.state = np.zeros(self._fn.inputs["xs"].size)

    def set(self, **inputs) -> None:
        """Set inputs (gains, references) for the following ticks. Tick parameters are checked as
        ``check_tick_params`` checks them, and each entry of a gain or a tank parameter against its
        range (``GAIN_RANGES``, ``TANK_RANGES``): a ValueError names the field, the entry and the
        value (the relations between the tank's parameters, E_t_min < E_t_max and E_t0 between
        them, the tick judges: an invalid set latches it, SR-5). The sensor readings and the
        references are not checked: the tick judges those (SR-3)."""
        for name, value in inputs.items():
            r = GAIN_RANGES.get(name) or TANK_RANGES.get(name)
            entries = np.ravel(np.asarray(value, dtype=object)) if r is not None else ()
            for i, v in enumerate(entries):
                check_range(name, r, v, i if len(entries) > 1 else None)
        tp = {k: inputs.pop(k) for k in TICK_PARAMS if k in inputs}
        if tp:
            vals = check_tick_params(**{k: tp.get(k, getattr(self, k)) for k in TICK_PARAMS})
            self.__dict__.update(vals)  # (not __setattr__: that routes here)
            self._fn.set(**vals)
        self._fn.set(**inputs)

    def __setattr__(self, name: str, value) -> None:
        """A tick parameter assigned after construction goes through ``set`` (checked, sent)."""
        self.set(**{name: value}) if name in TICK_PARAMS and "_fn" in self.__dict__ else \
            object.__setattr__(self, name, value)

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

    def outputs_size(self, name: str) -> int:
        """The entries of the tick's output ``name`` (``z``: n - 2 for n >= 3, 0 for n = 2)."""
        return self._fn.outputs[name].size

    @property
    def latched(self) -> bool:
        """The latch, as the state holds it after the last tick."""
        return bool(self.state[state_index(self._fn.inputs["q"].size, "latch")])


def run(scenario="hic", jla: bool = True, raise_on_divergence: bool = True, device=None,
        python_loop: bool = False,
        **overrides):
    """The closed loop with the device controller: ``hic_tick`` once per step of h (= dt), its
    torque held over the step (zero-order hold) on the plant's RK4 step (``hic_plant_step``), the
    sensor (``hic_plant_sense``) reading the wall's force at the step's start plus ``F_noise[k]``
    (delayed by ``F_delay`` ticks, 0 to 3, as the closed loop's sensor:
    ``environment.sensor_expr``), its counter advancing every tick; a wall's ``t_loss`` takes the
    wall away from the first tick at or after it (the plant's step has no time: within the step that
    crosses t_loss, the wall still acts). The tick's parameters dt (= h), f_c, dtau_max and k_stale
    are overrides (``runs.prepare`` checks them), as every other of ``simulate``'s. Returns a
    ``SimResult`` (backend "device"), raising ``SimulationError`` on divergence as ``simulate``
    does; ``simulate(..., sampling="tick", f_c=..., dtau_max=...)`` calls this. The energy tank's
    parameters go to the tick; the result's ``tank`` holds E_t at each step's start (column 0; W_out
    and W_in, which the tick does not integrate, are NaN). By default the whole loop runs as one
    compiled Function, ``hic_device_horizon`` (``sim.device_horizon``: the tick's state carried in
    the horizon, at the horizon's speed; backend "device"); ``python_loop=True`` runs it here in
    Python, tick by tick through ``Device`` (backend "device-loop"), the reference the compiled
    horizon is held to, bit for bit (tests/test_device_horizon.py). ``device``: what makes the
    controller, called as ``Device`` is (None: ``Device``), e.g. one whose tick runs on the target
    (``hic_sym.target.pil``); a ``device`` runs the Python loop."""
    return run_prepared(prepare(scenario, jla, {**overrides, "sampling": "tick"}),
                        raise_on_divergence, device,
                        python_loop)


def run_prepared(run_, raise_on_divergence: bool = True, device=None, python_loop: bool = False):
    """``run`` of a run prepared with ``sampling="tick"`` (``runs.prepare``): the same result."""
    from hic_sym.sim.library import c_function, compiled_c
    from hic_sym.sim.references import reference_expr

    if run_.sampling != "tick":
        raise ValueError(
            f"the device loop runs a run prepared with sampling='tick', got {run_.sampling!r}")
    if run_.uncertain_plant and (device is not None or python_loop):
        raise ValueError(
            "the Python device loop steps the plant generated for the run's arm: it cannot take "
            "the plant's inertia as an input (uncertain_plant); run it through the device horizon")
    if device is None and not python_loop:
        return device_result(run_, compiled_c("hic_device_horizon", run_.config),
                             raise_on_divergence)
    make = Device if device is None else device
    # the run's arm
    dev = make(**{k: float(run_.args[k][0]) for k in TICK_PARAMS}, config=run_.config)
    h = float(run_.args["h"][0])
    dev.set(**{k: run_.args[k] for k in GAIN_NAMES}, **dict(
        zip(TANK_NAMES, map(float, run_.args["tank"]))))
    sense, plant = c_function("hic_plant_sense", run_.config), c_function("hic_plant_step",
            run_.config)
    wall, ref = run_.args["wall"][:N_WALL_FORCE], run_.args["ref"]
    gone = np.array([wall[0], 0.0, 0.0])  # the wall after its t_loss: no stiffness, no damping
    sense.set(wall=wall)
    plant.set(wall=wall, h=h)
    N, n = run_.N, run_.ctrl.n
    s = np.array(run_.args["s0"], dtype=float)
    noise, t_loss = run_.args["noise"], run_.sc.wall.t_loss
    # the closed loop's sensor: its weights on the wall's force now and at the last N_DELAY ticks
    weights = np.array([float(w) for w in delay_weights(ca.DM(run_.args["F_delay"][0]))])
    S = np.zeros((N + 1, 2 * n))
    logs = {k: np.zeros((N + 1, d)) for k, d in (("x", 2), ("x_d", 2), ("F_e", 2), ("F_d", 2),
                                                 ("tau", n))}
    Phi, fault, E = (np.zeros(N + 1) for _ in range(3))
    # E_t at each step's start, as the closed loop logs it (W_out, W_in: the tick does not integrate
    # them)
    tank = np.full((N + 1, 3), np.nan)
    z = np.zeros((N + 1, dev.outputs_size("z")))  # n - 2 entries (one for n = 3, none for n = 2)
    # the wall's force at the last N_DELAY ticks, the latest first (filled with the first)
    past = None
    r_sym, t_sym = ca.SX.sym("ref", len(ref)), ca.SX.sym("t")
    ref_fn = ca.Function("ref", [r_sym, t_sym], list(reference_expr(r_sym, t_sym))).map(N + 1)
    # (N+1, 2) each
    refs = [np.asarray(v, dtype=float).T for v in ref_fn(ref, h * np.arange(N + 1)[None, :])]
    for k in range(N + 1):
        if k * h >= t_loss:  # the wall has given way: from the first tick at or after t_loss
            sense.set(wall=gone)
            plant.set(wall=gone)
        x_d, dx_d, ddx_d, F_d = (v[k] for v in refs)
        pl = sense(s=s)
        F_e, x, E[k] = pl["F_e"].copy(), pl["x"].copy(), float(pl["E"][0])
        past = [F_e] * N_DELAY if past is None else past
        reading = weights[0] * F_e + sum(w * f for w, f in zip(weights[1:], past)) + (
            noise[k] if k < N else 0.0)
        # E_t0 at the first tick
        tank[k, 0] = dev.state[state_index(n, "E_t")] if k else run_.args["tank"][1]
        out = dev.tick(q=s[:n], dq=s[n:], x_d=x_d, dx_d=dx_d, ddx_d=ddx_d, F_d=F_d, F_e=reading,
                       F_seq=k + 1)
        S[k] = s
        for key, v in (("x", x), ("x_d", x_d), ("F_e", F_e), ("F_d", F_d), ("tau", out["tau"])):
            logs[key][k] = v
        Phi[k], z[k], fault[k] = out["Phi"][0], out["z"], out["fault"][0]
        past = [F_e] + past[:-1]
        if k < N:
            s = plant(s=s, tau=out["tau"])["s_next"].copy()
    out = {"s": S, **logs, "Phi": Phi[:, None], "z": z, "fault": fault[:, None], "E": E[:, None],
           "tank_state": tank}
    return finish(run_, out, "device-loop", raise_on_divergence=raise_on_divergence)


def device_result(run_, fn, raise_on_divergence: bool = True):
    """A prepared "tick" run (``runs.prepare``) as one call of ``fn``, the compiled
    ``hic_device_horizon`` of its config (``runtime.CFunction``: ``copy()`` it for another thread);
    the ``SimResult`` ``run`` returns."""
    out = fn(copy=True, **{k: run_.args[k] for k in fn.names_in})
    # E_t at each step's start (W_out, W_in: not integrated)
    tank = np.full((run_.N + 1, 3), np.nan)
    tank[:, 0] = out["E_t"].ravel()
    logs = {k: out[k] if out[k].ndim == 2 else out[k].reshape(run_.N + 1, -1) for k in LOG_NAMES}
    return finish(run_, {"s": out["s"], **logs, "tank_state": tank}, "device",
                  raise_on_divergence=raise_on_divergence)


REPLAY_FIELDS = (("q", 3), ("dq", 3), ("x_d", 2), ("dx_d", 2), ("ddx_d", 2), ("F_d", 2),
                 ("F_e", 2), ("F_seq", 1),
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
    infinity in q, dq, x_d, F_d and F_e (each followed by valid ticks, still latched), a reset, a
    force sensor whose counter stops for 12 ticks (stale at the 10th), a reset, f_c above Nyquist, a
    reset, a joint sensor frozen while it reports a rate (implausible, SR-13), a reset."""
    r = run("hic", True)
    from hic_sym.sim.references import reference_expr

    ref = r.scenario.ref.vector()
    rows = []
    for k in range(REPLAY_CONTACT_TICKS):
        x_d, dx_d, ddx_d, F_d = (np.asarray(v, dtype=float).ravel()
                                 for v in reference_expr(ref, k * r.scenario.h))
        rows.append(np.concatenate([r.q[k], r.dq[k], x_d, dx_d, ddx_d, F_d, r.F_e[k],
                                    [k + 1, 0, TICK_DEFAULTS["f_c"]]]))
    base = rows[-1].copy()
    # the held state at rest: a plausible joint sensor (SR-13)
    base[_field("dq"):_field("dq") + 3] = 0.0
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
    for _ in range(15):  # a frozen joint sensor: q held, dq 0.5 rad/s (implausible within 11 ticks)
        tick({_field("dq"): 0.5})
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


def replay_header(n: int = 3, tick_sha256: str = "") -> str:
    """``hic_tick_replay.h``: the recorded sequence and where each field goes in hic_tick's inputs;
    ``tick_sha256``, the SHA-256 of the ``hic_tick.c`` it was recorded for (``codegen.target``
    refuses a header recorded for another source: the layout of the inputs may differ)."""
    fn = build_tick()
    ins = Layout.of(**{name: fn.nnz_in(name) for name in fn.name_in()})  # the inputs, packed
    field_offsets = []
    for name, size in REPLAY_FIELDS:
        field_offsets += [ins.index(name) + j for j in range(size)]
    data = replay_sequence()
    out_names = fn.name_out()
    lines = [
        "/* hic_sym: a recorded sequence of hic_tick inputs (written by python "
        "build.py from a simulation;",
        " * see hic_sym.sim.device.replay_sequence). Fields per tick: "
        + ", ".join(f"{k}[{s}]" for k, s in REPLAY_FIELDS) + ". */",
        "#ifndef HIC_TICK_REPLAY_H", "#define HIC_TICK_REPLAY_H", "#include <math.h>",
        f'#define HIC_REPLAY_TICK_SHA256 "{tick_sha256}"',
        f"#define HIC_REPLAY_TICKS {len(data)}", f"#define HIC_REPLAY_FIELDS {data.shape[1]}",
        f"#define HIC_REPLAY_N_IN_TOTAL {ins.size}",
        f"#define HIC_REPLAY_N_OUT_TOTAL {sum(fn.nnz_out(i) for i in range(fn.n_out()))}",
        f"#define HIC_REPLAY_NXS {state_size(n)}", f"#define HIC_REPLAY_NTAU {n}",
        f"#define HIC_REPLAY_S_OFFSET {ins.index('S')}",
        f"#define HIC_REPLAY_TANK_OFFSET {ins.index('tank')}",
        f"#define HIC_REPLAY_E_T0_OFFSET {ins.index('E_t0')}",
        f"#define HIC_REPLAY_XS_INPUT {ins.names.index('xs')}",
        f"#define HIC_REPLAY_XS_OUTPUT {out_names.index('xs_next')}",
        f"#define HIC_REPLAY_FAULT_OUTPUT {out_names.index('fault')}",
        f"#define HIC_REPLAY_LATCHED_OUTPUT {out_names.index('latched')}",
        "static const int hic_replay_offset[HIC_REPLAY_FIELDS] = {"
        + ", ".join(map(str, field_offsets)) + "};",
        "static const float hic_replay[HIC_REPLAY_TICKS][HIC_REPLAY_FIELDS] = {",
    ]
    lines += ["  {" + ", ".join(_c_float(v) for v in row) + "}," for row in data]
    lines += ["};", "#endif", ""]
    return "\n".join(lines)


def write_replay(out_dir: Path | None = None) -> Path:
    """``hic_tick_replay.h`` (the firmware's recorded tick inputs, from a simulation) beside the
    paper configuration's sources; written only when its content changes."""
    out = generated_dir() if out_dir is None else Path(out_dir)
    path = out / "hic_tick_replay.h"
    text = replay_header(tick_sha256=sha256_hex((out / "hic_tick.c").read_bytes())).encode()
    if not path.is_file() or path.read_bytes() != text:
        atomic_write(path, text)
    return path

