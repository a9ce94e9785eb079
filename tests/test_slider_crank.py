"""problems/slider_crank.py: builds, simulates at SMALL, mesh convergence, the IVP test set's values at 0.1 s
(drive "constant", start rigid), and the design problem (drive "ramp", start static): exact gradients of
the stress measure, nested and simultaneous solves at SMALL."""
from __future__ import annotations

import numpy as np
import pytest

from casmbs.design.problem import load_problem_module
from casmbs.design.responses import constraint_values, output_histories
from casmbs.dynamics.simulate import Simulator
from casmbs.errors import InputError
from casmbs.fem.assembly import assemble

from conftest import ROOT


#: the test set's drive at the short SMALL horizon (the problem's SMALL is the design problem's)
SMALL_TS = {"h": 2e-4, "t_end": 0.02, "output_dt": 2e-3, "drive": "constant"}


@pytest.fixture(scope="module")
def crank():
    return load_problem_module(str(ROOT / "problems" / "slider_crank.py"))


def _simulate(pb, t_end=None):
    s = assemble(pb.model)
    sim = Simulator(s, pb.time_grid(t_end or pb.params["t_end"]), pb.rho_inf, pb.start, compile=False)
    return s, sim.run(pb.design0)


def test_builds_and_simulates_small(crank):
    pb = crank.build(**SMALL_TS)
    assert pb.design_names == ["h1", "h2"] and pb.start == "rigid"
    s, traj = _simulate(pb)
    assert np.all(np.isfinite(traj.q))
    phi = np.array([np.asarray(s.phi(q, t)).ravel() for q, t in zip(traj.q, traj.t)])
    assert np.abs(phi).max() < 1e-10                       # crank pin on its circle, slider on the x axis
    H = output_histories(pb, traj)
    assert H["dmid"][0] == 0.0                              # rigid start: undeformed
    # the rod's mass: 7870 kg/m^3 x 8 mm x 8 mm x 0.3 m = 0.151104 kg (the test set's M2)
    assert float(s.structural_mass(pb.design0)) == pytest.approx(0.151104, rel=1e-12)
    _, c = constraint_values(pb, "mid_deflection", traj)
    assert c.shape == (len(pb.formulations["mid_deflection"].instants),)
    # measured 1.6478 mm at SMALL, n_sub = 2; Exudyn 1.6385 mm on the same grid and mesh (0.57 %,
    # tests/test_slider_crank_exudyn.py); bound 1.5 %, about 2.6x that difference
    assert c.max() == pytest.approx(1.6385e-3, rel=0.015)


def test_mesh_convergence_of_the_midpoint_deflection(crank):
    """max |dmid| over the SMALL horizon for n_sub = 1, 2, 4 (measured 1.6669, 1.6478, 1.6414 mm;
    n_sub = 8 gives 1.6397 mm): the differences shrink by about 3 per halving."""
    m = []
    for ns in (1, 2, 4):
        pb = crank.build(**SMALL_TS, n_sub=ns)
        m.append(np.abs(output_histories(pb, _simulate(pb)[1])["dmid"]).max())
    d12, d24 = abs(m[0] - m[1]), abs(m[1] - m[2])
    assert d24 < 0.5 * d12                                  # measured ratio 0.33
    assert d24 < 0.01 * m[2]                                # measured 0.39 %


def test_reference_values_at_0p1s(crank):
    """Rod angle phi2 and slider x3 at t = 0.1 s against the IVP test set (default mesh and step).

    Measured: phi2 - ref = -2.2e-7 rad, x3 - ref = -2.0e-7 m; the rigid mechanism is off by
    +9.6e-6 rad and +8.8e-6 m, so the flexible rod's elastic parts are what brings the values to the
    reference (halving h changes them by about 1e-6).
    """
    pb = crank.build(**crank.TEST_SET)
    ref, tol = crank.REFERENCE, crank.REFERENCE["tolerance"]
    _, traj = _simulate(pb)
    assert traj.t[-1] == pytest.approx(ref["t"], abs=1e-12)
    H = output_histories(pb, traj)
    assert H["rod_angle"][-1] == pytest.approx(ref["phi2_rad"], abs=tol["phi2_rad"])
    assert H["x_slider"][-1] == pytest.approx(ref["x3_m"], abs=tol["x3_m"])
    phi2_rigid, x3_rigid = crank.rigid_reference(pb.params, ref["t"])
    assert abs(H["x_slider"][-1] - ref["x3_m"]) < abs(x3_rigid - ref["x3_m"])


def test_input_errors(crank):
    with pytest.raises(InputError, match=r"option 'n_design': must be an integer in 2..4, got 5"):
        crank.build(n_design=5)
    with pytest.raises(InputError, match=r"options 'n_design' x 'n_sub' = 3 x 1: must be even"):
        crank.build(n_design=3, n_sub=1)
    with pytest.raises(InputError, match=r"option 'rod_length': must exceed crank_length"):
        crank.build(rod_length=0.1)
    with pytest.raises(InputError, match=r"option 'drive': must be one of \('constant', 'ramp'\), got 'linear'"):
        crank.build(drive="linear")
    with pytest.raises(InputError, match=r"option 't_end': must exceed t_ramp = 0.05 s"):
        crank.build(t_end=0.04)


def test_simultaneous_transcription_refuses_the_rigid_start(crank):
    """Its start rows are static equilibrium at rest: a rigid start would be silently replaced."""
    from casmbs.methods.transcription import transcribe
    with pytest.raises(InputError, match=r"start 'rigid': the simultaneous transcription starts from static"):
        transcribe(crank.build(**SMALL_TS), "mid_deflection", reference=None)


# -- the design problem: drive "ramp", start static ------------------------------------------

def test_ramp_drive_law_and_static_start(crank):
    """phi1 = omega (t^2/(2T) + T/(4 pi^2)(cos(2 pi t/T) - 1)) for t < T, omega (t - T/2) after:
    zero angle, speed and acceleration at t = 0, speed omega from T on, continuous at T."""
    p = crank.build(**crank.SMALL).params
    assert p["drive"] == "ramp" and p["t_end"] == pytest.approx(0.064, abs=1e-12)
    w, T, phi = p["omega"], p["t_ramp"], crank.crank_angle(p)
    e = 1e-6
    rate = lambda t: (phi(t + e) - phi(t - e)) / (2 * e)          # noqa: E731
    assert phi(0.0) == 0.0 and abs(phi(e)) < 1e-9
    assert rate(T / 2) == pytest.approx(w / 2, rel=1e-6)             # omega/T (t - T sin(2 pi t/T)/(2 pi))
    assert phi(T - 1e-12) == pytest.approx(w * T / 2, rel=1e-9) and phi(T + 1e-12) == pytest.approx(w * T / 2, rel=1e-9)
    assert rate(T + 0.01) == pytest.approx(w, rel=1e-9)
    pb = crank.build(**crank.SMALL)
    assert pb.start == "static"
    s, traj = _simulate(pb)
    assert np.abs(traj.v[0]).max() == 0.0 and np.abs(traj.q[0] - s.q_ref).max() < 1e-12   # at rest, undeformed
    phi2, x3 = crank.rigid_reference(pb.params, traj.t[-1])
    # flexible minus rigid slider position at t_end: the rod's elastic part, measured -1.21e-5 m (at most
    # 1.69e-5 m over the run); bound 3e-5 m, 2.5x it
    assert output_histories(pb, traj)["x_slider"][-1] == pytest.approx(x3, abs=3e-5)


def test_stress_measure_values_per_section_and_its_gradients(crank):
    """stress: 2 values (end sections) per element and instant; combined: 1 + that. Exact gradients
    (direct and adjoint, with the measure's own design derivative) against central differences."""
    from casmbs.design.sensitivities import check_gradients
    pb = crank.build(**crank.SMALL)
    n_el = len(pb.model.beams)
    assert pb.measure_size("stress") == 2 * n_el and pb.measure_size("combined") == 2 * n_el + 1
    assert pb.measure_size("mid_deflection") == 1
    rows = check_gradients(pb, "stress", np.array([9e-3, 11e-3]))
    assert max(r["max_rel_error"] for r in rows) < 1e-6             # measured 5e-9 at SMALL


def _solve(pb, formulation, method, options=None):
    from casmbs.methods import get_method
    from casmbs.report.solve_job import Hooks, resimulate
    res = get_method(method)(pb, formulation, pb.design0, dict(options or {}), Hooks())
    return res, resimulate(pb, formulation, res.design)


@pytest.mark.parametrize("formulation", ["stress", pytest.param("mid_deflection", marks=pytest.mark.slow)])
def test_nested_solves_and_is_feasible_on_resimulation(crank, formulation):
    """From the test set's 8 mm (infeasible). Measured at SMALL: stress 0.2205 kg, h = (11.73, 11.61) mm in
    8 iterations (10 s); mid_deflection 0.1898 kg, (10.01, 10.09) mm in 22 iterations (29 s)."""
    pb = crank.build(**crank.SMALL)
    res, check = _solve(pb, formulation, "nested")
    assert res.success, res.message
    limit = pb.formulation(formulation).limit
    assert 0.99 * limit <= check["values"].max() <= 1.001 * limit
    assert res.mass_kg > float(assemble(pb.model).structural_mass(pb.design0))   # 8 mm is infeasible


@pytest.mark.slow
def test_simultaneous_and_nested_agree_on_stress(crank):
    """Measured at SMALL from 8 mm: simultaneous 0.2205 kg in 71 Ipopt iterations (257 s on a shared
    machine; 43 iterations even from the nested optimum), the same design as nested to 1e-5."""
    pb = crank.build(**crank.SMALL)
    nested, _ = _solve(pb, "stress", "nested")
    simul, check = _solve(pb, "stress", "simultaneous", {"transcription.jit": "no"})
    assert simul.success, simul.message
    assert simul.mass_kg == pytest.approx(nested.mass_kg, rel=5e-3)
    assert simul.design == pytest.approx(nested.design, rel=5e-3)
    assert 0.99 <= check["values"].max() <= 1.001
