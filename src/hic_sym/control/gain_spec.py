"""The one record of each gain: its size rule, valid range, unit, meaning, default, tuning bound and
explorer slider, in ``GAIN_SPECS``.

Everything else about the gains is derived from this table: ``ControllerGains`` (its fields,
defaults and checks, ``control.gains``), the range checks on both sides (``GAIN_RANGES``: the Python
``ValueError`` and the generated C's fault bit 1), the generated Functions' gain inputs and their
order (``GAIN_NAMES``, hence the C's arguments and ``default_in``, the FMU's variables and the PIL
firmware's inputs), the tuner's bounds and what ``--free`` accepts (``TUNING_BOUNDS``), the
explorer's sliders, the CLI's ``--gain`` and the docs' gain tables (``docs_table``).

**The order is a binary interface.** The generated C takes the gains as arguments in this order,
after the state, and the FMU numbers its variables by it, so a gain is only ever appended, with
``since`` the interface version that added it; ``INTERFACE_VERSION`` (recorded in the generated
manifest) is the largest. An appended gain keeps every argument of ``hic_controller`` where it was;
in ``hic_tick`` and the FMU the tick's parameters, the tank's, F_seq, reset and xs follow the gains,
so their positions move by the new gain's entries: the manifest lists each unit's inputs in order
(``units.<unit>.inputs``), and a device reads the positions there (or from the C's
``<name>_name_in``), checking the version.

Adding a scalar gain: append its ``GainSpec`` here, use ``g[name]`` in the law, and test it.
"""

from __future__ import annotations

from dataclasses import dataclass

from hic_sym.control.ranges import BINARY, GAIN_MAX, NON_NEGATIVE, POSITIVE, Range, f32_below
from hic_sym.layout import Layout

__all__ = ["GainSpec", "GAIN_SPECS", "GAIN_NAMES", "GAIN_RANGES", "TUNING_BOUNDS",
           "INTERFACE_VERSION", "JOINT_GAINS", "SIZE_RULES", "gain_sizes", "gain_layout", "spec_of",
           "docs_table", "SAFETY_GAINS"]

SIZE_RULES = {"1": "one number", "axis": "one per task axis (2)", "joint": "one per joint (n)"}
"""The size rules a gain may have: a scalar, one entry per task axis (x, y) or one per joint."""


@dataclass(frozen=True)
class GainSpec:
    """The facts of one gain.

    Attributes
    ----------
    name
        the gain's name, as ``ControllerGains`` field, Function input, CLI ``--gain`` and FMU
        variable.
    size
        ``"1"``, ``"axis"`` (2 entries) or ``"joint"`` (n entries): ``SIZE_RULES``.
    range
        the valid values of each entry, with the unit and the short meaning (``Range``).
    default
        the default of every entry (a default is uniform over its entries).
    doc
        the long description (what and why), for ``ControllerGains``' docstring and the docs.
    bound
        the tuner's (lower, upper) bound in the gain's unit, 0 < lower < upper; None: not tunable.
    slider
        the explorer's (lo, hi, log-scaled) control; None: no slider.
    since
        the interface version that appended the gain (``INTERFACE_VERSION``).
    """

    name: str
    size: str
    range: Range
    default: float
    doc: str = ""
    bound: tuple[float, float] | None = None
    slider: tuple[float, float, bool] | None = None
    since: int = 1

    def __post_init__(self) -> None:
        if self.size not in SIZE_RULES:
            raise ValueError(
                f"GainSpec {self.name}: size must be one of {tuple(SIZE_RULES)}, got {self.size!r}")
        if self.bound is not None and not 0 < self.bound[0] < self.bound[1]:
            raise ValueError(
                f"GainSpec {self.name}: bound must be 0 < lower < upper, got {self.bound!r}")

    @property
    def unit(self) -> str:
        """The gain's unit ('' for a pure number)."""
        return self.range.unit

    def entries(self, n: int) -> int:
        """The number of entries of the gain for an n-joint arm."""
        return {"1": 1, "axis": 2, "joint": n}[self.size]


# the law divides by it: 1/M <= 1000 keeps the law finite
_MASS = dict(lo=f32_below(1e-3), hi=GAIN_MAX)

GAIN_SPECS = (
    GainSpec("S", "axis",
             Range(**BINARY,
                   meaning="selection diagonal: 1 position-controlled, 0 force-controlled"), 1.0,
             "selection diagonal of the main task, 1 = position-controlled, 0 = force-controlled."),
    GainSpec("M_d", "axis", Range(**_MASS, unit="kg", meaning="target inertia of the main task"),
             5.0,
             "target inertia of the main task.", bound=(0.1, 100.0), slider=(0.5, 50.0, True)),
    GainSpec("B_d", "axis", Range(**POSITIVE, unit="N s/m",
                                  meaning="target damping of the main task"), 200.0,
             "target damping of the main task.", bound=(1.0, 1e4), slider=(10.0, 2000.0, True)),
    GainSpec("K_d", "axis", Range(**POSITIVE, unit="N/m",
                                  meaning="target stiffness of the main task"), 3000.0,
             "target stiffness of the main task.", bound=(10.0, 1e5),
             slider=(100.0, 30000.0, True)),
    GainSpec("W_e", "axis", Range(**POSITIVE, meaning="weight of the main task in the DLS"), 10.0,
             "weight of the main task in the DLS.", bound=(1e-2, 1e3)),
    GainSpec("W_c", "1",
             Range(**NON_NEGATIVE, meaning="weight of the additional (JLA) task in the DLS"), 100.0,
             "weight of the additional (JLA) task in the DLS.", bound=(1e-3, 1e4)),
    GainSpec("W_v", "joint",
             Range(**POSITIVE, meaning="damping weight on the joint accelerations, per joint"),
             20.0,
             "damping (singularity-robustness) weight on the joint accelerations, one per joint.",
             bound=(1e-4, 1e2), slider=(0.01, 100.0, True)),
    GainSpec("M_z", "1",
             Range(**_MASS, meaning="target inertia of the additional task (in the units of z)"),
             5.0,
             "target inertia of the additional task z (its units follow z's); the paper gives "
             "none, so the main task's value is used.", bound=(0.1, 100.0)),
    GainSpec("B_z", "1", Range(**POSITIVE, meaning="target damping of the additional task"), 200.0,
             "target damping of the additional task (the main task's value, as for M_z).",
             bound=(1.0, 1e4)),
    GainSpec("K_z", "1", Range(**POSITIVE, meaning="target stiffness of the additional task"),
             3000.0,
             "target stiffness of the additional task (the main task's value, as for M_z).",
             bound=(10.0, 1e5)),
    GainSpec("jla", "1", Range(**BINARY, meaning="1 the additional task on, 0 off"), 1.0,
             "1 turns the additional task on, 0 off (it scales W_c). A 2-joint arm has no "
             "additional task: "
             "W_c, M_z, B_z, K_z and jla are then still inputs, range-checked, but unused."),
    # a normal float32 far above the denormals: the scaled torque keeps its precision (SR-2)
    GainSpec("tau_max", "joint", Range(lo=f32_below(1e-3), hi=GAIN_MAX, unit="N m",
                                       meaning="per-joint torque limit"), 40.0,
             "per-joint torque limit; the torque vector is scaled to respect it. The default "
             "(``for_arm``: the "
             "arm's own effort when it has one) is about twice the largest torque "
             "of the paper's scenarios.",
             bound=(1.0, 1e3)),
    GainSpec("F_max", "1", Range(**POSITIVE, unit="N", meaning="contact-force limit"), 80.0,
             "contact-force limit; beyond it the desired force goes to 0. The "
             "default is above the largest "
             "contact force of the paper's scenarios (at first contact).", bound=(1.0, 1e3)),
    GainSpec("D_safe", "1", Range(**POSITIVE, unit="N m s/rad",
                                  meaning="joint damping of the safe torque (it must dissipate)"),
             3.0,
             "joint damping of the safe torque G(q) - D dq, commanded on an invalid input or a "
             "latch, D = min(D_safe, the arm's inertia floor / dt) (SR-3). The default brakes "
             "close to the paper's arm's cap at 1 kHz (3.49); docs/safety.md has what it stops.",
             bound=(1e-3, 100.0)),
    GainSpec("w_0", "1",
             Range(**POSITIVE, unit="m^2",
                   meaning="manipulability under which the arm is near-singular"), 0.01,
             "manipulability sqrt(det(J J^T)) under which the arm counts as near-singular.",
             bound=(1e-4, 0.1)),
    GainSpec("lambda_max", "1",
             Range(**NON_NEGATIVE, meaning="adaptive singularity damping (0 off)"), 0.0,
             "adaptive damping at the singularity (Nakamura-Hanafusa), added to W_v as "
             "lambda_max^2 (1 - w/w_0)^2 for w < w_0; 0 turns it off.", bound=(1e-3, 100.0)),
    GainSpec("K_jl", "1", Range(**NON_NEGATIVE, unit="1/s^2",
                                meaning="joint-limit barrier stiffness (0 off)"), 0.0,
             "joint-limit barrier stiffness: beyond a limit the joint's commanded acceleration "
             "gets -K_jl (q - limit) - B_jl dq; 0 turns it off.", bound=(1.0, 1e5),
             slider=(0.0, 5000.0, False)),
    GainSpec("B_jl", "1", Range(**NON_NEGATIVE, unit="1/s",
                                meaning="joint-limit barrier damping (0 off)"), 0.0,
             "joint-limit barrier damping (with K_jl); 0 turns it off.", bound=(0.1, 1e3)),
)  # end of GAIN_SPECS: a new gain is appended above this line (the interface order)
"""Every gain input of the controller, in the generated Functions' (and the C's and the FMU's)
order."""

GAIN_NAMES = tuple(s.name for s in GAIN_SPECS)
"""The gain inputs' names, in the table's order."""
GAIN_RANGES = {s.name: s.range for s in GAIN_SPECS}
SAFETY_GAINS = ("tau_max", "F_max", "D_safe", "w_0", "lambda_max", "K_jl", "B_jl")
"""The safety layer's gains: the package's, not the paper's (its law has none of them); their
defaults are the package's."""
"""Every gain's valid values, each entry of a vector gain alike."""
TUNING_BOUNDS = {s.name: s.bound for s in GAIN_SPECS if s.bound is not None}
"""The tuner's default bounds, one per tunable gain (every gain input but the selectors S and
jla)."""
JOINT_GAINS = tuple(s.name for s in GAIN_SPECS if s.size == "joint")
"""The per-joint gains (size rule "joint": n entries), in the table's order."""
INTERFACE_VERSION = max(s.since for s in GAIN_SPECS)
"""The version of the gains' argument order (the generated manifest records it)."""


def gain_sizes(n: int) -> dict[str, int]:
    """The number of entries of each gain input, in ``GAIN_NAMES`` order, for an n-joint arm."""
    return {s.name: s.entries(n) for s in GAIN_SPECS}


def gain_layout(n: int) -> Layout:
    """The gains stacked in one column (the tuner's theta), in ``GAIN_NAMES`` order, for an n-joint
    arm."""
    return Layout.of(**gain_sizes(n))


def spec_of(name: str) -> GainSpec:
    """The record of the gain ``name``; ValueError naming it if there is none."""
    for s in GAIN_SPECS:
        if s.name == name:
            return s
    raise ValueError(f"unknown gain {name!r}; expected one of {GAIN_NAMES}")


def docs_table() -> str:
    """The gains' table of the docs (docs/gains.md): each gain's size, default, valid values, unit,
    tuning bound and meaning, in the interface order."""
    rows = [
        "| # | gain | entries | default | valid values | unit | tuning bound "
        "| explorer | what it is |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for i, s in enumerate(GAIN_SPECS):
        bound = f"[{s.bound[0]:g}, {s.bound[1]:g}]" if s.bound else "not tuned"
        slider = (f"{s.slider[0]:g} to {s.slider[1]:g}{' (log)' if s.slider[2] else ''}"
                  if s.slider else "")
        rows.append(
            f"| {i} | `{s.name}` | {SIZE_RULES[s.size]} | {s.default:g} | "
            f"{s.range.describe()} | {s.unit} | {bound} | {slider} | {s.doc} |")
    return "\n".join(rows)
