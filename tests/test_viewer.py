"""The viewer's frame data (casmbs.report.viewer_data), its pages without a browser, and ``casmbs animate``.

The robot at its SMALL size (h = 2 ms) on 0.1 s (50 steps), simulated once per module by
``casmbs simulate`` into a temporary folder.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from casmbs.cli import main
from casmbs.design.problem import build_problem
from casmbs.design.responses import output_histories
from casmbs.dynamics.simulate import Simulator
from casmbs.fem.assembly import assemble
from casmbs.report import viewer_data as vd
from casmbs.report.viewer_pages import _load_traj

from conftest import ROBOT_FILE, cantilever_model


#: the SMALL robot on 0.1 s
SHORT = ("--set", "eq22_t_end=0.1", "--set", "eq23_t_end=0.1")
SHORT_SET = {"eq22_t_end": 0.1, "eq23_t_end": 0.1}


@pytest.fixture(scope="module")
def sim_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("viewer") / "sim"
    assert main(["simulate", str(ROBOT_FILE), "--small", *SHORT, "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def motion(robot, sim_dir):
    problem = build_problem(robot, **{**robot.SMALL, **SHORT_SET})
    return problem, vd.build_motion(problem, _load_traj(sim_dir), "start")


def test_drawn_deviation_at_the_maximum_equals_the_measure(motion, sim_dir):
    """sqrt(sum |drawn deviation|^2) / magnification at the frame of the maximum equals the maximum that
    ``casmbs simulate`` reports (summary.json, computed by the formulation's own measure)."""
    _, mo = motion
    summary = json.loads((sim_dir / "summary.json").read_text())
    for form, m in (("eq22", 100.0), ("eq23", 37.0)):
        k, _ = mo.maximum(form)
        assert k in vd.frame_indices(mo)
        drawn = vd.drawn_deviation(vd.deviation_segments(mo, form, k, m), m)
        assert drawn * 1e3 == pytest.approx(summary["max_constraint_mm"][form], rel=1e-12)
        assert mo.t[k] == pytest.approx(summary["max_constraint_time_s"][form], abs=1e-12)


def test_constrained_points_are_the_components_nodes(motion):
    problem, mo = motion
    n = problem.params["design_elements"] * problem.params["n_sub"]
    assert vd.component_points(problem, "eq22") == {"dyA": (f"L1_{n}", 1, 1.0), "dytip": (f"L2_{n}", 1, 1.0)}
    assert set(mo.components["eq23"]) == {f"L2_{n}"}
    assert np.all(mo.components["eq22"][f"L1_{n}"][:, 0] == 0.0)     # Eq. 22 does not constrain dxA


def test_nodal_reading_draws_no_deviation(robot):
    """Outputs whose rigid part depends on q (rigid_reference=nodal) are not one coordinate minus f(t)."""
    problem = build_problem(robot, **dict(robot.SMALL, rigid_reference="nodal"))
    assert vd.component_points(problem, "eq22") == {}


def test_rigid_reference_is_the_solved_rigid_motion_not_a_nodal_rotation(motion, sim_dir):
    """The drawn rigid tip and elbow equal the problem's own ideal positions (closed-form inverse
    kinematics, q minus the output), to round-off, while a flexible node's rotation would not."""
    problem, mo = motion
    traj = _load_traj(sim_dir)
    hist = output_histories(problem, traj)
    n = problem.params["design_elements"] * problem.params["n_sub"]
    for node, out in ((f"L2_{n}", "dytip"), (f"L1_{n}", "dyA")):
        ideal = traj.q[:, problem.model.node_dofs(node)[1]] - hist[out]
        assert np.max(np.abs(mo.rigid_nodes[node][:, 1] - ideal)) < 1e-12     # measured 1.7e-14 m
    # the old drawing (root node's flexible rotation) differs from the rigid tip by the deflection
    assert np.max(np.abs(mo.nodes[f"L2_{n}"][:, 1] - mo.rigid_nodes[f"L2_{n}"][:, 1])) > 1e-4


def test_magnification_about_the_rigid_reference(motion):
    _, mo = motion
    k = mo.maximum("eq22")[0]
    assert np.allclose(mo.magnified(k, 1.0), mo.flex[k], equal_nan=True)
    d1, d50 = mo.magnified(k, 1.0) - mo.rigid[k], mo.magnified(k, 50.0) - mo.rigid[k]
    assert np.allclose(d50, 50.0 * d1, rtol=1e-9, atol=1e-12, equal_nan=True)


def test_beam_samples_follow_the_cubic_interpolation():
    """Ends at the nodes; a rigid rotation stays straight; end rotations give the Hermite midpoint
    w(1/2) = L0 (th1 - th2) / 8 (casmbs.fem.beam2d)."""
    model = cantilever_model(1, length=2.0)
    geom = vd.beam_geometry(model)
    a = 0.3
    rot = np.array([[0.0, 0.0, a, 2 * math.cos(a), 2 * math.sin(a), a]])
    pts = vd.beam_samples(geom, rot, n=4)[0, :-1]
    assert np.allclose(pts[-1], rot[0, 3:5]) and np.allclose(pts[0], 0.0)
    rel = pts - pts[0]
    assert np.allclose(rel[:, 0] * math.sin(a) - rel[:, 1] * math.cos(a), 0.0, atol=1e-15)
    th1, th2 = 0.01, -0.02
    bent = np.array([[0.0, 0.0, th1, 2.0, 0.0, th2]])
    mid = vd.beam_samples(geom, bent, n=4)[0, 2]
    assert mid == pytest.approx([1.0, 2.0 * (th1 - th2) / 8], abs=1e-15)


def test_frame_rule_for_1320_steps():
    """1320 steps: stride 7, at most MAX_FRAMES frames, the last step and the maximum kept."""
    t = np.linspace(0.0, 0.66, 1321)
    meas = np.sin(7 * t) ** 2
    mo = vd.Motion(label="x", t=t, flex=np.zeros((1321, 1, 2)), rigid=np.zeros((1321, 1, 2)), nodes={},
                   rigid_nodes={}, measures={"f": meas}, limits={"f": 1.0}, instants={"f": tuple(t[::20])})
    steps = vd.frame_indices(mo)
    assert len(steps) <= vd.MAX_FRAMES and steps[-1] == 1320 and steps[1] == 7
    assert mo.maximum("f")[0] in steps


def test_animate_gif_and_report_folder_error(sim_dir, tmp_path, capsys):
    gif = tmp_path / "motion.gif"
    assert main(["animate", str(sim_dir), "--out", str(gif), "--formulation", "eq23", "--max-frames", "8"]) == 0
    from PIL import Image

    with Image.open(gif) as im:
        motion = vd.build_motion(*_robot_and_traj(sim_dir), "x", forms=["eq23"])
        assert im.size == (800, 400) and im.n_frames == len(vd.frame_indices(motion, 8))
    report = tmp_path / "report"
    for case in ("eq22_nested", "eq23_eqsl"):
        (report / case).mkdir(parents=True)
        (report / case / "trajectory.npz").write_bytes((sim_dir / "trajectory.npz").read_bytes())
    assert main(["animate", str(report), "--out", str(tmp_path / "x.gif")]) == 2
    err = capsys.readouterr().err
    assert "eq22_nested" in err and "eq23_eqsl" in err
    assert main(["animate", str(sim_dir), "--out", str(tmp_path / "x.avi")]) == 2
    assert "expected a .mp4, .gif or .html file" in capsys.readouterr().err


def _robot_and_traj(sim_dir):
    from casmbs.design.problem import load_problem_module

    mod = load_problem_module(str(ROBOT_FILE))
    return build_problem(mod, **{**mod.SMALL, **SHORT_SET}), _load_traj(sim_dir)


def test_animate_mp4(sim_dir, tmp_path):
    pytest.importorskip("imageio_ffmpeg", reason="mp4 needs the view or test extra (imageio-ffmpeg)")
    out = tmp_path / "motion.mp4"
    assert main(["animate", str(sim_dir), "--out", str(out), "--max-frames", "8"]) == 0
    assert out.read_bytes()[4:8] == b"ftyp" and out.stat().st_size > 5_000


def test_pages_skipped_without_plotly(robot, sim_dir, tmp_path, monkeypatch, caplog):
    from casmbs.report import viewer, viewer_pages

    monkeypatch.setattr(viewer, "available", lambda: False)
    problem = build_problem(robot, **{**robot.SMALL, **SHORT_SET})
    assert viewer_pages.write_motion_page(tmp_path / "motion.html", problem, _load_traj(sim_dir)) is None
    assert not (tmp_path / "motion.html").exists()
    assert "Plotly is not installed" in caplog.text


def test_motion_page_data(sim_dir):
    """motion.html carries the frames and the meta a reader checks (plotly's script beside it)."""
    pytest.importorskip("plotly", reason="Plotly is not installed (a base dependency: pip install -e .)")
    html = (sim_dir / "motion.html").read_text()
    assert (sim_dir / "plotly.min.js").is_file() and 'src="plotly.min.js"' in html
    assert html.count("Plotly.addFrames") == 2 and "deformation and deviations x100" in html


def test_simulator_grid_is_the_motion_grid(robot):
    """A motion refuses a rigid reference on another grid (the frames would not match)."""
    problem = build_problem(robot, **{**robot.SMALL, **SHORT_SET})
    traj = Simulator(assemble(problem.model), problem.time_grid(0.02), problem.rho_inf, problem.start).run(
        problem.design0)
    from casmbs.dynamics.rigid import solve_rigid
    from casmbs.errors import InputError

    with pytest.raises(InputError, match="rigid reference's grid"):
        vd.build_motion(problem, traj, "x", rigid=solve_rigid(problem.model, traj.t[:-1]))


def test_a_ratio_measure_is_shown_as_it_is_not_in_mm(motion):
    """A deflection (unit m) is shown in mm; a measure in another unit (a stress ratio, the default unit of a
    design-dependent formulation) as it is: the measure axis, the cursor, the limit line and the maximum."""
    import dataclasses

    from casmbs.design.problem import Formulation
    from casmbs.report import viewer

    _, mo = motion
    assert mo.units["eq22"] == "m" and mo.shown("eq22") == (1e3, "mm")
    ratio = dataclasses.replace(mo, units={"eq22": "ratio"})
    for m, factor, unit in ((mo, 1e3, "mm"), (ratio, 1.0, "ratio")):
        fig = viewer.motion_figure([m], "eq22", 100.0)
        assert fig["layout"]["yaxis2"]["title"]["text"] == f"eq22 measure [{unit}]"
        meta = fig["layout"]["meta"]["designs"][0]
        assert meta["unit"] == unit and math.isclose(meta["max_value"], factor * m.maximum("eq22")[1])
        limit = [t for t in fig["data"] if t.get("name") == "limit"][0]
        assert math.isclose(limit["y"][0], factor * m.limits["eq22"])
        assert f" {unit}<extra>" in [t for t in fig["data"] if t.get("name", "").endswith(f"[{unit}]")][0]["hovertemplate"]
    stress = Formulation("s", "", 1.0, (0.5,), lambda q, t, d: q[0], 1.0, uses_design=True)
    assert stress.measure_unit == "ratio" and dataclasses.replace(stress, unit="Pa").measure_unit == "Pa"
