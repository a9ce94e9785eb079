"""The spatial robot (problems/spatial_robot.py) against its Exudyn model (scripts/exudyn_spatial_robot.py).

* the script's closed-form drives (written without casmbs) put the rigid tip on the line and agree with
  casmbs's rigid reference (the problem's ``Outputs3D`` reference, casmbs.dynamics.rigid3d);
* slow, with Exudyn installed: the SMALL run's eq22 history against Exudyn's mesh sequence, its
  mesh error of order 2 and casmbs within the extrapolated reference's tolerance.
"""
from __future__ import annotations

import math
import sys

import numpy as np
import pytest

from conftest import ROOT
from casmbs.design.problem import load_problem_module
from casmbs.dynamics.rigid import solve_rigid

sys.path.insert(0, str(ROOT / "scripts"))
import exudyn_spatial_robot as xr  # noqa: E402  (imports without exudyn)


def test_closed_form_drives_put_the_rigid_tip_on_the_line():
    for t in np.linspace(0.0, 0.6, 13):
        psi, phi1, phi2 = xr.drive_angles(t)
        r = xr.L_LINK * (math.cos(phi1) + math.cos(phi2))
        tip = np.array([r * math.cos(psi), r * math.sin(psi), xr.L_LINK * (math.sin(phi1) + math.sin(phi2))])
        assert np.abs(tip - xr.tip_line(t)).max() < 1e-14
    assert np.abs(xr.joint_offsets(0.0)).max() < 1e-14


def test_closed_form_rigid_points_equal_casmbs_rigid_reference():
    """The script's rigid A and tip against casmbs's rigid motion of the problem's own joints and drives
    (measured 3.9e-16 m): the two models' drives are the same."""
    mod = load_problem_module(str(ROOT / "problems" / "spatial_robot.py"))
    pb = mod.build(**mod.SMALL)
    t = pb.time_grid(pb.params["t_end"])
    rig = solve_rigid(pb.model, t)
    n = pb.params["design_elements"] * pb.params["n_sub"]
    closed = np.array([np.concatenate(xr.rigid_points(tk)) for tk in t])
    assert np.abs(rig.position(f"L1_{n}") - closed[:, :3]).max() < 1e-12
    assert np.abs(rig.position(f"L2_{n}") - closed[:, 3:]).max() < 1e-12


@pytest.mark.slow
def test_small_history_against_exudyn_mesh_sequence():
    """SMALL: Exudyn at 8, 16, 32 elements per link (measured eq22 errors 6.3e-3, 1.6e-3, 3.9e-4 of the
    max against 32/64 extrapolated: order 2.0), casmbs (one cubic beam per link) within 1e-3 of the 16/32
    extrapolation (measured 1.2e-4 against 32/64)."""
    pytest.importorskip("exudyn", reason="the live Exudyn model needs the test or bench extra (exudyn)")
    c = xr.casmbs_histories(small=True)
    runs = {n: xr.simulate_exudyn(n, xr.SMALL["h"], xr.SMALL["t_end"], c["design"], xr.SMALL["design_elements"])
            for n in (8, 16, 32)}
    res = xr.compare(c, runs, tol=1e-3)
    err = res["exudyn_error"]
    assert 3.0 < err[8] / err[16] < 5.0                      # second order in the element length
    assert res["casmbs_error"] < 1e-3
    assert max(res["casmbs_components"].values()) < 2e-3
    assert res["converged"] in (16, 32)
