"""The careful step Newton at near-void densities: a residual at round-off is a converged step.

The robot with a continuum link (problems/robot_topology.py, 10 x 4 elements, the Model's variables the
physical densities) at a design with a few elements at the minimum density ``x_min = 1e-3``: the nodes those
elements hold are so soft (SIMP ``E_min``, mass ``x^6``) that ``J^{-1}`` turns the residual's round-off into
increments above ``NEWTON_STEPTOL``. Before the round-off floor (``step_roundoff_floor`` of
casmbs/dynamics/newton_checks.py) the careful stepper stopped at t = 0.12 s with "Newton did not converge in
25 iterations, scaled residual 1.043e-13" (issue 27: the nested run's last 20 x 4 design, 1.169e-13 at
t = 0.162 s). The static start of the graphs above ``SX_SOLVE_MAX`` unknowns (CasADi's ``newton``, sparse
LU) gave NaN at such designs, its line search crawling where the full steps converge, and the initial
accelerations' LU raised "Nonzero 0 is not-a-number" (casmbs/dynamics/consistent_start.py). The Newton
graph (``trajectory_function``, a rootfinder accepting on its own tests) is the independent check of the
careful result.
"""
from __future__ import annotations

import numpy as np
import pytest

from casmbs.design.problem import load_problem_module
from casmbs.design.responses import measure_history, simulator_for
from casmbs.dynamics import consistent_start
from casmbs.dynamics.newton_checks import NEWTON_ABSTOL, step_roundoff_floor
from casmbs.dynamics.simulate import Simulator

from conftest import ROOT

MOD = load_problem_module(str(ROOT / "problems" / "robot_topology.py"))
NX, NY = 10, 4


def near_void_design(seed: int = 7) -> np.ndarray:
    """Densities in (0.2, 1) with 8 elements at x_min = 1e-3 (seed 7: elements 6, 9, 17, 19, 31, 33, 36, 39)."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.2, 1.0, NX * NY)
    x[rng.choice(NX * NY, 8, replace=False)] = 1e-3
    return x


@pytest.fixture(scope="module")
def near_void():
    problem = MOD.build(**{**MOD.SMALL, "nx": NX, "ny": NY, "density_map": "outside", "h": 1e-3,
                           "eq22_t_end": 0.14})
    return problem, simulator_for(problem, "eq22"), near_void_design()


def test_careful_stepper_accepts_a_residual_at_round_off_at_near_void_densities(near_void):
    problem, sim, x = near_void
    assert np.sum(x == 1e-3) == 8
    careful = sim.run(x, careful=True)          # raised StepConvergenceError at t = 0.12 s before
    assert careful.stats["stepper"] == "careful" and careful.t[-1] == pytest.approx(0.14)
    fast = sim.run(x)
    assert fast.stats["stepper"] == "newton"
    # the Eq. (22) deviations and the constraint forces as the Newton graph's:
    # measured 1.5e-14 m (of 14 mm) and 7e-8 N (of 723 N)
    dev_c, dev_f = measure_history(problem, "eq22", careful), measure_history(problem, "eq22", fast)
    assert np.nanmax(np.abs(dev_c - dev_f)) < 1e-11
    assert np.abs(careful.lam - fast.lam).max() < 1e-9 * np.abs(fast.lam).max()


def test_step_roundoff_floor_is_the_residual_tolerance_where_the_terms_are_small():
    J = np.array([[1e4, -1e4, 0.0], [0.0, 2.0, 1.0], [1e12, 0.0, 1e12]])     # N/m, N/m, 1
    z = np.array([1.0, 1.0, 2.0])
    eps = np.finfo(float).eps
    fl = step_roundoff_floor(J, z, n=2, S=10.0)
    # force rows (0, 1) in units of S = 10 N, the constraint row (2) as it is
    assert fl[0] == pytest.approx(4 * eps * 2e4 / 10) and fl[1] == NEWTON_ABSTOL
    assert fl[2] == pytest.approx(4 * eps * 3e12)
    # a larger force scale lowers a force row's floor to the residual tolerance, not below
    assert step_roundoff_floor(J, z, n=3, S=1e3)[0] == NEWTON_ABSTOL
    assert step_roundoff_floor(J, z, n=3, S=1e3)[2] == pytest.approx(4 * eps * 3e12 / 1e3)


def test_sparse_static_start_takes_full_newton_steps_at_near_void_densities(near_void, monkeypatch):
    """Seed 0's design: the line search of ``newton`` stood at a residual of about 20 (RuntimeError from the
    initial accelerations' LU); with full steps, the careful static Newton's equilibrium (measured 1e-15 m)."""
    problem, sim, _ = near_void
    x = near_void_design(seed=0)
    monkeypatch.setattr(consistent_start, "SX_SOLVE_MAX", 0)
    lu = Simulator(sim.system, problem.time_grid(0.01), problem.rho_inf, "static", compile=False)
    x0 = np.asarray(lu.initial_state(x)).ravel()
    q, _ = lu.static_equilibrium(x)
    assert np.abs(x0[:q.size] - q).max() < 1e-12
