"""The simulate job's plots: drawn deviations equal the measured ones; joints, guides and masses drawn;
no silent skip without bodies; one unit per axis; ratios in result files with their own unit.

Drawn deviation. The four-bar's measure (problems/four_bar.py) is
``sqrt(|p_c - p_c,rigid|^2 + |p_r - p_r,rigid|^2)`` at the coupler and rocker midpoints, the
rigid positions in closed form (its ``rigid_positions``). The deformed-shape plot draws
``p_rigid + m (p - p_rigid)`` with the rigid reference of :func:`casmbs.dynamics.rigid.solve_rigid`;
read back from the drawn lines, ``|drawn - rigid| / m`` must give the measure. The former
drawing (each member's reference shape rotated by its root node's flexible rotation) does not:
the coupler's root is a hinge, its rotation carries the coupler's own bending.
"""
from __future__ import annotations

import json
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest

from casmbs.design.problem import load_problem_module
from casmbs.design.responses import measure_history
from casmbs.dynamics.rigid import solve_rigid
from casmbs.dynamics.simulate import Simulator
from casmbs.fem.assembly import assemble
from casmbs.fem.joints import PrescribedRotation
from casmbs.report import plots, simulation_job
from casmbs.report.tables import markdown_table, table_rows
from casmbs.results import OptimizationResult, constraint_maximum, constraint_unit

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "tests" / "tiny_tube.py"
MAG = 100.0
#: the drawn deviation against the measure: rigid references from solve_rigid (Newton to 1e-12 m)
#: and the closed form agree to 1e-11 m; measured max relative difference 2.2e-8 over every step (the
#: former drawing: 0.86)
DRAWN_RTOL = 1e-6


def build(name, **kw):
    mod = load_problem_module(str(ROOT / "problems" / f"{name}.py"))
    return mod, mod.build(**{**mod.SMALL, **kw})


def simulate(pb):
    t_end = max(f.t_end for f in pb.formulations.values())
    return Simulator(assemble(pb.model), pb.time_grid(t_end), pb.rho_inf, pb.start).run(pb.design0)


@pytest.fixture(scope="module")
def four_bar():
    _, pb = build("four_bar")
    return pb, simulate(pb)


def test_drawn_deviation_equals_the_measure(four_bar, tmp_path):
    pb, traj = four_bar
    rigid = solve_rigid(pb.model, traj.t)
    meas = measure_history(pb, "midpoints", traj)
    names = [b.name for b in pb.bodies]
    coupler, rocker = pb.bodies[names.index("BC")], pb.bodies[names.index("DC")]
    mid = len(coupler.nodes) // 2, len(rocker.nodes) // 2
    ks = np.linspace(5, len(traj.t) - 1, 5).astype(int)
    frames = [simulation_job.frame(pb, traj, rigid, k, MAG) for k in ks]
    drawn = plots.plot_deformed(tmp_path / "deformed.png", frames, MAG)
    for i, k in enumerate(ks):
        dc = drawn[(i, names.index("BC"))]
        dr = drawn[(i, names.index("DC"))]
        dev_c = (dc["drawn"][mid[0]] - dc["rigid"][mid[0]]) / MAG
        dev_r = (dr["drawn"][mid[1]] - dr["rigid"][mid[1]]) / MAG
        assert np.hypot(np.linalg.norm(dev_c), np.linalg.norm(dev_r)) == pytest.approx(meas[k], rel=DRAWN_RTOL)
    # the former rigid shape (reference shape rotated by the root node's flexible rotation) misdraws it
    k = int(ks[-1])
    q = traj.q[k]
    nodes = coupler.nodes
    idx = [pb.model.node_dofs(n) for n in nodes]
    a0 = q[idx[0][2]] - pb.model.nodes[nodes[0]].theta
    R = np.array([[np.cos(a0), -np.sin(a0)], [np.sin(a0), np.cos(a0)]])
    ref = np.array([[pb.model.nodes[n].x, pb.model.nodes[n].y] for n in nodes])
    old_rigid = q[idx[0][:2]] + (ref[mid[0]] - ref[0]) @ R.T
    old = np.linalg.norm(q[idx[mid[0]][:2]] - old_rigid)
    new = np.linalg.norm(drawn[(len(ks) - 1, names.index("BC"))]["drawn"][mid[0]]
                         - drawn[(len(ks) - 1, names.index("BC"))]["rigid"][mid[0]]) / MAG
    assert abs(old - new) > 0.05 * new


def test_joints_and_masses_are_drawn(four_bar):
    pb, traj = four_bar
    g = simulation_job.frame(pb, traj, solve_rigid(pb.model, traj.t), 10, MAG)[3]
    assert len(g["ground"]) == 2 and len(g["hinge"]) == 2 and len(g["mass"]) == 1 and len(g["drive"]) == 1
    # the ground pins are drawn where they are, the point mass at the coupler midpoint's drawn position
    assert g["ground"][0] == pytest.approx((0.0, 0.0), abs=1e-9)
    _, pb_sc = build("slider_crank")
    tr = simulate(pb_sc)
    g = simulation_job.frame(pb_sc, tr, solve_rigid(pb_sc.model, tr.t), 10, MAG)[3]
    (a, b), = g["guide"]
    assert a[1] == pytest.approx(b[1]) and abs(b[0] - a[0]) > 0          # the slider's guide along x
    assert len(g["mass"]) == 1


def tiny(bodies=True, drive=True):
    pb = load_problem_module(str(TINY)).build()
    if not bodies:
        pb.bodies = ()
    if not drive:
        pb.model.constraints[:] = [c for c in pb.model.constraints if not isinstance(c, PrescribedRotation)]
    return pb


def test_without_bodies_the_shapes_are_drawn(tmp_path):
    s = simulation_job.run_simulation_job(tiny(bodies=False), tiny().design0, tmp_path)
    assert (tmp_path / "deformed.png").is_file() and (tmp_path / "paths.png").is_file()
    assert not s["plots"]                                  # nothing left out
    assert (tmp_path / "stress_histories.png").is_file()
    assert set(s["max_stress_MPa"]) == {"body 1"}           # the tube: one rigid body of three beams


def test_without_a_rigid_reference_it_says_so(tmp_path, caplog):
    pb = tiny(drive=False)                  # a free pendulum: no rigid motion determined by drives
    pb.start = "reference"                  # released from its reference shape at rest
    s = simulation_job.run_simulation_job(pb, pb.design0, tmp_path)
    assert (tmp_path / "deformed.png").is_file()
    assert "without a rigid reference" in s["plots"]["deformed.png"]
    assert "without a rigid reference" in caplog.text
    assert json.loads((tmp_path / "summary.json").read_text())["plots"] == s["plots"]


def test_one_unit_per_axis(monkeypatch):
    figs = []
    monkeypatch.setattr(plots.plt, "close", figs.append)
    t = np.linspace(0, 1, 11)
    hist = {"tip": 4e-3 * t, "stress": 0.8 * t}
    plots.plot_measures("/tmp/plots_unit_test.png", t, hist, {"tip": t, "stress": t}, hist,
                        {"tip": 5e-3, "stress": 1.0}, {"tip": "mm", "stress": "1"})
    axes = figs[0].axes
    assert [a.get_ylabel() for a in axes] == ["deflection measure [mm]", "design-dependent measure (ratio) [-]"]
    top = [max(np.max(ln.get_ydata()) for ln in a.get_lines()) for a in axes]
    assert top == pytest.approx([5.0, 1.0])          # the limits: 5 mm, ratio 1 (not 1000 "mm")
    plt.close(figs[0])


def test_design_dependent_measures_carry_their_unit(tmp_path):
    _, pb = build("slider_crank")
    assert constraint_unit(pb.formulation("stress")) == "1"
    assert constraint_unit(pb.formulation("mid_deflection")) == "mm"
    s = simulation_job.run_simulation_job(pb, pb.design0, tmp_path)
    assert s["constraint_unit"] == {"mid_deflection": "mm", "stress": "1", "combined": "1"}
    assert set(s["max_constraint_mm"]) == {"mid_deflection"}
    assert 0.1 < s["max_constraint"]["stress"] < 10                    # a ratio (1.49 here), not 1e3 times it
    assert s["max_constraint"]["mid_deflection"] == pytest.approx(s["max_constraint_mm"]["mid_deflection"])


OLD = {"method": "nested", "formulation": "stress", "success": True, "status": "Solve_Succeeded", "message": "",
       "mass_kg": 1.0, "design_mm": [10.0], "iterations": 3, "inner_iterations": None, "dynamic_simulations": 4,
       "max_constraint_mm": 850.0, "wall_time_s": 1.0, "history": []}


def test_old_result_files_still_read():
    """A file written before ``constraint_unit``: 1e3 times the ratio in ``max_constraint_mm``."""
    assert constraint_maximum(OLD, "1") == (pytest.approx(0.85), "1")
    assert constraint_maximum(OLD) == (850.0, "mm")
    r = OptimizationResult.from_json(OLD)
    assert r.max_constraint_mm == 850.0 and r.constraint_unit == "mm"
    rows = table_rows("stress", {"nested": OLD}, {}, unit="1")
    assert rows[0]["max_constraint"] == pytest.approx(0.85) and rows[0]["constraint_unit"] == "1"
    text = markdown_table(rows)
    assert "re-sim. max [ratio]" in text and "| 0.8500 |" in text


def test_new_result_files_round_trip():
    r = OptimizationResult.from_json(OLD)
    r.constraint_unit = "1"
    data = r.to_json()
    assert data["max_constraint"] == pytest.approx(0.85) and data["constraint_unit"] == "1"
    assert data["max_constraint_mm"] is None                     # no ratio in a *_mm field
    back = OptimizationResult.from_json(data)
    assert back.max_constraint == pytest.approx(0.85) and back.constraint_unit == "1"
    assert table_rows("stress", {"nested": data}, {})[0]["max_constraint"] == pytest.approx(0.85)


def test_report_reuse_accepts_old_and_new_result_files(tmp_path):
    """``report --reuse`` keeps a result file written before ``constraint_unit``, and one written after."""
    from casmbs.report.job import valid_result

    from casmbs.fem.assembly import assemble

    pb = tiny()
    d = pb.design0        # a result file's mass is that of its design (report --reuse checks it)
    old = dict(OLD, design_mm=(1e3 * d).tolist(), mass_kg=float(assemble(pb.model).structural_mass(d)))
    for name, data in (("old", old), ("new", OptimizationResult.from_json(old).to_json())):
        case = tmp_path / name
        case.mkdir()
        data.update(formulation="radial", problem={"name": pb.name, "params": pb.params})
        (case / "result.json").write_text(json.dumps(data))
        np.savez(case / "trajectory.npz", t=np.zeros(1))
        assert valid_result(case / "result.json", pb, "radial", "nested") == (True, "valid"), name


def test_history_entries_carry_the_ratio():
    from casmbs.report.solve_job import history_in_unit

    h = [{"iteration": 0, "max_constraint_mm": 850.0, "mass_kg": 1.0}]
    assert history_in_unit(h, "1") == [{"iteration": 0, "max_constraint": pytest.approx(0.85), "mass_kg": 1.0}]
    assert history_in_unit(h, "mm") is h and h[0]["max_constraint_mm"] == 850.0


def _mm_fields(data, path=""):
    """Every key ending in _mm (except design_mm) with a value, anywhere in a result file."""
    found = []
    if isinstance(data, dict):
        for k, v in data.items():
            if k.endswith("_mm") and k != "design_mm" and v is not None:
                found.append(f"{path}{k}")
            found += _mm_fields(v, f"{path}{k}.")
    elif isinstance(data, list):
        for i, v in enumerate(data):
            found += _mm_fields(v, f"{path}{i}.")
    return found


@pytest.mark.slow
def test_a_stress_solve_writes_no_ratio_in_mm(tmp_path):
    """nested on the slider-crank's stress ratio (SMALL, about 20 s): result.json holds the ratio
    as max_constraint, constraint_unit "1", and no *_mm field but the design."""
    from casmbs.cli import main

    assert main(["solve", str(ROOT / "problems" / "slider_crank.py"), "--small", "--formulation", "stress",
                 "--method", "nested", "--out", str(tmp_path)]) == 0
    data = json.loads((tmp_path / "result.json").read_text())
    assert data["constraint_unit"] == "1" and data["max_constraint"] == pytest.approx(1.0, abs=1e-3)
    assert data["kkt"]["constraint_unit"] == "1" and data["feasibility"]["unit"] == "1"
    assert _mm_fields(data) == []


def test_large_deflections_are_drawn_at_a_fitted_magnification(tmp_path):
    """The spin-up beam deflects 0.4 m on 10 m: x100 would draw 40 m; the plot fits it (x12) and says so."""
    _, pb = build("spin_up_beam")
    traj = simulate(pb)
    rigid = solve_rigid(pb.model, traj.t)
    ks = np.linspace(0, len(traj.t) - 1, 6).astype(int)
    m = simulation_job.fitted_magnification(pb, traj, rigid, ks, 100.0)
    dev = max(np.linalg.norm(traj.q[k, pb.model.node_dofs(n)[:2]] - rigid.position(n)[k])
              for k in ks for n in pb.model.nodes)
    assert m < 100 and m * dev <= simulation_job.MAX_DRAWN_FRACTION * 10.0 < 1.1 * m * dev
    assert simulation_job.fitted_magnification(pb, traj, rigid, ks, 1.0) == 1.0      # small enough: kept
    s = simulation_job.run_simulation_job(pb, pb.design0, tmp_path)
    assert f"magnified x{m:g}, not x100" in s["plots"]["deformed.png"]


def test_spring_dampers_rigid_bodies_and_two_node_joints_are_drawn():
    from types import SimpleNamespace

    from casmbs.fem.joints import Prismatic, PrescribedRelativeRotation

    pb = tiny()
    m = pb.model
    m.add_rigid_body("hub", "N3", 0.1, 1e-4)
    m.add_spring_damper("N1", "N3", 1e3)
    m.add_joint(PrescribedRelativeRotation("N1", "N2", lambda t: 0 * t, "relative drive"))
    m.add_joint(Prismatic("N2", axis=(1.0, 0.0), frame="N0", name="guide in N0's frame"))
    drawn = {n: np.array([nd.x, nd.y]) for n, nd in m.nodes.items()}
    rigid = SimpleNamespace(rotation=lambda n: np.array([m.nodes[n].theta + np.pi / 2]))   # N0 turned 90 deg
    g = simulation_job.glyphs(pb, drawn, rigid, 0, 0.1)
    close = np.testing.assert_allclose
    close(np.array(g["spring"]), [[[0.2, 0.0], [0.6, 0.0]]], atol=1e-12)
    close(np.array(g["rigid_body"]), [[0.6, 0.0]], atol=1e-12)
    close(np.array(g["link"]), [[[0.2, 0.0], [0.4, 0.0]]], atol=1e-12)
    close(np.array(g["guide"]), [[[0.4, -0.05], [0.4, 0.05]]], atol=1e-12)   # turned with its frame: along y
    close(np.array(g["ground"]), [[0.0, 0.0]], atol=1e-12)
    close(np.array(g["drive"]), [[0.0, 0.0]], atol=1e-12)
