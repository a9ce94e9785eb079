"""A problem's own rigid reference (``DesignProblem.rigid_reference``, :meth:`DesignProblem.rigid_motion`).

The locked tilted spatial four-bar has no rigid motion of its own joints; its problem gives the RSUR twin's,
and the system-level EQSL's reference and the 3-D motion's drawing take it (both had raised "Newton did
not solve the joints' equations" at t = 0.02 s). A reference on other nodes or another grid is refused by name.
"""
from __future__ import annotations

import numpy as np
import pytest

from conftest import ROOT
from casmbs.design.problem import load_problem_module
from casmbs.dynamics.rigid import solve_rigid
from casmbs.dynamics.simulate import Trajectory
from casmbs.errors import InputError


@pytest.fixture(scope="module")
def fb():
    mod = load_problem_module(str(ROOT / "problems" / "spatial_four_bar.py"))
    return mod, mod.build(**mod.SMALL)


def _rigid_trajectory(pb, rig):
    """A 'trajectory' that is the rigid motion itself (its deviation is zero)."""
    n = len(rig.t)
    z = np.zeros((n, pb.model.n_dof))
    return Trajectory(t=rig.t, q=np.array(rig.q), v=z, acc=z, lam=np.zeros((n, 1)), design=pb.design0,
                      dof_names=list(pb.model.dof_names))


def test_problem_rigid_motion_is_the_twins(fb):
    mod, pb = fb
    t = pb.time_grid(0.1)
    rig = pb.rigid_motion(t)
    closed = mod.rigid_points(t, pb.params)
    assert np.abs(rig.position("BC_1") - closed["M"]).max() < 1e-12


def test_system_eqsl_reference_of_the_locked_four_bar(fb):
    from casmbs.fem.assembly import assemble
    from casmbs.methods.eqsl import system_level

    mod, pb = fb
    t = pb.time_grid(0.1)
    esl = system_level.build(pb, assemble(pb.model), "midpoint", t)
    twin = solve_rigid(mod.rigid_twin(pb.params), t)
    assert np.abs(esl.rigid_q - np.asarray(twin.q)).max() == 0.0


def test_motion3d_draws_about_the_problem_reference(fb):
    from casmbs.report.viewer_data3d import build_motion3d

    mod, pb = fb
    rig = pb.rigid_motion(pb.time_grid(0.1))
    motion = build_motion3d(pb, _rigid_trajectory(pb, rig), "rigid", forms=["midpoint"])
    assert np.abs(motion.rigid_nodes["BC_1"] - mod.rigid_points(rig.t, pb.params)["M"]).max() < 1e-12
    assert np.abs(motion.measures["midpoint"]).max() < 1e-12         # the rigid motion deviates by nothing


def test_a_reference_on_another_grid_or_other_nodes_is_refused(fb):
    mod, pb = fb
    t = pb.time_grid(0.1)
    twin = mod.rigid_twin(pb.params)
    pb.rigid_reference = lambda tg: solve_rigid(twin, tg[:-1])
    try:
        with pytest.raises(InputError, match=r"problem 'spatial_four_bar': rigid_reference gives 5 instants, not the 6"):
            pb.rigid_motion(t)
        other = mod.rigid_twin({**pb.params, "n_el": 2})
        pb.rigid_reference = lambda tg: solve_rigid(other, tg)
        with pytest.raises(InputError, match="rigid_reference gives a motion of other nodes"):
            pb.rigid_motion(t)
    finally:
        pb.rigid_reference = lambda tg: solve_rigid(twin, tg)
