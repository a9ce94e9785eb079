"""The start's sensitivity ds_0/dd from the element kernels (casmbs.design.start_partials) against the SX
construction of casmbs.design.adjoint.initial_sensitivity (itself checked against CasADi's derivative of
the simulator's initial state, tests/test_adjoint.py): the same matrices, so the same numbers to round-off.

The kernel construction is taken for large systems (above KERNEL_MIN = 200 unknowns); here it is forced
on small ones (KERNEL_MIN = 0): the SMALL robot with 16 variables (diameter and wall of 4 elements per
link, a static start) and a cantilever swung from rest by a prescribed root rotation (non-zero consistent
accelerations at the start, which depend on the design).
"""
from __future__ import annotations

import numpy as np
import pytest

from casmbs.design import adjoint, start_partials
from casmbs.dynamics.simulate import Simulator, uniform_grid
from casmbs.fem.assembly import assemble


def _both(sim, monkeypatch, *args, from_state: bool = False):
    """(SX construction, kernel construction) of ds_0/dd at ``args``."""
    monkeypatch.setattr(start_partials, "KERNEL_MIN", 10**9)
    assert not start_partials.applies(sim)
    sx = np.asarray(adjoint.initial_sensitivity(sim, from_state=from_state)(*args))
    monkeypatch.setattr(start_partials, "KERNEL_MIN", 0)
    assert start_partials.applies(sim)
    kernels = np.asarray(adjoint.initial_sensitivity(sim, from_state=from_state)(*args))
    return sx, kernels


def _rel(a, b, rows):
    return np.max(np.abs(a[rows] - b[rows])) / np.max(np.abs(b[rows]))


def test_robot_wall_design_start_sensitivity(robot, monkeypatch):
    pb = robot.build(**robot.SMALL, design_elements=4, wall_design=True)
    sim = Simulator(assemble(pb.model), uniform_grid(2e-3, 0.01), pb.rho_inf, pb.start, compile=False)
    d = pb.design0 * np.linspace(0.9, 1.1, pb.design0.size)
    x0 = np.asarray(sim.initial_state(d)).ravel()
    sl = sim.layout.slices()
    for from_state, args in ((False, (d,)), (True, (d, x0))):
        sx, kernels = _both(sim, monkeypatch, *args, from_state=from_state)
        assert sx.shape == (sim.layout.size, 16)
        assert np.max(np.abs(sx[sl["q"]])) > 1e-3           # the static deflection depends on the design
        # cond(R_s,z) ~ 1e10 (0.3 m beams of 1e9 N/m against the joints' unit rows): the two sparse QRs of
        # the same matrix (equal to 1e-16 relative) differ by 1.6e-7 relative in dq_0/dd, each 3.5e-7 from
        # central differences of the static solution
        assert _rel(kernels, sx, sl["q"]) <= 1e-6
        assert _rel(kernels, sx, sl["mu"]) <= 1e-9
        assert np.max(np.abs(kernels[sl["acc"]] - sx[sl["acc"]])) <= 1e-5   # both ~0 at static equilibrium


def test_swung_cantilever_start_accelerations(cantilever, monkeypatch):
    model = cantilever(6, root_rotation=lambda t: 20.0 * t**2)
    sim = Simulator(assemble(model), uniform_grid(1e-3, 0.004), 0.8, "reference", compile=False)
    d = np.array([0.03])
    sx, kernels = _both(sim, monkeypatch, d)
    sl = sim.layout.slices()
    assert np.max(np.abs(sx[sl["acc"]])) > 1.0               # m/s^2 per m: the start's accelerations move
    assert _rel(kernels, sx, sl["acc"]) <= 1e-10
    assert _rel(kernels, sx, sl["mu"]) <= 1e-10


@pytest.mark.parametrize("start", ["static", "reference"])
def test_transposed_product_equals_the_matrix(robot, monkeypatch, start):
    """(ds_0/dd)^T lam by two transposed solves equals the whole matrix (from_state) times lam."""
    pb = robot.build(**robot.SMALL, design_elements=4, wall_design=True)
    sim = Simulator(assemble(pb.model), uniform_grid(2e-3, 0.01), pb.rho_inf, start, compile=False)
    d = pb.design0 * np.linspace(0.9, 1.1, pb.design0.size)
    x0 = np.asarray(sim.initial_state(d)).ravel()
    lam = np.random.default_rng(1).standard_normal((sim.layout.size, 3))
    monkeypatch.setattr(start_partials, "KERNEL_MIN", 0)
    S0 = np.asarray(adjoint.initial_sensitivity(sim, from_state=True)(d, x0))
    full = S0.T @ lam
    product = np.asarray(start_partials.initial_sensitivity_transposed(sim, 3)(d, x0, lam))
    assert product.shape == (16, 3)
    assert np.max(np.abs(full)) > 0
    # the whole matrix's accelerations are a cancellation of stiffness-sized terms (F_q S_q + F_d, 1e-3
    # relative between two sparse QRs); the transposed product leaves those terms out: 1.6e-5 relative apart
    assert np.max(np.abs(product - full)) <= 1e-4 * np.max(np.abs(full))


def test_gradients_through_the_transposed_start(robot, monkeypatch):
    """The KS gradient of Eq. (22) over every step (SMALL robot) with the kernel start and its transposed
    product (stored trajectory, compiled sweep; checkpointed) equals the SX start's (measured 1.1e-9) and
    central differences as closely as it does (1.6e-9)."""
    from casmbs import codegen
    from casmbs.design import checkpointed_adjoint as cka, checkpointing as ck
    from casmbs.design.aggregation import Aggregation
    from casmbs.design.sensitivities import ConstraintSensitivities, central_differences
    if codegen.compiler() is None or codegen.env_compile_option() is False:
        pytest.skip("the compiled adjoint sweep needs a C compiler (none found, or CASMBS_COMPILE=0)")
    pb = robot.build(**robot.SMALL)
    sim = Simulator(assemble(pb.model), pb.time_grid(pb.formulation("eq22").t_end), pb.rho_inf, pb.start,
                    compile=False)
    ev = ConstraintSensitivities(pb, "eq22", sim=sim, aggregation=Aggregation("ks", 50.0, every_step=True))
    d = pb.design0
    X = sim.packed(d)
    monkeypatch.setattr(start_partials, "KERNEL_MIN", 10**9)
    J_sx = np.asarray(adjoint.adjoint_function(sim, ev.from_trajectory, sweep="compiled")(X, d)[1])
    monkeypatch.setattr(start_partials, "KERNEL_MIN", 0)
    J_k = np.asarray(adjoint.adjoint_function(sim, ev.from_trajectory, sweep="compiled")(X, d)[1])
    A = cka.CheckpointedAdjoint(sim, cka.stepwise_functional(ev), ck.CheckpointOptions("binomial", snapshots=3))
    assert A._S0T is not None
    J_ck = np.asarray(A.gradient(A.forward(d))[1])
    J_cd = central_differences(lambda x: np.asarray(ev.from_trajectory(sim.packed(x), x)).ravel(), d, 1e-4)
    assert _rel(J_k, J_sx, slice(None)) <= 1e-8
    assert _rel(J_ck, J_sx, slice(None)) <= 1e-8
    assert _rel(J_k, J_cd, slice(None)) <= 1e-8 and _rel(J_sx, J_cd, slice(None)) <= 1e-8


def test_large_system_takes_the_kernels(cantilever):
    """Above KERNEL_MIN unknowns (a 70-beam cantilever: 216) the kernel construction is the default."""
    from types import SimpleNamespace
    for n_el, large in ((70, True), (6, False)):
        system = assemble(cantilever(n_el))
        assert (system.n_dof + system.n_con > start_partials.KERNEL_MIN) is large
        assert start_partials.applies(SimpleNamespace(system=system)) is large


def test_fine_mesh_start_sensitivity_against_a_pivoted_lu(robot):
    """Issue 26: at 50 design elements per link (306 dofs, the kernel construction by default) cond(R_s,z) is
    about 1e13; CasADi's sparse QR left dq_0/dd 6.8e-5 relative from a pivoted LU of the same matrices (LAPACK,
    here), the refined sparse LU 1.3e-9. Both the whole ds_0/dd and the transposed product (its static part:
    a seed on q only, ``(ds_0/dd)^T lam = S_q^T l_q``), and dq_0/dd against central differences of the static
    solution (h = 1e-3 of the design, which leave 5e-6: their truncation and the solution's round-off)."""
    import casadi as ca
    pb = robot.build(**robot.SMALL, design_elements=50, wall_design=True)
    sim = Simulator(assemble(pb.model), uniform_grid(2e-3, 0.004), pb.rho_inf, pb.start, compile=False)
    assert start_partials.applies(sim)
    n, m = sim.system.n_dof, sim.system.n_con
    d = pb.design0
    v = np.random.default_rng(3).choice([-1.0, 1.0], d.size) * d
    x0 = np.asarray(sim.initial_state(d)).ravel()
    static_jac, _ = start_partials.start_jacobians(sim)
    Rz, Rd = (np.asarray(ca.densify(a)) for a in static_jac(np.concatenate([x0[:n], np.zeros(m)]), d))
    Sq_lu = -np.linalg.solve(Rz, Rd @ v)[:n]
    Sq = np.asarray(adjoint.initial_sensitivity(sim, from_state=True)(d, x0))[:n] @ v
    assert np.max(np.abs(Sq - Sq_lu)) <= 1e-8 * np.max(np.abs(Sq_lu))
    lam = np.zeros((sim.layout.size, 1))
    lam[:n, 0] = np.random.default_rng(4).standard_normal(n)
    product = np.asarray(start_partials.initial_sensitivity_transposed(sim, 1)(d, x0, lam)).ravel()
    expected = -Rd.T @ np.linalg.solve(Rz.T, np.concatenate([lam[:n, 0], np.zeros(m)]))
    assert np.max(np.abs(product - expected)) <= 1e-8 * np.max(np.abs(expected))
    h = 1e-3
    q0 = lambda x: np.asarray(sim.initial_state(x)).ravel()[:n]  # noqa: E731
    central = (q0(d + h * v) - q0(d - h * v)) / (2 * h)
    assert np.max(np.abs(Sq - central)) <= 2e-5 * np.max(np.abs(central))
