"""The docs' tables drawn from the code, written into their pages: ``python -m hic_sym.docs_tables``
rewrites each stale one in place (``--check``: only says which are stale, exit 1 if any).

Each table has one generator in the code (the gains' in ``control.gain_spec``, the ranges' in
``control.ranges``, the FMU's variables in ``codegen.fmu_variables``, the generated units' C
interfaces in ``codegen.export``); the tests hold every page to them, and this module is how a
change to a table (a gain appended to ``GAIN_SPECS``, a tick parameter) reaches the pages without a
hand's paste. A table is found by its header line and ends at the first blank line; the C
interfaces and the tick snippet's sizes in docs/simulate.md by their patterns.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

__all__ = ["DOCS", "tables", "inline_edits", "stale", "write"]

DOCS = Path(__file__).resolve().parents[2] / "docs"
"""The documentation's folder of a clone (the pages this module writes)."""


def tables() -> list[tuple[str, str]]:
    """(page, table) for every generated table, in the form its page holds."""
    from hic_sym.codegen.fmu_variables import docs_table as fmu_table
    from hic_sym.control.gain_spec import GAIN_RANGES
    from hic_sym.control.gain_spec import docs_table as gains_table
    from hic_sym.control.ranges import (
        INPUT_RANGES,
        STATE_RANGES,
        TANK_RANGES,
        TICK_INPUT_RANGES,
        TICK_RANGES,
        ranges_table,
    )

    ranges = (GAIN_RANGES, TANK_RANGES, TICK_RANGES, TICK_INPUT_RANGES, STATE_RANGES, INPUT_RANGES)
    return ([("gains.md", gains_table()), ("fmu.md", fmu_table())]
            + [("safety.md", ranges_table(t)) for t in ranges])


def inline_edits() -> list[tuple]:
    """(page, pattern, replacement: a string or a function of the match) for docs/simulate.md's
    drawn items: the controller's and the tick's C interfaces, and the tick snippet's buffer sizes
    and argument positions."""
    from hic_sym.codegen.export import c_interface
    from hic_sym.control.law import build_controller
    from hic_sym.control.tick import build_tick, state_size

    (c_ins, c_outs), (t_ins, t_outs) = c_interface(build_controller()), c_interface(build_tick())
    # each interface where the page prints it: the tick's is the one with its state
    edits = [("simulate.md", r"`q\[3\] dq\[3\] [^`]*`",
              lambda m: f"`{t_ins}`" if " xs[" in m.group(0) else f"`{c_ins}`"),
             ("simulate.md", r"`tau\[3\] ddq_cmd\[3\] [^`]*`",
              lambda m: f"`{t_outs}`" if " xs_next[" in m.group(0) else f"`{c_outs}`")]
    f = build_tick()
    n_in = sum(f.nnz_in(i) for i in range(f.n_in()))
    n_out = sum(f.nnz_out(i) for i in range(f.n_out()))
    xs = state_size(3)
    edits += [
        ("simulate.md", r"static float in\[\d+\], out\[\d+\], xs\[\d+\], xs_next\[\d+\];",
         f"static float in[{n_in}], out[{n_out}], xs[{xs}], xs_next[{xs}];"),
        ("simulate.md", r"arg\[\d+\] = xs; res\[\d+\] = xs_next",
         f"arg[{f.index_in('xs')}] = xs; res[{f.index_out('xs_next')}] = xs_next"),
        ("simulate.md", r"if \(\*res\[\d+\]\)", f"if (*res[{f.index_out('latched')}])"),
        ("simulate.md", r"\(\d+ doubles or floats for the paper's arm",
         f"({xs} doubles or floats for the paper's arm")]
    return edits


def _replace_table(text: str, table: str) -> str:
    """``text`` with the table whose header is ``table``'s first line replaced by ``table`` (a
    ValueError where the page has no such table)."""
    table = table.rstrip("\n")
    header = table.split("\n")[0] + "\n" + table.split("\n")[1]
    starts = [m.start() for m in re.finditer(re.escape(header), text)]
    # (the pages' tables of one kind share a header: the one to replace begins with a row of the
    # same first cell, whose other cells may have changed)
    first_cell = "|".join(table.split("\n")[2].split("|")[:2]) + "|"
    at = [s for s in starts if text.startswith(first_cell, s + len(header) + 1)]
    if not at:
        raise ValueError(f"no table beginning {first_cell!r} to replace")
    end = text.find("\n\n", at[0])
    return text[:at[0]] + table + (text[end:] if end >= 0 else "\n")


def _rewritten(docs: Path) -> dict[str, str]:
    """Every page as it should read: {page: text} for the pages this module writes."""
    pages = {}
    for page, table in tables():
        text = pages.get(page, (docs / page).read_text())
        pages[page] = _replace_table(text, table)
    for page, pattern, replacement in inline_edits():
        text = pages.get(page, (docs / page).read_text())
        if not re.search(pattern, text):
            raise ValueError(f"docs/{page}: nothing matches {pattern!r}")
        pages[page] = re.sub(pattern, replacement if callable(replacement)
                             else (lambda _m, r=replacement: r), text)
    return pages


def stale(docs: Path = DOCS) -> list[str]:
    """The pages whose drawn tables differ from the code's."""
    return [p for p, text in _rewritten(docs).items() if (docs / p).read_text() != text]


def write(docs: Path = DOCS) -> list[str]:
    """Rewrite the stale pages in place; the pages written."""
    out = []
    for page, text in _rewritten(docs).items():
        if (docs / page).read_text() != text:
            (docs / page).write_text(text)
            out.append(page)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hic_sym.docs_tables",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="only list the stale pages")
    a = ap.parse_args(argv)
    pages = stale() if a.check else write()
    verb = "stale" if a.check else "rewritten"
    print(f"docs {verb}: {', '.join(pages) or 'none'}")
    return 1 if a.check and pages else 0


if __name__ == "__main__":
    sys.exit(main())
