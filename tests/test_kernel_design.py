"""The step kernels' design derivative (casmbs/dynamics/step_kernels.py): each element kernel differentiates
its residual in its own section properties, and the sparse ``dprops/dd`` (:func:`props_partial`) carries the
design outside the kernel, so the kernels' code does not grow with the number of design variables.

* On the SMALL robot at 10 design elements per link with the walls designed (40 variables, the case of
  tests/kernel_design_case.py): the KS-aggregated Eq. (22) and stress constraints' gradients through the MX
  kernels (forward recursion and discrete adjoint, full and reduced coordinates) equal the previous
  implementation's (tests/data/kernel_design_reference.npz, written at f15470f with a dense (6, n_design)
  block per beam) to 1e-12 relative, and central differences of the simulated values. The reference was
  written again (``python tests/kernel_design_case.py tests/data/kernel_design_reference.npz``) when the static
  start's sensitivity was refined (casmbs.design.adjoint.initial_sensitivity): the values the same to the bit,
  the four gradients 5.0e-8 relative from f15470f's, which carried the unrefined QR's error in dq_0/dd (3.5e-7
  relative from LAPACK's pivoted LU refined once at this design, the refined solve 4.6e-12).
* The residual's partials ``r_w`` from the element kernels equal the expanded SX residual's Jacobian.
* The kernels' instruction counts are the same at 10 and at 40 design elements per link.
"""
from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from casmbs.design.sensitivities import central_differences
from casmbs.dynamics import genalpha, step_kernels
from casmbs.fem.assembly import assemble

import kernel_design_case as case

REFERENCE = Path(__file__).resolve().parent / "data" / "kernel_design_reference.npz"
#: against the previous implementation: the same equations, some sums in another order (measured: 0 for three
#: of the four, 2.6e-12 for the forward recursion in reduced coordinates, whose right-hand side is now summed
#: over the global partials instead of element by element)
REL_PREVIOUS = 1e-11
#: against the five-point central difference of the simulated aggregates (step 1e-4 of v), directional,
#: relative to |J| |v| (the derivative's size before its terms cancel; measured below 1e-7)
REL_FD = 1e-6


@pytest.fixture(scope="module")
def robot40():
    pb = case.problem(10)
    ev = case.evaluator(pb)
    return pb, ev, case.design(pb)


@pytest.fixture(scope="module")
def gradients(robot40):
    _, ev, d = robot40
    return case.gradients(ev, d)


def test_gradients_equal_the_previous_implementation(robot40, gradients):
    ref = np.load(REFERENCE)
    np.testing.assert_array_equal(ref["design"], robot40[2])
    for key, (f, J) in gradients.items():
        np.testing.assert_allclose(f, ref[f"{key}/f"], rtol=REL_PREVIOUS, atol=0, err_msg=key)
        scale = np.abs(ref[f"{key}/J"]).max()
        assert np.abs(J - ref[f"{key}/J"]).max() <= REL_PREVIOUS * scale, key


@pytest.mark.slow       # 5 more simulations; the equality with the previous implementation runs in CI
def test_gradients_equal_central_differences(robot40, gradients):
    _, ev, d = robot40
    v = np.random.default_rng(3).uniform(-0.3, 0.3, d.size) * d
    fd = central_differences(lambda a: ev.values(d + (a[0] - 1.0) * v), np.array([1.0]), 1e-4).ravel()
    for key, (_, J) in gradients.items():
        np.testing.assert_allclose(J @ v, fd, rtol=0, atol=REL_FD * (np.abs(J) @ np.abs(v)).max(), err_msg=key)
        assert np.all(np.abs(J @ v) > 1e-3 * np.abs(J) @ np.abs(v)), key      # no derivative is trivially 0


def test_residual_partials_equal_the_expanded_jacobian(robot40):
    pb, _, d = robot40
    s = assemble(pb.model)
    n = s.n_dof
    rng = np.random.default_rng(1)
    q, v, acc = s.q_ref + 1e-2 * rng.standard_normal(n), rng.standard_normal(n), rng.standard_normal(n)
    qs, vs, accs, ds = ca.SX.sym("q", n), ca.SX.sym("v", n), ca.SX.sym("acc", n), ca.SX.sym("d", s.n_design)
    ts = ca.SX.sym("t")
    r = s.residual(qs, vs, accs, ts, ds)
    expanded = ca.Function("rw", [qs, vs, accs, ts, ds], [ca.jacobian(r, ca.vertcat(qs, vs, accs, ts, ds))])
    want = np.asarray(expanded(q, v, acc, 0.05, d))
    got = np.asarray(step_kernels.residual_partials(s)(q, v, acc, 0.05, d)[1])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())
    # the design columns are not all zero (the test would pass trivially otherwise)
    assert np.abs(want[:, 3 * n + 1:]).max() > 1e-3 * np.abs(want).max()


def _element_kernel_sizes(design_elements: int) -> dict:
    """{name: SX instructions} of the element kernels that the step kernels and the sensitivity and adjoint
    partials call (the functions whose code would grow with the design if any did)."""
    s = assemble(case.problem(design_elements).model)
    outer = step_kernels.step_kernels(s, genalpha.parameters(0.5)) + [step_kernels.residual_partials(s),
                                                                      step_kernels.sensitivity_partials(s)]
    return {f.name(): f.n_instructions() for g in outer for f in g.find_functions()
            if f.class_name() == "SXFunction" and f.name().startswith(s.element + "_")}


def test_kernel_size_does_not_grow_with_the_design():
    """40 and 160 design variables (20 and 80 beams): the same element kernels, instruction for instruction
    (before, the design-derivative kernel took a dense (6, n_design) input: 16.9 k and 24.6 k instructions,
    and the step kernels' C was 1.1 and 7.2 MB; now 0.77 and 1.31 MB, the growth the mesh's sparsity)."""
    small, large = _element_kernel_sizes(10), _element_kernel_sizes(40)
    assert len(small) >= 4 and small == large


def test_sparse_consistent_acceleration_equals_the_symbolic_solve(robot40, monkeypatch):
    """casmbs/dynamics/consistent_start.py: the MX sparse LU of a large system equals the SX solve, and the
    static equilibrium by ``newton`` with the LU equals ``fast_newton``'s."""
    from casmbs.dynamics import consistent_start
    from casmbs.dynamics.simulate import Simulator

    pb, _, d = robot40
    s = assemble(pb.model)
    grid = pb.time_grid(0.01)
    sx = Simulator(s, grid, pb.rho_inf, "static", compile=False)
    monkeypatch.setattr(consistent_start, "SX_SOLVE_MAX", 0)
    lu = Simulator(s, grid, pb.rho_inf, "static", compile=False)
    x_sx, x_lu = np.asarray(sx.initial_state(d)).ravel(), np.asarray(lu.initial_state(d)).ravel()
    assert np.all(np.isfinite(x_lu))
    q = slice(0, s.n_dof)
    np.testing.assert_allclose(x_lu[q], x_sx[q], rtol=0, atol=1e-10 * np.abs(x_sx[q]).max())
    assert lu.initial_acceleration.class_name() == "MXFunction" != sx.initial_acceleration.class_name()
    q = s.q_ref + 1e-3 * np.cos(np.arange(s.n_dof))
    v = np.zeros(s.n_dof)
    for a, b in zip(sx.initial_acceleration(q, v, 0.0, d), lu.initial_acceleration(q, v, 0.0, d)):
        a, b = np.asarray(a), np.asarray(b)
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-10 * np.abs(a).max())
        assert np.abs(a).max() > 0
