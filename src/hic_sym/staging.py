"""A command's outputs, staged: ``Staged`` writes every output to a temporary name beside its target
and renames it there only when the whole command succeeded, so a failed command leaves no partial
file."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

__all__ = ["Staged"]


class Staged:
    """Outputs written to temporary names beside their targets, renamed onto them by ``commit`` (the
    command succeeded) or removed by ``discard``. As a context manager: commit on success, discard
    on an exception."""

    def __init__(self):
        self._files: list[tuple[Path, Path]] = []
        self._folders: list[tuple[Path, Path]] = []

    def file(self, target) -> Path:
        """A temporary path for ``target`` (same folder and suffix), created now so that an
        unwritable target fails before any work (ValueError naming it)."""
        target = Path(target)
        if target.is_dir():
            raise ValueError(f"cannot write {str(target)!r}: it is a folder (name a file)")
        try:
            fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.stem}.",
                                       suffix=f".partial{target.suffix}")
        except OSError as exc:
            raise ValueError(f"cannot write {str(target)!r}: {exc.strerror}") from None
        os.close(fd)
        self._files.append((Path(tmp), target))
        return Path(tmp)

    def folder(self, target) -> Path:
        """A temporary folder whose files ``commit`` moves into ``target`` (made then)."""
        target = Path(target)
        if target.exists() and not target.is_dir():
            raise ValueError(
                f"cannot create the folder {str(target)!r}: a file of that name is in the way")
        parent = target.resolve().parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
            tmp = Path(tempfile.mkdtemp(dir=parent, prefix=f".{target.name}.", suffix=".partial"))
        except OSError as exc:
            raise ValueError(f"cannot create {str(target)!r}: {exc.strerror}") from None
        self._folders.append((tmp, target))
        return tmp

    def commit(self) -> None:
        try:
            self._move()
        # a target that appeared meanwhile, or a full disk: nothing left behind
        except OSError as exc:
            self.discard()
            raise ValueError(f"cannot write {exc.filename!r}: {exc.strerror}") from None

    def _move(self) -> None:
        for tmp, target in self._files:
            os.chmod(tmp, 0o644)
            os.replace(tmp, target)
        for tmp, target in self._folders:
            target.mkdir(parents=True, exist_ok=True)
            for f in sorted(tmp.rglob("*")):
                if f.is_file():
                    dest = target / f.relative_to(tmp)
                    dest.parent.mkdir(parents=True, exist_ok=True)
                    os.replace(f, dest)
            shutil.rmtree(tmp, ignore_errors=True)
        self._files, self._folders = [], []

    def discard(self) -> None:
        for tmp, _ in self._files:
            tmp.unlink(missing_ok=True)
        for tmp, _ in self._folders:
            shutil.rmtree(tmp, ignore_errors=True)
        self._files, self._folders = [], []

    def __enter__(self) -> Staged:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.commit()
        else:
            self.discard()
