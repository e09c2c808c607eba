"""The ``hic-sym`` command line: build, simulate, reproduce, tune, animate, sweep, stability, export, identify,
bench, pil, verify-target.

Each command is a function here; the options they share (the arm, its gains, the run) and the
staging of outputs (written to temporary names, renamed when the command succeeds) are in
``hic_sym.options``."""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

from hic_sym.options import (
    Staged,
    arm_from_args,
    arm_joints,
    arm_options,
    env_from_args,
    gain_overrides,
    gains_from_args,
    gains_record,
    key_values,
    range_options,
    recorded_scenario_file,
    run_from_args,
    run_options,
    run_overrides,
    scenario_options,
    tick_param_items,
)

__all__ = ["main", "parser", "command_parser", "options_table"]


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, no usage dump
        if "expected one argument" in message:  # e.g. --walls -1:1e3: argparse reads -1:1e3 as an option
            message += " (a value that starts with '-' is given with '=', e.g. --walls=-1:1e3)"
        self.exit(2, f"{self.prog}: error: {message}\n")


def _cmd_build(args) -> int:
    import json
    import time

    from hic_sym.codegen import build as codegen
    from hic_sym.sim.device import write_replay

    t0 = time.perf_counter()
    out = codegen.build(force=args.force)
    replay = write_replay(out)  # a build step above the simulator: it runs the HIC scenario
    manifest = json.loads((out / "manifest.json").read_text())
    for unit, info in manifest["units"].items():
        print(f"{unit}: {info['lines']} lines, functions {', '.join(info['functions'])}")
    print(f"{replay.name}: the firmware's recorded tick sequence")
    print(f"built {out} in {time.perf_counter() - t0:.1f} s (hash {manifest['source_hash'][:12]})")
    return 0


def _save_figure(r, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hic_sym.viz.plots import figure

    fig = figure(r)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _metrics_line(r) -> str:
    """The run's two metrics, each named: the tracking metric and (with a force-controlled axis) the
    force metric."""
    from hic_sym.studies.analysis import FORCE_METRIC, T_SETTLE, TRACKING_METRIC, figures, max_tracking_error, rms_force_error

    line = f"{TRACKING_METRIC} {figures(max_tracking_error(r) * 1e3)} mm"  # three significant figures
    if 0.0 in r.scenario.S:
        line += (f"; {FORCE_METRIC} {figures(rms_force_error(r))} N" if r.t[-1] > T_SETTLE
                 else f"; no force metric (the run ends by t = {T_SETTLE:g} s)")
    return line + _latched_words(r)


def _latched_words(r) -> str:
    """'; LATCHED at t = ... s (the reasons)' where the device tick latched during the run, else ''."""
    import numpy as np

    from hic_sym.control.law import decode_fault
    from hic_sym.control.tick import TICK_FAULT_BITS

    fault = np.asarray(r.fault, dtype=float).ravel() if getattr(r, "fault", None) is not None else np.zeros(0)
    hit = np.flatnonzero(np.isfinite(fault) & (fault.astype(np.int64) & 1 == 1)) if fault.size else []
    if not len(hit):
        return ""
    k = int(hit[0])
    # the tick's own reasons (each text says "latched"); bit 1 alone: an invalid input or result
    why = [text for text in decode_fault(int(fault[k]), TICK_FAULT_BITS) if "latched" in text]
    why = why or [TICK_FAULT_BITS[1]]
    return f"; LATCHED at t = {r.t[k]:.3f} s ({'; '.join(why)}): the safe torque from then on"


def _cmd_simulate(args) -> int:
    import numpy as np

    from hic_sym.sim.simulate import simulate

    scenario, jla, overrides = run_from_args(args)  # the scenario file checked before any work
    overrides.update({k: v for k, v in (("h", args.h), ("T", args.T)) if v is not None})
    with Staged() as staged:
        out = staged.file(args.out)
        if args.plot and not Path(args.plot).suffix:
            raise ValueError(f"--plot needs a file extension (.png, .pdf, .svg), got {args.plot!r}")
        plot = staged.file(args.plot) if args.plot else None
        r = simulate(scenario, jla=jla, backend="interpreted" if args.interpreted else "compiled", **overrides)
        tank = bool(overrides.get("tank"))
        if out.suffix.lower() == ".mcap":  # a ROS 2 bag: joint states, wrench, reference, hand, faults (docs/cli.md)
            from hic_sym.studies.logs import write_run_bag

            write_run_bag(out, r)
        else:
            r.to_csv(out, tank=tank)  # with --tank, the tank's E_t, W_out, W_in columns
        if plot:
            _save_figure(r, plot)
        metrics = _metrics_line(r) + (f"; tank: lowest E_t {np.nanmin(r.tank[:, 0]):.4g} J" if tank else "")
    print(f"{r.scenario.label} ({r.backend}): {len(r.t)} rows -> {args.out}; {metrics}")
    _warn_wall_crossings(r)
    return 0


def _warn_wall_crossings(r) -> None:
    """One warning line per link through the wall (the model's wall stops the hand only)."""
    from hic_sym.studies.analysis import wall_crossings

    for c in wall_crossings(r)[0]:
        print(f"hic-sym: warning: link {c.link} crosses the wall from t = {c.first_t:.3f} s for "
              f"{c.duration:.3f} s, {c.depth:.3g} m below its surface", file=sys.stderr)


def _cmd_reproduce(args) -> int:
    import numpy as np

    from hic_sym.sim.scenarios import PAPER_SCENARIOS
    from hic_sym.sim.simulate import simulate

    with Staged() as staged:
        tmp = staged.folder(args.out)
        for sc in PAPER_SCENARIOS:
            r = simulate(sc)
            r.to_csv(tmp / f"{sc.label}.csv")
            _save_figure(r, tmp / f"{sc.label}.png")
            qr = " ".join(f"q{i + 1}[{np.degrees(r.q[:, i].min()):.1f},{np.degrees(r.q[:, i].max()):.1f}]"
                          for i in range(r.q.shape[1]))
            print(f"{sc.label}: {_metrics_line(r)}; joint ranges (deg) {qr}")
    print(f"wrote {len(PAPER_SCENARIOS)} CSV and PNG pairs to {args.out}")
    return 0


def _bounds(items) -> dict:
    out = {}
    for item in items or ():
        key, sep, value = item.partition("=")
        lo, sep2, hi = value.partition(":")
        if not (sep and sep2):
            raise ValueError(f"--bound must be NAME=LOWER:UPPER, got {item!r}")
        try:
            out[key] = (float(lo), float(hi))
        except ValueError:
            raise ValueError(f"--bound {key}: {value!r} is not LOWER:UPPER") from None
    return out


def _cmd_tune(args) -> int:

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hic_sym.sim.simulate import simulate
    from hic_sym.studies import tuning as tune
    from hic_sym.studies.analysis import TRACKING_METRIC, figures, force_metric_name
    from hic_sym.viz.plots import before_after_figure, gains_caption

    out = Path(args.out)
    scenario, jla, overrides = run_from_args(args)
    start = {k: v for k, v in overrides.items() if k != "ctrl"}  # the starting gains
    arm = {k: v for k, v in overrides.items() if k == "ctrl"}
    name = scenario if isinstance(scenario, str) else scenario.name
    staged = Staged()
    tmp = staged.folder(out)  # fails before the search if the folder cannot be made
    try:
        try:
            ranged = {} if args.nominal else dict(zip(("env", "margin"), env_from_args(args, scenario)[:2]))
            r = tune.tune(scenario, jla, free=args.free, bounds=_bounds(args.bound),
                          weights=key_values(args.weight, "--weight"), robust=args.robust, t_settle=args.t_settle,
                          max_iter=args.max_iter, **ranged, **overrides)
        except tune.TuneError as exc:
            if exc.best and args.nominal:  # a range tuning hands over no uncertified gains, not even as a best iterate
                exc.to_json(tmp / "best_iterate.json")  # the gains, their metrics and the advice
                staged.commit()  # the best iterate is the failed command's output
                raise ValueError(f"{exc} (written to {out / 'best_iterate.json'})") from None
            raise ValueError(str(exc)) from None
        r.to_json(tmp / "gains.json", name, jla, fixed=start,
                  scenario_file=str(Path(args.scenario_file).resolve()) if args.scenario_file else None)
        before, after = simulate(scenario, jla, **arm, **start), simulate(scenario, jla, **arm, **r.overrides)
        after.to_csv(tmp / "tuned.csv")
        label = before.scenario.label
        fig = before_after_figure(before, after, f"{label}: starting gains (before) and tuned: "
                                  f"{gains_caption(r.overrides)}", r.t_settle)
        fig.savefig(tmp / "before_after.png", dpi=110)
        plt.close(fig)
    except BaseException:
        staged.discard()
        raise
    staged.commit()
    mb, ma = r.metrics_before, r.metrics_after
    picked = " (the result: the cheapest point seen that holds the range)" if r.certificate and not r.success else ""
    print(f"{label}: IPOPT {r.status}{picked} in {r.seconds:.1f} s ({r.iterations} iterations, "
          f"{r.evaluations} evaluations; code built in {r.build_seconds:.1f} s)")
    force = (f"{force_metric_name(r.t_settle)} {figures(mb['force_err_N'])} -> {figures(ma['force_err_N'])} N, "
             if 0.0 in before.scenario.S else "")
    print(f"  cost (a sum of time-averaged squares, from t = {r.t_settle:g} s) {r.cost_before:.4g} -> {r.cost_after:.4g}; "
          f"{TRACKING_METRIC} {figures(mb['tracking_mm'])} -> {figures(ma['tracking_mm'])} mm, {force}"
          f"worst joint excursion {figures(mb['excursion_deg'])} -> {figures(ma['excursion_deg'])} deg")
    if r.robust:
        ho = r.robust.get("held_out", {})
        what = "environments" if r.certificate else "plants"
        print(f"  robust over {r.robust['plants']} {what} (worst sample {r.robust['worst_index']}, cost "
              f"{r.robust['worst_cost']:.4g}); held-out {ho.get('plants', 0)}: 95th percentiles "
              f"{TRACKING_METRIC} {ho.get('p95_tracking_mm', float('nan')):.4g} mm, "
              f"force {ho.get('p95_force_err_N', float('nan')):.4g} N")
    if r.certificate:
        ho = (r.robust or {}).get("held_out", {})
        print(f"  certificate: {r.certificate['verdict']}")
        if ho:
            print(f"  held-out: {ho['diverged']} of {ho['plants']} device runs over the range diverged, "
                  f"{ho.get('latched', 0)} latched")
    else:
        print("  tuned on the nominal model only (--nominal): no range, no certificate; 'hic-sym stability' "
              "and 'export' check these gains against the scenario's range")
    print(f"  {gains_caption(r.overrides)}")
    print(f"wrote {out / 'gains.json'}, {out / 'before_after.png'} and {out / 'tuned.csv'}")
    for w in r.warnings:  # also in gains.json
        print(f"hic-sym: warning: {w['message']}", file=sys.stderr)
    return 0


def _cmd_animate(args) -> int:
    import time

    import matplotlib

    matplotlib.use("Agg")

    from hic_sym.sim.simulate import simulate
    from hic_sym.viz import animation
    from hic_sym.viz.plots import gains_caption

    t0 = time.perf_counter()
    path = animation.check_output(args.out)  # before any work
    scenario, jla, overrides = run_from_args(args)
    if args.T is not None:
        overrides["T"] = args.T
    run_kw = run_overrides(args)  # the tank, t_loss, F_delay, the sampling: captioned apart from the gains
    gains = {k: v for k, v in overrides.items() if k not in ("ctrl", "T") and k not in run_kw}
    r = simulate(scenario, jla=jla, on_divergence="keep", **overrides)
    caption = ("; ".join([f"gains: {gains_caption(gains)}" if gains else "the paper's gains"]
                         + [f"{k} = {v:g}" if not isinstance(v, str) else f"{k} = {v}" for k, v in run_kw.items()]))
    S = r.scenario.S
    study = {(1.0, 1.0): "position in x and y", (1.0, 0.0): "position in x, force in y",
             (0.0, 1.0): "force in x, position in y", (0.0, 0.0): "force in x and y"}[tuple(S)]
    kind = {(1.0, 1.0): "IC"}.get(tuple(S), "HIC")
    jla_words = f"JLA {'on' if r.scenario.jla else 'off'}" if r.scenario.redundant else "2 joints, no JLA"
    anim = animation.animate(r, fps=args.fps, speed=args.speed, title=f"{kind}: {study}, {jla_words}", caption=caption)
    with Staged() as staged:
        animation.save(anim, staged.file(path))
    _warn_wall_crossings(r)  # the links drawn red
    print(f"{r.scenario.label}: {len(anim.frame_indices)} frames at {args.fps:g} fps ({args.speed:g}x real time)"
          f"{'; diverged: ' + r.diverged if r.diverged else ''} -> {path} in {time.perf_counter() - t0:.1f} s")
    return 0


def _cmd_sweep(args) -> int:
    import time

    from hic_sym.studies import sweep

    arm = arm_from_args(args)
    given = arm is not None or bool(getattr(args, "gains", None) or getattr(args, "gain", None))
    # every field checked before anything starts: here, or (with the arm and gains of the options,
    # which the spec's runs are checked with) below
    spec = sweep.load_spec(args.spec, check=not given)
    gains = gains_from_args(args, spec.ctrl.n if arm is None else arm.n)
    if arm is not None or gains:
        d = spec.as_dict()
        d["fixed"] = {**d["fixed"], **gains}
        d["arm"] = arm.as_dict() if arm is not None else d["arm"]
        spec = sweep.load_spec(d)
    if args.scheduler and args.local_cluster:
        raise ValueError("give --scheduler or --local-cluster, not both")
    cluster = client = None
    try:
        if args.local_cluster:
            cluster, client = sweep.local_cluster(args.local_cluster)
            print(f"local Dask cluster of {args.local_cluster} workers; dashboard: {client.dashboard_link}")
        elif args.scheduler:
            client = sweep.connect(args.scheduler)
            print(f"Dask scheduler {args.scheduler}; dashboard: {client.dashboard_link}")
        t0 = time.perf_counter()
        if args.sobol:
            res = sweep.sensitivity(spec, args.out, n=args.sobol, executor=client, progress=not args.no_progress)
            seconds = time.perf_counter() - t0
            print(f"Sobol' indices over {res.runs} runs ({seconds:.1f} s); S1 and ST with 95 % half-widths:")
            for m in res.metrics:
                print(f"  {m}" + (f" ({res.replaced[m]} non-finite values replaced)" if res.replaced[m] else ""))
                for name in res.inputs:
                    print(f"    {name:12s} S1 {res.S1[m][name]:6.3f} +- {res.S1_conf[m][name]:.3f}   "
                          f"ST {res.ST[m][name]:6.3f} +- {res.ST_conf[m][name]:.3f}")
            return 0
        done = sweep.sweep(spec, args.out, executor=client, progress=not args.no_progress)
        seconds = time.perf_counter() - t0
        rate = done["written"] and (done["runs"] * done["written"] / done["chunks"]) / seconds
        print(f"{done['runs']} run{'s' * (done['runs'] != 1)} in {done['chunks']} chunk{'s' * (done['chunks'] != 1)}: "
              f"{done['written']} written, {done['skipped']} already on "
              f"disk; {seconds:.1f} s ({rate:.3g} runs/s) -> {done['out']}")
        return 0
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()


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
        raise ValueError(f"{args.gains}: its scenario {name!r} is not one of the paper's and the file records no "
                         "scenario_file: give the scenario the gains are for with --scenario-file")
    n, which = arm_joints(args, arm)
    sc = load_scenario_file(path, n, which) if path else named_scenario(name)
    if len(sc.q0) != n:  # the paper's scenario on another arm: its start pose is meaningless there
        raise ValueError(f"{args.gains}: its scenario {name!r} is the paper arm's ({len(sc.q0)} joints) but "
                         f"{which} has {n}: give the scenario the gains are for with --scenario-file")
    return dataclasses.replace(sc, jla=bool(record["jla"])) if "jla" in record else sc


def _export_overrides(args, n: int = 3, record: dict | None = None) -> tuple[dict, dict]:
    """(overrides, origin) for an export: ``--gains FILE``'s gains, tick and tank parameters (labelled
    with the file and its hash; the run's own options a tuning recorded, such as its sampling or
    sensor delay, are no controller default and are left out, said on stderr), ``--gain`` and
    ``--tick-param`` items on top, each key with where it came from, and the scenario file's
    (``record``: the gains file's, ``gains_record``; read here if not given)."""
    from hic_sym.codegen.export import DEFAULT_KEYS, file_label
    from hic_sym.progress import note

    out, origin = {}, {}
    if getattr(args, "gains", None):
        from hic_sym.studies.tuning import load_overrides

        file = load_overrides(args.gains)
        left = {k: v for k, v in file.items() if k not in DEFAULT_KEYS}
        if left:
            note(f"hic-sym: note: {args.gains}: the tuning's run options are not compiled into the export: "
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


def _cmd_export(args) -> int:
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
    except ValueError as exc:
        raise ValueError(f"{args.gains}: {exc}" if args.gains else str(exc)) from None
    if args.gains and not _stable_for_export(args, arm, record, scenario, overrides):
        return 1
    if args.what == "fmu":
        from hic_sym.codegen.fmu import export_fmu

        out = export_fmu(args.out, arm, overrides, float32=args.float32, scenario=scenario, origin=origin)
        print(f"exported the tick as an FMI 2.0 co-simulation FMU ({out['model_identifier']}, "
              f"{len(out['variables'])} variables, hash {out['source_hash'][:12]}) -> {args.out}")
        return 0
    with Staged() as staged:
        manifest = export_c(staged.folder(args.out), arm, overrides, scenario, origin)
    files = sorted(p.name for p in Path(args.out).iterdir() if p.is_file())
    print(f"exported the controller and the tick (hash {manifest['source_hash'][:12]}) -> {args.out}: {', '.join(files)}; "
          f"defaults: {manifest['export']['source']}")
    return 0


_TICK_ONLY = ("float32", "gains", "gain", "tick_param", "allow_unstable", "walls", "wall_damping", "delays",
              "mass_spread", "noise", "margin")


def _export_plant(args) -> int:
    """``export fmu --plant``: the arm's plant and the scenario's wall as an FMU (``codegen.fmu_plant``)."""
    from hic_sym.codegen.fmu_plant import export_plant_fmu
    from hic_sym.sim.scenario_file import load_scenario_file

    if args.what != "fmu":
        raise ValueError("--plant is for 'export fmu' (the plant as an FMU; export c writes the controller and the tick)")
    for name in _TICK_ONLY:
        if getattr(args, name, None) not in (None, False, []):
            raise ValueError(f"--{name.replace('_', '-')} is for the tick's FMU: the plant FMU takes the arm and "
                             "--scenario-file only")
    arm = arm_from_args(args)
    scenario = load_scenario_file(args.scenario_file) if args.scenario_file else None
    out = export_plant_fmu(args.out, arm, scenario)
    print(f"exported the plant as an FMI 2.0 co-simulation FMU ({out['model_identifier']}, {len(out['variables'])} "
          f"variables, hash {out['source_hash'][:12]}) -> {args.out}")
    return 0


def _stable_for_export(args, arm, record, scenario, overrides: dict) -> bool:
    """Whether the gains file's gains hold its recorded range (or, without one, the scenario's; said
    so) on the device loop: the stability map of ``hic-sym stability``, printed when they do not.
    ``--allow-unstable`` exports them anyway, saying so."""
    from hic_sym.studies.stability import stability_map

    env, margin, source = env_from_args(args, scenario, record)
    if not record.get("environment"):
        print(f"hic-sym: note: {args.gains} records no environment range: checked against {source} range", file=sys.stderr)
    ov = {**({"ctrl": arm} if arm is not None else {}), **overrides}  # what the export compiles in
    m = stability_map(scenario, scenario.jla, env=env, margin=margin, **ov)
    if m.holds:
        print(f"checked: {m.verdict()}")
        return True
    msg = f"{args.gains}: {m.verdict()}; {m.why()}"
    if args.allow_unstable:
        print(f"hic-sym: warning: exported although {msg} (--allow-unstable)", file=sys.stderr)
        return True
    print(f"hic-sym: error: refusing to export gains that are not stable over the range: {msg} "
          "(--allow-unstable to export them anyway)", file=sys.stderr)
    return False


def _cmd_stability(args) -> int:
    import csv

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hic_sym.studies.stability import stability_map
    from hic_sym.viz.plots import stability_figure

    scenario, jla, overrides = run_from_args(args)
    env, margin, source = env_from_args(args, scenario, gains_record(args.gains))
    m = stability_map(scenario, jla, env=env, margin=margin, n_walls=args.n_walls, n_delays=args.n_delays,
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
    flags = any(getattr(args, k) is not None for k in ("walls", "wall_damping", "delays", "mass_spread", "noise"))
    print(f"{m.label}: {len(m.points)} points over {source} range{' with the flags over it' if flags else ''}, "
          f"in {m.seconds:.1f} s")
    print(f"  {m.verdict()}")
    if not m.holds:
        print(f"  why: {m.why()}")
    print(f"  prediction against simulation: {ag['agreed']} agree, {ag['disagreed']} disagree, {ag['excluded']} within "
          f"0.02 of rho = 1 and {ag['not_simulated']} not simulated")
    for text in m.notes:
        print(f"  note: {text}")
    print(f"wrote {out / 'stability.csv'} and {out / 'stability.png'}")
    return 0 if m.holds else 1


def _export_command(sub, parents) -> None:
    """The ``export`` subcommand's parser (``export c`` or ``export fmu``)."""
    ex = sub.add_parser("export", parents=parents,
                        help="the controller and the tick for an arm as C sources, or the tick (or the arm's plant) as an FMU")
    ex.add_argument("what", choices=("c", "fmu"), help="what to export: c (sources, headers, manifest, README.md) "
                                                       "or fmu (an FMI 2.0 co-simulation FMU of the tick, or with --plant "
                                                       "of the arm's plant; docs/fmu.md)")
    ex.add_argument("--out", required=True, help="the folder to write into (c) or the .fmu file (fmu)")
    ex.add_argument("--float32", action="store_true", help="fmu: the tick in single precision (hic_tick_f32)")
    ex.add_argument("--plant", action="store_true",
                    help="fmu: the arm's plant (its dynamics, friction and the scenario's wall; inputs tau, outputs q, "
                         "dq, F_e, x) instead of the tick, to close the loop with the tick's FMU (docs/fmu.md)")
    ex.add_argument("--scenario-file", metavar="FILE",
                    help="the scenario whose S, jla and step h the defaults carry, and the gains are checked on "
                         "(default: the gains file's); with --plant, its wall, step h and start state")
    ex.add_argument("--tick-param", action="append", metavar="NAME=V",
                    help="a tick parameter's default (f_c, dtau_max, k_stale, v_max, v_ref_max, q_tol; dt is the "
                         "scenario's step h); repeatable")
    ex.add_argument("--allow-unstable", action="store_true",
                    help="with --gains: export gains that are not stable over their range (says so)")
    ex.set_defaults(fn=_cmd_export)


def _stability_command(sub, parents) -> None:
    st = sub.add_parser("stability", parents=parents,
                        help="the device loop's stability over an environment range: CSV, map, verdict (exit 1: not stable)")
    st.add_argument("--n-walls", type=int, default=5, help="wall stiffnesses on the grid (log-spaced; default 5)")
    st.add_argument("--n-delays", type=int, default=4, help="delays on the grid (default 4)")
    st.add_argument("--n-path", type=int, default=4, help="frozen operating points along the reference (default 4)")
    st.add_argument("--out", required=True, help="folder for stability.csv and stability.png")
    st.set_defaults(fn=_cmd_stability)


def _cmd_identify(args) -> int:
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
            raise ValueError(f"{path}: the log has the hand's force, whose torques need the hand point, but {args.urdf} has "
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
        print(f"hic-sym: warning: {len(poor)} of {ident.base.count} base parameters are poorly determined by "
              f"{args.log} (3 std above their size): {'; '.join(poor)}: the log hardly excites them; record an "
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
        caption = f"Measured and predicted torques of {shown} ({'validation' if checks else 'the fit'}), {window}."
        (out / "report.md").write_text(report(ident, arm, Path(args.log).name, validation, "torques.png", caption))
    worst = max(validation.values(), key=lambda v: v.max()) if validation else ident.fit_rms
    print(f"identified {ident.base.count} base parameters from {args.log}; torque RMS "
          f"{', '.join(f'{v:.3g}' for v in worst)} N m ({'validation' if validation else 'fit'}) -> "
          f"{Path(args.out) / 'identified.urdf'}, report.md, torques.png")
    return 0


def _cmd_bench(args) -> int:
    from hic_sym import bench

    with Staged() as staged:
        bench.run(staged.folder(args.out), peers=not args.no_peers, quick=args.quick, only=args.only,
                  tables=not args.no_tables)
    print(f"wrote {Path(args.out) / 'bench.md'} and {Path(args.out) / 'bench.png'}")
    return 0


def _pil_run(args) -> tuple:
    """(scenario, jla, overrides, origin, faults) of pil and verify-target: the run's options, the arm
    and its gains (``--gains``, ``--gain``, ``--tick-param``, ``--tank``: each input's origin as
    ``export c`` labels it), the faults (none with ``--no-faults``, else the defaults placed in the run)."""
    from hic_sym.control.tank import TANK_NAMES
    from hic_sym.target import NO_FAULTS, Faults, run_ticks

    args.sampling = "tick"  # the commands run the device tick: --tick-param needs no --sampling
    scenario, jla, overrides = run_from_args(args)
    overrides.update({"T": args.T} if args.T is not None else {})
    arm = overrides.get("ctrl")
    origin = {**dict.fromkeys([k for k in TANK_NAMES if k in overrides], "--tank, --tank-param"),
              **_export_overrides(args, 3 if arm is None else arm.n)[1]}
    faults = NO_FAULTS if getattr(args, "no_faults", False) else Faults.placed(run_ticks(scenario, jla, **overrides))
    return scenario, jla, overrides, origin, faults


def _cmd_pil(args) -> int:
    from hic_sym.target import pil
    from hic_sym.target.report import write_pil

    scenario, jla, overrides, origin, faults = _pil_run(args)
    bag = Path(args.out).suffix.lower() == ".mcap"  # the target's run as a ROS 2 bag, no report
    with Staged() as staged:
        r = pil(scenario, jla, precision="double" if args.double else "float32", faults=faults, origin=origin,
                **overrides)  # --tank, --tank-param: the run's
        if bag:
            from hic_sym.studies.logs import write_run_bag

            write_run_bag(staged.file(args.out), r.target)
            written = [args.out]
        else:
            written = [str(Path(args.out) / f) for f in write_pil(r, staged.folder(args.out))]
    print(r.summary(r.target.scenario.label))
    print(f"wrote {', '.join(written)}")
    return 0


def _cmd_verify_target(args) -> int:
    from hic_sym.target import verify_target

    scenario, jla, overrides, origin, _ = _pil_run(args)
    with Staged() as staged:
        v = verify_target(staged.folder(args.out), None, scenario, jla, origin, **overrides)
    print("\n".join([*(r.summary(name) for name, r in v.runs.items()), f"wrote {Path(args.out) / v.page.name}: {v.unmet()}"]))
    return 1 if v.unmet().split()[0] != "0" else 0  # a bar not met fails the command (the report is written)


def _target_commands(sub, arm, quiet) -> None:
    """The commands of the controller on its target (``hic_sym.target``): pil, verify-target."""
    pl = sub.add_parser("pil", parents=[run_options(device=True), arm, quiet],
                        help="processor in the loop: the tick on the emulated Cortex-M4F, the plant on the host; CSV, figure")
    pl.add_argument("--T", type=float, help="horizon (s; default 4, or the scenario file's)")
    pl.add_argument("--double", action="store_true", help="the double build on the target (software floating point)")
    pl.add_argument("--no-faults", action="store_true",
                    help="no injected faults (default: a NaN sample, a stalled counter and resets, placed in the run)")
    pl.add_argument("--out", required=True, help="folder for pil.csv and pil.png, or run.mcap: the target's run as a ROS 2 bag "
                                                   "(joint states, wrench, reference, hand, fault bits)")
    pl.set_defaults(fn=_cmd_pil)
    vt = sub.add_parser("verify-target", parents=[scenario_options(), arm, quiet],
                        help="the target's verification report: PIL, instructions, sizes, symbols, warnings, coverage")
    vt.add_argument("--T", type=float, help="horizon (s; default 4, or the scenario file's)")
    vt.add_argument("--out", required=True, help="folder for report.md, pil.png and the PIL runs' CSVs")
    vt.set_defaults(fn=_cmd_verify_target)


def parser() -> argparse.ArgumentParser:
    """The command line's argparse parser (every command, every option with its help)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        __version__ = version("hic_sym")
    except PackageNotFoundError:  # a source tree on PYTHONPATH, not installed
        __version__ = "unknown (not installed)"
    p = _Parser(prog="hic-sym", description=__doc__.split("\n\n")[0].replace("``", ""))
    p.add_argument("--version", action="version", version=f"hic-sym {__version__}", help="print the version and exit")
    p.add_argument("--quiet", action="store_true", help="no progress bars or notes on stderr (also HIC_SYM_QUIET=1)")
    sub = p.add_subparsers(dest="cmd", parser_class=_Parser, metavar="COMMAND")
    arm, run, ranges = arm_options(), run_options(), range_options()
    quiet = argparse.ArgumentParser(add_help=False)  # --quiet after the command too
    quiet.add_argument("--quiet", action="store_true", default=argparse.SUPPRESS, help="no progress bars or notes on stderr")
    b = sub.add_parser("build", parents=[quiet], help="generate and compile the C code into generated/")
    b.add_argument("--force", action="store_true", help="regenerate and recompile even if current")
    b.set_defaults(fn=_cmd_build)
    s = sub.add_parser("simulate", parents=[run, arm, quiet], help="run one scenario and write its time series as CSV")
    s.add_argument("--interpreted", action="store_true", help="use the interpreted Functions")
    s.add_argument("--h", type=float, help="step (s; default 1e-3, or the scenario file's)")
    s.add_argument("--T", type=float, help="horizon (s; default 4, or the scenario file's)")
    s.add_argument("--out", required=True, help="CSV file, or a ROS 2 bag if it ends in .mcap (sensor_msgs/JointState "
                                                "on /joint_states: q, dq, tau as effort; the hand's force on /wrench)")
    s.add_argument("--plot", help="PNG file")
    s.set_defaults(fn=_cmd_simulate)
    r = sub.add_parser("reproduce", parents=[quiet], help="the paper's four scenarios: CSV and PNG each")
    r.add_argument("--out", required=True, help="output folder")
    r.set_defaults(fn=_cmd_reproduce)
    t = sub.add_parser("tune", parents=[run, arm, ranges, quiet],
                       help="tune gains by IPOPT on the compiled closed loop; JSON, figure and CSV")
    t.add_argument("--free", default="W_v,B_d,K_d,M_d", help="comma-separated gains to tune (default W_v,B_d,K_d,M_d)")
    t.add_argument("--robust", type=int, metavar="N", help="average the cost over N plants with +-20 %% masses and inertias")
    t.add_argument("--weight", action="append", metavar="TERM=W", help="cost weight (position, force, effort, limits)")
    t.add_argument("--bound", action="append", metavar="GAIN=LO:HI", help="bounds of a free gain")
    t.add_argument("--t-settle", type=float, default=0.5, help="the cost starts here (s; below the horizon T)")
    t.add_argument("--max-iter", type=int, default=100, help="IPOPT iterations")
    t.add_argument("--nominal", action="store_true",
                   help="tune on the nominal model alone (no range, no certificate: not gains for a device)")
    t.add_argument("--out", required=True, help="folder for gains.json, before_after.png, tuned.csv")
    t.set_defaults(fn=_cmd_tune)
    a = sub.add_parser("animate", parents=[run, arm, quiet], help="the arm moving: links, wall, paths, contact force; GIF or MP4")
    a.add_argument("--T", type=float, help="horizon (s; default 4, or the scenario file's)")
    a.add_argument("--fps", type=float, default=25.0, help="frames a second")
    a.add_argument("--speed", type=float, default=1.0, help="seconds of the run a second (1 = real time)")
    a.add_argument("--out", required=True, help="arm.gif (Pillow) or arm.mp4 (needs ffmpeg)")
    a.set_defaults(fn=_cmd_animate)
    sw = sub.add_parser("sweep", parents=[arm, quiet],
                        help="a sweep or Monte Carlo from a TOML spec into a Parquet dataset (resumes)")
    sw.add_argument("spec", help="the spec, a TOML file (docs/sweeps.md; scenario_file = ... names a scenario file)")
    sw.add_argument("--out", required=True, help="the Parquet dataset (a directory), e.g. results.parquet")
    sw.add_argument("--scheduler", help="a Dask scheduler's address (tcp://host:8786)")
    sw.add_argument("--local-cluster", type=int, metavar="N", help="start a local Dask cluster of N worker processes")
    sw.add_argument("--sobol", type=int, metavar="N", help="Sobol' indices (SALib) from N (D + 2) runs, N a power of 2")
    sw.add_argument("--no-progress", action="store_true", help="no progress bar")
    sw.set_defaults(fn=_cmd_sweep)
    _stability_command(sub, [run, arm, ranges, quiet])
    _export_command(sub, [arm, ranges, quiet])
    idf = sub.add_parser("identify", parents=[arm_options(gains=False), quiet],
                         help="the arm's base inertial parameters and friction from a log; URDF and report")
    idf.add_argument("log", help="the log at a fixed rate: a CSV with columns t,q1..qn,tau1..taun (rad, N m; dq1..dqn "
                                 "and Fx,Fy read too: simulate's CSV is one), or a ROS 2 bag (a folder with metadata.yaml, "
                                 "a .mcap or .db3 file) of sensor_msgs/JointState, joints matched by the URDF's names")
    idf.add_argument("--validate", action="append", metavar="LOG", help="another log to check the torques on; repeatable")
    idf.add_argument("--joint-states", "--topic", dest="topic", metavar="TOPIC",
                     help="a bag's JointState topic (default: its only one)")
    idf.add_argument("--wrench", metavar="TOPIC", help="a bag's WrenchStamped topic of the hand's force in the arm's plane "
                                                      "(default: its only one, if any; none: not read)")
    idf.add_argument("--cutoff", type=float, default=10.0, help="the low-pass filter's cutoff (Hz; default 10)")
    idf.add_argument("--no-friction", action="store_true", help="no joint friction in the model")
    idf.add_argument("--out", required=True, help="folder for identified.urdf, report.md, torques.png")
    idf.set_defaults(fn=_cmd_identify)
    be = sub.add_parser("bench", parents=[quiet], help="time every benchmark case side by side; table, Markdown and bar chart")
    be.add_argument("--out", default="out", help="folder for bench.md and bench.png")
    be.add_argument("--no-peers", action="store_true", help="skip Pinocchio and MuJoCo")
    be.add_argument("--quick", action="store_true", help="fewer repeats")
    be.add_argument("--only", help="only the cases whose name contains this text (and the reference case)")
    be.add_argument("--no-tables", action="store_true",
                    help="the cases' table only (no C floor, tick timing, sweep, Monte Carlo or robust tables)")
    be.set_defaults(fn=_cmd_bench)
    _target_commands(sub, arm, quiet)
    return p


def command_parser(name: str) -> argparse.ArgumentParser:
    """The parser of one command, ``hic-sym NAME`` (its options and their help, as ``--help`` shows
    them); ValueError for no such command."""
    sub = next(a for a in parser()._actions if isinstance(getattr(a, "choices", None), dict))
    if name not in sub.choices:
        raise ValueError(f"no command {name!r} (one of {', '.join(sub.choices)})")
    return sub.choices[name]


def options_table(name: str) -> str:
    """Every option of ``hic-sym NAME`` but ``--help`` as a Markdown table (option, its help), in
    ``--help``'s order: docs/cli.md carries the target commands' tables as this writes them (a test
    compares them, so the page and the help cannot drift apart)."""
    rows = ["| option | meaning |", "| --- | --- |"]
    for a in command_parser(name)._actions:
        if not a.option_strings or "-h" in a.option_strings:
            continue
        takes = a.nargs != 0
        shown = a.metavar or ("{" + ",".join(a.choices) + "}" if a.choices else a.dest.upper())
        flag = ", ".join(f"{o} {shown}" if takes else o for o in a.option_strings)
        text = (a.help or "") % {"default": a.default, "prog": f"hic-sym {name}"}
        rows.append(f"| `{flag}` | {text.replace('|', chr(92) + '|').replace('<', '&lt;')} |")  # no raw HTML in MyST
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    from hic_sym.codegen.build import BuildError, HicSymWarning
    from hic_sym.progress import quieted
    from hic_sym.sim.runs import SimulationError
    from hic_sym.sim.step_size import one_warning

    p = parser()
    args = p.parse_args(argv)
    if args.cmd is None:  # a bare hic-sym: the commands
        p.print_help()
        return 0
    with quieted(args.quiet), warnings.catch_warnings():
        warnings.simplefilter("always", HicSymWarning)
        warnings.formatwarning = lambda msg, cat, *a, **k: f"hic-sym: {cat.__name__}: {msg}\n"
        try:
            with one_warning():  # the step-size guard: one warning a command, for the stiffest of its runs
                return args.fn(args)
        except (ValueError, OSError, BuildError, SimulationError, ImportError) as exc:
            print(f"hic-sym: error: {exc}".splitlines()[0], file=sys.stderr)
            return 2
        except KeyboardInterrupt:  # the staged outputs are already removed; no traceback
            print("hic-sym: interrupted", file=sys.stderr)
            return 130


if __name__ == "__main__":
    raise SystemExit(main())
