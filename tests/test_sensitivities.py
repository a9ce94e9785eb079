"""Exact design sensitivities (casmbs.design.sensitivities) on the robot's SMALL variant.

Direct differentiation (forward) and CasADi's reverse mode (adjoint) are checked
against five-point central differences of the simulation and against each other;
the values the evaluator returns against the plain constraint function and an
independent (careful stepper) re-simulation.
"""
from __future__ import annotations

import numpy as np
import pytest

from casmbs.errors import InputError
from casmbs.design.responses import constraint_function, constraint_values
from casmbs.design.sensitivities import (MODES, ConstraintSensitivities, central_differences, check_gradients,
                                          direct_sensitivity_function, evaluator, kkt_check,
                                          sensitivities)

#: an uneven design: the paper's Table 1 EQSL result for Eq. (22), m
TABLE1_M = np.array([45.40, 32.76, 37.99, 26.83]) * 1e-3
#: relative error of the exact Jacobian against central differences (the issue's requirement)
FD_REL_TOL = 1e-6
#: relative five-point step: round-off in the absolute coordinates (~1e-15 m) puts the
#: noise floor of a 1e-6 step near 1e-6 relative; 1e-4 sits below 2e-7 on SMALL
FD_STEP = 1e-4


@pytest.mark.parametrize("formulation", ["eq22", "eq23"])
@pytest.mark.parametrize("design", ["start", "table1"])
def test_exact_jacobian_equals_central_differences(small, formulation, design):
    d = small.design0 if design == "start" else TABLE1_M
    rows = check_gradients(small, formulation, d, step=FD_STEP)
    assert {(r["variable"], r["mode"]) for r in rows} == {(v, m) for v in small.design_names for m in MODES}
    for r in rows:
        assert r["max_abs_exact"] > 1e-4, r          # m/m: every diameter moves the response
        assert r["max_rel_error"] <= FD_REL_TOL, r


def test_forward_equals_adjoint(small):
    c_f, J_f = sensitivities(small, "eq22", TABLE1_M, mode="forward")
    c_a, J_a = sensitivities(small, "eq22", TABLE1_M, mode="adjoint")
    assert J_f.shape == (len(small.formulation("eq22").instants), 4)
    assert np.max(np.abs(c_f - c_a)) <= 1e-15
    # the full-coordinate recursion and CasADi's reverse mode differentiate the same
    # equations (multipliers included): agreement to round-off
    ev = evaluator(small, "eq22")
    J_full = np.asarray(direct_sensitivity_function(small, "eq22", ev.sim, "full")(ev.trajectory(TABLE1_M), TABLE1_M))
    assert np.max(np.abs(J_full - J_a)) <= 1e-10 * np.max(np.abs(J_a))
    # the default (reduced) recursion assumes the roots satisfy the constraints exactly:
    # agreement to the roots' accuracy (measured 1.2e-10 relative)
    assert np.max(np.abs(J_f - J_a)) <= 1e-9 * np.max(np.abs(J_a))


def test_values_equal_constraint_function_and_careful_resimulation(small):
    ev = evaluator(small, "eq22")
    c = ev.values(TABLE1_M)
    c_fun = np.asarray(constraint_function(small, "eq22", ev.sim)(TABLE1_M)).ravel()
    # values come from the chord stepper, constraint_function from the Newton graph: two steppers,
    # one increment tolerance (measured 1.0e-15 m here, 1.4e-12 relative)
    assert np.max(np.abs(c - c_fun)) <= 1e-9 * np.max(c)
    _, c_careful = constraint_values(small, "eq22", ev.sim.run(TABLE1_M, careful=True))
    assert np.max(np.abs(c - c_careful)) <= 1e-9 * np.max(c)    # Newton tolerance of the steppers


@pytest.mark.parametrize("formulation", ["eq22", "eq23"])
def test_reduced_and_full_coordinate_recursions_agree(small, formulation):
    ev = evaluator(small, formulation)
    X = ev.trajectory(TABLE1_M)
    J = {c: np.asarray(direct_sensitivity_function(small, formulation, ev.sim, c)(X, TABLE1_M))
         for c in ("reduced", "full")}
    # same derivative, multipliers eliminated or kept: agreement to the roots' accuracy
    assert np.max(np.abs(J["reduced"] - J["full"])) <= 1e-9 * np.max(np.abs(J["full"]))
    with pytest.raises(InputError, match="'diagonal'"):
        direct_sensitivity_function(small, formulation, ev.sim, "diagonal")


def test_jacobian_reuses_the_simulated_trajectory(small):
    ev = ConstraintSensitivities(small, "eq23")
    ev.values(small.design0)
    ev.values(small.design0)
    assert ev.counts == {"simulations": 1, "sensitivity_evaluations": 0}
    ev.jacobian(small.design0, "forward")
    assert ev.counts == {"simulations": 1, "sensitivity_evaluations": 1}
    ev.values_and_jacobian(TABLE1_M)
    assert ev.counts == {"simulations": 2, "sensitivity_evaluations": 2}


def test_central_differences_of_a_polynomial_are_exact_to_fourth_order():
    # c(d) = [d0^4, d0 d1^2]: the five-point stencil is exact for polynomials up to degree 4
    def values(d):
        return np.array([d[0] ** 4, d[0] * d[1] ** 2])
    d = np.array([0.7, 1.3])
    J = np.array([[4 * d[0] ** 3, 0.0], [d[1] ** 2, 2 * d[0] * d[1]]])
    assert np.max(np.abs(central_differences(values, d, 1e-2) - J)) <= 1e-12


def test_kkt_check_of_a_known_optimum():
    # min x1^2 + x2^2  s.t.  g = 2 - x1 - x2 <= 1: optimum (0.5, 0.5), multiplier 1
    lower, upper = np.zeros(2), np.full(2, 2.0)
    at_opt = kkt_check([1.0, 1.0], [1.0], [[-1.0, -1.0]], 1.0, [0.5, 0.5], lower, upper, [1.0], [0.0, 0.0])
    assert at_opt["stationarity_rel"] <= 1e-15
    assert at_opt["active_instants"] == [0]
    assert at_opt["max_violation"] == 0.0
    # (0.8, 0.2) is feasible and on the constraint but not stationary for any multiplier
    off = kkt_check([1.6, 0.4], [1.0], [[-1.0, -1.0]], 1.0, [0.8, 0.2], lower, upper, [1.0], [0.0, 0.0])
    assert off["stationarity_rel"] == pytest.approx(0.6 / 1.6, rel=1e-12)


def test_bad_input_is_named(small):
    with pytest.raises(InputError, match="sensitivity mode"):
        sensitivities(small, "eq22", small.design0, mode="reverse")
    with pytest.raises(InputError, match="step"):
        check_gradients(small, "eq22", small.design0, step=0.5)
    with pytest.raises(InputError, match="design 'd2'"):
        sensitivities(small, "eq22", [0.05, -0.01, 0.05, 0.05])
