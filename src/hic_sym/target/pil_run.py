"""Processor in the loop (PIL): the generated tick on the emulated Cortex-M4F (QEMU's mps2-an386)
closing the loop with the plant on the host, tick by tick, for a whole scenario; the same loop
closed on the host by the same source (float32 or double, built by the host's compiler) and by
``simulate(sampling="tick")``'s double run, with the same faults injected.

The loop is ``sim.device.run``'s (the plant's RK4 step, ``hic_plant_step``, the sensor,
``hic_plant_sense``), its controller a ``Device`` whose tick is the server's (``codegen.pil``):
each tick the host sends the tick's inputs (the sensor's values, the references and the gains, in
the server's precision) and reads the torque, the fault bits, the latch and the state back. The
state is the target's own. The channel and why it was chosen: ``codegen.pil``.
"""

from __future__ import annotations

import csv
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hic_sym.codegen import build as codegen
from hic_sym.codegen.export import ExportDefaults, export_defaults
from hic_sym.codegen.pil import (
    LinkEnd,
    RemoteTick,
    TickLink,
    build_pil_host,
    build_pil_target,
    qemu_command,
)
from hic_sym.codegen.runtime import CFunction
from hic_sym.codegen.target import missing_tools
from hic_sym.control.law import GAIN_NAMES
from hic_sym.control.tank import TANK_NAMES
from hic_sym.control.tick import TICK_PARAMS
from hic_sym.layout import Layout
from hic_sym.sim.device import Device
from hic_sym.sim.device import run as run_device
from hic_sym.sim.results import SimResult
from hic_sym.sim.runs import prepare
from hic_sym.sim.step_size import one_warning
from hic_sym.target.compare import (
    Equivalence,
    LibmProbe,
    SameInputs,
    equivalence,
    libm_probe,
    same_inputs,
)

__all__ = ["PRECISIONS", "EXPORTED_INPUTS", "Faults", "NO_FAULTS", "PilResult", "pil", "run_ticks",
           "device_inputs"]

PRECISIONS = ("float32", "double")
# the tick's inputs whose values a PIL run takes from the export's defaults (``device_inputs``)
EXPORTED_INPUTS = (*GAIN_NAMES, *TICK_PARAMS, *TANK_NAMES)


@dataclass(frozen=True)
class Faults:
    """Faults injected into the tick's inputs, by tick index k (t = k h): ``nan``, the ticks whose
    force reading (its y entry) is NaN (a NaN sample); ``stall``, (first tick, ticks) over which the
    sensor's counter F_seq stops (stale at the k_stale-th repeat); ``resets``, the ticks at which
    the operator's reset line is 1 for one tick (a rising edge: it clears the latch on a valid
    tick). The defaults, for the 4-s HIC run (first contact near t = 0.4 s): a NaN at 1.5 s, a reset
    at 1.6 s, the counter stopped for 15 ms from 2.5 s, a reset at 2.7 s."""

    nan: tuple[int, ...] = (1500,)
    stall: tuple[int, int] = (2500, 15)
    resets: tuple[int, ...] = (1600, 2700)

    def check(self, ticks: int) -> None:
        """ValueError naming the field if a tick is outside 0..ticks - 1."""
        for name, ks in (("nan", self.nan), ("resets", self.resets),
                         ("stall", self.stall[:1] if self.stall[1] else ())):
            bad = [k for k in ks if not (isinstance(k, (int, np.integer)) and 0 <= k < ticks)]
            if bad:
                raise ValueError(
                    f"faults.{name}: tick {bad[0]!r} outside the run's 0..{ticks - 1} (the default "
                    "faults are placed for the 4-s run: give --no-faults, or "
                    "faults=None, for a shorter one)")
        if self.stall[1] < 0:
            raise ValueError(f"faults.stall: ticks must be >= 0, got {self.stall[1]!r}")

    @classmethod
    def placed(cls, ticks: int) -> Faults:
        """The default faults at the same fractions of a run of ``ticks`` ticks (for the 4-s run,
        4001 ticks, the defaults themselves), the counter stopped as long (15 ticks, past k_stale);
        ValueError for a run too short to hold them apart (below 0.3 s at 1 kHz: 301 ticks)."""
        d, span = cls(), int(ticks) - 1
        if span < 300:
            raise ValueError(
                f"the default faults need a run of at least 301 ticks, got {ticks!r} (give "
                "--no-faults, or faults=None)")

        def at(k: int) -> int:
            return int(round(k * span / 4000))

        return cls(nan=tuple(at(k) for k in d.nan), stall=(at(d.stall[0]), d.stall[1]),
                   resets=tuple(at(k) for k in d.resets))

    def mask(self, ticks: int) -> np.ndarray:
        """(ticks,) int: 1 a NaN sample, 2 the counter stopped, 4 the reset line high."""
        m = np.zeros(ticks, dtype=int)
        m[list(self.nan)] |= 1
        m[self.stall[0]:self.stall[0] + self.stall[1]] |= 2
        m[list(self.resets)] |= 4
        return m


NO_FAULTS = Faults(nan=(), stall=(0, 0), resets=())


class _Injected:
    """A Device with the faults injected into its inputs; records each tick's latch."""

    def __init__(self, dev: Device, faults: Faults):
        self.dev, self.faults, self.k, self.latched = dev, faults, 0, []

    @property
    def state(self):
        return self.dev.state

    def set(self, **inputs) -> None:
        self.dev.set(**inputs)

    def outputs_size(self, name: str) -> int:
        return self.dev.outputs_size(name)

    def tick(self, reset: bool = False, **inputs) -> dict:
        k, f = self.k, self.faults
        if k in f.nan:
            inputs["F_e"] = np.array([inputs["F_e"][0], np.nan])
        if f.stall[0] <= k < f.stall[0] + f.stall[1]:
            inputs["F_seq"] = f.stall[0]  # the counter's value before the stall, repeated
        out = self.dev.tick(reset=reset or k in f.resets, **inputs)
        self.latched.append(float(out["latched"][0]))
        self.k += 1
        return out


@dataclass(frozen=True)
class PilResult:
    """One PIL run. ``target``: the loop closed with the tick on the target; ``host``: with the same
    source in the same precision on the host; ``double``: ``simulate(sampling="tick")``'s run (the
    faults injected alike); ``latched``: each run's latch per tick; ``instructions``: each tick's on
    the target (the clock's own cost off); ``end``: the stack's high-water marks (bytes);
    ``faults``, their ``mask`` per tick; ``inputs``: every input entry the target received each
    tick (ticks, entries; the server's precision, as float64); ``same``: the host's build fed those
    inputs (``SameInputs``); ``libm``: the two C libraries on the run's angles (``LibmProbe``);
    ``defaults``: the gains, tick and tank parameters sent every tick and where each came from
    (``device_inputs``: the defaults ``hic-sym export c`` compiles in for them); ``seconds``: the
    wall time of each run (s, not asserted)."""

    precision: str
    target: SimResult
    host: SimResult
    double: SimResult
    latched: dict
    instructions: np.ndarray
    end: LinkEnd
    faults: Faults
    tank: bool
    inputs: np.ndarray
    same: SameInputs
    libm: LibmProbe
    defaults: ExportDefaults
    seconds: dict = field(default_factory=dict)

    @property
    def config(self) -> codegen.BuildConfig:
        """The generated code whose tick ran (the run's arm: ``codegen.target.tick_dir``)."""
        return codegen.BuildConfig(ctrl=self.target.params)

    @property
    def against_host(self) -> Equivalence:
        return equivalence(self.target, self.latched["target"], self.host, self.latched["host"])

    @property
    def against_double(self) -> Equivalence:
        return equivalence(self.target, self.latched["target"], self.double, self.latched["double"])

    def summary(self, name: str) -> str:
        """One line: the run's differences, instructions and stack."""
        h, d, ins = self.against_host, self.against_double, self.instructions
        return (
            f"{name}: {len(self.target.t)} ticks; max |dtau| target-host {self.precision} "
            f"{h.tau:.3g} N m (same inputs {self.same.outputs['tau']:.3g}), "
            f"target-double {d.tau:.3g} N m, hand {d.x * 1e3:.3g} mm, force {d.F_e:.3g} N; "
            f"fault bits differ on {d.fault_ticks} ticks, the latch on {d.latch_ticks}; "
            f"instructions min {ins.min():.0f} median {np.median(ins):.0f} max {ins.max():.0f}; "
            f"stack {self.end.stack_from_top} B")

    def to_csv(self, path) -> Path:
        """One row per tick: t (s), the injected faults' mask, the instructions on the target,
        then for each of target, host and double: q (rad), x (m), F_e (N), tau (N m), fault bits,
        latch."""
        path = Path(path)
        runs = {"target": self.target, "host": self.host, "double": self.double}
        n = self.target.q.shape[1]
        head = ["t", "injected", "instructions"]
        columns = (*(f"q{i + 1}" for i in range(n)), "x", "y", "F_x", "F_y",
                   *(f"tau{i + 1}" for i in range(n)), "fault", "latched")
        for name in runs:
            head += [f"{name}_{v}" for v in columns]
        mask = self.faults.mask(len(self.target.t))
        with path.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(head)
            for k, t in enumerate(self.target.t):
                row = [f"{t:.6g}", str(mask[k]), f"{self.instructions[k]:.1f}"]
                for name, r in runs.items():
                    vals = [*r.q[k], *r.x[k], *r.F_e[k], *r.tau[k]]
                    row += [f"{v + 0.0:.9g}" for v in vals]
                    row += [str(int(r.fault.ravel()[k])), str(int(self.latched[name][k]))]
                w.writerow(row)
        return path


def _loop(scenario, jla, faults, tick_fn, overrides):
    """sim.device.run with the faults injected (and the tick ``tick_fn``, None: the host's
    double)."""
    made = []

    def make(**kw):
        made.append(_Injected(Device(**kw, tick_fn=tick_fn), faults))
        return made[0]

    t0 = time.perf_counter()
    r = run_device(scenario, jla, device=make, raise_on_divergence=False, **overrides)
    return r, np.array(made[0].latched), time.perf_counter() - t0


def device_inputs(scenario="hic", jla: bool = True, origin="given",
                  **overrides) -> tuple[dict, ExportDefaults]:
    """(overrides, defaults): ``overrides`` with every gain, tick parameter and tank parameter
    (``EXPORTED_INPUTS``) replaced by ``codegen.export.export_defaults``' value for the run's arm
    and scenario (the paper's gains for the arm, the scenario's S, jla and dt = its step h, then the
    given ones, labelled ``origin``): what a PIL run sends each tick is what ``hic-sym export c``
    compiles into the arm's sources as their defaults for the same gains and scenario."""
    run_ = prepare(scenario, jla, {**overrides, "sampling": "tick"})  # every field checked first
    given = {k: v for k, v in overrides.items() if k in EXPORTED_INPUTS}
    d = export_defaults(run_.ctrl, given, run_.sc, origin)
    # jla as the run's own argument (the scenario's: export_defaults took it from there)
    values = {k: v[0] if len(v) == 1 else tuple(v) for k, v in d.values.items() if k != "jla"}
    return {**{k: v for k, v in overrides.items() if k not in EXPORTED_INPUTS}, **values}, d


@one_warning()  # the four preparations of one run: one StepSizeWarning
def pil(scenario="hic", jla: bool = True, precision: str = "float32",
        faults: Faults | None = Faults(),
        work_dir: Path | None = None, timeout: float = 120.0, origin="given",
        **overrides) -> PilResult:
    """The loop closed with the tick on the emulated target, on the host in the same precision and
    by ``simulate(sampling="tick")`` (double), each with ``faults`` injected (None: none; the
    default is placed for the 4-s run: ``Faults.placed`` places it in a run of another length); then
    the host's build fed the target's inputs. ``overrides``: ``simulate``'s (the arm as ``ctrl``:
    its own tick, generated for it, runs on the target; gains, the energy tank's tank, E_t0, ...,
    T, h, ...); the gains, tick and tank parameters sent are ``device_inputs``' (``origin``: where
    the given ones came from, as ``export_defaults`` takes it). The builds go to ``work_dir``
    (None: a temporary folder). Raises ``BuildError`` without the ARM toolchain or QEMU."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
    if overrides.get("sampling", "tick") != "tick":
        raise ValueError(
            f"pil runs the device tick: sampling must be 'tick' or not given, got "
            f"{overrides['sampling']!r}")
    faults = NO_FAULTS if faults is None else faults
    if not isinstance(faults, Faults):
        raise ValueError(f"faults must be a Faults or None, got {type(faults).__name__}")
    if missing_tools():
        raise codegen.BuildError(missing_tools())
    overrides, defaults = device_inputs(scenario, jla, origin, **overrides)
    faults.check(run_ticks(scenario, jla, **overrides))
    # the arm's own tick
    config = codegen.BuildConfig(ctrl=overrides.get("ctrl") or codegen.BuildConfig().ctrl)
    with tempfile.TemporaryDirectory(prefix="hic_pil_") as tmp:
        work = Path(work_dir) if work_dir is not None else Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        runs, latched, seconds, remote, end, instructions, libm, replayed = _closed_loops(
            scenario, jla, precision == "double", faults, work, config, timeout, overrides)
    same = same_inputs(remote.layout, np.array(remote.received), replayed)
    runs["double"], latched["double"], seconds["double"] = _loop(
        scenario, jla, faults, None, overrides)
    return PilResult(precision, runs["target"], runs["host"], runs["double"], latched,
                     instructions, end, faults, bool(overrides.get("tank", 0)),
                     np.array(remote.sent), same, libm, defaults, seconds)


def _closed_loops(scenario, jla, double, faults, work, config, timeout, overrides):
    """The loop closed through the target's server and the host's (their builds of ``config``'s
    tick into ``work``), the host's fed the target's inputs, and the two C libraries probed."""
    runs, latched, seconds = {}, {}, {}
    elf, exe = build_pil_target(work, double, config), build_pil_host(work, double, config=config)
    lib = codegen.library("hic_tick", config) if double else codegen.library_f32("hic_tick", config)
    layout = CFunction(lib, "hic_tick", real=np.float64 if double else np.float32)
    with TickLink(qemu_command(elf), timeout) as link:
        remote = RemoteTick(link, layout)
        runs["target"], latched["target"], seconds["target"] = _loop(
            scenario, jla, faults, remote, overrides)
        end = link.close()
        instructions = link.instructions(remote.counts)
    with TickLink([exe], timeout) as link:
        host = RemoteTick(link, layout.copy())
        runs["host"], latched["host"], seconds["host"] = _loop(
            scenario, jla, faults, host, overrides)
        link.close()
    inputs = np.array(remote.sent)
    with TickLink([exe], timeout) as link:
        replayed = np.array([link.tick(v)[0] for v in inputs])
        link.close()
    names = list(layout.names_in)  # the probe in sessions of their own: the PIL's stack is measured
    q = Layout.of(**{k: layout.inputs[k].size for k in names})["q"]
    with TickLink(qemu_command(elf), timeout) as t_link, TickLink([exe], timeout) as h_link:
        libm = libm_probe(t_link, h_link, inputs[:, q], layout.real)
        t_link.close()
        h_link.close()
    return runs, latched, seconds, remote, end, instructions, libm, replayed


def run_ticks(scenario="hic", jla: bool = True, **overrides) -> int:
    """The ticks of the device run of ``scenario`` with ``overrides`` (``simulate``'s): N + 1."""
    return prepare(scenario, jla, {**overrides, "sampling": "tick"}).N + 1
