"""Floating-frame (FFR) bodies: the linear element against beam2d, closed-form statics and invariants,
the kinetic energy against quadrature, energy conservation, the FFR robot against the nonlinear-FE robot,
and the bad-input errors (casmbs/fem/ffr.py, modal_reduction.py, frame2d.py)."""
from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from casmbs.design.problem import load_problem_module
from casmbs.design.responses import measure_history, simulator_for
from casmbs.dynamics.simulate import Simulator
from casmbs.errors import InputError
from casmbs.fem import beam2d, frame2d, modal_reduction
from casmbs.fem.assembly import assemble
from casmbs.fem.ffr import FFRBody, body_mesh, kinetic_energy
from casmbs.fem.model import Beam, Model
from casmbs.fem.sections import Material, TubeSection

from conftest import ROOT

ALU = Material(72e9, 0.3, 2700.0)
D = 0.03                       # m, tube outer diameter of the test bodies
L = 0.6                        # m


def _props(section, d=D):
    return section.properties(d)


def _body(n_el=6, modes=4, reduction="craig-bampton", interface_tip=True, tip_mass=1.0, angle=0.0,
          section=None, name="b"):
    section = section or TubeSection(ALU, 0.1)
    c, s = math.cos(angle), math.sin(angle)
    nodes = tuple((f"n{i}", L * i / n_el * c, L * i / n_el * s, angle) for i in range(n_el + 1))
    els = tuple(Beam(f"e{i}", f"n{i}", f"n{i + 1}", section, diameter=D) for i in range(n_el))
    interface = ("n0", f"n{n_el}") if interface_tip else ("n0",)
    masses = ((f"n{n_el}", tip_mass, 0.0),) if tip_mass else ()
    return FFRBody(name, nodes, els, interface, modes, reduction, masses)


@pytest.mark.parametrize("shear", [None, 0.53])
def test_frame_element_is_beam2d_tangent_and_mass(shear):
    """K of frame2d (rotated to an inclined element) is beam2d's stiffness at the reference, M its mass."""
    section = TubeSection(ALU, 0.1, shear)
    p = _props(section)
    Le, alpha = 0.3, 0.7
    q0 = np.array([0.1, -0.2, alpha, 0.1 + Le * math.cos(alpha), -0.2 + Le * math.sin(alpha), alpha])
    props = [p["EA"], p["EI"], p["c_shear"], p["rhoA"], p["rhoI"], Le]
    ef = beam2d.functions()
    q = ca.SX.sym("q", 6)
    K_nl = np.asarray(ca.Function("K", [q], [ca.hessian(ef["energy"](q, props, [0, 0]), q)[0]])(q0))
    M_nl = np.asarray(ef["mass"](q0, props, [0, 0]))
    T = frame2d.transformation(alpha)
    K_lin = T.T @ np.asarray(ca.evalf(frame2d.local_stiffness(p["EA"], p["EI"], p["c_shear"], Le))) @ T
    M_A, M_I = frame2d.mass_parts(Le)
    M_lin = T.T @ (p["rhoA"] * M_A + p["rhoI"] * M_I) @ T
    # measured: 3e-16 of the largest entry (round-off)
    assert np.abs(K_lin - K_nl).max() <= 1e-10 * np.abs(K_nl).max()
    assert np.abs(M_lin - M_nl).max() <= 1e-12 * np.abs(M_nl).max()


def _cantilever(body, load=None, gravity=(0.0, 0.0)):
    m = Model(gravity=gravity)
    m.add_ffr_body(body)
    m.pin_ground("n0")
    m.prescribe_rotation("n0", lambda t: body.nodes[0][3] + 0 * t)
    if load is not None:
        m.add_force(body.node_names[-1], load)
    return m


def _static(model):
    s = assemble(model)
    q, _ = Simulator(s, [0.0, 1e-3], start="static", compile=False).static_equilibrium([])
    return ca.DM(q), model.coordinates(ca.DM(q))


@pytest.mark.parametrize("angle", [0.0, 0.9])
def test_cantilever_tip_load_closed_form(angle):
    """A tip force normal to an FFR cantilever (a load on a virtual node): P L^3/(3 EI), P L^2/(2 EI)."""
    P = 50.0
    body = _body(n_el=3, modes=2, tip_mass=0.0, angle=angle)
    n = (-math.sin(angle), math.cos(angle))
    _, X = _static(_cantilever(body, (P * n[0], P * n[1])))
    EI = TubeSection(ALU, 0.1).properties(D)["EI"]
    tip = np.array([float(v) for v in X("n3")])
    w = (tip[0] - L * math.cos(angle)) * n[0] + (tip[1] - L * math.sin(angle)) * n[1]
    # linear FFR: exact to round-off (the tip's static mode; Hermite elements are exact for a tip load)
    assert w == pytest.approx(P * L**3 / (3 * EI), rel=1e-9)
    assert tip[2] - angle == pytest.approx(P * L**2 / (2 * EI), rel=1e-9)


def test_modal_reduction_converges_to_the_static_mode():
    """With reduction='modal' (no static mode) the tip deflection converges to the closed form as modes grow."""
    P, EI = 50.0, TubeSection(ALU, 0.1).properties(D)["EI"]
    errors = []
    for k in (1, 3, 9, 18):
        body = _body(n_el=6, modes=k, reduction="modal", tip_mass=0.0, interface_tip=False)
        _, X = _static(_cantilever(body, (0.0, P)))
        errors.append(abs(float(X("n6")[1]) / (P * L**3 / (3 * EI)) - 1))
    # measured: 2.9e-2, 1.4e-3, 8.0e-5 and 5e-15 with all 18 modes (the full linear model)
    assert errors[0] > errors[1] > errors[2] > errors[3]
    assert errors[2] < 1e-4 and errors[3] < 1e-12


def test_rigid_invariants_closed_form():
    """m, S0 and I0 of a uniform tube with a tip mass: closed forms of the rigid body about its root."""
    section = TubeSection(ALU, 0.1)
    body = _body(tip_mass=1.5)
    basis = _model_basis(body)
    p = section.properties(D)
    inv = modal_reduction.invariants(body_mesh(body), basis, [p] * 6)
    assert float(inv["m"]) == pytest.approx(p["rhoA"] * L + 1.5, rel=1e-13)
    assert np.asarray(ca.evalf(inv["S0"])).ravel() == pytest.approx([p["rhoA"] * L**2 / 2 + 1.5 * L, 0.0], abs=1e-13)
    assert float(inv["I0"]) == pytest.approx(p["rhoA"] * L**3 / 3 + p["rhoI"] * L + 1.5 * L**2, rel=1e-12)


def _model_basis(body):
    m = Model()
    m.add_ffr_body(body)
    return m.ffr_basis(body)


def test_kinetic_energy_equals_quadrature_of_the_velocity_field():
    """T of the invariants equals int rhoA |r'|^2/2 + rhoI phi'^2/2 by Gauss quadrature (+ the tip mass)."""
    section = TubeSection(ALU, 0.1)
    body = _body(n_el=4, modes=3, angle=0.4, tip_mass=1.5)
    basis = _model_basis(body)
    mesh = body_mesh(body)
    p = section.properties(D)
    inv = modal_reduction.invariants(mesh, basis, [p] * 4)
    rng = np.random.default_rng(3)
    nq = basis.Phi.shape[1]
    pv, pd = rng.normal(size=3 + nq) * 0.3, rng.normal(size=3 + nq)
    T_inv = float(ca.evalf(kinetic_energy(inv, ca.DM(pv), ca.DM(pd))))

    def rot(a):
        return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])

    A, Ap = rot(pv[2]), rot(pv[2]) @ np.array([[0.0, -1.0], [1.0, 0.0]])
    U, Ud = basis.Phi @ pv[3:], basis.Phi @ pd[3:]
    T_q = 0.0
    for k, (ia, ib, Le, alpha) in enumerate(mesh.elements):
        dofs = mesh.element_dofs(k)
        for xi, w in zip(frame2d.GAUSS_XI, frame2d.GAUSS_W):
            N_t, N_r = frame2d.body_shapes(float(xi), Le, alpha)
            u = mesh.u0[ia] + xi * (mesh.u0[ib] - mesh.u0[ia]) + N_t @ U[dofs]
            r_dot = pd[:2] + Ap @ u * pd[2] + A @ N_t @ Ud[dofs]
            T_q += 0.5 * w * Le * (p["rhoA"] * r_dot @ r_dot + p["rhoI"] * (pd[2] + N_r @ Ud[dofs]) ** 2)
    i = 4
    u = mesh.u0[i] + U[3 * i:3 * i + 2]
    r_dot = pd[:2] + Ap @ u * pd[2] + A @ Ud[3 * i:3 * i + 2]
    T_q += 0.5 * 1.5 * r_dot @ r_dot
    assert T_inv == pytest.approx(T_q, rel=1e-12)


def test_free_pendulum_conserves_energy():
    """An FFR pendulum (pinned, free to swing under gravity) at rho_inf = 1: T + V_g + U constant."""
    body = _body(n_el=4, modes=3, tip_mass=1.0)
    m = Model(gravity=(0.0, -9.81))
    m.add_ffr_body(body)
    m.pin_ground("n0")
    s = assemble(m)
    t = np.arange(0, 0.3 + 1e-12, 1e-3)
    traj = Simulator(s, t, rho_inf=1.0, start="reference", compile=False).run([])
    basis = m.ffr_basis(body)
    p = TubeSection(ALU, 0.1).properties(D)
    inv = modal_reduction.invariants(body_mesh(body), basis, [p] * 4)
    pp, vv = ca.SX.sym("p", s.n_dof), ca.SX.sym("v", s.n_dof)
    from casmbs.fem.ffr import gravity_potential
    E = kinetic_energy(inv, pp, vv) + gravity_potential(inv, pp, ca.DM([0.0, -9.81])) \
        + 0.5 * ca.dot(pp[3:], inv["Kff"] @ pp[3:])
    f = ca.Function("E", [pp, vv], [E])
    energy = np.array([float(f(q, v)) for q, v in zip(traj.q, traj.v)])
    swing = energy[0] - float(ca.Function("V", [pp], [gravity_potential(inv, pp, ca.DM([0.0, -9.81]))])(traj.q[-1]))
    assert abs(traj.q[-1, 2]) > 0.5                   # it swings (rad)
    # measured: 4e-5 of the energy exchanged (generalized-alpha at rho_inf = 1, h = 1 ms)
    assert np.abs(energy - energy[0]).max() < 1e-3 * abs(swing)


def test_ffr_robot_matches_the_nonlinear_robot_small():
    """Eq. (22) measure of the FFR robot (2 modes per link) within 1 % of the nonlinear-FE robot, SMALL, at the
    paper's Table 1 EQSL design (the basis computed there)."""
    ffr = load_problem_module(str(ROOT / "problems" / "robot_ffr.py"))
    nl = load_problem_module(str(ROOT / "problems" / "robot_2dof.py"))
    design_mm = [45.40, 32.76, 37.99, 26.83]
    small = dict(ffr.SMALL)
    pf = ffr.build(**small, basis_mm=tuple(design_mm))
    pn = nl.build(**{k: v for k, v in small.items() if k != "modes"})
    d = np.array(design_mm) * 1e-3
    cf = measure_history(pf, "eq22", simulator_for(pf, "eq22").run(d))
    cn = measure_history(pn, "eq22", simulator_for(pn, "eq22").run(d))
    # measured: 0.12 % of the maximum (0.9826 mm against 0.9834 mm)
    assert np.abs(cf - cn).max() < 0.01 * cn.max()


@pytest.mark.parametrize("change, message", [
    (dict(interface=()), "has no interface node"),
    (dict(modes=20), "inner dofs"),
    (dict(reduction="modal", modes=2), "fewer than"),
    (dict(reduction="modal", modes=19), "only 18 dofs"),
    (dict(interface=("n0", "nX")), "interface node 'nX'"),
    (dict(reduction="guyan"), "reduction must be one of"),
])
def test_bad_bodies_name_the_body(change, message):
    import dataclasses

    body = dataclasses.replace(_body(), **change)
    with pytest.raises(InputError, match=f"FFR body 'b'.*{message}"):
        Model().add_ffr_body(body)


def test_basis_and_virtual_node_errors():
    section = TubeSection(ALU, 0.1)
    body = _body()
    els = tuple(Beam(e.name, e.node1, e.node2, section, design="d") for e in body.elements)
    import dataclasses

    m = Model()
    m.add_design_variable("d")
    m.add_ffr_body(dataclasses.replace(body, elements=els))
    m.pin_ground("n0")
    with pytest.raises(InputError, match="FFR body 'b': basis must give design variable 'd'"):
        m.validate()
    m3 = _cantilever(_body())
    m3.hinge("n3", "n0", "mid hinge")
    with pytest.raises(InputError, match="FFR body 'b': joint 'mid hinge' attaches at node 'n3', which is not one of "
                                         "its interface nodes"):
        m3.validate()
    m2 = _cantilever(_body())
    m2.add_point_mass("extra", "n3", 1.0)
    with pytest.raises(InputError, match="point mass 'extra': node 'n3' is a virtual node"):
        m2.validate()


class _Hooks:
    def __init__(self):
        self.history = []

    def record(self, entry):
        self.history.append(entry)

    def progress(self, message):
        pass


def test_kpa_esl_reproduces_the_simulation_and_converges_small():
    """eqsl-ffr (Kang-Park-Arora ESLs on the FFR robot, SMALL, 0.1 s): at each cycle's own design the static
    problem reproduces the simulated measure to round-off; the cycle stops by Eq. (19) on a feasible design."""
    from casmbs.methods import get_method

    ffr = load_problem_module(str(ROOT / "problems" / "robot_ffr.py"))
    problem = ffr.build(**{**ffr.SMALL, "eq22_t_end": 0.1, "eq23_t_end": 0.1})
    res = get_method("eqsl-ffr")(problem, "eq22", problem.design0, {"kkt": "off"}, _Hooks())
    assert res.success and res.status == "converged"
    # measured: residuals 1e-13 (mm, scaled rows), measure error 0 (it is the same function at z = q_f)
    for c in res.extra["cycles"]:
        assert c["reproduction_residual_max"] < 1e-9
        assert c["reproduction_measure_max_error_mm"] < 1e-9
    assert res.extra["cycles"][-1]["max_constraint_mm"] <= 1.0 * (1 + 1e-3)
    assert res.mass_kg < 0.75 * res.history[0]["mass_kg"]          # far below the 50 mm start (2.29 kg)


def test_kpa_esl_refuses_a_model_with_beams():
    from casmbs.methods.eqsl_ffr import build

    nl = load_problem_module(str(ROOT / "problems" / "robot_2dof.py"))
    with pytest.raises(InputError, match="eqsl-ffr: problem 'robot_2dof' has no FFR bodies"):
        build(nl.build(**nl.SMALL), "eq22")


def test_modal_stress_recovery_matches_the_nonlinear_beams():
    """sigma from the modal coordinates (ffr.stress_function) along the SMALL robot's motion at the paper's
    Table 1 EQSL design, against casmbs.design.stress on the nonlinear-FE robot at the same mesh."""
    from casmbs.design.stress import stress_function as fe_stress
    from casmbs.fem.ffr import stress_function

    ffr = load_problem_module(str(ROOT / "problems" / "robot_ffr.py"))
    nl = load_problem_module(str(ROOT / "problems" / "robot_2dof.py"))
    design_mm = [45.40, 32.76, 37.99, 26.83]
    small = {k: v for k, v in ffr.SMALL.items() if k not in ("modes", "n_sub")}
    pf = ffr.build(**small, n_sub=1, modes=3, basis_mm=tuple(design_mm))
    pn = nl.build(**small, n_sub=1)
    d = np.array(design_mm) * 1e-3
    tf, tn = simulator_for(pf, "eq22").run(d), simulator_for(pn, "eq22").run(d)
    sn = fe_stress(assemble(pn.model))
    m = pf.model
    sig_f = []
    for b in m.ffr_bodies:
        ds = ca.SX.sym("d", 4)
        f = stress_function(b, m.ffr_basis(b), m.ffr_props(b, ds), ds)
        sig_f.append(np.array([np.concatenate([np.asarray(f(q[m.ffr_dofs(b)[3:]], d)[k]).ravel() for k in (3, 4)])
                               for q in tf.q]))
    # FE beams in model order L1_e0, L1_e1, L2_e0, L2_e1; FFR: link 1 (e0, e1), link 2 (e0, e1), sigma_1 then sigma_2
    sig_f = np.hstack([np.hstack([s[:, :2], s[:, 2:]]) for s in sig_f])
    sig_n = np.array([np.concatenate([np.asarray(sn(q, d)[k]).ravel()[j:j + 2] for j in (0, 2) for k in (3, 4)])
                      for q in tn.q])
    # measured: 0.30 % of the largest stress (9.5 MPa); the difference is the FFR's linear kinematics
    assert np.abs(sig_f - sig_n).max() < 0.01 * np.abs(sig_n).max()


def test_fixed_basis_sensitivities_equal_finite_differences():
    """With the fixed basis, the forward sensitivities of the Eq. (22) values of the FFR robot (SMALL) equal
    central differences of the same model: the reduced invariants are exact expressions of the design."""
    from casmbs.design.sensitivities import evaluator

    ffr = load_problem_module(str(ROOT / "problems" / "robot_ffr.py"))
    problem = ffr.build(**{**ffr.SMALL, "eq22_t_end": 0.1, "eq23_t_end": 0.1})
    ev = evaluator(problem, "eq22")
    d = np.array([45.4, 32.76, 37.99, 26.83]) * 1e-3
    c, J = ev.values_and_jacobian(d, "forward")
    h = 1e-6
    J_fd = np.column_stack([(ev.values_and_jacobian(d + h * e, "forward")[0] -
                             ev.values_and_jacobian(d - h * e, "forward")[0]) / (2 * h) for e in np.eye(4)])
    # measured: 3.3e-8 of the largest entry (the differences' truncation and round-off)
    assert np.abs(J - J_fd).max() < 1e-5 * np.abs(J).max()


def test_ffr_body_beside_nonlinear_beams_and_a_rigid_body():
    """One Model: 3 nonlinear beams (0.6 m) welded to an FFR body (0.6 m) carrying a tip force on a virtual node,
    and a massless rigid body: the static tip deflection of the 1.2 m cantilever, P L^3/(3 EI)."""
    section = TubeSection(ALU, 0.1)
    m = Model(gravity=(0.0, 0.0))
    for i in range(4):
        m.add_node(f"a{i}", 0.2 * i, 0.0, 0.0)
    for i in range(3):
        m.add_beam(f"b{i}", f"a{i}", f"a{i + 1}", section, diameter=D)
    nodes = tuple((f"f{i}", L + L * i / 3, 0.0, 0.0) for i in range(4))
    els = tuple(Beam(f"fe{i}", f"f{i}", f"f{i + 1}", section, diameter=D) for i in range(3))
    m.add_ffr_body(FFRBody("ffr", nodes, els, ("f0", "f3"), modes=2))
    m.add_rigid_body("hub", "a0", 0.0, 0.0)
    m.pin_ground("a0")
    m.prescribe_rotation("a0", lambda t: 0 * t)
    m.weld("a3", "f0")
    P = 2.0                              # N: small, so that the nonlinear beams stay linear to 1e-6
    m.add_force("f3", (0.0, P))
    _, X = _static(m)
    EI = section.properties(D)["EI"]
    # measured: -3.0e-7 relative (the nonlinear beams' geometric effects at this load)
    assert float(X("f3")[1]) == pytest.approx(P * (2 * L) ** 3 / (3 * EI), rel=1e-5)


@pytest.mark.parametrize("shear, reduction", [(None, "craig-bampton"), (0.53, "modal")])
def test_parametric_forces_one_graph_for_every_basis(shear, reduction):
    """The invariants as an input (kappa, computed from (d, beta)): the same graphs (same serialization, so one
    compile) for the bases of two designs, and the forces of each equal those with the basis baked in as
    constants."""
    from casmbs.fem import ffr
    section = TubeSection(ALU, 0.1, shear)
    body = _body(n_el=4, modes=3, reduction=reduction, section=section)
    mesh = body_mesh(body)
    d = ca.SX.sym("d", 1)
    props_sym = [section.evaluate({"d": d[0]}) for _ in body.elements]
    rng = np.random.default_rng(3)
    graphs = []
    for dia in (0.03, 0.045):
        num = [{k: float(v) for k, v in section.evaluate({"d": dia}).items()}] * len(body.elements)
        K, M = modal_reduction.full_matrices(mesh, num)
        basis = modal_reduction.reduction_basis(mesh, K, M, reduction, 3)
        baked = ffr.forces_function(body, basis, props_sym, d)
        par = ffr.forces_function(body, basis, props_sym, d, parametric=True)
        kappa_of = ffr.kernel_parameters_function(body, basis, props_sym, d)
        graphs.append((par.serialize(), kappa_of.serialize()))
        beta = ffr.basis_parameters(body, basis, props_sym)
        nq = basis.Phi.shape[1]
        state = [rng.normal(size=3 + nq) * 1e-2, rng.normal(size=3 + nq), rng.normal(size=3 + nq)]
        for a, b in zip(baked(*state, [0.04], [0, -9.81]), par(*state, [0, -9.81], kappa_of([0.04], beta))):
            a, b = np.asarray(a).ravel(), np.asarray(b).ravel()
            # measured: ~1e-15 of the largest force (round-off)
            assert np.allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(a).max())
    assert graphs[0] == graphs[1]


def test_parametric_forces_do_not_recompute_the_invariants():
    """The FFR robot's link-1 force kernel at 10 modes per link: the invariants are an input, so the kernel holds
    only the equations of motion (5682 SX instructions; 11047 when it recomputed them from (d, beta), 6856 of
    them the invariants, docs/ffr.md); the bound is the pre-hoisting count less the invariants' share."""
    from casmbs.fem import ffr
    problem = load_problem_module(str(ROOT / "problems" / "robot_ffr.py")).build(
        modes=10, basis_mm=(45.4, 32.76, 37.99, 26.83))
    model = problem.model
    body = model.ffr_bodies[0]
    d = ca.SX.sym("d", len(model.design_names))
    F = ffr.forces_function(body, model.ffr_basis(body), model.ffr_props(body, d), d, parametric=True)
    assert "d" not in F.name_in()
    assert F.n_instructions() < 11047 - 4000


def test_one_compile_serves_every_basis(tmp_path, monkeypatch):
    """The FFR robot's step kernels take the bases' numbers as an input: after one compile, the basis of another
    design loads the same library from the cache (no compile), and its run equals the uncompiled run of that
    basis, which differs from the first basis's run (the input is used)."""
    monkeypatch.setenv("CASMBS_CACHE", str(tmp_path))
    ffr = load_problem_module(str(ROOT / "problems" / "robot_ffr.py"))
    small = {**ffr.SMALL, "eq22_t_end": 0.1, "eq23_t_end": 0.1}
    d = np.array([45.4, 32.76, 37.99, 26.83]) * 1e-3
    runs = {}
    for basis in ((50.0,) * 4, (45.4, 32.76, 37.99, 26.83)):
        problem = ffr.build(**small, basis_mm=basis)
        system = assemble(problem.model)
        grid = problem.time_grid(0.1)
        sim = Simulator(system, grid, problem.rho_inf, problem.start, compile=True)
        runs[basis] = (sim.compile_info, sim.run(d).q,
                       Simulator(system, grid, problem.rho_inf, problem.start, compile=False).run(d).q)
    (info_a, qa, _), (info_b, qb, qb_vm) = runs.values()
    assert info_a.compiled and not info_a.cache_hit
    assert info_b.compiled and info_b.cache_hit and info_b.library == info_a.library
    # measured: 1e-15 m (round-off) between the compiled and the VM run of the second basis, 1e-5 m between bases
    assert np.abs(qb - qb_vm).max() < 1e-10
    assert np.abs(qb - qa).max() > 1e-7


@pytest.mark.parametrize("shear, reduction", [(None, "craig-bampton"), (0.53, "modal")])
def test_basis_derivative_nelson_equals_central_differences(shear, reduction):
    """The design derivative of the basis (static modes by linear solves, normal modes by Nelson's method) and of
    the basis parameters with the basis following the design equal central differences of the recomputed basis."""
    from casmbs.fem import ffr
    section = TubeSection(ALU, 0.1, shear)
    body = _body(n_el=5, modes=3, reduction=reduction, section=section)
    mesh = body_mesh(body)
    d = ca.SX.sym("d", 1)
    props_sym = [section.evaluate({"d": d[0]}) for _ in body.elements]

    def basis_at(x):
        num = [{k: float(v) for k, v in section.evaluate({"d": x}).items()}] * len(body.elements)
        return modal_reduction.reduction_basis(mesh, *modal_reduction.full_matrices(mesh, num), reduction, 3)

    x, h = 0.035, 1e-6
    beta, B = ffr.basis_parameter_jacobian(body, props_sym, d, [x])
    assert np.allclose(beta, ffr.basis_parameters(body, basis_at(x), props_sym), rtol=0, atol=1e-12 * np.abs(beta).max())
    B_fd = (ffr.basis_parameters(body, basis_at(x + h), props_sym)
            - ffr.basis_parameters(body, basis_at(x - h), props_sym)) / (2 * h)
    # measured: 1.6e-9 of the largest entry (1.6e-7 with h = 1e-5: the differences' h^2 truncation)
    assert np.abs(B[:, 0] - B_fd).max() < 1e-7 * np.abs(B_fd).max()
    assert np.abs(B_fd).max() > 0


def test_sensitivities_with_the_basis_following_the_design():
    """Forward sensitivities of the FFR robot's Eq. (22) values (SMALL, short horizon) with the basis following
    the design (Nelson's method through the reduction) equal central differences of the response whose basis is
    recomputed at each design; the fixed basis's sensitivities do not."""
    from casmbs.design.sensitivities import ConstraintSensitivities
    from casmbs.fem.assembly import ffr_parameter_jacobian

    ffr = load_problem_module(str(ROOT / "problems" / "robot_ffr.py"))
    problem = ffr.build(**{**ffr.SMALL, "eq22_t_end": 0.06, "eq23_t_end": 0.06})
    d = np.array([45.4, 32.76, 37.99, 26.83]) * 1e-3

    def evaluate(x, follow=True):
        problem.model.set_ffr_basis(x)
        sim = simulator_for(problem, "eq22")
        if follow:
            sim.basis_jacobian = ffr_parameter_jacobian(problem.model, x)
        return ConstraintSensitivities(problem, "eq22", sim).values_and_jacobian(x, "forward")

    J, J_fixed = evaluate(d)[1][:, 0], evaluate(d, follow=False)[1][:, 0]
    h = 1e-6 * np.eye(4)[0]
    J_fd = (evaluate(d + h, False)[0] - evaluate(d - h, False)[0]) / 2e-6
    scale = np.abs(J_fd).max()
    # measured: 1.8e-8 following, 8.3e-5 fixed (t_end 0.1 s, all 4 columns: 2.7e-8 and 1.65e-3)
    assert np.abs(J - J_fd).max() < 1e-6 * scale
    assert np.abs(J_fixed - J_fd).max() > 2e-5 * scale


def test_kpa_esl_certificate_options_are_checked_before_any_simulation():
    """eqsl-ffr takes polish=on and polish.<name> like the nonlinear-FE EQSL: the nested options of the polish
    without it, or a nested option the polish refuses, are errors before any simulation."""
    from casmbs.methods import get_method

    ffr = load_problem_module(str(ROOT / "problems" / "robot_ffr.py"))
    problem = ffr.build(**{**ffr.SMALL, "eq22_t_end": 0.1, "eq23_t_end": 0.1})
    hooks = _Hooks()
    with pytest.raises(InputError, match=r"eqsl-ffr options \['polish.max_iter'\]: only with polish=on"):
        get_method("eqsl-ffr")(problem, "eq22", problem.design0, {"polish.max_iter": "3"}, hooks)
    with pytest.raises(InputError, match="polish of problem 'robot_ffr', formulation 'eq22': .*no_such_option"):
        get_method("eqsl-ffr")(problem, "eq22", problem.design0, {"polish": "on", "polish.no_such_option": "1"}, hooks)
    assert hooks.history == []


def test_kpa_esl_certificate_polishes_to_a_kkt_point_small():
    """polish=on: the nested method from the eqsl-ffr design, the mass gap in extra['certificate']."""
    from casmbs.methods import get_method

    ffr = load_problem_module(str(ROOT / "problems" / "robot_ffr.py"))
    problem = ffr.build(**{**ffr.SMALL, "eq22_t_end": 0.1, "eq23_t_end": 0.1})
    res = get_method("eqsl-ffr")(problem, "eq22", problem.design0, {"kkt": "off", "polish": "on"}, _Hooks())
    cert = res.extra["certificate"]
    assert res.success and cert["success"], cert["message"]
    assert cert["eqsl_mass_kg"] == pytest.approx(res.mass_kg)
    assert cert["mass_gap_rel"] == pytest.approx((res.mass_kg - cert["polished_mass_kg"]) / cert["polished_mass_kg"])
    assert abs(cert["mass_gap_rel"]) < 0.05 and cert["polished_max_constraint_mm"] <= 1.0 * (1 + 1e-3)
