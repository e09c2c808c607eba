"""The ``hic-sym`` commands for a device: export, stability, identify, bench, pil, verify-target
(each a function of the parsed arguments returning the exit code; the parser is
``hic_sym.cli``'s)."""

from __future__ import annotations

import sys
from pathlib import Path

from hic_sym.flag_values import gain_overrides
from hic_sym.options import (
    arm_from_args,
    arm_joints,
    env_from_args,
    gains_record,
    recorded_scenario_file,
    run_from_args,
    tick_param_items,
)
from hic_sym.progress import note
from hic_sym.staging import Staged

__all__ = ["cmd_export", "cmd_stability", "cmd_identify", "cmd_bench", "cmd_pil",
           "cmd_verify_target"]


def _export_scenario(args, record: dict, arm=None):
    """The scenario an export's defaults and stability check are for: ``--scenario-file``, else the
    gains file's (``record``: its scenario_file, or its scenario's name, with its jla), its start
    pose checked against ``arm`` (``arm_from_args``' result); None with neither (the paper's gains
    alone). ValueError for a record naming a scenario the package has not."""
    import dataclasses

    from hic_sym.sim.scenario_file import load_scenario_file
    from hic_sym.sim.scenarios import scenario as named_scenario

    path = getattr(args, "scenario_file", None) or recorded_scenario_file(args, record)
    if not path and not record:
        return None
    name = record.get("scenario") or "hic"
    if not path and name not in ("ic", "hic"):
        raise ValueError(
            f"{args.gains}: its scenario {name!r} is not one of the paper's "
            f"and the file records no "
            "scenario_file: give the scenario the gains are for with --scenario-file")
    n, which = arm_joints(args, arm)
    sc = load_scenario_file(path, n, which) if path else named_scenario(name)
    if len(sc.q0) != n:  # the paper's scenario on another arm: its start pose is meaningless there
        raise ValueError(
            f"{args.gains}: its scenario {name!r} is the paper arm's ({len(sc.q0)} joints) but "
            f"{which} has {n}: give the scenario the gains are for with --scenario-file")
    return dataclasses.replace(sc, jla=bool(record["jla"])) if "jla" in record else sc


def _export_overrides(args, n: int = 3, record: dict | None = None) -> tuple[dict, dict]:
    """(overrides, origin) for an export: ``--gains FILE``'s gains, tick and tank parameters
    (labelled with the file and its hash; the run's own options a tuning recorded, such as its
    sampling or sensor delay, are no controller default and are left out, said on stderr),
    ``--gain`` and ``--tick-param`` items on top, each key with where it came from, and the scenario
    file's (``record``: the gains file's, ``gains_record``; read here if not given)."""
    from hic_sym.codegen.export import DEFAULT_KEYS, file_label
    from hic_sym.progress import note

    out, origin = {}, {}
    if getattr(args, "gains", None):
        from hic_sym.studies.tuning import load_overrides

        file = load_overrides(args.gains)
        left = {k: v for k, v in file.items() if k not in DEFAULT_KEYS}
        if left:
            note(
                f"hic-sym: note: {args.gains}: the tuning's run options are not "
                f"compiled into the export: "
                 + ", ".join(f"{k} = {v}" for k, v in left.items()))
        file = {k: v for k, v in file.items() if k in DEFAULT_KEYS}
        out.update(file)
        origin.update(dict.fromkeys(file, f"gains file {file_label(args.gains)}"))
    flags = gain_overrides(getattr(args, "gain", None), n)
    ticks = tick_param_items(args)
    out.update({**flags, **ticks})
    origin.update({**dict.fromkeys(flags, "--gain"), **dict.fromkeys(ticks, "--tick-param")})
    record = gains_record(getattr(args, "gains", None)) if record is None else record
    path = getattr(args, "scenario_file", None) or recorded_scenario_file(args, record)
    if path:
        origin["scenario"] = f"file {file_label(path)}"
    return out, origin


def cmd_export(args) -> int:
    from hic_sym.arm.params import ArmParams
    from hic_sym.codegen.export import export_c, export_defaults

    if args.plant:
        return _export_plant(args)
    if args.float32 and args.what != "fmu":
        raise ValueError("--float32 is for 'export fmu' (export c writes both precisions)")
    arm = arm_from_args(args)
    record = gains_record(args.gains) if args.gains else {}
    scenario = _export_scenario(args, record, arm)
    overrides, origin = _export_overrides(args, 3 if arm is None else arm.n, record)
    try:  # the defaults checked before any work (a gains file of another arm, a value out of range)
        export_defaults(arm or ArmParams.paper(), overrides, scenario, origin)
    except ValueError as exc:  # named by where the value came from: a flag, or the gains file
        text = str(exc)
        flag = next((o for k, o in origin.items() if o in ("--gain", "--tick-param")
                     and text.split(" ", 1)[0].split("[")[0] == k), None)
        where = flag or args.gains
        raise ValueError(f"{where}: {text}" if where else text) from None
    ranged = [k for k in _RANGE_FLAGS if getattr(args, k, None) is not None]
    if ranged and scenario is None:
        flag = "--" + ranged[0].replace("_", "-")
        raise ValueError(f"{flag} {getattr(args, ranged[0])}: a range checks a scenario's gains; "
                         "give --gains FILE or --scenario-file FILE with it")
    verdict = "not checked (no gains file or range given)"
    if args.gains or ranged:
        verdict = _stable_for_export(args, arm, record, scenario, overrides)
        if verdict is None:
            return 1
    else:
        note("hic-sym: note: the exported gains are not checked for stability on the device loop "
             "(give --gains FILE, or a range such as --walls 1e3:1e5, to check them)")
    if args.what == "fmu":
        from hic_sym.codegen.fmu import export_fmu

        out = export_fmu(args.out, arm, overrides, float32=args.float32, scenario=scenario,
                         origin=origin)
        print(f"exported the tick as an FMI 2.0 co-simulation FMU ({out['model_identifier']}, "
              f"{len(out['variables'])} variables, hash {out['source_hash'][:12]}) -> {args.out}")
        return 0
    with Staged() as staged:
        manifest = export_c(staged.folder(args.out), arm, overrides, scenario, origin, verdict)
    files = sorted(p.name for p in Path(args.out).iterdir() if p.is_file())
    print(
        f"exported the controller and the tick (hash {manifest['source_hash'][:12]}) -> "
        f"{args.out}: {', '.join(files)}; defaults: {manifest['export']['source']}")
    return 0


_RANGE_FLAGS = ("walls", "wall_damping", "delays", "mass_spread", "noise", "margin")
_TICK_ONLY = ("float32", "gains", "gain", "tick_param", "allow_unstable", "walls", "wall_damping",
              "delays",
              "mass_spread", "noise", "margin")


def _export_plant(args) -> int:
    """``export fmu --plant``: the arm's plant and the scenario's wall as an FMU
    (``codegen.fmu_plant``)."""
    from hic_sym.codegen.fmu_plant import export_plant_fmu
    from hic_sym.sim.scenario_file import load_scenario_file

    if args.what != "fmu":
        raise ValueError(
            "--plant is for 'export fmu' (the plant as an FMU; export c writes the "
            "controller and the tick)")
    for name in _TICK_ONLY:
        if getattr(args, name, None) not in (None, False, []):
            raise ValueError(
                f"--{name.replace('_', '-')} is for the tick's FMU: the "
                f"plant FMU takes the arm and "
                "--scenario-file only")
    arm = arm_from_args(args)
    scenario = load_scenario_file(args.scenario_file) if args.scenario_file else None
    out = export_plant_fmu(args.out, arm, scenario)
    print(
        f"exported the plant as an FMI 2.0 co-simulation FMU ({out['model_identifier']}, "
        f"{len(out['variables'])} variables, hash {out['source_hash'][:12]}) -> {args.out}")
    return 0


def _stable_for_export(args, arm, record, scenario, overrides: dict) -> str | None:
    """The verdict on whether the gains file's gains hold its recorded range (or, without one, the
    scenario's; said so) on the device loop: the stability map of ``hic-sym stability``, printed
    when they do not, and None (refused). ``--allow-unstable`` exports them anyway, saying so, and
    the verdict says it too (the export's manifest and README record it)."""
    from hic_sym.studies.stability import stability_map

    env, margin, source = env_from_args(args, scenario, record)
    what = args.gains or "the exported gains"
    if args.gains and not record.get("environment"):
        print(
            f"hic-sym: note: {args.gains} records no environment range: "
            f"checked against {source} range", file=sys.stderr)
    ov = {**({"ctrl": arm} if arm is not None else {}), **overrides}  # what the export compiles in
    m = stability_map(scenario, scenario.jla, env=env, margin=margin, **ov)
    if m.holds:
        print(f"checked: {m.verdict()}")
        return f"checked: {m.verdict()}"
    msg = f"{what}: {m.verdict()}; {m.why()}"
    if args.allow_unstable:
        print(f"hic-sym: warning: exported although {msg} (--allow-unstable)", file=sys.stderr)
        return f"NOT stable over the range, exported with --allow-unstable: {msg}"
    print(f"hic-sym: error: refusing to export gains that are not stable over the range: {msg} "
          "(--allow-unstable to export them anyway)", file=sys.stderr)
    return None


def cmd_stability(args) -> int:
    import csv

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hic_sym.studies.stability import stability_map
    from hic_sym.studies.stability_result import EXCLUDE_BAND
    from hic_sym.viz.plots import stability_figure

    # the run options the map cannot honour, refused rather than ignored
    for flag, value, why in (
            ("--sensor-delay", args.sensor_delay, "the map's delays are the range's (--delays)"),
            ("--wall-gives-way", args.wall_gives_way,
             "the map's rest points press the wall: it has no contact loss")):
        if value is not None:
            raise ValueError(f"{flag} {value:g} is not an option of stability: {why}")
    if args.sampling not in (None, "tick"):
        raise ValueError(f"--sampling {args.sampling}: stability maps the device tick "
                         f"(sampling tick) only")
    scenario, jla, overrides = run_from_args(args)
    env, margin, source = env_from_args(args, scenario, gains_record(args.gains))
    m = stability_map(scenario, jla, env=env, margin=margin, n_walls=args.n_walls,
                      n_delays=args.n_delays,
                      n_path=args.n_path, **overrides)
    out = Path(args.out)
    with Staged() as staged:
        folder = staged.folder(out)
        rows = m.rows()
        with open(folder / "stability.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
        fig = stability_figure(m)
        fig.savefig(folder / "stability.png", dpi=110, bbox_inches="tight")
        plt.close(fig)
    ag = m.agreement()
    flags = any(getattr(args, k) is not None for k in ("walls", "wall_damping", "delays",
                                                       "mass_spread", "noise"))
    print(
        f"{m.label}: {len(m.points)} points over {source} "
        f"range{' with the flags over it' if flags else ''}, in {m.seconds:.1f} s")
    print(f"  {m.verdict()}")
    if not m.holds:
        print(f"  why: {m.why()}")
    print(
        f"  prediction against simulation: {ag['agreed']} agree, {ag['disagreed']} disagree, "
        f"{ag['excluded']} not counted (within {EXCLUDE_BAND:g} of rho = 1 over the simulated "
        f"span, or a mode slower than the run's quarter) and {ag['not_simulated']} not simulated")
    for text in m.notes:
        print(f"  note: {text}")
    print(f"wrote {out / 'stability.csv'} and {out / 'stability.png'}")
    return 0 if m.holds else 1




def cmd_identify(args) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hic_sym.arm.params import ArmParams
    from hic_sym.arm.urdf import NO_HAND
    from hic_sym.progress import note
    from hic_sym.studies.identify import consistent, identify, report
    from hic_sym.studies.logs import read_log
    from hic_sym.viz.plots import torque_figure, torque_window

    prior = arm_from_args(args, hand=False) or ArmParams.paper()  # a torque fit needs no hand point

    def read(path):  # each log's errors name its file
        try:
            log = read_log(Path(path), prior.n, prior.names(), args.topic, args.wrench)
        except OSError as exc:
            raise ValueError(f"cannot read the log {str(path)!r}: {exc.strerror}") from None
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None
        if log.F_e is not None and any(n.startswith(NO_HAND) for n in prior.notes):
            raise ValueError(
                f"{path}: the log has the hand's force, whose torques need the hand point, but "
                f"{args.urdf} has "
                "no hand frame: give --tip-offset (or --wrench none for a bag)")
        if log.F_e is not None:
            note(f"hic-sym: {path}: the hand's force read (Fx, Fy, or the bag's wrench): "
                 "its torques J^T F_e are taken out of tau")
        return log

    log = read(args.log)
    checks = {Path(v).name: read(v) for v in args.validate or ()}
    ident = identify(prior, log, cutoff=args.cutoff, friction=not args.no_friction)
    poor = ident.poorly_determined()
    if poor:
        print(
            f"hic-sym: warning: {len(poor)} of {ident.base.count} base parameters "
            f"are poorly determined by "
            f"{args.log} (3 std above their size): {'; '.join(poor)}: the log hardly excites "
            f"them; record an "
            "exciting trajectory (hic_sym.studies.excite.exciting_trajectory)", file=sys.stderr)
    validation = {name: ident.validate(v) for name, v in checks.items()}
    arm = consistent(ident, prior)
    shown, shown_log = next(iter(checks.items()), (Path(args.log).name, log))
    window = torque_window(ident, shown_log)[1]
    with Staged() as staged:
        out = staged.folder(args.out)
        (out / "identified.urdf").write_text(arm.to_urdf())
        fig = torque_figure(ident, shown_log, name=shown)
        fig.savefig(out / "torques.png", dpi=110)
        plt.close(fig)
        caption = (f"Measured and predicted torques of {shown} "
                   f"({'validation' if checks else 'the fit'}), {window}.")
        (out / "report.md").write_text(report(ident, arm, Path(args.log).name, validation,
                                              "torques.png", caption))
    worst = max(validation.values(), key=lambda v: v.max()) if validation else ident.fit_rms
    print(f"identified {ident.base.count} base parameters from {args.log}; torque RMS "
          f"{', '.join(f'{v:.3g}' for v in worst)} N m ({'validation' if validation else 'fit'}) "
          f"-> {Path(args.out) / 'identified.urdf'}, report.md, torques.png")
    return 0


def cmd_bench(args) -> int:
    from hic_sym import bench

    with Staged() as staged:
        bench.run(staged.folder(args.out), peers=not args.no_peers, quick=args.quick,
                  only=args.only,
                  tables=not args.no_tables)
    print(f"wrote {Path(args.out) / 'bench.md'} and {Path(args.out) / 'bench.png'}")
    return 0


def _pil_run(args) -> tuple:
    """(scenario, jla, overrides, origin, faults) of pil and verify-target: the run's options, the
    arm and its gains (``--gains``, ``--gain``, ``--tick-param``, ``--tank``: each input's origin as
    ``export c`` labels it), the faults (none with ``--no-faults``, else the defaults placed in the
    run)."""
    from hic_sym.control.tank import TANK_NAMES
    from hic_sym.target import NO_FAULTS, Faults, run_ticks

    args.sampling = "tick"  # the commands run the device tick: --tick-param needs no --sampling
    scenario, jla, overrides = run_from_args(args)
    overrides.update({"T": args.T} if args.T is not None else {})
    arm = overrides.get("ctrl")
    origin = {**dict.fromkeys([k for k in TANK_NAMES if k in overrides], "--tank, --tank-param"),
              **_export_overrides(args, 3 if arm is None else arm.n)[1]}
    faults = NO_FAULTS if getattr(args, "no_faults", False) else Faults.placed(
        run_ticks(scenario, jla, **overrides))
    return scenario, jla, overrides, origin, faults


def cmd_pil(args) -> int:
    from hic_sym.target import pil
    from hic_sym.target.report import write_pil

    scenario, jla, overrides, origin, faults = _pil_run(args)
    bag = Path(args.out).suffix.lower() == ".mcap"  # the target's run as a ROS 2 bag, no report
    with Staged() as staged:
        r = pil(scenario, jla, precision="double" if args.double else "float32", faults=faults,
                origin=origin,
                **overrides)  # --tank, --tank-param: the run's
        if bag:
            from hic_sym.studies.bags import write_run_bag

            write_run_bag(staged.file(args.out), r.target)
            written = [args.out]
        else:
            written = [str(Path(args.out) / f) for f in write_pil(r, staged.folder(args.out))]
    print(r.summary(r.target.scenario.label))
    print(f"wrote {', '.join(written)}")
    return 0


def cmd_verify_target(args) -> int:
    from hic_sym.target import verify_target

    scenario, jla, overrides, origin, _ = _pil_run(args)
    with Staged() as staged:
        v = verify_target(staged.folder(args.out), None, scenario, jla, origin, **overrides)
    print("\n".join([*(r.summary(name) for name, r in v.runs.items()),
                     f"wrote {Path(args.out) / v.page.name}: {v.unmet()}"]))
    # a bar not met fails the command (the report is written)
    return 1 if v.unmet().split()[0] != "0" else 0
