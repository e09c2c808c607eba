"""Identify the arm's base parameters and friction from a log of q and tau (Gautier and Khalil).

A log is ``t, q1..qn, tau1..taun`` sampled at a fixed rate, and where recorded the hand's force F_e
(``studies.logs``: ``Log``, read from CSV or a ROS 2 bag by ``read_log``). The torques the arm's
dynamics see are tau - J(q)^T F_e (``net_torques``: the hand pushing on a wall, J the hand's
Jacobian). The estimator (``identify``):

1. dq and ddq from q by zero-phase filtering: a 4th-order Butterworth low-pass run forwards and
   backwards (``scipy.signal.filtfilt``, no delay), then centred differences of the filtered q. The
   torques go through the same filter, so both sides of tau = Y beta see the same band ("parallel
   filtering"). Why not the trajectory's Fourier basis: it needs the period and the harmonics of the
   trajectory the device played, and a log that is one exactly, while a filter takes any log (a
   Fourier-basis fit would be the better choice for a periodic log with a known period: no edge
   samples lost, the noise averaged over periods). The filter's edge transients are dropped (two
   cutoff periods at each end), and the rows are decimated to about 5 samples per cutoff period,
   where the filtered residuals are close to uncorrelated, so the standard deviations mean what
   they say.
2. Ordinary least squares on the base parameters, then each joint's residual variance sigma_j^2,
   then weighted least squares with rows divided by sigma_j; the standard deviations are the
   square roots of diag(sigma^2 (W^T W)^-1) of the weighted problem.
3. ``Identification.validate(log)``: the torque prediction error on another log, RMS per joint.

The exciting trajectory's form and the simulated logs for tests and notebooks are in
``studies.fourier``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.signal

from hic_sym.arm.model import arm_model
from hic_sym.arm.params import FRICTION_EPS, ArmParams, finite_number
from hic_sym.arm.regressor import BaseParameters, base_parameters, regressor, stacked
from hic_sym.layout import Layout
from hic_sym.studies.logs import Log

__all__ = ["net_torques", "filtered", "lowpass", "Identification", "identify", "consistent",
           "report", "RCOND"]

RCOND = 1e-6  # a base parameter the data leave below this fraction of the best-excited one is lost


def lowpass(x: np.ndarray, fs: float, cutoff: float) -> np.ndarray:
    """x (rows in time) through the zero-phase 4th-order Butterworth low-pass at ``cutoff`` Hz."""
    b, a = scipy.signal.butter(4, cutoff / (0.5 * fs))
    return scipy.signal.filtfilt(b, a, x, axis=0)


def filtered(log: Log, cutoff: float, tau=None):
    """(q, dq, ddq, tau, rows) of a log at its full rate: q and tau (the log's, or the ``tau``
    given: K x n) zero-phase low-passed at ``cutoff`` Hz, dq and ddq centred differences of the
    filtered q (module docstring); ``rows`` is the slice of rows to use: the edges dropped,
    decimated."""
    cutoff = finite_number("cutoff", cutoff)
    fs = 1.0 / log.dt
    if not 0.0 < cutoff < 0.5 * fs:
        raise ValueError(
            f"cutoff must be in (0, {0.5 * fs:g}) Hz (half the log's rate), got {cutoff!r}")
    edge = int(np.ceil(2 * fs / cutoff))
    if log.t.size <= 2 * edge + 10:
        raise ValueError(f"log: {log.t.size} samples is too short for a {cutoff:g} Hz filter "
                         f"(it drops {edge} at each end)")
    qf = lowpass(log.q, fs, cutoff)
    dq = np.gradient(qf, log.dt, axis=0)
    ddq = np.gradient(dq, log.dt, axis=0)
    tau = lowpass(log.tau if tau is None else tau, fs, cutoff)
    return qf, dq, ddq, tau, slice(edge, log.t.size - edge, max(1, int(fs / (2 * cutoff))))


@dataclass(frozen=True)
class Identification:
    """What ``identify`` found.

    Attributes
    ----------
    params
        the arm whose kinematics were used (its inertials are not).
    base
        the base parameters' definition (names, beta = E pi, in words).
    beta
        the identified base parameters, base.count floats.
    std
        their standard deviations.
    sigma
        each joint's residual standard deviation of the filtered torques (N m).
    fit_rms
        each joint's RMS torque error on the identification log itself (N m, raw torques).
    cutoff
        the filter's cutoff (Hz).
    friction, eps
        the friction model used.
    """

    params: ArmParams
    base: BaseParameters
    beta: np.ndarray
    std: np.ndarray
    sigma: np.ndarray
    fit_rms: np.ndarray
    cutoff: float
    friction: bool
    eps: float

    def predict(self, q, dq, ddq) -> np.ndarray:
        """The torques (K x n) the identified model gives along (q, dq, ddq) (K x n each)."""
        W = stacked(regressor(self.params, self.friction, self.eps), q, dq, ddq)[:,
                list(self.base.independent)]
        return (W @ self.beta).reshape(-1, self.params.n)

    def validate(self, log: Log) -> np.ndarray:
        """The RMS error per joint (N m) of the predicted against the logged torques, over every row
        of the log but the filter's edges (the logged torques as they are, unfiltered)."""
        return rms_error(self, log)

    def poorly_determined(self) -> list[str]:
        """The base parameters whose 3-sigma interval is wider than their own size (for one near
        zero, a centre of mass on a link's axis, than a tenth of the largest's): the log hardly
        excites them, whatever the rank says."""
        scale = np.maximum(np.abs(self.beta), 0.1 * np.abs(self.beta).max())
        return [w for w, s, m in zip(self.base.words, self.std, scale) if 3 * s > m]

    def table(self) -> str:
        """The base parameters as a markdown table: definition, estimate, standard deviation,
        3-sigma %."""
        rows = ["| base parameter | definition | estimate | std | 3 std, % of estimate |",
                "| --- | --- | --- | --- | --- |"]
        for i, (w, v, s) in enumerate(zip(self.base.words, self.beta, self.std)):
            rel = f"{300 * s / abs(v):.2g}" if v else "-"
            rows.append(f"| beta{i + 1} | {w} | {v:.6g} | {s:.2g} | {rel} |")
        return "\n".join(rows)


def net_torques(p: ArmParams, log: Log) -> np.ndarray:
    """The torques (K x n, N m) the arm's rigid-body dynamics and friction see: the log's tau less
    J(q)^T F_e, the torques of the force the hand exerts (M ddq + h = tau - J^T F_e); tau itself for
    a log without F_e."""
    if log.F_e is None:
        return log.tau
    K, n = log.t.size, p.n
    J = np.asarray(arm_model(p).J.map(K)(log.q.T)).reshape(2, K, n).transpose(1, 0, 2)  # K x 2 x n
    return log.tau - np.einsum("kij,ki->kj", J, log.F_e)


def rms_error(ident: Identification, log: Log) -> np.ndarray:
    """``Identification.validate``: the filtered q gives dq and ddq, the raw net torques
    (``net_torques``) are compared."""
    if log.n != ident.params.n:
        raise ValueError(f"log: {log.n} joints, the identified arm has {ident.params.n}")
    q, dq, ddq, _, keep = filtered(log, ident.cutoff)
    keep = slice(keep.start, keep.stop)  # every row between the edges: the RMS of many samples
    tau = net_torques(ident.params, log)
    return np.sqrt(np.mean((ident.predict(q[keep], dq[keep], ddq[keep]) - tau[keep]) ** 2, axis=0))


def _check_excitation(Wb: np.ndarray, base: BaseParameters) -> None:
    """``ValueError`` naming the base parameters the data cannot separate: those whose columns are
    below RCOND of the largest (a joint that never moves leaves its friction's at rounding), then,
    by a pivoted QR of the others normalised, one of each set that acts only together (its last in
    the pivoting order), below RCOND."""
    norms = np.linalg.norm(Wb, axis=0)
    still = norms <= RCOND * norms.max()
    lost = [base.words[i] for i in np.flatnonzero(still)]
    live = np.flatnonzero(~still)
    R, piv = scipy.linalg.qr(Wb[:, live] / norms[live], mode="r", pivoting=True)
    d = np.abs(np.diag(R))
    lost += [base.words[live[piv[k]]] for k in np.flatnonzero(d < RCOND * d[0])]
    if lost:
        raise ValueError("log: not exciting enough: these parameters cannot be identified: "
                         + "; ".join(lost))


def identify(p: ArmParams, log: Log, cutoff: float = 10.0, friction: bool = True,
             eps: float = FRICTION_EPS) -> Identification:
    """The base parameters (and friction) of arm ``p``'s kinematics from ``log`` (its net torques,
    ``net_torques``) by weighted least squares (module docstring); ``ValueError`` if the log does
    not fit the arm or does not excite every base parameter."""
    if not isinstance(p, ArmParams):
        raise ValueError(f"p must be an ArmParams, got {type(p).__name__}")
    if not isinstance(log, Log):
        raise ValueError(f"log must be a Log, got {type(log).__name__}")
    if log.n != p.n:
        raise ValueError(f"log: {log.n} joints, the arm has {p.n}")
    if all(np.ptp(log.q[:, i]) < 1e-6 for i in range(p.n)):  # rad: below an encoder's step
        # (one still joint is the QR's to judge: its torque still measures the links it carries)
        raise ValueError(
            "log: not exciting enough: no joint moves (each range below 1e-6 rad): no dynamic "
            "parameter can be identified")
    base = base_parameters(p, friction)
    q, dq, ddq, tau, keep = filtered(log, cutoff, net_torques(p, log))
    # the regressor through the torques' filter too (parallel filtering): the Coulomb term's steps
    # at the velocity's zero crossings are smoothed on both sides alike
    K, n, r = q.shape[0], p.n, base.count
    W = stacked(regressor(p, friction, eps), q, dq, ddq)[:, list(base.independent)]
    W = lowpass(W.reshape(K, n * r), 1.0 / log.dt, cutoff).reshape(K, n, r)[keep].reshape(-1, r)
    y = tau[keep].reshape(-1)
    _check_excitation(W, base)
    beta = np.linalg.lstsq(W, y, rcond=None)[0]
    res = (y - W @ beta).reshape(-1, n)
    sigma = np.sqrt((res**2).sum(axis=0) * n / (y.size - r))
    # a noise-free joint keeps a finite weight
    sigma = np.maximum(sigma, 1e-12 * max(sigma.max(), 1e-300))
    w = np.tile(1.0 / sigma, y.size // n)
    Ww, yw = W * w[:, None], y * w
    beta, _, _, _ = np.linalg.lstsq(Ww, yw, rcond=None)
    s2 = float(np.sum((yw - Ww @ beta) ** 2) / (y.size - r))
    cov = s2 * np.linalg.inv(Ww.T @ Ww)
    ident = Identification(p, base, beta, np.sqrt(np.diag(cov)), sigma, np.zeros(n), float(cutoff),
                           friction, eps)
    return Identification(**{**ident.__dict__, "fit_rms": rms_error(ident, log)})


def consistent(ident: Identification, prior: ArmParams | None = None) -> ArmParams:
    """The arm with its full parameters, physically consistent, and its friction (>= 0), nearest
    ``prior``'s inertials (the CAD's; default the identification's arm) among those whose base
    parameters fit ``ident.beta``: IPOPT on (m, c_x, c_y, I) per link with m > 0 and I >= 0 (so the
    inertia about the centre of mass stays non-negative), minimising sum((E pi - beta) / std)^2 plus
    the squared relative distance from the prior (the torques do not see the combinations the base
    parameters leave out; the prior picks them)."""
    import casadi as ca

    prior = ident.params if prior is None else prior
    p, n = ident.params, ident.params.n
    # the arm's model evaluates its friction with FRICTION_EPS
    if ident.friction and ident.eps != FRICTION_EPS:
        raise ValueError(
            f"consistent: the friction was identified with eps = {ident.eps:g} rad/s, but an arm's "
            f"friction acts with FRICTION_EPS = {FRICTION_EPS:g} rad/s: identify with that eps")
    if prior.n != n:
        raise ValueError(f"prior: {prior.n} links, the identified arm has {n}")
    x = ca.SX.sym("x", 4 * n)  # per link m, cx, cy, I (about the centre of mass)
    pi = []
    for k in range(n):
        m, cx, cy, inertia = (x[4 * k + j] for j in range(4))
        pi += [m, m * cx, m * cy, inertia + m * (cx * cx + cy * cy)]
    f = ca.SX.sym("f", 2 * n if ident.friction else 0)
    E = ca.DM(ident.base.E[:, : x.numel() + f.numel()])  # the links' and the friction's columns
    resid = (ca.mtimes(E, ca.vertcat(*pi, f)) - ident.beta) / ident.std
    x0 = np.ravel([[m, cx, cy, inertia] for m, cx, cy, inertia in
                   zip(prior.masses, prior.com, prior.com_y, prior.inertias)])
    scale = np.ravel([[m, l, l, m * l * l] for m, l in zip(prior.masses, prior.lengths)])
    objective = ca.sumsqr(resid) + ca.sumsqr((x - x0) / scale)
    solver = ca.nlpsol("consistent", "ipopt", {"x": ca.vertcat(x, f), "f": objective},
                       {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False,
                        "ipopt.tol": 1e-10})
    lbx = np.concatenate([np.ravel([[1e-6 * m, -np.inf, -np.inf, 0.0] for m in prior.masses]),
                          np.zeros(f.numel())])
    f0 = np.maximum(ident.beta[-f.numel():], 0.0) if f.numel() else np.zeros(0)
    sol = np.asarray(solver(x0=np.concatenate([x0, f0]), lbx=lbx)["x"]).ravel()
    if not solver.stats()["success"]:
        raise ValueError(
            f"consistent: IPOPT found no physically consistent arm "
            f"({solver.stats()['return_status']}); "
            "the identified base parameters may be far from any arm of this kinematics")
    unknowns = Layout.of(links=4 * n, viscous=n if ident.friction else 0,
                         coulomb=n if ident.friction else 0).split(sol)
    links = unknowns["links"].reshape(n, 4)
    kinematics = {k: getattr(p, k) for k in ("lengths", "q_offset", "axis_sign", "base", "gravity")}
    arm = ArmParams(**{**prior.as_dict(), "viscous_friction": None, "coulomb_friction": None,
                       **kinematics,
                       "masses": links[:, 0], "com": links[:, 1], "com_y": links[:, 2],
                       "inertias": np.maximum(links[:, 3], 0.0)})
    if ident.friction:
        arm = ArmParams(**{**arm.as_dict(), "viscous_friction": np.maximum(unknowns["viscous"],
                0.0),
                           "coulomb_friction": np.maximum(unknowns["coulomb"], 0.0)})
    return arm


def report(ident: Identification, arm: ArmParams, log_name: str, validation: dict | None = None,
           figure: str | None = None, caption: str = "") -> str:
    """``report.md``: the base parameters (definition, estimate, 3-sigma interval), the fit and
    validation RMS per joint, the consistent parameters written to the URDF, the arm reader's notes,
    the figure with its ``caption`` (what it shows: which log, which window)."""
    n, names = ident.params.n, ident.params.names()
    lines = [f"# Identified arm, from {log_name}", "",
             f"{ident.base.count} base parameters (of {len(ident.base.names)}), "
             f"weighted least squares on "
             f"torques and q low-passed at {ident.cutoff:g} Hz (zero-phase "
             f"Butterworth, 4th order); "
             f"Coulomb friction as fc tanh(dq / {ident.eps:g} rad/s)." if ident.friction else
             f"{ident.base.count} base parameters, no friction, filter {ident.cutoff:g} Hz.", "",
             "## Base parameters (estimate +- 3 std)", "", ident.table(), ""]
    if ident.base.unused:
        lines += [
            f"Never acting on the torques (kept from the URDF): {', '.join(ident.base.unused)}.",
            ""]
    lines += ["## Torque errors, RMS per joint (N m)", "", "| log | " + " | ".join(names) + " |",
              "| --- |" + " --- |" * n,
              f"| {log_name} (fit) | " + " | ".join(f"{v:.4g}" for v in ident.fit_rms) + " |"]
    for name, rms in (validation or {}).items():
        lines.append(f"| {name} (validation) | " + " | ".join(f"{v:.4g}" for v in rms) + " |")
    lines += ["",
              f"Residual standard deviation of the filtered torques: "
              f"{', '.join(f'{v:.3g}' for v in ident.sigma)} N m.",
              "", "## Physically consistent parameters (identified.urdf)", "",
              "| link | mass (kg) | com (m) | com_y (m) | inertia about the com (kg m^2) | fv (N m "
              "s/rad) | fc (N m) |",
              "| --- | --- | --- | --- | --- | --- | --- |"]
    fv, fc = (v or (0.0,) * n for v in (arm.viscous_friction, arm.coulomb_friction))
    for k in range(n):
        lines.append(
            f"| {k + 1} | {arm.masses[k]:.5g} | {arm.com[k]:.5g} | {arm.com_y[k]:.3g} | "
            f"{arm.inertias[k]:.5g} | {fv[k]:.4g} | {fc[k]:.4g} |")
    lines += ["",
              "The combinations the base parameters leave out (e.g. the last "
              "links' masses apart from "
              "their first moments) are the URDF's values, moved as little as the fit allows.", ""]
    if ident.params.notes:
        lines += ["The arm's reader noted: " + "; ".join(ident.params.notes) + ".", ""]
    if figure:
        lines += [f"![measured and predicted torques]({figure})",
                  ""] + ([caption, ""] if caption else [])
    return "\n".join(lines)
