"""The processor-in-the-loop link: ``firmware/pil.c`` built for the emulated Cortex-M4F (QEMU's
mps2-an386, as ``codegen.target``'s replay) or for the host, and the host's end of its channel.

The channel is semihosting on the QEMU process's stdin and stdout (``SYS_READ`` and ``SYS_WRITE`` on
``:tt``), with the host driving through a subprocess pipe, in raw bytes (the protocol is in
``pil.c``). Why semihosting, not a UART on a pty or a socket: under ``-icount`` the target's virtual
clock advances only with its instructions, so the time the host takes to step its plant (or the
pipe's latency) is invisible to the target and every run is the same to the instruction; a
semihosting call is one trap, bit-exact both ways (no line discipline, no baud rate, no polling of a
UART status register); and the same ``pil.c`` built for the host talks stdio, so the host's float32
reference closes the same loop through the same protocol. A real board would swap the channel for
its UART or a debug probe: only ``read_all`` and ``write_all`` change.

Instructions a tick: SysTick counts under ``-icount shift=6`` (``ICOUNT_SHIFT``), calibrated as in
``codegen.target``. The stack: painted before the first tick and read back after the last
(``pil.c``).
"""

from __future__ import annotations

import os
import re
import select
import struct
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hic_sym.codegen import build as codegen
from hic_sym.codegen.target import (
    CALIBRATION_INSTRUCTIONS,
    FIRMWARE,
    STRICT,
    TARGET_FLAGS,
    cross_compile,
    tick_dir,
)

__all__ = ["PIL_MAGIC", "tick_sizes", "build_pil_target", "build_pil_host", "qemu_command",
           "LinkEnd", "TickLink", "RemoteTick", "Coverage", "tick_coverage"]

PIL_MAGIC, PIL_DONE = 0x50434948, 0x454E4F44
# 64 ns of virtual time an instruction: SysTick (25 MHz on mps2-an386, 40 ns a count) resolves 0.625
# instruction, where shift=0 (the replay's) resolves 40
ICOUNT_SHIFT = 6


def qemu_command(elf: Path, shift: int = ICOUNT_SHIFT) -> list[str]:
    """The QEMU command line of a target program: mps2-an386, semihosting on stdin and stdout,
    one instruction per 2^shift ns of virtual time."""
    return ["qemu-system-arm", "-machine", "mps2-an386", "-cpu", "cortex-m4", "-nographic",
            "-monitor", "none",
            "-serial", "none", "-semihosting-config", "enable=on,target=native", "-icount",
            f"shift={int(shift)}",
            "-kernel", str(elf)]


def _run(cmd):
    proc = subprocess.run([str(c) for c in cmd], capture_output=True, text=True)
    if proc.returncode != 0:
        raise codegen.BuildError(f"{' '.join(map(str, cmd))} failed:\n{proc.stderr.strip()}")
    return proc


def tick_sizes(config: codegen.BuildConfig | None = None) -> tuple[int, int]:
    """(every input's entries together, every output's) of ``config``'s hic_tick (None: the
    paper's): the arm's sizes the server's buffers are compiled with (``-DHIC_PIL_N_IN``,
    ``-DHIC_PIL_N_OUT``)."""
    fn = codegen.load("hic_tick", config)
    return (sum(fn.nnz_in(i) for i in range(fn.n_in())),
            sum(fn.nnz_out(i) for i in range(fn.n_out())))


def _sized(config) -> list[str]:
    n_in, n_out = tick_sizes(config)
    return [f"-DHIC_PIL_N_IN={n_in}", f"-DHIC_PIL_N_OUT={n_out}"]


def build_pil_target(out_dir: Path, double: bool = False,
                     config: codegen.BuildConfig | None = None) -> Path:
    """``pil.elf``: the PIL server for QEMU's mps2-an386, with the float32 tick of ``config`` (None:
    the paper's arm; another arm's, generated for it: ``codegen.target.tick_dir``) or, ``double``,
    the double one, in software floating point; its buffers sized for that tick (``tick_sizes``).
    Built with ``STRICT`` (-Werror -Wdouble-promotion) and -Wconversion."""
    out_dir = Path(out_dir)
    # the sources current (the paper's: its replay header checked)
    tick = cross_compile(out_dir, config=config)
    gen = tick_dir(config)
    objs = []
    if double:
        tick = out_dir / "hic_tick.o"
        _run(["arm-none-eabi-gcc", "-std=c99", "-O2", *TARGET_FLAGS, "-c", gen / "hic_tick.c",
              "-o", tick])
    for src in ("pil.c", "startup.c"):
        obj = out_dir / f"{'pil64' if double and src == 'pil.c' else src[:-2]}.o"
        _run(["arm-none-eabi-gcc", *STRICT, "-Wconversion", *TARGET_FLAGS, "-fstack-usage",
              "-DHIC_TARGET",
              *(["-DHIC_DOUBLE"] if double else []), *_sized(config), f"-I{gen}", "-c",
              FIRMWARE / src, "-o", obj])
        objs.append(obj)
    elf = out_dir / ("pil64.elf" if double else "pil.elf")
    _run(["arm-none-eabi-gcc", *TARGET_FLAGS, "-nostartfiles", "-T", FIRMWARE / "mps2_an386.ld",
          "--specs=nosys.specs",
          tick, *objs, "-lm", "-o", elf])
    return elf


def build_pil_host(out_dir: Path, double: bool = False, coverage: bool = False,
                   config: codegen.BuildConfig | None = None) -> Path:
    """The PIL server built for the host (stdio), ``$CC`` (default cc) with ``STRICT`` and
    -Wconversion: the float32 tick of ``config`` (None: the paper's arm; as ``build_pil_target``) or
    the double one. ``coverage``: with ``--coverage``, the tick compiled to
    ``out_dir/cov/hic_tick_f32.o`` (its counts land in ``hic_tick_f32.gcda`` there, for gcov)."""
    gen = tick_dir(config)  # the sources are current
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    cc = os.environ.get("CC", "cc")
    src = gen / ("hic_tick.c" if double else "hic_tick_f32.c")
    flags = [*STRICT, "-Wconversion", *(["-DHIC_DOUBLE"] if double else []), *_sized(config),
             f"-I{gen}"]
    exe = out_dir / ("pil_host64" if double else "pil_host32")
    if not coverage:
        _run([cc, *flags, FIRMWARE / "pil.c", src, "-o", exe, "-lm"])
        return exe
    cov = out_dir / "cov"
    cov.mkdir(exist_ok=True)
    obj = cov / src.with_suffix(".o").name
    _run([cc, *flags, "--coverage", "-c", src, "-o", obj])
    exe = cov / exe.name
    _run([cc, *flags, "--coverage", FIRMWARE / "pil.c", obj, "-o", exe, "-lm"])
    return exe


@dataclass(frozen=True)
class LinkEnd:
    """What the server reports at the end (bytes): the stack's high-water mark below the stack
    pointer at the hic_tick call, the same from the top of the stack, and the bytes painted (all 0
    on the host)."""

    stack_from_call: int
    stack_from_top: int
    painted: int


class TickLink:
    """The host's end of the channel to a running PIL server (``cmd``: ``qemu_command(elf)`` or the
    host build): ``tick(inputs)`` sends every input entry (hic_tick's order) and returns (outputs,
    SysTick counts); ``close()`` ends the run and returns its ``LinkEnd``; a server silent for
    ``timeout`` s (wall time) is killed (BuildError). A context manager (the process is killed if
    the run did not end)."""

    def __init__(self, cmd: list, timeout: float = 60.0):
        self.proc = subprocess.Popen([str(c) for c in cmd], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, bufsize=0)
        self.timeout = timeout
        try:
            hello = struct.unpack("<9I", self._read(36))
        except codegen.BuildError:
            self.__exit__()
            raise
        if hello[0] != PIL_MAGIC or hello[1] != 1:
            raise codegen.BuildError(f"{cmd[0]}: not a PIL server (hello {hello[:2]})")
        (size, self.n_in, self.n_out, self.xs_input, self.xs_output, self.calibration,
         self.clock_counts) = hello[2:]
        self.real = np.dtype({4: "<f4", 8: "<f8"}[size])

    def _read(self, n: int) -> bytes:
        """n bytes from the server, or BuildError if it ends first or says nothing for ``timeout``
        s."""
        data, fd = b"", self.proc.stdout.fileno()
        while len(data) < n:
            if not select.select([fd], [], [], self.timeout)[0]:
                self.proc.kill()
                raise codegen.BuildError(
                    f"the PIL server sent nothing for {self.timeout:g} s (killed)")
            chunk = os.read(fd, n - len(data))
            if not chunk:
                self.proc.kill()
                err = self.proc.stderr.read().decode(errors="replace")
                raise codegen.BuildError(
                    f"the PIL server ended early (exit {self.proc.wait()}): {err[-500:]}")
            data += chunk
        return data

    def tick(self, inputs: np.ndarray) -> tuple[np.ndarray, int]:
        """One tick: every input entry (casadi_real; xs's entries are ignored: the state is the
        server's), the outputs (a float64 copy of the server's casadi_real) and the SysTick
        counts."""
        vec = np.asarray(inputs, dtype=self.real).ravel()
        if vec.size != self.n_in:
            raise ValueError(f"inputs must have {self.n_in} entries, got {vec.size}")
        self.proc.stdin.write(struct.pack("<I", 1) + vec.tobytes())
        self.proc.stdin.flush()
        out = np.frombuffer(self._read(self.n_out * self.real.itemsize),
                            dtype=self.real).astype(float)
        (counts,) = struct.unpack("<I", self._read(4))
        return out, counts

    def sin_cos(self, angles) -> np.ndarray:
        """(n, 2): the sine and cosine of each angle (rad) by the server's C library (sinf and cosf
        for the float32 build), in its precision, as float64."""
        a = np.asarray(angles, dtype=self.real).ravel()
        out = []
        for at in range(0, a.size, 256):
            chunk = a[at:at + 256]
            self.proc.stdin.write(struct.pack("<II", 3, chunk.size) + chunk.tobytes())
            self.proc.stdin.flush()
            out.append(np.frombuffer(self._read(2 * chunk.size * self.real.itemsize),
                                     dtype=self.real))
        return np.concatenate(out).astype(float).reshape(-1, 2) if out else np.zeros((0, 2))

    def instructions(self, counts) -> np.ndarray:
        """Instructions from SysTick counts (``codegen.target``'s calibration), the clock's own cost
        (an empty timed region) taken off; NaN on the host."""
        c = np.asarray(counts, dtype=float) - self.clock_counts
        if not self.calibration:
            return np.full(c.shape, np.nan)
        return c * CALIBRATION_INSTRUCTIONS / self.calibration

    def close(self) -> LinkEnd:
        self.proc.stdin.write(struct.pack("<I", 2))
        self.proc.stdin.flush()
        done = struct.unpack("<4I", self._read(16))
        self.proc.stdin.close()
        code = self.proc.wait(self.timeout)
        if done[0] != PIL_DONE or code != 0:
            raise codegen.BuildError(
                f"the PIL server did not end cleanly (exit {code}, {done[0]:#x})")
        return LinkEnd(*done[1:])

    def __enter__(self) -> TickLink:
        return self

    def __exit__(self, *exc) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        for f in (self.proc.stdin, self.proc.stdout, self.proc.stderr):
            if f and not f.closed:
                f.close()


class RemoteTick:
    """hic_tick on the other end of a ``TickLink``, with ``runtime.CFunction``'s interface (``set``,
    a call, ``inputs``, ``outputs``), for ``Device(tick_fn=...)``. ``layout``: a CFunction of the
    same build (its input and output names, sizes and defaults; never called). Each call sends every
    input and records them (``sent``, a float64 copy of what the server received), the outputs
    (``received``) and the SysTick counts (``counts``)."""

    def __init__(self, link: TickLink, layout):
        self.link, self.layout = link, layout
        self.inputs, self.outputs = layout.inputs, layout.outputs
        if sum(b.size for b in self.inputs.values()) != link.n_in:
            raise ValueError(
                f"layout has {sum(b.size for b in self.inputs.values())} input entries, "
                f"the server {link.n_in}")
        self.sent: list[np.ndarray] = []
        self.received: list[np.ndarray] = []
        self.counts: list[int] = []

    def set(self, **inputs) -> None:
        self.layout.set(**inputs)

    def __call__(self, copy: bool = True, **inputs) -> dict[str, np.ndarray]:
        """Set the inputs, tick on the server, the outputs by name (arrays of their own)."""
        self.layout.set(**inputs)
        vec = np.concatenate([self.inputs[k] for k in self.layout.names_in])
        out, counts = self.link.tick(vec)
        self.sent.append(vec.astype(float))
        self.received.append(out)
        self.counts.append(counts)
        res, at = {}, 0
        for name, (r, c) in zip(self.layout.names_out, self.layout.shape_out):
            block = out[at:at + r * c]
            res[name] = block if c == 1 else block.reshape(c, r)
            at += r * c
        return res


@dataclass(frozen=True)
class Coverage:
    """The line coverage of ``hic_tick_f32.c`` (gcov): lines executed, lines with code, the runs it
    was measured over, and per function (name: (executed, lines)) the functions not wholly executed
    (the generated API's helpers a device need not call) and the tick's body, ``hic_tick__f0``
    (CasADi's casadi_f0)."""

    executed: int
    lines: int
    runs: tuple[str, ...]
    functions: dict = field(default_factory=dict)

    @property
    def percent(self) -> float:
        return 100.0 * self.executed / self.lines if self.lines else float("nan")


def tick_coverage(out_dir: Path, inputs: dict, config: codegen.BuildConfig
                  | None = None) -> Coverage:
    """The line coverage of the float32 tick's source (``config``'s; None: the paper's) reached by
    the target's runs, measured on the host build of the same source (``--coverage``, gcov): each
    run of ``inputs`` ({name: (ticks, entries) inputs the target received, ``RemoteTick.sent``}) fed
    to the host's PIL server, and, for the paper's tick, the replay firmware's sequence
    (``replay.c`` on the host; it is recorded for the paper's arm). Needs gcc's gcov."""
    out_dir = Path(out_dir)
    exe = build_pil_host(out_dir, coverage=True, config=config)
    cov = exe.parent
    for f in cov.glob("*.gcda"):
        f.unlink()  # counts of this call only
    for vecs in inputs.values():
        with TickLink([exe]) as link:
            for v in np.asarray(vecs):
                link.tick(v)
            link.close()
    gen = tick_dir(config)
    paper = config is None or config.is_default
    if paper:
        replay = cov / "replay32"
        _run([os.environ.get("CC", "cc"), *STRICT, "--coverage", f"-I{gen}", FIRMWARE / "replay.c",
              cov / "hic_tick_f32.o",
              "-o", replay, "-lm"])
        _run([replay])
    proc = subprocess.run(["gcov", "-n", "-f", "-o", str(cov), str(gen / "hic_tick_f32.c")],
                          capture_output=True,
                          text=True, cwd=cov)
    m = re.search(r"File '[^']*hic_tick_f32\.c'\s*\nLines executed:([0-9.]+)% of (\d+)",
                  proc.stdout)
    if proc.returncode != 0 or m is None:
        raise codegen.BuildError(f"gcov failed:\n{proc.stdout[-500:]}{proc.stderr[-500:]}")
    def count(pct, n):
        return round(float(pct) * int(n) / 100), int(n)

    funcs = {f: count(p, n) for f, p,
             n in re.findall(r"Function '(\w+)'\s*\nLines executed:([0-9.]+)% of (\d+)",
                                                       proc.stdout)}
    shown = {f: v for f, v in funcs.items() if v[0] < v[1] or f == "hic_tick__f0"}
    return Coverage(*count(m.group(1), m.group(2)), (*inputs, *(("replay",) if paper else ())),
                    shown)
