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
