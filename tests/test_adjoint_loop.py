"""The full-coordinate adjoint as a loop over compiled step partials and a sparse LU (casmbs.design.adjoint_loop)
against the mapaccum sweep of casmbs.design.adjoint: the same equations at the same roots, so the same gradient
to round-off (measured: the continuum robot link, SMALL 8 x 2, 3.5e-12 relative for the KS aggregate, 6.4e-12 for
the 11 instants of Eq. 22; the beam robot in full coordinates below 1e-11), and against central differences.
"""
from __future__ import annotations

import numpy as np
import pytest

from casmbs import codegen
from casmbs.design import adjoint, adjoint_loop
from casmbs.design.aggregation import Aggregation
from casmbs.design.problem import load_problem_module
from casmbs.design.sensitivities import ConstraintSensitivities, central_differences
from casmbs.errors import InputError

from conftest import ROOT

#: the two sweeps: LU against QR of the same step Jacobians (cond 1e10 and more): round-off
ROUND_OFF_REL = 1e-9
TOPO = load_problem_module(str(ROOT / "problems" / "robot_topology.py"))

pytestmark = pytest.mark.skipif(codegen.compiler() is None or codegen.env_compile_option() is False,
                                reason="the loop sweep's step kernel needs a C compiler")


def rel(a, b) -> float:
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / np.max(np.abs(np.asarray(b))))


@pytest.fixture(scope="module")
def topo():
    return TOPO.build(**{**TOPO.SMALL, "density_map": "outside"})


@pytest.fixture(scope="module")
def topo20():
    """20 x 4 elements: 281 unknowns, above start_partials.KERNEL_MIN (the start's transposed solves)."""
    return TOPO.build(**{**TOPO.SMALL, "nx": 20, "ny": 4, "density_map": "outside"})


def _both(ev, d, coordinates="auto"):
    X = ev.trajectory(d)
    loop = adjoint.adjoint_function(ev.sim, ev.from_trajectory, coordinates, sweep="loop")
    ref = adjoint.adjoint_function(ev.sim, ev.from_trajectory, coordinates, sweep="mapaccum")
    a, b = loop(X, d), ref(X, d)
    assert np.array_equal(np.asarray(a[0]), np.asarray(b[0]))
    return np.asarray(a[1]), np.asarray(b[1]), loop


def _design(pb, seed=1):
    return np.clip(0.5 + 0.1 * np.random.default_rng(seed).standard_normal(pb.design0.size), pb.lower, pb.upper)


@pytest.mark.parametrize("aggregation", [None, Aggregation("ks", 100.0)], ids=["instants", "ks"])
def test_loop_sweep_equals_mapaccum_on_the_continuum_link(topo, aggregation):
    ev = ConstraintSensitivities(topo, "eq22", aggregation=aggregation)
    d = _design(topo)
    J_loop, J_map, loop = _both(ev, d)
    assert J_loop.shape == (ev.n_instants, d.size)
    assert rel(J_loop, J_map) <= ROUND_OFF_REL
    assert loop.sweep.stats["steps"] == len(ev.sim.t) - 1


def test_loop_sweep_with_the_transposed_start_against_central_differences(topo20):
    """Above KERNEL_MIN unknowns the start's term is the transposed solves, the static multipliers by least
    squares (start_partials.initial_sensitivity_transposed(static_multipliers=True)). Against five-point central
    differences: measured 1.3e-6 relative (steps 1e-3 and 1e-4 alike), where the mapaccum sweep and the forward
    recursion, which form ds_0/dd densely (adjoint.initial_sensitivity), miss by 4.0e-4 (they agree with each
    other to 1.8e-11). The transposed chord iteration against a factorization at every step (``exact``): 9.7e-8
    (LU solves of a step Jacobian of condition 1e10 and more), in a quarter of the factorizations."""
    from casmbs.design import start_partials
    assert topo20.model.n_dof > start_partials.KERNEL_MIN
    ev = ConstraintSensitivities(topo20, "eq22", aggregation=Aggregation("ks", 100.0))
    d = _design(topo20)
    X = ev.trajectory(d)
    loop = adjoint.adjoint_function(ev.sim, ev.from_trajectory, sweep="loop")
    J = np.asarray(loop(X, d)[1])
    chord = loop.sweep.stats
    cols = [0, 40]

    def values(x):
        e = d.copy()
        e[cols] = x
        return ev.values(e)

    assert rel(J[:, cols], central_differences(values, d[cols], 1e-3)) <= 1e-5
    loop.sweep.exact = True
    J_exact = np.asarray(loop(X, d)[1])
    assert loop.sweep.stats["factorizations"] == len(ev.sim.t) - 1 > 2 * chord["factorizations"]
    assert rel(J, J_exact) <= 1e-6


def test_loop_sweep_against_central_differences(robot):
    """The beam robot (SMALL, 4 variables) in full coordinates against five-point central differences, the
    issue's 1e-6 (tests/test_adjoint.py). Not on the continuum link: there the differences of the simulated
    Eq. (22) miss the exact gradient (the forward recursion's as much) by 1e-4 to 6e-3 relative, also before
    this sweep (tests/test_topology_robot.py's slow check fails at 3.2e-8 against 2.3e-9)."""
    pb = robot.build(**robot.SMALL)
    ev = ConstraintSensitivities(pb, "eq22")
    d = pb.design0
    J = np.asarray(adjoint.adjoint_function(ev.sim, ev.from_trajectory, "full", sweep="loop")(ev.trajectory(d), d)[1])
    fd = central_differences(ev.values, d, 1e-4)
    assert rel(J, fd) <= 1e-6


def test_loop_sweep_on_the_beam_robot_in_full_coordinates(robot):
    pb = robot.build(**robot.SMALL)
    ev = ConstraintSensitivities(pb, "eq22", aggregation=Aggregation("ks", 50.0, every_step=True))
    J_loop, J_map, _ = _both(ev, pb.design0, coordinates="full")
    assert rel(J_loop, J_map) <= ROUND_OFF_REL


def test_loop_sweep_refuses_reduced_coordinates(robot):
    pb = robot.build(**robot.SMALL)
    ev = ConstraintSensitivities(pb, "eq22")
    with pytest.raises(InputError, match="'loop'.*full coordinates"):
        adjoint.adjoint_function(ev.sim, ev.from_trajectory, coordinates="reduced", sweep="loop")


def test_compiled_kernel_reads_dense_and_sparse_patterns(tmp_path):
    """The ctypes call of a generated function: dense and sparse outputs in CSC order, as CasADi's own call."""
    import casadi as ca
    x = ca.MX.sym("x", 3)
    f = ca.Function("adj_loop_probe", [x], [ca.diag(x) + ca.DM([[0, 0, 0], [2, 0, 0], [0, 0, 0]]), 2 * x])
    res = codegen.compile_functions([f], cache_dir=tmp_path)
    k = adjoint_loop.CompiledKernel(res.library, "adj_loop_probe")
    k(np.array([1.0, 2.0, 3.0]))
    assert np.array_equal(k.matrix(0).toarray(), np.asarray(f([1, 2, 3])[0]))
    assert np.array_equal(k.matrix(1).toarray().ravel(), [2.0, 4.0, 6.0])
    with pytest.raises(ValueError, match="3 numbers"):
        k(np.zeros(2))
