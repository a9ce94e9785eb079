"""A spatial ``casmbs simulate`` folder's motion.html (casmbs/report/viewer3d.py) in a real browser: headless
Chromium (Debian's ``chromium``, WebGL on SwiftShader) driven by Playwright, as tests/test_viewer_browser.py.

Skipped, with the reason, when Playwright or ``/usr/bin/chromium`` is missing. The page is opened with the
network off and must raise no script error; Play moves the slider and Pause stops it; at a frame the drawn
members' ends and the tip mass are where the trajectory (trajectory.npz) and the rigid reference
(solve_rigid3d on its grid) put them, magnified; at the maximum's frame the drawn deviations give the
summary's re-measured maximum.
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from casmbs.cli import main

from conftest import ROOT

playwright = pytest.importorskip("playwright.sync_api", reason="Playwright is not installed (pip install playwright)")
pytest.importorskip("plotly", reason="Plotly is not installed (a base dependency: pip install -e .)")
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
if not Path(CHROMIUM).is_file():
    pytest.skip("no Chromium (apt-get install -y chromium)", allow_module_level=True)

#: a spatial simulation (its kernels built uncompiled) and a WebGL page on SwiftShader: about 9 s of CPU on a
#: quiet machine, beyond the fast suite's budget; tests/test_viewer3d.py checks the page's data without a browser
pytestmark = pytest.mark.slow

SPATIAL_FILE = ROOT / "problems" / "spatial_robot.py"
#: WebGL (the 3-D scene) on SwiftShader, Chromium's software renderer (without --disable-gpu the headless page never loads)
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--disable-quic",
        "--no-first-run", "--disable-background-networking", "--disable-component-update", "--disable-sync"]
VIEWPORT = {"width": 1200, "height": 900}
LOAD_TIMEOUT_MS = 120_000
JS_MOTION = "[...document.querySelectorAll('.js-plotly-plot')].filter(g => g.layout.meta && g.layout.meta.designs)"


@pytest.fixture(scope="module")
def sim_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("browser3d") / "sim"
    assert main(["simulate", str(SPATIAL_FILE), "--small", "--set", "limit=1.2e-4", "--out", str(out)]) == 0
    return out


def _xyz(cols) -> np.ndarray:
    return np.array([[np.nan if v is None else v for v in c] for c in cols], dtype=float).T


def test_simulate_writes_the_3d_page(sim_dir):
    summary = json.loads((sim_dir / "summary.json").read_text())
    assert summary["motion_html"] == "motion.html"
    assert "spatial model" in summary["plots"]["deformed.png"]


def test_motion_page_3d(sim_dir):
    from casmbs.design.problem import load_problem_module
    from casmbs.dynamics.rigid3d import solve_rigid3d

    mod = load_problem_module(str(SPATIAL_FILE))
    pb = mod.build(**{**mod.SMALL, "limit": 1.2e-4})
    z = np.load(sim_dir / "trajectory.npz")
    t, q = z["t"], z["q"]
    rigid = solve_rigid3d(pb.model, t)
    summary = json.loads((sim_dir / "summary.json").read_text())
    with playwright.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        ctx = browser.new_context(viewport=VIEWPORT)
        ctx.set_offline(True)
        errors, requests = [], []
        ctx.route("**/*", lambda r: r.continue_() if r.request.url.startswith("file://")
                  else (requests.append(r.request.url), r.abort()))
        page = ctx.new_page()
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        try:
            page.goto((sim_dir / "motion.html").as_uri(), wait_until="load", timeout=LOAD_TIMEOUT_MS)
            page.wait_for_function("document.querySelectorAll('.js-plotly-plot .main-svg').length > 0",
                                   timeout=LOAD_TIMEOUT_MS)
            js = lambda code, arg=None: page.evaluate(code, arg)  # noqa: E731
            meta = js(f"({JS_MOTION})[0].layout.meta")
            assert meta["formulation"] == "eq22" and meta["dimension"] == 3
            assert js(f"({JS_MOTION})[0].querySelectorAll('.gl-container canvas').length") >= 1   # a WebGL scene
            names, d, m = meta["frame_names"], meta["designs"][0], meta["magnification"]
            assert names == [f"{tk:.4f}" for tk in t]
            # Play moves the slider on; Pause stops it
            page.locator(".updatemenu-button").nth(0).click()
            page.wait_for_function(f"({JS_MOTION})[0]._fullLayout.sliders[0].active >= 3", timeout=LOAD_TIMEOUT_MS)
            page.locator(".updatemenu-button").nth(1).click()
            page.wait_for_timeout(300)
            stopped = js(f"({JS_MOTION})[0]._fullLayout.sliders[0].active")
            page.wait_for_timeout(600)
            assert js(f"({JS_MOTION})[0]._fullLayout.sliders[0].active") == stopped

            def goto(name):
                js("""async (name) => { const g = (%s)[0]; await Plotly.animate(g, [name], {frame: {duration: 0,
                      redraw: true}, mode: 'immediate', transition: {duration: 0}}); }""" % JS_MOTION, name)

            def trace(i):
                return _xyz(js("(i) => { const d = (%s)[0].data[i]; return [d.x, d.y, d.z].map(a => Array.from(a)); }"
                               % JS_MOTION, i))

            k = 7
            goto(names[k])
            drawn = trace(d["members_trace"])
            n = 6 + 2                                    # samples per beam + 1, and its NaN row
            for j, b in enumerate(pb.model.beams):
                for row, node in ((j * n, b.node1), (j * n + n - 2, b.node2)):
                    i = pb.model.node_dofs(node)[:3]
                    r = rigid.q[k, i]
                    np.testing.assert_allclose(drawn[row], r + m * (q[k, i] - r), atol=2e-6)
            i = pb.model.node_dofs("L2_1")[:3]
            tip = rigid.q[k, i] + m * (q[k, i] - rigid.q[k, i])
            assert np.nanmin(np.linalg.norm(drawn[len(pb.model.beams) * n:] - tip, axis=1)) < 2e-6
            assert np.nanmax(np.abs(drawn - trace(d["members_trace"]))) == 0.0
            goto(names[0])
            assert np.nanmax(np.abs(trace(d["members_trace"]) - drawn)) > 1e-3           # the arm moved
            goto(d["max_frame"])
            lo, hi = d["deviation_rows"]
            seg = trace(d["deviation_trace"])[lo:hi].reshape(-1, 3, 3)
            shown = np.sqrt(np.sum((seg[:, 1] - seg[:, 0]) ** 2)) / m
            assert 1e3 * shown == pytest.approx(summary["max_constraint_mm"]["eq22"], rel=1e-6)
            assert errors == [] and requests == []
        finally:
            ctx.close()
            browser.close()
