"""The C compiler's side of the code generation: the flags ($HIC_SYM_CFLAGS overrides the
optimisation, the fixed ones make a C99 shared library exporting only the ``hic_*`` API), the
compiler ($CC), one unit compiled with its stamp, and the atomic writes every generated file goes
through.

``-ffp-contract=off`` is among the fixed flags of the libraries compiled here: GCC's default in C99
mode, not clang's, it forbids fusing a multiply and an add into one rounding, so that the libraries
compute the same bits whichever compiler builds them and whatever ``-march`` a user adds (the FMU's
binary and the target's builds take their own flags, ``codegen.fmu``, ``codegen.target``)."""

from __future__ import annotations

import hashlib
import json
import os
import shlex
import shutil
import subprocess
import tempfile
from pathlib import Path

from hic_sym.errors import BuildError

__all__ = ["DEFAULT_CFLAGS", "FIXED_CFLAGS", "user_cflags", "cflags", "compiler", "compile_unit",
           "atomic_write", "sha256_hex"]

DEFAULT_CFLAGS = "-O3"
FIXED_CFLAGS = ("-std=c99", "-ffp-contract=off", "-fPIC", "-shared", "-fvisibility=hidden",
                "-DGCC_HASCLASSVISIBILITY")


def user_cflags() -> list[str]:
    """The optimisation flags the user chose: $HIC_SYM_CFLAGS (default -O3)."""
    return shlex.split(os.environ.get("HIC_SYM_CFLAGS", DEFAULT_CFLAGS))


def cflags() -> list[str]:
    """The compiler flags for a library: ``user_cflags``, then the fixed ones (C99 without fused
    multiply-adds, a shared library, only the ``hic_*`` API exported: see the module's
    docstring)."""
    return user_cflags() + list(FIXED_CFLAGS)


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
    """The SHA-256 of ``data`` as hex: how the manifest and the build stamps name a file's
    content."""
    return hashlib.sha256(data).hexdigest()


def compile_unit(c_path: Path, so_path: Path, flags: list[str] | None = None,
                 libs: list[str] | None = None) -> None:
    """Compile one source into a shared library (temporary name, then an atomic rename), linked
    with ``libs`` (e.g. ["-lmvec"]) and libm."""
    flags = cflags() if flags is None else flags
    cc = compiler()
    if shutil.which(cc) is None:
        raise BuildError(f"no C compiler: {cc!r} was not found (set $CC)")
    so_path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=so_path.parent, prefix=f".{so_path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        cmd = [cc, *flags, str(c_path), "-o", tmp, *(libs or []), "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise BuildError(
                f"compiling {c_path.name} failed ({' '.join(cmd)}):\n{proc.stderr.strip()}")
        os.chmod(tmp, 0o755)
        os.replace(tmp, so_path)
    finally:
        Path(tmp).unlink(missing_ok=True)
    stamp = {"source_sha256": sha256_hex(c_path.read_bytes()), "cflags": flags, "cc": cc}
    atomic_write(so_path.with_suffix(".json"), json.dumps(stamp, indent=2).encode())
