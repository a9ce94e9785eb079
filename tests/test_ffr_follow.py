"""The FFR bases following the design (issue 30): the discrete adjoint through the reduction against the forward
recursion and central differences of the basis-recomputing response, the evaluator of the nested method, its
option, and the nested optimum on the SMALL FFR robot (casmbs/design/adjoint_ffr.py, basis_following.py,
casmbs/methods/nested_ffr.py)."""
from __future__ import annotations

import numpy as np
import pytest

from casmbs.design.aggregation import Aggregation
from casmbs.design.problem import load_problem_module
from casmbs.design.responses import simulator_for
from casmbs.design.sensitivities import ConstraintSensitivities
from casmbs.errors import InputError
from casmbs.methods import get_method

from conftest import ROOT

D = np.array([45.4, 32.76, 37.99, 26.83]) * 1e-3      # m, the paper's Table 1 EQSL design
SHORT = {"eq22_t_end": 0.06, "eq23_t_end": 0.06}       # s: 30 steps of the SMALL grid


def _ffr():
    return load_problem_module(str(ROOT / "problems" / "robot_ffr.py"))


def _recomputed(problem, aggregation=None):
    """``d -> c(d)``: the response with the bases recomputed at ``d`` (a new system and simulator each time)."""
    def values(x):
        problem.model.set_ffr_basis(x)
        return ConstraintSensitivities(problem, "eq22", simulator_for(problem, "eq22"), aggregation).values(x)
    return values


#: the direction of the central differences, every design variable in it (two simulations, not eight)
V = np.array([1.0, -0.7, 0.4, -1.3])


def _central(f, x, h=1e-6):
    """The directional derivative along :data:`V` by central differences, step ``h`` (m)."""
    return (f(x + h * V) - f(x - h * V)) / (2 * h)


class _Hooks:
    def record(self, entry):
        pass

    def progress(self, message):
        pass


def test_adjoint_with_the_following_basis_equals_forward_and_central_differences():
    """SMALL FFR robot, Eq. (22), 0.06 s: the discrete adjoint with the basis following the design equals the
    forward recursion (instant-wise values) to round-off, and the KS aggregate's adjoint gradient equals central
    differences of the basis-recomputing response; the fixed basis's adjoint does not."""
    from casmbs.design.basis_following import FollowingBasis

    ffr = _ffr()
    problem = ffr.build(**{**ffr.SMALL, **SHORT})
    ev = FollowingBasis(problem, "eq22")
    J_adj, J_fwd = ev.jacobian(D, "discrete_adjoint"), ev.jacobian(D, "forward")
    # measured: 1.5e-13 of the largest entry
    assert np.abs(J_adj - J_fwd).max() < 1e-10 * np.abs(J_fwd).max()

    ks = Aggregation("ks", 50.0)
    c, J = FollowingBasis(problem, "eq22", ks).values_and_jacobian(D, "discrete_adjoint")
    dc_fd = _central(_recomputed(problem, ks), D)
    assert c == pytest.approx(_recomputed(problem, ks)(D), rel=1e-12)
    # measured: 1.9e-8 relative (the differences' truncation and the Newton tolerance)
    assert np.abs(J @ V - dc_fd).max() < 1e-6 * np.abs(dc_fd).max()
    problem.model.set_ffr_basis(D)
    J_fixed = ConstraintSensitivities(problem, "eq22", simulator_for(problem, "eq22"), ks).jacobian(D, "discrete_adjoint")
    assert np.abs(J_fixed @ V - dc_fd).max() > 1e-5 * np.abs(dc_fd).max()


def test_following_evaluator_is_the_design_s_own_basis():
    """The evaluator's values at a design equal those of the problem built with its basis there (an independent
    route: ``basis_mm``), at two designs met in turn, and its forward Jacobian equals central differences of the
    basis-recomputing response; every new design computes one basis."""
    from casmbs.design.basis_following import FollowingBasis

    ffr = _ffr()
    problem = ffr.build(**{**ffr.SMALL, **SHORT})
    ev = FollowingBasis(problem, "eq22")
    other = D * np.array([1.05, 0.95, 1.1, 0.9])
    for d in (D, other, D):
        own = ffr.build(**{**ffr.SMALL, **SHORT}, basis_mm=tuple(d * 1e3))
        ref = ConstraintSensitivities(own, "eq22").values(d)
        # measured: 0 (the same numbers in the same order)
        assert np.allclose(ev.values(d), ref, rtol=1e-12, atol=0)
    assert ev.bases == 2 and ev.counts["simulations"] == 2
    J = ev.jacobian(other, "forward")
    dc_fd = _central(_recomputed(problem), other)
    # measured: 2e-8 of the largest entry
    assert np.abs(J @ V - dc_fd).max() < 1e-6 * np.abs(dc_fd).max()


@pytest.mark.parametrize("options, problem_file, message", [
    ({"ffr_basis": "follow"}, "robot_2dof.py", "solver option 'ffr_basis': problem 'robot_2dof' has no FFR bodies"),
    ({"ffr_basis": "moving"}, "robot_ffr.py", r"'ffr_basis': must be one of \('follow', 'fixed'\), got 'moving'"),
    ({"checkpoint": "uniform", "checkpoints": 4}, "robot_ffr.py", "not with ffr_basis=follow"),
    ({"aggregate": "ks", "gradients": "forward"}, "robot_ffr.py", "got gradients=forward with aggregate=ks"),
    ({"sensitivity": "adjoint"}, "robot_ffr.py", "got sensitivity=adjoint"),
])
def test_bad_ffr_basis_options_name_themselves(options, problem_file, message):
    mod = load_problem_module(str(ROOT / "problems" / problem_file))
    problem = mod.build(**mod.SMALL)
    with pytest.raises(InputError, match=message):
        get_method("nested")(problem, "eq22", problem.design0, options, _Hooks())


def test_fixed_basis_option_keeps_the_problem_s_basis():
    """``ffr_basis=fixed``: no basis is computed at the designs met (the nested method of before)."""
    ffr = _ffr()
    problem = ffr.build(**{**ffr.SMALL, **SHORT})
    res = get_method("nested")(problem, "eq22", problem.design0, {"ffr_basis": "fixed", "max_iter": 1}, _Hooks())
    assert "ffr_basis" not in res.extra
    assert problem.model.ffr_bodies[0].basis == {"d1": 0.05, "d2": 0.05}


def test_nested_follows_the_basis_and_leaves_the_result_s():
    """The nested method (default ``ffr_basis=follow``, two iterations, 0.06 s): every design met gets its basis,
    and the model is left with the bases of the result's design (what the re-simulation and the report see)."""
    ffr = _ffr()
    problem = ffr.build(**{**ffr.SMALL, **SHORT})
    res = get_method("nested")(problem, "eq22", problem.design0, {"max_iter": 2}, _Hooks())
    assert res.extra["ffr_basis"]["bases_computed"] == res.dynamic_simulations
    d = dict(zip(problem.design_names, res.design))
    for body in problem.model.ffr_bodies:
        assert body.basis == {k: pytest.approx(d[k], rel=1e-15) for k in body.basis}
    assert abs(res.design[0] - 0.05) > 1e-4                 # it moved from the 50 mm basis of the problem


@pytest.mark.slow
def test_nested_with_the_following_basis_small():
    """SMALL FFR robot, Eq. (22): the nested method with the following basis (the default) converges; its optimum
    is a KKT point of the basis-following model (the driver's check with those gradients) and differs from the
    fixed 50 mm basis's optimum, which is lighter (that basis is stiffer than the design's)."""
    ffr = _ffr()
    problem = ffr.build(**ffr.SMALL)
    res = get_method("nested")(problem, "eq22", problem.design0, {}, _Hooks())
    assert res.success, res.message
    assert res.extra["ffr_basis"]["bases_computed"] >= res.iterations
    # measured: 8.6e-7 (scaled units)
    assert res.extra["driver_kkt"]["stationarity_rel"] < 1e-5
    fixed = get_method("nested")(ffr.build(**ffr.SMALL), "eq22", problem.design0, {"ffr_basis": "fixed"}, _Hooks())
    assert fixed.success
    # measured: 1.1482 kg following, 1.0099 kg with the fixed 50 mm basis (d4 at its 20 mm bound)
    assert fixed.mass_kg < res.mass_kg * (1 - 5e-3)


def test_the_adjoint_s_graphs_are_built_once_for_every_design():
    """SMALL FFR robot, Eq. (22) KS: the backward sweep, the start's sensitivity and the design map in
    ``(d, kappa)`` (casmbs/design/adjoint_ffr.py ``PairGradient``) built at one design serve another design: the
    gradient there equals that of an evaluator built at that design, and central differences of the
    basis-recomputing response."""
    from casmbs.design.basis_following import FollowingBasis

    ffr = _ffr()
    problem = ffr.build(**{**ffr.SMALL, **SHORT})
    ks = Aggregation("ks", 50.0)
    D2 = D * np.array([1.03, 0.97, 1.02, 0.99])
    ev = FollowingBasis(problem, "eq22", ks)
    ev.jacobian(D, "discrete_adjoint")
    pieces = ev._adjoint
    J_reused = ev.jacobian(D2, "discrete_adjoint")
    assert ev._adjoint is pieces and pieces.initial is not None
    J_fresh = FollowingBasis(problem, "eq22", ks).jacobian(D2, "discrete_adjoint")
    # measured: 0 (the same arithmetic on the same numbers); central differences 1.8e-8 relative
    assert np.abs(J_reused - J_fresh).max() < 1e-12 * np.abs(J_fresh).max()
    dc_fd = _central(_recomputed(problem, ks), D2)
    assert np.abs(J_reused @ V - dc_fd).max() < 1e-6 * np.abs(dc_fd).max()
