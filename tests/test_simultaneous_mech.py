"""The simultaneous method on the mechanism library: the feasible warm start (casmbs.methods.feasible_start)
on the slider-crank, and the response limit at every step (scripts/bench_capability.py) on the robot."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from casmbs.design.problem import load_problem_module
from casmbs.design.responses import measure_history, simulator_for
from casmbs.errors import InputError
from casmbs.methods import get_method
from casmbs.methods.feasible_start import feasible_start, max_ratio
from casmbs.report.solve_job import Hooks, resimulate

ROOT = Path(__file__).resolve().parents[1]
#: smaller than SMALL (h 4e-4 s, 110 steps, 22 instants): nested 10 iterations, simultaneous 7
TINY = {"h": 4e-4, "t_ramp": 0.02, "t_end": 0.044, "output_dt": 2e-3}


@pytest.fixture(scope="module")
def crank():
    mod = load_problem_module(str(ROOT / "problems" / "slider_crank.py"))
    pb = mod.build(**TINY)
    return pb, simulator_for(pb, "mid_deflection")


def test_a_feasible_start_is_kept(crank):
    pb, sim = crank
    d = np.array([0.012, 0.012])
    ref = sim.run(d)
    design, traj, extra, tried = feasible_start(pb, "mid_deflection", d, ref, sim)
    assert extra == 0 and traj is ref and np.array_equal(design, d)
    assert tried[0][1] < 1.0


def test_the_infeasible_start_is_scaled_until_it_meets_the_limit(crank):
    """From the test set's 8 mm (1.49 x limit at TINY): 10 mm (0.945 x limit), one extra simulation."""
    pb, sim = crank
    ref = sim.run(pb.design0)
    design, traj, extra, tried = feasible_start(pb, "mid_deflection", pb.design0, ref, sim)
    assert tried[0][1] > 1.4
    assert extra == 1 and design == pytest.approx(1.25 * pb.design0, rel=1e-12)
    assert max_ratio(pb, "mid_deflection", traj) == pytest.approx(tried[-1][1], rel=1e-12) and tried[-1][1] <= 1.0
    # every variable at its upper bound and still infeasible: the original start is kept
    strict = pb.formulation("mid_deflection")
    object.__setattr__(strict, "limit", 1e-6)
    try:
        design, traj, extra, tried = feasible_start(pb, "mid_deflection", pb.design0, ref, sim)
    finally:
        object.__setattr__(strict, "limit", 1e-3)
    assert traj is ref and np.array_equal(design, pb.design0)
    assert np.array_equal(tried[-1][0], pb.upper) and extra == len(tried) - 1


def test_simultaneous_from_the_infeasible_start_agrees_with_nested(crank):
    """Measured at TINY: nested 10 iterations / 15 simulations, 0.184101 kg; simultaneous from the scaled
    start (10 mm) 5 Ipopt iterations (mu_init 1e-4; 7 with Ipopt's 0.1), the same mass to 1e-7; without
    the scaled start it creeps to the lower bounds (SMALL: 0.057 kg after 200 iterations, 12.3 mm on
    re-simulation)."""
    pb, _ = crank
    nested = get_method("nested")(pb, "mid_deflection", pb.design0, {"kkt_check": "false"}, Hooks())
    for solver in ("condensed", "ipopt"):
        simul = get_method("simultaneous")(pb, "mid_deflection", pb.design0,
                                           {"transcription.jit": "no", "solver": solver}, Hooks())
        assert simul.success, simul.message
        assert simul.extra["solver"] == solver
        # the warm start and the scaled-up start, plus the condensed SQP's trial simulations
        trials = simul.extra["timings"].get("projections", 0) if solver == "condensed" else 0
        assert simul.dynamic_simulations == 2 + trials and simul.iterations <= 15
        assert simul.extra["start_design"] == pytest.approx([0.01, 0.01], rel=1e-12)
        if solver == "ipopt":
            assert simul.extra["solver_options"]["mu_init"] == 1e-4
            assert simul.extra["solver_options"]["soft_resto_pderror_reduction_factor"] == 0.0
        # measured: mass 8.3e-8 (condensed) and 8.7e-8 (Ipopt) relative, design 1.5e-7 (both); about 3.5x
        assert simul.mass_kg == pytest.approx(nested.mass_kg, rel=3e-7)
        np.testing.assert_allclose(simul.design, nested.design, rtol=5e-7)
        check = resimulate(pb, "mid_deflection", simul.design)
        assert 0.99e-3 <= check["max_mm"] * 1e-3 <= 1.001e-3


def test_feasible_start_option_is_checked(crank):
    pb, _ = crank
    with pytest.raises(InputError, match=r"solver option 'feasible_start': expected true or false, got 'maybe'"):
        get_method("simultaneous")(pb, "mid_deflection", pb.design0, {"feasible_start": "maybe"}, Hooks())


def test_every_step_limit_is_one_row_per_step_at_the_simulated_measure():
    """The robot's Eq. (22) with ``output_dt = h`` (bench_capability.py): the NLP has one response row per
    grid instant, and at the warm start (a simulation) they are the simulated measure at every step."""
    import casadi as ca

    from casmbs.methods.transcription import TranscriptionOptions, transcribe

    mod = load_problem_module(str(ROOT / "problems" / "robot_2dof.py"))
    small = dict(mod.SMALL, eq22_t_end=0.1)
    pb = mod.build(**dict(small, output_dt=small["h"]))
    sim = simulator_for(pb, "eq22")
    ref = sim.run(pb.design0)
    tr = transcribe(pb, "eq22", ref, sim.system, TranscriptionOptions(jit="no"))
    g = np.asarray(ca.Function("g", [tr.nlp["x"]], [tr.nlp["g"]])(tr.x0)).ravel()
    assert len(tr.instants) == len(ref.t) == 51
    assert tr.measure_mm(g) == pytest.approx(1e3 * measure_history(pb, "eq22", ref), rel=1e-9, abs=1e-12)
