"""The target's verification report (``hic-sym verify-target --out DIR``): one Markdown page with
the PIL equivalence (the tick on the emulated Cortex-M4F against the host, float32 and double), the
instructions a tick over the whole run and the worst case at a stated clock, the sizes and the
stack, the external symbols, the warnings, and the line coverage of ``hic_tick_f32.c``; with the
figure of host against target and the per-tick CSVs beside it. The figures are measured, each
checked against its bar in the page's last table (``BARS``); nothing is asserted here (the tests
assert the bars)."""

from __future__ import annotations

import datetime
import os
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hic_sym.codegen import build as codegen
from hic_sym.codegen.pil import Coverage, tick_coverage
from hic_sym.codegen.target import ObjectFacts, object_facts, tick_dir
from hic_sym.target.pil_run import Faults, PilResult, pil, run_ticks

__all__ = ["CLOCK_HZ", "PERIOD_S", "BARS", "Verification", "verify_target", "pil_figure", "bars",
           "write_pil"]

CLOCK_HZ = 168e6  # an STM32F4's Cortex-M4F at its top clock
PERIOD_S = 1e-3  # the tick's period (1 kHz)
# the target's bars (docs/verification.md): the worst tick (instructions), the stack high-water mark
# (bytes), float32 on the target against float32 on the host (N m), against double on the host: the
# hand (m) and the force (N)
BARS = {"instructions": 3900, "stack": 1024, "tau_same_precision": 1e-6, "hand": 0.05e-3,
        "force": 0.05}


@dataclass(frozen=True)
class Verification:
    """A verification report: where it is (``page``), the PIL runs it was made of (by name), the
    object's facts and the coverage."""

    page: Path
    runs: dict
    facts: ObjectFacts
    coverage: Coverage

    def unmet(self) -> str:
        """The bars not met, in a line."""
        unmet = [b for b, _, ok in bars(self.runs, self.facts) if not ok]
        return f"{len(unmet)} bar(s) not met" + (": " + "; ".join(unmet) if unmet else "")


def bars(runs: dict, facts: ObjectFacts) -> list[tuple[str, str, bool]]:
    """(bar, what was measured, met) for each of ``BARS`` over the runs (the worst of them)."""
    worst_ins = max(float(np.max(r.instructions)) for r in runs.values())
    stack = max(r.end.stack_from_top for r in runs.values())
    same = max(r.same.outputs["tau"] for r in runs.values())
    closed = max(r.against_host.tau for r in runs.values())
    hand = max(r.against_double.x for r in runs.values())
    force = max(r.against_double.F_e for r in runs.values())
    faults_equal = all(r.against_double.fault_ticks == 0 and r.against_host.fault_ticks == 0
                       for r in runs.values())
    latch_equal = all(r.against_double.latch_ticks == 0 and r.against_host.latch_ticks == 0
                      for r in runs.values())
    return [
        (f"worst tick <= {BARS['instructions']} instructions", f"{worst_ins:.0f}",
         worst_ins <= BARS["instructions"]),
        (f"stack high-water mark <= {BARS['stack']} B", f"{stack} B (whole program, painted)",
         stack <= BARS["stack"]),
        ("float32 target vs host, same inputs: max |dtau| <= "
         f"{BARS['tau_same_precision']:g} N m, or identical",
         f"{same:.3g} N m (closed loop: {closed:.3g} N m)", same <= BARS["tau_same_precision"]),
        (f"target vs double: hand within {BARS['hand'] * 1e3:g} mm", f"{hand * 1e3:.3g} mm",
         hand <= BARS["hand"]),
        (f"target vs double: force within {BARS['force']:g} N", f"{force:.3g} N",
         force <= BARS["force"]),
        ("fault bits and latch identical on every tick",
         "identical" if faults_equal and latch_equal else "differ",
         faults_equal and latch_equal),
        ("only single-precision libm routines, no double-precision routine",
         ", ".join(facts.undefined),
         facts.single_precision_only),
        ("-Wall -Wextra -Werror -Wdouble-promotion -Wconversion clean",
         "clean" if not facts.warnings else "warnings",
         not facts.warnings),
    ]


def pil_figure(r: PilResult):
    """Host against target over the run: joint angles, hand, force, torque (target, host in the same
    precision, double), the fault bits, and the histogram of the instructions a tick."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(3, 2, figsize=(11, 9), constrained_layout=True)
    t = r.target.t
    styles = (("target", r.target, "C0", "-"), (f"host {r.precision}", r.host, "C1", "--"),
              ("host double", r.double, "k", ":"))
    for name, run, color, ls in styles:
        ax[0, 0].plot(t, np.degrees(run.q), color=color, ls=ls, lw=1, label=name)
        ax[0, 1].plot(t, run.x[:, 1] * 1e3, color=color, ls=ls, lw=1, label=name)
        ax[1, 0].plot(t, run.F_e[:, 1], color=color, ls=ls, lw=1, label=name)
        ax[1, 1].plot(t, run.tau, color=color, ls=ls, lw=1, label=name)
    ax[2, 0].step(t, r.target.fault.ravel(), where="post", color="C0", label="target")
    ax[2, 0].step(t, r.double.fault.ravel(), where="post", color="k", ls=":", label="host double")
    ax[2, 0].step(t, r.latched["target"] * 2, where="post", color="C3", lw=1, label="latched (x 2)")
    ax[2, 1].hist(r.instructions, bins=60, color="C0")
    ax[2, 1].axvline(BARS["instructions"], color="C3", ls="--", label=f"bar {BARS['instructions']}")
    titles = ("joint angles (deg)", "hand y (mm)", "force F_e,y (N)", "torques (N m)",
              "fault bits", "")
    for a, title in zip(ax.ravel(), titles):
        a.set_title(title, fontsize=10)
        a.set_xlabel("t (s)")
    ax[2, 1].set_title("instructions a tick on the target", fontsize=10)
    ax[2, 1].set_xlabel("instructions")
    ax[2, 1].set_yscale("log")
    for a in (ax[0, 1], ax[2, 0], ax[2, 1]):
        a.legend(fontsize=8)
    fig.suptitle(
        f"PIL, {r.target.scenario.label}, {r.precision}, tank {'on' if r.tank else 'off'}: "
        f"max |dtau| target-host {r.against_host.tau:.2g} N m, target-double "
        f"{r.against_double.tau:.2g} N m")
    return fig


def write_pil(r: PilResult, out_dir: Path, name: str = "pil") -> list[str]:
    """``name``.csv (``PilResult.to_csv``) and ``name``.png (``pil_figure``) into ``out_dir``:
    their names."""
    import matplotlib.pyplot as plt

    r.to_csv(Path(out_dir) / f"{name}.csv")
    fig = pil_figure(r)
    fig.savefig(Path(out_dir) / f"{name}.png", dpi=90)
    plt.close(fig)
    return [f"{name}.csv", f"{name}.png"]


def _tool(cmd) -> str:
    try:
        return subprocess.run(cmd, capture_output=True, text=True).stdout.splitlines()[0].strip()
    except (OSError, IndexError):
        return "unknown"


def _row(cells) -> str:
    """A Markdown table row of ``cells``."""
    return "| " + " | ".join(str(c) for c in cells) + " |"


def _equivalence_rows(runs: dict) -> list[str]:
    head = ("run", "against", "max \\|dq\\| (rad)", "max \\|dx\\| (mm)", "max \\|dF_e\\| (N)",
            "max \\|dtau\\| (N m)", "ticks, fault bits differ", "ticks, latch differs")
    rows = [_row(head), "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for name, r in runs.items():
        for against, e in ((f"host {r.precision}", r.against_host),
                           ("host double", r.against_double)):
            rows.append(_row((name, against, f"{e.q:.3g}", f"{e.x * 1e3:.3g}", f"{e.F_e:.3g}",
                              f"{e.tau:.3g}", e.fault_ticks, e.latch_ticks)))
    return rows


def _timing_rows(runs: dict) -> list[str]:
    rows = ["| run | ticks | min | median | max | worst at 168 MHz | share of the 1 ms period |",
            "| --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for name, r in runs.items():
        ins = r.instructions
        worst = float(ins.max()) / CLOCK_HZ
        rows.append(_row((name, ins.size, f"{ins.min():.0f}", f"{np.median(ins):.0f}",
                          f"{ins.max():.0f}", f"{worst * 1e6:.1f} µs",
                          f"{100 * worst / PERIOD_S:.1f} %")))
    return rows


def _body(cov: Coverage) -> str:
    body = cov.functions.get("hic_tick__f0")
    rest = ", ".join(f"`{f}` ({e} of {n})" for f, (e, n) in cov.functions.items()
                     if f != "hic_tick__f0")
    return (
        "The tick's body, `hic_tick__f0`: "
        f"{f'{body[0]} of {body[1]} lines' if body else 'not found'}; the functions not wholly "
        f"executed (the generated API's helpers a device need not call): {rest or 'none'}. "
        "Line coverage of straight-line code: the faults' ternaries sit on "
        "lines executed either way.")


def _histogram_rows(runs: dict, width: int = 50) -> list[str]:
    """Ticks per bin of ``width`` instructions, a column a run."""
    lo = int(min(r.instructions.min() for r in runs.values()) // width * width)
    hi = int(max(r.instructions.max() for r in runs.values()) // width * width + width)
    edges = np.arange(lo, hi + width, width)
    counts = {n: np.histogram(r.instructions, edges)[0] for n, r in runs.items()}
    rows = ["| instructions | " + " | ".join(f"ticks, {n}" for n in runs) + " |",
            "| --- | " + " | ".join("---:" for _ in runs) + " |"]
    for i in range(len(edges) - 1):
        if any(c[i] for c in counts.values()):
            rows.append(f"| {edges[i]}–{edges[i + 1]} | "
                        + " | ".join(str(c[i]) for c in counts.values()) + " |")
    return rows


def _arm_line(r: PilResult) -> str:
    """The arm and where the inputs came from, in a sentence."""
    arm = r.target.params
    which = ("the paper's 3-link arm" if r.config.is_default
             else f"an arm of {arm.n} joints ({', '.join(arm.names())})")
    return (
        f"The tick of {which}, generated for it (`{tick_dir(r.config) / 'hic_tick_f32.c'}`); its "
        f"inputs each tick, the defaults `hic-sym export c` compiles in: {r.defaults.source}.")


def _header(first: PilResult) -> list[str]:
    """The page's title, who wrote it with which tools, and the arm."""
    sha = codegen.sha256_hex((tick_dir(first.config) / "hic_tick_f32.c").read_bytes())[:12]
    return [
        "# Target verification report", "",
        f"Written by `hic-sym verify-target` on {datetime.date.today().isoformat()} for "
        f"`hic_tick_f32.c` (SHA-256 {sha}); {_tool(['arm-none-eabi-gcc', '--version'])}, "
        f"{_tool(['qemu-system-arm', '--version'])}, "
        f"host {_tool([os.environ.get('CC', 'cc'), '--version'])}.", "", _arm_line(first), "",
    ]


def _pil_section(runs: dict) -> list[str]:
    """The PIL runs: the scenario and its faults, each run against the host's and double."""
    first = next(iter(runs.values()))
    f = first.faults
    return [
        "## Processor in the loop", "",
        f"The {first.target.scenario.label} scenario, {first.target.t[-1]:g} s, "
        f"{len(first.target.t)} ticks, the tick ({first.precision}) on QEMU's mps2-an386 "
        "(Cortex-M4F) closing the loop with the plant on the host; faults injected: a NaN force "
        f"sample at tick {', '.join(map(str, f.nan)) or 'none'}, the sensor's counter stopped for "
        f"{f.stall[1]} ticks from tick {f.stall[0]}, the reset line at ticks "
        f"{', '.join(map(str, f.resets)) or 'none'}. The same loop, the same faults, closed on the "
        "host by the same source built by the host's compiler, and by "
        "`simulate(sampling=\"tick\")` in double:", "",
        *_equivalence_rows(runs), "",
    ]


def _same_inputs_section(runs: dict) -> list[str]:
    """The host's build fed the target's inputs, and why the two agree to the last bit."""
    head = ("run", "max \\|dtau\\| (N m)", "in ulps of the largest torque",
            "ticks with any output differing", "first")
    libm = "; ".join(
        f"{n}: {r.libm.differing} of {r.libm.evaluations} differ, by at most {r.libm.ulps:.3g} ulp"
        for n, r in runs.items())
    return [
        "The host's build fed the very inputs the target received (its own state carried):", "",
        _row(head), "| --- | ---: | ---: | ---: | ---: |",
        *(_row((n, f"{r.same.outputs['tau']:.3g}", f"{r.same.tau_ulps:.3g}",
                f"{r.same.ticks_differing} of {len(r.inputs)}", r.same.first_tick))
          for n, r in runs.items()), "",
        "Why it holds to the last bit: the float32 tick computes its sines and cosines itself "
        "(`codegen.float32.TRIG`: Cephes' reduction and polynomials, the same operations on every "
        "target) and writes `fminf` and `fmaxf` inline; the rest (`sqrtf`, `floorf`, +, -, *, /) "
        "is exactly rounded in both C libraries and on both FPUs, and both compilers evaluate the "
        "same operations in the same order (C99, no contraction into fused multiply-adds). The C "
        "libraries' own `sinf` and `cosf` would not do: the target's newlib 3.3 (fdlibm's "
        "kernels) and the host's glibc differ in the last place on the run's angles (each joint "
        "angle and their partial sums q1 + q2, ..., of every tick, asked through the same "
        f"servers): {libm}.", "",
        "![Host against target](pil.png)", "",
    ]


def _timing_section(runs: dict) -> list[str]:
    """The instructions a tick, their worst case at the clock, and their histogram."""
    return [
        "## Execution time", "",
        "Instructions a tick on the target, every tick of the run (SysTick under `-icount "
        "shift=6`, calibrated by a loop of known length, the clock's own cost taken off); the "
        "worst case at 168 MHz assumes one cycle an instruction, a lower bound on silicon (flash "
        "wait states, the FPU's 14-cycle divide and square root): at two cycles an instruction "
        "the share doubles.", "",
        *_timing_rows(runs), "", *_histogram_rows(runs), "",
    ]


def _memory_section(runs: dict, facts: ObjectFacts) -> list[str]:
    """The object's sections, its deepest frame, and each run's stack high-water marks."""
    return [
        "## Memory", "",
        "| what | bytes |", "| --- | ---: |",
        f"| `hic_tick_f32.o` .text | {facts.text} |", f"| .data | {facts.data} |",
        f"| .bss | {facts.bss} |",
        f"| deepest frame (-fstack-usage, hic_tick) | {facts.stack} |",
        *(_row((f"stack high-water mark, painted, {n}: below the call / whole program",
                f"{r.end.stack_from_call} / {r.end.stack_from_top}"))
          for n, r in runs.items()), "",
    ]


def _symbols_section(facts: ObjectFacts) -> list[str]:
    """The external symbols, the precision of the libm routines, and the compiler's warnings."""
    warnings = ("clean (no warning)." if not facts.warnings
                else f"\n\n```\n{facts.warnings[:3000]}\n```")
    return [
        "## Symbols, precision, warnings", "",
        f"External symbols the object needs: {', '.join(f'`{s}`' for s in facts.undefined)} "
        f"(single-precision libm only: {'yes' if facts.single_precision_only else 'NO'}); "
        f"double-precision routines called: {', '.join(facts.double_routines) or 'none'}.", "",
        f"`arm-none-eabi-gcc {' '.join(facts.warning_flags)}`: " + warnings,
        "",
    ]


def _coverage_section(cov: Coverage) -> list[str]:
    """The lines of the tick's source the target's runs executed."""
    return [
        "## Coverage", "",
        f"Lines of `hic_tick_f32.c` executed by the target's runs ({', '.join(cov.runs)}), "
        "measured by gcov on the host build of the same source fed the same inputs: "
        f"{cov.executed} of {cov.lines} ({cov.percent:.1f} %). {_body(cov)}", "",
    ]


def _bars_section(runs: dict, facts: ObjectFacts) -> list[str]:
    """Each of ``BARS``, what was measured, and whether it was met."""
    return [
        "## Bars", "",
        "| bar | measured | met |", "| --- | --- | --- |",
        *(_row((b.replace("|", "\\|"), m, "yes" if ok else "**no**"))
          for b, m, ok in bars(runs, facts)), "",
    ]


def _page(runs: dict, facts: ObjectFacts, cov: Coverage) -> str:
    lines = [
        *_header(next(iter(runs.values()))),
        *_pil_section(runs),
        *_same_inputs_section(runs),
        *_timing_section(runs),
        *_memory_section(runs, facts),
        *_symbols_section(facts),
        *_coverage_section(cov),
        *_bars_section(runs, facts),
    ]
    return "\n".join(lines)


def verify_target(out_dir: Path, runs: dict | None = None, scenario="hic", jla: bool = True,
                  origin="given", **overrides) -> Verification:
    """Write the report into ``out_dir``: ``report.md``, ``pil.png`` (the first run's figure) and a
    per-tick CSV of each PIL run (``pil.csv``, the first; ``pil_<name>.csv``, the others). ``runs``:
    {name: PilResult}, all of one arm (None: ``scenario`` with ``overrides``, ``pil``'s: the arm as
    ``ctrl``, its gains, T, ..., the default faults placed in the run (``Faults.placed``), float32,
    with the energy tank off and on). Raises ``BuildError`` without the ARM toolchain or QEMU."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if runs is None:
        faults = Faults.placed(run_ticks(scenario, jla, **overrides))
        # the tank on at E_t0 = 0.06 J of 0.3 J, as the replay's: its scaling acts from the first
        # tick (0.5)
        runs = {"tank off": pil(scenario, jla, faults=faults, origin=origin,
                                **{**overrides, "tank": 0}),
                "tank on (E_t0 = 0.06 J of 0.3)": pil(scenario, jla, faults=faults, origin=origin,
                                                      **{**overrides, "tank": 1, "E_t0": 0.06})}
    configs = {r.config for r in runs.values()}
    if len(configs) != 1:
        raise ValueError(f"the runs of one report are of one arm, got {len(configs)}")
    config = configs.pop()
    with tempfile.TemporaryDirectory(prefix="hic_verify_") as work:
        facts = object_facts(Path(work), config)
        cov = tick_coverage(Path(work), {name: r.inputs for name, r in runs.items()}, config)
    for i, (name, r) in enumerate(runs.items()):
        if i == 0:
            write_pil(r, out_dir)  # pil.csv and the page's figure, pil.png
        else:
            r.to_csv(out_dir / f"pil_{name.replace(' ', '_')}.csv")
    page = out_dir / "report.md"
    page.write_text(_page(runs, facts, cov))
    return Verification(page, runs, facts, cov)
