"""The paper's 2-dof flexible robot (section 8) with floating-frame (FFR) links: Craig-Bampton bodies.

The robot of ``problems/robot_2dof.py`` with the same conventions (docs/conventions.md,
robot-benchmark.md: theta2 clockwise, Eq. (21) over the whole horizon, hinge A driven
relative to the ground, static start, deflection = flexible minus ideal rigid position),
but each link is one floating-frame body (:mod:`casmbs.fem.ffr`) instead of nonlinear
corotational beams: its frame is tangent at the link's root (the frame node, where the
drive acts), its elastic coordinates are those of a Craig-Bampton basis of the link's
linear FE model (``design_elements * n_sub`` frame elements of :mod:`casmbs.fem.frame2d`,
the 2 kg elbow mass in link 1 at its end, the 1 kg tip mass in link 2 at its end).

``design_elements``: design elements per link (default 2, the paper's), each of length
``link_length / design_elements`` with its own outer diameter, as in robot_2dof: ``d1..dN``
(N = 2 design_elements, link 1 from the base, then link 2 from hinge A), bounds [d_min, d_max],
start d0; ``basis_mm`` then holds N diameters.
Link 1's interfaces: its root (the frame) and its end (hinge A: 3 static modes); link 2's:
its root only (the tip is no joint). So each link has ``modes`` fixed-interface modes,
link 1 three static modes more.

The model's basis is computed at ``basis_mm`` (the diameters, mm) or, when empty, at the
start design ``d0``; a simulation at another design uses it as a *fixed basis* (``K_ff(d) =
Phi^T K(d) Phi``, ``M_ff(d)`` and every invariant likewise, exact for that basis). To compare
with the nonlinear-FE robot at a design, compute the basis there (``--set
basis_mm=45.40,32.76,37.99,26.83``). The nested method recomputes the basis at every design
(``--solver-option ffr_basis=follow``, its default; ``fixed`` keeps this one).

Formulations ``eq22`` and ``eq23`` as in robot_2dof (1 mm, the paper's instants).

Reference: the nonlinear-FE robot (problems/robot_2dof.py), same designs. Measured
(``scripts/bench_ffr.py``, h = 5e-4 s, the full horizons): at the paper's Table 1 EQSL design
(basis there) the Eq. (22) history within 0.30 % of the nonlinear robot's maximum from 1 mode per
link on (0.296 % with 10: the rest is the FFR's linear kinematics), at the Table 2 EQSL design
the Eq. (23) history within 0.157 % (1 mode) to 0.114 % (10 modes); with the basis of 50 mm
instead, 6.5 % and 4.8 % off (10 modes; the fixed basis's error). Optima (the basis following the
design): ``--method eqsl-ffr`` (Kang-Park-Arora, the basis recomputed each cycle) Eq. (22) 1.2094 kg
at [45.34, 32.65, 37.85, 26.97] mm in 5 static problems and 6 simulations, Eq. (23) 1.3948 kg at
[47.64, 34.32, 41.86, 29.85] mm in 3 and 4 (the nonlinear robot's EQSL: 1.2087 and 1.3952 kg; the
paper's EQSL rows 1.213 and 1.411 kg); ``--method nested`` (the basis following the design) from
50 mm: Eq. (22) 1.2016 kg at [45.33, 32.35, 37.88, 26.65] mm (the nonlinear robot's nested optimum
from 50 mm, B: 1.2009 kg at [45.31, 32.26, 37.90, 26.73] mm), Eq. (23) 1.3896 kg at [48.65, 34.81,
40.93, 28.52] mm (nonlinear: 1.3900 kg at [48.66, 34.82, 40.93, 28.52] mm); from optimum A's design,
Eq. (22) 1.1862 kg at [44.45, 31.72, 38.32, 27.00] mm (A: 1.1859 kg at [44.40, 31.71, 38.37, 27.00] mm).
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np

from casmbs.design.problem import DesignProblem, Formulation, check_time_grid, parse_overrides
from casmbs.dynamics.kinematics import forward, inverse, reach_violation, tip_displacement
from casmbs.errors import InputError
from casmbs.fem.ffr import FFRBody
from casmbs.fem.model import Beam, Model
from casmbs.fem.sections import Material, TubeSection, tube_shear_factor

PARAMS = {
    "link_length": 0.6,          # m
    "E": 72e9,                   # Pa
    "nu": 0.3,                   # -
    "rho": 2700.0,               # kg/m^3
    "wall_ratio": 0.1,           # wall thickness / outer diameter
    "mass_A": 2.0,               # kg, hinge A (elbow), in link 1
    "mass_tip": 1.0,             # kg, end effector, in link 2
    "gravity": 9.81,             # m/s^2 along -y
    "theta1_0_deg": 120.0,       # deg
    "theta2_0_deg": 150.0,       # deg, clockwise from link 1 (robot-benchmark item 1)
    "T": 0.5,                    # s
    "amplitude": 0.5,            # m
    "hold_after_T": False,
    "start": "static",
    "h": 5e-4,                   # s
    "rho_inf": 0.5,
    "n_sub": 4,                  # frame elements per design element in each link's FE model
    "design_elements": 2,        # design elements per link (the paper's 2), each its own diameter
    "shear": False,
    "modes": 4,                  # fixed-interface normal modes per link
    "reduction": "craig-bampton",  # or "modal" (normal modes of the link held at its root; modes >= 3 for link 1)
    "basis_mm": (),              # mm, the design of the fixed basis; empty: d0
    "eq22_t_end": 0.66,          # s
    "eq23_t_end": 0.5,           # s
    "output_dt": 0.01,           # s
    "limit": 1e-3,               # m
    "d0": 0.05,                  # m
    "d_min": 0.02,               # m
    "d_max": 0.06,               # m
}

#: fast variant for tests
SMALL = {"h": 2e-3, "n_sub": 2, "modes": 2, "eq22_t_end": 0.2, "eq23_t_end": 0.2, "output_dt": 0.02}

#: measured against the nonlinear-FE robot (problems/robot_2dof.py, same n_sub), scripts/bench_ffr.py
REFERENCE = {
    "source": "problems/robot_2dof.py (nonlinear corotational beams) at the same mesh, same designs",
    "tolerance": {"eq22_max_rel": 0.01},
}



def design_names(p: dict) -> tuple:
    """``d1..dN``, N = 2 ``design_elements``: link 1 from the base, then link 2 from hinge A (robot_2dof's)."""
    return tuple(f"d{k + 1}" for k in range(2 * p["design_elements"]))


def _validate(p: dict) -> None:
    if p["start"] not in ("static", "reference"):
        raise InputError(f"option 'start': must be 'static' or 'reference', got {p['start']!r}")
    for key in ("link_length", "E", "rho", "T", "h", "output_dt", "limit", "d0", "d_min", "d_max",
                "eq22_t_end", "eq23_t_end"):
        if not (isinstance(p[key], (int, float)) and p[key] > 0):
            raise InputError(f"option {key!r}: must be > 0, got {p[key]!r}")
    for key, least in (("n_sub", 1), ("design_elements", 1), ("modes", 0)):
        if not (isinstance(p[key], int) and not isinstance(p[key], bool) and p[key] >= least):
            raise InputError(f"option {key!r}: must be an integer >= {least}, got {p[key]!r}")
    b, n_d = tuple(p["basis_mm"]), 2 * p["design_elements"]
    if b and (len(b) != n_d or not all(isinstance(x, (int, float)) and x > 0 for x in b)):
        raise InputError(f"option 'basis_mm': must be empty or {n_d} diameters > 0 mm (2 design_elements), "
                         f"got {p['basis_mm']!r}")
    if not (0 <= p["rho_inf"] <= 1):
        raise InputError(f"option 'rho_inf': must be in [0, 1], got {p['rho_inf']!r}")
    if not p["d_min"] <= p["d0"] <= p["d_max"]:
        raise InputError(f"option 'd0': must lie in [d_min, d_max], got {p['d0']!r}")
    check_time_grid(p, ("eq22_t_end", "eq23_t_end"))


def rigid_angles(p: dict):
    """Start angles and the prescribed absolute link angles (robot_2dof's inverse kinematics, theta2 clockwise)."""
    L = p["link_length"]
    th1 = math.radians(p["theta1_0_deg"])
    phi2_0 = th1 - math.radians(p["theta2_0_deg"])
    branch = 1.0 if ((phi2_0 - th1 + math.pi) % (2 * math.pi) - math.pi) >= 0 else -1.0
    tip0 = (L * math.cos(th1) + L * math.cos(phi2_0), L * math.sin(th1) + L * math.sin(phi2_0))
    a0 = [float(ca.DM(ca.evalf(a))) for a in inverse(tip0[0], tip0[1], L, L, branch)]
    turns = (round((th1 - a0[0]) / (2 * math.pi)), round((phi2_0 - a0[1]) / (2 * math.pi)))

    def tip(t):
        D = tip_displacement(t, p["T"], p["amplitude"], p["hold_after_T"])
        return ca.vertcat(tip0[0] + D, tip0[1] + D)

    def angles(t):
        pt = tip(t)
        phi1, phi2 = inverse(pt[0], pt[1], L, L, branch)
        return phi1 + 2 * math.pi * turns[0], phi2 + 2 * math.pi * turns[1]

    ts = ca.SX.sym("t")
    f_tip = ca.Function("tip", [ts], [tip(ts)])
    for tk in np.linspace(0.0, max(p["eq22_t_end"], p["eq23_t_end"]), 661):
        x, y = np.asarray(f_tip(tk)).ravel()
        if reach_violation(x, y, L, L) > 0:
            raise InputError(f"the tip path leaves the arm's reach at t = {tk:.3f} s")
    return th1, phi2_0, tip, angles


def link_body(p: dict, link: int, origin: tuple, angle: float, section, basis: dict) -> FFRBody:
    """Link ``link`` (1 or 2) as an FFR body: nodes L<link>_0..L<link>_n, the frame at L<link>_0."""
    L, ns, ne = p["link_length"], p["n_sub"], p["design_elements"]
    n_el = ne * ns
    names = [f"L{link}_{i}" for i in range(n_el + 1)]
    nodes = tuple((nm, origin[0] + L * i / n_el * math.cos(angle), origin[1] + L * i / n_el * math.sin(angle), angle)
                  for i, nm in enumerate(names))
    dvars = design_names(p)[ne * (link - 1):ne * link]
    elements = tuple(Beam(f"L{link}_e{i}", names[i], names[i + 1], section, design=dvars[i // ns])
                     for i in range(n_el))
    interface = (names[0], names[-1]) if link == 1 else (names[0],)
    mass = (names[-1], p["mass_A"] if link == 1 else p["mass_tip"], 0.0)
    return FFRBody(f"link{link}", nodes, elements, interface, p["modes"], p["reduction"], (mass,),
                   {v: basis[v] for v in dvars})


def build(**overrides) -> DesignProblem:
    """The FFR robot; ``overrides`` are PARAMS names. Solves nothing."""
    p = parse_overrides(PARAMS, overrides)
    _validate(p)
    L = p["link_length"]
    th1, phi2_0, tip, angles = rigid_angles(p)
    material = Material(p["E"], p["nu"], p["rho"])
    shear = tube_shear_factor(p["nu"], 1 - 2 * p["wall_ratio"]) if p["shear"] else None
    section = TubeSection(material, p["wall_ratio"], shear)
    names = design_names(p)
    basis_si = [x * 1e-3 for x in p["basis_mm"]] or [p["d0"]] * len(names)
    basis = dict(zip(names, basis_si))

    model = Model(gravity=(0.0, -p["gravity"]))
    for nm in names:
        model.add_design_variable(nm)
    elbow = (L * math.cos(th1), L * math.sin(th1))
    model.add_ffr_body(link_body(p, 1, (0.0, 0.0), th1, section, basis))
    model.add_ffr_body(link_body(p, 2, elbow, phi2_0, section, basis))
    n_el = p["design_elements"] * p["n_sub"]
    base, a1, a2, tipn = "L1_0", f"L1_{n_el}", "L2_0", f"L2_{n_el}"
    model.pin_ground(base, "base pin")
    model.prescribe_rotation(base, lambda t: angles(t)[0], "theta1(t)")
    model.hinge(a1, a2, "hinge A")
    model.prescribe_rotation(a2, lambda t: angles(t)[1], "link-2 absolute angle(t)")

    def ideal(t):
        phi1, phi2 = angles(t)
        return forward(phi1, phi2, L, L)

    def node(q, name):
        return model.coordinates(q)(name)

    outputs = {
        "dxA": lambda q, t: node(q, a1)[0] - ideal(t)[0][0],
        "dyA": lambda q, t: node(q, a1)[1] - ideal(t)[0][1],
        "dxtip": lambda q, t: node(q, tipn)[0] - tip(t)[0],
        "dytip": lambda q, t: node(q, tipn)[1] - tip(t)[1],
    }

    def instants(t_end):
        return tuple(round(k * p["output_dt"], 12) for k in range(int(round(t_end / p["output_dt"])) + 1))

    o = outputs
    formulations = {
        "eq22": Formulation("eq22", "sqrt(dyA^2 + dytip^2) <= limit (paper Eq. 22)", p["eq22_t_end"],
                            instants(p["eq22_t_end"]),
                            lambda q, t: ca.sqrt(o["dyA"](q, t) ** 2 + o["dytip"](q, t) ** 2), p["limit"],
                            ("dyA", "dytip")),
        "eq23": Formulation("eq23", "sqrt(dxtip^2 + dytip^2) <= limit (paper Eq. 23)", p["eq23_t_end"],
                            instants(p["eq23_t_end"]),
                            lambda q, t: ca.sqrt(o["dxtip"](q, t) ** 2 + o["dytip"](q, t) ** 2), p["limit"],
                            ("dxtip", "dytip")),
    }
    return DesignProblem(
        name="robot_ffr", model=model, h=p["h"], rho_inf=p["rho_inf"], start=p["start"],
        design0=np.array([p["d0"]] * len(names)), lower=np.array([p["d_min"]] * len(names)),
        upper=np.array([p["d_max"]] * len(names)),
        formulations=formulations, outputs=outputs, params=p)
