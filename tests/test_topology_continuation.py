"""Heaviside continuation (casmbs/design/topology_continuation.py) and the robot link's filter-radius check.

The continuation loop runs on a toy with a 0/1 optimum, independent of any mechanics: n parallel
springs of stiffnesses ``k_i x_p,i^3`` (SIMP) carry a force F, the deflection ``F / sum_i k_i x_p,i^3``
is limited, the mass ``sum_i x_p,i`` minimized. With p = 3 material is worth most in the stiffest
springs, so the optimum is full there and void elsewhere; the filter blurs the border and the
projection with continuation sharpens it again.
"""
from __future__ import annotations

import numpy as np
import pytest

from casmbs.design import topology
from casmbs.design.problem import load_problem_module
from casmbs.design.topology_continuation import (Continuation, ProjectedDensities, TopologyNLP, continuation_loop,
                                                 grey_share, stage_move)
from casmbs.errors import InputError
from casmbs.fem import mesh2d
from casmbs.optim.mma import mma

from conftest import ROOT

ROBOT = ROOT / "problems" / "robot_topology.py"


class Springs:
    """The toy NLP of the module docstring (the protocol of ``continuation_loop``), log constraint."""

    def __init__(self, n=40, x_min=1e-3, limit_share=0.3):
        mesh = mesh2d.rectangle(float(n), 1.0, n, 1)
        self.map = ProjectedDensities(topology.density_filter(mesh.centroids(), 6.0, mesh.element_size()), x_min)
        self.k = 1.0 + np.linspace(0.0, 1.0, n) ** 2
        self.limit = 1.0 / (limit_share * self.k.sum())          # F = 1: about a third of the springs full
        self.calls = {"simulations": 0, "sensitivity_evaluations": 0}

    def counts(self):
        return dict(self.calls)

    def mass(self, x):
        return float(self.map.physical(x).sum())

    def f(self, x):
        return self.mass(x) / x.size

    def grad_f(self, x):
        return self.map.chain(x, np.ones(x.size)) / x.size

    def ratio(self, x):
        self.calls["simulations"] += 1
        return np.array([1.0 / (self.k @ self.map.physical(x) ** 3) / self.limit])

    def g(self, x):
        return np.log(self.ratio(x))

    def jac_g(self, x):
        self.calls["sensitivity_evaluations"] += 1
        xp = self.map.physical(x)
        dK = 3 * self.k * xp ** 2
        return self.map.chain(x, -dK / (self.k @ xp ** 3))[None, :]


def test_schedule_doubles_beta_up_to_its_cap_and_gives_each_stage_its_iterations():
    c = Continuation(beta0=1.0, beta_max=20.0, every=7, final_iter=11).validate()
    assert c.betas() == [1.0, 2.0, 4.0, 8.0, 16.0, 20.0]
    assert [c.iterations(k) for k in range(6)] == [7, 7, 7, 7, 7, 11]
    assert Continuation(beta0=4.0, beta_max=4.0).betas() == [4.0]
    for bad, match in ((dict(beta_max=0.5), "beta_max: must be >= beta0 = 1, got 0.5"),
                       (dict(factor=1.0), "factor: must be > 1, got 1.0"),
                       (dict(every=0), "every: must be an integer >= 1, got 0"),
                       (dict(beta0=-1.0), "beta0: must be a number > 0, got -1.0")):
        with pytest.raises(InputError, match=match):
            Continuation(**bad).validate()


def test_projected_densities_chain_equals_central_differences():
    mesh = mesh2d.rectangle(6.0, 2.0, 6, 2)
    pd = ProjectedDensities(topology.density_filter(mesh.centroids(), 1.5, mesh.element_size()), 1e-3, 8.0, 0.5)
    x = np.random.default_rng(1).uniform(0.1, 0.9, mesh.n_elements)
    w = np.random.default_rng(2).normal(size=x.size)
    g = pd.chain(x, w)
    h = 1e-6
    fd = np.array([(w @ pd.physical(x + h * e) - w @ pd.physical(x - h * e)) / (2 * h) for e in np.eye(x.size)])
    assert np.abs(g - fd).max() < 1e-7 * np.abs(g).max()       # measured ~1e-10 relative
    assert pd.physical(np.full(x.size, 1e-3)).min() >= 1e-3       # the affine map keeps x_p >= x_min


def test_continuation_drives_the_springs_to_a_0_1_design():
    nlp = Springs()
    n = nlp.k.size
    cont = Continuation(beta0=1.0, beta_max=16.0, every=25, final_iter=40)
    seen = []
    res = continuation_loop(nlp, mma, cont, np.full(n, 0.5), np.full(n, 1e-3), np.ones(n), {"move": 0.1},
                            seen.append)
    betas = [s["beta"] for s in res["stages"]]
    assert betas == [1.0, 2.0, 4.0, 8.0, 16.0]
    assert all(s["iterations"] <= (40 if s["beta"] == 16.0 else 25) for s in res["stages"])
    # every record carries its stage's beta, in order (the progress lines)
    assert [r["beta"] for r in seen] == sorted(r["beta"] for r in seen) and {r["beta"] for r in seen} == set(betas)
    first, last = res["stages"][0], res["stages"][-1]
    # measured: grey share 0.15 at the end of beta = 1, 0 at beta = 16 (mass 10.93 -> 9.07); the stiff end full
    assert first["grey_share"] > 0.1 and res["grey_share"] < 0.05 and last["mass"] < first["mass"]
    assert np.all(res["x_phys"][-5:] > 0.9) and np.all(res["x_phys"][:5] < 0.1)
    assert last["ratio"] < 1.0 + 1e-4                            # feasible at the end
    assert res["simulations"] == nlp.calls["simulations"] and res["iterations"] == sum(s["iterations"] for s in
                                                                                       res["stages"])
    assert grey_share(res["x_phys"]) == res["grey_share"]


def test_robot_link_refuses_a_filter_radius_below_the_element_size():
    mod = load_problem_module(str(ROBOT))
    with pytest.raises(InputError, match=r"option 'r_min': .* must be >= 1, got 0\.5 \(0\.0375 m, below the "
                                         r"element size 0\.075 m\)"):
        mod.build(**{**mod.SMALL, "r_min": 0.5})
    with pytest.raises(InputError, match=r"option 'density_map': must be 'model' or 'outside', got 'inside'"):
        mod.build(**{**mod.SMALL, "density_map": "inside"})


@pytest.mark.parametrize("beta", [1.0, 8.0, 32.0])
def test_stage_move_bounds_the_physical_change(beta):
    """A step of stage_move(0.1, beta) in x moves no x_p by more than 0.1 (of the range 1 - x_min); the
    unscaled 0.1 moves some by ~0.1 beta / (2 tanh(beta / 2)) (0.4 at beta 8)."""
    mesh = mesh2d.rectangle(20.0, 4.0, 20, 4)
    pd = ProjectedDensities(topology.density_filter(mesh.centroids(), 1.5, mesh.element_size()), 1e-3, beta)
    move = stage_move(0.1, beta)
    x = np.full(mesh.n_elements, 0.5)                      # every filtered density at the threshold
    for sign in (1.0, -1.0):
        assert np.abs(pd.physical(x + sign * move) - pd.physical(x)).max() <= 0.1 + 1e-12
    if beta > 1:
        assert np.abs(pd.physical(x + 0.1) - pd.physical(x)).max() > 0.15


def test_a_stage_whose_start_does_not_simulate_keeps_the_previous_beta_and_design():
    """The 20 x 4 robot's beta 8 design, projected at beta 16, did not simulate: the loop returned that
    unsimulated design (its mass, NaN deviation). Now it stops at the last beta that simulated."""
    nlp = Springs()
    n = nlp.k.size
    plain = nlp.ratio

    def ratio(x):                              # "fails to simulate" from beta 8 on
        return np.full(1, np.nan) if nlp.map.beta >= 8 else plain(x)

    nlp.ratio = ratio
    res = continuation_loop(nlp, mma, Continuation(1.0, 16.0, 2.0, 10, 10), np.full(n, 0.5), np.full(n, 1e-3),
                            np.ones(n), {"move": 0.1})
    assert [s["beta"] for s in res["stages"]] == [1.0, 2.0, 4.0, 8.0]
    assert res["status"] == "Simulation_Failed" and nlp.map.beta == 4.0
    assert np.isfinite(nlp.ratio(res["x"])[0]) and res["mass"] == res["stages"][2]["mass"]


def test_an_adjoint_that_fails_ends_the_continuation_as_data(monkeypatch):
    """The 100 x 20 run stopped at beta 2 when the KS adjoint raised "Evaluation failed": an exception
    the continuation did not catch, which lost the run. Now the gradient is NaN, MMA stops with
    ``Simulation_Failed`` and its last iterate, and the loop returns it."""
    mod = load_problem_module(str(ROBOT))
    problem = mod.build(**{**mod.SMALL, "density_map": "outside"})
    nlp = TopologyNLP(problem, "eq22", 100.0)

    def failing(*args, **kwargs):
        raise RuntimeError("Evaluation failed")

    monkeypatch.setattr(nlp.ev, "jacobian", failing)
    assert np.isnan(nlp.jac_g(problem.design0)).all()
    res = continuation_loop(nlp, mma, Continuation(1.0, 2.0, 2.0, 2, 2), problem.design0, problem.lower,
                            problem.upper, {"move": 0.1})
    assert res["status"] == "Simulation_Failed" and res["iterations"] == 0
    assert res["mass"] == pytest.approx(nlp.mass(problem.design0))
