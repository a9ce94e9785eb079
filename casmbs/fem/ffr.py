r"""Planar floating-frame-of-reference (FFR) bodies: a reference frame plus modal elastic coordinates.

A body's coordinates are ``p = (x, y, theta, q_f)``: the frame's origin ``R = (x, y)`` (m)
and angle ``theta`` (rad) in the inertial frame, and ``n_q`` elastic coordinates ``q_f``
of the basis ``U = Phi q_f`` of :mod:`casmbs.fem.modal_reduction` (Craig-Bampton or
modal, the tangent frame at the body's first interface node: the frame *is* that node, a
plain model node with coordinates ``(x, y, theta)``). ``A = R(theta)``, ``A' = dA/dtheta = A J``.

Position of a material point and of node ``i`` (its section angle too)::

    r = R + A (u0 + N_t Phi q_f),        X_i = (R + A (u0_i + Phi_i,xy q_f),  theta + phi0_i + Phi_i,phi q_f)

Kinetic energy, with the invariants of :func:`casmbs.fem.modal_reduction.invariants`
(the exact kinetic energy of the linear FE discretization moving with the frame)::

    T = 1/2 m |R'|^2 + R'^T A' (S0 + S_t q_f) theta' + R'^T A S_t q_f'
      + 1/2 theta'^2 (I0 + 2 c1.q_f + q_f^T M_t q_f) + theta' (c2 + s_r + G^T q_f) . q_f'
      + 1/2 q_f'^T M_ff q_f'

(the ``G`` term: ``theta' q_f^T G q_f'``). Gravity potential and strain energy::

    V = -g . (m R + A (S0 + S_t q_f)) + 1/2 q_f^T K_ff q_f

Generalized forces, exact consequences of T and V (Lagrange's equations, derived by
CasADi's AD)::

    f_ine = d/dt dT/dp' - dT/dp = M(p) p'' + (d^2T/dp' dp) p' - dT/dp     (quadratic-velocity terms included)
    f_int = (0, 0, 0, K_ff q_f),     f_ext = -dV_g/dp

Not modelled (the classical linear FFR): geometric stiffening (the centrifugal stiffening
of a spinning beam); use the nonlinear beams of :mod:`casmbs.fem.beam2d` where it matters.
"""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from ..errors import InputError
from . import frame2d, modal_derivatives, modal_reduction
from .modal_reduction import REDUCTIONS, Basis, BodyMesh


@dataclass(frozen=True)
class FFRBody:
    """A floating-frame body (module docstring).

    ``nodes``: ``(name, x, y, theta)`` per node (m, m, rad; the model's reference
    configuration); ``elements``: :class:`~casmbs.fem.model.Beam` items between those nodes
    (sections and design as for beams); ``interface``: the nodes where joints attach, the
    first is the frame node; ``modes``: fixed-interface (``craig-bampton``) or held-frame
    (``modal``) normal modes; ``masses``: ``(node, mass [kg], inertia [kg m^2])`` point
    masses in the body; ``basis``: {design variable: value (SI)} at which the basis
    ``Phi`` is computed (the *fixed basis*; every variable the elements use).
    """

    name: str
    nodes: tuple
    elements: tuple
    interface: tuple
    modes: int
    reduction: str = "craig-bampton"
    masses: tuple = ()
    basis: dict | None = None

    @property
    def frame_node(self) -> str:
        return self.interface[0]

    @property
    def node_names(self) -> tuple:
        return tuple(n[0] for n in self.nodes)

    @property
    def virtual_nodes(self) -> tuple:
        """The nodes whose coordinates are expressions of ``p`` (every node but the frame node)."""
        return tuple(n for n in self.node_names if n != self.frame_node)

    @property
    def n_elastic(self) -> int:
        """``n_q``: 3 static modes per interface node other than the frame node (craig-bampton) plus ``modes``."""
        extra = 3 * (len(self.interface) - 1) if self.reduction == "craig-bampton" else 0
        return extra + int(self.modes)

    def elastic_names(self) -> list:
        comp = ("ux", "uy", "phi")
        static = [f"{n}.{c}" for n in self.interface[1:] for c in comp] if self.reduction == "craig-bampton" else []
        return [f"{self.name}.q_{s}" for s in static] + [f"{self.name}.eta{j + 1}" for j in range(int(self.modes))]

    def validate(self) -> None:
        """InputError naming this body: its nodes, elements, interface, masses, mode count and basis."""
        item = f"FFR body {self.name!r}"
        names = self.node_names
        if len(set(names)) != len(names):
            raise InputError(f"{item}: a node name is used twice ({list(names)})")
        for n in self.nodes:
            if len(n) != 4 or not all(isinstance(v, numbers.Real) and math.isfinite(v) for v in n[1:]):
                raise InputError(f"{item}: node {n!r} must be (name, x, y, theta), finite numbers (m, m, rad)")
        if not self.interface:
            raise InputError(f"{item}: has no interface node (the first interface node carries the frame)")
        for n in self.interface:
            if n not in names:
                raise InputError(f"{item}: interface node {n!r} is not one of its nodes {list(names)}")
        if len(set(self.interface)) != len(self.interface):
            raise InputError(f"{item}: an interface node is given twice ({list(self.interface)})")
        if not self.elements:
            raise InputError(f"{item}: has no elements")
        geo = {n[0]: n for n in self.nodes}
        for e in self.elements:
            for nd in (e.node1, e.node2):
                if nd not in geo:
                    raise InputError(f"{item}: element {e.name!r} uses node {nd!r}, not one of the body's")
            a, b = geo[e.node1], geo[e.node2]
            if not math.hypot(b[1] - a[1], b[2] - a[2]) > 0:
                raise InputError(f"{item}: element {e.name!r} has zero length")
        used = {nd for e in self.elements for nd in (e.node1, e.node2)}
        if set(names) - used:
            raise InputError(f"{item}: nodes {sorted(set(names) - used)} belong to no element")
        for m in self.masses:
            if len(m) != 3 or m[0] not in geo or not all(isinstance(v, numbers.Real) and v >= 0 for v in m[1:]):
                raise InputError(f"{item}: mass {m!r} must be (node of the body, mass >= 0 kg, inertia >= 0 kg m^2)")
        self._validate_modes(item)

    def _validate_modes(self, item: str) -> None:
        if self.reduction not in REDUCTIONS:
            raise InputError(f"{item}: reduction must be one of {REDUCTIONS}, got {self.reduction!r}")
        k = self.modes
        if not (isinstance(k, numbers.Integral) and not isinstance(k, bool) and k >= 0):
            raise InputError(f"{item}: modes must be an integer >= 0, got {k!r}")
        n_free = 3 * (len(self.nodes) - 1)
        n_boundary = 3 * (len(self.interface) - 1)
        if self.reduction == "craig-bampton":
            if k > n_free - n_boundary:
                raise InputError(f"{item}: {k} fixed-interface modes requested, but the body has only "
                                 f"{n_free - n_boundary} inner dofs (3 per node off the interface); "
                                 f"refine its mesh or ask for fewer modes")
        else:
            if k > n_free:
                raise InputError(f"{item}: {k} modes requested, but the body has only {n_free} dofs "
                                 f"besides its frame node")
            if k < max(n_boundary, 1):
                raise InputError(f"{item}: {k} modes are fewer than its {len(self.interface) - 1} interface "
                                 f"node(s) besides the frame need ({max(n_boundary, 1)}: 3 per node, at least "
                                 f"1); use reduction='craig-bampton' or more modes")


def body_mesh(body: FFRBody) -> BodyMesh:
    """The body-frame geometry of ``body`` (frame at its frame node, axes along that node's angle)."""
    geo = {n[0]: n for n in body.nodes}
    _, x0, y0, th0 = geo[body.frame_node]
    c, s = math.cos(th0), math.sin(th0)
    names = body.node_names
    u0 = np.array([[c * (n[1] - x0) + s * (n[2] - y0), -s * (n[1] - x0) + c * (n[2] - y0)] for n in body.nodes])
    phi0 = np.array([n[3] - th0 for n in body.nodes])
    elements = []
    for e in body.elements:
        ia, ib = names.index(e.node1), names.index(e.node2)
        d = u0[ib] - u0[ia]
        elements.append((ia, ib, float(np.hypot(*d)), float(np.arctan2(d[1], d[0]))))
    masses = tuple((names.index(m[0]), float(m[1]), float(m[2])) for m in body.masses)
    return BodyMesh(names, u0, phi0, tuple(elements), masses, names.index(body.frame_node),
                    tuple(names.index(n) for n in body.interface[1:]))


def reduce(body: FFRBody, props: list) -> Basis:
    """The basis ``Phi`` of ``body`` at numeric element ``props`` (dicts of EA, EI, c_shear, rhoA, rhoI)."""
    mesh = body_mesh(body)
    K, M = modal_reduction.full_matrices(mesh, props)
    return modal_reduction.reduction_basis(mesh, K, M, body.reduction, int(body.modes))


def _rot(theta):
    c, s = ca.cos(theta), ca.sin(theta)
    return ca.vertcat(ca.horzcat(c, -s), ca.horzcat(s, c))


def node_coordinates(body: FFRBody, basis, p) -> dict:
    """{node: (x, y, theta)} CasADi expressions of the body coordinates ``p = (x, y, theta, q_f)`` (3 + n_q,);
    ``basis``: a :class:`Basis` (its ``Phi`` a constant) or ``Phi`` itself (DM or SX, a parameter)."""
    mesh = body_mesh(body)
    Phi = ca.DM(basis.Phi) if isinstance(basis, Basis) else basis
    R, theta, qf = p[0:2], p[2], p[3:]
    A = _rot(theta)
    out = {}
    for i, name in enumerate(mesh.node_names):
        U = Phi[3 * i:3 * i + 3, :] @ qf
        r = R + A @ (ca.DM(mesh.u0[i]) + U[0:2])
        out[name] = (r[0], r[1], theta + float(mesh.phi0[i]) + U[2])
    return out


def kinetic_energy(inv: dict, p, pd):
    """``T`` [J] of the module docstring."""
    Rd, theta, thd, qf, qfd = pd[0:2], p[2], pd[2], p[3:], pd[3:]
    A = _rot(theta)
    Ap = ca.vertcat(ca.horzcat(-ca.sin(theta), -ca.cos(theta)), ca.horzcat(ca.cos(theta), -ca.sin(theta)))
    S = inv["S0"] + inv["St"] @ qf
    T = 0.5 * inv["m"] * ca.dot(Rd, Rd) + ca.dot(Rd, Ap @ S) * thd + ca.dot(Rd, A @ (inv["St"] @ qfd))
    T += 0.5 * thd**2 * (inv["I0"] + 2 * ca.dot(inv["c1"], qf) + ca.dot(qf, inv["Mt"] @ qf))
    T += thd * (ca.dot(inv["c2"] + inv["sr"], qfd) + ca.dot(qf, inv["G"] @ qfd))
    return T + 0.5 * ca.dot(qfd, inv["Mff"] @ qfd)


def gravity_potential(inv: dict, p, g):
    """``V_g = -g . (m R + A (S0 + S_t q_f))`` [J], g (2,) [m/s^2]."""
    return -ca.dot(g, inv["m"] * p[0:2] + _rot(p[2]) @ (inv["S0"] + inv["St"] @ p[3:]))


def forces_function(body: FFRBody, basis: Basis, props: list, d, parametric: bool = False) -> ca.Function:
    """``ffr_<name>(p, v, acc, d, g) -> (f_int, f_ine, f_ext)`` (3 + n_q each): the module docstring's
    forces; ``props``: per element dicts of section properties as expressions of the design ``d`` (SX).

    ``parametric``: the reduced invariants enter as the last input ``kappa`` (:func:`kernel_parameters_function`,
    constant during a simulation) instead of expressions of the design and the basis, so the graph (and its
    generated C) holds neither: the same for every design and every basis of the body's mode count, and it
    does not recompute the invariants at each evaluation: ``ffr_<name>_k(p, v, acc, g, kappa)``."""
    nq = basis.Phi.shape[1]
    if parametric:
        kappa, inv = modal_reduction.symbolic_invariants(nq)
        kappa = ca.vertcat(kappa, ca.SX.sym("Phi", basis.Phi.size))      # Phi: read by the measures only
    else:
        inv = modal_reduction.invariants(body_mesh(body), basis, props)
    p, pd, pdd = ca.SX.sym("p", 3 + nq), ca.SX.sym("v", 3 + nq), ca.SX.sym("acc", 3 + nq)
    g = ca.SX.sym("g", 2)
    T = kinetic_energy(inv, p, pd)
    dT_dpd = ca.gradient(T, pd)
    f_ine = ca.jacobian(dT_dpd, pd) @ pdd + ca.jacobian(dT_dpd, p) @ pd - ca.gradient(T, p)
    f_int = ca.vertcat(ca.SX.zeros(3), inv["Kff"] @ p[3:])
    f_ext = -ca.gradient(gravity_potential(inv, p, g), p)
    outs, out_names = [f_int, f_ine, f_ext], ["f_int", "f_ine", "f_ext"]
    if parametric:
        return ca.Function(f"ffr_{body.name}_k", [p, pd, pdd, g, kappa], outs, ["p", "v", "acc", "g", "kappa"],
                           out_names)
    return ca.Function(f"ffr_{body.name}", [p, pd, pdd, d, g], outs, ["p", "v", "acc", "d", "g"], out_names)


def kernel_parameters_function(body: FFRBody, basis: Basis, props: list, d) -> ca.Function:
    """``ffr_<name>_kappa(d, beta) -> kappa``: the reduced invariants of :data:`modal_reduction.KERNEL_TERMS`
    (each column-major) at the design ``d`` and the basis numbers ``beta`` (:func:`basis_parameters`), then
    ``Phi`` (column-major, ``beta``'s last piece): the parametric forces' input (:func:`forces_function`),
    computed once per simulation. ``props``: per element section properties as SX of ``d``; the graph holds
    no number of the basis, so its derivatives in ``(d, beta)`` serve every basis."""
    nq = basis.Phi.shape[1]
    mesh = body_mesh(body)
    beta, sym = modal_reduction.symbolic_pieces(modal_reduction.basis_pieces(mesh, basis.Phi, props))
    inv = modal_reduction.invariants_of(mesh, sym, props, nq)
    kappa = ca.vertcat(modal_reduction.invariant_vector(inv, nq), ca.vec(sym["Phi"]))
    return ca.Function(f"ffr_{body.name}_kappa", [d, beta], [kappa], ["d", "beta"], ["kappa"])


def basis_parameters(body: FFRBody, basis: Basis, props: list) -> np.ndarray:
    """The numeric input ``beta`` of the parametric functions for ``basis`` (numbers only: ``props`` fix
    the element groups, their values are not read): :func:`casmbs.fem.modal_reduction.basis_pieces`."""
    return modal_reduction.parameter_vector(modal_reduction.basis_pieces(body_mesh(body), basis.Phi, props))


def invariants_function(body: FFRBody, basis: Basis, props: list, d) -> ca.Function:
    """``ffr_<name>_invariants(d) -> (m, S0, St, I0, c1, c2, G, Mt, Mff, Kff, Jr, sr)``: the reduced invariants."""
    inv = modal_reduction.invariants(body_mesh(body), basis, props)
    keys = ("m", "S0", "St", "I0", "c1", "c2", "G", "Mt", "Mff", "Kff", "Jr", "sr")
    return ca.Function(f"ffr_{body.name}_invariants", [d], [ca.SX(inv[k]) for k in keys], ["d"], list(keys))


def stress_function(body: FFRBody, basis: Basis, props: list, d) -> ca.Function:
    r"""Modal stress recovery: ``ffr_<name>_stress(q_f, d) -> (N, M_1, M_2, sigma_1, sigma_2)``, each (n_el,).

    The element's local end dofs ``u_l = T u_e``, ``u_e`` the element's rows of ``U = Phi q_f``
    (so every section force is a *stress mode* times ``q_f``, linear), with the conventions of
    :mod:`casmbs.design.stress` in the small-displacement limit (``th_il = phi_i - (v_2 - v_1)/L``
    the end rotations relative to the chord)::

        N   = EA (u_2 - u_1) / L
        M_1 = -EI/(L (1 + Phi)) [(4 + Phi) th_1l + (2 - Phi) th_2l]
        M_2 =  EI/(L (1 + Phi)) [(2 - Phi) th_1l + (4 + Phi) th_2l]
        sigma_i = |N| / A + |M_i| c / I                                   (Pa)

    ``props``: per element dicts with EA, EI, c_shear, A, I, c (expressions of ``d``).
    """
    mesh = body_mesh(body)
    qf = ca.SX.sym("q_f", basis.Phi.shape[1])
    out = {k: [] for k in ("N", "M1", "M2", "s1", "s2")}
    for k, p in enumerate(props):
        _, _, L, alpha = mesh.elements[k]
        u = ca.DM(frame2d.transformation(alpha) @ basis.Phi[mesh.element_dofs(k)]) @ qf
        chord = (u[4] - u[1]) / L
        th1, th2 = u[2] - chord, u[5] - chord
        Phi = 12.0 * p["EI"] * p["c_shear"] / L**2
        kb = p["EI"] / (L * (1 + Phi))
        N = p["EA"] * (u[3] - u[0]) / L
        M1 = -kb * ((4 + Phi) * th1 + (2 - Phi) * th2)
        M2 = kb * ((2 - Phi) * th1 + (4 + Phi) * th2)
        for key, val in (("N", N), ("M1", M1), ("M2", M2), ("s1", ca.fabs(N) / p["A"] + ca.fabs(M1) * p["c"] / p["I"]),
                         ("s2", ca.fabs(N) / p["A"] + ca.fabs(M2) * p["c"] / p["I"])):
            out[key].append(val)
    return ca.Function(f"ffr_{body.name}_stress", [qf, d], [ca.vertcat(*out[k]) for k in out],
                       ["q_f", "d"], ["N", "M_1", "M_2", "sigma_1", "sigma_2"])


def basis_parameter_jacobian(body: FFRBody, props: list, d, design) -> tuple:
    r"""``(beta, dbeta/dd)`` at ``design``: the basis parameters (:func:`basis_parameters`) of the basis
    computed *at* ``design`` and their exact derivative with the basis following the design (n_beta, n_d).

    ``props``: per element section properties as SX of ``d``. ``K(d)``, ``M(d)`` and their partials by AD;
    ``dPhi/dd_j`` by :func:`casmbs.fem.modal_derivatives.basis_derivative` (static modes by linear solves,
    normal modes by Nelson's method); every piece of ``beta`` is a polynomial of degree <= 2 in ``Phi``
    (``Phi^T X Phi``, ``X Phi``, ``Phi``), so its directional derivative is exactly
    ``(beta(Phi + dPhi_j) - beta(Phi - dPhi_j)) / 2``."""
    mesh = body_mesh(body)
    K, M, dK, dM = (np.asarray(ca.densify(x)) for x in _matrices_function(mesh, props, d)(np.asarray(design, float)))
    basis = modal_reduction.reduction_basis(mesh, K, M, body.reduction, int(body.modes))
    n = mesh.n_dof
    beta = basis_parameters(body, basis, props)
    cols = []
    for j in range(dK.shape[1]):
        dPhi = modal_derivatives.basis_derivative(mesh, K, M, dK[:, j].reshape(n, n, order="F"),
                                                dM[:, j].reshape(n, n, order="F"), basis)
        plus, minus = (basis_parameters(body, replace(basis, Phi=basis.Phi + s * dPhi), props) for s in (1.0, -1.0))
        cols.append(0.5 * (plus - minus))
    return beta, np.column_stack(cols) if cols else np.zeros((beta.size, 0))


#: ``KM(d) -> (K, M, dvec(K)/dd, dvec(M)/dd)`` per body geometry and property expressions (a basis
#: recomputation at each design needs it; its SX build was a third of ``dbeta/dd`` on the robot)
_MATRICES: dict = {}


def _matrices_function(mesh: modal_reduction.BodyMesh, props: list, d) -> ca.Function:
    """The body's full ``K(d)``, ``M(d)`` and their design partials (SX, built once per mesh and properties)."""
    key = (mesh.node_names, mesh.u0.tobytes(), mesh.phi0.tobytes(), mesh.elements, mesh.masses, mesh.frame,
           mesh.interface, str(d), tuple(tuple(sorted((k, str(v)) for k, v in p.items())) for p in props))
    if key not in _MATRICES:
        if len(_MATRICES) > 64:
            _MATRICES.clear()
        Ks, Ms = modal_reduction.full_matrices_expr(mesh, props)
        _MATRICES[key] = ca.Function("KM", [d], [Ks, Ms, ca.jacobian(ca.vec(Ks), d), ca.jacobian(ca.vec(Ms), d)])
    return _MATRICES[key]
