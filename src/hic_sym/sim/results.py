"""A run's results and its divergence: ``SimResult`` (the time series of a closed-loop run, its
CSV), ``SimulationError`` and the divergence checks every run passes (``check_divergence``)."""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hic_sym.arm.params import ArmParams
from hic_sym.sim.closed_loop import LOG_NAMES
from hic_sym.sim.environment import WallParams
from hic_sym.sim.scenarios import Scenario

__all__ = ["SimulationError", "SimResult", "check_divergence", "divergence_message", "column"]


class SimulationError(RuntimeError):
    """The simulation diverged; the message names the step and the time."""


@dataclass(frozen=True)
class SimResult:
    """Time series of a closed-loop run; column k of each array is at t[k] (k = 0..N).

    Attributes
    ----------
    t
        the times (s), (N+1,).
    q
        the joint angles (rad), (N+1, n).
    dq
        the joint rates (rad/s), (N+1, n).
    x
        the hand (m), (N+1, 2).
    x_d
        the desired hand (m), (N+1, 2).
    F_e
        the force the hand exerts on the wall (N), (N+1, 2).
    F_d
        the desired force (N), (N+1, 2).
    tau
        the joint torques (N m), (N+1, n).
    Phi
        the JLA cost (dimensionless), (N+1,).
    z
        the additional task's value: one column for n = 3, n - 2 for n >= 4, none (N+1, 0) for
        n = 2.
    fault
        the controller's fault bits a step (``control.faults.FAULT_BITS``), (N+1,) integers.
    E
        the plant's energy T + V (J), (N+1,).
    scenario
        the ``Scenario`` that was run, its overrides applied.
    backend
        which code ran it ("compiled" or "interpreted").
    params
        the controller's arm (``ArmParams``).
    diverged
        why the run diverged, for a batch run kept with on_divergence="keep" (else None).
    logs
        the logs this run computed (``simulate(..., logs=...)``): a log not among them is None.
    tank
        the energy tank's state (N+1, 3): E_t, the energy delivered through the governed actions
        W_out and the energy refilled W_in (J; ``control.tank``); the tank off: (E_t0, 0, 0);
        ``sampling="tick"``: W_out and W_in NaN (the tick integrates E_t alone); None where not run.
    """

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    x: np.ndarray | None
    x_d: np.ndarray | None
    F_e: np.ndarray | None
    F_d: np.ndarray | None
    tau: np.ndarray | None
    Phi: np.ndarray | None
    z: np.ndarray | None
    fault: np.ndarray | None
    E: np.ndarray | None
    scenario: Scenario
    backend: str
    params: ArmParams
    diverged: str | None = None
    logs: tuple[str, ...] = LOG_NAMES
    tank: np.ndarray | None = None

    def need(self, *names: str) -> None:
        """ValueError naming the logs among ``names`` this run did not compute (``logs``)."""
        missing = [k for k in names if k not in self.logs]
        if missing:
            raise ValueError(f"this run did not compute {', '.join(missing)} (logs = {self.logs}); "
                             f"run it with logs including {missing}")

    @property
    def columns(self) -> list[str]:
        n = self.q.shape[1]
        return (["t"] + [f"q{i + 1}" for i in range(n)] + [f"dq{i + 1}" for i in range(n)]
                + ["x", "y", "xd", "yd", "Fx", "Fy", "Fdx", "Fdy"]
                + [f"tau{i + 1}" for i in range(n)])

    def table(self, tank: bool = False) -> np.ndarray:
        """The CSV's columns (``columns``), and with ``tank`` the tank's E_t, W_out, W_in last."""
        self.need("x", "x_d", "F_e", "F_d", "tau")
        cols = [self.t, self.q, self.dq, self.x, self.x_d, self.F_e, self.F_d, self.tau]
        return np.column_stack(cols + ([self.tank] if tank and self.tank is not None else []))

    def to_csv(self, path, tank: bool = False) -> None:
        """Write the run to the CSV file ``path``: a header of ``columns`` and a row a step (10
        significant digits); with ``tank`` the tank's E_t, W_out and W_in (J) as the last
        columns."""
        path = Path(path)
        with path.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(self.columns + (["E_t", "W_out", "W_in"] if tank and self.tank is not None
                                       else []))
            for row in self.table(tank):
                w.writerow([f"{v + 0.0:.10g}" for v in row])  # + 0.0: no "-0" in the file

    def tracking_error(self) -> np.ndarray:
        """x - x_d (m), (N+1, 2)."""
        self.need("x", "x_d")
        return self.x - self.x_d


def check_divergence(t, s, logs, wall: WallParams, E_max: float | None,
                     p_max: float | None) -> None:
    """Raise SimulationError at the first step where the state is non-finite, the plant's energy has
    grown by more than E_max, or the hand is deeper than p_max in the wall before it gives way at
    t_loss (a bound of None: not checked)."""
    E = None if E_max is None else logs["E"].ravel()
    # (no wall after a loss)
    y = None if p_max is None or wall.K_e <= 0.0 else logs["x"][t < wall.t_loss, 1]
    # the common case first, with whole-array reductions (a NaN or an infinity makes the sum
    # non-finite); the per-step masks below only when a check trips
    if (math.isfinite(s.sum()) and (E is None or not E.max() - E[0] > E_max)
            and (y is None or y.size == 0 or not wall.y_wall - y.min() > p_max)):
        return
    checks = [(~np.all(np.isfinite(s), axis=1), "nonfinite")]
    if E is not None:
        checks.append((E - E[0] > E_max, "energy"))
    if y is not None:
        deep = np.pad(wall.y_wall - y > p_max, (0, len(t) - len(y)))  # (False from t_loss on)
        checks.append((deep, "depth"))
    first = None
    for mask, check in checks:
        if mask.any():
            k = int(np.argmax(mask))
            if first is None or k < first[0]:
                first = (k, check)
    if first is not None:
        k, check = first
        raise SimulationError(divergence_message(check, k, t[k], E_max, p_max))


def divergence_message(check: str, k: int, t: float, E_max: float | None,
                       p_max: float | None) -> str:
    """What a diverged run says: which check tripped ("nonfinite", "energy" or "depth", in the order
    they win a tie), at step k, time t (s)."""
    why = {"nonfinite": "the state became non-finite",
           "energy": f"the energy grew by more than E_max = {E_max:g} J" if E_max is not None
           else "",
           "depth": f"the hand went deeper than p_max = {p_max:g} m into the wall"
           if p_max is not None else ""}[check]
    return f"simulation diverged: {why} at step {k} (t = {t:.6g} s)"


def column(v):
    """A log or state as a 2-D (N+1, dim) array."""
    return None if v is None else v.ravel()
