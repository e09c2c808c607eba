"""What a tuning run hands over: ``TuneResult`` (the tuned gains, the cost and metrics before and
after, IPOPT's status, the warnings) and its ``gains.json``, ``TuneError`` (a run that hands over no
gains, with its best point) and ``load_overrides`` (a ``gains.json`` read back as ``simulate``
overrides)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from hic_sym.control.gains import ControllerGains
from hic_sym.sim.runs import SimulationError

__all__ = ["RANGE_FAILURES", "TuneError", "TuneResult", "load_overrides", "search_advice",
           "search_failure"]

RANGE_FAILURES = ("Infeasible_Range", "Unstable_Over_Range")
"""The statuses of a range tuning whose gains do not hold the range: no gains are handed over."""


class TuneError(RuntimeError):
    """IPOPT did not converge (``message``: the one line that says so). ``status`` is its return
    status; ``best`` the best iterate's overrides (the lowest finite cost seen), ``best_cost`` its
    cost; ``metrics`` the best iterate's ``run_metrics`` (its nominal run re-simulated; {} if that
    run fails); ``advice`` what to try, in plain words (also in the one-line message);
    ``iterations`` IPOPT's count."""

    def __init__(self, message: str, status: str, best: dict, best_cost: float,
                 metrics: dict | None = None,
                 advice: tuple[str, ...] = (), iterations: int = 0):
        super().__init__(message)
        self.status, self.best, self.best_cost = status, best, best_cost
        self.metrics, self.advice, self.iterations = dict(metrics or {}), tuple(advice), iterations

    def to_json(self, path) -> None:
        """Write the best iterate (overrides, cost, metrics, status, advice) as JSON at ``path``;
        ``load_overrides`` reads its overrides."""
        data = {"overrides": {k: list(v) if isinstance(v, tuple) else v for k,
                              v in self.best.items()},
                "cost": self.best_cost, "metrics": self.metrics, "status": self.status,
                "iterations": self.iterations, "advice": list(self.advice)}
        Path(path).write_text(json.dumps(data, indent=2, default=float) + "\n")


@dataclass(frozen=True)
class TuneResult:
    """The outcome of ``tune``.

    Attributes
    ----------
    gains
        the tuned gains (``ControllerGains``).
    overrides
        the tuned free gains as ``simulate`` overrides (``simulate(scenario, jla, **overrides)``
        reruns the tuned run, with the other overrides given to ``tune``).
    free, x_names
        the free gains, and one name per free entry.
    cost_before, cost_after
        J at the start and at the result.
    terms_before, terms_after
        each term (units in ``TERM_UNITS``), weighted by nothing.
    weights, t_settle
        the cost's weights and where its windowed means start (s).
    metrics_before, metrics_after
        ``run_metrics`` of the nominal run: the package's tracking and force metrics (mm, N), the
        worst excursion (deg), the peak torque (N m).
    status, success
        IPOPT's return status, and whether it converged.
    iterations
        IPOPT's count of iterations (the number ``max_iter`` bounds, and gains.json's
        ``iterations``).
    iteration_history
        IPOPT's history, one entry per iteration from the start (iteration 0): obj, inf_pr, inf_du
        and alpha_pr.
    evaluations, rejected
        cost and gradient calls, and the trial points costed +inf among them (diverged, or a
        non-finite gradient).
    seconds, build_seconds
        wall time of the search, and of building its code before it (s).
    robust
        for robust mode, the plants' count, the worst sample's cost and index, and the held-out
        check's metrics (None otherwise).
    environment, margin, certificate
        for a range tuning (``env``), the range (``EnvironmentRange.as_dict``), the margin the gains
        hold over it, and the certificate's summary (``StabilityMap.summary``); None otherwise.
    warnings
        what the tuned run hides, one dict each with its ``kind`` ("bound", "saturation",
        "excursion", "regime", "wall"), a one-line ``message`` and its numbers
        (``tune_warnings.tuned_run_warnings``; the CLI prints them on stderr). Not Python warnings:
        a tuned result with warnings is still a result.
    """

    gains: ControllerGains
    overrides: dict
    free: tuple[str, ...]
    x_names: tuple[str, ...]
    cost_before: float
    cost_after: float
    terms_before: dict
    terms_after: dict
    weights: dict
    t_settle: float
    metrics_before: dict
    metrics_after: dict
    status: str
    success: bool
    iterations: int
    iteration_history: dict
    evaluations: int
    rejected: int
    seconds: float
    build_seconds: float
    robust: dict | None = None
    warnings: tuple = ()
    environment: dict | None = None
    margin: float | None = None
    certificate: dict | None = None

    def to_json(self, path, scenario: str, jla: bool, fixed: dict | None = None,
                scenario_file: str | None = None) -> None:
        """Write the tuned gains as JSON at ``path`` (its folder made if missing) with the run's
        ``scenario`` (its name) and ``jla``, loadable back with ``load_overrides``: ``fixed`` (the
        run's other gain overrides, held during the search) and the tuned ones over them, so that
        the file alone replays the tuned run; ``scenario_file``, the TOML the run came from
        (``hic-sym export`` checks the gains on it)."""
        gains = {**(fixed or {}), **self.overrides}
        data = {"scenario": scenario, "scenario_file": scenario_file, "jla": jla,
                "overrides": {k: list(v) if isinstance(v, tuple) else v
                                                                for k, v in gains.items()},
                "cost_before": self.cost_before, "cost_after": self.cost_after,
                "terms_before": self.terms_before, "terms_after": self.terms_after,
                "weights": self.weights,
                "t_settle": self.t_settle, "metrics_before": self.metrics_before,
                "metrics_after": self.metrics_after,
                "status": self.status, "iterations": self.iterations, "seconds": self.seconds,
                "robust": self.robust, "warnings": list(self.warnings),
                "environment": self.environment,
                "margin": self.margin, "certificate": self.certificate}
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(json.dumps(data, indent=2, default=float) + "\n")


def load_overrides(path) -> dict:
    """The ``simulate`` overrides saved at ``path`` by ``TuneResult.to_json`` (or ``hic-sym
    tune``)."""
    try:
        data = json.loads(Path(path).read_text())
    except OSError as exc:
        raise ValueError(f"cannot read the gains file {str(path)!r}: {exc.strerror}") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{str(path)!r} is not a tuned-gains file: not JSON "
                         f"({exc.msg}, line {exc.lineno})") from None
    ov = data.get("overrides") if isinstance(data, dict) else None
    if not isinstance(ov, dict):
        raise ValueError(
            f"{str(path)!r} is not a tuned-gains file: it has no \"overrides\" table of gains "
            "(what hic-sym tune writes)")
    return {k: tuple(v) if isinstance(v, list) else v for k, v in ov.items()}


def search_advice(status: str, iterations: int, max_iter: int, free, at_bound: list[dict],
            rejected: int) -> list[str]:
    """What to try after a failed search, in plain words: more iterations, a wider bound for a gain
    on its bound, fewer free gains, narrower bounds where trial points diverged."""
    out = []
    if status in ("Maximum_Iterations_Exceeded", "Maximum_CpuTime_Exceeded",
                  "Maximum_WallTime_Exceeded"):
        out.append(f"raise max_iter (--max-iter; it was {max_iter}; {iterations} iterations ran)")
    for gain in dict.fromkeys(d["gain"].split("[")[0] for d in at_bound):
        d = next(d for d in at_bound if d["gain"].startswith(gain + "[") or d["gain"] == gain)
        out.append(
            f"widen the bound on {gain} ({d['gain']} = {d['value']:.4g} is on its {d['side']} "
            f"bound {d['bound']:g})")
    if len(free) > 1:
        out.append(f"free fewer gains ({len(free)} free: {', '.join(free)})")
    if rejected:
        out.append(
            f"narrow the bounds or start from other gains ({rejected} trial points diverged)")
    return out


def search_failure(status, iterations, max_iter, tuner, free, at_bound, best, rerun) -> TuneError:
    """The TuneError of a failed search: the best iterate, its metrics (``rerun(best)``,
    re-simulated; {} if that run fails) and the advice, in a one-line message."""
    try:
        metrics = rerun(best) if best else {}
    except (SimulationError, ValueError):
        metrics = {}
    advice = search_advice(status, iterations, max_iter, free, at_bound, tuner.rejected)
    m = (f" (max tracking error {metrics['tracking_mm']:.4g} mm, RMS force error "
         f"{metrics['force_err_N']:.4g} N, worst excursion {metrics['excursion_deg']:.1f} deg, "
         f"peak torque {metrics['peak_torque_Nm']:.4g} N m)" if metrics else "")
    msg = (f"IPOPT stopped with status {status!r} after {iterations} iterations; the best iterate "
           f"has J = {tuner.best_J:.6g}{m} (kept: TuneError.best; the CLI writes it to "
           f"best_iterate.json). Try: {'; '.join(advice) or 'other starting gains'}")
    return TuneError(msg, status, best, tuner.best_J, metrics, tuple(advice), iterations)
