"""The planar robot's 3-D twin (issue 25, item 6): problems/robot_2dof.py rebuilt from 3-D beams in
the x-y plane, revolute joints about z and rotation drives about them, the same masses and gravity,
reproduces the planar trajectory (casmbs.fem.planar_twin, casmbs.fem.beam3d, casmbs.fem.assembly3d)."""
from __future__ import annotations

import numpy as np
import pytest

from casmbs.dynamics.simulate import Simulator, uniform_grid
from casmbs.errors import InputError
from casmbs.fem.assembly import assemble
from casmbs.fem.assembly3d import assemble3d
from casmbs.fem.model import Model
from casmbs.fem.planar_twin import spatial_twin
from conftest import empty_compile_cache

#: the SMALL robot with one design element per link (2 beams), its elbow driven relative to link 1
#: (a drive about the elbow's revolute axis; the default absolute drive of link 2 has no joint axis in 3-D)
TWIN = {"design_elements": 1, "hinge_a_drive": "elbow_motor"}
T_END = 0.02    # s, 10 steps of the SMALL h = 2 ms


def test_robot_twin_reproduces_the_planar_trajectory(robot):
    """Every node's x and y agree to 1e-8 of the tip's travel (measured: 4.7e-16 m, 2.7e-12 relative;
    0.05 s and 4 beams: 8.3e-15 m), and the twin never leaves the plane (|z| 1e-21 m)."""
    pb = robot.build(**robot.SMALL, **TWIN)
    grid = uniform_grid(pb.h, T_END)
    planar = Simulator(assemble(pb.model), grid, rho_inf=pb.rho_inf, start=pb.start, compile=False).run(pb.design0)
    twin_model = spatial_twin(pb.model)
    twin = Simulator(assemble3d(twin_model), grid, rho_inf=pb.rho_inf, start=pb.start, compile=False).run(pb.design0)
    tip = [n for n in pb.model.nodes if n.startswith("L2_")][-1]
    travel = np.hypot(*(planar.dof(f"{tip}.{c}") - planar.dof(f"{tip}.{c}")[0] for c in "xy")).max()
    assert travel > 1e-4                                     # the arm has moved
    gap = max(np.abs(planar.dof(f"{n}.{c}") - twin.dof(f"{n}.{c}")).max() for n in pb.model.nodes for c in "xy")
    assert gap < 1e-8 * travel, (gap, travel)
    assert max(np.abs(twin.dof(f"{n}.z")).max() for n in pb.model.nodes) < 1e-12


def test_twin_refuses_what_it_cannot_map():
    m = Model()
    m.add_node("A", 0, 0)
    m.add_point_mass("m", "A", 1.0, inertia=0.1)
    with pytest.raises(InputError, match="point mass 'm'.*rotary inertia"):
        spatial_twin(m)
    m = Model()
    m.add_node("A", 0, 0)
    m.add_node("B", 1, 0)
    m.add_point_mass("m", "B", 1.0)
    m.distance("A", "B", 1.0, "rod")
    with pytest.raises(InputError, match="joint 'rod'.*Distance"):
        spatial_twin(m)


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    yield from empty_compile_cache(tmp_path_factory, "-O0")


@pytest.mark.slow
def test_twin_chord_run_starts_from_the_initial_state(robot, cache):
    """The twin's chord run starts from the static equilibrium and accelerations solved on its compiled
    kernels (Simulator._chord_initial_state), initial_state's (the CasADi VM's) to round-off, and runs from it
    as from that (measured on the full robot, 0.2 s: 1.1e-16 m in the static q, 1.4e-14 m over the run)."""
    pb = robot.build(**robot.SMALL, **TWIN)
    sim = Simulator(assemble3d(spatial_twin(pb.model)), uniform_grid(pb.h, T_END), rho_inf=pb.rho_inf,
                    start=pb.start, compile=True)
    assert sim.compiled, sim.compile_info.message
    d = np.asarray(pb.design0, dtype=float)
    F, kd = sim.force_scale(d), sim.kernel_design(d)
    x_vm, x_c = np.asarray(sim.initial_state(d)).ravel(), sim._chord_initial_state(d, F, kd)
    sl, n = sim.layout.slices(), sim.system.n_dof
    assert np.abs(x_vm[sl["q"]] - sim.system.q_ref).max() > 1e-6          # gravity has bent the arm
    assert np.abs(x_c[sl["q"]] - x_vm[sl["q"]]).max() < 1e-14
    assert np.abs(x_c[sl["mu"]] - x_vm[sl["mu"]]).max() < 1e-9 * np.abs(x_vm[sl["mu"]]).max()
    runs = [sim._chord.run(x, sim.t[1:], np.diff(sim.t), kd, F) for x in (x_vm, x_c)]
    assert runs[0][1] == runs[1][1] == 0
    assert np.abs(runs[0][0][:, :n] - runs[1][0][:, :n]).max() < 1e-12
    assert sim.run(d).stats["stepper"] == "chord"
