"""Element-wise designs of the robot (problems/robot_2dof.py: design_elements, wall_design) and its
stress formulations (allowable): option checks, the variables built, the mass formula, the default
unchanged, a small nested solve and the stress gradient against central differences."""
from __future__ import annotations

import numpy as np
import pytest

from casmbs.design.sensitivities import check_gradients
from casmbs.errors import InputError
from casmbs.fem.assembly import assemble
from casmbs.fem.sections import HollowTube, TubeSection
from casmbs.methods.nested import solve
from casmbs.report.solve_job import Hooks, resimulate


@pytest.mark.parametrize("key, value, words", [
    ("design_elements", 0, "'design_elements'"), ("design_elements", 2.5, "'design_elements'"),
    ("design_elements", True, "'design_elements'"), ("wall_design", 1, "'wall_design'"),
    ("wall_design", "maybe", "'wall_design'"),
    ("t_max", 0.01, "'t_max'"), ("t0", 0.02, "'t0'"), ("t_min", -1e-3, "'t_min'"),
    ("allowable", -5e7, "'allowable'"), ("allowable", float("nan"), "'allowable'"),
])
def test_bad_options_are_named_with_their_value(robot, key, value, words):
    overrides = {key: value}
    if key.startswith("t"):
        overrides["wall_design"] = True
    with pytest.raises(InputError) as err:
        robot.build(**overrides)
    assert words in str(err.value) and repr(value) in str(err.value)


def test_ten_elements_with_walls_give_40_variables_in_order(robot):
    pb = robot.build(design_elements=10, wall_design=True)
    names = [f"d{k}" for k in range(1, 21)] + [f"t{k}" for k in range(1, 21)]
    assert pb.design_names == names
    assert pb.units == ["mm"] * 40
    np.testing.assert_array_equal(pb.lower, [0.02] * 20 + [0.001] * 20)
    np.testing.assert_array_equal(pb.upper, [0.06] * 20 + [0.009] * 20)
    np.testing.assert_array_equal(pb.design0, [0.05] * 20 + [0.005] * 20)
    # the largest wall is below the smallest radius: every design in the box is a tube
    assert pb.upper[20:].max() < pb.lower[:20].min() / 2
    # beams of link 1 from the base: d1..d10, of link 2 from hinge A: d11..d20, each with its own wall
    beams = pb.model.beams
    assert len(beams) == 20 and all(isinstance(b.section, HollowTube) for b in beams)
    assert [b.design for b in beams[:2]] == [{"d": "d1", "t": "t1"}, {"d": "d2", "t": "t2"}]
    assert beams[10].design == {"d": "d11", "t": "t11"} and beams[10].name == "L2_e0"


def test_design_elements_with_n_sub_share_a_variable(robot):
    pb = robot.build(design_elements=3, n_sub=2)
    assert pb.design_names == ["d1", "d2", "d3", "d4", "d5", "d6"]
    assert [b.design for b in pb.model.beams] == ["d1", "d1", "d2", "d2", "d3", "d3",
                                                  "d4", "d4", "d5", "d5", "d6", "d6"]


def test_wall_design_mass_is_the_tube_formula(robot):
    P = robot.PARAMS
    ne = 3
    pb = robot.build(design_elements=ne, wall_design=True, n_sub=2)
    rng = np.random.default_rng(7)
    d = rng.uniform(0.02, 0.06, 2 * ne)
    t = rng.uniform(0.001, 0.009, 2 * ne)
    length = P["link_length"] / ne
    hand = sum(P["rho"] * np.pi * (dk**2 - (dk - 2 * tk) ** 2) / 4 * length for dk, tk in zip(d, t))
    mass = float(assemble(pb.model).structural_mass(np.concatenate([d, t])))
    assert mass == pytest.approx(hand, rel=1e-12)


def test_defaults_are_the_paper_problem(robot):
    pb = robot.build()
    assert pb.design_names == ["d1", "d2", "d3", "d4"]
    assert sorted(pb.formulations) == ["eq22", "eq23"]     # stress formulations only with an allowable
    beams = pb.model.beams
    assert [b.design for b in beams] == ["d1", "d2", "d3", "d4"]
    assert all(isinstance(b.section, TubeSection) and b.section.wall_ratio == 0.1 for b in beams)
    d = np.array(robot.REFERENCE["eq22"]["integrated"]["design_mm"]) * 1e-3
    wall = robot.build(wall_design=True)                 # the same tubes given as d and t = 0.1 d
    mass = float(assemble(pb.model).structural_mass(d))
    assert float(assemble(wall.model).structural_mass(np.concatenate([d, 0.1 * d]))) == pytest.approx(mass, rel=1e-12)
    assert mass == pytest.approx(sum(2700 * np.pi * 0.36 * d**2 / 4 * 0.3), rel=1e-12)


def test_small_nested_solve_with_three_elements_per_link(robot):
    pb = robot.build(**robot.SMALL, design_elements=3)
    r = solve(pb, "eq22", pb.design0, {}, Hooks())
    assert r.success, r.message
    assert r.design.shape == (6,)
    check = resimulate(pb, "eq22", r.design)
    assert 0.999 <= check["max_mm"] <= 1.00001
    assert r.extra["driver_kkt"]["stationarity_rel"] <= 1e-5
    # the root of each link carries the bending moment: thicker than its tip
    assert r.design[0] > r.design[2] and r.design[3] > r.design[5]


@pytest.mark.parametrize("formulation", ["stress", "eq22_stress"])
def test_stress_gradient_matches_central_differences(robot, formulation):
    pb = robot.build(**robot.SMALL, design_elements=1, wall_design=True, allowable=2e7)
    design = np.array([0.045, 0.035, 0.004, 0.003])
    rows = check_gradients(pb, formulation, design, step=1e-4)
    assert {r["variable"] for r in rows} == {"d1", "d2", "t1", "t2"}
    for r in rows:
        assert r["max_abs_exact"] > 0
        assert r["max_rel_error"] <= 1e-5, r
