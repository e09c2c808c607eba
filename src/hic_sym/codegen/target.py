"""The device controller on its target, emulated: the float32 tick cross-compiled for a Cortex-M4F
(``arm-none-eabi-gcc -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard``, newlib's libm),
linked into a small firmware (``firmware/``: a start file, a linker script for QEMU's mps2-an386
and ``replay.c``) that replays ``generated/hic_tick_replay.h`` and prints each tick's torque, fault
bits and latch as float bit patterns, with the SysTick counts each tick took; run under
``qemu-system-arm -machine mps2-an386 -semihosting -icount shift=0``.

Instructions a tick come from SysTick under ``-icount shift=0`` (one instruction per nanosecond of
virtual time), calibrated in the firmware by a loop of a known instruction count, so the figure does
not depend on the board's clock: instructions = counts x 200000 / calibration counts. The Debian
packages are gcc-arm-none-eabi, libnewlib-arm-none-eabi and qemu-system-arm.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hic_sym.codegen import build as codegen

__all__ = ["TARGET_FLAGS", "TARGET_OPT", "missing_tools", "tick_dir", "cross_compile",
           "tick_source_without_tank",
           "build_firmware", "run_firmware", "FirmwareRun", "parse_replay", "check_replay",
           "run_host_replay", "TickTiming", "host_tick_timing", "SINGLE_LIBM", "WARNINGS",
           "ObjectFacts", "object_facts"]

TARGET_FLAGS = ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"]
STRICT = ["-std=c99", "-O2", "-fno-math-errno", "-Wall", "-Wextra", "-Werror", "-Wdouble-promotion"]
# the tick's optimisation for the Cortex-M4F, after STRICT's -O2: -O3, and no scheduling after the
# register allocation, which on this straight-line code splits Thumb-2's IT blocks (more IT
# instructions) to hide latencies that an in-order core with single-cycle FPU operations barely has
# (docs/verification/report.md measures the tick; docs/verification.md has the builds' counts)
TARGET_OPT = ["-O3", "-fno-schedule-insns2"]
FIRMWARE = Path(__file__).parent / "firmware"
CALIBRATION_INSTRUCTIONS = 200000  # the firmware's delay loop: 100000 x (subs, bne)
# the single-precision libm routines the float32 tick may call, and the warnings it must compile
# clean of
SINGLE_LIBM = frozenset({"sinf", "cosf", "sqrtf", "fminf", "fmaxf", "floorf", "fabsf", "tanf",
                         "atan2f", "expf", "logf"})
WARNINGS = ["-Wall", "-Wextra", "-Werror", "-Wdouble-promotion", "-Wconversion"]
DOUBLE_ROUTINE = re.compile(
    r"__aeabi_d\w+|\bbl\s+[0-9a-f]+\s+<(sin|cos|tan|sqrt|fmin|fmax|floor|fabs|atan2|exp|log|pow)>")


def missing_tools() -> str | None:
    """None if the cross-compiler and QEMU are on the PATH, else what to install."""
    gone = [t for t in ("arm-none-eabi-gcc", "arm-none-eabi-objdump", "arm-none-eabi-size",
                        "qemu-system-arm")
            if shutil.which(t) is None]
    if gone:
        return (f"{', '.join(gone)} not found (apt install gcc-arm-none-eabi "
                "libnewlib-arm-none-eabi qemu-system-arm)")
    return None


def _run(cmd, **kw):
    proc = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, **kw)
    if proc.returncode != 0:
        raise codegen.BuildError(f"{' '.join(map(str, cmd))} failed:\n{proc.stderr.strip()}")
    return proc


def tick_dir(config: codegen.BuildConfig | None = None) -> Path:
    """The folder of ``config``'s generated tick (``hic_tick.c``, ``hic_tick_f32.c`` and their
    headers), its sources current: ``generated/`` for the paper's configuration (None), whose replay
    header is checked too (``check_replay``), else the configuration's cache folder (an arm of its
    own: the tick generated for that arm)."""
    config = codegen.BuildConfig() if config is None else config
    codegen.library("hic_tick", config)  # the sources are current
    gen = codegen.config_dir(config)
    if config.is_default:
        check_replay(gen)
    return gen


def cross_compile(out_dir: Path, source: Path | None = None,
                  config: codegen.BuildConfig | None = None) -> Path:
    """``hic_tick_f32.c`` of ``config`` (``tick_dir``; None: the paper's) for the target, with
    -Wdouble-promotion -Werror and -fstack-usage (``source``: another float32 tick of the same
    interface, e.g. ``tick_source_without_tank``'s)."""
    gen = tick_dir(config)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    obj = out_dir / "hic_tick_f32.o"
    src = gen / "hic_tick_f32.c" if source is None else Path(source)
    _run(["arm-none-eabi-gcc", *STRICT, *TARGET_OPT, *TARGET_FLAGS, "-fstack-usage", "-c", src,
          "-o", obj])
    return obj


def tick_source_without_tank(out_dir: Path) -> Path:
    """The paper's float32 tick generated from the graph without the energy tank's link
    (``build_tick(tank=False)``: the tick as it was before the tank, same inputs and state) into
    ``out_dir``, by the one code generator: the reference the tank's cost is measured against."""
    from hic_sym.arm.params import ArmParams
    from hic_sym.control.tick import build_tick

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    codegen.write_units({"hic_tick": [build_tick(ArmParams.paper(), name="hic_tick", tank=False)]},
                        out_dir,
                        "without-the-tank", {"tick": "without the tank's graph"})
    return out_dir / "hic_tick_f32.c"


def check_replay(gen: Path) -> Path:
    """``hic_tick_replay.h`` in ``gen``, or BuildError if it is missing or was recorded for another
    ``hic_tick.c`` (it is written by ``python build.py``, a step above the simulator)."""
    header = Path(gen) / "hic_tick_replay.h"
    if not header.is_file():
        raise codegen.BuildError(f"{header} is missing: run python build.py")
    m = re.search(r'#define HIC_REPLAY_TICK_SHA256 "([0-9a-f]*)"', header.read_text())
    current = codegen.sha256_hex((Path(gen) / "hic_tick.c").read_bytes())
    if m is None or m.group(1) != current:
        raise codegen.BuildError(
            f"{header} was recorded for another hic_tick.c (stale): run python build.py")
    return header


def build_firmware(out_dir: Path, tank: bool = False, source: Path | None = None) -> Path:
    """The replay firmware (ELF) for QEMU's mps2-an386; ``tank``: with the energy tank on
    (``-DHIC_TANK``, replay.c: tank = 1, E_t0 = 0.06 J of 0.3, so that its scaling acts, 0.5 at the
    start); ``source``: ``cross_compile``'s."""
    out_dir = Path(out_dir)
    tick = cross_compile(out_dir, source)
    gen = codegen.generated_dir()
    objs = [tick]
    for src in ("replay.c", "startup.c"):
        obj = out_dir / src.replace(".c", ".o")
        _run(["arm-none-eabi-gcc", *STRICT, *TARGET_FLAGS, "-fstack-usage", "-DHIC_TARGET",
              *(["-DHIC_TANK"] * tank),
              f"-I{gen}", "-c", FIRMWARE / src, "-o", obj])
        objs.append(obj)
    elf = out_dir / "replay.elf"
    _run(["arm-none-eabi-gcc", *TARGET_FLAGS, "-nostartfiles", "-T", FIRMWARE / "mps2_an386.ld",
          "--specs=nosys.specs",
          *objs, "-lm", "-o", elf])
    return elf


def parse_replay(text: str):
    """(tau (ticks, n), fault (ticks,), latched (ticks,), counts (ticks,), calibration) from the
    replay program's output; raises ValueError if it did not finish."""
    if not text.strip().endswith("OK"):
        raise ValueError(f"the replay did not finish:\n{text[-500:]}")
    calib = int(re.search(r"^calib ([0-9a-f]{8})", text, re.M).group(1), 16)
    rows = [line.split()[1:] for line in text.splitlines() if line.startswith("tick ")]
    words = np.array([[int(w, 16) for w in r] for r in rows], dtype=np.uint32)
    vals = words[:, :-1].copy().view(np.float32).astype(float)
    return vals[:, :-2], vals[:, -2], vals[:, -1], words[:, -1].astype(int), calib


@dataclass(frozen=True)
class FirmwareRun:
    """The replay on the emulated target: outputs per tick, instructions per tick, sizes (bytes)."""

    tau: np.ndarray
    fault: np.ndarray
    latched: np.ndarray
    instructions: np.ndarray
    tick_text: int
    tick_data: int
    tick_bss: int
    tick_stack: int
    heap_symbols: tuple[str, ...]


def run_firmware(out_dir: Path, timeout: float = 120.0, tank: bool = False,
                 source: Path | None = None) -> FirmwareRun:
    """The replay on QEMU (``build_firmware``'s ``tank`` and ``source``): outputs, instructions a
    tick, sizes."""
    elf = build_firmware(out_dir, tank, source)
    proc = _run(["qemu-system-arm", "-machine", "mps2-an386", "-cpu", "cortex-m4", "-nographic",
                 "-monitor", "none",
                 "-serial", "none", "-semihosting-config", "enable=on,target=native", "-icount",
                 "shift=0",
                 "-kernel", elf], timeout=timeout)
    # semihosting prints to stderr
    tau, fault, latched, counts, calib = parse_replay(proc.stdout + proc.stderr)
    instructions = counts * CALIBRATION_INSTRUCTIONS / calib
    size = _run(
        ["arm-none-eabi-size", Path(out_dir) / "hic_tick_f32.o"]).stdout.splitlines()[1].split()
    su = (Path(out_dir) / "hic_tick_f32.su").read_text()
    stack = max(int(line.split("\t")[1]) for line in su.splitlines() if line.strip())
    nm = _run(["arm-none-eabi-nm", elf]).stdout
    heap = tuple(sorted({m for m in re.findall(r"\b(malloc|_malloc_r|_sbrk|free|calloc|realloc)\b",
                                               nm)}))
    return FirmwareRun(tau, fault, latched, instructions, int(size[0]), int(size[1]), int(size[2]),
                       stack, heap)


def run_host_replay(out_dir: Path, double: bool = False, tank: bool = False) -> tuple:
    """The same replay program built for the host (float32 build, or the double one; ``tank`` as
    ``build_firmware``'s): parse_replay's tuple."""
    import os

    gen = codegen.generated_dir()
    codegen.library("hic_tick")
    check_replay(gen)
    exe = Path(out_dir) / (("replay64" if double else "replay32") + ("_tank" if tank else ""))
    src = gen / ("hic_tick.c" if double else "hic_tick_f32.c")
    _run([os.environ.get("CC", "cc"), *STRICT, *(["-DHIC_DOUBLE"] if double else []),
          *(["-DHIC_TANK"] * tank),
          f"-I{gen}", FIRMWARE / "replay.c",
          src, "-o", exe, "-lm"])
    return parse_replay(_run([exe]).stdout)


@dataclass(frozen=True)
class TickTiming:
    """The host's timing of one hic_tick over many ticks (``firmware/host_timing.c``), in ns:
    (median, p99.9, max) for the recorded ticks, the random ones (NaN and Inf included) and all, the
    clock's own cost (an empty timed region: included in every figure), and how many ticks faulted
    with bit 1."""

    build: str
    ticks: int
    recorded: tuple[int, int, int]
    random: tuple[int, int, int]
    all: tuple[int, int, int]
    clock: tuple[int, int, int]
    invalid: int
    flags: tuple[str, ...]


def host_tick_timing(out_dir: Path, double: bool = True, ticks: int = 1_000_000) -> TickTiming:
    """Build ``firmware/host_timing.c`` against the double (or float32) tick, not
    position-independent, with ``$HIC_SYM_CFLAGS`` (default -O3), run it and parse its report.
    Raises ``BuildError`` if a tick's torque or state was not finite."""
    import os

    if ticks < 10 or ticks > 50_000_000:
        raise ValueError(f"ticks must be in [10, 5e7], got {ticks!r}")
    codegen.library("hic_tick")  # the sources are current
    gen = codegen.generated_dir()
    check_replay(gen)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    exe = out_dir / ("host_timing64" if double else "host_timing32")
    flags = [*codegen.user_cflags(), "-std=c99", "-Wall", "-Wextra", "-Werror",
             f"-DHIC_TIMING_TICKS={int(ticks)}",
             *(["-DHIC_DOUBLE"] if double else [])]
    _run([os.environ.get("CC", "cc"), *flags, f"-I{gen}", FIRMWARE / "host_timing.c",
          gen / ("hic_tick.c" if double else "hic_tick_f32.c"), "-o", exe, "-lm"])
    proc = subprocess.run([str(exe)], capture_output=True, text=True, timeout=600)
    if proc.returncode != 0 or not proc.stdout.strip().endswith("OK"):
        raise codegen.BuildError(
            f"{exe} failed (a non-finite torque or state?):\n{proc.stdout[-500:]}{proc.stderr}")
    rows = {line.split()[0]: line.split()[1:] for line in proc.stdout.splitlines() if line.strip()}

    def stats(key):
        return tuple(int(v) for v in rows[key][1:4])

    return TickTiming("double" if double else "float32", int(ticks), stats("recorded"),
                      stats("random"), stats("all"),
                      stats("clock"), int(rows["invalid"][0]), tuple(flags))


@dataclass(frozen=True)
class ObjectFacts:
    """What ``hic_tick_f32.o`` for the target is: its sections (bytes), the deepest frame
    ``-fstack-usage`` gives (bytes), the symbols it needs from outside (``undefined``), the
    double-precision routines it calls (none expected), and the compile with ``WARNINGS``: its flags
    and what the compiler said (empty: clean)."""

    text: int
    data: int
    bss: int
    stack: int
    undefined: tuple[str, ...]
    double_routines: tuple[str, ...]
    warning_flags: tuple[str, ...]
    warnings: str

    @property
    def single_precision_only(self) -> bool:
        return set(self.undefined) <= SINGLE_LIBM and not self.double_routines


def object_facts(out_dir: Path, config: codegen.BuildConfig | None = None) -> ObjectFacts:
    """``ObjectFacts`` of the float32 tick of ``config`` (None: the paper's) cross-compiled into
    ``out_dir`` (``cross_compile``'s object, and a compile with ``WARNINGS`` that does not stop at
    the first)."""
    obj = cross_compile(out_dir, config=config)
    size = _run(["arm-none-eabi-size", obj]).stdout.splitlines()[1].split()
    su = obj.with_suffix(".su").read_text()
    stack = max(int(line.split("\t")[1]) for line in su.splitlines() if line.strip())
    undefined = tuple(sorted(re.findall(r"^\s+U (\w+)$", _run(["arm-none-eabi-nm", obj]).stdout,
                                        re.M)))
    dis = _run(["arm-none-eabi-objdump", "-d", obj]).stdout
    doubles = tuple(sorted({m.group(0).split()[-1] for m in DOUBLE_ROUTINE.finditer(dis)}))
    flags = ["-std=c99", *TARGET_OPT, "-fno-math-errno", *WARNINGS, *TARGET_FLAGS]
    proc = subprocess.run(["arm-none-eabi-gcc", *[f for f in flags if f != "-Werror"], "-c",
                           str(tick_dir(config) / "hic_tick_f32.c"), "-o",
                           str(Path(out_dir) / "warnings.o")],
                          capture_output=True, text=True)
    said = (proc.stderr.strip() or ("" if proc.returncode == 0 else f"exit {proc.returncode}"))
    return ObjectFacts(int(size[0]), int(size[1]), int(size[2]), stack, undefined, doubles,
                       tuple(flags), said)
