"""The dense QP of the SQP drivers, in the step ``p`` and an elastic slack ``t``, and the positive
definite modification of a Hessian; shared by the filter SQP (:mod:`casmbs.optim.filter_sqp`) and the
condensed SQP (:mod:`casmbs.optim.condensed_sqp`)::

    min_p,t  1/2 [p; t]^T H [p; t] + c^T [p; t]   s.t.   A [p; t] <= uba,   lbz <= [p; t] <= ubz
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from ..errors import InputError
from ..quiet import c_stdout_captured

#: quiet options per QP solver (qpOASES prints its banner regardless: captured, casmbs.quiet)
QP_QUIET = {"qrqp": {"print_iter": False, "print_header": False, "print_info": False},
            "qpoases": {"printLevel": "none"}, "osqp": {"osqp": {"verbose": False}},
            "highs": {"highs": {"output_flag": False, "qp_iteration_limit": 1000, "time_limit": 10.0}}}
# HiGHS's QP solver (Quass) has been seen cycling without end on a restoration QP of the robot's
# Eq. (23) from a Latin-hypercube start; the limits turn that into a failure the fallback solves.


def qp_solver(nx: int, ng: int, name: str):
    """QP in (p, t): dense Hessian (nx+1)^2 and constraint matrix ng x (nx+1)."""
    H = ca.Sparsity.dense(nx + 1, nx + 1)
    A = ca.Sparsity.dense(ng, nx + 1)
    opts = dict(QP_QUIET.get(name, {}), error_on_fail=False)
    try:
        with c_stdout_captured():          # qpOASES prints its banner at construction, whatever printLevel
            return ca.conic("sqp_qp", name, {"h": H, "a": A}, opts)
    except RuntimeError as exc:
        raise InputError(f"solver option 'qpsol': {name!r} unusable: {exc}") from None


def positive_definite(B, floor: float = 1e-4):
    """B itself if positive definite, else with |eigenvalues| raised to ``floor`` max|eig|: the damped
    BFGS needs a positive definite start, and a mass that is not convex in the design (a tube's
    ``d t - t^2``) has an indefinite Hessian. A mass linear in the design (a solid rectangle's
    height) has a zero Hessian: then the identity (scaled units), else the QP is an LP whose
    multipliers at the bounds of a full step fake a zero dual residual at the start."""
    w, V = np.linalg.eigh(0.5 * (B + B.T))
    if float(np.abs(w).max(initial=0.0)) <= 1e-12:
        return np.eye(B.shape[0])
    lo = floor * max(float(np.abs(w).max()), 1e-300)
    return B if w.min() >= lo else (V * np.maximum(np.abs(w), lo)) @ V.T


class QP:
    """The QP in (p, t), solved by the first of ``names`` whose solution checks out.

    A solution counts only when the solver reports success and it is finite and meets its own
    constraints to 1e-6 (relative): HiGHS has been seen to report ``Optimal`` with success false
    and p = 0, for a QP that p = 0 violates (the robot's SMALL Eq. 22 from a Latin-hypercube
    start) and for one where p = 0 is feasible but not optimal (SMALL Eq. 22 from 50 mm near the
    optimum); the old driver, which took ``Optimal`` as success, ended both in ``Line_Search_Failed``.
    """

    def __init__(self, nx: int, ng: int, names):
        self.nx, self.ng = nx, ng
        self.solvers = [(n, None) for n in dict.fromkeys(names)]     # built when first needed
        self.failure = ""

    def __call__(self, H, c, A, uba, lbz, ubz):
        fails = []
        for k, (name, qp) in enumerate(self.solvers):
            if qp is None:
                qp = qp_solver(self.nx, self.ng, name)
                self.solvers[k] = (name, qp)
            sol = qp(h=H, g=c, a=A, lba=-np.inf, uba=uba, lbx=lbz, ubx=ubz)
            z, qs = np.asarray(sol["x"]).ravel(), qp.stats()
            status = str(qs.get("return_status", "unknown"))
            ok = bool(qs.get("success", False)) and bool(np.all(np.isfinite(z)))
            if ok:
                viol = max(0.0, float(np.max(A @ z - uba)), float(np.max(lbz - z)), float(np.max(z - ubz)))
                ok = viol <= 1e-6 * (1.0 + float(np.max(np.abs(uba))))
                if not ok:
                    status += f" but its solution violates the QP's constraints by {viol:.2g}"
            if ok:
                return z, np.asarray(sol["lam_a"]).ravel(), np.asarray(sol["lam_x"]).ravel()
            fails.append(f"{name}: {status}")
        self.failure = "; ".join(fails)
        return None
