"""The FFR robot (problems/robot_ffr.py) against Exudyn's ObjectFFRFreducedOrder (scripts/exudyn_robot_ffr.py).

The links' own linear FE data (M, K, the Craig-Bampton basis) are exported; Exudyn integrates them with its
own FFRF invariants, quadratic-velocity terms, gravity, joints, statics and generalized-alpha. Short
horizon (0.2 s, h = 2 ms, 2 modes per link, n_sub 2: the SMALL variant), at the Table 1 EQSL design.

Measured (``python scripts/exudyn_robot_ffr.py --modes 2 --n-sub 2 --h 2e-3 --t-end 0.2``): the Eq. (22) and
(23) histories differ by 3.56e-6 and 3.76e-6 of their maxima; the same at h = 1e-3 and 5e-4 (3.6e-6: not
the integrators) and for a = 1 mm or 10 cm (the point offset drops out); 8.98e-7 at n_sub 4 and 2.32e-7 at
n_sub 8, second order in the element length: the difference of formulation in the terms quadratic in the
deformation (Exudyn rotates nodal displacements, casmbs the displacement field). Full horizons, h = 5e-4,
n_sub 4 (the docs/ffr.md table): 3.2e-6 (Eq. 22, Table 1 design), 2.1e-6 (Eq. 23, Table 2 design).
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

import exudyn_robot_ffr as ex  # noqa: E402  (imports without exudyn)

DESIGN = ex.DESIGNS["T1 EQSL"]   # mm
SHORT = {"h": 2e-3, "t_end": 0.2}
#: 2.7x the measured 3.76e-6 at n_sub 2 (the O(le^2) difference of formulation, module docstring); a 1 %
#: stiffer export is 2.9e-3 off (test_check_resolves_a_stiffness_error), three decades above
TOL = 1e-5


def _exudyn():
    pytest.importorskip("exudyn", reason="the independent Exudyn model needs the test or bench extra (exudyn)")


@pytest.fixture(scope="module")
def small():
    """The SMALL FFR robot with its casmbs histories."""
    problem = ex.ffr_problem(DESIGN, 2, n_sub=2, **SHORT)
    return problem, ex.casmbs_histories(problem, DESIGN)


def test_export_keeps_the_reduced_body(small):
    """The point-pair export reproduces casmbs's reduced mass and stiffness and the rigid invariants."""
    from casmbs.fem import ffr, modal_reduction

    problem, _ = small
    d = np.asarray(DESIGN) * 1e-3
    for body in problem.model.ffr_bodies:
        data = ex.link_export(problem.model, body, d)
        props = [{k: float(v) for k, v in p.items()} for p in problem.model.ffr_props(body, d)]
        mesh = ffr.body_mesh(body)
        K, M = modal_reduction.full_matrices(mesh, props)
        Phi = ffr.reduce(body, props).Phi
        Psi, Mp, Kp = data["Psi"], data["M"], data["K"]
        scale = np.abs(Phi.T @ M @ Phi).max()
        assert np.abs(Psi.T @ Mp @ Psi - Phi.T @ M @ Phi).max() < 1e-12 * scale
        assert np.abs(Psi.T @ Kp @ Psi - Phi.T @ K @ Phi).max() < 1e-12 * np.abs(Phi.T @ K @ Phi).max()
        n = len(mesh.node_names)
        translation = np.kron(np.ones(2 * n), np.eye(3)).T       # Exudyn's Phi_t
        np.testing.assert_allclose(translation.T @ Mp @ translation, data["mass"] * np.eye(3), rtol=0,
                                   atol=1e-12 * data["mass"])
        inv = modal_reduction.invariants(mesh, ffr.reduce(body, props), props)
        # a unit rotation about z as point displacements e_z x X_p: its kinetic energy is casmbs's I0
        pts = data["points"]
        rot = np.column_stack([-pts[:, 1], pts[:, 0], np.zeros(len(pts))]).ravel()
        assert rot @ Mp @ rot == pytest.approx(float(inv["I0"]), rel=1e-12)


def test_point_map_is_a_left_inverse():
    T, L = ex.point_map(3, 0.02)
    np.testing.assert_allclose(L @ T, np.eye(9), atol=1e-14)


def test_ffrf_matches_the_casmbs_ffr_robot(small):
    _exudyn()
    problem, c = small
    e = ex.exudyn_for(problem, DESIGN, SHORT["t_end"])
    assert np.abs(e["t"] - c["t"]).max() < 1e-12
    assert e["rotation_error_max"] < 1e-9                     # the prescribed frame angles are kept
    for form in ("eq22", "eq23"):
        assert ex.rel_diff(e[form], c[form], c[form]) < TOL, form
    assert abs(e["eq22"][0] - c["eq22"][0]) < 1e-6 * c["eq22"][0]   # the static sag: 3.03e-4 m both


def test_difference_is_second_order_in_the_element_length(small):
    """What is left (3.6e-6 at n_sub 2) is the formulation's O(le^2) difference in the terms quadratic in the
    deformation, not an error of either code: halving the elements divides it by 3.96 (measured; 8.98e-7)."""
    _exudyn()
    problem, c = small
    fine = ex.ffr_problem(DESIGN, 2, n_sub=4, **SHORT)
    c4 = ex.casmbs_histories(fine, DESIGN)
    e2 = ex.exudyn_for(problem, DESIGN, SHORT["t_end"])
    e4 = ex.exudyn_for(fine, DESIGN, SHORT["t_end"])
    ratio = ex.rel_diff(e2["eq22"], c["eq22"], c["eq22"]) / ex.rel_diff(e4["eq22"], c4["eq22"], c4["eq22"])
    assert 3.0 < ratio < 5.0


def test_check_resolves_a_stiffness_error(small):
    """The tolerance is meaningful: a 1 % stiffer Exudyn body is far outside it."""
    _exudyn()
    problem, c = small
    d = np.asarray(DESIGN) * 1e-3
    links = [ex.link_export(problem.model, b, d) for b in problem.model.ffr_bodies]
    for data in links:
        data["K"] = 1.01 * data["K"]
    e = ex.simulate_exudyn_ffr(links, problem.h, SHORT["t_end"], problem.rho_inf)
    assert ex.rel_diff(e["eq22"], c["eq22"], c["eq22"]) > 100 * TOL


def test_exudyn_craig_bampton_matches_casmbs_reduction(small):
    """Exudyn's own Craig-Bampton modes of the exported mesh (route (a)): the fixed-interface eigenvalues
    (measured 2.3e-13 of the largest, link 2) and the span (casmbs's basis outside Exudyn's: 1.7e-14), both
    asserted at 1e-10 (ARPACK at machine precision; a complement mode among the kept ones, as with too soft a
    complement stiffness, gave 0.59); the robot run with Exudyn's modes 3.48e-6 off (the 3.56e-6 of the
    formulation, module docstring, less the stretch's mass of exudyn_basis)."""
    _exudyn()
    problem, c = small
    e = ex.exudyn_for(problem, DESIGN, SHORT["t_end"], basis="exudyn")
    assert len(e["reduction"]) == 2
    for check in e["reduction"]:
        assert check["eigenvalues"] < 1e-10 and check["span"] < 1e-10, check
    for form in ("eq22", "eq23"):
        assert ex.rel_diff(e[form], c[form], c[form]) < TOL, form


def test_bad_design_is_named():
    with pytest.raises(ValueError, match="design"):
        ex.compare([45.0, 32.0, 38.0], [2])
    with pytest.raises(ValueError, match="modes"):
        ex.compare(DESIGN, [-1])


def test_bad_basis_is_named(small):
    with pytest.raises(ValueError, match="basis"):
        ex.exudyn_for(small[0], DESIGN, SHORT["t_end"], basis="ansys")
