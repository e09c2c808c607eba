"""The package's imports run one way where issue 21 broke a circle: read from the source with ast
(every import, at module level or inside a function), not from what happens to be imported."""

import ast
from pathlib import Path

import pytest

import hic_sym
from hic_sym import urdf
from hic_sym.params import ArmParams

SRC = Path(hic_sym.__file__).parent


def imported_modules(module: str) -> set[str]:
    """The hic_sym modules that ``hic_sym.<module>`` imports anywhere in its source."""
    out = set()
    for node in ast.walk(ast.parse((SRC / f"{module}.py").read_text())):
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            if node.module:
                out.add(node.module.split(".")[0])
            else:
                out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("hic_sym."):
            out.add(node.module.split(".")[1])
        elif isinstance(node, ast.Import):
            out.update(a.name.split(".")[1] for a in node.names if a.name.startswith("hic_sym."))
    return out


@pytest.mark.parametrize("lower, upper", [("params", "urdf"), ("animation", "plots")])
def test_the_lower_module_does_not_import_the_upper(lower, upper):
    assert upper in imported_modules(upper) | {upper} and lower in imported_modules(upper)
    assert upper not in imported_modules(lower), f"{lower} imports {upper}: the circle is back"


def test_the_reader_sees_an_import_inside_a_function(tmp_path, monkeypatch):
    """The check can fail: a lazy import inside a function counts."""
    (tmp_path / "lazy.py").write_text("def f():\n    from .urdf import read_urdf\n    return read_urdf\n")
    monkeypatch.setattr(f"{__name__}.SRC", tmp_path)
    assert imported_modules("lazy") == {"urdf"}


def test_the_readme_spelling_is_the_urdf_module():
    assert ArmParams.to_urdf is urdf.write_urdf and ArmParams.to_mjcf is urdf.write_mjcf
    assert ArmParams.from_urdf.__func__.__module__ == "hic_sym.urdf"
