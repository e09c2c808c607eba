
from __future__ import annotations

import ctypes
import hashlib
import json
import logging
import os
import re
import shlex
import shutil
import subprocess
import tempfile
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca

from hic_sym.arm.model import ArmModel
from hic_sym.arm.params import ArmParams
from hic_sym.codegen.float32 import to_float32
from hic_sym.control.gains import ControllerGains
from hic_sym.control.law import build_controller
from hic_sym.control.tick import build_tick
from hic_sym.sim.closed_loop import LOG_NAMES, build_closed_loop, build_horizon, build_plant_step, check_logs

__all__ = ["UNITS", "FLOAT32_UNITS", "DEFAULT_CFLAGS", "HicSymWarning", "StaleBuildWarning", "FallbackWarning",
           "BuildError", "BuildConfig", "user_cflags", "cflags", "compiler", "source_hash", "generated_dir",
           "config_dir", "unit_functions", "sha256_hex", "generate", "compile_unit", "build", "library",
           "extra_library", "library_f32", "load", "unit_function_names"]

log = logging.getLogger("hic_sym")

UNITS = ("hic_controller", "hic_model", "hic_closed_loop", "hic_tick")
# the package modules (paths from the package's root) whose source shapes the generated graphs
_GRAPH_MODULES = ("control/ranges", "arm/params", "control/gains", "arm/model", "control/law", "control/tick",
                  "sim/environment", "sim/references", "sim/closed_loop", "codegen/build", "codegen/float32")
FLOAT32_UNITS = ("hic_tick",)  # also written as <unit>_f32.c / .h, casadi_real = float
DEFAULT_CFLAGS = "-O3"
_FIXED_CFLAGS = ("-std=c99", "-fPIC", "-shared", "-fvisibility=hidden", "-DGCC_HASCLASSVISIBILITY")


class HicSymWarning(UserWarning):
    """Base class of the package's warnings."""


class StaleBuildWarning(HicSymWarning):
    """Generated sources or a compiled library did not match their inputs and were rebuilt."""


class FallbackWarning(HicSymWarning):
    """The compiled backend could not be built; the interpreted Function is used instead."""


class BuildError(RuntimeError):
    """Generating or compiling failed (for example, no C compiler)."""


@dataclass(frozen=True)
class BuildConfig:
    """What the generated code is specialised to.

    Attributes:
        ctrl: the controller's arm model.
        plant: the simulated plant's arm (None: the controller's).
        N: number of steps of the full-horizon Function (T = N h; h is a run-time input).
        uncertain_plant: the plant's masses, centres of mass and inertias are an input.
        sampling: "stage" (the controller at every RK4 stage) or "zoh" (once per step, held).
        logs: the logs the closed loop computes (``sim.closed_loop.LOG_NAMES`` order; default all).
    """

    ctrl: ArmParams = field(default_factory=ArmParams.paper)
    plant: ArmParams | None = None
    N: int = 4000
    uncertain_plant: bool = False
    sampling: str = "stage"
    logs: tuple[str, ...] = LOG_NAMES

    def __post_init__(self) -> None:
        if not isinstance(self.N, int) or self.N < 1:
            raise ValueError(f"N must be a positive whole number of steps, got {self.N!r}")
        object.__setattr__(self, "logs", check_logs(self.logs))
        if self.plant == self.ctrl:
            object.__setattr__(self, "plant", None)

    @property
    def is_default(self) -> bool:
        return self == BuildConfig()

    def describe(self) -> dict:
        return {
            "ctrl": self.ctrl.as_dict(),
            "plant": None if self.plant is None else self.plant.as_dict(),
            "N": self.N,
            "uncertain_plant": self.uncertain_plant,
            "sampling": self.sampling,
            **({} if self.logs == LOG_NAMES else {"logs": list(self.logs)}),
            "gains_default": ControllerGains.paper(self.ctrl.n).__dict__,
        }


def user_cflags() -> list[str]:
    """The optimisation flags the user chose: $HIC_SYM_CFLAGS (default -O3)."""
    return shlex.split(os.environ.get("HIC_SYM_CFLAGS", DEFAULT_CFLAGS))


def cflags() -> list[str]:
    """The compiler flags for a library: $HIC_SYM_CFLAGS (default -O3), then the fixed ones (C99, a
    shared library, only the ``hic_*`` API exported: see the module's docstring)."""
    return user_cflags() + list(_FIXED_CFLAGS)


def compiler() -> str:
    return os.environ.get("CC", "cc")


def _digest(payload: dict, modules: tuple[str, ...] = ()) -> str:
    """SHA-256 of ``payload``, the CasADi version and the package modules that build the graphs."""
    here = Path(__file__).parents[1]  # the package's root
    payload = {
        **payload,
        "casadi": ca.__version__,
        "modules": {m: hashlib.sha256((here / f"{m}.py").read_bytes()).hexdigest() for m in (*_GRAPH_MODULES, *modules)},
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def source_hash(config: BuildConfig) -> str:
    """SHA-256 of everything that shapes the generated sources."""
    return _digest({"config": config.describe()})


def generated_dir() -> Path:
    """Where the paper's configuration lives: $HIC_SYM_GENERATED, else the repository's
    ``generated/`` when running from a checkout, else a user cache folder."""
    env = os.environ.get("HIC_SYM_GENERATED")
    if env:
        return Path(env)
    repo = Path(__file__).resolve().parents[3]  # src/hic_sym/codegen/build.py in a checkout
    if (repo / "pyproject.toml").is_file() and (repo / "generated").is_dir():
        return repo / "generated"
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "hic_sym" / "generated"


def config_dir(config: BuildConfig) -> Path:
    base = generated_dir()
    return base if config.is_default else base / "cache" / source_hash(config)[:16]


def _renamed(fn: ca.Function, name: str) -> ca.Function:
    """A copy of an SX Function under another name (the exported C symbol)."""
    sx_in = fn.sx_in()
    return ca.Function(name, sx_in, fn.call(sx_in), fn.name_in(), fn.name_out())


def unit_functions(config: BuildConfig) -> dict[str, list[ca.Function]]:
    """The Functions of each generated unit."""
    model = ArmModel(config.ctrl)
    loop = build_closed_loop(config.ctrl, config.plant, config.uncertain_plant, config.sampling, config.logs)
    return {
        "hic_controller": [build_controller(config.ctrl, name="hic_controller")],
        "hic_model": [_renamed(f, f"hic_{k}") for k, f in model.functions.items()],
        "hic_closed_loop": [
            _renamed(loop.step, "hic_step"),
            build_horizon(loop, config.N, name="hic_horizon"),
            *(_renamed(f, f"hic_{f.name()}") for f in build_plant_step(config.plant or config.ctrl)),
        ],
        "hic_tick": [build_tick(config.ctrl, name="hic_tick")],
    }


_FUNC_DEF = re.compile(r"^((?:static |CASADI_SYMBOL_EXPORT )*[A-Za-z_][\w \*]*?\b\w+)\(([^()]*)\)\s*\{[ \t]*$",
                       re.MULTILINE)


def _mark_parameters_used(src: str) -> str:
    """Open every function body with ``(void)param;`` so that the CasADi templates' unused work
    pointers and ``mem`` arguments compile under -Wall -Wextra -Werror (CasADi issue #2014)."""

    def fix(match: re.Match) -> str:
        names = []
        for decl in match.group(2).split(","):
            decl = decl.strip()
            if decl and decl != "void":
                names.append(re.findall(r"\w+", decl)[-1])
        used = "".join(f" (void){name};" for name in names)
        return f"{match.group(1)}({match.group(2)}) {{{used}"

    return _FUNC_DEF.sub(fix, src)


def atomic_write(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def sha256_hex(data: bytes) -> str:
    """The SHA-256 of ``data`` as hex: how the manifest and the build stamps name a file's content."""
    return hashlib.sha256(data).hexdigest()


_sha = sha256_hex  # the old private name, still used by tests/test_safety.py until it moves to sha256_hex


def generate(config: BuildConfig | None = None, out_dir: Path | None = None) -> dict:
    """Generate every unit's C source and the manifest into ``out_dir``; returns the manifest."""
    config = BuildConfig() if config is None else config
    out_dir = config_dir(config) if out_dir is None else Path(out_dir)
    manifest = _write_units(unit_functions(config), out_dir, source_hash(config), config.describe())
    return manifest


def _write_units(units: dict[str, list[ca.Function]], out_dir: Path, digest: str, describe: dict) -> dict:
    """Generate each unit's C source and header (prefix ``<unit>_``, the hash embedded) and the
    manifest into ``out_dir``, every file written atomically; returns the manifest."""
    files = {}
    with tempfile.TemporaryDirectory() as tmp:
        for unit, fns in units.items():
            cg = ca.CodeGenerator(f"{unit}.c", {"prefix": f"{unit}_", "with_header": True})
            for fn in fns:
                cg.add(fn)
            cg.generate(tmp + os.sep)
            src = _mark_parameters_used((Path(tmp) / f"{unit}.c").read_text()).encode()
            src += (
                f"\n/* hic_sym: SHA-256 of the inputs these sources were generated from */\n"
                f"CASADI_SYMBOL_EXPORT const char* {unit}_source_hash(void);\n"
                f'const char* {unit}_source_hash(void) {{ return "{digest}"; }}\n'
            ).encode()
            hdr = (Path(tmp) / f"{unit}.h").read_bytes()
            hdr += f"\nconst char* {unit}_source_hash(void);\n".encode()
            atomic_write(out_dir / f"{unit}.c", src)
            atomic_write(out_dir / f"{unit}.h", hdr)
            files[unit] = {
                "sha256": sha256_hex(src),
                "functions": [fn.name() for fn in fns],
                "lines": src.count(b"\n"),
            }
            if unit in FLOAT32_UNITS:
                src32 = to_float32(src.decode()).encode()
                if digest.encode() not in src32:
                    raise BuildError(f"the float32 rewrite of {unit}.c changed its embedded hash")
                hdr32 = hdr.replace(b"#define casadi_real double", b"#define casadi_real float")
                atomic_write(out_dir / f"{unit}_f32.c", src32)
                atomic_write(out_dir / f"{unit}_f32.h", hdr32)
                files[unit]["float32"] = {"sha256": sha256_hex(src32), "header_sha256": sha256_hex(hdr32)}
    manifest = {
        "source_hash": digest,
        "casadi": ca.__version__,
        "default_cflags": DEFAULT_CFLAGS,
        "fixed_cflags": list(_FIXED_CFLAGS),
        "config": describe,
        "units": files,
    }
    atomic_write(out_dir / "manifest.json", (json.dumps(manifest, indent=2, sort_keys=True) + "\n").encode())
    return manifest


def compile_unit(c_path: Path, so_path: Path, flags: list[str] | None = None) -> None:
    """Compile one source into a shared library (temporary name, then an atomic rename)."""
    flags = cflags() if flags is None else flags
    cc = compiler()
    if shutil.which(cc) is None:
        raise BuildError(f"no C compiler: {cc!r} was not found (set $CC)")
    so_path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=so_path.parent, prefix=f".{so_path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        cmd = [cc, *flags, str(c_path), "-o", tmp, "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise BuildError(f"compiling {c_path.name} failed ({' '.join(cmd)}):\n{proc.stderr.strip()}")
        os.chmod(tmp, 0o755)
        os.replace(tmp, so_path)
    finally:
        Path(tmp).unlink(missing_ok=True)
    stamp = {"source_sha256": sha256_hex(c_path.read_bytes()), "cflags": flags, "cc": cc}
    atomic_write(so_path.with_suffix(".json"), json.dumps(stamp, indent=2).encode())


def _library_hash(so_path: Path, unit: str) -> str | None:
    try:
        lib = ctypes.CDLL(str(so_path))
        fn = getattr(lib, f"{unit}_source_hash")
    except (OSError, AttributeError):
        return None
    fn.restype = ctypes.c_char_p
    return fn().decode()


def _sources_reason(config: BuildConfig, out_dir: Path, units: tuple[str, ...] = UNITS,
                    expected: str | None = None) -> str | None:
    """Why the sources of ``units`` in out_dir cannot be used as they are, or None if they are current."""
    manifest_path = out_dir / "manifest.json"
    if not manifest_path.is_file():
        return f"no generated sources in {out_dir}"
    try:
        manifest = json.loads(manifest_path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        return f"unreadable manifest {manifest_path}: {exc}"
    expected = source_hash(config) if expected is None else expected
    if manifest.get("source_hash") != expected:
        return (f"generated sources in {out_dir} are stale: manifest hash "
                f"{str(manifest.get('source_hash'))[:12]}, expected {expected[:12]}")
    for unit in units:
        c_path = out_dir / f"{unit}.c"
        if not c_path.is_file():
            return f"{c_path} is missing"
        info = manifest["units"].get(unit)
        if info is None:
            return f"the manifest in {out_dir} does not list {unit}"
        if sha256_hex(c_path.read_bytes()) != info["sha256"]:
            return f"{c_path} differs from the manifest (edited by hand?)"
        if "float32" in info:
            f32 = out_dir / f"{unit}_f32.c"
            if not f32.is_file() or sha256_hex(f32.read_bytes()) != info["float32"]["sha256"]:
                return f"{f32} is missing or differs from the manifest (edited by hand?)"
    return None


def _library_reason(unit: str, out_dir: Path) -> str | None:
    """Why the compiled library of ``unit`` cannot be loaded as it is, or None if it can."""
    so_path = out_dir / "lib" / f"{unit}.so"
    stamp_path = so_path.with_suffix(".json")
    if not so_path.is_file() or not stamp_path.is_file():
        return "missing"
    stamp = json.loads(stamp_path.read_text())
    if stamp.get("source_sha256") != sha256_hex((out_dir / f"{unit}.c").read_bytes()):
        return f"stale: {so_path.name} was compiled from another version of {unit}.c"
    if stamp.get("cflags") != cflags():
        return f"stale: {so_path.name} was compiled with flags {stamp.get('cflags')}, now {cflags()}"
    return None


def build(config: BuildConfig | None = None, out_dir: Path | None = None, force: bool = False) -> Path:
    """Generate (if needed, or ``force``) and compile every unit; returns the folder."""
    config = BuildConfig() if config is None else config
    out_dir = config_dir(config) if out_dir is None else Path(out_dir)
    reason = _sources_reason(config, out_dir)
    if force or reason is not None:
        if reason is not None and (out_dir / "manifest.json").is_file():
            warnings.warn(f"{reason}; regenerating", StaleBuildWarning, stacklevel=2)
        generate(config, out_dir)
    f32 = tuple(f"{u}_f32" for u in FLOAT32_UNITS) if config.is_default else ()
    for unit in UNITS + f32:
        _compiled_current(unit, out_dir, force)
    return out_dir


def _compiled_current(unit: str, out_dir: Path, force: bool = False) -> Path:
    """Compile ``<unit>.c`` in out_dir if its library is missing or stale (saying why), or if ``force``."""
    why = None if force else _library_reason(unit, out_dir)
    if force or why is not None:
        if why is not None and why != "missing":
            warnings.warn(f"library {unit}: {why}; recompiling", StaleBuildWarning, stacklevel=3)
        compile_unit(out_dir / f"{unit}.c", out_dir / "lib" / f"{unit}.so")
    return out_dir / "lib" / f"{unit}.so"


def library(fn_name: str, config: BuildConfig | None = None) -> Path:
    """The compiled library that holds ``fn_name`` (e.g. "hic_controller"), built first if it is
    missing or stale. Raises BuildError if it cannot be built, or if the library's embedded hash is
    not the expected one."""
    config = BuildConfig() if config is None else config
    out_dir = config_dir(config)
    unit = next((u for u in UNITS if fn_name in unit_function_names(u)), None)
    if unit is None:
        raise ValueError(f"fn_name must be a generated Function, got {fn_name!r}")
    digest = source_hash(config)
    reason = _sources_reason(config, out_dir) or _library_reason(unit, out_dir)
    if reason is not None:
        if reason == "missing" or reason.startswith("no generated sources"):
            log.warning("hic_sym: compiled %s not built yet in %s; building it now", unit, out_dir)
        build(config, out_dir)
    so_path = out_dir / "lib" / f"{unit}.so"
    embedded = _library_hash(so_path, unit)
    if embedded != digest:
        raise BuildError(
            f"refusing {so_path}: it embeds hash {str(embedded)[:12]}, expected {digest[:12]}"
        )
    return so_path


def extra_library(unit: str, make_functions, describe: dict, modules: tuple[str, ...] = ()) -> Path:
    """The compiled library of a unit built on demand (not part of ``python build.py``): its
    Functions come from ``make_functions()`` (called only when the sources must be generated), and
    it lives in ``generated/cache/<hash>/``, the hash covering ``describe``, the CasADi version and
    the package modules that build the graphs plus ``modules``. The same rules as the other units:
    stale or edited sources are regenerated and a stale library recompiled, each with a
    ``StaleBuildWarning``; the library's embedded hash is checked before it is returned."""
    digest = _digest({"unit": unit, "config": describe}, modules)
    out_dir = generated_dir() / "cache" / digest[:16]
    reason = _sources_reason(BuildConfig(), out_dir, (unit,), digest)
    if reason is not None:
        if (out_dir / "manifest.json").is_file():
            warnings.warn(f"{reason}; regenerating", StaleBuildWarning, stacklevel=2)
        else:
            log.warning("hic_sym: generating %s in %s (once; later runs load it)", unit, out_dir)
        _write_units({unit: list(make_functions())}, out_dir, digest, describe)
    so_path = _compiled_current(unit, out_dir)
    embedded = _library_hash(so_path, unit)
    if embedded != digest:
        raise BuildError(f"refusing {so_path}: it embeds hash {str(embedded)[:12]}, expected {digest[:12]}")
    return so_path


def library_f32(unit: str = "hic_tick") -> Path:
    """The host build of ``<unit>_f32.c`` (casadi_real = float) of the paper configuration, compiled
    like the other units (built first if missing or stale, its embedded hash checked)."""
    if unit not in FLOAT32_UNITS:
        raise ValueError(f"unit must be one of {FLOAT32_UNITS}, got {unit!r}")
    library(unit)  # the sources are current
    out_dir = config_dir(BuildConfig())
    so_path = _compiled_current(f"{unit}_f32", out_dir)
    if _library_hash(so_path, unit) != source_hash(BuildConfig()):
        raise BuildError(f"refusing {so_path}: its embedded hash is not the current one")
    return so_path


def load(fn_name: str, config: BuildConfig | None = None) -> ca.Function:
    """The compiled ``fn_name`` as a ``casadi.external`` Function (see ``library``)."""
    return ca.external(fn_name, str(library(fn_name, config)))


def unit_function_names(unit: str) -> tuple[str, ...]:
    """The generated Functions a unit of ``UNITS`` holds (its library exports them)."""
    return {
        "hic_controller": ("hic_controller",),
        "hic_model": tuple(f"hic_{k}" for k in ArmModel.FUNCTION_NAMES),
        "hic_closed_loop": ("hic_step", "hic_horizon", "hic_plant_sense", "hic_plant_step"),
        "hic_tick": ("hic_tick",),
    }[unit]

