"""Bauchau's spatial four-bar (problems/spatial_four_bar.py, TACS's specification).

* the tilted rigid linkage is locked (no rigid motion past t = 0), the flexible model's joints have full rank,
  and the rigid twin (RSUR) moves as the closed-form parallelogram, through its change point;
* the SMALL response (the coupler midpoint's out-of-plane deviation) against the Exudyn model of the same
  specification (``REFERENCE``);
* the per-link KS aggregate bounds each link's largest stress ratio from above, within ln(m) / rho;
* mesh convergence of the midpoint deviation at n_el = 1, 2, 4, 8 (slow) and bad input.
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from conftest import ROOT
from casmbs.design.problem import load_problem_module, parse_overrides
from casmbs.design.responses import output_histories, simulator_for
from casmbs.design.stress3d import stress_ratios3d
from casmbs.dynamics.rigid import solve_rigid
from casmbs.dynamics.simulate import uniform_grid
from casmbs.errors import InputError, StepConvergenceError
from casmbs.fem.assembly import assemble


@pytest.fixture(scope="module")
def fb():
    return load_problem_module(str(ROOT / "problems" / "spatial_four_bar.py"))


def _params(fb, **kw):
    return parse_overrides(fb.PARAMS, {**fb.SMALL, **kw})


def test_tilted_rigid_linkage_is_locked_and_its_flexible_model_is_not(fb):
    p = _params(fb)
    model, _ = fb.flexible_model(p)
    model.validate()                      # full-rank joints (each couples its own nodes)
    with pytest.raises(StepConvergenceError, match="t = 0.02 s"):
        solve_rigid(model, uniform_grid(0.02, 0.04))
    # untilted, the same rigid linkage moves (the planar parallelogram, three redundant rows)
    flat, _ = fb.flexible_model(_params(fb, tilt_deg=0.0))
    rigid = solve_rigid(flat, uniform_grid(0.02, 0.04))
    assert np.abs(rigid.position("BC_1") - fb.rigid_points(rigid.t, p)["M"]).max() < 1e-12


def test_rigid_twin_is_the_parallelogram_through_its_change_point(fb):
    p = _params(fb, t_end=4.0, h=0.05)
    rigid = solve_rigid(fb.rigid_twin(p), uniform_grid(0.05, 4.0))
    closed = fb.rigid_points(rigid.t, p)
    assert abs(float(fb.crank_angle(p)(3.1)) + math.pi / 2) < 0.02        # the flat configuration near 3.1 s
    for key, node in (("B", "BC_0"), ("M", "BC_1"), ("C", "BC_2")):
        assert np.abs(rigid.position(node) - closed[key]).max() < 1e-12   # measured 2.4e-14 m over 12 s


def test_small_response_matches_exudyn(fb):
    pb = fb.build(**fb.SMALL)
    traj = simulator_for(pb, "midpoint").run(pb.design0)
    dz = output_histories(pb, traj)["dz_mid"]
    ref = fb.REFERENCE["small_dz_mid_m"]
    tol = fb.REFERENCE["tolerance_rel"]
    for t, value in ref.items():
        k = int(np.argmin(np.abs(traj.t - t)))
        assert abs(dz[k] - value) <= tol * abs(value), (t, dz[k], value)


def test_link_ks_bounds_each_links_largest_stress(fb):
    pb = fb.build(**fb.SMALL)
    system = assemble(pb.model)
    rng = np.random.default_rng(3)
    q = system.q_ref + 2e-4 * rng.standard_normal(system.n_dof)
    d = pb.design0
    ratios = np.asarray(stress_ratios3d(system, pb.params["allowable"])(q, 0.0, d)).ravel()
    qs, ts, ds = ca.SX.sym("q", system.n_dof), ca.SX.sym("t"), ca.SX.sym("d", 3)

    def measure(name):
        f = ca.Function(name, [qs, ts, ds], [pb.formulation(name).measure(qs, ts, ds)])
        return np.asarray(f(q, 0.0, d)).ravel()

    ks = measure("ks_stress")
    link_ks = pb.formulation("ks_stress").measure
    rho = pb.params["ks_rho"]
    for agg, rows in zip(ks, link_ks.rows):
        true = ratios[rows].max()
        assert true <= agg <= true + math.log(len(rows)) / rho
    np.testing.assert_allclose(measure("midpoint_ks_stress")[1:], ks, rtol=1e-14)


@pytest.mark.parametrize("key, value, match", [
    ("tilt_deg", 60.0, "tilt_deg"), ("l_follower", 0.1, "parallelogram"), ("w3", 0.05, "w3"),
    ("omega", 0.0, "omega"), ("n_el", 0, "n_el"), ("run_up", -1.0, "run_up")])
def test_bad_input_names_the_option(fb, key, value, match):
    with pytest.raises(InputError, match=match):
        fb.build(**{key: value})


@pytest.mark.slow
def test_mesh_convergence_of_the_midpoint_deviation(fb):
    """n_el = 1, 2, 4, 8 at h = 0.02 s over 1 s: the successive differences of the midpoint's dz fall."""
    values = []
    for n in (1, 2, 4, 8):
        pb = fb.build(**{**fb.SMALL, "n_el": n})
        traj = simulator_for(pb, "midpoint").run(pb.design0)
        values.append(output_histories(pb, traj)["dz_mid"])
    diffs = [np.abs(b - a).max() for a, b in zip(values, values[1:])]
    assert diffs[1] < diffs[0] / 2 and diffs[2] < diffs[1] / 2, diffs


@pytest.mark.slow
def test_small_history_matches_a_live_exudyn_model(fb):
    """The whole SMALL history of the midpoint's dz against scripts/exudyn_spatial_four_bar.py at n_el = 16:
    within 0.3 % of its maximum (over 2.5 s at h = 0.02 s, casmbs n_el = 1 against Exudyn n_el = 16 measured
    1.25e-3; Exudyn's own n_el = 8 to 16 change 3.1e-3)."""
    pytest.importorskip("exudyn", reason="the live Exudyn model needs the test or bench extra (exudyn)")
    import sys
    sys.path.insert(0, str(ROOT / "scripts"))
    from exudyn_spatial_four_bar import simulate_exudyn

    pb = fb.build(**fb.SMALL)
    traj = simulator_for(pb, "midpoint").run(pb.design0)
    dz = output_histories(pb, traj)["dz_mid"]
    ref = simulate_exudyn(n_el=16, h=pb.params["h"], t_end=pb.params["t_end"])["dev"][:, 2]
    assert np.abs(dz - ref).max() <= 3e-3 * np.abs(ref).max()


def test_a_spatial_model_has_no_continuum_bodies():
    """The solve job's report asks every model for its plane-stress bodies (casmbs solve on a spatial problem
    failed there, after the optimization, with AttributeError)."""
    from casmbs.fem.model3d import SpatialModel
    assert not any(c.design is not None for c in SpatialModel().continua)


def test_nested_on_a_spatial_model_asks_for_no_ffr_basis(fb):
    """The nested method asks the model for its FFR bodies before anything is built (casmbs solve --method nested
    on a spatial problem had stopped there with AttributeError, a traceback and exit 1)."""
    from casmbs.methods import nested_ffr

    pb = fb.build(**fb.SMALL)
    assert nested_ffr.follows(pb, {"ffr_basis": nested_ffr.DEFAULT}, {}) is False
    with pytest.raises(InputError, match="has no FFR bodies"):
        nested_ffr.follows(pb, {"ffr_basis": "follow"}, {"ffr_basis": "follow"})
