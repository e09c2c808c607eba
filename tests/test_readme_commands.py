"""Every ``hic-sym`` command shown in README.md and docs/*.md (fenced code blocks and inline code)
runs and exits 0, in a temporary folder (the repository's examples/ linked into it).

The substitution rule (docs/cli.md, "The commands in these pages are tested"):
- a synopsis line (with ``[``, ``{``, ``|`` or a capitalised placeholder such as DIR or SPEC.toml)
  is a template, not a command: ``hic-sym COMMAND --help`` is run instead (the command exists);
- commands that take minutes get small budgets from ``BUDGETS`` (flags appended, or a rewrite): the
  shapes stay the page's, only the horizon, the frame rate, the repeats or the run count shrink;
- ``--local-cluster N`` is dropped (no worker processes in the tests; the same runs, in-process);
- the output placeholder ``DIR`` alone (no other
  placeholder) becomes ``out/dir``, so the command runs;
- a bare ``hic-sym COMMAND`` in prose names the command: ``--help`` is run;
- tune runs as shown: every tune command on the pages converges within its budget, and must exit 0
  like the rest; the two that a test of tests/test_tuning.py already runs, word for word, with more
  checks (``COVERED``) are not run twice (the robust one takes about a minute);
- the pages' paths (examples/, tests/data/) are the repository's, linked into the folder;
- a command shown again with only another ``--out`` runs once.
"""

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
# per command: the flags appended so that it runs in seconds, and why
BUDGETS = {
    "simulate": ["--T", "0.4"],                    # a 0.4-s run instead of 4 s
    "animate": ["--T", "0.4", "--fps", "5"],       # 2 frames instead of 100 (89 s for 61 frames)
    # 6 min in full; its
    "bench": ["--quick", "--no-peers", "--only", "controller: compiled", "--no-tables"],
    # tables are run once, by test_cli.py::test_bench_command_writes_table_and_chart
}
# the README's tuning command (a range tuning with the tick's shaping, about 7 min on one core):
# tests/test_stability_cli.py runs it word for word
README_TUNE = ("tune --scenario hic --free W_v,B_d,K_d,M_d --walls 1e3:1e5 --delays 0:3 "
               "--mass-spread 0.3 --sampling tick --tick-param t_soft=0.3 "
               "--tick-param F_axes_only=1 --tick-param K_I=7 --out DIR")
# commands another test runs with these very arguments (and checks more than the exit code)
COVERED = {
    "tune --scenario hic --free W_v,B_d,K_d,M_d --nominal --out DIR":
        "test_tuning.py::test_cli_tune_readme_example_prints_the_warnings",
    "tune --scenario hic --free W_v --nominal --robust 32 --weight limits=1 "
    "--bound W_v=1e-3:10 --out DIR":
        "test_tuning.py::test_cli_docs_robust_example_converges",
    README_TUNE: "test_stability_cli.py::test_the_readme_range_tuning_holds_its_range",
}
PLACEHOLDER = re.compile(r"[\[{|]|\b[A-Z][A-Z0-9_]*(\.[a-z]+)?\b(?<!\bT)(?<!\bIC)(?<!\bHIC)")


def _commands() -> list[tuple[str, str]]:
    found = []
    for page in PAGES:
        text = page.read_text()
        blocks = re.findall(r"```[^\n]*\n(.*?)```", text, re.S)
        inline = re.findall(r"(?<!`)`(hic-sym [^`]+)`(?!`)",
                            re.sub(r"```.*?```", "", text, flags=re.S))
        lines = [ln for b in blocks for ln in b.splitlines()] + [
            " ".join(s.split()) for s in inline]
        for line in lines:
            for part in line.split("&&"):
                part = part.split("#")[0].strip()
                if part.startswith("hic-sym "):
                    found.append((f"{page.name}: {part}", part))
    # a command shown again with only another --out (the bench's, twice on one page) runs once
    out, seen = [], set()
    for label, cmd in sorted(set(found)):
        key = re.sub(r"--out \S+", "--out _", cmd)
        if key not in seen:
            seen.add(key)
            out.append((label, cmd))
    return out


COMMANDS = _commands()


def _budgeted(cmd: str, tmp: Path) -> list[str]:
    argv = shlex.split(cmd)[1:]
    sub = next((a for a in argv if not a.startswith("-")), None)
    if "--local-cluster" in argv:
        i = argv.index("--local-cluster")
        del argv[i:i + 2]
    if sub == "sweep":  # the spec, copied with runs = 4
        spec = next(a for a in argv[1:] if a.endswith(".toml"))
        small = tmp / ("small_" + Path(spec).name)
        small.write_text(re.sub(r"(?m)^runs\s*=.*$", "runs = 4", (ROOT / spec).read_text()))
        argv[argv.index(spec)] = str(small)
    return argv + BUDGETS.get(sub, [])


def test_the_pages_show_commands():
    shown = {c for _, c in COMMANDS}
    assert {"hic-sym " + c for c in COVERED} <= shown  # the covered commands are still the pages'
    subs = {shlex.split(c)[1] for _, c in COMMANDS}
    assert {"simulate", "tune", "animate", "sweep", "export", "bench", "reproduce"} <= subs, subs


@pytest.mark.slow
@pytest.mark.parametrize("cmd", [c for _, c in COMMANDS], ids=[i for i, _ in COMMANDS])
def test_each_command_exits_0(cmd, tmp_path):
    if cmd.replace("hic-sym ", "", 1) in COVERED:
        pytest.skip(f"run word for word by {COVERED[cmd.replace('hic-sym ', '', 1)]}")
    (tmp_path / "examples").symlink_to(ROOT / "examples")
    (tmp_path / "tests").symlink_to(ROOT / "tests")  # the public URDFs the pages load (tests/data)
    (tmp_path / "media").mkdir()  # the README writes its animation there, as in the repository
    cmd = re.sub(r"\bDIR\b(?!\.)", "out/dir", cmd) if not re.search(r"[\[{|]", cmd) else cmd
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src") + os.pathsep
           + os.environ.get("PYTHONPATH", "")}
    if PLACEHOLDER.search(cmd.replace("hic-sym", "", 1)) or len(shlex.split(cmd)) == 2:
        # a synopsis: the command exists and documents itself (COMMAND: the list)
        sub = shlex.split(cmd)[1]
        argv = [sub, "--help"] if sub.islower() or sub.startswith("-") else ["--help"]
    else:
        argv = _budgeted(cmd, tmp_path)
    proc = subprocess.run([sys.executable, "-m", "hic_sym", "--quiet", *argv], capture_output=True,
                          text=True, cwd=tmp_path, env=env, timeout=900)
    assert proc.returncode == 0, (
        f"{cmd!r} ran as {argv}: exit {proc.returncode}\n{proc.stderr[-2000:]}")
