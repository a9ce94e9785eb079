"""A design mesh finer than the beams (casmbs.design.subelements, problems/robot_2dof.py ``design_per_element``).

The map ``C = S W`` is checked against the product of the mean over each beam's design elements and the
hat filter's own matrix (:mod:`casmbs.design.filters`); K = 1 against today's problem (the same design map,
values and gradients, bit for bit); K = 3 on the SMALL robot: a design constant on each beam gives the
coarse problem's values, the simulator's kernels are the coarse mesh's (the same generated C), the
gradients with the map outside the kernels equal those with it inside (the system's own functions) to
round-off, and both equal central differences.
"""
from __future__ import annotations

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
