"""The command line's shared options and its outputs, kept out of ``cli`` so that it stays a table
of commands: the arm (``--urdf`` and its companions), the gains (``--gains FILE``, ``--gain
NAME=V``), and the run (``--scenario`` or ``--scenario-file``); the command's staged outputs are
``staging``'s."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from hic_sym.control.ranges import TICK_RANGES
from hic_sym.flag_values import gain_overrides, key_values, parse_floats, parse_joint_limits
from hic_sym.progress import note

__all__ = ["arm_options", "run_options", "scenario_options", "range_options", "arm_from_args",
           "arm_joints", "gains_from_args", "run_from_args", "gains_record", "env_from_args",
           "tick_param_items", "recorded_scenario_file"]


def arm_options(gains: bool = True) -> argparse.ArgumentParser:
    """The argparse parent of every command that takes an arm and gains (simulate, tune, animate,
    sweep, export); ``gains=False``: the arm alone (identify)."""
    p = argparse.ArgumentParser(add_help=False)
    g = p.add_argument_group("the arm and its gains" if gains else "the arm")
    g.add_argument("--urdf", metavar="PATH",
                   help="the arm from a URDF file (default: the paper's 3-link arm)")
    g.add_argument("--base-link", metavar="NAME",
                   help="the URDF link the arm starts at (default: the root)")
    g.add_argument("--tip-link", metavar="NAME",
                   help="the URDF link that carries the hand (default: the only leaf)")
    g.add_argument("--tip-offset", metavar="X,Y,Z",
                   help="the hand point in the tip link's frame (m)")
    g.add_argument("--joint-limit", action="append", metavar="NAME=LO:HI",
                   help="a joint's limits (rad), replacing the URDF's; repeatable")
    g.add_argument("--gravity", type=float, metavar="G",
                   help="gravity along -y of the arm's plane (m/s^2; default: the URDF world's -z "
                        "projected into it)")
    g.add_argument("--friction", action="store_true", default=None,
                   help="the joints' friction from the URDF's <dynamics damping friction> (an "
                        "identified.urdf's; default: none)")
    if not gains:
        return p
    g.add_argument("--gains", metavar="FILE",
                   help="gains from a gains.json written by 'hic-sym tune'")
    g.add_argument("--gain", action="append", metavar="NAME=V[,V...]",
                   help="a gain, e.g. W_v=0.1 or M_d=5,5 (a vector as a comma "
                        "list; one value fills it); repeatable, on top of --gains")
    return p


def range_options() -> argparse.ArgumentParser:
    """The argparse parent of the commands that take an environment range (tune, stability, export):
    each flag over the scenario's range (``Scenario.env``, a scenario file's ``[environment]``) or,
    given a gains file that records one, over that file's."""
    p = argparse.ArgumentParser(add_help=False)
    g = p.add_argument_group(
        "the environment range (docs/stability.md; default the scenario's: walls 1e3:1e5 N/m, "
        "delays 0:3 ms, masses +-30 %, noise sigma <= 1 N)")
    g.add_argument("--walls", metavar="LO:HI", help="the wall's stiffness K_e (N/m)")
    g.add_argument("--wall-damping", metavar="LO:HI", help="the wall's damping B_e (N s/m)")
    g.add_argument("--delays", metavar="LO:HI",
                   help="the force sensor's delay (ms, at most 3 steps of h)")
    g.add_argument("--mass-spread", metavar="F",
                   help="every link's mass and inertia within 1 -+ F (0 to 0.9)")
    g.add_argument("--noise", metavar="SIGMA", help="the largest force-noise sigma (N)")
    g.add_argument("--margin", metavar="M",
                   help="the stability margin 1 - rho to hold at every point, in (0, 1) "
                        "(default 0.001, or the gains file's)")
    return p


def gains_record(path) -> dict:
    """The whole record of a gains.json (``hic-sym tune``'s), for its range, margin and scenario; {}
    without a file. Its gains are read by ``gains_from_args``."""
    if not path:
        return {}
    import json

    # the one reader's checks and messages
    gains_from_args(argparse.Namespace(gains=path, gain=None))
    data = json.loads(Path(path).read_text())
    return data if isinstance(data, dict) else {}




def recorded_scenario_file(args, record: dict):
    """The scenario file a gains file records (``record``, ``gains_record``), or None; ValueError
    naming the gains file when it cannot be read there (moved with the gains file: give
    ``--scenario-file``)."""
    path = record.get("scenario_file")
    if path and not Path(path).is_file():
        raise ValueError(
            f"{args.gains}: its scenario_file {path!r} is not there "
            f"(moved?): give the scenario the "
            "gains are for with --scenario-file")
    return path or None

def tick_param_items(args) -> dict:
    """``--tick-param NAME=V`` items as {name: value}; ValueError for a name that is not a tick
    parameter the caller sets (dt is the scenario's step h)."""
    from hic_sym.control.tick import TICK_PARAMS

    ticks = key_values(getattr(args, "tick_param", None), "--tick-param")
    for name in ticks:
        if name not in TICK_PARAMS[1:]:
            raise ValueError(
                f"--tick-param must be NAME=V with NAME one of {', '.join(TICK_PARAMS[1:])}, "
                f"got {name!r}")
    return ticks


def env_from_args(args, scenario, record: dict | None = None) -> tuple:
    """(EnvironmentRange, margin, source): the range of the flags (``range_options``) over the gains
    file's recorded range (``record``, ``gains_record``) or, without one, the scenario's (a name or
    a ``Scenario``); the margin of ``--margin``, the file's, or ``stability.DEFAULT_MARGIN``; source
    says which range the flags were laid over, in words."""
    from hic_sym.sim.env_range import EnvironmentRange
    from hic_sym.sim.scenarios import Scenario
    from hic_sym.sim.scenarios import scenario as named_scenario
    from hic_sym.studies.stability import DEFAULT_MARGIN, check_margin

    record = record or {}
    if record.get("environment"):
        base = EnvironmentRange.from_dict(record["environment"], "the gains file's environment")
        source = "the gains file's"
    else:
        sc = scenario if isinstance(scenario, Scenario) else named_scenario(scenario)
        base, source = sc.env, f"the {sc.name} scenario's default"
    env = base.with_flags(walls=args.walls, delays=args.delays, mass_spread=args.mass_spread,
                          noise=args.noise,
                          wall_damping=args.wall_damping)
    margin = args.margin if args.margin is not None else record.get("margin") or DEFAULT_MARGIN
    try:
        margin = float(margin)
    except (TypeError, ValueError):
        raise ValueError(f"--margin must be a number in (0, 1), got {args.margin!r}") from None
    return env, check_margin(margin, "--margin"), source


def _scenario_arguments(g) -> None:
    g.add_argument("--scenario", choices=("ic", "hic"),
                   help="the paper's case: ic (position in x and y, free space) or hic (position "
                        "in x, force in y on a wall); default hic unless --scenario-file")
    g.add_argument("--scenario-file", metavar="FILE",
                   help="a scenario in TOML: q0, reference (circle or line), wall, "
                        "F_d, S, T, h (docs/cli.md)")
    g.add_argument("--no-jla", action="store_true", help="no additional (JLA) task")


def scenario_options() -> argparse.ArgumentParser:
    """The argparse parent of a command that takes a scenario and nothing else of the run
    (verify-target)."""
    p = argparse.ArgumentParser(add_help=False)
    _scenario_arguments(p.add_argument_group("the run"))
    return p


def run_options(required_out: bool = True, device: bool = False) -> argparse.ArgumentParser:
    """The argparse parent of the commands that run one scenario (simulate, tune, animate, pil);
    ``device``: the command always runs the device tick (pil): no ``--sampling``, and its
    ``--tick-param`` needs none."""
    p = argparse.ArgumentParser(add_help=False)
    g = p.add_argument_group("the run")
    _scenario_arguments(g)
    g.add_argument("--wall-gives-way", type=float, metavar="T",
                   help="the wall gives way at t = T s: a contact loss (the "
                        "wall's t_loss; default never)")
    g.add_argument("--sensor-delay", type=float, metavar="STEPS",
                   help="the force sensor's delay in steps, 0 to 3 (a fraction "
                        "interpolates; default 0)")
    g.add_argument("--tank", action="store_true",
                   help="the energy tank on, with its defaults (0.3 J, full, no refill; "
                        "docs/passivity.md)")
    g.add_argument("--tank-param", action="append", metavar="NAME=V",
                   help="a tank parameter (E_t0, E_t_max, E_t_min in J, tank_refill); "
                        "repeatable; implies --tank")
    # every tick parameter but dt (the scenario's step), with its unit, from the one table
    tick = ("a device tick parameter (" + ", ".join(
        f"{k} in {r.unit}" if r.unit else k for k, r in TICK_RANGES.items() if k != "dt")
        + "; docs/safety.md); repeatable; ")
    if device:
        g.add_argument("--tick-param", action="append", metavar="NAME=V",
                       help=tick
                       + "the command always runs the device tick (no --sampling): it needs none")
        return p
    g.add_argument("--sampling", choices=("stage", "zoh", "tick"),
                   help="when the controller runs: stage (at every RK4 stage, the paper's; "
                        "default), zoh (once a "
                        "step, its torque held) or tick (the device controller hic_tick once a "
                        "step: force filter, torque-rate limit, latch, watchdog, the supervisor's "
                        "limits and observer; docs/device.md)")
    g.add_argument("--tick-param", action="append", metavar="NAME=V",
                   help=tick + "needs --sampling tick")
    return p


def key_of(flag: str) -> str:
    """argparse's attribute for a long option: ``--wall-gives-way`` -> ``wall_gives_way``."""
    return flag.lstrip("-").replace("-", "_")


def run_overrides(args) -> dict:
    """The contact loss, the sensor's delay, the energy tank's and the sampling's options as
    simulate's overrides (each validated where simulate validates it: ``WallParams``,
    ``environment.check_delay``, ``TankParams``, ``tick.check_tick_params``)."""
    from hic_sym.control.tank import TANK_NAMES
    from hic_sym.sim.environment import WallParams, check_delay

    out = {}
    for flag, key, check in (("--wall-gives-way", "t_loss", lambda v: WallParams(t_loss=v)),
                             ("--sensor-delay", "F_delay", check_delay)):
        value = getattr(args, key_of(flag), None)
        if value is not None:
            try:
                check(value)
            except ValueError as exc:
                raise ValueError(f"{flag}: {exc}") from None
            out[key] = value
    items = getattr(args, "tank_param", None) or ()
    if getattr(args, "tank", False) or items:
        out["tank"] = 1
    for name, value in key_values(items, "--tank-param").items():
        if name not in TANK_NAMES[1:]:
            raise ValueError(
                f"--tank-param must be NAME=V with NAME one of {', '.join(TANK_NAMES[1:])}, "
                f"got {name!r}")
        out[name] = value
    if getattr(args, "sampling", None):
        out["sampling"] = args.sampling
    out.update(tick_param_items(args))
    return out


def arm_from_args(args, hand: bool = True):
    """The ``ArmParams`` the options name (None: the paper's arm), its reader's notes on stderr
    with one line saying which gravity it uses; ``hand=False``: a chain without a hand frame is
    read with a placeholder hand (``arm.urdf.read_urdf``'s), for commands that need no hand point
    (identify)."""
    if not getattr(args, "urdf", None):
        for opt in ("base_link", "tip_link", "tip_offset", "joint_limit", "gravity", "friction"):
            if getattr(args, opt, None) is not None:
                raise ValueError(
                    f"--{opt.replace('_', '-')} needs --urdf (it describes the URDF arm)")
        return None
    from hic_sym.arm.params import ArmParams

    offset = None if args.tip_offset is None else parse_floats(args.tip_offset, "--tip-offset", 3)
    arm = ArmParams.from_urdf(args.urdf, base_link=args.base_link, tip_link=args.tip_link,
                              tip_offset=offset,
                              joint_limits=parse_joint_limits(args.joint_limit),
                              gravity=args.gravity,
                              friction=bool(getattr(args, "friction", None)), hand=hand)
    # the reader's notes: the first says which gravity the arm uses and why (the URDF world's, or
    # --gravity)
    note(f"hic-sym: {args.urdf}: {arm.n} joints ({', '.join(arm.names())}); {'; '.join(arm.notes)}")
    return arm


def arm_joints(args, arm) -> tuple[int, str]:
    """(joints, the arm in words) of the arm the options name (``arm``: ``arm_from_args``' result),
    for a scenario file's check of its start pose against it."""
    if arm is None:
        return 3, "the paper's 3-link arm (give --urdf ARM for yours)"
    return arm.n, f"the arm of {args.urdf}"


def gains_from_args(args, n: int = 3) -> dict:
    """The gain overrides of ``--gains FILE`` (the one reader, ``studies.tuning.load_overrides``)
    with ``--gain`` items on top."""
    out = {}
    if getattr(args, "gains", None):
        from hic_sym.studies.tuning import load_overrides

        out.update(load_overrides(args.gains))
    out.update(gain_overrides(getattr(args, "gain", None), n))
    return out


def run_from_args(args):
    """(scenario, jla, overrides) for simulate or tune from the options: the scenario (a name or the
    ``Scenario`` of ``--scenario-file``, checked whole before anything is generated), the arm as
    ``ctrl`` and the gains."""
    if args.scenario and args.scenario_file:
        raise ValueError("give --scenario or --scenario-file, not both")
    jla = not args.no_jla
    record = gains_record(getattr(args, "gains", None))
    if not args.scenario and not args.scenario_file and record.get("scenario_file"):
        # the scenario the gains were tuned on, as export takes it
        args = argparse.Namespace(**{**vars(args), "scenario_file": recorded_scenario_file(args,
                record)})
        note(
            f"hic-sym: note: the scenario of {args.gains}: {args.scenario_file} (--scenario-file "
            f"to run another)")
    scenario = args.scenario or (record.get("scenario") if record.get("scenario") in ("ic", "hic")
                                 else "hic")
    arm = arm_from_args(args)
    if args.scenario_file:
        from hic_sym.sim.scenario_file import load_scenario_file

        scenario = load_scenario_file(args.scenario_file, *arm_joints(args, arm))
        if args.no_jla:
            scenario = dataclasses.replace(scenario, jla=False)
    if arm is not None and not args.scenario_file:
        from hic_sym.arm.params import ArmParams

        # its start pose and path would be meaningless (or refused) on another arm
        if arm != ArmParams.paper():
            raise ValueError(
                f"--scenario {scenario} is the paper's study of the paper's arm (its start pose "
                f"and path); for the arm of {args.urdf} give --scenario-file FILE (docs/cli.md)")
    overrides = {} if arm is None else {"ctrl": arm}
    overrides.update(gains_from_args(args, 3 if arm is None else arm.n))
    from hic_sym.control.tick import TICK_PARAMS

    run_kw = run_overrides(args)
    overrides.update(run_kw)
    ticks = [k for k in TICK_PARAMS[1:] if k in run_kw]  # from --tick-param
    # --sampling tick, or a --gains file that sets it
    if ticks and overrides.get("sampling") != "tick":
        raise ValueError(
            f"--tick-param {ticks[0]} is a parameter of the device tick: it needs --sampling tick")
    return scenario, jla, overrides
