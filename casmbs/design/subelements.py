r"""A design mesh finer than the analysis mesh: ``K`` design elements on every beam element (no mechanics).

A member of length ``L`` (m) carries ``n`` beam elements (the analysis mesh, length ``l = L / n``) and
``n K`` design elements of length ``l / K`` (the design mesh), design element ``i`` with its centre at
``s_i = (i + 1/2) l / K`` from the root; element ``e``'s design elements are ``i = K e, ..., K e + K - 1``.
The design field ``x`` (a diameter or a wall, m) is piecewise constant on the design mesh and filtered
there by the hat filter of radius ``r`` (:mod:`casmbs.design.filters`, ``x_phys = W x``, Bruns and
Tortorelli 2001). Beam element ``e`` takes the section of the means of its design elements' filtered
values (a linear map, ``C = S W``)::

    p_e = (1/K) sum_{i in e} (W x)_i = sum_j C_ej x_j,      C_ej = (1/K) sum_{i in e} W_ij

for each of the diameter and the wall apart, so that the beam's tube is ``(d_e, t_e) = (p_e^d, p_e^t)``
and its properties are the tube's (``A = pi t (d - t)``, ``I = pi/64 (d^4 - (d - 2t)^4)``).

Why the mean of the design values and not the mean of A and I. ``C`` is constant, so the beams see a
linear image of the design: the kernels keep taking one diameter and one wall per beam (the analysis
mesh's, :mod:`casmbs.dynamics.kernel_filter`), the chain rule is ``dF/dx = C^T dF/dp`` and no compiled
kernel changes with ``K``. Averaging A and I instead (the element mass exactly the sum of the design
elements' ``rho A_i l / K``; the bending stiffness as the harmonic mean of ``I_i``, exact for a constant
moment, the design elements being springs in series) makes ``p`` a nonlinear function of ``x`` whose
Jacobian changes with the design, and it would need an equivalent tube per beam (one ``(A, I)`` pair
carries both the stiffness and the inertia). The price of the linear mean is second order in the spread
of the filtered values within one beam element: with ``A`` quadratic in ``(d, t)``::

    (1/K) sum_{i in e} A_i - A(d_e, t_e) = pi (cov_e(t, d) - var_e(t))

(covariance and variance over the element's design elements), and the filter bounds that spread: ``W x``
changes by at most ``(max x - min x) l / r`` over one beam element. :func:`subelement_mass_gap` measures
the relative difference of the element-wise mass to the sum over the design elements at a design.

``C`` is built without ``W`` (at ``K = 10``, ``r = 0.05 m`` on the robot's 0.6 m link at 500 beams, ``W``
would hold about 833 nonzeros a row, 4.2 M a member; ``C`` holds 403 k): :func:`subelement_map` sums,
for each of the ``K`` positions in an element, the hat rows of those design elements, in
O(n K x the design elements per radius) time and memory. ``K = 1`` is ``W`` itself.

MMA's filtered approximations (:mod:`casmbs.optim.mma_mapped`) need a square invertible map through which
every function sees ``x``: the beams' rows ``C`` at the slots (``i = K e``) and, at the other design
elements, :func:`within_beam_rows`, the departure of ``x`` from the line through the slots' values::

    q_e = (C x)_e,    q_i = x_i - ((1 - theta_i) x_Ke + theta_i x_K(e+1)),  theta_i = (i - K e) / K

No function depends on the ``q_i``: their sensitivities are zero (to round-off) and each subproblem keeps them
where they are (their approximations are symmetric about the iterate) unless the move box in ``x`` pushes
them. So from a start linear on each beam (a uniform one) the design is drawn towards the piecewise-linear
field through the slots. With identity rows there instead (``q_i = x_i``, the former map) the same
mechanism holds the other design elements near the start while the slots move: the comb of period ``K``
of the 20,000-variable run (the slots 44.0 mm on average, the others 40.1 mm, after 15 iterations). It
is not a cure: the problem does not determine the ``n (K - 1)`` directions off the slots, and where the
move box or the bounds are active they move them (docs/large-scale.md, "20,000 variables"). The fine
filter ``W`` itself as the map (``q = W x``: a beam's ``K`` values the same sensitivity) was tried and is
worse: a staircase ``W x`` whose ``x = W^-1 q`` rings, and 75 MMA iterations instead of 14 on the SMALL robot.

The evaluation in the beams' own variables (:class:`SectionSpace`). The beams see ``x`` only through
``p = C x`` (every beam its slot's row), so every response is ``F(x) = F_b(C x)`` with ``F_b`` the problem of
the analysis mesh with one variable per beam section and no map (its *section problem*), and::

    dF/dx = (dF_b/dp)(C x) C                    (rows: the constraint values; C sparse, applied once)

The mass is of the beams' mean sections too (``m(x) = m_b(C x)``, above), so it chains the same way: it
does not depend on the design elements' own sections but through the means. The nested method
(:mod:`casmbs.methods.nested_model`) simulates and differentiates the section problem, whose system holds
no map (its kernels and its stress measure the coarse problem's, compiled once for both), instead of a
system whose stress measure, mass and static start hold ``C`` (175 design values per beam at K = 10,
R = 0.01 m, evaluated in CasADi's virtual machine at every instant).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError


def _check(name: str, n: int, K: int, length: float, radius: float) -> None:
    where = f"design mesh of member {name!r}"
    for key, val in (("beam elements", n), ("design elements per beam element", K)):
        if isinstance(val, bool) or not (isinstance(val, (int, np.integer)) and val >= 1):
            raise InputError(f"{where}: {key} must be an integer >= 1, got {val!r}")
    if not (isinstance(length, (int, float)) and np.isfinite(length) and length > 0):
        raise InputError(f"{where}: member length must be > 0 m, got {length!r}")
    if isinstance(radius, bool) or not (isinstance(radius, (int, float)) and np.isfinite(radius)
                                        and 0 <= radius <= length):
        raise InputError(f"{where}: filter radius must lie in [0, {length:g}] m (the member length), got {radius!r}")


def _hat_rows(s_rows: np.ndarray, s: np.ndarray, h: float, r: float):
    """The rows of the hat filter ``W`` (:mod:`casmbs.design.filters`) at the design elements whose centres
    are ``s_rows``, over the design elements of centres ``s`` (equal lengths ``h``): (rows, cols, weights)."""
    lo, hi = np.searchsorted(s, s_rows - r, side="right"), np.searchsorted(s, s_rows + r, side="left")
    counts = hi - lo
    rows = np.repeat(np.arange(s_rows.size), counts)
    starts = np.repeat(lo - np.concatenate([[0], np.cumsum(counts)[:-1]]), counts)
    cols = starts + np.arange(rows.size)
    gap = r - np.abs(s_rows[rows] - s[cols])
    # as in ArcFilter.matrix: an element at the radius (to round-off) has weight 0
    w = np.where(gap > 1e-12 * r, gap, 0.0) * h
    sums = np.bincount(rows, weights=w, minlength=s_rows.size)
    return rows, cols, w / sums[rows]


def subelement_map(name: str, n: int, K: int, length: float, radius: float):
    """``C`` (n, n K), ``scipy.sparse.csr_matrix``: beam element ``e``'s section value from the member's ``n K``
    design values (module docstring: ``C = S W``, ``W`` the hat filter of ``radius`` (m) on the design mesh,
    ``S`` the mean over each beam element's ``K`` design elements). Rows sum to 1 and are >= 0, so a design
    in its box gives sections in the same box. ``name`` (the member's) words the errors."""
    import scipy.sparse as sp          # lazy: scipy's import is a third of the CLI's start-up
    _check(name, n, K, length, radius)
    h = float(length) / (n * K)
    s = (np.arange(n * K) + 0.5) * h
    if radius <= h:                    # the filter is the identity at or below the spacing (filters.py)
        rows = np.repeat(np.arange(n), K)
        return sp.csr_matrix((np.full(n * K, 1.0 / K), (rows, np.arange(n * K))), shape=(n, n * K))
    C = sp.csr_matrix((n, n * K))
    for k in range(K):
        rows, cols, w = _hat_rows(s[k::K], s, h, float(radius))
        C = C + sp.csr_matrix((w / K, (rows, cols)), shape=(n, n * K))
    return sp.csr_matrix(C)


def subelement_mass_gap(d, t, n: int, K: int) -> float:
    """Relative difference ``(sum_e A(d_e, t_e) - sum_i A_i / K) / (sum_i A_i / K)`` of the element-wise tube
    area (the mass the beams carry, equal lengths) and the design elements' own, ``A = pi t (d - t)``, at the
    filtered design values ``d``, ``t`` (m, ``n K`` each, one member, from the root)."""
    d, t = np.asarray(d, dtype=float).reshape(n, K), np.asarray(t, dtype=float).reshape(n, K)
    fine = np.pi * t * (d - t)
    de, te = d.mean(axis=1), t.mean(axis=1)
    return float((np.sum(np.pi * te * (de - te)) - fine.mean(axis=1).sum()) / fine.mean(axis=1).sum())


def within_beam_rows(n: int, K: int):
    """The ``n (K - 1)`` rows (``scipy.sparse.csr_matrix``, (n (K - 1), n K)) of the design's departure, at each
    design element but the slots (``i = K e``), from the line through the slots' values (module docstring):
    ``x_i - ((1 - theta) x_Ke + theta x_K(e+1))``, ``theta = (i - K e) / K``; on the last beam, with no slot
    after it, ``x_i - x_Ke``. With the beams' rows ``C`` at the slots they complete a square map of which no
    function sees these rows."""
    import scipy.sparse as sp
    e, j = np.divmod(np.flatnonzero(np.arange(n * K) % K), K)     # beam and position of each non-slot element
    theta = np.where(e < n - 1, j / K, 0.0)
    r = np.arange(e.size)
    rows = np.concatenate([r, r, r])
    cols = np.concatenate([K * e + j, K * e, np.minimum(K * (e + 1), n * K - 1)])
    vals = np.concatenate([np.ones(e.size), theta - 1.0, -theta])
    M = sp.csr_matrix((vals, (rows, cols)), shape=(e.size, n * K))
    M.eliminate_zeros()                                  # the last beam's theta = 0 entries
    return M


@dataclass(frozen=True)
class MemberDesignMesh:
    """A design mesh finer than the member's beams (:mod:`casmbs.design.subelements`): the design variables
    ``variables`` (names, the member's design elements from its root) and, per beam element, the variable its
    section is bound to (``slots``, one per row of ``matrix``); the sections see ``matrix @ x`` at the slots
    (``matrix`` (len(slots), len(variables)), ``scipy.sparse``: the mean over each beam's design elements of
    the filtered values), the other variables only through it."""

    variables: tuple
    slots: tuple
    matrix: object
    name: str = ""

    def blocks(self, index: dict) -> tuple:
        """(rows, cols, values) of this map in the problem's design vector (``index``: name -> position)."""
        B = self.matrix.tocoo()
        rows, cols = np.array([index[v] for v in self.slots]), np.array([index[v] for v in self.variables])
        return rows[B.row], cols[B.col], B.data

    def approximation_blocks(self, index: dict) -> tuple:
        """(rows, cols, values) of the square map for MMA's approximations (:meth:`DesignProblem.filter_matrix`):
        :meth:`blocks` at the slots and, at the other variables, their departure from the line through the
        slots' values (:func:`casmbs.design.subelements.within_beam_rows`)."""
        n, K = len(self.slots), len(self.variables) // len(self.slots)
        idx = np.array([index[v] for v in self.variables])
        N = within_beam_rows(n, K).tocoo()
        others = np.flatnonzero(np.arange(n * K) % K)          # the member's positions but the slots'
        r, c, v = self.blocks(index)
        return (np.concatenate([r, idx[others[N.row]]]), np.concatenate([c, idx[N.col]]),
                np.concatenate([v, N.data]))


@dataclass(frozen=True)
class SectionSpace:
    """The section problem ``problem`` (a DesignProblem of the same beams, one variable per beam section, no
    design map; module docstring) and the map ``matrix`` (``scipy.sparse.csr_matrix``, (n_sections,
    n_design)) from the design (SI, the fine problem's order) to its variables: ``p = C x``."""

    problem: object
    matrix: object

    def sections(self, design) -> np.ndarray:
        """``p = C x`` (m, the section problem's order) of a design ``x`` (m)."""
        return np.asarray(self.matrix @ np.asarray(design, dtype=float)).ravel()

    def pull_back(self, J) -> np.ndarray:
        """``J C`` (k, n_design): derivatives in the sections ``J`` (k, n_sections) as derivatives in the design."""
        J = np.atleast_2d(np.asarray(J, dtype=float))
        return np.asarray(self.matrix.T @ J.T).T

    def casadi_map(self):
        """``C`` as a sparse ``casadi.DM`` (for a symbolic ``p = C x``)."""
        import casadi as ca
        M = self.matrix.tocsc()
        return ca.DM(ca.Sparsity(M.shape[0], M.shape[1], M.indptr.tolist(), M.indices.tolist()), M.data)


def section_space(problem, sections) -> SectionSpace:
    """The :class:`SectionSpace` of ``problem`` (a DesignProblem with a design mesh finer than its beams) and
    its section problem ``sections``: the same beams in the same order, no filter, and every beam's section
    parameter bound to a variable of ``sections`` where ``problem`` binds it to one of its slots (the same
    constant elsewhere), the same nodes and dofs. ``C``'s row of section variable ``j`` is
    ``problem.section_map()``'s row of the slot it stands for. A mismatch is an InputError naming the beam and
    the parameter. The rest of the model (joints, drives, loads, masses) and the formulations must be the
    problem's too: the problem file builds both from the same options (not compared here)."""
    where = f"section problem of {problem.name!r}"
    if sections.filters or getattr(sections.model, "design_map", None) is not None:
        raise InputError(f"{where}: it must have no design filter (its variables are the beams' sections), "
                         f"got {len(sections.filters)} filter(s)")
    fine_beams, coarse_beams = list(problem.model.beams), list(sections.model.beams)
    if [b.name for b in fine_beams] != [b.name for b in coarse_beams]:
        raise InputError(f"{where}: its beams must be the problem's, in order ({len(coarse_beams)} beams against "
                         f"{len(fine_beams)}, first {coarse_beams[0].name if coarse_beams else None!r} against "
                         f"{fine_beams[0].name if fine_beams else None!r})")
    if list(sections.model.nodes) != list(problem.model.nodes) or sections.model.n_dof != problem.model.n_dof:
        raise InputError(f"{where}: its nodes must be the problem's ({len(sections.model.nodes)} nodes, "
                         f"{sections.model.n_dof} dofs against {len(problem.model.nodes)}, {problem.model.n_dof})")
    fine_index = {n: i for i, n in enumerate(problem.design_names)}
    coarse_index = {n: i for i, n in enumerate(sections.design_names)}
    slot_of = {}
    for bf, bc in zip(fine_beams, coarse_beams):
        pf, pc = problem.model.beam_parameters(bf), sections.model.beam_parameters(bc)
        for key in pf:
            a, b = pf[key], pc.get(key)
            if isinstance(a, str) != isinstance(b, str) or (not isinstance(a, str) and a != b):
                raise InputError(f"{where}: beam {bf.name!r} parameter {key!r}: bound to {b!r} there, {a!r} here")
            if isinstance(a, str):
                j, i = coarse_index[b], fine_index[a]
                if slot_of.setdefault(j, i) != i:
                    raise InputError(f"{where}: variable {b!r} stands for two variables here, "
                                     f"{problem.design_names[slot_of[j]]!r} and {a!r} (beam {bf.name!r})")
    unbound = [n for n, j in coarse_index.items() if j not in slot_of]
    if unbound:
        raise InputError(f"{where}: variable {unbound[0]!r} sizes no beam ({len(unbound)} such)")
    M = problem.section_map()
    if M is None:
        raise InputError(f"{where}: the problem has no design map, so it needs no section problem")
    rows = np.array([slot_of[j] for j in range(len(coarse_index))])
    return SectionSpace(sections, M.tocsr()[rows])
