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

The design enters the element kernels only through the element's own section properties
``props_e`` (EA, EI, c_shear, rhoA, rhoI, L0 for beam2d): the kernels return ``df_e/dprops_e``
(n_e, n_props) and the residual's design partial is assembled outside them by the chain rule::

    dr/dd = sum_e S_e (df_e/dprops_e) (dprops_e/dd)

with ``dprops/dd`` the sparse Jacobian of ``System.element_props`` (:func:`props_partial`: the design
filter ``W`` and ``wall_design`` in it). So the kernels' code does not grow with ``n_design`` (before, a
dense (6, n_design) block per beam: 10.7 MB of C at 200 variables; tests/test_kernel_design.py).

The element is ``System.element`` (:data:`ELEMENTS`): ``beam2d`` (6 coordinates per beam) or, for a
spatial system (:mod:`casmbs.fem.assembly3d`), ``beam3d`` (14); every kernel and scatter is sized from
the element's ``forces`` function, so the planar and spatial systems share this code.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from . import genalpha
from ..fem import beam2d, beam3d, plane_stress
from ..fem.assembly import continuum_dof_table

#: the beam elements by ``System.element``: each module's ``functions()["forces"]`` is the element kernel
ELEMENTS = {"beam2d": beam2d, "beam3d": beam3d}

_ELEMENT: dict = {}
_CSE = {"cse": True}
#: the elements whose kernels are built with common subexpressions merged (beam2d: 26 % fewer
#: instructions); beam3d's kernels (36 k instructions for its forces, 0.8 M for f and K) take minutes
#: to merge, so they are built without
CSE_ELEMENTS = frozenset({"beam2d"})


def _options(element: str) -> dict:
    return _CSE if element in CSE_ELEMENTS else {}


def _element_symbols(element: str) -> tuple:
    """(forces function, symbols q, v, acc, props, offsets, g) of the element ``element`` (a module of
    ``casmbs.fem``: ``beam2d``, 6 coordinates; ``beam3d``, 14), sized from its ``forces`` function."""
    forces = ELEMENTS[element].functions()["forces"]
    ne, npr, no, ng = (forces.size1_in(i) for i in (0, 3, 4, 5))
    return (forces, ca.SX.sym("q", ne), ca.SX.sym("v", ne), ca.SX.sym("acc", ne), ca.SX.sym("props", npr),
            ca.SX.sym("offsets", no), ca.SX.sym("g", ng))


def element_partials_kernel(element: str = "beam2d") -> ca.Function:
    """``<element>_step_jac(q, v, acc, props, offsets, g) -> (f_q, f_v, f_acc, f_props)``: the element
    residual's partial derivatives in its coordinates and in its own section properties (n_e, n_props),
    independent of the design vector (SX, built once per element). The design enters outside, through the
    sparse ``dprops/dd`` (:func:`props_partial`)."""
    key = ("jac", element)
    if key not in _ELEMENT:
        forces, q, v, acc, props, off, g = _element_symbols(element)
        f_int, f_ine, f_ext = forces(q, v, acc, props, off, g)
        f = f_ine + f_int - f_ext
        outs = [ca.densify(ca.jacobian(f, x)) for x in (q, v, acc, props)]
        _ELEMENT[key] = ca.Function(f"{element}_step_jac", [q, v, acc, props, off, g], outs,
                                    ["q", "v", "acc", "props", "offsets", "g"], ["f_q", "f_v", "f_acc", "f_props"],
                                    _options(element))
    return _ELEMENT[key]


def element_sensitivity_kernel(element: str = "beam2d") -> ca.Function:
    """``<element>_sens(q, v, acc, props, offsets, g, c_v, c_a) -> (K_e, f_v, f_acc, f_props)``: the Newton
    matrix ``K_e`` of :func:`element_kernels` (one sweep of n_e directions) and the partials of
    :func:`element_partials_kernel` that the direct recursion's right-hand side needs (SX, built once per
    element)."""
    key = ("sens", element)
    if key not in _ELEMENT:
        forces, q, v, acc, props, off, g = _element_symbols(element)
        ne = q.numel()
        cv, cacc, dq = ca.SX.sym("c_v"), ca.SX.sym("c_a"), ca.SX.sym("dq", ne)
        fi, fa, fe = forces(q + dq, v + cv * dq, acc + cacc * dq, props, off, g)
        K = ca.substitute(ca.jacobian(fa + fi - fe, dq), dq, ca.SX.zeros(ne))
        fi, fa, fe = forces(q, v, acc, props, off, g)
        f = fa + fi - fe
        outs = [ca.densify(K)] + [ca.densify(ca.jacobian(f, x)) for x in (v, acc, props)]
        _ELEMENT[key] = ca.Function(f"{element}_sens", [q, v, acc, props, off, g, cv, cacc], outs,
                                    ["q", "v", "acc", "props", "offsets", "g", "c_v", "c_a"],
                                    ["K", "f_v", "f_acc", "f_props"], _options(element))
    return _ELEMENT[key]


def element_kernels(element: str = "beam2d") -> dict:
    """``<element>_step_r(q, v, acc, props, offsets, g) -> f_e`` and
    ``<element>_step(q, v, acc, props, offsets, g, c_v, c_a) -> (f_e, K_e)`` (SX, built once per process
    and element)."""
    key = ("step", element)
    if key not in _ELEMENT:
        forces, q, v, acc, props, off, g = _element_symbols(element)
        ne = q.numel()
        cv, cacc = ca.SX.sym("c_v"), ca.SX.sym("c_a")
        f_int, f_ine, f_ext = forces(q, v, acc, props, off, g)
        f = f_ine + f_int - f_ext
        # K in one sweep of n_e directions (not 3 n_e): the derivative along (dq, c_v dq, c_a dq)
        dq = ca.SX.sym("dq", ne)
        fi, fa, fe = forces(q + dq, v + cv * dq, acc + cacc * dq, props, off, g)
        K = ca.substitute(ca.jacobian(fa + fi - fe, dq), dq, ca.SX.zeros(ne))
        names = ["q", "v", "acc", "props", "offsets", "g"]
        # common subexpressions merged: 26 % fewer instructions in beam2d_step
        _ELEMENT[key] = {
            "r": ca.Function(f"{element}_step_r", [q, v, acc, props, off, g], [f], names, ["f"], _options(element)),
            "rj": ca.Function(f"{element}_step", [q, v, acc, props, off, g, cv, cacc], [f, ca.densify(K)],
                              names + ["c_v", "c_a"], ["f", "K"], _options(element))}
    return _ELEMENT[key]


def kernel_design_size(system, parametric: bool) -> int:
    """Length of the kernels' design input: ``n_design``, plus the FFR bases' ``n_param`` when ``parametric``
    (the input is then ``(d, beta)``, :attr:`casmbs.fem.assembly.System.basis_params`)."""
    return system.n_design + (system.n_param if parametric else 0)


def rest_kernel(system, parametric: bool = False) -> tuple:
    """Everything but the beams, SX, in ``w = (q1, v1, acc1, t1, d)`` and ``mu1``, two functions:
    ``-> (r_rest, Phi_q^T mu1, Phi)`` and ``-> (dr_rest/dw, d(Phi_q^T mu1)/d(q1, mu1, t1), dPhi/d(q1, t1))``.
    ``parametric``: ``d = (design, beta)`` with the FFR bases' numbers ``beta`` an input (one graph for
    every basis)."""
    n, m, nd = system.n_dof, system.n_con, kernel_design_size(system, parametric)
    q, v, acc = ca.SX.sym("q1", n), ca.SX.sym("v1", n), ca.SX.sym("acc1", n)
    mu, t, d = ca.SX.sym("mu1", m), ca.SX.sym("t1"), ca.SX.sym("d", nd)
    if parametric and system.n_param:
        r = system.residual_rest_p(q, v, acc, t, d[:system.n_design], d[system.n_design:])
    else:
        r = system.residual_rest(q, v, acc, t, d)
    Jq = system.phi_q(q, t)
    c = Jq.T @ mu
    phi = system.phi(q, t)
    args = [q, v, acc, mu, t, d]
    return (ca.Function("ga_step_rest_r", args, [r, c, phi]),
            ca.Function("ga_step_rest", args, [ca.jacobian(r, ca.vertcat(q, v, acc, t, d)),
                                               ca.jacobian(c, ca.vertcat(q, mu, t)), ca.jacobian(phi, ca.vertcat(q, t))]))


def _element_scatter(system):
    """(global dof indices, flat (n_e n_b), sparsity of sum_e S_e K_e S_e^T, 0/1 matrix vec(K) -> its nonzeros)."""
    n = system.n_dof
    table = system.beam_dofs()
    n_b, ne = table.shape
    # entry (i, j) of block e sits at index ne^2 e + ne j + i of vec(K), K = [K_1, ..., K_nb] (ne, ne n_b)
    rows, cols = np.tile(table, (1, ne)).ravel(), np.repeat(table, ne, axis=1).ravel()
    sp = ca.Sparsity.triplet(n, n, rows.tolist(), cols.tolist())
    nz = [sp.get_nz(int(r), int(c)) for r, c in zip(rows, cols)]
    P = ca.DM(ca.Sparsity.triplet(sp.nnz(), ne * ne * n_b, nz, list(range(ne * ne * n_b))), 1.0)
    return table.ravel(), sp, P


def props_partial(system) -> ca.Function:
    r"""``element_props_d(d) -> d vec(props)/dd`` (n_props n_b, n_design), sparse, SX (cached on the system).

    ``props`` is ``System.element_props(d)`` (n_props, n_b), so row ``n_props e + i`` holds property ``i`` of
    beam ``e``; a beam's properties depend on the few design variables of its section (through the design
    filter ``W`` of :mod:`casmbs.design.filters` where one is set), so its nonzeros grow with the mesh and not
    with ``n_b n_design``. The residual's design partial is then, by the chain rule::

        dr/dd = sum_e S_e (df_e/dprops_e) (dprops_e/dd)
    """
    cached = getattr(system, "_props_partial", None)
    if cached is None:
        d = ca.SX.sym("d", system.n_design)
        cached = ca.Function("element_props_d", [d], [ca.jacobian(ca.vec(system.element_props(d)), d)], ["d"],
                             ["props_d"])
        setattr(system, "_props_partial", cached)
    return cached


class BeamAssembly:
    """The beams' element inputs gathered from global ``(q, v, acc, d)``, and the scatters back."""

    def __init__(self, s, q, v, acc, d):
        n, self.n_b = s.n_dof, len(s.model.beams)
        idx, self.sp, self.P = _element_scatter(s)
        self.ne = ne = idx.size // max(self.n_b, 1)
        gather = lambda x: ca.reshape(x[idx.tolist()], ne, self.n_b)  # noqa: E731
        self.inputs = [gather(q), gather(v), gather(acc), s.element_props(d), ca.DM(s.beam_offsets()),
                       ca.DM(list(s.model.gravity))]
        self.S = ca.DM(ca.Sparsity.triplet(n, ne * self.n_b, idx.tolist(), list(range(ne * self.n_b))), 1.0)
        self._system, self._d, self._props_scatter = s, d, None

    def design_partial(self, F_props):
        """``dr/dd`` (n, n_design) from the element blocks ``df_e/dprops_e`` (n_e, n_props n_b): the blocks
        scattered into the sparse (n, n_props n_b) matrix, times the sparse ``dprops/dd``
        (:func:`props_partial`)."""
        s = self._system
        if self._props_scatter is None:      # built on first use: the residual-only graphs do not need it
            self._props_scatter = _block_scatter(s.beam_dofs(), s.n_dof, F_props.size2() // self.n_b)
        sp, P = self._props_scatter
        return ca.mtimes(ca.sparsity_cast(P @ ca.vec(F_props), sp), props_partial(s)(self._d))

    def scatter(self, F):
        """Global vector (n,) from element vectors F (n_e, n_b)."""
        return self.S @ ca.vec(F)

    def cast(self, K):
        """Global sparse matrix sum_e S_e K_e S_e^T from element matrices K (n_e, n_e n_b)."""
        return ca.sparsity_cast(self.P @ ca.vec(K), self.sp)


def continuum_kernels() -> dict:
    """The plane-stress Q4's step kernels (SX, built once per process), as the beams' in
    :func:`element_kernels`: ``plane_stress_step_r(q, v, acc, X, props, g) -> f_e``,
    ``plane_stress_step(q, v, acc, X, props, g, c_v, c_a) -> (f_e, K_e)`` and
    ``plane_stress_step_jac(q, v, acc, X, props, g) -> (f_q, f_v, f_acc, f_props)`` (8 dofs, 4 props)."""
    if "ps_r" not in _ELEMENT:
        q, v, acc, X = ca.SX.sym("q", 8), ca.SX.sym("v", 8), ca.SX.sym("acc", 8), ca.SX.sym("X", 8)
        props, g = ca.SX.sym("props", 4), ca.SX.sym("g", 2)
        cv, cacc = ca.SX.sym("c_v"), ca.SX.sym("c_a")
        forces = plane_stress.functions()["forces"]
        fi, fa, fe = forces(q, v, acc, X, props, g)
        f = fa + fi - fe
        dq = ca.SX.sym("dq", 8)
        fi2, fa2, fe2 = forces(q + dq, v + cv * dq, acc + cacc * dq, X, props, g)
        K = ca.substitute(ca.jacobian(fa2 + fi2 - fe2, dq), dq, ca.SX.zeros(8))
        names = ["q", "v", "acc", "X", "props", "g"]
        _ELEMENT["ps_r"] = ca.Function("plane_stress_step_r", [q, v, acc, X, props, g], [f], names, ["f"], _CSE)
        _ELEMENT["ps_rj"] = ca.Function("plane_stress_step", [q, v, acc, X, props, g, cv, cacc], [f, ca.densify(K)],
                                        names + ["c_v", "c_a"], ["f", "K"], _CSE)
        _ELEMENT["ps_jac"] = ca.Function("plane_stress_step_jac", [q, v, acc, X, props, g],
                                         [ca.densify(ca.jacobian(f, x)) for x in (q, v, acc, props)], names,
                                         ["f_q", "f_v", "f_acc", "f_props"], _CSE)
    return _ELEMENT


def _continuum_props(system) -> ca.Function:
    """``continuum_props(d) -> (props (4, n_e), d vec(props) / dd (4 n_e, nd))`` of all continuum elements, SX."""
    model = system.model
    d = ca.SX.sym("d", system.n_design)
    index = {name: i for i, name in enumerate(model.design_names)}
    props = ca.horzcat(*[body.properties(lambda name: d[index[name]]) for body in model.continua])
    return ca.Function("continuum_props", [d], [props, ca.jacobian(ca.vec(props), d)])


def _block_scatter(table: np.ndarray, n: int, width: int, square: bool = False):
    """(sparsity, 0/1 matrix from vec([B_1, ..., B_ne]) to its nonzeros) of the global matrix assembled from
    element blocks ``B_e`` (k, width), k = dofs per element, rows ``table[e]``; ``square`` (width == k): the
    ``sum_e S_e B_e S_e^T`` (n, n), columns ``table[e]`` too, else side by side (n, width n_e)."""
    n_e, k = table.shape
    e_, i_, j_ = np.meshgrid(np.arange(n_e), np.arange(k), np.arange(width), indexing="ij")
    rows = table[e_, i_].ravel()
    cols = (table[e_, j_] if square else width * e_ + j_).ravel()
    src = (k * width * e_ + k * j_ + i_).ravel()        # entry (i, j) of block e in the column-major vec
    sp = ca.Sparsity.triplet(n, n if square else width * n_e, rows.tolist(), cols.tolist())
    nz = [sp.get_nz(int(r), int(c)) for r, c in zip(rows, cols)]
    return sp, ca.DM(ca.Sparsity.triplet(sp.nnz(), k * width * n_e, nz, src.tolist()), 1.0)


class ContinuumAssembly:
    """The continuum elements' inputs (all bodies, 8 dofs each) gathered from global ``(q, v, acc, d)``,
    and the scatters back (:class:`BeamAssembly`'s, for the Q4 group)."""

    def __init__(self, s, q, v, acc, d):
        model, n = s.model, s.n_dof
        table = np.vstack([continuum_dof_table(model, body) for body in model.continua])
        self.n_e = table.shape[0]
        idx = table.ravel().tolist()
        gather = lambda x: ca.reshape(x[idx], 8, self.n_e)  # noqa: E731
        X = np.hstack([body.reference_coordinates(model.nodes).T for body in model.continua])
        self.props, self.props_d = _continuum_props(s)(d)
        self.inputs = [gather(q), gather(v), gather(acc), ca.DM(X), self.props,
                       ca.repmat(ca.DM(list(model.gravity)), 1, self.n_e)]
        self.S = ca.DM(ca.Sparsity.triplet(n, 8 * self.n_e, idx, list(range(8 * self.n_e))), 1.0)
        self.sp, self.P = _block_scatter(table, n, 8, square=True)
        self.sp_p, self.P_p = _block_scatter(table, n, 4)

    def scatter(self, F):
        """Global vector (n,) from element vectors F (8, n_e)."""
        return self.S @ ca.vec(F)

    def cast(self, K):
        """Global sparse matrix sum_e S_e K_e S_e^T from element matrices K (8, 8 n_e)."""
        return ca.sparsity_cast(self.P @ ca.vec(K), self.sp)

    def design_partial(self, F_props):
        """``dr/dd`` (n, nd) from the element blocks ``df_e/dprops_e`` (8, 4 n_e): chain rule through the props."""
        return ca.mtimes(ca.sparsity_cast(self.P_p @ ca.vec(F_props), self.sp_p), self.props_d)


def residual_partials(system, parametric: bool = False) -> ca.Function:
    """``ga_residual_w(q, v, acc, t, d) -> (r, dr/dw)``, ``w = (q, v, acc, t, d)``: the dynamic residual
    (``System.residual``) and its partial derivatives (n, 3 n + 1 + n_design), sparse, from the element
    kernels (MX). ``parametric``: ``d = (design, beta)`` as in :func:`rest_kernel`. Cached on the system."""
    attr = "_residual_partials_p" if parametric else "_residual_partials"
    cached = getattr(system, attr, None)
    if cached is not None:
        return cached
    s = system
    n, m, nd, nd0 = s.n_dof, s.n_con, kernel_design_size(s, parametric), s.n_design
    q, v, acc, t, d = ca.MX.sym("q", n), ca.MX.sym("v", n), ca.MX.sym("acc", n), ca.MX.sym("t"), ca.MX.sym("d", nd)
    rest_r, rest_jac = rest_kernel(s, parametric)
    mu = ca.MX.zeros(m)
    r, r_w = rest_r(q, v, acc, mu, t, d)[0], rest_jac(q, v, acc, mu, t, d)[0]
    if s.model.beams:
        beams = BeamAssembly(s, q, v, acc, d[:nd0])
        r = beams.scatter(element_kernels(s.element)["r"].map(beams.n_b)(*beams.inputs)) + r
        Kq, C, M, Fp = element_partials_kernel(s.element).map(beams.n_b)(*beams.inputs)
        r_d = ca.horzcat(beams.design_partial(Fp), ca.MX(n, nd - nd0))
        r_w = ca.horzcat(beams.cast(Kq), beams.cast(C), beams.cast(M), ca.MX(n, 1), r_d) + r_w
    if getattr(s.model, "continua", None):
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
    if s.model.beams:
        beams = BeamAssembly(s, q, v, acc, d)
        K, C, M, Fp = element_sensitivity_kernel(s.element).map(beams.n_b)(*beams.inputs, cv, cacc)
        A = beams.cast(K) + A
        b = ca.mtimes(beams.cast(C), dV) + ca.mtimes(beams.cast(M), dA) + beams.design_partial(Fp) + b
    if getattr(s.model, "continua", None):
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
    With FFR bodies ``d`` is ``(design, beta)`` (:func:`kernel_design_size`): the bases' numbers are
    inputs, so one compiled library serves every basis.
    """
    s = system
    n, m, nd, nd0 = s.n_dof, s.n_con, kernel_design_size(s, True), s.n_design
    z, par = ca.MX.sym("z", n + m), ca.MX.sym("par", 4 * n + 2 + nd)
    q0, v0, acc0, a0, t1, h, d = ca.vertsplit(par, [0, n, 2 * n, 3 * n, 4 * n, 4 * n + 1, 4 * n + 2, 4 * n + 2 + nd])
    q1, mu1 = z[:n], z[n:]
    v1, acc1, _ = genalpha.newmark_update(p, q1, q0, v0, acc0, a0, h)
    bh2 = p.beta * h**2
    cv = p.gamma / (p.beta * h)                                  # dv1/dq1
    cacc = (1 - p.alpha_m) / ((1 - p.alpha_f) * p.beta * h**2)   # dacc1/dq1
    rest_r, rest_jac = rest_kernel(s, True)
    r_rest, c, phi = rest_r(q1, v1, acc1, mu1, t1, d)
    rw_rest, c_qmt, phi_qt = rest_jac(q1, v1, acc1, mu1, t1, d)
    n_b = len(s.model.beams)
    w = ca.vertcat(q1, v1, acc1, t1, d)
    r_only = r = r_rest
    A = 0
    if n_b:
        ek = element_kernels(s.element)
        beams = BeamAssembly(s, q1, v1, acc1, d[:nd0])
        r_only = beams.scatter(ek["r"].map(n_b)(*beams.inputs)) + r_only
        F, K = ek["rj"].map(n_b)(*beams.inputs, cv, cacc)
        r = beams.scatter(F) + r
        A = bh2 * beams.cast(K)
    if getattr(s.model, "continua", None):
        cont, ck = ContinuumAssembly(s, q1, v1, acc1, d[:nd0]), continuum_kernels()
        r_only = cont.scatter(ck["ps_r"].map(cont.n_e)(*cont.inputs)) + r_only
        F, K = ck["ps_rj"].map(cont.n_e)(*cont.inputs, cv, cacc)
        r = cont.scatter(F) + r
        A = bh2 * cont.cast(K) + A
    r_w = residual_partials(s, True)(q1, v1, acc1, t1, d)[1]
    # Newton kernels: residual, and its Jacobian in z with the element matrices combined
    A = A + bh2 * (rw_rest[:, :n] + cv * rw_rest[:, n:2 * n] + cacc * rw_rest[:, 2 * n:3 * n]) + c_qmt[:, :n]
    R_only = ca.vertcat(bh2 * r_only + c, phi)
    R = ca.vertcat(bh2 * r + c, phi)
    Jz = ca.blockcat([[A, c_qmt[:, n:n + m]], [phi_qt[:, :n], ca.MX(m, m)]])
    # full Jacobian for the rootfinder's derivatives, chain rule through w(z, par) and bh2(h)
    qmt = ca.vertcat(q1, mu1, t1)
    qt = ca.vertcat(q1, t1)
    jac = {}
    for name, x in (("z", z), ("par", par)):
        top = bh2 * ca.mtimes(r_w, ca.jacobian(w, x)) + c_qmt @ ca.jacobian(qmt, x)
        if name == "par":
            top = top + ca.mtimes(r, ca.jacobian(bh2, x))
        jac[name] = ca.vertcat(top, phi_qt @ ca.jacobian(qt, x))
    out_R = ca.MX.sym("out_R", ca.Sparsity(n + m, 1))
    return [ca.Function("ga_step_G", [z, par], [R_only], ["z", "par"], ["R"]),
            ca.Function("ga_step_G_jac_z", [z, par], [Jz, R], ["z", "par"], ["jac_R_z", "R"]),
            ca.Function("jac_ga_step_G", [z, par, out_R], [jac["z"], jac["par"]], ["z", "par", "out_R"],
                        ["jac_R_z", "jac_R_par"])]
