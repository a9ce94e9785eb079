r"""The linear finite-element model of a floating-frame body, its modal basis and its inertia invariants.

A body of straight frame elements (:mod:`casmbs.fem.frame2d`) is described in its own
frame: node ``i`` at ``u0_i`` (m) with reference angle ``phi0_i`` (rad), nodal
deformation dofs ``U_i = (u_x, u_y, phi)`` (m, m, rad; 3 per node, body-frame axes).

**Reference conditions (the tangent frame).** The frame is attached to the body's first
interface node, the *frame node* ``r``: its three deformation dofs are zero, ``U_r = 0``,
so the frame's coordinates are the frame node's own nodal coordinates (origin at the
node, axes turned with its section). Joints and drives at that node then act on plain
coordinates, and a body driven at its root has the paper's corotational body frame
(tangent at each link's root, docs robot-benchmark item 3). Removing ``U_r`` also removes
the rigid-body modes, so the remaining stiffness ``K_ff`` is non-singular.

**Bases** ``U = Phi q_f`` (``Phi``: 3n x n_q, zero rows at the frame node):

* ``craig-bampton``: boundary dofs ``B`` = the dofs of the other interface nodes, inner
  dofs ``I`` = the rest; static constraint modes ``Psi = -K_II^{-1} K_IB`` and the lowest
  ``k`` fixed-interface normal modes ``K_II phi = omega^2 M_II phi`` (mass-normalized)::

      Phi = [[1_B, 0], [Psi, Phi_N]],    q_f = (U_B, eta)         (Craig & Bampton, AIAA J. 6, 1968)

* ``modal``: the lowest ``k`` normal modes of the body held at its frame node
  (``K_ff phi = omega^2 M_ff phi``); ``q_f = eta``.

**Inertia invariants** (Shabana, *Dynamics of multibody systems*, 3rd ed., ch. 5;
Schwertassek & Wallrapp 1999), with the translation field ``w(x) = u0(x) + N_t(x) U`` and
rotation field ``phi0 + N_r(x) U`` in the body frame, ``J = [[0, -1], [1, 0]]``, integrals
over the body (beams: ``rhoA dx`` for the translation terms, ``rhoI dx`` for the rotation
terms; point masses and inertias at nodes as Dirac terms)::

    m   = int rho dV                S0 = int rho u0            S_t = int rho N_t Phi      (2 x n_q)
    I0  = int rho u0.u0 + J_r       c1 = Phi^T int rho N_t^T u0      c2 = Phi^T int rho N_t^T J u0
    M_t = Phi^T int rho N_t^T N_t Phi      G = Phi^T int rho N_t^T J^T N_t Phi    (skew)
    s_r = Phi^T int rhoI N_r^T      M_ff = M_t + Phi^T int rhoI N_r^T N_r Phi     K_ff = Phi^T K Phi

Each beam's share is its ``rhoA`` (or ``rhoI``, ``EA``, ``EI``) times a constant matrix of
the basis, so every invariant is an exact expression of the design for a fixed ``Phi``
(the *fixed basis* of design sensitivities).
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from . import frame2d

REDUCTIONS = ("craig-bampton", "modal")
_J = np.array([[0.0, -1.0], [1.0, 0.0]])


@dataclass(frozen=True)
class BodyMesh:
    """The body-frame geometry: ``u0`` (n, 2) [m], ``phi0`` (n,) [rad], elements ``(ia, ib, L, alpha)``,
    point masses ``(i, m [kg], J [kg m^2])``, the frame node's index and the other interface nodes'."""

    node_names: tuple
    u0: np.ndarray
    phi0: np.ndarray
    elements: tuple
    masses: tuple
    frame: int
    interface: tuple

    @property
    def n_dof(self) -> int:
        return 3 * len(self.node_names)

    def element_dofs(self, k: int) -> list:
        ia, ib = self.elements[k][:2]
        return [3 * ia, 3 * ia + 1, 3 * ia + 2, 3 * ib, 3 * ib + 1, 3 * ib + 2]

    def free_dofs(self) -> list:
        return [j for j in range(self.n_dof) if j // 3 != self.frame]

    def boundary_dofs(self) -> list:
        return [3 * i + c for i in self.interface for c in range(3)]


@dataclass(frozen=True)
class Basis:
    """``Phi`` (n_dof, n_q), its coordinate names, and the fixed-interface (or free) circular frequencies [rad/s]."""

    Phi: np.ndarray
    names: tuple
    omega: np.ndarray
    reduction: str


def element_stiffness(mesh: BodyMesh, k: int, props) -> ca.SX:
    """Body-frame stiffness (6, 6) of element ``k``; ``props``: dict with EA, EI, c_shear."""
    _, _, L, alpha = mesh.elements[k]
    T = ca.DM(frame2d.transformation(alpha))
    return T.T @ frame2d.local_stiffness(props["EA"], props["EI"], props["c_shear"], L) @ T


def element_mass(mesh: BodyMesh, k: int, props) -> ca.SX:
    _, _, L, alpha = mesh.elements[k]
    T = frame2d.transformation(alpha)
    M_A, M_I = frame2d.mass_parts(L)
    return props["rhoA"] * ca.DM(T.T @ M_A @ T) + props["rhoI"] * ca.DM(T.T @ M_I @ T)


def full_matrices(mesh: BodyMesh, props: list) -> tuple:
    """Numeric ``(K, M)`` (n_dof, n_dof) of the whole body (frame node included), ``props`` numeric."""
    n = mesh.n_dof
    K, M = np.zeros((n, n)), np.zeros((n, n))
    for k, p in enumerate(props):
        i = mesh.element_dofs(k)
        K[np.ix_(i, i)] += np.asarray(ca.evalf(element_stiffness(mesh, k, p)))
        M[np.ix_(i, i)] += np.asarray(ca.evalf(element_mass(mesh, k, p)))
    for i, m, J in mesh.masses:
        M[3 * i, 3 * i] += m
        M[3 * i + 1, 3 * i + 1] += m
        M[3 * i + 2, 3 * i + 2] += J
    return K, M


def eig(K: np.ndarray, M: np.ndarray, k: int) -> tuple:
    """The lowest ``k`` eigenpairs of ``K phi = omega^2 M phi``, mass-normalized, each with its first entry of at
    least half the largest magnitude > 0 (a sign rule that round-off cannot flip between two near-equal largest
    entries of a symmetric mode, and locally constant in the design: :func:`basis_derivative`)."""
    if k == 0:
        return np.zeros(0), np.zeros((K.shape[0], 0))
    from scipy.linalg import eigh          # lazy: scipy's import is a third of the CLI's start-up
    lam, vec = eigh(K, M, subset_by_index=[0, k - 1])
    for j in range(k):
        a = np.abs(vec[:, j])
        if vec[int(np.argmax(a >= 0.5 * a.max())), j] < 0:
            vec[:, j] *= -1
    return np.sqrt(np.maximum(lam, 0.0)), vec


def reduction_basis(mesh: BodyMesh, K: np.ndarray, M: np.ndarray, reduction: str, modes: int) -> Basis:
    """``Phi`` of :data:`REDUCTIONS` from the numeric full ``K``, ``M`` (frame node's dofs held)."""
    n = mesh.n_dof
    free = mesh.free_dofs()
    if reduction == "modal":
        omega, vec = eig(K[np.ix_(free, free)], M[np.ix_(free, free)], modes)
        Phi = np.zeros((n, modes))
        Phi[free, :] = vec
        return Basis(Phi, tuple(f"eta{j + 1}" for j in range(modes)), omega, reduction)
    B = mesh.boundary_dofs()
    inner = [j for j in free if j not in B]
    Psi = -np.linalg.solve(K[np.ix_(inner, inner)], K[np.ix_(inner, B)]) if B else np.zeros((len(inner), 0))
    omega, vec = eig(K[np.ix_(inner, inner)], M[np.ix_(inner, inner)], modes)
    Phi = np.zeros((n, len(B) + modes))
    Phi[B, np.arange(len(B))] = 1.0
    Phi[np.ix_(inner, range(len(B)))] = Psi
    Phi[np.ix_(inner, range(len(B), len(B) + modes))] = vec
    comp = ("ux", "uy", "phi")
    names = tuple(f"{mesh.node_names[d // 3]}.{comp[d % 3]}" for d in B) + tuple(f"eta{j + 1}" for j in range(modes))
    return Basis(Phi, names, omega, reduction)


def element_integrals(mesh: BodyMesh, k: int) -> dict:
    """Element ``k``'s invariants per unit rhoA ("A") and rhoI ("I"), in its 6 body-frame dofs."""
    ia, ib, L, alpha = mesh.elements[k]
    return _integrals(float(mesh.u0[ia][0]), float(mesh.u0[ia][1]), float(L), float(alpha))


@functools.lru_cache(maxsize=4096)
def _integrals(xa: float, ya: float, L: float, alpha: float) -> dict:
    """:func:`element_integrals` of an element from ``(xa, ya)`` (m), length ``L`` (m), angle ``alpha`` (rad),
    read-only: they depend on the geometry only, and every basis (and each of its derivatives) needs them
    (their Gauss loop was a quarter of ``dbeta/dd`` on the robot)."""
    pa = np.array([xa, ya])
    e = np.array([np.cos(alpha), np.sin(alpha)])
    out = {"m": 0.0, "S0": np.zeros(2), "St": np.zeros((2, 6)), "I0": 0.0, "c1": np.zeros(6), "c2": np.zeros(6),
           "G": np.zeros((6, 6)), "Mt": np.zeros((6, 6)), "Jr": 0.0, "sr": np.zeros(6), "Mr": np.zeros((6, 6))}
    for xi, w in zip(frame2d.GAUSS_XI, frame2d.GAUSS_W):
        N_t, N_r = frame2d.body_shapes(float(xi), L, alpha)
        u0 = pa + xi * L * e
        dx = w * L
        out["m"] += dx
        out["S0"] += dx * u0
        out["St"] += dx * N_t
        out["I0"] += dx * u0 @ u0
        out["c1"] += dx * N_t.T @ u0
        out["c2"] += dx * N_t.T @ (_J @ u0)
        out["G"] += dx * N_t.T @ _J.T @ N_t
        out["Mt"] += dx * N_t.T @ N_t
        out["Jr"] += dx
        out["sr"] += dx * N_r
        out["Mr"] += dx * np.outer(N_r, N_r)
    for v in out.values():
        if isinstance(v, np.ndarray):
            v.flags.writeable = False
    return out


A_TERMS = ("m", "S0", "St", "I0", "c1", "c2", "G", "Mt")
I_TERMS = ("Jr", "sr", "Mr")


def invariants(mesh: BodyMesh, basis: Basis, props: list) -> dict:
    """The reduced invariants (module docstring) as CasADi expressions of ``props`` (per element dicts of
    EA, EI, c_shear, rhoA, rhoI; SX or numbers), the basis's numbers as constants. Keys: m, S0 (2,),
    St (2, n_q), I0, c1, c2 (n_q,), G, Mt, Mff, Kff (n_q, n_q), Jr, sr (n_q,)."""
    pieces = basis_pieces(mesh, basis.Phi, props)
    return invariants_of(mesh, {k: ca.DM(v) for k, v in pieces.items()}, props, basis.Phi.shape[1])


def basis_pieces(mesh: BodyMesh, Phi: np.ndarray, props: list) -> dict:
    r"""The numbers of the basis that the invariants need, {name: array}, in a fixed order (the *basis
    parameters*: with them as inputs one graph serves every basis). Per group ``g`` of equal properties
    (:func:`groups`) the sums over its elements of each A and I term; stiffness per unit EA and EI
    (Euler-Bernoulli groups, ``K = EA K_A + EI K_B``) or per element (Timoshenko,
    ``K_e = EA K_A + EI/(1 + Phi_e) (K_B0 + Phi_e K_B1)``, ``Phi_e = 12 EI c_shear / L^2``); the point
    masses' terms per unit value (``pm_<i>``); and ``Phi`` itself (node coordinates, stresses). ``Phi`` numeric, or
    SX (the pieces are then SX expressions of it: :func:`parameter_function`)."""
    num = (lambda x: np.asarray(x, float)) if isinstance(Phi, np.ndarray) else (lambda x: x)  # noqa: E731
    out = {}
    for g, (group, p) in enumerate(groups(props)):
        red = [_reduce(element_integrals(mesh, k), Phi[mesh.element_dofs(k), :]) for k in group]
        for key in A_TERMS + I_TERMS:
            out[f"g{g}.{key}"] = num(sum(r[key] for r in red))
        if _euler_bernoulli(p):
            for name, unit in (("KA", (1.0, 0.0, 0.0)), ("KB", (0.0, 1.0, 0.0))):
                out[f"g{g}.{name}"] = sum(_reduced_stiffness(mesh, Phi, k, *unit) for k in group)
        else:
            for k in group:
                _, _, L, _ = mesh.elements[k]
                KB0 = _reduced_stiffness(mesh, Phi, k, 0.0, 1.0, 0.0)
                out[f"e{k}.KA"] = _reduced_stiffness(mesh, Phi, k, 1.0, 0.0, 0.0)
                out[f"e{k}.KB0"] = KB0
                # c_shear with Phi_e = 1: K = (B0 + B1) / (2 L^3)
                out[f"e{k}.KB1"] = 2.0 * _reduced_stiffness(mesh, Phi, k, 0.0, 1.0, L**2 / 12.0) - KB0
    for j, (i, _, _) in enumerate(mesh.masses):
        P, Pr = Phi[3 * i:3 * i + 2, :], Phi[3 * i + 2:3 * i + 3, :]      # 2-D indexing: numpy or SX
        u0 = mesh.u0[i]
        for key, val in (("St", P), ("c1", P.T @ u0), ("c2", P.T @ (_J @ u0)), ("G", P.T @ _J.T @ P),
                         ("Mt", P.T @ P), ("sr", Pr[0, :] if isinstance(Pr, np.ndarray) else Pr), ("Mr", Pr.T @ Pr)):
            out[f"pm{j}.{key}"] = num(val)
    out["Phi"] = num(Phi)
    return out


def parameter_function(mesh: BodyMesh, props: list, shape: tuple) -> ca.Function:
    """``beta_of_Phi(Phi) -> beta``: :func:`parameter_vector` of :func:`basis_pieces` as an SX function of ``Phi``
    (``shape`` (n_dof, n_q)); every piece is of degree <= 2 in ``Phi``, so its reverse mode gives the basis
    derivative's adjoint-weighted form (:func:`basis_derivative_adjoint`)."""
    Phi = ca.SX.sym("Phi", *shape)
    pieces = basis_pieces(mesh, Phi, props)
    beta = ca.vertcat(*[ca.vec(ca.SX(v)) for v in pieces.values()])
    return ca.Function("beta_of_Phi", [Phi], [beta], ["Phi"], ["beta"])


def parameter_vector(pieces: dict) -> np.ndarray:
    """The pieces of :func:`basis_pieces` flattened (column-major each), in their order."""
    return np.concatenate([np.asarray(v, float).ravel(order="F") for v in pieces.values()]) if pieces else np.zeros(0)


def symbolic_pieces(pieces: dict) -> tuple:
    """``(beta, {name: SX of the piece's shape})``: one SX vector for :func:`parameter_vector`'s entries."""
    beta = ca.SX.sym("beta", int(sum(np.size(v) for v in pieces.values())))
    out, k = {}, 0
    for name, v in pieces.items():
        r, c = (tuple(np.shape(v)) + (1, 1))[:2]
        out[name] = ca.reshape(beta[k:k + r * c], r, c)
        k += r * c
    return beta, out


def invariants_of(mesh: BodyMesh, pieces: dict, props: list, nq: int) -> dict:
    """The invariants from the basis ``pieces`` (:func:`basis_pieces`; DM constants or SX parameters)."""
    acc = {"m": 0, "S0": ca.SX.zeros(2), "St": ca.SX.zeros(2, nq), "I0": 0, "c1": ca.SX.zeros(nq),
           "c2": ca.SX.zeros(nq), "G": ca.SX.zeros(nq, nq), "Mt": ca.SX.zeros(nq, nq), "Jr": 0,
           "sr": ca.SX.zeros(nq), "Mr": ca.SX.zeros(nq, nq), "Kff": ca.SX.zeros(nq, nq)}
    for g, (group, p) in enumerate(groups(props)):
        # elements of equal properties (one design variable's) share one product per term: a small graph
        for key in A_TERMS:
            acc[key] = acc[key] + p["rhoA"] * _shaped(pieces[f"g{g}.{key}"], acc[key])
        for key in I_TERMS:
            acc[key] = acc[key] + p["rhoI"] * _shaped(pieces[f"g{g}.{key}"], acc[key])
        if _euler_bernoulli(p):
            acc["Kff"] = acc["Kff"] + p["EA"] * pieces[f"g{g}.KA"] + p["EI"] * pieces[f"g{g}.KB"]
            continue
        for k in group:
            L = mesh.elements[k][2]
            phi = 12.0 * p["EI"] * p["c_shear"] / L**2
            acc["Kff"] = acc["Kff"] + p["EA"] * pieces[f"e{k}.KA"] + p["EI"] / (1 + phi) * (
                pieces[f"e{k}.KB0"] + phi * pieces[f"e{k}.KB1"])
    for j, (i, m, J) in enumerate(mesh.masses):
        u0 = mesh.u0[i]
        acc["m"] += m
        acc["S0"] += m * ca.DM(u0)
        acc["I0"] += m * float(u0 @ u0)
        acc["Jr"] += J
        for key in ("St", "c1", "c2", "G", "Mt"):
            acc[key] = acc[key] + m * _shaped(pieces[f"pm{j}.{key}"], acc[key])
        for key in ("sr", "Mr"):
            acc[key] = acc[key] + J * _shaped(pieces[f"pm{j}.{key}"], acc[key])
    acc["I0"] = acc["I0"] + acc["Jr"]
    acc["Mff"] = acc["Mt"] + acc.pop("Mr")
    return acc


#: the invariants the forces read (:func:`casmbs.fem.ffr.forces_function`), in the order of the kernels'
#: input ``kappa`` (:func:`invariant_vector`); ``Jr`` is in ``I0`` and ``Mr`` in ``Mff``
KERNEL_TERMS = ("m", "S0", "St", "I0", "c1", "c2", "sr", "G", "Mt", "Mff", "Kff")


def invariant_shapes(nq: int) -> dict:
    """{term: (rows, columns)} of :data:`KERNEL_TERMS` for ``n_q`` elastic coordinates."""
    vec, mat = (nq, 1), (nq, nq)
    return {"m": (1, 1), "S0": (2, 1), "St": (2, nq), "I0": (1, 1), "c1": vec, "c2": vec, "sr": vec,
            "G": mat, "Mt": mat, "Mff": mat, "Kff": mat}


def invariant_vector(inv: dict, nq: int) -> ca.SX:
    """The invariants of :data:`KERNEL_TERMS` flattened (column-major each) into one SX vector: the numbers
    that are constant during a simulation (they depend on the design and the basis only)."""
    shapes = invariant_shapes(nq)
    out = []
    for key in KERNEL_TERMS:
        x = ca.SX(inv[key])
        if x.shape != shapes[key]:
            x = ca.reshape(x, *shapes[key])
        out.append(ca.vec(x))
    return ca.vertcat(*out)


def symbolic_invariants(nq: int) -> tuple:
    """``(kappa, {term: SX})``: one SX vector for :func:`invariant_vector`'s entries and the terms as its
    slices (the forces built on them hold no design or basis number)."""
    shapes = invariant_shapes(nq)
    kappa = ca.SX.sym("kappa", sum(r * c for r, c in shapes.values()))
    out, k = {}, 0
    for key, (r, c) in shapes.items():
        out[key] = ca.reshape(kappa[k:k + r * c], r, c)
        k += r * c
    for key in ("m", "I0"):
        out[key] = out[key][0, 0]
    return kappa, out


def _shaped(piece, like):
    """``piece`` with the shape of ``like`` (vectors stored (n,) or (n, 1))."""
    if isinstance(like, (int, float)):
        return piece if isinstance(piece, (int, float)) else piece[0, 0] if hasattr(piece, "shape") else piece
    return ca.reshape(piece, like.shape[0], like.shape[1])


def _euler_bernoulli(p: dict) -> bool:
    return isinstance(p["c_shear"], (int, float)) and p["c_shear"] == 0


def _reduced_stiffness(mesh: BodyMesh, Phi: np.ndarray, k: int, EA: float, EI: float, c_shear: float) -> np.ndarray:
    P = Phi[mesh.element_dofs(k), :]
    _, _, L, alpha = mesh.elements[k]
    return P.T @ unit_stiffness(float(L), float(alpha), EA, EI, c_shear) @ P


@functools.lru_cache(maxsize=4096)
def unit_stiffness(L: float, alpha: float, EA: float, EI: float, c_shear: float) -> np.ndarray:
    """The body-frame stiffness (6, 6) of an element of length ``L`` (m) at angle ``alpha`` (rad) for the unit
    values ``EA, EI, c_shear``, numeric and read-only: the basis parameters need it for every basis (the SX
    build and evaluation of :func:`element_stiffness` was a third of a basis recomputation on the robot)."""
    T = ca.DM(frame2d.transformation(alpha))
    Ke = np.asarray(ca.evalf(T.T @ frame2d.local_stiffness(EA, EI, c_shear, L) @ T), float)
    Ke.flags.writeable = False
    return Ke


def groups(props: list) -> list:
    """``[(element indices, props)]``: the elements whose property expressions are the same."""
    keys = ("EA", "EI", "c_shear", "rhoA", "rhoI")
    out = {}
    for k, p in enumerate(props):
        out.setdefault(tuple(str(p[key]) for key in keys), ([], p))[0].append(k)
    return list(out.values())


def _reduce(ints: dict, P: np.ndarray) -> dict:
    red = dict(ints)
    red["St"] = ints["St"] @ P
    for key in ("c1", "c2", "sr"):
        red[key] = P.T @ ints[key]
    for key in ("G", "Mt", "Mr"):
        red[key] = P.T @ ints[key] @ P
    return red


def full_matrices_expr(mesh: BodyMesh, props: list) -> tuple:
    """``(K, M)`` (n_dof, n_dof) of the whole body as CasADi expressions of ``props`` (SX entries)."""
    n = mesh.n_dof
    K, M = ca.SX.zeros(n, n), ca.SX.zeros(n, n)
    for k, p in enumerate(props):
        i = mesh.element_dofs(k)
        K[i, i] += element_stiffness(mesh, k, p)
        M[i, i] += element_mass(mesh, k, p)
    for i, m, J in mesh.masses:
        M[3 * i, 3 * i] += m
        M[3 * i + 1, 3 * i + 1] += m
        M[3 * i + 2, 3 * i + 2] += J
    return K, M
