"""MMA's default move limit by size (casmbs.optim.mma.LARGE_N, LARGE_MOVE): 0.5 of the range up to LARGE_N
variables, LARGE_MOVE above (the 2,000-variable robot overshot with 0.5), an explicit ``move`` always wins;
with the large default the robot's SMALL 40-variable case still reaches its optimum 0.448887 kg."""
from __future__ import annotations

import pytest

from casmbs.methods.nested import solve
from casmbs.optim import mma
from casmbs.report.solve_job import Hooks

#: the SMALL 40-variable robot's optimum (Eq. 22; docs/large-scale.md: MMA 0.448887, the filter SQP 0.448886)
OPTIMUM_40_KG = 0.448887


def test_default_move_by_size():
    assert mma.check_options({}, mma.LARGE_N)["move"] == mma.MMA_OPTIONS["move"] == 0.5
    assert mma.check_options({}, mma.LARGE_N + 1)["move"] == mma.LARGE_MOVE == 0.1
    assert mma.check_options({"move": 0.3}, 2000)["move"] == 0.3
    assert mma.check_options({})["move"] == 0.5


@pytest.mark.slow      # 12 s CPU (a 24-iteration MMA run with its KKT check)
def test_large_move_reaches_the_40_variable_optimum(robot, monkeypatch):
    """The rule applied to the 40 variables (LARGE_N lowered below them): the move reported is LARGE_MOVE and
    MMA reaches 0.448887 kg at the 1 mm limit (measured from the CLI: 16 iterations with move 0.5, 0.2 and 0.1)."""
    pb = robot.build(**robot.SMALL, design_elements=10, wall_design=True)
    assert pb.design0.size == 40
    monkeypatch.setattr(mma, "LARGE_N", 39)
    r = solve(pb, "eq22", pb.design0, {"driver": "mma"}, Hooks())
    assert r.success, r.message
    assert r.extra["mma"]["move"] == mma.LARGE_MOVE
    assert r.mass_kg == pytest.approx(OPTIMUM_40_KG, abs=1e-6)
    assert r.iterations <= 30
