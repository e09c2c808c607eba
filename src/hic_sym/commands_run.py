"""The ``hic-sym`` commands that run the model: build, simulate, reproduce, tune, animate, sweep
(each a function of the parsed arguments returning the exit code; the parser is
``hic_sym.cli``'s)."""

from __future__ import annotations

import sys
from pathlib import Path

from hic_sym.flag_values import key_values
from hic_sym.options import (
    arm_from_args,
    env_from_args,
    gains_from_args,
    run_from_args,
    run_overrides,
)
from hic_sym.staging import Staged

__all__ = ["cmd_build", "cmd_simulate", "cmd_reproduce", "cmd_tune", "cmd_animate", "cmd_sweep"]


def cmd_build(args) -> int:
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
    from hic_sym.studies.analysis import (
        FORCE_METRIC,
        T_SETTLE,
        TRACKING_METRIC,
        figures,
        max_tracking_error,
        rms_force_error,
    )

    # three significant figures
    line = f"{TRACKING_METRIC} {figures(max_tracking_error(r) * 1e3)} mm"
    if 0.0 in r.scenario.S:
        line += (f"; {FORCE_METRIC} {figures(rms_force_error(r))} N" if r.t[-1] > T_SETTLE
                 else f"; no force metric (the run ends by t = {T_SETTLE:g} s)")
    return line + _latched_words(r)


def _latched_words(r) -> str:
    """'; LATCHED at t = ... s (the reasons)' where the device tick latched during the run, else
    ''."""
    import numpy as np

    from hic_sym.control.faults import decode_fault
    from hic_sym.control.tick import TICK_FAULT_BITS

    fault = (np.asarray(r.fault, dtype=float).ravel() if getattr(r, "fault", None) is not None
             else np.zeros(0))
    hit = (np.flatnonzero(np.isfinite(fault) & (fault.astype(np.int64) & 1 == 1)) if fault.size
           else [])
    if not len(hit):
        return ""
    k = int(hit[0])
    # the tick's own reasons (each text says "latched"); bit 1 alone: an invalid input or result
    why = [text for text in decode_fault(int(fault[k]), TICK_FAULT_BITS) if "latched" in text]
    why = why or [TICK_FAULT_BITS[1]]
    return f"; LATCHED at t = {r.t[k]:.3f} s ({'; '.join(why)}): the safe torque from then on"


def cmd_simulate(args) -> int:
    import numpy as np

    from hic_sym.sim.simulate import simulate

    scenario, jla, overrides = run_from_args(args)  # the scenario file checked before any work
    overrides.update({k: v for k, v in (("h", args.h), ("T", args.T)) if v is not None})
    with Staged() as staged:
        out = staged.file(args.out)
        if args.plot and not Path(args.plot).suffix:
            raise ValueError(f"--plot needs a file extension (.png, .pdf, .svg), got {args.plot!r}")
        plot = staged.file(args.plot) if args.plot else None
        r = simulate(scenario, jla=jla, backend="interpreted" if args.interpreted else "compiled",
                     **overrides)
        tank = bool(overrides.get("tank"))
        # a ROS 2 bag: joint states, wrench, reference, hand, faults (docs/cli.md)
        if out.suffix.lower() == ".mcap":
            from hic_sym.studies.bags import write_run_bag

            write_run_bag(out, r)
        else:
            r.to_csv(out, tank=tank)  # with --tank, the tank's E_t, W_out, W_in columns
        if plot:
            _save_figure(r, plot)
        metrics = _metrics_line(r) + (f"; tank: lowest E_t {np.nanmin(r.tank[:, 0]):.4g} J"
                                      if tank else "")
    print(f"{r.scenario.label} ({r.backend}): {len(r.t)} rows -> {args.out}; {metrics}")
    _warn_wall_crossings(r)
    return 0


def _warn_wall_crossings(r) -> None:
    """One warning line per link through the wall (the model's wall stops the hand only)."""
    from hic_sym.studies.analysis import wall_crossings

    for c in wall_crossings(r)[0]:
        print(f"hic-sym: warning: link {c.link} crosses the wall from t = {c.first_t:.3f} s for "
              f"{c.duration:.3f} s, {c.depth:.3g} m below its surface", file=sys.stderr)


def cmd_reproduce(args) -> int:
    import numpy as np

    from hic_sym.sim.scenarios import PAPER_SCENARIOS
    from hic_sym.sim.simulate import simulate

    with Staged() as staged:
        tmp = staged.folder(args.out)
        for sc in PAPER_SCENARIOS:
            r = simulate(sc)
            r.to_csv(tmp / f"{sc.label}.csv")
            _save_figure(r, tmp / f"{sc.label}.png")
            qr = " ".join(
                f"q{i + 1}[{np.degrees(r.q[:, i].min()):.1f},{np.degrees(r.q[:, i].max()):.1f}]"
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


def cmd_tune(args) -> int:
    out = Path(args.out)
    r, before = _tune_and_write(args, out)
    _print_tuned(r, before)
    print(f"wrote {out / 'gains.json'}, {out / 'before_after.png'} and {out / 'tuned.csv'}")
    for w in r.warnings:  # also in gains.json
        print(f"hic-sym: warning: {w['message']}", file=sys.stderr)
    return 0


def _tune_and_write(args, out: Path) -> tuple:
    """(the tuning's result, the run with the starting gains): the gains tuned, gains.json,
    tuned.csv and before_after.png staged into ``out`` and committed (a nominal tuning that fails
    leaves best_iterate.json there)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hic_sym.sim.simulate import simulate
    from hic_sym.studies import tuning as tune
    from hic_sym.viz.plots import before_after_figure, gains_caption

    scenario, jla, overrides = run_from_args(args)
    start = {k: v for k, v in overrides.items() if k != "ctrl"}  # the starting gains
    arm = {k: v for k, v in overrides.items() if k == "ctrl"}
    name = scenario if isinstance(scenario, str) else scenario.name
    staged = Staged()
    tmp = staged.folder(out)  # fails before the search if the folder cannot be made
    try:
        try:
            ranged = {} if args.nominal else dict(zip(("env", "margin"),
                                                      env_from_args(args, scenario)[:2]))
            r = tune.tune(scenario, jla, free=args.free, bounds=_bounds(args.bound),
                          weights=key_values(args.weight, "--weight"), robust=args.robust,
                          t_settle=args.t_settle, max_iter=args.max_iter, **ranged, **overrides)
        except tune.TuneError as exc:
            # a range tuning hands over no uncertified gains, not even as a best iterate
            if exc.best and args.nominal:
                exc.to_json(tmp / "best_iterate.json")  # the gains, their metrics and the advice
                staged.commit()  # the best iterate is the failed command's output
                raise ValueError(f"{exc} (written to {out / 'best_iterate.json'})") from None
            raise ValueError(str(exc)) from None
        r.to_json(tmp / "gains.json", name, jla, fixed=start,
                  scenario_file=str(Path(args.scenario_file).resolve()) if args.scenario_file
                  else None)
        before = simulate(scenario, jla, **arm, **start)
        after = simulate(scenario, jla, **arm, **r.overrides)
        after.to_csv(tmp / "tuned.csv")
        fig = before_after_figure(before, after, f"{before.scenario.label}: starting gains "
                                  f"(before) and tuned: {gains_caption(r.overrides)}", r.t_settle)
        fig.savefig(tmp / "before_after.png", dpi=110)
        plt.close(fig)
    except BaseException:
        staged.discard()
        raise
    staged.commit()
    return r, before


def _print_tuned(r, before) -> None:
    """The tuning's summary on stdout: IPOPT's status, the cost and the metrics before and after,
    the robust and held-out figures, the certificate, the gains."""
    from hic_sym.studies.analysis import TRACKING_METRIC, figures, force_metric_name
    from hic_sym.viz.plots import gains_caption

    mb, ma = r.metrics_before, r.metrics_after
    picked = (" (the result: the cheapest point seen that holds the range)"
              if r.certificate and not r.success else "")
    print(f"{before.scenario.label}: IPOPT {r.status}{picked} in {r.seconds:.1f} s "
          f"({r.iterations} iterations, {r.evaluations} evaluations; code built in "
          f"{r.build_seconds:.1f} s)")
    force = (f"{force_metric_name(r.t_settle)} {figures(mb['force_err_N'])} -> "
             f"{figures(ma['force_err_N'])} N, " if 0.0 in before.scenario.S else "")
    print(
        f"  cost (a sum of time-averaged squares, from t = {r.t_settle:g} s) {r.cost_before:.4g} "
        f"-> {r.cost_after:.4g}; "
        f"{TRACKING_METRIC} {figures(mb['tracking_mm'])} -> {figures(ma['tracking_mm'])} "
        f"mm, {force}"
        f"worst joint excursion {figures(mb['excursion_deg'])} -> {figures(ma['excursion_deg'])} "
        "deg")
    if r.robust:
        ho = r.robust.get("held_out", {})
        what = "environments" if r.certificate else "plants"
        print(
            f"  robust over {r.robust['plants']} {what} (worst sample {r.robust['worst_index']}, "
            f"cost {r.robust['worst_cost']:.4g}); held-out {ho.get('plants', 0)}: 95th "
            f"percentiles {TRACKING_METRIC} {ho.get('p95_tracking_mm', float('nan')):.4g} mm, "
            f"force {ho.get('p95_force_err_N', float('nan')):.4g} N")
    if r.certificate:
        ho = (r.robust or {}).get("held_out", {})
        print(f"  certificate: {r.certificate['verdict']}")
        if ho:
            print(
                f"  held-out: {ho['diverged']} of {ho['plants']} device runs over the range "
                f"diverged, {ho.get('latched', 0)} latched")
    else:
        print(
            "  tuned on the nominal model only (--nominal): no range, no certificate; 'hic-sym "
            "stability' and 'export' check these gains against the scenario's range")
    print(f"  {gains_caption(r.overrides)}")


def cmd_animate(args) -> int:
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
    # the tank, t_loss, F_delay, the sampling: captioned apart from the gains
    run_kw = run_overrides(args)
    gains = {k: v for k, v in overrides.items() if k not in ("ctrl", "T") and k not in run_kw}
    r = simulate(scenario, jla=jla, on_divergence="keep", **overrides)
    caption = "; ".join([f"gains: {gains_caption(gains)}" if gains else "the paper's gains"]
                        + [f"{k} = {v:g}" if not isinstance(v, str) else f"{k} = {v}"
                           for k, v in run_kw.items()])
    S = r.scenario.S
    study = {(1.0, 1.0): "position in x and y", (1.0, 0.0): "position in x, force in y",
             (0.0, 1.0): "force in x, position in y", (0.0, 0.0): "force in x and y"}[tuple(S)]
    kind = {(1.0, 1.0): "IC"}.get(tuple(S), "HIC")
    jla_words = (f"JLA {'on' if r.scenario.jla else 'off'}" if r.scenario.redundant
                 else "2 joints, no JLA")
    anim = animation.animate(r, fps=args.fps, speed=args.speed,
                             title=f"{kind}: {study}, {jla_words}", caption=caption)
    with Staged() as staged:
        animation.save(anim, staged.file(path))
    _warn_wall_crossings(r)  # the links drawn red
    print(
        f"{r.scenario.label}: {len(anim.frame_indices)} frames at {args.fps:g} fps "
        f"({args.speed:g}x real time)"
        f"{'; diverged: ' + r.diverged if r.diverged else ''} -> {path} in "
        f"{time.perf_counter() - t0:.1f} s")
    return 0


def cmd_sweep(args) -> int:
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
            print(
                f"local Dask cluster of {args.local_cluster} workers; dashboard: "
                f"{client.dashboard_link}")
        elif args.scheduler:
            client = sweep.connect(args.scheduler)
            print(f"Dask scheduler {args.scheduler}; dashboard: {client.dashboard_link}")
        t0 = time.perf_counter()
        if args.sobol:
            res = sweep.sensitivity(spec, args.out, n=args.sobol, executor=client,
                                    progress=not args.no_progress)
            seconds = time.perf_counter() - t0
            print(
                f"Sobol' indices over {res.runs} runs ({seconds:.1f} s); S1 and "
                f"ST with 95 % half-widths:")
            for m in res.metrics:
                print(f"  {m}" + (f" ({res.replaced[m]} non-finite values replaced)"
                                  if res.replaced[m] else ""))
                for name in res.inputs:
                    print(
                        f"    {name:12s} S1 {res.S1[m][name]:6.3f} +- {res.S1_conf[m][name]:.3f}   "
                        f"ST {res.ST[m][name]:6.3f} +- {res.ST_conf[m][name]:.3f}")
            return 0
        done = sweep.sweep(spec, args.out, executor=client, progress=not args.no_progress)
        seconds = time.perf_counter() - t0
        rate = done["written"] and (done["runs"] * done["written"] / done["chunks"]) / seconds
        print(
            f"{done['runs']} run{'s' * (done['runs'] != 1)} in {done['chunks']} "
            f"chunk{'s' * (done['chunks'] != 1)}: {done['written']} written, "
            f"{done['skipped']} already on disk; {seconds:.1f} s ({rate:.3g} "
            f"runs/s) -> {done['out']}")
        return 0
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
