"""A near-void design that does not simulate is never a number of the topology route.

The fast simulation (``Simulator.packed``: the chord stepper, then the Newton graph) returns NaN
columns, without raising, from a step that did not converge. On the SMALL robot link (10 x 4
elements, h 2 ms, to 0.2 s; problems/robot_topology.py, the Model's variables the physical
densities) the design with the tip column at ``x_min = 1e-3`` (the tip spider's nodes held by void
elements only, the end effector's 1 kg on them) is such a design: the fast path's measures were NaN
(``TopologyNLP.max_measure`` returned NaN, the thresholding of casmbs/design/topology_final.py
counted it as a design that misses the limit, silently), and the careful stepper fails at t = 0.136 s
(scaled residual 2.3e-3). Now the measures come from the careful stepper where the fast one gives
NaN, and its failure is a StepConvergenceError; the optimizer's functions are NaN with a warning.
"""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from casmbs.design.problem import load_problem_module
from casmbs.design.responses import constraint_values
from casmbs.design.topology_continuation import TopologyNLP
from casmbs.design.topology_eqsl import dynamic_kkt, eqsl_topology
from casmbs.design.topology_final import thresholded
from casmbs.dynamics.simulate import Simulator
from casmbs.errors import InputError, StepConvergenceError

from conftest import ROOT

MOD = load_problem_module(str(ROOT / "problems" / "robot_topology.py"))
NX, NY, X_MIN = 10, 4, 1e-3


@pytest.fixture(scope="module")
def nlp():
    problem = MOD.build(**{**MOD.SMALL, "nx": NX, "ny": NY, "density_map": "outside", "x_min": X_MIN})
    return TopologyNLP(problem, "eq22")


def tip_column_void() -> np.ndarray:
    """Physical densities 0.6, the last column (elements ``j NX + NX - 1``) at ``X_MIN``."""
    x = np.full(NX * NY, 0.6)
    x[np.arange(NY) * NX + NX - 1] = X_MIN
    return x


def test_a_design_that_no_stepper_simulates_raises_instead_of_nan(nlp, caplog):
    x = tip_column_void()
    assert not np.all(np.isfinite(nlp.plain.values(x)))       # the fast path's NaN, no exception
    runs = nlp.careful_runs
    with pytest.raises(StepConvergenceError, match=r"time step \d+ \(t = 0\.1"):
        nlp.measures(x)                                       # was NaN
    assert nlp.careful_runs == runs + 1
    # the thresholding's 0/1 design of it: a failed simulation, counted as infeasible, with a warning
    out = thresholded(nlp, x, levels=(0.5,))
    assert np.isnan(out["max_measure"]) and not out["feasible"]
    assert "simulation failed" in caplog.text


def test_measures_fall_back_to_the_careful_stepper_where_the_fast_one_gives_nan(nlp, monkeypatch):
    y = np.full(NX * NY, 0.7)
    real = Simulator.packed

    def nan_packed(self, design):                    # the fast path's failure, made by hand for this design
        X = real(self, design)
        return ca.DM.nan(*X.shape) if np.allclose(design, y) else X

    monkeypatch.setattr(Simulator, "packed", nan_packed)
    runs = nlp.careful_runs
    careful = nlp.measures(y)                        # was NaN
    assert nlp.careful_runs == runs + 1
    # the fast stepper's (Simulator.run, not packed) at the same design: measured 2.8e-15 m of 0.76 mm
    traj = nlp.ev.sim.run(y)
    assert traj.stats["path"] == "fast"
    fast = constraint_values(nlp.problem, "eq22", traj)[1]
    assert np.max(np.abs(careful - fast)) < 1e-12
    # the optimizer's functions: NaN (a rejected trial), the KKT check says why it has no gradient
    xd = np.full(NX * NY, 0.5)
    monkeypatch.setattr(nlp.map, "physical", lambda x_: y)
    assert np.isnan(nlp.ratio(xd)[0]) and np.all(np.isnan(nlp.jac_g(xd)))
    kkt = dynamic_kkt(nlp, xd, nlp.problem.lower, nlp.problem.upper)
    assert kkt["status"].startswith("no gradient")


def test_the_eqsl_result_without_its_kkt_check_says_so(nlp):
    from casmbs.design.topology_eqsl import _final
    from casmbs.optim.mma import mma

    with pytest.raises(InputError, match="kkt must be True or False, got 'no'"):
        eqsl_topology(nlp.problem, "eq22", mma, kkt="no")
    x = np.full(NX * NY, 0.7)
    res = _final(nlp, x, nlp.problem.lower, nlp.problem.upper, [],
                 {"simulations": 0, "static_iterations": 0, "status": "max_cycles", "failed": None, "t0": 0.0,
                  "kkt": False})
    assert res["kkt"]["status"].startswith("skipped") and res["status"] == "max_cycles"
    assert res["max_measure"] == pytest.approx(float(np.max(nlp.measures(nlp.map.physical(x)))), rel=1e-12)
    assert res["simulations"] == 1
