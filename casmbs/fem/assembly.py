r"""Assembly of a validated :class:`~casmbs.fem.model.Model` into named CasADi functions.

Element kernels are built once (:mod:`casmbs.fem.beam2d`, :mod:`casmbs.fem.plane_stress`) and
applied with ``map`` over the beams and over each continuum body's elements; element vectors are
scattered into the global vector by a constant sparse matrix, so the graph grows with the kinds of
operations, not with the mesh. A continuum body's element properties (E, rho) are expressions of
its densities (``ContinuumBody.design``, :mod:`casmbs.design.topology`); like the beams' forces,
they are left out of ``residual_rest`` (the step kernels of :mod:`casmbs.dynamics.step_kernels` map
one element kernel over the beams and one over the continuum elements).

Global dynamic residual, without constraint forces (paper Eq. 1 moved to one side)::

    r(q, v, acc, t, d) = M(q) acc + g_gyr(q, v) + g_int(q, d) - g_ext(q, v, t, d)

``M acc + g_gyr`` collects the inertia forces of the beams, point masses, rigid
bodies (:mod:`casmbs.fem.rigid_body`) and floating-frame bodies (:mod:`casmbs.fem.ffr`),
``g_int`` the beams' and FFR bodies' internal forces,
``g_ext`` gravity on beams, point masses and rigid bodies plus the loads and
spring-dampers of :mod:`casmbs.fem.loads` (which may depend on q, v and t).
Constraint forces enter as ``Phi_q(q, t)^T lam``. Static residual, at rest::

    r_s(q, t, d) = g_int(q, d) - g_ext(q, 0, t, d),     r_s(q, d) = r_s(q, 0, d)

Functions built (all SX, names in brackets):

* ``residual(q, v, acc, t, d) -> r``                 ["dyn_residual"]
* ``residual_rest(q, v, acc, t, d) -> r`` without the beams and the continuum bodies (FFR bodies included)
  ["dyn_residual_rest"] (the simulator's step kernels add the beams and the continuum element by element,
  :mod:`casmbs.dynamics.step_kernels`)
* ``static_residual(q, d) -> r_s``  (loads at t = 0)  ["static_residual"]
* ``static_residual_at(q, t, d) -> r_s``              ["static_residual_at"]
* ``external_force(q, v, t, d) -> g_ext``             ["external_force"]
* ``internal_force(q, d) -> g_int``                  ["internal_force"]
* ``mass_matrix(q, d) -> M``                         ["mass_matrix"]
* ``phi(q, t) -> Phi``, with ``phi_q``, ``phi_t``, ``phi_tt`` (for linear-in-time use)
* ``structural_mass(d) -> m``  [kg], mass of the designable beams (a section parameter bound
  to a design variable): ``sum_e rhoA_e L0_e``; a fixed beam's mass is design-independent
  and left out of the objective;
* ``objective(d) -> f``, the declared objective (:meth:`Model.set_objective`), by default ``structural_mass``;
* ``element_props(d) -> (6, n_beams)`` (EA, EI, c_shear, rhoA, rhoI, L0) and
  ``element_stress(d) -> (3, n_beams)`` (A, I, c), from each beam's section
  (:mod:`casmbs.fem.sections`) at its parameters: fixed numbers or entries of the
  design vector ``d`` (SI, the model's declared order).
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from . import beam2d, plane_stress
from .joints import constraint_rows
from .model import Model
from .system import System, beam_dof_table, beam_geometry, system_from_forces

__all__ = ["System", "assemble", "beam_dof_table", "beam_geometry", "mapped_element_props"]


def _ffr():
    """:mod:`casmbs.fem.ffr`, imported when the first FFR body is assembled (a model without one never loads
    it, nor its modal reduction)."""
    from . import ffr
    return ffr


def _section_values(model: Model, d: ca.SX, mapped: bool = True) -> list:
    """Per beam, its section's properties (EA, EI, c_shear, rhoA, rhoI, c, A, I) at the design d (SI).

    Each section parameter is a fixed number or the entry of d of its design
    variable (:meth:`Model.beam_values`; ``mapped=False``: d is already ``W d``, the design map's
    image); one variable may size several beams.
    """
    return [b.section.evaluate(model.beam_values(b, d, mapped)) for b in model.beams]


def _props_expr(model: Model, d: ca.SX, sections=None) -> ca.SX:
    """(6, n_beams) element properties (:data:`beam2d.PROP_NAMES`) from the design vector d (SI)."""
    L0, _ = beam_geometry(model)
    cols = []
    for k, p in enumerate(_section_values(model, d) if sections is None else sections):
        cols.append(ca.vertcat(p["EA"], p["EI"], p["c_shear"], p["rhoA"], p["rhoI"], L0[k]))
    return ca.horzcat(*cols) if cols else ca.SX(6, 0)


def mapped_element_props(model: Model, slots=None) -> ca.Function:
    """``element_props_mapped(p) -> (6, n_beams)``: ``element_props`` of the values the sections see,
    ``p = W d`` with ``W`` the model's ``design_map`` (a design filter), so that ``element_props(d) =
    element_props_mapped(W d)``; without a design map the two are the same function. SX, built per call
    (the step kernels take it when they apply the filter outside, :mod:`casmbs.dynamics.step_kernels`).
    ``slots`` (design-variable names, every one a beam's section is bound to): ``p`` holds their values
    only, in this order (``W``'s rows at them; a design mesh finer than the beams)."""
    if slots is None:
        p = ca.SX.sym("p", len(model.design_names))
        sections = _section_values(model, p, mapped=False)
    else:
        p = ca.SX.sym("p", len(slots))
        at = {name: p[k] for k, name in enumerate(slots)}
        sections = [b.section.evaluate({k: at[v] if isinstance(v, str) else v
                                        for k, v in model.beam_parameters(b).items()}) for b in model.beams]
    props = _props_expr(model, p, sections)
    return ca.Function("element_props_mapped", [p], [props], ["p"], ["props"])


def _stress_expr(sections) -> ca.SX:
    """(3, n_beams) rows A [m^2], I [m^4], c [m] for ``sigma_max = |N|/A + |M| c/I``."""
    cols = [ca.vertcat(p["A"], p["I"], p["c"]) for p in sections]
    return ca.horzcat(*cols) if cols else ca.SX(3, 0)


def _scatter_matrix(model: Model) -> ca.DM:
    table = beam_dof_table(model)
    n_b = len(model.beams)
    rows = table.ravel(order="C")
    cols = np.arange(6 * n_b)
    sp = ca.Sparsity.triplet(model.n_dof, 6 * n_b, rows.tolist(), cols.tolist())
    return ca.DM(sp, 1.0)


def _constraint_expr(model: Model, q: ca.SX, t: ca.SX) -> ca.SX:
    """``Phi(q, t)``: every joint's residual rows (:mod:`casmbs.fem.joints`), in the model's order."""
    rows = constraint_rows(model.bound_constraints(), model.coordinates(q), t)
    return ca.vertcat(*rows) if rows else ca.SX(0, 1)


def _point_forces(model: Model, q, v, acc, t, g, q_ref) -> tuple:
    """(f_ine, f_ext) of the point masses, rigid bodies and loads (everything but the beams)."""
    n = model.n_dof
    f_ine, f_ext = ca.SX.zeros(n), ca.SX.zeros(n)
    for pm in model.masses:
        ix, iy, it = model.node_dofs(pm.node)
        f_ine[ix] += pm.mass * acc[ix]
        f_ine[iy] += pm.mass * acc[iy]
        f_ine[it] += pm.inertia * acc[it]
        f_ext[ix] += pm.mass * g[0]
        f_ext[iy] += pm.mass * g[1]
    for rb in model.rigid_bodies:
        i = model.node_dofs(rb.node)
        f_ine[i] += rb.inertia_force(q[i], v[i], acc[i])
        f_ext[i] += rb.gravity_force(q[i], g)
    virtual = model.virtual_nodes()
    for load in model.loads:
        if any(nd in virtual for nd in load.nodes):
            f_ext += _mapped_load(model, load, q, v, t)
            continue
        i = [j for nd in load.nodes for j in model.node_dofs(nd)]
        f_ext[i] += load.generalized_force(q[i], v[i], t, ca.DM(q_ref[i]))
    return f_ine, f_ext


def _mapped_load(model: Model, load, q, v, t) -> ca.SX:
    """A load on virtual nodes (FFR bodies): ``J^T f(X(q), J v)``, ``X`` the nodes' coordinate expressions."""
    coords = model.coordinates(q)
    X = ca.vertcat(*[ca.vertcat(*coords(nd)) for nd in load.nodes])
    J = ca.jacobian(X, q)
    nodes = model.joint_nodes()
    X_ref = ca.DM([c for nd in load.nodes for c in (nodes[nd].x, nodes[nd].y, nodes[nd].theta)])
    return J.T @ load.generalized_force(X, J @ v, t, X_ref)


def _ffr_forces(model: Model, q, v, acc, d, g, kappa=None) -> tuple:
    """(f_int, f_ine, f_ext) (n,) of the floating-frame bodies (:func:`casmbs.fem.ffr.forces_function`);
    ``kappa`` (SX, :func:`ffr_kernel_parameters`' output): the bodies' invariants as that input, else
    expressions of ``d`` with the bases' numbers as constants."""
    n = model.n_dof
    f_int, f_ine, f_ext = ca.SX.zeros(n), ca.SX.zeros(n), ca.SX.zeros(n)
    start = 0
    for b in model.ffr_bodies:
        props = model.ffr_props(b, d)
        F = _ffr().forces_function(b, model.ffr_basis(b), props, d, parametric=kappa is not None)
        i = model.ffr_dofs(b)
        if kappa is not None:
            k = F.size1_in(4)
            Fi, Fa, Fe = F(q[i], v[i], acc[i], g, kappa[start:start + k])
            start += k
        else:
            Fi, Fa, Fe = F(q[i], v[i], acc[i], d, g)
        f_int[i] += Fi
        f_ine[i] += Fa
        f_ext[i] += Fe
    return f_int, f_ine, f_ext


def ffr_kernel_parameters(model: Model) -> ca.Function:
    r"""``ffr_kernel_params(d, beta) -> kappa``: every FFR body's :func:`casmbs.fem.ffr.kernel_parameters_function`,
    body after body (``beta`` as :func:`ffr_parameters`): the invariants the step kernels take as an input,
    computed once per simulation. The design derivative of a kernel input through them::

        dkappa/dd = kappa_d + kappa_beta B,      B = dbeta/dd (0 for the fixed basis)
    """
    d = ca.SX.sym("d", len(model.design_names))
    betas, kappas = [], []
    for k, b in enumerate(model.ffr_bodies):
        f = _ffr().kernel_parameters_function(b, model.ffr_basis(b), model.ffr_props(b, d), d)
        beta = ca.SX.sym(f"beta{k}", f.size1_in(1))
        betas.append(beta)
        kappas.append(f(d, beta))
    beta = ca.vertcat(*betas) if betas else ca.SX(0, 1)
    kappa = ca.vertcat(*kappas) if kappas else ca.SX(0, 1)
    return ca.Function("ffr_kernel_params", [d, beta], [kappa], ["d", "beta"], ["kappa"])


def ffr_kernel_blocks(model: Model) -> list:
    """``[(body, start, size)]``: each FFR body's block of ``kappa`` (:func:`ffr_kernel_parameters`; its last
    ``Phi.size`` entries are ``Phi``, column-major)."""
    out, start = [], 0
    for b in model.ffr_bodies:
        nq = model.ffr_basis(b).Phi.shape[1]
        size = sum(r * c for r, c in _ffr().modal_reduction.invariant_shapes(nq).values()) + model.ffr_basis(b).Phi.size
        out.append((b, start, size))
        start += size
    return out


def ffr_parameters(model: Model) -> np.ndarray:
    """The FFR bodies' basis parameters (:func:`casmbs.fem.ffr.basis_parameters`) at their current bases."""
    d = ca.SX.sym("d", len(model.design_names))
    parts = [_ffr().basis_parameters(b, model.ffr_basis(b), model.ffr_props(b, d)) for b in model.ffr_bodies]
    return np.concatenate(parts) if parts else np.zeros(0)


def ffr_parameter_jacobian(model: Model, design) -> np.ndarray:
    """``dbeta/dd`` (n_param, n_design) at ``design`` (SI) with every FFR basis following the design
    (:func:`casmbs.fem.ffr.basis_parameter_jacobian`; rows as :func:`ffr_parameters` once the bases are
    computed at ``design``, :meth:`Model.set_ffr_basis`). For ``Simulator.basis_jacobian``."""
    d = ca.SX.sym("d", len(model.design_names))
    x = model.check_design(design)
    parts = [_ffr().basis_parameter_jacobian(b, model.ffr_props(b, d), d, x)[1] for b in model.ffr_bodies]
    return np.vstack(parts) if parts else np.zeros((0, len(model.design_names)))


def _ffr_mass(model: Model, d) -> ca.SX:
    """Mass of the FFR bodies' designable elements (a section parameter bound to a design variable), kg."""
    mass = 0
    for b in model.ffr_bodies:
        mesh = _ffr().body_mesh(b)
        for e, (_, _, L, _), p in zip(b.elements, mesh.elements, model.ffr_props(b, d)):
            if any(isinstance(val, str) for val in model.beam_parameters(e).values()):
                mass += p["rhoA"] * L
    return mass


def _parametric_rest(model: Model, q, v, acc, t, d, g, q_ref) -> dict:
    """``basis_params``, ``kernel_params``, ``residual_rest_k`` and ``residual_rest_p`` of :class:`System` (the
    FFR forces in the invariants ``kappa``, or in ``beta`` through them; loads on virtual nodes and the joints
    keep their bases' numbers: Craig-Bampton interface rows do not change)."""
    if not model.ffr_bodies:
        return {}
    values = ffr_parameters(model)
    beta = ca.SX.sym("beta", values.size)
    params = ffr_kernel_parameters(model)
    kappa = ca.SX.sym("kappa", params.size1_out(0))
    f_ine, f_ext = _point_forces(model, q, v, acc, t, g, q_ref)
    fi, fa, fe = _ffr_forces(model, q, v, acc, d, g, kappa)
    r = fi + f_ine + fa - f_ext - fe
    rest_k = ca.Function("dyn_residual_rest_k", [q, v, acc, t, d, kappa], [r], ["q", "v", "acc", "t", "d", "kappa"],
                         ["r"])
    return {"basis_params": values, "kernel_params": params, "residual_rest_k": rest_k,
            "residual_rest_p": ca.Function("dyn_residual_rest_p", [q, v, acc, t, d, beta],
                                           [rest_k(q, v, acc, t, d, params(d, beta))],
                                           ["q", "v", "acc", "t", "d", "beta"], ["r"])}


def continuum_dof_table(model: Model, body) -> np.ndarray:
    """(n_e, 8) global dof indices of each element's nodal x, y."""
    return np.array([[i for nd in el for i in model.node_dofs(nd)] for el in body.elements], dtype=int)


def continuum_forces(model: Model, q, v, acc, d, g) -> tuple:
    """(f_int, f_ine, f_ext) of the continuum bodies (:mod:`casmbs.fem.plane_stress`), one element
    kernel mapped over each body's elements and scattered into the global coordinates."""
    n = model.n_dof
    f_int, f_ine, f_ext = ca.SX.zeros(n), ca.SX.zeros(n), ca.SX.zeros(n)
    index = {name: i for i, name in enumerate(model.design_names)}
    for body in model.continua:
        table = continuum_dof_table(model, body)
        n_e = table.shape[0]
        gather = lambda x: ca.horzcat(*[x[list(row)] for row in table])  # noqa: E731
        props = body.properties(lambda name: d[index[name]])
        X = ca.DM(body.reference_coordinates(model.nodes).T)
        Fi, Fa, Fe = plane_stress.functions()["forces"].map(n_e)(gather(q), gather(v), gather(acc), X, props,
                                                                ca.repmat(g, 1, n_e))
        sp = ca.Sparsity.triplet(n, 8 * n_e, table.ravel().tolist(), list(range(8 * n_e)))
        S = ca.DM(sp, 1.0)
        f_int, f_ine, f_ext = f_int + S @ ca.vec(Fi), f_ine + S @ ca.vec(Fa), f_ext + S @ ca.vec(Fe)
    return f_int, f_ine, f_ext


def continuum_mass(model: Model, d) -> ca.SX:
    """Mass (kg) of the continuum bodies that have a density design, ``sum_e rho_e t A_e``."""
    index = {name: i for i, name in enumerate(model.design_names)}
    mass = 0
    for body in model.continua:
        if body.design is not None:
            area = plane_stress.element_areas(body.reference_coordinates(model.nodes))
            props = body.properties(lambda name: d[index[name]])
            mass += ca.dot(props[2, :].T * props[3, :].T, ca.DM(area))
    return mass


def assemble(model: Model | SpatialModel) -> System:  # noqa: F821 - SpatialModel: casmbs.fem.model3d
    """Validate ``model`` and build its :class:`System` of CasADi functions (a spatial model: by
    :func:`casmbs.fem.assembly3d.assemble3d`, imported when one comes: a planar solve does not load the
    spatial modules)."""
    if not isinstance(model, Model):
        from .model3d import SpatialModel
        if isinstance(model, SpatialModel):
            from .assembly3d import assemble3d
            return assemble3d(model)
    model.validate()
    n, nd = model.n_dof, len(model.design_names)
    q, v, acc = ca.SX.sym("q", n), ca.SX.sym("v", n), ca.SX.sym("acc", n)
    t, d = ca.SX.sym("t"), ca.SX.sym("d", nd)
    g = ca.DM(list(model.gravity))

    ef = beam2d.functions()
    n_b = len(model.beams)
    table = beam_dof_table(model)
    _, offsets = beam_geometry(model)
    sections = _section_values(model, d)
    props = _props_expr(model, d, sections)
    f_int = ca.SX.zeros(n)
    f_ine = ca.SX.zeros(n)
    f_ext = ca.SX.zeros(n)
    if n_b:
        gather = lambda x: ca.horzcat(*[x[list(row)] for row in table])  # noqa: E731
        forces = ef["forces"].map(n_b)
        Fi, Fa, Fe = forces(gather(q), gather(v), gather(acc), props, ca.DM(offsets), ca.repmat(g, 1, n_b))
        S = _scatter_matrix(model)
        f_int, f_ine, f_ext = S @ ca.vec(Fi), S @ ca.vec(Fa), S @ ca.vec(Fe)
    q_ref = np.array(model.reference_coordinates(), dtype=float)
    f_ine_rest, f_ext_rest = _point_forces(model, q, v, acc, t, g, q_ref)
    ffr_int, ffr_ine, ffr_ext = _ffr_forces(model, q, v, acc, d, g)
    f_ine_rest, f_ext_rest = f_ine_rest + ffr_ine, f_ext_rest + ffr_ext
    c_int, c_ine, c_ext = continuum_forces(model, q, v, acc, d, g)
    # the continuum is an element group of the step kernels (casmbs/dynamics/step_kernels.py), not "rest"
    r_rest = ffr_int + f_ine_rest - f_ext_rest
    f_int = f_int + ffr_int + c_int
    f_ine, f_ext = f_ine + f_ine_rest + c_ine, f_ext + f_ext_rest + c_ext

    phi = _constraint_expr(model, q, t)

    mass = 0
    L0, _ = beam_geometry(model)
    for k, (b, p) in enumerate(zip(model.beams, sections)):
        if any(isinstance(v, str) for v in model.beam_parameters(b).values()):
            mass += p["rhoA"] * L0[k]
    mass += _ffr_mass(model, d)
    mass = mass + continuum_mass(model, d)
    return system_from_forces(
        model, model.n_constraints, (q, v, acc, t, d), (f_int, f_ine, f_ext), phi, props, mass, q_ref, r_rest,
        element_stress=ca.Function("element_stress", [d], [_stress_expr(sections)], ["d"], ["A_I_c"]),
        **_parametric_rest(model, q, v, acc, t, d, g, q_ref))
