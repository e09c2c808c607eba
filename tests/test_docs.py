"""The documentation site, built as a user would (``sphinx-build -W -b html docs <out>``): warnings
are errors, every page exists, every public name of ``hic_sym`` is in the API reference with its
docstring, and every notebook page shows at least one figure.

The notebooks' outputs come from the execution cache (``docs/nbcache.py``). Under the test command
these tests run after the notebooks (the root ``conftest.py`` orders them so), and nbmake's
execution of each notebook is stored there: the build executes none
again. Run alone, the build executes them."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

import hic_sym

pytest.importorskip("sphinx", reason="the docs extra is not installed")
pytest.importorskip("myst_nb", reason="the docs extra is not installed")
pytest.importorskip("furo", reason="the docs extra is not installed")

REPO = Path(__file__).resolve().parents[1]
PAGES = ("index", "getting_started", "conventions", "simulate", "tuning", "stability", "device",
         "verification", "fmu", "safety",
         "architecture", "own_arm",
         "sweeps", "look",
         "audit", "benchmarks", "api")
NOTEBOOKS = sorted(p.stem for p in (REPO / "notebooks").glob("*.ipynb"))


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    out = tmp_path_factory.mktemp("site")
    # the notebooks' outputs: nbmake's execution in this session, or the build's own
    # (docs/nbcache.py)
    proc = subprocess.run([sys.executable, "-m", "sphinx", "-W", "-b", "html", "-q", "docs",
                           str(out)], cwd=REPO,
                          capture_output=True, text=True, timeout=2400)
    assert proc.returncode == 0, (proc.stdout[-4000:] + proc.stderr[-4000:])
    return out


def test_every_page_exists(site):
    for page in (*PAGES, *(f"notebooks/{nb}" for nb in NOTEBOOKS)):
        assert (site / f"{page}.html").is_file(), page
    index = (site / "index.html").read_text()
    for page in PAGES[1:]:
        assert f'href="{page}.html"' in index, page  # every page in the navigation


def test_every_public_name_is_in_the_api_reference_with_its_docstring(site):
    html = (site / "api.html").read_text()
    for name in hic_sym.__all__:
        if name.startswith("__"):
            continue
        obj = getattr(hic_sym, name)
        if type(obj).__name__ == "module":
            anchor = f'id="module-{obj.__name__}"'
            doc = obj.__doc__
        elif name == "PAPER_SCENARIOS":
            anchor, doc = 'id="hic_sym.sim.scenarios.PAPER_SCENARIOS"', "The paper"
        else:
            anchor, doc = f'id="{obj.__module__}.{obj.__qualname__}"', obj.__doc__
        assert anchor in html, name
        assert doc and doc.strip(), name
        # the description the page gives it: the text after the anchor, up to the next entry
        start = html.index(anchor)
        body = re.sub(r"<[^>]+>", " ", html[start:start + 4000].split("<dd>", 1)[-1].split("</dd>",
                1)[0])
        assert len(body.split()) >= 3, (name, body[:200])


def test_every_notebook_page_shows_a_figure(site):
    for nb in NOTEBOOKS:
        html = (site / "notebooks" / f"{nb}.html").read_text()
        figures = []
        for src in re.findall(r'<img[^>]+src="([^"]+)"', html):
            if src.startswith("data:image/"):
                figures.append(len(src))
            else:
                path = (site / "notebooks" / src).resolve()
                if path.is_file() and path.suffix in (".png", ".jpg", ".svg", ".gif"):
                    figures.append(path.stat().st_size)
        assert figures and max(figures) > 5000, f"{nb}: no figure on its page"
        # 03 shows a caught wrong verdict as its message, not a traceback
        assert "Traceback" not in html, nb
