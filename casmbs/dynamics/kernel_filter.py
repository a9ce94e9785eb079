"""The design filter outside the compiled kernels (:mod:`casmbs.dynamics.step_kernels`, "The design filter
outside the kernels"): where the kernels take the filtered design ``p = W d``, ``W`` is applied here before
(:func:`filtered_design`) and its transpose to the design gradients after (:func:`filter_transpose`), so that
the generated C does not depend on the filter.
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
    if W is not None:
        W = W.tocsr()
        unfiltered = np.array([W.indptr[i + 1] - W.indptr[i] == 1 and W.indices[W.indptr[i]] == i
                               and W.data[W.indptr[i]] == 1.0 for i in range(W.shape[0])])
        used = np.unique(np.asarray(system.residual_rest.sparsity_jac(4, 0).get_col(), dtype=int))
        if not np.all(unfiltered[used]):
            W = None
    system._outside_filter = W
    return W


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
        return np.asarray(outside_filter(system) @ d).reshape(d.shape)
    return ca.mtimes(_filter_dm(system), d)


def filter_transpose(system, g):
    """``W^T g`` (the chain rule of :func:`filtered_design`) of a derivative ``g`` (n_design, k) in ``p``,
    else ``g`` (numbers, DM or MX)."""
    if outside_filter(system) is None:
        return g
    if isinstance(g, np.ndarray):
        return np.asarray(outside_filter(system).T @ g).reshape(g.shape)
    return ca.mtimes(_filter_dm(system).T, g)


def filter_map(system):
    """``dp/dd``: ``W`` as a sparse DM (:func:`outside_filter`), else None (the identity)."""
    return None if outside_filter(system) is None else _filter_dm(system)
