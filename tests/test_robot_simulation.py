"""The 2-dof robot (problems/robot_2dof.py): static sag, the paper's designs on their
constraint boundaries, mesh and step convergence, fast = careful stepper, and the CLI.
"""
from __future__ import annotations

import json
import math
import subprocess
import sys
from importlib.metadata import entry_points

import casadi as ca
import numpy as np
import pytest

from casmbs.fem.assembly import assemble
from casmbs.design.responses import constraint_values, simulator_for
from casmbs.fem.sections import Material, TubeSection
from casmbs.dynamics.simulate import Simulator

# -- static sag at t = 0 against beam theory ------------------------------------------------

_GAUSS_X, _GAUSS_W = np.polynomial.legendre.leggauss(4)   # exact for the cubic integrands below


def cantilever_response(L, EI, EA, p_t, p_a, P_t, P_a, C=0.0):
    """Clamped stepped cantilever of length L [m], equal segments j with bending and axial
    stiffness EI[j] [N m^2], EA[j] [N] and uniform loads p_t[j] (transverse), p_a[j] (axial) [N/m];
    end force (P_t, P_a) [N] and end moment C [N m, ccw]. Returns the end's transverse
    deflection v [m], rotation th [rad] and elongation u [m] by the unit-load method::

        M(x) = C + P_t (L - x) + int_x^L p_t(s) (s - x) ds,    N(x) = P_a + int_x^L p_a(s) ds
        v = int_0^L M (L - x) / EI dx,   th = int_0^L M / EI dx,   u = int_0^L N / EA dx
    """
    n = len(EI)
    edges = np.linspace(0.0, L, n + 1)

    def M(x):
        out = C + P_t * (L - x)
        for j in range(n):
            lo = np.maximum(x, edges[j])
            out = out + np.where(edges[j + 1] > lo, p_t[j] * ((edges[j + 1] - x) ** 2 - (lo - x) ** 2) / 2, 0.0)
        return out

    def N(x):
        out = P_a + 0 * x
        for j in range(n):
            lo = np.maximum(x, edges[j])
            out = out + np.where(edges[j + 1] > lo, p_a[j] * (edges[j + 1] - lo), 0.0)
        return out

    v = th = u = 0.0
    for j in range(n):
        a, b = edges[j], edges[j + 1]
        x, w = a + (b - a) * (_GAUSS_X + 1) / 2, _GAUSS_W * (b - a) / 2
        v += np.sum(w * M(x) * (L - x)) / EI[j]
        th += np.sum(w * M(x)) / EI[j]
        u += np.sum(w * N(x)) / EA[j]
    return v, th, u


def _cross(a, b) -> float:
    return a[0] * b[1] - a[1] * b[0]


def hand_sag(params: dict, design) -> np.ndarray:
    """(dxA, dyA, dxtip, dytip) [m] of the static sag at t = 0 by linear beam theory.

    Rigid configuration at t = 0: link 1 at phi1 = theta1 = 120 deg, link 2 at
    phi2 = theta1 - theta2 = -30 deg (robot-benchmark.md item 1); unit vectors
    e_i = (cos phi_i, sin phi_i) along and n_i = (-sin phi_i, cos phi_i) across link i;
    gravity g = (0, -9.81) m/s^2; mu_k = rho A(d_k) [kg/m] on the half-link of d_k.

    * Link 2 (d3 at the elbow, d4 at the tip) is clamped at A: its root rotation is
      prescribed (in the inertial frame for hinge_a_drive = "ground") and its root
      position is A's. Loads: its own weight (mu3 g, mu4 g) and the tip mass m_tip g,
      split into components along n2 and e2. Its tip moves relative to A by v2 n2 + u2 e2.
    * Link 1 (d1 at the base, d2 at A) is clamped at the base (pin + prescribed theta1).
      With the "ground" drive, the moment of link 2's loads about A is taken by link 2's
      prescribed rotation (a reaction from the ground), so link 1 receives at A only the
      force W = (m_A + m_tip + mu3 L/2 + mu4 L/2) g. A moves by dA = v1 n1 + u1 e1 and
      link 1's end rotation is not passed on (A is a pure pin for link 1).
    * With hinge_a_drive = "elbow_motor" (not the paper's) link 2's root rotation is
      link 1's end rotation plus the motor angle: link 1 also carries the moment
      C_A = sum (r - r_A) x F of link 2's loads, and its end rotation th1 turns link 2
      rigidly: the tip gets th1 L n2 in addition.
    * dtip = dA (+ th1 L n2) + v2 n2 + u2 e2; the outputs are flexible minus rigid
      positions, i.e. (dA, dtip).
    """
    p = params
    L, gv = p["link_length"], np.array([0.0, -p["gravity"]])
    section = TubeSection(Material(p["E"], p["nu"], p["rho"]), p["wall_ratio"])
    EI = [p["E"] * section.inertia(d) for d in design]
    EA = [p["E"] * section.area(d) for d in design]
    mu = [p["rho"] * section.area(d) for d in design]
    phi1 = math.radians(p["theta1_0_deg"])
    phi2 = phi1 - math.radians(p["theta2_0_deg"])
    e1, e2 = np.array([math.cos(phi1), math.sin(phi1)]), np.array([math.cos(phi2), math.sin(phi2)])
    n1, n2 = np.array([-e1[1], e1[0]]), np.array([-e2[1], e2[0]])

    v2, _, u2 = cantilever_response(L, EI[2:], EA[2:], [mu[2] * gv @ n2, mu[3] * gv @ n2],
                                    [mu[2] * gv @ e2, mu[3] * gv @ e2], p["mass_tip"] * gv @ n2,
                                    p["mass_tip"] * gv @ e2)
    W = (p["mass_A"] + p["mass_tip"] + (mu[2] + mu[3]) * L / 2) * gv
    motor = p["hinge_a_drive"] == "elbow_motor"
    C_A = (_cross(L * e2, p["mass_tip"] * gv) + _cross(0.25 * L * e2, mu[2] * L / 2 * gv)
           + _cross(0.75 * L * e2, mu[3] * L / 2 * gv)) if motor else 0.0
    v1, th1, u1 = cantilever_response(L, EI[:2], EA[:2], [mu[0] * gv @ n1, mu[1] * gv @ n1],
                                      [mu[0] * gv @ e1, mu[1] * gv @ e1], W @ n1, W @ e1, C_A)
    dA = v1 * n1 + u1 * e1
    dtip = dA + v2 * n2 + u2 * e2 + (th1 * L * n2 if motor else 0.0)
    return np.concatenate([dA, dtip])


SAG_DESIGNS_MM = {"start 50 mm": [50.0, 50.0, 50.0, 50.0], "Table 1 EQSL": [45.40, 32.76, 37.99, 26.83]}


@pytest.mark.parametrize("drive", ["ground", "elbow_motor"])
@pytest.mark.parametrize("design_mm", list(SAG_DESIGNS_MM.values()), ids=list(SAG_DESIGNS_MM))
@pytest.mark.parametrize("gravity_scale", [1e-3, 1.0], ids=["linear", "full-gravity"])
def test_static_sag_matches_beam_theory(robot, drive, design_mm, gravity_scale):
    g = robot.PARAMS["gravity"] * gravity_scale
    pb = robot.build(hinge_a_drive=drive, gravity=g)
    design = np.array(design_mm) * 1e-3
    sim = Simulator(assemble(pb.model), pb.time_grid(pb.h), pb.rho_inf, pb.start)
    q, _ = sim.static_equilibrium(design)
    fe = np.asarray(pb.output_function(["dxA", "dyA", "dxtip", "dytip"])(q, 0.0)).ravel()
    hand = hand_sag(pb.params, design)
    err = np.max(np.abs(fe - hand)) / np.max(np.abs(hand))
    if gravity_scale < 1:
        # cubic Hermite elements with consistent loads are nodally exact in linear statics;
        # what remains is geometric nonlinearity, proportional to the load: 8e-4 at full
        # gravity, so 1e-6 here (measured <= 8.2e-7); bound 1e-5
        assert err < 1e-5, f"relative error {err:.2e}"
    else:
        # geometric nonlinearity of the full sag (axial force times deflection, load rotation):
        # measured <= 8.2e-4 of the largest deflection; bound 0.5 % (the issue allows ~2 %)
        assert err < 5e-3, f"relative error {err:.2e}"
    # the fast path's initial state is this static equilibrium (robot-benchmark.md item 4)
    x0 = np.asarray(sim.initial_state(design)).ravel()
    # two Newton solutions of one system: roundoff (1e-12 m on ~1 m coordinates)
    assert np.max(np.abs(x0[sim.layout.slices()["q"]] - q)) < 1e-12


# -- the paper's designs on their constraint boundaries -------------------------------------

TABLE_ROWS = [("eq22", "EQSL"), ("eq22", "integrated"), ("eq23", "EQSL"), ("eq23", "integrated")]


@pytest.fixture(scope="module")
def robot_curves(robot):
    """(instants [s], measure at the instants [mm]) of a paper design, cached per (variant, formulation, row).

    Variants: the problem file's defaults; the mesh doubled (n_sub x 2); the step halved (h / 2);
    the tip held at D(T) after T (the convention check ``tip_held_after_T``).
    """
    P = robot.PARAMS
    variants = {"default": {}, "mesh x2": {"n_sub": 2 * P["n_sub"]}, "h / 2": {"h": P["h"] / 2},
                "held": {"hold_after_T": True}}
    problems, sims, cache = {}, {}, {}

    def get(variant, form, row):
        key = (variant, form, row)
        if key not in cache:
            if variant not in problems:
                problems[variant] = robot.build(**variants[variant])
            pb = problems[variant]
            if (variant, form) not in sims:
                sims[variant, form] = simulator_for(pb, form)
            design = np.array(robot.REFERENCE[form][row]["design_mm"]) * 1e-3
            traj = sims[variant, form].run(design)
            assert traj.stats["path"] == "fast"
            t, vals = constraint_values(pb, form, traj)
            cache[key] = (np.asarray(t), 1e3 * np.asarray(vals))
        return cache[key]

    return get


@pytest.fixture(scope="module")
def robot_maxima(robot_curves):
    """max over the formulation's instants of its measure [mm] (see robot_curves)."""
    return lambda variant, form, row: float(np.max(robot_curves(variant, form, row)[1]))


@pytest.mark.parametrize("form,row", TABLE_ROWS, ids=[f"{f}-{r}" for f, r in TABLE_ROWS])
def test_paper_design_sits_on_its_constraint(robot_maxima, form, row):
    """An optimum of a mass minimization sits on its constraint: max measure = 1 mm.
    Measured 0.9839 / 0.9820 (eq22, at t = 0.12 s), 0.9764 / 0.9717 (eq23, at t = 0.11 s), the
    same to 1e-6 mm with the tip held after T (the maxima lie before T); Exudyn gives 0.98390
    and 0.97640 for the EQSL rows (scripts/exudyn_robot.py)."""
    # 5 %: robot-benchmark.md ("a correct casmbs model must show the same, within 5 %")
    assert robot_maxima("default", form, row) == pytest.approx(1.0, rel=0.05)


@pytest.mark.parametrize("row", ["EQSL", "integrated"])
def test_paper_eq22_design_is_also_near_its_limit_at_the_horizon_end(robot_curves, row):
    """Eq. (21) over the whole of [0, 0.66] s (the default): the arm starts a second sweep after
    T = 0.5 s and the Eq. (22) measure of the paper's designs rises again to 0.9662 mm (EQSL row)
    and 0.9672 mm (integrated row) at t = 0.66 s, a second instant near the 1 mm limit. With the
    tip held at D(T) the largest value after T is 0.2943 / 0.2932 mm (the arm settles). Measured
    with this fixture; bounds: within 5 % of 1 mm (as above), and below 0.5 mm when held."""
    t, v = robot_curves("default", "eq22", row)
    assert t[-1] == pytest.approx(0.66) and v[-1] == pytest.approx(1.0, rel=0.05)
    th, vh = robot_curves("held", "eq22", row)
    np.testing.assert_array_equal(th, t)
    before = t <= 0.5 + 1e-12
    np.testing.assert_allclose(vh[before], v[before], rtol=1e-9, atol=1e-12)   # same path up to T
    assert vh[~before].max() < 0.5


def test_tip_path_is_eq21_over_the_whole_horizon_by_default(robot):
    """The default applies Eq. (21) on all of [0, 0.66] s; hold_after_T=True holds D(T) after T."""
    P = robot.PARAMS
    T, a = P["T"], P["amplitude"]
    for hold in (False, True):
        p = dict(P, hold_after_T=hold)
        tip = robot.rigid_angles(p)[2]
        tip0 = np.asarray(ca.evalf(tip(0.0))).ravel()
        for t in (0.25, 0.5, 0.58, 0.66):
            D = a / T * (t - T / (2 * math.pi) * math.sin(2 * math.pi * t / T))   # Eq. (21)
            want = a if (hold and t > T) else D
            got = np.asarray(ca.evalf(tip(t))).ravel() - tip0
            np.testing.assert_allclose(got, [want, want], rtol=0, atol=1e-14)
    assert P["hold_after_T"] is False


@pytest.mark.parametrize("variant", ["mesh x2", "h / 2"])
@pytest.mark.parametrize("form,row", TABLE_ROWS, ids=[f"{f}-{r}" for f, r in TABLE_ROWS])
def test_maxima_converged_in_mesh_and_step(robot_maxima, form, row, variant):
    """The default mesh and step are converged (robot-benchmark.md item 6): measured changes
    <= 5e-5 (mesh x 2) and <= 4e-4 (h / 2); bound 1 % (the issue's)."""
    ref = robot_maxima("default", form, row)
    assert robot_maxima(variant, form, row) == pytest.approx(ref, rel=0.01)


# -- the two steppers ----------------------------------------------------------------------

def test_fast_path_equals_careful_path(robot):
    pb = robot.build(**robot.SMALL)
    sim = simulator_for(pb, "eq22")
    design = np.array(robot.REFERENCE["eq22"]["EQSL"]["design_mm"]) * 1e-3
    fast, careful = sim.run(design), sim.run(design, careful=True)
    assert (fast.stats["path"], careful.stats["path"]) == ("fast", "careful")

    def rel(name):
        a, b = getattr(fast, name), getattr(careful, name)
        return np.max(np.abs(a - b)) / np.max(np.abs(b))

    # both solve the same step equations to NEWTON_ABSTOL = 1e-11 (scaled residual): measured
    # 2.5e-15 (q) and 1.5e-12 (v); bound 1e-9 (the issue's)
    assert rel("q") < 1e-9
    assert rel("v") < 1e-9
    # acc and lam are q divided by beta h^2 (Eqs. 4-5; 1/(beta h^2) = 4.4e5 here), which
    # amplifies the Newton stopping difference: measured 1.2e-9 (acc), 4.3e-11 (lam); bound 1e-6
    assert rel("acc") < 1e-6
    assert rel("lam") < 1e-6
    c_fast = constraint_values(pb, "eq22", fast)[1]
    c_careful = constraint_values(pb, "eq22", careful)[1]
    assert np.max(np.abs(c_fast - c_careful)) < 1e-9 * np.max(c_careful)


# -- the command line ----------------------------------------------------------------------

def test_cli_simulate_writes_summary(robot, robot_file, tmp_path):
    scripts = {ep.name: ep.value for ep in entry_points(group="console_scripts")}
    assert scripts.get("casmbs") == "casmbs.cli:main"
    # the console script's own function, in a fresh interpreter (independent of PATH)
    proc = subprocess.run([sys.executable, "-m", "casmbs.cli", "simulate", str(robot_file), "--out", "tmp"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((tmp_path / "tmp" / "summary.json").read_text())
    for key in ("design_mm", "mass_kg", "max_constraint_mm", "steps", "wall_time_s"):
        assert key in summary, key
    P = robot.PARAMS
    assert summary["design_mm"] == pytest.approx([1e3 * P["d0"]] * 4, rel=1e-12)
    # tube mass rho (L/2) (pi/4) (1 - 0.8^2) sum d^2 (robot-benchmark.md: 229.0 sum d^2 kg)
    mass = P["rho"] * P["link_length"] / 2 * math.pi / 4 * (1 - (1 - 2 * P["wall_ratio"]) ** 2) * 4 * P["d0"] ** 2
    assert summary["mass_kg"] == pytest.approx(mass, rel=1e-12)
    assert summary["steps"] == round(max(P["eq22_t_end"], P["eq23_t_end"]) / P["h"])
    assert summary["wall_time_s"] > 0
    assert set(summary["max_constraint_mm"]) == {"eq22", "eq23"}
    # the same simulation in this process: identical arithmetic, roundoff only
    pb = robot.build()
    sim = simulator_for(pb, "eq22")
    expected = 1e3 * float(np.max(constraint_values(pb, "eq22", sim.run(pb.design0))[1]))
    assert summary["max_constraint_mm"]["eq22"] == pytest.approx(expected, rel=1e-9)
    # 50 mm tubes are feasible: measured 0.609319 mm; Exudyn (scripts/exudyn_robot.py, ANCF cable, same
    # mesh and step) 0.609264 mm (9.0e-5 relative); bound 3e-4, about 3x
    assert summary["max_constraint_mm"]["eq23"] == pytest.approx(0.609264, rel=3e-4)
