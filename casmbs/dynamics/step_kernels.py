r"""The fast path's step kernels, assembled from one element kernel so that their code does not grow with the mesh.

The generalized-alpha step residual (:func:`casmbs.dynamics.genalpha.step_residual`)
in the rootfinder's unknowns ``z = (q1, mu1)`` given ``par = (q0, v0, acc0, a0, t1, h, d)``::

    R(z; par) = [beta h^2 (S vec(f_e) + r_rest(q1, v1, acc1, t1, d)) + Phi_q^T mu1;  Phi(q1, t1)]

with ``(v1, acc1)`` from ``q1`` by the Newmark update (Eqs. 4-6, linear), ``f_e``
the element residual ``f_ine + f_int - f_ext`` of beam e (:mod:`casmbs.fem.beam2d`)
at its nodal ``(q1, v1, acc1)``, ``S`` the constant scatter of element into global
coordinates and ``r_rest`` the point masses, rigid bodies and loads
(``System.residual_rest``). Its Jacobian in ``z``::

    R_z = [[beta h^2 (sum_e S_e K_e S_e^T + K_rest) + d(Phi_q^T mu1)/dq1,  Phi_q^T],
           [Phi_q,                                                          0      ]]

    K_e = df_e/dq + c_v df_e/dv + c_a df_e/dacc,   c_v = dv1/dq1 = gamma / (beta h),
    c_a = dacc1/dq1 = (1 - alpha_m) / ((1 - alpha_f) beta h^2)

(``K_rest`` likewise). One SX element kernel ``beam2d_step(q, v, acc, props, offsets,
g, c_v, c_a) -> (f_e, K_e)`` is built once and called through ``map`` over the
beams in an MX graph; the element matrices enter the global sparse matrix by a
constant 0/1 matrix from their entries to its nonzeros. Generated C therefore
holds the element kernel once and a loop over the beams: 0.2 MB for any mesh
instead of 3 MB (4 beams) to 7.4 MB (8 beams) for the expanded SX graph.
The two kernels equal the expanded ones to round-off (tests/test_codegen.py).

The elements come in groups (:class:`casmbs.fem.system.ElementGroup`, ``System.element_groups()``):
each a kernel (:data:`ELEMENTS`: ``beam2d``, 6 coordinates per beam, or, for a spatial system
(:mod:`casmbs.fem.assembly3d`), ``beam3d``, 14), its dof table, its properties ``props(d)`` and its
reference geometry; :class:`GroupAssembly` gathers, maps and scatters one group, and every kernel
and scatter is sized from the element's ``forces`` function, so the planar and spatial systems (and
a further element kind, given its ``forces``) share this code::

    r = sum_groups sum_e S_e f_e + r_rest,    R_z's top-left block = beta h^2 (sum_groups sum_e S_e K_e S_e^T + K_rest) + ...

``System.expanded()`` has no groups (``r_rest = r``, every element in one SX graph): the reference
the element path equals to round-off (tests/test_codegen.py planar, tests/test_element_groups.py
spatial). On the 3-D beams the element path is what keeps the C of the kernels independent of the
mesh: beam3d's residual (``functions()["residual"]``, one reverse sweep, 5.4 k instructions against
7.3 k for the sum of its ``forces``; beam2d 1.4 k), its step kernel ``(f_e, K_e)`` 0.11 M (0.15 M from
``forces``) and its partials kernel ``(f_q, f_v, f_acc, f_props)`` 0.14 M (one Jacobian in all four inputs),
each once in the C whatever the number of beams: 7.1 MB of C for the spatial robot's three step kernels,
above ``AUTO_COMPILE_MAX_SOURCE_BYTES``; the 3.1 MB that a simulation needs (``ga_step_G``,
``ga_step_G_jac_z``) and the 4.2 MB of the derivatives (``ga_step_G``, ``jac_ga_step_G``: the residual and
partials kernels, no step kernel) compile by default as libraries of their own
(:mod:`casmbs.dynamics.simulate_build`, "Libraries by use").

The design filter outside the kernels. With a design filter (``Model.design_map``, the sparse ``W`` of
:mod:`casmbs.design.filters`) the sections see ``p = W d``. The kernels take ``p`` as their design input
(:func:`kernel_groups`: the beams' properties of ``p``, no ``W`` inside) and ``W`` is applied in scipy
before (:func:`filtered_design`) and its transpose to the design gradients after (the chain rule
``dF/dd = W^T dF/dp``, :func:`filter_transpose`; the simulator's ``design_map``), so the generated C does
not depend on the filter (``W`` has about ``2 r / h`` nonzeros a row: inside the kernels, each beam's
properties summed that many design values; docs/large-scale.md has the sizes). It applies where nothing
else in the kernels sees a filtered variable (:func:`outside_filter`); elsewhere (FFR bodies, continua, the
spatial beams, ``System.expanded``) ``W`` stays inside, as in the system's own functions and in
``residual_partials(system)`` and ``sensitivity_partials`` of the design ``d``.
"""
from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np

from . import genalpha
from ..fem import beam2d
from .continuum_kernels import ContinuumAssembly, assembled_continua, continuum_kernels
from .element_scatter import block_scatter
from .kernel_filter import (filter_map, filter_transpose, filtered_design, kernel_filter_size,  # noqa: F401
                            kernel_slots, outside_filter, rest_design)

#: the element kinds by ``ElementGroup.element``: each module's ``functions()["forces"]`` (or its
#: ``"residual"``, the sum ``f_ine + f_int - f_ext`` in one graph) is the element kernel; a spatial kind's
#: module is imported when its first group comes (:func:`element_module`: a planar run does not load beam3d)
ELEMENTS = {"beam2d": beam2d, "beam3d": None}

_ELEMENT: dict = {}
_CSE = {"cse": True}
#: the elements whose kernels are built with common subexpressions merged (beam2d: 26 % fewer
#: instructions); beam3d's kernels (5.4 k instructions for its residual, 0.11 M for f and K) take
#: minutes to merge for 1.5 % fewer, so they are built without
CSE_ELEMENTS = frozenset({"beam2d"})


def element_module(element: str):
    """The ``casmbs.fem`` module of the element kind ``element`` (:data:`ELEMENTS`), imported on first use."""
    if ELEMENTS.get(element) is None and element == "beam3d":
        from ..fem import beam3d                  # lazy: spatial systems only
        ELEMENTS["beam3d"] = beam3d
    return ELEMENTS[element]


def _options(element: str) -> dict:
    return _CSE if element in CSE_ELEMENTS else {}


def _element_symbols(element: str) -> tuple:
    """(forces function, symbols q, v, acc, props, offsets, g) of the element ``element`` (a module of
    ``casmbs.fem``: ``beam2d``, 6 coordinates; ``beam3d``, 14), sized from its ``forces`` function."""
    forces = element_module(element).functions()["forces"]
    ne, npr, no, ng = (forces.size1_in(i) for i in (0, 3, 4, 5))
    return (forces, ca.SX.sym("q", ne), ca.SX.sym("v", ne), ca.SX.sym("acc", ne), ca.SX.sym("props", npr),
            ca.SX.sym("offsets", no), ca.SX.sym("g", ng))


#: use an element's ``functions()["residual"]`` where it has one (False: the sum of its ``forces``, the
#: former kernels; scripts/bench_spatial.py ``--kernel both`` measures the two)
ELEMENT_RESIDUAL = True


def _element_residual(element: str, q, v, acc, props, off, g):
    """``f_e = f_ine + f_int - f_ext`` of the element: its ``functions()["residual"]`` where it has one
    (beam3d: one reverse sweep, 25 % fewer instructions) and :data:`ELEMENT_RESIDUAL`, else the sum of
    its ``forces``."""
    fns = element_module(element).functions()
    if ELEMENT_RESIDUAL and "residual" in fns:
        return fns["residual"](q, v, acc, props, off, g)
    f_int, f_ine, f_ext = fns["forces"](q, v, acc, props, off, g)
    return f_ine + f_int - f_ext


def _partials(element: str, f, inputs) -> list:
    """``[df/dx for x in inputs]``, dense: for an element built without common subexpressions merged
    (:data:`CSE_ELEMENTS`) one Jacobian in all the inputs, split by columns (beam3d: 137 k instructions
    for ``(f_q, f_v, f_acc, f_props)`` against 193 k as four Jacobians, whose sweeps each repeat the
    nominal graph); else one Jacobian per input (beam2d with merging: 14 k against 17 k)."""
    if element in CSE_ELEMENTS:
        return [ca.densify(ca.jacobian(f, x)) for x in inputs]
    J = ca.densify(ca.jacobian(f, ca.vertcat(*inputs)))
    cols = np.cumsum([0] + [x.numel() for x in inputs]).tolist()
    return [J[:, cols[i]:cols[i + 1]] for i in range(len(inputs))]


def element_partials_kernel(element: str = "beam2d") -> ca.Function:
    """``<element>_step_jac(q, v, acc, props, offsets, g) -> (f_q, f_v, f_acc, f_props)``: the element
    residual's partial derivatives in its coordinates and in its own section properties (n_e, n_props),
    independent of the design vector (SX, built once per element). The design enters outside, through the
    sparse ``dprops/dd`` (:func:`props_partial`)."""
    key = ("jac", element, ELEMENT_RESIDUAL)
    if key not in _ELEMENT:
        forces, q, v, acc, props, off, g = _element_symbols(element)
        f = _element_residual(element, q, v, acc, props, off, g)
        outs = _partials(element, f, (q, v, acc, props))
        _ELEMENT[key] = ca.Function(f"{element}_step_jac", [q, v, acc, props, off, g], outs,
                                    ["q", "v", "acc", "props", "offsets", "g"], ["f_q", "f_v", "f_acc", "f_props"],
                                    _options(element))
    return _ELEMENT[key]


def element_sensitivity_kernel(element: str = "beam2d") -> ca.Function:
    """``<element>_sens(q, v, acc, props, offsets, g, c_v, c_a) -> (K_e, f_v, f_acc, f_props)``: the Newton
    matrix ``K_e`` of :func:`element_kernels` (one sweep of n_e directions) and the partials of
    :func:`element_partials_kernel` that the direct recursion's right-hand side needs (SX, built once per
    element)."""
    key = ("sens", element, ELEMENT_RESIDUAL)
    if key not in _ELEMENT:
        forces, q, v, acc, props, off, g = _element_symbols(element)
        ne = q.numel()
        cv, cacc, dq = ca.SX.sym("c_v"), ca.SX.sym("c_a"), ca.SX.sym("dq", ne)
        f_dq = _element_residual(element, q + dq, v + cv * dq, acc + cacc * dq, props, off, g)
        K = ca.substitute(ca.jacobian(f_dq, dq), dq, ca.SX.zeros(ne))
        f = _element_residual(element, q, v, acc, props, off, g)
        if element in CSE_ELEMENTS:
            outs = [ca.densify(K)] + _partials(element, f, (v, acc, props))
        else:
            f_q, f_v, f_acc, f_props = _partials(element, f, (q, v, acc, props))
            outs = [f_q + cv * f_v + cacc * f_acc, f_v, f_acc, f_props]
        _ELEMENT[key] = ca.Function(f"{element}_sens", [q, v, acc, props, off, g, cv, cacc], outs,
                                    ["q", "v", "acc", "props", "offsets", "g", "c_v", "c_a"],
                                    ["K", "f_v", "f_acc", "f_props"], _options(element))
    return _ELEMENT[key]


def element_kernels(element: str = "beam2d") -> dict:
    """``<element>_step_r(q, v, acc, props, offsets, g) -> f_e`` and
    ``<element>_step(q, v, acc, props, offsets, g, c_v, c_a) -> (f_e, K_e)`` (SX, built once per process
    and element)."""
    key = ("step", element, ELEMENT_RESIDUAL)
    if key not in _ELEMENT:
        forces, q, v, acc, props, off, g = _element_symbols(element)
        ne = q.numel()
        cv, cacc = ca.SX.sym("c_v"), ca.SX.sym("c_a")
        # K in one sweep of n_e directions (not 3 n_e): the derivative along (dq, c_v dq, c_a dq); f and K
        # from one substitution, so that K's nominal sweep is f's (beam3d: 106 k instructions; f built
        # apart repeats the residual's 5.4 k)
        dq = ca.SX.sym("dq", ne)
        f_dq = _element_residual(element, q + dq, v + cv * dq, acc + cacc * dq, props, off, g)
        f, K = ca.substitute([f_dq, ca.jacobian(f_dq, dq)], [dq], [ca.SX.zeros(ne)])
        f_r = _element_residual(element, q, v, acc, props, off, g)
        names = ["q", "v", "acc", "props", "offsets", "g"]
        # common subexpressions merged: 26 % fewer instructions in beam2d_step
        _ELEMENT[key] = {
            "r": ca.Function(f"{element}_step_r", [q, v, acc, props, off, g], [f_r], names, ["f"], _options(element)),
            "rj": ca.Function(f"{element}_step", [q, v, acc, props, off, g, cv, cacc], [f, ca.densify(K)],
                              names + ["c_v", "c_a"], ["f", "K"], _options(element))}
    return _ELEMENT[key]


def kernel_design_size(system, parametric: bool) -> int:
    """Length of the kernels' design input: ``n_design``, plus the FFR bodies' ``n_kernel_param`` when
    ``parametric`` (the input is then ``(d, kappa)``, kappa their reduced invariants,
    :attr:`casmbs.fem.system.System.kernel_params`); with a design filter outside the kernels, the length of
    its image (:func:`kernel_filter_size`: fewer than ``n_design`` with a design mesh finer than the beams)."""
    return kernel_filter_size(system) + system.n_kernel_param if parametric else system.n_design


def _rest_symbols(system, parametric: bool, filtered: bool = False) -> tuple:
    """``(q1, v1, acc1, mu1, t1, d, r_rest)``: the symbols of :func:`rest_kernel` and
    :func:`rest_tangent_kernel` and everything-but-the-beams' residual in them."""
    n, m = system.n_dof, system.n_con
    nd = kernel_filter_size(system) if filtered and not parametric else kernel_design_size(system, parametric)
    q, v, acc = ca.SX.sym("q1", n), ca.SX.sym("v1", n), ca.SX.sym("acc1", n)
    mu, t, d = ca.SX.sym("mu1", m), ca.SX.sym("t1"), ca.SX.sym("d", nd)
    if parametric and system.n_kernel_param:
        r = system.residual_rest_k(q, v, acc, t, d[:system.n_design], d[system.n_design:])
    else:
        r = system.residual_rest(q, v, acc, t, d if nd == system.n_design else rest_design(system, d))
    return q, v, acc, mu, t, d, r


def rest_kernel(system, parametric: bool = False, filtered: bool = False) -> tuple:
    """Everything but the beams, SX, in ``w = (q1, v1, acc1, t1, d)`` and ``mu1``, two functions:
    ``-> (r_rest, Phi_q^T mu1, Phi)`` and ``-> (dr_rest/dw, d(Phi_q^T mu1)/d(q1, mu1, t1), dPhi/d(q1, t1))``.
    ``parametric``: ``d = (design, kappa)`` with the FFR bodies' invariants ``kappa`` an input (one graph for
    every basis, and the invariants computed once per simulation, not at each evaluation). ``filtered``: ``d``
    is the kernels' design input (:func:`filtered_design`), without FFR invariants."""
    q, v, acc, mu, t, d, r = _rest_symbols(system, parametric, filtered)
    Jq = system.phi_q(q, t)
    c = Jq.T @ mu
    phi = system.phi(q, t)
    args = [q, v, acc, mu, t, d]
    return (ca.Function("ga_step_rest_r", args, [r, c, phi]),
            ca.Function("ga_step_rest", args, [ca.jacobian(r, ca.vertcat(q, v, acc, t, d)),
                                               ca.jacobian(c, ca.vertcat(q, mu, t)), ca.jacobian(phi, ca.vertcat(q, t))]))


def rest_tangent_kernel(system, parametric: bool = False) -> ca.Function:
    """``ga_step_rest_z(q1, v1, acc1, mu1, t1, d) -> (dr_rest/d(q1, v1, acc1), d(Phi_q^T mu1)/d(q1, mu1),
    dPhi/dq1)``: the partials of :func:`rest_kernel` that the Newton matrix ``R_z`` needs, without the
    columns in ``(t1, d)`` (with FFR bodies ``d`` holds their invariants: a third of the full Jacobian's
    instructions on the robot, and ``R_z`` is evaluated at every step of the adjoint sweep)."""
    q, v, acc, mu, t, d, r = _rest_symbols(system, parametric)
    Jq = system.phi_q(q, t)
    return ca.Function("ga_step_rest_z", [q, v, acc, mu, t, d],
                       [ca.jacobian(r, ca.vertcat(q, v, acc)), ca.jacobian(Jq.T @ mu, ca.vertcat(q, mu)),
                        ca.jacobian(system.phi(q, t), q)])


def _element_scatter(table: np.ndarray, n: int):
    """(sparsity of sum_e S_e K_e S_e^T, 0/1 matrix vec(K) -> its nonzeros) of the dof table (n_el, n_e)."""
    n_b, ne = table.shape
    # entry (i, j) of block e sits at index ne^2 e + ne j + i of vec(K), K = [K_1, ..., K_nb] (ne, ne n_b)
    rows, cols = np.tile(table, (1, ne)).ravel(), np.repeat(table, ne, axis=1).ravel()
    sp = ca.Sparsity.triplet(n, n, rows.tolist(), cols.tolist())
    nz = [sp.get_nz(int(r), int(c)) for r, c in zip(rows, cols)]
    P = ca.DM(ca.Sparsity.triplet(sp.nnz(), ne * ne * n_b, nz, list(range(ne * ne * n_b))), 1.0)
    return sp, P


#: ``props_partial`` per element group's ``props`` function (id -> (function, its props_d function))
_PROPS_PARTIAL: dict = {}


def props_partial(group) -> ca.Function:
    r"""``element_props_d(d) -> d vec(props)/dd`` (n_props n_el, n_design), sparse, SX, of an element group
    (cached per ``group.props``).

    ``props`` is ``group.props(d)`` (n_props, n_el), so row ``n_props e + i`` holds property ``i`` of
    element ``e``; an element's properties depend on the few design variables of its section (through the
    design filter ``W`` of :mod:`casmbs.design.filters` where one is set), so its nonzeros grow with the mesh
    and not with ``n_el n_design``. The residual's design partial is then, by the chain rule::

        dr/dd = sum_e S_e (df_e/dprops_e) (dprops_e/dd)
    """
    key = id(group.props)
    if key not in _PROPS_PARTIAL or _PROPS_PARTIAL[key][0] is not group.props:
        d = ca.SX.sym("d", group.props.size1_in(0))
        _PROPS_PARTIAL[key] = (group.props, ca.Function("element_props_d", [d],
                                                        [ca.jacobian(ca.vec(group.props(d)), d)], ["d"], ["props_d"]))
    return _PROPS_PARTIAL[key][1]


def kernel_groups(system) -> tuple:
    """The element groups whose design input is the kernels' (:func:`filtered_design`): the system's, with
    the beams' properties of ``p = W d`` (:func:`casmbs.fem.assembly.mapped_element_props`) where the
    filter goes outside (cached on the system)."""
    if outside_filter(system) is None:
        return system.element_groups()
    cached = getattr(system, "_kernel_groups", None)
    if cached is None:
        from ..fem.assembly import mapped_element_props
        (beams,) = system.element_groups()
        slots = kernel_slots(system)
        names = None if slots is None else [system.model.design_names[i] for i in slots]
        cached = (dataclasses.replace(beams, props=mapped_element_props(system.model, names)),)
        system._kernel_groups = cached
    return cached


class GroupAssembly:
    """One element group's inputs gathered from global ``(q, v, acc, d)`` (:class:`casmbs.fem.system.ElementGroup`),
    its mapped kernels, and the scatters back (vectors, matrices, design derivatives)."""

    def __init__(self, group, n: int, nd: int, q, v, acc, d):
        self.group, self.n, self.nd = group, n, nd
        self.n_b, self.ne = group.dofs.shape
        self.idx = group.dofs.ravel().tolist()
        self.sp, self.P = _element_scatter(group.dofs, n)
        gather = lambda x: ca.reshape(x[self.idx], self.ne, self.n_b)  # noqa: E731
        self.d = d
        self.inputs = [gather(q), gather(v), gather(acc), group.props(d), ca.DM(group.geometry),
                       ca.DM(list(group.gravity))]
        self.S = ca.DM(ca.Sparsity.triplet(n, self.ne * self.n_b, self.idx, list(range(self.ne * self.n_b))), 1.0)

    def scatter(self, F):
        """Global vector (n,) from element vectors F (n_e, n_b)."""
        return self.S @ ca.vec(F)

    def cast(self, K):
        """Global sparse matrix sum_e S_e K_e S_e^T from element matrices K (n_e, n_e n_b)."""
        return ca.sparsity_cast(self.P @ ca.vec(K), self.sp)

    def design_partial(self, F_props):
        """``dr/dd`` (n, nd) from the element blocks ``df_e/dprops_e`` (n_e, n_props n_el): the blocks
        scattered into the sparse (n, n_props n_el) matrix, times the sparse ``dprops/dd``
        (:func:`props_partial`)."""
        sp, P = block_scatter(self.group.dofs, self.n, F_props.size2() // self.n_b)
        return ca.mtimes(ca.sparsity_cast(P @ ca.vec(F_props), sp), props_partial(self.group)(self.d))

    def residual(self):
        """sum_e S_e f_e (n,)."""
        return self.scatter(element_kernels(self.group.element)["r"].map(self.n_b)(*self.inputs))

    def residual_tangent(self, cv, cacc):
        """(sum_e S_e f_e (n,), sum_e S_e K_e S_e^T (n, n) sparse), ``K_e = f_q + c_v f_v + c_a f_acc``."""
        F, K = element_kernels(self.group.element)["rj"].map(self.n_b)(*self.inputs, cv, cacc)
        return self.scatter(F), self.cast(K)


def assemblies(system, q, v, acc, d, filtered: bool = False) -> list:
    """A :class:`GroupAssembly` per element group of ``system`` at ``(q, v, acc, d)``; ``filtered``: ``d`` is
    the kernels' design input ``p = W d`` (:func:`kernel_groups`), else the design."""
    groups = kernel_groups(system) if filtered else system.element_groups()
    return [GroupAssembly(g, system.n_dof, system.n_design, q, v, acc, d) for g in groups]


def elements_residual(system, q, v, acc, d, filtered: bool = False):
    """sum over the element groups of sum_e S_e f_e (n,), 0 without groups (``filtered`` as in :func:`assemblies`)."""
    return sum((a.residual() for a in assemblies(system, q, v, acc, d, filtered)), ca.MX(system.n_dof, 1))


def elements_residual_tangent(system, q, v, acc, d, cv, cacc, filtered: bool = False) -> tuple:
    """(sum_e S_e f_e (n,), sum_e S_e K_e S_e^T (n, n)) over the element groups (zeros without groups;
    ``filtered`` as in :func:`assemblies`)."""
    n = system.n_dof
    r, A = ca.MX(n, 1), ca.MX(n, n)
    for a in assemblies(system, q, v, acc, d, filtered):
        f, K = a.residual_tangent(cv, cacc)
        r, A = r + f, A + K
    return r, A


def residual_partials(system, parametric: bool = False) -> ca.Function:
    """``ga_residual_w(q, v, acc, t, d) -> (r, dr/dw)``, ``w = (q, v, acc, t, d)``: the dynamic residual
    (``System.residual``) and its partial derivatives (n, 3 n + 1 + n_design), sparse, from the element
    kernels (MX). ``parametric``: ``d`` is the kernels' design input, ``(design, kappa)`` as in
    :func:`rest_kernel`, or the filtered design ``p = W d`` (:func:`filtered_design`; ``r_d`` is then ``dr/dp``).
    Cached on the system."""
    attr = "_residual_partials_p" if parametric else "_residual_partials"
    cached = getattr(system, attr, None)
    if cached is not None:
        return cached
    s = system
    n, m, nd = s.n_dof, s.n_con, kernel_design_size(s, parametric)
    nd0 = nd - (s.n_kernel_param if parametric else 0)      # the design's (or its filtered image's) part
    q, v, acc, t, d = ca.MX.sym("q", n), ca.MX.sym("v", n), ca.MX.sym("acc", n), ca.MX.sym("t"), ca.MX.sym("d", nd)
    rest_r, rest_jac = rest_kernel(s, parametric)
    mu = ca.MX.zeros(m)
    r, r_w = rest_r(q, v, acc, mu, t, d)[0], rest_jac(q, v, acc, mu, t, d)[0]
    for a in assemblies(s, q, v, acc, d[:nd0], filtered=parametric):
        r = a.residual() + r
        Kq, C, M, Fp = element_partials_kernel(a.group.element).map(a.n_b)(*a.inputs)
        r_d = ca.horzcat(a.design_partial(Fp), ca.MX(n, nd - nd0))
        r_w = ca.horzcat(a.cast(Kq), a.cast(C), a.cast(M), ca.MX(n, 1), r_d) + r_w
    if assembled_continua(s):
        cont, ck = ContinuumAssembly(s, q, v, acc, d[:nd0]), continuum_kernels()
        r = cont.scatter(ck["ps_r"].map(cont.n_e)(*cont.inputs)) + r
        Kq, C, M, Fp = ck["ps_jac"].map(cont.n_e)(*cont.inputs)
        r_w = ca.horzcat(cont.cast(Kq), cont.cast(C), cont.cast(M), ca.MX(n, 1), cont.design_partial(Fp),
                         ca.MX(n, nd - nd0)) + r_w
    f = ca.Function("ga_residual_w", [q, v, acc, t, d], [r, r_w], ["q", "v", "acc", "t", "d"], ["r", "r_w"])
    setattr(system, attr, f)
    return f


def sensitivity_partials(system) -> ca.Function:
    """``ga_sens_partials(q, v, acc, t, d, c_v, c_a, dV, dA) -> (A, b)``, MX from the element kernels:
    ``A = r_q + c_v r_v + c_a r_acc`` (n, n, sparse) and ``b = r_v dV + r_acc dA + r_d`` (n, nd), the
    partials of the dynamic residual ``r(q, v, acc, t, d)`` that the direct sensitivity recursion needs."""
    s = system
    n, m, nd = s.n_dof, s.n_con, s.n_design
    q, v, acc, t, d = ca.MX.sym("q", n), ca.MX.sym("v", n), ca.MX.sym("acc", n), ca.MX.sym("t"), ca.MX.sym("d", nd)
    cv, cacc, dV, dA = ca.MX.sym("c_v"), ca.MX.sym("c_a"), ca.MX.sym("dV", n, nd), ca.MX.sym("dA", n, nd)
    rw = rest_kernel(s)[1](q, v, acc, ca.MX.zeros(m), t, d)[0]
    A = rw[:, :n] + cv * rw[:, n:2 * n] + cacc * rw[:, 2 * n:3 * n]
    b = rw[:, n:2 * n] @ dV + rw[:, 2 * n:3 * n] @ dA + rw[:, 3 * n + 1:]
    for a in assemblies(s, q, v, acc, d):
        K, C, M, Fp = element_sensitivity_kernel(a.group.element).map(a.n_b)(*a.inputs, cv, cacc)
        A = a.cast(K) + A
        b = ca.mtimes(a.cast(C), dV) + ca.mtimes(a.cast(M), dA) + a.design_partial(Fp) + b
    if assembled_continua(s):
        cont = ContinuumAssembly(s, q, v, acc, d)
        Kq, C, M, Fp = continuum_kernels()["ps_jac"].map(cont.n_e)(*cont.inputs)
        C, M = cont.cast(C), cont.cast(M)
        A = cont.cast(Kq) + cv * C + cacc * M + A
        b = ca.mtimes(C, dV) + ca.mtimes(M, dA) + cont.design_partial(Fp) + b
    return ca.Function("ga_sens_partials", [q, v, acc, t, d, cv, cacc, dV, dA], [A, b],
                       ["q", "v", "acc", "t", "d", "c_v", "c_a", "dV", "dA"], ["A", "b"])


def step_kernels(system, p) -> list:
    """``[ga_step_G(z, par) -> R, ga_step_G_jac_z(z, par) -> (R_z, R), jac_ga_step_G(z, par, out_R) -> (R_z, R_par)]``

    (MX, the element kernel mapped over the beams). The third is the Jacobian of
    the first in both inputs, assembled like ``R_z`` (``R_par`` through
    ``w = (q1, v1, acc1, t1, d)`` of ``(z, par)``), for the rootfinder's AD.
    With FFR bodies ``d`` is ``(design, kappa)`` (:func:`kernel_design_size`): the bodies' reduced invariants
    are inputs, so one compiled library serves every basis and no residual recomputes them. With a design
    filter applied outside (:func:`outside_filter`) ``d`` is the filtered design ``p = W d``.
    """
    s = system
    n, m, nd = s.n_dof, s.n_con, kernel_design_size(s, True)
    nd0 = nd - s.n_kernel_param
    z, par = ca.MX.sym("z", n + m), ca.MX.sym("par", 4 * n + 2 + nd)
    q0, v0, acc0, a0, t1, h, d = ca.vertsplit(par, [0, n, 2 * n, 3 * n, 4 * n, 4 * n + 1, 4 * n + 2, 4 * n + 2 + nd])
    q1, mu1 = z[:n], z[n:]
    v1, acc1, _ = genalpha.newmark_update(p, q1, q0, v0, acc0, a0, h)
    bh2 = p.beta * h**2
    cv = p.gamma / (p.beta * h)                                  # dv1/dq1
    cacc = (1 - p.alpha_m) / ((1 - p.alpha_f) * p.beta * h**2)   # dacc1/dq1
    rest_r, rest_jac = rest_kernel(s, True)
    r_rest, c, phi = rest_r(q1, v1, acc1, mu1, t1, d)
    rw_rest, c_qm, phi_q = rest_tangent_kernel(s, True)(q1, v1, acc1, mu1, t1, d)
    c_qmt, phi_qt = rest_jac(q1, v1, acc1, mu1, t1, d)[1:]
    w = ca.vertcat(q1, v1, acc1, t1, d)
    r_only = elements_residual(s, q1, v1, acc1, d[:nd0], filtered=True) + r_rest
    r_el, A = elements_residual_tangent(s, q1, v1, acc1, d[:nd0], cv, cacc, filtered=True)
    r = r_el + r_rest
    A = bh2 * A
    if assembled_continua(s):
        cont, ck = ContinuumAssembly(s, q1, v1, acc1, d[:nd0]), continuum_kernels()
        r_only = cont.scatter(ck["ps_r"].map(cont.n_e)(*cont.inputs)) + r_only
        F, K = ck["ps_rj"].map(cont.n_e)(*cont.inputs, cv, cacc)
        r = cont.scatter(F) + r
        A = bh2 * cont.cast(K) + A
    r_w = residual_partials(s, True)(q1, v1, acc1, t1, d)[1]
    # Newton kernels: residual, and its Jacobian in z with the element matrices combined
    A = A + bh2 * (rw_rest[:, :n] + cv * rw_rest[:, n:2 * n] + cacc * rw_rest[:, 2 * n:3 * n]) + c_qm[:, :n]
    R_only = ca.vertcat(bh2 * r_only + c, phi)
    R = ca.vertcat(bh2 * r + c, phi)
    Jz = ca.blockcat([[A, c_qm[:, n:n + m]], [phi_q, ca.MX(m, m)]])
    # full Jacobian for the rootfinder's derivatives, chain rule through w(z, par) and bh2(h); its h column
    # takes the residual from the residual kernel (r_only), not from the step kernel's (f_e, K_e): the same
    # values, and the derivative library then holds no step kernel (the spatial robot: 6.9 -> 4.2 MB of C)
    qmt = ca.vertcat(q1, mu1, t1)
    qt = ca.vertcat(q1, t1)
    jac = {}
    for name, x in (("z", z), ("par", par)):
        top = bh2 * ca.mtimes(r_w, ca.jacobian(w, x)) + c_qmt @ ca.jacobian(qmt, x)
        if name == "par":
            top = top + ca.mtimes(r_only, ca.jacobian(bh2, x))
        jac[name] = ca.vertcat(top, phi_qt @ ca.jacobian(qt, x))
    out_R = ca.MX.sym("out_R", ca.Sparsity(n + m, 1))
    return [ca.Function("ga_step_G", [z, par], [R_only], ["z", "par"], ["R"]),
            ca.Function("ga_step_G_jac_z", [z, par], [Jz, R], ["z", "par"], ["jac_R_z", "R"]),
            ca.Function("jac_ga_step_G", [z, par, out_R], [jac["z"], jac["par"]], ["z", "par", "out_R"],
                        ["jac_R_z", "jac_R_par"])]
