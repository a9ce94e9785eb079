"""The frames of a spatial motion (casmbs/report/viewer_data3d.py) and its 3-D figure (viewer3d.py), without
a browser (tests/test_viewer3d_browser.py opens the page).

Independent checks: the 3-D sampler on a state in the x-y plane against the planar sampler
(casmbs/report/viewer_data.py, its own closed-form cubic), every member's ends at its nodes, the rigid
reference straight between the rigid nodes, the drawn deviations against the nodes' flexible minus rigid
z and against the formulation's measure, and the figure's frames against the motion.
"""
from __future__ import annotations

import numpy as np
import pytest

from conftest import ROOT
from casmbs.design.problem import load_problem_module
from casmbs.design.responses import simulator_for
from casmbs.errors import InputError
from casmbs.fem import beam3d
from casmbs.report import viewer_data as vd, viewer_data3d as vd3

SHORT = {"t_end": 0.016, "output_dt": 0.008}     # 4 steps of 4 ms: the eq22 instants 0, 0.008, 0.016 s


@pytest.fixture(scope="module")
def spatial_motion():
    mod = load_problem_module(str(ROOT / "problems" / "spatial_robot.py"))
    pb = mod.build(**{**mod.SMALL, **SHORT, "limit": 1.2e-4})
    traj = simulator_for(pb, "eq22").run(pb.design0)
    return pb, traj, vd3.build_motion3d(pb, traj, "design", forms=["eq22"])


def test_sampler_equals_the_planar_cubic_in_the_plane():
    """A bent beam in the x-y plane (p = (cos th/2, 0, 0, sin th/2)): the 3-D element's interpolation equals
    the planar viewer's closed-form cubic (w = L0 [N1 th_1l + N2 th_2l]) to round-off, z = 0."""
    rng = np.random.default_rng(3)
    x1, x2 = np.array([0.1, -0.2]), np.array([0.55, 0.05])
    L0 = float(np.linalg.norm(x2 - x1)) * 0.98            # stretched by 2 %
    beta0 = 0.3
    th0 = np.array([beta0 + 0.1, beta0 - 0.2])              # reference rotations: offsets o_i = th0_i - beta0
    # reference: straight along beta0 with these nodal rotations
    r1, r2 = np.zeros(3), np.array([L0 * np.cos(beta0), L0 * np.sin(beta0), 0.0])
    geo = beam3d.reference_geometry(r1, r2, beam3d.quaternion_z(th0[0]), beam3d.quaternion_z(th0[1]),
                                    (-np.sin(beta0), np.cos(beta0), 0.0))
    beta = np.arctan2(*(x2 - x1)[::-1])
    th = beta + (th0 - beta0) + rng.uniform(-0.15, 0.15, 2)   # local rotations up to 0.15 rad
    q3 = np.concatenate([x1, [0.0], beam3d.quaternion_z(th[0]), x2, [0.0], beam3d.quaternion_z(th[1])])
    pts3 = vd3.beam_samples3d([(list(range(14)), geo, L0)], q3[None, :])[0, :-1]
    q2 = np.array([[*x1, th[0], *x2, th[1]]])
    pts2 = vd.beam_samples([([0, 1, 2], [3, 4, 5], th0[0] - beta0, th0[1] - beta0, L0)], q2)[0, :-1]
    assert np.abs(pts3[:, 2]).max() < 1e-15
    assert np.abs(pts3[:, :2] - pts2).max() < 1e-14
    assert np.abs(pts3[:, :2] - (x1 + np.outer(np.linspace(0, 1, 7), x2 - x1))).max() > 1e-3   # really bent


def test_members_end_at_their_nodes_and_the_rigid_ones_are_straight(spatial_motion):
    pb, traj, mo = spatial_motion
    n = vd3.SAMPLES_PER_BEAM + 2                 # points per beam, with its NaN row
    assert mo.flex.shape == mo.rigid.shape == (len(traj.t), n * len(pb.model.beams), 3)
    xi = np.linspace(0.0, 1.0, n - 1)[:, None]
    for j, b in enumerate(pb.model.beams):
        flex, rig = mo.flex[:, j * n:(j + 1) * n - 1], mo.rigid[:, j * n:(j + 1) * n - 1]
        for k in range(len(traj.t)):
            assert np.abs(flex[k, 0] - mo.nodes[b.node1][k]).max() < 1e-12
            assert np.abs(flex[k, -1] - mo.nodes[b.node2][k]).max() < 1e-12
            a, c = mo.rigid_nodes[b.node1][k], mo.rigid_nodes[b.node2][k]
            assert np.abs(rig[k] - (a + xi * (c - a))).max() < 1e-12
        # the flexible members bend (the deviation is about 0.1 mm) and the rigid nodes are not the flexible ones
        assert np.abs(flex[-1] - rig[-1]).max() > 1e-6
    i = pb.model.node_dofs("L2_1")[:3]
    assert np.abs(mo.nodes["L2_1"] - traj.q[:, i]).max() == 0.0


def test_deviations_are_the_measured_ones(spatial_motion):
    """eq22 = sqrt(dzA^2 + dztip^2): its components drawn along z at the elbow and tip, each the flexible minus
    rigid z of its node, and the drawn vectors' norm / m the measure at every step."""
    pb, traj, mo = spatial_motion
    assert set(mo.components["eq22"]) == {"L1_1", "L2_1"}
    for node, dev in mo.components["eq22"].items():
        assert np.abs(dev[:, :2]).max() == 0.0
        np.testing.assert_allclose(dev[:, 2], mo.nodes[node][:, 2] - mo.rigid_nodes[node][:, 2], rtol=0, atol=1e-15)
    m = 250.0
    for k in range(len(traj.t)):
        seg = vd3.deviation_segments3d(mo, "eq22", k, m)
        assert vd3.drawn_deviation3d(seg, m) == pytest.approx(mo.measures["eq22"][k], rel=1e-12)
    k_max, val = mo.maximum("eq22")
    assert val == pytest.approx(max(mo.measures["eq22"][[0, 2, 4]]), rel=1e-15) and k_max in (0, 2, 4)
    assert mo.decorations["ground"] == ["turret"] and mo.decorations["bodies"] == [("turret", (0.0, 0.0, 0.0))]


def test_figure_frames_draw_the_motion(spatial_motion):
    pytest.importorskip("plotly", reason="Plotly is not installed (a base dependency: pip install -e .)")
    from casmbs.report import viewer3d

    pb, traj, mo = spatial_motion
    m = 100.0
    fig = viewer3d.motion_figure3d([mo], "eq22", m)
    meta = fig["layout"]["meta"]
    d = meta["designs"][0]
    assert meta["frame_names"] == [f"{t:.4f}" for t in traj.t]          # 5 steps: every one a frame
    assert d["max_frame"] in meta["frame_names"]
    assert d["max_value"] == pytest.approx(1e3 * mo.maximum("eq22")[1], rel=1e-12) and d["unit"] == "mm"
    k = len(traj.t) - 1
    frame = fig["frames"][k]
    assert frame["name"] == f"{traj.t[k]:.4f}"
    drawn = frame["data"][frame["traces"].index(d["members_trace"])]
    assert drawn["type"] == "scatter3d"
    pts = np.array([[np.nan if v is None else v for v in drawn[c]] for c in "xyz"], dtype=float).T
    n_mem = mo.flex.shape[1]
    want = mo.rigid[k] + m * (mo.flex[k] - mo.rigid[k])
    np.testing.assert_allclose(pts[:n_mem], want, atol=1e-6)           # drawn to 1e-6 m
    tip = mo.rigid_nodes["L2_1"][k] + m * (mo.nodes["L2_1"][k] - mo.rigid_nodes["L2_1"][k])
    assert np.nanmin(np.linalg.norm(pts[n_mem:] - tip, axis=1)) < 1e-6    # the tip mass drawn at the magnified tip
    dev = frame["data"][frame["traces"].index(d["deviation_trace"])]
    seg = np.array([[np.nan if v is None else v for v in dev[c]] for c in "xyz"], dtype=float).T
    assert vd3.drawn_deviation3d(seg, m) == pytest.approx(mo.measures["eq22"][k], rel=1e-6)
    assert all(s["args"][1]["frame"]["redraw"] for s in fig["layout"]["sliders"][0]["steps"])


def test_a_planar_problem_is_refused(small):
    with pytest.raises(InputError, match="expected a SpatialModel, got a Model"):
        vd3.build_motion3d(small, None, "design")


def test_study_case_and_report_pages_draw_a_spatial_motion(spatial_motion, tmp_path):
    """A study's case page (write_case_pages, which the study page links) and report.html take the 3-D
    motion for a spatial problem, and the report's figures leave out the planar deformed shapes (before: the
    planar rigid coordinates' (N, 2) slots took (N, 3), ValueError, in both)."""
    pytest.importorskip("plotly", reason="Plotly is not installed (a base dependency: pip install -e .)")
    from casmbs.report.viewer_pages import write_case_pages, write_report_page
    from casmbs.results import atomic_write_npz
    from casmbs.study.cases import build_cases

    pb, traj, mo = spatial_motion
    cases = build_cases(str(ROOT / "problems" / "spatial_robot.py"), "eq22", "nested", starts=1, sweeps=(),
                        small=True, sets={k: str(v) for k, v in {**SHORT, "limit": 1.2e-4}.items()}, options={},
                        seed=None)
    folder = tmp_path / "cases" / cases[0].key
    folder.mkdir(parents=True)
    atomic_write_npz(folder / "trajectory.npz", traj.to_npz_dict())
    rows = [{"key": cases[0].key, "case": 0, "folder": str(folder), "status": "Solve_Succeeded"}]
    assert write_case_pages(tmp_path, rows, cases) == 1
    text = (folder / "motion.html").read_text()
    assert '"type":"scatter3d"' in text and '"dimension":3' in text and "A spatial mechanism" in text
    out = tmp_path / "report"
    (out / "eq22_nested").mkdir(parents=True)
    atomic_write_npz(out / "eq22_nested" / "trajectory.npz", traj.to_npz_dict())
    data = {"results": {"eq22": {"nested": {"history": [{"iteration": 0, "mass_kg": 2.6}]}}}}
    page = write_report_page(out, pb, data, "<html><head></head><body><h2>formulation eq22</h2><table></table>"
                                            "</body></html>", start=False)
    assert '"type":"scatter3d"' in page.read_text()
    from casmbs.report.job import make_figures      # the report's PNGs: no planar deformed shapes of a spatial model
    figs = make_figures(out, pb, data["results"])
    assert set(figs) == {"eq22_mass", "eq22_constraint"} and (out / "eq22_constraint.png").is_file()


def test_simulate_job_writes_the_3d_page(spatial_motion, tmp_path):
    """The simulate job's pieces on a spatial problem: the planar PNG shapes are left out with a note (before:
    ValueError, the planar (x, y) positions against (x, y, z)) and motion.html is the 3-D page."""
    pytest.importorskip("plotly", reason="Plotly is not installed (a base dependency: pip install -e .)")
    from casmbs.report.simulation_job import shape_plots
    from casmbs.report.viewer_pages import write_motion_page

    pb, traj, _ = spatial_motion
    notes = shape_plots(pb, traj, tmp_path, 100.0)
    assert set(notes) == {"paths.png", "deformed.png"} and "spatial model" in notes["deformed.png"]
    assert not (tmp_path / "deformed.png").exists()
    text = write_motion_page(tmp_path / "motion.html", pb, traj, "design", 100.0, forms=["eq22"]).read_text()
    assert '"type":"scatter3d"' in text and '"dimension":3' in text and "<h2>eq22</h2>" in text
