"""CasADi functions called on numpy arrays through :meth:`casadi.Function.buffer`, without ``DM`` conversions.

The gradient through the reduction (:mod:`casmbs.design.adjoint_ffr`) calls small functions on long vectors
(the bases' numbers, 10,723 at 40 design variables; the element blocks' 11,520 seeds per body): a ``DM`` from a
numpy array and back cost about 7x the evaluation itself there (0.8 ms against 0.1 ms for an SX function of 40
inputs and 11,520 outputs). A :class:`NumpyFunction` hands CasADi the arrays' memory instead.
"""
from __future__ import annotations

import casadi as ca
import numpy as np


class NumpyFunction:
    """``fn`` evaluated on numpy arrays: ``__call__(*args) -> tuple`` of new arrays (size1, size2) each, dense.

    Each input is taken as its dense column-major values (a numpy array or a ``DM`` of the input's size; a
    sparse input is not supported); each output is scattered from its nonzeros into a dense array (Fortran
    order, so ``.ravel(order="F")`` is CasADi's ``vec``). One buffer per instance: not for concurrent calls from
    several threads."""

    def __init__(self, fn: ca.Function):
        for i in range(fn.n_in()):
            if not fn.sparsity_in(i).is_dense():
                raise ValueError(f"{fn.name()}: input {fn.name_in(i)!r} is sparse; NumpyFunction takes dense inputs")
        self.fn = fn
        self._buffer, self._eval = fn.buffer()
        self._in_sizes = [fn.numel_in(i) for i in range(fn.n_in())]
        self._out = []
        for i in range(fn.n_out()):
            sp = fn.sparsity_out(i)
            self._out.append((sp.shape, None if sp.is_dense() else np.array(sp.find(), dtype=int), sp.nnz()))

    def __call__(self, *args) -> tuple:
        if len(args) != len(self._in_sizes):
            raise ValueError(f"{self.fn.name()}: {len(self._in_sizes)} inputs, got {len(args)}")
        keep = []
        for i, (a, size) in enumerate(zip(args, self._in_sizes)):
            v = np.ascontiguousarray(np.asarray(a, dtype=float).ravel(order="F"))
            if v.size != size:
                raise ValueError(f"{self.fn.name()}: input {self.fn.name_in(i)!r} needs {size} values, got {v.size}")
            keep.append(v)
            self._buffer.set_arg(i, memoryview(v))
        nzs = []
        for i, (_, _, nnz) in enumerate(self._out):
            nz = np.zeros(nnz)
            nzs.append(nz)
            self._buffer.set_res(i, memoryview(nz))
        self._eval()
        outs = []
        for (shape, find, _), nz in zip(self._out, nzs):
            if find is None:
                outs.append(nz.reshape(shape, order="F"))
            else:
                full = np.zeros(shape[0] * shape[1])
                full[find] = nz
                outs.append(full.reshape(shape, order="F"))
        return tuple(outs)
