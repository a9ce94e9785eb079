"""``casmbs animate`` of a spatial model (casmbs.report.animate3d): a GIF in a 3-D projection, the page.

The spatial four-bar at its SMALL size on 0.1 s (5 steps), simulated once per module by ``casmbs simulate``
(its rigid reference the problem's RSUR twin).
"""
from __future__ import annotations

import numpy as np
import pytest

from casmbs.cli import main
from casmbs.report import viewer_data as vd
from casmbs.report import viewer_data3d as vd3

from conftest import ROOT

FOUR_BAR = str(ROOT / "problems" / "spatial_four_bar.py")


@pytest.fixture(scope="module")
def sim_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("fb3d")
    assert main(["simulate", FOUR_BAR, "--small", "--set", "t_end=0.1", "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def motion(sim_dir):
    from casmbs.report.animate import load_result
    from casmbs.report.viewer3d import motion_builder

    problem, traj, label, _ = load_result(sim_dir)
    return motion_builder(problem.model)(problem, traj, label, forms=["midpoint"])


def test_animate_gif_of_a_spatial_model(sim_dir, motion, tmp_path, capsys):
    gif = tmp_path / "motion.gif"
    assert main(["animate", str(sim_dir), "--out", str(gif), "--formulation", "midpoint", "--max-frames", "4"]) == 0
    assert "(3-D)" in capsys.readouterr().out
    from PIL import Image

    with Image.open(gif) as im:
        assert im.size == (800, 400) and im.n_frames == len(vd.frame_indices(motion, 4))


def test_frames_draw_the_magnified_motion_and_its_measure(motion):
    """Each frame's 3-D lines are the motion's magnified members and rigid reference, and the drawn deviation
    over the magnification is the formulation's measure at that step."""
    import matplotlib.pyplot as plt

    from casmbs.report.animate3d import figure3d

    m = 100.0
    steps = vd.frame_indices(motion, 4)
    fig, update = figure3d(motion, "midpoint", steps, m, view=(10.0, 30.0))
    try:
        assert fig.axes[0].elev == 10.0 and fig.axes[0].azim == 30.0
        for i, k in enumerate(steps):
            members, rigid, deviation = update(i)[:3]
            drawn = np.column_stack(members.get_data_3d())
            np.testing.assert_array_equal(np.isnan(drawn), np.isnan(motion.magnified(k, m)))
            assert np.nanmax(np.abs(drawn - motion.magnified(k, m))) == 0.0
            assert np.nanmax(np.abs(np.column_stack(rigid.get_data_3d()) - motion.rigid[k])) == 0.0
            seg = np.column_stack(deviation.get_data_3d())
            assert abs(vd3.drawn_deviation3d(seg, m) - motion.measures["midpoint"][k]) < 1e-15
    finally:
        plt.close(fig)


def test_animate_html_page_and_bad_view(sim_dir, tmp_path, capsys):
    page = tmp_path / "motion.html"
    assert main(["animate", str(sim_dir), "--out", str(page), "--formulation", "midpoint"]) == 0
    assert "scatter3d" in page.read_text() and (tmp_path / "plotly.min.js").is_file()
    assert main(["animate", str(sim_dir), "--out", str(tmp_path / "x.gif"), "--view", "25"]) == 2
    assert "--view: expected ELEVATION,AZIMUTH in degrees (e.g. 25,-60), got '25'" in capsys.readouterr().err
