"""Sweep specifications: the TOML format, validated before any run (``load_spec``), its varied
inputs and their draws."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from hic_sym.arm.params import finite_number
from hic_sym.studies.sweep_spec import (
    DISTRIBUTIONS,
    GRAPH_INPUTS,
    METRICS,
    STUDY_INPUTS,
    SpecError,
    SweepSpec,
    Varied,
)

__all__ = ["number", "load_spec", "overrides_of_row", "overrides_of_rows", "dry_check"]

# not numbers, or fixing N (dt: the tick's, h)
_NOT_SWEPT = ("ctrl", "plant", "ref", "wall", "gains", "tick", "sensor", "F_noise", "q0", "dq0",
              "sampling", "h", "T", "dt", "logs")


def number(where: str, value) -> float:
    """``params.finite_number``, its ValueError as the spec's ``SpecError``."""
    try:
        return finite_number(where, value)
    except ValueError as exc:
        raise SpecError(str(exc)) from None


def _check_name(where: str, name: str) -> None:
    from hic_sym.sim.runs import OVERRIDES

    if name in STUDY_INPUTS:
        return
    if name in GRAPH_INPUTS or name == "sampling":
        raise SpecError(
            f"{where}.{name}: {name} changes the generated code: give it in "
            f"[fixed] or cross it in [grid]"
                        if name in GRAPH_INPUTS
                        else f"{where}.sampling: give the sampling in [fixed]")
    if name not in OVERRIDES or name in _NOT_SWEPT:
        allowed = sorted(set(OVERRIDES) - set(_NOT_SWEPT)) + list(STUDY_INPUTS)
        raise SpecError(f"{where}: unknown override {name!r} (one of {', '.join(allowed)})")


def _environment(table, fixed: dict, grid: dict, varied: list) -> list[Varied]:
    """A spec's ``[environment]`` table (``sim.env_range.EnvironmentRange``'s keys) as its draws
    (``EnvironmentRange.distributions`` at the spec's h): the range a tuning or ``hic-sym
    stability`` declares, swept as a Monte Carlo; none of its inputs may be set elsewhere in the
    spec."""
    if table is None:
        return []
    from hic_sym.sim.env_range import EnvironmentRange

    if "h" in grid:
        raise SpecError(
            "[environment] draws the delay in steps of h: h cannot be in [grid] with it")
    try:
        env = EnvironmentRange.from_dict(table, "[environment]")
        dists = env.distributions(float(fixed.get("h", 1e-3)))
    except ValueError as exc:
        raise SpecError(str(exc)) from None
    for name in dists:
        if name in fixed or name in grid or name in varied:
            where = "fixed" if name in fixed else "grid" if name in grid else "vary"
            raise SpecError(f"[environment] draws {name}, which is also in [{where}]")
    return [Varied(name, dist, lo, hi) for name, (dist, lo, hi) in dists.items()]


def load_spec(spec, check: bool = True) -> SweepSpec:
    """A ``SweepSpec`` from a TOML file path, a TOML string or a dict; ``SpecError`` names the first
    bad field (unknown override, distribution or metric, low > high, a non-positive chunk, ...)."""
    if isinstance(spec, SweepSpec):
        return spec
    d, path = _spec_dict(spec)
    known = {"scenario", "jla", "chunk", "seed", "runs", "metrics", "fixed", "grid", "vary",
             "scenario_file", "arm",
             "environment"}
    for k in d:
        if k not in known:
            raise SpecError(f"unknown spec field {k!r} (one of {', '.join(sorted(known))})")
    scenario, scenario_file, jla = _scenario_of(d, path)
    arm = d.get("arm")
    if arm is not None:
        from hic_sym.arm.params import ArmParams

        try:
            arm = ArmParams(**arm).as_dict()
        except (TypeError, ValueError) as exc:
            raise SpecError(f"arm: {exc}") from None
    ints = {}
    for k, default, lo in (("chunk", 100, 1), ("seed", 0, 0), ("runs", 1, 1)):
        v = d.get(k, default)
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            raise SpecError(f"{k} must be a whole number >= {lo}, got {v!r}")
        ints[k] = v
    metrics = d.get("metrics", list(METRICS))
    if not isinstance(metrics, (list, tuple)) or not metrics:
        raise SpecError(f"metrics must be a non-empty list, got {metrics!r}")
    for m in metrics:
        if m not in METRICS:
            raise SpecError(f"unknown metric {m!r} (one of {', '.join(METRICS)})")
    fixed, grid = _fixed_and_grid(d)
    vary = [_varied(k, p, fixed, grid) for k, p in dict(d.get("vary", {})).items()]
    vary += _environment(d.get("environment"), fixed, grid, [v.name for v in vary])
    spec = SweepSpec(scenario, jla, ints["chunk"], ints["seed"], ints["runs"], tuple(metrics),
                     fixed, grid, tuple(vary),
                     scenario_file, arm)
    if spec.runs > 1 and not spec.repeats:
        raise SpecError(
            f"runs = {spec.runs} repeats the [vary] draws and each run's sensor "
            f"noise, and this spec has "
            "neither ([vary], noise_sigma): its runs would all be the same run; leave "
            "runs out, or add them")
    if check:
        dry_check(spec)
    return spec


def _spec_dict(spec) -> tuple[dict, Path | None]:
    """A spec given as a TOML file path, a TOML string or a dict, as a dict, and its file's path
    (None if it has none)."""
    path = None
    if isinstance(spec, (str, Path)) and not (isinstance(spec, str) and "\n" in spec):
        path = Path(spec)
        try:
            text = path.read_text()
        except OSError as exc:
            raise SpecError(f"cannot read the spec {str(path)!r}: {exc.strerror}") from None
        spec = _toml(text, str(path))
    elif isinstance(spec, str):
        spec = _toml(spec, "the spec")
    if not isinstance(spec, dict):
        raise SpecError(
            f"a spec must be a TOML file, a TOML string or a dict, got {type(spec).__name__}")
    d = dict(spec)
    return d, path


def _scenario_of(d: dict, path: Path | None) -> tuple[str, str | None, bool]:
    """The spec's scenario, its scenario file (resolved from the spec's folder) and jla."""
    scenario = d.get("scenario", "hic")
    if scenario not in ("ic", "hic"):
        raise SpecError(f"scenario must be 'ic' or 'hic', got {scenario!r}")
    scenario_file = d.get("scenario_file")
    if scenario_file is not None:
        if "scenario" in d:
            raise SpecError("give scenario or scenario_file, not both")
        base = path.parent if isinstance(path, Path) else Path.cwd()
        scenario_file = str((base / str(scenario_file)).resolve())
        try:
            from hic_sym.sim.scenario_file import load_scenario_file

            file_jla = load_scenario_file(scenario_file).jla
        except ValueError as exc:
            raise SpecError(f"scenario_file: {exc}") from None
    jla = d.get("jla", True if scenario_file is None else file_jla)
    if not isinstance(jla, bool):
        raise SpecError(f"jla must be true or false, got {jla!r}")
    return scenario, scenario_file, jla


def _fixed_and_grid(d: dict) -> tuple[dict, dict]:
    """The spec's fixed overrides and its grid, checked."""
    fixed = {}
    for k, v in dict(d.get("fixed", {})).items():
        if k in ("h", "T", "sampling"):
            fixed[k] = v
            continue
        _check_name("fixed", k)
        fixed[k] = (tuple(number(f"fixed.{k}", x) for x in v) if isinstance(v, (list, tuple))
                    else number(f"fixed.{k}", v))
    grid = {}
    for k, vals in dict(d.get("grid", {})).items():
        if k in fixed:
            raise SpecError(f"grid.{k} is also in fixed")
        if k not in GRAPH_INPUTS:
            _check_name("grid", k)
        if not isinstance(vals, (list, tuple)) or not vals:
            raise SpecError(f"grid.{k} must be a non-empty list of numbers, got {vals!r}")
        grid[k] = tuple(number(f"grid.{k}", x) for x in vals)
    return fixed, grid


def _varied(k: str, p, fixed: dict, grid: dict) -> Varied:
    """The draw of ``vary.k`` (its table ``p``), checked."""
    _check_name("vary", k)
    if k in grid or k in fixed:
        raise SpecError(f"vary.{k} is also in {'grid' if k in grid else 'fixed'}")
    if not isinstance(p, dict):
        raise SpecError(f"vary.{k} must be a table with dist = ..., got {p!r}")
    extra = set(p) - {"dist", "low", "high", "mean", "sd"}
    if extra:
        raise SpecError(
            f"vary.{k}: unknown field {sorted(extra)[0]!r} (a draw has "
            f"dist, low, high, mean, sd)")
    dist = p.get("dist")
    if dist not in DISTRIBUTIONS:
        raise SpecError(
            f"vary.{k}: unknown distribution {dist!r} (one of {', '.join(DISTRIBUTIONS)})")
    foreign = sorted({"mean", "sd"} & set(p)) if dist != "normal" else []
    if foreign:
        raise SpecError(f"vary.{k}: a {dist} distribution takes low and high, not {foreign[0]}")
    num = {f: number(f"vary.{k}.{f}", p[f]) for f in ("low", "high", "mean", "sd") if f in p}
    if dist in ("uniform", "loguniform"):
        for f in ("low", "high"):
            if f not in num:
                raise SpecError(f"vary.{k}: a {dist} distribution needs {f}")
    else:
        for f in ("mean", "sd"):
            if f not in num:
                raise SpecError(f"vary.{k}: a normal distribution needs {f}")
        if num["sd"] <= 0:
            raise SpecError(f"vary.{k}.sd must be positive, got {num['sd']!r}")
    if "low" in num and "high" in num and num["low"] > num["high"]:
        raise SpecError(f"vary.{k}: low = {num['low']:g} > high = {num['high']:g}")
    if dist == "normal" and "low" in num and "high" in num and num["low"] == num["high"]:
        raise SpecError(
            f"vary.{k}: a truncated normal needs low < high, got {num['low']:g} = "
            f"{num['high']:g}")
    if dist == "loguniform" and num["low"] <= 0:
        raise SpecError(
            f"vary.{k}: a loguniform distribution needs low > 0, got {num['low']:g}")
    return Varied(k, dist, num.get("low"), num.get("high"), num.get("mean"), num.get("sd"))


def _toml(text: str, where: str) -> dict:
    try:
        import tomllib
    except ImportError:  # Python 3.10
        import tomli as tomllib
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{where} is not valid TOML: {exc}") from None


def overrides_of_row(spec: SweepSpec, row: dict) -> dict:
    """simulate's overrides for one row: the fixed ones, the row's values (a number fills a vector
    gain), the patient's plant and the run's seeded sensor noise (``overrides_of_rows``)."""
    return overrides_of_rows(spec, [row])[0]


def overrides_of_rows(spec: SweepSpec, rows: list[dict]) -> list[dict]:
    """``overrides_of_row`` of each row, what the rows share (the arm, the scenario) made once."""
    from hic_sym.control.gains import filled
    from hic_sym.sim.scenarios import scenario as named

    P = spec.ctrl
    sc = None
    out = []
    for row in rows:
        ovr = {} if spec.arm is None else {"ctrl": P}
        ovr.update(filled({k: v for k, v in {**spec.fixed, **row}.items() if k != "run"
                           and k not in STUDY_INPUTS},
                          P.n))
        values = {**spec.fixed, **row}
        if "mass_scale" in values:
            m = float(values["mass_scale"])
            ovr["plant"] = dataclasses.replace(P, masses=tuple(v * m for v in P.masses),
                                               inertias=tuple(v * m for v in P.inertias))
        if "noise_sigma" in values:
            if sc is None:
                sc = spec.run_scenario if spec.scenario_file else named(spec.scenario, spec.jla)
            N = int(round(float(values.get("T", sc.T)) / float(values.get("h", sc.h))))
            rng = np.random.default_rng([spec.seed, 1, int(row["run"])])
            # normal(0, 1)'s draws
            ovr["F_noise"] = float(values["noise_sigma"]) * rng.standard_normal((N, 2))
        out.append(ovr)
    return out


def dry_check(spec: SweepSpec) -> None:
    """Prepare (do not run) the first run and the extremes of every input: a value simulate refuses
    is a SpecError before any run starts."""
    from hic_sym.sim.metrics import T_SETTLE, settle_time
    from hic_sym.sim.runs import prepare

    probes = [{"run": 0}]
    ends = {k: (min(vals), max(vals)) for k, vals in spec.grid.items()}
    for v in spec.vary:
        ends[v.name] = (v.low if v.low is not None else v.mean - 4 * v.sd,
                        v.high if v.high is not None else v.mean + 4 * v.sd)
    for k, (lo, hi) in ends.items():
        probes += [{"run": 0, k: lo}, {"run": 0, k: hi}]
    # and every input at its low end, then at its high end: the checks that join two inputs (the
    # device tick's f_c below 1 / (2 h), say) see the combinations a grid crosses or a draw may give
    probes += [{"run": 0, **{k: e[i] for k, e in ends.items()}}
               for i in (0, 1)] if len(ends) > 1 else []
    for row in probes:
        try:
            if row.get("mass_scale", 1.0) <= 0:
                raise ValueError(f"mass_scale must be positive, got {row['mass_scale']!r}")
            if row.get("noise_sigma", 0.0) < 0:
                raise ValueError(f"noise_sigma must be >= 0, got {row['noise_sigma']!r}")
            run = prepare(spec.run_scenario, spec.jla, overrides_of_row(spec, row),
                          spec.uncertain_plant)
            T = run.N * float(np.ravel(run.args["h"])[0])
            # a sweep's runs return their metrics, from the default t_settle (a spec cannot set it)
            try:
                settle_time(None, T, metrics=True)
            except ValueError:
                raise ValueError(
                    f"T must be more than the metrics' t_settle = {T_SETTLE:g} s (a sweep's "
                    f"metrics average from it to T), got T = {T:g} s") from None
        except ValueError as exc:
            raise SpecError(f"the spec's runs would be refused: {exc}") from None
