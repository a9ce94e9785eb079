"""The EQSL route on the continuum robot link (casmbs/design/topology_eqsl.py), SMALL.

Checks: the static response of the ESLs at the cycle's design reproduces the simulated Eq. (22)
deviations; the static problem's adjoint gradient equals central differences; the rigid
configurations with the continuum's point nodes equal the motion page's; the whole route runs,
stops by Eq. (19) or its cycle limit and ends with the re-simulation and the dynamic KKT residual.
"""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from casmbs.design.problem import load_problem_module
from casmbs.design.topology_continuation import Continuation, TopologyNLP
from casmbs.design.topology_eqsl import StaticKernels, StaticTopology, eqsl_topology, rigid_configurations
from casmbs.dynamics.rigid import solve_rigid
from casmbs.errors import InputError
from casmbs.optim.mma import mma
from casmbs.report.viewer_data import rigid_coordinates

from conftest import ROOT

MOD = load_problem_module(str(ROOT / "problems" / "robot_topology.py"))


@pytest.fixture(scope="module")
def small():
    return MOD.build(**{**MOD.SMALL, "density_map": "outside"})


@pytest.fixture(scope="module")
def cycle(small):
    """One cycle's load cases at a random design (beta 4)."""
    nlp = TopologyNLP(small, "eq22")
    nlp.map.beta = 4.0
    sim = nlp.ev.sim
    k = StaticKernels(small, "eq22").build(sim.system, small)
    t = np.asarray(k.form.instants)
    idx = np.searchsorted(sim.t, t - 1e-9)
    q_ref = rigid_configurations(small.model, solve_rigid(small.model, sim.t))[idx].T
    x = np.random.default_rng(4).uniform(0.3, 0.9, small.design0.size)
    d = nlp.map.physical(x)
    q_dyn = np.asarray(sim.run(d).q)[idx].T
    u = q_dyn - q_ref
    g = np.column_stack([np.asarray(ca.DM(k.K(q_ref[:, n], d)).full()) @ u[:, n] for n in range(t.size)])
    e = np.column_stack([np.asarray(ca.DM(k.phi_q(q_ref[:, n], t[n])).full()) @ u[:, n] for n in range(t.size)])
    c_dyn = np.array([float(k.c(q_dyn[:, n], t[n])[0]) for n in range(t.size)])
    return nlp, StaticTopology(nlp, k, t, q_ref, g, e), x, c_dyn


def test_rigid_configurations_with_point_nodes_equal_the_motion_pages(small):
    t = np.linspace(0.0, 0.2, 6)
    rig = solve_rigid(small.model, t)
    assert np.array_equal(rigid_configurations(small.model, rig), np.asarray(rigid_coordinates(small.model, rig)))


def test_static_response_at_the_cycle_design_reproduces_the_simulation(cycle):
    nlp, static, x, c_dyn = cycle
    c_static = static.measures(x)
    assert np.abs(c_static - c_dyn).max() < 1e-9 * c_dyn.max()       # measured ~1e-13 relative
    assert c_dyn.max() > 0.3e-3                                        # a real deflection, not zero


def test_static_gradient_equals_central_differences(cycle):
    _nlp, static, x, _c = cycle
    J = static.jac_g(x)[0]
    h = 1e-4        # the saddle matrices' condition (5e18: Lagrange rows, void elements) makes smaller steps noisy
    for k in (0, 7, 13):
        e = np.eye(x.size)[k]
        fd = (static.g(x + h * e)[0] - static.g(x - h * e)[0]) / (2 * h)
        assert abs(fd - J[k]) < 1e-6 * np.abs(J).max()               # measured 0.4-2e-7 relative


@pytest.mark.slow
def test_eqsl_route_runs_and_ends_with_the_resimulation(small):
    """Measured (SMALL, beta 1 -> 8): 0.4334 kg, Eq. (19) 0.0072 at cycle 2, 5 dynamic simulations."""
    res = eqsl_topology(small, "eq22", mma, continuation=Continuation(1.0, 4.0, 2.0, 6, 10), options={"move": 0.1},
                        max_cycles=4, static_iter=10)
    assert res["status"] in ("eq19", "max_cycles") and len(res["cycles"]) <= 4
    # the re-simulation of the result: its largest Eq. (22) deviation, at most a little above the limit
    assert 0.5e-3 < res["max_measure"] < 1.02e-3
    assert res["mass"] < 0.4864            # lighter than the uniform start (x = 0.5)
    assert res["simulations"] <= len(res["cycles"]) + 2 and res["kkt"]["free"] > 0


@pytest.mark.slow
def test_outside_densities_simulate_as_the_models_own_filter(small):
    """density_map=outside at x_p = H x simulates what the in-model filter gives at x (same kernels, same E, rho)."""
    from casmbs.design.responses import measure_history, simulator_for

    inside = MOD.build(**MOD.SMALL)
    H = inside.model.continuum_body("link2").design.H
    assert np.abs((small.model.continuum_body("link2").design.outer.H - H).toarray()).max() == 0
    x = np.random.default_rng(5).uniform(0.3, 1.0, small.design0.size)
    a = measure_history(inside, "eq22", simulator_for(inside, "eq22").run(x))
    b = measure_history(small, "eq22", simulator_for(small, "eq22").run(H @ x))
    assert np.nanmax(np.abs(a - b)) < 1e-9 * np.nanmax(a)         # measured 3.6e-12 relative (H x in numpy)


def test_a_cycle_design_that_does_not_simulate_comes_back_as_data(small, monkeypatch):
    """The second cycle's simulation raises (as the careful stepper's at near-void densities, 100 x 20): the route
    returns status simulation_failed with the last simulated design, its re-simulation and KKT, and the failed
    cycle's design."""
    from casmbs.design.topology_continuation import TopologyNLP as NLP
    from casmbs.errors import StepConvergenceError

    sim = NLP(small, "eq22").ev.sim                  # the evaluators' cached simulator, shared by the route
    runs = {"n": 0}
    real = sim.run

    def run(d, careful=False):
        runs["n"] += 1
        if runs["n"] == 2:
            raise StepConvergenceError("time step 86: Newton did not converge (test)", 0.043, 1.1e-9)
        return real(d, careful=careful)

    monkeypatch.setattr(sim, "run", run)
    res = eqsl_topology(small, "eq22", mma, continuation=Continuation(1.0, 1.0, 2.0, 2, 2), options={"move": 0.1},
                        max_cycles=3, static_iter=2)
    assert res["status"] == "simulation_failed" and res["failed"]["cycle"] == 1
    assert "did not converge" in res["failed"]["message"]
    assert np.array_equal(res["x"], np.clip(small.design0, small.lower, small.upper))   # cycle 0's, simulated
    assert not np.array_equal(res["failed"]["x"], res["x"])
    assert res["kkt"] is not None and np.isfinite(res["max_measure"]) and res["simulations"] >= 2


def test_cycle_move_keeps_the_static_design_near_the_simulated_one(small):
    x0 = np.clip(small.design0, small.lower, small.upper)
    res = eqsl_topology(small, "eq22", mma, continuation=Continuation(1.0, 2.0, 2.0, 3, 3), options={"move": 0.5},
                        max_cycles=1, static_iter=2, cycle_move=0.05)
    assert res["static_iterations"] > 0 and np.abs(res["x"] - x0).max() <= 0.05 + 1e-12
    assert np.abs(res["x"] - x0).max() > 0.01                                    # it did move
    with pytest.raises(InputError, match="cycle_move"):
        eqsl_topology(small, "eq22", mma, cycle_move=1.5)


def test_route_and_screened_end_design_count_their_dynamic_simulations():
    """SMALL, x_min 3e-2: the cycles' simulations, the re-simulation (whose ESLs screen the 0/1 candidates) and one
    careful simulation of the end design (the bisection: 3 levels and the careful one). Measured: 3 cycles
    (Eq. 19 at the third), 4 + 1 = 5 dynamic simulations against 4 + 4 = 8."""
    from casmbs.design.topology_final import final_design

    small = MOD.build(**{**MOD.SMALL, "density_map": "outside", "x_min": 0.03})
    res = eqsl_topology(small, "eq22", mma, continuation=Continuation(1.0, 4.0, 2.0, 4, 6), options={"move": 0.1},
                        max_cycles=3, static_iter=4, kkt=False)
    assert res["simulations"] == len(res["cycles"]) + 1                  # every cycle's and the re-simulation
    assert res["dynamic_gradients"] == 0 and res["static_gradients"] >= res["static_iterations"] > 0
    nlp = TopologyNLP(small, "eq22")
    # the re-simulation is the evaluator's, kept: the end design of the same design simulates nothing more
    assert final_design(nlp, res["x_phys"], mode="off", careful=False)["simulations"] == 0
    screen = res["screen"]                                   # the re-simulation's ESLs reproduce it statically
    assert float(np.max(screen.measures(res["x_phys"]))) == pytest.approx(res["max_measure"], rel=1e-9)
    fin = final_design(nlp, res["x_phys"], mode="on", search="screened", screen=screen)
    assert fin["simulations"] == 1 and fin["careful"]["stepper"] == "careful"
    assert fin["careful"]["max_measure"] <= nlp.limit and fin["grey_share"] == 0.0      # a feasible 0/1 design
    old = final_design(nlp, res["x_phys"], mode="on", search="bisect")
    assert old["simulations"] > fin["simulations"] and old["mass"] == pytest.approx(fin["mass"], rel=1e-12)


def test_a_cycles_static_factorizations_do_not_outlive_it(small):
    """At the next cycle's simulation no static problem holds its factorizations (at 100 x 20 an LU and a saddle
    matrix per instant, 67 of them: the RSS grew by a cycle's worth before)."""
    import gc

    from casmbs.design.topology_eqsl import StaticTopology

    held = []
    gc.collect()
    others = {id(o) for o in gc.get_objects() if isinstance(o, StaticTopology)}     # other tests' (fixtures)

    def on_cycle(rec):
        gc.collect()
        held.append(sum(o._last is not None for o in gc.get_objects()
                        if isinstance(o, StaticTopology) and id(o) not in others))

    eqsl_topology(small, "eq22", mma, continuation=Continuation(1.0, 1.0, 2.0, 2, 2), options={"move": 0.1},
                  max_cycles=3, static_iter=2, on_cycle=on_cycle, kkt=False, epsilon=1e-12)
    assert len(held) == 3 and held == [0, 0, 0]
