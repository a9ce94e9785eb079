"""The many-variable path of the forward sensitivities (casmbs.design.sensitivities): the chained
mapaccum against one mapaccum, and the SX kernel's size estimate against the built kernel."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from casmbs.design.sensitivities import (_reduced_sensitivity_step_sx, _sensitivity_step_sx, chained_run,
                                         estimated_sx_instructions, evaluator)
from casmbs.dynamics.reduced import reduced_coordinates


def test_chained_run_equals_one_mapaccum_at_the_kept_steps():
    S, x, a = ca.MX.sym("S", 2, 3), ca.MX.sym("x", 2), ca.MX.sym("a")
    kernel = ca.Function("toy", [S, x, a], [ca.sin(S) * a + x @ ca.DM([[1, 2, 3]])])
    rng = np.random.default_rng(0)
    S0, X, A = rng.normal(size=(2, 3)), rng.normal(size=(2, 10)), rng.normal(size=(1, 10))
    full = np.asarray(kernel.mapaccum("all", 10)(S0, X, A))
    S0m, Xm, Am = ca.MX.sym("S0", 2, 3), ca.MX.sym("X", 2, 10), ca.MX.sym("A", 1, 10)
    keep = [0, 3, 7, 10, 10]
    out = ca.Function("f", [S0m, Xm, Am], [chained_run(kernel, S0m, [Xm, Am], keep, chunk=3)])(S0, X, A)
    hist = np.hstack([S0, full])                  # step k's block at columns 3k .. 3k + 2
    want = np.hstack([hist[:, 3 * k:3 * k + 3] for k in keep])
    np.testing.assert_allclose(np.asarray(out), want, rtol=0, atol=1e-14)
    every = ca.Function("g", [S0m, Xm, Am], [chained_run(kernel, S0m, [Xm, Am], chunk=4)])(S0, X, A)
    np.testing.assert_allclose(np.asarray(every), full, rtol=0, atol=1e-14)


@pytest.mark.parametrize("coordinates", ["reduced", "full"])
def test_size_estimate_matches_the_built_kernel(robot, coordinates):
    pb = robot.build(**dict(robot.SMALL, design_elements=3, wall_design=True))      # 12 variables
    sim = evaluator(pb, "eq22").sim
    args = (reduced_coordinates(sim.system),) if coordinates == "reduced" else ()
    builder = _reduced_sensitivity_step_sx if coordinates == "reduced" else _sensitivity_step_sx
    est = estimated_sx_instructions(sim, builder, *args)
    actual = builder(sim, *args).n_instructions()
    assert abs(est - actual) <= 0.01 * actual, (est, actual)


def test_kkt_check_forward_gradients_equal_the_ad_ones(robot):
    from casmbs.design import optimality
    pb = robot.build(**dict(robot.SMALL, design_elements=3, wall_design=True))      # 12 > AD_MAX_DESIGN
    assert pb.lower.size > optimality.AD_MAX_DESIGN
    d = pb.design0
    C_ad, J_ad = optimality._ad_values_and_gradients(pb, "eq22", evaluator(pb, "eq22").sim, d)
    out = optimality.kkt_check(pb, "eq22", d)
    assert out["gradients"].startswith("exact (forward")
    c, J = evaluator(pb, "eq22").values_and_jacobian(d, "forward")
    # c comes from the chord stepper when its library is compiled (cache), C_ad from the Newton graph:
    # two steppers, one increment tolerance (measured 4e-12 relative)
    np.testing.assert_allclose(np.abs(c), C_ad, rtol=1e-9)
    np.testing.assert_allclose(J * np.sign(c)[:, None], J_ad, rtol=0, atol=1e-8 * np.max(np.abs(J_ad)))
    assert out["max_constraint_mm"] == pytest.approx(1e3 * C_ad.max(), rel=1e-12)
