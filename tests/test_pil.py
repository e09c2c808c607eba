"""Processor in the loop (issue 23): the float32 tick on the emulated Cortex-M4F closing the loop
with the plant on the host for the whole 4-s HIC + JLA run with faults injected, against the host's
float32 build and simulate(sampling="tick")'s double run; the instructions and the stack over the
run; the verification report. One report (two PIL runs: the energy tank off and on) is shared by
the module's tests."""

import csv
import os
import subprocess

import numpy as np
import pytest

from hic_sym.cli import main
from hic_sym.codegen import build as codegen
from hic_sym.codegen import pil as link
from hic_sym.codegen import target
from hic_sym.control import tick
from hic_sym.sim.simulate import simulate
from hic_sym.target import NO_FAULTS, Faults, pil, verify_target

TOOLS = target.missing_tools()
# as tests/test_device.py: without the toolchain these tests skip, saying why, unless
# HIC_SYM_REQUIRE_TARGET=1 (CI, where it installed it): there a missing tool is a failure
REQUIRE_TARGET = os.environ.get("HIC_SYM_REQUIRE_TARGET") == "1"
needs_tools = pytest.mark.skipif(TOOLS is not None and not REQUIRE_TARGET,
                                 reason=f"no ARM toolchain or QEMU: {TOOLS}")
# issue 38's bar on the worst tick over the PIL run (issue 23's was 4200)
ISSUE_38_INSTRUCTIONS = 3900


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    if TOOLS is not None and not REQUIRE_TARGET:
        pytest.skip(f"no ARM toolchain or QEMU: {TOOLS}")
    # HIC_SYM_VERIFY_OUT: a folder to keep the report in (CI's artefact), else a temporary one
    return verify_target(os.environ.get("HIC_SYM_VERIFY_OUT") or tmp_path_factory.mktemp("verify"))


@needs_tools
def test_the_whole_run_completes_with_first_contact_and_the_faults(report):
    """4001 ticks in each run, none diverged; the hand meets the wall; the NaN sample latches on its
    tick, the stopped counter is stale at the k_stale-th repeat, each reset clears the latch."""
    for name, r in report.runs.items():
        f = r.faults
        for run in (r.target, r.host, r.double):
            assert len(run.t) == 4001 and run.diverged is None, name
        fault, latched = r.target.fault.ravel().astype(int), r.latched["target"]
        assert np.abs(r.target.F_e[:f.nan[0], 1]).max() > 10.0  # in contact before the first fault
        assert fault[f.nan[0]] & 1 and latched[f.nan[0]] == 1 and latched[f.nan[0] - 1] == 0
        assert latched[f.resets[0]] == 0 and latched[f.resets[0] - 1] == 1
        # the counter's value repeats from stall[0]
        stale = f.stall[0] + int(tick.TICK_DEFAULTS["k_stale"]) - 1
        assert fault[stale] & tick.FAULT_STALE_SENSOR and not fault[stale
                - 1] & tick.FAULT_STALE_SENSOR
        assert latched[f.resets[1]] == 0 and latched[f.resets[1] - 1] == 1
        assert latched[-1] == 0


@needs_tools
def test_float32_target_against_float32_host(report):
    """Issue 23's bar, to the last bit: fed the very inputs the target received, the host's float32
    build gives the same outputs on every tick, and closed loop the two runs are identical. The tick
    carries its own sin and cos (``codegen.float32.TRIG``) because the two C libraries' differ in
    the last place on the run's angles (newlib's fdlibm kernels against glibc's; ``r.libm`` asks
    both), and -std=c99 keeps both compilers from contracting a * b + c into one rounding."""
    for name, r in report.runs.items():
        print(
            f"{name}: same inputs max |dtau| {r.same.outputs['tau']:.3g} N m "
            f"({r.same.tau_ulps:.3g} ulps), "
            f"{r.same.ticks_differing} ticks differ; closed loop {r.against_host}; the "
            f"libraries' sin and cos differ on {r.libm.differing} of {r.libm.evaluations}")
        assert r.same.ticks_differing == 0 and r.same.outputs["tau"] == 0.0
        assert r.same.outputs["fault"] == 0 and r.same.outputs["latched"] == 0
        e = r.against_host
        assert e.bitwise and e.tau == 0.0 and e.fault_ticks == 0 and e.latch_ticks == 0
        assert r.libm.evaluations == 10 * 4001 and r.libm.differing > 0  # why the tick has its own


@needs_tools
def test_float32_target_against_double_host(report):
    """Issue 23's bars: the hand within 0.05 mm and the force within 0.05 N over the run, the fault
    bits and the latch identical on every tick (measured: 1e-4 mm and 1e-3 N)."""
    for name, r in report.runs.items():
        e = r.against_double
        assert e.x <= 0.05e-3 and e.F_e <= 0.05, (name, e)
        assert e.fault_ticks == 0 and e.latch_ticks == 0, (name, e)
        assert not e.bitwise  # the check can fail: float32 against double is not bitwise


@needs_tools
def test_instructions_and_stack_over_the_whole_run(report):
    """Every tick's instructions (not a sample); the worst within issue 38's 3900 with the
    supervisor and the shaping's code on (measured 3727 tank off, 3722 on: fminf, fmaxf, sinf and
    cosf of the float32 tick are its own, inline, fminf and fmaxf one comparison where x wins, sqrtf
    the FPU's without errno, and the sines and cosines are the joint angles' alone, the rest by the
    addition formulas, ``arm.model.AngleTrig``; 4170 before those). The stack's high-water mark,
    painted, within issue 23's 1 KiB, and within a few words of the frame -fstack-usage gives (the
    painting sees the bytes written; the frame's size may include words the tick never writes)."""
    for name, r in report.runs.items():
        ins = r.instructions
        print(
            f"{name}: instructions min {ins.min():.0f} median {np.median(ins):.0f} max "
            f"{ins.max():.0f}; {r.end}")
        assert ins.size == 4001 and 0 < ins.min() <= np.median(ins) <= ins.max()
        assert ins.max() <= ISSUE_38_INSTRUCTIONS
        assert report.facts.stack - 16 <= r.end.stack_from_call < r.end.stack_from_top <= 1024


@needs_tools
def test_the_report_page(report):
    page = report.page.read_text()
    for head in ("## Processor in the loop", "## Execution time", "## Memory",
                 "## Symbols, precision, warnings",
                 "## Coverage", "## Bars"):
        assert head in page
    assert (report.page.parent / "pil.png").stat().st_size > 20000
    with (report.page.parent / "pil.csv").open() as f:
        rows = list(csv.reader(f))
    assert len(rows) == 4002 and rows[0][:3] == ["t", "injected", "instructions"]
    assert report.facts.single_precision_only and report.facts.data == report.facts.bss == 0
    assert report.facts.warnings == ""  # -Wall -Wextra -Wdouble-promotion -Wconversion: clean
    # measured 96.8 %: what is left is the generated API's helpers a device need not call (checkout,
    # work, ...)
    assert report.coverage.percent >= 90.0
    executed, lines = report.coverage.functions["hic_tick__f0"]  # the tick's body: every line
    assert executed == lines > 500


@needs_tools
def test_the_double_routine_check_can_fail(tmp_path):
    """The double build for the same target calls the double routines: the report's check sees
    them."""
    obj = tmp_path / "double.o"
    subprocess.run(["arm-none-eabi-gcc", *target.TARGET_FLAGS, "-std=c99", "-O2", "-c",
                    str(codegen.generated_dir() / "hic_tick.c"), "-o", str(obj)], check=True)
    dis = subprocess.run(["arm-none-eabi-objdump", "-d", str(obj)], capture_output=True,
                         text=True).stdout
    assert target.DOUBLE_ROUTINE.search(dis)


@needs_tools
def test_cli_pil_without_faults_is_simulate_tick(tmp_path):
    """`hic-sym pil` writes its CSV and figure; without faults its double run is
    simulate(sampling="tick")'s."""
    assert main(["--quiet", "pil", "--T", "0.5", "--no-faults", "--out", str(tmp_path)]) == 0
    with (tmp_path / "pil.csv").open() as f:
        rows = list(csv.DictReader(f))
    r = simulate("hic", sampling="tick", T=0.5)
    q = np.array([[float(row[f"double_q{i}"]) for i in (1, 2, 3)] for row in rows])
    # the CSV's 9 significant digits: <= 5e-9 relative
    np.testing.assert_allclose(q, r.q, rtol=1e-8, atol=1e-12)
    assert (tmp_path / "pil.png").is_file()


def test_bad_arguments_are_refused_by_name(tmp_path):
    with pytest.raises(ValueError, match="faults.nan"):
        Faults(nan=(5000,)).check(4001)
    with pytest.raises(ValueError, match="faults.stall"):
        Faults(stall=(10, -1)).check(4001)
    NO_FAULTS.check(1)
    with pytest.raises(ValueError, match="precision"):
        pil("hic", precision="half")
    with pytest.raises(ValueError, match="faults"):
        pil("hic", faults="nan")


def test_the_link_refuses_a_wrong_input_size(tmp_path):
    """The host's PIL server (stdio): its hello names its sizes; a wrong input vector is refused."""
    exe = link.build_pil_host(tmp_path)
    with link.TickLink([exe]) as ch:
        assert ch.real == np.dtype("<f4") and ch.calibration == 0
        with pytest.raises(ValueError, match="inputs must have"):
            ch.tick(np.zeros(ch.n_in + 1))
        out, counts = ch.tick(np.zeros(ch.n_in))
        assert out.size == ch.n_out and counts == 0
        assert ch.close() == link.LinkEnd(0, 0, 0)


def test_a_server_that_ends_or_stays_silent_is_refused(tmp_path):
    """The link's hello: a program that exits at once, or says nothing within the timeout, is a
    BuildError."""
    with pytest.raises(codegen.BuildError, match="ended early"):
        link.TickLink(["true"])
    with pytest.raises(codegen.BuildError, match="sent nothing"):
        link.TickLink(["sleep", "10"], timeout=0.3)


def test_the_committed_report_is_of_the_current_tick():
    """docs/verification/report.md (the page the documentation site shows) was written for the
    hic_tick_f32.c that python build.py generates now: its recorded SHA-256 is the source's.
    Refresh: hic-sym verify-target --out docs/verification."""
    import re
    from pathlib import Path

    page = (Path(__file__).resolve().parents[1] / "docs" / "verification" / "report.md").read_text()
    m = re.search(r"for `hic_tick_f32.c` \(SHA-256 ([0-9a-f]+)\)", page)
    current = codegen.sha256_hex((codegen.generated_dir() / "hic_tick_f32.c").read_bytes())
    assert m is not None and current.startswith(m.group(1)), (
        "docs/verification/report.md is stale: run hic-sym verify-target --out docs/verification")


ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]
FOUR_LINK = ROOT / "examples" / "four_link.urdf"
CIRCLE = ROOT / "examples" / "four_link_circle.toml"
# a gains file for the four-link arm, gains of its own (not the paper's): the inputs PIL sends must
# be these
FOUR_LINK_GAINS = {"W_v": [0.05, 0.08, 0.1, 0.12], "B_d": [180.0, 220.0], "K_d": [2500.0, 3500.0],
                   "M_d": [4.0, 6.0]}


def _gains_file(tmp_path):
    import json

    path = tmp_path / "gains.json"
    path.write_text(json.dumps({"scenario": "four_link_circle", "scenario_file": str(CIRCLE),
                                "jla": True,
                                "overrides": FOUR_LINK_GAINS}))
    return path


@needs_tools
def test_pil_of_another_arm_is_identical_to_its_host_build_on_every_tick(tmp_path):
    """The bar of PIL for any arm: the four-link arm's own tick (generated for it, 4 joints) on the
    target, with a gains file of its own and the default faults placed in a 1-s run, against the
    same source built for the host: every output identical on every tick, fed the same inputs and
    closed loop. The inputs sent are the gains file's, the scenario's S and its step h as dt, each
    in float32 (what export c compiles in); the libm probe asks the 4 angles and 3 partial sums of
    each tick."""
    from hic_sym import ArmParams, load_scenario_file
    from hic_sym.codegen.runtime import CFunction
    from hic_sym.studies.tuning import load_overrides

    arm = ArmParams.from_urdf(str(FOUR_LINK))
    sc = load_scenario_file(CIRCLE, arm.n)
    gains = load_overrides(_gains_file(tmp_path))
    ticks = 1001
    r = pil(sc, faults=Faults.placed(ticks), ctrl=arm, T=1.0, **gains)
    print(r.summary("four_link"))
    assert len(r.target.t) == ticks and r.target.q.shape[1] == 4 and r.target.diverged is None
    assert r.same.ticks_differing == 0 and r.same.outputs["tau"] == 0.0
    e = r.against_host
    assert e.bitwise and e.tau == 0.0 and e.q == 0.0 and e.fault_ticks == 0 and e.latch_ticks == 0
    # the faults acted: the NaN sample latched on its tick, the first reset cleared it
    assert (r.latched["target"][r.faults.nan[0]] == 1
            and r.latched["target"][r.faults.resets[0]] == 0)
    assert r.libm.evaluations == 2 * 7 * ticks
    # the inputs sent: the gains file's values, S = (1, 1) of the scenario, dt = its h, rounded to
    # float32
    layout = CFunction(codegen.library_f32("hic_tick", codegen.BuildConfig(ctrl=arm)), "hic_tick",
                       real=np.float32)
    at = 0
    for name in layout.names_in:
        size = layout.inputs[name].size
        want = {**FOUR_LINK_GAINS, "S": [1.0, 1.0], "dt": [sc.h]}.get(name)
        if want is not None:
            sent = r.inputs[:, at:at + size]
            assert np.array_equal(sent, np.tile(np.float32(want).astype(float), (ticks, 1))), name
        at += size
    assert (r.defaults.origins["W_v"] == "given"
            and r.defaults.origins["S"] == "the scenario four_link_circle")


@needs_tools
def test_cli_pil_runs_the_four_link_arm(tmp_path, capsys):
    """`hic-sym pil --urdf examples/four_link.urdf --scenario-file examples/four_link_circle.toml`:
    the command runs (0.5 s, no faults) and says the target and the host are identical; the CSV's
    target and host columns are the same digits, and its double run is simulate(sampling="tick")'s
    for the arm."""
    from hic_sym import ArmParams, load_scenario_file

    assert main(["--quiet", "pil", "--urdf", str(FOUR_LINK), "--scenario-file", str(CIRCLE),
                 "--T", "0.5", "--no-faults", "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert ("four_link_circle_jla: 501 ticks; max |dtau| target-host float32 0 N m "
            "(same inputs 0)" in printed)
    with (tmp_path / "pil.csv").open() as f:
        rows = list(csv.DictReader(f))
    cols = [k[len("target_"):] for k in rows[0] if k.startswith("target_")]
    assert len(rows) == 501 and "q4" in cols and "tau4" in cols
    assert all(row[f"target_{c}"] == row[f"host_{c}"] for row in rows for c in cols)
    arm = ArmParams.from_urdf(str(FOUR_LINK))
    ref = simulate(load_scenario_file(CIRCLE), sampling="tick", T=0.5, ctrl=arm)
    q = np.array([[float(row[f"double_q{i}"]) for i in range(1, 5)] for row in rows])
    np.testing.assert_allclose(q, ref.q, rtol=1e-8, atol=1e-12)  # the CSV's 9 significant digits


@needs_tools
def test_pil_of_a_two_joint_arm(tmp_path):
    """A 2-joint arm (no null space: z has no entries) on the target: identical to its host
    build."""
    from hic_sym import ArmParams, load_scenario_file

    arm = ArmParams.from_urdf(str(ROOT / "tests" / "data" / "double_pendulum.urdf"),
                              tip_offset=(0, 0, 0.2),
                              joint_limits={"joint1": (-3, 3), "joint2": (-3, 3)})
    sc = load_scenario_file(ROOT / "examples" / "double_pendulum_press.toml", arm.n)
    r = pil(sc, faults=None, ctrl=arm, T=0.5, M_d=(0.5, 0.5))
    assert r.target.q.shape == (501, 2) and r.target.z.shape == (501, 0)
    assert (r.same.ticks_differing == 0 and r.against_host.bitwise
            and r.libm.evaluations == 2 * 3 * 501)


@needs_tools
def test_verify_target_for_another_arm(tmp_path):
    """The report for the four-link arm (0.5-s runs): its own tick's source, the arm named, the
    inputs' source, coverage from the PIL runs alone (the replay is the paper arm's), every
    section."""
    from hic_sym import ArmParams, load_scenario_file

    arm = ArmParams.from_urdf(str(FOUR_LINK))
    v = verify_target(tmp_path, None, load_scenario_file(CIRCLE, arm.n), True, ctrl=arm, T=0.5)
    page = v.page.read_text()
    assert ("an arm of 4 joints (joint1, joint2, joint3, joint4)" in page
            and "generated/cache/" in page)
    assert "## Coverage" in page and "## Bars" in page and v.coverage.runs == tuple(v.runs)
    for r in v.runs.values():
        assert r.same.ticks_differing == 0 and r.against_host.bitwise and r.target.q.shape == (501,
                4)
    assert v.coverage.functions["hic_tick__f0"][0] == v.coverage.functions["hic_tick__f0"][1]


def test_faults_placed_in_a_run_of_any_length():
    """The 4-s run's defaults themselves for 4001 ticks; the same fractions of a 1-s run; refused,
    by name, for a run too short to hold them apart."""
    assert Faults.placed(4001) == Faults()
    f = Faults.placed(1001)
    assert f == Faults(nan=(375,), stall=(625, 15), resets=(400, 675))
    f.check(1001)
    with pytest.raises(ValueError, match="at least 301 ticks"):
        Faults.placed(300)


def test_pil_options_and_the_docs_agree():
    """docs/cli.md carries pil's and verify-target's options as their --help gives them
    (``cli.options_table``): a changed help or a changed page fails here. pil has no --sampling (it
    always runs the tick), and its --tick-param says it needs none."""
    from hic_sym.cli import command_parser, options_table

    page = (ROOT / "docs" / "cli.md").read_text()
    for command in ("pil", "verify-target"):
        assert options_table(command) in page, (
            f"docs/cli.md's table of {command}'s options is not its --help's")
    pil_help = command_parser("pil").format_help()
    assert ("[--sampling" not in pil_help
            and "needs --sampling tick" not in " ".join(pil_help.split()))
    assert ("--urdf" in pil_help and "--gains" in pil_help
            and "--urdf" in command_parser("verify-target").format_help())
