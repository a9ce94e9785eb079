"""problems/spin_up_beam.py: the section matches the benchmark, the hub law, simulation, mesh
convergence, the steady centrifugal stretch, and the Exudyn model (if installed) on SMALL."""
from __future__ import annotations

import math
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from casmbs.design.problem import load_problem_module
from casmbs.design.responses import output_histories, simulator_for
from casmbs.errors import InputError
from casmbs.fem.assembly import assemble

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def sb():
    return load_problem_module(str(ROOT / "problems" / "spin_up_beam.py"))


def _tip(problem):
    traj = simulator_for(problem, "tip").run(problem.design0)
    return traj.t, output_histories(problem, traj)


def test_section_is_the_benchmark_section(sb):
    problem = sb.build(**sb.SMALL)
    props = np.asarray(assemble(problem.model).element_props(problem.design0))[:, 0]
    EA, EI, _, rhoA, rhoI, _ = props
    p = sb.PARAMS
    assert EA == pytest.approx(p["EA"], rel=1e-12)
    assert EI == pytest.approx(p["EI"], rel=1e-12)
    assert rhoA == pytest.approx(p["rhoA"], rel=1e-12)
    assert rhoI == pytest.approx(6e-4, rel=1e-12)   # rho I of the benchmark
    assert float(assemble(problem.model).structural_mass(problem.design0)) == pytest.approx(12.0, rel=1e-12)


def test_hub_law_is_c2_at_T(sb):
    p = sb.PARAMS
    t = ca.SX.sym("t")
    th = sb.hub_angle(t, p)
    f = ca.Function("f", [t], [th, ca.jacobian(th, t), ca.jacobian(ca.jacobian(th, t), t)])
    T, w = p["T_s"], p["omega_s"]
    for s in (T * (1 - 1e-10), T):
        np.testing.assert_allclose([float(x) for x in f(s)], [w * T / 2, w, 0.0], atol=1e-6)


def test_small_simulates_and_the_tip_lags(sb):
    t, h = _tip(sb.build(**sb.SMALL))
    assert h["v_tip"][0] == 0.0
    # spin-up accelerates the hub counterclockwise: the tip lags (v < 0) at every instant after the start.
    # Largest lag at SMALL (n_sub = 1, 4 elements): casmbs 0.407402 m, Exudyn 0.404616 m with 4 ANCF cable
    # elements on the same step (scripts/exudyn_spin_up.py; 0.69 %, the two element formulations at a
    # coarse mesh); bound 2 %, about 3x
    assert h["v_tip"][1:].max() < 0.0
    assert h["v_tip"].min() == pytest.approx(-0.404616, rel=0.02)


def test_mesh_convergence(sb):
    """Largest |v_tip| on SMALL for n_sub = 1, 2, 4 (4, 8, 16 elements) converges at second order
    in the element length (measured 2.0; full horizon 402.63, 400.90, 400.46 mm); the default
    n_sub = 2 is within 0.2 % of the Richardson extrapolation (measured 0.15 %)."""
    m = {n: np.abs(_tip(sb.build(**dict(sb.SMALL, n_sub=n)))[1]["v_tip"]).max() for n in (1, 2, 4)}
    order = math.log2((m[1] - m[2]) / (m[2] - m[4]))
    assert 1.7 < order < 2.3
    m_inf = m[4] + (m[4] - m[2]) / (2 ** order - 1)
    assert abs(m[2] - m_inf) / m_inf < 2e-3


def test_steady_centrifugal_stretch(sb):
    """After the spin-up, the axial tip displacement is the linear closed form
    rho A omega^2 L^3 / (3 EA) = 0.2286 mm (the full run gives 0.2282 mm); within 1 %."""
    p = sb.PARAMS
    t, h = _tip(sb.build(h=0.05, n_sub=1, t_end=20.0, output_dt=0.5))
    u = h["u_tip"][t > 17.5].mean()
    assert u == pytest.approx(p["rhoA"] * p["omega_s"] ** 2 * p["length"] ** 3 / (3 * p["EA"]), rel=0.01)


def test_exudyn_agrees_on_small(sb):
    pytest.importorskip("exudyn", reason="the independent Exudyn model needs the test or bench extra (exudyn)")
    sys.path.insert(0, str(ROOT / "scripts"))
    import exudyn_spin_up as ex

    p = dict(sb.PARAMS, **sb.SMALL)
    t, h = _tip(sb.build(**dict(sb.SMALL, n_sub=2)))
    e = ex.simulate_exudyn(n_el=8, h=p["h"], t_end=p["t_end"])
    # largest lag measured 0.405553 m against Exudyn's 0.404909 m (1.6e-3 relative); bound about 3x
    assert np.abs(h["v_tip"]).max() == pytest.approx(np.abs(e["v_tip"]).max(), rel=5e-3)
    assert np.abs(h["v_tip"] - e["v_tip"]).max() < 3e-3         # measured 0.99 mm over the histories; 3x


def test_bad_options_are_named(sb):
    with pytest.raises(InputError, match="n_sub"):
        sb.build(n_sub=0)
    with pytest.raises(InputError, match="EA"):
        sb.build(EA=-1.0)


def test_nested_design_on_small(sb):
    """The optional design problem: the lightest solid circle of the benchmark's material with
    |v_tip| <= 0.5 m; the optimum sits on the limit (re-simulated)."""
    from casmbs.methods.nested import solve
    from casmbs.report.solve_job import Hooks, resimulate

    problem = sb.build(**sb.SMALL)
    r = solve(problem, "tip", problem.design0, {}, Hooks())
    assert r.success, r.message
    assert r.design[0] < problem.design0[0]          # 0.40 m < 0.5 m at the benchmark section: lighter
    ratio = resimulate(problem, "tip", r.design)["max_mm"] / (1e3 * problem.params["limit"])
    assert 0.99 <= ratio <= 1.001
