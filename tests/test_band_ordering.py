"""The chord stepper's band ordering (casmbs/dynamics/chord_stepper.py) without scipy: the same reverse
Cuthill-McKee order as scipy's, and no scipy import on a simulator's build."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from casmbs.dynamics import chord_stepper

ROOT = Path(__file__).resolve().parents[1]


def _scipy_order(row, col, n):
    import scipy.sparse as sp          # a base dependency: the reference order, never skipped
    from scipy.sparse.csgraph import reverse_cuthill_mckee
    A = sp.csr_matrix((np.ones(len(row)), (row, col)), shape=(n, n))
    return reverse_cuthill_mckee(sp.csr_matrix(A + A.T), symmetric_mode=True)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_reverse_cuthill_mckee_is_scipys_order(seed):
    """Random unsymmetric patterns of 60 unknowns, with isolated nodes and several components (a band of
    20, a scattered block, 5 isolated nodes), some diagonal entries missing: scipy's order, entry for entry."""
    rng = np.random.default_rng(seed)
    n = 60
    band = [(i, j) for i in range(20) for j in range(20) if abs(i - j) <= 2 and rng.random() < 0.8]
    block = [(20 + a, 20 + b) for a, b in rng.integers(0, 35, size=(90, 2))]
    row, col = (np.array(x, dtype=np.int64) for x in zip(*(band + block)))
    perm = rng.permutation(n)          # the components' nodes spread over the indices
    row, col = perm[row], perm[col]
    assert np.array_equal(chord_stepper.reverse_cuthill_mckee(row, col, n), _scipy_order(row, col, n))


def test_band_ordering_on_the_robot_pattern_equals_scipys(robot):
    """The planar robot's step Jacobian (24 unknowns, above REORDER_MIN): scipy's order and bandwidths 7."""
    from casmbs.dynamics import genalpha, step_kernels
    from casmbs.fem.assembly import assemble
    pb = robot.build(**robot.SMALL)
    sp = step_kernels.step_kernels(assemble(pb.model), genalpha.parameters(pb.rho_inf))[1].sparsity_out(0)
    n = sp.size1()
    colind, row = np.array(sp.colind()), np.array(sp.row())
    col = np.repeat(np.arange(n), np.diff(colind))
    assert n >= chord_stepper.REORDER_MIN
    assert np.array_equal(chord_stepper.reverse_cuthill_mckee(row, col, n), _scipy_order(row, col, n))
    pos, bl, bu = chord_stepper.band_ordering(colind, row, n)
    assert (bl, bu) == (7, 7) and sorted(pos) == list(range(n))


def test_band_ordering_does_not_import_scipy():
    """The ordering of a planar simulator's build needs no scipy (its import was most of the build's CPU)."""
    code = ("import sys; import numpy as np; from casmbs.dynamics import chord_stepper, simulate; "
            "n = 30; r = np.r_[np.arange(n), np.arange(n - 1)]; c = np.r_[np.arange(n), np.arange(1, n)]; "
            "colind = np.searchsorted(c[np.argsort(c, kind='stable')], np.arange(n + 1)); "
            "print(chord_stepper.band_ordering(colind, r[np.argsort(c, kind='stable')], n)[1:], "
            "sorted(m for m in sys.modules if m.split('.')[0] == 'scipy'))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True,
                         env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}).stdout.split("[", 1)
    assert out[0].strip() in ("(1, 0)", "(0, 1)") and out[1].strip() == "]", out   # a path: bandwidth 1
