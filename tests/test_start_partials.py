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


@pytest.mark.parametrize("n_el", [70])
def test_large_system_takes_the_kernels(cantilever, n_el):
    """Above KERNEL_MIN unknowns the kernel construction is the default."""
    sim = Simulator(assemble(cantilever(n_el)), uniform_grid(1e-3, 0.002), 0.8, "reference", compile=False)
    assert sim.system.n_dof + sim.system.n_con > start_partials.KERNEL_MIN
    assert start_partials.applies(sim)
