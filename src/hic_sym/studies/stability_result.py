"""The stability map's record (``studies.stability.stability_map``): each grid point's prediction
(rho, the margin 1 - rho, the mode) beside its device simulation's outcome, and the map's verdict,
agreement count, CSV rows and the words that say where and why it fails.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hic_sym.sim.env_range import EnvironmentRange

__all__ = ["PointResult", "StabilityMap", "mode_words", "EXCLUDE_BAND"]

EXCLUDE_BAND = 0.02
"""Points whose rho over the ticks the simulation compares (``PointResult.span_ticks``, half the
run) is within 0.02 of 1 are not counted in the prediction's agreement with simulation: there the
decay or growth over the simulated seconds (2 % or less) is too slow, or too nonlinear, to decide
(nor are points whose top mode's period exceeds a compared quarter, ``PointResult.agrees``).
The band is taken over the compared span, not over one tick: at 1 kHz a 2 % change a tick is a
decay rate of 20/s, faster than the slowest mode of every stable point of a compliant loop (rho a
tick ~0.999), so a band of 0.02 a tick would exclude every stable point and check nothing."""


@dataclass(frozen=True)
class PointResult:
    """One point of the map: the environment (``GridPoint``'s fields), rho (the worst over the
    path's operating points), its margin 1 - rho, the path time t_worst (s) where rho is worst and
    that mode's frequency f_mode (Hz), and the device simulation's, run at the worst operating point
    whose rest pose is within the joint limits (t_simulated, its rho rho_simulated; a simulation
    cannot start outside them): settled (True: its deviation from the rest point decayed; False: it
    grew, held a limit cycle or diverged; None: not simulated), why (a few words), the deviation
    (rad) over the second and the last quarter of the run, the ticks between those quarters'
    starts (span_ticks, over which rho_simulated ** span_ticks is the predicted change) and how many
    periods of the simulated point's top mode one such quarter holds (window_periods; inf for a
    real mode, which has no phase)."""

    K_e: float
    B_e: float
    delay_ms: float
    mass_scale: float
    rho: float  # inf where the loop has no rest point on the wall there (``why`` says why)
    t_worst: float
    f_mode: float = math.nan
    rho_simulated: float = math.nan
    t_simulated: float = math.nan
    settled: bool | None = None
    why: str = ""
    deviation_early: float = math.nan
    deviation_late: float = math.nan
    span_ticks: float = math.nan
    window_periods: float = math.inf

    @property
    def margin(self) -> float:
        return 1.0 - self.rho

    @property
    def rho_over_span(self) -> float:
        """The predicted change of the simulated point's slowest mode over the compared span,
        rho_simulated ** span_ticks (NaN when not simulated)."""
        return self.rho_simulated ** self.span_ticks

    @property
    def agrees(self) -> bool | None:
        """Whether rho < 1 and the simulation agree; None when not simulated, when the predicted
        change over the compared span is within ``EXCLUDE_BAND`` of 1, or when the top mode's
        period is longer than a compared quarter (fewer than one period in it: the quarters'
        largest deviations then say where the oscillation's phase is, not its envelope)."""
        if (self.settled is None or not abs(self.rho_over_span - 1.0) > EXCLUDE_BAND
                or not self.window_periods >= 1.0):
            return None
        return (self.rho_simulated < 1.0) == self.settled


@dataclass(frozen=True)
class StabilityMap:
    """The certificate of a controller over an environment range: ``points`` (``PointResult``, one
    per grid point), the range, the scenario's label, the required margin (a point holds when its
    margin 1 - rho exceeds it), the seconds the map took, the step h (s) and notes (the step-size
    guard's words on the simulations' stiffest walls)."""

    points: tuple[PointResult, ...]
    env: EnvironmentRange
    label: str
    margin: float
    seconds: float
    h: float = 1e-3
    notes: tuple[str, ...] = ()

    @property
    def worst(self) -> PointResult:
        return max(self.points, key=lambda p: p.rho)

    @property
    def unstable(self) -> tuple[PointResult, ...]:
        """The points whose margin is not above the required one."""
        return tuple(p for p in self.points if not p.margin > self.margin)

    @property
    def unsettled(self) -> tuple[PointResult, ...]:
        return tuple(p for p in self.points if p.settled is False)

    @property
    def holds(self) -> bool:
        """Every point's margin above the required one and no simulated point unsettled."""
        return not self.unstable and not self.unsettled

    def agreement(self) -> dict:
        """The prediction against the simulations: compared, agreed, disagreed, excluded (within
        ``EXCLUDE_BAND`` of 1 over the compared span, or a mode slower than a compared quarter) and
        not simulated."""
        a = [p.agrees for p in self.points]
        return {"compared": sum(v is not None for v in a), "agreed": sum(v is True for v in a),
                "disagreed": sum(v is False for v in a),
                "excluded": sum(p.settled is not None and p.agrees is None for p in self.points),
                "not_simulated": sum(p.settled is None for p in self.points)}

    def verdict(self) -> str:
        """One line: whether the gains hold over the range, the worst point, the agreement."""
        w, ag = self.worst, self.agreement()
        where = (
            f"K_e {w.K_e:g} N/m, B_e {w.B_e:g} N s/m, delay {w.delay_ms:g} ms, masses "
            f"x{w.mass_scale:g}, path t = {w.t_worst:g} s")
        head = ("stable" if self.holds else "NOT stable") + f" over {self.env.describe()}"
        bad = (f"; {len(self.unstable)} of {len(self.points)} points with margin <= {self.margin:g}"
               if self.unstable else "")
        uns = f"; {len(self.unsettled)} simulated points did not settle" if self.unsettled else ""
        agree = (f"; prediction and simulation (each point's run from its worst rest pose within "
                 f"the joint limits) agree on {ag['agreed']} of {ag['compared']} points "
                 f"({ag['disagreed']} disagree; {ag['excluded']} not counted: within "
                 f"{EXCLUDE_BAND:g} of rho = 1 over the simulated span, or a mode slower than "
                 f"the run's quarter)"
                 if ag["compared"]
                 else f"; every simulated point within {EXCLUDE_BAND:g} of "
                      f"rho = 1 over the simulated span or with a mode slower than the run's "
                      "quarter: the simulations cannot decide there, so none "
                      "cross-checks the prediction"
                 if ag["excluded"] else "")
        return f"{head}: worst rho {w.rho:.5f} (margin {w.margin:.5f}) at {where}{bad}{uns}{agree}"

    def why(self) -> str:
        """Where and how the worst point fails, in words: its mode's frequency against the loop's
        rate and the sensor's delay."""
        w = self.worst
        if not math.isfinite(w.rho):
            return (f"at K_e {w.K_e:g} N/m, delay {w.delay_ms:g} ms, masses "
                    f"x{w.mass_scale:g}: {w.why}")
        return mode_words(w.K_e, w.delay_ms, w.mass_scale, w.f_mode, w.rho, self.h)

    def summary(self) -> dict:
        """The certificate as plain data (gains.json's ``certificate``)."""
        w = self.worst
        return {"holds": self.holds, "margin": self.margin, "points": len(self.points),
                "unstable": len(self.unstable), "unsettled": len(self.unsettled),
                "worst_rho": w.rho,
                "worst": {"K_e": w.K_e, "B_e": w.B_e, "delay_ms": w.delay_ms,
                          "mass_scale": w.mass_scale,
                          "t": w.t_worst, "f_mode_Hz": w.f_mode},
                "agreement": self.agreement(), "environment": self.env.as_dict(),
                "verdict": self.verdict()}

    def rows(self) -> list[dict]:
        """The CSV's rows: one per point."""
        return [{"K_e": p.K_e, "B_e": p.B_e, "delay_ms": p.delay_ms, "mass_scale": p.mass_scale,
                 "rho": p.rho,
                 "margin": p.margin, "t_worst": p.t_worst, "f_mode_Hz": p.f_mode,
                 "rho_simulated": p.rho_simulated, "t_simulated": p.t_simulated,
                 "settled": "" if p.settled is None else int(p.settled), "why": p.why,
                 "deviation_early": p.deviation_early, "deviation_late": p.deviation_late,
                 "span_ticks": p.span_ticks, "rho_over_span": p.rho_over_span,
                 "window_periods": p.window_periods,
                 "agrees": "" if p.agrees is None else int(p.agrees)} for p in self.points]


def mode_words(K_e: float, delay_ms: float, mass_scale: float, f: float, rho: float,
               h: float) -> str:
    """A point's worst mode in words: where (the wall, N/m; the delay, ms; the mass scale), what
    (its frequency f, Hz, against the loop's rate 1/h and, with a delay, the delay as a phase of its
    period) and its rho."""
    rate = 1.0 / h
    where = f"at K_e {K_e:g} N/m, delay {delay_ms:g} ms, masses x{mass_scale:g}"
    if not f > 0:  # a real eigenvalue: no period
        return (f"{where}, a real mode (a drift, no oscillation; the loop at "
                f"{rate:g} Hz) has rho {rho:.5f}")
    frac = (f"; the {delay_ms:g} ms delay is {delay_ms * 1e-3 * f * 360:.0f} deg of its period"
            if delay_ms else "")
    kind = "a slow mode" if f < 2 else "the contact mode" if f > 20 else "a mode"
    return (
        f"{where}, {kind} at {f:.3g} Hz (the loop at {rate:g} Hz, {rate / f:.3g} ticks a "
        f"period{frac}) has rho {rho:.5f}")
