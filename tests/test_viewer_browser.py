"""The generated pages in a real browser: headless Chromium (Debian's ``chromium``) driven by Playwright.

Skipped, with the reason, when Playwright or ``/usr/bin/chromium`` is missing (never ``playwright
install``: the system's Chromium is used). Every page is opened with the network off (the context
offline and every request that is not ``file://`` aborted and counted), and must raise no script
error (``pageerror`` or a console error). Pages: a ``casmbs simulate`` folder's motion.html, a
report.html of two designs (the start and an optimum) built from it, and a study.html whose click
opens a case's page.
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from casmbs.cli import main

from conftest import ROBOT_FILE

playwright = pytest.importorskip("playwright.sync_api", reason="Playwright is not installed (pip install playwright)")
pytest.importorskip("plotly", reason="Plotly is not installed (a base dependency: pip install -e .)")
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
if not Path(CHROMIUM).is_file():
    pytest.skip("no Chromium (apt-get install -y chromium)", allow_module_level=True)

ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]
VIEWPORT = {"width": 1200, "height": 900}
SHORT = ("--set", "eq22_t_end=0.1", "--set", "eq23_t_end=0.1")
#: page load on the shared 2-core machine (measured 6-24 s under a load average of 10-14, 1-2 s idle)
LOAD_TIMEOUT_MS = 120_000

JS_MOTION = "[...document.querySelectorAll('.js-plotly-plot')].filter(g => g.layout.meta && g.layout.meta.designs)"


@pytest.fixture(scope="module")
def browser():
    with playwright.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()


class Page:
    """A page opened offline; ``errors``: script errors; ``requests``: non-file requests (aborted)."""

    def __init__(self, browser, path: Path):
        self.ctx = browser.new_context(viewport=VIEWPORT)
        self.ctx.set_offline(True)
        self.errors, self.requests = [], []
        self.ctx.route("**/*", self._route)
        self.page = self.ctx.new_page()
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.on("console", lambda m: self.errors.append(m.text) if m.type == "error" else None)
        self.page.goto(path.as_uri(), wait_until="load", timeout=LOAD_TIMEOUT_MS)
        self.page.wait_for_function("document.querySelectorAll('.js-plotly-plot .main-svg').length > 0",
                                    timeout=LOAD_TIMEOUT_MS)

    def _route(self, route):
        if route.request.url.startswith("file://"):
            route.continue_()
        else:
            self.requests.append(route.request.url)
            route.abort()

    def js(self, code: str, arg=None):
        return self.page.evaluate(code, arg)

    def goto_frame(self, fig: int, name: str) -> None:
        """Plotly.animate to the frame ``name`` (what the slider's step does), waiting for it to be drawn."""
        self.js("""async ([i, name]) => { const g = (%s)[i];
            await Plotly.animate(g, [name], {frame: {duration: 0, redraw: false}, mode: 'immediate',
                                            transition: {duration: 0}}); }""" % JS_MOTION, [fig, name])

    def trace(self, fig: int, index: int) -> np.ndarray:
        xy = self.js("([i, k]) => { const d = (%s)[i].data[k]; return [Array.from(d.x), Array.from(d.y)]; }"
                     % JS_MOTION, [fig, index])
        return np.array([[np.nan if v is None else v for v in c] for c in xy], dtype=float).T

    def close(self):
        self.ctx.close()


@pytest.fixture(scope="module")
def sim_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("browser") / "sim"
    assert main(["simulate", str(ROBOT_FILE), "--small", *SHORT, "--out", str(out)]) == 0
    return out


def _check_screenshot(page: Page, path: Path) -> None:
    from PIL import Image

    page.page.screenshot(path=str(path))
    with Image.open(path) as im:
        assert im.size == (VIEWPORT["width"], VIEWPORT["height"])
        a = np.asarray(im.convert("L"), dtype=float)
    assert a.std() > 10.0                                  # not blank: a white page has std 0
    assert len(np.unique(a.astype(np.uint8))) > 50          # lines, text and anti-aliasing


def test_motion_page(browser, sim_dir, tmp_path):
    """No script error, no network, the slider moves the drawing, the deviation at the maximum is the
    constrained value, the screenshot is a correctly sized non-blank image."""
    pg = Page(browser, sim_dir / "motion.html")
    try:
        assert pg.errors == [] and pg.requests == []
        meta = pg.js(f"({JS_MOTION})[0].layout.meta")
        members = meta["designs"][0]["members_trace"]
        names = meta["frame_names"]
        pg.goto_frame(0, names[0])
        a = pg.trace(0, members)
        pg.goto_frame(0, names[-1])
        b = pg.trace(0, members)
        assert a.shape == b.shape and np.nanmax(np.abs(a - b)) > 5e-3        # the arm moved 9 mm in 0.1 s
        # the slider itself: a click on its rail at 3/4 of its length draws that step's frame
        rail = pg.page.locator(".slider-rail-rect").first.bounding_box()
        pg.page.mouse.click(rail["x"] + 0.75 * rail["width"], rail["y"] + rail["height"] / 2)
        pg.page.wait_for_timeout(500)
        active = pg.js(f"({JS_MOTION})[0]._fullLayout.sliders[0].active")
        assert 0 < active < len(names) - 1
        c = pg.trace(0, members)
        frame = pg.js("([i, name, k]) => { const d = (%s)[i]._transitionData._frameHash[name].data;"
                      " const t = d[k - (%s)[i]._transitionData._frameHash[name].traces[0]];"
                      " return [t.x, t.y]; }" % (JS_MOTION, JS_MOTION), [0, names[active], members])
        expected = np.array([[np.nan if v is None else v for v in col] for col in frame], dtype=float).T
        assert np.allclose(c, expected, equal_nan=True)
        assert np.nanmax(np.abs(c - a)) > 1e-3 and np.nanmax(np.abs(c - b)) > 1e-4
        # Play moves the slider on; Pause stops it
        pg.goto_frame(0, names[0])
        pg.js(f"({JS_MOTION})[0].layout.sliders[0].active = 0")
        pg.page.locator(".updatemenu-button").nth(0).click()
        pg.page.wait_for_function(f"({JS_MOTION})[0]._fullLayout.sliders[0].active > 5", timeout=LOAD_TIMEOUT_MS)
        pg.page.locator(".updatemenu-button").nth(1).click()
        pg.page.wait_for_timeout(200)
        stopped = pg.js(f"({JS_MOTION})[0]._fullLayout.sliders[0].active")
        pg.page.wait_for_timeout(400)
        assert pg.js(f"({JS_MOTION})[0]._fullLayout.sliders[0].active") == stopped
        summary = json.loads((sim_dir / "summary.json").read_text())
        for i, form in enumerate(("eq22", "eq23")):
            m = pg.js(f"({JS_MOTION})[{i}].layout.meta")
            assert m["formulation"] == form
            pg.goto_frame(i, m["designs"][0]["max_frame"])
            lo, hi = m["designs"][0]["deviation_rows"]
            seg = pg.trace(i, m["designs"][0]["deviation_trace"])[lo:hi].reshape(-1, 3, 2)
            drawn = np.sqrt(np.sum((seg[:, 1] - seg[:, 0]) ** 2)) / m["magnification"]
            assert 1e3 * drawn == pytest.approx(summary["max_constraint_mm"][form], rel=1e-9)
        _check_screenshot(pg, tmp_path / "motion.png")
        assert pg.errors == [] and pg.requests == []
    finally:
        pg.close()


def test_report_page_overlays_designs(browser, robot, sim_dir, tmp_path):
    """report.html: interactive curves and the animation of the start and an optimum, overlaid."""
    from casmbs.design.problem import build_problem
    from casmbs.report.job import markdown_to_html
    from casmbs.report.viewer_pages import write_report_page

    problem = build_problem(robot, **{**robot.SMALL, "eq22_t_end": 0.1, "eq23_t_end": 0.1})
    out = tmp_path / "report"
    (out / "eq22_nested").mkdir(parents=True)
    shutil.copy(sim_dir / "trajectory.npz", out / "eq22_nested" / "trajectory.npz")
    history = [{"iteration": 0, "mass_kg": 2.29}, {"iteration": 1, "mass_kg": 1.5}]
    data = {"results": {"eq22": {"nested": {"history": history}}}}
    md = "# casmbs\n\n## Table 1: formulation eq22\n\n| a | b |\n|---|---|\n| 1 | 2 |\n"
    write_report_page(out, problem, data, markdown_to_html(md))
    pg = Page(browser, out / "report.html")
    try:
        assert pg.errors == [] and pg.requests == []
        assert pg.js("document.querySelectorAll('.js-plotly-plot').length") == 3
        meta = pg.js(f"({JS_MOTION})[0].layout.meta")
        assert [d["label"] for d in meta["designs"]] == ["start", "nested"]
        _check_screenshot(pg, tmp_path / "report.png")
    finally:
        pg.close()


def test_study_page_hover_and_click(browser, sim_dir, tmp_path):
    """study.html: the landscape's hover text names the design, status and KKT residual; a click on a
    point opens that case's page."""
    from casmbs.report.viewer_pages import write_study_page
    from casmbs.study.cases import build_cases

    cases = build_cases(str(ROBOT_FILE), "eq22", "nested", starts=2, sweeps=(), small=True,
                        sets={"eq22_t_end": "0.1", "eq23_t_end": "0.1"}, options={}, seed=None)
    out = tmp_path / "study"
    rows = []
    for i, c in enumerate(cases):
        folder = out / "cases" / c.key
        folder.mkdir(parents=True)
        shutil.copy(sim_dir / "trajectory.npz", folder / "trajectory.npz")
        rows.append({"key": c.key, "case": c.index, "formulation": "eq22", "method": "nested", "start": c.start,
                     "status": "Solve_Succeeded", "success": True, "mass_kg": 1.2 + 0.01 * i,
                     "kkt_stationarity": 3e-7, "folder": str(folder),
                     **{f"{n}_mm": 40.0 + i for n in c.design_names}})
    page_path = write_study_page(out, rows, cases, title="robot")
    assert (out / "cases" / cases[0].key / "motion.html").is_file()
    pg = Page(browser, page_path)
    try:
        assert pg.errors == [] and pg.requests == []
        text = pg.js("document.querySelector('.js-plotly-plot').data[0].text")
        assert "d1 = 40 mm" in text[0] and "Solve_Succeeded" in text[0] and "KKT residual 3e-07" in text[0]
        _check_screenshot(pg, tmp_path / "study.png")
        with pg.page.expect_navigation(timeout=LOAD_TIMEOUT_MS):
            pg.js("""() => { const g = document.querySelector('.js-plotly-plot');
                     g.emit('plotly_click', {points: [{customdata: g.data[0].customdata[1]}]}); }""")
        assert pg.page.url.endswith(f"cases/{cases[1].key}/motion.html")
        pg.page.wait_for_function("document.querySelectorAll('.js-plotly-plot .main-svg').length > 0",
                                  timeout=LOAD_TIMEOUT_MS)
        assert pg.errors == [] and pg.requests == []
    finally:
        pg.close()
