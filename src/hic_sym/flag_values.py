"""The command line's flag values parsed: ``NAME=V`` items, comma-separated numbers, joint limits
``NAME=LO:HI`` and gain overrides, each refused with a ``ValueError`` that names the flag, the item
and the value (``hic_sym.options`` turns the parsed values into the arm, the gains and the run).
"""

from __future__ import annotations

__all__ = ["key_values", "parse_floats", "parse_joint_limits", "gain_overrides"]


def key_values(items, what: str) -> dict:
    """``NAME=V`` items as {name: float}; ValueError names ``what``, the item and the value."""
    out = {}
    for item in items or ():
        key, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"{what} must be NAME=VALUE, got {item!r}")
        try:
            out[key] = float(value)
        except ValueError:
            raise ValueError(f"{what} {key}: {value!r} is not a number") from None
    return out


def parse_floats(text: str, what: str, n: int | None = None) -> tuple[float, ...]:
    """``"a,b,c"`` as floats (n of them, if given); ValueError names ``what`` and the text."""
    try:
        vals = tuple(float(v) for v in str(text).split(","))
    except ValueError:
        raise ValueError(f"{what}: {text!r} is not a comma-separated list of numbers") from None
    if n is not None and len(vals) != n:
        raise ValueError(f"{what} must be {n} comma-separated numbers, got {text!r}")
    return vals


def parse_joint_limits(items) -> dict | None:
    """``NAME=LO:HI`` items (rad) as {name: (lo, hi)}; None for none."""
    out = {}
    for item in items or ():
        name, sep, value = item.partition("=")
        lo, sep2, hi = value.partition(":")
        if not (sep and sep2 and name):
            raise ValueError(f"--joint-limit must be NAME=LO:HI (rad), got {item!r}")
        try:
            out[name] = (float(lo), float(hi))
        except ValueError:
            raise ValueError(f"--joint-limit {name}: {value!r} is not LO:HI (rad)") from None
        if not out[name][0] < out[name][1]:
            raise ValueError(f"--joint-limit {name}: LO must be below HI, got {value!r}")
    return out or None


def gain_overrides(items, n: int = 3) -> dict:
    """``NAME=V`` or ``NAME=V1,V2,...`` items as simulate's gain overrides for an n-joint arm; one
    value for a vector gain is repeated over its entries. ValueError names an unknown gain or a bad
    value."""
    from hic_sym.control.gains import ControllerGains, filled
    from hic_sym.control.law import GAIN_NAMES

    paper = ControllerGains.paper(n)
    out = {}
    for item in items or ():
        key, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"--gain must be NAME=VALUE, got {item!r}")
        if key not in GAIN_NAMES:
            raise ValueError(f"--gain: unknown gain {key!r} (one of {', '.join(GAIN_NAMES)})")
        vals = parse_floats(value, f"--gain {key}")
        if len(vals) > 1 and not isinstance(getattr(paper, key), tuple):
            raise ValueError(f"--gain {key} is a scalar, got {value!r}")
        out[key] = vals[0] if len(vals) == 1 else vals
    return filled(out, n)
