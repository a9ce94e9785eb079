"""problems/luffing_boom.py: a boom lifted by a distance-joint cylinder, against Exudyn; its mesh; nested.

Exudyn (scripts/exudyn_boom.py, ANCF cable elements, the cylinder as a user-function constraint) on the
full horizon, measured with ``python scripts/exudyn_boom.py --n-sub 1,2,4,8``: max tip deviation at
80/80 mm casmbs 4.67344 / 4.67161 / 4.67103 / 4.67088 mm, Exudyn 4.66976 / 4.67012 / 4.67029 /
4.67037 mm (n_sub = 1, 2, 4, 8; 0.079 / 0.032 / 0.016 / 0.011 %); at 60/40 mm 18.0276 / 18.0201 /
18.0178 / 18.0172 against 18.0048 / 18.0164 / 18.0166 / 18.0167 mm (0.127 % at n_sub = 1, 0.021 % at 2).
The tests below run the first 0.3 s (the maximum is at 0.15 s).
"""
from __future__ import annotations

import sys

import numpy as np
import pytest

from conftest import ROOT
from casmbs.design.problem import load_problem_module
from casmbs.design.responses import constraint_values, simulator_for
from casmbs.errors import InputError

BOOM = load_problem_module(str(ROOT / "problems" / "luffing_boom.py"))
SHORT = {"t_end": 0.3}


def _max(design, **sets):
    problem = BOOM.build(**{**SHORT, **sets})
    _, vals = constraint_values(problem, "tip", simulator_for(problem, "tip").run(np.asarray(design)))
    return float(np.max(vals))


def test_mesh_convergence_justifies_n_sub_2():
    """About second order in the element size (fitted slope -1.82 at 60/40 mm over 0.3 s: 18.0276, 18.0201,
    18.0178, 18.0172 mm for n_sub = 1, 2, 4, 8); n_sub = 2 within 0.016 % of n_sub = 8 (n_sub = 1: 0.057 %)."""
    m = np.array([_max([0.06, 0.04], n_sub=n) for n in (1, 2, 4, 8)])
    diffs = np.abs(np.diff(m))
    slope = np.polyfit(np.log([1, 2, 4]), np.log(diffs), 1)[0]
    assert -2.3 < slope < -1.6
    assert abs(m[1] / m[3] - 1) < 3e-4
    assert abs(m[0] / m[3] - 1) > 3 * abs(m[1] / m[3] - 1)


def test_against_exudyn():
    pytest.importorskip("exudyn", reason="the independent Exudyn model needs the test or bench extra (exudyn)")
    sys.path.insert(0, str(ROOT / "scripts"))
    import exudyn_boom as ex

    for design in ([0.08, 0.08], [0.06, 0.04]):
        r = ex.simulate_exudyn(design, n_sub=2, **SHORT)
        c = ex.casmbs_run(design, n_sub=2, **SHORT)
        assert r["cylinder_error_max"] < 1e-10                        # the drive is held exactly
        assert np.asarray(c["instants"]) == pytest.approx(r["instants"])
        assert c["max"] == pytest.approx(float(r["measure"].max()), rel=1e-3)
        assert np.abs(c["measure"] - r["measure"]).max() < 2e-3 * float(r["measure"].max())


def test_bad_options_are_named():
    with pytest.raises(InputError, match="option 'r_cyl': 0.9 m must be a node of the boom"):
        BOOM.build(r_cyl=0.9)
    with pytest.raises(InputError, match="option 'h0'"):
        BOOM.build(h0=0.5)
