"""The design filter outside the compiled kernels (casmbs/dynamics/step_kernels.py, ``outside_filter``).

With a design filter the sections see ``p = W d`` (casmbs/design/filters.py). The step kernels and the
adjoint sweep's kernels take ``p`` (the beams' properties of ``p``, no ``W`` in their code); ``W`` is applied
in scipy before and ``W^T`` to the design gradients after. Checked on the SMALL robot:

* the kernels' generated C is the same with the filter as without it (and the probe sees the filter: with
  ``W`` inside, the former path, the C is 1.33x (step kernels) and 1.19x (sweep) larger at 20 design
  elements per link and a radius of 0.15 m, and grows with the radius);
* the values and gradients through the kernels (the Newton step graph, the full-coordinate adjoint and
  forward recursions, which take the step Jacobian's design columns times ``W``) equal the former path's,
  ``W`` inside the kernels, to round-off; the compiled chord stepper, the compiled sweep and the checkpointed
  sweep as well (slow: their compilation), and central differences.
"""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from casmbs.design import adjoint
from casmbs.design.aggregation import Aggregation
from casmbs.design.sensitivities import ConstraintSensitivities, central_differences
from casmbs.dynamics import step_kernels
from casmbs.dynamics.simulate import Simulator
from casmbs.fem.assembly import assemble

#: the filter outside against inside the kernels: the same equations, W d and W^T g summed in another order
#: (measured 0 to 4.8e-16 relative for the adjoints, 2.3e-13 for the forward recursion over 100 steps)
ROUND_OFF_REL = 1e-12
#: J v against the five-point central difference along v (step 1e-4): measured 4e-10 (Newton graph) and
#: 5.3e-9 (the chord stepper's increment tolerance on the KS over every step)
REL_FD = 1e-7


def rel(a, b) -> float:
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / np.max(np.abs(np.asarray(b))))


def filtered_system(problem, inside: bool):
    """The problem's system; ``inside``: with ``W`` in the kernels (the former path, for comparison)."""
    s = assemble(problem.model)
    if inside:
        s._outside_filter = None            # outside_filter's cache: None keeps W in the kernels
    return s


def kernel_source_bytes(problem, inside: bool = False) -> dict:
    """Bytes of generated C of the simulator's step kernels and of the adjoint sweep's two kernels."""
    from casmbs.design import adjoint_sweep
    from casmbs.dynamics.reduced import reduced_coordinates

    s = filtered_system(problem, inside)
    sim = Simulator(s, problem.time_grid(0.01), problem.rho_inf, problem.start, compile=False)
    rho, _ = adjoint_sweep.rho_kernel(sim, reduced_coordinates(s))
    out = {}
    for name, fs in (("step", sim._kernels + [sim.step_jacobian]),
                     ("sweep", [rho, adjoint_sweep.vjp_kernel(sim, reduced_coordinates(s), 8)])):
        cg = ca.CodeGenerator("probe")
        for f in fs:
            cg.add(f)
        out[name] = len(cg.dump())
    return out


def test_kernel_code_does_not_depend_on_the_filter(robot):
    kw = dict(robot.SMALL, design_elements=20, wall_design=True)
    plain = kernel_source_bytes(robot.build(**kw))
    pf = robot.build(**kw, filter_radius=0.15)         # 0.03 m spacing: 9 elements per row of W
    assert step_kernels.outside_filter(assemble(pf.model)) is not None
    got = kernel_source_bytes(pf)
    for k in plain:     # the same code; only the properties function's name differs (element_props_mapped)
        assert abs(got[k] - plain[k]) <= 1e-3 * plain[k], k
    inside = kernel_source_bytes(pf, inside=True)      # the probe sees W where it is in the kernels
    assert inside["step"] > 1.15 * plain["step"] and inside["sweep"] > 1.15 * plain["sweep"]    # measured 1.33, 1.19


def test_no_outside_filter_without_a_filter_or_for_the_expanded_system(robot):
    kw = dict(robot.SMALL, design_elements=5)
    assert step_kernels.outside_filter(assemble(robot.build(**kw).model)) is None
    s = assemble(robot.build(**kw, filter_radius=0.15).model)
    assert step_kernels.outside_filter(s.expanded()) is None      # every element in residual_rest: W stays
    d = np.linspace(0.02, 0.05, s.n_design)
    np.testing.assert_array_equal(step_kernels.filtered_design(s, d), s.model.design_map @ d)


@pytest.fixture(scope="module")
def filtered(robot):
    kw = dict(robot.SMALL, design_elements=5, wall_design=True, allowable=25e6)
    return robot.build(**kw, filter_radius=0.15)


def _gradients(pf, inside: bool, compile: bool, modes) -> dict:
    form = pf.formulation("eq22_stress")
    sim = Simulator(filtered_system(pf, inside), pf.time_grid(form.t_end), pf.rho_inf, pf.start, compile=compile)
    ev = ConstraintSensitivities(pf, "eq22_stress", sim, aggregation=Aggregation("ks", 50.0, every_step=True))
    d = pf.design0 * np.linspace(0.9, 1.1, pf.design0.size)
    X = ev.trajectory(d)
    out = {"X": np.asarray(X), "f": ev.values(d)}
    for mode in modes:
        if mode == "checkpointed":
            from casmbs.design import checkpointed_adjoint as cka, checkpointing as ck
            A = cka.CheckpointedAdjoint(sim, cka.stepwise_functional(ev), ck.CheckpointOptions("binomial", snapshots=3))
            out[mode] = A.gradient(A.forward(d))[1]
        elif mode == "forward_full":
            out[mode] = np.asarray(adjoint.forward_function(sim, ev.from_trajectory, coordinates="full")(X, d)[1])
        else:
            f = adjoint.adjoint_function(sim, ev.from_trajectory, coordinates="full" if mode == "full" else "auto",
                                         sweep="mapaccum" if mode == "full" else "compiled")
            out[mode] = np.asarray(f(X, d)[1])
    return out, ev, d


def _check(pf, compile: bool, modes) -> None:
    got, ev, d = _gradients(pf, False, compile, modes)
    want, _, _ = _gradients(pf, True, compile, modes)
    np.testing.assert_array_equal(got["X"], want["X"])
    np.testing.assert_array_equal(got["f"], want["f"])
    v = np.random.default_rng(2).uniform(-1.0, 1.0, d.size) * d
    fd = float(central_differences(lambda a: ev.values(d + (a[0] - 1.0) * v), np.array([1.0]), 1e-4)[0, 0])
    for mode in modes:
        assert rel(got[mode], want[mode]) <= ROUND_OFF_REL, mode
        assert float((got[mode] @ v)[0]) == pytest.approx(fd, rel=REL_FD), mode


def test_gradients_with_the_filter_outside_equal_inside(filtered):
    """The Newton step graph (uncompiled), the full-coordinate adjoint and forward recursions (the step
    Jacobian's design columns times W, ``Simulator.design_map``)."""
    _check(filtered, False, ("full", "forward_full"))


@pytest.mark.slow       # compiles the simulator, the sweep and the checkpointed sweep twice (1-2 min CPU)
def test_compiled_paths_with_the_filter_outside_equal_inside(filtered):
    _check(filtered, True, ("compiled", "checkpointed"))
