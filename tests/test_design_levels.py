"""Coarse-to-fine design meshes (casmbs.study.design_levels, scripts/solve_levels.py): each level's start is
the previous optimum carried over block by block, the summary counts every level's CPU.

The pipeline on the SMALL robot, diameter and wall designed, 1 then 2 elements per link (4 and 8 variables),
Eq. (22) with the stresses at 25 MPa aggregated by KS per member, MMA: about 5 s of CPU in two child solves.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from casmbs.errors import InputError
from casmbs.study import design_levels as dl

from conftest import ROBOT_FILE


def test_carried_design_resamples_each_block():
    # two blocks (link 1, link 2) of 2 elements to 4: linear between the centres 1/4 and 3/4, held beyond
    out = dl.carried_design([10.0, 20.0, 30.0, 50.0], 2, 4)
    assert np.allclose(out, [10.0, 12.5, 17.5, 20.0, 30.0, 35.0, 45.0, 50.0])
    assert dl.carried_design([1.0, 2.0, 3.0], 3, 3) == [1.0, 2.0, 3.0]


@pytest.mark.parametrize("call, match", [
    (lambda: dl.carried_design([1.0, 2.0, 3.0], 2, 4), "3 design values are not blocks of 2"),
    (lambda: dl.parse_levels("50,10"), "increasing"),
    (lambda: dl.parse_levels("5,x"), "integers"),
    (lambda: dl.level_options(["move=0.1"]), "LEVEL:NAME=VALUE"),
    (lambda: dl.run_levels("p.py", [1, 2], "eq22", "/nonexistent", per_level={3: ["move=0.1"]}), r"level\(s\) \[3\]"),
])
def test_bad_input_is_named(call, match):
    with pytest.raises(InputError, match=match):
        call()


def test_two_levels_small(tmp_path):
    opts = ["driver=mma", "aggregate=ks", "ks_rho=50", "aggregate_over=member"]
    s = dl.run_levels(str(ROBOT_FILE), [1, 2], "eq22_stress", tmp_path, ["wall_design=true", "allowable=25e6"],
                      opts, {2: ["move=0.2"]}, small=True)
    assert s["success"] and [r["design_elements"] for r in s["rows"]] == [1, 2]
    assert [r["variables"] for r in s["rows"]] == [4, 8]
    assert s["total_cpu_s"] == pytest.approx(sum(r["cpu_s"] for r in s["rows"])) and s["total_cpu_s"] > 0
    assert json.loads((tmp_path / dl.SUMMARY).read_text())["total_cpu_s"] == s["total_cpu_s"]
    coarse = json.loads((tmp_path / "n1" / "result.json").read_text())
    fine = json.loads((tmp_path / "n2" / "result.json").read_text())
    start = fine["history"][0]["design_mm"]
    assert np.allclose(start, dl.carried_design(list(coarse["design"].values()), 1, 2), rtol=1e-12)
    assert fine["driver_options"] == {"move": 0.2}               # the level's own option
    last = s["rows"][-1]
    assert last["feasible"] and last["kkt_checked"] == "aggregated" and last["kkt_stationarity"] < 1e-5
    assert last["mass_kg"] <= coarse["mass_kg"] * (1 + 1e-6)     # the finer mesh has the coarse design in it


def test_a_level_row_reports_the_checkpointing_and_the_time_split():
    """A level's row carries its result's recomputation ratio, schedule and the optimizer's simulation and gradient
    seconds (the 2,000-variable case's targets: recomputation <= 3, where an iteration's time goes)."""
    result = {"design_si": [0.05] * 4, "mass_kg": 0.5, "status": "Solve_Succeeded", "success": True, "iterations": 3,
              "dynamic_simulations": 4, "feasibility": {"feasible": True}, "max_constraint": 0.99,
              "kkt": {"stationarity": 2e-5, "checked_problem": {"constraint": "aggregated"}},
              "simulation_time_s": 12.5, "sensitivity_time_s": 30.25,
              "checkpoint": {"schedule": "binomial", "recomputation_ratio": 1.665, "process_peak_rss_mb": 1800.0}}
    row = dl.level_row(2, result, {"exit_code": 0, "cpu_s": 1.0, "peak_rss_mb": 100.0, "wall_s": 2.0})
    assert row["recomputation_ratio"] == 1.665 and row["checkpoint_schedule"] == "binomial"
    assert row["simulation_time_s"] == 12.5 and row["sensitivity_time_s"] == 30.25
    assert row["process_peak_rss_mb"] == 1800.0 and row["variables"] == 4 and row["kkt_stationarity"] == 2e-5
    plain = dl.level_row(1, dict(result, checkpoint=None), {"exit_code": 0, "cpu_s": 1.0, "peak_rss_mb": 1.0, "wall_s": 1.0})
    assert plain["recomputation_ratio"] is None and plain["checkpoint_schedule"] is None
