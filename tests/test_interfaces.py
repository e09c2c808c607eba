"""The interfaces between the pieces: the law takes a record and returns one (no out-parameters),
and no packed state is sliced by a hand-computed offset outside its ``Layout``."""

from __future__ import annotations

import ast
import dataclasses
import inspect
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from hic_sym.control import law, tank
from hic_sym.layout import Layout

SRC = Path(__file__).resolve().parents[1] / "src" / "hic_sym"
# the modules checked: every module of the package
PACKING = tuple(sorted(str(p.relative_to(SRC)) for p in SRC.rglob("*.py")))
# the names of sizes a hand-computed offset is made of
SIZES = {"n", "nf", "nx", "n_acc", "N_DELAY", "N_TANK_STATE", "N_TANK", "N_WALL", "N_REF"}


def _names(node) -> set[str]:
    return {x.id for x in ast.walk(node) if isinstance(x, ast.Name)}


def hand_offsets(source: str) -> list[tuple[int, str]]:
    """Packed-state offsets computed by hand:

    - subscripts whose index or slice bound is arithmetic on a size
      (``xk[2 * n + 1:2 * n + 1 + nf]``). A bare size (``s[:n]``, ``s[n:]``: a plant state's
      (q, dq), the package's one convention) is no offset; a constant one is the field's own
      (``F_past[:2]``, the latest reading);
    - a symbol sized by a sum with a size (``ca.SX.sym("s", 2 * n + N_TANK_STATE)``: a packed
      column's length);
    - offsets from a running sum of sizes (``np.cumsum([0] + sizes)``; a running sum of anything
      else, the links' absolute angles, is no offset)."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Subscript):
            parts = node.slice.elts if isinstance(node.slice, ast.Tuple) else [node.slice]
            bounds = [b for p in parts for b in ((p.lower, p.upper, p.step)
                                                 if isinstance(p, ast.Slice) else (p,))]
            if any(isinstance(b, ast.BinOp) and _names(b) & SIZES for b in bounds):
                out.append((node.lineno, ast.unparse(node)))
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
            size = node.args[1] if node.func.attr == "sym" and len(node.args) > 1 else None
            first = node.args[0] if node.args else None
            offsets = (node.func.attr == "cumsum" and isinstance(first, ast.BinOp)
                       and isinstance(first.left, ast.List))
            if (isinstance(size, ast.BinOp) and isinstance(size.op, ast.Add)
                    and _names(size) & SIZES) or offsets:
                out.append((node.lineno, ast.unparse(node)))
    return out


@pytest.mark.parametrize("module", PACKING)
def test_no_hand_computed_offset_outside_the_layouts(module):
    found = hand_offsets((SRC / module).read_text())
    assert not found, f"{module}: packed-state offsets computed by hand (use a Layout): {found}"


def test_the_offset_check_can_fail():
    assert hand_offsets("sk, F = xk[:2 * n], xk[2 * n + 1:2 * n + 1 + nf]") == [
        (1, "xk[:2 * n]"), (1, "xk[2 * n + 1:2 * n + 1 + nf]")]
    assert hand_offsets("q, dq, F = s[:n], s[n:], F_past[:2]") == []
    assert hand_offsets('sa = ca.SX.sym("s", 2 * n + N_TANK_STATE)') == [
        (1, "ca.SX.sym('s', 2 * n + N_TANK_STATE)")]
    assert hand_offsets('s = ca.SX.sym("s", 2 * n)') == []
    assert hand_offsets("offs = np.cumsum([0] + sizes).tolist()") == [
        (1, "np.cumsum([0] + sizes)")]
    assert hand_offsets("theta = np.cumsum(q)") == []  # the links' absolute angles


def test_the_check_covers_every_module():
    for path in SRC.rglob("*.py"):
        assert str(path.relative_to(SRC)) in PACKING, path
    assert len(PACKING) > 80


def test_the_law_takes_records_and_mutates_none():
    params = inspect.signature(law.law_expr).parameters
    assert len(params) <= 4, f"law_expr takes {len(params)} arguments: {list(params)}"
    for cls in (law.LawInputs, law.LawTerms, law.SafetyLayer, law.ControllerTerms, tank.TankLink,
                Layout):
        assert dataclasses.is_dataclass(cls) and cls.__dataclass_params__.frozen, cls.__name__
    # the law on a TankLink leaves it as it was and returns the tank's terms
    from hic_sym.arm.model import ArmModel
    from hic_sym.arm.params import ArmParams

    st = law.state_symbols(3)
    link = tank.TankLink(ca.SX.sym("gamma"), ca.SX.sym("budget", 2), 1.0)
    before = dataclasses.astuple(link)
    terms = law.law_expr(ArmModel(ArmParams.paper()), law.LawInputs(**st, g=law.gain_symbols(3)),
                         link)
    assert [str(v) for v in dataclasses.astuple(link)] == [str(v) for v in before]
    assert terms.power is not None and terms.dissipation is not None and terms.gamma is not None


def test_a_layout_splits_packs_and_refuses():
    lay = Layout.of(s=4, k=1, F_past=2)
    v = np.arange(7.0)
    parts = lay.split(v)
    assert lay.size == 7 and lay.index("F_past") == 5 and list(parts["s"]) == [0, 1, 2,
            3] and parts["k"][0] == 4
    assert np.array_equal(lay.pack(parts, np.concatenate), v)
    with pytest.raises(KeyError, match="no field 'x' in the layout"):
        lay["x"]
    with pytest.raises(ValueError, match="field 'k' is missing or unknown"):
        lay.pack({"s": v[:4], "F_past": v[5:]}, np.concatenate)
    with pytest.raises(ValueError,
                       match="Layout field k: the size must be a whole number >= 0, got -1"):
        Layout.of(k=-1)
    with pytest.raises(ValueError, match="a field name appears twice"):
        Layout((("k", 1), ("k", 2)))
