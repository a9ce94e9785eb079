r"""Assembly of a validated :class:`~casmbs.fem.model3d.SpatialModel` into the planar model's :class:`System`.

The same residual as the planar assembly (:mod:`casmbs.fem.assembly`), on the spatial coordinates
(positions and Euler parameters, :mod:`casmbs.fem.model3d`)::

    r(q, v, acc, t, d) = M(q) acc + g_gyr(q, v) + g_int(q, d) - g_ext(q, v, t, d)
    Phi(q, t) = [joints and drives (casmbs.fem.joints3d);  (p_i . p_i - 1) / 2 per oriented node]

``g_int`` and the beams' part of ``M acc + g_gyr`` and ``g_ext`` from the 3-D beam element
(:mod:`casmbs.fem.beam3d`, ``beam3d_forces`` called per beam), the rest of ``M acc + g_gyr`` from
the point masses and the rigid bodies (:mod:`casmbs.fem.rigid_body3d`:
Lagrange's equations of their kinetic energy), ``g_ext`` gravity on them and the loads
(:mod:`casmbs.fem.loads3d`). The System's functions have the planar names and meanings, so the
simulator, the sensitivities and the methods use them without branching on the dimension. The
simulator adds the beams element by element as in 2-D (:mod:`casmbs.dynamics.step_kernels`, with
``System.element = "beam3d"``: one kernel mapped over the beams), ``residual_rest`` holds the rest;
``element_props(d)`` is (11, n_beams), :data:`casmbs.fem.beam3d.PROP_NAMES` per beam, and
``beam_offsets()`` the (8, n_beams) reference geometry (:func:`casmbs.fem.beam3d.reference_geometry`).
``residual`` (the whole model as one SX graph, for the methods that differentiate it as a whole)
calls the same element function per beam.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from . import beam3d
from .system import System
from .joints import constraint_rows
from .model3d import SpatialModel


def _point_forces(model: SpatialModel, q, v, acc, t, g, q_ref) -> tuple:
    """(f_ine, f_ext) of the point masses, rigid bodies and loads."""
    n = model.n_dof
    f_ine, f_ext = ca.SX.zeros(n), ca.SX.zeros(n)
    for pm in model.masses:
        i = model.node_dofs(pm.node)[:3]
        f_ine[i] += pm.mass * acc[i]
        f_ext[i] += pm.mass * g
    for rb in model.rigid_bodies:
        i = model.node_dofs(rb.node)
        f_ine[i] += rb.inertia_force(q[i], v[i], acc[i])
        f_ext[i] += rb.gravity_force(q[i], list(model.gravity))
    for load in model.loads:
        blocks = [model.node_dofs(nd) for nd in load.nodes]
        i = [j for b in blocks for j in b]
        f_ext[i] += load.generalized_force(q[i], v[i], t, ca.DM(q_ref[i]), [len(b) for b in blocks])
    return f_ine, f_ext


def beam_geometry3d(model: SpatialModel) -> tuple:
    """(L0 (n_beams,) [m], geometry (8, n_beams): :func:`casmbs.fem.beam3d.reference_geometry` per beam)."""
    L0, geo = [], []
    for b in model.beams:
        n1, n2 = model.nodes[b.node1], model.nodes[b.node2]
        L0.append(float(np.linalg.norm(b.chord(model.nodes))))
        geo.append(beam3d.reference_geometry(n1.position, n2.position, n1.quaternion, n2.quaternion,
                                             b.section_y_axis(model.nodes)))
    return np.array(L0), np.array(geo).T.reshape(8, len(model.beams))


def _beam_forces(model: SpatialModel, q, v, acc, d, g) -> tuple:
    """(f_int, f_ine, f_ext, props (11, n_beams), sections, L0) of the 3-D beams, one element kernel
    (``beam3d_forces``) called per beam in the SX graph."""
    n = model.n_dof
    f_int, f_ine, f_ext = ca.SX.zeros(n), ca.SX.zeros(n), ca.SX.zeros(n)
    L0, geo = beam_geometry3d(model)
    forces = beam3d.functions()["forces"]
    names = beam3d.PROP_NAMES[:-1]
    sections, cols = [], []
    for k, b in enumerate(model.beams):
        p = b.section.evaluate(model.beam_values(b, d))
        sections.append(p)
        props = ca.vertcat(*[p[name] for name in names], L0[k])
        cols.append(props)
        i = model.node_dofs(b.node1) + model.node_dofs(b.node2)
        fi, fa, fe = forces(q[i], v[i], acc[i], props, ca.DM(geo[:, k]), g)
        f_int[i] += fi
        f_ine[i] += fa
        f_ext[i] += fe
    props = ca.horzcat(*cols) if cols else ca.SX(len(beam3d.PROP_NAMES), 0)
    return f_int, f_ine, f_ext, props, sections, L0


def assemble3d(model: SpatialModel) -> System:
    """Validate ``model`` and build its :class:`System` of CasADi functions."""
    model.validate()
    n, nd = model.n_dof, len(model.design_names)
    q, v, acc = ca.SX.sym("q", n), ca.SX.sym("v", n), ca.SX.sym("acc", n)
    t, d = ca.SX.sym("t"), ca.SX.sym("d", nd)
    g = ca.DM(list(model.gravity))
    q_ref = np.array(model.reference_coordinates(), dtype=float)

    f_int, f_ine, f_ext, props, sections, L0 = _beam_forces(model, q, v, acc, d, g)
    f_ine_p, f_ext_p = _point_forces(model, q, v, acc, t, g, q_ref)
    r_rest = f_ine_p - f_ext_p
    f_ine, f_ext = f_ine + f_ine_p, f_ext + f_ext_p
    r = f_ine + f_int - f_ext
    r_static_t = ca.substitute(f_int - f_ext, ca.vertcat(v, acc), ca.SX.zeros(2 * n))
    r_static = ca.substitute(r_static_t, t, ca.SX(0))
    M = ca.jacobian(f_ine, acc)
    rows = constraint_rows(model.bound_constraints(), model.node_coordinates(q), t)
    phi = ca.vertcat(*rows) if rows else ca.SX(0, 1)
    phi_q = ca.jacobian(phi, q)
    phi_t = ca.jacobian(phi, t)
    phi_tt = ca.jacobian(phi_t, t)
    mass = ca.SX(0)
    for k, (b, p) in enumerate(zip(model.beams, sections)):
        if any(isinstance(val, str) for val in model.beam_parameters(b).values()):
            mass += p["rhoA"] * L0[k]
    if model.objective is None:
        objective = mass
    else:
        fn, _ = model.objective
        objective = fn({name: d[i] for i, name in enumerate(model.design_names)}, mass)
    args, names = [q, v, acc, t, d], ["q", "v", "acc", "t", "d"]
    return System(
        model=model, n_dof=n, n_con=int(phi.numel()), n_design=nd,
        residual=ca.Function("dyn_residual", args, [r], names, ["r"]),
        static_residual=ca.Function("static_residual", [q, d], [r_static], ["q", "d"], ["r"]),
        internal_force=ca.Function("internal_force", [q, d], [f_int], ["q", "d"], ["f_int"]),
        mass_matrix=ca.Function("mass_matrix", [q, d], [ca.substitute(M, v, ca.SX.zeros(n))], ["q", "d"], ["M"]),
        phi=ca.Function("phi", [q, t], [phi], ["q", "t"], ["phi"]),
        phi_q=ca.Function("phi_q", [q, t], [phi_q], ["q", "t"], ["phi_q"]),
        phi_t=ca.Function("phi_t", [q, t], [phi_t], ["q", "t"], ["phi_t"]),
        phi_tt=ca.Function("phi_tt", [q, t], [phi_tt], ["q", "t"], ["phi_tt"]),
        structural_mass=ca.Function("structural_mass", [d], [mass], ["d"], ["mass"]),
        objective=ca.Function("objective", [d], [objective], ["d"], ["f"]),
        element_props=ca.Function("element_props", [d], [props], ["d"], ["props"]),
        q_ref=q_ref,
        static_residual_at=ca.Function("static_residual_at", [q, t, d], [r_static_t], ["q", "t", "d"], ["r"]),
        external_force=ca.Function("external_force", [q, v, t, d], [f_ext], ["q", "v", "t", "d"], ["g_ext"]),
        element_stress=None,      # the planar stresses (casmbs.design.stress) do not apply to beam3d
        residual_rest=ca.Function("dyn_residual_rest", args, [r_rest], names, ["r"]),
        element="beam3d", element_geometry=beam_geometry3d(model)[1],
    )


def energy_functions(model: SpatialModel) -> dict:
    """``kinetic_energy(q, v) -> T`` [J], ``potential_energy(q) -> V`` [J] (gravity on masses and bodies)
    and ``angular_momentum(q, v) -> L`` (3,) [kg m^2/s] about the origin, of the point masses and rigid
    bodies (SX), for checks of conservation."""
    n = model.n_dof
    q, v = ca.SX.sym("q", n), ca.SX.sym("v", n)
    g = ca.DM(list(model.gravity))
    T, V, Lm = ca.SX(0), ca.SX(0), ca.SX.zeros(3)
    for pm in model.masses:
        i = model.node_dofs(pm.node)[:3]
        T += 0.5 * pm.mass * ca.dot(v[i], v[i])
        V -= pm.mass * ca.dot(g, q[i])
        Lm += pm.mass * ca.cross(q[i], v[i])
    for rb in model.rigid_bodies:
        i = model.node_dofs(rb.node)
        T += rb.kinetic_energy(q[i], v[i])
        V += rb.potential(q[i], list(model.gravity))
        Lm += rb.angular_momentum(q[i], v[i])
    return {"kinetic_energy": ca.Function("kinetic_energy", [q, v], [T], ["q", "v"], ["T"]),
            "potential_energy": ca.Function("potential_energy", [q], [V], ["q"], ["V"]),
            "angular_momentum": ca.Function("angular_momentum", [q, v], [Lm], ["q", "v"], ["L"])}
