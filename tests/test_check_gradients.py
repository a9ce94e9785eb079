"""check-gradients: the worst error named by instant and component; kinks held to the one-sided hull.

The tiny tube (tests/tiny_tube.py) with one more formulation, ``kink``: ``|dy(t) - dy_3|``
with ``dy_3`` the tip's vertical deviation at t = 0.03 s of the design checked, so the
measure passes through its non-differentiable point 0 at that instant, at that design.
The exact derivative there is AD's ``sign(0) d dy/dd = 0``, a subgradient between the
one-sided derivatives ``+-|d dy/dd|``; the central difference across the kink is not 0 (the
kink is not at the stencil's centre to round-off), so the former check failed on a correct
gradient (relative error 6e-4 for d_root against the tolerance 1e-6).
"""
from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from casmbs.cli import main
from casmbs.design import sensitivities
from casmbs.design.problem import Formulation, load_problem_module
from casmbs.design.responses import output_histories
from casmbs.design.sensitivities import check_gradients
from casmbs.dynamics.simulate import Simulator
from casmbs.fem.assembly import assemble

TINY = Path(__file__).resolve().parent / "tiny_tube.py"
KINK_T = 0.03            # s
STEP, TOL = 1e-4, 1e-6   # the CLI defaults


def kinked_problem():
    pb = load_problem_module(str(TINY)).build()
    d = pb.design0
    traj = Simulator(assemble(pb.model), pb.time_grid(pb.params["t_end"]), pb.rho_inf, pb.start).run(d)
    k = int(np.argmin(np.abs(traj.t - KINK_T)))
    dy3 = float(output_histories(pb, traj)["dy"][k])
    form = pb.formulations["sag"]
    dy = pb.outputs["dy"]
    pb.formulations["kink"] = Formulation("kink", "|dy - dy(0.03 s)| <= limit", form.t_end, form.instants,
                                          lambda q, t: ca.fabs(dy(q, t) - dy3), form.limit, ("dy",))
    return pb, d


@pytest.fixture(scope="module")
def kinked():
    pb, d = kinked_problem()
    return pb, d, check_gradients(pb, "kink", d, step=STEP, tol=TOL)


def test_a_kink_is_flagged_not_failed(kinked):
    _, _, rows = kinked
    for r in rows:
        assert r["max_rel_error"] <= TOL, r              # the differentiable entries agree
        assert r["kink_rel_error"] <= TOL, r             # the exact entry is a one-sided derivative
        assert [k["instant_s"] for k in r["kinks"]] == [KINK_T], r
        k = r["kinks"][0]
        # a true kink of |.|: the one-sided differences are opposite, and AD's sign(0) = 0 is between
        assert abs(k["forward"] + k["backward"]) <= 1e-6 * abs(k["forward"]), k
        assert min(k["forward"], k["backward"]) <= k["exact"] <= max(k["forward"], k["backward"]), k
        # the former criterion (exact against the central difference) fails on this correct gradient
        assert abs(k["exact"] - k["central"]) > 10 * TOL * r["max_abs_exact"], k


def test_a_wrong_entry_is_named(monkeypatch):
    """A wrong exact entry at a smooth instant fails, and the row names its instant and component."""
    pb, d = kinked_problem()
    real = sensitivities.evaluator

    class Wrong:
        def __init__(self, ev):
            self.ev = ev

        def values(self, design):
            return self.ev.values(design)

        def values_and_jacobian(self, design, mode):
            c, J = self.ev.values_and_jacobian(design, mode)
            J = np.array(J, copy=True)
            J[5, 0] *= 1.01                              # t = 0.05 s, the only component
            return c, J

    monkeypatch.setattr(sensitivities, "evaluator", lambda *a, **k: Wrong(real(*a, **k)))
    rows = check_gradients(pb, "sag", d, step=STEP, tol=TOL)
    bad = [r for r in rows if r["variable"] == pb.design_names[0]]
    assert bad and all(r["max_rel_error"] > 1e-3 and r["worst_instant_s"] == 0.05 and r["worst_component"] == 0
                       for r in bad)
    assert all(r["max_rel_error"] <= TOL for r in rows if r["variable"] != pb.design_names[0])


def test_a_wrong_entry_at_a_kink_fails():
    """Outside the one-sided hull: the kink is no excuse for a wrong gradient."""
    row = sensitivities._gradient_row("x", "forward", exact=np.array([1.0, 3.0]), central=np.array([1.0, 0.0]),
                                      forward=np.array([1.0, 1.0]), backward=np.array([1.0, -1.0]), tol=TOL,
                                      instants=np.array([0.0, 0.1]), per=1)
    assert row["max_rel_error"] == 0.0 and [k["instant_s"] for k in row["kinks"]] == [0.1]
    assert row["kink_rel_error"] == pytest.approx(2.0 / 3.0)


def test_cli_names_the_instant(capsys):
    rc = main(["check-gradients", str(TINY), "--formulation", "sag"])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "worst relative error" in out and "t = " in out and "component 0" in out
