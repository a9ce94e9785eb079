"""The solve job's careful re-simulation on the optimizer's simulator (casmbs/report/solve_job.py ``resimulate``,
casmbs/design/sensitivities.py ``shared_simulator``): no second simulator of the same problem and formulation
(at 2,000 variables each holds 1.2 GB), and the same re-check as on a new one."""
from __future__ import annotations

import numpy as np
import pytest

from casmbs.design import sensitivities
from casmbs.report import solve_job


@pytest.fixture(scope="module")
def small(robot):
    return robot.build(**robot.SMALL)


def test_resimulation_takes_the_evaluators_simulator(small, monkeypatch):
    ev = sensitivities.evaluator(small, "eq22")
    assert sensitivities.shared_simulator(small, "eq22") is ev.sim
    assert sensitivities.shared_simulator(small, "eq22_stress") is None          # another formulation
    d = small.design0 * 0.9
    fresh = solve_job.resimulate(small, "eq22", d, solve_job.simulator_for(small, "eq22").system)

    def no_new_simulator(*args, **kwargs):
        raise AssertionError("resimulate built a second simulator")

    monkeypatch.setattr(solve_job, "simulator_for", no_new_simulator)
    shared = solve_job.resimulate(small, "eq22", d)
    np.testing.assert_array_equal(shared["values"], fresh["values"])
    assert shared["max_mm"] == fresh["max_mm"] > 0


def test_no_shared_simulator_for_another_problem(robot, small):
    sensitivities.evaluator(small, "eq22")
    other = robot.build(**robot.SMALL)            # equal parameters, another problem object (its own model)
    assert sensitivities.shared_simulator(other, "eq22") is None


def test_nested_solve_job_resimulates_on_its_simulator(small, monkeypatch, tmp_path):
    """A nested solve job (KS, checkpointed: the evaluator of an aggregation) re-simulates on the optimizer's
    simulator: no simulator built after the method."""
    built = []
    new = solve_job.simulator_for
    monkeypatch.setattr(solve_job, "simulator_for", lambda *a, **k: built.append(a[1]) or new(*a, **k))
    opts = {"max_iter": "1", "aggregate": "ks", "checkpoint": "binomial", "checkpoints": "3"}
    r = solve_job.run_solve_job(small, "eq22", "nested", small.design0, opts, tmp_path, progress=lambda m: None,
                                kkt=False)
    assert r.max_constraint_mm > 0 and (tmp_path / "result.json").is_file()
    assert built == []
