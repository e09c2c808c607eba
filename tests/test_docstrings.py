"""The public API's docstrings, checked as python-control checks its own
(``control/tests/docstrings_test.py``).

The public API: the functions and classes of ``hic_sym.__all__`` and of the ``__all__`` of the
modules it re-exports (``paper``, ``tuning``, ``urdf``), with their classes' public methods (and
class and static methods) that the package defines, inherited ones included. For each:

(a) it has a docstring (a dataclass's generated ``Name(field, ...)`` is none);
(b) every parameter of its signature (but self or cls, ``*args``, ``**kwargs`` and ``_private``
    ones) is documented. The rule: the parameter is the head of an entry of an argument section of
    the docstring (Google ``Args:`` / ``Arguments:`` / ``Keyword Args:``, numpydoc ``Parameters`` or
    ``Other Parameters`` underlined with dashes; for a class also ``Attributes:``, its fields being
    its constructor's parameters), an entry's head being the names before its colon (``a, b: ...``,
    ``a (unit): ...``, ``a, b : type``), or failing that it is written as ``name`` (in double
    backticks) anywhere in the docstring. A name merely in the prose, or in the middle of another
    entry, is not documented.

The convention is numpydoc's (``test_one_docstring_convention``: no Google section title anywhere in
the package's docstrings); the rule (b) still reads both, so that it judges a docstring by its
entries alone.

And (c) the callables taking ``**kwargs`` (and the studies' dicts of overrides) refuse an unknown
keyword before any computation, with a TypeError or ValueError naming it.
"""

import dataclasses
import functools
import importlib
import inspect
import re
import tempfile

import pytest

import hic_sym

PUBLIC_MODULES = ("hic_sym", "hic_sym.studies.paper", "hic_sym.studies.tuning", "hic_sym.arm.urdf")

# Allowlists, empty now: a docstring another change is rewriting (PARALLEL) or one in a module whose
# bytes are in the generated sources' hash (REGENERATING: fixed with the next change that
# regenerates) may wait here as (callable, parameter), the parameter None for a missing docstring;
# an entry that passes the rule fails test_allowlist_is_current, so that it is removed with the fix.
# No xfail.
PARALLEL: dict = {}
REGENERATING: dict = {}
ALLOWLIST = {**PARALLEL, **REGENERATING}

SECTIONS = {"Args", "Arguments", "Keyword Args", "Parameters", "Other Parameters"}
NAMES = re.compile(r"\*{0,2}[A-Za-z_]\w*(\s*,\s*\*{0,2}[A-Za-z_]\w*)*")


def _ours(obj) -> bool:
    module = getattr(obj, "__module__", None) or ""
    return module == "hic_sym" or module.startswith("hic_sym.")


def public_callables() -> dict:
    """{label: (object, bound)}: the public functions and classes, and their classes' public
    methods (``bound``: the first parameter is the instance or the class), labelled where they
    are defined."""
    out = {}
    for modname in PUBLIC_MODULES:
        module = importlib.import_module(modname)
        for name in module.__all__:
            obj = getattr(module, name)
            if not (inspect.isfunction(obj) or inspect.isclass(obj)) or not _ours(obj):
                continue  # modules, constants, CasADi Functions
            label = f"{obj.__module__}.{obj.__qualname__}"
            out[label] = (obj, False)
            if inspect.isclass(obj):
                out.update(public_methods(obj, label))
    return out


def public_methods(cls, label: str) -> dict:
    """The public methods of ``cls`` the package defines, its own and those it inherits from the
    package's classes (a private base's included: ``ControllerGains`` has its methods from one), by
    MRO."""
    out, seen = {}, set()
    for klass in cls.__mro__:
        if not _ours(klass):
            continue  # object, Exception, Warning: not the package's API
        for attr, member in vars(klass).items():
            if attr.startswith("_") or attr in seen:
                continue
            seen.add(attr)
            if isinstance(member, (classmethod, staticmethod)):
                fn, bound = member.__func__, isinstance(member, classmethod)
            elif inspect.isfunction(member):
                fn, bound = member, True
            else:
                continue
            if _ours(fn):
                out[f"{label}.{attr}"] = (fn, bound)
    return out


CALLABLES = public_callables()


def docstring(obj) -> str:
    """The docstring the reader gets: a class's with its own ``__init__``'s; "" if there is none."""
    if inspect.isclass(obj):
        doc = vars(obj).get("__doc__") or ""
        if dataclasses.is_dataclass(obj) and doc.startswith(f"{obj.__name__}("):
            doc = ""  # the dataclass's generated signature, not a docstring
        init = vars(obj).get("__init__")
        if inspect.isfunction(init) and init.__doc__:
            doc += "\n\n" + inspect.cleandoc(init.__doc__)
        return inspect.cleandoc(doc)
    return inspect.cleandoc(obj.__doc__ or "")


def signature_parameters(obj) -> list[inspect.Parameter]:
    """The signature's parameters; none for an exception class without its own ``__init__``
    (BaseException's ``*args``, which has no signature inspect can read)."""
    try:
        return list(inspect.signature(obj).parameters.values())
    except ValueError:
        return []


def parameters(obj, bound: bool) -> list[str]:
    """The parameters to document: the signature's, but self or cls, ``*args``, ``**kwargs`` and
    ``_private``."""
    params = signature_parameters(obj)[1 if bound else 0:]
    return [p.name for p in params if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)
            and not p.name.startswith("_")]


def _indent(line: str) -> int:
    return len(line) - len(line.lstrip())


def _heads(head: str) -> set[str]:
    head = re.sub(r"\s*\([^)]*\)\s*$", "", head.strip())  # "a (unit)": the name
    return {n.strip().lstrip("*") for n in head.split(",")} if NAMES.fullmatch(head) else set()


def section_names(doc: str, is_class: bool = False) -> set[str]:
    """The names heading the entries of the docstring's argument sections (see the module's
    docstring)."""
    sections = SECTIONS | ({"Attributes"} if is_class else set())
    lines = doc.splitlines()
    rule = [i + 1 < len(lines) and re.fullmatch(r"\s*-{3,}\s*", lines[i + 1]) is not None
            for i in range(len(lines))]
    names: set[str] = set()
    for i, line in enumerate(lines):
        title = line.strip()
        # numpydoc: entries at the title's indent, up to the next title
        if rule[i] and title in sections:
            j = i + 2
            while j < len(lines) and not rule[j]:
                if lines[j].strip() and _indent(lines[j]) == _indent(line):
                    names |= _heads(lines[j].split(" : ")[0].split(":")[0])
                j += 1
        # Google: entries indented below the title
        elif title.endswith(":") and title[:-1] in sections:
            entry_indent = None
            for entry in lines[i + 1:]:
                if not entry.strip():
                    continue
                if _indent(entry) <= _indent(line):
                    break
                entry_indent = _indent(entry) if entry_indent is None else entry_indent
                if _indent(entry) == entry_indent and ":" in entry:
                    names |= _heads(entry.split(":")[0])
    return names


def failures(label: str) -> list[tuple[str, str | None]]:
    """(label, parameter) for each parameter of ``label`` the rule finds undocumented; (label, None)
    for no docstring."""
    obj, bound = CALLABLES[label]
    doc = docstring(obj)
    if not doc.strip():
        return [(label, None)]
    heads = section_names(doc, inspect.isclass(obj))
    return [(label, p) for p in parameters(obj, bound) if p not in heads and f"``{p}``" not in doc]


@pytest.mark.parametrize("label", sorted(CALLABLES))
def test_docstring_documents_every_parameter(label):
    found = [f for f in failures(label) if f not in ALLOWLIST]
    assert (label, None) not in found, f"{label} has no docstring"
    missing = [p for _, p in found]
    assert not missing, "; ".join(
        f"{label}: parameter {p!r} is not documented (an entry of its Args:/Parameters section, or "
        f"``{p}`` in the text)"
        for p in missing)


def test_allowlist_is_current():
    for label, param in ALLOWLIST:
        assert label in CALLABLES, f"allowlist entry {label}: no such public callable"
        if param is not None:
            obj, bound = CALLABLES[label]
            assert param in parameters(obj,
                                       bound), f"allowlist entry {label}: no parameter {param!r}"
        assert (label, param) in failures(label), (
            f"{label}: {'its docstring' if param is None else f'parameter {param!r}'} is "
            f"documented now: "
            "remove its allowlist entry")


def test_rule_reads_the_house_conventions():
    google = ("What.\n\nArgs:\n    a, b: two.\n    c (m): three; d: not a head.\n"
              "        e: a continuation.\n")
    numpy = (
        "What.\n\nParameters\n----------\nx_d, dx_d : casadi.SX\n    The reference.\ny : float\n\n"
        "Returns\n-------\nz : float\n")
    assert section_names(google) == {"a", "b", "c"}
    assert section_names(numpy) == {"x_d", "dx_d", "y"}
    assert section_names("What.\n\nAttributes:\n    f: a field.\n") == set()
    assert section_names("What.\n\nAttributes:\n    f: a field.\n", is_class=True) == {"f"}


BOGUS = "not_a_keyword_xyz"


@functools.cache
def _device():
    """One Device for the refusal checks (made before the spy is armed; a refused call leaves it
    as it was)."""
    return hic_sym.Device()


def _sweep(spec):
    from hic_sym.studies.sweep import sweep

    with tempfile.TemporaryDirectory() as out:
        return sweep(spec, out)


# label: a call with the unknown keyword's dict ``kw`` as keywords (or as the overrides the callable
# takes)
REFUSALS = {
    "hic_sym.sim.simulate.simulate": lambda kw: hic_sym.simulate("hic", **kw),
    "hic_sym.sim.simulate.simulate_batch": lambda kw: hic_sym.simulate_batch("hic", batch=[{}],
        **kw),
    "hic_sym.studies.tuning.tune": lambda kw: hic_sym.tune("hic", **kw),
    "hic_sym.studies.stability.stability_map": lambda kw: hic_sym.stability_map("hic", **kw),
    "hic_sym.control.gains.ControllerGains.with_changes":
        lambda kw: hic_sym.ControllerGains.paper().with_changes(**kw),
    "hic_sym.sim.device.Device.set": lambda kw: _device().set(**kw),
    "hic_sym.sim.device.Device.tick": lambda kw: _device().tick(**kw),
}
# the dicts of names the studies take in place of keywords
OVERRIDE_DICTS = {
    "simulate_batch's batch": lambda kw: hic_sym.simulate_batch("hic", batch=[kw]),
    "simulate with sampling='tick'": lambda kw: hic_sym.simulate("hic", sampling="tick", **kw),
    "simulate with metrics=True": lambda kw: hic_sym.simulate("hic", metrics=True, **kw),
    "tune's bounds": lambda kw: hic_sym.tune("hic", bounds={k: (1.0, 2.0) for k in kw}),
    "tune's weights": lambda kw: hic_sym.tune("hic", weights=kw),
    "tune's free": lambda kw: hic_sym.tune("hic", free=tuple(kw)),
    "tune with robust=3": lambda kw: hic_sym.tune("hic", robust=3, **kw),
    "sweep's spec": lambda kw: _sweep({"scenario": "hic", **kw}),
    "sweep's fixed": lambda kw: _sweep({"scenario": "hic", "runs": 2, "fixed": kw}),
    "EnvironmentRange.from_dict": lambda kw: hic_sym.EnvironmentRange.from_dict(kw),
}
# what a refused call must not have reached: a tuning, a study or a sweep takes minutes, and the
# check runs before them. (module, class or None, attribute) of every entry point that builds, loads
# or runs generated code or a CasADi Function.
NOT_REACHED = (
    *(("hic_sym.codegen.build", None, f) for f in
      ("generate", "build", "library", "extra_library", "library_f32", "load")),
    ("casadi", None, "external"),
    ("casadi", None, "integrator"),
    ("casadi", "Function", "__init__"),
    ("casadi", "Function", "__call__"),
    ("casadi", "Function", "call"),
    ("hic_sym.codegen.runtime", "CFunction", "__call__"),
    ("hic_sym.codegen.runtime", "CFunction", "eval"),
)
# labels whose call needs an object made before the spies are armed
SETUP = {"hic_sym.sim.device.Device.set": _device, "hic_sym.sim.device.Device.tick": _device}


class Reached(BaseException):
    """Raised by a spied entry point: a BaseException, so no ``except Exception`` in the package
    turns it into the refusal the test waits for."""


def _arm_spies(monkeypatch) -> list:
    """Replace every ``NOT_REACHED`` entry point by a spy that records its name and raises
    ``Reached``; the list of the names reached (empty while none is)."""
    reached = []
    for module, cls, attr in NOT_REACHED:
        target = importlib.import_module(module)
        target = target if cls is None else getattr(target, cls)
        name = ".".join(k for k in (module, cls, attr) if k)

        def spy(*args, _name=name, **kwargs):
            reached.append(_name)
            raise Reached(_name)

        monkeypatch.setattr(target, attr, spy)
    return reached


def test_spies_catch_a_run(monkeypatch):
    """The spies see a compiled and an interpreted run (else the refusal check proves nothing)."""
    import casadi

    reached = _arm_spies(monkeypatch)
    x = casadi.SX.sym("x")
    with pytest.raises(Reached):
        hic_sym.simulate("hic")
    with pytest.raises(Reached):
        casadi.Function("f", [x], [2 * x])
    assert reached, "the spies recorded nothing"


def test_every_kwargs_callable_is_checked():
    takes_kwargs = {label for label, (obj, _) in CALLABLES.items()
                    if any(p.kind is p.VAR_KEYWORD for p in signature_parameters(obj))}
    assert takes_kwargs == set(REFUSALS), (
        f"**kwargs callables without a refusal check: {takes_kwargs - set(REFUSALS)}")


@pytest.mark.parametrize("label", [*sorted(REFUSALS), *OVERRIDE_DICTS])
def test_unknown_keyword_is_refused(label, monkeypatch):
    """Refused with an error naming it, before anything is built, loaded or run (no timing: the
    spies on ``NOT_REACHED`` say whether the call got that far)."""
    call = REFUSALS.get(label) or OVERRIDE_DICTS[label]
    SETUP.get(label, lambda: None)()
    reached = _arm_spies(monkeypatch)
    try:
        call({BOGUS: 1.0})
    except Reached:
        pytest.fail(f"{label}: with the unknown keyword {BOGUS!r} the call reached {reached[0]} "
                    "before refusing it")
    except (TypeError, ValueError) as e:
        assert BOGUS in str(e), (
            f"{label}: the error for the unknown keyword {BOGUS!r} does not name it: {e}")
    else:
        pytest.fail(f"{label} accepted the unknown keyword {BOGUS!r}")
    assert not reached, f"{label}: reached {reached} before refusing {BOGUS!r}"


GOOGLE_TITLE = re.compile(
    r"\s*(Args|Arguments|Keyword "
    r"Args|Attributes|Returns|Raises|Yields|Example|Examples|Note|Notes):"
                          # a title alone on its line, or inline before its entries
                          r"(\s*|\s+\S.*)")


def package_docstrings():
    """(where, docstring) for every module, class and function docstring in ``src/hic_sym``, read
    from the sources (ast), private ones included: the convention holds for the next reader of any
    of them."""
    import ast
    from pathlib import Path

    root = Path(hic_sym.__file__).resolve().parent
    for path in sorted(root.rglob("*.py")):
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in [tree, *ast.walk(tree)]:
            if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
                doc = ast.get_docstring(node, clean=True)
                if doc:
                    yield f"{path.relative_to(root)}:{getattr(node, 'lineno', 1)}", doc


def test_one_docstring_convention():
    # numpydoc's titled, underlined sections; a Google "Args:" title anywhere in the package fails
    google = [f"{where}: {line.strip()}" for where, doc in package_docstrings()
              for line in doc.splitlines() if GOOGLE_TITLE.fullmatch(line)]
    assert not google, ("Google-style sections (write them as numpydoc's, underlined):\n"
                        + "\n".join(google))


def test_convention_check_catches_a_google_section():
    assert GOOGLE_TITLE.fullmatch("    Args:") and GOOGLE_TITLE.fullmatch("Returns:")
    assert not GOOGLE_TITLE.fullmatch("Parameters") and not GOOGLE_TITLE.fullmatch("    args: the "
                                                                                   "inputs")


ENTRY_HEAD = re.compile(
    r"\*{0,2}[A-Za-z_]\w*(\s*,\s*\*{0,2}[A-Za-z_]\w*)*(\s*\([^)]*\))?(\s+:\s+.*)?")
ENTRY_TITLES = {"Parameters", "Other Parameters", "Attributes"}


def stray_lines(doc: str) -> list[str]:
    """The lines of a numpydoc Parameters or Attributes section, at the section's indent, that are
    not an entry's head (``name``, ``a, b``, ``name (unit)``, ``name : type``): prose there reads as
    entries (numpydoc's sections run to the next title; Sphinx's napoleon makes such a line a
    parameter)."""
    lines = doc.splitlines()
    rule = [i + 1 < len(lines) and re.fullmatch(r"\s*-{3,}\s*", lines[i + 1]) is not None
            for i in range(len(lines))]
    bad = []
    for i, line in enumerate(lines):
        if rule[i] and line.strip() in ENTRY_TITLES:
            j = i + 2
            while j < len(lines) and not rule[j]:
                entry = lines[j]
                if (entry.strip() and _indent(entry) == _indent(line)
                        and not ENTRY_HEAD.fullmatch(entry.strip())):
                    bad.append(entry.strip())
                j += 1
    return bad


def test_numpydoc_sections_hold_only_entries():
    found = [f"{where}: {line[:70]}" for where, doc in package_docstrings()
             for line in stray_lines(doc)]
    assert not found, ("prose inside a Parameters/Attributes section (move it "
                       "above, or under Notes):\n" + "\n".join(found))


def test_stray_line_check_catches_prose():
    doc = ("What.\n\nParameters\n----------\nx : float\n    The x.\na, b (m)\n    Two.\n\n"
           "Raises ValueError on bad x.\n")
    assert stray_lines(doc) == ["Raises ValueError on bad x."]
    assert stray_lines(doc.replace("\nRaises", "\nNotes\n-----\nRaises")) == []
    assert GOOGLE_TITLE.fullmatch("Attributes: period (s); q0 (rad).")
