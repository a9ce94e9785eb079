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


def test_section_profiles_follow_the_design(robot):
    from casmbs.report.design_plots import section_profiles

    pb = robot.build(design_elements=2, n_sub=2)
    d = np.array([0.045, 0.033, 0.038, 0.027])
    prof = section_profiles(pb, d)
    assert list(prof) == ["link1", "link2"]
    np.testing.assert_allclose(prof["link1"]["s"], [0.0, 0.15, 0.3, 0.45, 0.6], atol=1e-12)
    np.testing.assert_allclose(prof["link2"]["d"], [0.038, 0.038, 0.027, 0.027])
    np.testing.assert_allclose(prof["link2"]["t"], 0.1 * prof["link2"]["d"])      # the paper's fixed wall


def test_simulate_writes_stress_histories_and_envelopes(robot, tmp_path):
    from casmbs.design.stress import stress_function
    from casmbs.report.simulation_job import run_simulation_job

    pb = robot.build(**robot.SMALL, design_elements=2, wall_design=True, allowable=2e7)
    design = np.array([0.045, 0.033, 0.038, 0.027, 0.003, 0.002, 0.002, 0.0015])
    summary = run_simulation_job(pb, design, tmp_path)
    assert (tmp_path / "stress_histories.png").is_file() and (tmp_path / "stress_envelope.png").is_file()
    data = np.load(tmp_path / "trajectory.npz")
    assert data["stress_sigma1"].shape == (len(data["t"]), 4)
    # an independent evaluation of the stress at one instant, from the stored coordinates
    system = assemble(pb.model)
    k = 37
    _, _, _, s1, s2 = stress_function(system)(data["q"][k], design)
    np.testing.assert_allclose(data["stress_sigma1"][k], s1.full().ravel(), rtol=1e-12)
    np.testing.assert_allclose(data["stress_sigma2"][k], s2.full().ravel(), rtol=1e-12)
    link1 = max(data["stress_sigma1"][:, :2].max(), data["stress_sigma2"][:, :2].max())
    assert summary["max_stress_MPa"]["link1"] == pytest.approx(1e-6 * link1, rel=1e-12)
    # the stress formulation's maximum is the largest of every beam's ratio
    s_all = max(data["stress_sigma1"].max(), data["stress_sigma2"].max())
    assert summary["constraint_unit"]["stress"] == "1" and "stress" not in summary["max_constraint_mm"]
    assert summary["max_constraint"]["stress"] <= s_all / 2e7 * (1 + 1e-12)


def test_static_root_stress_is_the_hand_statics(robot, tmp_path):
    """At t = 0 (static equilibrium) the root section of link 1 carries the weight of everything
    outboard through hinge A (link 2's drive torque goes to the ground, not through link 1):
    M = g (m_1 L/2 + (m_A + m_2 + m_tip) L) |cos theta1|, N = -g (m_1 + m_A + m_2 + m_tip) sin theta1,
    sigma = |N|/A + |M| c/I of the root tube (deflections neglected: < 1e-3 of the lever arms).
    The element's own end forces (stiffness times displacements) miss the consistent nodal load of
    its own weight at the root node (q_perp Le^2/12 and q_par Le/2, which go straight to the pin):
    measured 1.0 % on the 0.3 m element without that correction."""
    from casmbs.report.simulation_job import run_simulation_job

    P = robot.PARAMS
    pb = robot.build(**robot.SMALL, design_elements=2, wall_design=True)
    d, t = np.array([0.06, 0.05, 0.045, 0.04]), np.array([0.006, 0.005, 0.004, 0.004])
    run_simulation_job(pb, np.concatenate([d, t]), tmp_path)
    sigma_root = np.load(tmp_path / "trajectory.npz")["stress_sigma1"][0, 0]
    A = np.pi / 4 * (d**2 - (d - 2 * t) ** 2)
    I = np.pi / 64 * (d**4 - (d - 2 * t) ** 4)
    seg = P["rho"] * A * P["link_length"] / 2
    m1, m2, L, g = seg[:2].sum(), seg[2:].sum(), P["link_length"], P["gravity"]
    th1 = np.radians(P["theta1_0_deg"])
    # link 1's weight acts at the centroid of its two segments
    lever1 = (seg[0] * L / 4 + seg[1] * 3 * L / 4) / m1
    M = g * (m1 * lever1 + (P["mass_A"] + m2 + P["mass_tip"]) * L) * abs(np.cos(th1))
    N = g * (m1 + P["mass_A"] + m2 + P["mass_tip"]) * np.sin(th1)
    q, Le = P["rho"] * A[0] * g, L / 2                 # weight per length of the root element, N/m
    M_el = M - q * abs(np.cos(th1)) * Le**2 / 12
    N_el = abs(N) - q * np.sin(th1) * Le / 2
    assert sigma_root == pytest.approx(N_el / A[0] + M_el * d[0] / 2 / I[0], rel=5e-4)


@pytest.mark.parametrize("shear", [False, True])
def test_wall_design_at_a_tenth_is_the_paper_section(robot, shear):
    """Every beam property (EA, EI, shear compliance, rhoA, rhoI, L0) of the wall design at
    t = 0.1 d equals the paper's fixed-ratio tube, with and without Timoshenko shear."""
    d = np.array([0.045, 0.033, 0.038, 0.027])
    a = np.asarray(assemble(robot.build(shear=shear).model).element_props(d))
    wall = assemble(robot.build(shear=shear, wall_design=True).model)
    b = np.asarray(wall.element_props(np.concatenate([d, 0.1 * d])))
    np.testing.assert_allclose(b, a, rtol=1e-12, atol=0)
    assert (a[2] > 0).all() == shear
