"""An nlpsol ``iteration_callback`` shared by the methods that drive CasADi solvers.

SIGINT (measured with CasADi 3.8.2 and its Ipopt): a KeyboardInterrupt raised during the
solve (by Python's default handler, or inside this callback) becomes a C++
``KeyboardInterruptException`` that Ipopt catches, and the solver *returns* with
``NonIpopt_Exception_Thrown`` and outputs not to be trusted (``f`` = 0). The interrupt is
therefore remembered by :mod:`casmbs.interrupts`; the recorder raises at the next
iteration, and the solve job (:mod:`casmbs.report.solve_job`) writes the last recorded
iterate.
"""
from __future__ import annotations

from typing import Callable

import casadi as ca
import numpy as np


class IterationCallback(ca.Callback):
    """Hands ``(x, f, g)`` of every solver iterate, as flat numpy arrays, to ``on_iterate``.

    Keep a reference to it for as long as the solver lives (CasADi holds a weak one).
    """

    def __init__(self, name: str, nx: int, ng: int, on_iterate: Callable):
        ca.Callback.__init__(self)
        self.nx, self.ng, self.on_iterate = nx, ng, on_iterate
        self.construct(name, {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        n = {"x": self.nx, "lam_x": self.nx, "g": self.ng, "lam_g": self.ng, "f": 1}.get(ca.nlpsol_out(i), 0)
        return ca.Sparsity.dense(n, 1) if n else ca.Sparsity(0, 0)

    def eval(self, arg):
        names = ca.nlpsol_out()
        x, f, g = (np.asarray(arg[names.index(k)], dtype=float).ravel() for k in ("x", "f", "g"))
        return [1 if self.on_iterate(x, f, g) else 0]    # nonzero: the solver stops (Ipopt: User_Requested_Stop)
