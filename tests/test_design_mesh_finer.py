"""A design mesh finer than the beams (casmbs.design.subelements, problems/robot_2dof.py ``design_per_element``).

The map ``C = S W`` is checked against the product of the mean over each beam's design elements and the
hat filter's own matrix (:mod:`casmbs.design.filters`); K = 1 against today's problem (the same design map,
values and gradients, bit for bit); K = 3 on the SMALL robot: a design constant on each beam gives the
coarse problem's values, the simulator's kernels are the coarse mesh's (the same generated C), the
gradients with the map outside the kernels equal those with it inside (the system's own functions) to
round-off, and both equal central differences.
"""
from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest
import scipy.sparse as sp

from casmbs.design import adjoint
from casmbs.design.aggregation import Aggregation
from casmbs.design.filters import uniform_arc_filter
from casmbs.design.sensitivities import ConstraintSensitivities, central_differences
from casmbs.design.subelements import subelement_map, subelement_mass_gap
from casmbs.dynamics import step_kernels
from casmbs.dynamics.simulate import Simulator
from casmbs.errors import InputError
from casmbs.fem.assembly import assemble

#: the map outside against inside the kernels: the same equations summed in another order (measured below
#: 1e-15 relative for the adjoint, 1e-13 for the forward recursion, as tests/test_filter_kernels.py)
ROUND_OFF_REL = 1e-12
#: J v against the central difference along v (step 1e-4): the forward runs' increment tolerance (measured 1e-9)
REL_FD = 1e-7


def rel(a, b) -> float:
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / np.max(np.abs(np.asarray(b))))


@pytest.mark.parametrize("n, K, r", [(3, 3, 0.25), (5, 4, 0.1), (4, 1, 0.2), (6, 3, 0.02), (20, 10, 0.05)])
def test_map_is_the_mean_of_the_filtered_design_elements(n, K, r):
    C = subelement_map("m", n, K, 0.6, r)
    W = uniform_arc_filter("m", n * K, 0.6, r).matrix()
    S = sp.kron(sp.identity(n), np.full((1, K), 1.0 / K))
    assert C.shape == (n, n * K)
    assert abs(C - S @ W).max() <= 1e-15             # measured 0 to 5.6e-17
    np.testing.assert_allclose(np.asarray(C.sum(axis=1)).ravel(), 1.0, rtol=1e-14)
    assert C.min() >= 0.0


def test_mass_gap_is_the_within_element_covariance():
    rng = np.random.default_rng(1)
    n, K = 4, 3
    d, t = rng.uniform(0.02, 0.06, n * K), rng.uniform(0.001, 0.009, n * K)
    A = np.pi * t * (d - t)
    de, te = d.reshape(n, K), t.reshape(n, K)
    cov = ((te - te.mean(1, keepdims=True)) * (de - de.mean(1, keepdims=True))).mean(1)
    var = te.var(axis=1)
    want = -np.pi * np.sum(cov - var) / A.reshape(n, K).mean(1).sum()
    assert subelement_mass_gap(d, t, n, K) == pytest.approx(want, rel=1e-12)
    assert subelement_mass_gap(np.repeat(de.mean(1), K), np.repeat(te.mean(1), K), n, K) == pytest.approx(0, abs=1e-15)


@pytest.mark.parametrize("overrides, option", [
    ({"design_per_element": 0}, "design_per_element"), ({"design_per_element": 2.5}, "design_per_element"),
    ({"design_per_element": True}, "design_per_element"), ({"design_per_element": "x"}, "design_per_element"),
    ({"design_per_element": 3, "filter_radius": 0.0}, "filter_radius"),
    ({"design_per_element": 3, "filter_radius": 0.3}, "filter_radius"),      # = the beam length 0.6 / 2
    ({"design_per_element": 3, "filter_radius": 0.35, "n_sub": 2}, "design_per_element"),
])
def test_bad_design_mesh_options_name_themselves(robot, overrides, option):
    with pytest.raises(InputError, match=f"option '{option}'"):
        robot.build(**{"design_elements": 2, **overrides})


def _gradients(pb, inside: bool, modes=("full", "forward_full")) -> dict:
    s = assemble(pb.model)
    if inside:
        s._outside_filter = None            # outside_filter's cache: None keeps the map in the kernels
    form = pb.formulation("eq22_stress")
    sim = Simulator(s, pb.time_grid(form.t_end), pb.rho_inf, pb.start, compile=False)
    ev = ConstraintSensitivities(pb, "eq22_stress", sim, aggregation=Aggregation("ks", 50.0, every_step=True))
    d = pb.design0 * np.linspace(0.9, 1.1, pb.design0.size)
    X = ev.trajectory(d)
    out = {"X": np.asarray(X), "f": ev.values(d)}
    for mode in modes:
        if mode == "forward_full":
            out[mode] = np.asarray(adjoint.forward_function(sim, ev.from_trajectory, coordinates="full")(X, d)[1])
        else:
            out[mode] = np.asarray(adjoint.adjoint_function(sim, ev.from_trajectory, coordinates="full",
                                                            sweep="mapaccum")(X, d)[1])
    return out, ev, d, sim


KW = {"design_elements": 3, "wall_design": True, "allowable": 25e6}


def test_one_design_element_per_beam_is_todays_problem(robot):
    kw = dict(robot.SMALL, **KW, filter_radius=0.25)
    today, same = robot.build(**kw), robot.build(**kw, design_per_element=1)
    assert same.design_names == today.design_names
    assert abs(same.model.design_map - today.model.design_map).max() == 0.0
    got, want = _gradients(same, False, ("full",))[0], _gradients(today, False, ("full",))[0]
    for key in ("X", "f", "full"):
        np.testing.assert_array_equal(got[key], want[key])


@pytest.fixture(scope="module")
def fine(robot):
    return robot.build(**robot.SMALL, **KW, design_per_element=3, filter_radius=0.25)


def test_the_kernels_are_the_coarse_meshs(robot, fine):
    coarse = robot.build(**robot.SMALL, **KW, filter_radius=0.25)      # 12 variables, the same 6 beams
    assert len(fine.design_names) == 3 * len(coarse.design_names) == 36
    sf, sc = assemble(fine.model), assemble(coarse.model)
    assert step_kernels.kernel_slots(sf).tolist() == list(range(0, 36, 3))
    assert step_kernels.kernel_slots(sc) is None and step_kernels.outside_filter(sc) is not None

    def source(s):
        sim = Simulator(s, fine.time_grid(0.01), fine.rho_inf, fine.start, compile=False)
        cg = ca.CodeGenerator("probe")
        for f in sim._kernels + [sim.step_jacobian]:
            cg.add(f)
        return cg.dump()

    assert source(sf) == source(sc)


def test_a_design_constant_on_each_beam_gives_the_coarse_problem(robot, fine):
    plain = robot.build(**robot.SMALL, **KW)         # no filter: each beam its own two variables
    # a uniform design: the filter keeps it and each beam's mean is the value
    d, dc = (np.concatenate([np.full(n, 0.04), np.full(n, 0.004)]) for n in (18, 6))
    ev = lambda pb: ConstraintSensitivities(  # noqa: E731
        pb, "eq22_stress", Simulator(assemble(pb.model), pb.time_grid(0.2), pb.rho_inf, pb.start, compile=False))
    # the filtered uniform value is 0.04 to one ulp, and the Newton steps converge to their tolerance from
    # there: measured 2.0e-12 relative
    assert rel(ev(fine).values(d), ev(plain).values(dc)) <= 1e-10
    assert float(assemble(fine.model).structural_mass(d)) == pytest.approx(
        float(assemble(plain.model).structural_mass(dc)), rel=1e-14)


def test_physical_design_is_what_each_beam_sees(fine):
    d = fine.design0 * np.linspace(0.8, 1.2, fine.design0.size)
    C = fine.model.design_map[::3]                      # the slots' rows: every third variable here
    np.testing.assert_allclose(fine.physical_design(d), np.repeat(C @ d, 3), rtol=1e-15)


def test_gradients_of_three_design_elements_per_beam(fine):
    got, ev, d, _ = _gradients(fine, False)
    want, _, _, _ = _gradients(fine, True)
    assert got["full"].shape == (1, 36)
    np.testing.assert_array_equal(got["f"], want["f"])
    v = np.random.default_rng(2).uniform(-1.0, 1.0, d.size) * d
    fd = float(central_differences(lambda a: ev.values(d + (a[0] - 1.0) * v), np.array([1.0]), 1e-4)[0, 0])
    for mode in ("full", "forward_full"):
        assert rel(got[mode], want[mode]) <= ROUND_OFF_REL, mode
        assert float((got[mode] @ v)[0]) == pytest.approx(fd, rel=REL_FD), mode


@pytest.mark.slow       # compiles the simulator, the sweep and the checkpointed sweep (1-2 min CPU)
def test_compiled_and_checkpointed_gradients_of_three_design_elements_per_beam(fine):
    from casmbs.design import checkpointed_adjoint as cka, checkpointing as ck

    form = fine.formulation("eq22_stress")
    sim = Simulator(assemble(fine.model), fine.time_grid(form.t_end), fine.rho_inf, fine.start, compile=True)
    ev = ConstraintSensitivities(fine, "eq22_stress", sim, aggregation=Aggregation("ks", 50.0, every_step=True))
    d = fine.design0 * np.linspace(0.9, 1.1, fine.design0.size)
    X = ev.trajectory(d)
    compiled = np.asarray(adjoint.adjoint_function(sim, ev.from_trajectory, sweep="compiled")(X, d)[1])
    A = cka.CheckpointedAdjoint(sim, cka.stepwise_functional(ev), ck.CheckpointOptions("binomial", snapshots=3))
    checkpointed = A.gradient(A.forward(d))[1]
    want = _gradients(fine, True, ("full",))[0]["full"]
    assert rel(compiled, want) <= 1e-9 and rel(checkpointed, want) <= 1e-9


# --- MMA's filtered approximations at K > 1: the map of DesignProblem.filter_matrix (no comb of period K) ---

def _member_functions(pb, K: int, allowed: float = 1.0):
    """A tube member's mass and two flexibility constraints plus a wall ratio per beam, functions of the beams'
    values ``C x`` only (``x = d / design0``): (f, grad f, g, jac g). Stands in for the robot's simulation
    (whose SMALL optimum sits on the box, where every map gives the same design) with an interior optimum.
    ``allowed``: each link's flexibility bound relative to the uniform 50 mm x 5 mm tube's."""
    D, n = pb.design0, pb.design0.size
    slots = np.arange(0, n, K)
    Cs = sp.csr_matrix(pb.section_map()[slots] @ sp.diags(D))
    nb, ne = slots.size // 2, slots.size // 4
    s = (np.arange(ne) + 0.5) * 0.6 / ne
    c = np.tile((0.6 - s) ** 2, 2) / (allowed * np.sum((0.6 - s) ** 2))
    I0 = np.pi / 64 * (0.05**4 - 0.04**4)
    link = np.kron(np.eye(2), np.ones(ne))

    def split(x):
        p = Cs @ x
        return p[:nb], p[nb:]

    def I(d, t):
        return np.pi / 64 * (d**4 - (d - 2 * t) ** 4)

    def f(x):
        d, t = split(x)
        return float(np.sum(t * (d - t)) / (0.005 * 0.045 * nb))

    def gf(x):
        d, t = split(x)
        return Cs.T @ (np.concatenate([t, d - 2 * t]) / (0.005 * 0.045 * nb))

    def g(x):
        d, t = split(x)
        return np.concatenate([link @ (c * I0 / I(d, t)) - 1, d / (15 * t) - 1])

    def jg(x):
        d, t = split(x)
        w = -c * I0 / I(d, t) ** 2
        dId, dIt = np.pi / 16 * (d**3 - (d - 2 * t) ** 3), np.pi / 8 * (d - 2 * t) ** 3
        J = np.vstack([np.hstack([link * (w * dId), link * (w * dIt)]),
                       np.hstack([np.diag(1 / (15 * t)), np.diag(-d / (15 * t**2))])])
        return (Cs.T @ J.T).T

    return f, gf, g, jg


def test_approximation_map_sees_the_beams_and_is_invertible(robot):
    """filter_matrix(): the beams' rows (section_map) at the slots, at the other design elements their departure
    from the line through the slots' values (subelements.within_beam_rows); invertible, and a function of the
    beams' values has zero sensitivity (to round-off) in every component but the slots'."""
    import scipy.sparse.linalg as sla

    pb = robot.build(**robot.SMALL, **dict(KW, design_elements=6), design_per_element=3, filter_radius=0.15)
    M, C = pb.filter_matrix(), pb.section_map()
    n = M.shape[0]
    slots = np.arange(n) % 3 == 0
    assert abs(M[slots] - C[slots]).max() == 0.0
    x = np.random.default_rng(3).uniform(0.5, 1.5, n)
    want, ne = [], 6
    for xm in x.reshape(4, -1):                          # the links' diameters, then walls: 6 beams of 3 each
        for e in range(ne):
            for j in (1, 2):
                theta = j / 3 if e < ne - 1 else 0.0     # the last beam: the slot's value (no slot after it)
                want.append(xm[3 * e + j] - ((1 - theta) * xm[3 * e] + (theta * xm[3 * e + 3] if theta else 0.0)))
    np.testing.assert_allclose(np.asarray(M[~slots] @ x).ravel(), want, rtol=0, atol=1e-15)
    g = C[slots].T @ np.random.default_rng(4).uniform(-1, 1, slots.sum())          # dh/dx of some h(C x)
    gq = sla.splu(sp.csc_matrix(M.T)).solve(np.asarray(g).ravel())
    assert np.max(np.abs(gq[~slots])) <= 1e-12 * np.max(np.abs(gq))                  # measured 1e-16


def test_slots_off_the_design_mesh_name_their_member(robot, fine):
    import dataclasses

    from casmbs.design.problem import MemberDesignMesh
    f = fine.filters[0]
    bad = MemberDesignMesh(f.variables, f.variables[1::3], f.matrix, f.name)
    with pytest.raises(InputError, match=f"design mesh of member '{f.name}': the slots must be every K-th"):
        dataclasses.replace(fine, filters=(bad,) + fine.filters[1:])


def test_mma_through_either_map_reaches_the_same_optimum(robot):
    """MMA (filtered approximations through filter_matrix, in the nested driver's scaled variables) on a member
    seen through its beams' means (12 beams a link, K = 3, walls designed) reaches the optimum of the former
    map (identity rows off the slots) to MMA's tolerance (8e-10 relative measured): the functions see x only
    through the map. (The design off the slots is not determined by the problem; see subelements' docstring.)"""
    import types

    from casmbs.methods.nested_drivers import scaled_filter
    from casmbs.optim.mma import mma

    pb = robot.build(**robot.SMALL, **dict(KW, design_elements=12), design_per_element=3, filter_radius=0.15)
    f, gf, g, jg = _member_functions(pb, 3)
    n = pb.design0.size
    model = types.SimpleNamespace(problem=pb, d_ref=pb.design0)
    run = lambda W: mma(f, gf, g, jg, np.ones(n), np.full(n, 0.3), np.full(n, 3.0), 200,  # noqa: E731
                        linear_map=W)
    new = run(scaled_filter(model))
    pb.filter_matrix = pb.section_map                                  # the former map
    old = run(scaled_filter(model))
    assert new["status"] == old["status"] == "Solve_Succeeded", (new["status"], old["status"])
    assert new["approximations"] == "filtered" and new["kkt"] <= 1e-6
    assert new["f"] == pytest.approx(old["f"], rel=1e-8)


def _comb(x, K: int, span: float) -> float:
    """The largest over the four members (the links' diameters, then walls) of |the slots' mean - the other
    design elements' mean| / ``span`` (the bounds' range)."""
    others = np.arange(x.size // 4) % K != 0
    return max(abs(v[~others].mean() - v[others].mean()) / span for v in x.reshape(4, -1))


def test_fifteen_mma_iterations_leave_no_comb_of_period_k(robot):
    """The 20,000-variable run's situation (15 MMA iterations, move 0.1, the filter over about 8 beams) at K = 5
    on 20 beams a link, walls designed, the member of :func:`_member_functions`: the slots' mean departs from the
    other design elements' by at most 2.4 % of the range (measured 0.0235, diameters of link 1), against 7.9 % with
    the former map (identity rows off the slots; measured 0.0789, walls of link 1), at a lower objective (1.2e-5
    relative). At K = 10, 50 beams a link (the run's ratio; 40 s CPU a run, not a test): 0.0105 against 0.108."""
    import types

    from casmbs.methods.nested_drivers import scaled_filter
    from casmbs.optim.mma import mma

    pb = robot.build(**robot.SMALL, **dict(KW, design_elements=20), design_per_element=5, filter_radius=0.24)
    f, gf, g, jg = _member_functions(pb, 5, allowed=0.7)
    n = pb.design0.size
    model = types.SimpleNamespace(problem=pb, d_ref=pb.design0)
    run = lambda W: mma(f, gf, g, jg, np.ones(n), np.full(n, 0.3), np.full(n, 3.0), 15,  # noqa: E731
                        {"move": 0.1}, linear_map=W)
    new = run(scaled_filter(model))
    pb.filter_matrix = pb.section_map                                  # the former map
    old = run(scaled_filter(model))
    assert _comb(new["x"], 5, 2.7) <= 0.03
    assert _comb(old["x"], 5, 2.7) >= 0.06
    assert new["f"] <= old["f"]



# --- the evaluation on the section problem: p = C d simulated and differentiated there, J C chained once ---

AGG = Aggregation("ks", 50.0, group="member")
#: the section problem against the fine system: two systems (the map applied before the simulation against
#: inside the stress measure and the static start) whose Newton steps converge to their tolerance from other
#: round-off (as in test_a_design_constant_on_each_beam_gives_the_coarse_problem) and whose sweeps sum in another
#: order; measured 0 to 3.6e-13 relative for the values (compiled or not), 1.8e-12 for the discrete adjoint over
#: the 100 steps, 2.6e-13 for the forward recursion
ROUND_OFF_SECTIONS = 1e-10


def test_section_space_is_the_slots_rows_of_the_section_map(robot, fine):
    space = fine.section_space()
    coarse = robot.build(**robot.SMALL, **KW)             # the same 6 beams, one variable per section
    assert space.problem.design_names == coarse.design_names and not space.problem.filters
    slots = np.arange(0, 36, 3)
    assert abs(space.matrix - fine.section_map()[slots]).max() == 0.0
    assert fine.section_space() is space                  # built once
    assert robot.build(**robot.SMALL, **KW, filter_radius=0.25).section_space() is None   # K = 1: today's path


def _nested_functions(pb, d):
    """The nested method's constraint values and adjoint gradient, mass and its gradient at ``d`` (m)."""
    from casmbs.methods.nested_model import ScaledModel

    m = ScaledModel(pb, "eq22_stress", "discrete_adjoint", aggregation=AGG)
    x = d / m.d_ref
    return m.g(x), m.jac_g(x), float(m.f_expr(x)), np.asarray(m.grad_f(x)).ravel(), m


def test_section_problem_gives_todays_values_and_gradients(fine):
    """The nested method's functions through the section problem equal those of the fine problem's own system
    (the map inside its stress measure, mass and static start) to round-off, and central differences."""
    today = dataclasses.replace(fine, section_problem=None)
    d = fine.design0 * np.linspace(0.9, 1.1, fine.design0.size)
    g, J, f, gf, m = _nested_functions(fine, d)
    g0, J0, f0, gf0, m0 = _nested_functions(today, d)
    assert m.ev.sim.system.n_design == 12 and m0.ev.sim.system.n_design == 36
    assert J.shape == J0.shape == (3, 36)
    assert rel(g, g0) <= ROUND_OFF_SECTIONS
    assert rel(J, J0) <= ROUND_OFF_SECTIONS
    assert f == pytest.approx(f0, rel=1e-15) and rel(gf, gf0) <= 1e-14     # measured 0 and 3e-16
    v = np.random.default_rng(3).uniform(-1.0, 1.0, d.size)
    fd = central_differences(lambda a: m.g(d / m.d_ref + (a[0] - 1.0) * v), np.array([1.0]), 1e-4)[:, 0]
    np.testing.assert_allclose(J @ v, fd, rtol=REL_FD)


def test_a_section_problem_of_other_beams_or_with_a_filter_is_refused(robot, fine):
    other = dataclasses.replace(fine, section_problem=lambda: robot.build(**robot.SMALL, **dict(KW, design_elements=4)))
    with pytest.raises(InputError, match="section problem of 'robot_2dof': its beams must be the problem's"):
        other.section_space()
    filtered = dataclasses.replace(fine, section_problem=lambda: robot.build(**robot.SMALL, **KW, filter_radius=0.25))
    with pytest.raises(InputError, match="section problem of 'robot_2dof': it must have no design filter"):
        filtered.section_space()


def test_mma_on_the_section_problem_follows_todays_path(fine):
    """Three MMA iterations of the nested method (KS per member, discrete adjoint): the same iterates through
    the section problem as through the fine problem's own system, and its KKT check on the fine design."""
    from casmbs.methods.nested import solve
    from casmbs.report.solve_job import Hooks

    opts = {"driver": "mma", "max_iter": 3, "aggregate": "ks", "ks_rho": 50, "aggregate_over": "member"}
    new = solve(fine, "eq22_stress", fine.design0, dict(opts), Hooks())
    old = solve(dataclasses.replace(fine, section_problem=None), "eq22_stress", fine.design0, dict(opts), Hooks())
    assert len(new.history) == len(old.history) == 4
    for a, b in zip(new.history, old.history):
        assert a["mass_kg"] == pytest.approx(b["mass_kg"], rel=ROUND_OFF_SECTIONS)
        assert rel(a["design_si"], b["design_si"]) <= ROUND_OFF_SECTIONS
    x = ca.SX.sym("x", new.design.size)
    objective = assemble(fine.model).objective           # the fine system's mass: the map inside
    want = np.asarray(ca.Function("g", [x], [ca.gradient(objective(x), x)])(new.design)).ravel()
    assert rel(new.extra["kkt"]["mass_gradient_kg_per_m"], want) <= 1e-14         # measured 3e-16
    assert new.mass_kg == pytest.approx(float(objective(new.design)), rel=1e-15)
