"""Random designs of the closed-loop four-bar (problems/four_bar.py, SMALL) simulate from static
equilibrium with no failure, at its own force level and with every force scaled by 1e5.

Scaling E, the densities and the point mass by k leaves the motion and the deflections unchanged
and multiplies every force by k (the multipliers reach 2.4 MN at k = 1e5): the Newton tests must
mean the same. Before the tests were relative to the load scale (casmbs.dynamics.simulate), the
fast path's static start of 98 of these 200 designs failed at k = 1e5 (raising a RuntimeError with a
CasADi dump), and the whole SMALL horizon failed for 20 of the first 20 (a step's residual check);
at k = 1 none failed.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from casmbs.design.problem import load_problem_module
from casmbs.fem.assembly import assemble
from casmbs.dynamics.simulate import Simulator

FOUR_BAR = Path(__file__).resolve().parents[1] / "problems" / "four_bar.py"
SEED = 22


def _scaled(mod, k: float) -> dict:
    """Overrides multiplying every force of the four-bar by ``k`` (stiffnesses, masses; same motion)."""
    p = mod.PARAMS
    return {"E": p["E"] * k, "E_steel": p["E_steel"] * k, "rho": p["rho"] * k, "rho_steel": p["rho_steel"] * k,
            "mass_coupler": p["mass_coupler"] * k}


def _designs(problem, n: int) -> np.ndarray:
    rng = np.random.default_rng(SEED)
    return problem.lower + rng.random((n, problem.lower.size)) * (problem.upper - problem.lower)


@pytest.fixture(scope="module")
def four_bar():
    return load_problem_module(str(FOUR_BAR))


def _static_starts(mod, k: float, n: int) -> list:
    """(design index, message) of the failed static starts (fast path and careful) of n random designs."""
    pb = mod.build(**mod.SMALL, **_scaled(mod, k))
    assert pb.start == "static"
    sim = Simulator(assemble(pb.model), pb.time_grid(2 * pb.h), pb.rho_inf, pb.start, compile=False)
    failed = []
    for i, d in enumerate(_designs(pb, n)):
        if not np.all(np.isfinite(np.asarray(sim.initial_state(d)))):
            failed.append((i, "fast path: no converged static start"))
        try:
            sim.static_equilibrium(d)
        except Exception as exc:  # noqa: BLE001 - every failure is counted
            failed.append((i, str(exc)))
    return failed


@pytest.mark.parametrize("k", [1.0, 1e5])
def test_200_random_static_starts_converge(four_bar, k):
    failed = _static_starts(four_bar, k, 200)
    assert not failed, f"{len(failed)} of 200 failed, first {failed[:3]}"


@pytest.mark.parametrize("k", [1.0, 1e5])
def test_random_designs_simulate_and_scaling_the_forces_changes_nothing(four_bar, k):
    pb0 = four_bar.build(**four_bar.SMALL)
    pb = four_bar.build(**four_bar.SMALL, **_scaled(four_bar, k))
    t = pb.time_grid(pb.formulation(next(iter(pb.formulations))).t_end)
    ref = Simulator(assemble(pb0.model), t, pb0.rho_inf, pb0.start, compile=False)
    sim = Simulator(assemble(pb.model), t, pb.rho_inf, pb.start, compile=False)
    for d in _designs(pb, 4):
        tr, tr0 = sim.run(d), ref.run(d)
        assert tr.stats["path"] == "fast"          # no fallback to the careful stepper
        # the same motion, to the Newton tolerance (measured 8.3e-15 m at k = 1e5)
        np.testing.assert_allclose(tr.q, tr0.q, rtol=0, atol=1e-11)
        # the multipliers times k, relative to the largest (measured 3.4e-8 at k = 1e5, at t = 0)
        lam_max = np.abs(tr0.lam).max()
        assert np.abs(tr.lam - k * tr0.lam).max() <= 1e-7 * k * lam_max


@pytest.mark.slow
@pytest.mark.parametrize("k", [1.0, 1e5])
def test_200_random_designs_simulate_the_whole_horizon(four_bar, k):
    pb = four_bar.build(**four_bar.SMALL, **_scaled(four_bar, k))
    t = pb.time_grid(pb.formulation(next(iter(pb.formulations))).t_end)
    sim = Simulator(assemble(pb.model), t, pb.rho_inf, pb.start)
    failed = []
    for i, d in enumerate(_designs(pb, 200)):
        try:
            tr = sim.run(d)
            if tr.stats["path"] != "fast":
                failed.append((i, "careful fallback"))
        except Exception as exc:  # noqa: BLE001
            failed.append((i, str(exc)))
    assert not failed, f"{len(failed)} of 200 failed, first {failed[:3]}"


def test_a_static_start_that_does_not_converge_is_one_clear_line(tmp_path, capsys):
    # a 10.7 mm coupler under a 200 kg point mass (1.96 kN): a deflection Newton does not reach from
    # the reference (a true failure, not round-off; 2 of 50 random designs of this variant)
    from casmbs import cli

    rc = cli.main(["simulate", str(FOUR_BAR), "--small", "--set", "mass_coupler=200",
                   "--design", "10.74,53.18,59.06,57.86", "--out", str(tmp_path / "s")])
    err = capsys.readouterr().err
    assert rc == 3
    assert err.startswith("error: static equilibrium at t = 0 s: Newton from the reference configuration did not "
                          "converge") and "in units of the force scale, 19.66 N" in err and "Likely causes" in err
    assert "Traceback" not in err and "static_newton_rf" not in err and len(err.splitlines()) == 1
