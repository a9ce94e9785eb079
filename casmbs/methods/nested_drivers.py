"""The nested method's drivers on a :class:`~casmbs.methods.nested_model.ScaledModel`.

:func:`run_driver` runs the driver the options chose (``driver=sqp``: :func:`casmbs.optim.filter_sqp.sqp`;
``mma``: :func:`casmbs.optim.mma.mma` on ``g - 1 <= 0``; ``ipopt``, ``ipopt-lbfgs`` and ``sqpmethod``: a
CasADi ``nlpsol`` on callbacks of the model) from the scaled start ``x0`` within ``lbx <= x <= ubx``, the
recorder called at every iterate, and returns the driver's record (``x``, ``lam_g``, ``lam_x``,
``iterations``, ``status``, ``success``, and what the driver adds). The seam: the optimizers behind one
call, apart from the options (:mod:`casmbs.methods.nested_options`) and the result
(:mod:`casmbs.methods.nested`).
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from ..errors import InputError
from ..quiet import c_stdout_captured
from ..optim.filter_sqp import QP_QUIET, sqp
from ..optim.mma import mma
from .callbacks import IterationCallback
from .nested_model import ScaledModel
from .nested_options import IPOPT_DEFAULTS, SQPMETHOD_DEFAULTS


def run_driver(model: ScaledModel, own: dict, passthrough: dict, x0, lbx, ubx, recorder) -> dict:
    """The record of the driver ``own["driver"]`` (resolved: not ``auto``) from ``x0`` (scaled)."""
    if own["driver"] == "sqp":
        return sqp(model, x0, lbx, ubx, own["max_iter"], passthrough, recorder)
    if own["driver"] == "mma":
        return _mma(model, own, passthrough, x0, lbx, ubx, recorder)
    return _nlpsol(model, own, passthrough, x0, lbx, ubx, recorder)


# -- CasADi nlpsol drivers -------------------------------------------------------------------

class _JacobianCallback(ca.Callback):
    def __init__(self, name, model: ScaledModel, nx: int, ng: int, opts=None):
        ca.Callback.__init__(self)
        self.model, self.nx, self.ng = model, nx, ng
        self.construct(name, opts or {})

    def get_n_in(self):
        return 2

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.nx, 1) if i == 0 else ca.Sparsity(self.ng, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(self.ng, self.nx)

    def eval(self, arg):
        return [ca.DM(self.model.jac_g(np.asarray(arg[0]).ravel()))]


class ConstraintCallback(ca.Callback):
    """``g(x)`` for an nlpsol driver, with its Jacobian."""

    def __init__(self, name, model: ScaledModel, nx: int, ng: int):
        ca.Callback.__init__(self)
        self.model, self.nx, self.ng = model, nx, ng
        self._jac = None
        self.construct(name, {"enable_fd": False})

    def get_n_in(self):
        return 1

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.nx, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(self.ng, 1)

    def eval(self, arg):
        return [ca.DM(self.model.g(np.asarray(arg[0]).ravel()))]

    def has_jacobian(self):
        return True

    def get_jacobian(self, name, inames, onames, opts):
        self._jac = _JacobianCallback(name, self.model, self.nx, self.ng, opts)
        return self._jac


def _nlpsol(model, own, passthrough, x0, lbx, ubx, recorder) -> dict:
    nx, ng = x0.size, model.ev.n_instants
    x = ca.MX.sym("x", nx)
    g_cb = ConstraintCallback("response_constraints", model, nx, ng)
    it_cb = IterationCallback("iteration_recorder", nx, ng, lambda x, f, g: recorder(x, g))
    common = {"iteration_callback": it_cb, "error_on_fail": False, "print_time": False}
    if own["driver"] in ("ipopt", "ipopt-lbfgs"):
        opts = dict(common, ipopt=dict(IPOPT_DEFAULTS, max_iter=own["max_iter"], **passthrough))
    else:
        opts = dict(SQPMETHOD_DEFAULTS, max_iter=own["max_iter"], **common)
        opts.update(passthrough)
        if "qpsol_options" not in passthrough:
            opts["qpsol_options"] = dict(QP_QUIET.get(opts["qpsol"], {}), error_on_fail=False)
    plugin = "sqpmethod" if own["driver"] == "sqpmethod" else "ipopt"
    try:
        with c_stdout_captured():          # qpOASES (qpsol=qpoases) prints its banner at construction
            solver = ca.nlpsol("nested_nlp", plugin, {"x": x, "f": model.f_expr(x), "g": g_cb(x)}, opts)
    except RuntimeError as exc:
        raise InputError(f"solver options {sorted(passthrough)} for driver {own['driver']!r}: {exc}") from None
    try:
        sol = solver(x0=x0, lbx=lbx, ubx=ubx, ubg=np.ones(ng), lbg=-np.inf * np.ones(ng))
    except RuntimeError as exc:   # an exception raised inside a callback
        xl = recorder.last_x if recorder.last_x is not None else x0
        return {"x": xl, "lam_g": None, "lam_x": None, "iterations": max(len(recorder.entries) - 1, 0),
                "status": "Exception", "success": False, "message": f"driver stopped by an exception: {exc}"}
    stats = solver.stats()
    return {"x": np.asarray(sol["x"]).ravel(), "lam_g": np.asarray(sol["lam_g"]).ravel(),
            "lam_x": np.asarray(sol["lam_x"]).ravel(), "iterations": int(stats.get("iter_count", 0)),
            "status": str(stats.get("return_status", "unknown")), "success": bool(stats.get("success", False))}


def _mma(model, own, passthrough, x0, lbx, ubx, recorder) -> dict:
    """MMA/GCMMA on ``g - 1 <= 0`` (scaled), the recorder at every iterate; with a design filter its
    ``W`` in the scaled variables (:func:`scaled_filter`) for the approximations in the filtered design."""
    out = mma(lambda x: float(model.f_expr(x)), lambda x: np.asarray(model.grad_f(x)).ravel(),
              lambda x: model.g(x) - 1.0, model.jac_g, x0, lbx, ubx, own["max_iter"], passthrough,
              lambda x, g: recorder(x, g + 1.0), linear_map=scaled_filter(model))
    out["phase"] = "main"
    return out


def scaled_filter(model: ScaledModel):
    """The problem's filter ``W`` (``d_phys = W d``) in the scaled design ``x = d / d_ref``:
    ``D^-1 W D``, ``D = diag(d_ref)`` (W itself where a filter's variables share their scale); None
    without a filter. Every function of the nested model sees ``d`` only through ``W d``."""
    W = model.problem.filter_matrix()
    if W is None:
        return None
    import scipy.sparse as sp
    return sp.csr_matrix(sp.diags(1.0 / model.d_ref) @ W @ sp.diags(model.d_ref))
