"""Element groups; the 3-D beams on the element path (issue 25; casmbs.dynamics.step_kernels): each beam3d element
gathered from the global coordinates, one mapped kernel, scattered sparse, equals the reference
path with every element expanded in the model-level SX graph (``System.expanded()``): the step
kernels at a random state, the trajectories and the discrete-adjoint sensitivities, on the planar
robot's 3-D twin and on the spatial robot (SMALL variants, the CasADi VM)."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from casmbs.design.problem import load_problem_module
from casmbs.dynamics import genalpha, step_kernels
from casmbs.dynamics.simulate import Simulator, uniform_grid
from casmbs.fem.assembly3d import assemble3d
from casmbs.fem.planar_twin import spatial_twin

from conftest import ROOT

TRAJECTORY_RTOL = 1e-10
KERNEL_RTOL = 1e-12
T_TWIN = 0.02    # s, 10 steps of the robot's SMALL h


@pytest.fixture(scope="module")
def spatial_robot():
    mod = load_problem_module(str(ROOT / "problems" / "spatial_robot.py"))
    return mod.build(**mod.SMALL)


@pytest.fixture(scope="module")
def twin(robot):
    """(problem, System) of the SMALL robot's 3-D twin, one design element per link (2 beams)."""
    pb = robot.build(**robot.SMALL, design_elements=1, hinge_a_drive="elbow_motor")
    return pb, assemble3d(spatial_twin(pb.model))


def _random_point(system, seed):
    rng = np.random.default_rng(seed)
    n, m = system.n_dof, system.n_con
    z = np.concatenate([system.q_ref + 1e-2 * rng.normal(size=n), 1e-3 * rng.normal(size=m)])
    par = np.concatenate([system.q_ref, 0.3 * rng.normal(size=3 * n), [0.01, 2e-3],
                          0.04 + 0.01 * rng.random(system.n_design)])
    return z, par, rng


def _kernels_equal_the_expanded_ones(kernels, system, seed):
    """R (both kernels), R_z (both) and R_par (one random direction) of the element path ``kernels[0]``
    against the expanded ones ``kernels[1]`` at a random state."""
    z, par, rng = _random_point(system, seed)
    dz, dpar = rng.normal(size=z.size), rng.normal(size=par.size)
    out = []
    for G, Jz, Jg in kernels:
        Jzv, R = (np.asarray(a) for a in Jz(z, par))
        Jzz, Jpp = (np.asarray(a) for a in Jg(z, par, 0))
        out.append([np.asarray(G(z, par)), R, Jzv, Jzz @ dz, Jpp @ dpar])
    assert np.abs(out[1][3]).max() > 0 and np.abs(out[1][4]).max() > 0
    for got, want in zip(*out):
        np.testing.assert_allclose(got, want, rtol=0, atol=KERNEL_RTOL * np.abs(want).max())


def _simulators(system, pb, grid, **kw):
    return [Simulator(s, grid, rho_inf=pb.rho_inf, start=pb.start, compile=False, **kw)
            for s in (system, system.expanded())]


def _kernels(sim):
    return [*sim._kernels, sim.step_jacobian]


def test_twin_kernels_and_trajectory_equal_the_expanded_path(twin):
    """The planar robot's 3-D twin (2 beams, 10 steps): kernels at a random state to 1e-12, the
    trajectory to 1e-10 of its largest coordinate."""
    pb, system = twin
    assert [g.element for g in system.element_groups()] == ["beam3d"] and system.expanded().element_groups() == ()
    sims = _simulators(system, pb, uniform_grid(pb.h, T_TWIN), stepper="newton")
    _kernels_equal_the_expanded_ones([_kernels(s) for s in sims], system, 5)
    fast, ref = (s.run(pb.design0) for s in sims)
    assert fast.stats["path"] == ref.stats["path"] == "fast"
    scale = np.abs(ref.q).max()
    assert np.abs(ref.q[-1] - ref.q[0]).max() > 1e-4 * scale      # the arm has moved
    np.testing.assert_allclose(fast.q, ref.q, rtol=0, atol=TRAJECTORY_RTOL * scale)


@pytest.mark.slow
def test_spatial_robot_step_kernels_equal_the_expanded_residual(spatial_robot):
    """The spatial robot (4 beams, a rigid turret, 2 design variables): 16 s on a loaded machine;
    the twin's test covers the same path in the default suite."""
    system = assemble3d(spatial_robot.model)
    p = genalpha.parameters(0.5)
    _kernels_equal_the_expanded_ones([step_kernels.step_kernels(s, p) for s in (system, system.expanded())],
                                     system, 7)


@pytest.mark.slow
def test_spatial_robot_trajectory_and_adjoint_equal_the_expanded_path(spatial_robot):
    """The trajectory and the discrete-adjoint eq22 Jacobian (the adjoint sweep's element tangents):
    50 s on a loaded machine."""
    from casmbs.design.sensitivities import ConstraintSensitivities

    pb = spatial_robot
    system = assemble3d(pb.model)
    sims = _simulators(system, pb, pb.time_grid(pb.formulation("eq22").t_end))
    d = np.array([0.045, 0.035])
    fast, ref = (s.run(d) for s in sims)
    scale = np.abs(ref.q).max()
    np.testing.assert_allclose(fast.q, ref.q, rtol=0, atol=TRAJECTORY_RTOL * scale)
    J = [ConstraintSensitivities(pb, "eq22", sim=s).jacobian(d, "discrete_adjoint") for s in sims]
    assert np.abs(J[1]).min() > 1e-4
    np.testing.assert_allclose(J[0], J[1], rtol=0, atol=TRAJECTORY_RTOL * np.abs(J[1]).max())


def test_several_element_groups_add_up(twin):
    """The twin's beams split into one group per beam (two kernels' worth of gathers and scatters)
    give the step kernels of the single beams group: the groups are summed, each with its own dof
    table, props(d) and geometry (the place of a further element kind)."""
    import dataclasses

    from casmbs.fem.system import ElementGroup

    _, system = twin
    (beams,) = system.element_groups()
    assert beams.size == 2
    d = ca.SX.sym("d", system.n_design)
    split = tuple(ElementGroup(f"beam {e}", beams.element, beams.dofs[[e]],
                               ca.Function(f"props_{e}", [d], [beams.props(d)[:, e]]), beams.geometry[:, [e]],
                               beams.gravity) for e in range(beams.size))
    p = genalpha.parameters(0.5)
    kernels = [step_kernels.step_kernels(s, p) for s in (dataclasses.replace(system, groups=split), system)]
    _kernels_equal_the_expanded_ones(kernels, system, 11)


def test_lagrangian_hessian_of_the_expanded_system_counts_each_beam_once():
    """``System.expanded()`` holds the beams in ``residual_rest``: the Hessian of ``mu^T r`` is the
    system's, not twice its beams' part (a planar cantilever of 2 beams, the element Hessians)."""
    from casmbs.fem.assembly import assemble
    from casmbs.fem.residual_hessian import lagrangian_hessian

    from conftest import cantilever_model

    system = assemble(cantilever_model(2, tip_mass=1.0))
    n, nd = system.n_dof, system.n_design
    x = ca.SX.sym("x", 3 * n + nd)
    q, v, acc, d = x[:n], x[n:2 * n], x[2 * n:3 * n], x[3 * n:]
    rng = np.random.default_rng(2)
    mu = ca.DM(rng.normal(size=n))
    H = [ca.Function("H", [x], [lagrangian_hessian(s, x, q, v, acc, 0.1, d, mu)]) for s in (system, system.expanded())]
    point = np.concatenate([system.q_ref + 1e-2 * rng.normal(size=n), rng.normal(size=2 * n), [0.05]])
    want = np.asarray(H[0](point))
    assert np.abs(want).max() > 0
    np.testing.assert_allclose(np.asarray(H[1](point)), want, rtol=0, atol=1e-12 * np.abs(want).max())


def test_beam3d_residual_in_one_sweep_equals_the_sum_of_its_forces_and_is_smaller(monkeypatch):
    """``beam3d_residual`` (one reverse sweep, casmbs.fem.beam3d.step_residual) against
    ``f_ine + f_int - f_ext`` of ``beam3d_forces`` at random states, some with local rotations on the
    series side of the log and exp maps, to 1e-12 of the largest force; and the step kernel it gives
    (f_e, K_e) below 0.85 of the one from the forces (measured 0.12 M against 0.16 M)."""
    from casmbs.fem import beam3d

    fns = beam3d.functions()
    rng = np.random.default_rng(4)
    for k in range(6):
        scale = 1e-5 if k % 2 else 0.3          # small: both local rotations below the series switch
        p1 = beam3d.quaternion_z(0.2) + scale * rng.normal(size=4)
        p2 = beam3d.quaternion_z(0.2) + scale * rng.normal(size=4)
        x2 = np.array([0.3, 0.0, 0.0]) @ beam3d.rotation_matrix(beam3d.quaternion_z(0.2)).T
        q = np.concatenate([[0.1, 0.2, 0.0], p1, x2 + [0.1, 0.2, 0.0] + scale * rng.normal(size=3), p2])
        geometry = beam3d.reference_geometry([0, 0, 0], [0.3, 0, 0], [1, 0, 0, 0], [1, 0, 0, 0], [0, 1, 0])
        props = np.concatenate([[7e7, 3e3, 4e3, 4e3, 1e-7, 1e-7, 2.5, 1e-3, 5e-4, 5e-4], [0.3]])
        v, acc, g = rng.normal(size=14), rng.normal(size=14), np.array([0.0, -9.81, 1.0])
        fi, fa, fe = (np.asarray(a).ravel() for a in fns["forces"](q, v, acc, props, geometry, g))
        want = fa + fi - fe
        got = np.asarray(fns["residual"](q, v, acc, props, geometry, g)).ravel()
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())
    size = {}
    for flag in (True, False):
        monkeypatch.setattr(step_kernels, "ELEMENT_RESIDUAL", flag)
        size[flag] = step_kernels.element_kernels("beam3d")["rj"].n_instructions()
    assert size[True] < 0.85 * size[False], size


def test_expanded_system_with_continua_counts_each_element_once():
    """``System.expanded()`` of a model with continuum bodies (problems/robot_topology.py SMALL, 8 x 2
    Q4 beside the beams) holds the continua in ``residual_rest`` too: its residual partials and the
    Lagrangian Hessian equal the element path's, not twice the continuum's part."""
    from casmbs.fem.assembly import assemble
    from casmbs.fem.residual_hessian import lagrangian_hessian

    mod = load_problem_module(str(ROOT / "problems" / "robot_topology.py"))
    system = assemble(mod.build(**mod.SMALL).model)
    n, nd = system.n_dof, system.n_design
    rng = np.random.default_rng(5)
    q, v, acc = system.q_ref + 1e-3 * rng.normal(size=n), rng.normal(size=n), rng.normal(size=n)
    d = rng.uniform(0.3, 0.9, nd)
    got, want = (step_kernels.residual_partials(s)(q, v, acc, 0.05, d) for s in (system.expanded(), system))
    for a, b in zip(got, want):
        a, b = np.asarray(ca.densify(a)), np.asarray(ca.densify(b))
        assert np.abs(b).max() > 0
        np.testing.assert_allclose(a, b, rtol=0, atol=KERNEL_RTOL * np.abs(b).max())
    x = ca.SX.sym("x", n)
    mu = ca.DM(rng.normal(size=n))
    H = [ca.Function("H", [x], [lagrangian_hessian(s, x, x, ca.DM(v), ca.DM(acc), 0.05, ca.DM(d), mu)])(q)
         for s in (system.expanded(), system)]
    H = [np.asarray(ca.densify(h)) for h in H]
    np.testing.assert_allclose(H[0], H[1], rtol=0, atol=KERNEL_RTOL * np.abs(H[1]).max())


def test_beam3d_step_kernel_takes_its_residual_from_the_tangent_sweep():
    """``beam3d_step -> (f_e, K_e)``: ``f_e`` is the nominal value of the sweep that gives ``K_e`` (one
    substitution), so it costs under 10 % of ``beam3d_step_r`` on top of ``K_e`` alone (measured 0.3 k of
    5.7 k; the whole residual again when ``f_e`` was built apart); and it equals ``beam3d_step_r``."""
    ek = step_kernels.element_kernels("beam3d")
    rj, r = ek["rj"], ek["r"]
    x = rj.sx_in()
    k_only = ca.Function("K_only", x, [rj.call(x)[1]])
    extra = rj.n_instructions() - k_only.n_instructions()
    assert extra < 0.1 * r.n_instructions(), (extra, r.n_instructions())
    rng = np.random.default_rng(6)
    args = [rng.normal(size=rj.size_in(i)) for i in range(rj.n_in())]
    want = np.asarray(r(*args[:6]))
    np.testing.assert_allclose(np.asarray(rj(*args)[0]), want, rtol=0, atol=1e-13 * np.abs(want).max())


def test_beam3d_kernels_are_small():
    """Instructions of beam3d's kernels (SX, built once per process), each below a bound about 5 % over its
    measured count: the residual 5.37 k (5.69 k with the rotary points' Omega_d by a forward sweep; 8.0 k with
    the translational inertia at 4 Gauss points, the rotary W^T y by Jacobians and a rotation matrix per use),
    the step kernel (f_e, K_e) 106 k (118 k; 166 k), the partials (f_q, f_v, f_acc, f_props) 137 k (149 k; 292 k
    as four Jacobians of the former residual) and the sensitivity kernel 137 k (150 k; 299 k)."""
    ek = step_kernels.element_kernels("beam3d")
    sizes = {"residual": ek["r"].n_instructions(), "step": ek["rj"].n_instructions(),
             "partials": step_kernels.element_partials_kernel("beam3d").n_instructions(),
             "sensitivity": step_kernels.element_sensitivity_kernel("beam3d").n_instructions()}
    bounds = {"residual": 5_640, "step": 111_600, "partials": 143_400, "sensitivity": 144_200}
    assert all(sizes[k] < bounds[k] for k in bounds), sizes


def test_beam3d_sensitivity_kernel_equals_the_step_and_partials_kernels():
    """``beam3d_sens -> (K, f_v, f_acc, f_props)`` (one Jacobian in all inputs, K combined from its
    columns) against the Newton kernel's K (a sweep along (dq, c_v dq, c_a dq)) and the partials kernel,
    at a random state, to 1e-12 of each block's largest entry."""
    rng = np.random.default_rng(9)
    sens, part, rj = (step_kernels.element_sensitivity_kernel("beam3d"), step_kernels.element_partials_kernel("beam3d"),
                      step_kernels.element_kernels("beam3d")["rj"])
    geometry = np.r_[1.0, 0, 0, 0, 1.0, 0, 0, 0]
    q = np.r_[0, 0, 0, 1.0, 0, 0, 0, 0.3, 0, 0, 1.0, 0, 0, 0] + 0.05 * rng.normal(size=14)
    props = np.r_[7e7, 3e3, 4e3, 4e3, 1e-7, 1e-7, 2.5, 1e-3, 5e-4, 5e-4, 0.3]
    args = [q, rng.normal(size=14), rng.normal(size=14), props, geometry, np.r_[0.0, 0.0, -9.81]]
    cv, cacc = 7.0, 3.0e4
    got = [np.asarray(x) for x in sens(*args, cv, cacc)]
    f_q, f_v, f_acc, f_props = (np.asarray(x) for x in part(*args))
    want = [np.asarray(rj(*args, cv, cacc)[1]), f_v, f_acc, f_props]
    np.testing.assert_allclose(want[0], f_q + cv * f_v + cacc * f_acc, rtol=0, atol=KERNEL_RTOL * np.abs(want[0]).max())
    for a, b in zip(got, want):
        np.testing.assert_allclose(a, b, rtol=0, atol=KERNEL_RTOL * np.abs(b).max())


def test_full_coordinate_adjoint_step_is_assembled_from_the_element_partials(twin):
    """The full-coordinate adjoint step (casmbs.design.adjoint, the spatial systems' path: their
    constraints are nonlinear) calls the element partials kernel once per step and neither the
    rootfinder's Jacobian ``jac_ga_step_G`` (whose R_par it never needs whole) nor the Newton kernel
    ``beam3d_step`` (whose residual and tangent that Jacobian evaluated beside the partials)."""
    from casmbs.design import adjoint

    pb, system = twin
    sim = Simulator(system, uniform_grid(pb.h, T_TWIN), rho_inf=pb.rho_inf, start=pb.start, compile=False)
    names = {f.name() for f in adjoint.adjoint_step(sim, None, 2).find_functions()}
    assert "beam3d_step_jac" in names, names
    assert not names & {"jac_ga_step_G", "beam3d_step"}, names


def test_full_coordinate_adjoint_takes_every_seed_in_one_sweep_while_it_fits(twin):
    """casmbs.design.adjoint.seed_block: in full coordinates all the values in one backward sweep (each sweep
    evaluates every step's element partials again) while their stored adjoints fit in FULL_SWEEP_BYTES, else
    blocks of SEED_BLOCK; reduced coordinates keep SEED_BLOCK."""
    from casmbs.design import adjoint

    pb, system = twin
    sim = Simulator(system, uniform_grid(pb.h, T_TWIN), rho_inf=pb.rho_inf, start=pb.start, compile=False)
    per_seed = 8.0 * sim.layout.size * (len(sim.t) - 1)
    assert adjoint.seed_block(sim, None, 51) == 51
    fits = int(adjoint.FULL_SWEEP_BYTES // per_seed)
    assert adjoint.seed_block(sim, None, fits) == fits
    assert adjoint.seed_block(sim, None, fits + 1) == adjoint.SEED_BLOCK
    assert adjoint.seed_block(sim, object(), 51) == adjoint.SEED_BLOCK


def test_adjoint_seeds_are_the_functionals_sparse_jacobian(spatial_robot):
    """casmbs.design.adjoint._seeds on the spatial robot's eq22 values (SMALL): the seeds of each step, step-
    major, equal the dense reverse products of every value (to 1e-15 of the largest) and hold only the
    nonzeros of the values' Jacobian (each value reads its instant's coordinates only)."""
    from casmbs.design import adjoint
    from casmbs.design.sensitivities import ConstraintSensitivities

    ev = ConstraintSensitivities(spatial_robot, "eq22")
    sim, F = ev.sim, ev.from_trajectory
    nf, n1 = F.size1_out(0), len(sim.t)
    d = np.asarray(spatial_robot.design0, float)
    X, Xs, ds = ev.trajectory(d), ca.MX.sym("X", sim.layout.size, n1), ca.MX.sym("d", d.size)
    f, G, G_d = adjoint._seeds(sim, F, Xs, ds, nf + 1)              # one zero seed as padding
    got = ca.Function("seeds", [Xs, ds], [G, G_d])
    rev = F.reverse(nf + 1)
    aX, ad = rev(Xs, ds, f, ca.horzcat(ca.DM.eye(nf), ca.DM(nf, 1)))
    perm = [j * n1 + k for k in range(n1) for j in range(nf + 1)]
    want = ca.Function("dense", [Xs, ds], [aX[:, perm], ad])
    (g, gd), (w, wd) = ([np.asarray(ca.densify(a)) for a in fn(X, d)] for fn in (got, want))
    assert np.abs(w).max() > 0
    np.testing.assert_allclose(g, w, rtol=0, atol=1e-15 * np.abs(w).max())
    np.testing.assert_allclose(gd, wd, rtol=0, atol=1e-15 * max(np.abs(wd).max(), 1.0))
    assert got.sparsity_out(0).nnz() < 0.01 * G.numel()
