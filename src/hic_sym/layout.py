"""Named layouts of packed vectors: a ``Layout`` maps field names to slices of a column.

The packed states (the closed loop's and the device loop's step state, the tick's ``xs``, the
linearized map's z) are built by ``Layout`` objects and read by name, never by hand-computed
offsets. A layout's sizes come from n and the options; its order is the packing order.

This module imports nothing of the package: it is parameters, below the symbols.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Layout"]


@dataclass(frozen=True)
class Layout:
    """The fields of a packed column, in order: ``Layout.of(s=6, k=1, F_past=8)``.

    Attributes
    ----------
    fields
        ((name, size), ...) in the packing order; every size a whole number >= 0.
    """

    fields: tuple[tuple[str, int], ...]

    def __post_init__(self) -> None:
        names = [k for k, _ in self.fields]
        if len(set(names)) != len(names):
            raise ValueError(f"Layout: a field name appears twice in {names}")
        for k, size in self.fields:
            if not isinstance(size, int) or isinstance(size, bool) or size < 0:
                raise ValueError(
                    f"Layout field {k}: the size must be a whole number >= 0, got {size!r}")

    @classmethod
    def of(cls, **sizes: int) -> Layout:
        """A layout of the keyword fields, in the order given."""
        return cls(tuple(sizes.items()))

    @property
    def names(self) -> tuple[str, ...]:
        """The fields' names, in order."""
        return tuple(k for k, _ in self.fields)

    @property
    def sizes(self) -> dict[str, int]:
        """The entries of each field, in order."""
        return dict(self.fields)

    @property
    def size(self) -> int:
        """The packed column's length."""
        return sum(s for _, s in self.fields)

    def index(self, name: str) -> int:
        """The position of field ``name``'s first entry."""
        return self[name].start

    def __iter__(self):
        """The fields' names, in order (as a dict of sizes iterates)."""
        return iter(self.names)

    def __getitem__(self, name: str) -> slice:
        """The slice of field ``name``; KeyError naming it and the fields if there is none."""
        start = 0
        for k, size in self.fields:
            if k == name:
                return slice(start, start + size)
            start += size
        raise KeyError(f"no field {name!r} in the layout {self.names}")

    def split(self, v) -> dict:
        """The fields of the packed column ``v`` (a CasADi or NumPy vector, or a matrix whose rows
        are packed: its rows' slices) by name."""
        return {k: v[self[k]] for k in self.names}

    def pack(self, parts: dict, join) -> object:
        """The packed column of ``parts`` (one entry per field, by name) joined by ``join``, a
        function of their list in order (``numpy.concatenate``, ``casadi.vcat``); ValueError naming
        a field that is missing or unknown."""
        if set(parts) != set(self.names):
            odd = sorted(set(parts) ^ set(self.names))
            raise ValueError(
                f"Layout.pack: field {odd[0]!r} is missing or unknown (fields {self.names})")
        return join([parts[k] for k in self.names])
