"""Design-dependent (stress) measures in the system-level ESL, on the SMALL slider-crank.

The static problem recovers the formulation's own stress ratio from its static response
with its own design (casmbs.methods.esl_system, "Design-dependent measures"). Measured on
SMALL (h = 0.2 ms, 64 ms, 64 instants, 8 end sections per instant) from the 8 mm start:
the static stress at the cycle's design reproduces the simulation's to 1.3e-12 (ratio);
EQSL stress 0.220523 kg, (11.735, 11.616) mm in 7 cycles and 8 simulations, re-simulated
0.99973 of the allowable; nested from the same start 0.220494 kg (gap 0.013 %).
"""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from casmbs.design.problem import DesignProblem, Formulation, load_problem_module
from casmbs.design.responses import constraint_values, instant_indices, simulator_for
from casmbs.design.stress import LazyStressRatios
from casmbs.errors import InputError
from casmbs.fem.assembly import assemble
from casmbs.fem.model import Model
from casmbs.fem.sections import UserSection
from casmbs.methods import eqsl, eqsl_system, esl_system, nested
from casmbs.report.solve_job import Hooks

from conftest import ROOT

FORM = "stress"


@pytest.fixture(scope="module")
def crank():
    mod = load_problem_module(str(ROOT / "problems" / "slider_crank.py"))
    return mod.build(**mod.SMALL)


@pytest.fixture(scope="module")
def stress_cases(crank):
    system = assemble(crank.model)
    sim = simulator_for(crank, FORM, system)
    model = esl_system.build(crank, system, FORM, sim.t)
    traj = sim.run(crank.design0)
    idx = instant_indices(sim.t, crank.formulation(FORM).instants)
    return model, traj, idx, esl_system.load_cases(model, traj, idx, "reference")


def test_static_stress_reproduces_the_dynamic_stress(crank, stress_cases):
    """At the cycle's design the static stress recovery equals the simulation's stress ratios."""
    model, traj, idx, cases = stress_cases
    assert model.uses_design and not model.squared
    assert model.n_values == 2 * len(crank.model.beams)              # both end sections of every beam
    z, _ = esl_system.static_response(model, cases, cases.design)
    c_static = esl_system.measure_values(model, cases.q_ref + z, cases.t, cases.design)
    f = crank.measure_function(FORM).map(len(idx))                  # every section's ratio on the simulation
    c_dyn = np.asarray(f(np.asarray(traj.q)[idx].T, np.asarray(traj.t)[idx][None, :],
                         np.repeat(cases.design[:, None], len(idx), axis=1)))
    assert c_dyn.max() > 1.0                                         # the 8 mm rod: 1.49 x allowable
    np.testing.assert_allclose(c_static, c_dyn, rtol=0, atol=1e-11)  # ratio; measured 1.2e-12
    _, c_max = constraint_values(crank, FORM, traj)                 # the instants' maxima, as the methods see them
    np.testing.assert_allclose(c_static.max(axis=0), c_max, rtol=0, atol=1e-11)
    assert esl_system.reproduction_error(model, cases)["measure_m"] < 1e-11


def test_static_problem_recovers_stress_at_its_design(crank, stress_cases):
    """The static NLP's optimum x*: its responses are the linear static responses under the ESLs with
    x*'s stiffness (a numpy solve) and its active stress is the measure on them with x*'s sections."""
    model, _, idx, cases = stress_cases
    static = eqsl_system.SystemStaticProblem(model, len(idx), crank.lower, crank.upper, max_iter=200, tol=1e-10)
    assert static.n_inequalities == len(idx) * model.n_values
    sol = static.solve(cases)
    assert sol.success and np.all(sol.design > cases.design)            # the 8 mm rod is over-stressed
    z, _ = esl_system.static_response(model, cases, sol.design)
    np.testing.assert_allclose(sol.z, z, rtol=0, atol=1e-8 * np.abs(z).max())
    ref = esl_system.measures(model, cases.q_ref + z, cases.t, sol.design)
    assert sol.static_max_constraint_mm == pytest.approx(1e3 * ref.max(), rel=1e-8)
    assert ref.max() == pytest.approx(1.0, rel=1e-6)                      # active at the allowable
    # x enters the recovery: the same responses with the 8 mm sections give 0.836 (bending sigma = E kappa h/2
    # at a fixed curvature, 8 / 9.7 of x*'s)
    assert esl_system.measures(model, cases.q_ref + z, cases.t, cases.design).max() < 0.9


def test_eqsl_stress_near_the_nested_optimum(crank):
    """EQSL on the stress formulation (system frame): feasible, within 2 % of nested's mass."""
    res = eqsl.solve(crank, FORM, crank.design0, {"kkt": "off"}, Hooks())
    assert res.success and res.extra["eqsl_frame"] == "system"
    assert res.dynamic_simulations <= 10                              # measured 8
    assert res.history[-1]["max_constraint_mm"] <= 1e3 * (1 + 1e-3)  # the re-simulated ratio x 1000
    assert res.extra["reproduction"]["measure_max_error_mm"] < 1e-8   # ratio x 1000; measured 1.3e-9
    ref = nested.solve(crank, FORM, crank.design0, {}, Hooks())
    assert ref.success
    assert abs(res.mass_kg / ref.mass_kg - 1) < 0.02                 # measured 1.3e-4



def test_feasible_end_after_max_cycles(crank):
    """Stopped by max_cycles at an infeasible pass, the feasible end goes on to a feasible design; the
    result stays max_cycles (no fixed point). Measured: pass 2 at 1.0958, then 1.0097 and 0.9552."""
    res = eqsl.solve(crank, FORM, crank.design0, {"kkt": "off", "max_cycles": 2}, Hooks())
    fp = res.extra["feasibility_phase"]
    assert res.status == "max_cycles" and not res.success
    assert fp["trigger"] == "max_cycles" and fp["outcome"] == "met" and fp["cycles"] >= 1
    assert fp["fixed_point_max_constraint_mm"] > 1e3 * (1 + 1e-3)            # the last pass of the cycle
    assert [h["phase"] for h in res.history] == ["cycle"] * 3 + ["feasible_end"] * fp["cycles"]
    assert res.history[-1]["max_constraint_mm"] <= 1e3 * (1 + 1e-3)
    assert "feasible end met" in res.message

def _user_section_problem() -> DesignProblem:
    """A cantilever of two beams whose user section gives no E (no stress), with a stress formulation."""
    def props(p):
        h, b, E, rho = p["h"], 0.01, 2e11, 7850.0
        return {"EA": E * b * h, "EI": E * b * h**3 / 12, "GA_s": None, "rhoA": rho * b * h,
                "rhoI": rho * b * h**3 / 12, "c": h / 2}

    model = Model(gravity=(0.0, -9.81))
    model.add_design_variable("h", lower=2, upper=20, start=10, unit="mm")
    for i in range(3):
        model.add_node(f"N{i}", 0.2 * i, 0.0, 0.0)
    sec = UserSection(props, params={"h": "h"}, name="NoE")
    for i in range(2):
        model.add_beam(f"e{i}", f"N{i}", f"N{i + 1}", sec)
    model.pin_ground("N0")
    model.prescribe_rotation("N0", lambda t: 0 * t)
    inst = (0.01, 0.02)
    form = Formulation("stress", "sigma / allowable", 0.02, inst, LazyStressRatios(model, 1e8), 1.0, uses_design=True)
    return DesignProblem(name="no_stress", model=model, h=1e-3, rho_inf=0.5, start="static",
                         formulations={"stress": form})


@pytest.mark.parametrize("frame", ["auto", "system"])
def test_stress_esl_on_a_section_without_stress_is_refused_early(monkeypatch, frame):
    pb = _user_section_problem()

    def no_simulation(*args, **kwargs):
        raise AssertionError("a dynamic simulation was set up before the input check")

    monkeypatch.setattr(eqsl.cycle, "simulator_for", no_simulation)
    with pytest.raises(InputError, match=r"beam 'e0' \(NoE: A, I not available\)"):
        eqsl.solve(pb, "stress", pb.design0, {"eqsl_frame": frame, "kkt": "off"}, Hooks())


def test_design_measure_check_passes_a_stress_section(crank):
    esl_system.check_design_measure(crank, assemble(crank.model), FORM, crank.design0)   # no error
    assert np.isfinite(np.asarray(ca.DM(crank.measure_function(FORM)(
        crank.model.reference_coordinates(), 0.01, crank.design0)).full())).all()


# -- left-overs: the study's certificate column, bench_starts' EQSL verdict -------------------------------------

def _study_row(key, method, mass, folder=None, limit=1e-3):
    row = {"key": key, "case": int(key[1:]), "formulation": "eq22", "method": method, "start": -1, "success": True,
           "status": "converged", "mass_kg": mass, "kkt_stationarity": 0.3, "max_constraint_mm": 1.0, "error": "",
           "kkt_error": "", "limit": limit, "d1_mm": 45.0, "start_d1_mm": 50.0, "lower_d1_mm": 20.0,
           "upper_d1_mm": 60.0}
    if folder is not None:
        row["folder"] = str(folder)
    return row


def test_study_summary_shows_the_certified_gap(tmp_path):
    import json

    from casmbs.study.cases import Case
    from casmbs.study.table import certificate_of, write_summary

    folder = tmp_path / "c0"
    folder.mkdir()
    cert = {"eqsl_mass_kg": 1.2100, "polished_mass_kg": 1.2000, "mass_gap_rel": 0.01 / 1.2, "status": "Solve_Succeeded",
            "success": True, "simulations": 7, "wall_time_s": 3.25}
    (folder / "result.json").write_text(json.dumps({"method": "eqsl", "certificate": cert}))
    rows = [_study_row("c0", "eqsl", 1.21, folder), _study_row("c1", "nested", 1.2)]
    assert certificate_of(rows[0]) == cert and certificate_of(rows[1]) is None
    case = Case(index=0, problem="/abs/robot_2dof.py", small=True, sets=(), sweep=(("limit", 1e-3),),
                formulation="eq22", method="eqsl", options=(("polish", "on"),), start=None, design0=(0.05,),
                design_names=("d1",), lower=(0.02,), upper=(0.06,))
    lines = write_summary(tmp_path, rows, [case], figures=False).read_text().splitlines()
    # 0.01 / 1.2 = +0.83 %, the EQSL-minus-nested gap 0.01 / 1.2 as well
    assert "| eq22 | nested | 1 | 1.21000 | 1.20000 | +0.01000 | +0.83 | +0.83 |" in lines
    assert "| 0 | eqsl / eq22 | 1 | 1.21000 | 1.20000 | +0.83 | Solve_Succeeded | 7 | 3.2 |" in lines
    # no certificate: the table as before, without the column
    rows[0].pop("folder")
    text = write_summary(tmp_path, rows, [case], figures=False).read_text()
    assert "certified gap" not in text and "| eq22 | nested | 1 | 1.21000 | 1.20000 | +0.01000 | +0.83 |" in text


def test_bench_starts_judges_eqsl_by_feasibility_not_kkt():
    import importlib.util

    from casmbs.results import OptimizationResult

    spec = importlib.util.spec_from_file_location("bench_starts", ROOT / "scripts" / "bench_starts.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)

    def result(method, max_mm, kkt, success=True):
        r = OptimizationResult(method=method, formulation="eq22", success=success, status="converged", message="",
                               design=np.array([0.045]), mass_kg=1.2, iterations=3, inner_iterations=0,
                               dynamic_simulations=4, wall_time_s=1.0, extra={"kkt": {"stationarity": kkt}})
        r.max_constraint_mm = max_mm
        return r

    fixed_point = result("eqsl", 1.0004, 0.3)                  # feasible, not a KKT point
    assert bench.verdict(fixed_point, 1.0, "eqsl")["ok"] and not bench.verdict(fixed_point, 1.0, "eqsl")["kkt_point"]
    assert not bench.verdict(fixed_point, 1.0, "nested")["ok"]  # an optimizer needs the KKT point
    assert not bench.verdict(result("eqsl", 1.0024, 0.3), 1.0, "eqsl")["ok"]          # 0.24 % over: infeasible
    assert not bench.verdict(result("eqsl", 0.99, 0.3, success=False), 1.0, "eqsl")["ok"]
    assert not bench.verdict(result("eqsl+nested", 1.0, 0.3), 1.0, "eqsl+nested")["ok"]
    assert bench.verdict(result("eqsl+nested", 1.0, 1e-6), 1.0, "eqsl+nested")["ok"]


def test_bench_starts_summary_counts_the_fallbacks_and_feasible_ends(capsys):
    """The summary says how many EQSL starts went through a static fallback and through the feasible end (the
    rows' ``fallback_cycles`` and passes' ``phase``; docs/results.md's spread-start tables)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench_starts", ROOT / "scripts" / "bench_starts.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    plain = [{"phase": "cycle"}] * 3
    rows = [dict(problem="p", method="eqsl", mass_kg=1.0, design_mm=[1.0], kkt=None, kkt_point=False, ok=True,
                 success=True, feasible=True, iterations=3, simulations=4, fallback_cycles=fb, passes=passes)
            for fb, passes in (([2], plain), ([], plain + [{"phase": "feasible_end"}]), ([], plain))]
    assert [bench.through_fallback(r) for r in rows] == [True, False, False]
    assert [bench.through_feasible_end(r) for r in rows] == [False, True, False]
    bench.summary(rows)
    head, line = capsys.readouterr().out.strip().splitlines()
    assert "fallback  feas. end" in head
    assert "  4     1/3       1/3     no KKT point; feasible successes 1.00000 to 1.00000 kg" in line


# -- the per-body mapping derived from the model's bodies and joints (Eq. 24 without eqsl_mapping) ---------------

def _declared(pb):
    return {c: (axis, tuple(tuple(x) for x in chain)) for c, (axis, chain) in pb.eqsl_mapping.items()}


#: the four-bar's Eq. (24) chain at SMALL (n_sub = 1), written out: each body's frame tangent at its root, the
#: coupler midpoint through the crank's tip (the former eqsl_mapping of problems/four_bar.py)
FOUR_BAR_CHAIN = {"dx_coupler": ("x", (("AB", "AB1"), ("BC", "BC1"))),
                  "dy_coupler": ("y", (("AB", "AB1"), ("BC", "BC1"))),
                  "dx_rocker": ("x", (("DC", "DC1"),)),
                  "dy_rocker": ("y", (("DC", "DC1"),))}


@pytest.mark.parametrize("file, formulations", [("robot_2dof.py", ("eq22", "eq23")), ("four_bar.py", ("midpoints",))])
def test_derived_mapping_equals_the_declared_one(file, formulations):
    from casmbs.methods import esl

    mod = load_problem_module(str(ROOT / "problems" / file))
    pb = mod.build(**mod.SMALL)
    expected = FOUR_BAR_CHAIN if file == "four_bar.py" else _declared(pb)
    for f in formulations:
        chains, why = esl.derive_mapping(pb, f)
        assert why == "derived from the bodies and joints"
        assert chains == {c: expected[c] for c in pb.formulation(f).components}


def test_auto_frame_takes_the_derived_chain(small):
    """The robot without its eqsl_mapping: auto still picks the body frame, on the derived chain, exact."""
    import dataclasses

    from casmbs.methods import esl

    pb = dataclasses.replace(small, eqsl_mapping=None)
    system = assemble(pb.model)
    sim = simulator_for(pb, "eq22", system)
    idx = instant_indices(sim.t, pb.formulation("eq22").instants)
    frame, reason, model = eqsl.select_frame(pb, "eq22", "auto", system, sim.run(pb.design0), idx)
    assert frame == "body" and "derived from the bodies and joints" in reason
    assert model.components == ("dyA", "dytip")
    declared = esl.build(small, system, "eq22")
    u = np.linspace(-1e-3, 1e-3, model.n_local)
    a0 = np.array([0.3, -0.2])
    np.testing.assert_array_equal(np.asarray(model.mapping(a0, u)), np.asarray(declared.mapping(a0, u)))


def test_no_mapping_is_derived_for_a_normal_deflection(crank):
    """The slider-crank's midpoint deflection is normal to the rigid chord (its gradient turns with q):
    no Eq. (24) chain, the auto frame is the system's."""
    from casmbs.methods import esl

    chains, why = esl.derive_mapping(crank, "mid_deflection")
    assert chains is None and "'dmid' is not a coordinate minus a motion of time" in why
    assert eqsl.select_frame(crank, "mid_deflection", "auto", None, None, None)[0] == "system"
