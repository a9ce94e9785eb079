"""Self-contained HTML pages of motions, reports and studies (Plotly, the ``view`` extra).

Every page loads one ``plotly.min.js`` written beside it (or in a parent folder, by a
relative path), so that pages work from the file system with no server and no network
and a report of many pages carries the library once. Without Plotly installed the
functions write nothing and return None; the caller says so (:func:`missing_message`).

* :func:`write_motion_page`: ``motion.html`` of a ``simulate`` folder (one animation per formulation);
* :func:`write_report_page`: the report's ``report.html``, its Markdown rendering with, per
  formulation, the interactive mass histories, deviation curves and the animation of the start
  design and every method's optimum;
* :func:`write_study_page`: ``study.html``, the multi-start landscape and the Pareto front;
  hover shows a case's design, status and KKT residual, a click opens its folder's page.
"""
from __future__ import annotations

import html
import logging
import os
from pathlib import Path

import numpy as np

from ..results import atomic_write_text
from . import viewer
from .viewer3d import motion_builder, motion_figure_maker, page_notes     # 3-D for a SpatialModel

log = logging.getLogger(__name__)

PLOTLY_JS = "plotly.min.js"
STYLE = ("body{font-family:sans-serif;max-width:1200px;margin:auto}table{border-collapse:collapse;font-size:12px}"
         "td,th{border:1px solid #999;padding:2px 5px}")


def missing_message(what: str) -> str:
    return f"{what} not written: Plotly is not installed (pip install plotly)"


def write_plotly_js(folder: Path) -> Path:
    """``folder/plotly.min.js``, the bundle of the installed Plotly (rewritten only if it differs)."""
    from plotly.offline import get_plotlyjs

    path = Path(folder) / PLOTLY_JS
    text = get_plotlyjs()
    if not path.is_file() or path.stat().st_size != len(text.encode()):
        atomic_write_text(path, text)
    return path


#: Plotly.animate rejects its promise, with no reason, when Pause (or the slider) interrupts a playing
#: animation, and its buttons leave that rejection unhandled; only such reason-less rejections are dropped
QUIET_INTERRUPTS = ("<script>window.addEventListener('unhandledrejection', function (e) "
                    "{ if (e.reason === undefined) { e.preventDefault(); } });</script>")


def page(title: str, parts: list, js: str) -> str:
    """A page of HTML ``parts`` that loads Plotly from the relative path ``js``."""
    return (f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<style>{STYLE}</style><script src=\"{html.escape(js)}\"></script>{QUIET_INTERRUPTS}</head><body>\n"
            + "\n".join(parts) + "\n</body></html>\n")


def figure_div(fig, div_id: str) -> str:
    """A figure (a ``go.Figure`` or a plain dict of data, layout, frames) as a div, Plotly loaded by the page."""
    import plotly.io as pio

    return pio.to_html(fig, full_html=False, include_plotlyjs=False, div_id=div_id, auto_play=False,
                       validate=False, config={"displaylogo": False, "responsive": True})


def _js_path(page_path: Path, js_folder: Path) -> str:
    return Path(os.path.relpath(Path(js_folder) / PLOTLY_JS, Path(page_path).parent)).as_posix()


def write_motion_page(path: Path, problem, traj, label: str = "design", magnification: float = 100.0,
                      js_folder: Path | None = None, forms=None) -> Path | None:
    """``path`` (motion.html): the animation of one simulated design, one figure per formulation
    (``forms``: these only); Plotly's script in ``js_folder`` (default: the page's folder)."""
    if not viewer.available():
        log.warning(missing_message(str(path)))
        return None
    path = Path(path)
    js_folder = Path(js_folder or path.parent)
    motion = motion_builder(problem.model)(problem, traj, label, forms=forms)
    motion_figure = motion_figure_maker(problem.model)
    parts = [f"<h1>{html.escape(problem.name)}: {html.escape(label)}</h1>",
             f"<p>{html.escape(design_text(motion.design, problem))}</p>", *page_notes(problem.model)]
    for j, form in enumerate(motion.measures):
        parts += [f"<h2>{html.escape(form)}</h2>",
                  figure_div(motion_figure([motion], form, magnification), f"motion-{j}")]
    write_plotly_js(js_folder)
    atomic_write_text(path, page(f"{problem.name}: motion", parts, _js_path(path, js_folder)))
    return path


def design_text(design: dict, problem) -> str:
    return "design: " + ", ".join(f"{n} = {v:.4g} {u}" for (n, v), u in zip(design.items(), problem.units))


def load_trajectory(case: Path):
    """The simulated trajectory stored in ``case/trajectory.npz``."""
    from ..dynamics.simulate import Trajectory

    z = np.load(case / "trajectory.npz")
    return Trajectory(t=z["t"], q=z["q"], v=z["v"], acc=z["acc"], lam=z["lam"], design=z["design"],
                      dof_names=[str(s) for s in z["dof_names"]])


_load_traj = load_trajectory    # the former private name (tests/test_viewer.py)


def report_motions(out: Path, problem, form: str, per_method: dict, start_traj=None) -> list:
    """The start design's motion (``start_traj`` cut to the formulation's horizon) and each method's optimum
    on ``form`` (``out/<form>_<method>/trajectory.npz``)."""
    from ..dynamics.simulate import Trajectory

    build_motion = motion_builder(problem.model)
    motions = []
    if start_traj is not None:
        keep = start_traj.t <= problem.formulation(form).t_end + 1e-9
        tr = Trajectory(t=start_traj.t[keep], q=start_traj.q[keep], v=start_traj.v[keep], acc=start_traj.acc[keep],
                        lam=start_traj.lam[keep], design=start_traj.design, dof_names=start_traj.dof_names)
        motions.append(build_motion(problem, tr, "start", forms=[form]))
    for method, res in per_method.items():
        case = Path(out) / f"{form}_{method}"
        if not res.get("error") and (case / "trajectory.npz").is_file():
            motions.append(build_motion(problem, load_trajectory(case), method, forms=[form]))
    return motions


def simulate_start(problem):
    """The start design simulated on the longest horizon (the report's 'start' motion)."""
    from ..dynamics.simulate import Simulator
    from ..fem.assembly import assemble

    t_end = max(f.t_end for f in problem.formulations.values())
    return Simulator(assemble(problem.model), problem.time_grid(t_end), problem.rho_inf, problem.start).run(
        problem.design0)


def _report_sections(out: Path, problem, results: dict, magnification: float, start_traj) -> dict:
    """{formulation: HTML of its interactive figures}."""
    motion_figure, sections = motion_figure_maker(problem.model), {}
    for j, (form, per_method) in enumerate(results.items()):
        ok = {m: r for m, r in per_method.items() if not r.get("error")}
        if not ok:
            continue
        hist = {m: ([h["iteration"] for h in r["history"]], [h["mass_kg"] for h in r["history"]])
                for m, r in ok.items()}
        motions = report_motions(out, problem, form, ok, start_traj)
        curves = {mo.label: (mo.t, 1e3 * mo.measures[form]) for mo in motions}
        parts = [figure_div(viewer.curves_figure(hist, f"{form}: mass against iteration", "iteration (cycle for EQSL)",
                                                 "mass [kg]", mode="lines+markers"), f"mass-{j}"),
                 figure_div(viewer.curves_figure(curves, f"{form}: deviation against time", "t [s]", "deviation [mm]",
                                                 limit=1e3 * problem.formulation(form).limit), f"curves-{j}")]
        if motions:
            parts.append(figure_div(motion_figure(motions, form, magnification), f"motion-{j}"))
        sections[form] = "\n".join(parts)
    return sections


def write_report_page(out: Path, problem, data: dict, markdown_html: str, magnification: float = 100.0,
                      start: bool = True) -> Path | None:
    """``out/report.html``: ``markdown_html`` (the report's rendering) with the interactive figures of each
    formulation after its table; ``start``: simulate the start design for the animations."""
    if not viewer.available():
        log.warning(missing_message(str(Path(out) / "report.html")))
        return None
    out = Path(out)
    start_traj = simulate_start(problem) if start else None
    sections = _report_sections(out, problem, data["results"], magnification, start_traj)
    body = markdown_html
    for form, sec in sections.items():
        body = _insert_after_table(body, form, f"<h3>Interactive: {html.escape(form)}</h3>\n{sec}")
    write_plotly_js(out)
    head = f"<script src=\"{PLOTLY_JS}\"></script>{QUIET_INTERRUPTS}</head>"
    body = body.replace("</head>", head, 1)
    atomic_write_text(out / "report.html", body)
    return out / "report.html"


def _insert_after_table(doc: str, form: str, block: str) -> str:
    """``block`` after the first table following the heading of formulation ``form`` (else at the end)."""
    key = f"formulation {html.escape(form)}</h2>"
    i = doc.find(key)
    j = doc.find("</table>", i) if i >= 0 else -1
    if j < 0:
        return doc.replace("</body>", block + "\n</body>", 1)
    j += len("</table>")
    return doc[:j] + "\n" + block + doc[j:]


def _case_link(page_path: Path, row: dict) -> str:
    """Relative link from the study page to the case's page (its motion.html, else its result.json)."""
    folder = row.get("folder")
    if not folder:
        return ""
    target = Path(folder) / "motion.html"
    if not target.is_file():
        target = Path(folder) / "result.json"
    return Path(os.path.relpath(target, page_path.parent)).as_posix()


def _finite(v) -> bool:
    return v is not None and isinstance(v, (int, float)) and bool(np.isfinite(v))


def _hover(row: dict, names: list) -> str:
    design = ", ".join(f"{n} = {row[f'{n}_mm']:.4g} mm" for n in names if _finite(row.get(f"{n}_mm")))
    kkt = row.get("kkt_stationarity")
    head = f"case {row.get('case')}: {html.escape(str(row.get('method')))} / {html.escape(str(row.get('formulation')))}"
    return (f"{head}"
            f", start {row.get('start')}<br>{design or 'no design'}<br>status {html.escape(str(row.get('status')))}"
            f"<br>mass {row.get('mass_kg', float('nan')):.5g} kg<br>KKT residual "
            f"{f'{kkt:.3g}' if _finite(kkt) else 'n/a'}")


def _scatter(rows, page_path, names, x, j, label, mode="markers"):
    return viewer.scatter(x=list(x), y=[r["mass_kg"] for r in rows], mode=mode, name=label,
                      marker=dict(size=10, color=viewer.COLORS[j % len(viewer.COLORS)],
                                  symbol=["circle" if r.get("success") else "x" for r in rows]),
                      text=[_hover(r, names) for r in rows], customdata=[_case_link(page_path, r) for r in rows],
                      hovertemplate="%{text}<extra></extra>")


def _layout(title: str, xlabel: str) -> dict:
    return dict(title=dict(text=title), xaxis=dict(title=dict(text=xlabel)), yaxis=dict(title=dict(text="mass [kg]")),
                height=440, hovermode="closest")


def study_figures(page_path: Path, rows: list, names: list, sweep: list) -> list:
    """The landscape (the mass of every case against its start, by formulation, method and sweep point;
    x: not successful) and, per swept PARAMS entry, the Pareto front (lightest successful mass against it)."""
    groups: dict = {}
    for r in rows:
        if _finite(r.get("mass_kg")):
            groups.setdefault((r.get("formulation"), r.get("method")), []).append(r)
    points: dict = {}
    for r in (r for rs in groups.values() for r in rs):
        point = tuple(r.get(a) for a in sweep)
        points.setdefault((r.get("formulation"), r.get("method")) + point, []).append(r)
    land = [_scatter(rs, page_path, names, [r.get("start") for r in rs], j,
                     f"{key[0]} / {key[1]}" + "".join(f", {a} = {v:g}" for a, v in zip(sweep, key[2:])))
            for j, (key, rs) in enumerate(points.items())]
    figs = [dict(data=land, layout=_layout("multi-start landscape: mass of every case (x: not successful)",
                                           "start (-1: the problem's design0)"))]
    for axis in sweep:
        front = []
        for j, ((f, m), rs) in enumerate(groups.items()):
            best: dict = {}
            for r in rs:
                v = r.get(axis)
                if r.get("success") and (v not in best or r["mass_kg"] < best[v]["mass_kg"]):
                    best[v] = r
            xs = sorted(best)
            front.append(_scatter([best[v] for v in xs], page_path, names, xs, j, f"{f} / {m}", "lines+markers"))
        figs.append(dict(data=front, layout=_layout(f"Pareto front: lightest successful mass against {axis}", axis)))
    return figs


def write_case_pages(out: Path, rows: list, cases: list, magnification: float = 100.0) -> int:
    """``motion.html`` in every case folder with a trajectory (Plotly from ``out``); the number written."""
    from ..study.cases import load_problem

    by_key = {c.key: c for c in cases}
    problems: dict = {}
    written = 0
    for r in rows:
        folder, case = Path(r.get("folder") or ""), by_key.get(r.get("key"))
        if case is None or not (folder / "trajectory.npz").is_file():
            continue
        key = (case.problem, case.small, tuple(sorted(case.overrides().items())))
        if key not in problems:
            problems[key] = load_problem(case.problem, case.small, case.overrides())[1]
        label = f"case {r.get('case')}: {case.method} / {case.formulation}, {r.get('status')}"
        write_motion_page(folder / "motion.html", problems[key], load_trajectory(folder), label, magnification, out,
                          forms=[case.formulation])
        written += 1
    return written


CLICK_JS = """<script>
document.querySelectorAll('.js-plotly-plot').forEach(function (gd) {
  gd.on('plotly_click', function (ev) {
    var link = ev.points[0].customdata;
    if (link) { window.location.href = link; }
  });
});
</script>"""


def write_study_page(out: Path, rows: list, cases: list, title: str = "") -> Path | None:
    """``out/study.html`` (see the module docstring) and every case's motion.html, which a click opens."""
    if not viewer.available():
        log.warning(missing_message(str(Path(out) / "study.html")))
        return None
    out = Path(out)
    path = out / "study.html"
    write_case_pages(out, rows, cases)
    names, sweep = list(cases[0].design_names), [k for k, _ in cases[0].sweep]
    parts = [f"<h1>Study{': ' + html.escape(title) if title else ''}</h1>",
             "<p>Hover a point for its design, status and KKT residual; click it to open its case's page.</p>"]
    parts += [figure_div(f, f"study-{j}") for j, f in enumerate(study_figures(path, rows, names, sweep))]
    parts.append(CLICK_JS)
    write_plotly_js(out)
    atomic_write_text(path, page(f"study {title}", parts, PLOTLY_JS))
    return path
