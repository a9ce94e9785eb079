"""The paper's 2-dof robot (section 8) with link 2 as a plane-stress domain of densities.

Link 1 is the aluminium tube of problems/robot_2dof.py, fixed at the integrated optimum of the
paper's Table 1 (d1 = 45.44 mm, d2 = 32.69 mm, wall 0.1 d). Link 2 is a rectangle of the link's
length (0.6 m) and depth ``height`` (m), ``thickness`` (m) out of the plane, meshed ``nx x ny``
plane-stress Q4 elements (:mod:`casmbs.fem.plane_stress`), one density per element
(:mod:`casmbs.design.topology`: SIMP p = ``penal``, ``E_min``, the x^6 mass interpolation below
0.1, a density filter of radius ``r_min`` element sizes). Its root edge follows hinge A's node
(a rigid spider, :mod:`casmbs.fem.interface`), whose absolute rotation is prescribed as in the
robot (the rigid inverse kinematics of Eq. 21); the end effector (1 kg) sits on the master node of a
distributing spider over the tip edge, at the link's axis. Point mass 2 kg at hinge A, gravity.

Formulation ``eq22``: ``sqrt(dyA^2 + dytip^2) <= limit`` at t = 0, 0.01, ..., 0.66 s, the
deviations from the ideal rigid positions of Eq. (21) (as in robot_2dof.py). Objective: the
link's interpolated mass (kg), the Model's default.

Reference: none published for this layout problem (issue 27); the sized tube of Table 1 weighs
0.4963 kg on link 2 (d3 = 38.08 mm, d4 = 26.78 mm, wall 0.1 d). Expected: a design that meets the limit
with less mass than that tube (not yet solved: needs the large-scale driver of issue 26).
"""
from __future__ import annotations

import math
from pathlib import Path

import casadi as ca
import numpy as np

from casmbs.design.problem import DesignProblem, Formulation, load_problem_module, parse_overrides
from casmbs.design.topology import add_density_design
from casmbs.dynamics.kinematics import forward
from casmbs.errors import InputError
from casmbs.fem import interface
from casmbs.fem.mesh2d import quadrilateral
from casmbs.fem.model import Model
from casmbs.fem.sections import Material, TubeSection

PARAMS = {
    "link_length": 0.6,          # m
    "E": 72e9,                   # Pa
    "nu": 0.3,                   # -
    "rho": 2700.0,               # kg/m^3
    "wall_ratio": 0.1,           # link 1: wall thickness / outer diameter
    "d1": 0.04544,               # m, link 1 root half (paper Table 1, integrated)
    "d2": 0.03269,               # m, link 1 outer half
    "mass_A": 2.0,               # kg
    "mass_tip": 1.0,             # kg
    "gravity": 9.81,             # m/s^2 along -y
    "theta1_0_deg": 120.0,       # deg
    "theta2_0_deg": 150.0,       # deg
    "theta2_reading": "clockwise",
    "T": 0.5,                    # s
    "amplitude": 0.5,            # m
    "hold_after_T": False,
    "h": 5e-4,                   # s
    "rho_inf": 0.5,
    "eq22_t_end": 0.66,          # s
    "eq23_t_end": 0.5,           # s (unused; the robot's kinematics checks reach up to it)
    "output_dt": 0.01,           # s
    "limit": 1e-3,               # m
    "height": 0.06,              # m, depth of the link-2 domain
    "thickness": 0.01,           # m, out of the plane
    "nx": 40,                    # elements along link 2
    "ny": 4,                     # elements across
    "penal": 3.0,                # SIMP exponent
    "E_min": 1e-6,               # relative void stiffness (dynamics: well above the 88-line's 1e-9)
    "r_min": 1.5,                # filter radius in element sizes (the larger edge)
    "x_start": 0.5,              # start density
    "x_min": 1e-3,               # density lower bound
    "tip_spider": "distributing",  # "rigid": the end effector a rigid flange over the tip edge
    "density_map": "model",      # "outside": the Model's variables are the physical densities, the filter and
                                 # projection applied by casmbs/design/topology_continuation.py (no recompiling)
}
SMALL = {"h": 2e-3, "eq22_t_end": 0.2, "eq23_t_end": 0.2, "output_dt": 0.02, "nx": 8, "ny": 2}
REFERENCE = {"source": "none published (issue 27); the tube of paper Table 1 for comparison",
             "tube_link2_mass_kg": 0.4963}


def _robot(p: dict):
    """The robot file's kinematics (``rigid_angles``), shared so that both problems follow the same path."""
    robot = load_problem_module(str(Path(__file__).with_name("robot_2dof.py")))
    return robot.rigid_angles(p)


def build(**overrides) -> DesignProblem:
    """The robot with a continuum link 2; ``overrides`` are PARAMS names. Solves nothing."""
    p = parse_overrides(PARAMS, overrides)
    for key in ("height", "thickness", "h", "limit", "r_min"):
        if not (isinstance(p[key], (int, float)) and p[key] > 0):
            raise InputError(f"option {key!r}: must be > 0, got {p[key]!r}")
    size = max(p["link_length"] / p["nx"], p["height"] / p["ny"])
    if p["r_min"] < 1.0:
        raise InputError(f"option 'r_min': the filter radius is in element sizes and must be >= 1, got "
                         f"{p['r_min']!r} ({p['r_min'] * size:g} m, below the element size {size:g} m)")
    if p["density_map"] not in ("model", "outside"):
        raise InputError(f"option 'density_map': must be 'model' or 'outside', got {p['density_map']!r}")
    L = p["link_length"]
    th1, phi2_0, tip, angles = _robot(p)
    mat = Material(p["E"], p["nu"], p["rho"])
    model = Model(gravity=(0.0, -p["gravity"]))
    # link 1: two tube beams, fixed diameters
    pts = [(0.0, 0.0), (0.5 * L * math.cos(th1), 0.5 * L * math.sin(th1)), (L * math.cos(th1), L * math.sin(th1))]
    for i, (x, y) in enumerate(pts):
        model.add_node(f"L1_{i}", x, y, th1)
    section = TubeSection(mat, p["wall_ratio"])
    model.add_beam("L1_e0", "L1_0", "L1_1", section, diameter=p["d1"])
    model.add_beam("L1_e1", "L1_1", "L1_2", section, diameter=p["d2"])
    # link 2: a plane-stress rectangle along phi2_0 from hinge A, its masters at both ends of the axis
    A = np.array(pts[2])
    e, n = np.array([math.cos(phi2_0), math.sin(phi2_0)]), np.array([-math.sin(phi2_0), math.cos(phi2_0)])
    Hh = 0.5 * p["height"]
    corners = [A - Hh * n, A + L * e - Hh * n, A + L * e + Hh * n, A + Hh * n]
    mesh = quadrilateral(corners, p["nx"], p["ny"])
    model.add_node("L2_0", *A, phi2_0)
    model.add_node("L2_tip", *(A + L * e), phi2_0)
    model.add_continuum_body("link2", mesh, p["E"], p["nu"], p["rho"], p["thickness"])
    s = (mesh.X - A) @ e
    root = [f"link2.n{i}" for i in np.nonzero(np.isclose(s, 0.0, atol=1e-12))[0]]
    end = [f"link2.n{i}" for i in np.nonzero(np.isclose(s, L, atol=1e-12))[0]]
    model.add_joint(interface.RigidSpider("L2_0", root, "link2 root spider"))
    model.add_joint(interface.RigidSpider("L2_tip", end, "link2 tip spider") if p["tip_spider"] == "rigid" else
                    interface.DistributingSpider("L2_tip", end, name="link2 tip spider"))
    # the radius from the mesh's own element size (the filter's check), not from L / nx: r_min = 1 is allowed
    add_density_design(model, "link2", p["r_min"] * mesh.element_size(), start=p["x_start"], x_min=p["x_min"],
                       p=p["penal"], E_min=p["E_min"], outside=p["density_map"] == "outside")
    model.add_point_mass("hinge_A", "L1_2", p["mass_A"])
    model.add_point_mass("tip", "L2_tip", p["mass_tip"])
    model.pin_ground("L1_0", "base pin")
    model.prescribe_rotation("L1_0", lambda t: angles(t)[0], "theta1(t)")
    model.hinge("L1_2", "L2_0", "hinge A")
    model.prescribe_rotation("L2_0", lambda t: angles(t)[1], "link-2 absolute angle(t)")

    ia, it = model.node_dofs("L1_2"), model.node_dofs("L2_tip")

    def ideal(t):
        phi1, phi2 = angles(t)
        return forward(phi1, phi2, L, L)

    outputs = {"dyA": lambda q, t: q[ia[1]] - ideal(t)[0][1], "dytip": lambda q, t: q[it[1]] - tip(t)[1],
               "dxtip": lambda q, t: q[it[0]] - tip(t)[0]}
    n_out = int(round(p["eq22_t_end"] / p["output_dt"]))
    instants = tuple(round(k * p["output_dt"], 12) for k in range(n_out + 1))
    eq22 = Formulation("eq22", "sqrt(dyA^2 + dytip^2) <= limit (paper Eq. 22)", p["eq22_t_end"], instants,
                       lambda q, t: ca.sqrt(outputs["dyA"](q, t) ** 2 + outputs["dytip"](q, t) ** 2), p["limit"],
                       ("dyA", "dytip"))
    nd = len(model.design_names)
    return DesignProblem(name="robot_topology", model=model, h=p["h"], rho_inf=p["rho_inf"], start="static",
                         design0=np.full(nd, p["x_start"]), lower=np.full(nd, p["x_min"]), upper=np.ones(nd),
                         formulations={"eq22": eq22}, outputs=outputs, params=p, design_unit=1.0)
