"""Sections with several parameters, named design variables, and designs read by name.

Hand formulas are checked against a numerical integration over the section
(midpoint rule in the in-plane coordinate y, 4e5 strips: A = int w(y) dy,
I = int y^2 w(y) dy, w the width at y), so that the implementation and the check
do not share a formula. Tolerances: 1e-7 relative for the integration (its error
is O(n^-1.5) at a circle's edge, measured below 3e-9), 1e-14 where two formulas
must agree to round-off, 1e-6 for the nodal-exact cantilever (see test_cantilever).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from casmbs.cli import main
from casmbs.design.problem import DesignProblem, load_problem_module
from casmbs.dynamics.simulate import Simulator
from casmbs.errors import InputError
from casmbs.fem.assembly import assemble
from casmbs.fem.model import Model
from casmbs.fem.sections import (HollowRectangle, HollowTube, Material, SolidCircle, SolidRectangle, TubeSection,
                                 UserSection, tube_shear_factor)

TINY = Path(__file__).resolve().parent / "tiny_tube.py"
ALU = Material(E=72e9, nu=0.3, rho=2700.0)
STEEL = Material(E=2.1e11, nu=0.3, rho=7850.0)
INTEGRATION_REL = 1e-7


def integrate(width, half_height, n=400_000):
    """(A, I) of a section symmetric about y = 0 with width ``width(y)``, by the midpoint rule."""
    y = (np.arange(n) + 0.5) / n * 2 * half_height - half_height
    w = width(y)
    dy = 2 * half_height / n
    return float(np.sum(w) * dy), float(np.sum(y**2 * w) * dy)


def chord(r, y):
    return 2 * np.sqrt(np.clip(r**2 - y**2, 0, None))


CASES = {
    "HollowTube": (HollowTube(ALU), {"d": 0.05, "t": 0.004},
                   lambda y: chord(0.025, y) - chord(0.021, y), 0.025),
    "SolidCircle": (SolidCircle(ALU), {"d": 0.03}, lambda y: chord(0.015, y), 0.015),
    "SolidRectangle": (SolidRectangle(ALU), {"b": 0.02, "h": 0.05}, lambda y: np.full_like(y, 0.02), 0.025),
    "HollowRectangle": (HollowRectangle(ALU), {"b": 0.04, "h": 0.06, "t": 0.003},
                        lambda y: np.where(np.abs(y) > 0.027, 0.04, 0.006), 0.03),
}


@pytest.mark.parametrize("case", list(CASES))
def test_area_inertia_fibre_against_integration(case):
    section, v, width, c = CASES[case]
    A, I = integrate(width, c)
    p = section.evaluate(v)
    assert float(p["A"]) == pytest.approx(A, rel=INTEGRATION_REL)
    assert float(p["I"]) == pytest.approx(I, rel=INTEGRATION_REL)
    assert float(p["c"]) == c                                    # extreme fibre: half the in-plane size
    assert p["EA"] == pytest.approx(ALU.E * A, rel=INTEGRATION_REL)
    assert p["EI"] == pytest.approx(ALU.E * I, rel=INTEGRATION_REL)
    assert p["rhoA"] == pytest.approx(ALU.rho * A, rel=INTEGRATION_REL)
    assert p["rhoI"] == pytest.approx(ALU.rho * I, rel=INTEGRATION_REL)
    assert p["c_shear"] == 0.0                                   # Euler-Bernoulli by default


def test_closed_forms_by_hand():
    """The same sections against the textbook forms written differently: A = pi t (d - t), ..."""
    d, t, b, h = 0.05, 0.004, 0.02, 0.05
    tube = HollowTube(ALU).evaluate({"d": d, "t": t})
    assert tube["A"] == pytest.approx(math.pi * t * (d - t), rel=1e-14)
    assert tube["I"] == pytest.approx(math.pi / 64 * (d**4 - (d - 2 * t) ** 4), rel=1e-14)
    assert SolidCircle(ALU).evaluate({"d": d})["I"] == pytest.approx(math.pi * (d / 2) ** 4 / 4, rel=1e-14)
    rect = SolidRectangle(ALU).evaluate({"b": b, "h": h})
    assert (rect["A"], rect["I"], rect["c"]) == pytest.approx((b * h, b * h**3 / 12, h / 2), rel=1e-14)
    box = HollowRectangle(ALU).evaluate({"b": 0.04, "h": 0.06, "t": 0.003})
    assert box["A"] == pytest.approx(2 * 0.003 * (0.04 + 0.06) - 4 * 0.003**2, rel=1e-13)


def test_hollow_tube_with_a_tenth_wall_is_the_robot_tube():
    for shear in (None, "cowper"):
        tube = TubeSection(ALU, 0.1, None if shear is None else tube_shear_factor(ALU.nu, 0.8))
        for d in (0.02, 0.0454, 0.06):
            a, b = tube.evaluate({"d": d}), HollowTube(ALU, shear_factor=shear).evaluate({"d": d, "t": 0.1 * d})
            for key in ("EA", "EI", "c_shear", "rhoA", "rhoI", "c", "A", "I"):
                assert float(b[key]) == pytest.approx(float(a[key]), rel=1e-14, abs=0), (shear, d, key)


def _user_rectangle(p):
    A, I = p["b"] * p["h"], p["b"] * p["h"] ** 3 / 12
    return STEEL.E * A, STEEL.E * I, 5 / 6 * STEEL.G * A, STEEL.rho * A, STEEL.rho * I, p["h"] / 2


FD_CASES = {
    "HollowTube": (HollowTube(ALU, shear_factor="cowper"), {"d": 0.05, "t": 0.004}),
    "SolidCircle": (SolidCircle(ALU, shear_factor="cowper"), {"d": 0.03}),
    "SolidRectangle": (SolidRectangle(ALU, shear_factor="cowper"), {"b": 0.02, "h": 0.05}),
    "HollowRectangle": (HollowRectangle(ALU, shear_factor=0.4), {"b": 0.04, "h": 0.06, "t": 0.003}),
    "UserSection": (UserSection(_user_rectangle, {"b": "b", "h": "h"}), {"b": 0.02, "h": 0.05}),
}


@pytest.mark.parametrize("case", list(FD_CASES))
def test_property_derivatives_against_central_differences(case):
    section, v = FD_CASES[case]
    names = list(v)
    x = ca.SX.sym("x", len(names))
    p = section.evaluate({n: x[i] for i, n in enumerate(names)})
    keys = ("EA", "EI", "rhoA", "rhoI", "c_shear", "c")
    out = ca.vertcat(*[p[k] for k in keys])
    f = ca.Function("f", [x], [out])
    J = np.asarray(ca.Function("J", [x], [ca.jacobian(out, x)])(list(v.values())))
    x0 = np.array(list(v.values()))
    for j in range(len(names)):
        e = np.zeros(len(names))
        e[j] = 1e-6 * x0[j]
        fd = (np.asarray(f(x0 + e)) - np.asarray(f(x0 - e))).ravel() / (2 * e[j])
        scale = np.abs(J[:, j]) + 1e-30
        np.testing.assert_array_less(np.abs(fd - J[:, j]) / scale, 1e-6, err_msg=f"{case} d/d{names[j]}")
    assert np.all(np.abs(J[:3]).sum(axis=1) > 0)          # EA, EI, rhoA depend on the parameters


def test_user_section_equals_the_built_in_rectangle():
    v = {"b": 0.02, "h": 0.05}
    user = UserSection(_user_rectangle, {"b": 0.02, "h": 0.05}, E=STEEL.E).evaluate(v)
    rect = SolidRectangle(STEEL, shear_factor=5 / 6).evaluate(v)
    for key in ("EA", "EI", "c_shear", "rhoA", "rhoI", "c", "A", "I"):
        assert float(user[key]) == pytest.approx(float(rect[key]), rel=1e-14), key


# -- a cantilever with a rectangle: h is the in-plane height -------------------------------

def rectangle_cantilever(tip_mass: float, n_el: int = 4, L: float = 0.6) -> Model:
    model = Model(gravity=(0.0, -9.81))
    model.add_design_variable("b", unit="mm")
    model.add_design_variable("h", unit="mm")
    for i in range(n_el + 1):
        model.add_node(f"N{i}", L * i / n_el, 0.0)
    sec = SolidRectangle(STEEL, b="b", h="h")
    for i in range(n_el):
        model.add_beam(f"e{i}", f"N{i}", f"N{i + 1}", sec)
    if tip_mass:
        model.add_point_mass("tip", f"N{n_el}", tip_mass)
    model.pin_ground("N0")
    model.prescribe_rotation("N0", lambda t: 0 * t)
    return model


def static_tip(model, design) -> float:
    sim = Simulator(assemble(model), [0.0, 1e-3])
    q, _ = sim.static_equilibrium(design)
    tip = model.node_names[-1]
    return -(q[model.dof(tip + ".y")] - model.nodes[tip].y)


def test_rectangle_cantilever_tip_load_is_PL3_over_3EI():
    """Tip load P = m g by superposition (the beam's own weight subtracted), h in the plane."""
    L, b, h, m = 0.6, 0.02, 0.05, 1.0           # sags L/37000 and L/6000: (delta/L)^2 < 3e-8
    P, EI = m * 9.81, STEEL.E * b * h**3 / 12
    for design, EI_expected in (([b, h], EI), ([h, b], STEEL.E * h * b**3 / 12)):
        delta = static_tip(rectangle_cantilever(m), design) - static_tip(rectangle_cantilever(0.0), design)
        assert delta == pytest.approx(P * L**3 / (3 * EI_expected), rel=1e-6)
    # the in-plane dimension is h: swapping b and h softens the beam by (h/b)^2 = 6.25
    soft = static_tip(rectangle_cantilever(m), [h, b]) - static_tip(rectangle_cantilever(0.0), [h, b])
    assert soft / (P * L**3 / (3 * EI)) == pytest.approx((h / b) ** 2, rel=1e-6)


# -- two design variables per element ------------------------------------------------------

@pytest.fixture(scope="module")
def tiny():
    return load_problem_module(str(TINY))


def test_tube_with_diameter_and_wall_simulates_and_its_mass_is_the_closed_form(tiny):
    pb = tiny.build()
    assert pb.design_names == ["d_root", "t", "d_tip"] and pb.units == ["mm", "mm", "cm"]
    np.testing.assert_array_equal(pb.design0, [40e-3, 3e-3, 3e-2])          # from the variables, in SI
    np.testing.assert_allclose(pb.lower, [10e-3, 0.5e-3, 1e-2], rtol=1e-15)
    system = assemble(pb.model)
    L, rho = pb.params["length"], 2700.0
    d = np.array([0.045, 0.0032, 0.025])

    def closed(d_root, t, d_tip):                 # rho pi t (d - t) per length; two beams of L/3 at the root
        return rho * math.pi * (t * (d_root - t) * 2 * L / 3 + t * (d_tip - t) * L / 3)

    assert float(system.structural_mass(d)) == pytest.approx(closed(*d), rel=1e-14)
    x = ca.SX.sym("x", 3)
    grad = np.asarray(ca.Function("g", [x], [ca.gradient(system.structural_mass(x), x)])(d)).ravel()
    t = d[1]
    expected = rho * math.pi * np.array([t * 2 * L / 3, (d[0] - 2 * t) * 2 * L / 3 + (d[2] - 2 * t) * L / 3,
                                         t * L / 3])
    np.testing.assert_allclose(grad, expected, rtol=1e-13)
    props = np.asarray(system.element_props(d))
    stress = np.asarray(system.element_stress(d))
    for k, dk in enumerate((d[0], d[0], d[2])):
        ref = HollowTube(ALU).evaluate({"d": dk, "t": d[1]})
        np.testing.assert_allclose(props[:5, k], [ref[n] for n in ("EA", "EI", "c_shear", "rhoA", "rhoI")], rtol=1e-15)
        np.testing.assert_allclose(stress[:, k], [ref["A"], ref["I"], dk / 2], rtol=1e-15)
    # a uniform tube (d_tip = d_root) starts from the static sag w L^4 / (8 EI), w = rho A g, then swings
    uniform = np.array([0.045, 0.0032, 0.045])
    traj = Simulator(system, pb.time_grid(0.02), pb.rho_inf, pb.start).run(uniform)
    assert np.all(np.isfinite(traj.q))
    sec = HollowTube(ALU).evaluate({"d": 0.045, "t": 0.0032})
    tip = pb.model.node_dofs("N3")
    assert -traj.q[0, tip[1]] == pytest.approx(sec["rhoA"] * 9.81 * L**4 / (8 * sec["EI"]), rel=1e-6)
    theta = pb.params["omega"] * 0.02**2 / (2 * pb.params["T"])            # root angle at t = 0.02 s, rad
    assert abs(traj.q[-1, tip[1]] - L * math.sin(theta)) < 1e-4           # lifted with the root: 9.6 mm


def test_dynamic_sensitivities_in_diameter_and_wall_match_central_differences(tiny):
    """The constraint's exact design derivatives (forward and adjoint) through HollowTube(d, t);
    measured worst relative error 6.2e-9 at this design."""
    from casmbs.design.sensitivities import check_gradients

    pb = tiny.build()
    rows = check_gradients(pb, "radial", np.array([0.03, 0.0015, 0.02]), step=1e-4)
    assert {r["variable"] for r in rows} == {"d_root", "t", "d_tip"}
    assert max(r["max_rel_error"] for r in rows) < 1e-6


# -- bad input, named ----------------------------------------------------------------------

def _tube_model(section, **var) -> Model:
    model = Model()
    for name, kw in var.items():
        model.add_design_variable(name, **kw)
    model.add_node("A", 0.0, 0.0)
    model.add_node("B", 0.5, 0.0)
    model.add_beam("e0", "A", "B", section)
    model.pin_ground("A")
    return model


@pytest.mark.parametrize("section,message", [
    (HollowTube(ALU, d=0.02, t=0.01), r"beam 'e0' \(HollowTube\): wall thickness t = 0\.01 m must be < d/2 = 0\.01 m"),
    (HollowTube(ALU, d=0.02, t=-0.001), r"beam 'e0' \(HollowTube\): wall thickness must be > 0 m, got -0\.001"),
    (SolidRectangle(ALU, b=0.0, h=0.05), r"beam 'e0' \(SolidRectangle\): width must be > 0 m, got 0\.0"),
    (HollowRectangle(ALU, b=0.04, h=0.01, t=0.005), r"beam 'e0' \(HollowRectangle\): wall thickness t = 0\.005 m "
                                                    r"must be < min\(b, h\)/2 = 0\.005 m"),
    (SolidCircle(ALU), r"beam 'e0': section SolidCircle parameter 'd' not given"),
    (SolidCircle(ALU, d="dd"), r"beam 'e0': unknown design variable 'dd' for diameter d \(known: none\)"),
    (HollowTube(ALU, d=0.05, t=0.004, shear_factor=-1.0), r"shear_factor must be > 0, 'cowper' or None, got -1\.0"),
    (HollowRectangle(ALU, b=0.04, h=0.06, t=0.003, shear_factor="cowper"), r"no Cowper factor for this section"),
    (UserSection(lambda p: (1.0, 2.0), {"x": 0.1}), r"UserSection: function must return \(EA, EI, GA_s, rhoA, rhoI, c\)"),
])
def test_bad_section_is_named_before_any_build(section, message):
    with pytest.raises(InputError, match=message):
        _tube_model(section).validate()


def test_bounds_that_admit_no_valid_section_are_named():
    model = _tube_model(HollowTube(ALU, d="d", t="t"), d=dict(lower=10, upper=20, start=15, unit="mm"),
                        t=dict(lower=12, upper=15, start=13, unit="mm"))
    with pytest.raises(InputError, match=r"beam 'e0' \(HollowTube\): the bounds admit no valid section: at the most "
                                         r"favourable corner d = 0\.02 m, t = 0\.012 m, wall thickness"):
        DesignProblem("p", model, 1e-3, 0.5, "static")


def test_design_variable_input_is_named():
    model = Model()
    model.add_design_variable("d")                    # today's call, a name only
    with pytest.raises(InputError, match=r"design variable 'd': defined twice"):
        model.add_design_variable("d")
    with pytest.raises(InputError, match=r"design variable 'x': unknown unit 'inch'"):
        model.add_design_variable("x", unit="inch")
    with pytest.raises(InputError, match=r"design variable 'x': start 70 mm is outside its bounds \[10, 60\] mm"):
        model.add_design_variable("x", lower=10, upper=60, start=70, unit="mm")
    with pytest.raises(InputError, match=r"design variable 'x': lower bound must be > 0 mm, got 0 mm"):
        model.add_design_variable("x", lower=0, upper=60, unit="mm")
    with pytest.raises(InputError, match=r"design variable 't': no start value"):
        DesignProblem("p", _tube_model(HollowTube(ALU, d=0.05, t="t"), t=dict(lower=1, upper=4)), 1e-3, 0.5, "static")
    with pytest.raises(InputError, match=r"beam 'e0': parameter 'd' given twice \(section: 0\.05, beam: 'd'\)"):
        m = _tube_model(HollowTube(ALU, d=0.05, t=0.004), d={})
        m.beams[0] = type(m.beams[0])("e0", "A", "B", m.beams[0].section, design={"d": "d"})
        m.validate()


def _simulate(tmp_path, design, *extra, command="simulate"):
    out = tmp_path / "out"
    args = [command, str(TINY), "--design", design, "--out", str(out), *extra]
    return main(args), out


def test_cli_design_by_name_and_in_order(tmp_path, capsys):
    rc, out = _simulate(tmp_path / "named", "d_root=45,t=2")
    assert rc == 0, capsys.readouterr().err
    s = json.loads((out / "summary.json").read_text())
    assert s["design"] == {"d_root": 45.0, "t": 2.0, "d_tip": 3.0}          # d_tip keeps its start, in cm
    assert s["design_units"] == {"d_root": "mm", "t": "mm", "d_tip": "cm"}
    assert "design_mm" not in s                                             # not every variable is in mm
    assert s["design_si"] == pytest.approx([0.045, 0.002, 0.03], rel=1e-15)
    assert (out / "paths.png").is_file() and (out / "deformed.png").is_file()
    rc, out = _simulate(tmp_path / "positional", "45,2,3.5")
    assert rc == 0
    s2 = json.loads((out / "summary.json").read_text())
    assert s2["design_si"] == pytest.approx([0.045, 0.002, 0.035], rel=1e-15)
    assert s2["mass_kg"] > s["mass_kg"]
    assert "d_root = 45 mm, t = 2 mm, d_tip = 3.5 cm" in capsys.readouterr().out


@pytest.mark.parametrize("design,extra,command,expected", [
    ("d_root=45,dd=2", (), "simulate", "--design: unknown design variable 'dd' (known: d_root, t, d_tip)"),
    ("d_root=45,t=2,t=3", (), "simulate", "--design: design variable 't' given twice"),
    ("d_root=45,2,3", (), "simulate", "give every value by name (name=value) or every value in order"),
    ("45,2", (), "simulate", "expected 3 values (d_root, t, d_tip) in their units (d_root [mm], t [mm], d_tip [cm])"),
    ("d_root=45,t=0", (), "simulate", "--design 't': wall thickness must be > 0 mm, got 0 mm"),
    ("d_root=20,t=12", (), "simulate", "wall thickness t = 0.012 m must be < d/2 = 0.01 m"),
    ("t=5", ("--formulation", "radial", "--method", "nested"), "solve",
     "start design 't': 5 mm is outside its bounds [0.5, 4] mm"),
    ("d_tip=7", ("--formulation", "radial", "--method", "nested"), "solve",
     "start design 'd_tip': 7 cm is outside its bounds [1, 6] cm"),
])
def test_cli_bad_design_is_named_and_exits_2(tmp_path, capsys, design, extra, command, expected):
    rc, out = _simulate(tmp_path, design, *extra, command=command)
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("error: ")
    assert expected in err, err
    assert not out.exists()
