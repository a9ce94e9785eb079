"""Response measures of a formulation: histories, values at the constraint instants,
and the same as a differentiable CasADi function of the design.

The constraint instants of a formulation must lie on the simulation grid; they
are located by :func:`instant_indices`.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from ..errors import InputError
from .problem import DesignProblem
from .formulation import ResolvedFormulation, instant_indices, resolve  # noqa: F401  (instant_indices: re-exported)
from ..dynamics.simulate import Simulator, Trajectory


def output_histories(problem: DesignProblem, traj: Trajectory) -> dict:
    """Every named output of the problem (m) over the whole trajectory."""
    f = problem.output_function().map(len(traj.t))
    Y = np.asarray(f(traj.q.T, traj.t[None, :]))
    return {name: Y[k] for k, name in enumerate(problem.outputs)}


def measure_history(problem: DesignProblem, formulation: str, traj: Trajectory) -> np.ndarray:
    """The formulation's measure (m) at every instant of the trajectory; of a measure with several
    values per instant, their maximum."""
    f = problem.measure_function(formulation).map(len(traj.t))
    d = np.asarray(traj.design, dtype=float).reshape(-1, 1)
    return np.asarray(f(traj.q.T, traj.t[None, :], d)).max(axis=0)


def constraint_values(problem: DesignProblem, formulation, traj: Trajectory) -> tuple:
    """(instants, measure at the instants) (s, m); ``formulation`` a name or resolved. The measure is
    evaluated at the instants only (the values of :func:`measure_history` there): over every step, the
    2,000-variable robot's states (3,006 x 1,321) and its 2,001 stresses a step went through CasADi's
    conversions, hundreds of MB for 67 instants."""
    rf = resolve(problem, formulation)
    idx = rf.indices_on(traj.t)
    f = problem.measure_function(rf).map(len(idx))
    d = np.asarray(traj.design, dtype=float).reshape(-1, 1)
    return rf.instants, np.asarray(f(traj.q[idx].T, traj.t[idx][None, :], d)).max(axis=0)


def simulator_for(problem: DesignProblem, formulation, system=None) -> Simulator:
    """A simulator on the formulation's horizon (builds the system if not given); ``formulation`` a name
    or resolved (then on its grid)."""
    from ..fem.assembly import assemble

    rf = resolve(problem, formulation)
    system = assemble(problem.model) if system is None else system
    return Simulator(system, rf.t_grid, problem.rho_inf, problem.start)


def constraint_function(problem: DesignProblem, formulation: str, sim: Simulator, squared: bool = False) -> ca.Function:
    """``c(d)``: the measure at the constraint instants (m) as a CasADi function of the design (m);
    a measure of ``k`` values per instant gives ``k`` consecutive entries per instant.

    Differentiable through the whole simulation (static equilibrium, every
    Newton step). ``squared`` returns the squared measure (m^2), smooth at zero.
    """
    rf = resolve(problem, formulation)
    idx = rf.indices_on(sim.t)
    d = ca.MX.sym("d", sim.system.n_design)
    X = sim.trajectory_function(d)
    Q = X[sim.layout.slices()["q"], :][:, idx.tolist()]
    T = ca.DM(rf.instants).T
    fm = problem.measure_function(rf)
    if squared:
        q, t, ds = ca.SX.sym("q", sim.system.n_dof), ca.SX.sym("t"), ca.SX.sym("d", sim.system.n_design)
        fm = ca.Function("measure_sq", [q, t, ds], [fm(q, t, ds) ** 2])
    c = fm.map(len(idx))(Q, T, d)
    return ca.Function(f"constraints_{rf.name}", [d], [ca.vec(c)], ["d"], ["c"])
