"""The design filter outside the compiled kernels (:mod:`casmbs.dynamics.step_kernels`, "The design filter
outside the kernels"): where the kernels take the filtered design ``p = W d``, ``W`` is applied here before
(:func:`filtered_design`) and its transpose to the design gradients after (:func:`filter_transpose`), so that
the generated C does not depend on the filter.

A design mesh finer than the beams (:mod:`casmbs.design.subelements`: several design variables per beam, the
beam's section bound to one of them, its *slot*, whose row of ``W`` averages the others): the kernels take
the slots' values only, ``p = W[slots] d`` (rectangular, :func:`kernel_slots`), so that they are the ones of
the beams' own mesh whatever the number of design variables; the rest of the system must then see no design
variable. With every variable a slot (one variable per beam or per group of beams) nothing changes.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from .continuum_kernels import assembled_continua


def outside_filter(system):
    """``W`` (``scipy.sparse.csr_matrix``, n_design x n_design) of the model's design filter when the kernels
    take the filtered design ``p = W d`` (module docstring), else None: without a filter, or where something
    other than the beams' sections would see a filtered variable (FFR bodies, continua, other element groups,
    a ``residual_rest`` that depends on one). Cached on the system."""
    cached = getattr(system, "_outside_filter", False)
    if cached is not False:
        return cached
    W = getattr(system.model, "design_map", None)
    if W is not None and not (system.groups is None and system.element == "beam2d" and not system.n_param
                              and not system.n_kernel_param and not assembled_continua(system)
                              and system.residual_rest is not None and system.model.beams):
        W = None
    slots = None
    if W is not None:
        W = W.tocsr()
        unfiltered = np.array([W.indptr[i + 1] - W.indptr[i] == 1 and W.indices[W.indptr[i]] == i
                               and W.data[W.indptr[i]] == 1.0 for i in range(W.shape[0])])
        used = np.unique(np.asarray(system.residual_rest.sparsity_jac(4, 0).get_col(), dtype=int))
        if not np.all(unfiltered[used]):
            W = None
        else:
            slots = _section_slots(system.model)
            if slots.size < W.shape[0] and used.size == 0:
                W = W[slots]
            else:
                slots = None
    system._outside_filter, system._kernel_slots = W, slots
    return W


def _section_slots(model) -> np.ndarray:
    """The positions (sorted) of the design variables that some beam's section is bound to."""
    index = {name: i for i, name in enumerate(model.design_names)}
    bound = {v for b in model.beams for v in model.beam_parameters(b).values() if isinstance(v, str)}
    return np.array(sorted(index[v] for v in bound), dtype=int)


def kernel_slots(system):
    """The positions of the design variables whose values the kernels take (:func:`outside_filter`'s rows),
    where they are not all of them (a design mesh finer than the beams, module docstring); else None."""
    outside_filter(system)
    return getattr(system, "_kernel_slots", None)     # None also where a caller set _outside_filter itself


def kernel_filter_size(system) -> int:
    """Length of the kernels' design input where the filter goes outside: ``W``'s rows (the slots with a
    finer design mesh), else ``n_design``."""
    W = outside_filter(system)
    return system.n_design if W is None else W.shape[0]


def rest_design(system, p):
    """The design argument of ``System.residual_rest`` from the kernels' design input ``p``: ``p`` itself,
    or, where the kernels take the slots only (:func:`kernel_slots`; the rest then sees no design), zeros of
    the design's length (SX or MX like ``p``)."""
    if kernel_slots(system) is None:
        return p
    return type(p).zeros(system.n_design)


def _filter_dm(system) -> ca.DM:
    """:func:`outside_filter` as a sparse DM (cached on the system)."""
    cached = getattr(system, "_outside_filter_dm", None)
    if cached is None:
        W = outside_filter(system).tocsc()
        cached = ca.DM(ca.Sparsity(W.shape[0], W.shape[1], W.indptr.tolist(), W.indices.tolist()), W.data)
        system._outside_filter_dm = cached
    return cached


def filtered_design(system, d):
    """The kernels' design input: ``p = W d`` (:func:`outside_filter`), else ``d`` (numbers, DM, MX or SX)."""
    if outside_filter(system) is None:
        return d
    if isinstance(d, np.ndarray):
        W = outside_filter(system)
        return np.asarray(W @ d).reshape((W.shape[0],) + d.shape[1:])
    return ca.mtimes(_filter_dm(system), d)


def filter_transpose(system, g):
    """``W^T g`` (the chain rule of :func:`filtered_design`) of a derivative ``g`` (W's rows, k) in ``p``,
    else ``g`` (numbers, DM or MX)."""
    if outside_filter(system) is None:
        return g
    if isinstance(g, np.ndarray):
        W = outside_filter(system)
        return np.asarray(W.T @ g).reshape((W.shape[1],) + g.shape[1:])
    return ca.mtimes(_filter_dm(system).T, g)


def filter_map(system):
    """``dp/dd``: ``W`` as a sparse DM (:func:`outside_filter`), else None (the identity)."""
    return None if outside_filter(system) is None else _filter_dm(system)
