r"""Density topology optimization: SIMP, a mass interpolation, a density filter, Heaviside projection.

One design variable ``x_e in [x_min, 1]`` per element. The physical density is the filtered,
optionally projected, design::

    x_f = H x,   H_ij = w_ij / sum_k w_ik,   w_ij = max(0, r_min - |c_i - c_j|)         (density filter)
    x_p = (tanh(beta eta) + tanh(beta (x_f - eta))) / (tanh(beta eta) + tanh(beta (1 - eta)))   (projection)

(Bruns & Tortorelli 2001, Bourdin 2001 for the filter, a linear hat over the element
centroids ``c``; Wang, Lazarov & Sigmund 2011 for the projection, ``beta -> inf`` gives a
0/1 design, raised by continuation). Element stiffness and mass density follow::

    E(x_p)   = E_min + x_p^p (E_0 - E_min)                                     (SIMP, Bendsoe 1989)
    rho(x_p) = rho_0 m(x_p),   m = x_p                 for x_p >= x_0
                               m = a x_p^q + b x_p^(q+1) for x_p < x_0,
                               a = q x_0^(1-q),  b = (1 - q) x_0^(-q)

The mass interpolation is linear where the material is, and drops like ``x^q`` in the void
(Pedersen 2000; Tcherniakov's polynomial in Du & Olhoff 2007: ``q = 6``, ``x_0 = 0.1`` give
``a = 6e5``, ``b = -5e6``); ``m`` and ``m'`` are continuous at ``x_0``. Without it a void
element keeps the mass ``rho_0 x`` but only the stiffness ``E_min + x^p E_0``: its local
frequencies ``~ sqrt(E/rho)`` go to zero and the dynamic response fills with spurious
local modes; with it ``E / rho -> E_min / (rho_0 a x^q)`` grows in the void.

:class:`DensityDesign` holds these maps for one continuum body and gives them both as numpy
(for the static compliance route below) and as CasADi expressions of the Model's design
vector (``factors``), so the Model's assembled residual, and every sensitivity of the
nested method, sees the densities as ordinary design variables.

The static compliance route (:class:`ComplianceProblem`, :func:`optimize_compliance`) is the
classic check: ``c = f^T u``, ``K(x) u = f``, ``dc/dx_p,e = -E'(x_p,e) u_e^T K0_e u_e`` with
``K0_e`` the element's linear stiffness at unit modulus (from the plane-stress kernel), the
chain rule through projection and filter, and the optimality-criteria update of Sigmund's
99-line / Andreassen et al.'s 88-line codes (move 0.2, bisection on the volume multiplier).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.spatial import cKDTree

from ..errors import InputError
from ..fem import plane_stress
from ..fem.mesh2d import Mesh2D


# -- interpolations (numpy or CasADi alike) -------------------------------------
def simp(x, p: float = 3.0, E_min: float = 1e-9):
    """Relative stiffness ``E_min + x^p (1 - E_min)`` (E_min relative to E_0)."""
    return E_min + x**p * (1.0 - E_min)


def simp_derivative(x, p: float = 3.0, E_min: float = 1e-9):
    return p * x**(p - 1) * (1.0 - E_min)


def mass_interpolation(x, q: float = 6.0, x0: float = 0.1):
    """Relative mass density ``m(x)``: linear above ``x0``, ``a x^q + b x^(q+1)`` below (module docstring)."""
    a, b = q * x0**(1 - q), (1 - q) * x0**(-q)
    low = a * x**q + b * x**(q + 1)
    if isinstance(x, (ca.SX, ca.MX, ca.DM)):
        return ca.if_else(x < x0, low, x)
    return np.where(x < x0, low, x)


def heaviside(x, beta: float, eta: float = 0.5):
    """The smoothed Heaviside projection of Wang, Lazarov & Sigmund (2011)."""
    tanh = ca.tanh if isinstance(x, (ca.SX, ca.MX, ca.DM)) else np.tanh
    den = math.tanh(beta * eta) + math.tanh(beta * (1 - eta))
    return (math.tanh(beta * eta) + tanh(beta * (x - eta))) / den


def heaviside_derivative(x, beta: float, eta: float = 0.5):
    den = math.tanh(beta * eta) + math.tanh(beta * (1 - eta))
    return beta * (1 - np.tanh(beta * (x - eta))**2) / den


def density_filter(centroids: np.ndarray, r_min: float, element_size: float, where: str = "density filter"):
    """The row-normalized sparse filter ``H`` (n_e, n_e) of the linear hat of radius ``r_min`` (m)."""
    if not (isinstance(r_min, (int, float)) and math.isfinite(r_min) and r_min > 0):
        raise InputError(f"{where}: filter radius r_min must be > 0 m, got {r_min!r}")
    if r_min < element_size:
        raise InputError(f"{where}: filter radius r_min = {r_min:g} m is below the element size "
                         f"{element_size:g} m (the filter would do nothing)")
    tree = cKDTree(centroids)
    D = tree.sparse_distance_matrix(tree, r_min, output_type="coo_matrix")
    W = sp.coo_matrix((r_min - D.data, (D.row, D.col)), shape=D.shape).tocsr()
    W = W + sp.identity(W.shape[0], format="csr") * r_min - sp.diags(W.diagonal())   # the diagonal (distance 0)
    return sp.diags(1.0 / np.asarray(W.sum(axis=1)).ravel()) @ W


def check_density_bounds(where: str, x_min: float, x_max: float = 1.0) -> None:
    for what, val in (("lower", x_min), ("upper", x_max)):
        if not (isinstance(val, (int, float)) and math.isfinite(val) and 0 < val <= 1):
            raise InputError(f"{where}: density {what} bound must be in (0, 1], got {val!r}")
    if not x_min < x_max:
        raise InputError(f"{where}: density lower bound {x_min:g} must be < upper bound {x_max:g}")


@dataclass
class DensityDesign:
    """The density maps of one body (module docstring): ``names`` of its element densities, in element order.

    ``projection``: None, or ``(beta, eta)``. ``p``, ``E_min`` (relative), ``q``, ``x0`` as in
    :func:`simp` and :func:`mass_interpolation`.
    """

    names: list
    H: sp.csr_matrix
    p: float = 3.0
    E_min: float = 1e-9
    q: float = 6.0
    x0: float = 0.1
    projection: tuple | None = None
    #: with ``add_density_design(..., outside=True)``: the map (filter, projection) from an optimizer's
    #: design to these densities, which the Model then takes as its own (``H`` the identity here)
    outer: "DensityDesign | None" = None

    def physical(self, x: np.ndarray) -> np.ndarray:
        """Physical densities ``x_p`` (n_e,) of the design ``x`` (n_e,)."""
        xf = self.H @ np.asarray(x, dtype=float)
        return xf if self.projection is None else heaviside(xf, *self.projection)

    def chain(self, x: np.ndarray, g_phys: np.ndarray) -> np.ndarray:
        """``d/dx`` of a function whose gradient in the physical densities is ``g_phys``."""
        if self.projection is not None:
            g_phys = g_phys * heaviside_derivative(self.H @ x, *self.projection)
        return self.H.T @ g_phys

    def factors(self, x):
        """CasADi ``(E / E_0, rho / rho_0)`` (n_e,) of the design symbols ``x`` (n_e,) (the Model's hook)."""
        H = sp.csc_matrix(self.H)
        H.sort_indices()
        Hc = ca.DM(ca.Sparsity(H.shape[0], H.shape[1], H.indptr.tolist(), H.indices.tolist()), H.data)
        xp = ca.mtimes(Hc, x)
        if self.projection is not None:
            xp = heaviside(xp, *self.projection)
        return simp(xp, self.p, self.E_min), mass_interpolation(xp, self.q, self.x0)


def density_design(names: list, mesh: Mesh2D, r_min: float, *, p: float = 3.0, E_min: float = 1e-9,
                   q: float = 6.0, x0: float = 0.1, projection: tuple | None = None,
                   where: str = "density design") -> DensityDesign:
    """A :class:`DensityDesign` on ``mesh`` (checks the filter radius and the interpolation parameters)."""
    if len(names) != mesh.n_elements:
        raise InputError(f"{where}: {len(names)} density names for {mesh.n_elements} elements")
    if not (p >= 1 and 0 < E_min < 1):
        raise InputError(f"{where}: SIMP needs p >= 1 and 0 < E_min < 1, got p = {p!r}, E_min = {E_min!r}")
    if not (q > 1 and 0 < x0 < 1):
        raise InputError(f"{where}: mass interpolation needs q > 1 and 0 < x0 < 1, got q = {q!r}, x0 = {x0!r}")
    if projection is not None:
        beta, eta = projection
        if not (beta > 0 and 0 < eta < 1):
            raise InputError(f"{where}: projection needs beta > 0 and 0 < eta < 1, got {projection!r}")
    H = density_filter(mesh.centroids(), r_min, mesh.element_size(), where)
    return DensityDesign(list(names), H, p, E_min, q, x0, projection)


# -- the static compliance route -------------------------------------------------
def unit_stiffness(mesh: Mesh2D, nu: float, thickness: float) -> np.ndarray:
    """(n_e, 8, 8) linear stiffness of every element at the reference, E = 1 Pa (the plane-stress kernel's tangent)."""
    q = ca.SX.sym("q", 8)
    Xs, props = ca.SX.sym("X", 8), ca.SX.sym("props", 4)
    f_int = plane_stress.functions()["forces"](q, ca.SX.zeros(8), ca.SX.zeros(8), Xs, props, ca.SX.zeros(2))[0]
    K = ca.Function("plane_stress_tangent", [q, Xs, props], [ca.jacobian(f_int, q)])
    Xe = mesh.element_coordinates()
    Kmap = K.map(mesh.n_elements)
    props_all = np.tile(np.array([[1.0, nu, 0.0, thickness]]).T, (1, mesh.n_elements))
    out = np.asarray(Kmap(Xe.T, Xe.T, props_all))                # (8, 8 n_e)
    return out.reshape(8, mesh.n_elements, 8).transpose(1, 0, 2)


@dataclass
class ComplianceProblem:
    """Static compliance ``c = f^T u`` of a plane-stress body under a fixed load: ``K(x) u = f``.

    ``fixed``: global dof indices held at zero (dof ``2 i`` is node i's x, ``2 i + 1`` its y);
    ``force`` (2 n_nodes,) in N; ``E`` in Pa.
    """

    mesh: Mesh2D
    design: DensityDesign
    fixed: np.ndarray
    force: np.ndarray
    E: float = 1.0
    nu: float = 0.3
    thickness: float = 1.0
    K0: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        plane_stress.check_elements("compliance problem", [str(k) for k in range(self.mesh.n_elements)],
                                    self.mesh.element_coordinates())
        self.K0 = unit_stiffness(self.mesh, self.nu, self.thickness)
        edof = np.column_stack([2 * self.mesh.elements, 2 * self.mesh.elements + 1])[:, [0, 4, 1, 5, 2, 6, 3, 7]]
        self.edof = edof
        self.rows = np.repeat(edof, 8, axis=1).ravel()
        self.cols = np.tile(edof, (1, 8)).ravel()
        n = 2 * self.mesh.n_nodes
        self.free = np.setdiff1d(np.arange(n), self.fixed)
        self.area = plane_stress.element_areas(self.mesh.element_coordinates())

    def evaluate(self, x: np.ndarray) -> dict:
        """Compliance ``c`` (J), its gradient ``dc`` in x, volume fraction ``v`` and ``dv``, physical densities."""
        d = self.design
        xp = d.physical(x)
        s = simp(xp, d.p, d.E_min) * self.E
        n = 2 * self.mesh.n_nodes
        K = sp.coo_matrix(((self.K0 * s[:, None, None]).ravel(), (self.rows, self.cols)), shape=(n, n)).tocsc()
        u = np.zeros(n)
        u[self.free] = spla.spsolve(K[self.free][:, self.free], self.force[self.free])
        ue = u[self.edof]
        energy = np.einsum("ei,eij,ej->e", ue, self.K0, ue)
        c = float(self.force @ u)
        dc_phys = -self.E * simp_derivative(xp, d.p, d.E_min) * energy
        w = self.area / self.area.sum()
        return {"c": c, "dc": d.chain(x, dc_phys), "v": float(w @ xp), "dv": d.chain(x, w), "x_phys": xp, "u": u}


def oc_update(x, dc, dv, volfrac: float, volume, move: float = 0.2, x_min: float = 1e-9):
    """The optimality-criteria update with bisection on the volume multiplier (88-line code)."""
    l1, l2 = 0.0, 1e9
    while (l2 - l1) / (l1 + l2) > 1e-3:
        lmid = 0.5 * (l2 + l1)
        x_new = np.clip(x * np.sqrt(np.maximum(-dc, 0.0) / dv / lmid), np.maximum(x_min, x - move),
                        np.minimum(1.0, x + move))
        if volume(x_new) > volfrac:
            l1 = lmid
        else:
            l2 = lmid
    return x_new


def optimize_compliance(problem: ComplianceProblem, volfrac: float, *, max_iter: int = 200, tol: float = 0.01,
                        move: float = 0.2, x_min: float = 1e-9, beta_max: float | None = None,
                        beta_every: int = 50) -> dict:
    """Minimum compliance at volume fraction ``volfrac`` by optimality criteria from the uniform ``volfrac``.

    Stops when no density changes by more than ``tol``; with a projection, its ``beta`` doubles at
    that point (or every ``beta_every`` iterations) up to ``beta_max`` (continuation) before stopping.
    Returns the design, physical densities, compliance history and the share of grey densities.
    """
    check_density_bounds("compliance topology", x_min)
    if not 0 < volfrac < 1:
        raise InputError(f"compliance topology: volume fraction must be in (0, 1), got {volfrac!r}")
    design = problem.design
    x = np.full(problem.mesh.n_elements, float(volfrac))
    history, since = [], 0
    volume = lambda xn: float(problem.area @ design.physical(xn) / problem.area.sum())  # noqa: E731
    status = "max_iter"
    for it in range(max_iter):
        ev = problem.evaluate(x)
        history.append(ev["c"])
        x_new = oc_update(x, ev["dc"], ev["dv"], volfrac, volume, move, x_min)
        change = float(np.max(np.abs(x_new - x)))
        x, since = x_new, since + 1
        proj = design.projection
        if proj is not None and beta_max is not None and proj[0] < beta_max and (change <= tol or since >= beta_every):
            design.projection, since = (min(2 * proj[0], beta_max), proj[1]), 0
            continue
        if change <= tol:
            status = "converged"
            break
    ev = problem.evaluate(x)
    grey = float(np.mean((ev["x_phys"] > 0.1) & (ev["x_phys"] < 0.9)))
    return {"x": x, "x_phys": ev["x_phys"], "c": ev["c"], "volume": ev["v"], "history": history,
            "iterations": len(history), "status": status, "grey_share": grey}


def add_density_design(model, body: str, r_min: float, *, start: float = 0.5, x_min: float = 1e-3,
                       x_max: float = 1.0, outside: bool = False, **maps) -> DensityDesign:
    """Declare one density design variable per element of continuum ``body`` of ``model`` and let them
    scale its stiffness and mass (:class:`DensityDesign`; ``maps``: ``p``, ``E_min``, ``q``, ``x0``,
    ``projection``). Variables ``"<body>.rho<k>"``, unit "-", bounds ``[x_min, x_max]`` in (0, 1].

    ``outside``: the Model's variables are the physical densities themselves (its design has the
    identity for a filter and no projection, so the compiled kernels do not depend on ``r_min`` or
    ``beta``); the filter and projection are kept as that design's ``outer`` map, for a driver that
    optimizes the design ``x`` and passes ``x_p`` to the Model
    (:mod:`casmbs.design.topology_continuation`: Heaviside continuation without recompiling)."""
    cb = model.continuum_body(body)
    where = f"continuum body {body!r}"
    check_density_bounds(where, x_min, x_max)
    if not (isinstance(start, (int, float)) and x_min <= start <= x_max):
        raise InputError(f"{where}: density start {start!r} is outside its bounds [{x_min:g}, {x_max:g}]")
    X = cb.reference_coordinates(model.nodes)
    mesh = Mesh2D(X.reshape(-1, 2), np.arange(4 * len(cb.elements)).reshape(-1, 4))
    names = [f"{body}.rho{k}" for k in range(len(cb.elements))]
    design = density_design(names, mesh, r_min, where=where, **maps)
    for nm in names:
        model.add_design_variable(nm, lower=x_min, upper=x_max, start=start, unit="-", scale=1.0)
    if outside:
        identity = sp.identity(len(names), format="csr")
        model.set_continuum_design(body, DensityDesign(list(names), identity, design.p, design.E_min, design.q,
                                                       design.x0, None, outer=design))
    else:
        model.set_continuum_design(body, design)
    return design
