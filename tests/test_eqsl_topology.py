"""The system-level ESL on plane-stress bodies (problems/robot_topology.py): nodes with two translations only.

Before: ``casmbs solve problems/robot_topology.py --small --formulation eq22 --method eqsl`` stopped with an
IndexError in the rigid configurations (every node was taken to carry a rotation), after the start's simulation.
"""
from __future__ import annotations

import numpy as np

from casmbs.design.problem import load_problem_module
from casmbs.dynamics.rigid import solve_rigid
from casmbs.methods.eqsl.system_level import rigid_configurations

from conftest import ROOT


def test_rigid_configurations_of_translation_only_nodes():
    mod = load_problem_module(str(ROOT / "problems" / "robot_topology.py"))
    problem = mod.build(**mod.SMALL)
    model = problem.model
    rig = solve_rigid(model, np.array([0.0, 0.05, 0.1]))
    q = rigid_configurations(rig)
    assert q.shape == (3, model.n_dof)
    two = [n for n in model.nodes if len(model.node_dofs(n)) == 2]
    assert two, "the topology robot has plane-stress nodes"
    for n in two[:5] + [n for n in model.nodes if len(model.node_dofs(n)) > 2][:2]:
        i = model.node_dofs(n)
        np.testing.assert_allclose(q[:, i[:2]], rig.position(n), rtol=0, atol=1e-15)


def test_eqsl_on_floating_frame_bodies_names_eqsl_ffr_before_any_simulation():
    """Before: a KeyError in the rigid reference after the start's simulation (problems/robot_ffr.py, SMALL)."""
    import pytest

    from casmbs.errors import InputError
    from casmbs.methods import eqsl
    from casmbs.report.solve_job import Hooks

    mod = load_problem_module(str(ROOT / "problems" / "robot_ffr.py"))
    problem = mod.build(**mod.SMALL)
    calls = []
    with pytest.raises(InputError, match="floating-frame bodies .*use --method eqsl-ffr"):
        eqsl.solve(problem, "eq22", problem.design0, {"kkt": "off"}, Hooks(progress=calls.append))
    assert not calls                       # nothing built, nothing simulated
