"""IPOPT's callbacks for the tuner (``studies.tuning``): the objective and its gradient from a
``cost.LogSpaceTuner``, and the iteration callback's progress lines."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from hic_sym.progress import note
from hic_sym.studies.cost import LogSpaceTuner

__all__ = ["Objective", "Jacobian", "Iterations", "Margins"]


class _OfFreeGains(ca.Callback):
    """A Callback of x, the log of the tuner's free gain entries, to ``rows`` values, with a
    Jacobian from ``gradient(x)`` (rows x n_free): what the objective and the constraints share."""

    def __init__(self, tuner: LogSpaceTuner, rows: int, name: str, gradient):
        ca.Callback.__init__(self)
        self.tuner, self.rows, self._gradient = tuner, rows, gradient
        self.construct(name, {"enable_fd": False})

    def get_n_in(self):
        return 1

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.tuner.n_free, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(self.rows, 1)

    def has_jacobian(self):
        return True

    def get_jacobian(self, name, inames, onames, opts):
        self._jac = Jacobian(name, self.tuner.n_free, self.rows, self._gradient, opts)
        return self._jac


class Objective(_OfFreeGains):
    """IPOPT's objective: x (log of the free gain entries) -> J, with its gradient from the
    compiled reverse sweep (the last gradient is reused when IPOPT asks for it at the point it
    just costed)."""

    def __init__(self, tuner: LogSpaceTuner):
        _OfFreeGains.__init__(self, tuner, 1, "hic_tune_objective", tuner.g)

    def eval(self, arg):
        return [self.tuner.f(np.asarray(arg[0]).ravel())]


class Iterations(ca.Callback):
    """IPOPT's iteration callback: one progress line per iteration (``progress.note``: off when
    quiet) with the iterate's cost and its two metrics, as the compiled cost computed them."""

    def __init__(self, tuner: LogSpaceTuner, force_axis: bool):
        ca.Callback.__init__(self)
        self.tuner, self.force_axis, self.count = tuner, force_axis, 0
        self.construct("hic_tune_iterations", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_sparsity_in(self, i):
        name = ca.nlpsol_out(i)
        if name == "f":
            return ca.Sparsity.dense(1, 1)
        if name in ("x", "lam_x"):
            return ca.Sparsity.dense(self.tuner.n_free, 1)
        return ca.Sparsity(0, 0)

    def eval(self, arg):
        x = np.asarray(arg[0]).ravel()
        m = self.tuner.metrics.get(x.tobytes(), {})
        force = (f"; RMS force error {m.get('force_err_N', math.nan):.4g} N" if self.force_axis
                 else "")
        rho = f"; worst rho {m['rho']:.5f}" if "rho" in m else ""
        note(f"tune: iteration {self.count:3d}  cost {float(arg[1]):.6g}; max tracking error "
             f"{m.get('tracking_mm', math.nan):.4g} mm{force}{rho}")
        self.count += 1
        return [0]


class Jacobian(ca.Callback):
    """The Jacobian IPOPT asks a callback for: (x, the callback's output) -> d output / dx, ``rows``
    x ``n_free``, from ``fn(x)`` (the objective's gradient row, the margins' sensitivities)."""

    def __init__(self, name, n_free: int, rows: int, fn, opts):
        ca.Callback.__init__(self)
        self.n_free, self.rows, self.fn = n_free, rows, fn
        self.construct(name, {**opts, "enable_fd": False})

    def get_n_in(self):
        return 2

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.n_free, 1) if i == 0 else ca.Sparsity.dense(self.rows, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(self.rows, self.n_free)

    def eval(self, arg):
        return [np.reshape(self.fn(np.asarray(arg[0]).ravel()), (self.rows, self.n_free))]


class Margins(_OfFreeGains):
    """IPOPT's constraints of a range tuning: x (log of the free entries) -> the top ``|lambda|`` at
    each of ``margins``' points (``margin.MarginConstraints``), with their Jacobian in x (the
    eigenvalue sensitivities times exp(x)); each point's worst rho goes to the progress line."""

    def __init__(self, tuner: LogSpaceTuner, margins):
        self.margins = margins
        _OfFreeGains.__init__(self, tuner, len(margins.points), "hic_tune_margins", self._jacobian)

    def eval(self, arg):
        x = np.asarray(arg[0]).ravel()
        rho = self.margins.radii(self.tuner.theta(x))
        self.tuner.metrics.setdefault(x.tobytes(), {})["rho"] = float(rho.max())
        return [rho]

    def _jacobian(self, x):
        _, jac = self.margins.jacobian(self.tuner.theta(x))
        return jac[:, self.tuner.idx] * np.exp(x)  # chain rule through theta = exp(x)
