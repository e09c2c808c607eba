"""The house's rules, read from the source with ast (every import, at module level or inside a
function), not from what happens to be imported: imports run one way, down a fixed order of layers
(parameters, symbols, Functions, generated C, the loaded library, results, studies, pictures, the
target's verification, bench, cli); no circle; no ``_private`` name imported across modules (tests
included); no module over 400 lines and no function over ~80 lines outside the listed exceptions.
Run as a script (``python tests/test_imports.py``) it prints the import graph by layer
(docs/architecture.md)."""

import ast
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "hic_sym"
TESTS = Path(__file__).resolve().parent

# the order: a module may import only modules before it (wing __init__ files hold docstrings only)
ORDER = (
    "errors",
    "layout",
    "progress",
    "control.ranges",
    "control.gain_spec",
    "arm.params",
    "arm.export",
    "arm.urdf_tree",
    "arm.urdf",
    "control.gains",
    "control.faults",
    "sim.environment",
    "sim.env_range",
    "sim.references",
    "sim.scenarios",
    "sim.scenario_file",
    "arm.model",
    "arm.regressor",
    "control.tank",
    "control.tasks",
    "control.law",
    "control.supervisor",
    "control.shaping",
    "control.tick",
    "sim.metrics",
    "sim.plant",
    "sim.closed_loop",
    "sim.horizon",
    "sim.device_horizon",
    "codegen.compiler",
    "codegen.config",
    "codegen.float32",
    "codegen.build",
    "codegen.export",
    "codegen.fmu_variables",
    "codegen.fmu",
    "codegen.fmu_plant",
    "codegen.target",
    "codegen.pil",
    "codegen.runtime",
    "codegen.lanes",
    "sim.library",
    "sim.step_size",
    "sim.results",
    "sim.overrides",
    "sim.runs",
    "sim.batch",
    "sim.device",
    "sim.simulate",
    "studies.paper",
    "studies.workspace",
    "studies.analysis",
    "studies.cost",
    "studies.tune_warnings",
    "studies.callbacks",
    "studies.closed_forms",
    "studies.linearize",
    "studies.stability_result",
    "studies.stability",
    "studies.monte_carlo",
    "studies.margin",
    "studies.tune_result",
    "studies.tune_search",
    "studies.tuning",
    "studies.sweep_spec",
    "studies.spec",
    "studies.sweep",
    "studies.logs",
    "studies.bags",
    "studies.fourier",
    "studies.identify",
    "studies.excite",
    "viz.animation",
    "viz.plots",
    "viz.explorer",
    "target.compare",
    "target.pil_run",
    "target.report",
    "target",
    "bench.timing",
    "bench.oracle",
    "bench.loops",
    "bench.peers",
    "bench.ops",
    "bench.suite",
    "bench.floor",
    "bench.throughput",
    "bench.lanes",
    "bench.report",
    "bench",
    "docs_tables",
    "staging",
    "flag_values",
    "options",
    "commands_run", "commands_device", "cli",
    "",
    "__main__",
)
LAYER = {
    "errors": "parameters",
    "layout": "parameters",
    "progress": "parameters",
    "control.ranges": "parameters",
    "control.gain_spec": "parameters",
    "arm.params": "parameters",
    "control.gains": "parameters",
    "sim.environment": "parameters, symbols",
    "sim.env_range": "parameters",
    "sim.references": "parameters, symbols",
    "sim.scenarios": "parameters",
    "sim.scenario_file": "parameters",
    "arm.model": "symbols",
    "arm.regressor": "symbols",
    "arm.export": "parameters",
    "arm.urdf_tree": "parameters",
    "arm.urdf": "parameters",
    "control.tank": "symbols",
    "control.tasks": "symbols",
    "control.faults": "symbols",
    "control.law": "symbols",
    "control.supervisor": "symbols",
    "control.shaping": "symbols",
    "control.tick": "symbols",
    "sim.plant": "symbols",
    "sim.closed_loop": "symbols",
    "sim.horizon": "symbols",
    "sim.metrics": "symbols",
    "sim.device_horizon": "symbols",
    "codegen.compiler": "generated C",
    "codegen.config": "generated C",
    "codegen.float32": "generated C",
    "codegen.build": "generated C",
    "codegen.export": "generated C",
    "codegen.fmu_variables": "generated C",
    "codegen.fmu": "generated C",
    "codegen.fmu_plant": "generated C",
    "codegen.runtime": "loaded library",
    "codegen.lanes": "loaded library",
    "codegen.target": "generated C",
    "codegen.pil": "generated C",
    "sim.library": "loaded library",
    "sim.step_size": "results",
    "sim.results": "results",
    "sim.overrides": "parameters",
    "sim.runs": "results",
    "sim.batch": "results",
    "sim.device": "results",
    "sim.simulate": "results",
    "staging": "cli", "commands_run": "cli", "commands_device": "cli",
    "options": "cli", "flag_values": "cli",
    "target.compare": "the target's verification",
    "target.pil_run": "the target's verification",
    "target.report": "the target's verification",
    "target": "the target's verification",
    "docs_tables": "the docs' tables",
}
# functions longer than ~80 lines, each with its reason
LONG_FUNCTIONS = {
    "arm.model.__init__": "the model written out once: M, C, G, fk, J, ID and the energy share "
                          "their products "
    "(cosines, D, Pc, Ps); split, they would be passed between pieces as a dozen arguments",
}
# modules longer than 400 lines, each with its reason
LONG_MODULES: dict = {}


def modules() -> dict[str, Path]:
    """Every module of the package by its dotted name below hic_sym ("" for the package itself)."""
    out = {}
    for f in sorted(SRC.rglob("*.py")):
        parts = f.relative_to(SRC).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = f
    return out


def imports_of(path: Path, name: str, known: set[str]) -> set[str]:
    """The package modules ``path`` (module ``name``) imports anywhere in its source."""
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1] if node.level > 1 else package
                target = ".".join([*base, *([node.module] if node.module else [])]).strip(".")
            elif (node.module or "").split(".")[0] == "hic_sym":
                target = ".".join(node.module.split(".")[1:])
            else:
                continue
            for a in node.names:
                sub = f"{target}.{a.name}".strip(".")
                out.add(sub if sub in known else target)
        elif isinstance(node, ast.Import):
            out.update(".".join(a.name.split(".")[1:]) for a in node.names if a.name.split(".")[0]
                       == "hic_sym")
    return out - {name}


def graph() -> dict[str, set[str]]:
    mods = modules()
    return {name: imports_of(path, name, set(mods)) for name, path in mods.items()}


def test_every_module_has_its_place():
    wings = {"arm", "control", "sim", "codegen", "studies", "viz"}
    assert set(modules()) - wings == set(ORDER), \
        "a module is missing from ORDER, or ORDER names one that is gone"


def test_wing_packages_import_nothing():
    g = graph()
    for wing in ("arm", "control", "sim", "codegen", "studies", "viz"):
        assert g[wing] == set(), (wing, g[wing])


def test_imports_run_one_way():
    g = graph()
    rank = {m: i for i, m in enumerate(ORDER)}
    wings = {"arm", "control", "sim", "codegen", "studies", "viz"}
    bad = [(m, d) for m, deps in g.items() if m in rank for d in deps if d not in wings and rank[d]
           >= rank[m]]
    assert not bad, f"imports against the order (module -> what it imports): {bad}"


def test_the_check_can_fail(tmp_path, monkeypatch):
    """A lower module importing a higher one, even lazily inside a function, is seen."""
    (tmp_path / "arm").mkdir()
    (tmp_path / "arm" / "model.py").write_text(
        "def f():\n    from hic_sym.sim.simulate import simulate\n")
    assert imports_of(tmp_path / "arm" / "model.py", "arm.model",
                      {"sim.simulate"}) == {"sim.simulate"}
    (tmp_path / "arm" / "model.py").write_text("from ..sim import runs\n")
    assert imports_of(tmp_path / "arm" / "model.py", "arm.model", {"sim.runs"}) == {"sim.runs"}


def _private_imports(path: Path) -> list[str]:
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and (node.level
                                                 or (node.module or "").startswith("hic_sym")):
            out += [
                f"{path.name}:{node.lineno} {a.name}"
                for a in node.names
                if a.name.startswith("_") and a.name != "__all__"
            ]
    return out


def test_no_private_name_crosses_a_module():
    found = [p for f in [*SRC.rglob("*.py"), *TESTS.rglob("*.py")] for p in _private_imports(f)]
    assert not found, found


def test_no_private_attribute_of_the_package_in_tests():
    """Tests use public seams: no ``module._name`` on a hic_sym module."""
    found = []
    for f in TESTS.rglob("*.py"):
        tree = ast.parse(f.read_text())
        aliases = {
            a.asname or a.name
            for n in ast.walk(tree)
            if isinstance(n, ast.ImportFrom) and (n.module or "").startswith("hic_sym")
            for a in n.names
        } | {"hic_sym"}
        found += [
            f"{f.name}:{n.lineno} {n.value.id}.{n.attr}"
            for n in ast.walk(tree)
            if isinstance(n, ast.Attribute)
            and isinstance(n.value, ast.Name)
            and n.value.id in aliases
            and n.attr.startswith("_")
            and not n.attr.startswith("__")
        ]
    assert not found, found


def line_length_limit() -> int:
    """The house's line length: pyproject.toml's ruff line-length (one number, read, not
    repeated)."""
    try:
        import tomllib
    except ImportError:  # Python 3.10
        import tomli as tomllib
    config = tomllib.loads((SRC.parents[1] / "pyproject.toml").read_text())
    return config["tool"]["ruff"]["line-length"]


def test_line_length():
    """Every line of the package, the tests, the examples, the benchmarks, the scripts and the
    notebooks' code cells is within the limit (ruff's E501, checked without ruff)."""
    import json

    root = SRC.parents[1]
    limit = line_length_limit()
    assert limit == 100
    files = [*root.glob("src/**/*.py"), *root.glob("tests/**/*.py"), *root.glob("examples/*.py"),
             *root.glob("benchmarks/*.py"), *root.glob("docs/*.py"), root / "build.py",
             root / "conftest.py"]
    long = [f"{f.relative_to(root)}:{i}" for f in files
            for i, line in enumerate(f.read_text().splitlines(), 1) if len(line) > limit]
    for nb in sorted(root.glob("notebooks/*.ipynb")):
        cells = json.loads(nb.read_text())["cells"]
        long += [f"{nb.relative_to(root)} cell {k}" for k, c in enumerate(cells)
                 if c["cell_type"] == "code"
                 and any(len(line.rstrip("\n")) > limit for line in c["source"])]
    assert not long, f"{len(long)} lines over {limit} characters: {long[:20]}"


def test_the_source_hash_reads_every_module_the_graphs_are_built_from():
    """codegen.build.GRAPH_MODULES: every package module codegen.build imports, directly or not, but
    the build's plumbing (its errors, progress, compiler and configuration), so that an edit to any
    module that shapes a generated graph marks the generated sources stale."""
    from hic_sym.codegen.build import GRAPH_MODULES

    plumbing = {"errors", "progress", "codegen.compiler", "codegen.config"}
    g, seen, todo = graph(), set(), ["codegen.build"]
    while todo:
        m = todo.pop()
        if m not in seen:
            seen.add(m)
            todo += sorted(g[m])
    hashed = {m.replace("/", ".") for m in GRAPH_MODULES}
    assert seen - plumbing <= hashed, f"not in GRAPH_MODULES: {sorted(seen - plumbing - hashed)}"
    gone = sorted(hashed - set(modules()))
    assert not gone, f"GRAPH_MODULES names no module: {gone}"


def test_every_module_is_in_the_api_reference():
    """docs/api.md documents every module of the package but the command line's own (its
    commands, options, flag values and staging: docs/cli.md is their page) and the progress
    line."""
    import re

    page = (TESTS.parent / "docs" / "api.md").read_text()
    documented = set(re.findall(r"automodule:: hic_sym\.?([\w.]*)", page))
    cli = {"", "__main__", "commands_device", "commands_run", "options", "flag_values", "staging",
           "progress"}
    missing = sorted(set(modules()) - documented - cli)
    assert not missing, f"not in docs/api.md: {missing}"


def test_module_and_function_sizes():
    long_modules = {n: len(p.read_text().splitlines()) for n, p in modules().items()}
    over = {n: k for n, k in long_modules.items() if k > 400 and n not in LONG_MODULES}
    assert not over, f"modules over 400 lines: {over}"
    long_functions = []
    for n, p in modules().items():
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                length = node.end_lineno - node.lineno + 1
                # ~80, a few lines of grace
                if length > 85 and f"{n}.{node.name}" not in LONG_FUNCTIONS:
                    long_functions.append((f"{n}.{node.name}", length))
    assert not long_functions, f"functions over ~80 lines: {long_functions}"


def test_the_readme_spelling_is_the_urdf_module():
    from hic_sym import ArmParams
    from hic_sym.arm import urdf

    assert ArmParams.to_urdf is urdf.write_urdf and ArmParams.to_mjcf is urdf.write_mjcf
    assert ArmParams.from_urdf.__func__.__module__ == "hic_sym.arm.urdf"


def architecture() -> str:
    """The import graph as markdown: each module in order, its layer, what it imports."""
    g = graph()
    rows = ["| module | layer | imports (from the package) |", "| --- | --- | --- |"]
    for m in ORDER:
        layer = LAYER.get(
            m,
            {"studies": "studies", "viz": "pictures", "bench": "bench", "cli": "cli"}.get(
                m.split(".")[0], "the package's top"
            ),
        )
        rows.append(
            f"| `hic_sym{'.' + m if m else ''}` | {layer} | {', '.join(sorted(g[m])) or '—'} |")
    return "\n".join(rows)


def test_docs_architecture_is_current():
    page = (TESTS.parent / "docs" / "architecture.md").read_text()
    assert architecture() in page, \
        "docs/architecture.md is stale: python tests/test_imports.py > the table there"


if __name__ == "__main__":
    sys.stdout.write(architecture() + "\n")
    pytest.main([__file__, "-q"])
