"""The 2-dof flexible robot of the paper (section 8), with the conventions of docs/conventions.md.

Two aluminium tubes of 0.6 m, each meshed as ``design_elements`` (default 2, the
paper's) design elements of equal length (by default 0.3 m: d1, d2 on link 1 from the
base, d3, d4 on link 2), each design element subdivided into ``n_sub`` corotational
beam elements. Point masses 2 kg at hinge A (the elbow)
and 1 kg at the tip, gravity 9.81 m/s^2 along -y. The tip follows Eq. (21)
through rotations prescribed at the hinges from rigid inverse kinematics, by
default over the whole of t in [0, 0.66] s as the paper writes under Eq. (21)
(after T = 0.5 s the arm starts a second sweep; ``hold_after_T`` holds D(T)).

Formulations (deflection = flexible position minus ideal rigid position of the
same point, inertial frame, m):

* ``eq22``: sqrt(dyA^2 + dytip^2) <= 1 mm at t = 0, 0.01, ..., 0.66 s (67 instants);
* ``eq23``: sqrt(dxtip^2 + dytip^2) <= 1 mm at t = 0, 0.01, ..., 0.50 s (51 instants);

and, only when the option ``allowable`` (Pa) is given (so that the paper's report, which solves
every formulation, is unchanged by default), at the eq22 instants:

* ``stress``: sigma / allowable <= 1 at both end sections of every beam element
  (:mod:`casmbs.design.stress`: sigma = |N|/A + |M| c/I, the extreme fibre, from the element's
  own corotational deformations), 2 n_beams values per instant;
* ``eq22_stress``: Eq. (22) and the stress together, sqrt(dyA^2 + dytip^2) / limit <= 1 and every
  sigma / allowable <= 1 (1 + 2 n_beams values per instant, limit 1; reports print the ratio
  x 1000 as "mm").

Reference: paper Tables 1-2 (see REFERENCE). Expected: each Table 1 design on its
eq22 boundary (max about 1 mm: 0.984 mm at t = 0.12 s and 0.966 mm at t = 0.66 s
for the EQSL row), each Table 2 design on its eq23 boundary (0.976 mm at t = 0.11 s).
Under the default, Eq. (22) has at least two local optima (1.1859 kg and 1.2009 kg,
both active at t = 0.12 and 0.66 s; README "Measured results").

Options (PARAMS, SI units unless the name says otherwise; the readings of docs/conventions.md):

* ``theta2_reading``: "clockwise" (link 2 absolute angle = theta1 - theta2, default),
  "counterclockwise" (theta1 + theta2), "absolute" (theta2);
* ``hold_after_T``: hold the tip at D(T) for t > T (default False: Eq. (21) on the whole horizon;
  True is the convention check ``tip_held_after_T`` of CONVENTION_CHECKS);
* ``hinge_a_drive``: "ground" (link 2 root rotation prescribed in the inertial frame,
  default) or "elbow_motor" (rotation of link 2's root relative to link 1's end; not the paper's);
* ``start``: "static" (static equilibrium at t = 0, default) or "reference" (undeformed);
* ``n_sub``: beam elements per design element; ``shear``: Timoshenko shear (Cowper factor).
* ``design_elements``: design elements per link (default 2, the paper's), each of length
  ``link_length / design_elements``; outer diameters ``d1..dN`` (N = 2 design_elements, link 1
  from the base, then link 2 from hinge A), in mm, bounds [d_min, d_max], start d0.
* ``allowable``: allowable bending plus axial stress (Pa) of the formulations ``stress`` and
  ``eq22_stress``; None (default): these formulations are not defined. ``allowable_shear`` (Pa, needs
  ``allowable``): the maximum transverse shear stress ``k_tau |V| / A`` of every element over it as well
  (n_beams more values per instant, after the end sections). Both formulations declare their rows per
  link (``Formulation.groups``; Eq. (22) a group of its own in ``eq22_stress``), so that
  ``--solver-option aggregate=ks --solver-option aggregate_over=member`` gives one aggregate per link.
* ``filter_radius`` (m, in [0, link_length], default 0: none): the hat filter of this radius along
  each link (:mod:`casmbs.design.filters`), the diameters and the walls filtered apart; the sections
  see the filtered ("physical") design ``W d`` (``DesignProblem.physical_design``), every method and
  gradient the chain rule through ``W``. A radius at or below the element spacing
  ``link_length / design_elements`` is the identity. Measured (``python scripts/bench_design_mesh.py
  --sizes 2,10,25 --radius 0.05 --out DIR``, nested, Eq. 22, diameters only, from 50 mm): 1.20087 kg
  (2 per link), 1.08592 kg (10, the filter is the identity there), 1.08279 kg (25: -0.288 %); SMALL
  (``--small``, ``--sizes 2,10,25,50``): 1.14896, 1.05258, 1.04958 (-0.284 %), 1.04910 kg (50 per link:
  -0.046 %), every optimum re-simulated at 1.0000 mm.
* ``design_per_element`` (K, an integer >= 1, default 1): design elements per beam element, a design mesh
  finer than the analysis mesh (:mod:`casmbs.design.subelements`): each link carries ``design_elements``
  beam elements and ``K design_elements`` design elements (``d1..d(2 K design_elements)``, and the walls
  with ``wall_design``), each piecewise constant on its own K-th of a beam; the filter of ``filter_radius``
  acts on the design mesh, and each beam's tube is the one of the means of its K filtered diameters and
  walls (a linear map: the beams' kernels are those of the coarse mesh, the mass the element-wise one,
  equal to the design elements' own to second order in their spread within a beam). K > 1 needs
  ``n_sub = 1`` and a ``filter_radius`` above the beam length ``link_length / design_elements``.
  ``--set design_elements=500 --set wall_design=true --set design_per_element=10 --set
  filter_radius=0.01``: 20,000 design variables on 1000 beams.
* ``wall_design``: False (default, the paper's): wall thickness ``wall_ratio * d``
  (:class:`~casmbs.fem.sections.TubeSection`); True: the wall thickness of each design element is
  a second design variable ``t1..tN`` (declared after ``d1..dN``; :class:`~casmbs.fem.sections.HollowTube`,
  ``A = pi/4 (d^2 - (d - 2t)^2)``, ``I = pi/64 (d^4 - (d - 2t)^4)``), in mm, bounds
  [t_min, t_max] = [1, 9] mm, start t0 = 5 mm. A tube needs ``t < d/2``; the bounds make it
  impossible to violate (``t_max < d_min / 2`` is required, so every point of the box is a valid
  tube; the thickest wall, 9 mm at d = 20 mm, leaves a 2 mm bore). ``wall_ratio`` is then unused.
  ``--set design_elements=10 --set wall_design=true``: 40 design variables.
* ``rigid_reference``: the ideal rigid positions that the deflections (dxA, dyA, dxtip, dytip and
  every formulation) subtract. "prescribed" (default): from the prescribed motion, the functions of t
  (Eq. 21 and its inverse kinematics). "nodal": from the drive nodes' own angle coordinates in q,
  ``A_rigid = p_base + L1 e(theta_base)``, ``tip_rigid = A_rigid + L2 e(theta_A2)`` with
  ``e(a) = (cos a, sin a)``, ``p_base`` the base node's position and theta_base, theta_A2 the rotations
  of the base node and of link 2's root node (both absolute, inertial frame). Under the prescribed
  motion the two agree to round-off (the constraints fix those angles); "nodal" measures no function
  of t, as a free drive (``transcription.free_drives``, :mod:`casmbs.methods.free_drives`) requires.

Element-wise designs, measured (``casmbs solve problems/robot_2dof.py --formulation F --method
nested --set design_elements=10 --set wall_design=true [--set allowable=25e6] --out DIR``, from
d = 50 mm, t = 5 mm; README "Element-wise designs"): eq22 0.4639 kg (51 iterations, 71
simulations), eq22_stress at 25 MPa 0.4675 kg (47, 65), both re-simulated at 1.0000 of their
limits; every wall but the first two or three at t_min = 1 mm and the roots at d_max = 60 mm, so
these optima are set by the bounds as much as by Eq. (22). The allowable 25 MPa is below the
28.9 MPa that the eq22 optimum reaches (at link 1's root, t = 0.66 s), so that the stress limit
is active; the 4-variable optimum (1.2009 kg) reaches 25.6 MPa.
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np

from casmbs.errors import InputError
from casmbs.dynamics.kinematics import forward, inverse, reach_violation, tip_displacement
from casmbs.fem.model import Model
from casmbs.design.stress import LazyStressRatios, member_rows
from casmbs.design.filters import uniform_arc_filter
from casmbs.design.params import ParamChecks
from casmbs.design.problem import (Body, DesignProblem, Formulation, MemberDesignMesh, MemberFilter, check_time_grid,
                                   parse_overrides)
from casmbs.design.subelements import subelement_map
from casmbs.fem.sections import HollowTube, Material, TubeSection, tube_shear_factor

PARAMS = {
    "link_length": 0.6,          # m
    "E": 72e9,                   # Pa
    "nu": 0.3,                   # -
    "rho": 2700.0,               # kg/m^3
    "wall_ratio": 0.1,           # wall thickness / outer diameter
    "mass_A": 2.0,               # kg, hinge A (elbow)
    "mass_tip": 1.0,             # kg, end effector
    "gravity": 9.81,             # m/s^2 along -y
    "theta1_0_deg": 120.0,       # deg
    "theta2_0_deg": 150.0,       # deg
    "theta2_reading": "clockwise",
    "T": 0.5,                    # s, period of Eq. (21)
    "amplitude": 0.5,            # m, D(T)
    "hold_after_T": False,
    "hinge_a_drive": "ground",
    "start": "static",
    "h": 5e-4,                   # s
    "rho_inf": 0.5,
    "n_sub": 1,                  # beam elements per design element (1 = the paper mesh, 2 per link)
    "shear": False,
    "eq22_t_end": 0.66,          # s
    "eq23_t_end": 0.5,           # s
    "output_dt": 0.01,           # s, spacing of the constraint instants
    "limit": 1e-3,               # m
    "d0": 0.05,                  # m, start design
    "d_min": 0.02,               # m
    "d_max": 0.06,               # m
    "design_elements": 2,        # design elements per link (the paper's 2)
    "wall_design": False,        # True: wall thickness t_k a design variable per design element
    "t0": 0.005,                 # m, start wall (wall_design)
    "t_min": 0.001,              # m
    "t_max": 0.009,              # m, must be < d_min / 2 (every point of the box a valid tube)
    "allowable": None,           # Pa; given: formulations stress and eq22_stress (see the docstring)
    "rigid_reference": "prescribed",  # "nodal": rigid positions from the drive nodes' angles q (see the docstring)
    "filter_radius": 0.0,        # m, design filter along each link (0: none; see the docstring)
    "allowable_shear": None,     # Pa; given (with allowable): the shear stress of every element in stress, eq22_stress
    "design_per_element": 1,     # design elements per beam element (> 1: a design mesh finer than the beams)
}

#: fast variant for tests: coarse step, short horizons, one element per design element
#: the same robot with floating-frame links, beside this file: the FFR rows of casmbs report's Tables 1 and 2
FFR_COUNTERPART = "robot_ffr.py"
SMALL = {"h": 2e-3, "n_sub": 1, "eq22_t_end": 0.2, "eq23_t_end": 0.2, "output_dt": 0.02}

#: published results (paper Tables 1-2); masses in kg, diameters in mm
REFERENCE = {
    "source": "paper Tables 1 and 2",
    "eq22": {
        "EQSL": {"mass_kg": 1.213, "iterations": 6, "inner_iterations": 61, "design_mm": [45.40, 32.76, 37.99, 26.83]},
        "integrated": {"mass_kg": 1.214, "iterations": 13, "inner_iterations": None, "design_mm": [45.44, 32.69, 38.08, 26.78]},
    },
    "eq23": {
        "EQSL": {"mass_kg": 1.411, "iterations": 4, "inner_iterations": 38, "design_mm": [47.88, 34.51, 42.11, 30.08]},
        "integrated": {"mass_kg": 1.408, "iterations": 15, "inner_iterations": None, "design_mm": [48.59, 34.82, 41.60, 29.02]},
        "Oral & Ider (1997)": {"mass_kg": 1.602, "iterations": 38, "inner_iterations": None, "design_mm": [54.27, 44.15, 37.55, 26.32]},
    },
    "tolerance": {"mass_rel": 0.03, "design_rel": 0.05, "max_constraint_mm": [0.99, 1.001]},
}

#: readings other than the defaults, solved beside them by ``casmbs report`` (casmbs.report.job)
CONVENTION_CHECKS = [
    {"name": "tip_held_after_T", "overrides": {"hold_after_T": True}, "formulations": ["eq22"],
     "methods": ["eqsl", "simultaneous", "nested"],
     "text": "The tip held at D(T) for T = 0.5 s < t <= 0.66 s instead of Eq. (21) applied over the whole of "
             "t in [0, 0.66] s (the default, as the paper's sentence under Eq. (21) reads). Holding the tip lets the "
             "arm settle after the sweep, so the deviation decays after T; Eq. (23) ends at T and is unchanged. "
             "See docs/conventions.md."},
]

CHECKS = ParamChecks(
    choices={"theta2_reading": ("clockwise", "counterclockwise", "absolute"),
             "hinge_a_drive": ("ground", "elbow_motor"),
             "start": ("static", "reference"),
             "rigid_reference": ("prescribed", "nodal")},
    positive=("link_length", "E", "rho", "T", "h", "output_dt", "limit", "d0", "d_min", "d_max", "eq22_t_end",
              "eq23_t_end"),
    nonnegative=("mass_A", "mass_tip"),
    counts={"n_sub": 1, "design_elements": 1, "design_per_element": 1},
    intervals={"rho_inf": (0.0, 1.0)},
    between={"d0": ("d_min", "d_max")},
)
#: the checks of the wall options, with ``wall_design`` only
WALL_CHECKS = ParamChecks(positive=("t0", "t_min", "t_max"), between={"t0": ("t_min", "t_max")})
#: stresses (Pa) that are None (the stress formulations not defined) or > 0
OPTIONAL_STRESSES = ("allowable", "allowable_shear")


def _validate(p: dict) -> None:
    CHECKS.check(p)
    if not isinstance(p["wall_design"], bool):
        raise InputError(f"option 'wall_design': must be true or false, got {p['wall_design']!r}")
    if p["wall_design"]:
        WALL_CHECKS.check(p)
        if not p["t_max"] < p["d_min"] / 2:
            raise InputError(f"option 't_max': must be < d_min / 2 = {p['d_min'] / 2:g} m (a tube's wall is "
                             f"thinner than its radius at every design of the box), got {p['t_max']!r}")
    for key in OPTIONAL_STRESSES:
        a = p[key]
        if a is not None and not (isinstance(a, (int, float)) and not isinstance(a, bool) and math.isfinite(a)
                                  and a > 0):
            raise InputError(f"option {key!r}: must be a stress > 0 Pa or None, got {a!r}")
    r, L = p["filter_radius"], p["link_length"]
    if isinstance(r, bool) or not (isinstance(r, (int, float)) and math.isfinite(r) and 0 <= r <= L):
        raise InputError(f"option 'filter_radius': must lie in [0, {L:g}] m (the link length), got {r!r}")
    a = p["allowable_shear"]
    if a is not None and p["allowable"] is None:
        raise InputError(f"option 'allowable_shear': {a!r} Pa needs the option 'allowable' (the stress formulations)")
    _validate_design_mesh(p)
    check_time_grid(p, ("eq22_t_end", "eq23_t_end"))


def _validate_design_mesh(p: dict) -> None:
    """``design_per_element`` K > 1 subdivides each beam element (so ``n_sub`` must be 1) and needs a filter
    radius above the beam element's length: below it a beam's section depends on its own K design elements
    only, through their mean, and the finer mesh adds variables that no response tells apart."""
    K = p["design_per_element"]
    if K == 1:
        return
    if p["n_sub"] != 1:
        raise InputError(f"option 'design_per_element': {K} design elements per beam element need n_sub = 1 "
                         f"(one beam element per design element of the coarse mesh), got n_sub = {p['n_sub']!r}")
    beam = p["link_length"] / p["design_elements"]
    if not p["filter_radius"] > beam:
        raise InputError(f"option 'filter_radius': with design_per_element = {K} it must exceed the beam element "
                         f"length {beam:g} m (link_length / design_elements; below it a beam element sees its "
                         f"{K} design elements only through their mean), got {p['filter_radius']!r} m")


def rigid_angles(p: dict):
    """Start angles and the prescribed absolute link angles phi1(t), phi2(t) (CasADi callables)."""
    L = p["link_length"]
    th1 = math.radians(p["theta1_0_deg"])
    th2 = math.radians(p["theta2_0_deg"])
    phi2_0 = {"clockwise": th1 - th2, "counterclockwise": th1 + th2, "absolute": th2}[p["theta2_reading"]]
    e0 = (phi2_0 - th1 + math.pi) % (2 * math.pi) - math.pi
    branch = 1.0 if e0 >= 0 else -1.0
    tip0 = (L * math.cos(th1) + L * math.cos(phi2_0), L * math.sin(th1) + L * math.sin(phi2_0))

    def tip(t):
        D = tip_displacement(t, p["T"], p["amplitude"], p["hold_after_T"])
        return ca.vertcat(tip0[0] + D, tip0[1] + D)

    def angles(t):
        pt = tip(t)
        phi1, phi2 = inverse(pt[0], pt[1], L, L, branch)
        # continuous with the start angles (atan2 branch)
        phi1 = phi1 + 2 * math.pi * round((th1 - _num(inverse(tip0[0], tip0[1], L, L, branch)[0])) / (2 * math.pi))
        phi2 = phi2 + 2 * math.pi * round((phi2_0 - _num(inverse(tip0[0], tip0[1], L, L, branch)[1])) / (2 * math.pi))
        return phi1, phi2

    # the path must stay reachable on the whole horizon
    t_end = max(p["eq22_t_end"], p["eq23_t_end"])
    f_tip = ca.Function("tip", [ts := ca.SX.sym("t")], [tip(ts)])
    for tk in np.linspace(0.0, t_end, 661):
        x, y = np.asarray(f_tip(tk)).ravel()
        gap = reach_violation(x, y, L, L)
        if gap > 0:
            raise InputError(f"option 'theta2_reading' = {p['theta2_reading']!r}: the tip path leaves the arm's "
                             f"reach at t = {tk:.3f} s (by {gap * 1e3:.1f} mm)")
    return th1, phi2_0, tip, angles


def _num(x) -> float:
    return float(ca.DM(ca.evalf(x)))


def build(**overrides) -> DesignProblem:
    """The robot problem; ``overrides`` are PARAMS names. Solves nothing."""
    p = parse_overrides(PARAMS, overrides)
    _validate(p)
    L, ns, ne, K = p["link_length"], p["n_sub"], p["design_elements"], p["design_per_element"]
    th1, phi2_0, tip, angles = rigid_angles(p)

    material = Material(p["E"], p["nu"], p["rho"])
    model = Model(gravity=(0.0, -p["gravity"]))
    names_d = [f"d{k + 1}" for k in range(2 * ne * K)]
    names_t = [f"t{k + 1}" for k in range(2 * ne * K)] if p["wall_design"] else []
    for nm in names_d + names_t:
        model.add_design_variable(nm)
    if p["wall_design"]:
        section = HollowTube(material, shear_factor="cowper" if p["shear"] else None)
        design_of = lambda k: {"d": names_d[k], "t": names_t[k]}  # noqa: E731
    else:
        shear = tube_shear_factor(p["nu"], 1 - 2 * p["wall_ratio"]) if p["shear"] else None
        section = TubeSection(material, p["wall_ratio"], shear)
        design_of = lambda k: names_d[k]  # noqa: E731

    bodies = []
    n_el = ne * ns
    for link, (x0, y0, ang) in enumerate([(0.0, 0.0, th1), (L * math.cos(th1), L * math.sin(th1), phi2_0)]):
        names = [f"L{link + 1}_{i}" for i in range(n_el + 1)]
        for i, nm in enumerate(names):
            s = L * i / n_el
            model.add_node(nm, x0 + s * math.cos(ang), y0 + s * math.sin(ang), ang)
        beams = []
        for i in range(n_el):
            bn = f"L{link + 1}_e{i}"
            # with K design elements per beam, the beam's section is bound to its first one (the slot that
            # the design mesh's map fills with the mean of its K filtered values, _filters)
            model.add_beam(bn, names[i], names[i + 1], section, design=design_of(K * (ne * link + i // ns)))
            beams.append(bn)
        bodies.append(Body(f"link{link + 1}", tuple(names), tuple(beams)))
    base, a1, a2, tipn = "L1_0", f"L1_{n_el}", "L2_0", f"L2_{n_el}"
    model.add_point_mass("hinge_A", a1, p["mass_A"])
    model.add_point_mass("tip", tipn, p["mass_tip"])
    model.pin_ground(base, "base pin")
    model.prescribe_rotation(base, lambda t: angles(t)[0], "theta1(t)")
    model.hinge(a1, a2, "hinge A")
    if p["hinge_a_drive"] == "ground":
        model.prescribe_rotation(a2, lambda t: angles(t)[1], "link-2 absolute angle(t)")
    else:
        model.prescribe_relative_rotation(a1, a2, lambda t: angles(t)[1] - angles(t)[0], "elbow motor(t)")

    ia, it = model.node_dofs(a1), model.node_dofs(tipn)

    def ideal(t):
        phi1, phi2 = angles(t)
        return forward(phi1, phi2, L, L)

    outputs = {
        "dxA": lambda q, t: q[ia[0]] - ideal(t)[0][0],
        "dyA": lambda q, t: q[ia[1]] - ideal(t)[0][1],
        "dxtip": lambda q, t: q[it[0]] - tip(t)[0],
        "dytip": lambda q, t: q[it[1]] - tip(t)[1],
    }
    if p["rigid_reference"] == "nodal":
        outputs = _nodal_outputs(model.node_dofs(base), model.node_dofs(a2), ia, it, L)
    out = outputs

    def instants(t_end):
        n = int(round(t_end / p["output_dt"]))
        return tuple(round(k * p["output_dt"], 12) for k in range(n + 1))

    formulations = {
        "eq22": Formulation("eq22", "sqrt(dyA^2 + dytip^2) <= limit (paper Eq. 22)", p["eq22_t_end"],
                            instants(p["eq22_t_end"]),
                            lambda q, t: ca.sqrt(out["dyA"](q, t) ** 2 + out["dytip"](q, t) ** 2), p["limit"],
                            ("dyA", "dytip")),
        "eq23": Formulation("eq23", "sqrt(dxtip^2 + dytip^2) <= limit (paper Eq. 23)", p["eq23_t_end"],
                            instants(p["eq23_t_end"]),
                            lambda q, t: ca.sqrt(out["dxtip"](q, t) ** 2 + out["dytip"](q, t) ** 2), p["limit"],
                            ("dxtip", "dytip")),
    }
    if p["allowable"] is not None:
        formulations.update(_stress_formulations(model, p, formulations["eq22"], bodies))
    return DesignProblem(
        name="robot_2dof", model=model, h=p["h"], rho_inf=p["rho_inf"], start=p["start"],
        design0=np.array([p["d0"]] * len(names_d) + [p["t0"]] * len(names_t)),
        lower=np.array([p["d_min"]] * len(names_d) + [p["t_min"]] * len(names_t)),
        upper=np.array([p["d_max"]] * len(names_d) + [p["t_max"]] * len(names_t)),
        formulations=formulations, outputs=outputs, bodies=tuple(bodies), params=p,
        filters=_filters(p, names_d, names_t),
        # K > 1: the same beams with one variable per beam section, no filter (the nested method's evaluation)
        section_problem=(lambda: build(**{**overrides, "design_per_element": 1, "filter_radius": 0.0})) if K > 1
        else None,
        eqsl_mapping={"dxA": ("x", (("link1", a1),)), "dyA": ("y", (("link1", a1),)),
                      "dxtip": ("x", (("link1", a1), ("link2", tipn))),
                      "dytip": ("y", (("link1", a1), ("link2", tipn)))},
        eqsl_mapping_note=("with hinge_a_drive='elbow_motor' link 2's frame turns with link 1's end rotation, so "
                           "the sum of Eq. (24) is not the global deflection (not the paper's convention)"
                           if p["hinge_a_drive"] == "elbow_motor" else ""),
        free_drive_hint="" if p["rigid_reference"] == "nodal" else "--set rigid_reference=nodal: the rigid "
                        "positions from the drive nodes' angles",
    )


def _filters(p: dict, names_d: list, names_t: list) -> tuple:
    """The hat filter of radius ``filter_radius`` along each link, for its diameters and (``wall_design``) its
    walls apart (:mod:`casmbs.design.filters`); none at radius 0. With ``design_per_element`` K > 1 the filter
    on the design mesh and each beam's mean over its K design elements (:mod:`casmbs.design.subelements`)."""
    ne, K, r = p["design_elements"], p["design_per_element"], p["filter_radius"]
    if r == 0 and K == 1:
        return ()
    out = []
    for names, kind in ((names_d, "diameter"), (names_t, "wall")):
        for link in range(len(names) // (ne * K)):
            member, own = f"link{link + 1} {kind}", tuple(names[link * ne * K:(link + 1) * ne * K])
            if K == 1:
                out.append(MemberFilter(own, uniform_arc_filter(member, ne, p["link_length"], r)))
            else:
                C = subelement_map(member, ne, K, p["link_length"], r)
                out.append(MemberDesignMesh(own, own[::K], C, member))
    return tuple(out)


def _nodal_outputs(ib, ia2, ia, it, L: float) -> dict:
    """Deflections from the rigid positions of the drive nodes' angles in q (option rigid_reference="nodal")."""
    def rigid(q):
        elbow = ca.vertcat(q[ib[0]], q[ib[1]]) + L * ca.vertcat(ca.cos(q[ib[2]]), ca.sin(q[ib[2]]))
        return elbow, elbow + L * ca.vertcat(ca.cos(q[ia2[2]]), ca.sin(q[ia2[2]]))

    return {"dxA": lambda q, t: q[ia[0]] - rigid(q)[0][0], "dyA": lambda q, t: q[ia[1]] - rigid(q)[0][1],
            "dxtip": lambda q, t: q[it[0]] - rigid(q)[1][0], "dytip": lambda q, t: q[it[1]] - rigid(q)[1][1]}


def _stress_formulations(model, p: dict, eq22: Formulation, bodies) -> dict:
    """``stress`` and ``eq22_stress`` at the instants of ``eq22`` (see the module docstring); their ``groups``
    are the rows of each link (and Eq. 22's row), for ``aggregate_over=member``."""
    shear = p["allowable_shear"] is not None
    ratio = LazyStressRatios(model, p["allowable"], p["allowable_shear"])
    members = [(b.name, b.beams) for b in bodies]
    text = " and |V| k_tau / A / allowable_shear <= 1 at every element's shear point" if shear else ""
    return {
        "stress": Formulation(
            "stress", "(|N|/A + |M| c/I) / allowable <= 1 at both end sections of every beam element" + text,
            eq22.t_end, eq22.instants, ratio, 1.0, uses_design=True, groups=member_rows(model, members, shear)),
        "eq22_stress": Formulation(
            "eq22_stress", "sqrt(dyA^2 + dytip^2) / limit <= 1 (Eq. 22) and every end section's stress / "
            "allowable <= 1" + text, eq22.t_end, eq22.instants,
            lambda q, t, d: ca.vertcat(eq22.measure(q, t) / eq22.limit, ratio(q, t, d)), 1.0,
            eq22.components, uses_design=True, groups=(("eq22", (0,)),) + member_rows(model, members, shear, 1)),
    }
