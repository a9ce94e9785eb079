"""The solve job's re-check without whole-run conversions or a second simulator (the 2,000-variable robot:
the measure over every step went through CasADi's conversions, hundreds of MB for 67 instants; the
interrupted job's re-simulation built a second System and simulator, 1.2 GB, and peaked at 3.4 GB).
SMALL robot, 2 design elements per link with walls, Eq. (22) with the end sections' stresses (9 values an
instant)."""
from __future__ import annotations

import numpy as np
import pytest

from casmbs.design import responses
from casmbs.design.formulation import resolve
from casmbs.design.sensitivities import evaluator
from casmbs.fem import assembly
from casmbs.report import solve_job


@pytest.fixture(scope="module")
def stress(robot):
    return robot.build(**robot.SMALL, design_elements=2, wall_design=True, allowable=25e6)


def test_constraint_values_at_the_instants_only(stress, monkeypatch):
    """The values of the whole history at the instants, to the bit, without evaluating the whole history."""
    sim = evaluator(stress, "eq22_stress").sim
    traj = sim.run(stress.design0)
    form = resolve(stress, "eq22_stress")
    ref = responses.measure_history(stress, "eq22_stress", traj)[form.indices_on(traj.t)]
    monkeypatch.setattr(responses, "measure_history", lambda *a: pytest.fail("evaluated every step"))
    inst, vals = responses.constraint_values(stress, "eq22_stress", traj)
    assert np.array_equal(inst, form.instants) and np.array_equal(vals, ref)


def test_interrupted_job_rechecks_on_the_optimizers_simulator(stress, monkeypatch, tmp_path):
    """With the optimizer's evaluator cached, the interrupted job's re-simulation and mass take its simulator:
    no System assembled (before: a second System and simulator), the same numbers as the normal re-check."""
    d = stress.design0 * 0.9
    evaluator(stress, "eq22_stress")
    ref = solve_job.resimulate(stress, "eq22_stress", d)
    monkeypatch.setattr(assembly, "assemble", lambda *a, **k: pytest.fail("assembled a second System"))
    hooks = solve_job.Hooks()
    hooks.record({"iteration": 3, "design_si": d.tolist(), "dynamic_simulations": 4, "mass_kg": 0.0})
    r = solve_job.write_interrupted(stress, "eq22_stress", "nested", hooks, stress.design0, tmp_path, 1.0)
    assert r.status == "interrupted" and r.iterations == 3
    assert r.max_constraint_mm == ref["max_mm"]
    assert (tmp_path / "result.json").exists() and (tmp_path / "trajectory.npz").exists()
