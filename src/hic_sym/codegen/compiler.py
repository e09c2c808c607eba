"""The C compiler's side of the code generation: the flags ($HIC_SYM_CFLAGS overrides the
optimisation, the fixed ones make a C99 shared library exporting only the ``hic_*`` API), the compiler
($CC), one unit compiled with its stamp, and the atomic writes every generated file goes through.

The libraries are compiled for the machine they run on: without $HIC_SYM_CFLAGS, ``-O3
-march=native`` where the compiler accepts it (``native_flags``), recorded in each library's stamp
(the flags and the instruction set they resolved to), so that a library built elsewhere or with other
flags is rebuilt. The sources stay portable: ``-march`` changes the instructions, not the arithmetic
(``-ffp-contract=off``, GCC's default in C99 mode and not clang's, forbids fused multiply-adds, and
nothing allows reassociation), so the results are bitwise those of ``-O3`` alone
(tests/test_codegen.py). $HIC_SYM_CFLAGS="-O3" builds portable libraries; the cross-compiled target
never takes the host's flags."""

from __future__ import annotations

import functools
import hashlib
import json
import os
import shlex
import shutil
import subprocess
import tempfile
from pathlib import Path

from hic_sym.errors import BuildError

__all__ = ["DEFAULT_CFLAGS", "FIXED_CFLAGS", "user_cflags", "native_flags", "host_cflags", "cflags", "compiler",
           "compile_unit", "atomic_write", "sha256_hex", "native_arch"]

DEFAULT_CFLAGS = "-O3"
FIXED_CFLAGS = ("-std=c99", "-ffp-contract=off", "-fPIC", "-shared", "-fvisibility=hidden", "-DGCC_HASCLASSVISIBILITY")


def user_cflags() -> list[str]:
    """The optimisation flags the user chose: $HIC_SYM_CFLAGS (default -O3)."""
    return shlex.split(os.environ.get("HIC_SYM_CFLAGS", DEFAULT_CFLAGS))


@functools.cache
def _accepts(cc: str, flag: str) -> bool:
    """Whether the compiler ``cc`` compiles an empty C99 unit with ``flag`` (probed once per pair)."""
    if shutil.which(cc) is None:
        return False
    with tempfile.TemporaryDirectory() as d:
        src = Path(d) / "probe.c"
        src.write_text("int hic_probe(void) { return 0; }\n")
        proc = subprocess.run([cc, flag, "-std=c99", "-c", str(src), "-o", str(Path(d) / "probe.o")],
                              capture_output=True, text=True)
    return proc.returncode == 0


def native_flags() -> list[str]:
    """["-march=native"] where $HIC_SYM_CFLAGS is unset and the compiler ($CC) accepts it, else []:
    the host's instruction set for the libraries compiled here (the module's docstring)."""
    if "HIC_SYM_CFLAGS" in os.environ:
        return []
    return ["-march=native"] if _accepts(compiler(), "-march=native") else []


@functools.cache
def _resolved_arch(cc: str) -> str | None:
    proc = subprocess.run([cc, "-march=native", "-Q", "--help=target"], capture_output=True, text=True)
    for line in proc.stdout.splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[0] == "-march=":
            return parts[1]
    return None


def native_arch() -> str | None:
    """What ``-march=native`` resolves to on this machine (GCC's name, e.g. "znver3"; None when the
    libraries are not built native or the compiler does not say): recorded in each library's stamp."""
    return _resolved_arch(compiler()) if native_flags() else None


def host_cflags() -> list[str]:
    """The optimisation flags of a library compiled here: $HIC_SYM_CFLAGS (default -O3) and, when it
    is unset, ``native_flags``."""
    return user_cflags() + native_flags()


def cflags() -> list[str]:
    """The compiler flags for a library: ``host_cflags``, then the fixed ones (C99, a shared library,
    only the ``hic_*`` API exported: see the module's docstring)."""
    return host_cflags() + list(FIXED_CFLAGS)


def compiler() -> str:
    return os.environ.get("CC", "cc")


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
    stamp = {"source_sha256": sha256_hex(c_path.read_bytes()), "cflags": flags, "cc": cc,
             "march": native_arch() if "-march=native" in flags else None}
    atomic_write(so_path.with_suffix(".json"), json.dumps(stamp, indent=2).encode())
