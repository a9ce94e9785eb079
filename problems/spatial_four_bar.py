r"""Bauchau's spatial four-bar: a steel parallelogram linkage whose joint C is tilted 5 degrees out of its plane.

The specification is the one of TACS's example (smdogroup/tacs, ``examples/four_bar``, "the four bar
mechanism as described by Bachau"; Bauchau, *Flexible Multibody Dynamics*, Springer 2011, and Bauchau,
Bottasso and Trainelli 2003): in the x-y plane, ground pivots A = (0, 0, 0) and D = (0.24, 0, 0) m,
crank AB = 0.12 m along +y to B = (0, 0.12, 0), coupler BC = 0.24 m along +x to C = (0.24, 0.12, 0),
follower CD = 0.12 m back to D. Revolute joints at A, B and D about z; the revolute at C turns about
``(sin 5 deg, 0, cos 5 deg)`` (the axis tilted about the follower's line DC), fixed in the coupler's and
the follower's end nodes. The crank is driven about A at the rate ``omega = -0.6`` rad/s (TACS's
``TACSRevoluteDriver``), reached by a smooth run-up over ``run_up`` s
(:class:`casmbs.fem.drive_laws.RunUp`; ``run_up = 0``: the constant rate from t = 0, TACS's abrupt
start, :class:`~casmbs.fem.drive_laws.ConstantRate`). Gravity 9.81 m/s^2 along -z, as in TACS.

Links: solid square steel bars (E = 207 GPa, nu = 0.3, rho = 7800 kg/m^3), side w1 (crank), w2 (coupler),
w3 (follower); TACS's 16, 16 and 8 mm are the start design. The section is
:class:`casmbs.fem.sections3d.Rectangle` (b = h = w) with Cowper's shear factor (TACS: 5/6) and the
St-Venant torsion constant ``J = 0.1406 w^4`` (TACS's ``SquareSection`` takes the polar ``Iy + Iz =
0.1667 w^4``). Mesh: ``n_el`` 3-D beam elements (:mod:`casmbs.fem.beam3d`) on the crank and on the
follower, ``2 n_el`` on the coupler (one element length throughout, as TACS's 4 / 8 / 4; the coupler's
midpoint is a node).

Kinematics. With all four axes parallel the rigid linkage is a planar parallelogram (one degree of
freedom, three redundant rows of the 20 spatial joint rows); tilting C's axis leaves no rigid motion
(Gruebler 6 x 3 - 4 x 5 = -2: the tilted rigid linkage is locked), so the mechanism moves only by
deforming its links, Bauchau's point. The flexible model has full-rank constraints (each joint couples its
own nodes). The rigid reference of the deflection measure is therefore the non-redundant RSUR linkage of
the same links (:func:`rigid_twin`: spherical at B, a universal at C of the coupler's z and the
follower's line, revolutes at A and D, the same drive), whose motion is the designed planar
parallelogram: the coupler translates, B(t) = A + R_z(phi) (B - A), C(t) = B(t) + (C - B)
(:func:`rigid_points`; tests/test_spatial_four_bar.py). It is the problem's ``rigid_reference``, the one
the system-level EQSL and the drawings of ``simulate``, ``report`` and ``animate`` take. The parallelogram passes its flat change point
(crank along x) at |phi| = pi/2, about t = 2.6 s + run_up / 2.

Formulations (instants t = 0, output_dt, ..., t_end):

* ``midpoint``: |x_mid - x_mid,rigid| <= ``limit`` (m), the coupler midpoint's deviation from its rigid
  position (:class:`casmbs.dynamics.rigid3d.Outputs3D`);
* ``ks_stress``: per link, the KS aggregate (parameter ``ks_rho``) of ``sigma_vM / allowable`` at the 8 stress
  points of both end sections of each of its elements (:mod:`casmbs.design.stress3d`) <= 1: 3 values per
  instant; ``KS - max <= ln(m) / ks_rho`` (m points per link, :mod:`casmbs.design.aggregation`);
* ``midpoint_ks_stress``: both, as ``[|x_mid - x_mid,rigid| / limit; KS(crank); KS(coupler); KS(follower)]
  <= 1`` (4 values per instant, limit 1, ``groups`` named midpoint, crank, coupler, follower);
* ``stress``: every point's ratio (no aggregate), for comparison.

The stresses are those of an imposed deformation (the misfit of the tilted axis, which grows with the crank
angle): at fixed side ratios they grow in proportion to the sides (sigma = E kappa w / 2 at the misfit's
curvature kappa), so ``ks_stress`` alone drives every side down to ``w_min`` (measured in docs/spatial.md);
the midpoint deviation depends on the links' stiffness ratios (a stiff crank and coupler on a soft follower
keep the coupler on its path), so ``midpoint_ks_stress`` is the sizing problem with a trade-off. At the
default ``allowable`` (250 MPa) and ``limit`` (1 mm) it has no feasible design within the bounds: the smallest
largest value of ``[dev / limit; KS]`` is 1.376, at w = (30.0, 4.07, 3.0) mm from two starts (the follower's KS
and the deviation equal there; at 400 MPa 1.193 at (30.0, 5.01, 3.0) mm; ``scripts/min_max_constraint.py``), and
the EQSL ends ``no_feasible_design_found``. A design within 1 mm needs a KS stress above 477 MPa (= 1.193 x 400),
and the ``midpoint`` optimum (11.55, 7.09, 3) mm reaches 645 MPa: an allowable between the two (e.g. ``--set
allowable=6e8``; its optimum not measured) is the trade-off problem.
``stress`` and ``ks_stress`` end on the lower bounds (the EQSL of ``stress``: 6 cycles, 7 simulations).

Horizon. TACS runs 12 s (1200 steps of 0.01 s). The parallelogram's change point (all four points on the
x axis, crank angle -pi/2, t = 3.12 s) is a bifurcation: there the flexible linkage (casmbs and Exudyn
alike) leaves the parallelogram for the antiparallelogram branch, its coupler midpoint 0.1 m away from the
rigid parallelogram's, and comes back near t = 8.5 s. A design constraint across that switch measures
which branch the linkage took, not its flexibility, so the design horizon ``t_end`` is 2.5 s (crank angle
-1.2 rad); ``--set t_end=12`` runs TACS's horizon.

Objective: the mass of the three links. Reference: no published optimum; the response is checked against an
Exudyn model of the same specification (scripts/exudyn_spatial_four_bar.py, ``REFERENCE``).
Expected (nested, ``--set n_el=1 --set h=0.02``, ``midpoint``): 0.2274 kg at w = (11.55, 7.09, 3) mm, the
follower at ``w_min``, active at t = 2.5 s; ``ks_stress``: every side at ``w_min`` (docs/spatial.md).
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np

from casmbs.design.aggregation import aggregate_function
from casmbs.design.params import ParamChecks
from casmbs.design.problem import Body, DesignProblem, Formulation, check_time_grid, parse_overrides
from casmbs.design.stress3d import LazyStressRatios3D
from casmbs.dynamics.rigid import solve_rigid
from casmbs.dynamics.rigid3d import Outputs3D
from casmbs.dynamics.simulate import uniform_grid
from casmbs.errors import InputError
from casmbs.fem.drive_laws import ConstantRate, RunUp
from casmbs.fem.model3d import SpatialModel
from casmbs.fem.sections import Material
from casmbs.fem.sections3d import Rectangle

PARAMS = {
    "l_crank": 0.12,             # m, AB
    "l_coupler": 0.24,           # m, BC (= AD: a parallelogram)
    "l_follower": 0.12,          # m, CD
    "tilt_deg": 5.0,             # deg, C's axis tilted about the follower's line
    "E": 207e9,                  # Pa
    "nu": 0.3,                   # -
    "rho": 7800.0,               # kg/m^3
    "shear": True,               # Timoshenko shear (Cowper's factor of the rectangle)
    "gravity": 9.81,             # m/s^2 along -z
    "omega": -0.6,               # rad/s, the crank's rate about z
    "run_up": 1.0,               # s, smooth run-up to omega (0: the rate from t = 0)
    "start": "static",
    "h": 0.01,                   # s (TACS: 1200 steps over 12 s)
    "rho_inf": 0.5,
    "n_el": 2,                   # elements on the crank and the follower (2 n_el on the coupler)
    "t_end": 2.5,                # s, the design horizon: before the change point (TACS: 12 s, docstring)
    "output_dt": 0.1,            # s, spacing of the constraint instants
    "limit": 1e-3,               # m, midpoint deviation
    "allowable": 250e6,          # Pa, von Mises stress (the 3 mm lower bound reaches 129 MPa over 2.5 s)
    "ks_rho": 50.0,              # KS parameter of ks_stress
    "w1": 0.016,                 # m, start design: crank side (TACS)
    "w2": 0.016,                 # m, coupler side
    "w3": 0.008,                 # m, follower side
    "w_min": 0.003,              # m
    "w_max": 0.03,               # m
}

#: fast variant for tests: one element per 0.12 m, a coarse step and the first second (the run-up)
SMALL = {"n_el": 1, "h": 0.02, "t_end": 1.0, "output_dt": 0.1}

#: independent check, not a published result: the coupler midpoint's out-of-plane deviation dz (m) at the SMALL
#: settings (h = 0.02 s, from static equilibrium) in Exudyn (scripts/exudyn_spatial_four_bar.py:
#: ObjectBeamGeometricallyExact, linear elements) at n_el = 8 and 16, Richardson-extrapolated at order 2
#: (n_el = 16 itself: -5.4822e-6 and -4.6772e-4 m); casmbs SMALL (n_el = 1): -5.4897e-6 and -4.6746e-4 m
REFERENCE = {
    "source": "Exudyn 1.13.6 ObjectBeamGeometricallyExact model of the same specification "
              "(scripts/exudyn_spatial_four_bar.py), n_el = 8, 16 extrapolated; measured on this branch",
    "small_dz_mid_m": {0.0: -5.4897e-6, 1.0: -4.6744e-4},
    # Exudyn's own mesh error at n_el = 16 is 1.4e-3 (t = 0) and 6e-4 (t = 1 s) of these values
    "tolerance_rel": 3e-3,
}

LINKS = ("crank", "coupler", "follower")
DESIGN = ("w1", "w2", "w3")
#: stress points of a rectangle's end section (sections3d.Rectangle.stress_points: 4 corners, 4 mid-sides)
POINTS = 8

CHECKS = ParamChecks(
    choices={"start": ("static", "reference"), "shear": (True, False)},
    positive=("l_crank", "l_coupler", "l_follower", "E", "rho", "h", "t_end", "output_dt", "limit",
              "allowable", "ks_rho", "w_min", "w_max"),
    nonnegative=("gravity", "run_up"),
    counts={"n_el": 1},
    intervals={"rho_inf": (0.0, 1.0), "nu": (0.0, 0.5), "tilt_deg": (-45.0, 45.0)},
    between={"w1": ("w_min", "w_max"), "w2": ("w_min", "w_max"), "w3": ("w_min", "w_max")},
)


def _validate(p: dict) -> None:
    CHECKS.check(p)
    if not (isinstance(p["omega"], (int, float)) and math.isfinite(p["omega"]) and p["omega"] != 0):
        raise InputError(f"option 'omega': must be a nonzero finite rate (rad/s), got {p['omega']!r}")
    if not math.isclose(p["l_crank"], p["l_follower"]):
        raise InputError(f"options 'l_crank', 'l_follower' = {p['l_crank']}, {p['l_follower']} m: the linkage is "
                         "a parallelogram (Bauchau's), the two must be equal")
    check_time_grid(p)


def crank_angle(p: dict):
    """The crank's drive law phi(t) (rad about z from the reference): RunUp, or ConstantRate if run_up = 0."""
    return RunUp(p["omega"], p["run_up"]) if p["run_up"] > 0 else ConstantRate(p["omega"])


def points(p: dict) -> dict:
    """A, B, C, D (m) at the reference."""
    a, b = p["l_crank"], p["l_coupler"]
    return {"A": np.zeros(3), "B": np.array([0.0, a, 0.0]), "C": np.array([b, a, 0.0]), "D": np.array([b, 0.0, 0.0])}


def rigid_points(t, p: dict) -> dict:
    """The designed rigid parallelogram at t (s, numpy): B, C and the coupler midpoint M (m), (..., 3)."""
    P = points(p)
    phi = np.asarray(crank_angle(p)(np.asarray(t, dtype=float)))
    c, s = np.cos(phi), np.sin(phi)
    B = np.stack([-s * P["B"][1], c * P["B"][1], 0.0 * phi], axis=-1)
    C = B + (P["C"] - P["B"])
    return {"B": B, "C": C, "M": (B + C) / 2}


def tilted_axis(p: dict) -> tuple:
    """C's revolute axis (sin tilt, 0, cos tilt)."""
    th = math.radians(p["tilt_deg"])
    return (math.sin(th), 0.0, math.cos(th))


def _frame(e) -> np.ndarray:
    """A link node's axes: x along the link, y = z x x in the plane, z."""
    e = np.asarray(e, dtype=float) / np.linalg.norm(e)
    return np.column_stack([e, np.cross([0.0, 0.0, 1.0], e), [0.0, 0.0, 1.0]])


def _mesh(p: dict) -> tuple:
    """The model's nodes, beams and design variables, no joints: (model, bodies)."""
    P = points(p)
    m = Material(p["E"], p["nu"], p["rho"])
    model = SpatialModel(gravity=(0.0, 0.0, -p["gravity"]))
    for nm in DESIGN:
        model.add_design_variable(nm)
    bodies = []
    for link, (s, e), n, w in zip(LINKS, (("A", "B"), ("B", "C"), ("C", "D")),
                                  (p["n_el"], 2 * p["n_el"], p["n_el"]), DESIGN):
        R = _frame(P[e] - P[s])
        names = [f"{s}{e}_{i}" for i in range(n + 1)]
        for i, nm in enumerate(names):
            model.add_node(nm, *(P[s] + (P[e] - P[s]) * i / n), rotation=R)
        section = Rectangle(m, shear_factor="cowper" if p["shear"] else None)
        beams = []
        for i in range(n):
            model.add_beam(f"{s}{e}_e{i}", names[i], names[i + 1], section, y_axis=tuple(R[:, 1]),
                           design={"b": w, "h": w})
            beams.append(f"{s}{e}_e{i}")
        bodies.append(Body(link, tuple(names), tuple(beams)))
    return model, bodies


def _drive(model: SpatialModel, p: dict) -> None:
    model.revolute(None, "AB_0", (0.0, 0.0, 1.0), "A")
    model.drive_rotation("A", crank_angle(p), "crank phi(t)")


def flexible_model(p: dict) -> tuple:
    """TACS's mechanism: revolutes at A, B, D about z and at C about the tilted axis; (model, bodies)."""
    model, bodies = _mesh(p)
    n = p["n_el"]
    _drive(model, p)
    model.revolute(f"AB_{n}", "BC_0", (0.0, 0.0, 1.0), "B")
    model.revolute(f"BC_{2 * n}", "CD_0", tilted_axis(p), "C")
    model.revolute(None, f"CD_{n}", (0.0, 0.0, 1.0), "D")
    return model, bodies


def rigid_twin(p: dict) -> SpatialModel:
    """The same nodes and beams on the non-redundant RSUR joints (module docstring): the rigid reference."""
    model, _ = _mesh(p)
    n = p["n_el"]
    _drive(model, p)
    model.spherical(f"AB_{n}", "BC_0", "B")
    model.universal(f"BC_{2 * n}", "CD_0", (0.0, 0.0, 1.0), (0.0, 1.0, 0.0), "C")
    model.revolute(None, f"CD_{n}", (0.0, 0.0, 1.0), "D")
    return model


class LinkKS:
    """``(q, t, d) -> [KS(crank), KS(coupler), KS(follower)]`` of ``sigma_vM / allowable`` over each link's
    stress points (:class:`~casmbs.design.stress3d.LazyStressRatios3D` rows: per beam, its xi = 0 points then
    its xi = 1 points, 8 each)."""

    def __init__(self, model: SpatialModel, bodies: list, allowable: float, rho: float):
        self.ratios = LazyStressRatios3D(model, allowable)
        col = {b.name: j for j, b in enumerate(model.beams)}
        self.rows = [[(2 * col[b] + end) * POINTS + i for b in body.beams for end in (0, 1) for i in range(POINTS)]
                     for body in bodies]
        self.ks = [aggregate_function("ks", rho, len(r)) for r in self.rows]

    def __call__(self, q, t, d):
        g = self.ratios(q, t, d)
        return ca.vertcat(*[f(g[r]) for f, r in zip(self.ks, self.rows)])


def build(**overrides) -> DesignProblem:
    """The spatial four-bar problem; ``overrides`` are PARAMS names. Solves nothing but the rigid reference."""
    p = parse_overrides(PARAMS, overrides)
    _validate(p)
    model, bodies = flexible_model(p)
    mid = f"BC_{p['n_el']}"
    twin = rigid_twin(p)

    def rigid_reference(t_grid):
        """The RSUR twin's rigid motion on ``t_grid`` (s): the EQSL's and the drawings' reference."""
        return solve_rigid(twin, t_grid)

    out3 = Outputs3D(model, rigid_reference(uniform_grid(p["h"], p["t_end"])))
    outputs = {f"d{c}_mid": out3.deflection(mid, c) for c in "xyz"}
    instants = tuple(round(k * p["output_dt"], 12) for k in range(int(round(p["t_end"] / p["output_dt"])) + 1))
    names = tuple(outputs)

    def mid_dev(q, t):
        return ca.sqrt(sum(outputs[k](q, t) ** 2 for k in names))

    link_ks = LinkKS(model, bodies, p["allowable"], p["ks_rho"])
    formulations = {
        "midpoint": Formulation("midpoint", "|x_mid - x_mid,rigid| <= limit (the coupler midpoint's deviation)",
                                p["t_end"], instants, mid_dev, p["limit"], names),
        "ks_stress": Formulation("ks_stress", "per link, KS(sigma_vM / allowable) <= 1 over its elements' end "
                                 "sections (casmbs.design.stress3d)", p["t_end"], instants, link_ks, 1.0,
                                 uses_design=True, groups=tuple((k, (i,)) for i, k in enumerate(LINKS))),
        "midpoint_ks_stress": Formulation(
            "midpoint_ks_stress", "[|x_mid - x_mid,rigid| / limit; KS(sigma_vM / allowable) per link] <= 1",
            p["t_end"], instants, lambda q, t, d: ca.vertcat(mid_dev(q, t) / p["limit"], link_ks(q, t, d)), 1.0,
            names, uses_design=True, groups=(("midpoint", (0,)),) + tuple((k, (i + 1,)) for i, k in enumerate(LINKS))),
        "stress": Formulation("stress", "sigma_vM / allowable <= 1 at 8 points of both end sections of every "
                              "beam element", p["t_end"], instants, LazyStressRatios3D(model, p["allowable"]), 1.0,
                              uses_design=True),
    }
    design0 = np.array([p[k] for k in DESIGN])
    return DesignProblem(
        name="spatial_four_bar", model=model, h=p["h"], rho_inf=p["rho_inf"], start=p["start"],
        design0=design0, lower=np.full(3, p["w_min"]), upper=np.full(3, p["w_max"]),
        formulations=formulations, outputs=outputs, bodies=tuple(bodies), params=p, rigid_reference=rigid_reference)
